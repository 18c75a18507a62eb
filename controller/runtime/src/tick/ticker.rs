//! The [`Ticker`]: the controller's state from one tick to the next (the schedules, the phase
//! and the schedule index, the estimator, the fault bookkeeping, the command sequence), made
//! once before the first tick, its set-up, what the driver and the control plane read of it, and
//! the period swap between two ticks. The steps of a tick are the sibling modules'.

use crate::force::ForceState;
use crate::schedule::{Schedule, ScheduleEntry};
use crate::tick::latency::LatencyRing;
use crate::tick::settings::{ApproachTicks, FaultLimits};
use crate::types::{DaemonState, Phase, TickRecord, TripReason};
use msgs::{MAX_INPUTS, MAX_STATES};
use nalgebra::SVector;

/// Counters of a run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TickStats {
    pub approach_ticks: u64,
    pub run_ticks: u64,
    /// Scheduled ticks skipped because the loop woke late.
    pub skipped_ticks: u64,
    /// Ticks that saw no new sample since the previous tick.
    pub stale_ticks: u64,
    /// Ticks whose command was clamped.
    pub saturated_ticks: u64,
    /// Samples received twice or out of order (seen by [`Ticker::observe`]).
    pub duplicate_samples: u64,
    /// Samples missing between two received ones.
    pub gap_samples: u64,
    /// Samples stamped later than the tick that used them.
    pub future_samples: u64,
    /// Samples older than the configured age at the tick that used them.
    pub old_samples: u64,
    /// Trips (the first one ends a launch; a daemon latches each until `arm`).
    pub trips: u64,
    /// A plant's sample sequence began again with newer stamps (the plant restarted).
    pub plant_restarts: u64,
    pub last_plant_time_ns: u64,
}

/// `Clone` for batches of runs from one set-up (`controller montecarlo`): a copy is made
/// before its first tick, never in a loop.
#[derive(Clone)]
pub struct Ticker<const NX: usize, const NU: usize> {
    /// One schedule per period the table has (the same time origin and final time); `current`
    /// is the one applied.
    pub(super) schedules: Vec<Schedule<NX, NU>>,
    pub(super) current: usize,
    /// Settled at the initial state: go on to the motion (launch), or wait for `start`.
    pub(super) auto_start: bool,
    /// The law of the `Hold` phase: the held point (positions of `x_ref[k]`, zero velocities),
    /// the hold gain, the hold input.
    pub(super) hold_entry: ScheduleEntry<NX, NU>,
    pub(super) u_max: SVector<f64, NU>,
    pub(super) approach: Option<ApproachTicks>,
    /// Index of the last scheduled tick (`duration / period`).
    pub(super) k_final: u64,
    pub(super) phase: Phase,
    pub(super) k: u64,
    pub(super) settled: u32,
    /// `stats.approach_ticks` when the current approach began (the timeout counts from it).
    pub(super) approach_started: u64,
    pub(super) cmd_seq: u64,
    pub(super) last_sample_seq: Option<u64>,
    /// The recent commands, for the latencies the plant's samples report.
    pub(super) latency: LatencyRing,
    pub stats: TickStats,
    /// The compensator's estimate of `x - x_ref` for the coming sample (LQG tables).
    pub(super) dx_hat: SVector<f64, NX>,
    /// The estimate the last tick used (for the coming sample's, re-expressed at a swap).
    pub(super) dx_hat_prev: SVector<f64, NX>,
    /// Per-state maximum of |x - x_ref| over the run phase.
    pub max_error: SVector<f64, NX>,
    /// x - x_ref at the last run tick.
    pub final_error: SVector<f64, NX>,
    /// The last tick's trace row and measured latencies.
    pub(super) record: TickRecord,
    pub(super) faults: FaultLimits<NX>,
    /// Consecutive ticks without a fresh sample.
    pub(super) stale_run: u32,
    /// The latched trip.
    pub(super) trip: Option<TripReason>,
    /// The next command carries `RESET` (clears a latched plant trip): the first of a run and
    /// the first after `arm`.
    pub(super) reset_pending: bool,
    /// Sequence number and stamp of the last command that carried `RESET`: a plant stop
    /// reported by a sample that applied it or a later command, after it was published, is this
    /// run's (older ones are the stop it cleared, or a previous controller's).
    pub(super) reset_seq: Option<(u64, u64)>,
    /// Consecutive fresh, finite samples (for `arm`).
    pub(super) valid_run: u32,
    /// (sequence, stamp, plant time) of the newest sample received (duplicates, gaps, restarts).
    pub(super) last_seen_seq: Option<(u64, u64, u64)>,
    /// The outer force loop's state (soft-contact force designs, [`crate::force`]).
    pub(super) force: ForceState,
    /// `u_(k-1)`: the inputs of the last command published (kept across period swaps).
    pub(super) u_prev: SVector<f64, NU>,
    /// `u_ff_(k-1)`: the feed-forward the last tick's law used (kept across period swaps);
    /// after a disarmed or tripped tick, `u_(k-1)` itself (no deviation to correct).
    pub(super) u_ff_prev: SVector<f64, NU>,
}

impl<const NX: usize, const NU: usize> Ticker<NX, NU> {
    /// `k_final`: index of the last scheduled tick.
    pub fn new(
        schedule: Schedule<NX, NU>,
        u_max: SVector<f64, NU>,
        approach: Option<ApproachTicks>,
        k_final: u64,
    ) -> Self {
        const { assert!(NX <= MAX_STATES && NU <= MAX_INPUTS) };
        let hold_entry = *schedule.entry(u64::MAX);
        let faults = FaultLimits::defaults(schedule.period_ns());
        Self {
            faults,
            stale_run: 0,
            trip: None,
            reset_pending: true,
            reset_seq: None,
            valid_run: 0,
            last_seen_seq: None,
            force: ForceState::default(),
            schedules: vec![schedule],
            current: 0,
            auto_start: true,
            hold_entry,
            u_max,
            approach,
            k_final,
            phase: if approach.is_some() {
                Phase::Approach
            } else {
                Phase::Run
            },
            k: 0,
            settled: 0,
            approach_started: 0,
            cmd_seq: 0,
            last_sample_seq: None,
            latency: LatencyRing::default(),
            stats: TickStats::default(),
            dx_hat: SVector::zeros(),
            dx_hat_prev: SVector::zeros(),
            max_error: SVector::zeros(),
            final_error: SVector::zeros(),
            record: TickRecord::EMPTY,
            u_prev: SVector::zeros(),
            u_ff_prev: SVector::zeros(),
        }
    }

    /// Add the schedules of the table's other periods (all sharing the time origin and the
    /// final time), for period swaps. Set-up only.
    pub fn with_other_periods(mut self, others: Vec<Schedule<NX, NU>>) -> Self {
        self.schedules.extend(others);
        self
    }

    /// The fault limits (set-up).
    pub fn with_faults(mut self, faults: FaultLimits<NX>) -> Self {
        self.faults = faults;
        self
    }

    /// Start disarmed and wait for `arm` and `start` (a daemon), instead of approaching and
    /// running at once (launch).
    pub fn start_disarmed(mut self) -> Self {
        self.auto_start = false;
        self.phase = Phase::Disarmed;
        self
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn is_finished(&self) -> bool {
        matches!(
            self.phase,
            Phase::Done | Phase::ApproachTimedOut | Phase::Tripped
        )
    }

    /// The daemon state.
    pub fn state(&self) -> DaemonState {
        self.phase.state()
    }

    /// Arrived at the reference's initial state (armed and settled).
    pub fn at_start(&self) -> bool {
        self.phase == Phase::Armed
    }

    /// The latched trip, if any.
    pub fn trip(&self) -> Option<TripReason> {
        self.trip
    }

    /// `u_(k-1) - u_ff_(k-1)`: the last command's inputs less the feed-forward its law used,
    /// what the next tick's `K_u` acts on.
    pub fn previous_input_deviation(&self) -> SVector<f64, NU> {
        self.u_prev - self.u_ff_prev
    }

    /// The schedule applied now.
    pub fn schedule(&self) -> &Schedule<NX, NU> {
        &self.schedules[self.current]
    }

    /// The schedule `index` (of [`Self::schedule_index`]).
    pub fn schedule_at(&self, index: usize) -> &Schedule<NX, NU> {
        &self.schedules[index]
    }

    /// The periods available for a swap, ns.
    pub fn periods_ns(&self) -> impl Iterator<Item = u64> + '_ {
        self.schedules.iter().map(|s| s.period_ns())
    }

    /// The period of schedule `index`, ns.
    pub fn period_of(&self, index: usize) -> u64 {
        self.schedules[index].period_ns()
    }

    /// Index of the schedule of `period_ns`.
    pub fn schedule_index(&self, period_ns: u64) -> Option<usize> {
        self.schedules
            .iter()
            .position(|s| s.period_ns() == period_ns)
    }

    /// The schedule index the next tick applies.
    pub fn k(&self) -> u64 {
        self.k
    }

    /// The interval from the tick about to run to the next, ns: during the motion the
    /// schedule's `t_(k+1) - t_k`, otherwise (approach, hold, after the motion) its period.
    pub fn next_interval_ns(&self) -> u64 {
        let s = self.schedule();
        if self.phase == Phase::Run {
            s.interval_ns(self.k)
        } else {
            s.period_ns()
        }
    }

    /// The motion time of the tick about to run, `t_k`, ns.
    pub fn motion_time_ns(&self) -> u64 {
        self.schedule().time_ns(self.k)
    }

    /// The last scheduled index of the current period.
    pub fn k_final(&self) -> u64 {
        self.k_final
    }

    /// The last tick's record: its trace row and the latencies the tick measured (the driver
    /// adds the wake-up, period error and compute time before pushing it).
    pub fn last_record(&self) -> &TickRecord {
        &self.record
    }

    /// Apply the schedule `index` from the next tick on, with schedule index `k_new` (the
    /// instant of that tick on the new period's grid; ignored outside a motion). The next
    /// tick is `fraction` of the old period after the last one (1 where the grids agree):
    /// the estimator's prediction for the coming sample is re-expressed for that instant by
    /// interpolating between the last estimate and the prediction (first order in the
    /// interval). Between ticks, so no tick mixes two periods.
    pub fn swap(&mut self, index: usize, k_new: u64, fraction: f64) {
        let old = self.schedules[self.current].period_ns();
        let new = self.schedules[index].period_ns();
        if self.schedules[self.current].estimator().is_some() && fraction < 1.0 {
            self.dx_hat = self.dx_hat_prev + (self.dx_hat - self.dx_hat_prev) * fraction;
        }
        let both_uniform =
            self.schedules[self.current].is_uniform() && self.schedules[index].is_uniform();
        // Every table ends at the same final time: k_final is the last instant of the new grid
        // at or before the old one's (k_final scales with the period between uniform grids).
        self.k_final = if both_uniform {
            self.k_final * old / new
        } else {
            let end = self.schedules[self.current].time_ns(self.k_final);
            self.schedules[index].index_at_or_before(end)
        };
        self.current = index;
        let last = self.hold_entry.x_ref;
        self.hold_entry = ScheduleEntry {
            x_ref: last,
            ..*self.schedules[index].entry(u64::MAX)
        };
        self.hold_entry.u_ff = *self.schedules[index].hold_input();
        match self.phase {
            Phase::Run => self.k = k_new.min(self.k_final),
            Phase::Done => self.k = self.k_final,
            _ => {}
        }
    }
}
