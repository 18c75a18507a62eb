//! `controller plot-trajectory`: the figures of a time-optimal trajectory file and of the
//! switching functions of `bangbang --switching-out`.

use crate::html::{esc, write_html};
use crate::plot::{Line, LinePanel, LineStyle, lines_png};
use crate::run::{Figure, ReportError, ReportIndex, axis_names, invalid, read_text};
use std::fmt::Write as _;
use std::path::Path;

/// `controller plot-trajectory`: a time-optimal trajectory file's states and inputs (with
/// their bounds), and the switching functions `sigma_i(t)` of `bangbang --switching-out` with
/// the input they call for (time-optimal chapter, Figs. 2-8), as PNGs with an `index.html` in
/// `out`.
pub fn plot_trajectory(
    trajectory: &Path,
    switching: Option<&Path>,
    out: &Path,
) -> Result<ReportIndex, ReportError> {
    let text = read_text(trajectory, design::trajectory::csv::MAX_TRAJECTORY_BYTES)?;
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
    std::fs::create_dir_all(out).map_err(|error| ReportError::Io {
        action: "create",
        path: out.to_owned(),
        error,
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
                    label: uname.clone(),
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
        let text = read_text(sw, design::trajectory::csv::MAX_TRAJECTORY_BYTES)?;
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
