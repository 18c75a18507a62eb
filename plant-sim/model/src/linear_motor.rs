//! The one-dimensional two-mass plant of the NASA report (Shieh & McInnis 1987, eqs (52)-(53),
//! Figs. 1-2): a linear motor drives mass `m1` (the manipulator), which pushes the end effector
//! plus object `m2` through a spring `k`; `m2` is to be positioned softly against a rigid barrier
//! at `x2 = d`.
//!
//! `m1 x1'' + c x1' + k (x1 - x2) = u`, `m2 x2'' + c x2' - k (x1 - x2) = -F_c` (52a)-(52b),
//! with the motor `v_a = k_b x1' + R i`, `u = k_t i` (53a)-(53b), so
//! `u = (k_t / R) (v_a - k_b x1')`. The input is the motor voltage `v_a` (V), bounded.
//!
//! State `[x1, x2, x1', x2']` (m, m/s). A linear optical encoder measures `x1`; the force sensor
//! measures the spring force `k (x1 - x2)` (N): with `outputs = "sensors"` these two are the
//! outputs, with `outputs = "full-state"` the state is.
//!
//! The barrier's reaction `F_c >= 0`, reported as the sample's contact force:
//! - default, a stiff spring-damper contact: `F_c = max(0, k_c (x2 - d) + c_c x2')` while
//!   `x2 > d`, zero otherwise (unilateral: the barrier pushes, never pulls);
//! - option, the impulsive impact of (52c): at `x2 = d` the velocity of `m2` jumps to
//!   `-e x2'` (restitution `e`; (52c) as printed, `2 m2 x2' = I`, is `e = 1`), and `m2` rests
//!   against the barrier (`F_c` = the push it takes) once it arrives slower than `V_REST`.
//!
//! The report gives no numbers. The preset's, chosen as a plausible bench set-up and documented
//! in [`MotorParams::BENCH`]: `m1 = 1 kg, m2 = 0.5 kg, k = 1000 N/m, c = 2 N s/m,
//! k_t = 10 N/A, k_b = 10 V s/m, R = 4 ohm`, `|v_a| <= 24 V` (6 A, 60 N at stall), the barrier at
//! `d = 0.1 m`, contact `k_c = 1e5 N/m` and `c_c = 300 N s/m` (about 0.67 of critical damping for
//! `m2`, contact period 14 ms: resolved by a 1 ms step).

use crate::backlash::Actuated;
use crate::model::{Dynamics, Impact, Model, OutputKind};
use nalgebra::{Vector1, Vector2, Vector4};

/// How the barrier acts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Contact {
    /// Stiff spring-damper: `F_c = max(0, k_c (x2 - d) + c_c x2')` for `x2 > d`.
    SpringDamper {
        stiffness_npm: f64,
        damping_nspm: f64,
    },
    /// Impulsive impact with coefficient of restitution `e` in `[0, 1]`.
    Impulsive { restitution: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorParams {
    pub m1_kg: f64,
    pub m2_kg: f64,
    pub k_npm: f64,
    pub c_nspm: f64,
    pub kt_npa: f64,
    pub kb_vspm: f64,
    pub r_ohm: f64,
    pub v_max: f64,
    pub barrier_m: f64,
    pub contact: Contact,
}

impl MotorParams {
    pub const BENCH: MotorParams = MotorParams {
        m1_kg: 1.0,
        m2_kg: 0.5,
        k_npm: 1000.0,
        c_nspm: 2.0,
        kt_npa: 10.0,
        kb_vspm: 10.0,
        r_ohm: 4.0,
        v_max: 24.0,
        barrier_m: 0.1,
        contact: Contact::SpringDamper {
            stiffness_npm: 1e5,
            damping_nspm: 300.0,
        },
    };
}

/// Below this approach speed an impulsive impact leaves `m2` resting on the barrier (m/s).
pub const V_REST: f64 = 1e-4;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearMotor {
    pub params: MotorParams,
}

impl LinearMotor {
    pub fn new(params: MotorParams) -> Self {
        Self { params }
    }

    /// Motor force on `m1` for voltage `v_a` at speed `x1'`.
    pub fn motor_force_n(&self, v_a: f64, x1_dot: f64) -> f64 {
        let p = &self.params;
        p.kt_npa / p.r_ohm * (v_a - p.kb_vspm * x1_dot)
    }

    /// Spring force `k (x1 - x2)`, what the force sensor measures (N).
    pub fn spring_force_n(&self, x: &Vector4<f64>) -> f64 {
        self.params.k_npm * (x[0] - x[1])
    }

    /// Force on `m2` from everything but the barrier (N).
    fn free_force_m2(&self, x: &Vector4<f64>) -> f64 {
        self.spring_force_n(x) - self.params.c_nspm * x[3]
    }

    /// Whether `m2` rests on the barrier (impulsive contact): there, not leaving, and pushed in.
    fn resting(&self, x: &Vector4<f64>) -> bool {
        matches!(self.params.contact, Contact::Impulsive { .. })
            && x[1] >= self.params.barrier_m - 1e-12
            && x[3].abs() <= V_REST
            && self.free_force_m2(x) >= 0.0
    }

    /// The barrier's reaction on `m2` (N, never negative).
    pub fn contact_force(&self, x: &Vector4<f64>) -> f64 {
        let p = &self.params;
        match p.contact {
            Contact::SpringDamper {
                stiffness_npm,
                damping_nspm,
            } => {
                if x[1] > p.barrier_m {
                    (stiffness_npm * (x[1] - p.barrier_m) + damping_nspm * x[3]).max(0.0)
                } else {
                    0.0
                }
            }
            Contact::Impulsive { .. } => {
                if self.resting(x) {
                    self.free_force_m2(x)
                } else {
                    0.0
                }
            }
        }
    }

    /// Accelerations with the motor force on `m1` given (N).
    pub fn derivative_with_force(&self, x: &Vector4<f64>, force_m1_n: f64) -> Vector4<f64> {
        let p = &self.params;
        let spring = self.spring_force_n(x);
        let a1 = (force_m1_n - p.c_nspm * x[2] - spring) / p.m1_kg;
        let resting = self.resting(x);
        let a2 = if resting {
            0.0
        } else {
            (self.free_force_m2(x) - self.contact_force(x)) / p.m2_kg
        };
        Vector4::new(x[2], if resting { 0.0 } else { x[3] }, a1, a2)
    }
}

impl Dynamics<4, 1> for LinearMotor {
    fn derivative(&self, _t_s: f64, x: &Vector4<f64>, u: &Vector1<f64>) -> Vector4<f64> {
        self.derivative_with_force(x, self.motor_force_n(u[0], x[2]))
    }

    fn impact(&self) -> Option<&dyn Impact<4>> {
        match self.params.contact {
            Contact::Impulsive { .. } => Some(self),
            Contact::SpringDamper { .. } => None,
        }
    }
}

impl Impact<4> for LinearMotor {
    /// `x2 - d`: the impact happens when it reaches zero moving in.
    fn gap(&self, x: &Vector4<f64>) -> f64 {
        x[1] - self.params.barrier_m
    }

    fn jump(&self, x: &Vector4<f64>) -> Vector4<f64> {
        let Contact::Impulsive { restitution } = self.params.contact else {
            return *x;
        };
        let mut y = *x;
        y[1] = self.params.barrier_m;
        // Arriving slower than V_REST (after restitution) it stays on the barrier.
        y[3] = if restitution * x[3] <= V_REST {
            0.0
        } else {
            -restitution * x[3]
        };
        y
    }
}

impl Actuated<4, 1> for LinearMotor {
    fn dofs(&self) -> usize {
        2
    }

    /// Only `m1` is driven.
    fn actuated_dofs(&self) -> usize {
        1
    }

    /// The motor force at the forcer's own speed `w` (its back-EMF).
    fn actuator_force(&self, _j: usize, u: &Vector1<f64>, w: f64) -> f64 {
        self.motor_force_n(u[0], w)
    }

    fn derivative_with_force(
        &self,
        _t_s: f64,
        x: &Vector4<f64>,
        _u: &Vector1<f64>,
        _j: usize,
        force: f64,
    ) -> Vector4<f64> {
        LinearMotor::derivative_with_force(self, x, force)
    }

    fn dof_outputs(&self, _j: usize) -> (Option<usize>, Option<usize>) {
        (Some(0), None)
    }
}

impl Actuated<4, 1> for LinearMotorFullState {
    fn dofs(&self) -> usize {
        2
    }

    fn actuated_dofs(&self) -> usize {
        1
    }

    fn actuator_force(&self, j: usize, u: &Vector1<f64>, w: f64) -> f64 {
        self.0.actuator_force(j, u, w)
    }

    fn derivative_with_force(
        &self,
        t_s: f64,
        x: &Vector4<f64>,
        u: &Vector1<f64>,
        j: usize,
        force: f64,
    ) -> Vector4<f64> {
        Actuated::derivative_with_force(&self.0, t_s, x, u, j, force)
    }

    fn dof_outputs(&self, _j: usize) -> (Option<usize>, Option<usize>) {
        (Some(0), Some(2))
    }
}

impl Model<4, 1, 2> for LinearMotor {
    /// The report's sensors: the linear optical encoder (`x1`) and the force sensor
    /// (`k (x1 - x2)`).
    fn output(&self, x: &Vector4<f64>) -> Vector2<f64> {
        Vector2::new(x[0], self.spring_force_n(x))
    }

    fn output_kinds(&self) -> [OutputKind; 2] {
        [OutputKind::Length, OutputKind::Force]
    }

    fn contact_force_n(&self, x: &Vector4<f64>) -> Option<f64> {
        Some(self.contact_force(x))
    }

    fn input_bounds(&self) -> Vector1<f64> {
        Vector1::new(self.params.v_max)
    }
}

/// The linear motor with its whole state measured (`outputs = "full-state"`): for laws that need
/// the state until an estimator is in the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearMotorFullState(pub LinearMotor);

impl Dynamics<4, 1> for LinearMotorFullState {
    fn derivative(&self, t_s: f64, x: &Vector4<f64>, u: &Vector1<f64>) -> Vector4<f64> {
        self.0.derivative(t_s, x, u)
    }

    fn impact(&self) -> Option<&dyn Impact<4>> {
        self.0.impact()
    }
}

impl Model<4, 1, 4> for LinearMotorFullState {
    fn output(&self, x: &Vector4<f64>) -> Vector4<f64> {
        *x
    }

    fn output_kinds(&self) -> [OutputKind; 4] {
        [
            OutputKind::Length,
            OutputKind::Length,
            OutputKind::Speed,
            OutputKind::Speed,
        ]
    }

    fn contact_force_n(&self, x: &Vector4<f64>) -> Option<f64> {
        Some(self.0.contact_force(x))
    }

    fn input_bounds(&self) -> Vector1<f64> {
        Vector1::new(self.0.params.v_max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::{Dopri5, Tolerances, rk4_substeps};

    fn motor(contact: Contact) -> LinearMotor {
        LinearMotor::new(MotorParams {
            contact,
            ..MotorParams::BENCH
        })
    }

    #[test]
    fn static_deflection_under_a_constant_force_is_f_over_k() {
        // m1 held by a force F at rest against m2 resting on the barrier: at equilibrium the
        // spring carries F, so x1 - x2 = F / k. Drive with a voltage giving F at stall.
        let m = motor(MotorParams::BENCH.contact);
        let v_a = 8.0; // F = k_t / R * v_a = 20 N at rest
        let f = m.motor_force_n(v_a, 0.0);
        assert!((f - 20.0).abs() < 1e-12);
        let x0 = Vector4::new(0.1, 0.1, 0.0, 0.0);
        let x = rk4_substeps(&m, 0.0, &x0, &Vector1::new(v_a), 5.0, 20_000);
        let deflection = x[0] - x[1];
        assert!(
            (deflection - f / 1000.0).abs() < 1e-6,
            "deflection {deflection}, F/k {}",
            f / 1000.0
        );
        // The barrier takes the whole force: reaction = F.
        assert!(
            (m.contact_force(&x) - f).abs() < 1e-3,
            "reaction {}",
            m.contact_force(&x)
        );
        assert!((m.spring_force_n(&x) - f).abs() < 1e-3);
    }

    #[test]
    fn contact_force_is_zero_out_of_contact_and_the_spring_damper_law_in_contact() {
        let m = motor(Contact::SpringDamper {
            stiffness_npm: 1e5,
            damping_nspm: 300.0,
        });
        assert_eq!(m.contact_force(&Vector4::new(0.0, 0.05, 0.0, 1.0)), 0.0);
        assert_eq!(m.contact_force(&Vector4::new(0.0, 0.1, 0.0, 1.0)), 0.0);
        let x = Vector4::new(0.1, 0.1002, 0.0, 0.05);
        let expected = 1e5 * 0.0002 + 300.0 * 0.05;
        assert!((m.contact_force(&x) - expected).abs() < 1e-9);
        // Leaving fast, the damper would pull: the barrier never pulls.
        assert_eq!(m.contact_force(&Vector4::new(0.1, 0.1001, 0.0, -1.0)), 0.0);
        // m2's acceleration includes it.
        let d = m.derivative(0.0, &x, &Vector1::new(0.0));
        let free = 1000.0 * (0.1 - 0.1002) - 2.0 * 0.05;
        assert!((d[3] - (free - expected) / 0.5).abs() < 1e-9);
    }

    #[test]
    fn impulsive_impact_with_restitution_one_reverses_the_momentum() {
        // m2 alone (no spring: m1 moves with it) flying at the barrier.
        let p = MotorParams {
            k_npm: 0.0,
            c_nspm: 0.0,
            contact: Contact::Impulsive { restitution: 1.0 },
            ..MotorParams::BENCH
        };
        let m = LinearMotor::new(p);
        let x0 = Vector4::new(0.0, 0.05, 0.0, 0.5);
        // Hits at t = 0.1 s; at 0.15 s it is back at 0.075 moving at -0.5.
        let x = rk4_substeps(&m, 0.0, &x0, &Vector1::new(0.0), 0.15, 150);
        assert!(
            (x[3] + 0.5).abs() < 1e-12,
            "momentum m2 v: {} -> {}",
            0.5 * 0.5,
            0.5 * x[3]
        );
        assert!((x[1] - 0.075).abs() < 1e-9, "x2 = {}", x[1]);
        // Same with the adaptive integrator.
        let mut d = Dopri5::new(Tolerances::default()).unwrap();
        let y = d
            .integrate(&m, 0.0, &x0, &Vector1::new(0.0), 0.15, |_, _| {})
            .unwrap();
        assert!(
            (y[3] + 0.5).abs() < 1e-12 && (y[1] - 0.075).abs() < 1e-9,
            "{y}"
        );
        // Restitution 0.5 halves the speed; a slow arrival rests on the barrier.
        let p2 = MotorParams {
            contact: Contact::Impulsive { restitution: 0.5 },
            ..p
        };
        let x = rk4_substeps(
            &LinearMotor::new(p2),
            0.0,
            &x0,
            &Vector1::new(0.0),
            0.15,
            150,
        );
        assert!((x[3] + 0.25).abs() < 1e-12);
    }

    #[test]
    fn pushed_against_an_impulsive_barrier_it_rests_there() {
        let m = motor(Contact::Impulsive { restitution: 0.0 });
        let x0 = Vector4::new(0.09, 0.09, 0.0, 0.0);
        let x = rk4_substeps(&m, 0.0, &x0, &Vector1::new(4.0), 3.0, 3000);
        assert_eq!(x[1], 0.1);
        assert_eq!(x[3], 0.0);
        let f = m.motor_force_n(4.0, 0.0);
        assert!(
            (m.contact_force(&x) - f).abs() < 0.05,
            "reaction {} vs push {f}",
            m.contact_force(&x)
        );
    }
}
