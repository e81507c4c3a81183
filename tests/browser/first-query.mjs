// Opens the page at URL in headless Chromium as a visitor would (the page's own choices) and
// waits until the first view can start and one step of it (a policy query and its chunk) has
// run; prints { ready_ms, first_query_ms, build, backend, subprompt } as JSON. Used by
// scripts/time-to-page.sh.
//   node tests/browser/first-query.mjs URL
import { launch, open, waitReady } from './harness.mjs';

const url = process.argv[2];
if (!url) { console.error('usage: node tests/browser/first-query.mjs URL'); process.exit(2); }
const b = await launch({ webgpu: true });
try {
  const t0 = Date.now();
  const { page } = await open(b.ctx, url);
  await waitReady(page, { firstView: true });
  const ready = Date.now() - t0;
  await page.click('#step');
  await page.waitForFunction(() => window.istar.panels[0].player.reports.length > 0, null, { timeout: 120000 });
  const r = await page.evaluate(() => ({ build: window.istar.rt.build, backend: window.istar.rt.backend.backend,
    method: window.istar.panels[0].method, subprompt: window.istar.panels[0].player.reports[0].insight?.subprompt ?? null }));
  console.log(JSON.stringify({ ready_ms: ready, first_query_ms: Date.now() - t0, ...r }));
} finally { await b.close(); }
