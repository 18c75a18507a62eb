//! The tick: what the controller does with one plant sample, independent of how it is driven
//! (real-time deadlines or lock-step plant time). Pure bookkeeping and arithmetic on buffers made
//! in [`Ticker::new`]: no allocation, no lock, no log line, no syscall (tested under a counting
//! allocator in `tests/no_alloc.rs`). What a tick measures stays in [`Ticker::last_record`] for the
//! driver to hand to the telemetry ring ([`crate::telemetry`]).
//!
//! [`Ticker::tick`] is a sequence of steps, one module each:
//! - `checks`: the sample's freshness, finiteness and latencies, the trips it causes;
//! - `law`: the phase's entry, the force loop, the clamped law on the state or its estimate;
//! - `guard`: nothing non-finite is published, the following-error limit;
//! - `phases`: the phase machine (and the state requests between ticks);
//! - `command`: the command and its flags, or the safe action;
//! - `record`: the tick's trace row.
//!
//! The state the steps share is the [`Ticker`]'s (`ticker`); its set-up values are in
//! `settings`, the latency ring in `latency`.

mod checks;
mod command;
mod guard;
mod latency;
mod law;
mod phases;
mod record;
mod settings;
mod ticker;

pub use checks::{SizeError, check_sizes, sample_is_finite};
pub use settings::{
    ApproachTicks, DEFAULT_ARM_AFTER_SAMPLES, DEFAULT_SAMPLE_AGE_PERIODS, DEFAULT_STALE_TICKS,
    FaultLimits, SafeAction,
};
pub use ticker::{TickStats, Ticker};

use crate::types::Phase;
use msgs::{ActuatorCommand, PlantSample};

impl<const NX: usize, const NU: usize> Ticker<NX, NU> {
    /// One tick on the newest sample: the command to publish. `stamp_mono_ns` is taken just
    /// before the call. The caller has checked the sample's sizes once (see [`check_sizes`]).
    pub fn tick(&mut self, s: &PlantSample, stamp_mono_ns: u64) -> ActuatorCommand {
        self.check_sample(s, stamp_mono_ns);
        if self.phase == Phase::Tripped {
            return self.tripped(s, stamp_mono_ns);
        }
        let law = self.law(s);
        if let Some(why) = self.guard(&law) {
            self.latch(why);
            return self.tripped(s, stamp_mono_ns);
        }
        let flags = self.advance(&law);
        let cmd = self.command(s, stamp_mono_ns, &law, flags);
        // Disarmed, no input is applied and none was planned: no deviation to correct.
        let planned = (law.phase != Phase::Disarmed).then_some(&law.u_ff);
        self.remember_input(&cmd, planned);
        self.record_law(s, &law, &cmd);
        cmd
    }

    /// `u_(k-1)` and `u_ff_(k-1)` for the next tick's `K_u`: the command's inputs and the
    /// feed-forward its law planned (without one, the inputs themselves: no deviation).
    fn remember_input(&mut self, cmd: &ActuatorCommand, u_ff: Option<&nalgebra::SVector<f64, NU>>) {
        self.u_prev = nalgebra::SVector::from_fn(|i, _| cmd.inputs[i]);
        self.u_ff_prev = u_ff.copied().unwrap_or(self.u_prev);
    }

    /// The safe action and its trace row.
    fn tripped(&mut self, s: &PlantSample, stamp_mono_ns: u64) -> ActuatorCommand {
        let cmd = self.safe_command(s, stamp_mono_ns);
        self.remember_input(&cmd, None);
        self.record_tripped(s, &cmd);
        cmd
    }
}

#[cfg(test)]
mod tests;
