//! The tabletop simulator: a physical world (rapier) with a UR3 arm, the paper's
//! real-world task suite, a scripted expert, predicates and the staged score.
pub mod episode;
pub mod expert;
pub mod object;
pub mod observation;
#[cfg(feature = "cli")]
pub mod picture;
pub mod predicates;
pub mod prompt;
pub mod score;
pub mod tasks;
pub mod world;

pub use object::{Colour, ObjectDesc, ObjectId, Shape, Size};
pub use tasks::{TaskSpec, Variant};
pub use world::{Background, World};
