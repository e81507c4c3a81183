//! Action chunks: the policy's 25 Hz actions turned into the arm's 125 Hz setpoints.
//!
//! The policy predicts [`CHUNK_LEN`] actions at [`POLICY_HZ`]; each 40 ms action is
//! linearly interpolated into [`SUBSTEPS`] setpoints for the UR3's [`CONTROL_HZ`] RTDE
//! loop. The whole chunk is executed before the policy is queried again.

use alloc::vec::Vec;
use core::fmt;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Actions per chunk predicted by one policy query.
pub const CHUNK_LEN: usize = 25;
/// Rate of policy actions, in Hz (one action every 40 ms).
pub const POLICY_HZ: f64 = 25.0;
/// Rate of the arm's control loop, in Hz (one setpoint every 8 ms).
pub const CONTROL_HZ: f64 = 125.0;
/// Control setpoints per policy action (`CONTROL_HZ / POLICY_HZ`).
pub const SUBSTEPS: usize = 5;
/// Number of scalars in one action (3 translation, 3 rotation, 1 gripper).
pub const ACTION_DIM: usize = 7;

/// One 40 ms action: end-effector translation delta (metres, base frame), rotation delta
/// (axis-angle, radians, base frame, applied on the left: R' = exp(drot)·R), and gripper
/// command in [0,1] (0 = open, 1 = closed).
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Action {
    /// Translation of the tool centre point, in metres, base frame.
    pub dpos: [f32; 3],
    /// Rotation as an axis-angle vector (axis × angle in radians), base frame.
    pub drot: [f32; 3],
    /// Gripper command: 0 = open, 1 = closed.
    pub gripper: f32,
}

impl Action {
    /// The action as `[dx, dy, dz, rx, ry, rz, gripper]`.
    pub fn to_array(&self) -> [f32; ACTION_DIM] {
        let [x, y, z] = self.dpos;
        let [rx, ry, rz] = self.drot;
        [x, y, z, rx, ry, rz, self.gripper]
    }

    /// The action from `[dx, dy, dz, rx, ry, rz, gripper]`.
    pub fn from_array(a: [f32; ACTION_DIM]) -> Self {
        Self { dpos: [a[0], a[1], a[2]], drot: [a[3], a[4], a[5]], gripper: a[6] }
    }

    /// Whether every component is finite (no NaN or infinity).
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }

    fn dpos_f64(&self) -> Vector3<f64> {
        Vector3::from(self.dpos.map(f64::from))
    }

    fn drot_f64(&self) -> Vector3<f64> {
        Vector3::from(self.drot.map(f64::from))
    }
}

/// End-effector (tool centre point) pose target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EePose {
    /// Position in the base frame, in metres.
    pub pos: Vector3<f64>,
    /// Orientation in the base frame.
    pub rot: UnitQuaternion<f64>,
}

impl EePose {
    /// The pose after the whole of action `a`: `pos + dpos`, `exp(drot)·rot`.
    pub fn apply(&self, a: &Action) -> EePose {
        self.apply_fraction(a, 1.0)
    }

    /// The pose after fraction `t` of action `a`.
    fn apply_fraction(&self, a: &Action, t: f64) -> EePose {
        EePose { pos: self.pos + a.dpos_f64() * t, rot: UnitQuaternion::from_scaled_axis(a.drot_f64() * t) * self.rot }
    }

    /// The pose as a rigid transform (tool frame in the base frame).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.pos), self.rot)
    }

    /// The pose of a rigid transform (tool frame in the base frame).
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        Self { pos: iso.translation.vector, rot: iso.rotation }
    }

    /// Position as a plain array `[x, y, z]`, in metres.
    pub fn pos_array(&self) -> [f64; 3] {
        [self.pos.x, self.pos.y, self.pos.z]
    }

    /// Orientation as a plain unit quaternion `[x, y, z, w]`.
    pub fn quat_xyzw(&self) -> [f64; 4] {
        let q = self.rot.quaternion();
        [q.i, q.j, q.k, q.w]
    }
}

/// One 125 Hz setpoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    /// Tool centre point pose target.
    pub pose: EePose,
    /// Gripper command: 0 = open, 1 = closed.
    pub gripper: f32,
}

/// Exactly [`CHUNK_LEN`] finite actions, as predicted by one policy query.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionChunk {
    actions: Vec<Action>,
}

impl ActionChunk {
    /// A chunk from exactly [`CHUNK_LEN`] actions, all finite.
    pub fn new(actions: Vec<Action>) -> Result<Self, ChunkError> {
        if actions.len() != CHUNK_LEN {
            return Err(ChunkError::WrongLength { expected: CHUNK_LEN, got: actions.len() });
        }
        if let Some(index) = actions.iter().position(|a| !a.is_finite()) {
            return Err(ChunkError::NonFinite { index });
        }
        Ok(Self { actions })
    }

    /// The actions, in execution order.
    pub fn actions(&self) -> &[Action] {
        &self.actions
    }
}

/// Why a chunk was refused.
#[derive(Clone, Debug, PartialEq)]
pub enum ChunkError {
    /// The chunk did not have `expected` actions.
    WrongLength { expected: usize, got: usize },
    /// Action `index` contained NaN or infinity.
    NonFinite { index: usize },
}

impl fmt::Display for ChunkError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::WrongLength { expected, got } => {
                write!(f, "action chunk has {got} actions, expected {expected}")
            }
            Self::NonFinite { index } => write!(f, "action {index} is not finite"),
        }
    }
}

/// The 5 setpoints that realise one action from `start`: sub-step k (1..=5) is
/// start + (k/5)·dpos, rotation exp((k/5)·drot)·start.rot (a slerp along the commanded
/// rotation); the gripper command goes linearly from `prev_gripper` to the action's value,
/// reaching it at sub-step 5.
pub fn interpolate(start: &EePose, prev_gripper: f32, action: &Action) -> [Setpoint; SUBSTEPS] {
    core::array::from_fn(|i| {
        let t = (i + 1) as f64 / SUBSTEPS as f64;
        Setpoint { pose: start.apply_fraction(action, t), gripper: prev_gripper + (action.gripper - prev_gripper) * t as f32 }
    })
}

/// All 125 setpoints of a chunk from `start` (the poses chain: each action starts where the
/// previous one ended, and so does its gripper command).
pub fn interpolate_chunk(start: &EePose, prev_gripper: f32, chunk: &ActionChunk) -> Vec<Setpoint> {
    let mut out = Vec::with_capacity(CHUNK_LEN * SUBSTEPS);
    let (mut pose, mut gripper) = (*start, prev_gripper);
    for action in chunk.actions() {
        let steps = interpolate(&pose, gripper, action);
        pose = steps[SUBSTEPS - 1].pose;
        gripper = action.gripper;
        out.extend_from_slice(&steps);
    }
    out
}

/// Inverse: the action that moves from pose `from` to pose `to` (used by the scripted expert
/// to emit actions). The rotation delta is the shortest one (angle ≤ π).
pub fn action_between(from: &EePose, to: &EePose, gripper: f32) -> Action {
    let dpos = to.pos - from.pos;
    let drot = (to.rot * from.rot.inverse()).scaled_axis();
    Action { dpos: [dpos.x as f32, dpos.y as f32, dpos.z as f32], drot: [drot.x as f32, drot.y as f32, drot.z as f32], gripper }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pose() -> EePose {
        EePose { pos: Vector3::new(-0.3, -0.2, 0.25), rot: UnitQuaternion::from_euler_angles(3.0, 0.1, -0.4) }
    }

    fn action(i: usize) -> Action {
        let s = i as f32;
        Action {
            dpos: [0.001 * s, -0.002, 0.0005 * (s - 10.0)],
            drot: [0.01, -0.02 * s / 25.0, 0.03],
            gripper: if i < 12 { 0.0 } else { 1.0 },
        }
    }

    fn chunk() -> ActionChunk {
        ActionChunk::new((0..CHUNK_LEN).map(action).collect()).unwrap()
    }

    /// A chunk is one second at both rates (25 actions at 25 Hz, 125 setpoints at 125 Hz),
    /// and its gripper command chains: each action's ramp starts where the previous one ended,
    /// so the fingers never jump back to the chunk's first value.
    #[test]
    fn a_chunk_lasts_one_second_and_its_gripper_ramps_chain() {
        let c = chunk();
        let sp = interpolate_chunk(&pose(), 0.5, &c);
        assert_eq!(sp.len() as f64 / CONTROL_HZ, c.actions().len() as f64 / POLICY_HZ);
        assert_eq!(sp.len() as f64 / CONTROL_HZ, 1.0);
        // From 0.5 to the first action's 0: 0.4, 0.3, ... 0.
        let first: Vec<f32> = sp[..SUBSTEPS].iter().map(|s| s.gripper).collect();
        assert!(first.iter().zip([0.4, 0.3, 0.2, 0.1, 0.0]).all(|(a, b)| (a - b).abs() < 1e-6), "{first:?}");
        // Action 12 closes: its ramp rises from action 11's 0, and the ones after stay closed.
        let close: Vec<f32> = sp[12 * SUBSTEPS..13 * SUBSTEPS].iter().map(|s| s.gripper).collect();
        assert!(close.iter().zip([0.2, 0.4, 0.6, 0.8, 1.0]).all(|(a, b)| (a - b).abs() < 1e-6), "{close:?}");
        assert!(sp[13 * SUBSTEPS..].iter().all(|s| s.gripper == 1.0));
    }

    #[test]
    fn chunk_gives_125_setpoints_ending_each_action_at_apply() {
        let c = chunk();
        let sp = interpolate_chunk(&pose(), 0.0, &c);
        assert_eq!(sp.len(), CHUNK_LEN * SUBSTEPS);
        let mut p = pose();
        for (i, a) in c.actions().iter().enumerate() {
            p = p.apply(a);
            let end = sp[i * SUBSTEPS + SUBSTEPS - 1];
            assert!((end.pose.pos - p.pos).norm() < 1e-12);
            assert!(end.pose.rot.angle_to(&p.rot) < 1e-9);
            assert_eq!(end.gripper, a.gripper);
        }
    }

    #[test]
    fn substeps_evenly_spaced() {
        let (start, a) = (pose(), action(7));
        let steps = interpolate(&start, 0.0, &a);
        assert_eq!(steps[SUBSTEPS - 1].pose, start.apply(&a));
        let dpos = a.dpos_f64() / SUBSTEPS as f64;
        let angle = a.drot_f64().norm() / SUBSTEPS as f64;
        let mut prev = start;
        for s in &steps {
            assert!((s.pose.pos - prev.pos - dpos).norm() < 1e-12);
            assert!((s.pose.rot.angle_to(&prev.rot) - angle).abs() < 1e-9);
            prev = s.pose;
        }
        let g: Vec<f32> = interpolate(&start, 0.0, &Action { gripper: 1.0, ..a }).iter().map(|s| s.gripper).collect();
        assert_eq!(g, [0.2, 0.4, 0.6, 0.8, 1.0]);
    }

    #[test]
    fn array_round_trip() {
        let a = action(3);
        assert_eq!(Action::from_array(a.to_array()), a);
        assert!(a.is_finite());
        assert!(!Action { gripper: f32::NAN, ..a }.is_finite());
        let p = pose();
        assert_eq!(EePose::from_isometry(&p.to_isometry()), p);
        let [x, y, z, w] = p.quat_xyzw();
        assert_eq!(p.rot.quaternion().coords, nalgebra::Vector4::new(x, y, z, w));
        assert_eq!(p.pos_array(), [-0.3, -0.2, 0.25]);
    }

    #[test]
    fn bad_chunks_refused() {
        let short: Vec<Action> = (0..CHUNK_LEN - 1).map(action).collect();
        assert_eq!(ActionChunk::new(short), Err(ChunkError::WrongLength { expected: CHUNK_LEN, got: CHUNK_LEN - 1 }));
        let mut bad: Vec<Action> = (0..CHUNK_LEN).map(action).collect();
        bad[9].drot[1] = f32::NAN;
        bad[17].dpos[0] = f32::INFINITY;
        assert_eq!(ActionChunk::new(bad), Err(ChunkError::NonFinite { index: 9 }));
    }

    proptest! {
        #[test]
        fn action_between_round_trips(
            d in proptest::array::uniform3(-0.05f64..0.05),
            axis in proptest::array::uniform3(-1.0f64..1.0),
            angle in 0.0f64..3.0,
            g in 0.0f32..=1.0,
        ) {
            let axis = Vector3::from(axis);
            prop_assume!(axis.norm() > 1e-3);
            let from = pose();
            let to = EePose {
                pos: from.pos + Vector3::from(d),
                rot: UnitQuaternion::from_scaled_axis(axis.normalize() * angle) * from.rot,
            };
            let a = action_between(&from, &to, g);
            prop_assert_eq!(a.gripper, g);
            let reached = from.apply(&a);
            prop_assert!((reached.pos - to.pos).norm() < 1e-6);
            prop_assert!(reached.rot.angle_to(&to.rot) < 1e-5);
        }
    }
}
