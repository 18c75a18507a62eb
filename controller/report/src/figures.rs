//! The figures of a report or a comparison of recorded runs.
//!
//! A report reads a run directory (see [`crate::launch`]: `summary.json`, the trace, the
//! config copy, the gain table copy, `histograms.json`) and writes PNG figures
//! ([`crate::plot`]) and a static `report.html` (no script, no network, relative image links)
//! into `RUN_DIR/report/`. The figures, as the thesis draws them:
//!
//! - `tracking_x<i>.png`: prescribed (`x_ref`) against actual, per state, the measured (or
//!   estimated) state the law used and, where the plant reported it, the true state; the
//!   maximum deviation over the motion in the title (tracker chapter Figs. 3.1a-3.10); where the
//!   run recorded the true state between the samples (`truth.csv`), the continuous reference
//!   `x_r(t)` (`reference.csv`) instead of its samples, the true state every resolution drawn
//!   over the sampled lines, and the maximum over t beside the one at the samples;
//! - `error.png`: the tracking error `x - x_ref` per state (and `true - x_r(t)` between the
//!   samples);
//! - `input.png`: each input with its bounds `±u_max` (from the config copy), and beside it the
//!   ideal input, the table's `u_ff` at each tick's period and `k` (LQG chapter, Fig. 5b);
//! - `gains.png`: the feedback gains `K_k` over time, from the gain table copy (Figs. 3.1c,
//!   3.5c-d), on the periods the run applied;
//! - `contact_force.png`: the contact force, where the samples carried one (the linear motor);
//! - `histograms.png`: the latency/jitter histograms (`histograms.json`).
//!
//! In a report, the run's measured state, error, input and applied gains are drawn in one
//! colour per schedule in force (a trace row's period and table id: `T = 100 ms`), a swap
//! (the schedule changing between consecutive rows) is a dashed vertical line labelled with
//! the new period, and the phases (disarmed, approach, armed, run, hold, done, tripped) are
//! light background bands, named in the legend (to the right of the panels). A comparison
//! ([`compare`]) draws the same figures with both runs' series (the first solid, the second
//! dashed, each run in its colour) into a directory of its own, with `compare.html`: both
//! runs' swaps as markers, the first run's phases as bands.
//!
//! Time axes are motion time: plant time from the first tick of the scheduled motion (the
//! approach, if any, is at negative times), so runs with different approaches line up. A wait
//! for `arm` (`launch --wait`: disarmed rows before the approach) longer than
//! [`WAIT_SHOWN_S`] is cut to its last [`WAIT_SHOWN_S`], and the figures' captions say so.

use crate::plot::{
    Band, Decor, Distribution, HistogramPanel, Line, LinePanel, LineStyle, Marker, histograms_png,
    lines_png_with, short,
};
use crate::run::{Figure, ReportError, RunData, axis_names};
use runtime::telemetry::FIGURES;
use runtime::trace::TraceData;
use runtime::types::{Phase, TraceRow};
use std::fmt::Write as _;
use std::ops::Range;
use std::path::Path;

fn motion_time(run: &RunData, plant_time_ns: u64) -> f64 {
    time_from(run.t0_ns, plant_time_ns)
}

fn time_from(t0_ns: u64, plant_time_ns: u64) -> f64 {
    (plant_time_ns as f64 - t0_ns as f64) * 1e-9
}

/// The seconds of a leading wait for `arm` the time plots keep (the rest is cut).
pub const WAIT_SHOWN_S: f64 = 0.5;

/// The schedule a tick applied: its period and its table's id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Schedule {
    pub period_ns: u64,
    pub table_id: u64,
}

impl Schedule {
    fn of(row: &TraceRow) -> Self {
        Schedule {
            period_ns: row.period_ns,
            table_id: row.table_id,
        }
    }

    /// `T = 100 ms`, and the table's id where the run applied more than one table.
    pub(crate) fn name(self, several_tables: bool) -> String {
        let mut s = format!("T = {} ms", short(self.period_ns as f64 * 1e-6));
        if several_tables {
            let _ = write!(s, ", table {:016x}", self.table_id);
        }
        s
    }
}

/// The stretches of consecutive rows under one schedule, in order: each schedule with its
/// rows' index range (a schedule applied twice, with another between, has two stretches).
pub(crate) fn schedule_stretches(rows: &[TraceRow]) -> Vec<(Schedule, Range<usize>)> {
    let mut out: Vec<(Schedule, Range<usize>)> = Vec::new();
    for (i, row) in rows.iter().enumerate() {
        let s = Schedule::of(row);
        match out.last_mut() {
            Some((last, range)) if *last == s => range.end = i + 1,
            _ => out.push((s, i..i + 1)),
        }
    }
    out
}

/// The swaps: each row whose schedule is not its predecessor's, as its index with the
/// schedules before and after it.
pub(crate) fn swaps(rows: &[TraceRow]) -> Vec<(usize, Schedule, Schedule)> {
    rows.windows(2)
        .enumerate()
        .filter_map(|(i, w)| {
            let (a, b) = (Schedule::of(&w[0]), Schedule::of(&w[1]));
            (a != b).then_some((i + 1, a, b))
        })
        .collect()
}

/// The stretches of consecutive rows in one phase, in motion time (origin `t0_ns`): each from
/// its first row to the next stretch's first row, the last to its last row.
pub(crate) fn phase_stretches(rows: &[TraceRow], t0_ns: u64) -> Vec<(Phase, f64, f64)> {
    let mut out: Vec<(Phase, f64, f64)> = Vec::new();
    for row in rows {
        let t = time_from(t0_ns, row.plant_time_ns);
        match out.last_mut() {
            Some((p, _, to)) if *p == row.phase => *to = t,
            _ => {
                if let Some((_, _, to)) = out.last_mut() {
                    *to = t;
                }
                out.push((row.phase, t, t));
            }
        }
    }
    out
}

/// The first row the time plots show, and the seconds cut before it: a leading disarmed wait
/// (`launch --wait`, before `arm`) longer than [`WAIT_SHOWN_S`] is cut to its last
/// [`WAIT_SHOWN_S`] before the first row of another phase; a trace that is all disarmed is not
/// cut.
pub(crate) fn shown_from(rows: &[TraceRow]) -> (usize, f64) {
    let Some(first) = rows.first() else {
        return (0, 0.0);
    };
    let Some(active) = rows.iter().position(|r| r.phase != Phase::Disarmed) else {
        return (0, 0.0);
    };
    let t_active = rows[active].plant_time_ns as f64 * 1e-9;
    let from = rows[..active]
        .iter()
        .position(|r| t_active - r.plant_time_ns as f64 * 1e-9 <= WAIT_SHOWN_S + 1e-9)
        .unwrap_or(active);
    // In f64: a plant restarted during the wait starts its time again (never an underflow).
    let cut = (rows[from].plant_time_ns as f64 - first.plant_time_ns as f64).max(0.0) * 1e-9;
    (from, cut)
}

/// A phase's background band: its fill and its name in the legend.
fn phase_shade(p: Phase) -> ((u8, u8, u8), &'static str) {
    match p {
        Phase::Disarmed => ((222, 222, 222), "disarmed (waiting for arm)"),
        Phase::Approach => ((255, 236, 179), "approach (to the start)"),
        Phase::Armed => ((207, 226, 243), "armed (at the start, waiting)"),
        Phase::Run => ((236, 246, 236), "run (the motion)"),
        Phase::Hold => ((255, 214, 170), "hold"),
        Phase::Done => ((230, 222, 245), "done (holding the end)"),
        Phase::ApproachTimedOut => ((248, 200, 200), "approach timed out"),
        Phase::Tripped => ((248, 200, 200), "tripped (safe action)"),
    }
}

/// The colours of a run's schedules, in the order it first applied them (blue, red, purple,
/// brown, cyan: not the reference's black, the true state's green or orange).
const SCHEDULE_COLOURS: [usize; 5] = [0, 1, 3, 6, 7];

/// One run's trace as the time plots draw it.
struct View<'a> {
    /// The motion's first tick, plant time (the origin of the time axes).
    t0_ns: u64,
    /// The run's tag in a comparison.
    tag: String,
    /// The rows drawn: a leading wait for `arm` cut ([`shown_from`]).
    rows: &'a [TraceRow],
    /// Seconds of that wait not shown.
    cut_s: f64,
    stretches: Vec<(Schedule, Range<usize>)>,
    /// Each schedule the rows applied, with its colour and name, in order of first use.
    schedules: Vec<(Schedule, usize, String)>,
}

impl<'a> View<'a> {
    fn new(all: &'a [TraceRow], t0_ns: u64, tag: &str) -> Self {
        let (from, cut_s) = shown_from(all);
        let rows = &all[from..];
        let stretches = schedule_stretches(rows);
        let mut firsts: Vec<Schedule> = Vec::new();
        for (s, _) in &stretches {
            if !firsts.contains(s) {
                firsts.push(*s);
            }
        }
        let several_tables = firsts.iter().any(|s| s.table_id != firsts[0].table_id);
        let schedules = firsts
            .iter()
            .enumerate()
            .map(|(i, s)| {
                (
                    *s,
                    SCHEDULE_COLOURS[i % SCHEDULE_COLOURS.len()],
                    s.name(several_tables),
                )
            })
            .collect();
        View {
            t0_ns,
            tag: tag.to_string(),
            rows,
            cut_s,
            stretches,
            schedules,
        }
    }

    fn time(&self, row: &TraceRow) -> f64 {
        time_from(self.t0_ns, row.plant_time_ns)
    }

    /// The colour of the first schedule of period `p`.
    fn period_colour(&self, p: u64) -> Option<usize> {
        self.schedules
            .iter()
            .find(|(s, _, _)| s.period_ns == p)
            .map(|(_, c, _)| *c)
    }
}

/// A run with a trace, and its view.
struct Traced<'a> {
    ri: usize,
    r: &'a RunData,
    t: &'a TraceData,
    v: View<'a>,
}

/// `f`'s values at `v`'s rows as lines. One line (`label`, in `colour`) unless `split` and the
/// rows applied several schedules: then one per schedule (`label, T = .. ms`, in its colour),
/// each of its stretches running on to the next stretch's first point (`held`: the zero-order
/// hold of its last value ends there), so the curve is continuous and changes colour at each
/// swap.
fn by_schedule(
    v: &View,
    split: bool,
    label: &str,
    (style, colour): (LineStyle, usize),
    held: bool,
    f: &dyn Fn(&TraceRow) -> Option<f64>,
) -> Vec<Line> {
    let point = |row: &TraceRow| f(row).map(|y| (v.time(row), y));
    if !split || v.schedules.len() < 2 {
        let pts = v.rows.iter().filter_map(point);
        return vec![Line {
            label: label.to_string(),
            points: if held { staircase(pts) } else { pts.collect() },
            style,
            colour,
        }];
    }
    v.schedules
        .iter()
        .map(|(s, c, name)| {
            let mut points = Vec::new();
            for (_, range) in v.stretches.iter().filter(|(x, _)| x == s) {
                if !points.is_empty() {
                    points.push((f64::NAN, f64::NAN));
                }
                let seg = v.rows[range.clone()].iter().filter_map(point);
                let next = v.rows.get(range.end);
                if held {
                    let end = next.map(|row| (v.time(row), f64::NAN));
                    points.extend(staircase(seg.chain(end)));
                } else {
                    points.extend(seg.chain(next.and_then(point)));
                }
            }
            Line {
                label: format!("{label}, {name}"),
                points,
                style,
                colour: *c,
            }
        })
        .collect()
}

/// The bands and markers of the time plots: the first view's phases, every view's swaps.
fn decor(views: &[&View], n: usize) -> Decor {
    let mut d = Decor {
        marker_legend: "swap (the new schedule from here)".into(),
        ..Decor::default()
    };
    if let Some(v) = views.first() {
        d.band_heading = if n == 1 {
            "phase (background):".into()
        } else {
            format!("phase of {} (background):", v.tag)
        };
        for (p, from, to) in phase_stretches(v.rows, v.t0_ns) {
            let (fill, name) = phase_shade(p);
            let label = if p == Phase::Disarmed && v.cut_s > 0.0 && from <= v.time(&v.rows[0]) {
                format!("{name}; {:.1} s before not shown", v.cut_s)
            } else {
                name.to_string()
            };
            d.bands.push(Band {
                from,
                to,
                fill,
                label,
            });
        }
    }
    for v in views {
        for (i, _, to) in swaps(v.rows) {
            let name = v
                .schedules
                .iter()
                .find(|(s, _, _)| *s == to)
                .map_or_else(String::new, |(_, _, name)| name.clone());
            let name = name.trim_start_matches("T = ");
            d.markers.push(Marker {
                at: v.time(&v.rows[i]),
                label: if n == 1 {
                    format!("→{name}")
                } else {
                    format!("{} →{name}", v.tag)
                },
            });
        }
    }
    d
}

/// What the time plots' captions add: the wait cut, the swaps.
fn caption_note(views: &[&View], n: usize) -> String {
    let mut s = String::new();
    for v in views {
        let who = if n == 1 {
            String::new()
        } else {
            format!("{}: ", v.tag)
        };
        if v.cut_s > 0.0 {
            let _ = write!(
                s,
                " {}",
                capitalized(&format!(
                    "{who}the wait for arm (disarmed) is cut to its last {} s ({:.2} s not shown).",
                    short(WAIT_SHOWN_S),
                    v.cut_s
                ))
            );
        }
        let sw = swaps(v.rows);
        if !sw.is_empty() {
            let at: Vec<String> = sw
                .iter()
                .map(|(i, _, to)| {
                    format!(
                        "{} s to {}",
                        short(v.time(&v.rows[*i])),
                        to.name(
                            v.schedules
                                .iter()
                                .any(|(s, _, _)| s.table_id != to.table_id)
                        )
                    )
                })
                .collect();
            let _ = write!(
                s,
                " {}",
                capitalized(&format!(
                    "{who}swaps (dashed vertical lines) at {}; one colour per schedule.",
                    at.join(", ")
                ))
            );
        }
    }
    s
}

/// `s` with its first letter upper case (a sentence of a caption).
fn capitalized(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

/// The style and colour of series `which` (reference, measured, true at the samples, true
/// between the samples) of run `r` of a figure.
fn series(r: usize, runs: usize, which: usize) -> (LineStyle, usize) {
    match (runs, which) {
        // The true state between the samples: thin, orange for one run.
        (1, 3) => (LineStyle::Thin, 4),
        (_, 3) => (LineStyle::Thin, [4, 6, 7, 3][r % 4]),
        // One run: reference black dashed, measured blue, true green thin.
        (1, 0) => (LineStyle::Dashed, 5),
        (1, 1) => (LineStyle::Solid, 0),
        (1, _) => (LineStyle::Thin, 2),
        // Several: each run in its colour, the reference dashed.
        (_, 0) => (LineStyle::Dashed, if r == 0 { 5 } else { 6 }),
        (_, 1) => (LineStyle::Solid, [0, 1, 2, 3][r % 4]),
        (_, _) => (LineStyle::Thin, [7, 4, 3, 2][r % 4]),
    }
}

fn fmt_e(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".to_string(), |v| format!("{v:.3e}"))
}

/// The figures of `runs` (one for a report, two for a comparison), written into `out`.
pub fn figures(runs: &[RunData], out: &Path) -> Result<Vec<Figure>, ReportError> {
    std::fs::create_dir_all(out).map_err(|error| ReportError::Io {
        action: "create",
        path: out.to_owned(),
        error,
    })?;
    let mut figs = Vec::new();
    let n = runs.len();
    let name = |r: &RunData, what: &str| {
        if n == 1 {
            what.to_string()
        } else {
            format!("{} {}: {what}", r.tag, r.label)
        }
    };
    let traced: Vec<Traced> = runs
        .iter()
        .enumerate()
        .filter_map(|(ri, r)| {
            r.trace.as_ref().map(|t| Traced {
                ri,
                r,
                t,
                v: View::new(&t.rows, r.t0_ns, &r.tag),
            })
        })
        .collect();
    let views: Vec<&View> = traced.iter().map(|x| &x.v).collect();
    // One colour per schedule in a report; a comparison's colours are its runs'.
    let split = n == 1;
    if let Some(x0) = traced.first() {
        let (r0, t0) = (x0.r, x0.t);
        let (states, inputs) = axis_names(&r0.model, t0.nx, t0.nu);
        let t_label = "motion time (s), 0 at the motion's first tick";
        let decor = decor(&views, n);
        let note = caption_note(&views, n);
        // Prescribed against actual, per state.
        for (i, (sname, unit)) in states.iter().enumerate() {
            let mut lines = Vec::new();
            let mut devs = Vec::new();
            for x in &traced {
                let (ri, r, t, v) = (&x.ri, x.r, x.t, &x.v);
                let pts =
                    |f: &dyn Fn(&runtime::types::TraceRow) -> Option<f64>| -> Vec<(f64, f64)> {
                        v.rows
                            .iter()
                            .filter_map(|row| {
                                f(row).map(|y| (motion_time(r, row.plant_time_ns), y))
                            })
                            .collect()
                    };
                // The second run's reference only where it differs from the first's.
                let draw_ref = *ri == traced[0].ri || {
                    let a = &traced[0].t.rows;
                    a.len() != t.rows.len()
                        || a.iter()
                            .zip(&t.rows)
                            .any(|(p, q)| (p.x_ref[i] - q.x_ref[i]).abs() > 1e-12)
                };
                // With the true state between the samples: the continuous reference (Figs.
                // 3.1a-3.5a draw x_r(t), not its samples joined by lines).
                let continuous = r.truth.as_ref().zip(r.reference.as_ref());
                if draw_ref {
                    let (style, colour) = series(*ri, n, 0);
                    lines.push(match continuous {
                        Some((_, reference)) if i < reference.n_states() => Line {
                            label: name(r, "prescribed x_r(t)"),
                            points: reference_points(r, v.rows, reference, i),
                            style,
                            colour,
                        },
                        _ => Line {
                            label: name(r, "prescribed x_ref"),
                            points: pts(&|row| Some(row.x_ref[i])),
                            style,
                            colour,
                        },
                    });
                }
                lines.extend(by_schedule(
                    v,
                    split,
                    &name(
                        r,
                        if r.estimated {
                            "actual (estimated, the law's x^)"
                        } else {
                            "actual (measured)"
                        },
                    ),
                    series(*ri, n, 1),
                    false,
                    &|row| Some(row.x[i]),
                ));
                if t.rows.iter().any(|row| row.true_x.is_some()) {
                    let (style, colour) = series(*ri, n, 2);
                    lines.push(Line {
                        label: name(r, "true state"),
                        points: pts(&|row| row.true_x.map(|x| x[i])),
                        style,
                        colour,
                    });
                }
                // Over the sampled lines, which join the samples straight.
                if let Some((truth, _)) = continuous
                    && i < truth.n_states
                {
                    let (style, colour) = series(*ri, n, 3);
                    lines.push(Line {
                        label: name(r, "true state between the samples"),
                        points: truth_points(r, v.rows, truth, i),
                        style,
                        colour,
                    });
                }
                let max = r.summary.tracking_error_max.get(i).copied();
                let mut d = format!("max |dev| {}", fmt_e(max));
                if let Some(e) = crate::intersample::true_error_max_at_samples(t, i) {
                    let _ = write!(d, " (true {e:.3e}");
                    match r
                        .summary
                        .inter_sample
                        .as_ref()
                        .and_then(|b| b.deviation.as_ref())
                        .and_then(|dev| dev.true_error_max.get(i))
                    {
                        Some(over_t) => {
                            let _ = write!(d, ", over t {over_t:.3e})");
                        }
                        None => d.push(')'),
                    }
                }
                if n > 1 {
                    d = format!("{} {d}", r.tag);
                }
                devs.push(d);
            }
            let title = format!(
                "{sname} ({unit}): prescribed vs actual, {}",
                devs.join("; ")
            );
            let file = format!("tracking_x{}.png", i + 1);
            lines_png_with(
                &out.join(&file),
                &[LinePanel {
                    title,
                    x_label: t_label.into(),
                    y_label: format!("{sname} ({unit})"),
                    lines,
                    bounds: Vec::new(),
                    bound_label: String::new(),
                }],
                &decor,
                1,
                (900, 480),
            )?;
            figs.push(Figure {
                file,
                caption: format!("{sname}: prescribed against actual.{note}"),
            });
        }
        // Tracking error.
        let panels: Vec<LinePanel> = states
            .iter()
            .enumerate()
            .map(|(i, (sname, unit))| {
                let mut lines = Vec::new();
                let mut rms = Vec::new();
                for x in &traced {
                    let (ri, r, t, v) = (&x.ri, x.r, x.t, &x.v);
                    let (style, colour) = series(*ri, n, 1);
                    let style = if *ri == traced[0].ri {
                        style
                    } else {
                        LineStyle::Dashed
                    };
                    lines.extend(by_schedule(
                        v,
                        split,
                        &name(r, "x - x_ref"),
                        (style, colour),
                        false,
                        &|row| Some(row.x[i] - row.x_ref[i]),
                    ));
                    if t.rows.iter().any(|row| row.true_x.is_some()) {
                        let (style, colour) = series(*ri, n, 2);
                        lines.push(Line {
                            label: name(r, "true - x_ref"),
                            points: t_rows_true_error(r, v.rows, i),
                            style,
                            colour,
                        });
                    }
                    if let (Some(truth), Some(reference)) = (&r.truth, &r.reference)
                        && i < truth.n_states.min(reference.n_states())
                    {
                        let (style, colour) = series(*ri, n, 3);
                        lines.push(Line {
                            label: name(r, "true - x_r(t) between the samples"),
                            points: truth_error_points(r, v.rows, truth, reference, i),
                            style,
                            colour,
                        });
                    }
                    rms.push(fmt_e(r.summary.tracking_error_rms.get(i).copied()));
                }
                LinePanel {
                    title: format!("{sname} error, RMS {} {unit}", rms.join(" / ")),
                    x_label: t_label.into(),
                    y_label: format!("e ({unit})"),
                    lines,
                    bounds: Vec::new(),
                    bound_label: String::new(),
                }
            })
            .collect();
        lines_png_with(&out.join("error.png"), &panels, &decor, 2, (640, 380))?;
        figs.push(Figure {
            file: "error.png".into(),
            caption: format!("Tracking error x - x_ref per state.{note}"),
        });
        // Inputs with their bounds.
        let panels: Vec<LinePanel> = inputs
            .iter()
            .enumerate()
            .map(|(j, uname)| {
                let mut lines = Vec::new();
                let mut peaks = Vec::new();
                for x in &traced {
                    let (ri, r, v) = (&x.ri, x.r, &x.v);
                    let (_, colour) = series(*ri, n, 1);
                    let style = if *ri == traced[0].ri {
                        LineStyle::Solid
                    } else {
                        LineStyle::Dashed
                    };
                    lines.extend(by_schedule(
                        v,
                        split,
                        &name(r, "u (held over each period)"),
                        (style, colour),
                        true,
                        &|row| Some(row.u[j]),
                    ));
                    // The ideal input beside the applied one (the LQG chapter's Fig. 5b): the
                    // table's u_ff of each tick's period and k, over the motion.
                    if let Some(ideal) = r
                        .table
                        .as_ref()
                        .and_then(|table| ideal_input(table, r.t0_ns, v.rows, j))
                    {
                        let (_, colour) = series(*ri, n, 0);
                        lines.push(Line {
                            label: name(r, "ideal u_ff (the table's)"),
                            points: ideal,
                            style: LineStyle::Dashed,
                            colour,
                        });
                    }
                    peaks.push(fmt_e(r.summary.input_abs_max.get(j).copied()));
                }
                let bound = r0.u_max.get(j).copied();
                LinePanel {
                    title: format!(
                        "{uname}: max |u| {}, bound {}",
                        peaks.join(" / "),
                        bound.map_or("n/a".into(), short)
                    ),
                    x_label: t_label.into(),
                    y_label: uname.clone(),
                    lines,
                    bounds: bound.map(|b| vec![-b, b]).unwrap_or_default(),
                    bound_label: "±u_max".into(),
                }
            })
            .collect();
        lines_png_with(&out.join("input.png"), &panels, &decor, 1, (900, 360))?;
        figs.push(Figure {
            file: "input.png".into(),
            caption: format!("Inputs with their bounds.{note}"),
        });
        // The gains over time, from the table copies: one panel per entry K[i][j] that is not
        // zero throughout (units: the input's per the state's).
        let mut panels = Vec::new();
        let open = traced.iter().any(|x| x.r.summary.open_loop);
        // A comparison's gains: one colour per period (the first run solid, the second dashed).
        let mut compared_periods: Vec<u64> = Vec::new();
        for x in &traced {
            for row in x.v.rows.iter().filter(|row| row.phase == Phase::Run) {
                if !compared_periods.contains(&row.period_ns) {
                    compared_periods.push(row.period_ns);
                }
            }
        }
        for (j, uname) in inputs.iter().enumerate() {
            for (s_i, (sname, sunit)) in states.iter().enumerate() {
                let mut lines = Vec::new();
                for x in &traced {
                    let (ri, r, v) = (&x.ri, x.r, &x.v);
                    let Some(table) = &r.table else { continue };
                    let nx = table.header.n_states as usize;
                    let nu = table.header.n_inputs as usize;
                    if j >= nu || s_i >= nx {
                        continue;
                    }
                    // The periods the motion applied, in the order it first applied them.
                    let mut periods: Vec<u64> = Vec::new();
                    for row in v.rows.iter().filter(|row| row.phase == Phase::Run) {
                        if !periods.contains(&row.period_ns) {
                            periods.push(row.period_ns);
                        }
                    }
                    let several = periods.len() > 1;
                    for p in periods {
                        let Some(pt) = table.period(p) else { continue };
                        let horizon = pt.horizon as usize;
                        // At the table's instants t_k (k T, or an unequally sampled one's).
                        let times = pt.times_ns();
                        let pts: Vec<(f64, f64)> = (0..horizon)
                            .map(|k| (times[k] as f64 * 1e-9, gain_entry(pt, k, nx, nu, j, s_i)))
                            .collect();
                        if pts.iter().all(|(_, g)| *g == 0.0) {
                            continue;
                        }
                        let what = if !pt.is_uniform() {
                            format!(
                                "K, {}-{} ms intervals",
                                short(pt.shortest_interval_ns() as f64 * 1e-6),
                                short(
                                    pt.intervals_ns.iter().max().copied().unwrap_or(p) as f64
                                        * 1e-6
                                )
                            )
                        } else {
                            format!("K, T = {} ms", short(p as f64 * 1e-6))
                        };
                        let whole = staircase(
                            pts.into_iter()
                                .chain(std::iter::once((times[horizon] as f64 * 1e-9, f64::NAN))),
                        );
                        let (_, run_colour) = series(*ri, n, 1);
                        let style = if *ri == traced[0].ri {
                            LineStyle::Solid
                        } else {
                            LineStyle::Dashed
                        };
                        if !split {
                            let colour = compared_periods
                                .iter()
                                .position(|q| *q == p)
                                .map_or(run_colour, |i| {
                                    SCHEDULE_COLOURS[i % SCHEDULE_COLOURS.len()]
                                });
                            lines.push(Line {
                                label: name(r, &what),
                                points: whole,
                                style,
                                colour,
                            });
                            continue;
                        }
                        // A report: the gains the run applied (its ticks of this period, k < N)
                        // bold in the period's colour, and where that is not the whole table
                        // (swaps, a stopped run), the table's whole curve thin beside them.
                        let colour = v.period_colour(p).unwrap_or(run_colour);
                        let applied_at = |row: &TraceRow| {
                            row.phase == Phase::Run
                                && row.period_ns == p
                                && (row.k as usize) < horizon
                        };
                        let covered = (0..horizon as u64)
                            .all(|k| v.rows.iter().any(|row| applied_at(row) && row.k == k));
                        if covered && !several {
                            lines.push(Line {
                                label: what,
                                points: whole,
                                style,
                                colour,
                            });
                            continue;
                        }
                        lines.push(Line {
                            label: format!("{what}: the table's whole curve"),
                            points: whole,
                            style: LineStyle::Thin,
                            colour,
                        });
                        lines.push(Line {
                            label: format!("{what}: applied"),
                            points: staircase(v.rows.iter().map(|row| {
                                let g = if applied_at(row) {
                                    gain_entry(pt, row.k as usize, nx, nu, j, s_i)
                                } else {
                                    f64::NAN
                                };
                                (v.time(row), g)
                            })),
                            style,
                            colour,
                        });
                    }
                }
                if !lines.is_empty() {
                    let unit = uname
                        .rsplit_once('(')
                        .map(|(_, u)| u.trim_end_matches(')'))
                        .unwrap_or("");
                    panels.push(LinePanel {
                        title: format!(
                            "feedback {uname} from {sname}{}",
                            if open {
                                " (table's; open loop: not applied)"
                            } else {
                                ""
                            }
                        ),
                        x_label: t_label.into(),
                        y_label: format!("gain ({unit} per {sunit})"),
                        lines,
                        bounds: Vec::new(),
                        bound_label: String::new(),
                    });
                }
            }
        }
        if !panels.is_empty() {
            lines_png_with(&out.join("gains.png"), &panels, &decor, 2, (640, 340))?;
            figs.push(Figure {
                file: "gains.png".into(),
                caption: format!(
                    "Feedback gains K_k over time, from the gain table copy (entries that \
                     are zero throughout are left out).{note}"
                ),
            });
        }
        // Contact force.
        let mut lines = Vec::new();
        let mut peaks = Vec::new();
        for x in &traced {
            let (ri, r, v) = (&x.ri, x.r, &x.v);
            let pts: Vec<(f64, f64)> = v
                .rows
                .iter()
                .filter_map(|row| {
                    row.contact_force_n
                        .map(|f| (motion_time(r, row.plant_time_ns), f))
                })
                .collect();
            if pts.is_empty() {
                continue;
            }
            let (_, colour) = series(*ri, n, 1);
            lines.push(Line {
                label: name(r, "contact force"),
                points: pts,
                style: if *ri == traced[0].ri {
                    LineStyle::Solid
                } else {
                    LineStyle::Dashed
                },
                colour,
            });
            peaks.push(format!(
                "max {} N, final {} N",
                fmt_e(r.summary.contact_force_max_n),
                fmt_e(r.summary.contact_force_final_n)
            ));
        }
        if !lines.is_empty() {
            lines_png_with(
                &out.join("contact_force.png"),
                &[LinePanel {
                    title: format!("contact force: {}", peaks.join("; ")),
                    x_label: t_label.into(),
                    y_label: "F (N)".into(),
                    lines,
                    bounds: Vec::new(),
                    bound_label: String::new(),
                }],
                &decor,
                1,
                (900, 420),
            )?;
            figs.push(Figure {
                file: "contact_force.png".into(),
                caption: format!("Contact force.{note}"),
            });
        }
    }
    // Latency and jitter histograms.
    let with_h: Vec<&RunData> = runs.iter().filter(|r| r.histograms.is_some()).collect();
    if !with_h.is_empty() {
        let panels: Vec<HistogramPanel> = FIGURES
            .iter()
            .map(|fig| HistogramPanel {
                title: fig.to_string(),
                x_label: "µs".into(),
                series: with_h
                    .iter()
                    .map(|r| Distribution {
                        label: if n == 1 {
                            "loop".into()
                        } else {
                            r.label.clone()
                        },
                        buckets: r
                            .histograms
                            .as_ref()
                            .and_then(|h| h.figures.get(*fig))
                            .map(|b| b.iter().map(|(v, c)| (*v as f64 * 1e-3, *c)).collect())
                            .unwrap_or_default(),
                    })
                    .collect(),
            })
            .collect();
        histograms_png(&out.join("histograms.png"), &panels, 3)?;
        figs.push(Figure {
            file: "histograms.png".into(),
            caption: "Latency and jitter histograms".into(),
        });
    }
    Ok(figs)
}

/// The window of motion time of the rows shown: the first to the last (the approach
/// included).
fn run_window(r: &RunData, rows: &[TraceRow]) -> (f64, f64) {
    let first = rows
        .first()
        .map_or(0.0, |row| motion_time(r, row.plant_time_ns));
    let last = rows
        .last()
        .map_or(0.0, |row| motion_time(r, row.plant_time_ns));
    (first, last)
}

/// State `i` of the true state between the samples over the window of the rows shown, from
/// their first sample on (the recorder's first point is a resolution after it).
fn truth_points(
    r: &RunData,
    rows: &[TraceRow],
    truth: &runtime::truth::TruthData,
    i: usize,
) -> Vec<(f64, f64)> {
    let (from, to) = run_window(r, rows);
    let first = rows.first().and_then(|row| {
        row.true_x
            .map(|x| (motion_time(r, row.plant_time_ns), x[i]))
    });
    first
        .into_iter()
        .chain(
            truth
                .t_s
                .iter()
                .zip(&truth.x)
                .map(|(ts, x)| (ts - r.t0_ns as f64 * 1e-9, x[i]))
                .filter(|(tm, _)| *tm > from + 1e-9 && *tm <= to + 1e-9),
        )
        .collect()
}

/// `true - x_r(t)` of state `i` at the points between the samples.
fn truth_error_points(
    r: &RunData,
    rows: &[TraceRow],
    truth: &runtime::truth::TruthData,
    reference: &design::trajectory::Trajectory,
    i: usize,
) -> Vec<(f64, f64)> {
    let mut x = vec![0.0; reference.n_states()];
    truth_points(r, rows, truth, i)
        .into_iter()
        .map(|(tm, v)| {
            reference.state_at_into(tm, &mut x);
            (tm, v - x[i])
        })
        .collect()
}

/// State `i` of the continuous reference over the window of the rows shown, on a 1 ms grid.
fn reference_points(
    r: &RunData,
    rows: &[TraceRow],
    reference: &design::trajectory::Trajectory,
    i: usize,
) -> Vec<(f64, f64)> {
    let (from, to) = run_window(r, rows);
    let n = ((to - from) / 1e-3).ceil().max(1.0) as usize;
    let mut x = vec![0.0; reference.n_states()];
    (0..=n)
        .map(|j| {
            let tm = from + (to - from) * j as f64 / n as f64;
            reference.state_at_into(tm, &mut x);
            (tm, x[i])
        })
        .collect()
}

/// Input `j`'s ideal value of each of the run's ticks, held over its period: the table's
/// `u_ff_k` (the design's ideal input: the LQG's ideal response, the tracker's optimal open-loop
/// control) at the tick's period and `k`, from the motion's first tick to the first tick after
/// it (`k >= N`: the hold), where its last value's hold ends. `None` where it is zero throughout
/// (a regulator).
fn ideal_input(
    table: &gain_table::GainTable,
    t0_ns: u64,
    rows: &[TraceRow],
    j: usize,
) -> Option<Vec<(f64, f64)>> {
    let nu = table.header.n_inputs as usize;
    if j >= nu {
        return None;
    }
    let ideal = |row: &TraceRow| match table.period(row.period_ns) {
        Some(pt) if row.phase == Phase::Run && row.k < u64::from(pt.horizon) => {
            Some(pt.u_ff_at(row.k as usize, nu)[j])
        }
        _ => None,
    };
    // The motion's ticks, and the first tick after them, where the last one's hold ends.
    let first = rows.iter().position(|row| ideal(row).is_some())?;
    let mut pts = Vec::new();
    for row in &rows[first..] {
        let tm = time_from(t0_ns, row.plant_time_ns);
        match ideal(row) {
            Some(v) => pts.push((tm, v)),
            None => {
                pts.push((tm, f64::NAN));
                break;
            }
        }
    }
    if pts.iter().all(|(_, v)| *v == 0.0 || v.is_nan()) {
        return None;
    }
    Some(staircase(pts.into_iter()))
}

/// `K_k[i][j]`: the gain from state `j` to input `i` of interval `k` (the table's blocks are
/// m×n row-major).
fn gain_entry(
    pt: &gain_table::PeriodTable,
    k: usize,
    n: usize,
    m: usize,
    i: usize,
    j: usize,
) -> f64 {
    pt.gain_at(k, n, m)[i * n + j]
}

/// A zero-order hold through `(t, v)` points: each value held until the next point's time (the
/// last one is drawn as a point). A NaN value ends the previous step there and breaks the line
/// (a `(NaN, NaN)` point) until the next finite value.
fn staircase(points: impl Iterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    let mut held: Option<f64> = None;
    for (t, v) in points {
        if let Some(prev) = held {
            out.push((t, prev));
        }
        if v.is_finite() {
            out.push((t, v));
            held = Some(v);
        } else if held.take().is_some() {
            out.push((f64::NAN, f64::NAN));
        }
    }
    if out.last().is_some_and(|(t, _)| t.is_nan()) {
        out.pop();
    }
    out
}

fn t_rows_true_error(r: &RunData, rows: &[TraceRow], i: usize) -> Vec<(f64, f64)> {
    rows.iter()
        .filter_map(|row| {
            row.true_x
                .map(|x| (motion_time(r, row.plant_time_ns), x[i] - row.x_ref[i]))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gain_entries_are_read_row_by_input() {
        // Two intervals of a 2x4 gain: K_k[i][j] = 100 k + 10 i + j.
        let gain = (0..2)
            .flat_map(|k| {
                (0..2).flat_map(move |i| (0..4).map(move |j| (100 * k + 10 * i + j) as f64))
            })
            .collect();
        let pt = gain_table::PeriodTable {
            period_ns: 100_000_000,
            horizon: 2,
            gain,
            u_ff: vec![0.0; 4],
            x_ref: vec![0.0; 12],
            hold_gain: vec![0.0; 8],
            input_delay_ns: 0,
            gain_u: vec![0.0; 8],
            hold_gain_u: vec![0.0; 4],
            estimator: None,
            intervals_ns: Vec::new(),
        };
        assert_eq!(gain_entry(&pt, 1, 4, 2, 1, 3), 113.0);
        assert_eq!(gain_entry(&pt, 0, 4, 2, 0, 2), 2.0);
    }

    #[test]
    fn staircase_holds_each_value_until_the_next_point() {
        let s = staircase([(0.0, 1.0), (1.0, 2.0), (2.0, f64::NAN)].into_iter());
        assert_eq!(s, vec![(0.0, 1.0), (1.0, 1.0), (1.0, 2.0), (2.0, 2.0)]);
        // A NaN in the middle ends the hold there and breaks the line until the next value.
        let s = staircase(
            [
                (0.0, 1.0),
                (1.0, f64::NAN),
                (2.0, f64::NAN),
                (3.0, 4.0),
                (4.0, 5.0),
            ]
            .into_iter(),
        );
        assert_eq!(s.len(), 6, "{s:?}");
        assert_eq!(&s[..2], &[(0.0, 1.0), (1.0, 1.0)]);
        assert!(s[2].0.is_nan() && s[2].1.is_nan());
        assert_eq!(&s[3..], &[(3.0, 4.0), (4.0, 4.0), (4.0, 5.0)]);
    }

    /// The ideal input is the table's u_ff at each tick's k, held to the next tick, from the
    /// motion's first tick to the first tick after it (not before, not after).
    #[test]
    fn the_ideal_input_is_the_table_s_u_ff_held_over_the_motion() {
        use runtime::types::{Phase, TraceRow};
        let ms = 1_000_000u64;
        let pt = gain_table::PeriodTable {
            period_ns: 100 * ms,
            horizon: 3,
            gain: vec![0.0; 3 * 2],
            u_ff: vec![1.0, 10.0, 2.0, 20.0, 3.0, 30.0],
            x_ref: vec![0.0; 4],
            hold_gain: vec![0.0; 2],
            input_delay_ns: 0,
            gain_u: Vec::new(),
            hold_gain_u: Vec::new(),
            estimator: None,
            intervals_ns: Vec::new(),
        };
        let table = gain_table::GainTable {
            header: gain_table::TableHeader {
                n_states: 1,
                n_inputs: 2,
                n_outputs: 1,
                model: "test".into(),
                design_hash: String::new(),
                t_final_ns: 300 * ms,
                created_by: String::new(),
            },
            periods: vec![pt],
        };
        let row = |phase, k, t_ms: u64| TraceRow {
            phase,
            k,
            period_ns: 100 * ms,
            table_id: 0,
            plant_time_ns: t_ms * ms,
            sample_seq: 0,
            x: [0.0; msgs::MAX_STATES],
            x_ref: [0.0; msgs::MAX_STATES],
            u: [0.0; msgs::MAX_INPUTS],
            cmd_flags: 0,
            true_x: None,
            contact_force_n: None,
            tick_mono_ns: 0,
            sample_stamp_mono_ns: 0,
            tick: 0,
        };
        let trace = TraceData {
            nx: 1,
            nu: 2,
            rows: vec![
                row(Phase::Approach, 0, 900),
                row(Phase::Run, 0, 1000),
                row(Phase::Run, 1, 1100),
                row(Phase::Run, 2, 1200),
                row(Phase::Run, 3, 1300),
                row(Phase::Run, 4, 1400),
            ],
            trailing_bytes: 0,
        };
        let pts = ideal_input(&table, 1000 * ms, &trace.rows, 1).unwrap();
        let want = [
            (0.0, 10.0),
            (0.1, 10.0),
            (0.1, 20.0),
            (0.2, 20.0),
            (0.2, 30.0),
            (0.3, 30.0),
        ];
        assert_eq!(pts.len(), want.len(), "{pts:?}");
        for ((t, v), (wt, wv)) in pts.iter().zip(want) {
            assert!((t - wt).abs() < 1e-12 && *v == wv, "{pts:?}");
        }
        assert_eq!(
            ideal_input(&table, 0, &trace.rows, 2),
            None,
            "no third input"
        );
    }

    fn row_at(phase: Phase, t_ms: u64, period_ms: u64, table_id: u64) -> TraceRow {
        TraceRow {
            phase,
            period_ns: period_ms * 1_000_000,
            table_id,
            plant_time_ns: t_ms * 1_000_000,
            ..runtime::types::TickRecord::EMPTY.row
        }
    }

    /// The swap run of docs/figures.md: 100 ms, then 60 ms from 420 ms, then 200 ms from 1 s.
    fn swap_rows() -> Vec<TraceRow> {
        let mut rows: Vec<TraceRow> = (0..=4)
            .map(|k| row_at(Phase::Run, 100 * k, 100, 7))
            .collect();
        rows.extend((7..=14).map(|k| row_at(Phase::Run, 60 * k, 60, 7)));
        rows.extend((5..=9).map(|k| row_at(Phase::Run, 200 * k, 200, 7)));
        rows
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn rows_are_cut_into_stretches_per_schedule() {
        let rows = swap_rows();
        let sched = |p: u64, id| Schedule {
            period_ns: p * MS,
            table_id: id,
        };
        assert_eq!(
            schedule_stretches(&rows),
            vec![
                (sched(100, 7), 0..5),
                (sched(60, 7), 5..13),
                (sched(200, 7), 13..18)
            ]
        );
        // A table swap at the same period is a stretch of its own; back to the first table is
        // a second stretch of it.
        let rows = [
            row_at(Phase::Run, 0, 10, 1),
            row_at(Phase::Run, 10, 10, 2),
            row_at(Phase::Run, 20, 10, 2),
            row_at(Phase::Run, 30, 10, 1),
        ];
        assert_eq!(
            schedule_stretches(&rows),
            vec![
                (sched(10, 1), 0..1),
                (sched(10, 2), 1..3),
                (sched(10, 1), 3..4)
            ]
        );
        assert!(schedule_stretches(&[]).is_empty());
    }

    #[test]
    fn swaps_are_the_rows_whose_schedule_changes() {
        let rows = swap_rows();
        let sw = swaps(&rows);
        let at: Vec<(usize, u64, u64, u64)> = sw
            .iter()
            .map(|(i, a, b)| {
                (
                    *i,
                    rows[*i].plant_time_ns / MS,
                    a.period_ns / MS,
                    b.period_ns / MS,
                )
            })
            .collect();
        assert_eq!(at, vec![(5, 420, 100, 60), (13, 1000, 60, 200)]);
        // No swap in a run at one period, none in one row.
        let one: Vec<TraceRow> = (0..5).map(|k| row_at(Phase::Run, 10 * k, 10, 3)).collect();
        assert!(swaps(&one).is_empty());
        assert!(swaps(&one[..1]).is_empty());
        let names: Vec<String> = sw.iter().map(|(_, _, b)| b.name(false)).collect();
        assert_eq!(names, ["T = 60 ms", "T = 200 ms"]);
        assert_eq!(sw[0].2.name(true), "T = 60 ms, table 0000000000000007");
    }

    #[test]
    fn phase_stretches_run_to_the_next_phase_s_first_row() {
        // t0 at the motion's first tick, 1000 ms: the wait and the approach before it.
        let rows = [
            row_at(Phase::Disarmed, 0, 10, 1),
            row_at(Phase::Disarmed, 400, 10, 1),
            row_at(Phase::Approach, 800, 10, 1),
            row_at(Phase::Approach, 900, 10, 1),
            row_at(Phase::Armed, 950, 10, 1),
            row_at(Phase::Run, 1000, 10, 1),
            row_at(Phase::Run, 1500, 10, 1),
            row_at(Phase::Done, 2000, 10, 1),
            row_at(Phase::Done, 2200, 10, 1),
        ];
        let bands = phase_stretches(&rows, 1000 * MS);
        let want = [
            (Phase::Disarmed, -1.0, -0.2),
            (Phase::Approach, -0.2, -0.05),
            (Phase::Armed, -0.05, 0.0),
            (Phase::Run, 0.0, 1.0),
            (Phase::Done, 1.0, 1.2),
        ];
        assert_eq!(bands.len(), want.len(), "{bands:?}");
        for ((p, a, b), (wp, wa, wb)) in bands.iter().zip(want) {
            assert!(
                *p == wp && (a - wa).abs() < 1e-12 && (b - wb).abs() < 1e-12,
                "{bands:?}"
            );
        }
        // One row: a stretch of no width.
        assert_eq!(
            phase_stretches(&rows[5..6], 1000 * MS),
            vec![(Phase::Run, 0.0, 0.0)]
        );
    }

    #[test]
    fn a_long_wait_for_arm_is_cut_to_its_last_half_second() {
        // Disarmed every 100 ms from 0 to 3 s, the approach from 3.1 s.
        let mut rows: Vec<TraceRow> = (0..=30)
            .map(|i| row_at(Phase::Disarmed, 100 * i, 10, 1))
            .collect();
        rows.push(row_at(Phase::Approach, 3100, 10, 1));
        rows.push(row_at(Phase::Run, 3200, 10, 1));
        let (from, cut) = shown_from(&rows);
        // 2.6 s is the first row at most 0.5 s before the approach's first row.
        assert_eq!((from, rows[from].plant_time_ns / MS), (26, 2600));
        assert!((cut - 2.6).abs() < 1e-12, "{cut}");
        // A short wait, no wait, all disarmed, nothing: nothing cut.
        assert_eq!(shown_from(&rows[27..]), (0, 0.0));
        assert_eq!(shown_from(&rows[31..]), (0, 0.0));
        assert_eq!(shown_from(&rows[..31]), (0, 0.0));
        assert_eq!(shown_from(&[]), (0, 0.0));
    }

    #[test]
    fn a_swap_run_draws_one_line_per_period_continuous_across_the_swaps() {
        let rows = swap_rows();
        let v = View::new(&rows, 0, "");
        let colours: Vec<(u64, usize)> = v
            .schedules
            .iter()
            .map(|(s, c, _)| (s.period_ns / MS, *c))
            .collect();
        assert_eq!(colours, vec![(100, 0), (60, 1), (200, 3)]);
        let f = |row: &TraceRow| Some(row.plant_time_ns as f64 * 1e-9);
        let lines = by_schedule(&v, true, "x", (LineStyle::Solid, 0), false, &f);
        let labels: Vec<&str> = lines.iter().map(|l| l.label.as_str()).collect();
        assert_eq!(labels, ["x, T = 100 ms", "x, T = 60 ms", "x, T = 200 ms"]);
        // The 100 ms stretch runs on to the 60 ms stretch's first point.
        let ms = |x: f64| (x * 1e3).round() as i64;
        let ts: Vec<i64> = lines[0].points.iter().map(|p| ms(p.0)).collect();
        assert_eq!(ts, vec![0, 100, 200, 300, 400, 420]);
        assert_eq!(ms(lines[1].points[0].0), 420);
        assert_eq!(ms(lines[1].points.last().unwrap().0), 1000);
        assert_eq!(lines[2].points.len(), 5);
        // Held: the 60 ms stretch's last value (at 0.84 s) is held to the swap at 1 s.
        let held = by_schedule(&v, true, "u", (LineStyle::Solid, 0), true, &f);
        let tail: Vec<(i64, i64)> = held[1].points[held[1].points.len() - 2..]
            .iter()
            .map(|(t, u)| (ms(*t), ms(*u)))
            .collect();
        assert_eq!(tail, vec![(840, 840), (1000, 840)]);
        assert!(
            held.iter()
                .all(|l| l.points.iter().all(|p| p.0.is_finite()))
        );
        // Not split (a comparison): one line as before.
        let one = by_schedule(&v, false, "x", (LineStyle::Solid, 2), false, &f);
        assert_eq!((one.len(), one[0].colour, one[0].points.len()), (1, 2, 18));
        // The swaps as markers, the phases as bands.
        let d = decor(&[&v], 1);
        let marks: Vec<(i64, &str)> = d
            .markers
            .iter()
            .map(|m| (ms(m.at), m.label.as_str()))
            .collect();
        assert_eq!(marks, vec![(420, "→60 ms"), (1000, "→200 ms")]);
        assert_eq!(d.bands.len(), 1);
        assert_eq!(
            (
                ms(d.bands[0].from),
                ms(d.bands[0].to),
                d.bands[0].label.as_str()
            ),
            (0, 1800, "run (the motion)")
        );
    }
}
