// The demo page: controls, one or two views (two methods on the same seeded scene), panels.
import { loadRuntime, ensureModel, modelReady, methodsOf, METHOD_LABELS, messageOf, seedOf, remeasureBackend } from './runtime.js';
import { Player } from './player.js';
import { Timeline, ConceptGraph, Meter, scoreCard } from './panels.js';

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const messages = $('messages');

function say(text, kind = 'error', key) {
  if (key) document.querySelector(`.message[data-key="${key}"]`)?.remove();
  const m = document.createElement('div');
  m.className = `message ${kind}`;
  if (key) m.dataset.key = key;
  m.textContent = text;
  const close = document.createElement('button');
  close.textContent = '×';
  close.title = 'dismiss';
  close.onclick = () => m.remove();
  m.append(close);
  messages.append(m);
  return m;
}
function unsay(key) { document.querySelector(`.message[data-key="${key}"]`)?.remove(); }

class ViewPanel {
  constructor(rt, method) {
    const node = $('view-template').content.firstElementChild.cloneNode(true);
    $('views').append(node);
    this.node = node;
    this.method = method;
    this.timeline = new Timeline(node.querySelector('.timeline'));
    this.graph = new ConceptGraph(node.querySelector('.graph-panel'));
    this.meter = new Meter(node.querySelector('.meter'));
    this.summary = null;
    this.player = new Player(rt, node.querySelector('.canvas'), {
      onQuery: (r) => this.onQuery(r),
      onDone: (s) => { this.summary = s; scoreCard(node.querySelector('.score'), s); node.dataset.done = '1'; },
      onError: (m) => say(`${METHOD_LABELS[this.method] ?? this.method}: ${m}`),
    });
  }
  onQuery(r) {
    const text = r.insight?.subprompt ?? r.label ?? null;
    const sim = r.insight?.subprompt ? r.insight.similarity : null;
    this.timeline.add({ query: r.query, text, similarity: sim });
    this.node.querySelector('.subprompt').textContent = text ?? '(this method infers no subprompt)';
    this.node.querySelector('.similarity').textContent = sim !== null ? `cosine ${sim.toFixed(3)}` : '';
    if (r.insight) this.graph.show(r.insight);
    else this.graph.clear(this.method === 'expert' ? 'the scripted expert plans from the true state: no concept graph' : undefined);
    this.meter.add(r.latency_ms);
  }
  /** Starts the view's episode (a Promise; rejects with the wasm's message). */
  async reset(options) {
    this.summary = null;
    delete this.node.dataset.done;
    this.timeline.clear();
    this.graph.clear();
    this.meter.clear();
    scoreCard(this.node.querySelector('.score'), null);
    this.node.querySelector('.subprompt').textContent = '—';
    this.node.querySelector('.similarity').textContent = '';
    await this.player.reset({ ...options, method: this.method });
    const backend = this.method === 'expert' ? 'no model' : (options.backend ?? this.player.rt.backend.backend);
    this.node.querySelector('.view-title').textContent = `${METHOD_LABELS[this.method] ?? this.method} · ${backend === 'webgpu' ? 'WebGPU' : backend === 'cpu' ? 'CPU' : backend}`;
  }
  /** Says that the view waits for its method's weights. */
  loading() {
    this.node.querySelector('.subprompt').textContent = `loading the weights of ${METHOD_LABELS[this.method] ?? this.method}…`;
    this.node.querySelector('.view-title').textContent = METHOD_LABELS[this.method] ?? this.method;
  }
  remove() { this.player.pause(); this.node.remove(); }
}

const state = { rt: null, panels: [], fps: 0, report: null, evaluating: null, settled: Promise.resolve(true) };
window.istar = state;
/** Resolves once the views show what the controls say (the last reset, and any it led to). */
state.idle = async () => {
  let p;
  do { p = state.settled; await p; } while (p !== state.settled);
};

/** The first validation seed: the page's default scene and the evaluation mode's seeds. */
const VALIDATION_SEED = 500000;
const pct = (x) => `${(100 * x).toFixed(0)}%`;

/** A proportion's Wilson 95% interval, as `istar eval` reports it. */
function wilson(k, n) {
  if (n === 0) return [0, 0];
  const z = 1.959964, p = k / n, den = 1 + (z * z) / n;
  const centre = (p + (z * z) / (2 * n)) / den;
  const half = (z * Math.sqrt((p * (1 - p)) / n + (z * z) / (4 * n * n))) / den;
  return [Math.max(0, centre - half), Math.min(1, centre + half)];
}

/** The committed report's success of a method on a variant (`docs/results/realworld.json`). */
function reported(method, variant) {
  const row = state.report?.reports?.find((r) => r.label === method);
  return row?.success?.find(([v]) => v === variant)?.[1] ?? null;
}

async function variantNow() {
  try { return await state.rt.wasm.variantOf({ task: $('task').value, lid: $('lid').value }); } catch { return null; }
}

/** Beside the task menu: each model's measured success on this task, from the report. */
async function showExpected() {
  const v = await variantNow();
  const rows = methodsOf(state.rt).filter((m) => m !== 'expert').map((m) => [m, v && reported(m, v)]).filter(([, r]) => r);
  const seeds = state.report?.seed_range ? ` ${state.report.seed_range} seeds` : '';
  $('expected').textContent = rows.length
    ? `the shipped models measured on ${v} (${rows[0][1].n}${seeds} each, docs/results/realworld.md): ${rows.map(([m, r]) => `${METHOD_LABELS[m]} ${pct(r.rate)}`).join(', ')}`
    : '';
}

/** Plays an episode (in the worker) to its end without drawing, a worker message per chunk. */
async function playHeadless(ep, job) {
  while (!ep.done()) {
    if (job.stop) return null;
    if (ep.needsQuery()) await ep.query();
    else if (ep.pendingTicks() > 0 || ep.phase() === 'settling') await ep.tick(ep.pendingTicks() || 125);
    else throw new Error(`the episode cannot go on (phase ${ep.phase()})`);
  }
  return ep.summary();
}

function showEvaluation(job) {
  const box = $('evaluation');
  box.replaceChildren();
  const head = document.createElement('div');
  head.textContent = `${job.variant}, validation seeds ${VALIDATION_SEED}–${VALIDATION_SEED + job.seeds - 1}, the horizon of istar eval (the expert's chunks + 8)${job.stop ? ' · stopped' : job.done ? ' · done' : ' · running…'}`;
  box.append(head);
  for (const row of job.rows) {
    const line = document.createElement('div');
    line.className = 'eval-row';
    line.dataset.method = row.method;
    const [lo, hi] = wilson(row.k, row.n);
    const rep = reported(row.method, job.variant);
    const marks = row.episodes.map((e) => (e.error ? '!' : e.success ? '✓' : '✗')).join('');
    line.textContent = `${METHOD_LABELS[row.method] ?? row.method}: ${row.k} of ${row.n} solved${row.n ? ` (${pct(row.k / row.n)}, 95% [${pct(lo)}, ${pct(hi)}])` : ''} ${marks}` +
      (rep ? ` · the report: ${pct(rep.rate)} [${pct(rep.lo)}, ${pct(rep.hi)}] of ${rep.n} test seeds` : '');
    box.append(line);
  }
}

/**
 * The evaluation mode: `n` validation seeds of the chosen task for the views' methods, played
 * headless with `istar eval`'s horizon and success rule, counted as they come. Pressed again,
 * it stops.
 */
async function evaluate(n = Number(params.get('eval_seeds') ?? 20)) {
  if (state.evaluating) { state.evaluating.stop = true; return state.evaluating.promise; }
  const base = { task: $('task').value, lid: $('lid').value };
  const typed = $('prompt').value.trim();
  if (typed && typed !== state.taskPrompt) base.prompt = typed;
  const methods = [...new Set([$('method').value, $('compare').value].filter(Boolean))];
  const job = { stop: false, done: false, variant: null, seeds: n, rows: methods.map((m) => ({ method: m, k: 0, n: 0, episodes: [] })) };
  state.evaluating = job;
  state.lastEvaluation = job;
  $('evaluate').textContent = 'stop the evaluation';
  job.promise = (async () => {
    try {
      try { job.variant = await state.rt.wasm.variantOf(base); } catch (e) { job.variant = messageOf(e); }
      // A method whose weights are still coming is waited for (one that fails is each row's error).
      await Promise.allSettled(methods.map((m) => ensureModel(state.rt, m)));
      showEvaluation(job);
      for (let i = 0; i < n && !job.stop; i++) {
        const seed = VALIDATION_SEED + i;
        // The expert's chunks on this seed set the horizon, as in `istar eval`.
        const { prompt: _typed, ...scene } = base;
        const expertEp = await state.rt.open({ ...scene, seed, method: 'expert' });
        const expert = await playHeadless(expertEp, job).finally(() => expertEp.free());
        if (!expert) break;
        for (const row of job.rows) {
          let s = expert;
          if (row.method !== 'expert') {
            let ep;
            try {
              ep = await state.rt.open({ ...base, seed, method: row.method, backend: state.rt.backend.backend, max_chunks: expert.chunks + 8, stop_on_success: true });
              s = await playHeadless(ep, job);
            } catch (e) {
              s = { seed, success: false, chunks: 0, error: messageOf(e) };
            } finally { ep?.free(); }
          }
          if (!s) break;
          row.n += 1;
          row.k += s.success ? 1 : 0;
          row.episodes.push({ seed, success: s.success, chunks: s.chunks, horizon: expert.chunks + 8, error: s.error ?? null });
          showEvaluation(job);
        }
      }
    } finally {
      job.done = true;
      state.evaluating = null;
      $('evaluate').textContent = `play ${n} validation seeds`;
      showEvaluation(job);
    }
    return job;
  })();
  return job.promise;
}

function options() {
  const o = { task: $('task').value, lid: $('lid').value, seed: seedOf($('seed').value) };
  const p = $('prompt').value.trim();
  if (p && p !== state.taskPrompt) o.prompt = p;
  if (params.get('max_chunks')) o.max_chunks = Number(params.get('max_chunks'));
  return o;
}

/**
 * The lid states a task can start with: a task of both (place, stack & place, the lid) keeps
 * the choice; one that fixes it sets it and disables the box, with the reason beside it.
 */
function syncLid() {
  const v = state.variants?.find((x) => x.name === $('task').value);
  const lid = $('lid');
  const note = $('lid-note');
  if (!v) { lid.disabled = false; note.textContent = ''; return; }
  if (v.lid_open === null || v.lid_open === undefined) {
    lid.disabled = true;
    note.textContent = 'this task has no container lid';
  } else {
    lid.value = v.lid_open ? 'open' : 'closed';
    lid.disabled = true;
    note.textContent = `this task starts with the lid ${lid.value}`;
  }
}

/** The scene's objects by the names the prompt box accepts; a click types one into it. */
function listObjects(episode) {
  const names = [...new Set(episode.scene().parts.filter((p) => p.role === 'object' && p.name).map((p) => p.name))];
  const box = $('objects');
  box.replaceChildren(document.createTextNode('objects in this scene (click to type one): '));
  for (const n of names) {
    const b = document.createElement('button');
    b.type = 'button';
    b.className = 'object-name';
    b.textContent = n;
    b.onclick = () => {
      const input = $('prompt');
      const at = input.selectionStart ?? input.value.length;
      const before = input.value.slice(0, at), after = input.value.slice(input.selectionEnd ?? at);
      const gapBefore = before && !/\s$/.test(before) ? ' ' : '';
      const gapAfter = after && !/^\s/.test(after) ? ' ' : '';
      input.value = before + gapBefore + n + gapAfter + after;
      input.focus();
    };
    box.append(b);
  }
}

/**
 * Starts the views' episodes from the controls. `why` is what changed: 'task' resets the
 * prompt to the new task's own; 'scene' (lid, seed, method) keeps a typed prompt where it fits
 * the new scene and otherwise plays the task's own, saying so; 'prompt' (Enter, reset) refuses
 * a prompt that does not fit and leaves the episode as it was. The views never keep an episode
 * whose task, lid or seed differ from the controls'. A Promise of whether the views started
 * (false where it was refused, or superseded by a later reset); `state.idle()` awaits the last.
 */
function reset(why = 'prompt') {
  const late = [];
  // Anything unforeseen (the worker gone) is said, never left as an unhandled rejection.
  const started = resetNow(why, late).catch((e) => { say(`cannot start this episode: ${messageOf(e)}`, 'error', 'prompt'); return false; });
  state.settled = started.then(async (ok) => { await Promise.allSettled(late); return ok; });
  return started;
}

async function resetNow(why, late) {
  const gen = (state.loads = (state.loads ?? 0) + 1); // a later reset supersedes a pending one
  unsay('prompt');
  unsay('seed');
  unsay('loading');
  $('prompt').classList.remove('bad');
  $('seed').classList.remove('bad');
  if (why === 'task') { state.taskPrompt = null; $('prompt').value = ''; }
  syncLid();
  const o = options();
  // What the prompt box held when this reset began: typing meanwhile is never overwritten.
  const box = $('prompt').value;
  if (o.seed === null) {
    $('seed').classList.add('bad');
    say(`the seed must be a whole number of 0 or more (not "${$('seed').value}"); the scene was not changed`, 'error', 'seed');
    return false;
  }
  const methods = [$('method').value, $('compare').value].filter(Boolean);
  // A method's weights arrive when a view first needs them: the first view starts once its
  // are in (unless the controls changed again meanwhile), and the second's are fetched after
  // that, the view starting when they arrive; a file that fails is reported and its method
  // leaves the menus.
  const missing = methods.slice(0, 1).filter((m) => !modelReady(state.rt, m));
  if (missing.length) {
    say(`loading the weights of ${missing.map((m) => METHOD_LABELS[m] ?? m).join(' and ')}…`, 'info', 'loading');
    return Promise.allSettled(missing.map((m) => ensureModel(state.rt, m))).then((done) => {
      if (sayFailedLoads(done, missing)) setMethods(state.rt);
      return gen === state.loads ? reset(why) : false;
    });
  }
  // Validate on the first view before touching the others: a bad prompt changes nothing.
  const tryStart = async (opts) => {
    const probe = await state.rt.open({ ...opts, method: methods[0] });
    probe.free();
    return probe;
  };
  let probe;
  let note = null;
  try {
    probe = await tryStart(o);
  } catch (e) {
    if (gen !== state.loads) return false;
    const msg = messageOf(e);
    if (!o.prompt) { say(`cannot start this episode: ${msg}`, 'error', 'prompt'); return false; }
    $('prompt').classList.add('bad');
    if (why !== 'scene') { say(`cannot start this episode: ${msg}`, 'error', 'prompt'); return false; }
    // The scene changed under a typed prompt that does not fit it: the new scene, with the
    // task's own prompt, and the reason.
    const typed = o.prompt;
    delete o.prompt;
    try { probe = await tryStart(o); } catch (e2) {
      if (gen === state.loads) say(`cannot start this episode: ${messageOf(e2)}`, 'error', 'prompt');
      return false;
    }
    note = `the typed prompt "${typed}" does not fit this scene (${msg}); playing the task's own prompt`;
  }
  if (gen !== state.loads) return false;
  if (note) say(note, 'info', 'prompt');
  if (!o.prompt) {
    state.taskPrompt = probe.prompt();
    if ($('prompt').value === box) $('prompt').value = state.taskPrompt;
  }
  listObjects(probe);
  while (state.panels.length > methods.length) state.panels.pop().remove();
  methods.forEach((m, i) => {
    if (state.panels[i] && state.panels[i].method !== m) { state.panels[i].remove(); state.panels[i] = null; }
    if (!state.panels[i]) state.panels[i] = new ViewPanel(state.rt, m);
  });
  // Keep DOM order = method order.
  for (const p of state.panels) $('views').append(p.node);
  const now = state.panels.filter((p) => modelReady(state.rt, p.method));
  const waiting = state.panels.filter((p) => !now.includes(p));
  for (const p of waiting) p.loading();
  const started = await Promise.allSettled(now.map((p) => p.reset(o)));
  if (gen !== state.loads) return false;
  const failed = started.findIndex((r) => r.status === 'rejected');
  if (failed >= 0) { say(`${METHOD_LABELS[now[failed].method]}: ${messageOf(started[failed].reason)}`, 'error', 'prompt'); return false; }
  state.options = o;
  // When the first episode could first start (wall clock, ms): the bench counts the bytes before it.
  state.firstViewAt ??= performance.timeOrigin + performance.now();
  if (waiting.length) {
    say(`loading the weights of ${waiting.map((p) => METHOD_LABELS[p.method] ?? p.method).join(' and ')}…`, 'info', 'loading');
    for (const p of waiting) late.push(startWhenLoaded(p, o, gen));
  }
  return true;
}

/**
 * Starts a view whose method's weights are still to come once they arrive, playing if the
 * first view plays, unless the controls changed meanwhile; a file that fails is reported, its
 * method leaves the menus and the views are started again from them.
 */
async function startWhenLoaded(panel, o, gen) {
  try {
    await ensureModel(state.rt, panel.method);
  } catch (e) {
    say(`${messageOf(e)} — the other methods keep working`, 'error', `weights:${panel.method}`);
    if (gen !== state.loads) return;
    unsay('loading');
    setMethods(state.rt);
    await reset('scene');
    return;
  }
  if (gen !== state.loads || !state.panels.includes(panel)) return;
  if (!state.panels.some((p) => p !== panel && !modelReady(state.rt, p.method))) unsay('loading');
  try {
    await panel.reset(o);
  } catch (e) {
    if (gen === state.loads) say(`${METHOD_LABELS[panel.method]}: ${messageOf(e)}`, 'error', 'prompt');
    return;
  }
  if (gen === state.loads && state.panels[0]?.player.playing) panel.player.play();
}

/** Says which of `methods`' weight loads (`Promise.allSettled` results) failed; whether any did. */
function sayFailedLoads(done, methods) {
  done.forEach((d, i) => { if (d.status === 'rejected') say(`${messageOf(d.reason)} — the other methods keep working`, 'error', `weights:${methods[i]}`); });
  return done.some((d) => d.status === 'rejected');
}

/** Fills the method menus from what the runtime offers; a choice made before is kept where it is still offered. */
function setMethods(rt) {
  const ms = methodsOf(rt);
  const [was, wasCmp] = [$('method').value, $('compare').value];
  const first = $('method').options.length === 0;
  $('method').replaceChildren(...ms.map((m) => new Option(METHOD_LABELS[m], m)));
  $('compare').replaceChildren(new Option('(one view)', ''), ...ms.map((m) => new Option(METHOD_LABELS[m], m)));
  const want = first ? params.get('method') : was;
  if (want && ms.includes(want)) $('method').value = want;
  const cmp = first ? (params.get('compare') ?? (ms.includes('goal') && $('method').value === 'istar' ? 'goal' : '')) : wasCmp;
  if (ms.includes(cmp) || cmp === '') $('compare').value = cmp;
}

async function main() {
  for (const k of ['task', 'lid', 'seed', 'speed']) if (params.get(k) !== null) $(k).value = params.get(k);
  if (params.get('prompt')) $('prompt').value = params.get('prompt');
  const prefer = params.get('backend') ?? 'auto';
  let rt;
  try {
    rt = await loadRuntime({ prefer, slowQueryMs: Number(params.get('slow_query_ms') ?? 0) });
  } catch (e) {
    $('backend').textContent = 'not loaded';
    say(`the simulator could not start: ${messageOf(e)}`);
    document.documentElement.dataset.ready = 'failed';
    return;
  }
  state.rt = rt;
  const b = rt.backend;
  $('backend').textContent = b.backend === 'webgpu' ? 'model on WebGPU' : 'model on the CPU';
  $('backend').className = `badge ${b.backend}`;
  // The reason is said once: in the messages when WebGPU could not be used, else beside the
  // badge (the measured timings, or what was asked for).
  const fellBack = b.backend !== 'webgpu' && prefer !== 'cpu' && !b.measured;
  $('backend-reason').textContent = `${fellBack ? '' : `${b.reason} · `}wasm ready in ${rt.wasmMs.toFixed(0)} ms`;
  if (fellBack) say(`WebGPU is not in use: ${b.reason}`, 'info', 'backend');
  if (b.measured) {
    const again = document.createElement('button');
    again.id = 'remeasure';
    again.className = 'link small';
    again.textContent = 're-measure';
    again.title = 'time both backends again';
    again.onclick = () => remeasureBackend();
    $('status').append(' ', again);
  }
  for (const e of rt.errors) say(`${e.message} — the other methods keep working`, 'error', e.what);
  state.ensureModel = (m) => ensureModel(rt, m);
  $('vocab').textContent = `words the models know: ${(await rt.wasm.vocabulary()).join(' ')} (objects: "the <colour> <shape>", "the container", "the lid"). ` +
    'Typed the usual ways too: place/move → put, in/inside/to → into, box/bin → container, block → a cube or brick, ' +
    'mug → cup, shut → close, "put X on Y" → stack, "pour X into Y", "it"/"both" → them; an unknown word is named with the nearest known one.';
  setMethods(rt);
  // The first view's weights, before the first episode (a method that fails leaves the menus
  // and the next one offered takes its place); the second view's come after it started.
  for (;;) {
    const need = [$('method').value].filter((m) => m && !modelReady(rt, m));
    if (!need.length) break;
    const done = await Promise.allSettled(need.map((m) => ensureModel(rt, m)));
    sayFailedLoads(done, need);
    setMethods(rt);
  }
  state.variants = await rt.wasm.variants();
  await reset(params.get('prompt') ? 'prompt' : 'scene');
  try {
    const res = await fetch('results/realworld.json');
    if (res.ok) state.report = await res.json();
  } catch { /* no report next to the page: no measured figures shown */ }
  showExpected();

  $('reset').onclick = () => reset();
  $('task').onchange = () => { reset('task'); showExpected(); };
  $('lid').onchange = () => { reset('scene'); showExpected(); };
  for (const id of ['seed', 'method', 'compare']) $(id).onchange = () => reset('scene');
  $('evaluate').textContent = `play ${Number(params.get('eval_seeds') ?? 20)} validation seeds`;
  $('evaluate').onclick = () => evaluate();
  $('prompt').onkeydown = (e) => { if (e.key === 'Enter') reset(); };
  $('play').onclick = () => state.panels.forEach((p) => p.player.play());
  $('pause').onclick = () => state.panels.forEach((p) => p.player.pause());
  $('step').onclick = () => state.panels.forEach((p) => p.player.step());
  $('run').onclick = () => state.panels.forEach((p) => p.player.runToEnd());
  $('speed').onchange = () => state.panels.forEach((p) => { p.player.speed = Number($('speed').value); });
  state.panels.forEach((p) => { p.player.speed = Number($('speed').value); });

  let last = performance.now(), frames = 0, fpsT = last, drew = false;
  const loop = (t) => {
    const dt = Math.min(0.25, (t - last) / 1000);
    last = t;
    for (const p of state.panels) {
      p.player.speed = Number($('speed').value);
      p.player.advance(dt);
      drew = p.player.view.renderIfDirty() || drew;
    }
    // Frames drawn: nothing is drawn while nothing moves (paused, or waiting on a query).
    if (drew) frames += 1;
    drew = false;
    if (t - fpsT > 1000) {
      state.fps = (1000 * frames) / (t - fpsT);
      frames = 0; fpsT = t;
      for (const p of state.panels) p.meter.setFps(state.fps);
    }
    requestAnimationFrame(loop);
  };
  requestAnimationFrame(loop);
  document.documentElement.dataset.ready = '1';
  if (params.has('autoplay')) state.panels.forEach((p) => p.player.play());
}

main();
