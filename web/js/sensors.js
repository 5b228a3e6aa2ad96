// Phone sensors → samples {kind, t_ms, v}: the Generic Sensor API first (Accelerometer,
// Gyroscope, Magnetometer, AbsoluteOrientationSensor), DeviceMotion/DeviceOrientation as the
// fallback. Times are the sensors' own timestamps (ms, performance.now() time base).

const DEG = Math.PI / 180;

/** Quaternion [x, y, z, w] of the W3C device-orientation Euler angles (deg): R = Rz(α)·Rx(β)·Ry(γ),
 *  device → East-North-Up (W3C DeviceOrientation spec, "worked example"). */
export function eulerToQuat(alpha, beta, gamma) {
  const [a, b, g] = [alpha * DEG / 2, beta * DEG / 2, gamma * DEG / 2];
  const [ca, sa, cb, sb, cg, sg] = [Math.cos(a), Math.sin(a), Math.cos(b), Math.sin(b), Math.cos(g), Math.sin(g)];
  // qz(α)·qx(β)·qy(γ), Hamilton product.
  return [ca * sb * cg - sa * cb * sg, ca * cb * sg + sa * sb * cg, sa * cb * cg + ca * sb * sg, ca * cb * cg - sa * sb * sg];
}

/** The error name of a sensor failure, as a user message. */
function why(name, err) {
  const e = err && (err.error || err);
  if (e && e.name === 'NotAllowedError') return `${name}: permission denied`;
  if (e && e.name === 'NotReadableError') return `${name}: not readable on this device`;
  if (e && e.name === 'SecurityError') return `${name}: blocked (needs HTTPS and a top-level page)`;
  return `${name}: ${e && e.message ? e.message : 'unavailable'}`;
}

async function permissionState(name) {
  try { return (await navigator.permissions.query({ name })).state; } catch { return 'unknown'; }
}

/** Waits until `probe()` is true or `ms` pass. */
function until(probe, ms) {
  return new Promise((resolve) => {
    const t0 = performance.now();
    const tick = () => (probe() || performance.now() - t0 > ms ? resolve(probe()) : setTimeout(tick, 50));
    tick();
  });
}

/** Starts the sensors at `hz`. Resolves to {stop(), api, notes} once accelerometer samples flow,
 *  or rejects with an Error whose `.reason` is 'denied' or 'missing' and a user message. */
export async function startSensors({ hz, onSample, onError }) {
  const notes = [];
  // iOS: DeviceMotionEvent.requestPermission() and DeviceOrientationEvent.requestPermission()
  // only prompt inside the user's gesture, so both are called before the first await
  // (synchronously in the Start click), then awaited together.
  const asks = [['motion', globalThis.DeviceMotionEvent], ['orientation', globalThis.DeviceOrientationEvent]]
    .filter(([, C]) => C && typeof C.requestPermission === 'function')
    .map(([name, C]) => C.requestPermission().then((answer) => [name, answer], () => [name, 'error']));
  if (asks.length) {
    const answers = Object.fromEntries(await Promise.all(asks));
    if (answers.motion && answers.motion !== 'granted') {
      throw fail('denied', answers.motion === 'denied'
        ? 'Motion sensors: permission denied. Allow motion and orientation for this site in the browser\'s site settings (on iPhone/iPad, Safari asks again once you close it, reopen this page and tap Start); or use the demo walk.'
        : 'Motion sensors: permission was not granted (tap Start to be asked), or use the demo walk.');
    }
    if (answers.orientation && answers.orientation !== 'granted') notes.push('Orientation: permission denied');
  }
  if ((await permissionState('accelerometer')) === 'denied') throw fail('denied', 'Motion sensors: permission denied. Allow motion sensors for this site, or use the demo walk.');

  const generic = await startGeneric(hz, onSample, notes, onError);
  if (generic) return generic;
  const dm = await startDeviceMotion(onSample, notes);
  if (dm) return dm;
  const denied = notes.some((n) => n.includes('denied'));
  throw fail(denied ? 'denied' : 'missing', (denied ? 'Motion sensors: permission denied. ' : 'No motion sensors found on this device. ') + notes.join('; ') + '.');
}

function fail(reason, message) { const e = new Error(message); e.reason = reason; return e; }

/** `onError(kind, text)`: a sensor that fails once running (revoked, not readable); the
 * failures at start are in `notes`. */
async function startGeneric(hz, onSample, notes, onError) {
  if (!('Accelerometer' in window)) { notes.push('Generic Sensor API: not supported'); return null; }
  const classes = [['accel', 'Accelerometer'], ['gyro', 'Gyroscope'], ['mag', 'Magnetometer'], ['orientation', 'AbsoluteOrientationSensor']];
  const running = [];
  const got = {};
  for (const [kind, cls] of classes) {
    const C = window[cls];
    if (!C) { notes.push(`${cls}: not supported`); continue; }
    try {
      const s = kind === 'orientation' ? new C({ frequency: hz, referenceFrame: 'device' }) : new C({ frequency: hz, referenceFrame: 'device' });
      s.onreading = () => {
        got[kind] = true;
        const v = kind === 'orientation' ? s.quaternion : [s.x, s.y, s.z];
        if (v && v.every(Number.isFinite)) onSample(kind, s.timestamp, v);
      };
      s.onerror = (ev) => {
        const text = why(cls, ev);
        if (running.started) { onError?.(kind, text); return; }
        got[kind] = false; notes.push(text);
      };
      s.start();
      running.push(s);
    } catch (e) { notes.push(why(cls, e)); }
  }
  await until(() => got.accel !== undefined, 2000);
  if (got.accel !== true) { running.forEach((s) => s.stop()); return null; }
  // The other sensors answer (a reading or an error) within a moment of the accelerometer.
  await until(() => ['gyro', 'mag', 'orientation'].every((k) => got[k] !== undefined || !window[classes.find((c) => c[0] === k)[1]]), 1000);
  const compass = () => got.mag === true || got.orientation === true;
  running.started = true;
  // The platform's orientation is the heading the tracker takes (a tilt-compensated compass
  // fused with the gyroscope): without a raw magnetometer nothing is missing. Chrome for
  // Android lists no Magnetometer class unless a flag is set, and every Start said "Some
  // sensors are missing: Magnetometer".
  if (got.orientation === true) {
    for (let i = notes.length - 1; i >= 0; i--) if (notes[i].startsWith('Magnetometer:')) notes.splice(i, 1);
  }
  return {
    api: 'Generic Sensor API', notes,
    /** 'absolute' (a compass), 'relative' (gyroscope only) or 'none' (accelerometer only). */
    heading: compass() ? 'absolute' : got.gyro === true ? 'relative' : 'none',
    readout: () => `Generic Sensor API${compass() ? '' : ', no compass'}`,
    stop: () => running.forEach((s) => s.stop()),
  };
}

/** Compass heading sources of the DeviceMotion fallback, in the order they are preferred. */
const HEADING_SOURCES = {
  compass: 'webkitCompassHeading',
  absolute: 'deviceorientationabsolute',
};

async function startDeviceMotion(onSample, notes) {
  if (typeof DeviceMotionEvent === 'undefined') { notes.push('DeviceMotion: not supported'); return null; }
  let seen = false, gyro = false, heading = null; // heading: which of HEADING_SOURCES gave the last orientation
  const motion = (e) => {
    const a = e.accelerationIncludingGravity, r = e.rotationRate;
    if (a && [a.x, a.y, a.z].every(Number.isFinite)) { seen = true; onSample('accel', e.timeStamp, [a.x, a.y, a.z]); }
    // rotationRate is °/s with alpha about the device's x axis, beta about y, gamma about z:
    // what Chrome, Firefox and Safari deliver, and what the spec was changed to say
    // (w3c/deviceorientation issue #44, PR #43) — not the z-x-y order of the orientation
    // angles. Chromium's own events (driven by the CDP gyroscope override) confirm it.
    if (r && [r.alpha, r.beta, r.gamma].every(Number.isFinite)) { gyro = true; onSample('gyro', e.timeStamp, [r.alpha * DEG, r.beta * DEG, r.gamma * DEG]); }
  };
  // iOS Safari fires no deviceorientationabsolute: its deviceorientation alpha turns from
  // an arbitrary start, and the compass is webkitCompassHeading, degrees clockwise from
  // magnetic north of the top of the device (portrait, whatever the screen orientation;
  // CLHeading.magneticHeading), with webkitCompassAccuracy ± degrees (negative: invalid).
  // beta and gamma are relative to gravity as everywhere. The W3C alpha is the
  // counter-clockwise rotation about Up, and for R = Rz(α)·Rx(β)·Ry(γ) the device's +y
  // points at bearing −α whatever β and γ (|β| < 90°): alpha = 360° − compass heading makes
  // the quaternion the tracker takes on the other paths, with the compass as its heading
  // (psi_magnetic; the tracker applies declination and the site rotation).
  const compass = (e) => {
    const h = e.webkitCompassHeading, acc = e.webkitCompassAccuracy;
    if (!Number.isFinite(h) || (Number.isFinite(acc) && acc < 0) || ![e.beta, e.gamma].every(Number.isFinite)) return;
    heading = 'compass';
    onSample('orientation', e.timeStamp, eulerToQuat(360 - h, e.beta, e.gamma));
  };
  const absolute = 'ondeviceorientationabsolute' in window;
  const orient = (e) => {
    if (heading === 'compass') return; // one heading source: the compass won
    if ([e.alpha, e.beta, e.gamma].every(Number.isFinite)) {
      heading = 'absolute';
      onSample('orientation', e.timeStamp, eulerToQuat(e.alpha, e.beta, e.gamma));
    }
  };
  window.addEventListener('devicemotion', motion);
  window.addEventListener('deviceorientation', compass);
  if (absolute) window.addEventListener('deviceorientationabsolute', orient);
  const stop = () => {
    window.removeEventListener('devicemotion', motion);
    window.removeEventListener('deviceorientation', compass);
    if (absolute) window.removeEventListener('deviceorientationabsolute', orient);
  };
  await until(() => seen, 2000);
  if (!seen) { stop(); notes.push('DeviceMotion: no events'); return null; }
  // Orientation events start with the motion events; give them a moment before telling.
  await until(() => heading !== null, 1000);
  if (heading === null) {
    notes.push(`Compass: no heading (no webkitCompassHeading${absolute ? ', no deviceorientationabsolute events' : ' and no deviceorientationabsolute'})`);
  }
  const api = 'DeviceMotion/DeviceOrientation';
  return {
    api, notes, stop,
    heading: heading ? 'absolute' : gyro ? 'relative' : 'none',
    /** The Sensors readout: the path, and where the heading comes from (or that none does). */
    readout: () => `${api}, ${heading ? `heading from ${HEADING_SOURCES[heading]}` : 'no compass heading'}`,
  };
}
