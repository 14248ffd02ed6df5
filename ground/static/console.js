// vleo-hil operator console. Data arrive by server-sent events (/api/stream) at >= 10 Hz.
'use strict';
const state = { dict: null, byId: {}, rows: {}, plots: [], frames: 0, rateCount: 0, lastSnap: null,
  cmds: {}, pending: null, track: [] };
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
  const byName = Object.fromEntries(state.dict.channels.map(c => [c.name, c]));
  const box = document.getElementById('plots');
  for (const [title, names] of PLOTS) {
    const cv = el('canvas', { width: 520, height: 190, 'data-title': title }); box.appendChild(cv);
    const chans = names.map(n => byName[n]);
    const p = new Plot(cv, title, chans, { windowS: title === 'Altitude history' ? 6 * 3600 : 600 });
    p.ids = chans.map(c => c.id); state.plots.push(p);
  }
  setupCommands(); setupExport(); setupParams();
  // altitude history from the archive (the stream only carries what arrives after load)
  try { const h = await api('/api/history?channel=pos.alt_km'); const p = state.plots.find(x => x.title === 'Altitude history');
    for (const [t, v] of h.points) p.push(0, t / 1e9, v); } catch (e) { /* empty archive */ }
  const es = new EventSource('/api/stream');
  es.onmessage = ev => { apply(JSON.parse(ev.data)); };
  es.onerror = () => { setBadge('link-status', 'console stream lost', 'bad'); };
  setInterval(() => { document.getElementById('rate').textContent = `update ${state.rateCount} Hz`;
    state.rate = state.rateCount; state.rateCount = 0; }, 1000);
  requestAnimationFrame(drawLoop);
}

function drawLoop() { for (const p of state.plots) p.draw(); drawTrack(); requestAnimationFrame(drawLoop); }

function setBadge(id, text, cls) { const b = document.getElementById(id); b.textContent = text;
  b.className = 'badge ' + (cls || ''); }

function apply(s) {
  state.frames++; state.rateCount++; state.lastSnap = s;
  const tNow = s.t_ns;
  document.getElementById('simtime').textContent = `t = ${(tNow / 1e9).toFixed(1)} s`;
  const mode = s.link.mode === null ? '?' : (state.dict.modes[s.link.mode] || s.link.mode);
  setBadge('mode', `mode: ${mode}`);
  const age = s.link.age_s;
  if (age === null) setBadge('link-status', 'link: no data', 'bad');
  else if (age > 5) setBadge('link-status', `link: LOS / silent ${age.toFixed(0)} s`, 'bad');
  else setBadge('link-status', `link: up (${s.link.messages_total} msgs)`, 'ok');
  updateValues(s, tNow, age);
  for (const [cid, pts] of Object.entries(s.new)) for (const p of state.plots) {
    const i = p.ids.indexOf(+cid); if (i >= 0) for (const [t, v] of pts) p.push(i, t / 1e9, v); }
  updateAlarms(s.alarms); updateEvents(s.events); updateCommands(s.commands); updateLink(s);
  updateParams(s.params);
  for (const x of s.track) state.track.push(x); if (state.track.length > 20000) state.track.splice(0, 5000);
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
    if (!li) { li = el('li', { 'data-channel': a.channel }); li.appendChild(el('span', { class: 'txt' })); ul.appendChild(li); }
    li.className = (a.level === 2 ? 'red' : 'yellow') + (a.acked ? ' acked' : '');
    li.firstChild.textContent = `${a.level === 2 ? 'RED' : 'YELLOW'} ${a.channel} = ${fmtNum(a.value)} (${a.state}${a.acked ? ', acked' : ''})`;
    let b = li.querySelector('button.ack');
    if (!a.acked && !b) { b = el('button', { class: 'ack', 'data-channel': a.channel }, 'Ack');
      b.onclick = () => api('/api/alarm/ack', { channel: a.channel }).catch(e => alert(e.message)); li.appendChild(b); }
    if (a.acked && b) b.remove();
  }
  for (const li of [...ul.querySelectorAll('li[data-channel]')]) if (!seen.has(li.dataset.channel)) li.remove();
}

function updateEvents(events) {
  const ol = document.getElementById('events');
  for (const e of events) { const li = el('li', { class: `sev-${e.severity} kind-${e.kind}` },
    `${(e.t_ns / 1e9).toFixed(1)} s [${e.kind}] ${e.text}`); ol.insertBefore(li, ol.firstChild); }
  while (ol.children.length > 300) ol.removeChild(ol.lastChild);
}

function updateCommands(cmds) {
  const sig = JSON.stringify(cmds); if (sig === state.cmdSig) return; state.cmdSig = sig;
  const tb = document.querySelector('#cmd-history tbody'); tb.replaceChildren();
  for (const c of cmds.slice().reverse()) { const tr = el('tr', { 'data-id': c.id, 'data-status': c.status });
    tr.append(el('td', {}, c.id), el('td', {}, `${c.name} ${JSON.stringify(c.params)}`), el('td', { class: c.status }, c.status),
      el('td', {}, c.result || '')); tb.appendChild(tr); }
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
    ul.appendChild(el('li', {}, `${now ? 'NOW ' : ''}AOS ${(p.aos_t_ns / 1e9).toFixed(0)} s, LOS ${(p.los_t_ns / 1e9).toFixed(0)} s, max el ${p.max_el_deg.toFixed(1)} deg`)); }
}

function drawTrack() {
  const cv = document.getElementById('track'), ctx = cv.getContext('2d'), W = cv.width, H = cv.height;
  ctx.clearRect(0, 0, W, H); ctx.strokeStyle = '#2a3340'; ctx.lineWidth = 1; ctx.fillStyle = '#7b8794'; ctx.font = '10px sans-serif';
  const X = lon => (lon + 180) / 360 * W, Y = lat => (90 - lat) / 180 * H;
  for (let lon = -180; lon <= 180; lon += 30) { ctx.beginPath(); ctx.moveTo(X(lon), 0); ctx.lineTo(X(lon), H); ctx.stroke(); }
  for (let lat = -90; lat <= 90; lat += 30) { ctx.beginPath(); ctx.moveTo(0, Y(lat)); ctx.lineTo(W, Y(lat)); ctx.stroke(); ctx.fillText(`${lat}`, 2, Y(lat) - 2); }
  const s = state.lastSnap;
  if (s && s.station) { ctx.fillStyle = '#e5c07b'; ctx.fillRect(X(s.station.lon_deg) - 3, Y(s.station.lat_deg) - 3, 6, 6); }
  ctx.fillStyle = '#61afef'; const tr = state.track;
  for (let i = 0; i < tr.length; i++) { ctx.fillRect(X(tr[i][2]) - 1, Y(tr[i][1]) - 1, 2, 2); }
  if (tr.length) { const p = tr[tr.length - 1]; ctx.fillStyle = '#e06c75'; ctx.beginPath(); ctx.arc(X(p[2]), Y(p[1]), 4, 0, 7); ctx.fill();
    ctx.fillText(`${p[1].toFixed(2)}, ${p[2].toFixed(2)}  ${p[3].toFixed(1)} km`, 8, H - 6); }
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
