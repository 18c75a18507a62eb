//! `controller fidelity --config F [--out DIR] [--json] [--plot] [--no-noise]`: does lock-step predict real
//! time? The config's pair runs in real time (two processes on the bus, as `launch`), then its
//! lock-step twin in this process: the same model, the same integration step (lock-step with
//! `period / step` RK4 sub-steps per interval), the same reference, tables and seed. The two
//! traces are compared at the samples of the motion ([`report::fidelity`]).
//!
//! `DIR/realtime/` and `DIR/lockstep/` are the two run directories, `DIR/fidelity.json` the
//! result, and with `--plot` `DIR/plot/compare.html` overlays the two runs (`controller
//! compare`: real time is run A, lock-step run B).
//!
//! Noise makes the two differ by more than their timing: the twins draw the same seed at
//! different instants (the real-time plant per step of the wall clock, the lock-step one per
//! sub-step), so compare noise-free configs for the figure of merit: `--no-noise` runs both
//! with the config's `[plant.noise]` removed (a copy, `DIR/config-no-noise.toml`, with its
//! file paths made absolute).

use crate::config::{PairConfig, load_pair};
use crate::launch::{LaunchError, LaunchOptions, launch};
use plant_model::config::{ConfigError, PlantMode};
use report::fidelity::{Fidelity, FidelityError, compare_traces};
use report::summary::Summary;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What `controller fidelity` was asked.
#[derive(Debug, Clone)]
pub struct FidelityOptions {
    pub config: PathBuf,
    /// The output directory (default `runs/<instance>-<UTC timestamp>`; the CLI's instance
    /// defaults to `fidelity-<pid>`).
    pub out: Option<PathBuf>,
    pub instance: String,
    pub plant_bin: PathBuf,
    /// Overlay the two runs' figures (`controller compare`).
    pub plot: bool,
    /// Both runs without the plant's noise (`[plant.noise]` removed).
    pub no_noise: bool,
    /// Both runs at this period instead of `controller.period` (one of the table's).
    pub period: Option<std::time::Duration>,
}

/// Why the comparison was not made.
#[derive(Debug, thiserror::Error)]
pub enum FidelityRunError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(
        "{0}: fidelity compares a real-time run with its lock-step twin: set plant.mode = \"realtime\" (with its step)"
    )]
    NotRealtime(PathBuf),
    #[error(
        "{path}: the period {period_ns} ns is not a whole number of plant steps of {step_ns} ns (plant.step)"
    )]
    OffGrid {
        path: PathBuf,
        period_ns: u64,
        step_ns: u64,
    },
    #[error("the {which} run failed: {error}")]
    Run {
        which: &'static str,
        error: Box<LaunchError>,
    },
    #[error("the {which} run recorded no trace in {dir}: {error}")]
    Trace {
        which: &'static str,
        dir: PathBuf,
        error: runtime::trace::TraceReadError,
    },
    #[error(transparent)]
    Compare(#[from] FidelityError),
    #[error("cannot write {path}: {error}")]
    Write {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error(transparent)]
    Plot(#[from] report::run::ReportError),
    #[error("{path}: {what}")]
    Copy { path: PathBuf, what: String },
}

/// One run of the two.
#[derive(Debug, Clone, Serialize)]
pub struct RunRef {
    pub dir: String,
    pub outcome: String,
    pub ticks: u64,
    pub missed_deadlines: u64,
    /// Per state, the run's largest |x - x_ref| over the motion.
    pub tracking_error_max: Vec<f64>,
}

/// `fidelity.json` (and the `--json` output).
#[derive(Debug, Clone, Serialize)]
pub struct FidelityReport {
    pub schema: &'static str,
    pub config: String,
    /// The runs had the plant's noise removed (`--no-noise`).
    pub no_noise: bool,
    pub period_s: f64,
    /// The plant's integration step, s: the real-time plant's step, the lock-step twin's
    /// `period / substeps`.
    pub step_s: f64,
    pub lockstep_substeps: u32,
    /// The states' names, for the per-state arrays.
    pub states: Vec<String>,
    pub realtime: RunRef,
    pub lockstep: RunRef,
    pub fidelity: Fidelity,
    /// `DIR/plot/compare.html` with `--plot`.
    pub plot: Option<String>,
    /// The directory of this report (`--out`, or the one made): `fidelity.json`, both runs.
    pub run_dir: String,
}

impl FidelityReport {
    /// The report for a person.
    pub fn to_text(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "fidelity of {}{} (period {} ms, step {} ms; lock-step twin with {} sub-steps)",
            self.config,
            if self.no_noise { " without noise" } else { "" },
            self.period_s * 1e3,
            self.step_s * 1e3,
            self.lockstep_substeps
        );
        let _ = writeln!(
            s,
            "  real time  {} ({} ticks, {} deadline misses), {}",
            self.realtime.outcome,
            self.realtime.ticks,
            self.realtime.missed_deadlines,
            self.realtime.dir
        );
        let _ = writeln!(
            s,
            "  lock-step  {} ({} ticks), {}",
            self.lockstep.outcome, self.lockstep.ticks, self.lockstep.dir
        );
        let f = &self.fidelity;
        let _ = writeln!(
            s,
            "  samples    {} matched, {} real-time without a twin, {} lock-step without a twin",
            f.matched_samples, f.unmatched_realtime, f.unmatched_lockstep
        );
        if f.realtime_without_their_sample > 0 {
            let _ = writeln!(
                s,
                "             {} real-time ticks without the sample of their instant (late: the previous one taken), left out",
                f.realtime_without_their_sample
            );
        }
        let _ = writeln!(
            s,
            "  {:<8} {:>14} {:>14} {:>18} {:>10}",
            "state", "max |diff|", "RMS diff", "lock-step max err", "ratio"
        );
        for (name, st) in self.states.iter().zip(&f.states) {
            let _ = writeln!(
                s,
                "  {:<8} {:>14.4e} {:>14.4e} {:>18.4e} {:>10}",
                name,
                st.max_abs_diff,
                st.rms_diff,
                st.lockstep_tracking_error_max,
                st.ratio
                    .map_or("n/a".to_string(), |r| format!("{:.1} %", r * 100.0))
            );
        }
        if let Some(r) = f.max_ratio {
            let _ = writeln!(
                s,
                "  largest ratio {:.1} % (max |real time - lock-step| / lock-step max tracking error)",
                r * 100.0
            );
        }
        if let Some(p) = &self.plot {
            let _ = writeln!(s, "  plot       {p}");
        }
        s
    }
}

/// The lock-step twin of a real-time config: the same everything, the plant stepped in lock-step
/// with the real-time step as its sub-step.
pub fn lockstep_twin(cfg: &PairConfig) -> Result<(PairConfig, u32, u64), FidelityRunError> {
    let PlantMode::Realtime { step } = cfg.plant.mode else {
        return Err(FidelityRunError::NotRealtime(cfg.path.clone()));
    };
    let step_ns = step.as_nanos() as u64;
    let period_ns = cfg.controller.period_ns.get();
    if step_ns == 0 || !period_ns.is_multiple_of(step_ns) {
        return Err(FidelityRunError::OffGrid {
            path: cfg.path.clone(),
            period_ns,
            step_ns,
        });
    }
    let substeps = u32::try_from(period_ns / step_ns).unwrap_or(u32::MAX);
    let mut twin = cfg.clone();
    twin.plant.mode = PlantMode::Lockstep { substeps };
    Ok((twin, substeps, step_ns))
}

fn run_ref(dir: &Path, s: &Summary) -> RunRef {
    RunRef {
        dir: dir.display().to_string(),
        outcome: s.outcome.as_str().to_string(),
        ticks: s.ticks,
        missed_deadlines: s.missed_deadlines,
        tracking_error_max: s.tracking_error_max.clone(),
    }
}

/// The config at `path` with `[plant.noise]` removed (`no_noise`) and `controller.period` set
/// to `period` (if given), its relative file paths (`design.table`, `design.trajectory.path`,
/// `controller.schedule.table`) made absolute, so the copy reads the same files from anywhere.
pub fn config_copy(
    path: &Path,
    no_noise: bool,
    period: Option<std::time::Duration>,
) -> Result<String, FidelityRunError> {
    let bad = |what: String| FidelityRunError::Copy {
        path: path.to_path_buf(),
        what,
    };
    let text = settings::read_file(path)?;
    let mut doc: toml::Table =
        toml::from_str(&text).map_err(|e| bad(settings::toml_message(&text, &e)))?;
    let base = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let base = std::fs::canonicalize(base).map_err(|e| bad(e.to_string()))?;
    if no_noise && let Some(p) = doc.get_mut("plant").and_then(|v| v.as_table_mut()) {
        p.remove("noise");
    }
    if let Some(period) = period {
        let c = doc
            .get_mut("controller")
            .and_then(|v| v.as_table_mut())
            .ok_or_else(|| bad("no [controller] table".into()))?;
        c.insert(
            "period".into(),
            toml::Value::String(format!("{}ns", period.as_nanos())),
        );
    }
    let absolute = |t: &mut toml::Table, key: &str| {
        if let Some(toml::Value::String(s)) = t.get_mut(key)
            && Path::new(s.as_str()).is_relative()
        {
            *s = base.join(s.as_str()).display().to_string();
        }
    };
    if let Some(d) = doc.get_mut("design").and_then(|v| v.as_table_mut()) {
        absolute(d, "table");
        if let Some(t) = d.get_mut("trajectory").and_then(|v| v.as_table_mut()) {
            absolute(t, "path");
        }
    }
    if let Some(s) = doc
        .get_mut("controller")
        .and_then(|v| v.as_table_mut())
        .and_then(|c| c.get_mut("schedule"))
        .and_then(|v| v.as_table_mut())
    {
        absolute(s, "table");
    }
    toml::to_string(&doc).map_err(|e| bad(e.to_string()))
}

/// Run both and compare them (module text).
pub fn run(opts: &FidelityOptions) -> Result<FidelityReport, FidelityRunError> {
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| crate::launch::default_out_dir(&opts.instance));
    let cfg = if opts.no_noise || opts.period.is_some() {
        let copy = out.join(if opts.no_noise {
            "config-no-noise.toml"
        } else {
            "config-period.toml"
        });
        let write = |e: std::io::Error| FidelityRunError::Write {
            path: copy.clone(),
            error: e,
        };
        std::fs::create_dir_all(&out).map_err(write)?;
        std::fs::write(
            &copy,
            config_copy(&opts.config, opts.no_noise, opts.period)?,
        )
        .map_err(write)?;
        load_pair(&copy)?
    } else {
        load_pair(&opts.config)?
    };
    let (twin, substeps, step_ns) = lockstep_twin(&cfg)?;
    let (rt_dir, ls_dir) = (out.join("realtime"), out.join("lockstep"));
    let rt = launch(
        &cfg,
        &LaunchOptions {
            out: Some(rt_dir.clone()),
            plant_bin: Some(opts.plant_bin.clone()),
            ..LaunchOptions::scenario(opts.instance.clone())
        },
    )
    .map_err(|e| FidelityRunError::Run {
        which: "real-time",
        error: Box::new(e),
    })?;
    let ls = launch(
        &twin,
        &LaunchOptions {
            out: Some(ls_dir.clone()),
            in_process: true,
            ..LaunchOptions::scenario(opts.instance.clone())
        },
    )
    .map_err(|e| FidelityRunError::Run {
        which: "lock-step",
        error: Box::new(e),
    })?;
    let read = |which: &'static str, dir: &Path| {
        runtime::trace::read_run_trace(dir).map_err(|error| FidelityRunError::Trace {
            which,
            dir: dir.to_path_buf(),
            error,
        })
    };
    let fidelity = compare_traces(&read("real-time", &rt_dir)?, &read("lock-step", &ls_dir)?)?;
    let plot = if opts.plot {
        let index = report::compare(&rt_dir, &ls_dir, &out.join("plot"))?;
        Some(index.html.display().to_string())
    } else {
        None
    };
    let p = cfg.plant.preset;
    let (states, _) = report::run::axis_names(p.name(), cfg.plant.n_law_states(), p.n_inputs());
    let report = FidelityReport {
        schema: "robotctl.fidelity.v1",
        config: opts.config.display().to_string(),
        no_noise: opts.no_noise,
        period_s: cfg.controller.period().as_secs_f64(),
        step_s: step_ns as f64 * 1e-9,
        lockstep_substeps: substeps,
        states: states.into_iter().map(|(n, _)| n).collect(),
        realtime: run_ref(&rt_dir, &rt.summary),
        lockstep: run_ref(&ls_dir, &ls.summary),
        fidelity,
        plot,
        run_dir: out.display().to_string(),
    };
    let path = out.join("fidelity.json");
    let json = serde_json::to_string_pretty(&report).map_err(|e| FidelityRunError::Write {
        path: path.clone(),
        error: std::io::Error::other(e),
    })?;
    std::fs::write(&path, json + "\n").map_err(|error| FidelityRunError::Write { path, error })?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(name: &str) -> PairConfig {
        load_pair(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../configs")
                .join(name),
        )
        .unwrap()
    }

    /// `--no-noise`: the copy has no `[plant.noise]`, reads the same table from elsewhere, and
    /// is otherwise the same config.
    #[test]
    fn the_noise_free_copy_drops_only_the_noise_and_keeps_the_files() {
        let orig = shipped("soak-1khz.toml");
        assert!(orig.plant.noise.is_some());
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/soak-1khz.toml");
        let dir = std::env::temp_dir().join(format!("robotctl-nonoise-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let copy = dir.join("c.toml");
        std::fs::write(&copy, config_copy(&src, true, None).unwrap()).unwrap();
        let mut c = load_pair(&copy).unwrap();
        let mut orig = orig;
        assert!(c.plant.noise.is_none());
        // The table is the same file, named by an absolute path in the copy.
        let table = |c: &mut PairConfig| match &mut c.controller.schedule {
            crate::config::ScheduleConfig::Table { file, .. } => std::mem::take(file),
            other => panic!("{other:?}"),
        };
        let (a, b) = (table(&mut c), table(&mut orig));
        assert!(
            a.is_absolute() && a.ends_with("configs/../tables/soak-1khz.rctl"),
            "{a:?}"
        );
        assert!(b.ends_with("configs/../tables/soak-1khz.rctl"), "{b:?}");
        assert_eq!(c.controller, orig.controller);
        assert_eq!(c.plant.mode, orig.plant.mode);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// `--period`: the copy runs at the period given, its noise kept unless asked.
    #[test]
    fn the_period_copy_changes_only_the_period() {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/default.toml");
        let dir = std::env::temp_dir().join(format!("robotctl-period-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let copy = dir.join("c.toml");
        let period = std::time::Duration::from_millis(1);
        std::fs::write(&copy, config_copy(&src, false, Some(period)).unwrap()).unwrap();
        let c = load_pair(&copy).unwrap();
        let orig = shipped("default.toml");
        assert_eq!(c.controller.period(), period);
        assert_eq!(
            orig.controller.period(),
            std::time::Duration::from_millis(10)
        );
        assert_eq!(c.plant.noise, orig.plant.noise);
        assert_eq!(c.controller.duration, orig.controller.duration);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_twin_is_the_same_config_in_lock_step_on_the_same_step() {
        let cfg = shipped("soak-1khz.toml");
        let PlantMode::Realtime { step } = cfg.plant.mode else {
            panic!("the soak config runs in real time")
        };
        let (twin, substeps, step_ns) = lockstep_twin(&cfg).unwrap();
        assert_eq!(step_ns, step.as_nanos() as u64);
        assert_eq!(
            u64::from(substeps) * step_ns,
            cfg.controller.period_ns.get()
        );
        assert_eq!(twin.plant.mode, PlantMode::Lockstep { substeps });
        // Everything else is the config's.
        let mut back = twin.clone();
        back.plant.mode = cfg.plant.mode;
        assert_eq!(back, cfg);
    }

    #[test]
    fn a_lock_step_config_has_no_twin() {
        let cfg = shipped("ibm7535-lockstep.toml");
        let e = lockstep_twin(&cfg).unwrap_err().to_string();
        assert!(e.contains("plant.mode"), "{e}");
    }
}
