//! The real-time loop: its own `std::thread`, every port and buffer made before the first tick.
//!
//! - Real-time plant: the loop wakes at absolute CLOCK_MONOTONIC deadlines
//!   (`clock_nanosleep(TIMER_ABSTIME)`), takes the newest sample, ticks, publishes the command and
//!   raises the command event that wakes the plant. A late wake-up skips the missed ticks and
//!   counts them; it never runs a burst of catch-up ticks.
//! - Lock-step plant: the same tick, driven by plant time: each tick's command is sent as a step
//!   request over the sampling interval, and the answer is the next tick's sample.
//!
//! Inside a tick: the bus, the clock, arithmetic on preallocated buffers. No allocation, lock,
//! log line or other syscall (see ARCHITECTURE.md).

use crate::swap::{LoopLink, ScriptedSwap, Swapper};
use crate::telemetry::{
    FullPolicy, Live, RecordProducer, Telemetry, spawn_collector_with,
    spawn_streaming_collector_with,
};
use crate::tick::{Ticker, check_sizes};
use crate::trace::TraceOut;
use bus::clock::{monotonic_ns, sleep_until_ns};
use bus::{self, BusError};
use msgs::{PlantSample, StepRequest};

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("no {what} from the plant of instance {instance:?} within {timeout:?}: is it running?")]
    PlantSilent {
        what: &'static str,
        instance: String,
        timeout: Duration,
    },
    #[error(transparent)]
    Sizes(#[from] crate::tick::SizeError),
    #[error("stopped before the bus came up")]
    StoppedBeforeStart,
    #[error("cannot start the telemetry collector thread: {0}")]
    Collector(std::io::Error),
}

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
    /// Trace rows kept in memory when `trace_out` is `None` (the histograms take every tick
    /// regardless).
    pub trace_capacity: usize,
    /// Stream the trace to this run directory (the collector's buffered writers) instead of
    /// keeping it in memory; rows are recorded while `live.recording` is on.
    pub trace_out: Option<TraceOut>,
    /// What the contact figures of the summary need (the collector computes them).
    pub contact: crate::figures::ContactSpec,
    /// Counters the loop keeps current for a supervisor.
    pub live: Arc<Live>,
    /// Period swaps scripted at motion times (`[[controller.swap]]`).
    pub swaps: Vec<ScriptedSwap>,
    /// After the motion, keep holding its final point until `stop` (a daemon) instead of
    /// ending the run (launch).
    pub stay: bool,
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
    for item in rt_setup.iter().filter(|i| i.requested) {
        tracing::info!(what = %item.what, applied = item.applied, detail = %item.detail, "loop real-time set-up");
    }
    let policy = match settings.drive {
        Drive::Realtime => FullPolicy::Drop,
        Drive::Lockstep => FullPolicy::Wait,
    };
    let (mut records, collector) = collector_for(
        settings.trace_out.clone(),
        settings.trace_capacity,
        settings.contact,
        policy,
        settings.live.clone(),
    )?;
    let mut swapper = Swapper::new(settings.swaps.clone());
    let mut control = Control {
        swapper: &mut swapper,
        link,
        stay: settings.stay,
    };
    let run = match settings.drive {
        Drive::Realtime => realtime(ticker, settings, &mut records, &mut control, stop, on_ready),
        Drive::Lockstep => lockstep(ticker, settings, &mut records, &mut control, stop, on_ready),
    };
    let lost = records.lost();
    drop(records);
    let telemetry = collector.join(lost);
    let mut report = run?;
    report.telemetry = telemetry;
    report.rt_setup = rt_setup;
    Ok(report)
}

const POLL: Duration = Duration::from_millis(1);

/// The collector: streaming to `out`, or keeping `capacity` rows in memory.
fn collector_for(
    out: Option<TraceOut>,
    capacity: usize,
    contact: crate::figures::ContactSpec,
    policy: FullPolicy,
    live: Arc<Live>,
) -> Result<(RecordProducer, crate::telemetry::Collector), LoopError> {
    match out {
        Some(out) => spawn_streaming_collector_with(Some(out), contact, policy, live),
        None => spawn_collector_with(
            Telemetry::new(capacity).with_contact(contact),
            capacity,
            policy,
            live,
        ),
    }
    .map_err(LoopError::Collector)
}

/// Requests, swaps and the end condition, as every driver applies them.
struct Control<'a> {
    swapper: &'a mut Swapper,
    link: Option<LoopLink>,
    stay: bool,
}

impl Control<'_> {
    /// Before a tick: swaps and requests. The interval to the next tick, ns.
    fn before_tick<const NX: usize, const NU: usize>(
        &mut self,
        ticker: &mut Ticker<NX, NU>,
        live: &Live,
    ) -> u64 {
        let interval = self.swapper.before_tick(ticker, self.link.as_mut());
        live.swaps.store(self.swapper.swaps, Ordering::Relaxed);
        interval
    }

    /// After a tick: is the run over?
    fn finished<const NX: usize, const NU: usize>(&self, ticker: &Ticker<NX, NU>) -> bool {
        self.swapper.stop_requested || (ticker.is_finished() && !self.stay)
    }
}

fn realtime<const NX: usize, const NU: usize>(
    mut ticker: Ticker<NX, NU>,
    settings: &LoopSettings,
    records: &mut RecordProducer,
    control: &mut Control<'_>,
    stop: &AtomicBool,
    on_ready: impl FnOnce(),
) -> Result<LoopReport<NX, NU>, LoopError> {
    let instance = settings.instance.as_str();
    let node = bus::node(instance, "controller")?;
    let samples = bus::sample_service(&node, instance)?;
    let commands = bus::command_service(&node, instance)?;
    let cmd_event = bus::event_service(&node, instance, msgs::TOPIC_COMMAND_EVENT)?;
    let subscriber = samples
        .subscriber_builder()
        .create()
        .map_err(bus::port_error("sample subscriber"))?;
    let publisher = commands
        .publisher_builder()
        .create()
        .map_err(bus::port_error("command publisher"))?;
    let notifier = cmd_event
        .notifier_builder()
        .create()
        .map_err(bus::port_error("command notifier"))?;
    let slack = bus::clock::minimise_timer_slack();
    tracing::info!(timer_slack_1ns = slack, "real-time loop set up");

    // Wait for the bus: the plant publishes its first sample as soon as it is up.
    let give_up = monotonic_ns() + settings.bus_timeout.as_nanos() as u64;
    // The publisher of the samples: another one is a restarted plant.
    let mut source;
    let mut newest: PlantSample = loop {
        if stop.load(Ordering::Relaxed) {
            return Err(LoopError::StoppedBeforeStart);
        }
        if let Some(s) = subscriber
            .receive()
            .map_err(bus::port_error("receive sample"))?
        {
            source = Some(s.header().publisher_id());
            break *s;
        }
        if monotonic_ns() > give_up {
            return Err(LoopError::PlantSilent {
                what: "sample",
                instance: instance.to_string(),
                timeout: settings.bus_timeout,
            });
        }
        std::thread::sleep(POLL);
    };
    check_sizes::<NX, NU>(&newest, ticker.schedule().n_outputs())?;
    on_ready();

    let started = monotonic_ns();
    let mut deadline = started + ticker.schedule().period_ns();
    let mut missed = 0u64;
    let mut interrupted = false;
    // (wake-up, the interval planned from it)
    let mut last_wake: Option<(u64, u64)> = None;
    loop {
        sleep_until_ns(deadline);
        let now = monotonic_ns();
        let period = ticker.schedule().period_ns();
        let wake_latency = (now - deadline.min(now)).max(1);
        let period_error =
            last_wake.map(|(prev, interval): (u64, u64)| (now - prev).abs_diff(interval).max(1));
        if now >= deadline + period {
            let skipped = (now - deadline) / period;
            missed += skipped;
            records
                .live()
                .missed_deadlines
                .store(missed, Ordering::Relaxed);
            deadline += skipped * period;
            let _ = ticker.skip(skipped);
        }
        // Newest sample; older ones were overtaken (each one counted for freshness).
        while let Some(s) = subscriber
            .receive()
            .map_err(bus::port_error("receive sample"))?
        {
            let from = Some(s.header().publisher_id());
            ticker.observe_from(&s, from != source);
            source = from;
            newest = *s;
        }
        let interval = control.before_tick(&mut ticker, records.live());
        last_wake = Some((now, interval));
        let cmd = ticker.tick(&newest, monotonic_ns());
        publisher
            .send_copy(cmd)
            .map_err(bus::port_error("publish command"))?;
        notifier
            .notify()
            .map_err(bus::port_error("notify command"))?;
        let mut r = *ticker.last_record();
        r.compute_ns = Some((monotonic_ns() - now).max(1));
        r.wake_latency_ns = Some(wake_latency);
        r.period_error_ns = period_error;
        records.push(r);
        if control.finished(&ticker) {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        deadline += interval;
    }
    Ok(LoopReport {
        ticker,
        telemetry: Telemetry::new(0),
        rt_setup: Vec::new(),
        missed_deadlines: missed,
        interrupted,
        wall_time: Duration::from_nanos(monotonic_ns() - started),
    })
}

/// A lock-step plant in this process, driven without the bus: it holds `req.command` over
/// `req.interval_ns` of plant time and answers the sample at the end (the lock-step plant
/// process's semantics; the daemon hands in the plant process's stepper).
pub trait InProcessPlant {
    fn step(&mut self, req: &StepRequest) -> PlantSample;
}

/// The lock-step loop with the plant in this process (no bus): the same tick on the same
/// plant integration, for batch runs and design checks. Runs on the calling thread.
/// `settings` gives the trace (`trace_out`, `trace_capacity`), the live counters and the
/// scripted swaps; its instance, bus and real-time set-up are not used.
pub fn run_in_process<const NX: usize, const NU: usize>(
    ticker: Ticker<NX, NU>,
    plant: &mut dyn InProcessPlant,
    settings: &LoopSettings,
    stop: &AtomicBool,
) -> Result<LoopReport<NX, NU>, LoopError> {
    let (mut records, collector) = collector_for(
        settings.trace_out.clone(),
        settings.trace_capacity,
        settings.contact,
        FullPolicy::Wait,
        settings.live.clone(),
    )?;
    let mut swapper = Swapper::new(settings.swaps.clone());
    let mut control = Control {
        swapper: &mut swapper,
        link: None,
        stay: false,
    };
    let run = in_process(ticker, plant, &mut records, &mut control, stop);
    drop(records);
    let telemetry = collector.join(0);
    let mut report = run?;
    report.telemetry = telemetry;
    Ok(report)
}

fn in_process<const NX: usize, const NU: usize>(
    mut ticker: Ticker<NX, NU>,
    plant: &mut dyn InProcessPlant,
    records: &mut RecordProducer,
    control: &mut Control<'_>,
    stop: &AtomicBool,
) -> Result<LoopReport<NX, NU>, LoopError> {
    let started = monotonic_ns();
    let first = ticker.initial_command(started);
    let mut sample = plant.step(&StepRequest {
        command: first,
        interval_ns: 0,
    });
    check_sizes::<NX, NU>(&sample, ticker.schedule().n_outputs())?;
    let mut interrupted = false;
    loop {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let tick_start = monotonic_ns();
        let interval = control.before_tick(&mut ticker, records.live());
        let cmd = ticker.tick(&sample, tick_start);
        let mut r = *ticker.last_record();
        r.compute_ns = Some((monotonic_ns() - tick_start).max(1));
        records.push(r);
        if control.finished(&ticker) {
            break;
        }
        sample = plant.step(&StepRequest {
            command: cmd,
            interval_ns: interval,
        });
    }
    Ok(LoopReport {
        ticker,
        telemetry: Telemetry::new(0),
        rt_setup: Vec::new(),
        missed_deadlines: 0,
        interrupted,
        wall_time: Duration::from_nanos(monotonic_ns() - started),
    })
}

fn lockstep<const NX: usize, const NU: usize>(
    mut ticker: Ticker<NX, NU>,
    settings: &LoopSettings,
    records: &mut RecordProducer,
    control: &mut Control<'_>,
    stop: &AtomicBool,
    on_ready: impl FnOnce(),
) -> Result<LoopReport<NX, NU>, LoopError> {
    let instance = settings.instance.as_str();
    let node = bus::node(instance, "controller")?;
    let step = bus::step_service(&node, instance)?;
    let req_event = bus::event_service(&node, instance, msgs::TOPIC_STEP_REQUEST_EVENT)?;
    let resp_event = bus::event_service(&node, instance, msgs::TOPIC_STEP_RESPONSE_EVENT)?;
    let client = step
        .client_builder()
        .create()
        .map_err(bus::port_error("step client"))?;
    let notifier = req_event
        .notifier_builder()
        .create()
        .map_err(bus::port_error("notifier"))?;
    let listener = resp_event
        .listener_builder()
        .create()
        .map_err(bus::port_error("listener"))?;
    let timeout_ns = settings.bus_timeout.as_nanos() as u64;
    let silent = |what| LoopError::PlantSilent {
        what,
        instance: instance.to_string(),
        timeout: settings.bus_timeout,
    };

    // Wait for the server, then ask for the initial sample (interval 0) with the hold input.
    let give_up = monotonic_ns() + timeout_ns;
    let first = ticker.initial_command(monotonic_ns());
    let mut pending = loop {
        if stop.load(Ordering::Relaxed) {
            return Err(LoopError::StoppedBeforeStart);
        }
        let p = client
            .send_copy(StepRequest {
                command: first,
                interval_ns: 0,
            })
            .map_err(bus::port_error("send step request"))?;
        if p.number_of_server_connections() > 0 {
            break p;
        }
        drop(p);
        if monotonic_ns() > give_up {
            return Err(silent("step server"));
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    notifier
        .notify()
        .map_err(bus::port_error("notify request"))?;

    let started = monotonic_ns();
    let mut on_ready = Some(on_ready);
    let mut interrupted = false;
    loop {
        // Await the answer to the pending request.
        let deadline = monotonic_ns() + timeout_ns;
        let answer: Option<PlantSample> = loop {
            if let Some(r) = pending
                .receive()
                .map_err(bus::port_error("receive step response"))?
            {
                break Some(*r);
            }
            if stop.load(Ordering::Relaxed) {
                break None;
            }
            if monotonic_ns() > deadline {
                return Err(silent("step response"));
            }
            bus::wait_events(
                &listener,
                Duration::from_millis(100),
                "wait for step response",
            )?;
        };
        let Some(sample) = answer else {
            interrupted = !ticker.is_finished();
            break;
        };
        if let Some(ready) = on_ready.take() {
            check_sizes::<NX, NU>(&sample, ticker.schedule().n_outputs())?;
            ready();
        }
        if control.finished(&ticker) {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let tick_start = monotonic_ns();
        let interval = control.before_tick(&mut ticker, records.live());
        let cmd = ticker.tick(&sample, tick_start);
        let mut r = *ticker.last_record();
        r.compute_ns = Some((monotonic_ns() - tick_start).max(1));
        records.push(r);
        pending = client
            .send_copy(StepRequest {
                command: cmd,
                interval_ns: interval,
            })
            .map_err(bus::port_error("send step request"))?;
        notifier
            .notify()
            .map_err(bus::port_error("notify request"))?;
    }
    Ok(LoopReport {
        ticker,
        telemetry: Telemetry::new(0),
        rt_setup: Vec::new(),
        missed_deadlines: 0,
        interrupted,
        wall_time: Duration::from_nanos(monotonic_ns() - started),
    })
}
