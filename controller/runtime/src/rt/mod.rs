//! The real-time loop: its own `std::thread`, every port and buffer made before the first tick.
//!
//! One driver (`driver`) runs the per-tick sequence (take the sample, swaps and requests, tick,
//! hand the command over, record, end), generic over how it waits and exchanges with its plant:
//! - real-time plant (`realtime`): the loop wakes at absolute CLOCK_MONOTONIC deadlines
//!   (`clock_nanosleep(TIMER_ABSTIME)`), takes the newest sample, ticks, publishes the command
//!   and raises the command event that wakes the plant. A late wake-up skips the missed ticks
//!   and counts them; it never runs a burst of catch-up ticks.
//! - lock-step plant (`lockstep`): the same tick, driven by plant time: each tick's command is
//!   sent as a step request over the sampling interval, and the answer is the next tick's
//!   sample.
//! - in process (`in_process`): the lock-step plant in this process, without the bus.
//!
//! Inside a tick: the bus, the clock, arithmetic on preallocated buffers. No allocation, lock,
//! log line or other syscall (see ARCHITECTURE.md).

mod driver;
mod error;
mod in_process;
mod lockstep;
mod realtime;

pub use error::{LoopError, RunError, SetupError};
pub use in_process::InProcessPlant;

use crate::figures::ContactSpec;
use crate::swap::{LoopLink, ScriptedSwap, Swapper};
use crate::telemetry::{
    Collector, FullPolicy, Live, RecordProducer, SinkSlot, Telemetry, spawn_collector_with,
    spawn_streaming_collector_with_sink,
};
use crate::tick::Ticker;
use crate::trace::TraceOut;
use driver::{Control, Exchange, Ran, drive};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// How the loop is driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drive {
    Realtime,
    Lockstep,
}

#[derive(Debug, Clone)]
pub struct LoopSettings {
    pub instance: String,
    pub drive: Drive,
    pub bus_timeout: Duration,
    /// Applied to the loop thread before its ports are made.
    pub rt: bus::rtsetup::RtRequest,
    /// Real time: sleep to each deadline minus this, then spin on the clock to the deadline
    /// (`[controller.rt] spin`; zero: sleep to the deadline).
    pub spin: Duration,
    /// Real time: how long past its deadline a tick waits for the on-grid plant's sample of
    /// it (`[controller.rt] sample_wait`; `None`: a quarter of the period).
    pub sample_wait: Option<Duration>,
    /// Trace rows kept in memory when `trace_out` is `None` (the histograms take every tick
    /// regardless).
    pub trace_capacity: usize,
    /// Stream the trace to this run directory (the collector's buffered writers) instead of
    /// keeping it in memory; rows are recorded while `live.recording` is on.
    pub trace_out: Option<TraceOut>,
    /// What the contact figures of the summary need (the collector computes them).
    pub contact: ContactSpec,
    /// Counters the loop keeps current for a supervisor.
    pub live: Arc<Live>,
    /// Period swaps scripted at motion times (`[[controller.swap]]`).
    pub swaps: Vec<ScriptedSwap>,
    /// After the motion, keep holding its final point until `stop` (a daemon) instead of
    /// ending the run (launch).
    pub stay: bool,
    /// A consumer of every record and event besides the trace (the daemon's live view and
    /// `trace.mcap`), taken by the collector when it starts; `None`: none.
    pub sink: Option<SinkSlot>,
}

/// What the loop measured, besides the ticker's own counters.
pub struct LoopReport<const NX: usize, const NU: usize> {
    pub ticker: Ticker<NX, NU>,
    /// The histograms and the trace, from the collector thread.
    pub telemetry: Telemetry,
    /// What became of the real-time set-up.
    pub rt_setup: Vec<bus::rtsetup::RtItem>,
    /// Deadlines missed (ticks skipped because the loop woke a period or more late).
    pub missed_deadlines: u64,
    /// Real time, an on-grid plant: ticks whose sample of their instant had not come within
    /// the sample wait (they went on with the newest).
    pub late_samples: u64,
    /// The run was stopped from outside before the schedule finished.
    pub interrupted: bool,
    pub wall_time: Duration,
}

/// Run the loop on the calling thread (spawn a thread for it). `on_ready` is called once the
/// plant's bus is up, before the first tick.
pub fn run_loop<const NX: usize, const NU: usize>(
    ticker: Ticker<NX, NU>,
    settings: &LoopSettings,
    link: Option<LoopLink>,
    stop: &AtomicBool,
    on_ready: impl FnOnce(),
) -> Result<LoopReport<NX, NU>, LoopError> {
    let rt_setup = bus::rtsetup::apply(&settings.rt);
    bus::rtsetup::log(&rt_setup, "the loop", &settings.rt);
    bus::rtsetup::required(&rt_setup, &settings.rt)
        .map_err(|why| LoopError::Setup(SetupError::RtRefused(why)))?;
    let control = Control::new(Swapper::new(settings.swaps.clone()), link, settings.stay);
    let (instance, timeout, spin, sample_wait) = (
        settings.instance.as_str(),
        settings.bus_timeout,
        settings.spin,
        settings.sample_wait,
    );
    let (ran, telemetry) = match settings.drive {
        Drive::Realtime => run_with(
            ticker,
            settings,
            FullPolicy::Drop,
            control,
            stop,
            on_ready,
            || realtime::Deadlines::connect(instance, timeout, spin, sample_wait),
        ),
        Drive::Lockstep => run_with(
            ticker,
            settings,
            FullPolicy::Wait,
            control,
            stop,
            on_ready,
            || lockstep::LockStep::connect(instance, timeout),
        ),
    }?;
    Ok(report(ran, telemetry, rt_setup))
}

/// The lock-step loop with the plant in this process (no bus): the same tick on the same
/// plant integration, for batch runs and design checks. Runs on the calling thread.
/// `settings` gives the trace (`trace_out`, `trace_capacity`), the live counters and the
/// scripted swaps; its instance, bus and real-time set-up are not used.
pub fn run_in_process<P: InProcessPlant + ?Sized, const NX: usize, const NU: usize>(
    ticker: Ticker<NX, NU>,
    plant: &mut P,
    settings: &LoopSettings,
    stop: &AtomicBool,
) -> Result<LoopReport<NX, NU>, LoopError> {
    let control = Control::new(Swapper::new(settings.swaps.clone()), None, false);
    let (ran, telemetry) = run_with(
        ticker,
        settings,
        FullPolicy::Wait,
        control,
        stop,
        || {},
        || Ok(in_process::InProcess::new(plant)),
    )?;
    Ok(report(ran, telemetry, Vec::new()))
}

/// Start the collector, connect, drive, and join the collector (also after a failure).
fn run_with<E: Exchange, const NX: usize, const NU: usize>(
    ticker: Ticker<NX, NU>,
    settings: &LoopSettings,
    policy: FullPolicy,
    mut control: Control,
    stop: &AtomicBool,
    on_ready: impl FnOnce(),
    connect: impl FnOnce() -> Result<E, SetupError>,
) -> Result<(Ran<NX, NU>, Telemetry), LoopError> {
    let (mut records, collector) = collector_for(settings, policy)?;
    let ran = connect().map_err(LoopError::from).and_then(|mut exchange| {
        drive(
            ticker,
            &mut exchange,
            &mut records,
            &mut control,
            stop,
            on_ready,
        )
    });
    let lost = records.lost();
    drop(records);
    let telemetry = collector.join(lost);
    Ok((ran?, telemetry))
}

fn report<const NX: usize, const NU: usize>(
    ran: Ran<NX, NU>,
    telemetry: Telemetry,
    rt_setup: Vec<bus::rtsetup::RtItem>,
) -> LoopReport<NX, NU> {
    LoopReport {
        ticker: ran.ticker,
        telemetry,
        rt_setup,
        missed_deadlines: ran.missed_deadlines,
        late_samples: ran.late_samples,
        interrupted: ran.interrupted,
        wall_time: ran.wall_time,
    }
}

/// The collector: streaming to `settings.trace_out`, or keeping `settings.trace_capacity` rows
/// in memory.
fn collector_for(
    settings: &LoopSettings,
    policy: FullPolicy,
) -> Result<(RecordProducer, Collector), SetupError> {
    let live = settings.live.clone();
    let sink = settings
        .sink
        .as_ref()
        .and_then(|slot| slot.lock().ok().and_then(|mut s| s.take()));
    match settings.trace_out.clone() {
        Some(out) => {
            spawn_streaming_collector_with_sink(Some(out), settings.contact, policy, live, sink)
        }
        None => spawn_collector_with(
            Telemetry::new(settings.trace_capacity)
                .with_contact(settings.contact)
                .with_sink(sink),
            settings.trace_capacity,
            policy,
            live,
        ),
    }
    .map_err(SetupError::Collector)
}
