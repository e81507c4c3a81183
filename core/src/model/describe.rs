//! A complete description of a built network (`istar bench --describe`): the configuration,
//! the token layout of every transformer input, the fixed architectural choices, and every
//! parameter tensor with its module path and shape, enough to rebuild the same network (and
//! load the same weights, tensor by tensor) in another framework.

#[allow(unused_imports)]
use crate::prelude::*;
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;
use serde::Serialize;

use super::{HeadKind, IstarConfig, IstarModel, Method, ProjectorKind};

/// One parameter tensor.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TensorShape {
    /// Path from the model root, e.g. `policy.backbone.encoder.layers.0.mha.query.weight`.
    pub path: String,
    /// The burn module type that owns it, e.g. `Linear`.
    pub module: String,
    pub shape: Vec<usize>,
}

/// The token sequence of one transformer input, in order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SequenceLayout {
    /// `(part, tokens)`, e.g. `("goal prompt", 32)`; padding positions are masked.
    pub parts: Vec<(&'static str, usize)>,
    /// Total tokens at most.
    pub tokens: usize,
}

impl SequenceLayout {
    fn new(parts: Vec<(&'static str, usize)>) -> Self {
        let tokens = parts.iter().map(|(_, n)| n).sum();
        Self { parts, tokens }
    }
}

/// What `describe` reports.
#[derive(Clone, Debug, Serialize)]
pub struct ModelDescription {
    pub method: &'static str,
    pub config: IstarConfig,
    /// Parameter counts by component.
    pub params: super::ParamCounts,
    /// Object slots M, graph nodes N = M + 1, subprompt tokens S, chunk K × A.
    pub nodes: usize,
    /// The pre-action backbone's input (methods with concept extraction, eq. 1).
    pub pre_action_sequence: Option<SequenceLayout>,
    /// The action policy backbone's input.
    pub policy_sequence: SequenceLayout,
    /// Choices that are not in the configuration.
    pub architecture: Vec<String>,
    /// Every parameter tensor, in module order.
    pub tensors: Vec<TensorShape>,
}

/// Collects parameter paths and shapes.
#[derive(Default)]
struct Shapes {
    path: Vec<String>,
    types: Vec<String>,
    out: Vec<TensorShape>,
}

impl Shapes {
    fn push(&mut self, shape: Vec<usize>) {
        let module = self.types.last().map(|t| t.trim_start_matches("Struct:").to_string()).unwrap_or_default();
        self.out.push(TensorShape { path: self.path.join("."), module, shape });
    }
}

impl ModuleVisitor for Shapes {
    fn enter_module(&mut self, name: &str, container_type: &str) {
        self.path.push(name.to_string());
        self.types.push(container_type.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
        self.types.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.push(param.val().dims().to_vec());
    }
}

/// Describes a built model.
pub fn describe(model: &IstarModel) -> ModelDescription {
    let cfg = &model.cfg;
    let m = cfg.method;
    let mut shapes = Shapes::default();
    model.visit(&mut shapes);
    let scene = [("object tokens", cfg.max_objects), ("proprio token", 1)];
    let pre_action_sequence = m.has_pre_action().then(|| {
        let mut parts = vec![("goal prompt", cfg.max_prompt_len)];
        parts.extend(scene);
        parts.push(("previous action concept a_{t-1}", 1));
        SequenceLayout::new(parts)
    });
    let shared = cfg.shared_layers > 0;
    let mut parts = if shared { vec![] } else { vec![("goal prompt", cfg.max_prompt_len)] };
    match m {
        Method::Goal => {}
        Method::Subs => parts.push(("subtask list", cfg.max_prompt_len)),
        Method::Stacked => parts.push(("bridged concept nodes", cfg.n_nodes())),
        _ => parts.push(("projected subprompt", cfg.subprompt_len)),
    }
    if shared {
        if cfg.trunk_goal {
            parts.push(("goal prompt token states from the trunk", cfg.max_prompt_len));
        }
        parts.extend([("object token states from the trunk", cfg.max_objects), ("proprio token state from the trunk", 1)]);
    } else {
        parts.extend(scene);
    }
    parts.push(("readout token", 1));
    let policy_sequence = SequenceLayout::new(parts);
    let mut architecture = vec![
        format!(
            "backbone: pre-LN transformer encoder, {} layers, d_model {}, {} heads, feed-forward {} with GELU, LayerNorm eps 1e-5, no dropout at inference, final LayerNorm",
            cfg.n_layers, cfg.d_model, cfg.n_heads, cfg.d_ff
        ),
        if shared {
            format!(
                "shared trunk: the pre-action module is the backbone's first {} layers; its residual stream at the {} tokens continues through the action policy's own layers {}..{} (final LayerNorm on each branch)",
                cfg.shared_layers,
                if cfg.trunk_goal { "goal prompt, object and proprio" } else { "object and proprio" },
                cfg.shared_layers + 1,
                cfg.n_layers
            )
        } else if m.has_pre_action() {
            "two instances: the pre-action module and the action policy each have a whole backbone".to_string()
        } else {
            "one backbone instance: the action policy".to_string()
        },
        "backbone input: prompt tokens + segment 0; object tokens = Linear(features) + slot embedding + segment 1; proprio = Linear(proprio) + segment 2; extra tokens + segment 3; padding masked in attention".to_string(),
        format!(
            "prompt encoder: word embedding ({} words) or Linear({} object features) for object references, plus a learned position embedding, in the prompt space of width {}; zero at padding{}",
            cfg.vocab_size,
            cfg.obj_feat_dim,
            cfg.prompt_width(),
            if cfg.lifts_prompt() {
                format!("; a backbone reads prompt tokens (goal, subtask list, subprompt) through Linear({}, {}) (the lift)", cfg.prompt_width(), cfg.d_model)
            } else {
                String::new()
            }
        ),
        match super::encoder::EMBED_INIT {
            burn::nn::Initializer::Normal { mean, std } => {
                format!("embedding tables start at N({mean}, {std}); linear layers at burn's default (Kaiming uniform)")
            }
            other => format!("embedding tables start at {other:?}; linear layers at burn's default (Kaiming uniform)"),
        },
    ];
    if m.has_pre_action() {
        architecture.push(format!(
            "concept extraction (eq. 1): object concepts = pre-action outputs at the object tokens, action concept a_t = output at the a_(t-1) token (a_0 = 0){}",
            if cfg.lifts_prompt() {
                format!("; the nodes are the concepts through Linear({}, {}) into the prompt space", cfg.d_model, cfg.prompt_width())
            } else {
                String::new()
            }
        ));
    }
    if m.has_graph() {
        architecture.push(format!(
            "concept graph (eqs. 2-6) at the prompt width {}, per node: attribute gate v~ = v * sigmoid(W_attr v) (eq. 2); GRU cell (PyTorch gate order r, z, n) h_t = GRU(h_(t-1), v~) (eq. 3); order gate h^ = h_t * sigmoid(W_order h_t) (eq. 4); fusion v_fused = v~ + h^ (eq. 5); {}-head attention, queries v_fused, keys and values v_fused + E (eq. 6); output LayerNorm(v_fused + attention)",
            cfg.prompt_width(),
            cfg.graph_heads
        ));
        if cfg.use_edges {
            architecture.push(format!(
                "edges E: Linear(4, {}) -> GELU -> Linear({}) of (relative position, distance) between object slots i and j (features 0..3); zero for the action node and empty slots",
                cfg.edge_hidden,
                cfg.prompt_width()
            ));
        }
    }
    if m.has_projector() {
        architecture.push(match cfg.projector {
            ProjectorKind::Enc => format!(
                "projector (Enc), at the prompt width p = {}: {} learned queries, pre-LN cross-attention to the graph output ({} heads), pre-LN feed-forward p -> 2p (GELU) -> p, LayerNorm, Linear(p, p)",
                cfg.prompt_width(), cfg.subprompt_len, cfg.graph_heads
            ),
            ProjectorKind::EncDec => format!("projector (EncDec): {} autoregressive steps, each attending to the graph output and the tokens so far", cfg.subprompt_len),
        });
        // A narrower prompt space reaches the backbone through the lift.
        let lifts = cfg.lifts_prompt();
        let subprompt = if lifts { "lift(subprompt + position embeddings 0..S)" } else { "(subprompt + position embeddings 0..S)" };
        architecture.push(if shared {
            format!(
                "the policy's own layers read {subprompt} + segment 0, the trunk's object and proprio states + segment 1, then the readout token; the goal reaches them through the trunk"
            )
        } else if lifts {
            "the policy reads lift(goal ++ (subprompt + position embeddings 0..S))".to_string()
        } else {
            "the policy reads goal ++ (subprompt + position embeddings 0..S)".to_string()
        });
    }
    architecture.push(match cfg.head {
        HeadKind::Chunk => format!(
            "head (OpenVLA-OFT L1): LayerNorm, Linear(d_model, {h}), ReLU, 2 residual blocks x + ReLU(Linear(LayerNorm(x))), LayerNorm, Linear({h}, {k}x{a}); output = chunk of {k} accumulated actions scaled by action_scale(rot_scale)",
            h = cfg.head_hidden,
            k = cfg.chunk_len,
            a = cfg.action_dim
        ),
        HeadKind::Primitive => format!(
            "head (VIMA primitive): LayerNorm, Linear(d_model, {}), ReLU, Linear to {} poses x ({} + {} + {}) bins",
            cfg.head_hidden, cfg.n_poses, cfg.x_bins, cfg.y_bins, cfg.rot_bins
        ),
        HeadKind::Pointer => format!(
            "head (pointer, a deviation from VIMA's): per pose, logits over the object tokens = (Linear(d_model, {p}x{d}) of the readout) . (Linear(d_model, {d}) of each object token's final state) / sqrt({d}), padding masked; LayerNorm, Linear(d_model, {h}), ReLU, Linear to {p} poses x ({o} + {o} offset bins over +-{r} m + {rot} heading bins); pose = the token's position + the offset",
            p = cfg.n_poses,
            d = cfg.d_model,
            h = cfg.head_hidden,
            o = cfg.offset_bins,
            r = cfg.offset_range,
            rot = cfg.rot_bins
        ),
    });
    ModelDescription {
        method: m.name(),
        config: cfg.clone(),
        params: model.param_counts(),
        nodes: cfg.n_nodes(),
        pre_action_sequence,
        policy_sequence,
        architecture,
        tensors: shapes.out,
    }
}
