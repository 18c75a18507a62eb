//! The continuous-time model interface.
//!
//! A model is `x' = f(x, u, t)` with measured outputs `y = g(x)`. Sizes are const generics so the
//! maths stays in `nalgebra` fixed-size types; the plant process is monomorphised per preset.

use nalgebra::{SMatrix, SVector};

/// Continuous-time dynamics `x' = f(x, u, t)`.
pub trait Dynamics<const NX: usize, const NU: usize> {
    /// State derivative at time `t_s` (seconds) for state `x` and input `u`.
    fn derivative(&self, t_s: f64, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX>;

    /// An impact surface, for models with impulsive contacts; the integrators locate the instant
    /// the gap closes and apply the jump there.
    fn impact(&self) -> Option<&dyn Impact<NX>> {
        None
    }

    /// The analytic Jacobians `(df/dx, df/du)` at `(t, x, u)` where the model provides them and
    /// is smooth there; `None` otherwise (the linearization then differentiates numerically).
    fn jacobians(
        &self,
        _t_s: f64,
        _x: &SVector<f64, NX>,
        _u: &SVector<f64, NU>,
    ) -> Option<(SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>)> {
        None
    }

    /// [`Self::derivative`] and [`Self::jacobians`] at one point, for a model that can share
    /// their work (the same values as the two calls).
    #[allow(clippy::type_complexity)]
    fn derivative_and_jacobians(
        &self,
        t_s: f64,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
    ) -> (
        SVector<f64, NX>,
        Option<(SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>)>,
    ) {
        (self.derivative(t_s, x, u), self.jacobians(t_s, x, u))
    }
}

/// A unilateral impact: free while `gap(x) < 0`; when the gap reaches 0 the state jumps.
pub trait Impact<const NX: usize> {
    fn gap(&self, x: &SVector<f64, NX>) -> f64;
    /// The state just after the impact (velocities reversed with restitution).
    fn jump(&self, x: &SVector<f64, NX>) -> SVector<f64, NX>;
}

/// What an output measures, so that sensor options (encoder counts, force resolution) apply to
/// the right outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputKind {
    /// A joint angle (rad), from an encoder.
    Angle,
    /// A linear position (m), from an encoder.
    Length,
    /// An angular velocity (rad/s), from a tacho.
    AngularRate,
    /// A linear velocity (m/s), from a tacho.
    Speed,
    /// A force (N), from a force sensor.
    Force,
    /// An armature current (A), from a drive's current sensor.
    Current,
}

/// A plant model: dynamics, outputs, and the actuator limits of the physical device.
pub trait Model<const NX: usize, const NU: usize, const NY: usize>: Dynamics<NX, NU> {
    /// Measured outputs `y = g(x)` (noise-free; sensors add noise on top).
    fn output(&self, x: &SVector<f64, NX>) -> SVector<f64, NY>;

    /// What each output measures.
    fn output_kinds(&self) -> [OutputKind; NY];

    /// The full state for an initial state given in the nominal model's states (models that add
    /// states, such as backlash, extend it).
    fn state_from_nominal(&self, x0: &[f64]) -> SVector<f64, NX> {
        SVector::from_iterator(x0.iter().copied())
    }

    /// Contact or spring force in N, where the model has one.
    fn contact_force_n(&self, _x: &SVector<f64, NX>) -> Option<f64> {
        None
    }

    /// Symmetric actuator limits: the plant applies `u_i` clipped to `[-b_i, b_i]`.
    fn input_bounds(&self) -> SVector<f64, NU>;

    /// The velocity of the actuator of input `i` (what a controlled stop brings to rest). By
    /// default the state is `[positions..., velocities...]` with the actuated dofs first.
    fn actuator_velocity(&self, x: &SVector<f64, NX>, i: usize) -> f64 {
        x[NX / 2 + i]
    }

    /// The state held by the brakes: every velocity zero (default layout: the second half).
    fn braked(&self, x: &SVector<f64, NX>) -> SVector<f64, NX> {
        SVector::from_fn(|i, _| if i < NX / 2 { x[i] } else { 0.0 })
    }
}
