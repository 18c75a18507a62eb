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

/// Bisection steps that locate an impact within a step: the instant is found to `h / 2^50`.
const IMPACT_BISECTIONS: u32 = 50;

/// Find the fraction `theta` of a step at which `gap` reaches zero, given that it is negative at
/// `theta = 0` and not at `theta = 1`; `partial(theta)` is the state after the partial step.
fn locate_impact<const NX: usize>(
    gap: impl Fn(&SVector<f64, NX>) -> f64,
    partial: impl Fn(f64) -> SVector<f64, NX>,
) -> f64 {
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..IMPACT_BISECTIONS {
        let mid = 0.5 * (lo + hi);
        if gap(&partial(mid)) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

/// One RK4 step that stops at an impact, applies the model's jump and finishes the step.
pub fn rk4_step_impacts<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t_s: f64,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    h_s: f64,
) -> SVector<f64, NX> {
    let x1 = rk4_step(model, t_s, x, u, h_s);
    let Some(imp) = model.impact() else { return x1 };
    if !(imp.gap(x) < 0.0 && imp.gap(&x1) >= 0.0) {
        return x1;
    }
    let theta = locate_impact(|y| imp.gap(y), |th| rk4_step(model, t_s, x, u, th * h_s));
    let at = imp.jump(&rk4_step(model, t_s, x, u, theta * h_s));
    let rest = (1.0 - theta) * h_s;
    if rest <= 0.0 {
        at
    } else {
        rk4_step(model, t_s + theta * h_s, &at, u, rest)
    }
}

/// Integrate over `[t0_s, t0_s + interval_s]` with `substeps` equal RK4 steps, input held
/// constant (zero-order hold), impacts located within their step. `substeps == 0` or a
/// non-positive interval returns `x` unchanged.
pub fn rk4_substeps<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t0_s: f64,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    interval_s: f64,
    substeps: u32,
) -> SVector<f64, NX> {
    rk4_substeps_with(model, t0_s, x, u, interval_s, substeps, |_, _| {})
}

/// [`rk4_substeps`] calling `after_step(h, &mut x)` after every step: the hook through which the
/// plant adds the increment of its system noise over the step.
pub fn rk4_substeps_with<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t0_s: f64,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    interval_s: f64,
    substeps: u32,
    mut after_step: impl FnMut(f64, &mut SVector<f64, NX>),
) -> SVector<f64, NX> {
    if substeps == 0 || interval_s <= 0.0 {
        return *x;
    }
    let h = interval_s / f64::from(substeps);
    let mut xk = *x;
    for i in 0..substeps {
        xk = rk4_step_impacts(model, t0_s + f64::from(i) * h, &xk, u, h);
        after_step(h, &mut xk);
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
    after_step: impl FnMut(f64, &mut SVector<f64, NX>),
) -> SVector<f64, NX> {
    if interval_s <= 0.0 {
        return *x;
    }
    let n = max_step_count(interval_s, max_step_s);
    rk4_substeps_with(model, t0_s, x, u, interval_s, n, after_step)
}

/// The number of equal steps [`rk4_max_step`] takes over `interval_s`: as few as keep each at
/// most `max_step_s`, at least one.
pub fn max_step_count(interval_s: f64, max_step_s: f64) -> u32 {
    let n = (interval_s / max_step_s).ceil().max(1.0);
    // `n` is at least 1 and bounded by interval/step, far below u32::MAX for sane inputs.
    if n > f64::from(u32::MAX) {
        u32::MAX
    } else {
        n as u32
    }
}

/// Tolerances of the adaptive integrator: a step is accepted when every component's error
/// estimate is below `atol + rtol * |x|` in the RMS sense.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    pub rtol: f64,
    pub atol: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            rtol: 1e-9,
            atol: 1e-12,
        }
    }
}

/// Work done by the adaptive integrator.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct AdaptiveStats {
    /// Accepted steps.
    pub accepted: u64,
    /// Rejected (retried) steps.
    pub rejected: u64,
    /// Evaluations of the dynamics.
    pub evaluations: u64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntegrateError {
    #[error("tolerances must be positive and finite (rtol {rtol}, atol {atol})")]
    BadTolerances { rtol: f64, atol: f64 },
    #[error(
        "step size underflow at t = {t_s} s (h = {h_s:e} s): the dynamics are too stiff or discontinuous for these tolerances"
    )]
    StepUnderflow { t_s: f64, h_s: f64 },
    #[error("more than {max_steps} steps before t = {t_s} s")]
    TooManySteps { max_steps: u64, t_s: f64 },
}

/// Adaptive Dormand-Prince 5(4) (Dormand & Prince 1980; Hairer, Norsett & Wanner, Solving ODEs
/// I, II.5): fifth-order solution, embedded fourth-order error estimate, FSAL.
#[derive(Debug, Clone)]
pub struct Dopri5 {
    pub tol: Tolerances,
    /// Upper bound on accepted plus rejected steps per call.
    pub max_steps: u64,
    /// Largest step (s).
    pub max_step_s: f64,
    /// Step to try next; carried across calls so that piecewise integration keeps its pace.
    h_next: Option<f64>,
    pub stats: AdaptiveStats,
}

const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const B1: f64 = 35.0 / 384.0;
const B3: f64 = 500.0 / 1113.0;
const B4: f64 = 125.0 / 192.0;
const B5: f64 = -2187.0 / 6784.0;
const B6: f64 = 11.0 / 84.0;
// Fifth minus fourth order weights: the error estimate.
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;

impl Dopri5 {
    pub fn new(tol: Tolerances) -> Result<Self, IntegrateError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(tol.rtol) || !ok(tol.atol) {
            return Err(IntegrateError::BadTolerances {
                rtol: tol.rtol,
                atol: tol.atol,
            });
        }
        Ok(Self {
            tol,
            max_steps: 10_000_000,
            max_step_s: f64::INFINITY,
            h_next: None,
            stats: AdaptiveStats::default(),
        })
    }

    /// Integrate from `(t0_s, x)` to `t1_s` with the input held constant, calling `observe` after
    /// every accepted step (with the step's end time and state).
    pub fn integrate<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
        &mut self,
        model: &D,
        t0_s: f64,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        t1_s: f64,
        mut observe: impl FnMut(f64, &SVector<f64, NX>),
    ) -> Result<SVector<f64, NX>, IntegrateError> {
        let mut t = t0_s;
        let mut x = *x;
        if t1_s <= t0_s {
            return Ok(x);
        }
        let span = t1_s - t0_s;
        let mut h = self.h_next.unwrap_or(span.min(1e-3)).min(self.max_step_s);
        let mut k1 = model.derivative(t, &x, u);
        self.stats.evaluations += 1;
        let mut steps = 0u64;
        let mut last_rejected = false;
        while t < t1_s {
            steps += 1;
            if steps > self.max_steps {
                return Err(IntegrateError::TooManySteps {
                    max_steps: self.max_steps,
                    t_s: t,
                });
            }
            let remaining = t1_s - t;
            let last = h >= remaining;
            let hs = if last { remaining } else { h };
            if hs < 1e-14 * t.abs().max(1.0) {
                return Err(IntegrateError::StepUnderflow { t_s: t, h_s: hs });
            }
            let (x_new, k7, err_vec) = dp_step(model, t, &x, &k1, u, hs);
            self.stats.evaluations += 6;
            let mut sum = 0.0;
            for i in 0..NX {
                let sc = self.tol.atol + self.tol.rtol * x[i].abs().max(x_new[i].abs());
                sum += (err_vec[i] / sc).powi(2);
            }
            // A non-finite trial (NaN or overflow) is a rejected step like any other.
            let err = (sum / NX as f64).sqrt();
            if err <= 1.0 {
                let impact = model
                    .impact()
                    .filter(|imp| imp.gap(&x) < 0.0 && imp.gap(&x_new) >= 0.0);
                if let Some(imp) = impact {
                    // Stop at the impact, jump, and go on from there with a fresh derivative.
                    let theta = locate_impact(
                        |y| imp.gap(y),
                        |th| dp_step(model, t, &x, &k1, u, th * hs).0,
                    );
                    self.stats.evaluations += 6 * u64::from(IMPACT_BISECTIONS + 1) + 1;
                    t += theta * hs;
                    x = imp.jump(&dp_step(model, t - theta * hs, &x, &k1, u, theta * hs).0);
                    k1 = model.derivative(t, &x, u);
                    self.stats.accepted += 1;
                    observe(t, &x);
                    continue;
                }
                t = if last { t1_s } else { t + hs };
                x = x_new;
                k1 = k7;
                self.stats.accepted += 1;
                observe(t, &x);
                let mut fac = if err == 0.0 {
                    5.0
                } else {
                    0.9 * err.powf(-0.2)
                };
                fac = fac.clamp(0.2, 5.0);
                if last_rejected {
                    fac = fac.min(1.0);
                }
                last_rejected = false;
                // A final step clipped to the end time keeps the pace it interrupted.
                h = if last && hs < h { h } else { hs * fac }.min(self.max_step_s);
            } else {
                self.stats.rejected += 1;
                last_rejected = true;
                let fac = if err.is_finite() {
                    (0.9 * err.powf(-0.2)).clamp(0.1, 1.0)
                } else {
                    0.1
                };
                h = hs * fac;
            }
        }
        self.h_next = Some(h);
        Ok(x)
    }
}

/// One Dormand-Prince step: the fifth-order state, the derivative there (FSAL), and the error
/// estimate.
fn dp_step<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    t: f64,
    x: &SVector<f64, NX>,
    k1: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    hs: f64,
) -> (SVector<f64, NX>, SVector<f64, NX>, SVector<f64, NX>) {
    let k1 = *k1;
    let k2 = model.derivative(t + hs / 5.0, &(x + k1 * (hs * A21)), u);
    let k3 = model.derivative(t + hs * 0.3, &(x + (k1 * A31 + k2 * A32) * hs), u);
    let k4 = model.derivative(
        t + hs * 0.8,
        &(x + (k1 * A41 + k2 * A42 + k3 * A43) * hs),
        u,
    );
    let k5 = model.derivative(
        t + hs * 8.0 / 9.0,
        &(x + (k1 * A51 + k2 * A52 + k3 * A53 + k4 * A54) * hs),
        u,
    );
    let k6 = model.derivative(
        t + hs,
        &(x + (k1 * A61 + k2 * A62 + k3 * A63 + k4 * A64 + k5 * A65) * hs),
        u,
    );
    let x_new = x + (k1 * B1 + k3 * B3 + k4 * B4 + k5 * B5 + k6 * B6) * hs;
    let k7 = model.derivative(t + hs, &x_new, u);
    let err = (k1 * E1 + k3 * E3 + k4 * E4 + k5 * E5 + k6 * E6 + k7 * E7) * hs;
    (x_new, k7, err)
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
    fn dopri5_meets_its_tolerance_on_a_known_solution() {
        let m = Oscillator { w: 2.0 };
        let x0 = Vector2::new(1.0, 0.0);
        let t = 10.0;
        let exact = Vector2::new((m.w * t).cos(), -m.w * (m.w * t).sin());
        let mut last = f64::INFINITY;
        for rtol in [1e-6, 1e-8, 1e-10] {
            let mut d = Dopri5::new(Tolerances {
                rtol,
                atol: rtol * 1e-2,
            })
            .unwrap();
            let x = d
                .integrate(&m, 0.0, &x0, &Vector1::new(0.0), t, |_, _| {})
                .unwrap();
            let err = (x - exact).norm();
            // Global error within a modest multiple of the tolerance times the span.
            assert!(err < rtol * 100.0, "rtol {rtol}: error {err}");
            assert!(err < last, "tighter tolerance did not reduce the error");
            last = err;
            assert!(d.stats.accepted > 10);
        }
    }

    #[test]
    fn dopri5_lands_exactly_on_the_end_time_and_refuses_bad_tolerances() {
        let m = Oscillator { w: 1.0 };
        let mut d = Dopri5::new(Tolerances::default()).unwrap();
        let mut last_t = 0.0;
        d.integrate(
            &m,
            0.0,
            &Vector2::new(1.0, 0.0),
            &Vector1::new(0.0),
            1.2345,
            |t, _| last_t = t,
        )
        .unwrap();
        assert_eq!(last_t, 1.2345);
        assert!(
            Dopri5::new(Tolerances {
                rtol: 0.0,
                atol: 1e-9
            })
            .is_err()
        );
        assert!(
            Dopri5::new(Tolerances {
                rtol: 1e-6,
                atol: f64::NAN
            })
            .is_err()
        );
    }

    #[test]
    fn max_step_splits_into_equal_steps() {
        let m = Oscillator { w: 2.0 };
        let x0 = Vector2::new(1.0, 0.0);
        let u = Vector1::new(0.0);
        let a = rk4_max_step(&m, 0.0, &x0, &u, 0.0105, 0.001, |_, _| {});
        let b = rk4_substeps(&m, 0.0, &x0, &u, 0.0105, 11);
        assert_eq!(a, b);
        assert_eq!(rk4_max_step(&m, 0.0, &x0, &u, 0.0, 0.001, |_, _| {}), x0);
    }
}
