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
