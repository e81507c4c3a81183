//! What the simulator's cameras see ([`Observation::of`]): object-centric tokens for an
//! overhead view of the whole table and a wrist view of what is near the gripper, plus
//! proprioception. Tokens carry geometry only (shape, colour, size, pose): whether the lid is
//! open has to be read from the lid's pose, as a camera would show it.
use crate::prelude::*;
use crate::robot::observation::{ObjectToken, Observation};
use crate::sim::object::{Colour, ObjectId, Shape};
use crate::sim::world::World;
use rapier3d::prelude::*;

/// Radius around the tool centre point that the wrist camera sees, metres.
pub const WRIST_RADIUS: f32 = 0.15;

impl Observation {
    /// Reads the world.
    pub fn of(w: &World) -> Observation {
        let mut overhead: Vec<ObjectToken> = w
            .ids()
            .map(|id| {
                let d = w.desc(id);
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
            overhead.push(token(ObjectId(w.object_count() as u16), Shape::Liquid, Colour::Water, spread, &Pose::from_translation(mean)));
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
                ObjectToken { position: local.translation.to_array(), orientation: local.rotation.to_array(), ..t.clone() }
            })
            .collect();
        Observation { tick: w.tick(), overhead, wrist, joints: w.arm().joints.map(|v| v as f32), gripper_width: w.gripper().width }
    }
}

fn token(id: ObjectId, shape: Shape, colour: Colour, size: [f32; 3], p: &Pose) -> ObjectToken {
    ObjectToken { slot: id.0, shape, colour, size, position: p.translation.to_array(), orientation: p.rotation.to_array() }
}
