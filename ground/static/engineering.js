// vleo-hil engineering page: fault injection through the ground (see ground/engineering.py).
'use strict';
const eng = { kinds: [], enabled: false, last: null };
window.__eng = eng;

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

function describe() {
  const k = eng.kinds.find(x => x.kind === document.getElementById('fault-kind').value);
  document.getElementById('fault-desc').textContent = k ? `${k.layer}; target: ${k.target}; parameters: ${k.params || 'none'}` : '';
}

function fmtDur(ns) { return ns === null || ns === undefined ? 'until cleared' : `${(ns / 1e9).toFixed(1)} s`; }

async function refresh() {
  const body = document.querySelector('#fault-active tbody'); body.replaceChildren();
  if (!eng.enabled) return;
  try {
    const ans = await api('/api/faults');
    for (const f of ans.faults || []) {
      const tr = el('tr', { 'data-id': f.fault_id });
      for (const v of [f.fault_id, f.kind, f.target, (f.start_ns / 1e9).toFixed(1), fmtDur(f.duration_ns),
        JSON.stringify(f.params || {})]) tr.appendChild(el('td', {}, v));
      const b = el('button', { class: 'fault-clear' }, 'Clear');
      b.onclick = async () => { await api('/api/faults/clear', { fault_id: f.fault_id }).catch(e => showError(e)); refresh(); };
      const td = el('td'); td.appendChild(b); tr.appendChild(td); body.appendChild(tr);
    }
  } catch (e) { showError(e); }
}

function showError(e) { document.getElementById('fault-error').textContent = String(e.message || e); }

async function inject(ev) {
  ev.preventDefault();
  document.getElementById('fault-error').textContent = '';
  document.getElementById('fault-result').textContent = '';
  const durText = document.getElementById('fault-duration').value.trim();
  const parText = document.getElementById('fault-params').value.trim();
  let params = {};
  try { params = parText ? JSON.parse(parText) : {}; } catch (e) { return showError('parameters: not JSON'); }
  const duration_s = durText === '' ? null : Number(durText);
  if (duration_s !== null && !Number.isFinite(duration_s)) return showError('duration: not a number');
  try {
    const ans = await api('/api/faults/inject', { kind: document.getElementById('fault-kind').value,
      target: document.getElementById('fault-target').value.trim(), duration_s, params,
      fault_id: document.getElementById('fault-id').value.trim() });
    eng.last = ans;
    document.getElementById('fault-result').textContent =
      `injected ${ans.fault.fault_id} at tick ${ans.tick} (t = ${(ans.t_ns / 1e9).toFixed(1)} s)`;
  } catch (e) { showError(e); }
  refresh();
}

async function init() {
  const k = await api('/api/faults/kinds');
  eng.kinds = k.kinds; eng.enabled = k.enabled;
  const st = document.getElementById('fault-status');
  st.textContent = k.enabled ? 'faults: connected to the testbed' : 'faults: off (no testbed)';
  st.className = 'badge ' + (k.enabled ? 'ok' : 'bad');
  const sel = document.getElementById('fault-kind'); const vocab = document.querySelector('#fault-vocab tbody');
  for (const x of eng.kinds) {
    sel.appendChild(el('option', { value: x.kind }, x.kind));
    const tr = el('tr'); for (const v of [x.kind, x.layer, x.target, x.params]) tr.appendChild(el('td', {}, v)); vocab.appendChild(tr);
  }
  sel.onchange = describe; describe();
  document.getElementById('fault-inject').disabled = !k.enabled;
  document.getElementById('fault-form').onsubmit = inject;
  document.getElementById('fault-refresh').onclick = refresh;
  document.getElementById('fault-clear-all').onclick = async () => {
    await api('/api/faults/clear', { fault_id: null }).catch(e => showError(e)); refresh(); };
  refresh();
}
init().catch(showError);
