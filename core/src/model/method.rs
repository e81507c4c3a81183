//! The top-level model: every method of the comparison as a configuration of one code path.

#[allow(unused_imports)]
use crate::prelude::*;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Bool, Device, Tensor};

use super::encoder::{masked_mean, Backbone, PromptEncoder};
use super::graph::{ConceptGraph, GraphOutput};
use super::loss::{
    bins_cross_entropy, bins_soft_cross_entropy, chunk_l1_loss, pad_target_loss, smoothed_bin_target, structure_loss, subprompt_loss,
    ActionTarget, Losses, StepTarget,
};
use super::policy::{ActionHead, ActionPolicy};
use super::projector::SubpromptProjector;
use super::tensors::{float3, int2, no_padding, scene_batch, to_vec, token_batch, validate_batch, validate_tokens, SceneBatch};
use super::{HeadKind, IstarConfig, ModelError, ProjectorKind, PromptToken, StepInput};

/// State carried across control steps by the caller.
#[derive(Clone, Debug)]
pub struct GraphState {
    /// GRU hidden per node (eq. 3), `[B, M' + 1, p]`: the object nodes of the step's batch, then
    /// the action node (zero at a sample's missing objects); `None` for methods without the graph.
    pub hidden: Option<Tensor<3>>,
    /// The action concept a_t = v_act_t (eq. 1), `[B, d]`.
    pub action: Tensor<2>,
}

impl GraphState {
    /// Cuts the autodiff graph (truncated backpropagation through time).
    pub fn detach(self) -> Self {
        Self { hidden: self.hidden.map(|h| h.detach()), action: self.action.detach() }
    }
}

/// The carried GRU hidden `[B, N_prev, d]` (object nodes, then the action node) for a step with
/// `n` nodes: object node i keeps its state, a node new to the batch starts from zero, and the
/// action node stays last.
pub fn fit_nodes(h: Tensor<3>, n: usize) -> Tensor<3> {
    let [b, n_prev, d] = h.dims();
    if n_prev == n {
        return h;
    }
    let device = h.device();
    let (m_prev, m) = (n_prev - 1, n - 1);
    let keep = m_prev.min(m);
    let mut parts = Vec::with_capacity(3);
    if keep > 0 {
        parts.push(h.clone().slice([0..b, 0..keep, 0..d]));
    }
    if m > m_prev {
        parts.push(Tensor::zeros([b, m - m_prev, d], &device));
    }
    parts.push(h.slice([0..b, m_prev..n_prev, 0..d]));
    Tensor::cat(parts, 1)
}

/// Per-call side inputs.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepExtras<'a> {
    /// `Subs`: the canonical subtask list per sample (appended to the goal prompt).
    pub subtasks: Option<&'a [Vec<PromptToken>]>,
    /// `EncDec` projector: the true subprompts for teacher forcing (training only).
    pub teacher_subprompts: Option<&'a [Vec<PromptToken>]>,
    /// Scheduled sampling (training only): per sample, whether the action policy reads the
    /// true subprompt's embedding (from `teacher_subprompts`) instead of the projected one.
    pub policy_teacher: Option<&'a [bool]>,
}

/// The parts of a policy query, in the order they run: `istar bench` times each one by
/// synchronising the device at every mark of [`IstarModel::step_traced`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Stage {
    /// Validation and the scene tensors.
    Inputs,
    /// The goal prompt (and `Subs`' subtask list) through the prompt encoder.
    Prompt,
    /// Concept extraction by the pre-action backbone (eq. 1).
    Concepts,
    /// The concept graph (eqs. 2–6).
    Graph,
    /// The subtask prompt projector.
    Projector,
    /// The action policy backbone over the conditioning and the scene.
    Policy,
    /// The action head.
    Head,
    /// Read-back of the projected subprompt against the candidates ([`IstarModel::read_back`]).
    ReadBack,
    /// Gates and attention copied out for display ([`crate::agent::Insight`]).
    Insight,
}

impl Stage {
    pub const ALL: [Stage; 9] = [
        Stage::Inputs,
        Stage::Prompt,
        Stage::Concepts,
        Stage::Graph,
        Stage::Projector,
        Stage::Policy,
        Stage::Head,
        Stage::ReadBack,
        Stage::Insight,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Stage::Inputs => "inputs",
            Stage::Prompt => "prompt",
            Stage::Concepts => "concepts",
            Stage::Graph => "graph",
            Stage::Projector => "projector",
            Stage::Policy => "policy",
            Stage::Head => "head",
            Stage::ReadBack => "read-back",
            Stage::Insight => "insight",
        }
    }
}

/// The action head's prediction.
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)] // one per query; a tensor handle, not its data
pub enum ActionPrediction {
    /// `[B, K, A]` continuous action chunk.
    Chunk(Tensor<3>),
    /// Logits per component, in the order `[x, y, rot]` per pose: `[B, bins]` each.
    Bins(Vec<Tensor<2>>),
}

/// Everything one step computes.
#[derive(Clone, Debug)]
pub struct StepOutput {
    pub action: ActionPrediction,
    /// Projected subprompt embeddings `[B, S, p]` in the prompt space (methods with a projector).
    pub subprompt: Option<Tensor<3>>,
    /// Concept nodes V = object concepts ++ action concept in the prompt space, `[B, M' + 1, p]`
    /// with M' the batch's most objects (pre-action methods).
    pub nodes: Option<Tensor<3>>,
    /// True at a sample's missing objects, `[B, M' + 1]`.
    pub node_pad: Option<Tensor<2, Bool>>,
    /// Gates, fused nodes, attention weights (graph methods).
    pub graph: Option<GraphOutput>,
    /// State for the next step (pre-action methods).
    pub state: Option<GraphState>,
}

/// The encoded prompts of a step: the goal `[B, L, p]` with its padding, and `subs`'
/// subtask list.
struct Prompts {
    goal: Tensor<3>,
    goal_pad: Tensor<2, Bool>,
    subtasks: Option<(Tensor<3>, Tensor<2, Bool>)>,
}

/// What the pre-action module hands on: the concept nodes in the prompt space with their
/// padding, the action concept a_t (carried to the next step), and on a shared trunk the
/// states the policy's upper layers continue.
struct PreAction {
    nodes: Tensor<3>,
    node_pad: Tensor<2, Bool>,
    action: Tensor<2>,
    trunk_scene: Option<(Tensor<3>, Tensor<2, Bool>)>,
}

/// Parameter counts by component.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ParamCounts {
    pub prompt_encoder: usize,
    /// Pre-action backbone (+ the `Stacked` bridge).
    pub pre_action: usize,
    pub graph: usize,
    pub projector: usize,
    /// Action backbone + readout token.
    pub action_backbone: usize,
    pub head: usize,
    pub total: usize,
}

/// iSTAR and its baselines/ablations.
#[derive(Module, Debug)]
pub struct IstarModel {
    pub prompt: PromptEncoder,
    pub pre_action: Option<Backbone>,
    /// The concepts of eq. 1 into the prompt space (`d_model` → prompt width), when it is
    /// narrower than the backbone ([`IstarConfig::prompt_dim`]).
    pub concepts: Option<Linear>,
    /// `Stacked`: node outputs → extra prompt tokens.
    pub bridge: Option<Linear>,
    pub graph: Option<ConceptGraph>,
    pub projector: Option<SubpromptProjector>,
    pub policy: ActionPolicy,
    pub head: ActionHead,
    #[module(skip)]
    pub cfg: IstarConfig,
}

/// Cosine similarity of two vectors.
fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    let na = a.iter().map(|x| x * x).sum::<f32>().sqrt();
    let nb = b.iter().map(|x| x * x).sum::<f32>().sqrt();
    dot / (na * nb).max(1e-8)
}

/// Concept extraction (eq. 1): (v_obj_t, v_act_t) = Enc(c, o_t, a_{t-1}); a_0 = 0.
/// Returns object concepts `[B, M, d]`, the action concept `[B, d]`, and the encoder's residual
/// stream `[B, L + M + 2, d]` (before its final LayerNorm), which the action policy's upper
/// layers continue when the encoder is the trunk they share.
pub fn concept_extraction(
    encoder: &Backbone,
    prompt: Tensor<3>,
    prompt_pad: Tensor<2, Bool>,
    scene: &SceneBatch,
    prev_action: Tensor<2>,
) -> (Tensor<3>, Tensor<2>, Tensor<3>) {
    let [b, l, d] = prompt.dims();
    let m = scene.obj_feats.dims()[1];
    let stream = encoder.stream(prompt, prompt_pad, scene, Some(prev_action.unsqueeze_dim::<3>(1)));
    let y = encoder.norm.forward(stream.clone()); // [B, T, d]
    let v_obj = y.clone().slice([0..b, l..l + m, 0..d]); // [B, M, d]
    let t = y.dims()[1];
    let v_act = y.slice([0..b, t - 1..t, 0..d]).reshape([b, d]); // [B, d]
    (v_obj, v_act, stream)
}

impl IstarModel {
    /// Builds the model for `cfg.method`; unused modules are `None`. Its parameters are drawn
    /// lazily, each at its first use, from the device's one random generator (a weight file's
    /// record replaces them without a draw), so another thread drawing meanwhile changes them.
    pub fn init(cfg: &IstarConfig, device: &Device) -> Result<Self, ModelError> {
        cfg.validate()?;
        let m = cfg.method;
        Ok(Self {
            prompt: PromptEncoder::init(cfg, device),
            pre_action: m.has_pre_action().then(|| Backbone::init_layers(cfg, cfg.pre_action_layers(), device)),
            concepts: (m.has_pre_action() && cfg.lifts_prompt()).then(|| LinearConfig::new(cfg.d_model, cfg.prompt_width()).init(device)),
            bridge: m.has_stack_bridge().then(|| LinearConfig::new(cfg.prompt_width(), cfg.prompt_width()).init(device)),
            graph: m.has_graph().then(|| ConceptGraph::init(cfg, device)),
            projector: m.has_projector().then(|| SubpromptProjector::init(cfg, device)),
            policy: ActionPolicy::init(cfg, device),
            head: ActionHead::init(cfg, device),
            cfg: cfg.clone(),
        })
    }

    /// [`IstarModel::init`] from the device's generator seeded with `seed`: the same model
    /// each time, provided nothing else in the process draws from the device's generator before
    /// the model's first use has drawn every parameter (training runs one model per process).
    pub fn init_seeded(cfg: &IstarConfig, device: &Device, seed: u64) -> Result<Self, ModelError> {
        device.seed(seed);
        Self::init(cfg, device)
    }

    /// The device the parameters live on.
    pub fn device(&self) -> Device {
        self.prompt.word.weight.val().device()
    }

    /// Parameter counts by component.
    pub fn param_counts(&self) -> ParamCounts {
        let opt = |n: Option<usize>| n.unwrap_or(0);
        let c = ParamCounts {
            prompt_encoder: self.prompt.num_params(),
            pre_action: opt(self.pre_action.as_ref().map(|m| m.num_params()))
                + opt(self.concepts.as_ref().map(|m| m.num_params()))
                + opt(self.bridge.as_ref().map(|m| m.num_params())),
            graph: opt(self.graph.as_ref().map(|m| m.num_params())),
            projector: opt(self.projector.as_ref().map(|m| m.num_params())),
            action_backbone: self.policy.num_params(),
            head: self.head.num_params(),
            total: 0,
        };
        ParamCounts { total: c.prompt_encoder + c.pre_action + c.graph + c.projector + c.action_backbone + c.head, ..c }
    }

    /// Encodes per-sample token lists (validated against each sample's objects, at most
    /// `max_len` tokens) with the prompt encoder. Returns `[B, L, p]` (the prompt space) and the
    /// padding `[B, L]`.
    fn encode_tokens(
        &self,
        batch: &[StepInput],
        tokens: &[Vec<PromptToken>],
        max_len: usize,
        with_position: bool,
    ) -> Result<(Tensor<3>, super::tensors::TokenBatch), ModelError> {
        if tokens.len() != batch.len() {
            return Err(ModelError::BatchMismatch { what: "token lists", got: tokens.len(), expected: batch.len() });
        }
        for (i, (t, s)) in tokens.iter().zip(batch).enumerate() {
            validate_tokens(&self.cfg, t, s.objects.len(), i, max_len)?;
        }
        let toks: Vec<&[PromptToken]> = tokens.iter().map(|t| t.as_slice()).collect();
        let objs: Vec<&[Vec<f32>]> = batch.iter().map(|s| s.objects.as_slice()).collect();
        let tb = token_batch(&self.cfg, &toks, &objs, &self.device());
        let emb = if with_position { self.prompt.forward(&tb) } else { self.prompt.content(&tb) };
        Ok((emb, tb))
    }

    /// Subprompt targets: the prompt encoder applied to the true subprompts (detached), padded to
    /// S. Returns embeddings `[B, S, p]` and the token mask `[B, S]` (1 = real token).
    pub fn subprompt_targets(&self, batch: &[StepInput], subprompts: &[Vec<PromptToken>]) -> Result<(Tensor<3>, Tensor<2>), ModelError> {
        let s = self.cfg.subprompt_len;
        let (emb, tb) = self.encode_tokens(batch, subprompts, s, false)?;
        let [b, l, d] = emb.dims();
        let device = emb.device();
        let emb = emb.detach();
        if l == s {
            return Ok((emb, tb.valid));
        }
        let emb = Tensor::cat(vec![emb, Tensor::zeros([b, s - l, d], &device)], 1);
        let valid = Tensor::cat(vec![tb.valid, Tensor::zeros([b, s - l], &device)], 1);
        Ok((emb, valid))
    }

    /// One control step for a batch. `state` is the previous step's [`GraphState`] (`None` at
    /// t = 1: a_0 = 0, h_0 = 0).
    pub fn step(&self, batch: &[StepInput], state: Option<GraphState>, extras: StepExtras<'_>) -> Result<StepOutput, ModelError> {
        self.step_traced(batch, state, extras, &mut |_| {})
    }

    /// [`IstarModel::step`], calling `mark(stage)` as each [`Stage`] ends (a stage the method
    /// does not have is not marked). The steps, in order: the prompts, the pre-action module's
    /// concepts (eq. 1), the concept graph (eqs. 2–6), the subtask prompt projector, the action
    /// policy's conditioning, and the action.
    pub fn step_traced(
        &self,
        batch: &[StepInput],
        state: Option<GraphState>,
        extras: StepExtras<'_>,
        mark: &mut dyn FnMut(Stage),
    ) -> Result<StepOutput, ModelError> {
        let cfg = &self.cfg;
        validate_batch(cfg, batch)?;
        // Without memory across queries every query starts from h_0 = 0, a_0 = 0.
        let state = if cfg.memory { state } else { None };
        let scene = scene_batch(cfg, batch, &self.device());
        mark(Stage::Inputs);
        let prompts = self.encode_prompts(batch, extras)?;
        mark(Stage::Prompt);
        if let Some(st) = &state {
            let got = st.action.dims()[0];
            if got != batch.len() {
                return Err(ModelError::BatchMismatch { what: "graph state", got, expected: batch.len() });
            }
        }
        let pre = self.pre_action_concepts(&prompts, &scene, state.as_ref());
        if pre.is_some() {
            mark(Stage::Concepts);
        }
        let graph_out = self.reason_over_concepts(pre.as_ref(), state.as_ref(), &scene);
        if graph_out.is_some() {
            mark(Stage::Graph);
        }
        let subprompt = self.project_subprompt(batch, pre.as_ref(), graph_out.as_ref(), extras)?;
        if subprompt.is_some() {
            mark(Stage::Projector);
        }
        let trunk_scene = pre.as_ref().and_then(|p| p.trunk_scene.clone());
        // Where the object tokens start among the policy's final states: after its conditioning,
        // and above a trunk that continues the goal's states, after those too.
        let goal_len = if cfg.trunk_goal && trunk_scene.is_some() { prompts.goal.dims()[1] } else { 0 };
        let (cond, cond_pad) = self.policy_conditioning(batch, prompts, pre.as_ref(), subprompt.clone(), extras)?;
        let objects_at = cond.dims()[1] + goal_len;
        let (readout, states) = match trunk_scene {
            Some((states, pad)) => self.policy.forward_upper(cond, cond_pad, states, pad),
            None => self.policy.forward(cond, cond_pad, &scene),
        }; // [B, d], [B, T, d]
        mark(Stage::Policy);
        let objects = (cfg.head == HeadKind::Pointer).then(|| {
            let [b, m, _] = scene.obj_feats.dims();
            (states.slice([0..b, objects_at..objects_at + m, 0..cfg.d_model]), scene.obj_pad.clone())
            // [B, M', d]
        });
        let action = self.act(readout, objects);
        mark(Stage::Head);
        let (nodes, node_pad, new_action) = match pre {
            Some(p) => (Some(p.nodes), Some(p.node_pad), Some(p.action)),
            None => (None, None, None),
        };
        let state = new_action.map(|a| GraphState { hidden: graph_out.as_ref().map(|g| g.hidden.clone()), action: a });
        Ok(StepOutput { action, subprompt, nodes, node_pad, graph: graph_out, state })
    }

    /// The goal prompt `[B, L, p]` with its padding, and `subs`' subtask list.
    fn encode_prompts(&self, batch: &[StepInput], extras: StepExtras<'_>) -> Result<Prompts, ModelError> {
        let cfg = &self.cfg;
        let goals: Vec<Vec<PromptToken>> = batch.iter().map(|s| s.prompt.clone()).collect();
        let (goal, goal_tb) = self.encode_tokens(batch, &goals, cfg.max_prompt_len, true)?; // [B, L, p]
        let subtasks = match cfg.method {
            super::Method::Subs => {
                let subs = extras.subtasks.ok_or(ModelError::Missing("subtask list for Subs"))?;
                let (sub, sub_tb) = self.encode_tokens(batch, subs, cfg.max_prompt_len, true)?; // [B, L2, p]
                Some((sub, sub_tb.pad))
            }
            _ => None,
        };
        Ok(Prompts { goal, goal_pad: goal_tb.pad, subtasks })
    }

    /// The pre-action module (eq. 1): concept nodes V = v_obj ++ v_act in the prompt space
    /// `[B, M' + 1, p]`, and on a shared trunk the states its upper layers continue. `None`
    /// for methods without one.
    fn pre_action_concepts(&self, prompts: &Prompts, scene: &SceneBatch, state: Option<&GraphState>) -> Option<PreAction> {
        let cfg = &self.cfg;
        let pre = self.pre_action.as_ref()?;
        let (b, d) = (prompts.goal.dims()[0], cfg.d_model);
        let device = self.device();
        let prev_action = state.map(|s| s.action.clone()).unwrap_or_else(|| Tensor::zeros([b, d], &device)); // a_{t-1}, [B, d]
        let (goal, goal_pad) = (prompts.goal.clone(), prompts.goal_pad.clone());
        let (v_obj, v_act, stream) = concept_extraction(pre, self.prompt.lift(goal.clone()), goal_pad.clone(), scene, prev_action); // [B, M', d]
                                                                                                                                    // The batch's object tokens (a sample's missing ones padded), then one real token: the
                                                                                                                                    // padding of the graph's nodes (then the action node) and of the trunk's scene states
                                                                                                                                    // (then the proprio token; after the goal's tokens with `trunk_goal`).
        let objects_then_one = Tensor::cat(vec![scene.obj_pad.clone(), no_padding(b, 1, &device)], 1); // [B, M' + 1]
        let trunk_scene = (cfg.shared_layers > 0).then(|| {
            let (l, m_tok) = (goal.dims()[1], v_obj.dims()[1]);
            if cfg.trunk_goal {
                // The goal's states too: the upper layers continue the whole sequence.
                let pad = Tensor::cat(vec![goal_pad.clone(), objects_then_one.clone()], 1); // [B, L + M' + 1]
                (stream.slice([0..b, 0..l + m_tok + 1, 0..d]), pad)
            } else {
                (stream.slice([0..b, l..l + m_tok + 1, 0..d]), objects_then_one.clone())
            }
        });
        // One node per object token (the batch's most objects, M'; a sample's missing ones
        // masked), then the action node.
        let v = Tensor::cat(vec![v_obj, v_act.clone().unsqueeze_dim::<3>(1)], 1); // [B, M' + 1, d]
        let nodes = match &self.concepts {
            Some(to_prompt) => to_prompt.forward(v), // [B, M' + 1, p]
            None => v,
        };
        Some(PreAction { nodes, node_pad: objects_then_one, action: v_act, trunk_scene })
    }

    /// The concept graph (eqs. 2–6) over the pre-action module's nodes, from the carried
    /// hidden state h_{t-1} (zero at t = 1). `None` for methods without it.
    fn reason_over_concepts(&self, pre: Option<&PreAction>, state: Option<&GraphState>, scene: &SceneBatch) -> Option<GraphOutput> {
        let (graph, pre) = (self.graph.as_ref()?, pre?);
        let [b, n_now, p] = pre.nodes.dims();
        let h_prev = state
            .and_then(|s| s.hidden.clone())
            .map(|h| fit_nodes(h, n_now))
            .unwrap_or_else(|| Tensor::zeros([b, n_now, p], &self.device())); // h_{t-1}, [B, M' + 1, p]
        Some(graph.forward(pre.nodes.clone(), pre.node_pad.clone(), h_prev, scene))
    }

    /// The subtask prompt projector: the graph's output (or the raw concepts) → S subprompt
    /// embeddings `[B, S, p]`. `None` for methods without one.
    fn project_subprompt(
        &self,
        batch: &[StepInput],
        pre: Option<&PreAction>,
        graph_out: Option<&GraphOutput>,
        extras: StepExtras<'_>,
    ) -> Result<Option<Tensor<3>>, ModelError> {
        let (Some(proj), Some(pre)) = (&self.projector, pre) else { return Ok(None) };
        let memory = graph_out.map(|g| g.out.clone()).unwrap_or_else(|| pre.nodes.clone());
        let teacher = match (self.cfg.projector, extras.teacher_subprompts) {
            (ProjectorKind::EncDec, Some(t)) => Some(self.subprompt_targets(batch, t)?.0),
            _ => None,
        };
        Ok(Some(proj.forward(memory, pre.node_pad.clone(), teacher)))
    }

    /// Conditioning of the action policy: goal ++ (subtasks | subprompt | bridged nodes);
    /// above a shared trunk, which has read the goal already, the second part alone. Lifted
    /// from the prompt space to the backbone's width: `[B, L', d]` and its padding.
    fn policy_conditioning(
        &self,
        batch: &[StepInput],
        prompts: Prompts,
        pre: Option<&PreAction>,
        subprompt: Option<Tensor<3>>,
        extras: StepExtras<'_>,
    ) -> Result<(Tensor<3>, Tensor<2, Bool>), ModelError> {
        let (b, device) = (batch.len(), self.device());
        let Prompts { goal, goal_pad, subtasks } = prompts;
        let above_trunk = pre.is_some_and(|p| p.trunk_scene.is_some());
        let (cond, cond_pad) = match self.cfg.method {
            super::Method::Goal => (goal, goal_pad), // [B, L, p]
            super::Method::Subs => {
                let (sub, sub_pad) = subtasks.expect("Subs encodes its subtask list");
                (Tensor::cat(vec![goal, sub], 1), Tensor::cat(vec![goal_pad, sub_pad], 1))
            }
            super::Method::Stacked => {
                let pre = pre.expect("Stacked has nodes");
                let bridge = self.bridge.as_ref().expect("Stacked has a bridge");
                let extra = bridge.forward(pre.nodes.clone()); // [B, N, p]
                let pad = pre.node_pad.clone();
                if above_trunk {
                    (extra, pad)
                } else {
                    (Tensor::cat(vec![goal, extra], 1), Tensor::cat(vec![goal_pad, pad], 1))
                }
            }
            _ => {
                let sp = subprompt.expect("projector methods have a subprompt"); // [B, S, p]
                let sp = match (extras.policy_teacher, extras.teacher_subprompts) {
                    (Some(mix), Some(t)) if mix.iter().any(|m| *m) => {
                        if mix.len() != b {
                            return Err(ModelError::BatchMismatch { what: "policy_teacher", got: mix.len(), expected: b });
                        }
                        let (teacher, valid) = self.subprompt_targets(batch, t)?; // [B, S, p]
                        let teacher = teacher.clone() * valid.unsqueeze_dim::<3>(2).expand(teacher.dims()); // zero past the subprompt
                        let m: Vec<f32> = mix.iter().map(|&x| if x { 1.0 } else { 0.0 }).collect();
                        let m = Tensor::<3>::from_data(burn::tensor::TensorData::new(m, [b, 1, 1]), &device).expand(sp.dims());
                        sp * m.clone().neg().add_scalar(1.0) + teacher * m
                    }
                    _ => sp,
                };
                let s = sp.dims()[1];
                // Subprompts are predicted as content; the policy reads them in order.
                let sp = sp + self.prompt.positions(b, s, &device); // [B, S, p]
                let pad = no_padding(b, s, &device);
                if above_trunk {
                    (sp, pad)
                } else {
                    (Tensor::cat(vec![goal, sp], 1), Tensor::cat(vec![goal_pad, pad], 1))
                }
            }
        }; // [B, L', p]
        Ok((self.prompt.lift(cond), cond_pad)) // [B, L', d]
    }

    /// The action head on the policy's readout `[B, d]`: a chunk `[B, K, A]`, or the
    /// primitive's bin logits.
    fn act(&self, readout: Tensor<2>, objects: Option<(Tensor<3>, Tensor<2, Bool>)>) -> ActionPrediction {
        let cfg = &self.cfg;
        let b = readout.dims()[0];
        if let Some(head) = &self.head.pointer {
            // Per pose: the pointer over the object tokens, then the offsets and the heading.
            let (states, pad) = objects.expect("step_traced gives the pointer head the object tokens' states");
            let pointers = head.point(readout.clone(), states, pad);
            let raw = self.head.forward(readout); // [B, n_poses · (2 · offset_bins + rot_bins)]
            let mut parts = Vec::new();
            let mut at = 0;
            for pointer in pointers {
                parts.push(pointer); // [B, M']
                for w in [cfg.offset_bins, cfg.offset_bins, cfg.rot_bins] {
                    parts.push(raw.clone().slice([0..b, at..at + w])); // [B, bins]
                    at += w;
                }
            }
            return ActionPrediction::Bins(parts);
        }
        let raw = self.head.forward(readout); // [B, head_out]
        match cfg.head {
            HeadKind::Chunk => ActionPrediction::Chunk(raw.reshape([b, cfg.chunk_len, cfg.action_dim])),
            HeadKind::Primitive | HeadKind::Pointer => {
                // (The pointer head returned above.)
                let mut parts = Vec::new();
                let mut at = 0;
                for _ in 0..cfg.n_poses {
                    for w in [cfg.x_bins, cfg.y_bins, cfg.rot_bins] {
                        parts.push(raw.clone().slice([0..b, at..at + w])); // [B, bins]
                        at += w;
                    }
                }
                ActionPrediction::Bins(parts)
            }
        }
    }

    /// Weighted losses of a step against per-sample targets.
    pub fn losses(&self, batch: &[StepInput], out: &StepOutput, targets: &[StepTarget]) -> Result<Losses, ModelError> {
        let cfg = &self.cfg;
        let device = self.device();
        let b = batch.len();
        if targets.len() != b {
            return Err(ModelError::BatchMismatch { what: "targets", got: targets.len(), expected: b });
        }

        // Action loss.
        let action = match &out.action {
            ActionPrediction::Chunk(pred) => {
                let k = cfg.chunk_len * cfg.action_dim;
                let mut flat = Vec::with_capacity(b * k);
                for (i, t) in targets.iter().enumerate() {
                    match &t.action {
                        ActionTarget::Chunk(v) if v.len() == k => flat.extend_from_slice(v),
                        ActionTarget::Chunk(_) => return Err(ModelError::BadTarget { sample: i, what: "chunk length" }),
                        _ => return Err(ModelError::Missing("chunk target for the chunk head")),
                    }
                }
                // Recorded targets are in the units of rot_scale 1; the head regresses its own.
                let (scale, weight) = crate::data::features::chunk_dims(cfg.action_dim, cfg.rot_scale, cfg.w_rot);
                if scale.iter().any(|s| *s != 1.0) {
                    for (i, v) in flat.iter_mut().enumerate() {
                        *v *= scale[i % cfg.action_dim];
                    }
                }
                let target = float3(flat, [b, cfg.chunk_len, cfg.action_dim], &device);
                let weight = (cfg.w_rot != 1.0).then(|| float3(weight, [1, 1, cfg.action_dim], &device));
                chunk_l1_loss(pred.clone(), target, weight)
            }
            ActionPrediction::Bins(logits) => {
                let c = logits.len();
                let mut flat = Vec::with_capacity(b * c);
                for (i, t) in targets.iter().enumerate() {
                    match &t.action {
                        ActionTarget::Bins(v) if v.len() == c => {
                            for (k, &bin) in v.iter().enumerate() {
                                if bin as usize >= logits[k].dims()[1] {
                                    return Err(ModelError::BadTarget { sample: i, what: "bin index" });
                                }
                                if cfg.head == HeadKind::Pointer && !cfg.bin_part(k).0 && bin as usize >= batch[i].objects.len() {
                                    return Err(ModelError::BadTarget { sample: i, what: "pointer at a token the sample does not have" });
                                }
                                flat.push(bin as i64);
                            }
                        }
                        ActionTarget::Bins(_) => return Err(ModelError::BadTarget { sample: i, what: "number of bins" }),
                        _ => return Err(ModelError::Missing("bin targets for the primitive head")),
                    }
                }
                if cfg.bin_sigma > 0.0 {
                    // Each pose's components are x, y and heading; headings wrap around.
                    let soft: Vec<Tensor<2>> = (0..c)
                        .map(|k| {
                            let n = logits[k].dims()[1];
                            let q: Vec<f32> = match cfg.bin_part(k) {
                                (true, circular) => {
                                    (0..b).flat_map(|i| smoothed_bin_target(n, flat[i * c + k] as usize, cfg.bin_sigma, circular)).collect()
                                }
                                (false, _) => (0..b).flat_map(|i| smoothed_bin_target(n, flat[i * c + k] as usize, 0.0, false)).collect(),
                            };
                            Tensor::<2>::from_data(burn::tensor::TensorData::new(q, [b, n]), &device)
                        })
                        .collect();
                    bins_soft_cross_entropy(logits, &soft)
                } else {
                    bins_cross_entropy(logits, int2(flat, [b, c], &device))
                }
            }
        };
        let mut total = action.clone().mul_scalar(cfg.w_action);

        // Subprompt targets (projector and graph methods).
        let needs_sub = out.subprompt.is_some() || out.graph.is_some();
        let sub_targets = if needs_sub {
            let subs: Vec<Vec<PromptToken>> =
                targets.iter().map(|t| t.subprompt.clone().ok_or(ModelError::Missing("target subprompt"))).collect::<Result<_, _>>()?;
            Some(self.subprompt_targets(batch, &subs)?)
        } else {
            None
        };

        // Structure loss (eq. 7).
        let structure = match (&out.graph, &out.node_pad, &sub_targets) {
            (Some(g), Some(pad), Some((emb, valid))) => {
                let align = cfg.method.has_alignment();
                let lambda = if cfg.method.has_entropy() { cfg.lambda_entropy } else { 0.0 };
                // Targets name object slot i or the action node as `max_objects`; the action
                // node is the last of the step's nodes.
                let action_node = pad.dims()[1] - 1;
                let mut nodes = Vec::with_capacity(b);
                for (i, (t, s)) in targets.iter().zip(batch).enumerate() {
                    let node = match (t.node, align) {
                        (Some(nd), _) => nd,
                        (None, false) => 0,
                        (None, true) => return Err(ModelError::Missing("target node")),
                    };
                    if node != cfg.max_objects && node >= s.objects.len() {
                        return Err(ModelError::BadTarget { sample: i, what: "node index" });
                    }
                    nodes.push(if node == cfg.max_objects { action_node } else { node } as i64);
                }
                let p = masked_mean(emb.clone(), valid.clone()); // p_t, [B, d]
                let loss = structure_loss(
                    g.gated.clone(),
                    pad.clone(),
                    g.order_gate.clone(),
                    p,
                    int2(nodes, [b, 1], &device),
                    cfg.temperature,
                    lambda,
                    align,
                );
                total = total + loss.clone().mul_scalar(cfg.w_structure);
                Some(loss)
            }
            _ => None,
        };

        // Subprompt loss.
        let subprompt = match (&out.subprompt, &sub_targets) {
            (Some(pred), Some((emb, valid))) => {
                let mut loss = subprompt_loss(pred.clone(), emb.clone(), valid.clone());
                if cfg.w_pad > 0.0 {
                    loss = loss + pad_target_loss(pred.clone(), valid.clone()).mul_scalar(cfg.w_pad);
                }
                total = total + loss.clone().mul_scalar(cfg.w_subprompt);
                Some(loss)
            }
            _ => None,
        };

        Ok(Losses { total, action, structure, subprompt })
    }

    /// Training step forward: `step` (with teacher forcing for `EncDec`) + `losses`.
    pub fn forward_train(
        &self,
        batch: &[StepInput],
        state: Option<GraphState>,
        subtasks: Option<&[Vec<PromptToken>]>,
        targets: &[StepTarget],
    ) -> Result<(StepOutput, Losses), ModelError> {
        self.forward_train_mixed(batch, state, subtasks, targets, None)
    }

    /// [`IstarModel::forward_train`] with scheduled sampling: where `policy_teacher[i]` is set,
    /// sample `i`'s action policy reads its true subprompt instead of the projected one.
    pub fn forward_train_mixed(
        &self,
        batch: &[StepInput],
        state: Option<GraphState>,
        subtasks: Option<&[Vec<PromptToken>]>,
        targets: &[StepTarget],
        policy_teacher: Option<&[bool]>,
    ) -> Result<(StepOutput, Losses), ModelError> {
        let mixing = self.projector.is_some() && policy_teacher.is_some_and(|m| m.iter().any(|x| *x));
        let teacher: Option<Vec<Vec<PromptToken>>> = ((self.cfg.projector == ProjectorKind::EncDec && self.projector.is_some()) || mixing)
            .then(|| targets.iter().map(|t| t.subprompt.clone().unwrap_or_default()).collect());
        let extras =
            StepExtras { subtasks, teacher_subprompts: teacher.as_deref(), policy_teacher: if mixing { policy_teacher } else { None } };
        let out = self.step(batch, state, extras)?;
        let losses = self.losses(batch, &out, targets)?;
        Ok((out, losses))
    }

    /// Read-back: for each sample, the index of the candidate subprompt nearest to the projected
    /// one and its cosine similarity. Both sides are mean-pooled over the candidate's length
    /// (the projection over its first `len` tokens, since only real target tokens are supervised).
    pub fn read_back(
        &self,
        batch: &[StepInput],
        subprompt: &Tensor<3>,
        candidates: &[Vec<PromptToken>],
    ) -> Result<Vec<(usize, f32)>, ModelError> {
        let [b, s, d] = subprompt.dims();
        if b != batch.len() {
            return Err(ModelError::BatchMismatch { what: "subprompt", got: b, expected: batch.len() });
        }
        if candidates.is_empty() {
            return Err(ModelError::Missing("candidate subprompts"));
        }
        let pred = to_vec(subprompt.clone().detach()); // [B, S, d]
                                                       // Every sample's candidates in one batch (object references resolve per sample).
        let c = candidates.len();
        let reps: Vec<StepInput> = batch.iter().flat_map(|sample| (0..c).map(move |_| sample.clone())).collect();
        let toks: Vec<Vec<PromptToken>> = (0..b).flat_map(|_| candidates.iter().cloned()).collect();
        let (emb, _) = self.encode_tokens(&reps, &toks, s, false)?;
        let sc = emb.dims()[1];
        let cand = to_vec(emb.detach()); // [B·C, sc, d]
        let mut result = Vec::with_capacity(b);
        for bi in 0..b {
            // Token by token: the mean cosine over the candidate's own tokens, so that a
            // short subprompt is not compared with the free tail of a longer prediction.
            let mut best = (0usize, f32::NEG_INFINITY);
            for (ci, cand_tokens) in candidates.iter().enumerate() {
                let row = bi * c + ci;
                let len = cand_tokens.len().min(s).min(sc);
                let mut sim = 0.0f32;
                for t in 0..len {
                    let p = &pred[(bi * s + t) * d..(bi * s + t + 1) * d];
                    let q = &cand[(row * sc + t) * d..(row * sc + t + 1) * d];
                    sim += cosine(p, q) / len as f32;
                }
                if sim > best.1 {
                    best = (ci, sim);
                }
            }
            result.push(best);
        }
        Ok(result)
    }
}
