//! The simulated venues: site file, route and what the ranging infrastructure does.

use std::collections::BTreeMap;
use std::str::FromStr;

use crate::site::{Anchor, Frame, GaitParams, Site, TofCalibration};

use super::rng::{streams, SimRng};

/// A simulated venue and ranging technology.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Scenario {
    /// Thesis testbed 1 (Table 4.1 waypoints, 8 illustrative anchors), raw ToF echoes with
    /// the site's ref0 right.
    #[default]
    ThesisTestbed,
    /// As `ThesisTestbed`, but the true ref0 at 1 Mb/s is 12 cycles above the site file's
    /// (the size of the re-estimation in thesis Table 5.2).
    ThesisTestbedMiscal,
    /// A random floor with 5–8 anchors giving converted RTT/FTM ranges with a per-anchor bias
    /// that the site file does not contain.
    RandomFloorFtm,
}

impl Scenario {
    /// Every scenario, in documentation order.
    pub const ALL: [Scenario; 3] = [
        Scenario::ThesisTestbed,
        Scenario::ThesisTestbedMiscal,
        Scenario::RandomFloorFtm,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::ThesisTestbed => "thesis-testbed",
            Scenario::ThesisTestbedMiscal => "thesis-testbed-miscal",
            Scenario::RandomFloorFtm => "random-floor-ftm",
        }
    }
}

impl core::fmt::Display for Scenario {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Scenario {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Scenario::ALL
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown scenario {s:?}: expected one of thesis-testbed, thesis-testbed-miscal, random-floor-ftm"
                )
            })
    }
}

/// PHY rates of the thesis's ToF echoes, Mb/s (§1.2).
pub const TOF_RATES_MBPS: [f64; 4] = [1.0, 2.0, 5.5, 11.0];

/// The injected ToF echo model (raw two-way echoes in clock cycles).
#[derive(Debug, Clone, PartialEq)]
pub struct TofNoise {
    /// The ref0 the simulator really uses per rate ("1", "2", "5.5", "11"), cycles.
    pub ref0_cycles_true: BTreeMap<String, f64>,
    /// Chipset clock, Hz.
    pub clock_hz: f64,
    /// Gaussian timing jitter of one echo, cycles (1-sigma).
    pub jitter_std_cycles: f64,
    /// Probability that an echo carries a multipath excess.
    pub multipath_prob: f64,
    /// Mean multipath excess at 0 m, cycles; grows as mean·(1 + d/`multipath_scale_m`).
    pub multipath_mean_cycles: f64,
    /// Distance over which the multipath mean doubles, m.
    pub multipath_scale_m: f64,
    /// Probability that an echo is a huge outlier (uniform over ±`outlier_span_cycles`).
    pub outlier_prob: f64,
    /// Half-width of the outlier distribution around ref0, cycles.
    pub outlier_span_cycles: f64,
    /// Echoes per rate per anchor per cycle.
    pub echoes_per_rate: usize,
}

impl TofNoise {
    /// Mean multipath excess at distance `d_m`, cycles.
    pub fn multipath_mean_at(&self, d_m: f64) -> f64 {
        self.multipath_mean_cycles * (1.0 + d_m / self.multipath_scale_m)
    }
}

/// The injected RTT/FTM range model (converted ranges in metres).
#[derive(Debug, Clone, PartialEq)]
pub struct FtmNoise {
    /// Per-anchor range bias (measured − true), m; not in the site file.
    pub bias_m: BTreeMap<String, f64>,
    /// Per-anchor 1-sigma at 0 m, m; grows as σ0·(1 + d/`std_scale_m`).
    pub std0_m: BTreeMap<String, f64>,
    /// Distance over which the Gaussian std doubles, m.
    pub std_scale_m: f64,
    /// Probability of a non-line-of-sight excess (exponential).
    pub nlos_prob: f64,
    /// Mean NLOS excess at 0 m, m; grows as mean·(1 + d/`std_scale_m`).
    pub nlos_mean_m: f64,
    /// Probability that a range is garbage (uniform over [0, `outlier_max_m`]).
    pub outlier_prob: f64,
    /// Upper end of the garbage ranges, m.
    pub outlier_max_m: f64,
    /// Nominal period of one anchor's ranges, s.
    pub period_s: f64,
}

impl FtmNoise {
    /// Gaussian 1-sigma of anchor `id` at `d_m`, m (0.3 m when the anchor is unknown).
    pub fn std_at(&self, id: &str, d_m: f64) -> f64 {
        self.std0_m.get(id).copied().unwrap_or(0.3) * (1.0 + d_m / self.std_scale_m)
    }
}

/// What the ranging infrastructure of a scenario produces.
#[derive(Debug, Clone, PartialEq)]
pub enum RangingTruth {
    /// Raw ToF echoes (`tof` events).
    Tof(TofNoise),
    /// Converted ranges (`range` events).
    Ftm(FtmNoise),
}

/// The venue of a run: the site file written out, and the route the walker follows.
#[derive(Debug, Clone)]
pub(crate) struct Venue {
    pub site: Site,
    /// Waypoints in visiting order for one lap (the first is the start; a lap ends back
    /// at it), site metres.
    pub route: Vec<[f64; 2]>,
    pub ranging: RangingTruth,
    /// Probability that an anchor misses a whole cycle.
    pub dropout_prob: f64,
    /// Laps walked when the options do not say ...
    pub default_laps: u32,
    /// ... or more, until the walk lasts at least this long, s.
    pub default_min_s: f64,
}

/// Thesis testbed 1 waypoints (Table 4.1, metres, East/North after rotation).
pub const THESIS_WAYPOINTS: [(&str, f64, f64); 8] = [
    ("A", 2.6174, -8.0016),
    ("B", 5.4927, -8.5189),
    ("C", 6.1917, -10.9663),
    ("D", 5.5375, -14.2017),
    ("E", 1.5675, -13.9671),
    ("F", 4.6630, -21.2587),
    ("G", 3.2676, -33.2057),
    ("H", 8.3525, -16.3599),
];

/// One lap of the testbed route: A→B→C→D→E→F→G→F→H→D→(A).
const THESIS_ROUTE: &str = "ABCDEFGFHD";

/// Illustrative anchors around the testbed corridor (x −1…11, y −36…−4, z ≈ 2.5 m): the
/// thesis does not publish its 8 anchor positions, so these alternate sides of the
/// corridor every ~5 m. They are *not* the thesis's anchors.
const THESIS_ANCHORS: [(&str, f64, f64, f64); 8] = [
    ("A1", -1.0, -4.5, 2.5),
    ("A2", 10.0, -5.0, 2.6),
    ("A3", 11.0, -13.0, 2.4),
    ("A4", -1.0, -12.0, 2.5),
    ("A5", 10.5, -21.0, 2.5),
    ("A6", -0.5, -22.5, 2.6),
    ("A7", 8.0, -29.0, 2.4),
    ("A8", 0.5, -35.5, 2.5),
];

/// Default noise floor of raw ToF echoes (the task's minimum figures, used as given).
fn thesis_tof_noise(miscal: bool) -> TofNoise {
    let cal = TofCalibration::default();
    let mut ref0 = cal.ref0_cycles.clone();
    if miscal {
        // Thesis Table 5.2: ref0 re-estimated from ground truth differed by ~12 cycles at 1 Mb/s.
        if let Some(v) = ref0.get_mut("1") {
            *v += 12.0;
        }
    }
    TofNoise {
        ref0_cycles_true: ref0,
        clock_hz: cal.clock_hz,
        jitter_std_cycles: 2.0,
        multipath_prob: 0.30,
        multipath_mean_cycles: 1.2,
        multipath_scale_m: 15.0,
        outlier_prob: 0.003,
        outlier_span_cycles: 3000.0,
        echoes_per_rate: 10,
    }
}

fn thesis_venue(miscal: bool) -> Venue {
    let wp = |c: char| {
        let (_, x, y) = THESIS_WAYPOINTS
            .iter()
            .find(|w| w.0.starts_with(c))
            .copied()
            .unwrap_or(THESIS_WAYPOINTS[0]);
        [x, y]
    };
    let site = Site {
        name: format!(
            "{}: thesis testbed 1 waypoints (Table 4.1), anchors illustrative (not published)",
            if miscal {
                Scenario::ThesisTestbedMiscal.name()
            } else {
                Scenario::ThesisTestbed.name()
            }
        ),
        frame: Frame {
            rotation_deg: 0.0,
            declination_deg: 1.8,
        },
        anchors: THESIS_ANCHORS
            .iter()
            .map(|&(id, x, y, z)| Anchor {
                id: id.into(),
                x,
                y,
                z,
                bias_m: None,
                bias_by_device_m: BTreeMap::new(),
            })
            .collect(),
        tof: TofCalibration::default(),
        gait: GaitParams::default(),
        floorplan: None,
        dead_reckoning: None,
    };
    Venue {
        site,
        route: THESIS_ROUTE.chars().map(wp).collect(),
        ranging: RangingTruth::Tof(thesis_tof_noise(miscal)),
        dropout_prob: 0.05,
        default_laps: 3,
        default_min_s: 0.0,
    }
}

/// A random rectangular floor: 6–9 waypoints at least 5 m apart, 5–8 anchors at least 6 m
/// apart, FTM ranges with per-anchor biases of 0.5–2.5 m.
fn random_floor_venue(seed: u64) -> Venue {
    let mut r = SimRng::new(seed, streams::SCENARIO);
    let w = r.range(25.0, 50.0);
    let h = r.range(12.0, 30.0);
    let n_wp = 6 + r.below(4) as usize;
    let mut route: Vec<[f64; 2]> = Vec::new();
    for _ in 0..(n_wp * 50) {
        if route.len() == n_wp {
            break;
        }
        let p = [r.range(2.0, w - 2.0), r.range(2.0, h - 2.0)];
        if route.last().is_none_or(|q| dist2(p, *q) >= 5.0) {
            route.push(p);
        }
    }
    let n_anchors = 5 + r.below(4) as usize;
    let mut anchors: Vec<Anchor> = Vec::new();
    for _ in 0..(n_anchors * 100) {
        if anchors.len() == n_anchors {
            break;
        }
        let p = [r.range(0.0, w), r.range(0.0, h)];
        if anchors.iter().all(|a| dist2(p, [a.x, a.y]) >= 6.0) {
            anchors.push(Anchor {
                id: format!("AP{}", anchors.len() + 1),
                x: round_to(p[0], 1e-3),
                y: round_to(p[1], 1e-3),
                z: round_to(r.range(2.2, 3.0), 1e-3),
                bias_m: None,
                bias_by_device_m: BTreeMap::new(),
            });
        }
    }
    let mut bias_m = BTreeMap::new();
    let mut std0_m = BTreeMap::new();
    for a in &anchors {
        bias_m.insert(a.id.clone(), r.range(0.5, 2.5));
        std0_m.insert(a.id.clone(), r.range(0.2, 0.5));
    }
    let site = Site {
        name: format!(
            "random-floor-ftm seed {seed}: {w:.1} m × {h:.1} m, {} anchors",
            anchors.len()
        ),
        frame: Frame {
            rotation_deg: round_to(r.range(-180.0, 180.0), 0.1),
            declination_deg: 1.8,
        },
        anchors,
        tof: TofCalibration::default(),
        gait: GaitParams::default(),
        floorplan: None,
        dead_reckoning: None,
    };
    Venue {
        site,
        route,
        ranging: RangingTruth::Ftm(FtmNoise {
            bias_m,
            std0_m,
            std_scale_m: 30.0,
            nlos_prob: 0.12,
            nlos_mean_m: 1.0,
            outlier_prob: 0.01,
            outlier_max_m: 40.0,
            period_s: 0.25,
        }),
        dropout_prob: 0.05,
        default_laps: 1,
        default_min_s: 120.0,
    }
}

pub(crate) fn venue(seed: u64, scenario: Scenario) -> Venue {
    match scenario {
        Scenario::ThesisTestbed => thesis_venue(false),
        Scenario::ThesisTestbedMiscal => thesis_venue(true),
        Scenario::RandomFloorFtm => random_floor_venue(seed),
    }
}

pub(crate) fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Rounds to a multiple of `q` (a power of ten such as 1e-4): v·n rounded, divided by the
/// integer n = 1/q, so that e.g. 0.3 stays 0.3 (exact IEEE operations, identical on every
/// platform).
pub(crate) fn round_to(v: f64, q: f64) -> f64 {
    let n = (1.0 / q).round();
    (v * n).round() / n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for s in Scenario::ALL {
            assert_eq!(s.name().parse::<Scenario>().unwrap(), s);
        }
        assert!("nope".parse::<Scenario>().is_err());
    }

    #[test]
    fn random_floor_is_seeded_and_in_spec() {
        let a = venue(3, Scenario::RandomFloorFtm);
        let b = venue(3, Scenario::RandomFloorFtm);
        let c = venue(4, Scenario::RandomFloorFtm);
        assert_eq!(a.site, b.site);
        assert_ne!(a.site, c.site);
        for v in [a, c] {
            assert!((5..=8).contains(&v.site.anchors.len()));
            assert!(v.route.len() >= 6);
            let RangingTruth::Ftm(f) = v.ranging else {
                panic!("ftm")
            };
            assert!(f.bias_m.values().all(|b| (0.5..=2.5).contains(b)));
            assert!(v.site.anchors.iter().all(|a| a.bias_m.is_none()));
        }
    }

    #[test]
    fn miscal_shifts_only_1mbps_by_12() {
        let (RangingTruth::Tof(ok), RangingTruth::Tof(bad)) = (
            venue(0, Scenario::ThesisTestbed).ranging,
            venue(0, Scenario::ThesisTestbedMiscal).ranging,
        ) else {
            panic!("tof")
        };
        for k in ["1", "2", "5.5", "11"] {
            let d = bad.ref0_cycles_true[k] - ok.ref0_cycles_true[k];
            assert_eq!(d, if k == "1" { 12.0 } else { 0.0 });
        }
        assert_eq!(
            venue(0, Scenario::ThesisTestbedMiscal).site.tof,
            TofCalibration::default()
        );
    }
}
