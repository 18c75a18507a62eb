//! The adaptive re-simulation check: a piecewise-constant solution integrated again with the
//! plant's adaptive Dormand-Prince integrator, to compare with the fixed RK4 steps it was
//! computed on ([`crate::timeopt::terminal_error`]).

use crate::timeopt::TimeOptError;
use nalgebra::SVector;
use plant_model::integrate::{Dopri5, Tolerances};
use plant_model::model::Dynamics;

/// Tolerances of the adaptive re-simulation.
pub const ADAPTIVE_TOL: Tolerances = Tolerances {
    rtol: 1e-11,
    atol: 1e-13,
};

/// Integrate pieces of constant input `(u, length)` from `x0` with the plant's adaptive
/// Dormand-Prince integrator (restarted at every piece, where the input jumps).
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
        // A fresh integrator per piece: the first step is sized for the new input.
        let mut d = Dopri5::new(ADAPTIVE_TOL)?;
        x = d.integrate(model, t, &x, u, t + len, |_, _| {})?;
        t += len;
    }
    Ok(x)
}
