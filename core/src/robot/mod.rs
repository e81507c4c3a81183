//! The robot side: UR3 kinematics and the execution of 25 Hz action chunks on the
//! 125 Hz control loop. Shared by the simulator and the RTDE control stack.
pub mod chunk;
pub mod exec;
pub mod safety;
pub mod ur3;
