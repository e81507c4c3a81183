//! # istar-core
//!
//! The reference implementation of iSTAR ("Differentiate-and-Inject"): a tabletop
//! simulator with a UR3 arm, the paper's real-world task suite and its scripted
//! expert, the UR3 kinematics and the 25 Hz → 125 Hz chunk execution.
//!
//! The crate is `#![no_std]` with `alloc`; everything that needs the operating
//! system (the command line, pictures, benchmarks) sits behind the `std` feature.
//! See `ARCHITECTURE.md` at the repository root for the data flow.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod agent;
pub mod data;
pub mod model;
pub mod prelude;
pub mod robot;
pub mod rtde;
pub mod sim;
pub mod vima;

#[cfg(feature = "train")]
pub mod bench;
#[cfg(feature = "cli")]
pub mod render;
#[cfg(feature = "train")]
pub mod train;
