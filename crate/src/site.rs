//! The site file (JSON), a stable interface (`DESIGN.md`, "Site file").
//!
//! `tof`, `gait`, `floorplan` and anchor `z` are optional; the defaults are the thesis's
//! values. Unknown fields are ignored so that newer tools can extend the file.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::CoreError;

/// A venue: its frame, anchors and calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Site {
    /// Human-readable name.
    #[serde(default)]
    pub name: String,
    /// How the site frame relates to geographic north.
    #[serde(default)]
    pub frame: Frame,
    /// Fixed Wi-Fi anchors (access points); required (`[]` for none), so that a file that
    /// is not a site is not read as the thesis's default one.
    pub anchors: Vec<Anchor>,
    /// Raw ToF calibration (thesis §1.2).
    #[serde(default)]
    pub tof: TofCalibration,
    /// Gait profile: step size from step frequency (thesis eq. 3.1-3.3).
    #[serde(default)]
    pub gait: GaitParams,
    /// Floor plan image placement, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floorplan: Option<Floorplan>,
    /// How far the calibrated dead reckoning is still off on a walk, as `tofu calibrate
    /// gait` measured it (absent: the tracker's defaults).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dead_reckoning: Option<DeadReckoningSpread>,
}

/// The walk-to-walk spread of the dead reckoning left after a gait calibration: what the
/// tracker's stride-scale and heading-bias states start from (their prior 1-sigma).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DeadReckoningSpread {
    /// 1-sigma of a walk's stride scale against the profile (1): the distance-weighted RMS
    /// of (known distance ÷ profile distance − 1) over the calibration walks.
    pub stride_scale_std: f64,
    /// 1-sigma of a walk's mean heading offset after the site offset is removed, degrees:
    /// the step-weighted RMS over the calibration walks.
    pub heading_bias_std_deg: f64,
    /// Calibration walks the spread was measured on.
    pub walks: usize,
}

/// Site frame: metres, x to the right and y up on the floor plan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Bearing (clockwise from true north) of the site's +y axis, degrees.
    #[serde(default)]
    pub rotation_deg: f64,
    /// Magnetic declination, east-positive, degrees (1.8° at Thun, thesis §2.3.1).
    /// `tofu calibrate gait` may fold a measured site heading offset into it.
    #[serde(default)]
    pub declination_deg: f64,
}

impl Default for Frame {
    fn default() -> Self {
        Self {
            rotation_deg: 0.0,
            declination_deg: 0.0,
        }
    }
}

impl Frame {
    /// Converts a magnetic bearing (rad, clockwise from magnetic north) to a site bearing:
    /// psi_site = psi_magnetic + declination − rotation (DESIGN.md, "Coordinates and units").
    pub fn site_bearing_rad(&self, psi_magnetic_rad: f64) -> f64 {
        crate::angle::wrap_pi(
            psi_magnetic_rad + (self.declination_deg - self.rotation_deg).to_radians(),
        )
    }
}

/// A fixed anchor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Anchor {
    /// Identifier used in `tof` and `range` events.
    pub id: String,
    /// Site x, m.
    pub x: f64,
    /// Site y, m.
    pub y: f64,
    /// Height, m (0 when unknown: ranges are then treated as 2D).
    #[serde(default)]
    pub z: f64,
    /// Range offset for every device, m (measured − true), subtracted from ranges.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bias_m: Option<f64>,
    /// Range offset per device id, m; overrides `bias_m` for that device.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub bias_by_device_m: BTreeMap<String, f64>,
}

impl Anchor {
    /// Range bias for `device` (m): per device, else per anchor, else 0.
    pub fn bias_for(&self, device: Option<&str>) -> f64 {
        device
            .and_then(|d| self.bias_by_device_m.get(d).copied())
            .or(self.bias_m)
            .unwrap_or(0.0)
    }

    /// Whether the site file has a range bias for `device` (per device or per anchor): a
    /// calibrated bias. Without one, the filter estimates the bias as a state
    /// (`filter::ekf`, range biases).
    pub fn has_bias_for(&self, device: Option<&str>) -> bool {
        self.bias_m.is_some() || device.is_some_and(|d| self.bias_by_device_m.contains_key(d))
    }
}

/// Raw ToF calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TofCalibration {
    /// Chipset clock, Hz (88 MHz, Broadcom 4318, thesis §1.2.2).
    #[serde(default = "default_clock_hz")]
    pub clock_hz: f64,
    /// Zero-distance round trip per PHY rate in cycles, keyed by rate in Mb/s as a string
    /// ("1", "2", "5.5", "11"; thesis Table 1.1).
    #[serde(default = "default_ref0")]
    pub ref0_cycles: BTreeMap<String, f64>,
    /// Multipath percentile model of eq. 1.5.
    #[serde(default)]
    pub percentile_model: PercentileModel,
}

fn default_clock_hz() -> f64 {
    88e6
}

fn default_ref0() -> BTreeMap<String, f64> {
    // Thesis Table 1.1, cycles.
    [
        ("1", 27908.0),
        ("2", 22994.0),
        ("5.5", 19932.0),
        ("11", 19040.0),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

impl Default for TofCalibration {
    fn default() -> Self {
        Self {
            clock_hz: default_clock_hz(),
            ref0_cycles: default_ref0(),
            percentile_model: PercentileModel::default(),
        }
    }
}

impl TofCalibration {
    /// ref0 for a PHY rate, cycles, if the site knows that rate.
    pub fn ref0_for(&self, rate_mbps: f64) -> Option<f64> {
        self.ref0_cycles.get(&rate_key(rate_mbps)).copied()
    }

    /// Metres per clock cycle of round trip: c / (2·clock_hz) (eq. 1.4) = 1.70337 m at 88 MHz.
    pub fn metres_per_cycle(&self) -> f64 {
        SPEED_OF_LIGHT_MPS / (2.0 * self.clock_hz)
    }
}

/// Speed of light in vacuum, m/s (exact, SI).
pub const SPEED_OF_LIGHT_MPS: f64 = 299_792_458.0;

/// The key a PHY rate has in `ref0_cycles`: "1", "2", "5.5", "11".
pub fn rate_key(rate_mbps: f64) -> String {
    if rate_mbps.fract() == 0.0 {
        format!("{}", rate_mbps as i64)
    } else {
        format!("{rate_mbps}")
    }
}

/// True when `key` is how `rate_key` writes a positive rate: digits, no leading zero
/// (except "0.5"), and a fraction, if any, that does not end in 0 ("11", "5.5"; not "11.0").
/// Plain byte checks: parsing a float would pull the float parser into the phone's wasm
/// build (≈ 16 KB) for this one check.
fn is_rate_key(key: &str) -> bool {
    let (int, frac) = key.split_once('.').unwrap_or((key, ""));
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let int_ok = digits(int) && (int == "0" || !int.starts_with('0'));
    let frac_ok = if key.contains('.') {
        digits(frac) && !frac.ends_with('0')
    } else {
        int != "0"
    };
    int_ok && frac_ok
}

/// Multipath percentile model: median ToF y = intercept + slope·x, x the optimal
/// percentile (thesis eq. 1.5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PercentileModel {
    /// Cycles.
    pub intercept: f64,
    /// Cycles per unit percentile.
    pub slope: f64,
}

impl Default for PercentileModel {
    fn default() -> Self {
        // Thesis eq. 1.5.
        Self {
            intercept: -0.341668,
            slope: 21.384868,
        }
    }
}

/// Gait profile: step size (m) = slope·f + intercept, f in steps/s (thesis eq. 3.1-3.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaitParams {
    /// m per (step/s).
    pub slope: f64,
    /// m.
    pub intercept: f64,
}

impl Default for GaitParams {
    fn default() -> Self {
        // Thesis eq. 3.3.
        Self {
            slope: 0.5254,
            intercept: -0.0967,
        }
    }
}

/// Where the floor plan image sits in the site frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Floorplan {
    /// Image path, relative to the site file.
    pub image: String,
    /// Site x of the image's lower-left corner, m.
    pub origin_x_m: f64,
    /// Site y of the image's lower-left corner, m.
    pub origin_y_m: f64,
    /// Image width, m.
    pub width_m: f64,
    /// Image height, m.
    pub height_m: f64,
}

/// Largest anchor or floor-plan coordinate accepted, m (100 km: no building is larger, and
/// a value beyond it is a unit or typing error, not a venue).
pub const MAX_SITE_COORD_M: f64 = 1e5;
/// Largest anchor height accepted, m.
pub const MAX_ANCHOR_HEIGHT_M: f64 = 1e3;
/// Largest range bias accepted, m (real RTT biases are a few metres).
pub const MAX_RANGE_BIAS_M: f64 = 100.0;
/// Chipset clocks accepted, Hz (the thesis's is 88 MHz).
pub const CLOCK_HZ_RANGE: (f64, f64) = (1e6, 1e11);
/// Largest |slope| (m per step/s) and |intercept| (m) of a gait profile accepted.
pub const MAX_GAIT_COEFF: f64 = 5.0;
/// Strides a site's gait profile must give at the cadences of
/// `calibrate::gait::PLAUSIBLE_CADENCES_HZ`, m.
pub const SITE_STRIDE_RANGE_M: (f64, f64) = (0.1, 2.5);
/// Largest |rotation| or |declination| accepted, degrees.
pub const MAX_FRAME_DEG: f64 = 360.0;
/// Largest ref0 accepted, cycles.
pub const MAX_REF0_CYCLES: f64 = 1e9;

/// The thesis defaults and no anchors (what a site file of `{"anchors": []}` gives).
impl Default for Site {
    fn default() -> Self {
        Self {
            name: String::new(),
            frame: Frame::default(),
            anchors: Vec::new(),
            tof: TofCalibration::default(),
            gait: GaitParams::default(),
            floorplan: None,
            dead_reckoning: None,
        }
    }
}

impl Site {
    /// Reads and validates a site file. The file must be a JSON object with an `anchors`
    /// list (`[]` for a site without anchors); everything else has a default (DESIGN.md:
    /// `tof`, `gait`, `floorplan` and anchor `z` are optional; a missing `name` is empty and
    /// a missing `frame` is rotation 0, declination 0). So `[]`, `{}` or any JSON that is
    /// not a site is an error naming what is missing, not the thesis's default site.
    pub fn from_json(text: &str) -> Result<Self, CoreError> {
        // A byte-order mark (Windows editors write one) is skipped, as in traces.
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        // serde would read a JSON array as the struct's fields in order; a site file is an
        // object. (Checked on the text: a `serde_json::Value` pass costs the wasm build 5 KB.)
        if !text.trim_start().starts_with('{') {
            return Err(CoreError::SiteJson(
                "must be a JSON object (name, frame, anchors, ...)".into(),
            ));
        }
        // `anchors` has no default, so `{}` fails naming it.
        let site: Site =
            serde_json::from_str(text).map_err(|e| CoreError::SiteJson(e.to_string()))?;
        site.validate()?;
        Ok(site)
    }

    /// Pretty JSON for writing back to disk.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks every number is finite and plausible (the bounds above: a clock of 1e-300 Hz
    /// or an anchor at x = 1e308 m is an error, not a venue) and every anchor id is unique.
    /// Errors name the field.
    pub fn validate(&self) -> Result<(), CoreError> {
        let bad = |field: String, message: &str| {
            Err(CoreError::SiteField {
                field,
                message: message.to_string(),
            })
        };
        // (field, value, largest magnitude, what it is).
        let mut bounded: Vec<(String, f64, f64, &str)> = vec![
            (
                "frame.rotation_deg".into(),
                self.frame.rotation_deg,
                MAX_FRAME_DEG,
                "degrees",
            ),
            (
                "frame.declination_deg".into(),
                self.frame.declination_deg,
                MAX_FRAME_DEG,
                "degrees",
            ),
            (
                "gait.slope".into(),
                self.gait.slope,
                MAX_GAIT_COEFF,
                "m per step/s",
            ),
            (
                "gait.intercept".into(),
                self.gait.intercept,
                MAX_GAIT_COEFF,
                "m",
            ),
            (
                "tof.percentile_model.intercept".into(),
                self.tof.percentile_model.intercept,
                f64::MAX,
                "cycles",
            ),
            (
                "tof.percentile_model.slope".into(),
                self.tof.percentile_model.slope,
                f64::MAX,
                "cycles",
            ),
        ];
        if let Some(fp) = &self.floorplan {
            for (f, v) in [
                ("origin_x_m", fp.origin_x_m),
                ("origin_y_m", fp.origin_y_m),
                ("width_m", fp.width_m),
                ("height_m", fp.height_m),
            ] {
                bounded.push((format!("floorplan.{f}"), v, MAX_SITE_COORD_M, "m"));
            }
        }
        for (i, a) in self.anchors.iter().enumerate() {
            bounded.push((format!("anchors[{i}].x"), a.x, MAX_SITE_COORD_M, "m"));
            bounded.push((format!("anchors[{i}].y"), a.y, MAX_SITE_COORD_M, "m"));
            bounded.push((format!("anchors[{i}].z"), a.z, MAX_ANCHOR_HEIGHT_M, "m"));
            if let Some(b) = a.bias_m {
                bounded.push((format!("anchors[{i}].bias_m"), b, MAX_RANGE_BIAS_M, "m"));
            }
            for (d, b) in &a.bias_by_device_m {
                bounded.push((
                    format!("anchors[{i}].bias_by_device_m.{d}"),
                    *b,
                    MAX_RANGE_BIAS_M,
                    "m",
                ));
            }
        }
        for (field, v, max, unit) in bounded {
            if !v.is_finite() {
                return bad(field, "not a finite number");
            }
            if v.abs() > max {
                return bad(
                    field,
                    &format!("{v:?} is implausible: must be within ±{max} {unit}"),
                );
            }
        }
        // A profile is a person's: at walking cadences its stride is a positive length of
        // the order of a metre (looser than a fit's plausible 0.3–1.2 m: a site may be for
        // a child or a runner). A negative slope passed the bounds above and gave every step
        // a length of 0 m (the step model clamps), a distance of 0 without a word.
        if crate::calibrate::gait::stride_outside(&self.gait, SITE_STRIDE_RANGE_M).is_some() {
            return bad(
                "gait".into(),
                "implausible: its stride at 1.6 or 2.2 steps/s is outside 0.1–2.5 m",
            );
        }
        let clock = self.tof.clock_hz;
        if !(CLOCK_HZ_RANGE.0..=CLOCK_HZ_RANGE.1).contains(&clock) {
            return bad(
                "tof.clock_hz".into(),
                &format!("{clock:?} is implausible: must be a chipset clock from 1 MHz to 100 GHz"),
            );
        }
        for (rate, v) in &self.tof.ref0_cycles {
            // Echoes find their reference by `rate_key`: a key written otherwise ("11.0")
            // would silently match no echo.
            if !is_rate_key(rate) {
                return bad(
                    format!("tof.ref0_cycles.{rate}"),
                    "the key must be a PHY rate in Mb/s as written by rate_key: \"1\", \"5.5\", \"11\" (no trailing .0, no leading zero)",
                );
            }
            if !(0.0..=MAX_REF0_CYCLES).contains(v) {
                return bad(
                    format!("tof.ref0_cycles.{rate}"),
                    &format!("{v:?} is implausible: must be 0 to {MAX_REF0_CYCLES} cycles"),
                );
            }
        }
        if let Some(fp) = &self.floorplan {
            if !(fp.width_m > 0.0 && fp.height_m > 0.0) {
                return bad("floorplan".into(), "width_m and height_m must be positive");
            }
        }
        if let Some(d) = &self.dead_reckoning {
            if !(d.stride_scale_std > 0.0 && d.stride_scale_std <= 1.0) {
                return bad(
                    "dead_reckoning.stride_scale_std".into(),
                    "must be in (0, 1]",
                );
            }
            if !(d.heading_bias_std_deg > 0.0 && d.heading_bias_std_deg <= 90.0) {
                return bad(
                    "dead_reckoning.heading_bias_std_deg".into(),
                    "must be in (0, 90] degrees",
                );
            }
        }
        for (i, a) in self.anchors.iter().enumerate() {
            if a.id.is_empty() {
                return bad(format!("anchors[{i}].id"), "empty");
            }
            if self.anchors[..i].iter().any(|b| b.id == a.id) {
                return bad(format!("anchors[{i}].id"), "duplicate anchor id");
            }
        }
        Ok(())
    }

    /// The anchor with this id.
    pub fn anchor(&self, id: &str) -> Option<&Anchor> {
        self.anchors.iter().find(|a| a.id == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_keys_are_checked_as_rate_key_writes_them() {
        for r in [1.0, 2.0, 5.5, 11.0, 6.0, 54.0, 0.5, 866.7] {
            assert!(is_rate_key(&rate_key(r)), "{r}");
        }
        for bad in [
            "", ".5", "5.", "0", "0.0", "11.0", "5.50", "05.5", "fast", "1e3", "-1", "1.2.3", " 1",
        ] {
            assert!(!is_rate_key(bad), "{bad:?}");
        }
    }

    #[test]
    fn reads_design_example_and_defaults() {
        let s = Site::from_json(
            r#"{"name":"t","frame":{"rotation_deg":0.0,"declination_deg":1.8},
               "anchors":[{"id":"A1","x":0.0,"y":0.0,"z":2.5,"bias_by_device_m":{"M2":3.1},"bias_m":1.0}],
               "future_field": 1}"#,
        )
        .unwrap();
        assert_eq!(s.tof.ref0_for(5.5), Some(19932.0));
        assert_eq!(s.tof.ref0_for(11.0), Some(19040.0));
        assert_eq!(s.gait, GaitParams::default());
        // c/(2·88 MHz) = 1.70337 m (DESIGN.md).
        assert!((s.tof.metres_per_cycle() - 1.70337).abs() < 1e-5);
        let a = s.anchor("A1").unwrap();
        assert_eq!(a.bias_for(Some("M2")), 3.1);
        assert_eq!(a.bias_for(Some("M1")), 1.0);
        assert_eq!(a.bias_for(None), 1.0);
        let back = Site::from_json(&s.to_json()).unwrap();
        assert_eq!(back, s);
        // A byte-order mark before the object is skipped, as in traces.
        assert_eq!(
            Site::from_json(&format!("\u{feff}{}", s.to_json())).unwrap(),
            s
        );
    }

    #[test]
    fn rejects_duplicates_and_missing_fields() {
        let e = Site::from_json(r#"{"anchors":[{"id":"A","x":0,"y":0},{"id":"A","x":1,"y":0}]}"#)
            .unwrap_err();
        assert!(e.to_string().contains("anchors[1].id"), "{e}");
        let e = Site::from_json(r#"{"anchors":[{"id":"A","x":0}]}"#).unwrap_err();
        assert!(e.to_string().contains("`y`"), "{e}");
    }

    #[test]
    fn garbage_is_not_a_site() {
        for (text, want) in [
            ("[]", "must be a JSON object"),
            ("null", "must be a JSON object"),
            ("42", "must be a JSON object"),
            ("{}", "missing field `anchors`"),
            (r#"{"name":"x","frame":{}}"#, "missing field `anchors`"),
        ] {
            let e = Site::from_json(text).unwrap_err().to_string();
            assert!(e.contains(want), "{text}: {e}");
        }
        assert_eq!(
            Site::from_json(r#"{"anchors":[]}"#).unwrap(),
            Site::default()
        );
    }

    #[test]
    fn absurd_values_are_rejected_naming_the_field() {
        let anchor = |extra: &str| format!(r#"{{"anchors":[{{"id":"A","x":0,"y":0{extra}}}]}}"#);
        for (text, field) in [
            (anchor(r#","bias_m":1e300"#), "anchors[0].bias_m"),
            (anchor(r#","bias_by_device_m":{"M2":-1e9}"#), "anchors[0].bias_by_device_m.M2"),
            (anchor(r#","z":1e6"#), "anchors[0].z"),
            (
                r#"{"anchors":[{"id":"A","x":1e308,"y":0}]}"#.to_string(),
                "anchors[0].x",
            ),
            (r#"{"anchors":[],"tof":{"clock_hz":1e-300}}"#.into(), "tof.clock_hz"),
            (r#"{"anchors":[],"tof":{"clock_hz":-88e6}}"#.into(), "tof.clock_hz"),
            (
                r#"{"anchors":[],"tof":{"ref0_cycles":{"1":-5}}}"#.into(),
                "tof.ref0_cycles.1",
            ),
            (
                r#"{"anchors":[],"tof":{"ref0_cycles":{"11.0":3000}}}"#.into(),
                "tof.ref0_cycles.11.0",
            ),
            (
                r#"{"anchors":[],"tof":{"ref0_cycles":{"fast":3000}}}"#.into(),
                "tof.ref0_cycles.fast",
            ),
            (r#"{"anchors":[],"gait":{"slope":1e200,"intercept":0}}"#.into(), "gait.slope"),
            // Within the coefficients' bounds, but no person's: 0 m steps, or 4 m ones.
            (r#"{"anchors":[],"gait":{"slope":-1,"intercept":0}}"#.into(), "gait"),
            (r#"{"anchors":[],"gait":{"slope":0,"intercept":4}}"#.into(), "gait"),
            (r#"{"anchors":[],"frame":{"rotation_deg":1e9}}"#.into(), "frame.rotation_deg"),
            (
                r#"{"anchors":[],"floorplan":{"image":"f.png","origin_x_m":0,"origin_y_m":0,"width_m":0,"height_m":5}}"#
                    .into(),
                "floorplan",
            ),
            (
                r#"{"anchors":[],"floorplan":{"image":"f.png","origin_x_m":-1e150,"origin_y_m":0,"width_m":5,"height_m":5}}"#
                    .into(),
                "floorplan.origin_x_m",
            ),
        ] {
            match Site::from_json(&text) {
                Err(CoreError::SiteField { field: f, .. }) => assert_eq!(f, field, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
        // Real values pass: the design example's 88 MHz, a 4.4 m RTT bias, a constant stride.
        assert!(Site::from_json(&anchor(r#","bias_m":4.4,"z":2.5"#)).is_ok());
        assert!(Site::from_json(r#"{"anchors":[],"gait":{"slope":0,"intercept":0.7}}"#).is_ok());
    }

    #[test]
    fn dead_reckoning_spread_round_trips_and_is_checked() {
        let text = r#"{"anchors":[],"dead_reckoning":{"stride_scale_std":0.2,"heading_bias_std_deg":9.5,"walks":5}}"#;
        let s = Site::from_json(text).unwrap();
        let d = s.dead_reckoning.unwrap();
        assert_eq!(
            (d.stride_scale_std, d.heading_bias_std_deg, d.walks),
            (0.2, 9.5, 5)
        );
        assert_eq!(Site::from_json(&s.to_json()).unwrap(), s);
        // Absent by default, and not written when absent.
        assert!(!Site::default().to_json().contains("dead_reckoning"));
        for (bad, field) in [
            (
                r#"{"stride_scale_std":0,"heading_bias_std_deg":9,"walks":5}"#,
                "stride_scale_std",
            ),
            (
                r#"{"stride_scale_std":0.2,"heading_bias_std_deg":-1,"walks":5}"#,
                "heading_bias_std_deg",
            ),
            (
                r#"{"stride_scale_std":0.2,"heading_bias_std_deg":400,"walks":5}"#,
                "heading_bias_std_deg",
            ),
        ] {
            let e = Site::from_json(&format!(r#"{{"anchors":[],"dead_reckoning":{bad}}}"#))
                .unwrap_err();
            assert!(e.to_string().contains(field), "{e}");
        }
    }
}
