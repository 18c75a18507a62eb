//! What the loop reports, and how it leaves the loop.
//!
//! The tick never records a histogram, formats, writes or locks: each tick's [`TickRecord`]
//! (the trace row and the tick's latencies) goes into a wait-free single-producer single-consumer
//! ring ([`rtrb`]: a fixed array made before the first tick; a push is a few atomic operations),
//! and a non-real-time collector thread ([`spawn_collector`]) drains it into the HDR histograms
//! and the trace. The loop also stores a few counters into [`Live`] atomics (relaxed stores, no
//! syscall) that a supervisor can read while the loop runs.
//!
//! The collector streams the trace rows to disk while the run goes on (`trace.csv` and
//! `trace.bin` through buffered writers, [`crate::trace::TraceWriter`]) when it is given a
//! [`TraceOut`]; otherwise it keeps them in memory up to a capacity. Either way it keeps the
//! run's [`TraceStats`] (RMS error, input peaks, saturation time, contact force) over every
//! record, so the summary does not need the rows.
//!
//! A full ring is never silent: in real time the record is dropped and counted
//! ([`Telemetry::records_lost`]); in lock-step, where there is no deadline, the loop waits for
//! the collector ([`FullPolicy::Wait`]) so a lock-step trace is always complete.

use crate::tick::{Phase, TraceRow, new_histogram};
use crate::trace::{TraceOut, TraceWriter};
use hdrhistogram::Histogram;
use msgs::{MAX_INPUTS, MAX_STATES, command_flags};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// Records the ring holds: about 16 s at 1 kHz, 4 MiB.
pub const RING_CAPACITY: usize = 16 * 1024;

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
    /// [`crate::tick::TripReason::code`] of the latched trip (0: none).
    pub trip_code: u64,
}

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
    /// Plant time of the last sample used, ns.
    pub plant_time_ns: AtomicU64,
    /// Worst wake-up latency so far, ns.
    pub wake_latency_max_ns: AtomicU64,
    /// [`crate::tick::Phase::code`] of the last tick.
    pub phase: AtomicU64,
    /// Period and table id of the last tick.
    pub period_ns: AtomicU64,
    pub table_id: AtomicU64,
    /// Period swaps applied.
    pub swaps: AtomicU64,
    /// Restarted plants seen (their sample sequence began again).
    pub plant_restarts: AtomicU64,
    /// [`crate::tick::TripReason::code`] of the latched trip (0: none).
    pub trip: AtomicU64,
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
            plant_time_ns: AtomicU64::new(0),
            wake_latency_max_ns: AtomicU64::new(0),
            phase: AtomicU64::new(0),
            period_ns: AtomicU64::new(0),
            table_id: AtomicU64::new(0),
            swaps: AtomicU64::new(0),
            plant_restarts: AtomicU64::new(0),
            trip: AtomicU64::new(0),
        }
    }
}

/// How often the collector refreshes [`Live::snapshot`].
pub const SNAPSHOT_INTERVAL: Duration = Duration::from_millis(200);

/// Percentiles and histograms so far, for `status` and `stats`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StatsSnapshot {
    /// Per figure (named as in [`FIGURES`]), its percentiles in µs (`null` while empty).
    pub percentiles_us: std::collections::BTreeMap<String, Option<crate::figures::LatencyUs>>,
    pub histograms: HistogramsFile,
    pub records: u64,
}

impl Live {
    pub fn snapshot(&self) -> LiveSnapshot {
        LiveSnapshot {
            ticks: self.ticks.load(Ordering::Relaxed),
            missed_deadlines: self.missed_deadlines.load(Ordering::Relaxed),
            records_lost: self.records_lost.load(Ordering::Relaxed),
            k: self.k.load(Ordering::Relaxed),
            plant_time_ns: self.plant_time_ns.load(Ordering::Relaxed),
            wake_latency_max_ns: self.wake_latency_max_ns.load(Ordering::Relaxed),
            phase: self.phase.load(Ordering::Relaxed),
            period_ns: self.period_ns.load(Ordering::Relaxed),
            table_id: self.table_id.load(Ordering::Relaxed),
            swaps: self.swaps.load(Ordering::Relaxed),
            plant_restarts: self.plant_restarts.load(Ordering::Relaxed),
            trip: self.trip.load(Ordering::Relaxed),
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
    pub plant_time_ns: u64,
    pub wake_latency_max_ns: u64,
    pub phase: u64,
    pub period_ns: u64,
    pub table_id: u64,
    pub swaps: u64,
    pub plant_restarts: u64,
    pub trip: u64,
}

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
    tx: rtrb::Producer<TickRecord>,
    policy: FullPolicy,
    live: Arc<Live>,
    lost: u64,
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

/// The histograms and the trace, as the collector assembled them.
pub struct Telemetry {
    pub wake_latency_ns: Histogram<u64>,
    pub period_error_ns: Histogram<u64>,
    pub compute_ns: Histogram<u64>,
    pub sample_age_ns: Histogram<u64>,
    pub command_latency_ns: Histogram<u64>,
    pub round_trip_ns: Histogram<u64>,
    /// The trace, up to the capacity asked for.
    pub rows: Vec<TraceRow>,
    /// Records received.
    pub records: u64,
    /// Rows received beyond the trace capacity (their latencies are in the histograms).
    pub rows_beyond_capacity: u64,
    /// Rows not kept because recording was off (`record stop`).
    pub rows_not_recorded: u64,
    /// Records the loop dropped because the ring was full (filled in at join).
    pub records_lost: u64,
    /// Aggregates over every record received (recording on or off).
    pub trace_stats: TraceStats,
    /// Rows streamed to the trace files (with a [`TraceOut`]).
    pub rows_written: u64,
    /// The first error writing the trace files, if any (the rows after it are counted in
    /// `rows_unwritten`, never silently lost).
    pub trace_error: Option<String>,
    /// Rows that were to be written but were not, after `trace_error`.
    pub rows_unwritten: u64,
    /// Where rows are streamed, and the writer once open.
    out: Option<TraceOut>,
    writer: Option<TraceWriter>,
}

/// Aggregates of the run the collector keeps over every record it receives (the summary's
/// RMS error, input peaks, saturation time and contact force), whatever is recorded. Records
/// the loop dropped (`records_lost`) are missing from them as from the histograms.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceStats {
    /// Ticks of the scheduled motion (phase `run`).
    pub run_ticks: u64,
    /// Per state, the sum over the motion's ticks of `(x - x_ref)^2`.
    pub error_sq_sum: [f64; MAX_STATES],
    /// Per input, the largest `|u|` commanded (every tick whose command is not `DISABLED`).
    pub input_abs_max: [f64; MAX_INPUTS],
    /// Sum of the periods of the ticks whose command was clamped, ns.
    pub saturated_ns: u64,
    /// Largest contact force of the samples that carry one, N.
    pub contact_force_max_n: Option<f64>,
    /// Contact force of the last sample that carried one, N.
    pub contact_force_final_n: Option<f64>,
    /// The contact figures (impact velocity, settling time), row by row.
    pub contact: crate::figures::ContactTracker,
}

impl Default for TraceStats {
    fn default() -> Self {
        Self {
            run_ticks: 0,
            error_sq_sum: [0.0; MAX_STATES],
            input_abs_max: [0.0; MAX_INPUTS],
            saturated_ns: 0,
            contact_force_max_n: None,
            contact_force_final_n: None,
            contact: crate::figures::ContactTracker::default(),
        }
    }
}

impl TraceStats {
    /// Take one row in.
    pub fn add(&mut self, r: &TraceRow) {
        if r.phase == Phase::Run {
            self.run_ticks += 1;
            for i in 0..MAX_STATES {
                let e = r.x[i] - r.x_ref[i];
                self.error_sq_sum[i] += e * e;
            }
        }
        if r.cmd_flags & command_flags::DISABLED == 0 {
            for (m, u) in self.input_abs_max.iter_mut().zip(&r.u) {
                *m = m.max(u.abs());
            }
        }
        if r.cmd_flags & command_flags::SATURATED != 0 {
            self.saturated_ns += r.period_ns;
        }
        if let Some(f) = r.contact_force_n {
            self.contact_force_max_n = Some(self.contact_force_max_n.map_or(f, |m| m.max(f)));
            self.contact_force_final_n = Some(f);
        }
        self.contact.add(r);
    }

    /// Per state, the RMS of `x - x_ref` over the motion (0 without a motion tick).
    pub fn error_rms(&self) -> [f64; MAX_STATES] {
        let n = self.run_ticks.max(1) as f64;
        self.error_sq_sum.map(|s| (s / n).sqrt())
    }
}

impl Telemetry {
    /// Rows streamed to `out` (opened at the first row recorded, or at once by
    /// [`Self::open_trace`]) instead of kept in memory.
    pub fn streaming(out: TraceOut) -> Self {
        let mut t = Self::new(0);
        t.out = Some(out);
        t
    }

    /// The contact figures of the scenario (its preload, the contacting body's states).
    pub fn with_contact(mut self, spec: crate::figures::ContactSpec) -> Self {
        self.trace_stats.contact = crate::figures::ContactTracker::new(spec);
        self
    }

    /// Open the trace files now (so that an error shows before the first tick).
    pub fn open_trace(&mut self) -> Result<(), crate::trace::TraceError> {
        if let (Some(out), None) = (&self.out, &self.writer) {
            self.writer = Some(TraceWriter::create(out)?);
        }
        Ok(())
    }

    /// Flush the trace files (at the end of the run).
    pub fn finish_trace(&mut self) {
        if let Some(w) = self.writer.take() {
            match w.finish() {
                Ok(n) => self.rows_written = n,
                Err(e) => {
                    self.trace_error.get_or_insert(e.to_string());
                }
            }
        }
    }

    /// Whether rows go to files rather than memory.
    pub fn is_streaming(&self) -> bool {
        self.out.is_some()
    }

    /// Rows in the trace: written to the files, or kept in memory.
    pub fn trace_rows(&self) -> u64 {
        if self.is_streaming() {
            self.rows_written
        } else {
            self.rows.len() as u64
        }
    }

    fn record_row(&mut self, row: &TraceRow, trace_capacity: usize) {
        if self.out.is_none() {
            if self.rows.len() < trace_capacity {
                self.rows.push(*row);
            } else {
                self.rows_beyond_capacity += 1;
            }
            return;
        }
        if self.trace_error.is_some() {
            self.rows_unwritten += 1;
            return;
        }
        if let Err(e) = self.open_trace() {
            self.trace_error = Some(e.to_string());
            self.rows_unwritten += 1;
            return;
        }
        if let Some(w) = self.writer.as_mut() {
            match w.write(row) {
                Ok(()) => self.rows_written = w.rows(),
                Err(e) => {
                    self.trace_error = Some(e.to_string());
                    self.rows_unwritten += 1;
                }
            }
        }
    }

    pub fn new(trace_capacity: usize) -> Self {
        Self {
            wake_latency_ns: new_histogram(),
            period_error_ns: new_histogram(),
            compute_ns: new_histogram(),
            sample_age_ns: new_histogram(),
            command_latency_ns: new_histogram(),
            round_trip_ns: new_histogram(),
            // Grown by the collector (not the loop) beyond this.
            rows: Vec::with_capacity(trace_capacity.min(1 << 14)),
            records: 0,
            rows_beyond_capacity: 0,
            rows_not_recorded: 0,
            records_lost: 0,
            trace_stats: TraceStats::default(),
            rows_written: 0,
            trace_error: None,
            rows_unwritten: 0,
            out: None,
            writer: None,
        }
    }

    /// Percentiles and histograms so far.
    pub fn stats(&self) -> StatsSnapshot {
        StatsSnapshot {
            percentiles_us: FIGURES
                .iter()
                .map(|n| {
                    let h = self
                        .by_name(n)
                        .and_then(crate::figures::LatencyUs::from_histogram);
                    (n.to_string(), h)
                })
                .collect(),
            histograms: self.histograms(),
            records: self.records,
        }
    }

    /// Take one record in, with its trace row.
    pub fn add(&mut self, r: &TickRecord, trace_capacity: usize) {
        self.add_with(r, trace_capacity, true);
    }

    /// Take one record in; its trace row only while `keep_row` (recording on).
    pub fn add_with(&mut self, r: &TickRecord, trace_capacity: usize, keep_row: bool) {
        let rec = |h: &mut Histogram<u64>, v: Option<u64>| {
            if let Some(v) = v {
                h.saturating_record(v.max(1));
            }
        };
        rec(&mut self.wake_latency_ns, r.wake_latency_ns);
        rec(&mut self.period_error_ns, r.period_error_ns);
        rec(&mut self.compute_ns, r.compute_ns);
        rec(&mut self.sample_age_ns, r.sample_age_ns);
        rec(&mut self.command_latency_ns, r.command_latency_ns);
        rec(&mut self.round_trip_ns, r.round_trip_ns);
        self.records += 1;
        self.trace_stats.add(&r.row);
        if keep_row {
            self.record_row(&r.row, trace_capacity);
        } else {
            self.rows_not_recorded += 1;
        }
    }
}

/// Schema of `histograms.json` in a run directory.
pub const HISTOGRAMS_SCHEMA: &str = "robotctl.histograms.v1";

/// The telemetry histograms of a run as `histograms.json`: for each figure (named as in the
/// jitter test's `report.json`), its recorded buckets `[value_ns, count]`, value ascending (the
/// value is the highest equivalent value of the HDR bucket, 3 significant digits).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistogramsFile {
    pub schema: String,
    pub figures: std::collections::BTreeMap<String, Vec<(u64, u64)>>,
}

/// The figure names, in the order the jitter test and the plots show them.
pub const FIGURES: [&str; 6] = [
    "wakeup_latency",
    "period_error",
    "compute_time",
    "sample_age",
    "command_latency",
    "round_trip",
];

impl Telemetry {
    fn by_name(&self, name: &str) -> Option<&Histogram<u64>> {
        Some(match name {
            "wakeup_latency" => &self.wake_latency_ns,
            "period_error" => &self.period_error_ns,
            "compute_time" => &self.compute_ns,
            "sample_age" => &self.sample_age_ns,
            "command_latency" => &self.command_latency_ns,
            "round_trip" => &self.round_trip_ns,
            _ => return None,
        })
    }

    /// The histograms for `histograms.json`.
    pub fn histograms(&self) -> HistogramsFile {
        let figures = FIGURES
            .iter()
            .filter_map(|name| {
                let h = self.by_name(name)?;
                let buckets = h
                    .iter_recorded()
                    .map(|v| (v.value_iterated_to(), v.count_at_value()))
                    .collect();
                Some((name.to_string(), buckets))
            })
            .collect();
        HistogramsFile {
            schema: HISTOGRAMS_SCHEMA.to_string(),
            figures,
        }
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
/// histograms and [`TraceStats`] only). The files are opened before this returns when
/// recording is on ([`Live::recording`]), else at the first row recorded after `record start`.
pub fn spawn_streaming_collector(
    out: Option<TraceOut>,
    policy: FullPolicy,
    live: Arc<Live>,
) -> std::io::Result<(RecordProducer, Collector)> {
    spawn_streaming_collector_with(out, crate::figures::ContactSpec::default(), policy, live)
}

/// [`spawn_streaming_collector`] with the scenario's contact figures.
pub fn spawn_streaming_collector_with(
    out: Option<TraceOut>,
    contact: crate::figures::ContactSpec,
    policy: FullPolicy,
    live: Arc<Live>,
) -> std::io::Result<(RecordProducer, Collector)> {
    let mut t = match out {
        Some(out) => Telemetry::streaming(out),
        None => Telemetry::new(0),
    }
    .with_contact(contact);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tick::Phase;
    use msgs::{MAX_INPUTS, MAX_STATES};

    fn record(k: u64) -> TickRecord {
        TickRecord {
            row: TraceRow {
                phase: Phase::Run,
                k,
                period_ns: 1_000_000,
                table_id: 7,
                plant_time_ns: k * 1_000_000,
                sample_seq: k,
                x: [0.0; MAX_STATES],
                x_ref: [0.0; MAX_STATES],
                u: [0.0; MAX_INPUTS],
                cmd_flags: 0,
                true_x: None,
                contact_force_n: None,
            },
            wake_latency_ns: Some(1000 + k),
            period_error_ns: None,
            compute_ns: Some(50),
            sample_age_ns: Some(300),
            command_latency_ns: None,
            round_trip_ns: Some(20_000),
            plant_restarts: 0,
            trip_code: 0,
        }
    }

    #[test]
    fn waiting_producer_delivers_every_record_in_order() {
        let live = Arc::new(Live::default());
        let (mut p, c) = spawn_collector(100_000, FullPolicy::Wait, live.clone()).unwrap();
        let n = 3 * RING_CAPACITY as u64;
        for k in 0..n {
            p.push(record(k));
        }
        assert_eq!(live.snapshot().ticks, n);
        let lost = p.lost();
        drop(p);
        let t = c.join(lost);
        assert_eq!(t.records, n);
        assert_eq!(t.records_lost, 0);
        assert_eq!(t.rows.len(), n as usize);
        assert!(t.rows.iter().enumerate().all(|(i, r)| r.k == i as u64));
        assert_eq!(t.wake_latency_ns.len(), n);
        assert!(t.period_error_ns.is_empty());
        assert_eq!(t.round_trip_ns.len(), n);
        assert_eq!(
            t.wake_latency_ns.max(),
            t.wake_latency_ns.highest_equivalent(999 + n)
        );
    }

    #[test]
    fn dropping_producer_counts_what_it_drops() {
        // A producer with no consumer draining: the ring fills, the rest is counted.
        let (tx, _rx) = rtrb::RingBuffer::<TickRecord>::new(4);
        let live = Arc::new(Live::default());
        let mut p = RecordProducer {
            tx,
            policy: FullPolicy::Drop,
            live: live.clone(),
            lost: 0,
        };
        for k in 0..10 {
            p.push(record(k));
        }
        assert_eq!(p.lost(), 6);
        let s = live.snapshot();
        assert_eq!((s.records_lost, s.ticks, s.k), (6, 10, 9));
        assert_eq!(s.wake_latency_max_ns, 1009);
    }

    #[test]
    fn histograms_file_keeps_every_count() {
        let mut t = Telemetry::new(0);
        for k in 0..1000 {
            t.add(&record(k), 0);
        }
        let f = t.histograms();
        assert_eq!(f.figures.len(), FIGURES.len());
        let total = |name: &str| f.figures[name].iter().map(|(_, n)| n).sum::<u64>();
        assert_eq!(total("wakeup_latency"), 1000);
        assert_eq!(total("period_error"), 0);
        let w = &f.figures["wakeup_latency"];
        assert!(w.windows(2).all(|p| p[0].0 < p[1].0));
        assert!(w.first().unwrap().0 >= 1000 && w.last().unwrap().0 >= 1999);
        let json = serde_json::to_string(&f).unwrap();
        let back: HistogramsFile = serde_json::from_str(&json).unwrap();
        assert_eq!(back, f);
    }

    #[test]
    fn trace_capacity_limits_rows_not_histograms() {
        let (mut p, c) = spawn_collector(5, FullPolicy::Wait, Arc::default()).unwrap();
        for k in 0..20 {
            p.push(record(k));
        }
        drop(p);
        let t = c.join(0);
        assert_eq!((t.rows.len(), t.rows_beyond_capacity), (5, 15));
        assert_eq!(t.compute_ns.len(), 20);
    }

    #[test]
    fn streaming_collector_writes_what_is_recorded_and_counts_the_rest() {
        let dir = std::env::temp_dir().join(format!("robotctl-stream-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = TraceOut {
            dir: dir.clone(),
            nx: 4,
            nu: 2,
        };
        let live = Arc::new(Live::default());
        let (mut p, c) =
            spawn_streaming_collector(Some(out.clone()), FullPolicy::Wait, live.clone()).unwrap();
        let mut sent = Vec::new();
        for k in 0..100 {
            let mut r = record(k);
            r.row.x[0] = 0.01 * k as f64;
            r.row.u[1] = -(k as f64);
            r.row.cmd_flags = if k % 10 == 0 {
                command_flags::SATURATED
            } else {
                0
            };
            r.row.contact_force_n = (k >= 50).then_some(100.0 - k as f64);
            p.push(r);
            sent.push(r.row);
        }
        // Let the collector take the first 100 in (its snapshot says so), then stop recording
        // for the next rows.
        let drained = || {
            live.snapshot
                .lock()
                .map(|s| s.as_ref().map_or(0, |s| s.records))
                .unwrap_or(0)
        };
        let give_up = std::time::Instant::now() + Duration::from_secs(20);
        while drained() < 100 && std::time::Instant::now() < give_up {
            std::thread::sleep(Duration::from_millis(5));
        }
        live.recording.store(false, Ordering::Relaxed);
        for k in 100..130 {
            p.push(record(k));
        }
        drop(p);
        let t = c.join(0);
        assert_eq!(t.records, 130);
        assert_eq!((t.rows_written, t.rows_not_recorded), (100, 30));
        assert!(t.rows.is_empty(), "streamed rows are not kept in memory");
        assert_eq!(t.trace_rows(), t.rows_written);
        assert!(t.trace_error.is_none());
        let back = crate::trace::read_bin(&dir.join(crate::trace::BIN_FILE)).unwrap();
        assert_eq!(back.rows.len() as u64, t.rows_written);
        assert_eq!(back.rows[..100], sent[..]);
        let csv = crate::trace::read_csv(&dir.join(crate::trace::CSV_FILE)).unwrap();
        assert_eq!(csv.rows, back.rows);
        // The aggregates take every record, recorded or not.
        let st = &t.trace_stats;
        assert_eq!(st.run_ticks, 130);
        let sq: f64 = (0..100).map(|k| (0.01 * k as f64).powi(2)).sum();
        assert!((st.error_rms()[0] - (sq / 130.0).sqrt()).abs() < 1e-15);
        assert_eq!(st.input_abs_max[1], 99.0);
        assert_eq!(st.saturated_ns, 10 * 1_000_000);
        assert_eq!(st.contact_force_max_n, Some(50.0));
        assert_eq!(st.contact_force_final_n, Some(1.0));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_trace_recorded_from_off_opens_no_file_until_recording_starts() {
        let dir = std::env::temp_dir().join(format!("robotctl-off-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let live = Arc::new(Live::default());
        live.recording.store(false, Ordering::Relaxed);
        let out = TraceOut {
            dir: dir.clone(),
            nx: 4,
            nu: 2,
        };
        let (mut p, c) = spawn_streaming_collector(Some(out), FullPolicy::Wait, live).unwrap();
        for k in 0..20 {
            p.push(record(k));
        }
        drop(p);
        let t = c.join(0);
        assert_eq!((t.rows_written, t.rows_not_recorded), (0, 20));
        assert!(!dir.join(crate::trace::CSV_FILE).exists());
        assert!(!dir.join(crate::trace::BIN_FILE).exists());
        assert_eq!(t.compute_ns.len(), 20);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
