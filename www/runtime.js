// The one runtime a page shares between its views and widgets: a Web Worker (worker.js) that
// holds the wasm module, the weights and every episode, so that the model and the physics never
// run on the thread that draws; the backend it picks (WebGPU, or the CPU with the reason); and a
// method's shipped weights, fetched when a view first needs them (ensureModel), once per page.
// Every failure becomes a message; what did load keeps working.
const here = new URL('.', import.meta.url);
// In the npm package (scripts/package-widget.sh, which sets this to true) the one wasm build
// sits beside this file; on the page (www/) there are two, in pkg-cpu/ and pkg/.
const PACKAGED = false;

/** The shipped models, by method name (copied next to the page by scripts/build-web.sh). */
export const WEIGHTS = {
  istar: 'weights/istar-small.istar',
  goal: 'weights/goal-small.istar',
  subs: 'weights/subs-small.istar',
};

async function exists(rel) {
  try { return (await fetch(new URL(rel, here), { method: 'HEAD' })).ok; } catch { return false; }
}

/**
 * Which build to load: the small CPU-only `pkg-cpu/` (built by `ISTAR_WEB_FEATURES=cpu
 * scripts/build-web.sh`, which `scripts/demo.sh` builds first) unless WebGPU may be used (asked
 * for, or a usable adapter whose measurement did not already pick the CPU), which needs `pkg/`
 * (WebGPU + CPU); whichever of the two exists when the other does not. `?build=` overrides.
 * In the npm package, its one build, beside this file.
 */
async function pickBuild(prefer, adapter, before) {
  if (PACKAGED) return '.';
  const asked = new URLSearchParams(location.search).get('build');
  if (asked === 'pkg' || asked === 'pkg-cpu') return asked;
  const [cpu, full] = await Promise.all([exists('pkg-cpu/istar_web.js'), exists('pkg/istar_web.js')]);
  const gpuInBrowser = typeof navigator !== 'undefined' && !!navigator.gpu;
  const mayUseGpu = prefer === 'webgpu' ? gpuInBrowser : prefer === 'auto' && adapter?.usable && before?.backend !== 'cpu';
  if (mayUseGpu && full) return 'pkg';
  if (cpu) return 'pkg-cpu';
  return 'pkg';
}

let started = null;

/**
 * The page's side of the worker: `call(op, args)` posts one message and resolves with its
 * answer, or rejects with the worker's message. A worker that cannot start (its script or the
 * wasm fails to load) rejects every call waiting and every later one.
 */
function connect(worker) {
  const waiting = new Map();
  let next = 1;
  let broken = null;
  worker.onmessage = (e) => {
    const { id, ok, value, error } = e.data;
    const w = waiting.get(id);
    if (!w) return;
    waiting.delete(id);
    if (ok) w.resolve(value); else w.reject(new Error(error));
  };
  const breakAll = (message) => {
    broken = message;
    for (const w of waiting.values()) w.reject(new Error(message));
    waiting.clear();
  };
  worker.onerror = (e) => { e.preventDefault?.(); breakAll(`the simulator's worker stopped: ${e.message || 'its script did not load'}`); };
  worker.onmessageerror = () => breakAll("the simulator's worker sent a message the page cannot read");
  return (op, args) => {
    if (broken) return Promise.reject(new Error(broken));
    const id = next++;
    return new Promise((resolve, reject) => {
      waiting.set(id, { resolve, reject });
      worker.postMessage({ id, op, args });
    });
  };
}

/** The wasm module's functions that the worker offers (`exports`), each returning a Promise. */
function wasmOf(call, exports) {
  return Object.fromEntries(exports.map((name) => [name, (...args) => call('call', { fn: name, args })]));
}

/**
 * One episode in the worker, as the page sees it: what does not change (scene, prompt)
 * and the last frame and state the worker sent are read at once (`frame()`, `done()`,
 * `needsQuery()`, `pendingTicks()`, `phase()`, `summary()`); `tick(n)` and `query()` ask the
 * worker and resolve when it answered. `free()` closes it in the worker.
 */
export class RemoteEpisode {
  static async open(rt, options) { return new RemoteEpisode(rt, await rt.call('open', { options })); }

  constructor(rt, opened) {
    this.rt = rt;
    this.id = opened.id;
    this.sceneInfo = opened.scene;
    this.last = opened.frame;
    this.promptText = opened.prompt;
    this.state = opened.state;
    this.closed = false;
  }

  scene() { return this.sceneInfo; }
  frame() { return this.last; }
  prompt() { return this.promptText; }
  done() { return this.state.done; }
  needsQuery() { return this.state.needsQuery; }
  pendingTicks() { return this.state.pendingTicks; }
  phase() { return this.state.phase; }
  summary() { return this.state.summary; }

  /** Runs up to `n` control ticks; resolves to the frame after them. */
  async tick(n) {
    const { frame, state } = await this.rt.call('tick', { id: this.id, n });
    this.last = frame;
    this.state = state;
    return frame;
  }

  /** One policy query; resolves to its report. */
  async query() {
    const { report, state } = await this.rt.call('query', { id: this.id });
    if (state) this.state = state;
    return report;
  }

  free() {
    if (this.closed) return;
    this.closed = true;
    this.rt.call('close', { id: this.id }).catch(() => { /* the worker is gone: nothing to free */ });
  }
}

/**
 * Names of software renderers (an adapter's or WebGL's): WebGPU there is far slower than the
 * wasm CPU backend, and every pixel drawn costs CPU time.
 */
export const SOFTWARE = /swiftshader|llvmpipe|lavapipe|softpipe|basic render|software/i;
const CACHE_KEY = 'istar-backend';

/**
 * The browser's WebGPU adapter, asked for without starting the model on it: `{ usable, name,
 * reason }`, where a missing adapter, or one that reports itself as a fallback or names a
 * software renderer, is not usable.
 */
async function adapterCheck() {
  if (typeof navigator === 'undefined' || !navigator.gpu) return { usable: false, name: '', reason: 'this browser has no WebGPU: running on the CPU' };
  let adapter = null;
  try { adapter = await navigator.gpu.requestAdapter(); } catch { adapter = null; }
  if (!adapter) return { usable: false, name: '', reason: 'no WebGPU adapter is available: running on the CPU' };
  let info = adapter.info;
  if (!info && adapter.requestAdapterInfo) { try { info = await adapter.requestAdapterInfo(); } catch { info = null; } }
  const name = info ? [info.vendor, info.architecture, info.device, info.description].filter(Boolean).join(' ').trim() : '';
  if (adapter.isFallbackAdapter || info?.isFallbackAdapter || SOFTWARE.test(name)) {
    return { usable: false, name, reason: `the WebGPU adapter is a software renderer (${name || 'a fallback adapter'}): running on the CPU` };
  }
  return { usable: true, name, reason: '' };
}

const ms = (x) => `${Math.round(x).toLocaleString('en-US')} ms`;

function cached(key) {
  try {
    const c = JSON.parse(localStorage.getItem(CACHE_KEY) ?? 'null');
    return c && c.key === key ? c : null;
  } catch { return null; }
}

/** Forgets the measured backend and reloads the page, which measures again. */
export function remeasureBackend() {
  try { localStorage.removeItem(CACHE_KEY); } catch { /* storage off: nothing was kept */ }
  location.reload();
}

/**
 * Loads the runtime once per page. `prefer` is "auto" (the default: a software or missing
 * WebGPU adapter means the CPU; otherwise one warm query is timed on WebGPU and on the CPU and
 * the faster is used, a choice this browser remembers), "webgpu" (WebGPU whatever it costs,
 * falling back to the CPU only where it cannot start) or "cpu".
 * Resolves to { wasm, call, open, backend, models, errors, ... }: `wasm` holds the module's
 * functions (each a Promise, run in the worker), `open(options)` starts an episode there (a
 * RemoteEpisode), `models` holds the methods loaded so far
 * (ensureModel loads one; the measurement loads the first that is there), `errors` what failed,
 * e.g. a weight file that is missing or corrupted; `backend.measured` holds the two timings
 * when they decided. `slowQueryMs` (a diagnostic, the page's `?slow_query_ms=`) makes every
 * policy query hold the worker at least that long, as on a slow device.
 */
export function loadRuntime({ prefer = 'auto', weights = WEIGHTS, slowQueryMs = 0 } = {}) {
  if (started) return started;
  started = (async () => {
    const t0 = performance.now();
    // The adapter is looked at before any wasm loads: where WebGPU will not be used, the small
    // CPU-only build is enough.
    const adapter = prefer === 'auto' ? await adapterCheck() : null;
    const key = adapter ? `${adapter.name} | ${navigator.userAgent}` : '';
    const before = adapter?.usable ? cached(key) : null;
    const build = await pickBuild(prefer, adapter, before);
    const workerUrl = new URL('worker.js', here);
    if (slowQueryMs > 0) workerUrl.searchParams.set('slow_query_ms', String(slowQueryMs));
    const worker = new Worker(workerUrl, { type: 'module' });
    const call = connect(worker);
    const { exports } = await call('load', { base: new URL(`${build}/`, here).href });
    const wasm = wasmOf(call, exports);
    const wasmMs = performance.now() - t0;
    let backend;
    let measure = null;
    if (prefer === 'auto') {
      if (!adapter.usable || !(await wasm.hasWebgpuBackend()) || before?.backend === 'cpu') {
        // WebGPU unusable here, not in this build, or measured slower before: the CPU.
        const reason = !adapter.usable ? adapter.reason
          : before ? `${before.sentence} (measured before in this browser)`
            : build === '.' ? 'this package is the CPU-only build: running on the CPU'
              : 'the WebGPU build (pkg/) is not there yet: running on the CPU';
        backend = { ...(await wasm.init('cpu')), reason };
        if (before) Object.assign(backend, { measured: before, cached: true });
      } else if (before) {
        backend = { ...(await wasm.init('webgpu')), measured: before, cached: true };
        backend.reason = `${before.sentence} (measured before in this browser)`;
      } else {
        backend = await wasm.init('webgpu');
        if (backend.backend === 'webgpu') measure = key;
      }
    } else {
      // "webgpu" on a CPU-only build says so itself ("this build is the CPU-only one").
      backend = await wasm.init(prefer);
    }
    const rt = { wasm, call, worker, backend, models: {}, errors: [], wasmMs, build, weights, failed: new Set(), loading: {} };
    rt.open = (options) => RemoteEpisode.open(rt, options);
    // Which weight files are there is asked without their bytes: a missing file is reported
    // now and its method not offered; the bytes come when a view first needs the method.
    await Promise.all(Object.entries(weights).map(async ([name, path]) => {
      let res = null;
      try { res = await fetch(new URL(path, here), { method: 'HEAD' }); } catch (e) { res = { ok: false, status: 0, statusText: messageOf(e) }; }
      if (!res.ok) fail(rt, name, `weights '${name}' did not load: ${path} answered ${res.status} ${res.statusText}`.trim());
    }));
    const errors = rt.errors;
    if (measure) {
      // One warm query on each backend, of the first model that loads; the faster is used.
      let method = null;
      for (const m of ['istar', 'goal', 'subs']) {
        if (!(m in weights) || rt.failed.has(m)) continue;
        try { await ensureModel(rt, m); method = m; break; } catch { /* reported; the next one */ }
      }
      if (method) {
        try {
          const cpu = await call('timeQuery', { method, backend: 'cpu' });
          const gpu = await call('timeQuery', { method, backend: 'webgpu' });
          const pick = gpu < cpu ? 'webgpu' : 'cpu';
          const sentence = `CPU ${ms(cpu)}, WebGPU ${ms(gpu)}: using ${pick === 'cpu' ? 'the CPU' : 'WebGPU'}`;
          const measured = { key: measure, backend: pick, cpu_ms: cpu, webgpu_ms: gpu, sentence };
          try { localStorage.setItem(CACHE_KEY, JSON.stringify(measured)); } catch { /* storage off: measured again next time */ }
          backend = { ...backend, backend: pick, reason: sentence, measured };
        } catch (e) {
          errors.push({ what: 'backend', message: `timing the backends failed (${messageOf(e)}); staying on WebGPU` });
        }
      }
    }
    rt.backend = backend;
    return rt;
  })();
  return started;
}

/** Records that a method's weights cannot be used, with the message the page shows. */
function fail(rt, name, message) {
  rt.failed.add(name);
  if (!rt.errors.some((e) => e.what === `weights:${name}`)) rt.errors.push({ what: `weights:${name}`, message });
  return new Error(message);
}

/**
 * Resolves once method `name`'s weights are loaded into the runtime (fetched the first time a
 * view needs them, once per page however many views ask at once); rejects with the message
 * where the file is missing or is not a weight file. The scripted expert and names without a
 * shipped file need nothing (the episode itself refuses an unknown method).
 */
export function ensureModel(rt, name) {
  if (rt.models[name] || !(name in rt.weights)) return Promise.resolve(rt.models[name] ?? null);
  if (rt.failed.has(name)) return Promise.reject(new Error(rt.errors.find((e) => e.what === `weights:${name}`)?.message ?? `weights '${name}' did not load`));
  if (!rt.loading[name]) {
    const path = rt.weights[name];
    rt.loading[name] = (async () => {
      let bytes;
      try {
        const res = await fetch(new URL(path, here));
        if (!res.ok) throw new Error(`${path} answered ${res.status} ${res.statusText}`.trim());
        bytes = new Uint8Array(await res.arrayBuffer());
        rt.models[name] = await rt.wasm.loadWeights(name, bytes);
        return rt.models[name];
      } catch (e) {
        throw fail(rt, name, `weights '${name}' did not load: ${messageOf(e)}`);
      } finally {
        delete rt.loading[name];
      }
    })();
  }
  return rt.loading[name];
}

/** Whether a view of this method can start now (its weights loaded, or none needed). */
export function modelReady(rt, name) { return !!rt.models[name] || !(name in rt.weights); }

/** Methods the page offers: those whose weight file is there and did not fail to load, then the scripted expert. */
export function methodsOf(rt) {
  const order = ['istar', 'goal', 'subs'];
  return [...order.filter((m) => m in rt.weights && !rt.failed.has(m)), 'expert'];
}

export const METHOD_LABELS = {
  istar: 'iSTAR',
  goal: 'goal only',
  subs: 'goal + subtasks',
  expert: 'scripted expert',
};

/** Turns a thrown wasm error (JsError) into a message. */
export function messageOf(e) {
  if (!e) return 'unknown error';
  if (typeof e === 'string') return e;
  return e.message || String(e);
}

/** A seed as typed (a box, an attribute): a whole number of 0 or more, or null. */
export function seedOf(raw) {
  const t = String(raw).trim();
  return /^\d+$/.test(t) && Number.isSafeInteger(Number(t)) ? Number(t) : null;
}
