// Shared by the browser tests and the benchmark: a static server for www/ on 127.0.0.1 and
// headless Chromium (/usr/bin/chromium, never a downloaded browser) with or without
// WebGPU (SwiftShader's, see ../shared/docs/TOOLCHAIN.md).
import http from 'node:http';
import fs from 'node:fs';
import path from 'node:path';
import os from 'node:os';
import { fileURLToPath } from 'node:url';
import { createRequire } from 'node:module';

export const ROOT = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
export const WWW = path.join(ROOT, 'www');
const require = createRequire(path.join(WWW, 'package.json'));
const { chromium } = require('playwright-core');

const TYPES = { '.html': 'text/html; charset=utf-8', '.js': 'text/javascript', '.mjs': 'text/javascript', '.css': 'text/css',
  '.wasm': 'application/wasm', '.json': 'application/json', '.png': 'image/png' };

/**
 * Serves www/ (or the folder `root`) and, under /__test/, the folder `extra` (test inputs).
 * Resolves to { url, close }.
 */
export function serve({ extra, root = WWW } = {}) {
  const server = http.createServer((req, res) => {
    const u = decodeURIComponent(new URL(req.url, 'http://x').pathname);
    let base = root, rel = u;
    if (extra && u.startsWith('/__test/')) { base = extra; rel = u.slice('/__test'.length); }
    let file = path.join(base, path.normalize(rel));
    if (!file.startsWith(base)) { res.writeHead(403).end(); return; }
    if (fs.existsSync(file) && fs.statSync(file).isDirectory()) file = path.join(file, 'index.html');
    fs.readFile(file, (err, body) => {
      if (err) { res.writeHead(404, { 'content-type': 'text/plain' }).end(`not found: ${u}\n`); return; }
      res.writeHead(200, { 'content-type': TYPES[path.extname(file)] ?? 'application/octet-stream', 'cache-control': 'no-cache' });
      res.end(body);
    });
  });
  return new Promise((resolve) => server.listen(0, '127.0.0.1', () => {
    const { port } = server.address();
    resolve({ url: `http://127.0.0.1:${port}`, close: () => new Promise((r) => server.close(r)) });
  }));
}

const BASE_FLAGS = ['--headless=new', '--no-sandbox', '--no-first-run', '--disable-background-networking',
  '--disable-component-update', '--disable-sync', '--disable-quic', '--disable-dev-shm-usage'];
const WEBGPU_FLAGS = ['--enable-unsafe-webgpu', '--enable-features=Vulkan', '--use-vulkan=swiftshader',
  '--use-webgpu-adapter=swiftshader', '--use-angle=swiftshader'];
const NO_WEBGPU_FLAGS = ['--disable-features=WebGPU', '--use-angle=swiftshader'];

export const CHROMIUM = process.env.ISTAR_CHROMIUM ?? '/usr/bin/chromium';

/** Launches Chromium; `webgpu: false` turns WebGPU off (the CPU fallback path). */
export async function launch({ webgpu = true, extraArgs = [] } = {}) {
  if (!fs.existsSync(CHROMIUM)) throw new Error(`no Chromium at ${CHROMIUM}: run bash scripts/setup.sh`);
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'istar-chromium-'));
  const args = [...BASE_FLAGS, ...(webgpu ? WEBGPU_FLAGS : NO_WEBGPU_FLAGS), ...extraArgs];
  const ctx = await chromium.launchPersistentContext(dir, {
    executablePath: CHROMIUM, headless: true, args, viewport: { width: 1400, height: 1000 },
  });
  const close = async () => { await ctx.close(); fs.rmSync(dir, { recursive: true, force: true }); };
  return { ctx, close };
}

/** Opens a page, collecting console errors and uncaught exceptions. */
export async function open(ctx, url) {
  const page = await ctx.newPage();
  const problems = [];
  page.on('pageerror', (e) => problems.push(`uncaught: ${e.message}`));
  // A failed request is a problem unless it is a weight file (whose absence the page reports).
  page.on('console', (m) => { if (m.type() === 'error' && !/Failed to load resource/.test(m.text())) problems.push(`console: ${m.text()}`); });
  page.on('response', (r) => { if (r.status() >= 400 && !r.url().includes('/weights/')) problems.push(`HTTP ${r.status()}: ${r.url()}`); });
  await page.goto(url);
  return { page, problems };
}

/**
 * Waits until the page is ready: its first view can start (`firstView: true`, what a visitor
 * waits for), or (the default) every view shows its episode, the second view's weights in too.
 */
export async function waitReady(page, { timeout = 180000, firstView = false } = {}) {
  await page.waitForFunction(() => document.documentElement.dataset.ready, null, { timeout, polling: 200 });
  const ready = await page.evaluate(() => document.documentElement.dataset.ready);
  if (ready !== '1') throw new Error(`page did not start: ${await page.textContent('#messages')}`);
  if (!firstView) await page.evaluate(() => window.istar?.idle?.());
}
