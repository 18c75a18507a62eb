//! A run directory, read: `summary.json` through its type ([`crate::summary::Summary`]), the
//! trace, the config copy, the gain table copy, `histograms.json`, and where the run recorded
//! the true state between the samples `truth.csv` and `reference.csv`; and the types every report
//! page shares (its errors, the figures it wrote).

pub use crate::names::axis_names;
use crate::plot::PlotError;
use crate::summary::Summary;
use gain_table::GainTable;
use runtime::telemetry::HistogramsFile;
use runtime::trace::{TraceData, TraceReadError};
use std::path::{Path, PathBuf};

/// Why a report was not made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot {action} {path}: {error}")]
    Io {
        action: &'static str,
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: {what}")]
    Invalid { path: PathBuf, what: String },
    #[error(transparent)]
    Trace(#[from] TraceReadError),
    #[error(transparent)]
    Truth(#[from] runtime::truth::TruthReadError),
    #[error(transparent)]
    Reference(#[from] design::trajectory::ReadError),
    #[error(transparent)]
    Table(#[from] gain_table::ReadError),
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// Not read: missing, unreadable, over its limit, not UTF-8.
    #[error(transparent)]
    File(#[from] settings::FileError),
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
    pub summary: Summary,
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
    /// The plant's true state between the samples (`truth.csv`), where the run recorded it.
    pub truth: Option<runtime::truth::TruthData>,
    /// The design's continuous reference (`reference.csv`), written beside `truth.csv`.
    pub reference: Option<design::trajectory::Trajectory>,
}

/// The largest JSON or TOML file of a run directory read (`summary.json`, `histograms.json`,
/// the config's copy), 16 MiB: a summary is a few kB, the histograms some hundred kB.
pub const MAX_RUN_FILE_BYTES: u64 = 16 << 20;

/// A text file of a run directory (at most [`MAX_RUN_FILE_BYTES`]), or a trajectory or
/// switching-function file (`plot-trajectory`, at most `design`'s `MAX_TRAJECTORY_BYTES`).
pub(crate) fn read_text(path: &Path, max_bytes: u64) -> Result<String, ReportError> {
    Ok(settings::read_text_bounded(path, "a run file", max_bytes)?)
}

pub(crate) fn invalid(path: &Path, what: impl std::fmt::Display) -> ReportError {
    ReportError::Invalid {
        path: path.to_owned(),
        what: what.to_string(),
    }
}

/// Read a run directory (module text).
pub fn load_run(dir: &Path) -> Result<RunData, ReportError> {
    let summary_path = dir.join("summary.json");
    let summary_json: serde_json::Value =
        serde_json::from_str(&read_text(&summary_path, MAX_RUN_FILE_BYTES)?).map_err(|e| {
            invalid(
                &summary_path,
                format!("not JSON: {}", settings::clip_message(&e.to_string())),
            )
        })?;
    if summary_json["schema"] != crate::summary::SCHEMA {
        return Err(invalid(
            &summary_path,
            format!(
                "schema {} is not {}",
                summary_json["schema"],
                crate::summary::SCHEMA
            ),
        ));
    }
    let summary: Summary = serde_json::from_value(summary_json).map_err(|e| {
        invalid(
            &summary_path,
            format!(
                "not a run summary: {}",
                settings::clip_message(&e.to_string())
            ),
        )
    })?;
    let model = summary.model.clone();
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
            serde_json::from_str(&read_text(&hist_path, MAX_RUN_FILE_BYTES)?).map_err(|e| {
                invalid(
                    &hist_path,
                    format!(
                        "not a histograms file: {}",
                        settings::clip_message(&e.to_string())
                    ),
                )
            })?,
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
        let text = read_text(&config_path, MAX_RUN_FILE_BYTES)?;
        let v: toml::Value = toml::from_str(&text).map_err(|e| {
            invalid(
                &config_path,
                format!("not TOML: {}", settings::toml_message(&text, &e)),
            )
        })?;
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
    let estimated = !summary.open_loop
        && table
            .as_ref()
            .is_some_and(|t| t.periods.iter().any(|p| p.estimator.is_some()));
    let truth = runtime::truth::read_run_truth(dir)?;
    let reference_path = dir.join(crate::intersample::REFERENCE_FILE);
    // The trajectory's own states and inputs: its model preset's.
    let preset = plant_model::config::Preset::ALL
        .iter()
        .find(|p| p.name() == model)
        .copied();
    let reference = match preset {
        Some(p) if trace.is_some() && reference_path.exists() => {
            Some(design::trajectory::Trajectory::read_file(
                &reference_path,
                &design::trajectory::Expect {
                    bounds: None,
                    ..design::trajectory::Expect::for_preset(p, None)
                },
            )?)
        }
        _ => None,
    };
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
        truth,
        reference,
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_names_cover_every_state_and_input() {
        let (s, u) = axis_names("xy-table", 4, 2);
        assert_eq!(s[0], ("X".to_string(), "m".to_string()));
        assert_eq!(u[1], "u_Y (A)");
        let (s, u) = axis_names("unknown", 3, 1);
        assert_eq!((s[2].0.as_str(), u[0].as_str()), ("x3", "u1"));
    }
}
