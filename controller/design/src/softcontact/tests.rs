//! Tests of the soft-contact design on the shipped configs.

use super::*;
use crate::testing::parse_pair;
use std::path::Path;

fn shipped(name: &str) -> crate::testing::Sections {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap();
    parse_pair(&path, &text).unwrap()
}

fn design(name: &str) -> (crate::testing::Sections, PeriodDesign) {
    let cfg = shipped(name);
    let spec = cfg.design.clone().unwrap();
    let sc = spec.soft_contact.clone().unwrap();
    let t_final = common_final_time_ns(sc.duration_s, &spec.periods_ns).unwrap();
    let pd = design_period(
        &cfg.plant,
        &sc,
        spec.tracker.r[0],
        spec.periods_ns[0],
        t_final,
    )
    .unwrap();
    (cfg, pd)
}

const BOTH: [&str; 2] = [
    "linear-motor-soft-force.toml",
    "linear-motor-soft-position.toml",
];

#[test]
fn the_closed_loop_poles_are_the_prescribed_ones() {
    for name in BOTH {
        let (cfg, pd) = design(name);
        let sc = cfg.design.as_ref().unwrap().soft_contact.clone().unwrap();
        let t_s = cfg.controller.period.as_secs_f64();
        let closed = pd.phi - pd.gamma * pd.gain;
        let eig = DMatrix::from_fn(4, 4, |i, j| closed[(i, j)]).complex_eigenvalues();
        for s in &sc.poles_per_s {
            let z = (s * t_s).exp();
            let nearest = eig.iter().map(|e| (e - z).norm()).fold(f64::MAX, f64::min);
            assert!(nearest < 1e-8, "{name}: pole {z} missing from {eig}");
        }
        // And the gain is LQ-optimal for the placement's weights: the Riccati residual.
        let placed = place::place(
            &DMatrix::from_fn(4, 4, |i, j| pd.phi[(i, j)]),
            &DMatrix::from_fn(4, 1, |i, _| pd.gamma[i]),
            &DMatrix::from_element(1, 1, 1e-3),
            &sc.poles_per_s
                .iter()
                .map(|s| (s * t_s).exp())
                .collect::<Vec<_>>(),
        )
        .unwrap();
        let q_min = placed.q.clone().symmetric_eigen().eigenvalues.min();
        assert!(q_min > -1e-9 * placed.q.amax(), "Q >= 0: {q_min}");
    }
}

#[test]
fn the_predictors_are_stable_and_the_position_design_ignores_the_force_sensor() {
    let (_, force) = design("linear-motor-soft-force.toml");
    let (_, pos) = design("linear-motor-soft-position.toml");
    for pd in [&force, &pos] {
        let a = pd.phi - pd.h * pd.c;
        let abs = spectral_radius(DMatrix::from_fn(4, 4, |i, j| a[(i, j)]));
        assert!(abs < 1.0, "predictor |z| = {abs}");
    }
    assert!(pos.h.column(1).iter().all(|v| *v == 0.0), "{}", pos.h);
    assert!(force.h.column(1).iter().any(|v| *v != 0.0), "{}", force.h);
    // The same gain (the same poles and model) for both.
    assert!((force.gain - pos.gain).amax() < 1e-9 * force.gain.amax());
}

#[test]
fn the_reference_goes_from_rest_to_rest_just_beyond_the_barrier() {
    let d = MotorParams::BENCH.barrier_m;
    for name in BOTH {
        let (cfg, pd) = design(name);
        let sc = cfg.design.as_ref().unwrap().soft_contact.clone().unwrap();
        let first = pd.x_ref[0];
        assert_eq!(first, Vector4::zeros());
        let last = pd.x_ref.last().unwrap();
        assert!(
            (last[1] - (d + pd.delta_m)).abs() < 1e-6
                && (last[0] - last[1]).abs() < 1e-7
                && last[2].abs() < 1e-6
                && last[3].abs() < 1e-6,
            "{name}: {last}"
        );
        // The end point holds F_end under the position loop: S delta.
        let f_end = sc.force_loop.map_or(sc.preload_n, |f| f.approach_force_n);
        assert!((pd.stiffness_npm * pd.delta_m - f_end).abs() < 1e-9);
        // Within the plan bound, zero input at both ends.
        let bound = PLAN_FRACTION * MotorParams::BENCH.v_max;
        assert!(pd.u_ff.iter().all(|u| u.abs() <= bound));
        assert!(
            pd.u_ff[0].abs() < 1e-4 && pd.u_ff.last().unwrap().abs() < 1e-4,
            "{} {}",
            pd.u_ff[0],
            pd.u_ff.last().unwrap()
        );
    }
    // Without the force sensor the motion must end further beyond the barrier.
    let (_, force) = design("linear-motor-soft-force.toml");
    let (_, pos) = design("linear-motor-soft-position.toml");
    assert!(
        pos.delta_m > 3.0 * force.delta_m,
        "{} {}",
        pos.delta_m,
        force.delta_m
    );
}

#[test]
fn the_contact_stiffness_is_the_steady_state_in_contact() {
    // With the exact state (a predictor that reads the state perfectly: x_hat = x) the
    // steady state of the loop in contact is the closed form of step 5.
    let (cfg, pd) = design("linear-motor-soft-position.toml");
    let p = motor_params(&cfg.plant);
    let closed_form = static_stiffness_npm(&p, &pd.gain);
    let (ac, b) = (contact_model(&p).unwrap(), free_model(&p).1);
    let dc = dlq::discretize_lti(&ac, &b, &Matrix4::zeros(), &Matrix1::new(1.0), 0.002).unwrap();
    let gc = Vector4::from_column_slice(dc.gamma.as_slice());
    let closed = dc.phi - gc * pd.gain;
    let fe = pd.gain[0] + pd.gain[1];
    let x = (Matrix4::identity() - closed)
        .lu()
        .solve(&(gc * fe))
        .unwrap();
    assert!(
        (p.k_npm * (x[0] - x[1]) - closed_form).abs() < 1e-6 * closed_form,
        "{} vs {closed_form}",
        p.k_npm * (x[0] - x[1])
    );
    // The design's figure includes the predictor's bias in contact: another number.
    assert!((pd.stiffness_npm - closed_form).abs() > 1.0);
}

#[test]
fn in_contact_the_loop_with_its_force_loop_is_stable_and_a_fast_force_loop_is_refused() {
    for name in BOTH {
        let (_, pd) = design(name);
        let abs = pd.in_contact_abs.unwrap();
        assert!(abs < 1.0, "{name}: {abs}");
    }
    let cfg = shipped("linear-motor-soft-force.toml");
    let spec = cfg.design.clone().unwrap();
    let mut sc = spec.soft_contact.clone().unwrap();
    if let Some(f) = sc.force_loop.as_mut() {
        f.time_constant_s = 1e-4;
    }
    let t_final = common_final_time_ns(sc.duration_s, &spec.periods_ns).unwrap();
    let e = design_period(&cfg.plant, &sc, 1e-3, spec.periods_ns[0], t_final)
        .err()
        .unwrap();
    assert!(e.to_string().contains("in contact"), "{e}");
}

#[test]
fn bad_soft_contact_configs_are_refused_naming_the_field() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/linear-motor-soft-force.toml");
    let good = std::fs::read_to_string(&path).unwrap();
    let cases: &[(&str, &str, &str)] = &[
        (
            "preload_n = 2.0",
            "preload_n = -2.0",
            "design.soft_contact.preload_n",
        ),
        (
            "approach_force_n = 0.3 ",
            "approach_force_n = 3.0 ",
            "design.soft_contact.approach_force_n",
        ),
        (
            "contact_threshold_n = 0.12",
            "contact_threshold_n = 0.01",
            "design.soft_contact.contact_threshold_n",
        ),
        (
            "poles_per_s = [[-40.0, 0.0], ",
            "poles_per_s = [[0.9, 0.0], ",
            "design.soft_contact.poles_per_s[0]",
        ),
        (
            "xi = [0.0, 0.0, 1e-3, 1e-3]",
            "xi = [0.0, 1e-3]",
            "design.soft_contact.xi",
        ),
        (
            "theta = [4.1e-12, 4.08e-4]",
            "theta = [0.0, 4.08e-4]",
            "design.soft_contact.theta[0]",
        ),
        (
            "measure = \"encoder+force\"",
            "measure = \"encoder\"",
            "design.soft_contact.approach_force_n",
        ),
        (
            "measure = \"encoder+force\"",
            "measure = \"force\"",
            "measure",
        ),
        ("preload_n = 2.0", "preload_n = 2.0\nspeed = 1", "speed"),
        (
            "x0 = [0.0, 0.0, 0.0, 0.0]",
            "x0 = [0.0, 0.01, 0.0, 0.0]",
            "plant.x0",
        ),
        (
            "r = [1e-3]",
            "r = [1e-3]\nq = [1.0, 1.0, 0.0, 0.0]",
            "design.q",
        ),
    ];
    for (from, to, needle) in cases {
        assert!(good.contains(from), "case {from:?} does not apply");
        let text = good.replacen(from, to, 1);
        let err = parse_pair(&path, &text)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(err.contains(needle), "{err:?} does not name {needle:?}");
    }
}

#[test]
fn the_profile_is_rest_to_rest_with_four_vanishing_derivatives() {
    for tau in [0.0, 1.0] {
        let s = profile(tau);
        assert!((s[0] - tau).abs() < 1e-12);
        assert!(s[1..].iter().all(|v| v.abs() < 1e-9), "{s:?}");
    }
    // The derivative is the numerical one.
    let (t, h) = (0.37, 1e-6);
    let num = (profile(t + h)[0] - profile(t - h)[0]) / (2.0 * h);
    assert!((num - profile(t)[1]).abs() < 1e-6);
}
