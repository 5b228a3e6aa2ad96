//! Oxford step-counter validation files (github.com/Oxford-step-counter/DataSet, CC BY 4.0).
//!
//! One sample a line, no header row, 100 Hz:
//! `timestamp_ns, accx, accy, accz, algo_steps, truth_steps, hw_steps`
//! (ns since boot; m/s² with gravity; cumulative step counts of the authors' algorithm, of
//! the foot-worn truth device and of the phone's hardware counter).
//!
//! Quirks handled (see `../shared/data/README.md`):
//! - no header row; blank lines and a trailing `\r` are ignored;
//! - all-zero accelerometer samples (the hand file starts with one) are dropped;
//! - repeated timestamps (armband, neck pouch) are dropped, so every accel `t` is distinct;
//!   gaps (~220 ms) are kept as they are; both drops are counted in a warning on stderr;
//! - a timestamp that goes back, or jumps forward by more than [`MAX_GAP_S`], is an error
//!   naming its line: none of the files does either, and one corrupted timestamp must not
//!   silently drop every sample after it (as keeping only later times did);
//! - `t` is seconds since the first kept sample.

use anyhow::{anyhow, bail, Context, Result};
use tofu_core::{Event, EventKind};

/// Largest gap between consecutive samples accepted, s. The files sample at 100 Hz with
/// gaps of up to ~220 ms (armband, neck pouch); a longer one is a corrupted timestamp.
pub const MAX_GAP_S: f64 = 10.0;

/// One parsed line of an Oxford file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// 1-based line number in the file.
    pub line: usize,
    /// Timestamp, ns since boot.
    pub t_ns: i64,
    /// Accelerometer with gravity, m/s², device frame.
    pub acc_m_s2: [f64; 3],
    /// Cumulative steps of the authors' own algorithm.
    pub algo_steps: u64,
    /// Cumulative steps of the foot-worn ground-truth device.
    pub truth_steps: u64,
    /// Cumulative steps of the phone's hardware step counter (all 0 for user1).
    pub hw_steps: u64,
}

fn count(line: usize, name: &str, s: &str) -> Result<u64> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| anyhow!("line {line}: column `{name}`: not a number: {s:?}"))?;
    if !v.is_finite() || v < 0.0 || v.fract() != 0.0 || v > 1e15 {
        bail!("line {line}: column `{name}`: must be a non-negative integer, got {s:?}");
    }
    Ok(v as u64)
}

/// Parses every non-blank line into a [`Row`], without dropping or reordering anything.
/// Errors name the line and the column.
pub fn parse_rows(text: &str) -> Result<Vec<Row>> {
    // A byte-order mark (Windows editors write one) is not part of the first timestamp.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut rows = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split(',').map(str::trim).collect();
        if f.len() != 7 {
            bail!(
                "line {line}: expected 7 comma-separated columns \
                 (timestamp_ns, accx, accy, accz, algo_steps, truth_steps, hw_steps), got {}",
                f.len()
            );
        }
        let t_ns: i64 = f[0].parse().map_err(|_| {
            anyhow!(
                "line {line}: column `timestamp_ns`: not an integer: {:?}",
                f[0]
            )
        })?;
        let mut acc_m_s2 = [0.0; 3];
        for (k, name) in ["accx", "accy", "accz"].iter().enumerate() {
            let v: f64 = f[1 + k].parse().map_err(|_| {
                anyhow!("line {line}: column `{name}`: not a number: {:?}", f[1 + k])
            })?;
            if !v.is_finite() {
                bail!("line {line}: column `{name}`: not finite");
            }
            acc_m_s2[k] = v;
        }
        rows.push(Row {
            line,
            t_ns,
            acc_m_s2,
            algo_steps: count(line, "algo_steps", f[4])?,
            truth_steps: count(line, "truth_steps", f[5])?,
            hw_steps: count(line, "hw_steps", f[6])?,
        });
    }
    Ok(rows)
}

/// Converts an Oxford file into trace events: one `accel` event per kept sample, and
/// `truth` step events (cumulative `truth_steps`): one at the first sample with its value,
/// one whenever the count changes, and one at the last sample.
pub fn import(text: &str) -> Result<Vec<Event>> {
    let rows = parse_rows(text)?;
    events_from_rows(&rows).context("oxford import")
}

/// As [`import`], from rows already parsed.
///
/// # Errors
/// No non-zero sample; a timestamp going back or jumping forward by more than
/// [`MAX_GAP_S`] (the error names the line and the line before).
pub fn events_from_rows(rows: &[Row]) -> Result<Vec<Event>> {
    let is_zero = |r: &Row| r.acc_m_s2.iter().all(|v| *v == 0.0);
    let Some(first) = rows.iter().find(|r| !is_zero(r)) else {
        bail!("no accelerometer sample (the file is empty or all samples are zero)");
    };
    let t0_ns = first.t_ns;
    let max_gap_ns = (MAX_GAP_S * 1e9) as i128;
    let mut out = Vec::with_capacity(rows.len() + 8);
    let mut last_ns: Option<i64> = None;
    let mut last_t = 0.0_f64;
    let mut truth: Option<u64> = None;
    let (mut zero, mut repeated) = (Vec::new(), Vec::new());
    let mut prev: Option<&Row> = None;
    for r in rows {
        if let Some(p) = prev {
            // i128: no overflow whatever the file holds.
            let d = r.t_ns as i128 - p.t_ns as i128;
            if d < 0 {
                bail!(
                    "line {}: `timestamp_ns` {} goes back by {:.3} s from line {}'s {} \
                     (a corrupted timestamp?)",
                    r.line,
                    r.t_ns,
                    -d as f64 * 1e-9,
                    p.line,
                    p.t_ns
                );
            }
            if d > max_gap_ns {
                bail!(
                    "line {}: `timestamp_ns` {} jumps forward by {:.3} s from line {}'s {} \
                     (more than {MAX_GAP_S} s: a corrupted timestamp?)",
                    r.line,
                    r.t_ns,
                    d as f64 * 1e-9,
                    p.line,
                    p.t_ns
                );
            }
        }
        prev = Some(r);
        // Rows before the first kept sample get t = 0, so that `t` never decreases.
        let t = ((r.t_ns as i128 - t0_ns as i128) as f64 * 1e-9).max(last_t);
        if is_zero(r) {
            zero.push(r.line);
        } else if last_ns == Some(r.t_ns) {
            repeated.push(r.line);
        } else {
            out.push(Event {
                t,
                kind: EventKind::Accel(r.acc_m_s2),
            });
            last_ns = Some(r.t_ns);
            last_t = t;
        }
        if truth != Some(r.truth_steps) {
            // The first truth event goes at t = 0 (the first kept sample) with the count then.
            out.push(Event {
                t: last_t,
                kind: EventKind::TruthSteps(r.truth_steps),
            });
            truth = Some(r.truth_steps);
        }
    }
    for (lines, one, many) in [
        (
            &zero,
            "all-zero accelerometer sample",
            "all-zero accelerometer samples",
        ),
        (
            &repeated,
            "sample with a repeated timestamp",
            "samples with a repeated timestamp",
        ),
    ] {
        if !lines.is_empty() {
            errln!(
                "warning: dropped {} {} (line{} {})",
                lines.len(),
                if lines.len() == 1 { one } else { many },
                if lines.len() == 1 { "" } else { "s" },
                line_list(lines)
            );
        }
    }
    // Nanoseconds, as the data set's column says: a file in milliseconds imported as a
    // 0.2 ms walk (a review); its samples would be 100 MHz apart.
    let samples = out
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Accel(_)))
        .count();
    if samples >= 10 && last_t > 0.0 && (samples - 1) as f64 / last_t > MAX_SAMPLE_HZ {
        bail!(
            "{samples} samples in {:.3e} s is {:.0} Hz: `timestamp_ns` must be in nanoseconds \
             (are these milliseconds or microseconds?)",
            last_t,
            (samples - 1) as f64 / last_t
        );
    }
    if let Some(n) = truth {
        out.push(Event {
            t: last_t,
            kind: EventKind::TruthSteps(n),
        });
    }
    Ok(out)
}

/// Highest plausible accelerometer rate of a phone, Hz (the data set's is 100 Hz).
const MAX_SAMPLE_HZ: f64 = 10_000.0;

/// The first few line numbers, comma-separated ("3, 7, 9, ...").
fn line_list(lines: &[usize]) -> String {
    let mut s: Vec<String> = lines.iter().take(5).map(|l| l.to_string()).collect();
    if lines.len() > 5 {
        s.push("...".into());
    }
    s.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn accel(evs: &[Event]) -> Vec<(f64, [f64; 3])> {
        evs.iter()
            .filter_map(|e| match e.kind {
                EventKind::Accel(a) => Some((e.t, a)),
                _ => None,
            })
            .collect()
    }

    fn truth(evs: &[Event]) -> Vec<(f64, u64)> {
        evs.iter()
            .filter_map(|e| match e.kind {
                EventKind::TruthSteps(n) => Some((e.t, n)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn no_header_and_seconds_since_first_sample() {
        let text = "1000000000,0.1,0.2,9.8,0,0,0\n1010000000,0.1,0.3,9.7,0,1,0\r\n\n1020000000,0.2,0.3,9.6,1,1,0\n";
        let evs = import(text).unwrap();
        let a = accel(&evs);
        assert_eq!(a.len(), 3);
        assert_eq!(a[0], (0.0, [0.1, 0.2, 9.8]));
        assert!((a[1].0 - 0.01).abs() < 1e-12 && (a[2].0 - 0.02).abs() < 1e-12);
        // first value, the change, the end
        let tr = truth(&evs);
        assert_eq!(tr.len(), 3);
        assert_eq!(tr[0], (0.0, 0));
        assert_eq!(tr[1].1, 1);
        assert!((tr[1].0 - 0.01).abs() < 1e-12);
        assert_eq!(tr[2], (a[2].0, 1));
    }

    #[test]
    fn a_bom_is_skipped_and_milliseconds_are_refused() {
        let ns: String = (0..20)
            .map(|i| format!("{},0.1,0.2,9.8,0,0,0\n", 1_000_000_000 + i * 10_000_000))
            .collect();
        let evs = import(&format!("\u{feff}{ns}")).unwrap();
        assert_eq!(accel(&evs).len(), 20);
        assert!((accel(&evs)[19].0 - 0.19).abs() < 1e-9);
        // The same walk in milliseconds: 100 MHz apart, refused.
        let ms: String = (0..20)
            .map(|i| format!("{},0.1,0.2,9.8,0,0,0\n", 1_000 + i * 10))
            .collect();
        let e = format!("{:#}", import(&ms).unwrap_err());
        assert!(e.contains("must be in nanoseconds"), "{e}");
    }

    #[test]
    fn drops_all_zero_samples_like_the_hand_file() {
        let text = "5000000,0.0,0.0,0.0,0,0,0\n15000000,0.48,2.45,4.96,0,0,0\n25000000,0.80,3.98,7.90,0,0,0\n";
        let evs = import(text).unwrap();
        let a = accel(&evs);
        assert_eq!(a.len(), 2, "the (0,0,0) sample is dropped");
        assert_eq!(a[0].0, 0.0, "t counts from the first kept sample");
        assert!((a[1].0 - 0.01).abs() < 1e-12);
        assert_eq!(truth(&evs)[0], (0.0, 0));
    }

    #[test]
    fn repeated_timestamps_dropped_and_gaps_kept() {
        // As in the armband and neck pouch files: a repeated row, then a ~220 ms gap.
        let text = "\
1000000000,-1.3,7.8,0.9,0,0,0
1010000000,-1.3,7.8,0.9,0,0,0
1010000000,-1.3,7.8,0.9,0,1,0
1230397969,-1.3,9.2,2.7,0,1,0
1240000000,-1.2,9.1,2.6,0,2,0
";
        let evs = import(text).unwrap();
        let a = accel(&evs);
        assert_eq!(a.len(), 4, "the repeated timestamp is dropped");
        for w in a.windows(2) {
            assert!(w[1].0 > w[0].0, "accel t strictly increasing");
        }
        assert!(
            (a[2].0 - a[1].0 - 0.220397969).abs() < 1e-9,
            "the gap is kept"
        );
        // The truth change carried by the dropped row is still emitted, at its time.
        let tr = truth(&evs);
        assert_eq!(tr.iter().map(|x| x.1).collect::<Vec<_>>(), vec![0, 1, 2, 2]);
        assert!((tr[1].0 - 0.01).abs() < 1e-9);
        for w in evs.windows(2) {
            assert!(w[1].t >= w[0].t, "t non-decreasing");
        }
    }

    #[test]
    fn backwards_or_jumping_timestamp_is_an_error_naming_the_line() {
        let e = format!(
            "{:#}",
            import("2000,1,2,9,0,0,0\n1000,1,2,9,0,0,0\n3000,1,2,8,0,0,0\n").unwrap_err()
        );
        assert!(e.contains("line 2") && e.contains("goes back"), "{e}");
        // One corrupted timestamp (×1000) in a 100 Hz file: an error, not the samples after
        // it silently dropped.
        let mut text = String::new();
        for i in 0..300i64 {
            let t = 1_000_000_000 + i * 10_000_000;
            let t = if i == 99 { t * 1000 } else { t };
            text.push_str(&format!("{t},0.1,0.2,9.8,0,0,0\n"));
        }
        let e = format!("{:#}", import(&text).unwrap_err());
        assert!(
            e.contains("line 100") && e.contains("jumps forward") && e.contains("line 99"),
            "{e}"
        );
        // Extremes do not overflow.
        let e = import(&format!(
            "{},1,2,9,0,0,0\n{},1,2,9,0,0,0\n",
            i64::MIN,
            i64::MAX
        ))
        .unwrap_err();
        assert!(format!("{e:#}").contains("line 2"), "{e:#}");
    }

    #[test]
    fn errors_name_the_line() {
        let e = import("1000,1,2,9,0,0,0\n2000,1,x,9,0,0,0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("accy"), "{e}");
        let e = import("1000,1,2,9,0,0,0\n\n2000,1,2,9,0,0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3") && e.contains("7"), "{e}");
        let e = import("1000,1,2,9,0,-1,0\n").unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("truth_steps"), "{e}");
        let e = import("abc,1,2,9,0,0,0\n").unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("timestamp_ns"), "{e}");
        let e = import("1000,1,2,NaN,0,0,0\n").unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("accz"), "{e}");
        assert!(import("").is_err());
        assert!(import("1000,0,0,0,0,0,0\n").is_err());
    }

    #[test]
    fn round_trips_through_the_trace_format() {
        let text = "1000000000,0.1,0.2,9.8,0,0,0\n1010000000,0.1,0.3,9.7,0,1,0\n";
        let evs = import(text).unwrap();
        let back = tofu_core::trace::parse_trace(&tofu_core::trace::to_jsonl(&evs)).unwrap();
        assert_eq!(evs, back);
    }
}
