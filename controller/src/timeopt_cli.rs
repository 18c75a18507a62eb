//! The `trajopt` and `bangbang` commands: clap arguments and JSON results, for the
//! `controller` binary to wire in.
//!
//! - `trajopt --model <preset> --x0 a,b,c,d --xf ... --intervals N [--bounds b1,b2]
//!   [--vmax v1,v2] [--substeps S] [--periods 70ms,... | --period 70ms] [--out FILE] --json`:
//!   control parameterization by the default strategy ([`design::timeopt::best`]: homotopy in
//!   N, starts from the bang-bang search's switch structures, the best feasible kept); JSON
//!   `{"t_final", "u", "terminal_error", "iterations", "seconds", "converged", "starts", ...}`
//!   (`iterations` and `seconds` of the whole strategy, `starts` its SQP runs).
//!   With `--periods` the minimum-time solution is re-planned on the common final time
//!   ([`super::reference`]) and that reference is what `--out` writes (and `"reference"`
//!   reports).
//!   With `--period T` (one period; not with `--periods`) the reference is planned on the grid
//!   of `T` itself ([`design::timeopt::grid`]): every interval one period, the fewest periods
//!   that reach the target, searched from the minimum-time solution (`--intervals`, then
//!   optional, its intervals, default 20); `--out` writes that plan and `"grid"` reports it
//!   (`{"period_s", "period_ns", "intervals", "t_final", "u", "terminal_error", ...,
//!   "minimum_time", "first_candidate", "attempts"}`). For a table of one period this is the
//!   realizable reference: its per-period input is the plan's own, where a `--periods`
//!   re-plan's intervals are not periods and a table holds their resampled mean.
//! - `bangbang --model <preset> --x0 ... --xf ... --initial-signs +,- --switches 1,2
//!   [--bounds ...] [--out FILE] --json`: bang-bang search and the Pontryagin test; JSON
//!   `{"t_final", "switch_times", "terminal_error", "pmp": {"costate0", "rank", "satisfied",
//!   "max_mismatch", ...}, ...}`.
//!
//! Bounds default to the preset's actuator bounds; the trajectory file's header carries the
//! preset's bounds (what the readers expect), its inputs stay within the bounds used.
//! Supported presets: the arms (`ibm7535`, `ibm7535-friction`, `arm-vertical`) and `xy-table`
//! (the linear motor's barrier impact is outside what the sensitivities handle).

mod init;
mod progress;

use anyhow::Context;
use clap::Args;
use design::timeopt::bangbang::{self, BangBangOptions, Pattern};
use design::timeopt::best::{self, BestOptions};
use design::timeopt::grid::{self, GridOptions, GridStart};
use design::timeopt::param::{ParamOptions, ParamSolution};
use design::timeopt::pmp::{self, PmpOptions};
use design::timeopt::reference;
use design::timeopt::{TimeOptError, Transfer};
use design::trajectory::{Trajectory, TrajectoryMeta};
use nalgebra::SVector;
use plant_model::config::{PlantConfig, Preset};
use plant_model::model::Dynamics;
use plant_model::presets::AnyModel;
use serde_json::{Value, json};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// `trajopt`: time-optimal piecewise-constant control (control parameterization).
#[derive(Debug, Clone, Args)]
pub struct TrajoptArgs {
    /// Model preset (ibm7535, ibm7535-friction, arm-vertical, xy-table).
    #[arg(long, value_name = "PRESET")]
    pub model: String,
    /// Initial state, comma-separated.
    #[arg(long, value_name = "X", allow_hyphen_values = true)]
    pub x0: String,
    /// Final state, comma-separated.
    #[arg(long, value_name = "X", allow_hyphen_values = true)]
    pub xf: String,
    /// Number of equal intervals N (with --period: of the minimum-time solve the search on the
    /// grid starts from, default 20).
    #[arg(long, value_name = "N", required_unless_present = "period_ns")]
    pub intervals: Option<usize>,
    /// Input bounds b_i (default: the preset's).
    #[arg(long, value_name = "B", allow_hyphen_values = true)]
    pub bounds: Option<String>,
    /// Scale the bounds by this factor (conservative bounds, e.g. 0.8).
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    pub bound_scale: f64,
    /// Joint-velocity bounds, one per velocity state.
    #[arg(long, value_name = "V", allow_hyphen_values = true)]
    pub vmax: Option<String>,
    /// Enforce the velocity bounds at every RK4 sub-step point (default: interval boundaries).
    #[arg(long)]
    pub vmax_every_substep: bool,
    /// RK4 sub-steps per interval.
    #[arg(long, value_name = "S", default_value_t = 10)]
    pub substeps: usize,
    /// Sampling periods the reference's final time must be a multiple of (e.g. 70ms,100ms).
    #[arg(long, value_name = "T,...", allow_hyphen_values = true)]
    pub periods: Option<String>,
    /// Write the reference trajectory file here.
    #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
    pub out: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Start from this input sequence instead of the default strategy (one run): a trajectory
    /// file (`--out` of trajopt or bangbang) or an earlier `trajopt --json` result.
    #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
    pub init: Option<PathBuf>,
    /// The most bang-bang structured starts at the final number of intervals.
    #[arg(long, value_name = "N", default_value_t = best::DEFAULT_STARTS)]
    pub starts: usize,
    /// The SQP iteration cap of the final run (the homotopy's rungs and the starts stop at
    /// 60, or at this cap if lower).
    #[arg(long, value_name = "N", default_value_t = DEFAULT_MAX_ITER)]
    pub max_iter: usize,
    /// Plan on the grid of this sampling period (e.g. 70ms): every interval one period, the
    /// fewest periods that reach the target (design::timeopt::grid). What `--out` writes for a
    /// table of this one period: its per-period input is then the plan's own (`--periods`
    /// re-plans the minimum-time intervals on a common final time, which are not periods).
    #[arg(long = "period", value_name = "T", conflicts_with = "periods", value_parser = parse_period)]
    pub period_ns: Option<u64>,
}

/// The default of `trajopt --max-iter` and `bangbang --max-iter`.
pub const DEFAULT_MAX_ITER: usize = 300;

/// A search's JSON result and, when it is not the converged optimum asked for, why: a
/// sentence for stderr, and the command exits 3 (the best feasible point is still the result,
/// and still written to `--out`).
#[derive(Debug)]
pub struct Outcome {
    pub value: Value,
    pub not_converged: Option<String>,
}

/// `bangbang`: bang-bang search and the Pontryagin test.
#[derive(Debug, Clone, Args)]
pub struct BangbangArgs {
    /// Model preset (ibm7535, ibm7535-friction, arm-vertical, xy-table).
    #[arg(long, value_name = "PRESET")]
    pub model: String,
    #[arg(long, value_name = "X", allow_hyphen_values = true)]
    pub x0: String,
    #[arg(long, value_name = "X", allow_hyphen_values = true)]
    pub xf: String,
    /// Initial sign of each input, `+` or `-` (comma-separated).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub initial_signs: String,
    /// Number of switches of each input (comma-separated).
    #[arg(long, value_name = "K")]
    pub switches: String,
    /// Input bounds b_i (default: the preset's).
    #[arg(long, value_name = "B", allow_hyphen_values = true)]
    pub bounds: Option<String>,
    /// Longest RK4 step (s).
    #[arg(long, value_name = "H", default_value_t = 1e-3)]
    pub max_step: f64,
    /// Starting switch times, `;` between inputs, `,` within (e.g. "0.5;0.1,0.6"), with
    /// --t-guess; default: the deterministic multi-start.
    #[arg(long, value_name = "T", allow_hyphen_values = true)]
    pub guess: Option<String>,
    /// Starting final time for --guess: seconds (`1.2`) or a duration (`1.2s`).
    #[arg(long, value_name = "T", value_parser = settings::parse_seconds)]
    pub t_guess: Option<f64>,
    /// Write the bang-bang trajectory file (on its RK4 grid) here.
    #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
    pub out: Option<PathBuf>,
    /// Write the Pontryagin test's switching functions here, CSV `t_s,sigma1..,u1..` on the
    /// RK4 grid (`sigma_i = lambda^T df/du_i`; [19] wants `u_i = -b_i sign(sigma_i)`).
    #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
    pub switching_out: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
    /// Start from the switch times and final time of an earlier `bangbang --json` result
    /// (instead of --guess and --t-guess, or the multi-start).
    #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
    pub init: Option<PathBuf>,
    /// The most starts of the multi-start (default: all 12).
    #[arg(long, value_name = "N")]
    pub starts: Option<usize>,
    /// The iteration cap of each Levenberg-Marquardt and SQP phase (default: 200 and 300).
    #[arg(long, value_name = "N")]
    pub max_iter: Option<usize>,
}

fn parse_list(what: &str, s: &str) -> anyhow::Result<Vec<f64>> {
    s.split(',')
        .map(|v| {
            let v = v.trim();
            let x: f64 = v
                .parse()
                .with_context(|| format!("{what}: {:?} is not a number", settings::clip(v)))?;
            anyhow::ensure!(x.is_finite(), "{what}: {v:?} is not finite");
            Ok(x)
        })
        .collect()
}

fn parse_signs(s: &str) -> anyhow::Result<Vec<f64>> {
    s.split(',')
        .map(|v| match v.trim() {
            "+" | "+1" | "1" => Ok(1.0),
            "-" | "-1" => Ok(-1.0),
            other => anyhow::bail!(
                "initial-signs: {:?} is neither + nor -",
                settings::clip(other)
            ),
        })
        .collect()
}

fn parse_periods(s: &str) -> anyhow::Result<Vec<u64>> {
    s.split(',')
        .map(|p| {
            let d = humantime::parse_duration(p.trim())
                .with_context(|| format!("periods: {:?} is not a duration", settings::clip(p)))?;
            u64::try_from(d.as_nanos()).context("periods: too long")
        })
        .collect()
}

/// `--period`: one positive duration, in ns.
fn parse_period(s: &str) -> Result<u64, String> {
    match parse_periods(s).map_err(|e| format!("{e:#}"))?[..] {
        [p] if p > 0 => Ok(p),
        [_] => Err("the period must be positive".into()),
        _ => Err("give one duration (several: --periods)".into()),
    }
}

fn vector<const N: usize>(what: &str, v: &[f64]) -> anyhow::Result<SVector<f64, N>> {
    anyhow::ensure!(
        v.len() == N,
        "{what}: {} values given, the model has {N}",
        v.len()
    );
    Ok(SVector::from_column_slice(v))
}

fn preset_and_meta(name: &str) -> anyhow::Result<(Preset, TrajectoryMeta)> {
    let preset: Preset = name.parse().map_err(|e: String| anyhow::anyhow!(e))?;
    let hash = plant_model::presets::dynamics_hash(&PlantConfig::preset_defaults(
        preset,
        vec![0.0; preset.n_states()],
    ));
    Ok((preset, TrajectoryMeta::for_preset(preset, hash)))
}

fn bounds_for(preset: Preset, given: Option<&str>, scale: f64) -> anyhow::Result<Vec<f64>> {
    anyhow::ensure!(
        scale.is_finite() && scale > 0.0,
        "bound-scale must be positive, is {scale}"
    );
    let b = match given {
        Some(s) => parse_list("bounds", s)?,
        None => preset.input_bounds(),
    };
    Ok(b.iter().map(|v| v * scale).collect())
}

fn rows<const N: usize>(v: &[SVector<f64, N>]) -> Vec<Vec<f64>> {
    v.iter().map(|x| x.iter().copied().collect()).collect()
}

fn trajopt_generic<const NX: usize, const NU: usize, D: Dynamics<NX, NU>>(
    model: &D,
    args: &TrajoptArgs,
    preset: Preset,
    bounds: &[f64],
    meta: TrajectoryMeta,
) -> anyhow::Result<Outcome> {
    let tr = Transfer {
        x0: vector::<NX>("x0", &parse_list("x0", &args.x0)?)?,
        xf: vector::<NX>("xf", &parse_list("xf", &args.xf)?)?,
        bounds: vector::<NU>("bounds", bounds)?,
    };
    anyhow::ensure!(args.max_iter >= 1, "max-iter must be at least 1");
    anyhow::ensure!(args.starts >= 1, "starts must be at least 1");
    let intervals = args.intervals.unwrap_or(GRID_START_INTERVALS);
    let init = args
        .init
        .as_deref()
        .map(|p| init::input_sequence::<NU>(p, preset, intervals))
        .transpose()?;
    let mut opt = ParamOptions {
        intervals,
        substeps: args.substeps,
        vmax: args
            .vmax
            .as_deref()
            .map(|s| parse_list("vmax", s))
            .transpose()?,
        vmax_every_substep: args.vmax_every_substep,
        ..ParamOptions::default()
    };
    opt.sqp.max_iterations = args.max_iter;
    let what = format!("trajopt ({} intervals)", opt.intervals);
    let result = progress::with_progress(&what, |meter| {
        let bo = BestOptions {
            param: ParamOptions {
                sqp: design::timeopt::sqp::SqpOptions { meter, ..opt.sqp },
                ..opt.clone()
            },
            max_starts: args.starts,
            ..BestOptions::default()
        };
        match &init {
            Some((u, tf)) => best::solve_from(model, &tr, &bo, u, *tf),
            None => best::solve_best(model, &tr, &bo),
        }
    });
    let best = match result {
        Ok(b) => b,
        Err(TimeOptError::NotConverged(why)) => {
            let value = json!({
                "converged": false,
                "stop": "infeasible",
                "error": why,
                "intervals": opt.intervals,
                "substeps": opt.substeps,
                "bounds": bounds,
            });
            return Ok(Outcome {
                value,
                not_converged: Some(format!(
                    "trajopt: no feasible point: {why}; x_f may be out of reach within the \
                     bounds{} on {} intervals (try more --intervals, or --init from a \
                     feasible control); nothing written",
                    if opt.vmax.is_some() {
                        " and velocity limits"
                    } else {
                        ""
                    },
                    opt.intervals
                )),
            });
        }
        Err(e) => return Err(e.into()),
    };
    let starts = best.attempts.len();
    let sol = best.solution;
    let mut out = json!({
        "t_final": sol.t_final_s,
        "u": rows(&sol.u),
        "terminal_error": sol.terminal_error,
        "terminal_error_rk4": sol.terminal_error_rk4,
        "terminal_error_adaptive": sol.terminal_error_adaptive,
        "iterations": sol.iterations,
        "seconds": sol.seconds,
        "converged": sol.converged,
        "stop": sol.stop.name(),
        "intervals": opt.intervals,
        "substeps": opt.substeps,
        "bounds": bounds,
        "max_velocity": sol.max_velocity,
        "starts": starts,
    });
    let mut not_converged = (!sol.converged).then(|| {
        format!(
            "trajopt: not converged: {} ({} iterations in all, SQP and bang-bang searches; \
             --max-iter {}); the best feasible point, t_f {:.6} s with terminal error {:.1e}, \
             is the result",
            sol.stop, sol.iterations, args.max_iter, sol.t_final_s, sol.terminal_error
        )
    });
    let sol = match args.period_ns {
        Some(p) => grid_reference(model, &tr, &opt, sol, p, &mut out)?,
        None => sol,
    };
    let chosen = match &args.periods {
        Some(p) => {
            let periods = parse_periods(p)?;
            let re = progress::with_progress("trajopt (re-planning)", |meter| {
                let o = ParamOptions {
                    sqp: design::timeopt::sqp::SqpOptions { meter, ..opt.sqp },
                    ..opt.clone()
                };
                reference::replan_for_periods(model, &tr, &sol, &o, &periods)
            })?;
            out["reference"] = json!({
                "t_final": re.t_final_s,
                "u": rows(&re.u),
                "terminal_error": re.terminal_error,
                "converged": re.converged,
                "stop": re.stop.name(),
                "periods_ns": periods,
            });
            re
        }
        None => sol,
    };
    if let Some(path) = &args.out {
        let t = reference::param_trajectory(&chosen, meta)?;
        write_trajectory(path, &t)?;
        out["out"] = json!(path.display().to_string());
        if let Some(n) = not_converged.as_mut() {
            n.push_str(&format!(", written to {}", path.display()));
        }
    }
    Ok(Outcome {
        value: out,
        not_converged,
    })
}

/// The minimum-time solve's intervals of `trajopt --period` without `--intervals`.
const GRID_START_INTERVALS: usize = 20;

/// `trajopt --period`: the plan on the grid of the period from the minimum-time solution `sol`
/// ([`grid::plan_on_grid_from`]), reported as `"grid"`; it is what `--out` writes.
fn grid_reference<const NX: usize, const NU: usize, D: Dynamics<NX, NU>>(
    model: &D,
    tr: &Transfer<NX, NU>,
    opt: &ParamOptions,
    sol: ParamSolution<NX, NU>,
    period_ns: u64,
    out: &mut Value,
) -> anyhow::Result<ParamSolution<NX, NU>> {
    // As the designs compute a period: the interval boundaries k T agree to the bit.
    let period_s = period_ns as f64 * 1e-9;
    let what = format!("trajopt (the grid of {} ms)", period_s * 1e3);
    let g = progress::with_progress(&what, |meter| {
        grid::plan_on_grid_from(
            model,
            tr,
            &sol,
            &GridOptions::new(
                period_s,
                BestOptions {
                    param: ParamOptions {
                        sqp: design::timeopt::sqp::SqpOptions { meter, ..opt.sqp },
                        ..opt.clone()
                    },
                    ..BestOptions::default()
                },
            ),
        )
    })?;
    let attempts: Vec<Value> = g
        .attempts
        .iter()
        .map(|a| {
            json!({
                "intervals": a.intervals,
                "start": match a.start {
                    GridStart::Stretched => "stretched",
                    GridStart::Default => "default",
                },
                "terminal_error_rk4": a.terminal_error_rk4,
                "iterations": a.iterations,
            })
        })
        .collect();
    let s = &g.solution;
    out["grid"] = json!({
        "period_s": g.period_s,
        "period_ns": period_ns,
        "intervals": g.intervals,
        "t_final": s.t_final_s,
        "u": rows(&s.u),
        "terminal_error": s.terminal_error,
        "terminal_error_rk4": s.terminal_error_rk4,
        "terminal_error_adaptive": s.terminal_error_adaptive,
        "converged": s.converged,
        "stop": s.stop.name(),
        "iterations": s.iterations,
        "seconds": s.seconds,
        "max_velocity": s.max_velocity,
        "minimum_time": g.minimum_time_s,
        "first_candidate": g.first_candidate,
        "attempts": attempts,
    });
    Ok(g.solution)
}

fn bangbang_generic<const NX: usize, const NU: usize, D: Dynamics<NX, NU>>(
    model: &D,
    args: &BangbangArgs,
    bounds: &[f64],
    meta: TrajectoryMeta,
) -> anyhow::Result<Outcome> {
    let tr = Transfer {
        x0: vector::<NX>("x0", &parse_list("x0", &args.x0)?)?,
        xf: vector::<NX>("xf", &parse_list("xf", &args.xf)?)?,
        bounds: vector::<NU>("bounds", bounds)?,
    };
    let signs = vector::<NU>("initial-signs", &parse_signs(&args.initial_signs)?)?;
    let counts = args
        .switches
        .split(',')
        .map(|s| {
            s.trim()
                .parse::<usize>()
                .with_context(|| format!("switches: {:?} is not a count", settings::clip(s)))
        })
        .collect::<anyhow::Result<Vec<usize>>>()?;
    anyhow::ensure!(
        counts.len() == NU,
        "switches: {} counts given, the model has {NU} inputs",
        counts.len()
    );
    let mut switches = [0usize; NU];
    switches.copy_from_slice(&counts);
    let pattern = Pattern {
        initial_signs: signs,
        switches,
    };
    let guess = match (&args.guess, args.t_guess) {
        _ if args.init.is_some() => {
            anyhow::ensure!(
                args.guess.is_none() && args.t_guess.is_none(),
                "--init and --guess/--t-guess are two ways to give the start: use one"
            );
            let path = args.init.as_deref().unwrap_or(Path::new(""));
            let (times, tf) = init::switch_times(path)?;
            anyhow::ensure!(
                times.len() == NU && times.iter().zip(switches).all(|(t, k)| t.len() == k),
                "{}: its switch times ({:?}) do not match --switches {}",
                path.display(),
                times.iter().map(Vec::len).collect::<Vec<_>>(),
                args.switches
            );
            Some((times, tf))
        }
        (Some(g), Some(tf)) => Some((
            g.split(';')
                .map(|s| {
                    if s.trim().is_empty() {
                        Ok(Vec::new())
                    } else {
                        parse_list("guess", s)
                    }
                })
                .collect::<anyhow::Result<Vec<_>>>()?,
            tf,
        )),
        (None, None) => None,
        _ => anyhow::bail!("--guess and --t-guess go together"),
    };
    let mut opt = BangBangOptions {
        max_step_s: args.max_step,
        guess,
        max_starts: args.starts.unwrap_or(usize::MAX),
        ..BangBangOptions::default()
    };
    anyhow::ensure!(opt.max_starts >= 1, "starts must be at least 1");
    if let Some(m) = args.max_iter {
        anyhow::ensure!(m >= 1, "max-iter must be at least 1");
        opt.max_iterations = m;
        opt.sqp.max_iterations = m;
    }
    let result = progress::with_progress("bangbang", |meter| {
        bangbang::solve(
            model,
            &tr,
            &pattern,
            &BangBangOptions {
                meter,
                ..opt.clone()
            },
        )
    });
    let sol = match result {
        Ok(s) => s,
        Err(TimeOptError::NotConverged(why)) => {
            return Ok(Outcome {
                value: json!({
                    "converged": false,
                    "stop": "infeasible",
                    "error": why,
                    "bounds": bounds,
                }),
                not_converged: Some(format!(
                    "bangbang: no transfer of this structure: {why}; try another --switches or \
                     --initial-signs, or a --guess; nothing written"
                )),
            });
        }
        Err(e) => return Err(e.into()),
    };
    let r = pmp::test(model, &tr, &sol, &PmpOptions::default())?;
    let mut out = json!({
        "t_final": sol.t_final_s,
        "switch_times": sol.switch_times,
        "terminal_error": sol.terminal_error,
        "terminal_error_rk4": sol.terminal_error_rk4,
        "terminal_error_adaptive": sol.terminal_error_adaptive,
        "iterations": sol.iterations,
        "seconds": sol.seconds,
        "converged": sol.converged,
        "stop": sol.stop.name(),
        "bounds": bounds,
        "pmp": {
            "costate0": r.costate0,
            "rank": r.rank,
            "rank_augmented": r.rank_augmented,
            "conditions": r.conditions,
            "singular_values": r.singular_values,
            "residual": r.residual,
            "underdetermined": r.underdetermined,
            "satisfied": r.satisfied,
            "max_mismatch": r.max_mismatch,
            "mismatch_time": r.mismatch_time_s,
            "mismatch_input": r.mismatch_input,
            "max_abs_hamiltonian": r.max_abs_hamiltonian,
            "extra_zero_crossings": r.extra_zero_crossings,
            "velocity_reversals": r.velocity_reversals,
        },
    });
    if let Some(path) = &args.switching_out {
        let mut csv = String::from("t_s");
        for i in 1..=NU {
            csv.push_str(&format!(",sigma{i}"));
        }
        for i in 1..=NU {
            csv.push_str(&format!(",u{i}"));
        }
        csv.push('\n');
        for (k, t) in r.t_s.iter().enumerate() {
            csv.push_str(&format!("{t}"));
            for s in &r.sigma {
                csv.push_str(&format!(",{}", s.get(k).copied().unwrap_or(f64::NAN)));
            }
            for u in sol.input_at(*t).iter() {
                csv.push_str(&format!(",{u}"));
            }
            csv.push('\n');
        }
        std::fs::write(path, csv).with_context(|| format!("cannot write {}", path.display()))?;
        out["switching_out"] = json!(path.display().to_string());
    }
    if let Some(path) = &args.out {
        let mut pv: Vec<f64> = sol.switch_times.iter().flatten().copied().collect();
        pv.push(sol.t_final_s);
        let sim = bangbang::simulate(
            model,
            &tr,
            &pattern,
            &nalgebra::DVector::from_vec(pv),
            sol.max_step_s,
            design::timeopt::Record::default(),
        );
        let t = reference::trajectory_from_grid(&sim.t_s, &sim.x, |k, _| sim.u[k], meta)?;
        write_trajectory(path, &t)?;
        out["out"] = json!(path.display().to_string());
    }
    let not_converged = (!sol.converged).then(|| {
        let mut m = format!(
            "bangbang: not converged: {} ({} iterations in all); the closest transfer of this \
             structure, t_f {:.6} s with terminal error {:.1e}, is the result",
            sol.stop, sol.iterations, sol.t_final_s, sol.terminal_error
        );
        if let Some(path) = &args.out {
            m.push_str(&format!(", written to {}", path.display()));
        }
        m
    });
    Ok(Outcome {
        value: out,
        not_converged,
    })
}

/// Run `trajopt` and return its JSON result (module text).
pub fn run_trajopt(args: &TrajoptArgs) -> anyhow::Result<Outcome> {
    let (preset, meta) = preset_and_meta(&args.model)?;
    let bounds = bounds_for(preset, args.bounds.as_deref(), args.bound_scale)?;
    match preset.model() {
        AnyModel::Arm(m) => trajopt_generic(&m, args, preset, &bounds, meta),
        AnyModel::XyTable(m) => trajopt_generic(&m, args, preset, &bounds, meta),
        _ => anyhow::bail!("trajopt: preset {} is not supported", preset.name()),
    }
}

/// Run `bangbang` (with the Pontryagin test) and return its JSON result (module text).
pub fn run_bangbang(args: &BangbangArgs) -> anyhow::Result<Outcome> {
    let (preset, meta) = preset_and_meta(&args.model)?;
    let bounds = bounds_for(preset, args.bounds.as_deref(), 1.0)?;
    match preset.model() {
        AnyModel::Arm(m) => bangbang_generic(&m, args, &bounds, meta),
        AnyModel::XyTable(m) => bangbang_generic(&m, args, &bounds, meta),
        _ => anyhow::bail!("bangbang: preset {} is not supported", preset.name()),
    }
}

/// Why a trajectory file was not written.
#[derive(Debug, thiserror::Error)]
pub enum WriteTrajectoryError {
    #[error("{file}: cannot write: {error}")]
    Write {
        file: PathBuf,
        error: std::io::Error,
    },
    #[error("{file}: not written: {reason}")]
    Refused { file: PathBuf, reason: String },
}

/// Validate a trajectory and write its file ([`Trajectory::to_csv`]) atomically: to a temporary
/// file in the same directory, synced, then renamed over `path` (readers see the old file or the
/// whole new one, never a part).
pub fn write_trajectory(path: &Path, t: &Trajectory) -> Result<(), WriteTrajectoryError> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    if let Err(e) = t.validate() {
        return Err(WriteTrajectoryError::Refused {
            file: path.to_path_buf(),
            reason: e.0,
        });
    }
    let Some(name) = path.file_name() else {
        return Err(WriteTrajectoryError::Refused {
            file: path.to_path_buf(),
            reason: "the path names no file".into(),
        });
    };
    let tmp = path.with_file_name(format!(
        ".{}.tmp-{}-{}",
        name.to_string_lossy(),
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let text = t.to_csv();
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(error) = written {
        // The write error is what matters; a leftover temporary file cannot be helped.
        let _ = std::fs::remove_file(&tmp);
        return Err(WriteTrajectoryError::Write {
            file: path.to_path_buf(),
            error,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use design::trajectory::quintic_point_to_point;
    use plant_model::arm::{ArmParams, TwoLinkArm};

    #[derive(Parser)]
    struct T {
        #[command(flatten)]
        a: TrajoptArgs,
    }
    #[derive(Parser)]
    struct B {
        #[command(flatten)]
        a: BangbangArgs,
    }

    #[test]
    fn arguments_parse_with_leading_dashes() {
        let t = T::try_parse_from([
            "t",
            "--model",
            "ibm7535",
            "--x0",
            "-0.1,0,0,0",
            "--xf",
            "0.5,-0.2,0,0",
            "--intervals",
            "8",
            "--bounds",
            "20,8",
            "--periods",
            "70ms,100ms",
            "--json",
        ])
        .unwrap();
        assert_eq!(t.a.intervals, Some(8));
        assert_eq!(
            parse_list("x0", &t.a.x0).unwrap(),
            vec![-0.1, 0.0, 0.0, 0.0]
        );
        assert_eq!(
            parse_periods(t.a.periods.as_deref().unwrap()).unwrap(),
            vec![70_000_000, 100_000_000]
        );
        let b = B::try_parse_from([
            "b",
            "--model",
            "ibm7535",
            "--x0",
            "0,0,0,0",
            "--xf",
            "0.975,0,0,0",
            "--initial-signs",
            "-,+",
            "--switches",
            "1,2",
        ])
        .unwrap();
        assert_eq!(parse_signs(&b.a.initial_signs).unwrap(), vec![-1.0, 1.0]);
        assert!(parse_signs("+,0").is_err());
        assert!(parse_list("x0", "1,nan").is_err());
        assert!(parse_list("x0", "1,a").is_err());
    }

    #[test]
    fn wrong_sizes_and_presets_are_errors_not_panics() {
        let mut t = T::try_parse_from([
            "t",
            "--model",
            "ibm7535",
            "--x0",
            "0,0,0",
            "--xf",
            "0.5,0,0,0",
            "--intervals",
            "4",
        ])
        .unwrap()
        .a;
        let e = run_trajopt(&t).unwrap_err().to_string();
        assert!(e.contains("x0: 3 values"), "{e}");
        t.model = "puma".into();
        assert!(run_trajopt(&t).is_err());
        t.model = "linear-motor".into();
        t.x0 = "0,0,0,0".into();
        assert!(
            run_trajopt(&t)
                .unwrap_err()
                .to_string()
                .contains("not supported")
        );
    }

    #[test]
    fn trajopt_json_and_file_round_trip() {
        let dir = std::env::temp_dir().join(format!("robotctl-trajopt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("arm.csv");
        let t = T::try_parse_from([
            "t",
            "--model",
            "ibm7535",
            "--x0",
            "0,0,0,0",
            "--xf",
            "0.3,-0.2,0,0",
            "--intervals",
            "6",
            "--substeps",
            "4",
            "--bound-scale",
            "0.5",
            "--periods",
            "100ms",
            "--out",
            file.to_str().unwrap(),
            "--json",
        ])
        .unwrap()
        .a;
        let v = run_trajopt(&t).unwrap().value;
        for key in ["t_final", "u", "terminal_error", "iterations", "seconds"] {
            assert!(v.get(key).is_some(), "missing {key}: {v}");
        }
        let u = v["u"].as_array().unwrap();
        assert_eq!(u.len(), 6);
        for row in u {
            for x in row.as_array().unwrap() {
                assert!(x.as_f64().unwrap().abs() <= 12.5 + 1e-12);
            }
        }
        let tf_ref = v["reference"]["t_final"].as_f64().unwrap();
        assert!(
            ((tf_ref * 10.0).round() - tf_ref * 10.0).abs() < 1e-9,
            "{tf_ref}"
        );
        let expect = design::trajectory::Expect::for_preset(
            Preset::Ibm7535,
            Some(plant_model::presets::dynamics_hash(
                &PlantConfig::preset_defaults(Preset::Ibm7535, vec![0.0; 4]),
            )),
        );
        let tr = design::trajectory::Trajectory::read_file(&file, &expect).unwrap();
        assert_eq!(*tr.t_s.last().unwrap(), tf_ref);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The arguments of the committed conservative reference (LQG chapter [38]-[39] with bounds
    /// of 0.8 of the actuators'), planned on the 70 ms grid of its tables, equivalent to
    /// `controller trajopt --model ibm7535 --x0 0,0,0,0 --xf 2.5,0,0,0 --intervals 25
    /// --substeps 10 --bound-scale 0.8 --period 70ms --out FILE --json`.
    fn conservative_args(out: &std::path::Path) -> TrajoptArgs {
        T::try_parse_from([
            "t",
            "--model",
            "ibm7535",
            "--x0",
            "0,0,0,0",
            "--xf",
            "2.5,0,0,0",
            "--intervals",
            "25",
            "--substeps",
            "10",
            "--bound-scale",
            "0.8",
            "--period",
            "70ms",
            "--out",
            out.to_str().unwrap_or_default(),
            "--json",
        ])
        .unwrap()
        .a
    }

    /// The arguments of the committed X-Y reference (tracker chapter (42): 5 A on both axes),
    /// planned on the 100 ms grid of its table with the plant's 200 RK4 steps per period,
    /// equivalent to `controller trajopt --model xy-table --x0 0,0,0,0 --xf 0.6,0.4,0,0
    /// --intervals 20 --bounds 5,5 --substeps 200 --period 100ms --out FILE --json`.
    fn xy_args(out: &std::path::Path) -> TrajoptArgs {
        T::try_parse_from([
            "t",
            "--model",
            "xy-table",
            "--x0",
            "0,0,0,0",
            "--xf",
            "0.6,0.4,0,0",
            "--intervals",
            "20",
            "--bounds",
            "5,5",
            "--substeps",
            "200",
            "--period",
            "100ms",
            "--out",
            out.to_str().unwrap_or_default(),
            "--json",
        ])
        .unwrap()
        .a
    }

    fn committed(name: &str) -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs/trajectories")
            .join(name)
    }

    const IBM_REFERENCE: &str = "ibm7535-2.5rad-conservative.csv";
    const XY_REFERENCE: &str = "xy-0.6-0.4m-5A.csv";

    #[test]
    #[ignore = "writes configs/trajectories/ibm7535-2.5rad-conservative.csv"]
    fn write_conservative_reference() {
        let v = run_trajopt(&conservative_args(&committed(IBM_REFERENCE)))
            .unwrap()
            .value;
        bus::outln!("{v}");
    }

    #[test]
    #[ignore = "writes configs/trajectories/xy-0.6-0.4m-5A.csv"]
    fn write_xy_reference() {
        let v = run_trajopt(&xy_args(&committed(XY_REFERENCE)))
            .unwrap()
            .value;
        bus::outln!("{v}");
    }

    /// A committed reference read back: on the grid of `period_s` (`intervals` periods, each
    /// `substeps` rows from exactly `k T`, one input per period), within `bounds`, and its
    /// input driving the model to `xf` (adaptive re-simulation) within `tol`.
    fn check_committed<const NX: usize, const NU: usize, D: Dynamics<NX, NU>>(
        model: &D,
        preset: Preset,
        name: &str,
        (period_s, intervals, substeps): (f64, usize, usize),
        bounds: [f64; NU],
        xf: SVector<f64, NX>,
        tol: f64,
    ) {
        let expect = design::trajectory::Expect::for_preset(
            preset,
            Some(plant_model::presets::dynamics_hash(
                &PlantConfig::preset_defaults(preset, vec![0.0; NX]),
            )),
        );
        let tr = design::trajectory::Trajectory::read_file(&committed(name), &expect).unwrap();
        assert_eq!(tr.t_s.len(), intervals * substeps + 1, "{name}");
        assert_eq!(
            *tr.t_s.last().unwrap(),
            intervals as f64 * period_s,
            "{name}"
        );
        for k in 0..intervals {
            assert_eq!(
                tr.t_s[k * substeps],
                k as f64 * period_s,
                "{name}: period {k}"
            );
            for j in 1..substeps {
                assert_eq!(
                    tr.u[k * substeps + j],
                    tr.u[k * substeps],
                    "{name}: {k}, {j}"
                );
            }
        }
        for u in &tr.u {
            for (v, b) in u.iter().zip(bounds) {
                assert!(v.abs() <= b + 1e-12, "{name}: {u:?}");
            }
        }
        let last = SVector::<f64, NX>::from_column_slice(tr.x.last().unwrap());
        assert!((last - xf).norm() < 1e-7, "{name}: final state {last}");
        let pieces: Vec<(SVector<f64, NU>, f64)> = (0..intervals)
            .map(|k| (SVector::from_column_slice(&tr.u[k * substeps]), period_s))
            .collect();
        let x = reference::resimulate_adaptive(model, &SVector::zeros(), &pieces).unwrap();
        assert!((x - xf).norm() < tol, "{name}: {x}");
    }

    /// 23 periods of 70 ms: the fewest that reach (2.5, 0) rad with (20, 7.2) N m
    /// (`design::timeopt::grid`); exact to 5e-7 (RK4 with 7 ms steps against the adaptive
    /// integrator).
    #[test]
    fn the_committed_conservative_reference_is_on_the_70_ms_grid_and_reaches_its_target() {
        check_committed(
            &TwoLinkArm::new(ArmParams::IBM7535),
            Preset::Ibm7535,
            IBM_REFERENCE,
            (0.07, 23, 10),
            [0.8 * 25.0, 0.8 * 9.0],
            nalgebra::Vector4::new(2.5, 0.0, 0.0, 0.0),
            1e-6,
        );
    }

    /// 8 periods of 100 ms; the adaptive integrator differs from the plan's RK4 by 1e-4 m (the
    /// table's Coulomb friction as the axes come to rest).
    #[test]
    fn the_committed_xy_reference_is_on_the_100_ms_grid_and_reaches_its_target() {
        check_committed(
            &plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE),
            Preset::XyTable,
            XY_REFERENCE,
            (0.1, 8, 200),
            [5.0, 5.0],
            nalgebra::Vector4::new(0.6, 0.4, 0.0, 0.0),
            2e-4,
        );
    }

    /// The reference of the thesis' Figs. 3.6 and 3.10 (the less conservative bound (44), 8 A),
    /// `controller trajopt --model xy-table --x0 0,0,0,0 --xf 0.6,0.4,0,0 --intervals 20
    /// --bounds 8,8 --substeps 200 --period 100ms`: 6 periods of 100 ms; the adaptive
    /// integrator differs from the plan's RK4 by 1.2e-4 m.
    #[test]
    fn the_committed_8_a_xy_reference_is_on_the_100_ms_grid_and_reaches_its_target() {
        check_committed(
            &plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE),
            Preset::XyTable,
            "xy-0.6-0.4m-8A.csv",
            (0.1, 6, 200),
            [8.0, 8.0],
            nalgebra::Vector4::new(0.6, 0.4, 0.0, 0.0),
            2e-4,
        );
    }

    #[test]
    fn trajopt_period_plans_on_the_grid_and_reports_it() {
        let dir = temp_dir("grid");
        let file = dir.join("arm.csv");
        let args = |extra: &[&str]| {
            let mut a = vec![
                "t",
                "--model",
                "ibm7535",
                "--x0",
                "0,0,0,0",
                "--xf",
                "0.3,-0.2,0,0",
                "--substeps",
                "4",
                "--bound-scale",
                "0.5",
                "--out",
                file.to_str().unwrap(),
                "--json",
            ];
            a.extend_from_slice(extra);
            T::try_parse_from(a)
        };
        // --intervals is required without --period, optional with it; --period and --periods
        // do not go together.
        assert!(args(&[]).is_err());
        assert!(args(&["--intervals", "6", "--period", "70ms", "--periods", "70ms"]).is_err());
        let two = args(&["--period", "70ms,100ms"]).err().unwrap().to_string();
        assert!(two.contains("give one duration"), "{two}");
        let zero = args(&["--period", "0s"]).err().unwrap().to_string();
        assert!(zero.contains("must be positive"), "{zero}");
        let a = args(&["--intervals", "6", "--period", "100ms"]).unwrap().a;
        let v = run_trajopt(&a).unwrap().value;
        let g = &v["grid"];
        let n = g["intervals"].as_u64().unwrap() as usize;
        let tf_min = v["t_final"].as_f64().unwrap();
        assert_eq!(v["intervals"], 6, "the minimum-time solve's: {v}");
        assert_eq!(g["period_s"], 0.1);
        assert_eq!(g["period_ns"], 100_000_000);
        assert_eq!(g["minimum_time"].as_f64().unwrap(), tf_min);
        assert_eq!(
            g["first_candidate"].as_u64().unwrap() as usize,
            design::timeopt::grid::first_candidate(tf_min, 0.1)
        );
        assert!(n >= g["first_candidate"].as_u64().unwrap() as usize, "{g}");
        assert_eq!(g["t_final"].as_f64().unwrap(), n as f64 * 0.1);
        assert_eq!(g["u"].as_array().unwrap().len(), n);
        assert!(g["terminal_error_rk4"].as_f64().unwrap() <= 1e-8, "{g}");
        let last = g["attempts"].as_array().unwrap().last().unwrap().clone();
        assert_eq!(last["intervals"].as_u64().unwrap() as usize, n, "{g}");
        // The file is the grid plan: each period's rows carry the plan's input of that period.
        let expect = design::trajectory::Expect::for_preset(
            Preset::Ibm7535,
            Some(plant_model::presets::dynamics_hash(
                &PlantConfig::preset_defaults(Preset::Ibm7535, vec![0.0; 4]),
            )),
        );
        let tr = Trajectory::read_file(&file, &expect).unwrap();
        assert_eq!(tr.t_s.len(), 4 * n + 1);
        for k in 0..n {
            assert_eq!(tr.t_s[4 * k], k as f64 * 0.1);
            let u: Vec<f64> = g["u"][k]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert_eq!(tr.u[4 * k], u, "period {k}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn xy_meta() -> TrajectoryMeta {
        TrajectoryMeta {
            model: "xy-table".into(),
            model_hash: "0123abcd".into(),
            bounds: vec![10.0, 10.0],
        }
    }

    fn xy_expect() -> design::trajectory::Expect {
        design::trajectory::Expect {
            model: Some("xy-table".into()),
            model_hash: Some("0123abcd".into()),
            n_states: 4,
            n_inputs: 2,
            bounds: Some(vec![10.0, 10.0]),
        }
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "controller-trajectory-{}-{name}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn files_round_trip_and_write_atomically() {
        let dir = temp_dir("files");
        let path = dir.join("ref.csv");
        let mut tr = quintic_point_to_point(&[0.0, 0.0], &[0.6, 0.3], 1.2, 0.01);
        tr.meta = xy_meta();
        write_trajectory(&path, &tr).unwrap();
        // Overwrite in place.
        let tr2 = tr.time_scaled(1.8);
        write_trajectory(&path, &tr2).unwrap();
        let back = Trajectory::read_file(&path, &xy_expect()).unwrap();
        assert_eq!(back, tr2);
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(
            names,
            vec![std::ffi::OsString::from("ref.csv")],
            "no temporary file left"
        );
        let missing = Trajectory::read_file(&dir.join("none.csv"), &xy_expect()).unwrap_err();
        assert!(
            missing.to_string().contains("none.csv: cannot read"),
            "{missing}"
        );
        // A write into a missing directory fails and names the file.
        let nowhere = dir.join("no-such-dir").join("ref.csv");
        let e = write_trajectory(&nowhere, &tr).unwrap_err();
        assert!(e.to_string().contains("ref.csv: cannot write"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn write_file_refuses_what_cannot_be_read_back() {
        let dir = temp_dir("refuse");
        let path = dir.join("ref.csv");
        // A fresh quintic has no model yet.
        let tr = quintic_point_to_point(&[0.0, 0.0], &[0.6, 0.3], 1.2, 0.01);
        let e = write_trajectory(&path, &tr).unwrap_err();
        assert!(
            e.to_string().contains("ref.csv: not written: model name"),
            "{e}"
        );
        let mut tr = tr;
        tr.meta = xy_meta();
        tr.u[3][1] = 11.0;
        let e = write_trajectory(&path, &tr).unwrap_err();
        assert!(
            e.to_string()
                .contains("sample 3: u2 = 11 is beyond the bound 10"),
            "{e}"
        );
        tr.u[3][1] = 0.0;
        tr.t_s[5] = tr.t_s[4];
        let e = write_trajectory(&path, &tr).unwrap_err();
        assert!(e.to_string().contains("sample 5"), "{e}");
        assert!(!path.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
