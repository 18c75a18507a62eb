//! Time-optimal controls of rigid manipulators (issue 7): the thesis chapter "Computation of
//! time-optimal controls applied to rigid manipulators with friction" (sections III-VI,
//! Appendix B), for any model `x' = f(x) + B(x) u` with bounds `|u_i| <= b_i` (eqs [6]-[9]).
//!
//! - [`param`]: control parameterization (section VI, [33]-[34]): the input piecewise constant on
//!   `N` equal intervals of `t_f / N`, `min t_f` subject to `x(t_f) = x_f`, the bounds and
//!   optional joint-velocity bounds; exact gradients by forward sensitivities of the RK4 map
//!   ([`sens`]); a small SQP ([`sqp`]) with `clarabel` QP subproblems.
//! - [`best`]: the default strategy of the parameterization (issue 22): homotopy in `N`
//!   (5 → 10 → 20), starts from the rungs' switch structures refined by the bang-bang search,
//!   the best feasible run kept; what `trajopt` runs.
//! - [`bangbang`]: bang-bang search (section V): switching times and `t_f` such that
//!   `x(t_f) = x_f`, by Levenberg-Marquardt on the exact switch-time sensitivities, and with more
//!   unknowns than states `min t_f` by the same SQP.
//! - [`pmp`]: the numerical Pontryagin test (section IV, [19]-[25]): is there an initial costate
//!   that regenerates the bang-bang control through the switching functions?
//! - [`grid`]: a reference planned on the sampling grid itself (each interval one period, the
//!   smallest number of periods that reaches the target), what a single-period table needs.
//! - [`reference`]: solutions as [`crate::trajectory::Trajectory`] references on a common
//!   sampling grid (fixed-final-time re-solve), and the X-Y robot's time-optimal motions with
//!   the conservative bounds of the tracker chapter (42), (44).
//! - [`segments`]: the simulation with sensitivities all three integrate (RK4 steps, [`sens`]);
//!   [`adaptive`]: the adaptive re-simulation check of a solution.
//! - [`cli`]: the `trajopt` and `bangbang` commands (clap `Args` and JSON results).
//!
//! # Optimizer
//!
//! A hand-written SQP rather than a crate: the problems are small and dense (at most a few
//! hundred variables), the objective is linear (`t_f`), and what matters is exact
//! gradients plus a robust elastic (l1) treatment of the terminal equality constraints from a
//! poor initial guess. The `slsqp`/`cobyla` ports on crates.io take finite-difference or
//! callback gradients without the elastic mode (an infeasible linearization aborts them), and
//! COBYLA is derivative-free. `clarabel` (a maintained interior-point conic solver) solves the
//! QP subproblems. See [`sqp`] for the algorithm (Sl1QP with a trust region, damped BFGS,
//! second-order correction).
//!
//! # Initial guesses
//!
//! - Control parameterization: a caller-given guess, e.g. a bang-bang solution sampled onto the
//!   intervals ([`param::InitialGuess::Controls`] with the interval averages of
//!   [`bangbang::BangBangSolution::mean_input`]), or by
//!   default the deterministic rest-to-rest guess: each input `+b_i sign(dq_i)` for the first
//!   half and the opposite for the second (0 for a joint that does not move), `t_f` from the
//!   double-integrator estimate `2 sqrt(|dq_i| / (|B_ii(x0)| b_i))` (`B` at the inputs pushed
//!   the way each joint must go), then a deterministic multi-start over `t_f` = 1.5, 2.2, 1 and 3
//!   times that estimate, each one free-final-time SQP run (the line search of [`sqp`] copes
//!   with the inconsistent linearizations of such a start by SLSQP's relaxation; the thesis's
//!   way in, a fixed-final-time solve first, is no longer needed); the first start whose SQP
//!   converges is taken, else the best feasible one.
//! - Bang-bang: the switches of each input evenly spaced in `(0, t_f)`, over a deterministic set
//!   of final-time guesses and pattern shifts ([`bangbang::solve`]); or caller-given switch
//!   times.

//! # Findings on the thesis cases
//!
//! IBM 7535 (`ibm7535`), `b = (25, 9)` N m, rest at 0 to rest at `x_f`, RK4 steps of at most
//! 1 ms for the bang-bang search, 20 intervals of 10 sub-steps for the parameterization;
//! release build, `thesis_report` in `thesis.rs`:
//!
//! | case | thesis | here | PMP test |
//! | --- | --- | --- | --- |
//! | A0, 0.975 rad, signs `+,-`, switches 1, 2 | 1.085 s; u1 at 0.5423, u2 at 0.088, 0.588; satisfies | 1.08411 s; 0.54205; 0.08730, 0.58730 | satisfied (rank 4/4, no mismatch, max H 1e-10) |
//! | A0, 1.5 rad | 1.28 s, fails | 1.28361 s | fails: extra zero of sigma_1 at 0.774 s, mismatch 0.66 |
//! | A1, 1.0 rad, switches 2, 2 | 1.09 s, fails | 1.09221 s (min t_f over the family) | **satisfied** (5 conditions, rank 4, consistent, regenerated) |
//! | A1, 1.5 rad | 1.235 s | 1.22340 s | **satisfied** |
//! | B0, (0.76, -2 pi), switches 3, 1 | 0.975 s; 0.191, 0.4873, 0.784; 0.4873; satisfies | 0.97681 s; 0.1900, 0.4884, 0.7868; 0.4884 | satisfied (rank 4/5, consistent) |
//! | B0 with (A6) friction | 0.976 s, fails | 0.97696 s | fails (residual 7e-4, mismatch 0.016 near the third u1 switch); joint 1 reverses at 0.38 and 0.60 s |
//! | parameterization, 0.975 | 1.095 s | 1.08504 s by the default strategy ([`best`], converged, 0.32 s) and by the plain default start of [`param::solve`] (9 ms); before the line-search SQP that start ended at 1.08898 s (not converged, 2028 iterations, 3.7 s) | |
//! | parameterization, 1.5 | 1.225 s | 1.22436 s (default strategy, 0.2 s; the plain default start too) | |
//!
//! The default strategy on the 20 cases of `best`'s tests (issue 22; release, 2026-12-17, a
//! shared machine whose speed varies by up to 2x): every `t_f` within 0.01 % of an independent
//! scan over 48 structures at `N = 20` (the friction cases up to 0.008 % below it); 0.10-1.9 s
//! per case, median 0.36 s at `N = 20` and 0.40 s at `N = 40`
//! (0.11-3.8 s; the slowest, friction 1.5 rad, ends at its iteration cap) (the goals:
//! 0.5 s and 2 s). `cargo bench -p design --bench timeopt`: the strategy
//! for 0.975 rad 318 ms at `N = 20`, 717 ms at `N = 40`; one SQP run from the plain default
//! start 8.7 ms (3.8 s before the line search). Against scipy's SLSQP with exact gradients
//! (`scripts/timeopt-scipy.sh`, both in the same run): from the same start (SLSQP's default
//! guess, given to `trajopt --init`), 31-100 times faster to the same `t_f` within 0.1 % over
//! seven problems (least 31: 0 to 1 rad on joint 2); the whole strategy, every start included,
//! against that one SLSQP run 0.9-9.6 times. SLSQP from that start stalls at a local minimum 0.13 %
//! above the strategy at `N = 40` and 0.7 % above it with friction. Runs end `converged`,
//! `settled` (feasible, the objective no longer falling: the trust region held by a kink of
//! the Coulomb band) or `step_too_small` (`trajopt` exits 3).
//!
//! Where this disagrees with the thesis, the reason: for `p + 1 > n` unknowns the search here
//! *minimizes* `t_f` over the solutions of `x(t_f) = x_f`; at such a minimum the first-order
//! conditions of the parameter problem, `grad t_f + J^T nu = 0`, are exactly the switch
//! conditions [24] and `H(t_f) = 0` [25] with `lambda(t_f) = nu`, so the linear conditions are
//! always consistent (the rank deficiency the thesis attributes to the symmetry of type B0 in
//! Appendix B holds for every stationary member of the family, not only for B0). The thesis
//! found its A1 solutions with a terminal penalty over the same unknowns, which lands on *some*
//! member of the one-parameter family with nearly the same `t_f` (its 1.09 s against 1.0922 s
//! here), and computed the costate from the first three switches only: at a non-stationary
//! member the fourth condition fails, hence its verdict. The A1 solutions here are stationary,
//! regenerate their control, and for 1.5 rad beat both the thesis's A1 (1.235 s) and its
//! parameterization (1.225 s) — consistent with the thesis's own remark that the optimum is
//! flat there. The non-trivial part of the test for `p + 1 > n` is therefore the
//! regeneration (sign) check, which A0 at 1.5 rad fails.
//!
//! With friction the failure is small and not conclusive: RK4 steps across the Coulomb jumps
//! (velocity reversals of joint 1, and breakaway at the start) with an `O(h)` local error, the
//! saltation matrices are applied after the step instead of at the located crossing, and the
//! adaptive re-simulation differs from the RK4 map by 2e-4 at `t_f` (`terminal_error` reports
//! it). The reversals are detected and reported; an exact treatment would split the RK4 step at
//! the crossing.
//!
//! X-Y table, 0.6 m and 0.4 m, rest to rest, 20 intervals: 0.7427 s with 5 A (42), 0.5698 s with
//! 8 A (44), 0.5266 s with the actual 10 A (43); the adaptive re-simulation differs by 6e-4
//! to 7e-4 m (Coulomb friction as the axes come to rest, same cause as above).
//!

pub mod adaptive;
pub mod bangbang;
pub mod best;
pub(crate) mod dense_qp;
pub mod grid;
pub mod param;
pub mod pmp;
pub mod progress;
pub mod reference;
pub mod segments;
pub mod sens;
pub mod sqp;

pub use segments::{Record, SegSim};

use crate::trajectory::{InvalidTrajectory, TimeGridError};
use nalgebra::{Const, Dyn, OMatrix, SVector};

/// Errors of the time-optimal tools.
#[derive(Debug, thiserror::Error)]
pub enum TimeOptError {
    #[error("invalid problem: {0}")]
    Invalid(String),
    #[error("QP subproblem: {0}")]
    Qp(String),
    #[error("no solution found: {0}")]
    NotConverged(String),
    #[error(transparent)]
    Integrate(#[from] plant_model::integrate::IntegrateError),
    /// A solution is not a valid trajectory.
    #[error(transparent)]
    Trajectory(#[from] InvalidTrajectory),
    /// No common final time of the periods.
    #[error(transparent)]
    TimeGrid(#[from] TimeGridError),
}

/// Sensitivities of the state with respect to `P` parameters: `NX x P`.
pub type Sens<const NX: usize> = OMatrix<f64, Const<NX>, Dyn>;

/// A time-optimal transfer: from rest or any state `x0` to `xf` with `|u_i| <= bounds_i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transfer<const NX: usize, const NU: usize> {
    pub x0: SVector<f64, NX>,
    pub xf: SVector<f64, NX>,
    /// The input bounds `b_i > 0` (SI units of the input: N m for the arms, A for the X-Y
    /// table).
    pub bounds: SVector<f64, NU>,
}

impl<const NX: usize, const NU: usize> Transfer<NX, NU> {
    /// Check the sizes' values: finite states, positive finite bounds.
    pub fn validate(&self) -> Result<(), TimeOptError> {
        if self.x0.iter().chain(self.xf.iter()).any(|v| !v.is_finite()) {
            return Err(TimeOptError::Invalid("x0 and xf must be finite".into()));
        }
        if let Some(i) = self
            .bounds
            .iter()
            .position(|b| !(b.is_finite() && *b > 0.0))
        {
            return Err(TimeOptError::Invalid(format!(
                "bound {} must be positive and finite, is {}",
                i + 1,
                self.bounds[i]
            )));
        }
        Ok(())
    }
}

/// Differences of the final state to the target scaled for reporting: the Euclidean norm of
/// `x(t_f) - x_f` in the states' SI units.
pub fn terminal_error<const NX: usize>(x: &SVector<f64, NX>, xf: &SVector<f64, NX>) -> f64 {
    (x - xf).norm()
}

#[cfg(test)]
mod thesis;

#[cfg(test)]
pub(crate) mod testmodels {
    use nalgebra::{Matrix2, Vector1, Vector2};
    use plant_model::model::Dynamics;

    /// The double integrator `q'' = u`: from rest at 0 to rest at `d` with `|u| <= b` the
    /// time-optimal control is bang-bang, `t_f = 2 sqrt(d / b)`, one switch at `t_f / 2`.
    pub struct DoubleIntegrator;

    impl Dynamics<2, 1> for DoubleIntegrator {
        fn derivative(&self, _t: f64, x: &Vector2<f64>, u: &Vector1<f64>) -> Vector2<f64> {
            Vector2::new(x[1], u[0])
        }
        fn jacobians(
            &self,
            _t: f64,
            _x: &Vector2<f64>,
            _u: &Vector1<f64>,
        ) -> Option<(Matrix2<f64>, Vector2<f64>)> {
            Some((Matrix2::new(0.0, 1.0, 0.0, 0.0), Vector2::new(0.0, 1.0)))
        }
    }

    /// The same without analytic Jacobians (the numerical fallback).
    pub struct DoubleIntegratorNumeric;

    impl Dynamics<2, 1> for DoubleIntegratorNumeric {
        fn derivative(&self, _t: f64, x: &Vector2<f64>, u: &Vector1<f64>) -> Vector2<f64> {
            Vector2::new(x[1], u[0])
        }
    }
}
