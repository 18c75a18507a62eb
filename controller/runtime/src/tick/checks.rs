//! The sample checks: what the ticker makes of each sample before the law sees it. Received
//! samples are counted (duplicates, gaps, restarted plants, [`Ticker::observe`]); the tick's
//! sample is checked for freshness (a new sequence number, not stamped after the tick, not too
//! old) and finiteness, its latencies are measured, and the trips a sample causes are latched
//! (non-finite, stale too long, the plant stopped on its own). The sizes of a plant's samples
//! are checked once, before the first tick ([`check_sizes`]).

use crate::tick::ticker::Ticker;
use crate::types::{Phase, TripReason};
use msgs::{MAX_INPUTS, MAX_OUTPUTS, MAX_STATES, PlantSample, sample_flags};

/// Every value of a sample that its counts and flags say is meaningful is finite.
pub fn sample_is_finite(s: &PlantSample) -> bool {
    let fin = |v: &[f64]| v.iter().all(|x| x.is_finite());
    let n_out = (s.n_outputs as usize).min(MAX_OUTPUTS);
    let n_x = (s.n_states as usize).min(MAX_STATES);
    let n_u = (s.n_inputs as usize).min(MAX_INPUTS);
    fin(&s.outputs[..n_out])
        && fin(&s.applied_inputs[..n_u])
        && (s.flags & sample_flags::TRUE_STATE_VALID == 0 || fin(&s.true_state[..n_x]))
        && (s.flags & sample_flags::CONTACT_FORCE_VALID == 0 || s.contact_force_n.is_finite())
}

/// Why a plant's samples cannot drive this law.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SizeError {
    #[error(
        "the plant publishes {got} outputs; this law reads {need} (the full state, or what its table's estimator expects)"
    )]
    Outputs { got: u32, need: usize },
    #[error("the plant has {got} inputs; the schedule has {need}")]
    Inputs { got: u32, need: usize },
}

/// Check once, on the first sample, that the plant's sizes fit the law.
pub fn check_sizes<const NX: usize, const NU: usize>(
    s: &PlantSample,
    outputs: Option<usize>,
) -> Result<(), SizeError> {
    if let Some(need) = outputs
        && s.n_outputs as usize != need
    {
        return Err(SizeError::Outputs {
            got: s.n_outputs,
            need,
        });
    }
    if s.n_inputs as usize != NU {
        return Err(SizeError::Inputs {
            got: s.n_inputs,
            need: NU,
        });
    }
    Ok(())
}

/// The plant reports a stop of its own after it applied the `RESET` command `(seq, stamp)` or a
/// later one (a sequence number at least the reset's, applied after it was published: a
/// previous controller's commands carry other sequence numbers but were applied before).
fn plant_stopped(s: &PlantSample, reset: Option<(u64, u64)>) -> bool {
    s.flags & (sample_flags::TRIPPED | sample_flags::STOPPING) != 0
        && s.flags & sample_flags::COMMAND_APPLIED != 0
        && reset.is_some_and(|(seq, stamp)| {
            s.last_cmd_seq >= seq && s.last_cmd_applied_mono_ns >= stamp
        })
}

impl<const NX: usize, const NU: usize> Ticker<NX, NU> {
    /// A sample as it is received (every one the driver drains, not only the newest): counts
    /// duplicates, samples out of order, and gaps in the sequence.
    pub fn observe(&mut self, s: &PlantSample) {
        self.observe_from(s, false);
    }

    /// [`Self::observe`], told by the bus whether the sample comes from another publisher than
    /// the one before (a restarted plant: its sequence begins again, whatever the numbers say).
    pub fn observe_from(&mut self, s: &PlantSample, new_publisher: bool) {
        if new_publisher && self.last_seen_seq.is_some() {
            self.stats.plant_restarts += 1;
            self.last_seen_seq = Some((s.seq, s.stamp_mono_ns, s.plant_time_ns));
            return;
        }
        match self.last_seen_seq {
            Some((last, stamp, _)) if s.seq <= last && s.stamp_mono_ns <= stamp => {
                self.stats.duplicate_samples += 1;
                return;
            }
            // Older sequence or earlier plant time, newer stamp: a restarted plant counts from
            // 0 again (its first sample seen may be beyond the old one's last sequence number
            // when the old one lived shorter than the new one took to connect).
            Some((last, _, time)) if s.seq <= last || s.plant_time_ns < time => {
                self.stats.plant_restarts += 1
            }
            Some((last, _, _)) => self.stats.gap_samples += s.seq - last - 1,
            None => {}
        }
        self.last_seen_seq = Some((s.seq, s.stamp_mono_ns, s.plant_time_ns));
    }

    /// The tick's sample: freshness and its counters, the sample's age and the latencies it
    /// reports (into the tick's record), and the trips it causes (latched). A tick stamp of 0
    /// means no clock (unit tests, benches): then only the sequence counts for freshness.
    pub(super) fn check_sample(&mut self, s: &PlantSample, stamp_mono_ns: u64) {
        // Freshness: a new sequence number, not stamped after the tick, not too old.
        let new_seq = self.last_sample_seq != Some(s.seq);
        if !new_seq {
            self.stats.stale_ticks += 1;
        }
        let clock = stamp_mono_ns > 0;
        let future = clock && s.stamp_mono_ns > stamp_mono_ns;
        let old =
            clock && !future && stamp_mono_ns - s.stamp_mono_ns > self.faults.max_sample_age_ns;
        self.stats.future_samples += u64::from(future);
        self.stats.old_samples += u64::from(old && new_seq);
        let fresh = new_seq && !future && !old;
        self.stale_run = if fresh { 0 } else { self.stale_run + 1 };
        self.valid_run = if fresh && sample_is_finite(s) {
            self.valid_run.saturating_add(1)
        } else {
            0
        };
        self.last_sample_seq = Some(s.seq);
        self.record.sample_age_ns = (stamp_mono_ns >= s.stamp_mono_ns && s.stamp_mono_ns > 0)
            .then(|| (stamp_mono_ns - s.stamp_mono_ns).max(1));
        self.stats.last_plant_time_ns = s.plant_time_ns;

        let measured = self.latency.measure(s);
        self.record.round_trip_ns = measured.round_trip_ns;
        self.record.command_latency_ns = measured.command_latency_ns;
        self.record.plant_restarts = self.stats.plant_restarts;
        self.record.trip_code = self.trip.map_or(0, TripReason::code);

        // The trips a sample causes (a latched one stays until `arm`).
        if !matches!(self.phase, Phase::Tripped | Phase::ApproachTimedOut) {
            if !sample_is_finite(s) {
                self.latch(TripReason::NonFiniteSample);
            } else if self.stale_run >= self.faults.stale_ticks {
                self.latch(TripReason::StaleSamples);
            } else if self.phase != Phase::Disarmed && plant_stopped(s, self.reset_seq) {
                self.latch(TripReason::PlantStopped);
            }
        }
    }
}
