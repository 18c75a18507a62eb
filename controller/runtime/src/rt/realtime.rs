//! The real-time exchange: the loop wakes at absolute CLOCK_MONOTONIC deadlines
//! (`clock_nanosleep(TIMER_ABSTIME)`), takes the sample of the deadline, and publishes the
//! command with the command event that wakes the plant. A late wake-up skips the missed ticks
//! and counts them; it never runs a burst of catch-up ticks.
//!
//! The deadlines are the sampling instants: before the first tick a `SYNC` command tells the
//! plant the first one, and every command carries the next (`sample_at_mono_ns`, the deadline
//! after the interval the tick planned, across period swaps). A plant whose samples say
//! `ON_GRID` samples exactly there and publishes at once; the tick waits for the sample stamped
//! with its deadline (polling the subscriber: spinning for [`SAMPLE_SPIN_NS`], then on the
//! clock every [`SAMPLE_POLL_NS`] so that a late plant gets the CPU; at most
//! [`sample_wait_ns`] past the deadline: then it takes the newest and the checks see how old
//! it is). A sample flagged `SUBSTITUTE` (the plant lost the instant's sample, e.g. a SYNC
//! answer lost on the link, and stands in with its newest measurement) is taken at once. Both
//! count as late samples. A plant without `ON_GRID` (its own grid) gives its newest sample at
//! once.

use crate::rt::driver::Exchange;
use crate::rt::error::{RunError, SetupError};
use crate::telemetry::Live;
use crate::tick::Ticker;
use crate::types::TickRecord;
use bus::Port;
use bus::clock::{monotonic_ns, sleep_spin_until_ns};
use bus::{BusNode, CommandService, EventService, SampleService, Svc};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use msgs::{ActuatorCommand, PlantSample};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How often the set-up looks for the plant's first sample.
const POLL: Duration = Duration::from_millis(1);

/// How long past its deadline a tick spins for its sample before it polls on the clock.
const SAMPLE_SPIN_NS: u64 = 200_000;
/// The poll's interval after that.
const SAMPLE_POLL_NS: u64 = 100_000;

/// How long past its deadline a tick waits for the sample stamped with it: `configured`
/// (at most half the interval to the next tick: a swap may have shortened it, an unequally
/// sampled table's intervals vary), by default a quarter of it (a plant that wakes later than that is late; the tick goes on with the newest
/// sample, which the freshness checks judge: better a command late by a fraction of the
/// period, computed from the sample of its instant, than one computed from a period-old one).
pub(crate) fn sample_wait_ns(period_ns: u64, configured: Option<u64>) -> u64 {
    match configured {
        Some(w) => w.min(period_ns / 2),
        None => period_ns / 4,
    }
}

/// The ports of the real-time loop and its clock.
pub(crate) struct Deadlines {
    // Dropped in this order: the ports, their services, the node.
    notifier: Notifier<Svc>,
    publisher: Publisher<Svc, ActuatorCommand, ()>,
    subscriber: Subscriber<Svc, PlantSample, ()>,
    _cmd_event: EventService,
    _commands: CommandService,
    _samples: SampleService,
    _node: BusNode,
    instance: String,
    bus_timeout: Duration,
    /// The publisher of the samples: another one is a restarted plant.
    source: Option<UniquePublisherId>,
    /// The next tick's deadline, ns: its sampling instant.
    deadline: u64,
    /// This tick's deadline (its sampling instant), ns, and the stamp of its sample.
    tick_ns: u64,
    sample_stamp_ns: u64,
    /// The plant samples at the deadlines (its last sample since the `SYNC` said `ON_GRID`).
    on_grid: bool,
    /// When the `SYNC` was sent: samples stamped before it say nothing of the grid.
    sync_ns: u64,
    /// Ticks whose sample stamped with the deadline had not come within the wait.
    late_samples: u64,
    /// Sleep to the deadline minus this, then spin on the clock to it (0: sleep to it).
    spin_ns: u64,
    /// The configured sample wait, ns (see [`sample_wait_ns`]).
    sample_wait_ns: Option<u64>,
    missed: u64,
    /// (wake-up, the interval planned from it) of the last tick.
    last_wake: Option<(u64, u64)>,
    /// This tick's wake-up, its latency and its period error.
    woke_ns: u64,
    wake_latency_ns: u64,
    period_error_ns: Option<u64>,
}

impl Deadlines {
    /// The node and the ports of instance `instance` (the first sample is awaited by
    /// [`Exchange::first_sample`]).
    /// With a `spin`, each wait sleeps to the deadline minus the spin, then spins on the clock.
    pub(crate) fn connect(
        instance: &str,
        bus_timeout: Duration,
        spin: Duration,
        sample_wait: Option<Duration>,
    ) -> Result<Self, SetupError> {
        let node = bus::node(instance, "controller")?;
        let samples = bus::sample_service(&node, instance)?;
        let commands = bus::command_service(&node, instance)?;
        let cmd_event = bus::event_service(&node, instance, msgs::TOPIC_COMMAND_EVENT)?;
        let subscriber = samples
            .subscriber_builder()
            .create()
            .map_err(bus::create_failed(Port::SampleSubscriber))?;
        let publisher = commands
            .publisher_builder()
            .create()
            .map_err(bus::create_failed(Port::CommandPublisher))?;
        let notifier = cmd_event
            .notifier_builder()
            .create()
            .map_err(bus::create_failed(Port::CommandNotifier))?;
        let slack = bus::clock::minimise_timer_slack();
        tracing::info!(timer_slack_1ns = slack, "real-time loop set up");
        Ok(Self {
            notifier,
            publisher,
            subscriber,
            _cmd_event: cmd_event,
            _commands: commands,
            _samples: samples,
            _node: node,
            instance: instance.to_string(),
            bus_timeout,
            source: None,
            deadline: 0,
            tick_ns: 0,
            sample_stamp_ns: 0,
            on_grid: false,
            sync_ns: 0,
            late_samples: 0,
            spin_ns: spin.as_nanos().min(u128::from(u64::MAX)) as u64,
            sample_wait_ns: sample_wait.map(|w| w.as_nanos().min(u128::from(u64::MAX)) as u64),
            missed: 0,
            last_wake: None,
            woke_ns: 0,
            wake_latency_ns: 0,
            period_error_ns: None,
        })
    }

    /// Connect the command publisher and notifier to the plant's subscriber and listener
    /// (set-up: iceoryx2 would make the connections at the first tick's send and notify
    /// otherwise, and connecting allocates). A failure here is met again, and reported, there.
    fn connect_to_plant(&self) {
        use iceoryx2::port::update_connections::UpdateConnections;
        let _ = self.publisher.update_connections();
        let _ = self.notifier.update_connections();
    }
}

impl Exchange for Deadlines {
    /// Wait for the bus: the plant publishes its first sample as soon as it is up.
    fn first_sample<const NX: usize, const NU: usize>(
        &mut self,
        _ticker: &mut Ticker<NX, NU>,
        stop: &AtomicBool,
    ) -> Result<Option<PlantSample>, SetupError> {
        let give_up = monotonic_ns() + self.bus_timeout.as_nanos() as u64;
        loop {
            if stop.load(Ordering::Relaxed) {
                return Err(SetupError::StoppedBeforeStart);
            }
            if let Some(s) = self
                .subscriber
                .receive()
                .map_err(bus::receive_failed(Port::SampleSubscriber))?
            {
                self.source = Some(s.header().publisher_id());
                // The plant's ports are up (it publishes after making them): connect to them
                // now, not at the first tick's send (connecting allocates).
                self.connect_to_plant();
                return Ok(Some(*s));
            }
            if monotonic_ns() > give_up {
                return Err(SetupError::PlantSilent {
                    what: "sample",
                    instance: self.instance.clone(),
                    timeout: self.bus_timeout,
                });
            }
            std::thread::sleep(POLL);
        }
    }

    /// The first tick is a period after the start: the plant is told (a `SYNC` command), and
    /// the first tick waits for the sample of its instant (a plant that cannot sample on the
    /// grid, without `ON_GRID`, is taken at once from its first sample after that).
    fn start(&mut self, started_ns: u64, period_ns: u64) -> Result<(), RunError> {
        self.deadline = started_ns + period_ns;
        self.on_grid = true;
        self.sync_ns = monotonic_ns();
        let sync = ActuatorCommand {
            stamp_mono_ns: self.sync_ns,
            period_ns,
            sample_at_mono_ns: self.deadline,
            flags: msgs::command_flags::SYNC,
            ..ActuatorCommand::default()
        };
        bus::publish(&self.publisher, sync, Port::CommandPublisher)?;
        bus::notify(&self.notifier, Port::CommandNotifier)?;
        Ok(())
    }

    /// Sleep until the deadline (with the spin, if any: to the deadline minus the spin, then on
    /// the clock), skip the ticks missed, take the sample of the deadline (every one received
    /// is observed; see the module).
    fn wait<const NX: usize, const NU: usize>(
        &mut self,
        ticker: &mut Ticker<NX, NU>,
        sample: &mut PlantSample,
        live: &Live,
        stop: &AtomicBool,
    ) -> Result<Option<u64>, RunError> {
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        let now = sleep_spin_until_ns(self.deadline, self.spin_ns);
        self.wake_latency_ns = (now - self.deadline.min(now)).max(1);
        self.period_error_ns = self
            .last_wake
            .map(|(prev, interval): (u64, u64)| (now - prev).abs_diff(interval).max(1));
        let mut period = ticker.next_interval_ns();
        if now >= self.deadline + period {
            if ticker.schedule().is_uniform() {
                let skipped = (now - self.deadline) / period;
                self.missed += skipped;
                self.deadline += skipped * period;
                let _ = ticker.skip(skipped);
            } else {
                // Unequal intervals: skip tick by tick, each by its own interval.
                while now >= self.deadline + period {
                    self.missed += 1;
                    self.deadline += period;
                    let _ = ticker.skip(1);
                    period = ticker.next_interval_ns();
                }
            }
            live.missed_deadlines.store(self.missed, Ordering::Relaxed);
        }
        // The sample of the deadline; older ones were overtaken (each one counted for
        // freshness). An on-grid plant publishes it at the deadline: poll for it.
        let tick_ns = self.deadline;
        let give_up = tick_ns + sample_wait_ns(period, self.sample_wait_ns);
        let spin_until = tick_ns + SAMPLE_SPIN_NS;
        let (mut substitute, mut without_grid) = (false, false);
        loop {
            while let Some(s) = self
                .subscriber
                .receive()
                .map_err(bus::receive_failed(Port::SampleSubscriber))?
            {
                let from = Some(s.header().publisher_id());
                let restarted = from != self.source;
                ticker.observe_from(&s, restarted);
                self.source = from;
                if s.stamp_mono_ns >= self.sync_ns {
                    if s.flags & msgs::sample_flags::SUBSTITUTE != 0 {
                        // The plant lost an instant's sample and stands in for it: take it.
                        substitute = true;
                    } else if s.flags & msgs::sample_flags::FREE_RUNNING != 0 {
                        // A plant without the grid: the one the SYNC went to has not read it
                        // yet (its instant's sample is still to come: wait on), a restarted
                        // one has none before this tick's command (take its newest).
                        without_grid |= restarted;
                    } else {
                        self.on_grid = s.flags & msgs::sample_flags::ON_GRID != 0;
                    }
                }
                *sample = *s;
            }
            if !self.on_grid || without_grid || sample.stamp_mono_ns >= tick_ns {
                break;
            }
            let now = monotonic_ns();
            if substitute || now >= give_up {
                self.late_samples += 1;
                break;
            }
            // Spin first (the sample is due within microseconds of the instant), then poll
            // on the clock, leaving the CPU to a plant that is late.
            if now < spin_until {
                core::hint::spin_loop();
            } else {
                bus::clock::sleep_until_ns((now + SAMPLE_POLL_NS).min(give_up));
            }
        }
        self.tick_ns = tick_ns;
        self.sample_stamp_ns = sample.stamp_mono_ns;
        self.woke_ns = now;
        // The tick's compute time counts from here: its sample in hand.
        Ok(Some(monotonic_ns()))
    }

    /// Publish the command and raise the event that wakes the plant; the next deadline is
    /// `interval_ns` after this one.
    fn send(&mut self, mut cmd: ActuatorCommand, interval_ns: u64) -> Result<(), RunError> {
        cmd.sample_at_mono_ns = self.deadline + interval_ns;
        bus::publish(&self.publisher, cmd, Port::CommandPublisher)?;
        bus::notify(&self.notifier, Port::CommandNotifier)?;
        self.last_wake = Some((self.woke_ns, interval_ns));
        self.deadline += interval_ns;
        Ok(())
    }

    fn complete(&self, record: &mut TickRecord) {
        record.row.tick_mono_ns = self.tick_ns;
        record.row.sample_stamp_mono_ns = self.sample_stamp_ns;
        record.wake_latency_ns = Some(self.wake_latency_ns);
        record.period_error_ns = self.period_error_ns;
    }

    fn missed_deadlines(&self) -> u64 {
        self.missed
    }

    fn late_samples(&self) -> u64 {
        self.late_samples
    }
}
