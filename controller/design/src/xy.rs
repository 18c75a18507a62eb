//! The X-Y robot's designs (offline): the digital optimal tracker (27) or the perturbation
//! controller (45)-(48) about a reference trajectory, for every sampling period of a scenario,
//! all sharing the time origin and the final time (thesis tracker chapter, section 3.3).
//!
//! Pipeline: the reference `x_r(t)` (a minimum-jerk point-to-point motion or a trajectory file)
//! is time-scaled once so its final time is a multiple of every period; per period the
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
use crate::spec::{DesignKind, DesignSpec, reference};
use crate::trajectory::common_final_time_ns;
use gain_table::{GainTable, PeriodTable};
use nalgebra::{Matrix2, Matrix4, SMatrix, SVector, Vector2, Vector4};
use plant_model::config::PlantConfig;

type Mat = SMatrix<f64, 4, 4>;

/// One period's law before the Coulomb feed-forward: gains, reference, feed-forward, hold gain.
type PeriodLaw = (
    Vec<SMatrix<f64, 2, 4>>,
    Vec<Vector4<f64>>,
    Vec<Vector2<f64>>,
    SMatrix<f64, 2, 4>,
);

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

fn diag2(v: &[f64]) -> Matrix2<f64> {
    Matrix2::from_diagonal(&Vector2::new(v[0], v[1]))
}

/// The table of a validated `kind = "tracker"` or `"perturbation"` spec on the X-Y table.
pub fn design_xy(
    plant: &PlantConfig,
    spec: &DesignSpec,
    mut progress: impl FnMut(usize, usize),
) -> Result<GainTable, DesignError> {
    let xy = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
    let (a, b) = xy.linear_part();
    let bounds = plant.preset.input_bounds();
    let coulomb = if spec.coulomb_feedforward {
        [0, 1].map(|j| xy.params.coulomb_mps2[j] / xy.params.gain_mps2_per_a[j])
    } else {
        [0.0, 0.0]
    };
    let reference0 = reference(plant, spec)?;
    let t_final_ns = common_final_time_ns(reference0.duration_s(), &spec.periods_ns)?;
    let t_final_s = t_final_ns as f64 * 1e-9;
    let reference = reference0.time_scaled(t_final_s);
    let xr_at = |t: f64| {
        let mut v = [0.0; 4];
        reference.state_at_into(t, &mut v);
        Vector4::from(v)
    };

    let mut periods = Vec::with_capacity(spec.periods_ns.len());
    for (done, &period_ns) in spec.periods_ns.iter().enumerate() {
        let t_s = period_ns as f64 * 1e-9;
        let n_int = (t_final_ns / period_ns) as usize;
        let (q, r, h) = (
            diag4(&spec.tracker.q),
            diag2(&spec.tracker.r),
            diag4(&spec.tracker.h),
        );
        let mut intervals: Vec<(Discretized<4, 2>, TrackerIntegrals<4, 2>)> =
            Vec::with_capacity(n_int);
        for k in 0..n_int {
            let mut xr = |t: f64, out: &mut SVector<f64, 4>| *out = xr_at(t);
            intervals.push(dlq::discretize_tv(
                |_| (a, b),
                &q,
                &r,
                k as f64 * t_s,
                t_s,
                spec.substeps,
                Some(&mut xr),
            )?);
        }
        let sol = dlq::tracker(&intervals, &h, &xr_at(t_final_s))?;
        let times: Vec<f64> = (0..=n_int).map(|k| k as f64 * t_s).collect();

        // The law per interval, without the Coulomb feed-forward.
        let (gains, x_ref, u_ff, hold): PeriodLaw = match spec.kind {
            DesignKind::Tracker => {
                let x_ref: Vec<_> = times.iter().map(|&t| xr_at(t)).collect();
                let u_ff = (0..n_int)
                    .map(|k| sol.feedforward[k] - sol.gains[k] * x_ref[k])
                    .collect();
                let (hold, _) = dlq::regulator_steady(&intervals[0].0)?;
                (sol.gains.clone(), x_ref, u_ff, hold)
            }
            DesignKind::GravityRegions(_) => {
                return Err(DesignError::Unsupported(
                    "the gravity-cancellation design is for the arms".into(),
                ));
            }
            DesignKind::SoftContact => {
                return Err(DesignError::Unsupported(
                    "the soft-contact design is for the linear motor".into(),
                ));
            }
            DesignKind::Perturbation | DesignKind::Lqg => {
                // u_d, x_d: the tracker's input applied to the nominal model from x_r(0).
                let d = intervals[0].0;
                let mut x_d = Vec::with_capacity(n_int + 1);
                let mut u_d = Vec::with_capacity(n_int);
                let mut x = xr_at(0.0);
                x_d.push(x);
                for k in 0..n_int {
                    let u = -sol.gains[k] * x + sol.feedforward[k];
                    x = d.phi * x + d.gamma * u;
                    u_d.push(u);
                    x_d.push(x);
                }
                let w = spec.perturbation.as_ref().ok_or_else(|| {
                    DesignError::Unsupported(
                        "a perturbation design needs its regulator weights".into(),
                    )
                })?;
                let dp = dlq::discretize_lti(&a, &b, &diag4(&w.q), &diag2(&w.r), t_s)?;
                let (f, _) = dlq::regulator(&vec![dp; n_int], &diag4(&w.h))?;
                let (hold, _) = dlq::regulator_steady(&dp)?;
                (f, x_d, u_d, hold)
            }
        };

        let mut gain_flat = Vec::with_capacity(n_int * 8);
        let mut u_flat = Vec::with_capacity(n_int * 2);
        for k in 0..n_int {
            gain_flat.extend(
                (0..2)
                    .flat_map(|i| (0..4).map(move |j| (i, j)))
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
                .flat_map(|i| (0..4).map(move |j| (i, j)))
                .map(|(i, j)| hold[(i, j)])
                .collect(),
            estimator: None,
        });
        progress(done + 1, spec.periods_ns.len());
    }
    assemble_table(plant, spec, (4, 2, 0), t_final_ns, periods)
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
    use std::path::Path;

    fn max_position_gain(t: &GainTable, period_ms: u64) -> f64 {
        let p = t.period(period_ms * 1_000_000).unwrap();
        // K = [[k_x, 0, k_vx, 0], [0, k_y, 0, k_vy]]: the position entries of every interval.
        p.gain
            .chunks(8)
            .map(|k| k[0].abs().max(k[5].abs()))
            .fold(0.0, f64::max)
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
