//! Predicates over the world state, for scoring and for labelling demonstrations.
//! Every predicate reads geometry only (poses, hinge angle), never a stored flag.
use crate::sim::object::{ObjectId, Shape};
use crate::sim::world::World;
use rapier3d::prelude::*;

/// Hinge angle above which the lid counts as open, radians (about 57°).
pub const LID_OPEN_ANGLE: f32 = 1.0;
/// Hinge angle below which the lid counts as closed, radians (about 4.6°).
pub const LID_CLOSED_ANGLE: f32 = 0.08;

/// The lid is open: its hinge angle is above [`LID_OPEN_ANGLE`].
pub fn lid_open(w: &World) -> bool {
    w.lid_angle().is_some_and(|a| a > LID_OPEN_ANGLE)
}

/// The lid is closed: its hinge angle is below [`LID_CLOSED_ANGLE`].
pub fn lid_closed(w: &World) -> bool {
    w.lid_angle().is_some_and(|a| a < LID_CLOSED_ANGLE)
}

/// Position of `p` in the frame of object `frame` (whose origin is its bottom centre).
fn local(w: &World, frame: ObjectId, p: Vec3) -> Vec3 {
    w.pose(frame).inverse_transform_point(p)
}

/// The object rests inside the container: its base is within the container's inner
/// walls and below its rim, and the gripper does not hold it.
pub fn in_container(w: &World, obj: ObjectId) -> bool {
    let Some(parts) = w.container() else { return false };
    if w.grasped() == Some(obj) || obj == parts.container || obj == parts.lid {
        return false;
    }
    let c = w.desc(parts.container).dims.half;
    let p = local(w, parts.container, w.pose(obj).translation);
    let inner = [c[0] - 0.005, c[1] - 0.005];
    p.x.abs() < inner[0] && p.y.abs() < inner[1] && p.z > -0.01 && p.z < 2.0 * c[2]
}

/// `top` rests on `bottom`: its base is at `bottom`'s top face (±15 mm) and within its
/// footprint, and the gripper does not hold it. `bottom` may be the container, which
/// then means resting on its closed lid.
pub fn on_top(w: &World, top: ObjectId, bottom: ObjectId) -> bool {
    if top == bottom || w.grasped() == Some(top) {
        return false;
    }
    let Some(b) = w.body(bottom) else { return false };
    let mut h = b.desc.dims.half;
    let mut top_z = 2.0 * h[2];
    if b.desc.shape == Shape::Container {
        let Some(parts) = w.container() else { return false };
        if !lid_closed(w) {
            return false;
        }
        let lid = w.desc(parts.lid).dims.half;
        h = lid;
        top_z += 2.0 * lid[2];
    }
    let p = local(w, bottom, w.pose(top).translation);
    p.x.abs() < h[0] + 0.004 && p.y.abs() < h[1] + 0.004 && (p.z - top_z).abs() < 0.015
}

/// The gripper holds this object.
pub fn grasped(w: &World, obj: ObjectId) -> bool {
    w.grasped() == Some(obj)
}

/// Height of an object's base above the table, metres.
pub fn lift(w: &World, obj: ObjectId) -> f32 {
    w.pose(obj).translation.z
}

/// The liquid was poured from `from` into `to`: at least 80% of the drops are inside `to` and
/// at most 20% are still inside `from`. The second half matters: a full cup set down inside
/// the container has its drops inside the container too, and that is not pouring.
pub fn poured(w: &World, from: ObjectId, to: ObjectId) -> bool {
    liquid_fraction(w, to) >= 0.8 && liquid_fraction(w, from) <= 0.2
}

/// Fraction of the liquid drops inside `target` (a cup or the container); 0 without liquid.
pub fn liquid_fraction(w: &World, target: ObjectId) -> f32 {
    let drops = w.drop_positions();
    if drops.is_empty() {
        return 0.0;
    }
    let Some(t) = w.body(target) else { return 0.0 };
    let h = t.desc.dims.half;
    let inside = drops
        .iter()
        .filter(|d| {
            let p = local(w, target, **d);
            let within = match t.desc.shape {
                Shape::Cup => libm::sqrtf(p.x * p.x + p.y * p.y) < h[0],
                _ => p.x.abs() < h[0] && p.y.abs() < h[1],
            };
            within && p.z > -0.005 && p.z < 2.0 * h[2] + 0.01
        })
        .count();
    inside as f32 / drops.len() as f32
}
