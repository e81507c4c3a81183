//! The policies the page runs: the scripted expert (privileged, for reference) and the
//! shipped models through `istar_core::agent::ModelPolicy` on the CPU (Flex). On WebGPU a
//! model is run by [`GpuPolicy`]: the same model step, its outputs read back asynchronously
//! (a browser cannot block on a GPU read-back), then the same `istar_core::agent::decide`.
use istar_core::agent::{AgentError, Insight, ModelPolicy};
use istar_core::robot::observation::Observation;
use istar_core::sim::episode::{Decision, ExpertPolicy, Policy};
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
                p.reset(task, world).map_err(|e| AgentError::Policy(e.0))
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
            Brain::Expert(p) => Ok(p.act(obs, world).map_err(|e| e.0)?.map(|decision| Answer { decision, insight: None })),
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
    use burn::tensor::{TensorData, Transaction};
    use istar_core::agent::{decide, query_model, GraphValues, QueryValues};
    use istar_core::model::{GraphState, IstarModel};

    /// A model on WebGPU. Its prompt and the end of every query (the subprompt's read-back,
    /// which encodes a handful of candidate prompts and compares them on the host) are a
    /// [`ModelPolicy`] on a CPU twin of the same weights; only the step runs on the GPU.
    pub struct GpuPolicy {
        gpu: IstarModel,
        host: ModelPolicy,
        state: Option<GraphState>,
    }

    fn read_err(e: impl core::fmt::Debug) -> String {
        format!("WebGPU readback failed: {e:?}")
    }

    impl GpuPolicy {
        pub fn new(gpu: IstarModel, cpu: IstarModel) -> Self {
            Self { gpu, host: ModelPolicy::new(cpu), state: None }
        }

        /// As `ModelPolicy::begin_task`.
        pub fn begin_task(&mut self, task: &Task, world: &World) -> Result<(), AgentError> {
            self.state = None;
            self.host.begin_task(task, world)
        }

        /// As `ModelPolicy::begin_text`.
        pub fn begin_text(&mut self, text: &str, obs: &Observation) -> Result<(), AgentError> {
            self.state = None;
            self.host.begin_text(text, obs)
        }

        /// As `ModelPolicy::next`, reading the outputs back with one asynchronous transaction
        /// and ending in the same `istar_core::agent::decide`.
        pub async fn next(&mut self, obs: &Observation) -> Result<(Decision, Insight), String> {
            let started = self.host.episode_prompt().ok_or(AgentError::NotStarted.to_string())?;
            let (input, chunk, out) =
                query_model(&self.gpu, started, obs, self.state.take(), None, &mut |_| {}).map_err(|e| e.to_string())?;
            let mut tx = Transaction::default().register(chunk);
            if let Some(s) = &out.subprompt {
                tx = tx.register(s.clone());
            }
            if let Some(g) = &out.graph {
                tx = tx.register(g.attr_gate.clone()).register(g.order_gate.clone()).register(g.attention.clone());
            }
            let mut data = tx.execute_async().await.map_err(read_err)?.into_iter();
            let mut next_vec = || -> Result<Vec<f32>, String> {
                let d: TensorData = data.next().ok_or_else(|| read_err("missing tensor"))?;
                d.convert::<f32>().try_into_vec::<f32>().map_err(read_err)
            };
            let mut values = QueryValues { chunk: next_vec()?, ..QueryValues::default() };
            if let Some(s) = &out.subprompt {
                values.subprompt = Some((next_vec()?, s.dims()));
            }
            if let Some(g) = &out.graph {
                let (attribute_gate, order_gate, attention) = (next_vec()?, next_vec()?, next_vec()?);
                let ([_, nodes, width], [_, heads, _, _]) = (g.attr_gate.dims(), g.attention.dims());
                values.graph = Some(GraphValues { attribute_gate, order_gate, attention, nodes, width, heads });
            }
            self.state = out.state.map(GraphState::detach);
            decide(self.host.model(), started, obs, &input, values, &mut |_| {}).map_err(|e| e.to_string())
        }
    }
}
