//! A VIMA-Bench-style suite of multimodal-prompt tasks in the tabletop simulator.
//!
//! VIMA-Bench (Jiang et al., "VIMA: General Robot Manipulation with Multimodal Prompts")
//! specifies tabletop tasks by prompts that interleave words with object and scene images,
//! acts with pick-and-place primitives and evaluates four levels of generalization. This
//! module rebuilds that protocol on the simulator of [`crate::sim`] (rapier, the UR3 and its
//! parallel gripper) so that the paper's Table 1 has a counterpart here:
//!
//! - [`task`]: the tasks by name ([`VimaTask`], named as VIMA-Bench's) and [`VimaError`].
//! - [`tasks`]: scene sampling from a seed (one builder per task), goal stages and success,
//!   the horizon (oracle steps + 2), and the seeded episodes of a split.
//! - [`prompt`]: multimodal prompts (words, object crops, scene images as arrangements).
//! - [`objects`]: the suite's shapes and colours, their symmetries and grasps, and the
//!   held-out objects of L2 and L3.
//! - [`levels`]: the training split and L1–L4 as explicit lists of tasks.
//! - [`primitive`]: the pick-and-place primitive, executed by the arm through its IK and the
//!   chunk interface.
//! - [`episode`]: the policy face, the oracle and the episode loop.
//!
//! Where it differs from VIMA-Bench: the objects are rapier primitives and compound blocks
//! with plain colours (no meshes, no textures); the two sweeping tasks are left out (see
//! [`VimaTask`]); `follow_order` moves objects to table poses instead of stacking them; the
//! arm is a UR3 with a parallel gripper, not a UR5 with a suction cup, so a primitive takes
//! seconds of simulated motion and can fail physically.
pub mod episode;
pub mod input;
pub mod learned;
pub mod levels;
pub mod objects;
pub mod primitive;
pub mod prompt;
pub mod task;
pub mod tasks;

pub use episode::{oracle_episode, run_vima_episode, OraclePolicy, VimaEpisode, VimaPolicy};
pub use learned::ModelVimaPolicy;
pub use levels::{Level, Split};
pub use primitive::{PickPlace, TablePose};
pub use prompt::{Arrangement, MultiPrompt, Part};
pub use task::{VimaError, VimaTask};
pub use tasks::{episodes, split_episodes, VimaInstance, VimaSpec};

#[cfg(test)]
mod tests;
