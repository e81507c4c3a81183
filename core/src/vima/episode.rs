//! A VIMA-style episode: the policy is queried once per primitive, up to the task's
//! horizon; each primitive is executed whole by the arm; the goal stages are checked after
//! every primitive and the episode ends at success (VIMA-Bench's `done`).
use crate::prelude::*;
use crate::robot::observation::Observation;
use crate::robot::policy::PolicyError;
use crate::sim::world::World;
use crate::vima::objects::{grasp_yaw_offset, symmetry};
use crate::vima::primitive::{execute, waypoints, PickPlace, TablePose};
use crate::vima::prompt::MultiPrompt;
use crate::vima::tasks::{yaw_of, Goal, VimaError, VimaInstance, VimaSpec};
use core::f32::consts::{FRAC_PI_2, PI};
use serde::{Deserialize, Serialize};

/// A VIMA-style episode as privileged policies see it: the task instance and its world.
#[derive(Clone, Copy)]
pub struct VimaScene<'a> {
    pub task: &'a VimaInstance,
    pub world: &'a World,
}

/// The face of every VIMA-style policy, one primitive per query, with the verbs of the chunk
/// policies' face ([`crate::robot::policy::Policy`]): the oracle and every trained model.
pub trait VimaPolicy {
    /// Starts an episode from its multimodal prompt and first observation; an error ends the
    /// episode before its first primitive. `scene` is there for privileged policies (the
    /// oracle) and for what the evaluation reads back against.
    fn reset(&mut self, prompt: &MultiPrompt, first: &Observation, scene: VimaScene<'_>) -> Result<(), PolicyError>;
    /// The next primitive, `Ok(None)` when the policy considers the task finished, or an error
    /// that ends the episode (recorded in [`VimaEpisode::error`], never a success). Learned
    /// policies read `obs` (and the prompt).
    fn act(&mut self, obs: &Observation, scene: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError>;
}

/// How far an episode has got through its goal stages.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Stages reached, in order.
    pub reached: usize,
    /// A later stage's watched goal held before its turn (the ordered tasks fail on it).
    pub violated: bool,
}

impl Progress {
    /// Checks the world after a primitive: the next stage may be reached (one per primitive).
    pub fn update(&mut self, task: &VimaInstance, w: &World) {
        if self.reached < task.stages.len() && task.stages[self.reached].holds(w) {
            self.reached += 1;
        }
        let future = task.stages.iter().skip(self.reached + 1);
        if future.flat_map(|s| s.watch.iter()).any(|g| g.holds(w)) {
            self.violated = true;
        }
    }

    /// Every stage reached in order.
    pub fn success(&self, task: &VimaInstance) -> bool {
        self.reached == task.stages.len() && !self.violated
    }
}

/// The oracle: reads the true state and emits, for the first goal of the current stage
/// that does not hold, the primitive that makes it hold. A placement that missed is simply
/// tried again at the next query.
#[derive(Default)]
pub struct OraclePolicy {
    task: Option<VimaInstance>,
    progress: Progress,
    /// The goal the last primitive was for (the subtask label of a demonstration).
    pub last_goal: Option<Goal>,
}

impl OraclePolicy {
    pub fn new() -> OraclePolicy {
        OraclePolicy::default()
    }
}

impl VimaPolicy for OraclePolicy {
    fn reset(&mut self, _prompt: &MultiPrompt, _first: &Observation, scene: VimaScene<'_>) -> Result<(), PolicyError> {
        self.task = Some(scene.task.clone());
        self.progress = Progress::default();
        Ok(())
    }

    fn act(&mut self, _obs: &Observation, scene: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
        let w = scene.world;
        let task = self.task.as_ref().ok_or_else(|| PolicyError("the oracle was not reset for an episode".into()))?;
        if w.tick() > 0 {
            self.progress.update(task, w);
        }
        let Some(stage) = task.stages.get(self.progress.reached) else { return Ok(None) };
        let Some(goal) = stage.goals.iter().find(|g| !g.holds(w)) else { return Ok(None) };
        self.last_goal = Some(goal.clone());
        Ok(Some(oracle_primitive(w, goal)))
    }
}

/// Wraps an angle into (−period/2, period/2].
fn wrap(a: f32, period: f32) -> f32 {
    let mut a = libm::fmodf(a, period);
    if a > period / 2.0 {
        a -= period;
    } else if a <= -period / 2.0 {
        a += period;
    }
    a
}

/// The primitive that brings a goal about.
pub fn oracle_primitive(w: &World, goal: &Goal) -> PickPlace {
    let obj = goal.object();
    let desc = w.desc(obj);
    let pose = w.pose(obj);
    let o = yaw_of(&pose);
    let round = symmetry(desc.shape).is_none();
    // The gripper is the same after a half turn; a cube or cross also after a quarter turn.
    let grip_period = if matches!(desc.shape, crate::sim::Shape::Cube | crate::sim::Shape::Cross) { FRAC_PI_2 } else { PI };
    let g0 = if round { 0.0 } else { wrap(o + grasp_yaw_offset(desc.shape), grip_period) };
    // Where the gripper puts the object down, and the heading that gives it the wanted one
    // (the nearest to the pick heading among those equivalent under the object's symmetry).
    let place = |g_pick: f32| -> (f32, f32, f32) {
        let rel = o - g_pick;
        let nearest = |want: f32, period: f32| g_pick + wrap(want - rel - g_pick, period);
        match *goal {
            Goal::At { placement, .. } => {
                let g = match symmetry(desc.shape) {
                    None => g_pick,
                    Some(p) => nearest(placement.yaw, p),
                };
                (placement.x, placement.y, g)
            }
            Goal::Inside { base, slot, .. } => {
                let bp = w.pose(base);
                let at = bp * rapier3d::prelude::Vec3::new(slot[0], slot[1], 0.0);
                // Line the object up with the base's x axis, along which the slots lie.
                let g = if round { g_pick } else { nearest(yaw_of(&bp), PI) };
                (at.x, at.y, g)
            }
        }
    };
    // The equivalent grasps, those that keep the wrist nearest its middle at both ends first;
    // the first whose motion the arm can follow without leaving its IK branch (how far the
    // wrist can turn depends on where the tool is). A turn too large for any of them is split:
    // at most a quarter turn now, the rest at the next query (from the horizon's slack).
    let mut options: Vec<(f32, f32, (f32, f32, f32))> = (-2..=2)
        .map(|k| {
            let g = g0 + k as f32 * grip_period;
            let (x, y, gp) = place(g);
            (g.abs().max(gp.abs()), g, (x, y, gp))
        })
        .collect();
    options.sort_by(|a, b| a.0.total_cmp(&b.0));
    let primitive = |g: f32, (x, y, gp): (f32, f32, f32)| PickPlace {
        pick: TablePose { x: pose.translation.x, y: pose.translation.y, yaw: g },
        place: TablePose { x, y, yaw: gp },
    };
    let feasible = |p: &PickPlace| crate::sim::expert::reachable(w, &waypoints(w, p).0);
    for (_, g, at) in &options {
        let p = primitive(*g, *at);
        if feasible(&p) {
            return p;
        }
    }
    for (_, g, (x, y, gp)) in &options {
        let p = primitive(*g, (*x, *y, g + (gp - g).clamp(-FRAC_PI_2, FRAC_PI_2)));
        if feasible(&p) {
            return p;
        }
    }
    let (_, g, at) = options[0];
    primitive(g, at)
}

/// One primitive of an episode.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Step {
    pub observation: Observation,
    pub primitive: PickPlace,
    /// The object the fingers closed on.
    pub picked: Option<u16>,
    /// Stages reached after it.
    pub reached: usize,
}

/// The record of a VIMA-style episode.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct VimaEpisode {
    pub spec: VimaSpec,
    pub prompt: MultiPrompt,
    pub prompt_text: String,
    pub success: bool,
    pub progress: Progress,
    pub steps: Vec<Step>,
    pub horizon: usize,
    pub oracle_steps: usize,
    pub ticks: u64,
    pub ik_failures: u32,
    /// Every object's pose at the end: x, y, z of its origin and its heading.
    pub final_poses: Vec<[f32; 4]>,
    /// The policy's error, when one ended the episode (then never a success).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Runs one episode; `on_chunk` sees the world before every chunk of motion.
pub fn run_vima_episode(spec: &VimaSpec, policy: &mut dyn VimaPolicy, on_chunk: &mut dyn FnMut(&World)) -> Result<VimaEpisode, VimaError> {
    let task = VimaInstance::new(spec)?;
    let mut world = task.build()?;
    let mut error = policy.reset(&task.prompt, &Observation::of(&world), VimaScene { task: &task, world: &world }).err();
    let mut progress = Progress::default();
    let mut steps = Vec::new();
    for _ in 0..task.horizon() {
        if error.is_some() {
            break;
        }
        let obs = Observation::of(&world);
        let primitive = match policy.act(&obs, VimaScene { task: &task, world: &world }) {
            Ok(Some(p)) => p,
            Ok(None) => break,
            Err(e) => {
                error = Some(e);
                break;
            }
        };
        let exec = execute(&mut world, &primitive, on_chunk);
        progress.update(&task, &world);
        steps.push(Step { observation: obs, primitive, picked: exec.picked.map(|id| id.0), reached: progress.reached });
        if progress.success(&task) || progress.violated {
            break;
        }
    }
    Ok(VimaEpisode {
        spec: spec.clone(),
        prompt_text: task.prompt.text(&world),
        prompt: task.prompt.clone(),
        success: error.is_none() && progress.success(&task),
        progress,
        steps,
        horizon: task.horizon(),
        oracle_steps: task.oracle_steps,
        ticks: world.tick(),
        ik_failures: world.arm().ik_failures,
        final_poses: world
            .ids()
            .map(|id| {
                let p = world.pose(id);
                [p.translation.x, p.translation.y, p.translation.z, yaw_of(&p)]
            })
            .collect(),
        error: error.map(|e| e.0),
    })
}

/// Runs the oracle on one episode.
pub fn oracle_episode(spec: &VimaSpec) -> Result<VimaEpisode, VimaError> {
    run_vima_episode(spec, &mut OraclePolicy::new(), &mut |_| {})
}
