//! Running an episode: a policy queried for a chunk at 25 Hz / 25 actions, the chunk
//! interpolated to the 125 Hz control loop and executed (whole, or its first
//! [`EpisodeConfig::execute`] actions), then re-queried.
use crate::prelude::*;
use crate::robot::chunk::{interpolate_chunk, Action, ActionChunk, CHUNK_LEN, SUBSTEPS};
use crate::sim::expert::{Expert, StepLabel};
use crate::sim::observation::Observation;
use crate::sim::score::{Monitor, StagedScore};
use crate::sim::tasks::{Task, TaskError, TaskSpec};
use crate::sim::world::World;
use serde::{Deserialize, Serialize};

/// What a policy returns for one query.
#[derive(Clone, Debug)]
pub struct Decision {
    pub chunk: ActionChunk,
    /// The subtask each action belongs to, where the policy knows it.
    pub labels: Option<Vec<StepLabel>>,
}

/// Why a policy could not start an episode or answer a query, in words for the person who
/// reads the episode's result (a learned policy's model error, a prompt it cannot read).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyError(pub String);

impl core::fmt::Display for PolicyError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

impl core::error::Error for PolicyError {}

/// The face every policy shares: the scripted expert, iSTAR and every baseline.
pub trait Policy {
    /// Called once at the start of an episode; an error ends the episode before its first
    /// query ([`Ended::PolicyError`]).
    fn reset(&mut self, task: &Task, world: &World) -> Result<(), PolicyError>;
    /// The next chunk; `Ok(None)` when the policy considers the task finished, an error when
    /// it could not answer (the episode ends, and says so: it is never taken for "finished").
    /// `world` is there for privileged policies (the expert); learned ones read `obs` only.
    fn act(&mut self, obs: &Observation, world: &World) -> Result<Option<Decision>, PolicyError>;
}

/// Why an episode ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ended {
    /// The horizon ([`EpisodeConfig::max_chunks`]) was spent.
    #[default]
    Horizon,
    /// The policy said the task was finished (the expert, at the end of its plan).
    Done,
    /// The task's success check held after a chunk ([`EpisodeConfig::stop_on_success`]).
    Success,
    /// The policy could not start or answer ([`Episode::error`] says why); such an episode is
    /// never a success.
    PolicyError,
}

/// The expert as a policy.
#[derive(Default)]
pub struct ExpertPolicy {
    expert: Option<Expert>,
}

impl ExpertPolicy {
    pub fn new() -> Self {
        Self::default()
    }
    /// The expert of the current episode.
    pub fn expert(&self) -> Option<&Expert> {
        self.expert.as_ref()
    }
}

impl Policy for ExpertPolicy {
    fn reset(&mut self, task: &Task, world: &World) -> Result<(), PolicyError> {
        self.expert = Some(Expert::new(task, world));
        Ok(())
    }
    fn act(&mut self, _obs: &Observation, world: &World) -> Result<Option<Decision>, PolicyError> {
        let expert = self.expert.as_mut().ok_or_else(|| PolicyError("the expert was not reset for an episode".into()))?;
        Ok(expert.act(world).map(|(chunk, labels)| Decision { chunk, labels: Some(labels) }))
    }
}

/// Episode limits.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct EpisodeConfig {
    /// How long the episode may run, in chunks' worth of actions (one chunk = 25 actions = 1 s):
    /// the policy is queried until this many seconds of actions were executed.
    pub max_chunks: usize,
    /// Control ticks to let the scene settle after the last chunk.
    pub settle_ticks: usize,
    /// End the episode as soon as the task's success check holds after a chunk (the
    /// environment's "done", as in VIMA-Bench); a learned policy has no stop signal of its own.
    #[serde(default)]
    pub stop_on_success: bool,
    /// Actions of each chunk executed before the policy is queried again (1 to [`CHUNK_LEN`];
    /// the whole chunk by default). Fewer is closed-loop more often: the receding horizon of
    /// action-chunking policies. The scripted expert plans whole chunks and is always run with
    /// [`CHUNK_LEN`].
    #[serde(default = "whole_chunk")]
    pub execute: usize,
}

pub(crate) fn whole_chunk() -> usize {
    CHUNK_LEN
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        EpisodeConfig { max_chunks: 45, settle_ticks: 100, stop_on_success: false, execute: CHUNK_LEN }
    }
}

impl EpisodeConfig {
    /// Refuses an `execute` outside 1..=[`CHUNK_LEN`].
    pub fn check(&self) -> Result<(), String> {
        if !(1..=CHUNK_LEN).contains(&self.execute) {
            return Err(format!("execute must be 1 to {CHUNK_LEN} actions per query, got {}", self.execute));
        }
        Ok(())
    }
}

/// One policy query of an episode: what was seen and what was done.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Query {
    pub observation: Observation,
    /// The chunk the policy returned (its first [`EpisodeConfig::execute`] actions were run).
    pub actions: Vec<Action>,
    pub labels: Option<Vec<StepLabel>>,
}

/// The record of an episode.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Episode {
    pub spec: TaskSpec,
    pub prompt: String,
    pub success: bool,
    pub score: StagedScore,
    pub monitor: Monitor,
    pub queries: Vec<Query>,
    /// Control ticks run.
    pub ticks: u64,
    /// Ticks at which the commanded pose had no IK solution.
    pub ik_failures: u32,
    /// Subtask texts of the expert's plan (empty for other policies).
    pub plan: Vec<String>,
    /// Why the episode ended (absent in records written before it: the horizon).
    #[serde(default)]
    pub ended: Ended,
    /// The policy's error, when it ended the episode ([`Ended::PolicyError`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Runs one episode; `on_chunk` sees the world before every query and once at the end.
pub fn run_episode(
    spec: &TaskSpec,
    policy: &mut dyn Policy,
    cfg: &EpisodeConfig,
    on_chunk: &mut dyn FnMut(&World, Option<&Decision>),
) -> Result<Episode, TaskError> {
    run_episode_ticks(spec, policy, cfg, on_chunk, &mut |_, _| {})
}

/// [`run_episode`], with `on_tick(world, i)` called after the `i`-th control tick of every
/// chunk (`i` from 1 to the chunk's setpoints), so a caller can observe the world between
/// queries (the demonstrations' phase-shifted observations).
pub fn run_episode_ticks(
    spec: &TaskSpec,
    policy: &mut dyn Policy,
    cfg: &EpisodeConfig,
    on_chunk: &mut dyn FnMut(&World, Option<&Decision>),
    on_tick: &mut dyn FnMut(&World, usize),
) -> Result<Episode, TaskError> {
    let task = Task::new(spec)?;
    let mut world = task.build()?;
    let mut error = policy.reset(&task, &world).err();
    let plan: Vec<String> = task.plan(&world).iter().map(|s| s.prompt.text(&world)).collect();
    let mut monitor = Monitor::new(&world);
    let mut queries = Vec::new();
    let execute = cfg.execute.clamp(1, CHUNK_LEN);
    let budget = cfg.max_chunks * CHUNK_LEN;
    let mut executed = 0;
    let mut ended = Ended::Horizon;
    while executed < budget && error.is_none() {
        let obs = Observation::of(&world);
        let decision = match policy.act(&obs, &world) {
            Ok(Some(d)) => d,
            Ok(None) => {
                ended = Ended::Done;
                break;
            }
            Err(e) => {
                error = Some(e);
                break;
            }
        };
        on_chunk(&world, Some(&decision));
        let n = execute.min(budget - executed);
        executed += n;
        let mut setpoints = interpolate_chunk(&world.commanded, world.gripper.command, &decision.chunk);
        setpoints.truncate(n * SUBSTEPS);
        for (i, sp) in setpoints.iter().enumerate() {
            world.control_tick(sp);
            monitor.observe(&task, &world);
            on_tick(&world, i + 1);
        }
        queries.push(Query { observation: obs, actions: decision.chunk.actions().to_vec(), labels: decision.labels });
        if cfg.stop_on_success && task.success(&world) {
            ended = Ended::Success;
            break;
        }
    }
    if error.is_some() {
        ended = Ended::PolicyError;
    }
    let hold = crate::robot::chunk::Setpoint { pose: world.commanded, gripper: world.gripper.command };
    for _ in 0..cfg.settle_ticks {
        world.control_tick(&hold);
        monitor.observe(&task, &world);
    }
    on_chunk(&world, None);
    Ok(Episode {
        spec: spec.clone(),
        prompt: task.prompt.text(&world),
        success: error.is_none() && task.success(&world),
        score: monitor.score(&task, &world),
        monitor,
        queries,
        ticks: world.tick,
        ik_failures: world.arm.ik_failures,
        plan,
        ended,
        error: error.map(|e| e.0),
    })
}
