//! The run summary: printed by `launch`/`run` and written as `summary.json`.
//!
//! The JSON schema is a contract: later issues add fields, never rename or remove them.
//! `schema` names its version.

use runtime::rt::LoopReport;
use runtime::types::{Phase, TraceRow};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

pub const SCHEMA: &str = "robotctl.summary.v1";

/// How far (a fraction of the period) the measured sampling -> applied p99 may exceed the
/// design's input delay before the summary warns.
pub const INPUT_DELAY_TOLERANCE: f64 = 0.02;

/// The warning of a real-time run whose sampling -> applied p99 exceeds the design's input delay
/// `tau` by more than [`INPUT_DELAY_TOLERANCE`] of the period, if it does.
pub fn input_delay_warning(p99_us: f64, input_delay_us: f64, period_s: f64) -> Option<String> {
    let period_us = period_s * 1e6;
    (p99_us - input_delay_us > INPUT_DELAY_TOLERANCE * period_us).then(|| {
        format!(
            "sampling -> applied p99 {p99_us:.1} us exceeds the design's input delay {input_delay_us:.1} us by {:.1} % of the period ({:.1} us; tolerance {:.0} %): design for it ([design] input_delay) or shorten the loop",
            (p99_us - input_delay_us) / period_us * 100.0,
            period_us,
            INPUT_DELAY_TOLERANCE * 100.0
        )
    })
}

/// The name of the gain table's copy in a run directory.
pub const GAIN_TABLE_COPY: &str = "gain_table.rctl";

pub use runtime::figures::{
    ContactFigures, ContactGeometry, ContactSpec, ContactTracker, LatencyUs, SETTLING_BAND,
};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The schedule ran to its end.
    Completed,
    /// Stopped by SIGINT/SIGTERM or a stop request before the end.
    Interrupted,
    /// The approach did not reach the reference's initial state in time.
    ApproachTimedOut,
    /// A fault tripped the controller (see `trip_reason`).
    Tripped,
    /// The plant process `launch` started exited before the run ended (see `errors`).
    PlantExited,
}

impl Outcome {
    /// The name `summary.json` writes.
    pub fn as_str(&self) -> &'static str {
        match self {
            Outcome::Completed => "completed",
            Outcome::Interrupted => "interrupted",
            Outcome::ApproachTimedOut => "approach_timed_out",
            Outcome::Tripped => "tripped",
            Outcome::PlantExited => "plant_exited",
        }
    }
}

/// The gain table of a run, as `summary.json` names it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct GainTableRef {
    /// The table file the run loaded.
    pub source: String,
    /// Its copy in the run directory (a file name relative to it).
    pub copy: String,
    /// The header's design hash (model parameters and design config).
    pub design_hash: String,
    /// Hex blake3 of the file's bytes (of the copy as of the source at the start of the run).
    pub file_blake3: String,
    pub periods_ns: Vec<u64>,
    /// The same periods in seconds (absent from summaries written before it).
    #[serde(default)]
    pub periods_s: Vec<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    pub schema: String,
    pub instance: String,
    pub config: String,
    pub model: String,
    /// `"realtime"` or `"lockstep"`.
    pub mode: String,
    /// `"iceoryx2"` (two processes on the bus) or `"in-process"` (lock-step, no bus).
    pub transport: String,
    pub period_s: f64,
    pub outcome: Outcome,
    /// Ticks of the scheduled motion that ran.
    pub ticks: u64,
    pub approach_ticks: u64,
    /// Deadlines the real-time loop missed (its ticks skipped, never caught up).
    pub missed_deadlines: u64,
    /// Real time, an on-grid plant: ticks whose sample of their instant had not come within
    /// the sample wait (`[controller.rt] sample_wait`), and used the newest instead.
    #[serde(default)]
    pub late_samples: u64,
    /// Scheduled ticks skipped by missed deadlines (`ticks + skipped_ticks` is the schedule's
    /// length when the run completes).
    pub skipped_ticks: u64,
    /// Ticks that found no new sample.
    pub stale_ticks: u64,
    /// Ticks whose command was clamped to the bounds.
    pub saturated_ticks: u64,
    /// `x - x_ref` at the last tick, per state (SI units of the state).
    pub tracking_error_final: Vec<f64>,
    /// Per-state maximum of `|x - x_ref|` over the motion.
    pub tracking_error_max: Vec<f64>,
    /// Largest entry of `tracking_error_final` in absolute value.
    pub tracking_error_final_abs_max: f64,
    /// Largest entry of `tracking_error_max`.
    pub tracking_error_max_abs_max: f64,
    /// Per-state RMS of `x - x_ref` over the motion's ticks.
    pub tracking_error_rms: Vec<f64>,
    /// The same three of the plant's true state, `x_true - x_ref`, over the motion's ticks
    /// whose sample carried it (a simulator's); `null` where none did (a hardware plant). The
    /// tracking errors above are of the state the law used: the measured or estimated one.
    #[serde(default)]
    pub tracking_error_true_final: Option<Vec<f64>>,
    #[serde(default)]
    pub tracking_error_true_max: Option<Vec<f64>>,
    #[serde(default)]
    pub tracking_error_true_rms: Option<Vec<f64>>,
    /// Per-input maximum of `|u|` commanded (every tick whose command is not `DISABLED`), in
    /// the model's input units.
    pub input_abs_max: Vec<f64>,
    /// Time the command was clamped to its bounds, s: the holds of the saturated ticks (each
    /// tick's interval to the next: the period, an unequally sampled table's interval, or a
    /// swap's shorter hold).
    pub saturation_time_s: f64,
    /// Largest contact force of the samples that carry one, N (`null` where the plant reports
    /// none).
    pub contact_force_max_n: Option<f64>,
    /// Contact force of the last sample that carried one, N.
    pub contact_force_final_n: Option<f64>,
    /// The gain table the run used (table schedules), and its copy in the run directory.
    pub gain_table: Option<GainTableRef>,
    /// The table's feed-forward applied without its feedback (`open_loop = true`).
    pub open_loop: bool,
    /// From the moment a sample was taken to the moment the plant applied the command computed
    /// from it (both CLOCK_MONOTONIC).
    pub latency_sample_to_applied_us: Option<LatencyUs>,
    /// `latency_sample_to_applied_us` p50 over the period (at the run's end).
    #[serde(default)]
    pub latency_sample_to_applied_p50_over_period: Option<f64>,
    /// `latency_sample_to_applied_us` p99 over the period.
    #[serde(default)]
    pub latency_sample_to_applied_p99_over_period: Option<f64>,
    /// The input delay `tau` the schedule was designed for (`[design] input_delay`), us: the
    /// design's sampling -> applied, beside the measured one.
    #[serde(default)]
    pub input_delay_us: f64,
    /// What the run should look at (e.g. a measured sampling -> applied p99 beyond the
    /// design's input delay by more than [`INPUT_DELAY_TOLERANCE`] of the period).
    #[serde(default)]
    pub warnings: Vec<String>,
    /// What went wrong around the run, each a sentence: the plant exited, a file of the run
    /// directory could not be written (the summary still reaches stdout with them), the trace
    /// stopped on a write error. Empty for a run without failures.
    #[serde(default)]
    pub errors: Vec<String>,
    /// Real-time only: actual wake-up minus deadline.
    pub wake_latency_us: Option<LatencyUs>,
    /// From the controller's publication of a command to the plant applying it.
    pub command_latency_us: Option<LatencyUs>,
    /// Age of the sample a tick used (tick stamp minus the sample's stamp).
    pub sample_age_us: Option<LatencyUs>,
    /// Compute time of a tick: the law, its bookkeeping and the publication.
    pub compute_time_us: Option<LatencyUs>,
    /// Real-time only: |tick-to-tick interval - period|.
    pub period_error_us: Option<LatencyUs>,
    /// Plant time over wall time: 1 in real time, the speed-up in lock-step.
    pub real_time_factor: f64,
    /// The loop thread's real-time set-up: each step requested, applied, and why not.
    pub rt_setup: Vec<bus::rtsetup::RtItem>,
    pub plant_time_final_s: f64,
    pub wall_time_s: f64,
    /// Why the controller tripped (the last trip), if it did.
    pub trip_reason: Option<String>,
    pub trips: u64,
    /// Freshness of the samples: received twice or out of order, missing in the sequence,
    /// stamped after the tick, older than the configured age.
    pub duplicate_samples: u64,
    pub gap_samples: u64,
    pub future_samples: u64,
    pub old_samples: u64,
    /// The plant's sample sequence began again (a restarted plant joined).
    pub plant_restarts: u64,
    /// Rows in the trace (streamed to `trace.csv` and `trace.bin`).
    pub trace_rows: usize,
    /// Ticks with no row in the trace: beyond its capacity, lost in the telemetry ring, or
    /// not written after a write error (`trace_error`); not those left out while recording
    /// was off (`trace_rows_not_recorded`).
    pub trace_dropped: u64,
    /// Ticks not recorded because recording was off (`--no-record`, `record stop`).
    pub trace_rows_not_recorded: u64,
    /// The first error writing the trace, if any.
    pub trace_error: Option<String>,
    /// Tick records the loop dropped because the telemetry ring was full (their latencies are
    /// missing from the histograms too).
    pub records_lost: u64,
    /// Where the plant reports a contact force (the linear motor's barrier): the contact figures
    /// of the trace ([`ContactFigures`]); `null` otherwise.
    pub contact: Option<ContactFigures>,
    /// Where the plant published its true state between the samples (`[plant]
    /// true_state_every`): what was recorded and the deviation over t; absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inter_sample: Option<InterSample>,
    /// The run directory the summary belongs to (as given or made by the launch).
    #[serde(default)]
    pub run_dir: Option<String>,
    /// `trace.mcap` (the feed's recording, written as the run went): its messages and the
    /// first error writing it; absent where the run writes none (Monte Carlo).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mcap: Option<McapFile>,
    /// The Foxglove live view's address (`--foxglove`), `ws://HOST:PORT`; absent without one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub foxglove: Option<String>,
}

/// `trace.mcap` in the summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct McapFile {
    /// The file in the run directory.
    pub file: String,
    /// Messages written (every channel's, the events included).
    pub messages: u64,
    /// The first error writing it, if any.
    pub error: Option<String>,
}

/// The true state between the samples: `truth.csv` and what it shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InterSample {
    /// The resolution asked for (`[plant] true_state_every`), s.
    pub every_s: f64,
    /// The file in the run directory.
    pub file: String,
    /// Points written.
    pub points: u64,
    /// Batches the collector's buffer lost, and points the plant had no room for: missing
    /// from the file, never filled in.
    pub batches_lost: u64,
    pub points_dropped: u64,
    /// Against the design's continuous reference (`reference.csv`), where the design has one.
    pub deviation: Option<crate::intersample::InterSampleError>,
}

impl Summary {
    pub fn new<const NX: usize, const NU: usize>(
        report: &LoopReport<NX, NU>,
        instance: &str,
        config: &Path,
        model: &str,
        mode: &str,
    ) -> Self {
        let t = &report.ticker;
        let tm = &report.telemetry;
        let outcome = match t.phase() {
            Phase::ApproachTimedOut => Outcome::ApproachTimedOut,
            Phase::Tripped => Outcome::Tripped,
            Phase::Done => Outcome::Completed,
            _ => Outcome::Interrupted,
        };
        let abs_max = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let final_err: Vec<f64> = t.final_error.iter().copied().collect();
        let max_err: Vec<f64> = t.max_error.iter().copied().collect();
        let ts = &tm.trace_stats;
        let period_s = t.schedule().period_ns() as f64 * 1e-9;
        let input_delay_us = t.schedule().input_delay_ns() as f64 * 1e-3;
        let sample_to_applied = LatencyUs::from_histogram(&tm.round_trip_ns);
        let over_period =
            |f: fn(&LatencyUs) -> f64| sample_to_applied.as_ref().map(|l| f(l) * 1e-6 / period_s);
        let mut warnings: Vec<String> = match &sample_to_applied {
            // Lock-step applies each command at its sampling instant + tau by construction: the
            // wall-clock figures there are the exchange's, not a delay of the plant's input.
            Some(l) if mode == "realtime" => input_delay_warning(l.p99, input_delay_us, period_s)
                .into_iter()
                .collect(),
            _ => Vec::new(),
        };
        if let Some(r) = bus::rtsetup::refused(&report.rt_setup) {
            warnings.push(format!(
                "the loop ran without the real-time set-up refused to it: {r} (rt_setup; --require-rt makes this fatal)"
            ));
        }
        Self {
            schema: SCHEMA.to_string(),
            instance: instance.to_string(),
            config: config.display().to_string(),
            model: model.to_string(),
            mode: mode.to_string(),
            transport: "iceoryx2".to_string(),
            period_s,
            outcome,
            ticks: t.stats.run_ticks,
            approach_ticks: t.stats.approach_ticks,
            missed_deadlines: report.missed_deadlines,
            late_samples: report.late_samples,
            skipped_ticks: t.stats.skipped_ticks,
            stale_ticks: t.stats.stale_ticks,
            saturated_ticks: t.stats.saturated_ticks,
            tracking_error_final_abs_max: abs_max(&final_err),
            tracking_error_max_abs_max: abs_max(&max_err),
            tracking_error_final: final_err,
            tracking_error_max: max_err,
            tracking_error_rms: ts.error_rms()[..NX].to_vec(),
            tracking_error_true_final: (ts.true_run_ticks > 0)
                .then(|| ts.true_error_final[..NX].to_vec()),
            tracking_error_true_max: (ts.true_run_ticks > 0)
                .then(|| ts.true_error_max[..NX].to_vec()),
            tracking_error_true_rms: ts.true_error_rms().map(|r| r[..NX].to_vec()),
            input_abs_max: ts.input_abs_max[..NU].to_vec(),
            saturation_time_s: ts.saturated_ns as f64 * 1e-9,
            contact_force_max_n: ts.contact_force_max_n,
            contact_force_final_n: ts.contact_force_final_n,
            gain_table: None,
            open_loop: false,
            latency_sample_to_applied_p50_over_period: over_period(|l| l.p50),
            latency_sample_to_applied_p99_over_period: over_period(|l| l.p99),
            latency_sample_to_applied_us: sample_to_applied,
            input_delay_us,
            warnings,
            errors: Vec::new(),
            wake_latency_us: LatencyUs::from_histogram(&tm.wake_latency_ns),
            command_latency_us: LatencyUs::from_histogram(&tm.command_latency_ns),
            sample_age_us: LatencyUs::from_histogram(&tm.sample_age_ns),
            compute_time_us: LatencyUs::from_histogram(&tm.compute_ns),
            period_error_us: LatencyUs::from_histogram(&tm.period_error_ns),
            rt_setup: report.rt_setup.clone(),
            real_time_factor: t.stats.last_plant_time_ns as f64 * 1e-9
                / report.wall_time.as_secs_f64().max(f64::MIN_POSITIVE),
            plant_time_final_s: t.stats.last_plant_time_ns as f64 * 1e-9,
            wall_time_s: report.wall_time.as_secs_f64(),
            trip_reason: t.trip().map(|r| r.describe()),
            trips: t.stats.trips,
            duplicate_samples: t.stats.duplicate_samples,
            gap_samples: t.stats.gap_samples,
            future_samples: t.stats.future_samples,
            old_samples: t.stats.old_samples,
            plant_restarts: t.stats.plant_restarts,
            trace_rows: tm.trace_rows() as usize,
            trace_dropped: tm.rows_beyond_capacity + tm.records_lost + tm.rows_unwritten,
            trace_rows_not_recorded: tm.rows_not_recorded,
            trace_error: tm.trace_error.clone(),
            records_lost: tm.records_lost,
            contact: ts.contact.figures(),
            inter_sample: None,
            run_dir: None,
            mcap: None,
            foxglove: None,
        }
    }

    /// The human-readable form.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let lat = |l: &Option<LatencyUs>| match l {
            Some(l) => format!(
                "p50 {:.1} us, p99 {:.1} us, max {:.1} us ({} samples)",
                l.p50, l.p99, l.max, l.count
            ),
            None => "n/a".to_string(),
        };
        let _ = writeln!(
            s,
            "run {} ({} {}, period {:.1} ms): {}",
            self.instance,
            self.model,
            self.mode,
            self.period_s * 1e3,
            self.outcome.as_str()
        );
        let _ = writeln!(
            s,
            "  ticks             {} (+{} approach), missed deadlines {}, stale {}, late samples {}, saturated {}",
            self.ticks,
            self.approach_ticks,
            self.missed_deadlines,
            self.stale_ticks,
            self.late_samples,
            self.saturated_ticks
        );
        let (states, inputs) = crate::names::axis_names(
            &self.model,
            self.tracking_error_final.len(),
            self.input_abs_max.len(),
        );
        s.push_str(&self.tracking_error_table(&states));
        if let Some(b) = &self.inter_sample {
            let lost = match (b.batches_lost, b.points_dropped) {
                (0, 0) => String::new(),
                (l, d) => format!(", {l} batches lost, {d} points dropped"),
            };
            let _ = writeln!(
                s,
                "  between samples   true state every {:.1} ms, {} points in {}{lost}",
                b.every_s * 1e3,
                b.points,
                b.file
            );
            if let Some(d) = &b.deviation {
                let _ = writeln!(
                    s,
                    "                    max |x_true - x_r(t)| over t: {}",
                    per_state(&d.true_error_max, &states)
                );
                let _ = writeln!(
                    s,
                    "                    at the samples:              {}",
                    per_state(&d.true_error_max_at_samples, &states)
                );
            }
        }
        let _ = writeln!(
            s,
            "  input |u| max     {}; saturated {:.3} s",
            per_input(&self.input_abs_max, &inputs),
            self.saturation_time_s
        );
        if let (Some(m), Some(f)) = (self.contact_force_max_n, self.contact_force_final_n) {
            let _ = writeln!(s, "  contact force     max {m:.3} N, final {f:.3} N");
        }
        let _ = writeln!(
            s,
            "  trace             {} rows, {} dropped, {} not recorded, {} records lost{}",
            self.trace_rows,
            self.trace_dropped,
            self.trace_rows_not_recorded,
            self.records_lost,
            self.trace_error
                .as_ref()
                .map(|e| format!(" (write error: {e})"))
                .unwrap_or_default()
        );
        let _ = writeln!(
            s,
            "  sample->applied   {}",
            lat(&self.latency_sample_to_applied_us)
        );
        let ratio = |r: Option<f64>| r.map_or("n/a".to_string(), |r| format!("{r:.3}"));
        let _ = writeln!(
            s,
            "                    over the period: p50 {}, p99 {}; the design's input delay {:.1} us ({:.3} of the period)",
            ratio(self.latency_sample_to_applied_p50_over_period),
            ratio(self.latency_sample_to_applied_p99_over_period),
            self.input_delay_us,
            self.input_delay_us * 1e-6 / self.period_s.max(f64::MIN_POSITIVE)
        );
        let _ = writeln!(s, "  wake-up latency   {}", lat(&self.wake_latency_us));
        let _ = writeln!(s, "  period error      {}", lat(&self.period_error_us));
        let _ = writeln!(s, "  publish->applied  {}", lat(&self.command_latency_us));
        let _ = writeln!(s, "  sample age        {}", lat(&self.sample_age_us));
        let _ = writeln!(s, "  tick compute      {}", lat(&self.compute_time_us));
        if let Some(c) = &self.contact {
            let opt = |v: Option<f64>, unit: &str, scale: f64| {
                v.map_or("n/a".to_string(), |v| format!("{:.4} {unit}", v * scale))
            };
            let _ = writeln!(
                s,
                "  contact           peak {:.3} N, final {:.3} N (preload {}), impact velocity {}, settling time {} (5 %), first contact at {}",
                c.peak_force_n,
                c.final_force_n,
                opt(c.preload_n, "N", 1.0),
                opt(c.impact_velocity_mps, "mm/s", 1e3),
                opt(c.settling_time_s, "s", 1.0),
                opt(c.first_contact_s, "s", 1.0),
            );
        }
        let _ = writeln!(
            s,
            "  plant time {:.3} s, wall time {:.3} s (real-time factor {:.1})",
            self.plant_time_final_s, self.wall_time_s, self.real_time_factor
        );
        for w in &self.warnings {
            let _ = writeln!(s, "  warning: {w}");
        }
        for e in &self.errors {
            let _ = writeln!(s, "  error: {e}");
        }
        s
    }
}

impl Summary {
    /// The tracking errors, a row per state with its unit: the law's state's final, max and
    /// RMS, and the true state's beside them where the plant reported it.
    fn tracking_error_table(&self, states: &[(String, String)]) -> String {
        let mut s = String::new();
        let truth = match (
            &self.tracking_error_true_final,
            &self.tracking_error_true_max,
            &self.tracking_error_true_rms,
        ) {
            (Some(f), Some(m), Some(r)) => Some((f, m, r)),
            _ => None,
        };
        let _ = write!(
            s,
            "  tracking error    {:<6} {:<6} {:>10} {:>10} {:>10}",
            "state", "unit", "final", "max", "rms"
        );
        if truth.is_some() {
            let _ = write!(
                s,
                "   {:>10} {:>10} {:>10}",
                "true final", "true max", "true rms"
            );
        }
        s.push('\n');
        for (i, (name, unit)) in states.iter().enumerate() {
            let at = |v: &[f64]| v.get(i).copied().unwrap_or(f64::NAN);
            let _ = write!(
                s,
                "                    {name:<6} {unit:<6} {:>10} {:>10} {:>10}",
                sci(at(&self.tracking_error_final)),
                sci(at(&self.tracking_error_max)),
                sci(at(&self.tracking_error_rms)),
            );
            if let Some((f, m, r)) = truth {
                let _ = write!(
                    s,
                    "   {:>10} {:>10} {:>10}",
                    sci(at(f)),
                    sci(at(m)),
                    sci(at(r))
                );
            }
            s.push('\n');
        }
        let _ = writeln!(
            s,
            "                    (x - x_ref of the state the law used{})",
            if truth.is_some() {
                "; true: x_true - x_ref of the plant's true state"
            } else {
                "; the plant reported no true state"
            }
        );
        s
    }
}

/// `v` in the summary's scientific form, `-0` as `0`.
fn sci(v: f64) -> String {
    let v = if v == 0.0 { 0.0 } else { v };
    format!("{v:.2e}")
}

/// `X 1.20e-5 m, Y 3.00e-6 m, ...`: each state's value with its name and unit.
fn per_state(values: &[f64], states: &[(String, String)]) -> String {
    crate::names::labelled_states(values, states, sci)
}

/// `u_X 3.520 A, u_Y 2.100 A`: each input's value with its unit.
fn per_input(values: &[f64], inputs: &[String]) -> String {
    crate::names::labelled_inputs(values, inputs, |v| format!("{v:.3}"))
}

/// The trace as CSV (the layout of [`runtime::trace`]: `k,phase,plant_time_s,sample_seq,x1..xn,
/// xref1..xrefn,u1..um,cmd_flags,true1..truen,period_s,table_id,contact_force_n`), all in one
/// string; a run streams the same lines through [`runtime::trace::TraceWriter`] instead.
pub fn trace_csv(rows: &[TraceRow], nx: usize, nu: usize) -> String {
    let mut s = runtime::trace::csv_header(nx, nu);
    for r in rows {
        runtime::trace::csv_row(&mut s, r, nx, nu);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_input_delay_warning_needs_p99_beyond_tau_by_two_percent_of_the_period() {
        // 10 ms period: 2 % is 200 us.
        assert_eq!(input_delay_warning(279.0, 80.0, 0.01), None);
        assert_eq!(input_delay_warning(280.0, 80.0, 0.01), None);
        let w = input_delay_warning(281.0, 80.0, 0.01).unwrap();
        assert!(w.contains("281.0 us") && w.contains("80.0 us"), "{w}");
        assert!(w.contains("input_delay"), "{w}");
        // 1 ms: 20 us.
        assert!(input_delay_warning(101.0, 80.0, 0.001).is_some());
        assert_eq!(input_delay_warning(50.0, 80.0, 0.001), None);
    }

    /// A `summary.json` written before these fields reads back with their defaults.
    #[test]
    fn older_summaries_read_back_without_the_input_delay_fields() {
        let mut v = serde_json::to_value(sample_summary()).unwrap();
        let o = v.as_object_mut().unwrap();
        for k in [
            "latency_sample_to_applied_p50_over_period",
            "latency_sample_to_applied_p99_over_period",
            "input_delay_us",
            "warnings",
            "errors",
        ] {
            assert!(o.remove(k).is_some(), "{k}");
        }
        let back: Summary = serde_json::from_value(v).unwrap();
        assert_eq!(back.input_delay_us, 0.0);
        assert!(back.warnings.is_empty());
        let text = sample_summary().to_text();
        assert!(
            text.contains("the design's input delay 80.0 us (0.008 of the period)"),
            "{text}"
        );
        assert!(
            text.contains("over the period: p50 0.030, p99 0.050"),
            "{text}"
        );
        assert!(text.contains("warning: w"), "{text}");
    }

    fn sample_summary() -> Summary {
        let lat = LatencyUs {
            count: 10,
            p50: 300.0,
            p90: 400.0,
            p99: 500.0,
            p999: 800.0,
            max: 900.0,
        };
        Summary {
            schema: SCHEMA.into(),
            instance: "i".into(),
            config: "c.toml".into(),
            model: "xy-table".into(),
            mode: "realtime".into(),
            transport: "iceoryx2".into(),
            period_s: 0.01,
            outcome: Outcome::Completed,
            ticks: 1,
            approach_ticks: 0,
            missed_deadlines: 0,
            skipped_ticks: 0,
            stale_ticks: 0,
            saturated_ticks: 0,
            tracking_error_final: vec![0.0],
            tracking_error_max: vec![0.0],
            tracking_error_final_abs_max: 0.0,
            tracking_error_max_abs_max: 0.0,
            tracking_error_rms: vec![0.0],
            tracking_error_true_final: None,
            tracking_error_true_max: None,
            tracking_error_true_rms: None,
            input_abs_max: vec![0.0],
            saturation_time_s: 0.0,
            contact_force_max_n: None,
            contact_force_final_n: None,
            gain_table: None,
            open_loop: false,
            latency_sample_to_applied_us: Some(lat.clone()),
            latency_sample_to_applied_p50_over_period: Some(0.03),
            latency_sample_to_applied_p99_over_period: Some(0.05),
            input_delay_us: 80.0,
            warnings: vec!["w".into()],
            errors: vec![],
            wake_latency_us: None,
            command_latency_us: None,
            sample_age_us: None,
            compute_time_us: None,
            period_error_us: None,
            real_time_factor: 1.0,
            rt_setup: vec![],
            plant_time_final_s: 0.0,
            wall_time_s: 0.0,
            trip_reason: None,
            trips: 0,
            duplicate_samples: 0,
            gap_samples: 0,
            late_samples: 0,
            future_samples: 0,
            old_samples: 0,
            plant_restarts: 0,
            trace_rows: 0,
            trace_dropped: 0,
            trace_rows_not_recorded: 0,
            trace_error: None,
            records_lost: 0,
            contact: None,
            inter_sample: None,
            run_dir: None,
            mcap: None,
            foxglove: None,
        }
    }

    #[test]
    fn the_text_gives_each_state_its_unit_and_the_true_error_beside() {
        let mut s = sample_summary();
        s.model = "ibm7535".into();
        s.tracking_error_final = vec![1e-3, -2e-3, 0.0, -0.0];
        s.tracking_error_max = vec![1e-2, 2e-2, 3e-4, 4e-4];
        s.tracking_error_rms = vec![5e-3, 6e-3, 7e-5, 8e-5];
        s.input_abs_max = vec![12.5, 3.25];
        let text = s.to_text();
        // No number folds rad and rad/s: each state's row names its unit.
        assert_eq!(
            line_of(&text, "q1")[..5],
            ["q1", "rad", "1.00e-3", "1.00e-2", "5.00e-3"]
        );
        assert_eq!(
            line_of(&text, "q2'")[..5],
            ["q2'", "rad/s", "0.00e0", "4.00e-4", "8.00e-5"]
        );
        assert!(text.contains("the plant reported no true state"), "{text}");
        assert!(text.contains("tau1 12.500 N m, tau2 3.250 N m"), "{text}");
        // With the true state: its three columns beside the law's.
        s.tracking_error_true_final = Some(vec![0.0, 0.0, 1.2, 0.0]);
        s.tracking_error_true_max = Some(vec![0.0, 0.0, 1.5, 0.0]);
        s.tracking_error_true_rms = Some(vec![0.0, 0.0, 1.25, 0.0]);
        let text = s.to_text();
        assert!(text.contains("true final"), "{text}");
        assert_eq!(
            line_of(&text, "q1'")[..8],
            [
                "q1'", "rad/s", "0.00e0", "3.00e-4", "7.00e-5", "1.20e0", "1.50e0", "1.25e0"
            ]
        );
    }

    fn line_of<'a>(text: &'a str, name: &str) -> Vec<&'a str> {
        text.lines()
            .map(|l| l.split_whitespace().collect::<Vec<_>>())
            .find(|w| w.first() == Some(&name))
            .unwrap_or_else(|| panic!("no line of {name} in\n{text}"))
    }

    #[test]
    fn outcome_names_are_the_json_names() {
        for o in [
            Outcome::Completed,
            Outcome::Interrupted,
            Outcome::ApproachTimedOut,
            Outcome::Tripped,
        ] {
            assert_eq!(serde_json::to_value(&o).unwrap(), o.as_str());
            let back: Outcome = serde_json::from_value(o.as_str().into()).unwrap();
            assert_eq!(back, o);
        }
    }
    use msgs::{MAX_INPUTS, MAX_STATES};

    fn row(t_ms: u64, x2: f64, v2: f64, f: f64) -> TraceRow {
        let mut x = [0.0; MAX_STATES];
        x[1] = x2;
        x[3] = v2;
        TraceRow {
            phase: Phase::Run,
            k: t_ms,
            period_ns: 1_000_000,
            table_id: 0,
            plant_time_ns: t_ms * 1_000_000,
            sample_seq: t_ms,
            x: [0.0; MAX_STATES],
            x_ref: [0.0; MAX_STATES],
            u: [0.0; MAX_INPUTS],
            cmd_flags: 0,
            true_x: Some(x),
            contact_force_n: Some(f),
            tick_mono_ns: 0,
            sample_stamp_mono_ns: 0,
            tick: 0,
        }
    }

    const G: ContactGeometry = ContactGeometry {
        position_state: 1,
        velocity_state: 3,
        barrier_m: 0.1,
    };

    #[test]
    fn the_contact_figures_of_a_trace() {
        let rows = vec![
            row(0, 0.098, 0.02, 0.0),
            row(1, 0.099, 0.015, 0.0),
            // Rebounding at the sample after the impact: beyond the barrier, no force.
            row(2, 0.10001, -0.001, 0.0),
            row(3, 0.10002, 0.0, 3.5),
            row(4, 0.10002, 0.0, 2.3),
            row(5, 0.10002, 0.0, 2.05),
            row(6, 0.10002, 0.0, 1.97),
            row(7, 0.10002, 0.0, 2.01),
        ];
        let c = ContactFigures::from_rows(&rows, Some(2.0), Some(G)).unwrap();
        assert_eq!(c.peak_force_n, 3.5);
        assert_eq!(c.final_force_n, 2.01);
        assert_eq!(c.first_contact_s, Some(0.002));
        // The approach speed at the last sample before the first contact.
        assert_eq!(c.impact_velocity_mps, Some(0.015));
        // Within 5 % from 5 ms on; first contact at 2 ms.
        assert!((c.settling_time_s.unwrap() - 0.003).abs() < 1e-12);
        // Outside the band at the end: not settled; no preload: no settling time.
        let mut late = rows.clone();
        late.push(row(8, 0.10002, 0.0, 2.5));
        let c = ContactFigures::from_rows(&late, Some(2.0), Some(G)).unwrap();
        assert_eq!(c.settling_time_s, None);
        let c = ContactFigures::from_rows(&rows, None, Some(G)).unwrap();
        assert_eq!((c.settling_time_s, c.preload_n), (None, None));
        // Without the geometry the first contact is the first force.
        let c = ContactFigures::from_rows(&rows, Some(2.0), None).unwrap();
        assert_eq!(c.first_contact_s, Some(0.003));
        assert_eq!(c.impact_velocity_mps, None);
    }

    #[test]
    fn no_contact_force_no_figures_and_never_in_contact_no_times() {
        let mut r = row(0, 0.05, 0.1, 0.0);
        r.contact_force_n = None;
        assert_eq!(ContactFigures::from_rows(&[r], Some(2.0), Some(G)), None);
        let c = ContactFigures::from_rows(&[row(0, 0.05, 0.1, 0.0)], Some(2.0), Some(G)).unwrap();
        assert_eq!(
            (c.first_contact_s, c.impact_velocity_mps, c.settling_time_s),
            (None, None, None)
        );
    }

    #[test]
    fn the_trace_csv_ends_with_the_contact_force() {
        let mut rows = vec![row(0, 0.1, 0.0, 1.25)];
        let mut r = row(1, 0.1, 0.0, 0.0);
        r.contact_force_n = None;
        rows.push(r);
        let csv = trace_csv(&rows, 4, 1);
        let lines: Vec<&str> = csv.lines().collect();
        // The contact force, then the sampling instants (0: not real time), then the tick index.
        assert!(lines[0].ends_with(
            ",period_s,table_id,contact_force_n,tick_mono_ns,sample_stamp_mono_ns,tick"
        ));
        assert!(lines[1].ends_with(",1.25,0,0,0"), "{}", lines[1]);
        assert!(lines[2].ends_with(",,0,0,0"), "{}", lines[2]);
        assert_eq!(lines[0].split(',').count(), lines[1].split(',').count());
    }
}
