//! The guard between the law and the command: the limiter's clamp passes NaN through
//! (`f64::clamp` and its comparisons are false for NaN), so a non-finite input or state never
//! reaches the plant, and during the motion a following error beyond its limit trips. A trip
//! here replaces the tick's command with the safe action.

use crate::tick::law::LawOutput;
use crate::tick::ticker::Ticker;
use crate::types::{Phase, TripReason};

impl<const NX: usize, const NU: usize> Ticker<NX, NU> {
    /// The trip the law's output calls for, if any.
    pub(super) fn guard(&self, law: &LawOutput<NX, NU>) -> Option<TripReason> {
        // `f64::clamp` and the comparisons of the limiter pass NaN through: never publish one.
        if !law.u.iter().all(|v| v.is_finite()) || !law.x.iter().all(|v| v.is_finite()) {
            return Some(TripReason::NonFiniteCommand);
        }
        if law.phase == Phase::Run
            && let Some(limit) = self.faults.following_error
            && let Some(i) = (0..NX).find(|&i| (law.x[i] - law.x_ref[i]).abs() > limit[i])
        {
            return Some(TripReason::FollowingError { state: i });
        }
        None
    }
}
