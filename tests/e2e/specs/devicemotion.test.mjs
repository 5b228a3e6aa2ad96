// The DeviceMotion/DeviceOrientation fallback with real browser events: the Generic Sensor
// API classes are removed from `window` before the app loads (as on iOS Safari or
// Firefox), and the CDP sensor overrides drive Chromium's own trusted `devicemotion`
// (accelerometer → accelerationIncludingGravity, gyroscope → rotationRate in °/s) and
// `deviceorientationabsolute` (absolute-orientation → alpha/beta/gamma) events. No
// synthetic dispatchEvent anywhere. The walk is the sensors spec's fixture
// (tests/e2e/fixtures/walk.jsonl, 21 truth steps), with the same step tolerance.
import test from 'node:test';
import assert from 'node:assert/strict';
import { staticServer, launch, SENSORS, feedTrace, openPhone, removeGenericSensors, walkLines } from '../lib.mjs';

let srv, br;
test.before(async () => { srv = await staticServer(); br = await launch(); });
test.after(async () => { await br?.close(); await srv?.close(); });

/** The session log's samples of one type, as the app handed them to the tracker. */
async function logged(page, type) {
  const text = await page.evaluate(() => window.tofu.traceText());
  return text.split('\n').filter(Boolean).map((l) => JSON.parse(l)).filter((e) => e.type === type);
}

/** True when every logged vector equals, in order, one of the fed readings (|Δ| ≤ tol per
 * axis): the samples reached the tracker on the right axes and in the right units. Returns
 * the index of the first logged sample that matches no later reading, or -1. */
function firstUnmatched(loggedVecs, fedVecs, tol) {
  let j = 0;
  for (let i = 0; i < loggedVecs.length; i++) {
    const v = loggedVecs[i];
    while (j < fedVecs.length && !fedVecs[j].every((f, k) => Math.abs(f - v[k]) <= tol)) j++;
    if (j === fedVecs.length) return i;
  }
  return -1;
}

async function startByClick(page) {
  await page.click('#start');
  await page.waitForFunction(() => document.body.dataset.running === 'true' || document.body.dataset.sensorError, null, { timeout: 15000 });
  assert.equal(await page.evaluate(() => document.body.dataset.running), 'true', await page.locator('#message-text').textContent());
}

test('DeviceMotion fallback: the fixture walk through real devicemotion events counts its steps', async () => {
  const { page, cdp } = await openPhone(br, srv.url, { initScripts: [removeGenericSensors] });
  assert.deepEqual(await page.evaluate(() => ['Accelerometer', 'Gyroscope', 'Magnetometer', 'AbsoluteOrientationSensor'].filter((c) => c in window)), [], 'Generic Sensor API removed');
  // First readings, so that events flow before Start (as on a phone at rest).
  await cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
  await cdp.send('Emulation.setSensorOverrideReadings', { type: 'gyroscope', reading: { xyz: { x: 0, y: 0, z: 0 } } });
  await startByClick(page);
  // The UI names the sensor path in use.
  assert.match(await page.locator('#r-sensors').textContent(), /DeviceMotion/);
  assert.match(await page.locator('#status').textContent(), /DeviceMotion/);
  const lines = walkLines();
  const start = JSON.parse(lines.find((l) => l.includes('"truth"') && l.includes('"x"')));
  await page.evaluate(([x, y]) => window.tofu.place(x, y, 0.3), [start.x, start.y]);
  const truthSteps = await feedTrace(cdp, lines);
  await page.waitForTimeout(1000);
  const st = await page.evaluate(() => window.tofu.state());
  console.log(`# DeviceMotion walk: ${st.steps} steps detected, truth ${truthSteps}; heading ${st.heading_rad}`);
  assert.ok(truthSteps > 10);
  // The sensors spec's tolerance (CDP streams are real time and rounded).
  assert.ok(Math.abs(st.steps - truthSteps) <= Math.max(2, 0.15 * truthSteps), `steps ${st.steps} vs ${truthSteps}`);
  assert.ok(st.x !== null && Number.isFinite(st.cov_xx), 'dead-reckoned position');
  // Every sample the tracker got is one of the readings fed, on the same axes and in SI
  // units: Chromium rounds accelerometer readings to 0.1 m/s² and the gyroscope to 0.1 °/s.
  const fed = lines.map((l) => JSON.parse(l));
  const fedAccel = [[0, 0, 9.81], ...fed.filter((e) => e.type === 'accel').map((e) => [e.x, e.y, e.z])];
  const fedGyro = [[0, 0, 0], ...fed.filter((e) => e.type === 'gyro').map((e) => [e.x, e.y, e.z])];
  const accel = (await logged(page, 'accel')).map((e) => [e.x, e.y, e.z]);
  const gyro = (await logged(page, 'gyro')).map((e) => [e.x, e.y, e.z]);
  assert.ok(accel.length > fedAccel.length * 0.8 && gyro.length > fedGyro.length * 0.8, `${accel.length} accel, ${gyro.length} gyro samples logged`);
  const ia = firstUnmatched(accel, fedAccel, 0.051), ig = firstUnmatched(gyro, fedGyro, 0.1 * Math.PI / 180 / 2 + 1e-6);
  assert.equal(ia, -1, `accel sample ${ia} ${JSON.stringify(accel[ia])} is no fed reading`);
  assert.equal(ig, -1, `gyro sample ${ig} ${JSON.stringify(gyro[ig])} is no fed reading (axes or units)`);
  // A distinctive rotation rate (rad/s) arrives on its own axes.
  await cdp.send('Emulation.setSensorOverrideReadings', { type: 'gyroscope', reading: { xyz: { x: 0.5, y: -0.25, z: 0.125 } } });
  await page.waitForTimeout(300);
  const last = (await logged(page, 'gyro')).at(-1);
  for (const [k, want] of [['x', 0.5], ['y', -0.25], ['z', 0.125]]) assert.ok(Math.abs(last[k] - want) < 0.002, `gyro ${k} ${last[k]} vs ${want}`);
  await page.evaluate(() => window.tofu.stop());
  await page.close();
});

test('DeviceMotion fallback: deviceorientationabsolute gives the orientation fed and the same heading as the Generic Sensor API', async () => {
  // Device → East-North-Up quaternions [x, y, z, w]: yaw 0°, 90°, −60° with some tilt.
  const quat = (yawDeg, pitchDeg) => {
    const [y, p] = [yawDeg * Math.PI / 360, pitchDeg * Math.PI / 360];
    // qz(yaw)·qx(pitch)
    return [Math.cos(y) * Math.sin(p), Math.sin(y) * Math.sin(p), Math.sin(y) * Math.cos(p), Math.cos(y) * Math.cos(p)];
  };
  const poses = [quat(0, 30), quat(90, 20), quat(-60, 45)];
  const headings = {};
  for (const path of ['generic', 'devicemotion']) {
    const { page, cdp } = await openPhone(br, srv.url, { initScripts: path === 'devicemotion' ? [removeGenericSensors] : [] });
    // Chromium fires devicemotion only once every overridden sensor backing it
    // (accelerometer, gyroscope) has a reading.
    await cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
    await cdp.send('Emulation.setSensorOverrideReadings', { type: 'gyroscope', reading: { xyz: { x: 0, y: 0, z: 0 } } });
    await startByClick(page);
    assert.match(await page.locator('#r-sensors').textContent(), path === 'generic' ? /Generic Sensor API/ : /DeviceMotion/);
    headings[path] = [];
    for (const q of poses) {
      await cdp.send('Emulation.setSensorOverrideReadings', { type: 'absolute-orientation', reading: { quaternion: { x: q[0], y: q[1], z: q[2], w: q[3] } } });
      await page.waitForTimeout(400);
      const o = (await logged(page, 'orientation')).at(-1);
      assert.ok(o, `${path}: an orientation sample was logged`);
      // q and −q are the same rotation; Chromium rounds quaternions to ~1e-3 and the
      // fallback goes through Euler angles and back.
      const dot = Math.abs(o.quat.reduce((s, v, i) => s + v * q[i], 0));
      assert.ok(dot > 1 - 1e-4, `${path}: orientation ${JSON.stringify(o.quat)} vs fed ${JSON.stringify(q)} (|q·q'| = ${dot})`);
      headings[path].push((await page.evaluate(() => window.tofu.state())).heading_rad);
    }
    await page.evaluate(() => window.tofu.stop());
    await page.close();
  }
  console.log(`# headings (rad): generic ${headings.generic.map((h) => h?.toFixed(3))}, devicemotion ${headings.devicemotion.map((h) => h?.toFixed(3))}`);
  headings.devicemotion.forEach((h, i) => {
    const g = headings.generic[i];
    assert.ok(Number.isFinite(h) && Number.isFinite(g), `pose ${i}: headings ${g}, ${h}`);
    const d = Math.abs(Math.atan2(Math.sin(h - g), Math.cos(h - g)));
    assert.ok(d < 2 * Math.PI / 180, `pose ${i}: devicemotion heading ${h} vs generic ${g}`);
  });
  // The poses differ in yaw, so the headings must differ too (the check above is not vacuous).
  const span = Math.abs(Math.atan2(Math.sin(headings.generic[1] - headings.generic[0]), Math.cos(headings.generic[1] - headings.generic[0])));
  assert.ok(span > 60 * Math.PI / 180, `yaw 0° → 90° moved the heading by ${span} rad`);
});
