// The admin view (admin.html) against `tofu serve --demo`: with the admin token it lists every
// device from the server's stream with its position and 1σ, follows new reports, and drops a
// device that is forgotten (DELETE /api/v1/devices/{id}). A wrong token is told so.
import test from 'node:test';
import assert from 'node:assert/strict';
import { launch, serveDemo } from '../lib.mjs';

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
