//! Demonstrations and their subtask supervision, built as the paper builds it: expert
//! episodes are cut into segments at gripper grasp/release events, 8 keyframes are taken per
//! segment, and a labeller assigns each segment one subtask of the task's vocabulary. The
//! default labeller reads the simulator's predicates at the keyframes; a noisy one (a stand-in
//! for a VLM annotator) is sampled 5 times per segment and majority-voted, and segments whose
//! votes disagree are flagged (the paper's uncertainty-aware refinement).
use crate::data::features::{chunk_target, step_input};
use crate::data::vocab::{PromptError, Vocab};
use crate::model::{ActionTarget, PromptToken, StepTarget};
use crate::prelude::*;
use crate::robot::chunk::{Action, ActionChunk, CHUNK_LEN, SUBSTEPS};
use crate::robot::observation::Observation;
use crate::sim::episode::{run_episode_ticks, Decision, EpisodeConfig, ExpertPolicy, Policy, PolicyError, SimScene};
use crate::sim::tasks::{Subtask, Task, TaskError, TaskSpec, Variant};
use crate::sim::world::World;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Keyframes per segment the labeller sees.
pub const KEYFRAMES: usize = 8;
/// Votes per segment of a sampled labeller.
pub const VOTES: usize = 5;
/// Queries of holding still appended after the expert is done, so the policy learns to stop.
pub const HOLD_QUERIES: usize = 1;
/// Actions between two recorded observations: a demonstration is observed every
/// `PHASE_STRIDE` actions, so it yields `CHUNK_LEN / PHASE_STRIDE` query sequences, each
/// shifted by `PHASE_STRIDE` actions against the last (the policy sees off-phase states).
pub const PHASE_STRIDE: usize = 5;
/// Phase-shifted query sequences per demonstration (offsets 0, 5, …, 20 actions).
pub const PHASES: usize = CHUNK_LEN / PHASE_STRIDE;
/// Query sequences per demonstration in the recipe (`istar train --phases`' default): only
/// the expert's own (offset 0). Chosen on validation seeds (`docs/results/phases.md`): with
/// DAgger kept, iSTAR's seeds 1–4 solved 87, 93, 87 and 93 of 100 without the phase shifts,
/// 92, 47, 29 and 93 with all five; DAgger's own on-policy states cover the off-phase ones.
pub const RECIPE_PHASES: usize = 1;

/// Demonstrations per variant, the paper's real-world counts (Open/Close 10+10, Stack 30,
/// Pour 10+10, Place 20+30+30, Stack & Place 30+30).
pub fn paper_counts() -> Vec<(Variant, usize)> {
    Variant::ALL.iter().map(|v| (*v, v.paper_demos())).collect()
}

/// The recipe's demonstrations (`istar train --demos`' default): 200 per variant, 400 of each
/// pour, whose turns the policy needs more of to learn (`docs/results/realworld-phases5-notes.md`).
pub const RECIPE_DEMOS: &str = "200,pour-cup-to-cup=400,pour-cup-to-container=400";

/// Demonstrations per variant from `istar train --demos`: `paper` ([`paper_counts`]), one
/// number for every variant (balanced), and after either, comma-separated `VARIANT=N`
/// overrides for single variants (`200,pour-cup-to-cup=400,pour-cup-to-container=400`). The
/// list covers the suite's ten variants, then the horizon family's six and the relational
/// family's four (30 each for `paper`, which has no counts for them), which are trained only
/// where `--variants` names them.
pub fn counts_from_spec(spec: &str) -> Result<Vec<(Variant, usize)>, String> {
    let mut parts = spec.split(',').map(str::trim);
    let base = parts.next().unwrap_or("");
    let every = Variant::ALL.iter().chain(Variant::HORIZON.iter()).chain(Variant::RELATIONAL.iter()).copied();
    let mut counts: Vec<(Variant, usize)> = match base {
        "paper" => every.map(|v| (v, v.paper_demos())).collect(),
        n => {
            let n: usize = n.parse().map_err(|_| format!("--demos must start with 'paper' or a number, got '{n}'"))?;
            every.map(|v| (v, n)).collect()
        }
    };
    apply_overrides("--demos", parts, &mut counts)?;
    Ok(counts)
}

/// The `VARIANT=N` parts of a per-variant count (`--demos`, `--dagger-episodes`) set on
/// `counts`; a part that is not `VARIANT=N`, an unknown variant, a count that is not a number
/// and a variant `counts` does not hold are refused, the message starting with `flag`.
pub fn apply_overrides<'a>(flag: &str, parts: impl Iterator<Item = &'a str>, counts: &mut [(Variant, usize)]) -> Result<(), String> {
    for part in parts {
        let (name, n) = part.split_once('=').ok_or_else(|| format!("{flag}: '{part}' is not VARIANT=N"))?;
        let variant: Variant = name.trim().parse().map_err(|e: crate::sim::tasks::TaskError| format!("{flag}: {e}"))?;
        let n: usize = n.trim().parse().map_err(|_| format!("{flag}: '{}' in '{part}' is not a number", n.trim()))?;
        let c =
            counts.iter_mut().find(|c| c.0 == variant).ok_or_else(|| format!("{flag}: {variant} is not one of the variants trained"))?;
        c.1 = n;
    }
    Ok(())
}

/// How demonstrations are collected.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DemoConfig {
    pub counts: Vec<(Variant, usize)>,
    /// Seed of the first episode; episode `i` of a variant uses `seed + i` (held-out evaluation
    /// seeds start far away, see the evaluation).
    pub seed: u64,
    /// Standard deviation (metres) of a drift added to the executed chunk (the expert's clean
    /// chunk stays the target), so the demonstrations show recoveries from small errors
    /// (DART-style noise injection). 0 = none.
    pub noise: f32,
    /// Share of the chunks that drift (those that open or close the gripper never do).
    pub drift_share: f64,
    /// Standard deviation (radians, per axis of the base frame) of a rotation drift added to
    /// the same chunks while the gripper is open (holding nothing), so that the demonstrations
    /// also show the tool turned back upright (or to its heading) after a small turn: a
    /// policy's rotation errors add up over the chunks, and a translation drift alone never
    /// shows a tilted tool. 0 = none (and then not written into the configuration, so that
    /// the demonstrations cached before the field keep their file name).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rot_noise: f32,
    /// Standard deviation (metres) of the translation drift in the chunks where the gripper is
    /// open (holding nothing), in place of `noise` there, so that the approaches show misses
    /// larger than `noise` gives, brought back by the clean chunk, without a larger drift tipping
    /// a carried stack or spilling a carried cup (at 0.015 m in every chunk, 330 of the recipe's
    /// 2,400 demonstrations failed, 73 of lid-closed Stack & Place's 200). 0 = `noise` in every
    /// chunk (and then not written into the configuration, as `rot_noise`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub open_noise: f32,
}

fn is_zero(v: &f32) -> bool {
    *v == 0.0
}

impl Default for DemoConfig {
    fn default() -> Self {
        DemoConfig { counts: paper_counts(), seed: 0, noise: 0.006, drift_share: 1.0, rot_noise: 0.0, open_noise: 0.0 }
    }
}

impl DemoConfig {
    /// Whether demonstrations recorded under `recorded` (a configuration as it was written
    /// beside them, read back from JSON) are this configuration's. Compared as a configuration,
    /// not as JSON: a drift such as 0.015 m does not come back from its JSON number bit for bit
    /// (serde_json's float parsing may be one unit off in the last place), and as JSON it matched
    /// nothing, so that every run recorded its demonstrations again.
    pub fn matches(&self, recorded: &serde_json::Value) -> bool {
        serde_json::from_value::<DemoConfig>(recorded.clone()).is_ok_and(|r| r == *self)
    }

    /// `per_variant` demonstrations of each of `variants`, seeds from `seed`, the default drift.
    pub fn balanced(variants: &[Variant], per_variant: usize, seed: u64) -> Self {
        DemoConfig { counts: variants.iter().map(|v| (*v, per_variant)).collect(), seed, ..DemoConfig::default() }
    }
}

/// Which simulator facts hold at a keyframe: one flag per subtask of the task's vocabulary
/// ("its effect holds").
pub type Facts = Vec<bool>;

/// One demonstration, with what a labeller needs.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Demo {
    pub spec: TaskSpec,
    /// Observation at each query, then the final one (after the episode).
    pub observations: Vec<Observation>,
    /// Observation every [`PHASE_STRIDE`] actions of the expert's queries (index `u` is
    /// `u · PHASE_STRIDE` actions into the episode; `substeps[PHASES · q]` is query `q`'s).
    #[serde(default)]
    pub substeps: Vec<Observation>,
    /// The expert's clean chunk at each query (what the policy learns to output).
    pub actions: Vec<Vec<Action>>,
    /// Facts at each observation.
    pub facts: Vec<Facts>,
    /// The task's subtask vocabulary.
    pub vocabulary: Vec<Subtask>,
    /// The canonical subtask list (`subs` baseline), as indices into `vocabulary`.
    pub full_plan: Vec<usize>,
    /// The expert's own label per query, as an index into `vocabulary` (ground truth to
    /// measure labellers against).
    pub expert_labels: Vec<usize>,
    /// Subtask texts of the vocabulary.
    pub texts: Vec<String>,
}

/// A run of queries between gripper events: `start..end` (query indices).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Segment {
    pub start: usize,
    pub end: usize,
}

impl Segment {
    /// [`KEYFRAMES`] observation indices spread evenly over the segment (repeated when it is
    /// shorter), the last one the observation right after the segment.
    pub fn keyframes(&self) -> [usize; KEYFRAMES] {
        let span = (self.end - self.start) as f32;
        core::array::from_fn(|k| self.start + libm::roundf(span * k as f32 / (KEYFRAMES - 1) as f32) as usize)
    }
}

/// Cuts a demonstration at gripper grasp/release events: a segment ends with the query whose
/// chunk closes or opens the gripper.
pub fn segments(demo: &Demo) -> Vec<Segment> {
    let mut out = Vec::new();
    let mut start = 0;
    let mut closed = false;
    for (q, chunk) in demo.actions.iter().enumerate() {
        let mut event = false;
        for a in chunk {
            let c = a.gripper > 0.5;
            if c != closed {
                closed = c;
                event = true;
            }
        }
        if event {
            out.push(Segment { start, end: q + 1 });
            start = q + 1;
        }
    }
    if start < demo.actions.len() {
        out.push(Segment { start, end: demo.actions.len() });
    }
    out
}

/// Assigns a segment one subtask of the demo's vocabulary.
pub trait Labeller {
    /// The index into `demo.vocabulary` of segment `index` of `segs`.
    fn label(&mut self, demo: &Demo, segs: &[Segment], index: usize) -> usize;
}

/// Reads the simulator's predicates at the keyframes: a segment is labelled with the first
/// subtask whose effect becomes true from its first keyframe on (looking on into the
/// following segments for a reaching segment that changes nothing itself); a last segment
/// that changes nothing keeps the previous segment's label.
#[derive(Clone, Copy, Debug, Default)]
pub struct PredicateLabeller;

impl Labeller for PredicateLabeller {
    fn label(&mut self, demo: &Demo, segs: &[Segment], index: usize) -> usize {
        let first = segs[index].keyframes()[0];
        let before = &demo.facts[first];
        for seg in &segs[index..] {
            for k in seg.keyframes() {
                let now = &demo.facts[k];
                if let Some(i) = (0..now.len()).find(|&i| now[i] && !before[i]) {
                    return i;
                }
            }
        }
        if index > 0 {
            return self.label(demo, segs, index - 1);
        }
        demo.full_plan.first().copied().unwrap_or(0)
    }
}

/// A labeller that is wrong at a given rate: with probability `rate` it names another subtask
/// of the vocabulary, drawn uniformly. Every draw comes from its seed.
pub struct NoisyLabeller<L: Labeller> {
    pub base: L,
    pub rate: f64,
    rng: ChaCha8Rng,
}

impl<L: Labeller> NoisyLabeller<L> {
    pub fn new(base: L, rate: f64, seed: u64) -> Self {
        Self { base, rate, rng: ChaCha8Rng::seed_from_u64(seed) }
    }
}

impl<L: Labeller> Labeller for NoisyLabeller<L> {
    fn label(&mut self, demo: &Demo, segs: &[Segment], index: usize) -> usize {
        let truth = self.base.label(demo, segs, index);
        let n = demo.vocabulary.len();
        if n > 1 && self.rng.random_bool(self.rate.clamp(0.0, 1.0)) {
            let other = self.rng.random_range(0..n - 1);
            if other >= truth {
                other + 1
            } else {
                other
            }
        } else {
            truth
        }
    }
}

/// A segment's label after voting.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Vote {
    pub label: usize,
    /// Share of the votes that disagree with the majority.
    pub disagreement: f32,
    /// High disagreement: the segment is flagged for review.
    pub flagged: bool,
}

/// Samples a labeller `votes` times on a segment and takes the majority (ties go to the
/// label seen first). Flagged when at most 3 of 5 agree.
pub fn vote(labeller: &mut dyn Labeller, demo: &Demo, segs: &[Segment], index: usize, votes: usize) -> Vote {
    let votes = votes.max(1);
    let mut seen: Vec<(usize, usize)> = Vec::new();
    for _ in 0..votes {
        let l = labeller.label(demo, segs, index);
        match seen.iter_mut().find(|(x, _)| *x == l) {
            Some(e) => e.1 += 1,
            None => seen.push((l, 1)),
        }
    }
    let (label, count) = seen.iter().fold((0, 0), |best, &(l, c)| if c > best.1 { (l, c) } else { best });
    let disagreement = 1.0 - count as f32 / votes as f32;
    Vote { label, disagreement, flagged: votes > 1 && disagreement >= 0.4 - 1e-6 }
}

/// An expert that executes its chunks with a drift added (the clean chunks are kept).
struct DriftingExpert {
    inner: ExpertPolicy,
    rng: ChaCha8Rng,
    sigma: f32,
    /// Rotation drift, radians per axis (0 = none, and no draw for it).
    rot_sigma: f32,
    /// Translation drift of the chunks with the fingers open, in place of `sigma` (0 = `sigma`).
    open_sigma: f32,
    share: f64,
    clean: Vec<Vec<Action>>,
}

/// A standard normal draw (Box–Muller).
pub(crate) fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    // Box–Muller.
    let u1: f32 = rng.random_range(1e-7..1.0);
    let u2: f32 = rng.random_range(0.0..1.0);
    libm::sqrtf(-2.0 * libm::logf(u1)) * libm::cosf(core::f32::consts::TAU * u2)
}

impl Policy<SimScene> for DriftingExpert {
    fn reset(&mut self, prompt: &str, first: &Observation, scene: &SimScene) -> Result<(), PolicyError> {
        self.clean.clear();
        self.inner.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: &SimScene) -> Result<Option<Decision>, PolicyError> {
        let Some(d) = self.inner.act(obs, scene)? else { return Ok(None) };
        let clean = d.chunk.actions().to_vec();
        self.clean.push(clean.clone());
        let g0 = clean[0].gripper;
        let steady = clean.iter().all(|a| (a.gripper - g0).abs() < 1e-6);
        // No drift while the gripper closes or opens: grasps stay clean, approaches vary.
        if (self.sigma <= 0.0 && self.open_sigma <= 0.0 && self.rot_sigma <= 0.0)
            || !steady
            || !self.rng.random_bool(self.share.clamp(0.0, 1.0))
        {
            return Ok(Some(d));
        }
        // The same draws whichever size applies, so that without `open_sigma` the episodes
        // are the ones recorded before it existed.
        let sigma = if self.open_sigma > 0.0 && g0 < 0.5 { self.open_sigma } else { self.sigma };
        let drift: [f32; 3] = core::array::from_fn(|_| sigma * gaussian(&mut self.rng));
        // Drawn after the translation, and only when asked for: without it the episodes are
        // the ones recorded before rotation drift existed. Only while the fingers are open and
        // hold nothing: a turned tool tips a carried stack off its base and spills a carried cup
        // (at 0.1 rad, 27% of the Stack & Place and 8% of the cup-to-cup demonstrations failed
        // with every chunk turning), while a tool turned away above the lid's handle is where
        // learned policies get stuck.
        let turn: [f32; 3] =
            if self.rot_sigma > 0.0 && g0 < 0.5 { core::array::from_fn(|_| self.rot_sigma * gaussian(&mut self.rng)) } else { [0.0; 3] };
        let n = clean.len() as f32;
        let noisy: Vec<Action> = clean
            .iter()
            .map(|a| {
                let mut a = *a;
                for (p, d) in a.dpos.iter_mut().zip(drift) {
                    *p += d / n;
                }
                for (r, d) in a.drot.iter_mut().zip(turn) {
                    *r += d / n;
                }
                a
            })
            .collect();
        let chunk = ActionChunk::new(noisy).map_err(|e| PolicyError(format!("the drifted chunk is not executable: {e}")))?;
        Ok(Some(Decision { chunk, labels: d.labels }))
    }
}

/// Why demonstrations could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DemoError {
    #[error("task: {0}")]
    Task(#[from] TaskError),
    #[error("prompt: {0}")]
    Prompt(String),
}

impl From<PromptError> for DemoError {
    fn from(e: PromptError) -> Self {
        DemoError::Prompt(e.to_string())
    }
}

fn facts(task: &Task, vocab: &[Subtask], w: &World) -> Facts {
    vocab.iter().map(|s| task.subtask_done(w, s)).collect()
}

/// Records one expert demonstration (successful or not; the caller filters), every chunk
/// drifting by `noise` metres (see [`record_with`]).
pub fn record(spec: &TaskSpec, noise: f32) -> Result<(Demo, bool), DemoError> {
    record_with(spec, &DemoConfig { noise, ..DemoConfig::default() })
}

/// Records one expert demonstration with the drift of `cfg` (its `noise`, `drift_share`,
/// `rot_noise` and `open_noise`; its counts and seed are not read).
pub fn record_with(spec: &TaskSpec, cfg: &DemoConfig) -> Result<(Demo, bool), DemoError> {
    let task = Task::new(spec)?;
    let vocabulary = task.vocabulary();
    let world0 = task.build()?;
    let texts: Vec<String> = vocabulary.iter().map(|s| s.prompt.text(&world0)).collect();
    let full_plan: Vec<usize> = task.full_plan().iter().filter_map(|s| vocabulary.iter().position(|v| v.prompt == s.prompt)).collect();
    let mut policy = DriftingExpert {
        inner: ExpertPolicy::new(),
        rng: ChaCha8Rng::seed_from_u64(spec.seed ^ 0x5eed_d1f7),
        sigma: cfg.noise,
        rot_sigma: cfg.rot_noise,
        open_sigma: cfg.open_noise,
        share: cfg.drift_share,
        clean: Vec::new(),
    };
    let mut fact_log: Vec<Facts> = Vec::new();
    let mut final_obs = None;
    let substeps = core::cell::RefCell::new(Vec::<Observation>::new());
    let cfg = EpisodeConfig::for_variant(spec.variant);
    let stride_ticks = PHASE_STRIDE * SUBSTEPS;
    let ep = run_episode_ticks(
        spec,
        &mut policy,
        &cfg,
        &mut |w, d| {
            fact_log.push(facts(&task, &vocabulary, w));
            match d {
                Some(_) => substeps.borrow_mut().push(Observation::of(w)),
                None => final_obs = Some(Observation::of(w)),
            }
        },
        // Between queries: the world after every PHASE_STRIDE actions but the chunk's last.
        &mut |w, tick| {
            if tick % stride_ticks == 0 && tick < CHUNK_LEN * SUBSTEPS {
                substeps.borrow_mut().push(Observation::of(w));
            }
        },
    )?;
    let mut observations: Vec<Observation> = ep.queries.iter().map(|q| q.observation.clone()).collect();
    let mut actions = policy.clean;
    let mut expert_labels: Vec<usize> = ep
        .queries
        .iter()
        .map(|q| {
            let s = &q.labels.as_ref().expect("the expert labels its actions")[0].subtask;
            vocabulary.iter().position(|v| v.prompt == s.prompt).unwrap_or(0)
        })
        .collect();
    // Holding still at the end: the final observation, zero motion, the gripper as it is.
    if let (Some(obs), Some(last)) = (final_obs, actions.last().cloned()) {
        let g = last.last().map(|a| a.gripper).unwrap_or(0.0);
        let hold = vec![Action { dpos: [0.0; 3], drot: [0.0; 3], gripper: g }; last.len()];
        let final_facts = fact_log.last().cloned().unwrap_or_default();
        let label = expert_labels.last().copied().unwrap_or(0);
        for _ in 0..HOLD_QUERIES {
            observations.push(obs.clone());
            actions.push(hold.clone());
            fact_log.push(final_facts.clone());
            expert_labels.push(label);
        }
        observations.push(obs);
    }
    let demo = Demo {
        spec: spec.clone(),
        observations,
        substeps: substeps.into_inner(),
        actions,
        facts: fact_log,
        vocabulary,
        full_plan,
        expert_labels,
        texts,
    };
    Ok((demo, ep.success))
}

/// An episode's prompts, encoded once against its first observation, and the training samples
/// built from them: demonstrations ([`label_phases`]) and DAgger rollouts
/// (`train::dagger::append`) alike.
pub(crate) struct EpisodePrompts<'a> {
    vocabulary: &'a [Subtask],
    goal: Vec<PromptToken>,
    /// The canonical subtask list's tokens, concatenated (the `subs` baseline's prompt).
    subtasks: Vec<PromptToken>,
    /// Each vocabulary entry's tokens (the subprompt targets).
    encoded: Vec<Vec<PromptToken>>,
}

impl<'a> EpisodePrompts<'a> {
    pub(crate) fn encode(
        vocab: &Vocab,
        task: &Task,
        full_plan: &[&Subtask],
        vocabulary: &'a [Subtask],
        obs0: &Observation,
    ) -> Result<Self, DemoError> {
        let goal = vocab.encode(&task.prompt, obs0)?;
        let mut subtasks = Vec::new();
        for s in full_plan {
            subtasks.extend(vocab.encode(&s.prompt, obs0)?);
        }
        let encoded = vocabulary.iter().map(|s| vocab.encode(&s.prompt, obs0)).collect::<Result<_, _>>()?;
        Ok(EpisodePrompts { vocabulary, goal, subtasks, encoded })
    }

    /// The sample of one query: the observation, the expert's chunk from there, and the
    /// subtask `label` (an index into the vocabulary; the node is its object's token).
    pub(crate) fn sample(&self, obs: &Observation, actions: &[Action], label: usize, label_correct: bool) -> Sample {
        let about = self.vocabulary[label].about;
        Sample {
            input: step_input(obs, self.goal.clone()),
            action: ActionTarget::Chunk(chunk_target(actions)),
            subprompt: self.encoded[label].clone(),
            node: obs.overhead.iter().position(|t| t.slot == about.0).unwrap_or(0),
            subtasks: self.subtasks.clone(),
            label,
            label_correct,
        }
    }
}

/// One training sample: a query of a demonstration with its targets.
#[derive(Clone, Debug)]
pub struct Sample {
    pub input: crate::model::StepInput,
    /// The action target: the scaled chunk (real-world suite) or the primitive's bins (VIMA).
    pub action: ActionTarget,
    /// The labelled subprompt.
    pub subprompt: Vec<PromptToken>,
    /// The node the subprompt is about.
    pub node: usize,
    /// `subs`: the canonical subtask list.
    pub subtasks: Vec<PromptToken>,
    /// Label index into the episode's vocabulary, and whether it matches the expert's.
    pub label: usize,
    pub label_correct: bool,
}

impl Sample {
    /// The sample's training targets.
    pub fn target(&self) -> StepTarget {
        StepTarget { action: self.action.clone(), subprompt: Some(self.subprompt.clone()), node: Some(self.node) }
    }
}

/// A labelled dataset: samples grouped by episode, in time order.
#[derive(Clone, Debug, Default)]
pub struct Dataset {
    pub samples: Vec<Sample>,
    /// `start..end` of each episode in `samples`.
    pub episodes: Vec<(usize, usize)>,
    pub report: LabelReport,
}

/// What labelling did.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct LabelReport {
    pub episodes: usize,
    /// Expert episodes that failed and were left out.
    pub failed_demos: usize,
    pub segments: usize,
    pub flagged_segments: usize,
    /// Flagged segments whose voted label was wrong.
    pub flagged_wrong: usize,
    /// Flagged segments labelled again by the predicate labeller ([`label_refined`]).
    #[serde(default)]
    pub refined: usize,
    /// Of those, the ones whose voted label was wrong and whose new label is right.
    #[serde(default)]
    pub refined_fixed: usize,
    /// Of those, the ones whose voted label was right and whose new label is wrong.
    #[serde(default)]
    pub refined_broken: usize,
    /// Queries whose label matches the expert's own label.
    pub query_accuracy: f64,
    pub queries: usize,
    /// The first few flagged segments: variant, seed, segment, votes' majority and truth.
    pub flagged: Vec<FlaggedSegment>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FlaggedSegment {
    pub variant: Variant,
    pub seed: u64,
    pub start: usize,
    pub end: usize,
    pub label: String,
    pub expert: String,
    pub disagreement: f32,
}

/// Labels demonstrations and turns them into samples: one query sequence per demonstration
/// (its queries as the expert made them). See [`label_phases`].
pub fn label(demos: &[Demo], labeller: &mut dyn Labeller, votes: usize) -> Result<Dataset, DemoError> {
    label_phases(demos, labeller, votes, 1)
}

/// For each query of a demonstration, the index within its chunk of the first action at which
/// the gripper opens or closes (as [`segments`] reads them).
fn gripper_events(demo: &Demo) -> Vec<Option<usize>> {
    let mut closed = false;
    demo.actions
        .iter()
        .map(|chunk| {
            let mut first = None;
            for (i, a) in chunk.iter().enumerate() {
                let c = a.gripper > 0.5;
                if c != closed {
                    closed = c;
                    first = first.or(Some(i));
                }
            }
            first
        })
        .collect()
}

/// Labels demonstrations and turns them into samples. Each demonstration gives `phases` query
/// sequences (1 ≤ `phases` ≤ [`PHASES`]): sequence `k` starts `k · PHASE_STRIDE` actions
/// into the episode and queries every chunk from there, each query's target the expert's next
/// [`CHUNK_LEN`] clean actions; every sequence ends on the demonstration's hold query. A
/// segment is labelled once (the labeller's votes are not repeated per phase), and an
/// off-phase query past its segment's gripper event takes the next segment's label.
pub fn label_phases(demos: &[Demo], labeller: &mut dyn Labeller, votes: usize, phases: usize) -> Result<Dataset, DemoError> {
    label_refined(demos, labeller, votes, phases, false)
}

/// [`label_phases`], and with `refine` every flagged segment labelled again by the
/// [`PredicateLabeller`]: the stand-in for the paper's manual refinement of the segments its
/// annotators disagreed on (`istar train --refine-flagged`). The report counts the segments
/// refined and those the refinement made right or wrong against the expert's own labels.
pub fn label_refined(demos: &[Demo], labeller: &mut dyn Labeller, votes: usize, phases: usize, refine: bool) -> Result<Dataset, DemoError> {
    let phases = phases.clamp(1, PHASES);
    // The relational words come after the suite's: a suite prompt encodes as before.
    let vocab = Vocab::relational();
    let mut ds = Dataset::default();
    let mut correct = 0usize;
    for demo in demos {
        let segs = segments(demo);
        let task = Task::new(&demo.spec)?;
        let full_plan: Vec<&Subtask> = demo.full_plan.iter().map(|&i| &demo.vocabulary[i]).collect();
        let prompts = EpisodePrompts::encode(&vocab, &task, &full_plan, &demo.vocabulary, &demo.observations[0])?;
        // One vote per segment; each query's segment.
        let n = demo.actions.len();
        let mut seg_label = Vec::with_capacity(segs.len());
        let mut seg_of = vec![0usize; n];
        for (si, seg) in segs.iter().enumerate() {
            let mut v = vote(labeller, demo, &segs, si, votes);
            ds.report.segments += 1;
            let truth = demo.expert_labels[seg.start];
            if v.flagged && refine {
                let again = PredicateLabeller.label(demo, &segs, si);
                ds.report.refined += 1;
                ds.report.refined_fixed += (v.label != truth && again == truth) as usize;
                ds.report.refined_broken += (v.label == truth && again != truth) as usize;
                v.label = again;
            }
            if v.flagged {
                ds.report.flagged_segments += 1;
                if v.label != truth {
                    ds.report.flagged_wrong += 1;
                }
                if ds.report.flagged.len() < 20 {
                    ds.report.flagged.push(FlaggedSegment {
                        variant: demo.spec.variant,
                        seed: demo.spec.seed,
                        start: seg.start,
                        end: seg.end,
                        label: demo.texts[v.label].clone(),
                        expert: demo.texts[truth].clone(),
                        disagreement: v.disagreement,
                    });
                }
            }
            seg_label.push(v.label);
            for s in seg_of.iter_mut().take(seg.end.min(n)).skip(seg.start) {
                *s = si;
            }
        }
        let events = gripper_events(demo);
        // The label of the query that starts `offset` actions into query `q`'s chunk.
        let label_at = |q: usize, offset: usize| -> usize {
            let si = seg_of[q];
            let past_event = segs[si].end == q + 1 && events[q].is_some_and(|m| offset > m);
            seg_label[if past_event && si + 1 < segs.len() { si + 1 } else { si }]
        };
        let mut push = |ds: &mut Dataset, obs: &Observation, actions: &[Action], label: usize, truth: usize| {
            let ok = label == truth;
            correct += ok as usize;
            ds.samples.push(prompts.sample(obs, actions, label, ok));
        };
        // Phase 0: the expert's own queries.
        let start = ds.samples.len();
        for q in 0..n {
            push(&mut ds, &demo.observations[q], &demo.actions[q], label_at(q, 0), demo.expert_labels[q]);
        }
        ds.episodes.push((start, ds.samples.len()));
        ds.report.episodes += 1;
        // Phases 1..: queries PHASE_STRIDE·k actions later, the clean actions as one stream.
        let real = demo.substeps.len() / PHASES;
        if phases > 1 && real > 0 && real <= n {
            let stream: Vec<Action> = demo.actions.concat();
            for k in 1..phases {
                let offset = k * PHASE_STRIDE;
                let start = ds.samples.len();
                for j in 0..real {
                    let t = j * CHUNK_LEN + offset;
                    if t + CHUNK_LEN > stream.len() {
                        break;
                    }
                    let truth = demo.expert_labels[(t / CHUNK_LEN).min(n - 1)];
                    push(&mut ds, &demo.substeps[j * PHASES + k], &stream[t..t + CHUNK_LEN], label_at(j, offset), truth);
                }
                for q in real..n {
                    push(&mut ds, &demo.observations[q], &demo.actions[q], label_at(q, 0), demo.expert_labels[q]);
                }
                ds.episodes.push((start, ds.samples.len()));
            }
        }
    }
    ds.report.queries = ds.samples.len();
    ds.report.query_accuracy = correct as f64 / ds.samples.len().max(1) as f64;
    Ok(ds)
}

/// Collects the demonstrations of a configuration (failed expert episodes are left out and
/// counted), calling `progress(done, total)` after each episode. With `std` the episodes are
/// recorded in parallel on rayon's pool; the result is in the configuration's order either way.
pub fn collect(cfg: &DemoConfig, progress: &(dyn Fn(usize, usize) + Sync)) -> Result<(Vec<Demo>, usize), DemoError> {
    let specs: Vec<TaskSpec> =
        cfg.counts.iter().flat_map(|(variant, n)| (0..*n).map(move |i| TaskSpec::new(*variant, cfg.seed + i as u64))).collect();
    let total = specs.len();
    let done = core::sync::atomic::AtomicUsize::new(0);
    let one = |spec: &TaskSpec| {
        let r = record_with(spec, cfg);
        progress(done.fetch_add(1, core::sync::atomic::Ordering::Relaxed) + 1, total);
        r
    };
    // On every core, whatever the training's thread count (`RAYON_NUM_THREADS=1`), one
    // episode per job (a pour takes ten times an opening; rayon splits a range only as far
    // as it sees idle threads).
    #[cfg(feature = "std")]
    let recorded: Vec<Result<(Demo, bool), DemoError>> = {
        use rayon::prelude::*;
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        match rayon::ThreadPoolBuilder::new().num_threads(cores).build() {
            Ok(pool) => pool.install(|| specs.par_iter().with_max_len(1).map(one).collect()),
            Err(_) => specs.par_iter().with_max_len(1).map(one).collect(),
        }
    };
    #[cfg(not(feature = "std"))]
    let recorded: Vec<Result<(Demo, bool), DemoError>> = specs.iter().map(one).collect();
    let mut demos = Vec::with_capacity(total);
    let mut failed = 0;
    for r in recorded {
        let (demo, ok) = r?;
        if ok {
            demos.push(demo);
        } else {
            failed += 1;
        }
    }
    Ok((demos, failed))
}

/// The action L1 (scaled and weighted as the training loss of a model with `rot_scale` and
/// `w_rot` reports it) of a policy that never moves and always has the gripper right: what a
/// trained model's action loss must beat by far.
pub fn no_motion_l1(ds: &Dataset, rot_scale: f32, w_rot: f64) -> f64 {
    let a = crate::robot::chunk::ACTION_DIM;
    let (scale, weight) = crate::data::features::chunk_dims(a, rot_scale, w_rot);
    let (mut sum, mut n) = (0.0f64, 0usize);
    for s in &ds.samples {
        let ActionTarget::Chunk(chunk) = &s.action else { continue };
        for (i, v) in chunk.iter().enumerate() {
            let d = i % a;
            if d != a - 1 {
                sum += (weight[d] * libm::fabsf(*v * scale[d])) as f64;
            }
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

/// Sanity check used by tests and the training command: every observation has a query.
pub fn check(demo: &Demo) -> bool {
    demo.observations.len() == demo.actions.len() + 1 && demo.facts.len() == demo.observations.len()
}

#[cfg(test)]
mod tests {
    #[test]
    fn demo_counts_take_a_base_and_per_variant_overrides() {
        use super::counts_from_spec;
        let c = counts_from_spec("200").unwrap();
        assert_eq!(c.len(), Variant::ALL.len() + Variant::HORIZON.len() + Variant::RELATIONAL.len());
        assert!(c.iter().all(|(_, n)| *n == 200));
        let c = counts_from_spec("200, pour-cup-to-cup=400,pour-cup-to-container=0").unwrap();
        for (v, n) in &c {
            let want = match v {
                Variant::PourCupToCup => 400,
                Variant::PourCupToContainer => 0,
                _ => 200,
            };
            assert_eq!(*n, want, "{v}");
        }
        let h = counts_from_spec("200,horizon-3=50").unwrap();
        assert_eq!((h[12], h[13]), ((Variant::Horizon3, 50), (Variant::Horizon4, 200)));
        let p = counts_from_spec("paper,stack=5").unwrap();
        assert_eq!(p.iter().find(|c| c.0 == Variant::Stack).unwrap().1, 5);
        assert_eq!(p.iter().find(|c| c.0 == Variant::OpenLid).unwrap().1, Variant::OpenLid.paper_demos());
        for bad in ["", "many", "200,stack", "200,stak=3", "200,stack=-1", "200,stack=x"] {
            let e = counts_from_spec(bad).unwrap_err();
            assert!(e.starts_with("--demos"), "{bad}: {e}");
        }
    }

    use super::*;

    #[test]
    fn place_lid_closed_segments_are_labelled_open_then_place() {
        let (demo, ok) = record(&TaskSpec::new(Variant::PlaceLidClosed, 3), 0.0).unwrap();
        assert!(ok && check(&demo));
        let segs = segments(&demo);
        assert!(segs.len() >= 4, "reach lid, open, reach object, place (+ retreat): {segs:?}");
        let labels: Vec<usize> = (0..segs.len()).map(|i| PredicateLabeller.label(&demo, &segs, i)).collect();
        let open = demo.texts.iter().position(|t| t.starts_with("open")).unwrap();
        let put = demo.texts.iter().position(|t| t.starts_with("put")).unwrap();
        assert_eq!(labels[0], open);
        assert_eq!(labels[1], open);
        assert!(labels[2..].iter().all(|&l| l == put), "{labels:?} {:?}", demo.texts);
    }
}
