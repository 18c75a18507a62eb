//! Linearization of the nonlinear plant models about a trajectory (LQG chapter (7c)):
//! `A0(t) = df/dx`, `B0(t) = df/du` along `(x0(t), u0(t))`, and `C0 = dg/dx` of the outputs.
//! Analytic Jacobians where a model provides them and is smooth there (the arms, the X-Y table
//! away from the stick band), careful numerical ones otherwise: central differences with a step
//! of `eps^(1/3)` relative to each component, which balances truncation (`h^2`) against
//! rounding (`eps / h`) error at about `1e-10` relative.

use nalgebra::{SMatrix, SVector};
use plant_model::model::{Dynamics, Model};

/// Central-difference step for a component of size `v`.
fn step(v: f64) -> f64 {
    f64::EPSILON.cbrt() * v.abs().max(1.0)
}

/// `(df/dx, df/du)` by central differences.
pub fn numerical_jacobians<const N: usize, const M: usize, D: Dynamics<N, M> + ?Sized>(
    model: &D,
    t_s: f64,
    x: &SVector<f64, N>,
    u: &SVector<f64, M>,
) -> (SMatrix<f64, N, N>, SMatrix<f64, N, M>) {
    let mut jx = SMatrix::<f64, N, N>::zeros();
    for j in 0..N {
        let h = step(x[j]);
        let (mut xp, mut xm) = (*x, *x);
        xp[j] += h;
        xm[j] -= h;
        let d = (model.derivative(t_s, &xp, u) - model.derivative(t_s, &xm, u)) / (2.0 * h);
        jx.set_column(j, &d);
    }
    let mut ju = SMatrix::<f64, N, M>::zeros();
    for j in 0..M {
        let h = step(u[j]);
        let (mut up, mut um) = (*u, *u);
        up[j] += h;
        um[j] -= h;
        let d = (model.derivative(t_s, x, &up) - model.derivative(t_s, x, &um)) / (2.0 * h);
        ju.set_column(j, &d);
    }
    (jx, ju)
}

/// `(df/dx, df/du)`: the model's analytic Jacobians where it has them, numerical ones otherwise.
pub fn jacobians<const N: usize, const M: usize, D: Dynamics<N, M> + ?Sized>(
    model: &D,
    t_s: f64,
    x: &SVector<f64, N>,
    u: &SVector<f64, M>,
) -> (SMatrix<f64, N, N>, SMatrix<f64, N, M>) {
    model
        .jacobians(t_s, x, u)
        .unwrap_or_else(|| numerical_jacobians(model, t_s, x, u))
}

/// `dg/dx` of the outputs by central differences (the output maps are linear for every model
/// so far, for which this is exact up to rounding).
pub fn output_jacobian<const N: usize, const M: usize, const P: usize, Mo: Model<N, M, P>>(
    model: &Mo,
    x: &SVector<f64, N>,
) -> SMatrix<f64, P, N> {
    let mut c = SMatrix::<f64, P, N>::zeros();
    for j in 0..N {
        let h = step(x[j]);
        let (mut xp, mut xm) = (*x, *x);
        xp[j] += h;
        xm[j] -= h;
        c.set_column(j, &((model.output(&xp) - model.output(&xm)) / (2.0 * h)));
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector2, Vector4};
    use plant_model::arm::{ArmParams, TwoLinkArm};

    fn states() -> Vec<(Vector4<f64>, Vector2<f64>)> {
        // A deterministic spread of states and inputs, velocities away from zero.
        (0..40)
            .map(|i| {
                let s = f64::from(i);
                (
                    Vector4::new(
                        (0.37 * s).sin() * 2.0,
                        (0.53 * s).cos() * 2.5,
                        0.3 + 0.2 * (0.71 * s).sin(),
                        -0.4 + 0.2 * (0.29 * s).cos(),
                    ),
                    Vector2::new(20.0 * (0.11 * s).sin(), 8.0 * (0.17 * s).cos()),
                )
            })
            .collect()
    }

    #[test]
    fn analytic_and_numerical_jacobians_of_the_arms_agree() {
        for params in [
            ArmParams::IBM7535,
            ArmParams::IBM7535_FRICTION,
            ArmParams::ARM_VERTICAL,
        ] {
            let arm = TwoLinkArm::new(params);
            for (x, u) in states() {
                let (ax, au) = arm
                    .jacobians(0.0, &x, &u)
                    .expect("smooth away from zero velocity");
                let (nx, nu) = numerical_jacobians(&arm, 0.0, &x, &u);
                let ex = (ax - nx).amax() / ax.amax();
                let eu = (au - nu).amax() / au.amax();
                assert!(
                    ex < 1e-8 && eu < 1e-8,
                    "{params:?} at {x}: relative errors {ex:e}, {eu:e}"
                );
            }
        }
    }

    #[test]
    fn no_analytic_jacobian_inside_a_stick_band_and_the_numerical_one_is_used() {
        let arm = TwoLinkArm::new(ArmParams::IBM7535_FRICTION);
        let x = Vector4::new(0.1, 0.2, 0.0, 0.5);
        assert!(arm.jacobians(0.0, &x, &Vector2::zeros()).is_none());
        let (jx, _) = jacobians(&arm, 0.0, &x, &Vector2::zeros());
        assert_eq!(jx[(0, 2)], 1.0);
        // Without friction there is one at rest too.
        let smooth = TwoLinkArm::new(ArmParams::IBM7535);
        assert!(smooth.jacobians(0.0, &x, &Vector2::zeros()).is_some());
    }

    #[test]
    fn the_x_y_table_linearizes_to_its_linear_part() {
        let xy = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
        let (a, b) = xy.linear_part();
        let x = Vector4::new(0.1, 0.2, 0.5, -0.3);
        let (nx, nu) = numerical_jacobians(&xy, 0.0, &x, &Vector2::new(1.0, 2.0));
        assert!((nx - a).amax() < 1e-8 && (nu - b).amax() < 1e-8);
        let c = output_jacobian(&xy, &x);
        assert!((c - nalgebra::Matrix4::identity()).amax() < 1e-9);
    }
}
