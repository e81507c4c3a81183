//! One episode of a learned policy traced beside the scripted expert: at every query, the
//! subtask the scene needs next, where the tool is and what it holds, and the motion that the
//! policy's chunk and the expert's chunk (re-planned from that exact world state, as DAgger's
//! labeller does) ask for. A diagnostic of *what* a policy gets wrong in closed loop: a chunk
//! that never turns, a grasp that closes early, a stall beside the goal (`istar trace`).
use crate::agent::ModelPolicy;
use crate::prelude::*;
use crate::robot::chunk::Action;
use crate::robot::observation::Observation;
use crate::sim::episode::{run_episode, Decision, Ended, EpisodeConfig, Policy, PolicyError, SimScene};
use crate::sim::expert::Relabeller;
use crate::sim::score::StagedScore;
use crate::sim::tasks::TaskSpec;
use serde::{Deserialize, Serialize};

/// A chunk's whole motion: the translation (metres) and rotation vector (radians) summed over
/// its actions, and the gripper command of its last action.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    pub translation: [f32; 3],
    pub rotation: [f32; 3],
    pub gripper: f32,
}

impl Motion {
    pub fn of(actions: &[Action]) -> Motion {
        let mut m = Motion::default();
        for a in actions {
            for i in 0..3 {
                m.translation[i] += a.dpos[i];
                m.rotation[i] += a.drot[i];
            }
        }
        m.gripper = actions.last().map(|a| a.gripper).unwrap_or(0.0);
        m
    }
    /// Length of the translation, metres.
    pub fn distance(&self) -> f32 {
        self.translation.iter().map(|v| v * v).sum::<f32>().sqrt()
    }
    /// Angle of the rotation, radians.
    pub fn angle(&self) -> f32 {
        self.rotation.iter().map(|v| v * v).sum::<f32>().sqrt()
    }
}

/// One query of a traced episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceRow {
    pub query: usize,
    /// The subtask the expert, planning from this state, works on ("open the lid").
    pub needed: String,
    /// What the policy's read-back names (methods with a projector).
    pub read_back: Option<String>,
    /// Tool centre point, metres (base frame).
    pub tcp: [f32; 3],
    /// Angle between the tool's axis and straight down, radians (a pour tilts it).
    pub tool_tilt: f32,
    /// The object in the gripper, by name.
    pub held: Option<String>,
    /// What the policy's chunk does; `None` when the policy failed (see `error`).
    pub policy: Option<Motion>,
    /// What the expert's chunk from the same state does.
    pub expert: Motion,
    pub error: Option<String>,
}

/// A traced episode.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Trace {
    pub spec: TaskSpec,
    pub prompt: String,
    pub success: bool,
    pub score: StagedScore,
    /// Why the episode ended.
    pub ended: Ended,
    /// The policy's error that ended it (at the start, or at the last row's query).
    pub error: Option<String>,
    pub rows: Vec<TraceRow>,
}

struct Traced<'a> {
    policy: &'a mut ModelPolicy,
    relabeller: Option<Relabeller>,
    rows: Vec<TraceRow>,
}

impl Policy<SimScene> for Traced<'_> {
    fn reset(&mut self, prompt: &str, first: &Observation, scene: &SimScene) -> Result<(), PolicyError> {
        self.relabeller = Some(Relabeller::new(scene.task(), scene.world()));
        self.rows.clear();
        self.policy.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: &SimScene) -> Result<Option<Decision>, PolicyError> {
        let world = scene.world();
        let relabeller = self.relabeller.as_mut().ok_or_else(|| PolicyError("the trace was not reset for an episode".into()))?;
        let (chunk, subtask) = relabeller.label(world);
        let tcp = world.tcp();
        let held = world.grasped().and_then(|id| world.body(id)).map(|b| b.desc.name());
        let result = self.policy.next(obs);
        let (decision, read_back, error) = match &result {
            Ok((d, insight)) => (Some(d), insight.subprompt.clone(), None),
            Err(e) => (None, None, Some(e.to_string())),
        };
        self.rows.push(TraceRow {
            query: self.rows.len(),
            needed: subtask.prompt.text(world),
            read_back,
            tcp: [tcp.pos.x as f32, tcp.pos.y as f32, tcp.pos.z as f32],
            tool_tilt: crate::sim::world::tilt_from_down(&tcp.rot) as f32,
            held,
            policy: decision.map(|d| Motion::of(d.chunk.actions())),
            expert: Motion::of(chunk.actions()),
            error,
        });
        Ok(Some(result?.0))
    }
}

/// Plays one episode of `spec` with `policy`, the expert re-planned beside it at every query.
/// A policy error ends the episode: it is the trace's `error`, and the last row's when a
/// query raised it.
pub fn trace_episode(policy: &mut ModelPolicy, spec: &TaskSpec, cfg: &EpisodeConfig) -> Result<Trace, String> {
    let mut traced = Traced { policy, relabeller: None, rows: Vec::new() };
    let ep = run_episode(spec, &mut traced, cfg, &mut |_, _| {}).map_err(|e| e.to_string())?;
    Ok(Trace {
        spec: spec.clone(),
        prompt: ep.prompt,
        success: ep.success,
        score: ep.score,
        ended: ep.ended,
        error: ep.error,
        rows: traced.rows,
    })
}
