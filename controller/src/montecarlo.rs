//! `controller montecarlo`: N lock-step realizations of one scenario in this process, in
//! parallel (rayon's work-stealing pool of `--jobs` threads), each with the plant's noise and
//! initial state drawn from its own stream: realization `i` of seed `S` uses ChaCha8 stream `i`
//! of `S` (`plant_model::noise::rng_stream`), so a realization is the same whatever the number
//! of jobs, and realization 0 of the config's own seed is the config's single run. The
//! statistics are [`report::montecarlo`]'s.
//!
//! Each realization is the in-process lock-step run of `launch --in-process` (the same table,
//! ticker and plant stepper, the trace kept in memory): the schedule's ticks and the plant's
//! RK4 steps are the thesis' simulation; nothing of the bus or of real time is in it. A
//! real-time config runs as its lock-step twin (`fidelity::lockstep_twin`: the same plant, its
//! `step` as the RK4 step).

use crate::config::PairConfig;
use crate::launch::{InProcess, LaunchError, batch_ticker, contact_spec};
use plant_model::config::PlantMode;
use report::montecarlo::{Realization, Sampled, Statistics, StatsError};
use runtime::rt::{Drive, LoopSettings, run_in_process};
use runtime::tick::Ticker;
use runtime::types::Phase;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// What `controller montecarlo` was asked.
#[derive(Clone)]
pub struct MonteCarloOptions {
    pub runs: usize,
    /// Parallel realizations (default: the machine's available parallelism).
    pub jobs: Option<usize>,
    /// The seed `S` (default: the config's `[plant.noise] seed`).
    pub seed: Option<u64>,
    /// Where `montecarlo.json` and `envelope.png` go (none: nothing written).
    pub out: Option<PathBuf>,
    /// Called after each realization with the number done (the progress line).
    pub progress: Option<Arc<dyn Fn(usize) + Send + Sync>>,
}

/// Why the Monte Carlo run did not give its statistics.
#[derive(Debug, thiserror::Error)]
pub enum MonteCarloError {
    #[error(
        "{config}: the plant has no [plant.noise]: every realization would be the same run (give system_intensity, measurement_covariance or x0_covariance)"
    )]
    NoNoise { config: String },
    #[error("--runs {0}: at least 2 realizations are needed for a standard deviation")]
    TooFewRuns(usize),
    #[error("--jobs 0: at least one job")]
    NoJobs,
    #[error("{0}")]
    Twin(String),
    #[error("cannot start the pool of {jobs} jobs: {error}")]
    Pool { jobs: usize, error: String },
    #[error(transparent)]
    Launch(#[from] LaunchError),
    #[error("realization {index} (seed {seed}, stream {index}): {error}")]
    Realization {
        index: usize,
        seed: u64,
        error: String,
    },
    #[error(
        "realization {index} ended {ended} at t = {t_s:.3} s: its instants are not the others'"
    )]
    Grid {
        index: usize,
        ended: &'static str,
        t_s: f64,
    },
    #[error(transparent)]
    Stats(#[from] StatsError),
    #[error("cannot write {path}: {error}")]
    Write { path: String, error: String },
}

/// The result: the statistics and how they were made.
#[derive(Debug, Clone, Serialize)]
pub struct MonteCarloReport {
    pub config: String,
    pub model: String,
    pub runs: usize,
    pub jobs: usize,
    pub seed: u64,
    /// Wall time of the realizations (design or table load excluded), s.
    pub wall_time_s: f64,
    /// `wall_time_s / runs * jobs`: one realization's time on one job, s.
    pub per_run_s: f64,
    /// Realizations that tripped (their statistics are included: a trip is an outcome).
    pub tripped_runs: usize,
    /// The plant's mode the realizations ran in (a real-time config's lock-step twin).
    pub mode: String,
    /// The run directory written (`montecarlo.json`, `envelope.png`).
    pub out: Option<String>,
    /// The same (the name every `--json` summary gives its directory); `null` without `--out`.
    pub run_dir: Option<String>,
    pub statistics: Statistics,
}

impl MonteCarloReport {
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "{}: {} realizations of {} ({}), seed {}, {} jobs: {:.2} s ({:.1} ms per realization and job)\n",
            self.config,
            self.runs,
            self.model,
            self.mode,
            self.seed,
            self.jobs,
            self.wall_time_s,
            self.per_run_s * 1e3
        );
        if self.tripped_runs > 0 {
            s.push_str(&format!(
                "{} realizations tripped (included)\n",
                self.tripped_runs
            ));
        }
        s.push_str(&self.statistics.to_text());
        if let Some(out) = &self.out {
            s.push_str(&format!(
                "wrote {out}/montecarlo.json and {out}/envelope.png\n"
            ));
        }
        s
    }
}

/// Run the realizations of `cfg` and reduce them.
pub fn run(
    cfg: &PairConfig,
    opts: &MonteCarloOptions,
) -> Result<MonteCarloReport, MonteCarloError> {
    if opts.runs < 2 {
        return Err(MonteCarloError::TooFewRuns(opts.runs));
    }
    let jobs = match opts.jobs {
        Some(0) => return Err(MonteCarloError::NoJobs),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let (cfg, mode) = match cfg.plant.mode {
        PlantMode::Lockstep { .. } => (cfg.clone(), cfg.plant.mode.to_string()),
        PlantMode::Realtime { .. } => {
            let (twin, _, _) = crate::fidelity::lockstep_twin(cfg)
                .map_err(|e| MonteCarloError::Twin(e.to_string()))?;
            let mode = format!("the lock-step twin: {}", twin.plant.mode);
            (twin, mode)
        }
    };
    let noise = cfg
        .plant
        .noise
        .as_ref()
        .ok_or_else(|| MonteCarloError::NoNoise {
            config: cfg.path.display().to_string(),
        })?;
    let seed = opts.seed.unwrap_or(noise.seed);
    let p = cfg.plant.preset;
    let sampled = match (cfg.plant.n_law_states(), p.n_inputs()) {
        (4, 2) => realizations::<4, 2>(&cfg, opts.runs, jobs, seed, opts)?,
        (6, 2) => realizations::<6, 2>(&cfg, opts.runs, jobs, seed, opts)?,
        (4, 1) => realizations::<4, 1>(&cfg, opts.runs, jobs, seed, opts)?,
        (nx, nu) => {
            return Err(LaunchError::UnsupportedSizes {
                model: p.name(),
                nx,
                nu,
            }
            .into());
        }
    };
    let (sampled, wall, tripped) = sampled;
    let statistics = sampled.statistics()?;
    let mut report = MonteCarloReport {
        config: cfg.path.display().to_string(),
        model: p.name().to_string(),
        runs: opts.runs,
        jobs,
        seed,
        wall_time_s: wall.as_secs_f64(),
        per_run_s: wall.as_secs_f64() / opts.runs as f64 * jobs.min(opts.runs) as f64,
        tripped_runs: tripped,
        mode,
        out: None,
        run_dir: None,
        statistics,
    };
    if let Some(dir) = &opts.out {
        write(dir, &mut report)?;
    }
    Ok(report)
}

fn write(dir: &Path, report: &mut MonteCarloReport) -> Result<(), MonteCarloError> {
    let err = |path: &Path, e: &dyn std::fmt::Display| MonteCarloError::Write {
        path: path.display().to_string(),
        error: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| err(dir, &e))?;
    report.out = Some(dir.display().to_string());
    report.run_dir = report.out.clone();
    let png = dir.join("envelope.png");
    report
        .statistics
        .envelope_png(&png)
        .map_err(|e| err(&png, &e))?;
    let json = dir.join("montecarlo.json");
    let text = serde_json::to_string(report).map_err(|e| err(&json, &e))?;
    std::fs::write(&json, text + "\n").map_err(|e| err(&json, &e))?;
    Ok(())
}

/// The realizations, in index order, on their common instants; the wall time and the trips.
fn realizations<const NX: usize, const NU: usize>(
    cfg: &PairConfig,
    runs: usize,
    jobs: usize,
    seed: u64,
    opts: &MonteCarloOptions,
) -> Result<(Sampled, Duration, usize), MonteCarloError> {
    use rayon::prelude::*;
    let (ticker, table) = batch_ticker::<NX, NU>(cfg)?;
    let c = &cfg.controller;
    // The covariances of the estimate each tick uses, by period (LQG tables).
    let covariance = |period_ns: u64, k: u64| -> Option<&[f64]> {
        let t = table.as_ref()?;
        let p = t.periods.iter().find(|p| p.period_ns == period_ns)?;
        let e = p.estimator.as_ref()?;
        let k = (k as usize).min(p.horizon as usize - 1);
        e.covariance_at(k, NX)
    };
    let with_estimator = table
        .as_ref()
        .and_then(|t| t.periods.iter().find(|p| p.period_ns == c.period_ns.get()))
        .and_then(|p| p.estimator.as_ref())
        .is_some_and(|e| !e.covariance.is_empty());
    // Every tick of the motion and the hold after it, with room (the ticker's last index: an
    // unequally sampled table has more ticks than duration / period).
    let capacity =
        usize::try_from(ticker.k_final().max(c.motion_ticks)).unwrap_or(usize::MAX / 2) * 2 + 64;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .thread_name(|i| format!("montecarlo-{i}"))
        .build()
        .map_err(|e| MonteCarloError::Pool {
            jobs,
            error: e.to_string(),
        })?;
    let done = AtomicUsize::new(0);
    let started = Instant::now();
    let traces: Vec<Result<Vec<runtime::types::TraceRow>, MonteCarloError>> = pool.install(|| {
        (0..runs)
            .into_par_iter()
            .map(|i| {
                let r = one(cfg, &ticker, seed, i, capacity);
                let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                if let Some(p) = &opts.progress {
                    p(n);
                }
                r
            })
            .collect()
    });
    let wall = started.elapsed();
    let traces = traces.into_iter().collect::<Result<Vec<_>, _>>()?;

    // The instants: realization 0's rows of the motion and after it (none from an approach).
    let keep =
        |r: &runtime::types::TraceRow| matches!(r.phase, Phase::Run | Phase::Done | Phase::Tripped);
    let first: Vec<_> = traces[0].iter().filter(|r| keep(r)).collect();
    let t0_ns = first.first().map_or(0, |r| r.plant_time_ns);
    let t_s: Vec<f64> = first
        .iter()
        .map(|r| (r.plant_time_ns - t0_ns) as f64 * 1e-9)
        .collect();
    // The end of the motion: the sample at the table's final time t_f (the schedule holds
    // its final point after it), else the last row of the run.
    let end = table
        .as_ref()
        .and_then(|t| {
            first
                .iter()
                .position(|r| r.plant_time_ns - t0_ns + 1_000 >= t.header.t_final_ns)
        })
        .or_else(|| first.iter().rposition(|r| r.phase == Phase::Run))
        .unwrap_or(first.len().saturating_sub(1));
    let predictor_covariance = with_estimator.then(|| {
        first
            .iter()
            .flat_map(|r| {
                covariance(r.period_ns, r.k)
                    .map_or_else(|| vec![f64::NAN; NX * NX], <[f64]>::to_vec)
            })
            .collect()
    });
    let mut tripped = 0;
    let mut realizations = Vec::with_capacity(runs);
    for (index, rows) in traces.iter().enumerate() {
        let rows: Vec<_> = rows.iter().filter(|r| keep(r)).collect();
        tripped += usize::from(rows.iter().any(|r| r.phase == Phase::Tripped));
        if rows.len() != first.len()
            || rows
                .iter()
                .zip(&first)
                .any(|(a, b)| a.plant_time_ns - rows[0].plant_time_ns != b.plant_time_ns - t0_ns)
        {
            let last = rows
                .last()
                .map_or(0, |r| r.plant_time_ns - rows[0].plant_time_ns);
            return Err(MonteCarloError::Grid {
                index,
                ended: if rows.len() < first.len() {
                    "early"
                } else {
                    "late"
                },
                t_s: last as f64 * 1e-9,
            });
        }
        let mut tracking = Vec::with_capacity(rows.len() * NX);
        let mut estimation = Vec::with_capacity(if with_estimator { rows.len() * NX } else { 0 });
        for r in &rows {
            let truth = r.true_x.ok_or_else(|| MonteCarloError::Realization {
                index,
                seed,
                error: "the plant gave no true state".into(),
            })?;
            for (j, t) in truth.iter().enumerate().take(NX) {
                tracking.push(t - r.x_ref[j]);
                if with_estimator {
                    estimation.push(r.x[j] - t);
                }
            }
        }
        realizations.push(Realization {
            tracking_error: tracking,
            estimation_error: with_estimator.then_some(estimation),
        });
    }
    let (states, _) = report::run::axis_names(cfg.plant.preset.name(), NX, NU);
    Ok((
        Sampled {
            t_s,
            end,
            states,
            runs: realizations,
            predictor_covariance,
        },
        wall,
        tripped,
    ))
}

/// Realization `i`: the config's plant on stream `i` of `seed`, the ticker's copy, in process.
fn one<const NX: usize, const NU: usize>(
    cfg: &PairConfig,
    ticker: &Ticker<NX, NU>,
    seed: u64,
    i: usize,
    capacity: usize,
) -> Result<Vec<runtime::types::TraceRow>, MonteCarloError> {
    let fail = |e: &dyn std::fmt::Display| MonteCarloError::Realization {
        index: i,
        seed,
        error: e.to_string(),
    };
    let mut plant_cfg = cfg.plant.clone();
    if let Some(n) = plant_cfg.noise.as_mut() {
        n.seed = seed;
        n.stream = i as u64;
    }
    let mut plant = plant_sim::process::stepper(&plant_cfg).map_err(|e| fail(&e))?;
    let c = &cfg.controller;
    let settings = LoopSettings {
        instance: format!("montecarlo-{i}"),
        drive: Drive::Lockstep,
        bus_timeout: c.bus_timeout,
        rt: bus::rtsetup::RtRequest::default(),
        spin: Duration::ZERO,
        sample_wait: None,
        trace_capacity: capacity,
        trace_out: None,
        contact: contact_spec(cfg),
        live: Arc::new(runtime::telemetry::Live::default()),
        swaps: c.swaps.clone(),
        stay: false,
        sink: None,
    };
    let report = run_in_process(
        ticker.clone(),
        &mut InProcess(plant.as_mut()),
        &settings,
        &AtomicBool::new(false),
    )
    .map_err(|e| fail(&e))?;
    Ok(report.telemetry.rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::parse_pair;
    use crate::launch::{LaunchOptions, launch};

    /// The IBM 7535 regulated to a set point (no table to design) from a noisy start: 0.3 s of
    /// 10 ms periods, lock-step.
    const CFG: &str = r#"
[plant]
model = "ibm7535"
mode = "lockstep"
substeps = 5
x0 = [0.3, -0.2, 0.0, 0.0]

[plant.noise]
seed = 5
system_intensity = [[1e-4,0,0,0],[0,1e-4,0,0],[0,0,1e-2,0],[0,0,0,1e-2]]
x0_covariance = [[0.01,0,0,0],[0,0.01,0,0],[0,0,0.04,0],[0,0,0,0.04]]

[controller]
period = "10ms"
duration = "300ms"
u_max = [25.0, 9.0]

[controller.schedule]
kind = "setpoint"
x_ref = [0.0, 0.0, 0.0, 0.0]
u_ff = [0.0, 0.0]
gain = [[135.7, 34.71, 61.07, 15.62], [34.71, 13.08, 15.62, 5.885]]
"#;

    fn true_states(rows: &[runtime::types::TraceRow]) -> Vec<[f64; 4]> {
        rows.iter()
            .map(|r| {
                let t = r.true_x.unwrap();
                [t[0], t[1], t[2], t[3]]
            })
            .collect()
    }

    #[test]
    fn realization_0_of_the_config_s_seed_is_the_config_s_own_run_and_others_differ() {
        let cfg = parse_pair(Path::new("mc.toml"), CFG).unwrap();
        let (ticker, table) = batch_ticker::<4, 2>(&cfg).unwrap();
        assert!(table.is_none());
        let r0 = true_states(&one(&cfg, &ticker, 5, 0, 200).unwrap());
        assert_eq!(r0.len(), 31, "ticks 0..=30");
        // The start is drawn: not the configured x0.
        assert_ne!(r0[0], [0.3, -0.2, 0.0, 0.0]);
        assert_eq!(r0, true_states(&one(&cfg, &ticker, 5, 0, 200).unwrap()));
        assert_ne!(r0, true_states(&one(&cfg, &ticker, 5, 1, 200).unwrap()));
        assert_ne!(r0, true_states(&one(&cfg, &ticker, 6, 0, 200).unwrap()));

        // The config's own run, as `launch --in-process` makes it, is realization 0.
        let dir = std::env::temp_dir().join(format!("robotctl-mc-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("mc.toml");
        std::fs::write(&path, CFG).unwrap();
        let cfg = crate::config::load_pair(&path).unwrap();
        let dir = dir.join("run");
        let mut opts = LaunchOptions::scenario(format!("mc-{}", std::process::id()));
        opts.in_process = true;
        opts.out = Some(dir.clone());
        launch(&cfg, &opts).unwrap();
        let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
        let cols = [col("true1"), col("true2"), col("true3"), col("true4")];
        let launched: Vec<[f64; 4]> = lines
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                cols.map(|c| f[c].parse::<f64>().unwrap())
            })
            .collect();
        let _ = std::fs::remove_dir_all(dir.parent().unwrap());
        assert_eq!(launched.len(), r0.len());
        for (k, (a, b)) in launched.iter().zip(&r0).enumerate() {
            for j in 0..4 {
                // trace.csv prints the shortest representation that reads back exactly.
                assert_eq!(a[j], b[j], "tick {k} state {j}");
            }
        }
    }

    #[test]
    fn the_statistics_do_not_depend_on_the_jobs_and_the_start_has_sigma0() {
        let cfg = parse_pair(Path::new("mc.toml"), CFG).unwrap();
        let run_with = |jobs| {
            run(
                &cfg,
                &MonteCarloOptions {
                    runs: 400,
                    jobs: Some(jobs),
                    seed: None,
                    out: None,
                    progress: None,
                },
            )
            .unwrap()
        };
        let (one_job, two_jobs) = (run_with(1), run_with(2));
        assert_eq!(one_job.statistics, two_jobs.statistics);
        assert_eq!(
            (one_job.seed, one_job.runs, one_job.tripped_runs),
            (5, 400, 0)
        );
        let s = &one_job.statistics;
        assert!(s.estimation.is_none());
        assert_eq!(s.t_s.len(), 31);
        // At t = 0 the tracking error is the initial state's draw minus the set point: mean
        // x0, standard deviation sqrt(Sigma0). Sampling errors over 400 draws: the mean's
        // sd/20, the sd's about 3.5 %; bounds at four of those.
        for (j, (mean, sd)) in [(0.3, 0.1), (-0.2, 0.1), (0.0, 0.2), (0.0, 0.2)]
            .into_iter()
            .enumerate()
        {
            let e = &s.tracking_error[j];
            assert!(
                (e.mean[0] - mean).abs() < 4.0 * sd / 20.0,
                "{j}: {}",
                e.mean[0]
            );
            assert!((e.sd[0] / sd - 1.0).abs() < 0.14, "{j}: {}", e.sd[0]);
            assert!(e.p5[0] < e.p50[0] && e.p50[0] < e.p95[0]);
        }
        // Without a table the end is the run's last sample.
        let q1 = &s.tracking_error[0];
        assert_eq!(s.t_final_s, s.t_s[30]);
        assert_eq!((q1.at_end.mean, q1.at_end.sd), (q1.mean[30], q1.sd[30]));
    }
}
