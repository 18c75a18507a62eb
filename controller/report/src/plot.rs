//! PNG plots with `plotters`, drawn by its bitmap backend with an embedded font (DejaVu Sans
//! from the `dejavu` crate through `ab_glyph`): no system font, fontconfig or freetype needed,
//! so a fresh machine plots as this one does.
//!
//! Two kinds of figure: [`histograms_png`] (grids of log-log histograms, the latency figures)
//! and [`lines_png`] (grids of time series with optional horizontal bound lines, the run
//! reports' figures).

use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot draw {path}: {what}")]
    Draw { path: String, what: String },
    #[error("nothing to plot in {0}")]
    Empty(String),
}

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        // The font is a constant of the build; a failure here is a broken dependency.
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .unwrap_or_else(|_| panic!("the embedded DejaVu Sans font does not parse"));
    });
}

/// One distribution: `(value, count)` buckets (any order), in the panel's unit.
#[derive(Debug, Clone)]
pub struct Distribution {
    pub label: String,
    pub buckets: Vec<(f64, u64)>,
}

/// One panel of a histogram figure.
#[derive(Debug, Clone)]
pub struct HistogramPanel {
    pub title: String,
    pub x_label: String,
    pub series: Vec<Distribution>,
}

const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// Bins per panel (logarithmically spaced between the smallest and the largest value).
const BINS: usize = 60;

/// Log-spaced bins `[lo, hi]` and each distribution's counts in them.
fn bin(panel: &HistogramPanel) -> Option<(f64, f64, Vec<Vec<u64>>)> {
    let values = panel
        .series
        .iter()
        .flat_map(|d| d.buckets.iter())
        .filter(|(_, n)| *n > 0);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for (v, _) in values {
        lo = lo.min(v.max(1e-3));
        hi = hi.max(*v);
    }
    if !(hi > 0.0 && lo.is_finite()) {
        return None;
    }
    let lo = lo * 0.9;
    let hi = (hi * 1.1).max(lo * 1.5);
    let step = (hi / lo).ln() / BINS as f64;
    let counts = panel
        .series
        .iter()
        .map(|d| {
            let mut c = vec![0u64; BINS];
            for (v, n) in &d.buckets {
                let i = ((v.max(lo) / lo).ln() / step).floor() as usize;
                c[i.min(BINS - 1)] += n;
            }
            c
        })
        .collect();
    Some((lo, hi, counts))
}

/// A grid of histogram panels (`cols` per row) on log-log axes: each distribution is drawn as
/// a step outline of its counts per log-spaced bin.
pub fn histograms_png(
    path: &Path,
    panels: &[HistogramPanel],
    cols: usize,
) -> Result<(), PlotError> {
    register_font();
    let show = path.display().to_string();
    let err = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: show.clone(),
        what: e.to_string(),
    };
    if panels.is_empty() {
        return Err(PlotError::Empty(show));
    }
    let cols = cols.max(1);
    let rows = panels.len().div_ceil(cols);
    let root = BitMapBackend::new(path, (520 * cols as u32, 360 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let areas = root.split_evenly((rows, cols));
    for (area, panel) in areas.iter().zip(panels) {
        let Some((lo, hi, counts)) = bin(panel) else {
            area.titled(&format!("{} (no data)", panel.title), ("sans-serif", 16))
                .map_err(|e| err(&e))?;
            continue;
        };
        let y_max = counts.iter().flatten().copied().max().unwrap_or(1).max(1) as f64 * 2.0;
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d((lo..hi).log_scale(), (0.5f64..y_max).log_scale())
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc("count")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| err(&e))?;
        let step = (hi / lo).ln() / BINS as f64;
        let edge = |i: usize| lo * (step * i as f64).exp();
        for (j, (d, c)) in panel.series.iter().zip(&counts).enumerate() {
            let colour = COLOURS[j % COLOURS.len()];
            let mut pts = Vec::with_capacity(2 * BINS + 2);
            pts.push((edge(0), 0.5));
            for (i, n) in c.iter().enumerate() {
                let y = if *n == 0 { 0.5 } else { *n as f64 };
                pts.push((edge(i), y));
                pts.push((edge(i + 1), y));
            }
            pts.push((edge(BINS), 0.5));
            chart
                .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                .map_err(|e| err(&e))?
                .label(d.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 12))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// How a line is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineStyle {
    Solid,
    /// Dashed (references, the second run of a comparison).
    Dashed,
    /// Solid and thin (true states beside measured ones).
    Thin,
}

/// One series of a line panel.
#[derive(Debug, Clone)]
pub struct Line {
    pub label: String,
    /// `(x, y)` points, in order; non-finite points are left out.
    pub points: Vec<(f64, f64)>,
    pub style: LineStyle,
    /// Index into the palette (blue, red, green, purple, orange, black, ...).
    pub colour: usize,
}

/// One panel of a line figure.
#[derive(Debug, Clone)]
pub struct LinePanel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<Line>,
    /// Horizontal lines drawn in grey dashes (bounds), labelled `bound_label`.
    pub bounds: Vec<f64>,
    pub bound_label: String,
}

/// The palette of [`Line::colour`].
const LINE_COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(0, 0, 0),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
];

/// The data range of a panel, with a margin (never empty).
fn line_range(panel: &LinePanel) -> Option<((f64, f64), (f64, f64))> {
    let pts = panel
        .lines
        .iter()
        .flat_map(|l| l.points.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    let mut any = false;
    for (x, y) in pts {
        any = true;
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if !any {
        return None;
    }
    for b in panel.bounds.iter().filter(|b| b.is_finite()) {
        y0 = y0.min(*b);
        y1 = y1.max(*b);
    }
    let widen = |lo: f64, hi: f64, frac: f64| {
        let span = hi - lo;
        if span > 0.0 {
            (lo - frac * span, hi + frac * span)
        } else {
            let d = if lo.abs() > 0.0 { 0.1 * lo.abs() } else { 1.0 };
            (lo - d, hi + d)
        }
    };
    let (x0, x1) = widen(x0, x1, 0.0);
    let (y0, y1) = widen(y0, y1, 0.06);
    Some(((x0, x1), (y0, y1)))
}

/// A grid of line panels (`cols` per row, each `panel_px` pixels): each panel's series over a
/// linear x axis, bounds as grey dashed lines, a legend in the upper right.
pub fn lines_png(
    path: &Path,
    panels: &[LinePanel],
    cols: usize,
    panel_px: (u32, u32),
) -> Result<(), PlotError> {
    register_font();
    let show = path.display().to_string();
    let err = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: show.clone(),
        what: e.to_string(),
    };
    if panels.is_empty() {
        return Err(PlotError::Empty(show));
    }
    let cols = cols.clamp(1, panels.len());
    let rows = panels.len().div_ceil(cols);
    let root = BitMapBackend::new(path, (panel_px.0 * cols as u32, panel_px.1 * rows as u32))
        .into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let areas = root.split_evenly((rows, cols));
    for (area, panel) in areas.iter().zip(panels) {
        let Some(((x0, x1), (y0, y1))) = line_range(panel) else {
            area.titled(&format!("{} (no data)", panel.title), ("sans-serif", 16))
                .map_err(|e| err(&e))?;
            continue;
        };
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(38)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .label_style(("sans-serif", 12))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(&e))?;
        let grey = RGBColor(110, 110, 110);
        for (i, b) in panel.bounds.iter().filter(|b| b.is_finite()).enumerate() {
            let s = chart
                .draw_series(DashedLineSeries::new(
                    [(x0, *b), (x1, *b)],
                    8,
                    5,
                    grey.stroke_width(1),
                ))
                .map_err(|e| err(&e))?;
            if i == 0 && !panel.bound_label.is_empty() {
                s.label(panel.bound_label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], grey.stroke_width(1))
                });
            }
        }
        for line in &panel.lines {
            let colour = LINE_COLOURS[line.colour % LINE_COLOURS.len()];
            let pts: Vec<(f64, f64)> = line
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            let (width, dashed) = match line.style {
                LineStyle::Solid => (2, false),
                LineStyle::Thin => (1, false),
                LineStyle::Dashed => (2, true),
            };
            let style = colour.stroke_width(width);
            let drawn = if dashed {
                chart.draw_series(DashedLineSeries::new(pts, 7, 4, style))
            } else {
                chart.draw_series(LineSeries::new(pts, style))
            };
            // The legend's sample: one stroke, or two with a gap for a dashed line.
            let gap = if dashed { 5 } else { 0 };
            drawn
                .map_err(|e| err(&e))?
                .label(line.label.as_str())
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (7, 0)], colour.stroke_width(width))
                        + PathElement::new(vec![(7 + gap, 0), (20, 0)], colour.stroke_width(width))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 12))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_cover_every_count() {
        let p = HistogramPanel {
            title: "t".into(),
            x_label: "us".into(),
            series: vec![
                Distribution {
                    label: "a".into(),
                    buckets: vec![(1.0, 5), (10.0, 3), (100.0, 1)],
                },
                Distribution {
                    label: "b".into(),
                    buckets: vec![(2.0, 7)],
                },
            ],
        };
        let (lo, hi, c) = bin(&p).unwrap();
        assert!(lo < 1.0 && hi > 100.0);
        assert_eq!(c[0].iter().sum::<u64>(), 9);
        assert_eq!(c[1].iter().sum::<u64>(), 7);
        assert_eq!(c[0].iter().find(|n| **n > 0), Some(&5));
        assert_eq!(c[0].iter().rev().find(|n| **n > 0), Some(&1));
    }

    #[test]
    fn writes_a_png() {
        let dir = std::env::temp_dir().join(format!("robotctl-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("h.png");
        let panel = |t: &str| HistogramPanel {
            title: t.into(),
            x_label: "latency (µs)".into(),
            series: vec![Distribution {
                label: "loop".into(),
                buckets: (1..200).map(|i| (f64::from(i), 1000 / i as u64)).collect(),
            }],
        };
        let empty = HistogramPanel {
            title: "empty".into(),
            x_label: "µs".into(),
            series: vec![],
        };
        histograms_png(&path, &[panel("a"), panel("b"), empty], 2).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(
            bytes.len() > 5_000,
            "a plot, not a blank image: {} bytes",
            bytes.len()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn line_ranges_take_bounds_and_survive_constant_data() {
        let panel = |points: Vec<(f64, f64)>, bounds: Vec<f64>| LinePanel {
            title: "t".into(),
            x_label: "s".into(),
            y_label: "m".into(),
            lines: vec![Line {
                label: "a".into(),
                points,
                style: LineStyle::Solid,
                colour: 0,
            }],
            bounds,
            bound_label: "bound".into(),
        };
        let ((x0, x1), (y0, y1)) =
            line_range(&panel(vec![(0.0, 1.0), (2.0, 3.0)], vec![-5.0, 5.0])).unwrap();
        assert_eq!((x0, x1), (0.0, 2.0));
        assert!(y0 < -5.0 && y1 > 5.0);
        let (_, (y0, y1)) = line_range(&panel(vec![(0.0, 0.0), (1.0, 0.0)], vec![])).unwrap();
        assert!(y0 < 0.0 && y1 > 0.0);
        assert!(line_range(&panel(vec![(f64::NAN, 1.0)], vec![])).is_none());
    }

    #[test]
    fn writes_a_line_png() {
        let dir = std::env::temp_dir().join(format!("robotctl-lines-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("l.png");
        let p = LinePanel {
            title: "sine".into(),
            x_label: "t (s)".into(),
            y_label: "x (m)".into(),
            lines: vec![
                Line {
                    label: "x".into(),
                    points: (0..200)
                        .map(|i| (i as f64 * 0.01, (i as f64 * 0.1).sin()))
                        .collect(),
                    style: LineStyle::Solid,
                    colour: 0,
                },
                Line {
                    label: "x_ref".into(),
                    points: (0..200)
                        .map(|i| (i as f64 * 0.01, (i as f64 * 0.1).cos()))
                        .collect(),
                    style: LineStyle::Dashed,
                    colour: 5,
                },
            ],
            bounds: vec![-1.5, 1.5],
            bound_label: "bound".into(),
        };
        lines_png(&path, &[p.clone(), p], 2, (400, 300)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(bytes.len() > 5_000, "{} bytes", bytes.len());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
