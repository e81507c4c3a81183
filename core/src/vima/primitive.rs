//! VIMA-Bench's action: a pick-and-place primitive of two poses, executed by the arm with a
//! scripted motion through the same 25 Hz chunk interface as every policy.
//!
//! VIMA-Bench's suction cup teleports along its motion and grasps whatever is under the
//! pick pose. Here the UR3 moves there through its inverse kinematics: above the pick pose,
//! down to a grasp height read from what lies under the pick point (a stand-in for sensing
//! contact), fingers closed, up, over the place pose while turning to its heading, down until
//! the object is just above the surface under the place point, fingers open, up.
use crate::robot::chunk::{interpolate_chunk, ActionChunk, Setpoint};
use crate::robot::tool::GRIPPER_MAX_WIDTH;
use crate::sim::expert::{follow, wp, Waypoint, CARRY_Z, CLOSED, FAST, SLOW};
use crate::sim::object::ObjectId;
use crate::sim::world::{down_rotation, BodyKind, World};
use crate::vima::objects::pregrasp_width;
use alloc::collections::VecDeque;
use nalgebra as na;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

/// A pose on the table for the gripper: position and heading about the vertical.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TablePose {
    pub x: f32,
    pub y: f32,
    /// Heading of the gripper about the vertical, radians (the fingers close along its y axis).
    pub yaw: f32,
}

/// One primitive action: pick at one pose, place at another. The object turns with the
/// gripper, by `place.yaw − pick.yaw`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PickPlace {
    pub pick: TablePose,
    pub place: TablePose,
}

impl PickPlace {
    pub fn is_finite(&self) -> bool {
        [self.pick.x, self.pick.y, self.pick.yaw, self.place.x, self.place.y, self.place.yaw].iter().all(|v| v.is_finite())
    }
}

/// What executing a primitive did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Execution {
    /// The object the fingers closed on, if any.
    pub picked: Option<ObjectId>,
    /// Policy-rate chunks the motion took.
    pub chunks: usize,
    /// Control ticks run (motion and settling).
    pub ticks: u64,
}

/// Chunks a primitive may take before it is cut off (60 s of motion).
const MAX_CHUNKS: usize = 60;
/// Control ticks to let the scene settle after the motion.
const SETTLE_TICKS: usize = 40;
/// Height of the object's base above the surface when the fingers open, metres.
const DROP_GAP: f64 = 0.004;

/// The graspable object under a point, and the TCP height above its base to grasp it at.
fn object_under(w: &World, x: f32, y: f32) -> Option<(ObjectId, f64)> {
    let ray = Ray::new(Vec3::new(x, y, 0.5), Vec3::new(0.0, 0.0, -1.0));
    let filter = QueryFilter::only_dynamic().exclude_rigid_body(w.gripper().body);
    let (collider, _) = w.phys().cast_ray(&ray, 1.0, true, filter)?;
    let parent = w.phys().colliders.get(collider)?.parent()?;
    let BodyKind::Object(id) = w.body_kind(parent) else { return None };
    let desc = w.desc(id);
    if !desc.shape.graspable() {
        return None;
    }
    Some((id, (desc.dims.height() as f64 / 2.0).max(0.016)))
}

/// Height of the first surface under a point, ignoring `skip` and the gripper.
fn surface_under(w: &World, x: f32, y: f32, skip: Option<ObjectId>) -> f64 {
    let ray = Ray::new(Vec3::new(x, y, 0.5), Vec3::new(0.0, 0.0, -1.0));
    let mut filter = QueryFilter::default().exclude_rigid_body(w.gripper().body);
    if let Some(h) = skip.and_then(|id| w.body(id)).map(|b| b.handle) {
        filter = filter.exclude_rigid_body(h);
    }
    match w.phys().cast_ray(&ray, 1.0, true, filter) {
        Some((_, toi)) => (0.5 - toi as f64).max(0.0),
        None => 0.0,
    }
}

/// The motion of a primitive as waypoints for the tool centre point.
pub(crate) fn waypoints(w: &World, p: &PickPlace) -> (VecDeque<Waypoint>, Option<ObjectId>) {
    let mut q = VecDeque::new();
    let under = object_under(w, p.pick.x, p.pick.y);
    let (grasp_z, base_z, open) = match under {
        Some((id, offset)) => {
            let base = w.pose(id).translation.z as f64;
            let d = w.desc(id);
            (base + offset, base, pregrasp_width(d.shape, d.size))
        }
        None => (0.016, 0.0, GRIPPER_MAX_WIDTH),
    };
    let pre = 1.0 - open / GRIPPER_MAX_WIDTH;
    let pick_rot = down_rotation(p.pick.yaw as f64);
    let place_rot = down_rotation(p.place.yaw as f64);
    let (px, py) = (p.pick.x as f64, p.pick.y as f64);
    let (lx, ly) = (p.place.x as f64, p.place.y as f64);
    let v = na::Vector3::new;
    q.push_back(wp(v(px, py, CARRY_Z), pick_rot, pre, 0, FAST));
    q.push_back(wp(v(px, py, grasp_z), pick_rot, pre, 1, SLOW));
    q.push_back(wp(v(px, py, grasp_z), pick_rot, CLOSED, 8, SLOW));
    q.push_back(wp(v(px, py, CARRY_Z), pick_rot, CLOSED, 0, SLOW));
    let surface = surface_under(w, p.place.x, p.place.y, under.map(|(id, _)| id));
    let release_z = surface + (grasp_z - base_z) + DROP_GAP;
    q.push_back(wp(v(lx, ly, CARRY_Z), place_rot, CLOSED, 2, FAST));
    q.push_back(wp(v(lx, ly, release_z), place_rot, CLOSED, 2, SLOW));
    q.push_back(wp(v(lx, ly, release_z), place_rot, pre, 6, SLOW));
    q.push_back(wp(v(lx, ly, CARRY_Z), place_rot, pre, 2, SLOW));
    (q, under.map(|(id, _)| id))
}

/// Runs a primitive to its end: the motion chunk by chunk (each interpolated to the 125 Hz
/// loop and executed whole), then a short settle. `on_chunk` sees the world before each chunk.
pub fn execute(w: &mut World, p: &PickPlace, on_chunk: &mut dyn FnMut(&World)) -> Execution {
    let start = w.tick();
    if !p.is_finite() {
        return Execution { picked: None, chunks: 0, ticks: 0 };
    }
    let (mut queue, _) = waypoints(w, p);
    let mut held = 0;
    let mut picked = None;
    let mut chunks = 0;
    while !queue.is_empty() && chunks < MAX_CHUNKS {
        on_chunk(w);
        let actions = follow(&mut queue, &mut held, w.commanded(), w.gripper().command);
        let Ok(chunk) = ActionChunk::new(actions) else { break };
        for sp in interpolate_chunk(&w.commanded(), w.gripper().command, &chunk) {
            w.control_tick(&sp);
            if picked.is_none() {
                picked = w.grasped();
            }
        }
        chunks += 1;
    }
    let hold = Setpoint { pose: w.commanded(), gripper: w.gripper().command };
    for _ in 0..SETTLE_TICKS {
        w.control_tick(&hold);
    }
    Execution { picked, chunks, ticks: w.tick() - start }
}
