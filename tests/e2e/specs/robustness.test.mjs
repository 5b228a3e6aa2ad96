// The phone view under misuse and long use, without a server (web/ served statically, so
// no device registers and the tracker dead-reckons): Settings refuse out-of-range values and
// an older version's stored bad value falls back to its default instead of bricking Start;
// an implausible gait calibration is refused and the profile can be reset; Stop during
// Start leaves nothing running; a second tab does not measure beside the first; the map
// zooms back in after a wild position; the session log stays bounded; and the status and
// sensor messages say what happened.
import test from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import { staticServer, launch, openPhone, feedTrace, walkLines, removeGenericSensors, watchSensors } from '../lib.mjs';

let srv, br;
test.before(async () => { srv = await staticServer(); br = await launch(); });
test.after(async () => { await br?.close(); await srv?.close(); });

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
/** Page errors (uncaught exceptions and rejections) of `page`. */
function pageErrors(page) { const errs = []; page.on('pageerror', (e) => errs.push(e.message)); return errs; }
const still = (cdp) => cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
const text = (page, sel) => page.locator(sel).textContent();

test('settings: out-of-range values are refused; a stored bad value falls back to the default', async (t) => {
  const { page, cdp } = await openPhone(br, srv.url);
  t.after(() => page.close());
  const errs = pageErrors(page);
  await still(cdp);
  await page.click('details.settings summary');
  for (const [thr, hz, why] of [['-1', '25', /Fix threshold/], ['0.01', '25', /Fix threshold/], ['', '25', /Fix threshold/], ['1.5', '1000', /Sensor frequency/], ['1.5', '3', /Sensor frequency/]]) {
    await page.fill('#s-threshold', thr); await page.fill('#s-hz', hz);
    await page.click('#s-save');
    assert.equal(await text(page, '#status'), 'settings not saved', `${thr} / ${hz}`);
    assert.match(await text(page, '#message-text'), why);
    // Said beside the buttons too: on a phone the status and message are a screen above.
    assert.match(await text(page, '#s-note'), why);
    assert.equal(await page.evaluate(() => localStorage.getItem('tofu.settings')), null, `${thr} / ${hz} not stored`);
  }
  await page.fill('#s-threshold', '2'); await page.fill('#s-hz', '30');
  await page.click('#s-save');
  assert.match(await text(page, '#status'), /settings saved/);
  assert.match(await text(page, '#s-note'), /settings saved/);
  assert.deepEqual(JSON.parse(await page.evaluate(() => localStorage.getItem('tofu.settings'))), { threshold_m: 2, hz: 30, site: 'api/v1/site', cal_m: 20 });
  // An older version stored -1: the app starts on the default and says so.
  await page.evaluate(() => localStorage.setItem('tofu.settings', JSON.stringify({ threshold_m: -1, hz: 25, site: 'api/v1/site', cal_m: 20 })));
  await page.reload();
  await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
  assert.match(await text(page, '#message-text'), /reset to the defaults.*threshold_m -1 → 1\.5/);
  const r = await page.evaluate(() => window.tofu.start());
  assert.equal(r.ok, true, JSON.stringify(r));
  assert.equal(await page.inputValue('#s-threshold'), '1.5');
  await page.evaluate(() => window.tofu.stop());
  assert.deepEqual(errs, []);
  // ?demo with the stored bad value: no uncaught error either (the demo itself needs the
  // server, which a static server is not: that is said in the message).
  const p2 = await br.context.newPage();
  const errs2 = pageErrors(p2);
  await p2.addInitScript(() => localStorage.setItem('tofu.settings', JSON.stringify({ threshold_m: 0, hz: 25 })));
  await p2.goto(`${srv.url}?demo`);
  await p2.waitForFunction(() => document.body.dataset.sensorError, null, { timeout: 30000 });
  assert.match(await text(p2, '#message-text'), /demo (needs the Tofu server|could not register this phone)/);
  // The header says the server is what is missing, not the sensors.
  assert.equal(await text(p2, '#status'), 'no server');
  assert.deepEqual(errs2, []);
  await p2.close();
});

test('gait calibration: a 3 s walk is refused and not saved; Settings resets the profile', async (t) => {
  const { page, cdp } = await openPhone(br, srv.url);
  t.after(() => page.close());
  await still(cdp);
  assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
  await page.click('#calibrate');
  await feedTrace(cdp, walkLines(), { maxS: 3 });
  await page.click('#calibrate');
  assert.match(await text(page, '#message-text'), /Calibration refused: the walk was too short/);
  assert.equal(await page.evaluate(() => localStorage.getItem('tofu.gait')), null, 'nothing saved');
  // A new walk replaces that refusal with what to do; a Stop during it says it was cancelled.
  await page.click('#calibrate');
  assert.match(await text(page, '#message-text'), /^Calibrating: walk 20 m/);
  await page.evaluate(() => window.tofu.stop());
  assert.match(await text(page, '#message-text'), /^Gait calibration cancelled/);
  assert.equal(await page.evaluate(() => localStorage.getItem('tofu.gait')), null, 'nothing saved');
  // A bad profile saved by an older version: Settings shows it and resets it.
  await page.evaluate(() => localStorage.setItem('tofu.gait', JSON.stringify({ slope: 4.689, intercept: -0.863 })));
  await page.reload();
  await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
  await page.click('details.settings summary');
  assert.match(await text(page, '#s-gait'), /calibrated: stride 7\.58 m/);
  await page.click('#s-gait-reset');
  assert.equal(await page.evaluate(() => localStorage.getItem('tofu.gait')), null);
  assert.equal(await text(page, '#s-gait'), 'default');
});

test('Stop while Start is starting leaves nothing running; the next Start feeds each sample once', async (t) => {
  const { page, cdp } = await openPhone(br, srv.url, { overrides: ['accelerometer', 'gyroscope'], initScripts: [removeGenericSensors, watchSensors] });
  t.after(() => page.close());
  const errs = pageErrors(page);
  await still(cdp);
  await cdp.send('Emulation.setSensorOverrideReadings', { type: 'gyroscope', reading: { xyz: { x: 0, y: 0, z: 0 } } });
  await page.click('#start');
  await sleep(400); // DeviceMotion is up, the heading wait (1 s) is not over
  assert.equal(await text(page, '#start'), 'Stop');
  await page.click('#start');
  await sleep(2500);
  assert.equal(await text(page, '#start'), 'Start');
  assert.equal(await text(page, '#status'), 'stopped');
  assert.equal(await page.evaluate(() => document.body.dataset.running), 'false');
  const l = await page.evaluate(() => window.__sensors.listeners);
  assert.equal(l.devicemotion || 0, 0, JSON.stringify(l));
  // Start again: one listener, no sample twice.
  await page.click('#start');
  await page.waitForFunction(() => document.body.dataset.running === 'true', null, { timeout: 10000 });
  await sleep(1500);
  assert.equal((await page.evaluate(() => window.__sensors.listeners)).devicemotion, 1);
  const dup = await page.evaluate(() => {
    const ts = window.tofu.traceText().split('\n').filter((x) => x.includes('"accel"')).map((x) => JSON.parse(x).t);
    return { n: ts.length, same: ts.filter((t, i) => i && t === ts[i - 1]).length };
  });
  assert.ok(dup.n > 10 && dup.same === 0, JSON.stringify(dup));
  await page.click('#start');
  assert.deepEqual(errs, []);
});

test('a second tab does not measure beside the first', async (t) => {
  const a = await openPhone(br, srv.url), b = await openPhone(br, srv.url);
  t.after(() => Promise.all([a.page.close(), b.page.close()]));
  await still(a.cdp); await still(b.cdp);
  assert.equal((await a.page.evaluate(() => window.tofu.start())).ok, true);
  const r = await b.page.evaluate(() => window.tofu.start());
  assert.equal(r.ok, false, JSON.stringify(r));
  assert.equal(r.reason, 'other-tab');
  assert.match(await text(b.page, '#message-text'), /Another tab of Tofu is measuring/);
  assert.equal(await b.page.evaluate(() => document.body.dataset.running), undefined);
  // Once the first stops, the second may.
  await a.page.evaluate(() => window.tofu.stop());
  assert.equal((await b.page.evaluate(() => window.tofu.start())).ok, true);
  await b.page.evaluate(() => window.tofu.stop());
  });

/** Metres per 100 CSS px of the map, measured the way a user would: two taps on the map,
 * each placing the phone (no server: a tap sets the position). */
async function metresPer100px(page) {
  const box = await page.locator('#map').boundingBox();
  const at = async (dx) => {
    await page.mouse.click(box.x + box.width / 2 + dx, box.y + box.height / 2);
    return page.evaluate(() => window.tofu.state().x);
  };
  const x0 = await at(-50), x1 = await at(50);
  return x1 - x0;
}

test('the map zooms back in after a wild position', async (t) => {
  const { page, cdp } = await openPhone(br, srv.url);
  t.after(() => page.close());
  await still(cdp);
  assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
  const normal = await metresPer100px(page);
  await page.evaluate(() => window.tofu.place(400, 400));
  await sleep(1000);
  const wild = await metresPer100px(page);
  assert.ok(wild > 5 * normal, `zoomed out for the wild position: ${wild} vs ${normal} m/100 px`);
  // Back among the anchors (the taps above left the phone wherever they landed).
  await page.evaluate(async () => {
    const a = (await (await fetch('site-default.json')).json()).anchors;
    window.tofu.place(a.reduce((s, p) => s + p.x, 0) / a.length, a.reduce((s, p) => s + p.y, 0) / a.length);
  });
  await sleep(22000); // the wild point leaves the last 20 s of the trail
  const back = await metresPer100px(page);
  assert.ok(Math.abs(back - normal) < 0.5 * normal, `zoomed back in: ${back} vs ${normal} m/100 px`);
  await page.evaluate(() => window.tofu.stop());
});

test('the session log is bounded and the export says what it dropped', async (t) => {
  const { page, cdp } = await openPhone(br, srv.url);
  t.after(() => page.close());
  await still(cdp);
  // A cap well under what 6 s of the walk logs even on a slow machine (one CI run's page took
  // only 293 lines in those 6 s): the mechanism is tested, not the real cap.
  await page.evaluate(() => { window.tofu.limits.log_lines = 100; });
  assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
  await feedTrace(cdp, walkLines(), { maxS: 6 });
  const n = await page.evaluate(() => window.tofu.traceText().split('\n').length);
  const dropped = await page.evaluate(() => window.tofu.logDropped());
  assert.ok(n <= 100 && dropped > 0, `${n} lines kept, ${dropped} dropped`);
  await page.evaluate(() => window.tofu.stop());
  const download = page.waitForEvent('download');
  await page.click('#export');
  assert.match(await text(page, '#status'), /first \d+ lines were dropped/);
  // The file is the lines kept, sorted by time (written part by part into the blob).
  const file = await (await download).path();
  const got = fs.readFileSync(file, 'utf8');
  const kept = (await page.evaluate(() => window.tofu.traceText())).split('\n');
  const byTime = kept.map((l, i) => [JSON.parse(l).t ?? Infinity, i, l]).sort((a, b) => a[0] - b[0] || a[1] - b[1]).map((x) => x[2]);
  assert.equal(got, `${byTime.join('\n')}\n`);
});

test('offline, a tap places the phone, but a waypoint tap does not move it before it is scored', async (t) => {
  const { page, cdp } = await openPhone(br, srv.url);
  t.after(() => page.close());
  await still(cdp);
  assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
  const box = await page.locator('#map').boundingBox();
  await page.mouse.click(box.x + box.width * 0.3, box.y + box.height * 0.5);
  const placed = await page.evaluate(() => window.tofu.state());
  assert.ok(Number.isFinite(placed.x), JSON.stringify(placed));
  await page.click('#mark');
  await page.mouse.click(box.x + box.width * 0.7, box.y + box.height * 0.5);
  const after = await page.evaluate(() => window.tofu.state());
  // A still phone: the estimate stays where the first tap put it (a review saw the mark
  // move it, scoring an 8 m error as 0.00 m).
  assert.ok(Math.hypot(after.x - placed.x, after.y - placed.y) < 0.5, `${JSON.stringify(placed)} → ${JSON.stringify(after)}`);
  await page.waitForFunction(() => document.getElementById('r-err').textContent !== '–', null, { timeout: 5000 });
  const err = Number.parseFloat(await text(page, '#r-err'));
  assert.ok(err > 1, `error vs truth ${await text(page, '#r-err')}`);
  await page.evaluate(() => window.tofu.stop());
});

test('messages: the waypoint toggle keeps the status; no compass is said; permission advice fits Android too', async () => {
  {
    const { page, cdp } = await openPhone(br, srv.url);
    await still(cdp);
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    const before = await text(page, '#status');
    assert.ok(before.length > 0);
    await page.click('#mark');
    assert.equal(await text(page, '#status'), 'tap your true position on the map');
    await page.click('#mark');
    assert.equal(await text(page, '#status'), before);
    await page.evaluate(() => window.tofu.stop());
    await page.close();
  }
  {
    // An accelerometer only (the other sensors are not readable without an override).
    const { page, cdp } = await openPhone(br, srv.url, { overrides: ['accelerometer'] });
    await still(cdp);
    const r = await page.evaluate(() => window.tofu.start());
    assert.equal(r.ok, true, JSON.stringify(r));
    assert.match(await text(page, '#message-text'), /heading is unavailable/);
    assert.match(await text(page, '#r-sensors'), /no compass/);
    await page.evaluate(() => window.tofu.stop());
    await page.close();
  }
  {
    // A Chromium with DeviceMotionEvent.requestPermission that answers 'denied'.
    const deny = () => { DeviceMotionEvent.requestPermission = () => Promise.resolve('denied'); };
    const { page } = await openPhone(br, srv.url, { initScripts: [deny] });
    await page.click('#start');
    await page.waitForFunction(() => document.body.dataset.sensorError, null, { timeout: 10000 });
    const msg = await text(page, '#message-text');
    assert.match(msg, /permission denied/);
    assert.match(msg, /site settings/, msg);
    await page.close();
  }
});

test('the map works from the keyboard: arrows move a cursor, Enter places the phone or marks the waypoint', async (t) => {
  const { page, cdp } = await openPhone(br, srv.url);
  t.after(() => page.close());
  await still(cdp);
  const said = () => text(page, '#map-cursor');
  assert.equal(await page.getAttribute('#map', 'tabindex'), '0', 'the map takes focus');
  await page.focus('#map');
  await page.keyboard.press('Enter');
  assert.match(await said(), /press Start first/);
  assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
  await page.focus('#map');
  // Offline with no position: Enter places the phone at the cursor, which starts at the view's centre.
  const v = await page.evaluate(() => window.tofu.view());
  const [cx, cy] = [(v.x0 + v.x1) / 2, (v.y0 + v.y1) / 2];
  await page.keyboard.press('Enter');
  assert.match(await said(), /^position placed at x -?\d+\.\d m, y -?\d+\.\d m$/);
  const placed = await page.evaluate(() => window.tofu.state());
  assert.ok(Math.hypot(placed.x - cx, placed.y - cy) < 0.3, `placed at ${placed.x}, ${placed.y}; centre ${cx}, ${cy}`);
  const scrollY = await page.evaluate(() => window.scrollY);
  for (let i = 0; i < 4; i++) await page.keyboard.press('ArrowRight');
  await page.keyboard.press('Shift+ArrowUp');
  assert.equal(await said(), `cursor at x ${(placed.x + 2).toFixed(1)} m, y ${(placed.y + 5).toFixed(1)} m`);
  assert.equal(await page.evaluate(() => window.scrollY), scrollY, 'the arrows move the cursor, not the page');
  // Mark waypoint from the keyboard: the map gets the focus, Enter marks the cursor's spot.
  await page.focus('#mark');
  await page.keyboard.press('Enter');
  assert.equal(await text(page, '#status'), 'tap your true position on the map');
  assert.equal(await page.evaluate(() => document.activeElement.id), 'map');
  await page.keyboard.press('Escape');
  assert.notEqual(await text(page, '#status'), 'tap your true position on the map', 'Escape cancels the mark');
  await page.focus('#mark');
  await page.keyboard.press('Enter');
  await page.keyboard.press('Enter');
  assert.match(await said(), /^waypoint marked at /);
  const truth = (await page.evaluate(() => window.tofu.traceText())).split('\n').filter((l) => l.includes('"truth"')).map((l) => JSON.parse(l));
  assert.equal(truth.length, 1, JSON.stringify(truth));
  assert.ok(Math.abs(truth[0].x - (placed.x + 2)) < 1e-9 && Math.abs(truth[0].y - (placed.y + 5)) < 1e-9, JSON.stringify(truth[0]));
  const after = await page.evaluate(() => window.tofu.state());
  assert.ok(Math.hypot(after.x - placed.x, after.y - placed.y) < 0.5, 'the mark does not move the estimate');
  await page.evaluate(() => window.tofu.stop());
});

test('loading: Start waits for the core and the site; stored settings that are no object and a site the core refuses leave the page usable', async () => {
  {
    // The site answers after 1.5 s: Start is disabled until then (tapped, it had failed on
    // the core or run on no site, to be replaced by the site's tracker when it came).
    const page = await br.context.newPage();
    const errs = pageErrors(page);
    await page.route('**/api/v1/site', async (route) => { await sleep(1500); return route.continue(); });
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById('start').disabled === true, null, { timeout: 5000 });
    assert.notEqual(await page.evaluate(() => document.body.dataset.ready), 'true');
    await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
    assert.equal(await page.evaluate(() => document.getElementById('start').disabled), false);
    assert.deepEqual(errs, []);
    await page.close();
  }
  {
    // Settings stored as `5`: `k in 5` threw, and the page stayed "loading…" on every reload.
    const page = await br.context.newPage();
    const errs = pageErrors(page);
    await page.addInitScript(() => { if (!sessionStorage.getItem('seeded')) { sessionStorage.setItem('seeded', '1'); localStorage.setItem('tofu.settings', '5'); } });
    await page.goto(srv.url);
    await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
    assert.match(await text(page, '#message-text'), /saved settings were unreadable and were reset to the defaults/);
    assert.deepEqual(JSON.parse(await page.evaluate(() => localStorage.getItem('tofu.settings'))), { threshold_m: 1.5, hz: 25, site: 'api/v1/site', cal_m: 20 });
    assert.deepEqual(errs, []);
    await page.close();
  }
  {
    // A site that parses but that the core refuses (two anchors of one id): the bundled
    // site instead, and the refusal said; Start works (it failed on that site every time).
    const bad = { name: 'dup', anchors: [{ id: 'A', x: 0, y: 0 }, { id: 'A', x: 5, y: 0 }, { id: 'C', x: 0, y: 5 }] };
    const page = await br.context.newPage();
    await page.route('**/api/v1/site', (route) => route.fulfill({ contentType: 'application/json', body: JSON.stringify(bad) }));
    const cdp = await br.context.newCDPSession(page);
    await cdp.send('Emulation.setSensorOverrideEnabled', { enabled: true, type: 'accelerometer' });
    await page.goto(srv.url);
    await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
    const msg = await text(page, '#message-text');
    assert.match(msg, /The site api\/v1\/site: .*duplicate anchor id.*bundled illustrative site/, msg);
    await still(cdp);
    const r = await page.evaluate(() => window.tofu.start());
    assert.equal(r.ok, true, JSON.stringify(r));
    await page.evaluate(() => window.tofu.stop());
    await page.close();
  }
});

test('sensors: no "Magnetometer missing" when the platform orientation gives the heading; a sensor failing mid-session is said', async () => {
  // Chrome for Android has no Magnetometer class without a flag.
  const noMag = () => { delete window.Magnetometer; };
  const { page, cdp } = await openPhone(br, srv.url, { initScripts: [noMag] });
  await still(cdp);
  await cdp.send('Emulation.setSensorOverrideReadings', { type: 'gyroscope', reading: { xyz: { x: 0, y: 0, z: 0 } } });
  await cdp.send('Emulation.setSensorOverrideReadings', { type: 'absolute-orientation', reading: { quaternion: { x: 0, y: 0, z: 0, w: 1 } } });
  const r = await page.evaluate(() => window.tofu.start());
  assert.equal(r.ok, true, JSON.stringify(r));
  assert.doesNotMatch(await text(page, '#message-text'), /Magnetometer/);
  // The gyroscope stops being readable while measuring (its override removed): said.
  await cdp.send('Emulation.setSensorOverrideEnabled', { enabled: false, type: 'gyroscope' });
  await page.waitForFunction(() => /A sensor failed while measuring: Gyroscope/.test(document.getElementById('message-text').textContent), null, { timeout: 10000 });
  assert.equal(await page.evaluate(() => document.body.dataset.running), 'true');
  await page.evaluate(() => window.tofu.stop());
  await page.close();
});

test('settings: a calibration distance that is no number is refused, not read as empty (GPS)', async (t) => {
  const { page } = await openPhone(br, srv.url);
  t.after(() => page.close());
  // Earlier tests of this browser saved settings: start from none.
  await page.evaluate(() => localStorage.removeItem('tofu.settings'));
  await page.click('details.settings summary');
  await page.fill('#s-caldist', '');
  // "-" is what a number field holds as no number: its value reads '' (badInput).
  await page.locator('#s-caldist').pressSequentially('-');
  assert.equal(await page.evaluate(() => document.getElementById('s-caldist').validity.badInput), true);
  await page.click('#s-save');
  assert.equal(await text(page, '#status'), 'settings not saved');
  assert.match(await text(page, '#message-text'), /Calibration distance must be a number/);
  assert.equal(await page.evaluate(() => localStorage.getItem('tofu.settings')), null);
  // Empty is GPS, and saves.
  await page.fill('#s-caldist', '');
  await page.click('#s-save');
  assert.match(await text(page, '#status'), /settings saved/);
  assert.equal(JSON.parse(await page.evaluate(() => localStorage.getItem('tofu.settings'))).cal_m, 0);
  await page.evaluate(() => localStorage.removeItem('tofu.settings'));
});
