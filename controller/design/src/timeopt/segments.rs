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
    if !rec.sens_all {
        return simulate_by_blocks(model, segments, rec, out, x, s);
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

/// [`simulate_segments`] when only the final sensitivities are asked for: instead of carrying
/// the `NX x P` sensitivity through every step, each segment `j` keeps its transition
/// `Phi_j = d x_end / d x_start`, input block `G_j = d x_end / d u_j` and step-length column
/// `tau_j = d x_end / d h_j` (fixed-size, with the same steps and saltation matrices), and one
/// backward sweep with `P_j = Phi_last ... Phi_j+1` gives `d x_N / d u_j = P_j G_j` and
/// `d x_N / d h_j = P_j tau_j`: `O(steps NX^2 (NX + NU))` instead of `O(steps NX^2 P)`, the
/// same derivatives up to rounding.
fn simulate_by_blocks<const NX: usize, const NU: usize, D: Dynamics<NX, NU> + ?Sized>(
    model: &D,
    segments: &[Segment<NU>],
    rec: Record,
    mut out: SegSim<NX, NU>,
    mut x: SVector<f64, NX>,
    mut s_final: Sens<NX>,
) -> SegSim<NX, NU> {
    let mut t = 0.0;
    let mut phi_total = SMatrix::<f64, NX, NX>::identity();
    let mut blocks: Vec<(SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>, SVector<f64, NX>)> =
        Vec::with_capacity(segments.len());
    for seg in segments {
        let steps = seg.steps.max(1);
        let h = seg.len_s / steps as f64;
        let mut phi = SMatrix::<f64, NX, NX>::identity();
        let mut gam = SMatrix::<f64, NX, NU>::zeros();
        let mut tau = SVector::<f64, NX>::zeros();
        for _ in 0..steps {
            let st = rk4_step_sens(model, t, &x, &seg.u, h);
            phi = st.dx * phi;
            gam = st.dx * gam + st.du;
            tau = st.dx * tau + st.dh;
            let salt = saltation(model, t, &x, &st.x_next, &seg.u);
            if let Some((m, theta, j)) = salt {
                phi = m * phi;
                gam = m * gam;
                tau = m * tau;
                out.reversals.push((t + theta * h, j));
            }
            if rec.transition {
                phi_total = st.dx * phi_total;
                if let Some((m, _, _)) = salt {
                    phi_total = m * phi_total;
                }
                out.phi.push(phi_total);
            }
            x = st.x_next;
            t += h;
            out.t_s.push(t);
            out.x.push(x);
            out.u.push(seg.u);
        }
        out.seg_end.push(out.x.len() - 1);
        blocks.push((phi, gam, tau));
    }
    // Backward sweep; `later` = Phi of every segment after the current one.
    let mut later = SMatrix::<f64, NX, NX>::identity();
    for (seg, (phi, gam, tau)) in segments.iter().zip(&blocks).rev() {
        let steps = seg.steps.max(1) as f64;
        if !seg.len_grad.is_empty() {
            let col = later * tau;
            for &(k, g) in &seg.len_grad {
                let mut c = s_final.column_mut(k);
                c += col * (g / steps);
            }
        }
        if let Some((first, scale)) = seg.u_param {
            let cols = later * gam;
            for i in 0..NU {
                let mut c = s_final.column_mut(first + i);
                c += cols.column(i) * scale[i];
            }
        }
        later *= phi;
    }
    out.s_final = s_final;
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;
    use plant_model::arm::{ArmParams, TwoLinkArm};

    /// The block form of the final sensitivities against the step-by-step propagation (the
    /// `sens_all` path), with inputs, lengths shared between segments and, under Coulomb
    /// friction, velocity reversals with their saltation matrices.
    #[test]
    fn block_sensitivities_equal_the_step_by_step_ones() {
        for params in [ArmParams::IBM7535, ArmParams::IBM7535_FRICTION] {
            let arm = TwoLinkArm::new(params);
            let us = [
                Vector2::new(25.0, 9.0),
                Vector2::new(-25.0, 9.0),
                Vector2::new(-25.0, -9.0),
                Vector2::new(10.0, -9.0),
            ];
            // Parameters: the four input pairs (scaled) and a common length, plus the second
            // segment's own length.
            let np = 2 * us.len() + 2;
            let segs: Vec<Segment<2>> = us
                .iter()
                .enumerate()
                .map(|(k, u)| Segment {
                    u: *u,
                    len_s: 0.15 + 0.05 * k as f64,
                    steps: 7 + k,
                    len_grad: if k == 1 {
                        vec![(np - 2, 0.25), (np - 1, 1.0)]
                    } else {
                        vec![(np - 2, 0.25)]
                    },
                    u_param: Some((2 * k, Vector2::new(25.0, 9.0))),
                })
                .collect();
            let x0 = SVector::<f64, 4>::new(0.1, -0.2, 0.3, 0.05);
            let fine = simulate_segments(
                &arm,
                &x0,
                &segs,
                np,
                Record {
                    sens_all: true,
                    transition: true,
                },
            );
            let blocks = simulate_segments(
                &arm,
                &x0,
                &segs,
                np,
                Record {
                    sens_all: false,
                    transition: true,
                },
            );
            assert_eq!(fine.x, blocks.x);
            assert_eq!(fine.reversals, blocks.reversals);
            assert_eq!(fine.phi.len(), blocks.phi.len());
            for (a, b) in fine.phi.iter().zip(&blocks.phi) {
                assert!((a - b).amax() <= 1e-12 * (1.0 + a.amax()));
            }
            let scale = 1.0 + fine.s_final.amax();
            let diff = (&fine.s_final - &blocks.s_final).amax();
            assert!(diff <= 1e-11 * scale, "{diff:e} of {scale}");
            if params.coulomb_nm[0] > 0.0 {
                assert!(
                    !fine.reversals.is_empty(),
                    "the friction case reverses a joint"
                );
            }
        }
    }
}
