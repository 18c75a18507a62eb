//! The trace row a tick leaves in its record ([`Ticker::last_record`]), for the driver to hand
//! to the telemetry ring: the law's state, reference and input, or (tripped) the safe action's
//! with only the finite values of the sample.

use crate::tick::law::LawOutput;
use crate::tick::ticker::Ticker;
use crate::types::{Phase, TraceRow};
use msgs::{ActuatorCommand, MAX_INPUTS, MAX_STATES, PlantSample, sample_flags};

impl<const NX: usize, const NU: usize> Ticker<NX, NU> {
    /// The row of a tick that applied the law.
    pub(super) fn record_law(
        &mut self,
        s: &PlantSample,
        law: &LawOutput<NX, NU>,
        cmd: &ActuatorCommand,
    ) {
        let mut xr = [0.0; MAX_STATES];
        let mut xs = [0.0; MAX_STATES];
        xr[..NX].copy_from_slice(law.x_ref.as_slice());
        xs[..NX].copy_from_slice(law.x.as_slice());
        self.record.row = TraceRow {
            phase: law.phase,
            k: law.k,
            period_ns: cmd.period_ns,
            table_id: cmd.table_id,
            plant_time_ns: s.plant_time_ns,
            sample_seq: s.seq,
            x: xs,
            x_ref: xr,
            u: cmd.inputs,
            cmd_flags: cmd.flags,
            true_x: (s.flags & sample_flags::TRUE_STATE_VALID != 0).then_some(s.true_state),
            contact_force_n: (s.flags & sample_flags::CONTACT_FORCE_VALID != 0)
                .then_some(s.contact_force_n),
            tick_mono_ns: 0,
            sample_stamp_mono_ns: 0,
            tick: 0,
        };
    }

    /// The row of a tripped tick (its safe command `cmd`).
    pub(super) fn record_tripped(&mut self, s: &PlantSample, cmd: &ActuatorCommand) {
        let n = (s.n_outputs as usize).min(NX);
        let mut xs = [0.0; MAX_STATES];
        for (i, v) in xs.iter_mut().enumerate().take(n) {
            // Only finite values go to the trace (a NaN sample shows as 0 there).
            let y = s.outputs[i];
            *v = if y.is_finite() { y } else { 0.0 };
        }
        let mut xr = [0.0; MAX_STATES];
        xr[..NX].copy_from_slice(self.schedule().entry(cmd.k).x_ref.as_slice());
        self.record.row = TraceRow {
            phase: Phase::Tripped,
            k: cmd.k,
            period_ns: cmd.period_ns,
            table_id: cmd.table_id,
            plant_time_ns: s.plant_time_ns,
            sample_seq: s.seq,
            x: xs,
            x_ref: xr,
            u: [0.0; MAX_INPUTS],
            cmd_flags: cmd.flags,
            true_x: None,
            contact_force_n: None,
            tick_mono_ns: 0,
            sample_stamp_mono_ns: 0,
            tick: 0,
        };
    }
}
