//! # istar-web
//!
//! The `istar-core` simulator and model in the browser. The model runs on WebGPU through
//! burn-wgpu, or on the CPU (burn's Flex backend) where WebGPU is missing or fails to
//! initialise; the page is told which and why. This crate holds no physics and no model
//! logic of its own: it steps `istar_core`'s world, queries `istar_core`'s policies and hands
//! the page what to draw (see `www/`).
//!
//! The API (all structured values go through serde-wasm-bindgen; see the TypeScript types in
//! `pkg/istar_web.d.ts`):
//! - `init(prefer)` picks the backend; `loadWeights(name, bytes)` loads a shipped model;
//! - `new Episode(options)` resets a seeded scene (task variant, lid, seed, method, prompt);
//! - `episode.query()` asks the policy for its next 25-action chunk and reports what it
//!   inferred (subprompt, similarity, gates, attention, latency); `episode.tick(n)` runs `n`
//!   control ticks of that chunk at 125 Hz and returns the frame to draw; `episode.step()`
//!   does one query and its whole chunk; `episode.run()` runs to the end and returns the
//!   staged score card.
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

use burn::tensor::Device;
use istar_core::model::{weights, IstarModel, Method};
use serde::{Deserialize, Serialize};
use wasm_bindgen::prelude::*;

mod episode;
mod policy;
mod probe;
mod scene;

pub use episode::Episode;

#[wasm_bindgen(typescript_custom_section)]
const TS_TYPES: &'static str = r#"
export type BackendName = "webgpu" | "cpu";
export interface BackendInfo { backend: BackendName; reason: string; webgpu_available: boolean; init_ms: number }
export interface ModelInfo { name: string; method: string; parameters: number; bytes: number; load_ms: number; backends: BackendName[] }
export interface EpisodeOptions { variant?: string; task?: string; lid?: "open" | "closed"; seed?: number; method?: string;
  prompt?: string; max_chunks?: number; stop_on_success?: boolean; backend?: BackendName }
"#;

/// Which backend runs the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    Webgpu,
    Cpu,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Webgpu => "webgpu",
            Backend::Cpu => "cpu",
        }
    }
}

/// A loaded model: its weights on the CPU, and on the GPU where WebGPU is up.
pub(crate) struct Loaded {
    pub cpu: IstarModel,
    pub gpu: Option<IstarModel>,
    pub info: ModelInfo,
}

#[derive(Clone, Debug, Serialize)]
pub struct ModelInfo {
    pub name: String,
    pub method: String,
    pub parameters: usize,
    pub bytes: usize,
    pub load_ms: f64,
    pub backends: Vec<Backend>,
}

#[derive(Clone, Debug, Serialize)]
pub struct BackendInfo {
    pub backend: Backend,
    /// Why this backend (e.g. why WebGPU was not used).
    pub reason: String,
    pub webgpu_available: bool,
    pub init_ms: f64,
}

#[derive(Default)]
pub(crate) struct Runtime {
    pub gpu: Option<Device>,
    pub info: Option<BackendInfo>,
    pub models: BTreeMap<String, Rc<Loaded>>,
}

thread_local! {
    pub(crate) static RUNTIME: RefCell<Runtime> = RefCell::new(Runtime::default());
}

pub(crate) fn to_js<T: Serialize>(v: &T) -> Result<JsValue, JsError> {
    let ser = serde_wasm_bindgen::Serializer::new().serialize_maps_as_objects(true);
    v.serialize(&ser).map_err(|e| JsError::new(&format!("cannot convert a result for the page: {e}")))
}

pub(crate) fn now_ms() -> f64 {
    let perf = js_sys::Reflect::get(&js_sys::global(), &JsValue::from_str("performance"))
        .ok()
        .and_then(|p| p.dyn_into::<web_sys::Performance>().ok());
    match perf {
        Some(p) => p.now(),
        None => js_sys::Date::now(),
    }
}

pub(crate) fn method_name(m: Method) -> String {
    serde_json::to_value(m).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_else(|| format!("{m:?}").to_lowercase())
}

#[cfg(target_arch = "wasm32")]
extern "C" {
    /// The static constructors wasm-ld collects (some dependencies register items at start-up).
    fn __wasm_call_ctors();
}

#[wasm_bindgen(start)]
pub fn start() {
    // Run the constructors once, here. Without this explicit call wasm-ld wraps *every* export
    // in a call to them (its "command" model), which cost about 0.5 ms per call into the wasm
    // (measured: a trivial export took 0.49 ms; a frame of the scene 200 ms).
    #[cfg(target_arch = "wasm32")]
    // SAFETY: called once, at instantiation (`__wbindgen_start`), before any other export.
    unsafe {
        __wasm_call_ctors()
    };
    console_error_panic_hook::set_once();
}

/// Whether this build has the WebGPU backend compiled in.
#[wasm_bindgen(js_name = hasWebgpuBackend)]
pub fn has_webgpu_backend() -> bool {
    cfg!(feature = "webgpu")
}

/// Picks the backend: `"webgpu"` tries WebGPU and falls back to the CPU with the reason;
/// `"cpu"` uses the CPU. Call once, before loading weights; later calls report the choice.
#[wasm_bindgen]
pub async fn init(prefer: String) -> Result<JsValue, JsError> {
    if let Some(info) = RUNTIME.with(|r| r.borrow().info.clone()) {
        return to_js(&info);
    }
    let t0 = now_ms();
    let gpu_in_browser = js_sys::Reflect::get(&js_sys::global(), &JsValue::from_str("navigator"))
        .ok()
        .and_then(|n| js_sys::Reflect::get(&n, &JsValue::from_str("gpu")).ok())
        .is_some_and(|g| !g.is_undefined() && !g.is_null());
    let (device, reason) = match prefer.as_str() {
        "cpu" => (None, "the CPU was asked for".to_string()),
        "webgpu" | "" | "auto" => init_gpu(gpu_in_browser).await,
        other => return Err(JsError::new(&format!("unknown backend '{other}': expected \"webgpu\" or \"cpu\""))),
    };
    let info = BackendInfo {
        backend: if device.is_some() { Backend::Webgpu } else { Backend::Cpu },
        reason,
        webgpu_available: device.is_some(),
        init_ms: now_ms() - t0,
    };
    RUNTIME.with(|r| {
        let mut r = r.borrow_mut();
        r.gpu = device;
        r.info = Some(info.clone());
    });
    to_js(&info)
}

#[cfg(feature = "webgpu")]
async fn init_gpu(gpu_in_browser: bool) -> (Option<Device>, String) {
    if !gpu_in_browser {
        return (None, "this browser has no WebGPU (navigator.gpu is missing): running on the CPU".into());
    }
    match Device::wgpu_options().init_async().await {
        Ok(d) => {
            // A first tiny op: an adapter that cannot run burn's kernels fails here, not mid-episode.
            let t = burn::tensor::Tensor::<1>::from_floats([1.0, 2.0, 3.0], &d);
            match (t.clone() * t).sum().into_data_async().await {
                Ok(data) if data.try_to_vec::<f32>().ok().and_then(|v| v.first().copied()) == Some(14.0) => {
                    (Some(d), "WebGPU adapter initialised".into())
                }
                Ok(_) => (None, "WebGPU computed a wrong test result: running on the CPU".into()),
                Err(e) => (None, format!("WebGPU failed a test computation ({e:?}): running on the CPU")),
            }
        }
        Err(e) => {
            // One short sentence for the page; wgpu's own message goes to the console.
            let raw = e.to_string();
            web_sys::console::warn_1(&JsValue::from_str(&format!("WebGPU did not initialise: {raw}")));
            let why = if raw.to_ascii_lowercase().contains("adapter") { "no WebGPU adapter is available" } else { "WebGPU did not start" };
            (None, format!("{why}: running on the CPU"))
        }
    }
}

#[cfg(not(feature = "webgpu"))]
async fn init_gpu(_gpu_in_browser: bool) -> (Option<Device>, String) {
    (None, "this build is the CPU-only one (no WebGPU backend compiled in)".into())
}

/// The backend chosen by `init` (null before).
#[wasm_bindgen(js_name = backendInfo)]
pub fn backend_info() -> Result<JsValue, JsError> {
    RUNTIME.with(|r| to_js(&r.borrow().info))
}

/// Loads a weight file under a name (e.g. "istar"); a bad file is refused with the reason and
/// leaves the models already loaded as they were.
#[wasm_bindgen(js_name = loadWeights)]
pub fn load_weights(name: String, bytes: &[u8]) -> Result<JsValue, JsError> {
    let t0 = now_ms();
    let fail = |e: weights::WeightsError| JsError::new(&format!("weights '{name}' did not load: {e}"));
    let cpu = weights::from_bytes(bytes, &Device::flex(), None).map_err(fail)?;
    let gpu_dev = RUNTIME.with(|r| r.borrow().gpu.clone());
    let gpu = match &gpu_dev {
        Some(d) => Some(weights::from_bytes(bytes, d, None).map_err(fail)?),
        None => None,
    };
    let mut backends = vec![Backend::Cpu];
    if gpu.is_some() {
        backends.insert(0, Backend::Webgpu);
    }
    let info = ModelInfo {
        name: name.clone(),
        method: method_name(cpu.cfg.method),
        parameters: cpu.param_counts().total,
        bytes: bytes.len(),
        load_ms: now_ms() - t0,
        backends,
    };
    RUNTIME.with(|r| r.borrow_mut().models.insert(name, Rc::new(Loaded { cpu, gpu, info: info.clone() })));
    to_js(&info)
}

/// The models loaded so far.
#[wasm_bindgen(js_name = loadedModels)]
pub fn loaded_models() -> Result<JsValue, JsError> {
    let infos: Vec<ModelInfo> = RUNTIME.with(|r| r.borrow().models.values().map(|m| m.info.clone()).collect());
    to_js(&infos)
}

#[derive(Serialize)]
struct VariantInfo {
    name: &'static str,
    family: &'static str,
    lid_open: Option<bool>,
    staged: bool,
}

/// The task variants of the suite.
#[wasm_bindgen]
pub fn variants() -> Result<JsValue, JsError> {
    let v: Vec<VariantInfo> = istar_core::sim::tasks::Variant::ALL
        .iter()
        .map(|v| VariantInfo { name: v.name(), family: v.family(), lid_open: v.lid_open(), staged: v.staged() })
        .collect();
    to_js(&v)
}

/// The variant that episode options (`task` and `lid`, or `variant`) start, as `new
/// Episode(options)` resolves them: for the page's measured figures per variant.
#[wasm_bindgen(js_name = variantOf)]
pub fn variant_of(options: JsValue) -> Result<String, JsError> {
    let o: episode::EpisodeOptions =
        serde_wasm_bindgen::from_value(options).map_err(|e| JsError::new(&format!("bad episode options: {e}")))?;
    episode::resolve_variant(&o).map(|v| v.name().to_string()).map_err(|e| JsError::new(&e))
}

/// The words the models know (for the prompt box's hints).
#[wasm_bindgen]
pub fn vocabulary() -> Vec<String> {
    let v = istar_core::data::vocab::Vocab::suite();
    (0..v.len() as u32).filter_map(|i| v.word(i).map(str::to_string)).collect()
}

pub use probe::probe;
