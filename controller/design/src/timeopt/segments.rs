//! Simulation of pieces of constant input with fixed RK4 steps and the forward sensitivities
//! of the states with respect to the pieces' parameters (lengths and inputs), with the
//! saltation matrices of velocity reversals: what the bang-bang search, the control
//! parameterization and the Pontryagin test integrate.

use crate::timeopt::Sens;
use crate::timeopt::sens::{rk4_step_sens, saltation};
use nalgebra::{SMatrix, SVector};
use plant_model::model::Dynamics;

/// One piece of constant input of a simulation with sensitivities.
#[derive(Debug, Clone)]
pub(crate) struct Segment<const NU: usize> {
    pub u: SVector<f64, NU>,
    pub len_s: f64,
    pub steps: usize,
    /// `d len / d p_k` as `(k, value)`.
    pub len_grad: Vec<(usize, f64)>,
    /// The input is `scale .* p[first..first + NU]`: its parameter columns and scale.
    pub u_param: Option<(usize, SVector<f64, NU>)>,
}

/// Result of [`simulate_segments`].
#[derive(Debug, Clone)]
pub struct SegSim<const NX: usize, const NU: usize> {
    /// Times of the step points (from 0), states there, and the input of the step that starts
    /// there (the last point repeats the last input).
    pub t_s: Vec<f64>,
    pub x: Vec<SVector<f64, NX>>,
    pub u: Vec<SVector<f64, NU>>,
    /// Index into the step points of each segment's end.
    pub seg_end: Vec<usize>,
    /// Sensitivities at the final point (`NX x P`).
    pub s_final: Sens<NX>,
    /// Sensitivities at every step point, when asked for.
    pub s_all: Vec<Sens<NX>>,
    /// State transition matrices `Phi(t_k, 0)` at every step point, when asked for.
    pub phi: Vec<SMatrix<f64, NX, NX>>,
    /// Velocity reversals where `f` jumps: `(time, state index)`.
    pub reversals: Vec<(f64, usize)>,
}

/// What [`simulate_segments`] records besides the states.
#[derive(Debug, Clone, Copy, Default)]
pub struct Record {
    pub sens_all: bool,
    pub transition: bool,
}

/// Integrate the segments one after the other with fixed RK4 steps, propagating the forward
/// sensitivities with respect to `n_params` parameters (the segment lengths and inputs depend
/// on them as the segments say), with the saltation matrices of velocity reversals.
pub(crate) fn simulate_segments<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    x0: &SVector<f64, NX>,
    segments: &[Segment<NU>],
    n_params: usize,
    rec: Record,
) -> SegSim<NX, NU> {
    let total: usize = segments.iter().map(|s| s.steps).sum();
    let mut out = SegSim {
        t_s: Vec::with_capacity(total + 1),
        x: Vec::with_capacity(total + 1),
        u: Vec::with_capacity(total + 1),
        seg_end: Vec::with_capacity(segments.len()),
        s_final: Sens::<NX>::zeros(n_params),
        s_all: Vec::new(),
        phi: Vec::new(),
        reversals: Vec::new(),
    };
    let mut x = *x0;
    let mut t = 0.0;
    let mut s = Sens::<NX>::zeros(n_params);
    let mut phi = SMatrix::<f64, NX, NX>::identity();
    out.t_s.push(t);
    out.x.push(x);
    out.u
        .push(segments.first().map_or(SVector::zeros(), |g| g.u));
    if rec.sens_all {
        out.s_all.push(s.clone());
    }
    if rec.transition {
        out.phi.push(phi);
    }
    for seg in segments {
        let steps = seg.steps.max(1);
        let h = seg.len_s / steps as f64;
        for _ in 0..steps {
            let st = rk4_step_sens(model, t, &x, &seg.u, h);
            let mut s_new = st.dx * &s;
            for &(k, g) in &seg.len_grad {
                let col = st.dh * (g / steps as f64);
                let mut c = s_new.column_mut(k);
                c += col;
            }
            if let Some((first, scale)) = seg.u_param {
                for i in 0..NU {
                    let col = st.du.column(i) * scale[i];
                    let mut c = s_new.column_mut(first + i);
                    c += col;
                }
            }
            let salt = saltation(model, t, &x, &st.x_next, &seg.u);
            if let Some((m, theta, j)) = salt {
                s_new = m * s_new;
                out.reversals.push((t + theta * h, j));
            }
            if rec.transition {
                phi = st.dx * phi;
                if let Some((m, _, _)) = salt {
                    phi = m * phi;
                }
                out.phi.push(phi);
            }
            s = s_new;
            x = st.x_next;
            t += h;
            out.t_s.push(t);
            out.x.push(x);
            out.u.push(seg.u);
            if rec.sens_all {
                out.s_all.push(s.clone());
            }
        }
        out.seg_end.push(out.x.len() - 1);
    }
    out.s_final = s;
    out
}
