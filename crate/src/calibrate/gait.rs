//! Gait-profile and site-heading calibration from recorded walks (`tofu calibrate gait`).
//!
//! Two sources of known distance:
//! - **Truth**: runs of consecutive truth positions at least [`MIN_GAIT_SEGMENT_M`] long
//!   along the truth path bound segments; the path length of a run and the steps detected
//!   in it give one segment each. Sparse waypoints are mostly one run per pair; dense truth
//!   (the simulator's 10 Hz) is grouped into runs of several steps, so a step is never
//!   credited with the 0.1 s of walk between two rows. Runs at least
//!   [`MIN_HEADING_SEGMENT_M`] long and straight give the site heading offset: the circular
//!   mean of (measured site bearing − truth bearing) over their steps.
//! - **GPS**: displacement between GPS fixes over windows of at least [`MIN_GPS_WINDOW_M`]
//!   walked (by the step model, so the window choice does not depend on GPS noise), weighted by
//!   1/(σ₁² + σ₂²) from the fixes' `accuracy_m`, skipping fixes worse than
//!   [`MAX_GPS_ACCURACY_M`]. Never instantaneous GPS speed: the thesis showed that fails
//!   (§4.4). The fixes measure a window's straight-line displacement, the gait model its
//!   path length: the displacement is divided by the straightness of the walk the step
//!   bearings trace ([`straightness`]; a corner in a 20 m window would otherwise make the
//!   fit short, by half on the simulated testbed's corridors), and windows straighter than
//!   [`MIN_GPS_STRAIGHTNESS`] only are used.

use crate::angle::wrap_pi;
use crate::error::CoreError;
use crate::pdr::dead_reckoning::{PdrFrontEnd, StepMotion};
use crate::pdr::gait::{GaitCalibrator, GaitFit, GaitSegment};
use crate::site::{DeadReckoningSpread, GaitParams, Site};
use crate::trace::{Event, EventKind, Gps};
use crate::tracker::TrackerConfig;

/// Shortest GPS window, m (issue: "windows of at least 20 m").
pub const MIN_GPS_WINDOW_M: f64 = 20.0;
/// GPS windows whose steps trace a less straight walk are skipped ([`straightness`]): past a
/// U-turn the displacement tells little of the path.
pub const MIN_GPS_STRAIGHTNESS: f64 = 0.5;
/// GPS fixes with a worse accuracy are skipped, m.
pub const MAX_GPS_ACCURACY_M: f64 = 10.0;
/// Truth segments shorter than this do not vote on the heading offset, m.
pub const MIN_HEADING_SEGMENT_M: f64 = 2.0;
/// Mean Earth radius, m (IUGG).
const EARTH_RADIUS_M: f64 = 6_371_008.8;

/// Runs the PDR front end over a trace and returns every step it would apply.
pub fn steps_of(events: &[Event], site: &Site, cfg: &TrackerConfig) -> Vec<StepMotion> {
    let mut fe = PdrFrontEnd::new(cfg.pdr.for_trace(events), site.frame, site.gait);
    events.iter().filter_map(|e| fe.feed(e)).collect()
}

/// Steps whose time lies in (t0, t1].
fn steps_between(steps: &[StepMotion], t0: f64, t1: f64) -> &[StepMotion] {
    let a = steps.partition_point(|s| s.t <= t0);
    let b = steps.partition_point(|s| s.t <= t1);
    &steps[a..b.max(a)]
}

/// Truth runs shorter than this (along the truth path) are merged with the next truth row
/// before they become a gait segment, m. Steps are counted between truth rows, so a run's
/// count is off by up to a step at each end (the walker's step phase at the row times);
/// over ≥ 3 m (≈ 5 steps) that quantisation biases the fitted stride by ≲ 1 % (errors in
/// the step count attenuate a least-squares fit by ≈ var(count error) / count²). Sparse
/// waypoints (the ILC walks, a few metres apart) are mostly one run per pair as they are;
/// dense truth (10 Hz: 0.1 s, a fraction of a step, per row) is grouped into runs of a few
/// steps instead of crediting every row pair that holds a step with a whole step.
pub const MIN_GAIT_SEGMENT_M: f64 = 3.0;
/// A run of truth rows votes on the heading offset only when its chord is at least this
/// fraction of its path (a straight stretch: a run round a corner has no single bearing).
pub const MIN_HEADING_STRAIGHTNESS: f64 = 0.95;

/// Distance between two truth positions `(t, x, y)`, m.
fn truth_dist(a: &(f64, f64, f64), b: &(f64, f64, f64)) -> f64 {
    ((b.1 - a.1).powi(2) + (b.2 - a.2).powi(2)).sqrt()
}

/// Consecutive runs of truth rows, as index pairs `(i, j)` (rows i..=j, j > i): a run ends
/// at the first row where its path length reaches `min_m`. A last run shorter than `min_m`
/// is merged into the one before (or kept alone when it is the only one), so that every
/// row pair is in exactly one run and the gait fit uses all the truth distance. Returns
/// `(i, j, path length in m)`.
fn truth_runs(truth: &[(f64, f64, f64)], min_m: f64) -> Vec<(usize, usize, f64)> {
    let mut runs: Vec<(usize, usize, f64)> = Vec::new();
    let (mut start, mut path) = (0usize, 0.0);
    for j in 1..truth.len() {
        path += truth_dist(&truth[j - 1], &truth[j]);
        if path >= min_m {
            runs.push((start, j, path));
            start = j;
            path = 0.0;
        }
    }
    if start + 1 < truth.len() {
        let last = truth.len() - 1;
        match runs.last_mut() {
            Some(r) => {
                r.1 = last;
                r.2 += path;
            }
            None => runs.push((start, last, path)),
        }
    }
    runs
}

/// Runs of truth rows for heading votes, `(i, j, path length in m)`: a row pair at least
/// `min_m` apart is a run on its own (sparse waypoints vote pair by pair, as they always
/// did); shorter pairs (dense truth) are accumulated until the run's path reaches `min_m`.
/// A pending short run is dropped, never merged into a long pair (that would only bend the
/// pair's bearing), and so is a short tail.
fn heading_runs(truth: &[(f64, f64, f64)], min_m: f64) -> Vec<(usize, usize, f64)> {
    let mut runs = Vec::new();
    let (mut start, mut path) = (0usize, 0.0);
    for j in 1..truth.len() {
        let d = truth_dist(&truth[j - 1], &truth[j]);
        if d >= min_m {
            runs.push((j - 1, j, d));
            (start, path) = (j, 0.0);
            continue;
        }
        path += d;
        if path >= min_m {
            runs.push((start, j, path));
            (start, path) = (j, 0.0);
        }
    }
    runs
}

/// Truth positions usable for calibration: finite, in time order.
fn usable_truth(events: &[Event]) -> Vec<(f64, f64, f64)> {
    let mut truth: Vec<(f64, f64, f64)> = crate::evaluate::truth_positions(events)
        .into_iter()
        .filter(|p| p.0.is_finite() && p.1.is_finite() && p.2.is_finite())
        .collect();
    truth.sort_by(|a, b| a.0.total_cmp(&b.0));
    truth
}

/// Gait segments from truth positions: runs of consecutive truth rows at least
/// [`MIN_GAIT_SEGMENT_M`] long along the truth path ([`truth_runs`]), each with the truth
/// path length of the run and the steps detected in it. Works for sparse waypoints (one run
/// per pair a few metres apart, the straight line between them) and dense truth alike (a
/// run of many 10 Hz rows, the polyline through them). Runs without a step are left out.
pub fn segments_from_truth(events: &[Event], steps: &[StepMotion]) -> Vec<GaitSegment> {
    let truth = usable_truth(events);
    truth_runs(&truth, MIN_GAIT_SEGMENT_M)
        .into_iter()
        .filter_map(|(i, j, path_m)| {
            let s = steps_between(steps, truth[i].0, truth[j].0);
            (!s.is_empty()).then(|| GaitSegment {
                distance_m: path_m,
                step_freqs_hz: s.iter().map(|m| m.freq_hz).collect(),
                weight: 1.0,
            })
        })
        .collect()
}

/// Heading offset votes: (measured − truth) site bearing per step, rad, over runs of truth
/// rows at least [`MIN_HEADING_SEGMENT_M`] long ([`heading_runs`]) that are straight (chord ≥
/// [`MIN_HEADING_STRAIGHTNESS`] of the path): a waypoint pair that long on its own, or a
/// straight stretch of dense truth.
pub fn heading_offsets_from_truth(events: &[Event], steps: &[StepMotion]) -> Vec<f64> {
    let truth = usable_truth(events);
    let mut out = Vec::new();
    for (i, j, path_m) in heading_runs(&truth, MIN_HEADING_SEGMENT_M) {
        let (a, b) = (truth[i], truth[j]);
        let (dx, dy) = (b.1 - a.1, b.2 - a.2);
        let chord = (dx * dx + dy * dy).sqrt();
        if chord < MIN_HEADING_SEGMENT_M || chord < MIN_HEADING_STRAIGHTNESS * path_m {
            continue;
        }
        // Bearing clockwise from +y: atan2(dx, dy).
        let truth_bearing = libm::atan2(dx, dy);
        for s in steps_between(steps, a.0, b.0) {
            if let Some(b) = s.bearing_rad {
                out.push(wrap_pi(b - truth_bearing));
            }
        }
    }
    out
}

/// Circular mean of angles, rad (None for no angles).
pub fn circular_mean(angles: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (s, c, n) = angles.into_iter().fold((0.0, 0.0, 0usize), |(s, c, n), a| {
        (s + libm::sin(a), c + libm::cos(a), n + 1)
    });
    (n > 0).then(|| libm::atan2(s, c))
}

/// Which known distances a gait calibration uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DistanceSources {
    /// Truth positions (waypoints); they also give the heading offset votes.
    pub truth: bool,
    /// GPS displacement windows (of a walk without truth segments when `truth` is set too).
    pub gps: bool,
}

/// The outcome of [`calibrate_walks`].
#[derive(Debug, Clone, PartialEq)]
pub struct WalkCalibration {
    /// The site with the fitted gait profile, heading offset and spread.
    pub site: Site,
    /// The gait fit.
    pub fit: GaitFit,
    /// Site heading offset removed from the bearings (folded into frame.declination_deg),
    /// rad, and the steps that voted for it; None when not fitted.
    pub heading_offset: Option<(f64, usize)>,
    /// The walk-to-walk spread measured (also in `site.dead_reckoning`); None with too
    /// few walks, and the base site's is kept.
    pub spread: Option<DeadReckoningSpread>,
    /// Per walk: steps detected and segments used.
    pub per_walk: Vec<(usize, usize)>,
}

/// `tofu calibrate gait`: fits the gait profile over all `walks`, the site heading offset
/// (when `fit_heading` and truth gives votes) and the dead reckoning's walk-to-walk spread
/// ([`dead_reckoning_spread`]; left unchanged when too few walks measure it).
pub fn calibrate_walks(
    base: &Site,
    walks: &[&[Event]],
    cfg: &TrackerConfig,
    sources: DistanceSources,
    fit_heading: bool,
) -> Result<WalkCalibration, CoreError> {
    let mut cal = GaitCalibrator::new();
    let mut samples = Vec::with_capacity(walks.len());
    let mut per_walk = Vec::with_capacity(walks.len());
    for ev in walks {
        let steps = steps_of(ev, base, cfg);
        let mut sample = CalibrationSample::default();
        if sources.truth {
            sample.segments.extend(segments_from_truth(ev, &steps));
            sample.heading_offsets_rad = heading_offsets_from_truth(ev, &steps);
        }
        // GPS where the walk has no truth segments: the two measure the same steps, and a
        // walk with both counted every step twice (a review: 427 steps of a 260-step walk),
        // weighting it double and shrinking the standard errors.
        if sources.gps && sample.segments.is_empty() {
            sample.segments.extend(segments_from_gps(ev, &steps));
        }
        sample.segments.retain(|s| cal.add(s));
        per_walk.push((steps.len(), sample.segments.len()));
        samples.push(sample);
    }
    let fit = cal.fit()?;
    check_plausible(&fit)?;
    let mut site = base.clone();
    site.gait = fit.params;
    let votes: Vec<f64> = samples
        .iter()
        .flat_map(|s| s.heading_offsets_rad.iter().copied())
        .collect();
    let heading_offset = circular_mean(votes.iter().copied())
        .filter(|_| fit_heading && votes.len() >= MIN_HEADING_VOTES)
        .map(|off| (off, votes.len()));
    let off = heading_offset.map_or(0.0, |(o, _)| o);
    site.frame.declination_deg -= off.to_degrees();
    if site.frame.declination_deg.abs() > 180.0 {
        // Repeated calibrations fold offsets in again: keep the declination a bearing.
        site.frame.declination_deg = wrap_pi(site.frame.declination_deg.to_radians()).to_degrees();
    }
    let spread = dead_reckoning_spread(&samples, fit.params, off);
    if spread.is_some() {
        site.dead_reckoning = spread;
    }
    Ok(WalkCalibration {
        site,
        fit,
        heading_offset,
        spread,
        per_walk,
    })
}

/// Fewest steps a gait fit may rest on (the phone's known-distance walk asks the same):
/// a handful of steps, spurious ones from a still phone among them, fits nothing.
pub const MIN_FIT_STEPS: usize = 10;
/// A plausible adult stride, m, at every cadence of [`PLAUSIBLE_CADENCES_HZ`] (the phone's
/// check too): a fit outside it is a walk that was not measured as it was walked (a
/// distance in the wrong unit, truth scaled, steps missed or spurious).
pub const PLAUSIBLE_STRIDE_M: (f64, f64) = (0.3, 1.2);
/// The cadences, steps/s, at which a fitted profile must give a plausible stride.
pub const PLAUSIBLE_CADENCES_HZ: (f64, f64) = (1.6, 2.2);
/// Fewest step votes for a site heading offset; with fewer, frame.declination_deg is kept.
pub const MIN_HEADING_VOTES: usize = 10;

/// The first cadence of [`PLAUSIBLE_CADENCES_HZ`] at which `gait` gives a stride outside
/// [`PLAUSIBLE_STRIDE_M`], with that stride (m); None when both are plausible.
pub fn implausible_stride(gait: &GaitParams) -> Option<(f64, f64)> {
    stride_outside(gait, PLAUSIBLE_STRIDE_M)
}

/// The first cadence of [`PLAUSIBLE_CADENCES_HZ`] at which `gait` gives a stride outside
/// `lo..=hi` m, with that stride (m); None when both lie inside.
pub fn stride_outside(gait: &GaitParams, (lo, hi): (f64, f64)) -> Option<(f64, f64)> {
    [PLAUSIBLE_CADENCES_HZ.0, PLAUSIBLE_CADENCES_HZ.1]
        .into_iter()
        .map(|f| (f, gait.stride_m(f)))
        .find(|(_, stride_m)| !(lo..=hi).contains(stride_m))
}

/// Refuses a gait fit that rests on fewer than [`MIN_FIT_STEPS`] steps or gives a stride
/// outside [`PLAUSIBLE_STRIDE_M`] at the cadences of [`PLAUSIBLE_CADENCES_HZ`].
///
/// # Errors
/// [`CoreError::NotEnoughData`] or [`CoreError::BadMeasurement`], saying what was seen.
pub fn check_plausible(fit: &GaitFit) -> Result<(), CoreError> {
    if fit.steps < MIN_FIT_STEPS {
        return Err(CoreError::NotEnoughData(format!(
            "the fit rests on {} steps in {} segments; a gait fit needs at least {MIN_FIT_STEPS} steps over known distances",
            fit.steps, fit.segments
        )));
    }
    let (lo, hi) = PLAUSIBLE_STRIDE_M;
    if let Some((f, stride_m)) = implausible_stride(&fit.params) {
        return Err(CoreError::BadMeasurement {
            field: "gait fit".into(),
            message: format!(
                "step size = {:.3}·f {:+.3} m gives a stride of {stride_m:.2} m at {f} steps/s, outside the plausible {lo}–{hi} m: are the distances (truth, GPS) in metres, and were the steps detected ({} steps in {} segments)?",
                fit.params.slope, fit.params.intercept, fit.steps, fit.segments
            ),
        });
    }
    Ok(())
}

/// Fewest calibration walks for a walk-to-walk spread ([`dead_reckoning_spread`]).
pub const MIN_SPREAD_WALKS: usize = 3;

/// What one calibration walk contributed: its segments of known distance and its heading
/// offset votes (rad), kept per walk so that the walk-to-walk spread can be measured.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CalibrationSample {
    /// Segments of known distance (truth or GPS).
    pub segments: Vec<GaitSegment>,
    /// (measured − truth) bearing per step, rad ([`heading_offsets_from_truth`]).
    pub heading_offsets_rad: Vec<f64>,
}

/// The walk-to-walk spread the dead reckoning keeps after calibration with `gait` and the
/// site heading offset `heading_offset_rad` (already removed from the bearings by the new
/// site frame): the prior 1-sigma of the tracker's stride-scale and heading-bias states.
///
/// A walk's stride scale is k_w = Σ known distance ÷ Σ profile stride − 1 over its segments
/// (the filter's scale state: displacement = (1 + k)·profile stride); the spread is the RMS
/// of k_w weighted by the walk's known distance, so that a 2 m walk's step quantisation
/// counts less than a 30 m walk. A walk's heading bias is the circular mean of its offset
/// votes less the site offset; the spread is their RMS weighted by the votes. Both are RMS
/// about zero, not about their mean: they are the errors a new walk should expect. None
/// with fewer than [`MIN_SPREAD_WALKS`] walks of known distance (or with offset votes for
/// the heading).
pub fn dead_reckoning_spread(
    walks: &[CalibrationSample],
    gait: GaitParams,
    heading_offset_rad: f64,
) -> Option<DeadReckoningSpread> {
    let (mut k2, mut kw, mut nk) = (0.0, 0.0, 0usize);
    let (mut h2, mut hw, mut nh) = (0.0, 0.0, 0usize);
    for w in walks {
        let known: f64 = w.segments.iter().map(|s| s.distance_m).sum();
        let profile: f64 = w
            .segments
            .iter()
            .flat_map(|s| s.step_freqs_hz.iter())
            .map(|f| gait.stride_m(*f))
            .sum();
        if known > 0.0 && profile > 0.0 && known.is_finite() && profile.is_finite() {
            let k = known / profile - 1.0;
            k2 += known * k * k;
            kw += known;
            nk += 1;
        }
        if let Some(m) = circular_mean(w.heading_offsets_rad.iter().copied()) {
            let b = wrap_pi(m - heading_offset_rad);
            let n = w.heading_offsets_rad.len() as f64;
            h2 += n * b * b;
            hw += n;
            nh += 1;
        }
    }
    if nk < MIN_SPREAD_WALKS || nh < MIN_SPREAD_WALKS {
        return None;
    }
    let scale = (k2 / kw).sqrt();
    let heading_deg = (h2 / hw).sqrt().to_degrees();
    // A spread of exactly zero (identical walks) would make the states certain: floor it.
    Some(DeadReckoningSpread {
        stride_scale_std: scale.clamp(0.01, 1.0),
        heading_bias_std_deg: heading_deg.clamp(0.5, 90.0),
        walks: nk.min(nh),
    })
}

/// True for a GPS fix good enough for calibration (accuracy ≤ [`MAX_GPS_ACCURACY_M`]).
fn usable(g: &Gps) -> bool {
    g.accuracy_m <= MAX_GPS_ACCURACY_M
}

/// How straight the steps walk: |Σ sₖ·u(ψₖ)| / Σ sₖ over their profile strides sₖ and
/// bearings ψₖ (1 on a straight line, less round a corner, 0 back at the start), so that
/// displacement ≈ straightness × path length. The phone's hand offset turns every bearing
/// alike and cancels. None when a step has no bearing.
pub fn straightness(steps: &[StepMotion]) -> Option<f64> {
    let (mut e, mut n, mut len) = (0.0, 0.0, 0.0);
    for m in steps {
        let b = m.bearing_rad?;
        e += m.stride_m * libm::sin(b);
        n += m.stride_m * libm::cos(b);
        len += m.stride_m;
    }
    (len > 0.0).then(|| libm::hypot(e, n) / len)
}

/// Gait segments from GPS displacement windows.
pub fn segments_from_gps(events: &[Event], steps: &[StepMotion]) -> Vec<GaitSegment> {
    let fixes: Vec<(f64, f64, f64, f64)> = events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::Gps(g) if usable(g) => Some((e.t, g.lat, g.lon, g.accuracy_m.max(0.5))),
            _ => None,
        })
        .collect();
    let Some(&(_, lat0, lon0, _)) = fixes.first() else {
        return Vec::new();
    };
    // Local equirectangular projection around the first fix (error < 1e-4 over a few km).
    let coslat = libm::cos(lat0.to_radians());
    let en = |lat: f64, lon: f64| {
        (
            EARTH_RADIUS_M * (lon - lon0).to_radians() * coslat,
            EARTH_RADIUS_M * (lat - lat0).to_radians(),
        )
    };
    let pts: Vec<(f64, f64)> = fixes.iter().map(|f| en(f.1, f.2)).collect();
    let dist = |a: (f64, f64), b: (f64, f64)| ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    // Windows are closed by the step model's distance (≥ 20 m walked by the profile), not by
    // the GPS displacement: closing a window when a noisy displacement first crosses 20 m
    // would select windows whose noise happened to lengthen them.
    let mut out = Vec::new();
    let mut i = 0;
    while i < fixes.len() {
        let (ti, _, _, ai) = fixes[i];
        let mut found = None;
        for (j, fix) in fixes.iter().enumerate().skip(i + 1) {
            let s = steps_between(steps, ti, fix.0);
            if s.iter().map(|m| m.stride_m).sum::<f64>() >= MIN_GPS_WINDOW_M {
                found = Some((j, s));
                break;
            }
        }
        let Some((j, s)) = found else { break };
        let aj = fixes[j].3;
        // Steps without a bearing (no heading yet): taken as straight, as a window was before.
        let straight = straightness(s).unwrap_or(1.0);
        if straight >= MIN_GPS_STRAIGHTNESS {
            // E|p_j − p_i|² = d² + σ_i² + σ_j² for independent fix errors: remove the noise
            // term. The path is the displacement ÷ straightness, and so is its error.
            let d2 = dist(pts[i], pts[j]).powi(2) - (ai * ai + aj * aj) / 2.0;
            out.push(GaitSegment {
                distance_m: d2.max(0.0).sqrt() / straight,
                step_freqs_hz: s.iter().map(|m| m.freq_hz).collect(),
                weight: straight * straight / (ai * ai + aj * aj),
            });
        }
        i = j;
    }
    out
}

/// One gait calibration walk recorded as it happens (the phone's tracker, `crate::wasm`):
/// the steps the tracker applied and the GPS fixes it received. Its GPS segments are
/// [`segments_from_gps`] of exactly these, the code `tofu calibrate gait` runs on a trace,
/// so a walk calibrated live and the same walk's trace calibrated offline fit alike.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CalibrationWalk {
    /// Steps applied during the walk, ordered by time.
    steps: Vec<StepMotion>,
    /// Every GPS fix received (coarse ones too: the segments skip them), as trace events
    /// ordered by time.
    fixes: Vec<Event>,
}

/// How far a GPS calibration walk has come ([`CalibrationWalk::progress`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsWalkProgress {
    /// Steps recorded.
    pub steps: usize,
    /// GPS fixes received.
    pub fixes: usize,
    /// Fixes with an accuracy of at most [`MAX_GPS_ACCURACY_M`].
    pub good_fixes: usize,
    /// Distance walked by the step model since the first good fix, m.
    pub walked_m: f64,
    /// Distance walked by the step model between the first and the last good fix, m: a
    /// window closes when [`MIN_GPS_WINDOW_M`] of it lies between two good fixes.
    pub covered_m: f64,
    /// Complete windows so far (the segments [`CalibrationWalk::gps_segments`] would give).
    pub windows: usize,
    /// GPS distance of those windows, m.
    pub windows_m: f64,
}

impl CalibrationWalk {
    /// An empty walk.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records a step the tracker applied (kept in time order; a non-finite time is dropped).
    pub fn step(&mut self, s: StepMotion) {
        if s.t.is_finite() {
            let i = self.steps.partition_point(|x| x.t <= s.t);
            self.steps.insert(i, s);
        }
    }

    /// Records a GPS fix at `t` (s): latitude and longitude in degrees, `accuracy_m` its
    /// horizontal 1-sigma radius (m). Fixes of any accuracy are kept (the segments skip
    /// those worse than [`MAX_GPS_ACCURACY_M`]), in time order.
    ///
    /// # Errors
    /// [`CoreError::BadMeasurement`] for a non-finite value, a latitude beyond ±90°, a
    /// longitude beyond ±180° or a negative accuracy; the fix is not recorded.
    pub fn gps(&mut self, t: f64, lat: f64, lon: f64, accuracy_m: f64) -> Result<(), CoreError> {
        let bad = |field: &str, message: &str| {
            Err(CoreError::BadMeasurement {
                field: format!("gps.{field}"),
                message: message.into(),
            })
        };
        if !t.is_finite() {
            return bad("t", "must be a finite time in seconds");
        }
        if !(lat.abs() <= 90.0) {
            return bad("lat", "must be a latitude in degrees, −90 to 90");
        }
        if !(lon.abs() <= 180.0) {
            return bad("lon", "must be a longitude in degrees, −180 to 180");
        }
        if !(accuracy_m.is_finite() && accuracy_m >= 0.0) {
            return bad("accuracy_m", "must be a finite radius in metres, ≥ 0");
        }
        let i = self.fixes.partition_point(|e| e.t <= t);
        self.fixes.insert(
            i,
            Event {
                t,
                kind: EventKind::Gps(Gps {
                    lat,
                    lon,
                    accuracy_m,
                    speed_mps: None,
                }),
            },
        );
        Ok(())
    }

    /// The steps recorded, in time order.
    pub fn steps(&self) -> &[StepMotion] {
        &self.steps
    }

    /// The walk's GPS windows as gait segments: [`segments_from_gps`] of its fixes and steps.
    pub fn gps_segments(&self) -> Vec<GaitSegment> {
        segments_from_gps(&self.fixes, &self.steps)
    }

    /// How far the walk has come.
    pub fn progress(&self) -> GpsWalkProgress {
        let good: Vec<f64> = self
            .fixes
            .iter()
            .filter_map(|e| match &e.kind {
                EventKind::Gps(g) if usable(g) => Some(e.t),
                _ => None,
            })
            .collect();
        let walked = |t0: f64, t1: f64| -> f64 {
            steps_between(&self.steps, t0, t1)
                .iter()
                .map(|s| s.stride_m)
                .sum()
        };
        let (walked_m, covered_m) = match (good.first(), good.last()) {
            (Some(&t0), Some(&t1)) => (walked(t0, f64::INFINITY), walked(t0, t1)),
            _ => (0.0, 0.0),
        };
        let segs = self.gps_segments();
        GpsWalkProgress {
            steps: self.steps.len(),
            fixes: self.fixes.len(),
            good_fixes: good.len(),
            walked_m,
            covered_m,
            windows: segs.len(),
            windows_m: segs.iter().map(|s| s.distance_m).sum(),
        }
    }

    /// The walk's GPS segments for a fit, or why there are none.
    ///
    /// # Errors
    /// [`CoreError::NotEnoughData`] when the walk holds no window of [`MIN_GPS_WINDOW_M`]
    /// walked between two fixes better than [`MAX_GPS_ACCURACY_M`]; the message says how
    /// far it got and what to do.
    pub fn gps_segments_for_fit(&self) -> Result<Vec<GaitSegment>, CoreError> {
        let segs = self.gps_segments();
        if !segs.is_empty() {
            return Ok(segs);
        }
        let p = self.progress();
        Err(CoreError::NotEnoughData(if p.good_fixes == 0 {
            format!(
                "GPS calibration: none of the {} GPS fixes was better than ±{MAX_GPS_ACCURACY_M} m: \
                 walk outdoors with a clear view of the sky, or give the distance walked",
                p.fixes
            )
        } else {
            format!(
                "GPS calibration needs at least {MIN_GPS_WINDOW_M} m walked between GPS fixes \
                 better than ±{MAX_GPS_ACCURACY_M} m, this walk has {:.1} m between its first \
                 and last such fix ({} of {} fixes that good): walk further outdoors, straight \
                 on, and stop after {MIN_GPS_WINDOW_M} m or more",
                // + 0.0: one fix covers −0.0 m, printed "-0.0".
                p.covered_m.max(0.0) + 0.0,
                p.good_fixes,
                p.fixes
            )
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pdr::gait::GaitCalibrator;
    use crate::site::GaitParams;
    use crate::trace::Gps;

    /// A simulated straight GPS walk: platform steps at cadences that vary per minute, a
    /// known true profile, GPS every second with seeded noise of its reported accuracy.
    fn gps_walk(truth: GaitParams) -> Vec<Event> {
        let mut ev = Vec::new();
        let mut t = 0.0;
        let mut north_m = 0.0;
        let mut seed: u64 = 42;
        let mut gauss = move || {
            // Box–Muller on a 64-bit LCG: deterministic, good enough for a test.
            let mut u = || {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * libm::log(a)).sqrt() * libm::cos(core::f64::consts::TAU * b)
        };
        let mut next_gps = 0.0;
        for minute in 0..6 {
            let f = 1.5 + 0.15 * minute as f64;
            let end = t + 60.0;
            while t < end {
                while next_gps <= t {
                    let acc = if (next_gps as i64) % 17 == 0 {
                        25.0
                    } else {
                        4.0
                    };
                    let n = north_m + acc * 0.5 * gauss();
                    ev.push(Event {
                        t: next_gps,
                        kind: EventKind::Gps(Gps {
                            lat: 46.75 + (n / EARTH_RADIUS_M).to_degrees(),
                            lon: 7.63,
                            accuracy_m: acc,
                            speed_mps: Some(9.9), // deliberately wrong: must not be used
                        }),
                    });
                    next_gps += 1.0;
                }
                t += 1.0 / f;
                north_m += truth.stride_m(f);
                ev.push(Event {
                    t,
                    kind: EventKind::Step,
                });
            }
        }
        ev.sort_by(|a, b| a.t.total_cmp(&b.t));
        ev
    }

    #[test]
    fn fits_gait_from_simulated_gps_walk() {
        let truth = GaitParams {
            slope: 0.40,
            intercept: 0.02,
        };
        let events = gps_walk(truth);
        let site = Site::default();
        let steps = steps_of(&events, &site, &TrackerConfig::default());
        let segs = segments_from_gps(&events, &steps);
        assert!(segs.len() > 20, "{} segments", segs.len());
        assert!(
            segs.iter().all(|s| s.step_freqs_hz.len() >= 20),
            "windows of ≥ 20 m walked"
        );
        let mut cal = GaitCalibrator::new();
        for s in &segs {
            cal.add(s);
        }
        let fit = cal.fit().unwrap();
        // Stride at the walk's cadences within 3 % of the truth.
        for f in [1.6, 2.0, 2.2] {
            let rel = fit.params.stride_m(f) / truth.stride_m(f) - 1.0;
            assert!(rel.abs() < 0.03, "f={f}: {rel:+.3} {fit:?}");
        }
        assert!(fit.slope_se.is_finite() && fit.slope_se < 0.1, "{fit:?}");
    }

    #[test]
    fn gps_windows_round_corners_give_the_path_length() {
        // A staircase walk: 8 m north, 8 m east, over and over, 0.7 m strides at 2 steps/s,
        // exact GPS every second. Its 20 m windows hold corners: the displacement is ~0.75
        // of the path, and the straightness of the step bearings restores it.
        let stride_m = 0.7;
        let (mut e, mut n, mut t) = (0.0, 0.0, 0.0);
        let mut steps = Vec::new();
        let mut events = Vec::new();
        let mut next_gps = 0.0;
        let gps = |t: f64, e: f64, n: f64| Event {
            t,
            kind: EventKind::Gps(Gps {
                lat: 46.75 + (n / EARTH_RADIUS_M).to_degrees(),
                lon: 7.63 + (e / (EARTH_RADIUS_M * libm::cos(46.75f64.to_radians()))).to_degrees(),
                accuracy_m: 0.5,
                speed_mps: None,
            }),
        };
        for k in 0..400 {
            let bearing = if (k / 11) % 2 == 0 {
                0.0
            } else {
                core::f64::consts::FRAC_PI_2
            };
            t += 0.5;
            e += stride_m * libm::sin(bearing);
            n += stride_m * libm::cos(bearing);
            steps.push(StepMotion {
                t,
                freq_hz: 2.0,
                stride_m: 0.6,
                bearing_rad: Some(bearing + 0.1), // a hand offset: turns every bearing alike
                heading_std_rad: 0.05,
            });
            while next_gps <= t {
                events.push(gps(next_gps, e, n));
                next_gps += 1.0;
            }
        }
        let segs = segments_from_gps(&events, &steps);
        assert!(segs.len() > 10, "{} segments", segs.len());
        let walked: f64 = segs.iter().map(|s| s.distance_m).sum();
        let counted: f64 = segs
            .iter()
            .map(|s| stride_m * s.step_freqs_hz.len() as f64)
            .sum();
        assert!(
            (walked / counted - 1.0).abs() < 0.03,
            "{walked} m for {counted} m of steps"
        );
        // Without bearings, the displacement alone is short by a quarter.
        let blind: Vec<StepMotion> = steps
            .iter()
            .map(|m| StepMotion {
                bearing_rad: None,
                ..*m
            })
            .collect();
        let short: f64 = segments_from_gps(&events, &blind)
            .iter()
            .map(|s| s.distance_m)
            .sum();
        let counted_blind: f64 = segments_from_gps(&events, &blind)
            .iter()
            .map(|s| stride_m * s.step_freqs_hz.len() as f64)
            .sum();
        assert!(
            short / counted_blind < 0.85,
            "{short} m for {counted_blind} m"
        );
        // A walk out and straight back is no window at all.
        let back: Vec<StepMotion> = (0..40)
            .map(|k| StepMotion {
                t: k as f64 * 0.5,
                freq_hz: 2.0,
                stride_m: 0.7,
                bearing_rad: Some(if k < 20 { 0.0 } else { core::f64::consts::PI }),
                heading_std_rad: 0.05,
            })
            .collect();
        assert!(straightness(&back).unwrap() < 1e-9);
    }

    const WALK_TRUTH: GaitParams = GaitParams {
        slope: 0.40,
        intercept: 0.02,
    };

    fn is_gps(e: &Event) -> Option<&Gps> {
        match &e.kind {
            EventKind::Gps(g) => Some(g),
            _ => None,
        }
    }

    #[test]
    fn a_recorded_walk_gives_the_segments_of_its_trace() {
        let events = gps_walk(WALK_TRUTH);
        let site = Site::default();
        // The steps as the phone's tracker applies them, one event at a time.
        let mut tracker = crate::tracker::Tracker::new(&site, TrackerConfig::default());
        let mut walk = CalibrationWalk::new();
        for e in &events {
            let before = tracker.steps();
            crate::replay::feed_sensor(&mut tracker, e);
            if tracker.steps() > before {
                walk.step(tracker.last_step().unwrap());
            }
        }
        // Fixes delivered out of order are sorted in.
        for e in events.iter().rev() {
            if let Some(g) = is_gps(e) {
                walk.gps(e.t, g.lat, g.lon, g.accuracy_m).unwrap();
            }
        }
        let steps = steps_of(&events, &site, &TrackerConfig::default());
        assert_eq!(
            walk.steps(),
            &steps[..],
            "the tracker applies the front end's steps"
        );
        let want = segments_from_gps(&events, &steps);
        assert!(want.len() > 20, "{} windows", want.len());
        assert_eq!(walk.gps_segments(), want);
        assert_eq!(walk.gps_segments_for_fit().unwrap(), want);
        let p = walk.progress();
        let fixes: Vec<&Gps> = events.iter().filter_map(is_gps).collect();
        let good = fixes
            .iter()
            .filter(|g| g.accuracy_m <= MAX_GPS_ACCURACY_M)
            .count();
        assert!(good < fixes.len(), "the walk has coarse fixes");
        assert_eq!(
            (p.steps, p.fixes, p.good_fixes, p.windows),
            (steps.len(), fixes.len(), good, want.len())
        );
        let d: f64 = want.iter().map(|s| s.distance_m).sum();
        assert_eq!(p.windows_m, d);
        assert!(p.covered_m <= p.walked_m && p.covered_m > d, "{p:?}");
    }

    #[test]
    fn a_walk_without_a_full_window_says_how_far_it_got() {
        let site = Site::default();
        let record = |events: &[Event]| {
            let mut walk = CalibrationWalk::new();
            for s in steps_of(events, &site, &TrackerConfig::default()) {
                walk.step(s);
            }
            for e in events {
                if let Some(g) = is_gps(e) {
                    walk.gps(e.t, g.lat, g.lon, g.accuracy_m).unwrap();
                }
            }
            walk
        };
        // 12 s at 1.5 steps/s: 18 steps, 12.4 m by the default profile (< 20 m).
        let short: Vec<Event> = gps_walk(WALK_TRUTH)
            .into_iter()
            .filter(|e| e.t < 12.0)
            .collect();
        let walk = record(&short);
        assert!(walk.gps_segments().is_empty());
        let p = walk.progress();
        assert!(
            p.good_fixes >= 10 && p.covered_m > 5.0 && p.covered_m < 20.0,
            "{p:?}"
        );
        let msg = walk.gps_segments_for_fit().unwrap_err().to_string();
        assert!(
            msg.contains("at least 20 m walked between GPS fixes better than ±10 m"),
            "{msg}"
        );
        assert!(msg.contains(&format!("{:.1} m", p.covered_m)), "{msg}");
        assert!(msg.contains("walk further outdoors"), "{msg}");
        // Only coarse fixes: nothing usable at all.
        let coarse: Vec<Event> = gps_walk(WALK_TRUTH)
            .into_iter()
            .filter(|e| is_gps(e).is_none_or(|g| g.accuracy_m > MAX_GPS_ACCURACY_M))
            .collect();
        let msg = record(&coarse)
            .gps_segments_for_fit()
            .unwrap_err()
            .to_string();
        assert!(msg.contains("GPS fixes was better than ±10 m"), "{msg}");
    }

    #[test]
    fn impossible_fixes_are_refused_and_not_recorded() {
        let mut walk = CalibrationWalk::new();
        for (t, lat, lon, acc, field) in [
            (f64::NAN, 46.0, 7.0, 4.0, "gps.t"),
            (1.0, 91.0, 7.0, 4.0, "gps.lat"),
            (1.0, f64::NAN, 7.0, 4.0, "gps.lat"),
            (1.0, 46.0, -180.5, 4.0, "gps.lon"),
            (1.0, 46.0, 7.0, -1.0, "gps.accuracy_m"),
            (1.0, 46.0, 7.0, f64::INFINITY, "gps.accuracy_m"),
        ] {
            match walk.gps(t, lat, lon, acc) {
                Err(CoreError::BadMeasurement { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{other:?} for {field}"),
            }
        }
        assert_eq!(walk.progress().fixes, 0);
        assert!(walk.gps(1.0, -90.0, 180.0, 0.0).is_ok());
        assert_eq!(walk.progress().fixes, 1);
    }

    /// A walk of one segment: `steps` steps at 2 steps/s over `known_m`, heading votes all
    /// `offset_deg`.
    fn sample(known_m: f64, steps: usize, offset_deg: f64) -> CalibrationSample {
        CalibrationSample {
            segments: vec![GaitSegment {
                distance_m: known_m,
                step_freqs_hz: vec![2.0; steps],
                weight: 1.0,
            }],
            heading_offsets_rad: vec![offset_deg.to_radians(); steps],
        }
    }

    #[test]
    fn spread_is_the_weighted_rms_of_what_each_walk_is_off() {
        // Profile stride at 2 steps/s: 0.5·2 − 0.3 = 0.7 m; 10 steps → 7 m.
        let gait = GaitParams {
            slope: 0.5,
            intercept: -0.3,
        };
        // Known distances 7.7, 6.3, 14 m: k = +0.1, −0.1, 0 (weights 7.7, 6.3, 14).
        let walks = [
            sample(7.7, 10, 12.0),
            sample(6.3, 10, 2.0),
            sample(14.0, 20, 7.0),
        ];
        let d = dead_reckoning_spread(&walks, gait, 7f64.to_radians()).unwrap();
        let k = ((7.7 * 0.01 + 6.3 * 0.01) / 28.0f64).sqrt();
        assert!((d.stride_scale_std - k).abs() < 1e-12, "{d:?} vs {k}");
        // Heading, site offset 7° removed: +5°, −5°, 0° with 10, 10, 20 votes.
        let h = ((10.0 * 25.0 + 10.0 * 25.0) / 40.0f64).sqrt();
        assert!((d.heading_bias_std_deg - h).abs() < 1e-9, "{d:?} vs {h}");
        assert_eq!(d.walks, 3);
        // Without the site offset removed, the walks' own offsets are the bias.
        let raw = dead_reckoning_spread(&walks, gait, 0.0).unwrap();
        assert!(raw.heading_bias_std_deg > 7.0);
        // Two walks are not a spread.
        assert_eq!(dead_reckoning_spread(&walks[..2], gait, 0.0), None);
        // Identical walks are floored, never a certain state.
        let same = [
            sample(7.0, 10, 0.0),
            sample(7.0, 10, 0.0),
            sample(7.0, 10, 0.0),
        ];
        let d = dead_reckoning_spread(&same, gait, 0.0).unwrap();
        assert!(d.stride_scale_std > 0.0 && d.heading_bias_std_deg > 0.0);
    }

    /// A straight walk north on platform steps at cadences 1.5–2.25 steps/s (one per
    /// minute) with the stride of `truth`, and truth positions every `truth_dt_s`
    /// (interpolated along the walk, as the simulator's 10 Hz truth or sparse waypoints).
    fn truth_walk(truth: GaitParams, truth_dt_s: f64) -> (Vec<Event>, f64) {
        // (time, distance walked) at every step.
        let mut at = vec![(0.0, 0.0)];
        let (mut t, mut d) = (0.0, 0.0);
        for minute in 0..6 {
            let f = 1.5 + 0.15 * minute as f64;
            let end = t + 60.0;
            while t < end {
                t += 1.0 / f;
                d += truth.stride_m(f);
                at.push((t, d));
            }
        }
        let mut ev: Vec<Event> = at[1..]
            .iter()
            .map(|&(t, _)| Event {
                t,
                kind: EventKind::Step,
            })
            .collect();
        let mut k = 0;
        let mut tt = 0.0;
        while tt <= t {
            while at[k + 1].0 < tt {
                k += 1;
            }
            let ((t0, d0), (t1, d1)) = (at[k], at[k + 1]);
            let y = d0 + (d1 - d0) * (tt - t0) / (t1 - t0);
            ev.push(Event {
                t: tt,
                kind: EventKind::TruthPosition { x: 0.0, y },
            });
            tt += truth_dt_s;
        }
        ev.sort_by(|a, b| a.t.total_cmp(&b.t));
        (ev, d)
    }

    #[test]
    fn fits_gait_from_dense_and_sparse_truth_alike() {
        let site = Site::from_json(r#"{"anchors":[]}"#).unwrap();
        for dt in [0.1, 4.0, 7.5] {
            let (events, walked_m) = truth_walk(WALK_TRUTH, dt);
            let steps = steps_of(&events, &site, &TrackerConfig::default());
            let segs = segments_from_truth(&events, &steps);
            // Every metre of truth is in a segment (the first step's stretch aside).
            let d: f64 = segs.iter().map(|s| s.distance_m).sum();
            assert!(
                (d / walked_m - 1.0).abs() < 0.01,
                "dt {dt}: {d} of {walked_m} m"
            );
            assert!(
                segs.iter()
                    .all(|s| s.distance_m >= MIN_GAIT_SEGMENT_M && s.step_freqs_hz.len() >= 3),
                "dt {dt}: runs of several steps"
            );
            let mut cal = GaitCalibrator::new();
            for s in &segs {
                cal.add(s);
            }
            let fit = cal.fit().unwrap();
            for f in [1.6, 2.0, 2.2] {
                let rel = fit.params.stride_m(f) / WALK_TRUTH.stride_m(f) - 1.0;
                assert!(rel.abs() < 0.02, "dt {dt}, f={f}: {rel:+.3} {fit:?}");
            }
        }
    }

    #[test]
    fn truth_runs_cover_every_row_pair_once() {
        let row = |t: f64, y: f64| (t, 0.0, y);
        // 1 m apart: runs of three pairs; the 1 m left at the end joins the last run.
        let truth: Vec<_> = (0..8).map(|i| row(i as f64, i as f64)).collect();
        assert_eq!(truth_runs(&truth, 3.0), vec![(0, 3, 3.0), (3, 7, 4.0)]);
        // Shorter than one run: kept alone; one row: no run.
        assert_eq!(truth_runs(&truth[..3], 3.0), vec![(0, 2, 2.0)]);
        assert!(truth_runs(&truth[..1], 3.0).is_empty());
        assert!(truth_runs(&[], 3.0).is_empty());
        // Heading runs: the short tail is left out; a long pair is a run on its own, and
        // the short run pending before it is dropped, not merged into it.
        assert_eq!(heading_runs(&truth, 3.0), vec![(0, 3, 3.0), (3, 6, 3.0)]);
        let sparse = [row(0.0, 0.0), row(1.0, 1.0), row(2.0, 6.0), row(3.0, 6.5)];
        assert_eq!(heading_runs(&sparse, 2.0), vec![(1, 2, 5.0)]);
    }

    /// The simulator's walk (10 Hz truth, the walker's own gait, a detected step at a
    /// time): the fitted stride at the walker's cadence is the simulator's, the heading
    /// offset is fitted, and the calibrated profile walks the truth path's length.
    #[test]
    fn recovers_the_simulated_walkers_gait() {
        use crate::sim::{simulate, Scenario, SimOptions};
        let sim = simulate(1, Scenario::ThesisTestbed, &SimOptions::default());
        let sources = DistanceSources {
            truth: true,
            gps: false,
        };
        let cfg = TrackerConfig::default();
        let c = calibrate_walks(&sim.site, &[&sim.events], &cfg, sources, true).unwrap();
        let f = sim.truth.mean_cadence_hz();
        let want = sim.truth.walker.gait.stride_m(f);
        let got = c.fit.params.stride_m(f);
        assert!(
            (got / want - 1.0).abs() < 0.03,
            "stride at {f:.2} steps/s: fitted {got:.3} m, walker {want:.3} m ({:?})",
            c.fit
        );
        let (off, votes) = c.heading_offset.expect("straight stretches vote");
        assert!(votes > 100 && off.abs() < 0.2, "{off} rad from {votes}");
        let steps = steps_of(&sim.events, &c.site, &cfg);
        let pdr_m: f64 = steps.iter().map(|s| c.fit.params.stride_m(s.freq_hz)).sum();
        let truth_m =
            crate::evaluate::path_length_m(&crate::evaluate::truth_positions(&sim.events));
        assert!(
            (pdr_m / truth_m - 1.0).abs() < 0.03,
            "PDR {pdr_m:.1} m vs truth {truth_m:.1} m"
        );
    }

    /// `--source auto`: truth where a walk has it, else GPS; never both for one walk (they
    /// measure the same steps).
    #[test]
    fn both_sources_take_truth_where_a_walk_has_it_else_gps() {
        use crate::sim::{simulate, Scenario, SimOptions};
        let sim = simulate(
            3,
            Scenario::ThesisTestbed,
            &SimOptions {
                gps: true,
                ..SimOptions::default()
            },
        );
        let cfg = TrackerConfig::default();
        let fit = |walk: &[Event], truth: bool, gps: bool| {
            calibrate_walks(
                &sim.site,
                &[walk],
                &cfg,
                DistanceSources { truth, gps },
                false,
            )
            .unwrap()
        };
        let (auto, truth) = (fit(&sim.events, true, true), fit(&sim.events, true, false));
        assert_eq!(auto.fit, truth.fit);
        assert_eq!(auto.per_walk, truth.per_walk);
        let no_truth: Vec<Event> = sim
            .events
            .iter()
            .filter(|e| !matches!(e.kind, EventKind::TruthPosition { .. }))
            .cloned()
            .collect();
        let (auto, gps) = (fit(&no_truth, true, true), fit(&no_truth, false, true));
        assert_eq!(auto.fit, gps.fit);
        assert!(gps.fit.segments > 0 && gps.fit.steps < truth.fit.steps + 1);
    }

    #[test]
    fn circular_mean_wraps() {
        let m = circular_mean([3.1, -3.1]).unwrap();
        assert!((m.abs() - core::f64::consts::PI).abs() < 1e-9);
        assert_eq!(circular_mean([]), None);
    }
}
