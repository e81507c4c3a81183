//! DAgger with the scripted expert as the corrective labeller: the current policy plays fresh
//! training seeds, and every state it visits is labelled with the chunk that the expert,
//! re-planned from that exact world state, would execute ([`Relabeller`]), and with the
//! subtask that the state calls for. The rounds' samples are added to the demonstrations and
//! training goes on from its checkpoint.
use crate::agent::ModelPolicy;
use crate::data::demos::{Dataset, DemoError, EpisodePrompts};
use crate::data::vocab::Vocab;
use crate::prelude::*;
use crate::robot::chunk::Action;
use crate::robot::observation::Observation;
use crate::sim::episode::{run_episode, Decision, EpisodeConfig, ExpertPolicy, Policy, PolicyError, SimScene};
use crate::sim::expert::Relabeller;
use crate::sim::tasks::{Subtask, Task, TaskSpec, Variant};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

/// DAgger's seeds start here: in the training range (below the validation seeds from
/// 500,000), far above the demonstrations' (from 0).
pub const DAGGER_SEED_BASE: u64 = 200_000;
/// Seeds per round and variant are drawn from a block this large.
pub const ROUND_SEEDS: u64 = 10_000;

/// The seed of episode `i` of `variant` in DAgger round `round` (from 0).
pub fn dagger_seed(round: usize, i: usize) -> u64 {
    DAGGER_SEED_BASE + round as u64 * ROUND_SEEDS + i as u64
}

/// One labelled query of a policy's episode.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LabelledQuery {
    pub observation: Observation,
    /// The expert's chunk from this state (the target), not what the policy did.
    pub actions: Vec<Action>,
    /// Index into the task's subtask vocabulary of the subtask the state calls for.
    pub subtask: usize,
}

/// A policy's episode with the expert's labels.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Rollout {
    pub spec: TaskSpec,
    pub queries: Vec<LabelledQuery>,
    /// Whether the policy solved it.
    pub success: bool,
    /// How often the labeller re-planned (the policy left the expert's path).
    pub replans: u32,
}

/// The learned policy acting, the relabeller labelling each state it meets.
struct Labelled {
    policy: ModelPolicy,
    relabeller: Option<Relabeller>,
    vocabulary: Vec<Subtask>,
    queries: Vec<LabelledQuery>,
}

impl Policy<SimScene> for Labelled {
    fn reset(&mut self, prompt: &str, first: &Observation, scene: &SimScene) -> Result<(), PolicyError> {
        self.relabeller = Some(Relabeller::new(scene.task(), scene.world()));
        self.vocabulary = scene.task().vocabulary();
        self.queries.clear();
        self.policy.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: &SimScene) -> Result<Option<Decision>, PolicyError> {
        let relabeller = self.relabeller.as_mut().ok_or_else(|| PolicyError("the labeller was not reset for an episode".into()))?;
        let (chunk, subtask) = relabeller.label(scene.world());
        let index = self.vocabulary.iter().position(|v| v.prompt == subtask.prompt).unwrap_or(0);
        self.queries.push(LabelledQuery { observation: obs.clone(), actions: chunk.actions().to_vec(), subtask: index });
        self.policy.act(obs, scene)
    }
}

/// Episodes per variant of a DAgger round from `istar train --dagger-episodes`: one number for
/// every variant of `variants`, then optionally comma-separated `VARIANT=N` for single ones
/// (`30,stack-place-lid-closed=90`: more rounds' states where the policy fails most). Each
/// count is at most [`ROUND_SEEDS`]; a variant named that is not trained is refused.
pub fn episodes_from_spec(spec: &str, variants: &[Variant]) -> Result<Vec<(Variant, usize)>, String> {
    let mut parts = spec.split(',').map(str::trim);
    let base = parts.next().unwrap_or("");
    let base: usize = base.parse().map_err(|_| format!("--dagger-episodes must start with a number, got '{base}'"))?;
    let mut counts: Vec<(Variant, usize)> = variants.iter().map(|v| (*v, base)).collect();
    crate::data::demos::apply_overrides("--dagger-episodes", parts, &mut counts)?;
    if let Some((v, n)) = counts.iter().find(|(_, n)| *n as u64 > ROUND_SEEDS) {
        return Err(format!("--dagger-episodes: {n} for {v}, at most {ROUND_SEEDS}"));
    }
    Ok(counts)
}

/// Plays `counts` episodes of each variant with the policy in `weights` on the seeds of
/// `round` (episode `i` of a variant on [`dagger_seed`]`(round, i)`), labelling every query;
/// episodes run in parallel on rayon's pool, results in (variant, seed) order. The horizon is
/// the expert's on the same seed plus `extra_chunks`; an episode stops on success.
pub fn rollouts(weights: &[u8], counts: &[(Variant, usize)], round: usize, extra_chunks: usize) -> Result<Vec<Rollout>, String> {
    use rayon::prelude::*;
    let device = Device::flex();
    // Refuse a bad file once, before the episodes.
    ModelPolicy::from_bytes(weights, &device).map_err(|e| e.to_string())?;
    let specs: Vec<TaskSpec> = counts.iter().flat_map(|&(v, n)| (0..n).map(move |i| TaskSpec::new(v, dagger_seed(round, i)))).collect();
    specs
        .par_iter()
        // One episode per job: episodes differ in length tenfold, and rayon splits a range
        // only as far as it sees idle threads.
        .with_max_len(1)
        .map(|spec| {
            let expert = run_episode(spec, &mut ExpertPolicy::new(), &EpisodeConfig::for_variant(spec.variant), &mut |_, _| {})
                .map_err(|e| e.to_string())?;
            let cfg = EpisodeConfig { max_chunks: expert.queries.len() + extra_chunks, stop_on_success: true, ..EpisodeConfig::default() };
            let policy = ModelPolicy::from_bytes(weights, &device).map_err(|e| e.to_string())?;
            let mut labelled = Labelled { policy, relabeller: None, vocabulary: Vec::new(), queries: Vec::new() };
            let ep = run_episode(spec, &mut labelled, &cfg, &mut |_, _| {}).map_err(|e| e.to_string())?;
            // A policy that cannot answer (a NaN chunk, a prompt it cannot read) is a broken
            // run, not an unsolved episode: the round stops and says so.
            if let Some(e) = ep.error {
                return Err(format!("DAgger episode {} seed {}: the policy failed: {e}", spec.variant, spec.seed));
            }
            let replans = labelled.relabeller.as_ref().map_or(0, |r| r.replans);
            Ok(Rollout { spec: spec.clone(), queries: labelled.queries, success: ep.success, replans })
        })
        .collect()
}

/// Appends the rollouts' labelled queries to a dataset, one episode per rollout, with the
/// demonstrations' prompts, subprompt targets and concept nodes.
pub fn append(ds: &mut Dataset, rollouts: &[Rollout]) -> Result<(), DemoError> {
    let vocab = Vocab::relational();
    for r in rollouts.iter().filter(|r| !r.queries.is_empty()) {
        let task = Task::new(&r.spec)?;
        let world0 = task.build()?;
        let vocabulary = task.vocabulary();
        let full_plan = task.full_plan();
        let full_plan: Vec<&Subtask> = full_plan.iter().collect();
        let prompts = EpisodePrompts::encode(&vocab, &task, &full_plan, &vocabulary, &Observation::of(&world0))?;
        let start = ds.samples.len();
        for q in &r.queries {
            let label = q.subtask.min(vocabulary.len().saturating_sub(1));
            ds.samples.push(prompts.sample(&q.observation, &q.actions, label, true));
        }
        ds.episodes.push((start, ds.samples.len()));
    }
    Ok(())
}

/// What a round did, for the training command's report.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RoundSummary {
    pub round: usize,
    /// The step after which the policy played.
    pub after_step: usize,
    pub episodes: usize,
    pub solved: usize,
    pub queries: usize,
    pub replans: u32,
    pub seconds: f64,
}

impl RoundSummary {
    pub fn of(round: usize, after_step: usize, rollouts: &[Rollout], seconds: f64) -> Self {
        RoundSummary {
            round,
            after_step,
            episodes: rollouts.len(),
            solved: rollouts.iter().filter(|r| r.success).count(),
            queries: rollouts.iter().map(|r| r.queries.len()).sum(),
            replans: rollouts.iter().map(|r| r.replans).sum(),
            seconds,
        }
    }
}

/// The steps after which each of `rounds` DAgger rounds plays: evenly spread, the last one
/// leaving as many steps after it as lay between two rounds. A run too short for them all
/// has fewer (a round needs at least one step of training before it).
pub fn round_steps(steps: usize, rounds: usize) -> Vec<usize> {
    let mut out: Vec<usize> = (1..=rounds).map(|r| steps * r / (rounds + 1)).filter(|&s| s > 0).collect();
    out.dedup();
    out
}
