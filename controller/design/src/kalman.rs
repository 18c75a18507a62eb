//! The discrete noise model and the Kalman one-step-ahead predictor of the LQG chapter
//! (steps 5, 6, 11, 12; eqs [25]-[27]).
//!
//! - The system noise `w` of `x' = A x + B u + w`, white with intensity `Xi`, adds over one
//!   interval the discrete noise of covariance
//!   `Xi_k = integral over [t_k, t_k+1] of Phi(t_k+1, s) Xi Phi(t_k+1, s)' ds`
//!   (Van Loan's block exponential for constant `A`; RK4 on `P' = A P + P A' + Xi` from 0 for a
//!   time-varying one). This matches the plant's noise, whose increments over a step `h` have
//!   covariance `Xi h`.
//! - `Theta` is the covariance of the measurement noise of each sample, used as the discrete
//!   covariance as the thesis does ([43]-[44]; MATLAB's `kalmd` would divide a continuous
//!   intensity by the period instead) and as the plant applies it.
//! - Predictor [25]-[27]: `H_k = Phi_k P_k C_k' (C_k P_k C_k' + Theta_k)^-1`,
//!   `P_k+1 = (Phi_k - H_k C_k) P_k (Phi_k - H_k C_k)' + H_k Theta_k H_k' + Xi_k`, `P_0 = Sigma_0`,
//!   with the estimate `x^_k+1 = (Phi_k - H_k C_k) x^_k + H_k y_k + Gamma_k u_k` [28a].

use nalgebra::{DMatrix, SMatrix};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KalmanError {
    #[error(
        "interval {k}: C_k P_k C_k' + Theta_k is not positive definite (give the measurement noise a covariance Theta > 0)"
    )]
    Innovation { k: usize },
    #[error(
        "the steady-state predictor iteration did not converge in {iterations} steps: is (Phi, C) detectable?"
    )]
    NoSteadyState { iterations: usize },
    #[error("the noise integral is not finite: the period is too long for these dynamics")]
    NonFinite,
}

fn symmetrize<const K: usize>(m: &SMatrix<f64, K, K>) -> SMatrix<f64, K, K> {
    (m + m.transpose()) * 0.5
}

/// `Xi_k` of a constant system over `t_s` by Van Loan's method:
/// `exp([[-A, Xi], [0, A']] T) = [[., F12], [0, F22]]` gives `Xi_k = F22' F12`.
pub fn noise_integral_lti<const N: usize>(
    a: &SMatrix<f64, N, N>,
    xi: &SMatrix<f64, N, N>,
    t_s: f64,
) -> Result<SMatrix<f64, N, N>, KalmanError> {
    let mut c = DMatrix::<f64>::zeros(2 * N, 2 * N);
    for i in 0..N {
        for j in 0..N {
            c[(i, j)] = -a[(i, j)] * t_s;
            c[(i, N + j)] = xi[(i, j)] * t_s;
            c[(N + i, N + j)] = a[(j, i)] * t_s;
        }
    }
    let e = c.exp();
    if !e.iter().all(|v| v.is_finite()) {
        return Err(KalmanError::NonFinite);
    }
    let f12 = SMatrix::<f64, N, N>::from_fn(|i, j| e[(i, N + j)]);
    let f22 = SMatrix::<f64, N, N>::from_fn(|i, j| e[(N + i, N + j)]);
    Ok(symmetrize(&(f22.transpose() * f12)))
}

/// `Xi_k` of a time-varying system: RK4 on `P' = A(t) P + P A(t)' + Xi` from `P(t0) = 0`.
pub fn noise_integral_tv<const N: usize>(
    a: impl Fn(f64) -> SMatrix<f64, N, N>,
    xi: &SMatrix<f64, N, N>,
    t0_s: f64,
    t_s: f64,
    substeps: u32,
) -> SMatrix<f64, N, N> {
    let n = substeps.max(1);
    let h = t_s / f64::from(n);
    let f = |t: f64, p: &SMatrix<f64, N, N>| {
        let at = a(t);
        at * p + p * at.transpose() + xi
    };
    let mut p = SMatrix::<f64, N, N>::zeros();
    for i in 0..n {
        let t = t0_s + f64::from(i) * h;
        let k1 = f(t, &p);
        let k2 = f(t + 0.5 * h, &(p + k1 * (0.5 * h)));
        let k3 = f(t + 0.5 * h, &(p + k2 * (0.5 * h)));
        let k4 = f(t + h, &(p + k3 * h));
        p += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
    symmetrize(&p)
}

/// One predictor step [25]-[26a]: from `P_k` to `(H_k, P_k+1)`.
pub fn predictor_step<const N: usize, const P: usize>(
    k: usize,
    phi: &SMatrix<f64, N, N>,
    c: &SMatrix<f64, P, N>,
    xi_k: &SMatrix<f64, N, N>,
    theta: &SMatrix<f64, P, P>,
    p: &SMatrix<f64, N, N>,
) -> Result<(SMatrix<f64, N, P>, SMatrix<f64, N, N>), KalmanError> {
    let s = symmetrize(&(c * p * c.transpose() + theta));
    let s_inv = s.cholesky().ok_or(KalmanError::Innovation { k })?.inverse();
    let h = phi * p * c.transpose() * s_inv;
    let closed = phi - h * c;
    let p_next = closed * p * closed.transpose() + h * theta * h.transpose() + xi_k;
    Ok((h, symmetrize(&p_next)))
}

/// The time-varying predictor over `N` intervals: gains `H_0..H_{N-1}` and covariances
/// `P_0..P_N` (`P_0 = Sigma_0`).
#[allow(clippy::type_complexity)]
pub fn predictor<const N: usize, const P: usize>(
    intervals: &[(SMatrix<f64, N, N>, SMatrix<f64, P, N>, SMatrix<f64, N, N>)],
    theta: &SMatrix<f64, P, P>,
    sigma0: &SMatrix<f64, N, N>,
) -> Result<(Vec<SMatrix<f64, N, P>>, Vec<SMatrix<f64, N, N>>), KalmanError> {
    let mut gains = Vec::with_capacity(intervals.len());
    let mut covs = Vec::with_capacity(intervals.len() + 1);
    let mut p = *sigma0;
    covs.push(p);
    for (k, (phi, c, xi_k)) in intervals.iter().enumerate() {
        let (h, p_next) = predictor_step(k, phi, c, xi_k, theta, &p)?;
        gains.push(h);
        p = p_next;
        covs.push(p);
    }
    Ok((gains, covs))
}

/// The steady-state predictor gain and covariance of a constant system.
pub fn predictor_steady<const N: usize, const P: usize>(
    phi: &SMatrix<f64, N, N>,
    c: &SMatrix<f64, P, N>,
    xi_k: &SMatrix<f64, N, N>,
    theta: &SMatrix<f64, P, P>,
) -> Result<(SMatrix<f64, N, P>, SMatrix<f64, N, N>), KalmanError> {
    const MAX: usize = 1_000_000;
    let mut p = *xi_k;
    for it in 0..MAX {
        let (_, p_next) = predictor_step(0, phi, c, xi_k, theta, &p)?;
        let change = (p_next - p).amax();
        p = p_next;
        if it > 2 && change <= 1e-13 * p.amax().max(f64::MIN_POSITIVE) {
            let (h, _) = predictor_step(0, phi, c, xi_k, theta, &p)?;
            return Ok((h, p));
        }
        if !p.iter().all(|v| v.is_finite()) {
            break;
        }
    }
    Err(KalmanError::NoSteadyState { iterations: MAX })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix1, Matrix1x2, Matrix2, Vector2};
    use plant_model::noise::{Gaussian, rng};

    #[test]
    fn the_noise_integral_matches_its_closed_form_and_both_methods_agree() {
        // Scalar x' = -l x + w: Xi_k = xi (1 - e^(-2 l T)) / (2 l).
        let (l, xi, t) = (1.7f64, 0.3, 0.25);
        let k = noise_integral_lti(&Matrix1::new(-l), &Matrix1::new(xi), t).unwrap();
        let exact = xi * (1.0 - (-2.0 * l * t).exp()) / (2.0 * l);
        assert!((k[0] - exact).abs() < 1e-14, "{} vs {exact}", k[0]);
        // A damped double integrator: Van Loan vs sub-stepped RK4.
        let a = Matrix2::new(0.0, 1.0, -4.0, -0.8);
        let xi = Matrix2::new(0.0, 0.0, 0.0, 2.0);
        let vl = noise_integral_lti(&a, &xi, 0.1).unwrap();
        let tv = noise_integral_tv(|_| a, &xi, 0.0, 0.1, 100);
        assert!(
            (vl - tv).amax() < 1e-12 * vl.amax().max(1.0),
            "{vl} vs {tv}"
        );
        // Short intervals: Xi_k ~ Xi T.
        let short = noise_integral_lti(&a, &xi, 1e-6).unwrap();
        assert!((short[(1, 1)] / 1e-6 - 2.0).abs() < 1e-5);
    }

    /// The predictor's error covariance against a Monte-Carlo estimate on a linear system.
    #[test]
    fn the_predictor_covariance_matches_a_monte_carlo_estimate() {
        let a = Matrix2::new(0.0, 1.0, -4.0, -0.8);
        let t = 0.1;
        let phi = {
            let d = crate::dlq::discretize_lti(
                &a,
                &SMatrix::<f64, 2, 1>::zeros(),
                &Matrix2::zeros(),
                &Matrix1::new(1.0),
                t,
            )
            .unwrap();
            d.phi
        };
        let xi_k = noise_integral_lti(&a, &Matrix2::new(0.0, 0.0, 0.0, 2.0), t).unwrap();
        let c = Matrix1x2::new(1.0, 0.0);
        let theta = Matrix1::new(0.01);
        let sigma0 = Matrix2::new(0.04, 0.0, 0.0, 0.09);
        let n = 30;
        let (gains, covs) = predictor(&vec![(phi, c, xi_k); n], &theta, &sigma0).unwrap();
        let w = Gaussian::<2>::from_rows(
            &[
                vec![xi_k[(0, 0)], xi_k[(0, 1)]],
                vec![xi_k[(1, 0)], xi_k[(1, 1)]],
            ],
            2,
        )
        .unwrap();
        let v = Gaussian::<1>::from_rows(&[vec![0.01]], 1).unwrap();
        let x0 = Gaussian::<2>::from_rows(&[vec![0.04, 0.0], vec![0.0, 0.09]], 2).unwrap();
        let mut r = rng(11);
        let runs = 10_000;
        let mut acc = vec![Matrix2::zeros(); n + 1];
        for _ in 0..runs {
            let mut x = x0.draw(&mut r, 1.0);
            let mut xh = Vector2::zeros();
            for k in 0..=n {
                let e = x - xh;
                acc[k] += e * e.transpose();
                if k == n {
                    break;
                }
                let y = c * x + v.draw(&mut r, 1.0);
                xh = (phi - gains[k] * c) * xh + gains[k] * y;
                x = phi * x + w.draw(&mut r, 1.0);
            }
        }
        for k in [0, 1, 5, n] {
            let mc = acc[k] / f64::from(runs);
            // Sampling error of a variance over 10000 runs: about 1.4 % of it.
            let rel = (mc - covs[k]).amax() / covs[k].amax();
            assert!(rel < 0.06, "k = {k}: Monte-Carlo {mc} vs P_k {}", covs[k]);
        }
        // And it settles on the steady-state predictor.
        let (h_inf, p_inf) = predictor_steady(&phi, &c, &xi_k, &theta).unwrap();
        assert!((gains[n - 1] - h_inf).amax() < 1e-6 * h_inf.amax());
        assert!((covs[n] - p_inf).amax() < 1e-6 * p_inf.amax());
    }

    #[test]
    fn a_singular_innovation_is_refused() {
        let e = predictor_step(
            3,
            &Matrix2::identity(),
            &Matrix1x2::new(0.0, 0.0),
            &Matrix2::zeros(),
            &Matrix1::new(0.0),
            &Matrix2::identity(),
        )
        .unwrap_err();
        assert_eq!(e, KalmanError::Innovation { k: 3 });
    }
}
