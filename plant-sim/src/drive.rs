//! The drive state of a plant: the integrated state and the input held, the command handling
//! of a drive (duplicates, gaps, a restarted controller, `TRIP`, `RESET`, `DISABLED`, clipping
//! to the actuator limits), the command watchdog and the stops (category 0: zero torque;
//! category 1: the controlled stop, ending in the holding brakes), the noise and the sensors,
//! and the samples it gives. No bus: the sources of the step loops ([`crate::step_loop`]) and
//! the stub device drive it, in real time with the instants their loops read.

use crate::error::PlantError;
use crate::hw::HwStats;
use bus::clock::monotonic_ns;
use msgs::{
    ActuatorCommand, MAX_INPUTS, MAX_OUTPUTS, MAX_STATES, PlantSample, StepRequest, TRUTH_POINTS,
    TrueStateBatch, sample_flags,
};
use nalgebra::SVector;
use plant_model::config::{NoiseConfig, PlantConfig, SensorConfig};
use plant_model::integrate::{max_step_count, rk4_substeps_with};
use plant_model::model::Model;
use plant_model::noise::{self, CovarianceError, Gaussian};
use rand_chacha::ChaCha8Rng;

/// What the plant did, reported when it stops.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct PlantStats {
    /// Samples published (real-time) or answered (lock-step).
    pub samples: u64,
    /// Real-time step instants passed without a sample because the plant woke late.
    pub missed_steps: u64,
    /// Real time: the controller's sampling instants passed without a sample because the
    /// plant woke a period or more late.
    pub missed_samples: u64,
    /// Commands applied.
    pub commands_applied: u64,
    /// Real time: commands that arrived before the instant the simulated plant had integrated
    /// ahead to (the input held to the next sampling instant), applied from that instant.
    pub commands_early: u64,
    /// Commands refused (wrong number of inputs, non-finite values).
    pub commands_rejected: u64,
    /// Commands that were clipped to the actuator limits.
    pub commands_saturated: u64,
    /// Commands received twice (same or older sequence, not newer stamp).
    pub commands_duplicate: u64,
    /// Commands missing in the sequence.
    pub commands_gap: u64,
    /// A controller restarted (its sequence began again with newer stamps).
    pub controller_restarts: u64,
    /// Commands ignored while a trip was latched.
    pub commands_ignored_tripped: u64,
    /// Stops: category 0 (zero torque at once: a TRIP or non-finite command) and category 1
    /// (the command watchdog: decelerate, then zero torque).
    pub stops_category0: u64,
    pub stops_category1: u64,
    /// The watchdog's last detection: how long no fresh command had come, ns, and the period
    /// of the last command (0 if it never fired).
    pub watchdog_silence_ns: u64,
    pub watchdog_period_ns: u64,
    /// The silence at the watchdog's look before the one that fired (so the stop started at
    /// the first look after the limit: this is at most the limit).
    pub watchdog_previous_look_ns: u64,
    /// The largest actuator speed at the stop of the process (SI units): at rest after a
    /// controlled stop.
    pub final_actuator_speed: f64,
    /// Plant time at the stop, in ns.
    pub plant_time_ns: u64,
    /// A hardware plant: its link's counters and the stub device's report.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hardware: Option<HwStats>,
}

impl PlantStats {
    /// One line for a person: what was served, and each counter of trouble that is not 0, by
    /// its name (the whole record is `plant-sim run --json`'s, and a DEBUG line).
    pub fn brief(&self) -> String {
        let mut s = format!(
            "{} samples, {} commands applied, plant time {:.3} s",
            self.samples,
            self.commands_applied,
            self.plant_time_ns as f64 * 1e-9
        );
        let h = self.hardware.as_ref();
        let link = |f: fn(&HwStats) -> u64| h.map_or(0, f);
        let trouble = [
            ("missed steps", self.missed_steps),
            ("missed samples", self.missed_samples),
            ("commands early", self.commands_early),
            ("commands rejected", self.commands_rejected),
            ("commands saturated", self.commands_saturated),
            ("commands duplicate", self.commands_duplicate),
            ("commands missing", self.commands_gap),
            ("controller restarts", self.controller_restarts),
            (
                "commands ignored while tripped",
                self.commands_ignored_tripped,
            ),
            ("category 0 stops", self.stops_category0),
            ("category 1 stops (watchdog)", self.stops_category1),
            // A hardware plant's link.
            ("link faults", link(|h| h.link_faults)),
            ("drive faults", link(|h| h.drive_faults)),
            ("set-points clipped", link(|h| h.setpoints_clipped)),
            ("samples tripped", link(|h| h.samples_tripped)),
            ("sync answers missed", link(|h| h.sync_answers_missed)),
            ("sync substitutes", link(|h| h.sync_substitutes)),
            (
                "sync answers off the grid",
                link(|h| h.sync_answers_off_grid),
            ),
        ];
        for (name, n) in trouble.iter().filter(|(_, n)| *n > 0) {
            s.push_str(&format!(", {name} {n}"));
        }
        s
    }
}

/// The plant's noise sources and their generator.
pub(crate) struct NoiseState<const NX: usize, const NY: usize> {
    rng: ChaCha8Rng,
    system: Option<Gaussian<NX>>,
    measurement: Option<Gaussian<NY>>,
    /// `Sigma0`'s rows until the initial state is drawn (at the plant's set-up).
    x0_covariance: Option<Vec<Vec<f64>>>,
}

impl<const NX: usize, const NY: usize> NoiseState<NX, NY> {
    fn new(cfg: Option<&NoiseConfig>, n_nominal: usize) -> Result<Self, PlantError> {
        let bad = |e: CovarianceError| PlantError::Noise(e.to_string());
        let Some(n) = cfg else {
            return Ok(Self {
                rng: noise::rng(0),
                system: None,
                measurement: None,
                x0_covariance: None,
            });
        };
        Ok(Self {
            rng: noise::rng_stream(n.seed, n.stream),
            system: n
                .system_intensity
                .as_ref()
                .map(|r| Gaussian::from_rows(r, n_nominal))
                .transpose()
                .map_err(bad)?,
            measurement: n
                .measurement_covariance
                .as_ref()
                .map(|r| Gaussian::from_rows(r, NY))
                .transpose()
                .map_err(bad)?,
            x0_covariance: n.x0_covariance.clone(),
        })
    }

    /// The initial state, in the model's nominal states: `x0`, or with an initial covariance
    /// `Sigma0` the draw `x0 + L e` (the generator's first draw of the run).
    fn initial_state(&mut self, x0: &[f64]) -> Result<Vec<f64>, PlantError> {
        let mut x = x0.to_vec();
        if let Some(rows) = self.x0_covariance.take() {
            let g = Gaussian::<NX>::from_rows(&rows, x.len())
                .map_err(|e| PlantError::Noise(e.to_string()))?;
            let d = g.draw(&mut self.rng, 1.0);
            x.iter_mut().enumerate().for_each(|(i, v)| *v += d[i]);
        }
        Ok(x)
    }

    /// The system noise's increment over a step of `h_s`: covariance `Xi h`.
    fn add_system(&mut self, h_s: f64, x: &mut SVector<f64, NX>) {
        if let Some(g) = &self.system {
            *x += g.draw(&mut self.rng, h_s.sqrt());
        }
    }
}

/// The true state between the samples (`[plant] true_state_every`): a point at the end of the
/// first integration step that reaches each multiple of the resolution, gathered into the
/// batch the step loop publishes ([`PlantState::take_truth`]). Fixed-size: a full batch counts
/// the points it had no room for.
pub(crate) struct TruthRecorder {
    every_ns: u64,
    /// The next multiple of `every_ns` to record, plant time ns.
    next_ns: u64,
    batch: TrueStateBatch,
}

impl TruthRecorder {
    pub(crate) fn new(every_ns: u64) -> Self {
        // The state at plant time 0 is the initial one (the first sample's): the first point
        // is a resolution later.
        let every_ns = every_ns.max(1);
        Self {
            every_ns,
            next_ns: every_ns,
            batch: TrueStateBatch::default(),
        }
    }

    /// The state `x` at plant time `t_ns`, the end of an integration step.
    fn offer<const NX: usize>(&mut self, t_ns: u64, x: &SVector<f64, NX>) {
        if t_ns < self.next_ns {
            return;
        }
        let b = &mut self.batch;
        let i = b.n_points as usize;
        if i < TRUTH_POINTS {
            b.plant_time_ns[i] = t_ns;
            b.true_state[i][..NX].copy_from_slice(x.as_slice());
            b.n_points += 1;
            b.n_states = NX as u32;
        } else {
            b.dropped_points += 1;
        }
        // A step longer than the resolution records once.
        self.next_ns = self.multiple_after(t_ns);
    }

    /// The first multiple of the resolution strictly after `t_ns`.
    fn multiple_after(&self, t_ns: u64) -> u64 {
        (t_ns / self.every_ns + 1) * self.every_ns
    }

    /// The time stands still (the brakes hold): nothing is integrated, the next point is the
    /// first multiple after the standstill.
    fn skip_to(&mut self, t_ns: u64) {
        if t_ns >= self.next_ns {
            self.next_ns = self.multiple_after(t_ns);
        }
    }

    /// The batch gathered since the last one, if it has a point or a dropped one; the next
    /// batch starts empty with the next sequence number.
    fn take(&mut self) -> Option<TrueStateBatch> {
        let b = &mut self.batch;
        if b.n_points == 0 && b.dropped_points == 0 {
            return None;
        }
        let out = *b;
        let seq = b.seq + 1;
        *b = TrueStateBatch {
            seq,
            ..TrueStateBatch::default()
        };
        Some(out)
    }
}

/// The RK4 sub-step callback of an interval from `t0_ns` in steps of `h_s`: the system noise's
/// increment, then the point the recorder wants at the step's end.
fn after_substep<'a, const NX: usize, const NY: usize>(
    noise: &'a mut NoiseState<NX, NY>,
    truth: &'a mut Option<TruthRecorder>,
    t0_ns: u64,
    interval_ns: u64,
    substeps: u32,
) -> impl FnMut(f64, &mut SVector<f64, NX>) + 'a {
    let mut i: u64 = 0;
    move |h, x| {
        noise.add_system(h, x);
        i += 1;
        if let Some(rec) = truth.as_mut() {
            // The step's end on the integer grid of the interval (no rounding drift).
            let t_ns = t0_ns + interval_ns * i / u64::from(substeps.max(1));
            rec.offer(t_ns, x);
        }
    }
}

/// A latched drive fault: cleared only by a command flagged `RESET`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Fault<const NU: usize> {
    /// Stop category 0: zero torque from the fault on.
    ZeroTorque,
    /// Stop category 1: each actuator decelerated with its full bound against its velocity
    /// at the trip (`direction`), then zero torque once it reversed or came to rest.
    ControlledStop {
        direction: [f64; NU],
        stopped: [bool; NU],
    },
}

/// A velocity below this (SI units) counts as at rest for the controlled stop.
const REST_VELOCITY: f64 = 1e-3;

/// The integrated state and the input being held.
pub(crate) struct PlantState<const NX: usize, const NU: usize, const NY: usize> {
    pub(crate) fault: Option<Fault<NU>>,
    pub(crate) watchdog_periods: u32,
    /// Arrival stamp and period of the last fresh command (the watchdog's clock).
    pub(crate) last_arrival_ns: u64,
    /// The silence the watchdog saw at its last look.
    pub(crate) last_look_silence_ns: u64,
    pub(crate) last_period_ns: u64,
    /// (sequence, stamp) of the newest command seen, for duplicates and gaps.
    pub(crate) last_seen: Option<(u64, u64)>,
    pub(crate) t_ns: u64,
    pub(crate) x: SVector<f64, NX>,
    pub(crate) u: SVector<f64, NU>,
    pub(crate) saturated: bool,
    /// (sequence, CLOCK_MONOTONIC stamp) of the last applied command.
    pub(crate) last_cmd: Option<(u64, u64)>,
    /// The drive is not enabled: no command yet, or the last one was flagged `DISABLED`.
    pub(crate) brake: bool,
    pub(crate) seq: u64,
    pub(crate) stats: PlantStats,
    pub(crate) noise: NoiseState<NX, NY>,
    pub(crate) sensors: SensorConfig,
    /// Test fault injection: the plant time of the sample to carry a NaN output (once).
    pub(crate) inject_nan_at_ns: Option<u64>,
    /// The true state between the samples, where the config asks for it.
    pub(crate) truth: Option<TruthRecorder>,
}

impl<const NX: usize, const NU: usize, const NY: usize> PlantState<NX, NU, NY> {
    pub(crate) fn new<M: Model<NX, NU, NY>>(
        model: &M,
        cfg: &PlantConfig,
    ) -> Result<Self, PlantError> {
        let mut noise = NoiseState::new(cfg.noise.as_ref(), cfg.preset.n_states())?;
        let x0 = noise.initial_state(&cfg.x0)?;
        Ok(Self {
            fault: None,
            watchdog_periods: cfg.watchdog_periods,
            inject_nan_at_ns: cfg.inject_nan_output_at_ns,
            last_arrival_ns: 0,
            last_look_silence_ns: 0,
            last_period_ns: 0,
            last_seen: None,
            t_ns: 0,
            x: model.state_from_nominal(&x0),
            u: SVector::zeros(),
            saturated: false,
            last_cmd: None,
            brake: true,
            seq: 0,
            stats: PlantStats::default(),
            noise,
            sensors: cfg.sensors,
            truth: cfg.true_state_every_ns.map(TruthRecorder::new),
        })
    }

    /// One lock-step request: apply its command, integrate its interval with `substeps` RK4
    /// steps (and the system noise), answer the sample at its end. With `input_delay_ns = tau`
    /// (clipped to the interval) the previous input is held over the interval's first `tau`
    /// and the command's from there on: two RK4 segments, the sub-steps split in proportion
    /// (`round(substeps tau / T)`, at least one each; deterministic). A drive that was not
    /// enabled stands still until the command's application at `tau`.
    pub(crate) fn step<M: Model<NX, NU, NY>>(
        &mut self,
        model: &M,
        req: &StepRequest,
        substeps: u32,
    ) -> PlantSample {
        let (u_old, braked_old) = (self.u, self.brake);
        self.apply(model, &req.command, monotonic_ns());
        let tau_ns = req.input_delay_ns.min(req.interval_ns);
        let (n1, n2) = split_substeps(substeps, tau_ns, req.interval_ns);
        if tau_ns > 0 {
            let (u_new, braked_new) = (self.u, self.brake);
            (self.u, self.brake) = (u_old, braked_old);
            self.integrate(model, tau_ns, n1);
            (self.u, self.brake) = (u_new, braked_new);
        }
        self.integrate(model, req.interval_ns - tau_ns, n2);
        self.sample(model, monotonic_ns(), sample_flags::LOCKSTEP)
    }

    /// `interval_ns` with the held input in `substeps` RK4 steps (standing still while braked).
    fn integrate<M: Model<NX, NU, NY>>(&mut self, model: &M, interval_ns: u64, substeps: u32) {
        if !self.brake && interval_ns > 0 {
            let t0_s = self.t_ns as f64 * 1e-9;
            self.x = rk4_substeps_with(
                model,
                t0_s,
                &self.x,
                &self.u,
                interval_ns as f64 * 1e-9,
                substeps,
                after_substep(
                    &mut self.noise,
                    &mut self.truth,
                    self.t_ns,
                    interval_ns,
                    substeps,
                ),
            );
        } else if let Some(rec) = self.truth.as_mut() {
            rec.skip_to(self.t_ns + interval_ns);
        }
        self.t_ns += interval_ns;
    }

    /// The true-state points gathered since the last call, for the step loop to publish.
    pub(crate) fn take_truth(&mut self) -> Option<TrueStateBatch> {
        self.truth.as_mut().and_then(TruthRecorder::take)
    }

    /// What the sensors give: the outputs with measurement noise, quantized as configured.
    fn measure<M: Model<NX, NU, NY>>(&mut self, model: &M) -> SVector<f64, NY> {
        let mut y = model.output(&self.x);
        if let Some(g) = &self.noise.measurement {
            y += g.draw(&mut self.noise.rng, 1.0);
        }
        for (i, kind) in model.output_kinds().iter().enumerate() {
            y[i] = plant_model::sensors::quantize(y[i], self.sensors.quantum(*kind));
        }
        y
    }

    /// Take a command's inputs, clipped to the model's limits, from now on; or, as a drive
    /// would: a duplicate is ignored, a `TRIP` or non-finite command removes the torque at
    /// once (category 0), and while a trip is latched only a `RESET` command is obeyed.
    pub(crate) fn apply<M: Model<NX, NU, NY>>(
        &mut self,
        model: &M,
        cmd: &ActuatorCommand,
        stamp_mono_ns: u64,
    ) {
        use msgs::command_flags;
        match self.last_seen {
            Some((seq, stamp)) if cmd.seq <= seq => {
                if cmd.stamp_mono_ns <= stamp {
                    self.stats.commands_duplicate += 1;
                    return;
                }
                // The sequence began again with newer stamps: a restarted controller.
                self.stats.controller_restarts += 1;
            }
            Some((seq, _)) => self.stats.commands_gap += cmd.seq - seq - 1,
            None => {}
        }
        self.last_seen = Some((cmd.seq, cmd.stamp_mono_ns));
        self.last_arrival_ns = stamp_mono_ns;
        self.last_period_ns = cmd.period_ns;
        if cmd.flags & command_flags::RESET != 0 && self.fault.is_some() {
            tracing::info!("plant: trip reset by the controller");
            self.fault = None;
        }
        let inputs = &cmd.inputs[..NU];
        let bad = cmd.n_inputs as usize != NU || inputs.iter().any(|v| !v.is_finite());
        if bad {
            self.stats.commands_rejected += 1;
        }
        if bad || cmd.flags & command_flags::TRIP != 0 {
            if matches!(self.fault, Some(Fault::ControlledStop { .. })) {
                // The controlled stop in progress goes on (it ends in zero torque): a
                // controller that trips because it saw this stop does not cut it short.
                self.stats.commands_ignored_tripped += 1;
                return;
            }
            if self.fault != Some(Fault::ZeroTorque) {
                self.stats.stops_category0 += 1;
            }
            self.fault = Some(Fault::ZeroTorque);
            self.u = SVector::zeros();
            self.brake = false;
            self.last_cmd = Some((cmd.seq, stamp_mono_ns));
            return;
        }
        if self.fault.is_some() {
            self.stats.commands_ignored_tripped += 1;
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
        self.brake = cmd.flags & msgs::command_flags::DISABLED != 0;
    }

    /// The command watchdog (real time): no fresh command for `watchdog_periods` of the last
    /// command's own period starts a controlled stop (category 1), latched.
    pub(crate) fn watchdog<M: Model<NX, NU, NY>>(&mut self, model: &M, now_ns: u64) {
        if self.fault.is_some() || self.last_cmd.is_none() || self.brake || self.last_period_ns == 0
        {
            return;
        }
        let limit = self
            .last_period_ns
            .saturating_mul(u64::from(self.watchdog_periods));
        let silence = now_ns.saturating_sub(self.last_arrival_ns);
        let previous = std::mem::replace(&mut self.last_look_silence_ns, silence);
        if silence > limit {
            self.stats.watchdog_previous_look_ns = previous;
            tracing::warn!(
                silent_ms = (now_ns - self.last_arrival_ns) as f64 * 1e-6,
                "plant: no fresh command: controlled stop"
            );
            self.stats.watchdog_silence_ns = now_ns - self.last_arrival_ns;
            self.stats.watchdog_period_ns = self.last_period_ns;
            self.controlled_stop(model);
        }
    }

    /// Start a controlled stop (category 1), latched: each actuator decelerated with its full
    /// bound against its velocity now.
    pub(crate) fn controlled_stop<M: Model<NX, NU, NY>>(&mut self, model: &M) {
        let mut direction = [0.0; NU];
        for (i, d) in direction.iter_mut().enumerate() {
            *d = model.actuator_velocity(&self.x, i).signum();
        }
        self.fault = Some(Fault::ControlledStop {
            direction,
            stopped: [false; NU],
        });
        self.stats.stops_category1 += 1;
    }

    /// The input of a controlled stop for the coming step: full bound against each moving
    /// actuator's velocity, zero once it reversed or is at rest; when every actuator has
    /// stopped, zero torque with the holding brakes on (the plant stands still), as a drive
    /// does at the end of a category 1 stop.
    fn stop_input<M: Model<NX, NU, NY>>(&mut self, model: &M) {
        let bounds = model.input_bounds();
        if let Some(Fault::ControlledStop { direction, stopped }) = &mut self.fault {
            for i in 0..NU {
                let v = model.actuator_velocity(&self.x, i);
                if !stopped[i] && (v.abs() < REST_VELOCITY || v * direction[i] <= 0.0) {
                    stopped[i] = true;
                }
                self.u[i] = if stopped[i] {
                    0.0
                } else {
                    -direction[i] * bounds[i]
                };
            }
            if stopped.iter().all(|s| *s) && !self.brake {
                // Stopped (within one step's velocity change): the brakes hold it there.
                self.brake = true;
                self.x = model.braked(&self.x);
            }
        }
    }

    /// `TRIPPED` with a latched fault, and `STOPPING` while a controlled stop runs.
    pub(crate) fn fault_flags(&self) -> u32 {
        match self.fault {
            None => 0,
            Some(Fault::ZeroTorque) => sample_flags::TRIPPED,
            Some(Fault::ControlledStop { stopped, .. }) => {
                if stopped.iter().any(|s| !s) {
                    sample_flags::TRIPPED | sample_flags::STOPPING
                } else {
                    sample_flags::TRIPPED
                }
            }
        }
    }

    pub(crate) fn sample<M: Model<NX, NU, NY>>(
        &mut self,
        model: &M,
        stamp_mono_ns: u64,
        extra_flags: u32,
    ) -> PlantSample {
        const { assert!(NX <= MAX_STATES && NU <= MAX_INPUTS && NY <= MAX_OUTPUTS) };
        let y = self.measure(model);
        let mut s = PlantSample {
            seq: self.seq,
            plant_time_ns: self.t_ns,
            stamp_mono_ns,
            n_outputs: NY as u32,
            n_states: NX as u32,
            n_inputs: NU as u32,
            flags: sample_flags::TRUE_STATE_VALID | extra_flags,
            ..Default::default()
        };
        s.outputs[..NY].copy_from_slice(y.as_slice());
        if self.inject_nan_at_ns.is_some_and(|at| self.t_ns >= at) {
            self.inject_nan_at_ns = None;
            s.outputs[0] = f64::NAN;
        }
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
        if self.brake {
            s.flags |= sample_flags::DRIVE_DISABLED;
        }
        s.flags |= self.fault_flags();
        self.seq += 1;
        self.stats.samples += 1;
        s
    }
}

/// Integrate from the plant's time up to `t_ns` with steps no longer than `max_step_s`. Before
/// the first command the plant stands still, as a drive that is not yet enabled holds its brakes
/// (a vertical arm would otherwise fall while the controller connects).
pub(crate) fn advance<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    st: &mut PlantState<NX, NU, NY>,
    t_ns: u64,
    max_step_s: f64,
) {
    if t_ns <= st.t_ns {
        return;
    }
    let braked = |st: &mut PlantState<NX, NU, NY>| {
        if let Some(rec) = st.truth.as_mut() {
            rec.skip_to(t_ns);
        }
        st.t_ns = t_ns;
    };
    if st.brake {
        braked(st);
        return;
    }
    st.stop_input(model);
    if st.brake {
        // The controlled stop has just ended: the brakes hold the state it reached (not one
        // more step integrated with the brakes on).
        braked(st);
        return;
    }
    let interval_ns = t_ns - st.t_ns;
    let dt_s = interval_ns as f64 * 1e-9;
    // `rk4_max_step`'s steps, counted here for the step ends' plant times.
    let n = max_step_count(dt_s, max_step_s);
    st.x = rk4_substeps_with(
        model,
        st.t_ns as f64 * 1e-9,
        &st.x,
        &st.u,
        dt_s,
        n,
        after_substep(&mut st.noise, &mut st.truth, st.t_ns, interval_ns, n),
    );
    st.t_ns = t_ns;
}

/// The sub-steps of the two segments of a delayed interval: `(before tau, after tau)`, in
/// proportion to their lengths, at least one each where the segment is not empty (all of them
/// after tau without a delay).
fn split_substeps(substeps: u32, tau_ns: u64, interval_ns: u64) -> (u32, u32) {
    if tau_ns == 0 || interval_ns == 0 {
        return (0, substeps);
    }
    let substeps = substeps.max(1);
    if tau_ns >= interval_ns {
        return (substeps, 0);
    }
    let share = (f64::from(substeps) * tau_ns as f64 / interval_ns as f64).round() as u32;
    let n1 = share.clamp(1, substeps.saturating_sub(1).max(1));
    (n1, substeps.saturating_sub(n1).max(1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector1, Vector2};
    use plant_model::model::Dynamics;

    use msgs::command_flags;
    use plant_model::config::Preset;

    #[test]
    fn the_stopped_line_names_only_the_counters_of_trouble_that_happened() {
        let mut st = PlantStats {
            samples: 2430,
            commands_applied: 2402,
            plant_time_ns: 10_312_260_104,
            ..PlantStats::default()
        };
        assert_eq!(
            st.brief(),
            "2430 samples, 2402 commands applied, plant time 10.312 s"
        );
        st.commands_gap = 3;
        st.stops_category1 = 1;
        assert_eq!(
            st.brief(),
            "2430 samples, 2402 commands applied, plant time 10.312 s, commands missing 3, category 1 stops (watchdog) 1"
        );
    }

    fn xy_moving() -> (plant_model::xy_table::XyTable, PlantState<4, 2, 4>) {
        let m = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
        let cfg = PlantConfig::preset_defaults(Preset::XyTable, vec![0.0, 0.0, 0.3, -0.2]);
        let st = PlantState::new(&m, &cfg).unwrap();
        (m, st)
    }

    fn cmd(seq: u64, stamp: u64, u: [f64; 2], flags: u32) -> ActuatorCommand {
        let mut inputs = [0.0; MAX_INPUTS];
        inputs[..2].copy_from_slice(&u);
        ActuatorCommand {
            seq,
            stamp_mono_ns: stamp,
            period_ns: 10_000_000,
            inputs,
            n_inputs: 2,
            flags,
            ..Default::default()
        }
    }

    #[test]
    fn the_watchdog_stops_the_plant_after_five_command_periods_and_it_comes_to_rest() {
        let (m, mut st) = xy_moving();
        let t0 = 1_000_000_000;
        st.apply(&m, &cmd(0, t0, [0.0, 0.0], 0), t0);
        st.watchdog(&m, t0 + 50_000_000);
        assert!(st.fault.is_none(), "5 periods of silence are tolerated");
        st.watchdog(&m, t0 + 50_000_001);
        assert!(matches!(st.fault, Some(Fault::ControlledStop { .. })));
        assert_eq!(st.stats.stops_category1, 1);
        let s = st.sample(&m, t0, 0);
        assert_ne!(s.flags & sample_flags::STOPPING, 0);
        assert_ne!(s.flags & sample_flags::TRIPPED, 0);
        // Decelerated with the full bound against the velocity: -10 A on x (moving +), +10 on y.
        st.stop_input(&m);
        assert_eq!((st.u[0], st.u[1]), (-10.0, 10.0));
        // A controller that resumes and trips on seeing the stop does not cut it short.
        st.apply(
            &m,
            &cmd(1, t0 + 60_000_000, [0.0, 0.0], command_flags::TRIP),
            t0 + 60_000_000,
        );
        assert!(matches!(st.fault, Some(Fault::ControlledStop { .. })));
        assert_eq!(st.stats.stops_category0, 0);
        st.stop_input(&m);
        assert_eq!((st.u[0], st.u[1]), (-10.0, 10.0));
        for step in 1..=1000u64 {
            advance(&m, &mut st, step * 1_000_000, 1e-3);
        }
        let speed = (0..2)
            .map(|i| m.actuator_velocity(&st.x, i).abs())
            .fold(0.0, f64::max);
        assert!(speed < 0.01, "at rest after the stop: {speed}");
        assert_eq!((st.u[0], st.u[1]), (0.0, 0.0), "then zero torque");
        let s = st.sample(&m, t0, 0);
        assert_eq!(s.flags & sample_flags::STOPPING, 0);
        assert_ne!(s.flags & sample_flags::TRIPPED, 0, "latched");
        // Latched: a normal command is ignored, a RESET one clears it.
        st.apply(&m, &cmd(2, t0 + 70_000_000, [5.0, 5.0], 0), t0 + 70_000_000);
        assert_eq!((st.u[0], st.stats.commands_ignored_tripped), (0.0, 2));
        st.apply(
            &m,
            &cmd(3, t0 + 80_000_000, [5.0, 5.0], command_flags::RESET),
            t0 + 80_000_000,
        );
        assert!(st.fault.is_none());
        assert_eq!(st.u[0], 5.0);
    }

    #[test]
    fn a_trip_or_non_finite_command_removes_the_torque_at_once() {
        let (m, mut st) = xy_moving();
        st.apply(&m, &cmd(0, 10, [5.0, 5.0], 0), 10);
        st.apply(&m, &cmd(1, 20, [5.0, 5.0], command_flags::TRIP), 20);
        assert_eq!(st.fault, Some(Fault::ZeroTorque));
        assert_eq!((st.u[0], st.u[1]), (0.0, 0.0));
        let (m, mut st) = xy_moving();
        st.apply(&m, &cmd(0, 10, [f64::NAN, 5.0], 0), 10);
        assert_eq!(st.fault, Some(Fault::ZeroTorque));
        assert_eq!(st.stats.commands_rejected, 1);
        assert!(st.u.iter().all(|v| *v == 0.0));
        assert_ne!(st.sample(&m, 0, 0).flags & sample_flags::TRIPPED, 0);
    }

    #[test]
    fn duplicates_gaps_and_a_restarted_controller_are_told_apart() {
        let (m, mut st) = xy_moving();
        st.apply(&m, &cmd(3, 100, [1.0, 0.0], 0), 100);
        st.apply(&m, &cmd(3, 100, [2.0, 0.0], 0), 101);
        assert_eq!((st.stats.commands_duplicate, st.u[0]), (1, 1.0));
        st.apply(&m, &cmd(6, 200, [3.0, 0.0], 0), 201);
        assert_eq!(st.stats.commands_gap, 2);
        st.apply(&m, &cmd(0, 900, [4.0, 0.0], command_flags::RESET), 901);
        assert_eq!((st.stats.controller_restarts, st.u[0]), (1, 4.0));
    }

    /// Two frictionless double integrators, `p'' = u`, the state `[p1, p2, v1, v2]` measured.
    struct DoubleIntegrator;
    impl Dynamics<4, 2> for DoubleIntegrator {
        fn derivative(
            &self,
            _t: f64,
            x: &nalgebra::Vector4<f64>,
            u: &Vector2<f64>,
        ) -> nalgebra::Vector4<f64> {
            nalgebra::Vector4::new(x[2], x[3], u[0], u[1])
        }
    }
    impl plant_model::model::Model<4, 2, 4> for DoubleIntegrator {
        fn output(&self, x: &nalgebra::Vector4<f64>) -> nalgebra::Vector4<f64> {
            *x
        }
        fn output_kinds(&self) -> [plant_model::model::OutputKind; 4] {
            use plant_model::model::OutputKind::{Length, Speed};
            [Length, Length, Speed, Speed]
        }
        fn input_bounds(&self) -> Vector2<f64> {
            Vector2::new(100.0, 100.0)
        }
    }

    #[test]
    fn the_substeps_split_in_proportion_to_the_two_segments() {
        assert_eq!(split_substeps(10, 0, 1000), (0, 10));
        assert_eq!(split_substeps(10, 300, 1000), (3, 7));
        assert_eq!(split_substeps(10, 1, 1000), (1, 9));
        assert_eq!(split_substeps(10, 999, 1000), (9, 1));
        assert_eq!(split_substeps(1, 500, 1000), (1, 1));
        assert_eq!(split_substeps(10, 1000, 1000), (10, 0));
    }

    /// A lock-step step with the input delay tau on `p'' = u`: the old input `a` over
    /// `[0, tau)`, the command's `b` over `[tau, T)`, from `p0`, `v0`:
    /// `v(T) = v0 + a tau + b (T - tau)`,
    /// `p(T) = p0 + v0 T + a tau^2 / 2 + a tau (T - tau) + b (T - tau)^2 / 2`
    /// (RK4 is exact on this polynomial motion), and without delay today's step.
    #[test]
    fn a_delayed_step_holds_the_previous_input_for_tau_then_the_commands() {
        let m = DoubleIntegrator;
        let cfg = PlantConfig::preset_defaults(Preset::XyTable, vec![0.1, -0.2, 0.3, 0.4]);
        let (a, b) = ([2.0, -1.0], [-3.0, 5.0]);
        let (t_ns, tau_ns) = (10_000_000u64, 3_000_000u64);
        let run = |tau_ns: u64| {
            let mut st = PlantState::<4, 2, 4>::new(&m, &cfg).unwrap();
            // The first request (interval 0) enables the drive with the input a.
            st.step(
                &m,
                &StepRequest {
                    command: cmd(0, 10, a, command_flags::RESET),
                    interval_ns: 0,
                    input_delay_ns: tau_ns,
                },
                10,
            );
            let s = st.step(
                &m,
                &StepRequest {
                    command: cmd(1, 20, b, 0),
                    interval_ns: t_ns,
                    input_delay_ns: tau_ns,
                },
                10,
            );
            (st, s)
        };
        let (t, tau) = (t_ns as f64 * 1e-9, tau_ns as f64 * 1e-9);
        for (delay_ns, d) in [(tau_ns, tau), (0, 0.0)] {
            let (st, s) = run(delay_ns);
            assert_eq!(st.t_ns, t_ns);
            assert_eq!(
                (st.u[0], st.u[1]),
                (b[0], b[1]),
                "the command's input is held on"
            );
            for i in 0..2 {
                let (p0, v0) = (cfg.x0[i], cfg.x0[2 + i]);
                let l = t - d;
                let v = v0 + a[i] * d + b[i] * l;
                let p = p0 + v0 * t + a[i] * d * d / 2.0 + a[i] * d * l + b[i] * l * l / 2.0;
                assert!(
                    (s.outputs[i] - p).abs() < 1e-15 && (s.outputs[2 + i] - v).abs() < 1e-15,
                    "tau = {d}: axis {i}: ({}, {}) vs ({p}, {v})",
                    s.outputs[i],
                    s.outputs[2 + i]
                );
            }
        }
        // Deterministic: the same requests give the same sample to the bit.
        assert_eq!(run(tau_ns).1.outputs, run(tau_ns).1.outputs);
        // A delay longer than the interval is clipped to it: the old input throughout.
        let (_, s) = run(2 * t_ns);
        let want = cfg.x0[2] + a[0] * t;
        assert!(
            (s.outputs[2] - want).abs() < 1e-15,
            "{} vs {want}",
            s.outputs[2]
        );
    }

    /// x' = 0: the state is the integrated noise alone.
    struct Still;
    impl Dynamics<2, 1> for Still {
        fn derivative(&self, _t: f64, _x: &Vector2<f64>, _u: &Vector1<f64>) -> Vector2<f64> {
            Vector2::zeros()
        }
    }

    #[test]
    fn system_noise_has_covariance_xi_t_whatever_the_step() {
        let xi = vec![vec![0.4, 0.1], vec![0.1, 0.2]];
        let cfg = NoiseConfig {
            seed: 3,
            stream: 0,
            system_intensity: Some(xi),
            measurement_covariance: None,
            x0_covariance: None,
        };
        let t = 0.5;
        for substeps in [2u32, 20, 200] {
            let mut noise = NoiseState::<2, 2>::new(Some(&cfg), 2).unwrap();
            let runs = 4_000;
            let mut acc = Matrix2::zeros();
            for _ in 0..runs {
                let x = rk4_substeps_with(
                    &Still,
                    0.0,
                    &Vector2::zeros(),
                    &Vector1::zeros(),
                    t,
                    substeps,
                    |h, x| noise.add_system(h, x),
                );
                acc += x * x.transpose();
            }
            let cov = acc / f64::from(runs);
            let want = Matrix2::new(0.4, 0.1, 0.1, 0.2) * t;
            // Sampling error of a (co)variance over 4000 runs: about 2 % of the largest variance.
            assert!(
                (cov - want).amax() < 0.08 * want.amax(),
                "{substeps} steps: {cov} vs {want}"
            );
        }
    }

    #[test]
    fn the_initial_state_is_drawn_from_n_x0_sigma0_one_draw_per_stream() {
        let sigma0 = Matrix2::new(0.01, 0.004, 0.004, 0.09);
        let cfg = |stream| NoiseConfig {
            seed: 11,
            stream,
            system_intensity: None,
            measurement_covariance: None,
            x0_covariance: Some(vec![vec![0.01, 0.004], vec![0.004, 0.09]]),
        };
        let x0 = [0.5, -1.0];
        let draw = |stream| {
            let mut n = NoiseState::<2, 2>::new(Some(&cfg(stream)), 2).unwrap();
            let x = n.initial_state(&x0).unwrap();
            Vector2::new(x[0], x[1])
        };
        assert_eq!(draw(5), draw(5), "a stream repeats");
        let runs = 20_000u64;
        let draws: Vec<_> = (0..runs).map(draw).collect();
        let mean = draws.iter().fold(Vector2::zeros(), |a, d| a + d) / runs as f64;
        let cov = draws.iter().fold(Matrix2::zeros(), |a, d| {
            a + (d - mean) * (d - mean).transpose()
        }) / (runs - 1) as f64;
        // Sampling errors over 20 000 draws: the mean's about sigma/141, a variance's about
        // 1 % of it; bounds at four of those.
        assert!(
            (mean - Vector2::new(0.5, -1.0)).amax() < 4.0 * 0.3 / 141.0,
            "{mean}"
        );
        assert!((cov - sigma0).amax() < 0.04 * 0.09, "{cov} vs {sigma0}");
        // Without Sigma0 the plant starts at x0 exactly.
        let mut plain = NoiseState::<2, 2>::new(None, 2).unwrap();
        assert_eq!(plain.initial_state(&x0).unwrap(), x0.to_vec());
    }

    /// The state of `DoubleIntegrator` from `x0` under `u` after `t` (exact: RK4 integrates the
    /// quadratic without error).
    fn parabola(x0: &[f64], u: [f64; 2], t: f64) -> [f64; 4] {
        [
            x0[0] + x0[2] * t + 0.5 * u[0] * t * t,
            x0[1] + x0[3] * t + 0.5 * u[1] * t * t,
            x0[2] + u[0] * t,
            x0[3] + u[1] * t,
        ]
    }

    fn recording(every_ns: u64) -> (PlantConfig, PlantState<4, 2, 4>) {
        let mut cfg = PlantConfig::preset_defaults(Preset::XyTable, vec![0.1, -0.2, 0.3, 0.4]);
        cfg.true_state_every_ns = Some(every_ns);
        let st = PlantState::<4, 2, 4>::new(&DoubleIntegrator, &cfg).unwrap();
        (cfg, st)
    }

    #[test]
    fn a_lock_step_interval_records_the_true_state_at_each_multiple_of_the_resolution() {
        let m = DoubleIntegrator;
        let (cfg, mut st) = recording(10_000_000);
        let u = [2.0, -1.0];
        // The enabling request (interval 0) records nothing: the drive stood still.
        st.step(
            &m,
            &StepRequest {
                command: cmd(0, 10, u, command_flags::RESET),
                interval_ns: 0,
                input_delay_ns: 0,
            },
            200,
        );
        assert_eq!(st.take_truth(), None);
        let s = st.step(
            &m,
            &StepRequest {
                command: cmd(1, 20, u, 0),
                interval_ns: 100_000_000,
                input_delay_ns: 0,
            },
            200,
        );
        let b = st.take_truth().expect("a batch");
        assert_eq!(
            (b.seq, b.n_points, b.n_states, b.dropped_points),
            (0, 10, 4, 0)
        );
        for p in 0..10 {
            let t_ns = (p as u64 + 1) * 10_000_000;
            assert_eq!(b.plant_time_ns[p], t_ns);
            let want = parabola(&cfg.x0, u, t_ns as f64 * 1e-9);
            for (i, w) in want.iter().enumerate() {
                let got = b.true_state[p][i];
                assert!((got - w).abs() < 1e-12, "point {p} state {i}: {got} vs {w}");
            }
        }
        // The point at the interval's end is the sample's own state, to the bit.
        assert_eq!(b.true_state[9][..4], s.true_state[..4]);
        // Taken: the next batch starts empty, with the next sequence number.
        assert_eq!(st.take_truth(), None);
        st.step(
            &m,
            &StepRequest {
                command: cmd(2, 30, u, 0),
                interval_ns: 10_000_000,
                input_delay_ns: 0,
            },
            20,
        );
        let b = st.take_truth().unwrap();
        assert_eq!((b.seq, b.n_points, b.plant_time_ns[0]), (1, 1, 110_000_000));
    }

    #[test]
    fn an_interval_longer_than_a_batch_counts_the_points_it_has_no_room_for() {
        let m = DoubleIntegrator;
        let (_, mut st) = recording(10_000_000);
        st.step(
            &m,
            &StepRequest {
                command: cmd(0, 10, [1.0, 1.0], command_flags::RESET),
                interval_ns: 1_000_000_000,
                input_delay_ns: 0,
            },
            1000,
        );
        let b = st.take_truth().unwrap();
        assert_eq!(b.n_points as usize, TRUTH_POINTS);
        assert_eq!(b.dropped_points, 100 - TRUTH_POINTS as u64);
        assert_eq!(
            b.plant_time_ns[TRUTH_POINTS - 1],
            TRUTH_POINTS as u64 * 10_000_000
        );
    }

    #[test]
    fn a_real_time_plant_records_at_the_first_step_end_past_each_multiple_and_not_while_braked() {
        let m = DoubleIntegrator;
        let (cfg, mut st) = recording(10_000_000);
        // Braked (no command yet): time passes, nothing is integrated or recorded.
        advance(&m, &mut st, 25_000_000, 1e-3);
        assert_eq!(st.take_truth(), None);
        let u = [0.5, 0.25];
        st.apply(&m, &cmd(0, 10, u, command_flags::RESET), 10);
        // From 25 ms to 61.5 ms in steps of at most 1 ms: 37 equal steps of 0.986 ms; the
        // multiples 30, 40, 50 and 60 ms are each recorded at the first step end past them.
        advance(&m, &mut st, 61_500_000, 1e-3);
        let b = st.take_truth().unwrap();
        assert_eq!(b.n_points, 4);
        let h_ns = 36_500_000.0 / 37.0;
        for (p, multiple) in [30e6, 40e6, 50e6, 60e6].iter().enumerate() {
            let t = b.plant_time_ns[p] as f64;
            assert!(
                t >= *multiple && t < multiple + h_ns + 1.0,
                "point {p} at {t} ns for the multiple {multiple}"
            );
            let want = parabola(&cfg.x0, u, (t - 25e6) * 1e-9);
            for (i, w) in want.iter().enumerate() {
                assert!((b.true_state[p][i] - w).abs() < 1e-9, "{p} {i}");
            }
        }
    }
}
