//! The VIMA-style suite as a user meets it: the oracle solves every task at every level it
//! belongs to, episodes are reproducible, and the success check fails bad placements.
use istar_core::robot::observation::Observation;
use istar_core::robot::policy::PolicyError;
use istar_core::vima::episode::{Progress, VimaScene};
use istar_core::vima::prompt::MultiPrompt;
use istar_core::vima::{episodes, oracle_episode, run_vima_episode, Level, OraclePolicy, PickPlace, Split, VimaPolicy, VimaSpec, VimaTask};

/// A sample of the 100-episode measurement (`istar vima expert`): two seeded episodes of
/// every task at each level it belongs to.
#[test]
fn the_oracle_solves_every_task_on_a_sample_of_episodes() {
    let mut failures = Vec::new();
    for level in Level::ALL {
        for &task in level.tasks() {
            for spec in episodes(Split::Eval(level), task, 1000, 2).unwrap() {
                let ep = oracle_episode(&spec).unwrap();
                if !ep.success {
                    failures.push(format!("{task} {} seed {}: {:?}", level.name(), spec.seed, ep.progress));
                }
                assert!(ep.steps.len() <= ep.horizon && ep.horizon == ep.oracle_steps + 2);
            }
        }
    }
    assert!(failures.is_empty(), "oracle failed: {failures:#?}");
}

#[test]
fn the_same_seed_gives_the_same_episode_bit_for_bit() {
    let spec = VimaSpec::new(VimaTask::FollowOrder, Split::Train, 42);
    let a = serde_json::to_string(&oracle_episode(&spec).unwrap()).unwrap();
    let b = serde_json::to_string(&oracle_episode(&spec).unwrap()).unwrap();
    assert_eq!(a, b);
    let other = serde_json::to_string(&oracle_episode(&VimaSpec::new(VimaTask::FollowOrder, Split::Train, 43)).unwrap()).unwrap();
    assert_ne!(a, other);
}

/// The oracle with every placement moved 6 cm along x.
struct Offset(OraclePolicy, f32);

impl VimaPolicy for Offset {
    fn reset(&mut self, prompt: &MultiPrompt, first: &Observation, scene: VimaScene<'_>) -> Result<(), PolicyError> {
        self.0.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
        let Some(mut p) = self.0.act(obs, scene)? else { return Ok(None) };
        p.place.x += self.1;
        Ok(Some(p))
    }
}

/// The oracle turning every placement by 40°.
struct Turned(OraclePolicy);

impl VimaPolicy for Turned {
    fn reset(&mut self, prompt: &MultiPrompt, first: &Observation, scene: VimaScene<'_>) -> Result<(), PolicyError> {
        self.0.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
        let Some(mut p) = self.0.act(obs, scene)? else { return Ok(None) };
        p.place.yaw += 40f32.to_radians();
        Ok(Some(p))
    }
}

#[test]
fn a_missed_placement_is_a_failure() {
    for task in [VimaTask::Rearrange, VimaTask::VisualManipulation, VimaTask::FollowOrder] {
        let spec = VimaSpec::new(task, Split::Train, 5);
        assert!(oracle_episode(&spec).unwrap().success, "{task}: the oracle itself");
        let ep = run_vima_episode(&spec, &mut Offset(OraclePolicy::new(), -0.08), &mut |_| {}).unwrap();
        assert!(!ep.success, "{task}: placing 8 cm off counted as success");
        assert_eq!(ep.steps.len(), ep.horizon, "{task}: the episode runs to its horizon");
    }
    // A heading 40° off fails the 15° check of rotate.
    let spec = VimaSpec::new(VimaTask::Rotate, Split::Train, 5);
    let ep = run_vima_episode(&spec, &mut Turned(OraclePolicy::new()), &mut |_| {}).unwrap();
    assert!(!ep.success);
}

/// A policy that does nothing fails, and a policy that follows the wrong order fails
/// `follow_order` even though every object ends where the last image shows it.
struct Reversed {
    k: usize,
}

impl VimaPolicy for Reversed {
    fn reset(&mut self, _: &MultiPrompt, _: &Observation, _: VimaScene<'_>) -> Result<(), PolicyError> {
        self.k = 0;
        Ok(())
    }
    fn act(&mut self, _: &Observation, scene: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
        let goal = scene.task.stages.last().and_then(|last| last.goals.iter().rev().nth(self.k));
        self.k += 1;
        Ok(goal.map(|g| istar_core::vima::episode::oracle_primitive(scene.world, g)))
    }
}

#[test]
fn order_matters_and_doing_nothing_fails() {
    let spec = VimaSpec::new(VimaTask::FollowOrder, Split::Train, 9);
    let ep = run_vima_episode(&spec, &mut Reversed { k: 0 }, &mut |_| {}).unwrap();
    assert!(!ep.success && ep.progress.violated, "{:?}", ep.progress);
    struct Idle;
    impl VimaPolicy for Idle {
        fn reset(&mut self, _: &MultiPrompt, _: &Observation, _: VimaScene<'_>) -> Result<(), PolicyError> {
            Ok(())
        }
        fn act(&mut self, _: &Observation, _: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
            Ok(None)
        }
    }
    let ep = run_vima_episode(&VimaSpec::new(VimaTask::Rotate, Split::Train, 9), &mut Idle, &mut |_| {}).unwrap();
    assert!(!ep.success && ep.steps.is_empty());
    assert_eq!(ep.progress, Progress::default());
}

#[test]
fn bad_specs_are_refused_with_a_message() {
    let e = "sweep_without_touching".parse::<VimaTask>().unwrap_err().to_string();
    assert!(e.contains("unknown VIMA task") && e.contains("rotate"), "{e}");
    let e = oracle_episode(&VimaSpec::new(VimaTask::SameTexture, Split::Eval(Level::L1), 0)).unwrap_err().to_string();
    assert!(e.contains("same_texture is not part of L1"), "{e}");
    let mut s = VimaSpec::new(VimaTask::Twist, Split::Train, 0);
    s.distractors = Some(4);
    assert!(oracle_episode(&s).unwrap_err().to_string().contains("distractors = 4"));
    // A primitive that is not finite does nothing (and is not a success).
    struct Nan;
    impl VimaPolicy for Nan {
        fn reset(&mut self, _: &MultiPrompt, _: &Observation, _: VimaScene<'_>) -> Result<(), PolicyError> {
            Ok(())
        }
        fn act(&mut self, _: &Observation, _: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
            let p = istar_core::vima::TablePose { x: f32::NAN, y: 0.0, yaw: 0.0 };
            Ok(Some(PickPlace { pick: p, place: p }))
        }
    }
    let ep = run_vima_episode(&VimaSpec::new(VimaTask::Rotate, Split::Train, 1), &mut Nan, &mut |_| {}).unwrap();
    assert!(!ep.success && ep.ticks == 0);
}

/// A policy error ends a VIMA-style episode and says so: the oracle's first primitive runs,
/// then the policy fails; the episode is not a success and records the message, and nothing
/// runs after it. A policy that cannot start runs nothing at all.
#[test]
fn a_policy_error_ends_the_episode_and_is_recorded() {
    struct FailsSecond(OraclePolicy, usize);
    impl VimaPolicy for FailsSecond {
        fn reset(&mut self, prompt: &MultiPrompt, first: &Observation, scene: VimaScene<'_>) -> Result<(), PolicyError> {
            self.0.reset(prompt, first, scene)
        }
        fn act(&mut self, obs: &Observation, scene: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
            self.1 += 1;
            if self.1 == 2 {
                return Err(PolicyError("the head gave 5 bins, expected 6".into()));
            }
            self.0.act(obs, scene)
        }
    }
    let spec = VimaSpec::new(VimaTask::FollowOrder, Split::Train, 9);
    let whole = oracle_episode(&spec).unwrap();
    assert!(whole.success && whole.steps.len() > 1 && whole.error.is_none());
    let ep = run_vima_episode(&spec, &mut FailsSecond(OraclePolicy::new(), 0), &mut |_| {}).unwrap();
    assert_eq!((ep.success, ep.steps.len(), ep.error.as_deref()), (false, 1, Some("the head gave 5 bins, expected 6")));
    let json = serde_json::to_value(&ep).unwrap();
    assert_eq!(json["error"], "the head gave 5 bins, expected 6", "the record says why");
    struct CannotStart;
    impl VimaPolicy for CannotStart {
        fn reset(&mut self, _: &MultiPrompt, _: &Observation, _: VimaScene<'_>) -> Result<(), PolicyError> {
            Err(PolicyError("the task's subtask list does not fit a prompt".into()))
        }
        fn act(&mut self, _: &Observation, _: VimaScene<'_>) -> Result<Option<PickPlace>, PolicyError> {
            panic!("never asked after a failed start")
        }
    }
    let ep = run_vima_episode(&spec, &mut CannotStart, &mut |_| {}).unwrap();
    assert!(!ep.success && ep.steps.is_empty() && ep.ticks == 0 && ep.error.is_some());
}

mod learned {
    use istar_core::model::HeadKind;
    use istar_core::sim::object::{Colour, Shape};
    use istar_core::train::vima::{collect, evaluate, markdown, paper_per_task, run_table, TableConfig, ROWS};
    use istar_core::vima::input::token_shape_colour;
    use istar_core::vima::objects::seen_in_training;
    use istar_core::vima::{Level, ModelVimaPolicy, VimaTask};

    /// The reduced table the tests run: tiny models, two training tasks, a few demonstrations
    /// and steps, one episode per task of L1, VIMA's head and the first table's settings.
    fn tiny_table() -> TableConfig {
        TableConfig {
            rows: Vec::new(),
            tasks: vec![VimaTask::VisualManipulation, VimaTask::Rotate],
            demos_per_task: 3,
            eval_per_task: 1,
            levels: vec![Level::L1],
            steps: 4,
            lanes: 4,
            lr: 1e-3,
            data_seed: 0,
            train_seed: 0,
            tiny: true,
            threads: 2,
            bin_sigma: 0.0,
            weight_decay: 0.0,
            pointer: false,
            w_pad: 0.0,
            eval_seed: None,
        }
    }

    /// L3's shapes and colours and L2's combinations never reach a training sample, neither as
    /// a scene object nor as an object the prompt shows; L4's templates cannot be trained on.
    #[test]
    fn training_data_never_shows_a_held_out_object_or_template() {
        let (data, _failed) = collect(&VimaTask::SEEN, 2, 11, 2, HeadKind::Primitive).unwrap();
        assert!(data.episodes.len() >= 22, "{} of 24 demonstrations", data.episodes.len());
        let mut seen: Vec<(Shape, Colour)> = Vec::new();
        for s in &data.samples {
            for f in &s.input.objects {
                let (shape, colour) = token_shape_colour(f).expect("every token shows a shape and a colour");
                assert!(seen_in_training(shape, colour), "training shows the held-out {colour:?} {shape:?}");
                seen.push((shape, colour));
            }
            // The labels: a subtask of at most S tokens about a scene object (the one picked).
            assert!(!s.subprompt.is_empty() && s.subprompt.len() <= 4);
            assert!(s.node < s.input.objects.len());
            let istar_core::model::ActionTarget::Bins(bins) = &s.action else { panic!("a VIMA sample with a chunk target") };
            assert_eq!(bins.len(), 6);
        }
        assert!(seen.len() > 100);
        for t in VimaTask::HELD_OUT {
            let e = collect(&[t], 1, 0, 1, HeadKind::Primitive).unwrap_err();
            assert!(e.contains("held-out"), "{e}");
        }
    }

    /// The reduced version of `istar vima table`: every row of the paper's Table 1 and the
    /// Enc-Dec projector, tiny models, two training tasks, a few demonstrations; evaluated on
    /// every task of L1 and L4. A second run reads every row back instead of training again.
    #[test]
    fn the_table_trains_every_row_and_reports_every_level_and_task() {
        let out = std::env::temp_dir().join(format!("istar-vima-table-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let cfg = TableConfig { rows: ROWS.iter().map(|r| r.id.to_string()).collect(), levels: vec![Level::L1, Level::L4], ..tiny_table() };
        let mut log = Vec::new();
        let rep = run_table(&cfg, &out, &mut |row, what| log.push(format!("{row}: {what}"))).unwrap();
        assert_eq!(rep.rows.len(), ROWS.len());
        for (r, row) in rep.rows.iter().zip(ROWS) {
            assert_eq!(r.id, row.id);
            assert_eq!(r.episodes.len(), 12 + 3, "{}: one episode per task of L1 and L4", r.id);
            assert!(r.episodes.iter().all(|e| e.error.is_none() && e.steps <= e.horizon), "{}: {:?}", r.id, r.episodes);
            assert!(out.join(row.id).join("model.istar").exists());
            assert_eq!(r.level(Level::L2).n, 0);
        }
        let md = markdown(&rep, "istar vima table ...");
        // The build that made a table is in its JSON, and a debug build's table says so.
        assert!(["debug", "release"].contains(&rep.build.as_str()), "build: {}", rep.build);
        assert_eq!(md.contains("made by a debug build"), rep.build == "debug");
        for needle in [
            "| VIMA-Small (goal) |",
            "| iSTAR (Enc-Dec) |",
            "## L1 per task",
            "## L4 per task",
            "Enc vs Enc-Dec",
            "ours / paper",
            "## Failure modes",
            "paper: VIMA-Small / iSTAR",
            "| novel_adj_and_noun |",
            "| pick_in_order_then_restore |",
        ] {
            assert!(md.contains(needle), "the report lacks {needle:?}:\n{md}");
        }
        let json = rep.summary();
        assert_eq!(json["rows"].as_array().unwrap().len(), ROWS.len());
        assert_eq!(json["rows"][7]["id"], "istar-encdec");
        assert_eq!(json["rows"][0]["tasks"].as_array().unwrap().len(), 12 + 3);
        assert_eq!(json["rows"][0]["levels"][0]["success"]["n"], 12);
        // The paper's appendix numbers sit beside ours (twist at L1: 9% VIMA-Small, 23% iSTAR).
        assert_eq!(paper_per_task(Level::L1, VimaTask::Twist), Some([9.0, 23.0]));
        assert_eq!(paper_per_task(Level::L4, VimaTask::FollowMotion), Some([0.0, 6.0]));
        assert_eq!(paper_per_task(Level::L2, VimaTask::FollowMotion), None);
        // The Enc-Dec diagnostic: teacher-forced with the oracle's next subtask, it still acts.
        let w = std::fs::read(out.join("istar-encdec").join("model.istar")).unwrap();
        let forced = evaluate(&w, &[Level::L1], Some(&[VimaTask::Rotate]), 2, 0, 1, true, &|_, _| {}).unwrap();
        assert_eq!(forced.len(), 2);
        assert!(forced.iter().all(|e| e.error.is_none() && e.subtask_correct.is_some()), "{forced:?}");
        // Resumes: every row is read back, with the same episodes.
        let mut again = Vec::new();
        let rep2 = run_table(&cfg, &out, &mut |row, what| again.push(format!("{row}: {what}"))).unwrap();
        assert!(again.iter().filter(|l| l.contains("read back")).count() == ROWS.len(), "{again:?}");
        for (a, b) in rep.rows.iter().zip(&rep2.rows) {
            assert_eq!((&a.id, a.params, &a.episodes), (&b.id, b.params, &b.episodes));
        }
        let _ = std::fs::remove_dir_all(&out);
    }

    /// The pointer head (a documented deviation from VIMA's): its demonstrations point at object
    /// tokens (the pick at a scene object), and a table of it trains and plays every episode,
    /// its report naming the head.
    #[test]
    fn the_pointer_head_points_at_tokens_and_its_table_plays() {
        let (data, _) = collect(&VimaTask::SEEN, 1, 11, 2, HeadKind::Pointer).unwrap();
        for s in &data.samples {
            let istar_core::model::ActionTarget::Bins(parts) = &s.action else { panic!("a VIMA sample with a chunk target") };
            assert_eq!(parts.len(), 8, "per pose: token, two offsets, heading");
            assert!((parts[0] as usize) < s.input.objects.len() && (parts[4] as usize) < s.input.objects.len(), "{parts:?}");
        }
        let out = std::env::temp_dir().join(format!("istar-vima-pointer-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let cfg = TableConfig {
            rows: vec!["vima-small".into(), "istar".into()],
            tasks: vec![VimaTask::VisualManipulation, VimaTask::Rearrange],
            bin_sigma: 1.0,
            pointer: true,
            w_pad: 1.0,
            eval_seed: Some(500_000),
            ..tiny_table()
        };
        let rep = run_table(&cfg, &out, &mut |_, _| {}).unwrap();
        for r in &rep.rows {
            assert_eq!(r.episodes.len(), 12, "{}: one episode per task of L1", r.id);
            assert!(r.episodes.iter().all(|e| e.error.is_none()), "{}: {:?}", r.id, r.episodes);
        }
        assert!(markdown(&rep, "istar vima table --head pointer").contains("the pointer head"));
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn a_weight_file_of_the_other_suite_or_a_broken_one_is_refused() {
        let dev = burn::tensor::Device::flex();
        let real_world = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../weights/goal-small.istar")).unwrap();
        let e = ModelVimaPolicy::from_bytes(&real_world, &dev).err().unwrap();
        assert!(e.contains("not trained on the VIMA-style suite"), "{e}");
        assert!(ModelVimaPolicy::from_bytes(b"not a weight file", &dev).is_err());
        let bad = TableConfig {
            rows: vec!["vima-huge".into()],
            tasks: vec![VimaTask::Rotate],
            demos_per_task: 1,
            steps: 1,
            lanes: 1,
            threads: 1,
            ..tiny_table()
        };
        assert!(bad.validate().unwrap_err().contains("unknown row 'vima-huge'"));
        let held = TableConfig { rows: vec!["istar".into()], tasks: vec![VimaTask::FollowMotion], ..bad };
        assert!(held.validate().unwrap_err().contains("held-out"));
    }
}
