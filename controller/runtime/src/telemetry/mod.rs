//! What the loop reports, and how it leaves the loop.
//!
//! The tick never records a histogram, formats, writes or locks: each tick's
//! [`TickRecord`](crate::types::TickRecord) (the trace row and the tick's latencies) goes into a
//! wait-free single-producer single-consumer ring ([`rtrb`]: a fixed array made before the first
//! tick; a push is a few atomic operations), and a non-real-time collector thread
//! ([`spawn_collector`]) drains it into the HDR histograms and the trace. The loop also stores a
//! few counters into [`Live`] atomics (relaxed stores, no syscall) that a supervisor can read
//! while the loop runs.
//!
//! The collector streams the trace rows to disk while the run goes on (`trace.csv` and
//! `trace.bin` through buffered writers, [`crate::trace::TraceWriter`]) when it is given a
//! [`TraceOut`](crate::trace::TraceOut); otherwise it keeps them in memory up to a capacity.
//! Either way it keeps the run's [`TraceStats`] (RMS error, input peaks, saturation time,
//! contact force) over every record, so the summary does not need the rows.
//!
//! A full ring is never silent: in real time the record is dropped and counted
//! ([`Telemetry::records_lost`]); in lock-step, where there is no deadline, the loop waits for
//! the collector ([`FullPolicy::Wait`]) so a lock-step trace is always complete.
//!
//! - `live`: the [`Live`] counters and their [`LiveSnapshot`];
//! - `ring`: the ring, the loop's [`RecordProducer`] and the [`Collector`] thread;
//! - `collected`: what the collector assembles, [`Telemetry`] and [`TraceStats`], and
//!   `histograms.json` ([`HistogramsFile`]);
//! - `sink`: the daemon's [`RecordSink`] the collector hands every record to (the live view,
//!   `trace.mcap`), and the run's events it reads off the records ([`EventDetector`]).

mod collected;
mod live;
mod ring;
pub mod sink;

pub use collected::{
    FIGURES, HISTOGRAMS_SCHEMA, HistogramsFile, StatsSnapshot, Telemetry, TraceStats, new_histogram,
};
pub use live::{Live, LiveSnapshot, SNAPSHOT_INTERVAL};
pub use ring::{
    Collector, FullPolicy, RING_CAPACITY, RecordProducer, spawn_collector, spawn_collector_with,
    spawn_streaming_collector, spawn_streaming_collector_with, spawn_streaming_collector_with_sink,
};
pub use sink::{EventDetector, EventKind, RecordSink, RunEvent, SinkReport, SinkSlot, sink_slot};

#[cfg(test)]
mod tests;
