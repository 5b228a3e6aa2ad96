// The sensor path in real headless Chromium, page served statically (no server):
// CDP sensor overrides feed a walk (Generic Sensor API → wasm Tracker), the denied and
// no-sensor paths show their messages, the app shell loads offline from the service
// worker, and a screenshot of the phone view is kept (artifacts/) and checked non-blank.
// The walk is tests/e2e/fixtures/walk.jsonl (tofu simulate --seed 11 --scenario
// random-floor-ftm --duration-s 15 --sample-hz 25): 21 truth steps.
import test from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { staticServer, launch, SENSORS, ARTIFACTS, REPO, feedTrace } from '../lib.mjs';

const FIXTURE = path.join(REPO, 'tests/e2e/fixtures/walk.jsonl');

async function open(br, url, { overrides = true } = {}) {
  const page = await br.context.newPage();
  const cdp = await br.context.newCDPSession(page);
  if (overrides) for (const type of SENSORS) await cdp.send('Emulation.setSensorOverrideEnabled', { enabled: true, type });
  const t0 = Date.now();
  await page.goto(url);
  await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
  return { page, cdp, load_ms: Date.now() - t0 };
}

let srv, br;
test.before(async () => { srv = await staticServer(); br = await launch(); });
test.after(async () => { await br?.close(); await srv?.close(); });

test('sensor walk through CDP overrides: steps counted, map drawn, screenshot kept', async () => {
  const { page, cdp, load_ms } = await open(br, srv.url);
  const interactive = await page.evaluate(() => window.tofu.ready_ms);
  console.log(`# page interactive (wasm loaded, site drawn) after ${interactive.toFixed(0)} ms (goto→ready ${load_ms} ms)`);
  // A sanity bound, not the speed target (README's figure is measured on an idle machine):
  // a loaded CI machine took 1137 ms where an idle one takes ~390 ms.
  assert.ok(interactive <= 5000 * (process.env.TOFU_E2E_SLOW ? 3 : 1), `interactive after ${interactive} ms`);
  // Give a first reading so the sensors start cleanly, then Start as the button does.
  await cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
  const started = await page.evaluate(() => window.tofu.start());
  assert.equal(started.ok, true, JSON.stringify(started));
  const lines = fs.readFileSync(FIXTURE, 'utf8').trim().split('\n');
  const start = JSON.parse(lines.find((l) => l.includes('"truth"') && l.includes('"x"')));
  await page.evaluate(([x, y]) => window.tofu.place(x, y, 0.3), [start.x, start.y]);
  const truthSteps = await feedTrace(cdp, lines);
  await page.waitForTimeout(1000);
  const st = await page.evaluate(() => window.tofu.state());
  console.log(`# CDP-fed walk: ${st.steps} steps detected, truth ${truthSteps}; heading ${st.heading_rad}`);
  assert.ok(truthSteps > 10);
  // CDP streams are real time and rounded (TOOLCHAIN.md): a tolerance of 15 % here; the
  // 5 % target is asserted on the longer demo walk.
  assert.ok(Math.abs(st.steps - truthSteps) <= Math.max(2, 0.15 * truthSteps), `steps ${st.steps} vs ${truthSteps}`);
  assert.ok(st.x !== null && Number.isFinite(st.cov_xx), 'dead-reckoned position');
  assert.ok(Number.isFinite(st.heading_rad), 'heading from the sensors');
  for (const k of ['t', 'x', 'y', 'cov_xx', 'cov_xy', 'cov_yy', 'heading_rad', 'steps', 'step_hz', 'speed_mps', 'mode', 'fixes_requested', 'fixes_applied']) assert.ok(k in st, `state has ${k}`);
  fs.mkdirSync(ARTIFACTS, { recursive: true });
  const shot = path.join(ARTIFACTS, 'phone-view.png');
  await page.screenshot({ path: shot, fullPage: true });
  // Non-blank map: count non-white pixels and distinct colours on the canvas itself.
  const px = await page.evaluate(() => {
    const c = document.getElementById('map'), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let ink = 0, red = 0; const colours = new Set();
    for (let i = 0; i < d.length; i += 4) {
      if (d[i] < 240 || d[i + 1] < 240 || d[i + 2] < 240) ink++;
      if (d[i] > 180 && d[i + 1] < 90 && d[i + 2] < 90) red++;
      colours.add((d[i] >> 4) << 8 | (d[i + 1] >> 4) << 4 | d[i + 2] >> 4);
    }
    return { ink: ink / (d.length / 4), red, colours: colours.size };
  });
  console.log(`# screenshot ${shot}: ${(100 * px.ink).toFixed(1)} % ink, ${px.red} dot/trail pixels, ${px.colours} colours`);
  assert.ok(px.ink > 0.01 && px.colours > 5 && px.red > 20, JSON.stringify(px));
  const text = await page.evaluate(() => window.tofu.traceText());
  assert.ok(text.split('\n').length > 100, 'session log recorded');
  await page.evaluate(() => window.tofu.stop());
  assert.equal(await page.evaluate(() => document.body.dataset.running), 'false');
  await page.close();
});

test('no sensors: a clear message offers the demo', async () => {
  const { page } = await open(br, srv.url, { overrides: false });
  const r = await page.evaluate(() => window.tofu.start());
  assert.equal(r.ok, false);
  assert.equal(r.reason, 'missing', r.message);
  const msg = await page.locator('#message-text').textContent();
  assert.match(msg, /No motion sensors/);
  assert.equal(await page.locator('#message-demo').isVisible(), true);
  await page.close();
});

test('denied permission: a clear message offers the demo', async () => {
  const { page, cdp } = await open(br, srv.url);
  for (const name of ['accelerometer', 'gyroscope', 'magnetometer']) await cdp.send('Browser.setPermission', { permission: { name }, setting: 'denied', origin: srv.url.replace(/\/$/, '') });
  const r = await page.evaluate(() => window.tofu.start());
  assert.equal(r.ok, false);
  assert.equal(r.reason, 'denied', r.message);
  assert.match(await page.locator('#message-text').textContent(), /permission denied/);
  assert.equal(await page.locator('#message-demo').isVisible(), true);
  await page.close();
});

test('offline: the app shell and the wasm load from the service worker, dead reckoning runs', async () => {
  const { page, cdp } = await open(br, srv.url);
  await page.waitForFunction(async () => (await navigator.serviceWorker.ready) && navigator.serviceWorker.controller !== null || (await navigator.serviceWorker.ready, false), null, { timeout: 15000 }).catch(() => {});
  await page.reload(); // now controlled by the worker, which has cached the shell
  await page.waitForFunction(() => navigator.serviceWorker.controller !== null, null, { timeout: 15000 });
  await br.context.setOffline(true);
  await page.reload();
  await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
  await cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
  const r = await page.evaluate(() => window.tofu.start());
  assert.equal(r.ok, true, JSON.stringify(r));
  const lines = fs.readFileSync(FIXTURE, 'utf8').trim().split('\n');
  await feedTrace(cdp, lines, { maxS: 6 });
  const st = await page.evaluate(() => window.tofu.state());
  assert.ok(st.steps > 3 && st.x !== null, `offline dead reckoning: ${JSON.stringify(st)}`);
  assert.match(await page.locator('#r-fix').textContent(), /no fix/);
  await page.evaluate(() => window.tofu.stop());
  await br.context.setOffline(false);
  await page.close();
});
