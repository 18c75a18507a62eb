//! The plant's step loops on the bus, written once over a pluggable source ([`Source`] in real
//! time: the simulated model or the hardware backend; [`Stepper`] in lock-step: the simulated
//! model).
//!
//! - Real time ([`realtime`]): the plant samples at the controller's sampling instants. Every
//!   command carries the controller's next sampling instant (`sample_at_mono_ns`; a `SYNC`
//!   command before the first tick carries the first): the plant arms a timerfd at that
//!   absolute CLOCK_MONOTONIC instant, integrates exactly to it (a split step, the input held
//!   since the last command) and publishes that sample at once, stamped with the instant. Until
//!   the next command says otherwise the grid goes on `period_ns` apart (a controller that
//!   skipped ticks finds its samples on its grid). A command takes effect at the moment it
//!   arrives, as a drive would apply it: the controller's event wakes the plant (epoll over the
//!   iceoryx2 listener's descriptor and the timerfd), the source is told of the newest waiting
//!   command with the instant it was taken, and stamps when it applied it. Before any
//!   controller gave a grid the plant publishes on its own `step` grid (origin at its start), so
//!   it can be watched alone; a source that needs its own steps all along (the hardware link's
//!   cycle) keeps them besides the sampling instants. The watchdog looks only after the waiting
//!   commands were taken. A source whose sample of an instant completes later (the hardware:
//!   the drive latches at the instant and its answer comes over the link) is told each next
//!   instant as soon as it is known ([`Source::schedule`]: the hardware sends its SYNC ahead),
//!   gives the loop a descriptor to wait on besides ([`Source::fd`]: its socket), and hands the
//!   completed sample over when that is readable ([`Source::readable`]), published `ON_GRID`
//!   as `sample`'s. The simulated source has none of these (their defaults).
//! - Lock-step ([`lockstep`]): no wall clock. Each request is answered with the source's sample
//!   at the end of its interval.
//!
//! Every port, the epoll set, the timer and the event buffer are made before the first step;
//! inside the loops only the bus, the clock, epoll and the timerfd are called (and the source:
//! a hardware backend's socket), and an error's context is a [`Port`] or a `&'static str`
//! (nothing is built unless it fails).

use crate::drive::PlantStats;
use crate::error::{PlantError, os};
use bus::Port;
use bus::clock::{monotonic_ns, ns_to_timespec};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::service::port_factory::server::ServerCreateError;
use msgs::{ActuatorCommand, PlantSample, StepRequest, TrueStateBatch};
use nix::errno::Errno;
use nix::sys::epoll::{Epoll, EpollCreateFlags, EpollEvent, EpollFlags};
use nix::sys::timerfd::{ClockId, Expiration, TimerFd, TimerFlags, TimerSetTimeFlags};
use std::os::fd::BorrowedFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How often a blocked plant looks at its stop flag.
pub(crate) const STOP_POLL: Duration = Duration::from_millis(100);

/// A step instant of the real-time grid that has come.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct GridStep {
    /// Its index on the grid (0 is the plant's start).
    pub(crate) k: u64,
    /// Step instants passed since the last one without a sample (the plant woke late).
    pub(crate) missed: u64,
    /// Its plant time, ns.
    pub(crate) plant_ns: u64,
    /// Its CLOCK_MONOTONIC instant, ns (the sample's stamp).
    pub(crate) mono_ns: u64,
}

/// The moment a command was taken from the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Arrival {
    /// CLOCK_MONOTONIC, ns.
    pub(crate) mono_ns: u64,
    /// Plant time, ns.
    pub(crate) plant_ns: u64,
}

/// A sampling instant of the controller's grid that has come.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct SampleAt {
    /// Its plant time, ns.
    pub(crate) plant_ns: u64,
    /// Its CLOCK_MONOTONIC instant, ns (the sample's stamp).
    pub(crate) mono_ns: u64,
}

/// What the real-time loop drives: called from the loop, a source does not allocate, block or
/// log per call (but for the rare event: a stop, a fault).
pub(crate) trait Source {
    /// The loop's log line once the bus is up.
    const READY: &'static str;
    /// The source keeps its own `step` grid besides the controller's sampling instants (the
    /// hardware link's cycle); otherwise its steps stop once a controller gave the grid.
    const STEPS_WITH_GRID: bool;
    /// The sample at plant time 0, stamped `mono_ns`, published before the first step.
    fn first_sample(&mut self, mono_ns: u64) -> PlantSample;
    /// One of the plant's own steps has come. `free_running`: no controller has given a
    /// sampling grid yet, and the source's sample of the step (if it has one) is published.
    fn step(&mut self, at: GridStep, free_running: bool)
    -> Result<Option<PlantSample>, PlantError>;
    /// A sampling instant of the controller's grid has come: the source's sample of exactly
    /// that instant, stamped `at.mono_ns`, if it has one.
    fn sample(&mut self, at: SampleAt) -> Result<Option<PlantSample>, PlantError>;
    /// The newest waiting command, taken at `at`.
    fn command(&mut self, cmd: &ActuatorCommand, at: Arrival) -> Result<(), PlantError>;
    /// A command was applied and the next sampling instant is known: the input is held to it
    /// (the next command answers the next sample), so a simulated source may integrate ahead
    /// to `at` now, leaving one step for the instant itself. Default: nothing.
    fn ahead(&mut self, _at: SampleAt) {}
    /// The command watchdog's look, after the waiting commands were taken.
    fn watchdog(&mut self, now_ns: u64);
    /// At the loop's end: the controller's sampling instants passed without a sample because
    /// the plant woke a period or more late.
    fn missed_samples(&mut self, n: u64);
    /// The next sampling instant is known (a command gave it, or the grid moved on past the
    /// instant sampled); called once per instant, ahead of it. A source that has to prepare
    /// its sample does it here (the hardware sends the drive its SYNC).
    fn schedule(&mut self, _next: SampleAt) -> Result<(), PlantError> {
        Ok(())
    }
    /// A descriptor for the loop to wait on besides the timer and the commands (the hardware
    /// link's socket); when it is readable, [`Self::readable`] is called. Asked once, before
    /// the first step.
    fn fd(&self) -> Option<BorrowedFd<'_>> {
        None
    }
    /// The source's descriptor is readable: a sample of a sampling instant that has completed
    /// since (stamped with that instant, published `ON_GRID`), if one has. Drains what is
    /// readable (the descriptor is waited on level-triggered).
    fn readable(&mut self) -> Result<Option<PlantSample>, PlantError> {
        Ok(None)
    }
    /// The source records its true state between the samples (`[plant] true_state_every`):
    /// the loop makes the true-state publisher. Asked once, before the first step.
    fn records_truth(&self) -> bool {
        false
    }
    /// The true-state points recorded since the last call, published by the loop after each
    /// pass (no allocation: a fixed-size batch).
    fn truth(&mut self) -> Option<TrueStateBatch> {
        None
    }
}

/// The controller's sampling grid, as its commands give it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct SampleGrid {
    /// The next sampling instant, CLOCK_MONOTONIC ns.
    pub(crate) next_ns: u64,
    /// The grid's spacing after it (the last command's period), ns.
    pub(crate) period_ns: u64,
    /// The last instant sampled (0: none yet).
    pub(crate) last_ns: u64,
}

impl SampleGrid {
    /// A command's grid: its sampling instant, unless it is one already sampled (a duplicate,
    /// a late command of the same tick).
    pub(crate) fn update(grid: &mut Option<Self>, cmd: &ActuatorCommand) {
        if cmd.sample_at_mono_ns == 0 {
            return;
        }
        let last_ns = grid.map_or(0, |g| g.last_ns);
        if cmd.sample_at_mono_ns <= last_ns {
            return;
        }
        *grid = Some(Self {
            next_ns: cmd.sample_at_mono_ns,
            period_ns: cmd.period_ns.max(1),
            last_ns,
        });
    }

    /// The instant to sample now (`now_ns` or before), if one has come: the newest that has,
    /// the ones skipped before it counted in `missed`. The grid moves on past it.
    pub(crate) fn due(&mut self, now_ns: u64, missed: &mut u64) -> Option<u64> {
        if self.next_ns > now_ns {
            return None;
        }
        let behind = (now_ns - self.next_ns) / self.period_ns;
        *missed += behind;
        let at = self.next_ns + behind * self.period_ns;
        self.last_ns = at;
        self.next_ns = at + self.period_ns;
        Some(at)
    }
}

/// A lock-step plant: each request held over its interval, answered with the sample at its end.
/// The bus's lock-step loop serves one, and the in-process plant is one (batch runs and design
/// checks, without the bus): the same config gives the same samples.
pub trait Stepper: Send {
    fn step(&mut self, req: &StepRequest) -> PlantSample;
    fn stats(&self) -> PlantStats;
    /// As [`Source::records_truth`].
    fn records_truth(&self) -> bool {
        false
    }
    /// As [`Source::truth`]: published by the lock-step loop before each step's answer.
    fn truth(&mut self) -> Option<TrueStateBatch> {
        None
    }
}

/// The true-state publisher of a source that records it (the service made only then).
fn truth_publisher(
    node: &bus::BusNode,
    instance: &str,
    records: bool,
) -> Result<Option<bus::TruthPublisher>, PlantError> {
    if !records {
        return Ok(None);
    }
    let service = bus::truth_service(node, instance)?;
    Ok(Some(
        service
            .publisher_builder()
            .create()
            .map_err(bus::create_failed(Port::TruthPublisher))?,
    ))
}

/// Publish what the source recorded of its true state since the last pass.
fn publish_truth(
    publisher: &Option<bus::TruthPublisher>,
    batch: Option<TrueStateBatch>,
) -> Result<(), PlantError> {
    if let (Some(p), Some(b)) = (publisher, batch) {
        bus::publish(p, b, Port::TruthPublisher)?;
    }
    Ok(())
}

const TOKEN_TIMER: u64 = 0;
const TOKEN_COMMAND: u64 = 1;
const TOKEN_SOURCE: u64 = 2;

/// How long a plant waits for a previous plant of its instance to stop (a relaunch after a
/// crash of the daemon: the old plant got its parent-death signal and is stopping).
pub const PREVIOUS_PLANT_WAIT: Duration = Duration::from_secs(10);

/// Create a port that one plant of an instance may hold (`taken`: the error says another one
/// holds it): while another plant holds it, wait for it to go (up to
/// [`PREVIOUS_PLANT_WAIT`], a message once), then give up naming the instance.
fn create_once_free<T, E>(
    instance: &str,
    port: Port,
    stop: &AtomicBool,
    taken: impl Fn(&E) -> bool,
    mut create: impl FnMut() -> Result<T, E>,
) -> Result<T, PlantError>
where
    E: bus::error::CreateFailure,
{
    let since = std::time::Instant::now();
    let mut told = false;
    loop {
        match create() {
            Ok(p) => return Ok(p),
            Err(e) if taken(&e) && stop.load(Ordering::Relaxed) => {
                return Err(PlantError::StoppedWaiting {
                    instance: instance.to_string(),
                    port,
                });
            }
            Err(e) if taken(&e) => {
                if since.elapsed() >= PREVIOUS_PLANT_WAIT {
                    return Err(PlantError::InstanceInUse {
                        instance: instance.to_string(),
                        port,
                        holders: bus::holders(&bus::domain::other_processes(instance)),
                        waited_s: PREVIOUS_PLANT_WAIT.as_secs(),
                    });
                }
                if !told {
                    tracing::warn!(
                        instance,
                        "a previous plant of this instance holds the {port}: waiting up to {} s for it to stop",
                        PREVIOUS_PLANT_WAIT.as_secs()
                    );
                    told = true;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => return Err(bus::create_failed(port)(e).into()),
        }
    }
}

/// Serve the bus in real time from `source`, with a step of `step`, until `stop`.
pub(crate) fn realtime<S: Source>(
    source: &mut S,
    step: Duration,
    instance: &str,
    stop: &AtomicBool,
) -> Result<(), PlantError> {
    let node = bus::node(instance, "plant")?;
    let samples = bus::sample_service(&node, instance)?;
    let commands = bus::command_service(&node, instance)?;
    let cmd_event = bus::event_service(&node, instance, msgs::TOPIC_COMMAND_EVENT)?;
    let publisher = create_once_free(
        instance,
        Port::SamplePublisher,
        stop,
        |e| matches!(e, PublisherCreateError::ExceedsMaxSupportedPublishers),
        || samples.publisher_builder().create(),
    )?;
    let subscriber = commands
        .subscriber_builder()
        .create()
        .map_err(bus::create_failed(Port::CommandSubscriber))?;
    let listener = cmd_event
        .listener_builder()
        .create()
        .map_err(bus::create_failed(Port::CommandListener))?;
    let truth = truth_publisher(&node, instance, source.records_truth())?;

    let epoll = Epoll::new(EpollCreateFlags::EPOLL_CLOEXEC).map_err(os("epoll_create"))?;
    let timer = TimerFd::new(
        ClockId::CLOCK_MONOTONIC,
        TimerFlags::TFD_NONBLOCK | TimerFlags::TFD_CLOEXEC,
    )
    .map_err(os("timerfd_create"))?;
    epoll
        .add(&timer, EpollEvent::new(EpollFlags::EPOLLIN, TOKEN_TIMER))
        .map_err(os("epoll_ctl(timerfd)"))?;
    epoll
        .add(
            bus::sys::borrow_fd(&listener),
            EpollEvent::new(EpollFlags::EPOLLIN, TOKEN_COMMAND),
        )
        .map_err(os("epoll_ctl(listener)"))?;
    if let Some(fd) = source.fd() {
        epoll
            .add(fd, EpollEvent::new(EpollFlags::EPOLLIN, TOKEN_SOURCE))
            .map_err(os("epoll_ctl(source)"))?;
    }

    let slack = bus::clock::minimise_timer_slack();
    let step_ns = u64::try_from(step.as_nanos()).unwrap_or(u64::MAX).max(1);
    let origin = monotonic_ns();
    // Sample 0 at plant time 0: the bus is up when the controller sees it.
    let mut first = source.first_sample(origin);
    first.flags |= msgs::sample_flags::FREE_RUNNING;
    bus::publish(&publisher, first, Port::SamplePublisher)?;
    let mut next_step: u64 = 1;
    let mut grid: Option<SampleGrid> = None;
    let mut missed_samples: u64 = 0;
    // The sampling instant last given to `Source::schedule` (0: none).
    let mut scheduled_ns: u64 = 0;
    tracing::info!(instance, step = ?step, timer_slack_1ns = slack, "{}", S::READY);

    let mut events = [EpollEvent::empty(); 4];
    // A test's marks around the steps (`bus::probe`; nothing without one).
    bus::probe::first();
    while !stop.load(Ordering::Relaxed) {
        // The next instant to wake at: the controller's next sampling instant, and the plant's
        // own next step while it keeps them.
        let own_steps = grid.is_none() || S::STEPS_WITH_GRID;
        let step_at = origin + next_step * step_ns;
        let wake_at = match grid {
            Some(g) if own_steps => g.next_ns.min(step_at),
            Some(g) => g.next_ns,
            None => step_at,
        };
        timer
            .set(
                Expiration::OneShot(ns_to_timespec(wake_at)),
                TimerSetTimeFlags::TFD_TIMER_ABSTIME,
            )
            .map_err(os("timerfd_settime"))?;
        let n = match epoll.wait(&mut events, STOP_POLL.as_millis() as u16) {
            Ok(n) => n,
            Err(Errno::EINTR) => continue,
            Err(e) => {
                return Err(PlantError::Os {
                    what: "epoll_wait",
                    error: e,
                });
            }
        };
        let (mut command_ready, mut source_ready) = (false, false);
        for ev in &events[..n] {
            match ev.data() {
                TOKEN_TIMER => {
                    // Non-blocking read of the expiration count; the instants are recomputed
                    // from the clock below, so the count itself is not needed.
                    let _ = timer.wait();
                }
                TOKEN_SOURCE => source_ready = true,
                _ => command_ready = true,
            }
        }

        let mut newest = None;
        if command_ready {
            listener
                .try_wait(|_| {})
                .map_err(bus::wait_failed(Port::CommandListener))?;
            while let Some(c) = subscriber
                .receive()
                .map_err(bus::receive_failed(Port::CommandSubscriber))?
            {
                newest = Some(*c);
            }
        }
        let now = monotonic_ns();

        // The controller's sampling instant, if it has come: integrated to exactly it (the
        // input held since the last command) and published at once. First on the grid known
        // before the newest command (a plant woken late by both finds its instant passed),
        // then on the command's (a late command's instant may have passed too); both before
        // the command is applied.
        for update in [false, true] {
            if update && let Some(cmd) = &newest {
                SampleGrid::update(&mut grid, cmd);
            }
            if let Some(g) = grid.as_mut()
                && let Some(at_ns) = g.due(now, &mut missed_samples)
                && let Some(mut s) = source.sample(SampleAt {
                    plant_ns: at_ns - origin,
                    mono_ns: at_ns,
                })?
            {
                s.flags |= msgs::sample_flags::ON_GRID;
                bus::publish(&publisher, s, Port::SamplePublisher)?;
            }
        }
        // A sample of an instant completed later (the drive's answer to its SYNC).
        if source_ready && let Some(mut s) = source.readable()? {
            s.flags |= msgs::sample_flags::ON_GRID;
            bus::publish(&publisher, s, Port::SamplePublisher)?;
        }
        // The next instant, once, as soon as it is known.
        if let Some(g) = grid
            && g.next_ns != scheduled_ns
        {
            scheduled_ns = g.next_ns;
            source.schedule(SampleAt {
                plant_ns: g.next_ns.saturating_sub(origin),
                mono_ns: g.next_ns,
            })?;
        }

        // The plant's own step (the newest that has passed, counting the skipped ones).
        let due = now.saturating_sub(origin) / step_ns;
        if due >= next_step {
            if own_steps {
                let at = GridStep {
                    k: due,
                    missed: due - next_step,
                    plant_ns: due * step_ns,
                    mono_ns: origin + due * step_ns,
                };
                let free_running = grid.is_none();
                if let Some(mut s) = source.step(at, free_running)? {
                    if free_running {
                        s.flags |= msgs::sample_flags::FREE_RUNNING;
                    }
                    bus::publish(&publisher, s, Port::SamplePublisher)?;
                }
            }
            next_step = due + 1;
        }

        if let Some(cmd) = newest
            && cmd.flags & msgs::command_flags::SYNC == 0
        {
            let at = Arrival {
                mono_ns: now,
                plant_ns: now - origin,
            };
            source.command(&cmd, at)?;
            // The input is known to the next sampling instant: integrate ahead to one step
            // before it, so the sample is published a step's integration after its instant
            // (not the whole interval's).
            if let Some(g) = grid
                && let Some(ahead) = g.next_ns.checked_sub(step_ns)
                && ahead > now
            {
                source.ahead(SampleAt {
                    plant_ns: ahead - origin,
                    mono_ns: ahead,
                });
            }
        }
        // The watchdog looks after the commands waiting have been taken: a plant that was
        // itself held up (SIGSTOP, a stall) finds the controller's newest command fresh.
        source.watchdog(monotonic_ns());
        // What the pass integrated of the true state, after its samples went out.
        publish_truth(&truth, source.truth())?;
    }
    bus::probe::last();
    source.missed_samples(missed_samples);
    Ok(())
}

/// Serve the bus in lock-step from `stepper` until `stop` (`substeps` for the log line).
pub(crate) fn lockstep<S: Stepper>(
    stepper: &mut S,
    substeps: u32,
    instance: &str,
    stop: &AtomicBool,
) -> Result<(), PlantError> {
    let node = bus::node(instance, "plant")?;
    let step = bus::step_service(&node, instance)?;
    let req_event = bus::event_service(&node, instance, msgs::TOPIC_STEP_REQUEST_EVENT)?;
    let resp_event = bus::event_service(&node, instance, msgs::TOPIC_STEP_RESPONSE_EVENT)?;
    let server = create_once_free(
        instance,
        Port::StepServer,
        stop,
        |e| matches!(e, ServerCreateError::ExceedsMaxSupportedServers),
        || step.server_builder().create(),
    )?;
    let listener = req_event
        .listener_builder()
        .create()
        .map_err(bus::create_failed(Port::StepRequestListener))?;
    let notifier = resp_event
        .notifier_builder()
        .create()
        .map_err(bus::create_failed(Port::StepResponseNotifier))?;
    let truth = truth_publisher(&node, instance, stepper.records_truth())?;
    tracing::info!(instance, substeps, "lock-step plant ready");

    bus::probe::first();
    while !stop.load(Ordering::Relaxed) {
        bus::wait(&listener, STOP_POLL, Port::StepRequestListener)?;
        let mut answered = false;
        while let Some(active) = server
            .receive()
            .map_err(bus::receive_failed(Port::StepServer))?
        {
            let sample = stepper.step(active.payload());
            // The interval's true state before its answer: the controller's collector has it
            // by the time the run's last answer arrives.
            publish_truth(&truth, stepper.truth())?;
            bus::respond(&active, sample, Port::StepServer)?;
            answered = true;
        }
        if answered {
            bus::notify(&notifier, Port::StepResponseNotifier)?;
        }
    }
    bus::probe::last();
    Ok(())
}
