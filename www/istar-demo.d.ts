// Types of the <istar-demo> element (istar-demo.js), for pages and sites written in TypeScript.
// The wasm module's own types are in istar_web.d.ts (the npm package) or pkg/istar_web.d.ts.

/** What an episode ended with (the `episode-end` event's detail, and `runToEnd()`'s value). */
export interface IstarEpisodeSummary {
  variant: string;
  seed: number;
  method: string;
  backend: 'webgpu' | 'cpu' | null;
  prompt: string;
  success: boolean;
  /** Whether the task has a staged score (the reasoning tasks); `score` is then 0 to 100. */
  staged: boolean;
  stages: [number, number, number, number];
  score: number;
  chunks: number;
  ticks: number;
  ik_failures: number;
  redundant_opens: number;
  lid_opened: boolean;
  timeline: { query: number; tick: number; text: string | null; similarity: number | null }[];
  mean_latency_ms: number | null;
  /** The subtasks that follow from the initial scene (what a policy should infer). */
  plan: string[];
  ended: 'horizon' | 'done' | 'success' | 'policy_error';
  error: string | null;
}

/**
 * `<istar-demo task="place" lid="closed" method="istar" seed="500000" autoplay speed="2">`.
 * Attributes: task (place, stack-place, place-and-close, lid, stack, pour-cup-to-cup,
 * pour-cup-to-container) or variant (a suite variant's name), lid (open, closed), seed (a whole
 * number of 0 or more), method (istar, goal, subs, expert), prompt (a typed goal), backend /
 * prefer (auto, webgpu, cpu), speed, autoplay. `data-ready`, `data-done`, `data-success` and
 * `data-error` reflect its state.
 */
export interface IstarDemo extends HTMLElement {
  /** The last episode's summary, once it ended. */
  summary: IstarEpisodeSummary | null;
  /** Starts the current episode again with the attributes as they are; false with a message shown where it cannot. */
  reset(): boolean;
  /** Plays the episode to its end at full speed: its summary, or null when paused, reset or failed. */
  runToEnd(): Promise<IstarEpisodeSummary | null>;
}

declare global {
  interface HTMLElementTagNameMap {
    'istar-demo': IstarDemo;
  }
  interface HTMLElementEventMap {
    'episode-end': CustomEvent<IstarEpisodeSummary>;
  }
}
