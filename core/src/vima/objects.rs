//! The VIMA-style suite's objects: which shapes are dragged and which are bases, their
//! symmetries and grasps, and the object pools of the generalization levels.
//!
//! VIMA-Bench has 29 object shapes (letters, blocks, bowls, frames, …) and 81 textures;
//! here a handful of rapier primitives and compound blocks stand in for them, with plain
//! colours for textures. The levels' held-out objects are explicit data below.
use crate::sim::object::{Colour, Dimensions, Shape, Size};

/// Shapes that are picked up and moved ("dragged objects"), seen in training.
pub const TRAIN_DRAGGED: [Shape; 5] = [Shape::Cube, Shape::Brick, Shape::Cylinder, Shape::Cross, Shape::Bracket];
/// Base objects (things to put objects on or into), seen in training.
pub const TRAIN_BASES: [Shape; 2] = [Shape::Tile, Shape::Frame];
/// Colours seen in training.
pub const TRAIN_COLOURS: [Colour; 8] = Colour::OBJECT;

/// L3 (novel objects): dragged shapes that no training episode contains.
pub const NOVEL_DRAGGED: [Shape; 2] = [Shape::Cone, Shape::Tee];
/// L3: a base shape that no training episode contains.
pub const NOVEL_BASES: [Shape; 1] = [Shape::Plate];
/// L3: colours that no training episode contains.
pub const NOVEL_COLOURS: [Colour; 3] = [Colour::Pink, Colour::Brown, Colour::Olive];

/// L2 (combinatorial): combinations of seen shapes and seen colours that no training
/// episode contains; L2 episodes draw their task objects from these. Every shape keeps six
/// seen colours, every colour at least one seen shape of each role.
pub const HELD_OUT_COMBINATIONS: [(Shape, Colour); 14] = [
    (Shape::Cube, Colour::Red),
    (Shape::Cube, Colour::Purple),
    (Shape::Brick, Colour::Green),
    (Shape::Brick, Colour::Orange),
    (Shape::Cylinder, Colour::Blue),
    (Shape::Cylinder, Colour::Cyan),
    (Shape::Cross, Colour::Yellow),
    (Shape::Cross, Colour::White),
    (Shape::Bracket, Colour::Red),
    (Shape::Bracket, Colour::Cyan),
    (Shape::Tile, Colour::Green),
    (Shape::Tile, Colour::Purple),
    (Shape::Frame, Colour::Blue),
    (Shape::Frame, Colour::Yellow),
];

/// Whether a shape and colour together may appear in a training episode.
pub fn seen_in_training(shape: Shape, colour: Colour) -> bool {
    (TRAIN_DRAGGED.contains(&shape) || TRAIN_BASES.contains(&shape))
        && TRAIN_COLOURS.contains(&colour)
        && !HELD_OUT_COMBINATIONS.contains(&(shape, colour))
}

/// Every dragged shape of the suite.
pub fn dragged_shapes() -> impl Iterator<Item = Shape> {
    TRAIN_DRAGGED.into_iter().chain(NOVEL_DRAGGED)
}

/// Every base shape of the suite.
pub fn base_shapes() -> impl Iterator<Item = Shape> {
    TRAIN_BASES.into_iter().chain(NOVEL_BASES)
}

/// Every colour of the suite.
pub fn colours() -> impl Iterator<Item = Colour> {
    TRAIN_COLOURS.into_iter().chain(NOVEL_COLOURS)
}

/// The turn about the vertical that maps the shape onto itself, radians; `None` for a
/// round shape (any turn does). Success checks compare headings modulo this (VIMA-Bench
/// does the same with its objects' symmetry attributes).
pub fn symmetry(shape: Shape) -> Option<f32> {
    use core::f32::consts::{FRAC_PI_2, PI, TAU};
    match shape {
        Shape::Cylinder | Shape::Cone | Shape::Plate | Shape::Cup => None,
        Shape::Cube | Shape::Cross | Shape::Tile | Shape::Frame => Some(FRAC_PI_2),
        Shape::Brick => Some(PI),
        _ => Some(TAU),
    }
}

/// Heading error between two yaws of a shape, radians in [0, period/2], modulo its symmetry.
pub fn yaw_error(shape: Shape, a: f32, b: f32) -> f32 {
    let Some(period) = symmetry(shape) else { return 0.0 };
    let d = libm::fmodf(a - b, period);
    let d = if d < 0.0 { d + period } else { d };
    d.min(period - d)
}

/// Gripper heading relative to the object's heading at which the fingers close across it:
/// across the bar for bricks, brackets and crosses (fingers apart along the object's y),
/// across the stem for tees.
pub fn grasp_yaw_offset(shape: Shape) -> f32 {
    match shape {
        Shape::Tee => core::f32::consts::FRAC_PI_2,
        _ => 0.0,
    }
}

/// Width the gripper opens to before closing on a shape, metres: what the fingers close
/// across plus a margin, so that they come down clear of the neighbours. The cross is taken
/// across a whole bar, the pads straddling the other bar.
pub fn pregrasp_width(shape: Shape, size: Size) -> f32 {
    let across = match shape {
        Shape::Cube => 0.04,
        Shape::Brick => 0.036,
        Shape::Cylinder => 0.038,
        Shape::Cone => 0.044,
        Shape::Cross => 0.064,
        Shape::Bracket | Shape::Tee => 0.018,
        _ => 0.06,
    };
    (across * size.scale() + 0.026).min(crate::robot::tool::GRIPPER_MAX_WIDTH)
}

/// Radius of the circle around an object's origin that it and the fingers grasping it
/// need clear of other objects, metres.
pub fn clearance_radius(shape: Shape, size: Size) -> f32 {
    let d = Dimensions::of(shape, size);
    let r = libm::sqrtf(d.half[0] * d.half[0] + d.half[1] * d.half[1]);
    if shape.is_base() {
        r + 0.012
    } else {
        r.max(pregrasp_width(shape, size) / 2.0 + 0.012) + 0.008
    }
}
