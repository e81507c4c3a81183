//! A policy driving a UR3 over RTDE: the istar recipes, a control loop that runs at the
//! controller's rate (125 Hz on a CB3, 500 Hz on an e-Series) and kicks the watchdog
//! every cycle, and the policy queried synchronously: a whole chunk of 25 actions is
//! executed (125 joint targets, through [`ChunkExecutor`] and the [`SafetyLayer`]), then
//! the policy sees a new observation. While the policy computes, the loop holds the last
//! target and keeps the watchdog alive.
//!
//! Observations do not come over RTDE: joint angles and the gripper opening do, the
//! object tokens come from a [`Camera`] (the virtual UR3's camera port, or a detector the
//! user plugs in on a real robot).
//!
//! Every error ends the run with a clean stop: the loop sends the stop command (when the
//! connection is still there), pauses the stream and closes it, and the report says why.
use crate::prelude::*;
use crate::robot::chunk::{ActionChunk, CONTROL_HZ};
use crate::robot::exec::{upsample, ChunkExecutor};
use crate::robot::observation::Observation;
use crate::robot::policy::{Decision, Policy, PolicyError, Scene};
use crate::robot::safety::{JointCommand, SafetyLayer, SafetyLimits, Violation};
use crate::robot::tool::{GRIPPER_MAX_WIDTH, TOOL_LENGTH};
use crate::robot::ur3::{Joints, Ur3};
use crate::rtde::client::{ClientError, ControllerVersion, RtdeClient};
use crate::rtde::codec::{Recipe, Value};
use crate::rtde::registers::{self, command, ProgramState};
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread;
use std::time::{Duration, Instant};

/// Replays recorded chunks in order, then reports done (whatever the prompt and the scene).
pub struct ReplayPolicy {
    chunks: VecDeque<ActionChunk>,
}

impl ReplayPolicy {
    pub fn new(chunks: Vec<ActionChunk>) -> Self {
        Self { chunks: chunks.into() }
    }
}

impl<S: Scene + ?Sized> Policy<S> for ReplayPolicy {
    fn reset(&mut self, _prompt: &str, _first: &Observation, _scene: &S) -> Result<(), PolicyError> {
        Ok(())
    }
    fn act(&mut self, _obs: &Observation, _scene: &S) -> Result<Option<Decision<S::Label>>, PolicyError> {
        Ok(self.chunks.pop_front().map(Decision::unlabelled))
    }
}

/// Where object tokens come from.
pub trait Camera {
    /// The current object tokens (overhead and wrist); joints and gripper are filled in from RTDE.
    fn observe(&mut self) -> Result<Observation, String>;
    /// Whether the task holds, where the camera can tell (the virtual UR3's can; a real one cannot).
    fn task_success(&mut self) -> Option<bool> {
        None
    }
}

/// The virtual UR3's camera port (one JSON line per request), or any detector serving the
/// same line protocol: `observation\n` → an [`Observation`] as JSON on one line.
pub struct TcpCamera {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
}

impl TcpCamera {
    pub fn connect(addr: impl ToSocketAddrs, timeout: Duration) -> Result<Self, String> {
        let addr: SocketAddr =
            addr.to_socket_addrs().map_err(|e| format!("camera address: {e}"))?.next().ok_or("camera address resolves to nothing")?;
        let s = TcpStream::connect_timeout(&addr, timeout).map_err(|e| format!("camera {addr}: {e}"))?;
        s.set_read_timeout(Some(timeout)).map_err(|e| e.to_string())?;
        s.set_nodelay(true).map_err(|e| e.to_string())?;
        let writer = s.try_clone().map_err(|e| e.to_string())?;
        Ok(Self { reader: BufReader::new(s), writer })
    }

    /// Sends one request line and returns the answer line.
    pub fn request(&mut self, what: &str) -> Result<String, String> {
        self.writer.write_all(format!("{what}\n").as_bytes()).map_err(|e| format!("camera: {e}"))?;
        let mut line = String::new();
        let mut limited = (&mut self.reader).take(8 << 20);
        match limited.read_line(&mut line) {
            Ok(0) => Err("camera closed the connection".into()),
            Ok(_) => Ok(line),
            Err(e) => Err(format!("camera: {e}")),
        }
    }

    /// The task the virtual UR3 serves: its prompt text.
    pub fn prompt(&mut self) -> Result<String, String> {
        let v: serde_json::Value = serde_json::from_str(&self.request("task")?).map_err(|e| format!("camera task: {e}"))?;
        v["prompt"].as_str().map(String::from).ok_or_else(|| format!("camera task answer has no prompt: {v}"))
    }

    /// Whether the virtual UR3's task holds (a simulator-only question).
    pub fn status_success(&mut self) -> Result<bool, String> {
        let v: serde_json::Value = serde_json::from_str(&self.request("status")?).map_err(|e| format!("camera status: {e}"))?;
        v["task_success"].as_bool().ok_or_else(|| format!("camera status answer has no task_success: {v}"))
    }
}

use std::io::Read as _;

impl Camera for TcpCamera {
    fn observe(&mut self) -> Result<Observation, String> {
        let line = self.request("observation")?;
        serde_json::from_str(&line).map_err(|e| format!("camera sent an observation that does not parse: {e}"))
    }
    fn task_success(&mut self) -> Option<bool> {
        self.status_success().ok()
    }
}

/// How a run is set up.
#[derive(Clone, Debug)]
pub struct SessionConfig {
    /// How long connecting, each reply and each state packet may take.
    pub timeout: Duration,
    /// Policy queries at most.
    pub max_chunks: usize,
    /// Control cycles to hold still after the last chunk.
    pub settle_cycles: u64,
    /// Distance from the flange to the tool centre point, metres.
    pub tool_length: f64,
    /// The arm.
    pub kin: Ur3,
    /// Limits beyond the UR3 defaults (`None`: [`SafetyLimits::ur3`] at the controller's rate).
    pub limits: Option<SafetyLimits>,
    /// Stop early when the camera's `status` says the task holds (virtual UR3 only).
    pub stop_on_success: bool,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            timeout: Duration::from_secs(2),
            max_chunks: 45,
            settle_cycles: 100,
            tool_length: TOOL_LENGTH,
            kin: Ur3::new(),
            limits: None,
            stop_on_success: false,
        }
    }
}

/// Why a run ended before the policy was done.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub enum StopReason {
    /// The safety layer refused a target: a protective stop; nothing was sent.
    Safety(Violation),
    /// The servo program on the controller stopped (watchdog, protective stop, ...).
    Controller(String),
    /// The connection broke or timed out.
    Connection(String),
    /// The policy failed.
    Policy(String),
    /// The camera failed.
    Camera(String),
}

impl core::fmt::Display for StopReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Safety(v) => write!(f, "protective stop: {v}"),
            Self::Controller(m) => write!(f, "the controller stopped the program: {m}"),
            Self::Connection(m) => write!(f, "{m}"),
            Self::Policy(m) => write!(f, "policy: {m}"),
            Self::Camera(m) => write!(f, "camera: {m}"),
        }
    }
}

/// What a run did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunReport {
    pub controller: Option<ControllerVersion>,
    /// The control loop's rate, Hz.
    pub control_hz: f64,
    /// Chunks executed.
    pub chunks: usize,
    /// Control cycles the loop ran.
    pub cycles: u64,
    /// `None` when the run ended normally (policy done, `max_chunks`, or success).
    pub stop: Option<StopReason>,
    /// Setpoints without a same-branch IK solution (held).
    pub ik_failures: u32,
    /// Seconds between successive state packets (the loop's cycle time).
    pub cycle_times_s: Vec<f64>,
    /// Seconds from a state packet to the inputs sent for it (the loop's own work).
    pub loop_work_s: Vec<f64>,
    /// Seconds of each policy query (camera, observation, policy, IK of the chunk).
    pub policy_latency_s: Vec<f64>,
    /// Cycles spent holding while the policy computed.
    pub hold_cycles: u64,
    /// States the loop did not answer because a newer one had already arrived (it fell behind).
    pub stale_states: u64,
    /// Text messages the controller sent.
    pub messages: Vec<String>,
}

/// The state read each cycle.
#[derive(Clone, Copy, Debug)]
struct RobotState {
    timestamp: f64,
    q: Joints,
    program: Option<ProgramState>,
    gripper_width: f64,
}

fn read_state(recipe: &Recipe, v: &[Value]) -> RobotState {
    let get = |n: &str| recipe.index(n).and_then(|i| v.get(i));
    RobotState {
        timestamp: get("timestamp").and_then(Value::as_f64).unwrap_or(0.0),
        q: get("actual_q").and_then(Value::as_vector6d).unwrap_or([f64::NAN; 6]),
        program: get(registers::PROGRAM_STATE).and_then(Value::as_i64).and_then(|p| ProgramState::from_i32(p as i32)),
        gripper_width: get(registers::GRIPPER_WIDTH).and_then(Value::as_f64).unwrap_or(f64::NAN),
    }
}

#[derive(Default)]
struct Loop {
    queue: VecDeque<JointCommand>,
    state: Option<RobotState>,
    /// The queue ran empty and the state after its last target has arrived.
    idle: bool,
    done: bool,
    stop: Option<StopReason>,
    servoing: bool,
    cycles: u64,
    hold_cycles: u64,
    /// States that had been overtaken by a newer one when the loop read them (not answered).
    stale_states: u64,
    cycle_times: Vec<f64>,
    work: Vec<f64>,
}

struct Shared {
    lp: Mutex<Loop>,
    cv: Condvar,
}

fn lock(m: &Mutex<Loop>) -> MutexGuard<'_, Loop> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Connects to the controller, starts `policy` from `prompt` on the first observation, runs it
/// until it is done (or `max_chunks`), and stops cleanly. A policy that cannot start or answer
/// stops the run ([`StopReason::Policy`]) before anything of its is sent.
pub fn run(
    rtde: impl ToSocketAddrs,
    camera: &mut dyn Camera,
    policy: &mut dyn Policy,
    prompt: &str,
    cfg: &SessionConfig,
) -> Result<RunReport, ClientError> {
    let mut client = RtdeClient::connect(rtde, cfg.timeout)?;
    let version = client.controller_version();
    let control_hz = if version.is_some_and(|v| v.major >= 5) { 500.0 } else { CONTROL_HZ };
    let outputs = client.setup_outputs(control_hz, &registers::output_variables())?;
    client.setup_inputs(&registers::input_variables())?;
    client.start()?;
    let first = read_state(&outputs, &client.receive_outputs(cfg.timeout)?);
    if !first.q.iter().all(|v| v.is_finite()) {
        return Err(ClientError::Refused { what: "actual_q".into(), message: "not finite".into() });
    }
    let limits = cfg.limits.unwrap_or_else(|| SafetyLimits::ur3(cfg.tool_length, control_hz));
    let safety = SafetyLayer::new(cfg.kin.clone(), limits, Some(first.q));
    let gripper0 = (1.0 - first.gripper_width / GRIPPER_MAX_WIDTH as f64).clamp(0.0, 1.0);
    let mut exec = ChunkExecutor::new(cfg.kin.clone(), cfg.tool_length, first.q, gripper0 as f32);
    let shared = Arc::new(Shared { lp: Mutex::new(Loop { idle: true, ..Default::default() }), cv: Condvar::new() });
    let hold = JointCommand { q: first.q, gripper: gripper0 };
    let timeout = cfg.timeout;
    let s2 = shared.clone();
    let looper = thread::spawn(move || control_loop(client, outputs, safety, hold, timeout, &s2));

    let mut report = RunReport {
        controller: version,
        control_hz,
        chunks: 0,
        cycles: 0,
        stop: None,
        ik_failures: 0,
        cycle_times_s: Vec::new(),
        loop_work_s: Vec::new(),
        policy_latency_s: Vec::new(),
        hold_cycles: 0,
        stale_states: 0,
        messages: Vec::new(),
    };
    let per_target = (control_hz / CONTROL_HZ).round() as usize;
    let mut last_cmd = hold;
    // Wait until the program servos, then run the chunks.
    let stop = 'run: {
        if let Err(s) = wait(&shared, cfg.timeout * 2, |l| l.servoing) {
            let program = lock(&shared.lp).state.and_then(|s| s.program);
            break 'run Some(match s {
                StopReason::Connection(_) => StopReason::Controller(format!(
                    "the istar servo program did not start servoing (program state {program:?}); is ur3/istar_servo.script running?"
                )),
                other => other,
            });
        }
        for i in 0..cfg.max_chunks {
            let state = match wait(&shared, Duration::from_secs(3600), |l| l.idle) {
                Ok(s) => s,
                Err(s) => break 'run Some(s),
            };
            let t0 = Instant::now();
            let mut obs = match camera.observe() {
                Ok(o) => o,
                Err(e) => break 'run Some(StopReason::Camera(e)),
            };
            obs.joints = state.q.map(|v| v as f32);
            obs.gripper_width = state.gripper_width as f32;
            obs.tick = (state.timestamp * CONTROL_HZ).round() as u64;
            if i == 0 {
                if let Err(e) = policy.reset(prompt, &obs, &()) {
                    break 'run Some(StopReason::Policy(format!("prompt \"{prompt}\": {e}")));
                }
            }
            let chunk = match policy.act(&obs, &()) {
                Ok(Some(d)) => d.chunk,
                Ok(None) => break,
                Err(e) => break 'run Some(StopReason::Policy(e.0)),
            };
            let targets = exec.plan_chunk(&chunk);
            let mut queued = Vec::with_capacity(targets.len() * per_target);
            for t in targets {
                queued.extend(upsample(&last_cmd, &t, per_target));
                last_cmd = t;
            }
            report.policy_latency_s.push(t0.elapsed().as_secs_f64());
            {
                let mut l = lock(&shared.lp);
                l.queue.extend(queued);
                l.idle = false;
            }
            shared.cv.notify_all();
            report.chunks += 1;
            if cfg.stop_on_success {
                if let Err(s) = wait(&shared, Duration::from_secs(3600), |l| l.idle) {
                    break 'run Some(s);
                }
                if camera.task_success() == Some(true) {
                    break;
                }
            }
        }
        if let Err(s) = wait(&shared, Duration::from_secs(3600), |l| l.idle) {
            break 'run Some(s);
        }
        // Hold still while the scene settles.
        let until = lock(&shared.lp).cycles + cfg.settle_cycles * per_target as u64;
        if let Err(s) = wait(&shared, Duration::from_secs(3600), |l| l.cycles >= until) {
            break 'run Some(s);
        }
        None
    };
    {
        let mut l = lock(&shared.lp);
        l.done = true;
        if l.stop.is_none() {
            l.stop = stop.clone();
        }
    }
    shared.cv.notify_all();
    let messages = looper.join().unwrap_or_default();
    let l = lock(&shared.lp);
    report.stop = l.stop.clone();
    report.cycles = l.cycles;
    report.hold_cycles = l.hold_cycles;
    report.stale_states = l.stale_states;
    report.cycle_times_s = l.cycle_times.clone();
    report.loop_work_s = l.work.clone();
    report.ik_failures = exec.ik_failures;
    report.messages = messages;
    Ok(report)
}

/// Waits until `ready` holds for the loop (returning its latest state) or the loop stops.
fn wait(shared: &Shared, timeout: Duration, ready: impl Fn(&Loop) -> bool) -> Result<RobotState, StopReason> {
    let deadline = Instant::now() + timeout;
    let mut l = lock(&shared.lp);
    loop {
        if let Some(s) = &l.stop {
            return Err(s.clone());
        }
        if ready(&l) {
            if let Some(s) = l.state {
                return Ok(s);
            }
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(StopReason::Connection("timed out waiting for the control loop".into()));
        }
        l = shared.cv.wait_timeout(l, left).unwrap_or_else(|e| e.into_inner()).0;
    }
}

/// The control loop: one state in, one set of inputs out, every cycle.
fn control_loop(
    mut client: RtdeClient,
    outputs: Recipe,
    mut safety: SafetyLayer,
    mut current: JointCommand,
    timeout: Duration,
    shared: &Shared,
) -> Vec<String> {
    let mut watchdog: i32 = 0;
    let mut last_rx: Option<Instant> = None;
    let mut started_servo = false;
    let mut sent_last_of_queue = false;
    let inputs = |q: &JointCommand, wd: i32, cmd: i32| -> Vec<Value> {
        let mut v: Vec<Value> = q.q.iter().map(|x| Value::Double(*x)).collect();
        v.push(Value::Double(q.gripper));
        v.push(Value::Int32(wd));
        v.push(Value::Int32(cmd));
        v
    };
    let stop_reason = loop {
        let values = match client.receive_latest_outputs(timeout) {
            Ok((v, skipped)) => {
                lock(&shared.lp).stale_states += skipped as u64;
                v
            }
            Err(e) => break Some(StopReason::Connection(e.to_string())),
        };
        let rx = Instant::now();
        let state = read_state(&outputs, &values);
        let mut l = lock(&shared.lp);
        if let Some(t) = last_rx {
            l.cycle_times.push(rx.duration_since(t).as_secs_f64());
        }
        last_rx = Some(rx);
        l.cycles += 1;
        l.state = Some(state);
        if l.done {
            drop(l);
            break None;
        }
        if let Some(stop) = l.stop.clone() {
            drop(l);
            break Some(stop);
        }
        match state.program {
            Some(ProgramState::Servo) => l.servoing = true,
            Some(p) if p.stopped() && started_servo && l.servoing => {
                let why = client.messages.last().map(|m| m.message.clone()).unwrap_or_else(|| format!("{p:?}"));
                drop(l);
                break Some(StopReason::Controller(why));
            }
            _ => {}
        }
        // The state after the queue's last target: the chunk is executed.
        if sent_last_of_queue && l.queue.is_empty() {
            l.idle = true;
            sent_last_of_queue = false;
        }
        let cmd = if !started_servo {
            // First cycle: hold (acknowledges an earlier stop); then servo from where the arm is.
            started_servo = true;
            command::HOLD
        } else {
            command::SERVO
        };
        match l.queue.pop_front() {
            Some(t) if cmd == command::SERVO => {
                if let Err(v) = safety.check(&t) {
                    l.stop = Some(StopReason::Safety(v.clone()));
                    drop(l);
                    break Some(StopReason::Safety(v));
                }
                current = t;
                sent_last_of_queue = l.queue.is_empty();
            }
            Some(t) => l.queue.push_front(t),
            None => {
                if l.idle && l.servoing {
                    l.hold_cycles += 1;
                }
            }
        }
        let idle_now = l.idle;
        drop(l);
        if idle_now {
            shared.cv.notify_all();
        }
        watchdog = watchdog.wrapping_add(1);
        if let Err(e) = client.send_inputs(&inputs(&current, watchdog, cmd)) {
            break Some(StopReason::Connection(e.to_string()));
        }
        lock(&shared.lp).work.push(rx.elapsed().as_secs_f64());
        shared.cv.notify_all();
    };
    // Clean stop: hold at the last accepted target and stop the program, then pause and close.
    let final_cmd = if stop_reason.is_some() { command::STOP } else { command::HOLD };
    watchdog = watchdog.wrapping_add(1);
    let _ = client.send_inputs(&inputs(&current, watchdog, final_cmd));
    if !matches!(stop_reason, Some(StopReason::Connection(_))) {
        let _ = client.pause();
    }
    let messages = client.messages.iter().map(|m| m.message.clone()).collect();
    client.close();
    {
        let mut l = lock(&shared.lp);
        if l.stop.is_none() {
            l.stop = stop_reason;
        }
        l.done = true;
    }
    shared.cv.notify_all();
    messages
}
