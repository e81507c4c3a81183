//! `istar ur3 ...`: serve a virtual UR3, run a policy on an RTDE host, time the control loop.
use super::TaskArgs;
use burn::tensor::Device;
use clap::{Args, Subcommand};
use istar_core::agent::ModelPolicy;
use istar_core::robot::chunk::ActionChunk;
use istar_core::robot::policy::Policy;
use istar_core::rtde::session::{self, ReplayPolicy, RunReport, SessionConfig, TcpCamera};
use istar_core::rtde::virtual_ur3::{VirtualConfig, VirtualUr3};
use istar_core::sim::episode::{run_episode, EpisodeConfig, ExpertPolicy};
use istar_core::sim::tasks::{TaskSpec, Variant};
use serde_json::json;
use std::net::{IpAddr, SocketAddr};
use std::time::{Duration, Instant};

#[derive(Subcommand)]
pub enum Ur3Command {
    /// A virtual UR3: the tabletop simulator behind RTDE (and a camera port), until stopped.
    Serve(ServeArgs),
    /// Drive a UR3 (real or virtual) over RTDE with a policy.
    Run(RunArgs),
    /// Control-loop cycle times at 125 Hz and 500 Hz and the policy's latency in the loop.
    Bench(BenchArgs),
    /// The shipped policy on the virtual UR3, episode after episode for N minutes: episodes,
    /// successes, stops by cause, memory.
    Soak(super::ur3_faults::SoakArgs),
    /// Faults against the virtual UR3: the client killed mid-chunk, the network cut, a stalled
    /// policy query, a load generator; how the arm holds and how often the watchdog trips.
    Faults(super::ur3_faults::FaultsArgs),
}

#[derive(Args)]
pub struct ServeArgs {
    #[command(flatten)]
    task: TaskArgs,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Address to listen on (loopback unless you ask otherwise).
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    /// RTDE port.
    #[arg(long, default_value_t = 30004)]
    port: u16,
    /// Camera port (object tokens as JSON lines).
    #[arg(long, default_value_t = 30014)]
    camera_port: u16,
    /// Controller rate: 125 (CB3) or 500 (e-Series).
    #[arg(long, default_value_t = 125.0)]
    hz: f64,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
    /// Start a cycle as soon as a client has answered the previous one (faster than real time).
    #[arg(long)]
    lockstep: bool,
    /// Milliseconds without a watchdog change before the arm stops (rounded to whole control
    /// cycles: 16 ms is 2 cycles at 125 Hz, 8 at 500 Hz).
    #[arg(long, default_value_t = 16.0)]
    watchdog_ms: f64,
    /// Stop after this many seconds (default: run until killed) and print the final status.
    #[arg(long)]
    duration: Option<f64>,
    /// Print JSON documents (the addresses at start, the status at the end).
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct RunArgs {
    /// The controller (a real UR3's address, or a virtual UR3's).
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    #[arg(long, default_value_t = 30004)]
    port: u16,
    /// The camera (object detector) port on the same host.
    #[arg(long, default_value_t = 30014)]
    camera_port: u16,
    /// `model`: a trained model from `--weights`, started from `--prompt`.
    /// `expert-replay`: the scripted expert's episode for the task the camera reports
    /// (virtual UR3 only), recorded in the simulator and replayed chunk by chunk.
    #[arg(long, default_value = "model")]
    policy: String,
    /// Weight file of the model policy.
    #[arg(long, default_value = "weights/istar-small.istar")]
    weights: std::path::PathBuf,
    /// What to do, in words (default: the virtual UR3's task prompt).
    #[arg(long)]
    prompt: Option<String>,
    /// Policy queries at most.
    #[arg(long, default_value_t = 45)]
    max_chunks: usize,
    /// Stop when the virtual UR3 reports the task done.
    #[arg(long)]
    stop_on_success: bool,
    /// Seconds to wait for the controller.
    #[arg(long, default_value_t = 2.0)]
    timeout: f64,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct BenchArgs {
    /// Chunks (policy queries) per rate.
    #[arg(long, default_value_t = 6)]
    chunks: usize,
    #[arg(long, default_value = "place-lid-closed")]
    variant: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Time a trained model (this weight file) instead of replaying the expert's chunks.
    #[arg(long)]
    weights: Option<std::path::PathBuf>,
    /// The controller's watchdog window in milliseconds (16 as the servo program's default;
    /// more keeps a loaded machine's late cycles from ending the run, so that they are measured).
    #[arg(long, default_value_t = 16.0)]
    watchdog_ms: f64,
    #[arg(long)]
    json: bool,
}

pub fn run(cmd: Ur3Command) -> Result<(), String> {
    match cmd {
        Ur3Command::Serve(a) => serve(a),
        Ur3Command::Run(a) => run_policy(a),
        Ur3Command::Bench(a) => bench(a),
        Ur3Command::Soak(a) => super::ur3_faults::soak(a),
        Ur3Command::Faults(a) => super::ur3_faults::faults(a),
    }
}

fn serve(a: ServeArgs) -> Result<(), String> {
    let variant = match &a.task.variant {
        Some(v) => v.parse::<Variant>().map_err(|e| e.to_string())?,
        None => Variant::PlaceLidClosed,
    };
    let spec = a.task.spec(variant, a.seed)?;
    let cfg = VirtualConfig {
        rtde_addr: SocketAddr::new(a.host, a.port),
        camera_addr: SocketAddr::new(a.host, a.camera_port),
        control_hz: a.hz,
        time_scale: a.time_scale,
        lockstep: a.lockstep,
        watchdog: watchdog_window(a.watchdog_ms)?,
        task: spec.clone(),
    };
    let robot = VirtualUr3::start(cfg).map_err(|e| e.to_string())?;
    let prompt = robot.prompt();
    if a.json {
        println!(
            "{}",
            json!({ "command": "ur3 serve", "rtde": robot.rtde_addr().to_string(), "camera": robot.camera_addr().to_string(),
                    "variant": variant.name(), "seed": a.seed, "prompt": prompt, "control_hz": a.hz })
        );
    } else {
        println!(
            "virtual UR3 ({} Hz): RTDE on {}, camera on {}; task {} seed {}: \"{prompt}\"",
            a.hz,
            robot.rtde_addr(),
            robot.camera_addr(),
            variant.name(),
            a.seed
        );
    }
    let start = Instant::now();
    let mut last = robot.status().program;
    loop {
        std::thread::sleep(Duration::from_millis(50));
        let s = robot.status();
        if s.program != last {
            if !a.json {
                println!(
                    "cycle {}: program {:?}{}",
                    s.cycle,
                    s.program,
                    s.stop_reason.as_deref().map(|r| format!(" ({r})")).unwrap_or_default()
                );
            }
            last = s.program;
        }
        if a.duration.is_some_and(|d| start.elapsed().as_secs_f64() >= d) {
            if a.json {
                println!("{}", serde_json::to_string(&s).map_err(|e| e.to_string())?);
            } else {
                println!("stopped after {:.1} s: {} cycles, task success {}", start.elapsed().as_secs_f64(), s.cycle, s.task_success);
            }
            robot.shutdown();
            return Ok(());
        }
    }
}

/// The expert's chunks for a task, recorded in the simulator.
/// A watchdog window from milliseconds on the command line.
pub(crate) fn watchdog_window(ms: f64) -> Result<Duration, String> {
    if ms.is_finite() && ms > 0.0 && ms <= 1000.0 {
        Ok(Duration::from_secs_f64(ms / 1000.0))
    } else {
        Err(format!("--watchdog-ms {ms} is not within (0, 1000]"))
    }
}

pub(crate) fn expert_chunks(spec: &TaskSpec) -> Result<Vec<ActionChunk>, String> {
    let ep = run_episode(spec, &mut ExpertPolicy::new(), &EpisodeConfig::default(), &mut |_, _| {}).map_err(|e| e.to_string())?;
    ep.queries.iter().map(|q| ActionChunk::new(q.actions.clone()).map_err(|e| e.to_string())).collect()
}

fn task_of_camera(cam: &mut TcpCamera) -> Result<TaskSpec, String> {
    let v: serde_json::Value = serde_json::from_str(&cam.request("task")?).map_err(|e| format!("camera task: {e}"))?;
    serde_json::from_value(v["spec"].clone())
        .map_err(|e| format!("camera task has no task spec ({e}): a real robot's camera cannot give the expert's task"))
}

/// The policy to run and the prompt it starts from.
fn policy_for(a: &RunArgs, cam: &mut TcpCamera) -> Result<(Box<dyn Policy>, String), String> {
    match a.policy.as_str() {
        // A replay reads no prompt.
        "expert-replay" => Ok((Box::new(ReplayPolicy::new(expert_chunks(&task_of_camera(cam)?)?)), a.prompt.clone().unwrap_or_default())),
        "model" => {
            let policy = ModelPolicy::load(&a.weights, &Device::flex()).map_err(|e| format!("{}: {e}", a.weights.display()))?;
            let prompt = match &a.prompt {
                Some(p) => p.clone(),
                None => cam.prompt().map_err(|e| format!("no --prompt given and the camera has no task prompt: {e}"))?,
            };
            Ok((Box::new(policy), prompt))
        }
        other => Err(format!("unknown policy '{other}' (known: model, expert-replay)")),
    }
}

fn run_policy(a: RunArgs) -> Result<(), String> {
    if !(a.timeout.is_finite() && a.timeout > 0.0 && a.timeout <= 60.0) {
        return Err(format!("--timeout {} is not in (0, 60] seconds", a.timeout));
    }
    let timeout = Duration::from_secs_f64(a.timeout);
    let camera = SocketAddr::new(a.host, a.camera_port);
    let mut cam = TcpCamera::connect(camera, timeout)?;
    let (mut policy, prompt) = policy_for(&a, &mut cam)?;
    let cfg = SessionConfig { timeout, max_chunks: a.max_chunks, stop_on_success: a.stop_on_success, ..Default::default() };
    let report = session::run(SocketAddr::new(a.host, a.port), &mut cam, policy.as_mut(), &prompt, &cfg).map_err(|e| e.to_string())?;
    let success = cam.status_success().ok();
    let stop = report.stop.as_ref().map(|s| s.to_string());
    if a.json {
        println!(
            "{}",
            json!({ "command": "ur3 run", "host": a.host.to_string(), "port": a.port, "policy": a.policy, "chunks": report.chunks,
                    "cycles": report.cycles, "stop": stop, "task_success": success, "ik_failures": report.ik_failures,
                    "controller": report.controller, "control_hz": report.control_hz,
                    "cycle_time_s": percentiles(&report.cycle_times_s), "policy_latency_s": percentiles(&report.policy_latency_s) })
        );
    } else {
        println!("{} chunks, {} control cycles at {} Hz", report.chunks, report.cycles, report.control_hz);
        match &stop {
            Some(s) => println!("stopped: {s}"),
            None => println!("finished normally"),
        }
        if let Some(s) = success {
            println!("task success (virtual UR3): {s}");
        }
    }
    match stop {
        Some(s) => Err(format!("the run stopped: {s}")),
        None => Ok(()),
    }
}

/// p50, p99 and max of a sample, in the sample's unit.
pub(crate) fn percentiles(v: &[f64]) -> serde_json::Value {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let at = |p: f64| if s.is_empty() { 0.0 } else { s[((s.len() - 1) as f64 * p).round() as usize] };
    json!({ "n": s.len(), "p50": at(0.5), "p99": at(0.99), "max": s.last().copied().unwrap_or(0.0) })
}

fn bench(a: BenchArgs) -> Result<(), String> {
    if a.chunks == 0 {
        return Err("--chunks must be at least 1".into());
    }
    let variant = a.variant.parse::<Variant>().map_err(|e| e.to_string())?;
    let spec = TaskSpec::new(variant, a.seed);
    let chunks = expert_chunks(&spec)?;
    let mut rows = Vec::new();
    for hz in [125.0, 500.0] {
        let any = SocketAddr::from(([127, 0, 0, 1], 0));
        let cfg = VirtualConfig {
            rtde_addr: any,
            camera_addr: any,
            control_hz: hz,
            watchdog: watchdog_window(a.watchdog_ms)?,
            ..VirtualConfig::new(spec.clone())
        };
        let robot = VirtualUr3::start(cfg).map_err(|e| e.to_string())?;
        let mut cam = TcpCamera::connect(robot.camera_addr(), Duration::from_secs(2))?;
        let take: Vec<ActionChunk> = chunks.iter().take(a.chunks).cloned().collect();
        let n = take.len();
        let mut policy: Box<dyn Policy> = match &a.weights {
            Some(w) => Box::new(ModelPolicy::load(w, &Device::flex()).map_err(|e| format!("{}: {e}", w.display()))?),
            None => Box::new(ReplayPolicy::new(take)),
        };
        let n = if a.weights.is_some() { a.chunks } else { n };
        let cfg = SessionConfig { max_chunks: n, settle_cycles: 10, ..Default::default() };
        let report: RunReport =
            session::run(robot.rtde_addr(), &mut cam, policy.as_mut(), &robot.prompt(), &cfg).map_err(|e| e.to_string())?;
        let status = robot.status();
        robot.shutdown();
        let stop = report.stop.as_ref().map(|s| match &status.stop_reason {
            Some(why) => format!("{s} ({why})"),
            None => s.to_string(),
        });
        rows.push(json!({
            "stop": stop,
            "control_hz": hz, "chunks": report.chunks, "cycles": report.cycles,
            "cycle_time_s": percentiles(&report.cycle_times_s),
            "loop_work_s": percentiles(&report.loop_work_s),
            "policy_latency_s": percentiles(&report.policy_latency_s),
            "hold_cycles_per_query": report.hold_cycles as f64 / report.chunks.max(1) as f64,
            "stale_states_skipped": report.stale_states,
            "controller_missed_cycles": status.missed_cycles,
            "controller_period_p50_s": status.cycle_period_p50_s,
            "controller_period_max_s": status.cycle_period_max_s,
        }));
    }
    let policy_name = if a.weights.is_some() { "model" } else { "expert-replay" };
    let machine = istar_core::bench::machine();
    if a.json {
        println!(
            "{}",
            json!({ "command": "ur3 bench", "machine": machine, "watchdog_ms": a.watchdog_ms, "policy": policy_name, "weights": a.weights.as_ref().map(|w| w.display().to_string()), "variant": variant.name(), "seed": a.seed, "rates": rows })
        );
        return Ok(());
    }
    println!("machine: {machine}; virtual UR3 in real time on loopback, policy {policy_name} ({} seed {})", variant.name(), a.seed);
    println!(
        "{:>6} {:>7} | {:>22} | {:>22} | {:>22} | {:>6} {:>6}",
        "rate", "cycles", "cycle time ms p50/p99/max", "loop work ms p50/p99/max", "policy ms p50/p99/max", "holds", "missed"
    );
    let ms = |v: &serde_json::Value| {
        format!(
            "{:.3}/{:.3}/{:.3}",
            v["p50"].as_f64().unwrap_or(0.0) * 1e3,
            v["p99"].as_f64().unwrap_or(0.0) * 1e3,
            v["max"].as_f64().unwrap_or(0.0) * 1e3
        )
    };
    for r in &rows {
        if let Some(s) = r["stop"].as_str() {
            println!("{:>4}Hz run stopped early: {s}", r["control_hz"]);
        }
        println!(
            "{:>4}Hz {:>7} | {:>22} | {:>22} | {:>22} | {:>6.1} {:>6}",
            r["control_hz"],
            r["cycles"],
            ms(&r["cycle_time_s"]),
            ms(&r["loop_work_s"]),
            ms(&r["policy_latency_s"]),
            r["hold_cycles_per_query"].as_f64().unwrap_or(0.0),
            r["controller_missed_cycles"]
        );
    }
    Ok(())
}
