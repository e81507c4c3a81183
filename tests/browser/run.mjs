// The browser tests, in real headless Chromium (WebGPU from SwiftShader). Run by
// tests/browser.rs (cargo test), which builds the wasm and writes the native parity reference
// first; or by hand: node tests/browser/run.mjs [--only name,...].
// Environment: ISTAR_ARTIFACTS (screenshots and results; default out/browser),
// ISTAR_PARITY (folder with the native reference parity.json and its weight files),
// ISTAR_PACKAGE (the widget's npm tarball, from scripts/package-widget.sh and npm pack).
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { execFileSync } from 'node:child_process';
import { ROOT, serve, launch, open, waitReady } from './harness.mjs';

const ART = path.resolve(process.env.ISTAR_ARTIFACTS ?? path.join(ROOT, 'out/browser'));
const PARITY = process.env.ISTAR_PARITY ? path.resolve(process.env.ISTAR_PARITY) : null;
fs.mkdirSync(ART, { recursive: true });
// A validation scene (seeds from 500,000) that the shipped iSTAR solves natively: by rule, the
// first lid-closed seed it solves (`istar eval --weights weights/istar-small.istar --variant
// place-lid-closed --seed 500000 --episodes 5`: all of the first five, in int8 since
// 2026-12-24; the half-precision file before solved 500000, 500001, 500003 and 500004). That is also the page's own default, 500000 (the first validation seed, whatever a
// model does there). A closed loop amplifies rounding, so a seed is checked in the browser
// before it is made this default.
const SEED = Number(process.env.ISTAR_BROWSER_SEED ?? 500000);
// The shipped weights are on main (weights/, copied into www/weights by scripts/build-web.sh):
// without them the tests fail rather than fall back to the scripted expert.
for (const w of ['istar-small.istar', 'goal-small.istar']) {
  if (!fs.existsSync(path.join(ROOT, 'www/weights', w))) throw new Error(`www/weights/${w} is missing: run scripts/build-web.sh (it copies weights/)`);
}
const only = (process.argv.find((a) => a.startsWith('--only=')) ?? '').slice(7).split(',').filter(Boolean);

const results = [];
function check(cond, msg) { if (!cond) throw new Error(msg); }

/** The page's first view's timeline, as shown: subtask texts in order. */
async function shownTimeline(page, view = 0) {
  return page.$$eval(`.view:nth-of-type(${view + 1}) .timeline li`, (lis) => lis.map((li) => li.dataset.subtask));
}

function openBeforePut(texts) {
  const open = texts.findIndex((t) => t && t.startsWith('open'));
  const put = texts.findIndex((t) => t && t.startsWith('put'));
  return { open, put, ok: open >= 0 && put > open };
}

/** Runs the lid-closed Place episode in the page on the given backend and checks it. */
async function placeEpisode(server, { webgpu, name }) {
  const b = await launch({ webgpu });
  try {
    const method = 'istar';
    // SwiftShader's WebGPU is a software renderer, which the page's own choice passes over:
    // `backend=webgpu` asks for it.
    const { page, problems } = await open(b.ctx, `${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=${method}&compare=${webgpu ? '&backend=webgpu' : ''}`);
    await waitReady(page);
    const backend = await page.evaluate(() => window.istar.rt.backend);
    if (webgpu) check(backend.backend === 'webgpu', `expected the WebGPU backend, got ${backend.backend}: ${backend.reason}`);
    else {
      check(backend.backend === 'cpu', `with WebGPU off the page must fall back to the CPU, got ${backend.backend}`);
      const msg = await page.textContent('#messages');
      check(/WebGPU is not in use/.test(msg), `the page must say why WebGPU is not used; messages: "${msg}"`);
    }
    const badge = await page.textContent('#backend');
    check(badge.includes(webgpu ? 'WebGPU' : 'CPU'), `the badge must name the backend, shows "${badge}"`);
    const t0 = Date.now();
    const summary = await page.evaluate(() => window.istar.panels[0].player.runToEnd());
    const seconds = (Date.now() - t0) / 1000;
    await page.screenshot({ path: path.join(ART, `${name}.png`), fullPage: true });
    check(summary && summary.success, `the ${method} episode (place, lid closed, seed ${SEED}) must succeed: ${JSON.stringify(summary && { success: summary.success, score: summary.score, chunks: summary.chunks, timeline: summary.timeline.map((e) => e.text) })}`);
    const shown = await shownTimeline(page);
    const order = openBeforePut(shown);
    check(order.ok, `the timeline must show "open ..." before "put ...": shows ${JSON.stringify(shown)}`);
    const card = await page.getAttribute('.view .card', 'data-success');
    check(card === 'true', 'the score card must show the success');
    check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
    return { method, backend: backend.backend, reason: backend.reason, success: summary.success, score: summary.score,
      chunks: summary.chunks, timeline: shown, mean_latency_ms: summary.mean_latency_ms, seconds };
  } finally { await b.close(); }
}

const TESTS = {
  async webgpu_page(server) { return placeEpisode(server, { webgpu: true, name: 'page-webgpu' }); },

  async cpu_fallback(server) { return placeEpisode(server, { webgpu: false, name: 'page-cpu-fallback' }); },

  async side_by_side(server) {
    // Two methods on the same seeded scene, one view each.
    const b = await launch({ webgpu: true });
    try {
      const [m1, m2] = ['istar', 'goal'];
      const { page, problems } = await open(b.ctx, `${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=${m1}&compare=${m2}`);
      await waitReady(page);
      const views = await page.$$eval('.view', (vs) => vs.map((v) => v.querySelector('.view-title').textContent));
      check(views.length === 2, `two views expected, got ${views.length}`);
      const same = await page.evaluate(() => {
        const [a, b] = window.istar.panels.map((p) => p.player.episode);
        return a.prompt() === b.prompt() && JSON.stringify(a.frame().poses) === JSON.stringify(b.frame().poses);
      });
      check(same, 'both views must start from the same seeded scene');
      await page.click('#step');
      await page.waitForFunction(() => window.istar.panels.every((p) => p.player.reports.length > 0), null, { timeout: 180000 });
      await page.screenshot({ path: path.join(ART, 'side-by-side.png'), fullPage: true });
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { views };
    } finally { await b.close(); }
  },

  async first_view_starts_before_the_second_views_weights(server) {
    // The first view's episode can start as soon as its weights are in; the second view's
    // weights are fetched after that (held back here until the test lets them through), the
    // view says it waits for them, and starts, on the same scene, when they arrive.
    const b = await launch({ webgpu: false });
    try {
      const { page, problems } = await open(b.ctx, 'about:blank');
      let release;
      const held = new Promise((r) => { release = r; });
      const order = [];
      page.on('request', (r) => { if (r.url().includes('/weights/') && r.method() === 'GET') order.push(new URL(r.url()).pathname); });
      await page.route('**/weights/goal-small.istar', async (route) => {
        if (route.request().method() !== 'GET') return route.continue();
        await held;
        return route.continue();
      });
      await page.goto(`${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=istar&compare=goal`);
      await waitReady(page, { firstView: true });
      await page.waitForTimeout(500);
      const before = await page.evaluate(() => ({
        first: !!window.istar.panels[0]?.player.episode, second: !!window.istar.panels[1]?.player.episode,
        waiting: document.querySelectorAll('.view')[1]?.querySelector('.subprompt').textContent, messages: document.getElementById('messages').textContent,
      }));
      check(before.first && !before.second, `the first view starts while the second's weights are held back: ${JSON.stringify(before)}`);
      check(/loading the weights of goal only/.test(before.waiting) && /loading the weights of goal only/.test(before.messages), `the second view says it waits for its weights: ${JSON.stringify(before)}`);
      check(order[0]?.endsWith('/istar-small.istar'), `the first view's weights are fetched first: ${order.join(', ')}`);
      // The first view plays meanwhile; the second joins it when its weights are in.
      await page.click('#play');
      release();
      await page.waitForFunction(() => !!window.istar.panels[1]?.player.episode, null, { timeout: 60000 });
      await page.evaluate(() => window.istar.idle());
      const after = await page.evaluate(() => {
        const [a, c] = window.istar.panels.map((p) => p.player);
        return { playing: c.playing, same: a.episode.prompt() === c.episode.prompt(), messages: document.getElementById('messages').textContent,
          title: document.querySelectorAll('.view')[1].querySelector('.view-title').textContent };
      });
      check(after.same && after.playing, `the second view starts on the same scene and plays as the first does: ${JSON.stringify(after)}`);
      check(!/loading the weights/.test(after.messages), `the loading message goes once the weights are in: ${after.messages}`);
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { fetched: order, second_view: after.title };
    } finally { await b.close(); }
  },

  async idle_page_draws_nothing(server) {
    // Nothing is drawn while nothing moves; playing draws again.
    const b = await launch({ webgpu: false });
    try {
      const { page, problems } = await open(b.ctx, `${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=expert&compare=`);
      await waitReady(page);
      const draws = () => page.evaluate(() => window.istar.panels[0].player.view.draws);
      await page.waitForTimeout(500);
      const d0 = await draws();
      await page.waitForTimeout(1500);
      const d1 = await draws();
      check(d1 === d0, `a paused page must not redraw: ${d1 - d0} draws in 1.5 s`);
      await page.click('#play');
      await page.waitForTimeout(1500);
      const d2 = await draws();
      check(d2 >= d1 + 3, `a playing page must draw: ${d2 - d1} draws in 1.5 s`);
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { paused_draws: d1 - d0, playing_draws: d2 - d1 };
    } finally { await b.close(); }
  },

  async narrow_window(server) {
    // A phone-sized window: the page fits its width (no sideways scrolling).
    const b = await launch({ webgpu: false });
    try {
      const { page, problems } = await open(b.ctx, 'about:blank');
      await page.setViewportSize({ width: 390, height: 844 });
      await page.goto(`${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=expert&compare=goal`);
      await waitReady(page);
      await page.click('#step');
      await page.waitForFunction(() => window.istar.panels.every((p) => p.player.reports.length > 0), null, { timeout: 120000 });
      const width = await page.evaluate(() => document.documentElement.scrollWidth);
      await page.screenshot({ path: path.join(ART, 'narrow-window.png'), fullPage: true });
      check(width <= 390, `at a 390 px window the page must not scroll sideways: it is ${width} px wide`);
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { scroll_width: width };
    } finally { await b.close(); }
  },

  async controls_never_keep_a_stale_episode(server) {
    // Task, lid, seed and prompt changed in all 24 orders (the scripted expert, one view): after
    // every change the view's episode is the one the controls describe (the same first frame as
    // a fresh episode of their task, lid and seed; the prompt the box shows), a task change brings
    // the new task's own prompt, a task that fixes the lid disables the box with the reason, a
    // seed that is not a whole number of 0 or more is refused in plain words, and no message is
    // a deserialiser's.
    const b = await launch({ webgpu: false });
    try {
      const { page, problems } = await open(b.ctx, `${server.url}/index.html?task=place&lid=closed&seed=500000&method=expert&compare=`);
      await waitReady(page);
      const tasks = await page.$$eval('#task option', (os) => os.map((o) => o.value));
      const perms = (xs) => (xs.length <= 1 ? [xs] : xs.flatMap((x, i) => perms([...xs.slice(0, i), ...xs.slice(i + 1)]).map((p) => [x, ...p])));
      // A paraphrase of a task's own prompt, as a visitor might type it.
      const paraphrase = (p) => p.replace(/^put /, 'place ').replace(/ into the container/g, ' in the box').replace(/^stack /, 'pile ')
        .replace(/^pour the liquid from /, 'pour ').replace(/^open the lid$/, 'open the box').replace(/^close the lid$/, 'shut the box');
      const seen = { changes: 0, refused_seeds: 0, fixed_lid: 0, paraphrases: 0, prompt_kept_out: 0 };
      let k = 0;
      const changeSeed = async (value) => { await page.fill('#seed', value); await page.dispatchEvent('#seed', 'change'); };
      for (const order of perms(['task', 'lid', 'seed', 'prompt'])) {
        for (const change of order) {
          k += 1;
          let typed = null;
          if (change === 'task') {
            const current = await page.inputValue('#task');
            const others = tasks.filter((t) => t !== current);
            await page.selectOption('#task', others[k % others.length]);
          } else if (change === 'lid') {
            if (await page.isDisabled('#lid')) {
              seen.fixed_lid += 1;
              const note = await page.textContent('#lid-note');
              check(/lid/.test(note), `a disabled lid box says why: "${note}"`);
            } else {
              const cur = await page.inputValue('#lid');
              await page.selectOption('#lid', cur === 'open' ? 'closed' : 'open');
            }
          } else if (change === 'seed') {
            if (k % 3 === 0) {
              const bad = ['-5', '1.5', 'abc', ''][k % 4];
              await changeSeed(bad);
              await page.evaluate(() => window.istar.idle());
              const msg = await page.textContent('#messages');
              check(/whole number of 0 or more/.test(msg), `seed "${bad}" must be refused in plain words: "${msg}"`);
              seen.refused_seeds += 1;
            }
            await changeSeed(String(500000 + (k % 7)));
          } else {
            const own = await page.evaluate(async () => { await window.istar.idle(); return window.istar.panels[0].player.episode.prompt(); });
            typed = paraphrase(own);
            await page.fill('#prompt', typed);
            await page.press('#prompt', 'Enter');
          }
          const st = await page.evaluate(async () => {
            const s = window.istar;
            await s.idle();
            const ep = s.panels[0].player.episode;
            const $ = (id) => document.getElementById(id);
            const fresh = await s.rt.open({ task: $('task').value, lid: $('lid').value, seed: Number($('seed').value), method: 'expert' });
            const out = {
              same: JSON.stringify(fresh.frame().poses) === JSON.stringify(ep.frame().poses),
              own: fresh.prompt(), prompt: ep.prompt(), box: $('prompt').value.trim(), bad: $('prompt').classList.contains('bad'),
              messages: $('messages').textContent, objects: $('objects').textContent,
            };
            fresh.free();
            return out;
          });
          const where = `after ${change} (${order.join(', ')}; task ${await page.inputValue('#task')}, seed ${await page.inputValue('#seed')})`;
          check(st.same, `the view shows another scene than the controls describe, ${where}`);
          check(st.prompt === st.box, `the episode plays "${st.prompt}" while the box shows "${st.box}", ${where}`);
          check(!/serde|invalid type|floating point|expected u64|expected a/.test(st.messages), `a deserialiser's message, ${where}: ${st.messages}`);
          check(/objects in this scene/.test(st.objects), `the scene's objects are listed, ${where}`);
          if (change === 'task') check(st.prompt === st.own, `a task change plays the new task's own prompt ("${st.own}"), not "${st.prompt}", ${where}`);
          if (typed !== null) {
            check(!st.bad && st.prompt === typed, `the paraphrase "${typed}" must play (it plays "${st.prompt}"), ${where}: ${st.messages}`);
            seen.paraphrases += 1;
          }
          if (change === 'seed' && st.prompt === st.own && /does not fit this scene/.test(st.messages)) seen.prompt_kept_out += 1;
          seen.changes += 1;
        }
      }
      // Clicking an object's name types it into the prompt box.
      await page.fill('#prompt', '');
      const name = await page.textContent('#objects .object-name');
      await page.click('#objects .object-name');
      check((await page.inputValue('#prompt')) === name, `clicking "${name}" types it into the prompt box`);
      check(seen.fixed_lid > 0 && seen.refused_seeds > 0, `the orders must meet a fixed lid and a refused seed: ${JSON.stringify(seen)}`);
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return seen;
    } finally { await b.close(); }
  },

  async random_clicks(server) {
    // 60 s of the controls clicked at random (a fixed seed; two views, models on the CPU): the
    // page keeps answering, with no page error. (On SwiftShader's WebGPU a query keeps the GPU
    // process, which also draws the page, busy for seconds, worker or not, so clicks time out.)
    const b = await launch({ webgpu: false });
    try {
      const { page, problems } = await open(b.ctx, `${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=istar&compare=goal`);
      await waitReady(page);
      let x = 20261221;
      const rand = (n) => { x = (x * 1103515245 + 12345) % 2147483648; return x % n; };
      const actions = [
        ['click', '#play'], ['click', '#pause'], ['click', '#step'], ['click', '#run'], ['click', '#run'],
        ['click', '#reset'], ['select', '#lid'], ['select', '#speed'], ['select', '#compare'], ['seed', '#seed'],
      ];
      const answers = (ms) => Promise.race([page.evaluate(() => true), new Promise((r) => setTimeout(() => r(false), ms))]);
      const done = [];
      const t0 = Date.now();
      while (Date.now() - t0 < 60000) {
        const [kind, sel] = actions[rand(actions.length)];
        done.push(`${kind} ${sel} at ${((Date.now() - t0) / 1000).toFixed(1)} s`);
        try {
          if (kind === 'click') await page.click(sel, { timeout: 10000 });
          else if (kind === 'select') {
            const values = await page.$$eval(`${sel} option`, (os) => os.map((o) => o.value));
            await page.selectOption(sel, values[rand(values.length)], { timeout: 10000 });
          } else await page.fill(sel, String(500000 + rand(20)), { timeout: 10000 }).then(() => page.dispatchEvent(sel, 'change'));
        } catch (e) {
          throw new Error(`${e.message.split('\n')[0]} after: ${done.slice(-6).join(', ')}`);
        }
        check(await answers(10000), `the page stopped answering after: ${done.slice(-5).join(', ')}`);
        await page.waitForTimeout(100 + rand(700));
      }
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { actions: done.length };
    } finally { await b.close(); }
  },

  async run_to_end_during_a_query(server) {
    // "Run to end" pressed twice while a policy query is running (WebGPU on SwiftShader takes
    // seconds a query) must neither spin nor start a second run, and pause must stop it.
    const b = await launch({ webgpu: true });
    try {
      const { page, problems } = await open(b.ctx, `${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=istar&compare=&backend=webgpu`);
      await waitReady(page);
      await page.click('#play');
      await page.waitForFunction(() => window.istar.panels[0].player.inflight !== null, null, { timeout: 60000 });
      await page.click('#run');
      await page.click('#run');
      const answers = (ms) => Promise.race([page.evaluate(() => true), new Promise((r) => setTimeout(() => r(false), ms))]);
      check(await answers(10000), 'the page stopped answering after "run to end" was pressed during a query');
      const one = await page.evaluate(() => { const p = window.istar.panels[0].player; return p.run !== null && p.runToEnd() === p.run; });
      check(one, 'pressing "run to end" again while it runs must not start a second run');
      await page.click('#pause');
      await page.waitForFunction(() => window.istar.panels[0].player.run === null, null, { timeout: 120000 });
      const after = await page.evaluate(() => { const p = window.istar.panels[0].player; return { done: p.episode.done(), queries: p.reports.length, playing: p.playing }; });
      check(!after.done && !after.playing, `pause must stop "run to end" before the episode ends: ${JSON.stringify(after)}`);
      check(await answers(5000), 'the page must answer after the run stopped');
      // Stepping goes on from there: the first step finishes the chunk the run left, the next
      // one queries the policy again.
      const steps = await page.evaluate(async () => {
        const p = window.istar.panels[0].player;
        await p.step();
        await p.step();
        return p.reports.length;
      });
      check(steps > after.queries, `stepping after the run stopped must query again: ${after.queries} queries before, ${steps} after`);
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { queries_before_pause: after.queries, queries_after_two_steps: steps };
    } finally { await b.close(); }
  },

  async drawing_goes_on_during_a_query(server) {
    // The model and the physics run in the page's worker, so a policy query never holds the
    // thread that draws. On the CPU backend (SwiftShader's WebGPU runs in the GPU process that
    // also draws the page's WebGL, so there nothing can draw while it computes; docs/results/web.md):
    // (1) with nothing playing, the page's thread answers a 0-delay timer throughout each query
    // (the longest gap, against the query's time; a query on the page's thread leaves one gap as
    // long as the query); (2) with iSTAR and the scripted expert playing at 1x, the animation
    // frames the page draws during iSTAR's queries are counted (a query on the page's thread
    // allows none); (3) on a page whose queries each hold the worker 300 ms
    // (`?slow_query_ms=300`, as a slow device), a visitor turning the other view's camera every
    // frame sees it redrawn during the queries (at least two frames over them), where a query on
    // the page's thread allows none.
    const b = await launch({ webgpu: false });
    try {
      const { page, problems } = await open(b.ctx, `${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=istar&compare=expert`);
      await waitReady(page);
      const r = await page.evaluate(async () => {
        const [model, expert] = window.istar.panels.map((p) => p.player);
        // (1) Timer gaps during queries, nothing playing.
        const answered = [];
        for (let i = 0; i < 8 && !model.episode.done(); i++) {
          if (!model.episode.needsQuery()) { await model.step(); continue; }
          let last = performance.now(), longest = 0, running = true;
          const beat = () => { const t = performance.now(); longest = Math.max(longest, t - last); last = t; if (running) setTimeout(beat, 0); };
          setTimeout(beat, 0);
          const t0 = performance.now();
          await model.query();
          const ms = performance.now() - t0;
          running = false;
          longest = Math.max(longest, performance.now() - last);
          answered.push({ query_ms: ms, longest_gap_ms: longest });
          await model.step();
        }
        // (2) Animation frames during queries, both views playing.
        const playing = { query_ms: 0, frames: 0, expert_draws: 0, queries: 0 };
        let inQuery = false;
        let running = true;
        const raf = () => { if (inQuery) playing.frames += 1; if (running) requestAnimationFrame(raf); };
        requestAnimationFrame(raf);
        model.play();
        expert.play();
        const wait = (f) => new Promise((res) => { const c = () => (f() ? res() : setTimeout(c, 1)); c(); });
        const t1 = performance.now();
        while (playing.queries < 12 && !model.episode.done() && !expert.episode.done() && performance.now() - t1 < 60000) {
          await wait(() => model.inflight !== null || model.episode.done() || expert.episode.done());
          if (!model.inflight) break;
          const t0 = performance.now(), d0 = expert.view.draws;
          inQuery = true;
          await model.inflight;
          inQuery = false;
          playing.query_ms += performance.now() - t0;
          playing.expert_draws += expert.view.draws - d0;
          playing.queries += 1;
        }
        running = false;
        model.pause();
        expert.pause();
        return { answered, playing };
      });
      const ratios = r.answered.map((q) => q.longest_gap_ms / q.query_ms).sort((x, y) => x - y);
      const median = ratios[Math.floor(ratios.length / 2)];
      check(r.answered.length >= 4, `at least four queries measured: ${JSON.stringify(r.answered)}`);
      check(median < 0.5, `the page's thread must answer during a query: the longest gap is ${(100 * median).toFixed(0)}% of the query's time (median over ${ratios.length}): ${JSON.stringify(r.answered)}`);
      const fps = (1000 * r.playing.frames) / r.playing.query_ms;
      // Reported, not asserted: SwiftShader's WebGL takes about as long to draw a frame as the
      // CPU takes for a query, so frames during queries are few either way.
      check(r.playing.queries >= 3, `at least three queries while playing: ${JSON.stringify(r.playing)}`);
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      // (3) A slow device: the other view's camera turned every frame during 300 ms queries.
      const slow = await open(b.ctx, `${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=istar&compare=expert&slow_query_ms=300`);
      await waitReady(slow.page);
      const turned = await slow.page.evaluate(async () => {
        const [model, expert] = window.istar.panels.map((p) => p.player);
        const out = { queries: 0, query_ms: 0, draws: 0, longest_query_ms: 0 };
        let inQuery = false, running = true;
        // What dragging the view does (view.js's pointermove): turn the camera and draw at once.
        const turn = () => {
          if (inQuery) { expert.view.orbit.yaw += 0.01; expert.view.placeCamera(); expert.view.render(); out.draws += 1; }
          if (running) requestAnimationFrame(turn);
        };
        requestAnimationFrame(turn);
        model.play();
        const wait = (f) => new Promise((res) => { const c = () => (f() ? res() : setTimeout(c, 1)); c(); });
        const t1 = performance.now();
        while (out.queries < 4 && !model.episode.done() && performance.now() - t1 < 60000) {
          await wait(() => model.inflight !== null || model.episode.done());
          if (!model.inflight) break;
          const t0 = performance.now();
          inQuery = true;
          await model.inflight;
          inQuery = false;
          const ms = performance.now() - t0;
          out.query_ms += ms;
          out.longest_query_ms = Math.max(out.longest_query_ms, ms);
          out.queries += 1;
        }
        running = false;
        model.pause();
        return out;
      });
      // (The page sees a query start when its poll notices it, a little after the worker did.)
      check(turned.queries >= 3 && turned.query_ms >= 250 * turned.queries,
        `at least three queries of about 300 ms on the slowed page: ${JSON.stringify(turned)}`);
      // Two frames at least: a query on the page's thread would allow no animation frame in
      // any of them (measured here: 14 frames during four 300 ms queries, 11.6 a second, with the
      // machine otherwise quiet; 4, 3.3 a second, with every core busy training).
      check(turned.draws >= 2,
        `the page must draw while the worker computes: ${turned.draws} frames during ${turned.queries} queries of ${turned.query_ms.toFixed(0)} ms in all`);
      check(slow.problems.length === 0, `page errors on the slowed page: ${slow.problems.join(' | ')}`);
      return { answered: r.answered, gap_to_query_median: median, playing: { ...r.playing, frames_per_second_during_queries: fps },
        slowed: { ...turned, frames_per_second_during_queries: (1000 * turned.draws) / turned.query_ms } };
    } finally { await b.close(); }
  },

  async widgets(server) {
    const b = await launch({ webgpu: true });
    try {
      const { page, problems } = await open(b.ctx, `${server.url}/embed.html`);
      await page.waitForFunction(() => [...document.querySelectorAll('istar-demo')].every((w) => w.dataset.ready || w.dataset.error),
        null, { timeout: 180000, polling: 200 });
      const states = await page.$$eval('istar-demo', (ws) => ws.map((w) => ({ id: w.id, ready: w.dataset.ready, error: w.dataset.error })));
      check(states.length === 2, `embed.html must hold two widgets, has ${states.length}`);
      for (const s of states) check(s.ready === '1', `widget ${s.id} did not start: ${s.error}`);
      // Both step on (three more policy queries and chunks each), independently, from one
      // shared runtime. Not to the end: on SwiftShader an iSTAR query takes seconds.
      const summaries = await page.evaluate(() => Promise.all([...document.querySelectorAll('istar-demo')]
        .filter((w) => w.dataset.ready).map(async (w) => {
          w.player.pause();
          const idle = async () => { while (w.player.busy) await new Promise((r) => setTimeout(r, 50)); };
          await idle();
          const before = w.player.reports.length;
          // (A step first finishes the chunk autoplay was in, without a query.)
          for (let i = 0; i < 6 && w.player.reports.length - before < 3 && !w.player.failed; i++) { await w.player.step(); await idle(); }
          const s = { method: w.getAttribute('method'), queries: w.player.reports.length - before, failed: w.player.failed };
          return { id: w.id, s };
        })));
      await page.screenshot({ path: path.join(ART, 'embed-two-widgets.png'), fullPage: true });
      check(summaries.length === 2 && summaries.every((x) => x.s.queries === 3 && !x.s.failed), `both widgets must step on their own: ${JSON.stringify(summaries)}`);
      const canvases = await page.$$eval('istar-demo', (ws) => ws.map((w) => !!w.shadowRoot.querySelector('canvas')));
      check(canvases.every(Boolean), 'each widget draws its own view');
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { widgets: summaries.map((x) => ({ id: x.id, method: x.s.method, queries: x.s.queries })) };
    } finally { await b.close(); }
  },

  // The npm package, installed into a blank site outside www/ and served from there: the widget
  // plays an episode to its end with nothing of this repository's layout (every file it fetches
  // is the site's page or comes from the installed package).
  async packaged_widget() {
    const site = fs.mkdtempSync(path.join(os.tmpdir(), 'istar-site-'));
    const b = await launch({ webgpu: false });
    let server = null;
    try {
      fs.writeFileSync(path.join(site, 'package.json'), JSON.stringify({ name: 'a-project-site', private: true }));
      execFileSync('npm', ['install', '--offline', '--no-audit', '--no-fund', '--loglevel=error', path.resolve(process.env.ISTAR_PACKAGE)],
        { cwd: site, stdio: ['ignore', 'ignore', 'inherit'] });
      fs.writeFileSync(path.join(site, 'index.html'), `<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>A project site</title>
<script type="module" src="node_modules/istar-web/istar-demo.js"></script></head>
<body><h1>Our robot</h1><istar-demo task="place" lid="closed" method="istar" seed="${SEED}"></istar-demo></body></html>`);
      server = await serve({ root: site });
      const fetched = [];
      b.ctx.on('request', (r) => { if (r.url().startsWith(server.url)) fetched.push(new URL(r.url()).pathname); });
      const { page, problems } = await open(b.ctx, `${server.url}/index.html`);
      await page.waitForFunction(() => { const w = document.querySelector('istar-demo'); return w?.dataset.ready || w?.dataset.error; },
        null, { timeout: 180000, polling: 200 });
      const error = await page.$eval('istar-demo', (w) => w.dataset.error ?? null);
      check(!error, `the packaged widget did not start: ${error}`);
      const s = await page.$eval('istar-demo', (w) => w.runToEnd());
      check(s && s.method === 'istar' && s.seed === SEED && s.chunks > 0, `the packaged widget must play an iSTAR episode to its end: ${JSON.stringify(s)}`);
      check(s.ended !== 'policy_error' && s.backend === 'cpu', `ended ${s.ended} on ${s.backend}: ${s.error}`);
      // The scene the page's own tests solve with the same weights (placeEpisode).
      check(s.success, `the packaged iSTAR must solve the default scene as the page does (ended: ${s.ended}, ${s.chunks} chunks)`);
      const shown = await page.$eval('istar-demo', (w) => ({ canvas: !!w.shadowRoot.querySelector('canvas'), result: w.shadowRoot.querySelector('.result').textContent }));
      check(shown.canvas && /solved/.test(shown.result), `the widget must draw and show its result: ${JSON.stringify(shown)}`);
      const outside = fetched.filter((p) => p !== '/index.html' && !p.startsWith('/node_modules/istar-web/'));
      check(outside.length === 0, `the widget fetched files outside its package: ${outside.join(', ')}`);
      check(fetched.some((p) => p.endsWith('/istar_web_bg.wasm')) && fetched.some((p) => p.endsWith('/weights/istar-small.istar')),
        `the wasm and the weights come from the package: ${fetched.join(', ')}`);
      await page.screenshot({ path: path.join(ART, 'packaged-widget.png'), fullPage: true });
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { chunks: s.chunks, success: s.success, files: fetched.length };
    } finally {
      await b.close();
      if (server) await server.close();
      fs.rmSync(site, { recursive: true, force: true });
    }
  },

  async bad_input(server) {
    const b = await launch({ webgpu: true });
    try {
      // Weights that fail to load: the istar file arrives corrupted.
      const { page, problems } = await open(b.ctx, 'about:blank');
      await page.route('**/weights/istar-small.istar', (r) => r.fulfill({ status: 200, body: Buffer.from('this is not a weight file') }));
      await page.route('**/weights/subs-small.istar', (r) => r.fulfill({ status: 404, body: 'gone' }));
      await page.goto(`${server.url}/index.html?task=place&lid=closed&seed=${SEED}&compare=`);
      await waitReady(page);
      let msg = await page.textContent('#messages');
      check(/weights 'istar' did not load/.test(msg), `a corrupted weight file must be reported; messages: "${msg}"`);
      check(/weights 'subs' did not load/.test(msg), `a missing weight file must be reported; messages: "${msg}"`);
      const methods = await page.$$eval('#method option', (os) => os.map((o) => o.value));
      check(!methods.includes('istar') && methods.includes('expert'), `methods after a failed load: ${methods}`);
      // A prompt with a word the models do not know: a visible message, nothing else changes.
      const before = await page.evaluate(() => window.istar.panels[0].player.episode.prompt());
      // The task's own prompt with its last word ("container") swapped for one no model knows.
      const words = before.split(' ');
      words[words.length - 1] = 'fridge';
      await page.fill('#prompt', words.join(' '));
      await page.press('#prompt', 'Enter');
      await page.evaluate(() => window.istar.idle());
      msg = await page.textContent('#messages');
      check(msg.includes(`unknown word 'fridge' at position ${words.length}`), `an unknown word must be named with its position; messages: "${msg}"`);
      const bad = await page.getAttribute('#prompt', 'class');
      check(/bad/.test(bad ?? ''), 'the prompt box is marked');
      const after = await page.evaluate(() => window.istar.panels[0].player.episode.prompt());
      check(after === before, `a refused prompt must leave the episode as it was (${before} → ${after})`);
      await page.screenshot({ path: path.join(ART, 'bad-input.png'), fullPage: true });
      // The page keeps working: the task's own prompt, one step.
      await page.fill('#prompt', '');
      await page.press('#prompt', 'Enter');
      await page.evaluate(() => window.istar.idle());
      await page.click('#step');
      await page.waitForFunction(() => window.istar.panels[0].player.reports.length > 0, null, { timeout: 120000 });
      const shown = await shownTimeline(page);
      check(shown.length > 0, 'after the errors a step still runs and shows in the timeline');
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { methods, timeline: shown };
    } finally { await b.close(); }
  },

  async backend_by_measurement(server) {
    // Left to itself the page passes over a software adapter (SwiftShader here) for the CPU and
    // says why in one sentence. An adapter that looks like hardware (SwiftShader's, renamed by
    // the test) has one warm query timed on each backend: the faster is used, the badge gives
    // both times, the choice is kept for the next visit, and "re-measure" times them again.
    const b = await launch({ webgpu: true });
    try {
      const { page, problems } = await open(b.ctx, `${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=istar&compare=`);
      await waitReady(page);
      let backend = await page.evaluate(() => window.istar.rt.backend);
      check(backend.backend === 'cpu' && /software renderer \(.*swiftshader.*\)/i.test(backend.reason), `a software adapter must lead to the CPU, with the reason: ${JSON.stringify(backend)}`);
      const build = await page.evaluate(() => window.istar.rt.build);
      check(build === 'pkg-cpu', `where WebGPU will not be used the small CPU-only build loads, not ${build}`);
      let text = await page.evaluate(() => document.body.innerText);
      check(text.split(backend.reason).length === 2, `the reason "${backend.reason}" must appear once on the page`);
      const software = backend.reason;

      const renamed = await b.ctx.newPage();
      renamed.on('pageerror', (e) => problems.push(`uncaught: ${e.message}`));
      await renamed.addInitScript(() => {
        if (!navigator.gpu) return;
        const ask = navigator.gpu.requestAdapter.bind(navigator.gpu);
        navigator.gpu.requestAdapter = async (o) => {
          const a = await ask(o);
          if (a) {
            Object.defineProperty(a, 'info', { value: { vendor: 'test-vendor', architecture: 'test', device: 'Test GPU 9000', description: 'a hardware adapter' } });
            Object.defineProperty(a, 'isFallbackAdapter', { value: false });
          }
          return a;
        };
      });
      await renamed.goto(`${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=istar&compare=`);
      await waitReady(renamed);
      backend = await renamed.evaluate(() => window.istar.rt.backend);
      const m = backend.measured;
      check(m && m.cpu_ms > 0 && m.webgpu_ms > 0, `a hardware adapter must be measured: ${JSON.stringify(backend)}`);
      check(backend.backend === (m.webgpu_ms < m.cpu_ms ? 'webgpu' : 'cpu'), `the faster backend is used: ${JSON.stringify(m)}`);
      const badge = await renamed.textContent('#status');
      check(/CPU [\d,]+ ms, WebGPU [\d,]+ ms: using (the CPU|WebGPU)/.test(badge), `the badge gives both times: "${badge}"`);
      const msgs = await renamed.textContent('#messages');
      check(!/WebGPU is not in use/.test(msgs), `a measured choice is not an error: "${msgs}"`);
      await renamed.click('#step');
      await renamed.waitForFunction(() => window.istar.panels[0].player.reports.length > 0, null, { timeout: 120000 });
      const title = await renamed.textContent('.view-title');
      check(title.includes(backend.backend === 'cpu' ? 'CPU' : 'WebGPU'), `the view runs on the chosen backend: "${title}"`);
      // The next visit uses the kept choice without timing again.
      await renamed.reload();
      await waitReady(renamed);
      const again = await renamed.evaluate(() => window.istar.rt.backend);
      check(again.cached && again.backend === backend.backend && /measured before/.test(again.reason), `the choice is kept: ${JSON.stringify(again)}`);
      const builds = await renamed.evaluate(() => window.istar.rt.build);
      check(builds === (again.backend === 'cpu' ? 'pkg-cpu' : 'pkg'), `a kept CPU choice loads the CPU-only build: ${builds}`);
      // "re-measure" forgets it and times both again.
      await Promise.all([renamed.waitForNavigation(), renamed.click('#remeasure')]);
      await waitReady(renamed);
      const fresh = await renamed.evaluate(() => window.istar.rt.backend);
      check(fresh.measured && !fresh.cached, `re-measure times both again: ${JSON.stringify(fresh)}`);
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { software, measured: { cpu_ms: m.cpu_ms, webgpu_ms: m.webgpu_ms, backend: backend.backend } };
    } finally { await b.close(); }
  },

  async no_adapter(server) {
    // WebGPU is there but yields no adapter (as on a machine whose GPU it cannot use):
    // the page says so and runs the model on the CPU.
    const b = await launch({ webgpu: true });
    try {
      const page = await b.ctx.newPage();
      const problems = [];
      page.on('pageerror', (e) => problems.push(`uncaught: ${e.message}`));
      await page.addInitScript(() => {
        if (navigator.gpu) navigator.gpu.requestAdapter = async () => null;
      });
      await page.goto(`${server.url}/index.html?task=place&lid=closed&seed=${SEED}&method=istar&compare=`);
      await waitReady(page);
      const backend = await page.evaluate(() => window.istar.rt.backend);
      check(backend.backend === 'cpu', `without an adapter the CPU runs the model, got ${backend.backend}`);
      const msg = await page.textContent('#messages');
      check(/WebGPU is not in use: no WebGPU adapter is available/.test(msg), `the reason is shown; messages: "${msg}"`);
      // In one short sentence, once on the page, not as wgpu's raw error.
      const text = await page.evaluate(() => document.body.innerText);
      check(text.split(backend.reason).length === 2, `the reason "${backend.reason}" must appear once on the page`);
      check(!/WgpuDevice|DefaultDevice/.test(text), 'the raw wgpu error must not be shown');
      await page.click('#step');
      await page.waitForFunction(() => window.istar.panels[0].player.reports.length > 0, null, { timeout: 120000 });
      // The model answered, on the CPU: its query carries the model's insight (the expert's has none).
      const first = await page.evaluate(() => window.istar.panels[0].player.reports[0]);
      check(first.insight && first.insight.subprompt, `the CPU model must answer the query with its read-back: ${JSON.stringify(first).slice(0, 300)}`);
      check(first.actions.length === 25, `a whole chunk of 25 actions, got ${first.actions.length}`);
      await page.screenshot({ path: path.join(ART, 'no-adapter.png'), fullPage: true });
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { backend: backend.backend, reason: backend.reason };
    } finally { await b.close(); }
  },

  async evaluation_mode(server) {
    // "play N validation seeds": the shipped iSTAR on lid-closed Place, headless on the CPU,
    // against `istar eval` on the same seeds and weights (tests/browser.rs writes its per-seed
    // results): the same horizon on every seed (the expert's chunks + 8, exactly: the simulator
    // is deterministic), the same outcome on at least four of the six seeds (the wasm CPU
    // backend rounds otherwise than the native AVX-512 kernels, ~1e-6 per query, and a closed
    // loop can amplify that into another outcome; the native rounding itself depends on the
    // machine: seed 500002 of the shipped iSTAR of 2026-12-22 failed natively and succeeded in
    // the page on the machine of that day, and on an AMD EPYC on 2026-12-24 seed 500004 did so
    // too, with the same page), and the count the page shows is the count of its episodes;
    // shown with the rate, its interval and the report's figure; the page keeps answering while
    // it runs. A page that broke the rule (another horizon, success counted otherwise) differs
    // on the horizon of every seed or on most outcomes.
    check(PARITY, 'ISTAR_PARITY is not set: tests/browser.rs writes the native reference');
    const ref = JSON.parse(fs.readFileSync(path.join(PARITY, 'eval.json'), 'utf8'));
    const n = ref.episodes.length;
    const b = await launch({ webgpu: false });
    try {
      const { page, problems } = await open(b.ctx, `${server.url}/index.html?task=place&lid=closed&method=istar&compare=&eval_seeds=${n}`);
      await waitReady(page);
      const expected = await page.textContent('#expected');
      check(/measured on place-lid-closed .*iSTAR \d+%/.test(expected), `the report's figures beside the task menu: "${expected}"`);
      await page.click('#evaluate');
      const answers = (ms) => Promise.race([page.evaluate(() => true), new Promise((r) => setTimeout(() => r(false), ms))]);
      await page.waitForFunction(() => document.querySelector('#evaluation .eval-row')?.textContent.match(/(\d+) of (\d+)/)?.[2] >= 1, null, { timeout: 120000 });
      check(await answers(2000), 'the page answers while the evaluation runs');
      await page.waitForFunction((n) => { const m = document.querySelector('#evaluation .eval-row')?.textContent.match(/(\d+) of (\d+)/); return m && Number(m[2]) === n; }, n, { timeout: 600000 });
      await page.waitForFunction(() => window.istar.evaluating === null, null, { timeout: 60000 });
      const row = await page.textContent('#evaluation .eval-row');
      const got = await page.evaluate(() => window.istar.lastEvaluation.rows[0].episodes);
      const differ = [];
      for (const [i, e] of ref.episodes.entries()) {
        const g = got[i];
        check(g && g.seed === e.seed && g.horizon === e.expert_chunks + 8, `seed ${e.seed}: istar eval's horizon ${e.expert_chunks + 8}, the page's ${JSON.stringify(g)}`);
        check(g.chunks <= g.horizon, `seed ${e.seed}: ${g.chunks} chunks past the horizon ${g.horizon}`);
        if (g.success !== e.success || (g.success && g.chunks !== e.chunks)) differ.push({ seed: e.seed, native: e, page: g });
      }
      check(differ.length <= 2, `the page and istar eval differ on ${differ.length} of ${n} seeds: ${JSON.stringify(differ)}`);
      const k = got.filter((e) => e.success).length;
      check(row.startsWith(`iSTAR: ${k} of ${n} solved`), `the page shows "${row}" for ${k} solved of ${n}`);
      check(/95% \[\d+%, \d+%\]/.test(row) && /the report: \d+%/.test(row), `the rate's interval and the report's figure: "${row}"`);
      await page.screenshot({ path: path.join(ART, 'evaluation-mode.png'), fullPage: true });
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { row, native: ref.episodes, got, differ };
    } finally { await b.close(); }
  },

  async parity(server) {
    check(PARITY, 'ISTAR_PARITY is not set: tests/browser.rs writes the native reference');
    const ref = JSON.parse(fs.readFileSync(path.join(PARITY, 'parity.json'), 'utf8'));
    const b = await launch({ webgpu: true });
    try {
      const { page, problems } = await open(b.ctx, `${server.url}/index.html?method=expert&compare=&backend=webgpu`);
      await waitReady(page);
      const out = [];
      for (const c of ref.cases) {
        const got = await page.evaluate(async (c) => {
          const bytes = new Uint8Array(await (await fetch(`/__test/${c.weights}`)).arrayBuffer());
          const w = window.istar.rt.wasm;
          await w.loadWeights(c.name, bytes);
          const res = {};
          for (const backend of ['webgpu', 'cpu']) res[backend] = await w.probe(c.name, c.variant, BigInt(c.seed), backend);
          return res;
        }, c);
        for (const backend of ['webgpu', 'cpu']) {
          const g = got[backend];
          // The same seeded scene gives the same model input (the simulator is deterministic).
          check(JSON.stringify(g.input.prompt) === JSON.stringify(c.input.prompt), `${c.name}: prompt tokens differ: ${JSON.stringify(g.input.prompt)} vs native ${JSON.stringify(c.input.prompt)}`);
          check(g.input.objects.length === c.input.objects.length, `${c.name}: ${g.input.objects.length} objects, native ${c.input.objects.length}`);
          const inDiff = Math.max(maxDiff(g.input.objects.flat(), c.input.objects.flat()), maxDiff(g.input.proprio, c.input.proprio));
          check(inDiff < 1e-5, `${c.name}: the browser's model input for ${c.variant} seed ${c.seed} differs from native by ${inDiff}`);
          let worst = 0;
          for (let t = 0; t < c.steps.length; t++) {
            for (const k of ['action', 'subprompt', 'attr_gate', 'order_gate', 'attention']) {
              check(g.steps[t][k].length === c.steps[t][k].length, `${c.name} ${backend} step ${t} ${k}: ${g.steps[t][k].length} values, native ${c.steps[t][k].length}`);
              worst = Math.max(worst, maxDiff(g.steps[t][k], c.steps[t][k]));
            }
          }
          check(worst <= 1e-3, `${c.name} on ${backend}: outputs differ from native by up to ${worst} (> 1e-3)`);
          out.push({ model: c.name, backend, max_abs_diff: worst, values: c.steps.reduce((n, s) => n + s.action.length + s.subprompt.length + s.attr_gate.length + s.order_gate.length + s.attention.length, 0) });
        }
      }
      check(problems.length === 0, `page errors: ${problems.join(' | ')}`);
      return { cases: out };
    } finally { await b.close(); }
  },
};

function maxDiff(a, b) {
  let m = 0;
  for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i]));
  return m;
}

const server = await serve({ extra: PARITY ?? undefined });
let failed = 0;
for (const [name, fn] of Object.entries(TESTS)) {
  if (only.length && !only.includes(name)) continue;
  if ((name === 'parity' || name === 'evaluation_mode') && !PARITY) { results.push({ name, skipped: 'ISTAR_PARITY not set' }); continue; }
  if (name === 'packaged_widget' && !process.env.ISTAR_PACKAGE) { results.push({ name, skipped: 'ISTAR_PACKAGE not set' }); continue; }
  const t0 = Date.now();
  try {
    const r = await fn(server);
    results.push({ name, ok: true, seconds: (Date.now() - t0) / 1000, ...r });
    console.error(`ok   ${name} (${((Date.now() - t0) / 1000).toFixed(1)} s)`);
  } catch (e) {
    failed += 1;
    results.push({ name, ok: false, error: e.message });
    console.error(`FAIL ${name}: ${e.message}`);
  }
}
await server.close();
fs.writeFileSync(path.join(ART, 'results.json'), JSON.stringify(results, null, 2));
console.log(JSON.stringify({ artifacts: ART, results }, null, 2));
process.exit(failed ? 1 : 0);
