//! What the page draws, read from the simulator: every visible collider's shape, colour and
//! pose, the arm's link points, joints and gripper. No physics here: it only reads the world.
use istar_core::sim::world::{to_iso, BodyKind, World};
use nalgebra as na;
use rapier3d::prelude::ColliderHandle;
use serde::Serialize;

const ARM_RGB: [u8; 3] = [170, 180, 195];
const GRIPPER_RGB: [u8; 3] = [60, 64, 72];
const WATER_RGB: [u8; 3] = [70, 140, 230];

/// One drawable part's shape (metres). Cylinders stand along their local y axis (rapier's).
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PartShape {
    Cuboid { half: [f32; 3] },
    Ball { radius: f32 },
    Cylinder { radius: f32, half_height: f32 },
}

/// One drawable part: a collider of an object, the gripper or a liquid drop.
#[derive(Clone, Debug, Serialize)]
pub struct Part {
    pub shape: PartShape,
    pub rgb: [u8; 3],
    /// "object", "gripper" or "drop".
    pub role: &'static str,
    /// The object's name ("red cube", "container", "lid") for objects, else empty.
    pub name: String,
}

/// The static description of a scene: sent once per episode.
#[derive(Clone, Debug, Serialize)]
pub struct SceneInfo {
    pub parts: Vec<Part>,
    pub table_rgb: [u8; 3],
    pub arm_rgb: [u8; 3],
    /// Radius of the arm's link capsules, metres.
    pub arm_radius: f32,
}

/// The colliders the page draws, in a fixed order for the whole episode.
pub fn drawn_colliders(w: &World) -> Vec<ColliderHandle> {
    let mut out: Vec<ColliderHandle> = w
        .phys()
        .colliders
        .iter()
        .filter(|(_, c)| c.parent().is_some_and(|p| w.body_kind(p) != BodyKind::Table))
        .filter(|(_, c)| {
            let s = c.shape();
            s.as_cuboid().is_some() || s.as_ball().is_some() || s.as_shape::<rapier3d::parry::shape::Cylinder>().is_some()
        })
        .map(|(h, _)| h)
        .collect();
    out.sort_by_key(|h| h.into_raw_parts());
    out
}

pub fn scene_info(w: &World, colliders: &[ColliderHandle]) -> SceneInfo {
    let parts = colliders
        .iter()
        .map(|h| {
            let c = &w.phys().colliders[*h];
            let kind = w.body_kind(c.parent().expect("drawn colliders have a body"));
            let (rgb, role, name) = match kind {
                BodyKind::Object(id) => {
                    let d = w.desc(id);
                    (d.colour.rgb(), "object", d.name())
                }
                BodyKind::Drop => (WATER_RGB, "drop", String::new()),
                _ => (GRIPPER_RGB, "gripper", String::new()),
            };
            let s = c.shape();
            let shape = if let Some(b) = s.as_cuboid() {
                PartShape::Cuboid { half: b.half_extents.to_array() }
            } else if let Some(b) = s.as_ball() {
                PartShape::Ball { radius: b.radius }
            } else {
                let cy = s.as_shape::<rapier3d::parry::shape::Cylinder>().expect("filtered");
                PartShape::Cylinder { radius: cy.radius, half_height: cy.half_height }
            };
            Part { shape, rgb, role, name }
        })
        .collect();
    SceneInfo { parts, table_rgb: w.background().table_rgb(), arm_rgb: ARM_RGB, arm_radius: 0.022 }
}

/// The moving state of the scene at one control tick.
#[derive(Clone, Debug, Serialize)]
pub struct Frame {
    /// Control tick (125 Hz).
    pub tick: u64,
    /// Per part, `[x, y, z, qx, qy, qz, qw]` flattened (world frame, z up).
    pub poses: Vec<f32>,
    /// Arm link points (base, joints, palm top) flattened `[x, y, z, ...]`.
    pub arm: Vec<f32>,
    /// Joint angles, radians.
    pub joints: [f32; 6],
    /// Finger pad distance, metres, and the commanded closing (0 open, 1 closed).
    pub gripper_width: f32,
    pub gripper_command: f32,
    /// Hinge angle of the lid, radians (0 closed), where there is a container.
    pub lid_angle: Option<f32>,
}

pub fn frame(w: &World, colliders: &[ColliderHandle]) -> Frame {
    let mut poses = Vec::with_capacity(colliders.len() * 7);
    for h in colliders {
        let iso = to_iso(w.phys().colliders[*h].position()).cast::<f32>();
        let t = iso.translation.vector;
        let q = iso.rotation.coords;
        poses.extend_from_slice(&[t.x, t.y, t.z, q.x, q.y, q.z, q.w]);
    }
    let frames = w.arm().kin.link_frames(&w.arm().joints);
    let mut arm: Vec<f32> = Vec::with_capacity(24);
    for f in frames.iter() {
        let p = f.translation.vector.cast::<f32>();
        arm.extend_from_slice(&[p.x, p.y, p.z]);
    }
    // The arm ends on top of the gripper's palm.
    if let Some(palm) = w.phys().colliders.get(w.gripper().palm) {
        let iso = to_iso(palm.position()).cast::<f32>();
        let half = palm.shape().as_cuboid().map(|c| c.half_extents.z).unwrap_or(0.0);
        // The palm frame is the tool frame (z along the tool, pointing away from the flange).
        let top = iso * na::Point3::new(0.0, 0.0, -half);
        arm.extend_from_slice(&[top.x, top.y, top.z]);
    }
    Frame {
        tick: w.tick(),
        poses,
        arm,
        joints: w.arm().joints.map(|v| v as f32),
        gripper_width: w.gripper().width,
        gripper_command: w.gripper().command,
        lid_angle: w.lid_angle(),
    }
}
