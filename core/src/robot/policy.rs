//! The one face of every chunk policy: the scripted expert, iSTAR and every baseline, in the
//! simulator, in the browser and on a UR3. A policy is started once per episode from the
//! goal prompt and the first observation ([`Policy::reset`]), then answers each query with
//! the next chunk of 25 actions ([`Policy::act`]), and says what it inferred on the way
//! ([`Policy::insight`]: what the page's panels show).
//!
//! What a policy sees beyond its observations is its [`Scene`]: a policy on a robot sees
//! nothing else (`()`), one in the simulator may see the task and the world
//! (`sim::episode::SimScene`), which only privileged policies read (the scripted expert, the
//! labellers that wrap a learned policy for DAgger and evaluation). A learned policy is a
//! `Policy<S>` for every scene, so the same value runs in all three places; the expert is a
//! policy of the simulator's scene only, and the type system keeps it off a robot.
use crate::prelude::*;
use crate::robot::chunk::ActionChunk;
use crate::robot::observation::Observation;
use serde::{Deserialize, Serialize};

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

/// What a policy may see beyond its observations, and how it labels its actions.
pub trait Scene {
    /// What a privileged policy says each action is for (the expert: its subtask); `()` where
    /// nobody can tell.
    type Label: Clone + core::fmt::Debug;
}

/// A robot's scene: nothing beyond the observations.
impl Scene for () {
    type Label = ();
}

/// What a policy returns for one query.
#[derive(Clone, Debug)]
pub struct Decision<L = ()> {
    pub chunk: ActionChunk,
    /// What each action is for, where the policy knows it.
    pub labels: Option<Vec<L>>,
}

impl<L> Decision<L> {
    /// A chunk without labels (what every learned policy returns).
    pub fn unlabelled(chunk: ActionChunk) -> Self {
        Decision { chunk, labels: None }
    }
}

/// What a learned policy inferred at one query.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Insight {
    /// The read-back subprompt (nearest candidate of the task's subtask vocabulary), e.g.
    /// "open the lid"; `None` for methods without a projector.
    pub subprompt: Option<String>,
    /// Index of that candidate in [`Insight::candidates`].
    pub subprompt_index: Option<usize>,
    /// Cosine similarity of the read-back.
    pub similarity: f32,
    /// The candidates read back against.
    pub candidates: Vec<String>,
    /// Node labels: one per object token ("the red cube", …), then "action".
    pub nodes: Vec<String>,
    /// Attribute gate per node (eq. 2), averaged over channels; empty without the graph.
    pub attribute_gate: Vec<f32>,
    /// Order gate per node (eq. 4), averaged over channels.
    pub order_gate: Vec<f32>,
    /// Attention over nodes (eq. 6), `nodes × nodes`, averaged over heads.
    pub attention: Vec<Vec<f32>>,
}

/// The face every chunk policy shares.
pub trait Policy<S: Scene + ?Sized = ()> {
    /// Starts an episode from its goal prompt and its first observation; an error ends the
    /// episode before its first query. `scene` is there for privileged policies.
    fn reset(&mut self, prompt: &str, first: &Observation, scene: &S) -> Result<(), PolicyError>;
    /// The next chunk; `Ok(None)` when the policy considers the task finished, an error when
    /// it could not answer (the episode ends, and says so: it is never taken for "finished").
    /// Learned policies read `obs` only.
    fn act(&mut self, obs: &Observation, scene: &S) -> Result<Option<Decision<S::Label>>, PolicyError>;
    /// What the policy inferred at its last query, where it says (a learned model does; the
    /// scripted expert does not).
    fn insight(&self) -> Option<&Insight> {
        None
    }
}
