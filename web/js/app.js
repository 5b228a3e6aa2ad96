// The phone view: wasm Tracker fed by the sensors (or the demo walk), on-demand fixes,
// the map, readouts, waypoint taps, gait calibration, trace export, and the test hook
// `window.tofu` (DESIGN.md: start, stop, state, replay).
import init, { Tracker, replay as coreReplay, core_version } from '../pkg/tofu_core.js';
import { MapView } from './map.js';
import { startSensors } from './sensors.js';
import { Api } from './net.js';
import { SessionLog } from './log.js';
import { openQueueStore } from './queue_store.js';

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const CYCLE_S = 0.8; // one ranging cycle (thesis §1.2.4): "traffic saved" counts cycles not used
const FIX_TIMEOUT_MS = 5000;
/** Empty ranging cycles in a row retried at the policy's pace before backing off. */
const EMPTY_CYCLES_AT_PACE = 5;
const POSITIONS_EVERY_MS = 2000;
/** The queue's changes are written to IndexedDB at most this long after they happen, ms (and
 * at once when the page is hidden or left): one transaction a second, not one a position. */
const PERSIST_EVERY_MS = 1000;
/** Memory bounds of a long session (`window.tofu.limits`; tests lower them). `log_lines`:
 * lines of the session log kept for the trace export (~100 lines/s with four sensors at
 * 25 Hz, so about 50 min; older lines are dropped and the export says so); `fix_log`:
 * fix requests kept for `window.tofu.fixLog()`; `queue`: positions kept for the server while
 * offline (the oldest dropped and counted); `chunk`: positions per upload (the server takes
 * at most 10,000 per POST, server/src/serve/api/devices.rs MAX_REPORTS, in a body of at most
 * 1 MiB, and a position with its covariance is ~190 B of JSON: 2000 stay well under; a
 * chunk re-sent after a lost answer is stored once). */
const LIMITS_RT = { log_lines: 800000, fix_log: 2000, queue: 30000, chunk: 2000 };
const LIMITS_DEFAULT = { ...LIMITS_RT };
/** A memory bound of LIMITS_RT as a whole number ≥ 1 (Infinity allowed, but not for `chunk`).
 * A value that is none (NaN, 0, a string that is no number) falls back to the default, once
 * warned about: NaN had lifted the bound altogether, 0 kept one log line, and a `chunk` of 0
 * sent empty uploads without end. */
function limit(key) {
  const v = Number(LIMITS_RT[key]);
  if (v >= 1 && (Number.isFinite(v) || key !== 'chunk')) return Math.floor(v);
  if (!limit.warned?.has(key)) {
    (limit.warned ??= new Set()).add(key);
    console.warn(`tofu.limits.${key} = ${JSON.stringify(LIMITS_RT[key])} is not a whole number ≥ 1: the default ${LIMITS_DEFAULT[key]} applies`);
  }
  return LIMITS_DEFAULT[key];
}

/** The core's default gait profile (crate/src/pdr/gait.rs, thesis eq. 3.3). */
const DEFAULT_GAIT = { slope: 0.5254, intercept: -0.0967 };
const DEFAULT_SETTINGS = { threshold_m: 1.5, hz: 25, site: 'api/v1/site', cal_m: 20 };
/** Bounds of the numeric settings: the core's (threshold_m a positive number of metres) and
 * the Settings inputs' min/max (index.html). `cal_m` 0 (empty) means GPS. */
const LIMITS = {
  threshold_m: { min: 0.1, max: 50, what: 'Fix threshold', unit: 'm' },
  hz: { min: 5, max: 100, what: 'Sensor frequency', unit: 'Hz' },
  cal_m: { min: 1, max: 10000, what: 'Calibration distance', unit: 'm', zero: true },
};
/** Why `v` is not a valid value of setting `key` (null: it is). */
function badSetting(key, v) {
  if (key === 'site') return typeof v === 'string' && v.trim() ? null : 'Site URL: must not be empty';
  const L = LIMITS[key];
  if (!L) return null;
  if (L.zero && v === 0) return null;
  if (typeof v !== 'number' || !Number.isFinite(v) || v < L.min || v > L.max) {
    return `${L.what} must be a number from ${L.min} to ${L.max} ${L.unit}${L.zero ? ' (empty: GPS)' : ''}`;
  }
  return null;
}
/** The stored settings, each bad one (an older version accepted any) replaced by its default
 * and named in `settingsNote`. */
function loadSettings() {
  let stored = {};
  try { stored = JSON.parse(localStorage.getItem('tofu.settings') || '{}') || {}; } catch { stored = {}; }
  // Valid JSON that is no object (`5`, `"x"`, a list) holds no setting: `k in 5` threw, and
  // the page never loaded until the storage was cleared.
  const garbled = typeof stored !== 'object' || Array.isArray(stored);
  if (garbled) stored = {};
  const out = { ...DEFAULT_SETTINGS }, bad = [];
  for (const k of Object.keys(DEFAULT_SETTINGS)) {
    if (!(k in stored)) continue;
    if (badSetting(k, stored[k])) bad.push(`${k} ${JSON.stringify(stored[k])} → ${DEFAULT_SETTINGS[k]}`);
    else out[k] = stored[k];
  }
  if (bad.length || garbled) localStorage.setItem('tofu.settings', JSON.stringify(out));
  const note = bad.length ? `Saved settings out of range were reset to the defaults (${bad.join('; ')}). Check Settings.`
    : garbled ? 'The saved settings were unreadable and were reset to the defaults. Check Settings.' : null;
  return { out, note };
}
const loaded = loadSettings();
const settings = loaded.out;

const app = {
  site: null, siteText: '{"anchors": []}', tracker: null, map: new MapView($('map')), api: new Api(),
  running: false, mode: null, t0_ms: 0, sensors: null, wakeLock: null, wakeLockPending: false, geo: null, cal: null,
  log: new SessionLog(limit('log_lines')), trail: [], truth: null, errSum: 0, errN: 0, lastFix: null, fixStatus: 'no fix',
  pending: false, backoff_ms: 0, nextTry_ms: 0, batch: [], batchDropped: 0, batchRefused: 0, uploadError: null, queueEpoch: 0, uploadNotBefore_ms: 0, chunkCap: Infinity, uploading: false, demoAbort: null, timers: [], registerError: null, noServerNote: false, session: 0, siteFallback: false, emptyCycles: 0,
  armed: false, statusBeforeMark: null, fixLog: [], settingsNote: loaded.note, releaseLock: null,
  // The queue kept across reloads (queue_store.js): 'opening', 'ok' or 'failed' (memory only);
  // `journal` holds the changes not yet written, `restored` the positions loaded at start.
  store: null, storeState: 'opening', journal: { puts: [], dels: [] }, persistTimer: null, storeNoted: false, restored: 0, idleUpload: null, forgetting: false,
};

/** The status line; with Settings open, also under its buttons (on a phone the status is a
 * screen's height above them, and a Save or Forget seemed to do nothing). */
function status(text) {
  $('status').textContent = text;
  if (document.querySelector('details.settings')?.open) $('s-note').textContent = text;
}
function message(text, offerDemo) {
  $('message').hidden = !text;
  $('message-text').textContent = text || '';
  $('message-demo').hidden = !offerDemo;
}

/** Tracker time, s, of a performance.now()-based timestamp (ms). */
const tOf = (ms) => (ms - app.t0_ms) / 1000;
const now = () => tOf(performance.now());

/** Appends a line to the session log (the trace export, `log.js`: a motion sample takes
 * 48 B). Past `limits.log_lines` (800,000: ~43 min of the demo walk, longer on most phones)
 * the oldest tenth is dropped at once and counted. */
function logLine(obj) {
  app.log.maxLines = limit('log_lines');
  app.log.push(obj);
}

/** The site from Settings' URL (the server's by default), else the bundled illustrative one
 * (`fallback`: its anchors are not the server's, so no fix is asked for on it). A site the
 * core refuses (a duplicate anchor id) is passed over like one that did not load, and
 * `refused` says why (it had left the page dead: every Start failed on it). Needs the core
 * loaded (`init()`). */
async function loadSite({ fallback = true } = {}) {
  let refused = null;
  for (const url of fallback ? [settings.site, 'site-default.json'] : [settings.site]) {
    try {
      const r = await fetch(new URL(url, location.href), { cache: 'no-store', signal: AbortSignal.timeout(FIX_TIMEOUT_MS) });
      if (!r.ok) continue;
      const text = await r.text();
      const site = JSON.parse(text);
      if (!Array.isArray(site.anchors)) continue;
      try { makeTracker(text).free(); } catch (e) { refused ??= `${url}: ${e.message}`; continue; }
      return { site, text, base: r.url, fallback: url !== settings.site, refused };
    } catch { /* next */ }
  }
  return fallback ? { site: { anchors: [] }, text: '{"anchors": []}', base: location.href, fallback: true, refused } : null;
}

/** Takes the server's site once it loads (the page started on the bundled one): the map
 * redraws, and the tracker starts again, to be placed by the next fix. 'adopted', 'failed'
 * (not loaded, or refused by the core), or 'later' (stopped, restarted or calibrating). */
async function adoptServerSite() {
  const session = app.session;
  const s = await loadSite({ fallback: false });
  if (!s) return 'failed';
  // Stopped or restarted meanwhile, or a gait calibration walk is on (its steps and GPS fixes
  // live in this tracker): not now.
  if (!app.running || app.session !== session || app.cal) return 'later';
  app.tracker = makeTracker(s.text); // throws on a site the core refuses: then nothing changes
  app.site = s.site; app.siteText = s.text; app.siteFallback = false;
  app.map.setSite(s.site, s.base);
  app.trail = [];
  message(`The site loaded from the server (${s.site.anchors.length} anchors): the position starts again from the next fix.`, false);
  return 'adopted';
}

/** A tracker on `siteText`, with the gait profile last calibrated on this phone. */
function makeTracker(siteText) {
  const tracker = new Tracker(siteText, { threshold_m: settings.threshold_m, mode: 'ondemand' });
  const gait = storedGait();
  if (gait) tracker.set_gait(gait.slope, gait.intercept);
  return tracker;
}

/** A fresh tracker for a session. */
function newTracker() { app.tracker = makeTracker(app.siteText); }

// ------------------------------------------------------------------ samples

function onSample(kind, t_ms, v) {
  if (!app.running || !app.tracker) return;
  const t = tOf(t_ms);
  if (!(t >= 0)) return;
  const tr = app.tracker;
  if (kind === 'orientation') {
    tr.orientation(t, v[0], v[1], v[2], v[3]);
    logLine({ t, type: 'orientation', quat: [v[0], v[1], v[2], v[3]] });
  } else {
    tr[kind](t, v[0], v[1], v[2]);
    logLine({ t, type: kind, x: v[0], y: v[1], z: v[2] });
  }
}

// ------------------------------------------------------------------ fixes

/** After a failed request: the next try waits twice as long as the last (2 s, 4 s, … 30 s). */
function backOff() {
  app.backoff_ms = Math.min(30000, (app.backoff_ms || 1000) * 2);
  app.nextTry_ms = performance.now() + app.backoff_ms;
}

/** Policy loop: asks for a fix when the tracker wants one (uncertainty above the threshold).
 * Without a device (no server at start, a refused registration, or a token the server no
 * longer knows) it registers again, backing off as after a failed fix. */
async function policy() {
  if (!app.running || app.pending) return;
  if (!app.api.device) {
    if (app.mode !== 'sensors' || performance.now() < app.nextTry_ms) return;
    app.pending = true;
    const session = app.session;
    const ok = await ensureDevice();
    app.pending = false;
    // A registration that outlived its session (Stop, then Start) says nothing to the next.
    if (!app.running || app.session !== session) return;
    if (ok && app.noServerNote) { message(''); app.noServerNote = false; }
    // The backoff is reset only by a fix that succeeds: a server that refuses every new
    // token (another instance behind one proxy) gets a registration at most every 30 s.
    if (ok) app.nextTry_ms = 0;
    else backOff();
    return;
  }
  if (app.siteFallback) {
    // Ranges against the bundled site's anchors would place the phone wrongly: first the
    // server's site.
    if (performance.now() < app.nextTry_ms) return;
    app.pending = true;
    const got = await adoptServerSite().catch(() => 'failed');
    app.pending = false;
    if (got === 'later') app.nextTry_ms = performance.now() + 2000;
    if (got === 'failed') {
      app.fixStatus = `no fix (the site did not load from ${settings.site})`;
      backOff();
    }
    return;
  }
  const t = now();
  if (performance.now() < app.nextTry_ms || !app.tracker.wants_fix(t)) return;
  // The uncertainty the decision used: predicted to now, not the last sample's.
  const a = app.tracker.semi_major_at(t);
  const entry = { t, semi_major_m: Number.isFinite(a) ? a : null, threshold_m: settings.threshold_m };
  app.fixLog.push(entry);
  if (app.fixLog.length > limit('fix_log')) app.fixLog.splice(0, app.fixLog.length - limit('fix_log'));
  app.tracker.fix_requested(t);
  app.pending = true;
  const session = app.session;
  let res;
  try { res = await app.api.fix(FIX_TIMEOUT_MS); } catch (e) { res = { kind: 'none', error: e }; }
  app.pending = false;
  if ([401, 403, 404].includes(res.status) && !app.api.device) retagQueue(); // the server lost this phone
  // An answer to a request of an earlier session (Stop, then Start) belongs to another tracker.
  if (!app.running || app.session !== session) return;
  if (res.kind === 'none') {
    app.tracker.fix_failed();
    if (res.status === 503 && Array.isArray(res.body?.ranges) && ++app.emptyCycles <= EMPTY_CYCLES_AT_PACE) {
      // The server ran the cycle and no anchor answered: ask again when the policy says so
      // (its minimum interval), as `tofu replay` does; past a few in a row (out of every
      // anchor's reach), back off as after any failure.
      app.fixStatus = 'no fix (no anchor answered the cycle)';
      return;
    }
    app.fixStatus = res.error?.timeout ? `no fix (the server gave ${res.error.message})`
      : res.error ? 'no fix (offline)' : `no fix (HTTP ${res.status})`;
    if (!app.api.device && performance.now() - (app.reregistered_ms ?? -Infinity) > 30000) {
      // The server is up but does not know this phone (it came back with a new database):
      // register again at once, not after the backoff of the outage (up to 30 s, while the
      // uncertainty grew past 50 m), but at most once in 30 s, so that a server refusing
      // every new token still gets a registration no more often than that.
      app.reregistered_ms = performance.now();
      app.fixStatus = `no fix (HTTP ${res.status}): registering again`;
      app.nextTry_ms = 0;
      return;
    }
    backOff();
    return;
  }
  app.backoff_ms = 0; app.emptyCycles = 0;
  // Place the measurement in phone time: it was taken measured_s_before_response before
  // the answer arrived, and not before the request left. A fix carries it inside `fix`, a
  // 503 with ranges at the top.
  const before = res.kind === 'fix' ? res.body.fix.measured_s_before_response : res.body.measured_s_before_response;
  const ago = Number.isFinite(before) ? Math.min(10, Math.max(0, before)) : 0;
  const recv = tOf(res.received_ms), sent = tOf(res.sent_ms);
  // As `tofu replay` does: once a fix has placed the phone it fuses the fix's ranges
  // directly, each at the time its anchor ranged (the EKF's range updates, gated one by one);
  // the multilateration fix itself only places the first position (also over a guessed start).
  const ranges = (res.kind === 'fix' ? res.body.fix.ranges : res.body.ranges) || [];
  const st = app.tracker.state();
  const byRanges = res.kind === 'ranges' || (st.x !== null && st.fixes_applied > 0 && ranges.length > 0);
  // Ranges: the body's time is recv − ago, and each range lands at recv − its own
  // measured_s_before_response, unclamped (an anchor may have ranged before the request
  // left). A position fix is kept within the request's flight.
  const t_m = byRanges ? recv - ago : Math.min(recv, Math.max(sent, recv - ago));
  Object.assign(entry, { kind: res.kind, sent_t: sent, received_t: recv, measured_t: t_m, before_s: Number.isFinite(before) ? before : null });
  let used;
  try {
    used = byRanges ? app.tracker.apply_ranges(res.kind === 'fix' ? res.body.fix : res.body, t_m) : app.tracker.apply_fix(res.body, t_m);
  } catch (e) { app.fixStatus = `bad fix: ${e.message}`; return; }
  entry.applied = byRanges ? 'ranges' : 'fix';
  for (const r of ranges) {
    const t_r = Number.isFinite(r.measured_s_before_response) ? recv - r.measured_s_before_response : t_m;
    logLine({ t: t_r, type: 'range', anchor: r.anchor, distance_m: r.distance_m, std_m: r.std_m });
  }
  app.lastFix = { t: recv, kind: res.kind, used };
  app.fixStatus = used ? (byRanges ? `ranges (${ranges.length})` : 'fix') : 'fix rejected';
}

/** Uploads the queued positions in chunks of at most `limits.chunk`, one request at a
 * time. A chunk the network lost (or the server failed, 5xx, or asked to wait: 408, 425,
 * 429, honouring Retry-After) goes back to the queue's front, and so does one refused
 * because the server does not know this phone (401, 403, 404: a server that came back with
 * a new database): the phone registers again (`fix()` drops the device) and sends them then.
 * A chunk too large (413) is split. One the server refused otherwise (4xx) is dropped, as
 * retrying it would fail the same way, and counted (`queue().refused`). (A review saw an
 * offline queue of 43 positions thrown away when the first upload after an outage met a
 * 401, and a 429 throw away 2000 positions unsaid.) Positions queued before Settings →
 * Forget are never sent: the queue's `epoch` changes there, and a chunk that comes back
 * from a request sent before it is dropped, not re-queued under the next registration. */
async function reportPositions() {
  if (app.forgetting || app.uploading || !app.api.device || !app.batch.length || !navigator.onLine) return;
  if (performance.now() < app.uploadNotBefore_ms) return;
  app.uploading = true;
  const epoch = app.queueEpoch;
  try {
    while (app.api.device && app.batch.length && navigator.onLine && app.queueEpoch === epoch) {
      const chunk = app.batch.splice(0, Math.min(limit('chunk'), app.chunkCap));
      let r;
      try { r = await app.api.positions(chunk); } catch { r = null; }
      if (app.queueEpoch !== epoch) break; // forgotten meanwhile: these positions go
      const wait = r && [408, 425, 429].includes(r.status);
      if (!r || r.status >= 500 || wait) {
        app.batch.unshift(...chunk); trimQueue();
        if (wait) {
          const after_s = Number.isFinite(r.retryAfter_s) && r.retryAfter_s > 0 ? Math.min(r.retryAfter_s, 300) : 10;
          app.uploadNotBefore_ms = performance.now() + after_s * 1000;
        }
        break;
      }
      if (r.status === 401 || r.status === 403 || r.status === 404) {
        app.batch.unshift(...chunk);
        app.api.dropDevice(); // register anew
        retagQueue();
        break;
      }
      if (r.status === 413 && chunk.length > 1) {
        app.chunkCap = Math.ceil(chunk.length / 2);
        app.batch.unshift(...chunk);
        continue;
      }
      if (r.status >= 400) {
        app.batchRefused += chunk.length;
        const why = typeof r.json?.error === 'string' ? `: ${r.json.error}` : '';
        app.uploadError = `the server refused ${chunk.length} positions (HTTP ${r.status}${why})`;
        console.warn(`tofu: ${app.uploadError}`);
      }
      persistDrop(chunk); // accepted (or refused): out of the kept queue too
    }
  } finally { app.uploading = false; }
}

/** Keeps the offline queue within `limits.queue`: the oldest positions go, and are counted. */
function trimQueue() {
  const over = app.batch.length - limit('queue');
  if (over > 0) { persistDrop(app.batch.splice(0, over)); app.batchDropped += over; }
}

// ------------------------------------------------------------------ the queue across reloads
// The memory queue `app.batch` is the truth; IndexedDB (queue_store.js) keeps a copy, each
// position tagged with the registration it was queued under, so that a reload (or a tab the
// phone killed) does not lose what waited for the server. Its changes go in batches: a
// position queued (`persistAdd`), one gone from the queue (accepted by the server, refused,
// or the oldest dropped past `limits.queue`: `persistDrop`). A position restored and sent
// again after a reload that came while its upload was in flight is stored once by the server
// (it skips a device's position at the same time and place, server/src/serve/store.rs).

/** Queues the writing of new position `p`, tagged with the registration held now. */
function persistAdd(p) {
  if (app.storeState === 'failed') return;
  app.journal.puts.push({ reg: app.api.device?.id ?? '', p });
  persistSoon();
}

/** Tags the kept queue with the registration held now. After the server lost this phone's
 * (401/403/404: it came back with a new database) that is none (''), so that a reload
 * before the next registration restores the queue instead of deleting it as another
 * registration's; after a new registration (`ensureDevice`) it is the new one. */
function retagQueue() {
  for (const p of app.batch) persistAdd(p);
}

/** Queues the deletion of positions that left the queue. */
function persistDrop(list) {
  if (app.storeState === 'failed' || !list.length) return;
  for (const p of list) app.journal.dels.push(p);
  persistSoon();
}

function persistSoon() {
  if (app.persistTimer === null) app.persistTimer = setTimeout(flushQueue, PERSIST_EVERY_MS);
}

/** Writes the queue's changes since the last write, in one transaction. Before the store has
 * opened they wait (the restore writes them when it is done). */
function flushQueue() {
  clearTimeout(app.persistTimer); app.persistTimer = null;
  if (app.storeState !== 'ok') return;
  const { puts, dels } = app.journal;
  if (!puts.length && !dels.length) return;
  app.journal = { puts: [], dels: [] };
  app.store.write(puts, dels).catch((e) => storeFailed(e));
}

/** IndexedDB is missing or failed (private mode, quota, a security error): the queue goes on
 * in memory, and the page says once that it is not kept across reloads. What the store
 * still holds is deleted if it can be (it would be restored stale at the next load). */
function storeFailed(e) {
  const store = app.store;
  app.storeState = 'failed'; app.store = null;
  app.journal = { puts: [], dels: [] };
  clearTimeout(app.persistTimer); app.persistTimer = null;
  store?.clear().catch(() => { /* nothing more to do */ });
  if (app.storeNoted) return;
  app.storeNoted = true;
  const why = e?.name && e.name !== 'Error' ? `${e.name}: ${e.message}` : e?.message || String(e);
  console.warn(`tofu: the upload queue is kept in memory only (${why})`);
  const text = `Positions waiting for the server are not kept across reloads in this browser (its storage failed: ${why}): reloading or closing the page while offline loses them.`;
  // Shown now, beside what is shown, and again at the next Start (which clears the message).
  app.settingsNote = app.settingsNote ? `${app.settingsNote} ${text}` : text;
  const shown = $('message').hidden ? '' : $('message-text').textContent;
  $('message').hidden = false;
  $('message-text').textContent = shown && !shown.includes(text) ? `${shown} ${text}` : text;
}

/** At load: opens the store, puts the positions saved for the registration this page holds
 * (and those queued before any) at the front of the queue, and deletes those of any other
 * registration; with positions restored, the saved registration is taken up, so that they
 * are sent once online, measuring or not. */
async function restoreQueue() {
  try {
    app.store = await openQueueStore();
    const saved = app.api.saved();
    const { positions } = await app.store.load(saved?.id ?? '');
    app.storeState = 'ok';
    app.restored = positions.length;
    if (positions.length) {
      app.batch = positions.concat(app.batch); // (not unshift(...): an argument per position)
      trimQueue();
      if (saved && !app.api.device) app.api.device = saved;
    }
  } catch (e) { storeFailed(e); return; }
  flushQueue(); // what was queued while it opened
  retryWhileStopped(0);
}

/** While stopped, the queue is sent on its own, now and then again while positions remain:
 * 2 s after an upload that sent some, doubling to 60 s while none go (the 'online' event
 * alone is not enough: a page loaded offline may read `navigator.onLine` true, and a network
 * without the server says online too, so no event comes when the server is reachable again). */
function retryWhileStopped(delay_ms = POSITIONS_EVERY_MS) {
  clearTimeout(app.idleUpload);
  app.idleUpload = setTimeout(async () => {
    app.idleUpload = null;
    if (app.running || app.forgetting || !app.batch.length) return;
    const before = app.batch.length;
    // No registration (the server lost it, or the positions were queued before the first):
    // register, so that they go out while stopped too.
    if (app.api.device || await ensureDevice()) await reportPositions();
    if (!app.running && app.batch.length) {
      retryWhileStopped(app.batch.length < before ? POSITIONS_EVERY_MS : Math.min(60000, Math.max(POSITIONS_EVERY_MS, delay_ms * 2)));
    }
  }, delay_ms);
}

function collectRows() {
  for (const r of app.tracker.take_rows()) {
    app.trail.push([r.x, r.y, r.t]);
    if (app.trail.length > 2000) app.trail.shift();
    // Unix time from the wall clock now, not from the page's start: performance.now() may
    // not advance while the phone sleeps, and the server keeps only a device's latest.
    const p = { t: Date.now() / 1000 - (now() - r.t), x: r.x, y: r.y,
      cov: [[r.cov_xx, r.cov_xy], [r.cov_xy, r.cov_yy]], source: r.source, steps: r.steps };
    app.batch.push(p);
    persistAdd(p);
  }
  trimQueue();
}

// ------------------------------------------------------------------ start / stop

async function ensureDevice() {
  if (app.api.device) return true;
  try {
    await app.api.register(); app.registerError = null;
    // Positions still queued from before (a server that lost this phone: 401, registered
    // anew) are sent under the new registration, so the kept copy is tagged with it too: a
    // reload would otherwise take them for another registration's and delete them unsent.
    retagQueue();
    return true;
  } catch (e) {
    app.registerError = e;
    app.fixStatus = e.status ? `no fix (${e.message})` : e.timeout ? `no fix (the server gave ${e.message})` : 'no fix (no server)';
    return false;
  }
}

/** Holds the Web Lock "tofu.measuring" while this tab measures, so that a second tab of
 * this phone (same device registration, same server-side ranging) refuses to run beside it.
 * Resolves to a release function, or null when another tab holds the lock. Without the Web
 * Locks API (older browsers) nothing is detected. */
async function measuringLock() {
  if (!navigator.locks?.request) return () => {};
  const ask = () => new Promise((resolve) => {
    navigator.locks.request('tofu.measuring', { ifAvailable: true }, (lock) => {
      if (!lock) { resolve(null); return undefined; }
      return new Promise((release) => resolve(release));
    }).catch(() => resolve(() => {}));
  });
  // This tab's own lock, released by a Stop just before (the demo button: Stop, then
  // Start), may still be held for a moment: ask once more before blaming another tab.
  return (await ask()) ?? (await new Promise((r) => setTimeout(r, 300)), await ask());
}

/** Starts a session. Never rejects: a failure is shown in the status and message and
 * answered as {ok: false, reason, message}. Safe against stop(): every await is followed by
 * a check of the session token (stop() and a newer start() change it), and a start that
 * lost it undoes what it acquired (sensors, demo stream, wake lock, the measuring lock). */
function start(opts = {}) {
  return startSession(opts).catch((e) => {
    // Nothing expected throws here; whatever does ends the session and is said.
    endSession();
    $('start').textContent = 'Start';
    document.body.dataset.running = 'false';
    status(`start failed: ${e.message}`);
    message(`Start failed: ${e.message}`, false);
    return { ok: false, reason: 'error', message: e.message };
  });
}

async function startSession(opts) {
  if (app.running) return { ok: false, reason: 'running', message: 'already measuring' };
  const demo = opts.demo ?? params.has('demo');
  message(app.settingsNote || ''); app.settingsNote = null; app.noServerNote = false;
  const session = ++app.session;
  const stale = () => app.session !== session;
  const aborted = { ok: false, reason: 'stopped', message: 'stopped while starting' };
  try {
    newTracker();
  } catch (e) {
    // A site or setting the core refuses: say so rather than throw from the Start tap.
    status(`cannot start: ${e.message}`);
    message(`Cannot start: ${e.message}. Check Settings.`, false);
    return { ok: false, reason: 'error', message: e.message };
  }
  app.log = new SessionLog(limit('log_lines')); app.trail = []; app.errSum = 0; app.errN = 0; app.fixLog = []; app.truth = null;
  app.map.resetView();
  app.t0_ms = performance.now();
  app.running = true;
  app.mode = demo ? 'demo' : 'sensors';
  $('r-sensors').textContent = demo ? 'demo walk' : 'starting…';
  $('start').textContent = 'Stop';
  // The sensors are started before the first await: iOS asks for motion permission only
  // inside the Start tap. The lock is asked for meanwhile.
  const sensorsP = demo ? null : startSensors({
    hz: settings.hz,
    onSample: (k, t, v) => { if (!stale()) onSample(k, t, v); },
    onError: (k, text) => { if (!stale()) sensorFailed(k, text); },
  });
  sensorsP?.catch(() => { /* handled below */ });
  const release = await measuringLock();
  if (stale()) { release?.(); sensorsP?.then((h) => h.stop(), () => {}); return aborted; }
  if (!release) {
    sensorsP?.then((h) => h.stop(), () => {});
    app.running = false; app.session += 1;
    $('start').textContent = 'Start'; $('r-sensors').textContent = '–';
    const text = 'Another tab of Tofu is measuring on this phone. Two tabs would share one device on the server and spoil each other\'s fixes: measure in the other tab, or stop it there first.';
    status('another tab is measuring');
    message(text, false);
    return { ok: false, reason: 'other-tab', message: text };
  }
  app.releaseLock = release;
  let sensorNote = '';
  try {
    if (demo) await startDemo(session);
    else {
      const handle = await sensorsP;
      if (stale()) { handle.stop(); return aborted; }
      app.sensors = handle;
      const missing = handle.notes.filter((n) => !n.startsWith('Generic'));
      status(`measuring (${handle.api})`);
      $('r-sensors').textContent = handle.readout();
      if (missing.length) {
        const heading = handle.heading === 'none' ? 'The heading is unavailable: steps are counted, but the direction walked is not measured.'
          : handle.heading === 'relative' ? 'No compass: the heading is relative to the direction at Start.'
            : 'Heading may be poorer.';
        sensorNote = `Some sensors are missing: ${missing.join('; ')}. ${heading}`;
        message(sensorNote, false);
      }
    }
  } catch (e) {
    if (stale()) return aborted;
    endSession();
    $('start').textContent = 'Start';
    // A demo that cannot reach its server is not a sensor problem (a review saw "no sensors").
    const server = e.reason === 'no-server' || e.reason === 'slow-server';
    status(e.reason === 'denied' ? 'sensors denied' : e.reason === 'no-server' ? 'no server'
      : e.reason === 'slow-server' ? 'server too slow' : e.reason ? 'no sensors' : `start failed: ${e.message}`);
    $('r-sensors').textContent = e.reason === 'denied' ? 'denied' : server ? '–' : 'none';
    message(e.message, e.reason === 'denied' || e.reason === 'missing');
    document.body.dataset.sensorError = e.reason || 'error';
    return { ok: false, reason: e.reason || 'error', message: e.message };
  }
  if (stale()) return aborted;
  await holdScreen();
  if (stale()) return aborted;
  const online = await ensureDevice();
  if (stale()) return aborted;
  if (!online && app.tracker.state().x === null) {
    // No server: dead reckoning from a guessed start (the anchors' centroid); tap the map to set it.
    const a = app.site.anchors;
    const cx = a.length ? a.reduce((s, p) => s + p.x, 0) / a.length : 0, cy = a.length ? a.reduce((s, p) => s + p.y, 0) / a.length : 0;
    app.tracker.init(now(), cx, cy, 5.0);
    message(`${sensorNote ? `${sensorNote} ` : ''}No server: dead reckoning only, from a guessed start. Tap the map where you stand.`, false);
    app.noServerNote = true;
  }
  // Registration is retried by the policy loop, the first time 2 s from now.
  app.backoff_ms = online ? 0 : 1000;
  app.nextTry_ms = online ? 0 : performance.now() + 2000;
  app.timers.push(setInterval(policy, 100), setInterval(reportPositions, POSITIONS_EVERY_MS));
  document.body.dataset.running = 'true';
  return { ok: true, mode: app.mode };
}

/** A sensor that failed while measuring (permission revoked, not readable): said at once,
 * not left in a list nobody reads while the status still says "measuring". Without the
 * accelerometer no step is counted: the session ends. */
function sensorFailed(kind, text) {
  if (kind === 'accel') {
    stop();
    status('stopped: the accelerometer failed');
    message(`Measuring stopped: ${text}. Without the accelerometer no step is counted; tap Start to try again.`, false);
    return;
  }
  message(`A sensor failed while measuring: ${text}. Measuring goes on, but the heading may be poorer.`, false);
}

/** Ends the session's resources (synchronously, so that a start() right after finds none). */
function endSession() {
  app.running = false;
  app.session += 1;
  app.timers.forEach(clearInterval); app.timers = [];
  app.sensors?.stop(); app.sensors = null;
  app.demoAbort?.abort(); app.demoAbort = null;
  app.releaseLock?.(); app.releaseLock = null;
  endGps();
  if (app.cal) {
    app.cal = null; app.tracker.calibration_cancel(); calibrateButton('Calibrate gait', false);
    message('Gait calibration cancelled: measuring stopped before the walk was done. The profile is unchanged.', false);
  }
}

/** Keeps the screen on while measuring (a sleeping phone stops its sensors). A refused or
 * missing wake lock is only a note in the Screen readout: measuring goes on. The browser
 * releases the lock whenever the page is hidden (W3C Screen Wake Lock, "handle a
 * visibility change"); `visibilitychange` to visible asks for it again while measuring. */
async function holdScreen() {
  const note = (text) => { $('r-screen').textContent = text; };
  if (!navigator.wakeLock) { note('may turn off (no Wake Lock API)'); return; }
  if (app.wakeLockPending) return;
  app.wakeLockPending = true;
  const session = app.session;
  try {
    const lock = await navigator.wakeLock.request('screen');
    if (!app.running || app.session !== session) { lock.release().catch(() => { /* already released */ }); return; } // stopped meanwhile
    app.wakeLock = lock;
    note('kept on');
    lock.addEventListener('release', () => {
      if (app.running && app.wakeLock === lock) note(document.hidden ? 'released while hidden (asked again when shown)' : 'may turn off (wake lock released)');
    });
  } catch (e) {
    app.wakeLock = null;
    note(`may turn off (wake lock: ${e.name || 'refused'})`);
  } finally {
    app.wakeLockPending = false;
  }
}

// Back online: ask for a fix and send the queue now, not after the outage's backoff (up to
// 30 s), and also when stopped (the queue waited for the next Start, and was lost on reload).
window.addEventListener('online', () => {
  if (app.running) { app.backoff_ms = 0; app.nextTry_ms = 0; }
  app.uploadNotBefore_ms = 0;
  reportPositions();
});

document.addEventListener('visibilitychange', () => {
  if (document.visibilityState === 'visible' && app.running && !(app.wakeLock && !app.wakeLock.released)) holdScreen();
  // Hidden: the phone may kill the tab from here on without another event.
  if (document.visibilityState === 'hidden') flushQueue();
});
window.addEventListener('pagehide', flushQueue);

async function stop() {
  if (!app.running) return;
  endSession();
  const session = app.session;
  $('start').textContent = 'Start';
  document.body.dataset.running = 'false';
  status('stopped');
  const lock = app.wakeLock;
  app.wakeLock = null;
  try { await lock?.release(); } catch { /* already released */ }
  flushQueue();
  if (app.session !== session) return; // started again meanwhile
  $('r-screen').textContent = '–';
  retryWhileStopped(0);
}

// ------------------------------------------------------------------ demo walk

async function startDemo(session) {
  const stale = () => app.session !== session;
  status('demo: connecting…');
  if (!(await ensureDevice())) {
    const e = app.registerError;
    const msg = e?.status ? `The demo could not register this phone: ${e.message}.`
      : e?.timeout ? `The Tofu server gave ${e.message} to the demo's registration: it runs, but is slow or overloaded. Try again.`
      : 'The demo needs the Tofu server (tofu serve --demo), which is not reachable.';
    throw Object.assign(new Error(msg), { reason: e?.timeout ? 'slow-server' : 'no-server' });
  }
  if (stale()) return;
  const abort = new AbortController();
  app.demoAbort = abort;
  let res;
  try {
    res = await fetch(app.api.url(`api/v1/demo/walk?device=${encodeURIComponent(app.api.device.id)}&token=${encodeURIComponent(app.api.device.token)}`),
      { headers: { authorization: `Bearer ${app.api.device.token}` }, signal: abort.signal });
  } catch (e) {
    if (stale()) return;
    throw Object.assign(new Error(`The demo walk is not available (${e.message}).`), { reason: 'no-server' });
  }
  if (stale()) { abort.abort(); return; }
  if (!res.ok || !res.body) throw Object.assign(new Error(`The demo walk is not available (HTTP ${res.status}).`), { reason: 'no-server' });
  status('demo walk');
  let offset = null, buf = '';
  const reader = res.body.pipeThrough(new TextDecoderStream()).getReader();
  (async () => {
    try {
      for (;;) {
        const { value, done } = await reader.read();
        if (done || stale()) break;
        buf += value;
        const lines = buf.split('\n');
        buf = lines.pop();
        const feed = [];
        for (let line of lines) {
          line = line.trim();
          if (line.startsWith('data:')) line = line.slice(5).trim();
          if (!line.startsWith('{')) continue;
          let ev; try { ev = JSON.parse(line); } catch { continue; }
          if (!Number.isFinite(ev.t)) continue;
          if (offset === null) offset = now() - ev.t;
          const t = ev.t + offset;
          if (ev.type === 'truth') {
            if (Number.isFinite(ev.x)) { app.truth = { t, x: ev.x, y: ev.y }; scoreTruth(); }
            logLine({ ...ev, t });
          } else if (['accel', 'gyro', 'mag', 'orientation', 'step', 'gps'].includes(ev.type)) {
            feed.push(line);
            logLine({ ...ev, t });
          }
        }
        if (feed.length) app.tracker.push_jsonl(feed.join('\n'), offset);
      }
    } catch (e) {
      // Stop aborts the stream (the session is then stale); anything else is the connection
      // lost mid-walk (a review saw that called "demo walk ended", readouts frozen).
      if (!stale() && app.running && app.mode === 'demo') {
        status('demo walk interrupted: lost the server');
        message(`The demo walk was interrupted: the connection to the server was lost (${e.message}). Start it again once the server is back.`, true);
      }
      reader.cancel().catch(() => { /* done */ });
      return;
    }
    reader.cancel().catch(() => { /* done */ });
    if (!stale() && app.running && app.mode === 'demo') status('demo walk ended');
  })();
}

function scoreTruth() {
  const s = app.tracker.state();
  if (s.x !== null && app.truth) { app.errSum += Math.hypot(s.x - app.truth.x, s.y - app.truth.y); app.errN += 1; }
}

// ------------------------------------------------------------------ UI

function fmt(v, d, unit) { return Number.isFinite(v) ? `${v.toFixed(d)}${unit}` : '–'; }

function render() {
  const s = app.tracker ? app.tracker.state() : null;
  if (s && app.tracker) collectRows();
  // The view: the site's anchors plus where the phone is and was over the last 20 s.
  const recent = [];
  if (s && s.x !== null) {
    recent.push([s.x, s.y]);
    // Tracker time now, not the last sample's (a phone held still may send none).
    const t = now();
    for (let i = app.trail.length - 1; i >= 0 && !(app.trail[i][2] < t - 20); i--) recent.push(app.trail[i]);
  }
  if (app.truth) recent.push([app.truth.x, app.truth.y]);
  if (app.map.cursor && app.map.showCursor) recent.push([app.map.cursor.x, app.map.cursor.y]);
  app.map.fit(recent);
  app.map.draw(s && s.x !== null ? [{ ...s, trail: app.trail }] : [], app.truth);
  if (s) {
    $('r-steps').textContent = s.steps;
    $('r-hz').textContent = fmt(s.step_hz, 2, ' /s');
    $('r-speed').textContent = fmt(s.speed_mps, 2, ' m/s');
    $('r-heading').textContent = s.heading_rad === null ? '–' : fmt(((s.heading_rad * 180 / Math.PI) + 360) % 360, 0, '°');
    $('r-accel').textContent = fmt(s.accel_mps2, 2, ' m/s²');
    $('r-gravity').textContent = fmt(s.gravity_mps2, 2, ' m/s²');
    $('r-sigma').textContent = fmt(s.semi_major_m, 2, ' m');
    $('r-fixes').textContent = `${s.fixes_applied} / ${s.fixes_requested}`;
    const cycles = app.running || s.t ? Math.max(1, Math.floor((s.t || 0) / CYCLE_S)) : 0;
    $('r-saved').textContent = cycles ? `${Math.max(0, 100 * (1 - s.fixes_requested / cycles)).toFixed(0)} %` : '–';
    const age = app.lastFix ? now() - app.lastFix.t : Infinity;
    $('r-fix').textContent = app.lastFix && age < 30 ? `${app.fixStatus}, ${age.toFixed(0)} s ago` : app.fixStatus;
    const mean = app.errN ? app.errSum / app.errN : NaN;
    $('r-err').textContent = fmt(mean, 2, ' m mean');
  }
  // The heading source of the DeviceMotion path may appear (or change) after Start.
  if (app.running && app.sensors) $('r-sensors').textContent = app.sensors.readout();
  const queued = (app.batch.length > 100 || app.batchDropped
    ? `, ${app.batch.length} positions queued${app.batchDropped ? `, ${app.batchDropped} oldest dropped while offline` : ''}` : '')
    + (app.batchRefused ? `, ${app.batchRefused} refused by the server (last: ${app.uploadError})` : '')
    + (app.restored ? `, ${app.restored} positions restored from the last session` : '');
  $('r-req').textContent = `${app.api.requests} (${(app.api.bytes / 1024).toFixed(1)} kB)${queued}`;
  requestAnimationFrame(render);
}

function exportTrace() {
  // The trace must be ordered by t: late range lines (placed at their measurement time) are sorted in.
  const n = app.log.length;
  // Part by part into the blob, which holds them outside the script's heap: only one part's
  // text is alive at a time.
  let blob = new Blob([], { type: 'application/x-ndjson' });
  for (const part of app.log.sortedParts(10000)) blob = new Blob([blob, part], { type: 'application/x-ndjson' });
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = `tofu-${new Date().toISOString().replace(/[:.]/g, '-')}.jsonl`;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
  if (app.log.dropped) {
    status(`trace exported: the last ${n} lines; the session's first ${app.log.dropped} lines were dropped to bound memory`);
  }
  return n;
}

// ------------------------------------------------------------------ gait calibration
// The core does the calibration: the tracker records the walk's steps and every GPS fix,
// and at Stop fits the gait profile from GPS windows (≥ 20 m walked between fixes better
// than ±10 m, crate/src/calibrate/gait.rs) or from the known distance. The page only feeds
// it and shows what it answers.

function calibrateButton(text, armed) {
  $('calibrate').textContent = text;
  $('calibrate').classList.toggle('armed', armed);
}

function endGps() {
  if (app.geo !== null) navigator.geolocation?.clearWatch(app.geo);
  app.geo = null;
}

/** Starts or ends a calibration walk: over the known distance in Settings, or, when that
 *  is empty, outdoors with GPS. */
function calibrate() {
  if (!app.running) { message('Start measuring first, then walk the calibration distance.', false); return; }
  if (app.cal) calibrationStop(); else calibrationStart();
}

function calibrationStart() {
  const gps = !(settings.cal_m > 0);
  if (gps && !navigator.geolocation) { message('No GPS in this browser: enter the calibration distance in Settings and walk it.', false); return; }
  // The distance is the one this walk was started with: a Save during the walk must not
  // change what it is fitted to (the button said 20 m, a later 200 m was fitted).
  app.cal = { gps, cal_m: settings.cal_m, last_acc_m: null, t0: now() };
  app.tracker.calibration_start(now());
  if (!gps) {
    calibrateButton(`Stop after ${settings.cal_m} m`, true);
    // The previous attempt's refusal would read as this walk's (a review).
    message(`Calibrating: walk ${settings.cal_m} m at your usual pace, then tap Stop after ${settings.cal_m} m.`, false);
    return;
  }
  calibrateButton('Stop (GPS)', true);
  gpsProgress();
  app.geo = navigator.geolocation.watchPosition(onGps, onGpsError, { enableHighAccuracy: true, maximumAge: 0 });
}

function onGps(p) {
  const cal = app.cal;
  if (!cal || !cal.gps || !app.running) return;
  const c = p.coords;
  // The position's own time (epoch ms) on the tracker's clock, never in the future.
  const t = Math.max(0, Math.min(now(), tOf(p.timestamp - performance.timeOrigin)));
  logLine({ t, type: 'gps', lat: c.latitude, lon: c.longitude, accuracy_m: c.accuracy, speed_mps: c.speed ?? undefined });
  cal.last_acc_m = c.accuracy;
  try { app.tracker.gps(t, c.latitude, c.longitude, c.accuracy); } catch (e) { gpsProgress(`fix not used (${e.message})`); return; }
  gpsProgress();
}

function onGpsError(e) {
  const cal = app.cal;
  if (!cal || !cal.gps) return;
  const p = app.tracker.calibration_progress();
  if (e.code === e.PERMISSION_DENIED) {
    endGps();
    if (!p || p.good_fixes === 0) {
      app.cal = null;
      app.tracker.calibration_cancel();
      calibrateButton('Calibrate gait', false);
      message('GPS calibration: location permission denied. Allow location for this site, or enter the calibration distance in Settings and walk a known distance.', false);
    } else {
      message(`GPS calibration: location permission withdrawn after ${p.good_fixes} usable fixes. Tap Stop (GPS) to calibrate on the walk so far.`, false);
    }
    return;
  }
  // POSITION_UNAVAILABLE or TIMEOUT: transient, keep listening (the progress stays shown).
  if (!p || p.fixes === 0) gpsProgress(e.code === e.TIMEOUT ? 'no fix yet' : 'no position right now');
}

/** The walk's progress as the core counts it. */
function gpsProgress(note) {
  const cal = app.cal, p = app.tracker.calibration_progress();
  if (!cal || !p) return;
  const acc = cal.last_acc_m === null ? '' : ` (last ±${cal.last_acc_m.toFixed(0)} m)`;
  const more = note ? `, ${note}` : '';
  if (p.good_fixes) {
    message(`Calibrating with GPS: ${p.good_fixes} of ${p.fixes} GPS fixes usable${acc}, ${p.walked_m.toFixed(0)} m walked, ${p.windows} ${p.windows === 1 ? 'window' : 'windows'} of ${p.min_window_m} m${more}. Walk straight on for at least ${p.min_window_m} m, then tap Stop (GPS).`, false);
  } else {
    message(`Calibrating with GPS: waiting for a fix better than ±${p.max_accuracy_m} m${acc}${more}. Stand outdoors with a clear view of the sky.`, false);
  }
}

/** Plausibility of a gait calibration: a person's stride at a typical walking cadence
 * (1.6–2.2 steps/s) lies within STRIDE_RANGE_M; a walk shorter than CAL_MIN_STEPS steps or
 * CAL_MIN_S seconds says too little to fit on. */
const STRIDE_RANGE_M = [0.3, 1.2];
const CAL_CADENCES_HZ = [1.6, 2.2];
const CAL_MIN_STEPS = 10;
const CAL_MIN_S = 8;

function calibrationStop() {
  const cal = app.cal;
  app.cal = null;
  endGps();
  calibrateButton('Calibrate gait', false);
  const refuse = (why) => { message(`Calibration refused: ${why} The gait profile is unchanged.`, false); return { ok: false, message: why }; };
  // A known distance: the walk must be long enough, and its mean stride plausible, before
  // the core adds it to the cumulative fit (a segment once added stays in it).
  if (!cal.gps) {
    const p = app.tracker.calibration_progress();
    const steps = p ? p.steps : 0, secs = now() - cal.t0;
    if (steps === 0 || secs < CAL_MIN_S || steps < CAL_MIN_STEPS) {
      app.tracker.calibration_cancel();
      if (steps === 0) return refuse('calibration: no steps were detected during the walk.');
      return refuse(`the walk was too short (${steps} steps in ${secs.toFixed(0)} s; at least ${CAL_MIN_STEPS} steps and ${CAL_MIN_S} s). Walk the whole ${cal.cal_m} m, then tap Stop.`);
    }
    const stride = cal.cal_m / steps;
    if (stride < STRIDE_RANGE_M[0] || stride > STRIDE_RANGE_M[1]) {
      app.tracker.calibration_cancel();
      return refuse(`${steps} steps over ${cal.cal_m} m make a stride of ${stride.toFixed(2)} m, outside ${STRIDE_RANGE_M[0]}–${STRIDE_RANGE_M[1]} m. Check the calibration distance in Settings and walk it whole.`);
    }
  }
  let r;
  try { r = app.tracker.calibration_stop(now(), cal.gps ? NaN : cal.cal_m); } catch (e) {
    message(`Calibration failed: ${e.message}`, false);
    return { ok: false, message: e.message };
  }
  const strides = CAL_CADENCES_HZ.map((f) => r.slope * f + r.intercept);
  if (!strides.every((x) => Number.isFinite(x) && x >= STRIDE_RANGE_M[0] && x <= STRIDE_RANGE_M[1])) {
    // The core has applied the fit and added this walk to its cumulative fit: take both back.
    app.tracker.calibration_undo();
    return refuse(`the fit (stride = ${r.slope.toFixed(3)}·f ${r.intercept >= 0 ? '+' : '−'} ${Math.abs(r.intercept).toFixed(3)} m) gives ${strides.map((x) => x.toFixed(2)).join('–')} m at ${CAL_CADENCES_HZ.join('–')} steps/s, outside ${STRIDE_RANGE_M[0]}–${STRIDE_RANGE_M[1]} m. Calibrate again.`);
  }
  const sign = (v) => (v >= 0 ? '+' : '−');
  const how = r.source === 'gps'
    ? ` ${r.windows} GPS ${r.windows === 1 ? 'window' : 'windows'}, ${r.good_fixes} of ${r.fixes} fixes used.`
    : '';
  // The fit is cumulative over the calibration walks since Start; one segment fits
  // exactly and has no standard error yet.
  const quality = r.segments >= 2
    ? ` Residual ${r.residual_rms_m.toFixed(2)} m, slope ± ${r.slope_se.toFixed(3)}, intercept ± ${r.intercept_se.toFixed(3)} m over ${r.segments} segments.`
    : ' One segment so far: calibrate again for a standard error.';
  message(`Gait calibrated (${r.model}, ${r.steps} steps over ${r.distance_m.toFixed(1)} m): stride = ${r.slope.toFixed(3)}·f ${sign(r.intercept)} ${Math.abs(r.intercept).toFixed(3)} m.${how}${quality}`, false);
  localStorage.setItem('tofu.gait', JSON.stringify({ slope: r.slope, intercept: r.intercept }));
  showGait();
  return { ok: true, ...r };
}

function bindUi() {
  $('start').onclick = () => (app.running ? stop() : start());
  $('message-demo').onclick = () => { stop(); start({ demo: true }); };
  $('mark').onclick = (ev) => {
    app.armed = !app.armed;
    $('mark').classList.toggle('armed', app.armed);
    if (app.armed) { app.statusBeforeMark = $('status').textContent; status('tap your true position on the map'); } else disarm();
    // Pressed from the keyboard (a click of detail 0): the map takes the keys next.
    if (app.armed && ev.detail === 0) $('map').focus();
  };
  $('map').addEventListener('click', (ev) => tapAt(app.map.toSite(ev)));
  $('map').addEventListener('keydown', mapKey);
  $('map').addEventListener('blur', () => { app.map.showCursor = false; });
  $('calibrate').onclick = calibrate;
  $('export').onclick = exportTrace;
  $('s-threshold').value = settings.threshold_m; $('s-hz').value = settings.hz;
  $('s-site').value = settings.site; $('s-caldist').value = settings.cal_m || '';
  $('s-forget').onclick = forgetPhone;
  $('s-gait-reset').onclick = resetGait;
  showGait();
  $('s-save').onclick = () => {
    // Every field is checked against the bounds the core and the inputs set; one bad field
    // saves nothing, and the message names it.
    // A number input holding what is no number ("1,5", "20m") reads as empty: `badInput`
    // tells it from an empty field, which for the distance means GPS.
    const num = (id) => { const v = $(id).value.trim(); return v === '' || $(id).validity?.badInput ? NaN : Number(v); };
    const cal = $('s-caldist').value.trim();
    const next = { threshold_m: num('s-threshold'), hz: num('s-hz'), site: $('s-site').value.trim(),
      cal_m: $('s-caldist').validity?.badInput ? NaN : cal === '' ? 0 : Number(cal) };
    const bad = Object.keys(next).map((k) => badSetting(k, next[k])).filter(Boolean);
    if (bad.length) {
      status('settings not saved');
      message(`Settings not saved: ${bad.join('; ')}.`, false);
      $('s-note').textContent = `Not saved: ${bad.join('; ')}.`;
      return false;
    }
    Object.assign(settings, next);
    localStorage.setItem('tofu.settings', JSON.stringify(settings));
    app.tracker?.set_threshold_m(settings.threshold_m);
    if (!app.cal && !app.noServerNote) message('');
    status('settings saved (frequency and site apply at the next start / reload)');
    return true;
  };
}

/** Ends a waypoint mark: the status says again what it said before. */
/** What a tap on the map at site point `p` (metres) does, or Enter on its keyboard cursor.
 * Returns what it did: 'placed', 'marked', 'ignored' (a position the server's fixes keep) or
 * null (not measuring). */
function tapAt(p) {
  if (!app.running) return null;
  if (!app.armed) {
    // Without a position, or offline (no server to fix it), a tap says where the phone is.
    if (app.tracker.state().x === null || app.mode === 'sensors' && !app.api.device) {
      app.tracker.init(now(), p.x, p.y, 1.0);
      return 'placed';
    }
    return 'ignored';
  }
  // A waypoint tap is scored against the estimate as it is: it must not move it first (a
  // review saw an offline mark 8 m off score 0.00 m, the estimate moved onto it).
  // A waypoint tap: ground truth for `tofu evaluate` (like the thesis's stopwatch).
  logLine({ t: now(), type: 'truth', x: p.x, y: p.y });
  app.truth = { t: now(), x: p.x, y: p.y }; scoreTruth();
  disarm();
  return 'marked';
}

/** Map keys: arrows move a cursor (0.5 m, with Shift 5 m), Enter or Space taps at it,
 * Escape drops a waypoint mark. The cursor starts at the estimate (else the last truth mark,
 * else the view's centre) and is announced in metres, so that the map works without a
 * pointer (a review found it could not be used from the keyboard). */
function mapKey(ev) {
  const moves = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, 1], ArrowDown: [0, -1] };
  const tap = ev.key === 'Enter' || ev.key === ' ';
  if (ev.key === 'Escape') { if (app.armed) { disarm(); ev.preventDefault(); } return; }
  if (!moves[ev.key] && !tap) return;
  ev.preventDefault();
  if (!app.map.cursor) {
    const s = app.tracker?.state();
    const b = app.map.box;
    app.map.cursor = s && Number.isFinite(s.x) ? { x: s.x, y: s.y }
      : app.truth ? { x: app.truth.x, y: app.truth.y } : { x: (b.x0 + b.x1) / 2, y: (b.y0 + b.y1) / 2 };
  }
  const c = app.map.cursor;
  app.map.showCursor = true;
  if (moves[ev.key]) {
    const step_m = ev.shiftKey ? 5 : 0.5;
    c.x += moves[ev.key][0] * step_m; c.y += moves[ev.key][1] * step_m;
  }
  const at = `x ${c.x.toFixed(1)} m, y ${c.y.toFixed(1)} m`;
  if (!tap) { $('map-cursor').textContent = `cursor at ${at}`; return; }
  const did = tapAt({ x: c.x, y: c.y });
  $('map-cursor').textContent = did === 'placed' ? `position placed at ${at}` : did === 'marked' ? `waypoint marked at ${at}`
    : did === 'ignored' ? `cursor at ${at}: the server's fixes place the phone; Mark waypoint first to mark one`
      : 'press Start first: the map takes a position while measuring';
}

function disarm() {
  app.armed = false;
  $('mark').classList.remove('armed');
  if (app.statusBeforeMark !== null && $('status').textContent === 'tap your true position on the map') status(app.statusBeforeMark);
  app.statusBeforeMark = null;
}

/** The gait profile in use, in Settings. */
function showGait() {
  const g = storedGait();
  $('s-gait').textContent = g ? `calibrated: stride ${(g.slope * 1.8 + g.intercept).toFixed(2)} m at 1.8 steps/s` : 'default';
}

/** The gait profile saved by a calibration, or null (bad or none: the default). */
function storedGait() {
  try {
    const g = JSON.parse(localStorage.getItem('tofu.gait') || 'null');
    return g && Number.isFinite(g.slope) && Number.isFinite(g.intercept) ? g : null;
  } catch { return null; }
}

/** Settings → "Reset gait profile": forgets the calibrated profile; the tracker takes the
 * site's (or the core's default) at once when idle, else at the next Start. */
function resetGait() {
  localStorage.removeItem('tofu.gait');
  showGait();
  if (!app.running) { try { newTracker(); } catch { /* shown at Start */ } status('gait profile reset to the default'); } else status('gait profile reset to the default (applies at the next Start)');
}

/** Stops measuring and asks the server to delete this phone and everything it stored about
 * it; the next start registers a new device. The gait profile stays on the phone. */
async function forgetPhone() {
  if (app.running) await stop();
  // No upload starts until the forget is done (an upload begun meanwhile took its chunk out
  // of the queue, and a failed forget wrote back only what was left).
  app.forgetting = true;
  clearTimeout(app.idleUpload); app.idleUpload = null;
  try { await forgetNow(); } finally { app.forgetting = false; }
  if (app.batch.length) retryWhileStopped(); // the forget failed: the queue is still this phone's
}

async function forgetNow() {
  // A registration, fix request or upload still in flight ends first, so that none
  // registers the phone again after, nor puts its positions back in the queue.
  for (let i = 0; (app.pending || app.uploading || app.api.registering) && i < 150; i++) await new Promise((r) => setTimeout(r, 100));
  // The queue kept across reloads goes first, before the server is asked: a page that died
  // with the DELETE in flight must not restore the forgotten phone's positions. Should the
  // forget fail, they are written again below.
  await app.storeReady;
  if (app.storeState === 'ok') {
    app.journal = { puts: [], dels: [] };
    await app.store.clear().catch((e) => storeFailed(e));
  }
  let code;
  try { code = await app.api.forget(); } catch (e) { code = -1; }
  // Positions still queued belong to the forgotten phone: they must not reach the server
  // under the next registration (a review saw 13 of them come back that way).
  if ([0, 204, 401, 404].includes(code)) {
    app.batch = []; app.batchDropped = 0; app.batchRefused = 0; app.uploadError = null; app.queueEpoch += 1; app.restored = 0;
  } else {
    for (const p of app.batch) persistAdd(p);
  }
  const said = { 0: 'this phone is not registered with the server', 204: 'the server forgot this phone: its fixes and positions there are deleted',
    401: 'the server had already forgotten this phone', 404: 'the server had already forgotten this phone' }[code];
  status(said ?? (code === -1 ? 'forget failed: no server' : `forget failed (HTTP ${code}): try again`));
}

// ------------------------------------------------------------------ boot

window.tofu = {
  start: async () => { await ready; return start(); },
  stop: () => stop(),
  state: () => (app.tracker ? app.tracker.state() : null),
  replay: async (traceText, siteJson, opts = {}) => {
    await ready;
    return coreReplay(traceText, typeof siteJson === 'string' ? siteJson : JSON.stringify(siteJson), opts);
  },
  // Extras for tests and debugging (not part of the DESIGN.md contract).
  demo: async () => { await ready; return start({ demo: true }); },
  place: (x, y, std_m = 1.0) => app.tracker.init(now(), x, y, std_m),
  device: () => app.api.device,
  fixLog: () => app.fixLog.slice(),
  /** Wall-clock time (ms since the Unix epoch, as `Date.now()`) of tracker time `t_s`. */
  epochMs: (t_s) => performance.timeOrigin + app.t0_ms + t_s * 1000,
  traceText: () => app.log.lines().join('\n'),
  /** Memory bounds of a session (see LIMITS_RT); tests lower them. */
  limits: LIMITS_RT,
  /** Positions waiting for the server and those dropped from the queue while offline;
   * `restored`: those of them loaded at start from the last session; `persistent`: whether
   * the queue is kept across reloads (IndexedDB; null while it opens). */
  queue: () => ({ queued: app.batch.length, dropped: app.batchDropped, refused: app.batchRefused, error: app.uploadError,
    restored: app.restored, persistent: { ok: true, failed: false }[app.storeState] ?? null }),
  logDropped: () => app.log.dropped,
  /** The map's view box, site metres {x0, x1, y0, y1}. */
  view: () => ({ ...app.map.box }),
  Tracker: () => Tracker,
};

// The queue of the last session, if one was kept: restored beside the boot (Start does not
// wait for it; a Forget does).
app.storeReady = restoreQueue();

const ready = (async () => {
  // Start waits for the core and the site: tapped before, it failed on the core's missing
  // memory, or ran on no site and was replaced by the tracker of the site that came after.
  $('start').disabled = true;
  bindUi();
  if (app.settingsNote) message(app.settingsNote, false);
  await init();
  const { site, text, base, fallback, refused } = await loadSite();
  app.site = site; app.siteText = text; app.siteFallback = fallback;
  app.map.setSite(site, base);
  newTracker();
  requestAnimationFrame(render);
  status(`ready (core ${core_version()}, ${site.anchors.length} anchors)`);
  if (refused) message(`The site ${refused}. The bundled illustrative site is shown instead: check Settings → Site URL.`, false);
  $('start').disabled = false;
  if ('serviceWorker' in navigator) navigator.serviceWorker.register('sw.js').catch(() => { /* no offline shell */ });
  window.tofu.ready_ms = performance.now();
  document.body.dataset.ready = 'true';
  if (params.has('demo')) start({ demo: true });
})().catch((e) => { status(`failed to start: ${e.message}`); message(`The app failed to load: ${e.message}`, false); });
