// The session log (web/js/log.js) in Node, without a browser: its export must be byte for
// byte the JSON lines it was given, in order, whatever the values; its bound must drop the
// oldest lines and count them; and its compact rows must take far less memory than strings
// (the reason it exists: 300,000 strings lasted ~16 min of the demo walk).
import test from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import v8 from 'node:v8';
import vm from 'node:vm';
import { pathToFileURL } from 'node:url';
import { WEB } from '../lib.mjs';

const { SessionLog } = await import(pathToFileURL(path.join(WEB, 'js/log.js')).href);

/** A seeded generator (mulberry32), so that a failure can be replayed. */
function rng(seed) {
  return () => {
    seed = (seed + 0x6D2B79F5) | 0;
    let t = Math.imul(seed ^ (seed >>> 15), 1 | seed);
    t = (t + Math.imul(t ^ (t >>> 7), 61 | t)) ^ t;
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

/** A value of any kind a sensor or a bug could give. */
function value(r) {
  const k = r();
  if (k < 0.05) return -0;
  if (k < 0.08) return NaN;
  if (k < 0.1) return Infinity;
  if (k < 0.15) return (r() - 0.5) * 10 ** Math.floor(r() * 600 - 300);
  return (r() - 0.5) * 40;
}

/** A trace line as the page logs them, sometimes of another shape. */
function line(r, t) {
  const k = r();
  if (k < 0.6) return { t, type: ['accel', 'gyro', 'mag'][Math.floor(r() * 3)], x: value(r), y: value(r), z: value(r) };
  if (k < 0.7) return { t, type: 'orientation', quat: [value(r), value(r), value(r), value(r)] };
  if (k < 0.75) return { type: 'accel', t, x: 1, y: 2, z: 3 }; // keys in another order
  if (k < 0.8) return { t, type: 'gyro', x: 1, y: 2, z: 3, extra: true };
  if (k < 0.85) return { t, type: 'range', anchor: `AP${Math.floor(r() * 9)}`, distance_m: value(r), std_m: 0.3 };
  if (k < 0.9) return { t, type: 'gps', lat: 47.37 + r(), lon: 8.54, accuracy_m: 5, speed_mps: undefined };
  if (k < 0.95) return { t: value(r), type: 'accel', x: 0, y: 0, z: 9.81 };
  return { t, type: 'truth', x: value(r), y: value(r) };
}

test('the log gives back exactly the JSON lines it was given, in order', () => {
  const r = rng(7);
  const log = new SessionLog(1e9);
  const want = [];
  for (let i = 0; i < 20000; i++) {
    const obj = line(r, i * 0.01 + (r() - 0.5) * 1e-3);
    log.push(obj);
    want.push(JSON.stringify(obj));
  }
  assert.equal(log.length, want.length);
  const got = log.lines();
  for (let i = 0; i < want.length; i++) assert.equal(got[i], want[i], `line ${i}`);
  assert.equal(log.dropped, 0);
});

test('past its bound the log drops the oldest tenth and counts what it dropped', () => {
  const r = rng(11);
  for (const max of [1, 7, 100, 5000]) {
    const log = new SessionLog(max);
    const want = [];
    for (let i = 0; i < 12345; i++) {
      const obj = line(r, i * 0.01);
      log.push(obj);
      want.push(JSON.stringify(obj));
      assert.ok(log.length <= max, `max ${max}: ${log.length} held`);
    }
    assert.equal(log.dropped + log.length, want.length, `max ${max}`);
    assert.deepEqual(log.lines(), want.slice(log.dropped), `max ${max}: the newest lines are kept`);
    assert.ok(log.length >= max - Math.floor(max / 10) - 1, `max ${max}: ${log.length} held`);
  }
});

test('the export is sorted by time, stably, with lines without a finite time last', () => {
  const log = new SessionLog(100);
  const lines = [
    { t: 1, type: 'accel', x: 1, y: 0, z: 0 },
    { t: 2, type: 'accel', x: 2, y: 0, z: 0 },
    { t: 1.5, type: 'range', anchor: 'AP1', distance_m: 3, std_m: 0.3 }, // late, at its measurement time
    { t: 2, type: 'gyro', x: 0, y: 0, z: 0 },
    { t: NaN, type: 'accel', x: 0, y: 0, z: 0 },
    { t: 0.5, type: 'truth', x: 0, y: 0 },
  ];
  for (const l of lines) log.push(l);
  const order = [5, 0, 2, 1, 3, 4];
  assert.deepEqual(log.sortedLines(), order.map((i) => JSON.stringify(lines[i])));
});

test('the export part by part is the sorted lines, each ending in a newline', () => {
  const log = new SessionLog(50000);
  const r = rng(5);
  let t = 0;
  for (let i = 0; i < 30000; i++) {
    t += 0.01;
    log.push({ t, type: 'accel', x: r(), y: r(), z: 9.8 });
    if (i % 97 === 0) log.push({ t: t - 0.3, type: 'range', anchor: 'AP2', distance_m: r() * 10, std_m: 0.4 });
    if (i % 1000 === 0) log.push({ t: NaN, type: 'gyro', x: 0, y: 0, z: 0 });
  }
  const want = log.sortedLines();
  for (const per of [1, 7, 10000, 100000]) {
    const parts = Array.from(log.sortedParts(per));
    assert.equal(parts.length, Math.ceil(want.length / per), `${per} lines a part`);
    assert.ok(parts.every((p) => p.endsWith('\n')));
    assert.equal(parts.join(''), `${want.join('\n')}\n`, `${per} lines a part`);
  }
  // Sorted by time, the late ranges in place, the lines without a time last.
  const ts = want.map((l) => JSON.parse(l).t);
  const firstNull = ts.indexOf(null);
  assert.ok(firstNull > 0 && ts.slice(firstNull).every((x) => x === null));
  assert.ok(ts.slice(0, firstNull).every((x, i, a) => i === 0 || a[i - 1] <= x));
});

test('a motion sample costs a fraction of its string', () => {
  v8.setFlagsFromString('--expose-gc');
  const gc = vm.runInNewContext('gc');
  const used = () => { gc(); gc(); const m = process.memoryUsage(); return m.heapUsed + m.arrayBuffers; };
  const n = 300000;
  const r = rng(3);
  const sample = (i) => ({ t: 12.345 + i * 0.01 + r() * 1e-6, type: 'accel', x: r() - 0.5, y: r() - 0.5, z: 9.81 + r() * 0.1 });
  let base = used();
  const strings = [];
  for (let i = 0; i < n; i++) strings.push(JSON.stringify(sample(i)));
  const bStrings = used() - base;
  const keep = strings.length;
  strings.length = 0;
  base = used();
  const log = new SessionLog(1e9);
  for (let i = 0; i < n; i++) log.push(sample(i));
  const bLog = used() - base;
  const ratio = bLog / bStrings;
  console.log(`# ${n} accel samples: ${(bStrings / n).toFixed(0)} B each as strings, ${(bLog / n).toFixed(0)} B in the log (${ratio.toFixed(2)}×)`);
  assert.equal(log.length, keep);
  assert.ok(ratio < 0.6, `the log takes ${ratio.toFixed(2)}× the strings' memory`);
});
