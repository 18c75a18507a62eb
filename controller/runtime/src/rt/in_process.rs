//! The in-process exchange: a lock-step plant in this process, driven without the bus (batch
//! runs and design checks). It holds each command over its interval of plant time and answers
//! the sample at the end, as the lock-step plant process does.

use crate::rt::driver::Exchange;
use crate::rt::error::{RunError, SetupError};
use crate::telemetry::Live;
use crate::tick::Ticker;
use bus::clock::monotonic_ns;
use msgs::{ActuatorCommand, PlantSample, StepRequest};
use std::sync::atomic::{AtomicBool, Ordering};

/// A lock-step plant in this process, driven without the bus: it holds `req.command` over
/// `req.interval_ns` of plant time and answers the sample at the end (the lock-step plant
/// process's semantics; the daemon hands in the plant process's stepper).
pub trait InProcessPlant {
    fn step(&mut self, req: &StepRequest) -> PlantSample;
}

/// The plant, and the last tick's command it has not applied yet.
pub(crate) struct InProcess<'p, P: InProcessPlant + ?Sized> {
    plant: &'p mut P,
    next: Option<StepRequest>,
}

impl<'p, P: InProcessPlant + ?Sized> InProcess<'p, P> {
    pub(crate) fn new(plant: &'p mut P) -> Self {
        Self { plant, next: None }
    }
}

impl<P: InProcessPlant + ?Sized> Exchange for InProcess<'_, P> {
    /// The initial sample (interval 0) under the hold input.
    fn first_sample<const NX: usize, const NU: usize>(
        &mut self,
        ticker: &mut Ticker<NX, NU>,
        _stop: &AtomicBool,
    ) -> Result<Option<PlantSample>, SetupError> {
        let first = ticker.initial_command(monotonic_ns());
        Ok(Some(self.plant.step(&StepRequest {
            command: first,
            interval_ns: 0,
            input_delay_ns: 0,
        })))
    }

    /// Step the plant over the last tick's command (none before the first tick).
    fn wait<const NX: usize, const NU: usize>(
        &mut self,
        _ticker: &mut Ticker<NX, NU>,
        sample: &mut PlantSample,
        _live: &Live,
        stop: &AtomicBool,
    ) -> Result<Option<u64>, RunError> {
        if let Some(req) = self.next.take() {
            *sample = self.plant.step(&req);
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        Ok(Some(monotonic_ns()))
    }

    /// The command is the plant's next step.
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
}
