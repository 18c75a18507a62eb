//! The digital LQ regulator for an input delay `tau`, `0 <= tau < T`: the input computed from the
//! sample `x_k` acts from `t_k + tau` and is held to `t_{k+1} + tau`; over `[t_k, t_k + tau)` the
//! previous input `u_{k-1}` still acts.
//!
//! With the state `z_k = [x_k; u_{k-1}]` the plant is
//! `x_{k+1} = Phi x_k + Gamma0 u_k + Gamma1 u_{k-1}`, `Phi = e^{A T}`,
//! `Gamma1 = e^{A (T - tau)} int_0^tau e^{A s} ds B` (the old input over `[0, tau)`),
//! `Gamma0 = int_0^{T - tau} e^{A s} ds B` (the new input over `[tau, T)`), and
//! `Gamma0 + Gamma1 = Gamma` of the undelayed discretization. The interval's cost (25) is split
//! at `tau`: on `[t_k, t_k + tau)` the input `u_{k-1}` (its input weight charged to `u_{k-1}`),
//! on `[t_k + tau, t_{k+1})` the input `u_k`, the state of each part following from `x_k` and
//! the inputs. Each part is one Van Loan discretization ([`discretize_lti`] over `tau` and over
//! `T - tau`); the second part starts from `x(t_k + tau) = e^{A tau} x_k + Gamma(tau) u_{k-1}`,
//! so the interval's cost is a quadratic form in `[x_k; u_{k-1}; u_k]`, exact up to rounding.
//!
//! The augmented system `z_{k+1} = Phi_z z_k + Gamma_z u_k`, `Phi_z = [[Phi, Gamma1], [0, 0]]`,
//! `Gamma_z = [Gamma0; I]`, with the weights `Q_z`, `M_z`, `R_z` of that form is an ordinary
//! [`Discretized`] of size `NZ = N + M`, solved by the undelayed [`regulator`] and
//! [`regulator_steady`]: `u_k = -F z_k = -K_x x_k - K_u u_{k-1}`.
//!
//! Sizes: stable Rust cannot write `N + M` as a const generic argument, so the augmented size is
//! a third const parameter `NZ` given explicitly, checked `NZ == N + M` at compile time (an
//! inline `const` assertion, evaluated when the function is instantiated), and all matrices stay
//! fixed-size.
//!
//! `tau = 0` is exact: the discretization is then the undelayed one, bit for bit, with the
//! `u_{k-1}` blocks and `Gamma1` exactly zero, and the regulators solve the undelayed problem and
//! embed it (`F = [F, 0]`, `S = diag(S, 0)`), so `K_u` is exactly zero and the gains are today's.

use super::{
    Discretized, DlqError, RegulatorSolution, TrackerIntegrals, check_period, discretize_lti,
    regulator, regulator_steady, symmetrize,
};
use nalgebra::{SMatrix, SVector};

/// The discrete equivalent of one interval with the input delay `tau_s`.
///
/// The interval's cost is
/// `x'W_xx x + 2 x'W_xv v + 2 x'W_xu u + v'W_vv v + 2 v'W_vu u + u'W_uu u` with `x = x_k`,
/// `v = u_{k-1}`, `u = u_k`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayedDiscretized<const N: usize, const M: usize> {
    pub t_s: f64,
    pub tau_s: f64,
    /// `e^{A T}`.
    pub phi: SMatrix<f64, N, N>,
    /// The undelayed `Gamma` over `[0, T)` (for reference: `gamma0 + gamma1`).
    pub gamma: SMatrix<f64, N, M>,
    /// The new input's: over `[tau, T)`.
    pub gamma0: SMatrix<f64, N, M>,
    /// The old input's: over `[0, tau)`, carried to `T`.
    pub gamma1: SMatrix<f64, N, M>,
    pub w_xx: SMatrix<f64, N, N>,
    pub w_xv: SMatrix<f64, N, M>,
    pub w_xu: SMatrix<f64, N, M>,
    pub w_vv: SMatrix<f64, M, M>,
    pub w_vu: SMatrix<f64, M, M>,
    pub w_uu: SMatrix<f64, M, M>,
}

/// The two blocks of an augmented gain `F = [K_x, K_u]`: `u_k = -K_x x_k - K_u u_{k-1}`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayedGain<const N: usize, const M: usize> {
    pub kx: SMatrix<f64, M, N>,
    pub ku: SMatrix<f64, M, M>,
}

const fn assert_augmented(n: usize, m: usize, nz: usize) {
    assert!(nz == n + m, "the augmented size NZ must be N + M");
}

fn check_delay(tau_s: f64, t_s: f64) -> Result<(), DlqError> {
    if tau_s.is_finite() && tau_s >= 0.0 && tau_s < t_s {
        Ok(())
    } else {
        Err(DlqError::BadDelay { tau_s, t_s })
    }
}

/// Discretize a constant system over `t_s` with the input delay `tau_s` (`0 <= tau_s < t_s`).
pub fn discretize_lti_delayed<const N: usize, const M: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, M>,
    q: &SMatrix<f64, N, N>,
    r: &SMatrix<f64, M, M>,
    t_s: f64,
    tau_s: f64,
) -> Result<DelayedDiscretized<N, M>, DlqError> {
    check_period(t_s)?;
    check_delay(tau_s, t_s)?;
    let full = discretize_lti(a, b, q, r, t_s)?;
    if tau_s == 0.0 {
        return Ok(DelayedDiscretized::from_undelayed(&full, t_s));
    }
    // [0, tau): the old input v from x_k; [tau, T): the new input u from x(tau).
    let p1 = discretize_lti(a, b, q, r, tau_s)?;
    let p2 = discretize_lti(a, b, q, r, t_s - tau_s)?;
    // x(tau) = Phi1 x + G1 v; the second part's cost is [x(tau); u]' W2 [x(tau); u].
    let (phi1, g1) = (p1.phi, p1.gamma);
    let q2_phi1 = p2.qk * phi1;
    Ok(DelayedDiscretized {
        t_s,
        tau_s,
        phi: full.phi,
        gamma: full.gamma,
        gamma0: p2.gamma,
        gamma1: p2.phi * g1,
        w_xx: symmetrize(&(p1.qk + phi1.transpose() * q2_phi1)),
        w_xv: p1.mk + q2_phi1.transpose() * g1,
        w_xu: phi1.transpose() * p2.mk,
        w_vv: symmetrize(&(p1.rk + g1.transpose() * p2.qk * g1)),
        w_vu: g1.transpose() * p2.mk,
        w_uu: p2.rk,
    })
}

/// The tracker integrals (28) of one interval with the input delay, split at `tau` as the cost:
/// the linear term of the interval's cost is `-2 (l_x' x_k + l_v' u_{k-1} + t_u' u_k)`, its
/// constant `x` (`int x_r'Q x_r`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayedTrackerIntegrals<const N: usize, const M: usize> {
    pub l_x: SVector<f64, N>,
    pub l_v: SVector<f64, M>,
    pub t_u: SVector<f64, M>,
    pub x: f64,
}

impl<const N: usize, const M: usize> DelayedTrackerIntegrals<N, M> {
    /// The integrals of `[x_k; u_{k-1}]` and `u_k` as the augmented system's (`NZ = N + M`).
    pub fn augmented<const NZ: usize>(&self) -> TrackerIntegrals<NZ, M> {
        const { assert_augmented(N, M, NZ) };
        TrackerIntegrals {
            l: SVector::from_fn(|i, _| if i < N { self.l_x[i] } else { self.l_v[i - N] }),
            t: self.t_u,
            x: self.x,
        }
    }
}

/// One interval from its two pieces: `p1` (with `i1`) over `[t_k, t_k + tau)` with the old
/// input, `p2` (with `i2`) over `[t_k + tau, t_{k+1})` with the new one, each discretized
/// on its own (e.g. [`super::discretize_tv`] over each piece, for a time-varying system or a
/// tracker); the second piece starts from `x(t_k + tau) = Phi1 x_k + Gamma(tau) u_{k-1}`.
/// `tau_s > 0` (at 0 use the undelayed interval: [`DelayedDiscretized::from_undelayed`]).
pub fn from_pieces<const N: usize, const M: usize>(
    (p1, i1): (&Discretized<N, M>, &TrackerIntegrals<N, M>),
    (p2, i2): (&Discretized<N, M>, &TrackerIntegrals<N, M>),
    t_s: f64,
    tau_s: f64,
) -> (DelayedDiscretized<N, M>, DelayedTrackerIntegrals<N, M>) {
    let (phi1, g1) = (p1.phi, p1.gamma);
    let q2_phi1 = p2.qk * phi1;
    let gamma0 = p2.gamma;
    let gamma1 = p2.phi * g1;
    let d = DelayedDiscretized {
        t_s,
        tau_s,
        phi: p2.phi * phi1,
        gamma: gamma0 + gamma1,
        gamma0,
        gamma1,
        w_xx: symmetrize(&(p1.qk + phi1.transpose() * q2_phi1)),
        w_xv: p1.mk + q2_phi1.transpose() * g1,
        w_xu: phi1.transpose() * p2.mk,
        w_vv: symmetrize(&(p1.rk + g1.transpose() * p2.qk * g1)),
        w_vu: g1.transpose() * p2.mk,
        w_uu: p2.rk,
    };
    let ti = DelayedTrackerIntegrals {
        l_x: i1.l + phi1.transpose() * i2.l,
        l_v: i1.t + g1.transpose() * i2.l,
        t_u: i2.t,
        x: i1.x + i2.x,
    };
    (d, ti)
}

impl<const N: usize, const M: usize> DelayedDiscretized<N, M> {
    /// The undelayed interval as a delayed one with `tau = 0`: the `u_{k-1}` blocks zero.
    pub fn from_undelayed(d: &Discretized<N, M>, t_s: f64) -> Self {
        Self {
            t_s,
            tau_s: 0.0,
            phi: d.phi,
            gamma: d.gamma,
            gamma0: d.gamma,
            gamma1: SMatrix::zeros(),
            w_xx: d.qk,
            w_xv: SMatrix::zeros(),
            w_xu: d.mk,
            w_vv: SMatrix::zeros(),
            w_vu: SMatrix::zeros(),
            w_uu: d.rk,
        }
    }

    /// At `tau = 0`, the undelayed discretization this is (bit for bit); `None` otherwise.
    pub fn as_undelayed(&self) -> Option<Discretized<N, M>> {
        (self.tau_s == 0.0).then_some(Discretized {
            phi: self.phi,
            gamma: self.gamma0,
            qk: self.w_xx,
            mk: self.w_xu,
            rk: self.w_uu,
        })
    }

    /// The interval's cost of `x_k`, `u_{k-1}`, `u_k`.
    pub fn interval_cost(
        &self,
        x: &SVector<f64, N>,
        u_prev: &SVector<f64, M>,
        u: &SVector<f64, M>,
    ) -> f64 {
        x.dot(&(self.w_xx * x))
            + 2.0 * x.dot(&(self.w_xv * u_prev))
            + 2.0 * x.dot(&(self.w_xu * u))
            + u_prev.dot(&(self.w_vv * u_prev))
            + 2.0 * u_prev.dot(&(self.w_vu * u))
            + u.dot(&(self.w_uu * u))
    }

    /// `x_{k+1} = Phi x_k + Gamma0 u_k + Gamma1 u_{k-1}`.
    pub fn step(
        &self,
        x: &SVector<f64, N>,
        u_prev: &SVector<f64, M>,
        u: &SVector<f64, M>,
    ) -> SVector<f64, N> {
        self.phi * x + self.gamma0 * u + self.gamma1 * u_prev
    }

    /// The augmented system of `z = [x; u_{k-1}]` (`NZ = N + M`): `Phi_z = [[Phi, Gamma1], [0, 0]]`,
    /// `Gamma_z = [Gamma0; I]`, `Q_z = [[W_xx, W_xv], [W_xv', W_vv]]`, `M_z = [W_xu; W_vu]`,
    /// `R_z = W_uu`.
    pub fn augmented<const NZ: usize>(&self) -> Discretized<NZ, M> {
        const { assert_augmented(N, M, NZ) };
        let mut phi = SMatrix::<f64, NZ, NZ>::zeros();
        phi.fixed_view_mut::<N, N>(0, 0).copy_from(&self.phi);
        phi.fixed_view_mut::<N, M>(0, N).copy_from(&self.gamma1);
        let mut gamma = SMatrix::<f64, NZ, M>::zeros();
        gamma.fixed_view_mut::<N, M>(0, 0).copy_from(&self.gamma0);
        gamma
            .fixed_view_mut::<M, M>(N, 0)
            .copy_from(&SMatrix::<f64, M, M>::identity());
        let mut qk = SMatrix::<f64, NZ, NZ>::zeros();
        qk.fixed_view_mut::<N, N>(0, 0).copy_from(&self.w_xx);
        qk.fixed_view_mut::<N, M>(0, N).copy_from(&self.w_xv);
        qk.fixed_view_mut::<M, N>(N, 0)
            .copy_from(&self.w_xv.transpose());
        qk.fixed_view_mut::<M, M>(N, N).copy_from(&self.w_vv);
        let mut mk = SMatrix::<f64, NZ, M>::zeros();
        mk.fixed_view_mut::<N, M>(0, 0).copy_from(&self.w_xu);
        mk.fixed_view_mut::<M, M>(N, 0).copy_from(&self.w_vu);
        Discretized {
            phi,
            gamma,
            qk,
            mk,
            rk: self.w_uu,
        }
    }
}

/// The blocks `K_x` (first `N` columns) and `K_u` (last `M`) of an augmented gain.
pub fn split_gain<const N: usize, const M: usize, const NZ: usize>(
    f: &SMatrix<f64, M, NZ>,
) -> DelayedGain<N, M> {
    const { assert_augmented(N, M, NZ) };
    DelayedGain {
        kx: f.fixed_view::<M, N>(0, 0).into_owned(),
        ku: f.fixed_view::<M, M>(0, N).into_owned(),
    }
}

fn embed_gain<const N: usize, const M: usize, const NZ: usize>(
    f: &SMatrix<f64, M, N>,
) -> SMatrix<f64, M, NZ> {
    let mut out = SMatrix::<f64, M, NZ>::zeros();
    out.fixed_view_mut::<M, N>(0, 0).copy_from(f);
    out
}

/// `diag(s, 0)`: a weight on `x` as one on `z = [x; u_{k-1}]`.
pub fn embed_weight<const N: usize, const NZ: usize>(
    s: &SMatrix<f64, N, N>,
) -> SMatrix<f64, NZ, NZ> {
    let mut out = SMatrix::<f64, NZ, NZ>::zeros();
    out.fixed_view_mut::<N, N>(0, 0).copy_from(s);
    out
}

/// Steady-state regulator of a constant delayed system: `F` (`M x NZ`, `u_k = -F z_k`) and `S`
/// (`NZ x NZ`, the cost-to-go `z'S z`). At `tau = 0` the undelayed solution embedded.
pub fn regulator_delayed_steady<const N: usize, const M: usize, const NZ: usize>(
    d: &DelayedDiscretized<N, M>,
) -> Result<(SMatrix<f64, M, NZ>, SMatrix<f64, NZ, NZ>), DlqError> {
    const { assert_augmented(N, M, NZ) };
    if let Some(d0) = d.as_undelayed() {
        let (f, s) = regulator_steady(&d0)?;
        return Ok((embed_gain(&f), embed_weight(&s)));
    }
    regulator_steady(&d.augmented::<NZ>())
}

/// Finite-horizon regulator over `intervals` with the terminal cost `x_N' H x_N`: gains
/// `F_0..F_{N-1}` (`M x NZ`) and `S_0..S_N` (`NZ x NZ`, `S_N = diag(H, 0)`). When every interval
/// has `tau = 0`, the undelayed solution embedded.
pub fn regulator_delayed<const N: usize, const M: usize, const NZ: usize>(
    intervals: &[DelayedDiscretized<N, M>],
    h: &SMatrix<f64, N, N>,
) -> Result<RegulatorSolution<NZ, M>, DlqError> {
    const { assert_augmented(N, M, NZ) };
    let undelayed: Option<Vec<_>> = intervals.iter().map(|d| d.as_undelayed()).collect();
    if let Some(d0) = undelayed {
        let (gains, s) = regulator(&d0, h)?;
        return Ok((
            gains.iter().map(embed_gain).collect(),
            s.iter().map(embed_weight).collect(),
        ));
    }
    let aug: Vec<Discretized<NZ, M>> = intervals.iter().map(|d| d.augmented::<NZ>()).collect();
    regulator(&aug, &embed_weight(h))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dlq::riccati_residual;
    use nalgebra::{DMatrix, Matrix1, Matrix2, Matrix4, Vector2, Vector4};

    /// A small deterministic generator (xorshift64*), uniform in [-1, 1).
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11;
            v as f64 / (1u64 << 52) as f64 - 1.0
        }

        fn vec<const K: usize>(&mut self) -> SVector<f64, K> {
            SVector::from_fn(|_, _| self.next())
        }
    }

    struct Sys<const N: usize, const M: usize> {
        name: &'static str,
        a: SMatrix<f64, N, N>,
        b: SMatrix<f64, N, M>,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
        t_s: f64,
    }

    fn double_integrator() -> Sys<2, 1> {
        Sys {
            name: "double integrator",
            a: Matrix2::new(0.0, 1.0, 0.0, 0.0),
            b: SMatrix::<f64, 2, 1>::new(0.0, 1.0),
            q: Matrix2::new(3.0, 0.0, 0.0, 0.5),
            r: Matrix1::new(0.2),
            t_s: 0.3,
        }
    }

    /// 1.5 Hz, 2 % damping.
    fn oscillator() -> Sys<2, 1> {
        let w = 2.0 * std::f64::consts::PI * 1.5;
        Sys {
            name: "lightly damped oscillator",
            a: Matrix2::new(0.0, 1.0, -w * w, -2.0 * 0.02 * w),
            b: SMatrix::<f64, 2, 1>::new(0.0, w * w),
            q: Matrix2::new(4.0, 0.3, 0.3, 0.1),
            r: Matrix1::new(0.01),
            t_s: 0.2,
        }
    }

    /// The X-Y table's linear part (29a) with the preset's parameters, `R = 0`.
    fn xy() -> Sys<4, 2> {
        let (a, b) = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE)
            .linear_part();
        Sys {
            name: "X-Y table",
            a,
            b,
            q: Matrix4::from_diagonal(&Vector4::new(1.0, 1.0, 0.01, 0.0)),
            r: Matrix2::zeros(),
            t_s: 0.1,
        }
    }

    impl<const N: usize, const M: usize> Sys<N, M> {
        fn delayed(&self, frac: f64) -> DelayedDiscretized<N, M> {
            discretize_lti_delayed(
                &self.a,
                &self.b,
                &self.q,
                &self.r,
                self.t_s,
                frac * self.t_s,
            )
            .unwrap()
        }

        /// `x' = Ax + Bu` with `u` constant over `len`, by RK4 on `panels` (even) steps, and
        /// the integral of `x'Qx + u'Ru` by composite Simpson on the same grid.
        fn piece(
            &self,
            x0: &SVector<f64, N>,
            u: &SVector<f64, M>,
            len: f64,
            panels: usize,
        ) -> (f64, SVector<f64, N>) {
            if len == 0.0 {
                return (0.0, *x0);
            }
            let h = len / panels as f64;
            let run = |x: &SVector<f64, N>| x.dot(&(self.q * x)) + u.dot(&(self.r * u));
            let f = |x: &SVector<f64, N>| self.a * x + self.b * u;
            let mut x = *x0;
            let mut sum = run(&x);
            for i in 1..=panels {
                let k1 = f(&x);
                let k2 = f(&(x + k1 * (h / 2.0)));
                let k3 = f(&(x + k2 * (h / 2.0)));
                let k4 = f(&(x + k3 * h));
                x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
                let w = if i == panels {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                sum += w * run(&x);
            }
            (sum * h / 3.0, x)
        }

        /// One interval of the continuous plant: `u_prev` over `[0, tau)`, `u` over
        /// `[tau, T)`, about `panels` steps in all; the cost and `x(T)`.
        fn interval(
            &self,
            tau_s: f64,
            x: &SVector<f64, N>,
            u_prev: &SVector<f64, M>,
            u: &SVector<f64, M>,
            panels: usize,
        ) -> (f64, SVector<f64, N>) {
            let even =
                |len: f64| 2 * ((panels as f64 * len / self.t_s / 2.0).ceil() as usize).max(1);
            let (c1, x1) = self.piece(x, u_prev, tau_s, even(tau_s));
            let (c2, x2) = self.piece(&x1, u, self.t_s - tau_s, even(self.t_s - tau_s));
            (c1 + c2, x2)
        }
    }

    fn z_of<const N: usize, const M: usize, const NZ: usize>(
        x: &SVector<f64, N>,
        v: &SVector<f64, M>,
    ) -> SVector<f64, NZ> {
        SVector::from_fn(|i, _| if i < N { x[i] } else { v[i - N] })
    }

    fn spectral_radius<const K: usize>(m: &SMatrix<f64, K, K>) -> f64 {
        DMatrix::from_fn(K, K, |i, j| m[(i, j)])
            .complex_eigenvalues()
            .iter()
            .map(|e| e.norm())
            .fold(0.0, f64::max)
    }

    #[test]
    fn gamma0_plus_gamma1_is_the_undelayed_gamma() {
        fn check<const N: usize, const M: usize>(sys: &Sys<N, M>) {
            let d0 = discretize_lti(&sys.a, &sys.b, &sys.q, &sys.r, sys.t_s).unwrap();
            for frac in [0.0, 1e-9, 0.3, 0.5, 0.9, 0.999] {
                let d = sys.delayed(frac);
                assert_eq!(d.phi, d0.phi);
                assert_eq!(d.gamma, d0.gamma);
                let err = (d.gamma0 + d.gamma1 - d0.gamma).amax() / d0.gamma.amax();
                assert!(err < 1e-13, "{}, tau = {frac} T: {err:e}", sys.name);
            }
        }
        check(&double_integrator());
        check(&oscillator());
        check(&xy());
        // The double integrator in closed form: Gamma0 = [(T-tau)^2/2; T-tau],
        // Gamma1 = e^{A (T-tau)} [tau^2/2; tau] = [tau^2/2 + (T-tau) tau; tau].
        let sys = double_integrator();
        let (t, tau) = (sys.t_s, 0.1);
        let d = discretize_lti_delayed(&sys.a, &sys.b, &sys.q, &sys.r, t, tau).unwrap();
        let close = |x: f64, y: f64| (x - y).abs() < 1e-14 * (1.0 + y.abs());
        let l = t - tau;
        assert!(close(d.gamma0[0], l * l / 2.0) && close(d.gamma0[1], l));
        assert!(close(d.gamma1[0], tau * tau / 2.0 + l * tau) && close(d.gamma1[1], tau));
    }

    #[test]
    fn the_split_interval_cost_equals_the_finely_integrated_continuous_cost() {
        fn check<const N: usize, const M: usize>(sys: &Sys<N, M>, rng: &mut Rng) -> f64 {
            let mut worst = 0.0f64;
            for frac in [0.0, 0.25, 0.6, 0.9] {
                let d = sys.delayed(frac);
                for _ in 0..3 {
                    let (x, v, u) = (rng.vec::<N>(), rng.vec::<M>(), rng.vec::<M>());
                    let discrete = d.interval_cost(&x, &v, &u);
                    let (continuous, x_end) = sys.interval(d.tau_s, &x, &v, &u, 4000);
                    let rel = (discrete - continuous).abs() / continuous.abs();
                    assert!(
                        rel < 1e-12,
                        "{}, tau = {frac} T: {discrete} vs {continuous} ({rel:e})",
                        sys.name
                    );
                    // ...and the sampled state is the discrete step's.
                    let step = d.step(&x, &v, &u);
                    assert!(
                        (step - x_end).amax() < 1e-11 * (1.0 + x_end.amax()),
                        "{}, tau = {frac} T: {step} vs {x_end}",
                        sys.name
                    );
                    worst = worst.max(rel);
                }
            }
            worst
        }
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let worst = [
            check(&double_integrator(), &mut rng),
            check(&oscillator(), &mut rng),
            check(&xy(), &mut rng),
        ];
        assert!(worst.iter().all(|w| w.is_finite()), "{worst:?}");
    }

    #[test]
    fn tau_zero_gives_the_undelayed_design_exactly() {
        fn check<const N: usize, const M: usize, const NZ: usize>(sys: &Sys<N, M>) {
            let d0 = discretize_lti(&sys.a, &sys.b, &sys.q, &sys.r, sys.t_s).unwrap();
            let d = sys.delayed(0.0);
            assert_eq!(d.as_undelayed(), Some(d0));
            assert_eq!(d.gamma1, SMatrix::<f64, N, M>::zeros());
            // Steady state: today's gain and S bit for bit, K_u exactly zero.
            let (f0, s0) = regulator_steady(&d0).unwrap();
            let (f, s) = regulator_delayed_steady::<N, M, NZ>(&d).unwrap();
            let g = split_gain::<N, M, NZ>(&f);
            assert_eq!(g.kx, f0);
            assert!(
                g.ku.iter().all(|v| *v == 0.0),
                "{}: K_u = {}",
                sys.name,
                g.ku
            );
            assert_eq!(s.fixed_view::<N, N>(0, 0).into_owned(), s0);
            assert!(
                s.iter()
                    .enumerate()
                    .all(|(at, v)| (at % NZ < N && at / NZ < N) || *v == 0.0),
                "{}: S = {s}",
                sys.name
            );
            // The augmented Riccati recursion itself (not the embedding) agrees to 1e-12.
            let (fa, sa) = regulator_steady(&d.augmented::<NZ>()).unwrap();
            let ga = split_gain::<N, M, NZ>(&fa);
            let rel_f = (ga.kx - f0).amax() / f0.amax();
            let rel_s = (sa.fixed_view::<N, N>(0, 0) - s0).amax() / s0.amax();
            assert!(
                rel_f < 1e-12 && rel_s < 1e-12,
                "{}: {rel_f:e}, {rel_s:e}",
                sys.name
            );
            // K_u is exactly zero there too: every product that reaches it has a zero factor.
            assert!(
                ga.ku.iter().all(|v| *v == 0.0),
                "{}: K_u = {}",
                sys.name,
                ga.ku
            );
            // Finite horizon: the same.
            let h = SMatrix::<f64, N, N>::identity() * 2.0;
            let (gains0, ss0) = regulator(&[d0; 20], &h).unwrap();
            let (gains, ss) = regulator_delayed::<N, M, NZ>(&[d; 20], &h).unwrap();
            for (k, (f, f0)) in gains.iter().zip(&gains0).enumerate() {
                let g = split_gain::<N, M, NZ>(f);
                assert_eq!(g.kx, *f0, "{}: k = {k}", sys.name);
                assert!(g.ku.iter().all(|v| *v == 0.0));
            }
            assert_eq!(ss[0].fixed_view::<N, N>(0, 0).into_owned(), ss0[0]);
            // A tiny delay is close to none: continuity at tau = 0+.
            let (ft, _) = regulator_delayed_steady::<N, M, NZ>(&sys.delayed(1e-9)).unwrap();
            let gt = split_gain::<N, M, NZ>(&ft);
            let rel = (gt.kx - f0).amax().max(gt.ku.amax()) / f0.amax();
            assert!(
                rel < 1e-6,
                "{}: tau = 1e-9 T moves the gain by {rel:e}",
                sys.name
            );
        }
        check::<2, 1, 3>(&double_integrator());
        check::<2, 1, 3>(&oscillator());
        check::<4, 2, 6>(&xy());
    }

    /// The closed loop of the continuous plant with the delayed zero-order hold under
    /// `u_k = -F z_k`, simulated with RK4 and its continuous cost integrated (Simpson) until the
    /// state has died out: equal to the predicted `z_0' S z_0`.
    #[test]
    fn the_steady_state_regulator_predicts_the_simulated_closed_loop_cost() {
        fn check<const N: usize, const M: usize, const NZ: usize>(sys: &Sys<N, M>, rng: &mut Rng) {
            for frac in [0.3, 0.9] {
                let d = sys.delayed(frac);
                let (f, s) = regulator_delayed_steady::<N, M, NZ>(&d).unwrap();
                let aug = d.augmented::<NZ>();
                let res = riccati_residual(&aug, &s);
                assert!(res < 1e-9, "{}, tau = {frac} T: residual {res:e}", sys.name);
                let rho = spectral_radius(&(aug.phi - aug.gamma * f));
                assert!(rho < 1.0, "{}, tau = {frac} T: |eig| = {rho}", sys.name);
                let g = split_gain::<N, M, NZ>(&f);
                let (x0, v0) = (rng.vec::<N>(), rng.vec::<M>());
                let z0 = z_of::<N, M, NZ>(&x0, &v0);
                let predicted = z0.dot(&(s * z0));
                let (mut x, mut v) = (x0, v0);
                let mut cost = 0.0;
                let mut k = 0;
                while x.amax().max(v.amax()) > 1e-10 {
                    let u = -(g.kx * x + g.ku * v);
                    let (c, x_next) = sys.interval(d.tau_s, &x, &v, &u, 400);
                    cost += c;
                    x = x_next;
                    v = u;
                    k += 1;
                    assert!(k < 100_000, "{}: no decay", sys.name);
                }
                let rel = (predicted - cost).abs() / cost;
                assert!(
                    rel < 1e-9,
                    "{}, tau = {frac} T: predicted {predicted}, simulated {cost} over {k} intervals ({rel:e})",
                    sys.name
                );
            }
        }
        let mut rng = Rng(0x1234_5678_9abc_def1);
        check::<2, 1, 3>(&double_integrator(), &mut rng);
        check::<2, 1, 3>(&oscillator(), &mut rng);
        check::<4, 2, 6>(&xy(), &mut rng);
    }

    /// The finite-horizon regulator: `z_0' S_0 z_0` against the simulated cost of its gains
    /// plus the terminal cost.
    #[test]
    fn the_finite_horizon_regulator_predicts_the_simulated_cost() {
        let sys = xy();
        let d = sys.delayed(0.5);
        let h = Matrix4::from_diagonal(&Vector4::new(3.0, 3.0, 1.0, 1.0));
        let n = 30;
        let (gains, s) = regulator_delayed::<4, 2, 6>(&vec![d; n], &h).unwrap();
        assert_eq!((gains.len(), s.len()), (n, n + 1));
        assert_eq!(s[n], embed_weight::<4, 6>(&h));
        let (x0, v0) = (Vector4::new(0.2, -0.1, 0.3, 0.05), Vector2::new(1.0, -0.5));
        let z0 = z_of::<4, 2, 6>(&x0, &v0);
        let predicted = z0.dot(&(s[0] * z0));
        let (mut x, mut v) = (x0, v0);
        let mut cost = 0.0;
        for f in &gains {
            let g = split_gain::<4, 2, 6>(f);
            let u = -(g.kx * x + g.ku * v);
            let (c, x_next) = sys.interval(d.tau_s, &x, &v, &u, 2000);
            cost += c;
            x = x_next;
            v = u;
        }
        cost += x.dot(&(h * x));
        let rel = (predicted - cost).abs() / cost;
        assert!(
            rel < 1e-9,
            "predicted {predicted}, simulated {cost} ({rel:e})"
        );
        // The early gains are the steady-state one.
        let (f_inf, _) = regulator_delayed_steady::<4, 2, 6>(&d).unwrap();
        assert!((gains[0] - f_inf).amax() < 1e-6 * f_inf.amax());
    }

    /// Near `tau = T` the design tends to the one-sample-delay design (`u_k` acting over the
    /// next interval only): `z_{k+1} = [Phi x + Gamma v; u]` with the undelayed weights on
    /// `[x; v]`, no weight on `u` within the interval, solved here by its own Riccati iteration
    /// (`R_z = 0`, so no `R_z^-1`).
    #[test]
    fn near_the_full_period_the_design_tends_to_the_one_sample_delay_design() {
        let sys = oscillator();
        let d0 = discretize_lti(&sys.a, &sys.b, &sys.q, &sys.r, sys.t_s).unwrap();
        let mut phi = DMatrix::<f64>::zeros(3, 3);
        let mut qz = DMatrix::<f64>::zeros(3, 3);
        for i in 0..2 {
            for j in 0..2 {
                phi[(i, j)] = d0.phi[(i, j)];
                qz[(i, j)] = d0.qk[(i, j)];
            }
            phi[(i, 2)] = d0.gamma[i];
            qz[(i, 2)] = d0.mk[i];
            qz[(2, i)] = d0.mk[i];
        }
        qz[(2, 2)] = d0.rk[0];
        let gam = DMatrix::from_column_slice(3, 1, &[0.0, 0.0, 1.0]);
        let mut s = DMatrix::<f64>::identity(3, 3);
        let mut f_lim = DMatrix::<f64>::zeros(1, 3);
        for _ in 0..100_000 {
            let g = (gam.transpose() * &s * &gam)[0];
            f_lim = (gam.transpose() * &s * &phi) / g;
            let cl = &phi - &gam * &f_lim;
            let s_new = &qz + cl.transpose() * &s * &cl;
            let change = (&s_new - &s).amax();
            s = s_new;
            if change < 1e-15 * s.amax() {
                break;
            }
        }
        let mut last = f64::INFINITY;
        for gap in [1e-2, 1e-4, 1e-6] {
            let d = sys.delayed(1.0 - gap);
            let (f, _) = regulator_delayed_steady::<2, 1, 3>(&d).unwrap();
            let err = (0..3).map(|j| (f[j] - f_lim[j]).abs()).fold(0.0, f64::max) / f_lim.amax();
            assert!(err < last, "tau = (1 - {gap}) T: {err:e} did not shrink");
            last = err;
        }
        assert!(
            last < 1e-4,
            "tau = (1 - 1e-6) T: {last:e} from the one-sample-delay gain"
        );
    }

    #[test]
    fn a_delay_outside_zero_to_t_is_refused() {
        let sys = oscillator();
        for tau in [-1e-6, sys.t_s, 2.0 * sys.t_s, f64::NAN, f64::INFINITY] {
            let e =
                discretize_lti_delayed(&sys.a, &sys.b, &sys.q, &sys.r, sys.t_s, tau).unwrap_err();
            assert!(matches!(e, DlqError::BadDelay { .. }), "{tau}: {e}");
            assert!(e.to_string().contains("input delay"), "{e}");
        }
        assert!(matches!(
            discretize_lti_delayed(&sys.a, &sys.b, &sys.q, &sys.r, 0.0, 0.0),
            Err(DlqError::BadPeriod(_))
        ));
    }
}
