// Drives one episode in real time: the policy is queried when a chunk ends, and the chunk's
// 125 Hz setpoints are executed at the chosen speed. Both run in the runtime's worker; this
// side only asks for them and draws the frames that come back.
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
    this.acc = 0;
    this.last = null;
    this.reports = [];
    this.generation = 0;
    this.inflight = null; // the promise of the policy query now running
    this.ticking = null; // the promise of the ticks the worker is running
    this.run = null; // the promise of the "run to end" now running
    this.stopRun = false;
  }

  /**
   * Resets a seeded scene; rejects with the wasm's message on bad options (unknown word, ...),
   * leaving the episode before as it was. A later reset supersedes one still starting.
   */
  async reset(options) {
    // A model runs on the backend the runtime chose (by measurement, where it measured).
    const opts = { ...options };
    if (opts.method !== 'expert' && !opts.backend && this.rt.backend?.backend) opts.backend = this.rt.backend.backend;
    const asked = (this.asked = (this.asked ?? 0) + 1);
    const ep = await this.rt.open(opts);
    if (asked !== this.asked) { ep.free(); return null; }
    this.episode?.free?.();
    this.episode = ep;
    this.generation += 1;
    this.options = options;
    this.reports = [];
    this.inflight = null;
    this.ticking = null;
    this.run = null;
    this.stopRun = false;
    this.failed = null;
    this.acc = 0;
    this.view.setScene(ep.scene());
    this.frame = ep.frame();
    this.view.setFrame(this.frame);
    this.view.render();
    return ep;
  }

  /** Whether a policy query is running. */
  get busy() { return this.inflight !== null; }

  play() { this.playing = true; this.last = null; }
  /** Stops playing, and stops a "run to end" after the query it may be waiting for. */
  pause() { this.playing = false; if (this.run) this.stopRun = true; }

  /**
   * Advances by `dt` seconds of wall time (called every animation frame): asks the worker for
   * the ticks due, one request at a time, and draws the frame it sends back; never waits.
   */
  advance(dt) {
    const ep = this.episode;
    if (!ep || !this.playing || this.busy || this.ticking || this.run) return;
    if (ep.done()) { this.playing = false; return; }
    if (ep.needsQuery()) { this.query(); return; }
    this.acc += dt * CONTROL_HZ * this.speed;
    const n = Math.min(Math.floor(this.acc), 250);
    if (n <= 0) return;
    this.acc -= n;
    this.tickEpisode(n, () => { this.hooks.onFrame?.(this.frame); if (ep.done()) this.finish(); });
  }

  /**
   * `n` ticks of the episode in the worker, once the one running (if any) is over; the frame is
   * drawn when it comes, unless a reset came first. Resolves when done (never rejects: a
   * failure is reported and stops playing).
   */
  tickEpisode(n, then) {
    const ep = this.episode;
    const gen = this.generation;
    const t = (this.ticking ?? Promise.resolve()).then(() => (gen === this.generation ? ep.tick(n) : null)).then((frame) => {
      if (gen !== this.generation || !frame) return;
      this.frame = frame;
      this.view.setFrame(frame);
      then?.();
    }).catch((e) => {
      if (gen !== this.generation) return;
      this.playing = false;
      this.failed = messageOf(e);
      this.hooks.onError?.(this.failed);
    }).finally(() => { if (this.ticking === t) this.ticking = null; });
    this.ticking = t;
    return t;
  }

  /** One policy query; while one runs, the same promise (a second never starts). */
  query() {
    if (!this.inflight) {
      // A reset clears it; a query of the episode before must not clear the next one's.
      const q = this.queryOnce().finally(() => { if (this.inflight === q) this.inflight = null; });
      this.inflight = q;
    }
    return this.inflight;
  }

  async queryOnce() {
    const ep = this.episode;
    const gen = this.generation;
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
    }
  }

  /** One policy query and its whole chunk. */
  async step() {
    const ep = this.episode;
    if (!ep || this.busy || this.run || ep.done()) return;
    if (this.ticking) await this.ticking;
    if (this.episode !== ep || this.busy || this.run || ep.done()) return;
    if (ep.needsQuery()) await this.query();
    if (this.episode !== ep || this.failed) return;
    await this.tickEpisode(ep.pendingTicks() || 1);
    if (this.episode !== ep) return;
    if (ep.phase() === 'settling' && ep.pendingTicks() === 0) await this.tickEpisode(1000);
    if (this.episode !== ep) return;
    this.view.render();
    if (ep.done()) this.finish();
  }

  finish() {
    this.playing = false;
    this.hooks.onDone?.(this.episode.summary());
  }

  /**
   * Runs the rest of the episode as fast as possible, drawing between chunks; a Promise of the
   * summary (null when stopped by pause, a reset or an error). Pressed again while it runs, it
   * returns the same promise. A query already running (from play or step) is awaited first.
   */
  runToEnd() {
    if (!this.run) {
      const r = this.runOnce().finally(() => { if (this.run === r) { this.run = null; this.stopRun = false; } });
      this.run = r;
    }
    return this.run;
  }

  async runOnce() {
    const ep = this.episode;
    const gen = this.generation;
    this.playing = false;
    this.stopRun = false;
    this.failed = null;
    if (!ep) return null;
    // Checked before touching `ep`: a reset frees the episode this run was started on.
    const stopped = () => gen !== this.generation || this.stopRun || this.failed;
    while (!stopped() && !ep.done()) {
      if (this.inflight) {
        await this.inflight;
      } else if (this.ticking) {
        await this.ticking;
      } else if (ep.needsQuery()) {
        await this.query();
      } else if (ep.pendingTicks() > 0 || ep.phase() === 'settling') {
        // The chunk's ticks in the worker; its end is drawn when it comes (tickEpisode).
        await this.tickEpisode(ep.pendingTicks() || CONTROL_HZ, () => this.hooks.onFrame?.(this.frame));
      } else {
        // Acting, nothing to execute and no query possible: never spin on it.
        this.failed = `the episode cannot go on (phase ${ep.phase()}, no query possible)`;
        this.hooks.onError?.(this.failed);
      }
    }
    if (gen !== this.generation) return null;
    this.view.setFrame(this.frame = ep.frame());
    this.view.render();
    if (!ep.done()) return null;
    const s = ep.summary();
    if (s) this.hooks.onDone?.(s);
    return s;
  }
}
