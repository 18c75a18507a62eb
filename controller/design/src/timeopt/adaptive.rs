//! The adaptive re-simulation check: a piecewise-constant solution integrated again with the
//! plant's adaptive Dormand-Prince integrator, to compare with the fixed RK4 steps it was
//! computed on ([`crate::timeopt::terminal_error`]).

use crate::timeopt::TimeOptError;
use nalgebra::SVector;
use plant_model::integrate::{Dopri5, Tolerances, rk4_step};
use plant_model::model::Dynamics;

/// Tolerances of the adaptive re-simulation.
pub const ADAPTIVE_TOL: Tolerances = Tolerances {
    rtol: 1e-11,
    atol: 1e-13,
};

/// Pieces shorter than this (s) are one RK4 step instead of an adaptive integration: below the
/// adaptive integrator's resolution of time (`1e-14 t`, its step underflow), as the piece
/// between two switch times a search has merged (`|f| 1e-12` of state, far below its
/// tolerances).
pub const SLIVER_S: f64 = 1e-12;

/// Integrate pieces of constant input `(u, length)` from `x0` with the plant's adaptive
/// Dormand-Prince integrator (restarted at every piece, where the input jumps; a piece shorter
/// than [`SLIVER_S`] is one RK4 step).
pub fn resimulate_adaptive<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    x0: &SVector<f64, NX>,
    pieces: &[(SVector<f64, NU>, f64)],
) -> Result<SVector<f64, NX>, TimeOptError> {
    let mut x = *x0;
    let mut t = 0.0;
    for (u, len) in pieces {
        if *len <= 0.0 {
            continue;
        }
        if *len < SLIVER_S {
            x = rk4_step(model, t, &x, u, *len);
            t += len;
            continue;
        }
        // A fresh integrator per piece: the first step is sized for the new input.
        let mut d = Dopri5::new(ADAPTIVE_TOL)?;
        x = d.integrate(model, t, &x, u, t + len, |_, _| {})?;
        t += len;
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::timeopt::testmodels::DoubleIntegrator;
    use nalgebra::{Vector1, Vector2};

    /// A piece of 1e-16 s late in a motion (two merged switches) is below the adaptive
    /// integrator's resolution; it is stepped over, not an underflow.
    #[test]
    fn a_sliver_between_two_pieces_is_no_step_underflow() {
        let pieces = [
            (Vector1::new(1.0), 0.5751174414310609),
            (Vector1::new(-1.0), 1.1102230246251565e-16),
            (Vector1::new(-1.0), 0.4248825585689391),
        ];
        let x = resimulate_adaptive(&DoubleIntegrator, &Vector2::zeros(), &pieces).unwrap();
        // +1 for t1, then -1 for 1 - t1: x = t1^2 / 2 + t1 (1 - t1) - (1 - t1)^2 / 2.
        let t1: f64 = 0.5751174414310609;
        let want = t1 * t1 / 2.0 + t1 * (1.0 - t1) - (1.0 - t1).powi(2) / 2.0;
        assert!((x[0] - want).abs() < 1e-12, "{x}");
        assert!((x[1] - (2.0 * t1 - 1.0)).abs() < 1e-12, "{x}");
    }
}
