//! DAgger's corrective labeller: the expert re-plans from any state a policy can reach and
//! still solves the task, and a policy's rollout becomes training samples labelled by it.
use istar_core::data::demos::Dataset;
use istar_core::data::features::chunk_target;
use istar_core::model::ActionTarget;
use istar_core::robot::chunk::{Action, ActionChunk, CHUNK_LEN};
use istar_core::robot::observation::Observation;
use istar_core::sim::episode::{run_episode, Decision, EpisodeConfig, ExpertPolicy, Policy, PolicyError, SimScene};
use istar_core::sim::expert::{Expert, Relabeller};
use istar_core::sim::predicates as pred;
use istar_core::sim::tasks::{SubtaskKind, Task, TaskSpec, Variant};
use istar_core::sim::world::tilt_from_down;
use istar_core::sim::World;
use istar_core::train::dagger;

/// Plays the expert until `reached(task, world)` holds at a query, executes `perturb` (if
/// any) once, then hands over to a [`Relabeller`] built from that state: the episode must
/// still succeed.
struct Handover<F: Fn(&Task, &World) -> bool> {
    expert: ExpertPolicy,
    task: Option<Task>,
    reached: F,
    perturb: Option<fn(&World) -> ActionChunk>,
    relabeller: Option<Relabeller>,
    /// Whether the state was reached, and the plan the fresh expert made there.
    handed_over: bool,
    plan_there: Vec<SubtaskKind>,
    /// The tool's tilt from pointing straight down (radians) at each query after the hand-over.
    tilts: Vec<f64>,
}

impl<F: Fn(&Task, &World) -> bool> Policy<SimScene> for Handover<F> {
    fn reset(&mut self, prompt: &str, first: &Observation, scene: &SimScene) -> Result<(), PolicyError> {
        self.task = Some(scene.task().clone());
        self.expert.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: &SimScene) -> Result<Option<Decision>, PolicyError> {
        let world = scene.world();
        let task = self.task.clone().ok_or_else(|| PolicyError("not reset".into()))?;
        if !self.handed_over && (self.reached)(&task, world) {
            self.handed_over = true;
            self.plan_there = Expert::from_state(&task, world).plan().iter().map(|s| s.kind).collect();
            if let Some(p) = self.perturb {
                return Ok(Some(Decision { chunk: p(world), labels: None }));
            }
        }
        if !self.handed_over {
            return self.expert.act(obs, scene);
        }
        self.tilts.push(tilt_from_down(&world.commanded().rot));
        let r = self.relabeller.get_or_insert_with(|| Relabeller::new(&task, world));
        Ok(Some(Decision { chunk: r.label(world).0, labels: None }))
    }
}

fn hand_over<F: Fn(&Task, &World) -> bool>(
    variant: Variant,
    seed: u64,
    reached: F,
    perturb: Option<fn(&World) -> ActionChunk>,
) -> Vec<SubtaskKind> {
    hand_over_tilts(variant, seed, reached, perturb).0
}

/// [`hand_over`], and the tool's tilt at each query after the hand-over.
fn hand_over_tilts<F: Fn(&Task, &World) -> bool>(
    variant: Variant,
    seed: u64,
    reached: F,
    perturb: Option<fn(&World) -> ActionChunk>,
) -> (Vec<SubtaskKind>, Vec<f64>) {
    let mut p = Handover {
        expert: ExpertPolicy::new(),
        task: None,
        reached,
        perturb,
        relabeller: None,
        handed_over: false,
        plan_there: Vec::new(),
        tilts: Vec::new(),
    };
    let cfg = EpisodeConfig { max_chunks: 90, stop_on_success: true, ..EpisodeConfig::default() };
    let ep = run_episode(&TaskSpec::new(variant, seed), &mut p, &cfg, &mut |_, _| {}).unwrap();
    assert!(p.handed_over, "{variant} seed {seed}: the state was never reached");
    assert!(ep.success, "{variant} seed {seed}: the re-planned expert failed from the state (plan there {:?})", p.plan_there);
    (p.plan_there, p.tilts)
}

fn object(task: &Task) -> istar_core::sim::ObjectId {
    task.object.expect("the task has an object")
}

#[test]
fn expert_replans_holding_the_object_already() {
    for seed in [0, 1] {
        let plan = hand_over(Variant::PlaceLidOpen, seed, |t, w| w.grasped() == Some(object(t)), None);
        assert!(matches!(plan.as_slice(), [SubtaskKind::Place { .. }]), "{plan:?}");
    }
}

#[test]
fn expert_replans_with_the_lid_half_open_in_hand() {
    // In hand, swung part of the way (the lid counts as open from 1 rad).
    let half_open = |t: &Task, w: &World| t.lid.is_some() && w.grasped() == t.lid && w.lid_angle().is_some_and(|a| a > 0.3 && a < 0.9);
    let plan = hand_over(Variant::PlaceLidClosed, 2, half_open, None);
    assert!(matches!(plan.first(), Some(SubtaskKind::OpenLid)), "{plan:?}");
}

/// Opens the gripper where it is: whatever it holds drops.
fn let_go(_: &World) -> ActionChunk {
    ActionChunk::new(vec![Action { dpos: [0.0; 3], drot: [0.0; 3], gripper: 0.0 }; CHUNK_LEN]).expect("a whole chunk")
}

#[test]
fn expert_replans_after_the_block_is_dropped_beside_the_container() {
    // Dropped while carried at full height, before it is above the container.
    let carried =
        |t: &Task, w: &World| w.grasped() == Some(object(t)) && pred::lift(w, object(t)) > 0.08 && !pred::in_container(w, object(t));
    let plan = hand_over(Variant::PlaceLidOpen, 4, carried, Some(let_go));
    assert!(matches!(plan.as_slice(), [SubtaskKind::Place { .. }]), "{plan:?}");
}

/// How far an object's up axis leans from vertical, radians.
fn tilt(w: &World, id: istar_core::sim::ObjectId) -> f32 {
    let obs = Observation::of(w);
    let t = obs.overhead.iter().find(|t| t.slot == id.0).expect("the object is seen");
    let [x, y, _, _] = t.orientation;
    (1.0 - 2.0 * (x * x + y * y)).clamp(-1.0, 1.0).acos()
}

/// Turns the tool 0.8 rad about the base's x axis over one chunk, the gripper as it is: the
/// tilt a learned policy's small rotation errors add up to over a few chunks.
fn tilt_the_tool(w: &World) -> ActionChunk {
    let a = Action { dpos: [0.0; 3], drot: [0.8 / CHUNK_LEN as f32, 0.0, 0.0], gripper: w.gripper().command };
    ActionChunk::new(vec![a; CHUNK_LEN]).expect("a whole chunk")
}

#[test]
fn expert_replans_with_the_tool_tilted() {
    // Carrying the block with the tool turned: the expert lifts, carries and places it with
    // the tool brought upright, not at the tilt it found.
    let carried = |t: &Task, w: &World| w.grasped() == Some(object(t)) && pred::lift(w, object(t)) > 0.08;
    for seed in [0, 3] {
        let (plan, tilts) = hand_over_tilts(Variant::PlaceLidOpen, seed, carried, Some(tilt_the_tool));
        assert!(matches!(plan.as_slice(), [SubtaskKind::Place { .. }]), "{plan:?}");
        assert!(tilts[0] > 0.7, "seed {seed}: the tool was tilted ({:.2} rad)", tilts[0]);
        let last = *tilts.last().unwrap();
        assert!(last < 0.05, "seed {seed}: the tool still leans {last:.2} rad at the end (tilts {tilts:.2?})");
    }
    // The block stacked, the fingers open, the tool turned: the lid is still opened and the
    // stack put in.
    let stacked = |t: &Task, w: &World| {
        t.lid.is_some() && w.grasped().is_none() && pred::on_top(w, object(t), t.target.expect("a base")) && pred::lid_closed(w)
    };
    let (plan, tilts) = hand_over_tilts(Variant::StackPlaceLidClosed, 1, stacked, Some(tilt_the_tool));
    assert!(matches!(plan.first(), Some(SubtaskKind::OpenLid)), "{plan:?}");
    assert!(tilts[0] > 0.7 && *tilts.last().unwrap() < 0.05, "tilts {tilts:.2?}");
}

#[test]
fn expert_replans_with_the_liquid_partly_poured() {
    // The cup in hand and tipped over its rim, the liquid running.
    let pouring = |t: &Task, w: &World| {
        let from = object(t);
        w.grasped() == Some(from) && tilt(w, from) > 1.0 && pred::liquid_fraction(w, t.target.expect("a target")) < 0.8
    };
    let plan = hand_over(Variant::PourCupToCup, 0, pouring, None);
    assert!(matches!(plan.as_slice(), [SubtaskKind::Pour { .. }]), "{plan:?}");
}

#[test]
fn expert_replans_past_the_subtasks_already_done() {
    // Place and close, the block already in: only closing the lid is left.
    let placed = |t: &Task, w: &World| pred::in_container(w, object(t)) && w.grasped().is_none();
    let plan = hand_over(Variant::PlaceAndClose, 1, placed, None);
    assert_eq!(plan.len(), 1, "{plan:?}");
    assert!(matches!(plan[0], SubtaskKind::CloseLid), "{plan:?}");
}

#[test]
fn expert_replans_a_horizon_task_with_one_object_in_and_the_next_dropped() {
    // horizon-4 puts two to four objects in: the first is in, the second falls while carried.
    let second_carried = |t: &Task, w: &World| {
        let (a, b) = (t.placed[0], t.placed[1]);
        pred::in_container(w, a) && w.grasped() == Some(b) && pred::lift(w, b) > 0.08 && !pred::in_container(w, b)
    };
    for seed in [0, 1] {
        let task = Task::new(&TaskSpec::new(Variant::Horizon4, seed)).unwrap();
        let shape = task.horizon.unwrap();
        let plan = hand_over(Variant::Horizon4, seed, second_carried, Some(let_go));
        let puts: Vec<_> = plan.iter().filter_map(|k| if let SubtaskKind::Place { object } = k { Some(*object) } else { None }).collect();
        assert_eq!(puts, task.placed[1..].to_vec(), "seed {seed}: {plan:?}");
        assert_eq!(plan.last().is_some_and(|k| matches!(k, SubtaskKind::CloseLid)), shape.close, "seed {seed}: {plan:?}");
        assert!(!plan.iter().any(|k| matches!(k, SubtaskKind::OpenLid)), "seed {seed}: the lid is open by then: {plan:?}");
    }
}

/// A policy's rollout is labelled with the expert's chunks from the states the policy
/// reached, not with what the policy did, and becomes one training episode.
#[test]
fn rollouts_are_labelled_by_the_expert_and_join_the_dataset() {
    let weights = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../weights/goal-small.istar")).unwrap();
    let rolled = dagger::rollouts(&weights, &[(Variant::PlaceLidClosed, 1)], 0, 2).unwrap();
    assert_eq!(rolled.len(), 1);
    let r = &rolled[0];
    assert_eq!(r.spec.seed, dagger::dagger_seed(0, 0));
    assert!(r.spec.seed >= 200_000 && r.spec.seed < 500_000, "DAgger plays training seeds");
    assert!(!r.queries.is_empty());
    // The first label is the expert's own first chunk from the initial state: open the lid.
    let task = Task::new(&r.spec).unwrap();
    let world = task.build().unwrap();
    let mut expert = Expert::new(&task, &world);
    let (first, _) = expert.act(&world).unwrap();
    assert_eq!(r.queries[0].actions, first.actions().to_vec());
    let vocab = task.vocabulary();
    assert!(matches!(vocab[r.queries[0].subtask].kind, SubtaskKind::OpenLid));

    let mut ds = Dataset::default();
    dagger::append(&mut ds, &rolled).unwrap();
    assert_eq!(ds.episodes, vec![(0, r.queries.len())]);
    let ActionTarget::Chunk(t) = &ds.samples[0].action else { panic!("a chunk target") };
    assert_eq!(t, &chunk_target(&r.queries[0].actions));
}

#[test]
fn dagger_rounds_are_spread_over_the_run() {
    assert_eq!(dagger::round_steps(9000, 2), vec![3000, 6000]);
    assert_eq!(dagger::round_steps(100, 0), Vec::<usize>::new());
    assert_eq!(dagger::round_steps(2, 2), vec![1], "a round needs a step of training before it");
    assert_ne!(dagger::dagger_seed(1, 0), dagger::dagger_seed(0, 0));
}

/// `--dagger-episodes 30,stack-place-lid-closed=90`: a number for every trained variant, then
/// more for the ones named; a variant not trained, a bad number and a count past a round's
/// seeds are refused with the flag's name.
#[test]
fn dagger_episodes_take_a_base_and_per_variant_overrides() {
    let trained = [Variant::PlaceLidClosed, Variant::StackPlaceLidClosed];
    assert_eq!(
        dagger::episodes_from_spec("30,stack-place-lid-closed=90", &trained).unwrap(),
        vec![(Variant::PlaceLidClosed, 30), (Variant::StackPlaceLidClosed, 90)]
    );
    assert_eq!(dagger::episodes_from_spec("5", &trained).unwrap(), vec![(Variant::PlaceLidClosed, 5), (Variant::StackPlaceLidClosed, 5)]);
    for (bad, says) in [
        ("", "must start with a number"),
        ("30,stack=4", "not one of the variants trained"),
        ("30,stak=4", "unknown task variant"),
        ("30,place-lid-closed", "is not VARIANT=N"),
        ("30,place-lid-closed=x", "is not a number"),
        ("20000", "at most 10000"),
    ] {
        let e = dagger::episodes_from_spec(bad, &trained).unwrap_err();
        assert!(e.starts_with("--dagger-episodes") && e.contains(says), "{bad}: {e}");
    }
}
