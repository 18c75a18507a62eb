use super::*;
use crate::testing::Lcg;
use nalgebra::{Matrix2, Matrix4, SMatrix, Vector2};

/// The double integrator `x'' = u` with a zero-order hold over `t`.
fn double_integrator(t: f64) -> Step<2, 1> {
    Step::new(
        Matrix2::new(1.0, t, 0.0, 1.0),
        SMatrix::<f64, 2, 1>::new(t * t / 2.0, t),
    )
}

/// The eigenvalues of a symmetric 2x2 `[[a, b], [b, c]]`, smallest first.
fn eig2(a: f64, b: f64, c: f64) -> (f64, f64) {
    let m = 0.5 * (a + c);
    let r = (0.25 * (a - c).powi(2) + b * b).sqrt();
    (m - r, m + r)
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs())
}

#[test]
fn the_double_integrators_gramians_are_the_analytic_ones() {
    let t = 0.07;
    let c = [SMatrix::<f64, 1, 2>::new(1.0, 0.0); 8];
    let steps = [double_integrator(t); 8];
    for w in 1..=6usize {
        let wf = w as f64;
        // sum_{i=0}^{W-1} (i + 1/2)^2 = W (4 W^2 - 1) / 12, sum (i + 1/2) = W^2 / 2.
        let s2 = wf * (4.0 * wf * wf - 1.0) / 12.0;
        let reach = Matrix2::new(
            t.powi(4) * s2,
            t.powi(3) * wf * wf / 2.0,
            t.powi(3) * wf * wf / 2.0,
            wf * t * t,
        );
        let ctrl = Matrix2::new(
            t.powi(4) * s2,
            -t.powi(3) * wf * wf / 2.0,
            -t.powi(3) * wf * wf / 2.0,
            wf * t * t,
        );
        // C Phi^i = [1, i t], i = 0..W-1; referred to the end: [1, -m t], m = 1..W.
        let obs = Matrix2::new(
            wf,
            t * wf * (wf - 1.0) / 2.0,
            t * wf * (wf - 1.0) / 2.0,
            t * t * (wf - 1.0) * wf * (2.0 * wf - 1.0) / 6.0,
        );
        let rec = Matrix2::new(
            wf,
            -t * wf * (wf + 1.0) / 2.0,
            -t * wf * (wf + 1.0) / 2.0,
            t * t * wf * (wf + 1.0) * (2.0 * wf + 1.0) / 6.0,
        );
        let k = 1;
        let got = [
            reachability(&steps, k, k + w),
            controllability(&steps, k, k + w).unwrap(),
            observability(&steps, &c, k, k + w),
            reconstructibility(&steps, &c, k, k + w).unwrap(),
        ];
        for (name, g, want) in [
            ("reachability", got[0], reach),
            ("controllability", got[1], ctrl),
            ("observability", got[2], obs),
            ("reconstructibility", got[3], rec),
        ] {
            for (x, y) in g.iter().zip(want.iter()) {
                assert!(
                    (x - y).abs() <= 1e-12 * want.abs().max(),
                    "{name} W={w}: {g} vs {want}"
                );
            }
            let (lo, hi) = eig2(want[(0, 0)], want[(0, 1)], want[(1, 1)]);
            let s = singular_values(&g);
            assert!(close(s[0], hi, 1e-10), "{name} W={w}: {s:?} vs {hi}");
            if w > 1 {
                assert!(close(s[1], lo, 1e-8), "{name} W={w}: {s:?} vs {lo}");
            }
        }
        // One interval: a single input (output) gives a rank-1 Gramian.
        if w == 1 {
            for g in got {
                let s = singular_values(&g);
                assert!(s[1] <= 1e-15 * s[0], "{s:?}");
            }
        }
    }
}

#[test]
fn an_uncontrollable_pair_has_a_singular_gramian_and_is_refused_at_the_first_window() {
    // Two decoupled modes, the input acting on the first only.
    let t: f64 = 0.05;
    let s = Step::new(
        Matrix2::new((-t).exp(), 0.0, 0.0, (-2.0 * t).exp()),
        SMatrix::<f64, 2, 1>::new(1.0 - (-t).exp(), 0.0),
    );
    let steps = vec![s; 10];
    let g = controllability(&steps, 0, 4).unwrap();
    let sv = singular_values(&g);
    assert!(sv[0] > 0.0 && sv[1] <= 1e-16 * sv[0], "{sv:?}");
    let h = Horizon {
        period_ns: 50_000_000,
        window: 4,
        times_s: Vec::new(),
    };
    let e = h
        .controllability(&steps, &Scales::new(&[1.0, 1.0], &[1.0], &[1.0]))
        .unwrap_err();
    match &e {
        GramianError::NotFirstOrder {
            property, k, last, ..
        } => {
            assert_eq!(*property, Property::Controllability);
            assert_eq!((*k, *last), (0, 3));
        }
        other => panic!("{other}"),
    }
    let text = e.to_string();
    assert!(
        text.contains("period 50 ms, intervals 0 to 3 (t_k = 0.000 s to 0.200 s)")
            && text.contains("not first-order controllable"),
        "{text}"
    );
}

/// Two decoupled double integrators (an arm without coupling), `t` the period.
fn two_joints(t: f64) -> Step<4, 2> {
    let mut phi = Matrix4::identity();
    phi[(0, 2)] = t;
    phi[(1, 3)] = t;
    let mut gamma = SMatrix::<f64, 4, 2>::zeros();
    gamma[(0, 0)] = t * t / 2.0;
    gamma[(1, 1)] = t * t / 2.0;
    gamma[(2, 0)] = t;
    gamma[(3, 1)] = t;
    Step::new(phi, gamma)
}

#[test]
fn a_c_that_cannot_see_the_positions_is_refused_and_one_that_sees_the_angles_is_not() {
    let t = 0.07;
    let steps = vec![two_joints(t); 12];
    let h = Horizon {
        period_ns: 70_000_000,
        window: 4,
        times_s: Vec::new(),
    };
    let sc = Scales::new(&[0.1, 0.1, 0.3, 0.3], &[25.0, 9.0], &[1e-2, 1e-2]);
    let mut report = h
        .controllability(
            &steps,
            &Scales::new(&[0.1, 0.1, 0.3, 0.3], &[25.0, 9.0], &[1.0]),
        )
        .unwrap();
    // The velocities only: the positions leave no trace in the measurements.
    let velocities = vec![SMatrix::<f64, 2, 4>::new(0., 0., 1., 0., 0., 0., 0., 1.); 12];
    let g = reconstructibility(&steps, &velocities, 0, 4).unwrap();
    let sv = singular_values(&g);
    assert!(sv[3] <= 1e-15 * sv[0], "{sv:?}");
    let e = h
        .reconstructibility(&mut report, &steps, &velocities, &sc)
        .unwrap_err();
    assert!(
        matches!(
            e,
            GramianError::NotFirstOrder {
                property: Property::Reconstructibility,
                k: 0,
                last: 3,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string().contains("not first-order reconstructible"),
        "{e}"
    );
    // The angles: reconstructible in two intervals.
    let angles = vec![SMatrix::<f64, 2, 4>::new(1., 0., 0., 0., 0., 1., 0., 0.); 12];
    h.reconstructibility(&mut report, &steps, &angles, &sc)
        .unwrap();
    let r = report.reconstructibility.as_ref().unwrap();
    assert_eq!(r.sigma_min.len(), 9);
    assert!(r.sigma_min.iter().all(|s| *s > 0.0));
    // A constant system: every window alike, no drop.
    assert!(r.drops_k.is_empty() && report.controllability.drops_k.is_empty());
    let c = &report.controllability.sigma_min;
    assert!(c.iter().all(|s| close(*s, c[0], 1e-9)), "{c:?}");
}

fn random_steps(rng: &mut Lcg, n: usize, t: f64, delayed: bool) -> Vec<Step<4, 2>> {
    (0..n)
        .map(|_| {
            let a = rng.matrix(4, 4);
            let b = rng.matrix(4, 2);
            let b1 = rng.matrix(4, 2);
            Step {
                phi: Matrix4::identity() + Matrix4::from_fn(|i, j| 0.3 * t * a[(i, j)]),
                gamma: SMatrix::from_fn(|i, j| t * b[(i, j)]),
                gamma1: if delayed {
                    SMatrix::from_fn(|i, j| 0.3 * t * b1[(i, j)])
                } else {
                    SMatrix::zeros()
                },
            }
        })
        .collect()
}

/// `Phi(to, from)` by explicit products, for `to >= from`.
fn phi_brute(steps: &[Step<4, 2>], to: usize, from: usize) -> Matrix4<f64> {
    steps[from..to]
        .iter()
        .fold(Matrix4::identity(), |p, s| s.phi * p)
}

fn dmat<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_fn(R, C, |i, j| m[(i, j)])
}

#[test]
fn time_varying_gramians_match_the_stacked_matrices() {
    let mut rng = Lcg(7);
    for (trial, delayed) in [(0, false), (1, false), (2, true), (3, true)] {
        let steps = random_steps(&mut rng, 9, 0.1, delayed);
        let c: Vec<SMatrix<f64, 2, 4>> = (0..9)
            .map(|_| {
                let m = rng.matrix(2, 4);
                SMatrix::from_fn(|i, j| m[(i, j)])
            })
            .collect();
        let (k, end) = (2, 7);
        // The controllability matrix of the inputs u_k..u_{end-1} on x_end: u_j acts on
        // x_{j+1} through Gamma_j and (delayed) on x_{j+2} through Gamma1_{j+1}.
        let mut kmat = DMatrix::<f64>::zeros(4, 2 * (end - k));
        for j in k..end {
            let mut g = phi_brute(&steps, end, j + 1) * steps[j].gamma;
            if j + 1 < end {
                g += phi_brute(&steps, end, j + 2) * steps[j + 1].gamma1;
            }
            kmat.view_mut((0, 2 * (j - k)), (4, 2)).copy_from(&dmat(&g));
        }
        let reach = reachability(&steps, k, end);
        let want = &kmat * kmat.transpose();
        assert!(
            (dmat(&reach) - &want).abs().max() <= 1e-13 * want.abs().max(),
            "trial {trial}: {reach} vs {want}"
        );
        // sigma(K K') = sigma(K)^2, and full rank both.
        let sk = kmat.singular_values();
        let sr = singular_values(&reach);
        let (kmin, kmax) = (sk.min(), sk.max());
        assert!(close(sr[3], kmin * kmin, 1e-8), "{sr:?} vs {kmin}");
        assert!(close(sr[0], kmax * kmax, 1e-12));
        assert_eq!(kmat.rank(1e-12 * kmax), 4);
        // Controllability to zero: Phi(end, k)^-1 K, each block Phi(k, j+1) Gamma_j.
        let inv = dmat(&phi_brute(&steps, end, k)).try_inverse().unwrap();
        let kc = &inv * &kmat;
        let want = &kc * kc.transpose();
        let ctrl = controllability(&steps, k, end).unwrap();
        assert!((dmat(&ctrl) - &want).abs().max() <= 1e-12 * want.abs().max());
        // The observability matrix [C_k; C_{k+1} Phi_k; ...] and its referral to the end.
        let mut omat = DMatrix::<f64>::zeros(2 * (end - k), 4);
        for (j, cj) in c.iter().enumerate().take(end).skip(k) {
            let row = cj * phi_brute(&steps, j, k);
            omat.view_mut((2 * (j - k), 0), (2, 4))
                .copy_from(&dmat(&row));
        }
        let want = omat.transpose() * &omat;
        let obs = observability(&steps, &c, k, end);
        assert!((dmat(&obs) - &want).abs().max() <= 1e-13 * want.abs().max());
        let or = &omat * &inv;
        let want = or.transpose() * &or;
        let rec = reconstructibility(&steps, &c, k, end).unwrap();
        assert!((dmat(&rec) - &want).abs().max() <= 1e-12 * want.abs().max());
    }
}

#[test]
fn the_minimum_energy_control_brings_a_deviation_to_zero_at_the_cost_the_gramian_says() {
    // The meaning of W_c: u_j = -K_j' W_c^-1 x_k steers x_k to 0 at t_{k+W}, at the energy
    // x_k' W_c^-1 x_k (undelayed: K_j = Phi(k, j+1) Gamma_j).
    let mut rng = Lcg(11);
    let steps = random_steps(&mut rng, 6, 0.1, false);
    let (k, end) = (1, 5);
    let wc = controllability(&steps, k, end).unwrap();
    let wci = wc.try_inverse().unwrap();
    let x0 = nalgebra::Vector4::new(0.3, -0.2, 0.5, 0.1);
    let mut x = x0;
    let mut energy = 0.0;
    let inv = |to: usize| phi_brute(&steps, to, k).try_inverse().unwrap();
    for (j, s) in steps.iter().enumerate().take(end).skip(k) {
        let kj = inv(j + 1) * s.gamma;
        let u: Vector2<f64> = -(kj.transpose() * wci * x0);
        energy += u.norm_squared();
        x = s.phi * x + s.gamma * u;
    }
    assert!(x.norm() <= 1e-10 * x0.norm(), "{x}");
    assert!(close(energy, x0.dot(&(wci * x0)), 1e-9));
}

#[test]
fn scaling_is_the_congruence_of_the_unscaled_gramian() {
    let mut rng = Lcg(3);
    let steps = random_steps(&mut rng, 6, 0.1, true);
    let sc = Scales::<4, 2, 2>::new(&[0.1, 0.2, 3.0, 0.0], &[25.0, 9.0], &[1e-2, 0.3]);
    assert_eq!(sc.x[3], 1.0, "a zero scale is the SI unit");
    let scaled: Vec<_> = steps.iter().map(|s| sc.step(s)).collect();
    let dxi = Matrix4::from_diagonal(&sc.x.map(|v| 1.0 / v));
    // With the inputs scaled by Du: Gamma Du, so R~ = Dx^-1 R(Gamma Du) Dx^-1.
    let du_steps: Vec<_> = steps
        .iter()
        .map(|s| Step {
            phi: s.phi,
            gamma: s.gamma * Matrix2::from_diagonal(&sc.u),
            gamma1: s.gamma1 * Matrix2::from_diagonal(&sc.u),
        })
        .collect();
    let want = dxi * controllability(&du_steps, 0, 5).unwrap() * dxi;
    let got = controllability(&scaled, 0, 5).unwrap();
    assert!((got - want).abs().max() <= 1e-12 * want.abs().max());
    let c = vec![SMatrix::<f64, 2, 4>::new(1., 0., 0., 0., 0., 1., 0., 0.); 6];
    let cs: Vec<_> = c.iter().map(|c| sc.output(c)).collect();
    let dx = Matrix4::from_diagonal(&sc.x);
    let dyi = Matrix2::from_diagonal(&sc.y.map(|v| 1.0 / v));
    let cy: Vec<_> = c.iter().map(|c| dyi * c).collect();
    let want = dx * reconstructibility(&steps, &cy, 0, 5).unwrap() * dx;
    let got = reconstructibility(&scaled, &cs, 0, 5).unwrap();
    assert!((got - want).abs().max() <= 1e-12 * want.abs().max());
}

#[test]
fn inputs_without_effect_over_a_stretch_are_refused_naming_the_first_window_they_starve() {
    // An arm-like pair whose inputs have no effect over intervals 10..16: the window from
    // k = 9 holds one interval where they act (two input columns for four states), so it is
    // the first singular one.
    let mut rng = Lcg(5);
    let mut steps = random_steps(&mut rng, 24, 0.07, false);
    for s in &mut steps[10..16] {
        s.gamma = SMatrix::zeros();
    }
    let h = Horizon {
        period_ns: 70_000_000,
        window: 4,
        times_s: Vec::new(),
    };
    let sc = Scales::new(&[1.0; 4], &[1.0; 2], &[1.0]);
    let e = h.controllability(&steps, &sc).unwrap_err();
    let GramianError::NotFirstOrder {
        property,
        k,
        last,
        t_k_s,
        t_end_s,
        ratio,
        ..
    } = e.clone()
    else {
        panic!("{e}")
    };
    assert_eq!((property, k, last), (Property::Controllability, 9, 12));
    assert!(close(t_k_s, 0.63, 1e-12) && close(t_end_s, 0.91, 1e-12));
    assert!(ratio <= SINGULAR_RATIO, "{ratio}");
    assert!(e.to_string().contains("intervals 9 to 12"), "{e}");
    // Inputs weakened instead of removed: designed, the stretch reported as the drop.
    let mut steps = random_steps(&mut Lcg(5), 24, 0.07, false);
    for s in &mut steps[10..16] {
        s.gamma *= 1e-3;
    }
    let r = h.controllability(&steps, &sc).unwrap();
    let c = &r.controllability;
    assert_eq!(r.k, (0..=20).collect::<Vec<_>>());
    assert_eq!(r.window_intervals, 4);
    assert!(close(r.t_end_s[20], 24.0 * 0.07, 1e-12));
    let smallest = c.smallest_k.unwrap();
    assert!((9..=12).contains(&smallest), "{c:?}");
    assert_eq!(c.smallest_sigma_min, Some(c.sigma_min[smallest]));
    assert!(
        c.drops_k.contains(&smallest) && c.drops_k.iter().all(|k| (7..=15).contains(k)),
        "{:?}",
        c.drops_k
    );
    let median = c.median_sigma_min.unwrap();
    for (i, s) in c.sigma_min.iter().enumerate() {
        assert_eq!(c.drops_k.contains(&i), *s < DROP_FRACTION * median);
        assert!(close(c.sigma_ratio[i], s / c.sigma_max[i], 1e-15));
    }
}

#[test]
fn a_window_longer_than_the_horizon_is_the_horizon() {
    let steps = vec![two_joints(0.1); 3];
    let h = Horizon {
        period_ns: 100_000_000,
        window: 8,
        times_s: Vec::new(),
    };
    let r = h
        .controllability(&steps, &Scales::new(&[1.0; 4], &[1.0; 2], &[1.0]))
        .unwrap();
    assert_eq!((r.window_intervals, r.k.clone()), (3, vec![0]));
    let empty = h
        .controllability::<4, 2>(&[], &Scales::new(&[1.0; 4], &[1.0; 2], &[1.0]))
        .unwrap();
    assert!(empty.k.is_empty() && empty.controllability.smallest_k.is_none());
}

#[test]
fn brysons_scale_takes_q_then_h_then_the_unit() {
    assert_eq!(
        bryson_scale(&[1e4, 0.0, 0.0, 4.0], &[1.0, 100.0, 0.0, 9.0]),
        vec![0.01, 0.1, 1.0, 0.5]
    );
}
