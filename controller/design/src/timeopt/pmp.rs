//! The numerical test of whether a bang-bang solution satisfies Pontryagin's Minimum Principle
//! (thesis section IV, eqs [19]-[25]).
//!
//! With `H = 1 + lambda^T f(x, u)` [10] the costate obeys `lambda' = -(df/dx)^T lambda` [11],
//! so `lambda(t) = Psi(t, 0) lambda(0)` [22] with the adjoint transition
//! `Psi(t, 0) = Phi(t, 0)^-T`, `Phi` the state transition matrix of the linearization along the
//! bang-bang trajectory (computed through the same RK4 steps, [`super::sens`]). The switching
//! functions are `sigma_i(t) = lambda(t)^T df/du_i` and [19] requires
//! `u_i = -b_i sign(sigma_i)`. Necessary conditions on `lambda(0)`:
//!
//! - at every switch `t_s` of input `i`: `lambda(0)^T Xi_i(t_s) = 0` with
//!   `Xi_i = Phi(t_s, 0)^-1 df/du_i(t_s)` [23]-[24];
//! - `H(0) = 0`: `lambda(0)^T f(x_0, u(0+)) = -1` [25], [18].
//!
//! These `p + 1` linear equations in `n` unknowns (rows normalized to unit length) are solved by
//! least squares through the SVD, with the rank of the matrix and of the augmented matrix
//! (consistency: equal ranks) and the residual. Then the costate is propagated and the
//! switching functions are compared with the control on every RK4 step point: the mismatch is
//! the largest `|sigma_i(t)| / max_t |sigma_i|` where `sigma_i` has the sign that would call for
//! the opposite input (0 when the control is regenerated everywhere). `satisfied` means: a
//! consistent system (residual below `residual_tol`) and a mismatch below `mismatch_tol`.
//!
//! # Coulomb friction
//!
//! Where a joint velocity reverses under Coulomb friction `f` jumps across the surface
//! `q'_j = 0`; the state transition matrix then carries the saltation matrix of the crossing
//! ([`super::sens::saltation`]), and so `Psi = Phi^-T` carries the costate jump
//! `lambda+ = (I - n (f+ - f-)^T / (n^T f+))`-type condition that keeps `H` continuous (Bryson and
//! Ho, section 3.7, for state-dependent discontinuities). The reversals found are reported.
//! At the initial rest state the joints break away: `f(x_0, u)` there is the breakaway
//! acceleration, and the Jacobians are the one-sided ones of the direction of motion.

use crate::timeopt::bangbang::{self, BangBangSolution};
use crate::timeopt::segments::Record;
use crate::timeopt::sens::jacobians_guarded;
use crate::timeopt::{TimeOptError, Transfer};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use plant_model::model::Dynamics;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PmpOptions {
    /// Singular values below this fraction of the largest count as zero.
    pub rank_tol: f64,
    /// Residual of the normalized linear conditions accepted as consistent.
    pub residual_tol: f64,
    /// Relative switching-function mismatch accepted.
    pub mismatch_tol: f64,
}

impl Default for PmpOptions {
    fn default() -> Self {
        Self {
            rank_tol: 1e-6,
            residual_tol: 1e-5,
            mismatch_tol: 1e-3,
        }
    }
}

/// The outcome of the test.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PmpReport {
    /// `lambda(0)` (least squares, minimum norm where underdetermined).
    pub costate0: Vec<f64>,
    /// Number of linear conditions (`p + 1`).
    pub conditions: usize,
    /// Rank of the conditions' matrix.
    pub rank: usize,
    /// Rank of the augmented matrix `[A | b]`: equal to `rank` iff the conditions are
    /// consistent.
    pub rank_augmented: usize,
    pub singular_values: Vec<f64>,
    /// `|A lambda(0) - b|` of the normalized conditions.
    pub residual: f64,
    /// Whether there are fewer independent conditions than unknowns (then `costate0` is one of
    /// many, the minimum-norm one, and a failed regeneration is not conclusive).
    pub underdetermined: bool,
    pub satisfied: bool,
    /// Largest relative switching-function mismatch (module text).
    pub max_mismatch: f64,
    /// Where it is (s) and for which input (0-based).
    pub mismatch_time_s: f64,
    pub mismatch_input: usize,
    /// Largest `|H(t)|` along the trajectory (0 for a solution of [16]).
    pub max_abs_hamiltonian: f64,
    /// Zero crossings of the switching functions away from the control's switches:
    /// `(input, time)` of every sign change of `sigma_i` not at a switch of `u_i`.
    pub extra_zero_crossings: Vec<(usize, f64)>,
    /// Velocity reversals where `f` jumps (Coulomb friction): `(time, state index)`; the costate
    /// jumps there.
    pub velocity_reversals: Vec<(f64, usize)>,
    /// Time grid and the switching functions on it (for plots).
    pub t_s: Vec<f64>,
    pub sigma: Vec<Vec<f64>>,
}

/// `m^-1 b` for a fixed-size square `m` (through a dynamic LU: generic sizes have none).
fn solve_fixed<const NX: usize>(
    m: &SMatrix<f64, NX, NX>,
    b: &SVector<f64, NX>,
) -> Option<SVector<f64, NX>> {
    let md = DMatrix::from_fn(NX, NX, |i, j| m[(i, j)]);
    let bd = DVector::from_iterator(NX, b.iter().copied());
    md.lu()
        .solve(&bd)
        .map(|x| SVector::from_iterator(x.iter().copied()))
}

/// Run the test on a bang-bang solution of `tr` (module text).
#[allow(clippy::needless_range_loop)]
pub fn test<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    sol: &BangBangSolution<NU>,
    opt: &PmpOptions,
) -> Result<PmpReport, TimeOptError> {
    let mut pv: Vec<f64> = sol.switch_times.iter().flatten().copied().collect();
    pv.push(sol.t_final_s);
    let p = DVector::from_vec(pv);
    let sim = bangbang::simulate(
        model,
        tr,
        &sol.pattern,
        &p,
        sol.max_step_s,
        Record {
            sens_all: false,
            transition: true,
        },
    );
    let nk = sim.x.len();
    // The switch instants on the grid: every switch ends a segment exactly.
    let nearest = |t: f64| -> usize {
        let mut best = 0;
        for k in 0..nk {
            if (sim.t_s[k] - t).abs() < (sim.t_s[best] - t).abs() {
                best = k;
            }
        }
        best
    };
    let mut rows: Vec<(SVector<f64, NX>, f64)> = Vec::new();
    let mut switch_points: Vec<Vec<usize>> = vec![Vec::new(); NU];
    for i in 0..NU {
        for &ts in &sol.switch_times[i] {
            let k = nearest(ts);
            switch_points[i].push(k);
            let (_, b) = jacobians_guarded(model, sim.t_s[k], &sim.x[k], &sim.u[k]);
            let bi: SVector<f64, NX> = b.column(i).into_owned();
            let xi = solve_fixed(&sim.phi[k], &bi)
                .ok_or_else(|| TimeOptError::Invalid("singular state transition matrix".into()))?;
            rows.push((xi, 0.0));
        }
    }
    let f0 = model.derivative(0.0, &tr.x0, &sim.u[0]);
    rows.push((f0, -1.0));
    let m = rows.len();
    let mut a = DMatrix::zeros(m, NX);
    let mut rhs = DVector::zeros(m);
    for (r, (v, b)) in rows.iter().enumerate() {
        let nrm = v.norm().max(1e-300);
        for c in 0..NX {
            a[(r, c)] = v[c] / nrm;
        }
        rhs[r] = b / nrm;
    }
    let svd = a.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let rank = svd
        .singular_values
        .iter()
        .filter(|&&s| s > opt.rank_tol * smax)
        .count();
    let lambda0 = svd
        .solve(&rhs, opt.rank_tol * smax)
        .map_err(|e| TimeOptError::Invalid(format!("SVD solve: {e}")))?;
    let residual = (&a * &lambda0 - &rhs).norm();
    let mut aug = DMatrix::zeros(m, NX + 1);
    aug.view_mut((0, 0), (m, NX)).copy_from(&a);
    aug.set_column(NX, &rhs);
    let sv_aug = aug.singular_values();
    let smax_aug = sv_aug.max();
    let rank_augmented = sv_aug
        .iter()
        .filter(|&&s| s > opt.rank_tol * smax_aug)
        .count();
    let l0 = SVector::<f64, NX>::from_iterator(lambda0.iter().copied());

    // Propagate the costate and the switching functions.
    let mut sigma = vec![Vec::with_capacity(nk); NU];
    let mut max_h: f64 = 0.0;
    for k in 0..nk {
        let lk: SVector<f64, NX> = solve_fixed(&sim.phi[k].transpose(), &l0)
            .ok_or_else(|| TimeOptError::Invalid("singular state transition matrix".into()))?;
        let (_, b) = jacobians_guarded(model, sim.t_s[k], &sim.x[k], &sim.u[k]);
        for (i, s) in sigma.iter_mut().enumerate() {
            s.push(lk.dot(&b.column(i)));
        }
        let f = model.derivative(sim.t_s[k], &sim.x[k], &sim.u[k]);
        max_h = max_h.max((1.0 + lk.dot(&f)).abs());
    }
    let mut max_mismatch = 0.0f64;
    let (mut at_t, mut at_i) = (0.0, 0);
    let mut extra = Vec::new();
    for i in 0..NU {
        let scale = sigma[i]
            .iter()
            .map(|v| v.abs())
            .fold(0.0, f64::max)
            .max(1e-300);
        for k in 0..nk {
            if switch_points[i].contains(&k) {
                continue;
            }
            // The input held on the step starting at k (and for the last point, the one
            // ending there).
            let u = if k + 1 < nk {
                sim.u[k][i]
            } else {
                sim.u[k - 1][i]
            };
            let s = sigma[i][k];
            if s * u > 0.0 {
                let mm = s.abs() / scale;
                if mm > max_mismatch {
                    max_mismatch = mm;
                    at_t = sim.t_s[k];
                    at_i = i;
                }
            }
        }
        for k in 1..nk {
            let crosses = sigma[i][k - 1] * sigma[i][k] < 0.0;
            let near_switch = switch_points[i].iter().any(|&q| q + 1 >= k && q <= k + 1);
            if crosses && !near_switch {
                extra.push((i, sim.t_s[k]));
            }
        }
    }
    let satisfied = residual <= opt.residual_tol && max_mismatch <= opt.mismatch_tol;
    Ok(PmpReport {
        costate0: l0.iter().copied().collect(),
        conditions: m,
        rank,
        rank_augmented,
        singular_values: svd.singular_values.iter().copied().collect(),
        residual,
        underdetermined: rank < NX,
        satisfied,
        max_mismatch,
        mismatch_time_s: at_t,
        mismatch_input: at_i,
        max_abs_hamiltonian: max_h,
        extra_zero_crossings: extra,
        velocity_reversals: sim.reversals.clone(),
        t_s: sim.t_s,
        sigma,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::timeopt::bangbang::{BangBangOptions, Pattern, solve};
    use crate::timeopt::testmodels::DoubleIntegrator;
    use nalgebra::{Vector1, Vector2};

    #[test]
    fn double_integrator_costate_is_analytic() {
        // q'' = u, 0 -> d = 1 with b = 1: t_f = 2, switch at 1. lambda1 constant,
        // lambda2 = lambda2(0) - lambda1 t, sigma = lambda2; sigma(1) = 0 and H(0) = 1 + lambda2(0) b
        // = 0 give lambda(0) = (-1, -1).
        let tr = Transfer {
            x0: Vector2::zeros(),
            xf: Vector2::new(1.0, 0.0),
            bounds: Vector1::new(1.0),
        };
        let pattern = Pattern {
            initial_signs: Vector1::new(1.0),
            switches: [1],
        };
        let sol = solve(
            &DoubleIntegrator,
            &tr,
            &pattern,
            &BangBangOptions::default(),
        )
        .unwrap();
        let r = test(&DoubleIntegrator, &tr, &sol, &PmpOptions::default()).unwrap();
        assert!(r.satisfied, "{r:?}");
        assert_eq!(r.rank, 2);
        assert!((r.costate0[0] + 1.0).abs() < 1e-8 && (r.costate0[1] + 1.0).abs() < 1e-8);
        assert!(r.max_abs_hamiltonian < 1e-8);
        // Start negative and switch twice: minimizing t_f drives the first switch to 0 (no
        // better control exists), and the degenerate switch fails the conditions.
        let bad = Pattern {
            initial_signs: Vector1::new(-1.0),
            switches: [2],
        };
        let s2 = solve(&DoubleIntegrator, &tr, &bad, &BangBangOptions::default()).unwrap();
        let r2 = test(&DoubleIntegrator, &tr, &s2, &PmpOptions::default()).unwrap();
        assert!(!r2.satisfied, "{r2:?}");
        assert!(s2.t_final_s >= sol.t_final_s - 1e-9);
    }
}
