// A phone that starts while the server is unreachable: it dead-reckons on the bundled site,
// asks for no fix against that site's anchors, and once the server answers it registers,
// takes the server's site and is placed by a fix. The page is served by a small proxy here
// that answers 502 for /api/ until the test lets it through to `tofu serve --demo`.
import test from 'node:test';
import assert from 'node:assert/strict';
import http from 'node:http';
import fs from 'node:fs';
import path from 'node:path';
import { launch, openPhone, serveDemo, WEB } from '../lib.mjs';

/** Serves web/ itself and /api/ from `upstream` while `gate.open`, else 502. */
async function gatedServer(upstream, gate) {
  const server = http.createServer(async (req, res) => {
    const u = new URL(req.url, 'http://x');
    if (u.pathname.startsWith('/api/')) {
      if (!gate.open) { res.writeHead(502); res.end('bad gateway'); return; }
      const chunks = [];
      for await (const c of req) chunks.push(c);
      const r = await fetch(new URL(u.pathname + u.search, upstream), { method: req.method, headers: { ...req.headers, host: undefined },
        body: ['GET', 'HEAD'].includes(req.method) ? undefined : Buffer.concat(chunks) });
      res.writeHead(r.status, { 'content-type': r.headers.get('content-type') || 'application/json' });
      res.end(Buffer.from(await r.arrayBuffer()));
      return;
    }
    const file = path.join(WEB, path.normalize(u.pathname.endsWith('/') ? u.pathname + 'index.html' : u.pathname));
    if (!file.startsWith(WEB) || !fs.existsSync(file) || fs.statSync(file).isDirectory()) { res.writeHead(404); res.end(); return; }
    const type = { '.html': 'text/html', '.js': 'text/javascript', '.wasm': 'application/wasm', '.json': 'application/json', '.css': 'text/css' }[path.extname(file)];
    res.writeHead(200, { 'content-type': type || 'application/octet-stream' });
    fs.createReadStream(file).pipe(res);
  });
  await new Promise((r) => server.listen(0, '127.0.0.1', r));
  return { url: `http://127.0.0.1:${server.address().port}/`, close: () => new Promise((r) => { server.closeAllConnections(); server.close(r); }) };
}

test('a server that comes up late: the phone registers, takes its site and is placed by a fix', async () => {
  const { base, stop } = await serveDemo();
  const gate = { open: false };
  const front = await gatedServer(base, gate);
  let br;
  try {
    const serverSite = await (await fetch(new URL('api/v1/site', base))).json();
    const bundled = JSON.parse(fs.readFileSync(path.join(WEB, 'site-default.json'), 'utf8'));
    br = await launch();
    const { page, cdp } = await openPhone(br, front.url);
    await cdp.send('Emulation.setSensorOverrideReadings', { type: 'accelerometer', reading: { xyz: { x: 0, y: 0, z: 9.81 } } });
    assert.match(await page.textContent('#status'), new RegExp(`${bundled.anchors.length} anchors`));
    const started = await page.evaluate(() => window.tofu.start());
    assert.equal(started.ok, true, JSON.stringify(started));
    assert.match(await page.textContent('#message-text'), /^No server: dead reckoning only/);
    await new Promise((r) => setTimeout(r, 3000));
    assert.deepEqual(await page.evaluate(() => window.tofu.fixLog()), [], 'no fix is asked for on the bundled site');
    // The server comes up: registration, the server's site, then a fix places the phone.
    gate.open = true;
    await page.waitForFunction(() => window.tofu.device() !== null, null, { timeout: 30000 });
    await page.waitForFunction(() => /The site loaded from the server/.test(document.getElementById('message-text').textContent), null, { timeout: 30000 });
    assert.match(await page.textContent('#message-text'), new RegExp(`\\(${serverSite.anchors.length} anchors\\)`));
    await page.waitForFunction(() => (window.tofu.state()?.fixes_applied ?? 0) >= 1, null, { timeout: 30000 });
    const log = await page.evaluate(() => window.tofu.fixLog());
    assert.equal(log[0].applied, 'fix', JSON.stringify(log[0]));
    const st = await page.evaluate(() => window.tofu.state());
    assert.ok(Number.isFinite(st.x) && Number.isFinite(st.y), JSON.stringify(st));
    await page.evaluate(() => window.tofu.stop());
  } finally {
    await br?.close();
    await front.close();
    stop();
  }
});
