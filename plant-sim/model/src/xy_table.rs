//! The X-Y cartesian robot of the thesis (tracker chapter eq. (29a)-(29b)): two decoupled linear
//! axes driven by current-controlled motors, with viscous and Coulomb friction,
//!
//! `x'' = -v_x x' + b_x u_x - c_x sign(x')`, `y'' = -v_y y' + b_y u_y - c_y sign(y')`,
//!
//! state `[x, y, x', y']` (m, m/s), input `[u_x, u_y]` motor currents (A), `|u| <= 10` A (43).
//!
//! The chapter that identifies `v`, `b`, `c` is not in the text. The preset uses plausible values
//! for an industrial X-Y table with link speeds of about 1 m/s: `v = (2, 3)` 1/s,
//! `b = (1, 1.5)` (m/s^2)/A, `c = 0.5 b` m/s^2, so the terminal speed at full current is
//! `(b 10 - c) / v = 4.75` m/s (X) and `4.75` m/s (Y), and friction equals half an ampere of
//! drive. Coulomb friction uses the stick-slip treatment of [`crate::friction`].

use crate::backlash::Actuated;
use crate::friction::coulomb_accelerations;
use crate::model::{Dynamics, Model, OutputKind};
use nalgebra::{Matrix2, Vector2, Vector4};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XyParams {
    /// Viscous friction per axis, `v` (1/s).
    pub viscous_per_s: [f64; 2],
    /// Acceleration per ampere, `b` ((m/s^2)/A).
    pub gain_mps2_per_a: [f64; 2],
    /// Coulomb friction per axis as an acceleration, `c` (m/s^2).
    pub coulomb_mps2: [f64; 2],
    /// Current bounds (A).
    pub i_max_a: [f64; 2],
}

impl XyParams {
    pub const TABLE: XyParams = XyParams {
        viscous_per_s: [2.0, 3.0],
        gain_mps2_per_a: [1.0, 1.5],
        coulomb_mps2: [0.5, 0.75],
        i_max_a: [10.0, 10.0],
    };
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XyTable {
    pub params: XyParams,
}

impl XyTable {
    pub fn new(params: XyParams) -> Self {
        Self { params }
    }

    /// The linear part `(A, B)` of (29a), for the design tools.
    pub fn linear_part(&self) -> (nalgebra::Matrix4<f64>, nalgebra::Matrix4x2<f64>) {
        let p = &self.params;
        let mut a = nalgebra::Matrix4::zeros();
        a[(0, 2)] = 1.0;
        a[(1, 3)] = 1.0;
        a[(2, 2)] = -p.viscous_per_s[0];
        a[(3, 3)] = -p.viscous_per_s[1];
        let mut b = nalgebra::Matrix4x2::zeros();
        b[(2, 0)] = p.gain_mps2_per_a[0];
        b[(3, 1)] = p.gain_mps2_per_a[1];
        (a, b)
    }
}

impl XyTable {
    /// (29a) with the motor-side inertia of each axis moving with its load: `extra_a` (A per
    /// m/s^2) is the current that the rotor's inertia takes per unit of the axis' acceleration,
    /// so `(1 + b extra_a) x'' = b u - v x' - c sign(x')` (mass `1 + b extra_a` per unit of load
    /// mass, [`crate::dcmotor`]). `extra_a = 0` is [`Dynamics::derivative`].
    pub fn derivative_with_rotor(
        &self,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
        extra_a: &Vector2<f64>,
    ) -> Vector4<f64> {
        let p = &self.params;
        let v = Vector2::new(x[2], x[3]);
        let f = Vector2::new(
            p.gain_mps2_per_a[0] * u[0] - p.viscous_per_s[0] * v[0],
            p.gain_mps2_per_a[1] * u[1] - p.viscous_per_s[1] * v[1],
        );
        let m = Matrix2::new(
            1.0 + p.gain_mps2_per_a[0] * extra_a[0],
            0.0,
            0.0,
            1.0 + p.gain_mps2_per_a[1] * extra_a[1],
        );
        let (acc, _) = coulomb_accelerations(&m, &f, &v, &Vector2::from(p.coulomb_mps2));
        Vector4::new(x[2], x[3], acc[0], acc[1])
    }
}

impl Dynamics<4, 2> for XyTable {
    fn derivative(&self, _t_s: f64, x: &Vector4<f64>, u: &Vector2<f64>) -> Vector4<f64> {
        self.derivative_with_rotor(x, u, &Vector2::zeros())
    }

    /// (29a) is linear away from the stick band: the Jacobians are its `(A, B)`.
    fn jacobians(
        &self,
        _t_s: f64,
        x: &Vector4<f64>,
        _u: &Vector2<f64>,
    ) -> Option<(nalgebra::Matrix4<f64>, nalgebra::Matrix4x2<f64>)> {
        let in_band = (0..2)
            .any(|i| self.params.coulomb_mps2[i] > 0.0 && x[2 + i].abs() < crate::friction::DV);
        (!in_band).then(|| self.linear_part())
    }
}

impl Actuated<4, 2> for XyTable {
    fn dofs(&self) -> usize {
        2
    }

    fn actuated_dofs(&self) -> usize {
        2
    }

    /// The drive's force per unit load mass, `b u` (m/s^2).
    fn actuator_force(&self, j: usize, u: &Vector2<f64>, _w: f64) -> f64 {
        self.params.gain_mps2_per_a[j] * u[j]
    }

    fn derivative_with_force(
        &self,
        t_s: f64,
        x: &Vector4<f64>,
        u: &Vector2<f64>,
        j: usize,
        force: f64,
    ) -> Vector4<f64> {
        let mut v = *u;
        v[j] = force / self.params.gain_mps2_per_a[j];
        self.derivative(t_s, x, &v)
    }

    fn dof_outputs(&self, j: usize) -> (Option<usize>, Option<usize>) {
        (Some(j), Some(2 + j))
    }
}

impl Model<4, 2, 4> for XyTable {
    /// Linear encoders and tachos: the full state is measured.
    fn output(&self, x: &Vector4<f64>) -> Vector4<f64> {
        *x
    }

    fn output_kinds(&self) -> [OutputKind; 4] {
        [
            OutputKind::Length,
            OutputKind::Length,
            OutputKind::Speed,
            OutputKind::Speed,
        ]
    }

    fn input_bounds(&self) -> Vector2<f64> {
        Vector2::from(self.params.i_max_a)
    }
}
