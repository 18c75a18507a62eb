//! A dense, strictly convex QP solver by the dual active-set method of Goldfarb and Idnani:
//! D. Goldfarb, A. Idnani, "A numerically stable dual method for solving strictly convex
//! quadratic programs", Math. Programming 27 (1983) 1–33. The same algorithm as Turlach's
//! `qpgen2` (R's and Python's `quadprog`), written for the SQP subproblems of this module: a
//! few tens to a few hundred variables, a few equality rows, up to a few hundred inequalities,
//! most of them simple variable bounds.
//!
//! # Problem
//!
//! `min 1/2 d^T H d + g^T d` subject to `A_eq d = b_eq`, `A_in d <= b_in`, `lo <= d <= hi`, with
//! `H` symmetric positive definite (only its symmetric part `(H + H^T) / 2` is used). Inside,
//! every constraint is written `n^T d >= b` (Goldfarb and Idnani's form): a row `a^T d <= b`
//! becomes `(-a)^T d >= -b`, a finite lower bound has the normal `e_i`, a finite upper bound
//! `-e_i` (infinite bounds are no constraints at all).
//!
//! # Algorithm
//!
//! A dual method: it starts at the unconstrained minimum `d = -H^-1 g`, which is dual feasible
//! (all multipliers zero), and adds violated constraints one at a time, keeping the iterate
//! the minimum over the *active* set `A` with non-negative multipliers; the dual objective
//! rises with every step of positive length, so no active set repeats (barring degeneracy)
//! and the first primal feasible iterate is the solution.
//!
//! - `H = L L^T` (Cholesky), `J = L^-T`, so `J^T H J = I`: the columns of `J` are an
//!   `H`-orthonormal basis. With the `q` active normals `N` (`n x q`), `J` is kept as
//!   `J = L^-T Q` (`Q` orthogonal) such that `J^T N = [R; 0]`, `R` (`q x q`) upper triangular:
//!   the QR factorization of `L^-1 N`. Write `J = [J1 J2]` (first `q` columns, the rest).
//! - Step directions for a violated constraint `n+` (slack `s = n+^T d - b < 0`): with
//!   `v = J^T n+ = [v1; v2]`, the primal direction is `z = J2 v2 = J2 J2^T n+` (`H^-1 n+`
//!   restricted to the null space of the active normals: how the minimizer on the active set
//!   moves per unit of the new multiplier; `n+^T z = |v2|^2`) and the dual direction
//!   `r = R^-1 v1` (how the active multipliers must change per unit of the new one).
//! - Full step `t2 = -s / n+^T z` makes `n+` active. Partial step `t1 = min u_j / r_j` over the
//!   active *inequalities* with `r_j > 0`: the largest step that keeps their multipliers
//!   non-negative. The step is `t = min(t1, t2)`: `d += t z`, `u -= t r`, `u+ += t`. On a full
//!   step `n+` joins `A` (`J` rotated by Givens rotations that zero `v2` below its first entry,
//!   `R` gains the column `[v1; +-|v2|]`); on a partial step the constraint that limited it leaves
//!   `A` (its column removed from `R`, the Hessenberg remainder restored to triangular by Givens
//!   rotations applied to `R`'s rows and `J`'s columns) and the same `n+` is tried again.
//! - `z = 0` (`v2 = 0` up to a relative tolerance): `n+` is linearly dependent on the active
//!   normals; only a dual step (`t = t1`, dropping a constraint) can help, and if no active
//!   inequality has `r_j > 0` the constraints are infeasible (Goldfarb and Idnani's step 2(c)).
//! - Equality rows are added first, in order, each with its sign chosen so that its violation
//!   is positive (`n = -a` when `a^T d > b`), then treated as an inequality that is never
//!   dropped: their multipliers may take any sign and do not enter the partial step. A row that
//!   is dependent on the equalities before it is skipped if it holds (redundant) and is
//!   infeasible otherwise.
//! - Then, repeatedly, the most violated inequality or bound (violation divided by the norm of
//!   its normal) beyond the relative tolerance `1e-11 (1 + |b| + |n| |d|_inf)` is added, until
//!   none is violated.
//!
//! A bound's normal is `+-e_i`, so `J^T n = +-(row i of J)`: no matrix-vector product. The cost
//! of an active-set change is `O(n^2)` (the rotations of `J`), that of the start `O(n^3)` (the
//! Cholesky factorization and `L^-T`). [`QpWorkspace`] keeps the buffers between solves.

use nalgebra::{DMatrix, DVector};

/// Problem: minimize `1/2 d^T H d + g^T d` subject to
/// `A_eq d = b_eq`, `A_in d <= b_in`, `lo <= d <= hi` (`lo_i` may be `-inf`, `hi_i` `+inf`).
pub(crate) struct QpProblem<'a> {
    /// `n x n`, symmetric positive definite (only this case).
    pub h: &'a DMatrix<f64>,
    pub g: &'a DVector<f64>,
    /// `me x n` (`me` may be 0).
    pub a_eq: &'a DMatrix<f64>,
    pub b_eq: &'a DVector<f64>,
    /// `mi x n` (`mi` may be 0).
    pub a_in: &'a DMatrix<f64>,
    pub b_in: &'a DVector<f64>,
    pub lo: &'a DVector<f64>,
    pub hi: &'a DVector<f64>,
}

#[derive(Debug, Clone)]
pub(crate) struct QpSolution {
    pub d: DVector<f64>,
    /// Multipliers with the convention
    /// `H d + g + A_eq^T lambda_eq + A_in^T mu_in + mu_hi - mu_lo = 0`,
    /// `mu_in, mu_lo, mu_hi >= 0` (complementary to their constraints); `lambda_eq` of any sign.
    pub lambda_eq: DVector<f64>,
    pub mu_in: DVector<f64>,
    pub mu_lo: DVector<f64>,
    pub mu_hi: DVector<f64>,
    /// Active-set changes made (what the tests check of the method's path).
    #[cfg_attr(not(test), allow(dead_code))]
    pub iterations: usize,
}

/// Why [`solve`] failed. A constraint's number counts the equality rows `0..me`, then the
/// inequality rows `me..me + mi`, the lower bounds `me + mi + i` and the upper bounds
/// `me + mi + n + i`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(crate) enum QpError {
    #[error("the QP's Hessian is not positive definite")]
    NotPositiveDefinite,
    #[error("the QP's constraints are infeasible (constraint {constraint} cannot be added)")]
    Infeasible { constraint: usize },
    #[error("the QP did not finish in {0} active-set changes")]
    IterationLimit(usize),
    /// Also non-finite data (a NaN anywhere, an infinite entry of `H`, `g`, `A` or `b`).
    #[error("the QP's dimensions disagree: {0}")]
    Dimensions(String),
}

/// Solve `p` (a fresh [`QpWorkspace`]; keep one to reuse its buffers).
#[cfg(test)]
pub(crate) fn solve(p: &QpProblem) -> Result<QpSolution, QpError> {
    QpWorkspace::new().solve(p)
}

/// Relative violation beyond which a constraint counts as violated (scaled by
/// `1 + |b| + |n| |d|_inf`, the size of the terms of `n^T d - b`): well above the rounding of
/// the slacks, well below the accuracy an SQP asks of its steps.
const FEAS_TOL: f64 = 1e-11;
/// A new normal whose part outside the span of the active ones, in the `H^-1` metric
/// (`|v2| / |v|`), is below this is linearly dependent on them: rounding of `J` leaves
/// `~1e-16 cond(J)` there, and a genuinely independent normal this close to the span would give
/// a near-singular `R` anyway.
const DEP_TOL: f64 = 1e-10;
/// A Cholesky pivot below this fraction of the largest diagonal entry of `H` means `H` is not
/// (numerically) positive definite.
const PD_TOL: f64 = 1e-14;

/// What a constraint number names (see [`QpError`]).
#[derive(Debug, Clone, Copy)]
enum Con {
    Eq(usize),
    In(usize),
    Lo(usize),
    Hi(usize),
}

/// Buffers of [`solve`], reused across calls (reallocated only when a problem is larger than
/// any before).
#[derive(Debug, Default, Clone)]
pub(crate) struct QpWorkspace {
    n: usize,
    me: usize,
    mi: usize,
    /// `J`, `n x n` column-major.
    j: Vec<f64>,
    /// `R` in the leading `q x q` block of an `n x n` column-major array (column `c` holds rows
    /// `0..=c`); before the first constraint is added, the Cholesky factor `L`.
    r: Vec<f64>,
    /// The iterate.
    x: Vec<f64>,
    /// `v = J^T n+`.
    v: Vec<f64>,
    /// The primal direction `z = J2 v2`.
    z: Vec<f64>,
    /// The dual direction `R^-1 v1`.
    rv: Vec<f64>,
    /// Multipliers of the active constraints in the internal form (`>= 0` for inequalities).
    u: Vec<f64>,
    /// Active constraint numbers, in the order of `R`'s columns.
    active: Vec<usize>,
    /// By constraint number.
    is_active: Vec<bool>,
    /// `+1` or `-1`: the internal normal of equality row `r` is `eq_sign[r] a_r`.
    eq_sign: Vec<f64>,
    /// The rows of `A_eq` and `A_in`, each contiguous (`row r` at `r n..(r + 1) n`).
    a_eq_t: Vec<f64>,
    a_in_t: Vec<f64>,
    eq_norm: Vec<f64>,
    in_norm: Vec<f64>,
}

impl QpWorkspace {
    pub(crate) fn new() -> Self {
        Self::default()
    }

    /// Solve `p`, reusing the buffers of earlier calls.
    pub(crate) fn solve(&mut self, p: &QpProblem) -> Result<QpSolution, QpError> {
        let (n, me, mi) = check(p)?;
        self.prepare(p, n, me, mi);
        self.factor(p)?;
        let bounds =
            p.lo.iter()
                .chain(p.hi.iter())
                .filter(|b| b.is_finite())
                .count();
        let cap = 10 * (n + me + mi + bounds);
        let mut changes = 0;
        for r in 0..me {
            // The sign that makes the violation positive (`n^T d - b <= 0`).
            let s = dot(&self.a_eq_t[r * n..(r + 1) * n], &self.x) - p.b_eq[r];
            self.eq_sign[r] = if s > 0.0 { -1.0 } else { 1.0 };
            self.make_active(p, r, &mut changes, cap)?;
        }
        // Each pass adds a constraint (or fails); the count guards against a pass that changes
        // nothing, which the tolerances should exclude.
        let mut passes = 0;
        while let Some(id) = self.most_violated(p) {
            passes += 1;
            if passes > cap {
                return Err(QpError::IterationLimit(cap));
            }
            self.make_active(p, id, &mut changes, cap)?;
        }
        Ok(self.solution(changes))
    }

    fn prepare(&mut self, p: &QpProblem, n: usize, me: usize, mi: usize) {
        self.n = n;
        self.me = me;
        self.mi = mi;
        let reset = |v: &mut Vec<f64>, len: usize| {
            v.clear();
            v.resize(len, 0.0);
        };
        reset(&mut self.j, n * n);
        reset(&mut self.r, n * n);
        reset(&mut self.x, n);
        reset(&mut self.v, n);
        reset(&mut self.z, n);
        reset(&mut self.rv, n);
        reset(&mut self.eq_sign, me);
        reset(&mut self.a_eq_t, me * n);
        reset(&mut self.a_in_t, mi * n);
        reset(&mut self.eq_norm, me);
        reset(&mut self.in_norm, mi);
        self.u.clear();
        self.u.reserve(n);
        self.active.clear();
        self.active.reserve(n);
        self.is_active.clear();
        self.is_active.resize(me + mi + 2 * n, false);
        for r in 0..me {
            for c in 0..n {
                self.a_eq_t[r * n + c] = p.a_eq[(r, c)];
            }
            self.eq_norm[r] = norm(&self.a_eq_t[r * n..(r + 1) * n]);
        }
        for r in 0..mi {
            for c in 0..n {
                self.a_in_t[r * n + c] = p.a_in[(r, c)];
            }
            self.in_norm[r] = norm(&self.a_in_t[r * n..(r + 1) * n]);
        }
    }

    /// `H = L L^T` (into `r`), `J = L^-T`, and the unconstrained minimum `x = -J J^T g`.
    fn factor(&mut self, p: &QpProblem) -> Result<(), QpError> {
        let n = self.n;
        let h = p.h;
        let diag_max = (0..n).map(|i| h[(i, i)].abs()).fold(0.0, f64::max);
        let l = &mut self.r;
        let hs = p.h.as_slice();
        // Left-looking (column by column) so that the updates are contiguous column axpys.
        for c in 0..n {
            for i in c..n {
                l[c * n + i] = 0.5 * (hs[c * n + i] + hs[i * n + c]);
            }
            let (done, rest) = l.split_at_mut(c * n);
            let col = &mut rest[c..n];
            for k in 0..c {
                let lk = &done[k * n + c..(k + 1) * n];
                if lk[0] != 0.0 {
                    axpy(-lk[0], lk, col);
                }
            }
            let piv = col[0];
            if piv.is_nan() || piv <= PD_TOL * diag_max {
                return Err(QpError::NotPositiveDefinite);
            }
            let s = piv.sqrt();
            col[0] = s;
            for e in &mut col[1..] {
                *e /= s;
            }
        }
        // Column k of J = L^-T solves L^T y = e_k (back substitution; y_i = 0 for i > k).
        let l = &self.r;
        for k in 0..n {
            let col = &mut self.j[k * n..(k + 1) * n];
            col[k] = 1.0 / l[k * n + k];
            for i in (0..k).rev() {
                let s = dot(&l[i * n + i + 1..i * n + k + 1], &col[i + 1..=k]);
                col[i] = -s / l[i * n + i];
            }
        }
        // x = -J (J^T g), J still upper triangular.
        self.x.fill(0.0);
        for k in 0..n {
            let jk = &self.j[k * n..k * n + k + 1];
            let w = dot(jk, &p.g.as_slice()[..=k]);
            axpy(-w, jk, &mut self.x[..=k]);
        }
        Ok(())
    }

    fn con(&self, id: usize) -> Con {
        let (me, mi, n) = (self.me, self.mi, self.n);
        if id < me {
            Con::Eq(id)
        } else if id < me + mi {
            Con::In(id - me)
        } else if id < me + mi + n {
            Con::Lo(id - me - mi)
        } else {
            Con::Hi(id - me - mi - n)
        }
    }

    fn eq_row(&self, r: usize) -> &[f64] {
        &self.a_eq_t[r * self.n..(r + 1) * self.n]
    }

    fn in_row(&self, r: usize) -> &[f64] {
        &self.a_in_t[r * self.n..(r + 1) * self.n]
    }

    /// `n^T y` for the internal normal of constraint `id`.
    fn normal_dot(&self, id: usize, y: &[f64]) -> f64 {
        match self.con(id) {
            Con::Eq(r) => self.eq_sign[r] * dot(self.eq_row(r), y),
            Con::In(r) => -dot(self.in_row(r), y),
            Con::Lo(i) => y[i],
            Con::Hi(i) => -y[i],
        }
    }

    /// The internal slack `n^T x - b` (`>= 0` holds).
    fn slack(&self, p: &QpProblem, id: usize) -> f64 {
        let nx = self.normal_dot(id, &self.x);
        match self.con(id) {
            Con::Eq(r) => nx - self.eq_sign[r] * p.b_eq[r],
            Con::In(r) => nx + p.b_in[r],
            Con::Lo(i) => nx - p.lo[i],
            Con::Hi(i) => nx + p.hi[i],
        }
    }

    /// The violation below which constraint `id` counts as satisfied.
    fn tol(&self, p: &QpProblem, id: usize) -> f64 {
        let xinf = self.x.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
        let (b, nn) = match self.con(id) {
            Con::Eq(r) => (p.b_eq[r], self.eq_norm[r]),
            Con::In(r) => (p.b_in[r], self.in_norm[r]),
            Con::Lo(i) => (p.lo[i], 1.0),
            Con::Hi(i) => (p.hi[i], 1.0),
        };
        FEAS_TOL * (1.0 + b.abs() + nn * xinf)
    }

    /// `v = J^T n` for constraint `id`.
    fn load_v(&mut self, id: usize) {
        let n = self.n;
        let (row, sign) = match self.con(id) {
            Con::Eq(r) => (&self.a_eq_t[r * n..(r + 1) * n], self.eq_sign[r]),
            Con::In(r) => (&self.a_in_t[r * n..(r + 1) * n], -1.0),
            // J^T (+-e_i) is +-(row i of J).
            Con::Lo(i) => return self.load_j_row(i, 1.0),
            Con::Hi(i) => return self.load_j_row(i, -1.0),
        };
        for (k, vk) in self.v.iter_mut().enumerate() {
            *vk = sign * dot(&self.j[k * n..(k + 1) * n], row);
        }
    }

    /// `v = sign (row i of J)`.
    fn load_j_row(&mut self, i: usize, sign: f64) {
        let n = self.n;
        for (k, vk) in self.v.iter_mut().enumerate() {
            *vk = sign * self.j[k * n + i];
        }
    }

    /// The most violated inactive inequality or bound (violation over the norm of the normal),
    /// if any is violated beyond its tolerance.
    fn most_violated(&self, p: &QpProblem) -> Option<usize> {
        let (n, me, mi) = (self.n, self.me, self.mi);
        let xinf = self.x.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
        let mut best = None;
        let mut best_score = 0.0;
        let mut consider = |id: usize, viol: f64, b: f64, nn: f64| {
            if viol > FEAS_TOL * (1.0 + b.abs() + nn * xinf) {
                // A zero row violated is infeasible: rank it first.
                let score = viol / nn.max(f64::MIN_POSITIVE);
                if score > best_score {
                    best_score = score;
                    best = Some(id);
                }
            }
        };
        for r in 0..mi {
            let id = me + r;
            if !self.is_active[id] {
                let viol = dot(self.in_row(r), &self.x) - p.b_in[r];
                consider(id, viol, p.b_in[r], self.in_norm[r]);
            }
        }
        for i in 0..n {
            let (lo, hi) = (p.lo[i], p.hi[i]);
            let (id_lo, id_hi) = (me + mi + i, me + mi + n + i);
            if lo.is_finite() && !self.is_active[id_lo] {
                consider(id_lo, lo - self.x[i], lo, 1.0);
            }
            if hi.is_finite() && !self.is_active[id_hi] {
                consider(id_hi, self.x[i] - hi, hi, 1.0);
            }
        }
        best
    }

    /// Goldfarb and Idnani's step 2 for the violated constraint `id`: partial steps (each
    /// dropping an active inequality) until a full step adds `id`.
    fn make_active(
        &mut self,
        p: &QpProblem,
        id: usize,
        changes: &mut usize,
        cap: usize,
    ) -> Result<(), QpError> {
        let (n, me) = (self.n, self.me);
        // The new constraint's multiplier, accumulated over partial steps.
        let mut u_new = 0.0;
        loop {
            if *changes >= cap {
                return Err(QpError::IterationLimit(cap));
            }
            let q = self.active.len();
            self.load_v(id);
            let v1sq: f64 = self.v[..q].iter().map(|e| e * e).sum();
            let v2sq: f64 = self.v[q..].iter().map(|e| e * e).sum();
            let mut dependent = v2sq <= DEP_TOL * DEP_TOL * (v1sq + v2sq);
            let mut ztn = 0.0;
            if !dependent {
                // z = J2 v2.
                self.z.fill(0.0);
                for k in q..n {
                    let c = self.v[k];
                    if c != 0.0 {
                        axpy(c, &self.j[k * n..(k + 1) * n], &mut self.z);
                    }
                }
                // Computed directly rather than as |v2|^2 so that a full step zeroes the slack
                // as the slack itself is computed.
                ztn = self.normal_dot(id, &self.z);
                dependent = ztn.is_nan() || ztn <= 0.0;
            }
            // rv = R^-1 v1 (column-oriented back substitution: contiguous columns of R).
            self.rv[..q].copy_from_slice(&self.v[..q]);
            for c in (0..q).rev() {
                let col = &self.r[c * n..c * n + c + 1];
                self.rv[c] /= col[c];
                let f = self.rv[c];
                for (ri, rc) in self.rv[..c].iter_mut().zip(col) {
                    *ri -= f * rc;
                }
            }
            // Partial step: the active inequality whose multiplier reaches zero first.
            let mut t1 = f64::INFINITY;
            let mut k_drop = None;
            for c in 0..q {
                if self.active[c] >= me && self.rv[c] > 0.0 {
                    let t = self.u[c] / self.rv[c];
                    if t < t1 {
                        t1 = t;
                        k_drop = Some(c);
                    }
                }
            }
            let s = self.slack(p, id);
            let t2 = if dependent {
                f64::INFINITY
            } else {
                // Clamped: after partial steps rounding may leave `id` just satisfied; it still
                // joins the set (it carries a multiplier `u_new`).
                (-s).max(0.0) / ztn
            };
            let Some(k) = k_drop.filter(|_| t1 < t2) else {
                if t2.is_infinite() {
                    // Dependent and nothing to drop: a redundant equality (or a constraint that
                    // holds after all) is skipped, anything else cannot be satisfied.
                    if s.abs() <= self.tol(p, id) && u_new == 0.0 {
                        return Ok(());
                    }
                    return Err(QpError::Infeasible { constraint: id });
                }
                // Full step: `id` becomes active.
                self.step(q, t2, true);
                u_new += t2;
                self.add(id, u_new);
                *changes += 1;
                return Ok(());
            };
            // Partial step, then drop constraint k and try `id` again.
            self.step(q, t1, !dependent);
            u_new += t1;
            self.drop(k);
            *changes += 1;
        }
    }

    /// `x += t z` (if `primal`) and `u -= t rv`, the inequalities' multipliers kept `>= 0`
    /// against rounding (the partial step is the largest that keeps them so).
    fn step(&mut self, q: usize, t: f64, primal: bool) {
        if primal {
            axpy(t, &self.z, &mut self.x);
        }
        for c in 0..q {
            self.u[c] -= t * self.rv[c];
            if self.active[c] >= self.me {
                self.u[c] = self.u[c].max(0.0);
            }
        }
    }

    /// Add constraint `id` (with `v = J^T n` loaded) to the active set: rotations of `J` that
    /// zero `v[q + 1..]`, then `[v1; v_q]` is `R`'s new column.
    fn add(&mut self, id: usize, u_new: f64) {
        let n = self.n;
        let q = self.active.len();
        for k in (q + 1..n).rev() {
            let b = self.v[k];
            if b == 0.0 {
                continue;
            }
            let a = self.v[k - 1];
            // No overflow concern: `v` is `L^-1 n` rotated, of the problem's scale.
            let h = (a * a + b * b).sqrt();
            let (c, s) = (a / h, b / h);
            self.v[k - 1] = h;
            self.v[k] = 0.0;
            rotate_columns(&mut self.j, n, k - 1, c, s);
        }
        self.r[q * n..q * n + q + 1].copy_from_slice(&self.v[..=q]);
        self.active.push(id);
        self.u.push(u_new);
        self.is_active[id] = true;
    }

    /// Drop the active constraint at position `k`: remove `R`'s column `k` and restore the upper
    /// Hessenberg remainder to triangular by rotations of rows `(c, c + 1)` of `R` and columns
    /// `(c, c + 1)` of `J` (which keeps `J^T N = [R; 0]`).
    fn drop(&mut self, k: usize) {
        let n = self.n;
        let q = self.active.len();
        for c in k + 1..q {
            self.r.copy_within(c * n..c * n + c + 1, (c - 1) * n);
        }
        for c in k..q - 1 {
            let a = self.r[c * n + c];
            let b = self.r[c * n + c + 1];
            if b == 0.0 {
                continue;
            }
            let h = (a * a + b * b).sqrt();
            let (cs, sn) = (a / h, b / h);
            self.r[c * n + c] = h;
            self.r[c * n + c + 1] = 0.0;
            for col in c + 1..q - 1 {
                let ra = self.r[col * n + c];
                let rb = self.r[col * n + c + 1];
                self.r[col * n + c] = cs * ra + sn * rb;
                self.r[col * n + c + 1] = cs * rb - sn * ra;
            }
            rotate_columns(&mut self.j, n, c, cs, sn);
        }
        let id = self.active.remove(k);
        self.u.remove(k);
        self.is_active[id] = false;
    }

    fn solution(&self, iterations: usize) -> QpSolution {
        let (n, me, mi) = (self.n, self.me, self.mi);
        let mut sol = QpSolution {
            d: DVector::from_column_slice(&self.x),
            lambda_eq: DVector::zeros(me),
            mu_in: DVector::zeros(mi),
            mu_lo: DVector::zeros(n),
            mu_hi: DVector::zeros(n),
            iterations,
        };
        // H d + g = N u internally; the external signs follow from each internal normal.
        for (&id, &u) in self.active.iter().zip(&self.u) {
            match self.con(id) {
                Con::Eq(r) => sol.lambda_eq[r] = -self.eq_sign[r] * u,
                Con::In(r) => sol.mu_in[r] = u,
                Con::Lo(i) => sol.mu_lo[i] = u,
                Con::Hi(i) => sol.mu_hi[i] = u,
            }
        }
        sol
    }
}

/// Sizes `(n, me, mi)` of a consistent problem with valid values.
fn check(p: &QpProblem) -> Result<(usize, usize, usize), QpError> {
    let n = p.g.len();
    let dims = |what: String| Err(QpError::Dimensions(what));
    if p.h.nrows() != n || p.h.ncols() != n {
        return dims(format!(
            "H is {}x{}, g has {n} entries",
            p.h.nrows(),
            p.h.ncols()
        ));
    }
    if p.lo.len() != n || p.hi.len() != n {
        return dims(format!(
            "lo and hi have {} and {} entries, g {n}",
            p.lo.len(),
            p.hi.len()
        ));
    }
    let (me, mi) = (p.b_eq.len(), p.b_in.len());
    if p.a_eq.nrows() != me || (me > 0 && p.a_eq.ncols() != n) {
        return dims(format!(
            "A_eq is {}x{}, b_eq has {me} entries, n = {n}",
            p.a_eq.nrows(),
            p.a_eq.ncols()
        ));
    }
    if p.a_in.nrows() != mi || (mi > 0 && p.a_in.ncols() != n) {
        return dims(format!(
            "A_in is {}x{}, b_in has {mi} entries, n = {n}",
            p.a_in.nrows(),
            p.a_in.ncols()
        ));
    }
    let finite = |m: &[f64]| m.iter().all(|v| v.is_finite());
    if !(finite(p.h.as_slice())
        && finite(p.g.as_slice())
        && (me == 0 || finite(p.a_eq.as_slice()))
        && finite(p.b_eq.as_slice())
        && (mi == 0 || finite(p.a_in.as_slice()))
        && finite(p.b_in.as_slice()))
    {
        return dims("H, g, A and b must be finite".into());
    }
    if p.lo.iter().chain(p.hi.iter()).any(|b| b.is_nan()) {
        return dims("the bounds must not be NaN".into());
    }
    // Bounds no point satisfies (the algorithm would find out too, after some work).
    for i in 0..n {
        let (lo, hi) = (p.lo[i], p.hi[i]);
        if lo == f64::INFINITY {
            return Err(QpError::Infeasible {
                constraint: me + mi + i,
            });
        }
        if hi == f64::NEG_INFINITY || lo > hi {
            return Err(QpError::Infeasible {
                constraint: me + mi + n + i,
            });
        }
    }
    Ok((n, me, mi))
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// `y += a x`.
fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// Columns `(k, k + 1)` of the column-major `n x n` matrix `m` become
/// `(c m_k + s m_{k+1}, c m_{k+1} - s m_k)`: `m <- m G^T` for the rotation `G` that maps
/// `(a, b)` to `(h, 0)`, so that `(m G^T)^T y = G (m^T y)`.
fn rotate_columns(m: &mut [f64], n: usize, k: usize, c: f64, s: f64) {
    let (left, right) = m.split_at_mut((k + 1) * n);
    let ca = &mut left[k * n..];
    let cb = &mut right[..n];
    for (x, y) in ca.iter_mut().zip(cb.iter_mut()) {
        let (a, b) = (*x, *y);
        *x = c * a + s * b;
        *y = c * b - s * a;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Lcg;
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
        SupportedConeT, ZeroConeT,
    };

    const INF: f64 = f64::INFINITY;

    /// An owned problem (the tests build it, then borrow a [`QpProblem`]).
    #[derive(Debug, Clone)]
    struct Owned {
        h: DMatrix<f64>,
        g: DVector<f64>,
        a_eq: DMatrix<f64>,
        b_eq: DVector<f64>,
        a_in: DMatrix<f64>,
        b_in: DVector<f64>,
        lo: DVector<f64>,
        hi: DVector<f64>,
    }

    impl Owned {
        fn unconstrained(h: DMatrix<f64>, g: DVector<f64>) -> Self {
            let n = g.len();
            Self {
                h,
                g,
                a_eq: DMatrix::zeros(0, n),
                b_eq: DVector::zeros(0),
                a_in: DMatrix::zeros(0, n),
                b_in: DVector::zeros(0),
                lo: DVector::from_element(n, -INF),
                hi: DVector::from_element(n, INF),
            }
        }

        fn p(&self) -> QpProblem<'_> {
            QpProblem {
                h: &self.h,
                g: &self.g,
                a_eq: &self.a_eq,
                b_eq: &self.b_eq,
                a_in: &self.a_in,
                b_in: &self.b_in,
                lo: &self.lo,
                hi: &self.hi,
            }
        }

        fn objective(&self, d: &DVector<f64>) -> f64 {
            0.5 * d.dot(&(&self.h * d)) + self.g.dot(d)
        }
    }

    /// A random feasible problem: `H = M M^T + 0.1 I`, a point `xf` that satisfies every
    /// constraint (some inequalities and bounds exactly), bounds infinite with probability 0.2
    /// and fixed (`lo = hi`) with 0.05.
    fn random_problem(rng: &mut Lcg, n: usize, me: usize, mi: usize, g_scale: f64) -> Owned {
        let m = rng.matrix(n, n);
        let h = &m * m.transpose() + DMatrix::identity(n, n) * 0.1;
        let g = DVector::from_fn(n, |_, _| g_scale * rng.uniform(-1.0, 1.0));
        let xf = DVector::from_fn(n, |_, _| rng.uniform(-1.0, 1.0));
        let a_eq = rng.matrix(me, n);
        let b_eq = &a_eq * &xf;
        let a_in = rng.matrix(mi, n);
        let mut b_in = &a_in * &xf;
        for b in b_in.iter_mut() {
            if rng.next() > 0.25 {
                *b += rng.uniform(0.0, 0.5);
            }
        }
        let mut lo = DVector::zeros(n);
        let mut hi = DVector::zeros(n);
        for i in 0..n {
            if rng.next() < 0.05 {
                lo[i] = xf[i];
                hi[i] = xf[i];
                continue;
            }
            lo[i] = if rng.next() < 0.2 {
                -INF
            } else {
                xf[i] - rng.uniform(0.0, 1.0)
            };
            hi[i] = if rng.next() < 0.2 {
                INF
            } else {
                xf[i] + rng.uniform(0.0, 1.0)
            };
        }
        Owned {
            h,
            g,
            a_eq,
            b_eq,
            a_in,
            b_in,
            lo,
            hi,
        }
    }

    /// The KKT conditions: stationarity with the returned multipliers (relative 1e-8),
    /// primal feasibility (1e-9 relative to `1 + |b|`), dual signs and complementarity.
    fn assert_kkt(o: &Owned, s: &QpSolution) {
        let d = &s.d;
        let hd = &o.h * d;
        let eq_term = o.a_eq.transpose() * &s.lambda_eq;
        let in_term = o.a_in.transpose() * &s.mu_in;
        let res = &hd + &o.g + &eq_term + &in_term + &s.mu_hi - &s.mu_lo;
        let scale = 1.0
            + [&hd, &o.g, &eq_term, &in_term, &s.mu_hi, &s.mu_lo]
                .iter()
                .map(|v| v.amax())
                .fold(0.0, f64::max);
        assert!(
            res.amax() <= 1e-8 * scale,
            "stationarity residual {} (scale {scale})",
            res.amax()
        );
        let feas = |viol: f64, b: f64| viol <= 1e-9 * (1.0 + b.abs());
        let aeq_d = &o.a_eq * d;
        for r in 0..o.b_eq.len() {
            assert!(
                feas((aeq_d[r] - o.b_eq[r]).abs(), o.b_eq[r]),
                "equality {r}: {} vs {}",
                aeq_d[r],
                o.b_eq[r]
            );
        }
        let ain_d = &o.a_in * d;
        // Complementarity: a positive multiplier only on a constraint that holds with equality.
        let compl = |mu: f64, slack: f64, b: f64| mu * slack <= 1e-9 * (1.0 + mu) * (1.0 + b.abs());
        for r in 0..o.b_in.len() {
            let slack = o.b_in[r] - ain_d[r];
            assert!(feas(-slack, o.b_in[r]), "inequality {r}: slack {slack}");
            assert!(s.mu_in[r] >= 0.0, "mu_in[{r}] = {}", s.mu_in[r]);
            assert!(compl(s.mu_in[r], slack, o.b_in[r]), "inequality {r}");
        }
        for i in 0..d.len() {
            assert!(
                s.mu_lo[i] >= 0.0 && s.mu_hi[i] >= 0.0,
                "bound multipliers {i}"
            );
            if o.lo[i].is_finite() {
                let slack = d[i] - o.lo[i];
                assert!(feas(-slack, o.lo[i]), "lower bound {i}: slack {slack}");
                assert!(compl(s.mu_lo[i], slack, o.lo[i]), "lower bound {i}");
            } else {
                assert_eq!(s.mu_lo[i], 0.0);
            }
            if o.hi[i].is_finite() {
                let slack = o.hi[i] - d[i];
                assert!(feas(-slack, o.hi[i]), "upper bound {i}: slack {slack}");
                assert!(compl(s.mu_hi[i], slack, o.hi[i]), "upper bound {i}");
            } else {
                assert_eq!(s.mu_hi[i], 0.0);
            }
        }
    }

    /// The same problem by clarabel (as in `sqp::solve_qp`: a zero cone for the equalities, a
    /// non-negative cone for `A d + s = b`), with tight tolerances; `None` unless solved.
    fn clarabel_solve(o: &Owned, tight: bool) -> Option<DVector<f64>> {
        let n = o.g.len();
        let me = o.b_eq.len();
        let (mut ii, mut jj, mut vv) = (Vec::new(), Vec::new(), Vec::new());
        for j in 0..n {
            for i in 0..=j {
                let v = 0.5 * (o.h[(i, j)] + o.h[(j, i)]);
                if v != 0.0 {
                    ii.push(i);
                    jj.push(j);
                    vv.push(v);
                }
            }
        }
        let pm = CscMatrix::new_from_triplets(n, n, ii, jj, vv);
        let (mut ii, mut jj, mut vv, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut row = 0;
        for (a, rhs) in [(&o.a_eq, &o.b_eq), (&o.a_in, &o.b_in)] {
            for r in 0..rhs.len() {
                for c in 0..n {
                    if a[(r, c)] != 0.0 {
                        ii.push(row);
                        jj.push(c);
                        vv.push(a[(r, c)]);
                    }
                }
                b.push(rhs[r]);
                row += 1;
            }
        }
        for i in 0..n {
            if o.hi[i].is_finite() {
                ii.push(row);
                jj.push(i);
                vv.push(1.0);
                b.push(o.hi[i]);
                row += 1;
            }
            if o.lo[i].is_finite() {
                ii.push(row);
                jj.push(i);
                vv.push(-1.0);
                b.push(-o.lo[i]);
                row += 1;
            }
        }
        let am = CscMatrix::new_from_triplets(row, n, ii, jj, vv);
        let mut cones: Vec<SupportedConeT<f64>> = Vec::new();
        if me > 0 {
            cones.push(ZeroConeT(me));
        }
        if row > me {
            cones.push(NonnegativeConeT(row - me));
        }
        let tol = if tight { 1e-12 } else { 1e-8 };
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(500)
            .tol_gap_abs(tol)
            .tol_gap_rel(tol)
            .tol_feas(tol)
            .tol_ktratio(if tight { 1e-10 } else { 1e-6 })
            .build()
            .ok()?;
        let mut solver = DefaultSolver::new(&pm, o.g.as_slice(), &am, &b, &cones, settings).ok()?;
        solver.solve();
        let sol = &solver.solution;
        matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        )
        .then(|| DVector::from_column_slice(&sol.x))
    }

    /// KKT, then the objective (1e-7 relative) and `d` (1e-5) against clarabel.
    fn assert_matches_clarabel(o: &Owned, s: &QpSolution, what: &str) {
        assert_kkt(o, s);
        let Some(dr) = clarabel_solve(o, true) else {
            panic!("{what}: clarabel failed");
        };
        let (f, fr) = (o.objective(&s.d), o.objective(&dr));
        assert!(
            (f - fr).abs() <= 1e-7 * (1.0 + fr.abs()),
            "{what}: objective {f} vs clarabel {fr}"
        );
        let dd = (&s.d - &dr).amax();
        assert!(
            dd <= 1e-5 * (1.0 + dr.amax()),
            "{what}: d differs from clarabel's by {dd}"
        );
    }

    #[test]
    fn unconstrained_minimum() {
        let h = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 3.0]);
        let o = Owned::unconstrained(h, DVector::from_column_slice(&[1.0, -1.0]));
        let s = solve(&o.p()).expect("solves");
        // -H^-1 g = -(1/5) [3 -1; -1 2] (1, -1) = (-0.8, 0.6).
        assert!((s.d[0] + 0.8).abs() < 1e-14 && (s.d[1] - 0.6).abs() < 1e-14);
        assert_eq!(s.iterations, 0);
        assert_kkt(&o, &s);
    }

    #[test]
    fn one_equality_closed_form() {
        // H diagonal: lambda = -(b + a^T H^-1 g) / (a^T H^-1 a), d = -H^-1 (g + a lambda).
        let hd = [1.0, 2.0, 4.0];
        let g = [1.0, -2.0, 3.0];
        let a = [1.0, 1.0, 1.0];
        let b = 2.0;
        let mut o = Owned::unconstrained(
            DMatrix::from_diagonal(&DVector::from_column_slice(&hd)),
            DVector::from_column_slice(&g),
        );
        o.a_eq = DMatrix::from_row_slice(1, 3, &a);
        o.b_eq = DVector::from_element(1, b);
        let ahg: f64 = (0..3).map(|i| a[i] * g[i] / hd[i]).sum();
        let aha: f64 = (0..3).map(|i| a[i] * a[i] / hd[i]).sum();
        let lambda = -(b + ahg) / aha;
        let s = solve(&o.p()).expect("solves");
        for i in 0..3 {
            let di = -(g[i] + a[i] * lambda) / hd[i];
            assert!((s.d[i] - di).abs() < 1e-13, "d[{i}] = {} vs {di}", s.d[i]);
        }
        assert!((s.lambda_eq[0] - lambda).abs() < 1e-13);
        assert_eq!(s.iterations, 1);
        assert_kkt(&o, &s);
    }

    #[test]
    fn box_with_diagonal_hessian_is_the_clamped_minimum() {
        let hd = [1.0, 2.0, 0.5, 3.0, 1.5];
        let g = [-3.0, 1.0, -0.2, -0.3, 4.0];
        let lo = [-1.0, -0.25, -INF, 0.0, -1.0];
        let hi = [1.0, 0.25, 0.1, INF, 1.0];
        let mut o = Owned::unconstrained(
            DMatrix::from_diagonal(&DVector::from_column_slice(&hd)),
            DVector::from_column_slice(&g),
        );
        o.lo = DVector::from_column_slice(&lo);
        o.hi = DVector::from_column_slice(&hi);
        let s = solve(&o.p()).expect("solves");
        for i in 0..5 {
            let di = (-g[i] / hd[i]).clamp(lo[i], hi[i]);
            assert!((s.d[i] - di).abs() < 1e-14, "d[{i}] = {} vs {di}", s.d[i]);
            // h d + g + mu_hi - mu_lo = 0.
            let grad = hd[i] * di + g[i];
            assert!((s.mu_lo[i] - grad.max(0.0)).abs() < 1e-14);
            assert!((s.mu_hi[i] - (-grad).max(0.0)).abs() < 1e-14);
        }
        // Bounds 0 (hi), 1 (lo), 2 (hi) and 4 (lo) are active; 3 is not.
        assert_eq!(s.iterations, 4);
        assert_kkt(&o, &s);
    }

    #[test]
    fn infeasible_pair_of_inequalities() {
        let mut o = Owned::unconstrained(DMatrix::identity(2, 2), DVector::zeros(2));
        // -d1 <= -1 (d1 >= 1) and d1 <= 0.
        o.a_in = DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, 1.0, 0.0]);
        o.b_in = DVector::from_column_slice(&[-1.0, 0.0]);
        assert_eq!(
            solve(&o.p()).map(|s| s.d),
            Err(QpError::Infeasible { constraint: 1 })
        );
    }

    #[test]
    fn infeasible_through_an_equality_and_bounds() {
        // d1 + d2 = 0, d1 >= 1, d2 >= -0.5: the second bound is dependent on the active pair.
        let mut o = Owned::unconstrained(DMatrix::identity(2, 2), DVector::zeros(2));
        o.a_eq = DMatrix::from_row_slice(1, 2, &[1.0, 1.0]);
        o.b_eq = DVector::zeros(1);
        o.lo = DVector::from_column_slice(&[1.0, -0.5]);
        assert!(matches!(solve(&o.p()), Err(QpError::Infeasible { .. })));
        // Crossed bounds are caught before any work.
        let mut o = Owned::unconstrained(DMatrix::identity(2, 2), DVector::zeros(2));
        o.lo[1] = 1.0;
        o.hi[1] = 0.0;
        assert_eq!(
            solve(&o.p()).map(|s| s.d),
            Err(QpError::Infeasible { constraint: 3 })
        );
    }

    #[test]
    fn non_positive_definite_hessian() {
        let h = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        let o = Owned::unconstrained(h, DVector::zeros(2));
        assert_eq!(
            solve(&o.p()).map(|s| s.d),
            Err(QpError::NotPositiveDefinite)
        );
        let o = Owned::unconstrained(DMatrix::zeros(3, 3), DVector::zeros(3));
        assert_eq!(
            solve(&o.p()).map(|s| s.d),
            Err(QpError::NotPositiveDefinite)
        );
    }

    #[test]
    fn dimension_mismatch() {
        let mut o = Owned::unconstrained(DMatrix::identity(2, 2), DVector::zeros(2));
        o.a_in = DMatrix::zeros(1, 3);
        o.b_in = DVector::zeros(1);
        assert!(matches!(solve(&o.p()), Err(QpError::Dimensions(_))));
        let mut o = Owned::unconstrained(DMatrix::identity(2, 2), DVector::zeros(2));
        o.g[0] = f64::NAN;
        assert!(matches!(solve(&o.p()), Err(QpError::Dimensions(_))));
    }

    #[test]
    fn dependent_constraint_takes_a_dual_step() {
        // min |d|^2 / 2, d1 + d2 = 0, d1 >= 1, 4 d1 + 5 d2 <= -2. After the equality and the
        // bound (the larger scaled violation at 0) d = (1, -1) and the full active set spans
        // R^2: the row is dependent (z = 0), a dual step drops the bound, the row is added.
        // On d2 = -d1 the row is d1 >= 2: d = (2, -2), (2, -2) + lambda (1, 1) + mu (4, 5) = 0.
        let mut o = Owned::unconstrained(DMatrix::identity(2, 2), DVector::zeros(2));
        o.a_eq = DMatrix::from_row_slice(1, 2, &[1.0, 1.0]);
        o.b_eq = DVector::zeros(1);
        o.a_in = DMatrix::from_row_slice(1, 2, &[4.0, 5.0]);
        o.b_in = DVector::from_element(1, -2.0);
        o.lo[0] = 1.0;
        let s = solve(&o.p()).expect("solves");
        assert!((s.d[0] - 2.0).abs() < 1e-13 && (s.d[1] + 2.0).abs() < 1e-13);
        assert!((s.mu_in[0] - 4.0).abs() < 1e-12);
        assert!((s.lambda_eq[0] + 18.0).abs() < 1e-12);
        assert_eq!(s.mu_lo[0], 0.0);
        // Add the equality, add the bound, drop it, add the row.
        assert_eq!(s.iterations, 4);
        assert_kkt(&o, &s);
    }

    #[test]
    fn redundant_and_inconsistent_equalities() {
        let mut o = Owned::unconstrained(DMatrix::identity(3, 3), DVector::from_element(3, 1.0));
        // Row 2 is row 0 + row 1 and consistent: skipped.
        o.a_eq = DMatrix::from_row_slice(3, 3, &[1.0, 0.0, 1.0, 0.0, 1.0, -1.0, 1.0, 1.0, 0.0]);
        o.b_eq = DVector::from_column_slice(&[1.0, 2.0, 3.0]);
        let s = solve(&o.p()).expect("solves");
        assert_eq!(s.lambda_eq[2], 0.0);
        assert_matches_clarabel(&o, &s, "redundant equality");
        // The same with an inconsistent right-hand side.
        o.b_eq[2] = 3.5;
        assert_eq!(
            solve(&o.p()).map(|s| s.d),
            Err(QpError::Infeasible { constraint: 2 })
        );
    }

    #[test]
    fn degenerate_duplicates_and_implied_bounds() {
        let mut rng = Lcg(7);
        for case in 0..20 {
            let n = 6 + case % 5;
            let mut o = random_problem(&mut rng, n, 2, 3, 10.0);
            // Duplicate rows (one scaled): at most one of each pair becomes active.
            let mut a_in = DMatrix::zeros(6, n);
            let mut b_in = DVector::zeros(6);
            for r in 0..3 {
                a_in.set_row(2 * r, &o.a_in.row(r));
                a_in.set_row(2 * r + 1, &(o.a_in.row(r) * (1.0 + r as f64)));
                b_in[2 * r] = o.b_in[r];
                b_in[2 * r + 1] = o.b_in[r] * (1.0 + r as f64);
            }
            o.a_in = a_in;
            o.b_in = b_in;
            // An equality that fixes d_0, with a lower bound there (implied by it, so
            // dependent once the equality is active), and one that fixes d_1 where also
            // lo = hi.
            let mut a_eq = DMatrix::zeros(4, n);
            let mut b_eq = DVector::zeros(4);
            a_eq.rows_mut(0, 2).copy_from(&o.a_eq);
            b_eq.rows_mut(0, 2).copy_from(&o.b_eq);
            a_eq[(2, 0)] = 1.0;
            b_eq[2] = 0.3;
            a_eq[(3, 1)] = 2.0;
            b_eq[3] = -0.4;
            o.a_eq = a_eq;
            o.b_eq = b_eq;
            o.lo[0] = 0.3;
            o.hi[0] = INF;
            o.lo[1] = -0.2;
            o.hi[1] = -0.2;
            // Keep the rest feasible at the fixed values: shift the other rows' right-hand
            // sides to a point with d_0 = 0.3, d_1 = -0.2 inside the remaining bounds.
            let mut xf = DVector::from_fn(n, |i, _| {
                let (lo, hi) = (o.lo[i].max(-2.0), o.hi[i].min(2.0));
                0.5 * (lo + hi)
            });
            xf[0] = 0.3;
            xf[1] = -0.2;
            let be = o.a_eq.rows(0, 2) * &xf;
            o.b_eq.rows_mut(0, 2).copy_from(&be);
            o.b_in = &o.a_in * &xf;
            let s = solve(&o.p()).expect("solves");
            assert_matches_clarabel(&o, &s, &format!("degenerate case {case}"));
        }
    }

    #[test]
    fn random_problems_against_kkt_and_clarabel() {
        let mut rng = Lcg(2024);
        let mut ws = QpWorkspace::new();
        let (mut active_total, mut drops, mut full) = (0, 0, 0);
        for case in 0..150 {
            let n = rng.int(5, 60);
            let me = rng.int(0, 4);
            let mi = rng.int(0, 6);
            let g_scale = [0.5, 5.0, 50.0][case % 3];
            let o = random_problem(&mut rng, n, me, mi, g_scale);
            let s = ws
                .solve(&o.p())
                .unwrap_or_else(|e| panic!("case {case} (n {n}): {e}"));
            // adds - drops = the final active set, adds + drops = the changes.
            let q = ws.active.len();
            active_total += q;
            drops += (s.iterations - q) / 2;
            full += usize::from(q == n);
            assert_matches_clarabel(&o, &s, &format!("case {case} (n {n}, me {me}, mi {mi})"));
        }
        // The cases are not trivial: many constraints active, partial steps taken, some
        // solutions at a vertex (n active constraints).
        println!("{active_total} active constraints, {drops} drops, {full} vertices");
        assert!(active_total > 150 * 5, "{active_total} active constraints");
        assert!(
            drops > 0 && full > 0,
            "{drops} drops, {full} vertex solutions"
        );
    }

    #[test]
    fn random_problems_with_many_inequalities() {
        let mut rng = Lcg(99);
        for case in 0..12 {
            let n = rng.int(20, 80);
            let mi = rng.int(50, 300);
            let o = random_problem(&mut rng, n, 3, mi, 20.0);
            let s = solve(&o.p()).unwrap_or_else(|e| panic!("case {case}: {e}"));
            assert_matches_clarabel(&o, &s, &format!("case {case} (n {n}, mi {mi})"));
        }
    }

    #[test]
    fn workspace_reuse_across_sizes() {
        let mut rng = Lcg(5);
        let mut ws = QpWorkspace::new();
        for (n, me, mi) in [(30, 2, 5), (30, 2, 5), (12, 0, 3), (45, 4, 0), (30, 2, 5)] {
            let o = random_problem(&mut rng, n, me, mi, 5.0);
            let s = ws.solve(&o.p()).expect("solves");
            let fresh = solve(&o.p()).expect("solves");
            assert_eq!(s.d, fresh.d);
            assert_eq!(s.iterations, fresh.iterations);
            assert_kkt(&o, &s);
        }
    }

    /// The representative SQP subproblem (n = 41, me = 4, all 82 bounds finite, ~30 of them
    /// active) and a large one (n = 161, ~100 active), against clarabel:
    /// `cargo test --release -p design --lib dense_qp -- --ignored --nocapture`
    #[test]
    #[ignore = "timing; run in release with --nocapture"]
    fn timing_against_clarabel() {
        time_case(41, 4, 30);
        time_case(161, 4, 100);
    }

    fn time_case(n: usize, me: usize, target_active: usize) {
        use std::time::Instant;
        let mut rng = Lcg(41);
        let mut o = random_problem(&mut rng, n, me, 0, 1.0);
        // Boxes |d_i| <= 0.5 (a trust region), g scaled up until ~30 bounds bind.
        o.lo = DVector::from_element(n, -0.5);
        o.hi = DVector::from_element(n, 0.5);
        let xf = DVector::from_fn(n, |_, _| rng.uniform(-0.3, 0.3));
        o.b_eq = &o.a_eq * &xf;
        let mut scale = 1.0;
        let mut s = solve(&o.p()).expect("solves");
        let active = |s: &QpSolution| {
            s.mu_lo
                .iter()
                .chain(s.mu_hi.iter())
                .filter(|m| **m > 0.0)
                .count()
        };
        let g0 = o.g.clone();
        while active(&s) < target_active && scale < 1e4 {
            scale *= 1.25;
            o.g = &g0 * scale;
            s = solve(&o.p()).expect("solves");
        }
        assert_matches_clarabel(&o, &s, "timing problem");
        // The best of several batches: the machine may be busy with other work.
        let best_of = |batches: usize, reps: usize, f: &mut dyn FnMut()| {
            (0..batches)
                .map(|_| {
                    let t0 = Instant::now();
                    for _ in 0..reps {
                        f();
                    }
                    t0.elapsed().as_secs_f64() / reps as f64 * 1e6
                })
                .fold(f64::INFINITY, f64::min)
        };
        let mut ws = QpWorkspace::new();
        let ours = best_of(20, 200, &mut || {
            s = ws.solve(&o.p()).expect("solves");
        });
        let fresh = best_of(20, 200, &mut || {
            assert!(solve(&o.p()).is_ok());
        });
        // The O(n^3) start alone: the same H and g without constraints.
        let u = Owned::unconstrained(o.h.clone(), o.g.clone());
        let start = best_of(20, 200, &mut || {
            assert!(ws.solve(&u.p()).is_ok());
        });
        let theirs = best_of(10, 20, &mut || {
            assert!(clarabel_solve(&o, false).is_some());
        });
        println!(
            "n {n}, me {me}, {} bounds, {} active bounds, {} active-set changes; per solve: \
             dense_qp {ours:.1} us with a workspace ({fresh:.1} us without; {start:.1} us of \
             it the factorization and unconstrained start), clarabel (default tolerances) \
             {theirs:.1} us, ratio {:.1}",
            2 * n,
            active(&s),
            s.iterations,
            theirs / ours
        );
    }
}
