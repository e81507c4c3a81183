//! The policies the page runs: the scripted expert (privileged, for reference) and the
//! shipped models through `istar_core::agent::ModelPolicy` on the CPU (Flex). On WebGPU a
//! model is run by [`GpuPolicy`]: the same model step, its outputs read back asynchronously
//! (a browser cannot block on a GPU read-back), then the same `istar_core::agent::decide`.
use istar_core::agent::Insight;
#[cfg(feature = "webgpu")]
use istar_core::agent::{AgentError, ModelPolicy};
use istar_core::robot::observation::Observation;
use istar_core::sim::episode::{Decision, Policy, Runner, SimScene};

#[cfg(feature = "webgpu")]
pub use gpu::GpuPolicy;

/// The policy behind one view: one that answers at once (the scripted expert, a model on the
/// CPU: `istar_core`'s own policies), or a model on WebGPU, whose answer is awaited.
pub enum Brain {
    Now(Box<dyn Policy<SimScene>>),
    #[cfg(feature = "webgpu")]
    Gpu(Box<GpuPolicy>),
}

/// One answer of a policy query.
pub struct Answer {
    pub decision: Decision,
    pub insight: Option<Insight>,
}

impl Brain {
    /// Starts the runner's episode from `prompt` (the task's own, or one typed), refusing a
    /// prompt the policy cannot read.
    pub fn begin(&mut self, run: &Runner, prompt: &str) -> Result<(), String> {
        match self {
            Brain::Now(p) => run.try_start(p.as_mut(), prompt).map_err(|e| e.0),
            #[cfg(feature = "webgpu")]
            Brain::Gpu(p) => p.reset(prompt, &Observation::of(run.world())).map_err(|e| e.to_string()),
        }
    }

    /// One query of a policy that answers at once; `None` when the expert considers the task
    /// done.
    pub fn next_sync(&mut self, obs: &Observation, scene: &SimScene) -> Result<Option<Answer>, String> {
        match self {
            Brain::Now(p) => {
                let decision = p.act(obs, scene).map_err(|e| e.0)?;
                Ok(decision.map(|decision| Answer { decision, insight: p.insight().cloned() }))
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

        /// Starts an episode from its prompt, as `ModelPolicy`'s `Policy::reset` does.
        pub fn reset(&mut self, prompt: &str, first: &Observation) -> Result<(), AgentError> {
            self.state = None;
            self.host.begin_text(prompt, first)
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
