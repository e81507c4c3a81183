//! The robot side: UR3 kinematics and the execution of 25 Hz action chunks on the
//! 125 Hz control loop, the tool's geometry, and the observation a policy reads. Shared by the
//! simulator and the RTDE control stack; nothing here depends on the simulator's world.
pub mod chunk;
pub mod exec;
pub mod observation;
pub mod safety;
pub mod tool;
pub mod ur3;
