// The phone's position uploads and registration against the real server (`tofu serve
// --demo`), where the network misbehaves: a slow upload in flight when the phone forgets
// itself, an upload the server asks to wait (429), memory limits set to what is no number,
// two registrations at once, and the queue left after Stop when the phone comes back online.
// The server's answers are its own except where a test says it delays or replaces one
// (Playwright's request routing), to put the client in the state a real network would.
import test from 'node:test';
import assert from 'node:assert/strict';
import { serveDemo, launch, openPhone, feedTrace, walkLines } from '../lib.mjs';

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const isPositions = (req) => req.method() === 'POST' && req.url().endsWith('/positions');

/** Counts the positions the server stored for device `id` (its admin track). */
async function storedPositions(base, id) {
  const r = await fetch(new URL(`api/v1/devices/${id}/track`, base), { headers: { authorization: 'Bearer e2e-admin' } });
  if (r.status !== 200) return { status: r.status, n: 0 };
  const body = await r.json();
  const rows = Array.isArray(body) ? body : body.positions ?? body.track ?? [];
  return { status: 200, n: rows.length };
}

test('Forget with an upload in flight: none of the forgotten phone\'s positions come back under the next registration', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base, { resting: true });
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null, null, { timeout: 20000 });
    const first = await page.evaluate(() => window.tofu.device().id);
    // Positions queue while the phone believes itself offline.
    await page.evaluate(() => Object.defineProperty(navigator, 'onLine', { get: () => false, configurable: true }));
    await sleep(2500);
    assert.ok((await page.evaluate(() => window.tofu.queue())).queued > 0, 'positions queued');
    await page.evaluate(() => delete navigator.onLine);
    // Every upload of the first device takes 1.5 s, and is answered only after the DELETE.
    await page.route('**/positions', async (route) => {
      if (!route.request().url().includes(first)) return route.continue();
      await sleep(1500);
      try { await route.continue(); } catch { /* the page went */ }
    });
    const sent = [];
    page.on('request', (r) => { if (isPositions(r)) sent.push(r.url().split('/').at(-2)); });
    // Stop starts an upload (the route holds it); Forget comes while it is in flight.
    await page.click('details.settings summary');
    await page.click('#s-forget');
    await page.waitForFunction(() => /the server forgot this phone/.test(document.getElementById('status').textContent), null, { timeout: 15000 });
    assert.ok(sent.includes(first), `an upload was in flight: ${JSON.stringify(sent)}`);
    assert.equal((await page.evaluate(() => window.tofu.queue())).queued, 0);
    await sleep(2000); // the held upload's answer (404: forgotten) has come back by now
    assert.equal((await page.evaluate(() => window.tofu.queue())).queued, 0, 'nothing re-queued after the late answer');
    // A new registration: it sends only its own positions.
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null, null, { timeout: 20000 });
    const second = await page.evaluate(() => window.tofu.device().id);
    assert.notEqual(second, first);
    await sleep(2500);
    await page.evaluate(() => window.tofu.stop());
    await sleep(500);
    assert.equal((await storedPositions(base, second)).status, 200);
    assert.equal((await storedPositions(base, first)).status, 404, 'the first device stays forgotten');
  } finally {
    await br?.close();
    stop();
  }
});

test('an upload the server asks to wait (429) is kept and sent after Retry-After; a refused one is counted and said', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base, { resting: true });
    const posts = [];
    let answered429 = 0;
    // The first upload is answered as the server's rate limiter answers (429, Retry-After 2).
    await page.route('**/positions', async (route) => {
      if (answered429 === 0) {
        answered429 += 1;
        return route.fulfill({ status: 429, headers: { 'retry-after': '2', 'content-type': 'application/json' }, body: '{"error":"too many requests: at most 20 a second"}' });
      }
      return route.continue();
    });
    page.on('request', (r) => { if (isPositions(r)) posts.push({ at: Date.now(), n: JSON.parse(r.postData()).positions.length }); });
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null, null, { timeout: 20000 });
    await page.waitForFunction(() => window.tofu.state().x !== null, null, { timeout: 20000 });
    await page.waitForFunction(() => window.tofu.queue().queued === 0, null, { timeout: 20000, polling: 200 });
    assert.ok(answered429 === 1 && posts.length >= 2, JSON.stringify(posts));
    // The chunk came back: the retry carried at least the refused chunk's positions, no sooner than 2 s after.
    assert.ok(posts[1].n >= posts[0].n, JSON.stringify(posts));
    assert.ok(posts[1].at - posts[0].at >= 1900, JSON.stringify(posts));
    const q = await page.evaluate(() => window.tofu.queue());
    assert.equal(q.refused, 0, JSON.stringify(q));
    const dev = await page.evaluate(() => window.tofu.device().id);
    assert.ok((await storedPositions(base, dev)).n >= posts[0].n, 'the refused chunk reached the server later');
    // A batch the server refuses for what it holds (400): dropped, but counted and shown.
    await page.unroute('**/positions');
    await page.route('**/positions', (route) => route.fulfill({ status: 400, headers: { 'content-type': 'application/json' }, body: '{"error":"positions[0].t: not finite"}' }));
    await page.evaluate(() => window.tofu.place(1, 1, 3.0)); // rows to send
    await page.waitForFunction(() => window.tofu.queue().refused > 0, null, { timeout: 10000, polling: 200 });
    assert.match((await page.evaluate(() => window.tofu.queue())).error, /HTTP 400: positions\[0\]\.t: not finite/);
    assert.match(await page.textContent('#r-req'), /refused by the server/);
    await page.evaluate(() => window.tofu.stop());
  } finally {
    await br?.close();
    stop();
  }
});

test('limits that are no number fall back to their defaults: no storm of empty uploads, the log keeps its lines', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page, cdp } = await openPhone(br, base, { resting: true });
    const sizes = [];
    page.on('request', (r) => { if (isPositions(r)) sizes.push(JSON.parse(r.postData()).positions.length); });
    await page.evaluate(() => Object.assign(window.tofu.limits, { chunk: 0, log_lines: 'abc', queue: NaN, fix_log: -1 }));
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null && window.tofu.state().x !== null, null, { timeout: 20000 });
    await feedTrace(cdp, walkLines(), { maxS: 6 });
    await page.evaluate(() => window.tofu.stop());
    await sleep(500);
    // A chunk of 0 had sent empty POSTs in a loop (168 a second on a fast network).
    assert.ok(sizes.length >= 1 && sizes.length < 10 && sizes.every((n) => n > 0), JSON.stringify(sizes));
    // 'abc' had lifted the log's bound, and 0 or -1 kept one line: the default keeps them
    // all (one loaded CI run logged 293 lines in 6 s of the walk).
    const lines = await page.evaluate(() => window.tofu.traceText().split('\n').length);
    assert.ok(lines > 100, `${lines} lines`);
    assert.equal(await page.evaluate(() => window.tofu.logDropped()), 0);
  } finally {
    await br?.close();
    stop();
  }
});

test('two registrations at once share one request; the queue left after Stop is sent once back online', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base, { resting: true });
    let registrations = 0;
    page.on('request', (r) => { if (r.method() === 'POST' && r.url().endsWith('/api/v1/devices')) registrations += 1; });
    // A slow registration (1 s), asked for twice, as the policy loop and a Start did.
    await page.route('**/api/v1/devices', async (route) => { await sleep(1000); return route.continue(); });
    const ids = await page.evaluate(async () => {
      const { Api } = await import('./js/net.js');
      const api = new Api();
      localStorage.removeItem('tofu.device');
      const [a, b] = await Promise.all([api.register(), api.register()]);
      localStorage.removeItem('tofu.device');
      return [a.id, b.id];
    });
    assert.equal(ids[0], ids[1]);
    assert.equal(registrations, 1);
    await page.unroute('**/api/v1/devices');
    // Measuring, then offline: positions queue; Stop while offline leaves them queued.
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null && window.tofu.state().x !== null, null, { timeout: 20000 });
    await br.context.setOffline(true);
    await page.evaluate(() => window.tofu.place(2, 2, 3.0));
    await sleep(2500);
    await page.evaluate(() => window.tofu.stop());
    const q = await page.evaluate(() => window.tofu.queue());
    assert.ok(q.queued > 0, JSON.stringify(q));
    // Back online, still stopped: the queue goes out (it waited for the next Start before).
    await br.context.setOffline(false);
    await page.waitForFunction(() => window.tofu.queue().queued === 0, null, { timeout: 10000, polling: 200 });
  } finally {
    await br?.close();
    stop();
  }
});
