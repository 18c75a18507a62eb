//! The ticker's set-up values: its fault limits (`[controller.faults]`), the safe action of a
//! tripped controller, and the approach in ticks.

use nalgebra::SVector;

/// What the controller commands once tripped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafeAction {
    /// Zero inputs flagged `TRIP`: the drive removes torque at once (stop category 0).
    ZeroTorque,
    /// Commands flagged `DISABLED`: the drive stands still, its brakes held.
    Disable,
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

/// Consecutive ticks without a fresh sample that trip, by default.
pub const DEFAULT_STALE_TICKS: u32 = 3;
/// A sample older than this many periods at its tick is stale, by default.
pub const DEFAULT_SAMPLE_AGE_PERIODS: u32 = 3;
/// Consecutive valid samples `arm` needs, by default (`controller.faults.arm_after_samples`).
pub const DEFAULT_ARM_AFTER_SAMPLES: u32 = 3;

impl<const NX: usize> FaultLimits<NX> {
    /// [`DEFAULT_STALE_TICKS`], samples older than [`DEFAULT_SAMPLE_AGE_PERIODS`] periods
    /// stale, no following-error limit, zero torque, and `arm` after one valid sample: a bare
    /// ticker's (a config's `arm_after_samples` defaults to [`DEFAULT_ARM_AFTER_SAMPLES`]).
    pub fn defaults(period_ns: u64) -> Self {
        Self {
            stale_ticks: DEFAULT_STALE_TICKS,
            max_sample_age_ns: period_ns.saturating_mul(u64::from(DEFAULT_SAMPLE_AGE_PERIODS)),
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
