// Outdoor gait calibration with GPS (Settings: calibration distance empty = GPS). The
// geolocation permission is granted on the browser context and positions are driven with
// context.setGeolocation while the fixture walk (tests/e2e/fixtures/walk.jsonl, twice: 42
// truth steps) is fed through the CDP sensor overrides. The GPS positions are the walk
// itself straightened into a line due north: the fix at time t lies s(t) metres north of
// the start, s(t) being the truth path length walked by t, so a straight-line GPS distance
// equals the distance really walked (≥ 20 m, the core's shortest GPS window). Before the
// walk the phone reports a coarse first fix (35 m accuracy, 40 m off), as phones do; the
// core skips fixes worse than 10 m (crate/src/calibrate/gait.rs), and so must the page.
import test from 'node:test';
import assert from 'node:assert/strict';
import { staticServer, launch, feedTrace, openPhone, walkLines } from '../lib.mjs';

const LAT0 = 46.75, LON0 = 7.63;
const EARTH_RADIUS_M = 6_371_008.8; // IUGG mean radius, as the core uses
const northOf = (m) => LAT0 + (m / EARTH_RADIUS_M) * 180 / Math.PI;
const eastOf = (m) => LON0 + (m / (EARTH_RADIUS_M * Math.cos(LAT0 * Math.PI / 180))) * 180 / Math.PI;
const RESULT = /Gait calibrated \((\w+), (\d+) steps over ([\d.]+) m\): stride = ([\d.]+)·f ([+−]) ([\d.]+) m\./;

let srv, br;
test.before(async () => { srv = await staticServer(); br = await launch(); });
test.after(async () => { await br?.close(); await srv?.close(); });

/** Grants geolocation to the page's origin on the browser context and changes nothing else:
 * context.grantPermissions(['geolocation']) would deny every permission it does not list
 * (motion sensors, screen wake lock), with or without an origin (Chromium 156). */
function grantGeolocation(cdp) {
  return cdp.send('Browser.setPermission', { permission: { name: 'geolocation' }, setting: 'granted', origin: srv.url.replace(/\/$/, '') });
}

/** Opens the phone view with GPS calibration selected in Settings, and starts measuring. */
async function openForGps() {
  const o = await openPhone(br, srv.url);
  await o.page.click('details.settings summary');
  await o.page.fill('#s-caldist', '');
  await o.page.click('#s-save');
  await o.cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
  await o.page.click('#start');
  await o.page.waitForFunction(() => document.body.dataset.running === 'true' || document.body.dataset.sensorError, null, { timeout: 15000 });
  assert.equal(await o.page.evaluate(() => document.body.dataset.running), 'true', await o.page.locator('#message-text').textContent());
  return o;
}

/** The fixture's truth: step times and the path length walked, per pass. */
function truthOf(lines) {
  const ev = lines.map((l) => JSON.parse(l));
  const pos = ev.filter((e) => e.type === 'truth' && Number.isFinite(e.x));
  let length = 0;
  for (let i = 1; i < pos.length; i++) length += Math.hypot(pos[i].x - pos[i - 1].x, pos[i].y - pos[i - 1].y);
  const steps = ev.filter((e) => e.type === 'truth' && Number.isFinite(e.steps));
  return { length, steps: steps.at(-1).steps, cadence_hz: (steps.length - 1) / (steps.at(-1).t - steps[0].t) };
}

test('GPS gait calibration: a straight walk with fixes gives a plausible stride from the distance walked', async () => {
  const { page, cdp } = await openForGps();
  await grantGeolocation(cdp);
  await br.context.setGeolocation({ latitude: LAT0, longitude: eastOf(40), accuracy: 35 }); // coarse first fix
  const lines = walkLines();
  const truth = truthOf(lines);
  await page.click('#calibrate');
  assert.equal(await page.locator('#calibrate').textContent(), 'Stop (GPS)');
  await page.waitForTimeout(1500); // the coarse fix arrives first
  // Feed the walk twice; GPS once a second along the straightened path.
  let walked = 0, prev = null, nextFix = 0, sent = 0, firstGood = null, lastGood = null;
  const sendFix = async (s) => {
    await br.context.setGeolocation({ latitude: northOf(s), longitude: LON0, accuracy: 4 });
    sent++; firstGood ??= s; lastGood = s;
  };
  let truthSteps = 0;
  for (let pass = 0; pass < 2; pass++) {
    prev = null;
    const t0 = Date.now() / 1000;
    truthSteps += await feedTrace(cdp, lines, {
      onEvent: async (e) => {
        if (e.type !== 'truth' || !Number.isFinite(e.x)) return;
        if (prev) walked += Math.hypot(e.x - prev.x, e.y - prev.y);
        prev = e;
        if (Date.now() / 1000 >= nextFix) { nextFix = Date.now() / 1000 + 1; await sendFix(walked); }
      },
    });
    assert.ok(Date.now() / 1000 - t0 > 14, 'the pass was fed in real time');
  }
  await sendFix(walked); // a last fix where the walk ended
  // Wait until the page has had it (its session log records every fix it receives).
  await page.waitForFunction((lat) => window.tofu.traceText().split('\n').some((l) => l.includes('"gps"') && Math.abs(JSON.parse(l).lat - lat) < 1e-9),
    northOf(lastGood), { timeout: 15000 });
  await page.waitForTimeout(300);
  const progress = await page.locator('#message-text').textContent();
  console.log(`# during the walk: "${progress}"`);
  const used = Number((/(\d+) GPS fixes/.exec(progress) || [])[1]);
  assert.ok(used >= 0.8 * sent && used <= sent, `${used} of ${sent} good fixes used (the coarse one skipped): "${progress}"`);
  await page.click('#calibrate'); // Stop (GPS)
  const msg = await page.locator('#message-text').textContent();
  console.log(`# ${msg}`);
  const m = RESULT.exec(msg);
  assert.ok(m, `calibration result shown: "${msg}"`);
  const [steps, distance, slope] = [Number(m[2]), Number(m[3]), Number(m[4])];
  const intercept = (m[5] === '−' ? -1 : 1) * Number(m[6]);
  // The distance is the straight-line GPS distance from the first to the last good fix.
  const want = lastGood - firstGood;
  console.log(`# GPS distance ${distance} m (fed ${want.toFixed(2)} m, path ${walked.toFixed(2)} m), ${steps} steps (truth ${truthSteps})`);
  assert.ok(want >= 20, `a walk of ≥ 20 m (${want} m)`);
  assert.ok(Math.abs(distance - want) <= 0.15, `distance ${distance} m vs ${want} m fed`);
  assert.ok(Math.abs(steps - truthSteps) <= Math.max(2, 0.15 * truthSteps), `steps ${steps} vs truth ${truthSteps}`);
  // Finite, applied, and plausible: at the walk's cadence the fitted stride is the distance
  // per step of this walk (within the step-count tolerance) and a human stride.
  assert.ok(Number.isFinite(slope) && Number.isFinite(intercept));
  const st = await page.evaluate(() => window.tofu.state());
  assert.ok(Math.abs(st.gait_slope - slope) < 1e-3 && Math.abs(st.gait_intercept - intercept) < 1e-3, `profile applied: ${JSON.stringify(st)}`);
  assert.equal(st.calibrating, false);
  const stride = slope * truth.cadence_hz + intercept;
  const truthStride = (2 * truth.length) / truthSteps;
  console.log(`# stride at ${truth.cadence_hz.toFixed(2)} steps/s: ${stride.toFixed(3)} m (walk's truth ${truthStride.toFixed(3)} m)`);
  assert.ok(Math.abs(stride / truthStride - 1) <= 0.2, `stride ${stride} m vs truth ${truthStride} m`);
  assert.ok(stride > 0.3 && stride < 1.3, `stride ${stride} m`);
  assert.equal(await page.locator('#calibrate').textContent(), 'Calibrate gait');
  // The calibrated profile outlives this session: Stop, Start again, and it is in use.
  await page.click('#start'); // Stop
  await page.waitForFunction(() => document.body.dataset.running === 'false');
  await page.click('#start');
  await page.waitForFunction(() => document.body.dataset.running === 'true', null, { timeout: 15000 });
  const again = await page.evaluate(() => window.tofu.state());
  assert.ok(Math.abs(again.gait_slope - slope) < 1e-3 && Math.abs(again.gait_intercept - intercept) < 1e-3, `profile after a restart: ${again.gait_slope}, ${again.gait_intercept}`);
  await page.click('#start');
  await page.close();
});

test('GPS gait calibration with the location permission denied: a clear message, measuring goes on', async () => {
  // Back to the defaults (motion sensors granted, location 'prompt'): headless Chromium
  // answers the location prompt with a denial.
  await br.context.clearPermissions();
  const { page } = await openForGps();
  assert.equal(await page.evaluate(async () => (await navigator.permissions.query({ name: 'geolocation' })).state), 'prompt');
  await page.click('#calibrate');
  await page.waitForFunction(() => /denied/i.test(document.getElementById('message-text').textContent), null, { timeout: 10000 });
  const msg = await page.locator('#message-text').textContent();
  assert.match(msg, /location permission denied/i);
  assert.match(msg, /calibration distance/i, 'the message names the alternative');
  assert.equal(await page.locator('#calibrate').textContent(), 'Calibrate gait', 'calibration ended');
  const st = await page.evaluate(() => window.tofu.state());
  assert.equal(st.calibrating, false);
  assert.equal(await page.evaluate(() => document.body.dataset.running), 'true', 'still measuring');
  await page.click('#start');
  await page.close();
});

test('gait calibration over a known distance (Settings) still works beside the GPS one', async () => {
  const { page, cdp } = await openPhone(br, srv.url);
  const lines = walkLines();
  const truth = truthOf(lines);
  const known = Number(truth.length.toFixed(1)); // the distance the walk really covers
  await page.click('details.settings summary');
  await page.fill('#s-caldist', String(known));
  await page.click('#s-save');
  await cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
  await page.click('#start');
  await page.waitForFunction(() => document.body.dataset.running === 'true', null, { timeout: 15000 });
  await page.click('#calibrate');
  assert.equal(await page.locator('#calibrate').textContent(), `Stop after ${known} m`);
  const truthSteps = await feedTrace(cdp, lines);
  await page.waitForTimeout(1000);
  await page.click('#calibrate');
  const msg = await page.locator('#message-text').textContent();
  console.log(`# ${msg}`);
  const m = RESULT.exec(msg);
  assert.ok(m, `calibration result shown: "${msg}"`);
  assert.equal(Number(m[3]), known);
  assert.ok(Math.abs(Number(m[2]) - truthSteps) <= Math.max(2, 0.15 * truthSteps), `steps ${m[2]} vs truth ${truthSteps}`);
  const stride = Number(m[4]) * truth.cadence_hz + (m[5] === '−' ? -1 : 1) * Number(m[6]);
  assert.ok(Math.abs(stride / (truth.length / truthSteps) - 1) <= 0.2, `stride ${stride} m vs truth ${truth.length / truthSteps} m`);
  await page.click('#start');
  await page.close();
});
