// window.tofu.replay in headless Chromium returns the same track as the native
// `tofu replay` (same core code, wasm vs x86_64), to 1e-9; and the batch API's speed.
import test from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { staticServer, launch, tofu, parseCsv, tmpdir, REPO } from '../lib.mjs';

let srv, br, page;
test.before(async () => {
  srv = await staticServer();
  br = await launch();
  page = await br.context.newPage();
  await page.goto(srv.url);
  await page.waitForFunction(() => document.body.dataset.ready === 'true', null, { timeout: 30000 });
});
test.after(async () => { await br?.close(); await srv?.close(); });

function compare(native, web, label) {
  assert.equal(web.length, native.length, `${label}: row count`);
  assert.ok(native.length > 3, `${label}: some rows`);
  let worst = 0;
  native.forEach((n, i) => {
    const w = web[i];
    assert.equal(w.source, n.source, `${label} row ${i} source`);
    assert.equal(w.steps, n.steps, `${label} row ${i} steps`);
    for (const k of ['t', 'x', 'y', 'cov_xx', 'cov_xy', 'cov_yy']) worst = Math.max(worst, Math.abs(w[k] - n[k]));
  });
  assert.ok(worst <= 1e-9, `${label}: max |wasm − native| = ${worst}`);
  return worst;
}

for (const [mode, seed] of [['pdr', 4], ['ondemand', 5], ['fused', 6]]) {
  test(`replay ${mode} equals native tofu replay (simulated seed ${seed})`, async () => {
    const dir = tmpdir();
    const site = path.join(dir, 'site.json'), trace = path.join(dir, 'trace.jsonl'), out = path.join(dir, 'track.csv');
    tofu(['simulate', '--seed', String(seed), '--duration-s', '40', '--site-out', site, '--out', trace]);
    tofu(['replay', '--site', site, '--trace', trace, '--mode', mode, '--out', out]);
    const native = parseCsv(fs.readFileSync(out, 'utf8'));
    const web = await page.evaluate(([t, s, m]) => window.tofu.replay(t, s, { mode: m }),
      [fs.readFileSync(trace, 'utf8'), fs.readFileSync(site, 'utf8'), mode]);
    const worst = compare(native, web, mode);
    console.log(`# replay ${mode}: ${native.length} rows, max diff ${worst}`);
    fs.rmSync(dir, { recursive: true, force: true });
  });
}

test('replay equals native on the fixed fixture (random-floor-ftm RTT ranges, 25 Hz)', async () => {
  const dir = tmpdir();
  const fx = path.join(REPO, 'tests/e2e/fixtures');
  const out = path.join(dir, 'track.csv');
  tofu(['replay', '--site', path.join(fx, 'site.json'), '--trace', path.join(fx, 'walk.jsonl'), '--mode', 'ondemand', '--threshold-m', '1.0', '--out', out]);
  const native = parseCsv(fs.readFileSync(out, 'utf8'));
  const web = await page.evaluate(([t, s]) => window.tofu.replay(t, JSON.parse(s), { mode: 'ondemand', threshold_m: 1.0 }),
    [fs.readFileSync(path.join(fx, 'walk.jsonl'), 'utf8'), fs.readFileSync(path.join(fx, 'site.json'), 'utf8')]);
  compare(native, web, 'fixture');
  fs.rmSync(dir, { recursive: true, force: true });
});

test('wasm Tracker: one hour of 100 Hz accel+gyro+mag in ≤ 1 s (batch API); ratio to native', async () => {
  const dir = tmpdir();
  const site = path.join(dir, 'site.json'), trace = path.join(dir, 'trace.jsonl');
  // 10 min of simulated walking, replayed 6× end to end = 1 h of samples.
  tofu(['simulate', '--seed', '9', '--duration-s', '600', '--site-out', site, '--out', trace]);
  const text = fs.readFileSync(trace, 'utf8');
  const r = await page.evaluate(([text, siteText]) => {
    const Tracker = window.tofu.Tracker();
    const rows = { accel: [], gyro: [], mag: [] };
    for (const line of text.split('\n')) {
      if (!line) continue;
      const e = JSON.parse(line);
      if (rows[e.type]) rows[e.type].push(e.t, e.x, e.y, e.z);
    }
    const dur = rows.accel[rows.accel.length - 4];
    // Interleave the kinds in time order in 1 s batches, as the page would flush them.
    const hours = Math.ceil(3600 / dur);
    const tr = new Tracker(siteText, { mode: 'pdr' });
    tr.init(0, 0, 0, 0.3);
    const kinds = Object.keys(rows).map((k) => [k, Float64Array.from(rows[k])]);
    let samples = 0, steps = 0;
    const t0 = performance.now();
    for (let rep = 0; rep < hours; rep++) {
      const off = rep * (dur + 0.01);
      for (const [k, a] of kinds) {
        if (off) for (let i = 0; i < a.length; i += 4) a[i] += dur + 0.01;
      }
      // One batch per kind per 1-s chunk.
      const idx = kinds.map(() => 0);
      for (let t = off + 1; t <= off + dur + 1; t += 1) {
        kinds.forEach(([k, a], j) => {
          let i = idx[j];
          while (i < a.length && a[i] < t) i += 4;
          if (i > idx[j]) { steps += tr.push_batch(k, a.subarray(idx[j], i)); samples += (i - idx[j]) / 4; }
          idx[j] = i;
        });
      }
    }
    const ms = performance.now() - t0;
    return { ms, samples, steps, simulated_s: hours * dur };
  }, [text, fs.readFileSync(site, 'utf8')]);
  // Native: the same samples through the same core, `tofu replay --mode pdr`, timed.
  const t0 = process.hrtime.bigint();
  const reps = 6;
  for (let i = 0; i < reps; i++) tofu(['replay', '--site', site, '--trace', trace, '--mode', 'pdr', '--out', path.join(dir, 'o.csv')]);
  const nativeMs = Number(process.hrtime.bigint() - t0) / 1e6;
  // Like for like: the whole replay driver including JSON parsing, wasm vs native.
  const wasmReplayMs = await page.evaluate(async ([t, s]) => { const t0 = performance.now(); await window.tofu.replay(t, s, { mode: 'pdr' }); return performance.now() - t0; },
    [text, fs.readFileSync(site, 'utf8')]);
  console.log(`# replay --mode pdr of the 10-min trace incl. parsing: wasm ${wasmReplayMs.toFixed(0)} ms vs native ${(nativeMs / reps).toFixed(0)} ms per run (incl. process start) = ${(wasmReplayMs / (nativeMs / reps)).toFixed(2)}`);
  console.log(`# wasm: ${r.samples} samples (${(r.simulated_s / 3600).toFixed(2)} h of 100 Hz accel+gyro+mag) in ${r.ms.toFixed(0)} ms, ${r.steps} steps`);
  console.log(`# native tofu replay --mode pdr ×${reps} (same samples, incl. JSON parsing and process start): ${nativeMs.toFixed(0)} ms; wasm/native = ${(r.ms / nativeMs).toFixed(2)}`);
  assert.ok(r.simulated_s >= 3600);
  assert.ok(r.steps > 1000, `steps ${r.steps}`);
  assert.ok(r.ms <= 1000 * (process.env.TOFU_E2E_SLOW ? 3 : 1), `one hour took ${r.ms.toFixed(0)} ms in wasm`);
  fs.rmSync(dir, { recursive: true, force: true });
});
