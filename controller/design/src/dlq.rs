//! Digital optimal LQ design: the regulator and tracker of the thesis (tracker chapter, eqs
//! (19)-(28)) that account for the continuous-time behaviour *between* samples of a zero-order
//! hold input, so that "large" sampling times work. Pure mathematics: no I/O.
//!
//! For `x' = A(t) x + B(t) u` with `u` held over `[t_k, t_k + T)` and the continuous cost
//! `integral of x'Qx + u'Ru` (plus `x'Hx` at the end), the exact discrete equivalent over one
//! interval is (25a)-(25f):
//! `Phi_k`, `Gamma_k`, `Q_k = int Phi'Q Phi`, `M_k = int Phi'Q Gamma`,
//! `R_k = int (R + Gamma'Q Gamma)`, and for a tracker of `x_r(t)` also (28)
//! `L_k = int x_r'Q Phi`, `T_k = int x_r'Q Gamma`, `X_k = int x_r'Q x_r`.
//! Constant systems use the block matrix exponential of Van Loan (1978); time-varying ones
//! integrate the transition matrices and the integrals together with RK4 over a fixed number of
//! sub-steps (the thesis uses 10).
//!
//! An input delay `0 <= tau < T` (the input of `x_k` acting from `t_k + tau`): [`delay`].
//!
//! `R_k > 0` even when `R = 0`, as long as the weighted states move with the input within one
//! interval: the digital problem stays regular where the continuous one is singular.

use nalgebra::{DMatrix, SMatrix, SVector};

pub mod delay;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DlqError {
    #[error("the sampling period must be positive and finite, got {0} s")]
    BadPeriod(f64),
    #[error("the input delay must be in [0, T) = [0, {t_s}) s, got {tau_s} s")]
    BadDelay { tau_s: f64, t_s: f64 },
    #[error("{name} must be symmetric positive semidefinite: {why}")]
    BadWeight { name: &'static str, why: String },
    #[error(
        "interval {k}: the discrete control weight R_k is not positive definite (smallest eigenvalue {min_eig:e}); with R = 0 this happens when no weighted state moves with the input within one interval: weight such a state, or make R > 0"
    )]
    RkNotPositiveDefinite { k: usize, min_eig: f64 },
    #[error("interval {k}: R_k + Gamma_k' S Gamma_k is not positive definite")]
    Singular { k: usize },
    #[error(
        "the steady-state Riccati iteration did not converge in {iterations} steps: is (Phi, Gamma) stabilizable and the weighted part detectable?"
    )]
    NoSteadyState { iterations: usize },
    #[error("the discretization is not finite: the period is too long for these dynamics")]
    NonFinite,
}

/// The discrete equivalent of one sampling interval (25a)-(25f).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Discretized<const N: usize, const M: usize> {
    pub phi: SMatrix<f64, N, N>,
    pub gamma: SMatrix<f64, N, M>,
    pub qk: SMatrix<f64, N, N>,
    pub mk: SMatrix<f64, N, M>,
    pub rk: SMatrix<f64, M, M>,
}

/// The tracker integrals (28) of one interval, as column vectors: `l = L_k'`, `t = T_k'`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerIntegrals<const N: usize, const M: usize> {
    pub l: SVector<f64, N>,
    pub t: SVector<f64, M>,
    pub x: f64,
}

fn check_period(t_s: f64) -> Result<(), DlqError> {
    if t_s.is_finite() && t_s > 0.0 {
        Ok(())
    } else {
        Err(DlqError::BadPeriod(t_s))
    }
}

/// Check that a weight is symmetric positive semidefinite.
pub fn check_weight<const K: usize>(
    name: &'static str,
    w: &SMatrix<f64, K, K>,
) -> Result<(), DlqError> {
    let scale = w.amax().max(f64::MIN_POSITIVE);
    if !w.iter().all(|v| v.is_finite()) {
        return Err(DlqError::BadWeight {
            name,
            why: "has a non-finite entry".into(),
        });
    }
    if (w - w.transpose()).amax() > 1e-12 * scale {
        return Err(DlqError::BadWeight {
            name,
            why: "is not symmetric".into(),
        });
    }
    let min = min_eigenvalue(w);
    if min < -1e-12 * scale {
        return Err(DlqError::BadWeight {
            name,
            why: format!("has the eigenvalue {min:e}"),
        });
    }
    Ok(())
}

/// Smallest eigenvalue of a symmetric matrix (set-up code: a dynamic matrix is fine here).
pub fn min_eigenvalue<const K: usize>(w: &SMatrix<f64, K, K>) -> f64 {
    DMatrix::from_fn(K, K, |i, j| w[(i, j)])
        .symmetric_eigenvalues()
        .min()
}

fn symmetrize<const K: usize>(m: &SMatrix<f64, K, K>) -> SMatrix<f64, K, K> {
    (m + m.transpose()) * 0.5
}

/// Discretize a constant system over `t_s` with the block matrix exponential (Van Loan 1978):
/// with `z = [x; u]`, `A_z = [[A, B], [0, 0]]`, `Q_z = diag(Q, R)`,
/// `exp([[-A_z', Q_z], [0, A_z]] T) = [[., G], [0, F]]` gives `F = [[Phi, Gamma], [0, I]]` and
/// `F' G = [[Q_k, M_k], [M_k', R_k]]`.
pub fn discretize_lti<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
    t_s: f64,
) -> Result<Discretized<N, M>, DlqError> {
    check_period(t_s)?;
    check_weight("Q", q)?;
    check_weight("R", r)?;
    let nz = N + M;
    let mut c = DMatrix::<f64>::zeros(2 * nz, 2 * nz);
    for i in 0..N {
        for j in 0..N {
            c[(j, i)] = -a[(i, j)] * t_s; // -A_z' (x block)
            c[(nz + i, nz + j)] = a[(i, j)] * t_s;
            c[(i, nz + j)] = q[(i, j)] * t_s;
        }
        for j in 0..M {
            c[(N + j, i)] = -b[(i, j)] * t_s; // -A_z' (u rows)
            c[(nz + i, nz + N + j)] = b[(i, j)] * t_s;
        }
    }
    for i in 0..M {
        for j in 0..M {
            c[(N + i, nz + N + j)] = r[(i, j)] * t_s;
        }
    }
    let e = c.exp();
    if !e.iter().all(|v| v.is_finite()) {
        return Err(DlqError::NonFinite);
    }
    let f = e.view((nz, nz), (nz, nz)).into_owned();
    let g = e.view((0, nz), (nz, nz)).into_owned();
    let w = f.transpose() * g;
    Ok(Discretized {
        phi: SMatrix::from_fn(|i, j| f[(i, j)]),
        gamma: SMatrix::from_fn(|i, j| f[(i, N + j)]),
        qk: symmetrize(&SMatrix::from_fn(|i, j| w[(i, j)])),
        mk: SMatrix::from_fn(|i, j| w[(i, N + j)]),
        rk: symmetrize(&SMatrix::from_fn(|i, j| w[(N + i, N + j)])),
    })
}

/// A reference trajectory: writes `x_r(t)` into its second argument.
pub type RefFn<'a, const N: usize> = dyn FnMut(f64, &mut SVector<f64, N>) + 'a;

/// One backward Riccati step: the gain `F_k`, `S_k` and `(R_k + Gamma'S Gamma)^-1`.
pub type RiccatiStep<const N: usize, const M: usize> =
    (SMatrix<f64, M, N>, SMatrix<f64, N, N>, SMatrix<f64, M, M>);

/// Gains `F_0..F_{N-1}` and Riccati solutions `S_0..S_N`.
pub type RegulatorSolution<const N: usize, const M: usize> =
    (Vec<SMatrix<f64, M, N>>, Vec<SMatrix<f64, N, N>>);

/// Everything integrated over one interval.
#[derive(Clone, Copy)]
struct Aug<const N: usize, const M: usize> {
    phi: SMatrix<f64, N, N>,
    gamma: SMatrix<f64, N, M>,
    qk: SMatrix<f64, N, N>,
    mk: SMatrix<f64, N, M>,
    rk: SMatrix<f64, M, M>,
    l: SVector<f64, N>,
    t: SVector<f64, M>,
    x: f64,
}

impl<const N: usize, const M: usize> Aug<N, M> {
    fn axpy(&self, h: f64, d: &Self) -> Self {
        Self {
            phi: self.phi + d.phi * h,
            gamma: self.gamma + d.gamma * h,
            qk: self.qk + d.qk * h,
            mk: self.mk + d.mk * h,
            rk: self.rk + d.rk * h,
            l: self.l + d.l * h,
            t: self.t + d.t * h,
            x: self.x + d.x * h,
        }
    }
}

/// Discretize `x' = A(t) x + B(t) u` over `[t0_s, t0_s + t_s]` by integrating the transition
/// matrices and the cost integrals with RK4 over `substeps` sub-steps; with `x_ref`, also the
/// tracker integrals (28) of the reference `x_r(t)` (written into its second argument).
pub fn discretize_tv<const N: usize, const M: usize>(
    ab: impl Fn(f64) -> (SMatrix<f64, N, N>, SMatrix<f64, N, M>),
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
    t0_s: f64,
    t_s: f64,
    substeps: u32,
    mut x_ref: Option<&mut RefFn<'_, N>>,
) -> Result<(Discretized<N, M>, TrackerIntegrals<N, M>), DlqError> {
    check_period(t_s)?;
    let substeps = substeps.max(1);
    let mut xr = SVector::<f64, N>::zeros();
    let mut deriv = |tau: f64, y: &Aug<N, M>| {
        let (a, b) = ab(t0_s + tau);
        if let Some(f) = x_ref.as_mut() {
            f(t0_s + tau, &mut xr);
        }
        let qphi = q * y.phi;
        let qgam = q * y.gamma;
        let qxr = q * xr;
        Aug {
            phi: a * y.phi,
            gamma: a * y.gamma + b,
            qk: y.phi.transpose() * qphi,
            mk: y.phi.transpose() * qgam,
            rk: y.gamma.transpose() * qgam + r,
            l: y.phi.transpose() * qxr,
            t: y.gamma.transpose() * qxr,
            x: xr.dot(&qxr),
        }
    };
    let mut y = Aug {
        phi: SMatrix::identity(),
        gamma: SMatrix::zeros(),
        qk: SMatrix::zeros(),
        mk: SMatrix::zeros(),
        rk: SMatrix::zeros(),
        l: SVector::zeros(),
        t: SVector::zeros(),
        x: 0.0,
    };
    let h = t_s / f64::from(substeps);
    for i in 0..substeps {
        let tau = f64::from(i) * h;
        let k1 = deriv(tau, &y);
        let k2 = deriv(tau + 0.5 * h, &y.axpy(0.5 * h, &k1));
        let k3 = deriv(tau + 0.5 * h, &y.axpy(0.5 * h, &k2));
        let k4 = deriv(tau + h, &y.axpy(h, &k3));
        y = y
            .axpy(h / 6.0, &k1)
            .axpy(h / 3.0, &k2)
            .axpy(h / 3.0, &k3)
            .axpy(h / 6.0, &k4);
    }
    if !y.phi.iter().chain(y.rk.iter()).all(|v| v.is_finite()) {
        return Err(DlqError::NonFinite);
    }
    Ok((
        Discretized {
            phi: y.phi,
            gamma: y.gamma,
            qk: symmetrize(&y.qk),
            mk: y.mk,
            rk: symmetrize(&y.rk),
        },
        TrackerIntegrals {
            l: y.l,
            t: y.t,
            x: y.x,
        },
    ))
}

/// One backward step of (24b)-(24e): from `S_{k+1}` to `(F_k, S_k, (R_k + Gamma'S Gamma)^-1)`,
/// with `F_k = K'_k + R_k^-1 M_k'`.
pub fn riccati_step<const N: usize, const M: usize>(
    k: usize,
    d: &Discretized<N, M>,
    s_next: &SMatrix<f64, N, N>,
) -> Result<RiccatiStep<N, M>, DlqError> {
    let rk_chol =
        d.rk.cholesky()
            .ok_or_else(|| DlqError::RkNotPositiveDefinite {
                k,
                min_eig: min_eigenvalue(&d.rk),
            })?;
    let rk_inv_mt = rk_chol.solve(&d.mk.transpose()); // R_k^-1 M_k'
    let phi_p = d.phi - d.gamma * rk_inv_mt; // (24d)
    let q_p = d.qk - d.mk * rk_inv_mt; // (24e)
    let gs = d.gamma.transpose() * s_next;
    let g = symmetrize(&(gs * d.gamma + d.rk));
    let g_inv = g.cholesky().ok_or(DlqError::Singular { k })?.inverse();
    let kp = g_inv * (gs * phi_p); // (24b)
    let closed = phi_p - d.gamma * kp;
    let s = closed.transpose() * s_next * closed + kp.transpose() * d.rk * kp + q_p; // (24c)
    Ok((kp + rk_inv_mt, symmetrize(&s), g_inv))
}

/// Finite-horizon digital optimal regulator (24): gains `F_0..F_{N-1}` (`u_k = -F_k x_k`) and
/// the Riccati solutions `S_0..S_N` (`S_N = H`).
pub fn regulator<const N: usize, const M: usize>(
    intervals: &[Discretized<N, M>],
    h: &SMatrix<f64, N, N>,
) -> Result<RegulatorSolution<N, M>, DlqError> {
    check_weight("H", h)?;
    let n = intervals.len();
    let mut gains = vec![SMatrix::zeros(); n];
    let mut s = vec![SMatrix::zeros(); n + 1];
    s[n] = *h;
    for k in (0..n).rev() {
        let (f, sk, _) = riccati_step(k, &intervals[k], &s[k + 1])?;
        gains[k] = f;
        s[k] = sk;
    }
    Ok((gains, s))
}

/// Steady-state gain of a constant system: the Riccati recursion (24) iterated from `S = 0`
/// until `S` settles to 1e-13 relative.
pub fn regulator_steady<const N: usize, const M: usize>(
    d: &Discretized<N, M>,
) -> Result<(SMatrix<f64, M, N>, SMatrix<f64, N, N>), DlqError> {
    const MAX: usize = 1_000_000;
    let mut s = SMatrix::<f64, N, N>::zeros();
    for it in 0..MAX {
        let (_, s_new, _) = riccati_step(0, d, &s)?;
        let change = (s_new - s).amax();
        s = s_new;
        if change <= 1e-13 * s.amax().max(f64::MIN_POSITIVE) && it > 2 {
            let (f, _, _) = riccati_step(0, d, &s)?;
            return Ok((f, s));
        }
        if !s.iter().all(|v| v.is_finite()) {
            break;
        }
    }
    Err(DlqError::NoSteadyState { iterations: MAX })
}

/// Relative residual of the discrete algebraic Riccati equation with cross term,
/// `S = Q_k + Phi'S Phi - (Phi'S Gamma + M_k)(R_k + Gamma'S Gamma)^-1 (Gamma'S Phi + M_k')`.
pub fn riccati_residual<const N: usize, const M: usize>(
    d: &Discretized<N, M>,
    s: &SMatrix<f64, N, N>,
) -> f64 {
    let g = d.rk + d.gamma.transpose() * s * d.gamma;
    let Some(g_inv) = g.try_inverse() else {
        return f64::INFINITY;
    };
    let cross = d.phi.transpose() * s * d.gamma + d.mk;
    let rhs = d.qk + d.phi.transpose() * s * d.phi - cross * g_inv * cross.transpose();
    (rhs - s).amax() / s.amax().max(f64::MIN_POSITIVE)
}

/// The digital optimal tracker (27): `u_k = -F_k x_k + g_k` with `F_k = K'_k + R_k^-1 M_k'` and
/// the feed-forward `g_k = K1_k v_{k+1} + K2_k T_k'`, `K1 = (R_k + Gamma'S Gamma)^-1 Gamma'`,
/// `K2 = (R_k + Gamma'S Gamma)^-1`, `v_k = (Phi_k - Gamma_k F_k)' v_{k+1} - F_k' T_k' + L_k'`,
/// `v_N = H x_r(t_f)`. This is (27f) with `Phi'_k - Gamma_k K'_k = Phi_k - Gamma_k F_k` and
/// `L'_k' - K'_k' T_k' = L_k' - F_k' T_k'` (`L' = L - T R^-1 M'`), the same recursion.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerSolution<const N: usize, const M: usize> {
    pub gains: Vec<SMatrix<f64, M, N>>,
    pub feedforward: Vec<SVector<f64, M>>,
    /// `S_0`, `v_0`: the cost-to-go from the start.
    pub s0: SMatrix<f64, N, N>,
    pub v0: SVector<f64, N>,
    /// The constant of the cost-to-go: the optimal cost from `x_0` is
    /// `x_0' S_0 x_0 - 2 v_0' x_0 + cost0`, with `cost0` from `c_N = x_r(t_f)' H x_r(t_f)`,
    /// `c_k = c_{k+1} + X_k - (Gamma_k' v_{k+1} + T_k')' K2_k (Gamma_k' v_{k+1} + T_k')`.
    pub cost0: f64,
}

pub fn tracker<const N: usize, const M: usize>(
    intervals: &[(Discretized<N, M>, TrackerIntegrals<N, M>)],
    h: &SMatrix<f64, N, N>,
    x_ref_final: &SVector<f64, N>,
) -> Result<TrackerSolution<N, M>, DlqError> {
    check_weight("H", h)?;
    let n = intervals.len();
    let mut gains = vec![SMatrix::zeros(); n];
    let mut feedforward = vec![SVector::zeros(); n];
    let mut s = *h;
    let mut v = h * x_ref_final;
    let mut c = x_ref_final.dot(&v);
    for k in (0..n).rev() {
        let (d, ti) = &intervals[k];
        let (f, s_k, g_inv) = riccati_step(k, d, &s)?;
        let rhs = d.gamma.transpose() * v + ti.t;
        feedforward[k] = g_inv * rhs;
        c += ti.x - rhs.dot(&feedforward[k]);
        v = (d.phi - d.gamma * f).transpose() * v - f.transpose() * ti.t + ti.l;
        gains[k] = f;
        s = s_k;
    }
    Ok(TrackerSolution {
        gains,
        feedforward,
        s0: s,
        v0: v,
        cost0: c,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DVector, Matrix1, Matrix2, Matrix4, Matrix4x2, Vector2, Vector4};

    fn double_integrator() -> (Matrix2<f64>, SMatrix<f64, 2, 1>) {
        (
            Matrix2::new(0.0, 1.0, 0.0, 0.0),
            SMatrix::<f64, 2, 1>::new(0.0, 1.0),
        )
    }

    /// The X-Y table's linear part (29a) with the preset's parameters.
    fn xy() -> (Matrix4<f64>, Matrix4x2<f64>) {
        plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE).linear_part()
    }

    #[test]
    fn double_integrator_discretization_matches_its_closed_form() {
        let (a, b) = double_integrator();
        let (q1, q2, r, t) = (3.0, 0.5, 0.2, 0.3);
        let d =
            discretize_lti(&a, &b, &Matrix2::new(q1, 0.0, 0.0, q2), &Matrix1::new(r), t).unwrap();
        let close = |x: f64, y: f64| (x - y).abs() < 1e-13 * (1.0 + y.abs());
        assert!(close(d.phi[(0, 1)], t) && close(d.phi[(0, 0)], 1.0) && close(d.phi[(1, 0)], 0.0));
        assert!(close(d.gamma[0], t * t / 2.0) && close(d.gamma[1], t));
        assert!(close(d.qk[(0, 0)], q1 * t));
        assert!(close(d.qk[(0, 1)], q1 * t * t / 2.0));
        assert!(close(d.qk[(1, 1)], q1 * t.powi(3) / 3.0 + q2 * t));
        assert!(close(d.mk[0], q1 * t.powi(3) / 6.0));
        assert!(close(d.mk[1], q1 * t.powi(4) / 8.0 + q2 * t * t / 2.0));
        assert!(
            close(
                d.rk[0],
                r * t + q1 * t.powi(5) / 20.0 + q2 * t.powi(3) / 3.0
            ),
            "{}",
            d.rk[0]
        );
    }

    #[test]
    fn van_loan_and_the_sub_stepped_integrals_agree_on_a_constant_system() {
        let (a, b) = xy();
        let q = Matrix4::from_diagonal(&Vector4::new(1.0, 2.0, 0.3, 0.1));
        let r = Matrix2::new(0.5, 0.1, 0.1, 0.2);
        let lti = discretize_lti(&a, &b, &q, &r, 0.1).unwrap();
        for (substeps, tol) in [(10, 1e-6), (100, 1e-10)] {
            let (tv, _) = discretize_tv(|_| (a, b), &q, &r, 3.0, 0.1, substeps, None).unwrap();
            let err = [
                (tv.phi - lti.phi).amax(),
                (tv.gamma - lti.gamma).amax(),
                (tv.qk - lti.qk).amax() / lti.qk.amax(),
                (tv.mk - lti.mk).amax() / lti.mk.amax(),
                (tv.rk - lti.rk).amax() / lti.rk.amax(),
            ];
            assert!(
                err.iter().all(|e| *e < tol),
                "{substeps} sub-steps: errors {err:?}"
            );
        }
    }

    #[test]
    fn digital_gain_tends_to_the_continuous_lqr_gain_as_t_goes_to_zero() {
        // Double integrator: the continuous LQR gain is known in closed form,
        // K = [sqrt(q1/r), sqrt(q2/r + 2 sqrt(q1/r))].
        let (a, b) = double_integrator();
        let (q1, q2, r) = (4.0f64, 1.0f64, 0.25f64);
        let k_c = [(q1 / r).sqrt(), (q2 / r + 2.0 * (q1 / r).sqrt()).sqrt()];
        let mut last = f64::INFINITY;
        for t in [0.1, 0.01, 0.001] {
            let d = discretize_lti(&a, &b, &Matrix2::new(q1, 0.0, 0.0, q2), &Matrix1::new(r), t)
                .unwrap();
            let (f, _) = regulator_steady(&d).unwrap();
            let err = ((f[0] - k_c[0]).abs() / k_c[0]).max((f[1] - k_c[1]).abs() / k_c[1]);
            assert!(err < last, "T = {t}: error {err} did not shrink");
            last = err;
        }
        assert!(
            last < 2e-3,
            "at T = 1 ms the digital gain is {last} from the continuous one"
        );
    }

    #[test]
    fn digital_gain_differs_from_the_discrete_lqr_on_sampled_weights_at_large_t() {
        let (a, b) = xy();
        let q = Matrix4::from_diagonal(&Vector4::new(1.0, 1.0, 0.0, 0.0));
        // A small control weight: the sampled-weight LQR (R_d = R T, no cross term) heads for
        // dead-beat gains, while the digital R_k keeps the inter-sample error in view.
        let r = Matrix2::identity() * 1e-4;
        for (t, differs) in [(0.5, true), (0.001, false)] {
            let digital = discretize_lti(&a, &b, &q, &r, t).unwrap();
            let naive = Discretized {
                qk: q * t,
                mk: SMatrix::zeros(),
                rk: r * t,
                ..digital
            };
            let (fd, _) = regulator_steady(&digital).unwrap();
            let (fn_, _) = regulator_steady(&naive).unwrap();
            let rel = (fd - fn_).amax() / fd.amax();
            assert_eq!(rel > 0.05, differs, "T = {t}: relative difference {rel}");
        }
    }

    #[test]
    fn finite_horizon_gains_converge_to_the_steady_state_going_backwards() {
        let (a, b) = xy();
        let q = Matrix4::from_diagonal(&Vector4::new(1.0, 1.0, 0.0, 0.0));
        let d = discretize_lti(&a, &b, &q, &Matrix2::zeros(), 0.1).unwrap();
        let h = Matrix4::from_diagonal(&Vector4::new(0.3, 0.3, 0.1, 0.1));
        let (gains, s) = regulator(&vec![d; 400], &h).unwrap();
        let (f_inf, s_inf) = regulator_steady(&d).unwrap();
        assert!((gains[0] - f_inf).amax() < 1e-9 * f_inf.amax());
        assert!((s[0] - s_inf).amax() < 1e-9 * s_inf.amax());
        // ...and differ near the end, where the terminal weight rules.
        assert!((gains[399] - f_inf).amax() > 1e-3 * f_inf.amax());
        assert!(
            riccati_residual(&d, &s_inf) < 1e-9,
            "residual {}",
            riccati_residual(&d, &s_inf)
        );
    }

    #[test]
    fn r_zero_works_and_a_singular_r_k_is_refused() {
        let (a, b) = xy();
        let q = Matrix4::from_diagonal(&Vector4::new(1.0, 1.0, 0.0, 0.0));
        let d = discretize_lti(&a, &b, &q, &Matrix2::zeros(), 0.1).unwrap();
        assert!(min_eigenvalue(&d.rk) > 0.0, "R_k = {}", d.rk);
        let (f, s) = regulator_steady(&d).unwrap();
        assert!(f.iter().all(|v| v.is_finite()) && riccati_residual(&d, &s) < 1e-9);
        // Nothing weighted and R = 0: R_k = 0.
        let d0 = discretize_lti(&a, &b, &Matrix4::zeros(), &Matrix2::zeros(), 0.1).unwrap();
        let err = regulator(&[d0], &Matrix4::identity()).unwrap_err();
        assert!(
            matches!(err, DlqError::RkNotPositiveDefinite { k: 0, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("R_k is not positive definite"));
        // Bad weights are refused.
        let bad = Matrix4::from_diagonal(&Vector4::new(1.0, -1.0, 0.0, 0.0));
        assert!(matches!(
            discretize_lti(&a, &b, &bad, &Matrix2::zeros(), 0.1),
            Err(DlqError::BadWeight { name: "Q", .. })
        ));
        assert!(matches!(
            discretize_lti(&a, &b, &q, &Matrix2::zeros(), 0.0),
            Err(DlqError::BadPeriod(_))
        ));
    }

    #[test]
    fn the_closed_loop_with_the_digital_gain_is_stable() {
        let (a, b) = xy();
        let q = Matrix4::from_diagonal(&Vector4::new(1.0, 1.0, 0.0, 0.0));
        for t in [0.06, 0.1, 0.2] {
            let d = discretize_lti(&a, &b, &q, &Matrix2::zeros(), t).unwrap();
            let (f, _) = regulator_steady(&d).unwrap();
            let cl = d.phi - d.gamma * f;
            let rho = DMatrix::from_fn(4, 4, |i, j| cl[(i, j)])
                .complex_eigenvalues()
                .iter()
                .map(|e| e.norm())
                .fold(0.0, f64::max);
            assert!(rho < 1.0, "T = {t}: spectral radius {rho}");
        }
    }

    /// The tracker against an independent method: the finite-horizon problem written as one
    /// least-squares problem in the stacked inputs and solved directly.
    #[test]
    fn tracker_matches_the_directly_solved_finite_horizon_problem() {
        let (a, b) = double_integrator();
        let q = Matrix2::new(2.0, 0.0, 0.0, 0.1);
        let r = Matrix1::new(0.01);
        let h = Matrix2::new(5.0, 0.0, 0.0, 1.0);
        let (t, n) = (0.25, 6usize);
        let xr = |tt: f64, out: &mut Vector2<f64>| {
            *out = Vector2::new((1.3 * tt).sin(), 1.3 * (1.3 * tt).cos())
        };
        let mut intervals = Vec::new();
        for k in 0..n {
            let mut f = xr;
            let (d, ti) =
                discretize_tv(|_| (a, b), &q, &r, k as f64 * t, t, 200, Some(&mut f)).unwrap();
            intervals.push((d, ti));
        }
        let mut xf = Vector2::zeros();
        xr(n as f64 * t, &mut xf);
        let sol = tracker(&intervals, &h, &xf).unwrap();

        // Direct: x_k = P_k x0 + sum_j G_kj u_j; minimize the quadratic in U.
        let x0 = Vector2::new(0.2, -0.1);
        let d = intervals[0].0;
        let mut p = vec![Matrix2::identity(); n + 1];
        for k in 1..=n {
            p[k] = d.phi * p[k - 1];
        }
        // G[k][j] = Phi^(k-1-j) Gamma for j < k.
        let g = |k: usize, j: usize| {
            if j < k {
                p[k - 1 - j] * d.gamma
            } else {
                SMatrix::<f64, 2, 1>::zeros()
            }
        };
        let mut hess = DMatrix::<f64>::zeros(n, n);
        let mut lin = DVector::<f64>::zeros(n);
        for k in 0..=n {
            let (qq, mm, rr, ll, tt) = if k < n {
                let (dk, ik) = &intervals[k];
                (dk.qk, dk.mk, dk.rk[0], ik.l, ik.t[0])
            } else {
                (h, SMatrix::<f64, 2, 1>::zeros(), 0.0, h * xf, 0.0)
            };
            let base = p[k] * x0;
            for i in 0..n {
                let gi = g(k, i);
                // x'Qx terms
                lin[i] += 2.0 * (gi.transpose() * qq * base)[0] - 2.0 * (ll.transpose() * gi)[0];
                for j in 0..n {
                    hess[(i, j)] += 2.0 * (gi.transpose() * qq * g(k, j))[0];
                }
                if k < n {
                    // 2 x_k' M u_k, u_k' R u_k, -2 T u_k
                    let ek = if i == k { 1.0 } else { 0.0 };
                    lin[i] += 2.0 * (base.transpose() * mm)[0] * ek - 2.0 * tt * ek;
                    for j in 0..n {
                        let ej = if j == k { 1.0 } else { 0.0 };
                        hess[(i, j)] += 2.0
                            * ((gi.transpose() * mm)[0] * ej + (g(k, j).transpose() * mm)[0] * ek);
                        hess[(i, j)] += 2.0 * rr * ek * ej;
                    }
                }
            }
        }
        let u_direct = hess.lu().solve(&(-lin)).unwrap();
        // Run the tracker's law from x0 along the equivalent discrete system.
        let mut x = x0;
        for k in 0..n {
            let u = -sol.gains[k] * x + sol.feedforward[k];
            assert!(
                (u[0] - u_direct[k]).abs() < 1e-8 * (1.0 + u_direct[k].abs()),
                "k = {k}: {} vs {}",
                u[0],
                u_direct[k]
            );
            x = d.phi * x + d.gamma * u;
        }
    }

    /// The discrete cost of the integrals (25), (28) equals the continuous cost (23) of the
    /// same piecewise-constant input, integrated finely: an independent check of the integrals.
    #[test]
    fn the_interval_integrals_reproduce_the_continuous_tracking_cost() {
        let (a, b) = xy();
        let q = Matrix4::from_diagonal(&Vector4::new(1.0, 2.0, 0.1, 0.0));
        let r = Matrix2::new(0.3, 0.0, 0.0, 0.1);
        let xr = |tt: f64, out: &mut Vector4<f64>| {
            *out = Vector4::new(0.3 * tt * tt, -0.2 * tt, 0.6 * tt, -0.2);
        };
        let (t0, t) = (0.4, 0.2);
        let mut f = xr;
        let (d, ti) = discretize_tv(|_| (a, b), &q, &r, t0, t, 50, Some(&mut f)).unwrap();
        let x0 = Vector4::new(0.1, 0.0, 0.5, -0.3);
        let u = Vector2::new(1.5, -0.7);
        let discrete = (x0.transpose() * d.qk * x0)[0]
            + 2.0 * (x0.transpose() * d.mk * u)[0]
            + (u.transpose() * d.rk * u)[0]
            - 2.0 * ti.l.dot(&x0)
            - 2.0 * ti.t.dot(&u)
            + ti.x;
        // Fine simulation of x' = Ax + Bu and the running cost, Simpson's rule on 20000 panels.
        let panels = 20_000;
        let hh = t / panels as f64;
        let mut x = x0;
        let cost_at = |x: &Vector4<f64>, tt: f64| {
            let mut rr = Vector4::zeros();
            xr(tt, &mut rr);
            let e = x - rr;
            (e.transpose() * q * e)[0] + (u.transpose() * r * u)[0]
        };
        let mut sum = cost_at(&x, t0);
        for i in 1..=panels {
            let f = |x: &Vector4<f64>| a * x + b * u;
            let k1 = f(&x);
            let k2 = f(&(x + k1 * (hh / 2.0)));
            let k3 = f(&(x + k2 * (hh / 2.0)));
            let k4 = f(&(x + k3 * hh));
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (hh / 6.0);
            let w = if i == panels {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            sum += w * cost_at(&x, t0 + i as f64 * hh);
        }
        let continuous = sum * hh / 3.0;
        assert!(
            (discrete - continuous).abs() < 1e-8 * continuous.abs(),
            "{discrete} vs {continuous}"
        );
    }

    /// The time-varying regulator on a linear time-varying system against an independent
    /// computation: the cost `x0' S_0 x0` it predicts equals the continuous cost (20) of its
    /// piecewise-constant law applied to the continuous system, integrated on a fine grid.
    #[test]
    fn the_time_varying_regulator_predicts_its_continuous_cost() {
        let ab = |t: f64| {
            (
                Matrix2::new(0.0, 1.0, -(2.0 + t.sin()), -0.5 + 0.3 * (2.0 * t).cos()),
                SMatrix::<f64, 2, 1>::new(0.0, 1.0 + 0.5 * t.cos()),
            )
        };
        let q = Matrix2::new(3.0, 0.5, 0.5, 1.0);
        let r = Matrix1::new(0.2);
        let h = Matrix2::new(2.0, 0.0, 0.0, 1.0);
        let (t, n) = (0.2, 15usize);
        let intervals: Vec<_> = (0..n)
            .map(|k| {
                discretize_tv(ab, &q, &r, k as f64 * t, t, 40, None)
                    .unwrap()
                    .0
            })
            .collect();
        let (gains, s) = regulator(&intervals, &h).unwrap();
        let x0 = Vector2::new(0.7, -0.4);
        let predicted = (x0.transpose() * s[0] * x0)[0];
        // Fine grid: RK4 with 2000 steps per interval, Simpson's rule on the running cost.
        let steps = 2000;
        let hh = t / steps as f64;
        let mut x = x0;
        let mut cost = 0.0;
        for (k, f) in gains.iter().enumerate() {
            let u = -f * x;
            let run = |x: &Vector2<f64>| (x.transpose() * q * x)[0] + (u.transpose() * r * u)[0];
            let mut sum = run(&x);
            for i in 0..steps {
                let tt = k as f64 * t + i as f64 * hh;
                let rhs = |tt: f64, x: &Vector2<f64>| {
                    let (a, b) = ab(tt);
                    a * x + b * u
                };
                let k1 = rhs(tt, &x);
                let k2 = rhs(tt + hh / 2.0, &(x + k1 * (hh / 2.0)));
                let k3 = rhs(tt + hh / 2.0, &(x + k2 * (hh / 2.0)));
                let k4 = rhs(tt + hh, &(x + k3 * hh));
                x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (hh / 6.0);
                let w = if i + 1 == steps {
                    1.0
                } else if i % 2 == 0 {
                    4.0
                } else {
                    2.0
                };
                sum += w * run(&x);
            }
            cost += sum * hh / 3.0;
        }
        cost += (x.transpose() * h * x)[0];
        assert!(
            (predicted - cost).abs() < 1e-6 * cost,
            "predicted {predicted}, simulated {cost}"
        );
    }
}
