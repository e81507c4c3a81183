//! Running an episode: a policy queried for a chunk at 25 Hz / 25 actions, the chunk
//! interpolated to the 125 Hz control loop and executed (whole, or its first
//! [`EpisodeConfig::execute`] actions), then re-queried.
use crate::prelude::*;
use crate::robot::chunk::{interpolate_chunk, Action, Setpoint, CHUNK_LEN, SUBSTEPS};
use crate::robot::observation::Observation;
use crate::sim::expert::{Expert, StepLabel};
use crate::sim::score::{Monitor, StagedScore};
use crate::sim::tasks::{Task, TaskError, TaskSpec, Variant};
use crate::sim::world::World;
use alloc::collections::VecDeque;
use serde::{Deserialize, Serialize};

pub use crate::robot::policy::{Policy, PolicyError};

/// A simulated episode as privileged policies see it: the task and its world. The runner
/// owns it and lends it to the policy at every call.
pub struct SimScene {
    task: Task,
    world: World,
}

impl SimScene {
    pub fn task(&self) -> &Task {
        &self.task
    }
    pub fn world(&self) -> &World {
        &self.world
    }
}

impl crate::robot::policy::Scene for SimScene {
    /// The expert's: the subtask of its plan each action is for.
    type Label = StepLabel;
}

/// What a policy returns for one query of a simulated episode (the expert labels its actions
/// with its subtasks).
pub type Decision = crate::robot::policy::Decision<StepLabel>;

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

/// The expert plans from the task itself, whatever the prompt says.
impl Policy<SimScene> for ExpertPolicy {
    fn reset(&mut self, _prompt: &str, _first: &Observation, scene: &SimScene) -> Result<(), PolicyError> {
        self.expert = Some(Expert::new(&scene.task, &scene.world));
        Ok(())
    }
    fn act(&mut self, _obs: &Observation, scene: &SimScene) -> Result<Option<Decision>, PolicyError> {
        let expert = self.expert.as_mut().ok_or_else(|| PolicyError("the expert was not reset for an episode".into()))?;
        Ok(expert.act(&scene.world).map(|(chunk, labels)| Decision { chunk, labels: Some(labels) }))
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
    /// What the policy's observations get wrong, as a camera-based detector's would
    /// ([`Observation::perceived`], seeded by the task's seed); exact poses when absent. The
    /// prompt is still grounded on the exact scene, and the expert and the success check read
    /// the world itself.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perception: Option<crate::sim::observation::Perception>,
}

pub(crate) fn whole_chunk() -> usize {
    CHUNK_LEN
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        EpisodeConfig { max_chunks: 45, settle_ticks: 100, stop_on_success: false, execute: CHUNK_LEN, perception: None }
    }
}

/// Seconds of actions the expert gets per subtask of a horizon task (its 45 s would cut
/// `horizon-5` and `horizon-6` short: a put takes it 8–11 s, with a retry more).
pub const HORIZON_CHUNKS_PER_SUBTASK: usize = 15;

impl EpisodeConfig {
    /// The default limits, with the horizon and relational families' longer ones:
    /// [`HORIZON_CHUNKS_PER_SUBTASK`] per subtask ([`Variant::subtask_bound`]) where that exceeds
    /// the default 45 chunks. What the expert is run with.
    pub fn for_variant(v: Variant) -> EpisodeConfig {
        let d = EpisodeConfig::default();
        EpisodeConfig { max_chunks: v.subtask_bound().map_or(d.max_chunks, |t| (t * HORIZON_CHUNKS_PER_SUBTASK).max(d.max_chunks)), ..d }
    }

    /// Refuses an `execute` outside 1..=[`CHUNK_LEN`].
    pub fn check(&self) -> Result<(), String> {
        if !(1..=CHUNK_LEN).contains(&self.execute) {
            return Err(format!("execute must be 1 to {CHUNK_LEN} actions per query, got {}", self.execute));
        }
        if let Some(p) = &self.perception {
            p.check()?;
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
    /// A horizon task's subtasks done of those it needs ([`Monitor::horizon_progress`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub progress: Option<(u32, u32)>,
    /// A relational task's objects in the container at the end that its relation leaves out
    /// ([`Task::left_out_inside`]; `None` for other tasks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrong_in: Option<u32>,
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

/// Where a stepped episode ([`Runner`]) is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Executing chunks: a chunk's control ticks are pending, a query is due, or one is awaited.
    Acting,
    /// The last chunk ran (or the episode was ended): the scene settles, the arm held still.
    Settling,
    /// Settled and scored: [`Runner::episode`] has the record.
    Done,
}

/// What one [`Runner::tick`] ran.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tick {
    /// The `i`-th control tick (from 1) of the current chunk's setpoints.
    Chunk(usize),
    /// One control tick of the settling hold.
    Settle,
}

/// One episode a control tick at a time: the one episode loop that [`run_episode`], the
/// browser's views and DAgger's rollouts all drive. Its order is fixed: a query is due
/// ([`Runner::next_query`]) when no chunk is running and actions are left in the horizon;
/// the answer ([`Runner::answer`]) is interpolated to the 125 Hz setpoints of its first
/// [`EpisodeConfig::execute`] actions; each [`Runner::tick`] executes one and updates the
/// staged score; after a chunk's last tick the success check may end the episode
/// ([`EpisodeConfig::stop_on_success`]); then the scene settles for
/// [`EpisodeConfig::settle_ticks`] and the episode is scored.
///
/// The policy stays outside: a caller asks it between `next_query` and `answer`, at once or,
/// in the browser, after awaiting a GPU read-back.
pub struct Runner {
    spec: TaskSpec,
    scene: SimScene,
    monitor: Monitor,
    cfg: EpisodeConfig,
    plan: Vec<String>,
    queries: Vec<Query>,
    /// The running chunk's setpoints not yet executed, and how many of its ticks ran.
    pending: VecDeque<Setpoint>,
    chunk_ticks: usize,
    /// Actions executed so far, against the horizon of `max_chunks` chunks.
    executed: usize,
    /// The observation of the query asked and not yet answered.
    awaiting: Option<Observation>,
    phase: Phase,
    settle_left: usize,
    ended: Ended,
    error: Option<String>,
}

impl Runner {
    /// Builds the task's scene; nothing has run yet. `cfg.execute` is clamped to 1..=25.
    pub fn new(spec: &TaskSpec, cfg: &EpisodeConfig) -> Result<Runner, TaskError> {
        let task = Task::new(spec)?;
        let world = task.build()?;
        let plan = task.plan(&world).iter().map(|s| s.prompt.text(&world)).collect();
        let monitor = Monitor::new(&world);
        let cfg = EpisodeConfig { execute: cfg.execute.clamp(1, CHUNK_LEN), ..*cfg };
        Ok(Runner {
            spec: spec.clone(),
            scene: SimScene { task, world },
            monitor,
            cfg,
            plan,
            queries: Vec::new(),
            pending: VecDeque::new(),
            chunk_ticks: 0,
            executed: 0,
            awaiting: None,
            phase: Phase::Acting,
            settle_left: 0,
            ended: Ended::Horizon,
            error: None,
        })
    }

    /// Resets `policy` for this episode with the task's goal prompt; its error ends the
    /// episode ([`Runner::fail`]).
    pub fn start(&mut self, policy: &mut dyn Policy<SimScene>) {
        let prompt = self.scene.task.prompt.text(&self.scene.world);
        if let Err(e) = self.try_start(policy, &prompt) {
            self.fail(e);
        }
    }

    /// Resets `policy` for this episode from `prompt` (the task's own, or one a person typed),
    /// returning its error instead of ending the episode (the page refuses a prompt before the
    /// episode exists). The policy is started on the exact first observation even under
    /// [`EpisodeConfig::perception`]: the prompt is grounded on the scene itself, as the person
    /// who names its objects sees it.
    pub fn try_start(&self, policy: &mut dyn Policy<SimScene>, prompt: &str) -> Result<(), PolicyError> {
        policy.reset(prompt, &Observation::of(&self.scene.world), &self.scene)
    }

    pub fn task(&self) -> &Task {
        &self.scene.task
    }
    pub fn world(&self) -> &World {
        &self.scene.world
    }
    /// What a privileged policy reads at a query.
    pub fn scene(&self) -> &SimScene {
        &self.scene
    }
    pub fn monitor(&self) -> &Monitor {
        &self.monitor
    }
    pub fn config(&self) -> &EpisodeConfig {
        &self.cfg
    }
    pub fn phase(&self) -> Phase {
        self.phase
    }
    /// The subtask texts that follow from the initial scene (the expert's plan).
    pub fn plan(&self) -> &[String] {
        &self.plan
    }
    /// The queries answered so far.
    pub fn queries(&self) -> &[Query] {
        &self.queries
    }
    /// Control ticks left of the running chunk.
    pub fn pending_ticks(&self) -> usize {
        self.pending.len()
    }
    /// Whether a query was asked ([`Runner::next_query`]) and not yet answered.
    pub fn awaiting(&self) -> bool {
        self.awaiting.is_some()
    }
    /// Why the episode ended (meaningful once it settles; [`Ended::Horizon`] before).
    pub fn ended(&self) -> Ended {
        self.ended
    }
    /// The policy's error, when one ended the episode.
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }
    /// Whether the next step is a query: acting, no chunk running, none awaited. (When the
    /// horizon is spent, [`Runner::next_query`] starts the settling instead.)
    pub fn query_due(&self) -> bool {
        self.phase == Phase::Acting && self.pending.is_empty() && self.awaiting.is_none()
    }

    /// The observation to query the policy on, when a query is due; `None` otherwise. When the
    /// horizon is spent it starts the settling instead and returns `None`.
    pub fn next_query(&mut self) -> Option<Observation> {
        if !self.query_due() {
            return None;
        }
        if self.executed >= self.budget() {
            self.settle(Ended::Horizon);
            return None;
        }
        let obs = match &self.cfg.perception {
            Some(p) => Observation::perceived(&self.scene.world, p, self.spec.seed),
            None => Observation::of(&self.scene.world),
        };
        self.awaiting = Some(obs.clone());
        Some(obs)
    }

    /// The policy's answer to the awaited query: a chunk to execute, the policy's "finished"
    /// (`Ok(None)`: the episode ends, [`Ended::Done`]) or its error (the episode ends,
    /// [`Ended::PolicyError`], never a success). Without an awaited query it does nothing.
    pub fn answer(&mut self, answer: Result<Option<Decision>, PolicyError>) {
        let Some(obs) = self.awaiting.take() else { return };
        match answer {
            Ok(Some(d)) => {
                let n = self.cfg.execute.min(self.budget() - self.executed);
                self.executed += n;
                let mut setpoints = interpolate_chunk(&self.scene.world.commanded(), self.scene.world.gripper().command, &d.chunk);
                setpoints.truncate(n * SUBSTEPS);
                self.pending = setpoints.into();
                self.chunk_ticks = 0;
                self.queries.push(Query { observation: obs, actions: d.chunk.actions().to_vec(), labels: d.labels });
            }
            Ok(None) => self.settle(Ended::Done),
            Err(e) => self.fail(e),
        }
    }

    /// Ends the episode because the policy failed (it settles, then is scored; never a success).
    pub fn fail(&mut self, e: PolicyError) {
        self.awaiting = None;
        self.pending.clear();
        self.error = Some(e.0);
        self.settle(Ended::PolicyError);
    }

    /// One control tick: the running chunk's next setpoint, or the settling hold. `None` when
    /// there is nothing to run: a query is due or awaited, or the episode is done.
    pub fn tick(&mut self) -> Option<Tick> {
        if let Some(sp) = self.pending.pop_front() {
            self.scene.world.control_tick(&sp);
            self.monitor.observe(&self.scene.task, &self.scene.world);
            self.chunk_ticks += 1;
            let i = self.chunk_ticks;
            if self.pending.is_empty() && self.cfg.stop_on_success && self.scene.task.success(&self.scene.world) {
                self.settle(Ended::Success);
            }
            return Some(Tick::Chunk(i));
        }
        if self.phase != Phase::Settling {
            return None;
        }
        let hold = Setpoint { pose: self.scene.world.commanded(), gripper: self.scene.world.gripper().command };
        self.scene.world.control_tick(&hold);
        self.monitor.observe(&self.scene.task, &self.scene.world);
        self.settle_left -= 1;
        if self.settle_left == 0 {
            self.phase = Phase::Done;
        }
        Some(Tick::Settle)
    }

    /// Runs up to `n` control ticks; how many ran.
    pub fn ticks(&mut self, n: usize) -> usize {
        (0..n).take_while(|_| self.tick().is_some()).count()
    }

    /// Whether the task's success check holds now (a policy error is never a success).
    pub fn success(&self) -> bool {
        self.error.is_none() && self.scene.task.success(&self.scene.world)
    }

    /// The staged score so far.
    pub fn score(&self) -> StagedScore {
        self.monitor.score(&self.scene.task, &self.scene.world)
    }

    /// The episode's record, once done.
    pub fn episode(&self) -> Option<Episode> {
        (self.phase == Phase::Done).then(|| Episode {
            spec: self.spec.clone(),
            prompt: self.scene.task.prompt.text(&self.scene.world),
            success: self.success(),
            score: self.score(),
            progress: self.monitor.horizon_progress(&self.scene.task, &self.scene.world),
            wrong_in: self.scene.task.left_out_inside(&self.scene.world),
            monitor: self.monitor.clone(),
            queries: self.queries.clone(),
            ticks: self.scene.world.tick(),
            ik_failures: self.scene.world.arm().ik_failures,
            plan: self.plan.clone(),
            ended: self.ended,
            error: self.error.clone(),
        })
    }

    /// The episode's record, once done (without copying what it ran); the runner back before.
    pub fn into_episode(self) -> Result<Episode, Box<Runner>> {
        if self.phase != Phase::Done {
            return Err(Box::new(self));
        }
        Ok(self.record())
    }

    fn record(self) -> Episode {
        let success = self.success();
        let score = self.score();
        let progress = self.monitor.horizon_progress(&self.scene.task, &self.scene.world);
        let wrong_in = self.scene.task.left_out_inside(&self.scene.world);
        Episode {
            spec: self.spec,
            prompt: self.scene.task.prompt.text(&self.scene.world),
            success,
            score,
            progress,
            wrong_in,
            monitor: self.monitor,
            queries: self.queries,
            ticks: self.scene.world.tick(),
            ik_failures: self.scene.world.arm().ik_failures,
            plan: self.plan,
            ended: self.ended,
            error: self.error,
        }
    }

    fn budget(&self) -> usize {
        self.cfg.max_chunks * CHUNK_LEN
    }

    fn settle(&mut self, why: Ended) {
        if self.phase != Phase::Acting {
            return;
        }
        self.ended = why;
        self.phase = Phase::Settling;
        self.settle_left = self.cfg.settle_ticks;
        if self.settle_left == 0 {
            self.phase = Phase::Done;
        }
    }
}

/// Runs one episode; `on_chunk` sees the world before every query and once at the end.
pub fn run_episode(
    spec: &TaskSpec,
    policy: &mut dyn Policy<SimScene>,
    cfg: &EpisodeConfig,
    on_chunk: &mut dyn FnMut(&World, Option<&Decision>),
) -> Result<Episode, TaskError> {
    run_episode_ticks(spec, policy, cfg, on_chunk, &mut |_, _| {})
}

/// [`run_episode`], with `on_tick(world, i)` called after the `i`-th control tick of every
/// chunk (`i` from 1 to the chunk's setpoints), so a caller can observe the world between
/// queries (the demonstrations' phase-shifted observations). A [`Runner`] driven to the end
/// with `policy` answering every query at once.
pub fn run_episode_ticks(
    spec: &TaskSpec,
    policy: &mut dyn Policy<SimScene>,
    cfg: &EpisodeConfig,
    on_chunk: &mut dyn FnMut(&World, Option<&Decision>),
    on_tick: &mut dyn FnMut(&World, usize),
) -> Result<Episode, TaskError> {
    let mut run = Runner::new(spec, cfg)?;
    run.start(policy);
    while run.phase() != Phase::Done {
        if let Some(obs) = run.next_query() {
            let answer = policy.act(&obs, &run.scene);
            if let Ok(Some(d)) = &answer {
                on_chunk(&run.scene.world, Some(d));
            }
            run.answer(answer);
        } else if let Some(Tick::Chunk(i)) = run.tick() {
            on_tick(&run.scene.world, i);
        }
    }
    on_chunk(&run.scene.world, None);
    Ok(run.record())
}
