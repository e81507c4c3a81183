//! One view's episode: a seeded scene, a policy, and the 125 Hz execution of its chunks.
//! The episode itself is `istar_core::sim::episode::Runner`, the loop every native episode
//! runs (query, interpolate, execute, stop on success or at the horizon, settle, score); this
//! file keeps only what the page adds: the policy's answer awaited between ticks (a WebGPU
//! read-back is asynchronous), the timeline and latencies it draws, and the summary card.
use std::cell::RefCell;
use std::rc::Rc;

use istar_core::agent::{Insight, ModelPolicy};
use istar_core::robot::observation::Observation;
use istar_core::sim::episode::{Ended, EpisodeConfig, ExpertPolicy, Phase, PolicyError, Runner};
use istar_core::sim::tasks::{TaskSpec, Variant};
use rapier3d::prelude::ColliderHandle;
use serde::{Deserialize, Serialize};
use wasm_bindgen::prelude::*;

use crate::policy::Brain;
use crate::scene::{drawn_colliders, frame, scene_info, Frame};
use crate::{now_ms, to_js, Backend, RUNTIME};

/// What `new Episode(options)` takes.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeOptions {
    /// A variant name ("place-lid-closed"); or `task` + `lid` below.
    pub variant: Option<String>,
    /// A task family: "place", "stack-place", "place-and-close", "open-lid", "close-lid",
    /// "stack", "pour-cup-to-cup", "pour-cup-to-container".
    pub task: Option<String>,
    /// "open" or "closed": the initial lid state.
    pub lid: Option<String>,
    pub seed: Option<u64>,
    /// "istar", "goal", "subs" (a loaded model of that name) or "expert".
    pub method: Option<String>,
    /// Free-text goal prompt instead of the task's.
    pub prompt: Option<String>,
    pub max_chunks: Option<usize>,
    pub stop_on_success: Option<bool>,
    /// Run this episode's model on this backend instead of the one `init` chose.
    pub backend: Option<Backend>,
}

/// The variant for a task family and lid state.
pub fn resolve_variant(o: &EpisodeOptions) -> Result<Variant, String> {
    let lid_open = match o.lid.as_deref() {
        None | Some("") => None,
        Some("open") => Some(true),
        Some("closed") => Some(false),
        Some(other) => return Err(format!("unknown lid state '{other}': expected \"open\" or \"closed\"")),
    };
    let v = match (o.variant.as_deref(), o.task.as_deref()) {
        (Some(v), _) => v.parse::<Variant>().map_err(|e| e.to_string())?,
        (None, Some(t)) => {
            let closed = lid_open == Some(false) || lid_open.is_none();
            let name = match t {
                "place" => {
                    if closed {
                        "place-lid-closed"
                    } else {
                        "place-lid-open"
                    }
                }
                "stack-place" | "stack-and-place" => {
                    if closed {
                        "stack-place-lid-closed"
                    } else {
                        "stack-place-lid-open"
                    }
                }
                "lid" => {
                    if closed {
                        "open-lid"
                    } else {
                        "close-lid"
                    }
                }
                other => other,
            };
            name.parse::<Variant>().map_err(|_| {
                format!(
                    "unknown task '{t}': expected place, stack-place, lid or a variant name ({})",
                    Variant::ALL.iter().map(|v| v.name()).collect::<Vec<_>>().join(", ")
                )
            })?
        }
        (None, None) => Variant::PlaceLidClosed,
    };
    if let (Some(want), Some(fixed)) = (lid_open, v.lid_open()) {
        if want != fixed {
            return Err(format!(
                "variant {v} starts with the lid {}, not {}",
                if fixed { "open" } else { "closed" },
                if want { "open" } else { "closed" }
            ));
        }
    }
    Ok(v)
}

#[derive(Clone, Debug, Serialize)]
pub struct TimelineEntry {
    pub query: usize,
    pub tick: u64,
    /// The subtask: read back from the model's subprompt, or the expert's current plan step.
    pub text: Option<String>,
    pub similarity: Option<f32>,
}

#[derive(Clone, Debug, Serialize)]
pub struct QueryReport {
    pub query: usize,
    pub tick: u64,
    pub latency_ms: f64,
    pub insight: Option<Insight>,
    /// The expert's current subtask (expert only).
    pub label: Option<String>,
    /// True when there was nothing to query: the episode is ending.
    pub ended: bool,
    /// The chunk's actions `[dx, dy, dz, rx, ry, rz, gripper]` at 25 Hz.
    pub actions: Vec<[f32; 7]>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub variant: String,
    pub seed: u64,
    pub method: String,
    pub backend: Option<Backend>,
    pub prompt: String,
    pub success: bool,
    pub staged: bool,
    pub stages: [u32; 4],
    pub score: u32,
    pub chunks: usize,
    pub ticks: u64,
    pub ik_failures: u32,
    pub redundant_opens: u32,
    pub lid_opened: bool,
    pub timeline: Vec<TimelineEntry>,
    pub mean_latency_ms: Option<f64>,
    /// The subtasks that follow from the initial state (what a policy should infer).
    pub plan: Vec<String>,
    /// Why the episode ended: "horizon", "done", "success" or "policy_error".
    pub ended: Ended,
    /// The policy's error, when one ended the episode.
    pub error: Option<String>,
}

struct Inner {
    run: Runner,
    colliders: Vec<ColliderHandle>,
    /// `None` while a query of it is running.
    brain: Option<Brain>,
    method: String,
    backend: Option<Backend>,
    prompt: String,
    timeline: Vec<TimelineEntry>,
    latencies: Vec<f64>,
    summary: Option<Summary>,
}

/// One episode of one view.
#[wasm_bindgen]
pub struct Episode {
    inner: Rc<RefCell<Inner>>,
}

fn js_err(msg: impl std::fmt::Display) -> JsError {
    JsError::new(&msg.to_string())
}

impl Inner {
    fn new(o: EpisodeOptions) -> Result<Inner, String> {
        let variant = resolve_variant(&o)?;
        let seed = o.seed.unwrap_or(0);
        let method = o.method.clone().unwrap_or_else(|| "istar".into());
        let spec = TaskSpec::new(variant, seed);
        let is_model = method != "expert";
        let (brain, backend) = if !is_model {
            (Brain::Now(Box::new(ExpertPolicy::new())), None)
        } else {
            let loaded = loaded_model(&method)?;
            let want = o.backend.unwrap_or(if loaded.gpu.is_some() { Backend::Webgpu } else { Backend::Cpu });
            match (want, &loaded.gpu) {
                #[cfg(feature = "webgpu")]
                (Backend::Webgpu, Some(g)) => {
                    (Brain::Gpu(Box::new(crate::policy::GpuPolicy::new(g.clone(), loaded.cpu.clone()))), Some(Backend::Webgpu))
                }
                (Backend::Webgpu, _) if cfg!(feature = "webgpu") && loaded.gpu.is_none() => {
                    return Err("WebGPU is not in use on this page: run on the CPU".into())
                }
                _ => (Brain::Now(Box::new(ModelPolicy::new(loaded.cpu.clone()))), Some(Backend::Cpu)),
            }
        };
        let defaults = EpisodeConfig::default();
        let cfg = EpisodeConfig {
            max_chunks: o.max_chunks.unwrap_or(defaults.max_chunks),
            // A learned policy has no stop signal of its own: stop when the goal holds.
            stop_on_success: o.stop_on_success.unwrap_or(is_model),
            // The page executes whole chunks.
            ..defaults
        };
        let run = Runner::new(&spec, &cfg).map_err(|e| e.to_string())?;
        let mut brain = brain;
        let text = o.prompt.as_deref().map(str::trim).filter(|t| !t.is_empty());
        if let (Some(t), false) = (text, is_model) {
            // The expert plans from the task; a typed prompt is still checked word by word.
            istar_core::data::vocab::Vocab::suite().parse(t, &Observation::of(run.world())).map_err(|e| e.to_string())?;
        }
        let prompt = text.map(str::to_string).unwrap_or_else(|| run.task().prompt.text(run.world()));
        // A prompt the policy cannot read is refused before the episode exists.
        brain.begin(&run, &prompt)?;
        let colliders = drawn_colliders(run.world());
        let mut me = Inner {
            run,
            colliders,
            brain: Some(brain),
            method,
            backend,
            prompt,
            timeline: Vec::new(),
            latencies: Vec::new(),
            summary: None,
        };
        me.update_summary();
        Ok(me)
    }

    /// The summary card, once the episode is done.
    fn update_summary(&mut self) {
        if self.summary.is_some() || self.run.phase() != Phase::Done {
            return;
        }
        let (run, score) = (&self.run, self.run.score());
        let mean = (!self.latencies.is_empty()).then(|| self.latencies.iter().sum::<f64>() / self.latencies.len() as f64);
        self.summary = Some(Summary {
            variant: run.task().spec.variant.name().into(),
            seed: run.task().spec.seed,
            method: self.method.clone(),
            backend: self.backend,
            prompt: self.prompt.clone(),
            success: run.success(),
            staged: run.task().spec.variant.staged(),
            stages: score.stages,
            score: score.total(),
            chunks: run.queries().len(),
            ticks: run.world().tick(),
            ik_failures: run.world().arm().ik_failures,
            redundant_opens: run.monitor().redundant_opens,
            lid_opened: run.monitor().lid_opened,
            timeline: self.timeline.clone(),
            mean_latency_ms: mean,
            plan: run.plan().to_vec(),
            ended: run.ended(),
            error: run.error().map(str::to_string),
        });
    }

    fn tick(&mut self, n: u32) {
        self.run.ticks(n as usize);
        self.update_summary();
    }

    /// Hands the policy's answer to the runner and reports the query.
    fn apply(
        &mut self,
        answer: Result<Option<crate::policy::Answer>, String>,
        latency_ms: f64,
        obs_tick: u64,
    ) -> Result<QueryReport, String> {
        let query = self.run.queries().len();
        let ended = |me: &mut Inner| {
            me.update_summary();
            QueryReport { query, tick: obs_tick, latency_ms, insight: None, label: None, ended: true, actions: Vec::new() }
        };
        let a = match answer {
            Ok(Some(a)) => a,
            Ok(None) => {
                self.run.answer(Ok(None));
                return Ok(ended(self));
            }
            Err(e) => {
                // The episode ends and says why; the page shows the error.
                self.run.answer(Err(PolicyError(e.clone())));
                self.update_summary();
                return Err(e);
            }
        };
        let world = self.run.world();
        let label = a.decision.labels.as_ref().and_then(|l| l.first()).map(|l| l.subtask.prompt.text(world));
        let text = a.insight.as_ref().and_then(|i| i.subprompt.clone()).or_else(|| label.clone());
        let similarity = a.insight.as_ref().filter(|i| i.subprompt.is_some()).map(|i| i.similarity);
        self.timeline.push(TimelineEntry { query, tick: obs_tick, text, similarity });
        self.latencies.push(latency_ms);
        let actions = a.decision.chunk.actions().iter().map(|x| x.to_array()).collect();
        self.run.answer(Ok(Some(a.decision)));
        Ok(QueryReport { query, tick: obs_tick, latency_ms, insight: a.insight, label, ended: false, actions })
    }
}

fn loaded_model(method: &str) -> Result<Rc<crate::Loaded>, String> {
    RUNTIME.with(|r| r.borrow().models.get(method).cloned()).ok_or_else(|| {
        let known: Vec<String> = RUNTIME.with(|r| r.borrow().models.keys().cloned().collect());
        format!(
            "no model '{method}' is loaded (loaded: {}; \"expert\" needs none)",
            if known.is_empty() { "none".to_string() } else { known.join(", ") }
        )
    })
}

/// One query on a shared episode: the model's future does not hold the borrow.
async fn query(inner: Rc<RefCell<Inner>>) -> Result<QueryReport, String> {
    let (mut brain, obs) = {
        let mut me = inner.borrow_mut();
        if me.run.phase() != Phase::Acting {
            return Err("the episode has ended: reset to start another".into());
        }
        if me.run.pending_ticks() > 0 {
            return Err("the current chunk is still running: tick until it is done".into());
        }
        if me.run.awaiting() || me.brain.is_none() {
            return Err("a policy query is already running".into());
        }
        let Some(obs) = me.run.next_query() else {
            // The horizon is spent: the episode settles.
            let (query, tick) = (me.run.queries().len(), me.run.world().tick());
            me.update_summary();
            return Ok(QueryReport { query, tick, latency_ms: 0.0, insight: None, label: None, ended: true, actions: Vec::new() });
        };
        let Some(brain) = me.brain.take() else { return Err("a policy query is already running".into()) };
        (brain, obs)
    };
    let t0 = now_ms();
    let result = match &mut brain {
        #[cfg(feature = "webgpu")]
        Brain::Gpu(p) => p.next(&obs).await.map(|(decision, insight)| Some(crate::policy::Answer { decision, insight: Some(insight) })),
        _ => {
            let me = inner.borrow();
            brain.next_sync(&obs, me.run.scene())
        }
    };
    let latency = now_ms() - t0;
    let mut me = inner.borrow_mut();
    me.brain = Some(brain);
    me.apply(result, latency, obs.tick)
}

#[wasm_bindgen]
impl Episode {
    /// Resets a seeded scene: `{variant | task + lid, seed, method, prompt?, max_chunks?}`.
    #[wasm_bindgen(constructor)]
    pub fn new(options: JsValue) -> Result<Episode, JsError> {
        let o: EpisodeOptions = if options.is_undefined() || options.is_null() {
            EpisodeOptions::default()
        } else {
            serde_wasm_bindgen::from_value(options).map_err(|e| js_err(format!("bad episode options: {e}")))?
        };
        let inner = Inner::new(o).map_err(js_err)?;
        Ok(Episode { inner: Rc::new(RefCell::new(inner)) })
    }

    /// The parts to draw (shapes, colours, names), fixed for the episode.
    pub fn scene(&self) -> Result<JsValue, JsError> {
        let me = self.inner.borrow();
        to_js(&scene_info(me.run.world(), &me.colliders))
    }

    /// The current frame (poses of every part, arm, gripper, lid).
    pub fn frame(&self) -> Result<JsValue, JsError> {
        let me = self.inner.borrow();
        to_js(&frame(me.run.world(), &me.colliders))
    }

    /// The goal prompt in use.
    pub fn prompt(&self) -> String {
        self.inner.borrow().prompt.clone()
    }

    /// The subtasks that follow from the initial state.
    pub fn plan(&self) -> Vec<String> {
        self.inner.borrow().run.plan().to_vec()
    }

    /// "acting", "settling" or "done".
    pub fn phase(&self) -> String {
        format!("{:?}", self.inner.borrow().run.phase()).to_lowercase()
    }

    /// Whether the page should call `query()` before ticking on.
    #[wasm_bindgen(js_name = needsQuery)]
    pub fn needs_query(&self) -> bool {
        let me = self.inner.borrow();
        me.run.query_due() && me.brain.is_some()
    }

    /// Control ticks left in the current chunk.
    #[wasm_bindgen(js_name = pendingTicks)]
    pub fn pending_ticks(&self) -> usize {
        self.inner.borrow().run.pending_ticks()
    }

    pub fn done(&self) -> bool {
        self.inner.borrow().run.phase() == Phase::Done
    }

    /// One policy query (a Promise of the query report).
    pub fn query(&self) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let r = query(inner).await.map_err(|e| JsValue::from(js_err(e)))?;
            to_js(&r).map_err(JsValue::from)
        })
    }

    /// Runs up to `n` control ticks (125 Hz) and returns the frame after them.
    pub fn tick(&self, n: u32) -> Result<JsValue, JsError> {
        let mut me = self.inner.borrow_mut();
        me.tick(n);
        to_js(&frame(me.run.world(), &me.colliders))
    }

    /// One query and its whole chunk: `{report, frame}`.
    pub fn step(&self) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let report = query(inner.clone()).await.map_err(|e| JsValue::from(js_err(e)))?;
            let mut me = inner.borrow_mut();
            let n = me.run.pending_ticks() as u32;
            me.tick(n);
            let f: Frame = frame(me.run.world(), &me.colliders);
            #[derive(Serialize)]
            struct Step {
                report: QueryReport,
                frame: Frame,
            }
            to_js(&Step { report, frame: f }).map_err(JsValue::from)
        })
    }

    /// Runs to the end; a Promise of the summary (the staged score card).
    pub fn run(&self) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            loop {
                let phase = inner.borrow().run.phase();
                match phase {
                    Phase::Done => break,
                    Phase::Acting if inner.borrow().run.query_due() => {
                        query(inner.clone()).await.map_err(|e| JsValue::from(js_err(e)))?;
                    }
                    _ => {
                        let ran = inner.borrow_mut().run.ticks(usize::MAX);
                        inner.borrow_mut().update_summary();
                        if ran == 0 && !inner.borrow().run.query_due() && inner.borrow().run.phase() != Phase::Done {
                            return Err(JsValue::from(js_err("a policy query of this episode is already running")));
                        }
                    }
                }
            }
            let me = inner.borrow();
            to_js(&me.summary).map_err(JsValue::from)
        })
    }

    /// The summary once done (null before).
    pub fn summary(&self) -> Result<JsValue, JsError> {
        to_js(&self.inner.borrow().summary)
    }

    /// The subtask timeline so far.
    pub fn timeline(&self) -> Result<JsValue, JsError> {
        to_js(&self.inner.borrow().timeline)
    }
}
