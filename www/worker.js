// The page's one Web Worker: it holds the wasm module, the loaded weights and every episode (the
// simulator and the policies), so that a policy query or a physics tick never holds the thread
// that draws. The page talks to it through runtime.js (`rt.call`, `rt.open`, RemoteEpisode);
// every message is `{ id, op, args }` and is answered `{ id, ok, value }` or `{ id, ok: false,
// error }` with the wasm's own message. Messages are handled in the order they arrive; a
// policy query on WebGPU awaits the GPU, and the other episodes' messages are handled meanwhile.
let wasm = null;
const episodes = new Map();
// A diagnostic (the page's `?slow_query_ms=`): every policy query holds this thread at least
// this long, computing, as a slow device would; the browser test checks that the page draws
// meanwhile.
const SLOW_QUERY_MS = Number(new URL(self.location.href).searchParams.get('slow_query_ms') ?? 0);
let nextId = 1;

/** The wasm functions the page may call by name (`rt.wasm.<name>(...)`), nothing else. */
const EXPORTS = ['init', 'hasWebgpuBackend', 'backendInfo', 'loadWeights', 'loadedModels', 'variants', 'variantOf', 'vocabulary', 'probe'];

function messageOf(e) {
  if (!e) return 'unknown error';
  if (typeof e === 'string') return e;
  return e.message || String(e);
}

function episode(id) {
  const ep = episodes.get(id);
  if (!ep) throw new Error(`episode ${id} is closed`);
  return ep;
}

/** What the page reads of an episode without asking again (RemoteEpisode keeps the last one). */
function stateOf(ep) {
  const done = ep.done();
  return { done, needsQuery: ep.needsQuery(), pendingTicks: ep.pendingTicks(), phase: ep.phase(), summary: done ? ep.summary() : null };
}

const OPS = {
  /** Loads the wasm build at `base` (a URL of its folder); the functions the page may call. */
  async load({ base }) {
    if (!wasm) {
      const mod = await import(new URL('istar_web.js', base).href);
      await mod.default({ module_or_path: new URL('istar_web_bg.wasm', base) });
      wasm = mod;
    }
    return { exports: EXPORTS };
  },
  async call({ fn, args }) {
    if (!wasm) throw new Error('the wasm module is not loaded');
    if (!EXPORTS.includes(fn)) throw new Error(`no wasm function '${fn}' is offered to the page`);
    return await wasm[fn](...args);
  },
  /** A new episode: its id, the scene to draw, the first frame, the prompt, its state. */
  open({ options }) {
    if (!wasm) throw new Error('the wasm module is not loaded');
    const ep = new wasm.Episode(options);
    const id = nextId++;
    episodes.set(id, ep);
    return { id, scene: ep.scene(), frame: ep.frame(), prompt: ep.prompt(), state: stateOf(ep) };
  },
  tick({ id, n }) {
    const ep = episode(id);
    const frame = ep.tick(n);
    return { frame, state: stateOf(ep) };
  },
  async query({ id }) {
    const ep = episode(id);
    const t0 = performance.now();
    const report = await ep.query();
    while (performance.now() - t0 < SLOW_QUERY_MS) { /* busy, as a slow device is */ }
    // Closed while the query ran (a reset): the report still comes back, the state is the last.
    return { report, state: episodes.has(id) ? stateOf(ep) : null };
  },
  close({ id }) {
    const ep = episodes.get(id);
    episodes.delete(id);
    ep?.free();
    return null;
  },
  /** Milliseconds of one warm policy query of `method` on `backend` (a first query warms it up). */
  async timeQuery({ method, backend }) {
    const make = () => new wasm.Episode({ variant: 'place-lid-closed', seed: 500000, method, backend, stop_on_success: false });
    let ep = make();
    try { await ep.query(); } finally { ep.free(); }
    ep = make();
    try {
      const t0 = performance.now();
      await ep.query();
      return performance.now() - t0;
    } finally { ep.free(); }
  },
};

self.onmessage = async (e) => {
  const { id, op, args } = e.data;
  try {
    const f = OPS[op];
    if (!f) throw new Error(`the worker has no operation '${op}'`);
    const value = await f(args ?? {});
    self.postMessage({ id, ok: true, value });
  } catch (err) {
    self.postMessage({ id, ok: false, error: messageOf(err) });
  }
};
