//! The UR3 control stack end to end over TCP on loopback: a policy drives the virtual UR3
//! through RTDE (the istar client, and UR's standard client library where installed),
//! and the faults a user meets on a real robot stop the arm safely.
use istar_core::robot::chunk::{Action, ActionChunk, CHUNK_LEN, SUBSTEPS};
use istar_core::robot::observation::Observation;
use istar_core::robot::policy::Policy;
use istar_core::rtde::client::RtdeClient;
use istar_core::rtde::codec::{ClientMessage, Level, ServerMessage, Value};
use istar_core::rtde::registers::{command, ProgramState};
use istar_core::rtde::session::{self, ReplayPolicy, SessionConfig, StopReason, TcpCamera};
use istar_core::rtde::virtual_ur3::{VirtualConfig, VirtualUr3};
use istar_core::sim::episode::{run_episode, EpisodeConfig, ExpertPolicy};
use istar_core::sim::tasks::{TaskSpec, Variant};
use std::net::SocketAddr;
use std::time::{Duration, Instant};

mod ur3_support;
use ur3_support::*;

/// The expert's chunks of one seeded episode, recorded in the simulator.
fn expert_chunks(spec: &TaskSpec) -> Vec<ActionChunk> {
    let ep = run_episode(spec, &mut ExpertPolicy::new(), &EpisodeConfig::default(), &mut |_, _| {}).unwrap();
    assert!(ep.success, "the expert solves {spec:?} in the simulator");
    ep.queries.iter().map(|q| ActionChunk::new(q.actions.clone()).unwrap()).collect()
}

/// The virtual UR3 for episode tests: lockstep (faster than real time), a watchdog that
/// tolerates a loaded CI machine.
fn episode_robot(spec: TaskSpec) -> VirtualUr3 {
    let cfg = VirtualConfig { lockstep: true, watchdog: Duration::from_millis(200), ..VirtualConfig::ephemeral(spec) };
    VirtualUr3::start(cfg).unwrap()
}

/// Runs `policy` on `robot`, started from the task's prompt as the robot's camera serves it.
fn run_policy(robot: &VirtualUr3, policy: &mut dyn Policy, cfg: &SessionConfig) -> session::RunReport {
    let mut camera = TcpCamera::connect(robot.camera_addr(), Duration::from_secs(2)).unwrap();
    session::run(robot.rtde_addr(), &mut camera, policy, &robot.prompt(), cfg).unwrap()
}

/// The expert's episode, recorded in process and replayed chunk by chunk over RTDE and
/// the camera port, solves the task on the virtual UR3: the client's chunk execution
/// (interpolation, IK with continuity, safety layer, 125 Hz loop) reproduces the simulator's.
#[test]
fn replayed_expert_episode_solves_place_lid_closed_over_rtde() {
    let spec = TaskSpec::new(Variant::PlaceLidClosed, 0);
    let chunks = expert_chunks(&spec);
    let n = chunks.len();
    let robot = episode_robot(spec);
    let report = run_policy(&robot, &mut ReplayPolicy::new(chunks), &SessionConfig::default());
    let status = robot.status();
    assert_eq!(report.stop, None, "{:?}", report.messages);
    assert_eq!(report.chunks, n);
    assert_eq!(report.ik_failures, 0);
    assert!(status.task_success, "task not solved over RTDE: {status:?}");
    assert!(status.targets_executed >= (n * CHUNK_LEN * SUBSTEPS) as u64, "{status:?}");
    // The client's last command (hold) takes effect at the controller's next cycle.
    let t0 = std::time::Instant::now();
    while robot.status().program != ProgramState::Hold && t0.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(robot.status().program, ProgramState::Hold, "the client leaves the arm held");
    assert_eq!(report.policy_latency_s.len(), n);
}

/// The policy's own errors stop the run cleanly and say why: a prompt the model cannot read
/// stops it before any motion is sent, and a policy that fails at a later query stops it after
/// the chunks it gave, with its message.
#[test]
fn a_policy_that_cannot_start_or_answer_stops_the_run_before_sending_its_motion() {
    use burn::tensor::Device;
    use istar_core::agent::ModelPolicy;
    use istar_core::robot::policy::{Decision, PolicyError};
    let spec = TaskSpec::new(Variant::PlaceLidClosed, 0);
    let weights = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/istar-small.istar");
    let mut model = ModelPolicy::load(&weights, &Device::flex()).unwrap();
    let robot = episode_robot(spec.clone());
    let before = robot.status().joints;
    let mut camera = TcpCamera::connect(robot.camera_addr(), Duration::from_secs(2)).unwrap();
    let report = session::run(robot.rtde_addr(), &mut camera, &mut model, "fly the cube to the moon", &SessionConfig::default()).unwrap();
    match &report.stop {
        Some(StopReason::Policy(why)) => assert!(why.contains("fly the cube to the moon") && why.contains("fly"), "{why}"),
        other => panic!("a prompt the model cannot read stops the run: {other:?}"),
    }
    assert_eq!(report.chunks, 0);
    let moved = robot.status().joints.iter().zip(before.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(moved < 1e-9, "the arm held still (moved {moved} rad): nothing of the policy's was sent");
    drop(robot);

    /// Replays two chunks, then fails.
    struct FailsThird(ReplayPolicy, usize);
    impl Policy for FailsThird {
        fn reset(&mut self, prompt: &str, first: &Observation, scene: &()) -> Result<(), PolicyError> {
            self.0.reset(prompt, first, scene)
        }
        fn act(&mut self, obs: &Observation, scene: &()) -> Result<Option<Decision>, PolicyError> {
            self.1 += 1;
            if self.1 == 3 {
                return Err(PolicyError("the model's action chunk is not executable: NaN".into()));
            }
            self.0.act(obs, scene)
        }
    }
    let robot = episode_robot(spec.clone());
    let report = run_policy(&robot, &mut FailsThird(ReplayPolicy::new(expert_chunks(&spec)), 0), &SessionConfig::default());
    assert_eq!(report.stop, Some(StopReason::Policy("the model's action chunk is not executable: NaN".into())));
    assert_eq!(report.chunks, 2);
    // The two chunks it gave ran (and the client's holds); nothing of a third.
    let ran = robot.status().targets_executed;
    let chunk = (CHUNK_LEN * SUBSTEPS) as u64;
    assert!((2 * chunk..3 * chunk).contains(&ran), "{ran} targets");
}

/// A client that dies mid-motion (its socket closes, as when the process is killed) or
/// hangs (the socket stays open, nothing comes) stops the arm within 2 control cycles of
/// its last watchdog kick, and the arm does not move after that.
#[test]
fn a_killed_or_hung_client_stops_the_arm_within_two_cycles() {
    for hang in [false, true] {
        let robot =
            VirtualUr3::start(VirtualConfig { lockstep: true, ..VirtualConfig::ephemeral(TaskSpec::new(Variant::PlaceLidOpen, 1)) })
                .unwrap();
        let mut c = RawServo::connect(robot.rtde_addr());
        let start = c.q0;
        // Servo the base joint slowly for 100 cycles.
        for i in 0..100 {
            let mut q = start;
            q[0] += 0.002 * i as f64;
            c.cycle(q, command::SERVO);
        }
        assert_eq!(robot.status().program, ProgramState::Servo);
        let moving = robot.status().joints;
        assert!((moving[0] - start[0]).abs() > 0.1, "the arm moved");
        if hang {
            std::thread::sleep(Duration::from_millis(200));
        } else {
            c.kill();
            std::thread::sleep(Duration::from_millis(200));
        }
        let s = robot.status();
        assert_eq!(s.program, ProgramState::WatchdogStop, "hang={hang}: {s:?}");
        let (stop, kick) = (s.stop_cycle.unwrap(), s.last_kick_cycle.unwrap());
        assert!(stop > kick && stop - kick <= 2, "hang={hang}: stopped at cycle {stop}, last kick {kick}");
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(robot.status().joints, s.joints, "the arm stays stopped");
        assert!(s.cycle > stop + 5, "the controller kept cycling");
    }
}

/// Malformed and out-of-order packets are refused with a text message saying what is
/// wrong; the connection survives and a correct session follows on it. A stream that
/// cannot be framed any more gets a message and is closed.
#[test]
fn malformed_and_out_of_order_packets_are_refused_with_a_message() {
    let robot = VirtualUr3::start(VirtualConfig::ephemeral(TaskSpec::new(Variant::OpenLid, 2))).unwrap();
    let mut raw = RawStream::connect(robot.rtde_addr());
    let early = ClientMessage::SetupOutputs { frequency: 125.0, variables: vec!["actual_q".into()] }.encode().unwrap();
    let cases: [(&[u8], &str); 5] = [
        (&early, "protocol version 2 first"),
        (&[0, 5, b'V', 0, 2], ""),
        (&[0, 3, b'X'], "unknown packet type 0x58"),
        (&[0, 4, b'S', 7], "payload"),
        (&[0, 5, b'U', 9, 1], "recipe 9"),
    ];
    for (bytes, want) in cases {
        raw.send(bytes);
        match raw.receive() {
            ServerMessage::Text(t) => {
                assert_eq!(t.level, Level::Error);
                assert!(t.message.contains(want), "{:?}: {}", bytes, t.message);
            }
            ServerMessage::ProtocolVersion { accepted } => assert!(accepted && want.is_empty()),
            other => panic!("{other:?}"),
        }
    }
    // Start before any recipe: refused with a reason.
    raw.send(&ClientMessage::Start.encode().unwrap());
    assert!(matches!(raw.receive(), ServerMessage::Text(t) if t.message.contains("recipe")));
    assert_eq!(raw.receive(), ServerMessage::Start { accepted: false });
    // An unknown variable is NOT_FOUND, a too-fast frequency is refused.
    raw.send(&ClientMessage::SetupOutputs { frequency: 125.0, variables: vec!["actual_q".into(), "warp_drive".into()] }.encode().unwrap());
    assert!(matches!(raw.receive(), ServerMessage::OutputSetup { recipe_id: 0, entries } if entries.len() == 2));
    raw.send(&ClientMessage::SetupOutputs { frequency: 1000.0, variables: vec!["actual_q".into()] }.encode().unwrap());
    assert!(matches!(raw.receive(), ServerMessage::Text(t) if t.message.contains("1000")));
    assert!(matches!(raw.receive(), ServerMessage::OutputSetup { recipe_id: 0, .. }));
    // The same connection then works.
    raw.send(&ClientMessage::SetupOutputs { frequency: 125.0, variables: vec!["timestamp".into(), "actual_q".into()] }.encode().unwrap());
    let ServerMessage::OutputSetup { recipe_id, .. } = raw.receive() else { panic!() };
    assert!(recipe_id > 0);
    raw.send(&ClientMessage::Start.encode().unwrap());
    assert_eq!(raw.receive(), ServerMessage::Start { accepted: true });
    assert!(matches!(raw.receive(), ServerMessage::Data(d) if d.recipe_id == recipe_id && d.payload.len() == 8 + 48));
    // A size below the header: the stream cannot be framed; a message, then the close.
    raw.send(&[0, 1, b'V']);
    assert!(raw.until_text().contains("closing"));
    assert!(raw.closed_within(Duration::from_secs(2)));
    assert!(robot.status().refused_packets >= 6);
}

/// Unsafe setpoints are never executed. On the controller side, a target that jumps or is
/// NaN puts the program into a protective stop with the reason, and the arm does not move
/// towards it. On the client side, a chunk that would move the tool too fast is refused by
/// the safety layer before anything of it is sent.
#[test]
fn unsafe_setpoints_are_never_executed() {
    for bad in [0.5, f64::NAN] {
        let robot =
            VirtualUr3::start(VirtualConfig { lockstep: true, ..VirtualConfig::ephemeral(TaskSpec::new(Variant::PlaceLidOpen, 3)) })
                .unwrap();
        let mut c = RawServo::connect(robot.rtde_addr());
        let start = c.q0;
        for _ in 0..5 {
            c.cycle(start, command::SERVO);
        }
        let mut q = start;
        q[1] += bad;
        for _ in 0..5 {
            c.cycle(q, command::SERVO);
        }
        std::thread::sleep(Duration::from_millis(150));
        for _ in 0..3 {
            c.cycle(q, command::SERVO);
        }
        let s = robot.status();
        assert_eq!(s.program, ProgramState::ProtectiveStop, "{s:?}");
        let reason = s.stop_reason.unwrap();
        assert!(reason.contains("joint 1") || reason.contains("not finite"), "{reason}");
        assert!((s.joints[1] - start[1]).abs() < 1e-9, "the arm did not move towards the bad target");
        assert!(c.client.messages.iter().any(|m| m.message.contains("protective stop")), "{:?}", c.client.messages);
    }

    // Client side: 5 cm per 40 ms action is 1.25 m/s, above the 1 m/s tool speed limit (and,
    // this close to the base, above the joints' speed limits).
    let robot = episode_robot(TaskSpec::new(Variant::PlaceLidOpen, 3));
    let fast = ActionChunk::new(vec![Action { dpos: [0.0, 0.05, 0.0], ..Default::default() }; CHUNK_LEN]).unwrap();
    let before = robot.status();
    let report = run_policy(&robot, &mut ReplayPolicy::new(vec![fast]), &SessionConfig::default());
    match &report.stop {
        Some(StopReason::Safety(v)) => assert!(v.to_string().contains("/s, above"), "{v}"),
        other => panic!("expected a protective stop, got {other:?}"),
    }
    // The client's stop command reaches the controller on its next cycle.
    let t0 = Instant::now();
    while robot.status().program != ProgramState::ClientStop && t0.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let after = robot.status();
    assert_eq!(after.program, ProgramState::ClientStop, "the client stopped the program");
    let moved: f64 = (0..6).map(|j| (after.joints[j] - before.joints[j]).abs()).sum();
    assert!(moved < 1e-9, "nothing of the unsafe chunk was executed (moved {moved} rad)");
}

/// The controller going away mid-episode (a server restart) leaves the client stopped with
/// a reason, promptly; a new controller on the same address then serves a new run.
#[test]
fn a_server_restart_leaves_the_client_stopped_and_a_new_run_works() {
    let spec = TaskSpec::new(Variant::PlaceLidOpen, 4);
    let chunks = expert_chunks(&spec);
    let robot =
        VirtualUr3::start(VirtualConfig { watchdog: Duration::from_millis(200), ..VirtualConfig::ephemeral(spec.clone()) }).unwrap();
    let (rtde, camera) = (robot.rtde_addr(), robot.camera_addr());
    let worker = std::thread::spawn(move || {
        let mut cam = TcpCamera::connect(camera, Duration::from_secs(2)).unwrap();
        let cfg = SessionConfig { timeout: Duration::from_millis(500), ..Default::default() };
        session::run(rtde, &mut cam, &mut ReplayPolicy::new(chunks), "", &cfg)
    });
    std::thread::sleep(Duration::from_millis(1500));
    let t0 = Instant::now();
    robot.shutdown();
    let report = worker.join().unwrap().unwrap();
    let took = t0.elapsed();
    match &report.stop {
        Some(StopReason::Connection(m)) | Some(StopReason::Camera(m)) => assert!(!m.is_empty()),
        other => panic!("expected a connection stop, got {other:?}"),
    }
    assert!(took < Duration::from_secs(3), "client stopped {took:?} after the server went away");
    assert!(report.chunks >= 1);

    let cfg = VirtualConfig {
        rtde_addr: rtde,
        camera_addr: camera,
        lockstep: true,
        watchdog: Duration::from_millis(200),
        ..VirtualConfig::ephemeral(spec.clone())
    };
    let robot = VirtualUr3::start(cfg).unwrap();
    let chunks = expert_chunks(&spec);
    let report = run_policy(&robot, &mut ReplayPolicy::new(chunks), &SessionConfig::default());
    assert_eq!(report.stop, None);
    assert!(robot.status().task_success);
}

/// A network cut mid-chunk (the server closes the client's connection while the arm moves):
/// the client's run ends at once with a message saying so, and the controller, whose
/// watchdog no longer changes, stops the arm within its window and holds it there.
#[test]
fn a_network_cut_mid_chunk_stops_the_client_with_a_message_and_the_arm_within_the_window() {
    let spec = TaskSpec::new(Variant::PlaceLidOpen, 6);
    let chunks = expert_chunks(&spec);
    let robot = VirtualUr3::start(VirtualConfig::ephemeral(spec)).unwrap();
    let (rtde, camera) = (robot.rtde_addr(), robot.camera_addr());
    let worker = std::thread::spawn(move || {
        let mut cam = TcpCamera::connect(camera, Duration::from_secs(2)).unwrap();
        session::run(rtde, &mut cam, &mut ReplayPolicy::new(chunks), "", &SessionConfig::default())
    });
    // Mid-chunk: a chunk is 125 targets at 125 Hz.
    let deadline = Instant::now() + Duration::from_secs(30);
    while robot.status().targets_executed < 190 {
        assert!(Instant::now() < deadline, "the run never got going: {:?}", robot.status());
        std::thread::sleep(Duration::from_millis(1));
    }
    robot.disconnect_clients();
    let t0 = Instant::now();
    let report = worker.join().unwrap().unwrap();
    assert!(t0.elapsed() < Duration::from_secs(1), "the client noticed the cut after {:?}", t0.elapsed());
    match &report.stop {
        Some(StopReason::Connection(m)) => assert!(m.contains("lost"), "{m}"),
        other => panic!("expected a connection stop, got {other:?}"),
    }
    std::thread::sleep(Duration::from_millis(200));
    let s = robot.status();
    assert_eq!(s.program, ProgramState::WatchdogStop, "{s:?}");
    let (stop, kick) = (s.stop_cycle.unwrap(), s.last_kick_cycle.unwrap());
    assert!(stop - kick <= s.watchdog_cycles as u64, "stopped {} cycles after the last kick", stop - kick);
    assert!(s.last_motion_cycle.unwrap() <= stop + 1, "the arm moved after the stop: {s:?}");
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(robot.status().joints, s.joints, "the arm stays stopped");
}

/// The camera port answers observations, the task and the status as JSON lines, and
/// refuses unknown requests with a message.
#[test]
fn camera_port_serves_observations_and_refuses_unknown_requests() {
    let robot = VirtualUr3::start(VirtualConfig::ephemeral(TaskSpec::new(Variant::PlaceLidClosed, 5))).unwrap();
    let mut cam = TcpCamera::connect(robot.camera_addr(), Duration::from_secs(2)).unwrap();
    let obs: Observation = serde_json::from_str(&cam.request("observation").unwrap()).unwrap();
    let truth = robot.with_world(Observation::of);
    assert_eq!(obs.overhead.len(), truth.overhead.len());
    assert!(cam.prompt().unwrap().starts_with("put the "));
    let err: serde_json::Value = serde_json::from_str(&cam.request("teleport").unwrap()).unwrap();
    assert!(err["error"].as_str().unwrap().contains("teleport"));
}

/// A standard RTDE client (SDU's ur_rtde, the library most UR users drive RTDE with,
/// installed from PyPI by scripts/setup.sh) reads the virtual UR3's state at 125 Hz and
/// writes its input registers. ur_rtde ends its variable lists with a comma and its IO
/// interface writes inputs without sending start; UR's controllers accept both.
#[test]
fn the_standard_ur_rtde_client_interoperates() {
    let python = python_with_ur_rtde();
    let spec = TaskSpec::new(Variant::OpenLid, 6);
    // ur_rtde always dials port 30004: give the robot a loopback address of its own.
    let (robot, host) = robot_on_port_30004(spec);
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("ur3_interop.py");
    let out = std::process::Command::new(&python).arg(&script).arg(host.to_string()).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "ur_rtde script failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let q: Vec<f64> = serde_json::from_value(v["actual_q"].clone()).unwrap();
    assert_eq!(q.len(), 6, "{stdout}");
    let truth = robot.status().joints;
    for j in 0..6 {
        assert!((q[j] - truth[j]).abs() < 1e-9, "joint {j}: {} vs {}", q[j], truth[j]);
    }
    let rate = v["rate_hz"].as_f64().unwrap();
    assert!((100.0..150.0).contains(&rate), "state timestamps advance at {rate} Hz");
    assert_eq!(v["robot_mode"].as_i64(), Some(7), "RUNNING");
    assert_eq!(v["safety_mode"].as_i64(), Some(1), "NORMAL");
    // The register the script wrote through RTDEIOInterface is now the controller's.
    let mut c = RtdeClient::connect(SocketAddr::new(host, 30004), Duration::from_secs(2)).unwrap();
    c.setup_outputs(125.0, &["input_double_register_44".to_string()]).unwrap();
    c.start().unwrap();
    assert_eq!(c.receive_outputs(Duration::from_secs(2)).unwrap(), vec![Value::Double(0.25)]);
}

/// The shipped iSTAR policy solves the lid-closed Place variant on the virtual UR3, end to
/// end over TCP: RTDE for the joints, the camera port for the object tokens, the task's
/// prompt as free text. The seed (`ISTAR_E2E_SEED`) is a validation scene the shipped policy
/// solves in the simulator directly (the first lid-closed one from 500,000, as in the browser
/// test), so small numeric differences on the way through RTDE and JSON do not decide it. Even
/// in lockstep the episode depends on timing: the client holds the arm for as many cycles as a
/// query takes.
#[test]
fn shipped_istar_policy_solves_place_lid_closed_on_the_virtual_ur3() {
    use burn::tensor::Device;
    use istar_core::agent::ModelPolicy;
    let weights = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/istar-small.istar");
    let mut policy = ModelPolicy::load(&weights, &Device::flex()).unwrap();
    let seed = std::env::var("ISTAR_E2E_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(500_000);
    let robot = episode_robot(TaskSpec::new(Variant::PlaceLidClosed, seed));
    let prompt = robot.prompt();
    let cfg = SessionConfig { max_chunks: 45, stop_on_success: true, ..Default::default() };
    let report = run_policy(&robot, &mut policy, &cfg);
    assert_eq!(report.stop, None, "{:?}", report.messages);
    assert!(robot.status().task_success, "\"{prompt}\" not done after {} chunks", report.chunks);
}

/// A control loop that fell behind reads only the newest state: the packets that queued up
/// while it was busy are skipped, not each answered with a setpoint (a burst of setpoints
/// would reach the controller within one cycle and trip its speed check).
#[test]
fn a_client_that_fell_behind_reads_the_newest_state_and_skips_the_queued_ones() {
    let robot = VirtualUr3::start(VirtualConfig::ephemeral(TaskSpec::new(Variant::OpenLid, 7))).unwrap();
    let mut c = RtdeClient::connect(robot.rtde_addr(), Duration::from_secs(2)).unwrap();
    c.setup_outputs(125.0, &["timestamp".to_string()]).unwrap();
    c.start().unwrap();
    let stamp = |v: &[Value]| v[0].as_f64().unwrap();
    let first = stamp(&c.receive_outputs(Duration::from_secs(2)).unwrap());
    // Busy for 200 ms: about 25 state packets queue up at 125 Hz.
    std::thread::sleep(Duration::from_millis(200));
    let (latest, skipped) = c.receive_latest_outputs(Duration::from_secs(2)).unwrap();
    assert!(skipped >= 10, "only {skipped} queued states skipped after 200 ms at 125 Hz");
    let next = stamp(&c.receive_outputs(Duration::from_secs(2)).unwrap());
    assert!(stamp(&latest) - first >= 0.15, "the state read is not the newest: {} s after the first", stamp(&latest) - first);
    assert!(
        (next - stamp(&latest) - 1.0 / 125.0).abs() < 1e-9,
        "the next state follows the newest directly: {} then {next}",
        stamp(&latest)
    );
}
