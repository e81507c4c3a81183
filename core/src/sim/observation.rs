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
        let wrist = wrist_view(w, &overhead);
        Observation { tick: w.tick(), overhead, wrist, joints: w.arm().joints.map(|v| v as f32), gripper_width: w.gripper().width }
    }
}

/// The wrist camera's tokens: the overhead ones within [`WRIST_RADIUS`] of the tool centre
/// point, in its frame.
fn wrist_view(w: &World, overhead: &[ObjectToken]) -> Vec<ObjectToken> {
    let tcp = crate::sim::world::to_pose(&w.tcp().to_isometry());
    overhead
        .iter()
        .filter(|t| (Vec3::from_array(t.position) - tcp.translation).length() < WRIST_RADIUS)
        .map(|t| {
            let local = tcp.inv_mul(&pose_of(t));
            ObjectToken { position: local.translation.to_array(), orientation: local.rotation.to_array(), ..t.clone() }
        })
        .collect()
}

fn pose_of(t: &ObjectToken) -> Pose {
    Pose::from_parts(
        Vec3::from_array(t.position),
        Rotation::from_xyzw(t.orientation[0], t.orientation[1], t.orientation[2], t.orientation[3]),
    )
}

fn token(id: ObjectId, shape: Shape, colour: Colour, size: [f32; 3], p: &Pose) -> ObjectToken {
    ObjectToken { slot: id.0, shape, colour, size, position: p.translation.to_array(), orientation: p.rotation.to_array() }
}

/// What a camera-based detector gets wrong, where the simulator's cameras are exact: the
/// paper's real robot reads images, every policy here reads object poses. Seeded per episode
/// and observation tick ([`Observation::perceived`]), so every method sees the same errors on
/// the same scene at the same query.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Perception {
    /// Standard deviation of each token's position error along x, y and z, metres.
    pub jitter: f32,
    /// Probability that an observation holds one spurious detection: an object that is not
    /// there (a graspable shape and colour at a random place on the table), after the real
    /// tokens, so that a prompt's references to real objects keep their tokens.
    pub spurious: f32,
    /// The lid is seen only as closed, ajar or open (its token posed at that state's hinge
    /// angle, [`LID_STATES`]), and with this probability as a neighbouring state instead.
    pub lid_confusion: f32,
}

/// The hinge angles the coarse lid estimate reports: closed, ajar, open (radians).
pub const LID_STATES: [f32; 3] = [0.0, 0.5, core::f32::consts::FRAC_PI_2];

impl Perception {
    /// A detector-like setting, fixed before it was used to evaluate anything: 5 mm of
    /// jitter, a spurious object in one observation of ten, the lid's state wrong one time
    /// in ten.
    pub const CAMERA: Perception = Perception { jitter: 0.005, spurious: 0.1, lid_confusion: 0.1 };

    /// Refuses probabilities outside [0, 1] and a jitter that is negative or above 10 cm.
    pub fn check(&self) -> Result<(), String> {
        if !(0.0..=0.1).contains(&self.jitter) {
            return Err(format!("perception jitter must be 0 to 0.1 m, got {}", self.jitter));
        }
        for (name, p) in [("spurious", self.spurious), ("lid_confusion", self.lid_confusion)] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("perception {name} must be a probability, got {p}"));
            }
        }
        Ok(())
    }
}

impl Observation {
    /// What a detector with `noise` reports of the world: [`Observation::of`] with the lid
    /// reduced to a coarse state (and confused), the positions jittered and, sometimes, a
    /// spurious object added; the wrist view is derived from the perceived overhead one. The
    /// errors depend only on `seed` and the world's tick, never on the policy.
    pub fn perceived(w: &World, noise: &Perception, seed: u64) -> Observation {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ w.tick().wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0xd37e_c7ed);
        let mut obs = Observation::of(w);
        // The lid, as a coarse state about its hinge.
        if let (Some(parts), Some(angle)) = (w.container(), w.lid_angle()) {
            use crate::sim::predicates::{lid_closed, lid_open};
            let state = if lid_closed(w) {
                0
            } else if lid_open(w) {
                2
            } else {
                1
            };
            let seen = if rng.random_bool(noise.lid_confusion as f64) {
                match state {
                    0 => 1,
                    2 => 1,
                    _ if rng.random_bool(0.5) => 0,
                    _ => 2,
                }
            } else {
                state
            };
            let c = w.pose(parts.container);
            let hinge = Vec3::from_array(parts.hinge_local);
            // Swing the lid's true pose about the hinge from its angle to the state's.
            let swing = Rotation::from_rotation_y(LID_STATES[seen] - angle);
            if let Some(t) = obs.overhead.iter_mut().find(|t| t.slot == parts.lid.0) {
                let local = c.inv_mul(&pose_of(t));
                let moved = Pose::from_parts(hinge + swing * (local.translation - hinge), swing * local.rotation);
                let p = c * moved;
                t.position = p.translation.to_array();
                t.orientation = p.rotation.to_array();
            }
        }
        for t in &mut obs.overhead {
            for x in &mut t.position {
                *x += noise.jitter * crate::data::demos::gaussian(&mut rng);
            }
        }
        if rng.random_bool(noise.spurious as f64) {
            let graspable = [Shape::Cube, Shape::Brick, Shape::Cylinder, Shape::Cup];
            let shape = graspable[rng.random_range(0..graspable.len())];
            let colour = Colour::OBJECT[rng.random_range(0..Colour::OBJECT.len())];
            let slot = obs.overhead.iter().map(|t| t.slot + 1).max().unwrap_or(0);
            let at = Vec3::new(rng.random_range(0.25..0.55), rng.random_range(-0.25..0.25), 0.0);
            let size = crate::sim::object::Dimensions::of(shape, crate::sim::object::Size::Medium).half.map(|h| 2.0 * h);
            obs.overhead.push(token(ObjectId(slot), shape, colour, size, &Pose::from_translation(at)));
        }
        obs.wrist = wrist_view(w, &obs.overhead);
        obs
    }
}
