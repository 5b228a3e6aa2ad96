// The admin map's cost with many devices: `tofu serve --demo`, `tofu-load` making N devices
// ask for fixes (each published on the admin stream), and web/admin.html open in headless
// Chromium; prints the page's main-thread time per second of wall time (CDP Performance
// metrics: TaskDuration, ScriptDuration, LayoutDuration), measured over --seconds.
//
//   node scripts/bench-admin.mjs [--devices 200] [--seconds 10]
//
// Needs the release binaries (cargo build --release -p tofu) and tests/e2e's npm packages
// (cd tests/e2e && npm ci). Chromium is /usr/bin/chromium (or $CHROMIUM).
import { spawn } from 'node:child_process';
import path from 'node:path';
import { launch, serveDemo, REPO } from '../tests/e2e/lib.mjs';

const arg = (name, dflt) => {
  const i = process.argv.indexOf(`--${name}`);
  const v = i > 0 ? Number(process.argv[i + 1]) : dflt;
  if (!(Number.isFinite(v) && v > 0)) throw new Error(`--${name} must be a positive number`);
  return v;
};
const devices = arg('devices', 200);
const seconds = arg('seconds', 10);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

const { base, stop } = await serveDemo();
let load, br;
try {
  const addr = new URL(base).host;
  load = spawn(path.join(REPO, 'target/release/tofu-load'),
    ['--addr', addr, '--admin-token', 'e2e-admin', '--devices', String(devices), '--duration-s', String(seconds + 15)],
    { stdio: ['ignore', 'ignore', 'inherit'] });
  br = await launch();
  const page = await br.context.newPage();
  await page.goto(new URL('admin.html?token=e2e-admin', base).href);
  // Wait until the stream has shown (nearly) every device.
  const t0 = Date.now();
  let rows = 0;
  while (Date.now() - t0 < 15000) {
    rows = await page.evaluate(() => document.querySelectorAll('#devices tr').length);
    if (rows >= devices) break;
    await sleep(250);
  }
  const cdp = await br.context.newCDPSession(page);
  await cdp.send('Performance.enable');
  const metrics = async () => Object.fromEntries((await cdp.send('Performance.getMetrics')).metrics.map((m) => [m.name, m.value]));
  const a = await metrics();
  await sleep(seconds * 1000);
  const b = await metrics();
  const wall = b.Timestamp - a.Timestamp;
  const per_s = (k) => (1000 * (b[k] - a[k])) / wall;
  const shown = await page.evaluate(() => document.querySelectorAll('#devices tr').length);
  console.log(`admin map, ${shown} devices shown (of ${devices} loading), over ${wall.toFixed(1)} s: ` +
    `main thread busy ${per_s('TaskDuration').toFixed(1)} ms/s, script ${per_s('ScriptDuration').toFixed(1)} ms/s, ` +
    `layout ${per_s('LayoutDuration').toFixed(1)} ms/s, JS heap ${(b.JSHeapUsedSize / 1e6).toFixed(1)} MB`);
} finally {
  load?.kill('SIGTERM');
  await br?.close();
  stop();
}
