// Shared helpers of the e2e specs: a static server for web/, Chromium launch (Debian's
// /usr/bin/chromium through playwright-core, TOOLCHAIN.md), the native `tofu` binary.
import http from 'node:http';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { execFileSync, spawn } from 'node:child_process';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

export const REPO = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
// TOFU_E2E_WEB: another web/ tree (with its pkg/) to run the specs against, e.g. an older
// commit's, to see a new spec fail there.
export const WEB = process.env.TOFU_E2E_WEB ? path.resolve(process.env.TOFU_E2E_WEB) : path.join(REPO, 'web');
export const ARTIFACTS = path.join(REPO, 'artifacts');
export const SENSORS = ['accelerometer', 'gyroscope', 'magnetometer', 'absolute-orientation'];

const TYPES = { '.html': 'text/html', '.js': 'text/javascript', '.mjs': 'text/javascript', '.css': 'text/css',
  '.wasm': 'application/wasm', '.json': 'application/json', '.webmanifest': 'application/manifest+json',
  '.svg': 'image/svg+xml', '.png': 'image/png' };

/** Serves web/ on 127.0.0.1:0; resolves to {url, close()}. API paths answer 404. */
export async function staticServer(root = WEB) {
  const server = http.createServer((req, res) => {
    const u = new URL(req.url, 'http://x');
    let p = path.normalize(decodeURIComponent(u.pathname)).replace(/^(\.\.[/\\])+/, '');
    if (p.endsWith('/')) p += 'index.html';
    const file = path.join(root, p);
    if (!file.startsWith(root) || !fs.existsSync(file) || fs.statSync(file).isDirectory()) { res.writeHead(404); res.end('not found'); return; }
    res.writeHead(200, { 'content-type': TYPES[path.extname(file)] || 'application/octet-stream', 'cache-control': 'no-cache' });
    fs.createReadStream(file).pipe(res);
  });
  await new Promise((r) => server.listen(0, '127.0.0.1', r));
  const sockets = new Set();
  server.on('connection', (s) => { sockets.add(s); s.on('close', () => sockets.delete(s)); });
  return {
    url: `http://127.0.0.1:${server.address().port}/`,
    close: () => new Promise((r) => { for (const s of sockets) s.destroy(); server.close(r); }),
  };
}

/** A fresh persistent Chromium profile (TOOLCHAIN.md flags). */
export async function launch() {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'pw-tofu-'));
  const context = await chromium.launchPersistentContext(dir, {
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium', headless: true,
    viewport: { width: 420, height: 860 },
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync',
      '--enable-features=CDPScreenshotNewSurface,SkipListAccountsWithoutGaiaCookies,GenericSensorExtraClasses'],
  });
  const close = async () => { await context.close(); fs.rmSync(dir, { recursive: true, force: true }); };
  return { context, close };
}

let built = false;
/** Path of the native release `tofu` binary, (re)built once per test process so that it
 * is never older than the core the page's wasm was built from. */
export function tofuBin() {
  const bin = path.join(REPO, 'target', 'release', 'tofu');
  if (!built) {
    execFileSync('cargo', ['build', '--release', '-p', 'tofu', '--bin', 'tofu'], { cwd: REPO, stdio: 'inherit' });
    built = true;
  }
  return bin;
}

/** Runs `tofu ARGS`; returns stdout. */
export function tofu(args) {
  return execFileSync(tofuBin(), args, { cwd: REPO, encoding: 'utf8', maxBuffer: 1 << 28 });
}

/** Starts `tofu serve --demo ARGS` on 127.0.0.1:0 with an in-memory database and web/,
 * admin token `e2e-admin`; resolves to {base (the URL, ending in /), stop()} once the server
 * prints its "listening on" line. `stop()` kills the server by its PID (SIGTERM). */
export async function serveDemo(args = []) {
  const server = spawn(tofuBin(), ['serve', '--demo', '--addr', '127.0.0.1:0', '--db', ':memory:', '--web-dir', WEB, ...args],
    { stdio: ['ignore', 'pipe', 'inherit'], env: { ...process.env, TOFU_ADMIN_TOKEN: 'e2e-admin' } });
  const stop = () => { if (server.exitCode === null) server.kill('SIGTERM'); };
  try {
    const base = await new Promise((resolve, reject) => {
      let out = '';
      const timer = setTimeout(() => reject(new Error(`no "listening on" line: ${out}`)), 60000);
      server.stdout.on('data', (d) => { out += d; const m = /listening on (http:\/\/[^\s]+)/.exec(out); if (m) { clearTimeout(timer); resolve(m[1].replace(/\/?$/, '/')); } });
      server.on('exit', (c) => { clearTimeout(timer); reject(new Error(`tofu serve exited ${c}: ${out}`)); });
    });
    // kill: the server dies at once (SIGKILL), its connections cut mid-answer.
    return { base, stop, kill: () => { if (server.exitCode === null) server.kill('SIGKILL'); } };
  } catch (e) { stop(); throw e; }
}

/** TRACK.csv text → rows with numbers. */
export function parseCsv(text) {
  const [head, ...lines] = text.trim().split('\n');
  const cols = head.split(',');
  return lines.map((l) => Object.fromEntries(l.split(',').map((v, i) => [cols[i], cols[i] === 'source' ? v : Number(v)])));
}

export function tmpdir() { return fs.mkdtempSync(path.join(os.tmpdir(), 'tofu-e2e-')); }

/** Feeds the trace's sensor lines through CDP in real time; returns the truth step count fed.
 * `onEvent(e, t)`, if given, is awaited for every line (truth lines included) at its time
 * `t` (s from the first line), before its reading is sent: a hook for other real-time
 * inputs such as geolocation. `sent`, if given, gets `[Date.now(), e.t]` pushed for every
 * reading sent, so that a page state can be mapped back to the trace's clock. `clock`
 * (`{t0_ms, first_t}`, filled in by the first call) lets several calls share one schedule:
 * a chunk fed late is then sent at once to catch up, instead of its lag adding to the next
 * chunk's. */
export async function feedTrace(cdp, lines, { maxS = Infinity, onEvent, sent, clock = {} } = {}) {
  clock.t0_ms ??= Date.now();
  let truthSteps = 0;
  // Readings are sent without waiting for each reply (CDP keeps their order), and the replies
  // are collected before every sleep. Awaiting each of the 300 readings a second in turn made
  // the feed's pace the round-trip time: on a loaded machine it fell behind, caught up in
  // bursts, and the page (which samples the override at its own rate) missed step peaks.
  let pending = [];
  const settle = async () => { const p = pending; pending = []; await Promise.all(p); };
  for (const line of lines) {
    const e = JSON.parse(line);
    clock.first_t ??= e.t;
    const t = e.t - clock.first_t;
    if (t > maxS) break;
    if (e.type === 'truth' && Number.isFinite(e.steps)) truthSteps = e.steps;
    const type = { accel: 'accelerometer', gyro: 'gyroscope', mag: 'magnetometer' }[e.type];
    if (!type && e.type !== 'orientation' && !onEvent) continue;
    const wait = t * 1000 - (Date.now() - clock.t0_ms);
    if (wait > 2 || pending.length >= 64) await settle();
    const left = t * 1000 - (Date.now() - clock.t0_ms);
    if (left > 2) await new Promise((r) => setTimeout(r, left));
    if (onEvent) await onEvent(e, t);
    if (!type && e.type !== 'orientation') continue;
    const reading = e.type === 'orientation'
      ? { quaternion: { x: e.quat[0], y: e.quat[1], z: e.quat[2], w: e.quat[3] } }
      : { xyz: { x: e.x, y: e.y, z: e.z } };
    pending.push(cdp.send('Emulation.setSensorOverrideReadings', { type: type || 'absolute-orientation', reading }));
    sent?.push([Date.now(), e.t]);
  }
  await settle();
  return truthSteps;
}


/** Init script (page.addInitScript) that removes the Generic Sensor API from `window`, as on
 * browsers without it (iOS Safari, Firefox): the app must fall back to DeviceMotion. */
export function removeGenericSensors() {
  for (const name of ['Sensor', 'Accelerometer', 'LinearAccelerationSensor', 'GravitySensor', 'Gyroscope',
    'Magnetometer', 'UncalibratedMagnetometer', 'OrientationSensor', 'AbsoluteOrientationSensor',
    'RelativeOrientationSensor', 'AmbientLightSensor']) delete window[name];
}

/** Init script (for `openPhone`'s `initScripts`, with its argument: `[clockAhead, ms]`): the
 * page's Date.now() runs `ms` ahead of the real clock, as a phone whose clock is set wrong. */
export const clockAhead = (ms) => { const real = Date.now; Date.now = () => real() + ms; };
/** Init script: the page without the service worker. Once the worker controls the page
 * (it claims it soon after the first load), the requests it passes on to the network escape
 * Playwright's routing and `request` events. */
export const noWorker = () => { delete Navigator.prototype.serviceWorker; };

/** Opens the phone view: a new page with `initScripts` ([fn, arg] or fn) and the given CDP
 * sensor overrides enabled before the page's listeners attach; waits until it is ready.
 * `resting`: the accelerometer then reads a phone lying still (gravity alone). */
export async function openPhone(br, url, { overrides = SENSORS, initScripts = [], resting = false } = {}) {
  const page = await br.context.newPage();
  for (const s of initScripts) await (Array.isArray(s) ? page.addInitScript(s[0], s[1]) : page.addInitScript(s));
  const cdp = await br.context.newCDPSession(page);
  for (const type of overrides) await cdp.send('Emulation.setSensorOverrideEnabled', { enabled: true, type });
  await page.goto(url);
  await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
  if (resting) await cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
  return { page, cdp };
}

/** Lines of the e2e walk fixture (tests/e2e/fixtures/walk.jsonl). */
export function walkLines() {
  return fs.readFileSync(path.join(REPO, 'tests/e2e/fixtures/walk.jsonl'), 'utf8').trim().split('\n');
}

/** Init script that observes, without changing them, the sensors the page starts:
 * `window.__sensors.generic` holds every Generic Sensor object started (its `activated`
 * is the browser's own state), `window.__sensors.listeners[type]` the number of window
 * listeners of that type currently added (devicemotion, deviceorientationabsolute, …). */
export function watchSensors() {
  const w = { generic: [], listeners: {} };
  window.__sensors = w;
  if (window.Sensor) {
    const start = Sensor.prototype.start;
    Sensor.prototype.start = function () { if (!w.generic.includes(this)) w.generic.push(this); return start.call(this); };
  }
  const add = EventTarget.prototype.addEventListener, remove = EventTarget.prototype.removeEventListener;
  EventTarget.prototype.addEventListener = function (type, ...rest) {
    if (this === window) w.listeners[type] = (w.listeners[type] || 0) + 1;
    return add.call(this, type, ...rest);
  };
  EventTarget.prototype.removeEventListener = function (type, ...rest) {
    if (this === window) w.listeners[type] = (w.listeners[type] || 0) - 1;
    return remove.call(this, type, ...rest);
  };
}

/** What watchSensors saw: {active: names of Generic sensors now activated, started: how
 * many were started, listeners: {type: count}}. */
export function sensorsSeen(page) {
  return page.evaluate(() => ({
    active: window.__sensors.generic.filter((s) => s.activated).map((s) => s.constructor.name),
    started: window.__sensors.generic.length,
    listeners: { ...window.__sensors.listeners },
  }));
}
