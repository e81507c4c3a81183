//! Parity probe: one loaded model's raw outputs for the first observation of a seeded scene,
//! on a chosen backend, for comparison with the same computation natively
//! (`tests/browser.rs` computes the native side with `istar-core` on Flex).
use burn::tensor::{Tensor, TensorData, Transaction};
use istar_core::data::features::step_input;
use istar_core::data::vocab::Vocab;
use istar_core::model::{ActionPrediction, StepExtras, StepInput, StepOutput};
use istar_core::robot::observation::Observation;
use istar_core::sim::tasks::{Task, TaskSpec, Variant};
use serde::Serialize;
use wasm_bindgen::prelude::*;

use crate::{now_ms, to_js, Backend, RUNTIME};

/// Outputs of one model step, flattened row-major.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StepValues {
    pub action: Vec<f32>,
    pub subprompt: Vec<f32>,
    pub attr_gate: Vec<f32>,
    pub order_gate: Vec<f32>,
    pub attention: Vec<f32>,
}

#[derive(Clone, Debug, Serialize)]
pub struct ProbeOutput {
    pub backend: Backend,
    pub input: StepInput,
    /// Two steps on the same input: t = 1 (no state) and t = 2 (the state of t = 1).
    pub steps: Vec<StepValues>,
    pub ms: f64,
}

async fn values(out: &StepOutput) -> Result<StepValues, String> {
    let mut parts: Vec<Tensor<3>> = Vec::new();
    let mut names = Vec::new();
    match &out.action {
        ActionPrediction::Chunk(t) => {
            parts.push(t.clone());
            names.push("action")
        }
        ActionPrediction::Bins(b) => {
            parts.push(Tensor::cat(b.clone(), 1).unsqueeze_dim::<3>(0));
            names.push("action")
        }
    }
    if let Some(s) = &out.subprompt {
        parts.push(s.clone());
        names.push("subprompt");
    }
    let mut tx = Transaction::default();
    for p in parts {
        tx = tx.register(p);
    }
    if let Some(g) = &out.graph {
        tx = tx.register(g.attr_gate.clone()).register(g.order_gate.clone()).register(g.attention.clone());
        names.extend(["attr_gate", "order_gate", "attention"]);
    }
    let data = tx.execute_async().await.map_err(|e| format!("readback failed: {e:?}"))?;
    let mut v = StepValues::default();
    for (name, d) in names.into_iter().zip(data) {
        let d: TensorData = d;
        let x = d.convert::<f32>().try_into_vec::<f32>().map_err(|e| format!("{e:?}"))?;
        match name {
            "action" => v.action = x,
            "subprompt" => v.subprompt = x,
            "attr_gate" => v.attr_gate = x,
            "order_gate" => v.order_gate = x,
            _ => v.attention = x,
        }
    }
    Ok(v)
}

async fn run(name: String, variant: String, seed: u64, backend: Backend) -> Result<ProbeOutput, String> {
    let loaded = RUNTIME.with(|r| r.borrow().models.get(&name).cloned()).ok_or_else(|| format!("no model '{name}' is loaded"))?;
    let model = match backend {
        Backend::Cpu => loaded.cpu.clone(),
        Backend::Webgpu => loaded.gpu.clone().ok_or("WebGPU is not in use on this page")?,
    };
    let variant: Variant = variant.parse().map_err(|e: istar_core::sim::tasks::TaskError| e.to_string())?;
    let task = Task::new(&TaskSpec::new(variant, seed)).map_err(|e| e.to_string())?;
    let world = task.build().map_err(|e| e.to_string())?;
    let obs = Observation::of(&world);
    let goal = Vocab::suite().encode(&task.prompt, &obs).map_err(|e| e.to_string())?;
    let input = step_input(&obs, goal);
    let subs: Vec<_> = task.full_plan().iter().flat_map(|s| Vocab::suite().encode(&s.prompt, &obs).unwrap_or_default()).collect();
    let subs = vec![subs];
    let extras = StepExtras { subtasks: Some(&subs), teacher_subprompts: None, policy_teacher: None };
    let batch = core::slice::from_ref(&input);
    let t0 = now_ms();
    let first = model.step(batch, None, extras).map_err(|e| e.to_string())?;
    let v1 = values(&first).await?;
    let second = model.step(batch, first.state.clone(), extras).map_err(|e| e.to_string())?;
    let v2 = values(&second).await?;
    Ok(ProbeOutput { backend, input, steps: vec![v1, v2], ms: now_ms() - t0 })
}

/// Runs the probe: `probe("istar", "place-lid-closed", 0, "webgpu")`.
#[wasm_bindgen]
pub fn probe(name: String, variant: String, seed: u64, backend: String) -> js_sys::Promise {
    wasm_bindgen_futures::future_to_promise(async move {
        let backend = match backend.as_str() {
            "webgpu" => Backend::Webgpu,
            "cpu" => Backend::Cpu,
            other => return Err(JsValue::from(JsError::new(&format!("unknown backend '{other}'")))),
        };
        let out = run(name, variant, seed, backend).await.map_err(|e| JsValue::from(JsError::new(&e)))?;
        to_js(&out).map_err(JsValue::from)
    })
}
