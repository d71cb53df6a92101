// The dashboard: launch runs, follow them live, their modes, score jobs, the proxy banner.
// Every string that comes from a user or from data is put in the page as text (textContent, or an
// attribute set with setAttribute), never parsed as HTML.
'use strict';

const COLORS = ['#1f77b4', '#d62728', '#2ca02c', '#9467bd', '#ff7f0e', '#8c564b', '#e377c2', '#17becf'];
const SVG = 'http://www.w3.org/2000/svg';
const series = {};   // run id -> {label, points: [an iteration's metrics]}
// The metrics the third chart can show (scalars of metrics.jsonl); a run that did not log one
// (older runs have no mechanism metrics) draws no line for it rather than zeros.
const METRICS = [
  ['ln_actions', 'mean ln |A(s)| of visited states'],
  ['ln_actions_add_node', 'mean ln |A(s)| where AddNode was taken'],
  ['ln_actions_set_edge', 'mean ln |A(s)| where SetEdgeAttr was taken'],
  ['ln_actions_stop', 'mean ln |A(s)| where Stop was taken'],
  ['entropy', 'policy entropy per state (nats)'],
  ['entropy_ratio', 'entropy / ln |A(s)|'],
  ['mean_frags', 'fragments per molecule'],
  ['unique_molecules', 'unique molecules so far'],
  ['reward_mean', 'mean reward'],
  ['reward_max', 'max reward'],
  ['batch_similarity', 'batch Tanimoto similarity'],
  ['loss', 'loss'],
  ['log_z', 'log Z (TB)'],
];
let lastPanel = 0;

const $ = id => document.getElementById(id);

/** An element with attributes and children (strings become text nodes). */
function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  for (const c of children) e.append(c);
  return e;
}

function svg(tag, attrs = {}, text) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function method(r) {
  const c = r.config;
  const alpha = c.algo === 'tb' ? '' : ` α=${c.alpha}`;
  return `${c.algo}${c.decoupled ? ' decoupled' : ''}${alpha}`;
}
function label(r) { return `#${r.id} ${r.name ? r.name + ' · ' : ''}${method(r)}`; }
function token() { return document.querySelector('#launch [name=token]').value; }
function headers(type = 'application/json') {
  const h = {'Content-Type': type};
  if (token()) h.Authorization = 'Bearer ' + token();
  return h;
}
async function errorText(r) {
  try { const j = await r.json(); return `${j.error}: ${j.detail}`; } catch { return `HTTP ${r.status}`; }
}

async function refreshHealth() {
  const h = await (await fetch('/api/health')).json();
  const missing = h.proxy.status === 'missing';
  $('proxy-banner').hidden = !missing;
  $('proxy-reason').textContent = missing ? `(${h.proxy.reason})` : '';
}

async function refreshRuns() {
  const runs = await (await fetch('/api/runs')).json();
  const body = document.querySelector('#runs tbody');
  body.replaceChildren();
  for (const r of runs) {
    series[r.id] = series[r.id] || {points: []};
    series[r.id].label = label(r);
    const s = series[r.id], last = s.points[s.points.length - 1] || {};
    const tags = r.tags.map(t => el('span', {class: 'tag'}, t));
    const actions = el('td');
    if (r.status === 'queued' || r.status === 'running') actions.append(el('button', {'data-stop': r.id}, 'stop'), ' ');
    actions.append(el('button', {'data-modes': r.id}, 'modes'));
    body.append(el('tr', {},
      el('td', {}, String(r.id)),
      el('td', {}, r.name || '', ...tags),
      el('td', {}, method(r)),
      el('td', {class: 'status'}, r.status),
      el('td', {}, `${r.step}/${r.steps}`),
      el('td', {}, typeof last.reward_median === 'number' ? last.reward_median.toFixed(3) : ''),
      el('td', {}, typeof last.modes === 'number' ? String(last.modes) : ''),
      actions));
  }
}

/** Every run's progress on one connection (GET /api/events: status and metrics, no molecules),
 * so that the page holds one stream however many runs there are; the browser resumes it with
 * Last-Event-ID after a drop. */
function followAll() {
  const es = new EventSource('/api/events');
  let pending = null;
  es.addEventListener('metrics', e => {
    const m = JSON.parse(e.data);
    (series[m.run] = series[m.run] || {label: `#${m.run}`, points: []}).points.push(m);
    scheduleDraw();
    // The molecules panel of the run on display follows it (at most once a second).
    if ($('modes-run').textContent === String(m.run) && Date.now() - lastPanel > 1000) { lastPanel = Date.now(); showModes(m.run); }
  });
  // Status changes refresh the table once, however many arrive together (a replayed history).
  es.addEventListener('status', () => { if (!pending) pending = setTimeout(() => { pending = null; refreshRuns(); }, 300); });
}

/** One redraw per frame, however many events came in it (a replayed history is many). */
let drawQueued = false;
function scheduleDraw() {
  if (drawQueued) return;
  drawQueued = true;
  requestAnimationFrame(() => { drawQueued = false; draw(); });
}

function draw() {
  const ids = Object.keys(series).filter(id => series[id].points.length);
  $('legend').replaceChildren(...ids.map((id, i) => {
    const span = el('span', {}, `■ ${series[id].label}`);
    span.style.color = COLORS[i % COLORS.length];
    return span;
  }));
  for (const [svgId, key] of [['chart-reward', 'reward_median'], ['chart-modes', 'modes'], ['chart-metric', $('metric').value]]) {
    chart($(svgId), ids, key);
  }
}

/** One metric of every run against trajectories; points where the metric is absent are left out. */
function chart(target, ids, key) {
  const W = 460, H = 260, P = 35;
  const lines = ids.map(id => series[id].points
    .filter(p => typeof p[key] === 'number' && Number.isFinite(p[key]))
    .map(p => [p.trajectories, p[key]]));
  const all = lines.flat();
  if (!all.length) {
    target.replaceChildren(svg('text', {x: W / 2, y: H / 2, 'text-anchor': 'middle', 'font-size': 12}, 'no run has logged this metric'));
    return;
  }
  const xmax = Math.max(1, ...all.map(p => p[0]));
  const ymax = Math.max(...all.map(p => p[1]));
  const ymin = Math.min(0, ...all.map(p => p[1]));
  const span = ymax > ymin ? ymax - ymin : 1;
  const x = v => P + (W - 2 * P) * v / xmax, y = v => H - P - (H - 2 * P) * (v - ymin) / span;
  const integer = Number.isInteger(ymax) && Number.isInteger(ymin);
  const tick = v => integer ? String(v) : v.toFixed(2);
  const parts = [
    svg('line', {x1: P, y1: H - P, x2: W - P, y2: H - P, stroke: '#888'}),
    svg('line', {x1: P, y1: P, x2: P, y2: H - P, stroke: '#888'}),
    svg('text', {x: W - P, y: H - 10, 'text-anchor': 'end', 'font-size': 11}, String(xmax)),
    svg('text', {x: 5, y: P, 'font-size': 11}, tick(ymax)),
    svg('text', {x: 5, y: H - P, 'font-size': 11}, tick(ymin)),
  ];
  lines.forEach((line, i) => {
    if (!line.length) return;
    const pts = line.map(p => `${x(p[0]).toFixed(1)},${y(p[1]).toFixed(1)}`).join(' ');
    parts.push(svg('polyline', {fill: 'none', 'stroke-width': 2, stroke: COLORS[i % COLORS.length], points: pts}));
  });
  target.replaceChildren(...parts);
}

async function showModes(id) {
  $('modes-run').textContent = String(id);
  const modes = await (await fetch(`/api/runs/${id}/modes`)).json();
  const top = await (await fetch(`/api/runs/${id}/molecules?order=reward&limit=200`)).json();
  const seen = new Set();
  const best = top.filter(m => m.smiles && !seen.has(m.smiles) && seen.add(m.smiles)).slice(0, 8);
  // Until the run finds modes, its best distinct molecules so far.
  const items = modes.length ? modes : best.map(m => ({smiles: m.smiles, reward: m.reward, threshold: null}));
  $('modes-title').textContent = modes.length ? `${modes.length} modes` : 'No modes yet; best molecules';
  $('modes').replaceChildren(...items.filter(m => m.smiles).slice(0, 24).map(m => {
    const img = el('img', {alt: m.smiles, width: 240, height: 180, src: `/api/depict?smiles=${encodeURIComponent(m.smiles)}`});
    const note = `reward ${m.reward.toFixed(3)}${m.threshold !== null ? ` (mode ≥ ${m.threshold})` : ''}`;
    return el('div', {class: 'mode'}, img, el('br'), m.smiles, el('br'), note);
  }));
}

$('runs').addEventListener('click', async e => {
  const {stop, modes} = e.target.dataset;
  if (stop) {
    const r = await fetch(`/api/runs/${stop}/stop`, {method: 'POST', headers: headers()});
    if (!r.ok) $('launch-msg').textContent = await errorText(r);
    refreshRuns();
  }
  if (modes) showModes(modes);
});

// A number field taken as typed: empty or not a number is refused here, never sent as 0 or null.
function numberField(form, name) {
  const text = form.get(name).trim();
  const n = Number(text);
  if (text === '' || !Number.isFinite(n)) throw new Error(`${name} must be a number, got "${text}"`);
  return n;
}

$('launch').addEventListener('submit', async e => {
  e.preventDefault();
  const f = new FormData(e.target);
  let body;
  try {
    body = {algo: f.get('algo'), decoupled: f.get('decoupled') === 'on',
      steps: numberField(f, 'steps'), batch_size: numberField(f, 'batch_size'), seed: numberField(f, 'seed')};
    // Empty: the service's default α for the objective (PCL and SQL 1, decoupled 10).
    if (f.get('alpha').trim() !== '') body.alpha = numberField(f, 'alpha');
    if (f.get('mode_threshold').trim() !== '') body.mode_threshold = numberField(f, 'mode_threshold');
  } catch (err) {
    $('launch-msg').textContent = err.message;
    return;
  }
  if (f.get('name')) body.name = f.get('name');
  const tags = f.get('tags').split(',').filter(t => t.trim() !== '');
  if (tags.length) body.tags = tags;
  if (body.algo === 'tb') { delete body.decoupled; delete body.alpha; }
  const r = await fetch('/api/runs', {method: 'POST', headers: headers(), body: JSON.stringify(body)});
  if (!r.ok) { $('launch-msg').textContent = await errorText(r); return; }
  const j = await r.json();
  $('launch-msg').textContent = `run ${j.id} launched`;
  refreshRuns();
  showModes(j.id);
});

$('job').addEventListener('submit', async e => {
  e.preventDefault();
  // Each non-empty line is one SMILES, exactly as typed.
  const smiles = new FormData(e.target).get('smiles').split('\n').filter(s => s !== '');
  const r = await fetch('/api/jobs', {method: 'POST', headers: headers(), body: JSON.stringify({kind: 'score', smiles})});
  if (!r.ok) { $('job-msg').textContent = await errorText(r); return; }
  const job = await r.json();
  const poll = async () => {
    const j = await (await fetch(`/api/jobs/${job.id}`)).json();
    $('job-msg').textContent = `job ${j.id}: ${j.status} ${j.done}/${j.total}`;
    if (j.status !== 'finished' && j.status !== 'failed') { setTimeout(poll, 500); return; }
    const rows = await (await fetch(`/api/jobs/${job.id}/results?limit=1000`)).json();
    $('job-results').replaceChildren(
      el('tr', {}, el('th', {}, 'input'), el('th', {}, 'smiles'), el('th', {}, 'reward'), el('th', {}, 'error')),
      ...rows.map(x => el('tr', {class: 'result'},
        el('td', {class: 'input'}, x.input),
        el('td', {}, x.smiles || ''),
        el('td', {}, x.reward !== undefined ? x.reward.toFixed(3) : ''),
        el('td', {}, x.error || ''))));
  };
  poll();
});

$('proxy-upload').addEventListener('click', async () => {
  const file = $('proxy-file').files[0];
  if (!file) { $('proxy-msg').textContent = 'choose the weights file first'; return; }
  const r = await fetch('/api/proxy', {method: 'POST', headers: headers('application/octet-stream'), body: file});
  $('proxy-msg').textContent = r.ok ? 'installed' : await errorText(r);
  refreshHealth();
});

$('metric').replaceChildren(...METRICS.map(([key, text]) => el('option', {value: key}, text)));
$('metric').addEventListener('change', draw);

refreshHealth(); refreshRuns(); followAll();
setInterval(refreshRuns, 5000); setInterval(refreshHealth, 10000);
