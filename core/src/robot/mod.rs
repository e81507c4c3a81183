//! The robot side: UR3 kinematics and the execution of 25 Hz action chunks on the
//! 125 Hz control loop, the tool's geometry, the observation a policy reads and the face every
//! chunk policy shares. Shared by the simulator and the RTDE control stack; nothing here
//! depends on the simulator's world.
pub mod chunk;
pub mod exec;
pub mod observation;
pub mod policy;
pub mod safety;
pub mod tool;
pub mod ur3;
