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
//!   interval. A file is *not* time-scaled: a time-scaled input is not consistent with the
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
//! After the final time the schedule holds `x_ref[N]` with the hold gain and *no*
//! feed-forward (the table format carries none for the hold): on the vertical arm gravity then
//! pulls the arm off by `K_hold^-1 g(q_f)` (0.03-0.04 rad with the shipped weights), so the
//! shipped configs run for the motion's duration only.

use crate::dlq::{self, Discretized};
use crate::spec::{
    DesignError, DesignKind, DesignSpec, RegionGains, RegionSpec, Regions, TrajectorySpec,
    reference,
};
use crate::trajectory::{Trajectory, common_final_time_ns};
use gain_table::{GainTable, PeriodTable};
use nalgebra::{Matrix2, Matrix4, SMatrix, Vector2, Vector4};
use plant_model::arm::{ArmParams, TwoLinkArm};
use plant_model::config::PlantConfig;
use plant_model::presets::AnyModel;

/// A gain `K` (2 inputs x 4 states).
pub type Gain = SMatrix<f64, 2, 4>;
/// An input matrix `B` (4 states x 2 inputs).
pub type InputMatrix = SMatrix<f64, 4, 2>;

/// Final velocities below this (rad/s) count as at rest for holding a trajectory file's end.
pub const AT_REST_RADPS: f64 = 1e-4;

/// The nominal arm of a plant config: its preset's parameters (no backlash, no noise).
pub fn nominal_arm(plant: &PlantConfig) -> Result<TwoLinkArm, DesignError> {
    let nominal = PlantConfig {
        backlash: None,
        noise: None,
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
    let d_inv = inertia_inverse(arm, q[1])?;
    let lower = -d_inv * (viscous(arm) + coriolis_matrix(arm, q, dq));
    Ok(assemble(&Matrix2::zeros(), &lower, &d_inv))
}

fn inertia_inverse(arm: &TwoLinkArm, q2: f64) -> Result<Matrix2<f64>, DesignError> {
    arm.inertia(q2).try_inverse().ok_or_else(|| {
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
    let d_inv = inertia_inverse(arm, q[1])?;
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
                        coulomb,
                        source: Source::Quintic {
                            q0: Vector2::new(start[0], start[1]),
                            q1,
                        },
                        t_final_s: t_final_ns as f64 * 1e-9,
                        hold_u: arm.gravity(q1[0], q1[1]),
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
                        coulomb,
                        source: Source::File { traj, end_s },
                        t_final_s: t_final_ns as f64 * 1e-9,
                        hold_u: arm.gravity(qf[0], qf[1]),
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

    /// The input that holds the final state at rest, `g(q_f)` (N m).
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

    /// The nominal torque `tau*(t)` of (9) (N m), Coulomb compensation included if asked for.
    pub fn input(&self, t: f64) -> Vector2<f64> {
        match &self.source {
            Source::Quintic { q0, q1 } => {
                let (q, dq, ddq) = quintic(q0, q1, self.t_final_s, t);
                inverse_dynamics(&self.arm, &q, &dq, &ddq, self.coulomb)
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
    /// model (2) needs to follow it): `tau*` less its Coulomb part.
    pub fn smooth_input(&self, t: f64) -> Vector2<f64> {
        match &self.source {
            Source::Quintic { q0, q1 } => {
                let (q, dq, ddq) = quintic(q0, q1, self.t_final_s, t);
                inverse_dynamics(&self.arm, &q, &dq, &ddq, false)
            }
            Source::File { end_s, .. } => {
                if t >= *end_s {
                    self.hold_u
                } else {
                    let x = self.state(t);
                    self.input(t) - coulomb_torques(&self.arm, &Vector2::new(x[2], x[3]))
                }
            }
        }
    }

    /// The piecewise-constant nominal input of interval `k` of length `t_s`: the mean of
    /// `tau*` over `[k T, (k+1) T]` (Simpson's rule on the quintic's inverse dynamics; exact
    /// for the piecewise-constant input of a file).
    pub fn interval_input(&self, k: usize, t_s: f64) -> Vector2<f64> {
        let (a, b) = (k as f64 * t_s, (k + 1) as f64 * t_s);
        match &self.source {
            Source::Quintic { .. } => {
                (self.input(a) + self.input(0.5 * (a + b)) * 4.0 + self.input(b)) / 6.0
            }
            Source::File { traj, end_s } => {
                let mut sum = Vector2::zeros();
                let t = &traj.t_s;
                let mut i = t.partition_point(|&s| s <= a).max(1) - 1;
                while i + 1 < t.len() && t[i] < b {
                    let (lo, hi) = (t[i].max(a), t[i + 1].min(b));
                    if hi > lo {
                        sum += Vector2::new(traj.u[i][0], traj.u[i][1]) * (hi - lo);
                    }
                    i += 1;
                }
                if b > *end_s {
                    sum += self.hold_u * (b - end_s.max(a));
                }
                sum / (b - a)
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
/// arm preset (validated spec).
pub fn design_arm(
    plant: &PlantConfig,
    spec: &DesignSpec,
    mut progress: impl FnMut(usize, usize),
) -> Result<GainTable, DesignError> {
    let arm = nominal_arm(plant)?;
    let smooth_arm = smooth(&arm);
    let (nominal, t_final_ns) = Nominal::new(&arm, plant, spec)?;
    let (q, r, h) = (
        diag4(&spec.tracker.q),
        diag2(&spec.tracker.r),
        diag4(&spec.tracker.h),
    );
    let bounds = plant.preset.input_bounds();
    let mut periods = Vec::with_capacity(spec.periods_ns.len());
    for (done, &period_ns) in spec.periods_ns.iter().enumerate() {
        let t_s = period_ns as f64 * 1e-9;
        let n_int = (t_final_ns / period_ns) as usize;
        let x_ref: Vec<Vector4<f64>> = (0..=n_int).map(|k| nominal.state(k as f64 * t_s)).collect();
        let mut u_ff = Vec::with_capacity(n_int);
        for k in 0..n_int {
            let u = nominal.interval_input(k, t_s);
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
            u_ff.push(u);
        }
        let (gains, hold) = match spec.kind {
            DesignKind::GravityRegions(regions) => {
                gravity_region_gains(&smooth_arm, &nominal, &regions, &x_ref, t_s, &q, &r, &h)?
            }
            DesignKind::Perturbation => {
                perturbation_gains(&smooth_arm, &nominal, spec, n_int, t_s, &q, &r, &h)?
            }
            DesignKind::Tracker | DesignKind::Lqg | DesignKind::SoftContact => {
                return Err(DesignError::Unsupported(
                    "design_arm designs kind = \"gravity_regions\" or \"perturbation\"".into(),
                ));
            }
        };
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
            estimator: None,
        });
        progress(done + 1, spec.periods_ns.len());
    }
    crate::spec::assemble_table(plant, spec, (4, 2, 0), t_final_ns, periods)
}

/// (a): per interval the gain of the region holding `x_ref[k]`, and the hold gain.
#[allow(clippy::too_many_arguments)]
fn gravity_region_gains(
    arm: &TwoLinkArm,
    nominal: &Nominal,
    regions: &RegionSpec,
    x_ref: &[Vector4<f64>],
    t_s: f64,
    q: &Matrix4<f64>,
    r: &Matrix2<f64>,
    h: &Matrix4<f64>,
) -> Result<(Vec<Gain>, Gain), DesignError> {
    let n_int = x_ref.len() - 1;
    let t_f = nominal.t_final_s();
    let mut models: std::collections::BTreeMap<usize, (Discretized<4, 2>, Gain)> =
        std::collections::BTreeMap::new();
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
            let (a, b) = gravity_cancelled_model(arm, &qc, &dqc)?;
            let d = dlq::discretize_lti(&a, &b, q, r, t_s)?;
            let (f, _) = dlq::regulator_steady(&d)?;
            e.insert((d, f));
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
            dlq::regulator(&intervals, h)?.0
        }
    };
    Ok((gains, hold))
}

/// (b): the finite-horizon digital LQ gains of the time-varying perturbation model (16)-(17)
/// discretized per interval, and the hold gain at the final rest state.
#[allow(clippy::too_many_arguments)]
fn perturbation_gains(
    arm: &TwoLinkArm,
    nominal: &Nominal,
    spec: &DesignSpec,
    n_int: usize,
    t_s: f64,
    q: &Matrix4<f64>,
    r: &Matrix2<f64>,
    h: &Matrix4<f64>,
) -> Result<(Vec<Gain>, Gain), DesignError> {
    let ab =
        |t: f64| crate::linearize::jacobians(arm, t, &nominal.state(t), &nominal.smooth_input(t));
    let intervals = (0..n_int)
        .map(|k| {
            dlq::discretize_tv(ab, q, r, k as f64 * t_s, t_s, spec.substeps, None).map(|d| d.0)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let (gains, _) = dlq::regulator(&intervals, h)?;
    let t_f = nominal.t_final_s();
    let (a_end, b_end) =
        crate::linearize::jacobians(arm, t_f, &nominal.state(t_f), &nominal.hold_input());
    let (hold, _) = dlq::regulator_steady(&dlq::discretize_lti(&a_end, &b_end, q, r, t_s)?)?;
    Ok((gains, hold))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linearize::numerical_jacobians;
    use crate::spec::LqgSpec;
    use crate::spec::Weights;
    use crate::trajectory::TrajectoryMeta;
    use plant_model::config::Preset;
    use plant_model::integrate::rk4_substeps;
    use plant_model::model::Dynamics;
    use std::path::{Path, PathBuf};

    /// A deterministic spread of states, velocities away from zero (outside the stick band).
    fn states() -> Vec<(Vector2<f64>, Vector2<f64>, Vector2<f64>)> {
        (0..60)
            .map(|i| {
                let s = f64::from(i);
                let sgn = |v: f64| if v.abs() < 0.05 { 0.05 } else { v };
                (
                    Vector2::new((0.37 * s).sin() * 2.0, (0.53 * s).cos() * 2.5),
                    Vector2::new(sgn(1.5 * (0.71 * s).sin()), sgn(-2.0 * (0.29 * s).cos())),
                    Vector2::new(3.0 * (0.13 * s).cos(), -4.0 * (0.19 * s).sin()),
                )
            })
            .collect()
    }

    const ARMS: [ArmParams; 3] = [
        ArmParams::ARM_VERTICAL,
        ArmParams::IBM7535,
        ArmParams::IBM7535_FRICTION,
    ];

    #[test]
    fn e_times_q_dot_is_the_coriolis_and_centrifugal_term_of_the_model() {
        for p in ARMS {
            let arm = TwoLinkArm::new(p);
            for (q, dq, _) in states() {
                let h = coriolis_torques(&arm, &q, &dq);
                let e = coriolis_matrix(&arm, &q, &dq) * dq;
                assert!(
                    (h - e).amax() <= 1e-12 * h.amax().max(1.0),
                    "{p:?} at q = {q}, q' = {dq}: h = {h}, E q' = {e}"
                );
                // The Christoffel choice: D' - 2 E is skew-symmetric.
                let s = p.m2_kg * p.l1_m * p.lc2_m * q[1].sin();
                let d_dot = Matrix2::new(-2.0 * s * dq[1], -s * dq[1], -s * dq[1], 0.0);
                let n = d_dot - coriolis_matrix(&arm, &q, &dq) * 2.0;
                assert!((n + n.transpose()).amax() < 1e-12);
            }
        }
    }

    #[test]
    fn the_perturbation_model_17_is_the_models_jacobian_with_b_d_inverse_not_the_printed_17c() {
        let mut worst_printed = f64::INFINITY;
        for p in ARMS {
            let arm = TwoLinkArm::new(p);
            for (q, dq, u) in states() {
                let x = Vector4::new(q[0], q[1], dq[0], dq[1]);
                let u = u * 3.0;
                // q'' of the full model (Coulomb friction included, away from the band).
                let f = arm.derivative(0.0, &x, &u);
                let ddq = Vector2::new(f[2], f[3]);
                let (a17, b17) = perturbation_model(&arm, &q, &dq, &ddq).unwrap();
                let (nx, nu) = numerical_jacobians(&arm, 0.0, &x, &u);
                let ea = (a17 - nx).amax() / nx.amax();
                let eb = (b17 - nu).amax() / nu.amax();
                assert!(
                    ea < 1e-7 && eb < 1e-8,
                    "{p:?} at {x}: relative errors of (17b) {ea:e}, of B = [0; D^-1] {eb:e}"
                );
                // B is exactly [0; D^-1].
                let d_inv = arm.inertia(q[1]).try_inverse().unwrap();
                assert!((b17.fixed_view::<2, 2>(2, 0) - d_inv).amax() == 0.0);
                assert!(b17.fixed_view::<2, 2>(0, 0).amax() == 0.0);
                // The printed (17c), [0; D^-1 Q], is not df/du.
                let q_bar = -arm.inertia(q[1]) * a17.fixed_view::<2, 2>(2, 0);
                let printed = d_inv * q_bar;
                let off = (printed - nu.fixed_view::<2, 2>(2, 0)).amax() / nu.amax();
                worst_printed = worst_printed.min(off);
                // And the model's analytic Jacobians (what the design uses) agree too.
                let (ax, au) = arm.jacobians(0.0, &x, &u).expect("outside the stick band");
                assert!((ax - a17).amax() <= 1e-9 * ax.amax() && (au - b17).amax() == 0.0);
            }
        }
        // Off by far more than rounding at every state (the factor Q of the printed formula).
        assert!(
            worst_printed > 1e-3,
            "printed (17c) off by only {worst_printed:e}"
        );
    }

    #[test]
    fn the_gravity_cancelled_model_8_has_the_models_velocity_dynamics_where_gravity_is_removed() {
        // At a fixed (q, q'), x' = A x + B (tau - g) reproduces q'' of the smooth model.
        for p in ARMS {
            let arm = smooth(&TwoLinkArm::new(p));
            for (q, dq, tau) in states() {
                let x = Vector4::new(q[0], q[1], dq[0], dq[1]);
                let (a, b) = gravity_cancelled_model(&arm, &q, &dq).unwrap();
                let lin = a * x + b * (tau - arm.gravity(q[0], q[1]));
                let f = arm.derivative(0.0, &x, &tau);
                assert!((lin - f).amax() < 1e-10 * f.amax().max(1.0), "{lin} vs {f}");
            }
        }
    }

    #[test]
    fn regions_are_looked_up_by_cell_and_by_time_segment() {
        let grid = Regions::Grid {
            cells: [2, 3],
            q_min_rad: [0.0, 0.0],
            q_max_rad: [1.0, 3.0],
        };
        let at = |q1: f64, q2: f64| region_of(&grid, 2.0, 0, 0.0, &Vector2::new(q1, q2));
        assert_eq!(at(0.2, 0.5).unwrap(), 0);
        assert_eq!(at(0.2, 1.5).unwrap(), 1);
        assert_eq!(at(0.7, 2.9).unwrap(), 5);
        assert_eq!(
            at(1.0, 3.0).unwrap(),
            5,
            "the upper edge belongs to the last cell"
        );
        assert_eq!(at(0.0, 0.0).unwrap(), 0);
        let e = at(1.01, 0.5).unwrap_err();
        assert!(matches!(e, DesignError::OutsideRegions { .. }), "{e}");
        assert!(at(0.5, -0.1).is_err());
        let traj = Regions::Trajectory { count: 4 };
        let seg = |t: f64| region_of(&traj, 2.0, 0, t, &Vector2::zeros()).unwrap();
        assert_eq!(
            [seg(0.0), seg(0.49), seg(0.5), seg(1.99), seg(2.0)],
            [0, 0, 1, 3, 3]
        );
        // Representative points: a cell's centre at rest; a segment's middle on the nominal.
        let (plant, spec) = vertical(DesignKind::Perturbation, &[10]);
        let arm = nominal_arm(&plant).unwrap();
        let (nom, _) = Nominal::new(&arm, &plant, &spec).unwrap();
        let (qc, dqc) = region_point(&grid, &nom, 5);
        assert_eq!((qc, dqc), (Vector2::new(0.75, 2.5), Vector2::zeros()));
        let (qs, dqs) = region_point(&traj, &nom, 1);
        let x = nom.state(0.75);
        assert_eq!(
            (qs, dqs),
            (Vector2::new(x[0], x[1]), Vector2::new(x[2], x[3]))
        );
        assert!(dqs.amax() > 0.1);
    }

    /// The vertical arm from (0.5, 0.3) to (1.4, -0.6) rad in 2 s, as the shipped configs.
    pub(crate) fn vertical(kind: DesignKind, periods_ms: &[u64]) -> (PlantConfig, DesignSpec) {
        let plant = PlantConfig::preset_defaults(Preset::ArmVertical, vec![0.5, 0.3, 0.0, 0.0]);
        let spec = DesignSpec {
            kind,
            table: PathBuf::from("unused.rctl"),
            periods_ns: periods_ms.iter().map(|p| p * 1_000_000).collect(),
            substeps: 10,
            coulomb_feedforward: true,
            tracker: Weights {
                q: vec![1e4, 1e4, 10.0, 10.0],
                r: vec![1.0, 1.0],
                h: vec![1e4, 1e4, 10.0, 10.0],
            },
            perturbation: None,
            lqg: None,
            trajectory: TrajectorySpec::Quintic {
                start: vec![0.5, 0.3, 0.0, 0.0],
                end: vec![1.4, -0.6, 0.0, 0.0],
                duration_s: 2.0,
            },
            soft_contact: None,
        };
        (plant, spec)
    }

    fn grid_regions() -> DesignKind {
        DesignKind::GravityRegions(RegionSpec {
            regions: Regions::Grid {
                cells: [4, 4],
                q_min_rad: [0.4, -0.8],
                q_max_rad: [1.5, 0.4],
            },
            gains: RegionGains::Steady,
        })
    }

    /// Closed loop on the nonlinear arm (Coulomb friction, lock-step RK4 with 10 sub-steps),
    /// the table's law clamped to the bounds: (max |q - q_ref| per joint, final error, max |u|).
    fn run(plant: &PlantConfig, t: &GainTable, period_ms: u64, open_loop: bool) -> [[f64; 2]; 3] {
        let arm = nominal_arm(plant).unwrap();
        let p = t.period(period_ms * 1_000_000).unwrap();
        let b = plant.preset.input_bounds();
        let mut x = Vector4::from_column_slice(p.x_ref_at(0, 4));
        let (mut worst, mut last, mut umax) = ([0.0f64; 2], [0.0; 2], [0.0f64; 2]);
        for k in 0..p.horizon as usize {
            let kk = Gain::from_row_slice(p.gain_at(k, 4, 2));
            let xr = Vector4::from_column_slice(p.x_ref_at(k, 4));
            let mut u = Vector2::from_column_slice(p.u_ff_at(k, 2));
            if !open_loop {
                u -= kk * (x - xr);
            }
            for j in 0..2 {
                u[j] = u[j].clamp(-b[j], b[j]);
                umax[j] = umax[j].max(u[j].abs());
            }
            x = rk4_substeps(&arm, 0.0, &x, &u, p.period_s(), 10);
            let xr1 = p.x_ref_at(k + 1, 4);
            for j in 0..2 {
                last[j] = x[j] - xr1[j];
                worst[j] = worst[j].max(last[j].abs());
            }
        }
        [worst, last, umax]
    }

    #[test]
    fn both_designs_keep_the_nonlinear_vertical_arm_on_the_trajectory_and_open_loop_does_not() {
        for (name, kind) in [
            ("perturbation", DesignKind::Perturbation),
            ("gravity grid", grid_regions()),
            (
                "gravity segments",
                DesignKind::GravityRegions(RegionSpec {
                    regions: Regions::Trajectory { count: 8 },
                    gains: RegionGains::FiniteHorizon,
                }),
            ),
        ] {
            let (plant, spec) = vertical(kind, &[10, 20]);
            let t = design(&plant, &spec).unwrap();
            assert_eq!(t.header.t_final_ns, 2_000_000_000);
            for period in [10, 20] {
                let [worst, last, umax] = run(&plant, &t, period, false);
                let [open, _, _] = run(&plant, &t, period, true);
                eprintln!(
                    "{name} {period} ms: max |q - q_ref| {worst:?} rad, final {last:?} rad, max |u| {umax:?} N m; open loop max {open:?} rad"
                );
                assert!(
                    worst[0] < 2e-3 && worst[1] < 2e-3,
                    "{name} {period} ms: {worst:?}"
                );
                assert!(open[0].max(open[1]) > 10.0 * worst[0].max(worst[1]));
            }
        }
    }

    #[test]
    fn perturbation_gains_equal_an_independent_recursion_for_a_constant_nominal() {
        // At rest at q, the nominal is constant: (17) is constant, and the table's gains must be
        // those of the textbook recursion on the exact (Van Loan) discretization of (17) as
        // assembled from the report's terms, with S_N = H.
        let (plant, mut spec) = vertical(DesignKind::Perturbation, &[10]);
        spec.trajectory = TrajectorySpec::Quintic {
            start: vec![0.9, -0.2, 0.0, 0.0],
            end: vec![0.9, -0.2, 0.0, 0.0],
            duration_s: 0.5,
        };
        let t = design(&plant, &spec).unwrap();
        let p = t.period(10_000_000).unwrap();
        assert_eq!(p.horizon, 50);
        let arm = nominal_arm(&plant).unwrap();
        let q = Vector2::new(0.9, -0.2);
        let (a, b) = perturbation_model(&arm, &q, &Vector2::zeros(), &Vector2::zeros()).unwrap();
        let (qw, rw, hw) = (
            diag4(&spec.tracker.q),
            diag2(&spec.tracker.r),
            diag4(&spec.tracker.h),
        );
        let d = dlq::discretize_lti(&a, &b, &qw, &rw, 0.01).unwrap();
        let mut s = hw;
        let mut gains = vec![Gain::zeros(); 50];
        for k in (0..50).rev() {
            let g = d.rk + d.gamma.transpose() * s * d.gamma;
            let f = g.try_inverse().unwrap() * (d.gamma.transpose() * s * d.phi + d.mk.transpose());
            s = d.qk + d.phi.transpose() * s * d.phi - (d.phi.transpose() * s * d.gamma + d.mk) * f;
            s = (s + s.transpose()) * 0.5;
            gains[k] = f;
        }
        for (k, f) in gains.iter().enumerate() {
            let table = Gain::from_row_slice(p.gain_at(k, 4, 2));
            let e = (table - f).amax() / f.amax();
            assert!(e < 1e-7, "k = {k}: relative difference {e:e}\n{table}\n{f}");
        }
        // The feed-forward holds the arm against gravity; the reference is the rest point.
        let g = arm.gravity(0.9, -0.2);
        assert!((Vector2::from_column_slice(p.u_ff_at(7, 2)) - g).amax() < 1e-12);
        assert_eq!(p.x_ref_at(50, 4), &[0.9, -0.2, 0.0, 0.0]);
    }

    #[test]
    fn remark_1_a_ramp_leaves_a_constant_error_without_the_velocity_feedforward() {
        // The frozen model (8) at (q, q') with the region gain; the reference moves at constant
        // velocity v (a ramp of the angles). With the feed-forward of gravity only (u = 0 in
        // the coordinates u = tau - g of (8d)) the error settles to a constant; with the
        // nominal (V + E) v it is zero.
        let (_, spec) = vertical(grid_regions(), &[10]);
        let arm = smooth(&TwoLinkArm::new(ArmParams::ARM_VERTICAL));
        let (q, v) = (Vector2::new(0.9, -0.2), Vector2::new(1.0, 0.0));
        let (a, b) = gravity_cancelled_model(&arm, &q, &v).unwrap();
        let d = dlq::discretize_lti(
            &a,
            &b,
            &diag4(&spec.tracker.q),
            &diag2(&spec.tracker.r),
            0.01,
        )
        .unwrap();
        let (k_gain, _) = dlq::regulator_steady(&d).unwrap();
        let ramp_error = |u_ff: Vector2<f64>| {
            let mut x = Vector4::new(0.0, 0.0, v[0], v[1]);
            let mut errs = Vec::new();
            for k in 0..600 {
                let t = k as f64 * 0.01;
                let xr = Vector4::new(v[0] * t, v[1] * t, v[0], v[1]);
                let u = u_ff - k_gain * (x - xr);
                x = d.phi * x + d.gamma * u;
                let t1 = t + 0.01;
                errs.push(Vector2::new(x[0] - v[0] * t1, x[1] - v[1] * t1));
            }
            (errs[399], errs[599])
        };
        let (e400, e600) = ramp_error(Vector2::zeros());
        let full = (viscous(&arm) + coriolis_matrix(&arm, &q, &v)) * v;
        let (f400, f600) = ramp_error(full);
        eprintln!(
            "Remark 1, ramp of {v:?} rad/s: gravity-only feed-forward error {e600:?} rad; with (V + E) q' feed-forward {f600:?} rad"
        );
        // Constant (settled) and non-zero without; zero with.
        assert!(
            (e600 - e400).amax() < 1e-12 && e600.amax() > 1e-5,
            "{e400} {e600}"
        );
        assert!(f600.amax() < 1e-12 && f400.amax() < 1e-12, "{f600}");
        // And a constant set point is held with no error (type 1) by the gravity-only law.
        let mut x = Vector4::new(0.01, -0.01, 0.0, 0.0);
        for _ in 0..2000 {
            x = d.phi * x - d.gamma * (k_gain * x);
        }
        assert!(x.amax() < 1e-12);
    }

    /// The quintic of `spec` sampled every `dt_s` with its inverse-dynamics torque at the middle
    /// of each row's interval (the input is held from each row on), as a trajectory file.
    fn quintic_file(
        plant: &PlantConfig,
        start: [f64; 2],
        end: [f64; 2],
        duration_s: f64,
        dt_s: f64,
        name: &str,
    ) -> PathBuf {
        let arm = nominal_arm(plant).unwrap();
        let (q0, q1) = (Vector2::from(start), Vector2::from(end));
        let n = (duration_s / dt_s).round() as usize;
        let mut traj = Trajectory {
            t_s: Vec::new(),
            x: Vec::new(),
            u: Vec::new(),
            meta: TrajectoryMeta::for_preset(plant.preset, crate::spec::dynamics_hash(plant)),
        };
        for i in 0..=n {
            let t = (i as f64 * dt_s).min(duration_s);
            let (q, dq, _) = quintic(&q0, &q1, duration_s, t);
            let (qm, dqm, ddqm) = quintic(&q0, &q1, duration_s, t + 0.5 * dt_s);
            let u = if i < n {
                inverse_dynamics(&arm, &qm, &dqm, &ddqm, true)
            } else {
                arm.gravity(q1[0], q1[1])
            };
            traj.t_s.push(t);
            traj.x.push(vec![q[0], q[1], dq[0], dq[1]]);
            traj.u.push(vec![u[0], u[1]]);
        }
        let dir = std::env::temp_dir().join(format!("robotctl-armdesign-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        traj.write_file(&path).unwrap();
        path
    }

    fn ibm_lqg() -> (PlantConfig, DesignSpec) {
        let plant = PlantConfig::preset_defaults(Preset::Ibm7535, vec![0.0; 4]);
        let spec = DesignSpec {
            kind: DesignKind::Lqg,
            table: PathBuf::from("unused.rctl"),
            periods_ns: vec![70_000_000],
            substeps: 10,
            coulomb_feedforward: true,
            tracker: Weights {
                q: vec![10.0, 1.0, 0.1, 0.1],
                r: vec![0.1, 0.1],
                h: vec![100.0, 10.0, 1.0, 1.0],
            },
            perturbation: None,
            lqg: Some(LqgSpec {
                angles_only: false,
                sigma0: vec![0.01, 0.01, 0.09, 0.09],
                xi: vec![1.645e-3, 3.941e-3, 2.24e-2, 2.401e-1],
                theta: vec![1e-4; 4],
                plan_bounds: vec![20.0, 7.2],
            }),
            trajectory: TrajectorySpec::Quintic {
                start: vec![0.0; 4],
                end: vec![2.5, 0.0, 0.0, 0.0],
                duration_s: 2.52,
            },
            soft_contact: None,
        };
        (plant, spec)
    }

    #[test]
    fn the_lqg_design_reads_a_trajectory_file_with_its_input_and_matches_the_quintic() {
        let (plant, spec) = ibm_lqg();
        let from_quintic = design(&plant, &spec).unwrap();
        let file = quintic_file(&plant, [0.0, 0.0], [2.5, 0.0], 2.52, 1e-3, "ibm-2.52.csv");
        let mut fspec = spec.clone();
        fspec.trajectory = TrajectorySpec::File(file.clone());
        let from_file = design(&plant, &fspec).unwrap();
        assert_eq!(from_file.header.t_final_ns, 2_520_000_000);
        let (a, b) = (&from_quintic.periods[0], &from_file.periods[0]);
        assert_eq!(a.horizon, b.horizon);
        let diff = |x: &[f64], y: &[f64]| {
            x.iter()
                .zip(y)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0, f64::max)
                / x.iter().map(|v| v.abs()).fold(0.0, f64::max)
        };
        // u0: the file's 1-ms steps averaged exactly vs Simpson's rule on the torque; x0 is the
        // re-simulated response to u0 in both (consistent with the input).
        let (du, dx, dk) = (
            diff(&a.u_ff, &b.u_ff),
            diff(&a.x_ref, &b.x_ref),
            diff(&a.gain, &b.gain),
        );
        eprintln!("LQG from file vs quintic: relative differences u0 {du:e}, x0 {dx:e}, G {dk:e}");
        assert!(du < 1e-5 && dx < 1e-5 && dk < 1e-4, "{du:e} {dx:e} {dk:e}");
        // x0 is the response to u0 from the file's first state, not the file's states: on the
        // model it reproduces itself.
        let arm = nominal_arm(&plant).unwrap();
        let mut x = Vector4::from_column_slice(b.x_ref_at(0, 4));
        for k in 0..b.horizon as usize {
            let u = Vector2::from_column_slice(b.u_ff_at(k, 2));
            for _ in 0..20 {
                x = rk4_substeps(&arm, 0.0, &x, &u, 0.07 / 20.0, 20);
            }
            let want = Vector4::from_column_slice(b.x_ref_at(k + 1, 4));
            assert!((x - want).amax() < 1e-12, "k = {k}: {x} vs {want}");
        }
        // The design hash covers the file's contents.
        let h0 = crate::spec::design_hash(&plant, &fspec).unwrap();
        let other = quintic_file(&plant, [0.0, 0.0], [2.5, 0.0], 2.52, 2e-3, "ibm-2.52.csv");
        assert_eq!(other, file);
        assert_ne!(h0, crate::spec::design_hash(&plant, &fspec).unwrap());
    }

    #[test]
    fn a_file_off_the_grid_is_held_at_its_final_rest_or_refused() {
        let (plant, mut spec) = ibm_lqg();
        // 2.5 s is not a multiple of 70 ms: the file ends at rest, so it is held until 2.52 s.
        let file = quintic_file(&plant, [0.0, 0.0], [2.5, 0.0], 2.5, 1e-3, "ibm-2.5.csv");
        spec.trajectory = TrajectorySpec::File(file.clone());
        let t = design(&plant, &spec).unwrap();
        let p = &t.periods[0];
        assert_eq!((t.header.t_final_ns, p.horizon), (2_520_000_000, 36));
        let end = p.x_ref_at(36, 4);
        assert!(
            (end[0] - 2.5).abs() < 1e-3 && end[1].abs() < 1e-3,
            "{end:?}"
        );
        // The last interval [2.45, 2.52] s: 50 ms of the file's input, 20 ms of the hold (0 on
        // the horizontal arm).
        let arm = nominal_arm(&plant).unwrap();
        let (nom, _) = Nominal::new(&arm, &plant, &spec).unwrap();
        let mut want = Vector2::zeros();
        for i in 0..50 {
            want += nom.input(2.45 + (i as f64 + 0.5) * 1e-3) * 1e-3;
        }
        let got = Vector2::from_column_slice(p.u_ff_at(35, 2));
        assert!(
            (got - want / 0.07).amax() < 1e-9,
            "{got} vs {}",
            want / 0.07
        );
        // A file that stops mid-motion off the grid is refused, naming the file and the periods.
        let cut = quintic_file(&plant, [0.0, 0.0], [2.5, 0.0], 2.52, 1e-3, "ibm-cut.csv");
        let text = std::fs::read_to_string(&cut).unwrap();
        let kept: Vec<&str> = text
            .lines()
            .take_while(|l| {
                l.split(',')
                    .next()
                    .and_then(|t| t.parse::<f64>().ok())
                    .is_none_or(|t| t <= 1.3)
            })
            .collect();
        std::fs::write(&cut, kept.join("\n") + "\n").unwrap();
        spec.trajectory = TrajectorySpec::File(cut.clone());
        let e = design(&plant, &spec).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, DesignError::FileOffGrid { .. }), "{msg}");
        assert!(
            msg.contains("ibm-cut.csv") && msg.contains("70 ms"),
            "{msg}"
        );
    }

    #[test]
    fn the_arm_designs_read_a_trajectory_file_and_keep_the_arm_on_it() {
        for kind in [DesignKind::Perturbation, grid_regions()] {
            let (plant, spec) = vertical(kind, &[10]);
            let from_quintic = design(&plant, &spec).unwrap();
            let file = quintic_file(&plant, [0.5, 0.3], [1.4, -0.6], 2.0, 1e-3, "vertical.csv");
            let mut fspec = spec.clone();
            fspec.trajectory = TrajectorySpec::File(file);
            let from_file = design(&plant, &fspec).unwrap();
            let (a, b) = (&from_quintic.periods[0], &from_file.periods[0]);
            let max_diff = |x: &[f64], y: &[f64]| {
                x.iter()
                    .zip(y)
                    .map(|(p, q)| (p - q).abs())
                    .fold(0.0, f64::max)
            };
            // x_ref: the file's states (its own samples); u_ff: its input's exact means, which
            // differ from Simpson's rule on the quintic only where a joint starts or stops:
            // Simpson weighs the Coulomb torque sign(0) = 0 at a rest end by 1/6, the file's
            // steps switch it on after 1 ms (c2 / 6 = 0.025 N m).
            assert!(max_diff(&a.x_ref, &b.x_ref) < 1e-9);
            let du = max_diff(&a.u_ff, &b.u_ff);
            assert!(du < 0.026, "{du}");
            let [worst, _, _] = run(&plant, &from_file, 10, false);
            assert!(worst[0] < 2e-3 && worst[1] < 2e-3, "{worst:?}");
        }
    }

    fn shipped(name: &str) -> (PathBuf, String) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs")
            .join(name);
        let text = std::fs::read_to_string(&path).unwrap();
        (path, text)
    }

    #[test]
    fn the_shipped_configs_validate_and_design_as_their_comments_say() {
        let (path, text) = shipped("arm-vertical-gravity-regions.toml");
        let cfg = crate::testing::parse_pair(&path, &text).unwrap();
        let spec = cfg.design.clone().unwrap();
        let DesignKind::GravityRegions(regions) = spec.kind else {
            panic!("{:?}", spec.kind)
        };
        let t = crate::spec::design(&cfg.plant, &spec, |_, _| {}).unwrap();
        let p = t.period(10_000_000).unwrap();
        let arm = nominal_arm(&cfg.plant).unwrap();
        let (nom, _) = Nominal::new(&arm, &cfg.plant, &spec).unwrap();
        let mut cells: Vec<usize> = (0..=p.horizon as usize)
            .map(|k| {
                let x = p.x_ref_at(k, 4);
                region_of(&regions.regions, 2.0, k, 0.0, &Vector2::new(x[0], x[1])).unwrap()
            })
            .collect();
        cells.dedup();
        let distinct: std::collections::BTreeSet<_> = cells.iter().collect();
        assert_eq!(distinct.len(), 7, "cells {cells:?}");
        let diag = |p: &PeriodTable| {
            p.gain
                .chunks(8)
                .fold([f64::INFINITY, 0.0, f64::INFINITY, 0.0], |a, k| {
                    [
                        a[0].min(k[0]),
                        a[1].max(k[0]),
                        a[2].min(k[5]),
                        a[3].max(k[5]),
                    ]
                })
        };
        let g = diag(p);
        eprintln!(
            "gravity regions: K11 in [{}, {}], K22 in [{}, {}] N m/rad",
            g[0], g[1], g[2], g[3]
        );
        assert!(
            g[0] > 85.0 && g[1] < 95.0 && g[2] > 35.0 && g[3] < 50.0,
            "{g:?}"
        );
        // The largest nominal torque, as the comments say.
        let umax = (0..p.horizon as usize).fold([0.0f64; 2], |a, k| {
            let u = p.u_ff_at(k, 2);
            [a[0].max(u[0].abs()), a[1].max(u[1].abs())]
        });
        assert!(
            (umax[0] - 14.4).abs() < 0.1 && (umax[1] - 1.7).abs() < 0.1,
            "{umax:?}"
        );
        assert!((nom.input(0.0) - arm.gravity(0.5, 0.3)).amax() < 1e-12);

        let (path, text) = shipped("arm-vertical-perturbation.toml");
        let cfg = crate::testing::parse_pair(&path, &text).unwrap();
        let spec = cfg.design.clone().unwrap();
        assert_eq!(spec.kind, DesignKind::Perturbation);
        let t = crate::spec::design(&cfg.plant, &spec, |_, _| {}).unwrap();
        let p = t.period(10_000_000).unwrap();
        let g = diag(p);
        let n = p.horizon as usize;
        let early = diag(&PeriodTable {
            gain: p.gain[..8 * (n - 20)].to_vec(),
            ..p.clone()
        });
        eprintln!(
            "perturbation: K11 in [{}, {}], K22 in [{}, {}] N m/rad; before the last 0.2 s {early:?}",
            g[0], g[1], g[2], g[3]
        );
        assert!(
            early[0] > 95.0 && early[1] < 120.0 && early[2] > 38.0 && early[3] < 50.0,
            "{early:?}"
        );
        assert!(g[1] < 320.0, "{g:?}");
    }

    #[test]
    fn design_regions_fields_are_validated_by_name() {
        let (path, text) = shipped("arm-vertical-gravity-regions.toml");
        let bad = |from: &str, to: &str| {
            let t = text.replace(from, to);
            assert_ne!(t, text, "{from}");
            crate::testing::parse_pair(&path, &t)
                .unwrap_err()
                .to_string()
        };
        let e = bad("cells = [4, 4]", "cells = [0, 4]");
        assert!(e.contains("design.regions.cells[0]"), "{e}");
        let e = bad("q_max_rad = [1.5, 0.4]", "q_max_rad = [1.5, -0.8]");
        assert!(e.contains("design.regions.q_max_rad[1]"), "{e}");
        let e = bad("cells = [4, 4]", "cells = [4, 4, 4]");
        assert!(e.contains("design.regions.cells"), "{e}");
        let e = bad(
            "\ngains = \"steady\"\n",
            "\ngains = \"steady\"\nspeed = 1\n",
        );
        assert!(e.contains("speed"), "{e}");
        let e = bad(
            "[design.regions]\nkind = \"grid\"",
            "[design.regions]\nkind = \"cubes\"",
        );
        assert!(e.contains("cubes"), "{e}");
        let e = bad("kind = \"gravity_regions\"", "kind = \"tracker\"");
        assert!(e.contains("design.kind"), "{e}");
        let e = bad("kind = \"gravity_regions\"", "kind = \"perturbation\"");
        assert!(
            e.contains("design.regions") && e.contains("gravity_regions"),
            "{e}"
        );
        let e = bad(
            "\ngains = \"steady\"\n",
            "\ngains = \"steady\"\n[design.perturbation]\nq = [1.0, 1.0, 1.0, 1.0]\nr = [1.0, 1.0]\nh = [1.0, 1.0, 1.0, 1.0]\n",
        );
        assert!(e.contains("design.perturbation"), "{e}");
        let (ppath, ptext) = shipped("arm-vertical-perturbation.toml");
        let t = format!(
            "{ptext}\n[design.perturbation]\nq = [1.0, 1.0, 1.0, 1.0]\nr = [1.0, 1.0]\nh = [1.0, 1.0, 1.0, 1.0]\n"
        );
        let e = crate::testing::parse_pair(&ppath, &t)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("design.perturbation") && e.contains("top-level"),
            "{e}"
        );
        // The grid must hold the reference: a grid that misses the end is refused at design.
        let t = text.replace("q_max_rad = [1.5, 0.4]", "q_max_rad = [1.3, 0.4]");
        let cfg = crate::testing::parse_pair(&path, &t).unwrap();
        let e =
            crate::spec::design(&cfg.plant, cfg.design.as_ref().unwrap(), |_, _| {}).unwrap_err();
        assert!(matches!(e, DesignError::OutsideRegions { .. }), "{e}");
    }

    fn design(plant: &PlantConfig, spec: &DesignSpec) -> Result<GainTable, DesignError> {
        crate::spec::design(plant, spec, |_, _| {})
    }
}
