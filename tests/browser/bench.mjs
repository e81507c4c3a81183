// Benchmark of the browser demo (a command that prints figures; not a test):
//   node tests/browser/bench.mjs [--queries 12] [--seconds 8] [--json] [--out docs/results/web.json]
//     [--fresh-clone out/time-to-page.json]
// In headless Chromium (SwiftShader's WebGPU on a machine without a GPU: a software GPU),
// per backend (WebGPU, CPU): the policy latency of iSTAR per query (the first, which compiles
// the shaders, apart), the physics time of one 1 s chunk (125 control ticks), then the page's
// drawing frame rate while an episode plays, the size of the wasm in www/pkg (raw, gzip), and
// the bytes a visitor's first load takes before the first episode can start, by file;
// --fresh-clone adds the time from a fresh clone to a playable page that
// scripts/time-to-page.sh measured.
// Build first: bash scripts/build-web.sh (ISTAR_WEB_FEATURES=cpu ISTAR_WEB_PROFILE=release for the
// CPU-only build that scripts/demo.sh serves, which the first load counts).
import fs from 'node:fs';
import path from 'node:path';
import zlib from 'node:zlib';
import { spawn } from 'node:child_process';
import { ROOT, serve, launch, open, waitReady } from './harness.mjs';

const arg = (name, dflt) => {
  const i = process.argv.indexOf(`--${name}`);
  return i >= 0 ? process.argv[i + 1] : dflt;
};
const QUERIES = Number(arg('queries', 12));
const SECONDS = Number(arg('seconds', 8));
const JSON_OUT = process.argv.includes('--json');
const METHOD = arg('method', 'istar');
// --weights FILE: time this weight file as the model (e.g. an untrained one of the same
// architecture, out/browser/parity/init-istar.istar, written by the browser test) instead of
// the shipped www/weights/<method>-small.istar. Latency depends on the architecture only.
const WEIGHTS = arg('weights', null);

const median = (xs) => { const s = [...xs].sort((a, b) => a - b); return s.length ? s[Math.floor(s.length / 2)] : null; };
const mean = (xs) => (xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : null);

const server = await serve({ extra: WEIGHTS ? path.dirname(path.resolve(WEIGHTS)) : undefined });

/**
 * The server a visitor's page comes from (istar-serve, which `scripts/demo.sh` runs; it answers
 * the gzip and brotli copies that scripts/build-web.sh writes) on a free port, where its release
 * binary is built (ISTAR_SERVE_BIN, else $CARGO_TARGET_DIR/release/istar-serve); else null.
 */
async function visitorServer() {
  const bin = process.env.ISTAR_SERVE_BIN ?? path.join(process.env.CARGO_TARGET_DIR ?? path.join(ROOT, 'target'), 'release/istar-serve');
  if (!fs.existsSync(bin)) return null;
  const child = spawn(bin, ['--addr', '127.0.0.1:0', '--root', path.join(ROOT, 'www')], { stdio: ['ignore', 'pipe', 'inherit'] });
  const url = await new Promise((resolve, reject) => {
    let out = '';
    child.stdout.on('data', (d) => { out += d; const m = /at (http:\/\/127\.0\.0\.1:\d+)\//.exec(out); if (m) resolve(m[1]); });
    child.on('exit', (code) => reject(new Error(`${bin} exited (${code}) before it served`)));
  });
  return { url, bin, close: () => child.kill() };
}
const b = await launch({ webgpu: true });
const report = { browser: 'headless Chromium, WebGPU adapter: SwiftShader (software)', method: METHOD, backends: {}, page: {}, wasm: {}, first_load: {} };
try {
  // The first load as a visitor gets it: the page's defaults (iSTAR beside goal only, the
  // backend by the page's own choice), every response finished before the first episode can
  // start (asked for before the page's first view started); then what follows until the second
  // view starts.
  {
    const visitor = await visitorServer();
    const fresh = await b.ctx.newPage();
    // Every request with the wall-clock time it was asked for; the page says when its first
    // episode could first start (state.firstViewAt), and what was asked for before is counted.
    const finished = [];
    const asked = new Map();
    fresh.on('request', (req) => asked.set(req, Date.now()));
    fresh.on('requestfinished', (req) => finished.push({ req, at: asked.get(req) ?? Date.now() }));
    const t0 = Date.now();
    await fresh.goto(`${(visitor ?? server).url}/index.html`);
    await waitReady(fresh, { firstView: true });
    const readyAt = await fresh.evaluate(() => window.istar.firstViewAt);
    const rtInfo = await fresh.evaluate(() => ({ backend: window.istar.rt.backend, build: window.istar.rt.build, models: Object.keys(window.istar.rt.models) }));
    await fresh.evaluate(() => window.istar.idle());
    const allAt = Date.now();
    const sized = await Promise.all(finished.map(async ({ req, at }) => {
      const sizes = await req.sizes().catch(() => null);
      return { path: new URL(req.url()).pathname, wire_bytes: sizes ? sizes.responseBodySize + sizes.responseHeadersSize : null, body_bytes: sizes?.responseBodySize ?? null, at };
    }));
    await fresh.close();
    visitor?.close();
    const strip = ({ at, ...f }) => f;
    const files = sized.filter((f) => f.at <= readyAt).map(strip).sort((x, y) => (y.wire_bytes ?? 0) - (x.wire_bytes ?? 0));
    const after = sized.filter((f) => f.at > readyAt).map(strip).sort((x, y) => (y.wire_bytes ?? 0) - (x.wire_bytes ?? 0));
    report.first_load = {
      url: '/index.html (the page\'s defaults)', ready_ms: Math.round(readyAt - t0), build: rtInfo.build, backend: rtInfo.backend.backend, reason: rtInfo.backend.reason,
      requests: files.length, wire_bytes: files.reduce((n, f) => n + (f.wire_bytes ?? 0), 0), models_loaded: rtInfo.models, files,
      all_views_ms: allAt - t0, after_ready: { requests: after.length, wire_bytes: after.reduce((n, f) => n + (f.wire_bytes ?? 0), 0), files: after },
      server: visitor ? `istar-serve (${path.relative(ROOT, visitor.bin).startsWith('..') ? visitor.bin : path.relative(ROOT, visitor.bin)}): the page as scripts/demo.sh serves it, gzip/brotli copies where build-web.sh wrote them`
        : 'this bench\'s own server (no compression): istar-serve\'s release binary is not built',
    };
  }
  // The latencies on both backends: WebGPU asked for (the page's own choice passes over
  // SwiftShader's software renderer).
  const { page } = await open(b.ctx, `${server.url}/index.html?method=expert&compare=&backend=webgpu`);
  await waitReady(page);
  const rt = await page.evaluate(() => ({ backend: window.istar.rt.backend, models: Object.keys(window.istar.rt.models), wasmMs: window.istar.rt.wasmMs }));
  report.page.backend = rt.backend;
  report.page.wasm_init_ms = rt.wasmMs;
  if (WEIGHTS) {
    const info = await page.evaluate(async ({ file, name }) => {
      const bytes = new Uint8Array(await (await fetch(`/__test/${file}`)).arrayBuffer());
      const info = await window.istar.rt.wasm.loadWeights(name, bytes);
      window.istar.rt.models[name] = info;
      return info;
    }, { file: path.basename(WEIGHTS), name: METHOD });
    report.weights = { file: WEIGHTS, method: info.method, parameters: info.parameters };
    rt.models.push(METHOD);
  }
  if (!rt.models.includes(METHOD)) {
    // The page loads a method's weights when a view first needs it; this one is timed.
    const loaded = await page.evaluate((m) => window.istar.ensureModel(m).then(() => null, (e) => e.message), METHOD);
    if (loaded !== null) throw new Error(`no '${METHOD}' weights in www/weights: ${loaded}`);
    rt.models.push(METHOD);
  }
  for (const backend of rt.backend.backend === 'webgpu' ? ['webgpu', 'cpu'] : ['cpu']) {
    const r = await page.evaluate(async ({ backend, n, method }) => {
      const ep = await window.istar.rt.open({ task: 'place', lid: 'closed', seed: 0, method, backend, stop_on_success: false });
      const lat = [], wall = [], physics = [];
      for (let i = 0; i < n && !ep.done(); i++) {
        const t0 = performance.now();
        const rep = await ep.query();
        wall.push(performance.now() - t0);
        if (rep.ended) break;
        lat.push(rep.latency_ms);
        const t1 = performance.now();
        await ep.tick(ep.pendingTicks());
        physics.push(performance.now() - t1);
      }
      ep.free();
      return { lat, wall, physics };
    }, { backend, n: QUERIES, method: METHOD });
    const steady = r.lat.slice(1);
    report.backends[backend] = {
      queries: r.lat.length,
      first_query_ms: r.lat[0],
      latency_ms_median: median(steady),
      latency_ms_mean: mean(steady),
      latency_ms_min: Math.min(...steady),
      latency_ms_max: Math.max(...steady),
      query_rate_hz: 1000 / median(steady),
      physics_ms_per_chunk_median: median(r.physics),
      sim_realtime_factor: 1000 / (median(r.physics) + median(steady)),
    };
  }
  // Drawing: the page plays two views at 1x (iSTAR and the goal baseline where shipped;
  // otherwise the expert twice: the drawing cost is the same), models on the CPU (the page's
  // choice here), at the drawing quality the page picks (light on a software renderer) and at
  // full quality; then the same two views drawing an empty scene every frame, which is what
  // the renderer reaches with nothing to draw. Input latency: how long a message posted to the
  // page's thread waits before it is handled (every 50 ms while the views play), which is
  // what a click or key waits.
  const shipped = fs.existsSync(path.join(ROOT, `www/weights/${METHOD}-small.istar`));
  const cmp = shipped && fs.existsSync(path.join(ROOT, 'www/weights/goal-small.istar')) ? 'goal' : 'expert';
  const drawing = async (quality) => {
    await page.goto(`${server.url}/index.html?method=${shipped ? METHOD : 'expert'}&compare=${cmp}&task=place&lid=closed&seed=0&backend=cpu&quality=${quality}&autoplay`);
    await waitReady(page);
    await page.waitForTimeout(2000);
    return page.evaluate(async (seconds) => {
      const views = window.istar.panels.map((p) => p.player.view);
      const run = async (each) => {
        const d0 = views.map((v) => v.draws);
        const lat = [];
        let stop = false;
        const probe = () => {
          if (stop) return;
          const ch = new MessageChannel();
          const t = performance.now();
          ch.port1.onmessage = () => { lat.push(performance.now() - t); setTimeout(probe, 50); };
          ch.port2.postMessage(0);
        };
        probe();
        const t0 = performance.now();
        let loops = 0;
        await new Promise((res) => { const loop = (t) => { loops++; each?.(); if (t - t0 < seconds * 1000) requestAnimationFrame(loop); else res(); }; requestAnimationFrame(loop); });
        stop = true;
        const secs = (performance.now() - t0) / 1000;
        lat.sort((a, b) => a - b);
        const q = (f) => (lat.length ? lat[Math.min(lat.length - 1, Math.floor(f * lat.length))] : null);
        const draws = views.map((v, i) => (v.draws - d0[i]) / secs);
        return { draws_per_second: draws, frames_per_second: draws.reduce((a, b) => a + b, 0) / draws.length, loop_per_second: loops / secs,
          input_latency_ms: { median: q(0.5), p95: q(0.95), max: lat.length ? lat[lat.length - 1] : null, samples: lat.length } };
      };
      const playing = await run();
      const ticks = window.istar.panels.map((p) => p.player.frame.tick);
      // The same views with nothing in them, drawn every frame.
      for (const p of window.istar.panels) p.player.pause();
      for (const v of views) for (const m of [...v.parts, ...v.armMeshes, v.table]) m.visible = false;
      const empty = await run(() => { for (const v of views) v.dirty = true; });
      return { quality: views[0].quality, views: views.length, ticks, playing, empty };
    }, SECONDS);
  };
  const light = await drawing('auto');
  const full = await drawing('full');
  const renderer = await page.evaluate(async () => (await import('./view.js')).webglRenderer());
  report.page.renderer = renderer;
  report.page.views = light.views;
  report.page.quality = light.quality;
  report.page.frames_per_second = light.playing.frames_per_second;
  report.page.input_latency_ms = light.playing.input_latency_ms;
  report.page.drawing = { [light.quality === 'full' ? 'auto_full' : 'auto_light']: light, full };
  report.page.note = 'frames drawn per second and view while two views play at 1x (WebGL on the renderer named; policy and physics in the page\'s worker, models on the CPU); empty: the same views drawing nothing but the background every frame';
} finally {
  await b.close();
  await server.close();
}
const wasmPath = path.join(ROOT, 'www/pkg/istar_web_bg.wasm');
if (fs.existsSync(wasmPath)) {
  const buf = fs.readFileSync(wasmPath);
  report.wasm = { path: 'www/pkg/istar_web_bg.wasm', bytes: buf.length, gzip9_bytes: zlib.gzipSync(buf, { level: 9 }).length,
    brotli_bytes: zlib.brotliCompressSync(buf).length };
}
for (const extra of ['www/pkg-cpu/istar_web_bg.wasm']) {
  const p = path.join(ROOT, extra);
  if (fs.existsSync(p)) { const buf = fs.readFileSync(p); report.wasm_cpu_only = { path: extra, bytes: buf.length, gzip9_bytes: zlib.gzipSync(buf, { level: 9 }).length }; }
}
const FRESH = arg('fresh-clone', null);
if (FRESH) report.fresh_clone = JSON.parse(fs.readFileSync(FRESH, 'utf8'));
report.measured_at = new Date().toISOString();
report.command = `node tests/browser/bench.mjs ${process.argv.slice(2).join(' ')}`.trim();
const OUT = arg('out', null);
if (OUT) fs.writeFileSync(path.resolve(OUT), `${JSON.stringify(report, null, 2)}\n`);
if (JSON_OUT) console.log(JSON.stringify(report));
else {
  const f = (x, d = 1) => (x === null || x === undefined ? '—' : x.toFixed(d));
  console.log(`browser: ${report.browser}; page backend: ${report.page.backend.backend} (${report.page.backend.reason})`);
  if (report.weights) console.log(`weights: ${report.weights.file} (${report.weights.method}, ${report.weights.parameters} parameters)`);
  for (const [k, v] of Object.entries(report.backends)) {
    console.log(`${k.padEnd(7)} ${METHOD}: first query ${f(v.first_query_ms)} ms; steady latency median ${f(v.latency_ms_median)} ms (min ${f(v.latency_ms_min)}, max ${f(v.latency_ms_max)}, ${v.queries - 1} queries) = ${f(v.query_rate_hz)} Hz; physics ${f(v.physics_ms_per_chunk_median)} ms per 1 s chunk`);
  }
  console.log(`page: ${f(report.page.frames_per_second)} frames/s per view with ${report.page.views} view(s) playing at 1x (${report.page.quality} drawing on ${report.page.renderer.name || 'an unnamed renderer'}); input latency median ${f(report.page.input_latency_ms.median)} ms, p95 ${f(report.page.input_latency_ms.p95)} ms; wasm init ${f(report.page.wasm_init_ms, 0)} ms`);
  for (const [k, d] of Object.entries(report.page.drawing)) console.log(`  ${k}: ${f(d.playing.frames_per_second)} frames/s playing, ${f(d.empty.frames_per_second)} with an empty scene; input latency median ${f(d.playing.input_latency_ms.median)} ms`);
  const fl = report.first_load;
  console.log(`first load: ${(fl.wire_bytes / 1e6).toFixed(2)} MB in ${fl.requests} requests before the first episode can start (${fl.ready_ms} ms; build ${fl.build}, backend ${fl.backend}: ${fl.reason})`);
  console.log(`  served by ${fl.server}; weights loaded: ${fl.models_loaded.join(', ') || 'none'}`);
  for (const x of fl.files.slice(0, 8)) console.log(`  ${(x.wire_bytes / 1e6).toFixed(3).padStart(7)} MB  ${x.path}`);
  console.log(`then ${(fl.after_ready.wire_bytes / 1e6).toFixed(2)} MB in ${fl.after_ready.requests} requests until every view started (${fl.all_views_ms} ms): ${fl.after_ready.files.map((x) => x.path).join(', ')}`);
  if (report.wasm.bytes) console.log(`wasm: ${(report.wasm.bytes / 1e6).toFixed(2)} MB raw, ${(report.wasm.gzip9_bytes / 1e6).toFixed(2)} MB gzip -9, ${(report.wasm.brotli_bytes / 1e6).toFixed(2)} MB brotli (${report.wasm.path})`);
  if (report.wasm_cpu_only) console.log(`wasm (CPU only): ${(report.wasm_cpu_only.bytes / 1e6).toFixed(2)} MB raw, ${(report.wasm_cpu_only.gzip9_bytes / 1e6).toFixed(2)} MB gzip -9`);
  if (report.fresh_clone) console.log(`fresh clone to a served page: ${report.fresh_clone.seconds_to_served} s, to the first query answered in it: ${report.fresh_clone.seconds_to_first_query} s (${report.fresh_clone.command}, ${report.fresh_clone.measured_at})`);
}
