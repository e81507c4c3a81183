//! The hot functions under criterion: `cargo bench -p istar-core --bench hot`.
//!
//! - a policy query at batch 1 (one chunk from one observation, read-back included) per method;
//! - the concept graph step alone (eqs. 2-6) and the subprompt projector alone, at batch 1;
//! - a whole policy backbone over the scene's object tokens vs over all slots padded;
//! - a batched query at batch 64;
//! - a training step (forward, backward, Adam) at batch 32;
//! - one 125 Hz control tick of the simulator on the fullest scene.
//!
//! On one thread, as the latency target is stated. `istar bench` prints the same figures as a
//! table and JSON with per-component times; `cargo test` runs each of these once.
use criterion::{criterion_group, criterion_main, Criterion};
use istar_core::agent::ModelPolicy;
use istar_core::bench;
use istar_core::data::features::ModelSize;
use istar_core::model::tensors::scene_batch;
use istar_core::model::Method;
use istar_core::robot::chunk::Setpoint;
use istar_core::sim::tasks::{Task, TaskSpec, Variant};
use istar_core::train::{Layout, TrainBackend};
use std::hint::black_box;

const METHODS: [Method; 3] = [Method::Goal, Method::Subs, Method::Istar];

fn trajectory() -> bench::Trajectory {
    bench::set_threads(1).expect("one thread");
    bench::trajectory(Variant::PlaceLidClosed, 1_000_000).expect("the expert's episode")
}

fn policy_query(c: &mut Criterion) {
    let traj = trajectory();
    let n = traj.observations.len();
    let mut g = c.benchmark_group("policy_query_batch1_small");
    for method in METHODS {
        let mut policy = ModelPolicy::new(bench::model(method, ModelSize::Small, 0, Layout::Shared).expect("model"));
        policy.begin_task(&traj.task, &traj.start).expect("prompt");
        let mut i = 0usize;
        g.bench_function(method.name(), |b| {
            b.iter(|| {
                if i > 0 && i.is_multiple_of(n) {
                    policy.begin_task(&traj.task, &traj.start).expect("prompt");
                }
                let out = policy.next(black_box(&traj.observations[i % n])).expect("query");
                i += 1;
                out
            })
        });
    }
    g.finish();
}

/// The concept graph step (eqs. 2-6) and the subtask prompt projector alone, at batch 1, on the
/// concepts of one real observation: run back to back, their weights stay in the cache, unlike
/// in a query that runs the whole model (compare `istar bench`'s per-stage times).
fn graph_step(c: &mut Criterion) {
    let traj = trajectory();
    let model = bench::model(Method::Istar, ModelSize::Small, 0, Layout::Shared).expect("model");
    let inputs = bench::batch_inputs(&traj, 1).expect("inputs");
    let device = model.device();
    let out = model.step(&inputs.inputs, None, Default::default()).expect("step");
    let (nodes, pad) = (out.nodes.expect("nodes"), out.node_pad.expect("pad"));
    let hidden = out.state.and_then(|s| s.hidden).expect("hidden");
    let scene = scene_batch(&model.cfg, &inputs.inputs, &device);
    let graph = model.graph.as_ref().expect("iSTAR has the graph");
    c.bench_function("concept_graph_step_batch1_small", |b| {
        b.iter(|| {
            let g = graph.forward(nodes.clone(), pad.clone(), hidden.clone(), &scene);
            let _ = device.sync();
            g
        })
    });
    let memory = graph.forward(nodes.clone(), pad.clone(), hidden.clone(), &scene).out;
    let projector = model.projector.as_ref().expect("iSTAR has the projector");
    c.bench_function("subprompt_projector_batch1_small", |b| {
        b.iter(|| {
            let p = projector.forward(memory.clone(), pad.clone(), None);
            let _ = device.sync();
            p
        })
    });
}

/// The action policy's backbone over the scene's object tokens only (what `step` runs) and over
/// all `max_objects` slots, the padded ones masked (what it ran before).
fn object_token_padding(c: &mut Criterion) {
    let traj = trajectory();
    let model = bench::model(Method::Goal, ModelSize::Small, 0, Layout::Shared).expect("model");
    let mut g = c.benchmark_group("policy_backbone_batch1_small");
    for (name, tokens) in [("object_tokens", 0), ("all_slots_padded", model.cfg.max_objects)] {
        let input = bench::backbone_input(&model, &traj, tokens).expect("inputs");
        g.bench_function(name, |b| b.iter(|| bench::run_policy_backbone(&model, &input)));
    }
    g.finish();
}

fn batch_query(c: &mut Criterion) {
    let traj = trajectory();
    let inputs = bench::batch_inputs(&traj, 64).expect("inputs");
    let mut g = c.benchmark_group("policy_query_batch64_small");
    g.sample_size(10);
    for method in [Method::Goal, Method::Istar] {
        let model = bench::model(method, ModelSize::Small, 0, Layout::Shared).expect("model");
        g.bench_function(method.name(), |b| b.iter(|| bench::batch_query(&model, &inputs, None).expect("query")));
    }
    g.finish();
}

fn train_step(c: &mut Criterion) {
    bench::set_threads(1).expect("one thread");
    let data = bench::place_dataset(2, 0).expect("demonstrations");
    let mut g = c.benchmark_group("train_step_batch32_small");
    g.sample_size(10);
    for method in [Method::Goal, Method::Istar] {
        let mut step = bench::TrainStep::new(method, ModelSize::Small, 0, Layout::Shared, &data, 32, 1, TrainBackend::Flex).expect("model");
        g.bench_function(method.name(), |b| b.iter(|| step.step().expect("step")));
    }
    g.finish();
}

fn physics_tick(c: &mut Criterion) {
    let mut spec = TaskSpec::new(Variant::PourCupToContainer, 0);
    spec.distractors = Some(2);
    let mut world = Task::new(&spec).and_then(|t| t.build()).expect("scene");
    let hold = Setpoint { pose: world.commanded(), gripper: world.gripper().command };
    c.bench_function("control_tick_fullest_scene", |b| b.iter(|| world.control_tick(black_box(&hold))));
}

criterion_group!(benches, policy_query, graph_step, object_token_padding, batch_query, train_step, physics_tick);
criterion_main!(benches);
