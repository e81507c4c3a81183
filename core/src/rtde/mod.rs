//! Universal Robots' Real-Time Data Exchange (RTDE): the wire codec (no_std), and with
//! `std` a client, the istar control session on top of it, and a virtual UR3 that serves
//! the tabletop simulator over RTDE with the same registers and watchdog as the URScript
//! program in `ur3/istar_servo.script`.
//!
//! The register map shared by the client, the URScript program and the virtual UR3 is in
//! [`registers`].
pub mod codec;
pub mod registers;

#[cfg(feature = "std")]
pub mod client;
#[cfg(feature = "std")]
pub mod session;
#[cfg(feature = "std")]
pub mod virtual_ur3;
