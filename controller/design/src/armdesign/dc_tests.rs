//! The arm designs on a DC-motor plant (Shieh & McInnis (5)): the reduced design model against
//! the report's linearization with `D'`, `V'`, the nominal voltage, both designs in closed
//! loop on the arm with the full motor model (its inductance).

use super::*;
use crate::linearize::jacobians;
use nalgebra::SVector;
use plant_model::config::Preset;
use plant_model::dcmotor::DcMotor;
use plant_model::integrate::rk4_substeps;

/// The preset's illustrative motors with inductance `l_h` (README, "DC-motor actuators").
fn motors(l_h: f64) -> [JointMotor; 2] {
    [
        JointMotor {
            inductance_h: l_h,
            ..JointMotor::ARM_JOINT1
        },
        JointMotor {
            inductance_h: l_h,
            ..JointMotor::ARM_JOINT2
        },
    ]
}

fn plant(preset: Preset, x0: [f64; 4], l_h: f64) -> PlantConfig {
    let mut p = PlantConfig::preset_defaults(preset, x0.to_vec());
    p.motors = Some(motors(l_h).to_vec());
    p
}

/// (a) About a rest point `(q, 0)` held by `v = g'(q)`, the reduced design model's Jacobians
/// (the arm with the reduced motors, numerical, as the perturbation design takes them) are the
/// linearization of (5a): `D' dq'' + V' dq' + F' dq = dv` with `F' = dg'/dq` (`h'` is quadratic
/// in `q'`: no term at rest), i.e. `A = [[0, I], [-D'^-1 F', -D'^-1 V']]`, `B = [0; D'^-1]`;
/// `D'`, `V'` written out from (5b), (5c) with the motors' numbers.
#[test]
fn the_reduced_design_model_linearizes_at_rest_to_5_with_d_prime_and_v_prime() {
    let arm = smooth(&TwoLinkArm::new(ArmParams::ARM_VERTICAL));
    let drive = ArmDrive::of(&plant(Preset::ArmVertical, [0.0; 4], 0.0));
    let model = drive.reduced_model(&arm).expect("DC motors");
    let p = arm.params;
    for q in [Vector2::new(0.9, -0.2), Vector2::new(0.3, 1.1)] {
        let d = arm.inertia(q[1]);
        // (5b) D' = R K_t^-1 [n J_a + n^-1 D], (5c) V' = n K_b + R K_t^-1 [n B_a + n^-1 V]:
        // R / K_t = 10 ohm A/(N m) on both, n = 50 and 30, J_a = 5e-5, B_a = 0, K_b = 0.1.
        let n = [50.0, 30.0];
        let v = p.viscous_nms;
        let d_prime = Matrix2::from_fn(|i, j| {
            10.0 * (if i == j { n[i] * 5e-5 } else { 0.0 } + d[(i, j)] / n[i])
        });
        let v_prime = Matrix2::new(
            n[0] * 0.1 + 10.0 * v[0] / n[0],
            0.0,
            0.0,
            n[1] * 0.1 + 10.0 * v[1] / n[1],
        );
        // F = dg/dq of g1 = (m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2), g2 = m2 lc2 g
        // cos(q1 + q2); F' = R K_t^-1 n^-1 F (5e).
        let s12 = (q[0] + q[1]).sin();
        let f = Matrix2::new(
            -(p.m1_lc1_kgm + p.m2_kg * p.l1_m) * p.g_mps2 * q[0].sin()
                - p.m2_kg * p.lc2_m * p.g_mps2 * s12,
            -p.m2_kg * p.lc2_m * p.g_mps2 * s12,
            -p.m2_kg * p.lc2_m * p.g_mps2 * s12,
            -p.m2_kg * p.lc2_m * p.g_mps2 * s12,
        );
        let f_prime = Matrix2::from_fn(|i, j| 10.0 / n[i] * f[(i, j)]);
        let di = d_prime.try_inverse().unwrap();
        let mut a = Matrix4::zeros();
        a[(0, 2)] = 1.0;
        a[(1, 3)] = 1.0;
        a.fixed_view_mut::<2, 2>(2, 0).copy_from(&(-di * f_prime));
        a.fixed_view_mut::<2, 2>(2, 2).copy_from(&(-di * v_prime));
        let mut b = InputMatrix::zeros();
        b.fixed_view_mut::<2, 2>(2, 0).copy_from(&di);

        // The drive's own D', V' are these.
        assert!((drive.inertia(&arm, q[1]) - d_prime).amax() < 1e-14 * d_prime.amax());
        assert!((drive.viscous(&arm) - v_prime).amax() < 1e-14 * v_prime.amax());
        // v = g'(q) holds the rest point.
        let x = Vector4::new(q[0], q[1], 0.0, 0.0);
        let g_prime = Vector2::from_fn(|i, _| 10.0 / n[i] * arm.gravity(q[0], q[1])[i]);
        assert!(model.derivative(0.0, &x, &g_prime).amax() < 1e-12);
        let (ja, jb) = jacobians(&model, 0.0, &x, &g_prime);
        let ea = (ja - a).amax() / a.amax();
        let eb = (jb - b).amax() / b.amax();
        assert!(
            ea < 1e-8 && eb < 1e-8,
            "at {q}: {ea:e}, {eb:e}\n{ja}{a}\n{jb}{b}"
        );
        // The gravity-cancelled model (8) with the motors: the same, without F'.
        let (a8, b8) = gravity_cancelled_model_driven(&arm, &drive, &q, &Vector2::zeros()).unwrap();
        let mut a_no_f = a;
        a_no_f.fixed_view_mut::<2, 2>(2, 0).fill(0.0);
        assert!((a8 - a_no_f).amax() < 1e-12 * a.amax());
        assert!((b8 - b).amax() < 1e-12 * b.amax());
    }
}

/// The nominal voltage (the inverse dynamics (9) through (5)) gives the reduced model the
/// nominal's acceleration along the quintic, and holds the end with `g'(q_f)`.
#[test]
fn the_nominal_voltage_drives_the_reduced_model_along_the_quintic() {
    let (plant, spec) = vertical_dc(DesignKind::Perturbation);
    let arm = nominal_arm(&plant).unwrap();
    let (nom, _) = Nominal::new(&arm, &plant, &spec).unwrap();
    let model = ArmDrive::of(&plant).reduced_model(&smooth(&arm)).unwrap();
    for i in 0..=40 {
        let t = 0.05 * f64::from(i);
        let x = nom.state(t);
        let (_, _, ddq) = quintic(
            &Vector2::new(0.5, 0.3),
            &Vector2::new(1.4, -0.6),
            nom.t_final_s(),
            t,
        );
        let dx = model.derivative(t, &x, &nom.smooth_input(t));
        let e = Vector4::new(dx[0] - x[2], dx[1] - x[3], dx[2] - ddq[0], dx[3] - ddq[1]);
        assert!(e.amax() < 1e-9, "t = {t}: {e}");
    }
    let g = arm.gravity(1.4, -0.6);
    let hold = nom.hold_input();
    assert!((hold[0] - 0.2 * g[0]).abs() < 1e-12 && (hold[1] - g[1] / 3.0).abs() < 1e-12);
}

/// The vertical arm's shipped motion (`tests::vertical` at 10 ms) on the DC-motor plant, the
/// weights per volt.
fn vertical_dc(kind: DesignKind) -> (PlantConfig, DesignSpec) {
    let (_, spec) = super::tests::vertical(kind, &[10]);
    (plant(Preset::ArmVertical, [0.5, 0.3, 0.0, 0.0], 2e-3), spec)
}

/// Both designs on the reduced model (5), in closed loop on the arm (Coulomb friction) with
/// the full motor model (L/R = 2 ms, currents from zero), lock-step RK4 with 10 sub-steps of
/// 1 ms, the law clamped to 48 V: from the nominal start within 2 mrad of the reference at the
/// samples, well inside the drives' bound. The back EMF alone damps the arm strongly
/// (`n^2 K_t K_b / R` = 25 and 9 N m s/rad), so the nominal voltages open loop stay close
/// too (about 1 mrad); what the feedback adds is position: started 20 mrad off on each
/// joint, it ends within 1 mrad, open loop keeps most of the offset.
#[test]
fn both_designs_on_the_reduced_motor_model_keep_the_arm_with_inductance_on_the_trajectory() {
    for kind in [
        DesignKind::Perturbation,
        DesignKind::GravityRegions(RegionSpec {
            regions: Regions::Trajectory { count: 8 },
            gains: RegionGains::FiniteHorizon,
        }),
    ] {
        let (plant, spec) = vertical_dc(kind);
        let table = crate::design(&plant, &spec, |_, _| {}).unwrap();
        let p = table.period(10_000_000).unwrap();
        let arm = nominal_arm(&plant).unwrap();
        let full = DcMotor::<_, 4, 2, 6>::new(arm, motors(2e-3));
        let run = |closed: bool, offset: f64| {
            let x0 = p.x_ref_at(0, 4);
            let mut x = SVector::<f64, 6>::from_fn(|r, _| if r < 4 { x0[r] } else { 0.0 });
            x[0] += offset;
            x[1] -= offset;
            let (mut worst, mut last, mut umax) = (0.0f64, 0.0f64, 0.0f64);
            for k in 0..p.horizon as usize {
                let xm = Vector4::new(x[0], x[1], x[2], x[3]);
                let xr = Vector4::from_column_slice(p.x_ref_at(k, 4));
                let mut u = Vector2::from_column_slice(p.u_ff_at(k, 2));
                if closed {
                    u -= Gain::from_row_slice(p.gain_at(k, 4, 2)) * (xm - xr);
                }
                let u = u.map(|v| v.clamp(-48.0, 48.0));
                umax = umax.max(u.amax());
                x = rk4_substeps(&full, 0.0, &x, &u, 0.01, 10);
                let xr1 = p.x_ref_at(k + 1, 4);
                last = (x[0] - xr1[0]).abs().max((x[1] - xr1[1]).abs());
                worst = worst.max(last);
            }
            (worst, last, umax)
        };
        let (worst, _, umax) = run(true, 0.0);
        let (open, _, _) = run(false, 0.0);
        let (_, last_off, _) = run(true, 0.02);
        let (_, open_off, _) = run(false, 0.02);
        eprintln!(
            "{:?}: max |q - q_ref| {worst:.3e} rad, max |v| {umax:.2} V (open loop {open:.3e} rad); from 20 mrad off: final {last_off:.3e} rad (open loop {open_off:.3e} rad)",
            spec.kind
        );
        assert!(worst < 2e-3, "{:?}: {worst}", spec.kind);
        assert!(umax < 24.0, "{umax} V");
        assert!(last_off < 1e-3, "{last_off}");
        assert!(
            open_off > 10.0 * last_off,
            "open loop {open_off}, closed {last_off}"
        );
    }
}
