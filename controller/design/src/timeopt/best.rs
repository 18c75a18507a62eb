//! The default strategy of the control parameterization (issue 22, item 1): the best `t_f` of
//! the piecewise-constant problem whatever the start, from several structured starts, keeping
//! the best feasible solution.
//!
//! 1. **Homotopy in N.** The ladder `N_0 < N_1 < ... < N` with `N_j = ceil(N / 2^(J - j))` and
//!    `N_0 >= coarsest` (5 → 10 → 20 for `N = 20`): the coarsest problem from the default
//!    multi-start of [`param::solve`] (cheap: `N_0 m + 1` variables), each finer one seeded by
//!    the last solution's input resampled onto its grid (overlap averages; with nested grids the
//!    same control, so the seed is feasible at the coarse `t_f`, which bounds the finer optimum
//!    from above).
//! 2. **Switch structures.** Each rung's solution read as a bang-bang structure (initial signs,
//!    switch counts, switch times from where each input changes sign, partial intervals read as
//!    the fraction of the interval before the switch), with each input's first sign flipped as
//!    variants; each refined by the bang-bang search ([`bangbang::solve`] from those switch
//!    times). Then up to two more rounds around the structure of least bang-bang `t_f` (or
//!    around the rungs' structures when the first round found no transfer): its neighbours, the
//!    first signs of any set of inputs flipped or one switch more or fewer, searched from the
//!    first six starts
//!    of the search's own multi-start; a round runs only while the previous one improved the
//!    least bang-bang `t_f`.
//! 3. **Starts at `N`.** Each structure found whose bang-bang `t_f` (near a lower bound of the
//!    piecewise-constant `t_f` next to it) is below the best run so far: its control's interval
//!    averages ([`bangbang::BangBangSolution::mean_input`]) on the `N` grid, one SQP run capped
//!    at [`BestOptions::rung_max_iterations`]; ended infeasible, again at the problem's own
//!    penalty, then by [`param::solve`]'s multi-start over `t_f` from the same controls. At
//!    most [`BestOptions::max_starts`] of them (`trajopt --starts`).
//! 4. The best feasible of the runs at `N`, continued with the full iteration cap, is the
//!    solution; if none is feasible, the plain [`param::solve`] from the default guess at `N`
//!    (the old behaviour) decides. [`solve_from`] is one run from a caller's input instead
//!    (`trajopt --init`).
//!
//! Measured (issue 22, release, `strategy_table`): on the 20 cases of the tests (15 IBM 7535
//! with and without friction, small and large, both joints, one from a moving start; 4 X-Y),
//! at 20 intervals, every `t_f` within 0.01 % of (and for the friction cases up to 0.008 %
//! below) the best of an independent scan over 48 structures.
//!
//! Every run's end is recorded in [`BestSolution::attempts`].

use crate::timeopt::bangbang::{self, BangBangOptions, MAX_SWITCHES, Pattern};
use crate::timeopt::param::{
    self, FEASIBLE, InitialGuess, ParamOptions, ParamSolution, Run, run_from, solution_of,
};
use crate::timeopt::sqp::SqpOptions;
use crate::timeopt::{TimeOptError, Transfer};
use nalgebra::SVector;
use plant_model::model::Dynamics;
use std::time::Instant;

/// The most rounds of bang-bang searches: the rungs' structures, then twice the structures
/// next to the best one found (while that improves).
const ROUNDS: usize = 3;

/// The multi-start starts of a bang-bang search of a structure next to the best.
const NEIGHBOUR_STARTS: usize = 6;

/// The Levenberg-Marquardt iteration cap of each start of such a search.
const NEIGHBOUR_ITERATIONS: usize = 50;

/// The default of [`BestOptions::max_starts`]: more than the distinct structures of the
/// rungs of the stored cases give (at most 9 of them were run).
pub const DEFAULT_STARTS: usize = 16;

/// Options of [`solve_best`].
#[derive(Debug, Clone, PartialEq)]
pub struct BestOptions {
    /// The problem at its final `N` (`fixed_t_final_s` must be `None`).
    pub param: ParamOptions,
    /// The fewest intervals of the homotopy's coarsest rung.
    pub coarsest: usize,
    /// Start from the switch structures of the rungs, refined by the bang-bang search.
    pub bang_bang: bool,
    /// The longest RK4 step of that bang-bang search (s).
    pub bang_bang_step_s: f64,
    /// The most switches (all inputs) of a structure worth a bang-bang search.
    pub max_switches: usize,
    /// The SQP iteration cap of every run but the last: each start of the coarsest rung's
    /// multi-start, each finer rung, each start at `N` (the rungs need only show the structure,
    /// the starts at `N` only which is best); the best run at `N`, if it has not converged, is
    /// continued with `param.sqp.max_iterations`.
    pub rung_max_iterations: usize,
    /// The initial l1 penalty of every SQP run of the strategy (instead of `param.sqp.rho`):
    /// near the multipliers of the terminal constraints (`d t_f / d x_f`, order 1 for the
    /// arms), so that the trust region is not held small by the violation a step makes.
    pub rho: f64,
    /// The most bang-bang structured starts at `N` (`trajopt --starts`).
    pub max_starts: usize,
}

impl Default for BestOptions {
    fn default() -> Self {
        Self {
            param: ParamOptions::default(),
            coarsest: 5,
            bang_bang: true,
            bang_bang_step_s: 2e-3,
            max_switches: 8,
            rung_max_iterations: 60,
            rho: 1.0,
            max_starts: DEFAULT_STARTS,
        }
    }
}

/// Where a run of the strategy started.
#[derive(Debug, Clone, PartialEq)]
pub enum Start<const NU: usize> {
    /// [`param::solve`] from the default guess (its own multi-start).
    Default,
    /// The previous rung's solution with this many intervals, resampled.
    Refined { from_intervals: usize },
    /// A bang-bang control of this structure and final time, averaged over the intervals.
    BangBang {
        pattern: Pattern<NU>,
        t_final_s: f64,
    },
    /// The best of the runs above at `N`, continued with the full iteration cap.
    Continued,
    /// A caller's input sequence ([`solve_from`]).
    Given,
}

/// One run of the strategy.
#[derive(Debug, Clone, PartialEq)]
pub struct Attempt<const NU: usize> {
    pub start: Start<NU>,
    pub intervals: usize,
    /// The final time reached, `None` where the run ended infeasible or failed.
    pub t_final_s: Option<f64>,
    pub iterations: usize,
    pub converged: bool,
}

/// One bang-bang search of the strategy.
#[derive(Debug, Clone, PartialEq)]
pub struct Search<const NU: usize> {
    pub pattern: Pattern<NU>,
    /// Whether the switch times came from a rung (`false`: the search's own multi-start).
    pub from_rung: bool,
    /// The bang-bang final time, `None` where the search found no transfer.
    pub t_final_s: Option<f64>,
    pub iterations: usize,
}

/// The strategy's solution and every run it made.
#[derive(Debug, Clone, PartialEq)]
pub struct BestSolution<const NX: usize, const NU: usize> {
    /// The best feasible solution at `N`; its `iterations` and `seconds` cover the whole
    /// strategy.
    pub solution: ParamSolution<NX, NU>,
    pub attempts: Vec<Attempt<NU>>,
    pub searches: Vec<Search<NU>>,
}

/// The homotopy's numbers of intervals, increasing, ending at `n`.
pub fn ladder(n: usize, coarsest: usize) -> Vec<usize> {
    let mut out = vec![n];
    let mut m = n;
    while m.div_ceil(2) >= coarsest.max(1) && m > 1 {
        m = m.div_ceil(2);
        out.push(m);
    }
    out.reverse();
    out
}

/// A piecewise-constant input on `u.len()` equal intervals resampled onto `n` equal intervals of
/// the same span: each new interval the average over its overlap with the old ones.
pub fn resample<const NU: usize>(u: &[SVector<f64, NU>], n: usize) -> Vec<SVector<f64, NU>> {
    let m = u.len();
    if m == 0 {
        return vec![SVector::zeros(); n];
    }
    (0..n)
        .map(|j| {
            // The new interval [j, j + 1) / n in units of the old intervals: [a, b) * m / n.
            let (a, b) = (
                j as f64 * m as f64 / n as f64,
                (j + 1) as f64 * m as f64 / n as f64,
            );
            let mut acc = SVector::<f64, NU>::zeros();
            let first = (a.floor() as usize).min(m - 1);
            let last = ((b.ceil() as usize).max(first + 1)).min(m);
            for (k, uk) in u.iter().enumerate().take(last).skip(first) {
                let w = (b.min((k + 1) as f64) - a.max(k as f64)).max(0.0);
                acc += uk * w;
            }
            acc / (b - a)
        })
        .collect()
}

/// A piecewise-constant input (scaled, in `[-1, 1]`, on `N` intervals of `t_f / N`) read as a
/// bang-bang structure: the initial sign of each input (its first clearly non-zero interval;
/// `+` if none), and a switch wherever the sign changes, at the boundary between two saturated
/// intervals, inside a partial interval where the average puts it, or in the middle of the
/// intervals near zero between the two signs.
pub fn structure<const NU: usize>(
    u_scaled: &[SVector<f64, NU>],
    t_final_s: f64,
) -> (Pattern<NU>, Vec<Vec<f64>>) {
    let n = u_scaled.len();
    let h = t_final_s / n.max(1) as f64;
    let mut signs = SVector::<f64, NU>::from_element(1.0);
    let mut switches = [0usize; NU];
    let mut times = Vec::with_capacity(NU);
    for i in 0..NU {
        let sign = |v: f64| {
            if v > 1e-3 {
                1.0
            } else if v < -1e-3 {
                -1.0
            } else {
                0.0
            }
        };
        let marked: Vec<(usize, f64)> = (0..n)
            .map(|k| (k, sign(u_scaled[k][i])))
            .filter(|&(_, s)| s != 0.0)
            .collect();
        if let Some(&(_, s0)) = marked.first() {
            signs[i] = s0;
        }
        let mut ti = Vec::new();
        for w in marked.windows(2) {
            let ((j, a), (l, b)) = (w[0], w[1]);
            if a == b {
                continue;
            }
            let partial = |v: f64| v.abs() < 1.0 - 1e-6;
            let t = if l > j + 1 {
                0.5 * h * (j + 1 + l) as f64
            } else if partial(u_scaled[j][i]) {
                h * (j as f64 + (u_scaled[j][i] - b) / (a - b))
            } else if partial(u_scaled[l][i]) {
                h * (l as f64 + (u_scaled[l][i] - b) / (a - b))
            } else {
                h * l as f64
            };
            ti.push(t);
        }
        switches[i] = ti.len();
        times.push(ti);
    }
    (
        Pattern {
            initial_signs: signs,
            switches,
        },
        times,
    )
}

/// Switch times per input and a final time to start a bang-bang search from.
type SwitchGuess = (Vec<Vec<f64>>, f64);

/// A rung's end: its number of intervals and its run.
struct Rung<const NU: usize> {
    intervals: usize,
    run: Run<NU>,
}

fn feasible<const NU: usize>(r: &Run<NU>) -> bool {
    r.violation <= FEASIBLE
}

/// Run the strategy of the module text for the problem `opt.param` (with `InitialGuess` left to
/// the strategy).
pub fn solve_best<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    opt: &BestOptions,
) -> Result<BestSolution<NX, NU>, TimeOptError> {
    let start = Instant::now();
    param::check(model, tr, &opt.param)?;
    if opt.param.fixed_t_final_s.is_some() {
        return Err(TimeOptError::Invalid(
            "the strategy minimizes the final time; a fixed final time is param::solve's".into(),
        ));
    }
    if !(opt.bang_bang_step_s.is_finite() && opt.bang_bang_step_s > 0.0) {
        return Err(TimeOptError::Invalid(format!(
            "the bang-bang step must be positive, is {}",
            opt.bang_bang_step_s
        )));
    }
    let n = opt.param.intervals;
    if !(opt.rho.is_finite() && opt.rho > 0.0) {
        return Err(TimeOptError::Invalid(format!(
            "the penalty must be positive, is {}",
            opt.rho
        )));
    }
    let full = ParamOptions {
        sqp: SqpOptions {
            rho: opt.rho,
            ..opt.param.sqp
        },
        ..opt.param.clone()
    };
    let capped = |intervals: usize, rho: f64| ParamOptions {
        intervals,
        sqp: SqpOptions {
            max_iterations: opt.rung_max_iterations.min(full.sqp.max_iterations),
            rho,
            ..full.sqp
        },
        ..full.clone()
    };
    let at = |intervals: usize| capped(intervals, opt.rho);
    let mut searches = Vec::new();
    let mut attempts = Vec::new();
    let mut iterations = 0;
    let mut rungs: Vec<Rung<NU>> = Vec::new();
    let steps = ladder(n, opt.coarsest);
    // The coarsest rung from the default multi-start.
    let o0 = at(steps[0]);
    match param::solve(model, tr, &o0, &InitialGuess::Default) {
        Ok(s) => {
            iterations += s.iterations;
            attempts.push(Attempt {
                start: Start::Default,
                intervals: steps[0],
                t_final_s: Some(s.t_final_s),
                iterations: s.iterations,
                converged: s.converged,
            });
            rungs.push(Rung {
                intervals: steps[0],
                run: Run {
                    u_scaled: s.u.iter().map(|u| u.component_div(&tr.bounds)).collect(),
                    t_final_s: s.t_final_s,
                    violation: 0.0,
                    iterations: s.iterations,
                    converged: s.converged,
                    stop: s.stop,
                },
            });
        }
        Err(TimeOptError::NotConverged(_)) => attempts.push(Attempt {
            start: Start::Default,
            intervals: steps[0],
            t_final_s: None,
            iterations: 0,
            converged: false,
        }),
        Err(e) => return Err(e),
    }
    // The finer rungs, each from the last feasible one.
    for &m in &steps[1..] {
        let Some(prev) = rungs.last() else { break };
        let tf = prev.run.t_final_s;
        let u = resample(&prev.run.u_scaled, m);
        let from_intervals = prev.intervals;
        let r = run_from(model, tr, &at(m), &u, tf, (1e-3 * tf, 100.0 * tf))?;
        record(
            &mut attempts,
            &mut iterations,
            Start::Refined { from_intervals },
            m,
            r.as_ref(),
        );
        if let Some(r) = r.filter(feasible) {
            rungs.push(Rung {
                intervals: m,
                run: r,
            });
        }
    }
    let mut best: Option<Run<NU>> = rungs
        .last()
        .filter(|r| r.intervals == n)
        .map(|r| r.run.clone());
    // Starts from the rungs' switch structures, finest first; where none of their searches
    // finds a transfer, from their neighbours (one switch more or fewer on one input) by the
    // search's own multi-start.
    if opt.bang_bang {
        let cap = opt.max_switches.min(MAX_SWITCHES);
        let mut seen: Vec<Pattern<NU>> = Vec::new();
        let mut base: Vec<Pattern<NU>> = Vec::new();
        let mut derived: Vec<(Pattern<NU>, Option<SwitchGuess>)> = Vec::new();
        for rung in rungs.iter().rev() {
            let (pattern, times) = structure(&rung.run.u_scaled, rung.run.t_final_s);
            // The structure, and each input's opposite first sign with the same switch times
            // (another local minimum often has the same switch count, e.g. the returning
            // joint's - + - against + - +).
            if !base.contains(&pattern) {
                base.push(pattern);
            }
            let mut variants = vec![pattern];
            for i in 0..NU {
                let mut f = pattern;
                f.initial_signs[i] = -f.initial_signs[i];
                variants.push(f);
            }
            for v in variants {
                if !seen.contains(&v) && v.total() <= cap && v.total() > 0 {
                    seen.push(v);
                    derived.push((v, Some((times.clone(), rung.run.t_final_s))));
                }
            }
        }
        let mut round = 0;
        let mut started = 0;
        // The least bang-bang final time so far and its structure.
        let mut best_bb: Option<(f64, Pattern<NU>)> = None;
        while !derived.is_empty() && round < ROUNDS && started < opt.max_starts {
            round += 1;
            let before = best_bb.map(|b| b.0);
            for (pattern, guess) in std::mem::take(&mut derived) {
                if started >= opt.max_starts {
                    break;
                }
                let from_rung = guess.is_some();
                let bo = BangBangOptions {
                    max_step_s: opt.bang_bang_step_s,
                    guess,
                    meter: opt.param.sqp.meter,
                    // A structure without switch times from a rung: the first starts of the
                    // search's multi-start (its final-time estimate, three switch layouts).
                    max_starts: if from_rung {
                        usize::MAX
                    } else {
                        NEIGHBOUR_STARTS
                    },
                    // A start that converges does so in a few tens of iterations.
                    max_iterations: if from_rung { 200 } else { NEIGHBOUR_ITERATIONS },
                    ..BangBangOptions::default()
                };
                let bb = match bangbang::solve(model, tr, &pattern, &bo) {
                    Ok(b) => b,
                    Err(e @ TimeOptError::Invalid(_)) => return Err(e),
                    // No transfer of this structure, or one the adaptive re-simulation cannot
                    // follow (a switch on a stiff stretch): not a start.
                    Err(_) => {
                        searches.push(Search {
                            pattern,
                            from_rung,
                            t_final_s: None,
                            iterations: 0,
                        });
                        continue;
                    }
                };
                iterations += bb.iterations;
                let ok = bb.terminal_error_rk4 < 1e-6;
                searches.push(Search {
                    pattern,
                    from_rung,
                    t_final_s: ok.then_some(bb.t_final_s),
                    iterations: bb.iterations,
                });
                if !ok {
                    continue;
                }
                if best_bb.is_none_or(|b| bb.t_final_s < b.0) {
                    best_bb = Some((bb.t_final_s, pattern));
                }
                // The bang-bang final time is (near) a lower bound of the piecewise-constant
                // solutions next to it: a structure whose bound is already beaten is no start.
                if best.as_ref().is_some_and(|b| bb.t_final_s >= b.t_final_s) {
                    continue;
                }
                started += 1;
                let h = bb.t_final_s / n as f64;
                let u: Vec<SVector<f64, NU>> = (0..n)
                    .map(|k| {
                        bb.mean_input(k as f64 * h, (k + 1) as f64 * h)
                            .component_div(&tr.bounds)
                    })
                    .collect();
                let tf = bb.t_final_s;
                let mut r = run_from(model, tr, &at(n), &u, tf, (1e-3 * tf, 100.0 * tf))?;
                if !r.as_ref().is_some_and(feasible) && opt.param.sqp.rho > opt.rho {
                    // Under Coulomb friction the small penalty can lose feasibility from a
                    // bang-bang seed; the problem's own (larger) penalty keeps it.
                    let o = capped(n, opt.param.sqp.rho);
                    let r2 = run_from(model, tr, &o, &u, tf, (1e-3 * tf, 100.0 * tf))?;
                    iterations += r.as_ref().map_or(0, |r| r.iterations);
                    r = r2;
                }
                if !r.as_ref().is_some_and(feasible) {
                    // Still infeasible: the seed's own multi-start over its final time
                    // (`param::solve` from the controls, at the problem's penalty).
                    iterations += r.as_ref().map_or(0, |r| r.iterations);
                    let controls = InitialGuess::Controls {
                        u: u.iter().map(|v| v.component_mul(&tr.bounds)).collect(),
                        t_final_s: tf,
                    };
                    r = match param::solve(model, tr, &capped(n, opt.param.sqp.rho), &controls) {
                        Ok(s) => Some(Run {
                            u_scaled: s.u.iter().map(|v| v.component_div(&tr.bounds)).collect(),
                            t_final_s: s.t_final_s,
                            violation: 0.0,
                            iterations: s.iterations,
                            converged: s.converged,
                            stop: s.stop,
                        }),
                        Err(e @ TimeOptError::Invalid(_)) => return Err(e),
                        Err(_) => None,
                    };
                }
                record(
                    &mut attempts,
                    &mut iterations,
                    Start::BangBang {
                        pattern,
                        t_final_s: tf,
                    },
                    n,
                    r.as_ref(),
                );
                if let Some(r) = r.filter(feasible)
                    && best.as_ref().is_none_or(|b| r.t_final_s < b.t_final_s)
                {
                    best = Some(r);
                }
            }
            // The next round searches around the best structure if this round improved on
            // it, around the rungs' structures if the first round found nothing; otherwise
            // the search is done.
            let centres = match (best_bb, before) {
                (Some((t, p)), b) if b.is_none_or(|b| t < b) => vec![p],
                (None, _) if round == 1 => base.clone(),
                _ => break,
            };
            for p in &centres {
                for q in neighbours(p) {
                    if !seen.contains(&q) && q.total() <= cap && q.total() > 0 {
                        seen.push(q);
                        derived.push((q, None));
                    }
                }
            }
        }
    }
    // The best run at N continued to convergence.
    if let Some(b) = best.as_ref().filter(|b| !b.converged) {
        let tf = b.t_final_s;
        let r = run_from(model, tr, &full, &b.u_scaled, tf, (1e-3 * tf, 100.0 * tf))?;
        record(
            &mut attempts,
            &mut iterations,
            Start::Continued,
            n,
            r.as_ref(),
        );
        if let Some(r) = r.filter(feasible)
            && r.t_final_s <= tf + 1e-12
        {
            best = Some(r);
        }
    }
    match best {
        Some(b) => {
            let solution = solution_of(model, tr, &full, &b, iterations, start)?;
            Ok(BestSolution {
                solution,
                attempts,
                searches,
            })
        }
        None => {
            let mut solution = param::solve(model, tr, &opt.param, &InitialGuess::Default)?;
            attempts.push(Attempt {
                start: Start::Default,
                intervals: n,
                t_final_s: Some(solution.t_final_s),
                iterations: solution.iterations,
                converged: solution.converged,
            });
            solution.iterations += iterations;
            solution.seconds = start.elapsed().as_secs_f64();
            Ok(BestSolution {
                solution,
                attempts,
                searches,
            })
        }
    }
}

/// One run of the problem `opt.param` from the caller's input sequence `u` (N m, one per
/// interval, clamped into the bounds) and final time `t_final_s`, with the full iteration cap
/// (`trajopt --init`): no homotopy, no other start. Infeasible at its end:
/// [`TimeOptError::NotConverged`] with the closest approach.
pub fn solve_from<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    opt: &BestOptions,
    u: &[SVector<f64, NU>],
    t_final_s: f64,
) -> Result<BestSolution<NX, NU>, TimeOptError> {
    let start = Instant::now();
    param::check(model, tr, &opt.param)?;
    let n = opt.param.intervals;
    if u.len() != n {
        return Err(TimeOptError::Invalid(format!(
            "the initial input sequence has {} intervals, the problem {n}",
            u.len()
        )));
    }
    if !(t_final_s.is_finite() && t_final_s > 0.0) {
        return Err(TimeOptError::Invalid(format!(
            "the initial final time must be positive, is {t_final_s}"
        )));
    }
    let full = ParamOptions {
        sqp: SqpOptions {
            rho: opt.rho,
            ..opt.param.sqp
        },
        ..opt.param.clone()
    };
    let scaled: Vec<SVector<f64, NU>> = u.iter().map(|v| v.component_div(&tr.bounds)).collect();
    let tf = t_final_s;
    let bounds = (1e-3 * tf, 100.0 * tf);
    let mut r = run_from(model, tr, &full, &scaled, tf, bounds)?;
    let mut iterations = 0;
    if !r.as_ref().is_some_and(feasible) && opt.param.sqp.rho > opt.rho {
        // As for the bang-bang starts: the problem's own (larger) penalty keeps feasibility.
        iterations += r.as_ref().map_or(0, |r| r.iterations);
        r = run_from(model, tr, &opt.param, &scaled, tf, bounds)?;
    }
    let mut attempts = Vec::new();
    record(&mut attempts, &mut iterations, Start::Given, n, r.as_ref());
    match r {
        Some(r) if feasible(&r) => Ok(BestSolution {
            solution: solution_of(model, tr, &full, &r, iterations, start)?,
            attempts,
            searches: Vec::new(),
        }),
        Some(r) => Err(TimeOptError::NotConverged(format!(
            "closest approach to x_f: {:e} after {iterations} iterations",
            r.violation
        ))),
        None => Err(TimeOptError::NotConverged(
            "the SQP failed in its QP subproblems from the given start".into(),
        )),
    }
}

/// The structures next to `p`: the first signs of any set of inputs flipped (every sign
/// pattern of the same switch counts: a move that accelerates one joint the other way first
/// often decelerates the other the other way too), or one input with a switch more or fewer
/// (with either first sign of that input).
fn neighbours<const NU: usize>(p: &Pattern<NU>) -> Vec<Pattern<NU>> {
    let mut out = Vec::new();
    // Sign sets of up to four inputs (15 patterns); beyond, one input at a time.
    if NU <= 4 {
        for mask in 1usize..(1 << NU) {
            let mut flip = *p;
            for i in 0..NU {
                if mask & (1 << i) != 0 {
                    flip.initial_signs[i] = -flip.initial_signs[i];
                }
            }
            out.push(flip);
        }
    } else {
        for i in 0..NU {
            let mut flip = *p;
            flip.initial_signs[i] = -flip.initial_signs[i];
            out.push(flip);
        }
    }
    for i in 0..NU {
        for delta in [1isize, -1] {
            let Some(k) = p.switches[i].checked_add_signed(delta) else {
                continue;
            };
            for sign in [1.0, -1.0] {
                let mut q = *p;
                q.switches[i] = k;
                q.initial_signs[i] *= sign;
                out.push(q);
            }
        }
    }
    out
}

fn record<const NU: usize>(
    attempts: &mut Vec<Attempt<NU>>,
    iterations: &mut usize,
    start: Start<NU>,
    intervals: usize,
    r: Option<&Run<NU>>,
) {
    let it = r.map_or(0, |r| r.iterations);
    *iterations += it;
    attempts.push(Attempt {
        start,
        intervals,
        t_final_s: r.filter(|r| feasible(r)).map(|r| r.t_final_s),
        iterations: it,
        converged: r.is_some_and(|r| r.converged),
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn the_ladder_halves_down_to_the_coarsest() {
        assert_eq!(ladder(20, 5), vec![5, 10, 20]);
        assert_eq!(ladder(40, 5), vec![5, 10, 20, 40]);
        assert_eq!(ladder(30, 5), vec![8, 15, 30]);
        assert_eq!(ladder(7, 5), vec![7]);
        assert_eq!(ladder(1, 5), vec![1]);
    }

    #[test]
    fn resampling_keeps_a_nested_control_and_averages_otherwise() {
        let u: Vec<Vector2<f64>> = vec![Vector2::new(1.0, -1.0), Vector2::new(-1.0, 0.5)];
        let f = resample(&u, 4);
        assert_eq!(f[0], u[0]);
        assert_eq!(f[1], u[0]);
        assert_eq!(f[2], u[1]);
        assert_eq!(f[3], u[1]);
        let g = resample(&u, 3);
        // The middle third: half of each.
        assert!((g[1] - Vector2::new(0.0, -0.25)).norm() < 1e-15, "{}", g[1]);
        assert_eq!(g[0], u[0]);
    }

    #[test]
    fn a_structure_is_read_off_saturated_and_partial_intervals() {
        // u1: + + 0.5 - - : one switch inside interval 2, at 3/4 of it.
        // u2: - + + + + : one switch at the boundary of intervals 0 and 1.
        let u: Vec<Vector2<f64>> = [
            (1.0, -1.0),
            (1.0, 1.0),
            (0.5, 1.0),
            (-1.0, 1.0),
            (-1.0, 1.0),
        ]
        .iter()
        .map(|&(a, b)| Vector2::new(a, b))
        .collect();
        let (p, t) = structure(&u, 1.0);
        assert_eq!(p.initial_signs, Vector2::new(1.0, -1.0));
        assert_eq!(p.switches, [1, 1]);
        assert!((t[0][0] - 0.2 * 2.75).abs() < 1e-12, "{:?}", t);
        assert!((t[1][0] - 0.2).abs() < 1e-12, "{:?}", t);
    }

    /// A target of the stored cases: `(name, model, x0, xf, bounds)`; models `ibm` (IBM 7535),
    /// `ibmF` (with its Coulomb friction), `xy` (the X-Y table, bounds in A).
    type Case = (&'static str, &'static str, [f64; 4], [f64; 4], [f64; 2]);

    const REST: [f64; 4] = [0.0; 4];
    const IBM_B: [f64; 2] = [25.0, 9.0];

    /// The targets of issue 22 (item 1): the IBM 7535 with and without friction, small and
    /// large motions of both joints, one from a moving start; the X-Y table at the tracker
    /// chapter's 5 A and 8 A and the full 10 A.
    const CASES: [Case; 20] = [
        ("0.975,0", "ibm", REST, [0.975, 0.0, 0.0, 0.0], IBM_B),
        ("1.5,0", "ibm", REST, [1.5, 0.0, 0.0, 0.0], IBM_B),
        ("2.5,0", "ibm", REST, [2.5, 0.0, 0.0, 0.0], IBM_B),
        ("0.3,0", "ibm", REST, [0.3, 0.0, 0.0, 0.0], IBM_B),
        ("0,1.0", "ibm", REST, [0.0, 1.0, 0.0, 0.0], IBM_B),
        ("0,-0.3", "ibm", REST, [0.0, -0.3, 0.0, 0.0], IBM_B),
        ("0.5,-1.0", "ibm", REST, [0.5, -1.0, 0.0, 0.0], IBM_B),
        ("0.1,0.1", "ibm", REST, [0.1, 0.1, 0.0, 0.0], IBM_B),
        ("-0.8,0.6", "ibm", REST, [-0.8, 0.6, 0.0, 0.0], IBM_B),
        ("1,1", "ibm", REST, [1.0, 1.0, 0.0, 0.0], IBM_B),
        (
            "moving",
            "ibm",
            [0.2, -0.3, 0.5, 0.0],
            [1.0, 0.2, 0.0, 0.0],
            IBM_B,
        ),
        ("F 0.975,0", "ibmF", REST, [0.975, 0.0, 0.0, 0.0], IBM_B),
        ("F 0.3,0.5", "ibmF", REST, [0.3, 0.5, 0.0, 0.0], IBM_B),
        ("F 1.5,0", "ibmF", REST, [1.5, 0.0, 0.0, 0.0], IBM_B),
        ("F 0,1.0", "ibmF", REST, [0.0, 1.0, 0.0, 0.0], IBM_B),
        ("F 0.5,-1.0", "ibmF", REST, [0.5, -1.0, 0.0, 0.0], IBM_B),
        (
            "XY 0.6,0.4 5A",
            "xy",
            REST,
            [0.6, 0.4, 0.0, 0.0],
            [5.0, 5.0],
        ),
        (
            "XY 0.6,0.4 8A",
            "xy",
            REST,
            [0.6, 0.4, 0.0, 0.0],
            [8.0, 8.0],
        ),
        (
            "XY 0.3,-0.2",
            "xy",
            REST,
            [0.3, -0.2, 0.0, 0.0],
            [10.0, 10.0],
        ),
        (
            "XY -0.05,0.5",
            "xy",
            REST,
            [-0.05, 0.5, 0.0, 0.0],
            [10.0, 10.0],
        ),
    ];

    /// The least `t_f` of each case's 20-interval, 10-sub-step problem found by the
    /// independent scan of `strategy_table` (every structure of 1 to 3 switches of u1 and 0 to
    /// 3 of u2, both initial signs, refined by the bang-bang search's own multi-start and put
    /// into `param::solve`; see there; release, issue 22, 2026-12-17): `(name, t_f)`, with the
    /// structure and bang-bang `t_f` (a lower bound) the scan's best came from.
    const STORED_N20: [(&str, f64); 20] = [
        ("0.975,0", 1.085041),       // +1,+1 2,2 bb 1.08411
        ("1.5,0", 1.224357),         // -1,+1 2,2 bb 1.22340
        ("2.5,0", 1.403959),         // +1,-1 2,2 bb 1.40261
        ("0.3,0", 0.633270),         // +1,+1 1,3 bb 0.63310
        ("0,1.0", 0.589146),         // +1,+1 3,3 bb 0.58896
        ("0,-0.3", 0.329867),        // +1,+1 3,2 bb 0.32985
        ("0.5,-1.0", 0.554236),      // +1,-1 1,2 bb 0.55401
        ("0.1,0.1", 0.411986),       // +1,+1 2,3 bb 0.41219
        ("-0.8,0.6", 0.875903),      // -1,+1 1,2 bb 0.87567
        ("1,1", 1.130240),           // -1,+1 2,2 bb 1.12889
        ("moving", 0.937221),        // +1,+1 1,3 bb 0.93588
        ("F 0.975,0", 1.081074),     // +1,-1 1,2 bb 1.08045
        ("F 0.3,0.5", 0.744072),     // +1,+1 1,2 bb 0.74375
        ("F 1.5,0", 1.221614),       // +1,-1 2,2 bb 1.22052
        ("F 0,1.0", 0.590372),       // -1,+1 2,1 bb 0.58971
        ("F 0.5,-1.0", 0.554181),    // +1,-1 1,2 bb 0.55389
        ("XY 0.6,0.4 5A", 0.742729), // +1,-1 1,2 bb 0.74184
        ("XY 0.6,0.4 8A", 0.569830), // +1,-1 1,3 bb 0.56918
        ("XY 0.3,-0.2", 0.352693),   // +1,+1 1,3 bb 0.35239
        ("XY -0.05,0.5", 0.378576),  // -1,+1 2,1 bb 0.37831
    ];

    /// Run `f` with the case's model and transfer.
    fn with_case<R>(c: &Case, f: impl FnOnce(&dyn Dynamics<4, 2>, &Transfer<4, 2>) -> R) -> R {
        use nalgebra::Vector4;
        use plant_model::arm::{ArmParams, TwoLinkArm};
        use plant_model::xy_table::{XyParams, XyTable};
        let tr = Transfer {
            x0: Vector4::from(c.2),
            xf: Vector4::from(c.3),
            bounds: Vector2::from(c.4),
        };
        match c.1 {
            "ibm" => f(&TwoLinkArm::new(ArmParams::IBM7535), &tr),
            "ibmF" => f(&TwoLinkArm::new(ArmParams::IBM7535_FRICTION), &tr),
            "xy" => f(&XyTable::new(XyParams::TABLE), &tr),
            m => panic!("no model {m}"),
        }
    }

    fn check_stored(name: &str) {
        let c = CASES.iter().find(|c| c.0 == name).expect("a case");
        let want = STORED_N20
            .iter()
            .find(|s| s.0 == name)
            .expect("a stored answer")
            .1;
        let opt = BestOptions {
            param: ParamOptions {
                intervals: 20,
                substeps: 10,
                ..ParamOptions::default()
            },
            ..BestOptions::default()
        };
        let s = with_case(c, |m, tr| solve_best(m, tr, &opt))
            .unwrap()
            .solution;
        let gap = (s.t_final_s - want) / want;
        assert!(gap.abs() < 1e-3, "{name}: {} against {want}", s.t_final_s);
        // With Coulomb friction the map is not smooth at the stick-slip band: the trust region
        // may collapse there before the test is met (reported, `trajopt` exits 3).
        assert!(s.converged || c.1 == "ibmF", "{name}: {:?}", s.stop);
        assert!(
            s.terminal_error_rk4 < 1e-7,
            "{name}: {}",
            s.terminal_error_rk4
        );
        for u in &s.u {
            for i in 0..2 {
                assert!(u[i].abs() <= c.4[i], "{name}: {u}");
            }
        }
    }

    /// The case: the default start alone ends at 1.08898 s (not converged); the
    /// strategy reaches the optimum 1.08504 s. Release about 0.2 s, debug some seconds.
    #[test]
    fn the_strategy_reaches_the_optimum_of_the_0975_transfer() {
        check_stored("0.975,0");
    }

    /// Every stored case (about 25 s; the workspace builds this crate optimized in tests too).
    #[test]
    fn the_strategy_reaches_the_stored_optima() {
        for c in STORED_N20 {
            check_stored(c.0);
        }
    }

    #[test]
    fn the_double_integrator_keeps_its_analytic_minimum_time() {
        use crate::timeopt::testmodels::DoubleIntegrator;
        use nalgebra::Vector1;
        let tr = Transfer {
            x0: Vector2::zeros(),
            xf: Vector2::new(1.0, 0.0),
            bounds: Vector1::new(2.0),
        };
        let opt = BestOptions {
            param: ParamOptions {
                intervals: 10,
                substeps: 4,
                ..ParamOptions::default()
            },
            ..BestOptions::default()
        };
        let b = solve_best(&DoubleIntegrator, &tr, &opt).unwrap();
        let want = 2.0 * 0.5f64.sqrt();
        assert!(
            (b.solution.t_final_s - want).abs() < 1e-6,
            "{} vs {want}: {:?}",
            b.solution.t_final_s,
            b.attempts
        );
        assert!(b.solution.converged, "{:?}", b.attempts);
    }

    #[test]
    fn a_fixed_final_time_is_refused() {
        use crate::timeopt::testmodels::DoubleIntegrator;
        use nalgebra::Vector1;
        let tr = Transfer {
            x0: Vector2::zeros(),
            xf: Vector2::new(1.0, 0.0),
            bounds: Vector1::new(2.0),
        };
        let opt = BestOptions {
            param: ParamOptions {
                fixed_t_final_s: Some(2.0),
                ..ParamOptions::default()
            },
            ..BestOptions::default()
        };
        let e = solve_best(&DoubleIntegrator, &tr, &opt).unwrap_err();
        assert!(e.to_string().contains("fixed final time"), "{e}");
    }

    /// The measurement of issue 22 (item 1): each case by the old default start, by this
    /// strategy, and (with `SCAN=1`) by the independent scan: every structure of 1 to 3
    /// switches of u1 and 0 to 3 of u2, both initial signs each, from the bang-bang search's
    /// own multi-start (RK4 steps of at most 2 ms), each seeded into `param::solve` through
    /// `InitialGuess::Controls` (the interval averages), the least `t_f` kept. Release:
    /// `SCAN=1 cargo test --release -p design best::tests::strategy_table -- --ignored
    /// --nocapture`; `N=40` for 40 intervals, `ONLY=<name>` for the cases whose name has it,
    /// `NOOLD=1` to skip the old default start, `RHO`, `CAP` for the strategy's penalty and
    /// iteration cap, `VERBOSE=1` for the inputs and every run.
    #[test]
    #[ignore = "a measurement, minutes in release"]
    fn strategy_table() {
        let n: usize = std::env::var("N")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(20);
        let only = std::env::var("ONLY").ok();
        for c in &CASES {
            if only.as_ref().is_some_and(|o| !c.0.contains(o.as_str())) {
                continue;
            }
            with_case(c, |m, tr| measure(c.0, m, tr, n));
        }
    }

    fn measure(name: &str, model: &dyn Dynamics<4, 2>, tr: &Transfer<4, 2>, n: usize) {
        use crate::timeopt::bangbang::BangBangOptions;
        let scan = std::env::var("SCAN").is_ok();
        let verbose = std::env::var("VERBOSE").is_ok();
        let mut popt = ParamOptions {
            intervals: n,
            substeps: 10,
            ..ParamOptions::default()
        };
        if let Some(r) = std::env::var("RHO").ok().and_then(|v| v.parse().ok()) {
            popt.sqp.rho = r;
        }
        let cap: usize = std::env::var("CAP")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(60);
        let t0 = Instant::now();
        let old = if std::env::var_os("NOOLD").is_some() {
            Err(TimeOptError::NotConverged("not run (NOOLD)".into()))
        } else {
            param::solve(model, tr, &popt, &InitialGuess::Default)
        };
        let old_s = t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        let new = solve_best(
            model,
            tr,
            &BestOptions {
                param: popt.clone(),
                rung_max_iterations: cap,
                ..BestOptions::default()
            },
        );
        let new_s = t0.elapsed().as_secs_f64();
        let mut indep = f64::INFINITY;
        let mut indep_pat = String::new();
        if scan {
            for s1 in [1.0, -1.0] {
                for s2 in [1.0, -1.0] {
                    for k1 in 1..=3 {
                        for k2 in 0..=3 {
                            let pattern = Pattern {
                                initial_signs: Vector2::new(s1, s2),
                                switches: [k1, k2],
                            };
                            let bo = BangBangOptions {
                                max_step_s: 2e-3,
                                ..BangBangOptions::default()
                            };
                            let Ok(bb) = bangbang::solve(model, tr, &pattern, &bo) else {
                                continue;
                            };
                            if bb.terminal_error_rk4 > 1e-6 {
                                continue;
                            }
                            let h = bb.t_final_s / n as f64;
                            let guess = InitialGuess::Controls {
                                u: (0..n)
                                    .map(|k| bb.mean_input(k as f64 * h, (k + 1) as f64 * h))
                                    .collect(),
                                t_final_s: bb.t_final_s,
                            };
                            if let Ok(p) = param::solve(model, tr, &popt, &guess)
                                && p.t_final_s < indep
                            {
                                indep = p.t_final_s;
                                indep_pat =
                                    format!("{s1:+},{s2:+} {k1},{k2} bb {:.5}", bb.t_final_s);
                            }
                        }
                    }
                }
            }
        }
        let old_tf = old.as_ref().map_or(f64::NAN, |s| s.t_final_s);
        let old_c = old.as_ref().is_ok_and(|s| s.converged);
        match new {
            Ok(b) => {
                let s = &b.solution;
                println!(
                    "{name:<14} N={n} old {old_tf:.6} conv {old_c} {old_s:.2}s | best {:.6} {} \
                     it {} starts {} {new_s:.3}s | indep {indep:.6} ({indep_pat}) gap {:+.4}%",
                    s.t_final_s,
                    s.stop.name(),
                    s.iterations,
                    b.attempts.len(),
                    100.0 * (s.t_final_s - indep) / indep
                );
                if verbose {
                    let sc: Vec<_> = s.u.iter().map(|u| u.component_div(&tr.bounds)).collect();
                    println!("    structure {:?}", structure(&sc, s.t_final_s));
                    for u in &sc {
                        println!("      {:.4} {:.4}", u[0], u[1]);
                    }
                    for a in &b.attempts {
                        println!("    {a:?}");
                    }
                    for a in &b.searches {
                        println!("    {a:?}");
                    }
                }
            }
            Err(e) => println!("{name}: strategy failed: {e}"),
        }
    }
}
