//! The `controller` command line: its subcommands (clap) and what each one calls. The binary
//! (`src/bin/controller.rs`) only sets up logging and calls [`run`].

use crate::launch::{LaunchOptions, LaunchResult, TableCheck, default_plant_bin, launch};
use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use plant_model::config::PlantMode;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "controller",
    version,
    about = "Digital optimal controller of a robotctl pair"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Args)]
struct Common {
    /// Pair config (TOML).
    #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
    config: PathBuf,
    /// Instance name: services are `robotctl/<instance>/...` (default: `launch` pair-<pid>,
    /// `run` "default", the instance `plant-sim run` takes without one).
    #[arg(long, value_name = "NAME", allow_hyphen_values = true)]
    instance: Option<String>,
    /// Run directory for summary.json, the trace, the histograms and the copies of the config
    /// and the gain table (default runs/<instance>-<UTC>).
    #[arg(long, value_name = "PATH", allow_hyphen_values = true)]
    out: Option<PathBuf>,
    /// Write into --out even when it is a non-empty directory (its files of the same names are
    /// replaced).
    #[arg(long)]
    force: bool,
    /// Print one JSON object (the summary) on stdout instead of text.
    #[arg(long)]
    json: bool,
    /// Run the loop thread under SCHED_FIFO with this priority (1-99; overrides controller.rt).
    #[arg(long, value_name = "N")]
    rt_priority: Option<u8>,
    /// Pin the loop thread to this CPU (overrides controller.rt).
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// Lock the controller's memory (mlockall; overrides controller.rt).
    #[arg(long)]
    mlockall: bool,
    /// Refuse to run when a real-time step asked for (SCHED_FIFO, mlockall, the CPU; the
    /// loop's and, with `launch`, the plant's) is refused, instead of running without it
    /// (`[controller.rt] require`, `[plant.rt] require`).
    #[arg(long)]
    require_rt: bool,
    /// Start disarmed and wait for `arm` and `start` on the control plane (`controller ctl`).
    #[arg(long)]
    wait: bool,
    /// After the motion keep holding its final point until `stop` (or a signal).
    #[arg(long)]
    stay: bool,
    /// Do not record the trace (summary and histograms are still written); `record start` on
    /// the control plane turns it on.
    #[arg(long)]
    no_record: bool,
    /// Serve a live view of the run to Foxglove (its WebSocket protocol) on ADDR, an IP:PORT
    /// (default 127.0.0.1:8765; port 0 picks a free one, `ctl status` shows it): state, reference, input,
    /// error, latency, the daemon's state and its events.
    #[arg(
        long,
        value_name = "ADDR",
        num_args = 0..=1,
        default_missing_value = crate::feed::DEFAULT_FOXGLOVE_ADDR
    )]
    foxglove: Option<std::net::SocketAddr>,
    /// The live view's rate (Foxglove and the control plane's `subscribe`): at most this many
    /// messages per channel per second (events are not decimated).
    #[arg(long, value_name = "HZ", default_value_t = crate::feed::DEFAULT_RATE_HZ, value_parser = parse_rate_hz)]
    live_rate: f64,
}

/// A positive, finite rate in Hz.
fn parse_rate_hz(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1e6 => Ok(v),
        _ => Err(format!(
            "{s:?} is not a rate in Hz (a number above 0, at most 1e6)"
        )),
    }
}

#[derive(Subcommand)]
enum Command {
    /// Start the plant as a child process, run the scenario, stop both, print the summary.
    Launch {
        #[command(flatten)]
        common: Common,
        /// The plant-sim binary (default: beside this executable).
        #[arg(long, value_name = "PATH", allow_hyphen_values = true)]
        plant_bin: Option<PathBuf>,
        /// Lock-step only: run the plant in this process, without the bus or a child process.
        #[arg(long)]
        in_process: bool,
    },
    /// Run the controller against a plant started separately on the same instance.
    Run {
        #[command(flatten)]
        common: Common,
    },
    /// Design the gain table of a config's `[design]` (every period it lists).
    Design {
        /// Pair config (TOML) with a `[design]` section.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        config: PathBuf,
        /// Where to write the table (default: the `[design]` table path).
        #[arg(long, value_name = "TABLE", allow_hyphen_values = true)]
        out: Option<PathBuf>,
        /// Print the table's header as one JSON object on stdout, with the first-order checks
        /// per period and window under "gramian".
        #[arg(long)]
        json: bool,
    },
    /// The digital optimal regulator of a constant system, JSON in and out.
    Dlq {
        /// `{"A", "B", "Q", "R", "T"}`, optionally `"N"` with `"S_N"`.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        problem: PathBuf,
    },
    /// Gain tables.
    Table {
        #[command(subcommand)]
        command: TableCommand,
    },
    /// N lock-step realizations of a noisy scenario in parallel (the plant's noise and initial
    /// state drawn per realization), and the statistics of the tracking error (and of an LQG
    /// compensator's estimation error beside its predictor's covariance).
    Montecarlo {
        /// Pair config (TOML) with a `[plant.noise]` section.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        config: PathBuf,
        /// Number of realizations (at least 2).
        #[arg(long, value_name = "N")]
        runs: usize,
        /// Realizations run at once (default: the machine's available parallelism). The
        /// results do not depend on it.
        #[arg(long, value_name = "J")]
        jobs: Option<usize>,
        /// Seed S: realization i uses stream i of it (default: the config's
        /// `[plant.noise] seed`, whose realization 0 is the config's own run).
        #[arg(long, value_name = "S")]
        seed: Option<u64>,
        /// Write montecarlo.json (the statistics) and envelope.png there.
        #[arg(long, value_name = "DIR", allow_hyphen_values = true)]
        out: Option<PathBuf>,
        /// Write into --out even when it is a non-empty directory (its files of the same names
        /// are replaced).
        #[arg(long)]
        force: bool,
        /// Print the report as one JSON object on stdout instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Time-optimal control by control parameterization (piecewise-constant input on N equal
    /// intervals, minimum final time, exact gradients, SQP).
    Trajopt(crate::timeopt_cli::TrajoptArgs),
    /// Time-optimal bang-bang control: switching times and final time for a given switching
    /// pattern, and the Pontryagin test of the result.
    Bangbang(crate::timeopt_cli::BangbangArgs),
    /// Optimal pole placement: LQ weights for prescribed closed-loop poles, JSON in and out.
    Place {
        /// `{"G", "H", "R", "poles": [[re, im], ...]}`.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        problem: PathBuf,
        /// Print the solution as one line of JSON (default: pretty-printed JSON).
        #[arg(long)]
        json: bool,
    },
    /// Send one request to a running daemon's control plane and print the reply.
    Ctl {
        /// The daemon's instance (default: the only one with a socket).
        #[arg(long, value_name = "NAME", allow_hyphen_values = true)]
        instance: Option<String>,
        /// Print the reply as one JSON line (default: a table for a person, the latencies in µs).
        #[arg(long)]
        json: bool,
        /// status, stats [buckets], set-period PERIOD, arm, disarm, start, hold, stop, record start|stop.
        request: String,
        /// The request's argument (set-period: a duration; record: start or stop; stats:
        /// `buckets` for the raw histogram buckets too).
        #[arg(allow_hyphen_values = true)]
        arg: Option<String>,
    },
    /// A test tool: flood a running daemon's control plane (N connections opened at once, then
    /// requests at a total rate) and print what it answered, as JSON.
    #[command(hide = true)]
    PlaneFlood {
        /// The daemon's instance.
        #[arg(long, value_name = "NAME", allow_hyphen_values = true)]
        instance: String,
        /// Connections opened before the first request.
        #[arg(long, value_name = "N", default_value_t = 50)]
        connections: usize,
        /// Requests per second over all connections together.
        #[arg(long, value_name = "N", default_value_t = 10_000.0)]
        rate: f64,
        /// How long.
        #[arg(long, value_name = "DURATION", default_value = "2s")]
        duration: humantime::Duration,
        /// The request: a name (`stats`, `status`, ...) sent without arguments.
        #[arg(long, value_name = "REQ", default_value = "stats")]
        request: String,
        /// Print the report as one JSON line (default: pretty-printed).
        #[arg(long)]
        json: bool,
    },
    /// The latency/jitter test: the real-time pair at `--period` for `--duration`, against
    /// cyclictest where installed; writes DIR/report.json.
    JitterTest {
        /// Pair config (TOML); its plant runs in real time with its step set to the period.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        config: PathBuf,
        /// Sampling period, e.g. 1ms.
        #[arg(long, value_name = "DURATION", default_value = "1ms")]
        period: humantime::Duration,
        /// How long the loop (and each cyclictest run) lasts, e.g. 60s.
        #[arg(long, value_name = "DURATION", default_value = "60s")]
        duration: humantime::Duration,
        /// Output directory (report.json, the run, cyclictest's histograms).
        #[arg(long, value_name = "DIR", allow_hyphen_values = true)]
        out: PathBuf,
        /// Write into --out even when it is a non-empty directory (its files of the same names
        /// are replaced).
        #[arg(long)]
        force: bool,
        /// SCHED_FIFO priority of the loop, the plant and cyclictest.
        #[arg(long, value_name = "N", default_value_t = 80)]
        rt_priority: u8,
        /// CPU of the loop and cyclictest (the plant gets another).
        #[arg(long, value_name = "N")]
        cpu: Option<usize>,
        /// The spin of the loop's second run, e.g. 30us (default: the config's
        /// [controller.rt] spin, else 30us; 0s: no second run).
        #[arg(long, value_name = "DURATION")]
        spin: Option<humantime::Duration>,
        #[arg(long, value_name = "NAME", allow_hyphen_values = true)]
        instance: Option<String>,
        /// The plant-sim binary (default: beside this executable).
        #[arg(long, value_name = "PATH", allow_hyphen_values = true)]
        plant_bin: Option<PathBuf>,
        /// Print the report as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Does lock-step predict real time? The config's pair in real time and its lock-step twin
    /// (same model, step, reference, tables, seed), compared at the samples of the motion.
    Fidelity {
        /// Pair config (TOML) with a real-time plant.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        config: PathBuf,
        /// Output directory (the two runs, fidelity.json, the plot).
        #[arg(long, value_name = "DIR", allow_hyphen_values = true)]
        out: Option<PathBuf>,
        /// Write into --out even when it is a non-empty directory (its files of the same names
        /// are replaced).
        #[arg(long)]
        force: bool,
        #[arg(long, value_name = "NAME", allow_hyphen_values = true)]
        instance: Option<String>,
        /// The plant-sim binary (default: beside this executable).
        #[arg(long, value_name = "PATH", allow_hyphen_values = true)]
        plant_bin: Option<PathBuf>,
        /// Overlay the two runs' figures (DIR/plot/compare.html).
        #[arg(long)]
        plot: bool,
        /// Both runs without the plant's noise ([plant.noise] removed): the figure of merit.
        #[arg(long)]
        no_noise: bool,
        /// Both runs at this period (one of the config's gain table) instead of
        /// controller.period, e.g. 1ms.
        #[arg(long, value_name = "DURATION")]
        period: Option<humantime::Duration>,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Soak: the real-time pair for hours, the motion repeated, the period swapped, control-plane
    /// traffic; counters and histograms at the end (or scripts/soak.sh).
    Soak {
        /// Pair config (TOML) with a real-time plant.
        #[arg(
            long,
            value_name = "FILE",
            allow_hyphen_values = true,
            default_value = "configs/soak-1khz.toml"
        )]
        config: PathBuf,
        /// How long, e.g. 1h.
        #[arg(long, value_name = "DURATION", default_value = "1h")]
        duration: humantime::Duration,
        /// A period swap this often (through the table's periods in turn).
        #[arg(long, value_name = "DURATION", default_value = "10s")]
        swap_every: humantime::Duration,
        /// A status request this often (a stats request every 25th).
        #[arg(long, value_name = "DURATION", default_value = "200ms")]
        poll_every: humantime::Duration,
        /// Output directory (soak.json, plant.json, the run directory).
        #[arg(long, value_name = "DIR", allow_hyphen_values = true)]
        out: PathBuf,
        /// Serve the live view to Foxglove and watch it all along (one Foxglove WebSocket
        /// client on every channel, one `subscribe` client): the load the feed adds
        /// (`scripts/feed-load.sh`).
        #[arg(long)]
        live_view: bool,
        /// Write into --out even when it is a non-empty directory (its files of the same names
        /// are replaced).
        #[arg(long)]
        force: bool,
        #[arg(long, value_name = "NAME", allow_hyphen_values = true)]
        instance: Option<String>,
        /// The plant-sim binary (default: beside this executable).
        #[arg(long, value_name = "PATH", allow_hyphen_values = true)]
        plant_bin: Option<PathBuf>,
        /// Print the report as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Plot a run directory: PNG figures and report.html in RUN_DIR/report/.
    Report {
        /// The run directory (as written by launch or run).
        #[arg(value_name = "RUN_DIR", allow_hyphen_values = true)]
        run_dir: PathBuf,
    },
    /// Overlay two runs in the report's figures, with compare.html, in DIR.
    Compare {
        #[arg(value_name = "RUN_A", allow_hyphen_values = true)]
        run_a: PathBuf,
        #[arg(value_name = "RUN_B", allow_hyphen_values = true)]
        run_b: PathBuf,
        /// Output directory.
        #[arg(long, value_name = "DIR", allow_hyphen_values = true)]
        out: PathBuf,
    },
    /// Plot a time-optimal trajectory file (states and inputs) and, given the switching
    /// functions of `bangbang --switching-out`, those too: PNGs and index.html in DIR.
    PlotTrajectory {
        /// The trajectory file (`trajopt --out`, `bangbang --out`).
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        trajectory: PathBuf,
        /// The switching functions CSV (`bangbang --switching-out`).
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        switching: Option<PathBuf>,
        /// Output directory.
        #[arg(long, value_name = "DIR", allow_hyphen_values = true)]
        out: PathBuf,
    },
    /// Validate a config and print what it would run.
    Check {
        /// Pair config (TOML).
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        config: PathBuf,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum TableCommand {
    /// Print a table's header (refusing a corrupted or inconsistent file).
    Info {
        /// The table file.
        #[arg(value_name = "FILE", allow_hyphen_values = true)]
        file: PathBuf,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Export every period's K_k, u_ff, x_ref (and the estimator's arrays) with the model's
    /// names and units, for Python or MATLAB (schema in `controller::export`).
    Export {
        /// The table file.
        #[arg(value_name = "FILE", allow_hyphen_values = true)]
        file: PathBuf,
        /// `json` (one object, nested arrays) or `csv` (one row per period and k).
        #[arg(long, value_enum)]
        format: crate::export::Format,
        /// Write here (atomically) instead of stdout.
        #[arg(long, value_name = "PATH", allow_hyphen_values = true)]
        out: Option<PathBuf>,
    },
}

/// Run one command; its exit code.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Launch {
            common,
            plant_bin,
            in_process,
        } => {
            let bin = plant_bin.unwrap_or_else(default_plant_bin);
            run_pair(common, Some(bin), in_process)
        }
        Command::Run { common } => run_pair(common, None, false),
        Command::Fidelity {
            config,
            out,
            force,
            instance,
            plant_bin,
            plot,
            no_noise,
            period,
            json,
        } => {
            refuse_non_empty(out.as_deref(), force)?;
            let instance = instance.unwrap_or_else(|| format!("fidelity-{}", std::process::id()));
            bus::check_instance(&instance)?;
            let opts = crate::fidelity::FidelityOptions {
                config: config.clone(),
                out,
                instance,
                plant_bin: plant_bin.unwrap_or_else(default_plant_bin),
                plot,
                no_noise,
                period: period.map(Into::into),
            };
            let r = crate::fidelity::run(&opts)
                .with_context(|| format!("fidelity of {} failed", config.display()))?;
            if json {
                bus::outln!("{}", serde_json::to_string(&r)?);
            } else {
                bus::out!("{}", r.to_text());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::JitterTest {
            config,
            period,
            duration,
            out,
            force,
            rt_priority,
            cpu,
            spin,
            instance,
            plant_bin,
            json,
        } => {
            refuse_non_empty(Some(&out), force)?;
            let opts = crate::jitter::JitterOptions {
                config,
                period: period.into(),
                duration: duration.into(),
                out: out.clone(),
                priority: rt_priority,
                cpu,
                plant_bin: plant_bin.unwrap_or_else(default_plant_bin),
                instance: instance.unwrap_or_else(|| format!("jitter-{}", std::process::id())),
                spin: spin.map(Into::into),
            };
            let (report, _) = crate::jitter::run(&opts).context("jitter test failed")?;
            if json {
                bus::outln!("{}", serde_json::to_string(&report)?);
            } else {
                let show = |name: &str, f: &Option<crate::jitter::Figure>| match f {
                    Some(f) => bus::outln!(
                        "  {name:<16} p50 {:>9.1} us  p99 {:>9.1} us  p999 {:>9.1} us  max {:>9.1} us",
                        f.p50,
                        f.p99,
                        f.p999,
                        f.max
                    ),
                    None => bus::outln!("  {name:<16} n/a"),
                };
                bus::outln!(
                    "jitter test: period {:?}, {:?}, SCHED_FIFO {}",
                    opts.period,
                    opts.duration,
                    opts.priority
                );
                show("wake-up", &report.wakeup_latency);
                if let Some(r) = &report.spin_run {
                    show("wake-up (spin)", &r.wakeup_latency);
                }
                show("period error", &report.period_error);
                show("compute", &report.compute_time);
                show("sample age", &report.sample_age);
                show("command latency", &report.command_latency);
                show("round trip", &report.round_trip);
                let opt = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
                bus::outln!(
                    "  sampling->applied over the period p50 {}, p99 {}; the design's input delay {:.1} us",
                    opt(report.round_trip_p50_over_period),
                    opt(report.round_trip_p99_over_period),
                    report.input_delay_us
                );
                for w in &report.warnings {
                    bus::outln!("  warning: {w}");
                }
                match &report.cyclictest {
                    Some(c) => bus::outln!(
                        "  cyclictest       p50 {:>9.1} us  p99 {:>9.1} us  p999 {:>9.1} us  max {:>9.1} us (runs' p99 {:?})",
                        c.merged.p50,
                        c.merged.p99,
                        c.merged.p999,
                        c.merged.max,
                        c.runs_p99
                    ),
                    None => bus::outln!("  cyclictest       {}", report.cyclictest_note),
                }
                show("raw iceoryx2", &report.raw_event_one_way);
                if let Some(r) = report.wakeup_p99_ratio {
                    bus::outln!("  loop wake-up p99 / cyclictest p99 = {r:.2}");
                }
                if let Some(r) = &report.spin_run {
                    if let Some(q) = r.wakeup_p99_ratio {
                        bus::outln!(
                            "  loop wake-up p99 with spin {:.0}us / cyclictest p99 = {q:.2}",
                            r.spin_us
                        );
                    }
                    bus::outln!(
                        "  with spin: ticks {}, deadline misses {}, skipped {}",
                        r.ticks,
                        r.deadline_misses,
                        r.skipped_ticks
                    );
                }
                if let (Some(a), Some(b)) = (
                    report.command_latency_over_raw_p50,
                    report.command_latency_over_raw_p99,
                ) {
                    bus::outln!(
                        "  command latency / raw iceoryx2 event one-way: p50 {a:.2}, p99 {b:.2}"
                    );
                }
                if let (Some(a), Some(b)) = (
                    report.sample_age_over_raw_p50,
                    report.round_trip_over_raw_p50,
                ) {
                    bus::outln!(
                        "  over raw iceoryx2 event one-way p50: sample age p50 {a:.2}, sampling->applied p50 {b:.2}"
                    );
                }
                match report.motion_s {
                    Some(m) => bus::outln!(
                        "  motions: {} completed of {} started ({m} s each, repeated for the test)",
                        report.motions_completed,
                        report.motions_started
                    ),
                    None => bus::outln!(
                        "  motions: {} completed of {} started (the config once, for the test)",
                        report.motions_completed,
                        report.motions_started
                    ),
                }
                bus::outln!(
                    "  ticks {}, deadline misses {}, skipped {}; report {}",
                    report.ticks,
                    report.deadline_misses,
                    report.skipped_ticks,
                    out.join("report.json").display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Montecarlo {
            config,
            runs,
            jobs,
            seed,
            out,
            force,
            json,
        } => {
            refuse_non_empty(out.as_deref(), force)?;
            let cfg = crate::config::load_pair(&config)?;
            let opts = crate::montecarlo::MonteCarloOptions {
                runs,
                jobs,
                seed,
                out,
                progress: montecarlo_progress(runs),
            };
            let report = crate::montecarlo::run(&cfg, &opts)
                .with_context(|| format!("{}: montecarlo failed", config.display()))?;
            if json {
                bus::outln!("{}", serde_json::to_string(&report)?);
            } else {
                bus::out!("{}", report.to_text());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Trajopt(args) => {
            let o = crate::timeopt_cli::run_trajopt(&args).context("trajopt failed")?;
            search_outcome(o, args.json)
        }
        Command::Bangbang(args) => {
            let o = crate::timeopt_cli::run_bangbang(&args).context("bangbang failed")?;
            search_outcome(o, args.json)
        }
        Command::Place { problem, json } => {
            let p: crate::place_problem::PlaceProblem = read_problem(&problem, "place")?;
            let s = crate::place_problem::solve(&p)
                .with_context(|| format!("{}: no solution", problem.display()))?;
            if json {
                bus::outln!("{}", serde_json::to_string(&s)?);
            } else {
                bus::outln!("{}", serde_json::to_string_pretty(&s)?);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Ctl {
            instance,
            json,
            request,
            arg,
        } => ctl(instance, json, &request, arg),
        Command::PlaneFlood {
            instance,
            connections,
            rate,
            duration,
            request,
            json,
        } => {
            bus::check_instance(&instance)?;
            let opts = crate::flood::FloodOptions {
                socket: crate::plane::socket_path(&instance),
                connections,
                rate_per_s: rate,
                duration: duration.into(),
                line: serde_json::json!({ "id": 1, "req": request }).to_string(),
            };
            let report = crate::flood::run(&opts)?;
            print_value(&serde_json::to_value(&report)?, json)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Design { config, out, json } => {
            let cfg = crate::config::load_pair(&config)?;
            let spec = cfg
                .design
                .as_ref()
                .with_context(|| format!("{}: has no [design] section", config.display()))?;
            let path = out.unwrap_or_else(|| spec.table.clone());
            let started = std::time::Instant::now();
            // A bar on a terminal; a line per period otherwise (a log, CI).
            let progress =
                crate::progress::Progress::steps("design", spec.periods_ns.len() as u64, "periods");
            let designed = design::design_checked(&cfg.plant, spec, |done, total| {
                if progress.is_drawn() {
                    progress.set(done as u64);
                } else {
                    eprintln!(
                        "designed {done}/{total} periods ({:.1} s)",
                        started.elapsed().as_secs_f64()
                    );
                }
            })
            .context("design failed")?;
            drop(progress);
            for g in &designed.gramians {
                eprintln!("{}", gramian_summary(g));
            }
            let table = designed.table;
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("cannot create {}", dir.display()))?;
            }
            gain_table::write_file(&path, &table)?;
            let info = gain_table::info(&table);
            if json {
                // The table's header as `table info --json` prints it, and the checks.
                let mut v = serde_json::to_value(&info)?;
                if let serde_json::Value::Object(m) = &mut v {
                    m.insert("gramian".into(), serde_json::to_value(&designed.gramians)?);
                }
                bus::outln!("{}", serde_json::to_string(&v)?);
            } else {
                bus::outln!("wrote {}\n{info}", path.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Dlq { problem } => {
            let p: crate::dlq_problem::Problem = read_problem(&problem, "dlq")?;
            // A problem refused as given (a shape, a count) is no failed solution.
            let s = crate::dlq_problem::solve(&p).map_err(|e| match e {
                crate::dlq_problem::ProblemError::Shape { .. } => {
                    anyhow::anyhow!("{}: {e}", problem.display())
                }
                e => anyhow::Error::new(e).context(format!("{}: no solution", problem.display())),
            })?;
            bus::outln!("{}", serde_json::to_string(&s)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Table {
            command: TableCommand::Export { file, format, out },
        } => {
            crate::export::export(&file, format, out.as_deref())?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Table {
            command: TableCommand::Info { file, json },
        } => {
            let table = gain_table::read_file(&file)?;
            let info = gain_table::info(&table);
            if json {
                bus::outln!("{}", serde_json::to_string(&info)?);
            } else {
                bus::outln!("{}\n{info}", file.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Soak {
            config,
            duration,
            swap_every,
            poll_every,
            out,
            live_view,
            force,
            instance,
            plant_bin,
            json,
        } => {
            refuse_non_empty(Some(&out), force)?;
            let cfg = crate::config::load_pair(&config)?;
            let instance = instance.unwrap_or_else(|| format!("soak-{}", std::process::id()));
            bus::check_instance(&instance)?;
            let opts = crate::soak::SoakOptions {
                instance,
                duration: duration.into(),
                swap_every: swap_every.into(),
                poll_every: poll_every.into(),
                out: out.clone(),
                plant_bin: plant_bin.unwrap_or_else(default_plant_bin),
                live_view,
            };
            let report = crate::soak::run(&cfg, &opts).context("soak failed")?;
            if json {
                bus::outln!("{}", serde_json::to_string(&report)?);
            } else {
                let s = &report.summary;
                let c = &report.counters;
                bus::outln!(
                    "soak {} for {:.0} s: {} ticks, {} deadline misses, {} stale ticks, {} motions, {} swaps ok / {} refused, {} requests",
                    if report.passed { "passed" } else { "FAILED" },
                    report.wall_time_s,
                    s.ticks + s.approach_ticks,
                    s.missed_deadlines,
                    s.stale_ticks,
                    c.motions_completed,
                    c.set_period.ok,
                    c.set_period.refused,
                    c.status.sent + c.stats.sent + c.set_period.sent + c.arm.sent + c.start.sent,
                );
                if let Some(w) = &s.wake_latency_us {
                    bus::outln!(
                        "  wake-up latency p50 {:.1} us  p99 {:.1} us  p999 {:.1} us  max {:.1} us",
                        w.p50,
                        w.p99,
                        w.p999,
                        w.max
                    );
                }
                if let Some(v) = &report.live_view {
                    bus::outln!(
                        "  live view {}: {} Foxglove messages on {} channels, {} subscribe lines ({} missed)",
                        v.foxglove_url.as_deref().unwrap_or("(not up)"),
                        v.foxglove_messages,
                        v.foxglove_channels,
                        v.subscribe_lines,
                        v.subscribe_missed
                    );
                }
                for f in &report.failures {
                    bus::outln!("  failure: {f}");
                }
                bus::outln!("  report: {}", out.join("soak.json").display());
            }
            Ok(if report.passed {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Report { run_dir } => {
            let r = report::report(&run_dir)
                .with_context(|| format!("cannot report on {}", run_dir.display()))?;
            for f in &r.figures {
                bus::outln!("{}", r.dir.join(&f.file).display());
            }
            bus::outln!("{}", r.html.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Compare { run_a, run_b, out } => {
            let r = report::compare(&run_a, &run_b, &out).with_context(|| {
                format!("cannot compare {} and {}", run_a.display(), run_b.display())
            })?;
            for f in &r.figures {
                bus::outln!("{}", r.dir.join(&f.file).display());
            }
            bus::outln!("{}", r.html.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::PlotTrajectory {
            trajectory,
            switching,
            out,
        } => {
            let r = report::plot_trajectory(&trajectory, switching.as_deref(), &out)
                .with_context(|| format!("cannot plot {}", trajectory.display()))?;
            for f in &r.figures {
                bus::outln!("{}", r.dir.join(&f.file).display());
            }
            bus::outln!("{}", r.html.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { config, json } => {
            let cfg = crate::config::load_pair(&config)?;
            let found = crate::launch::check(&cfg)
                .with_context(|| format!("{}: launch would refuse it", config.display()))?;
            let c = &cfg.controller;
            let ms = |ns: &u64| format!("{} ms", *ns as f64 / 1e6);
            if json {
                let mut v = serde_json::json!({
                    "config": config.display().to_string(),
                    "model": cfg.plant.preset.name(),
                    "mode": cfg.plant.mode.name(),
                    "period_s": c.period().as_secs_f64(),
                    "duration_s": c.duration.as_secs_f64(),
                    "ok": true,
                });
                match cfg.plant.mode {
                    PlantMode::Realtime { step } => v["step_s"] = step.as_secs_f64().into(),
                    PlantMode::Lockstep { substeps } => v["substeps"] = substeps.into(),
                }
                if let Some((file, t)) = &found.table {
                    v["table"] = match t {
                        TableCheck::Ready { periods_ns } => serde_json::json!({
                            "file": file.display().to_string(),
                            "status": "ready",
                            "periods_s": periods_ns.iter().map(|p| *p as f64 / 1e9).collect::<Vec<_>>(),
                        }),
                        TableCheck::WillDesign(why) => serde_json::json!({
                            "file": file.display().to_string(),
                            "status": "launch-will-design",
                            "reason": why,
                        }),
                    };
                }
                bus::outln!("{v}");
            } else {
                bus::outln!(
                    "{}: ok: model {}, plant in {}, period {:?}, duration {:?}",
                    config.display(),
                    cfg.plant.preset.name(),
                    cfg.plant.mode,
                    c.period(),
                    c.duration
                );
                match &found.table {
                    Some((file, TableCheck::Ready { periods_ns })) => bus::outln!(
                        "  gain table {}: ready ({})",
                        file.display(),
                        periods_ns.iter().map(ms).collect::<Vec<_>>().join(", ")
                    ),
                    Some((file, TableCheck::WillDesign(why))) => bus::outln!(
                        "  gain table {}: launch will design it ({why})",
                        file.display()
                    ),
                    None => {}
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// A JSON problem file of `dlq` or `place` (`kind`): at most
/// [`MAX_PROBLEM_BYTES`](crate::dlq_problem::MAX_PROBLEM_BYTES), checked before it is read;
/// a parse error quotes at most `settings::MAX_QUOTE_CHARS` characters of the file.
/// One line of a period's first-order checks (`design`'s stderr): per property the range of
/// `sigma_min` of the scaled Gramian over the windows, the window where it is smallest, and
/// the windows where it drops below a tenth of the median.
fn gramian_summary(g: &design::gramian::GramianReport) -> String {
    let t_s = g.period_s;
    let mut line = format!(
        "first-order checks, period {:.0} ms, windows of {} intervals ({:.3} s at the period):",
        t_s * 1e3,
        g.window_intervals,
        g.window_intervals as f64 * t_s
    );
    for (i, p) in std::iter::once(&g.controllability)
        .chain(&g.reconstructibility)
        .enumerate()
    {
        let sep = if i == 0 { "" } else { ";" };
        let (Some(k), Some(min)) = (p.smallest_k, p.smallest_sigma_min) else {
            line.push_str(&format!("{sep} {} not checked (no interval)", p.property));
            continue;
        };
        let max = p
            .sigma_min
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        line.push_str(&format!(
            "{sep} {} sigma_min {min:.3e} to {max:.3e} (median {:.3e}), smallest at k = {k} (t {:.3} s), ",
            p.property,
            p.median_sigma_min.unwrap_or(f64::NAN),
            // The window's start t_k (the report's instants: k T, or an unequal table's).
            g.k.iter()
                .position(|&start| start == k)
                .and_then(|i| g.t_k_s.get(i))
                .copied()
                .unwrap_or(k as f64 * t_s)
        ));
        if p.drops_k.is_empty() {
            line.push_str("no drop below 1/10 of the median");
        } else {
            line.push_str(&format!(
                "below 1/10 of the median at k = {}",
                ranges(&p.drops_k)
            ));
        }
    }
    line
}

/// `[1, 2, 3, 7]` as `1-3, 7`.
fn ranges(ks: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ks.len() {
        let mut j = i;
        while j + 1 < ks.len() && ks[j + 1] == ks[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            ks[i].to_string()
        } else {
            format!("{}-{}", ks[i], ks[j])
        });
        i = j + 1;
    }
    out.join(", ")
}

fn read_problem<T: serde::de::DeserializeOwned>(
    path: &std::path::Path,
    kind: &str,
) -> anyhow::Result<T> {
    let text = settings::read_text_bounded(
        path,
        "a JSON problem file",
        crate::dlq_problem::MAX_PROBLEM_BYTES,
    )?;
    serde_json::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "{}: not a {kind} problem: {}",
            path.display(),
            settings::clip_message(&e.to_string())
        )
    })
}

/// One JSON line (`--json`), or pretty-printed.
/// A search's result on stdout; not converged: its sentence on stderr and exit 3.
fn search_outcome(o: crate::timeopt_cli::Outcome, json: bool) -> anyhow::Result<ExitCode> {
    print_value(&o.value, json)?;
    match o.not_converged {
        None => Ok(ExitCode::SUCCESS),
        Some(why) => {
            eprintln!("{why}");
            Ok(ExitCode::from(NOT_CONVERGED))
        }
    }
}

/// The exit status of a search (`trajopt`, `bangbang`) that did not converge.
pub const NOT_CONVERGED: u8 = 3;

fn print_value(v: &serde_json::Value, json: bool) -> anyhow::Result<()> {
    if json {
        bus::outln!("{v}");
    } else {
        bus::outln!("{}", serde_json::to_string_pretty(v)?);
    }
    Ok(())
}

fn ctl(
    instance: Option<String>,
    json: bool,
    request: &str,
    arg: Option<String>,
) -> anyhow::Result<ExitCode> {
    use crate::plane;
    let dir = plane::socket_dir();
    let instance = match instance {
        Some(i) => i,
        None => match ::plane::instances_in(&dir).as_slice() {
            [one] => one.clone(),
            [] => anyhow::bail!("no daemon has a socket in {}", dir.display()),
            many => anyhow::bail!(
                "several daemons in {}: pass --instance (one of {})",
                dir.display(),
                many.join(", ")
            ),
        },
    };
    bus::check_instance(&instance)?;
    let line = ::plane::request_line(1, request, arg.as_deref())?;
    let path = plane::socket_path(&instance);
    let reply =
        plane::request_for_person(&instance, &path, &line, std::time::Duration::from_secs(5))
            .map_err(anyhow::Error::msg)?;
    let v: serde_json::Value = serde_json::from_str(reply.trim())
        .with_context(|| format!("the daemon answered something else than JSON: {reply:?}"))?;
    let ok = v["ok"] == true;
    if json {
        bus::outln!("{}", v);
    } else {
        match ::plane::text::reply_for_person(request, &v) {
            Ok(text) => bus::outln!("{text}"),
            Err(refused) => eprintln!("{refused}"),
        }
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// The instance `controller run` and `plant-sim run` share when neither is given one.
pub const DEFAULT_RUN_INSTANCE: &str = "default";

/// `--out DIR` that is a directory with entries, without `--force`: refused, naming it (a
/// run would replace files of the same names in it and leave the others beside them).
fn refuse_non_empty(out: Option<&Path>, force: bool) -> anyhow::Result<()> {
    let Some(dir) = out else { return Ok(()) };
    if force {
        return Ok(());
    }
    let non_empty = std::fs::read_dir(dir).is_ok_and(|mut entries| entries.next().is_some());
    if non_empty {
        anyhow::bail!(
            "--out {} is a directory that is not empty: choose another, empty it, or pass --force to write into it (files of the same names are replaced, the others stay)",
            dir.display()
        );
    }
    Ok(())
}

fn run_pair(
    common: Common,
    plant_bin: Option<PathBuf>,
    in_process: bool,
) -> anyhow::Result<ExitCode> {
    refuse_non_empty(common.out.as_deref(), common.force)?;
    let mut cfg = crate::config::load_pair(&common.config)?;
    let rt = &mut cfg.controller.rt;
    rt.priority = common.rt_priority.or(rt.priority);
    rt.cpu = common.cpu.or(rt.cpu);
    rt.mlockall |= common.mlockall;
    rt.require |= common.require_rt;
    rt.validate("--rt-priority")
        .map_err(|e| anyhow::anyhow!("{}: {}", e.field, e.reason))?;
    // `run` meets a plant started by hand: `plant-sim run`'s default instance. `launch`
    // starts its own plant on an instance of its own.
    let instance = common.instance.unwrap_or_else(|| {
        if plant_bin.is_none() && !in_process {
            DEFAULT_RUN_INSTANCE.to_string()
        } else {
            format!("pair-{}", std::process::id())
        }
    });
    bus::check_instance(&instance)?;
    if in_process && (common.wait || common.stay) {
        anyhow::bail!("--wait and --stay need the control plane, which an in-process run has not");
    }
    if in_process && cfg.controller.rt.require {
        anyhow::bail!(
            "--require-rt (or [controller.rt] require) asks for the loop's real-time set-up, which an in-process run (lock-step, as fast as it computes) does not apply: launch without --in-process, or without --require-rt"
        );
    }
    if in_process && common.foxglove.is_some() {
        anyhow::bail!(
            "--foxglove serves a running pair live, which an in-process run (no supervisor, as fast as it computes) has not: launch without --in-process, or open its trace.mcap in Foxglove afterwards"
        );
    }
    let opts = LaunchOptions {
        instance: instance.clone(),
        out: common.out,
        plant_bin,
        in_process,
        start_disarmed: common.wait,
        stay: common.stay,
        record: !common.no_record,
        foxglove: common.foxglove,
        live_rate_hz: common.live_rate,
        require_rt: common.require_rt,
    };
    let result: LaunchResult = match launch(&cfg, &opts) {
        Ok(r) => r,
        Err(e) => {
            // Stopped by a signal before the run: the sentence, and 128 + N.
            if let Some(code) = e.exit_code() {
                eprintln!("controller: {e}");
                return Ok(ExitCode::from(code));
            }
            return Err(
                anyhow::Error::new(e).context(format!("run of instance {instance:?} failed"))
            );
        }
    };
    // The summary reaches stdout whatever happened to the run's files or the plant (its
    // `errors` say what); only a run that could not start has none.
    if common.json {
        bus::outln!("{}", serde_json::to_string(&result.summary)?);
    } else {
        bus::out!("{}", result.summary.to_text());
        bus::outln!("  run directory     {}", result.out_dir.display());
    }
    for e in &result.summary.errors {
        tracing::error!("{e}");
    }
    Ok(ExitCode::from(result.exit_code()))
}

/// On a terminal, a progress bar of the realizations on stderr (nothing otherwise).
fn montecarlo_progress(runs: usize) -> Option<std::sync::Arc<dyn Fn(usize) + Send + Sync>> {
    let bar = crate::progress::Progress::steps("montecarlo", runs as u64, "realizations");
    if !bar.is_drawn() {
        return None;
    }
    Some(std::sync::Arc::new(move |n| {
        bar.set(n as u64);
        if n >= runs {
            // Cleared before the report reaches the terminal.
            bar.finish();
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gramian_summary_names_the_smallest_window_and_the_drops() {
        assert_eq!(ranges(&[1, 2, 3, 7, 9, 10]), "1-3, 7, 9-10");
        assert_eq!(ranges(&[]), "");
        let p = design::gramian::PropertyReport {
            property: design::gramian::Property::Controllability,
            state_scale: vec![1.0; 2],
            signal_scale: vec![1.0],
            sigma_min: vec![1.0, 0.05, 0.04, 1.2],
            sigma_max: vec![2.0; 4],
            sigma_ratio: vec![0.5, 0.025, 0.02, 0.6],
            smallest_k: Some(2),
            smallest_sigma_min: Some(0.04),
            median_sigma_min: Some(0.525),
            drops_k: vec![1, 2],
        };
        let g = design::gramian::GramianReport {
            period_s: 0.07,
            window_intervals: 4,
            k: vec![0, 1, 2, 3],
            t_k_s: vec![0.0, 0.07, 0.14, 0.21],
            t_end_s: vec![0.28, 0.35, 0.42, 0.49],
            controllability: p,
            reconstructibility: None,
        };
        let line = gramian_summary(&g);
        assert_eq!(
            line,
            "first-order checks, period 70 ms, windows of 4 intervals (0.280 s at the period): controllability sigma_min 4.000e-2 to 1.200e0 (median 5.250e-1), smallest at k = 2 (t 0.140 s), below 1/10 of the median at k = 1-2"
        );
    }

    #[test]
    fn values_beginning_with_a_dash_are_values() {
        let cli = Cli::try_parse_from([
            "controller",
            "launch",
            "--config",
            "-c.toml",
            "--instance",
            "-a",
            "--out",
            "-o",
            "--plant-bin",
            "-p",
        ])
        .unwrap();
        let Command::Launch {
            common, plant_bin, ..
        } = cli.command
        else {
            panic!("not launch")
        };
        assert_eq!(common.config, PathBuf::from("-c.toml"));
        assert_eq!(common.instance.as_deref(), Some("-a"));
        assert_eq!(common.out, Some(PathBuf::from("-o")));
        assert_eq!(plant_bin, Some(PathBuf::from("-p")));
    }
}
