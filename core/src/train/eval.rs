//! Closed-loop evaluation in the simulator on held-out seeds, and its report: success rates
//! per variant with 95% confidence intervals (the paper's real-world table), the staged score
//! by initial lid state (its breakdown table), read-back subtask accuracy and redundant opens.
use crate::agent::ModelPolicy;
use crate::model::weights;
use crate::model::Method;
use crate::prelude::*;
use crate::robot::observation::Observation;
use crate::sim::episode::{run_episode, Decision, EpisodeConfig, ExpertPolicy, Policy, PolicyError, SimScene};
use crate::sim::tasks::{Subtask, Task, TaskSpec, Variant};
use crate::sim::world::World;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Evaluation seeds start here; demonstrations use seeds from 0, far below.
pub const EVAL_SEED_BASE: u64 = 1_000_000;

/// What to evaluate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalConfig {
    pub variants: Vec<Variant>,
    /// Episodes per variant.
    pub episodes: usize,
    /// Seed of the first episode of each variant (`base + i`).
    pub seed_base: u64,
    /// Horizon: the expert's number of chunks on the same seed plus this many.
    pub extra_chunks: usize,
    /// Actions of each chunk executed before the next query ([`EpisodeConfig::execute`]).
    #[serde(default = "crate::sim::episode::whole_chunk")]
    pub execute: usize,
    /// A diagnostic: the action policy of a method with a projector reads the true subprompt
    /// of the subtask the scene needs next instead of its projected one
    /// ([`ModelPolicy::set_oracle_subprompt`]); the other methods are evaluated as usual.
    #[serde(default)]
    pub oracle_subprompt: bool,
    /// A typed goal prompt played instead of each variant's own ([`fill_prompt`]'s
    /// placeholders `{object}`, `{target}`, `{container}` and `{lid}` are filled from each
    /// scene), so that the effect of a paraphrase on success is measured. A prompt the scene's
    /// objects cannot resolve ends that episode with a policy error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prompt: Option<String>,
    /// The policies' observations as a detector gives them ([`EpisodeConfig::perception`]);
    /// exact when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perception: Option<crate::sim::observation::Perception>,
    /// Worker threads.
    pub threads: usize,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            variants: Variant::ALL.to_vec(),
            episodes: 50,
            seed_base: EVAL_SEED_BASE,
            extra_chunks: 8,
            execute: crate::robot::chunk::CHUNK_LEN,
            oracle_subprompt: false,
            prompt: None,
            perception: None,
            threads: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        }
    }
}

/// One evaluated episode.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EpisodeResult {
    pub variant: Variant,
    pub seed: u64,
    pub success: bool,
    pub stages: [u32; 4],
    pub redundant_opens: u32,
    pub chunks: usize,
    pub expert_chunks: usize,
    /// Queries whose read-back subprompt named the subtask the scene needed next, of all
    /// queries (methods with a projector).
    pub subtask_correct: Option<(u32, u32)>,
    /// A horizon or relational task's subtasks done of the `T` it needs (`None` for the suite's variants).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub progress: Option<(u32, u32)>,
    /// A relational task's left-out objects in the container at the end (`None` elsewhere).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrong_in: Option<u32>,
    /// The policy's error, when one ended the episode (it then counts as a failure).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_error: Option<String>,
}

/// Seconds of slack over the expert's time per subtask of a horizon task (where that exceeds
/// [`EvalConfig::extra_chunks`]): `horizon-6` gets 24 s, the suite's tasks and `horizon-1`,
/// `horizon-2` the 8 s of the default.
pub const HORIZON_EXTRA_PER_SUBTASK: usize = 4;

/// Wraps a model policy and scores its read-back against the subtask the scene needs next.
struct Scored {
    inner: ModelPolicy,
    plan: Vec<Subtask>,
    texts: Vec<String>,
    correct: u32,
    total: u32,
    /// Feed the policy the true next subtask's subprompt ([`EvalConfig::oracle_subprompt`]).
    oracle: bool,
    /// [`EvalConfig::prompt`].
    prompt: Option<String>,
}

/// A typed prompt for one scene: `{object}` (the object moved; the source cup of a pour),
/// `{target}` (what it goes on or into), `{container}` and `{lid}` become the scene's names
/// ("the red cube"). A placeholder the task has no object for is an error.
pub fn fill_prompt(template: &str, task: &Task, world: &World) -> Result<String, String> {
    let mut out = template.to_string();
    for (key, id) in [("{object}", task.object), ("{target}", task.target), ("{container}", task.container), ("{lid}", task.lid)] {
        if !out.contains(key) {
            continue;
        }
        let name = id.and_then(|id| world.body(id)).map(|b| b.desc.name());
        let Some(name) = name else {
            return Err(format!("the prompt names {key}, which {} has not", task.spec.variant));
        };
        out = out.replace(key, &name);
    }
    if let Some(k) = out.find('{') {
        let rest: String = out[k..].chars().take_while(|c| *c != '}').chain(Some('}')).collect();
        return Err(format!("unknown placeholder {rest} in the prompt (known: {{object}}, {{target}}, {{container}}, {{lid}})"));
    }
    Ok(out)
}

impl Policy<SimScene> for Scored {
    fn reset(&mut self, prompt: &str, first: &Observation, scene: &SimScene) -> Result<(), PolicyError> {
        let (task, world) = (scene.task(), scene.world());
        self.plan = task.plan(world);
        self.texts = self.plan.iter().map(|s| s.prompt.text(world)).collect();
        match &self.prompt {
            Some(template) => {
                let text = fill_prompt(template, task, world).map_err(PolicyError)?;
                self.inner.reset(&text, first, scene)
            }
            None => self.inner.reset(prompt, first, scene),
        }
    }
    fn act(&mut self, obs: &Observation, scene: &SimScene) -> Result<Option<Decision>, PolicyError> {
        let (task, world) = (scene.task(), scene.world());
        let next = self.plan.iter().position(|s| !task.subtask_done(world, s));
        let truth = next.or(self.plan.len().checked_sub(1)).map(|i| self.texts[i].clone());
        if self.oracle {
            let tokens = self
                .inner
                .episode_prompt()
                .and_then(|p| p.candidates.iter().find(|(_, t)| Some(t) == truth.as_ref()).map(|(k, _)| k.clone()));
            self.inner.set_oracle_subprompt(tokens);
        }
        let d = self.inner.act(obs, scene)?;
        if let Some(insight) = self.inner.last_insight() {
            if let Some(said) = &insight.subprompt {
                self.total += 1;
                self.correct += (truth.as_ref() == Some(said)) as u32;
            }
        }
        Ok(d)
    }
}

/// Evaluates one weight file; results in (variant, seed) order.
pub fn evaluate(weights_bytes: &[u8], cfg: &EvalConfig, progress: &(dyn Fn(usize, usize) + Sync)) -> Result<Vec<EpisodeResult>, String> {
    let device = Device::flex();
    // Refuse a bad file before starting threads.
    let model = weights::from_bytes(weights_bytes, &device, None).map_err(|e| e.to_string())?;
    // A variant whose goals use words the model has no embeddings for (a suite model on the
    // relational family) is refused here, not episode by episode.
    let known = crate::data::vocab::Vocab::for_model(model.cfg.vocab_size);
    for v in &cfg.variants {
        let task = Task::new(&TaskSpec::new(*v, cfg.seed_base)).map_err(|e| e.to_string())?;
        let world = task.build().map_err(|e| e.to_string())?;
        crate::agent::EpisodePrompt::of_task(&known, &task, &world).map_err(|e| {
            format!(
                "variant {v}: {e}; these weights know {} words (models trained on the relational family know its words)",
                model.cfg.vocab_size
            )
        })?;
    }
    // A typed prompt that cannot play the first scene of a variant is refused here, whole.
    if let Some(template) = &cfg.prompt {
        let vocab = crate::data::vocab::Vocab::for_model(model.cfg.vocab_size);
        for v in &cfg.variants {
            let task = Task::new(&TaskSpec::new(*v, cfg.seed_base)).map_err(|e| e.to_string())?;
            let world = task.build().map_err(|e| e.to_string())?;
            let text = fill_prompt(template, &task, &world)?;
            crate::agent::EpisodePrompt::of_text(&vocab, &text, &Observation::of(&world))
                .map_err(|e| format!("--prompt \"{text}\" on {v} seed {}: {e}", cfg.seed_base))?;
        }
    }
    let jobs: Vec<(Variant, u64)> =
        cfg.variants.iter().flat_map(|v| (0..cfg.episodes).map(move |i| (*v, cfg.seed_base + i as u64))).collect();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<EpisodeResult, String>>>> = Mutex::new(vec![None; jobs.len()]);
    std::thread::scope(|s| {
        for _ in 0..cfg.threads.max(1) {
            s.spawn(|| {
                let mut policy = match ModelPolicy::from_bytes(weights_bytes, &device) {
                    Ok(p) => Scored {
                        inner: p,
                        plan: vec![],
                        texts: vec![],
                        correct: 0,
                        total: 0,
                        oracle: cfg.oracle_subprompt,
                        prompt: cfg.prompt.clone(),
                    },
                    Err(_) => return,
                };
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&(variant, seed)) = jobs.get(i) else { break };
                    let r = one(&mut policy, variant, seed, cfg);
                    results.lock().unwrap()[i] = Some(r);
                    progress(done.fetch_add(1, Ordering::SeqCst) + 1, jobs.len());
                }
            });
        }
    });
    results.into_inner().unwrap().into_iter().map(|r| r.unwrap_or_else(|| Err("worker failed".into()))).collect()
}

/// The limits of an evaluated episode: a horizon of the expert's chunks on the same seed plus
/// `extra`, stopping on success, `execute` actions per query. Also returns the expert's chunks.
pub fn episode_config(spec: &TaskSpec, extra: usize, execute: usize) -> Result<(EpisodeConfig, usize), String> {
    let expert = run_episode(spec, &mut ExpertPolicy::new(), &EpisodeConfig::for_variant(spec.variant), &mut |_, _| {})
        .map_err(|e| e.to_string())?;
    let cfg = EpisodeConfig { max_chunks: expert.queries.len() + extra, stop_on_success: true, execute, ..EpisodeConfig::default() };
    cfg.check()?;
    Ok((cfg, expert.queries.len()))
}

fn one(policy: &mut Scored, variant: Variant, seed: u64, eval: &EvalConfig) -> Result<EpisodeResult, String> {
    let spec = TaskSpec::new(variant, seed);
    // A horizon or relational task's slack grows with its subtasks, as the expert's own time does.
    let extra = variant.subtask_bound().map_or(eval.extra_chunks, |t| eval.extra_chunks.max(HORIZON_EXTRA_PER_SUBTASK * t));
    let (mut cfg, expert_chunks) = episode_config(&spec, extra, eval.execute)?;
    cfg.perception = eval.perception;
    cfg.check()?;
    policy.correct = 0;
    policy.total = 0;
    let ep = run_episode(&spec, policy, &cfg, &mut |_, _| {}).map_err(|e| e.to_string())?;
    Ok(EpisodeResult {
        variant,
        seed,
        success: ep.success,
        stages: ep.score.stages,
        redundant_opens: ep.monitor.redundant_opens,
        chunks: ep.queries.len(),
        expert_chunks,
        subtask_correct: (policy.total > 0).then_some((policy.correct, policy.total)),
        progress: ep.progress,
        wrong_in: ep.wrong_in,
        policy_error: ep.error,
    })
}

/// A proportion with its Wilson 95% interval.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Rate {
    pub k: usize,
    pub n: usize,
    pub rate: f64,
    pub lo: f64,
    pub hi: f64,
}

impl Rate {
    pub fn wilson(k: usize, n: usize) -> Rate {
        if n == 0 {
            return Rate { k, n, rate: 0.0, lo: 0.0, hi: 0.0 };
        }
        let z = 1.959964f64;
        let (nf, p) = (n as f64, k as f64 / n as f64);
        let den = 1.0 + z * z / nf;
        let centre = (p + z * z / (2.0 * nf)) / den;
        let half = z * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt() / den;
        Rate { k, n, rate: p, lo: (centre - half).max(0.0), hi: (centre + half).min(1.0) }
    }
}

/// A mean with its normal 95% interval.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Mean {
    pub n: usize,
    pub mean: f64,
    pub half_width: f64,
}

impl Mean {
    pub fn of(xs: &[f64]) -> Mean {
        let (mean, sem) = mean_sem(xs);
        Mean { n: xs.len(), mean, half_width: 1.959964 * sem }
    }
}

/// The mean of `xs` and its standard error (sample variance over n − 1; 0 for fewer than two
/// values, and (0, 0) for none).
fn mean_sem(xs: &[f64]) -> (f64, f64) {
    let n = xs.len();
    if n == 0 {
        return (0.0, 0.0);
    }
    let m = xs.iter().sum::<f64>() / n as f64;
    let var = if n > 1 { xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1) as f64 } else { 0.0 };
    (m, (var / n as f64).sqrt())
}

/// Student's t quantile for a two-sided 95% interval with `df` degrees of freedom.
pub fn t95(df: usize) -> f64 {
    const T: [f64; 10] = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228];
    match df {
        0 => f64::INFINITY,
        1..=10 => T[df - 1],
        11..=20 => 2.145 - (df as f64 - 11.0) * (2.145 - 2.086) / 9.0,
        21..=30 => 2.080 - (df as f64 - 21.0) * (2.080 - 2.042) / 9.0,
        _ => 1.96,
    }
}

impl Mean {
    /// The mean of per-seed values with a t-interval over the seeds (the seeds' own spread;
    /// no interval from a single seed: `half_width` is then infinite).
    pub fn over_seeds(xs: &[f64]) -> Mean {
        let n = xs.len();
        let (mean, sem) = mean_sem(xs);
        let half_width = match n {
            0 => 0.0,
            1 => f64::INFINITY,
            _ => t95(n - 1) * sem,
        };
        Mean { n, mean, half_width }
    }
}

/// Which range of seeds an evaluation used (DEVELOPERS.md: training from 0, validation from
/// 500,000, test from 1,000,000).
pub fn seed_range(seed_base: u64) -> &'static str {
    match seed_base {
        EVAL_SEED_BASE.. => "test",
        VALIDATION_SEED_BASE.. => "validation",
        _ => "training",
    }
}

/// Validation seeds start here: every choice (steps, thresholds, the page's scene) is made on
/// them, never on the test seeds.
pub const VALIDATION_SEED_BASE: u64 = 500_000;

/// One method's results, over its training seeds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MethodReport {
    pub method: Method,
    /// The row's name in the tables: the method's, or the label its weights were given.
    #[serde(default)]
    pub label: String,
    /// Training seeds evaluated.
    pub seeds: Vec<u64>,
    /// Success per variant, pooled over seeds.
    pub success: Vec<(Variant, Rate)>,
    /// Success per family (the paper's table rows), pooled.
    pub families: Vec<(String, Rate)>,
    /// Average over variants (equal weight), with a normal interval.
    pub average: Mean,
    /// Average success of each training seed.
    pub per_seed_average: Vec<f64>,
    /// Success of each training seed per variant (the order of `success`).
    #[serde(default)]
    pub per_seed: Vec<Vec<f64>>,
    /// Average over variants: the mean over training seeds with a t-interval over seeds.
    #[serde(default)]
    pub seed_average: Option<Mean>,
    /// Per variant: the mean over training seeds with a t-interval over seeds.
    #[serde(default)]
    pub seed_success: Vec<(Variant, Mean)>,
    /// Staged score per stage for the staged variants: mean points with intervals.
    pub stages: Vec<(Variant, [Mean; 4], Mean)>,
    /// Read-back subtask accuracy over all queries.
    pub subtask_accuracy: Option<Rate>,
    /// Redundant opens per episode on the lid-open variants.
    pub redundant_opens: Option<Mean>,
    /// Episodes that a policy error ended (counted as failures), and the first such error.
    #[serde(default, skip_serializing_if = "PolicyErrors::none")]
    pub policy_errors: PolicyErrors,
}

/// Episodes of a method that ended because its policy failed.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct PolicyErrors {
    pub episodes: usize,
    /// The first error, as the policy said it (variant, seed and message).
    pub first: Option<(Variant, u64, String)>,
}

impl PolicyErrors {
    fn none(&self) -> bool {
        self.episodes == 0
    }
}

/// Aggregates the episodes of one method (one vector per training seed).
pub fn report(method: Method, seeds: &[u64], runs: &[Vec<EpisodeResult>]) -> MethodReport {
    let all: Vec<&EpisodeResult> = runs.iter().flatten().collect();
    let mut variants: Vec<Variant> = Vec::new();
    for r in &all {
        if !variants.contains(&r.variant) {
            variants.push(r.variant);
        }
    }
    let rate = |f: &dyn Fn(&EpisodeResult) -> bool| {
        let sel: Vec<&&EpisodeResult> = all.iter().filter(|r| f(r)).collect();
        Rate::wilson(sel.iter().filter(|r| r.success).count(), sel.len())
    };
    let success: Vec<(Variant, Rate)> = variants.iter().map(|v| (*v, rate(&|r| r.variant == *v))).collect();
    let mut families: Vec<(String, Rate)> = Vec::new();
    for v in &variants {
        let f = v.family();
        if !families.iter().any(|(n, _)| n == f) {
            families.push((f.to_string(), rate(&|r| r.variant.family() == f)));
        }
    }
    let nv = success.len().max(1) as f64;
    let mean = success.iter().map(|(_, r)| r.rate).sum::<f64>() / nv;
    let var = success.iter().map(|(_, r)| r.rate * (1.0 - r.rate) / r.n.max(1) as f64).sum::<f64>() / (nv * nv);
    let average = Mean { n: all.len(), mean, half_width: 1.959964 * var.sqrt() };
    let per_seed: Vec<Vec<f64>> = runs
        .iter()
        .map(|run| {
            variants
                .iter()
                .map(|v| {
                    let sel: Vec<&EpisodeResult> = run.iter().filter(|r| r.variant == *v).collect();
                    sel.iter().filter(|r| r.success).count() as f64 / sel.len().max(1) as f64
                })
                .collect()
        })
        .collect();
    let per_seed_average: Vec<f64> = per_seed.iter().map(|per| per.iter().sum::<f64>() / per.len().max(1) as f64).collect();
    let seed_success =
        variants.iter().enumerate().map(|(i, v)| (*v, Mean::over_seeds(&per_seed.iter().map(|p| p[i]).collect::<Vec<_>>()))).collect();
    let stages = variants
        .iter()
        .filter(|v| v.staged())
        .map(|v| {
            let sel: Vec<&&EpisodeResult> = all.iter().filter(|r| r.variant == *v).collect();
            let st: [Mean; 4] = core::array::from_fn(|k| Mean::of(&sel.iter().map(|r| r.stages[k] as f64).collect::<Vec<_>>()));
            let total = Mean::of(&sel.iter().map(|r| r.stages.iter().sum::<u32>() as f64).collect::<Vec<_>>());
            (*v, st, total)
        })
        .collect();
    let (c, t) = all.iter().filter_map(|r| r.subtask_correct).fold((0usize, 0usize), |(a, b), (c, t)| (a + c as usize, b + t as usize));
    let open: Vec<f64> =
        all.iter().filter(|r| r.variant.lid_open() == Some(true) && r.variant.staged()).map(|r| r.redundant_opens as f64).collect();
    let failed: Vec<&&EpisodeResult> = all.iter().filter(|r| r.policy_error.is_some()).collect();
    let policy_errors = PolicyErrors {
        episodes: failed.len(),
        first: failed.first().map(|r| (r.variant, r.seed, r.policy_error.clone().unwrap_or_default())),
    };
    MethodReport {
        method,
        label: method.name().to_string(),
        seeds: seeds.to_vec(),
        success,
        families,
        average,
        seed_average: Some(Mean::over_seeds(&per_seed_average)),
        per_seed_average,
        per_seed,
        seed_success,
        stages,
        subtask_accuracy: (t > 0).then(|| Rate::wilson(c, t)),
        redundant_opens: (!open.is_empty()).then(|| Mean::of(&open)),
        policy_errors,
    }
}

fn pct(r: &Rate) -> String {
    format!("{:.1} [{:.1}, {:.1}]", 100.0 * r.rate, 100.0 * r.lo, 100.0 * r.hi)
}

/// A table header: the first column, then one column per method.
fn header(s: &mut String, first: &str, reports: &[MethodReport]) {
    s.push_str(&format!("| {first} |"));
    for r in reports {
        s.push_str(&format!(" {} |", r.label));
    }
    s.push_str("\n|---|");
    for _ in reports {
        s.push_str("---|");
    }
    s.push('\n');
}

/// The markdown report.
pub fn markdown(reports: &[MethodReport], cfg: &EvalConfig, command: &str, notes: &str) -> String {
    let episodes = cfg.episodes;
    let mut s = String::new();
    s.push_str("# Real-world suite in simulation: goal-only vs subtask-concatenating vs iSTAR\n\n");
    s.push_str(&format!("Produced by:\n\n```\n{command}\n```\n\n"));
    s.push_str(&format!(
        "Seeds: {} seeds {}..{} per variant ({} episodes per variant and weight file).\n\n",
        seed_range(cfg.seed_base),
        cfg.seed_base,
        cfg.seed_base + episodes as u64,
        episodes
    ));
    if cfg.execute != crate::robot::chunk::CHUNK_LEN {
        s.push_str(&format!(
            "Execution: the first {} of each chunk's 25 actions, then the next query.

",
            cfg.execute
        ));
    }
    if let Some(p) = &cfg.prompt {
        s.push_str(&format!(
            "**Typed prompt:** every episode starts from \"{p}\" (placeholders filled from its scene) instead of its variant's own prompt.\n\n"
        ));
    }
    if cfg.oracle_subprompt {
        s.push_str("**Diagnostic, oracle subprompts:** the action policies of the methods with a projector read the true subprompt of the subtask the scene needs next, not their projected one.

");
    }
    s.push_str(notes);
    for r in reports.iter().filter(|r| r.policy_errors.episodes > 0) {
        let first = r.policy_errors.first.as_ref().map(|(v, seed, e)| format!(" The first, {v} seed {seed}: {e}")).unwrap_or_default();
        s.push_str(&format!(
            "\n**Policy errors:** {} episodes of {} ended because the policy could not answer; they count as failures.{first}\n",
            r.policy_errors.episodes, r.label
        ));
    }
    s.push_str(&format!(
        "\n## Success rate (%) per variant, {} episodes per variant and training seed, pooled; 95% Wilson intervals (these ignore the seeds' variance)\n\n",
        episodes
    ));
    header(&mut s, "Variant", reports);
    if let Some(first) = reports.first() {
        for (i, (v, _)) in first.success.iter().enumerate() {
            s.push_str(&format!("| {} |", v.name()));
            for r in reports {
                s.push_str(&format!(" {} |", r.success.get(i).map(|x| pct(&x.1)).unwrap_or_default()));
            }
            s.push('\n');
        }
        s.push_str("| **Average SR** |");
        for r in reports {
            s.push_str(&format!(" **{:.1}** ± {:.1} |", 100.0 * r.average.mean, 100.0 * r.average.half_width));
        }
        s.push_str("\n| per-seed averages |");
        for r in reports {
            let v: Vec<String> = r.per_seed_average.iter().map(|x| format!("{:.1}", 100.0 * x)).collect();
            s.push_str(&format!(" {} |", v.join(" / ")));
        }
        s.push_str("\n\n## Success rate (%) per variant: mean over training seeds ± 95% t-interval over seeds\n\n");
        s.push_str("The interval is over the training seeds (their spread), not over episodes; with one seed there is none (±∞). An ordering is called only where these intervals separate.\n\n");
        header(&mut s, "Variant", reports);
        let over = |m: &Mean| {
            if m.half_width.is_finite() {
                format!("{:.1} ± {:.1}", 100.0 * m.mean, 100.0 * m.half_width)
            } else {
                format!("{:.1} (1 seed)", 100.0 * m.mean)
            }
        };
        for (i, (v, _)) in first.success.iter().enumerate() {
            s.push_str(&format!("| {} |", v.name()));
            for r in reports {
                let cell = r.seed_success.get(i).map(|(_, m)| {
                    let per: Vec<String> = r.per_seed.iter().map(|p| format!("{:.0}", 100.0 * p[i])).collect();
                    format!("{} ({})", over(m), per.join(" / "))
                });
                s.push_str(&format!(" {} |", cell.unwrap_or_default()));
            }
            s.push('\n');
        }
        s.push_str("| **Average SR** |");
        for r in reports {
            s.push_str(&format!(" **{}** |", r.seed_average.as_ref().map(over).unwrap_or_default()));
        }
        s.push_str("\n\n## Success rate (%) per family (the paper's Table \"Real-world task success rates\")\n\n");
        header(&mut s, "Task", reports);
        for (i, (f, _)) in first.families.iter().enumerate() {
            s.push_str(&format!("| {f} |"));
            for r in reports {
                s.push_str(&format!(" {} |", r.families.get(i).map(|x| pct(&x.1)).unwrap_or_default()));
            }
            s.push('\n');
        }
        s.push_str("\n## Staged score (mean points, ± 95% half-width), the paper's Table \"Detailed performance breakdown\"\n\n");
        s.push_str("| Variant (initial lid) | Method | Stage 1 (20) | Stage 2 (20) | Stage 3 reasoning (30) | Stage 4 (30) | Total (100) |\n|---|---|---|---|---|---|---|\n");
        for (i, (v, _, _)) in first.stages.iter().enumerate() {
            for r in reports {
                if let Some((_, st, tot)) = r.stages.get(i) {
                    let lid = if v.lid_open() == Some(true) { "open" } else { "closed" };
                    s.push_str(&format!("| {} ({lid}) | {} |", v.name(), r.label));
                    for m in st {
                        s.push_str(&format!(" {:.1} ± {:.1} |", m.mean, m.half_width));
                    }
                    s.push_str(&format!(" **{:.1}** ± {:.1} |\n", tot.mean, tot.half_width));
                }
            }
        }
        s.push_str("\n## Reasoning\n\n| Method | read-back subtask accuracy (%) | redundant opens per lid-open episode |\n|---|---|---|\n");
        for r in reports {
            let acc = r.subtask_accuracy.as_ref().map(pct).unwrap_or_else(|| "n/a (no projector)".into());
            let red = r.redundant_opens.map(|m| format!("{:.2} ± {:.2}", m.mean, m.half_width)).unwrap_or_default();
            s.push_str(&format!("| {} | {acc} | {red} |\n", r.label));
        }
    }
    s
}
