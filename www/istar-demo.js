// <istar-demo task="place" lid="closed" method="istar" seed="500000" autoplay></istar-demo>
// One <script type="module" src=".../istar-demo.js"> per page; any number of widgets share
// one wasm runtime and one copy of each method's weights, fetched when a widget first needs it.
import { loadRuntime, ensureModel, modelReady, METHOD_LABELS, messageOf, seedOf } from './runtime.js';
import { Player } from './player.js';
import { Timeline } from './panels.js';

const CSS = `
:host { display: block; font-family: system-ui, sans-serif; border: 1px solid #d5dae3; border-radius: 10px; overflow: hidden; background: #fff; max-width: 720px; }
.bar { display: flex; gap: 6px; align-items: center; padding: 6px 8px; background: #f3f5f9; font-size: 13px; flex-wrap: wrap; }
.bar b { margin-right: auto; }
button { padding: 3px 10px; border-radius: 5px; border: 1px solid #b8c0d0; background: #fff; cursor: pointer; }
canvas { width: 100% !important; height: auto !important; display: block; }
.caption { padding: 6px 8px; font-size: 13px; }
.muted { color: #6b7489; }
.small { font-size: 12px; }
.err { color: #8a1f0d; background: #fde8e4; padding: 4px 8px; font-size: 13px; }
.err:empty { display: none; }
.tl-bar { display: flex; height: 10px; border-radius: 3px; overflow: hidden; margin: 4px 0; }
.tl-seg { min-width: 3px; }
.tl-list { margin: 0; padding-left: 16px; font-size: 12px; }
.chip { display: inline-block; width: 9px; height: 9px; border-radius: 2px; }
.badge { font-size: 11px; padding: 1px 6px; border-radius: 8px; background: #dde3ee; }
`;

class IstarDemo extends HTMLElement {
  static get observedAttributes() { return ['task', 'lid', 'seed', 'method', 'prompt']; }

  constructor() {
    super();
    this.root = this.attachShadow({ mode: 'open' });
    this.summary = null;
  }

  connectedCallback() {
    if (this.started) return;
    this.started = true;
    this.root.innerHTML = `<style>${CSS}</style>
      <div class="bar"><b class="title">iSTAR</b><span class="badge">loading…</span>
        <button part="play" class="play">play</button><button class="pause">pause</button><button class="reset">reset</button></div>
      <div class="err" role="alert"></div>
      <div class="canvas"></div>
      <div class="caption"><span class="muted">subprompt:</span> <b class="sub">—</b> <span class="result"></span>
        <div class="timeline"></div></div>`;
    this.start();
  }

  attributeChangedCallback() {
    if (this.player) this.reset();
  }

  error(msg) {
    this.root.querySelector('.err').textContent = msg;
    this.dataset.error = msg;
  }

  options() {
    const o = { task: this.getAttribute('task') ?? 'place', seed: seedOf(this.getAttribute('seed') ?? 500000) };
    if (this.getAttribute('lid')) o.lid = this.getAttribute('lid');
    if (this.getAttribute('variant')) { o.variant = this.getAttribute('variant'); delete o.task; }
    if (this.getAttribute('prompt')) o.prompt = this.getAttribute('prompt');
    if (this.getAttribute('backend')) o.backend = this.getAttribute('backend');
    o.method = this.getAttribute('method') ?? 'istar';
    return o;
  }

  async start() {
    try {
      this.rt = await loadRuntime({ prefer: this.getAttribute('prefer') ?? 'auto' });
    } catch (e) {
      this.error(`the simulator could not start: ${messageOf(e)}`);
      return;
    }
    const b = this.rt.backend;
    const badge = this.root.querySelector('.badge');
    badge.textContent = b.backend === 'webgpu' ? 'WebGPU' : 'CPU';
    badge.title = b.reason;
    const width = Math.max(320, Math.min(720, this.clientWidth || 640));
    this.timeline = new Timeline(this.root.querySelector('.timeline'));
    this.player = new Player(this.rt, this.root.querySelector('.canvas'), {
      onQuery: (r) => {
        const text = r.insight?.subprompt ?? r.label ?? null;
        this.timeline.add({ query: r.query, text, similarity: r.insight?.subprompt ? r.insight.similarity : null });
        this.root.querySelector('.sub').textContent = text ?? '(none inferred)';
      },
      onDone: (s) => {
        this.summary = s;
        this.dataset.done = '1';
        this.dataset.success = String(s.success);
        this.root.querySelector('.result').textContent = s.success ? ` · ✓ solved${s.staged ? `, score ${s.score}/100` : ''}` : ' · ✗ not solved';
        this.dispatchEvent(new CustomEvent('episode-end', { detail: s, bubbles: true }));
      },
      onError: (m) => this.error(m),
    }, { width, height: Math.round(width * 0.62) });
    this.root.querySelector('.play').onclick = () => this.player.play();
    this.root.querySelector('.pause').onclick = () => this.player.pause();
    this.root.querySelector('.reset').onclick = () => this.reset();
    try {
      await ensureModel(this.rt, this.options().method);
    } catch (e) {
      this.error(messageOf(e));
      return;
    }
    if (!(await this.reset())) return;
    this.dataset.ready = '1';
    let last = performance.now();
    const loop = (t) => {
      if (!this.isConnected) return;
      this.player.speed = Number(this.getAttribute('speed') ?? 1);
      this.player.advance(Math.min(0.25, (t - last) / 1000));
      last = t;
      this.player.view.renderIfDirty();
      requestAnimationFrame(loop);
    };
    requestAnimationFrame(loop);
    if (this.hasAttribute('autoplay')) this.player.play();
  }

  /** Starts the widget's episode from its attributes; a Promise of whether it started. */
  async reset() {
    this.error('');
    delete this.dataset.error;
    delete this.dataset.done;
    delete this.dataset.success;
    this.summary = null;
    const o = this.options();
    const gen = (this.loads = (this.loads ?? 0) + 1); // a later reset supersedes a pending one
    if (o.seed === null) {
      this.error(`seed="${this.getAttribute('seed')}": a seed is a whole number of 0 or more`);
      return false;
    }
    if (!modelReady(this.rt, o.method)) {
      // Another method's weights, asked for by an attribute: the episode starts when they are in.
      this.root.querySelector('.result').textContent = ` · loading the weights of ${METHOD_LABELS[o.method] ?? o.method}…`;
      return ensureModel(this.rt, o.method).then(() => (gen === this.loads ? this.reset() : false), (e) => { if (gen === this.loads) this.error(messageOf(e)); return false; });
    }
    try {
      if (!(await this.player.reset(o)) || gen !== this.loads) return false;
    } catch (e) {
      if (gen === this.loads) this.error(messageOf(e));
      return false;
    }
    this.timeline.clear();
    this.root.querySelector('.sub').textContent = '—';
    this.root.querySelector('.result').textContent = '';
    this.root.querySelector('.title').textContent = `${METHOD_LABELS[o.method] ?? o.method}: ${this.player.episode.prompt()}`;
    return true;
  }

  /** Runs the episode to its end at full speed; resolves to the summary. */
  runToEnd() { return this.player.runToEnd(); }
}

if (!customElements.get('istar-demo')) customElements.define('istar-demo', IstarDemo);
