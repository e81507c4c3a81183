// The one wasm runtime a page shares between its views and widgets: loads the wasm module,
// picks the backend (WebGPU, or the CPU with the reason) and fetches the shipped weights.
// Every failure becomes a message; what did load keeps working.
const here = new URL('.', import.meta.url);

/** The shipped models, by method name (copied next to the page by scripts/build-web.sh). */
export const WEIGHTS = {
  istar: 'weights/istar-small.istar',
  goal: 'weights/goal-small.istar',
  subs: 'weights/subs-small.istar',
};

/**
 * Which build to load: `pkg/` (WebGPU + CPU fallback) where the browser has WebGPU, else the
 * small CPU-only `pkg-cpu/` when it was built (`ISTAR_WEB_FEATURES=cpu`); `?build=` overrides.
 */
async function pickBuild(prefer) {
  const asked = new URLSearchParams(location.search).get('build');
  if (asked === 'pkg' || asked === 'pkg-cpu') return asked;
  if (prefer !== 'cpu' && typeof navigator !== 'undefined' && navigator.gpu) return 'pkg';
  try {
    const r = await fetch(new URL('pkg-cpu/istar_web.js', here), { method: 'HEAD' });
    if (r.ok) return 'pkg-cpu';
  } catch { /* no CPU-only build: the full one has the CPU backend too */ }
  return 'pkg';
}

let started = null;

/**
 * Loads the runtime once per page. `prefer` is "webgpu" (falls back to the CPU) or "cpu".
 * Resolves to { wasm, backend, models, errors } where errors lists what failed, e.g. a
 * weight file that is missing or corrupted.
 */
export function loadRuntime({ prefer = 'webgpu', weights = WEIGHTS } = {}) {
  if (started) return started;
  started = (async () => {
    const t0 = performance.now();
    const build = await pickBuild(prefer);
    const wasm = await import(new URL(`${build}/istar_web.js`, here).href);
    await wasm.default({ module_or_path: new URL(`${build}/istar_web_bg.wasm`, here) });
    const wasmMs = performance.now() - t0;
    const backend = await wasm.init(prefer);
    const errors = [];
    const models = {};
    await Promise.all(Object.entries(weights).map(async ([name, path]) => {
      try {
        const res = await fetch(new URL(path, here));
        if (!res.ok) throw new Error(`weights '${name}' did not load: ${path} answered ${res.status} ${res.statusText}`);
        const bytes = new Uint8Array(await res.arrayBuffer());
        models[name] = wasm.loadWeights(name, bytes);
      } catch (e) {
        errors.push({ what: `weights:${name}`, message: e.message || String(e) });
      }
    }));
    return { wasm, backend, models, errors, wasmMs, build };
  })();
  return started;
}

/** Methods the page offers: the loaded models, then the scripted expert. */
export function methodsOf(rt) {
  const order = ['istar', 'goal', 'subs'];
  return [...order.filter((m) => rt.models[m]), 'expert'];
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
