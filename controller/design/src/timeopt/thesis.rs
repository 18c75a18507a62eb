//! The thesis cases (time-optimal chapter section V.III, VI, Appendix B; LQG chapter [38]-[39];
//! tracker chapter (42), (44)) as tests.
//!
//! The plain tests run in debug in a few seconds each (coarser RK4 steps than the report);
//! `thesis_report` (ignored; run with `cargo test --release -p controller --lib
//! timeopt::thesis -- --ignored --nocapture`) prints every case at the fine resolution.

use super::bangbang::{self, BangBangOptions, BangBangSolution, Pattern};
use super::param::{self, InitialGuess, ParamOptions, ParamSolution};
use super::pmp::{self, PmpOptions, PmpReport};
use super::reference;
use super::{TimeOptError, Transfer};
use nalgebra::{Vector2, Vector4};
use plant_model::arm::{ArmParams, TwoLinkArm};
use plant_model::model::Dynamics;

fn rest_to(theta1: f64, theta2: f64) -> Transfer<4, 2> {
    Transfer {
        x0: Vector4::zeros(),
        xf: Vector4::new(theta1, theta2, 0.0, 0.0),
        bounds: Vector2::new(25.0, 9.0),
    }
}

fn pattern(s1: f64, s2: f64, k1: usize, k2: usize) -> Pattern<2> {
    Pattern {
        initial_signs: Vector2::new(s1, s2),
        switches: [k1, k2],
    }
}

/// Bang-bang search and the PMP test.
fn bang(
    arm: &TwoLinkArm,
    tr: &Transfer<4, 2>,
    p: &Pattern<2>,
    step: f64,
) -> Result<(BangBangSolution<2>, PmpReport), TimeOptError> {
    let opt = BangBangOptions {
        max_step_s: step,
        ..BangBangOptions::default()
    };
    let s = bangbang::solve(arm, tr, p, &opt)?;
    let r = pmp::test(arm, tr, &s, &PmpOptions::default())?;
    Ok((s, r))
}

/// Check a solution against an independent adaptive re-simulation: within the bounds and at
/// `x_f` within the reported terminal error (plus the integrators' own error).
fn check_bang(arm: &TwoLinkArm, tr: &Transfer<4, 2>, s: &BangBangSolution<2>) {
    let pieces = s.pieces();
    for (u, _) in &pieces {
        assert!(u[0].abs() <= tr.bounds[0] && u[1].abs() <= tr.bounds[1]);
    }
    let x = resim(arm, tr, &pieces);
    assert!(
        (x - tr.xf).norm() <= s.terminal_error + 1e-7,
        "{} > {}",
        (x - tr.xf).norm(),
        s.terminal_error
    );
}

fn check_param<D: Dynamics<4, 2>>(model: &D, tr: &Transfer<4, 2>, s: &ParamSolution<4, 2>) {
    let n = s.u.len() as f64;
    let pieces: Vec<_> = s.u.iter().map(|u| (*u, s.t_final_s / n)).collect();
    for u in &s.u {
        assert!(
            u[0].abs() <= tr.bounds[0] && u[1].abs() <= tr.bounds[1],
            "{u}"
        );
    }
    let x = resim(model, tr, &pieces);
    assert!(
        (x - tr.xf).norm() <= s.terminal_error + 1e-7,
        "{} > {}",
        (x - tr.xf).norm(),
        s.terminal_error
    );
}

/// Dormand-Prince at tolerances of its own (not those of the solver's check).
fn resim<D: Dynamics<4, 2>>(
    model: &D,
    tr: &Transfer<4, 2>,
    pieces: &[(Vector2<f64>, f64)],
) -> Vector4<f64> {
    use plant_model::integrate::{Dopri5, Tolerances};
    let mut x = tr.x0;
    let mut t = 0.0;
    for (u, len) in pieces {
        let mut d = Dopri5::new(Tolerances {
            rtol: 1e-10,
            atol: 1e-12,
        })
        .unwrap();
        x = d.integrate(model, t, &x, u, t + len, |_, _| {}).unwrap();
        t += len;
    }
    x
}

#[test]
fn a0_0975_is_bang_bang_time_optimal_and_parameterization_is_close() {
    let arm = TwoLinkArm::new(ArmParams::IBM7535);
    let tr = rest_to(0.975, 0.0);
    let (s, r) = bang(&arm, &tr, &pattern(1.0, -1.0, 1, 2), 4e-3).unwrap();
    // Figure 3: u1 switches at 0.5423 s, u2 at 0.088 s and 0.588 s, t_f = 1.085 s.
    assert!((s.t_final_s - 1.085).abs() < 0.01, "{s:?}");
    assert!((s.switch_times[0][0] - 0.5423).abs() < 0.01, "{s:?}");
    assert!((s.switch_times[1][0] - 0.088).abs() < 0.01, "{s:?}");
    assert!((s.switch_times[1][1] - 0.588).abs() < 0.01, "{s:?}");
    assert!(r.satisfied, "{r:?}");
    assert_eq!(r.rank, 4);
    check_bang(&arm, &tr, &s);
    // Control parameterization with 20 intervals, seeded with the bang-bang control sampled
    // onto the intervals: at or slightly above it (thesis 1.095 s).
    let n = 20;
    let h = s.t_final_s / n as f64;
    let guess = InitialGuess::Controls {
        u: (0..n)
            .map(|k| s.mean_input(k as f64 * h, (k + 1) as f64 * h))
            .collect(),
        t_final_s: s.t_final_s,
    };
    let opt = ParamOptions {
        intervals: n,
        substeps: 5,
        ..ParamOptions::default()
    };
    let p = param::solve(&arm, &tr, &opt, &guess).unwrap();
    assert!(p.converged);
    assert!(
        p.t_final_s >= s.t_final_s - 1e-3,
        "{} < {}",
        p.t_final_s,
        s.t_final_s
    );
    assert!(p.t_final_s < s.t_final_s + 0.02, "{}", p.t_final_s);
    check_param(&arm, &tr, &p);
}

#[test]
fn a0_15_fails_the_test_and_parameterization_beats_it() {
    let arm = TwoLinkArm::new(ArmParams::IBM7535);
    let tr = rest_to(1.5, 0.0);
    let (s, r) = bang(&arm, &tr, &pattern(1.0, -1.0, 1, 2), 4e-3).unwrap();
    // Figure 4: t_f = 1.28 s, and the switching functions do not regenerate the control.
    assert!((s.t_final_s - 1.28).abs() < 0.02, "{s:?}");
    assert!(!r.satisfied, "{r:?}");
    check_bang(&arm, &tr, &s);
    // Seeded with the 4-switch (A1-type) bang-bang control sampled onto the intervals, to keep
    // the debug run short; `a0_15_parameterization_from_the_default_start` (ignored, about 1.4 s
    // in release, a minute in debug) finds 1.2244 s from the default multi-start.
    let (a1, _) = bang(&arm, &tr, &pattern(1.0, -1.0, 2, 2), 4e-3).unwrap();
    let n = 20;
    let h = a1.t_final_s / n as f64;
    let guess = InitialGuess::Controls {
        u: (0..n)
            .map(|k| a1.mean_input(k as f64 * h, (k + 1) as f64 * h))
            .collect(),
        t_final_s: a1.t_final_s,
    };
    let opt = ParamOptions {
        intervals: n,
        substeps: 5,
        ..ParamOptions::default()
    };
    let p = param::solve(&arm, &tr, &opt, &guess).unwrap();
    // Thesis: 1.225 s against 1.28 s.
    assert!(
        p.t_final_s < s.t_final_s - 0.02,
        "{} vs {}",
        p.t_final_s,
        s.t_final_s
    );
    check_param(&arm, &tr, &p);
}

#[test]
#[ignore = "a minute in debug: cargo test --release -p controller --lib timeopt::thesis -- --ignored"]
fn a0_15_parameterization_from_the_default_start() {
    let arm = TwoLinkArm::new(ArmParams::IBM7535);
    let tr = rest_to(1.5, 0.0);
    let opt = ParamOptions {
        intervals: 20,
        substeps: 10,
        ..ParamOptions::default()
    };
    let p = param::solve(&arm, &tr, &opt, &InitialGuess::Default).unwrap();
    assert!(p.t_final_s < 1.26, "{}", p.t_final_s);
    check_param(&arm, &tr, &p);
}

fn print_bang(name: &str, s: &BangBangSolution<2>, r: &PmpReport) {
    println!(
        "{name}: t_f {:.5} s, switches {:?}, terminal error {:.2e} (rk4 {:.2e}, adaptive {:.2e}), \
         {} iterations, {:.3} s",
        s.t_final_s,
        s.switch_times,
        s.terminal_error,
        s.terminal_error_rk4,
        s.terminal_error_adaptive,
        s.iterations,
        s.seconds
    );
    println!(
        "  PMP: satisfied {}, rank {}/{} (augmented {}), residual {:.2e}, sv {:?}, mismatch {:.3e} \
         at {:.4} s input {}, max|H| {:.2e}, extra zero crossings {:?}, reversals {:?}, \
         costate0 {:?}",
        r.satisfied,
        r.rank,
        r.conditions,
        r.rank_augmented,
        r.residual,
        r.singular_values,
        r.max_mismatch,
        r.mismatch_time_s,
        r.mismatch_input,
        r.max_abs_hamiltonian,
        r.extra_zero_crossings,
        r.velocity_reversals,
        r.costate0
    );
}

fn print_param(name: &str, p: &ParamSolution<4, 2>) {
    println!(
        "{name}: t_f {:.5} s, terminal error {:.2e} (rk4 {:.2e}, adaptive {:.2e}), {} iterations, \
         {:.3} s, converged {}, max |v| {:?}",
        p.t_final_s,
        p.terminal_error,
        p.terminal_error_rk4,
        p.terminal_error_adaptive,
        p.iterations,
        p.seconds,
        p.converged,
        p.max_velocity
    );
}

#[test]
#[ignore = "the full report, in release: cargo test --release -p controller --lib timeopt::thesis -- --ignored --nocapture"]
fn thesis_report() {
    let arm = TwoLinkArm::new(ArmParams::IBM7535);
    let fric = TwoLinkArm::new(ArmParams::IBM7535_FRICTION);
    let step = 1e-3;
    for (name, th1, th2, pat, model) in [
        ("A0 0.975", 0.975, 0.0, pattern(1.0, -1.0, 1, 2), &arm),
        ("A0 1.5", 1.5, 0.0, pattern(1.0, -1.0, 1, 2), &arm),
        ("A1 1.0", 1.0, 0.0, pattern(1.0, -1.0, 2, 2), &arm),
        ("A1 1.5", 1.5, 0.0, pattern(1.0, -1.0, 2, 2), &arm),
        (
            "B0",
            0.76,
            -std::f64::consts::TAU,
            pattern(1.0, -1.0, 3, 1),
            &arm,
        ),
        (
            "B0 (u1 -)",
            0.76,
            -std::f64::consts::TAU,
            pattern(-1.0, -1.0, 3, 1),
            &arm,
        ),
        (
            "B0 friction",
            0.76,
            -std::f64::consts::TAU,
            pattern(1.0, -1.0, 3, 1),
            &fric,
        ),
        (
            "B0 friction (u1 -)",
            0.76,
            -std::f64::consts::TAU,
            pattern(-1.0, -1.0, 3, 1),
            &fric,
        ),
    ] {
        let tr = rest_to(th1, th2);
        match bang(model, &tr, &pat, step) {
            Ok((s, r)) => {
                print_bang(name, &s, &r);
                check_bang(model, &tr, &s);
            }
            Err(e) => println!("{name}: {e}"),
        }
    }
    for (name, th1, model) in [
        ("param 0.975", 0.975, &arm),
        ("param 1.5", 1.5, &arm),
        ("param 1.0", 1.0, &arm),
        ("param 0.975 friction", 0.975, &fric),
    ] {
        let tr = rest_to(th1, 0.0);
        let opt = ParamOptions {
            intervals: 20,
            substeps: 10,
            ..ParamOptions::default()
        };
        match param::solve(model, &tr, &opt, &InitialGuess::Default) {
            Ok(p) => {
                print_param(name, &p);
                check_param(model, &tr, &p);
            }
            Err(e) => println!("{name}: {e}"),
        }
    }
    // Seeded from the bang-bang solution.
    let tr = rest_to(0.975, 0.0);
    if let Ok((s, _)) = bang(&arm, &tr, &pattern(1.0, -1.0, 1, 2), step) {
        let n = 20;
        let u = (0..n)
            .map(|k| {
                let h = s.t_final_s / n as f64;
                s.mean_input(k as f64 * h, (k + 1) as f64 * h)
            })
            .collect();
        let opt = ParamOptions {
            intervals: n,
            substeps: 10,
            ..ParamOptions::default()
        };
        let guess = InitialGuess::Controls {
            u,
            t_final_s: s.t_final_s,
        };
        if let Ok(p) = param::solve(&arm, &tr, &opt, &guess) {
            print_param("param 0.975 from bang-bang", &p);
        }
    }
    // The X-Y table with the conservative bounds (42) and (44), 0.6 m and 0.4 m.
    for bound in [5.0, 8.0, 10.0] {
        let opt = ParamOptions {
            intervals: 20,
            substeps: 10,
            ..ParamOptions::default()
        };
        match reference::xy_conservative_motion([0.6, 0.4], bound, &opt) {
            Ok(p) => print_param(&format!("xy {bound} A"), &p),
            Err(e) => println!("xy {bound} A: {e}"),
        }
    }
}
