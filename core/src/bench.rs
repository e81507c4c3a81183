//! The measurements behind `istar bench` and `cargo bench`: policy query latency by
//! component, batched throughput, a training step, and the simulator's speed.
//!
//! Inputs are real: the observations of a seeded expert episode of the lid-closed Place
//! variant, the goal prompt and subtask vocabulary of that task, and (for the training step)
//! labelled demonstrations. Latency does not depend on the weights' values, so the models are
//! freshly initialised from a seed.
use crate::agent::{AgentError, ModelPolicy};
use crate::data::demos::{self, Dataset, DemoConfig, PredicateLabeller};
use crate::data::features::{chunk_actions, encode, ModelSize};
use crate::data::vocab::Vocab;
use crate::model::tensors::to_vec;
use crate::model::{ActionPrediction, GraphState, IstarConfig, IstarModel, Method, ModelError, PromptToken, Stage, StepExtras, StepInput};
use crate::prelude::*;
use crate::robot::observation::Observation;
use crate::sim::episode::{run_episode, EpisodeConfig, ExpertPolicy, Policy, SimScene};
use crate::sim::tasks::{Task, TaskSpec, Variant};
use crate::sim::world::PHYSICS_SUBSTEPS;
use crate::sim::World;
use crate::train::metrics::Accumulator;
use crate::train::{optimizer, window_loss, Layout, TrainBackend, TrainConfig, WindowSlice};
use burn::optim::GradientsParams;
use burn::tensor::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Instant;

/// Summary of timings in milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Stats {
    pub n: usize,
    pub mean: f64,
    pub p50: f64,
    pub p99: f64,
    pub min: f64,
    pub max: f64,
}

impl Stats {
    /// Nearest-rank percentiles of `samples`.
    pub fn of(samples: &[f64]) -> Stats {
        if samples.is_empty() {
            return Stats::default();
        }
        let mut v = samples.to_vec();
        v.sort_by(|a, b| a.total_cmp(b));
        let rank = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Stats { n: v.len(), mean: v.iter().sum::<f64>() / v.len() as f64, p50: rank(0.50), p99: rank(0.99), min: v[0], max: v[v.len() - 1] }
    }
}

/// The median of `v` (0 for none).
pub fn median(v: &[f64]) -> f64 {
    Stats::of(v).p50
}

/// Sizes the thread pool that burn's Flex backend computes on (rayon's global pool). Only the
/// first call of a process can size it; a later call with another count is an error.
pub fn set_threads(n: usize) -> Result<(), String> {
    if n == 0 {
        return Err("--threads must be at least 1".into());
    }
    match rayon::ThreadPoolBuilder::new().num_threads(n).build_global() {
        Ok(()) => Ok(()),
        Err(_) if rayon::current_num_threads() == n => Ok(()),
        Err(_) => Err(format!("the thread pool already runs {} threads, not {n}", rayon::current_num_threads())),
    }
}

/// A one-line description of the machine.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string()))
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    format!("{cpu}, {cores} cores, {} {}", std::env::consts::OS, std::env::consts::ARCH)
}

/// The observations a policy sees along one expert episode.
pub struct Trajectory {
    pub task: Task,
    /// The scene before the first query.
    pub start: World,
    /// The observation at each query.
    pub observations: Vec<Observation>,
}

/// The trajectory of the expert on `variant` with `seed`.
pub fn trajectory(variant: Variant, seed: u64) -> Result<Trajectory, String> {
    let spec = TaskSpec::new(variant, seed);
    let task = Task::new(&spec).map_err(|e| e.to_string())?;
    let start = task.build().map_err(|e| e.to_string())?;
    let ep = run_episode(&spec, &mut ExpertPolicy::new(), &EpisodeConfig::default(), &mut |_, _| {}).map_err(|e| e.to_string())?;
    let observations: Vec<Observation> = ep.queries.into_iter().map(|q| q.observation).collect();
    if observations.is_empty() {
        return Err(format!("the expert made no query on {} seed {seed}", variant.name()));
    }
    Ok(Trajectory { task, start, observations })
}

/// A freshly initialised model of the real-world suite as `istar train` builds it in `layout`
/// ([`Layout::Shared`] is the shipped one).
pub fn model(method: Method, size: ModelSize, seed: u64, layout: Layout) -> Result<IstarModel, ModelError> {
    init(&TrainConfig::with_layout(method, size, seed, layout).model_config(), seed)
}

/// A model of `cfg`, initialised from `seed` on the CPU backend.
pub fn init(cfg: &IstarConfig, seed: u64) -> Result<IstarModel, ModelError> {
    let device = Device::flex();
    IstarModel::init_seeded(cfg, &device, seed)
}

/// Per-query timings of [`time_queries`], in milliseconds.
#[derive(Clone, Debug, Default)]
pub struct QueryTimes {
    /// Whole queries ([`ModelPolicy::next`]), untraced.
    pub total: Vec<f64>,
    /// Each stage, from traced queries (the device synchronised at every mark).
    pub stages: BTreeMap<Stage, Vec<f64>>,
    /// Traced queries: what no stage accounts for (reading the chunk out, bookkeeping).
    pub other: Vec<f64>,
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// Times `queries` policy queries at batch 1 for each policy along the trajectory, restarting
/// the episode at its end (the first query of an episode has no graph state), after `warmup`
/// untimed ones; then as many traced queries for the per-stage times. The policies take turns
/// query by query, so that they all see the same machine (a shared machine's slow spells
/// would otherwise land on whichever policy ran during them).
pub fn time_queries(policies: &mut [ModelPolicy], traj: &Trajectory, warmup: usize, queries: usize) -> Result<Vec<QueryTimes>, AgentError> {
    let n = traj.observations.len();
    let mut times = vec![QueryTimes::default(); policies.len()];
    for traced in [false, true] {
        for p in policies.iter_mut() {
            p.begin_task(&traj.task, &traj.start)?;
        }
        let skip = if traced { 0 } else { warmup };
        for i in 0..skip + queries {
            for (p, t) in policies.iter_mut().zip(times.iter_mut()) {
                if i > 0 && i % n == 0 {
                    p.begin_task(&traj.task, &traj.start)?;
                }
                let obs = &traj.observations[i % n];
                if !traced {
                    let t0 = Instant::now();
                    p.next(obs)?;
                    if i >= skip {
                        t.total.push(ms(t0));
                    }
                    continue;
                }
                let device = p.model().device();
                let t0 = Instant::now();
                let mut last = t0;
                let mut marked = 0.0;
                let stages = &mut t.stages;
                p.next_traced(obs, &mut |stage| {
                    let _ = device.sync();
                    let now = Instant::now();
                    let dt = (now - last).as_secs_f64() * 1e3;
                    stages.entry(stage).or_default().push(dt);
                    marked += dt;
                    last = now;
                })?;
                t.other.push((ms(t0) - marked).max(0.0));
            }
        }
    }
    Ok(times)
}

/// The task's inputs for a batched query: a step input per observation, `Subs`' subtask list
/// and the read-back candidates.
pub struct BatchInputs {
    pub inputs: Vec<StepInput>,
    pub subtasks: Vec<Vec<PromptToken>>,
    pub candidates: Vec<Vec<PromptToken>>,
}

/// `batch` step inputs from the trajectory's observations, cycled.
pub fn batch_inputs(traj: &Trajectory, batch: usize) -> Result<BatchInputs, String> {
    let vocab = Vocab::suite();
    let first = &traj.observations[0];
    let mut subtasks = Vec::new();
    for s in traj.task.full_plan() {
        subtasks.extend(vocab.encode(&s.prompt, first).map_err(|e| e.to_string())?);
    }
    let candidates =
        traj.task.vocabulary().iter().map(|s| vocab.encode(&s.prompt, first).map_err(|e| e.to_string())).collect::<Result<Vec<_>, _>>()?;
    let inputs = (0..batch)
        .map(|i| encode(&vocab, &traj.task.prompt, &traj.observations[i % traj.observations.len()]).map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(BatchInputs { inputs, subtasks: vec![subtasks; batch], candidates })
}

/// One batched policy query as [`ModelPolicy::next`] makes it: the step (graph state carried
/// over), the chunks read out, and the read-back for methods with a projector.
pub fn batch_query(model: &IstarModel, b: &BatchInputs, state: Option<GraphState>) -> Result<Option<GraphState>, ModelError> {
    let subs = (model.cfg.method == Method::Subs).then_some(b.subtasks.as_slice());
    let out = model.step(&b.inputs, state, StepExtras { subtasks: subs, teacher_subprompts: None, policy_teacher: None })?;
    if let ActionPrediction::Chunk(t) = &out.action {
        let flat = to_vec(t.clone());
        let per = flat.len() / b.inputs.len();
        for c in flat.chunks(per) {
            core::hint::black_box(chunk_actions(c, model.cfg.rot_scale));
        }
    }
    if let Some(sub) = &out.subprompt {
        core::hint::black_box(model.read_back(&b.inputs, sub, &b.candidates)?);
    }
    Ok(out.state.map(GraphState::detach))
}

/// Milliseconds per batched query, `reps` of them after `warmup`.
pub fn time_batch(model: &IstarModel, b: &BatchInputs, warmup: usize, reps: usize) -> Result<Vec<f64>, ModelError> {
    let mut state = None;
    let mut out = Vec::with_capacity(reps);
    for i in 0..warmup + reps {
        let t = Instant::now();
        state = batch_query(model, b, state)?;
        if i >= warmup {
            out.push(ms(t));
        }
    }
    Ok(out)
}

/// The action policy backbone's inputs at batch 1 (goal prompt and the first observation), the
/// object tokens padded to `tokens`: 0 gives the scene's objects (as [`IstarModel::step`] runs
/// it), `max_objects` every slot with the empty ones masked (the layout before).
pub struct BackboneInput {
    prompt: burn::tensor::Tensor<3>,
    pad: burn::tensor::Tensor<2, burn::tensor::Bool>,
    scene: crate::model::tensors::SceneBatch,
}

pub fn backbone_input(model: &IstarModel, traj: &Trajectory, tokens: usize) -> Result<BackboneInput, String> {
    use crate::model::tensors::{scene_batch_padded, token_batch};
    let b = batch_inputs(traj, 1)?;
    let device = model.device();
    let tb = token_batch(&model.cfg, &[b.inputs[0].prompt.as_slice()], &[b.inputs[0].objects.as_slice()], &device);
    Ok(BackboneInput { prompt: model.prompt.forward(&tb), pad: tb.pad, scene: scene_batch_padded(&model.cfg, &b.inputs, tokens, &device) })
}

/// One pass of the action policy's backbone over `input`, synchronised.
pub fn run_policy_backbone(model: &IstarModel, input: &BackboneInput) -> burn::tensor::Tensor<2> {
    let (y, _) = model.policy.forward(input.prompt.clone(), input.pad.clone(), &input.scene);
    let _ = model.device().sync();
    y
}

/// Milliseconds per [`run_policy_backbone`] over `a` and over `b`, taking turns, `reps` each
/// after `warmup`.
pub fn time_policy_backbone(model: &IstarModel, a: &BackboneInput, b: &BackboneInput, warmup: usize, reps: usize) -> (Vec<f64>, Vec<f64>) {
    let (mut ta, mut tb) = (Vec::with_capacity(reps), Vec::with_capacity(reps));
    for i in 0..warmup + reps {
        for (input, out) in [(a, &mut ta), (b, &mut tb)] {
            let t = Instant::now();
            core::hint::black_box(run_policy_backbone(model, input));
            if i >= warmup {
                out.push(ms(t));
            }
        }
    }
    (ta, tb)
}

/// Labelled demonstrations of the Place family, `per_variant` each (for a training step).
pub fn place_dataset(per_variant: usize, seed: u64) -> Result<Dataset, String> {
    let cfg = DemoConfig::balanced(&[Variant::PlaceLidClosed, Variant::PlaceLidOpen], per_variant, seed);
    let (demos, _) = demos::collect(&cfg, &|_, _| {}).map_err(|e| e.to_string())?;
    demos::label(&demos, &mut PredicateLabeller, 1).map_err(|e| e.to_string())
}

/// A model, its optimizer and one fixed training window, ready for training steps: `lanes`
/// episodes side by side, `bptt` consecutive queries of each, run by the trainer's own
/// [`window_loss`] (a method with memory runs the slices in turn, carrying eq. 3's state; a
/// stateless one runs the window as one batch), then backward and Adam. `lanes` 32, `bptt` 1
/// is a plain step at batch 32; `lanes` 8, `bptt` 4 is the recipe's step.
pub struct TrainStep {
    model: Option<IstarModel>,
    optim: burn::optim::ModuleOptimizer,
    lr: f64,
    stateful: bool,
    slices: Vec<WindowSlice>,
    state: Option<GraphState>,
    device: Device,
}

impl TrainStep {
    /// A freshly initialised model and Adam, and a window of `lanes` × `bptt` samples: lane
    /// `i` walks `bptt` consecutive queries of an episode spread over the dataset (and on into
    /// the next episode where one ends).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        method: Method,
        size: ModelSize,
        seed: u64,
        layout: Layout,
        data: &Dataset,
        lanes: usize,
        bptt: usize,
        backend: TrainBackend,
    ) -> Result<Self, String> {
        let cfg = TrainConfig::with_layout(method, size, seed, layout);
        let device = backend.device().map_err(|e| e.to_string())?;
        let model = backend.init_seeded(&cfg.model_config(), &device, seed).map_err(|e| e.to_string())?;
        Self::with_model(model, &cfg, data, lanes, bptt, device)
    }

    /// The same with the weights of a weight file (`weights::to_bytes`) on `backend`: the one
    /// way to start two backends from the very same model (a seeded model's parameters are
    /// drawn lazily, in the order of its first use, so the same seed gives the same model only
    /// on the same path).
    #[allow(clippy::too_many_arguments)]
    pub fn from_weights(
        weights: &[u8],
        method: Method,
        size: ModelSize,
        layout: Layout,
        data: &Dataset,
        lanes: usize,
        bptt: usize,
        backend: TrainBackend,
    ) -> Result<Self, String> {
        let cfg = TrainConfig::with_layout(method, size, 0, layout);
        let device = backend.device().map_err(|e| e.to_string())?;
        let model = crate::model::weights::from_bytes(weights, &device, Some(&cfg.model_config())).map_err(|e| e.to_string())?;
        Self::with_model(model, &cfg, data, lanes, bptt, device)
    }

    fn with_model(model: IstarModel, cfg: &TrainConfig, data: &Dataset, lanes: usize, bptt: usize, device: Device) -> Result<Self, String> {
        if data.samples.is_empty() || data.episodes.is_empty() || lanes == 0 || bptt == 0 {
            return Err("a training step needs samples and a window of at least 1 lane and 1 query".into());
        }
        let mcfg = cfg.model_config();
        let method = cfg.method;
        let n = data.samples.len();
        let stride = (data.episodes.len() / lanes).max(1);
        let starts: Vec<usize> = (0..lanes).map(|i| data.episodes[(i * stride) % data.episodes.len()].0).collect();
        let slices = (0..bptt)
            .map(|q| {
                let mut slice = WindowSlice { fresh: vec![q == 0; lanes], ..WindowSlice::with_capacity(lanes) };
                for &a in &starts {
                    slice.push(&data.samples[(a + q) % n]);
                }
                slice
            })
            .collect();
        Ok(TrainStep {
            model: Some(model),
            optim: optimizer(cfg),
            lr: cfg.lr,
            stateful: method.has_pre_action() && mcfg.memory,
            slices,
            state: None,
            device,
        })
    }

    /// Samples per step (`lanes · bptt`).
    pub fn samples(&self) -> usize {
        self.slices.iter().map(|s| s.inputs.len()).sum()
    }

    /// One step (forward, backward, Adam), the graph state carried over as in training.
    /// Returns the total loss.
    pub fn step(&mut self) -> Result<f64, String> {
        Ok(self.step_phases()?.0)
    }

    /// [`TrainStep::step`] with the milliseconds of its phases: the forward pass with the
    /// losses (the trainer's [`window_loss`]), the backward pass, and the gradients' collection
    /// with Adam's update. The CPU backend computes eagerly, so each phase's time is its own;
    /// a GPU queues work and waits only where the forward pass reads the loss back, so there
    /// the whole step's time (the next step waits for this one) is the figure, not its phases.
    pub fn step_phases(&mut self) -> Result<(f64, StepPhases), String> {
        let model = self.model.take().ok_or("a previous training step failed")?;
        let mut acc = Accumulator::default();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let t = Instant::now();
        let (loss, next) =
            window_loss(&model, self.stateful, self.slices.clone(), self.state.take(), 0.0, &mut rng, &mut acc, &self.device)
                .map_err(|e| e.to_string())?;
        let total = f64::from(loss.clone().into_scalar::<f32>());
        let forward_ms = ms(t);
        let t = Instant::now();
        let grads = loss.backward();
        let backward_ms = ms(t);
        let t = Instant::now();
        let grads = GradientsParams::from_grads(grads, &model);
        self.model = Some(self.optim.step(self.lr, model, grads));
        let optimizer_ms = ms(t);
        self.state = next.map(GraphState::detach);
        Ok((total, StepPhases { forward_ms, backward_ms, optimizer_ms }))
    }
}

/// Where a training step's time goes (milliseconds).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StepPhases {
    pub forward_ms: f64,
    pub backward_ms: f64,
    pub optimizer_ms: f64,
}

/// `reps` training steps after `warmup`: the milliseconds of each whole step, and each
/// phase's median.
pub fn time_train_phases(step: &mut TrainStep, warmup: usize, reps: usize) -> Result<(Vec<f64>, StepPhases), String> {
    let (mut total, mut f, mut b, mut o) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for i in 0..warmup + reps {
        let t = Instant::now();
        let (_, p) = step.step_phases()?;
        if i >= warmup {
            total.push(ms(t));
            f.push(p.forward_ms);
            b.push(p.backward_ms);
            o.push(p.optimizer_ms);
        }
    }
    Ok((total, StepPhases { forward_ms: median(&f), backward_ms: median(&b), optimizer_ms: median(&o) }))
}

/// How a matrix product's operands are laid out: `Nn` is a layer's forward (`X · W`), `Tn`
/// its weight gradient (`Xᵀ · G`), `Nt` its input gradient (`G · Wᵀ`). The transposed operand
/// is a strided view, as autodiff hands it to the kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MatmulForm {
    Nn,
    Tn,
    Nt,
}

/// GFLOP/s of the CPU backend's matrix product `[m, k] · [k, n]` (2·m·k·n FLOPs) in `form`,
/// the median of `reps` products after one warm-up.
pub fn matmul_gflops(m: usize, k: usize, n: usize, form: MatmulForm, reps: usize) -> f64 {
    use burn::tensor::{Distribution, Tensor};
    let dev = Device::flex();
    let (a, b) = match form {
        MatmulForm::Nn => {
            (Tensor::<2>::random([m, k], Distribution::Default, &dev), Tensor::<2>::random([k, n], Distribution::Default, &dev))
        }
        MatmulForm::Tn => {
            (Tensor::<2>::random([k, m], Distribution::Default, &dev).transpose(), Tensor::<2>::random([k, n], Distribution::Default, &dev))
        }
        MatmulForm::Nt => {
            (Tensor::<2>::random([m, k], Distribution::Default, &dev), Tensor::<2>::random([n, k], Distribution::Default, &dev).transpose())
        }
    };
    let mut times = Vec::with_capacity(reps);
    for i in 0..=reps {
        let t = Instant::now();
        let c = a.clone().matmul(b.clone());
        let elapsed = ms(t);
        drop(c);
        if i > 0 {
            times.push(elapsed);
        }
    }
    2.0 * (m * k * n) as f64 / (median(&times) * 1e-3) / 1e9
}

/// Milliseconds per training step of [`TrainStep`], `reps` of them after `warmup`.
pub fn time_train_steps(step: &mut TrainStep, warmup: usize, reps: usize) -> Result<Vec<f64>, String> {
    let mut out = Vec::with_capacity(reps);
    for i in 0..warmup + reps {
        let t = Instant::now();
        step.step()?;
        if i >= warmup {
            out.push(ms(t));
        }
    }
    Ok(out)
}

/// The simulator's speed.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SimSpeed {
    /// Physics steps per second on the fullest scene (pouring into the container, two
    /// distractors) while the expert acts: the whole closed loop, IK and planning included.
    pub physics_steps_per_s: f64,
    /// Expert episodes per second over the ten variants in turn.
    pub expert_episodes_per_s: f64,
    /// Rigid bodies of the fullest scene.
    pub rigid_bodies: usize,
}

/// The fullest scene: pour into the container (cup, liquid drops, container, lid, distractors).
fn fullest(seed: u64) -> TaskSpec {
    let mut spec = TaskSpec::new(Variant::PourCupToContainer, seed);
    spec.distractors = Some(2);
    spec
}

/// Measures [`SimSpeed`] over `pour_episodes` episodes on the fullest scene and `episodes`
/// expert episodes.
pub fn sim_speed(pour_episodes: u64, episodes: u64) -> Result<SimSpeed, String> {
    let run =
        |spec: &TaskSpec| run_episode(spec, &mut ExpertPolicy::new(), &EpisodeConfig::default(), &mut |_, _| {}).map_err(|e| e.to_string());
    let (mut ticks, mut secs) = (0u64, 0.0f64);
    for i in 0..pour_episodes {
        let t = Instant::now();
        let ep = run(&fullest(i))?;
        secs += t.elapsed().as_secs_f64();
        ticks += ep.ticks;
    }
    let t = Instant::now();
    for i in 0..episodes {
        run(&TaskSpec::new(Variant::ALL[(i as usize) % Variant::ALL.len()], i))?;
    }
    let eps = episodes as f64 / t.elapsed().as_secs_f64();
    let task = Task::new(&fullest(0)).map_err(|e| e.to_string())?;
    let rigid_bodies = task.build().map_err(|e| e.to_string())?.phys().bodies.len();
    Ok(SimSpeed {
        physics_steps_per_s: (ticks as usize * PHYSICS_SUBSTEPS) as f64 / secs.max(1e-9),
        expert_episodes_per_s: eps,
        rigid_bodies,
    })
}

/// Closed-loop episodes per second of `policy` on the lid-closed Place variant (`episodes`
/// seeded episodes from `seed`, each to the horizon unless the task succeeds first).
pub fn policy_episodes_per_s(policy: &mut dyn Policy<SimScene>, seed: u64, episodes: u64) -> Result<f64, String> {
    let cfg = EpisodeConfig { stop_on_success: true, ..EpisodeConfig::default() };
    let t = Instant::now();
    for i in 0..episodes {
        run_episode(&TaskSpec::new(Variant::PlaceLidClosed, seed + i), policy, &cfg, &mut |_, _| {}).map_err(|e| e.to_string())?;
    }
    Ok(episodes as f64 / t.elapsed().as_secs_f64())
}
