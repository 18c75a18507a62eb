//! What the collector assembles from the tick records ([`Telemetry`]): the HDR histograms of
//! the latencies, the trace (kept in memory up to a capacity, or streamed to the run's trace
//! files), the run's aggregates over every record ([`TraceStats`]), and the histograms as
//! `histograms.json` ([`HistogramsFile`]).

use crate::figures::{ContactSpec, ContactTracker, LatencyUs};
use crate::telemetry::sink::{EventDetector, RecordSink, SinkReport};
use crate::trace::{TraceOut, TraceWriteError, TraceWriter};
use crate::types::{Phase, TickRecord, TraceRow};
use hdrhistogram::Histogram;
use msgs::{MAX_INPUTS, MAX_STATES, command_flags};

/// Histogram bounds: 1 ns .. 100 s, 3 significant digits.
pub fn new_histogram() -> Histogram<u64> {
    // Fixed bounds: recording never resizes (no allocation after construction).
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("constant histogram bounds are valid")
}

/// Percentiles and histograms so far, for `status` and `stats`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StatsSnapshot {
    /// Per figure (named as in [`FIGURES`]), its percentiles in µs (`null` while empty).
    pub percentiles_us: std::collections::BTreeMap<String, Option<LatencyUs>>,
    pub histograms: HistogramsFile,
    pub records: u64,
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
    /// What the sink did (with [`Self::with_sink`]; filled in when the trace is finished).
    pub sink_report: Option<SinkReport>,
    /// Where rows are streamed, and the writer once open.
    out: Option<TraceOut>,
    writer: Option<TraceWriter>,
    /// The daemon's consumer of every record and event, and the events read off the records.
    sink: Option<Box<dyn RecordSink>>,
    events: EventDetector,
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
    pub contact: ContactTracker,
    /// Ticks of the motion whose sample carried the plant's true state (simulators).
    pub true_run_ticks: u64,
    /// Per state, over those ticks: the sum of `(x_true - x_ref)^2`, the largest
    /// `|x_true - x_ref|`, and `x_true - x_ref` at the last of them: the error of the plant
    /// itself, beside the law's (an estimator's state can be right on the reference while the
    /// plant is not).
    pub true_error_sq_sum: [f64; MAX_STATES],
    pub true_error_max: [f64; MAX_STATES],
    pub true_error_final: [f64; MAX_STATES],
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
            contact: ContactTracker::default(),
            true_run_ticks: 0,
            true_error_sq_sum: [0.0; MAX_STATES],
            true_error_max: [0.0; MAX_STATES],
            true_error_final: [0.0; MAX_STATES],
        }
    }
}

impl TraceStats {
    /// Take one row in (a saturated tick counts its period: a trace read back has no
    /// intervals).
    pub fn add(&mut self, r: &TraceRow) {
        self.add_held(r, r.period_ns);
    }

    /// Take one row in whose command held `held_ns` (a saturated tick counts that).
    pub fn add_held(&mut self, r: &TraceRow, held_ns: u64) {
        if r.phase == Phase::Run {
            self.run_ticks += 1;
            for i in 0..MAX_STATES {
                let e = r.x[i] - r.x_ref[i];
                self.error_sq_sum[i] += e * e;
            }
            if let Some(true_x) = &r.true_x {
                self.true_run_ticks += 1;
                for (i, (t, x_ref)) in true_x.iter().zip(&r.x_ref).enumerate() {
                    let e = t - x_ref;
                    self.true_error_sq_sum[i] += e * e;
                    self.true_error_max[i] = self.true_error_max[i].max(e.abs());
                    self.true_error_final[i] = e;
                }
            }
        }
        if r.cmd_flags & command_flags::DISABLED == 0 {
            for (m, u) in self.input_abs_max.iter_mut().zip(&r.u) {
                *m = m.max(u.abs());
            }
        }
        if r.cmd_flags & command_flags::SATURATED != 0 {
            self.saturated_ns += held_ns;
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

    /// Per state, the RMS of `x_true - x_ref` over the motion's ticks that carried the true
    /// state; `None` without one (a hardware plant).
    pub fn true_error_rms(&self) -> Option<[f64; MAX_STATES]> {
        let n = self.true_run_ticks as f64;
        (self.true_run_ticks > 0).then(|| self.true_error_sq_sum.map(|s| (s / n).sqrt()))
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
    pub fn with_contact(mut self, spec: ContactSpec) -> Self {
        self.trace_stats.contact = ContactTracker::new(spec);
        self
    }

    /// Every record, and the events the records show, handed to `sink` too (on the collector's
    /// thread; [`crate::telemetry::sink`]).
    pub fn with_sink(mut self, sink: Option<Box<dyn RecordSink>>) -> Self {
        self.sink = sink;
        self
    }

    /// Open the trace files now (so that an error shows before the first tick).
    pub fn open_trace(&mut self) -> Result<(), TraceWriteError> {
        if let (Some(out), None) = (&self.out, &self.writer) {
            self.writer = Some(TraceWriter::create(out)?);
        }
        Ok(())
    }

    /// Flush the trace files, and finish the sink (at the end of the run).
    pub fn finish_trace(&mut self) {
        if let Some(mut sink) = self.sink.take() {
            self.sink_report = Some(sink.finish());
        }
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

    /// Keep one row (in memory, or written to the files); whether it was kept.
    fn record_row(&mut self, row: &TraceRow, trace_capacity: usize) -> bool {
        if self.out.is_none() {
            if self.rows.len() < trace_capacity {
                self.rows.push(*row);
                return true;
            }
            self.rows_beyond_capacity += 1;
            return false;
        }
        if self.trace_error.is_some() {
            self.rows_unwritten += 1;
            return false;
        }
        if let Err(e) = self.open_trace() {
            self.trace_error = Some(e.to_string());
            self.rows_unwritten += 1;
            return false;
        }
        match self.writer.as_mut().map(|w| (w.write(row), w.rows())) {
            Some((Ok(()), n)) => {
                self.rows_written = n;
                true
            }
            Some((Err(e), _)) => {
                self.trace_error = Some(e.to_string());
                self.rows_unwritten += 1;
                false
            }
            None => false,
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
            sink_report: None,
            out: None,
            writer: None,
            sink: None,
            events: EventDetector::default(),
        }
    }

    /// Percentiles and histograms so far.
    pub fn stats(&self) -> StatsSnapshot {
        StatsSnapshot {
            percentiles_us: FIGURES
                .iter()
                .map(|n| {
                    let h = self.by_name(n).and_then(LatencyUs::from_histogram);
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
        let held_ns = if r.interval_ns > 0 {
            r.interval_ns
        } else {
            r.row.period_ns
        };
        self.trace_stats.add_held(&r.row, held_ns);
        let kept = if keep_row {
            self.record_row(&r.row, trace_capacity)
        } else {
            self.rows_not_recorded += 1;
            false
        };
        if let Some(sink) = self.sink.as_mut() {
            for e in self.events.next(r) {
                sink.event(&e);
            }
            // `recorded`: the row is in the trace (not beyond its capacity, not after a write
            // error), so the sink's recording has exactly the trace's rows.
            sink.record(r, kept);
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
