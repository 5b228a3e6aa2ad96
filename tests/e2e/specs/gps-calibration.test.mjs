// Outdoor gait calibration with GPS (Settings: calibration distance empty = GPS). The
// geolocation permission is granted to the page's origin and positions are driven with
// context.setGeolocation while the fixture walk (tests/e2e/fixtures/walk.jsonl: 21 truth
// steps, 15.3 m, 15 s) is fed through the CDP sensor overrides, several passes in a row.
// The GPS positions follow the walk's own shape, pass after pass (each pass goes on from
// where the last ended, its truth steps laid end to end), so a GPS displacement is the
// chord of the path walked, as outdoors; the core divides it by the straightness its step
// bearings trace to get the path length (crate/src/calibrate/gait.rs, `straightness`). Before the walk the
// phone reports a coarse first fix (35 m accuracy, 40 m off), as phones do. The page feeds
// every fix to the core, which builds windows of ≥ 20 m walked between fixes better than
// 10 m (crate/src/calibrate/gait.rs, the code of `tofu calibrate gait`) and fits on them.
import test from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { staticServer, launch, feedTrace, openPhone, walkLines, tofu, tmpdir, WEB } from '../lib.mjs';

const LAT0 = 46.75, LON0 = 7.63;
const EARTH_RADIUS_M = 6_371_008.8; // IUGG mean radius, as the core uses
const northOf = (m) => LAT0 + (m / EARTH_RADIUS_M) * 180 / Math.PI;
const eastOf = (m) => LON0 + (m / (EARTH_RADIUS_M * Math.cos(LAT0 * Math.PI / 180))) * 180 / Math.PI;
const RESULT = /Gait calibrated \((\w+), (\d+) steps over ([\d.]+) m\): stride = ([\d.]+)·f ([+−]) ([\d.]+) m\./;
const GPS_RESULT = / (\d+) GPS windows?, (\d+) of (\d+) fixes used\. Residual ([\d.]+) m, slope ± ([\d.]+), intercept ± ([\d.]+) m over (\d+) segments\./;
const PROGRESS = /Calibrating with GPS: (\d+) of (\d+) GPS fixes usable \(last ±(\d+) m\), (\d+) m walked, (\d+) windows? of 20 m/;

let srv, br;
test.before(async () => { srv = await staticServer(); br = await launch(); });
test.after(async () => { await br?.close(); await srv?.close(); });
// Pages a test opened are closed after it even when it fails: a page left measuring holds
// the app's one-measuring-tab lock (Web Lock tofu.measuring) and the next test's Start is
// refused.
const opened = [];
test.afterEach(async () => { for (const p of opened.splice(0)) await p.close().catch(() => {}); });

/** Grants geolocation to the page's origin on the browser context and changes nothing else:
 * context.grantPermissions(['geolocation']) would deny every permission it does not list
 * (motion sensors, screen wake lock), with or without an origin (Chromium 156). */
function grantGeolocation(cdp) {
  return cdp.send('Browser.setPermission', { permission: { name: 'geolocation' }, setting: 'granted', origin: srv.url.replace(/\/$/, '') });
}

/** Opens the phone view with GPS calibration selected in Settings, and starts measuring. */
async function openForGps() {
  const o = await openPhone(br, srv.url);
  opened.push(o.page);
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

/** Feeds `passes` passes of the fixture walk with a GPS fix (accuracy 4 m) about once a
 * second along the straightened path, and a last one where the walk ends; waits until the
 * page has received that one. Returns {sent, firstGood, lastGood, walked, truthSteps}. */
async function gpsWalk(page, cdp, lines, passes) {
  let walked = 0, prev = null, nextFix = 0, sent = 0, firstGood = null, lastGood = null, truthSteps = 0;
  let east = 0, north = 0, lastLat = null;
  const sendFix = async (s) => {
    lastLat = northOf(north);
    await br.context.setGeolocation({ latitude: lastLat, longitude: eastOf(east), accuracy: 4 });
    sent++; firstGood ??= s; lastGood = s;
  };
  for (let pass = 0; pass < passes; pass++) {
    prev = null;
    const t0 = Date.now() / 1000;
    truthSteps += await feedTrace(cdp, lines, {
      onEvent: async (e) => {
        if (e.type !== 'truth' || !Number.isFinite(e.x)) return;
        if (prev) {
          walked += Math.hypot(e.x - prev.x, e.y - prev.y);
          east += e.x - prev.x; north += e.y - prev.y;
        }
        prev = e;
        if (Date.now() / 1000 >= nextFix) { nextFix = Date.now() / 1000 + 1; await sendFix(walked); }
      },
    });
    assert.ok(Date.now() / 1000 - t0 > 14, 'the pass was fed in real time');
  }
  await sendFix(walked); // a last fix where the walk ended
  // Wait until the page has had it (its session log records every fix it receives).
  await page.waitForFunction((lat) => window.tofu.traceText().split('\n').some((l) => l.includes('"gps"') && Math.abs(JSON.parse(l).lat - lat) < 1e-9),
    lastLat, { timeout: 15000 });
  await page.waitForTimeout(300);
  return { sent, firstGood, lastGood, walked, truthSteps };
}

test('GPS gait calibration: the core\'s 20 m windows over the walk give the walk\'s stride, as tofu calibrate gait does on the same session', async () => {
  const { page, cdp } = await openForGps();
  await grantGeolocation(cdp);
  await br.context.setGeolocation({ latitude: LAT0, longitude: eastOf(40), accuracy: 35 }); // coarse first fix
  const lines = walkLines();
  const truth = truthOf(lines);
  const gait0 = await page.evaluate(() => { const s = window.tofu.state(); return { slope: s.gait_slope, intercept: s.gait_intercept }; });
  await page.click('#calibrate');
  assert.equal(await page.locator('#calibrate').textContent(), 'Stop (GPS)');
  await page.waitForTimeout(1500); // the coarse fix arrives first
  assert.match(await page.locator('#message-text').textContent(), /waiting for a fix better than ±10 m \(last ±35 m\)/);
  const PASSES = 4;
  const fed = await gpsWalk(page, cdp, lines, PASSES);
  const progress = await page.locator('#message-text').textContent();
  console.log(`# during the walk: "${progress}"`);
  const pm = PROGRESS.exec(progress);
  assert.ok(pm, `progress shown: "${progress}"`);
  const [good, fixes, , walkedProfile, windowsSoFar] = pm.slice(1).map(Number);
  assert.ok(good >= 0.8 * fed.sent && good <= fed.sent, `${good} of ${fed.sent} good fixes received`);
  assert.ok(fixes >= good + 1, `the coarse fix counted but not usable: ${good} of ${fixes}`);
  await page.click('#calibrate'); // Stop (GPS)
  const msg = await page.locator('#message-text').textContent();
  console.log(`# ${msg}`);
  const m = RESULT.exec(msg), g = GPS_RESULT.exec(msg);
  assert.ok(m && g, `calibration result shown: "${msg}"`);
  const [steps, distance] = [Number(m[2]), Number(m[3])];
  const windows = Number(g[1]);
  const st = await page.evaluate(() => window.tofu.state());
  const { gait_slope: slope, gait_intercept: intercept } = st;
  assert.ok(Math.abs(slope - Number(m[4])) < 1e-3 && Math.abs(intercept - (m[5] === '−' ? -1 : 1) * Number(m[6])) < 1e-3, `profile applied: ${JSON.stringify(st)}`);
  assert.equal(st.calibrating, false);
  // Windows of ≥ 20 m walked by the step model (the profile before the fit) between good fixes:
  // as many as fit into the distance walked, at least two over four passes of 15.3 m.
  console.log(`# ${windows} windows (${windowsSoFar} before Stop), ${steps} steps over ${distance} m of GPS; walked ${walkedProfile} m by the profile, path ${fed.walked.toFixed(2)} m, ${fed.truthSteps} truth steps`);
  assert.equal(windows, windowsSoFar, 'the windows shown during the walk are those fitted');
  assert.ok(windows >= 2 && windows <= Math.floor((walkedProfile + 1) / 20), `${windows} windows in ${walkedProfile} m walked`);
  assert.equal(Number(g[7]), windows, 'a fresh calibrator: this walk\'s windows are all its segments');
  // The windows' GPS distance lies within the stretch fed between good fixes, and is the
  // distance really walked in them: steps in windows × the walk's true stride.
  const truthStride = truth.length / truth.steps;
  // (The windows' distance is their chord ÷ straightness, so a little over the path is noise.)
  assert.ok(distance <= 1.05 * (fed.lastGood - fed.firstGood) + 0.1, `window distance ${distance} m ≤ ${fed.lastGood - fed.firstGood} m fed`);
  assert.ok(steps <= fed.truthSteps * 1.15, `${steps} steps in windows of ${fed.truthSteps}`);
  assert.ok(Math.abs(distance / (steps * truthStride) - 1) <= 0.15, `window distance ${distance} m vs ${steps} steps × ${truthStride.toFixed(3)} m`);
  // The fitted stride at the walk's cadence is the fixture's true stride.
  const stride = slope * truth.cadence_hz + intercept;
  console.log(`# stride at ${truth.cadence_hz.toFixed(2)} steps/s: ${stride.toFixed(3)} m (truth ${truthStride.toFixed(3)} m); default profile ${(gait0.slope * truth.cadence_hz + gait0.intercept).toFixed(3)} m`);
  assert.ok(Math.abs(stride / truthStride - 1) <= 0.1, `stride ${stride} m vs truth ${truthStride} m`);
  assert.ok(Math.abs(stride / truthStride - 1) < Math.abs((gait0.slope * truth.cadence_hz + gait0.intercept) / truthStride - 1), 'closer to the truth than the profile before');
  // The same session's trace through the native `tofu calibrate gait --source gps` (same
  // windows, same fit): the page ran the core's code, not its own.
  const dir = tmpdir();
  const trace = (await page.evaluate(() => window.tofu.traceText())).split('\n').filter(Boolean)
    .map((l, i) => [JSON.parse(l).t, i, l]).sort((a, b) => a[0] - b[0] || a[1] - b[1]).map((x) => x[2]);
  fs.writeFileSync(path.join(dir, 'session.jsonl'), trace.join('\n') + '\n');
  const site = JSON.parse(fs.readFileSync(path.join(WEB, 'site-default.json'), 'utf8'));
  site.gait = gait0;
  fs.writeFileSync(path.join(dir, 'site.json'), JSON.stringify(site));
  const out = tofu(['calibrate', 'gait', '--source', 'gps', '--no-heading', '--site', path.join(dir, 'site.json'), '--out', path.join(dir, 'out.json'), path.join(dir, 'session.jsonl')]);
  console.log(`# tofu calibrate gait: ${out.trim()}`);
  const native = JSON.parse(fs.readFileSync(path.join(dir, 'out.json'), 'utf8')).gait;
  assert.equal(Number(/over (\d+) segments/.exec(out)[1]), windows, 'same windows');
  // Since the windows are divided by the straightness of the step bearings, the fits agree
  // to 2e-5–4e-4 relative (seen over runs), no longer to 1e-9: the page's step bearings and
  // those of the same samples replayed natively differ slightly (cause not found yet; the
  // step times and cadences, all the fit used before, agree exactly).
  const rel = (a, b) => Math.abs(a - b) / Math.max(Math.abs(a), Math.abs(b), 1e-3);
  assert.ok(rel(native.slope, slope) < 2e-3 && rel(native.intercept, intercept) < 2e-3,
    `native fit ${JSON.stringify(native)} vs page ${slope}, ${intercept}`);
  // The residual and standard errors shown are the fit's (page: 3 and 2 decimals, CLI: 4 and
  // 3), up to the page-vs-CLI difference above: the windows' distances differ by up to a few
  // centimetres (a CI run: residual 0.05 m shown, 0.069 m native), so the residual is
  // compared within 0.05 m and the standard errors within 6e-4 plus 10 %.
  const q = /slope SE ([\d.]+), intercept SE ([\d.]+); residual RMS ([\d.]+) m/.exec(out).slice(1).map(Number);
  const shown = [Number(g[5]), Number(g[6]), Number(g[4])];
  const near = (a, b, tol) => Math.abs(a - b) <= tol + 0.1 * Math.abs(b);
  assert.ok(near(shown[0], q[0], 6e-4) && near(shown[1], q[1], 6e-4) && Math.abs(q[2] - shown[2]) <= 0.05,
    `shown slope ± ${shown[0]}, intercept ± ${shown[1]}, residual ${shown[2]} vs ${q}`);
  fs.rmSync(dir, { recursive: true, force: true });
  assert.equal(await page.locator('#calibrate').textContent(), 'Calibrate gait');
  // The calibrated profile outlives this session: Stop, Start again, and it is in use.
  await page.click('#start'); // Stop
  await page.waitForFunction(() => document.body.dataset.running === 'false');
  await page.click('#start');
  await page.waitForFunction(() => document.body.dataset.running === 'true', null, { timeout: 15000 });
  const again = await page.evaluate(() => window.tofu.state());
  assert.equal(again.gait_slope, slope, 'profile after a restart');
  assert.equal(again.gait_intercept, intercept, 'profile after a restart');
  await page.click('#start');
  await page.close();
});

test('GPS gait calibration over less than 20 m: no window, a message to walk further, the profile unchanged', async () => {
  const { page, cdp } = await openForGps();
  await grantGeolocation(cdp);
  await br.context.setGeolocation({ latitude: LAT0, longitude: eastOf(40), accuracy: 35 }); // coarse, as before
  const before = await page.evaluate(() => window.tofu.state());
  await page.click('#calibrate');
  await page.waitForTimeout(1500);
  const fed = await gpsWalk(page, cdp, walkLines(), 1); // 15.3 m
  const progress = await page.locator('#message-text').textContent();
  assert.match(progress, / 0 windows of 20 m/, progress);
  await page.click('#calibrate');
  const msg = await page.locator('#message-text').textContent();
  console.log(`# ${fed.lastGood.toFixed(1)} m fed: "${msg}"`);
  assert.match(msg, /^Calibration failed: .*at least 20 m walked between GPS fixes better than ±10 m, this walk has [\d.]+ m between its first and last such fix/);
  assert.match(msg, /walk further outdoors/);
  const st = await page.evaluate(() => window.tofu.state());
  assert.equal(st.gait_slope, before.gait_slope, 'profile unchanged');
  assert.equal(st.gait_intercept, before.gait_intercept, 'profile unchanged');
  assert.equal(st.calibrating, false);
  assert.equal(await page.locator('#calibrate').textContent(), 'Calibrate gait');
  assert.equal(await page.evaluate(() => document.body.dataset.running), 'true', 'still measuring');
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
  opened.push(page);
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
