// The panels beside a view: the subprompt timeline, the concept graph (nodes, attention edges,
// gate intensities), the latency / rate meter and the staged score card.
const SVG = 'http://www.w3.org/2000/svg';
const el = (tag, attrs = {}, text) => {
  const e = tag.startsWith('svg:') ? document.createElementNS(SVG, tag.slice(4)) : document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
};
const PALETTE = ['#2f7ed8', '#e4572e', '#29a36a', '#a05cd5', '#f2a541', '#17becf', '#8c564b'];

/** The subprompt timeline: one segment per run of queries with the same subtask. */
export class Timeline {
  constructor(root) {
    this.root = root;
    this.colours = new Map();
    this.clear();
  }
  clear() {
    this.entries = [];
    this.root.replaceChildren(el('div', { class: 'muted' }, 'no queries yet'));
  }
  colour(text) {
    if (!this.colours.has(text)) this.colours.set(text, PALETTE[this.colours.size % PALETTE.length]);
    return this.colours.get(text);
  }
  /** Runs of equal text: [{text, from, to, similarity}]. */
  segments() {
    const out = [];
    for (const e of this.entries) {
      const text = e.text ?? '(no subprompt: this method does not infer one)';
      const last = out[out.length - 1];
      if (last && last.text === text) { last.to = e.query; last.sims.push(e.similarity); }
      else out.push({ text, from: e.query, to: e.query, sims: [e.similarity] });
    }
    return out;
  }
  add(entry) {
    this.entries.push(entry);
    const segs = this.segments();
    const total = Math.max(1, this.entries.length);
    const bar = el('div', { class: 'tl-bar' });
    const list = el('ol', { class: 'tl-list' });
    for (const s of segs) {
      const n = s.to - s.from + 1;
      const c = this.colour(s.text);
      const seg = el('div', { class: 'tl-seg', title: s.text, style: `flex:${n};background:${c}` });
      bar.append(seg);
      const sims = s.sims.filter((x) => x !== null && x !== undefined);
      const sim = sims.length ? ` · sim ${(sims.reduce((a, b) => a + b, 0) / sims.length).toFixed(2)}` : '';
      const li = el('li', { 'data-subtask': s.text });
      li.append(el('span', { class: 'chip', style: `background:${c}` }), el('span', {}, ` ${s.text}`),
        el('span', { class: 'muted' }, ` — queries ${s.from}–${s.to}${sim}`));
      list.append(li);
    }
    this.root.replaceChildren(bar, list, el('div', { class: 'muted small' }, `${total} queries (1 s of actions each)`));
  }
}

/** The concept graph: nodes on a circle, fill = attribute gate, ring = order gate, edges = attention. */
export class ConceptGraph {
  constructor(root) { this.root = root; this.clear(); }
  clear(note = 'the graph appears with the first query') {
    this.root.replaceChildren(el('div', { class: 'muted' }, note));
  }
  show(insight) {
    if (!insight || !insight.attention || !insight.attention.length) {
      this.clear('this method has no concept graph (no attribute/order gates, no relational attention)');
      return;
    }
    const W = 300, H = 250, cx = W / 2, cy = H / 2 + 4, R = 88;
    const n = insight.nodes.length;
    const svg = el('svg:svg', { viewBox: `0 0 ${W} ${H}`, class: 'graph' });
    const pos = insight.nodes.map((_, i) => {
      const a = -Math.PI / 2 + (2 * Math.PI * i) / n;
      return [cx + R * Math.cos(a), cy + R * Math.sin(a)];
    });
    const A = insight.attention;
    const edges = [];
    for (let i = 0; i < n; i++) for (let j = 0; j < n; j++) if (i !== j) edges.push([A[i][j], i, j]);
    edges.sort((a, b) => b[0] - a[0]);
    const maxW = edges.length ? edges[0][0] : 1;
    for (const [w, i, j] of edges.slice(0, 3 * n)) {
      const [x1, y1] = pos[i], [x2, y2] = pos[j];
      svg.append(el('svg:line', { x1, y1, x2, y2, stroke: '#2f7ed8', 'stroke-width': (0.5 + 4 * w / maxW).toFixed(2),
        'stroke-opacity': (0.15 + 0.75 * w / maxW).toFixed(2) }));
    }
    const norm = (v) => {
      if (!v || !v.length) return () => 0.5;
      const lo = Math.min(...v), hi = Math.max(...v);
      return (i) => (hi - lo < 1e-6 ? 0.5 : (v[i] - lo) / (hi - lo));
    };
    const attr = norm(insight.attribute_gate), order = norm(insight.order_gate);
    const self = insight.nodes.map((_, i) => A[i][i]);
    insight.nodes.forEach((label, i) => {
      const [x, y] = pos[i];
      const g = el('svg:g', { class: 'node', 'data-node': label });
      g.append(el('svg:circle', { cx: x, cy: y, r: 13, fill: `rgba(228,87,46,${(0.15 + 0.85 * attr(i)).toFixed(2)})`,
        stroke: `rgba(41,163,106,${(0.2 + 0.8 * order(i)).toFixed(2)})`, 'stroke-width': 4 }));
      const short = label.replace(/^the /, '');
      g.append(el('svg:text', { x, y: y + (y < cy ? -19 : 27), 'text-anchor': 'middle', class: 'node-label' }, short));
      g.append(el('svg:title', {}, `${label}\nattribute gate ${insight.attribute_gate[i]?.toFixed(3)}\norder gate ${insight.order_gate[i]?.toFixed(3)}\nself-attention ${self[i].toFixed(3)}`));
      svg.append(g);
    });
    const legend = el('div', { class: 'muted small' },
      'fill: attribute gate (eq. 2) · ring: order gate (eq. 4) · edges: attention (eq. 6), heads averaged');
    this.root.replaceChildren(svg, legend);
  }
}

/** Policy latency (per query) and the rates it allows, plus the drawing frame rate. */
export class Meter {
  constructor(root) { this.root = root; this.lat = []; this.fps = 0; this.render(); }
  clear() { this.lat = []; this.render(); }
  add(ms) { this.lat.push(ms); this.render(); }
  setFps(fps) { this.fps = fps; this.render(); }
  render() {
    const last = this.lat[this.lat.length - 1];
    const steady = this.lat.length > 1 ? this.lat.slice(1) : this.lat;
    const mean = steady.length ? steady.reduce((a, b) => a + b, 0) / steady.length : undefined;
    const f = (x, d = 1) => (x === undefined ? '—' : x.toFixed(d));
    this.root.innerHTML = '';
    const rows = [
      ['policy latency (last)', `${f(last)} ms`],
      ['policy latency (mean, after the first)', `${f(mean)} ms`],
      ['query rate it allows', mean ? `${f(1000 / mean)} Hz (needs 1 Hz: one 25-action chunk per second)` : '—'],
      ['drawing', `${f(this.fps, 0)} frames/s`],
    ];
    const t = el('table', { class: 'kv' });
    for (const [k, v] of rows) { const tr = el('tr'); tr.append(el('th', {}, k), el('td', {}, v)); t.append(tr); }
    this.root.append(t);
  }
}

/** The staged score card of a finished episode. */
export function scoreCard(root, s) {
  if (!s) { root.replaceChildren(el('div', { class: 'muted' }, 'the score card appears when the episode ends')); return; }
  const names = ['reach / nest', 'grasp / transport', 'reasoning branch', 'placement'];
  const max = [20, 20, 30, 30];
  const card = el('div', { class: `card ${s.success ? 'ok' : 'fail'}`, 'data-success': String(s.success) });
  card.append(el('div', { class: 'verdict' }, s.success ? '✓ success' : '✗ not solved'));
  if (s.staged) {
    const t = el('table', { class: 'kv' });
    names.forEach((n, i) => { const tr = el('tr'); tr.append(el('th', {}, n), el('td', {}, `${s.stages[i]} / ${max[i]}`)); t.append(tr); });
    const tr = el('tr', { class: 'total' }); tr.append(el('th', {}, 'staged score'), el('td', {}, `${s.score} / 100`)); t.append(tr);
    card.append(t);
  }
  card.append(el('div', { class: 'muted small' },
    `${s.chunks} queries · ${(s.ticks / 125).toFixed(1)} s simulated · redundant lid opens ${s.redundant_opens} · IK misses ${s.ik_failures}`));
  root.replaceChildren(card);
}
