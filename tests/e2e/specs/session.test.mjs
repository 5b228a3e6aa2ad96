// Sessions against `tofu serve --demo`: Stop tapped 30 ms after the demo starts leaves no
// demo walk running; positions queued offline stay bounded (the oldest dropped and
// counted) and go up in chunks within the server's batch limit once online again.
import test from 'node:test';
import assert from 'node:assert/strict';
import { launch, openPhone, serveDemo, feedTrace, walkLines } from '../lib.mjs';

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

test('demo: Stop 30 ms after Start leaves nothing running', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base);
    const errs = []; page.on('pageerror', (e) => errs.push(e.message));
    for (const delay of [30, 300]) {
      const started = page.evaluate(() => window.tofu.demo());
      await sleep(delay);
      await page.evaluate(() => window.tofu.stop());
      await started;
      await sleep(2500);
      assert.equal(await page.textContent('#status'), 'stopped', `stop after ${delay} ms`);
      assert.equal(await page.textContent('#start'), 'Start');
      const n0 = await page.evaluate(() => window.tofu.traceText().length);
      await sleep(1500);
      assert.equal(await page.evaluate(() => window.tofu.traceText().length), n0, `no demo walk fed after Stop (${delay} ms)`);
    }
    // And a normal demo start still works.
    const r = await page.evaluate(() => window.tofu.demo());
    assert.equal(r.ok, true, JSON.stringify(r));
    await page.waitForFunction(() => window.tofu.state().steps > 0, null, { timeout: 20000 });
    await page.evaluate(() => window.tofu.stop());
    assert.deepEqual(errs, []);
  } finally {
    await br?.close();
    stop();
  }
});

test('demo: a server lost mid-walk is said, not called the end of the walk', async () => {
  const { base, stop, kill } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base);
    const r = await page.evaluate(() => window.tofu.demo());
    assert.equal(r.ok, true, JSON.stringify(r));
    await page.waitForFunction(() => window.tofu.state().steps > 0, null, { timeout: 20000 });
    kill(); // the walk stream is cut mid-answer
    await page.waitForFunction(() => /interrupted/.test(document.getElementById('status').textContent), null, { timeout: 15000 });
    assert.equal(await page.textContent('#status'), 'demo walk interrupted: lost the server');
    assert.match(await page.textContent('#message-text'), /connection to the server was lost/);
    assert.equal(await page.isVisible('#message-demo'), true, 'the demo can be started again');
    await page.evaluate(() => window.tofu.stop());
  } finally {
    await br?.close();
    stop();
  }
});

test('offline positions: a bounded queue, uploaded in chunks within the limit', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page, cdp } = await openPhone(br, base, { resting: true });
    const posts = [];
    page.on('request', (r) => { if (r.method() === 'POST' && r.url().endsWith('/positions')) posts.push(JSON.parse(r.postData()).positions.length); });
    await page.evaluate(() => { Object.assign(window.tofu.limits, { queue: 10, chunk: 4 }); });
    assert.equal((await page.evaluate(() => window.tofu.start())).ok, true);
    await page.waitForFunction(() => window.tofu.device() !== null && window.tofu.state().x !== null, null, { timeout: 20000 });
    await br.context.setOffline(true);
    assert.equal(await page.evaluate(() => navigator.onLine), false);
    // Walking: the tracker makes rows (positions) as samples come.
    await feedTrace(cdp, walkLines(), { maxS: 15 });
    await page.waitForFunction(() => window.tofu.queue().dropped > 0, null, { timeout: 5000, polling: 200 });
    const q = await page.evaluate(() => window.tofu.queue());
    assert.ok(q.queued <= 10, JSON.stringify(q));
    assert.match(await page.textContent('#r-req'), /oldest dropped while offline/);
    const before = posts.length;
    await br.context.setOffline(false);
    await page.waitForFunction(() => window.tofu.queue().queued === 0, null, { timeout: 20000 });
    const sent = posts.slice(before);
    assert.ok(sent.length >= 2 && sent.every((n) => n <= 4), JSON.stringify(sent));
    await page.evaluate(() => window.tofu.stop());
  } finally {
    await br?.close();
    stop();
  }
});
