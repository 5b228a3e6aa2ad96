// The compass heading on the DeviceMotion fallback as iOS Safari gives it. iOS fires no
// `deviceorientationabsolute`; its `deviceorientation` alpha turns from an arbitrary start
// and the compass is `webkitCompassHeading` (degrees clockwise from magnetic north, top of
// the device) with `webkitCompassAccuracy`. Chromium has neither, so an init script makes
// an iOS-like stand-in: the Generic Sensor API and `ondeviceorientationabsolute` removed,
// listeners for `deviceorientationabsolute` never attached, and `deviceorientation` events
// carrying webkitCompassHeading dispatched at 30 Hz with the pose the test sets. Motion
// comes from Chromium's own devicemotion events (CDP sensor overrides). The site served
// has a rotated frame, so the tracker's heading must be the compass heading taken through
// it: psi_site = psi_magnetic + declination − rotation (DESIGN.md).
import test from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { staticServer, launch, feedTrace, openPhone, removeGenericSensors, walkLines, WEB } from '../lib.mjs';

/** Init script: iOS-like orientation events. `window.__pose = {heading, accuracy, alpha,
 * beta, gamma}` (degrees) is what the stand-in dispatches, with `withCompass`; without,
 * no deviceorientation event carries a compass heading (and none is dispatched). */
function iosOrientation(withCompass) {
  for (let o = window; o; o = Object.getPrototypeOf(o)) {
    if (Object.getOwnPropertyDescriptor(o, 'ondeviceorientationabsolute')) delete o.ondeviceorientationabsolute;
  }
  const add = EventTarget.prototype.addEventListener;
  EventTarget.prototype.addEventListener = function (type, ...rest) {
    if (this === window && type === 'deviceorientationabsolute') return undefined; // iOS never fires it
    return add.call(this, type, ...rest);
  };
  window.__pose = null;
  window.__dispatched = 0;
  if (!withCompass) return;
  setInterval(() => {
    const p = window.__pose;
    if (!p) return;
    const e = new DeviceOrientationEvent('deviceorientation', { alpha: p.alpha, beta: p.beta, gamma: p.gamma, absolute: false });
    Object.defineProperty(e, 'webkitCompassHeading', { value: p.heading, enumerable: true });
    Object.defineProperty(e, 'webkitCompassAccuracy', { value: p.accuracy, enumerable: true });
    window.dispatchEvent(e);
    window.__dispatched++;
  }, 33);
}

// A site whose +y axis points 25° east of true north, 3° east declination.
const SITE = { ...JSON.parse(fs.readFileSync(path.join(WEB, 'site-default.json'), 'utf8')), frame: { rotation_deg: 25, declination_deg: 3 } };
const DEG = Math.PI / 180;
const wrapDeg = (d) => ((d % 360) + 540) % 360 - 180;

let srv, br;
test.before(async () => {
  srv = await staticServer();
  br = await launch();
  await br.context.route('**/api/v1/site', (r) => r.fulfill({ contentType: 'application/json', body: JSON.stringify(SITE) }));
});
test.after(async () => { await br?.close(); await srv?.close(); });

async function openIos(withCompass) {
  const o = await openPhone(br, srv.url, { initScripts: [removeGenericSensors, [iosOrientation, withCompass]] });
  assert.equal(await o.page.evaluate(() => 'ondeviceorientationabsolute' in window), false, 'no deviceorientationabsolute, as on iOS');
  // Chromium fires devicemotion only once both sensors behind it have a reading.
  await o.cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
  await o.cdp.send('Emulation.setSensorOverrideReadings', { type: 'gyroscope', reading: { xyz: { x: 0, y: 0, z: 0 } } });
  return o;
}

async function startByClick(page) {
  await page.click('#start');
  await page.waitForFunction(() => document.body.dataset.running === 'true' || document.body.dataset.sensorError, null, { timeout: 30000 });
  assert.equal(await page.evaluate(() => document.body.dataset.running), 'true', await page.locator('#message-text').textContent());
}

test('iOS compass: webkitCompassHeading on deviceorientation is the tracker heading, through the site frame', async () => {
  const { page } = await openIos(true);
  const site = await page.evaluate(async () => (await (await fetch('api/v1/site')).json()).frame);
  assert.deepEqual(site, SITE.frame, 'the page gets the rotated site');
  // Poses (degrees): the compass heading, and an alpha that has nothing to do with it (iOS
  // alpha is relative to an arbitrary start). beta/gamma: flat, rolled, tilted up.
  const poses = [
    { heading: 10, accuracy: 5, alpha: 250, beta: 0, gamma: 0 },
    { heading: 95, accuracy: 5, alpha: 17, beta: 35, gamma: 0 },
    { heading: 200, accuracy: 10, alpha: 300, beta: 0, gamma: 20 },
    { heading: 300, accuracy: 5, alpha: 120, beta: 60, gamma: 0 },
    { heading: 359, accuracy: 15, alpha: 181, beta: 80, gamma: 0 },
  ];
  await page.evaluate((p) => { window.__pose = p; }, poses[0]);
  await startByClick(page);
  assert.match(await page.locator('#r-sensors').textContent(), /DeviceMotion.*heading from webkitCompassHeading/);
  const got = [];
  for (const p of poses) {
    await page.evaluate((q) => { window.__pose = q; }, p);
    await page.waitForTimeout(500);
    const st = await page.evaluate(() => window.tofu.state());
    const want = wrapDeg(p.heading + site.declination_deg - site.rotation_deg);
    assert.ok(Number.isFinite(st.heading_rad), `a heading for ${JSON.stringify(p)}: ${JSON.stringify(st)}`);
    const err = Math.abs(wrapDeg(st.heading_rad / DEG - want));
    got.push(`${p.heading}° → ${(st.heading_rad / DEG).toFixed(1)}° (want ${want}°)`);
    assert.ok(err < 3, `compass ${p.heading}°: tracker heading ${st.heading_rad / DEG}° vs ${want}° (site frame)`);
  }
  console.log(`# compass → psi_site: ${got.join(', ')}`);
  // The orientations the tracker got came from these events (no other heading source).
  const n = await page.evaluate(() => window.tofu.traceText().split('\n').filter((l) => l.includes('"orientation"')).length);
  assert.ok(n > 20 && n <= await page.evaluate(() => window.__dispatched), `${n} orientation samples`);
  // An invalid compass (negative accuracy, as iOS reports an uncalibrated heading) is not used.
  const before = n;
  await page.evaluate(() => { window.__pose = { ...window.__pose, heading: 45, accuracy: -1 }; });
  // Events dispatched before the change may still land (a loaded machine delivered 3): count
  // from when they have, then no sample may come from the invalid compass.
  const orientations = () => page.evaluate(() => window.tofu.traceText().split('\n').filter((l) => l.includes('"orientation"')).length);
  await page.waitForTimeout(400);
  const settled = await orientations();
  await page.waitForTimeout(600);
  const after = await orientations();
  assert.ok(after <= settled + 1 && settled <= before + 5, `${after - settled} orientation samples from an invalid compass (${settled - before} in flight)`);
  await page.evaluate(() => window.tofu.stop());
  await page.close();
});

test('no compass heading at all (no webkitCompassHeading, no deviceorientationabsolute): the Sensors readout says so', async () => {
  const { page, cdp } = await openIos(false);
  await startByClick(page);
  const readout = await page.locator('#r-sensors').textContent();
  console.log(`# Sensors: "${readout}"`);
  assert.match(readout, /DeviceMotion.*no compass heading/);
  // Measuring goes on (steps), without a heading.
  await feedTrace(cdp, walkLines(), { maxS: 6 });
  const st = await page.evaluate(() => window.tofu.state());
  assert.ok(st.steps >= 3, `steps without a compass: ${JSON.stringify(st)}`);
  assert.equal(st.heading_rad, null, 'no heading without a compass');
  assert.match(await page.locator('#r-sensors').textContent(), /no compass heading/);
  await page.evaluate(() => window.tofu.stop());
  await page.close();
});
