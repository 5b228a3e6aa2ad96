// The phone's position uploads and registration against the real server (`tofu serve
// --demo`), where the network misbehaves: a slow upload in flight when the phone forgets
// itself, an upload the server asks to wait (429), memory limits set to what is no number,
// two registrations at once, and the queue left after Stop when the phone comes back online.
// The server's answers are its own except where a test says it delays or replaces one
// (Playwright's request routing), to put the client in the state a real network would.
import test from 'node:test';
import assert from 'node:assert/strict';
import { serveDemo, launch, openPhone, feedTrace, walkLines, noWorker, clockAhead } from '../lib.mjs';

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const isPositions = (req) => req.method() === 'POST' && req.url().endsWith('/positions');
// (`noWorker`, lib.mjs: the 429 test saw one upload of two with the service worker, and
// failed in a run of the whole file while it passed alone.)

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
    const { page } = await openPhone(br, base, { resting: true, initScripts: [noWorker] });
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
    await page.evaluate(() => window.tofu.stop());
    await until(() => sent, (s) => s.includes(first), 5000, 'the upload after Stop');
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
    const { page } = await openPhone(br, base, { resting: true, initScripts: [noWorker] });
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
    // (A chunk in flight has left the queue: "queued 0" alone also holds while the first
    // upload, the one answered 429, is on its way. It failed so on a loaded machine.)
    await until(() => page.evaluate(() => window.tofu.queue().queued), (q) => q === 0 && posts.length >= 2, 20000, 'the retry after 429');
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

// ------------------------------------------------------------------ the queue across reloads

/** In the page: the records of the queue kept in IndexedDB (web/js/queue_store.js: database
 * "tofu-queue", store "positions", each a position and its registration `reg`); [] when there
 * is none (the database is then not created). */
function keptQueue() {
  return new Promise((resolve) => {
    const rq = indexedDB.open('tofu-queue');
    rq.onupgradeneeded = () => rq.transaction.abort(); // none yet: leave none
    rq.onerror = () => resolve([]);
    rq.onsuccess = () => {
      const db = rq.result;
      if (!db.objectStoreNames.contains('positions')) { db.close(); resolve([]); return; }
      const all = db.transaction('positions').objectStore('positions').getAll();
      all.onsuccess = () => { db.close(); resolve(all.result); };
      all.onerror = () => { db.close(); resolve([]); };
    };
  });
}

/** Waits until `pred(await get())` holds (polling every 200 ms, at most `ms`); returns the last value. */
async function until(get, pred, ms, what) {
  const end = Date.now() + ms;
  for (;;) {
    const v = await get();
    if (pred(v)) return v;
    if (Date.now() > end) throw new Error(`${what}: still ${JSON.stringify(v)?.slice(0, 500)}`);
    await sleep(200);
  }
}

/** The times of the positions the server stored for device `id`. */
async function storedTimes(base, id) {
  const r = await fetch(new URL(`api/v1/devices/${id}/track`, base), { headers: { authorization: 'Bearer e2e-admin' } });
  assert.equal(r.status, 200);
  return (await r.json()).positions.map((p) => p.t);
}

/** Measuring, then offline: positions queue (a placed position makes rows); Stop; resolves
 * to the queue's count once the kept queue holds as many (the page writes it in batches). */
async function queueOffline(br, page) {
  await br.context.setOffline(true);
  await page.evaluate(() => window.tofu.place(2, 2, 3.0));
  await sleep(3000);
  await page.evaluate(() => window.tofu.stop());
  const q = await page.evaluate(() => window.tofu.queue());
  assert.ok(q.queued > 0, JSON.stringify(q));
  await until(() => page.evaluate(keptQueue), (k) => k.length === q.queued, 5000, `the kept queue (${q.queued} queued)`);
  return q.queued;
}

/** A phone page without the service worker (its requests are routed), measuring at rest
 * with a position and a registration. */
async function measuring(br, base, initScripts = []) {
  const { page } = await openPhone(br, base, { resting: true, initScripts: [noWorker, ...initScripts] });
  assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
  await page.waitForFunction(() => window.tofu.device() !== null && window.tofu.state().x !== null, null, { timeout: 20000 });
  return page;
}

/** Back online, the first upload (of the `n` positions queued) reaches the server, which
 * stores them, but its answer is lost on the way back; later uploads go through. */
async function loseFirstAnswer(br, page, n) {
  let lostAnswer = null;
  await page.route('**/positions', async (route) => {
    if (lostAnswer) return route.continue();
    lostAnswer = 'pending';
    const res = await route.fetch();
    lostAnswer = await res.json();
    return route.abort('connectionreset');
  });
  await br.context.setOffline(false);
  await until(() => lostAnswer, (a) => a && a !== 'pending', 10000, 'the first upload');
  assert.deepEqual(lostAnswer, { stored: n });
}

/** Positions queue offline (`queueOffline`), then the server loses this registration;
 * resolves to the lost registration `old`, the queue's count `n` and the kept `times`. */
async function queuedThenLost(br, base, page) {
  const old = await page.evaluate(() => JSON.parse(localStorage.getItem('tofu.device')));
  const n = await queueOffline(br, page);
  const times = (await page.evaluate(keptQueue)).map((r) => r.t);
  await serverLoses(base, old);
  return { old, n, times };
}

/** The server loses registration `dev` ({id, token}), as one back with a new database. */
async function serverLoses(base, dev) {
  const del = await fetch(new URL(`api/v1/devices/${dev.id}`, base), { method: 'DELETE', headers: { authorization: `Bearer ${dev.token}` } });
  assert.equal(del.status, 204);
}

async function reloaded(page) {
  await page.reload();
  await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
}

test('positions queued offline survive a reload offline: restored, said, and each sent once back online', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base, { resting: true });
    // Controlled by the service worker, so that the page reloads offline (as indoors).
    await page.evaluate(() => navigator.serviceWorker.ready);
    await reloaded(page);
    await page.waitForFunction(() => navigator.serviceWorker.controller !== null, null, { timeout: 15000 });
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null && window.tofu.state().x !== null, null, { timeout: 20000 });
    const dev = await page.evaluate(() => window.tofu.device().id);
    const n = await queueOffline(br, page);
    const kept = await page.evaluate(keptQueue);
    assert.ok(kept.every((r) => r.reg === dev), JSON.stringify(kept.slice(0, 2)));
    const times = kept.map((r) => r.t);
    // Reloaded offline: the queue comes back, and the page says so.
    await reloaded(page);
    const q = await page.evaluate(() => window.tofu.queue());
    assert.equal(q.restored, n, JSON.stringify(q));
    assert.equal(q.queued, n, JSON.stringify(q));
    assert.equal(q.persistent, true, JSON.stringify(q));
    assert.match(await page.textContent('#r-req'), new RegExp(`${n} positions restored from the last session`));
    // Back online, still stopped: they go out, and leave the kept queue.
    // (A page loaded offline may read navigator.onLine true, and then sees no 'online'
    // event: the stopped page retries its queue by itself, 2 s doubling to 60 s.)
    await br.context.setOffline(false);
    await page.waitForFunction(() => window.tofu.queue().queued === 0, null, { timeout: 20000, polling: 200 });
    await until(() => page.evaluate(keptQueue), (k) => k.length === 0, 5000, 'the kept queue after the upload');
    const stored = await storedTimes(base, dev);
    for (const t of times) assert.equal(stored.filter((s) => s === t).length, 1, `position at t ${t} stored once`);
  } finally {
    await br?.close();
    stop();
  }
});

test('an upload whose answer was lost before a reload is sent again by the next page and stored once', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const page = await measuring(br, base);
    const dev = await page.evaluate(() => window.tofu.device().id);
    const n = await queueOffline(br, page);
    const times = (await page.evaluate(keptQueue)).map((r) => r.t);
    // Back online: the upload reaches the server, but its answer is lost.
    const posts = [];
    page.on('request', (r) => { if (isPositions(r)) posts.push({ dev: r.url().split('/').at(-2), t: JSON.parse(r.postData()).positions.map((p) => p.t) }); });
    await loseFirstAnswer(br, page, n);
    await sleep(300);
    const q = await page.evaluate(() => window.tofu.queue());
    assert.equal(q.queued, n, `no answer: still queued, ${JSON.stringify(q)}`);
    // The page goes before it sends them again: the next one sends them.
    await reloaded(page);
    assert.equal((await page.evaluate(() => window.tofu.queue())).restored, n);
    await page.waitForFunction(() => window.tofu.queue().queued === 0, null, { timeout: 10000, polling: 200 });
    await until(() => page.evaluate(keptQueue), (k) => k.length === 0, 5000, 'the kept queue after the upload');
    assert.equal(posts.length, 2, JSON.stringify(posts.map((p) => p.t.length)));
    for (const p of posts) assert.deepEqual([p.dev, p.t], [dev, times], 'the same positions twice, under the same device');
    const stored = await storedTimes(base, dev);
    for (const t of times) assert.equal(stored.filter((s) => s === t).length, 1, `position at t ${t} stored once`);
  } finally {
    await br?.close();
    stop();
  }
});

test('Forget deletes the kept queue: after a reload nothing of the forgotten phone is restored or sent, nor what another registration left', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base, { resting: true });
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null && window.tofu.state().x !== null, null, { timeout: 20000 });
    const first = await page.evaluate(() => window.tofu.device().id);
    const n = await queueOffline(br, page);
    const times = (await page.evaluate(keptQueue)).map((r) => r.t);
    assert.equal(times.length, n);
    // Online, but every upload is lost on the way: Forget reaches the server with them queued.
    await page.route('**/positions', (route) => route.abort('connectionreset'));
    await br.context.setOffline(false);
    await page.click('details.settings summary');
    await page.click('#s-forget');
    await page.waitForFunction(() => /the server forgot this phone/.test(document.getElementById('status').textContent), null, { timeout: 15000 });
    assert.equal((await page.evaluate(() => window.tofu.queue())).queued, 0);
    assert.deepEqual(await page.evaluate(keptQueue), [], 'Forget emptied the kept queue');
    await page.unroute('**/positions');
    // What a page killed mid-way could leave: a position of a registration this page no
    // longer holds.
    const leftover_t = await page.evaluate(() => new Promise((resolve, reject) => {
      const t = Date.now() / 1000 - 5;
      const rq = indexedDB.open('tofu-queue');
      rq.onsuccess = () => {
        const tx = rq.result.transaction('positions', 'readwrite');
        tx.objectStore('positions').put({ t, x: 1, y: 1, cov: [[1, 0], [0, 1]], source: 'pdr', steps: 0, reg: 'dev-gone' });
        tx.oncomplete = () => { rq.result.close(); resolve(t); };
        tx.onerror = () => reject(tx.error);
      };
      rq.onerror = () => reject(rq.error);
    }));
    const sent = [];
    page.on('request', (r) => { if (isPositions(r)) sent.push({ dev: r.url().split('/').at(-2), t: JSON.parse(r.postData()).positions.map((p) => p.t) }); });
    await reloaded(page);
    await sleep(1500);
    const q = await page.evaluate(() => window.tofu.queue());
    assert.equal(q.restored, 0, JSON.stringify(q));
    assert.equal(q.queued, 0, JSON.stringify(q));
    assert.deepEqual(await page.evaluate(keptQueue), [], 'the other registration\'s position was discarded');
    assert.doesNotMatch(await page.textContent('#r-req'), /restored/);
    // A new registration sends only its own positions.
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null && window.tofu.state().x !== null, null, { timeout: 20000 });
    const second = await page.evaluate(() => window.tofu.device().id);
    assert.notEqual(second, first);
    await sleep(2500);
    await page.evaluate(() => window.tofu.stop());
    await page.waitForFunction(() => window.tofu.queue().queued === 0, null, { timeout: 10000, polling: 200 });
    assert.ok(sent.length > 0 && sent.every((s) => s.dev === second), JSON.stringify(sent.map((s) => s.dev)));
    const old = new Set([...times, leftover_t]);
    assert.ok(sent.every((s) => s.t.every((t) => !old.has(t))), 'no position of before the Forget was sent');
    assert.ok((await storedTimes(base, second)).every((t) => !old.has(t)));
    assert.equal((await storedPositions(base, first)).status, 404, 'the first device stays forgotten');
  } finally {
    await br?.close();
    stop();
  }
});

test('IndexedDB failing: the page goes on with its memory queue and says once that it is not kept across reloads', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const refuse = () => {
      window.__errors = [];
      addEventListener('error', (e) => window.__errors.push(String(e.message)));
      addEventListener('unhandledrejection', (e) => window.__errors.push(String(e.reason?.message ?? e.reason)));
      IDBFactory.prototype.open = function open() { throw new DOMException('refused by the test', 'SecurityError'); };
    };
    const { page } = await openPhone(br, base, { resting: true, initScripts: [refuse] });
    const note = /not kept across reloads/g;
    await page.waitForFunction(() => window.tofu.queue().persistent === false, null, { timeout: 10000 });
    assert.equal(await page.locator('#message').isVisible(), true);
    assert.match(await page.textContent('#message-text'), /SecurityError: refused by the test/);
    assert.equal((await page.textContent('#message-text')).match(note).length, 1);
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null && window.tofu.state().x !== null, null, { timeout: 20000 });
    assert.equal((await page.textContent('#message-text')).match(note)?.length, 1, 'said once, still shown after Start');
    // The memory queue works as before: kept offline, sent back online.
    await br.context.setOffline(true);
    await page.evaluate(() => window.tofu.place(2, 2, 3.0));
    await sleep(2500);
    const q = await page.evaluate(() => window.tofu.queue());
    assert.ok(q.queued > 0 && q.restored === 0 && q.persistent === false, JSON.stringify(q));
    await br.context.setOffline(false);
    await page.waitForFunction(() => window.tofu.queue().queued === 0, null, { timeout: 10000, polling: 200 });
    await page.evaluate(() => window.tofu.stop());
    const dev = await page.evaluate(() => window.tofu.device().id);
    assert.ok((await storedTimes(base, dev)).length >= q.queued);
    assert.deepEqual(await page.evaluate(() => window.__errors), []);
    assert.equal((await page.textContent('#message-text')).match(note)?.length ?? 0, 1, 'said once');
  } finally {
    await br?.close();
    stop();
  }
});

test('a server that lost the phone: the kept queue follows the new registration, and a reload restores it', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const page = await measuring(br, base);
    // The server loses the phone (as a server back with a new database): its uploads get 401.
    const { old, n, times } = await queuedThenLost(br, base, page);
    // Under the next registration the server fails every upload (503), so the queue stays.
    await page.route('**/positions', (route) => (route.request().url().includes(old.id) ? route.continue()
      : route.fulfill({ status: 503, contentType: 'application/json', body: '{"error":"down for a moment"}' })));
    await br.context.setOffline(false);
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction((id) => window.tofu.device() !== null && window.tofu.device().id !== id, old.id, { timeout: 20000 });
    const dev = await page.evaluate(() => window.tofu.device().id);
    await sleep(3000);
    await page.evaluate(() => window.tofu.stop());
    // Offline, no upload starts, and the one in flight (answered 503) comes back to the queue.
    await br.context.setOffline(true);
    await sleep(1000);
    const q = await page.evaluate(() => window.tofu.queue());
    assert.ok(q.queued >= n, JSON.stringify(q));
    const kept = await until(() => page.evaluate(keptQueue), (k) => k.length === q.queued && k.every((r) => r.reg === dev), 5000,
      `the kept queue (${q.queued} queued) all under the new registration ${dev}`);
    for (const t of times) assert.ok(kept.some((r) => r.t === t), `position at t ${t} kept`);
    // Reloaded: every one of them comes back (those of before the loss were deleted unsent).
    await page.unroute('**/positions');
    await page.route('**/positions', (route) => route.fulfill({ status: 503, contentType: 'application/json', body: '{"error":"down"}' }));
    await br.context.setOffline(false); // (this page has no service worker to load offline)
    await reloaded(page);
    const r = await page.evaluate(() => window.tofu.queue());
    assert.equal(r.restored, q.queued, JSON.stringify(r));
  } finally {
    await br?.close();
    stop();
  }
});

test('a server that lost the phone while it is stopped: the kept queue survives a reload unregistered, and goes out under a new registration', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const page = await measuring(br, base);
    // The server loses the phone (as a server back with a new database): its uploads get 401.
    const { old, n, times } = await queuedThenLost(br, base, page);
    // Back online, stopped: the upload meets 401, and no new registration gets through (503).
    let registrations = 0;
    await page.route('**/api/v1/devices', (route) => { registrations += 1; return route.fulfill({ status: 503, contentType: 'application/json', body: '{"error":"busy"}' }); });
    await br.context.setOffline(false);
    await page.waitForFunction(() => window.tofu.device() === null, null, { timeout: 20000, polling: 100 });
    await until(() => page.evaluate(keptQueue), (k) => k.length === n && k.every((r) => r.reg === ''), 5000, 'the kept queue under no registration');
    // Reloaded before any registration: the queue comes back (it was deleted as another's).
    await reloaded(page);
    assert.equal((await page.evaluate(() => window.tofu.queue())).restored, n);
    // Registrations get through again: the stopped page registers and sends the queue.
    await page.unroute('**/api/v1/devices');
    await page.waitForFunction(() => window.tofu.queue().queued === 0 && window.tofu.device() !== null, null, { timeout: 30000, polling: 200 });
    assert.ok(registrations >= 1);
    const dev = await page.evaluate(() => window.tofu.device().id);
    assert.notEqual(dev, old.id);
    const stored = await storedTimes(base, dev);
    for (const t of times) assert.equal(stored.filter((s) => s === t).length, 1, `position at t ${t} stored once under the new device`);
  } finally {
    await br?.close();
    stop();
  }
});

test('a Forget that fails keeps the whole queue across a reload, also a chunk that was due to go out', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const page = await measuring(br, base);
    // The server is unreachable, slowly: an upload fails after 4 s, the forget after 3 s, so
    // that the stopped page's next upload (2 s after the first failed) is on its way while
    // the forget fails. Before the fix that chunk was missing from what the failed forget
    // wrote back, and a reload lost it.
    await page.route('**/positions', async (route) => { await sleep(4000); await route.abort('internetdisconnected').catch(() => {}); });
    await page.route('**/api/v1/devices/*', async (route) => {
      if (route.request().method() !== 'DELETE') return route.continue();
      await sleep(3000); await route.abort('internetdisconnected').catch(() => {});
    });
    await page.evaluate(() => window.tofu.place(2, 2, 3.0));
    await sleep(3000);
    await page.click('details.settings summary');
    await page.click('#s-forget');
    await page.waitForFunction(() => /forget failed/.test(document.getElementById('status').textContent), null, { timeout: 30000 });
    await br.context.setOffline(true); // no more uploads start; the one on its way comes back
    await sleep(5500);
    const q = await page.evaluate(() => window.tofu.queue());
    assert.ok(q.queued > 0, JSON.stringify(q));
    const kept = await until(() => page.evaluate(keptQueue), (k) => k.length >= q.queued, 5000, `the kept queue (${q.queued} queued)`);
    assert.equal(kept.length, q.queued);
    await br.context.setOffline(false); // (this page has no service worker to load offline)
    await reloaded(page);
    assert.equal((await page.evaluate(() => window.tofu.queue())).restored, q.queued);
  } finally {
    await br?.close();
    stop();
  }
});

test('the service worker leaves /healthz to the network: no old Date header for the clock', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base, { resting: true });
    await page.evaluate(() => navigator.serviceWorker.ready);
    await reloaded(page);
    await page.waitForFunction(() => navigator.serviceWorker.controller !== null, null, { timeout: 15000 });
    const r = await page.evaluate(async () => {
      const res = await fetch('healthz', { cache: 'no-store' });
      await new Promise((ok) => setTimeout(ok, 300));
      const hit = await caches.match('healthz', { ignoreSearch: true });
      return { status: res.status, cached: !!hit };
    });
    assert.deepEqual(r, { status: 200, cached: false });
  } finally {
    await br?.close();
    stop();
  }
});

test('a phone clock 10 minutes fast: an upload whose answer was lost before a reload is stored once, at the same time', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const page = await measuring(br, base, [[clockAhead, 600000]]);
    const dev = await page.evaluate(() => window.tofu.device());
    const n = await queueOffline(br, page);
    // Back online: the upload reaches the server, its answer is lost, the page goes.
    await loseFirstAnswer(br, page, n);
    await reloaded(page);
    assert.equal((await page.evaluate(() => window.tofu.queue())).restored, n);
    await page.waitForFunction(() => window.tofu.queue().queued === 0, null, { timeout: 15000, polling: 200 });
    // Each position once: the re-send went out at the time the first send gave it (the
    // offset learnt from each answer moved by up to a second, and so did the times).
    const r = await fetch(new URL(`api/v1/devices/${dev.id}/track`, base), { headers: { authorization: `Bearer ${dev.token}` } });
    const positions = (await r.json()).positions;
    const same = new Map();
    for (const p of positions) {
      const k = JSON.stringify([p.x, p.y, p.cov, p.source]);
      same.set(k, (same.get(k) ?? 0) + 1);
    }
    const twice = [...same].filter(([, c]) => c > 1);
    assert.deepEqual(twice, [], `positions stored more than once of ${positions.length}`);
  } finally {
    await br?.close();
    stop();
  }
});
