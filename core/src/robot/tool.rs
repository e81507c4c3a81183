//! The tool on the UR3's flange: where its centre point is and how wide the gripper opens.
//! The simulator, the chunk executor and the RTDE session all measure from here.
use nalgebra as na;

/// Distance from the UR3 flange to the tool centre point, metres.
pub const TOOL_LENGTH: f64 = 0.14;
/// Widest opening of the gripper, metres (a Robotiq 2F-85-like gripper).
pub const GRIPPER_MAX_WIDTH: f32 = 0.085;

/// Flange pose → TCP pose.
pub fn tcp_of_flange(flange: &na::Isometry3<f64>) -> na::Isometry3<f64> {
    flange * na::Translation3::new(0.0, 0.0, TOOL_LENGTH)
}

/// TCP pose → flange pose.
pub fn flange_of_tcp(tcp: &na::Isometry3<f64>) -> na::Isometry3<f64> {
    tcp * na::Translation3::new(0.0, 0.0, -TOOL_LENGTH)
}
