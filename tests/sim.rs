//! The simulator, the task suite and the scripted expert, as a user meets them.
use istar_core::robot::chunk::{CHUNK_LEN, SUBSTEPS};
use istar_core::robot::observation::Observation;
use istar_core::robot::policy::Scene;
use istar_core::sim::episode::{run_episode, Ended, EpisodeConfig, ExpertPolicy, PolicyError, SimScene};
use istar_core::sim::tasks::{
    held_out, HorizonShape, ObjectName, Relation, SubtaskKind, Task, TaskError, TaskSpec, Variant, RELATIONAL_SHAPES,
};
use istar_core::sim::Shape;
use istar_tests::expert_episode;

/// A sample of the 100-episode measurement (`istar sim expert`): the expert solves
/// every variant on every sampled seed.
#[test]
fn expert_solves_every_variant_on_a_sample_of_seeds() {
    let mut failures = Vec::new();
    for v in Variant::ALL {
        for seed in [1000, 1001, 1002] {
            let ep = expert_episode(&TaskSpec::new(v, seed));
            if !ep.success {
                failures.push(format!("{v} seed {seed}: plan {:?}", ep.plan));
            }
        }
    }
    assert!(failures.is_empty(), "expert failed: {failures:#?}");
}

/// The horizon family (Proposition 1's sweep): `horizon-T` needs exactly T subtasks; its
/// prompt names the objects and the closing but never the opening, which the lid decides; every
/// make-up of T is drawn; and the expert solves it, several objects sharing the container.
#[test]
fn horizon_tasks_need_t_subtasks_and_the_expert_solves_them() {
    let mut failures = Vec::new();
    for (i, v) in Variant::HORIZON.iter().copied().enumerate() {
        let t = i + 1;
        assert_eq!(v.horizon(), Some(t));
        assert_eq!(v.name().parse::<Variant>(), Ok(v));
        let mut drawn = std::collections::BTreeSet::new();
        for seed in 0..40 {
            let task = Task::new(&TaskSpec::new(v, seed)).unwrap();
            let world = task.build().unwrap();
            let shape = task.horizon.expect("a horizon task knows its make-up");
            drawn.insert((shape.lid_closed, shape.objects, shape.close));
            assert_eq!((shape.subtasks(), task.plan(&world).len(), task.placed.len()), (t, t, shape.objects), "{v} seed {seed}");
            let prompt = task.prompt.text(&world);
            assert!(prompt.starts_with("put the ") && !prompt.contains("open"), "{v} seed {seed}: {prompt}");
            assert_eq!(prompt.contains("and close the lid"), shape.close, "{v} seed {seed}: {prompt}");
            assert_eq!(task.plan(&world).first().map(|s| s.kind) == Some(SubtaskKind::OpenLid), shape.lid_closed);
        }
        assert_eq!(drawn.len(), HorizonShape::all_of(t).len(), "{v}: make-ups drawn {drawn:?}");
        for seed in [1000, 1001] {
            let ep = expert_episode(&TaskSpec::new(v, seed));
            if !ep.success || ep.progress != Some((t as u32, t as u32)) {
                failures.push(format!("{v} seed {seed}: plan {:?}, progress {:?}", ep.plan, ep.progress));
            }
        }
    }
    assert!(failures.is_empty(), "expert failed: {failures:#?}");
    assert_eq!(expert_episode(&TaskSpec::new(Variant::PlaceLidClosed, 0)).progress, None, "the suite has its staged score instead");
    // Cut short, horizon-6 (open, four puts, close) gets credit for what it did.
    let spec = TaskSpec::new(Variant::Horizon6, 1000);
    let cfg = EpisodeConfig { max_chunks: 24, ..EpisodeConfig::for_variant(Variant::Horizon6) };
    let cut = run_episode(&spec, &mut ExpertPolicy::new(), &cfg, &mut |_, _| {}).unwrap();
    assert!(!cut.success && cut.monitor.lid_opened, "{:?}", cut.monitor);
    assert!(matches!(cut.progress, Some((done, 6)) if (2..6).contains(&done)), "opened and one or more in: {:?}", cut.progress);
    let mut named = TaskSpec::new(Variant::Horizon3, 0);
    named.object = Some("red cube".parse().unwrap());
    assert!(matches!(Task::new(&named), Err(TaskError::Unsatisfiable(m)) if m.contains("takes no object names")));
}

/// The relational family (the low-information regime): the goal says which objects go in by a
/// relation ("every red object", "the objects that are not cylinders"), the scene holds objects
/// it leaves out, and the plan puts in exactly those it picks, after an "open" where the lid is
/// closed. The trained variants never show a held-out colour × shape pair; their twins always
/// move one. The expert solves them, and putting in an object the relation leaves is a failure.
#[test]
fn relational_tasks_pick_their_objects_by_the_relation_and_the_expert_solves_them() {
    for c in istar_core::sim::object::Colour::OBJECT {
        let held: Vec<_> = RELATIONAL_SHAPES.iter().filter(|s| held_out(c, **s)).collect();
        assert!(held.len() < RELATIONAL_SHAPES.len(), "{c:?} keeps a shape seen in training");
    }
    let mut failures = Vec::new();
    for v in Variant::RELATIONAL {
        assert_eq!(v.name().parse::<Variant>(), Ok(v));
        assert_eq!(v.family(), "Relational");
        let (mut lids, mut counts) = (std::collections::BTreeSet::new(), std::collections::BTreeSet::new());
        for seed in 0..60 {
            let task = Task::new(&TaskSpec::new(v, seed)).unwrap();
            let world = task.build().unwrap();
            let relation = task.relation.expect("a relational task has its relation");
            let prompt = task.prompt.text(&world);
            let wanted = match relation {
                Relation::Colour { colour } => format!("put every {} object into the container", colour.adjective()),
                Relation::NotShape { shape } => format!("put the objects that are not {}s into the container", shape.noun()),
            };
            assert_eq!(prompt, wanted, "{v} seed {seed}");
            let objects: Vec<_> = task.scene.objects.iter().map(|(d, _)| (d.shape, d.colour)).collect();
            let picked: Vec<usize> = (0..objects.len()).filter(|&i| relation.holds(objects[i].0, objects[i].1)).collect();
            let placed: Vec<usize> = task.placed.iter().map(|o| o.0 as usize).collect();
            assert_eq!(placed, picked, "{v} seed {seed}: {prompt}, objects {objects:?}");
            assert!(!task.left_out().is_empty() && (1..=3).contains(&placed.len()), "{v} seed {seed}: {objects:?}");
            let names: std::collections::BTreeSet<_> = objects.iter().collect();
            assert_eq!(names.len(), objects.len(), "{v} seed {seed}: every object has its own name");
            let unseen = placed.iter().filter(|&&i| held_out(objects[i].1, objects[i].0)).count();
            if v.held_out() {
                assert!(unseen >= 1, "{v} seed {seed}: {objects:?}");
            } else {
                assert!(objects.iter().all(|(s, c)| !held_out(*c, *s)), "{v} seed {seed}: {objects:?}");
            }
            let plan = task.plan(&world);
            let shape = task.horizon.unwrap();
            assert_eq!(plan.len(), shape.subtasks(), "{v} seed {seed}");
            assert_eq!(plan.first().map(|s| s.kind) == Some(SubtaskKind::OpenLid), shape.lid_closed);
            let puts: Vec<usize> = plan
                .iter()
                .filter_map(|s| if let SubtaskKind::Place { object } = s.kind { Some(object.0 as usize) } else { None })
                .collect();
            assert_eq!(puts, placed);
            // Reading back means choosing among a "put" for every object, the left-out ones too.
            let candidates = task.vocabulary().iter().filter(|s| matches!(s.kind, SubtaskKind::Place { .. })).count();
            assert_eq!(candidates, objects.len());
            lids.insert(shape.lid_closed);
            counts.insert(placed.len());
        }
        assert_eq!(lids.len(), 2, "{v}: both lid states drawn");
        assert!(counts.len() >= 2, "{v}: several object counts drawn: {counts:?}");
        for seed in [1000, 1001, 1002] {
            let ep = expert_episode(&TaskSpec::new(v, seed));
            let t = Task::new(&TaskSpec::new(v, seed)).unwrap().horizon.unwrap().subtasks() as u32;
            if !ep.success || ep.progress != Some((t, t)) {
                failures.push(format!("{v} seed {seed}: plan {:?}, progress {:?}", ep.plan, ep.progress));
            }
        }
    }
    assert!(failures.is_empty(), "expert failed: {failures:#?}");
    // An object the relation leaves out, put in, fails the goal: the expert's final world for a
    // scene whose first object to move is, for a task that thinks otherwise, one to leave.
    let spec = (0..).map(|s| TaskSpec::new(Variant::NotShape, s)).find(|s| Task::new(s).unwrap().placed.len() >= 2).unwrap();
    let task = Task::new(&spec).unwrap();
    let mut other = task.clone();
    other.placed.remove(0);
    let mut ends = (false, true);
    let cfg = EpisodeConfig::for_variant(spec.variant);
    run_episode(&spec, &mut ExpertPolicy::new(), &cfg, &mut |w, _| ends = (task.success(w), other.success(w))).unwrap();
    assert_eq!(ends, (true, false), "the expert's end succeeds, and fails where one of its objects was to be left out");
    let mut named = TaskSpec::new(Variant::EveryColour, 0);
    named.object = Some("red cube".parse().unwrap());
    assert!(matches!(Task::new(&named), Err(TaskError::Unsatisfiable(m)) if m.contains("takes no object names")));
}

#[test]
fn staged_score_is_full_for_expert_place_episodes() {
    for v in [Variant::PlaceLidClosed, Variant::PlaceLidOpen, Variant::StackPlaceLidClosed] {
        let ep = expert_episode(&TaskSpec::new(v, 3));
        assert!(ep.success, "{v}");
        assert_eq!(ep.score.total(), 100, "{v}: {:?} {:?}", ep.score, ep.monitor);
        assert_eq!(ep.monitor.redundant_opens, 0);
    }
}

#[test]
fn same_seed_gives_the_same_episode_bit_for_bit() {
    let spec = TaskSpec::new(Variant::StackPlaceLidClosed, 42);
    let a = serde_json::to_string(&expert_episode(&spec)).unwrap();
    let b = serde_json::to_string(&expert_episode(&spec)).unwrap();
    assert_eq!(a, b);
    let other = serde_json::to_string(&expert_episode(&TaskSpec::new(Variant::StackPlaceLidClosed, 43))).unwrap();
    assert_ne!(a, other, "different seeds should give different scenes");
}

#[test]
fn the_lid_state_changes_the_subtasks_for_the_same_goal_prompt() {
    for seed in 0..4 {
        let closed = expert_episode(&TaskSpec::new(Variant::PlaceLidClosed, seed));
        let open = expert_episode(&TaskSpec::new(Variant::PlaceLidOpen, seed));
        assert!(closed.prompt.starts_with("put the ") && closed.prompt.ends_with(" into the container"));
        assert!(open.prompt.starts_with("put the ") && open.prompt.ends_with(" into the container"));
        assert_eq!(closed.plan.first().map(String::as_str), Some("open the lid"));
        assert_eq!(closed.plan.len(), 2);
        assert_eq!(open.plan.len(), 1);
        assert!(open.plan[0].starts_with("put the "));
        // The expert's labels follow the plan, action by action.
        let labels: Vec<usize> = closed.queries.iter().flat_map(|q| q.labels.iter().flatten().map(|l| l.index)).collect();
        assert_eq!(labels.first(), Some(&0));
        assert_eq!(labels.last(), Some(&1));
        assert!(labels.windows(2).all(|w| w[0] <= w[1]), "subtasks run in order");
    }
}

#[test]
fn stack_and_place_plans_follow_the_lid() {
    let closed = expert_episode(&TaskSpec::new(Variant::StackPlaceLidClosed, 5));
    let open = expert_episode(&TaskSpec::new(Variant::StackPlaceLidOpen, 5));
    assert_eq!(closed.plan.len(), 3);
    assert_eq!(closed.plan[1], "open the lid");
    assert_eq!(open.plan.len(), 2);
    assert_eq!(closed.plan[2], "put the stacked objects into the container");
}

#[test]
fn every_chunk_runs_25_actions_at_125_hz() {
    let spec = TaskSpec::new(Variant::OpenLid, 9);
    let mut policy = ExpertPolicy::new();
    let cfg = EpisodeConfig { max_chunks: 3, settle_ticks: 0, ..EpisodeConfig::default() };
    let ep = run_episode(&spec, &mut policy, &cfg, &mut |_, _| {}).unwrap();
    assert_eq!(ep.queries.len(), 3);
    assert!(ep.queries.iter().all(|q| q.actions.len() == CHUNK_LEN));
    assert_eq!(ep.ticks, (3 * CHUNK_LEN * SUBSTEPS) as u64);
    // Observations are taken once per chunk: 125 control ticks apart.
    let ticks: Vec<u64> = ep.queries.iter().map(|q| q.observation.tick).collect();
    assert_eq!(ticks, vec![0, 125, 250]);
}

/// A policy that moves the tool 1 mm up per action, in any scene.
struct Rise;
impl<S: Scene + ?Sized> istar_core::sim::episode::Policy<S> for Rise {
    fn reset(&mut self, _: &str, _: &Observation, _: &S) -> Result<(), PolicyError> {
        Ok(())
    }
    fn act(&mut self, _: &Observation, _: &S) -> Result<Option<istar_core::robot::policy::Decision<S::Label>>, PolicyError> {
        let a = istar_core::robot::chunk::Action { dpos: [0.0, 0.0, 0.001], drot: [0.0; 3], gripper: 0.0 };
        let chunk = istar_core::robot::chunk::ActionChunk::new(vec![a; CHUNK_LEN]).unwrap();
        Ok(Some(istar_core::robot::policy::Decision::unlabelled(chunk)))
    }
}

/// Executing the first `execute` actions of each chunk queries the policy more often over the
/// same time: the limit is seconds of actions, not queries.
#[test]
fn a_shorter_execution_horizon_queries_more_often_in_the_same_time() {
    let spec = TaskSpec::new(Variant::OpenLid, 9);
    for (execute, queries) in [(25, 2), (10, 5), (5, 10), (7, 8)] {
        let cfg = EpisodeConfig { max_chunks: 2, settle_ticks: 0, execute, ..EpisodeConfig::default() };
        let ep = run_episode(&spec, &mut Rise, &cfg, &mut |_, _| {}).unwrap();
        assert_eq!(ep.queries.len(), queries, "execute {execute}");
        assert_eq!(ep.ticks, (2 * CHUNK_LEN * SUBSTEPS) as u64, "execute {execute}: two seconds of actions");
        let ticks: Vec<u64> = ep.queries.iter().map(|q| q.observation.tick).collect();
        let want: Vec<u64> = (0..queries as u64).map(|k| k * (execute * SUBSTEPS) as u64).collect();
        assert_eq!(ticks, want, "execute {execute}");
    }
    for execute in [0, 26] {
        assert!(EpisodeConfig { execute, ..EpisodeConfig::default() }.check().is_err(), "execute {execute} is refused");
    }
}

/// The expert until it has finished, then an error where the expert would say "done".
struct FailsWhenDone(ExpertPolicy);
impl istar_core::sim::episode::Policy<SimScene> for FailsWhenDone {
    fn reset(&mut self, prompt: &str, first: &Observation, scene: &SimScene) -> Result<(), PolicyError> {
        self.0.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: &SimScene) -> Result<Option<istar_core::sim::episode::Decision>, PolicyError> {
        match self.0.act(obs, scene)? {
            Some(d) => Ok(Some(d)),
            None => Err(PolicyError("the model's action chunk is not executable: NaN".into())),
        }
    }
}

/// A policy that fails ends its episode, and the episode says so: it is never taken for the
/// policy's "finished", and never counted as a success, even where the world looks solved.
#[test]
fn a_policy_error_ends_the_episode_and_is_never_a_success() {
    let spec = TaskSpec::new(Variant::CloseLid, 3);
    let done = run_episode(&spec, &mut ExpertPolicy::new(), &EpisodeConfig::default(), &mut |_, _| {}).unwrap();
    assert!(done.success);
    assert_eq!(done.ended, Ended::Done);
    assert_eq!(done.error, None);
    let failed = run_episode(&spec, &mut FailsWhenDone(ExpertPolicy::new()), &EpisodeConfig::default(), &mut |_, _| {}).unwrap();
    assert_eq!(failed.ended, Ended::PolicyError);
    assert_eq!(failed.error.as_deref(), Some("the model's action chunk is not executable: NaN"));
    assert_eq!(failed.queries.len(), done.queries.len(), "the episode ends at the failing query");
    assert!(!failed.success, "a policy error is a failure whatever the world shows");
    let json = serde_json::to_value(&failed).unwrap();
    assert_eq!(json["ended"], "policy_error");
    assert_eq!(json["error"], "the model's action chunk is not executable: NaN");
    // Stopping on success is its own reason.
    let cfg = EpisodeConfig { stop_on_success: true, ..EpisodeConfig::default() };
    let solved = run_episode(&spec, &mut ExpertPolicy::new(), &cfg, &mut |_, _| {}).unwrap();
    assert_eq!((solved.ended, solved.success), (Ended::Success, true));
    let stopped = run_episode(&spec, &mut Rise, &cfg, &mut |_, _| {}).unwrap();
    assert_eq!(stopped.ended, Ended::Horizon, "a rising tool never closes the lid");
}

/// The one episode loop, a control tick at a time, as the browser drives it: a query is due
/// first and nothing runs until it is answered; an answer queues its chunk's 125 setpoints;
/// each tick runs one; when the horizon is spent the scene settles; then the record is the one
/// `run_episode` writes for the same episode, bit for bit.
#[test]
fn the_runner_queries_executes_settles_and_records_in_order() {
    use istar_core::sim::episode::{Phase, Policy, Runner, Tick};
    let spec = TaskSpec::new(Variant::PlaceLidClosed, 5);
    let cfg = EpisodeConfig { max_chunks: 3, settle_ticks: 10, ..EpisodeConfig::default() };
    let mut run = Runner::new(&spec, &cfg).unwrap();
    let mut expert = ExpertPolicy::new();
    run.start(&mut expert);
    let mut order = Vec::new();
    for chunk in 0..3 {
        assert!(run.query_due() && run.tick().is_none(), "chunk {chunk}: nothing runs before the query");
        let obs = run.next_query().expect("a query is due");
        assert!(run.awaiting() && run.next_query().is_none() && run.tick().is_none(), "one query at a time, awaited");
        run.answer(expert.act(&obs, run.scene()));
        assert_eq!(run.pending_ticks(), CHUNK_LEN * SUBSTEPS);
        while let Some(t) = run.tick() {
            order.push(t);
            if run.pending_ticks() == 0 {
                break;
            }
        }
        assert_eq!(order.last(), Some(&Tick::Chunk(CHUNK_LEN * SUBSTEPS)));
    }
    assert_eq!(run.phase(), Phase::Acting);
    assert!(run.next_query().is_none(), "the horizon is spent");
    assert_eq!(run.phase(), Phase::Settling);
    assert_eq!(run.ticks(usize::MAX), 10, "then it settles for settle_ticks");
    assert_eq!((run.phase(), run.tick()), (Phase::Done, None));
    let chunk_ticks: Vec<Tick> = (1..=CHUNK_LEN * SUBSTEPS).map(Tick::Chunk).collect();
    assert_eq!(order, [chunk_ticks.clone(), chunk_ticks.clone(), chunk_ticks].concat(), "ticks of each chunk in order");
    let stepped = run.episode().expect("done");
    assert_eq!((stepped.queries.len(), stepped.ticks, stepped.ended), (3, 3 * 125 + 10, Ended::Horizon));
    let whole = run_episode(&spec, &mut ExpertPolicy::new(), &cfg, &mut |_, _| {}).unwrap();
    assert_eq!(serde_json::to_string(&stepped).unwrap(), serde_json::to_string(&whole).unwrap());
}

/// A failed answer, a shorter execution, and the success check after each chunk, stepped.
#[test]
fn the_runner_ends_on_a_policy_error_and_on_success_after_a_chunk() {
    use istar_core::sim::episode::{Phase, Policy, Runner};
    let spec = TaskSpec::new(Variant::CloseLid, 3);
    // An error ends the episode at once: the chunk it never gave does not run, the scene settles.
    let mut run = Runner::new(&spec, &EpisodeConfig { settle_ticks: 4, ..EpisodeConfig::default() }).unwrap();
    run.start(&mut ExpertPolicy::new());
    run.next_query().unwrap();
    run.answer(Err(PolicyError("NaN in the chunk".into())));
    assert_eq!(
        (run.phase(), run.pending_ticks(), run.ended(), run.error()),
        (Phase::Settling, 0, Ended::PolicyError, Some("NaN in the chunk"))
    );
    assert_eq!(run.ticks(100), 4);
    let ep = run.episode().unwrap();
    assert!(!ep.success && ep.queries.is_empty());
    // execute = 10 of a 1-chunk horizon: 10 + 10 + 5 actions, 50 + 50 + 25 ticks.
    let mut run = Runner::new(&spec, &EpisodeConfig { max_chunks: 1, execute: 10, ..EpisodeConfig::default() }).unwrap();
    let mut expert = ExpertPolicy::new();
    run.start(&mut expert);
    let mut pending = Vec::new();
    while let Some(obs) = run.next_query() {
        run.answer(expert.act(&obs, run.scene()));
        pending.push(run.pending_ticks());
        run.ticks(run.pending_ticks());
    }
    assert_eq!(pending, [50, 50, 25]);
    // With stop_on_success the episode settles as soon as a chunk ends with the task done.
    let mut run = Runner::new(&spec, &EpisodeConfig { stop_on_success: true, ..EpisodeConfig::default() }).unwrap();
    let mut expert = ExpertPolicy::new();
    run.start(&mut expert);
    while let Some(obs) = run.next_query() {
        run.answer(expert.act(&obs, run.scene()));
        run.ticks(run.pending_ticks());
        let done = run.task().success(run.world());
        assert_eq!(run.phase() == Phase::Settling, done, "settling exactly when the chunk ended with the lid closed");
    }
    assert_eq!((run.ended(), run.success()), (Ended::Success, true));
}

/// Closes the open lid first (the close-lid expert on this scene), then does the task from
/// wherever that left it (the expert re-planned from the state: open the lid, then place).
struct CloseFirst {
    close: Option<istar_core::sim::expert::Expert>,
    then: Option<istar_core::sim::expert::Expert>,
    task: Option<Task>,
}
impl istar_core::sim::episode::Policy<SimScene> for CloseFirst {
    fn reset(&mut self, _: &str, _: &Observation, scene: &SimScene) -> Result<(), PolicyError> {
        let mut close = scene.task().clone();
        close.spec.variant = Variant::CloseLid;
        self.close = Some(istar_core::sim::expert::Expert::new(&close, scene.world()));
        self.task = Some(scene.task().clone());
        Ok(())
    }
    fn act(&mut self, _: &Observation, scene: &SimScene) -> Result<Option<istar_core::sim::episode::Decision>, PolicyError> {
        let world = scene.world();
        let decision = |(chunk, labels)| istar_core::sim::episode::Decision { chunk, labels: Some(labels) };
        if let Some(step) = self.close.as_mut().and_then(|e| e.act(world)) {
            return Ok(Some(decision(step)));
        }
        let task = self.task.as_ref().ok_or_else(|| PolicyError("not reset".into()))?;
        let then = self.then.get_or_insert_with(|| istar_core::sim::expert::Expert::from_state(task, world));
        Ok(then.act(world).map(decision))
    }
}

/// Stops the expert once the lid is open and the block lifted, before it is placed.
struct StopBeforePlacing(ExpertPolicy, Option<istar_core::sim::ObjectId>);
impl istar_core::sim::episode::Policy<SimScene> for StopBeforePlacing {
    fn reset(&mut self, prompt: &str, first: &Observation, scene: &SimScene) -> Result<(), PolicyError> {
        self.1 = scene.task().object;
        self.0.reset(prompt, first, scene)
    }
    fn act(&mut self, obs: &Observation, scene: &SimScene) -> Result<Option<istar_core::sim::episode::Decision>, PolicyError> {
        let world = scene.world();
        let block = self.1.ok_or_else(|| PolicyError("a place task names its block".into()))?;
        let lifted = world.grasped() == Some(block) && world.pose(block).translation.z > 0.05;
        if lifted && istar_core::sim::predicates::lid_open(world) {
            return Ok(None);
        }
        self.0.act(obs, scene)
    }
}

/// The paper's staged score: partial credit stage by stage (reach 20, grasp and carry 20, the
/// lid reasoned about 30, placed 30), and no reasoning points for opening a lid that was
/// already open, even when the block ends in the container.
#[test]
fn the_staged_score_gives_partial_credit_and_penalises_a_redundant_open() {
    let cfg = EpisodeConfig::default();
    let partial =
        run_episode(&TaskSpec::new(Variant::PlaceLidClosed, 3), &mut StopBeforePlacing(ExpertPolicy::new(), None), &cfg, &mut |_, _| {})
            .unwrap();
    assert!(!partial.success);
    assert_eq!(partial.score.stages, [20, 20, 30, 0], "reached, lifted, lid opened, not placed: {:?}", partial.monitor);
    let spec = TaskSpec::new(Variant::PlaceLidOpen, 3);
    let redundant = run_episode(&spec, &mut CloseFirst { close: None, then: None, task: None }, &cfg, &mut |_, _| {}).unwrap();
    assert!(redundant.success, "the block still ends in the container: {:?}", redundant.monitor);
    assert!(redundant.monitor.redundant_opens >= 1, "{:?}", redundant.monitor);
    assert_eq!(redundant.score.stages, [20, 20, 0, 30], "the open lid grasped again costs the reasoning stage");
    let direct = run_episode(&spec, &mut ExpertPolicy::new(), &cfg, &mut |_, _| {}).unwrap();
    assert_eq!((direct.monitor.redundant_opens, direct.score.total()), (0, 100));
}

#[test]
fn observations_carry_geometry_not_a_lid_flag() {
    let closed = Task::new(&TaskSpec::new(Variant::PlaceLidClosed, 11)).unwrap();
    let open = Task::new(&TaskSpec::new(Variant::PlaceLidOpen, 11)).unwrap();
    let oc = Observation::of(&closed.build().unwrap());
    let oo = Observation::of(&open.build().unwrap());
    let lid = |o: &Observation| o.overhead.iter().find(|t| t.shape == Shape::Lid).cloned().unwrap();
    let (lc, lo) = (lid(&oc), lid(&oo));
    // Same tokens otherwise, but the open lid stands higher and is turned.
    assert!(lo.position[2] > lc.position[2] + 0.03, "{:?} vs {:?}", lo.position, lc.position);
    assert_ne!(lo.orientation, lc.orientation);
    // Nothing but geometry and proprioception can carry the lid's state: these fields, and
    // the lid's tokens of the two scenes differ only in where it is and how it is turned.
    let keys = |v: &serde_json::Value| {
        let mut k: Vec<String> = v.as_object().expect("an object").keys().cloned().collect();
        k.sort();
        k
    };
    let json = serde_json::to_value(&oc).unwrap();
    assert_eq!(keys(&json), ["gripper_width", "joints", "overhead", "tick", "wrist"]);
    for t in json["overhead"].as_array().unwrap() {
        assert_eq!(keys(t), ["colour", "orientation", "position", "shape", "size", "slot"]);
    }
    let same = |t: &istar_core::robot::observation::ObjectToken| (t.slot, t.shape, t.colour, t.size);
    assert_eq!(same(&lc), same(&lo), "the same lid, only moved");
    assert_eq!(oc.proprio().len(), 7);
}

#[test]
fn pour_needs_most_of_the_liquid_in_the_target() {
    let ep = expert_episode(&TaskSpec::new(Variant::PourCupToContainer, 2));
    assert!(ep.success);
    let task = Task::new(&TaskSpec::new(Variant::PourCupToContainer, 2)).unwrap();
    let w = task.build().unwrap();
    // Before pouring, the liquid is in the source cup, not in the container.
    let target = task.target.unwrap();
    assert!(istar_core::sim::predicates::liquid_fraction(&w, target) < 0.01);
    assert!(istar_core::sim::predicates::liquid_fraction(&w, task.object.unwrap()) > 0.95);
    assert!(w.drops().len() >= 30);
}

/// A pour is a success exactly while at least 80% of the liquid is in the target and at most
/// 20% still in the cup, checked at every control tick of the expert's pour, which passes
/// through partial pours that are not yet a success.
#[test]
fn a_pour_succeeds_exactly_when_most_of_the_liquid_left_the_cup_for_the_target() {
    use istar_core::sim::episode::{Policy, Runner};
    use istar_core::sim::predicates::liquid_fraction;
    for variant in [Variant::PourCupToContainer, Variant::PourCupToCup] {
        let mut run = Runner::new(&TaskSpec::new(variant, 2), &EpisodeConfig::default()).unwrap();
        let mut expert = ExpertPolicy::new();
        run.start(&mut expert);
        let (cup, target) = (run.task().object.unwrap(), run.task().target.unwrap());
        let mut partial = 0;
        loop {
            if let Some(obs) = run.next_query() {
                run.answer(expert.act(&obs, run.scene()));
                continue;
            }
            if run.tick().is_none() {
                break;
            }
            let w = run.world();
            let (into, left) = (liquid_fraction(w, target), liquid_fraction(w, cup));
            assert_eq!(
                run.task().success(w),
                into >= 0.8 && left <= 0.2,
                "{variant} tick {}: {into} in the target, {left} in the cup",
                w.tick()
            );
            partial += usize::from(into > 0.2 && into < 0.8);
        }
        assert!(partial > 0, "{variant}: the pour passes through partial fractions");
        assert!(run.success(), "{variant}: the expert pours");
    }
}

/// The expert's motions are a function of the scene a policy can learn. Before grasping the
/// cup for a pour the gripper turns to the heading it pours at; of the two headings a half turn
/// apart (they grip alike) it takes the one that keeps the turn's sense the same from scene to
/// scene, so that a regressed chunk does not average a left and a right turn to none.
#[test]
fn the_turn_before_a_pour_grasp_has_one_sense_across_scenes() {
    let mut turns = Vec::new();
    for v in [Variant::PourCupToCup, Variant::PourCupToContainer] {
        for seed in 0..6 {
            let ep = expert_episode(&TaskSpec::new(v, seed));
            assert!(ep.success, "{v} seed {seed}");
            let before_grasp = ep.queries.iter().flat_map(|q| &q.actions).take_while(|a| a.gripper < 0.5);
            turns.push((v, seed, before_grasp.map(|a| a.drot[2]).sum::<f32>()));
        }
    }
    assert!(turns.iter().all(|t| t.2 > 0.3), "turns about z before the grasp (rad): {turns:?}");
}

/// Setting the full cup down inside the container is not pouring, although its drops are then
/// inside the container: the liquid has to leave the cup.
#[test]
fn putting_the_full_cup_into_the_container_is_not_pouring() {
    use istar_core::robot::chunk::interpolate_chunk;
    use istar_core::sim::expert::Expert;
    let pour = Task::new(&TaskSpec::new(Variant::PourCupToContainer, 0)).unwrap();
    let mut world = pour.build().unwrap();
    // The Place expert, given the cup: it carries it, upright and full, into the open container.
    let mut place = pour.clone();
    place.spec.variant = Variant::PlaceLidOpen;
    let mut expert = Expert::new(&place, &world);
    for _ in 0..40 {
        let Some((chunk, _)) = expert.act(&world) else { break };
        for sp in interpolate_chunk(&world.commanded(), world.gripper().command, &chunk) {
            world.control_tick(&sp);
        }
    }
    let container = pour.target.unwrap();
    assert!(place.success(&world), "the cup was not set down in the container");
    assert!(istar_core::sim::predicates::liquid_fraction(&world, container) >= 0.8, "the drops are inside the container");
    assert!(!pour.success(&world), "a full cup inside the container counts as poured");
}

#[test]
fn bad_task_specs_are_refused_with_a_message() {
    assert!(matches!("push-lid".parse::<Variant>(), Err(TaskError::UnknownVariant(_))));
    assert!(matches!("red banana".parse::<ObjectName>(), Err(TaskError::UnknownObject(_))));
    assert!(matches!("grey cube".parse::<ObjectName>(), Err(TaskError::UnknownObject(_))));
    let mut s = TaskSpec::new(Variant::Stack, 0);
    s.distractors = Some(9);
    assert!(matches!(Task::new(&s), Err(TaskError::OutOfRange(_))));
    let mut s = TaskSpec::new(Variant::PourCupToCup, 0);
    s.drops = 5;
    let e = Task::new(&s).unwrap_err();
    assert!(e.to_string().contains("drops"), "{e}");
    let mut s = TaskSpec::new(Variant::Stack, 0);
    s.object = Some("red cube".parse().unwrap());
    s.target = Some("red cube".parse().unwrap());
    assert!(matches!(Task::new(&s), Err(TaskError::Unsatisfiable(_))));
    let mut s = TaskSpec::new(Variant::OpenLid, 0);
    s.object = Some("red cube".parse().unwrap());
    assert!(matches!(Task::new(&s), Err(TaskError::Unsatisfiable(_))));
    // A named object is the one the prompt refers to.
    let mut s = TaskSpec::new(Variant::PlaceLidOpen, 0);
    s.object = Some("green brick".parse().unwrap());
    let ep = expert_episode(&s);
    assert_eq!(ep.prompt, "put the green brick into the container");
    assert!(ep.success);
}

/// The hinge angle a lid token shows, read as `World::lid_angle` reads the lid's pose: the
/// lid's x axis in the container's frame, as an angle about its y axis.
fn shown_lid_angle(obs: &Observation) -> f32 {
    let q = |s: Shape| obs.overhead.iter().find(|t| t.shape == s).expect("container and lid").orientation;
    // Quaternions [x, y, z, w]: r = conj(c) * l, then r applied to the x axis.
    let mul = |a: [f32; 4], b: [f32; 4]| {
        [
            a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
            a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
            a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
            a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2],
        ]
    };
    let (c, l) = (q(Shape::Container), q(Shape::Lid));
    let r = mul([-c[0], -c[1], -c[2], c[3]], l);
    let x = mul(mul(r, [1.0, 0.0, 0.0, 0.0]), [-r[0], -r[1], -r[2], r[3]]);
    (-x[2]).atan2(x[0]).clamp(0.0, std::f32::consts::PI)
}

#[test]
fn a_detector_sees_the_lid_coarsely_and_the_same_errors_on_the_same_scene() {
    use istar_core::sim::observation::{Perception, LID_STATES};
    let exact_lid = Perception { jitter: 0.0, spurious: 0.0, lid_confusion: 0.0 };
    for (variant, state) in [(Variant::PlaceLidClosed, 0), (Variant::PlaceLidOpen, 2)] {
        let w = Task::new(&TaskSpec::new(variant, 3)).unwrap().build().unwrap();
        let exact = Observation::of(&w);
        // No confusion, no jitter: the lid shows its state's angle, everything else is exact.
        let seen = Observation::perceived(&w, &exact_lid, 3);
        assert!((shown_lid_angle(&seen) - LID_STATES[state]).abs() < 1e-3, "{variant}: lid at {}", shown_lid_angle(&seen));
        assert_eq!(seen.overhead.len(), exact.overhead.len());
        for (a, b) in seen.overhead.iter().zip(&exact.overhead) {
            if a.shape != Shape::Lid {
                assert_eq!(a, b, "{variant}: only the lid changes");
            }
        }
        // Always confused: a closed or open lid is seen ajar.
        let confused = Observation::perceived(&w, &Perception { lid_confusion: 1.0, ..exact_lid }, 3);
        assert!((shown_lid_angle(&confused) - LID_STATES[1]).abs() < 1e-3, "{variant}: confused lid at {}", shown_lid_angle(&confused));
        // The camera setting: repeatable per seed (so every method sees the same errors),
        // different across seeds, positions off by millimetres, the wrist view derived from it.
        let a = Observation::perceived(&w, &Perception::CAMERA, 11);
        assert_eq!(a, Observation::perceived(&w, &Perception::CAMERA, 11), "the same seed gives the same errors");
        assert_ne!(a, Observation::perceived(&w, &Perception::CAMERA, 12));
        for (t, e) in a.overhead.iter().zip(&exact.overhead).filter(|(t, _)| t.shape != Shape::Lid) {
            let d: f32 = t.position.iter().zip(e.position).map(|(x, y)| (x - y).powi(2)).sum::<f32>().sqrt();
            assert!(d > 0.0 && d < 0.04, "{variant}: slot {} moved {d} m", t.slot);
        }
        assert!(a.wrist.iter().all(|t| a.overhead.iter().any(|o| o.slot == t.slot)));
        // A spurious object comes after the real ones, so a prompt's objects keep their tokens.
        let ghost = Observation::perceived(&w, &Perception { spurious: 1.0, ..exact_lid }, 3);
        assert_eq!(ghost.overhead.len(), exact.overhead.len() + 1);
        let extra = ghost.overhead.last().unwrap();
        assert!(exact.overhead.iter().all(|t| t.slot != extra.slot));
        assert!(matches!(extra.shape, Shape::Cube | Shape::Brick | Shape::Cylinder | Shape::Cup));
        assert_eq!(&ghost.overhead[..exact.overhead.len()], &seen.overhead[..]);
    }
    assert!(Perception { jitter: -0.1, ..exact_lid }.check().is_err());
    assert!(Perception { spurious: 1.5, ..exact_lid }.check().is_err());
}

#[test]
fn an_episode_with_a_detector_records_what_the_policy_saw() {
    use istar_core::sim::observation::Perception;
    let spec = TaskSpec::new(Variant::PlaceLidClosed, 5);
    let cfg = EpisodeConfig { perception: Some(Perception::CAMERA), ..EpisodeConfig::default() };
    let noisy = run_episode(&spec, &mut ExpertPolicy::new(), &cfg, &mut |_, _| {}).unwrap();
    let exact = run_episode(&spec, &mut ExpertPolicy::new(), &EpisodeConfig::default(), &mut |_, _| {}).unwrap();
    // The expert reads the world, so it acts the same; the observations it was shown differ.
    assert_eq!(noisy.success, exact.success);
    assert_eq!(noisy.queries.len(), exact.queries.len());
    assert!(noisy.queries.iter().zip(&exact.queries).all(|(a, b)| a.actions == b.actions));
    assert!(noisy.queries.iter().zip(&exact.queries).any(|(a, b)| a.observation != b.observation));
    let bad = EpisodeConfig { perception: Some(Perception { lid_confusion: 2.0, ..Perception::CAMERA }), ..EpisodeConfig::default() };
    assert!(bad.check().is_err());
}
