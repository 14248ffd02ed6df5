// Time-series plots on uPlot (vendored: static/vendor, see SOURCES.md).
// x = UTC (bottom axis) and mission elapsed time (top axis, from the run epoch);
// history and live samples are merged into one time-ordered table per plot;
// drag to zoom (x), wheel to zoom, shift+wheel to pan, double-click or "live" to follow.
'use strict';
const PALETTE = ['#61afef', '#98c379', '#c678dd', '#56b6c2', '#d19a66', '#e06c75', '#abb2bf'];
const LIMIT_COLOURS = { yellow: '#e5c07b', red: '#e06c75' };

function fmt(v) { if (v === null || v === undefined || !isFinite(v)) return '-'; const a = Math.abs(v);
  if (a === 0) return '0'; if (a >= 1e5 || a < 1e-3) return v.toExponential(3); return (+v.toPrecision(6)).toString(); }
function pad2(n) { return String(n).padStart(2, '0'); }
function fmtUTC(s, withDate) { const d = new Date(s * 1000);
  const hms = `${pad2(d.getUTCHours())}:${pad2(d.getUTCMinutes())}:${pad2(d.getUTCSeconds())}`;
  return withDate ? `${d.getUTCFullYear()}-${pad2(d.getUTCMonth() + 1)}-${pad2(d.getUTCDate())} ${hms}` : hms; }
function fmtMET(s) { const neg = s < 0; s = Math.abs(s); const d = Math.floor(s / 86400); s -= d * 86400;
  const h = Math.floor(s / 3600), m = Math.floor((s - h * 3600) / 60), sec = s - h * 3600 - m * 60;
  return `${neg ? '-' : ''}${d ? d + 'd ' : ''}${pad2(h)}:${pad2(m)}:${pad2(Math.floor(sec))}`; }

class Plot {
  // channels: [{name, unit, yellow, red}]; opts: {windowS, epoch (unix s of t_ns = 0), cap}
  constructor(box, title, channels, opts = {}) {
    this.box = box; this.title = title; this.channels = channels; this.windowS = opts.windowS || 600;
    this.epoch = opts.epoch || 0; this.cap = opts.cap || 20000; this.follow = true; this.dirty = true;
    this.t = []; this.cols = channels.map(() => []); this.lastDraw = 0;
    box.classList.add('plot'); box.dataset.title = title;
    const head = document.createElement('div'); head.className = 'plot-head';
    const h = document.createElement('span'); h.className = 'plot-title'; h.textContent = title;
    this.liveBtn = document.createElement('button'); this.liveBtn.className = 'live'; this.liveBtn.textContent = 'live';
    this.liveBtn.title = 'follow the newest data again'; this.liveBtn.hidden = true;
    this.liveBtn.onclick = () => this.setFollow(true);
    head.append(h, this.liveBtn); box.appendChild(head);
    this.holder = document.createElement('div'); this.holder.className = 'plot-body'; box.appendChild(this.holder);
    const limits = this.limits();
    const series = [{ label: 'UTC / MET', value: (u, v) => v === null ? '-' : `${fmtUTC(v, true)}  MET ${fmtMET(v - this.epoch)}` }]
      .concat(channels.map((ch, i) => ({ label: `${ch.name} [${ch.unit}]`, stroke: PALETTE[i % PALETTE.length], width: 1.5,
        spanGaps: true, points: { show: false }, value: (u, v) => fmt(v) })));
    const axisStyle = { stroke: '#9aa5b1', grid: { stroke: '#253040', width: 1 }, ticks: { stroke: '#253040', width: 1 },
      font: '12px system-ui, sans-serif', labelFont: '12px system-ui, sans-serif' };
    const opts2 = {
      width: 400, height: 200, series, legend: { live: true },
      tzDate: ts => uPlot.tzDate(new Date(ts * 1e3), 'Etc/UTC'),
      scales: { x: { time: true }, y: { range: (u, lo, hi) => this.yRange(lo, hi, limits) } },
      cursor: { drag: { x: true, y: false, setScale: true }, bind: { dblclick: () => () => { this.setFollow(true); return null; } } },
      axes: [
        Object.assign({ scale: 'x', side: 2, space: 90, label: 'UTC', labelSize: 18, size: 44,
          values: (u, splits) => splits.map((s, i) => i === 0 ? `${fmtUTC(s)}\n${fmtUTC(s, true).slice(0, 10)}` : fmtUTC(s)) },
        axisStyle),
        Object.assign({ scale: 'x', side: 0, space: 90, label: 'mission elapsed time', labelSize: 18,
          values: (u, splits) => splits.map(s => fmtMET(s - this.epoch)) }, axisStyle),
        Object.assign({ scale: 'y', side: 3, size: 70, values: (u, splits) => splits.map(fmt) }, axisStyle),
      ],
      hooks: {
        draw: [u => this.drawLimits(u, limits)],
        setSelect: [u => { if (u.select.width > 0) this.setFollow(false); }],
      },
    };
    this.u = new uPlot(opts2, this.data(), this.holder);
    this.u.over.addEventListener('wheel', ev => this.wheel(ev), { passive: false });
    new ResizeObserver(() => this.resize()).observe(this.box);
    this.resize();
  }
  limits() { const out = [];
    for (const ch of this.channels) for (const lvl of ['yellow', 'red']) { const lim = ch[lvl]; if (!lim) continue;
      for (const v of lim) if (v !== null && isFinite(v) && !out.some(l => l.v === v && l.lvl === lvl)) out.push({ v, lvl }); }
    return out; }
  yRange(lo, hi, limits) {
    if (lo === null || hi === null) return [0, 1];
    const span = Math.max(hi - lo, Math.abs(hi) * 1e-3, 1e-12);
    // limit lines are shown when they lie near the data (within 3 spans)
    for (const l of limits) if (l.v > lo - 3 * span && l.v < hi + 3 * span) { lo = Math.min(lo, l.v); hi = Math.max(hi, l.v); }
    if (hi - lo < 1e-12) { lo -= 1; hi += 1; }
    return uPlot.rangeNum(lo, hi, 0.08, true); }
  drawLimits(u, limits) {
    const ctx = u.ctx, { left, top, width, height } = u.bbox; ctx.save(); ctx.setLineDash([6, 4]); ctx.lineWidth = 1;
    for (const l of limits) { const y = u.valToPos(l.v, 'y', true); if (y < top || y > top + height) continue;
      ctx.strokeStyle = LIMIT_COLOURS[l.lvl]; ctx.beginPath(); ctx.moveTo(left, y); ctx.lineTo(left + width, y); ctx.stroke(); }
    ctx.restore(); }
  setFollow(on) { this.follow = on; this.liveBtn.hidden = on; this.dirty = true; if (on) this.draw(true); }
  wheel(ev) {
    ev.preventDefault(); const u = this.u, x = u.scales.x; if (x.min === null || x.max === null) return;
    const span = x.max - x.min;
    if (ev.shiftKey) { const d = span * 0.1 * Math.sign(ev.deltaY || ev.deltaX); u.setScale('x', { min: x.min + d, max: x.max + d }); }
    else { const at = u.posToVal(ev.offsetX, 'x'), k = ev.deltaY < 0 ? 0.8 : 1.25;
      u.setScale('x', { min: at - (at - x.min) * k, max: at + (x.max - at) * k }); }
    this.setFollow(false); }
  resize() {
    // two passes: a new width can rewrap the legend, which changes the room for the chart
    const w = Math.max(200, this.box.clientWidth - 12);
    for (let pass = 0; pass < 2 && this.u; pass++) {
      const legend = this.box.querySelector('.u-legend'), head = this.box.querySelector('.plot-head');
      const h = Math.max(100, this.box.clientHeight - (legend ? legend.offsetHeight : 0) - (head ? head.offsetHeight : 0) - 10);
      if (this.u.width !== w || this.u.height !== h) this.u.setSize({ width: w, height: h }); else break;
    } }
  // samples: t in seconds of sim time; stored as unix seconds (UTC axis)
  push(i, tS, v) {
    const x = this.epoch + tS, t = this.t; let k = t.length;
    if (k && x <= t[k - 1]) { // out of order (history after live, backlog): binary search
      let lo = 0, hi = k; while (lo < hi) { const mid = (lo + hi) >> 1; if (t[mid] < x) lo = mid + 1; else hi = mid; }
      k = lo; }
    if (k < t.length && t[k] === x) { this.cols[i][k] = v; }
    else { t.splice(k, 0, x); this.cols.forEach((c, j) => c.splice(k, 0, j === i ? v : null)); }
    if (t.length > this.cap) { const n = t.length - this.cap; t.splice(0, n); this.cols.forEach(c => c.splice(0, n)); }
    this.dirty = true; }
  data() { return [this.t, ...this.cols]; }
  draw(force) {
    const now = performance.now(); if (!this.dirty || (!force && now - this.lastDraw < 150)) return;
    this.dirty = false; this.lastDraw = now; const u = this.u;
    this.box.classList.toggle('nodata', !this.t.length);
    if (this.follow && this.t.length) {
      const tmax = this.t[this.t.length - 1], tmin = Math.max(this.t[0], tmax - this.windowS);
      u.setData(this.data(), false); u.setScale('x', { min: tmin, max: tmax > tmin ? tmax : tmin + 1 });
    } else u.setData(this.data(), false);
    this.resize(); // the legend's values may have rewrapped it
  }
  // for tests: is the merged series time-ordered?
  monotonic() { for (let k = 1; k < this.t.length; k++) if (!(this.t[k] > this.t[k - 1])) return false; return true; }
}
window.Plot = Plot; window.fmtNum = fmt; window.fmtUTC = fmtUTC; window.fmtMET = fmtMET;
