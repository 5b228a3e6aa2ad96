// Admin map: every device live from the server's SSE stream (GET /api/v1/stream?token=).
// Each event is JSON; a position is read from {device|id|device_id, x, y, cov | cov_xx..}.
// {device, removed: true} takes a forgotten device off the map.
import { MapView, ellipse } from './map.js';

const $ = (id) => document.getElementById(id);
const map = new MapView($('map'));
const devices = new Map();
const COLORS = ['#dc2626', '#2563eb', '#16a34a', '#9333ea', '#ea580c', '#0891b2', '#be185d', '#4d7c0f'];
let source = null;

function read(ev) {
  let m; try { m = JSON.parse(ev.data); } catch { return; }
  if (m.removed) { devices.delete(m.device); return; } // the device was forgotten (DELETE /api/v1/devices/{id})
  for (const p of Array.isArray(m.positions) ? m.positions.map((q) => ({ device: m.device, ...q })) : [m]) {
    const id = p.device ?? p.device_id ?? p.id;
    const pos = p.position || p.fix || p;
    if (id === undefined || !Number.isFinite(pos.x) || !Number.isFinite(pos.y)) continue;
    const cov = pos.cov ? { cov_xx: pos.cov[0][0], cov_xy: pos.cov[0][1], cov_yy: pos.cov[1][1] }
      : { cov_xx: pos.cov_xx, cov_xy: pos.cov_xy, cov_yy: pos.cov_yy };
    const d = devices.get(id) || { label: String(id).slice(0, 8), color: COLORS[devices.size % COLORS.length], trail: [] };
    Object.assign(d, { x: pos.x, y: pos.y, ...cov, seen: Date.now() });
    d.trail.push([pos.x, pos.y]); if (d.trail.length > 500) d.trail.shift();
    devices.set(id, d);
  }
}

function connect(token) {
  source?.close();
  source = new EventSource(`api/v1/stream?token=${encodeURIComponent(token)}`);
  source.onopen = () => { $('status').textContent = 'connected'; };
  source.onerror = () => { $('status').textContent = 'stream error (wrong token or server down); retrying…'; };
  source.onmessage = read;
  for (const type of ['position', 'fix', 'positions', 'device']) source.addEventListener(type, read);
}

function render() {
  map.draw([...devices.values()]);
  $('devices').replaceChildren(...[...devices.entries()].map(([id, d]) => {
    const tr = document.createElement('tr');
    const e = [d.cov_xx, d.cov_xy, d.cov_yy].every(Number.isFinite) ? ellipse(d.cov_xx, d.cov_xy, d.cov_yy).a.toFixed(2) : '–';
    for (const v of [id, d.x.toFixed(2), d.y.toFixed(2), e, `${((Date.now() - d.seen) / 1000).toFixed(0)} s ago`]) {
      const td = document.createElement('td'); td.textContent = v; tr.append(td);
    }
    return tr;
  }));
  setTimeout(() => requestAnimationFrame(render), 250);
}

(async () => {
  try {
    const r = await fetch('api/v1/site');
    if (r.ok) map.setSite(await r.json(), r.url);
  } catch { /* map without the site */ }
  $('token').value = localStorage.getItem('tofu.admin') || new URLSearchParams(location.search).get('token') || '';
  $('login').onsubmit = (ev) => { ev.preventDefault(); localStorage.setItem('tofu.admin', $('token').value); connect($('token').value); };
  if ($('token').value) connect($('token').value);
  render();
})();
