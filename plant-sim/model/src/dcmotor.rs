//! Armature-controlled DC motors driving the joints or axes of a model (Shieh & McInnis 1987,
//! eqs. (3)-(5)): the input becomes the armature voltages.
//!
//! Per actuated joint `j`, a DC motor drives the joint through a gear of ratio `n_j` (motor
//! angle `theta_a = n q`, (4b)-(4d); for a linear axis `n` is in rad/m). The report assumes the
//! armature inductance negligible; the full model here keeps it, with the armature current as
//! a state:
//!
//! - electrical: `L di/dt = v - R i - K_b n q'` (with `L = 0` this is (3a),
//!   `v = K_b theta_a' + R K_t^-1 tau_a`, `tau_a = K_t i`);
//! - motor shaft (3b): `tau_a - tau' = J_a theta_a'' + B_a theta_a'`, the torque the links
//!   apply to the motor `tau' = n^-1 tau` (4a), so the joint gets
//!   `tau = n K_t i - n^2 B_a q' - n^2 J_a q''`.
//!
//! The joint's equation of motion is the base model's with that torque: for an arm
//! `(D(q) + n^2 J_a) q'' + (V + n^2 B_a) q' + h + g = n K_t i`. With `L = 0` the current is
//! algebraic, `i = (v - K_b n q') / R`, and multiplying by `R K_t^-1 n^-1` gives (5a)-(5e)
//! exactly: `D' = R K_t^-1 [n J_a + n^-1 D]`, `V' = n K_b + R K_t^-1 [n B_a + n^-1 V]`,
//! `h' = R K_t^-1 n^-1 h`, `g' = R K_t^-1 n^-1 g` (tested). The two forms are two types:
//!
//! - [`DcMotor`] (`inductance_h > 0`): `NX + NU` states, the currents after the base's own;
//! - [`DcMotorReduced`] (`inductance_h = 0`): the base's `NX` states, the current algebraic:
//!   the form (5) of the report, and the model a design on the reduced actuator uses.
//!
//! The base model says what its input is per ampere ([`MotorDriven::input_per_ampere`]): a
//! joint torque `n K_t` (N m/A) for the arms; for the X-Y table, whose model (29a) is per unit
//! of load mass with the motor currents as inputs, `1` (its input *is* the current). The rotor
//! and its viscous friction are carried in the base's input units: a current `J_a n q'' / K_t`
//! (and `B_a n q' / K_t`) is what the rotor takes of the motor's torque, i.e. base input
//! `input_per_ampere J_a n / K_t` per unit of joint acceleration; for an arm that is the
//! reflected inertia `n^2 J_a` (kg m^2), for the X-Y table `n J_a / K_t` A per m/s^2, the
//! axis' mass per unit of load mass becoming `1 + b n J_a / K_t` (the load mass that the table's
//! `b` implies is `m = n K_t / b`, so this is `1 + n^2 J_a / m`).
//!
//! RK4 on the electrical pole `-R/L` is stable for `h R / L <= 2.785` (the real-axis limit of
//! its stability polynomial, [`RK4_REAL_AXIS_LIMIT`]); the config refuses a plant step beyond it
//! ([`crate::config::PlantConfig::check_step`]).
//!
//! Zero voltage is not zero torque: a drive at zero volts shorts the armature, and the back
//! EMF brakes the joint (`-n^2 K_t K_b / R` of viscous torque in the reduced form). The plant's
//! safe action (zero inputs) is therefore a short-circuit brake with these actuators.

use crate::arm::{ArmAngles, TwoLinkArm};
use crate::model::{Dynamics, Model, OutputKind};
use crate::xy_table::XyTable;
use nalgebra::{SVector, Vector2, Vector4};

/// Where RK4's stability region meets the negative real axis: `|R(z)| = 1` with
/// `R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24` at `z = -2.785293563405282`.
pub const RK4_REAL_AXIS_LIMIT: f64 = 2.785_293_563_405_282;

/// One joint's motor and gear (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointMotor {
    /// Armature resistance `R` (ohm).
    pub resistance_ohm: f64,
    /// Armature inductance `L` (H); 0 for the reduced model.
    pub inductance_h: f64,
    /// Torque constant `K_t` (N m/A).
    pub torque_constant_nm_per_a: f64,
    /// Back-EMF constant `K_b` (V s/rad).
    pub back_emf_v_s_per_rad: f64,
    /// Gear ratio `n = theta_a / q` (rad/rad; rad/m for a linear axis).
    pub gear_ratio: f64,
    /// Rotor inertia `J_a` (kg m^2), on the motor side of the gear.
    pub rotor_inertia_kgm2: f64,
    /// Rotor viscous friction `B_a` (N m s/rad), on the motor side of the gear.
    pub rotor_viscous_nms: f64,
    /// The drive's voltage bound (V): `|v| <= voltage_max_v`.
    pub voltage_max_v: f64,
}

impl JointMotor {
    /// The illustrative motor of the arms' joint 1 (see README, "DC-motor actuators"): a
    /// 0.1 N m/A servo motor of 1 ohm and 2 mH through a 50:1 gear, 48 V drive. No reference
    /// gives the IBM 7535's motors.
    pub const ARM_JOINT1: JointMotor = JointMotor {
        resistance_ohm: 1.0,
        inductance_h: 2e-3,
        torque_constant_nm_per_a: 0.1,
        back_emf_v_s_per_rad: 0.1,
        gear_ratio: 50.0,
        rotor_inertia_kgm2: 5e-5,
        rotor_viscous_nms: 0.0,
        voltage_max_v: 48.0,
    };
    /// Joint 2: the same motor through a 30:1 gear.
    pub const ARM_JOINT2: JointMotor = JointMotor {
        gear_ratio: 30.0,
        ..JointMotor::ARM_JOINT1
    };
    /// The X-Y table's axes: a 0.05 N m/A motor of 1 ohm and 2 mH on a ball screw of 10 mm
    /// lead (`n = 2 pi / 0.01 = 628.3` rad/m), rotor `1e-5` kg m^2, 48 V drive.
    pub const XY_AXIS: JointMotor = JointMotor {
        resistance_ohm: 1.0,
        inductance_h: 2e-3,
        torque_constant_nm_per_a: 0.05,
        back_emf_v_s_per_rad: 0.05,
        gear_ratio: std::f64::consts::TAU / 0.01,
        rotor_inertia_kgm2: 1e-5,
        rotor_viscous_nms: 0.0,
        voltage_max_v: 48.0,
    };

    /// The electrical rate `R / L` (1/s); infinite for `L = 0`.
    pub fn electrical_rate_per_s(&self) -> f64 {
        self.resistance_ohm / self.inductance_h
    }

    /// The algebraic current of the reduced model, `(v - K_b n q') / R` (A).
    pub fn reduced_current_a(&self, v: f64, q_dot: f64) -> f64 {
        (v - self.back_emf_v_s_per_rad * self.gear_ratio * q_dot) / self.resistance_ohm
    }
}

/// A base model whose joints a DC motor can drive: positions then velocities, the actuated
/// joints first.
pub trait MotorDriven<const NX: usize, const NU: usize>: Dynamics<NX, NU> {
    /// The base's input `j` per ampere of motor current: the joint torque `n K_t` (N m/A) for
    /// an arm, `1` for the X-Y table (its input is the current).
    fn input_per_ampere(&self, j: usize, motor: &JointMotor) -> f64;

    /// The derivative with base inputs `u` and the rotor terms `rotor[j]` (base input per unit
    /// of joint `j`'s acceleration) added to the joints' inertia.
    fn derivative_with_rotor(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        rotor: &SVector<f64, NU>,
    ) -> SVector<f64, NX>;

    /// Joint `j`'s velocity `q'_j`.
    fn joint_rate(&self, x: &SVector<f64, NX>, j: usize) -> f64 {
        x[NX / 2 + j]
    }
}

impl MotorDriven<4, 2> for TwoLinkArm {
    fn input_per_ampere(&self, _j: usize, m: &JointMotor) -> f64 {
        m.gear_ratio * m.torque_constant_nm_per_a
    }

    fn derivative_with_rotor(
        &self,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
        rotor: &Vector2<f64>,
    ) -> Vector4<f64> {
        TwoLinkArm::derivative_with_rotor(self, x, u, rotor)
    }
}

impl MotorDriven<4, 2> for ArmAngles {
    fn input_per_ampere(&self, j: usize, m: &JointMotor) -> f64 {
        self.0.input_per_ampere(j, m)
    }

    fn derivative_with_rotor(
        &self,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
        rotor: &Vector2<f64>,
    ) -> Vector4<f64> {
        self.0.derivative_with_rotor(x, u, rotor)
    }
}

impl MotorDriven<4, 2> for XyTable {
    fn input_per_ampere(&self, _j: usize, _m: &JointMotor) -> f64 {
        1.0
    }

    fn derivative_with_rotor(
        &self,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
        rotor: &Vector2<f64>,
    ) -> Vector4<f64> {
        XyTable::derivative_with_rotor(self, x, u, rotor)
    }
}

/// The base inputs and rotor terms for motor currents `i` at state `x` (the shaft equation
/// (3b) through the gear (4)).
fn drive<M, const NX: usize, const NU: usize>(
    base: &M,
    motors: &[JointMotor; NU],
    x: &SVector<f64, NX>,
    i: &SVector<f64, NU>,
) -> (SVector<f64, NU>, SVector<f64, NU>)
where
    M: MotorDriven<NX, NU>,
{
    let mut u = SVector::<f64, NU>::zeros();
    let mut rotor = SVector::<f64, NU>::zeros();
    for (j, m) in motors.iter().enumerate() {
        let c = base.input_per_ampere(j, m);
        let per_kt = m.gear_ratio / m.torque_constant_nm_per_a;
        u[j] = c * (i[j] - m.rotor_viscous_nms * per_kt * base.joint_rate(x, j));
        rotor[j] = c * m.rotor_inertia_kgm2 * per_kt;
    }
    (u, rotor)
}

/// `M` (with `NX` states and `NU` inputs) driven by DC motors with inductance: `NXD = NX + NU`
/// states (the armature currents after the base's own, A), the armature voltages as inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcMotor<M, const NX: usize, const NU: usize, const NXD: usize> {
    pub base: M,
    pub motors: [JointMotor; NU],
}

impl<M, const NX: usize, const NU: usize, const NXD: usize> DcMotor<M, NX, NU, NXD> {
    pub fn new(base: M, motors: [JointMotor; NU]) -> Self {
        const { assert!(NXD == NX + NU, "the motors add one current state per input") };
        Self { base, motors }
    }

    fn split(xd: &SVector<f64, NXD>) -> (SVector<f64, NX>, SVector<f64, NU>) {
        (
            SVector::from_fn(|r, _| xd[r]),
            SVector::from_fn(|r, _| xd[NX + r]),
        )
    }

    /// The armature currents of a full state (A).
    pub fn currents(xd: &SVector<f64, NXD>) -> SVector<f64, NU> {
        Self::split(xd).1
    }
}

impl<M, const NX: usize, const NU: usize, const NXD: usize> Dynamics<NXD, NU>
    for DcMotor<M, NX, NU, NXD>
where
    M: MotorDriven<NX, NU>,
{
    fn derivative(
        &self,
        _t_s: f64,
        xd: &SVector<f64, NXD>,
        v: &SVector<f64, NU>,
    ) -> SVector<f64, NXD> {
        let (x, i) = Self::split(xd);
        let (u, rotor) = drive(&self.base, &self.motors, &x, &i);
        let dx = self.base.derivative_with_rotor(&x, &u, &rotor);
        SVector::from_fn(|r, _| {
            if r < NX {
                dx[r]
            } else {
                let j = r - NX;
                let m = &self.motors[j];
                (v[j]
                    - m.resistance_ohm * i[j]
                    - m.back_emf_v_s_per_rad * m.gear_ratio * self.base.joint_rate(&x, j))
                    / m.inductance_h
            }
        })
    }
}

impl<M, const NX: usize, const NU: usize, const NY: usize, const NXD: usize> Model<NXD, NU, NY>
    for DcMotor<M, NX, NU, NXD>
where
    M: MotorDriven<NX, NU> + Model<NX, NU, NY>,
{
    /// The base's sensors (encoders, tachos); the currents are not among them.
    fn output(&self, xd: &SVector<f64, NXD>) -> SVector<f64, NY> {
        self.base.output(&Self::split(xd).0)
    }

    fn output_kinds(&self) -> [OutputKind; NY] {
        self.base.output_kinds()
    }

    /// The base's state, the currents from zero (a drive not yet enabled).
    fn state_from_nominal(&self, x0: &[f64]) -> SVector<f64, NXD> {
        SVector::from_fn(|r, _| if r < NX { x0[r] } else { 0.0 })
    }

    fn contact_force_n(&self, xd: &SVector<f64, NXD>) -> Option<f64> {
        self.base.contact_force_n(&Self::split(xd).0)
    }

    /// The drives' voltage bounds (V).
    fn input_bounds(&self) -> SVector<f64, NU> {
        SVector::from_fn(|j, _| self.motors[j].voltage_max_v)
    }

    /// The joint's velocity (the motor turns at `n` times it, same sign for `n > 0`).
    fn actuator_velocity(&self, xd: &SVector<f64, NXD>, i: usize) -> f64 {
        self.base.actuator_velocity(&Self::split(xd).0, i)
    }

    /// The base braked, the armature currents zero (the drive disabled).
    fn braked(&self, xd: &SVector<f64, NXD>) -> SVector<f64, NXD> {
        let b = self.base.braked(&Self::split(xd).0);
        SVector::from_fn(|r, _| if r < NX { b[r] } else { 0.0 })
    }
}

/// [`DcMotor`] publishing its whole state (`outputs = "full-state"`): the base's positions and
/// velocities and the armature currents, as a drive's current sensors measure them (what a law
/// designed on the full motor model needs, `[design] actuator_model = "full"`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcMotorFullState<M, const NX: usize, const NU: usize, const NXD: usize>(
    pub DcMotor<M, NX, NU, NXD>,
);

impl<M, const NX: usize, const NU: usize, const NXD: usize> Dynamics<NXD, NU>
    for DcMotorFullState<M, NX, NU, NXD>
where
    M: MotorDriven<NX, NU>,
{
    fn derivative(
        &self,
        t_s: f64,
        xd: &SVector<f64, NXD>,
        v: &SVector<f64, NU>,
    ) -> SVector<f64, NXD> {
        self.0.derivative(t_s, xd, v)
    }
}

impl<M, const NX: usize, const NU: usize, const NXD: usize> Model<NXD, NU, NXD>
    for DcMotorFullState<M, NX, NU, NXD>
where
    M: MotorDriven<NX, NU> + Model<NX, NU, NX>,
{
    /// The whole state: the base's full state (its outputs) and the currents.
    fn output(&self, xd: &SVector<f64, NXD>) -> SVector<f64, NXD> {
        *xd
    }

    fn output_kinds(&self) -> [OutputKind; NXD] {
        let base = self.0.base.output_kinds();
        std::array::from_fn(|r| if r < NX { base[r] } else { OutputKind::Current })
    }

    fn state_from_nominal(&self, x0: &[f64]) -> SVector<f64, NXD> {
        self.0.state_from_nominal(x0)
    }

    fn contact_force_n(&self, xd: &SVector<f64, NXD>) -> Option<f64> {
        self.0.contact_force_n(xd)
    }

    fn input_bounds(&self) -> SVector<f64, NU> {
        self.0.input_bounds()
    }

    fn actuator_velocity(&self, xd: &SVector<f64, NXD>, i: usize) -> f64 {
        self.0.actuator_velocity(xd, i)
    }

    fn braked(&self, xd: &SVector<f64, NXD>) -> SVector<f64, NXD> {
        Model::<NXD, NU, NX>::braked(&self.0, xd)
    }
}

/// `M` driven by DC motors without inductance, the reduced form (5) of the report: the base's
/// states, the current algebraic `i = (v - K_b n q') / R`, the armature voltages as inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcMotorReduced<M, const NX: usize, const NU: usize> {
    pub base: M,
    pub motors: [JointMotor; NU],
}

impl<M, const NX: usize, const NU: usize> DcMotorReduced<M, NX, NU>
where
    M: MotorDriven<NX, NU>,
{
    pub fn new(base: M, motors: [JointMotor; NU]) -> Self {
        Self { base, motors }
    }

    /// The armature currents at state `x` under voltages `v` (A).
    pub fn currents(&self, x: &SVector<f64, NX>, v: &SVector<f64, NU>) -> SVector<f64, NU> {
        SVector::from_fn(|j, _| self.motors[j].reduced_current_a(v[j], self.base.joint_rate(x, j)))
    }
}

impl<M, const NX: usize, const NU: usize> Dynamics<NX, NU> for DcMotorReduced<M, NX, NU>
where
    M: MotorDriven<NX, NU>,
{
    fn derivative(
        &self,
        _t_s: f64,
        x: &SVector<f64, NX>,
        v: &SVector<f64, NU>,
    ) -> SVector<f64, NX> {
        let i = self.currents(x, v);
        let (u, rotor) = drive(&self.base, &self.motors, x, &i);
        self.base.derivative_with_rotor(x, &u, &rotor)
    }
}

impl<M, const NX: usize, const NU: usize, const NY: usize> Model<NX, NU, NY>
    for DcMotorReduced<M, NX, NU>
where
    M: MotorDriven<NX, NU> + Model<NX, NU, NY>,
{
    fn output(&self, x: &SVector<f64, NX>) -> SVector<f64, NY> {
        self.base.output(x)
    }

    fn output_kinds(&self) -> [OutputKind; NY] {
        self.base.output_kinds()
    }

    fn contact_force_n(&self, x: &SVector<f64, NX>) -> Option<f64> {
        self.base.contact_force_n(x)
    }

    /// The drives' voltage bounds (V).
    fn input_bounds(&self) -> SVector<f64, NU> {
        SVector::from_fn(|j, _| self.motors[j].voltage_max_v)
    }

    fn actuator_velocity(&self, x: &SVector<f64, NX>, i: usize) -> f64 {
        self.base.actuator_velocity(x, i)
    }

    fn braked(&self, x: &SVector<f64, NX>) -> SVector<f64, NX> {
        self.base.braked(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::ArmParams;
    use crate::integrate::{rk4_step, rk4_substeps};
    use crate::xy_table::XyParams;
    use nalgebra::{Matrix2, SVector};

    type Arm6 = DcMotor<TwoLinkArm, 4, 2, 6>;

    fn arm_motors(l_h: f64) -> [JointMotor; 2] {
        [
            JointMotor {
                inductance_h: l_h,
                ..JointMotor::ARM_JOINT1
            },
            JointMotor {
                inductance_h: l_h,
                ..JointMotor::ARM_JOINT2
            },
        ]
    }

    fn arm_full(l_h: f64) -> Arm6 {
        DcMotor::new(TwoLinkArm::new(ArmParams::IBM7535), arm_motors(l_h))
    }

    fn arm_reduced() -> DcMotorReduced<TwoLinkArm, 4, 2> {
        DcMotorReduced::new(TwoLinkArm::new(ArmParams::IBM7535), arm_motors(0.0))
    }

    #[test]
    fn rk4_real_axis_limit_is_where_the_stability_polynomial_reaches_one() {
        let r = |z: f64| 1.0 + z + z * z / 2.0 + z.powi(3) / 6.0 + z.powi(4) / 24.0;
        assert!((r(-RK4_REAL_AXIS_LIMIT).abs() - 1.0).abs() < 1e-12);
        assert!(r(-RK4_REAL_AXIS_LIMIT + 1e-3).abs() < 1.0);
        assert!(r(-RK4_REAL_AXIS_LIMIT - 1e-3).abs() > 1.0);
    }

    /// (a) The locked rotor (`q' = 0`): the rotors locked by an inertia of 1e9 kg m^2 each
    /// (the joints move by less than 1e-12 rad/s in the 10 ms), so the back EMF is nil and the
    /// current step is `i(t) = v/R (1 - e^(-t R/L))`.
    #[test]
    fn a_locked_rotor_current_step_is_the_first_order_response() {
        let mut m = arm_full(2e-3);
        for mo in &mut m.motors {
            mo.rotor_inertia_kgm2 = 1e9;
        }
        let v = Vector2::new(12.0, -6.0);
        let h = 1e-5;
        let mut xd = SVector::<f64, 6>::zeros();
        let mut worst = 0.0f64;
        for k in 0..1000 {
            xd = rk4_step(&m, 0.0, &xd, &v, h);
            let t = f64::from(k + 1) * h;
            for j in 0..2 {
                let mo = &m.motors[j];
                let exact =
                    v[j] / mo.resistance_ohm * (1.0 - (-t * mo.electrical_rate_per_s()).exp());
                worst = worst.max((xd[4 + j] - exact).abs());
            }
        }
        // RK4's local error at h R/L = 0.005: (hR/L)^5/120 of the current, about 1e-12 A.
        assert!(worst < 1e-9, "locked-rotor current off by {worst} A");
        assert!(
            xd[2].abs() < 1e-12 && xd[3].abs() < 1e-12,
            "the rotor moved: {xd}"
        );
        // After 5 time constants (10 ms) the current is v/R within e^-5.
        assert!((xd[4] - 12.0).abs() < 12.0 * (-5.0f64).exp() * 1.01);
    }

    /// (b) A free joint without load: the X-Y axis without friction (viscous or Coulomb) and a
    /// constant voltage reaches the speed where the back EMF takes the whole voltage,
    /// `x' = v / (K_b n)`, the current then zero.
    #[test]
    fn a_free_axis_reaches_the_no_load_speed() {
        let free = XyTable::new(XyParams {
            viscous_per_s: [0.0, 0.0],
            coulomb_mps2: [0.0, 0.0],
            ..XyParams::TABLE
        });
        let m: DcMotor<XyTable, 4, 2, 6> =
            DcMotor::new(free, [JointMotor::XY_AXIS, JointMotor::XY_AXIS]);
        let v = Vector2::new(10.0, -20.0);
        let x = rk4_substeps(&m, 0.0, &SVector::zeros(), &v, 2.0, 20_000);
        let n_kb = JointMotor::XY_AXIS.gear_ratio * JointMotor::XY_AXIS.back_emf_v_s_per_rad;
        for j in 0..2 {
            let expect = v[j] / n_kb;
            assert!(
                (x[2 + j] - expect).abs() < 1e-9 * expect.abs(),
                "axis {j}: {} m/s, no-load speed {expect} m/s",
                x[2 + j]
            );
            assert!(x[4 + j].abs() < 1e-8, "current {} A at no load", x[4 + j]);
        }
        // The reduced model gets there too.
        let r = DcMotorReduced::new(free, [JointMotor::XY_AXIS; 2]);
        let xr = rk4_substeps(&r, 0.0, &SVector::zeros(), &v, 2.0, 20_000);
        assert!((xr[2] - v[0] / n_kb).abs() < 1e-9);
        // And the arm's joint 1 with joint 2 still: a stretched IBM 7535, no friction.
        let arm = arm_full(2e-3);
        let mut xa = SVector::<f64, 6>::zeros();
        for _ in 0..20_000 {
            xa = rk4_step(&arm, 0.0, &xa, &Vector2::new(24.0, 0.0), 1e-3);
        }
        let m1 = &arm.motors[0];
        let expect = 24.0 / (m1.back_emf_v_s_per_rad * m1.gear_ratio);
        assert!(
            (xa[2] - expect).abs() < 1e-6 * expect,
            "joint 1 at {} rad/s, no-load {expect}",
            xa[2]
        );
    }

    /// The reduced model is (5a)-(5e) of the report: `D' q'' + V' q' + h' + g' = v` with the
    /// primed matrices assembled from the arm's `D`, `V`, `h`, `g` and the motors (vertical
    /// arm: gravity and viscous friction in; Coulomb friction, not in (2), taken out).
    #[test]
    fn the_reduced_model_is_eq_5_of_the_report() {
        let p = ArmParams {
            coulomb_nm: [0.0, 0.0],
            ..ArmParams::ARM_VERTICAL
        };
        let arm = TwoLinkArm::new(p);
        let motors = [
            JointMotor {
                rotor_viscous_nms: 2e-4,
                ..JointMotor::ARM_JOINT1
            },
            JointMotor {
                rotor_viscous_nms: 1e-4,
                ..JointMotor::ARM_JOINT2
            },
        ];
        let m = DcMotorReduced::new(arm, motors);
        let x = Vector4::new(0.3, -0.7, 0.8, -1.2);
        let v = Vector2::new(7.0, -3.0);
        let acc = m.derivative(0.0, &x, &v);
        let qdd = Vector2::new(acc[2], acc[3]);
        let d = |j: usize, f: &dyn Fn(&JointMotor) -> f64| f(&motors[j]);
        let diag = |f: &dyn Fn(&JointMotor) -> f64| Matrix2::new(d(0, f), 0.0, 0.0, d(1, f));
        let n = diag(&|m| m.gear_ratio);
        let n_inv = n.try_inverse().unwrap();
        let r_kt = diag(&|m| m.resistance_ohm / m.torque_constant_nm_per_a);
        let ja = diag(&|m| m.rotor_inertia_kgm2);
        let ba = diag(&|m| m.rotor_viscous_nms);
        let kb = diag(&|m| m.back_emf_v_s_per_rad);
        let vv = Matrix2::new(p.viscous_nms[0], 0.0, 0.0, p.viscous_nms[1]);
        let dq = Vector2::new(x[2], x[3]);
        let g = arm.gravity(x[0], x[1]);
        let h = arm.bias_torques(&x) - g - vv * dq;
        let d_prime = r_kt * (n * ja + n_inv * arm.inertia(x[1]));
        let v_prime = n * kb + r_kt * (n * ba + n_inv * vv);
        let lhs = d_prime * qdd + v_prime * dq + r_kt * n_inv * h + r_kt * n_inv * g;
        assert!((lhs - v).norm() < 1e-12 * v.norm(), "(5a): {lhs} vs {v}");
    }

    /// With `L -> 0` the full model tends to the reduced one: the current lags its algebraic
    /// value by about `L/R` times its rate, so the error of the reduced model over a motion is
    /// proportional to the electrical time constant.
    #[test]
    fn the_reduced_models_error_shrinks_like_l_over_r() {
        let reduced = arm_reduced();
        // 0.5 s of a voltage that changes smoothly (sinusoids on both joints) from rest.
        let volts = |t: f64| {
            Vector2::new(
                20.0 * (std::f64::consts::TAU * 2.0 * t).sin(),
                -8.0 * (std::f64::consts::TAU * 3.0 * t).sin(),
            )
        };
        let run_error = |l_h: f64| {
            let full = arm_full(l_h);
            let h = 2e-5;
            let mut xf = SVector::<f64, 6>::zeros();
            let mut xr = Vector4::zeros();
            let mut worst = 0.0f64;
            for k in 0..25_000 {
                let t = f64::from(k) * h;
                let u = volts(t + 0.5 * h);
                xf = rk4_step(&full, t, &xf, &u, h);
                xr = rk4_step(&reduced, t, &xr, &u, h);
                worst = worst.max((xf[0] - xr[0]).abs().max((xf[1] - xr[1]).abs()));
            }
            worst
        };
        let (l1, l2) = (2e-3, 0.5e-3);
        let (e1, e2) = (run_error(l1), run_error(l2));
        eprintln!(
            "reduced vs full, joint angles over 0.5 s: L = {l1} H ({:.1} ms): {e1:.3e} rad; L = {l2} H ({:.2} ms): {e2:.3e} rad; ratio {:.2} (time constants {:.1})",
            l1 * 1e3,
            l2 * 1e3,
            e1 / e2,
            l1 / l2
        );
        assert!(e1 > 1e-5, "the inductance has an effect: {e1}");
        let ratio = e1 / e2;
        assert!(
            (ratio - l1 / l2).abs() < 0.1 * l1 / l2,
            "error ratio {ratio} for a ratio of time constants {}",
            l1 / l2
        );
    }

    #[test]
    fn the_x_y_axis_carries_its_rotor_as_mass_per_unit_of_load() {
        // Constant current (L tiny, the current settled) on a frictionless axis: acceleration
        // b K_t i_eff / (1 + b n J / K_t) with the rotor; b i without.
        let t = XyTable::new(XyParams {
            viscous_per_s: [0.0, 0.0],
            coulomb_mps2: [0.0, 0.0],
            ..XyParams::TABLE
        });
        let mo = JointMotor::XY_AXIS;
        let m: DcMotor<XyTable, 4, 2, 6> = DcMotor::new(t, [mo, mo]);
        let xd = SVector::<f64, 6>::from_column_slice(&[0.0, 0.0, 0.0, 0.0, 3.0, 2.0]);
        let d = m.derivative(0.0, &xd, &Vector2::zeros());
        for j in 0..2 {
            let b = XyParams::TABLE.gain_mps2_per_a[j];
            let mass =
                1.0 + b * mo.gear_ratio * mo.rotor_inertia_kgm2 / mo.torque_constant_nm_per_a;
            let expect = b * xd[4 + j] / mass;
            assert!(
                (d[2 + j] - expect).abs() < 1e-12,
                "{} vs {expect}",
                d[2 + j]
            );
            // The load mass that b implies, n K_t / b, and the rotor n^2 J on it.
            let load = mo.gear_ratio * mo.torque_constant_nm_per_a / b;
            let rotor = mo.gear_ratio * mo.gear_ratio * mo.rotor_inertia_kgm2;
            assert!((mass - (1.0 + rotor / load)).abs() < 1e-12);
        }
    }

    #[test]
    fn bounds_outputs_and_brakes_are_the_drives_and_the_bases() {
        let m = arm_full(2e-3);
        assert_eq!(m.input_bounds(), Vector2::new(48.0, 48.0));
        let xd = SVector::<f64, 6>::from_column_slice(&[0.1, 0.2, 0.3, -0.4, 1.0, 2.0]);
        assert_eq!(m.output(&xd), Vector4::new(0.1, 0.2, 0.3, -0.4));
        assert_eq!(m.actuator_velocity(&xd, 1), -0.4);
        assert_eq!(
            m.braked(&xd),
            SVector::<f64, 6>::from_column_slice(&[0.1, 0.2, 0.0, 0.0, 0.0, 0.0])
        );
        assert_eq!(
            m.state_from_nominal(&[0.1, 0.2, 0.0, 0.0]),
            SVector::<f64, 6>::from_column_slice(&[0.1, 0.2, 0.0, 0.0, 0.0, 0.0])
        );
        assert_eq!(arm_reduced().input_bounds(), Vector2::new(48.0, 48.0));
    }
}
