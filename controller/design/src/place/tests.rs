//! Tests of the optimal pole placement, against the digital LQ recursion of [`crate::dlq`].

use super::*;
use crate::dlq::{self, Discretized};
use nalgebra::SMatrix;

fn c(re: f64, im: f64) -> C64 {
    C64::new(re, im)
}

fn dm(rows: &[&[f64]]) -> DMatrix<f64> {
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn rel_err(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    (a - b).amax() / b.amax().max(f64::MIN_POSITIVE)
}

/// The independent check: the digital LQ tools' discrete Riccati solver
/// ([`dlq::regulator_steady`], the recursion from `S = 0`) on `(G, H, Q, R)`.
fn dare<const N: usize, const M: usize>(
    g: &DMatrix<f64>,
    h: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let d = Discretized::<N, M> {
        phi: SMatrix::from_fn(|i, j| g[(i, j)]),
        gamma: SMatrix::from_fn(|i, j| h[(i, j)]),
        qk: SMatrix::from_fn(|i, j| q[(i, j)]),
        mk: SMatrix::zeros(),
        rk: SMatrix::from_fn(|i, j| r[(i, j)]),
    };
    let (f, s) = dlq::regulator_steady(&d).expect("the Riccati recursion converges");
    (
        DMatrix::from_fn(M, N, |i, j| f[(i, j)]),
        DMatrix::from_fn(N, N, |i, j| s[(i, j)]),
    )
}

/// The stabilizing solution by the same solver's step ([`dlq::riccati_step`]) iterated from
/// a large `S`: needed when an unstable mode is mirrored at zero weight (then `(Q, G)` is
/// not detectable and the recursion from `S = 0` stays on the non-stabilizing solution).
fn dare_from_above<const N: usize, const M: usize>(
    g: &DMatrix<f64>,
    h: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s0: f64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let d = Discretized::<N, M> {
        phi: SMatrix::from_fn(|i, j| g[(i, j)]),
        gamma: SMatrix::from_fn(|i, j| h[(i, j)]),
        qk: SMatrix::from_fn(|i, j| q[(i, j)]),
        mk: SMatrix::zeros(),
        rk: SMatrix::from_fn(|i, j| r[(i, j)]),
    };
    let mut s = SMatrix::<f64, N, N>::identity() * s0;
    for _ in 0..100_000 {
        let (_, s_new, _) = dlq::riccati_step(0, &d, &s).unwrap();
        let change = (s_new - s).amax();
        s = s_new;
        if change <= 1e-14 * s.amax() {
            break;
        }
    }
    let (f, _, _) = dlq::riccati_step(0, &d, &s).unwrap();
    (
        DMatrix::from_fn(M, N, |i, j| f[(i, j)]),
        DMatrix::from_fn(N, N, |i, j| s[(i, j)]),
    )
}

/// Everything a design must satisfy, checked independently: `Q = Q' >= 0`, the DARE with
/// `(Q, R)` gives back `F` and `P`, and `G - H F_dare` has the prescribed poles.
/// Returns the worst relative errors `(F, P, poles)`.
fn verify<const N: usize, const M: usize>(
    g: &DMatrix<f64>,
    h: &DMatrix<f64>,
    r: &DMatrix<f64>,
    poles: &[C64],
    tol: f64,
) -> (Placement, [f64; 3]) {
    let d = place(g, h, r, poles).unwrap_or_else(|e| panic!("{e}"));
    assert!((&d.q - d.q.transpose()).amax() <= 1e-14 * d.q.amax().max(1.0));
    let q_min = d.q.clone().symmetric_eigenvalues().min();
    assert!(
        q_min >= -1e-10 * d.q.amax().max(f64::MIN_POSITIVE),
        "Q has the eigenvalue {q_min:e}: {}",
        d.q
    );
    let (f, p) = dare::<N, M>(g, h, &d.q, r);
    let ef = rel_err(&d.f, &f);
    let ep = rel_err(&d.p, &p);
    let eig: Vec<C64> = (g - h * &f).complex_eigenvalues().iter().copied().collect();
    let (_, epoles) = match_poles(poles, &eig);
    assert!(
        ef <= tol && ep <= tol && epoles <= tol,
        "F {ef:e}, P {ep:e}, poles {epoles:e} (tolerance {tol:e})\nF = {}F_dare = {}",
        d.f,
        f
    );
    let (_, ach) = match_poles(poles, &d.achieved);
    assert!(ach <= tol, "achieved poles off by {ach:e}");
    (d, [ef, ep, epoles])
}

fn reals(z: &[f64]) -> Vec<C64> {
    z.iter().map(|x| c(*x, 0.0)).collect()
}

fn pair(re: f64, im: f64) -> [C64; 2] {
    [c(re, im), c(re, -im)]
}

#[test]
fn corollary_2_the_scalar_case_in_closed_form() {
    // x+ = g x + h u, r, target mu: s = h^2/r, p = (g/mu - 1)/s, q = p (1 - g mu) (46a),
    // F = h p g / (r + h^2 p) = (g - mu)/h.
    let (g, h, r, mu) = (0.9, 0.5, 2.0, 0.6);
    let d = place(&dm(&[&[g]]), &dm(&[&[h]]), &dm(&[&[r]]), &[c(mu, 0.0)]).unwrap();
    let s = h * h / r;
    let p = (g / mu - 1.0) / s;
    let q = p * (1.0 - g * mu);
    assert!((p - 4.0).abs() < 1e-14 && (q - 1.84).abs() < 1e-14);
    assert!((d.p[(0, 0)] - p).abs() < 1e-14 * p, "P = {}", d.p);
    assert!((d.q[(0, 0)] - q).abs() < 1e-14 * q, "Q = {}", d.q);
    assert!((d.f[(0, 0)] - (g - mu) / h).abs() < 1e-14, "F = {}", d.f);
    let (ps, qs) = scalar_weights(g, mu, s);
    assert!((ps - d.p[(0, 0)]).abs() < 1e-14 * p && (qs - d.q[(0, 0)]).abs() < 1e-14 * q);
    // The scalar Riccati equation (23d) holds: p = g^2 p - (g p h)^2/(r + h^2 p) + q.
    let res = g * g * p - (g * p * h).powi(2) / (r + h * h * p) + q - p;
    assert!(res.abs() < 1e-14, "residual {res}");
    verify::<1, 1>(
        &dm(&[&[g]]),
        &dm(&[&[h]]),
        &dm(&[&[r]]),
        &[c(mu, 0.0)],
        1e-12,
    );
    // Two inputs: h = [0.5, 0.3], R = diag(2, 1): s = h R^-1 h' = 0.125 + 0.09.
    let (hh, rr) = (dm(&[&[0.5, 0.3]]), dm(&[&[2.0, 0.0], &[0.0, 1.0]]));
    let (d, _) = verify::<1, 2>(&dm(&[&[g]]), &hh, &rr, &[c(mu, 0.0)], 1e-12);
    let (p2, q2) = scalar_weights(g, mu, 0.215);
    assert!((d.p[(0, 0)] - p2).abs() < 1e-14 * p2 && (d.q[(0, 0)] - q2).abs() < 1e-14 * q2);
    // A negative pole moves on its side of the origin: -0.8 -> -0.3.
    let (d, _) = verify::<1, 1>(
        &dm(&[&[-0.8]]),
        &dm(&[&[1.0]]),
        &dm(&[&[1.0]]),
        &[c(-0.3, 0.0)],
        1e-12,
    );
    assert!((d.q[(0, 0)] - scalar_weights(-0.8, -0.3, 1.0).1).abs() < 1e-14);
}

#[test]
fn an_unstable_pole_mirrored_at_zero_weight() {
    // lambda = 2 -> mu = 1/2: lambda mu = 1, q = 0, p = (lambda/mu - 1)/s = 3.
    let (g, h, r) = (dm(&[&[2.0]]), dm(&[&[1.0]]), dm(&[&[1.0]]));
    let d = place(&g, &h, &r, &[c(0.5, 0.0)]).unwrap();
    assert_eq!(d.q[(0, 0)], 0.0);
    assert!((d.p[(0, 0)] - 3.0).abs() < 1e-14 && (d.f[(0, 0)] - 1.5).abs() < 1e-14);
    // Q = 0 leaves the mode undetectable: the recursion from S = 0 stays at S = 0 (F = 0,
    // unstable); from above it reaches the stabilizing solution, which is the design.
    let (f0, _) = dare::<1, 1>(&g, &h, &d.q, &r);
    assert_eq!(f0[(0, 0)], 0.0);
    let (f, p) = dare_from_above::<1, 1>(&g, &h, &d.q, &r, 100.0);
    assert!(rel_err(&d.f, &f) < 1e-12 && rel_err(&d.p, &p) < 1e-12);
    // In a 3-state system with one unstable mode mirrored and the others moved.
    let g = dm(&[&[1.5, 0.2, 0.0], &[0.0, 0.8, 0.1], &[0.0, 0.0, 0.5]]);
    let h = dm(&[&[0.3], &[0.5], &[1.0]]);
    let r = dm(&[&[0.7]]);
    let poles = reals(&[1.0 / 1.5, 0.6, 0.4]);
    let d = place(&g, &h, &r, &poles).unwrap();
    let (f, p) = dare_from_above::<3, 1>(&g, &h, &d.q, &r, 1e3);
    assert!(
        rel_err(&d.f, &f) < 1e-9 && rel_err(&d.p, &p) < 1e-9,
        "{} vs {}",
        d.f,
        f
    );
    let (_, e) = match_poles(
        &poles,
        &(&g - &h * &f)
            .complex_eigenvalues()
            .iter()
            .copied()
            .collect::<Vec<_>>(),
    );
    assert!(e < 1e-9, "poles off by {e}");
}

#[test]
fn order_2_one_input_real_complex_and_two_reals_into_a_pair() {
    let g = dm(&[&[0.9, 0.2], &[0.0, 0.7]]);
    let h = dm(&[&[0.0], &[1.0]]);
    let r = dm(&[&[0.5]]);
    let (d, _) = verify::<2, 1>(&g, &h, &r, &reals(&[0.6, 0.4]), 1e-10);
    assert_eq!(d.steps.len(), 2, "two 1x1 steps: {:?}", d.steps);
    // Two real open-loop poles to a complex pair: one 2x2 step (Corollary 1).
    let (d, _) = verify::<2, 1>(&g, &h, &r, &pair(0.6, 0.2), 1e-10);
    assert_eq!(d.steps.len(), 1);
    assert_eq!(d.steps[0].from.len(), 2);
    // Keeping a pole: 0.7 stays, with no weight on its mode.
    let (d, _) = verify::<2, 1>(&g, &h, &r, &reals(&[0.5, 0.7]), 1e-10);
    assert_eq!(d.steps.len(), 1);
    assert_eq!(d.achieved.len(), 2);
    assert!(
        (d.achieved[1] - c(0.7, 0.0)).norm() < 1e-12,
        "request order: {:?}",
        d.achieved
    );
}

#[test]
fn two_reals_in_one_2x2_step_where_1x1_steps_cannot() {
    // 0.9, 0.5 -> 0.6, 0.55: each 1x1 grouping sends 0.5 up (mu/lambda > 1).
    let g = dm(&[&[0.9, 0.3], &[0.0, 0.5]]);
    let h = dm(&[&[0.2], &[1.0]]);
    let r = dm(&[&[1.0]]);
    let (d, _) = verify::<2, 1>(&g, &h, &r, &reals(&[0.6, 0.55]), 1e-10);
    assert_eq!(d.steps.len(), 1);
    assert_eq!(d.steps[0].from.len(), 2, "{:?}", d.steps);
}

#[test]
fn the_grouping_search_finds_the_feasible_assignment() {
    // 2.0 -> 0.55 violates lambda mu <= 1 (1.1); 2.0 -> 0.4 and 0.6 -> 0.55 work.
    let g = dm(&[&[2.0, 1.0], &[0.0, 0.6]]);
    let h = dm(&[&[1.0], &[1.0]]);
    let r = dm(&[&[1.0]]);
    let poles = reals(&[0.55, 0.4]);
    let d = place(&g, &h, &r, &poles).unwrap();
    let moved: Vec<(f64, f64)> = d.steps.iter().map(|s| (s.from[0].re, s.to[0].re)).collect();
    assert!(moved.contains(&(2.0, 0.4)), "{moved:?}");
    let (f, p) = dare::<2, 1>(&g, &h, &d.q, &r);
    assert!(rel_err(&d.f, &f) < 1e-10 && rel_err(&d.p, &p) < 1e-10);
}

#[test]
fn double_integrator_a_repeated_open_loop_pole_as_one_2x2_step() {
    // The sampled double integrator (a Jordan block at 1), T = 0.1 s.
    let t = 0.1;
    let g = dm(&[&[1.0, t], &[0.0, 1.0]]);
    let h = dm(&[&[t * t / 2.0], &[t]]);
    let r = dm(&[&[0.5]]);
    for poles in [pair(0.8, 0.1).to_vec(), reals(&[0.7, 0.5])] {
        let (d, e) = verify::<2, 1>(&g, &h, &r, &poles, 1e-10);
        assert_eq!(d.steps.len(), 1, "{e:?}");
    }
}

#[test]
fn order_2_two_inputs_rank_two_steps() {
    let g = dm(&[&[0.8, 0.3], &[-0.3, 0.8]]);
    let h = dm(&[&[1.0, 0.2], &[0.1, 0.7]]);
    let r = dm(&[&[1.0, 0.1], &[0.1, 0.5]]);
    verify::<2, 2>(&g, &h, &r, &pair(0.5, 0.15), 1e-8);
    verify::<2, 2>(&g, &h, &r, &reals(&[0.6, 0.3]), 1e-8);
    // Two reals with two inputs, to reals and (a non-normal block) to a pair.
    let g = dm(&[&[0.95, 0.8], &[0.0, 0.6]]);
    verify::<2, 2>(&g, &h, &r, &reals(&[0.5, 0.3]), 1e-8);
    verify::<2, 2>(&g, &h, &r, &pair(0.6, 0.05), 1e-8);
}

#[test]
fn order_3_one_and_two_inputs_real_complex_mixed() {
    // A lightly damped pair and an unstable real pole.
    let g = dm(&[&[0.8, 0.3, 0.0], &[-0.3, 0.8, 0.1], &[0.0, 0.0, 1.2]]);
    let h1 = dm(&[&[0.0], &[0.5], &[1.0]]);
    let r1 = dm(&[&[0.3]]);
    verify::<3, 1>(
        &g,
        &h1,
        &r1,
        &[pair(0.6, 0.2).as_slice(), &reals(&[0.5])].concat(),
        1e-8,
    );
    verify::<3, 1>(&g, &h1, &r1, &reals(&[0.7, 0.5, 0.3]), 1e-8);
    let h2 = dm(&[&[1.0, 0.0], &[0.5, 0.3], &[0.0, 1.0]]);
    let r2 = dm(&[&[1.0, 0.0], &[0.0, 2.0]]);
    verify::<3, 2>(
        &g,
        &h2,
        &r2,
        &[pair(0.6, 0.2).as_slice(), &reals(&[0.5])].concat(),
        1e-8,
    );
    verify::<3, 2>(&g, &h2, &r2, &reals(&[0.7, 0.5, 0.3]), 1e-8);
}

/// The linear motor of the report (52)-(53) (preset parameters), sampled at 10 ms.
fn linear_motor() -> (DMatrix<f64>, DMatrix<f64>) {
    let a = nalgebra::Matrix4::new(
        0.0, 0.0, 1.0, 0.0, //
        0.0, 0.0, 0.0, 1.0, //
        -1000.0, 1000.0, -27.0, 0.0, //
        2000.0, -2000.0, 0.0, -4.0,
    );
    let b = nalgebra::Vector4::new(0.0, 0.0, 2.5, 0.0);
    let d = dlq::discretize_lti(
        &a,
        &b,
        &nalgebra::Matrix4::zeros(),
        &nalgebra::Matrix1::new(1.0),
        0.01,
    )
    .unwrap();
    (
        DMatrix::from_fn(4, 4, |i, j| d.phi[(i, j)]),
        DMatrix::from_fn(4, 1, |i, j| d.gamma[(i, j)]),
    )
}

/// `exp(s T)` of continuous poles, T = 10 ms.
fn z_of(s: &[C64]) -> Vec<C64> {
    s.iter().map(|s| (s * 0.01).exp()).collect()
}

#[test]
fn order_4_one_input_the_linear_motor() {
    let (g, h) = linear_motor();
    let r = dm(&[&[1e-3]]);
    // Mixed: two reals and a better damped pair.
    let mixed = z_of(&[
        c(-20.0, 0.0),
        c(-30.0, 0.0),
        c(-25.0, 50.0),
        c(-25.0, -50.0),
    ]);
    verify::<4, 1>(&g, &h, &r, &mixed, 1e-8);
    // Two complex pairs.
    let complex = z_of(&[
        c(-25.0, 15.0),
        c(-25.0, -15.0),
        c(-25.0, 55.0),
        c(-25.0, -55.0),
    ]);
    verify::<4, 1>(&g, &h, &r, &complex, 1e-8);
    // All real: the spring pair needs fast real poles (to two slow ones no Q_i >= 0 exists).
    let real = z_of(&[c(-10.0, 0.0), c(-20.0, 0.0), c(-40.0, 0.0), c(-100.0, 0.0)]);
    verify::<4, 1>(&g, &h, &r, &real, 1e-8);
}

#[test]
fn order_4_two_inputs_the_xy_table_with_its_double_pole() {
    // Two axes: each a mass with viscous friction; sampled, the free motions give the
    // eigenvalue 1 twice (diagonalizable, controllable with two inputs: one 2x2 step).
    let (a, b) =
        plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE).linear_part();
    let d = dlq::discretize_lti(
        &a,
        &b,
        &nalgebra::Matrix4::zeros(),
        &nalgebra::Matrix2::identity(),
        0.1,
    )
    .unwrap();
    let g = DMatrix::from_fn(4, 4, |i, j| d.phi[(i, j)]);
    let h = DMatrix::from_fn(4, 2, |i, j| d.gamma[(i, j)]);
    let r = dm(&[&[1.0, 0.0], &[0.0, 1.0]]);
    verify::<4, 2>(&g, &h, &r, &reals(&[0.8, 0.75, 0.5, 0.4]), 1e-8);
    verify::<4, 2>(&g, &h, &r, &reals(&[0.9, 0.7, 0.6, 0.3]), 1e-8);
    // A generic 4-state, 2-input system with two complex pairs.
    let g = dm(&[
        &[0.9, 0.3, 0.0, 0.1],
        &[-0.3, 0.9, 0.2, 0.0],
        &[0.0, 0.0, 0.6, 0.5],
        &[0.0, 0.0, -0.5, 0.6],
    ]);
    let h = dm(&[&[0.0, 0.1], &[1.0, 0.0], &[0.2, 0.3], &[0.0, 1.0]]);
    let r = dm(&[&[2.0, 0.3], &[0.3, 1.0]]);
    verify::<4, 2>(
        &g,
        &h,
        &r,
        &[pair(0.7, 0.2).as_slice(), &pair(0.4, 0.3)].concat(),
        1e-8,
    );
    verify::<4, 2>(
        &g,
        &h,
        &r,
        &[pair(0.7, 0.2).as_slice(), &reals(&[0.5, 0.3])].concat(),
        1e-8,
    );
}

#[test]
fn misprint_50d_r_in_place_of_r_i_is_not_the_lq_gain() {
    // Two 1x1 steps by hand on G = [[0.9, 0.2], [0, 0.6]]: 0.9 -> 0.5, then 0.6 -> 0.3.
    let g = dm(&[&[0.9, 0.2], &[0.0, 0.6]]);
    let h = dm(&[&[0.4], &[1.0]]);
    let r = dm(&[&[0.8]]);
    let step =
        |gi: &DMatrix<f64>, ri: &DMatrix<f64>, lambda: f64, mu: f64, r_gain: &DMatrix<f64>| {
            let (v, _) = left_subspace(gi, &[c(lambda, 0.0)]).unwrap();
            let b = h.transpose() * &v;
            let s = b[(0, 0)] * b[(0, 0)] / ri[(0, 0)];
            let (p, _) = scalar_weights(lambda, mu, s);
            let pi = &v * p * v.transpose();
            let qi = {
                let w = ri + h.transpose() * &pi * &h;
                let fi = w.clone().try_inverse().unwrap() * h.transpose() * &pi * gi;
                &pi - gi.transpose() * &pi * (gi - &h * fi)
            };
            let fi = (r_gain + h.transpose() * &pi * &h).try_inverse().unwrap()
                * h.transpose()
                * &pi
                * gi;
            (pi, qi, fi)
        };
    // Lemma 1: F_2 with R_2 = R + H'P_1 H.
    let (p1, q1, f1) = step(&g, &r, 0.9, 0.5, &r);
    let g2 = &g - &h * &f1;
    let r2 = &r + h.transpose() * &p1 * &h;
    let (_, q2, f2) = step(&g2, &r2, 0.6, 0.3, &r2);
    let q = &q1 + &q2;
    let (f_dare, _) = dare::<2, 1>(&g, &h, &q, &r);
    assert!(rel_err(&(&f1 + &f2), &f_dare) < 1e-10);
    // (50d) as printed: R in place of R_i (same P_2) gives another gain and other poles.
    let (_, _, f2_misprint) = step(&g2, &r2, 0.6, 0.3, &r);
    let wrong = &f1 + &f2_misprint;
    assert!(rel_err(&wrong, &f_dare) > 1e-2, "{wrong} vs {f_dare}");
    let eig: Vec<C64> = (&g - &h * &wrong)
        .complex_eigenvalues()
        .iter()
        .copied()
        .collect();
    let (_, off) = match_poles(&reals(&[0.5, 0.3]), &eig);
    assert!(off > 1e-2, "the misprinted gain places {eig:?}");
}

#[test]
fn refusals_name_the_condition() {
    let one = |g: f64, mu: f64| place(&dm(&[&[g]]), &dm(&[&[1.0]]), &dm(&[&[1.0]]), &[c(mu, 0.0)]);
    // 0 < mu/lambda <= 1: a stable pole cannot be slowed down by Q >= 0.
    let e = one(0.5, 0.9).unwrap_err();
    assert!(
        matches!(
            &e,
            PlaceError::Infeasible {
                reason: StepFailure::Ratio { .. },
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("0 < mu/lambda <= 1"), "{e}");
    // (46b) with lambda*mu <= 1: 0.5 * 0.9 passes (46b) but not the ratio; 2 * 0.9 fails.
    let e = one(2.0, 0.9).unwrap_err();
    assert!(
        matches!(
            &e,
            PlaceError::Infeasible {
                reason: StepFailure::Product { .. },
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("lambda*mu <= 1"), "{e}");
    // Sign change: mu/lambda < 0.
    assert!(matches!(
        one(0.5, -0.3).unwrap_err(),
        PlaceError::Infeasible {
            reason: StepFailure::Ratio { .. },
            ..
        }
    ));
    // (32): a complex pair 0.5 +- 0.1i cannot move out to 0.6 +- 0.3i (det ratio 1.73).
    let g = dm(&[&[0.5, 0.1], &[-0.1, 0.5]]);
    let h = dm(&[&[0.0], &[1.0]]);
    let r = dm(&[&[1.0]]);
    let e = place(&g, &h, &r, &pair(0.6, 0.3)).unwrap_err();
    assert!(
        matches!(
            &e,
            PlaceError::Infeasible {
                reason: StepFailure::DetRatio { .. },
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("(32)"), "{e}");
    // Q_i >= 0: the unstable pair 1.2 +- 0.5i to 0.9 +- 0.1i passes (32) (ratio 0.49) but
    // no weight does it (the pair analogue of lambda*mu > 1), with one input and two.
    let g = dm(&[&[1.2, 0.5], &[-0.5, 1.2]]);
    let e = place(&g, &h, &r, &pair(0.9, 0.1)).unwrap_err();
    assert!(
        matches!(
            &e,
            PlaceError::Infeasible {
                reason: StepFailure::NoPsdBlock { .. },
                ..
            }
        ),
        "{e}"
    );
    let e = place(
        &g,
        &dm(&[&[1.0, 0.0], &[0.0, 1.0]]),
        &dm(&[&[1.0, 0.0], &[0.0, 1.0]]),
        &pair(0.9, 0.1),
    )
    .unwrap_err();
    assert!(matches!(&e, PlaceError::Infeasible { .. }), "{e}");
    // The trace: with S = I and a normal block the angle of a pair cannot grow.
    let e = place(
        &dm(&[&[0.8, 0.3], &[-0.3, 0.8]]),
        &dm(&[&[1.0, 0.0], &[0.0, 1.0]]),
        &dm(&[&[1.0, 0.0], &[0.0, 1.0]]),
        &pair(0.5, 0.2),
    )
    .unwrap_err();
    assert!(
        matches!(
            &e,
            PlaceError::Infeasible {
                reason: StepFailure::Trace { .. },
                ..
            }
        ),
        "{e}"
    );
    // Uncontrollable mode (PBH).
    let e = place(
        &dm(&[&[0.5, 0.0], &[0.0, 0.7]]),
        &dm(&[&[1.0], &[0.0]]),
        &r,
        &reals(&[0.4, 0.3]),
    )
    .unwrap_err();
    assert!(
        matches!(e, PlaceError::Uncontrollable { pole: Pole(z), .. } if (z.re - 0.7).abs() < 1e-12),
        "{e}"
    );
    // Singular G.
    let e = place(
        &dm(&[&[0.0, 1.0], &[0.0, 0.5]]),
        &dm(&[&[0.0], &[1.0]]),
        &r,
        &reals(&[0.4, 0.3]),
    )
    .unwrap_err();
    assert!(matches!(e, PlaceError::SingularG { .. }), "{e}");
    // Target sets.
    let g2 = dm(&[&[0.9, 0.2], &[0.0, 0.7]]);
    let h2 = dm(&[&[0.0], &[1.0]]);
    let bad = |poles: &[C64]| place(&g2, &h2, &r, poles).unwrap_err();
    assert!(matches!(
        bad(&reals(&[0.5, 0.5])),
        PlaceError::RepeatedTarget { .. }
    ));
    assert!(matches!(
        bad(&[c(0.5, 0.1), c(0.3, 0.0)]),
        PlaceError::NotConjugate { .. }
    ));
    assert!(matches!(
        bad(&reals(&[0.5])),
        PlaceError::PoleCount { n: 2, got: 1 }
    ));
    assert!(matches!(
        bad(&reals(&[1.0, 0.5])),
        PlaceError::NotStable { .. }
    ));
    assert!(matches!(bad(&reals(&[0.0, 0.5])), PlaceError::AtOrigin));
    // Repeated open-loop eigenvalue beyond a pair.
    let e = place(
        &DMatrix::identity(3, 3),
        &DMatrix::identity(3, 3),
        &DMatrix::identity(3, 3),
        &reals(&[0.5, 0.4, 0.3]),
    )
    .unwrap_err();
    assert!(
        matches!(e, PlaceError::RepeatedOpenLoop { mult: 3, .. }),
        "{e}"
    );
    // Bad R.
    assert!(matches!(
        place(&g2, &h2, &dm(&[&[0.0]]), &reals(&[0.5, 0.4])).unwrap_err(),
        PlaceError::BadR(_)
    ));
}

use crate::testing::Lcg;

/// For two states one 2x2 step covers every weight, so the method is complete there: the
/// closed-loop poles of any LQ design with `Q >= 0` must be accepted, and placed back.
/// Sampled over weights spanning four decades, with one input (the rank-one family) and
/// two (the sampled rank-two family).
#[test]
fn every_lq_achievable_pole_set_of_a_2_state_system_is_placed() {
    let mut rng = Lcg(7);
    let systems = [
        (
            dm(&[&[0.9, 0.2], &[0.0, 0.7]]),
            dm(&[&[0.0], &[1.0]]),
            dm(&[&[0.5]]),
        ),
        (
            dm(&[&[0.8, 0.3], &[-0.3, 0.8]]),
            dm(&[&[0.3], &[1.0]]),
            dm(&[&[2.0]]),
        ),
        (
            dm(&[&[1.2, 0.5], &[0.0, 0.9]]),
            dm(&[&[0.5], &[0.2]]),
            dm(&[&[1.0]]),
        ),
    ];
    let systems2 = [
        (
            dm(&[&[0.8, 0.3], &[-0.3, 0.8]]),
            dm(&[&[1.0, 0.2], &[0.1, 0.7]]),
            dm(&[&[1.0, 0.1], &[0.1, 0.5]]),
        ),
        (
            dm(&[&[0.95, 0.8], &[0.0, 0.6]]),
            dm(&[&[1.0, 0.0], &[0.3, 1.0]]),
            dm(&[&[1.0, 0.0], &[0.0, 3.0]]),
        ),
    ];
    let mut worst = [0.0f64; 3];
    let mut count = 0;
    for k in 0..120 {
        let a = DMatrix::from_fn(2, 2, |_, _| rng.next() - 0.5);
        let q0 = &a * a.transpose() * 10f64.powf(4.0 * rng.next() - 2.0);
        let (g, h, r, two) = if k % 2 == 0 {
            let (g, h, r) = &systems[(k / 2) % systems.len()];
            (g, h, r, false)
        } else {
            let (g, h, r) = &systems2[(k / 2) % systems2.len()];
            (g, h, r, true)
        };
        let f0 = if two {
            dare::<2, 2>(g, h, &q0, r).0
        } else {
            dare::<2, 1>(g, h, &q0, r).0
        };
        let poles: Vec<C64> = (g - h * f0).complex_eigenvalues().iter().copied().collect();
        if near(poles[0], poles[1], 1e-6) {
            continue;
        }
        let e = if two {
            verify::<2, 2>(g, h, r, &poles, 1e-8).1
        } else {
            verify::<2, 1>(g, h, r, &poles, 1e-8).1
        };
        for i in 0..3 {
            worst[i] = worst[i].max(e[i]);
        }
        count += 1;
    }
    assert!(count > 100, "{count} samples");
    eprintln!(
        "worst relative errors over {count} designs: F {:e}, P {:e}, poles {:e}",
        worst[0], worst[1], worst[2]
    );
}

/// Random systems and the poles of random LQ designs (full `Q`, so achievable): for three
/// and four states the recursion, whose `Q` is a sum of modal blocks, accepts many of them
/// but not all; every design it accepts must check out against the Riccati solver.
fn random_designs<const N: usize, const M: usize>(
    rng: &mut Lcg,
    trials: usize,
) -> (usize, [f64; 3]) {
    let mut accepted = 0;
    let mut worst = [0.0f64; 3];
    for _ in 0..trials {
        let g = DMatrix::from_fn(N, N, |_, _| 1.6 * rng.next() - 0.8);
        let h = DMatrix::from_fn(N, M, |_, _| rng.next() - 0.5);
        let r = DMatrix::<f64>::identity(M, M);
        let a = DMatrix::from_fn(N, N, |_, _| rng.next() - 0.5);
        let (f0, _) = dare::<N, M>(&g, &h, &(&a * a.transpose()), &r);
        let poles: Vec<C64> = (&g - &h * f0)
            .complex_eigenvalues()
            .iter()
            .copied()
            .collect();
        match place(&g, &h, &r, &poles) {
            Ok(_) => {
                let (_, e) = verify::<N, M>(&g, &h, &r, &poles, 1e-8);
                for i in 0..3 {
                    worst[i] = worst[i].max(e[i]);
                }
                accepted += 1;
            }
            Err(PlaceError::Infeasible { .. }) => {}
            Err(e) => panic!("{e}"),
        }
    }
    (accepted, worst)
}

#[test]
fn random_designs_of_order_3_and_4_that_are_accepted_check_out() {
    let mut rng = Lcg(11);
    let runs = [
        ("n=3 m=1", random_designs::<3, 1>(&mut rng, 40)),
        ("n=3 m=2", random_designs::<3, 2>(&mut rng, 40)),
        ("n=4 m=1", random_designs::<4, 1>(&mut rng, 40)),
        ("n=4 m=2", random_designs::<4, 2>(&mut rng, 40)),
    ];
    for (name, (accepted, worst)) in runs {
        eprintln!(
            "{name}: {accepted}/40 accepted, worst relative errors F {:e}, P {:e}, poles {:e}",
            worst[0], worst[1], worst[2]
        );
        assert!(accepted >= 10, "{name}: only {accepted} of 40 accepted");
    }
}
