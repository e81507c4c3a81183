//! The policies the page runs: the scripted expert (privileged, for reference) and the
//! shipped models through `istar_core::agent::ModelPolicy` on the CPU (Flex). On WebGPU a
//! model is run by [`GpuPolicy`], the same steps as `ModelPolicy::next` with the tensors
//! read back asynchronously (a browser cannot block on a GPU readback, and
//! `ModelPolicy::next` reads synchronously).
use istar_core::agent::{AgentError, Insight, ModelPolicy};
use istar_core::sim::episode::{Decision, ExpertPolicy, Policy};
use istar_core::sim::observation::Observation;
use istar_core::sim::tasks::Task;
use istar_core::sim::world::World;

#[cfg(feature = "webgpu")]
pub use gpu::GpuPolicy;

/// The brain behind one view.
pub enum Brain {
    Expert(ExpertPolicy),
    Cpu(Box<ModelPolicy>),
    #[cfg(feature = "webgpu")]
    Gpu(Box<GpuPolicy>),
}

/// One answer of a policy query.
pub struct Answer {
    pub decision: Decision,
    pub insight: Option<Insight>,
}

impl Brain {
    /// Starts an episode from the task, or from typed text against the first observation.
    pub fn begin(&mut self, task: &Task, world: &World, text: Option<&str>) -> Result<(), AgentError> {
        let obs = Observation::of(world);
        match self {
            Brain::Expert(p) => {
                if let Some(t) = text {
                    // The expert plans from the task; a typed prompt is still checked word by word.
                    istar_core::data::vocab::Vocab::suite().parse(t, &obs)?;
                }
                p.reset(task, world);
                Ok(())
            }
            Brain::Cpu(p) => match text {
                Some(t) => p.begin_text(t, &obs),
                None => p.begin_task(task, world),
            },
            #[cfg(feature = "webgpu")]
            Brain::Gpu(p) => match text {
                Some(t) => p.begin_text(t, &obs),
                None => p.begin_task(task, world),
            },
        }
    }

    /// One query of a policy that answers at once (the expert, a model on the CPU);
    /// `None` when the expert considers the task done.
    pub fn next_sync(&mut self, obs: &Observation, world: &World) -> Result<Option<Answer>, String> {
        match self {
            Brain::Expert(p) => Ok(p.act(obs, world).map(|decision| Answer { decision, insight: None })),
            Brain::Cpu(p) => {
                let (decision, insight) = p.next(obs).map_err(|e| e.to_string())?;
                Ok(Some(Answer { decision, insight: Some(insight) }))
            }
            #[cfg(feature = "webgpu")]
            Brain::Gpu(_) => Err("a WebGPU policy answers asynchronously".into()),
        }
    }
}

#[cfg(feature = "webgpu")]
mod gpu {
    use super::*;
    use burn::tensor::{Device, Tensor, TensorData, Transaction};
    use istar_core::agent::token_name;
    use istar_core::data::features::{chunk_actions, step_input};
    use istar_core::data::vocab::Vocab;
    use istar_core::model::{ActionPrediction, GraphState, IstarModel, Method, ModelError, PromptToken, StepExtras};
    use istar_core::robot::chunk::ActionChunk;
    use istar_core::sim::object::Shape;
    use istar_core::sim::prompt::Prompt;
    use istar_core::sim::tasks::SUBTASK_TEMPLATES;

    /// The episode's prompt, encoded once against the first observation.
    struct Started {
        goal: Vec<PromptToken>,
        subtasks: Vec<PromptToken>,
        candidates: Vec<(Vec<PromptToken>, String)>,
    }

    /// A model on WebGPU; its read-back of the subprompt runs on a CPU twin of the same
    /// weights (it encodes a handful of candidate prompts and compares them on the host).
    pub struct GpuPolicy {
        gpu: IstarModel,
        cpu: IstarModel,
        vocab: Vocab,
        started: Option<Started>,
        state: Option<GraphState>,
    }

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

    fn read_err(e: impl core::fmt::Debug) -> String {
        format!("WebGPU readback failed: {e:?}")
    }

    impl GpuPolicy {
        pub fn new(gpu: IstarModel, cpu: IstarModel) -> Self {
            Self { gpu, cpu, vocab: Vocab::suite(), started: None, state: None }
        }

        /// As `ModelPolicy::begin_task`.
        pub fn begin_task(&mut self, task: &Task, world: &World) -> Result<(), AgentError> {
            let obs = Observation::of(world);
            let goal = self.vocab.encode(&task.prompt, &obs)?;
            let text = |p: &Prompt| p.text(world);
            let mut subtasks = Vec::new();
            for s in task.full_plan() {
                subtasks.extend(self.vocab.encode(&s.prompt, &obs)?);
            }
            let mut candidates = Vec::new();
            for s in task.vocabulary() {
                candidates.push((self.vocab.encode(&s.prompt, &obs)?, text(&s.prompt)));
            }
            self.start(Started { goal, subtasks, candidates });
            Ok(())
        }

        /// As `ModelPolicy::begin_text`: the subtask vocabulary follows from the goal's form.
        pub fn begin_text(&mut self, text: &str, obs: &Observation) -> Result<(), AgentError> {
            let goal = self.vocab.parse(text, obs)?;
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
            let movable: Vec<usize> = objects
                .iter()
                .copied()
                .filter(|&s| !matches!(obs.overhead[s].shape, Shape::Container | Shape::Lid))
                .collect();
            let first_word = text.split_whitespace().next().unwrap_or("").to_lowercase();
            let v = &self.vocab;
            let inst = |t: usize, slots: &[usize]| instantiate(v, SUBTASK_TEMPLATES[t], slots, obs);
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
                    if let Some(c) = container.filter(|c| objects.contains(c)) {
                        let place = inst(5, &[c]);
                        candidates.push(place.clone());
                        plan.extend(open.clone());
                        plan.push(place);
                    }
                }
                ("stack", [top]) => {
                    let bottom = objects.iter().copied().find(|s| s != top).unwrap_or(*top);
                    let stack = inst(2, &[*top, bottom]);
                    candidates.push(stack.clone());
                    plan.push(stack);
                }
                ("put", [x, ..]) => {
                    if let Some(c) = container {
                        let place = inst(4, &[*x, c]);
                        candidates.push(place.clone());
                        plan.extend(open.clone());
                        plan.push(place);
                        if text.contains("close") {
                            plan.extend(close.clone());
                        }
                    }
                }
                ("open", _) => plan.extend(open.clone()),
                ("close", _) => plan.extend(close.clone()),
                _ => {}
            }
            let subtasks = plan.iter().flat_map(|(t, _)| t.iter().copied()).collect();
            self.start(Started { goal, subtasks, candidates });
            Ok(())
        }

        fn start(&mut self, s: Started) {
            self.started = Some(s);
            self.state = None;
        }

        /// As `ModelPolicy::next`, reading the outputs back with one asynchronous transaction.
        pub async fn next(&mut self, obs: &Observation) -> Result<(Decision, Insight), String> {
            let started = self.started.as_ref().ok_or(AgentError::NotStarted.to_string())?;
            let input = step_input(obs, started.goal.clone());
            let batch = core::slice::from_ref(&input);
            let subs = (self.gpu.cfg.method == Method::Subs).then(|| vec![started.subtasks.clone()]);
            let extras = StepExtras { subtasks: subs.as_deref(), teacher_subprompts: None };
            let out = self.gpu.step(batch, self.state.take(), extras).map_err(|e| AgentError::from(e).to_string())?;
            let ActionPrediction::Chunk(chunk_t) = &out.action else {
                return Err(AgentError::from(ModelError::Missing("a chunk head for closed-loop control")).to_string());
            };
            let mut tx = Transaction::default().register(chunk_t.clone());
            let sub_dims = out.subprompt.as_ref().map(|s| s.dims());
            if let Some(s) = &out.subprompt {
                tx = tx.register(s.clone());
            }
            let graph_dims = out.graph.as_ref().map(|g| (g.attr_gate.dims(), g.attention.dims()));
            if let Some(g) = &out.graph {
                tx = tx.register(g.attr_gate.clone()).register(g.order_gate.clone()).register(g.attention.clone());
            }
            let mut data = tx.execute_async().await.map_err(read_err)?.into_iter();
            let mut next_vec = || -> Result<Vec<f32>, String> {
                let d: TensorData = data.next().ok_or_else(|| read_err("missing tensor"))?;
                d.convert::<f32>().try_into_vec::<f32>().map_err(read_err)
            };
            let chunk = chunk_actions(&next_vec()?);
            let mut insight = Insight {
                candidates: started.candidates.iter().map(|(_, t)| t.clone()).collect(),
                nodes: obs.overhead.iter().map(token_name).chain(core::iter::once("action".to_string())).collect(),
                ..Insight::default()
            };
            if let Some(dims) = sub_dims {
                let sub = next_vec()?;
                if !started.candidates.is_empty() {
                    let cpu_dev: Device = self.cpu.device();
                    let sub = Tensor::<3>::from_data(TensorData::new(sub, dims), &cpu_dev);
                    let cands: Vec<Vec<PromptToken>> = started.candidates.iter().map(|(t, _)| t.clone()).collect();
                    let (i, sim) =
                        self.cpu.read_back(batch, &sub, &cands).map_err(|e| AgentError::from(e).to_string())?[0];
                    insight.subprompt = Some(started.candidates[i].1.clone());
                    insight.subprompt_index = Some(i);
                    insight.similarity = sim;
                }
            }
            if let Some(([_, n, d], [_, h, _, _])) = graph_dims {
                let (attr, order, att) = (next_vec()?, next_vec()?, next_vec()?);
                let n_obj = obs.overhead.len();
                let keep = |i: usize| i < n_obj || i == n - 1; // the objects, the action node
                let per_node = |v: &[f32]| -> Vec<f32> {
                    (0..n).filter(|&i| keep(i)).map(|i| v[i * d..(i + 1) * d].iter().sum::<f32>() / d as f32).collect()
                };
                insight.attribute_gate = per_node(&attr);
                insight.order_gate = per_node(&order);
                let rows: Vec<usize> = (0..n).filter(|&i| keep(i)).collect();
                insight.attention = rows
                    .iter()
                    .map(|&i| rows.iter().map(|&j| (0..h).map(|k| att[(k * n + i) * n + j]).sum::<f32>() / h as f32).collect())
                    .collect();
            }
            self.state = out.state.map(GraphState::detach);
            let chunk = ActionChunk::new(chunk).map_err(|e| AgentError::Chunk(format!("{e}")).to_string())?;
            Ok((Decision { chunk, labels: None }, insight))
        }
    }
}
