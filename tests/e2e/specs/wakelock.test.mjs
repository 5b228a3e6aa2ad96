// Screen Wake Lock while measuring, and sensors that stop with Stop. An init script wraps
// the real navigator.wakeLock.request (the browser still grants or refuses it) and keeps
// the sentinels it returns; another observes the sensors the page starts (Generic Sensor
// objects' own `activated`, window devicemotion listeners). Readings keep coming through
// the CDP overrides after Stop: the tracker must not consume them.
import test from 'node:test';
import assert from 'node:assert/strict';
import { staticServer, launch, feedTrace, openPhone, removeGenericSensors, watchSensors, sensorsSeen, walkLines } from '../lib.mjs';

/** Init script: records every wake lock request and its sentinel or error. */
function watchWakeLock() {
  window.__wake = [];
  const wl = navigator.wakeLock;
  if (!wl) return;
  const request = wl.request.bind(wl);
  wl.request = async (type) => {
    const rec = { type, sentinel: null, error: null };
    window.__wake.push(rec);
    try { rec.sentinel = await request(type); return rec.sentinel; } catch (e) { rec.error = e.name; throw e; }
  };
}
const wakeSeen = (page) => page.evaluate(() => window.__wake.map((r) => ({ type: r.type, error: r.error, released: r.sentinel ? r.sentinel.released : null })));

let srv, br;
test.before(async () => { srv = await staticServer(); br = await launch(); });
test.after(async () => { await br?.close(); await srv?.close(); });

async function open(initScripts = []) {
  const o = await openPhone(br, srv.url, { initScripts: [...initScripts, watchSensors, watchWakeLock] });
  await o.cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
  await o.cdp.send('Emulation.setSensorOverrideReadings', { type: 'gyroscope', reading: { xyz: { x: 0, y: 0, z: 0 } } });
  return o;
}

async function clickStart(page, want) {
  await page.click('#start');
  await page.waitForFunction((w) => document.body.dataset.running === w, want, { timeout: 15000 });
}

/** Measures, stops, and checks that readings fed after Stop are not consumed. */
async function measureThenStop(page, cdp, lines) {
  await clickStart(page, 'true');
  const t0 = (await page.evaluate(() => window.tofu.state())).t ?? 0;
  await feedTrace(cdp, lines.slice(0, lines.length / 2));
  const during = await page.evaluate(() => ({ st: window.tofu.state(), log: window.tofu.traceText().length }));
  assert.ok(during.st.t > t0 + 4 && during.st.steps >= 3, `measuring: ${JSON.stringify(during.st)}`);
  await clickStart(page, 'false');
  const stopped = await page.evaluate(() => ({ st: window.tofu.state(), log: window.tofu.traceText().length }));
  await feedTrace(cdp, lines.slice(lines.length / 2));
  const after = await page.evaluate(() => ({ st: window.tofu.state(), log: window.tofu.traceText().length }));
  assert.equal(after.st.t, stopped.st.t, 'tracker time stands still after Stop while readings are fed');
  assert.equal(after.st.steps, stopped.st.steps, 'no steps after Stop');
  assert.equal(after.log, stopped.log, 'no sample logged after Stop');
  return during.st;
}

test('Start holds a screen wake lock, Stop releases it and stops the Generic sensors', async () => {
  const { page, cdp } = await open();
  const lines = walkLines();
  assert.deepEqual(await wakeSeen(page), [], 'no wake lock before Start');
  await clickStart(page, 'true');
  assert.deepEqual(await wakeSeen(page), [{ type: 'screen', error: null, released: false }]);
  assert.match(await page.locator('#r-screen').textContent(), /kept on/);
  const seen = await sensorsSeen(page);
  assert.ok(seen.active.includes('Accelerometer'), `sensors active while measuring: ${JSON.stringify(seen)}`);
  await clickStart(page, 'false');
  assert.deepEqual(await wakeSeen(page), [{ type: 'screen', error: null, released: true }], 'Stop released the wake lock');
  assert.doesNotMatch(await page.locator('#r-screen').textContent(), /kept on/);
  const off = await sensorsSeen(page);
  assert.ok(off.started >= 1 && off.active.length === 0, `sensors still active after Stop: ${JSON.stringify(off)}`);
  // A second session: a new lock, sensors again, and again nothing consumed after Stop.
  await measureThenStop(page, cdp, lines);
  const w = await wakeSeen(page);
  assert.equal(w.length, 2);
  assert.ok(w.every((r) => r.type === 'screen' && r.error === null && r.released === true), JSON.stringify(w));
  assert.equal((await sensorsSeen(page)).active.length, 0);
  await page.close();
});

test('DeviceMotion path: Stop removes its listeners and nothing is consumed after it', async () => {
  const { page, cdp } = await open([removeGenericSensors]);
  const st = await measureThenStop(page, cdp, walkLines());
  assert.match(await page.locator('#r-sensors').textContent(), /DeviceMotion/);
  assert.ok(st.steps >= 3);
  const seen = await sensorsSeen(page);
  assert.equal(seen.listeners.devicemotion, 0, JSON.stringify(seen));
  assert.equal(seen.listeners.deviceorientationabsolute, 0, JSON.stringify(seen));
  assert.equal(seen.listeners.deviceorientation, 0, JSON.stringify(seen));
  assert.deepEqual((await wakeSeen(page)).map((r) => r.released), [true]);
  await page.close();
});

test('a refused wake lock is a note, not a failure: measuring goes on', async () => {
  const { page, cdp } = await open();
  // The browser itself refuses the request (NotAllowedError), as a phone in power saving may.
  await cdp.send('Browser.setPermission', { permission: { name: 'screen-wake-lock' }, setting: 'denied', origin: srv.url.replace(/\/$/, '') });
  const lines = walkLines();
  await clickStart(page, 'true');
  assert.deepEqual(await wakeSeen(page), [{ type: 'screen', error: 'NotAllowedError', released: null }]);
  assert.match(await page.locator('#r-screen').textContent(), /may turn off/);
  await clickStart(page, 'false');
  const st = await measureThenStop(page, cdp, lines);
  assert.ok(st.steps >= 3, 'steps counted without a wake lock');
  await page.close();
});
