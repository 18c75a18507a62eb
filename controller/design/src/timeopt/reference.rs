//! Time-optimal solutions as reference trajectories (the adaptive re-simulation check is
//! [`crate::timeopt::adaptive`]).
//!
//! # Time scaling
//!
//! The tracker and perturbation designs need a final time that is a multiple of every sampling
//! period (tracker chapter (21), (38); [`crate::trajectory::common_final_time_ns`]). Stretching
//! a time-optimal motion in time (as [`crate::trajectory::Trajectory::time_scaled`] does) keeps
//! the states' shape but not the dynamics: the stretched motion needs a different input
//! (inverse dynamics), which is not piecewise constant on the same intervals and, for a
//! bang-bang or saturated control, need not be within the bounds where the original was at
//! them. So the reference is *re-planned* instead: the same parameterization (same `N`, same
//! sub-steps) is solved with the final time fixed at the sampled value
//! ([`super::param::ParamOptions::fixed_t_final_s`]), starting from the minimum-time control;
//! its input and states are consistent with the model and within the bounds by construction.
//! Its `N` intervals are of `t_f / N`, not periods: a table of one period holds the re-plan's
//! mean over each period, a resampled plan that drives the model elsewhere. For one period,
//! [`super::grid`] plans on the period's grid itself (`trajopt --period`).
//!
//! # X-Y robot
//!
//! [`xy_conservative_motion`]: the time-optimal motions of the X-Y table with the conservative
//! current bounds of the tracker chapter, `|u| <= 5` A (42) and `|u| <= 8` A (44) against the
//! actual 10 A (43), by control parameterization (the table's Coulomb friction makes the
//! starting point non-smooth; the axes are decoupled, so the slower axis sets `t_f` and the
//! faster one has a non-unique, non-bang-bang control).

use crate::timeopt::param::{self, InitialGuess, ParamOptions, ParamSolution};
use crate::timeopt::{TimeOptError, Transfer};
use crate::trajectory::{Trajectory, TrajectoryMeta, common_final_time_ns};
use nalgebra::SVector;
use plant_model::model::Dynamics;

pub use crate::timeopt::adaptive::{ADAPTIVE_TOL, resimulate_adaptive};

/// A trajectory from the sub-step grid of a solution: states `x_grid` at `t_grid_s`, the input
/// of the interval that starts at each sample (the last sample repeats the last input).
pub fn trajectory_from_grid<const NX: usize, const NU: usize>(
    t_grid_s: &[f64],
    x_grid: &[SVector<f64, NX>],
    input_at: impl Fn(usize, f64) -> SVector<f64, NU>,
    meta: TrajectoryMeta,
) -> Result<Trajectory, TimeOptError> {
    let n = t_grid_s.len();
    let mut u = Vec::with_capacity(n);
    for (k, &t) in t_grid_s.iter().enumerate() {
        u.push(input_at(k, t).iter().copied().collect());
    }
    let tr = Trajectory {
        t_s: t_grid_s.to_vec(),
        x: x_grid.iter().map(|x| x.iter().copied().collect()).collect(),
        u,
        meta,
    };
    tr.validate()?;
    Ok(tr)
}

/// The trajectory of a piecewise-constant solution on its sub-step grid.
pub fn param_trajectory<const NX: usize, const NU: usize>(
    sol: &ParamSolution<NX, NU>,
    meta: TrajectoryMeta,
) -> Result<Trajectory, TimeOptError> {
    let n = sol.u.len();
    let s = sol.substeps;
    trajectory_from_grid(
        &sol.t_grid_s,
        &sol.x_grid,
        |k, _| sol.u[(k / s).min(n - 1)],
        meta,
    )
}

/// Re-plan a minimum-time solution on the smallest final time that is a multiple of every
/// period (module text): returns the fixed-final-time solution (the input itself when the
/// minimum time is already on the grid).
pub fn replan_for_periods<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    tr: &Transfer<NX, NU>,
    sol: &ParamSolution<NX, NU>,
    opt: &ParamOptions,
    periods_ns: &[u64],
) -> Result<ParamSolution<NX, NU>, TimeOptError> {
    let tf_ns = common_final_time_ns(sol.t_final_s, periods_ns)?;
    let tf = tf_ns as f64 * 1e-9;
    let fixed = ParamOptions {
        fixed_t_final_s: Some(tf),
        intervals: sol.u.len(),
        substeps: sol.substeps,
        ..opt.clone()
    };
    let guess = InitialGuess::Controls {
        u: sol.u.clone(),
        t_final_s: tf,
    };
    let mut out = param::solve(model, tr, &fixed, &guess)?;
    // The grid's last point is exactly the sampled final time.
    if let Some(last) = out.t_grid_s.last_mut() {
        *last = tf;
    }
    out.iterations += sol.iterations;
    Ok(out)
}

/// The X-Y table's time-optimal rest-to-rest motion from the origin to `xf_m` (positions, m)
/// with current bounds `bound_a` on both axes (5 A: (42), 8 A: (44)).
pub fn xy_conservative_motion(
    xf_m: [f64; 2],
    bound_a: f64,
    opt: &ParamOptions,
) -> Result<ParamSolution<4, 2>, TimeOptError> {
    let table = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
    let tr = Transfer {
        x0: SVector::<f64, 4>::zeros(),
        xf: SVector::<f64, 4>::new(xf_m[0], xf_m[1], 0.0, 0.0),
        bounds: SVector::<f64, 2>::new(bound_a, bound_a),
    };
    param::solve(&table, &tr, opt, &InitialGuess::Default)
}
