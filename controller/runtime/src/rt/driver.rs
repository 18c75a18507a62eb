//! The loop, written once. Each tick: wait for it and take its sample, take the control plane's
//! requests and the swaps, tick, hand the command to the plant, record, and end when the run is
//! over. How the loop waits and exchanges with its plant is an [`Exchange`] (real-time deadlines
//! over the bus, lock-step requests over the bus, a plant in this process); [`drive`] is generic
//! over it, monomorphised, so the hot path has no dynamic dispatch, and allocates nothing.

use crate::rt::error::{LoopError, RunError, SetupError};
use crate::swap::{LoopLink, Swapper};
use crate::telemetry::{Live, RecordProducer};
use crate::tick::{Ticker, check_sizes};
use crate::types::TickRecord;
use bus::clock::monotonic_ns;
use msgs::{ActuatorCommand, PlantSample};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How the loop waits for its ticks and exchanges samples and commands with its plant. Its
/// ports and buffers are made before the first tick; per tick, only the bus and the clock.
pub(crate) trait Exchange {
    /// The plant's first sample, before the first tick (waiting for the plant up to the bus
    /// timeout). `None`: stopped while waiting for the answer of a plant that is up.
    fn first_sample<const NX: usize, const NU: usize>(
        &mut self,
        ticker: &mut Ticker<NX, NU>,
        stop: &AtomicBool,
    ) -> Result<Option<PlantSample>, SetupError>;

    /// The loop starts at `started_ns`, its first sample taken and checked.
    fn start(&mut self, _started_ns: u64, _period_ns: u64) -> Result<(), RunError> {
        Ok(())
    }

    /// Wait for the next tick and leave its sample in `sample`. The wake-up stamp (the tick's
    /// compute time counts from it), or `None`: stopped.
    fn wait<const NX: usize, const NU: usize>(
        &mut self,
        ticker: &mut Ticker<NX, NU>,
        sample: &mut PlantSample,
        live: &Live,
        stop: &AtomicBool,
    ) -> Result<Option<u64>, RunError>;

    /// Hand the tick's command to the plant, to hold for `interval_ns`.
    fn send(&mut self, cmd: ActuatorCommand, interval_ns: u64) -> Result<(), RunError>;

    /// The input delay of the schedule that computed the command just sent (called after each
    /// [`Exchange::send`]): a lock-step plant holds the previous input for it. Real time ignores
    /// it (the delay there is the one measured).
    fn set_input_delay(&mut self, _input_delay_ns: u64) {}

    /// Add what the exchange measured of the tick to its record.
    fn complete(&self, _record: &mut TickRecord) {}

    /// The run is over (not stopped): deliver the last command.
    fn finish(&mut self, _stop: &AtomicBool) -> Result<(), RunError> {
        Ok(())
    }

    /// Deadlines missed (ticks skipped because the loop woke a period or more late).
    fn missed_deadlines(&self) -> u64 {
        0
    }

    /// Ticks whose on-grid sample had not come within the sample wait.
    fn late_samples(&self) -> u64 {
        0
    }
}

/// Requests, swaps and the end condition, as the loop applies them.
pub(crate) struct Control {
    swapper: Swapper,
    link: Option<LoopLink>,
    /// After the motion, keep holding its final point until `stop`.
    stay: bool,
}

impl Control {
    pub(crate) fn new(swapper: Swapper, link: Option<LoopLink>, stay: bool) -> Self {
        Self {
            swapper,
            link,
            stay,
        }
    }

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

    /// Before the wait for a tick: a swap planned for it.
    fn apply_planned<const NX: usize, const NU: usize>(&mut self, ticker: &mut Ticker<NX, NU>) {
        self.swapper.apply_planned(ticker);
    }

    /// After a tick: is the run over?
    fn finished<const NX: usize, const NU: usize>(&self, ticker: &Ticker<NX, NU>) -> bool {
        self.swapper.stop_requested || (ticker.is_finished() && !self.stay)
    }
}

/// What a run of the loop leaves, besides the telemetry.
pub(crate) struct Ran<const NX: usize, const NU: usize> {
    pub ticker: Ticker<NX, NU>,
    pub missed_deadlines: u64,
    pub late_samples: u64,
    /// Stopped from outside before the schedule finished.
    pub interrupted: bool,
    pub wall_time: Duration,
}

/// Run the loop over `exchange` until the run is over or `stop`. `on_ready` is called once the
/// plant's first sample is in and its sizes checked, before the first tick.
pub(crate) fn drive<E: Exchange, const NX: usize, const NU: usize>(
    mut ticker: Ticker<NX, NU>,
    exchange: &mut E,
    records: &mut RecordProducer,
    control: &mut Control,
    stop: &AtomicBool,
    on_ready: impl FnOnce(),
) -> Result<Ran<NX, NU>, LoopError> {
    let Some(mut sample) = exchange.first_sample(&mut ticker, stop)? else {
        return Ok(Ran {
            interrupted: !ticker.is_finished(),
            ticker,
            missed_deadlines: 0,
            late_samples: 0,
            wall_time: Duration::ZERO,
        });
    };
    check_sizes::<NX, NU>(&sample, ticker.schedule().n_outputs()).map_err(SetupError::from)?;
    on_ready();

    let started = monotonic_ns();
    exchange.start(started, ticker.schedule().period_ns())?;
    let mut interrupted = false;
    // A test's marks around the ticks (`bus::probe`; nothing without one).
    bus::probe::first();
    let mut tick: u64 = 0;
    loop {
        // A swap planned for this tick applies before the wait: its skip and sample wait are the
        // new schedule's.
        control.apply_planned(&mut ticker);
        let Some(woke_ns) = exchange.wait(&mut ticker, &mut sample, records.live(), stop)? else {
            interrupted = !ticker.is_finished();
            break;
        };
        let interval = control.before_tick(&mut ticker, records.live());
        let cmd = ticker.tick(&sample, monotonic_ns());
        exchange.send(cmd, interval)?;
        exchange.set_input_delay(ticker.schedule().input_delay_ns());
        let mut r = *ticker.last_record();
        r.compute_ns = Some((monotonic_ns() - woke_ns).max(1));
        r.interval_ns = interval;
        r.motion_time_ns = ticker.schedule().time_ns(r.row.k);
        r.row.tick = tick;
        tick += 1;
        exchange.complete(&mut r);
        records
            .live()
            .k_final
            .store(ticker.k_final(), Ordering::Relaxed);
        records.push(r);
        if control.finished(&ticker) {
            exchange.finish(stop)?;
            break;
        }
    }
    bus::probe::last();
    Ok(Ran {
        ticker,
        missed_deadlines: exchange.missed_deadlines(),
        late_samples: exchange.late_samples(),
        interrupted,
        wall_time: Duration::from_nanos(monotonic_ns() - started),
    })
}
