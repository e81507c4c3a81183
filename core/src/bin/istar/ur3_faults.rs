//! `istar ur3 soak` and `istar ur3 faults`: the UR3 loop's reliability figures, measured
//! against the virtual UR3 in real time (`docs/results/reliability.md`).
//!
//! - soak: the shipped policy, episode after episode for N minutes: episodes, successes,
//!   stops by cause, and the process's memory from start to end;
//! - faults: the client killed (SIGKILL) mid-chunk, the network cut by the server, a policy
//!   query stalled for longer than a chunk, and a load generator on every core, at 125 and
//!   500 Hz and two watchdog windows.
use super::ur3_cmd::{expert_chunks, percentiles, watchdog_window};
use burn::tensor::Device;
use clap::Args;
use istar_core::agent::ModelPolicy;
use istar_core::robot::observation::Observation;
use istar_core::robot::policy::{Decision, Policy, PolicyError};
use istar_core::rtde::registers::{self, ProgramState};
use istar_core::rtde::session::{self, ReplayPolicy, RunReport, SessionConfig, StopReason, TcpCamera};
use istar_core::rtde::virtual_ur3::{cycles_per_physics_step, RobotStatus, VirtualConfig, VirtualUr3};
use istar_core::sim::tasks::{TaskSpec, Variant};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Args)]
pub struct SoakArgs {
    /// Minutes of episodes (the one under way at the end is finished).
    #[arg(long, default_value_t = 10.0)]
    minutes: f64,
    /// The policy's weight file.
    #[arg(long, default_value = "weights/istar-small.istar")]
    weights: PathBuf,
    /// Variants, in turn; seeds from the validation range (500,000 on).
    #[arg(long, default_value = "place-lid-closed,place-lid-open")]
    variants: String,
    /// Controller rate: 125 (CB3) or 500 (e-Series).
    #[arg(long, default_value_t = 125.0)]
    hz: f64,
    /// The controller's watchdog window, milliseconds.
    #[arg(long, default_value_t = 16.0)]
    watchdog_ms: f64,
    /// Policy queries per episode at most.
    #[arg(long, default_value_t = 45)]
    max_chunks: usize,
    #[arg(long)]
    json: bool,
    /// Also write the JSON document here.
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args)]
pub struct FaultsArgs {
    /// Runs whose client is killed with SIGKILL mid-chunk.
    #[arg(long, default_value_t = 20)]
    kills: usize,
    /// Runs whose connection the server closes mid-chunk.
    #[arg(long, default_value_t = 5)]
    cuts: usize,
    /// Runs with one policy query stalled for longer than a chunk.
    #[arg(long, default_value_t = 3)]
    stalls: usize,
    /// How long a stalled query takes, seconds (a chunk lasts 1 s).
    #[arg(long, default_value_t = 1.5)]
    stall_s: f64,
    /// Runs per rate and watchdog window under load.
    #[arg(long, default_value_t = 5)]
    load_runs: usize,
    /// Busy threads of the load generator (default: one per core).
    #[arg(long)]
    load_threads: Option<usize>,
    /// The watchdog window of the kill, cut and stall runs, milliseconds.
    #[arg(long, default_value_t = 16.0)]
    watchdog_ms: f64,
    /// Where in a run each fault strikes is drawn from this seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Only these faults (kill, cut, stall, load; default all).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    #[arg(long)]
    json: bool,
    /// Also write the JSON document here.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The process's resident memory, kB (Linux; 0 elsewhere).
fn rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmRSS:")).and_then(|l| l.split_whitespace().nth(1)?.parse().ok()))
        .unwrap_or(0)
}

/// Why a run stopped, as a short cause: the client's reason, refined by the controller's state.
fn cause(stop: &Option<StopReason>, status: &RobotStatus) -> String {
    match stop {
        None => "none".into(),
        Some(StopReason::Safety(_)) => "client safety layer".into(),
        Some(StopReason::Controller(_)) | Some(StopReason::Connection(_)) => match status.program {
            ProgramState::WatchdogStop => "controller watchdog".into(),
            ProgramState::ProtectiveStop => "controller protective stop".into(),
            _ => match stop {
                Some(StopReason::Connection(_)) => "connection".into(),
                _ => "controller".into(),
            },
        },
        Some(StopReason::Policy(_)) => "policy error".into(),
        Some(StopReason::Camera(_)) => "camera".into(),
    }
}

fn write_out(doc: &Value, out: &Option<PathBuf>, json_out: bool) -> Result<(), String> {
    let text = serde_json::to_string_pretty(doc).map_err(|e| e.to_string())?;
    if let Some(p) = out {
        if let Some(d) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
        }
        std::fs::write(p, format!("{text}\n")).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    if json_out {
        println!("{text}");
    }
    Ok(())
}

fn virtual_ur3(spec: TaskSpec, hz: f64, watchdog: Duration) -> Result<VirtualUr3, String> {
    VirtualUr3::start(VirtualConfig { control_hz: hz, watchdog, ..VirtualConfig::ephemeral(spec) }).map_err(|e| e.to_string())
}

pub fn soak(a: SoakArgs) -> Result<(), String> {
    if !(a.minutes.is_finite() && a.minutes > 0.0 && a.minutes <= 24.0 * 60.0) {
        return Err(format!("--minutes {} is not within (0, 1440]", a.minutes));
    }
    let watchdog = watchdog_window(a.watchdog_ms)?;
    let variants: Vec<Variant> =
        a.variants.split(',').map(|v| v.trim().parse::<Variant>().map_err(|e| e.to_string())).collect::<Result<_, _>>()?;
    if variants.is_empty() {
        return Err("--variants names no variant".into());
    }
    let bytes = std::fs::read(&a.weights).map_err(|e| format!("{}: {e}", a.weights.display()))?;
    ModelPolicy::from_bytes(&bytes, &Device::flex()).map_err(|e| format!("{}: {e}", a.weights.display()))?;
    let rss_start = rss_kb();
    let started = Instant::now();
    let until = Duration::from_secs_f64(a.minutes * 60.0);
    let (mut episodes, mut rss) = (Vec::new(), Vec::new());
    let mut k = 0u64;
    while started.elapsed() < until {
        let variant = variants[k as usize % variants.len()];
        let spec = TaskSpec::new(variant, 500_000 + k / variants.len() as u64);
        let seed = spec.seed;
        let t0 = Instant::now();
        let robot = virtual_ur3(spec, a.hz, watchdog)?;
        let outcome = (|| -> Result<(RunReport, RobotStatus), String> {
            let mut cam = TcpCamera::connect(robot.camera_addr(), Duration::from_secs(2))?;
            let mut policy = ModelPolicy::from_bytes(&bytes, &Device::flex()).map_err(|e| e.to_string())?;
            let cfg = SessionConfig { max_chunks: a.max_chunks, stop_on_success: true, ..Default::default() };
            let report = session::run(robot.rtde_addr(), &mut cam, &mut policy, &robot.prompt(), &cfg).map_err(|e| e.to_string())?;
            Ok((report, robot.status()))
        })();
        robot.shutdown();
        let row = match outcome {
            Ok((report, status)) => json!({
                "variant": variant.name(), "seed": seed, "lost": false,
                "success": status.task_success, "chunks": report.chunks, "cycles": report.cycles,
                "stop": report.stop.as_ref().map(|s| s.to_string()), "cause": cause(&report.stop, &status),
                "controller_missed_cycles": status.missed_cycles, "controller_late_cycles": status.late_cycles,
                "controller_period_max_s": status.cycle_period_max_s, "seconds": t0.elapsed().as_secs_f64(),
                "policy_latency_s": percentiles(&report.policy_latency_s),
            }),
            Err(e) => json!({ "variant": variant.name(), "seed": seed, "lost": true, "error": e,
                              "seconds": t0.elapsed().as_secs_f64() }),
        };
        if !a.json {
            eprintln!(
                "episode {k}: {} seed {}: {}",
                variant.name(),
                seed,
                if row["lost"] == true {
                    format!("LOST: {}", row["error"])
                } else {
                    format!("success {}, {} chunks, stop: {}", row["success"], row["chunks"], row["cause"])
                }
            );
        }
        episodes.push(row);
        rss.push(rss_kb());
        k += 1;
    }
    let n = episodes.len();
    let lost = episodes.iter().filter(|e| e["lost"] == true).count();
    let successes = episodes.iter().filter(|e| e["success"] == true).count();
    let mut causes = std::collections::BTreeMap::<String, usize>::new();
    for e in episodes.iter().filter(|e| e["lost"] == false) {
        *causes.entry(e["cause"].as_str().unwrap_or("?").to_string()).or_default() += 1;
    }
    let doc = json!({
        "command": "ur3 soak", "machine": istar_core::bench::machine(), "weights": a.weights.display().to_string(),
        "variants": variants.iter().map(|v| v.name()).collect::<Vec<_>>(), "seeds": "validation, from 500,000",
        "control_hz": a.hz, "watchdog_ms": a.watchdog_ms, "minutes": started.elapsed().as_secs_f64() / 60.0,
        "episodes": n, "lost": lost, "successes": successes, "stops_by_cause": causes,
        "rss_kb": { "start": rss_start, "after_first_episode": rss.first().copied().unwrap_or(0),
                    "end": rss.last().copied().unwrap_or(0), "max": rss.iter().copied().max().unwrap_or(0), "per_episode": rss },
        "per_episode": episodes,
    });
    if !a.json {
        println!(
            "soak: {n} episodes in {:.1} min, {lost} lost, {successes} successes; stops: {}; memory {} → {} kB (after the first episode {} kB)",
            started.elapsed().as_secs_f64() / 60.0,
            serde_json::to_string(&doc["stops_by_cause"]).unwrap_or_default(),
            rss_start,
            doc["rss_kb"]["end"],
            doc["rss_kb"]["after_first_episode"],
        );
    }
    write_out(&doc, &a.out, a.json)?;
    if lost > 0 {
        return Err(format!("{lost} of {n} episodes were lost"));
    }
    Ok(())
}

/// Polls the robot until `ready` holds (true) or `timeout` passes (false).
fn wait_for(robot: &VirtualUr3, timeout: Duration, ready: impl Fn(&RobotStatus) -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if ready(&robot.status()) {
            return true;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    false
}

/// After a client stopped kicking: the cycles from its last watchdog change to the watchdog
/// stop and to the last motion of the arm, once the arm has been still for a while. Held: the
/// program stopped within the window, and the arm moved at most one physics step (8 ms) later.
fn hold_figures(robot: &VirtualUr3, window_cycles: u32, hz: f64) -> Value {
    // Well past the window: the stop and the hold have happened, or never will.
    std::thread::sleep(Duration::from_millis(300));
    let s = robot.status();
    let kick = s.last_kick_cycle.unwrap_or(0);
    let to_stop = s.stop_cycle.map(|c| c.saturating_sub(kick));
    let to_still = s.last_motion_cycle.map(|c| c.saturating_sub(kick)).unwrap_or(0);
    let physics_step = cycles_per_physics_step(hz);
    let held = s.program == ProgramState::WatchdogStop
        && to_stop.is_some_and(|c| c <= window_cycles as u64)
        && to_still <= window_cycles as u64 + physics_step;
    json!({ "program": format!("{:?}", s.program), "cycles_to_watchdog_stop": to_stop, "cycles_to_still": to_still,
            "window_cycles": window_cycles, "held_within_window": held, "stop_reason": s.stop_reason })
}

/// A policy whose `at`-th query takes `delay` longer.
struct Stalled {
    inner: ReplayPolicy,
    at: usize,
    delay: Duration,
    queries: usize,
}

impl Policy for Stalled {
    fn reset(&mut self, prompt: &str, first: &Observation, scene: &()) -> Result<(), PolicyError> {
        self.inner.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: &()) -> Result<Option<Decision>, PolicyError> {
        if self.queries == self.at {
            std::thread::sleep(self.delay);
        }
        self.queries += 1;
        self.inner.act(obs, scene)
    }
}

pub fn faults(a: FaultsArgs) -> Result<(), String> {
    let known = ["kill", "cut", "stall", "load"];
    if let Some(bad) = a.only.iter().find(|o| !known.contains(&o.as_str())) {
        return Err(format!("--only {bad}: known faults are {}", known.join(", ")));
    }
    if !(a.stall_s.is_finite() && a.stall_s > 0.0 && a.stall_s <= 30.0) {
        return Err(format!("--stall-s {} is not within (0, 30]", a.stall_s));
    }
    let run = |f: &str| a.only.is_empty() || a.only.iter().any(|o| o == f);
    let watchdog = watchdog_window(a.watchdog_ms)?;
    let hz = 125.0;
    let window_cycles = registers::watchdog_cycles(watchdog, hz);
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let spec = TaskSpec::new(Variant::PlaceLidClosed, 500_000);
    let chunks = expert_chunks(&spec)?;
    // Targets per chunk at 125 Hz: a fault at a random target count strikes inside a chunk.
    let per_chunk = 125u64;
    let mut doc = json!({ "command": "ur3 faults", "machine": istar_core::bench::machine(), "seed": a.seed,
                          "task": "place-lid-closed, seed 500000 (validation)", "policy": "expert-replay",
                          "control_hz": hz, "watchdog_ms": a.watchdog_ms, "window_cycles": window_cycles });
    let mut problems = Vec::new();

    if run("kill") {
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        let mut rows = Vec::new();
        for i in 0..a.kills {
            let robot = virtual_ur3(spec.clone(), hz, watchdog)?;
            let mut child = Command::new(&exe)
                .args(["ur3", "run", "--policy", "expert-replay", "--json", "--host", "127.0.0.1"])
                .args(["--port", &robot.rtde_addr().port().to_string(), "--camera-port", &robot.camera_addr().port().to_string()])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
            let at = rng.random_range(per_chunk / 2..per_chunk * 4);
            let reached = wait_for(&robot, Duration::from_secs(60), |s| s.targets_executed >= at || s.program.stopped());
            let _ = child.kill(); // SIGKILL on Unix
            let _ = child.wait();
            let mut row = hold_figures(&robot, window_cycles, hz);
            row["kill_at_target"] = json!(at);
            row["phase_in_chunk"] = json!(at % per_chunk);
            row["reached"] = json!(reached);
            if !(reached && row["held_within_window"] == true) {
                problems.push(format!("kill {i}: {row}"));
            }
            if !a.json {
                eprintln!("kill {i}: at target {at}: {row}");
            }
            rows.push(row);
            robot.shutdown();
        }
        let held = rows.iter().filter(|r| r["held_within_window"] == true).count();
        let stops: Vec<f64> = rows.iter().filter_map(|r| r["cycles_to_watchdog_stop"].as_f64()).collect();
        let still: Vec<f64> = rows.iter().filter_map(|r| r["cycles_to_still"].as_f64()).collect();
        doc["kill"] = json!({ "runs": rows.len(), "held_within_window": held, "cycles_to_watchdog_stop": percentiles(&stops),
                              "cycles_to_still": percentiles(&still), "per_run": rows });
    }

    if run("cut") {
        let mut rows = Vec::new();
        for i in 0..a.cuts {
            let robot = virtual_ur3(spec.clone(), hz, watchdog)?;
            let (rtde, camera) = (robot.rtde_addr(), robot.camera_addr());
            let replay = chunks.clone();
            let client = std::thread::spawn(move || -> Result<RunReport, String> {
                let mut cam = TcpCamera::connect(camera, Duration::from_secs(2))?;
                let mut p = ReplayPolicy::new(replay);
                session::run(rtde, &mut cam, &mut p, "", &SessionConfig::default()).map_err(|e| e.to_string())
            });
            let at = rng.random_range(per_chunk / 2..per_chunk * 4);
            let reached = wait_for(&robot, Duration::from_secs(60), |s| s.targets_executed >= at || s.program.stopped());
            robot.disconnect_clients();
            let cut = Instant::now();
            let result = client.join().map_err(|_| "the client thread panicked".to_string())?;
            let returned_s = cut.elapsed().as_secs_f64();
            let mut row = hold_figures(&robot, window_cycles, hz);
            let (clean, message) = match &result {
                Ok(r) => (r.stop.is_some(), r.stop.as_ref().map(|s| s.to_string()).unwrap_or_else(|| "finished normally".into())),
                Err(e) => (true, e.clone()),
            };
            row["cut_at_target"] = json!(at);
            row["reached"] = json!(reached);
            row["client_returned_s"] = json!(returned_s);
            row["client_message"] = json!(message);
            row["client_stopped_with_message"] = json!(clean && !message.is_empty());
            if !(reached && clean && row["held_within_window"] == true && returned_s < 10.0) {
                problems.push(format!("cut {i}: {row}"));
            }
            if !a.json {
                eprintln!("cut {i}: at target {at}: {row}");
            }
            rows.push(row);
            robot.shutdown();
        }
        let ok = rows.iter().filter(|r| r["client_stopped_with_message"] == true && r["held_within_window"] == true).count();
        let back: Vec<f64> = rows.iter().filter_map(|r| r["client_returned_s"].as_f64()).collect();
        doc["cut"] =
            json!({ "runs": rows.len(), "stopped_cleanly_and_held": ok, "client_returned_s": percentiles(&back), "per_run": rows });
    }

    if run("stall") {
        let mut rows = Vec::new();
        let delay = Duration::from_secs_f64(a.stall_s);
        for i in 0..a.stalls {
            let robot = virtual_ur3(spec.clone(), hz, watchdog)?;
            let mut cam = TcpCamera::connect(robot.camera_addr(), Duration::from_secs(2))?;
            let at = rng.random_range(1..4usize);
            let mut p = Stalled { inner: ReplayPolicy::new(chunks.iter().take(6).cloned().collect()), at, delay, queries: 0 };
            let report = session::run(robot.rtde_addr(), &mut cam, &mut p, "", &SessionConfig { settle_cycles: 10, ..Default::default() })
                .map_err(|e| e.to_string());
            let s = robot.status();
            robot.shutdown();
            let row = match report {
                Ok(r) => {
                    let held_long = r.hold_cycles as f64 >= 0.9 * a.stall_s * hz;
                    let safe = !matches!(s.program, ProgramState::WatchdogStop | ProgramState::ProtectiveStop) && r.stop.is_none();
                    if !(held_long && safe) {
                        problems.push(format!("stall {i}: held {} cycles, program {:?}, stop {:?}", r.hold_cycles, s.program, r.stop));
                    }
                    json!({ "stalled_query": at, "stall_s": a.stall_s, "chunks": r.chunks, "hold_cycles": r.hold_cycles,
                            "stop": r.stop.as_ref().map(|x| x.to_string()), "program": format!("{:?}", s.program),
                            "controller_missed_cycles": s.missed_cycles, "targets_executed": s.targets_executed,
                            "held_and_kicked": held_long && safe })
                }
                Err(e) => {
                    problems.push(format!("stall {i}: the run failed: {e}"));
                    json!({ "stalled_query": at, "error": e, "held_and_kicked": false })
                }
            };
            if !a.json {
                eprintln!("stall {i}: {row}");
            }
            rows.push(row);
        }
        let ok = rows.iter().filter(|r| r["held_and_kicked"] == true).count();
        doc["stall"] = json!({ "runs": rows.len(), "held_and_kicked": ok, "per_run": rows });
    }

    if run("load") {
        let threads = a.load_threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2));
        let stop = Arc::new(AtomicBool::new(false));
        let spinners: Vec<_> = (0..threads)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                        }
                        std::hint::black_box(x);
                    }
                })
            })
            .collect();
        let mut rows = Vec::new();
        for hz in [125.0, 500.0] {
            // Two cycles (the old default), the default window and 50 ms; at 125 Hz the first two are one.
            let mut windows = vec![Duration::from_secs_f64(2.0 / hz), registers::WATCHDOG_WINDOW, Duration::from_millis(50)];
            windows.dedup_by_key(|w| registers::watchdog_cycles(*w, hz));
            for window in windows {
                let (mut trips, mut missed, mut cycles, mut late, mut controller_late) = (0, 0u64, 0u64, Vec::new(), 0u64);
                for _ in 0..a.load_runs {
                    let robot = virtual_ur3(spec.clone(), hz, window)?;
                    let mut cam = TcpCamera::connect(robot.camera_addr(), Duration::from_secs(2))?;
                    let mut p = ReplayPolicy::new(chunks.iter().take(4).cloned().collect());
                    let r =
                        session::run(robot.rtde_addr(), &mut cam, &mut p, "", &SessionConfig { settle_cycles: 10, ..Default::default() });
                    let s = robot.status();
                    robot.shutdown();
                    trips += usize::from(s.program == ProgramState::WatchdogStop);
                    missed += s.missed_cycles;
                    controller_late += s.late_cycles;
                    cycles += s.cycle;
                    if let Ok(r) = r {
                        late.extend(r.cycle_times_s);
                    }
                }
                let row = json!({ "control_hz": hz, "window_ms": window.as_secs_f64() * 1e3,
                                  "window_cycles": registers::watchdog_cycles(window, hz), "runs": a.load_runs,
                                  "watchdog_trips": trips, "controller_cycles": cycles, "missed_cycles": missed, "controller_late_cycles": controller_late,
                                  "client_cycle_time_s": percentiles(&late) });
                if !a.json {
                    eprintln!("load: {row}");
                }
                rows.push(row);
            }
        }
        stop.store(true, Ordering::Relaxed);
        for s in spinners {
            let _ = s.join();
        }
        doc["load"] = json!({ "busy_threads": threads, "chunks_per_run": 4, "per_rate_and_window": rows });
    }

    doc["problems"] = json!(problems);
    if !a.json {
        println!("faults: {}", if problems.is_empty() { "every run held".to_string() } else { problems.join("\n") });
    }
    write_out(&doc, &a.out, a.json)?;
    if problems.is_empty() {
        Ok(())
    } else {
        Err(format!("{} fault runs did not hold", problems.len()))
    }
}
