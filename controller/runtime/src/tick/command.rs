//! The command a tick publishes: its sequence number, the period and table id it was computed
//! with, the inputs and flags (`RESET` on the first command of a run and after `arm`), and the
//! safe action of a tripped controller. Each command is remembered for the latencies the
//! plant's samples report.

use crate::tick::law::LawOutput;
use crate::tick::settings::SafeAction;
use crate::tick::ticker::Ticker;
use crate::types::Phase;
use msgs::{ActuatorCommand, MAX_INPUTS, PlantSample, command_flags};

impl<const NX: usize, const NU: usize> Ticker<NX, NU> {
    /// The command that holds the plant where it is before the first sample was seen.
    pub fn initial_command(&mut self, stamp_mono_ns: u64) -> ActuatorCommand {
        let mut inputs = [0.0; MAX_INPUTS];
        inputs[..NU].copy_from_slice(self.schedule().hold_input().as_slice());
        self.u_prev = *self.schedule().hold_input();
        self.u_ff_prev = *self.schedule().hold_input();
        self.make_command(0, 0, stamp_mono_ns, inputs, command_flags::HOLD)
    }

    fn make_command(
        &mut self,
        answers: u64,
        k: u64,
        stamp_mono_ns: u64,
        inputs: [f64; MAX_INPUTS],
        flags: u32,
    ) -> ActuatorCommand {
        let seq = self.cmd_seq;
        self.cmd_seq += 1;
        ActuatorCommand {
            seq,
            answers_sample_seq: answers,
            stamp_mono_ns,
            period_ns: self.schedules[self.current].period_ns(),
            table_id: self.schedules[self.current].table_id(),
            k,
            sample_at_mono_ns: 0,
            inputs,
            n_inputs: NU as u32,
            flags,
        }
    }

    /// The command of a law that passed the guard, with the flags of the phase machine.
    pub(super) fn command(
        &mut self,
        s: &PlantSample,
        stamp_mono_ns: u64,
        law: &LawOutput<NX, NU>,
        mut flags: u32,
    ) -> ActuatorCommand {
        let mut inputs = [0.0; MAX_INPUTS];
        inputs[..NU].copy_from_slice(law.u.as_slice());
        if self.reset_pending && law.phase != Phase::Disarmed {
            flags |= command_flags::RESET;
            self.reset_pending = false;
        }
        let cmd = self.make_command(s.seq, law.k, stamp_mono_ns, inputs, flags);
        if flags & command_flags::RESET != 0 {
            self.reset_seq = Some((cmd.seq, cmd.stamp_mono_ns));
        }
        self.latency
            .remember(cmd.seq, s.stamp_mono_ns, stamp_mono_ns);
        cmd
    }

    /// The safe action of a tripped controller: zero inputs flagged `TRIP` (or `DISABLED`).
    pub(super) fn safe_command(&mut self, s: &PlantSample, stamp_mono_ns: u64) -> ActuatorCommand {
        let flags = match self.faults.safe_action {
            SafeAction::ZeroTorque => command_flags::TRIP,
            SafeAction::Disable => command_flags::TRIP | command_flags::DISABLED,
        };
        let k = self.k;
        let cmd = self.make_command(s.seq, k, stamp_mono_ns, [0.0; MAX_INPUTS], flags);
        self.latency
            .remember(cmd.seq, s.stamp_mono_ns, stamp_mono_ns);
        cmd
    }
}
