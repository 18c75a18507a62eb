//! Control parameterization (thesis section VI, eqs [33]-[34]; Goh and Teo 1988).
//!
//! The input is piecewise constant on `N` equal intervals `[t_k, t_k+1)`, `t_k = k t_f / N`,
//! bounded `|u_i(t_k)| <= b_i` [34]; the problem is `min t_f` [8] subject to `x(t_f) = x_f` [9]
//! from the fixed `x(0) = x_0` [6b], and optionally the joint-velocity bounds `|q'_i| <= vmax_i`
//! (the velocity states of the `[positions, velocities]` layout) at the interval boundaries or
//! at every RK4 sub-step point.
//!
//! Decision variables: the `N m` amplitudes scaled by their bounds (`u_i / b_i` in `[-1, 1]`)
//! and `t_f`. The state is integrated with `S` RK4 sub-steps per interval, `h = t_f / (N S)`, and
//! the gradients are exact derivatives of that discrete map ([`super::sens`]):
//! `d x_N / d u_k` and `d x_N / d t_f` (through `d h / d t_f = 1 / (N S)`). The thesis instead
//! fixed `t_f`, minimized a terminal penalty with IMSL's BCPOL and bisected on `t_f`; here `t_f`
//! is a variable of one SQP ([`super::sqp`]).
//!
//! With a fixed final time ([`ParamOptions::fixed_t_final_s`]) the same parameterization is a
//! feasibility problem; its objective is then the small effort term
//! `1e-2 / (N m) sum (u_i / b_i)^2`, which picks a well-defined control among those that reach
//! `x_f` (used to re-plan a reference on a longer, sampled final time:
//! [`super::reference`]).

use crate::timeopt::adaptive::resimulate_adaptive;
use crate::timeopt::progress::Stop;
use crate::timeopt::segments::{Record, Segment, simulate_segments};
use crate::timeopt::sens::jacobians_guarded;
use crate::timeopt::sqp::{self, Nlp, NlpEval, SqpOptions};
use crate::timeopt::{TimeOptError, Transfer, terminal_error};
use nalgebra::{DMatrix, DVector, SVector};
use plant_model::model::Dynamics;
use std::time::Instant;

/// Options of [`solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct ParamOptions {
    /// Number of equal intervals `N`.
    pub intervals: usize,
    /// RK4 sub-steps `S` per interval.
    pub substeps: usize,
    /// Bounds on the velocity states (second half of the state), one per velocity.
    pub vmax: Option<Vec<f64>>,
    /// Enforce the velocity bounds at every sub-step point instead of the interval boundaries.
    pub vmax_every_substep: bool,
    /// Solve for this final time instead of minimizing it.
    pub fixed_t_final_s: Option<f64>,
    pub sqp: SqpOptions,
}

impl Default for ParamOptions {
    fn default() -> Self {
        Self {
            intervals: 20,
            substeps: 10,
            vmax: None,
            vmax_every_substep: false,
            fixed_t_final_s: None,
            sqp: SqpOptions::default(),
        }
    }
}

/// Where the SQP starts.
#[derive(Debug, Clone, PartialEq)]
pub enum InitialGuess<const NU: usize> {
    /// The rest-to-rest guess of the module [`super`] text, with the deterministic multi-start.
    Default,
    /// Inputs per interval and a final time (the number of inputs must equal `N`).
    Controls {
        u: Vec<SVector<f64, NU>>,
        t_final_s: f64,
    },
}

/// A piecewise-constant time-optimal control.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSolution<const NX: usize, const NU: usize> {
    pub t_final_s: f64,
    /// The input on each interval.
    pub u: Vec<SVector<f64, NU>>,
    pub substeps: usize,
    /// `|x(t_f) - x_f|` of the RK4 model the optimizer used.
    pub terminal_error_rk4: f64,
    /// `|x(t_f) - x_f|` re-simulated with the adaptive Dormand-Prince integrator.
    pub terminal_error_adaptive: f64,
    /// The larger of the two: the terminal error reported.
    pub terminal_error: f64,
    /// SQP iterations (summed over the multi-start attempts).
    pub iterations: usize,
    pub seconds: f64,
    /// Whether the SQP met its convergence test (feasible and stationary).
    pub converged: bool,
    /// Why the SQP run that gave this solution ended (`converged` exactly when it counts as
    /// converged: [`Stop::converged`]).
    pub stop: Stop,
    /// The sub-step grid (from 0 to `t_f`) and the states there.
    pub t_grid_s: Vec<f64>,
    pub x_grid: Vec<SVector<f64, NX>>,
    /// Largest `|velocity|` per velocity state on the sub-step grid.
    pub max_velocity: Vec<f64>,
}

struct ParamNlp<'a, const NX: usize, const NU: usize, D: ?Sized> {
    model: &'a D,
    tr: &'a Transfer<NX, NU>,
    opt: &'a ParamOptions,
    tf_bounds: (f64, f64),
}

impl<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized> ParamNlp<'_, NX, NU, D> {
    fn n_params(&self) -> usize {
        self.opt.intervals * NU + 1
    }

    fn segments(&self, p: &DVector<f64>) -> Vec<Segment<NU>> {
        let n = self.opt.intervals;
        let tf = p[n * NU];
        let len_grad = if self.opt.fixed_t_final_s.is_some() {
            Vec::new()
        } else {
            vec![(n * NU, 1.0 / n as f64)]
        };
        (0..n)
            .map(|k| Segment {
                u: SVector::<f64, NU>::from_fn(|i, _| p[k * NU + i] * self.tr.bounds[i]),
                len_s: tf / n as f64,
                steps: self.opt.substeps,
                len_grad: len_grad.clone(),
                u_param: Some((k * NU, self.tr.bounds)),
            })
            .collect()
    }
}

impl<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized> Nlp
    for ParamNlp<'_, NX, NU, D>
{
    fn dim(&self) -> usize {
        self.n_params()
    }

    fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
        let np = self.n_params();
        let mut lo = DVector::from_element(np, -1.0);
        let mut hi = DVector::from_element(np, 1.0);
        lo[np - 1] = self.tf_bounds.0;
        hi[np - 1] = self.tf_bounds.1;
        (lo, hi)
    }

    fn t_final_s(&self, p: &DVector<f64>) -> f64 {
        p[self.n_params() - 1]
    }

    fn eval(&mut self, p: &DVector<f64>) -> Result<NlpEval, TimeOptError> {
        let np = self.n_params();
        let segs = self.segments(p);
        let vel = self.opt.vmax.as_ref();
        let sim = simulate_segments(
            self.model,
            &self.tr.x0,
            &segs,
            np,
            Record {
                sens_all: vel.is_some(),
                transition: false,
            },
        );
        let x_end = sim.x[sim.x.len() - 1];
        if x_end.iter().any(|v| !v.is_finite()) {
            return Err(TimeOptError::NotConverged(
                "the simulated state is not finite".into(),
            ));
        }
        let ceq = DVector::from_iterator(NX, (x_end - self.tr.xf).iter().copied());
        let jeq = DMatrix::from_fn(NX, np, |i, j| sim.s_final[(i, j)]);
        let (f, grad) = if self.opt.fixed_t_final_s.is_some() {
            let w = 1e-2 / (self.opt.intervals * NU) as f64;
            let mut g = DVector::zeros(np);
            let mut f = 0.0;
            for j in 0..np - 1 {
                f += 0.5 * w * p[j] * p[j];
                g[j] = w * p[j];
            }
            (f, g)
        } else {
            let mut g = DVector::zeros(np);
            g[np - 1] = 1.0;
            (p[np - 1], g)
        };
        let (mut cin, mut jin_rows) = (Vec::new(), Vec::new());
        if let Some(vmax) = vel {
            let half = NX / 2;
            let stride = if self.opt.vmax_every_substep {
                1
            } else {
                self.opt.substeps.max(1)
            };
            for k in (stride..sim.x.len()).step_by(stride) {
                for (i, &vm) in vmax.iter().enumerate() {
                    let j = half + i;
                    let v = sim.x[k][j];
                    let row: Vec<f64> = (0..np).map(|c| sim.s_all[k][(j, c)]).collect();
                    cin.push(v - vm);
                    jin_rows.push(row.clone());
                    cin.push(-v - vm);
                    jin_rows.push(row.iter().map(|r| -r).collect());
                }
            }
        }
        let jin = DMatrix::from_fn(cin.len(), np, |i, j| jin_rows[i][j]);
        Ok(NlpEval {
            f,
            grad,
            ceq,
            jeq,
            cin: DVector::from_vec(cin),
            jin,
        })
    }
}

/// The rest-to-rest guess: `(scaled inputs per interval, t_f)`, see the module [`super`] text.
pub fn default_guess<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    intervals: usize,
) -> (Vec<SVector<f64, NU>>, f64) {
    // df/du with every input at its bound the way its joint must go: at rest under Coulomb
    // friction a zero input sticks and has no effect to first order.
    let push = SVector::<f64, NU>::from_fn(|i, _| {
        let dq = if NX == 2 * NU {
            tr.xf[i] - tr.x0[i]
        } else {
            0.0
        };
        if dq < 0.0 {
            -tr.bounds[i]
        } else {
            tr.bounds[i]
        }
    });
    let (_, b) = jacobians_guarded(model, 0.0, &tr.x0, &push);
    let mut tf = 0.0f64;
    let mut dir = SVector::<f64, NU>::zeros();
    if NX == 2 * NU {
        for i in 0..NU {
            let dq = tr.xf[i] - tr.x0[i];
            let acc = b[(NU + i, i)].abs() * tr.bounds[i];
            if dq != 0.0 && acc > 0.0 {
                tf = tf.max(2.0 * (dq.abs() / acc).sqrt());
                dir[i] = dq.signum() * (b[(NU + i, i)]).signum();
            }
        }
    }
    if !(tf.is_finite() && tf > 0.0) {
        tf = 1.0;
    }
    let u = (0..intervals)
        .map(|k| {
            if 2 * k < intervals {
                dir
            } else if 2 * k + 1 == intervals {
                SVector::zeros()
            } else {
                -dir
            }
        })
        .collect();
    (u, tf)
}

/// The most intervals N of a control parameterization (`trajopt --intervals`): the SQP's
/// variables are the N x m inputs and the final time, its sensitivities n x (N m + 1).
pub const MAX_INTERVALS: usize = 10_000;

/// The most RK4 steps (intervals x sub-steps) of a control parameterization.
pub const MAX_RK4_STEPS: usize = 1_000_000;

fn validate(opt: &ParamOptions, nx: usize) -> Result<(), TimeOptError> {
    let bad = |m: String| Err(TimeOptError::Invalid(m));
    if opt.intervals == 0 || opt.substeps == 0 {
        return bad("intervals and substeps must be at least 1".into());
    }
    if opt.intervals > MAX_INTERVALS {
        return bad(format!(
            "intervals: {} is more than the {MAX_INTERVALS} intervals of a parameterization",
            opt.intervals
        ));
    }
    if opt.intervals.saturating_mul(opt.substeps) > MAX_RK4_STEPS {
        return bad(format!(
            "intervals x substeps = {} x {} is more than {MAX_RK4_STEPS} RK4 steps",
            opt.intervals, opt.substeps
        ));
    }
    if let Some(v) = &opt.vmax {
        if !nx.is_multiple_of(2) || v.len() != nx / 2 {
            return bad(format!(
                "velocity bounds need the [positions, velocities] layout: {} bounds for {} \
                 states",
                v.len(),
                nx
            ));
        }
        if v.iter().any(|b| !(b.is_finite() && *b > 0.0)) {
            return bad("velocity bounds must be positive and finite".into());
        }
    }
    if let Some(t) = opt.fixed_t_final_s
        && !(t.is_finite() && t > 0.0)
    {
        return bad(format!("the fixed final time must be positive, is {t}"));
    }
    Ok(())
}

/// Solve the parameterized time-optimal problem (module text).
pub fn solve<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    opt: &ParamOptions,
    guess: &InitialGuess<NU>,
) -> Result<ParamSolution<NX, NU>, TimeOptError> {
    let start = Instant::now();
    check(model, tr, opt)?;
    let n = opt.intervals;
    let (u0, tf0, starts): (Vec<SVector<f64, NU>>, f64, Vec<f64>) = match guess {
        InitialGuess::Default => {
            let (u, tf) = default_guess(model, tr, n);
            (u, tf, vec![1.5, 2.2, 1.0, 3.0])
        }
        InitialGuess::Controls { u, t_final_s } => {
            if u.len() != n {
                return Err(TimeOptError::Invalid(format!(
                    "the initial guess has {} intervals, the problem {n}",
                    u.len()
                )));
            }
            let scaled = u
                .iter()
                .map(|v| v.component_div(&tr.bounds).map(|s| s.clamp(-1.0, 1.0)))
                .collect();
            (scaled, *t_final_s, vec![1.0, 1.3, 0.8, 1.8])
        }
    };
    let starts = match opt.fixed_t_final_s {
        Some(_) => vec![1.0],
        None => starts,
    };
    let mut best: Option<(sqp::SqpResult, bool)> = None;
    let mut iterations = 0;
    for factor in starts {
        let tf_start = opt.fixed_t_final_s.unwrap_or(tf0 * factor);
        let tf_bounds = match opt.fixed_t_final_s {
            Some(t) => (t, t),
            None => (1e-3 * tf0, 100.0 * tf0 * factor),
        };
        let mut nlp = ParamNlp {
            model,
            tr,
            opt,
            tf_bounds,
        };
        let mut p0 = DVector::zeros(n * NU + 1);
        for (k, uk) in u0.iter().enumerate() {
            for i in 0..NU {
                p0[k * NU + i] = uk[i];
            }
        }
        p0[n * NU] = tf_start;
        let Some(r) = run_sqp(&mut nlp, &p0, &opt.sqp)? else {
            continue;
        };
        iterations += r.iterations;
        let feasible = r.eval.violation_inf() <= 1e-7;
        let better = match &best {
            None => true,
            Some((b, bf)) => match (feasible, *bf) {
                (true, false) => true,
                (true, true) => r.eval.f < b.eval.f - 1e-12,
                (false, false) => r.eval.violation_inf() < b.eval.violation_inf(),
                (false, true) => false,
            },
        };
        let done = r.converged;
        if better {
            best = Some((r, feasible));
        }
        if done {
            break;
        }
    }
    let Some((r, feasible)) = best else {
        return Err(TimeOptError::NotConverged(
            "every SQP start failed in its QP subproblems".into(),
        ));
    };
    if !feasible {
        return Err(TimeOptError::NotConverged(format!(
            "closest approach to x_f: {:e} after {iterations} iterations",
            r.eval.violation_inf()
        )));
    }
    let tf = r.p[n * NU];
    let u: Vec<SVector<f64, NU>> = (0..n)
        .map(|k| {
            SVector::<f64, NU>::from_fn(|i, _| {
                (r.p[k * NU + i] * tr.bounds[i]).clamp(-tr.bounds[i], tr.bounds[i])
            })
        })
        .collect();
    finish(model, tr, opt, tf, u, iterations, r.stop, start)
}

/// One SQP run from `p0`, its end polished to feasibility when it stopped close to it; `None`
/// when the QP subproblems or the simulation failed (a start that leads nowhere).
fn run_sqp(
    nlp: &mut dyn Nlp,
    p0: &DVector<f64>,
    opt: &SqpOptions,
) -> Result<Option<sqp::SqpResult>, TimeOptError> {
    match sqp::solve(nlp, p0, opt) {
        Ok(mut r) => {
            if r.eval.violation_inf() < 1e-4 {
                let (p, e) = sqp::polish_feasibility(nlp, &r.p, &r.eval, 20)?;
                r.p = p;
                r.eval = e;
            }
            Ok(Some(r))
        }
        Err(TimeOptError::Qp(_) | TimeOptError::NotConverged(_)) => Ok(None),
        Err(e) => Err(e),
    }
}

/// The end of one free-final-time SQP run of [`run_from`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Run<const NU: usize> {
    /// Scaled inputs `u_i / b_i` per interval.
    pub u_scaled: Vec<SVector<f64, NU>>,
    pub t_final_s: f64,
    /// `max(|c_eq|_inf, max c_in)` at the end.
    pub violation: f64,
    pub iterations: usize,
    pub converged: bool,
    pub stop: Stop,
}

/// The violation a [`Run`] may have to count as feasible (as [`solve`]'s).
pub(crate) const FEASIBLE: f64 = 1e-7;

/// One SQP run of the free-final-time problem (`opt.fixed_t_final_s` must be `None`) from the
/// scaled inputs `u_scaled` (one per interval, clamped into `[-1, 1]`) and `tf_start`, with
/// `t_f` bounded by `tf_bounds`. `None`: the run failed in its QP subproblems.
pub(crate) fn run_from<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    opt: &ParamOptions,
    u_scaled: &[SVector<f64, NU>],
    tf_start: f64,
    tf_bounds: (f64, f64),
) -> Result<Option<Run<NU>>, TimeOptError> {
    let n = opt.intervals;
    debug_assert!(opt.fixed_t_final_s.is_none() && u_scaled.len() == n);
    let mut nlp = ParamNlp {
        model,
        tr,
        opt,
        tf_bounds,
    };
    let mut p0 = DVector::zeros(n * NU + 1);
    for (k, uk) in u_scaled.iter().enumerate() {
        for i in 0..NU {
            p0[k * NU + i] = uk[i].clamp(-1.0, 1.0);
        }
    }
    p0[n * NU] = tf_start;
    Ok(run_sqp(&mut nlp, &p0, &opt.sqp)?.map(|r| Run {
        u_scaled: (0..n)
            .map(|k| SVector::<f64, NU>::from_fn(|i, _| r.p[k * NU + i]))
            .collect(),
        t_final_s: r.p[n * NU],
        violation: r.eval.violation_inf(),
        iterations: r.iterations,
        converged: r.converged,
        stop: r.stop,
    }))
}

/// The solution of a run: the inputs unscaled, clamped into the bounds, and [`finish`]ed.
pub(crate) fn solution_of<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    opt: &ParamOptions,
    run: &Run<NU>,
    iterations: usize,
    start: Instant,
) -> Result<ParamSolution<NX, NU>, TimeOptError> {
    let u = run
        .u_scaled
        .iter()
        .map(|s| {
            SVector::<f64, NU>::from_fn(|i, _| {
                (s[i] * tr.bounds[i]).clamp(-tr.bounds[i], tr.bounds[i])
            })
        })
        .collect();
    finish(
        model,
        tr,
        opt,
        run.t_final_s,
        u,
        iterations,
        run.stop,
        start,
    )
}

/// Check a problem's options and transfer as [`solve`] does.
pub(crate) fn check<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    opt: &ParamOptions,
) -> Result<(), TimeOptError> {
    tr.validate()?;
    validate(opt, NX)?;
    if model.impact().is_some() {
        return Err(TimeOptError::Invalid(
            "models with impacts are not supported by the sensitivities".into(),
        ));
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn finish<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    opt: &ParamOptions,
    tf: f64,
    u: Vec<SVector<f64, NU>>,
    iterations: usize,
    stop: Stop,
    start: Instant,
) -> Result<ParamSolution<NX, NU>, TimeOptError> {
    let n = opt.intervals;
    let segs: Vec<Segment<NU>> = u
        .iter()
        .map(|uk| Segment {
            u: *uk,
            len_s: tf / n as f64,
            steps: opt.substeps,
            len_grad: Vec::new(),
            u_param: None,
        })
        .collect();
    let sim = simulate_segments(model, &tr.x0, &segs, 0, Record::default());
    let x_end = sim.x[sim.x.len() - 1];
    let e_rk4 = terminal_error(&x_end, &tr.xf);
    let pieces: Vec<(SVector<f64, NU>, f64)> = u.iter().map(|uk| (*uk, tf / n as f64)).collect();
    let x_ad = resimulate_adaptive(model, &tr.x0, &pieces)?;
    let e_ad = terminal_error(&x_ad, &tr.xf);
    let mut max_velocity = Vec::new();
    if NX.is_multiple_of(2) {
        for j in NX / 2..NX {
            max_velocity.push(sim.x.iter().map(|x| x[j].abs()).fold(0.0, f64::max));
        }
    }
    Ok(ParamSolution {
        t_final_s: tf,
        u,
        substeps: opt.substeps,
        terminal_error_rk4: e_rk4,
        terminal_error_adaptive: e_ad,
        terminal_error: e_rk4.max(e_ad),
        iterations,
        seconds: start.elapsed().as_secs_f64(),
        converged: stop.converged(),
        stop,
        t_grid_s: sim.t_s,
        x_grid: sim.x,
        max_velocity,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::timeopt::testmodels::{DoubleIntegrator, DoubleIntegratorNumeric};
    use nalgebra::{Vector1, Vector2, Vector4};
    use plant_model::arm::{ArmParams, TwoLinkArm};

    /// Finite differences of the terminal state against the exact RK4-map sensitivities.
    #[test]
    fn terminal_sensitivities_match_finite_differences() {
        let arm = TwoLinkArm::new(ArmParams::IBM7535);
        let tr = Transfer {
            x0: Vector4::new(0.1, -0.2, 0.3, 0.0),
            xf: Vector4::new(0.975, 0.0, 0.0, 0.0),
            bounds: Vector2::new(25.0, 9.0),
        };
        let opt = ParamOptions {
            intervals: 5,
            substeps: 4,
            ..ParamOptions::default()
        };
        let mut nlp = ParamNlp {
            model: &arm,
            tr: &tr,
            opt: &opt,
            tf_bounds: (0.1, 10.0),
        };
        let np = nlp.dim();
        let p = DVector::from_fn(np, |i, _| {
            if i == np - 1 {
                1.1
            } else {
                0.9 * (0.7 * i as f64 + 0.3).sin()
            }
        });
        let e = nlp.eval(&p).unwrap();
        for j in 0..np {
            let h = 1e-6;
            let (mut pp, mut pm) = (p.clone(), p.clone());
            pp[j] += h;
            pm[j] -= h;
            let fd = (nlp.eval(&pp).unwrap().ceq - nlp.eval(&pm).unwrap().ceq) / (2.0 * h);
            let err = (fd - e.jeq.column(j)).amax();
            assert!(
                err < 1e-7 * (1.0 + e.jeq.column(j).amax()),
                "column {j}: {err:e}"
            );
        }
    }

    #[test]
    fn double_integrator_reaches_the_analytic_minimum_time() {
        // d = 1, b = 2: t_f = 2 sqrt(1/2) = 1.41421; with an even N the switch lies on a boundary,
        // so the piecewise-constant optimum equals the bang-bang one.
        let tr = Transfer {
            x0: Vector2::zeros(),
            xf: Vector2::new(1.0, 0.0),
            bounds: Vector1::new(2.0),
        };
        let opt = ParamOptions {
            intervals: 10,
            substeps: 4,
            ..ParamOptions::default()
        };
        let want = 2.0 * 0.5f64.sqrt();
        for numeric in [false, true] {
            let s = if numeric {
                solve(&DoubleIntegratorNumeric, &tr, &opt, &InitialGuess::Default)
            } else {
                solve(&DoubleIntegrator, &tr, &opt, &InitialGuess::Default)
            }
            .unwrap();
            assert!(s.converged, "numeric {numeric}: {s:?}");
            assert!(
                (s.t_final_s - want).abs() < 1e-6,
                "{} vs {want}",
                s.t_final_s
            );
            for (k, u) in s.u.iter().enumerate() {
                let expect = if k < 5 { 2.0 } else { -2.0 };
                assert!((u[0] - expect).abs() < 1e-5, "interval {k}: {}", u[0]);
            }
            assert!(s.terminal_error < 1e-8, "{}", s.terminal_error);
        }
    }

    #[test]
    fn velocity_bounds_hold_and_cost_time() {
        let tr = Transfer {
            x0: Vector2::zeros(),
            xf: Vector2::new(1.0, 0.0),
            bounds: Vector1::new(2.0),
        };
        let opt = ParamOptions {
            intervals: 12,
            substeps: 4,
            vmax: Some(vec![1.0]),
            vmax_every_substep: true,
            ..ParamOptions::default()
        };
        let s = solve(&DoubleIntegrator, &tr, &opt, &InitialGuess::Default).unwrap();
        assert!(s.max_velocity[0] <= 1.0 + 1e-7, "{:?}", s.max_velocity);
        // Accelerate to 1 m/s in 0.5 s, cruise, decelerate: 0.5 + 0.75 + 0.5 = 1.5 s at best.
        assert!(s.t_final_s >= 1.5 - 1e-6, "{}", s.t_final_s);
        assert!(s.t_final_s < 1.6, "{}", s.t_final_s);
        assert!(s.terminal_error < 1e-7);
    }

    /// Counts beyond the bounds are refused, and a product that overflows is not wrapped.
    #[test]
    fn intervals_and_substeps_beyond_their_bounds_are_refused() {
        let with = |intervals, substeps| ParamOptions {
            intervals,
            substeps,
            ..ParamOptions::default()
        };
        let msg = |o: &ParamOptions| validate(o, 4).unwrap_err().to_string();
        assert!(
            msg(&with(1 << 61, 10))
                .contains("intervals: 2305843009213693952 is more than the 10000"),
            "{}",
            msg(&with(1 << 61, 10))
        );
        assert!(msg(&with(10_000, 1 << 61)).contains("is more than 1000000 RK4 steps"));
        assert!(msg(&with(10_000, usize::MAX)).contains("is more than 1000000 RK4 steps"));
        assert!(validate(&with(MAX_INTERVALS, 100), 4).is_ok());
    }
}
