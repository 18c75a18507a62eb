//! The records' way out of the loop: a wait-free single-producer single-consumer ring
//! ([`rtrb`], a fixed array made before the first tick), the loop's end of it
//! ([`RecordProducer`]: a push is a few atomic operations, and the [`Live`] counters), and the
//! collector thread that drains it into a [`Telemetry`] ([`spawn_collector`] and its variants).

use crate::figures::ContactSpec;
use crate::telemetry::collected::Telemetry;
use crate::telemetry::live::{Live, SNAPSHOT_INTERVAL};
use crate::telemetry::sink::RecordSink;
use crate::trace::TraceOut;
use crate::types::TickRecord;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::Duration;

/// Records the ring holds: about 16 s at 1 kHz, 4 MiB.
pub const RING_CAPACITY: usize = 16 * 1024;
/// What the producer does when the ring is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FullPolicy {
    /// Drop the record and count it (real time: the loop never waits on the collector).
    Drop,
    /// Wait for room (lock-step: no deadline, and the trace must be complete).
    Wait,
}

/// The loop's end of the ring.
pub struct RecordProducer {
    pub(super) tx: rtrb::Producer<TickRecord>,
    pub(super) policy: FullPolicy,
    pub(super) live: Arc<Live>,
    pub(super) lost: u64,
}

impl RecordProducer {
    /// Hand one record to the collector. Wait-free under [`FullPolicy::Drop`].
    pub fn push(&mut self, record: TickRecord) {
        let mut r = record;
        loop {
            match self.tx.push(r) {
                Ok(()) => break,
                Err(rtrb::PushError::Full(back)) => match self.policy {
                    FullPolicy::Drop => {
                        self.lost += 1;
                        self.live.records_lost.store(self.lost, Ordering::Relaxed);
                        break;
                    }
                    FullPolicy::Wait => {
                        r = back;
                        std::thread::yield_now();
                    }
                },
            }
        }
        self.live.ticks.fetch_add(1, Ordering::Relaxed);
        self.live.k.store(record.row.k, Ordering::Relaxed);
        self.live
            .motion_time_ns
            .store(record.motion_time_ns, Ordering::Relaxed);
        self.live
            .phase
            .store(u64::from(record.row.phase.code()), Ordering::Relaxed);
        self.live
            .period_ns
            .store(record.row.period_ns, Ordering::Relaxed);
        self.live
            .table_id
            .store(record.row.table_id, Ordering::Relaxed);
        self.live
            .plant_time_ns
            .store(record.row.plant_time_ns, Ordering::Relaxed);
        self.live
            .plant_restarts
            .store(record.plant_restarts, Ordering::Relaxed);
        self.live.trip.store(record.trip_code, Ordering::Relaxed);
        self.live.trips.store(record.trips, Ordering::Relaxed);
        if let Some(w) = record.wake_latency_ns {
            self.live
                .wake_latency_max_ns
                .fetch_max(w, Ordering::Relaxed);
        }
    }

    pub fn live(&self) -> &Live {
        &self.live
    }

    /// Records dropped so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }
}

/// The collector thread's handle: join it after the loop (dropping the producer) to get the
/// telemetry.
pub struct Collector {
    handle: JoinHandle<Telemetry>,
}

impl Collector {
    /// Wait for the collector to drain the ring (the producer must have been dropped).
    pub fn join(self, records_lost: u64) -> Telemetry {
        let mut t = self
            .handle
            .join()
            .unwrap_or_else(|_| panic!("the telemetry collector thread panicked"));
        t.records_lost = records_lost;
        t
    }
}

/// Make the ring and start the collector, rows kept in memory up to `trace_capacity`; the
/// producer goes to the loop. Call before the first tick (it allocates the ring and spawns a
/// thread).
pub fn spawn_collector(
    trace_capacity: usize,
    policy: FullPolicy,
    live: Arc<Live>,
) -> std::io::Result<(RecordProducer, Collector)> {
    spawn_collector_with(Telemetry::new(trace_capacity), trace_capacity, policy, live)
}

/// [`spawn_collector`] with the trace streamed to `out` (`None`: no trace kept at all, the
/// histograms and [`crate::telemetry::TraceStats`] only). The files are opened before this returns when
/// recording is on ([`Live::recording`]), else at the first row recorded after `record start`.
pub fn spawn_streaming_collector(
    out: Option<TraceOut>,
    policy: FullPolicy,
    live: Arc<Live>,
) -> std::io::Result<(RecordProducer, Collector)> {
    spawn_streaming_collector_with(out, ContactSpec::default(), policy, live)
}

/// [`spawn_streaming_collector`] with the scenario's contact figures.
pub fn spawn_streaming_collector_with(
    out: Option<TraceOut>,
    contact: ContactSpec,
    policy: FullPolicy,
    live: Arc<Live>,
) -> std::io::Result<(RecordProducer, Collector)> {
    spawn_streaming_collector_with_sink(out, contact, policy, live, None)
}

/// [`spawn_streaming_collector_with`], every record and event handed to `sink` too.
pub fn spawn_streaming_collector_with_sink(
    out: Option<TraceOut>,
    contact: ContactSpec,
    policy: FullPolicy,
    live: Arc<Live>,
    sink: Option<Box<dyn RecordSink>>,
) -> std::io::Result<(RecordProducer, Collector)> {
    let mut t = match out {
        Some(out) => Telemetry::streaming(out),
        None => Telemetry::new(0),
    }
    .with_contact(contact)
    .with_sink(sink);
    if live.recording.load(Ordering::Relaxed) {
        t.open_trace().map_err(std::io::Error::other)?;
    }
    spawn_collector_with(t, 0, policy, live)
}

pub fn spawn_collector_with(
    mut t: Telemetry,
    trace_capacity: usize,
    policy: FullPolicy,
    live: Arc<Live>,
) -> std::io::Result<(RecordProducer, Collector)> {
    let (tx, mut rx) = rtrb::RingBuffer::<TickRecord>::new(RING_CAPACITY);
    let shared = live.clone();
    let handle = std::thread::Builder::new()
        .name("telemetry".into())
        .spawn(move || {
            // Below both loops: made by the loop thread, it would inherit its SCHED_FIFO (a
            // failure is logged once by `lower_this_thread`; the collector runs on regardless).
            let _ = bus::rtsetup::lower_this_thread("telemetry collector");
            let mut last_snapshot = std::time::Instant::now();
            loop {
                let mut got = false;
                while let Ok(r) = rx.pop() {
                    let keep = shared.recording.load(Ordering::Relaxed);
                    t.add_with(&r, trace_capacity, keep);
                    got = true;
                }
                if last_snapshot.elapsed() >= SNAPSHOT_INTERVAL {
                    last_snapshot = std::time::Instant::now();
                    let s = t.stats();
                    if let Ok(mut slot) = shared.snapshot.lock() {
                        *slot = Some(s);
                    }
                }
                if !got {
                    if rx.is_abandoned() {
                        // The producer is gone: drain what it pushed last.
                        while let Ok(r) = rx.pop() {
                            let keep = shared.recording.load(Ordering::Relaxed);
                            t.add_with(&r, trace_capacity, keep);
                        }
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
            t.finish_trace();
            t
        })?;
    Ok((
        RecordProducer {
            tx,
            policy,
            live,
            lost: 0,
        },
        Collector { handle },
    ))
}
