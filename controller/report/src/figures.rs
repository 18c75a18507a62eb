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
//! A comparison ([`compare`]) draws the same figures with both runs' series (the first solid,
//! the second dashed) into a directory of its own, with `compare.html`.
//!
//! Time axes are motion time: plant time from the first tick of the scheduled motion (the
//! approach, if any, is at negative times), so runs with different approaches line up.

use crate::plot::{
    Distribution, HistogramPanel, Line, LinePanel, LineStyle, histograms_png, lines_png,
};
use crate::run::{Figure, ReportError, RunData, axis_names};
use runtime::telemetry::FIGURES;
use runtime::trace::TraceData;
use std::fmt::Write as _;
use std::path::Path;

fn motion_time(run: &RunData, plant_time_ns: u64) -> f64 {
    (plant_time_ns as f64 - run.t0_ns as f64) * 1e-9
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
    let traced: Vec<(usize, &RunData, &TraceData)> = runs
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.trace.as_ref().map(|t| (i, r, t)))
        .collect();
    let first = traced.first();
    if let Some((_, r0, t0)) = first {
        let (states, inputs) = axis_names(&r0.model, t0.nx, t0.nu);
        let t_label = "motion time (s)";
        // Prescribed against actual, per state.
        for (i, (sname, unit)) in states.iter().enumerate() {
            let mut lines = Vec::new();
            let mut devs = Vec::new();
            for (ri, r, t) in &traced {
                let pts =
                    |f: &dyn Fn(&runtime::types::TraceRow) -> Option<f64>| -> Vec<(f64, f64)> {
                        t.rows
                            .iter()
                            .filter_map(|row| {
                                f(row).map(|v| (motion_time(r, row.plant_time_ns), v))
                            })
                            .collect()
                    };
                // The second run's reference only where it differs from the first's.
                let draw_ref = *ri == traced[0].0 || {
                    let a = &traced[0].2.rows;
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
                            points: reference_points(r, t, reference, i),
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

                let (style, colour) = series(*ri, n, 1);
                lines.push(Line {
                    label: name(
                        r,
                        if r.estimated {
                            "actual (estimated, the law's x^)"
                        } else {
                            "actual (measured)"
                        },
                    ),
                    points: pts(&|row| Some(row.x[i])),
                    style,
                    colour,
                });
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
                        points: truth_points(r, t, truth, i),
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
            lines_png(
                &out.join(&file),
                &[LinePanel {
                    title,
                    x_label: t_label.into(),
                    y_label: format!("{sname} ({unit})"),
                    lines,
                    bounds: Vec::new(),
                    bound_label: String::new(),
                }],
                1,
                (900, 480),
            )?;
            figs.push(Figure {
                file,
                caption: format!("{sname}: prescribed against actual"),
            });
        }
        // Tracking error.
        let panels: Vec<LinePanel> = states
            .iter()
            .enumerate()
            .map(|(i, (sname, unit))| {
                let mut lines = Vec::new();
                let mut rms = Vec::new();
                for (ri, r, t) in &traced {
                    let (style, colour) = series(*ri, n, 1);
                    lines.push(Line {
                        label: name(r, "x - x_ref"),
                        points: t
                            .rows
                            .iter()
                            .map(|row| (motion_time(r, row.plant_time_ns), row.x[i] - row.x_ref[i]))
                            .collect(),
                        style: if *ri == traced[0].0 {
                            style
                        } else {
                            LineStyle::Dashed
                        },
                        colour,
                    });
                    if t.rows.iter().any(|row| row.true_x.is_some()) {
                        let (style, colour) = series(*ri, n, 2);
                        lines.push(Line {
                            label: name(r, "true - x_ref"),
                            points: t_rows_true_error(r, t, i),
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
                            points: truth_error_points(r, t, truth, reference, i),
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
        lines_png(&out.join("error.png"), &panels, 2, (640, 380))?;
        figs.push(Figure {
            file: "error.png".into(),
            caption: "Tracking error x - x_ref per state".into(),
        });
        // Inputs with their bounds.
        let panels: Vec<LinePanel> = inputs
            .iter()
            .enumerate()
            .map(|(j, uname)| {
                let mut lines = Vec::new();
                let mut peaks = Vec::new();
                for (ri, r, t) in &traced {
                    let (_, colour) = series(*ri, n, 1);
                    lines.push(Line {
                        label: name(r, "u (held over each period)"),
                        points: staircase(
                            t.rows
                                .iter()
                                .map(|row| (motion_time(r, row.plant_time_ns), row.u[j])),
                        ),
                        style: if *ri == traced[0].0 {
                            LineStyle::Solid
                        } else {
                            LineStyle::Dashed
                        },
                        colour,
                    });
                    // The ideal input beside the applied one (the LQG chapter's Fig. 5b): the
                    // table's u_ff of each tick's period and k, over the motion.
                    if let Some(ideal) = r
                        .table
                        .as_ref()
                        .and_then(|table| ideal_input(table, r.t0_ns, t, j))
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
                        bound.map_or("n/a".into(), |b| format!("{b}"))
                    ),
                    x_label: t_label.into(),
                    y_label: uname.clone(),
                    lines,
                    bounds: bound.map(|b| vec![-b, b]).unwrap_or_default(),
                    bound_label: "±u_max".into(),
                }
            })
            .collect();
        lines_png(&out.join("input.png"), &panels, 1, (900, 360))?;
        figs.push(Figure {
            file: "input.png".into(),
            caption: "Inputs with their bounds".into(),
        });
        // The gains over time, from the table copies: one panel per entry K[i][j] that is not
        // zero throughout (units: the input's per the state's).
        let mut panels = Vec::new();
        let open = traced.iter().any(|(_, r, _)| r.summary.open_loop);
        for (j, uname) in inputs.iter().enumerate() {
            for (s_i, (sname, sunit)) in states.iter().enumerate() {
                let mut lines = Vec::new();
                for (ri, r, t) in &traced {
                    let Some(table) = &r.table else { continue };
                    let nx = table.header.n_states as usize;
                    let nu = table.header.n_inputs as usize;
                    if j >= nu || s_i >= nx {
                        continue;
                    }
                    let mut periods: Vec<u64> = t.run_rows().map(|row| row.period_ns).collect();
                    periods.sort_unstable();
                    periods.dedup();
                    let several = periods.len() > 1;
                    for p in periods {
                        let Some(pt) = table.period(p) else { continue };
                        // At the table's instants t_k (k T, or an unequally sampled one's).
                        let times = pt.times_ns();
                        let pts: Vec<(f64, f64)> = (0..pt.horizon as usize)
                            .map(|k| (times[k] as f64 * 1e-9, gain_entry(pt, k, nx, nu, j, s_i)))
                            .collect();
                        if pts.iter().all(|(_, g)| *g == 0.0) {
                            continue;
                        }
                        let what = if !pt.is_uniform() {
                            format!(
                                "K, {}-{} ms intervals",
                                pt.shortest_interval_ns() as f64 * 1e-6,
                                pt.intervals_ns.iter().max().copied().unwrap_or(p) as f64 * 1e-6
                            )
                        } else if several {
                            format!("K, T = {} ms", p as f64 * 1e-6)
                        } else {
                            format!("K, T = {} ms", pt.period_s() * 1e3)
                        };
                        let (_, colour) = series(*ri, n, 1);
                        lines.push(Line {
                            label: name(r, &what),
                            points: staircase(pts.into_iter().chain(std::iter::once((
                                times[pt.horizon as usize] as f64 * 1e-9,
                                f64::NAN,
                            )))),
                            style: if *ri == traced[0].0 {
                                LineStyle::Solid
                            } else {
                                LineStyle::Dashed
                            },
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
            lines_png(&out.join("gains.png"), &panels, 2, (640, 340))?;
            figs.push(Figure {
                file: "gains.png".into(),
                caption: "Feedback gains K_k over time, from the gain table copy (entries that \
                          are zero throughout are left out)"
                    .into(),
            });
        }
        // Contact force.
        let mut lines = Vec::new();
        let mut peaks = Vec::new();
        for (ri, r, t) in &traced {
            let pts: Vec<(f64, f64)> = t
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
                style: if *ri == traced[0].0 {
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
            lines_png(
                &out.join("contact_force.png"),
                &[LinePanel {
                    title: format!("contact force: {}", peaks.join("; ")),
                    x_label: t_label.into(),
                    y_label: "F (N)".into(),
                    lines,
                    bounds: Vec::new(),
                    bound_label: String::new(),
                }],
                1,
                (900, 420),
            )?;
            figs.push(Figure {
                file: "contact_force.png".into(),
                caption: "Contact force".into(),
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

/// `K_k[i][j]`: the gain from state `j` to input `i` of interval `k` (the table's blocks are
/// m×n row-major).
/// The run's window of motion time: its first tick to its last (the approach included).
fn run_window(r: &RunData, t: &TraceData) -> (f64, f64) {
    let first = t
        .rows
        .first()
        .map_or(0.0, |row| motion_time(r, row.plant_time_ns));
    let last = t
        .rows
        .last()
        .map_or(0.0, |row| motion_time(r, row.plant_time_ns));
    (first, last)
}

/// State `i` of the true state between the samples over the run's window, from the trace's
/// first sample on (the recorder's first point is a resolution after it).
fn truth_points(
    r: &RunData,
    t: &TraceData,
    truth: &runtime::truth::TruthData,
    i: usize,
) -> Vec<(f64, f64)> {
    let (from, to) = run_window(r, t);
    let first = t.rows.first().and_then(|row| {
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
    t: &TraceData,
    truth: &runtime::truth::TruthData,
    reference: &design::trajectory::Trajectory,
    i: usize,
) -> Vec<(f64, f64)> {
    let mut x = vec![0.0; reference.n_states()];
    truth_points(r, t, truth, i)
        .into_iter()
        .map(|(tm, v)| {
            reference.state_at_into(tm, &mut x);
            (tm, v - x[i])
        })
        .collect()
}

/// State `i` of the continuous reference over the run's window, on a 1 ms grid.
fn reference_points(
    r: &RunData,
    t: &TraceData,
    reference: &design::trajectory::Trajectory,
    i: usize,
) -> Vec<(f64, f64)> {
    let (from, to) = run_window(r, t);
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
    t: &TraceData,
    j: usize,
) -> Option<Vec<(f64, f64)>> {
    let nu = table.header.n_inputs as usize;
    if j >= nu {
        return None;
    }
    let ideal = |row: &runtime::types::TraceRow| match table.period(row.period_ns) {
        Some(pt) if row.phase == runtime::types::Phase::Run && row.k < u64::from(pt.horizon) => {
            Some(pt.u_ff_at(row.k as usize, nu)[j])
        }
        _ => None,
    };
    // The motion's ticks, and the first tick after them, where the last one's hold ends.
    let first = t.rows.iter().position(|row| ideal(row).is_some())?;
    let mut pts = Vec::new();
    for row in &t.rows[first..] {
        let tm = (row.plant_time_ns as f64 - t0_ns as f64) * 1e-9;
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
/// last one is drawn as a point). A NaN value ends the previous step there and is not drawn.
fn staircase(points: impl Iterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (t, v) in points {
        if let Some(&(_, prev)) = out.last() {
            out.push((t, prev));
        }
        if v.is_finite() {
            out.push((t, v));
        }
    }
    out
}

fn t_rows_true_error(r: &RunData, t: &TraceData, i: usize) -> Vec<(f64, f64)> {
    t.rows
        .iter()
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
        let pts = ideal_input(&table, 1000 * ms, &trace, 1).unwrap();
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
        assert_eq!(ideal_input(&table, 0, &trace, 2), None, "no third input");
    }
}
