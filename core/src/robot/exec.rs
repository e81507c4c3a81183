//! Chunk execution on the arm: a chunk of 25 actions (25 Hz) becomes 125 setpoints at
//! 125 Hz (each action linearly interpolated into 5 sub-steps, [`interpolate_chunk`]) and
//! then 125 joint targets through inverse kinematics with continuity: every target is the
//! IK solution nearest the previous target on the same branch, and the commanded pose and
//! joints carry over from one chunk to the next. The whole chunk is executed, then the
//! policy is queried again.
//!
//! Shared by the RTDE client (which sends the joint targets) and the virtual UR3 (whose
//! arm follows them with [`servo_step`], as `servoj` does on the controller).
use crate::prelude::*;
use crate::robot::chunk::{interpolate_chunk, ActionChunk, EePose, Setpoint};
use crate::robot::safety::JointCommand;
use crate::robot::ur3::{JointLimits, Joints, Ur3};
use nalgebra::{Isometry3, Translation3};

/// Largest joint change to an IK solution that still counts as the same branch, radians.
pub const MAX_BRANCH_JUMP: f64 = 0.6;

/// Turns chunks into joint targets, keeping the commanded pose and the joints across chunks.
#[derive(Clone, Debug)]
pub struct ChunkExecutor {
    kin: Ur3,
    tool_length: f64,
    /// The pose the last setpoint commanded (the next action is a delta from it).
    pub commanded: EePose,
    /// The gripper command of the last setpoint.
    pub gripper: f32,
    /// The joint target of the last setpoint.
    pub joints: Joints,
    /// Setpoints whose pose had no IK solution on the current branch (the arm holds there).
    pub ik_failures: u32,
}

impl ChunkExecutor {
    /// Starts from the measured joints and gripper command; the commanded pose is their TCP pose.
    pub fn new(kin: Ur3, tool_length: f64, joints: Joints, gripper: f32) -> Self {
        let commanded = tcp_pose(&kin, tool_length, &joints);
        Self { kin, tool_length, commanded, gripper, joints, ik_failures: 0 }
    }

    /// The arm's kinematics.
    pub fn kinematics(&self) -> &Ur3 {
        &self.kin
    }

    /// The IK solution for a TCP pose nearest `from` if it lies on the same branch (no joint
    /// further than [`MAX_BRANCH_JUMP`]); `None` when unreachable or on another branch.
    pub fn same_branch_ik(kin: &Ur3, tool_length: f64, tcp: &EePose, from: &Joints) -> Option<Joints> {
        let flange = tcp.to_isometry() * Translation3::new(0.0, 0.0, -tool_length);
        let q = kin.ik_nearest(&flange, from).ok()?;
        q.iter().zip(from).all(|(a, b)| (a - b).abs() < MAX_BRANCH_JUMP).then_some(q)
    }

    /// The joint target of one setpoint; a pose without a same-branch solution keeps the
    /// previous joints (and is counted), as the simulator's controller does.
    pub fn step(&mut self, sp: &Setpoint) -> JointCommand {
        self.commanded = sp.pose;
        self.gripper = sp.gripper;
        match Self::same_branch_ik(&self.kin, self.tool_length, &sp.pose, &self.joints) {
            Some(q) => self.joints = q,
            None => self.ik_failures += 1,
        }
        JointCommand { q: self.joints, gripper: sp.gripper as f64 }
    }

    /// The 125 joint targets of a chunk, in execution order.
    pub fn plan_chunk(&mut self, chunk: &ActionChunk) -> Vec<JointCommand> {
        interpolate_chunk(&self.commanded, self.gripper, chunk).iter().map(|sp| self.step(sp)).collect()
    }
}

/// The TCP pose of joints `q` for a tool `tool_length` along the flange z axis.
pub fn tcp_pose(kin: &Ur3, tool_length: f64, q: &Joints) -> EePose {
    let flange: Isometry3<f64> = kin.fk(q);
    EePose::from_isometry(&(flange * Translation3::new(0.0, 0.0, tool_length)))
}

/// One servo cycle of `dt` seconds from `current` towards `target`, each joint limited to its
/// speed limit: what `servoj` does with a target it cannot reach in one cycle.
pub fn servo_step(current: &Joints, target: &Joints, limits: &JointLimits, dt: f64) -> Joints {
    let mut next = *current;
    for j in 0..6 {
        let max = limits.max_speed[j] * dt;
        next[j] += (target[j] - next[j]).clamp(-max, max);
    }
    next
}

/// Joint-space linear interpolation of one 125 Hz target into `n` targets of a faster loop
/// (4 at 500 Hz), ending at `to`.
pub fn upsample(from: &JointCommand, to: &JointCommand, n: usize) -> Vec<JointCommand> {
    (1..=n)
        .map(|k| {
            let t = k as f64 / n as f64;
            let q = core::array::from_fn(|j| from.q[j] + (to.q[j] - from.q[j]) * t);
            JointCommand { q, gripper: from.gripper + (to.gripper - from.gripper) * t }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::chunk::{Action, CHUNK_LEN, SUBSTEPS};

    const Q: Joints = [2.6, -2.0, 1.7, -1.3, -core::f64::consts::FRAC_PI_2, -2.1];

    fn chunk(dz: f32, g: f32) -> ActionChunk {
        ActionChunk::new(vec![Action { dpos: [0.002, 0.0, dz], drot: [0.0, 0.0, 0.01], gripper: g }; CHUNK_LEN]).unwrap()
    }

    #[test]
    fn chunk_gives_125_continuous_targets_reaching_the_poses() {
        let kin = Ur3::new();
        let mut ex = ChunkExecutor::new(kin.clone(), 0.14, Q, 0.0);
        let start = ex.commanded;
        let a = ex.plan_chunk(&chunk(-0.001, 1.0));
        assert_eq!(a.len(), CHUNK_LEN * SUBSTEPS);
        let b = ex.plan_chunk(&chunk(0.001, 0.0));
        let all: Vec<_> = a.iter().chain(&b).collect();
        let mut prev = Q;
        for c in &all {
            assert!(c.q.iter().zip(&prev).all(|(x, y)| (x - y).abs() < 0.05), "jump {:?} -> {:?}", prev, c.q);
            prev = c.q;
        }
        // The first chunk ends 5 cm along x and 2.5 cm down; the second comes back up.
        let end = tcp_pose(&kin, 0.14, &a.last().unwrap().q);
        assert!((end.pos - start.pos - nalgebra::Vector3::new(0.05, 0.0, -0.025)).norm() < 1e-6);
        assert_eq!(a.last().unwrap().gripper, 1.0);
        assert_eq!(b.last().unwrap().gripper, 0.0);
        assert_eq!(ex.ik_failures, 0);
    }

    #[test]
    fn unreachable_pose_holds_the_joints() {
        let mut ex = ChunkExecutor::new(Ur3::new(), 0.14, Q, 0.0);
        let far = Setpoint { pose: EePose { pos: nalgebra::Vector3::new(2.0, 0.0, 0.2), rot: ex.commanded.rot }, gripper: 0.0 };
        assert_eq!(ex.step(&far).q, Q);
        assert_eq!(ex.ik_failures, 1);
    }

    #[test]
    fn servo_and_upsample() {
        let l = JointLimits::UR3;
        let mut t = Q;
        t[0] += 1.0;
        let n = servo_step(&Q, &t, &l, 0.008);
        assert!((n[0] - Q[0] - core::f64::consts::PI * 0.008).abs() < 1e-12);
        assert_eq!(servo_step(&Q, &Q, &l, 0.008), Q);
        let a = JointCommand { q: Q, gripper: 0.0 };
        let b = JointCommand { q: t, gripper: 1.0 };
        let u = upsample(&a, &b, 4);
        assert_eq!(u.len(), 4);
        assert!((u[0].q[0] - Q[0] - 0.25).abs() < 1e-12 && u[3].q == t && u[1].gripper == 0.5);
    }
}
