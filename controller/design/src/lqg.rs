//! The digital LQG compensator about an ideal input-state response (LQG chapter, sections 2-5,
//! steps 1-13), for the two-link arms.
//!
//! 1. The ideal input-state response `u0(t), x0(t)` (step 3), from [`Nominal`]: either a
//!    rest-to-rest minimum-jerk joint motion, time-scaled to a multiple of every period, whose
//!    mean inverse-dynamics torque over each interval (Simpson's rule) is `u0_k`; or a
//!    trajectory file with its input (`[design.trajectory] kind = "file"`, e.g. a time-optimal
//!    solution), whose piecewise-constant input averaged exactly over each interval is `u0_k`
//!    (for a plan on the period's grid, `trajopt --period`, its input of each period itself;
//!    not time-scaled: a file whose duration is off the grid of the periods is held at its
//!    final rest state with the holding input up to the common final time, or refused if it
//!    does not end at rest, see [`crate::armdesign`]). `u0_k` must stay within the
//!    conservative plan bounds. `x0(t)` is the nominal model's response to that
//!    piecewise-constant input from the initial state (the quintic's start, or the file's
//!    first row), RK4 with 20 steps per sub-step, so `(u0, x0)` is an exact input-state pair of
//!    the model, as the thesis' time-optimal solution is (the file's own states are not used:
//!    re-simulated, they are consistent with the interval-averaged input).
//! 2. Linearization (7c) at the sub-step instants (analytic Jacobians of the arm, numerical in
//!    a stick band), the digital regulator (22)-(24) of `Q0, R0, F0` [45]-[47] on the
//!    linearized, time-varying dynamics (the misprints of (23c)/(24): the gain is
//!    `G_k = K'_k + R_k^-1 M_k'`, with the transposes of the tracker chapter's (24a)), and
//!    (22) ends with `S_N = F0`.
//! 3. The noise integral `Xi_k` of the intensity `Xi` and the Kalman one-step predictor
//!    [25]-[27] from `Sigma0`, with `C` the full state (36) or the joint angles (37).
//! 4. The table holds per interval `G_k`, `u0_k`, `x0(t_k)` and the compensator's
//!    `Phi_k - H_k C_k`, `H_k`, `Gamma_k`, `C_k` [28]: the tick is a few small products; and the
//!    predictor's covariance `P_k` [26], the one the linearized model gives the estimate each
//!    tick uses (`controller montecarlo` sets the sample covariance of the estimation error
//!    beside it).
//!
//! Before the regulator and the predictor, the checks of section 4 ([`crate::gramian`]) on the
//! discretized intervals: first-order controllability (the states scaled by the weights `q`, `h`
//! (Bryson), the inputs by the actuator bounds) and reconstructibility (the states by
//! `sqrt(Sigma0)`, the outputs by `sqrt(Theta)`) over windows of `[design] gramian_window`
//! intervals; a numerically singular window refuses the design
//! ([`crate::gramian::GramianError`]). Measured on the shipped configs (T = 70 ms, 23
//! intervals, window 4): see the numbers in `README.md`, "First-order controllability and
//! reconstructibility".

use crate::armdesign::{Nominal, nominal_arm, planned_inputs};
use crate::assemble::assemble_table;
use crate::dlq::{self, Discretized};
use crate::error::DesignError;
use crate::gramian::{self, GramianReport, Horizon, Scales, Step};
use crate::kalman;
use crate::linearize::jacobians;
use crate::spec::DesignSpec;
use gain_table::{EstimatorTable, GainTable, PeriodTable};
use nalgebra::{Matrix2, Matrix4, SMatrix, Vector2, Vector4};
use plant_model::config::PlantConfig;
use plant_model::integrate::rk4_substeps;

fn diag4(v: &[f64]) -> Matrix4<f64> {
    Matrix4::from_diagonal(&Vector4::new(v[0], v[1], v[2], v[3]))
}

/// The LQG table of `spec` (validated: kind lqg, an arm, an `LqgSpec`) and its checks per
/// period (refused where they fail).
pub fn design_lqg(
    plant: &PlantConfig,
    spec: &DesignSpec,
    mut progress: impl FnMut(usize, usize),
) -> Result<(GainTable, Vec<GramianReport>), DesignError> {
    let lqg = spec
        .lqg
        .as_ref()
        .ok_or_else(|| DesignError::Unsupported("an LQG design needs [design.lqg]".into()))?;
    let arm = nominal_arm(plant)?;
    let (nominal, t_final_ns) = Nominal::new(&arm, plant, spec)?;
    let t_f = nominal.t_final_s();
    let (q0m, r0, f0) = (
        diag4(&spec.tracker.q),
        Matrix2::new(spec.tracker.r[0], 0.0, 0.0, spec.tracker.r[1]),
        diag4(&spec.tracker.h),
    );
    let xi = diag4(&lqg.xi);
    let sigma0 = diag4(&lqg.sigma0);
    let p = if lqg.angles_only { 2 } else { 4 };
    let substeps = spec.substeps;

    let mut periods = Vec::with_capacity(spec.periods_ns.len());
    let mut checks = Vec::with_capacity(spec.periods_ns.len());
    for (done, &period_ns) in spec.periods_ns.iter().enumerate() {
        let t_s = period_ns as f64 * 1e-9;
        let n_int = (t_final_ns / period_ns) as usize;
        if spec.input_delay_ns > 0 {
            let w = Weights {
                q0: &q0m,
                r0: &r0,
                f0: &f0,
                xi: &xi,
                sigma0: &sigma0,
            };
            let (period, check) =
                delayed_period(&arm, &nominal, (plant, spec), lqg, &w, period_ns, n_int)?;
            periods.push(period);
            checks.push(check);
            progress(done + 1, spec.periods_ns.len());
            continue;
        }
        // 1. The ideal input-state response.
        let u0 = planned_inputs(&nominal, n_int, t_s, 0.0, &lqg.plan_bounds)?;
        // x0 on the grid of half sub-steps (where RK4 evaluates the linearization).
        let grid = 2 * substeps as usize;
        let h_grid = t_s / grid as f64;
        let mut x0_grid: Vec<Vector4<f64>> = Vec::with_capacity(n_int * grid + 1);
        let mut x = nominal.initial_state();
        x0_grid.push(x);
        for (k, u) in u0.iter().enumerate() {
            for j in 0..grid {
                let t = k as f64 * t_s + j as f64 * h_grid;
                x = rk4_substeps(&arm, t, &x, u, h_grid, 20);
                x0_grid.push(x);
            }
        }
        let x0_at = |t: f64| x0_grid[((t / h_grid).round() as usize).min(x0_grid.len() - 1)];

        // 2. Linearize and discretize; 3. noise integrals.
        let mut intervals: Vec<Discretized<4, 2>> = Vec::with_capacity(n_int);
        let mut xis = Vec::with_capacity(n_int);
        for (k, u) in u0.iter().enumerate() {
            let ab = |t: f64| jacobians(&arm, t, &x0_at(t), u);
            let t0 = k as f64 * t_s;
            intervals.push(dlq::discretize_tv(ab, &q0m, &r0, t0, t_s, substeps, None)?.0);
            xis.push(kalman::noise_integral_tv(
                |t| ab(t).0,
                &xi,
                t0,
                t_s,
                substeps,
            ));
        }
        let steps: Vec<Step<4, 2>> = intervals.iter().map(Step::from).collect();
        checks.push(check_intervals(plant, spec, lqg, period_ns, &steps)?);
        let (gains, _) = dlq::regulator(&intervals, &f0)?;
        let x_end = x0_grid[x0_grid.len() - 1];
        let (a_end, b_end) = jacobians(&arm, t_f, &x_end, &nominal.hold_input());
        let hold_d = dlq::discretize_lti(&a_end, &b_end, &q0m, &r0, t_s)?;
        let (hold, _) = dlq::regulator_steady(&hold_d)?;
        let predictor: Vec<PredictorInterval> = intervals
            .iter()
            .map(|d| (d.phi, d.gamma, SMatrix::zeros()))
            .collect();
        let estimator = if lqg.angles_only {
            estimator_table::<2>(&predictor, &xis, &lqg.theta, &sigma0)?
        } else {
            estimator_table::<4>(&predictor, &xis, &lqg.theta, &sigma0)?
        };
        let flat = |m: &SMatrix<f64, 2, 4>| {
            (0..2)
                .flat_map(move |i| (0..4).map(move |j| m[(i, j)]))
                .collect::<Vec<_>>()
        };
        periods.push(PeriodTable {
            period_ns,
            horizon: n_int as u32,
            gain: gains.iter().flat_map(flat).collect(),
            u_ff: u0.iter().flat_map(|u| [u[0], u[1]]).collect(),
            x_ref: (0..=n_int)
                .flat_map(|k| x0_grid[k * grid].iter().copied().collect::<Vec<_>>())
                .collect(),
            hold_gain: flat(&hold),
            input_delay_ns: 0,
            gain_u: vec![0.0; n_int * 4],
            hold_gain_u: vec![0.0; 4],
            estimator: Some(estimator),
            intervals_ns: Vec::new(),
        });
        progress(done + 1, spec.periods_ns.len());
    }
    let table = assemble_table(plant, spec, (4, 2, p as u32), t_final_ns, periods)?;
    Ok((table, checks))
}

/// The checks of section 4 on one period's discretized intervals `steps` ([`crate::gramian`]):
/// controllability with the states scaled by the weights (Bryson's rule on `q`, `h`) and the
/// inputs by the actuator bounds; reconstructibility from the compensator's outputs (the
/// angles, or the full state) with the states scaled by `sqrt(Sigma0)` and the outputs by
/// `sqrt(Theta)`. Refused at the first numerically singular window.
pub fn check_intervals(
    plant: &PlantConfig,
    spec: &DesignSpec,
    lqg: &crate::spec::LqgSpec,
    period_ns: u64,
    steps: &[Step<4, 2>],
) -> Result<GramianReport, DesignError> {
    let h = Horizon {
        period_ns,
        window: spec.gramian_window,
        times_s: Vec::new(),
    };
    let bounds = plant.preset.input_bounds();
    let weights = gramian::bryson_scale(&spec.tracker.q, &spec.tracker.h);
    let mut report = h.controllability(steps, &Scales::new(&weights, &bounds, &[1.0]))?;
    let sd = |v: &[f64]| v.iter().map(|v| v.sqrt()).collect::<Vec<_>>();
    let (sx, sy) = (sd(&lqg.sigma0), sd(&lqg.theta));
    if lqg.angles_only {
        let c = vec![measured::<2>(); steps.len()];
        h.reconstructibility(&mut report, steps, &c, &Scales::new(&sx, &bounds, &sy))?;
    } else {
        let c = vec![measured::<4>(); steps.len()];
        h.reconstructibility(&mut report, steps, &c, &Scales::new(&sx, &bounds, &sy))?;
    }
    Ok(report)
}

/// `C` of the first `P` states measured ((36), (37)).
fn measured<const P: usize>() -> SMatrix<f64, P, 4> {
    SMatrix::<f64, P, 4>::from_fn(|i, j| if i == j { 1.0 } else { 0.0 })
}

/// One piece of an interval: its start, half sub-step, input and the states `x0` on its half
/// sub-steps.
type Piece = (f64, f64, Vector2<f64>, Vec<Vector4<f64>>);

/// The design's weights and noise model.
struct Weights<'a> {
    q0: &'a Matrix4<f64>,
    r0: &'a Matrix2<f64>,
    f0: &'a Matrix4<f64>,
    xi: &'a Matrix4<f64>,
    sigma0: &'a Matrix4<f64>,
}

/// One period's table for the input delay `tau = spec.input_delay_ns > 0`
/// ([`crate::dlq::delay`]): the ideal response `x0` is the model's to `u0` applied at
/// `t_k + tau` (`u0_{k-1}` over `[t_k, t_k + tau)`, `u0_{-1} = 0`, the input before the motion
/// as the tick counts it); each interval is linearized and discretized in its two pieces (the
/// old input's and the new one's, `substeps` each) and joined ([`dlq::delay::from_pieces`]),
/// the noise integral too (`Xi = Phi2 Xi1 Phi2' + Xi2`); the regulator acts on
/// `[dx_k; du_{k-1}]` (`K_x`, `K_u`), and the predictor adds `Gamma1_k du_{k-1}` (its gain is the
/// undelayed recursion's on the joined `Phi_k`: the input does not enter the covariances).
fn delayed_period(
    arm: &plant_model::arm::TwoLinkArm,
    nominal: &Nominal,
    (plant, spec): (&PlantConfig, &DesignSpec),
    lqg: &crate::spec::LqgSpec,
    w: &Weights<'_>,
    period_ns: u64,
    n_int: usize,
) -> Result<(PeriodTable, GramianReport), DesignError> {
    use crate::dlq::TrackerIntegrals;
    use crate::dlq::delay;
    let t_s = period_ns as f64 * 1e-9;
    let tau_s = spec.input_delay_ns as f64 * 1e-9;
    let substeps = spec.substeps;
    // The ideal input acts from t_k + tau, so its response is the delayed model's (below).
    let u0 = planned_inputs(nominal, n_int, t_s, 0.0, &lqg.plan_bounds)?;
    // x0 on the half sub-steps of each piece: (start, step, input, states).
    let grid = 2 * substeps as usize;
    let mut pieces: Vec<Piece> = Vec::with_capacity(2 * n_int);
    let mut x = nominal.initial_state();
    let mut u_prev = Vector2::zeros();
    for (k, u) in u0.iter().enumerate() {
        let t_k = k as f64 * t_s;
        for (start, len, input) in [(t_k, tau_s, u_prev), (t_k + tau_s, t_s - tau_s, *u)] {
            let h = len / grid as f64;
            let mut states = Vec::with_capacity(grid + 1);
            states.push(x);
            for j in 0..grid {
                x = rk4_substeps(arm, start + j as f64 * h, &x, &input, h, 20);
                states.push(x);
            }
            pieces.push((start, h, input, states));
        }
        u_prev = *u;
    }
    let x_end = x;
    let mut delayed = Vec::with_capacity(n_int);
    let mut predictor: Vec<PredictorInterval> = Vec::with_capacity(n_int);
    let mut xis = Vec::with_capacity(n_int);
    let zero_ti = TrackerIntegrals {
        l: Vector4::zeros(),
        t: Vector2::zeros(),
        x: 0.0,
    };
    for k in 0..n_int {
        let mut parts = [(
            Discretized::<4, 2> {
                phi: Matrix4::zeros(),
                gamma: SMatrix::zeros(),
                qk: Matrix4::zeros(),
                mk: SMatrix::zeros(),
                rk: Matrix2::zeros(),
            },
            Matrix4::zeros(),
        ); 2];
        for (i, part) in parts.iter_mut().enumerate() {
            let (start, h, input, states) = &pieces[2 * k + i];
            let ab = |t: f64| {
                let j = (((t - start) / h).round().max(0.0) as usize).min(grid);
                jacobians(arm, t, &states[j], input)
            };
            let len = h * grid as f64;
            let (d, _) = dlq::discretize_tv(ab, w.q0, w.r0, *start, len, substeps, None)?;
            let xi_p = kalman::noise_integral_tv(|t| ab(t).0, w.xi, *start, len, substeps);
            *part = (d, xi_p);
        }
        let [(p1, xi1), (p2, xi2)] = parts;
        let (d, _) = delay::from_pieces((&p1, &zero_ti), (&p2, &zero_ti), t_s, tau_s);
        xis.push(p2.phi * xi1 * p2.phi.transpose() + xi2);
        predictor.push((d.phi, d.gamma0, d.gamma1));
        delayed.push(d);
    }
    let steps: Vec<Step<4, 2>> = delayed.iter().map(Step::from).collect();
    let check = check_intervals(plant, spec, lqg, period_ns, &steps)?;
    let (gains, _) = delay::regulator_delayed::<4, 2, 6>(&delayed, w.f0)?;
    let gains: Vec<_> = gains.iter().map(delay::split_gain::<4, 2, 6>).collect();
    let (a_end, b_end) = jacobians(arm, nominal.t_final_s(), &x_end, &nominal.hold_input());
    let hold_d = delay::discretize_lti_delayed(&a_end, &b_end, w.q0, w.r0, t_s, tau_s)?;
    let (hold, _) = delay::regulator_delayed_steady::<4, 2, 6>(&hold_d)?;
    let hold = delay::split_gain::<4, 2, 6>(&hold);
    let estimator = if lqg.angles_only {
        estimator_table::<2>(&predictor, &xis, &lqg.theta, w.sigma0)?
    } else {
        estimator_table::<4>(&predictor, &xis, &lqg.theta, w.sigma0)?
    };
    let rows = |m: &dyn Fn(usize, usize) -> f64, r: usize, c: usize| {
        (0..r)
            .flat_map(|i| (0..c).map(move |j| (i, j)))
            .map(|(i, j)| m(i, j))
            .collect::<Vec<_>>()
    };
    let x_ref = (0..n_int)
        .flat_map(|k| pieces[2 * k].3[0].iter().copied().collect::<Vec<_>>())
        .chain(x_end.iter().copied())
        .collect();
    let table = PeriodTable {
        period_ns,
        horizon: n_int as u32,
        gain: gains
            .iter()
            .flat_map(|g| rows(&|i, j| g.kx[(i, j)], 2, 4))
            .collect(),
        u_ff: u0.iter().flat_map(|u| [u[0], u[1]]).collect(),
        x_ref,
        hold_gain: rows(&|i, j| hold.kx[(i, j)], 2, 4),
        input_delay_ns: spec.input_delay_ns,
        gain_u: gains
            .iter()
            .flat_map(|g| rows(&|i, j| g.ku[(i, j)], 2, 2))
            .collect(),
        hold_gain_u: rows(&|i, j| hold.ku[(i, j)], 2, 2),
        estimator: Some(estimator),
        intervals_ns: Vec::new(),
    };
    Ok((table, check))
}

/// Per interval `Phi_k`, `Gamma_k` (or `Gamma0_k`) and `Gamma1_k` (zero without input delay).
type PredictorInterval = (Matrix4<f64>, SMatrix<f64, 4, 2>, SMatrix<f64, 4, 2>);

/// The predictor over the intervals with `P` outputs (the first `P` states measured).
fn estimator_table<const P: usize>(
    intervals: &[PredictorInterval],
    xis: &[Matrix4<f64>],
    theta: &[f64],
    sigma0: &Matrix4<f64>,
) -> Result<EstimatorTable, DesignError> {
    let c = measured::<P>();
    let theta = SMatrix::<f64, P, P>::from_fn(|i, j| if i == j { theta[i] } else { 0.0 });
    let rows: Vec<_> = intervals
        .iter()
        .zip(xis)
        .map(|(d, x)| (d.0, c, *x))
        .collect();
    let (h, covs) = kalman::predictor(&rows, &theta, sigma0)?;
    let n = intervals.len();
    let mut t = EstimatorTable {
        phi_minus_hc: Vec::with_capacity(n * 16),
        h: Vec::with_capacity(n * 4 * P),
        gamma: Vec::with_capacity(n * 8),
        gamma1: Vec::with_capacity(n * 8),
        c: Vec::with_capacity(n * P * 4),
        // P_0 .. P_(N-1): the covariance of the estimate each tick uses.
        covariance: covs[..n]
            .iter()
            .flat_map(|p| (0..4).flat_map(move |i| (0..4).map(move |j| p[(i, j)])))
            .collect(),
    };
    let block = |m: &SMatrix<f64, 4, 2>| {
        (0..4)
            .flat_map(|i| (0..2).map(move |j| (i, j)))
            .map(|(i, j)| m[(i, j)])
            .collect::<Vec<_>>()
    };
    for k in 0..n {
        let a = intervals[k].0 - h[k] * c;
        t.phi_minus_hc
            .extend((0..4).flat_map(|i| (0..4).map(move |j| a[(i, j)])));
        t.h.extend(
            (0..4)
                .flat_map(|i| (0..P).map(move |j| (i, j)))
                .map(|(i, j)| h[k][(i, j)]),
        );
        t.gamma.extend(block(&intervals[k].1));
        t.gamma1.extend(block(&intervals[k].2));
        t.c.extend(
            (0..P)
                .flat_map(|i| (0..4).map(move |j| (i, j)))
                .map(|(i, j)| c[(i, j)]),
        );
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gramian::{GramianError, Property, SINGULAR_RATIO};
    use std::path::Path;

    fn shipped(name: &str) -> crate::testing::Sections {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs")
            .join(name);
        let text = std::fs::read_to_string(&path).unwrap();
        crate::testing::parse_pair(&path, &text).unwrap()
    }

    #[test]
    fn the_shipped_lqg_designs_pass_their_checks_with_room() {
        for (name, p) in [
            ("ibm7535-lqg-70ms.toml", 2),
            ("ibm7535-lqg-70ms-full.toml", 4),
        ] {
            let cfg = shipped(name);
            let spec = cfg.design.as_ref().unwrap();
            assert_eq!(spec.gramian_window, 4, "the default: the number of states");
            let d = crate::design_checked(&cfg.plant, spec, |_, _| {}).unwrap();
            assert_eq!(d.gramians.len(), 1);
            let g = &d.gramians[0];
            // 23 intervals of 70 ms, windows of 4: k = 0..=19.
            assert_eq!(d.table.periods[0].horizon, 23, "{name}");
            assert_eq!(g.k, (0..=19).collect::<Vec<_>>(), "{name}");
            assert!((g.t_end_s[19] - 1.61).abs() < 1e-12);
            let r = g.reconstructibility.as_ref().unwrap();
            assert_eq!(r.signal_scale.len(), p, "{name}");
            for c in [&g.controllability, r] {
                assert_eq!(c.sigma_min.len(), 20);
                // Far from numerically singular.
                let worst = c.sigma_ratio.iter().copied().fold(f64::INFINITY, f64::min);
                assert!(
                    worst > 1e4 * SINGULAR_RATIO,
                    "{name} {}: {worst}",
                    c.property
                );
                let k = c.smallest_k.unwrap();
                assert_eq!(c.smallest_sigma_min, Some(c.sigma_min[k]));
                assert!(c.sigma_min.iter().all(|s| *s >= c.sigma_min[k]));
            }
            // The table is the one design() makes.
            let t = crate::design(&cfg.plant, spec, |_, _| {}).unwrap();
            assert_eq!(t, d.table);
        }
    }

    #[test]
    fn an_arm_whose_inputs_have_no_effect_over_a_stretch_is_refused_naming_the_interval() {
        let cfg = shipped("ibm7535-lqg-70ms.toml");
        let spec = cfg.design.as_ref().unwrap();
        let lqg = spec.lqg.as_ref().unwrap();
        let arm = nominal_arm(&cfg.plant).unwrap();
        // The arm linearized at rest at (1, 0.5) rad holding no torque, at T = 70 ms.
        let x = Vector4::new(1.0, 0.5, 0.0, 0.0);
        let (a, b) = jacobians(&arm, 0.0, &x, &Vector2::zeros());
        let d = dlq::discretize_lti(&a, &b, &Matrix4::zeros(), &Matrix2::zeros(), 0.07).unwrap();
        let mut steps = vec![Step::from(&d); 23];
        let ok = check_intervals(&cfg.plant, spec, lqg, 70_000_000, &steps).unwrap();
        assert!(ok.controllability.drops_k.is_empty());
        // The drives give no torque over intervals 8..14: the window from k = 7 holds one
        // interval where the two inputs act on the four states, the first singular one.
        for s in &mut steps[8..14] {
            s.gamma = SMatrix::zeros();
        }
        let e = check_intervals(&cfg.plant, spec, lqg, 70_000_000, &steps).unwrap_err();
        let DesignError::Gramian(GramianError::NotFirstOrder {
            property,
            k,
            last,
            t_k_s,
            ..
        }) = &e
        else {
            panic!("{e}")
        };
        assert_eq!((*property, *k, *last), (Property::Controllability, 7, 10));
        assert!((t_k_s - 0.49).abs() < 1e-12);
        let text = e.to_string();
        assert!(
            text.contains("period 70 ms, intervals 7 to 10 (t_k = 0.490 s to 0.770 s)")
                && text.contains("not first-order controllable"),
            "{text}"
        );
        // A longer window reaches past the stretch: designed, the stretch the drop.
        let mut long = spec.clone();
        long.gramian_window = 8;
        let r = check_intervals(&cfg.plant, &long, lqg, 70_000_000, &steps).unwrap();
        let c = &r.controllability;
        assert!((1..=13).contains(&c.smallest_k.unwrap()), "{c:?}");
    }
}
