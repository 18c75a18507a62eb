//! The outer force loop of the soft-positioning scenario (Shieh & McInnis 1987, "Project
//! Description": position `m2` against the barrier "so that the reaction force from the wall is
//! minimum"; the force sensor measures the spring force `k (x1 - x2)` of (52a)-(52b)).
//!
//! Once the measured force `F_meas` (the force-sensor output) exceeds the force the reference
//! motion itself needs, `F_ref,k = c_f x_ref,k` (the spring force `k (x1_r - x2_r)` that
//! accelerates `m2` along the reference, zero at rest), by a contact threshold, contact is
//! latched and the law's position reference is corrected by the integral of the force error:
//!
//! `c_k = sat(c_{k-1} + g T (F_pre - F_meas,k))`, `x_ref,k <- x_ref,k + c_k e`,
//!
//! with `g` in m of reference per N s of force error, `T` the period, `sat` the clamp to
//! `|c| <= c_max`, and `e` the direction shifted: both positions, `e = [1, 1, 0, 0]` (a rigid
//! translation of the two masses). The inner loop is unchanged (`u = u_ff - K (x_hat - x_ref)`),
//! so in contact the reference moves into the barrier until the measured force is the preload:
//! an integral force controller around the position loop (the "outer set-point on the measured
//! contact force"), the explicit-force scheme of Raibert & Craig's hybrid control (the report's
//! \[13\]) reduced to one axis. At rest in contact the spring force equals the barrier's
//! reaction (`m2` is in equilibrium), so the steady contact force is the preload.
//!
//! - Sign: the barrier is approached from below (contact when `x2 > d`), so a force deficit
//!   (`F_pre > F_meas`) moves the reference forward.
//! - Anti-windup: conditional integration (the integral is frozen while the previous command was
//!   clamped, Åström & Hägglund) and the clamp `|c| <= c_max`.
//! - Estimator consistency: the compensator \[28a\] works on `x_hat - x_ref`. A rigid translation
//!   is an equilibrium direction of the free-motion model (`Phi e = e`), so shifting the
//!   reference by `dc e` keeps it a trajectory of the model with the same feed-forward, and the
//!   deviation estimate is re-expressed by `dx_hat -= dc e`: the absolute estimate is unchanged.
//! - Only in the phases that apply a motion (`Run`, `Done`, `Hold`); elsewhere the loop is reset
//!   (contact unlatched, correction zero).
//!
//! Real-time: [`ForceState::adjust`] is a few scalar operations on fixed-size values, no
//! allocation.

use crate::types::Phase;
use msgs::{MAX_OUTPUTS, PlantSample, command_flags};
use nalgebra::SVector;

/// Why a force loop cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ForceLoopError {
    #[error("the force sensor output index {0} is beyond the bus's {MAX_OUTPUTS} outputs")]
    OutputIndex(usize),
    #[error("{field} must be positive and finite, got {value}")]
    NotPositive { field: &'static str, value: f64 },
    #[error(
        "the contact threshold {threshold_n} N must be below the preload {preload_n} N (contact is detected before the preload is reached)"
    )]
    ThresholdAbovePreload { threshold_n: f64, preload_n: f64 },
}

/// The force loop's parameters (per schedule: the gain depends on the period's inner loop).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceLoop<const NX: usize> {
    output_index: usize,
    threshold_n: f64,
    preload_n: f64,
    gain_m_per_ns: f64,
    max_correction_m: f64,
    period_s: f64,
    shift: SVector<f64, NX>,
    sensor_row: SVector<f64, NX>,
}

impl<const NX: usize> ForceLoop<NX> {
    /// `output_index`: the force sensor among the plant's outputs, `sensor_row` its row `c_f` of
    /// the output matrix (the reference's own force is `c_f x_ref`); `shift`: the direction `e`
    /// the correction moves the reference along (the caller guarantees `Phi e = e`).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        output_index: usize,
        sensor_row: SVector<f64, NX>,
        threshold_n: f64,
        preload_n: f64,
        gain_m_per_ns: f64,
        max_correction_m: f64,
        period_s: f64,
        shift: SVector<f64, NX>,
    ) -> Result<Self, ForceLoopError> {
        if output_index >= MAX_OUTPUTS {
            return Err(ForceLoopError::OutputIndex(output_index));
        }
        for (field, value) in [
            ("threshold_n", threshold_n),
            ("preload_n", preload_n),
            ("gain_m_per_ns", gain_m_per_ns),
            ("max_correction_m", max_correction_m),
            ("period_s", period_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ForceLoopError::NotPositive { field, value });
            }
        }
        if threshold_n >= preload_n {
            return Err(ForceLoopError::ThresholdAbovePreload {
                threshold_n,
                preload_n,
            });
        }
        Ok(Self {
            output_index,
            threshold_n,
            preload_n,
            gain_m_per_ns,
            max_correction_m,
            period_s,
            shift,
            sensor_row,
        })
    }

    pub fn preload_n(&self) -> f64 {
        self.preload_n
    }

    pub fn gain_m_per_ns(&self) -> f64 {
        self.gain_m_per_ns
    }

    pub fn threshold_n(&self) -> f64 {
        self.threshold_n
    }
}

/// The loop's state in the ticker: contact latched, the correction `c` (m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceState {
    pub in_contact: bool,
    pub correction_m: f64,
}

impl ForceState {
    /// The reference the law regulates this tick: `x_ref` corrected (a copy; `x_ref` itself
    /// when there is no force loop). `prev_cmd_flags`: the flags of the previous command (its
    /// `SATURATED` freezes the integral); `dx_hat`: the compensator's deviation estimate,
    /// re-expressed for the moved reference.
    pub fn adjust<const NX: usize>(
        &mut self,
        force_loop: Option<&ForceLoop<NX>>,
        phase: Phase,
        s: &PlantSample,
        prev_cmd_flags: u32,
        dx_hat: &mut SVector<f64, NX>,
        x_ref: &SVector<f64, NX>,
    ) -> SVector<f64, NX> {
        let Some(fl) = force_loop else {
            return *x_ref;
        };
        if !matches!(phase, Phase::Run | Phase::Done | Phase::Hold) {
            *self = ForceState::default();
            return *x_ref;
        }
        let Some(&f_meas) = s.outputs.get(fl.output_index) else {
            return *x_ref;
        };
        if !self.in_contact && f_meas - fl.sensor_row.dot(x_ref) > fl.threshold_n {
            self.in_contact = true;
        }
        if self.in_contact && prev_cmd_flags & command_flags::SATURATED == 0 {
            let next = (self.correction_m
                + fl.gain_m_per_ns * fl.period_s * (fl.preload_n - f_meas))
                .clamp(-fl.max_correction_m, fl.max_correction_m);
            *dx_hat -= fl.shift * (next - self.correction_m);
            self.correction_m = next;
        }
        x_ref + fl.shift * self.correction_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector4;

    fn fl() -> ForceLoop<4> {
        ForceLoop::new(
            1,
            Vector4::new(1000.0, -1000.0, 0.0, 0.0),
            0.5,
            2.0,
            1e-3,
            2e-3,
            0.01,
            Vector4::new(1.0, 1.0, 0.0, 0.0),
        )
        .unwrap()
    }

    /// The table's reference at the tick.
    fn x_ref() -> Vector4<f64> {
        Vector4::new(0.1, 0.1, 0.0, 0.0)
    }

    fn sample(force_n: f64) -> PlantSample {
        let mut s = PlantSample::default();
        s.outputs[0] = 0.1;
        s.outputs[1] = force_n;
        s.n_outputs = 2;
        s
    }

    #[test]
    fn below_the_threshold_the_reference_is_untouched() {
        let mut st = ForceState::default();
        let mut dx = Vector4::zeros();
        for _ in 0..10 {
            let e = st.adjust(Some(&fl()), Phase::Run, &sample(0.3), 0, &mut dx, &x_ref());
            assert_eq!(e, x_ref());
        }
        assert!(!st.in_contact);
        assert_eq!(dx, Vector4::zeros());
        // The force the reference itself needs (1 mm of deflection: 1 N) is not contact.
        let mut accelerating = x_ref();
        accelerating[0] += 1e-3;
        let e = st.adjust(
            Some(&fl()),
            Phase::Run,
            &sample(1.2),
            0,
            &mut dx,
            &accelerating,
        );
        assert_eq!(e, accelerating);
        assert!(!st.in_contact);
        st.adjust(
            Some(&fl()),
            Phase::Run,
            &sample(1.6),
            0,
            &mut dx,
            &accelerating,
        );
        assert!(st.in_contact);
    }

    #[test]
    fn a_force_deficit_moves_the_reference_into_the_barrier_and_an_excess_out() {
        let mut st = ForceState::default();
        let mut dx = Vector4::new(1e-4, 2e-4, 0.0, 0.0);
        // 1 N measured, 2 N wanted: +g T (2 - 1) = +1e-5 m per tick on both positions.
        let e = st.adjust(Some(&fl()), Phase::Run, &sample(1.0), 0, &mut dx, &x_ref());
        assert!(st.in_contact);
        assert!((st.correction_m - 1e-5).abs() < 1e-18);
        assert!((e[0] - 0.10001).abs() < 1e-15 && (e[1] - 0.10001).abs() < 1e-15);
        assert_eq!(e[2], 0.0);
        // The deviation estimate moves by the opposite: x_ref + dx_hat is unchanged.
        assert!((dx[0] - (1e-4 - 1e-5)).abs() < 1e-18 && (dx[1] - (2e-4 - 1e-5)).abs() < 1e-18);
        // Latched: below the threshold again (a bounce) it keeps integrating forward.
        st.adjust(Some(&fl()), Phase::Run, &sample(0.0), 0, &mut dx, &x_ref());
        assert!((st.correction_m - 3e-5).abs() < 1e-18);
        // 3 N: too much, the reference backs off.
        st.adjust(Some(&fl()), Phase::Done, &sample(3.0), 0, &mut dx, &x_ref());
        assert!((st.correction_m - 2e-5).abs() < 1e-18);
    }

    #[test]
    fn the_integral_saturates_and_is_frozen_while_the_command_is_clamped() {
        let mut st = ForceState::default();
        let mut dx = Vector4::zeros();
        // No force at all after contact: it would run away; the clamp holds it at 2 mm.
        st.adjust(Some(&fl()), Phase::Run, &sample(1.0), 0, &mut dx, &x_ref());
        for _ in 0..1000 {
            st.adjust(Some(&fl()), Phase::Run, &sample(0.0), 0, &mut dx, &x_ref());
        }
        assert_eq!(st.correction_m, 2e-3);
        let e = st.adjust(Some(&fl()), Phase::Run, &sample(0.0), 0, &mut dx, &x_ref());
        assert!((e[0] - 0.102).abs() < 1e-15);
        // The estimate moved with every change of the correction, not more.
        assert!((dx[0] + 2e-3).abs() < 1e-15);
        // A saturated previous command freezes it, whatever the error.
        let frozen = st.correction_m;
        st.adjust(
            Some(&fl()),
            Phase::Run,
            &sample(5.0),
            command_flags::SATURATED,
            &mut dx,
            &x_ref(),
        );
        assert_eq!(st.correction_m, frozen);
        // Unclamped again, it integrates again.
        st.adjust(Some(&fl()), Phase::Run, &sample(5.0), 0, &mut dx, &x_ref());
        assert!(st.correction_m < frozen);
    }

    #[test]
    fn outside_a_motion_it_resets_and_without_a_loop_it_does_nothing() {
        let mut st = ForceState::default();
        let mut dx = Vector4::zeros();
        st.adjust(Some(&fl()), Phase::Run, &sample(1.0), 0, &mut dx, &x_ref());
        assert!(st.in_contact);
        let e = st.adjust(
            Some(&fl()),
            Phase::Disarmed,
            &sample(1.0),
            0,
            &mut dx,
            &x_ref(),
        );
        assert_eq!(st, ForceState::default());
        assert_eq!(e, x_ref());
        let e = st.adjust(None, Phase::Run, &sample(1.0), 0, &mut dx, &x_ref());
        assert_eq!(e, x_ref());
        assert!(!st.in_contact);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let shift = Vector4::new(1.0, 1.0, 0.0, 0.0);
        let row = Vector4::new(1000.0, -1000.0, 0.0, 0.0);
        assert_eq!(
            ForceLoop::new(99, row, 0.5, 2.0, 1e-3, 1e-3, 0.01, shift),
            Err(ForceLoopError::OutputIndex(99))
        );
        assert!(matches!(
            ForceLoop::new(1, row, 0.5, 2.0, -1.0, 1e-3, 0.01, shift),
            Err(ForceLoopError::NotPositive {
                field: "gain_m_per_ns",
                ..
            })
        ));
        assert!(matches!(
            ForceLoop::new(1, row, 3.0, 2.0, 1e-3, 1e-3, 0.01, shift),
            Err(ForceLoopError::ThresholdAbovePreload { .. })
        ));
    }
}
