//! Training and evaluation: subtask supervision from segmented demonstrations, checkpoints
//! that resume exactly, refusals of bad checkpoints and folders, closed-loop evaluation.
use istar_core::data::demos::{self, DemoConfig, NoisyLabeller, PredicateLabeller};
use istar_core::data::features::ModelSize;
use istar_core::model::tensors::to_vec;
use istar_core::model::{weights, ActionPrediction, Method, StepExtras};
use istar_core::sim::tasks::Variant;
use istar_core::train::eval::{self, EvalConfig, Rate};
use istar_core::train::{TrainConfig, Trainer, FINAL_WEIGHTS};
use std::path::PathBuf;

/// burn draws a model's initial weights lazily, at their first use, from the device's one
/// generator, so two tests making models at once would change each other's seeded weights (and
/// a resumed run would not repeat an uninterrupted one): every test of this file holds this.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("istar-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn small_demos() -> Vec<demos::Demo> {
    let cfg = DemoConfig {
        counts: vec![(Variant::PlaceLidClosed, 2), (Variant::PlaceLidOpen, 1), (Variant::StackPlaceLidClosed, 1)],
        seed: 0,
        ..DemoConfig::default()
    };
    let (d, failed) = demos::collect(&cfg, &|_, _| {}).unwrap();
    assert_eq!(failed, 0);
    d
}

/// The tool centre point's pose of an observation (its joints, through the UR3's kinematics).
fn tool_pose(obs: &istar_core::robot::observation::Observation) -> istar_core::robot::chunk::EePose {
    use istar_core::robot::{exec::tcp_pose, tool::TOOL_LENGTH, ur3::Ur3};
    tcp_pose(&Ur3::new(), TOOL_LENGTH, &obs.joints.map(f64::from))
}

/// How far the tool of an observation leans from pointing straight down, radians.
fn tool_tilt(obs: &istar_core::robot::observation::Observation) -> f64 {
    istar_core::sim::world::tilt_from_down(&tool_pose(obs).rot)
}

/// `--demo-rot-noise`: the executed chunks that hold nothing turn the tool (the recorded
/// observations show it turned), those that hold an object do not, and the expert still
/// succeeds; without it the demonstrations' configuration writes no such field, so that
/// demonstrations cached before it keep their file name.
#[test]
fn rotation_drift_turns_the_tool_in_the_demonstrations() {
    let spec = istar_core::sim::tasks::TaskSpec::new(Variant::PlaceLidClosed, 3);
    let (plain, ok) = demos::record_with(&spec, &DemoConfig::default()).unwrap();
    assert!(ok);
    let (turned, ok) = demos::record_with(&spec, &DemoConfig { rot_noise: 0.1, ..DemoConfig::default() }).unwrap();
    assert!(ok, "the expert fails under rotation drift");
    let most = |d: &demos::Demo| d.observations.iter().map(tool_tilt).fold(0.0, f64::max);
    assert!(most(&plain) < 0.02, "the expert keeps the tool upright: {}", most(&plain));
    assert!(most(&turned) > 0.05, "rotation drift never turned the tool: {}", most(&turned));
    // After a chunk with the fingers closed the whole time (the lid or the block in hand) the
    // tool is upright: such chunks do not turn, and the expert's own chunk turned back any
    // turn from before.
    let mut held = 0;
    for (q, chunk) in turned.actions.iter().enumerate() {
        if chunk.iter().all(|a| a.gripper > 0.5) {
            held += 1;
            let t = tool_tilt(&turned.observations[q + 1]);
            assert!(t < 0.02, "query {q}: the tool leans {t} rad after a chunk that holds an object");
        }
    }
    assert!(held > 0, "no chunk held an object");
    let json = serde_json::to_string(&DemoConfig::default()).unwrap();
    assert!(!json.contains("rot_noise"), "{json}");
    let with = serde_json::to_string(&DemoConfig { rot_noise: 0.1, ..DemoConfig::default() }).unwrap();
    assert!(with.contains("\"rot_noise\":0.1"), "{with}");
}

/// How far each chunk of a demonstration moved the tool away from where its clean actions
/// lead (metres), with whether the fingers stayed closed through it: the drift it executed.
fn chunk_drifts(d: &demos::Demo) -> Vec<(f64, bool)> {
    (0..d.actions.len().min(d.observations.len() - 1))
        .map(|q| {
            let clean = d.actions[q].iter().fold(tool_pose(&d.observations[q]), |p, a| p.apply(a));
            let off = (tool_pose(&d.observations[q + 1]).pos - clean.pos).norm();
            (off, d.actions[q].iter().all(|x| x.gripper > 0.5))
        })
        .collect()
}

/// `--demo-open-noise`: the chunks with the fingers open drift by the larger size, those that
/// hold an object by `--demo-noise` only (here none), and the expert still succeeds; without it
/// the configuration writes no such field, so the recipe's cached demonstrations keep their name.
#[test]
fn open_drift_moves_only_the_empty_gripper() {
    let spec = istar_core::sim::tasks::TaskSpec::new(Variant::StackPlaceLidClosed, 2);
    let (d, ok) = demos::record_with(&spec, &DemoConfig { noise: 0.0, open_noise: 0.015, ..DemoConfig::default() }).unwrap();
    assert!(ok, "the expert fails under open-gripper drift");
    let drifts = chunk_drifts(&d);
    let held: Vec<f64> = drifts.iter().filter(|c| c.1).map(|c| c.0).collect();
    let open = drifts.iter().filter(|c| !c.1).map(|c| c.0).fold(0.0, f64::max);
    assert!(!held.is_empty(), "no chunk held an object");
    let held_most = held.iter().copied().fold(0.0, f64::max);
    assert!(held_most < 0.001, "a chunk holding an object drifted {held_most} m");
    assert!(open > 0.01, "the open gripper never drifted more than {open} m");
    let (clean, ok) = demos::record_with(&spec, &DemoConfig { noise: 0.0, ..DemoConfig::default() }).unwrap();
    assert!(ok);
    let clean_most = chunk_drifts(&clean).iter().map(|c| c.0).fold(0.0, f64::max);
    assert!(clean_most < 0.001, "without drift the tool strays {clean_most} m from the clean actions");
    let json = serde_json::to_string(&DemoConfig::default()).unwrap();
    assert!(!json.contains("open_noise"), "{json}");
    let with = serde_json::to_string(&DemoConfig { open_noise: 0.015, ..DemoConfig::default() }).unwrap();
    assert!(with.contains("\"open_noise\":0.015"), "{with}");
}

/// The demonstrations cached beside a configuration are found again by a run that asks for the
/// same one, whatever its drift: compared as JSON, a drift of 0.015 m (whose number does not come
/// back from the file bit for bit) matched nothing, and every run recorded them again.
#[test]
fn cached_demonstrations_are_found_again_for_their_configuration() {
    let d = DemoConfig::default();
    for cfg in [
        d.clone(),
        DemoConfig { noise: 0.015, ..d.clone() },
        DemoConfig { open_noise: 0.015, ..d.clone() },
        DemoConfig { rot_noise: 0.1, drift_share: 0.3, ..d.clone() },
    ] {
        let text = serde_json::to_vec(&serde_json::to_value(&cfg).unwrap()).unwrap();
        let back: serde_json::Value = serde_json::from_slice(&text).unwrap();
        assert!(cfg.matches(&back), "{cfg:?} does not match its own file's {back}");
    }
    let recorded = serde_json::to_value(&d).unwrap();
    assert!(!DemoConfig { noise: 0.007, ..d.clone() }.matches(&recorded));
    assert!(!DemoConfig { open_noise: 0.015, ..d.clone() }.matches(&recorded));
    assert!(!DemoConfig { seed: 1, ..d.clone() }.matches(&recorded));
    assert!(!d.matches(&serde_json::json!({ "noise": 0.006 })), "an incomplete configuration matched");
}

fn tiny_cfg(method: Method) -> TrainConfig {
    let mut c = TrainConfig::new(method, ModelSize::Tiny, 7);
    c.steps = 6;
    c.lanes = 3;
    c.warmup = 2;
    c.log_every = 2;
    c.checkpoint_every = 3;
    c
}

#[test]
fn predicate_labels_agree_with_the_expert_and_noise_is_voted_down_and_flagged() {
    let _serial = serial();
    let demos = small_demos();
    let clean = demos::label(&demos, &mut PredicateLabeller, 1).unwrap();
    assert!(clean.report.query_accuracy > 0.85, "predicate labels vs the expert's: {:?}", clean.report);
    assert_eq!(clean.report.flagged_segments, 0);
    // Every demonstration of lid-closed Place is labelled "open" before "put".
    for (e, demo) in clean.episodes.iter().zip(&demos).filter(|(_, d)| d.spec.variant == Variant::PlaceLidClosed) {
        let labels: Vec<&str> = clean.samples[e.0..e.1].iter().map(|s| demo.texts[s.label].as_str()).collect();
        let first_put = labels.iter().position(|t| t.starts_with("put")).unwrap();
        assert!(labels[0].starts_with("open") && labels[first_put..].iter().all(|t| t.starts_with("put")), "{labels:?}");
    }
    // 30% label noise: one vote is wrong about that often; five votes mostly are not, and the
    // segments where they disagree are flagged.
    let one = demos::label(&demos, &mut NoisyLabeller::new(PredicateLabeller, 0.3, 1), 1).unwrap();
    let five = demos::label(&demos, &mut NoisyLabeller::new(PredicateLabeller, 0.3, 1), 5).unwrap();
    assert!(one.report.query_accuracy < clean.report.query_accuracy - 0.1, "{:?}", one.report);
    assert!(five.report.query_accuracy > one.report.query_accuracy, "{:?} vs {:?}", five.report, one.report);
    assert!(five.report.flagged_segments > 0);
    // Refining the flagged segments (the predicate labeller labels them again, the stand-in for
    // the paper's manual refinement) changes those segments only, and labels more of them right.
    let refined = demos::label_refined(&demos, &mut NoisyLabeller::new(PredicateLabeller, 0.3, 1), 5, 1, true).unwrap();
    assert_eq!((refined.report.refined, refined.report.flagged_segments), (five.report.flagged_segments, five.report.flagged_segments));
    assert!(refined.report.refined_fixed > refined.report.refined_broken, "{:?}", refined.report);
    assert!(refined.report.query_accuracy > five.report.query_accuracy, "{:?} vs {:?}", refined.report, five.report);
    assert_eq!((five.report.refined, five.report.refined_fixed), (0, 0), "nothing is refined unless asked");
}

#[test]
fn training_resumes_from_a_checkpoint_exactly() {
    let _serial = serial();
    let data = demos::label(&small_demos(), &mut PredicateLabeller, 1).unwrap();
    let cfg = tiny_cfg(Method::Istar);
    // Straight through.
    let a = scratch("straight");
    Trainer::new(cfg.clone(), &data, &a).unwrap().run(false, &mut |_| {}).unwrap();
    // Stopped at the checkpoint (step 3), then resumed to step 6.
    let b = scratch("resumed");
    Trainer::new(cfg.clone(), &data, &b).unwrap().run_until(false, Some(3), &mut |_| {}).unwrap();
    assert!(!b.join(FINAL_WEIGHTS).exists(), "no final weights from an interrupted run");
    let summary = Trainer::new(cfg.clone(), &data, &b).unwrap().run(true, &mut |_| {}).unwrap();
    assert_eq!(summary.steps, 6);
    // Same parameters: the same outputs, bit for bit (the files differ in parameter ids only).
    let dev = burn::tensor::Device::flex();
    let outputs = |dir: &PathBuf| {
        let m = weights::load(&dir.join(FINAL_WEIGHTS), &dev, None).unwrap();
        let out = m.step(std::slice::from_ref(&data.samples[5].input), None, StepExtras::default()).unwrap();
        match out.action {
            ActionPrediction::Chunk(t) => to_vec(t),
            _ => unreachable!(),
        }
    };
    assert_eq!(outputs(&a), outputs(&b), "resumed weights differ from an uninterrupted run");
    let log = std::fs::read_to_string(b.join("metrics.jsonl")).unwrap();
    let steps: Vec<usize> =
        log.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["step"].as_u64().unwrap() as usize).collect();
    assert_eq!(steps, vec![2, 4, 6], "one metrics line per record, none repeated");
    assert!(b.join("loss.svg").exists());
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn bad_checkpoints_configs_and_folders_are_refused_with_messages() {
    let _serial = serial();
    let data = demos::label(&small_demos()[..1], &mut PredicateLabeller, 1).unwrap();
    let cfg = tiny_cfg(Method::Goal);
    let dir = scratch("bad");
    // Resume without a checkpoint.
    let e = Trainer::new(cfg.clone(), &data, &dir).unwrap().run(true, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("no checkpoint"), "{e}");
    Trainer::new(cfg.clone(), &data, &dir).unwrap().run(false, &mut |_| {}).unwrap();
    // Another configuration on the same checkpoint.
    let mut other = cfg.clone();
    other.lr *= 2.0;
    let e = Trainer::new(other, &data, &dir).unwrap().run(true, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("another configuration"), "{e}");
    // A corrupted checkpoint.
    let w = dir.join("checkpoint").join("model.istar");
    let mut bytes = std::fs::read(&w).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xff;
    std::fs::write(&w, bytes).unwrap();
    let e = Trainer::new(cfg.clone(), &data, &dir).unwrap().run(true, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("corrupted"), "{e}");
    // A bad configuration.
    let mut bad = cfg.clone();
    bad.lr = f64::NAN;
    assert!(Trainer::new(bad, &data, &dir).is_err());
    // An output folder that cannot be written (a file stands where the folder should be).
    let file = scratch("file");
    std::fs::write(&file, b"not a folder").unwrap();
    assert!(Trainer::new(cfg, &data, &file.join("run")).is_err());
    // No half-written files are left behind.
    assert!(!dir.join("checkpoint.partial").exists() && !dir.join("model.istar.partial").exists());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&file);
}

#[test]
fn evaluation_is_repeatable_and_refuses_bad_weights() {
    let _serial = serial();
    let data = demos::label(&small_demos()[..1], &mut PredicateLabeller, 1).unwrap();
    let dir = scratch("eval");
    Trainer::new(tiny_cfg(Method::Istar), &data, &dir).unwrap().run(false, &mut |_| {}).unwrap();
    let bytes = std::fs::read(dir.join(FINAL_WEIGHTS)).unwrap();
    let cfg = EvalConfig { variants: vec![Variant::PlaceLidOpen], episodes: 2, extra_chunks: 1, threads: 2, ..EvalConfig::default() };
    let a = eval::evaluate(&bytes, &cfg, &|_, _| {}).unwrap();
    let b = eval::evaluate(&bytes, &cfg, &|_, _| {}).unwrap();
    assert_eq!(a, b, "same weights, same seeds: same episodes");
    assert_eq!(a.len(), 2);
    // A paraphrase of the variant's goal reaches the model as the same tokens: the same episodes.
    let typed = EvalConfig { prompt: Some("Place {object} in the box, please.".into()), ..cfg.clone() };
    assert_eq!(eval::evaluate(&bytes, &typed, &|_, _| {}).unwrap(), a, "a paraphrase plays as the variant's own prompt");
    let e = eval::evaluate(&bytes, &EvalConfig { prompt: Some("stack {object} on {target}".into()), ..cfg.clone() }, &|_, _| {});
    assert!(e.unwrap_err().contains("names {target}, which place-lid-open has not"));
    let e = eval::evaluate(&bytes, &EvalConfig { prompt: Some("put {object} into the fridge".into()), ..cfg.clone() }, &|_, _| {});
    assert!(e.unwrap_err().contains("unknown word 'fridge'"), "refused before any episode");
    // A literal prompt names the first scene's object; a scene without it ends with a policy
    // error, never a success.
    let task = istar_core::sim::tasks::Task::new(&istar_core::sim::tasks::TaskSpec::new(Variant::PlaceLidOpen, cfg.seed_base)).unwrap();
    let first = eval::fill_prompt("put {object} into the container", &task, &task.build().unwrap()).unwrap();
    let literal = eval::evaluate(&bytes, &EvalConfig { prompt: Some(first.clone()), episodes: 6, ..cfg.clone() }, &|_, _| {}).unwrap();
    assert_eq!(literal[0], a[0], "{first}: the first scene plays as its own prompt");
    let refused: Vec<_> = literal.iter().filter(|r| r.policy_error.is_some()).collect();
    assert!(!refused.is_empty(), "six scenes all hold {first}?");
    assert!(refused.iter().all(|r| !r.success && r.policy_error.as_ref().unwrap().contains("names no object")), "{refused:?}");
    assert!(a.iter().all(|r| r.subtask_correct.is_some()), "iSTAR's read-back is scored");
    let seeds: Vec<u64> = a.iter().map(|r| r.seed).collect();
    assert_eq!(seeds, [eval::EVAL_SEED_BASE, eval::EVAL_SEED_BASE + 1], "the first test seeds, in order");
    let validation = eval::evaluate(&bytes, &EvalConfig { seed_base: 500_000, ..cfg.clone() }, &|_, _| {}).unwrap();
    assert_eq!(validation.iter().map(|r| r.seed).collect::<Vec<_>>(), [500_000, 500_001], "validation seeds when asked");
    let solved = a.iter().filter(|r| r.success).count();
    let report = eval::report(Method::Istar, &[7], &[a]);
    let [(variant, rate)] = report.success.as_slice() else { panic!("one variant evaluated: {:?}", report.success) };
    assert_eq!((*variant, rate.k, rate.n), (Variant::PlaceLidOpen, solved, 2), "the report counts the episodes' successes");
    assert!(eval::evaluate(b"junk", &cfg, &|_, _| {}).unwrap_err().contains("not an istar-rs weight file"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn wilson_intervals_bracket_the_rate() {
    let _serial = serial();
    // The score interval at z = 1.96, worked by hand: (p + z²/2n ± z·sqrt(p(1−p)/n + z²/4n²)) / (1 + z²/n).
    let close = |r: Rate, lo: f64, hi: f64| (r.lo - lo).abs() < 1e-4 && (r.hi - hi).abs() < 1e-4;
    let r = Rate::wilson(40, 50);
    assert!(close(r, 0.66963, 0.88757) && r.rate == 0.8, "{r:?}");
    let none = Rate::wilson(0, 10);
    assert!(close(none, 0.0, 0.27753), "no successes of 10 still allows up to 28%: {none:?}");
    let all = Rate::wilson(50, 50);
    assert!(close(all, 0.92865, 1.0), "{all:?}");
}

/// Each demonstration gives five query sequences, each starting five actions after the last:
/// an off-phase query sees the world five actions later and learns the expert's next 25
/// clean actions from there.
#[test]
fn phase_shifted_sequences_start_five_actions_apart() {
    let _serial = serial();
    use istar_core::data::features::chunk_target;
    use istar_core::model::ActionTarget;
    use istar_core::robot::chunk::CHUNK_LEN;
    let demos = small_demos();
    let one = demos::label_phases(&demos, &mut PredicateLabeller, 1, 1).unwrap();
    let five = demos::label_phases(&demos, &mut PredicateLabeller, 1, demos::PHASES).unwrap();
    assert_eq!(one.episodes.len(), demos.len());
    assert_eq!(five.episodes.len(), demos.len() * demos::PHASES);
    // Phase 0 is the expert's own query sequence, unchanged.
    let (a0, e0) = five.episodes[0];
    let (b0, _) = one.episodes[0];
    assert_eq!(e0 - a0, demos[0].actions.len());
    for q in 0..e0 - a0 {
        assert_eq!(five.samples[a0 + q].input, one.samples[b0 + q].input);
    }
    let demo = &demos[0];
    let real = demo.substeps.len() / demos::PHASES;
    assert_eq!(real + demos::HOLD_QUERIES, demo.actions.len(), "one substep row per expert query");
    for j in 0..real {
        assert_eq!(demo.substeps[j * demos::PHASES], demo.observations[j], "query {j}'s own observation");
    }
    let stream: Vec<_> = demo.actions.concat();
    for k in 1..demos::PHASES {
        let (a, e) = five.episodes[k];
        assert_eq!(e - a, real + demos::HOLD_QUERIES, "phase {k}: every real query, then the hold");
        for j in [0, real / 2] {
            let s = &five.samples[a + j];
            let t = j * CHUNK_LEN + k * demos::PHASE_STRIDE;
            let ActionTarget::Chunk(target) = &s.action else { panic!("a chunk target") };
            assert_eq!(target, &chunk_target(&stream[t..t + CHUNK_LEN]), "phase {k} query {j}");
            // The world five actions on has moved (the arm is not still between queries).
            assert_ne!(s.input.proprio, five.samples[a0 + j].input.proprio, "phase {k} query {j} sees another state");
        }
    }
    // Off-phase labels follow the gripper events: the share of right labels stays high.
    assert!(five.report.query_accuracy > 0.85, "{:?}", five.report);
}

#[test]
fn a_dataset_grown_by_dagger_resumes_and_a_shrunk_one_is_refused() {
    let _serial = serial();
    let data = demos::label(&small_demos(), &mut PredicateLabeller, 1).unwrap();
    let cfg = tiny_cfg(Method::Goal);
    let dir = scratch("grown");
    let mut first = data.clone();
    first.episodes.truncate(2);
    first.samples.truncate(first.episodes[1].1);
    Trainer::new(cfg.clone(), &first, &dir).unwrap().run_until(false, Some(3), &mut |_| {}).unwrap();
    let s = Trainer::new(cfg.clone(), &data, &dir).unwrap().run(true, &mut |_| {}).unwrap();
    assert_eq!(s.steps, 6);
    let mut shrunk = data.clone();
    shrunk.episodes.truncate(1);
    shrunk.samples.truncate(shrunk.episodes[0].1);
    let e = Trainer::new(cfg, &shrunk, &dir).unwrap().run(true, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("use the same demonstrations"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn scheduled_sampling_hands_the_policy_over_to_the_projector() {
    let _serial = serial();
    let mut c = TrainConfig::new(Method::Istar, ModelSize::Small, 0);
    c.steps = 1000;
    c.scheduled_sampling = 0.5;
    assert_eq!(c.teacher_prob(0), 1.0);
    assert!((c.teacher_prob(250) - 0.5).abs() < 1e-9);
    assert_eq!(c.teacher_prob(500), 0.0);
    assert_eq!(c.teacher_prob(999), 0.0);
    c.scheduled_sampling = 0.0;
    assert_eq!(c.teacher_prob(0), 0.0, "off");
    let goal = TrainConfig { scheduled_sampling: 0.5, ..TrainConfig::new(Method::Goal, ModelSize::Small, 0) };
    assert_eq!(goal.teacher_prob(0), 0.0, "no projector, no subprompt to hand over");
    let mut bad = c.clone();
    bad.bptt = 0;
    assert!(bad.validate().is_err());
    bad.bptt = 4;
    bad.scheduled_sampling = 1.5;
    assert!(bad.validate().is_err());
}

#[test]
fn learning_rate_warms_up_then_decays_to_its_floor() {
    let _serial = serial();
    let mut c = TrainConfig::new(Method::Goal, ModelSize::Small, 0);
    c.steps = 1000;
    c.warmup = 100;
    assert!((c.lr_at(0) - c.lr / 100.0).abs() < 1e-12);
    assert!((c.lr_at(99) - c.lr).abs() < 1e-12);
    assert!((c.lr_at(550) - (c.min_lr + 0.5 * (c.lr - c.min_lr))).abs() < 1e-9, "half-way down at the middle of the decay");
    assert!((c.lr_at(1000) - c.min_lr).abs() < 1e-12);
    let mut prev = c.lr_at(100);
    for s in 101..1000 {
        assert!(c.lr_at(s) <= prev, "monotone after the warm-up");
        prev = c.lr_at(s);
    }
}

#[test]
fn seed_intervals_use_the_seeds_spread() {
    let _serial = serial();
    let m = eval::Mean::over_seeds(&[0.5, 0.7, 0.6]);
    assert!((m.mean - 0.6).abs() < 1e-12);
    assert!((m.half_width - 4.303 * 0.1 / 3f64.sqrt()).abs() < 1e-9, "{m:?}");
    assert!(eval::Mean::over_seeds(&[0.4]).half_width.is_infinite(), "one seed gives no interval");
    assert_eq!(eval::seed_range(1_000_000), "test");
    assert_eq!(eval::seed_range(500_000), "validation");
    assert_eq!(eval::seed_range(0), "training");
}

/// The oracle-subprompt diagnostic replaces what iSTAR's action policy reads, and only that:
/// the chunk changes, the read-back (what the projector said) does not; `goal` ignores it.
#[test]
fn an_oracle_subprompt_changes_what_the_policy_reads_not_what_the_projector_says() {
    let _serial = serial();
    use burn::tensor::Device;
    use istar_core::agent::ModelPolicy;
    use istar_core::data::features::{suite_config, ModelSize};
    use istar_core::model::IstarModel;
    use istar_core::robot::observation::Observation;
    use istar_core::sim::tasks::{Task, TaskSpec};
    let task = Task::new(&TaskSpec::new(Variant::PlaceLidClosed, 500_000)).unwrap();
    let world = task.build().unwrap();
    let obs = Observation::of(&world);
    for method in [Method::Istar, Method::Goal] {
        let model = IstarModel::init(&suite_config(method, ModelSize::Tiny), &Device::flex()).unwrap();
        let mut policy = ModelPolicy::new(model);
        let mut query = |oracle: bool| {
            policy.begin_task(&task, &world).unwrap();
            let truth = policy.episode_prompt().unwrap().candidates[0].0.clone();
            policy.set_oracle_subprompt(oracle.then_some(truth));
            let (decision, insight) = policy.next(&obs).unwrap();
            (decision.chunk, insight.subprompt)
        };
        let (own, own_said) = query(false);
        let (oracle, oracle_said) = query(true);
        assert_eq!(own_said, oracle_said, "{method:?}: the read-back is the projector's own");
        match method {
            Method::Istar => assert_ne!(own, oracle, "iSTAR acts on the oracle's subprompt"),
            _ => assert_eq!(own, oracle, "{method:?} has no subprompt to replace"),
        }
    }
    let cfg = EvalConfig {
        variants: vec![Variant::PlaceLidOpen],
        episodes: 1,
        extra_chunks: 1,
        threads: 1,
        oracle_subprompt: true,
        execute: 10,
        ..EvalConfig::default()
    };
    let bad = EvalConfig { execute: 0, ..cfg.clone() };
    let bytes =
        istar_core::model::weights::to_bytes(&IstarModel::init(&suite_config(Method::Istar, ModelSize::Tiny), &Device::flex()).unwrap())
            .unwrap();
    assert_eq!(eval::evaluate(&bytes, &cfg, &|_, _| {}).unwrap().len(), 1);
    assert!(eval::evaluate(&bytes, &bad, &|_, _| {}).unwrap_err().contains("execute"), "execute 0 is refused");
}

/// A learned policy that cannot answer (here: a model with fewer object slots than the scene has
/// objects) fails its episodes with the model's message, and the report counts them as failures
/// and says so, instead of taking the error for the policy's "finished".
#[test]
fn an_evaluation_reports_the_episodes_a_policy_error_ended() {
    let _serial = serial();
    use burn::tensor::Device;
    use istar_core::data::features::suite_config;
    use istar_core::model::IstarModel;
    let small = suite_config(Method::Goal, ModelSize::Tiny).with_max_objects(2);
    let bytes = weights::to_bytes(&IstarModel::init(&small, &Device::flex()).unwrap()).unwrap();
    let cfg = EvalConfig { variants: vec![Variant::PlaceLidOpen], episodes: 2, extra_chunks: 1, threads: 1, ..EvalConfig::default() };
    let results = eval::evaluate(&bytes, &cfg, &|_, _| {}).unwrap();
    assert_eq!(results.len(), 2);
    for r in &results {
        assert!(!r.success);
        let e = r.policy_error.as_deref().unwrap_or_else(|| panic!("no policy error recorded: {r:?}"));
        assert!(e.contains("object"), "the model's own message: {e}");
    }
    let report = eval::report(Method::Goal, &[0], &[results]);
    assert_eq!(report.policy_errors.episodes, 2);
    let md = eval::markdown(&[report], &cfg, "istar eval", "");
    assert!(md.contains("**Policy errors:** 2 episodes of goal"), "{md}");
}

/// Adam's learning rate: a linear warm-up to the peak, then a cosine down to `min_lr`, where it
/// stays (the runs' schedule; `--steps` stretches it).
#[test]
fn the_learning_rate_warms_up_linearly_then_decays_by_a_cosine() {
    let _serial = serial();
    let mut c = TrainConfig::new(Method::Goal, ModelSize::Tiny, 0);
    (c.steps, c.warmup, c.lr, c.min_lr) = (1100, 100, 1e-3, 2e-5);
    let near = |step: usize, want: f64| (c.lr_at(step) - want).abs() < 1e-12;
    assert!(near(0, 1e-5) && near(49, 5e-4) && near(99, 1e-3), "linear warm-up over 100 steps");
    assert!(near(100, 1e-3), "the peak right after the warm-up");
    assert!(near(600, (1e-3 + 2e-5) / 2.0), "half-way through the decay: the mean of peak and floor");
    assert!(near(1100, 2e-5) && near(5000, 2e-5), "then min_lr");
    let decay: Vec<f64> = (100..=1100).map(|s| c.lr_at(s)).collect();
    assert!(decay.windows(2).all(|w| w[1] < w[0]), "it only falls after the warm-up");
}
