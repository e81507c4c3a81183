//! The iSTAR network: a pre-action backbone that extracts object/action concepts (eq. 1),
//! a dynamic implicit concept graph (eqs. 2–6) trained with the structure loss (eq. 7),
//! a subtask prompt projector into the action policy's prompt space, and the action policy
//! (a second backbone instance plus an action head).
//!
//! Every equation of the paper lives in exactly one function whose doc comment names it
//! (`grep -i "(eq. " core/src/model`).

#[allow(unused_imports)]
use crate::prelude::*;
pub mod config;
pub mod describe;
pub mod encoder;
pub mod graph;
pub mod loss;
pub mod method;
pub mod policy;
pub mod projector;
pub mod tensors;
pub mod weights;

#[cfg(test)]
mod tests;

pub use config::Method;
pub use config::{HeadKind, IstarConfig, Layout, ProjectorKind};
pub use encoder::{Backbone, PromptEncoder};
pub use graph::{ConceptGraph, GraphOutput, GruCell, MultiHeadAttention};
pub use loss::{ActionTarget, Losses, StepTarget};
pub use method::{ActionPrediction, GraphState, IstarModel, ParamCounts, Stage, StepExtras, StepOutput};
pub use policy::{ActionHead, ChunkHead, PrimitiveHead};
pub use projector::SubpromptProjector;

use core::fmt;

/// One token of a (multimodal) prompt: a word of the closed vocabulary, or a reference to an object slot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PromptToken {
    /// A word id in `0..cfg.vocab_size`.
    Word(u32),
    /// A reference to object slot `i` of the same [`StepInput`].
    Object(usize),
}

/// What the policy sees at one control step.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepInput {
    /// Goal prompt, `1..=cfg.max_prompt_len` tokens.
    pub prompt: Vec<PromptToken>,
    /// One feature vector per object slot, each of length `cfg.obj_feat_dim`, at most
    /// `cfg.max_objects` slots. The first 3 features are the object's position (used for edges).
    pub objects: Vec<Vec<f32>>,
    /// Proprioception, length `cfg.proprio_dim`.
    pub proprio: Vec<f32>,
}

/// Shape/content errors of the model's public API.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelError {
    /// The batch has no samples.
    EmptyBatch,
    /// A prompt (goal, subtask list or subprompt) has no tokens.
    EmptyPrompt { sample: usize },
    /// A prompt is longer than allowed.
    PromptTooLong { sample: usize, len: usize, max: usize },
    /// More object slots than `cfg.max_objects`.
    TooManyObjects { sample: usize, count: usize, max: usize },
    /// An object feature vector has the wrong length.
    ObjectFeatureLength { sample: usize, object: usize, len: usize, expected: usize },
    /// The proprio vector has the wrong length.
    ProprioLength { sample: usize, len: usize, expected: usize },
    /// A word id outside the vocabulary.
    WordOutOfVocab { sample: usize, word: u32, vocab: usize },
    /// A prompt token refers to an object slot the sample does not have.
    MissingObject { sample: usize, slot: usize, objects: usize },
    /// Per-sample side inputs (targets, subtask lists, graph state) do not match the batch.
    BatchMismatch { what: &'static str, got: usize, expected: usize },
    /// Something the method needs was not given, or a target of the wrong kind.
    Missing(&'static str),
    /// A target value is out of range (node index, bin, chunk length).
    BadTarget { sample: usize, what: &'static str },
    /// The configuration is inconsistent.
    BadConfig(String),
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use ModelError::*;
        match self {
            EmptyBatch => write!(f, "empty batch"),
            EmptyPrompt { sample } => write!(f, "sample {sample}: empty prompt"),
            PromptTooLong { sample, len, max } => {
                write!(f, "sample {sample}: prompt has {len} tokens, at most {max} allowed")
            }
            TooManyObjects { sample, count, max } => {
                write!(f, "sample {sample}: {count} objects, at most {max} allowed")
            }
            ObjectFeatureLength { sample, object, len, expected } => {
                write!(f, "sample {sample}: object {object} has {len} features, expected {expected}")
            }
            ProprioLength { sample, len, expected } => {
                write!(f, "sample {sample}: proprio has {len} values, expected {expected}")
            }
            WordOutOfVocab { sample, word, vocab } => {
                write!(f, "sample {sample}: word id {word} is outside the vocabulary of {vocab}")
            }
            MissingObject { sample, slot, objects } => {
                write!(f, "sample {sample}: prompt refers to object slot {slot}, but the sample has {objects} objects")
            }
            BatchMismatch { what, got, expected } => {
                write!(f, "{what}: got {got} entries for a batch of {expected}")
            }
            Missing(what) => write!(f, "missing input: {what}"),
            BadTarget { sample, what } => write!(f, "sample {sample}: bad target: {what}"),
            BadConfig(msg) => write!(f, "bad config: {msg}"),
        }
    }
}

impl core::error::Error for ModelError {}
