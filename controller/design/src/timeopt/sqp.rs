//! A small dense SQP for the parameter optimizations of this module: minimize `f(p)` subject to
//! `c_eq(p) = 0`, `c_in(p) <= 0` and `lo <= p <= hi`.
//!
//! - Subproblems: the l1-elastic QP of Fletcher's Sl1QP,
//!   `min 1/2 d^T H d + g^T d + rho (sum s+ + sum s- + sum t)` subject to
//!   `c_eq + J_eq d = s+ - s-`, `c_in + J_in d <= t`, `s+, s-, t >= 0`, the variable bounds and an
//!   l-infinity trust region `|d_i| <= Delta` — always feasible, so a far-from-feasible iterate
//!   still gets a step. Solved by the interior-point solver `clarabel` (zero and non-negative
//!   cones).
//! - `H`: BFGS approximation of the Hessian of the Lagrangian with Powell's damping
//!   (`s^T y >= 0.2 s^T H s`), `y` from the QP's multipliers.
//! - Globalization: the l1 merit `phi = f + rho (|c_eq|_1 + |max(c_in, 0)|_1)` with a trust-region
//!   ratio test on the QP model's predicted reduction, a second-order correction (a least-norm
//!   Newton correction of the equality constraints) against the Maratos effect, and the penalty
//!   `rho` raised tenfold while the QP leaves slack that a larger penalty removes.

use crate::timeopt::TimeOptError;
use crate::timeopt::progress::{Meter, Stop};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use nalgebra::{DMatrix, DVector};

/// Values and derivatives of the problem at a point.
#[derive(Debug, Clone)]
pub struct NlpEval {
    pub f: f64,
    pub grad: DVector<f64>,
    pub ceq: DVector<f64>,
    pub jeq: DMatrix<f64>,
    pub cin: DVector<f64>,
    pub jin: DMatrix<f64>,
}

impl NlpEval {
    /// `|c_eq|_1 + |max(c_in, 0)|_1`.
    pub fn violation_l1(&self) -> f64 {
        self.ceq.iter().map(|c| c.abs()).sum::<f64>()
            + self.cin.iter().map(|c| c.max(0.0)).sum::<f64>()
    }

    /// `max(|c_eq|_inf, max c_in)`.
    pub fn violation_inf(&self) -> f64 {
        self.ceq
            .iter()
            .map(|c| c.abs())
            .chain(self.cin.iter().map(|c| c.max(0.0)))
            .fold(0.0, f64::max)
    }
}

/// A problem for [`solve`].
pub trait Nlp {
    /// Number of variables.
    fn dim(&self) -> usize;
    /// Variable bounds.
    fn bounds(&self) -> (DVector<f64>, DVector<f64>);
    /// Values and derivatives at `p` (within the bounds).
    fn eval(&mut self, p: &DVector<f64>) -> Result<NlpEval, TimeOptError>;
    /// The final time (s) at `p`, for a progress [`Meter`] (`NaN` if the problem has none).
    fn t_final_s(&self, p: &DVector<f64>) -> f64 {
        let _ = p;
        f64::NAN
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SqpOptions {
    pub max_iterations: usize,
    /// Constraint violation (infinity norm) accepted as feasible.
    pub feas_tol: f64,
    /// Step (infinity norm) below which a feasible point counts as converged.
    pub step_tol: f64,
    /// Initial trust radius (in the problem's variables).
    pub trust_radius: f64,
    /// Initial l1 penalty.
    pub rho: f64,
    /// Where each iteration's final time and violation go (a progress display).
    pub meter: Option<&'static Meter>,
    /// The settled test: feasible at each of this many iterations in a row, over which the
    /// objective fell by at most `settle_rel (1 + |f|)` (0: no such test).
    pub settle_iterations: usize,
    pub settle_rel: f64,
}

impl Default for SqpOptions {
    fn default() -> Self {
        Self {
            max_iterations: 300,
            feas_tol: 1e-9,
            step_tol: 1e-8,
            trust_radius: 0.5,
            rho: 100.0,
            meter: None,
            settle_iterations: 30,
            settle_rel: 1e-7,
        }
    }
}

#[derive(Debug, Clone)]
pub struct SqpResult {
    pub p: DVector<f64>,
    pub eval: NlpEval,
    pub iterations: usize,
    pub converged: bool,
    /// Why the run ended.
    pub stop: Stop,
    /// Multipliers of the equality constraints at the last QP.
    pub lambda_eq: DVector<f64>,
}

fn csc(
    rows: usize,
    cols: usize,
    upper_only: bool,
    get: impl Fn(usize, usize) -> f64,
) -> CscMatrix<f64> {
    let (mut ii, mut jj, mut vv) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..cols {
        for i in 0..rows {
            if upper_only && i > j {
                continue;
            }
            let v = get(i, j);
            if v != 0.0 {
                ii.push(i);
                jj.push(j);
                vv.push(v);
            }
        }
    }
    CscMatrix::new_from_triplets(rows, cols, ii, jj, vv)
}

/// The QP's step, multipliers and total slack.
struct QpStep {
    d: DVector<f64>,
    lambda_eq: DVector<f64>,
    mu_in: DVector<f64>,
    slack: f64,
}

#[allow(clippy::needless_range_loop)]
fn solve_qp(
    h: &DMatrix<f64>,
    e: &NlpEval,
    lb: &DVector<f64>,
    ub: &DVector<f64>,
    rho: f64,
) -> Result<QpStep, TimeOptError> {
    let n = h.nrows();
    let me = e.ceq.len();
    let mi = e.cin.len();
    let nz = n + 2 * me + mi;
    // Objective.
    let p = csc(nz, nz, true, |i, j| {
        if i < n && j < n {
            0.5 * (h[(i, j)] + h[(j, i)])
        } else {
            0.0
        }
    });
    let mut q = vec![rho; nz];
    q[..n].copy_from_slice(e.grad.as_slice());
    // Constraints A z + s = b.
    let rows = me + mi + 2 * n + 2 * me + mi;
    let mut b = vec![0.0; rows];
    let (mut ii, mut jj, mut vv) = (Vec::new(), Vec::new(), Vec::new());
    let mut push = |i: usize, j: usize, v: f64| {
        if v != 0.0 {
            ii.push(i);
            jj.push(j);
            vv.push(v);
        }
    };
    for r in 0..me {
        for c in 0..n {
            push(r, c, e.jeq[(r, c)]);
        }
        push(r, n + r, -1.0);
        push(r, n + me + r, 1.0);
        b[r] = -e.ceq[r];
    }
    for r in 0..mi {
        let row = me + r;
        for c in 0..n {
            push(row, c, e.jin[(r, c)]);
        }
        push(row, n + 2 * me + r, -1.0);
        b[row] = -e.cin[r];
    }
    let base = me + mi;
    for c in 0..n {
        push(base + c, c, 1.0);
        b[base + c] = ub[c];
        push(base + n + c, c, -1.0);
        b[base + n + c] = -lb[c];
    }
    let base = me + mi + 2 * n;
    for k in 0..(2 * me + mi) {
        push(base + k, n + k, -1.0);
    }
    let a = CscMatrix::new_from_triplets(rows, nz, ii, jj, vv);
    let mut cones = Vec::new();
    if me > 0 {
        cones.push(ZeroConeT(me));
    }
    cones.push(NonnegativeConeT(rows - me));
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .build()
        .map_err(|e| TimeOptError::Qp(format!("settings: {e}")))?;
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
        .map_err(|e| TimeOptError::Qp(format!("{e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    if !matches!(
        sol.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ) {
        return Err(TimeOptError::Qp(format!("QP status {:?}", sol.status)));
    }
    let d = DVector::from_iterator(n, sol.x[..n].iter().copied());
    let slack = sol.x[n..].iter().map(|v| v.max(0.0)).sum();
    let lambda_eq = DVector::from_iterator(me, sol.z[..me].iter().copied());
    let mu_in = DVector::from_iterator(mi, sol.z[me..me + mi].iter().copied());
    Ok(QpStep {
        d,
        lambda_eq,
        mu_in,
        slack,
    })
}

fn merit(e: &NlpEval, rho: f64) -> f64 {
    e.f + rho * e.violation_l1()
}

/// The QP model's predicted reduction of the merit for a step `d`.
fn predicted(e: &NlpEval, h: &DMatrix<f64>, d: &DVector<f64>, rho: f64) -> f64 {
    let lin_eq = &e.ceq + &e.jeq * d;
    let lin_in = &e.cin + &e.jin * d;
    let viol_d = lin_eq.iter().map(|c| c.abs()).sum::<f64>()
        + lin_in.iter().map(|c| c.max(0.0)).sum::<f64>();
    -(e.grad.dot(d) + 0.5 * d.dot(&(h * d))) + rho * (e.violation_l1() - viol_d)
}

fn lagrangian_grad(e: &NlpEval, lambda: &DVector<f64>, mu: &DVector<f64>) -> DVector<f64> {
    let mut g = e.grad.clone();
    if !lambda.is_empty() {
        g += e.jeq.transpose() * lambda;
    }
    if !mu.is_empty() {
        g += e.jin.transpose() * mu;
    }
    g
}

fn clip(p: &DVector<f64>, lo: &DVector<f64>, hi: &DVector<f64>) -> DVector<f64> {
    DVector::from_iterator(
        p.len(),
        p.iter()
            .zip(lo.iter().zip(hi.iter()))
            .map(|(&v, (&l, &h))| v.clamp(l, h)),
    )
}

/// The feasible iterations in a row before a collapse of the trust region that make it a
/// settled end (with the objective fallen by at most `settle_rel` over them).
const SETTLE_AT_COLLAPSE: usize = 10;

/// Run the SQP from `p0` (clipped into the bounds).
pub fn solve(
    nlp: &mut dyn Nlp,
    p0: &DVector<f64>,
    opt: &SqpOptions,
) -> Result<SqpResult, TimeOptError> {
    let n = nlp.dim();
    let (lo, hi) = nlp.bounds();
    let mut p = clip(p0, &lo, &hi);
    let mut e = nlp.eval(&p)?;
    let mut h = DMatrix::<f64>::identity(n, n);
    let mut rho = opt.rho;
    let mut delta = opt.trust_radius;
    let mut lambda = DVector::zeros(e.ceq.len());
    let mut converged = false;
    let mut stop = Stop::IterationCap;
    // The objective at the feasible iterations in a row up to this one (the settled test).
    let mut run_of_feasible: Vec<f64> = Vec::new();
    // The feasible iterate of least objective: the result of a run that ends elsewhere
    // without converging (an l1-merit step may leave the feasible set it started in).
    let mut best_feasible: Option<(DVector<f64>, NlpEval)> = None;
    let mut it = 0;
    while it < opt.max_iterations {
        it += 1;
        if let Some(m) = opt.meter {
            m.iteration(nlp.t_final_s(&p), e.violation_inf());
        }
        if e.violation_inf() <= opt.feas_tol {
            if best_feasible.as_ref().is_none_or(|(_, b)| e.f < b.f) {
                best_feasible = Some((p.clone(), e.clone()));
            }
            run_of_feasible.push(e.f);
            let k = opt.settle_iterations;
            if k > 0
                && run_of_feasible.len() > k
                && run_of_feasible[run_of_feasible.len() - 1 - k] - e.f
                    <= opt.settle_rel * (1.0 + e.f.abs())
            {
                converged = true;
                stop = Stop::Settled;
                break;
            }
        } else {
            run_of_feasible.clear();
        }
        let lb = DVector::from_iterator(n, (0..n).map(|i| (lo[i] - p[i]).max(-delta)));
        let ub = DVector::from_iterator(n, (0..n).map(|i| (hi[i] - p[i]).min(delta)));
        let mut qp = match solve_qp(&h, &e, &lb, &ub, rho) {
            Ok(q) => q,
            Err(err) => {
                // A failed QP: reset the Hessian and shrink the region, then give up.
                h = DMatrix::identity(n, n);
                delta *= 0.25;
                if delta < 1e-12 {
                    return Err(err);
                }
                continue;
            }
        };
        // Raise the penalty while that removes slack.
        let mut raises = 0;
        while qp.slack > 1e-9 * (1.0 + e.violation_l1()) && rho < 1e8 && raises < 3 {
            match solve_qp(&h, &e, &lb, &ub, rho * 10.0) {
                Ok(q2) if q2.slack < 0.9 * qp.slack => {
                    rho *= 10.0;
                    qp = q2;
                }
                _ => break,
            }
            raises += 1;
        }
        let d = qp.d.clone();
        let dnorm = d.amax();
        let viol = e.violation_inf();
        let pred = predicted(&e, &h, &d, rho);
        // Converged: feasible, and a step that is small without the trust region holding it.
        if viol <= opt.feas_tol && dnorm <= opt.step_tol && dnorm < 0.5 * delta {
            lambda = qp.lambda_eq;
            converged = true;
            stop = Stop::Converged;
            break;
        }
        if pred <= 0.0 {
            // No predicted progress (the region is too small or H is poor): reset and shrink.
            h = DMatrix::identity(n, n);
            delta *= 0.5;
            if delta < 1e-12 {
                stop = Stop::StepTooSmall;
                break;
            }
            continue;
        }
        let phi0 = merit(&e, rho);
        let trial = clip(&(&p + &d), &lo, &hi);
        let et = nlp.eval(&trial)?;
        let mut ratio = (phi0 - merit(&et, rho)) / pred;
        let mut accepted = (ratio >= 0.1).then(|| (trial.clone(), et.clone()));
        if accepted.is_none() && !e.ceq.is_empty() {
            // Second-order correction: d_soc = -J^+ c_eq(p + d) (least norm).
            let jj = &e.jeq * e.jeq.transpose();
            if let Some(inv) =
                (jj + DMatrix::identity(e.ceq.len(), e.ceq.len()) * 1e-14).try_inverse()
            {
                let corr = -(e.jeq.transpose() * (inv * &et.ceq));
                let p2 = clip(&(&trial + corr), &lo, &hi);
                let e2 = nlp.eval(&p2)?;
                let r2 = (phi0 - merit(&e2, rho)) / pred;
                if r2 >= 0.1 {
                    ratio = r2;
                    accepted = Some((p2, e2));
                }
            }
        }
        match accepted {
            Some((pn, en)) => {
                let s = &pn - &p;
                let y = lagrangian_grad(&en, &qp.lambda_eq, &qp.mu_in)
                    - lagrangian_grad(&e, &qp.lambda_eq, &qp.mu_in);
                let hs = &h * &s;
                let shs = s.dot(&hs);
                let sy = s.dot(&y);
                if shs > 1e-300 {
                    let theta = if sy >= 0.2 * shs {
                        1.0
                    } else {
                        0.8 * shs / (shs - sy)
                    };
                    let r = &y * theta + &hs * (1.0 - theta);
                    let sr = s.dot(&r);
                    if sr > 1e-300 {
                        h += &r * r.transpose() / sr - &hs * hs.transpose() / shs;
                    }
                }
                p = pn;
                e = en;
                lambda = qp.lambda_eq;
                if ratio > 0.75 && dnorm >= 0.9 * delta {
                    delta = (2.0 * delta).min(1e3);
                }
            }
            None => {
                delta = 0.25 * dnorm.min(delta);
                if delta < 1e-12 {
                    stop = Stop::StepTooSmall;
                    break;
                }
            }
        }
    }
    if stop == Stop::StepTooSmall
        && opt.settle_iterations > 0
        && e.violation_inf() <= opt.feas_tol
        && run_of_feasible.len() > SETTLE_AT_COLLAPSE
        && run_of_feasible[run_of_feasible.len() - 1 - SETTLE_AT_COLLAPSE] - e.f
            <= opt.settle_rel * (1.0 + e.f.abs())
    {
        // The trust region collapsed at a feasible point where the objective had stopped
        // falling: the settled end, reached before its full run of iterations.
        converged = true;
        stop = Stop::Settled;
    }
    if !converged
        && let Some((bp, be)) = best_feasible
        && (e.violation_inf() > opt.feas_tol || be.f < e.f)
    {
        p = bp;
        e = be;
    }
    Ok(SqpResult {
        p,
        eval: e,
        iterations: it,
        converged,
        stop,
        lambda_eq: lambda,
    })
}

/// Restore the equality constraints to rounding after an SQP run that stopped close to them:
/// Gauss-Newton least-norm corrections `d = -J_F^+ c_eq` on the variables `F` not at a bound
/// (those at a bound stay), clipped into the bounds, accepted while the violation falls.
pub fn polish_feasibility(
    nlp: &mut dyn Nlp,
    p: &DVector<f64>,
    e: &NlpEval,
    max_steps: usize,
) -> Result<(DVector<f64>, NlpEval), TimeOptError> {
    let (lo, hi) = nlp.bounds();
    let mut p = p.clone();
    let mut e = e.clone();
    for _ in 0..max_steps {
        let viol = e.violation_inf();
        if viol <= 1e-13 || e.ceq.is_empty() {
            break;
        }
        let free: Vec<usize> = (0..p.len())
            .filter(|&i| p[i] > lo[i] + 1e-12 && p[i] < hi[i] - 1e-12)
            .collect();
        if free.is_empty() {
            break;
        }
        let jf = DMatrix::from_fn(e.ceq.len(), free.len(), |r, c| e.jeq[(r, free[c])]);
        let Some(inv) = (&jf * jf.transpose()).try_inverse() else {
            break;
        };
        let df = -(jf.transpose() * (inv * &e.ceq));
        let mut pn = p.clone();
        for (c, &i) in free.iter().enumerate() {
            pn[i] += df[c];
        }
        let pn = clip(&pn, &lo, &hi);
        let en = nlp.eval(&pn)?;
        if en.violation_inf() >= viol {
            break;
        }
        p = pn;
        e = en;
    }
    Ok((p, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min x0 + x1 s.t. x0^2 + x1^2 = 2, -5 <= x <= 5: the optimum is (-1, -1).
    struct Circle;
    impl Nlp for Circle {
        fn dim(&self) -> usize {
            2
        }
        fn bounds(&self) -> (DVector<f64>, DVector<f64>) {
            (
                DVector::from_element(2, -5.0),
                DVector::from_element(2, 5.0),
            )
        }
        fn eval(&mut self, p: &DVector<f64>) -> Result<NlpEval, TimeOptError> {
            Ok(NlpEval {
                f: p[0] + p[1],
                grad: DVector::from_vec(vec![1.0, 1.0]),
                ceq: DVector::from_vec(vec![p[0] * p[0] + p[1] * p[1] - 2.0]),
                jeq: DMatrix::from_row_slice(1, 2, &[2.0 * p[0], 2.0 * p[1]]),
                cin: DVector::from_vec(vec![p[0] - 0.5]),
                jin: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            })
        }
    }

    #[test]
    fn solves_a_small_constrained_problem() {
        let r = solve(
            &mut Circle,
            &DVector::from_vec(vec![2.0, 0.5]),
            &SqpOptions::default(),
        )
        .unwrap();
        assert!(r.converged, "{r:?}");
        assert!(
            (r.p[0] + 1.0).abs() < 1e-7 && (r.p[1] + 1.0).abs() < 1e-7,
            "{}",
            r.p
        );
        // The multiplier of the circle: grad f + lambda grad c = 0 -> lambda = 1/2.
        assert!((r.lambda_eq[0] - 0.5).abs() < 1e-5, "{}", r.lambda_eq);
    }
}
