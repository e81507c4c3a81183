//! A trained model as a [`Policy`]: the goal prompt and each observation in, a 25-action chunk
//! out, plus what the model inferred on the way (the read-back subprompt, the gates and the
//! attention over concept nodes) for the demo's panels and the evaluation's subtask accuracy.
//!
//! The policy reads the observation only, never the simulator, so the same code runs in the
//! simulator, in the browser and on an RTDE client that drives a real or virtual UR3.
use crate::data::features::{chunk_actions, step_input};
use crate::data::vocab::{PromptError, Vocab};
use crate::model::tensors::to_vec;
use crate::model::weights::{self, WeightsError};
use crate::model::{ActionPrediction, GraphState, IstarModel, Method, ModelError, PromptToken, Stage, StepExtras, StepInput, StepOutput};
use crate::prelude::*;
use crate::robot::chunk::ActionChunk;
use crate::robot::observation::{ObjectToken, Observation};
use crate::robot::policy::{Policy, PolicyError, Scene};
use crate::sim::episode::Decision;
use crate::sim::object::Shape;
use crate::sim::prompt::Prompt;
use crate::sim::tasks::{Relation, Task, SUBTASK_TEMPLATES};
use crate::sim::world::World;
use burn::tensor::{Device, Tensor};
use core::fmt;

/// Why the policy could not start or answer.
#[derive(Clone, Debug, PartialEq)]
pub enum AgentError {
    Weights(WeightsError),
    Prompt(PromptError),
    Model(ModelError),
    /// `next` before `begin_*`.
    NotStarted,
    /// The model's chunk is not executable (wrong length, NaN or infinity).
    Chunk(String),
}

impl fmt::Display for AgentError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AgentError::Weights(e) => write!(f, "{e}"),
            AgentError::Prompt(e) => write!(f, "{e}"),
            AgentError::Model(e) => write!(f, "model: {e}"),
            AgentError::NotStarted => write!(f, "the policy has no prompt yet: start an episode first"),
            AgentError::Chunk(e) => write!(f, "the model's action chunk is not executable: {e}"),
        }
    }
}

impl core::error::Error for AgentError {}

impl From<WeightsError> for AgentError {
    fn from(e: WeightsError) -> Self {
        AgentError::Weights(e)
    }
}
impl From<PromptError> for AgentError {
    fn from(e: PromptError) -> Self {
        AgentError::Prompt(e)
    }
}
impl From<ModelError> for AgentError {
    fn from(e: ModelError) -> Self {
        AgentError::Model(e)
    }
}

pub use crate::robot::policy::Insight;

/// The episode's prompt, encoded once against the first observation (object slots are stable):
/// the goal, `subs`' canonical subtask list, and the subtask vocabulary that the read-back
/// compares the projected subprompt with. The CPU policy here and the browser's WebGPU policy
/// both start from it.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodePrompt {
    pub goal: Vec<PromptToken>,
    /// `Subs`: the canonical subtask list, concatenated.
    pub subtasks: Vec<PromptToken>,
    /// The subtask vocabulary: encoded candidates and their texts.
    pub candidates: Vec<(Vec<PromptToken>, String)>,
}

impl EpisodePrompt {
    /// A task's goal prompt, full plan and subtask vocabulary.
    pub fn of_task(vocab: &Vocab, task: &Task, world: &World) -> Result<Self, AgentError> {
        let obs = Observation::of(world);
        let goal = vocab.encode(&task.prompt, &obs)?;
        let text = |p: &Prompt| p.text(world);
        let mut subtasks = Vec::new();
        for s in task.full_plan() {
            subtasks.extend(vocab.encode(&s.prompt, &obs)?);
        }
        let mut candidates = Vec::new();
        for s in task.vocabulary() {
            candidates.push((vocab.encode(&s.prompt, &obs)?, text(&s.prompt)));
        }
        Ok(Self { goal, subtasks, candidates })
    }

    /// Free text ("put the red cube into the container", or "place the red block in the box":
    /// [`crate::data::lexicon`]), resolved against the first observation. The subtask
    /// vocabulary (for read-back and for `subs`) follows from the goal's form and the objects
    /// it names, as for a task.
    pub fn of_text(vocab: &Vocab, text: &str, obs: &Observation) -> Result<Self, AgentError> {
        let goal = vocab.parse(text, obs)?;
        let objects: Vec<usize> = goal
            .iter()
            .filter_map(|t| match t {
                PromptToken::Object(s) => Some(*s),
                PromptToken::Word(_) => None,
            })
            .collect();
        let slot_of = |shape: Shape| obs.overhead.iter().position(|t| t.shape == shape);
        let lid = slot_of(Shape::Lid);
        let container = slot_of(Shape::Container);
        let movable: Vec<usize> =
            objects.iter().copied().filter(|&s| !matches!(obs.overhead[s].shape, Shape::Container | Shape::Lid)).collect();
        // The plan follows from the normalised prompt's words ("place ... in the box" is
        // "put ... into the container"), not from what was typed.
        let word_at = |t: &PromptToken| match t {
            PromptToken::Word(id) => vocab.word(*id),
            PromptToken::Object(_) => None,
        };
        let first_word = goal.first().and_then(word_at).unwrap_or("").to_string();
        let goal_words: Vec<&str> = goal.iter().filter_map(word_at).collect();
        let relation = Relation::read(&goal_words);
        let says_close = goal.iter().skip(1).any(|t| word_at(t) == Some("close"));
        let inst = |t: usize, slots: &[usize]| instantiate(vocab, SUBTASK_TEMPLATES[t], slots, obs);
        let (open, close) = (lid.map(|l| inst(0, &[l])), lid.map(|l| inst(1, &[l])));
        let mut candidates = Vec::new();
        candidates.extend(open.clone());
        candidates.extend(close.clone());
        let mut plan = Vec::new();
        match (first_word.as_str(), movable.as_slice()) {
            ("pour", [from, ..]) => {
                let to = objects.last().copied().unwrap_or(*from);
                if Some(to) == container {
                    plan.extend(open.clone());
                }
                let pour = inst(3, &[*from, to]);
                candidates.push(pour.clone());
                plan.push(pour);
            }
            ("stack", [top, bottom, ..]) => {
                let stack = inst(2, &[*top, *bottom]);
                candidates.push(stack.clone());
                plan.push(stack);
                // A container in the scene makes putting the stack into it a candidate, as
                // for a task; the plan includes it only when the prompt names the container.
                if let Some(c) = container.filter(|&c| c != *bottom) {
                    let place = inst(5, &[c]);
                    candidates.push(place.clone());
                    if objects.contains(&c) {
                        plan.extend(open.clone());
                        plan.push(place);
                    }
                }
            }
            ("stack", [top]) => {
                let bottom = objects.iter().copied().find(|s| s != top).unwrap_or(*top);
                let stack = inst(2, &[*top, bottom]);
                candidates.push(stack.clone());
                plan.push(stack);
            }
            // A relation ("put every red object into the container"): the objects of the scene
            // that it picks go in, in the scene's order; a "put" for every object is a candidate,
            // as for a relational task.
            ("put", _) if relation.is_some() => {
                if let (Some(c), Some(r)) = (container, relation) {
                    plan.extend(open.clone());
                    for (s, t) in obs.overhead.iter().enumerate().filter(|(_, t)| t.shape.graspable()) {
                        let place = inst(4, &[s, c]);
                        candidates.push(place.clone());
                        if r.holds(t.shape, t.colour) {
                            plan.push(place);
                        }
                    }
                }
            }
            ("put", [_, ..]) => {
                // Every object named ("put A and B into the container", the horizon family's
                // form) goes in, in the prompt's order.
                if let Some(c) = container {
                    plan.extend(open.clone());
                    for x in &movable {
                        let place = inst(4, &[*x, c]);
                        candidates.push(place.clone());
                        plan.push(place);
                    }
                    if says_close {
                        plan.extend(close.clone());
                    }
                }
            }
            ("open", _) => plan.extend(open.clone()),
            ("close", _) => plan.extend(close.clone()),
            _ => {}
        }
        let subtasks = plan.iter().flat_map(|(t, _)| t.iter().copied()).collect();
        Ok(Self { goal, subtasks, candidates })
    }

    /// The candidates' token lists, as [`IstarModel::read_back`] takes them.
    pub fn candidate_tokens(&self) -> Vec<Vec<PromptToken>> {
        self.candidates.iter().map(|(t, _)| t.clone()).collect()
    }

    /// The model's input at one query: the observation's objects and proprioception, and the
    /// episode's goal.
    pub fn step_input(&self, obs: &Observation) -> StepInput {
        step_input(obs, self.goal.clone())
    }

    /// `subs`' subtask list for a batch of one sample, for [`StepExtras::subtasks`]; `None` for
    /// the other methods.
    pub fn subtask_batch(&self, method: Method) -> Option<Vec<Vec<PromptToken>>> {
        (method == Method::Subs).then(|| vec![self.subtasks.clone()])
    }
}

/// The graph's outputs at one query, read back to the host (batch row 0): the gates
/// `[N, d]` and the attention `[H, N, N]`, row-major.
#[derive(Clone, Copy, Debug)]
pub struct GraphReadout<'a> {
    pub attribute_gate: &'a [f32],
    pub order_gate: &'a [f32],
    pub attention: &'a [f32],
    /// Nodes N: the batch's object nodes, then the action node.
    pub nodes: usize,
    /// Channels d of a gate.
    pub width: usize,
    /// Attention heads H.
    pub heads: usize,
}

impl Insight {
    /// What one query inferred, for display: `read_back` is the nearest candidate of `prompt`
    /// (its index and cosine similarity), `graph` the gates and attention. The graph's nodes
    /// are the observation's objects, then the action node; a batch's padding nodes are left
    /// out.
    pub fn of_query(prompt: &EpisodePrompt, obs: &Observation, read_back: Option<(usize, f32)>, graph: Option<GraphReadout<'_>>) -> Self {
        let mut insight = Insight {
            candidates: prompt.candidates.iter().map(|(_, t)| t.clone()).collect(),
            nodes: obs.overhead.iter().map(token_name).chain(core::iter::once("action".to_string())).collect(),
            ..Insight::default()
        };
        if let Some((i, sim)) = read_back {
            insight.subprompt = Some(prompt.candidates[i].1.clone());
            insight.subprompt_index = Some(i);
            insight.similarity = sim;
        }
        if let Some(g) = graph {
            let (n, d, h) = (g.nodes, g.width, g.heads);
            let n_obj = obs.overhead.len();
            let rows: Vec<usize> = (0..n).filter(|&i| i < n_obj || i == n - 1).collect(); // the objects, the action node
            let per_node = |v: &[f32]| -> Vec<f32> { rows.iter().map(|&i| v[i * d..(i + 1) * d].iter().sum::<f32>() / d as f32).collect() };
            insight.attribute_gate = per_node(g.attribute_gate);
            insight.order_gate = per_node(g.order_gate);
            insight.attention = rows
                .iter()
                .map(|&i| rows.iter().map(|&j| (0..h).map(|k| g.attention[(k * n + i) * n + j]).sum::<f32>() / h as f32).collect())
                .collect();
        }
        insight
    }
}

/// A trained model driving the arm.
pub struct ModelPolicy {
    model: IstarModel,
    vocab: Vocab,
    started: Option<EpisodePrompt>,
    state: Option<GraphState>,
    last: Option<Insight>,
    /// A diagnostic: the subprompt the action policy reads at the next query instead of the
    /// projected one ([`ModelPolicy::set_oracle_subprompt`]).
    oracle: Option<Vec<PromptToken>>,
}

/// The name of an object token as prompts say it.
pub fn token_name(t: &ObjectToken) -> String {
    match t.shape {
        Shape::Container | Shape::Lid | Shape::Liquid => format!("the {}", t.shape.noun()),
        _ => format!("the {} {}", t.colour.adjective(), t.shape.noun()),
    }
}

/// A subtask template instantiated with object slots, as tokens and text.
fn instantiate(vocab: &Vocab, template: &str, slots: &[usize], obs: &Observation) -> (Vec<PromptToken>, String) {
    let mut tokens = Vec::new();
    let mut words = Vec::new();
    for w in template.split_whitespace() {
        let slot = w.strip_prefix('{').and_then(|r| r.strip_suffix('}')).and_then(|n| n.parse::<usize>().ok());
        match slot.and_then(|i| slots.get(i)) {
            Some(&s) => {
                tokens.push(PromptToken::Object(s));
                words.push(token_name(&obs.overhead[s]));
            }
            None => {
                if let Some(id) = vocab.id(w) {
                    tokens.push(PromptToken::Word(id));
                }
                words.push(w.to_string());
            }
        }
    }
    (tokens, words.join(" "))
}

impl ModelPolicy {
    pub fn new(model: IstarModel) -> Self {
        Self { vocab: Vocab::for_model(model.cfg.vocab_size), model, started: None, state: None, last: None, oracle: None }
    }

    /// From the bytes of a weight file.
    pub fn from_bytes(bytes: &[u8], device: &Device) -> Result<Self, AgentError> {
        Ok(Self::new(weights::from_bytes(bytes, device, None)?))
    }

    /// From a weight file.
    #[cfg(feature = "std")]
    pub fn load(path: &std::path::Path, device: &Device) -> Result<Self, AgentError> {
        Ok(Self::new(weights::load(path, device, None)?))
    }

    pub fn method(&self) -> Method {
        self.model.cfg.method
    }

    pub fn model(&self) -> &IstarModel {
        &self.model
    }

    /// The prompt of the episode under way, once started.
    pub fn episode_prompt(&self) -> Option<&EpisodePrompt> {
        self.started.as_ref()
    }

    /// What the model inferred at the last query.
    pub fn last_insight(&self) -> Option<&Insight> {
        self.last.as_ref()
    }

    /// Starts an episode of a task (what [`Policy::reset`] does).
    pub fn begin_task(&mut self, task: &Task, world: &World) -> Result<(), AgentError> {
        let prompt = EpisodePrompt::of_task(&self.vocab, task, world)?;
        self.start(prompt);
        Ok(())
    }

    /// Starts an episode from free text ([`EpisodePrompt::of_text`]).
    pub fn begin_text(&mut self, text: &str, obs: &Observation) -> Result<(), AgentError> {
        let prompt = EpisodePrompt::of_text(&self.vocab, text, obs)?;
        self.start(prompt);
        Ok(())
    }

    fn start(&mut self, prompt: EpisodePrompt) {
        self.started = Some(prompt);
        self.state = None;
        self.last = None;
    }

    /// A diagnostic for methods with a subprompt projector: at the next queries the action
    /// policy reads `tokens` (the true subprompt of the subtask the scene needs, from the
    /// predicates) in place of the projected subprompt, as in training under teacher forcing.
    /// The pre-action module, graph and projector still run, and the read-back still reports
    /// what the projector said (for the default `Enc` projector; an `EncDec` one is
    /// teacher-forced with `tokens`). `None` restores the model's own subprompt. Other methods
    /// ignore it.
    pub fn set_oracle_subprompt(&mut self, tokens: Option<Vec<PromptToken>>) {
        self.oracle = tokens;
    }

    /// One policy query: the next chunk of actions and what the model inferred.
    pub fn next(&mut self, obs: &Observation) -> Result<(Decision, Insight), AgentError> {
        self.next_traced(obs, &mut |_| {})
    }

    /// [`ModelPolicy::next`], calling `mark(stage)` as each [`Stage`] ends (for `istar bench`).
    pub fn next_traced(&mut self, obs: &Observation, mark: &mut dyn FnMut(Stage)) -> Result<(Decision, Insight), AgentError> {
        let started = self.started.as_ref().ok_or(AgentError::NotStarted)?;
        let oracle = self.oracle.clone().filter(|_| self.model.projector.is_some()).map(|t| vec![t]);
        let (input, chunk, out) = query_model(&self.model, started, obs, self.state.take(), oracle.as_deref(), mark)?;
        let values = QueryValues {
            chunk: to_vec(chunk),
            subprompt: out.subprompt.as_ref().map(|s| (to_vec(s.clone()), s.dims())),
            graph: out.graph.as_ref().map(|g| GraphValues {
                attribute_gate: to_vec(g.attr_gate.clone()),
                order_gate: to_vec(g.order_gate.clone()),
                attention: to_vec(g.attention.clone()),
                nodes: g.attr_gate.dims()[1],
                width: g.attr_gate.dims()[2],
                heads: g.attention.dims()[1],
            }),
        };
        self.state = out.state.map(GraphState::detach);
        let (decision, insight) = decide(&self.model, started, obs, &input, values, mark)?;
        self.last = Some(insight.clone());
        Ok((decision, insight))
    }
}

/// The start of every model query, on the CPU and on WebGPU: the model input of `obs` under
/// the episode's prompt (with `subs`' subtask list), and one step of `model` carrying the
/// graph's `state`; `oracle` teacher-forces the subprompt ([`ModelPolicy::set_oracle_subprompt`]).
/// Returns the input, the chunk head's output `[1, K, A]` and the whole step output; a model
/// without a chunk head is refused.
pub fn query_model(
    model: &IstarModel,
    started: &EpisodePrompt,
    obs: &Observation,
    state: Option<GraphState>,
    oracle: Option<&[Vec<PromptToken>]>,
    mark: &mut dyn FnMut(Stage),
) -> Result<(StepInput, Tensor<3>, StepOutput), AgentError> {
    let input = started.step_input(obs);
    let subs = started.subtask_batch(model.cfg.method);
    let extras = StepExtras { subtasks: subs.as_deref(), teacher_subprompts: oracle, policy_teacher: oracle.map(|_| &[true][..]) };
    let out = model.step_traced(core::slice::from_ref(&input), state, extras, mark)?;
    let ActionPrediction::Chunk(chunk) = &out.action else {
        return Err(ModelError::Missing("a chunk head for closed-loop control").into());
    };
    Ok((input, chunk.clone(), out))
}

/// One query's outputs, read back to the host (batch row 0): the chunk head's values, the
/// projected subprompt and the graph's gates and attention, for the methods that have them.
/// The CPU policy reads them at once; the browser's WebGPU policy in one asynchronous read-back.
#[derive(Clone, Debug, Default)]
pub struct QueryValues {
    /// The chunk head's output, `chunk_len × action_dim` (scaled, accumulated).
    pub chunk: Vec<f32>,
    /// The projected subprompt `[1, S, p]` and its shape.
    pub subprompt: Option<(Vec<f32>, [usize; 3])>,
    pub graph: Option<GraphValues>,
}

/// The graph's gates `[N, d]` and attention `[H, N, N]` of one query, row-major.
#[derive(Clone, Debug, Default)]
pub struct GraphValues {
    pub attribute_gate: Vec<f32>,
    pub order_gate: Vec<f32>,
    pub attention: Vec<f32>,
    /// Nodes N, channels d of a gate, attention heads H.
    pub nodes: usize,
    pub width: usize,
    pub heads: usize,
}

/// The end of every model query, on the CPU and in the browser: the chunk's actions (an
/// unexecutable chunk is an error), the subprompt read back against the episode's candidates
/// on `host` (a model on the CPU with the same weights), and what the page shows. `input` is
/// the query's model input ([`EpisodePrompt::step_input`]); `mark` sees [`Stage::ReadBack`]
/// and [`Stage::Insight`] end.
pub fn decide(
    host: &IstarModel,
    started: &EpisodePrompt,
    obs: &Observation,
    input: &StepInput,
    values: QueryValues,
    mark: &mut dyn FnMut(Stage),
) -> Result<(Decision, Insight), AgentError> {
    let chunk = chunk_actions(&values.chunk, host.cfg.rot_scale);
    let read_back = match (values.subprompt, started.candidates.is_empty()) {
        (Some((sub, dims)), false) => {
            let sub = burn::tensor::Tensor::<3>::from_data(burn::tensor::TensorData::new(sub, dims), &host.device());
            let nearest = host.read_back(core::slice::from_ref(input), &sub, &started.candidate_tokens())?[0];
            mark(Stage::ReadBack);
            Some(nearest)
        }
        _ => None,
    };
    let insight = match &values.graph {
        Some(g) => {
            let readout = GraphReadout {
                attribute_gate: &g.attribute_gate,
                order_gate: &g.order_gate,
                attention: &g.attention,
                nodes: g.nodes,
                width: g.width,
                heads: g.heads,
            };
            let insight = Insight::of_query(started, obs, read_back, Some(readout));
            mark(Stage::Insight);
            insight
        }
        None => Insight::of_query(started, obs, read_back, None),
    };
    let chunk = ActionChunk::new(chunk).map_err(|e| AgentError::Chunk(format!("{e}")))?;
    Ok((Decision { chunk, labels: None }, insight))
}

impl From<AgentError> for PolicyError {
    fn from(e: AgentError) -> Self {
        PolicyError(e.to_string())
    }
}

/// A learned policy runs wherever it is put: it reads the prompt and the observations, never
/// the scene.
impl<S: Scene + ?Sized> Policy<S> for ModelPolicy {
    /// Starts from the prompt as text ([`ModelPolicy::begin_text`]); a task's own prompt gives
    /// what [`ModelPolicy::begin_task`] gives (tested for every variant).
    fn reset(&mut self, prompt: &str, first: &Observation, _scene: &S) -> Result<(), PolicyError> {
        self.started = None;
        Ok(self.begin_text(prompt, first)?)
    }
    /// A learned policy never says it is finished: it answers every query, or fails with the
    /// model's error.
    fn act(&mut self, obs: &Observation, _scene: &S) -> Result<Option<crate::robot::policy::Decision<S::Label>>, PolicyError> {
        Ok(Some(crate::robot::policy::Decision::unlabelled(self.next(obs)?.0.chunk)))
    }
    fn insight(&self) -> Option<&Insight> {
        self.last.as_ref()
    }
}
