// A server that refuses a registration: the page says what the server said, not "no server",
// and registers later by itself. `tofu serve --demo --registration-burst 1
// --registration-rate 6` lets 127.0.0.1 register one device, then one every 10 s; a second
// phone (the same page with its saved device forgotten) gets HTTP 429. In the demo the start
// fails with the server's reason; with sensors the page measures on (dead reckoning), its Fix
// readout carries the reason, and it registers once the limit allows. A device the admin
// forgets (DELETE /api/v1/devices/{id}) registers anew at its next fix request.
import test from 'node:test';
import assert from 'node:assert/strict';
import { launch, openPhone, serveDemo } from '../lib.mjs';

test('a refused registration shows the server\'s reason', async () => {
  const { base, stop } = await serveDemo(['--registration-burst', '1', '--registration-rate', '6']);
  let br;
  try {
    br = await launch();
    const { page } = await openPhone(br, base, { resting: true });

    // The first phone registers and its demo walk starts.
    const first = await page.evaluate(() => window.tofu.demo());
    assert.equal(first.ok, true, JSON.stringify(first));
    const dev = await page.evaluate(() => window.tofu.device());
    assert.ok(dev?.id && dev?.token, JSON.stringify(dev));
    await page.evaluate(() => window.tofu.stop());

    // A second phone: no saved device, so it registers again and is refused.
    await page.evaluate(() => localStorage.removeItem('tofu.device'));
    await page.reload();
    await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
    const second = await page.evaluate(() => window.tofu.demo());
    assert.equal(second.ok, false, JSON.stringify(second));
    assert.match(second.message, /^The demo could not register this phone: registration refused \(HTTP 429: too many device registrations from 127\.0\.0\.1/);
    assert.match(second.message, /--registration-burst/, 'the reason names the flag to change');
    const shown = await page.locator('#message-text').textContent();
    assert.equal(shown, second.message, 'the page shows the reason');
    assert.equal(await page.evaluate(() => window.tofu.device()), null, 'no device is kept from a refusal');

    // With sensors, measuring goes on without a server fix, and the Fix readout says why.
    const live = await page.evaluate(() => window.tofu.start());
    assert.equal(live.ok, true, JSON.stringify(live));
    await page.waitForFunction(() => /HTTP 429/.test(document.getElementById('r-fix').textContent), null, { timeout: 10000 });
    const fix = await page.locator('#r-fix').textContent();
    assert.match(fix, /^no fix \(registration refused \(HTTP 429: too many device registrations/);
    console.log(`# refused: ${second.message}`);
    // The policy loop registers again (backing off) and gets a device once the limit refills.
    await page.waitForFunction(() => window.tofu.device() !== null, null, { timeout: 40000 });
    const later = await page.evaluate(() => window.tofu.device());
    assert.notEqual(later.id, dev.id);
    await page.waitForFunction(() => !/HTTP 429/.test(document.getElementById('r-fix').textContent), null, { timeout: 10000 });
    assert.equal(await page.locator('#message').isHidden(), true, 'the "No server" note is gone');
    // The admin forgets it: its next fix request (a wide uncertainty asks at once) gets 401,
    // and the page registers a new device.
    const del = await fetch(new URL(`api/v1/devices/${later.id}`, base), { method: 'DELETE', headers: { authorization: 'Bearer e2e-admin' } });
    assert.equal(del.status, 204);
    await page.evaluate(() => window.tofu.place(3, -10, 5.0));
    await page.waitForFunction((old) => { const d = window.tofu.device(); return d !== null && d.id !== old; }, later.id, { timeout: 40000 });
    const renewed = await page.evaluate(() => window.tofu.device());
    const st = await fetch(new URL(`api/v1/devices/${renewed.id}/track`, base), { headers: { authorization: `Bearer ${renewed.token}` } });
    assert.equal(st.status, 200, 'the new device is known to the server');
    await page.evaluate(() => window.tofu.stop());
  } finally {
    await br?.close();
    stop();
  }
});
