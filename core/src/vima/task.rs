//! The VIMA-style tasks by name ([`VimaTask`]: VIMA-Bench's names, prompt templates, which
//! are held out) and why a spec is refused ([`VimaError`]). The levels list tasks from here,
//! and the scenes of [`crate::vima::tasks`] are sampled for them, so neither depends on the
//! other through this module.
use crate::prelude::*;
use crate::sim::world::SceneError;
use core::fmt;
use serde::{Deserialize, Serialize};

/// The tasks, named as VIMA-Bench names them.
///
/// VIMA-Bench's `sweep_without_exceeding` (L1–L2) and `sweep_without_touching` (L4) are not
/// here: they push a heap of small particles with a spatula into a region, which needs a
/// push primitive, a spatula tool and many small bodies; the UR3's parallel gripper and the
/// pick-and-place primitive do not fit them cleanly. L1–L2 therefore have 12 tasks, L3 the
/// same 12 (VIMA-Bench's L3 is L2 without `sweep_without_exceeding`), and L4 three.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VimaTask {
    /// "put {dragged} into {base}": both named by object crops. VIMA-Bench: the same
    /// (`visual_manipulation`), with one to two distractors; success when the dragged object
    /// lies within the base.
    VisualManipulation,
    /// "put the {colour} object in {scene} into the {colour} object": the objects are named by
    /// colour words and a scene image. VIMA-Bench names them by texture; here colours stand in.
    SceneUnderstanding,
    /// "rotate {dragged} {θ} degrees" (anticlockwise seen from above, θ ∈ {30, 60, 120, 150}).
    /// VIMA-Bench draws θ from 30–150° the same way; success is the heading within 15° of the
    /// target modulo the shape's symmetry and the position within 3 cm of where it was. Round
    /// objects are never the one rotated.
    Rotate,
    /// "rearrange to this {scene}": two or three objects to new poses, one distractor to leave
    /// where it is. Success: every object of the scene image within 3 cm and 15° of its pose
    /// there (VIMA-Bench checks the same with its own thresholds).
    Rearrange,
    /// "rearrange objects to this setup {scene} and then restore": the rearrangement must be
    /// reached first, then the original poses. VIMA-Bench: the same; it tracks the first phase
    /// the same way, after each primitive.
    RearrangeThenRestore,
    /// "{a} is daxer than {b} put the daxer {object} into {base}": a made-up comparative defined
    /// by two example crops that differ in size (bigger or smaller); the scene has the object in
    /// a small and a large version. VIMA-Bench also defines adjectives by size (and height);
    /// here only by size.
    NovelAdj,
    /// "this is a dax {crop} this is a blicket {crop} put the dax into the blicket": made-up
    /// nouns bound to a dragged and a base object by crops, as in VIMA-Bench.
    NovelNoun,
    /// "twist is rotating an object by a fixed angle from {scene} to {scene} now twist all
    /// {colour} objects": the angle is shown only by an example object in two scene images;
    /// one or two objects have the colour. VIMA-Bench: the same with textures.
    Twist,
    /// "put objects in this order {scene} {scene} [{scene}]": each scene image shows one more
    /// object moved; the moves must happen in that order (a later image reached before an
    /// earlier one fails). VIMA-Bench's `follow_order` stacks objects in the shown order; here
    /// objects go to table poses, since the gripper's primitive is not a stacking one.
    FollowOrder,
    /// "put all objects with the same shape as {crop} into {base}": two objects share the
    /// shape, in different colours. VIMA-Bench calls it `same_shape` ("same profile").
    SameShape,
    /// "first put {object} into {base} then put the object that was previously at its {north,
    /// south, east, west} into the same {base}": north is away from the robot (+x), west its
    /// left (+y). VIMA-Bench: the same.
    ManipulateOldNeighbor,
    /// "put {object} into {base} then {base} finally restore it into its original position":
    /// the bases in order, then back within 3 cm and 15°. VIMA-Bench: the same with up to three
    /// bases; here two.
    PickInOrderThenRestore,
    /// L4. `novel_adj` and `novel_noun` in one prompt: "this is a dax {crop} {a} is blicker
    /// than {b} put the blicker dax into {base}".
    NovelAdjAndNoun,
    /// L4. "follow this motion for {object} {scene} {scene} [{scene}]": one object through two or
    /// three poses in order. VIMA-Bench: the same.
    FollowMotion,
    /// L4. "put all objects with the same colour as {crop} into {base}". VIMA-Bench's
    /// `same_texture`, with colours for textures.
    SameTexture,
}

impl VimaTask {
    /// The tasks of training and of L1–L3.
    pub const SEEN: [VimaTask; 12] = [
        VimaTask::VisualManipulation,
        VimaTask::SceneUnderstanding,
        VimaTask::Rotate,
        VimaTask::Rearrange,
        VimaTask::RearrangeThenRestore,
        VimaTask::NovelAdj,
        VimaTask::NovelNoun,
        VimaTask::Twist,
        VimaTask::FollowOrder,
        VimaTask::SameShape,
        VimaTask::ManipulateOldNeighbor,
        VimaTask::PickInOrderThenRestore,
    ];
    /// L4's held-out templates: no training episode has them.
    pub const HELD_OUT: [VimaTask; 3] = [VimaTask::NovelAdjAndNoun, VimaTask::FollowMotion, VimaTask::SameTexture];
    /// Every task, L1–L3's twelve first, then L4's three.
    pub const ALL: [VimaTask; 15] = concat(VimaTask::SEEN, VimaTask::HELD_OUT);

    /// VIMA-Bench's name.
    pub fn name(self) -> &'static str {
        match self {
            VimaTask::VisualManipulation => "visual_manipulation",
            VimaTask::SceneUnderstanding => "scene_understanding",
            VimaTask::Rotate => "rotate",
            VimaTask::Rearrange => "rearrange",
            VimaTask::RearrangeThenRestore => "rearrange_then_restore",
            VimaTask::NovelAdj => "novel_adj",
            VimaTask::NovelNoun => "novel_noun",
            VimaTask::Twist => "twist",
            VimaTask::FollowOrder => "follow_order",
            VimaTask::SameShape => "same_shape",
            VimaTask::ManipulateOldNeighbor => "manipulate_old_neighbor",
            VimaTask::PickInOrderThenRestore => "pick_in_order_then_restore",
            VimaTask::NovelAdjAndNoun => "novel_adj_and_noun",
            VimaTask::FollowMotion => "follow_motion",
            VimaTask::SameTexture => "same_texture",
        }
    }

    /// Whether the task is one of L4's held-out templates.
    pub fn held_out(self) -> bool {
        VimaTask::HELD_OUT.contains(&self)
    }

    /// The words of the task's template (without its slots and the words drawn per episode:
    /// made-up words, colours, angles, directions).
    pub fn template(self) -> &'static str {
        match self {
            VimaTask::VisualManipulation => "put {0} into {1}",
            VimaTask::SceneUnderstanding => "put the {c} object in {0} into the {c} object",
            VimaTask::Rotate => "rotate {0} {θ} degrees",
            VimaTask::Rearrange => "rearrange to this {0}",
            VimaTask::RearrangeThenRestore => "rearrange objects to this setup {0} and then restore",
            VimaTask::NovelAdj => "{0} is {adj} than {1} put the {adj} {2} into {3}",
            VimaTask::NovelNoun => "this is a {n} {0} this is a {n} {1} put the {n} into the {n}",
            VimaTask::Twist => "twist is rotating an object by a fixed angle from {0} to {1} now twist all {c} objects",
            VimaTask::FollowOrder => "put objects in this order {0} {1} {2}",
            VimaTask::SameShape => "put all objects with the same shape as {0} into {1}",
            VimaTask::ManipulateOldNeighbor => {
                "first put {0} into {1} then put the object that was previously at its {d} into the same {1}"
            }
            VimaTask::PickInOrderThenRestore => "put {0} into {1} then {2} finally restore it into its original position",
            VimaTask::NovelAdjAndNoun => "this is a {n} {0} {1} is {adj} than {2} put the {adj} {n} into {3}",
            VimaTask::FollowMotion => "follow this motion for {0} {1} {2} {3}",
            VimaTask::SameTexture => "put all objects with the same colour as {0} into {1}",
        }
    }
}

impl fmt::Display for VimaTask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl core::str::FromStr for VimaTask {
    type Err = VimaError;
    fn from_str(s: &str) -> Result<Self, VimaError> {
        VimaTask::ALL.iter().copied().find(|t| t.name() == s).ok_or_else(|| VimaError::UnknownTask(s.to_string()))
    }
}

/// Why a VIMA-style spec was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum VimaError {
    #[error("unknown VIMA task '{0}' (known: visual_manipulation, scene_understanding, rotate, rearrange, rearrange_then_restore, novel_adj, novel_noun, twist, follow_order, same_shape, manipulate_old_neighbor, pick_in_order_then_restore, novel_adj_and_noun, follow_motion, same_texture; the sweeping tasks are not implemented)")]
    UnknownTask(String),
    #[error("unknown level '{0}' (known: train, L1, L2, L3, L4)")]
    UnknownLevel(String),
    #[error("{task} is not part of {split}: {why}")]
    /// `split` is the split's name ([`Split::name`](crate::vima::levels::Split::name)).
    NotInSplit { task: VimaTask, split: &'static str, why: &'static str },
    #[error("parameter out of range: {0}")]
    OutOfRange(String),
    #[error("{0}")]
    Unsatisfiable(String),
    #[error("could not lay out the scene: {0}")]
    Scene(#[from] SceneError),
}
