//! The law of a tick: the entry the phase applies (the schedule's at `k`, its first during the
//! approach, the held point while holding), corrected by the outer force loop of a soft-contact
//! table, then `u = u_ff - K (x - x_ref) - K_u (u_(k-1) - u_ff_(k-1))` (the previous tick's
//! applied input and feed-forward; `K_u` is zero without input delay) clamped to the actuator
//! bounds on the measured state
//! or, with an LQG table, the compensator's estimate (whose prediction for the next sample it
//! updates). Disarmed, the law's input is not sent.

use crate::schedule::{clamp, control_law};
use crate::tick::ticker::Ticker;
use crate::types::Phase;
use msgs::{PlantSample, command_flags};
use nalgebra::SVector;

/// What the law made of one sample, before the guard and the phase machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput<const NX: usize, const NU: usize> {
    /// The phase the law ran in (the phase machine may leave it in this tick).
    pub phase: Phase,
    /// The schedule index applied.
    pub k: u64,
    /// The state the law acted on: measured, or estimated.
    pub x: SVector<f64, NX>,
    /// The reference it regulated (after the force loop's correction).
    pub x_ref: SVector<f64, NX>,
    /// The clamped input (zero disarmed).
    pub u: SVector<f64, NU>,
    /// The feed-forward the law used (the next tick's `u_ff_(k-1)`).
    pub u_ff: SVector<f64, NU>,
    /// The limiter clamped a component (never disarmed).
    pub saturated: bool,
    /// The command's flags so far: the phase's (`APPROACH`, `HOLD`, `DISABLED`).
    pub flags: u32,
}

impl<const NX: usize, const NU: usize> Ticker<NX, NU> {
    /// The law on sample `s` in the current phase (not tripped).
    pub(super) fn law(&mut self, s: &PlantSample) -> LawOutput<NX, NU> {
        let phase = self.phase;
        let schedule = &self.schedules[self.current];
        let (k, entry, u_ff, flags) = match phase {
            Phase::Approach | Phase::Armed => {
                let e = schedule.entry(0);
                (0, e, *schedule.hold_input(), command_flags::APPROACH)
            }
            Phase::Hold => (
                self.k,
                &self.hold_entry,
                self.hold_entry.u_ff,
                command_flags::HOLD,
            ),
            Phase::Disarmed => {
                let e = schedule.entry(self.k);
                (self.k, e, e.u_ff, command_flags::DISABLED)
            }
            _ => {
                let e = schedule.entry(self.k);
                (self.k, e, e.u_ff, 0)
            }
        };
        // The outer force loop of a soft-contact table corrects the law's reference.
        let mut entry = *entry;
        entry.x_ref = self.force.adjust(
            schedule.force_loop(),
            phase,
            s,
            self.record.row.cmd_flags,
            &mut self.dx_hat,
            &entry.x_ref,
        );
        let x_ref = entry.x_ref;
        self.dx_hat_prev = self.dx_hat;
        let du_prev = self.u_prev - self.u_ff_prev;
        // A tick without a fresh sample (the previous one again: the plant's sample of this
        // instant did not come within the wait; or too old, or stamped after the tick) does
        // not feed the old state back as if it were this instant's (at 1 kHz the high-gain
        // tracker would answer the reference's motion over a period as an error): it holds the
        // previous correction, u = u_ff + (u_(k-1) - u_ff_(k-1)). The compensator's input
        // comes from its prediction, made before this sample; its next prediction leaves the
        // measurement out.
        let stale = self.stale_run > 0;
        // The state the law acts on: measured, or the compensator's estimate [28].
        let (x, u, saturated) = match schedule.estimator() {
            None if stale => {
                let x = SVector::<f64, NX>::from_fn(|i, _| {
                    if i < s.n_outputs as usize {
                        s.outputs[i]
                    } else {
                        x_ref[i]
                    }
                });
                let (u, sat) = clamp(u_ff + du_prev, &self.u_max);
                (x, u, sat)
            }
            None => {
                // Open loop may read fewer outputs than states: the rest count as on reference.
                let x = SVector::<f64, NX>::from_fn(|i, _| {
                    if i < s.n_outputs as usize {
                        s.outputs[i]
                    } else {
                        x_ref[i]
                    }
                });
                let (u, sat) = control_law(&entry, &u_ff, &x, &du_prev, &self.u_max);
                (x, u, sat)
            }
            Some(est) => {
                let e = est.entry(k);
                let y =
                    SVector::<f64, NX>::from_fn(|i, _| if i < est.p { s.outputs[i] } else { 0.0 });
                let dy = y - e.c * x_ref;
                let x_hat = x_ref + self.dx_hat;
                let (u, sat) = control_law(&entry, &u_ff, &x_hat, &du_prev, &self.u_max);
                // The prediction for the next sample, with the inputs really applied (with an
                // input delay, the previous one over the interval's first tau); without a
                // fresh measurement Phi = (Phi - H C) + H C alone.
                let correction = if stale {
                    e.h * e.c * self.dx_hat
                } else {
                    e.h * dy
                };
                self.dx_hat =
                    e.a * self.dx_hat + correction + e.gamma * (u - u_ff) + e.gamma1 * du_prev;
                (x_hat, u, sat)
            }
        };
        // Disarmed: the drive is off; the law's input is not sent.
        let disarmed = phase == Phase::Disarmed;
        LawOutput {
            phase,
            k,
            x,
            x_ref,
            u: if disarmed { SVector::zeros() } else { u },
            u_ff,
            saturated: saturated && !disarmed,
            flags,
        }
    }
}
