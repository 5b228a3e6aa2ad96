// A slow server is not a missing one. A review saw a server that answered the registration in
// 6 s reported as "not reachable" (the page gave every request 5 s). The registration, a
// phone's first request, now has 15 s, and a request that runs out of time says so. Here the
// page's registration is held back in the browser (Playwright's request routing) by 6 s and
// then by longer than the timeout, against a real `tofu serve --demo`.
import test from 'node:test';
import assert from 'node:assert/strict';
import { launch, openPhone, serveDemo } from '../lib.mjs';

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

test('a registration answered late starts the demo; one past the timeout says the server is slow', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base, { resting: true });
    let delay_ms = 6000;
    let held = 0;
    await page.route('**/api/v1/devices', async (route) => {
      if (route.request().method() !== 'POST') return route.continue();
      held++;
      await sleep(delay_ms);
      // The page may have given up meanwhile: its request is then gone.
      try { await route.continue(); } catch { /* aborted by the page */ }
    });

    const t0 = Date.now();
    const slow = await page.evaluate(() => window.tofu.demo());
    assert.equal(slow.ok, true, JSON.stringify(slow));
    assert.ok(Date.now() - t0 >= 6000, 'the registration was held back');
    assert.equal(held, 1);
    assert.ok((await page.evaluate(() => window.tofu.device()))?.id, 'registered');
    await page.evaluate(() => window.tofu.stop());

    // Longer than the registration's 15 s: the page tells a slow server from a missing one.
    delay_ms = 20000;
    await page.evaluate(() => localStorage.removeItem('tofu.device'));
    await page.reload();
    await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
    const t1 = Date.now();
    const late = await page.evaluate(() => window.tofu.demo());
    const waited_s = (Date.now() - t1) / 1000;
    assert.equal(late.ok, false, JSON.stringify(late));
    assert.equal(late.reason, 'slow-server', JSON.stringify(late));
    assert.match(late.message, /gave no answer within 15 s to the demo's registration: it runs, but is slow/);
    assert.doesNotMatch(late.message, /not reachable/);
    assert.ok(waited_s >= 14.5 && waited_s < 19, `gave up after ${waited_s} s`);
    assert.equal(await page.locator('#status').textContent(), 'server too slow');
    assert.equal(await page.locator('#message-text').textContent(), late.message);
    console.log(`# slow server: 6 s answer started the demo; ${waited_s.toFixed(1)} s: ${late.message}`);
  } finally {
    await br?.close();
    stop();
  }
});
