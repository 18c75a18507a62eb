//! Soft positioning against the barrier with a force sensor (`[design] kind = "soft_contact"`):
//! the NASA report's linear motor, two masses and a spring (Shieh & McInnis 1987, eqs
//! (52)-(53), Figs. 1-2, "Project Description"), moved from rest into contact with the barrier
//! at `x2 = d` and holding a small preload against it.
//!
//! # The model
//!
//! With `b = k_t / R`, (52a)-(52b) and (53a)-(53b) give, for the state `x = [x1, x2, x1', x2']`
//! and the motor voltage `v_a`,
//!
//! `m1 x1'' = b v_a - (c + b k_b) x1' - k (x1 - x2)`, `m2 x2'' = k (x1 - x2) - c x2'`
//!
//! before contact ((52b), `x2 < d`), and in contact with the spring-damper barrier of the plant
//! (`k_c`, `c_c`) `m2 x2''` gains `- k_c (x2 - d) - c_c x2'`. The sensors (the plant's
//! `outputs = "sensors"`): the encoder `x1` and the force sensor `k (x1 - x2)`.
//!
//! # The design, per period `T`
//!
//! 1. The free-motion model discretized exactly (`Phi`, `Gamma`, (19a)/(47)).
//! 2. The LQ weights by optimal pole placement ([`crate::place`], section 4): the prescribed
//!    continuous poles `s_i` of `poles_per_s` become `z_i = exp(s_i T)`, and `place` returns
//!    `Q >= 0`, `P` and `F` with `F` the LQ gain of `(Q, R)` ((23b)) and `eig(Phi - Gamma F) =
//!    {z_i}`. The gain is constant (a time-invariant model): `K_k = F` for every interval and
//!    the hold gain.
//! 3. The one-step predictor ([`crate::kalman`], [25]-[27]) in steady state, with the system
//!    noise `Xi` (`xi`, a design intensity: it stands for the unmodelled forces too) and the
//!    measurement covariance `Theta` (`theta`): for `measure = "encoder+force"` both sensors,
//!    `C = [[1, 0, 0, 0], [k, -k, 0, 0]]`; for `measure = "encoder"` the encoder only
//!    (`C = [1, 0, 0, 0]`): the table then still reads both outputs, with a zero force column of
//!    `H_k`, so the force sensor enters neither the estimate nor the feedback.
//! 4. The reference (the approach motion): `x2_r(t)` is the rest-to-rest polynomial of degree 9,
//!    `x2_0 + D s(t / t_f)`, `s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9`,
//!    whose first four derivatives vanish at both ends; `x2` is a flat output of (52), so
//!    `x1_r = x2_r + (m2 x2_r'' + c x2_r')/k` and the voltage
//!    `v_a = (m1 x1_r'' + (c + b k_b) x1_r' + k (x1_r - x2_r)) / b` follow, continuous and zero
//!    at both ends (four derivatives are what `v_a` needs). `u_ff,k` is the mean of `v_a` over
//!    interval `k` (composite Simpson), and `x_ref,k` the discrete model's response to it from
//!    rest (an exact input-state pair of the model the predictor uses, as in [`crate::lqg`]).
//!    It must stay within `PLAN_FRACTION` of the voltage bound (room for the feedback).
//! 5. The end point. The motion ends at rest at `x2 = d + delta`, just beyond the barrier, so
//!    that contact is made and the position loop alone holds a static contact force `F_end`.
//!    At rest in contact the spring carries the barrier's reaction, `k (x1 - x2) = k_c (x2 - d) =
//!    F` and `b u = F`, and the law `u = -K (x - x_ref)` with `x_ref = [d + delta, d + delta,
//!    0, 0]` on the exact state gives `F = S delta` with the static stiffness of the contact
//!    under the position loop `S = (K1 + K2) / (1/b + K1/k + (K1 + K2)/k_c)` (N/m; `1/k_c = 0`
//!    for the impulsive barrier, [`static_stiffness_npm`]). The law acts on the predictor's
//!    estimate, though, and in contact the predictor (on the free-motion model) is biased, so the
//!    design takes `S` from the steady state of the whole loop in contact (plant, predictor,
//!    law: [`contact_stiffness_npm`]; 587 N/m for the shipped position-only design against 474
//!    N/m on the exact state, 423 N/m with the force sensor). Without a force sensor the preload
//!    can only come from there:
//!    `F_end = preload_n` (position only). With the force sensor the reference ends closer to
//!    the barrier, `F_end = approach_force_n` (below the preload, above the contact threshold so
//!    that contact is detected), and the outer force loop ([`crate::force`]) establishes the
//!    preload at rest: the barrier is met later in the motion, more slowly. This is the one
//!    difference between the two designs' motions (same start, duration, profile and poles).
//! 6. The force loop's integral gain (force design): quasi-statically `F = S (delta + c)`, so
//!    `c' = g (F_pre - F)` closes a first-order loop of time constant `1 / (g S)`:
//!    `g = 1 / (S tau_F)` with `tau_F = force_time_constant`.
//! 7. Checks in contact: the free-motion compensator (the predictor still runs on the
//!    free-motion model) on the in-contact plant, with the force loop for the force design, is
//!    linear in the deviations; its eigenvalues must be inside the unit circle (spring-damper
//!    barrier; the impulsive barrier is not checked). And along the approach the reference's own
//!    spring force `k (x1_r - x2_r)` must stay below the contact threshold, or free motion would
//!    be taken for contact.

use crate::assemble::assemble_table;
use crate::dlq;
use crate::error::DesignError;
use crate::kalman;
use crate::place::{self, C64};
use crate::spec::DesignSpec;
use crate::trajectory::common_final_time_ns;
use gain_table::{EstimatorTable, GainTable, PeriodTable};
use nalgebra::{DMatrix, Matrix1, Matrix1x4, Matrix2, Matrix4, Matrix4x2, SMatrix, Vector4};
use plant_model::config::PlantConfig;
use plant_model::linear_motor::{Contact, MotorParams};

pub use crate::error::SoftContactError;
pub use crate::spec::soft_contact::{
    ForceLoopSpec, Measure, NOISE_MARGIN, RawSoftContact, SoftContactSpec,
};

/// The designed feed-forward stays within this fraction of the voltage bound.
pub const PLAN_FRACTION: f64 = 0.8;

/// Composite Simpson intervals per sampling interval for `u_ff`.
const SIMPSON_INTERVALS: usize = 20;

/// The motor's parameters as the plant runs them (its configured contact).
pub fn motor_params(plant: &PlantConfig) -> MotorParams {
    MotorParams {
        contact: plant.contact.unwrap_or(MotorParams::BENCH.contact),
        ..MotorParams::BENCH
    }
}

/// The free-motion model (52a)-(52b), (53): `(A, B)`.
pub fn free_model(p: &MotorParams) -> (Matrix4<f64>, Vector4<f64>) {
    let b = p.kt_npa / p.r_ohm;
    let a = Matrix4::new(
        0.0,
        0.0,
        1.0,
        0.0,
        0.0,
        0.0,
        0.0,
        1.0,
        -p.k_npm / p.m1_kg,
        p.k_npm / p.m1_kg,
        -(p.c_nspm + b * p.kb_vspm) / p.m1_kg,
        0.0,
        p.k_npm / p.m2_kg,
        -p.k_npm / p.m2_kg,
        0.0,
        -p.c_nspm / p.m2_kg,
    );
    (a, Vector4::new(0.0, 0.0, b / p.m1_kg, 0.0))
}

/// The in-contact model (spring-damper barrier), in deviations from an equilibrium; `None` for
/// the impulsive barrier.
pub fn contact_model(p: &MotorParams) -> Option<Matrix4<f64>> {
    let Contact::SpringDamper {
        stiffness_npm,
        damping_nspm,
    } = p.contact
    else {
        return None;
    };
    let (mut a, _) = free_model(p);
    a[(3, 1)] -= stiffness_npm / p.m2_kg;
    a[(3, 3)] -= damping_nspm / p.m2_kg;
    Some(a)
}

/// The sensors: encoder `x1`, force sensor `k (x1 - x2)`.
pub fn sensors(p: &MotorParams) -> SMatrix<f64, 2, 4> {
    SMatrix::<f64, 2, 4>::new(1.0, 0.0, 0.0, 0.0, p.k_npm, -p.k_npm, 0.0, 0.0)
}

/// The static stiffness `S` (N/m) of the contact under the position loop `u = -K (x - x_ref)`:
/// the static contact force per metre of reference beyond the barrier (module doc, step 5).
pub fn static_stiffness_npm(p: &MotorParams, k: &Matrix1x4<f64>) -> f64 {
    let b = p.kt_npa / p.r_ohm;
    let inv_kc = match p.contact {
        Contact::SpringDamper { stiffness_npm, .. } => 1.0 / stiffness_npm,
        Contact::Impulsive { .. } => 0.0,
    };
    let (k1, k2) = (k[0], k[1]);
    (k1 + k2) / (1.0 / b + k1 / p.k_npm + (k1 + k2) * inv_kc)
}

/// The rest-to-rest profile of degree 9 and its first four derivatives at `tau` in [0, 1].
fn profile(tau: f64) -> [f64; 5] {
    // s = 126 t^5 - 420 t^6 + 540 t^7 - 315 t^8 + 70 t^9.
    const C: [f64; 10] = [0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0];
    let t = tau.clamp(0.0, 1.0);
    let mut out = [0.0; 5];
    for (d, o) in out.iter_mut().enumerate() {
        let mut acc = 0.0;
        for (n, c) in C.iter().enumerate().skip(d) {
            let mut f = *c;
            for j in 0..d {
                f *= (n - j) as f64;
            }
            acc += f * t.powi((n - d) as i32);
        }
        *o = acc;
    }
    out
}

/// The flat reference at time `t`: `(x_r, v_a)` for `x2_r = x2_0 + D s(t / t_f)`.
fn flat_reference(p: &MotorParams, x2_0: f64, dist: f64, t_f: f64, t: f64) -> (Vector4<f64>, f64) {
    let s = profile(t / t_f);
    let d = |i: usize| dist * s[i] / t_f.powi(i as i32);
    let (x2, v2, a2, j2, s2) = (x2_0 + d(0), d(1), d(2), d(3), d(4));
    let k = p.k_npm;
    let x1 = x2 + (p.m2_kg * a2 + p.c_nspm * v2) / k;
    let v1 = v2 + (p.m2_kg * j2 + p.c_nspm * a2) / k;
    let a1 = a2 + (p.m2_kg * s2 + p.c_nspm * j2) / k;
    let b = p.kt_npa / p.r_ohm;
    let va = (p.m1_kg * a1 + (p.c_nspm + b * p.kb_vspm) * v1 + k * (x1 - x2)) / b;
    (Vector4::new(x1, x2, v1, v2), va)
}

/// One period's design.
pub struct PeriodDesign {
    pub phi: Matrix4<f64>,
    pub gamma: Vector4<f64>,
    pub gain: Matrix1x4<f64>,
    /// `eig(Phi - Gamma F)` as placed.
    pub achieved: Vec<C64>,
    /// The predictor gain, 4 x 2 (zero force column for the encoder-only design).
    pub h: Matrix4x2<f64>,
    pub c: SMatrix<f64, 2, 4>,
    pub x_ref: Vec<Vector4<f64>>,
    pub u_ff: Vec<f64>,
    /// The end point beyond the barrier (m).
    pub delta_m: f64,
    pub stiffness_npm: f64,
    /// The largest closed-loop `|z|` in contact (spring-damper barrier).
    pub in_contact_abs: Option<f64>,
}

fn spectral_radius(m: DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// The design of one period (module doc, steps 1-7).
pub fn design_period(
    plant: &PlantConfig,
    sc: &SoftContactSpec,
    r: f64,
    period_ns: u64,
    t_final_ns: u64,
) -> Result<PeriodDesign, DesignError> {
    let p = motor_params(plant);
    let t_s = period_ns as f64 * 1e-9;
    let period_ms = t_s * 1e3;
    let (a, b) = free_model(&p);
    let d = dlq::discretize_lti(&a, &b, &Matrix4::zeros(), &Matrix1::new(1.0), t_s)?;
    let (phi, gamma) = (d.phi, Vector4::from_column_slice(d.gamma.as_slice()));

    // 2. Optimal pole placement.
    let z: Vec<C64> = sc.poles_per_s.iter().map(|s| (s * t_s).exp()).collect();
    let placed = place::place(
        &DMatrix::from_fn(4, 4, |i, j| phi[(i, j)]),
        &DMatrix::from_fn(4, 1, |i, _| gamma[i]),
        &DMatrix::from_element(1, 1, r),
        &z,
    )
    .map_err(|error| SoftContactError::Place {
        period_ms,
        poles: place::Poles(z.clone()),
        error,
    })?;
    let gain = Matrix1x4::from_fn(|_, j| placed.f[(0, j)]);

    // 3. The steady one-step predictor.
    let c = sensors(&p);
    let xi_k = kalman::noise_integral_lti(&a, &Matrix4::from_diagonal(&sc.xi.into()), t_s)?;
    let h = match sc.measure {
        Measure::EncoderForce => {
            let theta = Matrix2::from_diagonal(&sc.theta.into());
            kalman::predictor_steady(&phi, &c, &xi_k, &theta)?.0
        }
        Measure::Encoder => {
            let c1 = c.fixed_rows::<1>(0).into_owned();
            let (h1, _) = kalman::predictor_steady(&phi, &c1, &xi_k, &Matrix1::new(sc.theta[0]))?;
            let mut h = Matrix4x2::zeros();
            h.set_column(0, &h1.column(0));
            h
        }
    };
    let est = phi - h * c;
    let abs = spectral_radius(DMatrix::from_fn(4, 4, |i, j| est[(i, j)]));
    if abs >= 1.0 {
        return Err(SoftContactError::PredictorUnstable { period_ms, abs }.into());
    }
    let compensator = Compensator {
        phi,
        gamma,
        gain,
        h,
        c,
        t_s,
    };
    let stiffness_npm = contact_stiffness_npm(&p, &compensator)?;
    if !(gain[0] + gain[1] > 0.0 && stiffness_npm > 0.0) {
        return Err(SoftContactError::NoStiffness {
            period_ms,
            sum: gain[0] + gain[1],
        }
        .into());
    }

    // 4.-5. The reference to d + delta.
    let f_end = sc.force_loop.map_or(sc.preload_n, |f| f.approach_force_n);
    let delta_m = f_end / stiffness_npm;
    let dist = p.barrier_m + delta_m - sc.start_m;
    let n_int = (t_final_ns / period_ns) as usize;
    let t_f = sc.duration_s.min(t_final_ns as f64 * 1e-9);
    let h_sub = t_s / SIMPSON_INTERVALS as f64;
    let mut x = Vector4::new(sc.start_m, sc.start_m, 0.0, 0.0);
    let mut x_ref = Vec::with_capacity(n_int + 1);
    let mut u_ff = Vec::with_capacity(n_int);
    x_ref.push(x);
    let bound = PLAN_FRACTION * p.v_max;
    for k in 0..n_int {
        let t0 = k as f64 * t_s;
        let mut acc = 0.0;
        for j in 0..=SIMPSON_INTERVALS {
            let w = if j == 0 || j == SIMPSON_INTERVALS {
                1.0
            } else if j % 2 == 1 {
                4.0
            } else {
                2.0
            };
            acc += w * flat_reference(&p, sc.start_m, dist, t_f, t0 + j as f64 * h_sub).1;
        }
        let u = acc * h_sub / 3.0 / t_s;
        if u.abs() > bound {
            return Err(DesignError::BeyondBounds {
                period_ms,
                k,
                input: 1,
                value: u,
                bound,
            });
        }
        x = phi * x + gamma * u;
        x_ref.push(x);
        u_ff.push(u);
    }

    if let Some(f) = sc.force_loop {
        let needed_m = (sc.preload_n - f.approach_force_n) / stiffness_npm;
        if f.max_correction_m < CORRECTION_ROOM * needed_m {
            return Err(SoftContactError::CorrectionBound {
                period_ms,
                max_m: f.max_correction_m,
                needed_m,
            }
            .into());
        }
    }

    // 7. In contact: plant, predictor and force loop.
    let force_gain = sc
        .force_loop
        .map(|f| force_gain_m_per_ns(stiffness_npm, f.time_constant_s));
    let in_contact_abs = match in_contact_loop(&p, &compensator, force_gain.unwrap_or(0.0))? {
        None => None,
        Some((m, _)) => {
            let m = if force_gain.is_some() {
                m
            } else {
                m.view((0, 0), (8, 8)).into_owned()
            };
            let abs = spectral_radius(m);
            if abs >= 1.0 {
                return Err(SoftContactError::InContactUnstable {
                    period_ms,
                    abs,
                    with_force: if force_gain.is_some() {
                        " and the force loop"
                    } else {
                        ""
                    },
                }
                .into());
            }
            Some(abs)
        }
    };

    Ok(PeriodDesign {
        phi,
        gamma,
        gain,
        achieved: placed.achieved,
        h,
        c,
        x_ref,
        u_ff,
        delta_m,
        stiffness_npm,
        in_contact_abs,
    })
}

/// The force loop's correction bound is at least this multiple of the correction the preload
/// needs at rest.
pub const CORRECTION_ROOM: f64 = 2.0;

/// The compensator of one period: the free-motion model, the gain, the predictor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compensator {
    pub phi: Matrix4<f64>,
    pub gamma: Vector4<f64>,
    pub gain: Matrix1x4<f64>,
    pub h: Matrix4x2<f64>,
    pub c: SMatrix<f64, 2, 4>,
    pub t_s: f64,
}

/// The loop in contact: its 9 x 9 matrix and the column of `delta` ([`in_contact_loop`]).
pub type ContactLoop = (DMatrix<f64>, DMatrix<f64>);

/// The loop in contact with the spring-damper barrier, linear in the deviations from the
/// barrier point `o = [d, d, 0, 0]` (the free-motion model is translation invariant,
/// `Phi o = o`, so the predictor is unchanged in these coordinates): the state
/// `(x_k, x_hat_k, z_{k-1})` with the plant `x+ = Phi_c x + Gamma_c u`, the predictor
/// `x_hat+ = (Phi - HC) x_hat + HC x + Gamma u` [28a], the law
/// `u = -F (x_hat - delta e - z_k e)` and the force loop `z_k = z_{k-1} + g T (F_pre - c_f x_k)`.
/// Returns the 9 x 9 matrix of the homogeneous part and the column of `delta` (with `z` the
/// ninth state: drop it for the loop without force feedback); `None` for the impulsive barrier.
pub fn in_contact_loop(
    p: &MotorParams,
    comp: &Compensator,
    force_gain_m_per_ns: f64,
) -> Result<Option<ContactLoop>, DesignError> {
    let Some(ac) = contact_model(p) else {
        return Ok(None);
    };
    let (_, b) = free_model(p);
    let dc = dlq::discretize_lti(&ac, &b, &Matrix4::zeros(), &Matrix1::new(1.0), comp.t_s)?;
    let gc = Vector4::from_column_slice(dc.gamma.as_slice());
    let (gain, gamma, h, c) = (comp.gain, comp.gamma, comp.h, comp.c);
    let cf = c.fixed_rows::<1>(1).into_owned();
    let fe = gain[0] + gain[1];
    let gt = force_gain_m_per_ns * comp.t_s;
    // u = U_x x + U_h x_hat + fe z_{k-1} + fe delta.
    let ux = -(cf * (fe * gt));
    let uh = -gain;
    let blocks = [
        (0, 0, dc.phi + gc * ux),
        (0, 4, gc * uh),
        (4, 0, h * c + gamma * ux),
        (4, 4, comp.phi - h * c + gamma * uh),
    ];
    let mut m = DMatrix::<f64>::zeros(9, 9);
    for (r0, c0, blk) in blocks {
        for i in 0..4 {
            for j in 0..4 {
                m[(r0 + i, c0 + j)] = blk[(i, j)];
            }
        }
    }
    let mut n = DMatrix::<f64>::zeros(9, 1);
    for i in 0..4 {
        m[(i, 8)] = gc[i] * fe;
        m[(4 + i, 8)] = gamma[i] * fe;
        m[(8, i)] = -gt * cf[i];
        n[(i, 0)] = gc[i] * fe;
        n[(4 + i, 0)] = gamma[i] * fe;
    }
    m[(8, 8)] = 1.0;
    Ok(Some((m, n)))
}

/// The static stiffness of the contact under the compensator (N/m): the contact force at rest
/// per metre of reference beyond the barrier (module doc, step 5), from the steady state of
/// [`in_contact_loop`] without the force loop, so the predictor's bias in contact (it runs on
/// the free-motion model) is included; for the impulsive barrier [`static_stiffness_npm`]
/// (the law on an exact state).
pub fn contact_stiffness_npm(p: &MotorParams, comp: &Compensator) -> Result<f64, DesignError> {
    let Some((m, n)) = in_contact_loop(p, comp, 0.0)? else {
        return Ok(static_stiffness_npm(p, &comp.gain));
    };
    let a = DMatrix::<f64>::identity(8, 8) - m.view((0, 0), (8, 8));
    let rhs = n.rows(0, 8).into_owned();
    let x = a.lu().solve(&rhs).ok_or_else(|| {
        DesignError::Unsupported(
            "the loop in contact has no steady state (an eigenvalue at 1)".into(),
        )
    })?;
    // At rest in contact the barrier's reaction is k_c (x2 - d) = k (x1 - x2).
    Ok(p.k_npm * (x[0] - x[1]))
}

/// `g = 1 / (S tau_F)` (module doc, step 6).
pub fn force_gain_m_per_ns(stiffness_npm: f64, time_constant_s: f64) -> f64 {
    1.0 / (stiffness_npm * time_constant_s)
}

/// The gain table of a validated soft-contact spec.
pub fn design_soft_contact(
    plant: &PlantConfig,
    spec: &DesignSpec,
    mut progress: impl FnMut(usize, usize),
) -> Result<GainTable, DesignError> {
    let sc = spec.soft_contact.as_ref().ok_or_else(|| {
        DesignError::Unsupported("a soft-contact design needs [design.soft_contact]".into())
    })?;
    let t_final_ns = common_final_time_ns(sc.duration_s, &spec.periods_ns)?;
    let flat = |m: &[f64]| m.to_vec();
    let mut periods = Vec::with_capacity(spec.periods_ns.len());
    for (done, &period_ns) in spec.periods_ns.iter().enumerate() {
        let pd = design_period(plant, sc, spec.tracker.r[0], period_ns, t_final_ns)?;
        let n = pd.u_ff.len();
        let row_major = |m: &dyn Fn(usize, usize) -> f64, r: usize, c: usize| {
            (0..r)
                .flat_map(|i| (0..c).map(move |j| (i, j)))
                .map(|(i, j)| m(i, j))
                .collect::<Vec<_>>()
        };
        let a = pd.phi - pd.h * pd.c;
        let est_a = row_major(&|i, j| a[(i, j)], 4, 4);
        let est_h = row_major(&|i, j| pd.h[(i, j)], 4, 2);
        let est_g = row_major(&|i, _| pd.gamma[i], 4, 1);
        let est_c = row_major(&|i, j| pd.c[(i, j)], 2, 4);
        let gain = flat(pd.gain.as_slice());
        periods.push(PeriodTable {
            period_ns,
            horizon: n as u32,
            gain: (0..n).flat_map(|_| gain.iter().copied()).collect(),
            u_ff: pd.u_ff.clone(),
            x_ref: pd.x_ref.iter().flat_map(|x| x.iter().copied()).collect(),
            hold_gain: gain.clone(),
            input_delay_ns: 0,
            gain_u: vec![0.0; n],
            hold_gain_u: vec![0.0; 1],
            estimator: Some(EstimatorTable {
                phi_minus_hc: (0..n).flat_map(|_| est_a.iter().copied()).collect(),
                h: (0..n).flat_map(|_| est_h.iter().copied()).collect(),
                gamma: (0..n).flat_map(|_| est_g.iter().copied()).collect(),
                gamma1: vec![0.0; n * 4],
                c: (0..n).flat_map(|_| est_c.iter().copied()).collect(),
                // Its `Xi` is a design intensity standing for unmodelled forces too, not the
                // plant's: no covariance is claimed for the estimate.
                covariance: Vec::new(),
            }),
            intervals_ns: Vec::new(),
        });
        progress(done + 1, spec.periods_ns.len());
    }
    assemble_table(plant, spec, (4, 1, 2), t_final_ns, periods)
}

/// The parameters of the outer force loop of a force design (`None` for the position-only
/// design), for the compensator of one period's schedule (its hold gain and last predictor
/// entry): the gain from the static stiffness in contact (module doc, step 6); the force sensor
/// is output 1. The runtime's force loop checks them when it is built.
pub fn force_loop(
    plant: &PlantConfig,
    sc: &SoftContactSpec,
    comp: &Compensator,
) -> Result<Option<ForceLoopParams>, DesignError> {
    let Some(f) = sc.force_loop else {
        return Ok(None);
    };
    let p = motor_params(plant);
    let stiffness = contact_stiffness_npm(&p, comp)?;
    Ok(Some(ForceLoopParams {
        output_index: 1,
        sensor_row: [
            comp.c[(1, 0)],
            comp.c[(1, 1)],
            comp.c[(1, 2)],
            comp.c[(1, 3)],
        ],
        threshold_n: f.contact_threshold_n,
        preload_n: sc.preload_n,
        gain_m_per_ns: force_gain_m_per_ns(stiffness, f.time_constant_s),
        max_correction_m: f.max_correction_m,
        period_s: comp.t_s,
        shift: [1.0, 1.0, 0.0, 0.0],
    }))
}

/// The outer force loop of a soft-contact force design, as the runtime's `ForceLoop::new` takes
/// it (on the linear motor's four states).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceLoopParams {
    /// The measured output that is the force sensor.
    pub output_index: usize,
    /// The row of the output map that gives the sensor's force from the state.
    pub sensor_row: [f64; 4],
    pub threshold_n: f64,
    pub preload_n: f64,
    pub gain_m_per_ns: f64,
    pub max_correction_m: f64,
    pub period_s: f64,
    /// The direction in state space a reference correction moves (both masses' positions).
    pub shift: [f64; 4],
}

#[cfg(test)]
mod tests;
