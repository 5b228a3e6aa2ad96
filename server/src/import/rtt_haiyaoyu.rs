//! Wi-Fi RTT walks of the "RTT-Indoor-localization-data-set" (github.com/haiyaoyu, MIT):
//! cleaned per-sample rows `N13.csv` (phone M1) and `N24.csv` (phone M2).
//!
//! Columns: `M1 Time Stamp (ms)` (relative, integer or float), then per AP
//! `APk True Distance (m), APk RTT Distance (m), APk RTT std (m), APk RSS (dBm)`
//! (a missing reading is all four 0.0), `AccX..MagZ`, `Azimuth, Pitch, Roll` (rad), and the
//! truth either as one `M1 Ground Truth` string `"[x, y]"` or as `… Ground Truth_x` /
//! `… Ground Truth_y` columns (matched by suffix). CRLF line endings. Valid rows with
//! std 0 occur: the importer keeps the reported value and the range pipeline floors it.
//!
//! Errors name the file line (the CSV reader skips blank lines, so the line is the
//! record's own position, not its index). The IMU columns are all nine or none: some of
//! them missing (a renamed `AccX`) is an error naming them, none at all a warning. A time
//! stamp that goes back or jumps forward by more than [`MAX_GAP_S`] is an error naming its
//! line (the walks sample at 2–5 Hz with gaps under a second).

use std::collections::BTreeMap;

use anyhow::{anyhow, bail, Context, Result};
use tofu_core::site::{Anchor, Site};
use tofu_core::trace::{Event, EventKind, RangeMeasurement};

/// Largest gap between consecutive rows accepted, s (the files' largest is 0.66 s).
pub const MAX_GAP_S: f64 = 60.0;

/// The IMU columns of a cleaned walk file, in the order accel, gyro, mag.
const IMU_COLUMNS: [&str; 9] = [
    "AccX", "AccY", "AccZ", "GyroX", "GyroY", "GyroZ", "MagX", "MagY", "MagZ",
];

/// The 1-based file line that a CSV position (a record's start, or an error's) is on,
/// counted in `text` itself: the reader skips blank lines, and with CRLF endings its own
/// line count lags by one (the `\n` of a `\r\n` is consumed as the next record starts),
/// so neither the record's index nor `Position::line` is the file line.
fn line_at(text: &str, pos: Option<&csv::Position>) -> Option<usize> {
    let bytes = text.as_bytes();
    let mut b = usize::try_from(pos?.byte()).ok()?.min(bytes.len());
    // Line terminators and blank lines before the record's first field belong before it.
    while b < bytes.len() && (bytes[b] == b'\r' || bytes[b] == b'\n') {
        b += 1;
    }
    Some(1 + bytes[..b].iter().filter(|&&c| c == b'\n').count())
}

/// Where a CSV read error is: `line N` when the error knows its position, else the record.
fn error_at(text: &str, e: &csv::Error, record: usize) -> String {
    line_at(text, e.position()).map_or(format!("record {record}"), |l| format!("line {l}"))
}

struct ApCols {
    name: String,
    rtt: usize,
    std: usize,
    truth: usize,
    rss: usize,
}

/// Index of the column whose header ends with `suffix` (after trimming).
fn find_suffix(headers: &[String], suffix: &str) -> Option<usize> {
    headers.iter().position(|h| h.trim().ends_with(suffix))
}

/// Imports one cleaned walk file. Returns the events (sorted by time) and the phone name.
pub fn import(text: &str) -> Result<(Vec<Event>, String)> {
    let mut rdr = csv::ReaderBuilder::new()
        .flexible(true)
        .from_reader(text.as_bytes());
    let headers: Vec<String> = rdr
        .headers()
        .context("reading the header row")?
        .iter()
        .map(|h| h.trim_start_matches('\u{feff}').trim().to_string())
        .collect();
    let ts_col = find_suffix(&headers, "Time Stamp (ms)")
        .ok_or_else(|| anyhow!("header has no `… Time Stamp (ms)` column"))?;
    let device = headers[ts_col]
        .split_whitespace()
        .next()
        .unwrap_or("M?")
        .to_string();
    // AP columns: "APk RTT Distance (m)" and its siblings.
    let mut aps = Vec::new();
    for (i, h) in headers.iter().enumerate() {
        if let Some(name) = h.strip_suffix(" RTT Distance (m)") {
            let col = |s: &str| {
                headers
                    .iter()
                    .position(|x| x == &format!("{name} {s}"))
                    .ok_or_else(|| anyhow!("AP {name}: no `{name} {s}` column"))
            };
            aps.push(ApCols {
                name: name.to_string(),
                rtt: i,
                std: col("RTT std (m)")?,
                truth: col("True Distance (m)")?,
                rss: col("RSS (dBm)")?,
            });
        }
    }
    if aps.is_empty() {
        bail!("header has no `APk RTT Distance (m)` columns");
    }
    let imu = IMU_COLUMNS.map(|n| headers.iter().position(|h| h == n));
    let missing: Vec<&str> = IMU_COLUMNS
        .iter()
        .zip(&imu)
        .filter(|(_, c)| c.is_none())
        .map(|(n, _)| *n)
        .collect();
    if missing.len() == IMU_COLUMNS.len() {
        errln!(
            "warning: header has no IMU columns ({}): ranges and truth only",
            IMU_COLUMNS.join(", ")
        );
    } else if !missing.is_empty() {
        bail!(
            "header has IMU columns but not `{}`: without them every accel, gyro and mag \
             sample would be dropped",
            missing.join("`, `")
        );
    }
    let gt_one = find_suffix(&headers, "Ground Truth");
    let gt_x = find_suffix(&headers, "Ground Truth_x");
    let gt_y = find_suffix(&headers, "Ground Truth_y");
    if gt_one.is_none() && (gt_x.is_none() || gt_y.is_none()) {
        bail!("header has neither `… Ground Truth` nor `… Ground Truth_x`/`_y` columns");
    }
    let mut events = Vec::new();
    // (line, t in s) of the previous row.
    let mut prev: Option<(usize, f64)> = None;
    for (i, rec) in rdr.records().enumerate() {
        let rec = match rec {
            Ok(r) => r,
            Err(e) => bail!("{}: malformed CSV: {e}", error_at(text, &e, i + 1)),
        };
        let line = line_at(text, rec.position()).unwrap_or(i + 2);
        if rec.iter().all(|f| f.trim().is_empty()) {
            continue;
        }
        // A row cut short (a recording stopped mid-write) lacks whichever columns come
        // last, often the ground truth: say so, rather than blame one missing column. (The
        // cleaned files' rows carry one field more than their header, which is harmless.)
        if rec.len() < headers.len() {
            bail!(
                "line {line}: {} fields where the header has {} (a row cut short?)",
                rec.len(),
                headers.len()
            );
        }
        let num = |c: usize, what: &str| -> Result<f64> {
            let s = rec
                .get(c)
                .ok_or_else(|| anyhow!("line {line}: missing column `{what}`"))?;
            let v: f64 = s
                .trim()
                .parse()
                .map_err(|_| anyhow!("line {line}: `{what}` is not a number: {s:?}"))?;
            if !v.is_finite() {
                bail!("line {line}: `{what}` is not finite");
            }
            Ok(v)
        };
        let t = num(ts_col, &headers[ts_col])? / 1000.0;
        if let Some((pl, pt)) = prev {
            if t < pt {
                bail!(
                    "line {line}: `{}` goes back by {:.3} s from line {pl}'s (a corrupted time \
                     stamp?)",
                    headers[ts_col],
                    pt - t
                );
            }
            if t - pt > MAX_GAP_S {
                bail!(
                    "line {line}: `{}` jumps forward by {:.3} s from line {pl}'s (more than \
                     {MAX_GAP_S} s: a corrupted time stamp?)",
                    headers[ts_col],
                    t - pt
                );
            }
        }
        prev = Some((line, t));
        for ap in &aps {
            let vals = [
                num(ap.truth, &headers[ap.truth])?,
                num(ap.rtt, &headers[ap.rtt])?,
                num(ap.std, &headers[ap.std])?,
                num(ap.rss, &headers[ap.rss])?,
            ];
            if vals.iter().all(|v| *v == 0.0) {
                continue; // missing reading
            }
            if vals[2] < 0.0 {
                bail!("line {line}: `{}` is negative", headers[ap.std]);
            }
            events.push(Event {
                t,
                kind: EventKind::Range(RangeMeasurement {
                    anchor: ap.name.clone(),
                    distance_m: vals[1],
                    std_m: vals[2],
                    device: Some(device.clone()),
                }),
            });
        }
        if let [Some(ax), Some(ay), Some(az), Some(gx), Some(gy), Some(gz), Some(mx), Some(my), Some(mz)] =
            imu
        {
            events.push(Event {
                t,
                kind: EventKind::Accel([num(ax, "AccX")?, num(ay, "AccY")?, num(az, "AccZ")?]),
            });
            events.push(Event {
                t,
                kind: EventKind::Gyro([num(gx, "GyroX")?, num(gy, "GyroY")?, num(gz, "GyroZ")?]),
            });
            events.push(Event {
                t,
                kind: EventKind::Mag([num(mx, "MagX")?, num(my, "MagY")?, num(mz, "MagZ")?]),
            });
        }
        let (x, y) = match (gt_x, gt_y) {
            (Some(cx), Some(cy)) => (num(cx, "Ground Truth_x")?, num(cy, "Ground Truth_y")?),
            _ => {
                let c = gt_one.expect("checked above");
                let s = rec
                    .get(c)
                    .ok_or_else(|| anyhow!("line {line}: missing ground truth"))?;
                parse_point(s)
                    .ok_or_else(|| anyhow!("line {line}: ground truth {s:?} is not \"[x, y]\""))?
            }
        };
        events.push(Event {
            t,
            kind: EventKind::TruthPosition { x, y },
        });
    }
    if events.is_empty() {
        bail!("no data rows");
    }
    // Stable sort: rows are already in time order in the files seen, but be safe.
    events.sort_by(|a, b| a.t.total_cmp(&b.t));
    let t0 = events[0].t;
    for e in &mut events {
        e.t -= t0;
    }
    Ok((events, device))
}

/// Parses `"[x, y]"`.
fn parse_point(s: &str) -> Option<(f64, f64)> {
    let inner = s.trim().strip_prefix('[')?.strip_suffix(']')?;
    let mut it = inner.split(',').map(|p| p.trim().parse::<f64>());
    let x = it.next()?.ok()?;
    let y = it.next()?.ok()?;
    (it.next().is_none() && x.is_finite() && y.is_finite()).then_some((x, y))
}

/// Reads `AP_idx_*.csv` (BOM, empty first header cell; rows `APk,x,y` in metres) into a site.
/// AP heights are not given (true distances are 2D), so z = 0.
pub fn site_from_aps(text: &str, name: &str) -> Result<Site> {
    let mut rdr = csv::ReaderBuilder::new()
        .flexible(true)
        .from_reader(text.as_bytes());
    let headers: Vec<String> = rdr
        .headers()?
        .iter()
        .map(|h| h.trim_start_matches('\u{feff}').trim().to_lowercase())
        .collect();
    let xi = headers
        .iter()
        .position(|h| h == "x")
        .ok_or_else(|| anyhow!("AP file: no `x` column"))?;
    let yi = headers
        .iter()
        .position(|h| h == "y")
        .ok_or_else(|| anyhow!("AP file: no `y` column"))?;
    let mut anchors = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let rec = match rec {
            Ok(r) => r,
            Err(e) => bail!("AP file {}: malformed CSV: {e}", error_at(text, &e, i + 1)),
        };
        let line = line_at(text, rec.position()).unwrap_or(i + 2);
        let id = rec
            .get(0)
            .unwrap_or("")
            .trim()
            .trim_start_matches('\u{feff}')
            .to_string();
        if id.is_empty() {
            continue;
        }
        let f = |c: usize| -> Result<f64> {
            rec.get(c)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| anyhow!("AP file line {line}: column {} is not a number", c + 1))
        };
        anchors.push(Anchor {
            id,
            x: f(xi)?,
            y: f(yi)?,
            z: 0.0,
            bias_m: None,
            bias_by_device_m: BTreeMap::new(),
        });
    }
    let site = Site {
        name: name.to_string(),
        anchors,
        ..Site::default()
    };
    site.validate()?;
    Ok(site)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ONE_COLUMN: &str = "M1 Time Stamp (ms),AP1 True Distance (m),AP1 RTT Distance (m),AP1 RTT std (m),AP1 RSS (dBm),AP2 True Distance (m),AP2 RTT Distance (m),AP2 RTT std (m),AP2 RSS (dBm),AccX,AccY,AccZ,GyroX,GyroY,GyroZ,MagX,MagY,MagZ,Azimuth,Pitch,Roll,M1 Ground Truth\r\n\
0.0,5.0,6.1,0.1,-60,3.0,3.5,0.0,-50,0.1,0.2,9.8,0,0,0.01,20,-5,-40,1.0,0.1,0.0,\"[-2.4, -14.43]\"\r\n\
250.5,5.0,6.0,0.2,-61,0.0,0.0,0.0,0.0,0.1,0.2,9.8,0,0,0.01,20,-5,-40,1.0,0.1,0.0,\"[-2.5, -14.40]\"\r\n";

    #[test]
    fn imports_one_column_truth_crlf_missing_and_zero_std() {
        let (ev, dev) = import(ONE_COLUMN).unwrap();
        assert_eq!(dev, "M1");
        let ranges: Vec<_> = ev
            .iter()
            .filter_map(|e| match &e.kind {
                EventKind::Range(r) => Some((e.t, r.clone())),
                _ => None,
            })
            .collect();
        // Row 2 has AP2 all zero: missing, skipped. Row 1 AP2 has std 0: kept.
        assert_eq!(ranges.len(), 3);
        assert_eq!(ranges[1].1.std_m, 0.0);
        assert_eq!(ranges[1].1.device.as_deref(), Some("M1"));
        assert!((ranges[2].0 - 0.2505).abs() < 1e-12);
        let truth: Vec<_> = ev
            .iter()
            .filter(|e| matches!(e.kind, EventKind::TruthPosition { .. }))
            .collect();
        assert_eq!(
            truth[0].kind,
            EventKind::TruthPosition { x: -2.4, y: -14.43 }
        );
        assert_eq!(
            ev.iter()
                .filter(|e| matches!(e.kind, EventKind::Accel(_)))
                .count(),
            2
        );
    }

    #[test]
    fn imports_split_truth_columns() {
        let text = "M2 Time Stamp (ms),AP1 True Distance (m),AP1 RTT Distance (m),AP1 RTT std (m),AP1 RSS (dBm),M2 Ground Truth_x,M2 Ground Truth_y\n\
10,5.0,6.1,0.1,-60,1.5,2.5\n";
        let (ev, dev) = import(text).unwrap();
        assert_eq!(dev, "M2");
        assert!(ev
            .iter()
            .any(|e| e.kind == EventKind::TruthPosition { x: 1.5, y: 2.5 }));
    }

    #[test]
    fn errors_name_the_line() {
        let bad = ONE_COLUMN.replace("250.5,5.0,6.0", "250.5,5.0,abc");
        let e = import(&bad).unwrap_err().to_string();
        assert!(
            e.contains("line 3") && e.contains("AP1 RTT Distance"),
            "{e}"
        );
        let bad = ONE_COLUMN.replace("\"[-2.5, -14.40]\"", "\"[-2.5]\"");
        assert!(import(&bad).unwrap_err().to_string().contains("line 3"));
    }

    /// A row cut off after its IMU columns is named as cut short (it was "missing ground
    /// truth", which sent the reader to look for a truth column).
    #[test]
    fn a_row_cut_short_is_named_as_such() {
        let cut = ONE_COLUMN.replace(",1.0,0.1,0.0,\"[-2.5, -14.40]\"", "");
        let e = import(&cut).unwrap_err().to_string();
        assert_eq!(
            e, "line 3: 18 fields where the header has 22 (a row cut short?)",
            "{e}"
        );
    }

    #[test]
    fn errors_name_the_file_line_after_blank_lines() {
        // Two blank lines before the data rows: the bad field is on file line 5 (the
        // reader skips blank lines, so the record's index would say line 3).
        let mut lines: Vec<&str> = ONE_COLUMN.split("\r\n").collect();
        lines.insert(1, "");
        lines.insert(1, "");
        let bad = lines.join("\r\n").replace("250.5,5.0,6.0", "250.5,5.0,abc");
        let e = import(&bad).unwrap_err().to_string();
        assert!(
            e.contains("line 5") && e.contains("AP1 RTT Distance"),
            "{e}"
        );
        // LF endings count the same.
        let e = import(&bad.replace("\r\n", "\n")).unwrap_err().to_string();
        assert!(e.contains("line 5"), "{e}");
        // The AP file the same way: the bad row is file line 4.
        let e = site_from_aps("\u{feff},x,y\r\n\r\nAP1,-14.44,-11.03\r\nAP3,zz,0\r\n", "c")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 4"), "{e}");
    }

    #[test]
    fn a_missing_imu_column_is_an_error_naming_it() {
        let bad = ONE_COLUMN.replacen("AccX", "AccelX", 1);
        let e = import(&bad).unwrap_err().to_string();
        assert!(e.contains("`AccX`"), "{e}");
    }

    #[test]
    fn clock_jumps_are_errors_naming_the_line() {
        let jump = ONE_COLUMN.replace("\r\n250.5,", "\r\n1e15,");
        let e = import(&jump).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("jumps forward"), "{e}");
        let back = ONE_COLUMN.replace("\r\n0.0,", "\r\n900.0,");
        let e = import(&back).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("goes back"), "{e}");
    }

    #[test]
    fn reads_ap_file_with_bom() {
        let s = site_from_aps(
            "\u{feff},x,y\r\nAP1,-14.44,-11.03\r\nAP3,0,0\r\n",
            "canteen",
        )
        .unwrap();
        assert_eq!(s.anchors.len(), 2);
        assert_eq!(s.anchors[0].id, "AP1");
        assert_eq!(s.anchors[0].x, -14.44);
    }
}
