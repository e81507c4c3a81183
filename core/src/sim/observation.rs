//! What a policy sees: object-centric tokens for an overhead view of the whole
//! table and a wrist view of what is near the gripper, plus proprioception.
//! Tokens carry geometry only (shape, colour, size, pose): whether the lid is open
//! has to be read from the lid's pose, as a camera would show it.
use crate::prelude::*;
use crate::sim::object::{Colour, ObjectId, Shape};
use crate::sim::world::World;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

/// Radius around the tool centre point that the wrist camera sees, metres.
pub const WRIST_RADIUS: f32 = 0.15;

/// One object as a camera-based detector would report it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectToken {
    /// The object's slot (stable over the episode); the liquid takes the slot after the objects.
    pub slot: u16,
    pub shape: Shape,
    pub colour: Colour,
    /// Full extents of the bounding box, metres.
    pub size: [f32; 3],
    /// Position of the object's base centre (overhead: world frame; wrist: gripper frame).
    pub position: [f32; 3],
    /// Orientation quaternion `[x, y, z, w]` in the same frame.
    pub orientation: [f32; 4],
}

/// One observation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Control tick (125 Hz) at which it was taken.
    pub tick: u64,
    pub overhead: Vec<ObjectToken>,
    pub wrist: Vec<ObjectToken>,
    /// Joint angles, radians.
    pub joints: [f32; 6],
    /// Distance between the finger pads, metres.
    pub gripper_width: f32,
}

impl Observation {
    /// Proprioception: the six joint angles and the gripper width.
    pub fn proprio(&self) -> [f32; 7] {
        let j = self.joints;
        [j[0], j[1], j[2], j[3], j[4], j[5], self.gripper_width]
    }

    /// Reads the world.
    pub fn of(w: &World) -> Observation {
        let mut overhead: Vec<ObjectToken> = w
            .ids()
            .map(|id| {
                let d = &w.bodies[id.0 as usize].desc;
                let p = w.pose(id);
                token(id, d.shape, d.colour, d.dims.half.map(|h| 2.0 * h), &p)
            })
            .collect();
        let drops = w.drop_positions();
        if !drops.is_empty() {
            let n = drops.len() as f32;
            let mean = drops.iter().fold(Vec3::ZERO, |a, b| a + *b) / n;
            let var = drops.iter().fold(Vec3::ZERO, |a, b| a + (*b - mean) * (*b - mean)) / n;
            let spread = [2.0 * libm::sqrtf(var.x), 2.0 * libm::sqrtf(var.y), 2.0 * libm::sqrtf(var.z)];
            overhead.push(token(ObjectId(w.bodies.len() as u16), Shape::Liquid, Colour::Water, spread, &Pose::from_translation(mean)));
        }
        let tcp = crate::sim::world::to_pose(&w.tcp().to_isometry());
        let wrist = overhead
            .iter()
            .filter(|t| (Vec3::from_array(t.position) - tcp.translation).length() < WRIST_RADIUS)
            .map(|t| {
                let p = Pose::from_parts(
                    Vec3::from_array(t.position),
                    Rotation::from_xyzw(t.orientation[0], t.orientation[1], t.orientation[2], t.orientation[3]),
                );
                let local = tcp.inv_mul(&p);
                ObjectToken {
                    position: local.translation.to_array(),
                    orientation: local.rotation.to_array(),
                    ..t.clone()
                }
            })
            .collect();
        let q = w.arm.joints;
        Observation {
            tick: w.tick,
            overhead,
            wrist,
            joints: [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32, q[4] as f32, q[5] as f32],
            gripper_width: w.gripper.width,
        }
    }
}

fn token(id: ObjectId, shape: Shape, colour: Colour, size: [f32; 3], p: &Pose) -> ObjectToken {
    ObjectToken { slot: id.0, shape, colour, size, position: p.translation.to_array(), orientation: p.rotation.to_array() }
}
