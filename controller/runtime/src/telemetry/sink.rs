//! Where the collector hands each record besides the histograms and the trace: a
//! [`RecordSink`] the daemon provides (the live Foxglove server and `trace.mcap` are the
//! controller crate's, whose crates pull in tokio), and the run's events the collector reads
//! off the record stream ([`EventDetector`]: phase changes such as arm and start, period swaps,
//! trips, plant restarts).
//!
//! The sink runs on the collector thread, never on the loop's: what it does (formatting,
//! writing a file, a channel send) cannot delay a tick. It sees every record the collector takes,
//! in tick order, whether its row was recorded or not, and every event before the record that
//! caused it.

use crate::types::{DaemonState, Phase, TickRecord, TripReason};
use std::sync::{Arc, Mutex};

/// A consumer of the collector's records and the run's events (module text).
pub trait RecordSink: Send + std::fmt::Debug {
    /// One record, in tick order; `recorded`: its row is in the trace (recording on, and the
    /// row kept: not beyond an in-memory trace's capacity, not after a write error).
    fn record(&mut self, r: &TickRecord, recorded: bool);
    /// An event the record stream shows (given before the record it came with).
    fn event(&mut self, e: &RunEvent);
    /// The run is over (the collector's last record is in): flush, close, and say what was
    /// done.
    fn finish(&mut self) -> SinkReport;
}

/// What a sink did, for the run's summary.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SinkReport {
    /// Messages written or sent.
    pub messages: u64,
    /// The first error, if any (the sink went on, or stopped, as it says).
    pub error: Option<String>,
}

/// The slot a sink is handed to the collector through: filled by the daemon before the loop
/// starts, taken once by the collector at its start (so the loop's settings can stay borrowed).
pub type SinkSlot = Arc<Mutex<Option<Box<dyn RecordSink>>>>;

/// A slot holding `sink`.
pub fn sink_slot(sink: Box<dyn RecordSink>) -> SinkSlot {
    Arc::new(Mutex::new(Some(sink)))
}

/// What happened at a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EventKind {
    /// The phase changed (arm, at start, start, hold, done, disarm, a trip, a timed-out
    /// approach).
    Phase { from: Phase, to: Phase },
    /// The schedule changed between two ticks: a period swap (its period and table id).
    Swap {
        from_period_ns: u64,
        to_period_ns: u64,
        to_table_id: u64,
    },
    /// The loop latched a trip.
    Trip(TripReason),
    /// The plant's sample sequence began again (a restarted plant).
    PlantRestart { restarts: u64 },
}

/// An event and the tick it came with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunEvent {
    pub kind: EventKind,
    /// The tick's monotone index, its `k` and plant time.
    pub tick: u64,
    pub k: u64,
    pub plant_time_ns: u64,
}

impl EventKind {
    /// The event's name: `arm` (an approach begins), `at_start`, `start`, `hold`, `done`,
    /// `disarm`, `approach_timed_out`, `tripped`, `swap`, `trip`, `plant_restart`.
    pub fn name(&self) -> &'static str {
        match self {
            EventKind::Phase { from, to } => match (from, to) {
                // `arm` from any phase begins an approach.
                (_, Phase::Approach) => "arm",
                (_, Phase::Armed) => "at_start",
                (_, Phase::Run) => "start",
                (_, Phase::Hold) => "hold",
                (_, Phase::Done) => "done",
                (_, Phase::Disarmed) => "disarm",
                (_, Phase::ApproachTimedOut) => "approach_timed_out",
                (_, Phase::Tripped) => "tripped",
            },
            EventKind::Swap { .. } => "swap",
            EventKind::Trip(_) => "trip",
            EventKind::PlantRestart { .. } => "plant_restart",
        }
    }

    /// Whether a person should look (a trip, a timed-out approach, a restarted plant).
    pub fn is_warning(&self) -> bool {
        matches!(
            self,
            EventKind::Trip(_)
                | EventKind::PlantRestart { .. }
                | EventKind::Phase {
                    to: Phase::Tripped | Phase::ApproachTimedOut,
                    ..
                }
        )
    }

    /// A sentence for a log line or a person.
    pub fn describe(&self) -> String {
        let phase = |p: &Phase| crate::trace::phase_name(*p);
        let state = |p: &Phase| DaemonState::name(p.state());
        match self {
            EventKind::Phase { from, to } => format!(
                "phase {} -> {} (daemon {})",
                phase(from),
                phase(to),
                state(to)
            ),
            EventKind::Swap {
                from_period_ns,
                to_period_ns,
                to_table_id,
            } => format!(
                "period swap {} ms -> {} ms (table {to_table_id:016x})",
                *from_period_ns as f64 * 1e-6,
                *to_period_ns as f64 * 1e-6
            ),
            EventKind::Trip(reason) => format!("tripped: {}", reason.describe()),
            EventKind::PlantRestart { restarts } => {
                format!("the plant restarted (its sample sequence began again; {restarts} so far)")
            }
        }
    }
}

/// The events of a record stream, read record by record (module text).
#[derive(Debug, Clone, Default)]
pub struct EventDetector {
    last: Option<Last>,
}

#[derive(Debug, Clone, Copy)]
struct Last {
    phase: Phase,
    period_ns: u64,
    table_id: u64,
    trip_code: u64,
    restarts: u64,
}

impl EventDetector {
    /// The events `r` shows against the record before it, in the order swap, restart, trip,
    /// phase (at most one of each). The first record shows only a trip latched at the first
    /// tick: the rest is where the run starts.
    pub fn next(&mut self, r: &TickRecord) -> impl Iterator<Item = RunEvent> + use<> {
        let now = Last {
            phase: r.row.phase,
            period_ns: r.row.period_ns,
            table_id: r.row.table_id,
            trip_code: r.trip_code,
            restarts: r.plant_restarts,
        };
        let at = |kind| RunEvent {
            kind,
            tick: r.row.tick,
            k: r.row.k,
            plant_time_ns: r.row.plant_time_ns,
        };
        let mut out = [None; 4];
        if self.last.is_none()
            && now.trip_code != 0
            && let Some(reason) = TripReason::from_code(now.trip_code)
        {
            out[2] = Some(at(EventKind::Trip(reason)));
        }
        if let Some(last) = self.last {
            if last.table_id != 0
                && now.table_id != 0
                && (last.table_id != now.table_id || last.period_ns != now.period_ns)
            {
                out[0] = Some(at(EventKind::Swap {
                    from_period_ns: last.period_ns,
                    to_period_ns: now.period_ns,
                    to_table_id: now.table_id,
                }));
            }
            if now.restarts > last.restarts {
                out[1] = Some(at(EventKind::PlantRestart {
                    restarts: now.restarts,
                }));
            }
            // A new latch: another reason, or the same one entering the tripped phase again
            // (`disarm` keeps the last reason).
            let latched = now.trip_code != last.trip_code
                || (now.phase == Phase::Tripped && last.phase != Phase::Tripped);
            if now.trip_code != 0
                && latched
                && let Some(reason) = TripReason::from_code(now.trip_code)
            {
                out[2] = Some(at(EventKind::Trip(reason)));
            }
            if now.phase != last.phase {
                out[3] = Some(at(EventKind::Phase {
                    from: last.phase,
                    to: now.phase,
                }));
            }
        }
        self.last = Some(now);
        out.into_iter().flatten()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(tick: u64, phase: Phase, period_ns: u64, table_id: u64, trip: u64) -> TickRecord {
        let mut r = TickRecord::EMPTY;
        r.row.tick = tick;
        r.row.phase = phase;
        r.row.period_ns = period_ns;
        r.row.table_id = table_id;
        r.trip_code = trip;
        r
    }

    #[test]
    fn a_run_reads_as_its_events() {
        let mut d = EventDetector::default();
        let stream = [
            rec(0, Phase::Disarmed, 100, 1, 0),
            rec(1, Phase::Disarmed, 100, 1, 0),
            rec(2, Phase::Approach, 100, 1, 0),
            rec(3, Phase::Armed, 100, 1, 0),
            rec(4, Phase::Run, 100, 1, 0),
            rec(5, Phase::Run, 60, 2, 0),
            rec(6, Phase::Run, 60, 2, 0),
            rec(7, Phase::Tripped, 60, 2, TripReason::StaleSamples.code()),
            rec(8, Phase::Tripped, 60, 2, TripReason::StaleSamples.code()),
        ];
        let events: Vec<(u64, &str)> = stream
            .iter()
            .flat_map(|r| d.next(r).collect::<Vec<_>>())
            .map(|e| (e.tick, e.kind.name()))
            .collect();
        assert_eq!(
            events,
            [
                (2, "arm"),
                (3, "at_start"),
                (4, "start"),
                (5, "swap"),
                (7, "trip"),
                (7, "tripped")
            ]
        );
        let mut d = EventDetector::default();
        let _ = d.next(&rec(0, Phase::Run, 100, 1, 0)).count();
        let mut r = rec(1, Phase::Run, 100, 1, 0);
        r.plant_restarts = 1;
        let e: Vec<_> = d.next(&r).collect();
        assert_eq!(e.len(), 1);
        assert!(e[0].kind.is_warning());
        assert!(e[0].kind.describe().contains("1 so far"));
        // A trip latched at the first tick is an event; a re-latch of the same reason after a
        // disarm (the code stays) is one too.
        let mut d = EventDetector::default();
        let stale = TripReason::StaleSamples.code();
        let first: Vec<_> = d.next(&rec(0, Phase::Tripped, 100, 1, stale)).collect();
        assert_eq!(first.len(), 1);
        assert_eq!(first[0].kind.name(), "trip");
        let _ = d.next(&rec(1, Phase::Disarmed, 100, 1, stale)).count();
        let again: Vec<&str> = d
            .next(&rec(2, Phase::Tripped, 100, 1, stale))
            .map(|e| e.kind.name())
            .collect();
        assert_eq!(again, ["trip", "tripped"]);
    }

    #[test]
    fn a_swap_says_both_periods() {
        let k = EventKind::Swap {
            from_period_ns: 100_000_000,
            to_period_ns: 60_000_000,
            to_table_id: 0xab,
        };
        assert_eq!(
            k.describe(),
            "period swap 100 ms -> 60 ms (table 00000000000000ab)"
        );
        assert!(!k.is_warning());
    }
}
