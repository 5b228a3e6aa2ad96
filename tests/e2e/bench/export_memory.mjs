// The trace export of a full session log (800,000 lines, the default cap) in Node: peak
// heap and time of writing it part by part, as the page's Export does (web/js/log.js
// `sortedParts`). Run: node --expose-gc tests/e2e/bench/export_memory.mjs
// Late range lines (one in 1000, 0.5 s back) make the sort real.
import path from 'node:path';
import { pathToFileURL, fileURLToPath } from 'node:url';

const web = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../../../web');
const { SessionLog } = await import(pathToFileURL(path.join(web, 'js/log.js')).href);
const N = 800000;
const log = new SessionLog(N);
let seed = 1;
const rnd = () => { seed = (seed * 16807) % 2147483647; return seed / 2147483647; };
let t = 0;
for (let i = 0; i < N; i++) {
  t += 0.01 + rnd() * 1e-4;
  const k = i % 4;
  if (k === 3) log.push({ t, type: 'orientation', quat: [rnd(), rnd(), rnd(), rnd()] });
  else log.push({ t, type: ['accel', 'gyro', 'mag'][k], x: rnd() * 9, y: rnd(), z: 9.81 + rnd() });
  if (i % 1000 === 0) log.push({ t: t - 0.5, type: 'range', anchor: 'AP1', distance_m: 3, std_m: 0.3 });
}
const mem = () => { const m = process.memoryUsage(); return m.heapUsed + m.arrayBuffers; };

/** Peak heap above nothing (MB) and time (s) of `parts()`, which yields the export's parts. */
function measure(parts) {
  global.gc?.();
  const base = mem();
  let peak = base, bytes = 0, n = 0;
  const t0 = performance.now();
  for (const part of parts()) { bytes += part.length; if (n++ % 10 === 0) peak = Math.max(peak, mem()); }
  peak = Math.max(peak, mem());
  return { base, peak, bytes, n, s: (performance.now() - t0) / 1000 };
}

// Before December 2026: every line's text and a [t, i, text] triple, sorted, then sliced.
function* wholeSort() {
  const all = Array.from(log.entries());
  const key = (x) => (Number.isFinite(x) ? x : Infinity);
  const lines = all.map((e, i) => [key(e[0]), i, e[1]]).sort((a, b) => a[0] - b[0] || a[1] - b[1]).map((x) => x[2]);
  for (let i = 0; i < lines.length; i += 10000) yield `${lines.slice(i, i + 10000).join('\n')}\n`;
}

const now = measure(() => log.sortedParts(10000));
const before = measure(wholeSort);
const mb = (v) => (v / 1e6).toFixed(0);
console.log(`${log.length} lines (log ${mb(now.base)} MB), export text ${mb(now.bytes)} MB in ${now.n} parts`);
console.log(`part by part:   peak heap ${mb(now.peak)} MB, ${now.s.toFixed(1)} s`);
console.log(`whole sort:     peak heap ${mb(before.peak)} MB, ${before.s.toFixed(1)} s (the export before)`);
console.log(`ratio:          ${(before.peak / now.peak).toFixed(2)}× the memory, ${(before.s / now.s).toFixed(2)}× the time`);
