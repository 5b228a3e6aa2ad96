// A phone whose clock runs 10 minutes fast. The server refuses position times more than
// 300 s ahead of its own (a guard against milliseconds), so such a phone used to lose every
// position report (a known limit). The page now learns the offset from the answers' Date
// header and sends its positions on the server's clock. The page's Date.now() is moved by an
// init script; the server is a real `tofu serve --demo`.
import test from 'node:test';
import assert from 'node:assert/strict';
import { launch, openPhone, serveDemo, clockAhead, noWorker } from '../lib.mjs';

const FAST_S = 600;

test('a phone clock 10 minutes fast still gets its positions stored, on the server\'s clock', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base, { resting: true, initScripts: [[clockAhead, FAST_S * 1000]] });
    const skew = await page.evaluate(() => Date.now() / 1000) - Date.now() / 1000;
    assert.ok(Math.abs(skew - FAST_S) < 5, `the page's clock is ${skew.toFixed(1)} s ahead`);
    const r = await page.evaluate(() => window.tofu.demo());
    assert.equal(r.ok, true, JSON.stringify(r));
    const dev = await page.evaluate(() => window.tofu.device());
    // Positions go up every 2 s: wait for some to be stored.
    let track;
    for (let i = 0; i < 40; i++) {
      await new Promise((res) => setTimeout(res, 500));
      const res = await fetch(new URL(`api/v1/devices/${dev.id}/track`, base), { headers: { authorization: `Bearer ${dev.token}` } });
      assert.equal(res.status, 200);
      track = await res.json();
      if (track.positions.length >= 5) break;
    }
    assert.ok(track.positions.length >= 5, `${track.positions.length} positions stored`);
    const now_s = Date.now() / 1000;
    for (const p of track.positions) {
      assert.ok(p.t <= now_s + 2 && p.t > now_s - 60, `position at ${(p.t - now_s).toFixed(1)} s from the server's now`);
    }
    assert.equal((await page.evaluate(() => window.tofu.queue())).dropped, 0);
    console.log(`# phone clock ${skew.toFixed(0)} s fast: ${track.positions.length} positions stored, the newest ${(track.positions.at(-1).t - now_s).toFixed(1)} s from the server's clock`);
    await page.evaluate(() => window.tofu.stop());
  } finally {
    await br?.close();
    stop();
  }
});

test('a phone clock 10 minutes fast: the queue kept across a reload goes out on the server\'s clock, not refused', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    // Without the service worker, whose requests escape Playwright's routing.
    const { page } = await openPhone(br, base, { resting: true, initScripts: [[clockAhead, FAST_S * 1000], noWorker] });
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null && window.tofu.state().x !== null, null, { timeout: 20000 });
    const dev = await page.evaluate(() => window.tofu.device());
    // Uploads fail (no network for them) while positions queue; then Stop and leave the page.
    let blocked = true;
    await page.route('**/positions', (route) => (blocked ? route.abort('internetdisconnected') : route.continue()));
    await page.evaluate(() => window.tofu.place(2, 2, 3.0));
    await new Promise((res) => setTimeout(res, 3000));
    await page.evaluate(() => window.tofu.stop());
    await new Promise((res) => setTimeout(res, 1500)); // the kept queue is written within 1 s
    // (A chunk on its way, to be refused by the route, is out of the queue meanwhile.)
    await page.waitForFunction(() => window.tofu.queue().queued > 0, null, { timeout: 10000, polling: 50 });
    const n = (await page.evaluate(() => window.tofu.queue())).queued;
    // The next page has had no answer from the server when it sends the restored queue.
    blocked = false;
    await page.reload();
    await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
    assert.ok((await page.evaluate(() => window.tofu.queue())).restored >= n);
    await page.waitForFunction(() => window.tofu.queue().queued === 0, null, { timeout: 20000, polling: 200 });
    const q = await page.evaluate(() => window.tofu.queue());
    assert.equal(q.refused, 0, JSON.stringify(q));
    const res = await fetch(new URL(`api/v1/devices/${dev.id}/track`, base), { headers: { authorization: `Bearer ${dev.token}` } });
    const track = await res.json();
    assert.ok(track.positions.length >= n, `${track.positions.length} positions stored of ${n} restored`);
    const now_s = Date.now() / 1000;
    for (const p of track.positions) {
      assert.ok(p.t <= now_s + 2 && p.t > now_s - 120, `position at ${(p.t - now_s).toFixed(1)} s from the server's now`);
    }
  } finally {
    await br?.close();
    stop();
  }
});
