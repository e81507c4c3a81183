//! The register map of the istar servo program (`ur3/istar_servo.script`), shared by the
//! RTDE client, the URScript program on a real controller and the virtual UR3.
//!
//! Inputs (written by the client every control cycle; registers 24–47 are the ones UR
//! reserves for external RTDE clients):
//!
//! | register | meaning |
//! |---|---|
//! | `input_double_register_24..29` | joint targets q0..q5 for `servoj`, radians |
//! | `input_double_register_30` | gripper command, 0 = open … 1 = closed |
//! | `input_int_register_24` | watchdog: the client changes it every cycle |
//! | `input_int_register_25` | command: 0 hold, 1 servo to the targets, 2 stop |
//!
//! Outputs (written by the program):
//!
//! | register | meaning |
//! |---|---|
//! | `output_int_register_24` | program state ([`ProgramState`]) |
//! | `output_double_register_24` | gripper opening, metres |
use crate::prelude::*;

/// Names of the six joint target registers.
pub const TARGET_Q: [&str; 6] = [
    "input_double_register_24",
    "input_double_register_25",
    "input_double_register_26",
    "input_double_register_27",
    "input_double_register_28",
    "input_double_register_29",
];
/// The gripper command register.
pub const GRIPPER_CMD: &str = "input_double_register_30";
/// The watchdog register.
pub const WATCHDOG: &str = "input_int_register_24";
/// The command register.
pub const COMMAND: &str = "input_int_register_25";
/// The program state register.
pub const PROGRAM_STATE: &str = "output_int_register_24";
/// The gripper opening register.
pub const GRIPPER_WIDTH: &str = "output_double_register_24";

/// How long the watchdog register may stay unchanged before the program stops the arm, by
/// default: 16 ms, two cycles of a CB3 at 125 Hz (eight of an e-Series at 500 Hz), as
/// `WATCHDOG_S` in `ur3/istar_servo.script`. Shorter stops a dead client sooner and a late
/// one more often (`docs/results/reliability.md` measures both).
pub const WATCHDOG_WINDOW: core::time::Duration = core::time::Duration::from_millis(16);

/// The watchdog window in control cycles at `control_hz`: the nearest whole number, at least 1
/// (what the servo program computes from `get_steptime()`).
pub fn watchdog_cycles(window: core::time::Duration, control_hz: f64) -> u32 {
    let c = (window.as_secs_f64() * control_hz).round();
    if c.is_finite() && c >= 1.0 {
        c.min(u32::MAX as f64) as u32
    } else {
        1
    }
}

/// Values of the command register.
pub mod command {
    /// Hold the arm where it is (no servo target is read).
    pub const HOLD: i32 = 0;
    /// Servo to the joint targets every cycle.
    pub const SERVO: i32 = 1;
    /// Stop the arm and end the program.
    pub const STOP: i32 = 2;
}

/// What the servo program is doing (`output_int_register_24`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[repr(i32)]
pub enum ProgramState {
    /// Waiting for a client (the command register reads hold).
    Idle = 0,
    /// Servoing to the targets.
    Servo = 1,
    /// Holding the arm still while the watchdog is kicked.
    Hold = 2,
    /// Stopped: the watchdog went stale.
    WatchdogStop = 3,
    /// Stopped: the client asked to stop.
    ClientStop = 4,
    /// Stopped: a target broke a safety limit (protective stop).
    ProtectiveStop = 5,
}

impl ProgramState {
    /// The state a register value names.
    pub fn from_i32(v: i32) -> Option<ProgramState> {
        Some(match v {
            0 => Self::Idle,
            1 => Self::Servo,
            2 => Self::Hold,
            3 => Self::WatchdogStop,
            4 => Self::ClientStop,
            5 => Self::ProtectiveStop,
            _ => return None,
        })
    }

    /// Whether the program has stopped the arm.
    pub fn stopped(self) -> bool {
        matches!(self, Self::WatchdogStop | Self::ClientStop | Self::ProtectiveStop)
    }
}

/// UR `robot_mode` values used here.
pub mod robot_mode {
    pub const IDLE: i32 = 5;
    pub const RUNNING: i32 = 7;
}

/// UR `safety_mode` values used here.
pub mod safety_mode {
    pub const NORMAL: i32 = 1;
    pub const PROTECTIVE_STOP: i32 = 3;
}

/// UR `runtime_state` values used here.
pub mod runtime_state {
    pub const STOPPED: u32 = 1;
    pub const PLAYING: u32 = 2;
}

/// The input variables of the istar client, in recipe order.
pub fn input_variables() -> Vec<String> {
    TARGET_Q.iter().copied().chain([GRIPPER_CMD, WATCHDOG, COMMAND]).map(String::from).collect()
}

/// The output variables the istar client reads, in recipe order.
pub fn output_variables() -> Vec<String> {
    ["timestamp", "actual_q", "target_q", "actual_TCP_pose", "robot_mode", "safety_mode", "runtime_state", PROGRAM_STATE, GRIPPER_WIDTH]
        .iter()
        .map(|s| String::from(*s))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::{watchdog_cycles, WATCHDOG_WINDOW};
    use core::time::Duration;

    #[test]
    fn the_watchdog_window_is_whole_cycles_at_the_controllers_rate_and_never_zero() {
        assert_eq!(watchdog_cycles(WATCHDOG_WINDOW, 125.0), 2);
        assert_eq!(watchdog_cycles(WATCHDOG_WINDOW, 500.0), 8);
        assert_eq!(watchdog_cycles(Duration::from_millis(50), 125.0), 6);
        assert_eq!(watchdog_cycles(Duration::from_micros(1), 500.0), 1);
        assert_eq!(watchdog_cycles(Duration::ZERO, 125.0), 1);
        assert_eq!(watchdog_cycles(Duration::from_millis(16), f64::NAN), 1);
    }
}
