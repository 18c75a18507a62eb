//! The X-Y robot's designs (offline): the digital optimal tracker (27) or the perturbation
//! controller (45)-(48) about a reference trajectory, for every sampling period of a scenario,
//! all sharing the time origin and the final time (thesis tracker chapter, section 3.3).
//!
//! Pipeline: the reference `x_r(t)` (a minimum-jerk point-to-point motion or a trajectory file)
//! is time-scaled once so its final time is a multiple of every period (a reference whose final
//! time is one already, to the nanosecond, is used as it is); per period the
//! interval integrals (25), (28) are computed with RK4 sub-steps (the thesis uses 10) and the
//! backward recursions give the gains. In the gain table each interval holds
//! `K[k]`, `u_ff[k]`, `x_ref[k]` of the law `u_k = u_ff[k] - K[k] (x_k - x_ref[k])`:
//! - tracker: `K = F_k`, `x_ref = x_r(t_k)`, `u_ff = g_k - F_k x_r(t_k)` (so that the law is
//!   `u = -F_k x + g_k`, (27a));
//! - perturbation controller: the tracker's input `u_d` applied open loop with its state
//!   response `x_d` on the nominal model, plus a regulator on the deviations (47)-(48):
//!   `K = F_k` of that regulator, `x_ref = x_d(t_k)`, `u_ff = u_d(t_k)`. (47) prints
//!   `+F_k dx`; the regulator is `-F_k dx` (with `+` the loop is unstable).
//!
//! Coulomb friction of the X-Y table is compensated by feed-forward (29b)-(32):
//! `u = u' + m_k sign(x'_r(t_k)) c / b` with `m_k = 0` in an interval where the reference
//! velocity changes sign (there a piecewise-constant input cannot compensate it).
//!
//! After the final time the table's hold gain (the steady-state regulator of the same weights)
//! keeps the final reference state.
//!

use crate::assemble::assemble_table;
use crate::dlq::{self, Discretized, TrackerIntegrals};
use crate::error::DesignError;
use crate::grid::SampleGrid;
use crate::spec::{ActuatorModel, DesignKind, DesignSpec, reference};
use crate::trajectory::{Trajectory, common_final_time_ns};
use gain_table::{GainTable, PeriodTable};
use nalgebra::{Matrix2, Matrix4, SMatrix, SVector, Vector2, Vector4};
use plant_model::config::PlantConfig;
use plant_model::xy_table::XyParams;

type Mat = SMatrix<f64, 4, 4>;

/// One period's law before the Coulomb feed-forward:
/// `u_k = u_ff_k - K_k (x_k - x_ref_k) - K_u_k (u_{k-1} - u_ff_{k-1})` (`u_ff_{-1} = 0`), and
/// the hold gain's blocks.
pub(crate) struct PeriodLaw<const N: usize = 4> {
    pub gains: Vec<SMatrix<f64, 2, N>>,
    pub gains_u: Vec<Matrix2<f64>>,
    pub x_ref: Vec<SVector<f64, N>>,
    pub u_ff: Vec<Vector2<f64>>,
    pub hold: SMatrix<f64, 2, N>,
    pub hold_u: Matrix2<f64>,
}

/// The X-Y table's linear part `(A, B)` (`N = 6`: with the DC motors' currents).
type Linear<'a, const N: usize = 4> = (&'a SMatrix<f64, N, N>, &'a SMatrix<f64, N, 2>);

/// The optimal cost-to-go of a tracker from `z_0`: `z_0' S_0 z_0 - 2 v_0' z_0 + c_0`.
#[cfg(test)]
pub(crate) fn predicted_cost<const N: usize, const M: usize>(
    sol: &dlq::TrackerSolution<N, M>,
    z0: &SVector<f64, N>,
) -> f64 {
    z0.dot(&(sol.s0 * z0)) - 2.0 * sol.v0.dot(z0) + sol.cost0
}

fn not_for_xy(kind: &DesignKind) -> Option<DesignError> {
    match kind {
        DesignKind::GravityRegions(_) => Some(DesignError::Unsupported(
            "the gravity-cancellation design is for the arms".into(),
        )),
        DesignKind::SoftContact => Some(DesignError::Unsupported(
            "the soft-contact design is for the linear motor".into(),
        )),
        _ => None,
    }
}

fn perturbation_weights(spec: &DesignSpec) -> Result<&crate::spec::Weights, DesignError> {
    spec.perturbation.as_ref().ok_or_else(|| {
        DesignError::Unsupported("a perturbation design needs its regulator weights".into())
    })
}

/// The law of one period without input delay (thesis (27), (45)-(48)).
fn undelayed_law<const N: usize>(
    spec: &DesignSpec,
    (a, b): Linear<'_, N>,
    xr_at: &dyn Fn(f64) -> SVector<f64, N>,
    grid: &SampleGrid,
) -> Result<PeriodLaw<N>, DesignError> {
    let (q, r, h) = (
        diag_n::<N>(&spec.tracker.q),
        diag2(&spec.tracker.r),
        diag_n::<N>(&spec.tracker.h),
    );
    let n_int = grid.len();
    let mut intervals: Vec<(Discretized<N, 2>, TrackerIntegrals<N, 2>)> = Vec::with_capacity(n_int);
    for k in 0..n_int {
        let mut xr = |t: f64, out: &mut SVector<f64, N>| *out = xr_at(t);
        intervals.push(dlq::discretize_tv(
            |_| (*a, *b),
            &q,
            &r,
            grid.t_s(k),
            grid.length_s(k),
            spec.substeps,
            Some(&mut xr),
        )?);
    }
    let sol = dlq::tracker(&intervals, &h, &xr_at(grid.t_final_s()))?;
    let times = grid.times_s();
    // The hold after the final time is at the period: the first interval's discretization
    // where that is the period (a uniform grid), else its own.
    let hold_d = if grid.length_s(0) == grid.period_s() {
        intervals[0].0
    } else {
        dlq::discretize_tv(
            |_| (*a, *b),
            &q,
            &r,
            0.0,
            grid.period_s(),
            spec.substeps,
            None,
        )?
        .0
    };
    let zeros_u = vec![Matrix2::zeros(); n_int];
    if let Some(e) = not_for_xy(&spec.kind) {
        return Err(e);
    }
    Ok(match spec.kind {
        DesignKind::Perturbation | DesignKind::Lqg => {
            // u_d, x_d: the tracker's input applied to the nominal model from x_r(0).
            let mut x_d = Vec::with_capacity(n_int + 1);
            let mut u_d = Vec::with_capacity(n_int);
            let mut x = xr_at(0.0);
            x_d.push(x);
            for (k, (d, _)) in intervals.iter().enumerate() {
                let u = -sol.gains[k] * x + sol.feedforward[k];
                x = d.phi * x + d.gamma * u;
                u_d.push(u);
                x_d.push(x);
            }
            let w = perturbation_weights(spec)?;
            let (qp, rp) = (diag_n::<N>(&w.q), diag2(&w.r));
            let dp = dlq::discretize_lti(a, b, &qp, &rp, grid.period_s())?;
            let per_interval = per_length(grid, |len_s| {
                if len_s == grid.period_s() {
                    Ok(dp)
                } else {
                    dlq::discretize_lti(a, b, &qp, &rp, len_s)
                }
            })?;
            let (f, _) = dlq::regulator(&per_interval, &diag_n::<N>(&w.h))?;
            let (hold, _) = dlq::regulator_steady(&dp)?;
            PeriodLaw {
                gains: f,
                gains_u: zeros_u,
                x_ref: x_d,
                u_ff: u_d,
                hold,
                hold_u: Matrix2::zeros(),
            }
        }
        _ => {
            let x_ref: Vec<_> = times.iter().map(|&t| xr_at(t)).collect();
            let u_ff = (0..n_int)
                .map(|k| sol.feedforward[k] - sol.gains[k] * x_ref[k])
                .collect();
            let (hold, _) = dlq::regulator_steady(&hold_d)?;
            PeriodLaw {
                gains: sol.gains.clone(),
                gains_u: zeros_u,
                x_ref,
                u_ff,
                hold,
                hold_u: Matrix2::zeros(),
            }
        }
    })
}

/// The law of one period for the input delay `0 < tau_s < t_s` ([`dlq::delay`]): the tracker
/// on `z_k = [x_k; u_{k-1}]` with each interval's integrals split at `tau` (each piece with the
/// spec's sub-steps), `u_k = -K_x x_k - K_u u_{k-1} + g_k`; in the table's form
/// `u_ff_k = g_k - K_x x_ref_k - K_u u_ff_{k-1}` (`u_ff_{-1} = 0`, the input before the
/// motion). The perturbation controller: the tracker's response `x_d`, `u_d` on the delayed
/// nominal model from `x_r(0)` and `u_{-1} = 0`, and the delayed regulator on the deviations.
/// Also returns the tracker's solution (the predicted cost).
pub(crate) fn delayed_law(
    spec: &DesignSpec,
    (a, b): Linear<'_>,
    xr_at: &dyn Fn(f64) -> Vector4<f64>,
    grid: &SampleGrid,
    tau_s: f64,
) -> Result<(PeriodLaw, dlq::TrackerSolution<6, 2>), DesignError> {
    let n_int = grid.len();
    use dlq::delay::{self, DelayedDiscretized};
    if let Some(e) = not_for_xy(&spec.kind) {
        return Err(e);
    }
    let (q, r, h) = (
        diag4(&spec.tracker.q),
        diag2(&spec.tracker.r),
        diag4(&spec.tracker.h),
    );
    let mut intervals: Vec<(Discretized<6, 2>, TrackerIntegrals<6, 2>)> = Vec::with_capacity(n_int);
    let mut delayed: Vec<DelayedDiscretized<4, 2>> = Vec::with_capacity(n_int);
    for k in 0..n_int {
        let (t0, t_s) = (grid.t_s(k), grid.length_s(k));
        let piece = |start: f64, len: f64| {
            let mut xr = |t: f64, out: &mut SVector<f64, 4>| *out = xr_at(t);
            dlq::discretize_tv(
                |_| (*a, *b),
                &q,
                &r,
                start,
                len,
                spec.substeps,
                Some(&mut xr),
            )
        };
        let (p1, i1) = piece(t0, tau_s)?;
        let (p2, i2) = piece(t0 + tau_s, t_s - tau_s)?;
        let (d, ti) = delay::from_pieces((&p1, &i1), (&p2, &i2), t_s, tau_s);
        intervals.push((d.augmented::<6>(), ti.augmented::<6>()));
        delayed.push(d);
    }
    let xr_final = xr_at(grid.t_final_s());
    let z_final = SVector::<f64, 6>::from_fn(|i, _| if i < 4 { xr_final[i] } else { 0.0 });
    let sol = dlq::tracker(&intervals, &delay::embed_weight::<4, 6>(&h), &z_final)?;
    let split: Vec<_> = sol.gains.iter().map(delay::split_gain::<4, 2, 6>).collect();
    let times = grid.times_s();
    let t_s = grid.period_s();
    let law = match spec.kind {
        DesignKind::Perturbation | DesignKind::Lqg => {
            let mut x_d = Vec::with_capacity(n_int + 1);
            let mut u_d = Vec::with_capacity(n_int);
            let mut x = xr_at(0.0);
            let mut v = Vector2::zeros();
            x_d.push(x);
            for (k, g) in split.iter().enumerate() {
                let u = -g.kx * x - g.ku * v + sol.feedforward[k];
                x = delayed[k].step(&x, &v, &u);
                v = u;
                u_d.push(u);
                x_d.push(x);
            }
            let w = perturbation_weights(spec)?;
            let (qp, rp) = (diag4(&w.q), diag2(&w.r));
            let dp = delay::discretize_lti_delayed(a, b, &qp, &rp, t_s, tau_s)?;
            let per_interval = per_length(grid, |len_s| {
                if len_s == t_s {
                    Ok(dp)
                } else {
                    delay::discretize_lti_delayed(a, b, &qp, &rp, len_s, tau_s)
                }
            })?;
            let (f, _) = delay::regulator_delayed::<4, 2, 6>(&per_interval, &diag4(&w.h))?;
            let (hold, _) = delay::regulator_delayed_steady::<4, 2, 6>(&dp)?;
            let hold = delay::split_gain::<4, 2, 6>(&hold);
            let f: Vec<_> = f.iter().map(delay::split_gain::<4, 2, 6>).collect();
            PeriodLaw {
                gains: f.iter().map(|g| g.kx).collect(),
                gains_u: f.iter().map(|g| g.ku).collect(),
                x_ref: x_d,
                u_ff: u_d,
                hold: hold.kx,
                hold_u: hold.ku,
            }
        }
        _ => {
            let x_ref: Vec<_> = times.iter().map(|&t| xr_at(t)).collect();
            let mut u_ff = Vec::with_capacity(n_int);
            let mut prev = Vector2::zeros();
            for (k, g) in split.iter().enumerate() {
                let w = sol.feedforward[k] - g.kx * x_ref[k] - g.ku * prev;
                u_ff.push(w);
                prev = w;
            }
            let dh = delay::discretize_lti_delayed(a, b, &q, &r, t_s, tau_s)?;
            let (hold, _) = delay::regulator_delayed_steady::<4, 2, 6>(&dh)?;
            let hold = delay::split_gain::<4, 2, 6>(&hold);
            PeriodLaw {
                gains: split.iter().map(|g| g.kx).collect(),
                gains_u: split.iter().map(|g| g.ku).collect(),
                x_ref,
                u_ff,
                hold: hold.kx,
                hold_u: hold.ku,
            }
        }
    };
    Ok((law, sol))
}

/// One discretization per interval of `grid`, made once per run of equal lengths.
fn per_length<D: Copy>(
    grid: &SampleGrid,
    mut make: impl FnMut(f64) -> Result<D, dlq::DlqError>,
) -> Result<Vec<D>, dlq::DlqError> {
    let mut out: Vec<D> = Vec::with_capacity(grid.len());
    let mut last: Option<(f64, D)> = None;
    for k in 0..grid.len() {
        let len_s = grid.length_s(k);
        let d = match last {
            Some((l, d)) if l == len_s => d,
            _ => make(len_s)?,
        };
        last = Some((len_s, d));
        out.push(d);
    }
    Ok(out)
}

/// The sign function of (29b)-(32): `sign(0) = 0` (a reference at rest needs no compensation).
fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

fn diag4(v: &[f64]) -> Mat {
    Matrix4::from_diagonal(&Vector4::new(v[0], v[1], v[2], v[3]))
}

fn diag_n<const N: usize>(v: &[f64]) -> SMatrix<f64, N, N> {
    SMatrix::from_diagonal(&SVector::from_fn(|i, _| v[i]))
}

fn diag2(v: &[f64]) -> Matrix2<f64> {
    Matrix2::from_diagonal(&Vector2::new(v[0], v[1]))
}

/// The reference on the common final time `t_final_ns`: time-scaled to it, or as it is where
/// its duration is that time to the nanosecond already (a time-optimal plan on the period's grid,
/// `trajopt --period`: scaled by 1 up to rounding it would be the same motion with its sample
/// times and velocities rounded).
pub(crate) fn on_final_time(reference: Trajectory, t_final_ns: u64) -> Trajectory {
    if (reference.duration_s() * 1e9).round() == t_final_ns as f64 {
        reference
    } else {
        reference.time_scaled(t_final_ns as f64 * 1e-9)
    }
}

/// The X-Y model the design is for: the preset's table, and with `[design] backlash_inertia`
/// the rigid-body model of the plant in contact on the backlash axis `j`: the motor side
/// (`motor_inertia` per unit of load mass) moves with the load, so that axis's mass is
/// `m = 1 + motor_inertia` and its `v`, `b`, `c` of (29a)-(29b) are divided by `m` (`c / b`,
/// the Coulomb feed-forward (32), is unchanged). An identification of the real table measures
/// these, its motor inertia included; without it the design's acceleration per ampere is `m`
/// times the plant's on that axis.
///
/// With DC motors (`[plant.actuator] kind = "dc-motor"`) the design's model is the reduced form
/// (5) of Shieh & McInnis ([`plant_model::dcmotor`], `L = 0`): the current algebraic,
/// `i = (v - K_b n x') / R`, the rotor moving with the load (mass `m = 1 + b n J_a / K_t` per
/// unit of load mass), so each axis is again (29a) with the voltage as its input:
/// `v' = (v + b (n K_b / R + n B_a / K_t)) / m`, `b' = b / (R m)` ((m/s^2)/V), `c' = c / m`.
/// The plant it runs on keeps its inductance, or not (`inductance_h = 0`: the design's model
/// is then the plant's).
pub(crate) fn design_params(plant: &PlantConfig, spec: &DesignSpec) -> XyParams {
    let mut p = XyParams::TABLE;
    if let Some(motors) = &plant.motors {
        for (j, mo) in motors.iter().enumerate().take(2) {
            let b = p.gain_mps2_per_a[j];
            let per_kt = mo.gear_ratio / mo.torque_constant_nm_per_a;
            let m = 1.0 + b * mo.rotor_inertia_kgm2 * per_kt;
            let emf = mo.gear_ratio * mo.back_emf_v_s_per_rad / mo.resistance_ohm;
            p.viscous_per_s[j] =
                (p.viscous_per_s[j] + b * (emf + mo.rotor_viscous_nms * per_kt)) / m;
            p.gain_mps2_per_a[j] = b / (mo.resistance_ohm * m);
            p.coulomb_mps2[j] /= m;
            p.i_max_a[j] = mo.voltage_max_v;
        }
    }
    if spec.backlash_inertia
        && let Some(bl) = &plant.backlash
        && bl.joint < 2
    {
        let (j, m) = (bl.joint, 1.0 + bl.motor_inertia);
        p.viscous_per_s[j] /= m;
        p.gain_mps2_per_a[j] /= m;
        p.coulomb_mps2[j] /= m;
    }
    p
}

/// The table of a validated `kind = "tracker"` or `"perturbation"` spec on the X-Y table: on
/// its 4 states, or with `[design] actuator_model = "full"` on the 6 of the table with its DC
/// motors' currents ([`full_motor_model`]).
pub fn design_xy(
    plant: &PlantConfig,
    spec: &DesignSpec,
    progress: impl FnMut(usize, usize),
) -> Result<GainTable, DesignError> {
    let xy = plant_model::xy_table::XyTable::new(design_params(plant, spec));
    let coulomb = if spec.coulomb_feedforward {
        [0, 1].map(|j| xy.params.coulomb_mps2[j] / xy.params.gain_mps2_per_a[j])
    } else {
        [0.0, 0.0]
    };
    let reference0 = reference(plant, spec)?;
    let t_final_ns = common_final_time_ns(reference0.duration_s(), &spec.periods_ns)?;
    let reference = on_final_time(reference0, t_final_ns);
    let xr4 = |t: f64| {
        let mut v = [0.0; 4];
        reference.state_at_into(t, &mut v);
        Vector4::from(v)
    };
    match (spec.actuator_model, &plant.motors) {
        (ActuatorModel::Full, Some(motors)) => {
            let (a, b) = full_motor_model(motors);
            // The reference has no currents (zero): a weight on a current then penalizes the
            // current itself (the copper losses `R i^2`), not a deviation from a planned one;
            // unweighted (the shipped config), the law `u = -F x + g` does not depend on them,
            // and at rest, where the approach brings the plant, they are zero.
            let xr = |t: f64| {
                let x = xr4(t);
                SVector::<f64, 6>::from_fn(|i, _| if i < 4 { x[i] } else { 0.0 })
            };
            design_xy_n::<6>(plant, spec, (&a, &b), coulomb, &xr, t_final_ns, progress)
        }
        _ => {
            let (a, b) = xy.linear_part();
            design_xy_n::<4>(plant, spec, (&a, &b), coulomb, &xr4, t_final_ns, progress)
        }
    }
}

/// The design's model with the DC motors' currents as states (`actuator_model = "full"`),
/// state `[x, y, x', y', i_x, i_y]`, input the armature voltages: per axis, with the rotor
/// moving with the load (mass `m = 1 + b n J_a / K_t` per unit of load mass),
/// `x'' = (-(v + b n B_a / K_t) x' + b i) / m` and `L i' = u - R i - K_b n x'`
/// ([`plant_model::dcmotor`]; Coulomb friction by feed-forward, as the reduced design).
pub(crate) fn full_motor_model(
    motors: &[plant_model::dcmotor::JointMotor],
) -> (SMatrix<f64, 6, 6>, SMatrix<f64, 6, 2>) {
    let t = XyParams::TABLE;
    let mut a = SMatrix::<f64, 6, 6>::zeros();
    let mut b = SMatrix::<f64, 6, 2>::zeros();
    for (j, mo) in motors.iter().enumerate().take(2) {
        let g = t.gain_mps2_per_a[j];
        let per_kt = mo.gear_ratio / mo.torque_constant_nm_per_a;
        let m = 1.0 + g * mo.rotor_inertia_kgm2 * per_kt;
        a[(j, 2 + j)] = 1.0;
        a[(2 + j, 2 + j)] = -(t.viscous_per_s[j] + g * mo.rotor_viscous_nms * per_kt) / m;
        a[(2 + j, 4 + j)] = g / m;
        a[(4 + j, 2 + j)] = -mo.back_emf_v_s_per_rad * mo.gear_ratio / mo.inductance_h;
        a[(4 + j, 4 + j)] = -mo.resistance_ohm / mo.inductance_h;
        b[(4 + j, j)] = 1.0 / mo.inductance_h;
    }
    (a, b)
}

/// [`delayed_law`] for an `N`-state model: the input delay is designed on the 4 states only
/// (the spec refuses it with `actuator_model = "full"`).
fn delayed_law_n<const N: usize>(
    spec: &DesignSpec,
    (a, b): Linear<'_, N>,
    xr_at: &dyn Fn(f64) -> SVector<f64, N>,
    grid: &SampleGrid,
    tau_s: f64,
) -> Result<PeriodLaw<N>, DesignError> {
    if N != 4 {
        return Err(DesignError::Unsupported(
            "the input delay is designed on the reduced motor model only".into(),
        ));
    }
    let a4 = Matrix4::from_fn(|i, j| a[(i, j)]);
    let b4 = SMatrix::<f64, 4, 2>::from_fn(|i, j| b[(i, j)]);
    let xr4 = |t: f64| Vector4::from_fn(|i, _| xr_at(t)[i]);
    let law = delayed_law(spec, (&a4, &b4), &xr4, grid, tau_s)?.0;
    let gain = |g: &SMatrix<f64, 2, 4>| SMatrix::<f64, 2, N>::from_fn(|i, j| g[(i, j)]);
    Ok(PeriodLaw {
        gains: law.gains.iter().map(gain).collect(),
        gains_u: law.gains_u,
        x_ref: law
            .x_ref
            .iter()
            .map(|x| SVector::<f64, N>::from_fn(|i, _| x[i]))
            .collect(),
        u_ff: law.u_ff,
        hold: gain(&law.hold),
        hold_u: law.hold_u,
    })
}

/// [`design_xy`] on an `N`-state model `(A, B)` with the reference `xr_at` and the Coulomb
/// feed-forward levels `coulomb` (input units).
fn design_xy_n<const N: usize>(
    plant: &PlantConfig,
    spec: &DesignSpec,
    (a, b): Linear<'_, N>,
    coulomb: [f64; 2],
    xr_at: &dyn Fn(f64) -> SVector<f64, N>,
    t_final_ns: u64,
    mut progress: impl FnMut(usize, usize),
) -> Result<GainTable, DesignError> {
    let bounds = plant.input_bounds();
    let mut periods = Vec::with_capacity(spec.periods_ns.len());
    let tau_s = spec.input_delay_ns as f64 * 1e-9;
    for (done, &period_ns) in spec.periods_ns.iter().enumerate() {
        let t_s = period_ns as f64 * 1e-9;
        // The one period of a spec with `[design] intervals` is sampled unequally.
        let grid = SampleGrid::segments(&spec.intervals, period_ns, t_final_ns)?;
        let n_int = grid.len();
        let times = grid.times_s();
        let law = if spec.input_delay_ns == 0 {
            undelayed_law::<N>(spec, (a, b), xr_at, &grid)?
        } else {
            delayed_law_n::<N>(spec, (a, b), xr_at, &grid, tau_s)?
        };
        let PeriodLaw {
            gains,
            gains_u,
            x_ref,
            u_ff,
            hold,
            hold_u,
        } = law;

        let mut gain_flat = Vec::with_capacity(n_int * 2 * N);
        let mut u_flat = Vec::with_capacity(n_int * 2);
        for k in 0..n_int {
            gain_flat.extend(
                (0..2)
                    .flat_map(|i| (0..N).map(move |j| (i, j)))
                    .map(|(i, j)| gains[k][(i, j)]),
            );
            let mut u = u_ff[k];
            for j in 0..2 {
                // (32): compensate only if the reference velocity keeps its sign over the interval.
                let (v0, v1) = (xr_at(times[k])[2 + j], xr_at(times[k + 1])[2 + j]);
                if sign(v0) == sign(v1) && sign(v0) != 0.0 {
                    u[j] += sign(v0) * coulomb[j];
                }
                if u[j].abs() > bounds[j] + 1e-9 {
                    return Err(DesignError::BeyondBounds {
                        period_ms: t_s * 1e3,
                        k,
                        input: j + 1,
                        value: u[j],
                        bound: bounds[j],
                    });
                }
            }
            u_flat.extend(u.iter());
        }
        periods.push(PeriodTable {
            period_ns,
            horizon: n_int as u32,
            gain: gain_flat,
            u_ff: u_flat,
            x_ref: x_ref
                .iter()
                .flat_map(|x| x.iter().copied().collect::<Vec<_>>())
                .collect(),
            hold_gain: (0..2)
                .flat_map(|i| (0..N).map(move |j| (i, j)))
                .map(|(i, j)| hold[(i, j)])
                .collect(),
            input_delay_ns: spec.input_delay_ns,
            gain_u: gains_u
                .iter()
                .flat_map(|g| [g[(0, 0)], g[(0, 1)], g[(1, 0)], g[(1, 1)]])
                .collect(),
            hold_gain_u: vec![
                hold_u[(0, 0)],
                hold_u[(0, 1)],
                hold_u[(1, 0)],
                hold_u[(1, 1)],
            ],
            estimator: None,
            intervals_ns: grid.intervals_ns().to_vec(),
        });
        progress(done + 1, spec.periods_ns.len());
    }
    assemble_table(plant, spec, (N as u32, 2, 0), t_final_ns, periods)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design;
    use crate::hash::dynamics_hash;
    use crate::spec::TrajectorySpec;
    use crate::testing::xy_spec;
    use crate::trajectory::{Expect, Trajectory};
    use nalgebra::{Matrix2, Matrix4};
    use plant_model::config::Preset;
    use plant_model::model::Model;
    use std::path::Path;

    fn max_position_gain(t: &GainTable, period_ms: u64) -> f64 {
        let p = t.period(period_ms * 1_000_000).unwrap();
        // K = [[k_x, 0, k_vx, 0], [0, k_y, 0, k_vy]]: the position entries of every interval.
        p.gain
            .chunks(8)
            .map(|k| k[0].abs().max(k[5].abs()))
            .fold(0.0, f64::max)
    }

    /// Issue 22, item 4, at design level for the X-Y time-optimal scenario: its reference is
    /// planned on the 100 ms grid (`trajopt --period 100ms`, 8 periods), so the design no
    /// longer time-scales it (0.7427 s to 0.8 s before): the table's final time is the plan's,
    /// its `x_ref[k]` the plan's state at `k T` exactly, and the plan's input of each period
    /// applied open loop to the nominal table (no backlash, no noise) with the plant's RK4
    /// (200 steps per period) ends at (0.6, 0.4) m at rest within 1e-3 m and 1e-3 m/s (to
    /// 1e-8: the plan's own RK4 map). The tracker does not apply that input (its law is
    /// `-F_k x + g_k` about the reference), so this is the check of the reference itself.
    #[test]
    fn the_time_optimal_reference_is_used_on_its_grid_and_its_input_ends_at_the_target() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs/xy-tracker-timeopt-100ms.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let cfg = crate::testing::parse_pair(&path, &text).unwrap();
        let spec = cfg.design.clone().unwrap();
        let t = design(&cfg.plant, &spec, |_, _| {}).unwrap();
        assert_eq!(t.header.t_final_ns, 800_000_000);
        let p = t.period(100_000_000).unwrap();
        assert_eq!(p.horizon, 8);
        let plan = reference(&cfg.plant, &spec).unwrap();
        assert_eq!(plan.t_s.len(), 8 * 200 + 1);
        for k in 0..=8 {
            assert_eq!(plan.t_s[200 * k], k as f64 * 0.1);
            assert_eq!(p.x_ref_at(k, 4), &plan.x[200 * k][..], "x_ref[{k}]");
        }
        let xy = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
        let mut x = Vector4::zeros();
        for k in 0..8 {
            let u = Vector2::from_column_slice(&plan.u[200 * k]);
            assert!(u.iter().all(|v| v.abs() <= 5.0), "{u}");
            x = plant_model::integrate::rk4_substeps(&xy, k as f64 * 0.1, &x, &u, 0.1, 200);
        }
        let e = x - Vector4::new(0.6, 0.4, 0.0, 0.0);
        assert!(e.iter().all(|v| v.abs() < 1e-3), "ends at {x}");
        assert!(e.norm() < 1e-8, "{e}");
    }

    #[test]
    fn feedback_decreases_as_the_sampling_time_increases() {
        // The thesis (section 3.3, Figs. 3.3c,d-3.5c,d): larger sampling times, smaller gains.
        let (plant, spec) = xy_spec(DesignKind::Tracker, &[60, 100, 200]);
        let t = design(&plant, &spec, |_, _| {}).unwrap();
        let k: Vec<f64> = [60, 100, 200]
            .iter()
            .map(|&p| max_position_gain(&t, p))
            .collect();
        assert!(
            k[0] > k[1] && k[1] > k[2],
            "position gains {k:?} A/m at 60, 100, 200 ms"
        );
        // All periods share the time origin and the final time (1.125 s scaled to 1.2 s).
        assert_eq!(t.header.t_final_ns, 1_200_000_000);
        assert_eq!(
            t.periods.iter().map(|p| p.horizon).collect::<Vec<_>>(),
            vec![20, 12, 6]
        );
    }

    #[test]
    fn the_r_zero_tracker_follows_the_reference_on_the_nominal_model() {
        // On the linear model (29a) from x_r(0), the tracker's law keeps the sampled state on
        // the reference to a fraction of a millimetre at 60 ms.
        let (plant, mut spec) = xy_spec(DesignKind::Tracker, &[60]);
        spec.coulomb_feedforward = false;
        let t = design(&plant, &spec, |_, _| {}).unwrap();
        let p = t.period(60_000_000).unwrap();
        let xy = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
        let (a, b) = xy.linear_part();
        let d = dlq::discretize_lti(&a, &b, &Matrix4::zeros(), &Matrix2::zeros(), 0.06).unwrap();
        let mut x = Vector4::zeros();
        let mut worst = 0.0f64;
        for k in 0..p.horizon as usize {
            let kk = SMatrix::<f64, 2, 4>::from_row_slice(p.gain_at(k, 4, 2));
            let xr = Vector4::from_column_slice(p.x_ref_at(k, 4));
            let u = Vector2::from_column_slice(p.u_ff_at(k, 2)) - kk * (x - xr);
            x = d.phi * x + d.gamma * u;
            let xr1 = Vector4::from_column_slice(p.x_ref_at(k + 1, 4));
            worst = worst.max((x[0] - xr1[0]).abs()).max((x[1] - xr1[1]).abs());
        }
        assert!(
            worst < 5e-4,
            "sampled deviation {worst} m on the nominal model"
        );
        let end = Vector4::from_column_slice(p.x_ref_at(p.horizon as usize, 4));
        assert!((end - Vector4::new(0.6, 0.4, 0.0, 0.0)).amax() < 1e-12);
    }

    #[test]
    fn the_perturbation_table_holds_the_open_loop_response_and_the_regulator() {
        let (plant, spec) = xy_spec(DesignKind::Perturbation, &[100]);
        let t = design(&plant, &spec, |_, _| {}).unwrap();
        let p = t.period(100_000_000).unwrap();
        // The regulator's gains are much smaller than the R = 0 tracker's.
        let (plant_t, spec_t) = xy_spec(DesignKind::Tracker, &[100]);
        let tracker = design(&plant_t, &spec_t, |_, _| {}).unwrap();
        assert!(max_position_gain(&t, 100) < 0.5 * max_position_gain(&tracker, 100));
        // x_ref starts at the reference's start and ends near its end (the tracker's response).
        assert_eq!(p.x_ref_at(0, 4), &[0.0; 4]);
        let end = p.x_ref_at(p.horizon as usize, 4);
        assert!(
            (end[0] - 0.6).abs() < 2e-3 && (end[1] - 0.4).abs() < 2e-3,
            "{end:?}"
        );
    }

    /// `backlash_inertia`: the design's model is the backlash plant's rigid-body motion in
    /// contact. A constant input from rest on the plant model with its backlash (the X axis's
    /// motor side 0.2 of the load mass) against the closed form of the design's axis,
    /// `x'' = -(v/m) x' + (b/m) u - c/m` with `m = 1.2`: `x(t) = (a0/k)(t - (1 - e^(-kt))/k)`,
    /// `a0 = (b u - c)/m`, `k = v/m`. The preset's own axis (`m = 1`) misses it by centimetres.
    #[test]
    fn backlash_inertia_makes_the_design_model_the_plants_motion_in_contact() {
        use plant_model::backlash::{BacklashParams, EncoderSide};
        use plant_model::integrate::rk4_substeps;
        let (mut plant, mut spec) = xy_spec(DesignKind::Tracker, &[100]);
        plant.backlash = Some(BacklashParams {
            joint: 0,
            width: 5e-4,
            motor_inertia: 0.2,
            stiffness: 1e4,
            damping: 20.0,
            encoder: EncoderSide::Motor,
        });
        assert_eq!(design_params(&plant, &spec), XyParams::TABLE);
        spec.backlash_inertia = true;
        let p = design_params(&plant, &spec);
        let t = XyParams::TABLE;
        assert!((p.gain_mps2_per_a[0] - t.gain_mps2_per_a[0] / 1.2).abs() < 1e-15);
        assert!((p.viscous_per_s[0] - t.viscous_per_s[0] / 1.2).abs() < 1e-15);
        assert!((p.coulomb_mps2[0] - t.coulomb_mps2[0] / 1.2).abs() < 1e-15);
        // c / b, the feed-forward (32), unchanged; the Y axis is the preset's.
        let cb = |q: &XyParams| q.coulomb_mps2[0] / q.gain_mps2_per_a[0];
        assert!((cb(&p) - cb(&t)).abs() < 1e-15);
        assert_eq!(
            (p.gain_mps2_per_a[1], p.viscous_per_s[1], p.coulomb_mps2[1]),
            (t.gain_mps2_per_a[1], t.viscous_per_s[1], t.coulomb_mps2[1])
        );
        let plant_model::presets::AnyModel::XyTableBacklash(m) =
            plant_model::presets::build(&plant)
        else {
            panic!("the X-Y table with backlash");
        };
        let u = nalgebra::Vector2::new(4.0, 0.0);
        let (t_end, steps) = (0.5, 2000);
        let x = rk4_substeps(&m, 0.0, &m.state_from_nominal(&[0.0; 4]), &u, t_end, steps);
        let closed_form = |q: &XyParams| {
            let a0 = q.gain_mps2_per_a[0] * u[0] - q.coulomb_mps2[0];
            let k = q.viscous_per_s[0];
            a0 / k * (t_end - (1.0 - (-k * t_end).exp()) / k)
        };
        let (design, preset) = (closed_form(&p), closed_form(&t));
        // The load lags the motor by the half dead band (0.25 mm) and the shaft's deflection.
        assert!((x[0] - design).abs() < 1e-3, "{} vs {design}", x[0]);
        assert!((x[0] - preset).abs() > 2e-2, "{} vs {preset}", x[0]);
    }

    /// With DC motors the design's model is the plant's reduced form (5): the X-Y table of
    /// [`design_params`] has the derivative of the reduced DC-motor plant (`L = 0`) for any
    /// state and voltages (slipping or stuck), its inputs in volts with the drives' bounds.
    #[test]
    fn the_dc_motor_design_model_is_the_plants_reduced_form() {
        use plant_model::dcmotor::JointMotor;
        use plant_model::model::Dynamics;
        let (mut plant, spec) = xy_spec(DesignKind::Tracker, &[10]);
        plant.motors = Some(vec![
            JointMotor {
                inductance_h: 0.0,
                rotor_viscous_nms: 3e-5,
                ..JointMotor::XY_AXIS
            },
            JointMotor {
                inductance_h: 0.0,
                gear_ratio: 400.0,
                ..JointMotor::XY_AXIS
            },
        ]);
        let p = design_params(&plant, &spec);
        assert_eq!(p.i_max_a, [48.0, 48.0]);
        let design = plant_model::xy_table::XyTable::new(p);
        let plant_model::presets::AnyModel::XyTableDcMotorReduced(m) =
            plant_model::presets::build(&plant)
        else {
            panic!("the X-Y table with reduced DC motors");
        };
        let points = [
            ([0.1, -0.2, 0.4, -0.3], [20.0, -5.0]),
            ([0.0, 0.0, 0.0, 0.0], [0.3, -0.2]),
            ([0.0, 0.0, 0.004, -0.002], [30.0, 1.0]),
        ];
        for (x, v) in points {
            let (x, v) = (Vector4::from(x), Vector2::from(v));
            let (a, b) = (design.derivative(0.0, &x, &v), m.derivative(0.0, &x, &v));
            assert!(
                (a - b).norm() < 1e-12 * (1.0 + b.norm()),
                "{a} vs {b} at {x}, {v}"
            );
        }
        // Per axis: b' = b / (R m), v' = (v + b (n K_b / R + n B / K_t)) / m.
        let mo = JointMotor::XY_AXIS;
        let mass = 1.0 + mo.gear_ratio * mo.rotor_inertia_kgm2 / mo.torque_constant_nm_per_a;
        let emf = mo.gear_ratio * mo.back_emf_v_s_per_rad / mo.resistance_ohm;
        let visc = mo.gear_ratio * 3e-5 / mo.torque_constant_nm_per_a;
        assert!((p.gain_mps2_per_a[0] - 1.0 / mass).abs() < 1e-15);
        assert!((p.viscous_per_s[0] - (2.0 + emf + visc) / mass).abs() < 1e-12);
    }

    #[test]
    fn coulomb_feedforward_follows_29b_to_32() {
        let (plant, mut spec) = xy_spec(DesignKind::Tracker, &[100]);
        spec.coulomb_feedforward = false;
        let without = design(&plant, &spec, |_, _| {}).unwrap();
        spec.coulomb_feedforward = true;
        let with = design(&plant, &spec, |_, _| {}).unwrap();
        let (a, b) = (
            without.period(100_000_000).unwrap(),
            with.period(100_000_000).unwrap(),
        );
        let n = a.horizon as usize;
        // Moving forward the whole motion (rest to rest: the first interval starts at zero
        // velocity, where sign(0) gives no compensation): +c/b = 0.5 A on both axes.
        for k in 1..n - 1 {
            let du: Vec<f64> = (0..2)
                .map(|j| b.u_ff_at(k, 2)[j] - a.u_ff_at(k, 2)[j])
                .collect();
            assert!(
                (du[0] - 0.5).abs() < 1e-12 && (du[1] - 0.5).abs() < 1e-12,
                "k = {k}: {du:?}"
            );
        }
        // The last interval ends at rest (velocity 0): no compensation there (m = 0).
        assert_eq!(b.u_ff_at(n - 1, 2), a.u_ff_at(n - 1, 2));
    }

    /// The reference of `spec` on the common final time, as the design samples it.
    fn reference_of(
        plant: &PlantConfig,
        spec: &DesignSpec,
    ) -> impl Fn(f64) -> Vector4<f64> + use<> {
        let r0 = reference(plant, spec).unwrap();
        let tf = common_final_time_ns(r0.duration_s(), &spec.periods_ns).unwrap();
        let r = on_final_time(r0, tf);
        move |t: f64| {
            let mut v = [0.0; 4];
            r.state_at_into(t, &mut v);
            Vector4::from(v)
        }
    }

    /// A table's law on the continuous linear X-Y model (29a) whose input changes at
    /// `t_k + tau_s` (the previous input held over `[t_k, t_k + tau)`), from `x0` with
    /// `u_{-1} = u_prev0` (and `u_ff_{-1} = 0`): RK4 with `panels` steps per interval (split at tau in proportion), the
    /// tracking cost `int (x - x_r)'Q(x - x_r) + u'Ru` by Simpson on the same grid, plus the
    /// terminal cost. The law is the tick's:
    /// `u_k = u_ff_k - K_k (x_k - x_ref_k) - K_u_k (u_{k-1} - u_ff_{k-1})`.
    fn simulated_cost(
        spec: &DesignSpec,
        p: &PeriodTable,
        xr_at: &dyn Fn(f64) -> Vector4<f64>,
        tau_s: f64,
        panels: usize,
        (x0, u_prev0): (Vector4<f64>, Vector2<f64>),
    ) -> f64 {
        let xy = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
        let (a, b) = xy.linear_part();
        let (q, r, h) = (
            diag4(&spec.tracker.q),
            diag2(&spec.tracker.r),
            diag4(&spec.tracker.h),
        );
        let t_s = p.period_s();
        let mut x = x0;
        let (mut u_prev, mut u_ff_prev) = (u_prev0, Vector2::zeros());
        let mut cost = 0.0;
        let run = |t: f64, x: &Vector4<f64>, u: &Vector2<f64>| {
            let e = x - xr_at(t);
            e.dot(&(q * e)) + u.dot(&(r * u))
        };
        let mut piece = |t0: f64, len: f64, x: &mut Vector4<f64>, u: &Vector2<f64>| {
            if len <= 0.0 {
                return;
            }
            let steps = 2 * ((panels as f64 * len / t_s / 2.0).ceil() as usize).max(1);
            let hh = len / steps as f64;
            let f = |x: &Vector4<f64>| a * x + b * u;
            let mut sum = run(t0, x, u);
            for i in 1..=steps {
                let k1 = f(x);
                let k2 = f(&(*x + k1 * (hh / 2.0)));
                let k3 = f(&(*x + k2 * (hh / 2.0)));
                let k4 = f(&(*x + k3 * hh));
                *x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (hh / 6.0);
                let w = if i == steps {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                sum += w * run(t0 + i as f64 * hh, x, u);
            }
            cost += sum * hh / 3.0;
        };
        for k in 0..p.horizon as usize {
            let kx = SMatrix::<f64, 2, 4>::from_row_slice(p.gain_at(k, 4, 2));
            let ku = Matrix2::from_row_slice(p.gain_u_at(k, 2));
            let u_ff = Vector2::from_column_slice(p.u_ff_at(k, 2));
            let x_ref = Vector4::from_column_slice(p.x_ref_at(k, 4));
            let u = u_ff - kx * (x - x_ref) - ku * (u_prev - u_ff_prev);
            let t0 = k as f64 * t_s;
            piece(t0, tau_s, &mut x, &u_prev);
            piece(t0 + tau_s, t_s - tau_s, &mut x, &u);
            u_prev = u;
            u_ff_prev = u_ff;
        }
        let e = x - xr_at(p.horizon as f64 * t_s);
        cost + e.dot(&(h * e))
    }

    #[test]
    fn without_input_delay_the_tables_are_todays_and_k_u_is_zero() {
        for kind in [DesignKind::Tracker, DesignKind::Perturbation] {
            let (plant, spec) = xy_spec(kind, &[60, 100]);
            let t = design(&plant, &spec, |_, _| {}).unwrap();
            let xr_at = reference_of(&plant, &spec);
            let xy = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
            let (a, b) = xy.linear_part();
            for p in &t.periods {
                assert_eq!(p.input_delay_ns, 0);
                assert!(p.gain_u.iter().chain(&p.hold_gain_u).all(|v| *v == 0.0));
                // Today's pipeline, written out: the tracker of the sub-stepped integrals.
                let t_s = p.period_s();
                let n = p.horizon as usize;
                let (q, r, h) = (
                    diag4(&spec.tracker.q),
                    diag2(&spec.tracker.r),
                    diag4(&spec.tracker.h),
                );
                let intervals: Vec<_> = (0..n)
                    .map(|k| {
                        let mut xr = |t: f64, out: &mut SVector<f64, 4>| *out = xr_at(t);
                        dlq::discretize_tv(
                            |_| (a, b),
                            &q,
                            &r,
                            k as f64 * t_s,
                            t_s,
                            10,
                            Some(&mut xr),
                        )
                        .unwrap()
                    })
                    .collect();
                let sol = dlq::tracker(&intervals, &h, &xr_at(n as f64 * t_s)).unwrap();
                if kind == DesignKind::Tracker {
                    for k in 0..n {
                        let kk = SMatrix::<f64, 2, 4>::from_row_slice(p.gain_at(k, 4, 2));
                        assert_eq!(kk, sol.gains[k], "k = {k}");
                    }
                    let (hold, _) = dlq::regulator_steady(&intervals[0].0).unwrap();
                    assert_eq!(SMatrix::<f64, 2, 4>::from_row_slice(&p.hold_gain), hold);
                }
            }
        }
    }

    /// Unequal sampling intervals (thesis (19c)): a sequence at the period itself is the
    /// period's table to the bit; 20 ms over the first 0.4 s, then 100 ms, gives 28 intervals
    /// whose last 8 have the uniform design's gains (the backward recursions from `S_N = H`
    /// over the same intervals) and, for the undelayed tracker, its feed-forward, while the
    /// fine part's gains are the short interval's.
    #[test]
    fn unequal_intervals_are_designed_per_interval_and_a_uniform_sequence_is_the_period() {
        use crate::spec::IntervalSegment;
        const MS: u64 = 1_000_000;
        let close = |a: &[f64], b: &[f64], what: &str| {
            let scale = b.iter().fold(1e-300_f64, |m, v| m.max(v.abs()));
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() <= 1e-9 * scale, "{what}: {a:?} against {b:?}");
            }
        };
        for kind in [DesignKind::Tracker, DesignKind::Perturbation] {
            for delay_ns in [0, 8 * MS] {
                let (plant, mut spec) = xy_spec(kind, &[100]);
                spec.input_delay_ns = delay_ns;
                let uniform = design(&plant, &spec, |_, _| {}).unwrap();
                spec.intervals = vec![IntervalSegment {
                    until_ns: 400 * MS,
                    interval_ns: 100 * MS,
                }];
                let same = design(&plant, &spec, |_, _| {}).unwrap();
                assert_eq!(same.periods, uniform.periods, "{kind:?}, tau {delay_ns}");
                spec.intervals[0].interval_ns = 20 * MS;
                let fine = design(&plant, &spec, |_, _| {}).unwrap();
                let (p, u) = (&fine.periods[0], &uniform.periods[0]);
                assert_eq!((p.period_ns, p.horizon, u.horizon), (100 * MS, 28, 12));
                assert_eq!(p.intervals_ns[..20], [20 * MS; 20]);
                assert_eq!(p.intervals_ns[20..], [100 * MS; 8]);
                assert_eq!(p.time_ns(20), 400 * MS);
                for j in 0..8 {
                    let (k, ku) = (20 + j, 4 + j);
                    close(p.gain_at(k, 4, 2), u.gain_at(ku, 4, 2), "K");
                    close(p.gain_u_at(k, 2), u.gain_u_at(ku, 2), "K_u");
                    if kind == DesignKind::Tracker {
                        close(p.x_ref_at(k, 4), u.x_ref_at(ku, 4), "x_ref");
                        if delay_ns == 0 {
                            close(p.u_ff_at(k, 2), u.u_ff_at(ku, 2), "u_ff");
                        }
                    }
                }
                assert_eq!(p.hold_gain, u.hold_gain);
                // The fine part's gains are not the 100 ms ones (20 ms intervals need other
                // gains for the same weights).
                let (k0, ku0) = (p.gain_at(0, 4, 2), u.gain_at(0, 4, 2));
                assert!(
                    (k0[0] - ku0[0]).abs() > 0.1 * ku0[0].abs(),
                    "{k0:?} {ku0:?}"
                );
                assert!(p.gain.iter().chain(&p.u_ff).all(|v| v.is_finite()));
            }
        }
    }

    /// The delayed tracker's table, applied by the tick's law to the continuous model with the
    /// delayed zero-order hold, costs what the design predicts (`z_0'S_0 z_0 - 2 v_0'z_0 + c_0`
    /// from `z_0 = [x_r(0); 0]`), and less than today's design on the same delayed plant.
    #[test]
    fn the_delayed_tracker_predicts_its_simulated_cost_and_beats_the_undelayed_design() {
        let (plant, mut spec) = xy_spec(DesignKind::Tracker, &[60]);
        spec.coulomb_feedforward = false;
        spec.substeps = 200;
        let xr_at = reference_of(&plant, &spec);
        let xy = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
        let (a, b) = xy.linear_part();
        let undelayed = design(&plant, &spec, |_, _| {}).unwrap();
        for frac in [0.2, 0.45] {
            let tau_ns = (frac * 60e6) as u64;
            let tau_s = tau_ns as f64 * 1e-9;
            spec.input_delay_ns = tau_ns;
            let table = design(&plant, &spec, |_, _| {}).unwrap();
            let p = table.period(60_000_000).unwrap();
            assert_eq!(p.input_delay_ns, tau_ns);
            assert!(p.gain_u.iter().any(|v| *v != 0.0));
            let grid = SampleGrid::uniform(60_000_000, 1_200_000_000);
            let (_, sol) = delayed_law(&spec, (&a, &b), &xr_at, &grid, tau_s).unwrap();
            // From the reference's start, and (a disturbed start) off it with an input before.
            let x0 = xr_at(0.0);
            let z0 = SVector::<f64, 6>::from_fn(|i, _| if i < 4 { x0[i] } else { 0.0 });
            let on_reference = predicted_cost(&sol, &z0);
            let sim_on = simulated_cost(&spec, p, &xr_at, tau_s, 2000, (x0, Vector2::zeros()));
            let (dx, v0) = (Vector4::new(0.05, -0.03, 0.1, 0.0), Vector2::new(2.0, -1.0));
            let z1 =
                SVector::<f64, 6>::from_fn(|i, _| if i < 4 { x0[i] + dx[i] } else { v0[i - 4] });
            let predicted = predicted_cost(&sol, &z1);
            let simulated = simulated_cost(&spec, p, &xr_at, tau_s, 2000, (x0 + dx, v0));
            let rel = (predicted - simulated).abs() / simulated;
            let today = simulated_cost(
                &spec,
                undelayed.period(60_000_000).unwrap(),
                &xr_at,
                tau_s,
                2000,
                (x0, Vector2::zeros()),
            );
            eprintln!(
                "tau = {frac} T: predicted {predicted:.9e}, simulated {simulated:.9e} ({rel:.1e}); from x_r(0): predicted {on_reference:.3e}, simulated {sim_on:.3e}, the tau = 0 design on the delayed plant {today:.6e}"
            );
            assert!(rel < 1e-5, "tau = {frac} T: {predicted} vs {simulated}");
            // From x_r(0) the cost (~1e-5) is what is left of the reference terms (~1e3 summed
            // over the intervals): predicted and simulated differ there by ~1e-6, the rounding
            // of that cancellation, so the check is the disturbed start's above.
            assert!(
                sim_on < 1e-3 * today,
                "tau = {frac} T: {sim_on} not below {today}"
            );
        }
    }

    /// The delayed perturbation regulator on a deviation: `dz_0' S_0 dz_0` against the
    /// simulated cost of its table's law from an offset initial state with the nominal at
    /// rest (a zero reference: `u_d = 0`, `x_d = 0`).
    #[test]
    fn the_delayed_perturbation_table_holds_the_delayed_nominal_and_its_regulator() {
        let (plant, mut spec) = xy_spec(DesignKind::Perturbation, &[100]);
        spec.coulomb_feedforward = false;
        spec.input_delay_ns = 40_000_000;
        let t = design(&plant, &spec, |_, _| {}).unwrap();
        let p = t.period(100_000_000).unwrap();
        assert_eq!(p.input_delay_ns, 40_000_000);
        // The nominal x_d is the delayed model's response to u_d (u_{-1} = 0).
        let xy = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
        let (a, b) = xy.linear_part();
        let d = dlq::delay::discretize_lti_delayed(
            &a,
            &b,
            &Matrix4::zeros(),
            &Matrix2::zeros(),
            0.1,
            0.04,
        )
        .unwrap();
        let mut v = Vector2::zeros();
        for k in 0..p.horizon as usize {
            let x = Vector4::from_column_slice(p.x_ref_at(k, 4));
            let u = Vector2::from_column_slice(p.u_ff_at(k, 2));
            let x1 = d.step(&x, &v, &u);
            let want = Vector4::from_column_slice(p.x_ref_at(k + 1, 4));
            assert!((x1 - want).amax() < 1e-9, "k = {k}: {x1} vs {want}");
            v = u;
        }
        let end = p.x_ref_at(p.horizon as usize, 4);
        assert!(
            (end[0] - 0.6).abs() < 2e-3 && (end[1] - 0.4).abs() < 2e-3,
            "{end:?}"
        );
        assert!(p.gain_u.iter().any(|v| *v != 0.0));
    }

    #[test]
    fn a_reference_too_fast_for_the_bounds_is_refused() {
        let (plant, mut spec) = xy_spec(DesignKind::Tracker, &[60]);
        spec.trajectory = TrajectorySpec::Quintic {
            start: vec![0.0; 4],
            end: vec![0.6, 0.4, 0.0, 0.0],
            duration_s: 0.3,
        };
        let e = design(&plant, &spec, |_, _| {}).unwrap_err();
        assert!(matches!(e, DesignError::BeyondBounds { .. }), "{e}");
    }

    #[test]
    fn a_trajectory_written_by_plant_sim_simulate_is_read_and_designed_for() {
        use plant_sim::simulate::{InputPiece, simulate, trajectory_csv};
        let plant = PlantConfig::preset_defaults(Preset::XyTable, vec![0.0; 4]);
        let pieces = [
            InputPiece {
                t_s: 0.0,
                u: vec![3.0, 2.0],
            },
            InputPiece {
                t_s: 0.4,
                u: vec![-3.0, -2.0],
            },
        ];
        let tol = plant_model::integrate::Tolerances::default();
        let r = simulate(&plant, &pieces, 0.8, tol, true).unwrap();
        let csv = trajectory_csv(&plant, &pieces, &r.trajectory);
        let expect = Expect::for_preset(Preset::XyTable, Some(dynamics_hash(&plant)));
        let t = Trajectory::parse_csv(Path::new("sim.csv"), &csv, &expect).unwrap();
        assert_eq!(t.x.last().unwrap(), &r.x_final);
        // Another model's hash is refused.
        let other = Expect::for_preset(Preset::XyTable, Some("00ff".into()));
        assert!(Trajectory::parse_csv(Path::new("sim.csv"), &csv, &other).is_err());
        // And the design tools take it as a reference.
        let dir = std::env::temp_dir().join(format!("robotctl-design-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("sim.csv");
        std::fs::write(&file, &csv).unwrap();
        let (_, mut spec) = xy_spec(DesignKind::Tracker, &[100]);
        spec.trajectory = TrajectorySpec::File(file);
        let table = design(&plant, &spec, |_, _| {}).unwrap();
        assert_eq!(table.header.t_final_ns, 800_000_000);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
