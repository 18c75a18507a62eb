//! Fixed-step integrators.

use crate::model::Dynamics;
use nalgebra::SVector;

/// One classical Runge-Kutta step of length `h_s` from `(t_s, x)` with the input held constant.
pub fn rk4_step<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t_s: f64,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    h_s: f64,
) -> SVector<f64, NX> {
    let k1 = model.derivative(t_s, x, u);
    let k2 = model.derivative(t_s + 0.5 * h_s, &(x + k1 * (0.5 * h_s)), u);
    let k3 = model.derivative(t_s + 0.5 * h_s, &(x + k2 * (0.5 * h_s)), u);
    let k4 = model.derivative(t_s + h_s, &(x + k3 * h_s), u);
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h_s / 6.0)
}

/// Integrate over `[t0_s, t0_s + interval_s]` with `substeps` equal RK4 steps, input held
/// constant (zero-order hold). `substeps == 0` or a non-positive interval returns `x` unchanged.
pub fn rk4_substeps<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t0_s: f64,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    interval_s: f64,
    substeps: u32,
) -> SVector<f64, NX> {
    if substeps == 0 || interval_s <= 0.0 {
        return *x;
    }
    let h = interval_s / f64::from(substeps);
    let mut xk = *x;
    for i in 0..substeps {
        xk = rk4_step(model, t0_s + f64::from(i) * h, &xk, u, h);
    }
    xk
}

/// Integrate over `[t0_s, t0_s + interval_s]` with RK4 steps no longer than `max_step_s`
/// (equal steps, as few as that allows). Used by the real-time plant, whose integration
/// intervals end wherever a command arrives.
pub fn rk4_max_step<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t0_s: f64,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    interval_s: f64,
    max_step_s: f64,
) -> SVector<f64, NX> {
    if interval_s <= 0.0 {
        return *x;
    }
    let n = (interval_s / max_step_s).ceil().max(1.0);
    // `n` is at least 1 and bounded by interval/step, far below u32::MAX for sane inputs.
    let n = if n > f64::from(u32::MAX) {
        u32::MAX
    } else {
        n as u32
    };
    rk4_substeps(model, t0_s, x, u, interval_s, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector1, Vector2};

    /// Harmonic oscillator x'' = -w^2 x with a known solution.
    struct Oscillator {
        w: f64,
    }
    impl Dynamics<2, 1> for Oscillator {
        fn derivative(&self, _t: f64, x: &Vector2<f64>, u: &Vector1<f64>) -> Vector2<f64> {
            Vector2::new(x[1], -self.w * self.w * x[0] + u[0])
        }
    }

    fn error_after(steps: u32) -> f64 {
        let m = Oscillator { w: 2.0 };
        let x0 = Vector2::new(1.0, 0.0);
        let t = 3.0;
        let x = rk4_substeps(&m, 0.0, &x0, &Vector1::new(0.0), t, steps);
        let exact = Vector2::new((m.w * t).cos(), -m.w * (m.w * t).sin());
        (x - exact).norm()
    }

    #[test]
    fn rk4_is_fourth_order_on_a_linear_system() {
        // Halving the step must divide the global error by about 2^4 = 16.
        let errors: Vec<f64> = [50, 100, 200, 400]
            .iter()
            .map(|&n| error_after(n))
            .collect();
        for pair in errors.windows(2) {
            let order = (pair[0] / pair[1]).log2();
            assert!(
                (order - 4.0).abs() < 0.15,
                "observed order {order}, errors {errors:?}"
            );
        }
        assert!(errors[3] < 1e-6, "error with 400 steps: {}", errors[3]);
    }

    #[test]
    fn constant_input_shifts_the_equilibrium() {
        // x'' = -w^2 x + u has the exact solution x = u/w^2 + (x0 - u/w^2) cos(w t).
        let m = Oscillator { w: 1.5 };
        let u = Vector1::new(0.9);
        let x = rk4_substeps(&m, 0.0, &Vector2::new(0.0, 0.0), &u, 2.0, 400);
        let xe = 0.4 + (0.0 - 0.4) * (1.5f64 * 2.0).cos();
        assert!((x[0] - xe).abs() < 1e-9, "{} vs {}", x[0], xe);
    }

    #[test]
    fn max_step_splits_into_equal_steps() {
        let m = Oscillator { w: 2.0 };
        let x0 = Vector2::new(1.0, 0.0);
        let u = Vector1::new(0.0);
        let a = rk4_max_step(&m, 0.0, &x0, &u, 0.0105, 0.001);
        let b = rk4_substeps(&m, 0.0, &x0, &u, 0.0105, 11);
        assert_eq!(a, b);
        assert_eq!(rk4_max_step(&m, 0.0, &x0, &u, 0.0, 0.001), x0);
    }
}
