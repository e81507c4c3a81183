//! The VIMA-style suite as a user meets it: the oracle solves every task at every level it
//! belongs to, episodes are reproducible, and the success check fails bad placements.
use istar_core::sim::observation::Observation;
use istar_core::sim::World;
use istar_core::vima::episode::Progress;
use istar_core::vima::{
    episodes, oracle_episode, run_vima_episode, Level, OraclePolicy, PickPlace, Split, VimaInstance, VimaPolicy,
    VimaSpec, VimaTask,
};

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
    fn reset(&mut self, task: &VimaInstance, world: &World) {
        self.0.reset(task, world)
    }
    fn act(&mut self, obs: &Observation, world: &World) -> Option<PickPlace> {
        let mut p = self.0.act(obs, world)?;
        p.place.x += self.1;
        Some(p)
    }
}

/// The oracle turning every placement by 40°.
struct Turned(OraclePolicy);

impl VimaPolicy for Turned {
    fn reset(&mut self, task: &VimaInstance, world: &World) {
        self.0.reset(task, world)
    }
    fn act(&mut self, obs: &Observation, world: &World) -> Option<PickPlace> {
        let mut p = self.0.act(obs, world)?;
        p.place.yaw += 40f32.to_radians();
        Some(p)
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
    task: Option<VimaInstance>,
    k: usize,
}

impl VimaPolicy for Reversed {
    fn reset(&mut self, task: &VimaInstance, _: &World) {
        self.task = Some(task.clone());
        self.k = 0;
    }
    fn act(&mut self, _: &Observation, world: &World) -> Option<PickPlace> {
        let task = self.task.as_ref()?;
        let last = task.stages.last()?;
        let goal = last.goals.iter().rev().nth(self.k)?;
        self.k += 1;
        Some(istar_core::vima::episode::oracle_primitive(world, goal))
    }
}

#[test]
fn order_matters_and_doing_nothing_fails() {
    let spec = VimaSpec::new(VimaTask::FollowOrder, Split::Train, 9);
    let ep = run_vima_episode(&spec, &mut Reversed { task: None, k: 0 }, &mut |_| {}).unwrap();
    assert!(!ep.success && ep.progress.violated, "{:?}", ep.progress);
    struct Idle;
    impl VimaPolicy for Idle {
        fn reset(&mut self, _: &VimaInstance, _: &World) {}
        fn act(&mut self, _: &Observation, _: &World) -> Option<PickPlace> {
            None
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
        fn reset(&mut self, _: &VimaInstance, _: &World) {}
        fn act(&mut self, _: &Observation, _: &World) -> Option<PickPlace> {
            let p = istar_core::vima::TablePose { x: f32::NAN, y: 0.0, yaw: 0.0 };
            Some(PickPlace { pick: p, place: p })
        }
    }
    let ep = run_vima_episode(&VimaSpec::new(VimaTask::Rotate, Split::Train, 1), &mut Nan, &mut |_| {}).unwrap();
    assert!(!ep.success && ep.ticks == 0);
}
