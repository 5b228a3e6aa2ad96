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
    const { page: phone } = await openPhone(br, base, { resting: true });
    const started = await phone.evaluate(() => window.tofu.start());
    assert.equal(started.ok, true, JSON.stringify(started));
    const dev = await phone.evaluate(() => window.tofu.device());
    assert.ok(dev?.id, JSON.stringify(dev));
    await admin.waitForFunction((id) => [...document.querySelectorAll('#devices tr')].some((tr) => tr.children[0].textContent === id), dev.id, { timeout: 20000 });
    // Positions queued on the phone (it believes itself offline for 3 s, so it keeps them)
    // belong to the phone it forgets: they must not reach the server under the next
    // registration (a review saw them come back that way).
    await phone.evaluate(() => Object.defineProperty(navigator, 'onLine', { get: () => false, configurable: true }));
    await phone.waitForTimeout(3000);
    assert.ok((await phone.evaluate(() => window.tofu.queue())).queued > 0, 'positions queued while offline');
    // Forget it: measuring stops, the server deletes it, the map drops it.
    await phone.click('details.settings summary');
    await phone.click('#s-forget');
    await phone.waitForFunction(() => /the server forgot this phone/.test(document.getElementById('status').textContent), null, { timeout: 10000 });
    assert.equal((await phone.evaluate(() => window.tofu.queue())).queued, 0, 'the forgotten phone\'s queue is gone');
    await phone.evaluate(() => delete navigator.onLine);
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

/** A stand-in server: web/ files, and a stream that answers 401 to any token but `good`;
 * its first stream sends a snapshot of A (an hour old) and B (now), then ends (a server
 * restart), and every later one only B, then an update of B after `updateMs`. */
async function fakeStreamServer({ updateMs = 1500 } = {}) {
  const { WEB } = await import('../lib.mjs');
  const fs = await import('node:fs'), path = await import('node:path'), http = await import('node:http');
  let streams = 0;
  const pos = (device, t, x) => `event: position\ndata: ${JSON.stringify({ device, t, x, y: 1, cov: [[0.25, 0], [0, 0.25]], source: 'phone' })}\n\n`;
  const server = http.createServer((req, res) => {
    const u = new URL(req.url, 'http://x');
    if (u.pathname === '/api/v1/stream') {
      if (u.searchParams.get('token') !== 'good') { res.writeHead(401, { 'content-type': 'application/json' }); res.end('{"error":"unauthorized"}'); return; }
      streams += 1;
      res.writeHead(200, { 'content-type': 'text/event-stream', 'cache-control': 'no-store' });
      const now = Date.now() / 1000;
      res.write('retry: 300\n\n');
      if (streams === 1) { res.write(pos('dev-A', now - 3600, 2) + pos('dev-B', now, 3)); setTimeout(() => res.end(), 1500); } else {
        res.write(pos('dev-B', now, 3));
        setTimeout(() => res.write(pos('dev-B', Date.now() / 1000, 4)), updateMs);
      }
      return;
    }
    if (u.pathname.startsWith('/api/')) { res.writeHead(404); res.end(); return; }
    const file = path.join(WEB, u.pathname === '/' ? 'index.html' : u.pathname);
    if (!file.startsWith(WEB) || !fs.existsSync(file) || fs.statSync(file).isDirectory()) { res.writeHead(404); res.end(); return; }
    res.writeHead(200, { 'content-type': file.endsWith('.js') ? 'text/javascript' : file.endsWith('.css') ? 'text/css' : 'text/html' });
    fs.createReadStream(file).pipe(res);
  });
  const sockets = new Set();
  server.on('connection', (s) => { sockets.add(s); s.on('close', () => sockets.delete(s)); });
  await new Promise((r) => server.listen(0, '127.0.0.1', r));
  return { url: `http://127.0.0.1:${server.address().port}/`, close: () => new Promise((r) => { for (const s of sockets) s.destroy(); server.close(r); }) };
}

test('admin view: seen from the position time, a restart reconciles the table, a refused token is told, ?token= wins', async () => {
  const srv = await fakeStreamServer();
  let br;
  try {
    br = await launch();
    const page = await br.context.newPage();
    // A wrong token saved earlier: the stream is refused for good, and the page says why.
    await page.goto(new URL('admin.html', srv.url).href);
    await page.evaluate(() => localStorage.setItem('tofu.admin', 'stale-token'));
    await page.reload();
    await page.waitForFunction(() => /refused the admin token \(HTTP 401\)/.test(document.getElementById('status').textContent), null, { timeout: 10000 });
    assert.doesNotMatch(await page.textContent('#status'), /retrying/);
    // ?token= wins over the saved one.
    await page.goto(new URL('admin.html?token=good', srv.url).href);
    await page.waitForFunction(() => document.querySelectorAll('#devices tr').length === 2, null, { timeout: 10000 });
    const seen = await page.$$eval('#devices tr', (trs) => Object.fromEntries(trs.map((tr) => [tr.children[0].textContent, tr.children[4].textContent])));
    assert.match(seen['dev-A'], /^60 min ago$/, JSON.stringify(seen));
    assert.match(seen['dev-B'], /^[0-3] s ago$/, JSON.stringify(seen));
    await page.evaluate(() => { window.__rowB = [...document.querySelectorAll('#devices tr')].find((tr) => tr.children[0].textContent === 'dev-B'); });
    // The stream ends and reconnects (a restart): its snapshot no longer has A, which
    // leaves; B, which it has, keeps its row, colour and trail (a reconnect had wiped all).
    await page.waitForFunction(() => document.querySelectorAll('#devices tr').length === 1, null, { timeout: 10000 });
    assert.equal(await page.textContent('#devices tr td'), 'dev-B');
    assert.equal(await page.evaluate(() => window.__rowB === document.querySelector('#devices tr')), true, 'B kept its row across the reconnect');
    // Rows are updated in place.
    await page.evaluate(() => { window.__row = document.querySelector('#devices tr'); });
    await page.waitForFunction(() => document.querySelector('#devices tr td:nth-child(2)').textContent === '4.00', null, { timeout: 10000 });
    assert.equal(await page.evaluate(() => window.__row.isConnected && window.__row === document.querySelector('#devices tr')), true);
    // 320 px wide: nothing sticks out sideways.
    await page.setViewportSize({ width: 320, height: 640 });
    await page.waitForTimeout(300);
    assert.ok(await page.evaluate(() => document.documentElement.scrollWidth <= 320), 'no horizontal overflow at 320 px');
  } finally {
    await br?.close();
    await srv.close();
  }
});
