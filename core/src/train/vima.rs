//! The VIMA-style suite's experiment: oracle demonstrations of the training split, training
//! of the paper's Table 1 rows, evaluation at L1–L4, and the table (markdown and JSON) with
//! 95% Wilson intervals, per level and per task.
use crate::data::demos::{Dataset, Sample};
use crate::data::features::ModelSize;
use crate::data::vocab::Vocab;
use crate::model::{ActionTarget, HeadKind, Method, ProjectorKind};
use crate::prelude::*;
use crate::robot::observation::Observation;
use crate::robot::policy::PolicyError;
use crate::train::eval::Rate;
use crate::train::{Suite, TrainConfig, Trainer, FINAL_WEIGHTS};
use crate::vima::episode::{run_vima_episode, OraclePolicy, VimaPolicy, VimaScene};
use crate::vima::input::{encode, goal_subprompt, pointer_targets, primitive_bins, slot_of, subtask_list, vima_config_with, vima_vocab};
use crate::vima::levels::{Level, Split};
use crate::vima::primitive::PickPlace;
use crate::vima::prompt::MultiPrompt;
use crate::vima::tasks::episodes;
use crate::vima::tasks::{Goal, VimaInstance, VimaSpec, VimaTask};
use crate::vima::ModelVimaPolicy;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// The oracle, recording the goal of each primitive (the demonstration's subtask labels).
struct Recorder {
    oracle: OraclePolicy,
    goals: Vec<Goal>,
}

impl VimaPolicy for Recorder {
    fn reset(&mut self, prompt: &MultiPrompt, first: &Observation, scene: VimaScene<'_>) -> Result<(), PolicyError> {
        self.goals.clear();
        self.oracle.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
        let Some(p) = self.oracle.act(obs, scene)? else { return Ok(None) };
        let Some(goal) = self.oracle.last_goal.clone() else { return Ok(None) };
        self.goals.push(goal);
        Ok(Some(p))
    }
}

/// Runs `f` over `jobs` on `threads` workers, each with its own state from `init` (made once
/// per worker, not per job); results in job order.
fn parallel<J: Sync, S, R: Send>(
    jobs: &[J],
    threads: usize,
    init: &(dyn Fn() -> S + Sync),
    f: &(dyn Fn(&mut S, &J) -> R + Sync),
) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<R>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| {
                let mut state = init();
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(j) = jobs.get(i) else { break };
                    let r = f(&mut state, j);
                    out.lock().unwrap()[i] = Some(r);
                }
            });
        }
    });
    out.into_inner().unwrap().into_iter().map(|r| r.expect("every job ran")).collect()
}

/// What one oracle episode gives: its samples, or why it gives none.
enum Demo {
    Samples(Vec<Sample>),
    /// The oracle did not succeed (VIMA-Bench keeps successful demonstrations only).
    OracleFailed,
    /// An input does not fit the model's limits (object tokens, prompt length).
    TooLarge,
}

/// The samples of one oracle episode, their action targets for `head`.
fn demo_samples(vocab: &Vocab, spec: &VimaSpec, head: HeadKind) -> Result<Demo, String> {
    let task = VimaInstance::new(spec).map_err(|e| e.to_string())?;
    let mut rec = Recorder { oracle: OraclePolicy::new(), goals: Vec::new() };
    let ep = run_vima_episode(spec, &mut rec, &mut |_| {}).map_err(|e| e.to_string())?;
    if !ep.success {
        return Ok(Demo::OracleFailed);
    }
    let cfg = vima_config_with(Method::Istar, ModelSize::Tiny, head);
    let first = &ep.steps.first().ok_or("an episode without primitives")?.observation;
    let Some(subtasks) = subtask_list(vocab, &task, first) else { return Ok(Demo::TooLarge) };
    let samples: Vec<Sample> = ep
        .steps
        .iter()
        .zip(&rec.goals)
        .map(|(step, goal)| {
            let obs = &step.observation;
            let input = encode(vocab, &task.prompt, obs).map_err(|e| format!("{} seed {}: {e}", spec.task, spec.seed))?;
            let action = match head {
                HeadKind::Pointer => pointer_targets(&cfg, &step.primitive, &input, obs.overhead.len())
                    .ok_or_else(|| format!("{} seed {}: no object token to point at", spec.task, spec.seed))?,
                _ => primitive_bins(&cfg, &step.primitive),
            };
            Ok(Sample {
                input,
                action: ActionTarget::Bins(action),
                subprompt: goal_subprompt(vocab, &task, goal, obs).ok_or("a goal about an object not in view")?,
                node: slot_of(obs, goal.object()).ok_or("a goal about an object not in view")?,
                subtasks: subtasks.clone(),
                label: 0,
                label_correct: true,
            })
        })
        .collect::<Result<_, String>>()?;
    let inputs: Vec<_> = samples.iter().map(|s| s.input.clone()).collect();
    if crate::model::tensors::validate_batch(&cfg, &inputs).is_err() {
        return Ok(Demo::TooLarge);
    }
    Ok(Demo::Samples(samples))
}

/// Oracle demonstrations of the training split: `per_task` episodes of each task, from the
/// master seed, with action targets for `head` (VIMA's bins or the pointer head's). Returns the
/// dataset and how many episodes were left out (the oracle failed, or an input exceeded the
/// model's limits).
pub fn collect(tasks: &[VimaTask], per_task: usize, seed: u64, threads: usize, head: HeadKind) -> Result<(Dataset, usize), String> {
    let mut specs = Vec::new();
    for t in tasks {
        specs.extend(episodes(Split::Train, *t, seed, per_task).map_err(|e| e.to_string())?);
    }
    let runs = parallel(&specs, threads, &vima_vocab, &|vocab, s: &VimaSpec| demo_samples(vocab, s, head));
    let mut ds = Dataset::default();
    let mut failed = 0;
    for r in runs {
        match r? {
            Demo::Samples(samples) if !samples.is_empty() => {
                let a = ds.samples.len();
                ds.samples.extend(samples);
                ds.episodes.push((a, ds.samples.len()));
            }
            Demo::Samples(_) | Demo::OracleFailed | Demo::TooLarge => failed += 1,
        }
    }
    ds.report.episodes = ds.episodes.len();
    ds.report.queries = ds.samples.len();
    ds.report.failed_demos = failed;
    Ok((ds, failed))
}

/// One evaluated episode.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct VimaResult {
    pub task: VimaTask,
    pub level: Level,
    pub seed: u64,
    pub success: bool,
    /// Primitives the policy took, of the horizon.
    pub steps: usize,
    pub horizon: usize,
    /// Goal stages reached, of the task's.
    pub reached: usize,
    pub stages: usize,
    /// An input the model refused (the episode counts as failed).
    pub error: Option<String>,
    /// Primitives whose grasp closed on nothing (the pick pose missed every object).
    #[serde(default)]
    pub empty_picks: usize,
    /// Queries whose read-back subprompt named the goal the oracle would act on next, of the
    /// queries (methods with a projector).
    #[serde(default)]
    pub subtask_correct: Option<(usize, usize)>,
}

/// A model policy whose read-back is scored against the oracle's next goal; with `teacher`,
/// that goal's subprompt is also fed to an Enc-Dec projector as teacher forcing.
struct Scored {
    policy: ModelVimaPolicy,
    oracle: OraclePolicy,
    vocab: Vocab,
    /// The stages of the episode's task.
    stages: usize,
    teacher: bool,
    correct: usize,
    total: usize,
}

impl VimaPolicy for Scored {
    fn reset(&mut self, prompt: &MultiPrompt, first: &Observation, scene: VimaScene<'_>) -> Result<(), PolicyError> {
        self.stages = scene.task.stages.len();
        (self.correct, self.total) = (0, 0);
        self.oracle.reset(prompt, first, scene)?;
        self.policy.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
        self.oracle.last_goal = None;
        self.oracle.act(obs, scene)?;
        let next = self.oracle.last_goal.clone();
        if self.teacher {
            self.policy.teacher = next.as_ref().and_then(|g| goal_subprompt(&self.vocab, scene.task, g, obs));
        }
        let p = self.policy.act(obs, scene)?;
        if let Some(said) = &self.policy.read_back {
            self.total += 1;
            self.correct += (next.as_ref() == Some(said)) as usize;
        }
        Ok(p)
    }
}

/// Evaluates a weight file on `episodes` seeded episodes of every task of each level; with
/// `teacher`, an Enc-Dec projector is teacher-forced with the oracle's next subtask (a
/// diagnostic: does the policy use its subprompts when they are the ones it trained on?).
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    weights: &[u8],
    levels: &[Level],
    tasks: Option<&[VimaTask]>,
    per_task: usize,
    seed: u64,
    threads: usize,
    teacher: bool,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<VimaResult>, String> {
    let device = Device::flex();
    ModelVimaPolicy::from_bytes(weights, &device)?;
    let mut jobs: Vec<(Level, VimaSpec)> = Vec::new();
    for l in levels {
        for t in l.tasks().iter().filter(|t| tasks.is_none_or(|ts| ts.contains(t))) {
            for s in episodes(Split::Eval(*l), *t, seed, per_task).map_err(|e| e.to_string())? {
                jobs.push((*l, s));
            }
        }
    }
    let done = AtomicUsize::new(0);
    // One policy per worker, reset at every episode (the weights are parsed once per worker).
    let init = || -> Result<Scored, String> {
        let policy = ModelVimaPolicy::from_bytes(weights, &device)?;
        Ok(Scored { policy, oracle: OraclePolicy::new(), vocab: vima_vocab(), stages: 0, teacher, correct: 0, total: 0 })
    };
    let one = |scored: &mut Result<Scored, String>, (level, spec): &(Level, VimaSpec)| -> Result<VimaResult, String> {
        let scored = scored.as_mut().map_err(|e| e.clone())?;
        let ep = run_vima_episode(spec, scored, &mut |_| {}).map_err(|e| e.to_string())?;
        progress(done.fetch_add(1, Ordering::SeqCst) + 1, jobs.len());
        Ok(VimaResult {
            task: spec.task,
            level: *level,
            seed: spec.seed,
            success: ep.success,
            steps: ep.steps.len(),
            horizon: ep.horizon,
            reached: ep.progress.reached,
            stages: scored.stages,
            error: ep.error.clone(),
            empty_picks: ep.steps.iter().filter(|s| s.picked.is_none()).count(),
            subtask_correct: (scored.total > 0).then_some((scored.correct, scored.total)),
        })
    };
    parallel(&jobs, threads, &init, &one).into_iter().collect()
}

/// One row of the paper's Table 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Row {
    /// Short name (folder and `--rows`).
    pub id: &'static str,
    /// As in the paper's table.
    pub label: &'static str,
    pub method: Method,
    pub size: ModelSize,
    pub projector: ProjectorKind,
}

/// The rows: the paper's Table 1 (VIMA at two sizes, the stacked baseline, the three
/// ablations, iSTAR) and the Enc-Dec projector of its projector comparison.
pub const ROWS: [Row; 8] = [
    Row { id: "vima-small", label: "VIMA-Small (goal)", method: Method::Goal, size: ModelSize::Small, projector: ProjectorKind::Enc },
    Row { id: "vima-large", label: "VIMA-Large (goal)", method: Method::Goal, size: ModelSize::Large, projector: ProjectorKind::Enc },
    Row { id: "stacked", label: "Stacked", method: Method::Stacked, size: ModelSize::Small, projector: ProjectorKind::Enc },
    Row { id: "no-graph", label: "w/o Graph", method: Method::NoGraph, size: ModelSize::Small, projector: ProjectorKind::Enc },
    Row { id: "no-align", label: "w/o Concept Alignment", method: Method::NoAlign, size: ModelSize::Small, projector: ProjectorKind::Enc },
    Row { id: "no-entropy", label: "w/o Order Entropy", method: Method::NoEntropy, size: ModelSize::Small, projector: ProjectorKind::Enc },
    Row { id: "istar", label: "iSTAR (Enc)", method: Method::Istar, size: ModelSize::Small, projector: ProjectorKind::Enc },
    Row { id: "istar-encdec", label: "iSTAR (Enc-Dec)", method: Method::Istar, size: ModelSize::Small, projector: ProjectorKind::EncDec },
];

/// Everything that decides the table's experiment.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TableConfig {
    pub rows: Vec<String>,
    pub tasks: Vec<VimaTask>,
    /// Oracle demonstrations per training task.
    pub demos_per_task: usize,
    /// Evaluation episodes per task and level.
    pub eval_per_task: usize,
    pub levels: Vec<Level>,
    pub steps: usize,
    pub lanes: usize,
    pub lr: f64,
    /// Seed of the splits (demonstrations and evaluation scenes).
    pub data_seed: u64,
    /// Seed of the initialisation and the episode order.
    pub train_seed: u64,
    /// Use tiny models instead of the rows' sizes (the test's reduced version).
    pub tiny: bool,
    pub threads: usize,
    /// Gaussian smoothing of the absolute-bin head's targets, in bins ([`IstarConfig::bin_sigma`];
    /// 0 = VIMA's one-hot targets).
    ///
    /// [`IstarConfig::bin_sigma`]: crate::model::IstarConfig::bin_sigma
    #[serde(default)]
    pub bin_sigma: f32,
    /// L2 weight decay of every row's training ([`TrainConfig::weight_decay`]; 0 = none).
    #[serde(default)]
    pub weight_decay: f64,
    /// Every row with the pointer head ([`HeadKind::Pointer`], a documented deviation from
    /// VIMA's) instead of VIMA's absolute bins; the demonstrations' targets follow.
    #[serde(default)]
    pub pointer: bool,
    /// Weight of the pad target on the projected subprompt's tokens past the true subtask
    /// ([`TrainConfig::w_pad`]), the real-world recipe's choice for the tail the policy reads;
    /// 0 leaves it unsupervised, as the first table did.
    #[serde(default)]
    pub w_pad: f64,
    /// Master seed of the evaluation episodes where it differs from `data_seed` (the seed
    /// discipline: validation from 500,000, test from 1,000,000); `None`: `data_seed`, as the
    /// first table.
    #[serde(default)]
    pub eval_seed: Option<u64>,
}

impl TableConfig {
    pub fn validate(&self) -> Result<Vec<Row>, String> {
        let rows: Vec<Row> = self
            .rows
            .iter()
            .map(|r| {
                ROWS.iter()
                    .copied()
                    .find(|x| x.id == r)
                    .ok_or_else(|| format!("unknown row '{r}' (known: {})", ROWS.iter().map(|x| x.id).collect::<Vec<_>>().join(", ")))
            })
            .collect::<Result<_, _>>()?;
        if rows.is_empty() || self.levels.is_empty() || self.demos_per_task == 0 || self.eval_per_task == 0 {
            return Err("need at least one row, one level, one demonstration and one evaluation episode per task".into());
        }
        if let Some(t) = self.tasks.iter().find(|t| t.held_out()) {
            return Err(format!("{t} is one of L4's held-out templates: it cannot be trained on"));
        }
        if self.tasks.is_empty() {
            return Err("no training tasks".into());
        }
        Ok(rows)
    }

    /// The training configuration of a row.
    pub fn train_config(&self, row: &Row) -> TrainConfig {
        let mut c = TrainConfig::new(row.method, if self.tiny { ModelSize::Tiny } else { row.size }, self.train_seed);
        c.suite = Suite::Vima;
        c.projector = row.projector;
        // Table 1 compares two whole backbone instances (iSTAR on VIMA-Small, Stacked).
        c.shared_trunk = false;
        c.narrow_prompt = false;
        c.steps = self.steps;
        c.lanes = self.lanes;
        // The table's own recipe: one query per step, the policy always on the projected
        // subprompt, the tokens past it pulled to the pad target where `w_pad` > 0 (the
        // real-world recipe's other parts are not measured on this suite yet).
        c.bptt = 1;
        c.scheduled_sampling = 0.0;
        c.w_pad = self.w_pad;
        c.lr = self.lr;
        c.bin_sigma = self.bin_sigma;
        c.weight_decay = self.weight_decay;
        c.pointer_head = self.pointer;
        c.warmup = (self.steps / 10).clamp(1, 100);
        c.checkpoint_every = 0;
        c.log_every = (self.steps / 40).max(1);
        c
    }
}

/// A row's outcome.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RowResult {
    pub id: String,
    pub label: String,
    pub method: Method,
    pub size: ModelSize,
    pub projector: ProjectorKind,
    pub params: usize,
    pub train_seconds: f64,
    pub eval_seconds: f64,
    pub final_action_loss: Option<f64>,
    pub episodes: Vec<VimaResult>,
}

/// The experiment's JSON document.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TableReport {
    pub config: TableConfig,
    pub demos: usize,
    pub demo_queries: usize,
    /// Demonstrations left out (the oracle failed, or an input exceeded the model's limits).
    pub left_out: usize,
    pub demo_seconds: f64,
    pub rows: Vec<RowResult>,
    pub total_seconds: f64,
    /// The build that ran it, "release" or "debug": a debug build trains and plays several
    /// times slower, so its timings (and the steps a budget allows) are not the table's.
    #[serde(default)]
    pub build: String,
}

impl RowResult {
    fn rate(&self, f: &dyn Fn(&VimaResult) -> bool) -> Rate {
        let sel: Vec<&VimaResult> = self.episodes.iter().filter(|e| f(e)).collect();
        Rate::wilson(sel.iter().filter(|e| e.success).count(), sel.len())
    }
    /// Success at a level, pooled over its tasks.
    pub fn level(&self, l: Level) -> Rate {
        self.rate(&|e| e.level == l)
    }
    pub fn task(&self, l: Level, t: VimaTask) -> Rate {
        self.rate(&|e| e.level == l && e.task == t)
    }
    /// Primitives taken, over all episodes.
    pub fn primitives(&self) -> usize {
        self.episodes.iter().map(|e| e.steps).sum()
    }
    /// Primitives whose grasp closed on nothing.
    pub fn empty_grasps(&self) -> usize {
        self.episodes.iter().map(|e| e.empty_picks).sum()
    }
    /// Queries whose read-back named the oracle's next goal, pooled (methods with a projector).
    pub fn read_back(&self) -> Option<Rate> {
        let (k, t) = self.episodes.iter().filter_map(|e| e.subtask_correct).fold((0, 0), |(a, b), (k, t)| (a + k, b + t));
        (t > 0).then(|| Rate::wilson(k, t))
    }
    /// Episodes that stopped on an input the model refused.
    pub fn refused(&self) -> usize {
        self.episodes.iter().filter(|e| e.error.is_some()).count()
    }
}

/// Trains and evaluates every row into `out/<row>/`; a row whose `result.json` is there is
/// read back instead (so an interrupted run resumes row by row). `progress(row, what)`.
pub fn run_table(cfg: &TableConfig, out: &Path, progress: &mut dyn FnMut(&str, &str)) -> Result<TableReport, String> {
    let rows = cfg.validate()?;
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let t0 = Instant::now();
    progress("demos", "collecting oracle demonstrations");
    let head = if cfg.pointer { HeadKind::Pointer } else { HeadKind::Primitive };
    let (data, failed) = collect(&cfg.tasks, cfg.demos_per_task, cfg.data_seed, cfg.threads, head)?;
    let demo_seconds = t0.elapsed().as_secs_f64();
    let mut results = Vec::new();
    for row in &rows {
        let dir = out.join(row.id);
        let cached = dir.join("result.json");
        let tc = cfg.train_config(row);
        if let Ok(bytes) = std::fs::read(&cached) {
            let r: RowResult = serde_json::from_slice(&bytes).map_err(|e| format!("{}: {e}", cached.display()))?;
            let same = std::fs::read(dir.join("table-config.json")).ok().and_then(|b| serde_json::from_slice::<TableConfig>(&b).ok());
            if same.as_ref().is_some_and(|c| same_experiment(c, cfg)) {
                progress(row.id, "done before, read back");
                results.push(r);
                continue;
            }
        }
        let weights_path = dir.join(FINAL_WEIGHTS);
        let (train_seconds, final_action_loss) = match Trainer::finished(&dir, &tc) {
            Some(secs) => {
                progress(row.id, "trained before, evaluating again");
                let last = crate::train::metrics::MetricsLog::read_last(&dir);
                (secs, last.map(|r| r.action))
            }
            None => {
                progress(row.id, "training");
                let trainer = Trainer::new(tc, &data, &dir).map_err(|e| e.to_string())?;
                let summary = trainer.run(false, &mut |_| {}).map_err(|e| e.to_string())?;
                (summary.seconds, summary.final_record.map(|r| r.action))
            }
        };
        progress(row.id, "evaluating");
        let t = Instant::now();
        let weights = std::fs::read(&weights_path).map_err(|e| format!("{}: {e}", weights_path.display()))?;
        let params = crate::model::weights::from_bytes(&weights, &Device::flex(), None).map_err(|e| e.to_string())?.param_counts().total;
        let eval_seed = cfg.eval_seed.unwrap_or(cfg.data_seed);
        let episodes = evaluate(&weights, &cfg.levels, None, cfg.eval_per_task, eval_seed, cfg.threads, false, &|_, _| {})?;
        let r = RowResult {
            id: row.id.to_string(),
            label: row.label.to_string(),
            method: row.method,
            size: row.size,
            projector: row.projector,
            params,
            train_seconds,
            eval_seconds: t.elapsed().as_secs_f64(),
            final_action_loss,
            episodes,
        };
        std::fs::write(dir.join("table-config.json"), serde_json::to_vec_pretty(cfg).expect("serialises")).map_err(|e| e.to_string())?;
        std::fs::write(&cached, serde_json::to_vec(&r).expect("serialises")).map_err(|e| e.to_string())?;
        results.push(r);
    }
    Ok(TableReport {
        config: cfg.clone(),
        demos: data.episodes.len(),
        demo_queries: data.samples.len(),
        left_out: failed,
        demo_seconds,
        rows: results,
        total_seconds: t0.elapsed().as_secs_f64(),
        build: BUILD.into(),
    })
}

/// Which build this binary is: "debug" or "release".
pub const BUILD: &str = if cfg!(debug_assertions) { "debug" } else { "release" };

impl TableReport {
    /// The report's JSON document: the configuration, and per row its success per level and
    /// per task with intervals, the failure counts and the read-back accuracy (the episodes
    /// themselves stay in `<out>/<row>/result.json`).
    pub fn summary(&self) -> serde_json::Value {
        let rows: Vec<serde_json::Value> = self
            .rows
            .iter()
            .map(|r| {
                let levels: Vec<_> = self.config.levels.iter().map(|l| serde_json::json!({ "level": l.name(), "success": r.level(*l) })).collect();
                let tasks: Vec<_> = self
                    .config
                    .levels
                    .iter()
                    .flat_map(|l| l.tasks().iter().map(move |t| (*l, *t)))
                    .map(|(l, t)| serde_json::json!({ "level": l.name(), "task": t.name(), "success": r.task(l, t), "paper_vima_small_istar": paper_per_task(l, t) }))
                    .collect();
                serde_json::json!({
                    "id": r.id, "label": r.label, "method": r.method.name(), "size": r.size.name(),
                    "projector": format!("{:?}", r.projector), "params": r.params,
                    "train_seconds": r.train_seconds, "eval_seconds": r.eval_seconds,
                    "final_action_loss": r.final_action_loss, "episodes": r.episodes.len(),
                    "levels": levels, "tasks": tasks,
                    "primitives": r.primitives(), "empty_grasps": r.empty_grasps(),
                    "read_back": r.read_back(), "refused_inputs": r.refused(),
                    "paper_table1": PAPER_TABLE1.iter().find(|(id, _)| *id == r.id).map(|p| p.1),
                })
            })
            .collect();
        serde_json::json!({
            "command": "vima table", "config": self.config, "demos": self.demos, "demo_queries": self.demo_queries,
            "left_out_demos": self.left_out, "demo_seconds": self.demo_seconds, "total_seconds": self.total_seconds,
            "rows": rows,
        })
    }
}

/// Two configurations train and evaluate a row the same way (the row list and threads may differ).
fn same_experiment(a: &TableConfig, b: &TableConfig) -> bool {
    let norm = |c: &TableConfig| TableConfig { rows: vec![], threads: 0, ..c.clone() };
    norm(a) == norm(b)
}

fn pct(r: &Rate) -> String {
    if r.n == 0 {
        return "–".into();
    }
    format!("{:.1} [{:.0}, {:.0}]", 100.0 * r.rate, 100.0 * r.lo, 100.0 * r.hi)
}

/// The paper's Table 1 (VIMA-Bench success %, L1 / L2 / L3 / L4; `tab:l1_l4` in
/// `../shared/paper/istar-paper.tex`), for the side-by-side comparison.
pub const PAPER_TABLE1: [(&str, [f64; 4]); 7] = [
    ("vima-small", [72.4, 73.8, 71.1, 35.0]),
    ("vima-large", [73.9, 74.5, 72.0, 59.0]),
    ("stacked", [72.4, 73.6, 72.4, 34.0]),
    ("no-graph", [74.8, 76.0, 74.9, 37.7]),
    ("no-align", [77.8, 77.5, 77.0, 40.0]),
    ("no-entropy", [76.4, 77.6, 76.3, 42.7]),
    ("istar", [78.6, 79.2, 78.3, 44.3]),
];

/// The paper's projector comparison on L1 (`tab:l1_projector`, average success %).
pub const PAPER_PROJECTORS_L1: [(&str, f64); 2] = [("istar-encdec", 72.3), ("istar", 74.8)];

/// The paper's per-task success (%, appendix tables `tab:l1_transpose` … `tab:l4_transpose`)
/// of VIMA (Small) and iSTAR: for the seen tasks at L1, L2, L3; for L4's tasks at L4.
const PAPER_PER_TASK: [(&str, [[f64; 2]; 3]); 15] = [
    ("visual_manipulation", [[100.0, 100.0], [100.0, 100.0], [99.0, 100.0]]),
    ("scene_understanding", [[100.0, 100.0], [100.0, 100.0], [98.0, 100.0]]),
    ("rotate", [[100.0, 100.0], [100.0, 100.0], [100.0, 100.0]]),
    ("rearrange", [[73.0, 81.0], [74.0, 85.0], [69.0, 79.0]]),
    ("rearrange_then_restore", [[16.0, 22.0], [16.0, 24.0], [16.0, 28.0]]),
    ("novel_adj", [[99.0, 100.0], [99.0, 100.0], [98.0, 100.0]]),
    ("novel_noun", [[99.0, 100.0], [100.0, 100.0], [99.0, 100.0]]),
    ("twist", [[9.0, 23.0], [9.0, 24.0], [17.0, 27.0]]),
    ("follow_order", [[75.0, 87.0], [81.0, 94.0], [80.0, 96.0]]),
    ("same_shape", [[95.0, 99.0], [98.0, 100.0], [95.0, 100.0]]),
    ("manipulate_old_neighbor", [[43.0, 50.0], [48.0, 50.0], [46.0, 55.0]]),
    ("pick_in_order_then_restore", [[61.0, 68.0], [61.0, 73.0], [36.0, 55.0]]),
    ("novel_adj_and_noun", [[10.0, 24.0], [f64::NAN; 2], [f64::NAN; 2]]),
    ("follow_motion", [[0.0, 6.0], [f64::NAN; 2], [f64::NAN; 2]]),
    ("same_texture", [[95.0, 100.0], [f64::NAN; 2], [f64::NAN; 2]]),
];

/// The paper's (VIMA-Small, iSTAR) success on a task at a level, %.
pub fn paper_per_task(level: Level, task: VimaTask) -> Option<[f64; 2]> {
    let (_, v) = PAPER_PER_TASK.iter().find(|(n, _)| *n == task.name())?;
    let k = match level {
        Level::L4 => 0,
        l => l as usize,
    };
    Some(v[k]).filter(|x| !x[0].is_nan())
}

/// The markdown report: the L1–L4 table, the paper's beside it, per-task tables, Enc vs Enc-Dec.
pub fn markdown(rep: &TableReport, command: &str) -> String {
    let mut s = String::new();
    let c = &rep.config;
    let row_seconds: f64 = rep.rows.iter().map(|r| r.train_seconds + r.eval_seconds).sum();
    s.push_str("# VIMA-style suite: the paper's Table 1 re-run\n\n");
    s.push_str(&format!("Produced by:\n\n```\n{command}\n```\n\n"));
    if rep.build == "debug" {
        s.push_str("**This table was made by a debug build**: its times are several times a release build's, and are not comparable with other tables'.\n\n");
    }
    if c.pointer {
        s.push_str("Action head: **the pointer head** (a documented deviation from VIMA's): each pose points at an object token (the scene's or a prompt image's) and adds an offset and a heading in bins (`HeadKind::Pointer`).\n\n");
    } else {
        s.push_str("Action head: VIMA's absolute position and heading bins (`HeadKind::Primitive`).\n\n");
    }
    if c.bin_sigma > 0.0 {
        s.push_str(&format!("Bin targets: Gaussian-smoothed, σ = {} bins (headings wrap around).\n\n", c.bin_sigma));
    }
    if c.w_pad > 0.0 {
        s.push_str(&format!("Subprompt tail: the projected tokens past the true subtask are pulled to the pad target (weight {}), as the real-world recipe does.\n\n", c.w_pad));
    }
    s.push_str(&format!(
        "Training: {} oracle demonstrations ({} per task of the {} training tasks, {} primitives; {} left out: the oracle failed or an input exceeded the model's limits), {} optimizer steps at batch {} per row{}. Evaluation: {} episodes per task and level, seeds from `vima::tasks::episodes(level, task, {}, n)`. Time: the rows' training and evaluation add up to {:.0} s ({:.1} h); collecting the demonstrations took {:.0} s with {} threads.\n\n",
        rep.demos, c.demos_per_task, c.tasks.len(), rep.demo_queries, rep.left_out, c.steps, c.lanes,
        if c.tiny { ", tiny models" } else { "" }, c.eval_per_task, c.eval_seed.unwrap_or(c.data_seed), row_seconds, row_seconds / 3600.0, rep.demo_seconds, c.threads
    ));
    s.push_str("## Success rate (%) per level, pooled over tasks, with 95% Wilson intervals\n\n| Method | params | L1 | L2 | L3 | L4 | train s | eval s |\n|---|---|---|---|---|---|---|---|\n");
    for r in &rep.rows {
        s.push_str(&format!("| {} | {:.2}M |", r.label, r.params as f64 / 1e6));
        for l in Level::ALL {
            s.push_str(&format!(" {} |", pct(&r.level(l))));
        }
        s.push_str(&format!(" {:.0} | {:.0} |\n", r.train_seconds, r.eval_seconds));
    }
    s.push_str(
        "\n## Side by side with the paper's Table 1 (success %, ours / paper)\n\n| Method | L1 | L2 | L3 | L4 |\n|---|---|---|---|---|\n",
    );
    for r in &rep.rows {
        let Some((_, paper)) = PAPER_TABLE1.iter().find(|(id, _)| *id == r.id) else { continue };
        s.push_str(&format!("| {} |", r.label));
        for (k, l) in Level::ALL.iter().enumerate() {
            let ours = r.level(*l);
            let o = if ours.n == 0 { "–".to_string() } else { format!("{:.1}", 100.0 * ours.rate) };
            s.push_str(&format!(" {o} / {:.1} |", paper[k]));
        }
        s.push('\n');
    }
    for l in Level::ALL {
        if !c.levels.contains(&l) {
            continue;
        }
        s.push_str(&format!("\n## {} per task (success %, 95% Wilson interval)\n\n| Task |", l.name()));
        for r in &rep.rows {
            s.push_str(&format!(" {} |", r.id));
        }
        s.push_str(" paper: VIMA-Small / iSTAR |\n|---|");
        for _ in &rep.rows {
            s.push_str("---|");
        }
        s.push_str("---|\n");
        for t in l.tasks() {
            s.push_str(&format!("| {} |", t.name()));
            for r in &rep.rows {
                s.push_str(&format!(" {} |", pct(&r.task(l, *t))));
            }
            let paper = paper_per_task(l, *t).map(|[a, b]| format!("{a:.0} / {b:.0}")).unwrap_or_default();
            s.push_str(&format!(" {paper} |\n"));
        }
    }
    s.push_str("\n## Failure modes and read-back, pooled over levels\n\n| Method | episodes | primitives per episode (horizon) | primitives that grasped nothing | episodes that reached at least one stage | read-back names the oracle's next goal | refused inputs |\n|---|---|---|---|---|---|---|\n");
    for r in &rep.rows {
        let n = r.episodes.len().max(1) as f64;
        let prims = r.primitives();
        let horizon: usize = r.episodes.iter().map(|e| e.horizon).sum();
        let some_stage = r.episodes.iter().filter(|e| e.reached > 0).count();
        let read = r.read_back().map(|x| pct(&x)).unwrap_or_else(|| "n/a (no projector)".into());
        s.push_str(&format!(
            "| {} | {} | {:.2} ({:.2}) | {:.1}% | {:.1}% | {read} | {} |\n",
            r.label,
            r.episodes.len(),
            prims as f64 / n,
            horizon as f64 / n,
            100.0 * r.empty_grasps() as f64 / prims.max(1) as f64,
            100.0 * some_stage as f64 / n,
            r.refused()
        ));
    }
    let enc = rep.rows.iter().find(|r| r.id == "istar");
    let dec = rep.rows.iter().find(|r| r.id == "istar-encdec");
    if let (Some(e), Some(d)) = (enc, dec) {
        s.push_str("\n## Projector: Enc vs Enc-Dec (the paper's projector comparison)\n\n| Projector | params | L1 | L2 | L3 | L4 | paper, L1 |\n|---|---|---|---|---|---|---|\n");
        for r in [e, d] {
            s.push_str(&format!("| {} | {:.2}M |", r.label, r.params as f64 / 1e6));
            for l in Level::ALL {
                s.push_str(&format!(" {} |", pct(&r.level(l))));
            }
            let paper = PAPER_PROJECTORS_L1.iter().find(|(id, _)| *id == r.id).map(|p| p.1).unwrap_or(f64::NAN);
            s.push_str(&format!(" {paper:.1} |\n"));
        }
    }
    s
}
