// Against `tofu serve --demo`: the test reads the page's own device's demo walk stream and
// feeds its sensor lines through the CDP sensor overrides, so the server's fixes range the
// same walk. Asserts steps within 5 % of truth, mean error ≤ 1.5× `tofu replay --mode
// ondemand` on the recorded walk, and fix requests only above the threshold.
// The feed keeps one schedule for the whole stream (feedTrace's `clock`): before, each chunk
// was paced from when its feeding began, so under load the phone fell ever further behind the
// walker the server ranges, and its fixes landed on a stale track (1.33 m in one loaded run).
// The phone's state is scored against the truth at the state's own time (its tracker time
// mapped to the wall clock, and through the readings' send times to the trace's clock).
// Measured on this walk (replay 0.76 m): phone 0.87–0.90 m idle (three runs), 0.75–0.90 m
// with both cores busy (nine runs); before the shared schedule 0.83–0.97 m idle and
// 0.85–1.33 m loaded. Why 1.5× still: the served fixes range at other times than the
// replay's cycles, so one walk scatters about it (server/tests/demo_accuracy.rs checks the
// pooled mean of six walks at 1.15×); the limit is there to fail a phone whose fixes do not
// apply (several metres).
import test from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { launch, openPhone, tofu, tmpdir, parseCsv, feedTrace, serveDemo } from '../lib.mjs';

const WALK_S = Number(process.env.TOFU_E2E_WALK_S || 60);
test('demo walk through CDP: steps, accuracy vs tofu replay, on-demand policy', async () => {
  const { base, stop } = await serveDemo();
  let br;
  try {
    br = await launch();
    const { page, cdp } = await openPhone(br, base, { resting: true });
    const started = await page.evaluate(() => window.tofu.start());
    assert.equal(started.ok, true, JSON.stringify(started));
    await page.waitForFunction(() => window.tofu.device() !== null, null, { timeout: 10000 });
    const dev = await page.evaluate(() => window.tofu.device());
    // The device's own demo walk, read by the test and fed to the page's sensors.
    const res = await fetch(new URL(`api/v1/demo/walk?device=${dev.id}&token=${dev.token}`, base), { headers: { authorization: `Bearer ${dev.token}` } });
    assert.equal(res.status, 200);
    const lines = [];
    const reader = res.body.pipeThrough(new TextDecoderStream()).getReader();
    let buf = '', done = false, tLast = 0;
    const collect = (async () => {
      while (!done) {
        const r = await reader.read();
        if (r.done) break;
        buf += r.value;
        const parts = buf.split('\n'); buf = parts.pop();
        for (let l of parts) { l = l.trim(); if (l.startsWith('data:')) l = l.slice(5).trim(); if (l.startsWith('{')) { lines.push(l); tLast = JSON.parse(l).t; } }
        if (tLast > WALK_S) break;
      }
      done = true; reader.cancel().catch(() => {});
    })();
    // Feed lines as they arrive (the stream is itself real time).
    const truth = [], sent = [], scored = [], clock = {}; let truthSteps = 0, i = 0;
    while (!done || i < lines.length) {
      if (i >= lines.length) { await new Promise((r) => setTimeout(r, 20)); continue; }
      const chunk = lines.slice(i); i = lines.length;
      for (const l of chunk) { const e = JSON.parse(l); if (e.type === 'truth') { if (Number.isFinite(e.steps)) truthSteps = e.steps; if (Number.isFinite(e.x)) truth.push(e); } }
      await feedTrace(cdp, chunk.filter((l) => !l.includes('"truth"')), { sent, clock });
      const st = await page.evaluate(() => { const s = window.tofu.state(); return { ...s, epoch_ms: s.t === null ? null : window.tofu.epochMs(s.t) }; });
      if (st.x !== null && st.epoch_ms !== null) scored.push(st);
    }
    await collect;
    const st = await page.evaluate(() => window.tofu.state());
    const fixLog = await page.evaluate(() => window.tofu.fixLog());
    await page.evaluate(() => window.tofu.stop());
    // Steps within 5 % of the walk's truth.
    console.log(`# demo walk ${WALK_S} s: ${st.steps} steps vs truth ${truthSteps}, ${st.fixes_applied}/${st.fixes_requested} fixes`);
    assert.ok(truthSteps > 20 && Math.abs(st.steps - truthSteps) <= 0.05 * truthSteps + 1, `steps ${st.steps} vs ${truthSteps}`);
    // Requests only when the displayed uncertainty exceeded the threshold (the first
    // request, before any position, has none).
    for (const f of fixLog.slice(1)) assert.ok(f.semi_major_m === null || f.semi_major_m > f.threshold_m * 0.999 || f.semi_major_m === undefined, JSON.stringify(f));
    // Each answered fix is applied at the time it was measured, not when it arrived: the
    // server's measured_s_before_response (within the 0.8 s cycle) before the answer; a
    // position fix not before the request left.
    const answered = fixLog.filter((f) => f.kind === 'fix' || f.kind === 'ranges');
    assert.ok(answered.length >= 3, JSON.stringify(fixLog));
    // The first answer places the phone with the fix; later ones are fused range by range,
    // as `tofu replay` does.
    assert.equal(answered[0].applied, 'fix', JSON.stringify(answered[0]));
    assert.ok(answered.slice(1).every((f) => f.applied === 'ranges'), JSON.stringify(answered));
    for (const f of answered) {
      assert.ok(Number.isFinite(f.before_s) && f.before_s > 0 && f.before_s <= 0.85, JSON.stringify(f));
      const want = f.applied === 'fix' ? Math.max(f.sent_t, f.received_t - f.before_s) : f.received_t - f.before_s;
      assert.ok(Math.abs(f.measured_t - want) < 1e-9 && f.measured_t < f.received_t, JSON.stringify(f));
    }
    // Mean error vs `tofu replay --mode ondemand` on the recorded walk.
    const dir = tmpdir();
    fs.writeFileSync(path.join(dir, 'walk.jsonl'), lines.join('\n') + '\n');
    fs.writeFileSync(path.join(dir, 'site.json'), await (await fetch(new URL('api/v1/site', base))).text());
    tofu(['replay', '--site', path.join(dir, 'site.json'), '--trace', path.join(dir, 'walk.jsonl'), '--mode', 'ondemand', '--out', path.join(dir, 'track.csv')]);
    const ev = JSON.parse(tofu(['evaluate', '--trace', path.join(dir, 'walk.jsonl'), '--track', path.join(dir, 'track.csv'), '--json']));
    const errs = scored.map((st) => {
      const tr = truthAt(truth, traceTimeOf(sent, st.epoch_ms));
      return tr && Math.hypot(st.x - tr.x, st.y - tr.y);
    }).filter(Number.isFinite);
    assert.ok(errs.length > 0.8 * scored.length && errs.length > 20, `${errs.length} of ${scored.length} states scored`);
    const mean = errs.reduce((a, b) => a + b, 0) / errs.length;
    console.log(`# mean error: phone ${mean.toFixed(2)} m vs tofu replay --mode ondemand ${ev.mean_m.toFixed(2)} m`);
    assert.ok(mean <= 1.5 * ev.mean_m, `phone ${mean} m vs replay ${ev.mean_m} m`);
    // And through window.tofu.replay: steps within 3 %.
    const rows = await page.evaluate(([t, s]) => window.tofu.replay(t, s, { mode: 'ondemand' }), [lines.join('\n'), fs.readFileSync(path.join(dir, 'site.json'), 'utf8')]);
    const rs = rows[rows.length - 1].steps;
    assert.ok(Math.abs(rs - truthSteps) <= 0.03 * truthSteps + 1, `replay steps ${rs} vs ${truthSteps}`);
    assert.ok(parseCsv(fs.readFileSync(path.join(dir, 'track.csv'), 'utf8')).length === rows.length);
  } finally {
    await br?.close();
    stop();
  }
});

/** The trace time of the wall-clock instant `epochMs`: the last reading sent at or before it,
 * plus the wall time since (`sent`: `[Date.now(), trace t]` pairs in send order). */
function traceTimeOf(sent, epochMs) {
  let lo = 0, hi = sent.length;
  while (lo < hi) { const mid = (lo + hi) >> 1; if (sent[mid][0] <= epochMs) lo = mid + 1; else hi = mid; }
  if (lo === 0) return NaN;
  const [wall, t] = sent[lo - 1];
  return t + (epochMs - wall) / 1000;
}

/** Truth position at trace time `t` (linear between the truth lines; null outside them). */
function truthAt(truth, t) {
  if (!Number.isFinite(t) || !truth.length || t < truth[0].t || t > truth[truth.length - 1].t) return null;
  let k = truth.findIndex((e) => e.t >= t);
  if (k <= 0) return truth[0];
  const a = truth[k - 1], b = truth[k], f = (t - a.t) / (b.t - a.t || 1);
  return { x: a.x + f * (b.x - a.x), y: a.y + f * (b.y - a.y) };
}
