// The demo page: controls, one or two views (two methods on the same seeded scene), panels.
import { loadRuntime, methodsOf, METHOD_LABELS, messageOf, seedOf, remeasureBackend } from './runtime.js';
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
  reset(options) {
    this.summary = null;
    delete this.node.dataset.done;
    this.timeline.clear();
    this.graph.clear();
    this.meter.clear();
    scoreCard(this.node.querySelector('.score'), null);
    this.node.querySelector('.subprompt').textContent = '—';
    this.node.querySelector('.similarity').textContent = '';
    this.player.reset({ ...options, method: this.method });
    const backend = this.method === 'expert' ? 'no model' : (options.backend ?? this.player.rt.backend.backend);
    this.node.querySelector('.view-title').textContent = `${METHOD_LABELS[this.method] ?? this.method} · ${backend === 'webgpu' ? 'WebGPU' : backend === 'cpu' ? 'CPU' : backend}`;
  }
  remove() { this.player.pause(); this.node.remove(); }
}

const state = { rt: null, panels: [], fps: 0 };
window.istar = state;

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
  const names = [...new Set(JSON.parse(JSON.stringify(episode.scene())).parts.filter((p) => p.role === 'object' && p.name).map((p) => p.name))];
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
 * whose task, lid or seed differ from the controls'.
 */
function reset(why = 'prompt') {
  unsay('prompt');
  unsay('seed');
  $('prompt').classList.remove('bad');
  $('seed').classList.remove('bad');
  if (why === 'task') { state.taskPrompt = null; $('prompt').value = ''; }
  syncLid();
  const o = options();
  if (o.seed === null) {
    $('seed').classList.add('bad');
    say(`the seed must be a whole number of 0 or more (not "${$('seed').value}"); the scene was not changed`, 'error', 'seed');
    return false;
  }
  const methods = [$('method').value, $('compare').value].filter(Boolean);
  // Validate on the first view before touching the others: a bad prompt changes nothing.
  const tryStart = (opts) => {
    const probe = new state.rt.wasm.Episode({ ...opts, method: methods[0] });
    if (!opts.prompt) { state.taskPrompt = probe.prompt(); $('prompt').value = state.taskPrompt; }
    listObjects(probe);
    probe.free();
  };
  try {
    tryStart(o);
  } catch (e) {
    const msg = messageOf(e);
    if (!o.prompt) { say(`cannot start this episode: ${msg}`, 'error', 'prompt'); return false; }
    $('prompt').classList.add('bad');
    if (why !== 'scene') { say(`cannot start this episode: ${msg}`, 'error', 'prompt'); return false; }
    // The scene changed under a typed prompt that does not fit it: the new scene, with the
    // task's own prompt, and the reason.
    const typed = o.prompt;
    delete o.prompt;
    try { tryStart(o); } catch (e2) { say(`cannot start this episode: ${messageOf(e2)}`, 'error', 'prompt'); return false; }
    say(`the typed prompt "${typed}" does not fit this scene (${msg}); playing the task's own prompt`, 'info', 'prompt');
  }
  while (state.panels.length > methods.length) state.panels.pop().remove();
  methods.forEach((m, i) => {
    if (state.panels[i] && state.panels[i].method !== m) { state.panels[i].remove(); state.panels[i] = null; }
    if (!state.panels[i]) state.panels[i] = new ViewPanel(state.rt, m);
  });
  // Keep DOM order = method order.
  for (const p of state.panels) $('views').append(p.node);
  for (const p of state.panels) {
    try { p.reset(o); } catch (e) { say(`${METHOD_LABELS[p.method]}: ${messageOf(e)}`, 'error', 'prompt'); return false; }
  }
  state.options = o;
  return true;
}

function setMethods(rt) {
  const ms = methodsOf(rt);
  $('method').replaceChildren(...ms.map((m) => new Option(METHOD_LABELS[m], m)));
  $('compare').replaceChildren(new Option('(one view)', ''), ...ms.map((m) => new Option(METHOD_LABELS[m], m)));
  const want = params.get('method');
  if (want && ms.includes(want)) $('method').value = want;
  const cmp = params.get('compare') ?? (ms.includes('goal') && $('method').value === 'istar' ? 'goal' : '');
  if (ms.includes(cmp) || cmp === '') $('compare').value = cmp;
}

async function main() {
  for (const k of ['task', 'lid', 'seed', 'speed']) if (params.get(k) !== null) $(k).value = params.get(k);
  if (params.get('prompt')) $('prompt').value = params.get('prompt');
  const prefer = params.get('backend') ?? 'auto';
  let rt;
  try {
    rt = await loadRuntime({ prefer });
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
  $('vocab').textContent = `words the models know: ${rt.wasm.vocabulary().join(' ')} (objects: "the <colour> <shape>", "the container", "the lid"). ` +
    'Typed the usual ways too: place/move → put, in/inside/to → into, box/bin → container, block → a cube or brick, ' +
    'mug → cup, shut → close, "put X on Y" → stack, "pour X into Y", "it"/"both" → them; an unknown word is named with the nearest known one.';
  setMethods(rt);
  state.variants = JSON.parse(JSON.stringify(rt.wasm.variants()));
  reset(params.get('prompt') ? 'prompt' : 'scene');

  $('reset').onclick = () => reset();
  $('task').onchange = () => reset('task');
  for (const id of ['lid', 'seed', 'method', 'compare']) $(id).onchange = () => reset('scene');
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
