//! VIMA-Bench's four levels of generalization, as explicit lists of tasks; the episodes of a
//! split come from one master seed ([`crate::vima::tasks::episodes`]).
//!
//! - **L1, placement**: the training tasks and objects, new poses (new seeds).
//! - **L2, combinatorial**: the training tasks; the task's objects are combinations of seen
//!   shapes and seen colours that training never shows ([`HELD_OUT_COMBINATIONS`]).
//! - **L3, novel objects**: the training tasks; each task object has a shape or a colour that
//!   training never shows ([`NOVEL_DRAGGED`], [`NOVEL_BASES`], [`NOVEL_COLOURS`]).
//! - **L4, novel tasks**: the held-out templates ([`VimaTask::HELD_OUT`]) with seen objects.
//!
//! Distractors are always seen combinations. The training split draws only seen
//! combinations of the twelve seen tasks. Episode seeds come from one master seed, one
//! ChaCha stream per split and task, so that training and evaluation never share a scene.
//!
//! [`HELD_OUT_COMBINATIONS`]: crate::vima::objects::HELD_OUT_COMBINATIONS
//! [`NOVEL_DRAGGED`]: crate::vima::objects::NOVEL_DRAGGED
//! [`NOVEL_BASES`]: crate::vima::objects::NOVEL_BASES
//! [`NOVEL_COLOURS`]: crate::vima::objects::NOVEL_COLOURS
use crate::prelude::*;
use crate::vima::task::{VimaError, VimaTask};
use core::fmt;
use serde::{Deserialize, Serialize};

/// An evaluation level.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Level {
    L1,
    L2,
    L3,
    L4,
}

impl Level {
    pub const ALL: [Level; 4] = [Level::L1, Level::L2, Level::L3, Level::L4];
    pub fn name(self) -> &'static str {
        match self {
            Level::L1 => "L1",
            Level::L2 => "L2",
            Level::L3 => "L3",
            Level::L4 => "L4",
        }
    }
    /// The tasks evaluated at this level.
    pub fn tasks(self) -> &'static [VimaTask] {
        match self {
            Level::L4 => &VimaTask::HELD_OUT,
            _ => &VimaTask::SEEN,
        }
    }
}

/// Where an episode's objects and task come from: training, or one evaluation level.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    Eval(Level),
}

impl Split {
    pub const ALL: [Split; 5] =
        [Split::Train, Split::Eval(Level::L1), Split::Eval(Level::L2), Split::Eval(Level::L3), Split::Eval(Level::L4)];
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Eval(l) => l.name(),
        }
    }
    /// The tasks of the split.
    pub fn tasks(self) -> &'static [VimaTask] {
        match self {
            Split::Train => &VimaTask::SEEN,
            Split::Eval(l) => l.tasks(),
        }
    }
    /// The random stream of the split's episodes ([`crate::vima::tasks::episodes`]).
    pub(crate) fn stream(self) -> u64 {
        match self {
            Split::Train => 0,
            Split::Eval(l) => 1 + l as u64,
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl core::str::FromStr for Split {
    type Err = VimaError;
    fn from_str(s: &str) -> Result<Self, VimaError> {
        Split::ALL.iter().copied().find(|x| x.name().eq_ignore_ascii_case(s)).ok_or_else(|| VimaError::UnknownLevel(s.to_string()))
    }
}
