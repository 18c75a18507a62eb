//! The tick: what the controller does with one plant sample, independent of how it is driven
//! (real-time deadlines or lock-step plant time). Pure bookkeeping and arithmetic on buffers made
//! in [`Ticker::new`]: no allocation, no lock, no log line, no syscall (tested under a counting
//! allocator in `tests/no_alloc.rs`). What a tick measures stays in [`Ticker::last_record`] for the
//! driver to hand to the telemetry ring ([`crate::telemetry`]).

use crate::schedule::{Schedule, ScheduleEntry, control_law};
use crate::telemetry::TickRecord;
use hdrhistogram::Histogram;
use msgs::{
    ActuatorCommand, MAX_INPUTS, MAX_OUTPUTS, MAX_STATES, PlantSample, command_flags, sample_flags,
};
use nalgebra::SVector;

/// Where the run is (finer than the daemon's [`DaemonState`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Bringing the plant to the reference's initial state.
    Approach,
    /// Applying the schedule, `k = 0..=n`.
    Run,
    /// The scheduled motion is complete: the final reference point is regulated.
    Done,
    /// The approach did not arrive within its timeout.
    ApproachTimedOut,
    /// No motion: the commands say `DISABLED` (the drive stands still).
    Disarmed,
    /// At the reference's initial state, regulating it, waiting for `start`.
    Armed,
    /// A motion interrupted by `hold`: the reference point of index `k` is regulated.
    Hold,
    /// A fault tripped the controller: it commands its safe action until `arm`.
    Tripped,
}

impl Phase {
    pub fn code(self) -> u8 {
        match self {
            Phase::Approach => 0,
            Phase::Run => 1,
            Phase::Done => 2,
            Phase::ApproachTimedOut => 3,
            Phase::Disarmed => 4,
            Phase::Armed => 5,
            Phase::Hold => 6,
            Phase::Tripped => 7,
        }
    }

    /// The daemon state this phase belongs to.
    pub fn state(self) -> DaemonState {
        match self {
            Phase::Disarmed => DaemonState::Disarmed,
            Phase::Approach | Phase::Armed => DaemonState::Armed,
            Phase::Run => DaemonState::Running,
            Phase::Hold | Phase::Done => DaemonState::Holding,
            Phase::ApproachTimedOut | Phase::Tripped => DaemonState::Tripped,
        }
    }
}

/// The daemon's states, used by every request and by `status`:
/// - `disarmed`: commands say `DISABLED` (the plant stands still, its drive off);
/// - `armed`: bringing the plant to the reference's initial state and holding it there
///   (`at_start` in `status` tells whether it has arrived), ready for `start`;
/// - `running`: applying the schedule;
/// - `holding`: regulating the current reference point (after `hold`, or at the end of the
///   motion);
/// - `tripped`: latched until `arm` (the approach timed out; the faults issue adds its trips).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DaemonState {
    Disarmed,
    Armed,
    Running,
    Holding,
    Tripped,
}

impl DaemonState {
    pub fn name(self) -> &'static str {
        match self {
            DaemonState::Disarmed => "disarmed",
            DaemonState::Armed => "armed",
            DaemonState::Running => "running",
            DaemonState::Holding => "holding",
            DaemonState::Tripped => "tripped",
        }
    }
}

/// A state request the tick handles (a period swap and `stop` are the driver's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateRequest {
    Arm,
    Disarm,
    Start,
    Hold,
}

/// Why a request is refused (a stable code and a sentence).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    NotArmed,
    NotAtStart,
    AlreadyRunning,
    Tripped,
    Finished,
    NotRunning,
    NoSuchPeriod,
    SwapPending,
    /// `arm` before the configured number of consecutive valid samples (a plant that is not
    /// there, or is just coming back).
    NoValidSamples,
}

impl Refusal {
    pub fn code(self) -> &'static str {
        match self {
            Refusal::NotArmed => "not_armed",
            Refusal::NotAtStart => "not_at_start",
            Refusal::AlreadyRunning => "running",
            Refusal::Tripped => "tripped",
            Refusal::Finished => "finished",
            Refusal::NotRunning => "not_running",
            Refusal::NoSuchPeriod => "unavailable_period",
            Refusal::SwapPending => "swap_pending",
            Refusal::NoValidSamples => "no_valid_samples",
        }
    }

    pub fn message(self) -> &'static str {
        match self {
            Refusal::NotArmed => "disarmed: arm first",
            Refusal::NotAtStart => {
                "armed but not yet at the reference's initial state: wait until status says at_start"
            }
            Refusal::AlreadyRunning => "a motion is running: hold or disarm first",
            Refusal::Tripped => "tripped: arm to clear the trip",
            Refusal::Finished => "the motion is complete: arm to run it again",
            Refusal::NotRunning => "no motion to hold: not running",
            Refusal::NoSuchPeriod => "no gain table for that period",
            Refusal::SwapPending => "a period swap is already pending",
            Refusal::NoValidSamples => {
                "not enough consecutive valid samples from the plant yet (controller.faults.arm_after_samples): is it up?"
            }
        }
    }
}

/// What the controller commands once tripped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafeAction {
    /// Zero inputs flagged `TRIP`: the drive removes torque at once (stop category 0).
    ZeroTorque,
    /// Commands flagged `DISABLED`: the drive stands still, its brakes held.
    Disable,
}

/// Why the controller tripped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TripReason {
    /// No fresh sample for the configured number of consecutive ticks.
    StaleSamples,
    /// A non-finite value in a sample.
    NonFiniteSample,
    /// The law computed a non-finite input (a NaN gain, feed-forward or estimate).
    NonFiniteCommand,
    /// `|x_i - x_ref_i|` beyond the following-error limit of state `i`.
    FollowingError { state: usize },
    /// The plant reports a stop of its own (`sample_flags::TRIPPED` or `STOPPING`: its command
    /// watchdog, or a trip) after it applied this run's `RESET` command.
    PlantStopped,
}

impl TripReason {
    /// A number for [`crate::telemetry::Live::trip`] (0 is no trip).
    pub fn code(self) -> u64 {
        match self {
            TripReason::StaleSamples => 1,
            TripReason::NonFiniteSample => 2,
            TripReason::NonFiniteCommand => 3,
            TripReason::PlantStopped => 4,
            TripReason::FollowingError { state } => 16 + state as u64,
        }
    }

    /// The reason of a [`Self::code`]; `None` for 0 or an unknown code.
    pub fn from_code(code: u64) -> Option<Self> {
        Some(match code {
            1 => TripReason::StaleSamples,
            2 => TripReason::NonFiniteSample,
            3 => TripReason::NonFiniteCommand,
            4 => TripReason::PlantStopped,
            c if (16..16 + MAX_STATES as u64).contains(&c) => TripReason::FollowingError {
                state: (c - 16) as usize,
            },
            _ => return None,
        })
    }

    pub fn describe(self) -> String {
        match self {
            TripReason::StaleSamples => "no fresh sample for too many ticks".into(),
            TripReason::NonFiniteSample => "a non-finite value in a sample".into(),
            TripReason::NonFiniteCommand => "the law computed a non-finite input".into(),
            TripReason::FollowingError { state } => {
                format!("following error of state {} beyond its limit", state + 1)
            }
            TripReason::PlantStopped => {
                "the plant stopped on its own (its command watchdog or a trip)".into()
            }
        }
    }
}

/// The fault limits (`[controller.faults]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultLimits<const NX: usize> {
    /// Consecutive ticks without a fresh sample that trip (default 3).
    pub stale_ticks: u32,
    /// A sample older than this at the tick is stale, ns.
    pub max_sample_age_ns: u64,
    /// Per-state following-error limits during the motion (SI units); none by default.
    pub following_error: Option<SVector<f64, NX>>,
    pub safe_action: SafeAction,
    /// `arm` (from disarmed, tripped, done or hold) needs this many consecutive valid (fresh
    /// and finite) samples: the approach starts from a measured state.
    pub arm_after_samples: u32,
}

impl<const NX: usize> FaultLimits<NX> {
    /// Three ticks, samples older than three periods stale, no following-error limit, zero
    /// torque, `arm` after one valid sample (a config's default is 3).
    pub fn defaults(period_ns: u64) -> Self {
        Self {
            stale_ticks: 3,
            max_sample_age_ns: period_ns.saturating_mul(3),
            following_error: None,
            safe_action: SafeAction::ZeroTorque,
            arm_after_samples: 1,
        }
    }
}

/// Approach settings in ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApproachTicks {
    pub tolerance: f64,
    pub settle_ticks: u32,
    pub timeout_ticks: u64,
}

/// One row of the run's trace (fixed-size, so the trace buffer is allocated once).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    pub phase: Phase,
    /// Schedule index (0 during the approach).
    pub k: u64,
    /// The period and the table id of the schedule the tick applied.
    pub period_ns: u64,
    pub table_id: u64,
    pub plant_time_ns: u64,
    pub sample_seq: u64,
    /// Measured state used by the law.
    pub x: [f64; MAX_STATES],
    pub x_ref: [f64; MAX_STATES],
    pub u: [f64; MAX_INPUTS],
    pub cmd_flags: u32,
    /// The plant's true state (simulators only; `None` from a hardware plant).
    pub true_x: Option<[f64; MAX_STATES]>,
    /// The contact force the plant reports (`sample_flags::CONTACT_FORCE_VALID`), N.
    pub contact_force_n: Option<f64>,
}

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

/// Number of recent commands whose answered sample stamp is remembered for the latency.
const LATENCY_RING: usize = 64;

/// Histogram bounds: 1 ns .. 100 s, 3 significant digits.
pub fn new_histogram() -> Histogram<u64> {
    // Fixed bounds: recording never resizes (no allocation after construction).
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("constant histogram bounds are valid")
}

pub struct Ticker<const NX: usize, const NU: usize> {
    /// One schedule per period the table has (the same time origin and final time); `current`
    /// is the one applied.
    schedules: Vec<Schedule<NX, NU>>,
    current: usize,
    /// Settled at the initial state: go on to the motion (launch), or wait for `start`.
    auto_start: bool,
    /// The law of the `Hold` phase: the held point (positions of `x_ref[k]`, zero velocities),
    /// the hold gain, the hold input.
    hold_entry: ScheduleEntry<NX, NU>,
    u_max: SVector<f64, NU>,
    approach: Option<ApproachTicks>,
    /// Index of the last scheduled tick (`duration / period`).
    k_final: u64,
    phase: Phase,
    k: u64,
    settled: u32,
    /// `stats.approach_ticks` when the current approach began (the timeout counts from it).
    approach_started: u64,
    cmd_seq: u64,
    last_sample_seq: Option<u64>,
    /// (command seq, stamp of the sample it answered, stamp of its publication)
    ring: [(u64, u64, u64); LATENCY_RING],
    last_measured_cmd: Option<u64>,
    pub stats: TickStats,
    /// The compensator's estimate of `x - x_ref` for the coming sample (LQG tables).
    dx_hat: SVector<f64, NX>,
    /// The estimate the last tick used (for the coming sample's, re-expressed at a swap).
    dx_hat_prev: SVector<f64, NX>,
    /// Per-state maximum of |x - x_ref| over the run phase.
    pub max_error: SVector<f64, NX>,
    /// x - x_ref at the last run tick.
    pub final_error: SVector<f64, NX>,
    /// The last tick's trace row and measured latencies.
    record: TickRecord,
    faults: FaultLimits<NX>,
    /// Consecutive ticks without a fresh sample.
    stale_run: u32,
    /// The latched trip.
    trip: Option<TripReason>,
    /// The next command carries `RESET` (clears a latched plant trip): the first of a run and
    /// the first after `arm`.
    reset_pending: bool,
    /// Sequence number and stamp of the last command that carried `RESET`: a plant stop
    /// reported by a sample that applied it or a later command, after it was published, is this
    /// run's (older ones are the stop it cleared, or a previous controller's).
    reset_seq: Option<(u64, u64)>,
    /// Consecutive fresh, finite samples (for `arm`).
    valid_run: u32,
    /// (sequence, stamp, plant time) of the newest sample received (duplicates, gaps, restarts).
    last_seen_seq: Option<(u64, u64, u64)>,
    /// The outer force loop's state (soft-contact force designs, [`crate::force`]).
    force: crate::force::ForceState,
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
            force: crate::force::ForceState::default(),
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
            ring: [(u64::MAX, 0, 0); LATENCY_RING],
            last_measured_cmd: None,
            stats: TickStats::default(),
            dx_hat: SVector::zeros(),
            dx_hat_prev: SVector::zeros(),
            max_error: SVector::zeros(),
            final_error: SVector::zeros(),
            record: TickRecord {
                row: TraceRow {
                    phase: Phase::Approach,
                    k: 0,
                    period_ns: 0,
                    table_id: 0,
                    plant_time_ns: 0,
                    sample_seq: 0,
                    x: [0.0; MAX_STATES],
                    x_ref: [0.0; MAX_STATES],
                    u: [0.0; MAX_INPUTS],
                    cmd_flags: 0,
                    true_x: None,
                    contact_force_n: None,
                },
                wake_latency_ns: None,
                period_error_ns: None,
                compute_ns: None,
                sample_age_ns: None,
                command_latency_ns: None,
                round_trip_ns: None,
                plant_restarts: 0,
                trip_code: 0,
            },
        }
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

    /// The schedule applied now.
    pub fn schedule(&self) -> &Schedule<NX, NU> {
        &self.schedules[self.current]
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

    /// The latched trip, if any.
    pub fn trip(&self) -> Option<TripReason> {
        self.trip
    }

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

    fn latch(&mut self, why: TripReason) {
        if self.trip.is_none() {
            self.stats.trips += 1;
        }
        self.trip = Some(why);
        self.record.trip_code = why.code();
        self.phase = Phase::Tripped;
    }

    /// Start disarmed and wait for `arm` and `start` (a daemon), instead of approaching and
    /// running at once (launch).
    pub fn start_disarmed(mut self) -> Self {
        self.auto_start = false;
        self.phase = Phase::Disarmed;
        self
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

    /// The last scheduled index of the current period.
    pub fn k_final(&self) -> u64 {
        self.k_final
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
        self.current = index;
        // k_final scales with the period: every table ends at the same final time.
        self.k_final = self.k_final * old / new;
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

    /// The daemon state.
    pub fn state(&self) -> DaemonState {
        self.phase.state()
    }

    /// Arrived at the reference's initial state (armed and settled).
    pub fn at_start(&self) -> bool {
        self.phase == Phase::Armed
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

    /// The last tick's record: its trace row and the latencies the tick measured (the driver
    /// adds the wake-up, period error and compute time before pushing it).
    pub fn last_record(&self) -> &TickRecord {
        &self.record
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

    /// The command that holds the plant where it is before the first sample was seen.
    pub fn initial_command(&mut self, stamp_mono_ns: u64) -> ActuatorCommand {
        let mut inputs = [0.0; MAX_INPUTS];
        inputs[..NU].copy_from_slice(self.schedule().hold_input().as_slice());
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
            inputs,
            n_inputs: NU as u32,
            flags,
        }
    }

    /// The safe action of a tripped controller: zero inputs flagged `TRIP` (or `DISABLED`).
    fn safe_command(&mut self, s: &PlantSample, stamp_mono_ns: u64) -> ActuatorCommand {
        let flags = match self.faults.safe_action {
            SafeAction::ZeroTorque => command_flags::TRIP,
            SafeAction::Disable => command_flags::TRIP | command_flags::DISABLED,
        };
        let k = self.k;
        let cmd = self.make_command(s.seq, k, stamp_mono_ns, [0.0; MAX_INPUTS], flags);
        self.ring[(cmd.seq % LATENCY_RING as u64) as usize] =
            (cmd.seq, s.stamp_mono_ns, stamp_mono_ns);
        let n = (s.n_outputs as usize).min(NX);
        let mut xs = [0.0; MAX_STATES];
        for (i, v) in xs.iter_mut().enumerate().take(n) {
            // Only finite values go to the trace (a NaN sample shows as 0 there).
            let y = s.outputs[i];
            *v = if y.is_finite() { y } else { 0.0 };
        }
        let mut xr = [0.0; MAX_STATES];
        xr[..NX].copy_from_slice(self.schedule().entry(k).x_ref.as_slice());
        self.record.row = TraceRow {
            phase: Phase::Tripped,
            k,
            period_ns: cmd.period_ns,
            table_id: cmd.table_id,
            plant_time_ns: s.plant_time_ns,
            sample_seq: s.seq,
            x: xs,
            x_ref: xr,
            u: [0.0; MAX_INPUTS],
            cmd_flags: flags,
            true_x: None,
            contact_force_n: None,
        };
        cmd
    }

    fn measure_latency(&mut self, s: &PlantSample) {
        self.record.round_trip_ns = None;
        self.record.plant_restarts = self.stats.plant_restarts;
        self.record.trip_code = self.trip.map_or(0, TripReason::code);
        self.record.command_latency_ns = None;
        if s.flags & sample_flags::COMMAND_APPLIED == 0 {
            return;
        }
        if self.last_measured_cmd == Some(s.last_cmd_seq) {
            return;
        }
        let (seq, sample_stamp, publish_stamp) =
            self.ring[(s.last_cmd_seq % LATENCY_RING as u64) as usize];
        if seq == s.last_cmd_seq && s.last_cmd_applied_mono_ns >= sample_stamp {
            let applied = s.last_cmd_applied_mono_ns;
            self.record.round_trip_ns = Some((applied - sample_stamp).max(1));
            if applied >= publish_stamp {
                self.record.command_latency_ns = Some((applied - publish_stamp).max(1));
            }
            self.last_measured_cmd = Some(s.last_cmd_seq);
        }
    }

    /// One tick on the newest sample: the command to publish. `stamp_mono_ns` is taken just
    /// before the call. The caller has checked the sample's sizes once (see [`check_sizes`]).
    pub fn tick(&mut self, s: &PlantSample, stamp_mono_ns: u64) -> ActuatorCommand {
        // Freshness: a new sequence number, not stamped after the tick, not too old. A tick
        // stamp of 0 means no clock (unit tests, benches): then only the sequence counts.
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
        self.measure_latency(s);

        if !matches!(self.phase, Phase::Tripped | Phase::ApproachTimedOut) {
            if !sample_is_finite(s) {
                self.latch(TripReason::NonFiniteSample);
            } else if self.stale_run >= self.faults.stale_ticks {
                self.latch(TripReason::StaleSamples);
            } else if self.phase != Phase::Disarmed && plant_stopped(s, self.reset_seq) {
                self.latch(TripReason::PlantStopped);
            }
        }
        if self.phase == Phase::Tripped {
            return self.safe_command(s, stamp_mono_ns);
        }

        let phase = self.phase;
        let schedule = &self.schedules[self.current];
        let (k, entry, u_ff, mut flags) = match phase {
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
        let entry = &self.force.adjust(
            schedule.force_loop(),
            phase,
            s,
            self.record.row.cmd_flags,
            &mut self.dx_hat,
            entry,
        );
        let x_ref = entry.x_ref;
        self.dx_hat_prev = self.dx_hat;
        // The state the law acts on: measured, or the compensator's estimate [28].
        let (x, u, saturated) = match schedule.estimator() {
            None => {
                // Open loop may read fewer outputs than states: the rest count as on reference.
                let x = SVector::<f64, NX>::from_fn(|i, _| {
                    if i < s.n_outputs as usize {
                        s.outputs[i]
                    } else {
                        x_ref[i]
                    }
                });
                let (u, sat) = control_law(entry, &u_ff, &x, &self.u_max);
                (x, u, sat)
            }
            Some(est) => {
                let e = est.entry(k);
                let y =
                    SVector::<f64, NX>::from_fn(|i, _| if i < est.p { s.outputs[i] } else { 0.0 });
                let dy = y - e.c * x_ref;
                let x_hat = x_ref + self.dx_hat;
                let (u, sat) = control_law(entry, &u_ff, &x_hat, &self.u_max);
                // The prediction for the next sample, with the input really applied.
                self.dx_hat = e.a * self.dx_hat + e.h * dy + e.gamma * (u - u_ff);
                (x_hat, u, sat)
            }
        };
        // Disarmed: the drive is off; the law's input is not sent.
        let u = if phase == Phase::Disarmed {
            SVector::zeros()
        } else {
            u
        };
        let saturated = saturated && phase != Phase::Disarmed;
        // `f64::clamp` and the comparisons of the limiter pass NaN through: never publish one.
        if !u.iter().all(|v| v.is_finite()) || !x.iter().all(|v| v.is_finite()) {
            self.latch(TripReason::NonFiniteCommand);
            return self.safe_command(s, stamp_mono_ns);
        }
        if phase == Phase::Run
            && let Some(limit) = self.faults.following_error
            && let Some(i) = (0..NX).find(|&i| (x[i] - x_ref[i]).abs() > limit[i])
        {
            self.latch(TripReason::FollowingError { state: i });
            return self.safe_command(s, stamp_mono_ns);
        }
        if saturated {
            flags |= command_flags::SATURATED;
            self.stats.saturated_ticks += 1;
        }
        let error = x - x_ref;

        match phase {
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
                if phase == Phase::Armed {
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

        let mut inputs = [0.0; MAX_INPUTS];
        inputs[..NU].copy_from_slice(u.as_slice());
        if self.reset_pending && phase != Phase::Disarmed {
            flags |= command_flags::RESET;
            self.reset_pending = false;
        }
        let cmd = self.make_command(s.seq, k, stamp_mono_ns, inputs, flags);
        if flags & command_flags::RESET != 0 {
            self.reset_seq = Some((cmd.seq, cmd.stamp_mono_ns));
        }
        self.ring[(cmd.seq % LATENCY_RING as u64) as usize] =
            (cmd.seq, s.stamp_mono_ns, stamp_mono_ns);

        {
            let mut xr = [0.0; MAX_STATES];
            let mut xs = [0.0; MAX_STATES];
            xr[..NX].copy_from_slice(x_ref.as_slice());
            xs[..NX].copy_from_slice(x.as_slice());
            self.record.row = TraceRow {
                phase,
                k,
                period_ns: cmd.period_ns,
                table_id: cmd.table_id,
                plant_time_ns: s.plant_time_ns,
                sample_seq: s.seq,
                x: xs,
                x_ref: xr,
                u: inputs,
                cmd_flags: flags,
                true_x: (s.flags & sample_flags::TRUE_STATE_VALID != 0).then_some(s.true_state),
                contact_force_n: (s.flags & sample_flags::CONTACT_FORCE_VALID != 0)
                    .then_some(s.contact_force_n),
            };
        }
        cmd
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schedule::ScheduleEntry;
    use msgs::MAX_OUTPUTS;
    use nalgebra::{Matrix2x4, Vector2, Vector4};

    pub(crate) fn sample(seq: u64, x: [f64; 4]) -> PlantSample {
        let mut outputs = [0.0; MAX_OUTPUTS];
        outputs[..4].copy_from_slice(&x);
        PlantSample {
            seq,
            plant_time_ns: seq * 10_000_000,
            stamp_mono_ns: 1_000 + seq * 10_000_000,
            last_cmd_seq: seq.saturating_sub(1),
            last_cmd_applied_mono_ns: 1_000 + seq * 10_000_000 + 300_000,
            outputs,
            n_outputs: 4,
            n_states: 4,
            n_inputs: 2,
            flags: if seq > 0 {
                sample_flags::COMMAND_APPLIED
            } else {
                0
            },
            ..Default::default()
        }
    }

    fn ticker(approach: Option<ApproachTicks>, k_final: u64) -> Ticker<4, 2> {
        let e = ScheduleEntry {
            gain: Matrix2x4::new(10.0, 0.0, 1.0, 0.0, 0.0, 10.0, 0.0, 1.0),
            u_ff: Vector2::zeros(),
            x_ref: Vector4::new(1.0, 0.0, 0.0, 0.0),
        };
        let s = Schedule::new(10_000_000, vec![e], Vector2::zeros()).unwrap();
        Ticker::new(s, Vector2::new(25.0, 9.0), approach, k_final)
    }

    #[test]
    fn runs_k_final_plus_one_ticks_and_tracks_the_error() {
        let mut t = ticker(None, 3);
        for seq in 0..4 {
            assert_eq!(t.phase(), Phase::Run);
            let c = t.tick(&sample(seq, [0.5, 0.0, 0.0, 0.0]), 0);
            assert_eq!(c.k, seq);
            assert_eq!(c.inputs[0], 5.0);
        }
        assert_eq!(t.phase(), Phase::Done);
        assert_eq!(t.stats.run_ticks, 4);
        assert_eq!(t.final_error[0], -0.5);
        assert_eq!(t.max_error[0], 0.5);
        assert_eq!(t.last_record().row.k, 3);
        assert_eq!(t.last_record().row.x[0], 0.5);
    }

    #[test]
    fn approach_waits_for_settled_ticks_then_runs() {
        let a = ApproachTicks {
            tolerance: 0.01,
            settle_ticks: 2,
            timeout_ticks: 100,
        };
        let mut t = ticker(Some(a), 1);
        let c = t.tick(&sample(0, [0.0, 0.0, 0.0, 0.0]), 0);
        assert_ne!(c.flags & command_flags::APPROACH, 0);
        t.tick(&sample(1, [1.0, 0.0, 0.0, 0.0]), 0);
        assert_eq!(t.phase(), Phase::Approach);
        t.tick(&sample(2, [1.0, 0.0, 0.0, 0.0]), 0);
        assert_eq!(t.phase(), Phase::Run);
        assert_eq!(t.stats.approach_ticks, 3);
    }

    #[test]
    fn approach_times_out() {
        let a = ApproachTicks {
            tolerance: 0.01,
            settle_ticks: 2,
            timeout_ticks: 3,
        };
        let mut t = ticker(Some(a), 1);
        for seq in 0..3 {
            t.tick(&sample(seq, [0.0, 0.0, 0.0, 0.0]), 0);
        }
        assert_eq!(t.phase(), Phase::ApproachTimedOut);
        assert!(t.is_finished());
    }

    #[test]
    fn counts_stale_samples_and_measures_latency() {
        let mut t = ticker(None, 10);
        t.tick(&sample(0, [1.0, 0.0, 0.0, 0.0]), 0);
        t.tick(&sample(0, [1.0, 0.0, 0.0, 0.0]), 0);
        assert_eq!(t.stats.stale_ticks, 1);
        // Sample 2 reports command 1 applied; command 1 answered sample 0 (stamp 1000).
        let s = sample(2, [1.0, 0.0, 0.0, 0.0]);
        t.tick(&s, 0);
        let expected = s.last_cmd_applied_mono_ns - 1_000;
        assert_eq!(t.last_record().round_trip_ns, Some(expected));
        // The same command reported again is not measured twice.
        t.tick(&sample(2, [1.0, 0.0, 0.0, 0.0]), 0);
        assert_eq!(t.last_record().round_trip_ns, None);
    }

    #[test]
    fn skipping_moves_the_schedule_index() {
        let mut t = ticker(None, 10);
        t.tick(&sample(0, [1.0, 0.0, 0.0, 0.0]), 0);
        t.skip(3);
        let c = t.tick(&sample(1, [1.0, 0.0, 0.0, 0.0]), 0);
        assert_eq!(c.k, 4);
        assert_eq!(t.stats.skipped_ticks, 3);
    }

    fn assert_safe(c: &ActuatorCommand) {
        assert!(c.inputs.iter().all(|v| v.is_finite()), "{c:?}");
        assert_eq!(c.inputs[..2], [0.0, 0.0]);
        assert_ne!(c.flags & command_flags::TRIP, 0);
    }

    #[test]
    fn a_nan_in_a_sample_trips_in_the_same_tick_and_nothing_non_finite_is_published() {
        let mut t = ticker(None, 10);
        t.tick(&sample(0, [0.9, 0.0, 0.0, 0.0]), 0);
        let mut s = sample(1, [0.9, 0.0, 0.0, 0.0]);
        s.outputs[2] = f64::NAN;
        let c = t.tick(&s, 0);
        assert_safe(&c);
        assert_eq!(t.trip(), Some(TripReason::NonFiniteSample));
        assert_eq!(t.state(), DaemonState::Tripped);
        // Latched: good samples do not clear it; arm does.
        let c = t.tick(&sample(2, [0.9, 0.0, 0.0, 0.0]), 0);
        assert_safe(&c);
        assert_eq!(t.request(StateRequest::Start), Err(Refusal::Tripped));
        assert_eq!(t.request(StateRequest::Arm), Ok(DaemonState::Armed));
        let c = t.tick(&sample(3, [1.0, 0.0, 0.0, 0.0]), 0);
        assert_eq!(c.flags & command_flags::TRIP, 0);
        assert_ne!(
            c.flags & command_flags::RESET,
            0,
            "the first command after arm resets the plant"
        );
        assert_eq!(t.stats.trips, 1);
    }

    #[test]
    fn arm_waits_for_the_configured_valid_samples() {
        let mut t = ticker(None, 10)
            .with_faults(FaultLimits {
                arm_after_samples: 3,
                ..FaultLimits::defaults(10_000_000)
            })
            .start_disarmed();
        assert_eq!(
            t.request(StateRequest::Arm),
            Err(Refusal::NoValidSamples),
            "no sample yet"
        );
        t.tick(&sample(0, [0.9, 0.0, 0.0, 0.0]), 0);
        t.tick(&sample(1, [0.9, 0.0, 0.0, 0.0]), 0);
        assert_eq!(t.request(StateRequest::Arm), Err(Refusal::NoValidSamples));
        // A stale tick (the same sample again) starts the count anew.
        t.tick(&sample(1, [0.9, 0.0, 0.0, 0.0]), 0);
        t.tick(&sample(2, [0.9, 0.0, 0.0, 0.0]), 0);
        t.tick(&sample(3, [0.9, 0.0, 0.0, 0.0]), 0);
        assert_eq!(t.request(StateRequest::Arm), Err(Refusal::NoValidSamples));
        t.tick(&sample(4, [0.9, 0.0, 0.0, 0.0]), 0);
        assert_eq!(t.request(StateRequest::Arm), Ok(DaemonState::Armed));
    }

    #[test]
    fn a_plant_stop_after_the_reset_trips_but_the_stop_it_clears_does_not() {
        let mut t = ticker(None, 10);
        // Samples stamped 1 ms before their tick; `applied` is when the plant applied the
        // command `last_cmd` (ms).
        let ms = 1_000_000u64;
        let stopped = |seq: u64, last_cmd: u64, applied: u64| {
            let mut s = sample(seq, [0.9, 0.0, 0.0, 0.0]);
            s.flags |= sample_flags::TRIPPED | sample_flags::COMMAND_APPLIED;
            s.stamp_mono_ns = (100 + seq) * ms - ms;
            s.last_cmd_seq = last_cmd;
            s.last_cmd_applied_mono_ns = applied * ms;
            s
        };
        let at = |seq: u64| (100 + seq) * ms;
        // The plant is still tripped from before, by a previous controller whose last applied
        // command had a larger sequence number: the first command carries RESET.
        let c0 = t.tick(&stopped(0, 5000, 50), at(0));
        assert_ne!(c0.flags & command_flags::RESET, 0);
        assert_eq!(t.trip(), None, "a previous controller's stop");
        // Samples that have not applied the RESET command yet still say TRIPPED: no trip.
        let c1 = t.tick(&stopped(1, 5000, 50), at(1));
        assert_eq!(t.trip(), None, "a stop from before the reset");
        assert_eq!(c1.flags & command_flags::RESET, 0);
        // Cleared, running; then the plant stops on its own after it applied c1.
        let mut ok = sample(2, [0.9, 0.0, 0.0, 0.0]);
        ok.stamp_mono_ns = at(2) - ms;
        ok.flags |= sample_flags::COMMAND_APPLIED;
        ok.last_cmd_seq = c1.seq;
        ok.last_cmd_applied_mono_ns = at(1) + 1;
        t.tick(&ok, at(2));
        assert_eq!(t.trip(), None);
        let c = t.tick(&stopped(3, c1.seq, 101), at(3));
        assert_safe(&c);
        assert_eq!(t.trip(), Some(TripReason::PlantStopped));
        // Arm sends a new RESET; the plant's old stop does not trip again until it applied it.
        assert_eq!(t.request(StateRequest::Arm), Ok(DaemonState::Armed));
        let c = t.tick(&stopped(4, c1.seq, 101), at(4));
        assert_ne!(c.flags & command_flags::RESET, 0);
        assert_eq!(t.trip(), None);
        let mut stopping = stopped(5, c.seq, 105);
        stopping.flags = (stopping.flags & !sample_flags::TRIPPED) | sample_flags::STOPPING;
        t.tick(&stopping, at(5));
        assert_eq!(
            t.trip(),
            Some(TripReason::PlantStopped),
            "STOPPING counts too"
        );
    }

    #[test]
    fn a_nan_gain_trips_and_the_limiter_never_passes_nan() {
        // The limiter alone passes NaN through (its comparisons are false for NaN).
        let e = ScheduleEntry {
            gain: Matrix2x4::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0),
            u_ff: Vector2::zeros(),
            x_ref: Vector4::zeros(),
        };
        let (u, _) = control_law(
            &e,
            &e.u_ff,
            &Vector4::new(0.1, 0.0, 0.0, 0.0),
            &Vector2::new(1.0, 1.0),
        );
        assert!(u[0].is_nan(), "the law's clamp is not where NaN is caught");
        // In a schedule (bypassing the table's validation): the tick trips instead.
        let mut t = ticker(None, 10);
        t.schedules[0].entries_mut()[0].gain[(0, 0)] = f64::NAN;
        let c = t.tick(&sample(0, [0.5, 0.0, 0.0, 0.0]), 0);
        assert_safe(&c);
        assert_eq!(t.trip(), Some(TripReason::NonFiniteCommand));
        let mut t = ticker(None, 10);
        t.schedules[0].entries_mut()[0].u_ff[1] = f64::INFINITY;
        assert_safe(&t.tick(&sample(0, [0.5, 0.0, 0.0, 0.0]), 0));
    }

    #[test]
    fn stale_samples_trip_after_the_configured_ticks() {
        let mut t = ticker(None, 100);
        let s = sample(0, [1.0, 0.0, 0.0, 0.0]);
        t.tick(&s, 0);
        // The same sample again: stale 1 and 2 are tolerated, the third trips.
        assert_eq!(t.tick(&s, 0).flags & command_flags::TRIP, 0);
        assert_eq!(t.tick(&s, 0).flags & command_flags::TRIP, 0);
        assert_safe(&t.tick(&s, 0));
        assert_eq!(t.trip(), Some(TripReason::StaleSamples));
        // Too old counts as stale too (a hung plant keeps its last sample).
        let mut t = ticker(None, 100).with_faults(FaultLimits {
            stale_ticks: 2,
            ..FaultLimits::defaults(10_000_000)
        });
        let mut s = sample(0, [1.0, 0.0, 0.0, 0.0]);
        s.stamp_mono_ns = 1_000_000_000;
        t.tick(&s, 1_000_100_000);
        s.seq = 1;
        t.tick(&s, 1_040_000_000);
        assert_eq!(t.stats.old_samples, 1);
        s.seq = 2;
        let c = t.tick(&s, 1_080_000_000);
        assert_safe(&c);
        // A stamp after the tick is counted and not fresh.
        let mut t = ticker(None, 100);
        let mut s = sample(0, [1.0, 0.0, 0.0, 0.0]);
        s.stamp_mono_ns = 2_000;
        t.tick(&s, 1_000);
        assert_eq!(t.stats.future_samples, 1);
    }

    #[test]
    fn duplicates_gaps_and_a_restarted_plant_are_told_apart() {
        let mut t = ticker(None, 10);
        t.observe(&sample(5, [0.0; 4]));
        t.observe(&sample(5, [0.0; 4]));
        t.observe(&sample(9, [0.0; 4]));
        let mut restarted = sample(0, [0.0; 4]);
        restarted.stamp_mono_ns = u64::MAX / 2;
        t.observe(&restarted);
        assert_eq!(
            (
                t.stats.duplicate_samples,
                t.stats.gap_samples,
                t.stats.plant_restarts
            ),
            (1, 3, 1)
        );
    }

    #[test]
    fn a_following_error_beyond_its_limit_trips() {
        let mut t = ticker(None, 10).with_faults(FaultLimits {
            following_error: Some(Vector4::new(0.2, 1.0, 1.0, 1.0)),
            ..FaultLimits::defaults(10_000_000)
        });
        assert_eq!(
            t.tick(&sample(0, [0.9, 0.0, 0.0, 0.0]), 0).flags & command_flags::TRIP,
            0
        );
        assert_safe(&t.tick(&sample(1, [0.7, 0.0, 0.0, 0.0]), 0));
        assert_eq!(t.trip(), Some(TripReason::FollowingError { state: 0 }));
    }

    #[test]
    fn sizes_are_checked() {
        let mut s = sample(0, [0.0; 4]);
        assert!(check_sizes::<4, 2>(&s, Some(4)).is_ok());
        s.n_outputs = 2;
        assert_eq!(
            check_sizes::<4, 2>(&s, Some(4)),
            Err(SizeError::Outputs { got: 2, need: 4 })
        );
    }
}
