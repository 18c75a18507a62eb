//! The lock-step exchange: the loop is driven by plant time. Each tick's command goes to the
//! plant as a step request over the sampling interval, and the plant's answer is the next
//! tick's sample; the loop waits for it (woken by the plant's response event) as long as the
//! bus timeout.
//!
//! Plant time runs as fast as the two processes compute, except while the loop waits for a
//! person (disarmed, armed at the start waiting for `start`, holding, tripped, or done and
//! staying): then each tick waits on the wall clock for its interval from the one before, so a
//! daemon waiting for `arm` advances its plant at the speed of real time and records a row a
//! period, not as many as the machine can compute. The exchange that followed such a wait
//! records no command latency and no round trip (`TickRecord::command_latency_ns`,
//! `round_trip_ns`): its command waited for the wall clock, not for the bus, and the
//! histograms are the exchange's.

use crate::rt::driver::Exchange;
use crate::rt::error::{RunError, SetupError};
use crate::telemetry::Live;
use crate::tick::Ticker;
use bus::Port;
use bus::clock::monotonic_ns;
use bus::{BusNode, EventService, StepService, Svc};
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use msgs::{ActuatorCommand, PlantSample, StepRequest};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How often the set-up asks again for a step server that is not there yet.
const RETRY: Duration = Duration::from_millis(10);
/// The longest wait for the response event before looking at the stop flag again.
const EVENT_WAIT: Duration = Duration::from_millis(100);

/// The ports of the lock-step loop, the request in flight and the next one.
pub(crate) struct LockStep {
    /// The answer awaited (or received) to the last request sent.
    pending: Option<PendingResponse<Svc, StepRequest, (), PlantSample, ()>>,
    /// The command of the last tick, not sent yet.
    next: Option<StepRequest>,
    // Dropped in this order: the ports, their services, the node.
    listener: Listener<Svc>,
    notifier: Notifier<Svc>,
    client: Client<Svc, StepRequest, (), PlantSample, ()>,
    _resp_event: EventService,
    _req_event: EventService,
    _step: StepService,
    _node: BusNode,
    instance: String,
    bus_timeout: Duration,
    /// The last tick's wake-up (CLOCK_MONOTONIC ns): the pacing of the waiting phases counts
    /// from it.
    last_wake_ns: u64,
    /// The last wait was paced: the exchange's latencies of its answer are not the bus's.
    paced_wait: bool,
    /// The paced tick's instant on the wall clock (CLOCK_MONOTONIC ns): each paced tick's is
    /// the one before plus its interval, so the exchanges' own time does not add up.
    paced_due_ns: u64,
}

/// Whether a tick in `phase` waits on the wall clock (the loop waits for a person).
pub(crate) fn paced(phase: crate::types::Phase) -> bool {
    use crate::types::Phase;
    match phase {
        Phase::Disarmed
        | Phase::Armed
        | Phase::Hold
        | Phase::Tripped
        | Phase::Done
        | Phase::ApproachTimedOut => true,
        Phase::Approach | Phase::Run => false,
    }
}

impl LockStep {
    /// The node and the ports of instance `instance` (the plant is reached by
    /// [`Exchange::first_sample`]).
    pub(crate) fn connect(instance: &str, bus_timeout: Duration) -> Result<Self, SetupError> {
        let node = bus::node(instance, "controller")?;
        let step = bus::step_service(&node, instance)?;
        let req_event = bus::event_service(&node, instance, msgs::TOPIC_STEP_REQUEST_EVENT)?;
        let resp_event = bus::event_service(&node, instance, msgs::TOPIC_STEP_RESPONSE_EVENT)?;
        let client = step
            .client_builder()
            .create()
            .map_err(bus::create_failed(Port::StepClient))?;
        let notifier = req_event
            .notifier_builder()
            .create()
            .map_err(bus::create_failed(Port::StepRequestNotifier))?;
        let listener = resp_event
            .listener_builder()
            .create()
            .map_err(bus::create_failed(Port::StepResponseListener))?;
        Ok(Self {
            pending: None,
            next: None,
            listener,
            notifier,
            client,
            _resp_event: resp_event,
            _req_event: req_event,
            _step: step,
            _node: node,
            instance: instance.to_string(),
            bus_timeout,
            last_wake_ns: 0,
            paced_wait: false,
            paced_due_ns: 0,
        })
    }

    fn silent(&self, what: &'static str) -> RunError {
        RunError::PlantSilent {
            what,
            instance: self.instance.clone(),
            timeout: self.bus_timeout,
        }
    }

    /// Send `req` and wake the plant.
    fn transmit(&mut self, req: StepRequest) -> Result<(), RunError> {
        self.pending = Some(bus::request(&self.client, req, Port::StepClient)?);
        bus::notify(&self.notifier, Port::StepRequestNotifier)?;
        Ok(())
    }

    /// Await the answer to the pending request; `None`: stopped first.
    fn answer(&self, stop: &AtomicBool) -> Result<Option<PlantSample>, RunError> {
        let Some(pending) = &self.pending else {
            return Ok(None);
        };
        let deadline = monotonic_ns() + self.bus_timeout.as_nanos() as u64;
        loop {
            if let Some(r) = pending
                .receive()
                .map_err(bus::receive_failed(Port::StepClient))?
            {
                return Ok(Some(*r));
            }
            if stop.load(Ordering::Relaxed) {
                return Ok(None);
            }
            if monotonic_ns() > deadline {
                return Err(self.silent("step response"));
            }
            bus::wait(&self.listener, EVENT_WAIT, Port::StepResponseListener)?;
        }
    }
}

impl Exchange for LockStep {
    /// Wait for the server, ask for the initial sample (interval 0) with the hold input, and
    /// await it.
    fn first_sample<const NX: usize, const NU: usize>(
        &mut self,
        ticker: &mut Ticker<NX, NU>,
        stop: &AtomicBool,
    ) -> Result<Option<PlantSample>, SetupError> {
        let give_up = monotonic_ns() + self.bus_timeout.as_nanos() as u64;
        let first = ticker.initial_command(monotonic_ns());
        let pending = loop {
            if stop.load(Ordering::Relaxed) {
                return Err(SetupError::StoppedBeforeStart);
            }
            let p = bus::request(
                &self.client,
                StepRequest {
                    command: first,
                    interval_ns: 0,
                    input_delay_ns: 0,
                },
                Port::StepClient,
            )?;
            if p.number_of_server_connections() > 0 {
                break p;
            }
            drop(p);
            if monotonic_ns() > give_up {
                return Err(self.silent("step server").into());
            }
            std::thread::sleep(RETRY);
        };
        self.pending = Some(pending);
        bus::notify(&self.notifier, Port::StepRequestNotifier)?;
        Ok(self.answer(stop)?)
    }

    /// Send the last tick's command and await the plant's answer (none before the first tick:
    /// the first sample is its answer).
    fn wait<const NX: usize, const NU: usize>(
        &mut self,
        ticker: &mut Ticker<NX, NU>,
        sample: &mut PlantSample,
        _live: &Live,
        stop: &AtomicBool,
    ) -> Result<Option<u64>, RunError> {
        if let Some(req) = self.next.take() {
            let was_paced = self.paced_wait;
            self.paced_wait = paced(ticker.phase());
            if self.paced_wait {
                // Waiting for a person: the tick's interval on the wall clock, from the last
                // paced instant (from the last wake-up on entering a paced phase, or when an
                // interval or more behind: no catching up), looking at the stop flag at least
                // every EVENT_WAIT.
                let now = monotonic_ns();
                let mut due = if was_paced {
                    self.paced_due_ns.saturating_add(req.interval_ns)
                } else {
                    self.last_wake_ns.saturating_add(req.interval_ns)
                };
                if due.saturating_add(req.interval_ns) < now {
                    due = now;
                }
                self.paced_due_ns = due;
                loop {
                    let now = monotonic_ns();
                    if now >= due {
                        break;
                    }
                    if stop.load(Ordering::Relaxed) {
                        return Ok(None);
                    }
                    bus::clock::sleep_until_ns(due.min(now + EVENT_WAIT.as_nanos() as u64));
                }
            }
            self.transmit(req)?;
            match self.answer(stop)? {
                Some(s) => *sample = s,
                None => return Ok(None),
            }
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        self.last_wake_ns = monotonic_ns();
        Ok(Some(self.last_wake_ns))
    }

    /// The command is the next request (sent when the loop waits for the next tick).
    fn send(&mut self, cmd: ActuatorCommand, interval_ns: u64) -> Result<(), RunError> {
        self.next = Some(StepRequest {
            command: cmd,
            interval_ns,
            input_delay_ns: 0,
        });
        Ok(())
    }

    /// The schedule's `tau` goes into the pending request.
    fn set_input_delay(&mut self, input_delay_ns: u64) {
        if let Some(req) = self.next.as_mut() {
            req.input_delay_ns = input_delay_ns;
        }
    }

    /// After a paced wait, the answer's command latency and round trip include the wall-clock
    /// wait: not recorded.
    fn complete(&self, record: &mut crate::types::TickRecord) {
        if self.paced_wait {
            record.command_latency_ns = None;
            record.round_trip_ns = None;
        }
    }

    /// The plant applies the last command too: send it and await its answer.
    fn finish(&mut self, stop: &AtomicBool) -> Result<(), RunError> {
        if let Some(req) = self.next.take() {
            self.transmit(req)?;
            self.answer(stop)?;
        }
        Ok(())
    }
}
