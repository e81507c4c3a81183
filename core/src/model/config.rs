//! Configuration: sizes, method, loss weights.

#[allow(unused_imports)]
use crate::prelude::*;
use burn::config::Config;

use super::ModelError;

/// The methods of the paper's comparison, as configurations of one code path.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum Method {
    /// Full iSTAR: pre-action backbone + concept graph + projector; the policy is conditioned on
    /// goal ++ projected subprompts.
    Istar,
    /// No pre-action module; the policy sees the goal prompt only.
    Goal,
    /// No pre-action module; the policy sees goal ++ a canonical subtask list given by the caller.
    Subs,
    /// A pre-action backbone copy stacked on the policy: its node outputs become extra prompt
    /// tokens through a linear map. No graph, no subtask supervision.
    Stacked,
    /// iSTAR without the concept graph: the projector reads the concepts directly.
    NoGraph,
    /// iSTAR without the alignment term of eq. 7.
    NoAlign,
    /// iSTAR without the order-entropy term of eq. 7 (λ = 0).
    NoEntropy,
}

impl Method {
    /// All methods, in the paper's table order.
    pub const ALL: [Method; 7] =
        [Method::Goal, Method::Subs, Method::Stacked, Method::Istar, Method::NoGraph, Method::NoAlign, Method::NoEntropy];
    /// Uses the pre-action backbone (eq. 1).
    pub fn has_pre_action(self) -> bool {
        !matches!(self, Method::Goal | Method::Subs)
    }
    /// Uses the concept graph (eqs. 2–6) and hence the structure loss (eq. 7).
    pub fn has_graph(self) -> bool {
        matches!(self, Method::Istar | Method::NoAlign | Method::NoEntropy)
    }
    /// Uses the subtask prompt projector (and the subprompt loss).
    pub fn has_projector(self) -> bool {
        self.has_graph() || self == Method::NoGraph
    }
    /// Feeds the pre-action node outputs to the policy through a linear map.
    pub fn has_stack_bridge(self) -> bool {
        self == Method::Stacked
    }
    /// Keeps the alignment (softmax-over-nodes) term of eq. 7.
    pub fn has_alignment(self) -> bool {
        self.has_graph() && self != Method::NoAlign
    }
    /// Keeps the order-entropy term of eq. 7.
    pub fn has_entropy(self) -> bool {
        self.has_graph() && self != Method::NoEntropy
    }
    /// Short name as in the tables.
    pub fn name(self) -> &'static str {
        match self {
            Method::Istar => "istar",
            Method::Goal => "goal",
            Method::Subs => "subs",
            Method::Stacked => "stacked",
            Method::NoGraph => "no-graph",
            Method::NoAlign => "no-align",
            Method::NoEntropy => "no-entropy",
        }
    }
}

/// Subtask prompt projector variant.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum ProjectorKind {
    /// S learned queries cross-attend to the graph output in one pass (paper default).
    Enc,
    /// Autoregressive: each of S steps attends to the graph output and the tokens so far.
    EncDec,
}

/// Action head variant.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum HeadKind {
    /// OpenVLA-OFT style: MLP-ResNet → K × action_dim continuous actions, L1 loss.
    Chunk,
    /// VIMA style: pick and place poses as discrete bins, cross-entropy.
    Primitive,
    /// A documented deviation from VIMA's head (issue 21): each pose points at an object token
    /// (attention of the readout over the policy's final object-token states: the scene's
    /// objects and those the prompt's images show) and adds a small offset (`offset_bins` per
    /// axis over ±`offset_range`) and a heading in bins; cross-entropy on each. The pose is the
    /// token's position plus the offset.
    Pointer,
}

/// The most heads, layers or poses a configuration may ask for ([`IstarConfig::validate`]).
pub const MAX_COUNT: usize = 64;
/// The largest width, length or bin count a configuration may ask for.
pub const MAX_SIZE: usize = 1 << 16;

/// Everything that sizes and weighs the model.
#[derive(Config, Debug)]
pub struct IstarConfig {
    /// Which method this model implements.
    pub method: Method,
    /// Closed word vocabulary size.
    #[config(default = 128)]
    pub vocab_size: usize,
    /// Maximum goal prompt length (also the maximum length of a caller-given subtask list).
    #[config(default = 32)]
    pub max_prompt_len: usize,
    /// Maximum number of object slots.
    #[config(default = 8)]
    pub max_objects: usize,
    /// Features per object slot; the first 3 are its position.
    #[config(default = 16)]
    pub obj_feat_dim: usize,
    /// Proprioception size.
    #[config(default = 7)]
    pub proprio_dim: usize,
    /// Model width (backbones, concepts, prompt embeddings).
    #[config(default = 192)]
    pub d_model: usize,
    /// Attention heads of the backbones.
    #[config(default = 6)]
    pub n_heads: usize,
    /// Transformer layers per backbone.
    #[config(default = 4)]
    pub n_layers: usize,
    /// Feed-forward width of the backbones.
    #[config(default = 768)]
    pub d_ff: usize,
    /// Lower layers of the action policy's backbone that the pre-action module shares with it
    /// (the trunk). 0: two separate instances of `n_layers` layers each. k > 0: the concepts of
    /// eq. 1 are read after layer k of the policy's own backbone, and its layers k+1..n_layers
    /// act on the subprompt and the trunk's scene tokens, as in the paper's OpenVLA-OFT
    /// integration ("Model Integration and Architectural Details": the lower layers extract the
    /// prompt embeddings, the remaining layers are reused for action generation).
    #[config(default = 0)]
    pub shared_layers: usize,
    /// Above a shared trunk: the action policy's own layers also continue the trunk's states of
    /// the goal prompt's tokens, beside its object and proprio states and the subprompt, as the
    /// upper layers of the paper's OpenVLA-OFT integration continue the whole sequence. Off,
    /// they read the goal only through what the trunk wrote into the scene states (files
    /// written before the field). Needs `shared_layers` > 0.
    #[config(default = false)]
    pub trunk_goal: bool,
    /// Width of the prompt-embedding space: the words and object references of a prompt, the
    /// subprompts that the projector predicts, and the concept graph, whose gated nodes eq. 7
    /// aligns with prompt embeddings. 0: `d_model`. When narrower, a backbone reads prompt tokens
    /// through one linear lift to `d_model` ([`super::encoder::PromptEncoder::lift`]), and the
    /// concepts of eq. 1 are projected into the prompt space (as the authors' release projects its
    /// concept tokens to its prompt encoder's width).
    #[config(default = 0)]
    pub prompt_dim: usize,
    /// Attention heads of the concept graph (eq. 6) and projector.
    #[config(default = 4)]
    pub graph_heads: usize,
    /// Hidden width of the edge MLP.
    #[config(default = 32)]
    pub edge_hidden: usize,
    /// Use pairwise edge embeddings E in eq. 6.
    #[config(default = true)]
    pub use_edges: bool,
    /// Memory across queries: the concept graph's GRU hidden h_{t-1} (eq. 3) and the previous
    /// action concept a_{t-1} (eq. 1) carry from one query of an episode to the next. Off,
    /// every query starts from h_0 = 0 and a_0 = 0, as the first query of an episode does: the
    /// model is a function of the current observation and prompt alone, as `goal` and `subs`
    /// are. Files written before the field have memory.
    #[config(default = true)]
    pub memory: bool,
    /// Subprompt length S.
    #[config(default = 15)]
    pub subprompt_len: usize,
    /// Projector variant.
    #[config(default = "ProjectorKind::Enc")]
    pub projector: ProjectorKind,
    /// Action head variant.
    #[config(default = "HeadKind::Chunk")]
    pub head: HeadKind,
    /// Action chunk length K.
    #[config(default = 25)]
    pub chunk_len: usize,
    /// Action dimension.
    #[config(default = 7)]
    pub action_dim: usize,
    /// Scale of the chunk head's rotation targets: the rotation accumulated over a chunk, in
    /// radians, times this ([`crate::data::features::action_scale`]). Files written before it
    /// regressed deci-radians: 10.
    #[config(default = 10.0)]
    pub rot_scale: f32,
    /// Hidden width of the action head.
    #[config(default = 256)]
    pub head_hidden: usize,
    /// Position bins along x (primitive head).
    #[config(default = 50)]
    pub x_bins: usize,
    /// Position bins along y (primitive head).
    #[config(default = 100)]
    pub y_bins: usize,
    /// Rotation bins (primitive head).
    #[config(default = 50)]
    pub rot_bins: usize,
    /// Poses per primitive (pick, place).
    #[config(default = 2)]
    pub n_poses: usize,
    /// Offset bins per axis around the token a pose points at (pointer head): 41 over ±0.2 m,
    /// bins of about 1 cm (a third of the suite's 3 cm pose tolerance).
    #[config(default = 41)]
    pub offset_bins: usize,
    /// Half-range of the pointer head's offsets, metres: bins cover ±this. A "restore" puts an
    /// object back where it started, which no token of the scene or the prompt marks; 0.2 m
    /// holds every oracle primitive of the training tasks (`the_oracles_primitives_survive_the_pointer_targets`).
    #[config(default = 0.2)]
    pub offset_range: f32,
    /// Gaussian smoothing of the primitive head's bin targets: the standard deviation, in
    /// bins, of the target distribution around the true bin (rotations wrap around); 0 is
    /// VIMA's one-hot target. A prediction one bin off then costs less than one far off.
    #[config(default = 0.0)]
    pub bin_sigma: f32,
    /// Weight of the action loss.
    #[config(default = 1.0)]
    pub w_action: f64,
    /// Weight of the rotation dimensions within the chunk head's L1 loss (translations and the
    /// gripper weigh 1). With `rot_scale` it separates the size of what the head regresses from
    /// how much a rotation error costs: L1 is homogeneous, so `rot_scale` 1 with `w_rot` 10
    /// costs a rotation error as `rot_scale` 10 does.
    #[config(default = 1.0)]
    pub w_rot: f64,
    /// Weight of the structure loss (eq. 7).
    #[config(default = 0.1)]
    pub w_structure: f64,
    /// Weight of the subprompt loss.
    #[config(default = 0.1)]
    pub w_subprompt: f64,
    /// Weight, within the subprompt loss, of the pad target: the projected tokens past the true
    /// subprompt are pulled to zero (0 leaves them unsupervised, as models trained before it).
    #[config(default = 0.0)]
    pub w_pad: f64,
    /// λ of eq. 7 (order-gate entropy).
    #[config(default = 0.01)]
    pub lambda_entropy: f64,
    /// Temperature of sim(·,·) in eq. 7 (cosine / temperature).
    #[config(default = 0.1)]
    pub temperature: f64,
}

impl IstarConfig {
    /// VIMA-Small-like size: ≈ 2.0M parameters for `Goal`.
    pub fn small(method: Method) -> Self {
        Self::new(method)
    }

    /// VIMA-Large-like size: ≈ 4.5M parameters for `Goal`, ≈ iSTAR on the small backbone (4.6M).
    pub fn large(method: Method) -> Self {
        Self::new(method).with_d_model(256).with_n_heads(8).with_n_layers(5).with_d_ff(1152)
    }

    /// The small backbone at two thirds of its width (128, 4 heads of 32, feed-forward 512; four
    /// layers and the head as small's): ≈ 1.0M parameters for `Goal`. What the training budget
    /// buys at less arithmetic per step (`istar train --size narrow`, docs/results/budget.md).
    pub fn narrow(method: Method) -> Self {
        Self::new(method).with_d_model(128).with_n_heads(4).with_d_ff(512)
    }

    /// A tiny model for tests.
    pub fn tiny(method: Method) -> Self {
        Self::new(method)
            .with_vocab_size(32)
            .with_max_prompt_len(8)
            .with_max_objects(4)
            .with_obj_feat_dim(6)
            .with_d_model(32)
            .with_n_heads(2)
            .with_n_layers(1)
            .with_d_ff(64)
            .with_graph_heads(2)
            .with_edge_hidden(8)
            .with_subprompt_len(4)
            .with_chunk_len(3)
            .with_head_hidden(32)
            .with_x_bins(5)
            .with_y_bins(6)
            .with_rot_bins(4)
    }

    /// Reads a configuration as weight files store it (JSON). A field that the file lacks, one
    /// added after it was written, takes its default, and every default reproduces the model
    /// from before its field existed (`shared_layers` 0: two whole instances).
    pub fn from_json(json: &[u8]) -> Result<Self, String> {
        let mut value: serde_json::Value = serde_json::from_slice(json).map_err(|e| e.to_string())?;
        let method = value
            .get("method")
            .cloned()
            .ok_or_else(|| "missing field `method`".to_string())
            .and_then(|m| serde_json::from_value::<Method>(m).map_err(|e| e.to_string()))?;
        let defaults = serde_json::to_value(Self::new(method)).map_err(|e| e.to_string())?;
        if let (Some(fields), serde_json::Value::Object(defaults)) = (value.as_object_mut(), defaults) {
            for (key, default) in defaults {
                fields.entry(key).or_insert(default);
            }
        }
        serde_json::from_value(value).map_err(|e| e.to_string())
    }

    /// The backbone layout, as the reports name it: "one-instance" (no pre-action module),
    /// "shared-trunk" or "two-instances".
    pub fn layout(&self) -> &'static str {
        match (self.method.has_pre_action(), self.shared_layers > 0) {
            (false, _) => "one-instance",
            (true, true) => "shared-trunk",
            (true, false) => "two-instances",
        }
    }

    /// Width of the prompt-embedding space, of the concept graph and of the projector
    /// (`prompt_dim`, or `d_model` when it is 0).
    pub fn prompt_width(&self) -> usize {
        if self.prompt_dim == 0 {
            self.d_model
        } else {
            self.prompt_dim
        }
    }

    /// Prompt tokens need a lift to `d_model` before a backbone reads them.
    pub fn lifts_prompt(&self) -> bool {
        self.prompt_width() != self.d_model
    }

    /// Layers of the pre-action backbone: the shared trunk, or a whole instance.
    pub fn pre_action_layers(&self) -> usize {
        if self.shared_layers > 0 {
            self.shared_layers
        } else {
            self.n_layers
        }
    }

    /// Layers the action policy runs on its own (above the trunk when one is shared).
    pub fn policy_layers(&self) -> usize {
        self.n_layers - self.shared_layers
    }

    /// Most graph nodes: N = object slots + one action node (a step has one node per object
    /// token of its batch, and the action node).
    pub fn n_nodes(&self) -> usize {
        self.max_objects + 1
    }

    /// Output width of the action head.
    pub fn head_out(&self) -> usize {
        match self.head {
            HeadKind::Chunk => self.chunk_len * self.action_dim,
            HeadKind::Primitive => self.n_poses * (self.x_bins + self.y_bins + self.rot_bins),
            // The offsets and headings; the pointer logits come from attention, not this output.
            HeadKind::Pointer => self.n_poses * (2 * self.offset_bins + self.rot_bins),
        }
    }

    /// The parts of a pose's prediction with bins (primitive and pointer heads): each part's
    /// `(smoothed, circular)` for the targets' Gaussian smoothing. Pointer logits (a token, not
    /// an ordered bin) are never smoothed; headings wrap around.
    pub fn bin_part(&self, k: usize) -> (bool, bool) {
        match self.head {
            HeadKind::Pointer => (!k.is_multiple_of(4), k % 4 == 3),
            _ => (true, k % 3 == 2),
        }
    }

    /// Checks that the sizes fit together.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |m: &str| Err(ModelError::BadConfig(m.to_string()));
        // Bounds that every real model is far inside; they keep a configuration read from a
        // file from asking for billions of modules or elements before its record is checked.
        let counts = [("n_heads", self.n_heads), ("graph_heads", self.graph_heads), ("n_layers", self.n_layers), ("n_poses", self.n_poses)];
        if let Some((name, v)) = counts.iter().find(|(_, v)| !(1..=MAX_COUNT).contains(v)) {
            return Err(ModelError::BadConfig(format!("{name} is {v}: it must be within 1..={MAX_COUNT}")));
        }
        let sizes = [
            ("vocab_size", self.vocab_size),
            ("max_prompt_len", self.max_prompt_len),
            ("max_objects", self.max_objects),
            ("obj_feat_dim", self.obj_feat_dim),
            ("proprio_dim", self.proprio_dim),
            ("d_model", self.d_model),
            ("d_ff", self.d_ff),
            ("prompt_dim", self.prompt_dim),
            ("edge_hidden", self.edge_hidden),
            ("subprompt_len", self.subprompt_len),
            ("chunk_len", self.chunk_len),
            ("action_dim", self.action_dim),
            ("head_hidden", self.head_hidden),
            ("x_bins", self.x_bins),
            ("y_bins", self.y_bins),
            ("rot_bins", self.rot_bins),
            ("offset_bins", self.offset_bins),
        ];
        if let Some((name, v)) = sizes.iter().find(|(_, v)| *v > MAX_SIZE) {
            return Err(ModelError::BadConfig(format!("{name} is {v}: at most {MAX_SIZE}")));
        }
        let weights = [
            ("w_action", self.w_action),
            ("w_structure", self.w_structure),
            ("w_subprompt", self.w_subprompt),
            ("w_pad", self.w_pad),
            ("lambda_entropy", self.lambda_entropy),
        ];
        if let Some((name, v)) = weights.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(ModelError::BadConfig(format!("{name} is {v}: it must be a finite number >= 0")));
        }
        if !self.d_model.is_multiple_of(self.n_heads) {
            return bad("d_model must be divisible by n_heads");
        }
        if !self.prompt_width().is_multiple_of(self.graph_heads) {
            return bad("the prompt width (prompt_dim, or d_model when it is 0) must be divisible by graph_heads");
        }
        if self.use_edges && self.obj_feat_dim < 3 {
            return bad("edges need obj_feat_dim >= 3 (the first 3 features are the position)");
        }
        if self.vocab_size == 0
            || self.max_prompt_len == 0
            || self.max_objects == 0
            || self.subprompt_len == 0
            || self.chunk_len == 0
            || self.action_dim == 0
            || self.n_layers == 0
        {
            return bad("sizes must be positive");
        }
        if self.shared_layers > 0 && !self.method.has_pre_action() {
            return bad("shared_layers needs a method with a pre-action module");
        }
        if self.trunk_goal && self.shared_layers == 0 {
            return bad("trunk_goal needs a shared trunk (shared_layers > 0)");
        }
        if self.shared_layers >= self.n_layers {
            return bad("shared_layers must leave the action policy at least one layer of its own (shared_layers < n_layers)");
        }
        if !(self.temperature > 0.0 && self.temperature.is_finite()) {
            return bad("temperature must be positive");
        }
        if !(self.rot_scale > 0.0 && self.rot_scale.is_finite()) {
            return bad("rot_scale must be a positive number");
        }
        if !(self.w_rot >= 0.0 && self.w_rot.is_finite()) {
            return bad("w_rot must be a finite number >= 0");
        }
        if self.head == HeadKind::Pointer && (self.offset_bins == 0 || !(self.offset_range > 0.0 && self.offset_range <= 1.0)) {
            return bad("the pointer head needs offset_bins >= 1 and an offset_range in (0, 1] m");
        }
        if !(self.bin_sigma >= 0.0 && self.bin_sigma <= 1e3) {
            return bad("bin_sigma must be a number of bins from 0 to 1000");
        }
        Ok(())
    }
}

/// How the methods with a subprompt projector are built: the backbone layout and the width of
/// the prompt space. `goal`, `subs` and `stacked` are built one way whatever the layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Layout {
    /// What `istar train` builds and `weights/` ships: a shared trunk and a prompt space of half
    /// the backbone's width, in which the concept graph and the projector run.
    Shared,
    /// A shared trunk with the prompt space at the backbone's width (the layout shipped before).
    SharedWide,
    /// Two whole backbone instances, the prompt space at the backbone's width (the first
    /// layout, and the VIMA-style table's).
    Separate,
}

impl Layout {
    pub const ALL: [Layout; 3] = [Layout::Shared, Layout::SharedWide, Layout::Separate];

    /// The name that `istar train --layout` and `istar bench --layouts` take.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Shared => "shared",
            Layout::SharedWide => "shared-wide",
            Layout::Separate => "separate",
        }
    }

    /// The training switches of this layout: whether the projector's methods share the
    /// policy's trunk (`TrainConfig::shared_trunk`) and embed prompts in the narrow space
    /// (`TrainConfig::narrow_prompt`).
    pub fn switches(self) -> (bool, bool) {
        match self {
            Layout::Shared => (true, true),
            Layout::SharedWide => (true, false),
            Layout::Separate => (false, false),
        }
    }

    /// The layout of a built model's configuration (two instances read as `Separate` at any
    /// prompt width).
    pub fn of(cfg: &IstarConfig) -> Layout {
        match (cfg.shared_layers > 0, cfg.lifts_prompt()) {
            (true, true) => Layout::Shared,
            (true, false) => Layout::SharedWide,
            (false, _) => Layout::Separate,
        }
    }
}

impl core::str::FromStr for Layout {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Layout::ALL.into_iter().find(|l| l.name() == s.trim()).ok_or_else(|| {
            let known: Vec<&str> = Layout::ALL.iter().map(|l| l.name()).collect();
            format!("unknown layout '{}' (known: {})", s.trim(), known.join(", "))
        })
    }
}
