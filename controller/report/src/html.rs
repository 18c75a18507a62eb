//! The HTML pages of reports: the summary's figures of merit as a table, the schedules and
//! phases of each run's trace, the figures, escaping.

use crate::figures::{phase_stretches, schedule_stretches};
use crate::plot::short;
use crate::run::{Figure, ReportError, RunData};
use crate::summary::Summary;
use std::fmt::Write as _;
use std::path::Path;

/// Escape text for HTML.
pub(crate) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The summary's figures of merit as HTML table rows (one column per run).
fn summary_rows(runs: &[RunData]) -> String {
    /// Each state's value with its name and unit (`X 9.8405e-5 m, X' 5.6915e-3 m/s`).
    fn states(s: &Summary, v: &[f64]) -> String {
        let (names, _) = crate::names::axis_names(&s.model, v.len(), 0);
        crate::names::labelled_states(v, &names, |f| format!("{f:.4e}"))
    }
    /// The true state's, where the plant reported it.
    fn true_states(s: &Summary, v: &Option<Vec<f64>>) -> String {
        v.as_ref().map_or_else(
            || "n/a (the plant reported no true state)".to_string(),
            |v| states(s, v),
        )
    }
    /// Each input's value with its name and unit (`u_X 2.8308e0 A`).
    fn inputs(s: &Summary, v: &[f64]) -> String {
        let (_, names) = crate::names::axis_names(&s.model, 0, v.len());
        crate::names::labelled_inputs(v, &names, |f| format!("{f:.4e}"))
    }
    fn opt(v: Option<f64>) -> String {
        v.map_or_else(|| "n/a".to_string(), short)
    }
    type Cell = fn(&Summary) -> String;
    let rows: [(&str, Cell); 19] = [
        ("outcome", |s| s.outcome.as_str().to_string()),
        ("model", |s| s.model.clone()),
        ("mode", |s| s.mode.clone()),
        ("period (s)", |s| short(s.period_s)),
        ("motion ticks", |s| s.ticks.to_string()),
        ("max |x - x_ref| per state (the law's state)", |s| {
            states(s, &s.tracking_error_max)
        }),
        ("RMS x - x_ref per state", |s| {
            states(s, &s.tracking_error_rms)
        }),
        ("final x - x_ref per state", |s| {
            states(s, &s.tracking_error_final)
        }),
        (
            "max |x_true - x_ref| per state (the plant's true state)",
            |s| true_states(s, &s.tracking_error_true_max),
        ),
        ("RMS x_true - x_ref per state", |s| {
            true_states(s, &s.tracking_error_true_rms)
        }),
        ("final x_true - x_ref per state", |s| {
            true_states(s, &s.tracking_error_true_final)
        }),
        ("max |u| per input", |s| inputs(s, &s.input_abs_max)),
        ("saturation time (s)", |s| short(s.saturation_time_s)),
        ("contact force max (N)", |s| opt(s.contact_force_max_n)),
        ("contact force final (N)", |s| opt(s.contact_force_final_n)),
        ("deadline misses", |s| s.missed_deadlines.to_string()),
        ("records lost (ring full)", |s| s.records_lost.to_string()),
        ("trace rows", |s| s.trace_rows.to_string()),
        ("open loop", |s| s.open_loop.to_string()),
    ];
    let mut s = String::new();
    for (what, cell) in rows {
        let _ = write!(s, "<tr><th>{}</th>", esc(what));
        for r in runs {
            let _ = write!(s, "<td>{}</td>", esc(&cell(&r.summary)));
        }
        s.push_str("</tr>\n");
    }
    let _ = write!(s, "<tr><th>gain table</th>");
    for r in runs {
        let cell = match &r.summary.gain_table {
            None => "none (set-point law)".to_string(),
            Some(g) => format!(
                "{} (copy {}), design hash {}, file blake3 {}",
                g.source, g.copy, g.design_hash, g.file_blake3
            ),
        };
        let _ = write!(s, "<td>{}</td>", esc(&cell));
    }
    s.push_str("</tr>\n");
    s
}

/// The most stretches a run's schedule or phase list names (a soak may swap thousands of times).
const MAX_STRETCHES: usize = 40;

/// Motion-time stretches `[from, to]` as `name from-to s` items, at most [`MAX_STRETCHES`].
fn stretch_list(items: &[(String, f64, f64)]) -> String {
    let mut s: Vec<String> = items
        .iter()
        .take(MAX_STRETCHES)
        .map(|(what, from, to)| {
            format!(
                "{} {} to {} s",
                esc(what),
                short(round_ms(*from)),
                short(round_ms(*to))
            )
        })
        .collect();
    if items.len() > MAX_STRETCHES {
        s.push(format!("and {} more", items.len() - MAX_STRETCHES));
    }
    s.join("; ")
}

/// Seconds to the nearest microsecond, without its noise (`0.42`, not `0.42000000000000004`).
fn round_ms(t: f64) -> f64 {
    (t * 1e6).round() / 1e6
}

/// Which schedule (period and table) each stretch of a run's trace applied, and its phases, in
/// motion time: what the figures' colours and background bands show.
fn schedule_rows(runs: &[RunData]) -> String {
    let mut s = String::new();
    for r in runs {
        let Some(t) = r.trace.as_ref().filter(|t| !t.rows.is_empty()) else {
            continue;
        };
        let time = |ns: u64| (ns as f64 - r.t0_ns as f64) * 1e-9;
        let stretches = schedule_stretches(&t.rows);
        let several_tables = stretches
            .iter()
            .any(|(x, _)| x.table_id != stretches[0].0.table_id);
        let end = |range: &std::ops::Range<usize>| {
            t.rows
                .get(range.end)
                .or(t.rows.get(range.end - 1))
                .map_or(0.0, |row| time(row.plant_time_ns))
        };
        let sched: Vec<(String, f64, f64)> = stretches
            .iter()
            .map(|(x, range)| {
                (
                    format!("{}, table {:016x}:", x.name(false), x.table_id),
                    time(t.rows[range.start].plant_time_ns),
                    end(range),
                )
            })
            .collect();
        let phases: Vec<(String, f64, f64)> = phase_stretches(&t.rows, r.t0_ns)
            .into_iter()
            .map(|(p, from, to)| {
                (
                    serde_json::to_value(p)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_string))
                        .unwrap_or_default(),
                    from,
                    to,
                )
            })
            .collect();
        let who = if runs.len() > 1 {
            format!("{} {}: ", r.tag, r.label)
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "<p>{}schedules in force ({} swap{}{}): {}.<br>phases: {}.</p>",
            esc(&who),
            stretches.len().saturating_sub(1),
            if stretches.len() == 2 { "" } else { "s" },
            if several_tables {
                ", several tables"
            } else {
                ""
            },
            stretch_list(&sched),
            stretch_list(&phases)
        );
    }
    s
}

pub(crate) fn html_page(title: &str, runs: &[RunData], figs: &[Figure]) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n\
         <style>body{{font-family:sans-serif;max-width:1400px;margin:2em auto;padding:0 1em}}\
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
    s.push_str(&schedule_rows(runs));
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

pub(crate) fn write_html(path: &Path, text: &str) -> Result<(), ReportError> {
    std::fs::write(path, text).map_err(|error| ReportError::Io {
        action: "write",
        path: path.to_owned(),
        error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_numbers_drop_the_representation_noise() {
        assert_eq!(short(0.060000000000000005), "0.06");
        assert_eq!(short(1.5e-9), "1.5e-9");
        assert_eq!(short(12345.678), "12345.7");
    }

    #[test]
    fn stretches_are_listed_in_clean_seconds_and_capped() {
        let items = [
            ("T = 100 ms:".to_string(), 0.0, 0.42000000000000004),
            ("T = 60 ms:".to_string(), 0.42000000000000004, 1.0),
        ];
        assert_eq!(
            stretch_list(&items),
            "T = 100 ms: 0 to 0.42 s; T = 60 ms: 0.42 to 1 s"
        );
        let many: Vec<(String, f64, f64)> = (0..MAX_STRETCHES + 3)
            .map(|i| ("<p>".to_string(), i as f64, i as f64 + 1.0))
            .collect();
        let text = stretch_list(&many);
        assert!(text.starts_with("&lt;p&gt; 0 to 1 s; "), "{text}");
        assert!(text.ends_with("; and 3 more"), "{text}");
    }

    #[test]
    fn html_is_escaped() {
        assert_eq!(esc("<a href=\"x\">&"), "&lt;a href=&quot;x&quot;&gt;&amp;");
    }
}
