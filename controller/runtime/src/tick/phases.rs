//! The phase machine: the state requests between ticks (`arm`, `disarm`, `start`, `hold`), the
//! latched trip, the ticks a late driver skipped, and each tick's step of the phase after the
//! law (the approach settling or timing out, the motion's index advancing to its end).

use crate::tick::law::LawOutput;
use crate::tick::settings::ApproachTicks;
use crate::tick::ticker::Ticker;
use crate::types::{DaemonState, Phase, Refusal, StateRequest, TripReason};
use msgs::command_flags;
use nalgebra::SVector;

impl<const NX: usize, const NU: usize> Ticker<NX, NU> {
    /// Latch a trip: the controller commands its safe action until `arm`.
    pub(super) fn latch(&mut self, why: TripReason) {
        if self.trip.is_none() {
            self.stats.trips += 1;
            self.record.trips = self.stats.trips;
        }
        self.trip = Some(why);
        self.record.trip_code = why.code();
        self.phase = Phase::Tripped;
    }

    /// A state request, between ticks. No allocation.
    pub fn request(&mut self, r: StateRequest) -> Result<DaemonState, Refusal> {
        use Phase::*;
        match (r, self.phase) {
            (StateRequest::Disarm, _) => {
                self.phase = Disarmed;
            }
            (StateRequest::Arm, Approach | Armed) => {}
            (StateRequest::Arm, Run) => return Err(Refusal::AlreadyRunning),
            (StateRequest::Arm, Disarmed | ApproachTimedOut | Tripped | Hold | Done)
                if self.valid_run < self.faults.arm_after_samples =>
            {
                return Err(Refusal::NoValidSamples);
            }
            (StateRequest::Arm, Disarmed | ApproachTimedOut | Tripped | Hold | Done) => {
                self.phase = Approach;
                self.settled = 0;
                self.approach_started = self.stats.approach_ticks;
                self.k = 0;
                self.trip = None;
                self.stale_run = 0;
                self.reset_pending = true;
                self.reset_seq = None;
                // An explicit arm waits for an explicit start.
                self.auto_start = false;
                self.dx_hat = SVector::zeros();
            }
            (StateRequest::Start, Armed) => {
                self.phase = Run;
                self.k = 0;
            }
            (StateRequest::Start, Hold) => self.phase = Run,
            (StateRequest::Start, Approach) => return Err(Refusal::NotAtStart),
            (StateRequest::Start, Run) => return Err(Refusal::AlreadyRunning),
            (StateRequest::Start, Disarmed) => return Err(Refusal::NotArmed),
            (StateRequest::Start, ApproachTimedOut | Tripped) => return Err(Refusal::Tripped),
            (StateRequest::Start, Done) => return Err(Refusal::Finished),
            (StateRequest::Hold, Run) => {
                let mut x = self.schedule().entry(self.k).x_ref;
                if NX.is_multiple_of(2) {
                    for v in x.iter_mut().skip(NX / 2) {
                        *v = 0.0;
                    }
                }
                self.hold_entry.x_ref = x;
                self.phase = Hold;
            }
            (StateRequest::Hold, Hold | Done | Armed) => {}
            (StateRequest::Hold, Approach | Disarmed) => return Err(Refusal::NotRunning),
            (StateRequest::Hold, ApproachTimedOut | Tripped) => return Err(Refusal::Tripped),
        }
        Ok(self.state())
    }

    /// The driver woke late and skipped `n` ticks: the schedule index moves with time (never past
    /// the last tick). Returns the number of scheduled ticks that were skipped.
    pub fn skip(&mut self, n: u64) -> u64 {
        match self.phase {
            Phase::Approach | Phase::Armed => {
                self.stats.approach_ticks += n;
                0
            }
            Phase::Run => {
                let skipped = n.min(self.k_final - self.k);
                self.k += skipped;
                self.stats.skipped_ticks += skipped;
                skipped
            }
            Phase::Done
            | Phase::ApproachTimedOut
            | Phase::Disarmed
            | Phase::Hold
            | Phase::Tripped => 0,
        }
    }

    /// The phase's step after a law that passed the guard: the saturation count, the approach
    /// settling (or timing out), the motion advancing (or ending). Returns the command's flags.
    pub(super) fn advance(&mut self, law: &LawOutput<NX, NU>) -> u32 {
        let mut flags = law.flags;
        if law.saturated {
            flags |= command_flags::SATURATED;
            self.stats.saturated_ticks += 1;
        }
        let error = law.x - law.x_ref;
        match law.phase {
            Phase::Approach | Phase::Armed => {
                self.stats.approach_ticks += 1;
                let a = self.approach.unwrap_or(ApproachTicks {
                    tolerance: f64::INFINITY,
                    settle_ticks: 1,
                    timeout_ticks: u64::MAX,
                });
                if error.amax() <= a.tolerance {
                    self.settled += 1;
                } else {
                    self.settled = 0;
                }
                if law.phase == Phase::Armed {
                    // Holding the initial state until `start`.
                } else if self.settled >= a.settle_ticks {
                    // A launch starts by itself once; after a re-arm, `start` is asked for.
                    self.phase = if self.auto_start {
                        Phase::Run
                    } else {
                        Phase::Armed
                    };
                    self.auto_start = false;
                } else if self.stats.approach_ticks - self.approach_started >= a.timeout_ticks {
                    self.phase = Phase::ApproachTimedOut;
                    flags |= command_flags::HOLD;
                }
            }
            Phase::Run => {
                self.stats.run_ticks += 1;
                for i in 0..NX {
                    self.max_error[i] = self.max_error[i].max(error[i].abs());
                }
                self.final_error = error;
                if self.k >= self.k_final {
                    self.phase = Phase::Done;
                    flags |= command_flags::FINAL;
                } else {
                    self.k += 1;
                }
            }
            Phase::Done | Phase::ApproachTimedOut => flags |= command_flags::HOLD,
            Phase::Hold | Phase::Disarmed | Phase::Tripped => {}
        }
        flags
    }
}
