//! Reports of recorded runs: `controller report RUN_DIR` and `controller compare RUN_A RUN_B`.
//!
//! A report reads a run directory (see [`crate::launch`]: `summary.json`, the trace, the
//! config copy, the gain table copy, `histograms.json`) and writes PNG figures
//! ([`crate::plot`]) and a static `report.html` (no script, no network, relative image links)
//! into `RUN_DIR/report/`. The figures, as the thesis draws them:
//!
//! - `tracking_x<i>.png`: prescribed (`x_ref`) against actual, per state, the measured (or
//!   estimated) state the law used and, where the plant reported it, the true state; the
//!   maximum deviation over the motion in the title (tracker chapter Figs. 3.1a-3.10);
//! - `error.png`: the tracking error `x - x_ref` per state;
//! - `input.png`: each input with its bounds `±u_max` (from the config copy);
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
    Distribution, HistogramPanel, Line, LinePanel, LineStyle, PlotError, histograms_png, lines_png,
};
use gain_table::GainTable;
use runtime::telemetry::{FIGURES, HistogramsFile};
use runtime::trace::{TraceData, TraceError};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Why a report was not made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot {action} {path}: {source}")]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {what}")]
    Invalid { path: PathBuf, what: String },
    #[error(transparent)]
    Trace(#[from] TraceError),
    #[error(transparent)]
    Table(#[from] gain_table::ReadError),
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// The directory of a run's report.
pub const REPORT_DIR: &str = "report";
/// The index page of a report.
pub const REPORT_HTML: &str = "report.html";
/// The index page of a comparison.
pub const COMPARE_HTML: &str = "compare.html";

/// A run directory, read.
#[derive(Debug, Clone)]
pub struct RunData {
    pub dir: PathBuf,
    /// A short name for legends (the directory's name).
    pub label: String,
    /// The run's tag in a comparison's titles (`A`, `B`); empty in a report.
    pub tag: String,
    /// The law acted on an estimate (an LQG table in closed loop), not on the measurement.
    pub estimated: bool,
    pub summary: serde_json::Value,
    /// `None` when the run recorded no trace (`--no-record`).
    pub trace: Option<TraceData>,
    pub histograms: Option<HistogramsFile>,
    /// The copy of the gain table the run used (table schedules).
    pub table: Option<GainTable>,
    /// The input bounds of the config copy.
    pub u_max: Vec<f64>,
    pub model: String,
    /// Plant time of the motion's first tick, ns (the origin of the time axes).
    pub t0_ns: u64,
}

fn read_text(path: &Path) -> Result<String, ReportError> {
    std::fs::read_to_string(path).map_err(|source| ReportError::Io {
        action: "read",
        path: path.to_owned(),
        source,
    })
}

fn invalid(path: &Path, what: impl std::fmt::Display) -> ReportError {
    ReportError::Invalid {
        path: path.to_owned(),
        what: what.to_string(),
    }
}

/// Read a run directory (module text).
pub fn load_run(dir: &Path) -> Result<RunData, ReportError> {
    let summary_path = dir.join("summary.json");
    let summary: serde_json::Value = serde_json::from_str(&read_text(&summary_path)?)
        .map_err(|e| invalid(&summary_path, format!("not JSON: {e}")))?;
    if summary["schema"] != crate::summary::SCHEMA {
        return Err(invalid(
            &summary_path,
            format!(
                "schema {} is not {}",
                summary["schema"],
                crate::summary::SCHEMA
            ),
        ));
    }
    let model = summary["model"].as_str().unwrap_or("").to_string();
    let has_trace =
        dir.join(runtime::trace::BIN_FILE).exists() || dir.join(runtime::trace::CSV_FILE).exists();
    let trace = if has_trace {
        Some(runtime::trace::read_run_trace(dir)?)
    } else {
        None
    };
    let hist_path = dir.join("histograms.json");
    let histograms = if hist_path.exists() {
        Some(
            serde_json::from_str(&read_text(&hist_path)?)
                .map_err(|e| invalid(&hist_path, format!("not a histograms file: {e}")))?,
        )
    } else {
        None
    };
    let table_path = dir.join(crate::summary::GAIN_TABLE_COPY);
    let table = if table_path.exists() {
        Some(gain_table::read_file(&table_path)?)
    } else {
        None
    };
    let config_path = dir.join("config.toml");
    let u_max = if config_path.exists() {
        let v: toml::Value = toml::from_str(&read_text(&config_path)?)
            .map_err(|e| invalid(&config_path, format!("not TOML: {e}")))?;
        v.get("controller")
            .and_then(|c| c.get("u_max"))
            .and_then(|u| u.as_array())
            .map(|a| {
                a.iter()
                    .filter_map(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)))
                    .collect()
            })
            .unwrap_or_default()
    } else {
        Vec::new()
    };
    let t0_ns = trace
        .as_ref()
        .and_then(|t| {
            t.run_rows()
                .next()
                .or(t.rows.first())
                .map(|r| r.plant_time_ns)
        })
        .unwrap_or(0);
    let estimated = summary["open_loop"] != true
        && table
            .as_ref()
            .is_some_and(|t| t.periods.iter().any(|p| p.estimator.is_some()));
    let label = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string());
    Ok(RunData {
        dir: dir.to_owned(),
        label,
        tag: String::new(),
        estimated,
        summary,
        trace,
        histograms,
        table,
        u_max,
        model,
        t0_ns,
    })
}

/// Names and units of a model's states and inputs, for axis labels.
pub fn axis_names(model: &str, nx: usize, nu: usize) -> (Vec<(String, String)>, Vec<String>) {
    let pair = |a: [&str; 4], unit: [&str; 4]| -> Vec<(String, String)> {
        a.iter()
            .zip(unit)
            .map(|(n, u)| (n.to_string(), u.to_string()))
            .collect()
    };
    let (states, inputs): (Vec<(String, String)>, Vec<String>) = match model {
        "ibm7535" | "ibm7535-friction" | "arm-vertical" => (
            pair(["q1", "q2", "q1'", "q2'"], ["rad", "rad", "rad/s", "rad/s"]),
            vec!["tau1 (N m)".into(), "tau2 (N m)".into()],
        ),
        "xy-table" => (
            pair(["X", "Y", "X'", "Y'"], ["m", "m", "m/s", "m/s"]),
            vec!["u_X (A)".into(), "u_Y (A)".into()],
        ),
        "linear-motor" => (
            pair(["x1", "x2", "x1'", "x2'"], ["m", "m", "m/s", "m/s"]),
            vec!["v_a (V)".into()],
        ),
        _ => (Vec::new(), Vec::new()),
    };
    let states = (0..nx)
        .map(|i| {
            states
                .get(i)
                .cloned()
                .unwrap_or_else(|| (format!("x{}", i + 1), String::new()))
        })
        .collect();
    let inputs = (0..nu)
        .map(|i| {
            inputs
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("u{}", i + 1))
        })
        .collect();
    (states, inputs)
}

/// One figure written: its file name (in the report directory) and its caption.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    pub file: String,
    pub caption: String,
}

/// What a report wrote.
#[derive(Debug, Clone)]
pub struct ReportIndex {
    pub dir: PathBuf,
    pub html: PathBuf,
    pub figures: Vec<Figure>,
}

fn motion_time(run: &RunData, plant_time_ns: u64) -> f64 {
    (plant_time_ns as f64 - run.t0_ns as f64) * 1e-9
}

/// The style and colour of series `which` (reference, measured, true) of run `r` of a figure.
fn series(r: usize, runs: usize, which: usize) -> (LineStyle, usize) {
    match (runs, which) {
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

/// Max |true - x_ref| of state `i` over the motion.
fn true_error_max(t: &TraceData, i: usize) -> Option<f64> {
    t.run_rows()
        .filter_map(|r| r.true_x.map(|x| (x[i] - r.x_ref[i]).abs()))
        .reduce(f64::max)
}

/// The figures of `runs` (one for a report, two for a comparison), written into `out`.
pub fn figures(runs: &[RunData], out: &Path) -> Result<Vec<Figure>, ReportError> {
    std::fs::create_dir_all(out).map_err(|source| ReportError::Io {
        action: "create",
        path: out.to_owned(),
        source,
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
                let pts = |f: &dyn Fn(&runtime::tick::TraceRow) -> Option<f64>| -> Vec<(f64, f64)> {
                    t.rows
                        .iter()
                        .filter_map(|row| f(row).map(|v| (motion_time(r, row.plant_time_ns), v)))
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
                if draw_ref {
                    let (style, colour) = series(*ri, n, 0);
                    lines.push(Line {
                        label: name(r, "prescribed x_ref"),
                        points: pts(&|row| Some(row.x_ref[i])),
                        style,
                        colour,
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
                let max = r.summary["tracking_error_max"][i].as_f64();
                let mut d = format!("max |dev| {}", fmt_e(max));
                if let Some(e) = true_error_max(t, i) {
                    let _ = write!(d, " (true {e:.3e})");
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
                    rms.push(fmt_e(r.summary["tracking_error_rms"][i].as_f64()));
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
                    peaks.push(fmt_e(r.summary["input_abs_max"][j].as_f64()));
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
        let open = traced
            .iter()
            .any(|(_, r, _)| r.summary["open_loop"] == true);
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
                        let pts: Vec<(f64, f64)> = (0..pt.horizon as usize)
                            .map(|k| (k as f64 * pt.period_s(), gain_entry(pt, k, nx, nu, j, s_i)))
                            .collect();
                        if pts.iter().all(|(_, g)| *g == 0.0) {
                            continue;
                        }
                        let what = if several {
                            format!("K, T = {} ms", p as f64 * 1e-6)
                        } else {
                            format!("K, T = {} ms", pt.period_s() * 1e3)
                        };
                        let (_, colour) = series(*ri, n, 1);
                        lines.push(Line {
                            label: name(r, &what),
                            points: staircase(pts.into_iter().chain(std::iter::once((
                                pt.horizon as f64 * pt.period_s(),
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
                fmt_e(r.summary["contact_force_max_n"].as_f64()),
                fmt_e(r.summary["contact_force_final_n"].as_f64())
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

/// A number with at most 6 significant digits, without trailing zeros (`0.06`, not
/// `0.060000000000000005`).
fn short(v: f64) -> String {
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

/// Escape text for HTML.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The summary's figures of merit as HTML table rows (one column per run).
fn summary_rows(runs: &[RunData]) -> String {
    let keys: [(&str, &str); 16] = [
        ("outcome", "outcome"),
        ("model", "model"),
        ("mode", "mode"),
        ("period_s", "period (s)"),
        ("ticks", "motion ticks"),
        ("tracking_error_max", "max |x - x_ref| per state"),
        ("tracking_error_rms", "RMS x - x_ref per state"),
        ("tracking_error_final", "final x - x_ref per state"),
        ("input_abs_max", "max |u| per input"),
        ("saturation_time_s", "saturation time (s)"),
        ("contact_force_max_n", "contact force max (N)"),
        ("contact_force_final_n", "contact force final (N)"),
        ("missed_deadlines", "deadline misses"),
        ("records_lost", "records lost (ring full)"),
        ("trace_rows", "trace rows"),
        ("open_loop", "open loop"),
    ];
    let fmt = |v: &serde_json::Value| match v {
        serde_json::Value::Array(a) => a
            .iter()
            .map(|x| x.as_f64().map_or(x.to_string(), |f| format!("{f:.4e}")))
            .collect::<Vec<_>>()
            .join(", "),
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Null => "n/a".into(),
        serde_json::Value::Number(x) if !x.is_u64() && !x.is_i64() => {
            x.as_f64().map_or_else(|| x.to_string(), short)
        }
        other => other.to_string(),
    };
    let mut s = String::new();
    for (key, what) in keys {
        let _ = write!(s, "<tr><th>{}</th>", esc(what));
        for r in runs {
            let _ = write!(s, "<td>{}</td>", esc(&fmt(&r.summary[key])));
        }
        s.push_str("</tr>\n");
    }
    let _ = write!(s, "<tr><th>gain table</th>");
    for r in runs {
        let g = &r.summary["gain_table"];
        let cell = if g.is_null() {
            "none (set-point law)".to_string()
        } else {
            format!(
                "{} (copy {}), design hash {}, file blake3 {}",
                g["source"].as_str().unwrap_or("?"),
                g["copy"].as_str().unwrap_or("?"),
                g["design_hash"].as_str().unwrap_or("?"),
                g["file_blake3"].as_str().unwrap_or("?")
            )
        };
        let _ = write!(s, "<td>{}</td>", esc(&cell));
    }
    s.push_str("</tr>\n");
    s
}

fn html_page(title: &str, runs: &[RunData], figs: &[Figure]) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n\
         <style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}\
         table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:left;font-size:90%}}\
         img{{max-width:100%;border:1px solid #eee}}figure{{margin:1.5em 0}}</style></head><body>\n<h1>{t}</h1>\n",
        t = esc(title)
    );
    s.push_str("<table>\n<tr><th>run</th>");
    for r in runs {
        let _ = write!(s, "<th>{}</th>", esc(&r.dir.display().to_string()));
    }
    s.push_str("</tr>\n");
    s.push_str(&summary_rows(runs));
    s.push_str("</table>\n");
    for r in runs {
        if r.trace.is_none() {
            let _ = writeln!(
                s,
                "<p>{}: no trace recorded (--no-record): no time plots.</p>",
                esc(&r.label)
            );
        }
    }
    for f in figs {
        let _ = writeln!(
            s,
            "<figure><img src=\"{}\" alt=\"{c}\"><figcaption>{c}</figcaption></figure>",
            esc(&f.file),
            c = esc(&f.caption)
        );
    }
    if let [one] = runs {
        let _ = writeln!(
            s,
            "<details><summary>summary.json</summary><pre>{}</pre></details>",
            esc(&serde_json::to_string_pretty(&one.summary).unwrap_or_default())
        );
    }
    s.push_str("</body></html>\n");
    s
}

fn write_html(path: &Path, text: &str) -> Result<(), ReportError> {
    std::fs::write(path, text).map_err(|source| ReportError::Io {
        action: "write",
        path: path.to_owned(),
        source,
    })
}

/// `controller report RUN_DIR`: the figures and `report.html` in `RUN_DIR/report/`.
pub fn report(run_dir: &Path) -> Result<ReportIndex, ReportError> {
    let run = load_run(run_dir)?;
    let out = run_dir.join(REPORT_DIR);
    let figs = figures(std::slice::from_ref(&run), &out)?;
    let html = out.join(REPORT_HTML);
    let title = format!(
        "Run {} ({}, {})",
        run.summary["instance"].as_str().unwrap_or(&run.label),
        run.model,
        run.summary["outcome"].as_str().unwrap_or("?")
    );
    write_html(&html, &html_page(&title, std::slice::from_ref(&run), &figs))?;
    Ok(ReportIndex {
        dir: out,
        html,
        figures: figs,
    })
}

/// `controller compare RUN_A RUN_B --out DIR`: both runs in the same figures, and
/// `compare.html`.
pub fn compare(run_a: &Path, run_b: &Path, out: &Path) -> Result<ReportIndex, ReportError> {
    let mut a = load_run(run_a)?;
    let mut b = load_run(run_b)?;
    a.tag = "A".into();
    b.tag = "B".into();
    if let (Some(ta), Some(tb)) = (&a.trace, &b.trace)
        && (ta.nx, ta.nu) != (tb.nx, tb.nu)
    {
        return Err(invalid(
            run_b,
            format!(
                "{} states and {} inputs; {} has {} and {}",
                tb.nx,
                tb.nu,
                run_a.display(),
                ta.nx,
                ta.nu
            ),
        ));
    }
    let runs = [a, b];
    let figs = figures(&runs, out)?;
    let html = out.join(COMPARE_HTML);
    let title = format!("A {} against B {}", runs[0].label, runs[1].label);
    write_html(&html, &html_page(&title, &runs, &figs))?;
    Ok(ReportIndex {
        dir: out.to_owned(),
        html,
        figures: figs,
    })
}

/// `controller plot-trajectory`: a time-optimal trajectory file's states and inputs (with
/// their bounds), and the switching functions `sigma_i(t)` of `bangbang --switching-out` with
/// the input they call for (time-optimal chapter, Figs. 2-8), as PNGs with an `index.html` in
/// `out`.
pub fn plot_trajectory(
    trajectory: &Path,
    switching: Option<&Path>,
    out: &Path,
) -> Result<ReportIndex, ReportError> {
    let text = read_text(trajectory)?;
    let model = text
        .lines()
        .take_while(|l| l.starts_with('#'))
        .find_map(|l| l.trim_start_matches('#').trim().strip_prefix("model = "))
        .ok_or_else(|| invalid(trajectory, "no `# model = ...` header line"))?;
    let preset = plant_model::config::Preset::ALL
        .iter()
        .copied()
        .find(|p| p.name() == model.trim())
        .ok_or_else(|| invalid(trajectory, format!("unknown model {model:?}")))?;
    let expect = design::trajectory::Expect {
        bounds: None,
        ..design::trajectory::Expect::for_preset(preset, None)
    };
    let tr = design::trajectory::Trajectory::parse_csv(trajectory, &text, &expect)
        .map_err(|e| invalid(trajectory, e))?;
    std::fs::create_dir_all(out).map_err(|source| ReportError::Io {
        action: "create",
        path: out.to_owned(),
        source,
    })?;
    let (states, inputs) = axis_names(preset.name(), tr.n_states(), tr.n_inputs());
    let t_label = "t (s)";
    let mut figs = Vec::new();
    let panels: Vec<LinePanel> = states
        .iter()
        .enumerate()
        .map(|(i, (sname, unit))| LinePanel {
            title: format!(
                "{sname}: {:.4} -> {:.4} {unit}",
                tr.x.first().map_or(f64::NAN, |x| x[i]),
                tr.x.last().map_or(f64::NAN, |x| x[i])
            ),
            x_label: t_label.into(),
            y_label: format!("{sname} ({unit})"),
            lines: vec![Line {
                label: sname.clone(),
                points: tr.t_s.iter().zip(&tr.x).map(|(t, x)| (*t, x[i])).collect(),
                style: LineStyle::Solid,
                colour: i,
            }],
            bounds: Vec::new(),
            bound_label: String::new(),
        })
        .collect();
    lines_png(&out.join("states.png"), &panels, 2, (640, 380))?;
    figs.push(Figure {
        file: "states.png".into(),
        caption: format!(
            "States of the time-optimal motion, t_f = {:.4} s",
            tr.duration_s()
        ),
    });
    let panels: Vec<LinePanel> = inputs
        .iter()
        .enumerate()
        .map(|(j, uname)| {
            let b = tr.meta.bounds.get(j).copied();
            LinePanel {
                title: uname.clone(),
                x_label: t_label.into(),
                y_label: uname.clone(),
                // A zero-order hold: each sample's input holds until the next sample.
                lines: vec![Line {
                    label: "u".into(),
                    points: tr
                        .t_s
                        .windows(2)
                        .zip(&tr.u)
                        .flat_map(|(t, u)| [(t[0], u[j]), (t[1], u[j])])
                        .collect(),
                    style: LineStyle::Solid,
                    colour: j,
                }],
                bounds: b.map(|b| vec![-b, b]).unwrap_or_default(),
                bound_label: "±bound".into(),
            }
        })
        .collect();
    lines_png(&out.join("inputs.png"), &panels, 1, (900, 340))?;
    figs.push(Figure {
        file: "inputs.png".into(),
        caption: "Inputs (bang-bang) with their bounds".into(),
    });
    if let Some(sw) = switching {
        let text = read_text(sw)?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines
            .next()
            .ok_or_else(|| invalid(sw, "empty file"))?
            .split(',')
            .collect();
        let m = header.iter().filter(|h| h.starts_with("sigma")).count();
        if m == 0 || header.len() != 1 + 2 * m {
            return Err(invalid(sw, "expected the columns t_s,sigma1..,u1.."));
        }
        let mut rows: Vec<Vec<f64>> = Vec::new();
        for (n, l) in lines.enumerate() {
            let v = l
                .split(',')
                .map(|x| x.parse::<f64>())
                .collect::<Result<Vec<f64>, _>>()
                .map_err(|e| invalid(sw, format!("line {}: {e}", n + 2)))?;
            if v.len() != header.len() {
                return Err(invalid(sw, format!("line {}: {} fields", n + 2, v.len())));
            }
            rows.push(v);
        }
        let panels: Vec<LinePanel> = (0..m)
            .map(|j| {
                let scale = rows.iter().map(|r| r[1 + j].abs()).fold(0.0, f64::max);
                let b = rows.iter().map(|r| r[1 + m + j].abs()).fold(0.0, f64::max);
                let unit = if scale > 0.0 { scale } else { 1.0 };
                let ub = if b > 0.0 { b } else { 1.0 };
                LinePanel {
                    title: format!(
                        "switching function sigma{} (scaled by 1/{scale:.3e}) and -u{}/b",
                        j + 1,
                        j + 1
                    ),
                    x_label: t_label.into(),
                    y_label: "normalized".into(),
                    lines: vec![
                        Line {
                            label: format!("sigma{} / max|sigma{}|", j + 1, j + 1),
                            points: rows.iter().map(|r| (r[0], r[1 + j] / unit)).collect(),
                            style: LineStyle::Solid,
                            colour: 0,
                        },
                        Line {
                            label: format!("-u{}/b{} (should be sign(sigma))", j + 1, j + 1),
                            points: rows.iter().map(|r| (r[0], -r[1 + m + j] / ub)).collect(),
                            style: LineStyle::Dashed,
                            colour: 1,
                        },
                    ],
                    bounds: vec![0.0],
                    bound_label: "0".into(),
                }
            })
            .collect();
        lines_png(&out.join("switching.png"), &panels, 1, (900, 360))?;
        figs.push(Figure {
            file: "switching.png".into(),
            caption: "Switching functions of the Pontryagin test, with the input".into(),
        });
    }
    let mut page = String::new();
    let title = format!("Time-optimal trajectory {}", trajectory.display());
    let _ = write!(
        page,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n\
         <style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}img{{max-width:100%}}</style>\n\
         </head><body><h1>{t}</h1>\n<p>model {}, {} samples, t_f = {:.6} s</p>\n",
        esc(preset.name()),
        tr.t_s.len(),
        tr.duration_s(),
        t = esc(&title)
    );
    for f in &figs {
        let _ = writeln!(
            page,
            "<figure><img src=\"{}\" alt=\"{c}\"><figcaption>{c}</figcaption></figure>",
            esc(&f.file),
            c = esc(&f.caption)
        );
    }
    page.push_str("</body></html>\n");
    let html = out.join("index.html");
    write_html(&html, &page)?;
    Ok(ReportIndex {
        dir: out.to_owned(),
        html,
        figures: figs,
    })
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
            estimator: None,
        };
        assert_eq!(gain_entry(&pt, 1, 4, 2, 1, 3), 113.0);
        assert_eq!(gain_entry(&pt, 0, 4, 2, 0, 2), 2.0);
    }

    #[test]
    fn staircase_holds_each_value_until_the_next_point() {
        let s = staircase([(0.0, 1.0), (1.0, 2.0), (2.0, f64::NAN)].into_iter());
        assert_eq!(s, vec![(0.0, 1.0), (1.0, 1.0), (1.0, 2.0), (2.0, 2.0)]);
    }

    #[test]
    fn short_numbers_drop_the_representation_noise() {
        assert_eq!(short(0.060000000000000005), "0.06");
        assert_eq!(short(1.5e-9), "1.5e-9");
        assert_eq!(short(12345.678), "12345.7");
    }

    #[test]
    fn html_is_escaped() {
        assert_eq!(esc("<a href=\"x\">&"), "&lt;a href=&quot;x&quot;&gt;&amp;");
    }

    #[test]
    fn axis_names_cover_every_state_and_input() {
        let (s, u) = axis_names("xy-table", 4, 2);
        assert_eq!(s[0], ("X".to_string(), "m".to_string()));
        assert_eq!(u[1], "u_Y (A)");
        let (s, u) = axis_names("unknown", 3, 1);
        assert_eq!((s[2].0.as_str(), u[0].as_str()), ("x3", "u1"));
    }
}
