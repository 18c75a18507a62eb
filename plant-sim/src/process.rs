//! The plant process: integrates a model and serves the bus until asked to stop.
//!
//! - Real-time mode: the plant integrates on CLOCK_MONOTONIC with its own step and publishes a
//!   sample at every step instant (a timerfd armed at absolute instants). A command takes effect
//!   at the moment it arrives, as a drive would apply it: the controller's event wakes the plant
//!   (epoll over the iceoryx2 listener's descriptor and the timerfd), the plant integrates up to
//!   that instant with the old input and goes on with the new one, and stamps when it applied it.
//! - Lock-step mode: no wall clock. Each request holds its input over its interval, integrated
//!   with a fixed number of RK4 sub-steps, and is answered with the sample at the interval's end.
//!   The same config gives the same plant times, states, outputs and inputs to the bit.

use crate::bus::{self, BusError};
use crate::clock::{monotonic_ns, ns_to_timespec};
use crate::config::{PlantConfig, PlantMode};
use crate::integrate::{rk4_max_step, rk4_substeps};
use crate::model::Model;
use crate::sys;
use msgs::{ActuatorCommand, MAX_INPUTS, MAX_OUTPUTS, MAX_STATES, PlantSample, sample_flags};
use nalgebra::SVector;
use nix::errno::Errno;
use nix::sys::epoll::{Epoll, EpollCreateFlags, EpollEvent, EpollFlags};
use nix::sys::timerfd::{ClockId, Expiration, TimerFd, TimerFlags, TimerSetTimeFlags};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("{what}: {source}")]
    Os {
        what: &'static str,
        #[source]
        source: Errno,
    },
}

fn os(what: &'static str) -> impl FnOnce(Errno) -> PlantError {
    move |source| PlantError::Os { what, source }
}

/// What the plant did, reported when it stops.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct PlantStats {
    /// Samples published (real-time) or answered (lock-step).
    pub samples: u64,
    /// Real-time step instants passed without a sample because the plant woke late.
    pub missed_steps: u64,
    /// Commands applied.
    pub commands_applied: u64,
    /// Commands refused (wrong number of inputs, non-finite values).
    pub commands_rejected: u64,
    /// Commands that were clipped to the actuator limits.
    pub commands_saturated: u64,
    /// Plant time at the stop, in ns.
    pub plant_time_ns: u64,
}

/// Run the plant of `cfg` on instance `instance` until `stop` becomes true.
pub fn run(cfg: &PlantConfig, instance: &str, stop: &AtomicBool) -> Result<PlantStats, PlantError> {
    crate::with_model!(cfg.preset, |m| run_model(&m, cfg, instance, stop))
}

/// The integrated state and the input being held.
struct PlantState<const NX: usize, const NU: usize> {
    t_ns: u64,
    x: SVector<f64, NX>,
    u: SVector<f64, NU>,
    saturated: bool,
    /// (sequence, CLOCK_MONOTONIC stamp) of the last applied command.
    last_cmd: Option<(u64, u64)>,
    seq: u64,
    stats: PlantStats,
}

impl<const NX: usize, const NU: usize> PlantState<NX, NU> {
    fn new(x0: &[f64]) -> Self {
        Self {
            t_ns: 0,
            x: SVector::from_iterator(x0.iter().copied()),
            u: SVector::zeros(),
            saturated: false,
            last_cmd: None,
            seq: 0,
            stats: PlantStats::default(),
        }
    }

    /// Take a command's inputs, clipped to the model's limits, from now on.
    fn apply<const NY: usize, M: Model<NX, NU, NY>>(
        &mut self,
        model: &M,
        cmd: &ActuatorCommand,
        stamp_mono_ns: u64,
    ) {
        let inputs = &cmd.inputs[..NU];
        if cmd.n_inputs as usize != NU || inputs.iter().any(|v| !v.is_finite()) {
            self.stats.commands_rejected += 1;
            return;
        }
        let bounds = model.input_bounds();
        let mut saturated = false;
        for i in 0..NU {
            let b = bounds[i];
            let v = inputs[i];
            saturated |= v.abs() > b;
            self.u[i] = v.clamp(-b, b);
        }
        self.saturated = saturated;
        self.stats.commands_saturated += u64::from(saturated);
        self.stats.commands_applied += 1;
        self.last_cmd = Some((cmd.seq, stamp_mono_ns));
    }

    fn sample<const NY: usize, M: Model<NX, NU, NY>>(
        &mut self,
        model: &M,
        stamp_mono_ns: u64,
        extra_flags: u32,
    ) -> PlantSample {
        const { assert!(NX <= MAX_STATES && NU <= MAX_INPUTS && NY <= MAX_OUTPUTS) };
        let y = model.output(&self.x);
        let mut s = PlantSample {
            seq: self.seq,
            plant_time_ns: self.t_ns,
            stamp_mono_ns,
            last_cmd_seq: 0,
            last_cmd_applied_mono_ns: 0,
            outputs: [0.0; MAX_OUTPUTS],
            true_state: [0.0; MAX_STATES],
            applied_inputs: [0.0; MAX_INPUTS],
            contact_force_n: 0.0,
            n_outputs: NY as u32,
            n_states: NX as u32,
            n_inputs: NU as u32,
            flags: sample_flags::TRUE_STATE_VALID | extra_flags,
        };
        s.outputs[..NY].copy_from_slice(y.as_slice());
        s.true_state[..NX].copy_from_slice(self.x.as_slice());
        s.applied_inputs[..NU].copy_from_slice(self.u.as_slice());
        if let Some(f) = model.contact_force_n(&self.x) {
            s.contact_force_n = f;
            s.flags |= sample_flags::CONTACT_FORCE_VALID;
        }
        if let Some((seq, stamp)) = self.last_cmd {
            s.last_cmd_seq = seq;
            s.last_cmd_applied_mono_ns = stamp;
            s.flags |= sample_flags::COMMAND_APPLIED;
        }
        if self.saturated {
            s.flags |= sample_flags::SATURATED;
        }
        self.seq += 1;
        self.stats.samples += 1;
        s
    }
}

fn run_model<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    cfg: &PlantConfig,
    instance: &str,
    stop: &AtomicBool,
) -> Result<PlantStats, PlantError> {
    let state = PlantState::<NX, NU>::new(&cfg.x0);
    match cfg.mode {
        PlantMode::Realtime { step } => realtime(model, state, step, instance, stop),
        PlantMode::Lockstep { substeps } => lockstep(model, state, substeps, instance, stop),
    }
}

/// How often a blocked plant looks at its stop flag.
const STOP_POLL: Duration = Duration::from_millis(100);

fn lockstep<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    mut st: PlantState<NX, NU>,
    substeps: u32,
    instance: &str,
    stop: &AtomicBool,
) -> Result<PlantStats, PlantError> {
    let node = bus::node(instance, "plant")?;
    let step = bus::step_service(&node, instance)?;
    let req_event = bus::event_service(&node, instance, msgs::TOPIC_STEP_REQUEST_EVENT)?;
    let resp_event = bus::event_service(&node, instance, msgs::TOPIC_STEP_RESPONSE_EVENT)?;
    let server = step
        .server_builder()
        .create()
        .map_err(bus::port_error("step server"))?;
    let listener = req_event
        .listener_builder()
        .create()
        .map_err(bus::port_error("listener"))?;
    let notifier = resp_event
        .notifier_builder()
        .create()
        .map_err(bus::port_error("notifier"))?;
    tracing::info!(instance, substeps, "lock-step plant ready");

    while !stop.load(Ordering::Relaxed) {
        bus::wait_events(&listener, STOP_POLL, "wait for step requests")?;
        let mut answered = false;
        while let Some(active) = server
            .receive()
            .map_err(bus::port_error("receive request"))?
        {
            let req = *active.payload();
            let stamp = monotonic_ns();
            st.apply(model, &req.command, stamp);
            let t0_s = st.t_ns as f64 * 1e-9;
            st.x = rk4_substeps(
                model,
                t0_s,
                &st.x,
                &st.u,
                req.interval_ns as f64 * 1e-9,
                substeps,
            );
            st.t_ns += req.interval_ns;
            let sample = st.sample(model, monotonic_ns(), sample_flags::LOCKSTEP);
            active
                .send_copy(sample)
                .map_err(bus::port_error("send response"))?;
            answered = true;
        }
        if answered {
            notifier
                .notify()
                .map_err(bus::port_error("notify response"))?;
        }
    }
    st.stats.plant_time_ns = st.t_ns;
    Ok(st.stats)
}

const TOKEN_TIMER: u64 = 0;
const TOKEN_COMMAND: u64 = 1;

fn realtime<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    mut st: PlantState<NX, NU>,
    step: Duration,
    instance: &str,
    stop: &AtomicBool,
) -> Result<PlantStats, PlantError> {
    let node = bus::node(instance, "plant")?;
    let samples = bus::sample_service(&node, instance)?;
    let commands = bus::command_service(&node, instance)?;
    let cmd_event = bus::event_service(&node, instance, msgs::TOPIC_COMMAND_EVENT)?;
    let publisher = samples
        .publisher_builder()
        .create()
        .map_err(bus::port_error("publisher"))?;
    let subscriber = commands
        .subscriber_builder()
        .create()
        .map_err(bus::port_error("subscriber"))?;
    let listener = cmd_event
        .listener_builder()
        .create()
        .map_err(bus::port_error("listener"))?;

    let epoll = Epoll::new(EpollCreateFlags::EPOLL_CLOEXEC).map_err(os("epoll_create"))?;
    let timer = TimerFd::new(
        ClockId::CLOCK_MONOTONIC,
        TimerFlags::TFD_NONBLOCK | TimerFlags::TFD_CLOEXEC,
    )
    .map_err(os("timerfd_create"))?;
    epoll
        .add(&timer, EpollEvent::new(EpollFlags::EPOLLIN, TOKEN_TIMER))
        .map_err(os("epoll_ctl(timerfd)"))?;
    let listener_fd = sys::borrow_fd(&listener);
    epoll
        .add(
            listener_fd,
            EpollEvent::new(EpollFlags::EPOLLIN, TOKEN_COMMAND),
        )
        .map_err(os("epoll_ctl(listener)"))?;

    let slack = crate::clock::minimise_timer_slack();
    let step_ns = u64::try_from(step.as_nanos()).unwrap_or(u64::MAX).max(1);
    let step_s = step.as_secs_f64();
    let origin = monotonic_ns();
    // Sample 0 at plant time 0: the bus is up when the controller sees it.
    let s0 = st.sample(model, origin, 0);
    publisher
        .send_copy(s0)
        .map_err(bus::port_error("publish sample"))?;
    let mut next_grid: u64 = 1;
    tracing::info!(instance, step = ?step, timer_slack_1ns = slack, "real-time plant ready");

    let mut events = [EpollEvent::empty(); 4];
    while !stop.load(Ordering::Relaxed) {
        timer
            .set(
                Expiration::OneShot(ns_to_timespec(origin + next_grid * step_ns)),
                TimerSetTimeFlags::TFD_TIMER_ABSTIME,
            )
            .map_err(os("timerfd_settime"))?;
        let n = match epoll.wait(&mut events, STOP_POLL.as_millis() as u16) {
            Ok(n) => n,
            Err(Errno::EINTR) => continue,
            Err(e) => {
                return Err(PlantError::Os {
                    what: "epoll_wait",
                    source: e,
                });
            }
        };
        let mut command_ready = false;
        for ev in &events[..n] {
            match ev.data() {
                TOKEN_TIMER => {
                    // Non-blocking read of the expiration count; the grid is recomputed from
                    // the clock below, so the count itself is not needed.
                    let _ = timer.wait();
                }
                _ => command_ready = true,
            }
        }

        // Publish every step instant that has passed (only the newest, counting skipped ones).
        let now = monotonic_ns();
        let due = (now.saturating_sub(origin)) / step_ns;
        if due >= next_grid {
            st.stats.missed_steps += due - next_grid;
            let t_grid = due * step_ns;
            advance(model, &mut st, t_grid, step_s);
            let s = st.sample(model, origin + t_grid, 0);
            publisher
                .send_copy(s)
                .map_err(bus::port_error("publish sample"))?;
            next_grid = due + 1;
        }

        if command_ready {
            listener
                .try_wait(|_| {})
                .map_err(bus::port_error("drain command events"))?;
            let mut newest = None;
            while let Some(c) = subscriber
                .receive()
                .map_err(bus::port_error("receive command"))?
            {
                newest = Some(*c);
            }
            if let Some(cmd) = newest {
                // Hold the old input up to the arrival, then the new one from here on.
                let applied = monotonic_ns();
                advance(model, &mut st, applied - origin, step_s);
                st.apply(model, &cmd, applied);
            }
        }
    }
    st.stats.plant_time_ns = st.t_ns;
    Ok(st.stats)
}

/// Integrate from the plant's time up to `t_ns` with steps no longer than `max_step_s`. Before
/// the first command the plant stands still, as a drive that is not yet enabled holds its brakes
/// (a vertical arm would otherwise fall while the controller connects).
fn advance<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    st: &mut PlantState<NX, NU>,
    t_ns: u64,
    max_step_s: f64,
) {
    if t_ns <= st.t_ns {
        return;
    }
    if st.last_cmd.is_none() {
        st.t_ns = t_ns;
        return;
    }
    let dt_s = (t_ns - st.t_ns) as f64 * 1e-9;
    st.x = rk4_max_step(model, st.t_ns as f64 * 1e-9, &st.x, &st.u, dt_s, max_step_s);
    st.t_ns = t_ns;
}
