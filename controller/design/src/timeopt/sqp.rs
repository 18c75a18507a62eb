//! A small dense SQP for the parameter optimizations of this module: minimize `f(p)` subject to
//! `c_eq(p) = 0`, `c_in(p) <= 0` and `lo <= p <= hi`. Two methods, the second continuing where
//! the first ends without converging ([`solve`]):
//!
//! 1. [`line_search`], after Kraft's SLSQP (1988): the QP of the quadratic model with the
//!    linearized constraints within the variable bounds, by the dense dual active-set solver of
//!    [`super::dense_qp`], warm-started from the bounds the last QP held (fixing them leaves a
//!    QP of a few variables where a bang-bang solution holds most inputs at a bound; its KKT
//!    conditions are checked in the full QP); where the linearized constraints are inconsistent
//!    within the bounds, SLSQP's relaxation by one more variable; the l1 merit with a weight
//!    per constraint and a backtracking Armijo search; BFGS with Powell's damping. Its steps
//!    are those of SLSQP, so from a given start it takes about as many iterations (51 from the
//!    default start of the 0.975 rad transfer at N = 20, as scipy's SLSQP).
//! 2. [`trust_region`], where the line search crawls (steps cut to a tenth of the QP step again
//!    and again: derivatives of a non-smooth map, as Coulomb friction's stick-slip band makes
//!    them, mislead its model) or its QPs fail:
//!    - subproblems: the l1-elastic QP of Fletcher's Sl1QP,
//!      `min 1/2 d^T H d + g^T d + rho (sum s+ + sum s- + sum t)` subject to
//!      `c_eq + J_eq d = s+ - s-`, `c_in + J_in d <= t`, `s+, s-, t >= 0`, the variable bounds
//!      and an l-infinity trust region `|d_i| <= Delta` — always feasible, so a far-from-feasible
//!      iterate still gets a step. Solved by the interior-point solver `clarabel` (zero and
//!      non-negative cones).
//!    - `H`: BFGS approximation of the Hessian of the Lagrangian with Powell's damping
//!      (`s^T y >= 0.2 s^T H s`), `y` from the QP's multipliers.
//!    - globalization: the l1 merit `phi = f + rho (|c_eq|_1 + |max(c_in, 0)|_1)` with a
//!      trust-region ratio test on the QP model's predicted reduction, a second-order correction
//!      (a least-norm Newton correction of the equality constraints) against the Maratos
//!      effect, and the penalty `rho` raised tenfold while the QP leaves slack that a larger
//!      penalty removes.

use crate::timeopt::TimeOptError;
use crate::timeopt::dense_qp::{QpError, QpProblem, QpWorkspace};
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

/// Run the SQP from `p0` (clipped into the bounds): the line-search method of [`line_search`];
/// where it ends without converging (its QPs failing, its line search stalling or its
/// iteration cap), the trust-region method of [`trust_region`] goes on from its best point with
/// the iterations left.
pub fn solve(
    nlp: &mut dyn Nlp,
    p0: &DVector<f64>,
    opt: &SqpOptions,
) -> Result<SqpResult, TimeOptError> {
    let first = match line_search(nlp, p0, opt) {
        Ok(r) => r,
        Err(TimeOptError::Qp(_) | TimeOptError::NotConverged(_)) => {
            return trust_region(nlp, p0, opt);
        }
        Err(err) => return Err(err),
    };
    if first.converged || first.iterations >= opt.max_iterations {
        return Ok(first);
    }
    let rest = SqpOptions {
        max_iterations: opt.max_iterations - first.iterations,
        ..*opt
    };
    match trust_region(nlp, &first.p, &rest) {
        Ok(mut second) => {
            let first_better = !second.converged
                && first.eval.violation_inf() <= opt.feas_tol
                && (second.eval.violation_inf() > opt.feas_tol || first.eval.f < second.eval.f);
            second.iterations += first.iterations;
            if first_better {
                return Ok(SqpResult {
                    iterations: second.iterations,
                    stop: second.stop,
                    ..first
                });
            }
            Ok(second)
        }
        Err(_) if first.eval.violation_inf() <= opt.feas_tol => Ok(first),
        Err(e) => Err(e),
    }
}

/// `sum w_eq |c_eq| + sum w_in max(c_in, 0)`.
fn violation_weighted(
    ceq: &DVector<f64>,
    cin: &DVector<f64>,
    w_eq: &DVector<f64>,
    w_in: &DVector<f64>,
) -> f64 {
    ceq.iter()
        .zip(w_eq.iter())
        .map(|(c, w)| w * c.abs())
        .sum::<f64>()
        + cin
            .iter()
            .zip(w_in.iter())
            .map(|(c, w)| w * c.max(0.0))
            .sum::<f64>()
}

/// The l1 merit with a weight per constraint.
fn merit_weighted(e: &NlpEval, w_eq: &DVector<f64>, w_in: &DVector<f64>) -> f64 {
    e.f + violation_weighted(&e.ceq, &e.cin, w_eq, w_in)
}

/// The feasible iterates of a run, for its settled test and its result when it ends elsewhere
/// without converging (an l1-merit step may leave the feasible set it started in).
#[derive(Default)]
struct FeasibleRun {
    /// The objective at the feasible iterations in a row up to the last one.
    objectives: Vec<f64>,
    /// The feasible iterate of least objective.
    best: Option<(DVector<f64>, NlpEval)>,
}

impl FeasibleRun {
    /// Record the iterate `(p, e)`; `true` when the run has settled: feasible at each of
    /// `opt.settle_iterations` iterations in a row with the objective fallen by at most
    /// `settle_rel (1 + |f|)` over them.
    fn record(&mut self, p: &DVector<f64>, e: &NlpEval, opt: &SqpOptions) -> bool {
        if e.violation_inf() > opt.feas_tol {
            self.objectives.clear();
            return false;
        }
        if self.best.as_ref().is_none_or(|(_, b)| e.f < b.f) {
            self.best = Some((p.clone(), e.clone()));
        }
        self.objectives.push(e.f);
        opt.settle_iterations > 0 && self.flat_over(opt.settle_iterations, e.f, opt)
    }

    /// Whether the last `k` feasible iterations lowered the objective to `f` by at most
    /// `settle_rel (1 + |f|)`.
    fn flat_over(&self, k: usize, f: f64, opt: &SqpOptions) -> bool {
        let n = self.objectives.len();
        n > k && self.objectives[n - 1 - k] - f <= opt.settle_rel * (1.0 + f.abs())
    }

    /// The end of a run at `(p, e)`: a step-too-small end at a feasible point where the
    /// objective had stopped falling over [`SETTLE_AT_COLLAPSE`] iterations counts as settled
    /// (reached before its full run of iterations); a run that did not converge returns its
    /// best feasible iterate where that is better than its end.
    fn finish(
        self,
        p: DVector<f64>,
        e: NlpEval,
        converged: bool,
        stop: Stop,
        opt: &SqpOptions,
    ) -> (DVector<f64>, NlpEval, bool, Stop) {
        if stop == Stop::StepTooSmall
            && opt.settle_iterations > 0
            && e.violation_inf() <= opt.feas_tol
            && self.flat_over(SETTLE_AT_COLLAPSE, e.f, opt)
        {
            return (p, e, true, Stop::Settled);
        }
        match self.best {
            Some((bp, be)) if !converged && (e.violation_inf() > opt.feas_tol || be.f < e.f) => {
                (bp, be, converged, stop)
            }
            _ => (p, e, converged, stop),
        }
    }
}

/// The BFGS update of `h` with Powell's damping (`s^T y >= 0.2 s^T H s`: `y` replaced by
/// `theta y + (1 - theta) H s`); `false` where the step gives no update.
fn damped_bfgs(h: &mut DMatrix<f64>, s: &DVector<f64>, y: &DVector<f64>) -> bool {
    let hs = &*h * s;
    let shs = s.dot(&hs);
    if shs <= 1e-300 {
        return false;
    }
    let sy = s.dot(y);
    let theta = if sy >= 0.2 * shs {
        1.0
    } else {
        0.8 * shs / (shs - sy)
    };
    let r = y * theta + &hs * (1.0 - theta);
    let sr = s.dot(&r);
    if sr <= 1e-300 {
        return false;
    }
    *h += &r * r.transpose() / sr - &hs * hs.transpose() / shs;
    true
}

/// The second-order correction after a step to a point whose equality constraints are
/// `ceq_trial`: the least-norm `d_soc = -J^+ c_eq(p + d)` with the Jacobian at `e` (against the
/// Maratos effect); `None` without equality constraints or where `J J^T` is singular.
fn second_order_correction(e: &NlpEval, ceq_trial: &DVector<f64>) -> Option<DVector<f64>> {
    let me = e.ceq.len();
    if me == 0 {
        return None;
    }
    let jj = &e.jeq * e.jeq.transpose() + DMatrix::identity(me, me) * 1e-14;
    let inv = jj.try_inverse()?;
    Some(-(e.jeq.transpose() * (inv * ceq_trial)))
}

/// The QP step of [`line_search`]: warm-started from the last one's bounds ([`solve_warm`]),
/// else the dense dual active-set solver on the whole QP. Where the linearized constraints
/// cannot all hold within the bounds (from a start with every input at a bound, typically),
/// SLSQP's relaxation (Kraft 1988): one more variable `delta` in `[0, 1]` scales the violated
/// constraints' values, `c + J d - delta c = 0` (the equalities and the violated
/// inequalities), with `RELAX_WEIGHT / 2 delta^2` added to the objective — always feasible
/// (`d = 0, delta = 1`), `delta = 0` wherever the constraints can hold; its `delta` is the
/// step's slack.
fn line_search_qp(
    ws: &mut QpWorkspace,
    h: &mut DMatrix<f64>,
    e: &NlpEval,
    lb: &DVector<f64>,
    ub: &DVector<f64>,
    sides: &mut [i8],
) -> Result<QpStep, TimeOptError> {
    let n = h.nrows();
    let b_eq = -&e.ceq;
    let b_in = -&e.cin;
    if let Some(step) = solve_warm(ws, h, e, &b_eq, &b_in, lb, ub, sides) {
        return Ok(step);
    }
    let mut reset = false;
    loop {
        let qp = QpProblem {
            h,
            g: &e.grad,
            a_eq: &e.jeq,
            b_eq: &b_eq,
            a_in: &e.jin,
            b_in: &b_in,
            lo: lb,
            hi: ub,
        };
        match ws.solve(&qp) {
            Ok(sol) => {
                for (i, side) in sides.iter_mut().enumerate() {
                    *side = side_of(sol.mu_lo[i], sol.mu_hi[i]);
                }
                return Ok(QpStep {
                    d: sol.d,
                    lambda_eq: sol.lambda_eq,
                    mu_in: sol.mu_in,
                    slack: 0.0,
                });
            }
            Err(QpError::NotPositiveDefinite) if !reset => {
                *h = DMatrix::identity(n, n);
                reset = true;
            }
            Err(QpError::Infeasible { .. }) => break,
            Err(err) => return Err(TimeOptError::Qp(err.to_string())),
        }
    }
    // Inconsistent: the relaxed QP in (d, delta).
    let me = e.ceq.len();
    let mi = e.cin.len();
    let mut ha = DMatrix::<f64>::zeros(n + 1, n + 1);
    ha.view_mut((0, 0), (n, n)).copy_from(h);
    ha[(n, n)] = RELAX_WEIGHT;
    let mut ga = DVector::<f64>::zeros(n + 1);
    ga.rows_mut(0, n).copy_from(&e.grad);
    let mut a_eq = DMatrix::<f64>::zeros(me, n + 1);
    a_eq.view_mut((0, 0), (me, n)).copy_from(&e.jeq);
    for r in 0..me {
        a_eq[(r, n)] = -e.ceq[r];
    }
    let mut a_in = DMatrix::<f64>::zeros(mi, n + 1);
    a_in.view_mut((0, 0), (mi, n)).copy_from(&e.jin);
    for r in 0..mi {
        if e.cin[r] > 0.0 {
            a_in[(r, n)] = -e.cin[r];
        }
    }
    let mut lo = DVector::<f64>::zeros(n + 1);
    lo.rows_mut(0, n).copy_from(lb);
    let mut hi = DVector::<f64>::from_element(n + 1, 1.0);
    hi.rows_mut(0, n).copy_from(ub);
    let sol = ws
        .solve(&QpProblem {
            h: &ha,
            g: &ga,
            a_eq: &a_eq,
            b_eq: &b_eq,
            a_in: &a_in,
            b_in: &b_in,
            lo: &lo,
            hi: &hi,
        })
        .map_err(|err| TimeOptError::Qp(format!("the relaxed QP: {err}")))?;
    Ok(QpStep {
        d: sol.d.rows(0, n).into_owned(),
        lambda_eq: sol.lambda_eq,
        mu_in: sol.mu_in,
        slack: sol.d[n].max(0.0),
    })
}

/// The weight `rho` of the relaxation variable in `rho / 2 delta^2` (SLSQP's 100, whatever the
/// penalty of the problem's merit: a weight of 1 gives up on the constraints at once).
const RELAX_WEIGHT: f64 = 100.0;

/// The bound a QP solution holds a variable at: -1 the lower, +1 the upper, 0 neither.
fn side_of(mu_lo: f64, mu_hi: f64) -> i8 {
    if mu_lo > 0.0 {
        -1
    } else if mu_hi > 0.0 {
        1
    } else {
        0
    }
}

/// Rounds of [`solve_warm`] that release bounds before it gives up.
const WARM_ROUNDS: usize = 3;

/// The QP warm-started from the bounds active at the last one (`sides`): those variables are
/// fixed at their bounds and the QP of the others solved (a few variables against the
/// constraints, where a bang-bang solution holds most inputs at a bound); the fixed bounds'
/// multipliers follow from stationarity in their rows, and where all have the right sign the
/// reduced solution satisfies the full QP's KKT conditions — its unique minimum, H being
/// positive definite. Bounds with the wrong sign are released and the reduced QP solved again;
/// `None` (the full QP decides) when that does not settle in [`WARM_ROUNDS`] or a reduced QP
/// fails.
#[allow(clippy::too_many_arguments)]
fn solve_warm(
    ws: &mut QpWorkspace,
    h: &DMatrix<f64>,
    e: &NlpEval,
    b_eq: &DVector<f64>,
    b_in: &DVector<f64>,
    lb: &DVector<f64>,
    ub: &DVector<f64>,
    sides: &mut [i8],
) -> Option<QpStep> {
    let n = h.nrows();
    let me = b_eq.len();
    let mi = b_in.len();
    let mut fixed_side: Vec<i8> = (0..n)
        .map(|i| match sides[i] {
            -1 if lb[i].is_finite() => -1,
            1 if ub[i].is_finite() => 1,
            _ => 0,
        })
        .collect();
    for _ in 0..WARM_ROUNDS {
        let free: Vec<usize> = (0..n).filter(|&i| fixed_side[i] == 0).collect();
        let fixed: Vec<usize> = (0..n).filter(|&i| fixed_side[i] != 0).collect();
        if fixed.is_empty() || free.is_empty() {
            return None;
        }
        let dx = DVector::from_iterator(
            fixed.len(),
            fixed
                .iter()
                .map(|&i| if fixed_side[i] < 0 { lb[i] } else { ub[i] }),
        );
        let nf = free.len();
        let hff = DMatrix::from_fn(nf, nf, |r, c| h[(free[r], free[c])]);
        let gf = DVector::from_fn(nf, |r, _| {
            e.grad[free[r]]
                + fixed
                    .iter()
                    .zip(dx.iter())
                    .map(|(&j, v)| h[(free[r], j)] * v)
                    .sum::<f64>()
        });
        let aeq = DMatrix::from_fn(me, nf, |r, c| e.jeq[(r, free[c])]);
        let beq = DVector::from_fn(me, |r, _| {
            b_eq[r]
                - fixed
                    .iter()
                    .zip(dx.iter())
                    .map(|(&j, v)| e.jeq[(r, j)] * v)
                    .sum::<f64>()
        });
        let ain = DMatrix::from_fn(mi, nf, |r, c| e.jin[(r, free[c])]);
        let bin = DVector::from_fn(mi, |r, _| {
            b_in[r]
                - fixed
                    .iter()
                    .zip(dx.iter())
                    .map(|(&j, v)| e.jin[(r, j)] * v)
                    .sum::<f64>()
        });
        let lof = DVector::from_fn(nf, |r, _| lb[free[r]]);
        let hif = DVector::from_fn(nf, |r, _| ub[free[r]]);
        let sol = ws
            .solve(&QpProblem {
                h: &hff,
                g: &gf,
                a_eq: &aeq,
                b_eq: &beq,
                a_in: &ain,
                b_in: &bin,
                lo: &lof,
                hi: &hif,
            })
            .ok()?;
        let mut d = DVector::zeros(n);
        for (r, &i) in free.iter().enumerate() {
            d[i] = sol.d[r];
        }
        for (r, &i) in fixed.iter().enumerate() {
            d[i] = dx[r];
        }
        // The fixed rows' residual of stationarity: their bound's multiplier.
        let mut resid = h * &d + &e.grad;
        if me > 0 {
            resid += e.jeq.transpose() * &sol.lambda_eq;
        }
        if mi > 0 {
            resid += e.jin.transpose() * &sol.mu_in;
        }
        let scale = 1.0 + resid.amax();
        let mut wrong = false;
        for &i in &fixed {
            // Upper: mu_hi = -resid >= 0; lower: mu_lo = resid >= 0.
            let mu = if fixed_side[i] > 0 {
                -resid[i]
            } else {
                resid[i]
            };
            if mu < -1e-9 * scale {
                fixed_side[i] = 0;
                wrong = true;
            }
        }
        if wrong {
            continue;
        }
        for (r, &i) in free.iter().enumerate() {
            sides[i] = side_of(sol.mu_lo[r], sol.mu_hi[r]);
        }
        for &i in &fixed {
            sides[i] = fixed_side[i];
        }
        return Some(QpStep {
            d,
            lambda_eq: sol.lambda_eq,
            mu_in: sol.mu_in,
            slack: 0.0,
        });
    }
    None
}

/// Accepted steps in a row of at most a tenth of the QP step that end [`line_search`].
const CRAWL_STEPS: usize = 5;

/// Armijo's constant of the line search and its smallest step.
const ARMIJO: f64 = 0.1;
const MIN_ALPHA: f64 = 1e-4;

/// The SQP with a line search, after Kraft's SLSQP (1988) and Powell (1978): the QP of the
/// quadratic model with the linearized constraints within the variable bounds (no trust region),
/// solved by the dense dual active-set method of [`super::dense_qp`] (the l1-elastic QP where
/// those constraints are inconsistent); the l1 merit with a weight per constraint,
/// `w_i = max(|lambda_i|, (w_i + |lambda_i|) / 2)`; a backtracking Armijo search along the step
/// (quadratic interpolation, safeguarded to `[0.1, 0.5]` of the last step), with the
/// second-order correction of the equality constraints tried at the full step; BFGS with
/// Powell's damping, reset to the identity when a search fails.
pub(crate) fn line_search(
    nlp: &mut dyn Nlp,
    p0: &DVector<f64>,
    opt: &SqpOptions,
) -> Result<SqpResult, TimeOptError> {
    let n = nlp.dim();
    let (lo, hi) = nlp.bounds();
    let mut p = clip(p0, &lo, &hi);
    let mut e = nlp.eval(&p)?;
    let me = e.ceq.len();
    let mi = e.cin.len();
    let mut h = DMatrix::<f64>::identity(n, n);
    let mut h_fresh = true;
    let mut w_eq = DVector::<f64>::zeros(me);
    let mut w_in = DVector::<f64>::zeros(mi);
    let mut ws = QpWorkspace::new();
    let mut sides = vec![0i8; n];
    let mut short_steps = 0;
    let mut lambda = DVector::zeros(me);
    let mut converged = false;
    let mut stop = Stop::IterationCap;
    let mut run = FeasibleRun::default();
    let mut it = 0;
    while it < opt.max_iterations {
        it += 1;
        if let Some(m) = opt.meter {
            m.iteration(nlp.t_final_s(&p), e.violation_inf());
        }
        let viol = e.violation_inf();
        if run.record(&p, &e, opt) {
            converged = true;
            stop = Stop::Settled;
            break;
        }
        let lb = &lo - &p;
        let ub = &hi - &p;
        let qp = match line_search_qp(&mut ws, &mut h, &e, &lb, &ub, &mut sides) {
            Ok(q) => q,
            Err(err) => {
                if h_fresh {
                    return Err(err);
                }
                h = DMatrix::identity(n, n);
                h_fresh = true;
                continue;
            }
        };
        let d = &qp.d;
        let dnorm = d.amax();
        if viol <= opt.feas_tol && dnorm <= opt.step_tol {
            lambda = qp.lambda_eq;
            converged = true;
            stop = Stop::Converged;
            break;
        }
        for i in 0..me {
            let l = qp.lambda_eq[i].abs();
            w_eq[i] = l.max(0.5 * (w_eq[i] + l));
        }
        for i in 0..mi {
            let l = qp.mu_in[i].abs();
            w_in[i] = l.max(0.5 * (w_in[i] + l));
        }
        let merit_of = |e: &NlpEval| merit_weighted(e, &w_eq, &w_in);
        let phi0 = merit_of(&e);
        // The merit's directional derivative along d, with the linearized violation at d.
        let lin_eq = &e.ceq + &e.jeq * d;
        let lin_in = &e.cin + &e.jin * d;
        let slope = e.grad.dot(d)
            - (violation_weighted(&e.ceq, &e.cin, &w_eq, &w_in)
                - violation_weighted(&lin_eq, &lin_in, &w_eq, &w_in));
        if slope >= 0.0 || !slope.is_finite() {
            // No descent: the model is poor; restart it, or stop where it already was fresh.
            if h_fresh {
                stop = Stop::StepTooSmall;
                break;
            }
            h = DMatrix::identity(n, n);
            h_fresh = true;
            continue;
        }
        let mut alpha = 1.0;
        let mut accepted: Option<(DVector<f64>, NlpEval)> = None;
        while alpha >= MIN_ALPHA {
            let trial = clip(&(&p + d * alpha), &lo, &hi);
            let et = match nlp.eval(&trial) {
                Ok(et) => Some(et),
                Err(TimeOptError::NotConverged(_)) => None,
                Err(err) => return Err(err),
            };
            let phit = et.as_ref().map_or(f64::INFINITY, merit_of);
            if phit <= phi0 + ARMIJO * alpha * slope {
                accepted = et.map(|et| (trial, et));
                break;
            }
            if alpha == 1.0
                && let Some(et) = &et
                && let Some(corr) = second_order_correction(&e, &et.ceq)
            {
                let p2 = clip(&(&trial + corr), &lo, &hi);
                if let Ok(e2) = nlp.eval(&p2)
                    && merit_of(&e2) <= phi0 + ARMIJO * slope
                {
                    accepted = Some((p2, e2));
                    break;
                }
            }
            // Quadratic interpolation of the merit along d, safeguarded.
            let next = if phit.is_finite() {
                let denom = 2.0 * (phit - phi0 - alpha * slope);
                if denom > 0.0 {
                    -slope * alpha * alpha / denom
                } else {
                    0.5 * alpha
                }
            } else {
                0.1 * alpha
            };
            alpha = next.clamp(0.1 * alpha, 0.5 * alpha);
        }
        // A crawl: steps cut to the interpolation's floor again and again, as where the
        // derivatives of a non-smooth map (Coulomb friction's stick-slip band) mislead the
        // model; the trust region of [`solve`] goes on from here.
        if accepted.is_some() && alpha <= 0.1 + 1e-12 {
            short_steps += 1;
            if short_steps >= CRAWL_STEPS {
                if let Some((pn, en)) = accepted {
                    p = pn;
                    e = en;
                }
                stop = Stop::StepTooSmall;
                break;
            }
        } else {
            short_steps = 0;
        }
        let Some((pn, en)) = accepted else {
            if h_fresh {
                stop = Stop::StepTooSmall;
                break;
            }
            h = DMatrix::identity(n, n);
            h_fresh = true;
            continue;
        };
        let y = lagrangian_grad(&en, &qp.lambda_eq, &qp.mu_in)
            - lagrangian_grad(&e, &qp.lambda_eq, &qp.mu_in);
        if damped_bfgs(&mut h, &(&pn - &p), &y) {
            h_fresh = false;
        }
        p = pn;
        e = en;
        lambda = qp.lambda_eq;
    }
    let (p, e, converged, stop) = run.finish(p, e, converged, stop, opt);
    Ok(SqpResult {
        p,
        eval: e,
        iterations: it,
        converged,
        stop,
        lambda_eq: lambda,
    })
}

/// The trust-region SQP of the module text from `p0` (clipped into the bounds).
pub(crate) fn trust_region(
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
    let mut run = FeasibleRun::default();
    let mut it = 0;
    while it < opt.max_iterations {
        it += 1;
        if let Some(m) = opt.meter {
            m.iteration(nlp.t_final_s(&p), e.violation_inf());
        }
        if run.record(&p, &e, opt) {
            converged = true;
            stop = Stop::Settled;
            break;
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
        if accepted.is_none()
            && let Some(corr) = second_order_correction(&e, &et.ceq)
        {
            let p2 = clip(&(&trial + corr), &lo, &hi);
            let e2 = nlp.eval(&p2)?;
            let r2 = (phi0 - merit(&e2, rho)) / pred;
            if r2 >= 0.1 {
                ratio = r2;
                accepted = Some((p2, e2));
            }
        }
        match accepted {
            Some((pn, en)) => {
                let y = lagrangian_grad(&en, &qp.lambda_eq, &qp.mu_in)
                    - lagrangian_grad(&e, &qp.lambda_eq, &qp.mu_in);
                damped_bfgs(&mut h, &(&pn - &p), &y);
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
    let (p, e, converged, stop) = run.finish(p, e, converged, stop, opt);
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

    #[test]
    fn each_method_alone_reaches_the_circle_optimum() {
        let p0 = DVector::from_vec(vec![2.0, 0.5]);
        for (name, r) in [
            (
                "line search",
                line_search(&mut Circle, &p0, &SqpOptions::default()),
            ),
            (
                "trust region",
                trust_region(&mut Circle, &p0, &SqpOptions::default()),
            ),
        ] {
            let r = r.unwrap();
            assert!(r.converged, "{name}: {r:?}");
            assert!(
                (r.p[0] + 1.0).abs() < 1e-7 && (r.p[1] + 1.0).abs() < 1e-7,
                "{name}: {}",
                r.p
            );
        }
    }

    /// The warm-started QP (bounds of the last solution fixed, KKT checked in the full QP)
    /// against the full dual active-set solve, on a bang-bang-like QP: most variables pushed
    /// to a bound by a strong gradient, four equality rows, the gradient then perturbed so that
    /// some bounds must be released.
    #[test]
    fn the_warm_started_qp_is_the_full_qp() {
        let n = 21;
        let mut rng = crate::testing::Lcg(0x2545_f491_4f6c_dd1d);
        let mut rnd = move || rng.uniform(-1.0, 1.0);
        let m = DMatrix::from_fn(n, n, |_, _| rnd());
        let h = &m * m.transpose() * 0.05 + DMatrix::identity(n, n);
        let jeq = DMatrix::from_fn(4, n, |_, _| rnd());
        let ceq = DVector::from_fn(4, |_, _| 0.1 * rnd());
        let lb = DVector::from_element(n, -1.0);
        let ub = DVector::from_element(n, 1.0);
        let mut e = NlpEval {
            f: 0.0,
            grad: DVector::from_fn(n, |_, _| 5.0 * rnd()),
            ceq,
            jeq,
            cin: DVector::zeros(0),
            jin: DMatrix::zeros(0, n),
        };
        let mut ws = QpWorkspace::new();
        let mut sides = vec![0i8; n];
        let mut hh = h.clone();
        let first = line_search_qp(&mut ws, &mut hh, &e, &lb, &ub, &mut sides).unwrap();
        let held = sides.iter().filter(|s| **s != 0).count();
        assert!(held >= 10, "a bang-bang-like QP: {held} bounds held");
        let mut released = 0;
        for k in 0..20 {
            for i in 0..n {
                e.grad[i] += 2.0 * rnd();
            }
            let before = sides.clone();
            let warm = solve_warm(&mut ws, &h, &e, &-&e.ceq, &-&e.cin, &lb, &ub, &mut sides);
            let mut cold_sides = vec![0i8; n];
            let mut hc = h.clone();
            let cold = line_search_qp(&mut ws, &mut hc, &e, &lb, &ub, &mut cold_sides).unwrap();
            if let Some(w) = warm {
                assert!(
                    (&w.d - &cold.d).amax() < 1e-9,
                    "case {k}: {} vs {}",
                    w.d,
                    cold.d
                );
                assert!(
                    (&w.lambda_eq - &cold.lambda_eq).amax() < 1e-7 * (1.0 + cold.lambda_eq.amax()),
                    "case {k}"
                );
                released += before
                    .iter()
                    .zip(&sides)
                    .filter(|(b, s)| **b != 0 && **s != **b)
                    .count();
            } else {
                sides = cold_sides;
            }
        }
        assert!(released > 0, "the perturbations released no bound");
        let _ = first;
    }
}
