//! The trace file format (JSON Lines), a stable interface (`DESIGN.md`, "Trace file").
//!
//! One event per line, ordered by `t` (seconds from the start of the trace, non-decreasing).
//! Unknown fields and unknown `type`s are ignored; a malformed line is an error naming its
//! line number and field. Parsing works on `&str`, so the browser's `window.tofu.replay`
//! reads traces with the very same code as the CLI.

use serde::{Deserialize, Serialize};

use crate::error::TraceError;

/// Raw two-way ToF echo, or a converted range, or a sensor sample: one line of a trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Seconds from the start of the trace.
    pub t: f64,
    /// What was measured.
    pub kind: EventKind,
}

/// The payload of an [`Event`]. Vectors are in the device frame (W3C / Android: x right,
/// y up the screen, z out of the screen).
#[derive(Debug, Clone, PartialEq)]
pub enum EventKind {
    /// Accelerometer including gravity, m/s².
    Accel([f64; 3]),
    /// Gyroscope, rad/s.
    Gyro([f64; 3]),
    /// Magnetometer, µT.
    Mag([f64; 3]),
    /// Absolute attitude quaternion `[x, y, z, w]` rotating device coordinates into
    /// East-North-Up (W3C AbsoluteOrientationSensor).
    Orientation([f64; 4]),
    /// A step reported by the platform's own step detector.
    Step,
    /// A GNSS fix.
    Gps(Gps),
    /// One raw two-way ToF echo, in chipset clock cycles.
    Tof(TofEcho),
    /// A converted range (Android RTT / 802.11mc FTM).
    Range(RangeMeasurement),
    /// Ground-truth position in the site frame, metres.
    TruthPosition {
        /// East-like site coordinate, m.
        x: f64,
        /// North-like site coordinate, m.
        y: f64,
    },
    /// Ground-truth cumulative step count.
    TruthSteps(u64),
}

/// A GNSS fix as the browser's Geolocation API reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gps {
    /// Latitude, degrees.
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
    /// Horizontal accuracy (1-sigma radius), m; infinite when the trace gave none.
    pub accuracy_m: f64,
    /// Ground speed, m/s, when the receiver reports it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_mps: Option<f64>,
}

/// One raw two-way ToF echo (thesis §1.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TofEcho {
    /// Anchor id as in the site file.
    pub anchor: String,
    /// PHY rate of the exchange, Mb/s (1, 2, 5.5 or 11).
    pub rate_mbps: f64,
    /// Measured round-trip time in chipset clock cycles.
    pub cycles: f64,
}

/// A range already converted to metres (Android RTT / FTM).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangeMeasurement {
    /// Anchor id as in the site file.
    pub anchor: String,
    /// Measured distance, m.
    pub distance_m: f64,
    /// Reported standard deviation, m (may be 0 in real data: floor it before use).
    pub std_m: f64,
    /// Which phone measured it (for per-device bias), if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<String>,
}

/// Every field any line type may carry; unknown fields are ignored by serde.
#[derive(Deserialize)]
struct RawLine {
    t: Option<f64>,
    #[serde(rename = "type")]
    kind: Option<String>,
    x: Option<f64>,
    y: Option<f64>,
    z: Option<f64>,
    quat: Option<Vec<f64>>,
    lat: Option<f64>,
    lon: Option<f64>,
    accuracy_m: Option<f64>,
    speed_mps: Option<f64>,
    anchor: Option<String>,
    rate_mbps: Option<f64>,
    cycles: Option<f64>,
    distance_m: Option<f64>,
    std_m: Option<f64>,
    device: Option<String>,
    steps: Option<f64>,
}

fn need(line: usize, field: &'static str, v: Option<f64>) -> Result<f64, TraceError> {
    match v {
        None => Err(TraceError::new(line, field, "missing")),
        Some(x) if !x.is_finite() => Err(TraceError::new(line, field, "not a finite number")),
        Some(x) => Ok(x),
    }
}

fn need_str(line: usize, field: &'static str, v: Option<String>) -> Result<String, TraceError> {
    match v {
        Some(s) if !s.is_empty() => Ok(s),
        _ => Err(TraceError::new(line, field, "missing or empty")),
    }
}

fn vec3(line: usize, r: &RawLine) -> Result<[f64; 3], TraceError> {
    Ok([
        need(line, "x", r.x)?,
        need(line, "y", r.y)?,
        need(line, "z", r.z)?,
    ])
}

/// Largest plausible magnitude of a sample, with the unit it must be in. Phones saturate
/// far below these (accelerometers at ~160 m/s², gyroscopes at ~35 rad/s, the Earth's field
/// is 25–65 µT); a sample above is in another unit (mm/s², deg/s, nT) or corrupt.
const MAX_ACCEL_MPS2: f64 = 2000.0;
const MAX_GYRO_RAD_S: f64 = 100.0;
const MAX_MAG_UT: f64 = 5000.0;
/// Largest plausible range, m, and range std, m (the ranges of one building).
const MAX_RANGE_M: f64 = 10_000.0;
/// Plausible ranges, m: Android RTT reports slightly negative distances next to an access
/// point, from its calibration offset.
const RANGE_M: (f64, f64) = (-100.0, MAX_RANGE_M);
/// Plausible truth coordinates, m (as `evaluate::MAX_TRACK_COORD_M` for a track).
const TRUTH_M: (f64, f64) = (
    -crate::evaluate::MAX_TRACK_COORD_M,
    crate::evaluate::MAX_TRACK_COORD_M,
);
/// Plausible PHY rates, Mb/s (802.11b's lowest is 1; 802.11be tops out near 46 Gb/s).
const RATE_MBPS: (f64, f64) = (0.1, 100_000.0);
/// Longest gap between two events of one trace, s: longer is a clock jump.
pub const MAX_GAP_S: f64 = 3600.0;

/// `v` if it lies in `lo..=hi` (in `unit`), else an error naming the field.
fn within(
    line: usize,
    field: &str,
    v: f64,
    (lo, hi): (f64, f64),
    unit: &str,
) -> Result<f64, TraceError> {
    if (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(TraceError::new(
            line,
            field,
            &format!("{v} {unit} is implausible: must be {lo} to {hi} {unit} (another unit?)"),
        ))
    }
}

/// A sensor vector whose magnitude is at most `max` (in `unit`).
fn bounded3(line: usize, r: &RawLine, max: f64, unit: &str) -> Result<[f64; 3], TraceError> {
    let v = vec3(line, r)?;
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n > max {
        // Name the largest component: the one in another unit, most likely.
        let (x, y, z) = (libm::fabs(v[0]), libm::fabs(v[1]), libm::fabs(v[2]));
        let field = if x >= y && x >= z {
            "x"
        } else if y >= z {
            "y"
        } else {
            "z"
        };
        return Err(TraceError::new(
            line,
            field,
            &format!("the sample's magnitude {n} is implausible: must be at most {max} {unit} (another unit?)"),
        ));
    }
    Ok(v)
}

/// Parses one trace line. `line_no` is 1-based and only used in errors.
/// Returns `Ok(None)` for blank lines and unknown event types.
pub fn parse_line(line_no: usize, text: &str) -> Result<Option<Event>, TraceError> {
    let text = text.trim();
    if text.is_empty() {
        return Ok(None);
    }
    if !text.starts_with('{') {
        // `[1,2,3]` would otherwise be read as the fields in order ("expected a string").
        return Err(TraceError::new(
            line_no,
            "",
            "each line must be a JSON object",
        ));
    }
    let raw: RawLine = serde_json::from_str(text)
        .map_err(|e| TraceError::new(line_no, "", &format!("malformed JSON: {e}")))?;
    let t = need(line_no, "t", raw.t)?;
    let Some(kind_name) = raw.kind.as_deref() else {
        return Err(TraceError::new(line_no, "type", "missing"));
    };
    let kind = match kind_name {
        "accel" => EventKind::Accel(bounded3(line_no, &raw, MAX_ACCEL_MPS2, "m/s²")?),
        "gyro" => EventKind::Gyro(bounded3(line_no, &raw, MAX_GYRO_RAD_S, "rad/s")?),
        "mag" => EventKind::Mag(bounded3(line_no, &raw, MAX_MAG_UT, "µT")?),
        "orientation" => {
            let q = raw
                .quat
                .as_deref()
                .ok_or_else(|| TraceError::new(line_no, "quat", "missing"))?;
            if q.len() != 4 {
                return Err(TraceError::new(
                    line_no,
                    "quat",
                    "must have 4 elements [x, y, z, w]",
                ));
            }
            if q.iter().any(|v| !v.is_finite()) {
                return Err(TraceError::new(line_no, "quat", "not finite"));
            }
            let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
            if !(0.5..=1.5).contains(&n) {
                return Err(TraceError::new(line_no, "quat", "not a unit quaternion"));
            }
            EventKind::Orientation([q[0] / n, q[1] / n, q[2] / n, q[3] / n])
        }
        "step" => EventKind::Step,
        "gps" => {
            // A receiver that reports no accuracy (DESIGN.md's example has one, but a
            // replay never needs it): unknown, so gait calibration never counts the fix as
            // good (it used to make the whole trace unreadable).
            let accuracy_m = match raw.accuracy_m {
                None => f64::INFINITY,
                Some(_) => need(line_no, "accuracy_m", raw.accuracy_m)?,
            };
            if accuracy_m < 0.0 {
                return Err(TraceError::new(line_no, "accuracy_m", "negative"));
            }
            let lat = need(line_no, "lat", raw.lat)?;
            if lat.abs() > 90.0 {
                return Err(TraceError::new(
                    line_no,
                    "lat",
                    "must be a latitude in degrees, −90 to 90",
                ));
            }
            let lon = need(line_no, "lon", raw.lon)?;
            if lon.abs() > 180.0 {
                return Err(TraceError::new(
                    line_no,
                    "lon",
                    "must be a longitude in degrees, −180 to 180",
                ));
            }
            EventKind::Gps(Gps {
                lat,
                lon,
                accuracy_m,
                speed_mps: raw.speed_mps.filter(|v| v.is_finite()),
            })
        }
        "tof" => {
            let rate_mbps = need(line_no, "rate_mbps", raw.rate_mbps)?;
            let rate_mbps = within(line_no, "rate_mbps", rate_mbps, RATE_MBPS, "Mb/s")?;
            EventKind::Tof(TofEcho {
                anchor: need_str(line_no, "anchor", raw.anchor)?,
                rate_mbps,
                // Huge echoes are the pipeline's to reject (the thesis saw 6 km, a few
                // thousand cycles over ref0); a round trip of negative length is no echo at
                // all, nor is one of more than a site's largest ref0 (a 1e12 read as an echo
                // moved a fix by 6 cm).
                cycles: match need(line_no, "cycles", raw.cycles)? {
                    c if c < 0.0 => return Err(TraceError::new(line_no, "cycles", "negative")),
                    c => within(
                        line_no,
                        "cycles",
                        c,
                        (0.0, crate::site::MAX_REF0_CYCLES),
                        "cycles",
                    )?,
                },
            })
        }
        "range" => {
            // No std reported: 0, which the range filter floors, as it does the real
            // data's std 0 rows.
            let std_m = match raw.std_m {
                None => 0.0,
                Some(_) => need(line_no, "std_m", raw.std_m)?,
            };
            if std_m < 0.0 {
                return Err(TraceError::new(line_no, "std_m", "negative"));
            }
            let std_m = within(line_no, "std_m", std_m, (0.0, MAX_RANGE_M), "m")?;
            let distance_m = need(line_no, "distance_m", raw.distance_m)?;
            let distance_m = within(line_no, "distance_m", distance_m, RANGE_M, "m")?;
            EventKind::Range(RangeMeasurement {
                anchor: need_str(line_no, "anchor", raw.anchor)?,
                distance_m,
                std_m,
                device: raw.device.filter(|d| !d.is_empty()),
            })
        }
        "truth" => match (raw.x, raw.y, raw.steps) {
            // A truth 10,000 km away is a unit or a sentinel, not a position (it made
            // `evaluate` print inf); TRACK.csv rows have the same bound.
            (Some(_), _, _) | (_, Some(_), _) => EventKind::TruthPosition {
                x: within(line_no, "x", need(line_no, "x", raw.x)?, TRUTH_M, "m")?,
                y: within(line_no, "y", need(line_no, "y", raw.y)?, TRUTH_M, "m")?,
            },
            (None, None, Some(_)) => {
                let s = need(line_no, "steps", raw.steps)?;
                if s < 0.0 || s.fract() != 0.0 {
                    return Err(TraceError::new(
                        line_no,
                        "steps",
                        "must be a non-negative integer",
                    ));
                }
                EventKind::TruthSteps(s as u64)
            }
            _ => {
                return Err(TraceError::new(
                    line_no,
                    "x",
                    "truth needs x and y, or steps",
                ))
            }
        },
        _ => return Ok(None),
    };
    Ok(Some(Event { t, kind }))
}

/// A time in seconds for a message: as written below 1e15 s (sixteen digits at most), in
/// exponent form above (a `t` of 1e300 printed its 300 digits).
fn secs(x: f64) -> String {
    if x.abs() < 1e15 {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// Parses a whole trace. Times must be non-decreasing: a line that goes back in time is
/// an error, and it names the line that made the jump. When the line before it jumped
/// forward and this one is back in sequence with the line before that (one corrupted
/// clock, `t` = 1e12 on a single line), the error is on the line that jumped forward;
/// otherwise it is on the line that went back, naming the line whose `t` it went back from.
/// A trace without a single event (empty, or only blank lines and unknown types) is an
/// error too: nothing could be replayed, evaluated or calibrated from it.
pub fn parse_trace(text: &str) -> Result<Vec<Event>, TraceError> {
    let mut out: Vec<Event> = Vec::new();
    // The last cumulative truth step count: it never goes down.
    let mut last_steps: Option<u64> = None;
    // (line, t) of the last two events.
    let mut last: Option<(usize, f64)> = None;
    let mut before_last: Option<(usize, f64)> = None;
    let mut lines = 0;
    // A byte-order mark (some Windows editors write one) is not part of the first line.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    for (i, line) in text.lines().enumerate() {
        lines = i + 1;
        if let Some(ev) = parse_line(i + 1, line)? {
            if let Some((last_line, last_t)) = last {
                if ev.t < last_t {
                    return Err(match before_last {
                        Some((prev_line, prev_t)) if ev.t >= prev_t => TraceError::new(
                            last_line,
                            "t",
                            &format!(
                                "jumps forward by {} s (to {} s from {} s on line \
                                 {prev_line}), and line {} is back at {} s",
                                secs(last_t - prev_t),
                                secs(last_t),
                                secs(prev_t),
                                i + 1,
                                secs(ev.t)
                            ),
                        ),
                        _ => TraceError::new(
                            i + 1,
                            "t",
                            &format!(
                                "goes back in time by {} s (to {} s from {} s on line \
                                 {last_line})",
                                secs(last_t - ev.t),
                                secs(ev.t),
                                secs(last_t)
                            ),
                        ),
                    });
                }
            }
            if let Some((last_line, last_t)) = last.filter(|&(_, lt)| ev.t - lt > MAX_GAP_S) {
                return Err(TraceError::new(
                    i + 1,
                    "t",
                    &format!(
                        "jumps forward by {} s (to {} s from {} s on line {last_line}): \
                         a gap of more than {MAX_GAP_S} s is a clock jump (split the recording)",
                        secs(ev.t - last_t),
                        secs(ev.t),
                        secs(last_t)
                    ),
                ));
            }
            if let EventKind::TruthSteps(n) = ev.kind {
                if last_steps.is_some_and(|m| n < m) {
                    return Err(TraceError::new(
                        i + 1,
                        "steps",
                        "the cumulative step count goes down",
                    ));
                }
                last_steps = Some(n);
            }
            before_last = last;
            last = Some((i + 1, ev.t));
            out.push(ev);
        }
    }
    if out.is_empty() {
        return Err(TraceError::new(
            lines.max(1),
            "",
            if lines == 0 {
                "the trace is empty: no events"
            } else {
                "no events: every line is blank or of an unknown type"
            },
        ));
    }
    Ok(out)
}

/// Formats a float so that it parses back to the identical value (Rust's shortest
/// round-trip representation), always with a decimal point or exponent.
pub fn fmt_f64(v: f64) -> String {
    format!("{v:?}")
}

/// Serialises one event as a trace line (no trailing newline).
pub fn to_line(ev: &Event) -> String {
    let t = fmt_f64(ev.t);
    let esc = |s: &str| serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into());
    match &ev.kind {
        EventKind::Accel(v) | EventKind::Gyro(v) | EventKind::Mag(v) => {
            let name = match ev.kind {
                EventKind::Accel(_) => "accel",
                EventKind::Gyro(_) => "gyro",
                _ => "mag",
            };
            format!(
                "{{\"t\":{t},\"type\":\"{name}\",\"x\":{},\"y\":{},\"z\":{}}}",
                fmt_f64(v[0]),
                fmt_f64(v[1]),
                fmt_f64(v[2])
            )
        }
        EventKind::Orientation(q) => format!(
            "{{\"t\":{t},\"type\":\"orientation\",\"quat\":[{},{},{},{}]}}",
            fmt_f64(q[0]),
            fmt_f64(q[1]),
            fmt_f64(q[2]),
            fmt_f64(q[3])
        ),
        EventKind::Step => format!("{{\"t\":{t},\"type\":\"step\"}}"),
        EventKind::Gps(g) => {
            let mut s = format!(
                "{{\"t\":{t},\"type\":\"gps\",\"lat\":{},\"lon\":{}",
                fmt_f64(g.lat),
                fmt_f64(g.lon)
            );
            if g.accuracy_m.is_finite() {
                s.push_str(&format!(",\"accuracy_m\":{}", fmt_f64(g.accuracy_m)));
            }
            if let Some(v) = g.speed_mps {
                s.push_str(&format!(",\"speed_mps\":{}", fmt_f64(v)));
            }
            s.push('}');
            s
        }
        EventKind::Tof(e) => format!(
            "{{\"t\":{t},\"type\":\"tof\",\"anchor\":{},\"rate_mbps\":{},\"cycles\":{}}}",
            esc(&e.anchor),
            fmt_rate(e.rate_mbps),
            fmt_int_or_f64(e.cycles)
        ),
        EventKind::Range(r) => {
            let mut s = format!(
                "{{\"t\":{t},\"type\":\"range\",\"anchor\":{},\"distance_m\":{},\"std_m\":{}",
                esc(&r.anchor),
                fmt_f64(r.distance_m),
                fmt_f64(r.std_m)
            );
            if let Some(d) = &r.device {
                s.push_str(&format!(",\"device\":{}", esc(d)));
            }
            s.push('}');
            s
        }
        EventKind::TruthPosition { x, y } => format!(
            "{{\"t\":{t},\"type\":\"truth\",\"x\":{},\"y\":{}}}",
            fmt_f64(*x),
            fmt_f64(*y)
        ),
        EventKind::TruthSteps(n) => format!("{{\"t\":{t},\"type\":\"truth\",\"steps\":{n}}}"),
    }
}

fn fmt_int_or_f64(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{}", v as i64)
    } else {
        fmt_f64(v)
    }
}

fn fmt_rate(v: f64) -> String {
    fmt_int_or_f64(v)
}

/// Serialises a whole trace, one line per event, each ending in `\n`.
pub fn to_jsonl(events: &[Event]) -> String {
    let mut s = String::with_capacity(events.len() * 64);
    for e in events {
        s.push_str(&to_line(e));
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = r#"{"t":0.010,"type":"accel","x":0.1,"y":4.2,"z":8.9}
{"t":0.010,"type":"gyro","x":0.0,"y":0.0,"z":0.1}
{"t":0.010,"type":"mag","x":12.0,"y":-30.1,"z":-25.0}
{"t":0.010,"type":"orientation","quat":[0,0,0.7071067811865476,0.7071067811865476]}
{"t":1.520,"type":"step"}
{"t":2.000,"type":"gps","lat":46.75,"lon":7.63,"accuracy_m":4.0,"speed_mps":1.3}
{"t":2.100,"type":"tof","anchor":"A1","rate_mbps":11,"cycles":19052}
{"t":2.100,"type":"range","anchor":"AP1","distance_m":5.21,"std_m":0.30,"device":"M1"}
{"t":2.000,"type":"truth","x":3.2,"y":-8.0,"extra":"ignored"}
{"t":9.870,"type":"truth","steps":12}
{"t":9.9,"type":"wifi","bssid":"ignored"}
"#;

    #[test]
    fn parses_every_documented_line_type() {
        let evs: Vec<Event> = SAMPLE
            .lines()
            .enumerate()
            .filter_map(|(i, l)| parse_line(i + 1, l).unwrap())
            .collect();
        assert_eq!(evs.len(), 10, "unknown type is skipped");
        assert_eq!(evs[0].kind, EventKind::Accel([0.1, 4.2, 8.9]));
        assert_eq!(evs[4].kind, EventKind::Step);
        assert!(
            matches!(evs[6].kind, EventKind::Tof(ref e) if e.cycles == 19052.0 && e.rate_mbps == 11.0)
        );
        assert!(
            matches!(evs[7].kind, EventKind::Range(ref r) if r.device.as_deref() == Some("M1"))
        );
        assert_eq!(evs[8].kind, EventKind::TruthPosition { x: 3.2, y: -8.0 });
        assert_eq!(evs[9].kind, EventKind::TruthSteps(12));
    }

    #[test]
    fn round_trips_exactly() {
        let evs: Vec<Event> = SAMPLE
            .lines()
            .enumerate()
            .filter_map(|(i, l)| parse_line(i + 1, l).unwrap())
            .collect();
        let text = to_jsonl(&evs);
        let back: Vec<Event> = text
            .lines()
            .enumerate()
            .filter_map(|(i, l)| parse_line(i + 1, l).unwrap())
            .collect();
        assert_eq!(evs, back);
    }

    #[test]
    fn errors_name_line_and_field() {
        let text = "{\"t\":0,\"type\":\"accel\",\"x\":1,\"y\":2,\"z\":3}\n{\"t\":1,\"type\":\"accel\",\"x\":1,\"z\":3}\n";
        let e = parse_trace(text).unwrap_err();
        assert_eq!(e.line, 2);
        assert_eq!(e.field, "y");
        let e = parse_trace("{\"t\":0,\"type\":\"accel\"\n").unwrap_err();
        assert_eq!(e.line, 1);
        assert!(e.to_string().contains("line 1"), "{e}");
        let e =
            parse_trace("{\"t\":2,\"type\":\"step\"}\n{\"t\":1,\"type\":\"step\"}\n").unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (2, "t"));
        // One corrupted clock: the error names the line that jumped, not the next one.
        let mut lines: Vec<String> = (0..40)
            .map(|i| format!("{{\"t\":{},\"type\":\"step\"}}", i as f64 * 0.1))
            .collect();
        lines[32] = "{\"t\":1000,\"type\":\"step\"}".into();
        let e = parse_trace(&lines.join("\n")).unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (33, "t"), "{e}");
        assert!(e.to_string().contains("jumps forward"), "{e}");
        assert!(e.to_string().contains("line 34"), "{e}");
        // A jump of more than an hour is a clock jump even if the clock never comes back.
        lines[32] = "{\"t\":1e12,\"type\":\"step\"}".into();
        let e = parse_trace(&lines[..33].join("\n")).unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (33, "t"), "{e}");
        assert!(
            e.to_string().contains("999999999996.9 s") && e.to_string().contains("clock jump"),
            "{e}"
        );
        // Samples in another unit, and impossible ranges or rates.
        for (line, field) in [
            (
                "{\"t\":1,\"type\":\"accel\",\"x\":9810,\"y\":0,\"z\":0}",
                "x",
            ),
            // The largest component is named.
            ("{\"t\":1,\"type\":\"gyro\",\"x\":0,\"y\":0,\"z\":180}", "z"),
            (
                "{\"t\":1,\"type\":\"mag\",\"x\":30000,\"y\":0,\"z\":0}",
                "x",
            ),
            (
                "{\"t\":1,\"type\":\"range\",\"anchor\":\"A\",\"distance_m\":4500000,\"std_m\":1}",
                "distance_m",
            ),
            (
                "{\"t\":1,\"type\":\"range\",\"anchor\":\"A\",\"distance_m\":-500,\"std_m\":1}",
                "distance_m",
            ),
            (
                "{\"t\":1,\"type\":\"range\",\"anchor\":\"A\",\"distance_m\":4,\"std_m\":1e300}",
                "std_m",
            ),
            (
                "{\"t\":1,\"type\":\"tof\",\"anchor\":\"A\",\"rate_mbps\":-11,\"cycles\":3000}",
                "rate_mbps",
            ),
            (
                "{\"t\":1,\"type\":\"tof\",\"anchor\":\"A\",\"rate_mbps\":11,\"cycles\":1e12}",
                "cycles",
            ),
        ] {
            let e = parse_line(5, line).unwrap_err();
            assert_eq!((e.line, e.field.as_str()), (5, field), "{line}: {e}");
        }
        // A range without `std_m` (floored later, as std 0 is) and a GPS fix without
        // `accuracy_m` (unknown: never a good fix) are read, and written back as read.
        let r = parse_line(1, r#"{"t":1,"type":"range","anchor":"A","distance_m":4}"#)
            .unwrap()
            .unwrap();
        assert!(
            matches!(&r.kind, EventKind::Range(m) if m.std_m == 0.0),
            "{r:?}"
        );
        let g = parse_line(1, r#"{"t":1,"type":"gps","lat":46,"lon":7}"#)
            .unwrap()
            .unwrap();
        assert!(
            matches!(&g.kind, EventKind::Gps(f) if f.accuracy_m == f64::INFINITY),
            "{g:?}"
        );
        assert_eq!(parse_line(1, &to_line(&g)).unwrap(), Some(g.clone()));
        assert!(!to_line(&g).contains("accuracy_m"), "{}", to_line(&g));
        // A line that is JSON but no object says so; a huge time is written short.
        let e = parse_line(3, "[1,2,3]").unwrap_err().to_string();
        assert!(e.contains("must be a JSON object"), "{e}");
        let e = parse_trace("{\"t\":1,\"type\":\"step\"}\n{\"t\":1e300,\"type\":\"step\"}\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("1e300") && e.len() < 300, "{e}");
        // Android RTT's slightly negative ranges next to an access point stay.
        assert!(parse_line(
            1,
            "{\"t\":1,\"type\":\"range\",\"anchor\":\"A\",\"distance_m\":-0.4,\"std_m\":0.1}"
        )
        .is_ok());
        // A clock that really goes back: the line that went back, naming the one before.
        lines[32] = "{\"t\":3.2,\"type\":\"step\"}".into();
        lines[33] = "{\"t\":0.5,\"type\":\"step\"}".into();
        let e = parse_trace(&lines.join("\n")).unwrap_err();
        assert_eq!(e.line, 34, "{e}");
        assert!(e.to_string().contains("from 3.2 s on line 33"), "{e}");
        let e = parse_line(
            7,
            "{\"t\":1,\"type\":\"range\",\"anchor\":\"A\",\"distance_m\":1,\"std_m\":-1}",
        )
        .unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (7, "std_m"));
        for (line, field) in [
            (
                r#"{"t":1,"type":"gps","lat":500,"lon":7,"accuracy_m":4}"#,
                "lat",
            ),
            (
                r#"{"t":1,"type":"gps","lat":46,"lon":-181,"accuracy_m":4}"#,
                "lon",
            ),
        ] {
            let e = parse_line(3, line).unwrap_err();
            assert_eq!((e.line, e.field.as_str()), (3, field), "{e}");
        }
    }

    #[test]
    fn a_trace_without_events_is_an_error() {
        let e = parse_trace("").unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
        let e = parse_trace("\n{\"t\":1,\"type\":\"wifi\"}\n\n").unwrap_err();
        assert_eq!(e.line, 3, "{e}");
        assert!(e.to_string().contains("no events"), "{e}");
        assert_eq!(parse_trace("{\"t\":1,\"type\":\"step\"}").unwrap().len(), 1);
    }

    #[test]
    fn truth_far_away_or_a_step_count_that_goes_down_is_refused_naming_the_line() {
        let e = parse_trace("{\"t\":0,\"type\":\"truth\",\"x\":3e200,\"y\":0}").unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (1, "x"), "{e}");
        assert!(e.to_string().contains("implausible"), "{e}");
        let ok = "{\"t\":0,\"type\":\"truth\",\"x\":-9999999,\"y\":1e6}";
        assert_eq!(parse_trace(ok).unwrap().len(), 1);
        let steps = |a: u64, b: u64| {
            format!(
                "{{\"t\":0,\"type\":\"truth\",\"steps\":{a}}}\n{{\"t\":1,\"type\":\"step\"}}\n\
                 {{\"t\":2,\"type\":\"truth\",\"steps\":{b}}}"
            )
        };
        assert_eq!(parse_trace(&steps(5, 5)).unwrap().len(), 3);
        let e = parse_trace(&steps(326, 100)).unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (3, "steps"), "{e}");
        assert!(e.to_string().contains("goes down"), "{e}");
    }
}
