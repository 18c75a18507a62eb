//! The two linearizations of a manipulator of the NASA report (Shieh and McInnis 1987,
//! section 3) as gain-table designs for the two-link arms, the vertical-plane arm above all:
//!
//! (a) **feed-forward cancellation of gravity with piecewise-constant parameters**
//!     (`kind = "gravity_regions"`, eqs (6)-(8), Remark 1);
//! (b) **perturbation equations about a nominal trajectory** (`kind = "perturbation"` on an
//!     arm, eqs (9)-(18), Remark 2).
//!
//! Both write a [`GainTable`] of the existing format (one [`PeriodTable`] per listed period, all
//! with the same time origin and final time), so the table schedule runs them unchanged with
//! the law `u_k = u_ff[k] - K[k] (x_k - x_ref[k])`.
//!
//! # The model, eqs (1)-(2)
//!
//! `D(q) q'' + V q' + h(q, q') + g(q) = tau` is [`TwoLinkArm`]: `D` = [`TwoLinkArm::inertia`],
//! `g` = [`TwoLinkArm::gravity`], `V = diag(viscous_nms)`, and `h` the Coriolis/centrifugal
//! part of [`TwoLinkArm::bias_torques`]. The arm's Coulomb friction `c sign(q')` is not in the
//! report's model: here it is compensated by feed-forward in the nominal torque (as the LQG
//! design does; `coulomb_feedforward = false` leaves it out) and left out of the linearizations
//! (constant away from zero velocity, not differentiable at it; the model's analytic Jacobians
//! equal those of the arm without Coulomb friction wherever they exist).
//!
//! # The nominal: reference, input, final time
//!
//! Both designs, and the LQG design ([`crate::lqg`]), take the nominal from [`Nominal`]:
//! - a quintic `[design.trajectory]`: `q*(t), q*'(t), q*''(t)` of the minimum-jerk motion,
//!   time-scaled to the common final time of the periods, and `tau*(t)` by inverse dynamics
//!   (9); the table's piecewise-constant `u_ff[k]` is the mean of `tau*` over the interval
//!   (Simpson's rule);
//! - a trajectory file with inputs (`kind = "file"`, read with the preset's `Expect`): its
//!   states are the nominal state, its input (piecewise constant from each row on, as
//!   `plant-sim simulate` writes it) the nominal torque, and `u_ff[k]` its exact mean over the
//!   interval (the file's own input of the interval where one covers it: a plan on the
//!   period's grid, `trajopt --period`). A file is *not* time-scaled: a time-scaled input is not consistent with the
//!   dynamics (and a time-optimal input stretched is not time-optimal). If its duration is
//!   already on the grid of the periods it is used as it is; if not and it ends at rest, the
//!   nominal holds the final state after the file's end with the input that holds it there,
//!   `g(q_f)`, up to the common final time (the motion is the file's, exactly); otherwise the
//!   design is refused ([`DesignError::FileOffGrid`], naming the file and the periods).
//!
//! The reference state `x_ref[k]` of (a) and (b) is the nominal state at `t_k` itself, not the
//! response of the model to the piecewise-constant `u_ff`: the vertical arm is open-loop
//! unstable about every upright configuration (gravity), and re-simulating it over 2 s would
//! amplify the `O(T^2)` averaging error of `u_ff` by `e^(lambda t)`; the feedback absorbs the
//! small per-interval mismatch instead. (The LQG design re-simulates, as the thesis does, for
//! the horizontal IBM 7535, where that is harmless.)
//!
//! # (a) Gravity cancellation, piecewise-constant `D`, `E` (eqs (6)-(8), Remark 1)
//!
//! The Coriolis/centrifugal term is quadratic in `q'`, so `h(q, q') = E(q, q') q'` (6); for the
//! two-link arm, with `s = m2 l1 lc2 sin q2`, [`coriolis_matrix`]:
//! `E = [[-s q2', -s (q1' + q2')], [s q1', 0]]` (the Christoffel choice: `D' - 2E` is skew).
//! With `u = tau - g(q)`, (7)-(8): `x' = A x + B u`, `A = [[0, I], [0, -D^-1 (V + E)]]`,
//! `B = [0; D^-1]` ([`gravity_cancelled_model`]). `D` and `E` are frozen per region at its
//! representative point (`[design.regions]`):
//! - `kind = "grid"`: `cells` equal cells over `[q_min_rad, q_max_rad]` of the joint angles,
//!   the point a cell's centre at rest (so `E = 0` there: a table over the workspace that needs
//!   no knowledge of the path, Remark 2);
//! - `kind = "trajectory"`: `count` equal time segments of the nominal, the point the nominal
//!   state at the segment's middle (its velocity gives `E != 0`).
//!
//! Each region's LTI system (8) is discretized at the period with the zero-order hold
//! ([`dlq::discretize_lti`], the exact integrals (25) of the weights `q, r` of `[design]`), and
//! its digital LQ gain is the steady-state one ([`dlq::regulator_steady`], `gains = "steady"`,
//! the default) or the finite-horizon recursion through the regions along the nominal with
//! `S_N = H` (`gains = "finite-horizon"`). `K[k]` is the gain of the region holding `x_ref[k]`.
//!
//! The feed-forward is `u_ff[k]` = the interval mean of the inverse dynamics of the reference,
//! `g(q*) + D(q*) q*'' + (V + E(q*, q*')) q*'` (+ Coulomb), i.e. gravity cancelled by
//! feed-forward *at the reference point*, computed off-line: the tick evaluates no model, so it
//! cannot cancel `g` at the measured `q`. The cost: the true error dynamics keep the term
//! `-D^-1 (dg/dq) dq` (and `-D^-1 (dD/dq q'' + dh/dq) dq`) that the design model (8) leaves
//! out; the state feedback must be stiff enough to dominate it (for the vertical arm
//! `|dg/dq| <= 16.2` N m/rad; the position gains of the shipped config are about 90 and
//! 38-47 N m/rad on the diagonal). At a rest point the
//! feed-forward is exact (`g(q_f)`), so there is no steady-state offset there. Using the
//! frozen parameters in the feed-forward instead would only add their model error, since the
//! reference is known off-line. Remark 1: with a feed-forward of gravity only (no
//! `(V + E) q'_ref` or `D q''_ref`), the loop is type 1: no steady error on a constant set
//! point, a constant position error on a ramp (the test
//! `remark_1_a_ramp_leaves_a_constant_error_without_the_velocity_feedforward`: a ramp of
//! 1 rad/s on joint 1 at (0.9, -0.2) rad leaves (-3.5e-4, 6.0e-4) rad with the weights of
//! `configs/arm-vertical-gravity-regions.toml`; with the `(V + E) q'` feed-forward the error
//! is zero to rounding). The feed-forward used here is the full nominal, so no ramp error.
//!
//! # (b) Perturbation equations (eqs (9)-(18), Remark 2)
//!
//! About the nominal `q*(t), q*'(t), q*''(t), tau*(t)` (9), the perturbations obey (10)-(15):
//! `D dq'' + P dq' + Q dq = dtau` with `P = V + E^`, `Q = A^ + C^ + F^`,
//! `A^ = d(D q'')/dq`, `C^ = dh/dq`, `E^ = dh/dq'`, `F^ = dg/dq` at the nominal (12), so (16)-(17)
//! `dx' = A(t) dx + B(t) dtau` with `A = [[0, I], [-D^-1 Q, -D^-1 P]]` and `B = [0; D^-1]`.
//! Misprints of the report, confirmed numerically (tests below, against the model's `df/dx`,
//! `df/du` by central differences):
//! - (17c) prints `B = [0; D^-1 Q]`; it is `B = [0; D^-1]` (`dtau` enters (14) through `D`
//!   only): [`perturbation_model`] equals `df/du` to 1e-8 relative, the printed one is off by
//!   the factor `Q` (100 % and more);
//! - (13a)-(13b) print the derivative with respect to `q''_j` and `dD_ik/dq_i` times `q-bar_k`;
//!   (12a) and the linearization need `A^_ij = sum_k dD_ik/dq_j q''*_k` (and (11a) reads
//!   `B^ dq''`, not `B^ q''`);
//! - (50d), the gain update of section 4's pole placement (not used here: these designs use
//!   the digital LQ recursion of [`dlq`]), adds `(R + H' P^ H)^-1 H' P^ G-bar` with `P^` back
//!   in the original coordinates (50a) but `G-bar` the block-diagonalized matrix
//!   `M1^-1 G M1` of (48a)/(50e): the product must use the original-coordinate closed-loop
//!   matrix `M1 G-bar M1^-1` (and `R_i` of step 3, not `R`). Checked by inspection only.
//!
//! The design uses the model's analytic Jacobians ([`crate::linearize::jacobians`] on the arm
//! without Coulomb friction), which equal (17) as assembled from (11)-(15) (tested), evaluated
//! at the nominal at every RK4 sub-step instant, the time-varying discretization per interval
//! ([`dlq::discretize_tv`] with `substeps`), and the finite-horizon digital LQ recursion (24)
//! of the weights `q, r, h` of `[design]`, off-line (Remark 2). `u_ff[k]` is the
//! piecewise-constant nominal input and `x_ref[k]` the nominal state at `t_k`. The hold gain
//! (after the final time) is the steady-state regulator of the linearization at the final rest
//! state.
//!
//! # DC motors (`[plant.actuator] kind = "dc-motor"`, the reduced form (5))
//!
//! On a DC-motor plant both designs are made on the arm with the reduced motors, the report's
//! (5): `D'(q) q'' + V' q' + h' + g' = v` ([`ArmDrive`]; `[design] actuator_model =
//! "reduced"`, the default, the only model for the arms: the 4 mechanical states, the
//! armature voltages as inputs, the currents algebraic, also on a plant with inductance, where
//! the currents settle with `L/R` well below the period). The nominal input is the voltage of
//! the inverse dynamics through (5), `v* = S (tau* + n^2 J_a q*'' + n^2 B_a q*') + n K_b q*'`
//! (`S = R K_t^-1 n^-1`); (b) linearizes [`DcMotorReduced`] of the smooth arm along it (its
//! numerical Jacobians, [`crate::linearize`]: tested against (5) linearized with `D'`, `V'`);
//! (a) freezes `D'`, `V' + E'` (`E' = S E`) per region, `B = [0; D'^-1]`, the input
//! `u = v - g'(q)` (section 3.1: "applicable even if the dynamic equation of the overall system
//! including the actuator is used"). The bounds are the drives' voltages. Not on the full
//! model (the currents as states) and not `kind = "lqg"` (its noise model is in torques):
//! both refused naming the field ([`crate::spec`]).
//!
//! After the final time the schedule holds `x_ref[N]` with the hold gain and *no*
//! feed-forward (the table format carries none for the hold): on the vertical arm gravity then
//! pulls the arm off by `K_hold^-1 g(q_f)` (0.03-0.04 rad with the shipped weights), so the
//! shipped configs run for the motion's duration only.

use crate::assemble::assemble_table;
use crate::dlq::delay::{self, DelayedDiscretized, DelayedGain};
use crate::dlq::{self, TrackerIntegrals};
use crate::error::DesignError;
use crate::gramian::{self, GramianReport, Horizon, Scales, Step};
use crate::linearize::jacobians;
use crate::spec::{
    DesignKind, DesignSpec, RegionGains, RegionSpec, Regions, TrajectorySpec, reference,
};
use crate::trajectory::{Trajectory, common_final_time_ns};
use gain_table::{GainTable, PeriodTable};
use nalgebra::{Matrix2, Matrix4, SMatrix, Vector2, Vector4};
use plant_model::arm::{ArmParams, TwoLinkArm};
use plant_model::config::PlantConfig;
use plant_model::dcmotor::{DcMotorReduced, JointMotor};
use plant_model::model::Dynamics;
use plant_model::presets::AnyModel;

/// A gain `K` (2 inputs x 4 states).
pub type Gain = SMatrix<f64, 2, 4>;
/// An input matrix `B` (4 states x 2 inputs).
pub type InputMatrix = SMatrix<f64, 4, 2>;

/// Final velocities below this (rad/s) count as at rest for holding a trajectory file's end.
pub const AT_REST_RADPS: f64 = 1e-4;

/// The nominal arm of a plant config: its preset's parameters (no backlash, no noise, and
/// without its DC motors: [`ArmDrive::of`] says how they drive it).
pub fn nominal_arm(plant: &PlantConfig) -> Result<TwoLinkArm, DesignError> {
    let nominal = PlantConfig {
        backlash: None,
        noise: None,
        motors: None,
        ..plant.clone()
    };
    match plant_model::presets::build(&nominal) {
        AnyModel::Arm(arm) | AnyModel::ArmAngles(plant_model::arm::ArmAngles(arm)) => Ok(arm),
        _ => Err(DesignError::Unsupported(format!(
            "the arm designs are for the arms, not {}",
            plant.preset.name()
        ))),
    }
}

/// What an arm design's input is: the joint torques of (2), or with `[plant.actuator] kind =
/// "dc-motor"` the armature voltages of the reduced form (5) (`[design] actuator_model =
/// "reduced"`, the currents algebraic, `L = 0`). Per joint, with `S = R K_t^-1 n^-1`
/// (V per N m), (5b)-(5e): `D' = S (D + n^2 J_a)`, `V' = S (V + n^2 B_a) + n K_b`,
/// `h' = S h`, `g' = S g`; the voltage that gives `q''` at `(q, q')` is
/// `v = S (tau + n^2 J_a q'' + n^2 B_a q') + n K_b q'` with `tau` the arm's inverse dynamics
/// (9), and the joint torque of a voltage `tau = S^-1 (v - n K_b q') - n^2 (J_a q'' + B_a q')`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmDrive {
    motors: Option<[JointMotor; 2]>,
}

impl ArmDrive {
    /// The torque-driven arm (2).
    pub const TORQUE: ArmDrive = ArmDrive { motors: None };

    /// The plant's drive: its DC motors' reduced form (5), or the torques.
    pub fn of(plant: &PlantConfig) -> ArmDrive {
        ArmDrive {
            motors: plant
                .motors
                .as_ref()
                .and_then(|m| <[JointMotor; 2]>::try_from(m.as_slice()).ok()),
        }
    }

    /// The motors, if the inputs are voltages.
    pub fn motors(&self) -> Option<&[JointMotor; 2]> {
        self.motors.as_ref()
    }

    /// `S = R K_t^-1 n^-1` (V per N m of joint torque; the identity for the torques).
    pub fn volts_per_nm(&self) -> Matrix2<f64> {
        match &self.motors {
            None => Matrix2::identity(),
            Some(m) => Matrix2::from_diagonal(&Vector2::from_fn(|j, _| {
                m[j].resistance_ohm / (m[j].torque_constant_nm_per_a * m[j].gear_ratio)
            })),
        }
    }

    /// `D'(q2)` (5b) (`D` for the torques).
    pub fn inertia(&self, arm: &TwoLinkArm, q2: f64) -> Matrix2<f64> {
        match &self.motors {
            None => arm.inertia(q2),
            Some(m) => {
                let rotor = Matrix2::from_diagonal(&Vector2::from_fn(|j, _| {
                    m[j].gear_ratio.powi(2) * m[j].rotor_inertia_kgm2
                }));
                self.volts_per_nm() * (arm.inertia(q2) + rotor)
            }
        }
    }

    /// `V'` (5c) (`V` for the torques).
    pub fn viscous(&self, arm: &TwoLinkArm) -> Matrix2<f64> {
        match &self.motors {
            None => viscous(arm),
            Some(m) => {
                let rotor = Matrix2::from_diagonal(&Vector2::from_fn(|j, _| {
                    m[j].gear_ratio.powi(2) * m[j].rotor_viscous_nms
                }));
                let emf = Matrix2::from_diagonal(&Vector2::from_fn(|j, _| {
                    m[j].gear_ratio * m[j].back_emf_v_s_per_rad
                }));
                self.volts_per_nm() * (viscous(arm) + rotor) + emf
            }
        }
    }

    /// The input that gives the joints the torque `tau` of the arm (2) at velocity `q'` and
    /// acceleration `q''`: `tau` itself, or the voltage of (5).
    pub fn input_of_torque(
        &self,
        tau: &Vector2<f64>,
        dq: &Vector2<f64>,
        ddq: &Vector2<f64>,
    ) -> Vector2<f64> {
        match &self.motors {
            None => *tau,
            Some(m) => {
                let s = self.volts_per_nm();
                Vector2::from_fn(|j, _| {
                    let n = m[j].gear_ratio;
                    s[(j, j)]
                        * (tau[j]
                            + n * n
                                * (m[j].rotor_inertia_kgm2 * ddq[j]
                                    + m[j].rotor_viscous_nms * dq[j]))
                        + n * m[j].back_emf_v_s_per_rad * dq[j]
                })
            }
        }
    }

    /// The design model with this drive: the arm with the reduced motors (5), or `None` for the
    /// torque-driven arm itself.
    pub fn reduced_model(&self, arm: &TwoLinkArm) -> Option<DcMotorReduced<TwoLinkArm, 4, 2>> {
        self.motors.map(|m| DcMotorReduced::new(*arm, m))
    }
}

/// The arm without its Coulomb friction: the report's model (2), smooth everywhere.
pub fn smooth(arm: &TwoLinkArm) -> TwoLinkArm {
    TwoLinkArm::new(ArmParams {
        coulomb_nm: [0.0, 0.0],
        ..arm.params
    })
}

/// `sign` with `sign(0) = 0` (a joint at rest gets no Coulomb compensation).
fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The Coulomb torques `c sign(q')` (N m).
pub fn coulomb_torques(arm: &TwoLinkArm, dq: &Vector2<f64>) -> Vector2<f64> {
    let c = arm.params.coulomb_nm;
    Vector2::new(c[0] * sign(dq[0]), c[1] * sign(dq[1]))
}

/// `V` of (2): the viscous friction coefficients (N m s/rad).
pub fn viscous(arm: &TwoLinkArm) -> Matrix2<f64> {
    let v = arm.params.viscous_nms;
    Matrix2::new(v[0], 0.0, 0.0, v[1])
}

/// `h(q, q')` of (1): the Coriolis and centrifugal torques of the model (N m), the part of
/// [`TwoLinkArm::bias_torques`] that is neither gravity nor viscous friction.
pub fn coriolis_torques(arm: &TwoLinkArm, q: &Vector2<f64>, dq: &Vector2<f64>) -> Vector2<f64> {
    let x = Vector4::new(q[0], q[1], dq[0], dq[1]);
    arm.bias_torques(&x) - arm.gravity(q[0], q[1]) - viscous(arm) * dq
}

/// `E(q, q')` of (6), `h(q, q') = E(q, q') q'`: with `s = m2 l1 lc2 sin q2`,
/// `E = [[-s q2', -s (q1' + q2')], [s q1', 0]]`.
pub fn coriolis_matrix(arm: &TwoLinkArm, q: &Vector2<f64>, dq: &Vector2<f64>) -> Matrix2<f64> {
    let p = &arm.params;
    let s = p.m2_kg * p.l1_m * p.lc2_m * q[1].sin();
    Matrix2::new(-s * dq[1], -s * (dq[0] + dq[1]), s * dq[0], 0.0)
}

/// (8b), (8c): `A = [[0, I], [0, -D^-1 (V + E)]]`, `B = [0; D^-1]` at `(q, q')`, for the input
/// `u = tau - g(q)` (8d).
pub fn gravity_cancelled_model(
    arm: &TwoLinkArm,
    q: &Vector2<f64>,
    dq: &Vector2<f64>,
) -> Result<(Matrix4<f64>, InputMatrix), DesignError> {
    gravity_cancelled_model_driven(arm, &ArmDrive::TORQUE, q, dq)
}

/// (8) of the arm with its drive: for the DC motors' reduced form (5) (section 3.1: "the
/// method is applicable even if the dynamic equation of the overall system including the
/// actuator is used"), `A = [[0, I], [0, -D'^-1 (V' + E')]]`, `B = [0; D'^-1]` with
/// `E' = S E`, for the input `u = v - g'(q)`.
pub fn gravity_cancelled_model_driven(
    arm: &TwoLinkArm,
    drive: &ArmDrive,
    q: &Vector2<f64>,
    dq: &Vector2<f64>,
) -> Result<(Matrix4<f64>, InputMatrix), DesignError> {
    let d_inv = inertia_inverse(&drive.inertia(arm, q[1]), q[1])?;
    let e = drive.volts_per_nm() * coriolis_matrix(arm, q, dq);
    let lower = -d_inv * (drive.viscous(arm) + e);
    Ok(assemble(&Matrix2::zeros(), &lower, &d_inv))
}

fn inertia_inverse(d: &Matrix2<f64>, q2: f64) -> Result<Matrix2<f64>, DesignError> {
    d.try_inverse().ok_or_else(|| {
        DesignError::Unsupported(format!("the inertia matrix is singular at q2 = {q2} rad"))
    })
}

/// `[[0, I], [a21, a22]]` and `[0; b2]`.
fn assemble(
    a21: &Matrix2<f64>,
    a22: &Matrix2<f64>,
    b2: &Matrix2<f64>,
) -> (Matrix4<f64>, InputMatrix) {
    let mut a = Matrix4::zeros();
    a[(0, 2)] = 1.0;
    a[(1, 3)] = 1.0;
    a.fixed_view_mut::<2, 2>(2, 0).copy_from(a21);
    a.fixed_view_mut::<2, 2>(2, 2).copy_from(a22);
    let mut b = InputMatrix::zeros();
    b.fixed_view_mut::<2, 2>(2, 0).copy_from(b2);
    (a, b)
}

/// The perturbation model (16)-(17) about `(q*, q*', q*'')`, assembled from the report's terms
/// (11)-(15) for the two-link arm: `A^ = d(D q'')/dq` (13), `C^ = dh/dq`, `E^ = dh/dq'`,
/// `F^ = dg/dq` (12), `P = V + E^`, `Q = A^ + C^ + F^` (15), and (17b), (17c) with the
/// corrected `B = [0; D^-1]`.
pub fn perturbation_model(
    arm: &TwoLinkArm,
    q: &Vector2<f64>,
    dq: &Vector2<f64>,
    ddq: &Vector2<f64>,
) -> Result<(Matrix4<f64>, InputMatrix), DesignError> {
    let p = &arm.params;
    let mll = p.m2_kg * p.l1_m * p.lc2_m;
    let (s2, c2) = q[1].sin_cos();
    // D depends on q2 only: dD/dq2.
    let dd_dq2 = Matrix2::new(-2.0 * mll * s2, -mll * s2, -mll * s2, 0.0);
    let a_hat = Matrix2::from_columns(&[Vector2::zeros(), dd_dq2 * ddq]);
    // h = [-s q2'^2 - 2 s q1' q2', s q1'^2], s = mll sin q2.
    let (w1, w2) = (dq[0], dq[1]);
    let dh_dq2 = Vector2::new(
        -mll * c2 * w2 * w2 - 2.0 * mll * c2 * w1 * w2,
        mll * c2 * w1 * w1,
    );
    let c_hat = Matrix2::from_columns(&[Vector2::zeros(), dh_dq2]);
    let s = mll * s2;
    let e_hat = Matrix2::new(-2.0 * s * w2, -2.0 * s * (w1 + w2), 2.0 * s * w1, 0.0);
    let g = p.g_mps2;
    let s12 = (q[0] + q[1]).sin();
    let cross = -p.m2_kg * p.lc2_m * g * s12;
    let f_hat = Matrix2::new(
        -(p.m1_lc1_kgm + p.m2_kg * p.l1_m) * g * q[0].sin() + cross,
        cross,
        cross,
        cross,
    );
    let p_bar = viscous(arm) + e_hat;
    let q_bar = a_hat + c_hat + f_hat;
    let d_inv = inertia_inverse(&arm.inertia(q[1]), q[1])?;
    Ok(assemble(&(-d_inv * q_bar), &(-d_inv * p_bar), &d_inv))
}

/// Inverse dynamics (9): the torque that gives `q''` at `(q, q')`, with the Coulomb friction
/// `c sign(q')` when `coulomb` (N m).
pub fn inverse_dynamics(
    arm: &TwoLinkArm,
    q: &Vector2<f64>,
    dq: &Vector2<f64>,
    ddq: &Vector2<f64>,
    coulomb: bool,
) -> Vector2<f64> {
    let x = Vector4::new(q[0], q[1], dq[0], dq[1]);
    let t = arm.inertia(q[1]) * ddq + arm.bias_torques(&x);
    if coulomb {
        t + coulomb_torques(arm, dq)
    } else {
        t
    }
}

/// Minimum-jerk rest-to-rest motion of the joint positions: `(q, q', q'')` at `t`.
pub fn quintic(
    q0: &Vector2<f64>,
    q1: &Vector2<f64>,
    t_f: f64,
    t: f64,
) -> (Vector2<f64>, Vector2<f64>, Vector2<f64>) {
    let tau = (t / t_f).clamp(0.0, 1.0);
    let s = tau.powi(3) * (10.0 - 15.0 * tau + 6.0 * tau * tau);
    let ds = 30.0 * tau * tau * (1.0 - tau).powi(2) / t_f;
    let dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (t_f * t_f);
    let d = q1 - q0;
    (q0 + d * s, d * ds, d * dds)
}

enum Source {
    Quintic {
        q0: Vector2<f64>,
        q1: Vector2<f64>,
    },
    File {
        traj: Trajectory,
        /// The file's last time (s); after it the nominal holds the final state.
        end_s: f64,
    },
}

/// The nominal motion of an arm design: state, torque and the piecewise-constant input per
/// interval, on `[0, t_f]` with `t_f` the common final time of the periods (module text).
pub struct Nominal {
    arm: TwoLinkArm,
    /// The input's kind: torques, or with DC motors the voltages of (5).
    drive: ArmDrive,
    coulomb: bool,
    source: Source,
    t_final_s: f64,
    hold_u: Vector2<f64>,
}

impl Nominal {
    /// The nominal of `spec`'s trajectory for `arm` and the common final time (ns).
    pub fn new(
        arm: &TwoLinkArm,
        plant: &PlantConfig,
        spec: &DesignSpec,
    ) -> Result<(Self, u64), DesignError> {
        let coulomb = spec.coulomb_feedforward;
        let drive = ArmDrive::of(plant);
        let at_rest = |q: &Vector2<f64>| {
            drive.input_of_torque(
                &arm.gravity(q[0], q[1]),
                &Vector2::zeros(),
                &Vector2::zeros(),
            )
        };
        match &spec.trajectory {
            TrajectorySpec::Quintic {
                start,
                end,
                duration_s,
            } => {
                let t_final_ns = common_final_time_ns(*duration_s, &spec.periods_ns)?;
                let q1 = Vector2::new(end[0], end[1]);
                Ok((
                    Self {
                        arm: *arm,
                        drive,
                        coulomb,
                        source: Source::Quintic {
                            q0: Vector2::new(start[0], start[1]),
                            q1,
                        },
                        t_final_s: t_final_ns as f64 * 1e-9,
                        hold_u: at_rest(&q1),
                    },
                    t_final_ns,
                ))
            }
            TrajectorySpec::Designed => Err(DesignError::Unsupported(
                "an arm design needs [design.trajectory]".into(),
            )),
            TrajectorySpec::File(path) => {
                let traj = reference(plant, spec)?;
                let end_s = traj.duration_s();
                let t_final_ns = common_final_time_ns(end_s, &spec.periods_ns)?;
                let last = traj.x.last().cloned().unwrap_or_default();
                let (qf, vf) = (Vector2::new(last[0], last[1]), [last[2], last[3]]);
                let on_grid = t_final_ns as f64 == (end_s * 1e9).round();
                if !on_grid && vf.iter().any(|v| v.abs() > AT_REST_RADPS) {
                    return Err(DesignError::FileOffGrid {
                        file: path.clone(),
                        duration_s: end_s,
                        periods: spec
                            .periods_ns
                            .iter()
                            .map(|p| format!("{} ms", *p as f64 * 1e-6))
                            .collect::<Vec<_>>()
                            .join(", "),
                        t_final_s: t_final_ns as f64 * 1e-9,
                        final_velocity: vf.to_vec(),
                    });
                }
                Ok((
                    Self {
                        arm: *arm,
                        drive,
                        coulomb,
                        source: Source::File { traj, end_s },
                        t_final_s: t_final_ns as f64 * 1e-9,
                        hold_u: at_rest(&qf),
                    },
                    t_final_ns,
                ))
            }
        }
    }

    /// The common final time (s).
    pub fn t_final_s(&self) -> f64 {
        self.t_final_s
    }

    /// The input that holds the final state at rest, `g(q_f)` (N m; with DC motors `g'(q_f)`,
    /// V).
    pub fn hold_input(&self) -> Vector2<f64> {
        self.hold_u
    }

    /// The nominal state at `t = 0`: the quintic's start at rest, or the file's first state.
    pub fn initial_state(&self) -> Vector4<f64> {
        match &self.source {
            Source::Quintic { q0, .. } => Vector4::new(q0[0], q0[1], 0.0, 0.0),
            Source::File { traj, .. } => Vector4::from_iterator(traj.x[0].iter().copied()),
        }
    }

    /// The nominal state `x*(t) = [q*, q*']` (after the end, the final state).
    pub fn state(&self, t: f64) -> Vector4<f64> {
        match &self.source {
            Source::Quintic { q0, q1 } => {
                let (q, dq, _) = quintic(q0, q1, self.t_final_s, t);
                Vector4::new(q[0], q[1], dq[0], dq[1])
            }
            Source::File { traj, .. } => {
                let mut v = [0.0; 4];
                traj.state_at_into(t, &mut v);
                Vector4::from(v)
            }
        }
    }

    /// The nominal torque `tau*(t)` of (9) (N m), Coulomb compensation included if asked for;
    /// with DC motors the nominal voltage `v*(t)` of (5) (V) that gives it.
    pub fn input(&self, t: f64) -> Vector2<f64> {
        match &self.source {
            Source::Quintic { q0, q1 } => {
                let (q, dq, ddq) = quintic(q0, q1, self.t_final_s, t);
                let tau = inverse_dynamics(&self.arm, &q, &dq, &ddq, self.coulomb);
                self.drive.input_of_torque(&tau, &dq, &ddq)
            }
            Source::File { traj, end_s } => {
                if t >= *end_s {
                    self.hold_u
                } else {
                    let i = traj.t_s.partition_point(|&s| s <= t).max(1) - 1;
                    Vector2::new(traj.u[i][0], traj.u[i][1])
                }
            }
        }
    }

    /// The torque of the arm without Coulomb friction along the nominal (what the smooth
    /// model (2) needs to follow it): `tau*` less its Coulomb part (with DC motors the
    /// voltage, less `S c sign(q')`).
    pub fn smooth_input(&self, t: f64) -> Vector2<f64> {
        match &self.source {
            Source::Quintic { q0, q1 } => {
                let (q, dq, ddq) = quintic(q0, q1, self.t_final_s, t);
                let tau = inverse_dynamics(&self.arm, &q, &dq, &ddq, false);
                self.drive.input_of_torque(&tau, &dq, &ddq)
            }
            Source::File { end_s, .. } => {
                if t >= *end_s {
                    self.hold_u
                } else {
                    let x = self.state(t);
                    self.input(t)
                        - self.drive.volts_per_nm()
                            * coulomb_torques(&self.arm, &Vector2::new(x[2], x[3]))
                }
            }
        }
    }

    /// The piecewise-constant nominal input over the window `[a, b]` (an interval `[k T,
    /// (k+1) T]`, or one shifted by an input delay): the mean of `tau*` over it (Simpson's rule
    /// on the quintic's inverse dynamics; exact for the piecewise-constant input of a file, and
    /// that input itself where one input covers the window; after the end, the hold input).
    pub fn window_input(&self, a: f64, b: f64) -> Vector2<f64> {
        match &self.source {
            Source::Quintic { .. } => {
                let simpson = |a: f64, b: f64| {
                    (self.input(a) + self.input(0.5 * (a + b)) * 4.0 + self.input(b)) / 6.0
                };
                // A window across the end is split there (the input's slope jumps at it); an
                // interval that ends at t_f up to rounding is not.
                let t_f = self.t_final_s;
                if a < t_f - 1e-12 && t_f + 1e-12 < b {
                    (simpson(a, t_f) * (t_f - a) + simpson(t_f, b) * (b - t_f)) / (b - a)
                } else {
                    simpson(a, b)
                }
            }
            Source::File { traj, end_s } => {
                let mut sum = Vector2::zeros();
                // The one input of every piece in the window, if there is one: a file planned
                // on the grid (`trajopt --period`) has one per period, and the mean is then that
                // input exactly, not up to the rounding of the pieces' lengths.
                let mut uniform: Option<Option<Vector2<f64>>> = None;
                let mut seen = |u: Vector2<f64>| {
                    uniform = match uniform {
                        None => Some(Some(u)),
                        Some(Some(v)) if v == u => Some(Some(v)),
                        _ => Some(None),
                    }
                };
                let t = &traj.t_s;
                let mut i = t.partition_point(|&s| s <= a).max(1) - 1;
                while i + 1 < t.len() && t[i] < b {
                    let (lo, hi) = (t[i].max(a), t[i + 1].min(b));
                    if hi > lo {
                        let u = Vector2::new(traj.u[i][0], traj.u[i][1]);
                        sum += u * (hi - lo);
                        seen(u);
                    }
                    i += 1;
                }
                if b > *end_s {
                    sum += self.hold_u * (b - end_s.max(a));
                    seen(self.hold_u);
                }
                match uniform {
                    Some(Some(u)) => u,
                    _ => sum / (b - a),
                }
            }
        }
    }
}

fn diag4(v: &[f64]) -> Matrix4<f64> {
    Matrix4::from_diagonal(&Vector4::new(v[0], v[1], v[2], v[3]))
}

fn diag2(v: &[f64]) -> Matrix2<f64> {
    Matrix2::from_diagonal(&Vector2::new(v[0], v[1]))
}

/// The region of `[design.regions]` holding the reference of interval `k` at `t` with angles
/// `q`: the grid cell of `q` (row-major, joint 1 first), or the time segment of `t`.
pub fn region_of(
    regions: &Regions,
    t_final_s: f64,
    k: usize,
    t: f64,
    q: &Vector2<f64>,
) -> Result<usize, DesignError> {
    match *regions {
        Regions::Grid {
            cells,
            q_min_rad,
            q_max_rad,
        } => {
            let mut idx = [0usize; 2];
            for j in 0..2 {
                let f = (q[j] - q_min_rad[j]) / (q_max_rad[j] - q_min_rad[j]);
                if !(0.0..=1.0).contains(&f) {
                    return Err(DesignError::OutsideRegions {
                        k,
                        q1_rad: q[0],
                        q2_rad: q[1],
                        q_min_rad,
                        q_max_rad,
                    });
                }
                idx[j] = ((f * f64::from(cells[j])) as usize).min(cells[j] as usize - 1);
            }
            Ok(idx[0] * cells[1] as usize + idx[1])
        }
        Regions::Trajectory { count } => {
            let seg = t_final_s / f64::from(count);
            Ok(((t / seg).max(0.0) as usize).min(count as usize - 1))
        }
    }
}

/// The representative point `(q, q')` of region `r`: a cell's centre at rest, or the nominal
/// state at the middle of a time segment.
pub fn region_point(
    regions: &Regions,
    nominal: &Nominal,
    r: usize,
) -> (Vector2<f64>, Vector2<f64>) {
    match *regions {
        Regions::Grid {
            cells,
            q_min_rad,
            q_max_rad,
        } => {
            let (i, j) = (r / cells[1] as usize, r % cells[1] as usize);
            let centre = |d: usize, c: usize| {
                q_min_rad[d]
                    + (c as f64 + 0.5) * (q_max_rad[d] - q_min_rad[d]) / f64::from(cells[d])
            };
            (Vector2::new(centre(0, i), centre(1, j)), Vector2::zeros())
        }
        Regions::Trajectory { count } => {
            let x = nominal.state((r as f64 + 0.5) * nominal.t_final_s / f64::from(count));
            (Vector2::new(x[0], x[1]), Vector2::new(x[2], x[3]))
        }
    }
}

fn flat(m: &Gain) -> impl Iterator<Item = f64> + '_ {
    (0..2).flat_map(move |i| (0..4).map(move |j| m[(i, j)]))
}

/// The table of an arm design: `kind = "gravity_regions"` (a) or `"perturbation"` (b) on an
/// arm preset (validated spec), and for (b) the checks of first-order controllability per
/// period ([`crate::gramian`]: the states scaled by the weights `q`, `h` (Bryson), the inputs by
/// the actuator bounds, windows of `[design] gramian_window` intervals), refused where a window
/// is numerically singular. (a) has none: its regions are constant models.
pub fn design_arm(
    plant: &PlantConfig,
    spec: &DesignSpec,
    mut progress: impl FnMut(usize, usize),
) -> Result<(GainTable, Vec<GramianReport>), DesignError> {
    let arm = nominal_arm(plant)?;
    let smooth_arm = smooth(&arm);
    let drive = ArmDrive::of(plant);
    let (nominal, t_final_ns) = Nominal::new(&arm, plant, spec)?;
    let (q, r, h) = (
        diag4(&spec.tracker.q),
        diag2(&spec.tracker.r),
        diag4(&spec.tracker.h),
    );
    // The torques' bounds, or with DC motors the drives' voltages.
    let bounds = plant.input_bounds();
    let mut periods = Vec::with_capacity(spec.periods_ns.len());
    let mut checks = Vec::new();
    let tau_s = spec.input_delay_ns as f64 * 1e-9;
    for (done, &period_ns) in spec.periods_ns.iter().enumerate() {
        let t_s = period_ns as f64 * 1e-9;
        let n_int = (t_final_ns / period_ns) as usize;
        let u_ff = planned_inputs(&nominal, n_int, t_s, tau_s, &bounds)?;
        let x_ref: Vec<Vector4<f64>> = (0..=n_int).map(|k| nominal.state(k as f64 * t_s)).collect();
        // One path for every tau: the delayed forms reduce exactly to the undelayed design at
        // tau = 0 (`K_u` zero, `K_x` today's).
        let gains = match spec.kind {
            DesignKind::GravityRegions(regions) => gravity_region_gains(
                (&smooth_arm, &drive),
                &nominal,
                &regions,
                &x_ref,
                (t_s, tau_s),
                &q,
                &r,
                &h,
            )?,
            DesignKind::Perturbation => {
                let w = (&q, &r, &h);
                let (gains, steps) = match drive.reduced_model(&smooth_arm) {
                    // The arm with the reduced motors (5), the voltages as inputs: its
                    // numerical Jacobians (`linearize`).
                    Some(model) => {
                        perturbation_gains(&model, &nominal, n_int, spec.substeps, (t_s, tau_s), w)?
                    }
                    None => perturbation_gains(
                        &smooth_arm,
                        &nominal,
                        n_int,
                        spec.substeps,
                        (t_s, tau_s),
                        w,
                    )?,
                };
                let horizon = Horizon {
                    period_ns,
                    window: spec.gramian_window,
                    times_s: Vec::new(),
                };
                let weights = gramian::bryson_scale(&spec.tracker.q, &spec.tracker.h);
                checks.push(
                    horizon.controllability(&steps, &Scales::new(&weights, &bounds, &[1.0]))?,
                );
                gains
            }
            DesignKind::Tracker | DesignKind::Lqg | DesignKind::SoftContact => {
                return Err(DesignError::Unsupported(
                    "design_arm designs kind = \"gravity_regions\" or \"perturbation\"".into(),
                ));
            }
        };
        let ((gains, hold), (gains_u, hold_u)) = unzip_delayed(gains);
        periods.push(PeriodTable {
            period_ns,
            horizon: n_int as u32,
            gain: gains.iter().flat_map(flat).collect(),
            u_ff: u_ff.iter().flat_map(|u| [u[0], u[1]]).collect(),
            x_ref: x_ref
                .iter()
                .flat_map(|x| [x[0], x[1], x[2], x[3]])
                .collect(),
            hold_gain: flat(&hold).collect(),
            input_delay_ns: spec.input_delay_ns,
            gain_u: gains_u.iter().flat_map(flat_u).collect(),
            hold_gain_u: flat_u(&hold_u).collect(),
            estimator: None,
            intervals_ns: Vec::new(),
        });
        progress(done + 1, spec.periods_ns.len());
    }
    let table = assemble_table(plant, spec, (4, 2, 0), t_final_ns, periods)?;
    Ok((table, checks))
}

fn flat_u(m: &Matrix2<f64>) -> impl Iterator<Item = f64> + '_ {
    (0..2).flat_map(move |i| (0..2).map(move |j| m[(i, j)]))
}

/// The feed-forward of each of `n_int` intervals of `t_s`: the nominal input's mean over
/// `[t_k + tau_s, t_(k+1) + tau_s)`, where it acts (`tau_s = 0`: the interval's), refused
/// beyond `bounds`.
pub(crate) fn planned_inputs(
    nominal: &Nominal,
    n_int: usize,
    t_s: f64,
    tau_s: f64,
    bounds: &[f64],
) -> Result<Vec<Vector2<f64>>, DesignError> {
    (0..n_int)
        .map(|k| {
            let u = nominal.window_input(k as f64 * t_s + tau_s, (k + 1) as f64 * t_s + tau_s);
            for j in 0..2 {
                if u[j].abs() > bounds[j] {
                    return Err(DesignError::BeyondBounds {
                        period_ms: t_s * 1e3,
                        k,
                        input: j + 1,
                        value: u[j],
                        bound: bounds[j],
                    });
                }
            }
            Ok(u)
        })
        .collect()
}

/// Per-interval delayed gains and the hold's, as (`K_x`, hold `K_x`), (`K_u`, hold `K_u`).
type DelayedGains = (Vec<DelayedGain<4, 2>>, DelayedGain<4, 2>);

/// Per-interval gains and the hold's: `K_x` ones, `K_u` ones.
type GainBlocks = ((Vec<Gain>, Gain), (Vec<Matrix2<f64>>, Matrix2<f64>));

fn unzip_delayed((gains, hold): DelayedGains) -> GainBlocks {
    (
        (gains.iter().map(|g| g.kx).collect(), hold.kx),
        (gains.iter().map(|g| g.ku).collect(), hold.ku),
    )
}

/// (b): the finite-horizon digital LQ gains of the time-varying perturbation model (16)-(17)
/// along the nominal, and the hold gain at the final rest state. With the input delay `tau`
/// the deviation of the input `du = u - u_ff` is held from `t_k + tau` (the feed-forward being
/// the nominal input's mean over `[t_k + tau, t_(k+1) + tau)`), so that over `[t_k, t_k + tau)`
/// the previous interval's deviation acts: each interval discretized in its two pieces and
/// joined ([`delay::from_pieces`]), the regulator on `[dx_k; du_(k-1)]`; at `tau = 0` the
/// undelayed design (`K_u = 0`).
fn perturbation_gains<M: Dynamics<4, 2>>(
    arm: &M,
    nominal: &Nominal,
    n_int: usize,
    substeps: u32,
    (t_s, tau_s): (f64, f64),
    (q, r, h): (&Matrix4<f64>, &Matrix2<f64>, &Matrix4<f64>),
) -> Result<(DelayedGains, Vec<Step<4, 2>>), DesignError> {
    let zero_ti = TrackerIntegrals {
        l: Vector4::zeros(),
        t: Vector2::zeros(),
        x: 0.0,
    };
    let ab = |t: f64| jacobians(arm, t, &nominal.state(t), &nominal.smooth_input(t));
    let intervals = (0..n_int)
        .map(|k| {
            let t_k = k as f64 * t_s;
            if tau_s == 0.0 {
                let d = dlq::discretize_tv(ab, q, r, t_k, t_s, substeps, None)?.0;
                return Ok(DelayedDiscretized::from_undelayed(&d, t_s));
            }
            let p1 = dlq::discretize_tv(ab, q, r, t_k, tau_s, substeps, None)?.0;
            let p2 = dlq::discretize_tv(ab, q, r, t_k + tau_s, t_s - tau_s, substeps, None)?.0;
            Ok(delay::from_pieces((&p1, &zero_ti), (&p2, &zero_ti), t_s, tau_s).0)
        })
        .collect::<Result<Vec<_>, DesignError>>()?;
    let (gains, _) = delay::regulator_delayed::<4, 2, 6>(&intervals, h)?;
    let t_f = nominal.t_final_s();
    let (a_end, b_end) = jacobians(arm, t_f, &nominal.state(t_f), &nominal.hold_input());
    let hold_d = delay::discretize_lti_delayed(&a_end, &b_end, q, r, t_s, tau_s)?;
    let (hold, _) = delay::regulator_delayed_steady::<4, 2, 6>(&hold_d)?;
    Ok((
        (
            gains.iter().map(delay::split_gain::<4, 2, 6>).collect(),
            delay::split_gain::<4, 2, 6>(&hold),
        ),
        intervals.iter().map(Step::from).collect(),
    ))
}

/// (a): per interval the gain of the region holding `x_ref[k]` (its gravity-cancelled model
/// discretized with the input delay, [`delay::discretize_lti_delayed`]: its steady gain, or the
/// finite-horizon recursion over the regions of the reference), and the hold gain; at
/// `tau = 0` the undelayed design (`K_u = 0`).
#[allow(clippy::too_many_arguments)]
fn gravity_region_gains(
    (arm, drive): (&TwoLinkArm, &ArmDrive),
    nominal: &Nominal,
    regions: &RegionSpec,
    x_ref: &[Vector4<f64>],
    (t_s, tau_s): (f64, f64),
    q: &Matrix4<f64>,
    r: &Matrix2<f64>,
    h: &Matrix4<f64>,
) -> Result<DelayedGains, DesignError> {
    let n_int = x_ref.len() - 1;
    let t_f = nominal.t_final_s();
    let mut models = std::collections::BTreeMap::new();
    let mut region_at = Vec::with_capacity(n_int + 1);
    for (k, x) in x_ref.iter().enumerate() {
        let id = region_of(
            &regions.regions,
            t_f,
            k,
            k as f64 * t_s,
            &Vector2::new(x[0], x[1]),
        )?;
        if let std::collections::btree_map::Entry::Vacant(e) = models.entry(id) {
            let (qc, dqc) = region_point(&regions.regions, nominal, id);
            let (a, b) = gravity_cancelled_model_driven(arm, drive, &qc, &dqc)?;
            let d = delay::discretize_lti_delayed(&a, &b, q, r, t_s, tau_s)?;
            let (f, _) = delay::regulator_delayed_steady::<4, 2, 6>(&d)?;
            e.insert((d, delay::split_gain::<4, 2, 6>(&f)));
        }
        region_at.push(id);
    }
    let model = |id: usize| {
        models
            .get(&id)
            .copied()
            .ok_or_else(|| DesignError::Unsupported(format!("region {id} was not designed")))
    };
    let hold = model(region_at[n_int])?.1;
    let gains = match regions.gains {
        RegionGains::Steady => (0..n_int)
            .map(|k| model(region_at[k]).map(|m| m.1))
            .collect::<Result<Vec<_>, _>>()?,
        RegionGains::FiniteHorizon => {
            let intervals = (0..n_int)
                .map(|k| model(region_at[k]).map(|m| m.0))
                .collect::<Result<Vec<_>, _>>()?;
            let (f, _) = delay::regulator_delayed::<4, 2, 6>(&intervals, h)?;
            f.iter().map(delay::split_gain::<4, 2, 6>).collect()
        }
    };
    Ok((gains, hold))
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod dc_tests;
