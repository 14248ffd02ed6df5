// Small canvas time-series plot: several signals, yellow/red limit lines. No dependencies.
'use strict';
const PALETTE = ['#61afef', '#98c379', '#c678dd', '#56b6c2', '#d19a66', '#e06c75', '#abb2bf'];

class Series {
  constructor(name, cap) { this.name = name; this.t = new Float64Array(cap); this.v = new Float64Array(cap);
    this.n = 0; this.head = 0; this.cap = cap; }
  push(t, v) { this.t[this.head] = t; this.v[this.head] = v; this.head = (this.head + 1) % this.cap;
    if (this.n < this.cap) this.n++; }
  *points() { const s = (this.head - this.n + this.cap) % this.cap;
    for (let i = 0; i < this.n; i++) { const k = (s + i) % this.cap; yield [this.t[k], this.v[k]]; } }
}

class Plot {
  // channels: [{name, unit, yellow, red}]
  constructor(canvas, title, channels, opts = {}) {
    this.c = canvas; this.ctx = canvas.getContext('2d'); this.title = title;
    this.channels = channels; this.windowS = opts.windowS || 600; this.dirty = true;
    this.series = channels.map(ch => new Series(ch.name, opts.cap || 4000));
  }
  push(i, tS, v) { this.series[i].push(tS, v); this.dirty = true; }
  draw() {
    if (!this.dirty) return; this.dirty = false;
    const ctx = this.ctx, W = this.c.width, H = this.c.height, L = 52, R = 8, T = 16, B = 18;
    ctx.clearRect(0, 0, W, H);
    let tmax = -Infinity, t0 = Infinity, vmin = Infinity, vmax = -Infinity;
    for (const s of this.series) if (s.n) { tmax = Math.max(tmax, s.t[(s.head - 1 + s.cap) % s.cap]);
      t0 = Math.min(t0, s.t[(s.head - s.n + s.cap) % s.cap]); }
    if (!isFinite(tmax)) { ctx.fillStyle = '#7b8794'; ctx.fillText(this.title + ' (no data)', L, T); return; }
    const tmin = Math.max(t0, tmax - this.windowS);
    for (const s of this.series) for (const [t, v] of s.points()) if (t >= tmin) {
      vmin = Math.min(vmin, v); vmax = Math.max(vmax, v); }
    const limits = [];
    for (const ch of this.channels) {
      for (const [lvl, col] of [['yellow', '#e5c07b'], ['red', '#e06c75']]) {
        const lim = ch[lvl]; if (!lim) continue;
        for (const x of lim) if (isFinite(x) && !limits.some(l => l.v === x && l.col === col)) limits.push({v: x, col});
      }
    }
    // show limits only if they are near the data (within 3x the data span)
    const span0 = Math.max(vmax - vmin, Math.abs(vmax) * 1e-3, 1e-12);
    const shown = limits.filter(l => l.v > vmin - 3 * span0 && l.v < vmax + 3 * span0);
    for (const l of shown) { vmin = Math.min(vmin, l.v); vmax = Math.max(vmax, l.v); }
    if (vmax - vmin < 1e-12) { vmin -= 1; vmax += 1; }
    const pad = 0.05 * (vmax - vmin); vmin -= pad; vmax += pad;
    const X = t => L + (t - tmin) / (tmax - tmin || 1) * (W - L - R);
    const Y = v => T + (vmax - v) / (vmax - vmin) * (H - T - B);
    ctx.strokeStyle = '#2a3340'; ctx.fillStyle = '#7b8794'; ctx.font = '10px sans-serif'; ctx.lineWidth = 1;
    for (let k = 0; k <= 4; k++) { const v = vmin + k * (vmax - vmin) / 4, y = Y(v);
      ctx.beginPath(); ctx.moveTo(L, y); ctx.lineTo(W - R, y); ctx.stroke();
      ctx.fillText(fmt(v), 2, y + 3); }
    ctx.fillText(`${fmt(tmin)} s`, L, H - 4); ctx.fillText(`${fmt(tmax)} s`, W - R - 60, H - 4);
    ctx.setLineDash([5, 4]);
    for (const l of shown) { ctx.strokeStyle = l.col; ctx.beginPath(); ctx.moveTo(L, Y(l.v)); ctx.lineTo(W - R, Y(l.v)); ctx.stroke(); }
    ctx.setLineDash([]); ctx.lineWidth = 1.5;
    this.series.forEach((s, i) => { ctx.strokeStyle = PALETTE[i % PALETTE.length]; ctx.beginPath(); let first = true;
      for (const [t, v] of s.points()) { if (t < tmin) continue; const x = X(t), y = Y(v);
        if (first) { ctx.moveTo(x, y); first = false; } else ctx.lineTo(x, y); }
      ctx.stroke(); });
    ctx.fillStyle = '#d8dee9'; ctx.fillText(this.title, L, 11);
    let x = L + ctx.measureText(this.title).width + 12;
    this.channels.forEach((ch, i) => { ctx.fillStyle = PALETTE[i % PALETTE.length];
      const lab = `${ch.name} [${ch.unit}]`; ctx.fillText(lab, x, 11); x += ctx.measureText(lab).width + 10; });
  }
}
function fmt(v) { const a = Math.abs(v); if (a === 0) return '0';
  if (a >= 1e5 || a < 1e-3) return v.toExponential(2); return (+v.toPrecision(5)).toString(); }
window.Plot = Plot; window.fmtNum = fmt;
