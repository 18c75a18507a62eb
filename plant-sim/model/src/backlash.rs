//! Backlash on one joint or axis of any model: the two-inertia dead-zone model (Nordin & Gutman,
//! "Controlling mechanical systems with backlash", Automatica 38, 2002, section 2).
//!
//! The actuator no longer drives the load directly: it drives a motor-side inertia `J_m`, which
//! is coupled to the load through a stiff shaft with a dead band of total width `2 alpha`:
//!
//! `J_m w_m' = F_act(u, w_m) - F_s`, with the shaft force
//! `F_s = k_s dz(theta_m - q) + d_s (w_m - q')` when in contact (`|theta_m - q| > alpha`) and
//! `F_s = 0` inside the gap, `dz(d) = d - alpha sign(d)` outside the band. The load side `q` is
//! the model's own joint, driven by `F_s` instead of the actuator.
//!
//! The wrapper adds the states `theta_m, w_m` after the model's own. The encoder (and tacho) of
//! that joint sit on the motor side or on the load side by configuration. Forces are in the
//! model's own units: N m for the arms, N for the linear motor, and for the X-Y table, whose
//! model is per unit of load mass, m/s^2 per unit of load mass (`J_m` is then the ratio of the
//! motor-side to the load mass).

use crate::model::{Dynamics, Impact, Model, OutputKind};
use nalgebra::SVector;

/// A model with actuated degrees of freedom (positions `x[0..n]`, velocities `x[n..2n]`).
pub trait Actuated<const NX: usize, const NU: usize>: Dynamics<NX, NU> {
    /// Number of mechanical degrees of freedom `n`.
    fn dofs(&self) -> usize;
    /// Number of actuated degrees of freedom (the first ones).
    fn actuated_dofs(&self) -> usize;
    /// Force of the actuator of dof `j` for input `u` when the actuator itself moves at `w`.
    fn actuator_force(&self, j: usize, u: &SVector<f64, NU>, w: f64) -> f64;
    /// The derivative with the actuator force on dof `j` replaced by `force`.
    fn derivative_with_force(
        &self,
        t_s: f64,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        j: usize,
        force: f64,
    ) -> SVector<f64, NX>;
    /// Indices of the outputs that measure dof `j`'s position and velocity, where there are.
    fn dof_outputs(&self, j: usize) -> (Option<usize>, Option<usize>);
}

/// Where the encoder of the backlash joint sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncoderSide {
    Motor,
    Load,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BacklashParams {
    /// The joint or axis (0-based) with backlash.
    pub joint: usize,
    /// Total width of the dead band `2 alpha` (rad or m).
    pub width: f64,
    /// Motor-side inertia `J_m` (kg m^2 or kg).
    pub motor_inertia: f64,
    /// Shaft stiffness `k_s` in contact (N m/rad or N/m).
    pub stiffness: f64,
    /// Shaft damping `d_s` in contact (N m s/rad or N s/m).
    pub damping: f64,
    pub encoder: EncoderSide,
}

/// `M` (with `NX` states and `NU` inputs) with backlash on one joint; `NXB = NX + 2` (checked
/// at compile time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backlash<M, const NX: usize, const NU: usize, const NXB: usize> {
    pub base: M,
    pub params: BacklashParams,
}

impl<M, const NX: usize, const NU: usize, const NXB: usize> Backlash<M, NX, NU, NXB> {
    pub fn new(base: M, params: BacklashParams) -> Self {
        const { assert!(NXB == NX + 2, "backlash adds two states") };
        Self { base, params }
    }

    fn split(xb: &SVector<f64, NXB>) -> (SVector<f64, NX>, f64, f64) {
        (SVector::from_fn(|i, _| xb[i]), xb[NX], xb[NX + 1])
    }

    /// The shaft force for motor-side `(theta_m, w_m)` and load-side `(q, q')`.
    pub fn shaft_force(&self, theta_m: f64, w_m: f64, q: f64, q_dot: f64) -> f64 {
        let p = &self.params;
        let alpha = 0.5 * p.width;
        let d = theta_m - q;
        if d > alpha {
            p.stiffness * (d - alpha) + p.damping * (w_m - q_dot)
        } else if d < -alpha {
            p.stiffness * (d + alpha) + p.damping * (w_m - q_dot)
        } else {
            0.0
        }
    }
}

impl<M, const NX: usize, const NU: usize, const NXB: usize> Dynamics<NXB, NU>
    for Backlash<M, NX, NU, NXB>
where
    M: Actuated<NX, NU>,
{
    fn derivative(
        &self,
        t_s: f64,
        xb: &SVector<f64, NXB>,
        u: &SVector<f64, NU>,
    ) -> SVector<f64, NXB> {
        let (x, theta_m, w_m) = Self::split(xb);
        let j = self.params.joint;
        let n = self.base.dofs();
        let shaft = self.shaft_force(theta_m, w_m, x[j], x[n + j]);
        let dx = self.base.derivative_with_force(t_s, &x, u, j, shaft);
        let motor_acc = (self.base.actuator_force(j, u, w_m) - shaft) / self.params.motor_inertia;
        SVector::from_fn(|i, _| match i {
            i if i < NX => dx[i],
            i if i == NX => w_m,
            _ => motor_acc,
        })
    }

    fn impact(&self) -> Option<&dyn Impact<NXB>> {
        self.base.impact().map(|_| self as &dyn Impact<NXB>)
    }
}

impl<M, const NX: usize, const NU: usize, const NXB: usize> Impact<NXB> for Backlash<M, NX, NU, NXB>
where
    M: Actuated<NX, NU>,
{
    fn gap(&self, xb: &SVector<f64, NXB>) -> f64 {
        let (x, _, _) = Self::split(xb);
        self.base.impact().map_or(-1.0, |imp| imp.gap(&x))
    }

    fn jump(&self, xb: &SVector<f64, NXB>) -> SVector<f64, NXB> {
        let (x, theta_m, w_m) = Self::split(xb);
        let Some(imp) = self.base.impact() else {
            return *xb;
        };
        let y = imp.jump(&x);
        SVector::from_fn(|i, _| match i {
            i if i < NX => y[i],
            i if i == NX => theta_m,
            _ => w_m,
        })
    }
}

impl<M, const NX: usize, const NU: usize, const NY: usize, const NXB: usize> Model<NXB, NU, NY>
    for Backlash<M, NX, NU, NXB>
where
    M: Actuated<NX, NU> + Model<NX, NU, NY>,
{
    fn braked(&self, xb: &SVector<f64, NXB>) -> SVector<f64, NXB> {
        // The base's velocities and the motor's.
        let n = self.base.dofs();
        SVector::from_fn(|i, _| {
            if (n..2 * n).contains(&i) || i == NX + 1 {
                0.0
            } else {
                xb[i]
            }
        })
    }

    fn actuator_velocity(&self, xb: &SVector<f64, NXB>, i: usize) -> f64 {
        // The backlash joint's actuator is the motor side; the others are the base's.
        if i == self.params.joint {
            xb[NX + 1]
        } else {
            xb[self.base.dofs() + i]
        }
    }

    fn output(&self, xb: &SVector<f64, NXB>) -> SVector<f64, NY> {
        let (x, theta_m, w_m) = Self::split(xb);
        let mut y = self.base.output(&x);
        if self.params.encoder == EncoderSide::Motor {
            let (pos, vel) = self.base.dof_outputs(self.params.joint);
            if let Some(i) = pos {
                y[i] = theta_m;
            }
            if let Some(i) = vel {
                y[i] = w_m;
            }
        }
        y
    }

    fn output_kinds(&self) -> [OutputKind; NY] {
        self.base.output_kinds()
    }

    fn contact_force_n(&self, xb: &SVector<f64, NXB>) -> Option<f64> {
        self.base.contact_force_n(&Self::split(xb).0)
    }

    fn input_bounds(&self) -> SVector<f64, NU> {
        self.base.input_bounds()
    }

    /// The motor side starts centred in the gap, moving with the load.
    fn state_from_nominal(&self, x0: &[f64]) -> SVector<f64, NXB> {
        let n = self.base.dofs();
        let j = self.params.joint;
        SVector::from_fn(|i, _| match i {
            i if i < NX => x0[i],
            i if i == NX => x0[j],
            _ => x0[n + j],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::rk4_step;
    use crate::xy_table::{XyParams, XyTable};
    use nalgebra::{Vector2, Vector6};

    fn table(width: f64) -> Backlash<XyTable, 4, 2, 6> {
        Backlash::new(
            XyTable::new(XyParams::TABLE),
            BacklashParams {
                joint: 0,
                width,
                motor_inertia: 0.1,
                stiffness: 1e4,
                damping: 20.0,
                encoder: EncoderSide::Motor,
            },
        )
    }

    #[test]
    fn no_force_passes_inside_the_gap() {
        let b = table(0.01);
        assert_eq!(b.shaft_force(0.004, 3.0, 0.0, 0.0), 0.0);
        assert_eq!(b.shaft_force(-0.0049, -3.0, 0.0, 0.0), 0.0);
        assert!((b.shaft_force(0.006, 0.0, 0.0, 0.0) - 1e4 * 0.001).abs() < 1e-12);
        // Motor pushed hard but inside the gap: the load (at rest, friction aside) feels nothing.
        let xb = Vector6::new(0.0, 0.0, 0.0, 0.0, 0.002, 0.5);
        let d = b.derivative(0.0, &xb, &Vector2::new(10.0, 0.0));
        assert_eq!(d[2], 0.0, "load accelerates inside the gap");
        assert!(
            (d[5] - 1.0 * 10.0 / 0.1).abs() < 1e-12,
            "motor accel {}",
            d[5]
        );
        // The motor-side encoder reads the motor.
        let y = b.output(&xb);
        assert_eq!((y[0], y[2]), (0.002, 0.5));
    }

    #[test]
    fn the_load_follows_the_motor_with_a_hysteresis_loop_of_the_gap_width() {
        let width = 0.01;
        let b = table(width);
        let mut xb = b.state_from_nominal(&[0.0, 0.0, 0.0, 0.0]);
        let h = 1e-3;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..10_000 {
            let t = f64::from(k) * h;
            // Motor side position-controlled along a slow sinusoid (0.05 m, 0.2 Hz).
            let r = 0.05 * (2.0 * std::f64::consts::PI * 0.2 * t).sin();
            let u = Vector2::new(400.0 * (r - xb[4]) - 40.0 * xb[5], 0.0);
            xb = rk4_step(&b, t, &xb, &u, h);
            if t > 2.5 {
                let d = xb[4] - xb[0];
                lo = lo.min(d);
                hi = hi.max(d);
            }
        }
        // theta_m - q runs from -alpha to +alpha (plus the shaft's small deflection).
        let loop_width = hi - lo;
        assert!(
            (loop_width - width).abs() < 0.1 * width,
            "hysteresis loop {loop_width} m for a gap of {width} m ({lo}..{hi})"
        );
        // Without backlash the loop closes.
        let stiff = table(0.0);
        let mut xs = stiff.state_from_nominal(&[0.0; 4]);
        let mut spread = 0.0f64;
        for k in 0..10_000 {
            let t = f64::from(k) * h;
            let r = 0.05 * (2.0 * std::f64::consts::PI * 0.2 * t).sin();
            let u = Vector2::new(400.0 * (r - xs[4]) - 40.0 * xs[5], 0.0);
            xs = rk4_step(&stiff, t, &xs, &u, h);
            if t > 2.5 {
                spread = spread.max((xs[4] - xs[0]).abs());
            }
        }
        assert!(
            spread < 0.05 * width,
            "no gap, yet {spread} m between motor and load"
        );
    }
}
