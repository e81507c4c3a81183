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
//!
//! Files: this one starts and stops the server and holds the state its threads share;
//! `program.rs` is the servo program and the control loop, `variables.rs` the RTDE variables
//! and their values, `session.rs` one client's connection, `camera.rs` the camera port.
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

mod camera;
mod program;
mod session;
mod variables;

use camera::accept_camera;
use program::{control_loop, Program, Registers};
use session::{accept_rtde, send_or_drop, Session};
use variables::{input_type, output_type, outputs_due, register_index};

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
    /// How long the watchdog may stay unchanged before the program stops the arm (rounded to
    /// whole control cycles, at least one: [`registers::watchdog_cycles`]).
    pub watchdog: Duration,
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
            watchdog: registers::WATCHDOG_WINDOW,
            task,
        }
    }

    /// The watchdog window in whole control cycles at this rate.
    pub fn watchdog_cycles(&self) -> u32 {
        registers::watchdog_cycles(self.watchdog, self.control_hz)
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
    /// The last cycle in which a joint moved (more than 0.1 µrad in a physics step).
    pub last_motion_cycle: Option<u64>,
    /// The watchdog window, in control cycles.
    pub watchdog_cycles: u32,
    pub joints: Joints,
    /// Joint targets executed (passed the safety check) since the start.
    pub targets_executed: u64,
    /// Cycles in which a servoing program got no new watchdog value.
    pub missed_cycles: u64,
    /// Cycles without a new watchdog value that the controller ran late, right after the one
    /// before (it shares the machine with its clients): not counted against the watchdog.
    pub late_cycles: u64,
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
    late_cycles: u64,
    refused_packets: u64,
    /// Input variable → session that owns it.
    owners: HashMap<String, u64>,
    /// Bumped whenever a client's data package arrives (lockstep waits on it).
    input_seq: u64,
    /// The last cycle in which a joint moved more than [`program::STILL_RAD`].
    last_motion_cycle: Option<u64>,
    periods: Vec<f64>,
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
        let (rtde_addr, camera_addr) = (cfg.rtde_addr, cfg.camera_addr);
        let shared = shared_for(cfg)?;
        let rtde = TcpListener::bind(rtde_addr).map_err(|e| StartError::Bind(format!("{rtde_addr}: {e}")))?;
        let camera = TcpListener::bind(camera_addr).map_err(|e| StartError::Bind(format!("{camera_addr}: {e}")))?;
        let (rtde_addr, camera_addr) = (
            rtde.local_addr().map_err(|e| StartError::Bind(e.to_string()))?,
            camera.local_addr().map_err(|e| StartError::Bind(e.to_string()))?,
        );
        for l in [&rtde, &camera] {
            l.set_nonblocking(true).map_err(|e| StartError::Bind(e.to_string()))?;
        }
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
        status(&self.shared.cfg, &lock(&self.shared.sim))
    }

    /// The task's prompt.
    pub fn prompt(&self) -> String {
        lock(&self.shared.sim).prompt.clone()
    }

    /// Runs `f` on the simulated world (for tests and pictures).
    pub fn with_world<R>(&self, f: impl FnOnce(&World) -> R) -> R {
        f(&lock(&self.shared.sim).world)
    }

    /// Closes every RTDE client's connection from the server's side, as a cut network would
    /// (the control loop and the camera go on): the fault tests' network cut.
    pub fn disconnect_clients(&self) {
        let sessions = lock(&self.shared.sessions).clone();
        for s in &sessions {
            session::close_session(&self.shared, s);
        }
    }

    /// Stops the control loop and closes every connection.
    pub fn shutdown(mut self) {
        self.stop_threads();
    }

    fn stop_threads(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.shared.input_arrived.notify_all();
        for s in lock(&self.shared.sessions).iter() {
            lock(&s.writer).shutdown();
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

/// Control cycles per physics step: the world steps at 125 Hz, so at 500 Hz every 4th cycle.
pub fn cycles_per_physics_step(control_hz: f64) -> u64 {
    (control_hz / CONTROL_HZ).round().max(1.0) as u64
}

/// The state every thread of a virtual UR3 shares, for `cfg`, after checking it.
fn shared_for(cfg: VirtualConfig) -> Result<Arc<Shared>, StartError> {
    if !(cfg.control_hz == 125.0 || cfg.control_hz == 500.0) {
        return Err(StartError::Config(format!("control rate {} Hz: use 125 (CB3) or 500 (e-Series)", cfg.control_hz)));
    }
    if !(cfg.time_scale.is_finite() && cfg.time_scale > 0.0 && cfg.time_scale <= 1000.0) {
        return Err(StartError::Config(format!("time scale {} is not in (0, 1000]", cfg.time_scale)));
    }
    if cfg.watchdog.is_zero() || cfg.watchdog > Duration::from_secs(1) {
        return Err(StartError::Config(format!("watchdog window {:?} is not within (0, 1 s]", cfg.watchdog)));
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
        late_cycles: 0,
        refused_packets: 0,
        owners: HashMap::new(),
        input_seq: 0,
        last_motion_cycle: None,
        periods: Vec::new(),
    };
    Ok(Arc::new(Shared {
        cfg,
        sim: Mutex::new(sim),
        input_arrived: Condvar::new(),
        sessions: Mutex::new(Vec::new()),
        stop: AtomicBool::new(false),
        next_session: AtomicU64::new(1),
    }))
}

/// The virtual UR3's request handling in this process, without sockets or threads: one
/// connection's bytes in, what the server answers out, with a controller cycle after every
/// piece that arrives. The fuzz target for the server (`fuzz/`) and the tests drive it; a
/// real client talks to [`VirtualUr3`].
pub struct InProcess {
    shared: Arc<Shared>,
    ticks_per_world_step: u64,
}

impl InProcess {
    /// Builds the scene; nothing listens and no control loop runs (see [`InProcess::connection`]).
    pub fn new(cfg: VirtualConfig) -> Result<InProcess, StartError> {
        let ticks_per_world_step = cycles_per_physics_step(cfg.control_hz);
        Ok(InProcess { shared: shared_for(cfg)?, ticks_per_world_step })
    }

    /// The same without the physics: the servo program, the registers and the outputs run,
    /// the arm never moves. The fuzz target takes it (a physics step costs a thousand
    /// times what a packet does, and is not what it fuzzes).
    pub fn without_physics(mut self) -> InProcess {
        self.ticks_per_world_step = 0;
        self
    }

    /// One RTDE connection that sends `bytes` in pieces of `piece` bytes (at least 1), one
    /// controller cycle after each, and then closes: everything the server sent it.
    pub fn connection(&self, bytes: &[u8], piece: usize) -> Vec<u8> {
        let session = session::Session::new(&self.shared, session::Outlet::Memory(Vec::new()));
        lock(&self.shared.sessions).push(session.clone());
        let (mut framer, mut last_state) = (Framer::new(), None);
        for p in bytes.chunks(piece.max(1)) {
            if session::take_bytes(&self.shared, &session, &mut framer, p, &mut last_state).is_err() {
                break;
            }
            program::run_cycle(&self.shared, self.ticks_per_world_step, true);
        }
        session::close_session(&self.shared, &session);
        let written = core::mem::replace(&mut *lock(&session.writer), session::Outlet::Memory(Vec::new()));
        match written {
            session::Outlet::Memory(v) => v,
            session::Outlet::Tcp(_) => Vec::new(),
        }
    }

    /// The camera port's answer to one request line.
    pub fn camera(&self, line: &str) -> String {
        camera::answer(&self.shared, line)
    }

    /// The robot now.
    pub fn status(&self) -> RobotStatus {
        status(&self.shared.cfg, &lock(&self.shared.sim))
    }
}

fn status(cfg: &VirtualConfig, sim: &Sim) -> RobotStatus {
    let mut p = sim.periods.clone();
    p.sort_by(|a, b| a.total_cmp(b));
    RobotStatus {
        cycle: sim.cycle,
        tick: sim.world.tick(),
        program: sim.program.state,
        stop_reason: sim.program.reason.clone(),
        stop_cycle: sim.program.stop_cycle,
        last_kick_cycle: sim.program.last_kick_cycle,
        last_motion_cycle: sim.last_motion_cycle,
        watchdog_cycles: cfg.watchdog_cycles(),
        joints: sim.world.arm().joints,
        targets_executed: sim.targets_executed,
        missed_cycles: sim.missed_cycles,
        late_cycles: sim.late_cycles,
        refused_packets: sim.refused_packets,
        clients: sim.owners.values().collect::<std::collections::HashSet<_>>().len(),
        task_success: sim.task.success(&sim.world),
        cycle_period_p50_s: p.get(p.len() / 2).copied().unwrap_or(0.0),
        cycle_period_max_s: p.last().copied().unwrap_or(0.0),
    }
}

// ---------------------------------------------------------------------------------------
// The control loop: one iteration per controller cycle.
