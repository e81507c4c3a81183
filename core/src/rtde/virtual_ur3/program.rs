//! The istar servo program's semantics (`ur3/istar_servo.script`): the registers, the
//! watchdog counted in control cycles, the command register, the stop, and the control loop
//! that steps the simulator at the controller's rate.
use super::*;

pub(super) struct Registers {
    pub(super) doubles: [f64; 48],
    pub(super) ints: [i32; 48],
}

pub(super) struct Program {
    pub(super) state: ProgramState,
    pub(super) reason: Option<String>,
    pub(super) stop_cycle: Option<u64>,
    pub(super) last_watchdog: i32,
    pub(super) stale: u32,
    pub(super) last_kick_cycle: Option<u64>,
    pub(super) target: Joints,
    pub(super) gripper: f32,
    pub(super) safety: SafetyLayer,
    /// The cycle of the last accepted target.
    pub(super) accepted_cycle: u64,
}

pub(super) fn control_loop(shared: &Shared) {
    let cfg = &shared.cfg;
    let period = Duration::from_secs_f64(1.0 / (cfg.control_hz * cfg.time_scale));
    let ticks_per_world_step = super::cycles_per_physics_step(cfg.control_hz);
    let mut deadline = Instant::now();
    let mut last_start: Option<Instant> = None;
    while !shared.stop.load(Ordering::SeqCst) {
        let start = Instant::now();
        {
            let mut sim = lock(&shared.sim);
            if let Some(l) = last_start {
                if sim.periods.len() < 1 << 20 {
                    sim.periods.push(start.duration_since(l).as_secs_f64());
                }
            }
        }
        // A cycle run to catch up (the controller itself was late: it shares the machine with
        // its clients, which a real controller never does) gives the client less than half a
        // period to answer; it does not count against the watchdog.
        let answerable = last_start.is_none_or(|l| start.duration_since(l) >= period / 2);
        let seq = run_cycle(shared, ticks_per_world_step, answerable);
        last_start = Some(start);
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

/// A joint that moves less than this in a physics step (8 ms) is still: 0.0125 mrad/s.
pub(super) const STILL_RAD: f64 = 1e-7;

/// One controller cycle: the servo program's step, the physics when due, and the output
/// packages due, sent. `answerable`: the client had a whole cycle to answer the previous
/// outputs (not a cycle the controller ran late to catch up). `ticks_per_world_step` 0: no
/// physics (the arm stays where it is; [`super::InProcess::without_physics`]). Returns the
/// input sequence number seen at the cycle's end.
pub(super) fn run_cycle(shared: &Shared, ticks_per_world_step: u64, answerable: bool) -> u64 {
    let cfg = &shared.cfg;
    let packets = {
        let mut sim = lock(&shared.sim);
        step_program(&mut sim, cfg.watchdog_cycles(), cfg.control_hz, answerable);
        if ticks_per_world_step > 0 && sim.cycle.is_multiple_of(ticks_per_world_step) {
            let (target, gripper) = match sim.program.state {
                ProgramState::Servo => (sim.program.target, sim.program.gripper),
                _ => (sim.world.arm().joints, sim.program.gripper),
            };
            sim.prev_q = sim.world.arm().joints;
            sim.world.servo_tick(&target, gripper);
            let moved = sim.world.arm().joints.iter().zip(&sim.prev_q).any(|(a, b)| (a - b).abs() > STILL_RAD);
            if moved {
                sim.last_motion_cycle = Some(sim.cycle);
            }
        }
        sim.cycle += 1;
        outputs_due(shared, &sim)
    };
    let seq = lock(&shared.sim).input_seq;
    for (session, bytes) in packets {
        send_or_drop(shared, &session, &bytes);
    }
    seq
}

pub(super) fn sleep_until(t: Instant) {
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
pub(super) fn step_program(sim: &mut Sim, watchdog_cycles: u32, control_hz: f64, answerable: bool) {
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
            if kicked {
                p.stale = 0;
            } else if answerable {
                p.stale += 1;
                sim.missed_cycles += 1;
            } else {
                sim.late_cycles += 1;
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

pub(super) fn stop(sim: &mut Sim, state: ProgramState, reason: String) {
    let p = &mut sim.program;
    p.state = state;
    p.target = sim.world.arm().joints;
    p.stop_cycle = Some(sim.cycle);
    p.reason = Some(reason);
}

// ---------------------------------------------------------------------------------------
// Output variables.
