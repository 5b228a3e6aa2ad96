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
