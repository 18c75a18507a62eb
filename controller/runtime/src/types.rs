//! The values several runtime modules share, at the bottom of the runtime (it uses no other
//! module of the crate): where a run is ([`Phase`], [`DaemonState`]), the requests the tick
//! takes and why it refuses them ([`StateRequest`], [`Refusal`]), why it trips
//! ([`TripReason`]), and what one tick leaves behind ([`TraceRow`], [`TickRecord`]) for the
//! telemetry ring, the collector's figures and the trace files.

use msgs::{MAX_INPUTS, MAX_STATES};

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

impl StateRequest {
    /// The request's name on the control plane (`arm`, `disarm`, `start`, `hold`).
    pub fn name(self) -> &'static str {
        match self {
            StateRequest::Arm => "arm",
            StateRequest::Disarm => "disarm",
            StateRequest::Start => "start",
            StateRequest::Hold => "hold",
        }
    }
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
    /// Real time: the tick's sampling instant (its deadline), CLOCK_MONOTONIC ns (0 where the
    /// drive has no deadlines: lock-step).
    pub tick_mono_ns: u64,
    /// Real time: `stamp_mono_ns` of the sample the tick used (with an on-grid plant the
    /// sampling instant, equal to `tick_mono_ns` for a fresh sample); 0 in lock-step (its
    /// stamps are wall-clock instants: a lock-step trace stays the same to the bit).
    pub sample_stamp_mono_ns: u64,
    /// The tick's index since the loop's first tick, 0, 1, 2, ...: monotone across phases,
    /// period swaps and restarts of `k` (a deadline skipped in real time is not a tick). Set by
    /// the loop driver; 0 in a trace written before it existed (`trace.bin` version 2).
    pub tick: u64,
}

/// One tick, as the non-real-time side sees it. Every latency is in ns; `None` where the drive
/// does not measure it (no deadline in lock-step) or the tick could not (no applied command yet).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    pub row: TraceRow,
    /// Actual wake-up minus the deadline.
    pub wake_latency_ns: Option<u64>,
    /// |tick-to-tick interval - period|.
    pub period_error_ns: Option<u64>,
    /// The law, its bookkeeping and the publication.
    pub compute_ns: Option<u64>,
    /// Tick stamp minus the stamp of the sample the tick used.
    pub sample_age_ns: Option<u64>,
    /// Controller publish stamp to plant applied stamp, for the command this tick's sample
    /// reports applied.
    pub command_latency_ns: Option<u64>,
    /// Sample stamp to plant applied stamp of the command that answered that sample.
    pub round_trip_ns: Option<u64>,
    /// Restarted plants seen so far (the sample sequence began again).
    pub plant_restarts: u64,
    /// [`TripReason::code`] of the latched trip (0: none).
    pub trip_code: u64,
    /// Trips latched so far (a trip latched again while latched is not counted twice).
    pub trips: u64,
    /// How long the tick's command holds until the next tick, ns: the schedule's
    /// `t_(k+1) - t_k` (the period, or an unequally sampled table's interval), or a swap's
    /// shorter hold (0: not set by a driver; the period then).
    pub interval_ns: u64,
    /// The motion time of the tick's `k` on its schedule, `t_k`, ns (`k T`, or an unequally
    /// sampled table's instant).
    pub motion_time_ns: u64,
}

impl TickRecord {
    /// The record before the first tick: an empty approach row, nothing measured.
    pub const EMPTY: TickRecord = TickRecord {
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
            tick_mono_ns: 0,
            sample_stamp_mono_ns: 0,
            tick: 0,
        },
        wake_latency_ns: None,
        period_error_ns: None,
        compute_ns: None,
        sample_age_ns: None,
        command_latency_ns: None,
        round_trip_ns: None,
        plant_restarts: 0,
        trips: 0,
        trip_code: 0,
        interval_ns: 0,
        motion_time_ns: 0,
    };
}
