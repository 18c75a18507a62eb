//! Bang-bang search (thesis section V.III): given each input's initial sign and number of
//! switches, find the switching times and `t_f` such that `x(t_f) = x_f`.
//!
//! Input `i` is `u_i(t) = s_i b_i (-1)^(switches of i before t)`. The unknowns are the `p`
//! switching times and `t_f`; the equations the `n` components of `x(t_f) - x_f`. The state is
//! integrated exactly up to every switching instant: the switches split the time axis into
//! segments of constant input, each integrated with equal RK4 steps of at most `max_step_s`.
//! The sensitivities are the derivatives of that discrete map (segment lengths through the step
//! lengths, [`super::sens`]); they converge to the continuous ones,
//! `d x_f / d t_s = Phi(t_f, t_s) (f(x(t_s), u_before) - f(x(t_s), u_after))` and
//! `d x_f / d t_f = f(x(t_f), u(t_f))`.
//!
//! - `p + 1 <= n`: Levenberg-Marquardt on `1/2 |x(t_f) - x_f|^2` (Marquardt's diagonal scaling),
//!   keeping `0 <= t_i1 <= t_i2 <= ... <= t_f` by projection. With `p + 1 < n` a zero residual
//!   is not generic; the search reports the closest approach.
//! - `p + 1 > n`: LM finds a point of the solution manifold, then the SQP of [`super::sqp`]
//!   minimizes `t_f` subject to `x(t_f) = x_f` and the ordering (linear inequalities).
//!
//! The thesis minimized a terminal penalty over the same unknowns with IMSL's BCPOL.
//!
//! Starts: a caller-given guess, or a deterministic multi-start: `t_f` from the rest-to-rest
//! estimate of [`super::param::default_guess`] times 1, 1.5, 0.75 and 2, each with the switches
//! of every input at the fractions `j / (k + 1)` of `t_f`, their squares (early) and their
//! mirror image (late). All starts run on a grid four times coarser; the converged one with the
//! smallest `t_f` is refined on the requested grid.

use crate::timeopt::adaptive::resimulate_adaptive;
use crate::timeopt::param::default_guess;
use crate::timeopt::progress::{Meter, Stop};
use crate::timeopt::segments::{Record, SegSim, Segment, simulate_segments};
use crate::timeopt::sqp::{self, Nlp, NlpEval, SqpOptions};
use crate::timeopt::{TimeOptError, Transfer, terminal_error};
use nalgebra::{DMatrix, DVector, SVector};
use plant_model::model::Dynamics;
use std::time::Instant;

/// The most switches of one input a bang-bang search takes (`bangbang --switches`): the
/// thesis's time-optimal motions switch once or twice; each switch is a variable of the search.
pub const MAX_SWITCHES: usize = 100;

/// The structure of a bang-bang control: initial signs (`+1` or `-1`) and switch counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pattern<const NU: usize> {
    pub initial_signs: SVector<f64, NU>,
    pub switches: [usize; NU],
}

impl<const NU: usize> Pattern<NU> {
    /// Total number of switches `p`.
    pub fn total(&self) -> usize {
        self.switches.iter().sum()
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct BangBangOptions {
    /// Longest RK4 step (s).
    pub max_step_s: f64,
    pub max_iterations: usize,
    /// Switching times per input and `t_f` to start from (instead of the multi-start).
    pub guess: Option<(Vec<Vec<f64>>, f64)>,
    pub sqp: SqpOptions,
    /// Where each iteration's final time and residual go (a progress display); the SQP phase
    /// reports there too.
    pub meter: Option<&'static Meter>,
    /// The most starts of the multi-start (all of them by default).
    pub max_starts: usize,
}

impl Default for BangBangOptions {
    fn default() -> Self {
        Self {
            max_step_s: 1e-3,
            max_iterations: 200,
            guess: None,
            sqp: SqpOptions::default(),
            meter: None,
            max_starts: usize::MAX,
        }
    }
}

/// A bang-bang control that transfers `x0` to `xf`.
#[derive(Debug, Clone, PartialEq)]
pub struct BangBangSolution<const NU: usize> {
    pub pattern: Pattern<NU>,
    pub bounds: SVector<f64, NU>,
    pub t_final_s: f64,
    /// Switching times per input, increasing.
    pub switch_times: Vec<Vec<f64>>,
    pub max_step_s: f64,
    pub terminal_error_rk4: f64,
    pub terminal_error_adaptive: f64,
    /// The larger of the two.
    pub terminal_error: f64,
    pub iterations: usize,
    pub seconds: f64,
    /// Whether the search met its test (residual below 1e-9, and for `p + 1 > n` the SQP's).
    pub converged: bool,
    /// Why the search's last phase ended (`converged` exactly when [`Stop::converged`]).
    pub stop: Stop,
}

impl<const NU: usize> BangBangSolution<NU> {
    /// The input at `t_s` (the value after a switch at exactly `t_s`).
    pub fn input_at(&self, t_s: f64) -> SVector<f64, NU> {
        SVector::from_fn(|i, _| {
            let n = self.switch_times[i].iter().filter(|&&ts| ts <= t_s).count();
            let s = if n % 2 == 0 { 1.0 } else { -1.0 };
            s * self.pattern.initial_signs[i] * self.bounds[i]
        })
    }

    /// The mean input over `[t0_s, t1_s]` (exact, piece by piece).
    pub fn mean_input(&self, t0_s: f64, t1_s: f64) -> SVector<f64, NU> {
        let len = t1_s - t0_s;
        if len <= 0.0 {
            return self.input_at(t0_s);
        }
        SVector::from_fn(|i, _| {
            let mut cuts: Vec<f64> = self.switch_times[i]
                .iter()
                .copied()
                .filter(|&t| t > t0_s && t < t1_s)
                .collect();
            cuts.insert(0, t0_s);
            cuts.push(t1_s);
            cuts.windows(2)
                .map(|w| (w[1] - w[0]) * self.input_at(0.5 * (w[0] + w[1]))[i])
                .sum::<f64>()
                / len
        })
    }

    /// The control as pieces of constant input `(u, length)` from 0 to `t_f`.
    pub fn pieces(&self) -> Vec<(SVector<f64, NU>, f64)> {
        let mut cuts: Vec<f64> = self
            .switch_times
            .iter()
            .flatten()
            .copied()
            .filter(|&t| t > 0.0 && t < self.t_final_s)
            .collect();
        cuts.sort_by(f64::total_cmp);
        cuts.insert(0, 0.0);
        cuts.push(self.t_final_s);
        cuts.windows(2)
            .filter(|w| w[1] > w[0])
            .map(|w| (self.input_at(0.5 * (w[0] + w[1])), w[1] - w[0]))
            .collect()
    }
}

/// The segments of a bang-bang control given the parameter vector `[switches..., t_f]`,
/// with their sensitivities' structure; switches are clamped to `[0, t_f]`.
pub(crate) fn segments<const NU: usize>(
    pattern: &Pattern<NU>,
    bounds: &SVector<f64, NU>,
    p: &DVector<f64>,
    max_step_s: f64,
) -> Vec<Segment<NU>> {
    let np = p.len();
    let tf = p[np - 1];
    // Events: (time, parameter index or none, input index or none).
    let mut events: Vec<(f64, Option<usize>, Option<usize>)> = Vec::new();
    let mut k = 0;
    for i in 0..NU {
        for _ in 0..pattern.switches[i] {
            let t = p[k];
            let clamped = !(0.0..=tf).contains(&t);
            events.push((t.clamp(0.0, tf), (!clamped).then_some(k), Some(i)));
            k += 1;
        }
    }
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    events.push((tf, Some(np - 1), None));
    let mut u = pattern.initial_signs.component_mul(bounds);
    let mut segs = Vec::with_capacity(events.len());
    let mut prev = (0.0, None);
    for (t, param, input) in events {
        let len = t - prev.0;
        let mut len_grad = Vec::new();
        if let Some(k) = param {
            len_grad.push((k, 1.0));
        }
        if let Some(k) = prev.1 {
            len_grad.push((k, -1.0));
        }
        let steps = if len > 0.0 {
            (len / max_step_s).ceil().max(1.0) as usize
        } else {
            1
        };
        segs.push(Segment {
            u,
            len_s: len.max(0.0),
            steps,
            len_grad,
            u_param: None,
        });
        if let Some(i) = input {
            u[i] = -u[i];
        }
        prev = (t, param);
    }
    segs
}

/// Simulate the parameter vector with sensitivities.
pub fn simulate<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    pattern: &Pattern<NU>,
    p: &DVector<f64>,
    max_step_s: f64,
    rec: Record,
) -> SegSim<NX, NU> {
    let segs = segments(pattern, &tr.bounds, p, max_step_s);
    simulate_segments(model, &tr.x0, &segs, p.len(), rec)
}

fn residual<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    pattern: &Pattern<NU>,
    p: &DVector<f64>,
    max_step_s: f64,
) -> (DVector<f64>, DMatrix<f64>) {
    let sim = simulate(model, tr, pattern, p, max_step_s, Record::default());
    let x = sim.x[sim.x.len() - 1];
    let r = DVector::from_iterator(NX, (x - tr.xf).iter().copied());
    let j = DMatrix::from_fn(NX, p.len(), |a, b| sim.s_final[(a, b)]);
    (r, j)
}

/// Keep `0 <= t_i1 <= ... <= t_ik <= t_f` and `t_f > 0`.
fn project<const NU: usize>(pattern: &Pattern<NU>, p: &mut DVector<f64>) {
    let np = p.len();
    p[np - 1] = p[np - 1].max(1e-6);
    let tf = p[np - 1];
    let mut k = 0;
    for i in 0..NU {
        let n = pattern.switches[i];
        let slice = &mut p.as_mut_slice()[k..k + n];
        for v in slice.iter_mut() {
            *v = v.clamp(0.0, tf);
        }
        slice.sort_by(f64::total_cmp);
        k += n;
    }
}

/// Levenberg-Marquardt on the terminal residual; returns `(p, |r|, iterations, why it
/// ended)` (`Converged`: the residual below 1e-12).
fn levenberg_marquardt<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    pattern: &Pattern<NU>,
    p0: &DVector<f64>,
    max_step_s: f64,
    max_iterations: usize,
    meter: Option<&Meter>,
) -> (DVector<f64>, f64, usize, Stop) {
    let mut p = p0.clone();
    project(pattern, &mut p);
    let (mut r, mut j) = residual(model, tr, pattern, &p, max_step_s);
    let mut cost = r.norm_squared();
    let mut mu = 1e-3;
    let np = p.len();
    let mut it = 0;
    let mut stop = Stop::IterationCap;
    while it < max_iterations && r.norm() > 1e-12 && cost.is_finite() {
        it += 1;
        if let Some(m) = meter {
            m.iteration(p[np - 1], r.norm());
        }
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        let mut accepted = false;
        for _ in 0..30 {
            let mut a = jtj.clone();
            for d in 0..np {
                a[(d, d)] += mu * (jtj[(d, d)] + 1e-9);
            }
            let Some(step) = a.lu().solve(&(-&g)) else {
                mu *= 10.0;
                continue;
            };
            let mut pn = &p + step;
            project(pattern, &mut pn);
            let (rn, jn) = residual(model, tr, pattern, &pn, max_step_s);
            let cn = rn.norm_squared();
            if cn.is_finite() && cn < cost {
                p = pn;
                r = rn;
                j = jn;
                cost = cn;
                mu = (mu / 3.0).max(1e-12);
                accepted = true;
                break;
            }
            mu *= 4.0;
        }
        if !accepted {
            stop = Stop::StepTooSmall;
            break;
        }
    }
    if r.norm() <= 1e-12 {
        stop = Stop::Converged;
    } else if !cost.is_finite() {
        stop = Stop::StepTooSmall;
    }
    (p, r.norm(), it, stop)
}

struct BangBangNlp<'a, const NX: usize, const NU: usize, D: ?Sized> {
    model: &'a D,
    tr: &'a Transfer<NX, NU>,
    pattern: &'a Pattern<NU>,
    max_step_s: f64,
    tf_max: f64,
}

impl<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized> Nlp
    for BangBangNlp<'_, NX, NU, D>
{
    fn dim(&self) -> usize {
        self.pattern.total() + 1
    }

    fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
        let np = self.dim();
        let lo = DVector::zeros(np);
        let mut hi = DVector::from_element(np, self.tf_max);
        hi[np - 1] = self.tf_max;
        (lo, hi)
    }

    fn t_final_s(&self, p: &DVector<f64>) -> f64 {
        p[p.len() - 1]
    }

    fn eval(&mut self, p: &DVector<f64>) -> Result<NlpEval, TimeOptError> {
        let np = p.len();
        let (ceq, jeq) = residual(self.model, self.tr, self.pattern, p, self.max_step_s);
        let mut grad = DVector::zeros(np);
        grad[np - 1] = 1.0;
        // Ordering: t_ij - t_i(j+1) <= 0, t_ik - t_f <= 0.
        let (mut cin, mut rows) = (Vec::new(), Vec::new());
        let mut k = 0;
        for i in 0..NU {
            let n = self.pattern.switches[i];
            for a in 0..n {
                let next = if a + 1 < n { k + a + 1 } else { np - 1 };
                cin.push(p[k + a] - p[next]);
                rows.push((k + a, next));
            }
            k += n;
        }
        let jin = DMatrix::from_fn(cin.len(), np, |r, c| {
            if c == rows[r].0 {
                1.0
            } else if c == rows[r].1 {
                -1.0
            } else {
                0.0
            }
        });
        Ok(NlpEval {
            f: p[np - 1],
            grad,
            ceq,
            jeq,
            cin: DVector::from_vec(cin),
            jin,
        })
    }
}

#[allow(clippy::too_many_arguments)]
fn to_solution<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    pattern: &Pattern<NU>,
    p: &DVector<f64>,
    max_step_s: f64,
    iterations: usize,
    stop: Stop,
    start: Instant,
) -> Result<BangBangSolution<NU>, TimeOptError> {
    let np = p.len();
    let mut switch_times = Vec::with_capacity(NU);
    let mut k = 0;
    for i in 0..NU {
        let mut v: Vec<f64> = p.as_slice()[k..k + pattern.switches[i]].to_vec();
        v.sort_by(f64::total_cmp);
        switch_times.push(v);
        k += pattern.switches[i];
    }
    let (r, _) = residual(model, tr, pattern, p, max_step_s);
    let mut sol = BangBangSolution {
        pattern: *pattern,
        bounds: tr.bounds,
        t_final_s: p[np - 1],
        switch_times,
        max_step_s,
        terminal_error_rk4: r.norm(),
        terminal_error_adaptive: f64::NAN,
        terminal_error: f64::NAN,
        iterations,
        seconds: 0.0,
        converged: stop.converged(),
        stop,
    };
    let x_ad = resimulate_adaptive(model, &tr.x0, &sol.pieces())?;
    sol.terminal_error_adaptive = terminal_error(&x_ad, &tr.xf);
    sol.terminal_error = sol.terminal_error_rk4.max(sol.terminal_error_adaptive);
    sol.seconds = start.elapsed().as_secs_f64();
    Ok(sol)
}

/// The parameter vector of switch times per input and `t_f`.
fn params<const NU: usize>(pattern: &Pattern<NU>, times: &[Vec<f64>], tf: f64) -> DVector<f64> {
    let mut v: Vec<f64> = Vec::with_capacity(pattern.total() + 1);
    for t in times {
        v.extend_from_slice(t);
    }
    v.push(tf);
    DVector::from_vec(v)
}

/// The deterministic starts of the module text.
fn starts<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    pattern: &Pattern<NU>,
) -> Vec<DVector<f64>> {
    let (_, tf0) = default_guess(model, tr, 2);
    let mut out = Vec::new();
    for factor in [1.0, 1.5, 0.75, 2.0] {
        let tf = tf0 * factor;
        for shape in 0..3 {
            let times: Vec<Vec<f64>> = (0..NU)
                .map(|i| {
                    let k = pattern.switches[i];
                    (1..=k)
                        .map(|j| {
                            let s = j as f64 / (k + 1) as f64;
                            let s = match shape {
                                0 => s,
                                1 => s * s,
                                _ => 1.0 - (1.0 - s) * (1.0 - s),
                            };
                            s * tf
                        })
                        .collect()
                })
                .collect();
            out.push(params(pattern, &times, tf));
        }
    }
    out
}

/// Search for a bang-bang control of the given pattern (module text).
pub fn solve<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    pattern: &Pattern<NU>,
    opt: &BangBangOptions,
) -> Result<BangBangSolution<NU>, TimeOptError> {
    let start = Instant::now();
    tr.validate()?;
    if model.impact().is_some() {
        return Err(TimeOptError::Invalid(
            "models with impacts are not supported by the sensitivities".into(),
        ));
    }
    if pattern.initial_signs.iter().any(|s| s.abs() != 1.0) {
        return Err(TimeOptError::Invalid(
            "initial signs must be +1 or -1".into(),
        ));
    }
    if !(opt.max_step_s.is_finite() && opt.max_step_s > 0.0) {
        return Err(TimeOptError::Invalid("max_step_s must be positive".into()));
    }
    if let Some(k) = pattern.switches.iter().find(|&&k| k > MAX_SWITCHES) {
        return Err(TimeOptError::Invalid(format!(
            "switches: {k} is more than the {MAX_SWITCHES} switches an input may have"
        )));
    }
    let np = pattern.total() + 1;
    let tol = 1e-9;
    let mut iterations = 0;
    let p_start = match &opt.guess {
        Some((times, tf)) => {
            if times.len() != NU
                || times
                    .iter()
                    .zip(pattern.switches)
                    .any(|(t, k)| t.len() != k)
            {
                return Err(TimeOptError::Invalid(
                    "the guess must give each input's switch count of times".into(),
                ));
            }
            params(pattern, times, *tf)
        }
        None => {
            // Coarse multi-start.
            let coarse = 4.0 * opt.max_step_s;
            let mut best: Option<(DVector<f64>, f64)> = None;
            for p0 in starts(model, tr, pattern)
                .into_iter()
                .take(opt.max_starts.max(1))
            {
                let (p, err, it, _) = levenberg_marquardt(
                    model,
                    tr,
                    pattern,
                    &p0,
                    coarse,
                    opt.max_iterations,
                    opt.meter,
                );
                iterations += it;
                let ok = err < 1e-7;
                let better = match &best {
                    None => true,
                    Some((bp, be)) => {
                        let bok = *be < 1e-7;
                        match (ok, bok) {
                            (true, false) => true,
                            (true, true) => p[np - 1] < bp[np - 1] - 1e-9,
                            (false, false) => err < *be,
                            (false, true) => false,
                        }
                    }
                };
                if better {
                    best = Some((p, err));
                }
            }
            match best {
                Some((p, _)) => p,
                None => {
                    return Err(TimeOptError::Invalid("no start".into()));
                }
            }
        }
    };
    let (mut p, err, it, lm_stop) = levenberg_marquardt(
        model,
        tr,
        pattern,
        &p_start,
        opt.max_step_s,
        opt.max_iterations,
        opt.meter,
    );
    iterations += it;
    let mut converged = err < tol;
    // The residual's own test is looser than the iteration's (1e-9 against 1e-12).
    let mut stop = if converged { Stop::Converged } else { lm_stop };
    if np > NX && err < 1e-6 {
        let mut nlp = BangBangNlp {
            model,
            tr,
            pattern,
            max_step_s: opt.max_step_s,
            tf_max: 10.0 * p[np - 1],
        };
        let sqp_opt = SqpOptions {
            meter: opt.meter.or(opt.sqp.meter),
            ..opt.sqp
        };
        let r = sqp::solve(&mut nlp, &p, &sqp_opt)?;
        iterations += r.iterations;
        converged = r.converged && r.eval.violation_inf() < 1e-8;
        stop = match r.stop {
            s if s.converged() && !converged => Stop::StepTooSmall,
            s => s,
        };
        p = r.p;
        project(pattern, &mut p);
    }
    let sol = to_solution(
        model,
        tr,
        pattern,
        &p,
        opt.max_step_s,
        iterations,
        stop,
        start,
    )?;
    if sol.terminal_error_rk4 > 1e-6 {
        return Err(TimeOptError::NotConverged(format!(
            "closest bang-bang approach to x_f: {:e} (t_f {} s, switches {:?})",
            sol.terminal_error_rk4, sol.t_final_s, sol.switch_times
        )));
    }
    Ok(sol)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::timeopt::testmodels::DoubleIntegrator;
    use nalgebra::{Vector1, Vector2, Vector4};
    use plant_model::arm::{ArmParams, TwoLinkArm};

    #[test]
    fn switch_time_gradients_match_finite_differences() {
        let arm = TwoLinkArm::new(ArmParams::IBM7535);
        let tr = Transfer {
            x0: Vector4::zeros(),
            xf: Vector4::new(0.975, 0.0, 0.0, 0.0),
            bounds: Vector2::new(25.0, 9.0),
        };
        let pattern = Pattern {
            initial_signs: Vector2::new(1.0, -1.0),
            switches: [1, 2],
        };
        let p = DVector::from_vec(vec![0.54, 0.09, 0.59, 1.08]);
        // A fixed step count per segment: the map is smooth in the times.
        let step = 5e-3;
        let (_, j) = residual(&arm, &tr, &pattern, &p, step);
        let segs = segments(&pattern, &tr.bounds, &p, step);
        let counts: Vec<usize> = segs.iter().map(|s| s.steps).collect();
        let at = |q: &DVector<f64>| {
            let mut s = segments(&pattern, &tr.bounds, q, step);
            for (g, &c) in s.iter_mut().zip(&counts) {
                g.steps = c;
            }
            let sim = simulate_segments(&arm, &tr.x0, &s, q.len(), Record::default());
            sim.x[sim.x.len() - 1]
        };
        for k in 0..p.len() {
            let h = 1e-7;
            let (mut pp, mut pm) = (p.clone(), p.clone());
            pp[k] += h;
            pm[k] -= h;
            let fd = (at(&pp) - at(&pm)) / (2.0 * h);
            let err = (fd - j.column(k)).amax();
            assert!(
                err < 1e-6 * (1.0 + fd.amax()),
                "parameter {k}: {err:e}, fd {fd}"
            );
        }
        // And the continuous formula: d x_f / d t_f = f(x(t_f), u(t_f)).
        let sim = simulate(&arm, &tr, &pattern, &p, step, Record::default());
        let f = plant_model::model::Dynamics::derivative(
            &arm,
            0.0,
            &sim.x[sim.x.len() - 1],
            &Vector2::new(-25.0, -9.0),
        );
        assert!(
            (f - j.column(3)).amax() < 1e-6 * f.amax(),
            "{f} vs {}",
            j.column(3)
        );
    }

    #[test]
    fn double_integrator_bang_bang_is_analytic() {
        // d = 0.5, b = 3: t_f = 2 sqrt(1/6), switch at t_f / 2.
        let tr = Transfer {
            x0: Vector2::zeros(),
            xf: Vector2::new(0.5, 0.0),
            bounds: Vector1::new(3.0),
        };
        let pattern = Pattern {
            initial_signs: Vector1::new(1.0),
            switches: [1],
        };
        let s = solve(
            &DoubleIntegrator,
            &tr,
            &pattern,
            &BangBangOptions::default(),
        )
        .unwrap();
        let tf = 2.0 * (0.5f64 / 3.0).sqrt();
        assert!(s.converged);
        assert!((s.t_final_s - tf).abs() < 1e-9, "{} vs {tf}", s.t_final_s);
        assert!((s.switch_times[0][0] - tf / 2.0).abs() < 1e-9);
        assert!(s.terminal_error < 1e-9, "{}", s.terminal_error);
    }
}
