//! Supervision of a run (tokio, outside the real-time loop): start the plant as a child process,
//! run the loop on its own thread, stop both at the end, on SIGINT and on SIGTERM, and write the
//! run directory.
//!
//! # The run directory
//!
//! Made before the first tick (`runs/<instance>-<UTC timestamp>/` unless `--out` says):
//!
//! | file | written | what |
//! | --- | --- | --- |
//! | `config.toml` | at the start | a copy of the config the run used |
//! | `gain_table.rctl` | at the start | a copy of the gain table it ran with (table schedules) |
//! | `trace.csv`, `trace.bin` | streamed during the run | the trace ([`runtime::trace`]), while recording is on |
//! | `truth.csv` | streamed during the run | the plant's true state between the samples ([`runtime::truth`]), where `[plant] true_state_every` asks for it |
//! | `reference.csv` | at the start | with `truth.csv`: the design's continuous reference `x_r(t)` on the table's final time (the trajectory file format), for the deviation over t ([`report::intersample`]) |
//! | `histograms.json` | at the end | the telemetry histograms ([`runtime::telemetry::HistogramsFile`]) |
//! | `summary.json` | at the end | [`Summary`], with the table's hashes |
//!
//! A launch that fails before its first recorded row removes what it had put there. Every file
//! but the streamed trace is written under a temporary name and renamed ([`write_atomically`]):
//! whole or absent. A file that cannot be written is a sentence in the summary's `errors`,
//! which still reaches stdout; so does a plant that exits during the run
//! (`outcome` `plant_exited`).

use crate::config::{PairConfig, ScheduleConfig};
use nalgebra::SVector;
use plant_model::config::PlantMode;
use report::summary::{GainTableRef, Outcome, Summary};
use runtime::rt::{Drive, LoopError, LoopSettings, run_in_process, run_loop};
use runtime::schedule::{Schedule, ScheduleError};
use runtime::tick::{ApproachTicks, Ticker};
use runtime::trace::TraceOut;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error(
        "plant binary not found at {0}: build both binaries (scripts/launch.sh does) or pass --plant-bin"
    )]
    PlantBinaryMissing(PathBuf),
    #[error("cannot start the plant {bin}: {error}")]
    PlantSpawn { bin: PathBuf, error: std::io::Error },
    /// The plant `launch` started exited before it answered on the bus (its own error is on
    /// stderr above: a bad `[plant]`, `--require-rt` refused, ...).
    #[error(
        "the plant of instance {instance:?} exited ({status}) before it answered on the bus: its error is in the lines above"
    )]
    PlantExitedBeforeStart { instance: String, status: String },
    #[error(
        "model {model} has {nx} states and {nu} inputs: the controller is not built for these sizes"
    )]
    UnsupportedSizes {
        model: &'static str,
        nx: usize,
        nu: usize,
    },
    #[error(transparent)]
    Schedule(#[from] ScheduleError),
    #[error(transparent)]
    Table(#[from] crate::tables::LoadError),
    #[error(transparent)]
    ForceLoop(#[from] crate::forceloop::ForceLoopSetupError),
    #[error(transparent)]
    Loop(#[from] LoopError),
    #[error("the true state between the samples: {0}")]
    Truth(#[from] runtime::truth::TruthError),
    #[error("the run's feed: {0}")]
    Feed(#[from] crate::feed::FeedError),
    #[error("in-process plant: {0}")]
    InProcess(plant_sim::process::PlantError),
    /// The plant's model or noise cannot be built from the config (the plant process would
    /// refuse it at its start).
    #[error("plant: {0}")]
    PlantSetup(plant_sim::process::PlantError),
    #[error("the real-time loop thread panicked")]
    LoopPanicked,
    #[error("the supervision thread panicked")]
    SupervisorPanicked,
    #[error(transparent)]
    Plane(#[from] crate::plane::PlaneError),
    #[error("{what}: {error}")]
    Io { what: String, error: std::io::Error },
    #[error(
        "instance {instance:?} is in use by {holders}: a plant of it is still running after {waited_s} s (another pair's, or one started by hand); stop it (`kill <pid>`) or use another --instance"
    )]
    InstanceInUse {
        instance: String,
        /// `pid N (plant-<instance>)`, the live nodes of the instance.
        holders: String,
        waited_s: u64,
    },
    /// SIGINT or SIGTERM before the run began: nothing ran, nothing of the instance is left.
    #[error("stopped by {} while waiting for {waiting}; nothing was run", signal_name(*.signal))]
    Signalled {
        signal: i32,
        /// What it was waiting for, in words.
        waiting: String,
    },
    #[error(transparent)]
    Bus(#[from] bus::BusError),
}

/// `SIGINT`, `SIGTERM`, or `signal N`.
fn signal_name(signal: i32) -> String {
    match signal {
        nix::libc::SIGINT => "SIGINT".into(),
        nix::libc::SIGTERM => "SIGTERM".into(),
        n => format!("signal {n}"),
    }
}

impl LaunchError {
    /// The exit status of a launch stopped by a signal before its run (128 + N), if it was.
    pub fn exit_code(&self) -> Option<u8> {
        match self {
            LaunchError::Signalled { signal, .. } => Some(128u8.saturating_add(*signal as u8)),
            _ => None,
        }
    }
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> LaunchError {
    let what = what.into();
    move |error| LaunchError::Io { what, error }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    pub instance: String,
    /// Run directory; `None`: `runs/<instance>-<UTC timestamp>/`.
    pub out: Option<PathBuf>,
    /// Start the plant as a child process (`launch`); `None` attaches to a running one (`run`).
    pub plant_bin: Option<PathBuf>,
    /// Lock-step with the plant in this process, no bus and no child (`launch --in-process`).
    pub in_process: bool,
    /// Start disarmed and wait for `arm` and `start` on the control plane (a daemon), instead
    /// of approaching and running at once.
    pub start_disarmed: bool,
    /// After the motion keep holding its final point until `stop` (or a signal).
    pub stay: bool,
    /// Record the trace from the start (`launch` unless `--no-record`); off, rows are recorded
    /// only after `record start` on the control plane (and counted while off).
    pub record: bool,
    /// Serve the live view to Foxglove on this address (`--foxglove`); not in process.
    pub foxglove: Option<std::net::SocketAddr>,
    /// The live view's rate (Foxglove and the plane's `subscribe`), messages per channel per
    /// second (`--live-rate`).
    pub live_rate_hz: f64,
    /// Every real-time step asked for must be applied, the loop's and the plant's
    /// (`--require-rt`: the plant `launch` starts gets it too), or nothing runs.
    pub require_rt: bool,
}

impl LaunchOptions {
    /// A scenario run: approach, motion, end (no waiting for requests).
    pub fn scenario(instance: impl Into<String>) -> Self {
        Self {
            instance: instance.into(),
            out: None,
            plant_bin: None,
            in_process: false,
            start_disarmed: false,
            stay: false,
            record: true,
            foxglove: None,
            live_rate_hz: crate::feed::DEFAULT_RATE_HZ,
            require_rt: false,
        }
    }
}

/// How a run ended, for the exit status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    Completed,
    ApproachTimedOut,
    Tripped,
    Signal(i32),
    /// The plant process exited before the run ended.
    PlantExited,
}

impl Ending {
    /// Process exit status: 0 completed, 1 failed, 128+N for a signal.
    pub fn exit_code(self) -> u8 {
        match self {
            Ending::Completed => 0,
            Ending::ApproachTimedOut | Ending::Tripped | Ending::PlantExited => 1,
            Ending::Signal(n) => 128u8.saturating_add(n as u8),
        }
    }
}

pub struct LaunchResult {
    pub summary: Summary,
    pub out_dir: PathBuf,
    pub ending: Ending,
}

impl LaunchResult {
    /// The process exit status: the ending's, and 1 for a run that completed but whose files
    /// could not all be written (`summary.errors`).
    pub fn exit_code(&self) -> u8 {
        match self.ending.exit_code() {
            0 if !self.summary.errors.is_empty() => 1,
            code => code,
        }
    }
}

/// Write `bytes` to `path` under a temporary name in the same directory, then rename it: a
/// reader sees the old file or the whole new one, never a part (a full disk leaves no empty
/// file behind: the temporary is removed).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write as _;
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other("no file name"))?;
    let tmp = path.with_file_name(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// The plant binary beside the running executable (both are built into the same target dir).
pub fn default_plant_bin() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(|d| d.join("plant-sim")))
        .unwrap_or_else(|| PathBuf::from("plant-sim"))
}

/// `runs/<instance>-<UTC timestamp>`.
pub fn default_out_dir(instance: &str) -> PathBuf {
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now())
        .to_string()
        .replace([':', '-'], "");
    PathBuf::from("runs").join(format!("{instance}-{stamp}"))
}

pub use report::summary::GAIN_TABLE_COPY;

/// A run directory made for a launch, and what the launch put there first.
struct RunDir {
    path: PathBuf,
    /// The directories the launch created, innermost first (`runs/` too, the first time).
    created: Vec<PathBuf>,
}

impl RunDir {
    /// Create the directory, copy the config and write the gain table's copy.
    fn prepare(
        path: &Path,
        cfg: &PairConfig,
        table: Option<(&Path, &gain_table::GainTable)>,
    ) -> Result<(Self, Option<GainTableRef>), LaunchError> {
        // With the true state between the samples: the reference it is held against.
        let reference = cfg
            .plant
            .true_state_every_ns
            .and_then(|_| continuous_reference(cfg, table.map(|(_, t)| t)));
        let show = path.display();
        let created: Vec<PathBuf> = path
            .ancestors()
            .take_while(|a| !a.as_os_str().is_empty() && !a.exists())
            .map(Path::to_path_buf)
            .collect();
        std::fs::create_dir_all(path).map_err(io(format!("cannot create run directory {show}")))?;
        let dir = Self {
            path: path.to_path_buf(),
            created,
        };
        let copied = (|| {
            let text = std::fs::read(&cfg.path)
                .map_err(io(format!("cannot read the config {}", cfg.path.display())))?;
            write_atomically(&path.join("config.toml"), &text)
                .map_err(io(format!("cannot copy the config into {show}")))?;
            if let Some(r) = &reference {
                write_atomically(
                    &path.join(report::intersample::REFERENCE_FILE),
                    r.to_csv().as_bytes(),
                )
                .map_err(io(format!("cannot write the reference into {show}")))?;
            }
            let Some((file, t)) = table else {
                return Ok(None);
            };
            // The table as loaded (its encoding is the file's bytes), so the copy is what the
            // run applies even if the source file changes meanwhile.
            let bytes = gain_table::encode(t).map_err(|e| LaunchError::Io {
                what: format!("cannot encode the gain table {}", file.display()),
                error: std::io::Error::other(e),
            })?;
            write_atomically(&path.join(GAIN_TABLE_COPY), &bytes)
                .map_err(io(format!("cannot copy the gain table into {show}")))?;
            Ok(Some(GainTableRef {
                source: file.display().to_string(),
                copy: GAIN_TABLE_COPY.to_string(),
                design_hash: t.header.design_hash.clone(),
                file_blake3: blake3::hash(&bytes).to_hex().to_string(),
                periods_ns: t.periods.iter().map(|p| p.period_ns).collect(),
                periods_s: t.periods.iter().map(|p| p.period_s()).collect(),
            }))
        })();
        match copied {
            Ok(r) => Ok((dir, r)),
            Err(e) => {
                dir.discard();
                Err(e)
            }
        }
    }

    /// A launch that failed: remove what it put here when nothing was recorded (best effort).
    fn discard(&self) {
        if runtime::trace::bin_has_rows(&self.path.join(runtime::trace::BIN_FILE)) {
            return;
        }
        for f in [
            "config.toml",
            GAIN_TABLE_COPY,
            runtime::trace::CSV_FILE,
            runtime::trace::BIN_FILE,
            runtime::truth::TRUTH_FILE,
            report::intersample::REFERENCE_FILE,
            crate::feed::MCAP_FILE,
        ] {
            let _ = std::fs::remove_file(self.path.join(f));
        }
        for d in &self.created {
            if std::fs::remove_dir(d).is_err() {
                break;
            }
        }
    }
}

/// The design's continuous reference `x_r(t)` as the table's intervals saw it: time-scaled to
/// the table's final time (section 3.3). `None` for a design that makes its own reference or
/// a run without a table.
fn continuous_reference(
    cfg: &PairConfig,
    table: Option<&gain_table::GainTable>,
) -> Option<design::trajectory::Trajectory> {
    let spec = cfg.design.as_ref()?;
    if matches!(spec.trajectory, design::spec::TrajectorySpec::Designed) {
        return None;
    }
    let t_final_s = table?.header.t_final_ns as f64 * 1e-9;
    match design::spec::reference(&cfg.plant, spec) {
        Ok(r) if t_final_s > 0.0 && (r.duration_s() - t_final_s).abs() > 1e-12 => {
            Some(r.time_scaled(t_final_s))
        }
        Ok(r) => Some(r),
        Err(e) => {
            tracing::warn!(
                "no reference.csv: the design's reference cannot be read again ({e}); the true state between the samples is recorded without its deviation"
            );
            None
        }
    }
}

/// Run a pair (or the controller alone) on a validated config.
pub fn launch(cfg: &PairConfig, opts: &LaunchOptions) -> Result<LaunchResult, LaunchError> {
    let p = cfg.plant.preset;
    match (cfg.plant.n_law_states(), p.n_inputs()) {
        (4, 2) => launch_sized::<4, 2>(cfg, opts),
        (6, 2) => launch_sized::<6, 2>(cfg, opts),
        (4, 1) => launch_sized::<4, 1>(cfg, opts),
        (nx, nu) => Err(LaunchError::UnsupportedSizes {
            model: p.name(),
            nx,
            nu,
        }),
    }
}

/// Everything a run applies, made and checked before anything starts: the schedules of every
/// period (the configured one and those a swap may take), their force loops, the ticker.
struct Prepared<const NX: usize, const NU: usize> {
    ticker: Ticker<NX, NU>,
    open_loop: bool,
}

/// Build what a run applies from a validated config and its table (a table schedule's, already
/// matched to the config). `launch` and `check` both come through here, so `check` refuses
/// what `launch` would.
fn prepare_sized<const NX: usize, const NU: usize>(
    cfg: &PairConfig,
    table: Option<&gain_table::GainTable>,
    start_disarmed: bool,
) -> Result<Prepared<NX, NU>, LaunchError> {
    let c = &cfg.controller;
    let period_ns = c.period_ns.get();
    // The schedule of the configured period, and those of the table's other periods (all
    // made before the first tick, for period swaps).
    let (schedule, others) = match (&c.schedule, table) {
        (ScheduleConfig::Setpoint(sp), _) => {
            (Schedule::<NX, NU>::setpoint(period_ns, sp)?, Vec::new())
        }
        (ScheduleConfig::Table { open_loop, .. }, Some(table)) => {
            let name = cfg.plant.preset.name();
            let make = |p: u64| -> Result<Schedule<NX, NU>, ScheduleError> {
                let s = Schedule::<NX, NU>::from_table(table, name, p)?;
                Ok(if *open_loop { s.open_loop() } else { s })
            };
            let others = table
                .periods
                .iter()
                .filter(|p| p.period_ns != period_ns)
                .map(|p| make(p.period_ns))
                .collect::<Result<Vec<_>, _>>()?;
            (make(period_ns)?, others)
        }
        (ScheduleConfig::Table { file, .. }, None) => {
            return Err(LaunchError::Io {
                what: format!("the gain table {} is not loaded", file.display()),
                error: std::io::Error::from(std::io::ErrorKind::NotFound),
            });
        }
    };
    // The outer force loop of a soft-contact force design, per period's schedule.
    let (schedule, others) = match cfg.design.as_ref().and_then(|d| d.soft_contact.as_ref()) {
        Some(sc) => {
            let with = |s: Schedule<NX, NU>| -> Result<Schedule<NX, NU>, LaunchError> {
                Ok(match crate::forceloop::force_loop(&cfg.plant, sc, &s)? {
                    Some(fl) => s.with_force_loop(fl),
                    None => s,
                })
            };
            (
                with(schedule)?,
                others
                    .into_iter()
                    .map(with)
                    .collect::<Result<Vec<_>, _>>()?,
            )
        }
        None => (schedule, others),
    };
    let open_loop = matches!(
        c.schedule,
        ScheduleConfig::Table {
            open_loop: true,
            ..
        }
    );
    // The motion's last tick: `duration / period`, or an unequally sampled table's last
    // instant at or before the duration.
    let k_final = if schedule.is_uniform() {
        c.motion_ticks
    } else {
        schedule.index_at_or_before(u64::try_from(c.duration.as_nanos()).unwrap_or(u64::MAX))
    };
    let approach = c.approach.map(|a| ApproachTicks {
        tolerance: a.tolerance,
        settle_ticks: a.settle_ticks,
        timeout_ticks: a.timeout_ticks,
    });
    let u_max = SVector::<f64, NU>::from_iterator(c.u_max.iter().copied());
    let faults = c.faults.limits::<NX>(cfg.plant.mode);
    let mut ticker = Ticker::new(schedule, u_max, approach, k_final)
        .with_other_periods(others)
        .with_faults(faults);
    if start_disarmed {
        ticker = ticker.start_disarmed();
    }
    Ok(Prepared { ticker, open_loop })
}

/// What `check` found, beyond the config itself.
#[derive(Debug)]
pub struct CheckReport {
    /// A table schedule's table file and what it holds.
    pub table: Option<(PathBuf, TableCheck)>,
}

/// A table schedule's table as `check` finds it.
#[derive(Debug)]
pub enum TableCheck {
    /// The table the run applies, with its periods (ns); its schedules were built and checked.
    Ready { periods_ns: Vec<u64> },
    /// With a `[design]`: missing, unreadable or stale; `launch` will design it (why).
    WillDesign(String),
}

/// Every validation `launch` makes before it starts anything, and nothing else: the model's
/// sizes, the plant's set-up (its model and noise, as the plant process builds them), the
/// table (read and matched, never designed or written) and everything built from it.
pub fn check(cfg: &PairConfig) -> Result<CheckReport, LaunchError> {
    let p = cfg.plant.preset;
    match (cfg.plant.n_law_states(), p.n_inputs()) {
        (4, 2) => check_sized::<4, 2>(cfg),
        (6, 2) => check_sized::<6, 2>(cfg),
        (4, 1) => check_sized::<4, 1>(cfg),
        (nx, nu) => Err(LaunchError::UnsupportedSizes {
            model: p.name(),
            nx,
            nu,
        }),
    }
}

fn check_sized<const NX: usize, const NU: usize>(
    cfg: &PairConfig,
) -> Result<CheckReport, LaunchError> {
    plant_sim::process::validate(&cfg.plant).map_err(LaunchError::PlantSetup)?;
    use crate::tables::TableStatus;
    let table = match &cfg.controller.schedule {
        ScheduleConfig::Setpoint(_) => {
            prepare_sized::<NX, NU>(cfg, None, false)?;
            None
        }
        ScheduleConfig::Table { file, .. } => {
            let found = match crate::tables::inspect(cfg, file)? {
                TableStatus::Ready(t) => {
                    prepare_sized::<NX, NU>(cfg, Some(&t), false)?;
                    TableCheck::Ready {
                        periods_ns: t.periods.iter().map(|p| p.period_ns).collect(),
                    }
                }
                TableStatus::WillDesign(why) => TableCheck::WillDesign(why),
            };
            Some((file.clone(), found))
        }
    };
    Ok(CheckReport { table })
}

/// The ticker of a batch of in-process runs (`controller montecarlo`): the table loaded (or
/// designed, as `launch` would) once, and everything built from it, as `launch` builds it.
pub(crate) fn batch_ticker<const NX: usize, const NU: usize>(
    cfg: &PairConfig,
) -> Result<(Ticker<NX, NU>, Option<gain_table::GainTable>), LaunchError> {
    let table = match &cfg.controller.schedule {
        ScheduleConfig::Setpoint(_) => None,
        ScheduleConfig::Table { file, .. } => Some(crate::tables::load_or_design(cfg, file)?),
    };
    let Prepared { ticker, .. } = prepare_sized::<NX, NU>(cfg, table.as_ref(), false)?;
    Ok((ticker, table))
}

fn launch_sized<const NX: usize, const NU: usize>(
    cfg: &PairConfig,
    opts: &LaunchOptions,
) -> Result<LaunchResult, LaunchError> {
    let table_used = match &cfg.controller.schedule {
        ScheduleConfig::Setpoint(_) => None,
        ScheduleConfig::Table { file, .. } => {
            Some((file.clone(), crate::tables::load_or_design(cfg, file)?))
        }
    };
    let Prepared { ticker, open_loop } = prepare_sized::<NX, NU>(
        cfg,
        table_used.as_ref().map(|(_, t)| t),
        opts.start_disarmed,
    )?;
    let c = &cfg.controller;
    let (drive, mode) = match cfg.plant.mode {
        PlantMode::Realtime { .. } => (Drive::Realtime, "realtime"),
        PlantMode::Lockstep { .. } => (Drive::Lockstep, "lockstep"),
    };
    let out_dir = opts
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&opts.instance));
    let (run_dir, gain_table) = RunDir::prepare(
        &out_dir,
        cfg,
        table_used.as_ref().map(|(f, t)| (f.as_path(), t)),
    )?;
    let live = Arc::new(runtime::telemetry::Live::default());
    live.recording.store(opts.record, Ordering::Relaxed);
    // `status` before the first tick reports the state the daemon starts in (disarmed for
    // `--wait`), not the default code of the atomics.
    live.phase
        .store(u64::from(ticker.phase().code()), Ordering::Relaxed);
    // `trace.mcap` and the live view, fed by the collector.
    let metadata = [
        ("instance", opts.instance.clone()),
        ("config", cfg.path.display().to_string()),
        ("model", cfg.plant.preset.name().to_string()),
        ("mode", mode.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let (sink, view) = match crate::feed::feed(
        &out_dir,
        cfg.plant.preset.name(),
        NX,
        NU,
        opts.live_rate_hz,
        live.clone(),
        metadata,
    ) {
        Ok(f) => f,
        Err(e) => {
            run_dir.discard();
            return Err(e.into());
        }
    };
    let settings = LoopSettings {
        instance: opts.instance.clone(),
        drive,
        bus_timeout: c.bus_timeout,
        rt: c.rt.clone(),
        spin: c.spin,
        sample_wait: c.sample_wait,
        trace_capacity: 0,
        trace_out: Some(TraceOut {
            dir: out_dir.clone(),
            nx: NX,
            nu: NU,
        }),
        contact: contact_spec(cfg),
        live,
        swaps: c.swaps.clone(),
        stay: opts.stay,
        sink: Some(runtime::telemetry::sink_slot(Box::new(sink))),
    };
    tracing::debug!(
        instance = %settings.instance,
        drive = mode,
        period_s = c.period_ns.get() as f64 * 1e-9,
        bus_timeout_s = settings.bus_timeout.as_secs_f64(),
        spin_s = settings.spin.as_secs_f64(),
        sample_wait_s = %settings.sample_wait.map_or("a quarter of the period".to_string(), |w| w.as_secs_f64().to_string()),
        rt_priority = %settings.rt.priority.map_or("none".to_string(), |p| p.to_string()),
        rt_cpu = %settings.rt.cpu.map_or("any".to_string(), |c| c.to_string()),
        mlockall = settings.rt.mlockall,
        swaps = settings.swaps.len(),
        stay = settings.stay,
        run_dir = %out_dir.display(),
        "the loop's settings"
    );
    let ran = run_sized(cfg, opts, ticker, settings, mode, &out_dir, view);
    let (mut summary, ending, telemetry) = match ran {
        Ok(r) => r,
        Err(e) => {
            run_dir.discard();
            return Err(e);
        }
    };
    summary.gain_table = gain_table;
    summary.open_loop = open_loop;
    summary.run_dir = Some(out_dir.display().to_string());
    if let Some(r) = &telemetry.sink_report {
        if let Some(e) = &r.error {
            summary
                .errors
                .push(format!("{}: {e}", crate::feed::MCAP_FILE));
        }
        summary.mcap = Some(report::summary::McapFile {
            file: crate::feed::MCAP_FILE.to_string(),
            messages: r.messages,
            error: r.error.clone(),
        });
    }
    if let Some(e) = &summary.trace_error {
        summary
            .errors
            .push(format!("the trace stopped at a write error: {e}"));
    }
    // A file that cannot be written is said in the summary, which still reaches stdout.
    write_run_dir(&out_dir, &mut summary, &telemetry);
    Ok(LaunchResult {
        summary,
        out_dir,
        ending,
    })
}

/// Run the loop (in process, or supervised with the plant), and make the summary.
fn run_sized<const NX: usize, const NU: usize>(
    cfg: &PairConfig,
    opts: &LaunchOptions,
    ticker: Ticker<NX, NU>,
    settings: LoopSettings,
    mode: &str,
    out_dir: &Path,
    view: crate::feed::LiveView,
) -> Result<(Summary, Ending, runtime::telemetry::Telemetry), LaunchError> {
    if opts.in_process {
        let mut plant = plant_sim::process::stepper(&cfg.plant).map_err(LaunchError::InProcess)?;
        let report = run_in_process(
            ticker,
            &mut InProcess(plant.as_mut()),
            &settings,
            &AtomicBool::new(false),
        )?;
        let mut summary = Summary::new(
            &report,
            &opts.instance,
            &cfg.path,
            cfg.plant.preset.name(),
            "lockstep",
        );
        summary.transport = "in-process".to_string();
        if cfg.plant.true_state_every_ns.is_some() {
            summary.warnings.push(
                "[plant] true_state_every: an in-process run records no true state between the samples (truth.csv comes over the bus from the plant process; launch without --in-process)".to_string(),
            );
        }
        let ending = match summary.outcome {
            Outcome::ApproachTimedOut => Ending::ApproachTimedOut,
            Outcome::Tripped => Ending::Tripped,
            _ => Ending::Completed,
        };
        return Ok((summary, ending, report.telemetry));
    }
    // The supervision and the control plane run on a thread of their own for the run (lowered
    // in `supervise` once the plant and the loop thread are started: they inherit their
    // creator's scheduling; an unprivileged thread cannot raise itself back, so the caller's
    // thread, which may launch again, is never lowered). The plant's parent-death signal
    // follows this thread, which outlives the plant: `supervise` stops it before it returns.
    // The runtime's blocking threads (janitor, joins) lower themselves as they start.
    let supervised = std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name("supervisor".into())
            .spawn_scoped(scope, move || {
                let runtime = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .on_thread_start(|| {
                        let _ = bus::rtsetup::lower_this_thread("tokio blocking");
                    })
                    .build()
                    .map_err(io("cannot start the supervision runtime"))?;
                runtime.block_on(supervise(cfg, opts, ticker, settings, out_dir, view))
            })
            .map_err(io("cannot spawn the supervision thread"))?
            .join()
            .map_err(|_| LaunchError::SupervisorPanicked)?
    });
    let (report, ending, plant_exit, truth, foxglove) = supervised?;

    let mut summary = Summary::new(
        &report,
        &opts.instance,
        &cfg.path,
        cfg.plant.preset.name(),
        mode,
    );
    summary.foxglove = foxglove;
    if let (Some(every_ns), Some(truth)) = (cfg.plant.true_state_every_ns, truth) {
        match truth {
            Ok(stats) => {
                summary.inter_sample = Some(inter_sample(
                    out_dir,
                    cfg.plant.preset,
                    every_ns,
                    stats,
                    &mut summary,
                ))
            }
            Err(e) => summary
                .errors
                .push(format!("the true state between the samples stopped: {e}")),
        }
    }
    if let Some(status) = plant_exit {
        summary.errors.push(format!(
            "the plant process exited during the run ({status})"
        ));
        if summary.outcome != Outcome::Completed {
            summary.outcome = Outcome::PlantExited;
        }
        return Ok((summary, Ending::PlantExited, report.telemetry));
    }
    let ending = match (ending, &summary.outcome) {
        (Some(sig), _) => Ending::Signal(sig),
        (None, Outcome::ApproachTimedOut) => Ending::ApproachTimedOut,
        (None, Outcome::Tripped) => Ending::Tripped,
        (None, _) => Ending::Completed,
    };
    Ok((summary, ending, report.telemetry))
}

/// The summary of `truth.csv`: what the collector wrote and, with `reference.csv`, the
/// deviation over t against the samples' (read back from the run directory, after the run).
fn inter_sample(
    dir: &Path,
    preset: plant_model::config::Preset,
    every_ns: u64,
    stats: runtime::truth::TruthStats,
    summary: &mut Summary,
) -> report::summary::InterSample {
    let reference_path = dir.join(report::intersample::REFERENCE_FILE);
    let deviation = (|| -> Result<_, String> {
        // Without a reference (a design that makes its own) or a trace (`--no-record`) there
        // is nothing to hold the points against: the file alone.
        let traced = dir.join(runtime::trace::BIN_FILE).exists()
            || dir.join(runtime::trace::CSV_FILE).exists();
        if !reference_path.exists() || !traced {
            return Ok(None);
        }
        let trace = runtime::trace::read_run_trace(dir).map_err(|e| e.to_string())?;
        let truth = runtime::truth::read_run_truth(dir).map_err(|e| e.to_string())?;
        let reference = design::trajectory::Trajectory::read_file(
            &reference_path,
            // The trajectory's own states and inputs: the preset's (without the states
            // options such as backlash or a full DC-motor design add).
            &design::trajectory::Expect {
                bounds: None,
                ..design::trajectory::Expect::for_preset(preset, None)
            },
        )
        .map_err(|e| e.to_string())?;
        let t0_ns = trace.run_rows().next().map_or(0, |r| r.plant_time_ns);
        Ok(truth.and_then(|t| report::intersample::deviation(&t, &reference, &trace, t0_ns)))
    })();
    let deviation = deviation.unwrap_or_else(|e| {
        summary
            .errors
            .push(format!("no deviation between the samples: {e}"));
        None
    });
    report::summary::InterSample {
        every_s: every_ns as f64 * 1e-9,
        file: runtime::truth::TRUTH_FILE.to_string(),
        points: stats.points,
        batches_lost: stats.batches_lost,
        points_dropped: stats.points_dropped,
        deviation,
    }
}

/// What the contact figures need (computed by the collector, row by row): the preload of a
/// soft-contact design, `x2'` as the contacting body's velocity on the linear motor.
pub(crate) fn contact_spec(cfg: &PairConfig) -> report::summary::ContactSpec {
    let preload = cfg
        .design
        .as_ref()
        .and_then(|d| d.soft_contact.as_ref())
        .map(|sc| sc.preload_n);
    let geometry = (cfg.plant.preset == plant_model::config::Preset::LinearMotor).then_some(
        report::summary::ContactGeometry {
            position_state: 1,
            velocity_state: 3,
            barrier_m: plant_model::linear_motor::MotorParams::BENCH.barrier_m,
        },
    );
    report::summary::ContactSpec {
        preload_n: preload,
        geometry,
    }
}

/// The files written at the end, each under a temporary name and renamed: `histograms.json`,
/// then `summary.json` (the trace was streamed, the config and the table copied at the start).
/// A file that cannot be written is added to `summary.errors`: `summary.json` lists the
/// histograms' failure, the summary on stdout its own too.
fn write_run_dir(dir: &Path, summary: &mut Summary, telemetry: &runtime::telemetry::Telemetry) {
    let write = |name: &str, json: Result<String, serde_json::Error>| -> Option<String> {
        let path = dir.join(name);
        json.map_err(std::io::Error::other)
            .and_then(|j| write_atomically(&path, (j + "\n").as_bytes()))
            .err()
            .map(|e| format!("cannot write {}: {e}", path.display()))
    };
    if let Some(e) = write(
        "histograms.json",
        serde_json::to_string(&telemetry.histograms()),
    ) {
        summary.errors.push(e);
    }
    if let Some(e) = write("summary.json", serde_json::to_string_pretty(&*summary)) {
        summary.errors.push(e);
    }
}

// How long a relaunch waits for a previous plant of its instance to stop: as long as a plant
// waits for the ports a previous one holds.
use plant_sim::step_loop::PREVIOUS_PLANT_WAIT;

/// Wait (up to [`PREVIOUS_PLANT_WAIT`], a message once) until no plant of the instance is
/// alive on its bus: one is either stopping (its daemon died) or another pair's plant.
async fn wait_for_previous_plant(
    instance: &str,
    sigint: &mut tokio::signal::unix::Signal,
    sigterm: &mut tokio::signal::unix::Signal,
) -> Result<(), LaunchError> {
    let plant = format!("plant-{instance}");
    let since = Instant::now();
    let mut told = false;
    loop {
        let alive = {
            let instance = instance.to_string();
            tokio::task::spawn_blocking(move || bus::alive_nodes(&instance))
                .await
                .unwrap_or_default()
        };
        if !alive.contains(&plant) {
            return Ok(());
        }
        if since.elapsed() >= PREVIOUS_PLANT_WAIT {
            let instance = instance.to_string();
            let holders = {
                let instance = instance.clone();
                tokio::task::spawn_blocking(move || {
                    bus::holders(&bus::domain::other_processes(&instance))
                })
                .await
                .unwrap_or_default()
            };
            return Err(LaunchError::InstanceInUse {
                instance,
                holders,
                waited_s: PREVIOUS_PLANT_WAIT.as_secs(),
            });
        }
        if !told {
            tracing::warn!(
                instance,
                "a previous plant of this instance is still running (stopping after its daemon's crash?): waiting up to {} s for it",
                PREVIOUS_PLANT_WAIT.as_secs()
            );
            told = true;
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(50)) => {}
            _ = sigint.recv() => return Err(previous_plant_signalled(nix::libc::SIGINT)),
            _ = sigterm.recv() => return Err(previous_plant_signalled(nix::libc::SIGTERM)),
        }
    }
}

fn previous_plant_signalled(signal: i32) -> LaunchError {
    LaunchError::Signalled {
        signal,
        waiting: "a previous plant of the instance to stop".into(),
    }
}

/// How long the plant gets to exit after SIGTERM before it is killed.
const PLANT_STOP_GRACE: Duration = Duration::from_secs(5);

/// What a supervised run gives: the loop's report, the signal that stopped it, the plant's exit
/// status if it exited during the run, what the true-state collector wrote, and the Foxglove
/// live view's address.
type Supervised<const NX: usize, const NU: usize> = (
    runtime::rt::LoopReport<NX, NU>,
    Option<i32>,
    Option<String>,
    Option<Result<runtime::truth::TruthStats, runtime::truth::TruthError>>,
    Option<String>,
);

async fn supervise<const NX: usize, const NU: usize>(
    cfg: &PairConfig,
    opts: &LaunchOptions,
    ticker: Ticker<NX, NU>,
    settings: LoopSettings,
    out_dir: &Path,
    view: crate::feed::LiveView,
) -> Result<Supervised<NX, NU>, LaunchError> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut sigint = signal(SignalKind::interrupt()).map_err(io("cannot watch SIGINT"))?;
    let mut sigterm = signal(SignalKind::terminate()).map_err(io("cannot watch SIGTERM"))?;
    // Dropped last, also when this function fails or panics: once the loop's node and the
    // plant are gone, the last process of the instance removes its files in /dev/shm and
    // /tmp/iceoryx2.
    let _domain = bus::DomainGuard::new(&opts.instance)?;

    // The control plane's socket first: a second daemon of the instance, or a socket
    // directory that is not safely ours, is refused before anything runs.
    let (listener, socket) = crate::plane::bind(&opts.instance)?;
    // The live view for Foxglove, on this runtime (below both loops once lowered): bound
    // before the plant starts, so a busy port stops nothing but this launch.
    let foxglove = match opts.foxglove {
        Some(addr) => {
            let (server, bound) = view.serve(addr, &opts.instance).await?;
            tracing::info!(
                "Foxglove live view at ws://{bound} (in Foxglove: Open connection, Foxglove WebSocket)"
            );
            Some((server, format!("ws://{bound}")))
        }
        None => None,
    };
    let mut child = match &opts.plant_bin {
        None => None,
        Some(bin) => {
            // A plant of this instance still stopping (its daemon crashed: it got its
            // parent-death signal) must be gone before ours and this process touch the bus:
            // two generations of a pair on one domain race on its services.
            wait_for_previous_plant(&opts.instance, &mut sigint, &mut sigterm).await?;
            // No plant of the instance is left: refuse another user's files, and remove what
            // a process of the instance that is gone left (a service half made by a daemon
            // killed while making it) when no process of the instance is alive.
            let instance = opts.instance.clone();
            tokio::task::spawn_blocking(move || bus::domain::recover(&instance))
                .await
                .map_err(|_| LaunchError::LoopPanicked)??;
            if !bin.exists() {
                return Err(LaunchError::PlantBinaryMissing(bin.clone()));
            }
            let mut command = tokio::process::Command::new(bin);
            command
                .arg("run")
                .arg("--config")
                .arg(&cfg.path)
                .arg("--instance")
                .arg(&opts.instance);
            if opts.require_rt {
                command.arg("--require-rt");
            }
            tracing::debug!(command = ?command.as_std(), "starting the plant");
            let child = command
                // The plant stops when this process dies (PR_SET_PDEATHSIG follows the
                // spawning thread: this one, which lives as long as the daemon).
                .arg("--parent-pid")
                .arg(std::process::id().to_string())
                .stdin(std::process::Stdio::null())
                .stdout(std::process::Stdio::null())
                .kill_on_drop(true)
                .spawn()
                .map_err(|error| LaunchError::PlantSpawn {
                    bin: bin.clone(),
                    error,
                })?;
            tracing::info!(pid = child.id(), bin = %bin.display(), "plant started");
            Some(child)
        }
    };

    // The true state between the samples, subscribed before the loop's first tick (the plant
    // integrates nothing before its first command).
    let truth = match cfg.plant.true_state_every_ns {
        Some(_) => Some(runtime::truth::TruthCollector::start(
            &opts.instance,
            out_dir,
            cfg.plant.n_plant_states(),
        )?),
        None => None,
    };

    // The rings to the loop (the socket was bound before the plant started).
    // `status` before the first tick: the state the loop starts in.
    settings.live.phase.store(
        u64::from(ticker.phase().code()),
        std::sync::atomic::Ordering::Relaxed,
    );
    let (loop_link, plane_link) = runtime::swap::link();
    let stop = Arc::new(AtomicBool::new(false));
    let ctx = Arc::new(crate::plane::PlaneContext {
        stop: stop.clone(),
        instance: opts.instance.clone(),
        model: cfg.plant.preset.name().to_string(),
        mode: match settings.drive {
            Drive::Realtime => "realtime".into(),
            Drive::Lockstep => "lockstep".into(),
        },
        live: settings.live.clone(),
        periods_ns: ticker.periods_ns().collect(),
        input_delay_ns: ticker.schedule().input_delay_ns(),
        k_final: ticker.k_final(),
        started: std::time::Instant::now(),
        load: Default::default(),
        view: view.clone(),
        foxglove: foxglove.as_ref().map(|(_, url)| url.clone()),
    });
    tracing::info!(socket = %socket.display(), "control plane listening");
    let plane = tokio::spawn(crate::plane::serve(listener, ctx, plane_link));
    let janitor = tokio::spawn(janitor(opts.instance.clone()));

    if child.is_none() {
        tracing::info!(
            instance = %opts.instance,
            "waiting for the plant of the instance on the bus (up to {:?}; start it with `plant-sim run --instance {}`)",
            settings.bus_timeout,
            opts.instance
        );
    }
    let bus_timeout = settings.bus_timeout;
    let (done_tx, mut done_rx) = tokio::sync::oneshot::channel::<()>();
    let loop_stop = Arc::clone(&stop);
    let handle = std::thread::Builder::new()
        .name("rt-loop".into())
        .spawn(move || {
            let r = run_loop(ticker, &settings, Some(loop_link), &loop_stop, || {});
            let _ = done_tx.send(());
            r
        })
        .map_err(io("cannot spawn the real-time thread"))?;
    // This thread serves the control plane and supervises: below both loops from here on
    // (SCHED_OTHER, nice `bus::rtsetup::NON_RT_NICE`), so a flood of requests cannot take the
    // CPU from the loop or the plant. Not before: the plant process and the loop thread were
    // made from this thread and inherited its scheduling (a loop without real-time permission
    // stays at nice 0). A failure is logged once; the daemon runs on.
    let _ = bus::rtsetup::lower_this_thread("control plane");

    enum Ended {
        Loop,
        Signal(i32),
        PlantExited(String),
    }
    let ended = {
        let plant_exit = async {
            match child.as_mut() {
                Some(c) => match c.wait().await {
                    Ok(status) => status.to_string(),
                    Err(e) => format!("cannot wait for it: {e}"),
                },
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            _ = &mut done_rx => Ended::Loop,
            _ = sigint.recv() => Ended::Signal(nix::libc::SIGINT),
            _ = sigterm.recv() => Ended::Signal(nix::libc::SIGTERM),
            status = plant_exit => Ended::PlantExited(status),
        }
    };
    stop.store(true, Ordering::Relaxed);
    let joined = tokio::task::spawn_blocking(move || handle.join())
        .await
        .map_err(|_| LaunchError::LoopPanicked)?;
    plane.abort();
    janitor.abort();
    let foxglove = match foxglove {
        Some((server, url)) => {
            server.stop().wait().await;
            Some(url)
        }
        None => None,
    };
    let _ = std::fs::remove_file(&socket);
    if let Some(c) = child.as_mut() {
        stop_child(c).await;
    }
    // The plant has stopped: the collector's last drain has all it published.
    let truth = truth.map(runtime::truth::TruthCollector::finish);
    // The loop's node is gone with its thread; the plant's with its process (`launch`): the
    // guard removes the instance's iceoryx2 domain when this process is the last one out.
    let report = match (joined.map_err(|_| LaunchError::LoopPanicked)?, &ended) {
        // A signal before the bus came up (the plant never answered): said as such, and the
        // exit status is the signal's.
        (
            Err(LoopError::Setup(runtime::rt::SetupError::StoppedBeforeStart)),
            Ended::Signal(sig),
        ) => {
            return Err(LaunchError::Signalled {
                signal: *sig,
                waiting: format!(
                    "the plant of instance {:?} on the bus (none answered; the wait is up to {bus_timeout:?})",
                    opts.instance
                ),
            });
        }
        (
            Err(LoopError::Setup(runtime::rt::SetupError::StoppedBeforeStart)),
            Ended::PlantExited(status),
        ) => {
            return Err(LaunchError::PlantExitedBeforeStart {
                instance: opts.instance.clone(),
                status: status.clone(),
            });
        }
        (r, _) => r?,
    };
    // The run is summarised whatever ended it: a plant that exited is in the summary.
    match ended {
        Ended::PlantExited(status) => Ok((report, None, Some(status), truth, foxglove)),
        Ended::Signal(sig) => {
            tracing::info!(signal = sig, "stopped on signal");
            Ok((report, Some(sig), None, truth, foxglove))
        }
        Ended::Loop => Ok((report, None, None, truth, foxglove)),
    }
}

/// Remove a crashed plant's resources (iceoryx2's dead-node state) every 100 ms, off the
/// loop's thread, so a restarted plant can join.
async fn janitor(instance: String) {
    loop {
        let i = instance.clone();
        let _ = tokio::task::spawn_blocking(move || bus::clean_dead_nodes(&i)).await;
        tokio::time::sleep(bus::JANITOR_PERIOD).await;
    }
}

/// SIGTERM, a grace period, then SIGKILL.
async fn stop_child(child: &mut tokio::process::Child) {
    if let Ok(Some(status)) = child.try_wait() {
        tracing::warn!(%status, "plant had already exited");
        return;
    }
    if let Some(pid) = child.id() {
        let pid = nix::unistd::Pid::from_raw(pid as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    }
    match tokio::time::timeout(PLANT_STOP_GRACE, child.wait()).await {
        Ok(Ok(status)) if status.success() => tracing::info!("plant stopped"),
        Ok(Ok(status)) => tracing::warn!(%status, "plant stopped with a failure status"),
        Ok(Err(e)) => tracing::warn!(error = %e, "cannot wait for the plant"),
        Err(_) => {
            tracing::warn!("plant did not stop within {PLANT_STOP_GRACE:?} of SIGTERM: killing it");
            let _ = child.kill().await;
        }
    }
}

/// The plant process's stepper as the runtime's in-process plant.
pub(crate) struct InProcess<'a>(pub(crate) &'a mut dyn plant_sim::process::Stepper);

impl runtime::rt::InProcessPlant for InProcess<'_> {
    fn step(&mut self, req: &msgs::StepRequest) -> msgs::PlantSample {
        self.0.step(req)
    }
}
