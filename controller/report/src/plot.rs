//! PNG plots with `plotters`, drawn by its bitmap backend with an embedded font (DejaVu Sans
//! from the `dejavu` crate through `ab_glyph`): no system font, fontconfig or freetype needed,
//! so a fresh machine plots as this one does.
//!
//! Two kinds of figure: [`histograms_png`] (grids of log-log histograms, the latency figures)
//! and [`lines_png`] / [`lines_png_with`] (grids of time series with optional horizontal bound
//! lines, background bands and vertical markers, the run reports' figures). Every figure's
//! legend is drawn once, in a column to the right of its panels: never over the data. Tick
//! labels are clean numbers ([`linear_tick_label`], [`log_tick_label`]): no `-0.0`, no
//! `0.30000000000000004`, a log axis labelled at its decades (or 1-2-5) only, `1e4` not
//! `10000.0`.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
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

/// A number with at most 6 significant digits, without trailing zeros (`0.06`, not
/// `0.060000000000000005`).
pub(crate) fn short(v: f64) -> String {
    let s = format!("{v:.5e}");
    match s.split_once('e') {
        Some((m, e)) => {
            let m = m.trim_end_matches('0').trim_end_matches('.');
            match e.parse::<i32>() {
                Ok(e) if (-4..6).contains(&e) => {
                    format!("{}", format!("{m}e{e}").parse::<f64>().unwrap_or(v))
                }
                _ => format!("{m}e{e}"),
            }
        }
        None => s,
    }
}

/// `10^e`, correctly rounded (`10^-3` is `1 / 1000`, the `f64` nearest 0.001, where `powi(-3)`
/// may be one ulp off).
fn pow10(e: i32) -> f64 {
    if e >= 0 {
        10f64.powi(e)
    } else {
        1.0 / 10f64.powi(-e)
    }
}

/// The label of a tick at `v` on a linear axis spanning `span`: `v` rounded to a thousandth of
/// the span's decade (which removes the representation noise of `start + i step`), without
/// trailing zeros; plain where the span's decade is 0.001 to 1e5 (`-0.0015`, `0.25`, `10000`),
/// else in the same `1.5e-5` form on the whole axis; zero is `0`, never `-0`.
pub fn linear_tick_label(v: f64, span: f64) -> String {
    if !v.is_finite() {
        return String::new();
    }
    if !(span > 0.0 && span.is_finite()) {
        return if v == 0.0 { "0".into() } else { short(v) };
    }
    let e_s = span.log10().floor() as i32;
    let q = pow10(e_s - 3);
    let r = (v / q).round() * q;
    if r == 0.0 {
        return "0".into();
    }
    let trim = |m: &str| -> String {
        if m.contains('.') {
            m.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            m.to_string()
        }
    };
    if (-3..6).contains(&e_s) {
        trim(&format!("{:.*}", (3 - e_s).max(0) as usize, r))
    } else {
        let e_v = r.abs().log10().floor() as i32;
        let text = format!("{:.*e}", (e_v - e_s + 3).max(0) as usize, r);
        match text.split_once('e') {
            Some((m, e)) => format!("{}e{e}", trim(m)),
            None => text,
        }
    }
}

/// The label of a tick at `v` on a log axis: `m 10^e` with an integer mantissa written plain
/// from 0.01 to 9000 (`0.3`, `20`, `5000`) and as `me<e>` beyond (`1e4`, `2e-3`); any other
/// value as [`linear_tick_label`] would (6 significant digits, no trailing zeros).
pub fn log_tick_label(v: f64) -> String {
    if !(v > 0.0 && v.is_finite()) {
        return linear_tick_label(v, 0.0);
    }
    let mut e = v.log10().floor() as i32;
    let mut m = v / pow10(e);
    if m >= 10.0 - 1e-9 {
        e += 1;
        m /= 10.0;
    } else if m < 1.0 - 1e-9 {
        e -= 1;
        m *= 10.0;
    }
    let mr = m.round();
    if (m - mr).abs() > 1e-9 * m || mr < 1.0 {
        return short(v);
    }
    let m = mr as i64;
    match e {
        0..=3 => (m * 10i64.pow(e as u32)).to_string(),
        -2..=-1 => format!("{:.*}", (-e) as usize, m as f64 * pow10(e)),
        _ => format!("{m}e{e}"),
    }
}

/// The ticks of a log axis over `[lo, hi]`: `(labelled, light)`. Labelled: the decades when
/// there are at least three (every other one beyond ten), else the 1-2-5 values when there are
/// at least two, else every integer multiple of a decade, else the multiples of the range's
/// own decade; light (grid lines only): every integer multiple of each decade.
pub fn log_ticks(lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    if !(lo > 0.0 && hi > lo && hi.is_finite()) {
        return (Vec::new(), Vec::new());
    }
    let tol = 1e-9;
    let (e0, e1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let mut all: Vec<(i64, f64)> = Vec::new();
    for e in e0..=e1 {
        for m in 1..=9i64 {
            // Each value the f64 nearest m 10^e.
            let v = if e >= 0 {
                m as f64 * pow10(e)
            } else {
                m as f64 / 10f64.powi(-e)
            };
            if v >= lo * (1.0 - tol) && v <= hi * (1.0 + tol) {
                all.push((m, v));
            }
        }
    }
    let light: Vec<f64> = all.iter().map(|(_, v)| *v).collect();
    let pick = |ms: &[i64]| -> Vec<f64> {
        all.iter()
            .filter(|(m, _)| ms.contains(m))
            .map(|(_, v)| *v)
            .collect()
    };
    let decades = pick(&[1]);
    let labelled = if decades.len() >= 3 {
        let every = decades.len().div_ceil(10);
        decades.into_iter().step_by(every).collect()
    } else if pick(&[1, 2, 5]).len() >= 2 {
        pick(&[1, 2, 5])
    } else if light.len() >= 2 {
        light.clone()
    } else {
        // Narrower than one step of its decade: the multiples of the range's decade.
        let step = pow10((hi - lo).log10().floor() as i32);
        let first = (lo / step).ceil() as i64;
        let last = (hi / step).floor() as i64;
        (first..=last).map(|i| i as f64 * step).collect()
    };
    (labelled, light)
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

/// What a legend entry shows beside its text.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Sample {
    /// A stroke (two with a gap for a dashed line).
    Line {
        colour: RGBColor,
        width: u32,
        dashed: bool,
    },
    /// A filled swatch (a background band).
    Fill(RGBColor),
    /// A short vertical dashed stroke (a marker).
    Marker(RGBColor),
    /// No sample: a heading.
    Heading,
}

#[derive(Debug, Clone, PartialEq)]
struct Entry {
    label: String,
    sample: Sample,
}

const LEGEND_FONT: u32 = 12;
const LEGEND_ROW: i32 = 18;
/// The legend's first row, level with the top of the first row's plotting areas.
const LEGEND_TOP: i32 = 40;
/// The sample's width and the gaps around it.
const LEGEND_SAMPLE: i32 = 24;

/// The legend's layout for `entries` in a column of height `h`: its width, and entries per
/// column (a long legend wraps into more columns).
fn legend_layout(entries: &[Entry], h: u32) -> (u32, usize) {
    if entries.is_empty() {
        return (0, 1);
    }
    let font: FontDesc = ("sans-serif", LEGEND_FONT).into_font();
    let text_w = entries
        .iter()
        .map(|e| {
            font.box_size(&e.label)
                .map_or(7 * e.label.chars().count() as u32, |(w, _)| w)
        })
        .max()
        .unwrap_or(0) as i32;
    let col_w = 10 + LEGEND_SAMPLE + 6 + text_w + 14;
    let per_col = ((h as i32 - LEGEND_TOP - 8) / LEGEND_ROW).max(1) as usize;
    let cols = entries.len().div_ceil(per_col);
    ((col_w * cols as i32) as u32, per_col)
}

fn draw_legend(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    entries: &[Entry],
    per_col: usize,
) -> Result<(), String> {
    if entries.is_empty() {
        return Ok(());
    }
    let (w, _) = area.dim_in_pixel();
    let cols = entries.len().div_ceil(per_col);
    let col_w = w as i32 / cols as i32;
    let text = TextStyle::from(("sans-serif", LEGEND_FONT).into_font())
        .pos(Pos::new(HPos::Left, VPos::Center));
    let e = |e: DrawingAreaErrorKind<_>| e.to_string();
    for (n, entry) in entries.iter().enumerate() {
        let x = 10 + col_w * (n / per_col) as i32;
        let y = LEGEND_TOP + LEGEND_ROW * (n % per_col) as i32;
        let tx = match entry.sample {
            Sample::Line {
                colour,
                width,
                dashed,
            } => {
                let style = colour.stroke_width(width);
                if dashed {
                    area.draw(&PathElement::new(vec![(x, y), (x + 9, y)], style))
                        .map_err(e)?;
                    area.draw(&PathElement::new(
                        vec![(x + 14, y), (x + LEGEND_SAMPLE, y)],
                        style,
                    ))
                    .map_err(e)?;
                } else {
                    area.draw(&PathElement::new(
                        vec![(x, y), (x + LEGEND_SAMPLE, y)],
                        style,
                    ))
                    .map_err(e)?;
                }
                x + LEGEND_SAMPLE + 6
            }
            Sample::Fill(colour) => {
                area.draw(&Rectangle::new(
                    [(x, y - 6), (x + LEGEND_SAMPLE, y + 6)],
                    colour.filled(),
                ))
                .map_err(e)?;
                area.draw(&Rectangle::new(
                    [(x, y - 6), (x + LEGEND_SAMPLE, y + 6)],
                    RGBColor(190, 190, 190).stroke_width(1),
                ))
                .map_err(e)?;
                x + LEGEND_SAMPLE + 6
            }
            Sample::Marker(colour) => {
                let mid = x + LEGEND_SAMPLE / 2;
                for (a, b) in [(-7, -3), (0, 4)] {
                    area.draw(&PathElement::new(
                        vec![(mid, y + a), (mid, y + b)],
                        colour.stroke_width(2),
                    ))
                    .map_err(e)?;
                }
                x + LEGEND_SAMPLE + 6
            }
            Sample::Heading => x,
        };
        area.draw(&Text::new(entry.label.clone(), (tx, y), text.clone()))
            .map_err(e)?;
    }
    Ok(())
}

/// A grid of histogram panels (`cols` per row) on log-log axes: each distribution is drawn as
/// a step outline of its counts per log-spaced bin; the distributions' legend to the right of
/// the panels.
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
    let (grid_w, h) = (520 * cols as u32, 360 * rows as u32);
    let mut entries: Vec<Entry> = Vec::new();
    for panel in panels {
        for (j, d) in panel.series.iter().enumerate() {
            let entry = Entry {
                label: d.label.clone(),
                sample: Sample::Line {
                    colour: COLOURS[j % COLOURS.len()],
                    width: 2,
                    dashed: false,
                },
            };
            if !entries.contains(&entry) {
                entries.push(entry);
            }
        }
    }
    let (legend_w, per_col) = legend_layout(&entries, h);
    let root = BitMapBackend::new(path, (grid_w + legend_w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (grid, legend) = root.split_horizontally(grid_w);
    let areas = grid.split_evenly((rows, cols));
    for (area, panel) in areas.iter().zip(panels) {
        let Some((lo, hi, counts)) = bin(panel) else {
            area.titled(&format!("{} (no data)", panel.title), ("sans-serif", 16))
                .map_err(|e| err(&e))?;
            continue;
        };
        let y_max = counts.iter().flatten().copied().max().unwrap_or(1).max(1) as f64 * 2.0;
        let (x_ticks, x_light) = log_ticks(lo, hi);
        let (y_ticks, y_light) = log_ticks(1.0, y_max);
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(8)
            .margin_right(18)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(
                (lo..hi)
                    .log_scale()
                    .with_key_points(x_ticks)
                    .with_light_points(x_light),
                (0.5f64..y_max)
                    .log_scale()
                    .with_key_points(y_ticks)
                    .with_light_points(y_light),
            )
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc("count")
            .x_label_formatter(&|v| log_tick_label(*v))
            .y_label_formatter(&|v| log_tick_label(*v))
            .label_style(("sans-serif", 12))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(&e))?;
        let step = (hi / lo).ln() / BINS as f64;
        let edge = |i: usize| lo * (step * i as f64).exp();
        for (j, c) in counts.iter().enumerate() {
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
                .map_err(|e| err(&e))?;
        }
    }
    draw_legend(&legend, &entries, per_col).map_err(|e| err(&e))?;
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

impl LineStyle {
    fn width_dashed(self) -> (u32, bool) {
        match self {
            LineStyle::Solid => (2, false),
            LineStyle::Thin => (1, false),
            LineStyle::Dashed => (2, true),
        }
    }
}

/// One series of a line panel.
#[derive(Debug, Clone)]
pub struct Line {
    pub label: String,
    /// `(x, y)` points, in order; a non-finite point breaks the line (it is not drawn, and the
    /// points either side of it are not joined).
    pub points: Vec<(f64, f64)>,
    pub style: LineStyle,
    /// Index into the palette (blue, red, green, purple, orange, black, brown, cyan).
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

/// A background band over `[from, to]` of the x axis (a phase of a run), in `fill`, named
/// `label` in the legend (one entry per label).
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    pub from: f64,
    pub to: f64,
    pub fill: (u8, u8, u8),
    pub label: String,
}

/// A vertical line at `at` across the panel (a swap of the schedule), with `label` above the
/// plotting area; all markers share one legend entry, [`Decor::marker_legend`].
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    pub at: f64,
    pub label: String,
}

/// What a line figure draws behind and over every panel's series (on the panels' common x
/// axis): background bands, vertical markers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Decor {
    pub bands: Vec<Band>,
    /// The legend's heading above the bands' entries (`phase (background)`).
    pub band_heading: String,
    pub markers: Vec<Marker>,
    pub marker_legend: String,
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

/// The colour of the markers (swaps).
const MARKER_COLOUR: RGBColor = RGBColor(80, 80, 80);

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

/// The stretches of `points` between non-finite points, each with at least one point.
fn finite_runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    points
        .split(|(x, y)| !(x.is_finite() && y.is_finite()))
        .filter(|s| !s.is_empty())
        .map(<[(f64, f64)]>::to_vec)
        .collect()
}

/// The legend of a line figure: each distinct series once (in the order of the panels), the
/// bounds, the markers, then the bands under their heading; the markers and bands only where
/// one is inside a panel's x range.
fn line_entries(panels: &[LinePanel], decor: &Decor) -> Vec<Entry> {
    let ranges: Vec<(f64, f64)> = panels
        .iter()
        .filter_map(|p| line_range(p).map(|(x, _)| x))
        .collect();
    let shown = |from: f64, to: f64| {
        ranges.iter().any(|(x0, x1)| {
            from.max(*x0) < to.min(*x1) || (from == to && from >= *x0 && from <= *x1)
        })
    };
    let markers = decor.markers.iter().any(|m| shown(m.at, m.at));
    let bands: Vec<&Band> = decor.bands.iter().filter(|b| shown(b.from, b.to)).collect();
    let mut entries: Vec<Entry> = Vec::new();
    let mut add = |entry: Entry| {
        if !entries.contains(&entry) {
            entries.push(entry);
        }
    };
    for panel in panels {
        for line in &panel.lines {
            let (width, dashed) = line.style.width_dashed();
            add(Entry {
                label: line.label.clone(),
                sample: Sample::Line {
                    colour: LINE_COLOURS[line.colour % LINE_COLOURS.len()],
                    width,
                    dashed,
                },
            });
        }
    }
    for panel in panels {
        if panel.bounds.iter().any(|b| b.is_finite()) && !panel.bound_label.is_empty() {
            add(Entry {
                label: panel.bound_label.clone(),
                sample: Sample::Line {
                    colour: RGBColor(110, 110, 110),
                    width: 1,
                    dashed: true,
                },
            });
        }
    }
    if markers && !decor.marker_legend.is_empty() {
        add(Entry {
            label: decor.marker_legend.clone(),
            sample: Sample::Marker(MARKER_COLOUR),
        });
    }
    if !bands.is_empty() && !decor.band_heading.is_empty() {
        add(Entry {
            label: decor.band_heading.clone(),
            sample: Sample::Heading,
        });
    }
    for b in bands {
        let (r, g, bl) = b.fill;
        add(Entry {
            label: b.label.clone(),
            sample: Sample::Fill(RGBColor(r, g, bl)),
        });
    }
    entries
}

/// A grid of line panels (`cols` per row, each `panel_px` pixels): each panel's series over a
/// linear x axis, bounds as grey dashed lines, the legend to the right of the panels.
pub fn lines_png(
    path: &Path,
    panels: &[LinePanel],
    cols: usize,
    panel_px: (u32, u32),
) -> Result<(), PlotError> {
    lines_png_with(path, panels, &Decor::default(), cols, panel_px)
}

/// [`lines_png`] with `decor`'s background bands (behind the grid and the series) and
/// vertical markers (over them, labelled above each plotting area) in every panel.
pub fn lines_png_with(
    path: &Path,
    panels: &[LinePanel],
    decor: &Decor,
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
    let (grid_w, h) = (panel_px.0 * cols as u32, panel_px.1 * rows as u32);
    let entries = line_entries(panels, decor);
    let (legend_w, per_col) = legend_layout(&entries, h);
    let root = BitMapBackend::new(path, (grid_w + legend_w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (grid, legend) = root.split_horizontally(grid_w);
    let areas = grid.split_evenly((rows, cols));
    let marker_text = TextStyle::from(("sans-serif", 11).into_font())
        .color(&MARKER_COLOUR)
        .pos(Pos::new(HPos::Center, VPos::Bottom));
    for (area, panel) in areas.iter().zip(panels) {
        let Some(((x0, x1), (y0, y1))) = line_range(panel) else {
            area.titled(&format!("{} (no data)", panel.title), ("sans-serif", 16))
                .map_err(|e| err(&e))?;
            continue;
        };
        let markers: Vec<&Marker> = decor
            .markers
            .iter()
            .filter(|m| m.at.is_finite() && m.at >= x0 && m.at <= x1)
            .collect();
        // The title, then room between it and the plotting area for the markers' labels.
        let body = area
            .margin(10, 0, 0, 0)
            .titled(&panel.title, ("sans-serif", 16))
            .map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&body)
            .margin(10)
            .margin_top(if markers.is_empty() { 6 } else { 20 })
            .x_label_area_size(38)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(&e))?;
        // The bands first: the grid and the series are drawn over them.
        for b in &decor.bands {
            let (from, to) = (b.from.max(x0), b.to.min(x1));
            if from >= to {
                continue;
            }
            let (r, g, bl) = b.fill;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(from, y0), (to, y1)],
                    RGBColor(r, g, bl).filled(),
                )))
                .map_err(|e| err(&e))?;
        }
        let (xs, ys) = (x1 - x0, y1 - y0);
        let x_fmt = move |v: &f64| linear_tick_label(*v, xs);
        let y_fmt = move |v: &f64| linear_tick_label(*v, ys);
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .label_style(("sans-serif", 12))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(&e))?;
        let grey = RGBColor(110, 110, 110);
        for b in panel.bounds.iter().filter(|b| b.is_finite()) {
            chart
                .draw_series(DashedLineSeries::new(
                    [(x0, *b), (x1, *b)],
                    8,
                    5,
                    grey.stroke_width(1),
                ))
                .map_err(|e| err(&e))?;
        }
        for line in &panel.lines {
            let colour = LINE_COLOURS[line.colour % LINE_COLOURS.len()];
            let (width, dashed) = line.style.width_dashed();
            let style = colour.stroke_width(width);
            for pts in finite_runs(&line.points) {
                if dashed {
                    chart.draw_series(DashedLineSeries::new(pts, 7, 4, style))
                } else {
                    chart.draw_series(LineSeries::new(pts, style))
                }
                .map_err(|e| err(&e))?;
            }
        }
        // The markers over the series, each labelled above the plotting area.
        let mut last_label_end = i32::MIN;
        for m in markers {
            chart
                .draw_series(DashedLineSeries::new(
                    [(m.at, y0), (m.at, y1)],
                    6,
                    4,
                    MARKER_COLOUR.stroke_width(2),
                ))
                .map_err(|e| err(&e))?;
            let (x, y) = chart.backend_coord(&(m.at, y1));
            let (w, _) = root
                .estimate_text_size(&m.label, &marker_text)
                .map_err(|e| err(&e))?;
            // A label that would overlap the previous one is left out (the line stays).
            if x - w as i32 / 2 > last_label_end + 4 {
                root.draw(&Text::new(m.label.clone(), (x, y - 3), marker_text.clone()))
                    .map_err(|e| err(&e))?;
                last_label_end = x + w as i32 / 2;
            }
        }
    }
    draw_legend(&legend, &entries, per_col).map_err(|e| err(&e))?;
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

    #[test]
    fn linear_tick_labels_are_clean() {
        assert_eq!(linear_tick_label(-0.0, 1.0), "0");
        assert_eq!(linear_tick_label(0.0, 1.0), "0");
        assert_eq!(linear_tick_label(2.7755575615628914e-17, 2.4), "0");
        assert_eq!(linear_tick_label(-1.3877787807814457e-17, 0.02), "0");
        assert_eq!(linear_tick_label(0.30000000000000004, 1.2), "0.3");
        assert_eq!(linear_tick_label(0.6000000000000001, 1.2), "0.6");
        assert_eq!(linear_tick_label(-12.0, 24.0), "-12");
        assert_eq!(linear_tick_label(450.0, 450.0), "450");
        assert_eq!(linear_tick_label(10000.0, 5e4), "10000");
        assert_eq!(linear_tick_label(-0.0015000000000000002, 0.004), "-0.0015");
        assert_eq!(linear_tick_label(1.5e-5, 4e-5), "1.5e-5");
        assert_eq!(linear_tick_label(-6.000000000000001, 8.0), "-6");
        assert_eq!(linear_tick_label(0.25, 2.4), "0.25");
        assert_eq!(linear_tick_label(f64::NAN, 1.0), "");
        // A narrow axis: the same form for every tick (not 0.0001 beside 8e-5).
        assert_eq!(linear_tick_label(0.0001, 1.2e-4), "1e-4");
        assert_eq!(linear_tick_label(8e-5f64.next_up(), 1.2e-4), "8e-5");
        assert_eq!(linear_tick_label(-2e-5, 1.2e-4), "-2e-5");
        assert_eq!(linear_tick_label(2e6, 1e6), "2e6");
        assert_eq!(linear_tick_label(2.5e6, 4e6), "2.5e6");
        assert_eq!(linear_tick_label(0.001, 0.004), "0.001");
        assert_eq!(linear_tick_label(-5.0, 0.0), "-5");
    }

    #[test]
    fn log_tick_labels_are_clean() {
        assert_eq!(log_tick_label(0.30000000000000004), "0.3");
        assert_eq!(log_tick_label(10000.0), "1e4");
        assert_eq!(log_tick_label(20000.000000000004), "2e4");
        assert_eq!(log_tick_label(1000.0), "1000");
        assert_eq!(log_tick_label(5000.0), "5000");
        assert_eq!(log_tick_label(100.0), "100");
        assert_eq!(log_tick_label(1.0), "1");
        assert_eq!(log_tick_label(0.1), "0.1");
        assert_eq!(log_tick_label(0.05), "0.05");
        assert_eq!(log_tick_label(0.01), "0.01");
        assert_eq!(log_tick_label(0.005), "5e-3");
        assert_eq!(log_tick_label(0.001), "1e-3");
        assert_eq!(log_tick_label(0.0009999999999999998), "1e-3");
        assert_eq!(log_tick_label(2e5), "2e5");
        assert_eq!(log_tick_label(25.0), "25");
        assert_eq!(log_tick_label(0.0), "0");
    }

    #[test]
    fn log_ticks_are_decades_or_1_2_5() {
        // Five decades: the decades only; grid lines at every integer multiple.
        let (labelled, light) = log_ticks(0.02, 1500.0);
        assert_eq!(labelled, vec![0.1, 1.0, 10.0, 100.0, 1000.0]);
        assert_eq!(light.len(), 8 + 9 * 4 + 1);
        assert!(light.contains(&0.3) && light.contains(&0.02) && light.contains(&1000.0));
        let labels: Vec<String> = labelled.iter().map(|v| log_tick_label(*v)).collect();
        assert_eq!(labels, ["0.1", "1", "10", "100", "1000"]);
        // Two decades: 1-2-5.
        let (labelled, _) = log_ticks(15.0, 900.0);
        assert_eq!(labelled, vec![20.0, 50.0, 100.0, 200.0, 500.0]);
        // Within a decade without two 1-2-5 values: every multiple.
        let (labelled, _) = log_ticks(25.0, 45.0);
        assert_eq!(labelled, vec![30.0, 40.0]);
        // Narrower than a step of its decade: the range's own decade.
        let (labelled, _) = log_ticks(31.5, 38.2);
        assert_eq!(labelled, vec![32.0, 33.0, 34.0, 35.0, 36.0, 37.0, 38.0]);
        // Twelve decades: every other one.
        let (labelled, _) = log_ticks(1e-3, 2e8);
        let labels: Vec<String> = labelled.iter().map(|v| log_tick_label(*v)).collect();
        assert_eq!(labels, ["1e-3", "0.1", "10", "1000", "1e5", "1e7"]);
        assert_eq!(log_ticks(0.0, 1.0), (Vec::new(), Vec::new()));
    }

    #[test]
    fn non_finite_points_break_a_line() {
        let nan = f64::NAN;
        let runs = finite_runs(&[(0.0, 1.0), (1.0, 1.0), (nan, nan), (2.0, 2.0), (3.0, nan)]);
        assert_eq!(runs, vec![vec![(0.0, 1.0), (1.0, 1.0)], vec![(2.0, 2.0)]]);
        assert!(finite_runs(&[(nan, 0.0)]).is_empty());
    }

    #[test]
    fn the_legend_holds_each_series_once_then_bounds_markers_and_bands() {
        let line = |label: &str, colour| Line {
            label: label.into(),
            points: vec![(0.0, 0.0)],
            style: LineStyle::Solid,
            colour,
        };
        let panel = LinePanel {
            title: "t".into(),
            x_label: "s".into(),
            y_label: "m".into(),
            lines: vec![line("a", 0), line("b", 1)],
            bounds: vec![-1.0, 1.0],
            bound_label: "bound".into(),
        };
        let decor = Decor {
            bands: vec![
                Band {
                    from: 0.0,
                    to: 1.0,
                    fill: (1, 2, 3),
                    label: "run".into(),
                },
                Band {
                    from: 2.0,
                    to: 3.0,
                    fill: (1, 2, 3),
                    label: "run".into(),
                },
            ],
            band_heading: "phase".into(),
            markers: vec![Marker {
                at: 0.5,
                label: "x".into(),
            }],
            marker_legend: "swap".into(),
        };
        let mut wide = panel.clone();
        for l in &mut wide.lines {
            l.points.push((4.0, 1.0));
        }
        let labels = |panels: &[LinePanel]| -> Vec<String> {
            line_entries(panels, &decor)
                .into_iter()
                .map(|e| e.label)
                .collect()
        };
        assert_eq!(
            labels(&[wide.clone(), wide]),
            ["a", "b", "bound", "swap", "phase", "run"]
        );
        // Bands and markers outside every panel's x range are not in the legend.
        let mut late = panel;
        for l in &mut late.lines {
            l.points = vec![(3.5, 0.0), (4.0, 1.0)];
        }
        assert_eq!(labels(&[late]), ["a", "b", "bound"]);
    }
}
