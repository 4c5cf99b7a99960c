// The lab console's page. Everything comes from the console over one WebSocket (scope
// chunks, state, timing) and a few JSON requests; nothing from the network.
'use strict';

// Counters a test (or a curious user) can read from outside.
const H = window.hilConsole = { chunks: 0, yPoints: 0, draws: 0, state: null, timing: null, view: null };
const $ = (id) => document.getElementById(id);
const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
const fmt = (v, d = 3) => (typeof v === 'number' && isFinite(v)) ? v.toPrecision(d) : '–';
const us = (ns) => (ns / 1000).toFixed(1);

let paused = false, zoomed = false;
let origin = 'uploaded experiment';
// Kept: 30 s of pre-decimated points, enough for the longest window and the trigger.
const KEEP_S = 30;
const buf = { t: [], r: [], y: [], u: [], e: [], marks: [] };
const loop = { u: [], y: [] };
let lastK = -1;
H.isPaused = () => paused;
H.isZoomed = () => zoomed;
H.xRange = () => plots.length ? [plots[0].scales.x.min, plots[0].scales.x.max] : null;
// r at time t, linearly between the kept points (null outside them).
H.rAt = (t) => {
  const T = buf.t, n = T.length;
  if (n < 2 || t < T[0] || t > T[n - 1]) return null;
  let lo = 0, hi = n - 1;
  while (hi - lo > 1) { const m = (lo + hi) >> 1; if (T[m] <= t) lo = m; else hi = m; }
  const f = T[hi] > T[lo] ? (t - T[lo]) / (T[hi] - T[lo]) : 0;
  return buf.r[lo] + f * (buf.r[hi] - buf.r[lo]);
};

function post(cmd) {
  return fetch('/api/command', {
    method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(cmd),
  }).then((r) => r.json().catch(() => ({ ok: false, error: 'HTTP ' + r.status })))
    .catch((e) => ({ ok: false, error: String(e) }));
}

function say(el, a) {
  el.className = a.ok ? 'ok' : 'bad';
  el.textContent = a.ok ? (a.message || 'ok') : (a.error || 'refused');
}

// ---- scope ----
function onScope(m) {
  if (m.k < lastK) { for (const k in buf) buf[k].length = 0; loop.u.length = 0; loop.y.length = 0; }
  lastK = m.k;
  for (const k of ['t', 'r', 'y', 'u', 'e']) for (const v of m[k]) buf[k].push(v);
  for (const mk of m.marks) buf.marks.push(mk);
  for (let i = 0; i < m.hu.length; i++) { loop.u.push(m.hu[i]); loop.y.push(m.hy[i]); }
  H.chunks++; H.yPoints += m.y.length;
  const tEnd = buf.t[buf.t.length - 1];
  let cut = 0;
  while (cut < buf.t.length && buf.t[cut] < tEnd - KEEP_S) cut++;
  if (cut > 0) for (const k of ['t', 'r', 'y', 'u', 'e']) buf[k].splice(0, cut);
  let mc = 0;
  while (mc < buf.marks.length && buf.marks[mc][0] < tEnd - KEEP_S) mc++;
  if (mc > 0) buf.marks.splice(0, mc);
  const maxLoop = 20000;
  if (loop.u.length > maxLoop) { loop.u.splice(0, loop.u.length - maxLoop); loop.y.splice(0, loop.y.length - maxLoop); }
}

// The start of the view: with the trigger on, the latest rising crossing of the
// reference's mid-level that still leaves a whole window after it, so a periodic
// reference stands still. A crossing counts only after r was below the mid-level by a
// tenth of its span (a Schmitt trigger): noise or a min/max pair at the level is no edge.
function viewStart(w) {
  const t = buf.t, r = buf.r, n = t.length;
  const tEnd = t[n - 1];
  if (!$('trigger').checked) return tEnd - w;
  let i0 = n - 1;
  while (i0 > 0 && t[i0 - 1] >= tEnd - 3 * w) i0--;
  let lo = Infinity, hi = -Infinity;
  for (let i = i0; i < n; i++) { if (r[i] < lo) lo = r[i]; if (r[i] > hi) hi = r[i]; }
  const mid = (lo + hi) / 2, band = (hi - lo) / 10;
  let armed = false, at = null;
  for (let i = i0; i < n && t[i] + w <= tEnd; i++) {
    if (r[i] < mid - band) armed = true;
    else if (armed && r[i] >= mid) { at = t[i]; armed = false; }
  }
  return at === null ? tEnd - w : at;
}

// Min and max per pixel column: a window of 100 000 cycles becomes at most two points a
// pixel, and no peak is lost between them.
function decimate(t0, t1, px) {
  const out = { t: [], r: [], y: [], u: [], e: [] };
  const t = buf.t, n = t.length, dt = (t1 - t0) / px;
  let i = 0;
  while (i < n && t[i] < t0) i++;
  while (i < n && t[i] <= t1) {
    const col = Math.floor((t[i] - t0) / dt);
    let j = i;
    const mn = { r: Infinity, y: Infinity, u: Infinity, e: Infinity };
    const mx = { r: -Infinity, y: -Infinity, u: -Infinity, e: -Infinity };
    while (j < n && t[j] <= t1 && Math.floor((t[j] - t0) / dt) === col) {
      for (const k of ['r', 'y', 'u', 'e']) { const v = buf[k][j]; if (v < mn[k]) mn[k] = v; if (v > mx[k]) mx[k] = v; }
      j++;
    }
    out.t.push(t[i]);
    for (const k of ['r', 'y', 'u', 'e']) out[k].push(mn[k]);
    if (j - i > 1) {
      out.t.push(t[j - 1]);
      for (const k of ['r', 'y', 'u', 'e']) out[k].push(mx[k]);
    }
    i = j;
  }
  return out;
}

const markColour = { missed: '#d62728', overrun: '#ff7f0e', limited: '#9467bd', retuned: '#2ca02c' };
function drawMarks(u) {
  const ctx = u.ctx, x0 = u.scales.x.min, x1 = u.scales.x.max;
  const bottom = u.bbox.top + u.bbox.height;
  ctx.save();
  for (const [t, kind] of buf.marks) {
    if (t < x0 || t > x1) continue;
    const x = Math.round(u.valToPos(t, 'x', true));
    ctx.fillStyle = markColour[kind] || '#000';
    ctx.fillRect(x - 1, bottom - 10 * devicePixelRatio, 2 * devicePixelRatio, 10 * devicePixelRatio);
  }
  ctx.restore();
}

const plots = [];
function makePlot(el, series, height) {
  const width = Math.max(300, el.parentElement.clientWidth - 10);
  const opts = {
    width, height,
    scales: { x: { time: false } },
    cursor: { sync: { key: 'scope' }, drag: { x: true, y: false } },
    legend: { live: false },
    axes: [{ label: 't (s)' }, { size: 60 }],
    series: [{}].concat(series),
    hooks: {
      draw: [drawMarks],
      setSelect: [(u) => { if (u.select.width > 2) { zoomed = true; paused = true; $('pause').textContent = 'Resume'; } }],
    },
  };
  const p = new uPlot(opts, [[], ...series.map(() => [])], el);
  plots.push(p);
  return p;
}

function setupPlots() {
  makePlot($('plot-ry'), [
    { label: 'r (µm)', stroke: '#888', width: 1 },
    { label: 'y (µm)', stroke: '#1f77b4', width: 1.5 },
  ], 220);
  makePlot($('plot-u'), [{ label: 'u (V)', stroke: '#d62728', width: 1 }], 140);
  makePlot($('plot-e'), [{ label: 'e (µm)', stroke: '#2ca02c', width: 1 }], 140);
}

function drawScope() {
  if (paused || buf.t.length < 2) return;
  const w = Number($('window').value);
  const t0 = viewStart(w), t1 = t0 + w;
  const d = decimate(t0, t1, plots[0].bbox.width / devicePixelRatio || 800);
  plots[0].setData([d.t, d.r, d.y]);
  plots[1].setData([d.t, d.u]);
  plots[2].setData([d.t, d.e]);
  for (const p of plots) p.setScale('x', { min: t0, max: t1 });
  H.draws++;
  H.view = { t0, t1, tEnd: buf.t[buf.t.length - 1] };
  $('scope-info').textContent = `${d.t.length} points of ${buf.t.length} kept; t = ${fmt(t1, 5)} s`;
  drawLoop(w);
}

function drawLoop(w) {
  const c = $('loop'), ctx = c.getContext('2d');
  ctx.clearRect(0, 0, c.width, c.height);
  // The last window's worth of pairs: a chunk carries 64 a 50 ms.
  const n = Math.min(loop.u.length, Math.max(64, Math.round(w * 1280)));
  if (n < 2) return;
  const us_ = loop.u.slice(-n), ys = loop.y.slice(-n);
  let ul = Math.min(...us_), uh = Math.max(...us_), yl = Math.min(...ys), yh = Math.max(...ys);
  if (uh - ul < 1e-9) { uh += 1; ul -= 1; }
  if (yh - yl < 1e-9) { yh += 1; yl -= 1; }
  const m = 34, W = c.width - m - 8, Hh = c.height - m - 8;
  ctx.strokeStyle = '#ccc'; ctx.strokeRect(m, 8, W, Hh);
  ctx.fillStyle = '#1f77b4';
  for (let i = 0; i < n; i++) {
    const x = m + (us_[i] - ul) / (uh - ul) * W, y = 8 + Hh - (ys[i] - yl) / (yh - yl) * Hh;
    ctx.fillRect(x - 1, y - 1, 2, 2);
  }
  ctx.fillStyle = '#333'; ctx.font = '11px sans-serif';
  ctx.fillText(`u ${fmt(ul)} … ${fmt(uh)} V`, m, c.height - 8);
  ctx.save(); ctx.translate(11, 8 + Hh); ctx.rotate(-Math.PI / 2);
  ctx.fillText(`y ${fmt(yl)} … ${fmt(yh)} µm`, 0, 0); ctx.restore();
}

// ---- timing ----
function drawHist(id, h, edges) {
  const c = $('h-' + id), ctx = c.getContext('2d');
  ctx.clearRect(0, 0, c.width, c.height);
  const max = Math.max(1, ...h.bins);
  const n = h.bins.length, bw = (c.width - 10) / n, base = c.height - 18;
  ctx.fillStyle = '#1f77b4';
  for (let i = 0; i < n; i++) {
    if (!h.bins[i]) continue;
    // Square root: the rare late cycles, which matter, stay visible beside the mode.
    const hh = Math.sqrt(h.bins[i] / max) * (base - 4);
    ctx.fillRect(5 + i * bw, base - hh, Math.max(1, bw - 1), hh);
  }
  ctx.fillStyle = '#333'; ctx.font = '10px sans-serif';
  for (const [i, l] of [[0, '0.1 µs'], [10, '1'], [20, '10'], [30, '100'], [40, '1 ms']]) ctx.fillText(l, 5 + i * bw, c.height - 4);
  ctx.textAlign = 'right';
  ctx.fillText('10 ms', c.width - 2, c.height - 4);
  ctx.textAlign = 'left';
  ctx.fillStyle = '#d62728';
  for (const q of [h.p99, h.p999]) {
    if (!q) continue;
    const i = Math.log10(Math.max(q, 100) / 100) / 5 * (n - 1);
    ctx.fillRect(5 + i * bw, 2, 1, base - 2);
  }
  $('q-' + id).textContent = h.count
    ? `p50 ${us(h.p50)}  p99 ${us(h.p99)}  p99.9 ${us(h.p999)}  max ${us(h.max)} µs  (${h.count} cycles)`
    : 'no cycles yet';
}

function onTiming(m) {
  H.timing = m;
  drawHist('wake', m.wake, m.bin_edges_ns);
  drawHist('exchange', m.exchange, m.bin_edges_ns);
  drawHist('s2a', m.s2a, m.bin_edges_ns);
  const lost = H.state ? H.state.telemetry.lost : 0;
  $('counters').innerHTML = [
    ['missed', m.missed], ['overruns', m.overruns], ['limited', m.limited], ['retuned', m.retuned], ['lost by the console', lost],
  ].map(([k, v]) => `<span>${k} ${v}</span>`).join(' ');
}

// ---- state ----
let lastParamNames = '';
let lastState = '';
function onState(s) {
  H.state = s;
  $('rig').textContent = 'rig ' + s.rig;
  $('ro').hidden = !s.read_only;
  for (const id of ['start', 'stop', 'safe', 'tune-set']) $(id).disabled = s.read_only;
  $('st-state').textContent = s.daemon_up ? s.state + (s.run_id ? ` (run ${s.run_id})` : '') : 'daemon not answering';
  $('st-state').className = s.daemon_up ? (s.state === 'faulted' ? 'bad' : 'ok') : 'bad';
  $('st-experiment').textContent = s.experiment || '–';
  $('st-mode').textContent = (s.mode || '–') + (s.rate_hz ? `, ${s.rate_hz} Hz` : '');
  $('st-progress').value = s.progress;
  $('st-cycles').textContent = `${s.cycles_done} / ${s.cycles_total} cycles (${(100 * s.progress).toFixed(1)} %), ${s.missed} missed, ${s.overruns} overruns`;
  $('st-elapsed').textContent = s.elapsed_s ? s.elapsed_s.toFixed(2) + ' s' : '–';
  $('st-io').textContent = s.io_source || '–';
  $('st-peer').textContent = s.io_peer.text;
  $('st-peer').className = s.io_peer.up === false ? 'bad' : '';
  $('st-daemon').textContent = s.daemon_up ? `answering (${fmt(s.answer_age_s, 2)} s ago)` : (s.error || 'no answer');
  $('st-daemon').className = s.daemon_up ? '' : 'bad';
  const tl = s.telemetry;
  $('st-telemetry').textContent = tl.subscribed ? `${tl.records} records, ${tl.lost} lost by the console` : (tl.error || 'not subscribed');
  const end = $('st-end');
  if (s.end) {
    end.textContent = `run ${s.run_id} ended: ${s.end}` + (s.write_error ? ` — results not written: ${s.write_error}` : '') + (s.output_dir ? ` — results in ${s.output_dir}` : '');
    end.className = s.fault ? 'fault' : '';
  } else { end.textContent = ''; end.className = ''; }
  conn(true);
  const names = JSON.stringify((s.parameters || []).map((p) => p.name));
  if (names !== lastParamNames) { lastParamNames = names; renderParams(s.parameters); }
  renderChanges(s.changes);
  if (s.state !== lastState) { lastState = s.state; loadRuns(); }
}

function renderParams(ps) {
  const el = $('params');
  if (!ps || !ps.length) {
    el.innerHTML = '<p>The running controller publishes no tunable parameters (nothing is running, or this daemon has no online tuning). A name and value can still be sent below.</p>';
    return;
  }
  el.innerHTML = ps.map((p, i) => `<div class="p"><label for="pv${i}">${esc(p.name)}</label>
    <input id="pv${i}" data-name="${esc(p.name)}" value="${esc(p.value)}" size="10">
    <span>${p.range != null ? esc(p.range) : (p.min == null ? '' : '≥ ' + esc(p.min)) + ' ' + (p.max == null ? '' : '≤ ' + esc(p.max))}</span>
    <button data-i="${i}">Set</button></div>`).join('');
  el.querySelectorAll('button').forEach((b) => b.onclick = () => {
    const inp = $('pv' + b.dataset.i);
    setParam(inp.dataset.name, inp.value);
  });
}

function renderChanges(cs) {
  const el = $('changes');
  if (!cs || !cs.length) { el.innerHTML = ''; return; }
  el.innerHTML = '<tr><th>cycle</th><th>parameter</th><th>old</th><th>new</th><th>who</th></tr>' +
    cs.map((c) => `<tr><td>${esc(c.k)}</td><td>${esc(c.name)}</td><td>${esc(c.old)}</td><td>${esc(c.new)}</td><td>${esc(c.who)}</td></tr>`).join('');
}

async function setParam(name, text) {
  const value = Number(text);
  const msg = $('tune-msg');
  if (text.trim() === '' || !isFinite(value)) { say(msg, { ok: false, error: `${name} = ${text} refused: not a finite number` }); return; }
  say(msg, await post({ cmd: 'set', name, value }));
}

// ---- runs ----
async function loadRuns() {
  let d;
  try { d = await (await fetch('/api/runs')).json(); } catch (e) { return; }
  $('runs-root').textContent = `${d.root}${d.error ? ' — ' + d.error : ''}`;
  const rows = (d.runs || []).map((r) => {
    const base = '/runs/' + encodeURIComponent(r.name) + '/';
    const href = (p) => base + p.split('/').map(encodeURIComponent).join('/');
    const report = r.files.find((f) => f.path === 'report.html');
    const pngs = r.files.filter((f) => f.path.endsWith('.png'));
    const files = r.files.map((f) => `<a href="${href(f.path)}?download=1">${esc(f.path)}</a> (${f.size} B)`).join('<br>');
    return `<tr><td><b>${esc(r.name)}</b><br>${esc(r.experiment || '')} ${esc(r.mode || '')} ${r.rate_hz ? esc(r.rate_hz) + ' Hz' : ''}</td>
      <td class="${r.fault ? 'bad' : ''}">${esc(r.end || 'no summary yet (still running?)')}</td>
      <td>${esc(r.cycles_done ?? '–')} / ${esc(r.cycles_planned ?? '–')}</td>
      <td>${esc(r.missed_samples ?? '–')} / ${esc(r.overruns ?? '–')}</td>
      <td>${r.reference_is_drive ? '– (open loop: r is the drive)' : `${fmt(r.max_abs_error)} ${esc(r.position_unit || 'µm')}`}</td>
      <td>${report ? `<a href="${href(report.path)}" target="_blank">report</a> ` : ''}${pngs.map((f) => `<a href="${href(f.path)}" target="_blank">${esc(f.path)}</a>`).join(' ')}
      <details><summary>${r.files.length} files</summary>${files}</details></td></tr>`;
  });
  document.querySelector('#runs tbody').innerHTML = rows.join('');
}

// ---- control ----
async function loadExperiments() {
  try {
    const d = await (await fetch('/api/experiments')).json();
    const sel = $('exp-list');
    for (const f of d.files) { const o = document.createElement('option'); o.value = f; o.textContent = f; sel.appendChild(o); }
  } catch (e) { /* the list stays empty; upload still works */ }
}

function setupControls() {
  $('exp-list').onchange = async (ev) => {
    const name = ev.target.value;
    if (!name) return;
    const d = await (await fetch('/api/experiments/' + encodeURIComponent(name))).json();
    if (d.ok) { $('exp-text').value = d.text; origin = name; say($('control-msg'), await post({ cmd: 'check', text: d.text, origin })); } else say($('control-msg'), d);
  };
  $('exp-file').onchange = (ev) => {
    const f = ev.target.files[0];
    if (!f) return;
    if (f.size > 16384) { say($('control-msg'), { ok: false, error: `${f.name}: ${f.size} bytes, more than the 16 KiB an experiment may have` }); return; }
    const rd = new FileReader();
    rd.onload = async () => { $('exp-text').value = rd.result; origin = f.name; say($('control-msg'), await post({ cmd: 'check', text: rd.result, origin })); };
    rd.readAsText(f);
  };
  $('exp-text').oninput = () => { origin = 'uploaded experiment'; };
  $('check').onclick = async () => say($('control-msg'), await post({ cmd: 'check', text: $('exp-text').value, origin }));
  $('start').onclick = async () => say($('control-msg'), await post({ cmd: 'start', text: $('exp-text').value, origin }));
  $('stop').onclick = async () => say($('control-msg'), await post({ cmd: 'stop' }));
  $('safe').onclick = async () => say($('control-msg'), await post({ cmd: 'safe' }));
  $('tune-set').onclick = () => setParam($('tune-name').value.trim(), $('tune-value').value);
  $('pause').onclick = () => { paused = !paused; $('pause').textContent = paused ? 'Resume' : 'Pause'; if (!paused) zoomed = false; };
  $('unzoom').onclick = () => { zoomed = false; paused = false; $('pause').textContent = 'Pause'; };
}

function conn(ok) { $('conn').textContent = ok ? 'live' : 'disconnected'; $('conn').className = ok ? 'ok' : 'bad'; }

function connect() {
  const ws = new WebSocket((location.protocol === 'https:' ? 'wss://' : 'ws://') + location.host + '/ws');
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === 'scope') onScope(m);
    else if (m.type === 'state') onState(m);
    else if (m.type === 'timing') onTiming(m);
  };
  ws.onclose = () => { conn(false); setTimeout(connect, 1000); };
}

setupPlots();
setupControls();
loadExperiments();
loadRuns();
connect();
setInterval(drawScope, 100);
setInterval(loadRuns, 10000);
