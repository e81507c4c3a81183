// Drives one episode in real time: the policy is queried when a chunk ends, and the chunk's
// 125 Hz setpoints are executed tick by tick at the chosen speed, drawn every frame.
import { TableView } from './view.js';
import { messageOf } from './runtime.js';

export const CONTROL_HZ = 125;

export class Player {
  /**
   * @param rt the runtime from loadRuntime()
   * @param container element that receives the 3D view
   * @param hooks { onQuery(report), onDone(summary), onError(message), onFrame(frame) }
   */
  constructor(rt, container, hooks = {}, size) {
    this.rt = rt;
    this.view = new TableView(container, size);
    this.hooks = hooks;
    this.episode = null;
    this.playing = false;
    this.speed = 1;
    this.busy = false;
    this.acc = 0;
    this.last = null;
    this.reports = [];
    this.generation = 0;
  }

  /** Resets a seeded scene; throws the wasm's message on bad options (unknown word, ...). */
  reset(options) {
    const ep = new this.rt.wasm.Episode(options);
    this.episode?.free?.();
    this.episode = ep;
    this.generation += 1;
    this.options = options;
    this.reports = [];
    this.busy = false;
    this.failed = null;
    this.acc = 0;
    this.view.setScene(ep.scene());
    this.frame = ep.frame();
    this.view.setFrame(this.frame);
    this.view.render();
    return ep;
  }

  play() { this.playing = true; this.last = null; }
  pause() { this.playing = false; }

  /** Advances by `dt` seconds of wall time (called every animation frame). */
  advance(dt) {
    const ep = this.episode;
    if (!ep || !this.playing || this.busy) return;
    if (ep.done()) { this.playing = false; return; }
    if (ep.needsQuery()) { this.query(); return; }
    this.acc += dt * CONTROL_HZ * this.speed;
    const n = Math.min(Math.floor(this.acc), 250);
    if (n <= 0) return;
    this.acc -= n;
    this.frame = ep.tick(n);
    this.view.setFrame(this.frame);
    this.hooks.onFrame?.(this.frame);
    if (ep.done()) this.finish();
  }

  async query() {
    const ep = this.episode;
    const gen = this.generation;
    this.busy = true;
    try {
      const report = await ep.query();
      if (gen !== this.generation) return;
      if (!report.ended) {
        this.reports.push(report);
        this.hooks.onQuery?.(report);
      }
    } catch (e) {
      if (gen !== this.generation) return;
      this.playing = false;
      this.failed = messageOf(e);
      this.hooks.onError?.(this.failed);
    } finally {
      if (gen === this.generation) this.busy = false;
    }
  }

  /** One policy query and its whole chunk. */
  async step() {
    const ep = this.episode;
    if (!ep || this.busy || ep.done()) return;
    if (ep.needsQuery()) await this.query();
    if (this.episode !== ep) return;
    this.frame = ep.tick(ep.pendingTicks() || 1);
    if (ep.phase() === 'settling' && ep.pendingTicks() === 0) this.frame = ep.tick(1000);
    this.view.setFrame(this.frame);
    this.view.render();
    if (ep.done()) this.finish();
  }

  finish() {
    this.playing = false;
    this.hooks.onDone?.(this.episode.summary());
  }

  /** Runs the rest of the episode as fast as possible (no drawing in between). */
  async runToEnd() {
    const ep = this.episode;
    const gen = this.generation;
    this.failed = null;
    while (!ep.done() && !this.failed) {
      if (ep.needsQuery()) {
        await this.query();
        if (gen !== this.generation) return null;
      } else {
        this.frame = ep.tick(CONTROL_HZ);
      }
    }
    this.view.setFrame(this.frame = ep.frame());
    this.view.render();
    const s = ep.summary();
    if (s) this.hooks.onDone?.(s);
    return s;
  }
}
