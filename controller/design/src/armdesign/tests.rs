//! Tests of the arm designs: the report's models against the arm's Jacobians, both designs on
//! the nonlinear vertical arm, trajectory files, and the shipped configs.

use super::*;
use crate::hash::{design_hash, dynamics_hash};
use crate::linearize::numerical_jacobians;
use crate::spec::{LqgSpec, Weights};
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
pub(super) fn vertical(kind: DesignKind, periods_ms: &[u64]) -> (PlantConfig, DesignSpec) {
    let plant = PlantConfig::preset_defaults(Preset::ArmVertical, vec![0.5, 0.3, 0.0, 0.0]);
    let spec = DesignSpec {
        kind,
        table: PathBuf::from("unused.rctl"),
        periods_ns: periods_ms.iter().map(|p| p * 1_000_000).collect(),
        intervals: Vec::new(),
        substeps: 10,
        coulomb_feedforward: true,
        backlash_inertia: false,
        actuator_model: crate::spec::ActuatorModel::Reduced,
        input_delay_ns: 0,
        gramian_window: 4,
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
        meta: TrajectoryMeta::for_preset(plant.preset, dynamics_hash(plant)),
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
    traj.validate().unwrap();
    std::fs::write(&path, traj.to_csv()).unwrap();
    path
}

fn ibm_lqg() -> (PlantConfig, DesignSpec) {
    let plant = PlantConfig::preset_defaults(Preset::Ibm7535, vec![0.0; 4]);
    let spec = DesignSpec {
        kind: DesignKind::Lqg,
        table: PathBuf::from("unused.rctl"),
        periods_ns: vec![70_000_000],
        intervals: Vec::new(),
        substeps: 10,
        coulomb_feedforward: true,
        backlash_inertia: false,
        actuator_model: crate::spec::ActuatorModel::Reduced,
        input_delay_ns: 0,
        gramian_window: 4,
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
    let h0 = design_hash(&plant, &fspec).unwrap();
    let other = quintic_file(&plant, [0.0, 0.0], [2.5, 0.0], 2.52, 2e-3, "ibm-2.52.csv");
    assert_eq!(other, file);
    assert_ne!(h0, design_hash(&plant, &fspec).unwrap());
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
    let t = crate::design(&cfg.plant, &spec, |_, _| {}).unwrap();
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
    let t = crate::design(&cfg.plant, &spec, |_, _| {}).unwrap();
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
    let e = crate::design(&cfg.plant, cfg.design.as_ref().unwrap(), |_, _| {}).unwrap_err();
    assert!(matches!(e, DesignError::OutsideRegions { .. }), "{e}");
}

fn design(plant: &PlantConfig, spec: &DesignSpec) -> Result<GainTable, DesignError> {
    crate::design(plant, spec, |_, _| {})
}

/// The LQG compensator as the tick runs it (the estimate, `u = u0 - K_x (x^ - x0) -
/// K_u (u_(k-1) - u0_(k-1))` clamped, the prediction with `Gamma1`) on the nonlinear arm whose
/// input changes at `t_k + tau_s` (the previous one held before), from `x0(0) + offset`:
/// the RMS joint-angle error against the table's `x0` over the samples.
fn run_lqg_delayed(plant: &PlantConfig, p: &PeriodTable, tau_s: f64, offset: [f64; 2]) -> f64 {
    type M42 = SMatrix<f64, 4, 2>;
    let arm = nominal_arm(plant).unwrap();
    let b = plant.preset.input_bounds();
    let e = p.estimator.as_ref().unwrap();
    let t_s = p.period_s();
    let mut x = Vector4::from_column_slice(p.x_ref_at(0, 4));
    x[0] += offset[0];
    x[1] += offset[1];
    let (mut dx_hat, mut u_prev, mut u_ff_prev) =
        (Vector4::zeros(), Vector2::zeros(), Vector2::zeros());
    let mut sum = 0.0f64;
    for k in 0..p.horizon as usize {
        let xr = Vector4::from_column_slice(p.x_ref_at(k, 4));
        sum += (x[0] - xr[0]).powi(2) + (x[1] - xr[1]).powi(2);
        let kx = Gain::from_row_slice(p.gain_at(k, 4, 2));
        let ku = Matrix2::from_row_slice(p.gain_u_at(k, 2));
        let u_ff = Vector2::from_column_slice(p.u_ff_at(k, 2));
        let a = Matrix4::from_row_slice(e.phi_minus_hc_at(k, 4));
        let h = Matrix4::from_row_slice(e.h_at(k, 4, 4));
        let c = Matrix4::from_row_slice(e.c_at(k, 4, 4));
        let (g0, g1) = (
            M42::from_row_slice(e.gamma_at(k, 4, 2)),
            M42::from_row_slice(e.gamma1_at(k, 4, 2)),
        );
        let du_prev = u_prev - u_ff_prev;
        let dy = x - c * xr;
        let x_hat = xr + dx_hat;
        let mut u = u_ff - kx * (x_hat - xr) - ku * du_prev;
        for j in 0..2 {
            u[j] = u[j].clamp(-b[j], b[j]);
        }
        dx_hat = a * dx_hat + h * dy + g0 * (u - u_ff) + g1 * du_prev;
        let t_k = k as f64 * t_s;
        x = rk4_substeps(&arm, t_k, &x, &u_prev, tau_s, 10);
        x = rk4_substeps(&arm, t_k + tau_s, &x, &u, t_s - tau_s, 10);
        (u_prev, u_ff_prev) = (u, u_ff);
    }
    let xr = p.x_ref_at(p.horizon as usize, 4);
    sum += (x[0] - xr[0]).powi(2) + (x[1] - xr[1]).powi(2);
    (sum / (2.0 * (p.horizon as f64 + 1.0))).sqrt()
}

/// `[design] input_delay` on the LQG compensator: without it `K_u` and `Gamma1` are zero;
/// with half the period the table's `x0` is the response of the delayed model to `u0`, and its
/// compensator keeps the delayed nonlinear arm nearer its nominal than the undelayed design's.
#[test]
fn the_lqg_compensator_for_an_input_delay_beats_the_undelayed_one_on_the_delayed_arm() {
    let (plant, mut spec) = ibm_lqg();
    let undelayed = design(&plant, &spec).unwrap();
    let p0 = &undelayed.periods[0];
    assert_eq!(p0.input_delay_ns, 0);
    assert!(p0.gain_u.iter().chain(&p0.hold_gain_u).all(|v| *v == 0.0));
    assert!(
        p0.estimator
            .as_ref()
            .unwrap()
            .gamma1
            .iter()
            .all(|v| *v == 0.0)
    );
    let tau_s = 0.035;
    spec.input_delay_ns = 35_000_000;
    let delayed = design(&plant, &spec).unwrap();
    let p = &delayed.periods[0];
    assert_eq!(p.input_delay_ns, 35_000_000);
    assert!(p.gain_u.iter().any(|v| *v != 0.0));
    assert!(
        p.estimator
            .as_ref()
            .unwrap()
            .gamma1
            .iter()
            .any(|v| *v != 0.0)
    );
    // x0 is the delayed model's response to u0 (u0_{-1} = 0).
    let arm = nominal_arm(&plant).unwrap();
    let mut x = Vector4::from_column_slice(p.x_ref_at(0, 4));
    let mut u_prev = Vector2::zeros();
    for k in 0..p.horizon as usize {
        let u = Vector2::from_column_slice(p.u_ff_at(k, 2));
        let t_k = k as f64 * 0.07;
        x = rk4_substeps(&arm, t_k, &x, &u_prev, tau_s, 400);
        x = rk4_substeps(&arm, t_k + tau_s, &x, &u, 0.07 - tau_s, 400);
        u_prev = u;
        let want = Vector4::from_column_slice(p.x_ref_at(k + 1, 4));
        assert!((x - want).amax() < 1e-9, "k = {k}: {x} vs {want}");
    }
    let offset = [0.05, -0.05];
    let with = run_lqg_delayed(&plant, p, tau_s, offset);
    let without = run_lqg_delayed(&plant, p0, tau_s, offset);
    let nominal = run_lqg_delayed(&plant, p0, 0.0, offset);
    eprintln!(
        "LQG, 70 ms, tau = 35 ms: RMS angle error {with:.4e} rad (designed for tau), {without:.4e} (designed for 0; on the undelayed arm {nominal:.4e})"
    );
    assert!(with < without, "{with} not below {without}");
}

/// The table's law `u_k = u_ff_k - K_x (x_k - x_ref_k) - K_u (u_(k-1) - u_ff_(k-1))` on the
/// nonlinear arm whose input changes at `t_k + tau_s` (RK4, 10 sub-steps per piece), from the
/// reference's start displaced by `offset`, held there before: the RMS of the angle errors
/// against `nominal`'s grid (rad) over the samples.
fn run_delayed(
    plant: &PlantConfig,
    p: &PeriodTable,
    nominal: &PeriodTable,
    tau_s: f64,
    offset: [f64; 2],
) -> f64 {
    let arm = nominal_arm(plant).unwrap();
    let b = plant.preset.input_bounds();
    let t_s = p.period_s();
    let mut x = Vector4::from_column_slice(p.x_ref_at(0, 4));
    x[0] += offset[0];
    x[1] += offset[1];
    // Before the motion the approach held the arm at the start: the input that holds it there
    // (the tick's u_(k-1) and u_ff_(k-1) both), gravity's.
    let q0 = p.x_ref_at(0, 4);
    let hold = arm.gravity(q0[0], q0[1]);
    let (mut u_prev, mut u_ff_prev) = (hold, hold);
    let mut sum = 0.0f64;
    for k in 0..=p.horizon as usize {
        let xn = nominal.x_ref_at(k, 4);
        sum += (x[0] - xn[0]).powi(2) + (x[1] - xn[1]).powi(2);
        if k == p.horizon as usize {
            break;
        }
        let xr = Vector4::from_column_slice(p.x_ref_at(k, 4));
        let kx = Gain::from_row_slice(p.gain_at(k, 4, 2));
        let ku = Matrix2::from_row_slice(p.gain_u_at(k, 2));
        let u_ff = Vector2::from_column_slice(p.u_ff_at(k, 2));
        let mut u = u_ff - kx * (x - xr) - ku * (u_prev - u_ff_prev);
        for j in 0..2 {
            u[j] = u[j].clamp(-b[j], b[j]);
        }
        let t_k = k as f64 * t_s;
        if tau_s > 0.0 {
            x = rk4_substeps(&arm, t_k, &x, &u_prev, tau_s, 10);
        }
        x = rk4_substeps(&arm, t_k + tau_s, &x, &u, t_s - tau_s, 10);
        (u_prev, u_ff_prev) = (u, u_ff);
    }
    (sum / (2.0 * (p.horizon as f64 + 1.0))).sqrt()
}

/// `[design] input_delay` on the arm's LQ regulators (the perturbation controller and the
/// gravity regions, steady and finite-horizon): the reference stays the nominal, the
/// feed-forward of interval k is the nominal input's mean over `[t_k + tau, t_(k+1) + tau)`
/// (where it acts), the gains act on `[dx_k; du_(k-1)]`. On the vertical arm whose input comes
/// 0.4 T late, the design for it stays nearer the nominal motion than the design for no delay.
#[test]
fn the_arm_regulators_for_an_input_delay_beat_the_undelayed_ones_on_the_delayed_arm() {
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
        let (plant, mut spec) = vertical(kind, &[20]);
        let undelayed = design(&plant, &spec).unwrap();
        let p0 = &undelayed.periods[0];
        assert_eq!(p0.input_delay_ns, 0);
        assert!(p0.gain_u.iter().chain(&p0.hold_gain_u).all(|v| *v == 0.0));
        let tau_s = 0.008;
        spec.input_delay_ns = 8_000_000;
        let delayed = design(&plant, &spec).unwrap();
        let p = &delayed.periods[0];
        assert_eq!(p.input_delay_ns, 8_000_000);
        assert!(p.gain_u.iter().any(|v| *v != 0.0), "{name}");
        assert_eq!(p.x_ref, p0.x_ref, "{name}: the same reference");
        // The feed-forward is the nominal's mean over the window it acts on (Simpson's rule
        // on the quintic's inverse dynamics, checked against a finer rule of the same
        // input: the mean of the undelayed design's over the two intervals it straddles is
        // no check, so compare with the mean of a quarter-shifted grid's Simpson rule).
        let (arm, _) = (nominal_arm(&plant).unwrap(), ());
        let (nom, _) = Nominal::new(&arm, &plant, &spec).unwrap();
        for k in [0usize, 10, 50, 98] {
            let t_k = k as f64 * 0.02;
            let want = nom.window_input(t_k + tau_s, t_k + 0.02 + tau_s);
            let got = Vector2::from_column_slice(p.u_ff_at(k, 2));
            assert!((got - want).amax() < 1e-12, "{name} k = {k}");
            // ... and that mean is the one of the fine integral, to Simpson's accuracy.
            let fine: Vector2<f64> = (0..200)
                .map(|i| {
                    nom.window_input(
                        t_k + tau_s + i as f64 * 1e-4,
                        t_k + tau_s + (i + 1) as f64 * 1e-4,
                    )
                })
                .sum::<Vector2<f64>>()
                / 200.0;
            assert!(
                (got - fine).amax() < 1e-6 * (1.0 + fine.amax()),
                "{name} k = {k}: {got} vs {fine}"
            );
        }
        let offset = [0.0, 0.0];
        let with = run_delayed(&plant, p, p0, tau_s, offset);
        let without = run_delayed(&plant, p0, p0, tau_s, offset);
        let reference = run_delayed(&plant, p0, p0, 0.0, offset);
        eprintln!(
            "{name}, 20 ms, tau = 8 ms: RMS angle error from the nominal {with:.4e} rad (designed for tau), {without:.4e} (designed for 0; on the undelayed arm {reference:.4e})"
        );
        // Measured: about a tenth (5.2e-5 against 6.0e-4 rad for the perturbation controller).
        assert!(
            with < 0.25 * without,
            "{name}: {with} not below a quarter of {without}"
        );
    }
}

/// Issue 22, item 4, at design level: the LQG scenarios' reference is planned on their 70 ms
/// grid (`trajopt --period 70ms`), so the table is not time-scaled or resampled: its horizon is
/// the plan's 23 periods, each `u0_k` is the plan's input of period `k` exactly, and `u0_k`
/// applied open loop to the noise-free arm with the plant's RK4 (10 steps per period) ends at
/// the target (2.5, 0, 0, 0) within 1e-3 rad and 1e-3 rad/s (to 1e-8: the plant's RK4 is the
/// plan's). The resampled plan of before (25 intervals of 64.4 ms averaged onto 23 periods)
/// ended at (2.4841, -0.0351) rad, (-0.028, 0.109) rad/s.
#[test]
fn the_lqg_tables_ideal_input_applied_open_loop_ends_at_the_target() {
    for name in [
        "ibm7535-lqg-70ms.toml",
        "ibm7535-lqg-70ms-full.toml",
        "ibm7535-lqg-70ms-open-loop.toml",
    ] {
        let (path, text) = shipped(name);
        let cfg = crate::testing::parse_pair(&path, &text).unwrap();
        let spec = cfg.design.clone().unwrap();
        let t = design(&cfg.plant, &spec).unwrap();
        assert_eq!(t.header.t_final_ns, 1_610_000_000, "{name}");
        let p = t.period(70_000_000).unwrap();
        assert_eq!(p.horizon, 23, "{name}");
        let TrajectorySpec::File(file) = &spec.trajectory else {
            panic!("{name}: {:?}", spec.trajectory)
        };
        let plan = Trajectory::read_file(
            file,
            &crate::trajectory::Expect::for_preset(
                Preset::Ibm7535,
                Some(dynamics_hash(&cfg.plant)),
            ),
        )
        .unwrap();
        assert_eq!(plan.t_s.len(), 23 * 10 + 1, "{name}: 10 rows a period");
        let arm = nominal_arm(&cfg.plant).unwrap();
        let mut x = Vector4::zeros();
        for k in 0..23 {
            let u0 = p.u_ff_at(k, 2);
            assert_eq!(u0, &plan.u[10 * k][..], "{name}: u0_{k} is the plan's");
            x = rk4_substeps(
                &arm,
                k as f64 * 0.07,
                &x,
                &Vector2::new(u0[0], u0[1]),
                0.07,
                10,
            );
        }
        let target = Vector4::new(2.5, 0.0, 0.0, 0.0);
        let e = x - target;
        assert!(
            e.iter().all(|v| v.abs() < 1e-3),
            "{name}: ends at {x} (error {e})"
        );
        assert!(e.norm() < 1e-8, "{name}: {e}");
        // The table's final reference (the design's finer re-simulation) is there too.
        let x_end = Vector4::from_column_slice(p.x_ref_at(23, 4));
        assert!((x_end - target).norm() < 1e-6, "{name}: x0(t_f) {x_end}");
    }
}
