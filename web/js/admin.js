// Admin map: every device live from the server's SSE stream (GET /api/v1/stream?token=).
// Each event is JSON; a position is read from {device|id|device_id, t, x, y, cov | cov_xx..}.
// {device, removed: true} takes a forgotten device off the map. Every (re)connection
// starts with the server's snapshot of the devices it knows: a device that the snapshot
// does not name within SNAPSHOT_MS of the stream's opening (the server no longer has it:
// a restart) leaves the table, and the others keep their trails and colours (EventSource
// reconnects by itself after a network blip, which had wiped every trail).
import { MapView, ellipse } from './map.js';

const $ = (id) => document.getElementById(id);
const map = new MapView($('map'));
const devices = new Map();
const COLORS = ['#dc2626', '#2563eb', '#16a34a', '#9333ea', '#ea580c', '#0891b2', '#be185d', '#4d7c0f'];
let source = null, colorNext = 0, siteLoaded = false;
/** How long after the stream opens its snapshot may take to name every device, ms. */
const SNAPSHOT_MS = 3000;
/** Something to draw: set by every change of the devices, cleared by a redraw. */
let dirty = true;

function read(ev) {
  let m; try { m = JSON.parse(ev.data); } catch { return; }
  if (m.removed) { drop(m.device); return; } // the device was forgotten (DELETE /api/v1/devices/{id})
  for (const p of Array.isArray(m.positions) ? m.positions.map((q) => ({ device: m.device, ...q })) : [m]) {
    const id = p.device ?? p.device_id ?? p.id;
    const pos = p.position || p.fix || p;
    if (id === undefined || !Number.isFinite(pos.x) || !Number.isFinite(pos.y)) continue;
    const cov = pos.cov ? { cov_xx: pos.cov[0][0], cov_xy: pos.cov[0][1], cov_yy: pos.cov[1][1] }
      : { cov_xx: pos.cov_xx, cov_xy: pos.cov_xy, cov_yy: pos.cov_yy };
    let d = devices.get(id);
    if (!d) { d = { label: String(id).slice(0, 8), color: COLORS[colorNext++ % COLORS.length], trail: [], row: null }; devices.set(id, d); }
    // "Seen" is the position's own time (Unix s, the phone's or the server's clock), not
    // when this page received it: a snapshot of an hour-old position says an hour.
    const t = Number.isFinite(p.t) ? p.t * 1000 : Number.isFinite(pos.t) ? pos.t * 1000 : Date.now();
    Object.assign(d, { x: pos.x, y: pos.y, ...cov, seen: t, stale: false });
    d.trail.push([pos.x, pos.y]); if (d.trail.length > 500) d.trail.shift();
    d.changed = true;
  }
  dirty = true;
}

function drop(id) {
  const d = devices.get(id);
  if (!d) return;
  d.row?.remove();
  devices.delete(id);
  dirty = true;
}

function clearDevices() {
  for (const id of [...devices.keys()]) drop(id);
}

function setStatus(text) { $('status').textContent = text; }

/** The server sends every device's latest next (after connecting, or after this page fell
 * behind): the devices it does not name within SNAPSHOT_MS go, the others keep their rows,
 * colours and trails. */
function expectSnapshot(es) {
  for (const d of devices.values()) d.stale = true;
  setTimeout(() => {
    if (source !== es) return;
    for (const [id, d] of [...devices]) if (d.stale) drop(id);
  }, SNAPSHOT_MS);
}

function connect(token) {
  // Another token (or the first): another view of the devices.
  if (source) clearDevices();
  source?.close();
  const url = `api/v1/stream?token=${encodeURIComponent(token)}`;
  const es = new EventSource(url);
  source = es;
  es.onopen = () => {
    if (source !== es) return;
    expectSnapshot(es);
    setStatus('connected');
    if (!siteLoaded) loadSite(); // the server was down when the page loaded
  };
  es.onerror = () => {
    if (source !== es) return;
    if (es.readyState === EventSource.CLOSED) {
      // EventSource gives up for good on an answer that is not a stream (401, 403, 404…):
      // ask once more to tell which.
      setStatus('stream refused: checking why…');
      explain(url, es);
    } else {
      setStatus('stream error: the server is not reachable; retrying…');
    }
  };
  es.onmessage = read;
  for (const type of ['position', 'fix', 'positions', 'device']) es.addEventListener(type, read);
  // This page read the stream too slowly and the server skipped updates for it (a removal
  // among them, perhaps): every device's latest follows, as after connecting.
  es.addEventListener('lagged', (ev) => {
    if (source !== es) return;
    let n = '?';
    try { n = JSON.parse(ev.data).skipped ?? '?'; } catch { /* the count is only for the note */ }
    expectSnapshot(es);
    setStatus(`connected (this page fell behind and missed ${n} updates: the map was reloaded)`);
  });
}

/** Why the stream was refused, said with what to do. */
async function explain(url, es) {
  let code = 0;
  const ctl = new AbortController();
  try { code = (await fetch(url, { signal: ctl.signal, cache: 'no-store' })).status; } catch { code = -1; }
  ctl.abort();
  if (source !== es) return;
  const text = code === 401 || code === 403
    ? `stream error: the server refused the admin token (HTTP ${code}). Enter the token \`tofu serve\` printed (or TOFU_ADMIN_TOKEN) and Connect.`
    : code === -1 ? 'stream error: the server is not reachable. Connect again once it runs.'
      : `stream error: the server refused the stream (HTTP ${code}). Connect to try again.`;
  setStatus(text);
}

function cells(id, d) {
  const e = [d.cov_xx, d.cov_xy, d.cov_yy].every(Number.isFinite) ? ellipse(d.cov_xx, d.cov_xy, d.cov_yy).a.toFixed(2) : '–';
  return [id, d.x.toFixed(2), d.y.toFixed(2), e];
}

function ago(ms) {
  const s = Math.max(0, (Date.now() - ms) / 1000);
  return s < 120 ? `${s.toFixed(0)} s ago` : s < 7200 ? `${(s / 60).toFixed(0)} min ago` : `${(s / 3600).toFixed(0)} h ago`;
}

/** Rows are made once per device and updated in place; the map is redrawn only when a
 * device changed (or the canvas size did). */
function render() {
  const body = $('devices');
  for (const [id, d] of devices) {
    if (!d.row) {
      d.row = document.createElement('tr');
      for (let i = 0; i < 5; i++) d.row.append(document.createElement('td'));
      body.append(d.row);
      d.changed = true;
    }
    const tds = d.row.children;
    if (d.changed) { cells(id, d).forEach((v, i) => { tds[i].textContent = v; }); d.changed = false; }
    const seen = ago(d.seen);
    if (tds[4].textContent !== seen) tds[4].textContent = seen;
  }
  const c = $('map'), size = `${c.clientWidth}x${c.clientHeight}`;
  if (dirty || size !== map.lastSize || map.image !== map.lastImage) {
    const list = [...devices.values()];
    map.fit(list.flatMap((d) => [[d.x, d.y], ...d.trail.slice(-50)]));
    map.draw(list);
    map.lastSize = size; map.lastImage = map.image;
    dirty = false;
  }
  setTimeout(() => requestAnimationFrame(render), 250);
}

/** The site's anchors and floor plan on the map; tried again when the stream connects. */
async function loadSite() {
  try {
    const r = await fetch('api/v1/site', { cache: 'no-store' });
    if (r.ok) { map.setSite(await r.json(), r.url); siteLoaded = true; dirty = true; }
  } catch { /* map without the site, for now */ }
}

(async () => {
  await loadSite();
  dirty = true;
  // A token in the URL wins over a saved one (which may be stale or wrong).
  $('token').value = new URLSearchParams(location.search).get('token') || localStorage.getItem('tofu.admin') || '';
  $('login').onsubmit = (ev) => { ev.preventDefault(); localStorage.setItem('tofu.admin', $('token').value); connect($('token').value); };
  if ($('token').value) connect($('token').value);
  render();
})();
