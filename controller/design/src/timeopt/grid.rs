//! A time-optimal reference planned on the sampling grid itself (issue 22, item 4): every
//! interval of the control parameterization is exactly one sampling period `T`, and the number
//! of intervals `N` is the smallest for which the target is reachable, so the input a gain table
//! holds per period *is* the plan's input, not a resampled one.
//!
//! Why: a minimum-time plan on `N'` intervals of `t_f* / N'` re-planned on a common final time
//! ([`super::reference::replan_for_periods`]) keeps its `N'` intervals, which are not periods; a
//! table's per-period input (the plan's mean over each period) is then a resampled plan and
//! drives the model elsewhere (the IBM 7535 LQG reference: 25 intervals of 64.4 ms averaged onto
//! 23 periods of 70 ms ends at (2.484, -0.035) rad instead of (2.5, 0)).
//!
//! # The search ([`plan_on_grid`])
//!
//! 1. The minimum-time solution of the free-final-time problem by the default strategy
//!    ([`super::best::solve_best`], at the caller's `N'`): its `t_f*`.
//! 2. The first candidate `N_0 = ceil(t_f* / T)` (less `1e-9` before the ceiling, so a `t_f*` on
//!    the grid up to rounding is its own candidate): no control on `N_0 - 1` periods can be
//!    faster than the minimum time.
//! 3. For `N = N_0, N_0 + 1, ...` the fixed-final-time problem with `N` intervals of `T`
//!    (`t_f = N T`, [`ParamOptions::fixed_t_final_s`]): from the minimum-time input stretched onto
//!    the `N` intervals (overlap averages, [`super::best::resample`]), then from the default
//!    rest-to-rest guess. The first `N` whose solution reaches the target within the tolerance on
//!    the RK4 map (and within the bounds, which the parameterization enforces) is the answer.
//!    At most `max_extra_intervals` above `N_0` are tried; then [`GridError::NotReached`] says
//!    which were and how close each came.
//!
//! For a rest-to-rest transfer whose target is held by a zero input (the horizontal IBM 7535,
//! the X-Y table), reachability is monotone in `N` (a reaching control followed by a zero
//! interval reaches too), so the first `N` reached is the smallest there is, given that the
//! fixed-final-time solve finds a reaching control where one exists (the double integrator's
//! case in the tests is checked against the exact answer).
//!
//! The solution's sub-step grid is set to `k T + j T / S` (the interval boundaries exactly `k T`
//! as the designs compute them, `k as f64 * T`), so that a design averaging the file's input
//! over `[k T, (k + 1) T)` finds the plan's `u_k` alone.

use crate::timeopt::best::{self, BestOptions};
use crate::timeopt::param::{self, InitialGuess, ParamOptions, ParamSolution};
use crate::timeopt::{TimeOptError, Transfer};
use plant_model::model::Dynamics;
use std::time::Instant;

/// The terminal error on the RK4 map (state units, Euclidean) a grid plan must reach by default.
pub const GRID_TOLERANCE: f64 = 1e-8;

/// The numbers of intervals above the first candidate [`plan_on_grid`] tries by default.
pub const GRID_MAX_EXTRA_INTERVALS: usize = 8;

/// Options of [`plan_on_grid`].
#[derive(Debug, Clone, PartialEq)]
pub struct GridOptions {
    /// The sampling period `T` (s): every interval of the plan.
    pub period_s: f64,
    /// The minimum-time problem the search starts from (`best.param.intervals` its `N'`, its
    /// sub-steps and velocity bounds those of every grid problem too; `fixed_t_final_s` must be
    /// `None`).
    pub best: BestOptions,
    /// How many numbers of intervals above the first candidate are tried.
    pub max_extra_intervals: usize,
    /// The largest `|x(N T) - x_f|` of the RK4 map that counts as reaching the target.
    pub tolerance: f64,
}

impl GridOptions {
    /// The defaults for `period_s` and the minimum-time problem `best`.
    pub fn new(period_s: f64, best: BestOptions) -> Self {
        Self {
            period_s,
            best,
            max_extra_intervals: GRID_MAX_EXTRA_INTERVALS,
            tolerance: GRID_TOLERANCE,
        }
    }
}

/// Where one fixed-final-time solve of the search started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GridStart {
    /// The minimum-time input stretched onto the grid's intervals.
    Stretched,
    /// The default rest-to-rest guess ([`param::default_guess`]).
    Default,
}

/// One fixed-final-time solve of the search.
#[derive(Debug, Clone, PartialEq)]
pub struct GridAttempt {
    pub intervals: usize,
    pub start: GridStart,
    /// `|x(N T) - x_f|` of the RK4 map where the solve ended feasible (`None`: it found no
    /// control within its feasibility test).
    pub terminal_error_rk4: Option<f64>,
    pub iterations: usize,
}

/// The plan on the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct GridSolution<const NX: usize, const NU: usize> {
    /// The plan: `intervals` intervals of exactly `period_s`, `t_final_s = intervals T`.
    pub solution: ParamSolution<NX, NU>,
    pub intervals: usize,
    pub period_s: f64,
    /// The minimum time `t_f*` the search started from, and its number of intervals `N'`.
    pub minimum_time_s: f64,
    pub minimum_time_intervals: usize,
    /// The first candidate `N_0 = ceil(t_f* / T)`.
    pub first_candidate: usize,
    /// Every fixed-final-time solve, in order.
    pub attempts: Vec<GridAttempt>,
}

/// Why there is no plan on the grid.
#[derive(Debug, thiserror::Error)]
pub enum GridError {
    #[error(transparent)]
    TimeOpt(#[from] TimeOptError),
    #[error("the sampling period must be positive and finite, is {0} s")]
    Period(f64),
    #[error(
        "no plan on the grid of {period_s} s: the minimum time is {minimum_time_s} s, and \
         {first} to {last} intervals of one period each do not reach the target within \
         {tolerance:e} ({closest})"
    )]
    NotReached {
        period_s: f64,
        minimum_time_s: f64,
        first: usize,
        last: usize,
        tolerance: f64,
        /// Each number of intervals and its closest terminal error, or that none was feasible.
        closest: String,
    },
}

/// The first candidate `ceil(t_f* / T)` (at least 1; a `t_f*` within `1e-9` periods of a
/// multiple is that multiple).
pub fn first_candidate(minimum_time_s: f64, period_s: f64) -> usize {
    ((minimum_time_s / period_s - 1e-9).ceil()).max(1.0) as usize
}

/// Plan `tr` on the grid of `opt.period_s` (module text): the minimum time by
/// [`best::solve_best`] with `opt.best`, then [`plan_on_grid_from`] it.
pub fn plan_on_grid<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    opt: &GridOptions,
) -> Result<GridSolution<NX, NU>, GridError> {
    check_options(opt)?;
    let fastest = best::solve_best(model, tr, &opt.best)?.solution;
    plan_on_grid_from(model, tr, &fastest, opt)
}

fn check_options(opt: &GridOptions) -> Result<(), GridError> {
    let t = opt.period_s;
    if !(t.is_finite() && t > 0.0) {
        return Err(GridError::Period(t));
    }
    if !(opt.tolerance.is_finite() && opt.tolerance > 0.0) {
        return Err(TimeOptError::Invalid(format!(
            "the grid tolerance must be positive, is {}",
            opt.tolerance
        ))
        .into());
    }
    Ok(())
}

/// Steps 2 and 3 of the search (module text) from a minimum-time solution `fastest` of `tr`
/// (free final time, e.g. `trajopt`'s): every grid problem with the sub-steps, velocity bounds
/// and SQP options of `opt.best.param`. The solution's `iterations` count the search's and
/// `fastest`'s; its `seconds` the search's.
pub fn plan_on_grid_from<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    fastest: &ParamSolution<NX, NU>,
    opt: &GridOptions,
) -> Result<GridSolution<NX, NU>, GridError> {
    let start = Instant::now();
    check_options(opt)?;
    let t = opt.period_s;
    let n0 = first_candidate(fastest.t_final_s, t);
    let last = n0.saturating_add(opt.max_extra_intervals);
    let mut attempts = Vec::new();
    let mut iterations = fastest.iterations;
    for n in n0..=last {
        let tf = n as f64 * t;
        let fixed = ParamOptions {
            intervals: n,
            fixed_t_final_s: Some(tf),
            ..opt.best.param.clone()
        };
        // Refuses N beyond the parameterization's limits before anything is solved.
        param::check(model, tr, &fixed)?;
        for start_kind in [GridStart::Stretched, GridStart::Default] {
            let guess = match start_kind {
                GridStart::Stretched => InitialGuess::Controls {
                    u: best::resample(&fastest.u, n),
                    t_final_s: tf,
                },
                GridStart::Default => InitialGuess::Default,
            };
            let (error, its, reached) = match param::solve(model, tr, &fixed, &guess) {
                Ok(s) => {
                    let ok = s.terminal_error_rk4 <= opt.tolerance;
                    (Some(s.terminal_error_rk4), s.iterations, ok.then_some(s))
                }
                Err(TimeOptError::NotConverged(_) | TimeOptError::Qp(_)) => (None, 0, None),
                Err(e) => return Err(e.into()),
            };
            iterations += its;
            attempts.push(GridAttempt {
                intervals: n,
                start: start_kind,
                terminal_error_rk4: error,
                iterations: its,
            });
            if let Some(mut s) = reached {
                on_grid(&mut s, n, t);
                s.iterations = iterations;
                s.seconds = start.elapsed().as_secs_f64();
                return Ok(GridSolution {
                    solution: s,
                    intervals: n,
                    period_s: t,
                    minimum_time_s: fastest.t_final_s,
                    minimum_time_intervals: fastest.u.len(),
                    first_candidate: n0,
                    attempts,
                });
            }
        }
    }
    Err(GridError::NotReached {
        period_s: t,
        minimum_time_s: fastest.t_final_s,
        first: n0,
        last,
        tolerance: opt.tolerance,
        closest: closest(&attempts),
    })
}

/// The sub-step grid of a solution on `n` intervals of `t`: `k t + j t / S`, the last point
/// exactly `n t` (module text).
fn on_grid<const NX: usize, const NU: usize>(s: &mut ParamSolution<NX, NU>, n: usize, t: f64) {
    let steps = s.substeps.max(1);
    let h = t / steps as f64;
    for (i, ti) in s.t_grid_s.iter_mut().enumerate() {
        let (k, j) = (i / steps, i % steps);
        *ti = k as f64 * t + j as f64 * h;
    }
    s.t_final_s = n as f64 * t;
}

/// "N: error" of the best feasible end per number of intervals, or "N: infeasible".
fn closest(attempts: &[GridAttempt]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut ns: Vec<usize> = attempts.iter().map(|a| a.intervals).collect();
    ns.dedup();
    for n in ns {
        let best = attempts
            .iter()
            .filter(|a| a.intervals == n)
            .filter_map(|a| a.terminal_error_rk4)
            .fold(None, |m: Option<f64>, e| Some(m.map_or(e, |m| m.min(e))));
        out.push(match best {
            Some(e) => format!("{n}: {e:.1e}"),
            None => format!("{n}: infeasible"),
        });
    }
    out.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::timeopt::testmodels::DoubleIntegrator;
    use nalgebra::{Vector1, Vector2, Vector4};
    use plant_model::arm::{ArmParams, TwoLinkArm};

    fn best_opt(intervals: usize, substeps: usize) -> BestOptions {
        BestOptions {
            param: ParamOptions {
                intervals,
                substeps,
                ..ParamOptions::default()
            },
            ..BestOptions::default()
        }
    }

    /// The double integrator `q'' = u`, `|u| <= b`, rest at 0 to rest at `d`, on intervals of
    /// `T`: with `v_N = T sum u_k = 0` and `q_N = T^2 sum (N - k - 1/2) u_k`, the farthest
    /// reach is `b T^2 N^2 / 4` for an even `N` (`+b` then `-b`) and `b T^2 (N^2 - 1) / 4` for
    /// an odd one (the middle interval 0): the smallest `N` is the first with `d` within it.
    fn smallest_n_by_hand(d: f64, b: f64, t: f64) -> usize {
        (1..)
            .find(|&n: &usize| {
                let n2 = (n * n) as f64;
                let reach = if n % 2 == 0 {
                    n2 / 4.0
                } else {
                    (n2 - 1.0) / 4.0
                };
                b * t * t * reach >= d
            })
            .unwrap()
    }

    #[test]
    fn the_double_integrator_gets_the_smallest_number_of_periods_computed_by_hand() {
        // (d, b, T, N by hand, N_0 = ceil(2 sqrt(d / b) / T)):
        // - d = 0.125, b = 2, T = 0.1: minimum time 0.5 s = 5 periods, but 5 periods reach
        //   only 2 x 0.01 x 6 = 0.12 < 0.125 (the odd N's idle middle interval): N = 6;
        // - d = 1, b = 2, T = 0.1: minimum time 1.41421 s, N_0 = 15 reaches 1.12 >= 1: N = 15.
        for (d, b, t, want, n0) in [(0.125, 2.0, 0.1, 6, 5), (1.0, 2.0, 0.1, 15, 15)] {
            assert_eq!(smallest_n_by_hand(d, b, t), want);
            let tr = Transfer {
                x0: Vector2::zeros(),
                xf: Vector2::new(d, 0.0),
                bounds: Vector1::new(b),
            };
            let g = plan_on_grid(
                &DoubleIntegrator,
                &tr,
                &GridOptions::new(t, best_opt(10, 4)),
            )
            .unwrap();
            assert!(
                (g.minimum_time_s - 2.0 * (d / b).sqrt()).abs() < 1e-6,
                "{}",
                g.minimum_time_s
            );
            assert_eq!(g.first_candidate, n0, "d = {d}");
            assert_eq!(g.intervals, want, "d = {d}: {:?}", g.attempts);
            let s = &g.solution;
            assert_eq!(s.u.len(), want);
            assert_eq!(s.t_final_s, want as f64 * t);
            assert!(s.terminal_error_rk4 <= GRID_TOLERANCE, "{s:?}");
            assert!(s.u.iter().all(|u| u[0].abs() <= b));
            // Every interval one period: the boundaries of the sub-step grid at k T exactly.
            for k in 0..=want {
                assert_eq!(s.t_grid_s[k * 4], k as f64 * t);
            }
            // Every candidate below the answer was tried and found infeasible.
            for a in &g.attempts {
                assert!(a.intervals >= n0 && a.intervals <= want, "{a:?}");
                if a.intervals < want {
                    assert!(
                        a.terminal_error_rk4.is_none_or(|e| e > GRID_TOLERANCE),
                        "{a:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_target_out_of_reach_of_the_extra_periods_is_a_typed_error() {
        let tr = Transfer {
            x0: Vector2::zeros(),
            xf: Vector2::new(0.125, 0.0),
            bounds: Vector1::new(2.0),
        };
        // N_0 = 5 is infeasible (above) and no extra period is allowed.
        let opt = GridOptions {
            max_extra_intervals: 0,
            ..GridOptions::new(0.1, best_opt(10, 4))
        };
        let e = plan_on_grid(&DoubleIntegrator, &tr, &opt).unwrap_err();
        assert!(
            matches!(
                e,
                GridError::NotReached {
                    first: 5,
                    last: 5,
                    ..
                }
            ),
            "{e:?}"
        );
        let m = e.to_string();
        assert!(m.contains("0.1 s") && m.contains("5 to 5 intervals"), "{m}");
        let e = plan_on_grid(
            &DoubleIntegrator,
            &tr,
            &GridOptions::new(0.0, best_opt(10, 4)),
        )
        .unwrap_err();
        assert!(matches!(e, GridError::Period(_)), "{e:?}");
    }

    /// The LQG scenario's reference (LQG chapter [38]-[39]): the IBM 7535 from rest at 0 to
    /// rest at (2.5, 0) rad with 0.8 of the actuators' bounds (20, 7.2) N m, 10 RK4 sub-steps
    /// per 70 ms period. The minimum time on 25 free intervals is 1.5710 s (22.44 periods), so
    /// the first candidate is 23 periods (1.61 s), and it is reached (terminal error 7e-14). 22
    /// periods (1.54 s) do not: the minimum time of the 22-interval problem itself is above
    /// 1.54 s, and the fixed-final-time problem at 1.54 s finds no control from either start.
    /// Release about 4 s; debug a few minutes.
    #[test]
    #[cfg_attr(debug_assertions, ignore = "slow in debug; run in release")]
    fn the_ibm7535_lqg_reference_needs_23_periods_of_70_ms() {
        let arm = TwoLinkArm::new(ArmParams::IBM7535);
        let tr = Transfer {
            x0: Vector4::zeros(),
            xf: Vector4::new(2.5, 0.0, 0.0, 0.0),
            bounds: Vector2::new(0.8 * 25.0, 0.8 * 9.0),
        };
        let opt = GridOptions::new(0.07, best_opt(25, 10));
        let g = plan_on_grid(&arm, &tr, &opt).unwrap();
        eprintln!(
            "t_f* {} s on {} intervals, N_0 {}, N {}, attempts {:?}",
            g.minimum_time_s, g.minimum_time_intervals, g.first_candidate, g.intervals, g.attempts
        );
        assert_eq!(g.intervals, 23, "{:?}", g.attempts);
        let s = &g.solution;
        assert_eq!(s.t_final_s, 23.0 * 0.07);
        assert!(s.terminal_error_rk4 <= GRID_TOLERANCE);
        assert!(s.u.iter().all(|u| u[0].abs() <= 20.0 && u[1].abs() <= 7.2));
        // N - 1 = 22 periods: shorter than the minimum time, on 25 intervals and on 22.
        assert!(22.0 * 0.07 < g.minimum_time_s, "{}", g.minimum_time_s);
        let t22 = best::solve_best(&arm, &tr, &best_opt(22, 10))
            .unwrap()
            .solution
            .t_final_s;
        eprintln!("t_f* on 22 intervals {t22} s");
        assert!(22.0 * 0.07 < t22, "{t22}");
        let fixed = ParamOptions {
            intervals: 22,
            fixed_t_final_s: Some(22.0 * 0.07),
            ..opt.best.param.clone()
        };
        for guess in [
            InitialGuess::Controls {
                u: best::resample(&s.u, 22),
                t_final_s: 22.0 * 0.07,
            },
            InitialGuess::Default,
        ] {
            match param::solve(&arm, &tr, &fixed, &guess) {
                Err(TimeOptError::NotConverged(_) | TimeOptError::Qp(_)) => {}
                other => panic!("22 periods: {other:?}"),
            }
        }
    }
}
