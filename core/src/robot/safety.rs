//! The safety layer every joint command passes before it reaches the arm.
//!
//! A command is the six joint targets of one control cycle and the gripper command.
//! It is refused when any value is NaN or infinite, a joint leaves its position range,
//! a joint would move faster than its speed limit since the last accepted command,
//! the tool centre point leaves the workspace box, or the tool would move faster than
//! the maximum tool speed. The first refusal latches a protective stop: nothing more is
//! passed until [`SafetyLayer::reset`], and the reason is kept for the report.
use crate::robot::ur3::{JointLimits, Joints, Ur3};
use core::fmt;
use nalgebra::{Isometry3, Translation3, Vector3};

/// An axis-aligned box in the robot's base frame, metres.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Workspace {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Workspace {
    /// The tabletop cell of the simulator: the table top is z = 0 and the arm's base sits at
    /// the origin; the box keeps the tool centre point over the table, above its surface
    /// and within the UR3's reach.
    pub const TABLETOP: Workspace = Workspace { min: [-0.55, -0.55, 0.003], max: [0.6, 0.55, 0.6] };

    /// Whether a point lies in the box.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// What the safety layer enforces.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SafetyLimits {
    /// Joint position and speed limits.
    pub joints: JointLimits,
    /// The box the tool centre point must stay in.
    pub workspace: Workspace,
    /// Highest tool centre point speed, m/s.
    pub max_tool_speed: f64,
    /// Distance from the flange to the tool centre point along the flange z axis, metres.
    pub tool_length: f64,
    /// Control period, seconds (8 ms at 125 Hz, 2 ms at 500 Hz).
    pub dt: f64,
}

impl SafetyLimits {
    /// UR3 joint limits, the tabletop workspace and a 1 m/s tool speed limit (the UR
    /// safety system's default tool speed limit is 1.5 m/s; the tabletop work needs
    /// less than half of 1 m/s) for a tool of `tool_length` at `control_hz`.
    pub fn ur3(tool_length: f64, control_hz: f64) -> Self {
        Self { joints: JointLimits::UR3, workspace: Workspace::TABLETOP, max_tool_speed: 1.0, tool_length, dt: 1.0 / control_hz }
    }
}

/// One control cycle's command: joint targets and the gripper command (0 open, 1 closed).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointCommand {
    pub q: Joints,
    pub gripper: f64,
}

/// Why a command was refused.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub enum Violation {
    /// A joint target or the gripper command is NaN or infinite.
    NonFinite { field: &'static str, index: usize },
    /// The gripper command is outside [0, 1].
    Gripper { value: f64 },
    /// A joint target is outside its position range.
    JointPosition { joint: usize, value: f64, min: f64, max: f64 },
    /// A joint would move faster than its limit.
    JointSpeed { joint: usize, speed: f64, max: f64 },
    /// The tool centre point would leave the workspace box.
    Workspace { tcp: [f64; 3] },
    /// The tool centre point would move faster than the limit.
    ToolSpeed { speed: f64, max: f64 },
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite { field, index } => write!(f, "{field}[{index}] is not finite"),
            Self::Gripper { value } => write!(f, "gripper command {value} is outside [0, 1]"),
            Self::JointPosition { joint, value, min, max } => {
                write!(f, "joint {joint} target {value:.4} rad is outside [{min:.4}, {max:.4}]")
            }
            Self::JointSpeed { joint, speed, max } => {
                write!(f, "joint {joint} would move at {speed:.3} rad/s, above its limit {max:.3} rad/s")
            }
            Self::Workspace { tcp } => {
                write!(f, "tool centre point ({:.3}, {:.3}, {:.3}) m would leave the workspace box", tcp[0], tcp[1], tcp[2])
            }
            Self::ToolSpeed { speed, max } => {
                write!(f, "tool would move at {speed:.3} m/s, above the limit {max:.3} m/s")
            }
        }
    }
}

/// Checks commands against [`SafetyLimits`] and latches a protective stop on the first violation.
#[derive(Clone, Debug)]
pub struct SafetyLayer {
    kin: Ur3,
    limits: SafetyLimits,
    /// The last accepted joints (or the measured ones at the start) and their TCP position.
    last: Option<(Joints, Vector3<f64>)>,
    stop: Option<Violation>,
}

impl SafetyLayer {
    /// A layer for arm `kin`; `start` is the measured joint position the first command moves from.
    pub fn new(kin: Ur3, limits: SafetyLimits, start: Option<Joints>) -> Self {
        let mut s = Self { kin, limits, last: None, stop: None };
        if let Some(q) = start {
            s.last = q.iter().all(|v| v.is_finite()).then(|| (q, s.tcp(&q)));
        }
        s
    }

    /// The limits enforced.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// The tool centre point position of joints `q`.
    pub fn tcp(&self, q: &Joints) -> Vector3<f64> {
        let flange: Isometry3<f64> = self.kin.fk(q);
        (flange * Translation3::new(0.0, 0.0, self.limits.tool_length)).translation.vector
    }

    /// Passes `cmd` or refuses it. A refusal latches: every later command is refused with
    /// the same reason until [`reset`](Self::reset).
    pub fn check(&mut self, cmd: &JointCommand) -> Result<(), Violation> {
        self.check_after(cmd, self.limits.dt)
    }

    /// [`check`](Self::check) for a command that comes `dt` seconds after the last accepted
    /// one (a controller that skipped cycles without a new target).
    pub fn check_after(&mut self, cmd: &JointCommand, dt: f64) -> Result<(), Violation> {
        if let Some(v) = &self.stop {
            return Err(v.clone());
        }
        match self.violation(cmd, dt) {
            Some(v) => {
                self.stop = Some(v.clone());
                Err(v)
            }
            None => Ok(()),
        }
    }

    fn violation(&mut self, cmd: &JointCommand, dt: f64) -> Option<Violation> {
        let l = &self.limits;
        if let Some(index) = cmd.q.iter().position(|v| !v.is_finite()) {
            return Some(Violation::NonFinite { field: "q", index });
        }
        if !cmd.gripper.is_finite() {
            return Some(Violation::NonFinite { field: "gripper", index: 0 });
        }
        if !(0.0..=1.0).contains(&cmd.gripper) {
            return Some(Violation::Gripper { value: cmd.gripper });
        }
        for (joint, &value) in cmd.q.iter().enumerate() {
            let (min, max) = (l.joints.min[joint], l.joints.max[joint]);
            if value < min || value > max {
                return Some(Violation::JointPosition { joint, value, min, max });
            }
        }
        let tcp = self.tcp(&cmd.q);
        if !self.limits.workspace.contains(&tcp) {
            return Some(Violation::Workspace { tcp: [tcp.x, tcp.y, tcp.z] });
        }
        let l = &self.limits;
        if let Some((prev, prev_tcp)) = &self.last {
            for (joint, (now, before)) in cmd.q.iter().zip(prev).enumerate() {
                let speed = libm::fabs(now - before) / dt;
                let max = l.joints.max_speed[joint];
                if speed > max {
                    return Some(Violation::JointSpeed { joint, speed, max });
                }
            }
            let speed = (tcp - prev_tcp).norm() / dt;
            if speed > l.max_tool_speed {
                return Some(Violation::ToolSpeed { speed, max: l.max_tool_speed });
            }
        }
        self.last = Some((cmd.q, tcp));
        None
    }

    /// The reason of the latched protective stop, if any.
    pub fn stopped(&self) -> Option<&Violation> {
        self.stop.as_ref()
    }

    /// Clears a protective stop; the next command moves from the measured joints `start`.
    pub fn reset(&mut self, start: Joints) {
        self.stop = None;
        self.last = start.iter().all(|v| v.is_finite()).then(|| (start, self.tcp(&start)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prelude::*;

    const Q: Joints = [2.6, -2.0, 1.7, -1.3, -core::f64::consts::FRAC_PI_2, -2.1];

    fn layer() -> SafetyLayer {
        SafetyLayer::new(Ur3::new(), SafetyLimits::ur3(0.14, 125.0), Some(Q))
    }

    #[test]
    fn a_small_step_passes_and_a_stop_latches() {
        let mut s = layer();
        let mut q = Q;
        q[0] += 0.001;
        assert_eq!(s.check(&JointCommand { q, gripper: 0.5 }), Ok(()));
        let mut bad = q;
        bad[3] = f64::NAN;
        assert_eq!(s.check(&JointCommand { q: bad, gripper: 0.5 }), Err(Violation::NonFinite { field: "q", index: 3 }));
        // Latched: even a safe command is refused with the same reason.
        assert!(matches!(s.check(&JointCommand { q, gripper: 0.5 }), Err(Violation::NonFinite { .. })));
        s.reset(q);
        assert_eq!(s.check(&JointCommand { q, gripper: 0.5 }), Ok(()));
    }

    #[test]
    fn each_limit_refuses() {
        let mut q = Q;
        q[1] += 0.05; // 6.25 rad/s
        assert!(matches!(layer().check(&JointCommand { q, gripper: 0.0 }), Err(Violation::JointSpeed { joint: 1, .. })));
        let mut q = Q;
        q[2] = 7.0;
        assert!(matches!(layer().check(&JointCommand { q, gripper: 0.0 }), Err(Violation::JointPosition { joint: 2, .. })));
        assert!(matches!(layer().check(&JointCommand { q: Q, gripper: 1.5 }), Err(Violation::Gripper { .. })));
        assert!(matches!(
            layer().check(&JointCommand { q: Q, gripper: f64::INFINITY }),
            Err(Violation::NonFinite { field: "gripper", .. })
        ));
        // Shoulder lowered until the tool goes under the table.
        let mut s = SafetyLayer::new(Ur3::new(), SafetyLimits::ur3(0.14, 125.0), None);
        let under = (0..200)
            .map(|i| {
                let mut q = Q;
                q[1] += 0.01 * i as f64;
                q
            })
            .find(|q| s.tcp(q).z < 0.0)
            .unwrap();
        assert!(matches!(s.check(&JointCommand { q: under, gripper: 0.0 }), Err(Violation::Workspace { .. })));
        // A wrist may turn fast, but the tool 14 cm out may not sweep faster than 1 m/s.
        let mut s = layer();
        let mut q = Q;
        q[3] += 0.045; // 5.6 rad/s, under the wrist limit
        let v = s.check(&JointCommand { q, gripper: 0.0 }).unwrap_err();
        assert!(matches!(v, Violation::ToolSpeed { .. }), "{v}");
        assert!(v.to_string().contains("m/s"));
    }
}
