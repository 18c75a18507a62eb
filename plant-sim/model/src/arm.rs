//! Two-link rigid arm: the closed-form dynamics of Asada and Slotine (1986) used by the thesis for
//! the IBM 7535 B 04 robot (time-optimal chapter eqs [26]-[28] and Appendix A, LQG chapter
//! eqs (29)-(35)).
//!
//! State `x = [theta1, theta2, theta1', theta2']` (rad, rad/s), input `u = [tau1, tau2]` (N m).
//! `theta2` is measured relative to link 1.
//!
//! Two misprints of the thesis are corrected here, following the Lagrange derivation:
//! - `M12 = m2 (lc2^2 + l1 lc2 cos theta2) + I2` (the text prints `m2 l1 l2 cos theta2`);
//! - the centrifugal term of joint 2 is `+h theta1'^2` (the text prints `-h theta1'^2`).
//!
//! The energy-conservation test below fails with either misprint.
//!
//! Gravity acts in the plane of motion when `g_mps2 != 0` (vertical arm); the IBM 7535 moves in a
//! horizontal plane, so its presets have `g_mps2 = 0`. Friction per joint is viscous plus Coulomb
//! ([27g]-[27h]), the Coulomb part with the stick-slip treatment of [`crate::friction`].
//!
//! Presets:
//! - [`ArmParams::IBM7535`]: (A6)/[35], horizontal, no friction (section V.III), `b = (25, 9)` N m;
//! - [`ArmParams::IBM7535_FRICTION`]: the same with the (A6) friction;
//! - [`ArmParams::ARM_VERTICAL`]: a lighter two-link arm in a vertical plane. The IBM data cannot
//!   hold itself up against gravity (joint 1 needs `m2 g (l1 + lc2) = 116` N m stretched, against
//!   25 N m), so this preset has its own masses: link 1 of 3 kg and 0.4 m (uniform rod, centre at
//!   0.2 m), link 2 of 2 kg and 0.25 m (centre at 0.125 m). The largest gravity torques are
//!   `(m1 lc1 + m2 l1 + m2 lc2) g = 16.2` N m at joint 1 and `m2 lc2 g = 2.45` N m at joint 2;
//!   the bounds `b = (40, 10)` N m leave room to accelerate. Friction as (A6).

use crate::backlash::Actuated;
use crate::friction::coulomb_accelerations;
use crate::model::{Dynamics, Model, OutputKind};
use nalgebra::{Matrix2, Matrix4, SMatrix, SVector, Vector2, Vector4};

/// Physical parameters of a two-link arm (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmParams {
    /// Length of link 1 (m).
    pub l1_m: f64,
    /// Distance from joint 2 to the centre of mass of link 2 (m).
    pub lc2_m: f64,
    /// Mass of link 2, with whatever it carries (kg).
    pub m2_kg: f64,
    /// `I1 + m1 lc1^2`: inertia of link 1 about joint 1 (kg m^2), (A4).
    pub xi1_kgm2: f64,
    /// Inertia of link 2 about its centre of mass (kg m^2).
    pub i2_kgm2: f64,
    /// `m1 lc1`: first moment of link 1 about joint 1 (kg m), used by gravity only.
    pub m1_lc1_kgm: f64,
    /// Gravity in the plane of motion (m/s^2); 0 for a horizontal arm.
    pub g_mps2: f64,
    /// Viscous friction coefficients per joint (N m s/rad), `v_i` of [27g]-[27h].
    pub viscous_nms: [f64; 2],
    /// Coulomb friction levels per joint (N m), `c_i` of [27g]-[27h].
    pub coulomb_nm: [f64; 2],
    /// Torque bounds per joint (N m): `|tau_i| <= b_i`.
    pub tau_max_nm: [f64; 2],
}

impl ArmParams {
    /// The IBM 7535 B 04 robot of the thesis, (A6)/[35]: horizontal plane, no friction,
    /// `b1 = 25`, `b2 = 9` N m.
    pub const IBM7535: ArmParams = ArmParams {
        l1_m: 0.4,
        lc2_m: 0.161,
        m2_kg: 21.0,
        xi1_kgm2: 1.6,
        i2_kgm2: 0.273,
        m1_lc1_kgm: 0.0,
        g_mps2: 0.0,
        viscous_nms: [0.0, 0.0],
        coulomb_nm: [0.0, 0.0],
        tau_max_nm: [25.0, 9.0],
    };

    /// The IBM 7535 with the friction of (A6): `c = (0.05, 0.15)` N m, `v = (0.025, 0.005)`
    /// N m s/rad.
    pub const IBM7535_FRICTION: ArmParams = ArmParams {
        viscous_nms: [0.025, 0.005],
        coulomb_nm: [0.05, 0.15],
        ..ArmParams::IBM7535
    };

    /// A vertical-plane arm that can hold itself against gravity (see the module text).
    pub const ARM_VERTICAL: ArmParams = ArmParams {
        l1_m: 0.4,
        lc2_m: 0.125,
        m2_kg: 2.0,
        // I1 + m1 lc1^2 = m1 l1^2 / 12 + m1 (l1/2)^2 = m1 l1^2 / 3 for a uniform rod.
        xi1_kgm2: 3.0 * 0.4 * 0.4 / 3.0,
        // I2 = m2 l2^2 / 12 for a uniform rod of 0.25 m.
        i2_kgm2: 2.0 * 0.25 * 0.25 / 12.0,
        m1_lc1_kgm: 3.0 * 0.2,
        g_mps2: 9.81,
        viscous_nms: [0.025, 0.005],
        coulomb_nm: [0.05, 0.15],
        tau_max_nm: [40.0, 10.0],
    };
}

/// The two-link arm model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoLinkArm {
    pub params: ArmParams,
}

impl TwoLinkArm {
    pub fn new(params: ArmParams) -> Self {
        Self { params }
    }

    /// Inertia matrix `M(theta2)`, [32a]-[32d] with the corrected `M12`.
    pub fn inertia(&self, theta2: f64) -> Matrix2<f64> {
        self.inertia_of_cos(theta2.cos())
    }

    /// [`Self::inertia`] from `cos theta2`.
    fn inertia_of_cos(&self, c2: f64) -> Matrix2<f64> {
        let p = &self.params;
        let m22 = p.m2_kg * p.lc2_m * p.lc2_m + p.i2_kgm2;
        let m12 = p.m2_kg * (p.lc2_m * p.lc2_m + p.l1_m * p.lc2_m * c2) + p.i2_kgm2;
        let m11 = p.xi1_kgm2
            + p.m2_kg * (p.l1_m * p.l1_m + p.lc2_m * p.lc2_m + 2.0 * p.l1_m * p.lc2_m * c2)
            + p.i2_kgm2;
        Matrix2::new(m11, m12, m12, m22)
    }

    /// Gravity torques `G(theta)`, [34b]-[34c].
    pub fn gravity(&self, theta1: f64, theta2: f64) -> Vector2<f64> {
        let p = &self.params;
        let c12 = (theta1 + theta2).cos();
        let g2 = p.m2_kg * p.lc2_m * p.g_mps2 * c12;
        let g1 = (p.m1_lc1_kgm + p.m2_kg * p.l1_m) * p.g_mps2 * theta1.cos() + g2;
        Vector2::new(g1, g2)
    }

    /// `T(x)` of (29b)/[33] without the Coulomb part: centrifugal, Coriolis, gravity and viscous
    /// torques, with the corrected sign of the centrifugal term on joint 2.
    pub fn bias_torques(&self, x: &Vector4<f64>) -> Vector2<f64> {
        self.bias_torques_of_sin(x, x[1].sin())
    }

    /// [`Self::bias_torques`] from `sin theta2`; gravity only where it acts (`g_mps2 != 0`:
    /// the horizontal presets skip its trigonometry, a third of a step's cost).
    fn bias_torques_of_sin(&self, x: &Vector4<f64>, s2: f64) -> Vector2<f64> {
        let p = &self.params;
        let h = p.m2_kg * p.l1_m * p.lc2_m * s2;
        let (w1, w2) = (x[2], x[3]);
        let g = if p.g_mps2 == 0.0 {
            Vector2::zeros()
        } else {
            self.gravity(x[0], x[1])
        };
        Vector2::new(
            -h * w2 * w2 - 2.0 * h * w1 * w2 + g[0] + p.viscous_nms[0] * w1,
            h * w1 * w1 + g[1] + p.viscous_nms[1] * w2,
        )
    }

    /// Kinetic plus potential energy (J).
    pub fn energy_j(&self, x: &Vector4<f64>) -> f64 {
        let p = &self.params;
        let w = Vector2::new(x[2], x[3]);
        let kinetic = 0.5 * w.dot(&(self.inertia(x[1]) * w));
        let potential = (p.m1_lc1_kgm + p.m2_kg * p.l1_m) * p.g_mps2 * x[0].sin()
            + p.m2_kg * p.lc2_m * p.g_mps2 * (x[0] + x[1]).sin();
        kinetic + potential
    }
}

impl Dynamics<4, 2> for TwoLinkArm {
    fn derivative(&self, _t_s: f64, x: &Vector4<f64>, u: &Vector2<f64>) -> Vector4<f64> {
        let (s2, c2) = x[1].sin_cos();
        self.derivative_of(x, u, s2, c2)
    }

    /// Analytic Jacobians of (29): with `w = u - T(x)`, `d(M^-1 w) = -M^-1 dM M^-1 w + M^-1 dw`.
    /// Coulomb friction is constant away from zero velocity, so the formula holds there; inside
    /// a joint's stick band (where friction is not differentiable) there is none.
    fn jacobians(
        &self,
        _t_s: f64,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
    ) -> Option<(Matrix4<f64>, SMatrix<f64, 4, 2>)> {
        let (s2, c2) = x[1].sin_cos();
        self.jacobians_of(x, u, s2, c2)
    }

    /// Both from one `sin_cos` of `theta2` (what the RK4 sensitivities call at every stage).
    fn derivative_and_jacobians(
        &self,
        _t_s: f64,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
    ) -> (Vector4<f64>, Option<(Matrix4<f64>, SMatrix<f64, 4, 2>)>) {
        let (s2, c2) = x[1].sin_cos();
        (
            self.derivative_of(x, u, s2, c2),
            self.jacobians_of(x, u, s2, c2),
        )
    }
}

impl TwoLinkArm {
    /// `f(x, u)` with `(sin, cos) theta2` given.
    fn derivative_of(&self, x: &Vector4<f64>, u: &Vector2<f64>, s2: f64, c2: f64) -> Vector4<f64> {
        self.derivative_with_inertia_of(x, u, s2, c2, &Vector2::zeros())
    }

    /// `f(x, u)` with the joint inertias `extra` (kg m^2) added to the diagonal of `M`: the
    /// reflected rotor inertias `n^2 J_a` of geared motors, (5b) of Shieh & McInnis
    /// ([`crate::dcmotor`]).
    pub fn derivative_with_rotor(
        &self,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
        extra: &Vector2<f64>,
    ) -> Vector4<f64> {
        let (s2, c2) = x[1].sin_cos();
        self.derivative_with_inertia_of(x, u, s2, c2, extra)
    }

    fn derivative_with_inertia_of(
        &self,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
        s2: f64,
        c2: f64,
        extra: &Vector2<f64>,
    ) -> Vector4<f64> {
        let mut m = self.inertia_of_cos(c2);
        m[(0, 0)] += extra[0];
        m[(1, 1)] += extra[1];
        let rhs = u - self.bias_torques_of_sin(x, s2);
        let c = Vector2::from(self.params.coulomb_nm);
        let acc = if c == Vector2::zeros() {
            // M is symmetric positive definite for every theta2 (tested below): det > 0.
            let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
            Vector2::new(
                (m[(1, 1)] * rhs[0] - m[(0, 1)] * rhs[1]) / det,
                (m[(0, 0)] * rhs[1] - m[(1, 0)] * rhs[0]) / det,
            )
        } else {
            coulomb_accelerations(&m, &rhs, &Vector2::new(x[2], x[3]), &c).0
        };
        Vector4::new(x[2], x[3], acc[0], acc[1])
    }

    /// The Jacobians of [`Dynamics::jacobians`] with `(sin, cos) theta2` given.
    fn jacobians_of(
        &self,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
        s2: f64,
        c2: f64,
    ) -> Option<(Matrix4<f64>, SMatrix<f64, 4, 2>)> {
        let p = &self.params;
        if (0..2).any(|i| p.coulomb_nm[i] > 0.0 && x[2 + i].abs() < crate::friction::DV) {
            return None;
        }
        let (q1, q2, w1, w2) = (x[0], x[1], x[2], x[3]);
        let m = self.inertia_of_cos(c2);
        let m_inv = m.try_inverse()?;
        // Coulomb torques away from the band: constant c sign(w).
        let coulomb = Vector2::new(
            p.coulomb_nm[0] * w1.signum() * f64::from(u8::from(p.coulomb_nm[0] > 0.0)),
            p.coulomb_nm[1] * w2.signum() * f64::from(u8::from(p.coulomb_nm[1] > 0.0)),
        );
        let w = u - self.bias_torques_of_sin(x, s2) - coulomb;
        let a = m_inv * w;
        let h = p.m2_kg * p.l1_m * p.lc2_m * s2;
        let dh = p.m2_kg * p.l1_m * p.lc2_m * c2;
        let g = p.g_mps2;
        let (dg1_dq1, dg_dq_cross) = if g == 0.0 {
            (0.0, 0.0)
        } else {
            let s12 = (q1 + q2).sin();
            (
                -(p.m1_lc1_kgm + p.m2_kg * p.l1_m) * g * q1.sin() - p.m2_kg * p.lc2_m * g * s12,
                -p.m2_kg * p.lc2_m * g * s12,
            )
        };
        // dT/dx (2 x 4): columns q1, q2, w1, w2.
        let dt = SMatrix::<f64, 2, 4>::new(
            dg1_dq1,
            -dh * w2 * w2 - 2.0 * dh * w1 * w2 + dg_dq_cross,
            -2.0 * h * w2 + p.viscous_nms[0],
            -2.0 * h * w2 - 2.0 * h * w1,
            dg_dq_cross,
            dh * w1 * w1 + dg_dq_cross,
            2.0 * h * w1,
            p.viscous_nms[1],
        );
        // dM/dq2 (M depends on q2 only).
        let dm = Matrix2::new(
            -2.0 * p.m2_kg * p.l1_m * p.lc2_m * s2,
            -p.m2_kg * p.l1_m * p.lc2_m * s2,
            -p.m2_kg * p.l1_m * p.lc2_m * s2,
            0.0,
        );
        let mut dacc = -(m_inv * dt);
        let extra = -(m_inv * dm * a);
        dacc[(0, 1)] += extra[0];
        dacc[(1, 1)] += extra[1];
        let mut jx = Matrix4::zeros();
        jx[(0, 2)] = 1.0;
        jx[(1, 3)] = 1.0;
        for i in 0..2 {
            for j in 0..4 {
                jx[(2 + i, j)] = dacc[(i, j)];
            }
        }
        let mut ju = SMatrix::<f64, 4, 2>::zeros();
        for i in 0..2 {
            for j in 0..2 {
                ju[(2 + i, j)] = m_inv[(i, j)];
            }
        }
        Some((jx, ju))
    }
}

impl Model<4, 2, 4> for TwoLinkArm {
    /// Joint encoders and tacho generators: the full state is measured, (36a).
    fn output(&self, x: &Vector4<f64>) -> SVector<f64, 4> {
        *x
    }

    fn output_kinds(&self) -> [OutputKind; 4] {
        [
            OutputKind::Angle,
            OutputKind::Angle,
            OutputKind::AngularRate,
            OutputKind::AngularRate,
        ]
    }

    fn input_bounds(&self) -> Vector2<f64> {
        Vector2::from(self.params.tau_max_nm)
    }
}

impl Actuated<4, 2> for TwoLinkArm {
    fn dofs(&self) -> usize {
        2
    }

    fn actuated_dofs(&self) -> usize {
        2
    }

    fn actuator_force(&self, j: usize, u: &Vector2<f64>, _w: f64) -> f64 {
        u[j]
    }

    fn derivative_with_force(
        &self,
        t_s: f64,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
        j: usize,
        force: f64,
    ) -> Vector4<f64> {
        let mut tau = *u;
        tau[j] = force;
        self.derivative(t_s, x, &tau)
    }

    fn dof_outputs(&self, j: usize) -> (Option<usize>, Option<usize>) {
        (Some(j), Some(2 + j))
    }
}

/// The arm with its joint encoders only (`outputs = "angles"`, LQG chapter (37)): an estimator
/// in the loop reconstructs the velocities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmAngles(pub TwoLinkArm);

impl Dynamics<4, 2> for ArmAngles {
    fn derivative(&self, t_s: f64, x: &Vector4<f64>, u: &Vector2<f64>) -> Vector4<f64> {
        self.0.derivative(t_s, x, u)
    }

    fn jacobians(
        &self,
        t_s: f64,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
    ) -> Option<(Matrix4<f64>, SMatrix<f64, 4, 2>)> {
        self.0.jacobians(t_s, x, u)
    }

    fn derivative_and_jacobians(
        &self,
        t_s: f64,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
    ) -> (Vector4<f64>, Option<(Matrix4<f64>, SMatrix<f64, 4, 2>)>) {
        self.0.derivative_and_jacobians(t_s, x, u)
    }
}

impl Model<4, 2, 2> for ArmAngles {
    fn output(&self, x: &Vector4<f64>) -> Vector2<f64> {
        Vector2::new(x[0], x[1])
    }

    fn output_kinds(&self) -> [OutputKind; 2] {
        [OutputKind::Angle, OutputKind::Angle]
    }

    fn input_bounds(&self) -> Vector2<f64> {
        self.0.input_bounds()
    }
}

impl Actuated<4, 2> for ArmAngles {
    fn dofs(&self) -> usize {
        2
    }

    fn actuated_dofs(&self) -> usize {
        2
    }

    fn actuator_force(&self, j: usize, u: &Vector2<f64>, w: f64) -> f64 {
        self.0.actuator_force(j, u, w)
    }

    fn derivative_with_force(
        &self,
        t_s: f64,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
        j: usize,
        force: f64,
    ) -> Vector4<f64> {
        self.0.derivative_with_force(t_s, x, u, j, force)
    }

    fn dof_outputs(&self, j: usize) -> (Option<usize>, Option<usize>) {
        (Some(j), None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::{rk4_step, rk4_substeps};

    #[test]
    fn inertia_is_symmetric_positive_definite_for_all_theta2() {
        let arm = TwoLinkArm::new(ArmParams::IBM7535);
        for i in 0..=720 {
            let th2 = -std::f64::consts::PI * 2.0 + f64::from(i) * std::f64::consts::PI / 180.0;
            let m = arm.inertia(th2);
            assert_eq!(m[(0, 1)], m[(1, 0)]);
            let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
            assert!(m[(0, 0)] > 0.0 && det > 0.0, "theta2 = {th2}: M = {m}");
        }
    }

    #[test]
    fn matches_published_parameters() {
        // At theta2 = 0 with (A6): M22 = 21*0.161^2 + 0.273, M12 = M22 + 21*0.4*0.161.
        let arm = TwoLinkArm::new(ArmParams::IBM7535);
        let m = arm.inertia(0.0);
        let m22 = 21.0 * 0.161 * 0.161 + 0.273;
        assert!((m[(1, 1)] - m22).abs() < 1e-12);
        assert!((m[(0, 1)] - (m22 + 21.0 * 0.4 * 0.161)).abs() < 1e-12);
        assert!(
            (m[(0, 0)] - (1.6 + 21.0 * (0.16 + 0.161 * 0.161 + 2.0 * 0.4 * 0.161) + 0.273)).abs()
                < 1e-12
        );
    }

    fn energy_drift(params: ArmParams, steps: u32) -> f64 {
        let arm = TwoLinkArm::new(params);
        let x0 = Vector4::new(0.3, 0.8, 2.0, -3.0);
        let x = rk4_substeps(&arm, 0.0, &x0, &Vector2::zeros(), 2.0, steps);
        (arm.energy_j(&x) - arm.energy_j(&x0)).abs() / arm.energy_j(&x0).abs()
    }

    #[test]
    fn conserves_energy_without_input_or_friction() {
        // A wrong sign of the centrifugal term or a wrong M12 makes the energy drift at O(1).
        let drift = energy_drift(ArmParams::IBM7535, 4000);
        assert!(drift < 1e-9, "relative energy drift {drift}");
        // Gravity in the plane: kinetic + potential is conserved too.
        let vertical = ArmParams {
            m1_lc1_kgm: 2.0,
            g_mps2: 9.81,
            ..ArmParams::IBM7535
        };
        let drift = energy_drift(vertical, 4000);
        assert!(drift < 1e-9, "relative energy drift with gravity {drift}");
    }

    #[test]
    fn adaptive_integration_conserves_energy_over_ten_seconds() {
        use crate::integrate::{Dopri5, Tolerances};
        let arm = TwoLinkArm::new(ArmParams::IBM7535);
        let x0 = Vector4::new(0.3, 0.8, 2.0, -3.0);
        let e0 = arm.energy_j(&x0);
        let mut d = Dopri5::new(Tolerances {
            rtol: 1e-10,
            atol: 1e-12,
        })
        .unwrap();
        let mut worst = 0.0f64;
        d.integrate(&arm, 0.0, &x0, &Vector2::zeros(), 10.0, |_, x| {
            worst = worst.max((arm.energy_j(x) - e0).abs() / e0);
        })
        .unwrap();
        assert!(worst < 1e-8, "relative energy drift {worst} over 10 s");
    }

    #[test]
    fn rk4_energy_drift_shrinks_as_fourth_order_predicts() {
        // Largest energy error along 10 s, with steps of 20, 10 and 5 ms: each halving of the
        // step divides it by at least 2^4 (fourth order; the energy error of RK4 can fall
        // faster, as on an oscillator, where its leading term cancels).
        let drift = |h: f64| {
            let arm = TwoLinkArm::new(ArmParams::IBM7535);
            let mut x = Vector4::new(0.3, 0.8, 2.0, -3.0);
            let e0 = arm.energy_j(&x);
            let mut worst = 0.0f64;
            for k in 0..(10.0 / h).round() as u32 {
                x = rk4_step(&arm, f64::from(k) * h, &x, &Vector2::zeros(), h);
                worst = worst.max((arm.energy_j(&x) - e0).abs() / e0);
            }
            worst
        };
        let d: Vec<f64> = [0.02, 0.01, 0.005].iter().map(|&h| drift(h)).collect();
        for w in d.windows(2) {
            let order = (w[0] / w[1]).log2();
            assert!(
                (3.8..5.5).contains(&order),
                "observed order {order} from drifts {d:?}"
            );
        }
    }

    #[test]
    fn friction_never_adds_energy() {
        use crate::integrate::{Dopri5, Tolerances};
        for params in [ArmParams::IBM7535_FRICTION, ArmParams::ARM_VERTICAL] {
            let arm = TwoLinkArm::new(params);
            // Moving, then coming to rest under friction alone (and gravity for the vertical arm).
            let x0 = Vector4::new(0.3, 0.8, 0.5, -0.4);
            let mut d = Dopri5::new(Tolerances {
                rtol: 1e-10,
                atol: 1e-12,
            })
            .unwrap();
            let mut last = arm.energy_j(&x0);
            let scale = last.abs().max(1.0);
            let mut samples = 0;
            d.integrate(&arm, 0.0, &x0, &Vector2::zeros(), 20.0, |_, x| {
                let e = arm.energy_j(x);
                // Non-increasing up to the integration error of one step at these tolerances.
                assert!(e <= last + 1e-10 * scale, "energy rose from {last} to {e}");
                last = e;
                samples += 1;
            })
            .unwrap();
            assert!(samples > 10);
        }
        // And it does take energy out.
        let arm = TwoLinkArm::new(ArmParams::IBM7535_FRICTION);
        let x0 = Vector4::new(0.3, 0.8, 0.5, -0.4);
        let x = rk4_substeps(&arm, 0.0, &x0, &Vector2::zeros(), 5.0, 5000);
        assert!(arm.energy_j(&x) < 0.9 * arm.energy_j(&x0));
    }

    #[test]
    fn vertical_arm_can_hold_itself_against_gravity() {
        let arm = TwoLinkArm::new(ArmParams::ARM_VERTICAL);
        let b = arm.input_bounds();
        for i in 0..=72 {
            for j in 0..=72 {
                let (t1, t2) = (f64::from(i) * 0.0873, f64::from(j) * 0.0873);
                let g = arm.gravity(t1, t2);
                assert!(
                    g[0].abs() < 0.5 * b[0] && g[1].abs() < 0.5 * b[1],
                    "g = {g} at {t1}, {t2}"
                );
            }
        }
        // Holding torque = gravity keeps it still (friction sticks, nothing moves).
        let x0 = Vector4::new(0.4, -0.3, 0.0, 0.0);
        let u = arm.gravity(0.4, -0.3);
        let x = rk4_substeps(&arm, 0.0, &x0, &u, 2.0, 2000);
        assert!((x - x0).norm() < 1e-12, "{x}");
        // The IBM data could not: gravity at joint 1, stretched, is beyond 25 N m.
        let ibm = TwoLinkArm::new(ArmParams {
            m1_lc1_kgm: 0.0,
            g_mps2: 9.81,
            ..ArmParams::IBM7535
        });
        assert!(ibm.gravity(0.0, 0.0)[0] > 100.0);
    }

    #[test]
    fn the_printed_misprint_would_break_energy_conservation() {
        // Independent check that the test above can fail: flip the joint-2 centrifugal sign.
        struct Misprinted(TwoLinkArm);
        impl Dynamics<4, 2> for Misprinted {
            fn derivative(&self, _t: f64, x: &Vector4<f64>, u: &Vector2<f64>) -> Vector4<f64> {
                let p = &self.0.params;
                let h = p.m2_kg * p.l1_m * p.lc2_m * x[1].sin();
                // the printed -h*theta1'^2 adds 2*h*theta1'^2 of torque on joint 2
                let extra = Vector2::new(0.0, 2.0 * h * x[2] * x[2]);
                let m = self.0.inertia(x[1]);
                let acc = m.try_inverse().unwrap() * (u - self.0.bias_torques(x) + extra);
                Vector4::new(x[2], x[3], acc[0], acc[1])
            }
        }
        let arm = TwoLinkArm::new(ArmParams::IBM7535);
        let bad = Misprinted(arm);
        let x0 = Vector4::new(0.3, 0.8, 2.0, -3.0);
        let x = rk4_substeps(&bad, 0.0, &x0, &Vector2::zeros(), 2.0, 4000);
        let drift = (arm.energy_j(&x) - arm.energy_j(&x0)).abs() / arm.energy_j(&x0);
        assert!(drift > 1e-3, "misprinted model drifted only {drift}");
    }

    #[test]
    fn gravity_is_the_gradient_of_the_potential() {
        let p = ArmParams {
            m1_lc1_kgm: 2.0,
            g_mps2: 9.81,
            ..ArmParams::IBM7535
        };
        let arm = TwoLinkArm::new(p);
        let (t1, t2, e) = (0.4, -0.7, 1e-6);
        let v = |a: f64, b: f64| arm.energy_j(&Vector4::new(a, b, 0.0, 0.0));
        let g = arm.gravity(t1, t2);
        let d1 = (v(t1 + e, t2) - v(t1 - e, t2)) / (2.0 * e);
        let d2 = (v(t1, t2 + e) - v(t1, t2 - e)) / (2.0 * e);
        assert!((g[0] - d1).abs() < 1e-6 && (g[1] - d2).abs() < 1e-6);
    }
}
