// The admin view (admin.html) against `tofu serve --demo`: with the admin token it lists every
// device from the server's stream with its position and 1σ, follows new reports, and drops a
// device that is forgotten (DELETE /api/v1/devices/{id}). A wrong token is told so. A phone
// that measures shows on it, and its Settings button "Forget this phone" takes it off.
import test from 'node:test';
import assert from 'node:assert/strict';
import { launch, openPhone, serveDemo } from '../lib.mjs';

test('admin view: every device live, a forgotten one removed', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    const api = async (method, p, token, body) => {
      const r = await fetch(new URL(p, base), { method, headers: { 'content-type': 'application/json', ...(token ? { authorization: `Bearer ${token}` } : {}) },
        body: body === undefined ? undefined : JSON.stringify(body) });
      const text = await r.text();
      return { status: r.status, json: text ? JSON.parse(text) : null };
    };
    const report = async (dev, x, y) => {
      const r = await api('POST', `api/v1/devices/${dev.id}/positions`, dev.token,
        { positions: [{ t: Date.now() / 1000, x, y, cov: [[0.25, 0], [0, 0.25]] }] });
      assert.equal(r.status, 200, JSON.stringify(r.json));
    };
    const a = (await api('POST', 'api/v1/devices')).json, b = (await api('POST', 'api/v1/devices')).json;
    await report(a, 3.0, -10.0);
    await report(b, 6.5, -20.25);

    br = await launch();
    const page = await br.context.newPage();
    await page.goto(new URL('admin.html', base).href);
    const rows = () => page.$$eval('#devices tr', (trs) => trs.map((tr) => [...tr.children].map((td) => td.textContent)));
    // A wrong token: the stream is refused and the page says so.
    await page.fill('#token', 'not-the-token');
    await page.click('#login button');
    await page.waitForFunction(() => /stream error/.test(document.getElementById('status').textContent), null, { timeout: 10000 });
    assert.deepEqual(await rows(), []);
    // The admin token: both devices with their positions (the stream's snapshot).
    await page.fill('#token', 'e2e-admin');
    await page.click('#login button');
    await page.waitForFunction(() => document.querySelectorAll('#devices tr').length === 2, null, { timeout: 10000 });
    assert.equal(await page.textContent('#status'), 'connected');
    const byId = (rs) => Object.fromEntries(rs.map((r) => [r[0], r.slice(1, 4)]));
    assert.deepEqual(byId(await rows()), { [a.id]: ['3.00', '-10.00', '0.50'], [b.id]: ['6.50', '-20.25', '0.50'] });
    // A new report moves its device.
    await report(a, 4.0, -11.5);
    await page.waitForFunction((id) => [...document.querySelectorAll('#devices tr')].some((tr) => tr.children[0].textContent === id && tr.children[1].textContent === '4.00'), a.id, { timeout: 10000 });
    // A forgotten device leaves the map.
    const r = await api('DELETE', `api/v1/devices/${b.id}`, b.token);
    assert.equal(r.status, 204);
    await page.waitForFunction(() => document.querySelectorAll('#devices tr').length === 1, null, { timeout: 10000 });
    assert.deepEqual(Object.keys(byId(await rows())), [a.id]);
    // A reload (a new stream, its snapshot) does not bring it back.
    await page.reload();
    await page.waitForFunction(() => document.querySelectorAll('#devices tr').length === 1, null, { timeout: 10000 });
    assert.deepEqual(Object.keys(byId(await rows())), [a.id]);
  } finally {
    await br?.close();
    stop();
  }
});

test('a phone that forgets itself leaves the admin map', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const admin = await br.context.newPage();
    await admin.goto(new URL('admin.html', base).href);
    await admin.fill('#token', 'e2e-admin');
    await admin.click('#login button');
    await admin.waitForFunction(() => document.getElementById('status').textContent === 'connected', null, { timeout: 10000 });
    // The phone measures (sensors held still): the server's first fix places it, and its
    // fused positions reach the admin map.
    const { page: phone, cdp } = await openPhone(br, base);
    await cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
    const started = await phone.evaluate(() => window.tofu.start());
    assert.equal(started.ok, true, JSON.stringify(started));
    const dev = await phone.evaluate(() => window.tofu.device());
    assert.ok(dev?.id, JSON.stringify(dev));
    await admin.waitForFunction((id) => [...document.querySelectorAll('#devices tr')].some((tr) => tr.children[0].textContent === id), dev.id, { timeout: 20000 });
    // Forget it: measuring stops, the server deletes it, the map drops it.
    await phone.click('details.settings summary');
    await phone.click('#s-forget');
    await phone.waitForFunction(() => /the server forgot this phone/.test(document.getElementById('status').textContent), null, { timeout: 10000 });
    assert.equal(await phone.evaluate(() => window.tofu.device()), null);
    assert.equal(await phone.evaluate(() => localStorage.getItem('tofu.device')), null);
    assert.equal(await phone.evaluate(() => document.body.dataset.running), 'false');
    await admin.waitForFunction(() => document.querySelectorAll('#devices tr').length === 0, null, { timeout: 10000 });
    const track = await fetch(new URL(`api/v1/devices/${dev.id}/track`, base), { headers: { authorization: 'Bearer e2e-admin' } });
    assert.equal(track.status, 404, 'the server no longer knows the device');
    // Again: nothing left to forget.
    await phone.click('#s-forget');
    await phone.waitForFunction(() => /not registered/.test(document.getElementById('status').textContent), null, { timeout: 10000 });
  } finally {
    await br?.close();
    stop();
  }
});
