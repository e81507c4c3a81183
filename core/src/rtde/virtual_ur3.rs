//! A virtual UR3: the tabletop simulator behind an RTDE server, running the istar servo
//! program's semantics (`ur3/istar_servo.script`): joint targets and the gripper command
//! in input registers, a watchdog counted in control cycles, a command register, the
//! program state and the gripper opening in output registers. Any RTDE client can connect
//! (several at once; an input register belongs to the first client that sets it up).
//!
//! Beside RTDE it serves a "camera" on a second loopback port: a line protocol that
//! answers `observation` with the current object tokens as one JSON line (a real robot's
//! cameras and detector stand there), `task` with the task and its prompt, and `status`
//! with the program's state.
//!
//! Time: the controller runs `control_hz` cycles per second of simulated time (125 for a
//! CB3, 500 for an e-Series), `time_scale` times faster than real time. With `lockstep`,
//! a cycle may also start as soon as a client has sent its inputs for the previous one
//! (never later than its deadline), so tests run as fast as client and simulator allow;
//! the watchdog counts cycles either way. The physics steps at 125 Hz: at 500 Hz the arm
//! follows the latest target every fourth cycle.
use crate::prelude::*;
use crate::robot::chunk::CONTROL_HZ;
use crate::robot::exec::tcp_pose;
use crate::robot::observation::Observation;
use crate::robot::safety::{JointCommand, SafetyLayer, SafetyLimits};
use crate::robot::tool::TOOL_LENGTH;
use crate::robot::ur3::Joints;
use crate::rtde::codec::{
    ClientMessage, DecodeError, FieldType, Framer, Level, Recipe, RecipeEntry, ServerMessage, TextMessage, Value, PROTOCOL_VERSION,
};
use crate::rtde::registers::{self, command, robot_mode, runtime_state, safety_mode, ProgramState};
use crate::sim::tasks::{Task, TaskSpec};
use crate::sim::world::World;
use std::collections::HashMap;
use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

/// The controller version the virtual UR3 reports: a CB3 (3.15) at 125 Hz, an e-Series (5.11) at 500 Hz.
fn controller_version(control_hz: f64) -> (u32, u32, u32, u32) {
    if control_hz > 125.0 {
        (5, 11, 0, 0)
    } else {
        (3, 15, 0, 0)
    }
}

/// How the virtual UR3 runs.
#[derive(Clone, Debug)]
pub struct VirtualConfig {
    /// RTDE address (port 30004 on a real controller; 0 picks a free port).
    pub rtde_addr: SocketAddr,
    /// Camera address.
    pub camera_addr: SocketAddr,
    /// Control cycles per second of simulated time: 125 (CB3) or 500 (e-Series).
    pub control_hz: f64,
    /// Simulated seconds per real second (1 = real time).
    pub time_scale: f64,
    /// Start a cycle as soon as a client has answered the previous one.
    pub lockstep: bool,
    /// Cycles without a watchdog change after which the program stops the arm.
    pub watchdog_cycles: u32,
    /// The scene on the table.
    pub task: TaskSpec,
}

impl VirtualConfig {
    /// Real time at 125 Hz on 127.0.0.1 (RTDE on 30004, the camera on 30014).
    pub fn new(task: TaskSpec) -> Self {
        Self {
            rtde_addr: SocketAddr::from(([127, 0, 0, 1], crate::rtde::codec::RTDE_PORT)),
            camera_addr: SocketAddr::from(([127, 0, 0, 1], 30014)),
            control_hz: CONTROL_HZ,
            time_scale: 1.0,
            lockstep: false,
            watchdog_cycles: registers::WATCHDOG_CYCLES,
            task,
        }
    }

    /// Both servers on free ports of 127.0.0.1 (for tests).
    pub fn ephemeral(task: TaskSpec) -> Self {
        let any = SocketAddr::from(([127, 0, 0, 1], 0));
        Self { rtde_addr: any, camera_addr: any, ..Self::new(task) }
    }
}

/// A snapshot of the virtual robot.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RobotStatus {
    /// Control cycles run.
    pub cycle: u64,
    /// Simulator ticks (125 Hz) run.
    pub tick: u64,
    pub program: ProgramState,
    /// Why the program stopped, if it did.
    pub stop_reason: Option<String>,
    /// The cycle at which it stopped.
    pub stop_cycle: Option<u64>,
    /// The last cycle at which the watchdog changed.
    pub last_kick_cycle: Option<u64>,
    pub joints: Joints,
    /// Joint targets executed (passed the safety check) since the start.
    pub targets_executed: u64,
    /// Cycles in which a servoing program got no new watchdog value.
    pub missed_cycles: u64,
    /// Packets refused as malformed or out of order.
    pub refused_packets: u64,
    /// Connected RTDE clients.
    pub clients: usize,
    /// Whether the task's success condition holds now.
    pub task_success: bool,
    /// Real seconds between the starts of successive cycles: median and largest.
    pub cycle_period_p50_s: f64,
    pub cycle_period_max_s: f64,
}

/// The running virtual UR3. Dropping it (or [`shutdown`](Self::shutdown)) stops it and
/// closes every connection.
pub struct VirtualUr3 {
    shared: Arc<Shared>,
    rtde_addr: SocketAddr,
    camera_addr: SocketAddr,
    threads: Vec<JoinHandle<()>>,
}

struct Registers {
    doubles: [f64; 48],
    ints: [i32; 48],
}

struct Program {
    state: ProgramState,
    reason: Option<String>,
    stop_cycle: Option<u64>,
    last_watchdog: i32,
    stale: u32,
    last_kick_cycle: Option<u64>,
    target: Joints,
    gripper: f32,
    safety: SafetyLayer,
    /// The cycle of the last accepted target.
    accepted_cycle: u64,
}

struct Sim {
    world: World,
    task: Task,
    spec: TaskSpec,
    prompt: String,
    regs: Registers,
    program: Program,
    cycle: u64,
    prev_q: Joints,
    targets_executed: u64,
    missed_cycles: u64,
    refused_packets: u64,
    /// Input variable → session that owns it.
    owners: HashMap<String, u64>,
    /// Bumped whenever a client's data package arrives (lockstep waits on it).
    input_seq: u64,
    periods: Vec<f64>,
}

struct Session {
    id: u64,
    writer: Mutex<TcpStream>,
    state: Mutex<SessionState>,
}

#[derive(Default)]
struct SessionState {
    negotiated: bool,
    running: bool,
    outputs: Option<(Recipe, u64)>,
    inputs: HashMap<u8, Recipe>,
    next_recipe: u8,
}

struct Shared {
    cfg: VirtualConfig,
    sim: Mutex<Sim>,
    input_arrived: Condvar,
    sessions: Mutex<Vec<Arc<Session>>>,
    stop: AtomicBool,
    next_session: AtomicU64,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Why the virtual UR3 could not start.
#[derive(Debug)]
pub enum StartError {
    Config(String),
    Task(String),
    Bind(String),
}

impl core::fmt::Display for StartError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Config(e) => write!(f, "bad configuration: {e}"),
            Self::Task(e) => write!(f, "cannot build the scene: {e}"),
            Self::Bind(e) => write!(f, "cannot listen: {e}"),
        }
    }
}

impl std::error::Error for StartError {}

impl VirtualUr3 {
    /// Builds the scene and starts the control loop, the RTDE server and the camera.
    pub fn start(cfg: VirtualConfig) -> Result<VirtualUr3, StartError> {
        if !(cfg.control_hz == 125.0 || cfg.control_hz == 500.0) {
            return Err(StartError::Config(format!("control rate {} Hz: use 125 (CB3) or 500 (e-Series)", cfg.control_hz)));
        }
        if !(cfg.time_scale.is_finite() && cfg.time_scale > 0.0 && cfg.time_scale <= 1000.0) {
            return Err(StartError::Config(format!("time scale {} is not in (0, 1000]", cfg.time_scale)));
        }
        if cfg.watchdog_cycles == 0 {
            return Err(StartError::Config("the watchdog needs at least 1 cycle".into()));
        }
        let task = Task::new(&cfg.task).map_err(|e| StartError::Task(e.to_string()))?;
        let world = task.build().map_err(|e| StartError::Task(e.to_string()))?;
        let prompt = task.prompt.text(&world);
        let q = world.arm().joints;
        let limits = SafetyLimits::ur3(TOOL_LENGTH, cfg.control_hz);
        let program = Program {
            state: ProgramState::Idle,
            reason: None,
            stop_cycle: None,
            last_watchdog: 0,
            stale: 0,
            last_kick_cycle: None,
            target: q,
            gripper: world.gripper().command,
            safety: SafetyLayer::new(world.arm().kin.clone(), limits, Some(q)),
            accepted_cycle: 0,
        };
        let rtde = TcpListener::bind(cfg.rtde_addr).map_err(|e| StartError::Bind(format!("{}: {e}", cfg.rtde_addr)))?;
        let camera = TcpListener::bind(cfg.camera_addr).map_err(|e| StartError::Bind(format!("{}: {e}", cfg.camera_addr)))?;
        let (rtde_addr, camera_addr) = (
            rtde.local_addr().map_err(|e| StartError::Bind(e.to_string()))?,
            camera.local_addr().map_err(|e| StartError::Bind(e.to_string()))?,
        );
        for l in [&rtde, &camera] {
            l.set_nonblocking(true).map_err(|e| StartError::Bind(e.to_string()))?;
        }
        let sim = Sim {
            world,
            task,
            spec: cfg.task.clone(),
            prompt,
            regs: Registers { doubles: [0.0; 48], ints: [0; 48] },
            program,
            cycle: 0,
            prev_q: q,
            targets_executed: 0,
            missed_cycles: 0,
            refused_packets: 0,
            owners: HashMap::new(),
            input_seq: 0,
            periods: Vec::new(),
        };
        let shared = Arc::new(Shared {
            cfg,
            sim: Mutex::new(sim),
            input_arrived: Condvar::new(),
            sessions: Mutex::new(Vec::new()),
            stop: AtomicBool::new(false),
            next_session: AtomicU64::new(1),
        });
        let mut threads = Vec::new();
        let s = shared.clone();
        threads.push(thread::spawn(move || control_loop(&s)));
        let s = shared.clone();
        threads.push(thread::spawn(move || accept_rtde(&s, rtde)));
        let s = shared.clone();
        threads.push(thread::spawn(move || accept_camera(&s, camera)));
        Ok(VirtualUr3 { shared, rtde_addr, camera_addr, threads })
    }

    /// Where RTDE listens.
    pub fn rtde_addr(&self) -> SocketAddr {
        self.rtde_addr
    }

    /// Where the camera listens.
    pub fn camera_addr(&self) -> SocketAddr {
        self.camera_addr
    }

    /// The robot now.
    pub fn status(&self) -> RobotStatus {
        status(&lock(&self.shared.sim))
    }

    /// The task's prompt.
    pub fn prompt(&self) -> String {
        lock(&self.shared.sim).prompt.clone()
    }

    /// Runs `f` on the simulated world (for tests and pictures).
    pub fn with_world<R>(&self, f: impl FnOnce(&World) -> R) -> R {
        f(&lock(&self.shared.sim).world)
    }

    /// Stops the control loop and closes every connection.
    pub fn shutdown(mut self) {
        self.stop_threads();
    }

    fn stop_threads(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.shared.input_arrived.notify_all();
        for s in lock(&self.shared.sessions).iter() {
            let _ = lock(&s.writer).shutdown(Shutdown::Both);
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for VirtualUr3 {
    fn drop(&mut self) {
        self.stop_threads();
    }
}

fn status(sim: &Sim) -> RobotStatus {
    let mut p = sim.periods.clone();
    p.sort_by(|a, b| a.total_cmp(b));
    RobotStatus {
        cycle: sim.cycle,
        tick: sim.world.tick(),
        program: sim.program.state,
        stop_reason: sim.program.reason.clone(),
        stop_cycle: sim.program.stop_cycle,
        last_kick_cycle: sim.program.last_kick_cycle,
        joints: sim.world.arm().joints,
        targets_executed: sim.targets_executed,
        missed_cycles: sim.missed_cycles,
        refused_packets: sim.refused_packets,
        clients: sim.owners.values().collect::<std::collections::HashSet<_>>().len(),
        task_success: sim.task.success(&sim.world),
        cycle_period_p50_s: p.get(p.len() / 2).copied().unwrap_or(0.0),
        cycle_period_max_s: p.last().copied().unwrap_or(0.0),
    }
}

// ---------------------------------------------------------------------------------------
// The control loop: one iteration per controller cycle.

fn control_loop(shared: &Shared) {
    let cfg = &shared.cfg;
    let period = Duration::from_secs_f64(1.0 / (cfg.control_hz * cfg.time_scale));
    let ticks_per_world_step = (cfg.control_hz / CONTROL_HZ).round().max(1.0) as u64;
    let mut deadline = Instant::now();
    let mut last_start: Option<Instant> = None;
    while !shared.stop.load(Ordering::SeqCst) {
        let start = Instant::now();
        let packets = {
            let mut sim = lock(&shared.sim);
            if let Some(l) = last_start {
                if sim.periods.len() < 1 << 20 {
                    sim.periods.push(start.duration_since(l).as_secs_f64());
                }
            }
            step_program(&mut sim, cfg.watchdog_cycles, cfg.control_hz);
            if sim.cycle.is_multiple_of(ticks_per_world_step) {
                let (target, gripper) = match sim.program.state {
                    ProgramState::Servo => (sim.program.target, sim.program.gripper),
                    _ => (sim.world.arm().joints, sim.program.gripper),
                };
                sim.prev_q = sim.world.arm().joints;
                sim.world.servo_tick(&target, gripper);
            }
            sim.cycle += 1;
            outputs_due(shared, &sim)
        };
        last_start = Some(start);
        let seq = lock(&shared.sim).input_seq;
        for (session, bytes) in packets {
            send_or_drop(shared, &session, &bytes);
        }
        // Wait for the next cycle: its deadline, or (lockstep) a client's inputs.
        deadline += period;
        let now = Instant::now();
        if now > deadline + period * 10 {
            deadline = now;
        }
        if cfg.lockstep {
            let mut sim = lock(&shared.sim);
            while sim.input_seq == seq && !shared.stop.load(Ordering::SeqCst) {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                sim = shared.input_arrived.wait_timeout(sim, left).unwrap_or_else(|e| e.into_inner()).0;
            }
            if sim.input_seq != seq {
                deadline = Instant::now().min(deadline);
            }
        } else {
            sleep_until(deadline);
        }
    }
}

fn sleep_until(t: Instant) {
    loop {
        let now = Instant::now();
        if now >= t {
            return;
        }
        let left = t - now;
        if left > Duration::from_micros(300) {
            thread::sleep(left - Duration::from_micros(200));
        } else {
            thread::yield_now();
        }
    }
}

/// The servo program's step for one cycle (what `istar_servo.script` does each `servoj`).
fn step_program(sim: &mut Sim, watchdog_cycles: u32, control_hz: f64) {
    let wd = sim.regs.ints[24];
    let cmd = sim.regs.ints[25];
    let cycle = sim.cycle;
    let p = &mut sim.program;
    let kicked = wd != p.last_watchdog;
    p.last_watchdog = wd;
    if kicked {
        p.last_kick_cycle = Some(cycle);
    }
    match p.state {
        ProgramState::Idle => {
            if cmd == command::SERVO && kicked {
                p.state = ProgramState::Servo;
                p.stale = 0;
                p.safety.reset(sim.world.arm().joints);
                p.target = sim.world.arm().joints;
                p.accepted_cycle = cycle;
            }
        }
        ProgramState::Servo | ProgramState::Hold => {
            p.stale = if kicked { 0 } else { p.stale + 1 };
            if !kicked {
                sim.missed_cycles += 1;
            }
            if p.stale >= watchdog_cycles {
                stop(sim, ProgramState::WatchdogStop, format!("watchdog: no change for {watchdog_cycles} control cycles"));
                return;
            }
            match cmd {
                command::STOP => stop(sim, ProgramState::ClientStop, "stopped by the client".into()),
                command::HOLD => {
                    p.state = ProgramState::Hold;
                    p.target = sim.world.arm().joints;
                }
                command::SERVO => {
                    p.state = ProgramState::Servo;
                    if !kicked {
                        return; // a stale cycle: servoj keeps the last target
                    }
                    let d = &sim.regs.doubles;
                    let q = [d[24], d[25], d[26], d[27], d[28], d[29]];
                    let c = JointCommand { q, gripper: d[30] };
                    let dt = (cycle - p.accepted_cycle).max(1) as f64 / control_hz;
                    match p.safety.check_after(&c, dt) {
                        Ok(()) => {
                            p.accepted_cycle = cycle;
                            p.target = q;
                            p.gripper = d[30] as f32;
                            sim.targets_executed += 1;
                        }
                        Err(v) => stop(sim, ProgramState::ProtectiveStop, format!("protective stop: {v}")),
                    }
                }
                other => stop(sim, ProgramState::ClientStop, format!("unknown command {other} in {}", registers::COMMAND)),
            }
        }
        ProgramState::WatchdogStop | ProgramState::ClientStop | ProgramState::ProtectiveStop => {
            // A client acknowledges the stop by writing HOLD: the program waits for it again.
            if cmd == command::HOLD && kicked {
                p.state = ProgramState::Idle;
                p.reason = None;
                p.stop_cycle = None;
            }
        }
    }
}

fn stop(sim: &mut Sim, state: ProgramState, reason: String) {
    let p = &mut sim.program;
    p.state = state;
    p.target = sim.world.arm().joints;
    p.stop_cycle = Some(sim.cycle);
    p.reason = Some(reason);
}

// ---------------------------------------------------------------------------------------
// Output variables.

/// The type of an output variable the controller knows, or `None`.
fn output_type(name: &str) -> Option<FieldType> {
    use FieldType::*;
    if let Some(n) = register_index(name, "output_int_register_").or_else(|| register_index(name, "input_int_register_")) {
        return (n < 48).then_some(Int32);
    }
    if let Some(n) = register_index(name, "output_double_register_").or_else(|| register_index(name, "input_double_register_")) {
        return (n < 48).then_some(Double);
    }
    if let Some(n) = register_index(name, "output_bit_register_").or_else(|| register_index(name, "input_bit_register_")) {
        return (64..128).contains(&n).then_some(Bool);
    }
    Some(match name {
        "timestamp"
        | "actual_execution_time"
        | "speed_scaling"
        | "target_speed_fraction"
        | "actual_momentum"
        | "actual_main_voltage"
        | "actual_robot_voltage"
        | "actual_robot_current"
        | "standard_analog_input0"
        | "standard_analog_input1"
        | "standard_analog_output0"
        | "standard_analog_output1"
        | "io_current"
        | "tool_analog_input0"
        | "tool_analog_input1"
        | "tool_output_current"
        | "tool_temperature"
        | "tcp_force_scalar"
        | "payload"
        | "joint_position_deviation_ratio"
        | "collision_detection_ratio" => Double,
        "target_q"
        | "target_qd"
        | "target_qdd"
        | "target_current"
        | "target_moment"
        | "actual_q"
        | "actual_qd"
        | "actual_current"
        | "joint_control_output"
        | "actual_TCP_pose"
        | "actual_TCP_speed"
        | "actual_TCP_force"
        | "target_TCP_pose"
        | "target_TCP_speed"
        | "joint_temperatures"
        | "actual_joint_voltage"
        | "ft_raw_wrench"
        | "actual_current_window"
        | "actual_current_as_torque" => Vector6d,
        "actual_tool_accelerometer" | "elbow_position" | "elbow_velocity" | "payload_cog" | "payload_inertia" => Vector3d,
        "actual_digital_input_bits" | "actual_digital_output_bits" => Uint64,
        "robot_mode" | "safety_mode" | "safety_status" | "tool_output_voltage" => Int32,
        "joint_mode" => Vector6Int32,
        "runtime_state"
        | "robot_status_bits"
        | "safety_status_bits"
        | "analog_io_types"
        | "tool_mode"
        | "tool_analog_input_types"
        | "output_bit_registers0_to_31"
        | "output_bit_registers32_to_63"
        | "input_bit_registers0_to_31"
        | "input_bit_registers32_to_63"
        | "script_control_line" => Uint32,
        "tool_output_mode" | "tool_digital_output0_mode" | "tool_digital_output1_mode" => Uint8,
        _ => return None,
    })
}

/// The type of an input variable the controller accepts, or `None`.
fn input_type(name: &str) -> Option<FieldType> {
    use FieldType::*;
    if let Some(n) = register_index(name, "input_int_register_") {
        return (n < 48).then_some(Int32);
    }
    if let Some(n) = register_index(name, "input_double_register_") {
        return (n < 48).then_some(Double);
    }
    if let Some(n) = register_index(name, "input_bit_register_") {
        return (64..128).contains(&n).then_some(Bool);
    }
    Some(match name {
        "speed_slider_mask" | "input_bit_registers0_to_31" | "input_bit_registers32_to_63" => Uint32,
        "speed_slider_fraction" | "standard_analog_output_0" | "standard_analog_output_1" => Double,
        "standard_digital_output_mask"
        | "standard_digital_output"
        | "configurable_digital_output_mask"
        | "configurable_digital_output"
        | "tool_digital_output_mask"
        | "tool_digital_output"
        | "standard_analog_output_mask"
        | "standard_analog_output_type" => Uint8,
        "external_force_torque" => Vector6d,
        _ => return None,
    })
}

fn register_index(name: &str, prefix: &str) -> Option<usize> {
    let digits = name.strip_prefix(prefix)?;
    if digits.is_empty() || digits.len() > 3 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

fn rotation_vector(rot: &nalgebra::UnitQuaternion<f64>) -> [f64; 3] {
    let v = rot.scaled_axis();
    [v.x, v.y, v.z]
}

fn output_value(sim: &Sim, name: &str, t: FieldType, control_hz: f64) -> Value {
    let w = &sim.world;
    let q = w.arm().joints;
    let dt = 1.0 / CONTROL_HZ;
    let six = |v: [f64; 6]| Value::Vector6d(v);
    let pose6 = |q: &Joints| {
        let p = tcp_pose(&w.arm().kin, TOOL_LENGTH, q);
        let r = rotation_vector(&p.rot);
        [p.pos.x, p.pos.y, p.pos.z, r[0], r[1], r[2]]
    };
    let stopped = sim.program.state.stopped();
    match name {
        "timestamp" => Value::Double(sim.cycle as f64 / control_hz),
        "actual_q" => six(q),
        "target_q" => six(sim.program.target),
        "actual_qd" | "target_qd" => six(core::array::from_fn(|j| (q[j] - sim.prev_q[j]) / dt)),
        "actual_TCP_pose" => six(pose6(&q)),
        "target_TCP_pose" => six(pose6(&sim.program.target)),
        "robot_mode" => Value::Int32(robot_mode::RUNNING),
        "safety_mode" | "safety_status" => {
            Value::Int32(if sim.program.state == ProgramState::ProtectiveStop { safety_mode::PROTECTIVE_STOP } else { safety_mode::NORMAL })
        }
        "runtime_state" => Value::Uint32(if stopped { runtime_state::STOPPED } else { runtime_state::PLAYING }),
        "speed_scaling" | "target_speed_fraction" => Value::Double(1.0),
        "joint_mode" => Value::Vector6Int32([253; 6]), // JOINT_RUNNING_MODE
        "robot_status_bits" => Value::Uint32(0b11),    // power on, program running
        "safety_status_bits" => Value::Uint32(if sim.program.state == ProgramState::ProtectiveStop { 0b101 } else { 0b1 }),
        registers::PROGRAM_STATE => Value::Int32(sim.program.state as i32),
        registers::GRIPPER_WIDTH => Value::Double(w.gripper().width as f64),
        _ => {
            if let Some(n) = register_index(name, "input_int_register_") {
                return Value::Int32(sim.regs.ints[n]);
            }
            if let Some(n) = register_index(name, "input_double_register_") {
                return Value::Double(sim.regs.doubles[n]);
            }
            Value::zero(t)
        }
    }
}

fn outputs_due(shared: &Shared, sim: &Sim) -> Vec<(Arc<Session>, Vec<u8>)> {
    let sessions = lock(&shared.sessions).clone();
    let mut out = Vec::new();
    for s in sessions {
        let st = lock(&s.state);
        let Some((recipe, every)) = st.outputs.as_ref().filter(|_| st.running) else { continue };
        if !(sim.cycle - 1).is_multiple_of(*every) {
            continue;
        }
        let values: Vec<Value> =
            recipe.names.iter().zip(&recipe.types).map(|(n, t)| output_value(sim, n, *t, shared.cfg.control_hz)).collect();
        if let Ok(Ok(bytes)) = recipe.pack(&values).map(|d| ServerMessage::Data(d).encode()) {
            drop(st);
            out.push((s, bytes));
        }
    }
    out
}

// ---------------------------------------------------------------------------------------
// RTDE connections.

fn accept_rtde(shared: &Arc<Shared>, listener: TcpListener) {
    let mut readers = Vec::new();
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                let _ = stream.set_nonblocking(false);
                let _ = stream.set_nodelay(true);
                let Ok(writer) = stream.try_clone() else { continue };
                let _ = writer.set_write_timeout(Some(Duration::from_millis(500)));
                let id = shared.next_session.fetch_add(1, Ordering::SeqCst);
                let session = Arc::new(Session {
                    id,
                    writer: Mutex::new(writer),
                    state: Mutex::new(SessionState { next_recipe: 1, ..Default::default() }),
                });
                lock(&shared.sessions).push(session.clone());
                let s = shared.clone();
                readers.push(thread::spawn(move || serve_session(&s, &session, stream)));
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => thread::sleep(Duration::from_millis(5)),
            Err(_) => thread::sleep(Duration::from_millis(5)),
        }
    }
    for r in readers {
        let _ = r.join();
    }
}

fn send_or_drop(shared: &Shared, session: &Arc<Session>, bytes: &[u8]) {
    let failed = lock(&session.writer).write_all(bytes).is_err();
    if failed {
        close_session(shared, session);
    }
}

fn close_session(shared: &Shared, session: &Arc<Session>) {
    let _ = lock(&session.writer).shutdown(Shutdown::Both);
    lock(&shared.sessions).retain(|s| s.id != session.id);
    lock(&shared.sim).owners.retain(|_, owner| *owner != session.id);
}

fn reply(shared: &Shared, session: &Arc<Session>, m: &ServerMessage) {
    if let Ok(bytes) = m.encode() {
        send_or_drop(shared, session, &bytes);
    }
}

fn text(shared: &Shared, session: &Arc<Session>, level: Level, message: &str) {
    reply(shared, session, &ServerMessage::Text(TextMessage::new(level, "istar virtual UR3", message)));
}

fn refuse(shared: &Shared, session: &Arc<Session>, message: &str) {
    lock(&shared.sim).refused_packets += 1;
    text(shared, session, Level::Error, message);
}

fn serve_session(shared: &Shared, session: &Arc<Session>, mut stream: TcpStream) {
    let mut framer = Framer::new();
    let mut buf = [0u8; 4096];
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    let mut last_state = None;
    while !shared.stop.load(Ordering::SeqCst) {
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => framer.push(&buf[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
            Err(_) => break,
        }
        loop {
            match framer.next_packet() {
                Ok(Some((k, payload))) => match ClientMessage::decode_payload(k, &payload) {
                    Ok(m) => handle(shared, session, m),
                    Err(e) => refuse(shared, session, &format!("refused packet '{}': {e}", printable(k))),
                },
                Ok(None) => break,
                Err(e) => {
                    refuse(shared, session, &format!("{e}; closing the connection"));
                    close_session(shared, session);
                    return;
                }
            }
        }
        // Tell this client when the program stops.
        let (state, reason) = {
            let sim = lock(&shared.sim);
            (sim.program.state, sim.program.reason.clone())
        };
        if last_state != Some(state) {
            if state.stopped() && last_state.is_some() {
                text(shared, session, Level::Error, reason.as_deref().unwrap_or("program stopped"));
            }
            last_state = Some(state);
        }
    }
    close_session(shared, session);
}

fn printable(k: u8) -> String {
    if k.is_ascii_graphic() {
        format!("{}", k as char)
    } else {
        format!("0x{k:02x}")
    }
}

fn handle(shared: &Shared, session: &Arc<Session>, m: ClientMessage) {
    let mut st = lock(&session.state);
    if !st.negotiated && !matches!(m, ClientMessage::RequestProtocolVersion(_) | ClientMessage::Text(_)) {
        drop(st);
        refuse(shared, session, "request protocol version 2 first");
        return;
    }
    match m {
        ClientMessage::RequestProtocolVersion(v) => {
            let accepted = v == PROTOCOL_VERSION && !st.running;
            st.negotiated |= accepted;
            drop(st);
            reply(shared, session, &ServerMessage::ProtocolVersion { accepted });
        }
        ClientMessage::GetControllerVersion => {
            drop(st);
            let (major, minor, bugfix, build) = controller_version(shared.cfg.control_hz);
            reply(shared, session, &ServerMessage::ControllerVersion { major, minor, bugfix, build });
        }
        ClientMessage::SetupOutputs { frequency, variables } => {
            let hz = shared.cfg.control_hz;
            let problem = if st.running {
                Some("pause before setting up outputs".to_string())
            } else if frequency > hz || frequency < 1.0 {
                Some(format!("output frequency {frequency} Hz is not within 1..{hz} Hz"))
            } else {
                None
            };
            let entries: Vec<RecipeEntry> =
                variables.iter().map(|n| output_type(n).map(RecipeEntry::Field).unwrap_or(RecipeEntry::NotFound)).collect();
            let types: Vec<FieldType> = entries
                .iter()
                .filter_map(|e| match e {
                    RecipeEntry::Field(t) => Some(*t),
                    _ => None,
                })
                .collect();
            let id = if problem.is_none() && types.len() == variables.len() {
                let id = st.next_recipe;
                st.next_recipe = st.next_recipe.wrapping_add(1).max(1);
                let every = (hz / frequency).round().max(1.0) as u64;
                st.outputs = Some((Recipe { id, names: variables.clone(), types }, every));
                id
            } else {
                0
            };
            drop(st);
            if let Some(p) = problem {
                refuse(shared, session, &p);
                reply(shared, session, &ServerMessage::OutputSetup { recipe_id: 0, entries: Vec::new() });
            } else {
                reply(shared, session, &ServerMessage::OutputSetup { recipe_id: id, entries });
            }
        }
        ClientMessage::SetupInputs { variables } => {
            if st.running {
                drop(st);
                refuse(shared, session, "pause before setting up inputs");
                reply(shared, session, &ServerMessage::InputSetup { recipe_id: 0, entries: Vec::new() });
                return;
            }
            drop(st);
            let owners = lock(&shared.sim).owners.clone();
            let entries: Vec<RecipeEntry> = variables
                .iter()
                .map(|n| match input_type(n) {
                    None => RecipeEntry::NotFound,
                    Some(_) if owners.get(n).is_some_and(|o| *o != session.id) => RecipeEntry::InUse,
                    Some(t) => RecipeEntry::Field(t),
                })
                .collect();
            let ok = entries.iter().all(|e| matches!(e, RecipeEntry::Field(_)));
            let id = if ok {
                let mut st = lock(&session.state);
                let id = st.next_recipe;
                st.next_recipe = st.next_recipe.wrapping_add(1).max(1);
                let types = entries
                    .iter()
                    .filter_map(|e| match e {
                        RecipeEntry::Field(t) => Some(*t),
                        _ => None,
                    })
                    .collect();
                st.inputs.insert(id, Recipe { id, names: variables.clone(), types });
                drop(st);
                let mut sim = lock(&shared.sim);
                for n in &variables {
                    sim.owners.insert(n.clone(), session.id);
                }
                id
            } else {
                0
            };
            reply(shared, session, &ServerMessage::InputSetup { recipe_id: id, entries });
        }
        ClientMessage::Start => {
            let ok = st.outputs.is_some() || !st.inputs.is_empty();
            drop(st);
            if !ok {
                refuse(shared, session, "set up an output or input recipe before start");
            }
            // The reply goes out before the first data package.
            reply(shared, session, &ServerMessage::Start { accepted: ok });
            lock(&session.state).running |= ok;
        }
        ClientMessage::Pause => {
            st.running = false;
            drop(st);
            reply(shared, session, &ServerMessage::Pause { accepted: true });
        }
        ClientMessage::Data(d) => {
            // Inputs apply from the moment their recipe is set up, started or not, as on UR's
            // controllers: ur_rtde's RTDEIOInterface writes registers without ever sending start.
            let recipe = st.inputs.get(&d.recipe_id).cloned();
            drop(st);
            let Some(recipe) = recipe else {
                refuse(shared, session, &DecodeError::UnknownRecipe(d.recipe_id).to_string());
                return;
            };
            match recipe.unpack(&d) {
                Ok(values) => {
                    let mut sim = lock(&shared.sim);
                    for (n, v) in recipe.names.iter().zip(values) {
                        if let Some(i) = register_index(n, "input_int_register_") {
                            sim.regs.ints[i] = v.as_i64().unwrap_or(0) as i32;
                        } else if let Some(i) = register_index(n, "input_double_register_") {
                            sim.regs.doubles[i] = v.as_f64().unwrap_or(f64::NAN);
                        }
                    }
                    sim.input_seq += 1;
                    drop(sim);
                    shared.input_arrived.notify_all();
                }
                Err(e) => refuse(shared, session, &format!("refused data package: {e}")),
            }
        }
        ClientMessage::Text(_) => {}
    }
}

// ---------------------------------------------------------------------------------------
// The camera.

fn accept_camera(shared: &Arc<Shared>, listener: TcpListener) {
    let mut readers = Vec::new();
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                let _ = stream.set_nonblocking(false);
                let s = shared.clone();
                readers.push(thread::spawn(move || serve_camera(&s, stream)));
            }
            Err(_) => thread::sleep(Duration::from_millis(5)),
        }
    }
    for r in readers {
        let _ = r.join();
    }
}

fn serve_camera(shared: &Shared, stream: TcpStream) {
    let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
    let Ok(mut writer) = stream.try_clone() else { return };
    let mut reader = BufReader::new(stream.take(1 << 20));
    let mut line = String::new();
    while !shared.stop.load(Ordering::SeqCst) {
        match reader.read_line(&mut line) {
            Ok(0) => return,
            Ok(_) if !line.ends_with('\n') => continue,
            Ok(_) => {}
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => continue,
            Err(_) => return,
        }
        if line.len() > 256 {
            let _ = writer.write_all(b"{\"error\":\"request line longer than 256 bytes\"}\n");
            return;
        }
        let answer = {
            let sim = lock(&shared.sim);
            match line.trim() {
                "observation" => serde_json::to_string(&Observation::of(&sim.world)).unwrap_or_default(),
                "task" => serde_json::json!({ "spec": sim.spec, "prompt": sim.prompt }).to_string(),
                "status" => serde_json::to_string(&status(&sim)).unwrap_or_default(),
                other => serde_json::json!({ "error": format!("unknown request '{}' (known: observation, task, status)", other.escape_default()) }).to_string(),
            }
        };
        line.clear();
        if writer.write_all(answer.as_bytes()).and_then(|_| writer.write_all(b"\n")).is_err() {
            return;
        }
    }
}
