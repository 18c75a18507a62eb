//! The continuous-time model interface.
//!
//! A model is `x' = f(x, u, t)` with measured outputs `y = g(x)`. Sizes are const generics so the
//! maths stays in `nalgebra` fixed-size types; the plant process is monomorphised per preset.

use nalgebra::SVector;

/// Continuous-time dynamics `x' = f(x, u, t)`.
pub trait Dynamics<const NX: usize, const NU: usize> {
    /// State derivative at time `t_s` (seconds) for state `x` and input `u`.
    fn derivative(&self, t_s: f64, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX>;
}

/// A plant model: dynamics, outputs, and the actuator limits of the physical device.
pub trait Model<const NX: usize, const NU: usize, const NY: usize>: Dynamics<NX, NU> {
    /// Measured outputs `y = g(x)` (noise-free; sensors add noise on top).
    fn output(&self, x: &SVector<f64, NX>) -> SVector<f64, NY>;

    /// Contact or spring force in N, where the model has one.
    fn contact_force_n(&self, _x: &SVector<f64, NX>) -> Option<f64> {
        None
    }

    /// Symmetric actuator limits: the plant applies `u_i` clipped to `[-b_i, b_i]`.
    fn input_bounds(&self) -> SVector<f64, NU>;
}
