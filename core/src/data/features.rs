//! Observation → model input: one feature vector per object token, proprioception, and the
//! model configuration that matches them.
use crate::data::vocab::{PromptError, Vocab};
use crate::model::{IstarConfig, Method, PromptToken, StepInput};
use crate::prelude::*;
use crate::sim::object::{Colour, Shape};
use crate::sim::observation::{Observation, ObjectToken};
use crate::sim::prompt::Prompt;

/// Features per object: position (3, first: the graph's edges read it), orientation
/// quaternion (4), size (3), shape one-hot (7), colour one-hot (10), seen by the wrist
/// camera (1), position in the gripper frame (3, zero when not seen).
pub const OBJ_FEAT_DIM: usize = 3 + 4 + 3 + Shape::ALL.len() + Colour::ALL.len() + 1 + 3;
/// Object slots the models take (the suite's scenes have at most 8 tokens).
pub const MAX_OBJECTS: usize = 10;

/// Model size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelSize {
    /// ≈ 2M parameters for the goal-only policy (VIMA-Small-like).
    Small,
    /// ≈ 4.5M for the goal-only policy (VIMA-Large-like).
    Large,
}

/// The model configuration for the real-world suite.
pub fn suite_config(method: Method, size: ModelSize) -> IstarConfig {
    let base = match size {
        ModelSize::Small => IstarConfig::small(method),
        ModelSize::Large => IstarConfig::large(method),
    };
    base.with_vocab_size(Vocab::suite().len()).with_obj_feat_dim(OBJ_FEAT_DIM).with_max_objects(MAX_OBJECTS)
}

/// The feature vector of one object token.
pub fn object_features(t: &ObjectToken, wrist: Option<&ObjectToken>) -> Vec<f32> {
    let mut f = Vec::with_capacity(OBJ_FEAT_DIM);
    f.extend_from_slice(&t.position);
    f.extend_from_slice(&t.orientation);
    f.extend_from_slice(&t.size);
    f.extend(Shape::ALL.iter().map(|s| if *s == t.shape { 1.0 } else { 0.0 }));
    f.extend(Colour::ALL.iter().map(|c| if *c == t.colour { 1.0 } else { 0.0 }));
    match wrist {
        Some(w) => {
            f.push(1.0);
            f.extend_from_slice(&w.position);
        }
        None => f.extend_from_slice(&[0.0; 4]),
    }
    f
}

/// The model's input for one observation and an already encoded prompt.
pub fn step_input(obs: &Observation, prompt: Vec<PromptToken>) -> StepInput {
    let objects = obs
        .overhead
        .iter()
        .map(|t| object_features(t, obs.wrist.iter().find(|w| w.slot == t.slot)))
        .collect();
    StepInput { prompt, objects, proprio: obs.proprio().to_vec() }
}

/// Encodes a structured prompt against an observation and builds the step input.
pub fn encode(vocab: &Vocab, prompt: &Prompt, obs: &Observation) -> Result<StepInput, PromptError> {
    Ok(step_input(obs, vocab.encode(prompt, obs)?))
}
