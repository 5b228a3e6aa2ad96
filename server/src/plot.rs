//! PNG plots (plotters, bitmap backend). Text uses DejaVu Sans from the system
//! (`fonts-dejavu-core`, installed by `scripts/test`), loaded at run time.

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use plotters::style::register_font;

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers DejaVu Sans as the "sans-serif" family once per process.
fn ensure_font() -> Result<()> {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        let path = FONT_PATHS.iter().find(|p| Path::new(p).exists()).ok_or_else(|| {
            "no DejaVu Sans font found: install fonts-dejavu-core (apt-get install fonts-dejavu-core)"
                .to_string()
        })?;
        let bytes: &'static [u8] =
            Box::leak(std::fs::read(path).map_err(|e| e.to_string())?.into_boxed_slice());
        register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| "font could not be parsed".to_string())
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

/// Checks, before a command does its work, that a plot can be written to `path`: the name
/// ends in `.png` (the only format drawn) and its missing parent directories are created.
pub fn prepare_png(path: &Path) -> Result<()> {
    let is_png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !is_png {
        return Err(anyhow!(
            "cannot write {}: plots are PNG images, so the path must end in .png",
            path.display()
        ));
    }
    if path.is_dir() {
        return Err(anyhow!(
            "cannot write {}: it is a directory",
            path.display()
        ));
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| {
            format!(
                "cannot write {}: cannot create {}",
                path.display(),
                dir.display()
            )
        })?;
    }
    // Whether the file can be written at all, before the work whose plot it is: it failed
    // only at the end (`/proc/x.png` after a whole Monte Carlo, or after `--ecdf-csv` was
    // written), in the drawing backend's words. An existing file is opened, not truncated;
    // a new one is created and removed again.
    let probe = if path.exists() {
        std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map(drop)
    } else {
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map(drop)
            .and_then(|()| std::fs::remove_file(path))
    };
    probe.with_context(|| format!("cannot write {}", path.display()))
}

/// Series of at most this many points are drawn with a dot at each point.
const MARKED_POINTS_MAX: usize = 50;

/// One line of a plot: a label and its (x, y) points.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points.
    pub points: Vec<(f64, f64)>,
}

/// Writes a line plot to `path` (PNG, 900×600).
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<()> {
    prepare_png(path)?;
    ensure_font()?;
    let (mut x_max, mut y_max, mut x_min, mut y_min) =
        (0.0f64, 0.0f64, f64::INFINITY, f64::INFINITY);
    for s in series {
        for &(x, y) in &s.points {
            x_max = x_max.max(x);
            y_max = y_max.max(y);
            x_min = x_min.min(x);
            y_min = y_min.min(y);
        }
    }
    if !x_min.is_finite() {
        return Err(anyhow!("nothing to plot"));
    }
    let x_min = x_min.min(0.0);
    let y_min = y_min.min(0.0);
    let x_max = if x_max > x_min {
        x_max * 1.05
    } else {
        x_min + 1.0
    };
    let y_max = if y_max > y_min {
        y_max * 1.05
    } else {
        y_min + 1.0
    };
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x_min..x_max, y_min..y_max)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (i, s) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                color.stroke_width(2),
            ))
            .map_err(|e| anyhow!("{e}"))?
            .label(s.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        // A series of a few points (a sweep's) gets a dot at each: a line of one point
        // draws nothing, and a sweep of one threshold showed no ondemand point at all.
        if s.points.len() <= MARKED_POINTS_MAX {
            chart
                .draw_series(s.points.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// ECDF points of errors (x = error, y = fraction ≤ x).
pub fn ecdf_points(errors: &[f64]) -> Vec<(f64, f64)> {
    let mut s: Vec<f64> = errors.iter().copied().filter(|e| e.is_finite()).collect();
    s.sort_by(f64::total_cmp);
    let n = s.len() as f64;
    let mut pts = vec![(0.0, 0.0)];
    for (i, e) in s.iter().enumerate() {
        pts.push((*e, i as f64 / n));
        pts.push((*e, (i + 1) as f64 / n));
    }
    pts
}

/// What a map shows, in site metres (the site frame: x right, y up on the floor plan; east
/// and north only when the site's `frame.rotation_deg` is 0).
pub struct MapLayers<'a> {
    /// The ground-truth path.
    pub truth: &'a [(f64, f64)],
    /// The estimated track.
    pub track: &'a [(f64, f64)],
    /// Track rows right after a ranging fix.
    pub fixes: &'a [(f64, f64)],
    /// Uncertainty ellipses (closed outlines), e.g. from [`ellipse_points`].
    pub ellipses: &'a [Vec<(f64, f64)>],
    /// Anchors: id, x, y.
    pub anchors: &'a [(String, f64, f64)],
}

/// Longer side of a map's plotting area, px.
const MAP_LONG_SIDE_PX: f64 = 1000.0;
/// Shorter side of a map's plotting area at least, px (a corridor stays readable).
const MAP_SHORT_SIDE_MIN_PX: f64 = 300.0;
/// Height of the empty band at the top of a map that holds its legend, px.
const MAP_LEGEND_BAND_PX: f64 = 120.0;

/// The segments of a polyline that joins `points` in order, each at least `min_len` long
/// (shorter steps are merged into the next, so that a walker standing still or a dense
/// track does not become a run of zero-pixel segments). A non-finite point breaks the line.
pub fn pixel_segments(
    points: &[(f64, f64)],
    min_len: f64,
) -> impl Iterator<Item = [(f64, f64); 2]> + '_ {
    let mut from: Option<(f64, f64)> = None;
    points.iter().filter_map(move |&p| {
        if !(p.0.is_finite() && p.1.is_finite()) {
            from = None;
            return None;
        }
        let Some(a) = from else {
            from = Some(p);
            return None;
        };
        if (p.0 - a.0).hypot(p.1 - a.1) < min_len {
            return None;
        }
        from = Some(p);
        Some([a, p])
    })
}

/// Writes a map (PNG, metres on both axes at the same scale): truth in black, the track in
/// blue, fixes as red dots, ellipses in light blue, anchors as green triangles with their ids.
pub fn map_plot(path: &Path, title: &str, layers: &MapLayers) -> Result<()> {
    prepare_png(path)?;
    ensure_font()?;
    let all = layers
        .truth
        .iter()
        .chain(layers.track)
        .chain(layers.fixes)
        .chain(layers.ellipses.iter().flatten())
        .copied()
        .chain(layers.anchors.iter().map(|a| (a.1, a.2)))
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) =
        (f64::INFINITY, -f64::INFINITY, f64::INFINITY, -f64::INFINITY);
    for (x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        return Err(anyhow!("nothing to draw on the map"));
    }
    // One metre is the same number of pixels on both axes: the area's sides follow the
    // extent's aspect, and the shorter extent widens when the area hits its minimum.
    let pad_m = 1.0 + 0.03 * (x1 - x0).max(y1 - y0);
    let (w_m, h_m) = (x1 - x0 + 2.0 * pad_m, y1 - y0 + 2.0 * pad_m);
    let px_per_m = MAP_LONG_SIDE_PX / w_m.max(h_m);
    // A band above the data for the legend, so that it hides nothing.
    let y1 = y1 + MAP_LEGEND_BAND_PX / px_per_m;
    let h_m = h_m + MAP_LEGEND_BAND_PX / px_per_m;
    let (w_px, h_px) = (
        (w_m * px_per_m).max(MAP_SHORT_SIDE_MIN_PX),
        (h_m * px_per_m).max(MAP_SHORT_SIDE_MIN_PX),
    );
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (half_w, half_h) = (w_px / px_per_m / 2.0, h_px / px_per_m / 2.0);
    let (left_px, bottom_px, margin_px, caption_px) = (60u32, 45u32, 15u32, 40u32);
    let size = (
        w_px.round() as u32 + left_px + 2 * margin_px,
        h_px.round() as u32 + bottom_px + 2 * margin_px + caption_px,
    );
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(margin_px)
        .x_label_area_size(bottom_px)
        .y_label_area_size(left_px)
        .build_cartesian_2d(cx - half_w..cx + half_w, cy - half_h..cy + half_h)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("site x (m)")
        .y_desc("site y (m)")
        .label_style(("sans-serif", 14))
        .light_line_style(TRANSPARENT)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    let ellipse_color = RGBColor(150, 190, 240);
    for (i, e) in layers.ellipses.iter().enumerate() {
        let s = chart
            .draw_series(std::iter::once(PathElement::new(
                e.clone(),
                ellipse_color.stroke_width(1),
            )))
            .map_err(|e| anyhow!("{e}"))?;
        if i == 0 {
            s.label("2-sigma ellipse").legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], ellipse_color.stroke_width(1))
            });
        }
    }
    let lines = [
        (layers.truth, BLACK, "truth"),
        (layers.track, RGBColor(30, 90, 200), "track"),
    ];
    for (points, color, label) in lines {
        if points.is_empty() {
            continue;
        }
        // Segment by segment: plotters fills a wide polyline as one polygon, and where a
        // path folds back on itself (a walk there and back) the overlapping parts cancel
        // out, so a long track came out as scattered dots.
        chart
            .draw_series(
                pixel_segments(points, 1.0 / px_per_m)
                    .map(|s| PathElement::new(s.to_vec(), color.stroke_width(2))),
            )
            .map_err(|e| anyhow!("{e}"))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    if !layers.fixes.is_empty() {
        let fix_color = RGBColor(210, 40, 40);
        chart
            .draw_series(
                layers
                    .fixes
                    .iter()
                    .map(|&p| Circle::new(p, 2, fix_color.filled())),
            )
            .map_err(|e| anyhow!("{e}"))?
            .label("after a fix")
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, fix_color.filled()));
    }
    if !layers.anchors.is_empty() {
        let anchor_color = RGBColor(20, 130, 60);
        chart
            .draw_series(
                layers
                    .anchors
                    .iter()
                    .map(|a| TriangleMarker::new((a.1, a.2), 7, anchor_color.filled())),
            )
            .map_err(|e| anyhow!("{e}"))?
            .label("anchor")
            .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 6, anchor_color.filled()));
        chart
            .draw_series(layers.anchors.iter().map(|a| {
                EmptyElement::at((a.1, a.2))
                    + Text::new(
                        a.0.clone(),
                        (7, -16),
                        ("sans-serif", 13).into_font().color(&anchor_color),
                    )
            }))
            .map_err(|e| anyhow!("{e}"))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// The k-sigma ellipse of a 2×2 position covariance around (cx, cy), as `n` points of a closed
/// outline; None when the covariance is not finite and positive semi-definite.
///
/// Eigen-decomposition of the symmetric 2×2 [[a, b], [b, c]]: λ₁,₂ = (a + c)/2 ± √(((a − c)/2)² + b²),
/// the major axis at θ = ½·atan2(2b, a − c); the outline is k·(√λ₁ cos φ·e₁ + √λ₂ sin φ·e₂).
pub fn ellipse_points(
    center: (f64, f64),
    cov: (f64, f64, f64),
    k_sigma: f64,
    n: usize,
) -> Option<Vec<(f64, f64)>> {
    let (a, b, c) = cov;
    let mid = (a + c) / 2.0;
    let rad = (((a - c) / 2.0).powi(2) + b * b).sqrt();
    let (l1, l2) = (mid + rad, mid - rad);
    if !(l1.is_finite()
        && l2 >= -1e-12 * l1.abs().max(1.0)
        && center.0.is_finite()
        && center.1.is_finite())
    {
        return None;
    }
    let (r1, r2) = (k_sigma * l1.max(0.0).sqrt(), k_sigma * l2.max(0.0).sqrt());
    let th = 0.5 * (2.0 * b).atan2(a - c);
    let (st, ct) = th.sin_cos();
    Some(
        (0..=n)
            .map(|i| {
                let (sp, cp) = (std::f64::consts::TAU * i as f64 / n as f64).sin_cos();
                let (u, v) = (r1 * cp, r2 * sp);
                (center.0 + u * ct - v * st, center.1 + u * st + v * ct)
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every outline point d of the k-sigma ellipse satisfies dᵀ·P⁻¹·d = k².
    #[test]
    fn ellipse_outline_lies_at_k_sigma() {
        for (a, b, c) in [
            (4.0, 0.0, 1.0),
            (1.0, 0.0, 4.0),
            (2.0, 1.2, 1.5),
            (0.3, -0.25, 0.4),
        ] {
            let pts = ellipse_points((3.0, -2.0), (a, b, c), 2.0, 36).unwrap();
            assert_eq!(pts.len(), 37);
            let det = a * c - b * b;
            for (x, y) in pts {
                let (dx, dy) = (x - 3.0, y + 2.0);
                let m = (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det;
                assert!((m - 4.0).abs() < 1e-9, "({a},{b},{c}): {m}");
            }
        }
    }

    /// Black pixels of a map that shows only `truth`.
    fn truth_pixels(truth: &[(f64, f64)]) -> usize {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.png");
        let layers = MapLayers {
            truth,
            track: &[],
            fixes: &[],
            ellipses: &[],
            anchors: &[],
        };
        map_plot(&path, "t", &layers).unwrap();
        let mut reader = png::Decoder::new(std::fs::File::open(&path).unwrap())
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        buf[..info.buffer_size()]
            .chunks_exact(3)
            .filter(|c| c == &[0, 0, 0])
            .count()
    }

    /// A walk there and back, and the same walk sampled densely (10,000 points over 20 m,
    /// 2 mm apart, standing still at its ends), draw the line a single pass draws. Drawn as
    /// one wide polyline, the folded walk lost a seventh of the line; a real track, folding
    /// many times, came out as dots.
    #[test]
    fn a_walk_there_and_back_draws_a_whole_line() {
        let once = truth_pixels(&[(0.0, 0.0), (10.0, 0.0)]);
        let folded = truth_pixels(&[(0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (5.0, 0.0), (0.0, 0.0)]);
        let dense: Vec<(f64, f64)> = (0..10_000)
            .map(|i| {
                let s = (i as f64 * 0.002).clamp(0.5, 19.5) - 0.5; // 0 … 19 m of walking
                (if s <= 9.5 { s } else { 19.0 - s } + 0.25, 0.0)
            })
            .collect();
        let dense = truth_pixels(&dense);
        for n in [folded, dense] {
            let ratio = n as f64 / once as f64;
            assert!((0.97..1.03).contains(&ratio), "{n} vs {once}");
        }
    }

    #[test]
    fn pixel_segments_merge_short_steps_and_break_at_gaps() {
        let pts = [
            (0.0, 0.0),
            (0.1, 0.0),
            (1.0, 0.0),
            (f64::NAN, 0.0),
            (5.0, 0.0),
            (5.0, 2.0),
        ];
        let segs: Vec<_> = pixel_segments(&pts, 0.5).collect();
        assert_eq!(
            segs,
            vec![[(0.0, 0.0), (1.0, 0.0)], [(5.0, 0.0), (5.0, 2.0)]]
        );
    }

    #[test]
    fn ellipse_refuses_what_is_not_a_covariance() {
        assert!(ellipse_points((0.0, 0.0), (1.0, 2.0, 1.0), 2.0, 8).is_none());
        assert!(ellipse_points((0.0, 0.0), (f64::NAN, 0.0, 1.0), 2.0, 8).is_none());
        assert!(ellipse_points((f64::INFINITY, 0.0), (1.0, 0.0, 1.0), 2.0, 8).is_none());
        // A degenerate (rank-one) covariance is a segment, still drawable.
        assert!(ellipse_points((0.0, 0.0), (1.0, 1.0, 1.0), 2.0, 8).is_some());
    }
}
