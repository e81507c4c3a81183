//! Training (std, native): behaviour cloning of the expert's chunks with the paper's subtask
//! supervision, for any method and size, with checkpoints that can be resumed exactly.
//!
//! Batches are built from `lanes` episodes played side by side: each lane walks one
//! demonstration from its first query to its last, carrying the concept graph's state
//! (eq. 3's GRU hidden and a_{t-1}) as at inference; each step backpropagates through `bptt`
//! consecutive queries of every lane, and the gradient is cut between these windows (truncated
//! backpropagation through time). A lane then takes the next episode of a seeded shuffle.
//! Lanes start staggered, so a batch mixes early and late queries of different tasks.
pub mod dagger;
pub mod eval;
pub mod metrics;
pub mod trace;
pub mod vima;

use crate::data::demos::Dataset;
use crate::data::features::{suite_config, ModelSize};
use crate::model::tensors::to_vec;
use crate::model::weights::{self, WeightsError};
use crate::model::{GraphState, IstarConfig, IstarModel, Method, ModelError, ProjectorKind, PromptToken, StepInput, StepTarget};
use crate::prelude::*;
use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;
use std::vec::Vec;

pub use crate::model::Layout;
pub use metrics::{MetricsLog, Record};

/// The task suite a run trains on: it decides the model's inputs and its action head.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Suite {
    /// The real-world tasks (lid, container, stacking, pouring): action chunks at 25 Hz.
    #[default]
    RealWorld,
    /// The VIMA-style suite of [`crate::vima`]: multimodal prompts, pick-and-place primitives.
    Vima,
}

fn enc_projector() -> ProjectorKind {
    ProjectorKind::Enc
}

fn one() -> usize {
    1
}

fn deci_radians() -> f32 {
    10.0
}

fn unit() -> f64 {
    1.0
}

fn yes() -> bool {
    true
}

/// Everything that decides a training run. Defaults: the authors' release weighs the
/// structure (order) and subprompt terms at 0.1 against the action term at 1.0, λ = 0.01.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrainConfig {
    pub method: Method,
    pub size: ModelSize,
    /// The suite (absent in checkpoints written before VIMA: the real-world suite).
    #[serde(default)]
    pub suite: Suite,
    /// The subtask prompt projector (Enc, the paper's default, or EncDec).
    #[serde(default = "enc_projector")]
    pub projector: ProjectorKind,
    /// The methods with a subprompt projector share the lower half of the action policy's
    /// backbone as their concept encoder ([`IstarConfig::shared_layers`] = `n_layers / 2`)
    /// instead of running a second whole instance. `Stacked` keeps two: stacking them is what
    /// it tests. Absent in checkpoints written before it: two instances.
    #[serde(default)]
    pub shared_trunk: bool,
    /// The methods with a subprompt projector embed prompts in a space of half the backbone's
    /// width ([`IstarConfig::prompt_dim`] = `d_model / 2`), in which the concept graph and the
    /// projector run: they cost a quarter of the weights. Absent in checkpoints written before
    /// it: the backbone's width.
    #[serde(default)]
    pub narrow_prompt: bool,
    /// Optimizer steps.
    pub steps: usize,
    /// Episodes played side by side = batch size of each query.
    pub lanes: usize,
    /// Consecutive queries of every lane per optimizer step, backpropagated through together:
    /// the concept graph's state (eq. 3's GRU hidden and a_{t-1}) carries its gradient across
    /// them, and is cut between windows. Each step sees `lanes · bptt` samples, whatever the
    /// method. Absent in checkpoints written before it: 1.
    #[serde(default = "one")]
    pub bptt: usize,
    /// Scheduled sampling for the methods with a projector: the action policy reads the true
    /// subprompt instead of the projected one with a probability that falls linearly from 1 at
    /// step 0 to 0 at this fraction of the run (0 = always the projected one, as before).
    #[serde(default)]
    pub scheduled_sampling: f64,
    /// Weight of the pad target on the projected subprompt tokens past the true subprompt
    /// ([`IstarConfig::w_pad`]; 0 = unsupervised, as before).
    #[serde(default)]
    pub w_pad: f64,
    /// The chunk head's rotation scale ([`IstarConfig::rot_scale`]). Absent in checkpoints
    /// written before it: deci-radians, 10.
    #[serde(default = "deci_radians")]
    pub rot_scale: f32,
    /// Weight of the rotation dimensions in the chunk L1 loss ([`IstarConfig::w_rot`]). Absent
    /// in checkpoints written before it: 1.
    #[serde(default = "unit")]
    pub w_rot: f64,
    /// Gaussian smoothing of the primitive head's bin targets ([`IstarConfig::bin_sigma`]; 0 =
    /// one-hot, as before).
    #[serde(default)]
    pub bin_sigma: f32,
    /// Memory across queries ([`IstarConfig::memory`]). Absent in checkpoints written before
    /// it: on.
    #[serde(default = "yes")]
    pub memory: bool,
    /// Above the shared trunk, the action policy's layers also continue the trunk's goal-prompt
    /// states ([`IstarConfig::trunk_goal`]; only where the layout shares a trunk). Absent in
    /// checkpoints written before it: off.
    #[serde(default)]
    pub trunk_goal: bool,
    /// Word embeddings for the relational family's words as well as the suite's
    /// ([`crate::data::vocab::Vocab::relational`]); `istar train` sets it where a trained variant
    /// is relational. Absent in checkpoints written before it: off.
    #[serde(default)]
    pub relational_words: bool,
    /// The VIMA-style suite's models with the pointer head ([`crate::model::HeadKind::Pointer`])
    /// instead of VIMA's absolute bins. Absent in checkpoints written before it: off.
    #[serde(default)]
    pub pointer_head: bool,
    /// Peak learning rate (Adam), after a linear warm-up, then cosine decay to `min_lr`.
    pub lr: f64,
    pub warmup: usize,
    pub min_lr: f64,
    /// Gradient norm clipping.
    pub grad_clip: f32,
    /// L2 weight decay, added to every parameter's gradient before Adam (burn's
    /// `WeightDecayConfig`). An embedding that no training sample uses (an unseen word or
    /// object) then shrinks towards zero instead of staying at its random initialisation.
    /// 0 = none, as before.
    #[serde(default)]
    pub weight_decay: f64,
    pub w_action: f64,
    pub w_structure: f64,
    pub w_subprompt: f64,
    /// λ of eq. 7.
    pub lambda_entropy: f64,
    /// Seed of the initialisation and of the episode order.
    pub seed: u64,
    /// Steps between checkpoints (0 = only at the end).
    pub checkpoint_every: usize,
    /// Steps between metric records.
    pub log_every: usize,
}

impl TrainConfig {
    pub fn new(method: Method, size: ModelSize, seed: u64) -> Self {
        TrainConfig {
            method,
            size,
            suite: Suite::RealWorld,
            projector: ProjectorKind::Enc,
            shared_trunk: true,
            narrow_prompt: true,
            steps: 14_000,
            lanes: 8,
            bptt: 4,
            scheduled_sampling: 0.5,
            w_pad: 1.0,
            rot_scale: crate::data::features::ROT_SCALE,
            w_rot: 1.0,
            bin_sigma: 0.0,
            memory: true,
            trunk_goal: false,
            relational_words: false,
            pointer_head: false,
            lr: 1e-3,
            warmup: 100,
            min_lr: 2e-5,
            grad_clip: 1.0,
            weight_decay: 0.0,
            w_action: 1.0,
            w_structure: 0.1,
            w_subprompt: 0.1,
            lambda_entropy: 0.01,
            seed,
            checkpoint_every: 500,
            log_every: 25,
        }
    }

    /// The model configuration this run trains.
    pub fn model_config(&self) -> IstarConfig {
        let base = match self.suite {
            Suite::RealWorld if self.relational_words => {
                suite_config(self.method, self.size).with_vocab_size(crate::data::vocab::Vocab::relational().len())
            }
            Suite::RealWorld => suite_config(self.method, self.size),
            Suite::Vima => {
                let head = if self.pointer_head { crate::model::HeadKind::Pointer } else { crate::model::HeadKind::Primitive };
                crate::vima::input::vima_config_with(self.method, self.size, head)
            }
        };
        let projector = self.method.has_projector();
        let shared = if self.shared_trunk && projector { base.n_layers / 2 } else { 0 };
        let prompt_dim = if self.narrow_prompt && projector { base.d_model / 2 } else { 0 };
        base.with_projector(self.projector)
            .with_shared_layers(shared)
            .with_prompt_dim(prompt_dim)
            .with_w_action(self.w_action)
            .with_w_structure(self.w_structure)
            .with_w_subprompt(self.w_subprompt)
            .with_w_pad(self.w_pad)
            .with_rot_scale(self.rot_scale)
            .with_w_rot(self.w_rot)
            .with_bin_sigma(self.bin_sigma)
            .with_memory(self.memory)
            .with_trunk_goal(self.trunk_goal && shared > 0)
            .with_lambda_entropy(self.lambda_entropy)
    }

    /// The training configuration of `method`, `size` and `seed` in `layout`.
    pub fn with_layout(method: Method, size: ModelSize, seed: u64, layout: Layout) -> Self {
        let mut cfg = TrainConfig::new(method, size, seed);
        (cfg.shared_trunk, cfg.narrow_prompt) = layout.switches();
        cfg
    }

    /// The model configurations of `method` and `size` in each of `layouts`, one per distinct
    /// model (`goal` has one whatever the layout).
    pub fn layout_configs(method: Method, size: ModelSize, layouts: &[Layout]) -> Vec<IstarConfig> {
        let mut out: Vec<IstarConfig> = Vec::new();
        for &layout in layouts {
            let cfg = TrainConfig::with_layout(method, size, 0, layout).model_config();
            if !out.iter().any(|c| Layout::of(c) == Layout::of(&cfg)) {
                out.push(cfg);
            }
        }
        out
    }

    /// Learning rate at a step: linear warm-up, then cosine decay.
    pub fn lr_at(&self, step: usize) -> f64 {
        if step < self.warmup {
            return self.lr * (step + 1) as f64 / self.warmup as f64;
        }
        let span = (self.steps.saturating_sub(self.warmup)).max(1) as f64;
        let t = ((step - self.warmup) as f64 / span).min(1.0);
        self.min_lr + 0.5 * (self.lr - self.min_lr) * (1.0 + (core::f64::consts::PI * t).cos())
    }

    /// Probability at a step that a sample's action policy reads the true subprompt
    /// (scheduled sampling; 0 for methods without a projector).
    pub fn teacher_prob(&self, step: usize) -> f64 {
        if self.scheduled_sampling <= 0.0 || !self.method.has_projector() {
            return 0.0;
        }
        let end = self.scheduled_sampling * self.steps as f64;
        (1.0 - step as f64 / end.max(1.0)).clamp(0.0, 1.0)
    }

    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |m: &str| Err(TrainError::Config(m.into()));
        if self.steps == 0 || self.lanes == 0 || self.log_every == 0 || self.bptt == 0 {
            return bad("steps, lanes, bptt and log_every must be positive");
        }
        if self.bptt > 64 {
            return bad("bptt must be at most 64 queries");
        }
        if !(self.weight_decay >= 0.0 && self.weight_decay <= 1.0) {
            return bad("weight_decay must be from 0 to 1");
        }
        if !(0.0..=1.0).contains(&self.scheduled_sampling) {
            return bad("scheduled_sampling must be a fraction of the run in [0, 1]");
        }
        if !(self.w_pad >= 0.0 && self.w_pad.is_finite()) {
            return bad("w_pad must be a finite number >= 0");
        }
        if !(self.rot_scale > 0.0 && self.rot_scale.is_finite()) {
            return bad("rot_scale must be a positive number");
        }
        if !(self.w_rot >= 0.0 && self.w_rot.is_finite()) {
            return bad("w_rot must be a finite number >= 0");
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) || self.min_lr < 0.0 || self.min_lr > self.lr {
            return bad("need 0 <= min_lr <= lr and lr > 0");
        }
        for (n, w) in [
            ("w_action", self.w_action),
            ("w_structure", self.w_structure),
            ("w_subprompt", self.w_subprompt),
            ("lambda_entropy", self.lambda_entropy),
        ] {
            if !(w >= 0.0 && w.is_finite()) {
                return Err(TrainError::Config(format!("{n} must be a finite number >= 0, got {w}")));
            }
        }
        Ok(())
    }
}

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("bad training configuration: {0}")]
    Config(String),
    #[error("the dataset has no episodes")]
    EmptyData,
    #[error("model: {0}")]
    Model(#[from] ModelError),
    #[error("{0}")]
    Weights(#[from] WeightsError),
    #[error("checkpoint {path}: {what}")]
    Checkpoint { path: String, what: String },
    #[error("{path}: {err}")]
    Io { path: String, err: std::io::Error },
    #[error("training backend: {0}")]
    Backend(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |err| TrainError::Io { path: path.display().to_string(), err }
}

/// Where each lane is.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
struct Lane {
    episode: usize,
    query: usize,
}

/// The optimizer of a run: Adam with gradient-norm clipping, and L2 weight decay where asked.
pub fn optimizer(cfg: &TrainConfig) -> ModuleOptimizer {
    let decay = (cfg.weight_decay > 0.0).then(|| burn::optim::decay::WeightDecayConfig::new(cfg.weight_decay as f32));
    AdamConfig::new().with_grad_clipping(Some(GradientClippingConfig::Norm(cfg.grad_clip))).with_weight_decay(decay).init()
}

/// One slice of a training window: the current query of every lane, and which lanes start
/// an episode at it (their graph state is reset to h_0 = 0, a_0 = 0 first).
#[derive(Clone, Debug, Default)]
pub struct WindowSlice {
    pub inputs: Vec<StepInput>,
    pub subtasks: Vec<Vec<PromptToken>>,
    pub targets: Vec<StepTarget>,
    pub fresh: Vec<bool>,
}

impl WindowSlice {
    pub fn with_capacity(lanes: usize) -> Self {
        Self {
            inputs: Vec::with_capacity(lanes),
            subtasks: Vec::with_capacity(lanes),
            targets: Vec::with_capacity(lanes),
            fresh: Vec::new(),
        }
    }

    /// Adds one lane's query.
    pub fn push(&mut self, s: &crate::data::demos::Sample) {
        self.inputs.push(s.input.clone());
        self.subtasks.push(s.subtasks.clone());
        self.targets.push(s.target());
    }
}

/// The loss of one training window of `slices.len()` (`bptt`) slices: the mean over the
/// slices of each slice's mean loss, and the graph state after the last one (still attached:
/// the caller detaches it after the step, which cuts the gradient between windows).
///
/// A `stateful` method (a pre-action module with memory) runs the slices in turn, carrying
/// eq. 3's state. A stateless one sees the window as one batch of `lanes · bptt` samples: the
/// same loss (the mean over equal slices), in one forward pass instead of `bptt` small ones.
/// With probability `p_teacher` a sample's policy reads its true subprompt (scheduled
/// sampling); `acc` gets each forward pass's losses.
#[allow(clippy::too_many_arguments)]
pub fn window_loss(
    model: &IstarModel,
    stateful: bool,
    slices: Vec<WindowSlice>,
    mut states: Option<GraphState>,
    p_teacher: f64,
    mix_rng: &mut ChaCha8Rng,
    acc: &mut metrics::Accumulator,
    dev: &Device,
) -> Result<(Tensor<1>, Option<GraphState>), ModelError> {
    let bptt = slices.len();
    let d = model.cfg.d_model;
    let batches = if stateful {
        slices
    } else {
        let mut all = WindowSlice::with_capacity(slices.iter().map(|s| s.inputs.len()).sum());
        for s in slices {
            all.inputs.extend(s.inputs);
            all.subtasks.extend(s.subtasks);
            all.targets.extend(s.targets);
        }
        vec![all]
    };
    let mut window: Option<Tensor<1>> = None;
    for s in batches {
        let state = if stateful { states.take().map(|st| reset_fresh(st, &s.fresh, d, dev)) } else { None };
        let subs = (model.cfg.method == Method::Subs).then_some(s.subtasks.as_slice());
        let n = s.inputs.len();
        let mix: Vec<bool> = (0..n).map(|_| p_teacher > 0.0 && mix_rng.random_bool(p_teacher)).collect();
        let (out, losses) = model.forward_train_mixed(&s.inputs, state, subs, &s.targets, Some(&mix))?;
        acc.add(&metrics::StepLosses::read(&losses), n);
        states = out.state;
        // Stateful: the window's sum of slice means, divided by `bptt` below; stateless: the
        // whole window's mean, multiplied by `bptt` here to match.
        let total = if stateful { losses.total } else { losses.total.mul_scalar(bptt as f32) };
        window = Some(match window {
            Some(w) => w + total,
            None => total,
        });
    }
    let window = window.ok_or(ModelError::EmptyBatch)?;
    Ok((window.div_scalar(bptt as f32), states))
}

/// A carried graph state with the lanes that start an episode (`fresh`) reset to h_0 = 0,
/// a_0 = 0.
fn reset_fresh(st: GraphState, fresh: &[bool], d: usize, dev: &Device) -> GraphState {
    let b = fresh.len();
    let keep: Vec<f32> = fresh.iter().map(|f| if *f { 0.0 } else { 1.0 }).collect();
    let mask2 = Tensor::<2>::from_data(TensorData::new(keep.clone(), [b, 1]), dev);
    let mask3 = Tensor::<3>::from_data(TensorData::new(keep, [b, 1, 1]), dev);
    GraphState {
        hidden: st.hidden.map(|h| {
            let dims = h.dims();
            h * mask3.expand(dims)
        }),
        action: st.action * mask2.expand([b, d]),
    }
}

/// The resumable part of a run besides the weights and the optimizer.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Progress {
    config: TrainConfig,
    step: usize,
    epoch: u64,
    cursor: usize,
    lanes: Vec<Lane>,
    /// Whether each lane's state must be reset before its next query.
    fresh: Vec<bool>,
    elapsed_s: f64,
    /// Episodes and samples of the dataset it was trained on (checked on resume).
    data_episodes: usize,
    data_samples: usize,
}

/// The episode order of an epoch.
fn order(seed: u64, epoch: u64, n: usize) -> Vec<usize> {
    let mut o: Vec<usize> = (0..n).collect();
    o.shuffle(&mut ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ epoch));
    o
}

/// The outcome of a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainSummary {
    pub config: TrainConfig,
    pub steps: usize,
    pub samples_seen: usize,
    pub seconds: f64,
    pub final_record: Option<Record>,
    pub params: usize,
    pub weights: String,
}

/// A training run writing into `out` (checkpoints, metrics, the final weights).
pub struct Trainer<'a> {
    cfg: TrainConfig,
    data: &'a Dataset,
    out: PathBuf,
    backend: TrainBackend,
}

/// Where a run's training step computes. The run's code is the same on either: its batches,
/// losses, optimizer and checkpoints, which either backend resumes. Its initial weights are
/// drawn on the CPU from the run's seed on both, but a wgpu run does not start from the Flex
/// run's weights of that seed: burn draws a model's parameters lazily, in the order of their
/// first use, and moving them to the GPU draws them in the order of the weight file instead.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TrainBackend {
    /// burn's Flex CPU backend (the default; what every reported run trained on).
    #[default]
    Flex,
    /// burn-wgpu (a GPU through Vulkan, Metal or DirectX); needs the `wgpu` cargo feature.
    Wgpu,
}

impl TrainBackend {
    pub fn name(self) -> &'static str {
        match self {
            TrainBackend::Flex => "flex",
            TrainBackend::Wgpu => "wgpu",
        }
    }

    /// The autodiff device the step runs on; a clear error where this build or machine has none.
    pub fn device(self) -> Result<Device, TrainError> {
        match self {
            TrainBackend::Flex => Ok(Device::flex().autodiff()),
            #[cfg(feature = "wgpu")]
            TrainBackend::Wgpu => {
                // burn's wgpu runtime is initialised once per process; every run and DAgger
                // round after the first reuses its device.
                static WGPU: std::sync::OnceLock<Result<Device, String>> = std::sync::OnceLock::new();
                WGPU.get_or_init(|| Device::wgpu_options().init().map_err(|e| e.to_string()))
                    .clone()
                    .map(|d| d.autodiff())
                    .map_err(|e| TrainError::Backend(format!("no wgpu device: {e}")))
            }
            #[cfg(not(feature = "wgpu"))]
            TrainBackend::Wgpu => Err(TrainError::Backend(
                "this build has no wgpu backend: build istar with `--features wgpu` (cargo build --release -p istar-core --features wgpu)"
                    .into(),
            )),
        }
    }

    /// A run's initial model on `dev` (this backend's [`TrainBackend::device`]): Flex's
    /// generator draws the weights from `seed` on either backend, so that a seed starts the
    /// same model on every GPU; there they move as a weight file would (see [`TrainBackend`]
    /// for why that is not the Flex run's model).
    pub fn init_seeded(self, mcfg: &IstarConfig, dev: &Device, seed: u64) -> Result<IstarModel, TrainError> {
        match self {
            TrainBackend::Flex => Ok(IstarModel::init_seeded(mcfg, dev, seed)?),
            TrainBackend::Wgpu => {
                let cpu = IstarModel::init_seeded(mcfg, &Device::flex().autodiff(), seed)?;
                Ok(weights::from_bytes(&weights::to_bytes(&cpu)?, dev, Some(mcfg))?)
            }
        }
    }
}

impl core::str::FromStr for TrainBackend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "flex" | "cpu" => Ok(TrainBackend::Flex),
            "wgpu" | "gpu" => Ok(TrainBackend::Wgpu),
            _ => Err(format!("unknown backend '{s}' (flex or wgpu)")),
        }
    }
}

/// Name of the final weight file in the output folder.
pub const FINAL_WEIGHTS: &str = "model.istar";
const CHECKPOINT_DIR: &str = "checkpoint";

impl<'a> Trainer<'a> {
    pub fn new(cfg: TrainConfig, data: &'a Dataset, out: &Path) -> Result<Self, TrainError> {
        cfg.validate()?;
        if data.episodes.is_empty() {
            return Err(TrainError::EmptyData);
        }
        std::fs::create_dir_all(out).map_err(io(out))?;
        // Fail now, not after an hour, if the folder is not writable.
        let probe = out.join(".write-test");
        std::fs::write(&probe, b"").map_err(io(&probe))?;
        let _ = std::fs::remove_file(&probe);
        Ok(Self { cfg, data, out: out.to_path_buf(), backend: TrainBackend::Flex })
    }

    /// The same run with its step on `backend`.
    pub fn with_backend(mut self, backend: TrainBackend) -> Self {
        self.backend = backend;
        self
    }

    /// The checkpoint folder of a run's output folder.
    pub fn checkpoint_path(out: &Path) -> PathBuf {
        out.join(CHECKPOINT_DIR)
    }

    /// The step of the checkpoint in `out`, if there is one.
    pub fn checkpoint_step(out: &Path) -> Option<usize> {
        let bytes = std::fs::read(Self::checkpoint_path(out).join("progress.json")).ok()?;
        let p: Progress = serde_json::from_slice(&bytes).ok()?;
        Some(p.step)
    }

    /// Whether `out` holds this configuration's finished run (its final weights and a
    /// checkpoint at the last step); returns the run's training time in seconds.
    pub fn finished(out: &Path, cfg: &TrainConfig) -> Option<f64> {
        let bytes = std::fs::read(Self::checkpoint_path(out).join("progress.json")).ok()?;
        let p: Progress = serde_json::from_slice(&bytes).ok()?;
        (p.config == *cfg && p.step == cfg.steps && out.join(FINAL_WEIGHTS).exists()).then_some(p.elapsed_s)
    }

    /// Runs to `cfg.steps`, from the checkpoint in the output folder if `resume` is set.
    /// `on_record` sees each metrics record (for a progress bar).
    pub fn run(&self, resume: bool, on_record: &mut dyn FnMut(&Record)) -> Result<TrainSummary, TrainError> {
        self.run_until(resume, None, on_record)
    }

    /// As [`Trainer::run`], but stops (with a checkpoint, as if interrupted) after step `until`.
    pub fn run_until(&self, resume: bool, until: Option<usize>, on_record: &mut dyn FnMut(&Record)) -> Result<TrainSummary, TrainError> {
        let cfg = &self.cfg;
        let last = until.unwrap_or(cfg.steps).min(cfg.steps);
        let mcfg = cfg.model_config();
        let dev = self.backend.device()?;
        let n_eps = self.data.episodes.len();
        let mut optim = optimizer(cfg);
        let ckpt = Self::checkpoint_path(&self.out);
        let (mut model, mut progress, mut states) = if resume {
            let (m, o, p, s) = load_checkpoint(&ckpt, &dev, cfg, &mcfg)?;
            // DAgger grows the dataset between rounds (new episodes after the old ones); it never
            // shrinks, and the episodes the lanes are in must still be there.
            if p.data_episodes > n_eps || p.data_samples > self.data.samples.len() || p.lanes.iter().any(|l| l.episode >= n_eps) {
                return Err(TrainError::Checkpoint {
                    path: ckpt.display().to_string(),
                    what: format!(
                        "it was trained on {} episodes / {} samples, this dataset has {} / {}: use the same demonstrations (and DAgger rounds)",
                        p.data_episodes, p.data_samples, n_eps, self.data.samples.len()
                    ),
                });
            }
            optim = optim
                .from_bytes(o)
                .map_err(|e| TrainError::Checkpoint { path: ckpt.display().to_string(), what: format!("optimizer state: {e:?}") })?;
            let mut p = p;
            p.data_episodes = n_eps;
            p.data_samples = self.data.samples.len();
            (m, p, s)
        } else {
            let m = self.backend.init_seeded(&mcfg, &dev, cfg.seed)?;
            let o = order(cfg.seed, 0, n_eps);
            // Staggered start: lane i begins i/lanes of the way into its first episode.
            let lanes: Vec<Lane> = (0..cfg.lanes)
                .map(|i| {
                    let episode = o[i % n_eps];
                    let (a, b) = self.data.episodes[episode];
                    Lane { episode, query: (b - a) * i / cfg.lanes }
                })
                .collect();
            let p = Progress {
                config: cfg.clone(),
                step: 0,
                epoch: 0,
                cursor: cfg.lanes.min(n_eps),
                fresh: vec![true; cfg.lanes],
                lanes,
                elapsed_s: 0.0,
                data_episodes: n_eps,
                data_samples: self.data.samples.len(),
            };
            (m, p, None)
        };
        let mut log = MetricsLog::open(&self.out, resume && progress.step > 0)?;
        log.truncate_after(progress.step)?;
        let t0 = Instant::now();
        let base_elapsed = progress.elapsed_s;
        let mut acc = metrics::Accumulator::default();
        let stateful = cfg.method.has_pre_action() && mcfg.memory;
        let b = cfg.lanes;
        while progress.step < last {
            let step = progress.step;
            let lr = cfg.lr_at(step);
            let p_teacher = cfg.teacher_prob(step);
            let mut mix_rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_mul(0x2545_f491_4f6c_dd1d) ^ step as u64 ^ 0x5c4e_d5a3);
            // The window: the current query of every lane, `bptt` times, advancing the lanes.
            let mut slices = Vec::with_capacity(cfg.bptt);
            for _ in 0..cfg.bptt {
                let mut slice = WindowSlice { fresh: progress.fresh.clone(), ..WindowSlice::with_capacity(b) };
                for lane in &progress.lanes {
                    let (a, _) = self.data.episodes[lane.episode];
                    slice.push(&self.data.samples[a + lane.query]);
                }
                slices.push(slice);
                for (i, lane) in progress.lanes.iter_mut().enumerate() {
                    let (a, e) = self.data.episodes[lane.episode];
                    lane.query += 1;
                    progress.fresh[i] = false;
                    if a + lane.query >= e {
                        if progress.cursor >= n_eps {
                            progress.epoch += 1;
                            progress.cursor = 0;
                        }
                        lane.episode = order(cfg.seed, progress.epoch, n_eps)[progress.cursor];
                        lane.query = 0;
                        progress.cursor += 1;
                        progress.fresh[i] = true;
                    }
                }
            }
            let (loss, next) = window_loss(&model, stateful, slices, states.take(), p_teacher, &mut mix_rng, &mut acc, &dev)?;
            states = next;
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(lr, model, grads);
            // Truncated backpropagation through time: the gradient is cut between windows.
            states = states.map(GraphState::detach);
            progress.step += 1;
            progress.elapsed_s = base_elapsed + t0.elapsed().as_secs_f64();
            if progress.step % cfg.log_every == 0 || progress.step == cfg.steps {
                let r = acc.take(progress.step, progress.epoch, lr, progress.elapsed_s);
                log.write(&r)?;
                on_record(&r);
            }
            let at_checkpoint = cfg.checkpoint_every > 0 && progress.step % cfg.checkpoint_every == 0;
            if at_checkpoint || progress.step == last {
                let o = optim
                    .into_bytes()
                    .map_err(|e| TrainError::Checkpoint { path: ckpt.display().to_string(), what: format!("optimizer state: {e:?}") })?;
                save_checkpoint(&ckpt, &model, &o, &progress, states.as_ref())?;
            }
        }
        let weights_path = self.out.join(FINAL_WEIGHTS);
        if progress.step == cfg.steps {
            weights::save(&model, &weights_path)?;
        }
        log.plot(&self.out)?;
        Ok(TrainSummary {
            config: cfg.clone(),
            steps: progress.step,
            samples_seen: progress.step * b * cfg.bptt,
            seconds: progress.elapsed_s,
            final_record: log.last().cloned(),
            params: model.param_counts().total,
            weights: weights_path.display().to_string(),
        })
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".partial");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

fn state_bytes(state: Option<&GraphState>) -> Vec<u8> {
    let mut out = Vec::new();
    let mut put = |v: Option<Vec<f32>>, dims: Vec<usize>| {
        let v = v.unwrap_or_default();
        out.extend_from_slice(&(dims.len() as u32).to_le_bytes());
        for d in &dims {
            out.extend_from_slice(&(*d as u64).to_le_bytes());
        }
        out.extend_from_slice(&(v.len() as u64).to_le_bytes());
        for x in v {
            out.extend_from_slice(&x.to_le_bytes());
        }
    };
    match state {
        Some(s) => {
            put(s.hidden.as_ref().map(|h| to_vec(h.clone())), s.hidden.as_ref().map(|h| h.dims().to_vec()).unwrap_or_default());
            put(Some(to_vec(s.action.clone())), s.action.dims().to_vec());
        }
        None => {
            put(None, vec![]);
            put(None, vec![]);
        }
    }
    out
}

fn read_state(bytes: &[u8], dev: &Device) -> Option<Option<GraphState>> {
    let mut at = 0usize;
    let mut take = |n: usize| -> Option<&[u8]> {
        let s = bytes.get(at..at + n)?;
        at += n;
        Some(s)
    };
    let mut parts: Vec<(Vec<usize>, Vec<f32>)> = Vec::new();
    for _ in 0..2 {
        let rank = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
        if rank > 4 {
            return None;
        }
        let mut dims = Vec::new();
        for _ in 0..rank {
            dims.push(u64::from_le_bytes(take(8)?.try_into().ok()?) as usize);
        }
        let len = u64::from_le_bytes(take(8)?.try_into().ok()?) as usize;
        if len != dims.iter().product::<usize>() && !(rank == 0 && len == 0) {
            return None;
        }
        let raw = take(len.checked_mul(4)?)?;
        parts.push((dims, raw.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()));
    }
    let (hd, hv) = parts[0].clone();
    let (ad, av) = parts[1].clone();
    if ad.is_empty() {
        return Some(None);
    }
    let hidden = (hd.len() == 3).then(|| Tensor::<3>::from_data(TensorData::new(hv, [hd[0], hd[1], hd[2]]), dev));
    let action = Tensor::<2>::from_data(TensorData::new(av, [*ad.first()?, *ad.get(1)?]), dev);
    Some(Some(GraphState { hidden, action }))
}

/// A checkpoint is a folder: weights, optimizer state, lane states and `progress.json`. It is
/// written as `<folder>.partial` and renamed into place, so it is whole or absent.
fn save_checkpoint(
    dir: &Path,
    model: &IstarModel,
    optim: &[u8],
    progress: &Progress,
    states: Option<&GraphState>,
) -> Result<(), TrainError> {
    let mut tmp = dir.as_os_str().to_owned();
    tmp.push(".partial");
    let tmp = PathBuf::from(tmp);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    std::fs::write(tmp.join("model.istar"), weights::to_bytes(model)?).map_err(io(&tmp))?;
    std::fs::write(tmp.join("optimizer.bpk"), optim).map_err(io(&tmp))?;
    std::fs::write(tmp.join("lanes.bin"), state_bytes(states)).map_err(io(&tmp))?;
    let json = serde_json::to_vec_pretty(progress).expect("progress serialises");
    std::fs::write(tmp.join("progress.json"), json).map_err(io(&tmp))?;
    let old = dir.with_extension("old");
    if dir.exists() {
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        std::fs::rename(dir, &old).map_err(io(dir))?;
    }
    std::fs::rename(&tmp, dir).map_err(io(dir))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    Ok(())
}

type Loaded = (IstarModel, burn::tensor::Bytes, Progress, Option<GraphState>);

fn load_checkpoint(dir: &Path, dev: &Device, cfg: &TrainConfig, mcfg: &IstarConfig) -> Result<Loaded, TrainError> {
    let bad = |what: String| TrainError::Checkpoint { path: dir.display().to_string(), what };
    if !dir.join("progress.json").exists() {
        return Err(bad("no checkpoint here (progress.json missing); train without --resume first".into()));
    }
    let read = |name: &str| std::fs::read(dir.join(name)).map_err(|e| bad(format!("{name}: {e}")));
    let progress: Progress = serde_json::from_slice(&read("progress.json")?).map_err(|e| bad(format!("progress.json: {e}")))?;
    let mut want = progress.config.clone();
    want.steps = cfg.steps;
    if want != *cfg {
        return Err(bad(format!(
            "it was written by another configuration (only --steps may change on resume): checkpoint has {}, asked for {}",
            serde_json::to_string(&progress.config).unwrap_or_default(),
            serde_json::to_string(cfg).unwrap_or_default()
        )));
    }
    if progress.lanes.len() != cfg.lanes || progress.fresh.len() != cfg.lanes {
        return Err(bad("lane count does not match".into()));
    }
    let model = weights::from_bytes(&read("model.istar")?, dev, Some(mcfg))?;
    let optim = burn::tensor::Bytes::from_bytes_vec(read("optimizer.bpk")?);
    let states = read_state(&read("lanes.bin")?, dev).ok_or_else(|| bad("lanes.bin is malformed".into()))?;
    Ok((model, optim, progress, states))
}
