//! Coulomb friction with a stick-slip treatment (Karnopp's stick band, with decay to rest).
//!
//! Coulomb friction `c sign(v)` is discontinuous at `v = 0`: integrated naively, a joint that
//! should stand still chatters around zero velocity, and an adaptive integrator stalls on the
//! switching. The treatment here, per joint `i` with Coulomb level `c_i`:
//!
//! - outside the stick band, `|v_i| >= DV`, the joint slips: friction is `c_i sign(v_i)`;
//! - inside the band, the joint *sticks* when friction (at most `c_i`) can hold it: the joint is
//!   then given the acceleration `-v_i / TAU` that takes it to rest, and the friction torque is
//!   whatever that takes (Karnopp 1985, with the in-band velocity decaying instead of frozen, so
//!   a stuck joint does not creep). Sticking is admitted only where that friction opposes the
//!   joint's residual velocity, so friction does no positive work (with coupled joints the torque
//!   that holds one joint could otherwise push it along while it creeps); below `V_CREEP` the
//!   joint counts as at rest. When friction
//!   cannot hold a joint, a joint still creeping goes on slipping against its velocity, and a
//!   joint at rest breaks away with friction `c_i` opposing the direction it moves off in.
//!
//! With coupled joints (an inertia matrix `M`), which joints stick is found by enumerating the
//! stick/slip combinations of the in-band joints (at most 3^n, n = 2 here) and taking the one that
//! satisfies every joint's condition; for a symmetric positive definite `M` such a combination
//! exists. `DV = 0.01` (rad/s or m/s) is wide enough that an RK4 step of 20 ms under the
//! friction deceleration of the presets lands in the band instead of jumping over it; `TAU =
//! 50 ms` keeps the in-band dynamics stable for RK4 steps up to about 0.14 s, and a stuck joint
//! creeps at most `DV * TAU = 0.5 mm` (or mrad).

use nalgebra::{Matrix2, Vector2};

/// Half-width of the stick band, in the joint's velocity units.
pub const DV: f64 = 0.01;
/// Time constant with which a stuck joint's residual velocity decays to rest (s).
pub const TAU: f64 = 0.05;
/// Below this residual velocity a joint counts as at rest: it may stick whichever way friction
/// acts on it, or break away either way. Friction's work on it is then at most `c V_CREEP` per
/// second, far below integration error, and a joint pushed through zero velocity switches from
/// kinetic friction to breakaway in a single event instead of a sliding mode.
pub const V_CREEP: f64 = 1e-7;

/// Accelerations of `M a = f - F_c` with Coulomb levels `c` and the stick-slip treatment above.
/// `f` is every generalized force except Coulomb friction; `v` the joint velocities.
/// Returns the accelerations and the Coulomb forces applied.
/// Two joints (the arms, the X-Y table, the two-mass motor); a joint with `c_i = 0` has no
/// Coulomb friction.
pub fn coulomb_accelerations(
    m: &Matrix2<f64>,
    f: &Vector2<f64>,
    v: &Vector2<f64>,
    c: &Vector2<f64>,
) -> (Vector2<f64>, Vector2<f64>) {
    const N: usize = 2;
    // Joints that may stick: inside the band and with friction. Per in-band joint the modes to
    // try, stick first: a joint at rest (|v| < V_CREEP) may stick or break away either way; a
    // joint still creeping may stick or go on slipping against its velocity.
    let mut radix = [1u32; N];
    let mut combos = 1u32;
    for i in 0..N {
        if c[i] > 0.0 && v[i].abs() < DV {
            radix[i] = if v[i].abs() < V_CREEP { 3 } else { 2 };
        }
        combos *= radix[i];
    }
    let mut fallback = None;
    for code in 0..combos {
        let mut mode = [Mode::Slip(0.0); N];
        let mut rest = code;
        for i in 0..N {
            let choice = rest % radix[i];
            rest /= radix[i];
            mode[i] = match (radix[i], choice) {
                (1, _) => Mode::Slip(if c[i] > 0.0 {
                    c[i] * v[i].signum()
                } else {
                    0.0
                }),
                (_, 0) => Mode::Stick(-v[i] / TAU),
                (2, _) => Mode::Slip(c[i] * v[i].signum()),
                (_, 1) => Mode::Slip(c[i]),
                _ => Mode::Slip(-c[i]),
            };
        }
        let Some((a, fc)) = solve(m, f, &mode) else {
            continue;
        };
        let consistent = (0..N).all(|i| match (radix[i], mode[i]) {
            (1, _) => true,
            // Sticking: friction within its level, and never pushing a creeping joint along its
            // velocity (so friction only ever takes energy out).
            (r, Mode::Stick(_)) => {
                fc[i].abs() <= c[i] * (1.0 + 1e-12) && (r == 3 || fc[i] * v[i] >= 0.0)
            }
            // Still moving: kinetic friction against the velocity, always admissible.
            (2, Mode::Slip(_)) => true,
            // Breaking away from rest: friction opposes the direction it breaks away in.
            (_, Mode::Slip(s)) => s * a[i] > 0.0,
        });
        if consistent {
            return (a, fc);
        }
        fallback.get_or_insert((a, fc));
    }
    // Unreachable for a positive definite M; keep the first solvable combination otherwise.
    fallback.unwrap_or((Vector2::zeros(), Vector2::zeros()))
}

#[derive(Debug, Clone, Copy)]
enum Mode {
    /// Acceleration prescribed, friction unknown.
    Stick(f64),
    /// Friction force prescribed (signed), acceleration unknown.
    Slip(f64),
}

/// Solve `M a + F_c = f` with, per joint, either `a_i` or `F_c,i` known.
fn solve(
    m: &Matrix2<f64>,
    f: &Vector2<f64>,
    mode: &[Mode; 2],
) -> Option<(Vector2<f64>, Vector2<f64>)> {
    const N: usize = 2;
    // Unknowns z_i: a_i for slipping joints, F_c,i for sticking ones.
    // Row i: sum_j M_ij a_j + F_c,i = f_i.
    let mut lhs = Matrix2::<f64>::zeros();
    let mut rhs = *f;
    for i in 0..N {
        for j in 0..N {
            match mode[j] {
                Mode::Slip(_) => lhs[(i, j)] = m[(i, j)],
                Mode::Stick(aj) => rhs[i] -= m[(i, j)] * aj,
            }
        }
        match mode[i] {
            Mode::Slip(fc) => rhs[i] -= fc,
            Mode::Stick(_) => lhs[(i, i)] += 1.0,
        }
    }
    let z = lhs.try_inverse()? * rhs;
    let mut a = Vector2::<f64>::zeros();
    let mut fc = Vector2::<f64>::zeros();
    for i in 0..N {
        match mode[i] {
            Mode::Slip(c) => {
                a[i] = z[i];
                fc[i] = c;
            }
            Mode::Stick(ai) => {
                a[i] = ai;
                fc[i] = z[i];
            }
        }
    }
    Some((a, fc))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Axis 1 of a decoupled pair (axis 2 without friction and at rest).
    fn axis(f: f64, v: f64) -> (f64, f64) {
        let m = Matrix2::new(2.0, 0.0, 0.0, 1.0);
        let (a, fc) = coulomb_accelerations(
            &m,
            &Vector2::new(f, 0.0),
            &Vector2::new(v, 0.0),
            &Vector2::new(1.0, 0.0),
        );
        (a[0], fc[0])
    }

    #[test]
    fn single_axis_sticks_below_and_slips_above_the_coulomb_level() {
        let (a, fc) = axis(0.8, 0.0);
        assert_eq!(a, 0.0);
        assert!((fc - 0.8).abs() < 1e-15);
        let (a, _) = axis(1.5, 0.0);
        assert!((a - 0.25).abs() < 1e-15, "breakaway: (1.5 - 1)/2, got {a}");
        let (a, _) = axis(-1.5, 0.0);
        assert!((a + 0.25).abs() < 1e-15);
        // Moving: plain Coulomb.
        let (a, _) = axis(0.0, 0.5);
        assert!((a + 0.5).abs() < 1e-15);
    }

    #[test]
    fn a_stuck_joint_decays_to_rest() {
        let (a, _) = axis(0.0, 0.004);
        assert!((a + 0.004 / TAU).abs() < 1e-15);
    }

    #[test]
    fn coupled_joints_pick_a_consistent_combination() {
        let m = Matrix2::new(8.0, 2.0, 2.0, 0.8);
        let c = Vector2::new(0.05, 0.15);
        // Joint 1 pushed hard, joint 2 barely: joint 2 can stick only if friction holds it
        // against the coupling.
        for f in [
            Vector2::new(5.0, 0.01),
            Vector2::new(0.01, 0.01),
            Vector2::new(-3.0, 2.0),
        ] {
            let (a, fc) = coulomb_accelerations(&m, &f, &Vector2::zeros(), &c);
            let residual = m * a + fc - f;
            assert!(residual.norm() < 1e-12, "M a + Fc != f for f = {f}");
            for i in 0..2 {
                assert!(
                    fc[i].abs() <= c[i] * (1.0 + 1e-12),
                    "friction beyond its level"
                );
                // Friction enters as `M a = f - F_c`: opposing a slip means the same sign.
                if a[i] != 0.0 {
                    assert!(fc[i] * a[i] > 0.0, "friction must oppose a slip, f = {f}");
                }
            }
        }
        // Both weakly pushed: both stick.
        let (a, _) = coulomb_accelerations(&m, &Vector2::new(0.01, 0.01), &Vector2::zeros(), &c);
        assert_eq!(a, Vector2::zeros());
    }
}
