// Screen Wake Lock while measuring, and sensors that stop with Stop. An init script wraps
// the real navigator.wakeLock.request (the browser still grants or refuses it) and keeps
// the sentinels it returns; another observes the sensors the page starts (Generic Sensor
// objects' own `activated`, window devicemotion listeners). Readings keep coming through
// the CDP overrides after Stop: the tracker must not consume them.
//
// Hiding the page: headless Chromium 156 keeps every page `visible` whatever is done to it
// (tried: another tab opened and brought to front, Target.activateTarget of another tab,
// Emulation.setFocusEmulationEnabled false, Page.setWebLifecycleState frozen → active,
// Browser.setWindowBounds minimized — focus goes, visibility stays and the lock is kept).
// So the hidden page is emulated: document.visibilityState/hidden answer from the test, the
// wrapper releases the held sentinels as the browser does when a page is hidden, and
// `visibilitychange` is dispatched on document.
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
/** Init script (after watchWakeLock): `window.__setVisibility('hidden' | 'visible')` makes
 * document.visibilityState and document.hidden say so, on 'hidden' releases every held
 * wake lock sentinel (the browser's "handle a visibility change"), and fires
 * `visibilitychange` on document. */
function emulateVisibility() {
  let state = 'visible';
  Object.defineProperty(Document.prototype, 'visibilityState', { configurable: true, get: () => state });
  Object.defineProperty(Document.prototype, 'hidden', { configurable: true, get: () => state === 'hidden' });
  window.__setVisibility = async (s) => {
    state = s;
    if (s === 'hidden') await Promise.all(window.__wake.filter((r) => r.sentinel && !r.sentinel.released).map((r) => r.sentinel.release()));
    document.dispatchEvent(new Event('visibilitychange'));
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

test('a wake lock the browser released while the page was hidden is asked for again when it is shown, only while measuring', async () => {
  const { page, cdp } = await open([emulateVisibility]);
  const lines = walkLines();
  await clickStart(page, 'true');
  assert.deepEqual(await wakeSeen(page), [{ type: 'screen', error: null, released: false }]);
  // Hidden: the browser releases the lock; nothing is asked for while hidden.
  await page.evaluate(() => window.__setVisibility('hidden'));
  assert.equal(await page.evaluate(() => document.hidden), true);
  await page.waitForTimeout(300);
  assert.deepEqual(await wakeSeen(page), [{ type: 'screen', error: null, released: true }], 'released, no request while hidden');
  assert.match(await page.locator('#r-screen').textContent(), /released while hidden/);
  // Shown again: a new 'screen' request, granted by the browser, and the screen kept on.
  await page.evaluate(() => window.__setVisibility('visible'));
  await page.waitForFunction(() => window.__wake.length === 2 && window.__wake[1].sentinel, null, { timeout: 5000 });
  assert.deepEqual(await wakeSeen(page), [{ type: 'screen', error: null, released: true }, { type: 'screen', error: null, released: false }]);
  assert.match(await page.locator('#r-screen').textContent(), /kept on/);
  // A visibilitychange while the lock is held asks for nothing.
  await page.evaluate(() => document.dispatchEvent(new Event('visibilitychange')));
  await page.waitForTimeout(300);
  assert.equal((await wakeSeen(page)).length, 2, 'no second lock while one is held');
  // Measuring went on through it all.
  const t0 = (await page.evaluate(() => window.tofu.state())).t ?? 0;
  await feedTrace(cdp, lines, { maxS: 6 });
  const st = await page.evaluate(() => window.tofu.state());
  assert.ok(st.t > t0 + 4 && st.steps >= 3, `measuring: ${JSON.stringify(st)}`);
  // After Stop: hidden and shown again, no request.
  await clickStart(page, 'false');
  assert.deepEqual((await wakeSeen(page)).map((r) => r.released), [true, true], 'Stop released the second lock');
  await page.evaluate(() => window.__setVisibility('hidden'));
  await page.evaluate(() => window.__setVisibility('visible'));
  await page.waitForTimeout(500);
  assert.equal((await wakeSeen(page)).length, 2, 'no request after Stop');
  assert.doesNotMatch(await page.locator('#r-screen').textContent(), /kept on/);
  await page.close();
});
