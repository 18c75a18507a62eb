//! `controller jitter-test`: how good is the loop on this computer? Runs the real-time pair at a
//! given period (the plant's internal step set to the same period) and writes `report.json`
//! with the loop's figures; where `cyclictest` (Debian `rt-tests`) is installed, it runs it with
//! the same period and priority for the same duration before and after the loop's run (not
//! alongside it: two cores), so the loop is judged against the machine's own floor.
//! The loop runs twice between the two cyclictest runs: sleeping to each deadline (the report's
//! figures), then with a spin (`[controller.rt] spin`: sleep to the deadline minus the spin, then
//! spin on the clock; `spin_run`), so both are judged against the same floor.
//! `histograms.png` plots the six distributions, cyclictest's two runs and the spinning loop's
//! wake-up over the loop's wake-up.
//!
//! A config whose schedule is a motion (a gain table) shorter than the test is repeated for the
//! test's duration, each run through the daemon's control plane as the soak does: the daemon
//! stays after the motion (`--stay`), and at the end of each motion this test asks `arm` (the
//! approach back to the motion's start, `[controller.approach]`) and, once armed, `start`; at the
//! test's duration it lets the running motion end and asks `stop`. Nothing is added to the loop:
//! the requests take the rings the control plane always uses. `report.json` counts the motions
//! (`motions_started`, `motions_completed`). A set-point config, or a motion as long as the test,
//! runs once for the test's duration as before.

use crate::config::load_pair;
use crate::launch::{LaunchError, LaunchOptions, launch};
use report::run::MAX_RUN_FILE_BYTES;
use report::summary::{LatencyUs, Summary};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum JitterError {
    #[error("{path}: {what}")]
    Config { path: PathBuf, what: String },
    #[error(transparent)]
    Load(#[from] plant_model::config::ConfigError),
    #[error(transparent)]
    Launch(#[from] LaunchError),
    #[error(transparent)]
    Plot(#[from] report::plot::PlotError),
    #[error("{what}: {error}")]
    Io { what: String, error: std::io::Error },
    #[error("the control plane of instance {instance:?} did not come up within {waited:?}")]
    PlaneNotUp { instance: String, waited: Duration },
    #[error("the daemon's thread panicked")]
    Panicked,
}

pub struct JitterOptions {
    pub config: PathBuf,
    pub period: Duration,
    pub duration: Duration,
    pub out: PathBuf,
    /// SCHED_FIFO priority of the loop, the plant and cyclictest (default 80).
    pub priority: u8,
    /// CPU of the loop and of cyclictest (the plant gets the other, where there is one).
    pub cpu: Option<usize>,
    pub plant_bin: PathBuf,
    pub instance: String,
    /// The spin of the second run (`None`: the config's `[controller.rt] spin`, else
    /// [`DEFAULT_SPIN`]; zero: no second run).
    pub spin: Option<Duration>,
}

/// The spin of the second run when neither `--spin` nor the config give one.
pub const DEFAULT_SPIN: Duration = Duration::from_micros(30);

/// The loop's CPU (and cyclictest's, and the raw latency sender's): the one asked for, or on a
/// machine with more than one the last one (the plant, and the raw latency receiver, get
/// another), so the two sides never share a CPU.
pub fn loop_cpu(opts: &JitterOptions) -> Option<usize> {
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    opts.cpu.or((n > 1).then(|| n - 1))
}

/// The plant's CPU for a loop on `cpu`.
fn plant_cpu(cpu: usize) -> Option<usize> {
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    (n > 1).then(|| (cpu + 1) % n)
}

/// Percentiles in microseconds.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Figure {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl From<&LatencyUs> for Figure {
    fn from(l: &LatencyUs) -> Self {
        Self {
            p50: l.p50,
            p90: l.p90,
            p99: l.p99,
            p999: l.p999,
            max: l.max,
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Cyclictest {
    /// The two runs merged.
    #[serde(flatten)]
    pub merged: Figure,
    /// Each run's p99 (before, after), so the spread is visible.
    pub runs_p99: Vec<f64>,
    pub samples: u64,
}

/// The loop's second run, with a spin before each deadline.
#[derive(Debug, Clone, Serialize)]
pub struct SpinRun {
    /// The spin, us.
    pub spin_us: f64,
    pub wakeup_latency: Option<Figure>,
    pub period_error: Option<Figure>,
    pub compute_time: Option<Figure>,
    pub command_latency: Option<Figure>,
    pub ticks: u64,
    pub deadline_misses: u64,
    pub skipped_ticks: u64,
    /// This run's wake-up p99 over cyclictest's (the same cyclictest runs as
    /// `wakeup_p99_ratio`).
    pub wakeup_p99_ratio: Option<f64>,
    /// Its run directory, relative to the report's directory.
    pub run: String,
    /// Motions begun and run to their end in this run (see [`Report::motions_completed`]).
    pub motions_started: u64,
    pub motions_completed: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The directory of the test (`--out`): `report.json`, the runs, the histograms.
    pub run_dir: String,
    pub period_s: f64,
    pub duration_s: f64,
    pub priority: u8,
    pub wakeup_latency: Option<Figure>,
    pub period_error: Option<Figure>,
    pub compute_time: Option<Figure>,
    pub sample_age: Option<Figure>,
    pub command_latency: Option<Figure>,
    pub round_trip: Option<Figure>,
    /// `round_trip` (sampling -> applied) p50 over the period.
    pub round_trip_p50_over_period: Option<f64>,
    /// `round_trip` p99 over the period.
    pub round_trip_p99_over_period: Option<f64>,
    /// The input delay the config's table was designed for (`[design] input_delay`), us.
    pub input_delay_us: f64,
    /// The summary's warnings (e.g. `round_trip` p99 beyond `input_delay_us` by more than 2 %
    /// of the period).
    pub warnings: Vec<String>,
    pub ticks: u64,
    pub deadline_misses: u64,
    pub skipped_ticks: u64,
    /// `null` where cyclictest is not installed (see `cyclictest_note`).
    pub cyclictest: Option<Cyclictest>,
    pub cyclictest_note: String,
    /// The loop's wake-up p99 over cyclictest's (the run without spin).
    pub wakeup_p99_ratio: Option<f64>,
    /// The loop's second run, with a spin (`null` with a spin of zero, see `spin_note`); the
    /// figures above are the first run's, without spin.
    pub spin_run: Option<SpinRun>,
    pub spin_note: String,
    /// The floor of `command_latency`: a raw iceoryx2 publish + event + wake-up between two
    /// threads set up as the pair's sides, measured after the loop's run for the same duration
    /// (`null` if the measurement failed, see `raw_event_note`).
    pub raw_event_one_way: Option<Figure>,
    pub raw_event_note: String,
    /// `command_latency` over `raw_event_one_way`, at p50 and at p99.
    pub command_latency_over_raw_p50: Option<f64>,
    pub command_latency_over_raw_p99: Option<f64>,
    /// `sample_age` (the sampling instant to the tick that reads it) over
    /// `raw_event_one_way`, at p50.
    pub sample_age_over_raw_p50: Option<f64>,
    /// `round_trip` (sampling -> applied) over `raw_event_one_way`, at p50.
    pub round_trip_over_raw_p50: Option<f64>,
    pub rt_setup: Vec<bus::rtsetup::RtItem>,
    /// The histograms plotted, relative to the report's directory.
    pub plot: String,
    /// The length of one motion, s (`controller.duration`), when the motion is repeated for
    /// the test's duration (`null`: the config ran once, for the test's duration).
    pub motion_s: Option<f64>,
    /// Motions begun in the first run (the loop without spin): the launch's own, and each
    /// `start` after a re-arm.
    pub motions_started: u64,
    /// Motions of the first run that ran to their end (`done`).
    pub motions_completed: u64,
    /// How the motions were run.
    pub motions_note: String,
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> JitterError {
    let what = what.into();
    move |error| JitterError::Io { what, error }
}

/// The config as a TOML document.
fn read_doc(opts: &JitterOptions) -> Result<toml::Table, JitterError> {
    let text = settings::read_file(&opts.config)?;
    toml::from_str(&text).map_err(|e| JitterError::Config {
        path: opts.config.clone(),
        what: settings::toml_message(&text, &e),
    })
}

/// The config's `[controller.rt] spin`, if it has one.
fn configured_spin(opts: &JitterOptions) -> Result<Option<Duration>, JitterError> {
    let bad = |what: String| JitterError::Config {
        path: opts.config.clone(),
        what,
    };
    let doc = read_doc(opts)?;
    let spin = doc
        .get("controller")
        .and_then(|c| c.get("rt"))
        .and_then(|r| r.get("spin"));
    match spin {
        None => Ok(None),
        Some(v) => v
            .as_str()
            .and_then(|s| humantime::parse_duration(s.trim()).ok())
            .map(Some)
            .ok_or_else(|| {
                bad(format!(
                    "field `controller.rt.spin`: {v} is not a duration with a unit"
                ))
            }),
    }
}

/// The length of the config's motion when the test repeats it: a table schedule (a motion with
/// an end) whose `controller.duration` is shorter than the test's.
fn motion_to_repeat(opts: &JitterOptions) -> Result<Option<Duration>, JitterError> {
    let doc = read_doc(opts)?;
    let controller = doc.get("controller");
    let kind = controller
        .and_then(|c| c.get("schedule"))
        .and_then(|s| s.get("kind"))
        .and_then(toml::Value::as_str);
    if kind != Some("table") {
        return Ok(None);
    }
    let Some(v) = controller.and_then(|c| c.get("duration")) else {
        return Ok(None);
    };
    let motion = v
        .as_str()
        .and_then(|s| humantime::parse_duration(s.trim()).ok())
        .ok_or_else(|| JitterError::Config {
            path: opts.config.clone(),
            what: format!("field `controller.duration`: {v} is not a duration with a unit"),
        })?;
    Ok((motion < opts.duration).then_some(motion))
}

/// The relative paths of the config (the table, the trajectory file) made relative to the
/// config's directory, so that the test's copy in another directory finds the same files.
fn anchor_paths(doc: &mut toml::Table, base: &Path) {
    let anchor = |v: Option<&mut toml::Value>| {
        if let Some(toml::Value::String(s)) = v
            && Path::new(s.as_str()).is_relative()
        {
            *s = base.join(s.as_str()).display().to_string();
        }
    };
    fn table<'a>(doc: &'a mut toml::Table, key: &str) -> Option<&'a mut toml::Table> {
        doc.get_mut(key).and_then(toml::Value::as_table_mut)
    }
    if let Some(design) = table(doc, "design") {
        anchor(design.get_mut("table"));
        if let Some(trajectory) = design
            .get_mut("trajectory")
            .and_then(toml::Value::as_table_mut)
        {
            anchor(trajectory.get_mut("path"));
        }
    }
    if let Some(schedule) = table(doc, "controller")
        .and_then(|c| c.get_mut("schedule"))
        .and_then(toml::Value::as_table_mut)
    {
        anchor(schedule.get_mut("file"));
    }
}

/// The config with the period, the duration (unless the motion is repeated: `repeat`), the
/// plant's step and the real-time set-up replaced (the loop's spin set to `spin`, none if zero),
/// its relative paths anchored to its directory.
fn jitter_config(
    opts: &JitterOptions,
    spin: Duration,
    repeat: bool,
) -> Result<String, JitterError> {
    let bad = |what: String| JitterError::Config {
        path: opts.config.clone(),
        what,
    };
    let mut doc = read_doc(opts)?;
    let dir = opts
        .config
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    anchor_paths(
        &mut doc,
        &std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf()),
    );
    let us = |d: Duration| toml::Value::String(format!("{}us", d.as_micros()));
    let plant = doc
        .get_mut("plant")
        .and_then(|v| v.as_table_mut())
        .ok_or_else(|| bad("no [plant]".into()))?;
    plant.insert("mode".into(), toml::Value::String("realtime".into()));
    plant.remove("substeps");
    plant.insert("step".into(), us(opts.period));
    let mut rt = toml::Table::new();
    rt.insert(
        "priority".into(),
        toml::Value::Integer(i64::from(opts.priority)),
    );
    rt.insert("mlockall".into(), toml::Value::Boolean(true));
    if let Some(cpu) = loop_cpu(opts).and_then(plant_cpu) {
        // The plant on another CPU than the loop, where there is one.
        rt.insert("cpu".into(), toml::Value::Integer(cpu as i64));
    }
    plant.insert("rt".into(), toml::Value::Table(rt));
    let mut watchdog = toml::Table::new();
    watchdog.insert("periods".into(), toml::Value::Integer(100_000));
    plant.insert("watchdog".into(), toml::Value::Table(watchdog));
    let controller = doc
        .get_mut("controller")
        .and_then(|v| v.as_table_mut())
        .ok_or_else(|| bad("no [controller]".into()))?;
    controller.insert("period".into(), us(opts.period));
    if !repeat {
        controller.insert("duration".into(), us(opts.duration));
    }
    let mut crt = toml::Table::new();
    crt.insert(
        "priority".into(),
        toml::Value::Integer(i64::from(opts.priority)),
    );
    crt.insert("mlockall".into(), toml::Value::Boolean(true));
    if let Some(cpu) = loop_cpu(opts) {
        crt.insert("cpu".into(), toml::Value::Integer(cpu as i64));
    }
    if !spin.is_zero() {
        crt.insert(
            "spin".into(),
            toml::Value::String(format!("{}ns", spin.as_nanos())),
        );
    }
    controller.insert("rt".into(), toml::Value::Table(crt));
    // A latency test measures stalls, it does not stop on them: the freshness trip and the
    // plant's command watchdog are set far beyond the period (a VM's vCPU can stall for tens
    // of milliseconds; the default 3 ticks at 1 kHz would end the test at the first one).
    let mut faults = toml::Table::new();
    faults.insert("stale_ticks".into(), toml::Value::Integer(100_000));
    faults.insert("max_sample_age".into(), toml::Value::String("10s".into()));
    controller.insert("faults".into(), toml::Value::Table(faults));
    toml::to_string(&doc).map_err(|e| bad(e.to_string()))
}

/// Run cyclictest once; `None` where it is not installed or fails.
fn cyclictest(opts: &JitterOptions, hist: &Path) -> Result<Option<Vec<(u64, u64)>>, String> {
    let mut cmd = Command::new("cyclictest");
    cmd.args(["-m", "-q", "-t", "1", "-h", "100000"])
        .arg(format!("-p{}", opts.priority))
        .arg(format!("-i{}", opts.period.as_micros()))
        .arg(format!("-D{}", opts.duration.as_secs().max(1)))
        .arg(format!("--histfile={}", hist.display()));
    if let Some(cpu) = loop_cpu(opts) {
        cmd.arg(format!("-a{cpu}"));
    }
    let out = match cmd.output() {
        Ok(o) => o,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("cannot run cyclictest: {e}")),
    };
    if !out.status.success() {
        return Err(format!(
            "cyclictest failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let text = settings::read_text_bounded(hist, "a cyclictest histogram", MAX_RUN_FILE_BYTES)
        .map_err(|e| e.to_string())?;
    let mut buckets = Vec::new();
    let mut max = 0u64;
    let mut overflows = 0u64;
    for line in text.lines() {
        if let Some(v) = line.strip_prefix("# Max Latencies:") {
            max = v
                .split_whitespace()
                .next()
                .and_then(|s| s.parse().ok())
                .unwrap_or(0);
        } else if let Some(v) = line.strip_prefix("# Histogram Overflows:") {
            overflows = v
                .split_whitespace()
                .next()
                .and_then(|s| s.parse().ok())
                .unwrap_or(0);
        } else if !line.starts_with('#') {
            let mut it = line.split_whitespace().map(|s| s.parse::<u64>());
            if let (Some(Ok(us)), Some(Ok(n))) = (it.next(), it.next())
                && n > 0
            {
                buckets.push((us, n));
            }
        }
    }
    if overflows > 0 {
        buckets.push((max, overflows));
    }
    Ok(Some(buckets))
}

/// Percentiles of `(value_us, count)` buckets.
fn figure(buckets: &[(u64, u64)]) -> Option<(Figure, u64)> {
    let mut b = buckets.to_vec();
    b.sort_unstable();
    let total: u64 = b.iter().map(|(_, n)| n).sum();
    if total == 0 {
        return None;
    }
    let q = |p: f64| {
        let target = (p * total as f64).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (v, n) in &b {
            acc += n;
            if acc >= target {
                return *v as f64;
            }
        }
        b.last().map_or(0.0, |(v, _)| *v as f64)
    };
    Some((
        Figure {
            p50: q(0.5),
            p90: q(0.9),
            p99: q(0.99),
            p999: q(0.999),
            max: q(1.0),
        },
        total,
    ))
}

pub fn run(opts: &JitterOptions) -> Result<(Report, Summary), JitterError> {
    std::fs::create_dir_all(&opts.out)
        .map_err(io(format!("cannot create {}", opts.out.display())))?;
    let spin = match opts.spin {
        Some(s) => s,
        None => configured_spin(opts)?.unwrap_or(DEFAULT_SPIN),
    };
    let motion = motion_to_repeat(opts)?;
    let cfg_path = opts.out.join("jitter-config.toml");
    std::fs::write(
        &cfg_path,
        jitter_config(opts, Duration::ZERO, motion.is_some())?,
    )
    .map_err(io(format!("cannot write {}", cfg_path.display())))?;
    let cfg = load_pair(&cfg_path)?;
    // Validated before anything runs: a spin of a period or more is refused naming the field.
    let spin_cfg = if spin.is_zero() {
        None
    } else {
        let path = opts.out.join("jitter-config-spin.toml");
        std::fs::write(&path, jitter_config(opts, spin, motion.is_some())?)
            .map_err(io(format!("cannot write {}", path.display())))?;
        Some(load_pair(&path)?)
    };
    let launch_opts = |dir: &str| LaunchOptions {
        instance: opts.instance.clone(),
        out: Some(opts.out.join(dir)),
        plant_bin: Some(opts.plant_bin.clone()),
        in_process: false,
        start_disarmed: false,
        stay: false,
        record: true,
        foxglove: None,
        live_rate_hz: crate::feed::DEFAULT_RATE_HZ,
        require_rt: false,
    };

    // On a terminal, the test's progress: each stage is about the duration (cyclictest before
    // and after where it is installed, the run, the spin run, the raw bus latency).
    let has_cyclictest = std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|d| d.join("cyclictest").is_file()));
    let stages = 2 + u32::from(spin_cfg.is_some()) + if has_cyclictest { 2 } else { 0 };
    let progress = crate::progress::Progress::timed("jitter-test", opts.duration * stages);
    let mut note = String::new();
    progress.message("cyclictest (the machine's floor)");
    let before = cyclictest(opts, &opts.out.join("cyclictest-before.hist")).unwrap_or_else(|e| {
        note = e;
        None
    });
    progress.message("the pair's run");
    let (s, motions) = run_loop(&cfg, opts, launch_opts("run"), motion)?;
    let spun = match &spin_cfg {
        Some(c) => {
            progress.message("the pair's run with the spin");
            Some(run_loop(c, opts, launch_opts(SPIN_RUN), motion)?)
        }
        None => None,
    };
    let after = if before.is_some() {
        progress.message("cyclictest again");
        cyclictest(opts, &opts.out.join("cyclictest-after.hist")).unwrap_or_else(|e| {
            note = e;
            None
        })
    } else {
        None
    };
    let cpu = loop_cpu(opts);
    let rt = |cpu: Option<usize>| bus::rtsetup::RtRequest {
        mlockall: true,
        priority: Some(opts.priority),
        cpu,
        require: false,
    };
    progress.message("the raw bus latency");
    let (raw, raw_note) = match crate::rawlat::measure(
        &opts.instance,
        opts.period,
        opts.duration,
        &rt(cpu),
        &rt(cpu.and_then(plant_cpu)),
    ) {
        Ok(r) => {
            let fig = LatencyUs::from_histogram(&r.one_way_ns).map(|l| Figure::from(&l));
            let note = format!(
                "two threads of the jitter test, raw iceoryx2 services with default settings, {} commands, {} lost{}",
                r.sent,
                r.lost,
                bus::rtsetup::refused(&r.rt_setup)
                    .map(|not| format!("; real-time set-up not applied: {not}"))
                    .unwrap_or_default()
            );
            (fig, note)
        }
        Err(e) => (None, e.to_string()),
    };
    let cyclic = match (&before, &after) {
        (Some(a), Some(b)) => {
            let merged: Vec<_> = a.iter().chain(b.iter()).copied().collect();
            match (figure(&merged), figure(a), figure(b)) {
                (Some((m, n)), Some((fa, _)), Some((fb, _))) => Some(Cyclictest {
                    merged: m,
                    runs_p99: vec![fa.p99, fb.p99],
                    samples: n,
                }),
                _ => None,
            }
        }
        _ => None,
    };
    if cyclic.is_none() && note.is_empty() {
        note = "cyclictest is not installed (Debian package rt-tests): no floor to compare with"
            .into();
    } else if cyclic.is_some() {
        note = format!(
            "cyclictest -m -p{} -i{} -D{}s, before and after the loop's run",
            opts.priority,
            opts.period.as_micros(),
            opts.duration.as_secs().max(1)
        );
    }
    let f = |l: &Option<LatencyUs>| l.as_ref().map(Figure::from);
    let wake = f(&s.wake_latency_us);
    let over_cyclictest = |wake: &Option<Figure>| match (wake, &cyclic) {
        (Some(w), Some(c)) if c.merged.p99 > 0.0 => Some(w.p99 / c.merged.p99),
        _ => None,
    };
    let ratio = over_cyclictest(&wake);
    let spin_run = spun.map(|(t, m)| {
        let wake = f(&t.wake_latency_us);
        SpinRun {
            spin_us: spin.as_secs_f64() * 1e6,
            wakeup_p99_ratio: over_cyclictest(&wake),
            wakeup_latency: wake,
            period_error: f(&t.period_error_us),
            compute_time: f(&t.compute_time_us),
            command_latency: f(&t.command_latency_us),
            ticks: t.ticks,
            deadline_misses: t.missed_deadlines,
            skipped_ticks: t.skipped_ticks,
            run: SPIN_RUN.into(),
            motions_started: m.started,
            motions_completed: m.completed,
        }
    });
    let spin_note = if spin_run.is_some() {
        format!(
            "a second run of the loop after the first, the same config with [controller.rt] spin = \"{}\": clock_nanosleep to the deadline minus the spin, then spinning on CLOCK_MONOTONIC",
            humantime::format_duration(spin)
        )
    } else {
        "spin 0: no second run".into()
    };
    let report = Report {
        run_dir: opts.out.display().to_string(),
        period_s: opts.period.as_secs_f64(),
        duration_s: opts.duration.as_secs_f64(),
        priority: opts.priority,
        wakeup_latency: wake,
        period_error: f(&s.period_error_us),
        compute_time: f(&s.compute_time_us),
        sample_age: f(&s.sample_age_us),
        command_latency: f(&s.command_latency_us),
        round_trip: f(&s.latency_sample_to_applied_us),
        round_trip_p50_over_period: s.latency_sample_to_applied_p50_over_period,
        round_trip_p99_over_period: s.latency_sample_to_applied_p99_over_period,
        input_delay_us: s.input_delay_us,
        warnings: s.warnings.clone(),
        ticks: s.ticks,
        deadline_misses: s.missed_deadlines,
        skipped_ticks: s.skipped_ticks,
        cyclictest: cyclic,
        cyclictest_note: note,
        wakeup_p99_ratio: ratio,
        spin_run,
        spin_note,
        command_latency_over_raw_p50: ratio_of(&s.command_latency_us, &raw, |f| f.p50),
        command_latency_over_raw_p99: ratio_of(&s.command_latency_us, &raw, |f| f.p99),
        sample_age_over_raw_p50: ratio_of(&s.sample_age_us, &raw, |f| f.p50),
        round_trip_over_raw_p50: ratio_of(&s.latency_sample_to_applied_us, &raw, |f| f.p50),
        raw_event_one_way: raw,
        raw_event_note: raw_note,
        rt_setup: s.rt_setup.clone(),
        plot: "histograms.png".into(),
        motion_s: motion.map(|m| m.as_secs_f64()),
        motions_started: motions.started,
        motions_completed: motions.completed,
        motions_note: match motion {
            Some(m) => format!(
                "the {:?} motion repeated for the test's duration through the control plane: at its end `arm` (the approach back to its start), once armed `start`; the motion running at the end ran to its end before `stop`",
                m
            ),
            None => "the config ran once, for the test's duration (controller.duration set to it)"
                .into(),
        },
    };
    plot_histograms(opts, &report, before.as_deref(), after.as_deref())?;
    let json = serde_json::to_string_pretty(&report).map_err(|e| JitterError::Io {
        what: "serialise the report".into(),
        error: std::io::Error::other(e),
    })?;
    std::fs::write(opts.out.join("report.json"), json + "\n")
        .map_err(io("cannot write report.json"))?;
    Ok((report, s))
}

/// The spinning run's directory, in the report's.
const SPIN_RUN: &str = "run-spin";

/// Motions begun and run to their end in one run of the loop.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Motions {
    started: u64,
    completed: u64,
}

/// The control plane's status poll while a motion is repeated.
const POLL: Duration = Duration::from_millis(50);
/// How long a control-plane request may take.
const REPLY_TIMEOUT: Duration = Duration::from_secs(5);
/// How long the control plane may take to come up (the daemon designs a missing table first).
const PLANE_UP: Duration = Duration::from_secs(120);

/// One run of the loop: the config once (`motion` `None`), or the daemon staying after its
/// motion while [`repeat_motions`] runs it again and again for the test's duration.
fn run_loop(
    cfg: &crate::config::PairConfig,
    opts: &JitterOptions,
    lo: LaunchOptions,
    motion: Option<Duration>,
) -> Result<(Summary, Motions), JitterError> {
    let Some(motion) = motion else {
        let s = launch(cfg, &lo)?.summary;
        let completed = u64::from(s.outcome == report::summary::Outcome::Completed);
        return Ok((
            s,
            Motions {
                started: 1,
                completed,
            },
        ));
    };
    let daemon = {
        let cfg = cfg.clone();
        let lo = LaunchOptions { stay: true, ..lo };
        std::thread::Builder::new()
            .name("jitter-daemon".into())
            .spawn(move || launch(&cfg, &lo))
            .map_err(io("cannot start the daemon's thread"))?
    };
    let socket = crate::plane::socket_path(&opts.instance);
    let motions = repeat_motions(&socket, &opts.instance, opts.duration, motion, &daemon);
    if !daemon.is_finished() {
        // Whatever happened (a plane that never came up included), the daemon ends.
        ask(&socket, "stop");
    }
    let summary = daemon.join().map_err(|_| JitterError::Panicked)??.summary;
    Ok((summary, motions?))
}

/// One control-plane request without arguments; its `result` if it was answered `ok`.
fn ask(socket: &Path, req: &str) -> Option<serde_json::Value> {
    let line = serde_json::json!({ "id": 1, "req": req }).to_string();
    let reply = crate::plane::request(socket, &line, REPLY_TIMEOUT).ok()?;
    let v: serde_json::Value = serde_json::from_str(&reply).ok()?;
    (v.get("ok").and_then(serde_json::Value::as_bool) == Some(true))
        .then(|| v.get("result").cloned().unwrap_or(serde_json::Value::Null))
}

/// Drive the daemon's control plane for `duration` from the moment it comes up: at the end of
/// each motion (`done`) `arm`, once armed (back at the start) `start`. At the end of the
/// duration the motion that is running ends first (waited for up to its length and a second),
/// a daemon approaching or armed stops at once. Counts the motions begun and completed (the
/// phases seen every [`POLL`]: a motion lasts far longer, `done` and `armed` wait for us).
fn repeat_motions(
    socket: &Path,
    instance: &str,
    duration: Duration,
    motion: Duration,
    daemon: &std::thread::JoinHandle<Result<crate::launch::LaunchResult, LaunchError>>,
) -> Result<Motions, JitterError> {
    let waited = Instant::now();
    while ask(socket, "status").is_none() {
        if daemon.is_finished() {
            return Ok(Motions::default());
        }
        if waited.elapsed() > PLANE_UP {
            return Err(JitterError::PlaneNotUp {
                instance: instance.to_string(),
                waited: PLANE_UP,
            });
        }
        std::thread::sleep(POLL);
    }
    let end = Instant::now() + duration;
    let last = end + motion + Duration::from_secs(1);
    let mut m = Motions::default();
    let mut last_phase = String::new();
    while !daemon.is_finished() {
        let now = Instant::now();
        if let Some(st) = ask(socket, "status") {
            let phase = st
                .get("phase")
                .and_then(serde_json::Value::as_str)
                .unwrap_or("");
            if phase != last_phase {
                match phase {
                    "run" => m.started += 1,
                    "done" => m.completed += 1,
                    _ => {}
                }
                last_phase = phase.to_string();
            }
            match phase {
                "run" if now >= last => break,
                "run" => {}
                _ if now >= end => break,
                "done" => {
                    ask(socket, "arm");
                }
                "armed" => {
                    ask(socket, "start");
                }
                "tripped" | "approach_timed_out" => break,
                _ => {}
            }
        }
        std::thread::sleep(POLL);
    }
    Ok(m)
}

fn ratio_of(a: &Option<LatencyUs>, b: &Option<Figure>, at: fn(&Figure) -> f64) -> Option<f64> {
    let a = Figure::from(a.as_ref()?);
    let b = b.as_ref()?;
    (at(b) > 0.0).then(|| at(&a) / at(b))
}

/// `histograms.png`: the run's six distributions (from its `histograms.json`), with cyclictest's
/// runs drawn over the loop's wake-up latency.
fn plot_histograms(
    opts: &JitterOptions,
    report: &Report,
    before: Option<&[(u64, u64)]>,
    after: Option<&[(u64, u64)]>,
) -> Result<(), JitterError> {
    use report::plot::{Distribution, HistogramPanel, histograms_png};
    use runtime::telemetry::{FIGURES, HistogramsFile};
    let read = |dir: &str| -> Result<HistogramsFile, JitterError> {
        let path = opts.out.join(dir).join("histograms.json");
        let text = settings::read_text_bounded(&path, "a histograms file", MAX_RUN_FILE_BYTES)
            .map_err(|e| JitterError::Config {
                path: path.clone(),
                what: e.to_string(),
            })?;
        serde_json::from_str(&text).map_err(|e| JitterError::Io {
            what: format!("cannot parse {}", path.display()),
            error: std::io::Error::other(e),
        })
    };
    let file = read("run")?;
    let spun = match &report.spin_run {
        Some(r) => Some((r, read(&r.run)?)),
        None => None,
    };
    let ns_to_us = |file: &HistogramsFile, name: &str| -> Vec<(f64, u64)> {
        file.figures
            .get(name)
            .map(|b| b.iter().map(|(v, n)| (*v as f64 * 1e-3, *n)).collect())
            .unwrap_or_default()
    };
    let figure = |name: &str| match name {
        "wakeup_latency" => &report.wakeup_latency,
        "period_error" => &report.period_error,
        "compute_time" => &report.compute_time,
        "sample_age" => &report.sample_age,
        "command_latency" => &report.command_latency,
        _ => &report.round_trip,
    };
    let panels: Vec<HistogramPanel> = FIGURES
        .iter()
        .map(|name| {
            let buckets = ns_to_us(&file, name);
            let title = match figure(name) {
                Some(f) => format!(
                    "{name}: p50 {:.1}, p99 {:.1}, max {:.0} µs",
                    f.p50, f.p99, f.max
                ),
                None => name.to_string(),
            };
            let mut series = vec![Distribution {
                label: "loop".into(),
                buckets,
            }];
            if *name == "wakeup_latency" {
                if let Some((r, spun)) = &spun {
                    // Its figures in the legend (the title has the width of one panel).
                    let label = match &r.wakeup_latency {
                        Some(w) => format!("loop, spin {:.0} µs: p99 {:.1}", r.spin_us, w.p99),
                        None => format!("loop, spin {:.0} µs", r.spin_us),
                    };
                    series.push(Distribution {
                        label,
                        buckets: ns_to_us(spun, name),
                    });
                }
                for (label, run) in [("cyclictest before", before), ("cyclictest after", after)] {
                    if let Some(b) = run {
                        series.push(Distribution {
                            label: label.into(),
                            buckets: b.iter().map(|(v, n)| (*v as f64, *n)).collect(),
                        });
                    }
                }
            }
            HistogramPanel {
                title,
                x_label: "µs".into(),
                series,
            }
        })
        .collect();
    histograms_png(&opts.out.join("histograms.png"), &panels, 3)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ControllerConfig;

    #[test]
    fn percentiles_of_histogram_buckets() {
        let b = [(10, 50), (20, 40), (30, 9), (1000, 1)];
        let (f, n) = figure(&b).unwrap();
        assert_eq!(n, 100);
        assert_eq!((f.p50, f.p90, f.p99, f.max), (10.0, 20.0, 30.0, 1000.0));
        assert!(figure(&[]).is_none());
    }

    /// The second run's config differs from the first by `[controller.rt] spin` only, and the
    /// spin read back from a config is the one written.
    #[test]
    fn the_spin_run_adds_the_spin_to_the_loops_real_time_set_up() {
        let dir = std::env::temp_dir().join(format!("jitter-spin-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/default.toml");
        let mut opts = JitterOptions {
            config: shipped,
            period: Duration::from_millis(1),
            duration: Duration::from_secs(2),
            out: dir.clone(),
            priority: 80,
            cpu: Some(0),
            plant_bin: PathBuf::new(),
            instance: "jitter-spin".into(),
            spin: None,
        };
        assert_eq!(configured_spin(&opts).unwrap(), None);
        let load = |name: &str, text: String| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            load_pair(&p).unwrap().controller
        };
        let plain = load(
            "plain.toml",
            jitter_config(&opts, Duration::ZERO, false).unwrap(),
        );
        let spun = load(
            "spin.toml",
            jitter_config(&opts, DEFAULT_SPIN, false).unwrap(),
        );
        assert_eq!(plain.spin, Duration::ZERO);
        assert_eq!(spun.spin, DEFAULT_SPIN);
        assert_eq!(
            ControllerConfig {
                spin: Duration::ZERO,
                ..spun
            },
            plain
        );
        opts.config = dir.join("spin.toml");
        assert_eq!(configured_spin(&opts).unwrap(), Some(DEFAULT_SPIN));
        // A spin of the whole period is refused, naming the field.
        let e = crate::config::parse_pair(
            Path::new("spin.toml"),
            &jitter_config(&opts, Duration::from_millis(1), false).unwrap(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("`controller.rt.spin`"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The default's motion (1.2 s, a gain table) is repeated for a longer test: its copy keeps
    /// the motion's duration and finds the same table; a set-point config runs once for the
    /// test's duration, as does a motion as long as the test.
    #[test]
    fn a_motion_shorter_than_the_test_is_repeated_and_its_copy_finds_the_same_table() {
        let dir = std::env::temp_dir().join(format!("jitter-repeat-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let mut opts = JitterOptions {
            config: configs.join("default.toml"),
            period: Duration::from_millis(1),
            duration: Duration::from_secs(10),
            out: dir.clone(),
            priority: 80,
            cpu: Some(0),
            plant_bin: PathBuf::new(),
            instance: "jitter-repeat".into(),
            spin: None,
        };
        let motion = motion_to_repeat(&opts).unwrap();
        assert_eq!(motion, Some(Duration::from_millis(1200)));
        let shipped = load_pair(&opts.config).unwrap();
        let copy = dir.join("copy.toml");
        std::fs::write(&copy, jitter_config(&opts, Duration::ZERO, true).unwrap()).unwrap();
        let repeated = load_pair(&copy).unwrap();
        assert_eq!(repeated.controller.duration, Duration::from_millis(1200));
        assert_eq!(repeated.controller.period(), Duration::from_millis(1));
        // The path without its `..` (the tables directory need not exist yet).
        let table = |c: &crate::config::PairConfig| match &c.controller.schedule {
            crate::config::ScheduleConfig::Table { file, .. } => {
                let mut p = PathBuf::new();
                for part in std::path::absolute(file).unwrap().components() {
                    match part {
                        std::path::Component::ParentDir => {
                            p.pop();
                        }
                        std::path::Component::CurDir => {}
                        other => p.push(other),
                    }
                }
                p
            }
            other => panic!("not a table schedule: {other:?}"),
        };
        assert_eq!(table(&repeated), table(&shipped));
        std::fs::write(&copy, jitter_config(&opts, Duration::ZERO, false).unwrap()).unwrap();
        assert_eq!(
            load_pair(&copy).unwrap().controller.duration,
            Duration::from_secs(10)
        );
        opts.duration = Duration::from_millis(1200);
        assert_eq!(motion_to_repeat(&opts).unwrap(), None);
        opts.duration = Duration::from_secs(10);
        opts.config = configs.join("ibm7535-setpoint.toml");
        assert_eq!(motion_to_repeat(&opts).unwrap(), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
