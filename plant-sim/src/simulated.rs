//! The simulated model as the plant's source: its drive state integrated with RK4 (and the
//! system noise), in real time up to each step instant and each command's arrival, in
//! lock-step over each requested interval with a fixed number of sub-steps (the same config
//! gives the same plant times, states, outputs and inputs to the bit).

use crate::drive::{PlantState, PlantStats, advance};
use crate::error::PlantError;
use crate::step_loop::{Arrival, GridStep, SampleAt, Source, Stepper};
use msgs::{ActuatorCommand, PlantSample, StepRequest, TrueStateBatch};
use plant_model::config::PlantConfig;
use plant_model::model::Model;

/// A model and its drive state.
pub(crate) struct Simulated<M, const NX: usize, const NU: usize, const NY: usize> {
    model: M,
    st: PlantState<NX, NU, NY>,
    /// Real time: the longest RK4 step (the plant's step).
    max_step_s: f64,
    /// Lock-step: RK4 sub-steps per request.
    substeps: u32,
}

impl<M: Model<NX, NU, NY>, const NX: usize, const NU: usize, const NY: usize>
    Simulated<M, NX, NU, NY>
{
    /// The plant of `cfg` on `model`, from its initial state.
    pub(crate) fn new(model: M, cfg: &PlantConfig) -> Result<Self, PlantError> {
        let st = PlantState::new(&model, cfg)?;
        Ok(Self {
            model,
            st,
            max_step_s: 0.0,
            substeps: 0,
        })
    }

    /// Stepped in real time with RK4 steps no longer than `step`.
    pub(crate) fn realtime(mut self, step: std::time::Duration) -> Self {
        self.max_step_s = step.as_secs_f64();
        self
    }

    /// Stepped in lock-step with `substeps` RK4 steps per request.
    pub(crate) fn lockstep(mut self, substeps: u32) -> Self {
        self.substeps = substeps;
        self
    }

    /// What the plant did, at its stop: its time and the largest actuator speed.
    pub(crate) fn finish(mut self) -> PlantStats {
        self.st.stats.plant_time_ns = self.st.t_ns;
        self.st.stats.final_actuator_speed = (0..NU)
            .map(|i| self.model.actuator_velocity(&self.st.x, i).abs())
            .fold(0.0, f64::max);
        self.st.stats
    }
}

impl<M: Model<NX, NU, NY>, const NX: usize, const NU: usize, const NY: usize> Source
    for Simulated<M, NX, NU, NY>
{
    const READY: &'static str = "real-time plant ready";
    const STEPS_WITH_GRID: bool = false;

    fn first_sample(&mut self, mono_ns: u64) -> PlantSample {
        self.st.sample(&self.model, mono_ns, 0)
    }

    /// Free-running (no controller's grid yet): integrate to the step and sample it.
    fn step(
        &mut self,
        at: GridStep,
        free_running: bool,
    ) -> Result<Option<PlantSample>, PlantError> {
        self.st.stats.missed_steps += at.missed;
        advance(&self.model, &mut self.st, at.plant_ns, self.max_step_s);
        Ok(free_running.then(|| self.st.sample(&self.model, at.mono_ns, 0)))
    }

    /// Integrate to exactly the sampling instant (RK4 steps no longer than the plant's step,
    /// the last one split to end there) and sample it.
    fn sample(&mut self, at: SampleAt) -> Result<Option<PlantSample>, PlantError> {
        advance(&self.model, &mut self.st, at.plant_ns, self.max_step_s);
        Ok(Some(self.st.sample(&self.model, at.mono_ns, 0)))
    }

    fn command(&mut self, cmd: &ActuatorCommand, at: Arrival) -> Result<(), PlantError> {
        // Hold the old input up to the arrival, then the new one from here on. A command that
        // arrives before the instant the plant integrated ahead to (`ahead`: none does in the
        // protocol) applies from that instant, and is counted.
        self.st.stats.commands_early += u64::from(at.plant_ns < self.st.t_ns);
        advance(&self.model, &mut self.st, at.plant_ns, self.max_step_s);
        self.st.apply(&self.model, cmd, at.mono_ns);
        Ok(())
    }

    fn watchdog(&mut self, now_ns: u64) {
        self.st.watchdog(&self.model, now_ns);
    }

    /// Integrate ahead with the input held (see [`Source::ahead`]).
    fn ahead(&mut self, at: SampleAt) {
        advance(&self.model, &mut self.st, at.plant_ns, self.max_step_s);
    }

    fn missed_samples(&mut self, n: u64) {
        self.st.stats.missed_samples = n;
    }

    fn records_truth(&self) -> bool {
        self.st.truth.is_some()
    }

    fn truth(&mut self) -> Option<TrueStateBatch> {
        self.st.take_truth()
    }
}

impl<M: Model<NX, NU, NY> + Send, const NX: usize, const NU: usize, const NY: usize> Stepper
    for Simulated<M, NX, NU, NY>
{
    fn step(&mut self, req: &StepRequest) -> PlantSample {
        self.st.step(&self.model, req, self.substeps)
    }

    fn records_truth(&self) -> bool {
        self.st.truth.is_some()
    }

    fn truth(&mut self) -> Option<TrueStateBatch> {
        self.st.take_truth()
    }

    fn stats(&self) -> PlantStats {
        PlantStats {
            plant_time_ns: self.st.t_ns,
            ..self.st.stats.clone()
        }
    }
}
