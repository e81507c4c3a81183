//! Kinematics of the Universal Robots UR3 arm (CB-series and e-Series).
//!
//! Forward kinematics is the standard Denavit–Hartenberg product
//! `T = Π Rz(qᵢ)·Tz(dᵢ)·Tx(aᵢ)·Rx(αᵢ)`; inverse kinematics is the closed-form
//! solution for UR arms (Hawkins, "Analytic Inverse Kinematics for the
//! Universal Robots UR-5/UR-10 Arms"), giving up to eight joint solutions.
//!
//! All lengths are in metres, angles in radians, speeds in rad/s.

use alloc::vec::Vec;
use core::f64::consts::{FRAC_PI_2, PI, TAU};
use core::fmt;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// The six joint angles of the arm (base, shoulder, elbow, wrist 1, wrist 2, wrist 3), in radians.
pub type Joints = [f64; 6];

/// Below this `|sin q5|` the wrist is singular (wrist 1 and wrist 3 axes aligned).
const WRIST_SINGULAR_EPS: f64 = 1e-10;
/// How far an `acos` argument may exceed ±1 from round-off before the target counts as unreachable.
const ACOS_TOLERANCE: f64 = 1e-9;

/// Standard Denavit–Hartenberg parameters of a six-joint arm.
///
/// Joint `i` contributes `Rz(qᵢ)·Tz(d[i])·Tx(a[i])·Rx(alpha[i])`.
/// The inverse kinematics assumes the UR joint layout
/// (`alpha = [π/2, 0, 0, π/2, −π/2, 0]`, `a[0] = a[3] = a[4] = a[5] = 0`, `d[1] = d[2] = 0`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DhParams {
    /// Link offsets along the previous joint axis, in metres.
    pub d: [f64; 6],
    /// Link lengths along the common normal, in metres.
    pub a: [f64; 6],
    /// Link twists about the common normal, in radians.
    pub alpha: [f64; 6],
}

const UR_ALPHA: [f64; 6] = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];

impl DhParams {
    /// The CB-series UR3.
    pub const UR3: DhParams =
        DhParams { d: [0.1519, 0.0, 0.0, 0.11235, 0.08535, 0.0819], a: [0.0, -0.24365, -0.21325, 0.0, 0.0, 0.0], alpha: UR_ALPHA };
    /// The e-Series UR3e.
    pub const UR3E: DhParams =
        DhParams { d: [0.15185, 0.0, 0.0, 0.13105, 0.08535, 0.0921], a: [0.0, -0.24355, -0.2132, 0.0, 0.0, 0.0], alpha: UR_ALPHA };

    /// The transform contributed by joint `i` (0-based) at angle `q`.
    fn joint_transform(&self, i: usize, q: f64) -> Isometry3<f64> {
        let (s, c) = (libm::sin(q), libm::cos(q));
        let rot =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q) * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha[i]);
        Isometry3::from_parts(Translation3::new(self.a[i] * c, self.a[i] * s, self.d[i]), rot)
    }
}

/// Position and speed limits of each joint.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointLimits {
    /// Lowest allowed angle of each joint, in radians.
    pub min: Joints,
    /// Highest allowed angle of each joint, in radians.
    pub max: Joints,
    /// Highest allowed speed of each joint, in rad/s.
    pub max_speed: Joints,
}

impl JointLimits {
    /// UR3 / UR3e limits: ±360° on every joint; 180°/s for base, shoulder and elbow, 360°/s for the wrists.
    pub const UR3: JointLimits = JointLimits { min: [-TAU; 6], max: [TAU; 6], max_speed: [PI, PI, PI, TAU, TAU, TAU] };

    /// Checks that every joint angle is finite and within `[min, max]`.
    pub fn check_position(&self, q: &Joints) -> Result<(), KinematicsError> {
        check_finite(q)?;
        for (joint, &value) in q.iter().enumerate() {
            if value < self.min[joint] || value > self.max[joint] {
                return Err(KinematicsError::JointLimit { joint, value });
            }
        }
        Ok(())
    }

    /// Checks that moving from `from` to `to` in `dt` seconds stays within the joint speed limits.
    ///
    /// A non-finite angle, or a `dt` that is not finite and positive, gives [`KinematicsError::NonFinite`].
    pub fn check_step(&self, from: &Joints, to: &Joints, dt: f64) -> Result<(), KinematicsError> {
        check_finite(from)?;
        check_finite(to)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(KinematicsError::NonFinite);
        }
        for joint in 0..6 {
            let speed = libm::fabs(to[joint] - from[joint]) / dt;
            let max = self.max_speed[joint];
            if speed > max {
                return Err(KinematicsError::SpeedLimit { joint, speed, max });
            }
        }
        Ok(())
    }
}

/// Why a kinematic query or check failed.
#[derive(Debug, Clone, PartialEq)]
pub enum KinematicsError {
    /// No joint configuration reaches the target pose.
    Unreachable,
    /// An input contained NaN or infinity.
    NonFinite,
    /// Joint `joint` (0-based) would be at `value` rad, outside its position limits.
    JointLimit { joint: usize, value: f64 },
    /// Joint `joint` (0-based) would move at `speed` rad/s, above its limit `max` rad/s.
    SpeedLimit { joint: usize, speed: f64, max: f64 },
}

impl fmt::Display for KinematicsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Unreachable => write!(f, "target pose is out of reach"),
            Self::NonFinite => write!(f, "input is not finite"),
            Self::JointLimit { joint, value } => {
                write!(f, "joint {joint} at {value} rad is outside its limits")
            }
            Self::SpeedLimit { joint, speed, max } => {
                write!(f, "joint {joint} speed {speed} rad/s exceeds {max} rad/s")
            }
        }
    }
}

/// A UR3 arm: its geometry and joint limits.
#[derive(Clone, Debug, PartialEq)]
pub struct Ur3 {
    /// Denavit–Hartenberg geometry.
    pub dh: DhParams,
    /// Joint position and speed limits.
    pub limits: JointLimits,
}

impl Default for Ur3 {
    fn default() -> Self {
        Self::new()
    }
}

impl Ur3 {
    /// A CB-series UR3.
    pub fn new() -> Self {
        Self { dh: DhParams::UR3, limits: JointLimits::UR3 }
    }

    /// An e-Series UR3e.
    pub fn ur3e() -> Self {
        Self { dh: DhParams::UR3E, limits: JointLimits::UR3 }
    }

    /// Flange pose in the base frame (standard DH product).
    pub fn fk(&self, q: &Joints) -> Isometry3<f64> {
        (0..6).fold(Isometry3::identity(), |t, i| t * self.dh.joint_transform(i, q[i]))
    }

    /// Frames of base and each joint 1..6 (7 isometries) for drawing the links.
    ///
    /// Entry 0 is the base (identity), entry `i` is the frame after joint `i`; entry 6 is the flange.
    pub fn link_frames(&self, q: &Joints) -> [Isometry3<f64>; 7] {
        let mut frames = [Isometry3::identity(); 7];
        for i in 0..6 {
            frames[i + 1] = frames[i] * self.dh.joint_transform(i, q[i]);
        }
        frames
    }

    /// All analytic IK solutions (≤ 8), each wrapped to (−π, π]; empty when unreachable.
    /// Rejects non-finite targets.
    ///
    /// At a wrist singularity (`sin q5 ≈ 0`) wrist 3 is set to 0.
    pub fn ik(&self, flange: &Isometry3<f64>) -> Result<Vec<Joints>, KinematicsError> {
        self.ik_with_hint(flange, 0.0)
    }

    /// The IK solution nearest `current` (Euclidean in joint space), each joint shifted by ±2π
    /// where that brings it nearer while staying within limits. Gives continuity across
    /// successive targets.
    ///
    /// At a wrist singularity wrist 3 keeps its current angle.
    pub fn ik_nearest(&self, flange: &Isometry3<f64>, current: &Joints) -> Result<Joints, KinematicsError> {
        check_finite(current)?;
        let mut best: Option<(f64, Joints)> = None;
        for sol in self.ik_with_hint(flange, current[5])? {
            let Some(q) = self.unwrap_near(&sol, current) else {
                continue;
            };
            let dist: f64 = (0..6).map(|j| (q[j] - current[j]) * (q[j] - current[j])).sum();
            if best.is_none_or(|(d, _)| dist < d) {
                best = Some((dist, q));
            }
        }
        best.map(|(_, q)| q).ok_or(KinematicsError::Unreachable)
    }

    /// Shifts each joint of `sol` by 0 or ±2π to lie nearest `current` within limits;
    /// `None` if some joint has no in-limit choice.
    fn unwrap_near(&self, sol: &Joints, current: &Joints) -> Option<Joints> {
        let mut q = *sol;
        for j in 0..6 {
            let (lo, hi) = (self.limits.min[j], self.limits.max[j]);
            q[j] = [sol[j], sol[j] + TAU, sol[j] - TAU]
                .into_iter()
                .filter(|&c| c >= lo && c <= hi)
                .min_by(|x, y| libm::fabs(x - current[j]).total_cmp(&libm::fabs(y - current[j])))?;
        }
        Some(q)
    }

    /// Closed-form IK; `q6_hint` is used for wrist 3 at a wrist singularity.
    fn ik_with_hint(&self, flange: &Isometry3<f64>, q6_hint: f64) -> Result<Vec<Joints>, KinematicsError> {
        let (t, r) = (&flange.translation.vector, &flange.rotation);
        if !(t.iter().all(|v| v.is_finite()) && r.coords.iter().all(|v| v.is_finite())) {
            return Err(KinematicsError::NonFinite);
        }
        let DhParams { d, a, .. } = self.dh;
        let mut out = Vec::with_capacity(8);

        // Base: the wrist centre (frame 5 origin) sits d4 off the shoulder plane.
        let p05 = flange.transform_point(&Point3::new(0.0, 0.0, -d[5]));
        let Some(phi) = safe_acos(d[3] / libm::hypot(p05.x, p05.y)) else {
            return Ok(out);
        };
        let psi = libm::atan2(p05.y, p05.x);
        for q1 in [psi + phi + FRAC_PI_2, psi - phi + FRAC_PI_2] {
            // Flange in frame 1: R16 = Rz(q2+q3+q4)·Ry(−q5)·Rz(q6), whose bottom row is
            // [sin q5·cos q6, −sin q5·sin q6, cos q5].
            let t16 = self.dh.joint_transform(0, q1).inverse() * flange;
            let m16 = t16.rotation.to_rotation_matrix().into_inner();
            let s5_abs = libm::hypot(m16[(2, 0)], m16[(2, 1)]);
            let q5_abs = libm::atan2(s5_abs, m16[(2, 2)]);
            for (q5, sign) in [(q5_abs, 1.0), (-q5_abs, -1.0)] {
                let q6 = if s5_abs < WRIST_SINGULAR_EPS { q6_hint } else { libm::atan2(-sign * m16[(2, 1)], sign * m16[(2, 0)]) };
                // Frame 4 in frame 1: a planar two-link problem for shoulder and elbow.
                let t14 = t16 * (self.dh.joint_transform(4, q5) * self.dh.joint_transform(5, q6)).inverse();
                let p = t14.translation.vector;
                let c3 = (p.x * p.x + p.y * p.y - a[1] * a[1] - a[2] * a[2]) / (2.0 * a[1] * a[2]);
                let Some(acos3) = safe_acos(c3) else { continue };
                let m14 = t14.rotation.to_rotation_matrix().into_inner();
                let q234 = libm::atan2(m14[(1, 0)], m14[(0, 0)]);
                for q3 in [acos3, -acos3] {
                    let q2 = libm::atan2(p.y, p.x) - libm::atan2(a[2] * libm::sin(q3), a[1] + a[2] * libm::cos(q3));
                    let q4 = q234 - q2 - q3;
                    out.push([q1, q2, q3, q4, q5, q6].map(wrap_angle));
                }
            }
        }
        Ok(out)
    }
}

fn check_finite(q: &Joints) -> Result<(), KinematicsError> {
    if q.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(KinematicsError::NonFinite)
    }
}

/// `acos(x)`, tolerating round-off just beyond ±1; `None` when clearly out of range (or NaN).
fn safe_acos(x: f64) -> Option<f64> {
    if libm::fabs(x) <= 1.0 + ACOS_TOLERANCE {
        Some(libm::acos(x.clamp(-1.0, 1.0)))
    } else {
        None
    }
}

/// Wraps an angle into (−π, π].
fn wrap_angle(x: f64) -> f64 {
    x - TAU * libm::ceil((x - PI) / TAU)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rot_err(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
        let q = a.rotation.inverse() * b.rotation;
        2.0 * libm::atan2(q.imag().norm(), libm::fabs(q.w))
    }

    fn pos_err(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
        (a.translation.vector - b.translation.vector).norm()
    }

    fn same_mod_2pi(a: &Joints, b: &Joints, tol: f64) -> bool {
        (0..6).all(|j| libm::fabs(wrap_angle(a[j] - b[j])) < tol)
    }

    #[test]
    fn fk_zero_joints() {
        let p = Ur3::new().fk(&[0.0; 6]).translation.vector;
        assert!((p.x - (-0.4569)).abs() < 1e-12, "{p}");
        assert!((p.y - (-0.19425)).abs() < 1e-12, "{p}");
        assert!((p.z - 0.06655).abs() < 1e-12, "{p}");
        let frames = Ur3::new().link_frames(&[0.0; 6]);
        assert_eq!(frames[0], Isometry3::identity());
        assert!(pos_err(&frames[6], &Ur3::new().fk(&[0.0; 6])) < 1e-15);
    }

    #[test]
    fn generic_pose_has_eight_solutions() {
        let arm = Ur3::new();
        let sols = arm.ik(&arm.fk(&[0.4, -1.1, 1.3, -0.9, 1.2, 0.5])).unwrap();
        assert_eq!(sols.len(), 8);
    }

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * TAU + 0.5) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-7.0) - (-7.0 + TAU)).abs() < 1e-12);
    }

    #[test]
    fn unreachable_and_non_finite() {
        let arm = Ur3::new();
        let far = Isometry3::translation(2.0, 0.0, 0.3);
        assert_eq!(arm.ik(&far), Ok(Vec::new()));
        assert_eq!(arm.ik_nearest(&far, &[0.0; 6]), Err(KinematicsError::Unreachable));
        let nan = Isometry3::translation(f64::NAN, 0.0, 0.3);
        assert_eq!(arm.ik(&nan), Err(KinematicsError::NonFinite));
        assert_eq!(arm.ik_nearest(&nan, &[0.0; 6]), Err(KinematicsError::NonFinite));
        let ok = arm.fk(&[0.1, -1.0, 1.0, -1.5, -1.5, 0.0]);
        assert_eq!(arm.ik_nearest(&ok, &[f64::NAN; 6]), Err(KinematicsError::NonFinite));
    }

    #[test]
    fn wrist_singularity_keeps_wrist3() {
        let arm = Ur3::new();
        let q = [0.3, -1.2, 1.1, -0.4, 0.0, 0.7];
        let target = arm.fk(&q);
        let sol = arm.ik_nearest(&target, &q).unwrap();
        assert!(pos_err(&arm.fk(&sol), &target) < 1e-6);
        assert!(rot_err(&arm.fk(&sol), &target) < 1e-6);
        assert!((sol[5] - q[5]).abs() < 1e-9, "{sol:?}");
    }

    #[test]
    fn ik_nearest_unwraps_past_pi() {
        let arm = Ur3::new();
        let q = [3.5, -1.0, 1.2, -1.0, 1.0, -4.0];
        let sol = arm.ik_nearest(&arm.fk(&q), &q).unwrap();
        assert!(q.iter().zip(&sol).all(|(a, b)| (a - b).abs() < 1e-6), "{sol:?}");
    }

    #[test]
    fn limits() {
        let l = JointLimits::UR3;
        assert!(l.check_position(&[0.0; 6]).is_ok());
        assert_eq!(l.check_position(&[0.0, 0.0, 7.0, 0.0, 0.0, 0.0]), Err(KinematicsError::JointLimit { joint: 2, value: 7.0 }));
        assert_eq!(l.check_position(&[f64::NAN; 6]), Err(KinematicsError::NonFinite));
        let dt = 1.0 / 125.0;
        let from = [0.0; 6];
        // Base at 180°/s is allowed; slightly faster is not.
        assert!(l.check_step(&from, &[PI * dt * 0.999, 0.0, 0.0, 0.0, 0.0, 0.0], dt).is_ok());
        assert!(matches!(
            l.check_step(&from, &[0.0, PI * dt * 1.5, 0.0, 0.0, 0.0, 0.0], dt),
            Err(KinematicsError::SpeedLimit { joint: 1, .. })
        ));
        // Wrists may go twice as fast.
        assert!(l.check_step(&from, &[0.0, 0.0, 0.0, 0.0, 0.0, PI * dt * 1.5], dt).is_ok());
        assert_eq!(l.check_step(&from, &from, 0.0), Err(KinematicsError::NonFinite));
    }

    /// Joints in (−π, π], with elbow and wrist 2 away from their singularities (|sin q| > 0.1).
    fn joints() -> impl Strategy<Value = Joints> {
        let angle = || -PI..=PI;
        let regular = || (0.11..PI - 0.11, any::<bool>()).prop_map(|(q, neg)| if neg { -q } else { q });
        (angle(), angle(), regular(), angle(), regular(), angle()).prop_map(|(q1, q2, q3, q4, q5, q6)| [q1, q2, q3, q4, q5, q6])
    }

    /// Away from the shoulder singularity (wrist centre near the base axis cylinder of radius d4).
    fn regular(arm: &Ur3, q: &Joints) -> bool {
        let p05 = arm.fk(q).transform_point(&Point3::new(0.0, 0.0, -arm.dh.d[5]));
        libm::hypot(p05.x, p05.y) > arm.dh.d[3] + 0.01
    }

    proptest! {
        // About a quarter of random poses fold the wrist centre near the base axis.
        #![proptest_config(ProptestConfig { max_global_rejects: 1 << 20, ..ProptestConfig::default() })]

        #[test]
        fn ik_solutions_reach_target(q in joints(), e in any::<bool>()) {
            let arm = if e { Ur3::ur3e() } else { Ur3::new() };
            prop_assume!(regular(&arm, &q));
            let target = arm.fk(&q);
            let sols = arm.ik(&target).unwrap();
            prop_assert!(!sols.is_empty() && sols.len() <= 8);
            for s in &sols {
                prop_assert!(s.iter().all(|v| *v > -PI && *v <= PI));
                let f = arm.fk(s);
                prop_assert!(pos_err(&f, &target) < 1e-6, "pos {} for {:?}", pos_err(&f, &target), s);
                prop_assert!(rot_err(&f, &target) < 1e-6, "rot {} for {:?}", rot_err(&f, &target), s);
            }
            prop_assert!(sols.iter().any(|s| same_mod_2pi(s, &q, 1e-6)), "{:?} not in {:?}", q, sols);
        }

        #[test]
        fn ik_nearest_returns_start(q in joints()) {
            let arm = Ur3::new();
            prop_assume!(regular(&arm, &q));
            let sol = arm.ik_nearest(&arm.fk(&q), &q).unwrap();
            prop_assert!(q.iter().zip(&sol).all(|(a, b)| (a - b).abs() < 1e-6), "{:?} vs {:?}", q, sol);
        }
    }
}
