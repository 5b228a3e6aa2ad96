// The iOS motion permission prompt. iOS Safari has no Generic Sensor API and asks for
// motion and orientation access through DeviceMotionEvent.requestPermission() and
// DeviceOrientationEvent.requestPermission(), which only prompt inside a user gesture.
// Chromium lacks both functions, so an init script installs stand-ins that record each
// call (the user activation at the time, and the event being dispatched: a trusted click
// on #start when the call is made synchronously from the Start button's handler, as iOS
// requires) and answer 'granted' or 'denied' per test. The Start button is pressed with
// page.click (real input events), the sensors are Chromium's own devicemotion events
// driven by the CDP overrides.
import test from 'node:test';
import assert from 'node:assert/strict';
import { staticServer, launch, feedTrace, openPhone, removeGenericSensors, watchSensors, sensorsSeen, walkLines } from '../lib.mjs';

/** Init script: iOS-like requestPermission stand-ins that resolve to `answer`. */
function iosPermission(answer) {
  window.__perm = [];
  for (const [name, C] of [['motion', window.DeviceMotionEvent], ['orientation', window.DeviceOrientationEvent]]) {
    C.requestPermission = function requestPermission() {
      const ev = window.event;
      window.__perm.push({ name, active: navigator.userActivation.isActive, event: ev ? ev.type : null,
        trusted: ev ? ev.isTrusted : null, target: ev && ev.target ? ev.target.id : null });
      // Like iOS: without a user activation the request is refused, never prompted.
      if (!navigator.userActivation.isActive) return Promise.reject(new DOMException('requires a user gesture', 'NotAllowedError'));
      return Promise.resolve(answer);
    };
  }
}

let srv, br;
test.before(async () => { srv = await staticServer(); br = await launch(); });
test.after(async () => { await br?.close(); await srv?.close(); });

async function openIos(answer) {
  const o = await openPhone(br, srv.url, { initScripts: [removeGenericSensors, watchSensors, [iosPermission, answer]] });
  // Readings flowing before Start, as on a phone: only the permission holds them back.
  await o.cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
  await o.cdp.send('Emulation.setSensorOverrideReadings', { type: 'gyroscope', reading: { xyz: { x: 0, y: 0, z: 0 } } });
  assert.deepEqual(await o.page.evaluate(() => window.__perm), [], 'nothing asked before Start');
  await o.page.click('#start');
  await o.page.waitForFunction(() => document.body.dataset.running === 'true' || document.body.dataset.sensorError, null, { timeout: 15000 });
  return o;
}

function assertAskedFromStartClick(calls) {
  for (const name of ['motion', 'orientation']) {
    const c = calls.filter((x) => x.name === name);
    assert.equal(c.length, 1, `${name}.requestPermission called once: ${JSON.stringify(calls)}`);
    assert.deepEqual(c[0], { name, active: true, event: 'click', trusted: true, target: 'start' }, `${name}: asked inside the Start click`);
  }
}

test('iOS permission granted: asked from the Start click, then measuring starts on DeviceMotion', async () => {
  const { page, cdp } = await openIos('granted');
  assertAskedFromStartClick(await page.evaluate(() => window.__perm));
  assert.equal(await page.evaluate(() => document.body.dataset.running), 'true', await page.locator('#message-text').textContent());
  assert.match(await page.locator('#r-sensors').textContent(), /DeviceMotion/);
  assert.equal((await sensorsSeen(page)).listeners.devicemotion, 1, 'devicemotion listener attached');
  const t0 = (await page.evaluate(() => window.tofu.state())).t;
  await feedTrace(cdp, walkLines(), { maxS: 6 });
  const st = await page.evaluate(() => window.tofu.state());
  assert.ok(st.t > (t0 ?? 0) + 4 && st.steps >= 3, `measuring: ${JSON.stringify(st)}`);
  await page.click('#start'); // Stop
  assert.equal(await page.evaluate(() => document.body.dataset.running), 'false');
  await page.close();
});

test('iOS permission denied: a clear message offers the demo, no sensor starts', async () => {
  const { page, cdp } = await openIos('denied');
  assertAskedFromStartClick(await page.evaluate(() => window.__perm));
  assert.equal(await page.evaluate(() => document.body.dataset.sensorError), 'denied');
  assert.notEqual(await page.evaluate(() => document.body.dataset.running), 'true');
  const msg = await page.locator('#message-text').textContent();
  assert.match(msg, /permission denied/i);
  assert.match(msg, /demo/i, 'the message names the way out');
  assert.equal(await page.locator('#message-demo').isVisible(), true);
  assert.match(await page.locator('#r-sensors').textContent(), /denied/);
  assert.equal(await page.locator('#start').textContent(), 'Start');
  // Nothing listens and nothing is consumed while readings keep coming.
  await feedTrace(cdp, walkLines(), { maxS: 2 });
  const seen = await sensorsSeen(page);
  assert.ok(!seen.listeners.devicemotion && !seen.listeners.deviceorientationabsolute, JSON.stringify(seen));
  assert.equal(await page.evaluate(() => window.tofu.traceText()), '', 'no sample reached the tracker');
  assert.equal((await page.evaluate(() => window.tofu.state())).steps, 0);
  await page.close();
});
