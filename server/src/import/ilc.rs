//! Microsoft Indoor Location Competition 2.0 path files (`path_data_files/*.txt`).
//!
//! Source format (github.com/location-competition/indoor-location-competition-20, MIT):
//! tab-separated, one event a line, `unix_ms  TYPE  values...`:
//! - `TYPE_ACCELEROMETER x y z accuracy` (m/s², with gravity) → `accel`
//! - `TYPE_GYROSCOPE x y z accuracy` (rad/s) → `gyro`
//! - `TYPE_MAGNETIC_FIELD x y z accuracy` (µT) → `mag`
//! - `TYPE_ROTATION_VECTOR x y z accuracy` → `orientation` `[x, y, z, w]`; the 4th value is
//!   Android's accuracy, *not* w, so w = √max(0, 1 − x² − y² − z²) and the result is
//!   normalised.
//! - `TYPE_WAYPOINT x y` (metres, floor frame) → `truth` position.
//!
//! Everything else is skipped: `*_UNCALIBRATED`, `TYPE_WIFI`, `TYPE_BEACON`, `TYPE_BLUE`,
//! `TYPE_BLU4`, `TYPE_DIST1/2`, `*ACCURACY_CHANGED`, `#` header lines, the `# endTime`
//! footer, blank lines and any other type. Hundreds of lines go back in time (waypoints are
//! appended late, by up to ~2 s), so events are sorted by time (stable) and `t` is seconds
//! since the earliest kept event. After sorting, a gap of more than [`MAX_GAP_S`] between
//! two kept events (the files' largest is 0.27 s) is a corrupted time and an error naming
//! both lines, as is a file with no kept event at all.

use std::path::Path;

use anyhow::{anyhow, bail, Context};
use tofu_core::site::{Floorplan, Frame};
use tofu_core::{Event, EventKind, Site};

/// Largest gap between consecutive kept events (in time order) accepted, s.
pub const MAX_GAP_S: f64 = 60.0;

/// Parses the numeric field `idx` of a split line; errors name the line and field.
fn num(fields: &[&str], idx: usize, line_no: usize, what: &str) -> anyhow::Result<f64> {
    let s = fields
        .get(idx)
        .map(|s| s.trim())
        .filter(|s| !s.is_empty())
        .ok_or_else(|| anyhow!("line {line_no}: {what}: missing field {}", idx + 1))?;
    let v: f64 = s
        .parse()
        .map_err(|_| anyhow!("line {line_no}: {what}: `{s}` is not a number"))?;
    if !v.is_finite() {
        bail!("line {line_no}: {what}: `{s}` is not finite");
    }
    Ok(v)
}

fn vec3(fields: &[&str], line_no: usize, what: &str) -> anyhow::Result<[f64; 3]> {
    Ok([
        num(fields, 2, line_no, what)?,
        num(fields, 3, line_no, what)?,
        num(fields, 4, line_no, what)?,
    ])
}

/// Android rotation vector (x, y, z) = sin(θ/2)·axis → unit quaternion `[x, y, z, w]` with
/// w = cos(θ/2) = √max(0, 1 − x² − y² − z²) (Android `SensorManager.getQuaternionFromVector`).
///
/// Within the unit ball the quaternion is unit up to rounding, and x, y, z are kept as the
/// file gives them: dividing by a norm of 1 ± 1 ulp printed `0.32156545000000003` for the
/// file's `0.32156545`. Only an over-unit vector (w = 0) is scaled back to the unit sphere.
pub fn quat_from_rotation_vector(x: f64, y: f64, z: f64) -> [f64; 4] {
    let s = x * x + y * y + z * z;
    if s <= 1.0 {
        return [x, y, z, (1.0 - s).sqrt()];
    }
    let n = s.sqrt();
    if n.is_finite() {
        [x / n, y / n, z / n, 0.0]
    } else {
        [0.0, 0.0, 0.0, 1.0]
    }
}

/// Imports one ILC 2.0 path file into trace events ordered by `t` (s since the earliest kept
/// event). A kept line whose time or values do not parse is an error naming its line number.
///
/// # Errors
/// Also when no line is kept (an empty file, or only skipped types), and when two kept
/// events in time order are more than [`MAX_GAP_S`] apart (naming both lines): a time of
/// ±i64::MAX ms is an error, never a wrapped subtraction.
pub fn import(text: &str) -> anyhow::Result<Vec<tofu_core::Event>> {
    // (unix_ms, line, kind) in file order; sorted stably afterwards.
    let mut raw: Vec<(i64, usize, EventKind)> = Vec::new();
    let (mut lines, mut skipped) = (0usize, 0usize);
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = line.trim_end_matches('\r');
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        lines += 1;
        let fields: Vec<&str> = line.split('\t').collect();
        let Some(kind_name) = fields.get(1).map(|s| s.trim()) else {
            bail!("line {line_no}: expected `unix_ms<TAB>TYPE...`, found no tab");
        };
        let kind = match kind_name {
            "TYPE_ACCELEROMETER" => EventKind::Accel(vec3(&fields, line_no, kind_name)?),
            "TYPE_GYROSCOPE" => EventKind::Gyro(vec3(&fields, line_no, kind_name)?),
            "TYPE_MAGNETIC_FIELD" => EventKind::Mag(vec3(&fields, line_no, kind_name)?),
            "TYPE_ROTATION_VECTOR" => {
                let [x, y, z] = vec3(&fields, line_no, kind_name)?;
                if x * x + y * y + z * z > 1.0 + 1e-3 {
                    bail!("line {line_no}: {kind_name}: |(x, y, z)| > 1, not a rotation vector");
                }
                EventKind::Orientation(quat_from_rotation_vector(x, y, z))
            }
            "TYPE_WAYPOINT" => EventKind::TruthPosition {
                x: num(&fields, 2, line_no, kind_name)?,
                y: num(&fields, 3, line_no, kind_name)?,
            },
            _ => {
                skipped += 1;
                continue;
            }
        };
        let ts = fields[0].trim();
        let unix_ms: i64 = ts
            .parse()
            .map_err(|_| anyhow!("line {line_no}: time `{ts}` is not an integer of ms"))?;
        raw.push((unix_ms, line_no, kind));
    }
    if raw.is_empty() {
        bail!(
            "no accelerometer, gyroscope, magnetometer, rotation vector or waypoint line \
             ({lines} data lines, {skipped} of other types skipped): nothing to import"
        );
    }
    // Stable sort: lines with equal times keep their file order.
    raw.sort_by_key(|(ms, _, _)| *ms);
    let max_gap_ms = (MAX_GAP_S * 1000.0) as i64;
    for w in raw.windows(2) {
        let ((a, la, _), (b, lb, _)) = (&w[0], &w[1]);
        // checked: times of ±i64::MAX ms must not wrap.
        let gap = b.checked_sub(*a);
        if gap.is_none_or(|g| g > max_gap_ms) {
            bail!(
                "line {lb}: time {b} ms is {} after line {la}'s {a} ms (more than \
                 {MAX_GAP_S} s between two events in time order: a corrupted time?)",
                gap.map_or("too far".to_string(), |g| format!(
                    "{:.3} s",
                    g as f64 / 1000.0
                )),
            );
        }
    }
    let t0 = raw[0].0;
    raw.into_iter()
        .map(|(ms, line_no, kind)| {
            // Cannot overflow after the gap check (the span is at most MAX_GAP_S per event),
            // checked all the same.
            let d = ms
                .checked_sub(t0)
                .ok_or_else(|| anyhow!("line {line_no}: time {ms} ms out of range"))?;
            Ok(Event {
                t: d as f64 / 1000.0,
                kind,
            })
        })
        .collect()
}

/// The site of the floor a path file belongs to (`<floor>/path_data_files/<walk>.txt`):
/// named after the floor directory, frame rotation 0 (the floor plan is north-up) and
/// declination 0 (not published), no anchors, floor plan `floor_image.png` with origin (0, 0)
/// and the size of `<floor>/floor_info.json` (`map_info.width/height`, metres).
///
/// The floor plan's `image` is the **absolute** path of `<floor>/floor_image.png`
/// (canonicalised): the caller who writes the site file elsewhere should make it relative
/// to where it writes it.
pub fn site_for(path_file: &std::path::Path) -> anyhow::Result<tofu_core::Site> {
    let floor_dir: &Path = path_file.parent().and_then(|p| p.parent()).ok_or_else(|| {
        anyhow!(
            "{}: not inside <floor>/path_data_files/",
            path_file.display()
        )
    })?;
    let floor_dir = if floor_dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        floor_dir
    };
    let floor_dir = floor_dir
        .canonicalize()
        .with_context(|| format!("floor directory of {}", path_file.display()))?;
    let info_path = floor_dir.join("floor_info.json");
    let info_text = std::fs::read_to_string(&info_path)
        .with_context(|| format!("reading {}", info_path.display()))?;
    let info: serde_json::Value = serde_json::from_str(&info_text)
        .with_context(|| format!("{}: not JSON", info_path.display()))?;
    let dim = |key: &str| -> anyhow::Result<f64> {
        let v = info["map_info"][key].as_f64().ok_or_else(|| {
            anyhow!(
                "{}: `map_info.{key}` missing or not a number",
                info_path.display()
            )
        })?;
        if !(v.is_finite() && v > 0.0) {
            bail!(
                "{}: `map_info.{key}` = {v} must be positive",
                info_path.display()
            );
        }
        Ok(v)
    };
    let (width_m, height_m) = (dim("width")?, dim("height")?);
    let name = floor_dir
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let site = Site {
        name,
        frame: Frame {
            rotation_deg: 0.0,
            declination_deg: 0.0,
        },
        anchors: Vec::new(),
        tof: Default::default(),
        gait: Default::default(),
        floorplan: Some(Floorplan {
            image: floor_dir
                .join("floor_image.png")
                .to_string_lossy()
                .into_owned(),
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            width_m,
            height_m,
        }),
        dead_reckoning: None,
    };
    site.validate()?;
    Ok(site)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kinds(evs: &[Event]) -> Vec<&'static str> {
        evs.iter()
            .map(|e| match e.kind {
                EventKind::Accel(_) => "accel",
                EventKind::Gyro(_) => "gyro",
                EventKind::Mag(_) => "mag",
                EventKind::Orientation(_) => "orientation",
                EventKind::TruthPosition { .. } => "truth",
                _ => "other",
            })
            .collect()
    }

    #[test]
    fn keeps_sensor_and_waypoint_lines_and_skips_the_rest() {
        let text = "#\tstartTime:1000\n\
            #\tSiteID:x\tSiteName:y\n\
            1000\tTYPE_WAYPOINT\t81.3\t93.3\n\
            1001\tTYPE_SENSOR_MAGNETIC_FIELD_ACCURACY_CHANGED\t3\n\
            1002\tTYPE_ACCELEROMETER\t-0.85\t1.82\t9.82\t2\n\
            1002\tTYPE_MAGNETIC_FIELD\t29.7\t6.4\t-30.0\t3\n\
            1002\tTYPE_GYROSCOPE\t-0.39\t-0.07\t0.09\t3\n\
            1002\tTYPE_ROTATION_VECTOR\t0.06\t0.08\t0.57\t3\n\
            1002\tTYPE_MAGNETIC_FIELD_UNCALIBRATED\t-18\t-74\t-322\t-47\t-81\t-292\t3\n\
            1002\tTYPE_GYROSCOPE_UNCALIBRATED\t-0.35\t0.0\t0.05\t0\t0\t0\t3\n\
            1002\tTYPE_ACCELEROMETER_UNCALIBRATED\t-1\t2\t9\t0\t0\t0\t3\n\
            1003\tTYPE_WIFI\t\ta8:0c:ca:03:9d:d7\t-49\t2422\t1000\n\
            1003\tTYPE_BEACON\tUUID\t0\t0\t-56\t-93\t45.0\tE0:78\t1003\n\
            1003\tTYPE_BLUE\t\t16:E5:41:F6:CC:67\t-95\n\
            1003\tTYPE_BLU4\t25000\t11257\t-95\n\
            1003\tTYPE_DIST1\t19.3\t8.2\t-5.5\n\
            1003\tTYPE_DIST2\t1.2\t0.8\t1.0\n\
            \n\
            #\tendTime:1004\n";
        let evs = import(text).unwrap();
        assert_eq!(
            kinds(&evs),
            ["truth", "accel", "mag", "gyro", "orientation"]
        );
        assert_eq!(evs[0].t, 0.0);
        assert_eq!(evs[1].t, 0.002);
        assert_eq!(evs[1].kind, EventKind::Accel([-0.85, 1.82, 9.82]));
        assert_eq!(evs[0].kind, EventKind::TruthPosition { x: 81.3, y: 93.3 });
    }

    #[test]
    fn rotation_vector_fourth_value_is_accuracy_not_w() {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let evs = import(&format!("5\tTYPE_ROTATION_VECTOR\t0\t0\t{s}\t3\n")).unwrap();
        let EventKind::Orientation(q) = evs[0].kind else {
            panic!("{:?}", evs[0])
        };
        assert!((q[2] - s).abs() < 1e-12);
        assert!((q[3] - s).abs() < 1e-9, "w from the unit norm: {q:?}");
        // The file's digits are kept (the normalisation printed 0.32156545000000003).
        let evs =
            import("5\tTYPE_ROTATION_VECTOR\t0.0033697616\t0.058557022\t0.32156545\t3\n").unwrap();
        let EventKind::Orientation(q) = evs[0].kind else {
            panic!("{:?}", evs[0])
        };
        assert_eq!(q[..3], [0.0033697616, 0.058557022, 0.32156545]);
        // Slightly over-unit vectors (sensor rounding) give w = 0 and a unit quaternion.
        let q = quat_from_rotation_vector(0.6, 0.0, 0.8000001);
        assert_eq!(q[3], 0.0);
        assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn sorts_lines_that_go_back_in_time_stably() {
        let text = "2000\tTYPE_ACCELEROMETER\t1\t0\t0\t3\n\
            2020\tTYPE_ACCELEROMETER\t2\t0\t0\t3\n\
            2020\tTYPE_GYROSCOPE\t3\t0\t0\t3\n\
            1500\tTYPE_WAYPOINT\t1\t2\n\
            2040\tTYPE_ACCELEROMETER\t4\t0\t0\t3\n";
        let evs = import(text).unwrap();
        assert_eq!(kinds(&evs), ["truth", "accel", "accel", "gyro", "accel"]);
        let ts: Vec<f64> = evs.iter().map(|e| e.t).collect();
        assert_eq!(ts, [0.0, 0.5, 0.52, 0.52, 0.54]);
        assert_eq!(evs[2].kind, EventKind::Accel([2.0, 0.0, 0.0]));
    }

    #[test]
    fn errors_name_the_line() {
        let e = import("1\tTYPE_ACCELEROMETER\t1\t2\t3\t3\n2\tTYPE_GYROSCOPE\t1\tx\t3\t3\n")
            .unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        let e = import("#\th\n1\tTYPE_MAGNETIC_FIELD\t1\t2\n").unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        let e = import("abc\tTYPE_WAYPOINT\t1\t2\n").unwrap_err();
        assert!(e.to_string().contains("line 1"), "{e}");
        let e = import("1\tTYPE_ROTATION_VECTOR\t1\t1\t1\t3\n").unwrap_err();
        assert!(e.to_string().contains("line 1"), "{e}");
        let e = import("no tabs here\n").unwrap_err();
        assert!(e.to_string().contains("line 1"), "{e}");
        // Skipped types are not parsed, so their odd fields are no error.
        assert_eq!(
            import("1\tTYPE_WIFI\t\t\t\t\t\n2\tTYPE_WAYPOINT\t1\t2\n")
                .unwrap()
                .len(),
            1
        );
    }

    #[test]
    fn a_file_with_nothing_to_import_is_an_error() {
        for text in [
            "",
            "#\tstartTime:1\n\n",
            "1\tTYPE_WIFI\t\t\t\t\t\n#\tendTime:2\n",
        ] {
            let e = import(text).unwrap_err().to_string();
            assert!(e.contains("nothing to import"), "{text:?}: {e}");
        }
    }

    #[test]
    fn extreme_times_are_an_error_not_a_wrapped_trace() {
        let text = format!(
            "{}\tTYPE_ACCELEROMETER\t1\t0\t0\t3\n{}\tTYPE_ACCELEROMETER\t2\t0\t0\t3\n",
            i64::MAX,
            -i64::MAX
        );
        let e = import(&text).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("line 2"), "{e}");
        // A single corrupted time in a walk names its line.
        let text = "1000\tTYPE_ACCELEROMETER\t1\t0\t0\t3\n\
            1020\tTYPE_ACCELEROMETER\t1\t0\t0\t3\n\
            99999999999\tTYPE_ACCELEROMETER\t1\t0\t0\t3\n\
            1040\tTYPE_ACCELEROMETER\t1\t0\t0\t3\n";
        let e = import(text).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("corrupted"), "{e}");
    }

    #[test]
    fn site_from_floor_info() {
        let dir = std::env::temp_dir().join(format!("tofu-ilc-site-{}", std::process::id()));
        let floor = dir.join("site9-F2");
        std::fs::create_dir_all(floor.join("path_data_files")).unwrap();
        std::fs::write(
            floor.join("floor_info.json"),
            r#"{"map_info":{"height":17.5,"width":23.25}}"#,
        )
        .unwrap();
        let site = site_for(&floor.join("path_data_files").join("w.txt")).unwrap();
        assert_eq!(site.name, "site9-F2");
        let fp = site.floorplan.unwrap();
        assert_eq!(
            (fp.width_m, fp.height_m, fp.origin_x_m, fp.origin_y_m),
            (23.25, 17.5, 0.0, 0.0)
        );
        assert!(Path::new(&fp.image).is_absolute() && fp.image.ends_with("floor_image.png"));
        std::fs::write(
            floor.join("floor_info.json"),
            r#"{"map_info":{"height":17.5}}"#,
        )
        .unwrap();
        let e = site_for(&floor.join("path_data_files").join("w.txt")).unwrap_err();
        assert!(e.to_string().contains("map_info.width"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
