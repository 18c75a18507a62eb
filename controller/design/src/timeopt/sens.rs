//! Forward sensitivities of the fixed-step RK4 map: the exact derivatives of one classical
//! Runge-Kutta step `x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4)` with respect to the state, the (held)
//! input and the step length, from the model's Jacobians at the four stage states.
//!
//! With `A_j = df/dx`, `B_j = df/du` at stage `j`:
//!
//! - `dk1 = A1 dx + B1 du`,
//! - `dk2 = A2 (dx + h/2 dk1 + dh/2 k1) + B2 du`,
//! - `dk3 = A3 (dx + h/2 dk2 + dh/2 k2) + B3 du`,
//! - `dk4 = A4 (dx + h dk3 + dh k3) + B4 du`,
//! - `dx+ = dx + dh/6 (k1 + 2 k2 + 2 k3 + k4) + h/6 (dk1 + 2 dk2 + 2 dk3 + dk4)`.
//!
//! The models are taken as autonomous: the time argument is passed on but its derivative is not
//! part of the sensitivities (every preset is time-invariant).
//!
//! # Jacobians at non-smooth points
//!
//! Where a model has analytic Jacobians they are used; elsewhere
//! [`crate::linearize::numerical_jacobians`] (central differences). Coulomb friction makes `f`
//! discontinuous in a joint velocity at zero: a central difference across the jump gives a
//! meaningless `c / eps` entry exactly where a joint breaks away from rest. There each column is
//! also differenced one-sidedly *in the direction the state moves* (`sign f_j`), which is the
//! derivative on the side the trajectory goes to; when the two disagree the one-sided one is
//! taken.
//!
//! # Crossing a discontinuity
//!
//! When a velocity state of the `[positions, velocities]` layout changes sign within a step and
//! `f` jumps there (Coulomb friction reversing), the derivative of the RK4 map misses the jump of
//! the flow. [`saltation`] gives the saltation matrix `I + (f+ - f-) n^T / (n^T f-)` of the
//! crossing (`n` the unit vector of that velocity): applied to the sensitivities after the step,
//! it accounts for the moving crossing instant (to first order in the step; the crossing is
//! located by linear interpolation).

use nalgebra::{SMatrix, SVector};
use plant_model::model::Dynamics;

/// A step's new state and its derivatives.
#[derive(Debug, Clone, Copy)]
pub struct StepSens<const NX: usize, const NU: usize> {
    pub x_next: SVector<f64, NX>,
    /// `d x+ / d x`.
    pub dx: SMatrix<f64, NX, NX>,
    /// `d x+ / d u`.
    pub du: SMatrix<f64, NX, NU>,
    /// `d x+ / d h`.
    pub dh: SVector<f64, NX>,
}

/// `(df/dx, df/du)` with the non-smooth guard of the module text.
pub fn jacobians_guarded<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t_s: f64,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
    if let Some(j) = model.jacobians(t_s, x, u) {
        return j;
    }
    guard(model, t_s, x, u, &model.derivative(t_s, x, u))
}

/// `f` and `(df/dx, df/du)` at one point, with the guard of [`jacobians_guarded`] (one model
/// call where the model shares their work).
#[allow(clippy::type_complexity)]
pub fn derivative_and_jacobians_guarded<
    const NX: usize,
    const NU: usize,
    D: Dynamics<NX, NU> + ?Sized,
>(
    model: &D,
    t_s: f64,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> (SVector<f64, NX>, SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
    match model.derivative_and_jacobians(t_s, x, u) {
        (f, Some((a, b))) => (f, a, b),
        (f, None) => {
            let (a, b) = guard(model, t_s, x, u, &f);
            (f, a, b)
        }
    }
}

/// Numerical Jacobians with one-sided columns where the central ones straddle a jump.
fn guard<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t_s: f64,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    f0: &SVector<f64, NX>,
) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
    let (mut a, b) = crate::linearize::numerical_jacobians(model, t_s, x, u);
    for j in 0..NX {
        let dir = if f0[j] >= 0.0 { 1.0 } else { -1.0 };
        let h = f64::EPSILON.sqrt() * x[j].abs().max(1.0) * dir;
        let mut xp = *x;
        xp[j] += h;
        let one = (model.derivative(t_s, &xp, u) - f0) / h;
        let central = a.column(j).into_owned();
        if (one - central).norm() > 1e-4 * (1.0 + one.norm()) {
            a.set_column(j, &one);
        }
    }
    (a, b)
}

/// One RK4 step with its exact sensitivities (module text).
pub fn rk4_step_sens<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t_s: f64,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    h_s: f64,
) -> StepSens<NX, NU> {
    let id = SMatrix::<f64, NX, NX>::identity();
    let half = 0.5 * h_s;
    let (k1, a1, b1) = derivative_and_jacobians_guarded(model, t_s, x, u);
    let x2 = x + k1 * half;
    let (k2, a2, b2) = derivative_and_jacobians_guarded(model, t_s + half, &x2, u);
    let x3 = x + k2 * half;
    let (k3, a3, b3) = derivative_and_jacobians_guarded(model, t_s + half, &x3, u);
    let x4 = x + k3 * h_s;
    let (k4, a4, b4) = derivative_and_jacobians_guarded(model, t_s + h_s, &x4, u);

    let k1x = a1;
    let k1u = b1;
    let k2x = a2 * (id + k1x * half);
    let k2u = a2 * k1u * half + b2;
    let k2h = a2 * k1 * 0.5;
    let k3x = a3 * (id + k2x * half);
    let k3u = a3 * k2u * half + b3;
    let k3h = a3 * (k2 * 0.5 + k2h * half);
    let k4x = a4 * (id + k3x * h_s);
    let k4u = a4 * k3u * h_s + b4;
    let k4h = a4 * (k3 + k3h * h_s);

    let sum_k = k1 + k2 * 2.0 + k3 * 2.0 + k4;
    let w = h_s / 6.0;
    StepSens {
        x_next: x + sum_k * w,
        dx: id + (k1x + k2x * 2.0 + k3x * 2.0 + k4x) * w,
        du: (k1u + k2u * 2.0 + k3u * 2.0 + k4u) * w,
        dh: sum_k / 6.0 + (k2h * 2.0 + k3h * 2.0 + k4h) * w,
    }
}

/// Smallest velocity used to evaluate `f` on either side of a zero-velocity surface: above the
/// friction model's "at rest" threshold, far below its stick band.
const SIDE_VELOCITY: f64 = 1e-6;

/// The saltation matrix of a velocity reversal within the step from `x` to `x_next`, if a
/// velocity state (second half of an even-sized state) changes sign there and `f` jumps across
/// it; with the crossing's time fraction and the index of the velocity state. `None` when
/// nothing is crossed or `f` is continuous there.
pub fn saltation<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t_s: f64,
    x: &SVector<f64, NX>,
    x_next: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> Option<(SMatrix<f64, NX, NX>, f64, usize)> {
    if NX < 2 || !NX.is_multiple_of(2) {
        return None;
    }
    for j in NX / 2..NX {
        let (v0, v1) = (x[j], x_next[j]);
        // A reversal: strictly opposite signs, both clear of the "at rest" level.
        if !(v0 * v1 < 0.0 && v0.abs() > SIDE_VELOCITY && v1.abs() > SIDE_VELOCITY) {
            continue;
        }
        let theta = v0 / (v0 - v1);
        let xc = x + (x_next - x) * theta;
        let at = |v: f64| {
            let mut y = xc;
            y[j] = v;
            model.derivative(t_s, &y, u)
        };
        let (s0, s1) = (v0.signum(), v1.signum());
        let (f_minus, f_plus) = (at(SIDE_VELOCITY * s0), at(SIDE_VELOCITY * s1));
        // The jump with the smooth (linear) part of the change removed: for a smooth f,
        // f(+d) - f(-d) and (f(+3d) - f(-3d)) / 3 agree to O(d^3); a jump adds to the first the
        // whole jump and to the second a third of it.
        let wide = (at(3.0 * SIDE_VELOCITY * s1) - at(3.0 * SIDE_VELOCITY * s0)) / 3.0;
        let narrow = f_plus - f_minus;
        let jump = (narrow - wide) * 1.5;
        let scale = f_minus.norm().max(f_plus.norm()).max(1e-300);
        // n^T f- : the rate at which the velocity crosses zero.
        let rate = f_minus[j];
        if jump.norm() <= 1e-7 * scale || rate.abs() < 1e-12 {
            continue;
        }
        let mut s = SMatrix::<f64, NX, NX>::identity();
        for r in 0..NX {
            s[(r, j)] += jump[r] / rate;
        }
        return Some((s, theta, j));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector2, Vector4};
    use plant_model::arm::{ArmParams, TwoLinkArm};
    use plant_model::integrate::rk4_step;

    #[test]
    fn rk4_step_sensitivities_match_finite_differences() {
        let arm = TwoLinkArm::new(ArmParams::IBM7535);
        let x = Vector4::new(0.3, -0.7, 1.2, -2.0);
        let u = Vector2::new(20.0, -7.0);
        let h = 0.01;
        let s = rk4_step_sens(&arm, 0.0, &x, &u, h);
        assert_eq!(s.x_next, rk4_step(&arm, 0.0, &x, &u, h));
        let e = 1e-6;
        for j in 0..4 {
            let (mut xp, mut xm) = (x, x);
            xp[j] += e;
            xm[j] -= e;
            let fd =
                (rk4_step(&arm, 0.0, &xp, &u, h) - rk4_step(&arm, 0.0, &xm, &u, h)) / (2.0 * e);
            let err = (fd - s.dx.column(j)).amax();
            assert!(err < 1e-8, "dx column {j}: {err:e}");
        }
        for j in 0..2 {
            let (mut up, mut um) = (u, u);
            up[j] += e;
            um[j] -= e;
            let fd =
                (rk4_step(&arm, 0.0, &x, &up, h) - rk4_step(&arm, 0.0, &x, &um, h)) / (2.0 * e);
            let err = (fd - s.du.column(j)).amax();
            assert!(err < 1e-9, "du column {j}: {err:e}");
        }
        let eh = 1e-7;
        let fd = (rk4_step(&arm, 0.0, &x, &u, h + eh) - rk4_step(&arm, 0.0, &x, &u, h - eh))
            / (2.0 * eh);
        assert!((fd - s.dh).amax() < 1e-6, "dh: {} vs {}", fd, s.dh);
    }

    #[test]
    fn breakaway_from_rest_uses_the_one_sided_derivative() {
        // At rest with friction the central difference straddles the Coulomb jump.
        let arm = TwoLinkArm::new(ArmParams::IBM7535_FRICTION);
        let x = Vector4::zeros();
        let u = Vector2::new(25.0, -9.0);
        let (a, _) = jacobians_guarded(&arm, 0.0, &x, &u);
        // Away from rest (moving the way it breaks away) the analytic Jacobian exists.
        let f = arm.derivative(0.0, &x, &u);
        let xm = Vector4::new(0.0, 0.0, 0.02 * f[2].signum(), 0.02 * f[3].signum());
        let (am, _) = arm.jacobians(0.0, &xm, &u).unwrap();
        assert!((a - am).amax() < 0.05 * am.amax(), "{a} vs {am}");
    }

    #[test]
    fn a_friction_reversal_has_a_saltation_matrix() {
        let arm = TwoLinkArm::new(ArmParams::IBM7535_FRICTION);
        let x = Vector4::new(0.0, 0.0, 0.05, 0.3);
        let u = Vector2::new(-25.0, 0.0);
        // Step until joint 1 reverses.
        let mut xk = x;
        let mut found = None;
        for _ in 0..100 {
            let xn = rk4_step(&arm, 0.0, &xk, &u, 0.001);
            if let Some(s) = saltation(&arm, 0.0, &xk, &xn, &u) {
                found = Some(s);
                break;
            }
            xk = xn;
        }
        let (s, theta, j) = found.expect("joint 1 reverses under -25 N m");
        assert_eq!(j, 2);
        assert!((0.0..=1.0).contains(&theta));
        assert!((s - SMatrix::<f64, 4, 4>::identity()).amax() > 1e-4);
        // Without friction there is no jump.
        let smooth = TwoLinkArm::new(ArmParams::IBM7535);
        let xn = rk4_step(&smooth, 0.0, &xk, &u, 0.01);
        assert!(saltation(&smooth, 0.0, &xk, &xn, &u).is_none());
    }
}
