// vleo-hil operator console. Data arrive by server-sent events (/api/stream) at >= 10 Hz.
'use strict';
const state = { dict: null, byId: {}, rows: {}, plots: [], frames: 0, rateCount: 0, lastSnap: null,
  cmds: {}, pending: null, track: [], latest: {} };
window.__vleo = state;

const PLOTS = [
  ['Body rates', ['att.omega_x_radps', 'att.omega_y_radps', 'att.omega_z_radps']],
  ['Pointing error', ['att.pointing_err_deg']],
  ['ABEP voltage', ['abep.voltage_cmd_V', 'abep.voltage_V']],
  ['Power', ['abep.power_W', 'power.solar_W']],
  ['Wheel speeds', ['rw0.speed_rpm', 'rw1.speed_rpm', 'rw2.speed_rpm', 'rw3.speed_rpm']],
  ['Altitude history', ['pos.alt_km']],
];

function el(tag, attrs = {}, text) { const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v); if (text !== undefined) e.textContent = text; return e; }

// every POST carries the session's CSRF token (GET /api/session; a page of another
// origin cannot read it), and JSON only
let csrfToken = null;
async function csrf() {
  if (csrfToken === null) { const r = await fetch('/api/session'); csrfToken = (await r.json()).csrf || ''; }
  return csrfToken;
}

async function api(path, body) {
  const opt = body === undefined ? {} : { method: 'POST', headers: { 'Content-Type': 'application/json', 'X-CSRF-Token': await csrf() }, body: JSON.stringify(body) };
  const r = await fetch(path, opt); const j = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(j.error || r.statusText); return j;
}

async function init() {
  state.dict = await api('/api/dict');
  for (const ch of state.dict.channels) state.byId[ch.id] = ch;
  const first = await api('/api/snapshot'); state.epoch = first.epoch_unix_s || 0;
  const byName = Object.fromEntries(state.dict.channels.map(c => [c.name, c]));
  const box = document.getElementById('plots');
  for (const [title, names] of PLOTS) {
    const div = el('div'); box.appendChild(div);
    const chans = names.map(n => byName[n]);
    const p = new Plot(div, title, chans, { windowS: title === 'Altitude history' ? 6 * 3600 : 600, epoch: state.epoch });
    p.ids = chans.map(c => c.id); state.plots.push(p);
  }
  setupCommands(); setupExport(); setupParams(); setupEventFilter();
  try { state.coast = (await (await fetch('/static/vendor/coastline_110m.json')).json()).lines; } catch (e) { state.coast = []; }
  // history from the archive (the stream only carries what arrives after load); the plots
  // merge it with the live samples in time order
  for (const p of state.plots) p.ids.forEach(async (cid, i) => {
    try { const h = await api(`/api/history?channel=${encodeURIComponent(state.byId[cid].name)}`);
      for (const [t, v] of h.points) p.push(i, t / 1e9, v); } catch (e) { /* empty archive */ } });
  const es = new EventSource('/api/stream');
  es.onmessage = ev => { apply(JSON.parse(ev.data)); };
  es.onerror = () => { setBadge('link-status', 'console stream lost', 'bad'); };
  setInterval(() => { document.getElementById('rate').textContent = `update ${state.rateCount} Hz`;
    state.rate = state.rateCount; state.rateCount = 0; }, 1000);
  requestAnimationFrame(drawLoop);
}

function drawLoop() { for (const p of state.plots) p.draw(); if (state.trackDirty) { state.trackDirty = false; drawTrack(); }
  requestAnimationFrame(drawLoop); }

function setBadge(id, text, cls) { const b = document.getElementById(id); b.textContent = text;
  b.className = 'badge ' + (cls || ''); }

function apply(s) {
  state.frames++; state.rateCount++; state.lastSnap = s;
  const tNow = s.t_ns;
  const tS = tNow / 1e9;
  document.getElementById('simtime').textContent = `${fmtUTC(state.epoch + tS, true)} UTC  MET ${fmtMET(tS)}`;
  const mode = s.link.mode === null ? '?' : (state.dict.modes[s.link.mode] || s.link.mode);
  setBadge('mode', `mode: ${mode}`);
  const age = s.link.age_s;
  if (age === null) setBadge('link-status', 'link: no data', 'bad');
  else if (age > 5) setBadge('link-status', `link: LOS / silent ${age.toFixed(0)} s`, 'bad');
  else setBadge('link-status', `link: up (${s.link.messages_total} msgs)`, 'ok');
  updateValues(s, tNow, age);
  for (const [cid, pts] of Object.entries(s.new)) for (const p of state.plots) {
    const i = p.ids.indexOf(+cid); if (i >= 0) for (const [t, v] of pts) p.push(i, t / 1e9, v); }
  updateAlarms(s.alarms); updateEvents(s.events); updateCommands(s.commands); updateLink(s); updateRealtime();
  updateParams(s.params);
  for (const x of s.track) state.track.push(x); if (state.track.length > 20000) state.track.splice(0, 5000);
  if (s.track.length || !state.trackDrawn) { state.trackDirty = true; state.trackDrawn = true; }
}

function updateValues(s, tNow, linkAge) {
  const tb = document.querySelector('#values tbody');
  for (const [cid, [v, t, lvl]] of Object.entries(s.values)) {
    let r = state.rows[cid];
    if (!r) { const ch = state.byId[cid]; r = el('tr', { 'data-channel': ch.name, title: ch.description });
      r.append(el('td', {}, ch.name), el('td', { class: 'num val' }), el('td', {}, ch.unit), el('td', { class: 'num age' }));
      state.rows[cid] = r;
      const after = Object.keys(state.rows).map(Number).filter(k => k > +cid).sort((a, b) => a - b)[0];
      if (after !== undefined && state.rows[after].parentNode) tb.insertBefore(r, state.rows[after]); else tb.appendChild(r); }
    state.latest[state.byId[cid].name] = [v, lvl];
    r.children[1].textContent = fmtNum(v);
    const ageS = (tNow - t) / 1e9; r.children[3].textContent = ageS.toFixed(1);
    const stale = ageS > 10 || (linkAge !== null && linkAge > 5);
    r.className = (lvl === 2 ? 'red' : lvl === 1 ? 'yellow' : '') + (stale ? ' stale' : '');
  }
}

function updateAlarms(alarms) {
  // keyed update: the list is not rebuilt every frame, so the Ack buttons stay clickable
  const ul = document.getElementById('alarms'); const seen = new Set();
  let none = ul.querySelector('li.none');
  if (!alarms.length && !none) { none = el('li', { class: 'none muted' }, 'no alarms'); ul.appendChild(none); }
  if (alarms.length && none) none.remove();
  for (const a of alarms) {
    seen.add(a.channel);
    let li = ul.querySelector(`li[data-channel="${a.channel}"]`);
    if (!li) { li = el('li', { 'data-channel': a.channel });
      li.append(el('span', { class: 'lvl' }), el('span', { class: 'txt' }), el('span', { class: 'count' }), el('span', { class: 'when muted' }));
      ul.appendChild(li); }
    li.className = (a.level === 2 ? 'red' : 'yellow') + (a.acked ? ' acked' : '') + ` ${a.state}`;
    li.dataset.count = a.count;
    li.querySelector('.lvl').textContent = a.level === 2 ? 'RED' : 'YELLOW';
    li.querySelector('.txt').textContent = ` ${a.channel} = ${fmtNum(a.value)} ${a.unit} (${a.state}${a.acked ? ', acked' : ''})`;
    li.querySelector('.count').textContent = a.count > 1 ? ` \u00d7${a.count}` : '';
    li.querySelector('.when').textContent = ` since ${fmtUTC(state.epoch + a.first_t_ns / 1e9)}`;
    let b = li.querySelector('button.ack');
    if (!a.acked && !b) { b = el('button', { class: 'ack', 'data-channel': a.channel }, 'Ack');
      b.onclick = () => api('/api/alarm/ack', { channel: a.channel }).catch(e => alert(e.message)); li.appendChild(b); }
    if (a.acked && b) b.remove();
  }
  for (const li of [...ul.querySelectorAll('li[data-channel]')]) if (!seen.has(li.dataset.channel)) li.remove();
}

const SEVERITY = ['EMERGENCY', 'ALERT', 'CRITICAL', 'ERROR', 'WARNING', 'NOTICE', 'INFO', 'DEBUG'];
function setupEventFilter() {
  const sev = document.getElementById('ev-severity'), kind = document.getElementById('ev-kind');
  SEVERITY.forEach((n, i) => sev.appendChild(el('option', { value: i }, `${i} ${n}${i < 7 ? ' and worse' : ' (all)'}`)));
  sev.value = 7;
  for (const k of ['all', 'alarm', 'security', 'command', 'gap', 'link', 'operator', 'statustext', 'fsw_event'])
    kind.appendChild(el('option', { value: k }, k));
  const apply = () => { for (const li of document.querySelectorAll('#events li')) filterEvent(li); };
  sev.onchange = apply; kind.onchange = apply;
}
function filterEvent(li) {
  const sev = +document.getElementById('ev-severity').value, kind = document.getElementById('ev-kind').value;
  li.hidden = +li.dataset.severity > sev || (kind !== 'all' && li.dataset.kind !== kind);
}

// The FSW sends each typed event twice: as STATUSTEXT (50-character chunks, for stock
// MAVLink tools) and then as VLEO_EVENT. Both stay in the archive; the log shows the typed
// one, with its fields, in place of the chunks it repeats.
let textRun = { t_ns: null, text: '', lis: [] };
function supersedeText(e) {
  if (textRun.t_ns !== e.t_ns || !textRun.lis.length || !e.text.startsWith(textRun.text)) return;
  for (const li of textRun.lis) li.remove();
  textRun = { t_ns: null, text: '', lis: [] };
}
function updateEvents(events) {
  const ol = document.getElementById('events');
  for (const e of events) {
    if (e.kind === 'fsw_event') supersedeText(e);
    const li = el('li', { class: `sev-${e.severity} kind-${e.kind}`, 'data-severity': e.severity, 'data-kind': e.kind },
      `${fmtUTC(state.epoch + e.t_ns / 1e9)} ${SEVERITY[e.severity] || e.severity} [${e.kind}] ${e.text}`);
    if (e.kind === 'fsw_event') { li.dataset.name = e.name; li.title = [e.name, ...Object.entries(e.fields || {}).map(([k, v]) => `${k}=${v}`)].join(' '); }
    if (e.kind === 'statustext') {
      if (textRun.t_ns !== e.t_ns) textRun = { t_ns: e.t_ns, text: '', lis: [] };
      textRun.text += e.text; textRun.lis.push(li);
    } else textRun = { t_ns: null, text: '', lis: [] };
    filterEvent(li); ol.insertBefore(li, ol.firstChild); }
  while (ol.children.length > 500) ol.removeChild(ol.lastChild);
}

function updateCommands(cmds) {
  const sig = JSON.stringify(cmds); if (sig === state.cmdSig) return; state.cmdSig = sig;
  const tb = document.querySelector('#cmd-history tbody'); tb.replaceChildren();
  for (const c of cmds.slice().reverse()) { const tr = el('tr', { 'data-id': c.id, 'data-status': c.status });
    const why = [c.result, c.mode ? `mode ${c.mode}` : '', c.reason].filter(Boolean).join(' \u2013 ');
    tr.append(el('td', {}, c.id), el('td', { title: c.source || 'console' }, `${c.name} ${JSON.stringify(c.params)}`),
      el('td', { class: c.status }, c.status), el('td', { class: 'why' }, why)); tb.appendChild(tr); }
}

// what the FSW reports in VLEO_LINK, not what the ground assumes
function signingText(L) {
  if (L.signing === null || L.signing === undefined) return '? (no VLEO_LINK yet)';
  if (!L.signing) return 'OFF (FSW --unsigned)';
  return L.key_id === L.ground_key_id ? `on, key ${L.key_id}` : `on, key ${L.key_id} (ground ${L.ground_key_id || 'unsigned'})`;
}

function updateLink(s) {
  const dl = document.getElementById('link'); dl.replaceChildren();
  const L = s.link, sc = L.sc || {};
  const items = [['messages', L.messages_total], ['heartbeats', L.heartbeats], ['seq gaps', L.gaps],
    ['frames missing', L.frames_missing], ['lost (tx count)', L.lost_total], ['security events', L.security_events],
    ['signing (FSW)', signingText(L)], ['SC backlog', sc.backlog ?? '?'], ['SC cmds accepted', sc.accepted ?? '?'],
    ['SC rejected', sc.rejected_total ?? '?'], ['last frame', L.age_s === null ? '-' : `${L.age_s.toFixed(1)} s ago`]];
  for (const [k, v] of items) dl.append(el('dt', {}, k), el('dd', {}, String(v)));
  const ul = document.getElementById('passes'); ul.replaceChildren();
  if (!s.station) ul.appendChild(el('li', { class: 'muted' }, 'no station configured'));
  else if (!s.passes.length) ul.appendChild(el('li', { class: 'muted' }, 'no pass predicted (need orbit)'));
  for (const p of s.passes) { const now = p.aos_t_ns <= s.t_ns && s.t_ns <= p.los_t_ns;
    ul.appendChild(el('li', {}, `${now ? 'NOW ' : ''}AOS ${fmtUTC(state.epoch + p.aos_t_ns / 1e9)}, LOS ${fmtUTC(state.epoch + p.los_t_ns / 1e9)} UTC, max el ${p.max_el_deg.toFixed(1)}\u00b0`)); }
}

// the FSW's real-time figures (sent on its disciplined clock only) and the verdict from
// their limit levels; in lockstep none arrive and the panel says so
const RT_ITEMS = [['clock offset', 'fsw.clock_offset_ms', 'ms'], ['cycle start late (1 s max)', 'fsw.cycle_late_ms', 'ms'],
  ['overruns', 'fsw.overruns', ''], ['overrun share', 'fsw.overrun_pct', '%'], ['clock steps', 'fsw.clock_steps', ''],
  ['holdover', 'fsw.time_holdover', '']];
function updateRealtime() {
  const L = state.latest, dl = document.getElementById('rt'), p = document.getElementById('rt-verdict');
  if (L['fsw.cycle_late_ms'] === undefined) return;
  dl.replaceChildren();
  const bad = [];
  for (const [label, name, unit] of RT_ITEMS) {
    const x = L[name]; const v = x === undefined ? '?' : `${fmtNum(x[0])}${unit ? ' ' + unit : ''}`;
    const dd = el('dd', { 'data-channel': name }, v);
    if (x !== undefined && x[1] > 0) { dd.className = x[1] === 2 ? 'red' : 'yellow'; if (name !== 'fsw.overruns') bad.push(label); }
    dl.append(el('dt', {}, label), dd);
  }
  p.textContent = bad.length ? `real time NOT kept (${bad.join(', ')})` : 'real time kept';
  p.className = bad.length ? 'bad' : 'ok';
}

function footprint(lat0, lon0, altKm, maskDeg) {
  // station visibility circle: Earth central angle where elevation = mask at this altitude
  const R = 6378.137, eps = maskDeg * Math.PI / 180;
  const lam = Math.acos(R * Math.cos(eps) / (R + altKm)) - eps, p1 = lat0 * Math.PI / 180, l1 = lon0 * Math.PI / 180, out = [];
  for (let k = 0; k <= 72; k++) { const b = k * 5 * Math.PI / 180;
    const p2 = Math.asin(Math.sin(p1) * Math.cos(lam) + Math.cos(p1) * Math.sin(lam) * Math.cos(b));
    const l2 = l1 + Math.atan2(Math.sin(b) * Math.sin(lam) * Math.cos(p1), Math.cos(lam) - Math.sin(p1) * Math.sin(p2));
    out.push([((l2 * 180 / Math.PI + 540) % 360) - 180, p2 * 180 / Math.PI]); }
  return out;
}

function drawTrack() {
  const cv = document.getElementById('track'), ctx = cv.getContext('2d');
  const W = cv.clientWidth || 720, H = Math.round(W / 2);
  if (cv.width !== W || cv.height !== H) { cv.width = W; cv.height = H; }
  ctx.fillStyle = '#0b1622'; ctx.fillRect(0, 0, W, H);
  const X = lon => (lon + 180) / 360 * W, Y = lat => (90 - lat) / 180 * H;
  const line = (pts, close) => { ctx.beginPath(); let prev = null;
    for (const [lon, lat] of pts) { if (prev === null || Math.abs(lon - prev) > 180) ctx.moveTo(X(lon), Y(lat)); else ctx.lineTo(X(lon), Y(lat)); prev = lon; }
    if (close) ctx.closePath(); ctx.stroke(); };
  ctx.strokeStyle = '#1d2b3a'; ctx.lineWidth = 1; ctx.fillStyle = '#7b8794'; ctx.font = '11px system-ui, sans-serif';
  for (let lon = -180; lon <= 180; lon += 30) { ctx.beginPath(); ctx.moveTo(X(lon), 0); ctx.lineTo(X(lon), H); ctx.stroke();
    if (lon > -180 && lon < 180) ctx.fillText(`${lon}\u00b0`, X(lon) + 2, H - 4); }
  for (let lat = -60; lat <= 60; lat += 30) { ctx.beginPath(); ctx.moveTo(0, Y(lat)); ctx.lineTo(W, Y(lat)); ctx.stroke(); ctx.fillText(`${lat}\u00b0`, 2, Y(lat) - 2); }
  ctx.strokeStyle = '#5c7a99'; ctx.lineWidth = 1.2; for (const c of state.coast || []) line(c, false);
  state.coastDrawn = (state.coast || []).length;
  const s = state.lastSnap, tr = state.track, alt = tr.length ? tr[tr.length - 1][3] : 250;
  if (s && s.predicted_track && s.predicted_track.length) {
    ctx.setLineDash([4, 4]); ctx.strokeStyle = '#4b5563'; ctx.lineWidth = 1; line(s.predicted_track.map(p => [p[2], p[1]]), false);
    ctx.setLineDash([]); ctx.strokeStyle = '#98c379'; ctx.lineWidth = 3; let seg = [];
    for (const p of s.predicted_track) { if (p[3]) seg.push([p[2], p[1]]); else if (seg.length) { line(seg, false); seg = []; } }
    if (seg.length) line(seg, false); }
  if (s && s.station) { ctx.strokeStyle = '#e5c07b'; ctx.lineWidth = 1.2; line(footprint(s.station.lat_deg, s.station.lon_deg, alt, s.station.mask_deg), true);
    ctx.fillStyle = '#e5c07b'; ctx.fillRect(X(s.station.lon_deg) - 4, Y(s.station.lat_deg) - 4, 8, 8);
    ctx.fillText(`station (mask ${s.station.mask_deg}\u00b0)`, X(s.station.lon_deg) + 6, Y(s.station.lat_deg) - 6); }
  ctx.fillStyle = '#61afef';
  for (let i = 0; i < tr.length; i++) ctx.fillRect(X(tr[i][2]) - 1, Y(tr[i][1]) - 1, 2, 2);
  if (tr.length) { const p = tr[tr.length - 1]; ctx.fillStyle = '#e06c75'; ctx.beginPath(); ctx.arc(X(p[2]), Y(p[1]), 5, 0, 7); ctx.fill();
    ctx.fillStyle = '#d8dee9'; ctx.fillText(`${p[1].toFixed(2)}\u00b0, ${p[2].toFixed(2)}\u00b0  ${p[3].toFixed(1)} km`, 8, 14); }
  ctx.fillStyle = '#7b8794'; ctx.fillText('coastlines: Natural Earth 1:110m (public domain)', W - 290, 14);
}

function setupCommands() {
  const sel = document.getElementById('cmd-name');
  for (const c of state.dict.commands) sel.appendChild(el('option', { value: c.name }, c.name + (c.hazardous ? ' (hazardous)' : '')));
  const render = () => { const c = state.dict.commands.find(x => x.name === sel.value); const box = document.getElementById('cmd-params');
    box.replaceChildren(); document.getElementById('cmd-desc').textContent = c.description;
    for (const p of c.params) { const lab = el('label', {}, `${p.name} [${p.unit}] (${p.lo} .. ${p.hi}) `);
      const inp = el('input', { type: 'number', name: p.name, min: p.lo, max: p.hi, step: p.integer ? 1 : 'any', required: '' });
      if (p.lo === p.hi) inp.value = p.lo; lab.appendChild(inp); box.appendChild(lab); } };
  sel.onchange = render; render();
  document.getElementById('cmd-form').addEventListener('submit', ev => { ev.preventDefault();
    const c = state.dict.commands.find(x => x.name === sel.value); const err = document.getElementById('cmd-error'); err.textContent = '';
    const params = {}; let bad = [];
    for (const p of c.params) { const inp = document.querySelector(`#cmd-params input[name="${p.name}"]`); const v = Number(inp.value);
      const ok = inp.value !== '' && isFinite(v) && v >= p.lo && v <= p.hi && (!p.integer || Number.isInteger(v));
      inp.classList.toggle('invalid', !ok); if (!ok) bad.push(`${p.name} must be in [${p.lo}, ${p.hi}]${p.integer ? ' (integer)' : ''}`); params[p.name] = v; }
    if (bad.length) { err.textContent = bad.join('; '); return; }
    if (c.hazardous) { state.pending = { name: c.name, params }; document.getElementById('confirm-text').textContent =
        `Hazardous command ${c.name} ${JSON.stringify(params)}: confirm?`; document.getElementById('confirm').hidden = false; }
    else send(c.name, params, false); });
  document.getElementById('confirm-yes').onclick = () => { const p = state.pending; state.pending = null;
    document.getElementById('confirm').hidden = true; if (p) send(p.name, p.params, true); };
  document.getElementById('confirm-no').onclick = () => { state.pending = null; document.getElementById('confirm').hidden = true; };
}

async function send(name, params, confirmed) {
  try { const r = await api('/api/command', { name, params, confirmed }); state.cmds[r.id] = name; }
  catch (e) { document.getElementById('cmd-error').textContent = e.message; }
}

function updateParams(params) {
  const sig = JSON.stringify(params); if (sig === state.paramSig) return; state.paramSig = sig;
  const tb = document.querySelector('#params tbody'); tb.replaceChildren();
  for (const [name, p] of Object.entries(params).sort((a, b) => a[1].index - b[1].index)) {
    const tr = el('tr', { 'data-param': name }); tr.append(el('td', {}, name), el('td', { class: 'num' }, fmtNum(p.value)));
    tr.onclick = () => { document.getElementById('param-name').value = name; document.getElementById('param-value').value = p.value; };
    tb.appendChild(tr); }
}

function setupParams() {
  document.getElementById('param-refresh').onclick = () => api('/api/param/refresh', {}).catch(e => {
    document.getElementById('param-error').textContent = e.message; });
  document.getElementById('param-form').addEventListener('submit', async ev => { ev.preventDefault();
    const err = document.getElementById('param-error'); err.textContent = '';
    const name = document.getElementById('param-name').value.trim(), v = Number(document.getElementById('param-value').value);
    if (!name || !isFinite(v)) { err.textContent = 'name and a finite value required'; return; }
    try { await api('/api/param', { name, value: v }); } catch (e) { err.textContent = e.message; } });
}

function setupExport() {
  for (const fmt of ['csv', 'parquet', 'tlog']) document.getElementById(`export-${fmt}`).onclick = ev => {
    ev.preventDefault(); location.href = `/api/export?fmt=${fmt}`; };
}

init();
