//! The counters the loop keeps current for a supervisor while it runs ([`Live`]: relaxed
//! atomics, no lock, no syscall on the loop's side), and the collector's latest figures it
//! shares with the control plane.

use crate::telemetry::collected::StatsSnapshot;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// Counters the loop keeps current while it runs (relaxed atomics: no lock, no syscall), and
/// what the collector shares with the control plane (the loop never touches `snapshot` nor
/// reads `recording`).
#[derive(Debug)]
pub struct Live {
    /// Keep trace rows (`record` on the control plane); the histograms take every tick.
    pub recording: std::sync::atomic::AtomicBool,
    /// The collector's latest percentiles and histograms (refreshed every
    /// [`SNAPSHOT_INTERVAL`]); a lock between two non-real-time threads.
    pub snapshot: std::sync::Mutex<Option<StatsSnapshot>>,
    /// Ticks run (approach and motion).
    pub ticks: AtomicU64,
    /// Deadlines missed (real time).
    pub missed_deadlines: AtomicU64,
    /// Records dropped because the ring was full.
    pub records_lost: AtomicU64,
    /// The schedule index of the last tick.
    pub k: AtomicU64,
    /// The last index of the schedule in force (it changes with a period swap).
    pub k_final: AtomicU64,
    /// Its motion time `t_k` on its schedule, ns.
    pub motion_time_ns: AtomicU64,
    /// Plant time of the last sample used, ns.
    pub plant_time_ns: AtomicU64,
    /// Worst wake-up latency so far, ns.
    pub wake_latency_max_ns: AtomicU64,
    /// [`crate::types::Phase::code`] of the last tick.
    pub phase: AtomicU64,
    /// Period and table id of the last tick.
    pub period_ns: AtomicU64,
    pub table_id: AtomicU64,
    /// Period swaps applied.
    pub swaps: AtomicU64,
    /// Restarted plants seen (their sample sequence began again).
    pub plant_restarts: AtomicU64,
    /// [`crate::types::TripReason::code`] of the latched trip (0: none).
    pub trip: AtomicU64,
    /// Trips latched so far.
    pub trips: AtomicU64,
}

impl Default for Live {
    fn default() -> Self {
        Self {
            recording: std::sync::atomic::AtomicBool::new(true),
            snapshot: std::sync::Mutex::new(None),
            ticks: AtomicU64::new(0),
            missed_deadlines: AtomicU64::new(0),
            records_lost: AtomicU64::new(0),
            k: AtomicU64::new(0),
            k_final: AtomicU64::new(0),
            motion_time_ns: AtomicU64::new(0),
            plant_time_ns: AtomicU64::new(0),
            wake_latency_max_ns: AtomicU64::new(0),
            phase: AtomicU64::new(0),
            period_ns: AtomicU64::new(0),
            table_id: AtomicU64::new(0),
            swaps: AtomicU64::new(0),
            plant_restarts: AtomicU64::new(0),
            trip: AtomicU64::new(0),
            trips: AtomicU64::new(0),
        }
    }
}

/// How often the collector refreshes [`Live::snapshot`].
pub const SNAPSHOT_INTERVAL: Duration = Duration::from_millis(200);

impl Live {
    pub fn snapshot(&self) -> LiveSnapshot {
        LiveSnapshot {
            ticks: self.ticks.load(Ordering::Relaxed),
            missed_deadlines: self.missed_deadlines.load(Ordering::Relaxed),
            records_lost: self.records_lost.load(Ordering::Relaxed),
            k: self.k.load(Ordering::Relaxed),
            k_final: self.k_final.load(Ordering::Relaxed),
            motion_time_ns: self.motion_time_ns.load(Ordering::Relaxed),
            plant_time_ns: self.plant_time_ns.load(Ordering::Relaxed),
            wake_latency_max_ns: self.wake_latency_max_ns.load(Ordering::Relaxed),
            phase: self.phase.load(Ordering::Relaxed),
            period_ns: self.period_ns.load(Ordering::Relaxed),
            table_id: self.table_id.load(Ordering::Relaxed),
            swaps: self.swaps.load(Ordering::Relaxed),
            plant_restarts: self.plant_restarts.load(Ordering::Relaxed),
            trip: self.trip.load(Ordering::Relaxed),
            trips: self.trips.load(Ordering::Relaxed),
        }
    }
}

/// A copy of [`Live`] at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct LiveSnapshot {
    pub ticks: u64,
    pub missed_deadlines: u64,
    pub records_lost: u64,
    pub k: u64,
    pub k_final: u64,
    pub motion_time_ns: u64,
    pub plant_time_ns: u64,
    pub wake_latency_max_ns: u64,
    pub phase: u64,
    pub period_ns: u64,
    pub table_id: u64,
    pub swaps: u64,
    pub plant_restarts: u64,
    pub trip: u64,
    pub trips: u64,
}
