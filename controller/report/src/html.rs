//! The HTML pages of reports: the summary's figures of merit as a table, the figures, escaping.

use crate::run::{Figure, ReportError, RunData};
use crate::summary::Summary;
use std::fmt::Write as _;
use std::path::Path;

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

/// Escape text for HTML.
pub(crate) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The summary's figures of merit as HTML table rows (one column per run).
fn summary_rows(runs: &[RunData]) -> String {
    fn list(v: &[f64]) -> String {
        v.iter()
            .map(|f| format!("{f:.4e}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
    fn opt(v: Option<f64>) -> String {
        v.map_or_else(|| "n/a".to_string(), short)
    }
    type Cell = fn(&Summary) -> String;
    let rows: [(&str, Cell); 16] = [
        ("outcome", |s| s.outcome.as_str().to_string()),
        ("model", |s| s.model.clone()),
        ("mode", |s| s.mode.clone()),
        ("period (s)", |s| short(s.period_s)),
        ("motion ticks", |s| s.ticks.to_string()),
        ("max |x - x_ref| per state", |s| list(&s.tracking_error_max)),
        ("RMS x - x_ref per state", |s| list(&s.tracking_error_rms)),
        ("final x - x_ref per state", |s| {
            list(&s.tracking_error_final)
        }),
        ("max |u| per input", |s| list(&s.input_abs_max)),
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

pub(crate) fn html_page(title: &str, runs: &[RunData], figs: &[Figure]) -> String {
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
    fn html_is_escaped() {
        assert_eq!(esc("<a href=\"x\">&"), "&lt;a href=&quot;x&quot;&gt;&amp;");
    }
}
