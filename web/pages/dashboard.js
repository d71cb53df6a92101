// The dashboard: launch runs; compare methods (the server groups runs by method and aggregates
// seeds as `fragflow report` does; this page only draws, with uPlot); each method's modes and
// distributions; one molecule in detail; the runs; score jobs; the proxy banner.
//
// Connections: one event stream (GET /api/events from the comparison's last event: status and
// metrics only) tells the page that something changed, and every request goes through one queue,
// one at a time, depictions included (fetched, then shown from memory); so the page holds at most
// two connections to the server however many runs there are.
//
// Every string that comes from a user or from data is put in the page as text (textContent, or an
// attribute set with setAttribute), never parsed as HTML.
'use strict';

// Tableau 10 then its lighter half: 20 distinct colours before one repeats.
const COLORS = ['#1f77b4', '#d62728', '#2ca02c', '#9467bd', '#ff7f0e', '#8c564b', '#e377c2', '#17becf',
  '#7f7f7f', '#bcbd22', '#aec7e8', '#ff9896', '#98df8a', '#c5b0d5', '#ffbb78', '#c49c94', '#f7b6d2',
  '#9edae5', '#c7c7c7', '#dbdb8d'];
// The third chart's choices (the first two are median reward and modes at the threshold).
const METRICS = [
  ['reward_max', 'max reward of the batch'],
  ['reward_mean', 'mean reward of the batch'],
  ['unique_molecules', 'unique molecules so far'],
  ['mean_frags', 'fragments per molecule'],
  ['loss', 'loss'],
  ['log_z', 'log Z (TB) or V(s0)'],
  ['batch_similarity', 'batch Tanimoto similarity'],
  ['ln_actions', 'mean ln |A(s)| of visited states'],
  ['entropy', 'policy entropy per state (nats)'],
  ['entropy_ratio', 'entropy / ln |A(s)|'],
  ['auc_top10', 'PMO AUC top-10 over oracle calls'],
];
const X_LABELS = {trajectories: 'trajectories sampled', step: 'training steps', seconds: 'training time (s)',
  calls: 'oracle calls (distinct molecules)'};
const CHART_W = 350, CHART_H = 260;

const $ = id => document.getElementById(id);

/** An element with attributes and children (strings become text nodes). */
function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  for (const c of children) e.append(c);
  return e;
}

// ---- one request at a time ----
let queue = Promise.resolve();
/** fetch, queued behind every other request of the page. */
function request(url, options) {
  const done = queue.then(() => fetch(url, options));
  queue = done.then(r => r.clone().blob().then(() => {}), () => {});
  return done;
}
async function getJson(url) {
  const r = await request(url);
  if (!r.ok) throw new Error(await errorText(r));
  return r.json();
}
async function errorText(r) {
  try { const j = await r.json(); return `${j.error}: ${j.detail}`; } catch { return `HTTP ${r.status}`; }
}
function token() { return document.querySelector('#launch [name=token]').value; }
function headers(type = 'application/json') {
  const h = {'Content-Type': type};
  if (token()) h.Authorization = 'Bearer ' + token();
  return h;
}

// Depictions, fetched through the queue once per SMILES and shown from memory.
const depictions = new Map();
function depiction(smiles) {
  const img = el('img', {alt: smiles, width: 200, height: 150, class: 'depiction'});
  if (!depictions.has(smiles)) {
    depictions.set(smiles, request(`/api/depict?smiles=${encodeURIComponent(smiles)}`)
      .then(r => r.ok ? r.blob() : null).then(b => b && URL.createObjectURL(b)).catch(() => null));
  }
  depictions.get(smiles).then(url => { if (url) img.src = url; });
  return img;
}

// ---- state ----
const state = {
  comparison: null,   // GET /api/compare
  runs: [],           // GET /api/runs
  studies: [],        // GET /api/studies
  study: null,        // the study the comparison is limited to, if any
  excluded: new Set(),  // run ids left out of the comparison
  hidden: new Set(),    // group names not drawn
  threshold: 0.875,
};
const charts = {};   // container id -> {plot, key}

function color(i) { return COLORS[i % COLORS.length]; }
// A group keeps the colour it was first drawn in, whatever is ticked or hidden later.
const groupColors = new Map();
function groupColor(name) {
  if (!groupColors.has(name)) groupColors.set(name, groupColors.size);
  return color(groupColors.get(name));
}
function alpha(hex, a) {
  const n = parseInt(hex.slice(1), 16);
  return `rgba(${n >> 16},${(n >> 8) & 255},${n & 255},${a})`;
}
function fmt(v, digits = 3) {
  if (v === null || v === undefined || !Number.isFinite(v)) return '–';
  return Number.isInteger(v) ? String(v) : v.toFixed(digits);
}
/** The runs compared: null for every run, else their ids (a study's, less those unticked). */
function selectedIds() {
  const st = state.studies.find(x => x.id === state.study);
  if (!st && !state.excluded.size) return null;
  const pool = st ? st.runs : state.runs.map(r => r.id);
  return pool.filter(id => !state.excluded.has(id));
}
function runsParam() {
  const ids = selectedIds();
  return ids ? `runs=${ids.join(',')}` : '';
}

// ---- the comparison ----
function compareUrl() {
  const p = [`metrics=reward_median,modes,${$('metric').value}`, `threshold=${state.threshold}`,
    `smooth=${$('smooth').value}`, `x=${$('xaxis').value}`, `lines=${$('lines').checked}`];
  const runs = runsParam();
  if (runs) p.push(runs);
  return `/api/compare?${p.join('&')}`;
}

async function refreshComparison() {
  const ids = selectedIds();
  if (ids && !ids.length) {
    state.comparison = null;
    $('groups').replaceChildren('No run is selected for the comparison.');
    return;
  }
  // The runs now compared may not count modes at the chosen threshold; every run counts 0.875
  // and 1, and its own mode_threshold.
  const compared = ids ? state.runs.filter(r => ids.includes(r.id)) : state.runs;
  if (![0.875, 1, ...compared.map(r => r.config.mode_threshold)].includes(state.threshold)) state.threshold = 0.875;
  let c;
  try {
    c = await getJson(compareUrl());
  } catch (err) {
    $('groups').replaceChildren(err.message);
    return;
  }
  state.comparison = c;
  const select = $('threshold');
  const options = c.thresholds.map(t => String(t));
  if ([...select.options].map(o => o.value).join() !== options.join()) {
    select.replaceChildren(...options.map(t => el('option', {value: t}, `reward ≥ ${t}`)));
  }
  select.value = String(c.threshold);
  drawGroups();
  c.charts.forEach((chart, i) => drawCurves(`chart-${i}`, chart, c));
  drawRunsTable();
  follow(c.last_event);
}

function drawGroups() {
  const c = state.comparison;
  $('groups').replaceChildren(...c.groups.map(g => {
    const box = el('input', {type: 'checkbox', class: 'check', 'data-group': g.name});
    box.checked = !state.hidden.has(g.name);
    const swatch = el('span', {class: 'swatch'});
    swatch.style.background = groupColor(g.name);
    const seeds = `${g.runs.length} run${g.runs.length > 1 ? 's' : ''}: #${g.runs.join(', #')}`;
    const missing = g.not_counted.length ? ` (#${g.not_counted.join(', #')} not counted at ${c.threshold})` : '';
    return el('label', {class: 'group'}, box, swatch, el('strong', {}, g.name), ` ${seeds}${missing}`);
  }));
}

/** One chart: per group the IQM line and the IQR band, optionally each run's line. */
function drawCurves(id, chart, c) {
  const tables = [], series = [{label: X_LABELS[c.x]}], bands = [], meta = [];
  c.groups.forEach((g, gi) => {
    if (state.hidden.has(g.name)) return;
    const curve = chart.curves[gi];
    const b = curve.band;
    if (!b.x.length) return;
    const base = series.length;
    tables.push([b.x, b.q25, b.q75, b.iqm]);
    series.push({label: `${g.name} q25`, stroke: 'transparent', points: {show: false}},
      {label: `${g.name} q75`, stroke: 'transparent', points: {show: false}},
      {label: g.name, stroke: groupColor(g.name), width: 2, points: {show: false}, spanGaps: true});
    bands.push({series: [base + 1, base], fill: alpha(groupColor(g.name), 0.18)});
    meta.push({group: g.name, iqm: base + 2, q25: base, q75: base + 1, color: groupColor(g.name)});
    for (const line of curve.lines) {
      tables.push([line.x, line.y]);
      series.push({label: `#${line.run}`, stroke: alpha(groupColor(g.name), 0.55), width: 1, dash: [4, 3], points: {show: false}, spanGaps: true});
    }
  });
  const box = $(id);
  const title = chart.metric === 'modes' ? `modes found (reward ≥ ${c.threshold})` : chart.title;
  if (!tables.length) {
    charts[id]?.plot.destroy();
    delete charts[id];
    box.dataset.bands = '0';
    box.replaceChildren(el('div', {class: 'chart-title'}, title), el('div', {class: 'empty'}, 'no data yet'));
    return;
  }
  // What is drawn, as text on the chart's box (read by tests/dashboard.rs): per group its last IQM.
  box.dataset.bands = String(bands.length);
  box.dataset.last = JSON.stringify(meta.map(m => {
    const b = chart.curves[c.groups.findIndex(g => g.name === m.group)].band;
    return b.iqm[b.iqm.length - 1];
  }));
  const data = uPlot.join(tables);
  const log = $('logscale').checked;
  const key = JSON.stringify([series.map(s => s.label), log, title, c.x]);
  const readout = el('div', {class: 'readout'});
  if (charts[id] && charts[id].key === key) {
    charts[id].plot.setData(data);
    charts[id].meta = meta;
    return;
  }
  charts[id]?.plot.destroy();
  const entry = {key, meta};
  const opts = {
    width: CHART_W, height: CHART_H,
    legend: {show: false},
    series, bands,
    scales: {x: {time: false}, y: log ? {distr: 4, log: 10, range: nonNegativeRange} : {}},
    axes: [{label: X_LABELS[c.x], size: 40},
      {label: title, size: 60, values: tickLabels, ...(log ? {splits: symlogSplits} : {})}],
    cursor: {drag: {x: true, y: false}},
    hooks: {setCursor: [u => showReadout(u, entry, readout)]},
  };
  box.replaceChildren(el('div', {class: 'chart-title'}, title + (log ? ' · log scale' : '')));
  entry.plot = new uPlot(opts, data, box);
  box.append(readout);
  charts[id] = entry;
  // The first meaningful paint, for the load test (tests/dashboard.rs).
  if (!performance.getEntriesByName('first-chart').length) performance.mark('first-chart');
}

/** Tick labels, all with the decimals that the most precise tick needs (a flat curve's ticks
 *  0.1899, 0.19, 0.1901 would otherwise all read 0.19). */
function tickLabels(u, splits) {
  const exact = v => {
    for (let d = 0; d <= 6; d++) if (Math.abs(Number(v.toFixed(d)) - v) <= 1e-9 * Math.max(1, Math.abs(v))) return d;
    return 6;
  };
  const d = Math.max(0, ...splits.filter(v => v !== null).map(exact));
  return splits.map(v => v === null ? '' : v.toFixed(d));
}

/** Log-scale ticks (uPlot's asinh scale, nearly linear within ±1): evenly spaced ones within ±1,
 *  1, 2 and 5 times each power of ten beyond, keeping only ticks a tenth of the axis apart so that
 *  none overlap. */
function symlogSplits(u, axisIdx, min, max) {
  const ticks = new Set();
  const lo = Math.max(min, -1), hi = Math.min(max, 1);
  if (lo < hi) {
    const step = [0.01, 0.02, 0.05, 0.1, 0.2, 0.25, 0.5].find(s => (hi - lo) / s <= 5) ?? 0.5;
    for (let k = Math.ceil(lo / step); k * step <= hi + 1e-12; k++) ticks.add(Number((k * step).toFixed(6)));
  }
  for (let e = 0; 10 ** e <= Math.max(Math.abs(min), Math.abs(max)); e++) {
    for (const m of [1, 2, 5]) {
      const v = m * 10 ** e;
      if (v >= min && v <= max) ticks.add(v);
      if (-v >= min && -v <= max) ticks.add(-v);
    }
  }
  const gap = (Math.asinh(max) - Math.asinh(min)) / 10;
  const kept = [];
  for (const t of [...ticks].sort((a, b) => a - b)) {
    if (!kept.length || Math.asinh(t) - Math.asinh(kept[kept.length - 1]) >= gap) kept.push(t);
  }
  return kept;
}

/** The y range of a log-scale chart: from 0 when every value is at least 0 (counts and rewards are
 *  never negative, so no tick below 0). */
function nonNegativeRange(u, min, max) {
  const lo = min >= 0 ? 0 : min - 0.05 * Math.abs(min);
  const hi = max > lo ? max + 0.05 * Math.abs(max - lo) : lo + 1;
  return [lo, hi];
}

/** The values under the cursor: x, then per group IQM [q25, q75]. */
function showReadout(u, entry, readout) {
  const i = u.cursor.idx;
  if (i === null || i === undefined) { readout.replaceChildren(); return; }
  const x = u.data[0][i];
  const parts = [el('span', {}, `${fmt(x, 1)}: `)];
  for (const m of entry.meta) {
    const v = u.data[m.iqm][i];
    if (v === null || v === undefined) continue;
    const s = el('span', {class: 'value'}, `${m.group} ${fmt(v)} [${fmt(u.data[m.q25][i])}, ${fmt(u.data[m.q75][i])}]`);
    s.style.color = m.color;
    parts.push(s);
  }
  readout.replaceChildren(...parts);
}

async function refreshFinals() {
  let finals;
  try { finals = await getJson(`/api/compare/finals${runsParam() ? '?' + runsParam() : ''}`); } catch { return; }
  const cols = [['modes_0875', 'modes ≥ 0.875', 0], ['modes', 'modes at own threshold', 0],
    ['median_reward', 'median reward (last 10%)', 3], ['top10_mean', 'top-10 mean', 3],
    ['top100_mean', 'top-100 mean', 3], ['fragments', 'fragments (last 25%)', 2],
    ['unique_molecules', 'unique molecules', 0], ['trajectories_per_s', 'trajectories/s', 1],
    ['auc_top1', 'AUC top-1', 3], ['auc_top10', 'AUC top-10', 3], ['auc_top100', 'AUC top-100', 3]];
  const cell = (c, d) => !c ? '–' : c.values.length > 1 ? `${c.iqm.toFixed(Math.max(1, d))} [${c.min.toFixed(d)}, ${c.max.toFixed(d)}]` : c.values[0].toFixed(d);
  $('finals').replaceChildren(
    el('tr', {}, el('th', {}, 'method'), el('th', {}, 'seeds'), el('th', {}, 'steps'), ...cols.map(([, t]) => el('th', {}, t))),
    ...finals.map(g => el('tr', {class: 'final'}, el('td', {}, g.method), el('td', {}, String(g.seeds)), el('td', {}, String(g.steps)),
      ...cols.map(([k, , d]) => el('td', {}, cell(g[k], d))))));
}

// ---- modes per method, distributions, a molecule ----
async function refreshGallery() {
  let groups;
  const runs = runsParam();
  try { groups = await getJson(`/api/compare/modes?threshold=${state.threshold}&limit=12${runs ? '&' + runs : ''}`); } catch (err) {
    $('gallery').replaceChildren(err.message);
    return;
  }
  $('gallery-threshold').textContent = `(reward ≥ ${state.threshold}, diverse across seeds, best first)`;
  // A hidden group is hidden here as in the charts.
  $('gallery').replaceChildren(...groups.filter(g => !state.hidden.has(g.name)).map(g => {
    const head = el('h3', {}, g.name);
    head.style.color = groupColor(g.name);
    const items = g.modes.map(m => {
      const smiles = el('code', {class: 'smiles'}, m.smiles);
      const copy = el('button', {type: 'button', class: 'copy', title: 'copy the SMILES'}, 'copy');
      copy.addEventListener('click', ev => { ev.stopPropagation(); navigator.clipboard?.writeText(m.smiles); });
      // Under a run's own objective, each component's value: why the molecule scores as it does.
      const components = m.components ? [el('br'), el('span', {class: 'card-components'},
        Object.entries(m.components).map(([name, c]) => `${name} ${fmt(c.value)}`).join(' · '))] : [];
      const card = el('div', {class: 'mode', tabindex: '0'}, depiction(m.smiles), el('br'), smiles, ' ', copy, el('br'),
        `reward ${m.reward.toFixed(3)} · run #${m.run} · step ${m.step}`, ...components);
      card.addEventListener('click', () => showMolecule(m.smiles, m.run));
      return card;
    });
    const summary = el('div', {class: 'found'}, `${g.found} mode${g.found === 1 ? '' : 's'} found over its runs`);
    return el('div', {class: 'column', 'data-group': g.name}, head, summary, ...(items.length ? items : [el('div', {class: 'empty'}, 'no mode yet')]));
  }));
}

async function showMolecule(smiles, run) {
  let d;
  try { d = await getJson(`/api/molecule?smiles=${encodeURIComponent(smiles)}&run=${run}`); } catch (err) {
    $('detail').replaceChildren(err.message);
    $('detail').hidden = false;
    $('detail').scrollIntoView({block: 'start'});
    return;
  }
  const frags = d.fragments.map((f, i) => el('li', {}, `node ${i}: fragment ${f.fragment} `, el('code', {}, f.smiles)));
  const edges = (d.tree?.edges || []).map(e => el('li', {}, `${e.a} — ${e.b} (stem atoms ${e.a_atom ?? '–'} and ${e.b_atom ?? '–'})`));
  const tree = d.tree ? `Fragment tree (${d.fragments.length} fragments)` : 'Fragment tree: not stored (the run was imported without its molecules)';
  const found = d.found_by.map(f => el('tr', {}, el('td', {}, `#${f.run}${f.run_name ? ' ' + f.run_name : ''}`),
    el('td', {}, String(f.threshold)), el('td', {}, String(f.step)), el('td', {}, f.reward.toFixed(3))));
  const close = el('button', {type: 'button'}, 'close');
  close.addEventListener('click', () => { $('detail').hidden = true; });
  // Why it scores as it does: each component of the run's objective, its raw value and its value.
  const components = d.components ? [el('h4', {}, 'Objective components'),
    el('table', {class: 'components'}, el('tr', {}, el('th', {}, 'component'), el('th', {}, 'raw'), el('th', {}, 'value')),
      ...Object.entries(d.components).map(([name, c]) => el('tr', {}, el('td', {}, name), el('td', {}, fmt(c.raw)), el('td', {}, fmt(c.value)))))] : [];
  $('detail').replaceChildren(
    el('h3', {}, 'Molecule'), close, el('br'), depiction(d.smiles), el('br'),
    el('code', {class: 'smiles'}, d.smiles), el('br'),
    `reward ${d.reward.toFixed(3)}${d.proxy_raw !== null ? ` (proxy ${d.proxy_raw.toFixed(3)})` : ''} · first sampled by run #${d.run} at step ${d.step}`,
    ...components,
    el('h4', {}, tree), el('ul', {}, ...frags), el('ul', {}, ...edges),
    el('h4', {}, 'Found as a mode by'),
    el('table', {}, el('tr', {}, el('th', {}, 'run'), el('th', {}, 'threshold'), el('th', {}, 'step'), el('th', {}, 'reward')), ...found));
  $('detail').hidden = false;
  // The panel is below the galleries: bring it into view, as a click on a card asks.
  $('detail').scrollIntoView({block: 'start'});
}

async function refreshDistributions() {
  let groups;
  try { groups = await getJson(`/api/compare/distributions${runsParam() ? '?' + runsParam() : ''}`); } catch { return; }
  const bins = Math.max(1, ...groups.map(g => g.reward_share.length));
  const width = groups[0]?.reward_bin_width ?? 0.05;
  const rewardX = Array.from({length: bins}, (_, k) => +(k * width).toFixed(4));
  distribution('chart-rewards', 'reward (bin start)', 'share of molecules', rewardX,
    groups.map(g => ({name: g.name, y: rewardX.map((_, k) => g.reward_share[k] ?? 0), empty: g.molecules === 0})));
  const fragX = Array.from({length: 10}, (_, k) => k);
  distribution('chart-fragments', 'fragments per molecule', 'share of molecules', fragX,
    groups.map(g => ({name: g.name, y: fragX.map(k => g.fragment_share[k] ?? 0), empty: g.molecules === 0})));
}

function distribution(id, xlabel, ylabel, xs, groups) {
  const shown = groups.filter(g => !g.empty && !state.hidden.has(g.name));
  charts[id]?.plot.destroy();
  delete charts[id];
  const box = $(id);
  const title = id === 'chart-rewards' ? 'reward histogram' : 'fragments per molecule';
  box.replaceChildren(el('div', {class: 'chart-title'}, title));
  if (!shown.length) { box.append(el('div', {class: 'empty'}, 'no molecules stored')); return; }
  const series = [{label: xlabel}, ...shown.map(g => {
    const c = groupColor(g.name);
    return {label: g.name, stroke: c, width: 2, points: {show: true, size: 6, fill: c}};
  })];
  const plot = new uPlot({width: CHART_W, height: CHART_H, series, legend: {show: true},
    scales: {x: {time: false}}, axes: [{label: xlabel, size: 40}, {label: ylabel, size: 60}]},
  [xs, ...shown.map(g => g.y)], box);
  charts[id] = {plot, key: ''};
}

// ---- runs and studies ----
async function refreshRuns() {
  try {
    state.runs = await getJson('/api/runs?limit=1000');
    state.studies = await getJson('/api/studies');
  } catch { return; }
  drawStudies();
}

function drawStudies() {
  const rows = state.studies.map(st => {
    const counts = Object.entries(st.statuses).map(([k, n]) => `${n} ${k}`).join(', ');
    const compare = el('button', {type: 'button', 'data-study': st.id}, state.study === st.id ? 'compare all runs' : 'compare its runs');
    const report = el('a', {href: `/api/studies/${st.id}/report.tar.gz`, download: ''}, 'report (.tar.gz)');
    return el('tr', {class: 'study'}, el('td', {}, `#${st.id}`), el('td', {}, st.name),
      el('td', {}, `${st.runs.length} runs: ${counts}`), el('td', {}, compare), el('td', {}, report));
  });
  $('study-list').replaceChildren(...rows);
  const chosen = state.studies.find(st => st.id === state.study);
  $('compare-scope').textContent = chosen ? `(study ${chosen.name})` : '';
}

function drawRunsTable() {
  const latest = new Map((state.comparison?.runs || []).map(l => [l.run, l]));
  const body = document.querySelector('#runs tbody');
  body.replaceChildren(...state.runs.map(r => {
    const l = latest.get(r.id);
    const include = el('input', {type: 'checkbox', class: 'check', 'data-include': r.id});
    include.checked = !state.excluded.has(r.id);
    const swatch = el('span', {class: 'swatch'});
    const group = l && state.comparison?.groups[l.group];
    if (group) swatch.style.background = groupColor(group.name);
    const actions = el('td');
    if (r.status === 'queued' || r.status === 'running') actions.append(el('button', {'data-stop': r.id}, 'stop'));
    return el('tr', {},
      el('td', {}, include, swatch),
      el('td', {}, String(r.id)),
      el('td', {}, r.name || '', ...r.tags.map(t => el('span', {class: 'tag'}, t))),
      // The method's one name: the comparison's group where the run is compared, else the service's;
      // under it the run's own objective, when it is not the sEH task's.
      el('td', {}, group ? group.name : r.method,
        r.objective === 'seh' ? '' : el('span', {class: 'objective'}, r.objective)),
      // On a fleet (PostgreSQL), the worker that holds the run: host:pid:tag.
      el('td', {class: 'status'}, r.status, r.worker ? el('span', {class: 'worker'}, r.worker) : ''),
      el('td', {}, `${r.step}/${r.steps}`),
      el('td', {}, l ? fmt(l.reward_median) : ''),
      el('td', {}, l && l.modes !== null ? String(l.modes) : ''),
      actions);
  }));
}

// ---- live updates ----
let source = null, dirty = false, slowDirty = true, busy = false, lastSlow = 0;
/** One stream of every run's progress, from the comparison's last event on. */
function follow(after) {
  if (source) return;
  source = new EventSource(`/api/events?after=${after}`);
  const changed = () => { dirty = true; slowDirty = true; };
  source.addEventListener('metrics', changed);
  source.addEventListener('status', changed);
}

/** Everything, in order, through the queue. */
async function refreshAll() {
  await refreshRuns();
  await refreshComparison();
  await refreshFinals();
  await refreshGallery();
  await refreshDistributions();
  lastSlow = Date.now();
  slowDirty = false;
}

/** What changed, at most every 2 s; finals, modes and distributions at most every 5 s. */
async function tick() {
  if (busy) return;
  busy = true;
  try {
    if (dirty) {
      dirty = false;
      await refreshRuns();
      await refreshComparison();
    }
    if (slowDirty && Date.now() - lastSlow > 5000) {
      slowDirty = false;
      lastSlow = Date.now();
      await refreshFinals();
      await refreshGallery();
      await refreshDistributions();
    }
  } finally { busy = false; }
}

async function refreshHealth() {
  let h;
  try { h = await getJson('/api/health'); } catch { return; }
  const missing = h.proxy.status === 'missing';
  $('proxy-banner').hidden = !missing;
  $('proxy-effect').textContent = h.executes
    ? 'runs and scoring are off until they are installed.'
    : "this server only queues runs and jobs (--no-execute), and its workers score with their own weights; sampling a run's checkpoint here is off until they are installed.";
  $('proxy-reason').textContent = missing ? `(${h.proxy.reason})` : '';
}

// ---- controls ----
function onControl(all) {
  return async () => {
    $('smooth-value').textContent = $('smooth').value;
    if (all) await refreshAll(); else await refreshComparison();
  };
}
$('metric').replaceChildren(...METRICS.map(([key, text]) => el('option', {value: key}, text)));
$('metric').value = 'unique_molecules';
for (const id of ['metric', 'xaxis', 'logscale', 'lines']) $(id).addEventListener('change', onControl(false));
$('smooth').addEventListener('input', () => { $('smooth-value').textContent = $('smooth').value; });
$('smooth').addEventListener('change', onControl(false));
$('threshold').addEventListener('change', async () => {
  state.threshold = Number($('threshold').value);
  await refreshComparison();
  await refreshGallery();
});
$('groups').addEventListener('change', async e => {
  const name = e.target.dataset.group;
  if (name === undefined) return;
  if (e.target.checked) state.hidden.delete(name); else state.hidden.add(name);
  for (const id of Object.keys(charts)) { charts[id].plot.destroy(); delete charts[id]; }
  await refreshComparison();
  await refreshGallery();
  await refreshDistributions();
});

$('runs').addEventListener('click', async e => {
  const {stop} = e.target.dataset;
  if (!stop) return;
  const r = await request(`/api/runs/${stop}/stop`, {method: 'POST', headers: headers()});
  if (!r.ok) $('launch-msg').textContent = await errorText(r);
  dirty = true;
});
$('runs').addEventListener('change', async e => {
  const id = Number(e.target.dataset.include);
  if (!id) return;
  if (e.target.checked) state.excluded.delete(id); else state.excluded.add(id);
  await refreshAll();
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
      steps: numberField(f, 'steps'), batch_size: numberField(f, 'batch_size'), seed: numberField(f, 'seed'),
      precision: f.get('precision')};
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
  const r = await request('/api/runs', {method: 'POST', headers: headers(), body: JSON.stringify(body)});
  if (!r.ok) { $('launch-msg').textContent = await errorText(r); return; }
  const j = await r.json();
  $('launch-msg').textContent = `run ${j.id} launched`;
  dirty = true;
  slowDirty = true;
});

$('study').addEventListener('submit', async e => {
  e.preventDefault();
  const toml = new FormData(e.target).get('toml');
  const r = await request('/api/studies', {method: 'POST', headers: headers(), body: JSON.stringify({toml})});
  if (!r.ok) { $('study-msg').textContent = await errorText(r); return; }
  const st = await r.json();
  $('study-msg').textContent = `study ${st.id} launched: ${st.runs.length} runs`;
  dirty = true;
  slowDirty = true;
});
$('study-list').addEventListener('click', async e => {
  const id = Number(e.target.dataset.study);
  if (!id) return;
  // Limit the comparison to the study's runs, or back to every run.
  state.study = state.study === id ? null : id;
  drawStudies();
  await refreshAll();
});

$('job').addEventListener('submit', async e => {
  e.preventDefault();
  // Each non-empty line is one SMILES, exactly as typed.
  const smiles = new FormData(e.target).get('smiles').split('\n').filter(s => s !== '');
  const r = await request('/api/jobs', {method: 'POST', headers: headers(), body: JSON.stringify({kind: 'score', smiles})});
  if (!r.ok) { $('job-msg').textContent = await errorText(r); return; }
  const job = await r.json();
  // Cancelling keeps what the job has scored so far; the poll below then shows it.
  $('job-cancel').hidden = false;
  $('job-cancel').onclick = async () => {
    const c = await request(`/api/jobs/${job.id}/cancel`, {method: 'POST', headers: headers()});
    if (!c.ok) $('job-msg').textContent = await errorText(c);
  };
  const poll = async () => {
    const j = await getJson(`/api/jobs/${job.id}`);
    $('job-msg').textContent = `job ${j.id}: ${j.status} ${j.done}/${j.total}`;
    if (j.status === 'queued' || j.status === 'running') { setTimeout(poll, 500); return; }
    $('job-cancel').hidden = true;
    const rows = await getJson(`/api/jobs/${job.id}/results?limit=1000`);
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
  const r = await request('/api/proxy', {method: 'POST', headers: headers('application/octet-stream'), body: file});
  $('proxy-msg').textContent = r.ok ? 'installed' : await errorText(r);
  refreshHealth();
});

(async () => {
  await refreshHealth();
  await refreshAll();
  setInterval(tick, 2000);
  setInterval(refreshHealth, 10000);
})();
