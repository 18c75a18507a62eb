//! The `[plant]` section of a pair config (TOML), validated into typed values.
//!
//! A pair config is one file for both processes: `[plant]` is read here, `[controller]` by the
//! controller. Every table denies unknown fields; every value is checked, and an error names the
//! file, the field and the defect. Nothing is started on a config that fails.

use serde::Deserialize;
use std::path::Path;
use std::time::Duration;

pub use settings::{ConfigError, FieldError, de_duration, de_opt_duration, parse_error, read_file};

use crate::backlash::{BacklashParams, EncoderSide};
pub use crate::catalog::{OutputsName, Preset};
use crate::dcmotor::{JointMotor, RK4_REAL_AXIS_LIMIT};
use crate::hardware::{HardwareConfig, RawHardware};
use crate::linear_motor::{Contact, MotorParams};
use crate::model::OutputKind;
pub use crate::sensors::SensorConfig;

/// How the plant is driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModeName {
    Realtime,
    Lockstep,
}

/// `[plant]` as written in the file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlantConfig {
    /// Model preset name.
    pub model: Preset,
    /// `"realtime"` or `"lockstep"`.
    pub mode: ModeName,
    /// Real-time mode: internal integration and publishing step (default 1 ms).
    #[serde(default, deserialize_with = "de_opt_duration")]
    pub step: Option<Duration>,
    /// Lock-step mode: RK4 sub-steps per requested interval (default 10, as in the thesis).
    #[serde(default)]
    pub substeps: Option<u32>,
    /// Initial state (SI units), as many entries as the model has states.
    pub x0: Vec<f64>,
    /// `"sensors"` (default: what the device's sensors measure) or `"full-state"`.
    #[serde(default)]
    pub outputs: Option<OutputsName>,
    /// The barrier contact of the linear motor.
    #[serde(default)]
    pub contact: Option<RawContact>,
    /// Backlash on one joint or axis.
    #[serde(default)]
    pub backlash: Option<RawBacklash>,
    /// The actuators between the input and the joints (`[plant.actuator]`).
    #[serde(default)]
    pub actuator: Option<RawActuator>,
    /// System and measurement noise.
    #[serde(default)]
    pub noise: Option<RawNoise>,
    /// Sensor resolutions.
    #[serde(default)]
    pub sensors: Option<RawSensors>,
    /// Real-time set-up of the plant process (mlockall, SCHED_FIFO, CPU).
    #[serde(default)]
    pub rt: Option<settings::RtRequest>,
    /// The command watchdog of a real-time plant (`[plant.watchdog]`).
    #[serde(default)]
    pub watchdog: Option<RawWatchdog>,
    /// A hardware backend instead of the simulated model (`[plant.hardware]`).
    #[serde(default)]
    pub hardware: Option<RawHardware>,
    /// Fault injection for tests (`[plant.inject]`).
    #[serde(default)]
    pub inject: Option<RawInject>,
    /// Publish the true state between the samples every this much plant time (e.g. "10ms"),
    /// for the run directory's `truth.csv`; absent: not published. Simulated plants only.
    #[serde(default, deserialize_with = "de_opt_duration")]
    pub true_state_every: Option<Duration>,
}

/// `[plant.inject]`: faults a test puts into the plant's samples.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawInject {
    /// The first sample at or after this plant time carries NaN as its first output (once).
    #[serde(deserialize_with = "de_duration")]
    pub nan_output_at: Duration,
}

/// `[plant.watchdog]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawWatchdog {
    /// No fresh command for this many of the last command's own periods starts a controlled
    /// stop (default 5).
    pub periods: u32,
}

/// Default of `[plant.watchdog] periods`.
pub const DEFAULT_WATCHDOG_PERIODS: u32 = 5;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContactName {
    SpringDamper,
    Impulsive,
}

/// `[plant.contact]` (linear motor only).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawContact {
    pub model: ContactName,
    /// Spring-damper: contact stiffness (N/m).
    #[serde(default)]
    pub stiffness: Option<f64>,
    /// Spring-damper: contact damping (N s/m).
    #[serde(default)]
    pub damping: Option<f64>,
    /// Impulsive: coefficient of restitution in [0, 1].
    #[serde(default)]
    pub restitution: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EncoderSideName {
    Motor,
    Load,
}

/// `[plant.backlash]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBacklash {
    /// Joint or axis, 0-based.
    pub joint: usize,
    /// Total width of the dead band (rad or m).
    pub width: f64,
    /// Motor-side inertia (kg m^2, kg; the X-Y table: per unit of load mass).
    pub motor_inertia: f64,
    /// Shaft stiffness in contact.
    pub stiffness: f64,
    /// Shaft damping in contact.
    #[serde(default)]
    pub damping: Option<f64>,
    /// Where the joint's encoder (and tacho) sits: `"motor"` or `"load"`.
    pub encoder: EncoderSideName,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActuatorKindName {
    /// The model's own inputs: joint torques (arms), motor currents (X-Y table).
    Direct,
    /// Armature-controlled DC motors through gears, the armature voltages as inputs.
    DcMotor,
}

/// `[plant.actuator]`: every list has one entry per input; a missing list takes the preset's
/// illustrative motors ([`JointMotor::ARM_JOINT1`], [`JointMotor::ARM_JOINT2`],
/// [`JointMotor::XY_AXIS`]).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawActuator {
    pub kind: ActuatorKindName,
    /// Armature resistance (ohm).
    #[serde(default)]
    pub resistance_ohm: Option<Vec<f64>>,
    /// Armature inductance (H): all zero (the reduced model) or all positive.
    #[serde(default)]
    pub inductance_h: Option<Vec<f64>>,
    /// Torque constant (N m/A).
    #[serde(default)]
    pub torque_constant_nm_per_a: Option<Vec<f64>>,
    /// Back-EMF constant (V s/rad).
    #[serde(default)]
    pub back_emf_v_s_per_rad: Option<Vec<f64>>,
    /// Gear ratio, motor angle over joint angle (rad/rad) or over axis travel (rad/m).
    #[serde(default)]
    pub gear_ratio: Option<Vec<f64>>,
    /// Rotor inertia on the motor side (kg m^2).
    #[serde(default)]
    pub rotor_inertia_kgm2: Option<Vec<f64>>,
    /// Rotor viscous friction on the motor side (N m s/rad).
    #[serde(default)]
    pub rotor_viscous_nms: Option<Vec<f64>>,
    /// The drive's voltage bound (V).
    #[serde(default)]
    pub voltage_max_v: Option<Vec<f64>>,
}

/// `[plant.noise]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawNoise {
    /// Seed of the generator (ChaCha8).
    pub seed: u64,
    /// Intensity `Xi` of the white system noise, one row per state of the model.
    #[serde(default)]
    pub system_intensity: Option<Vec<Vec<f64>>>,
    /// Covariance `Theta` of the measurement noise, one row per output.
    #[serde(default)]
    pub measurement_covariance: Option<Vec<Vec<f64>>>,
    /// Covariance `Sigma0` of the initial state (LQG chapter (40)-(42)), one row per state of
    /// the model: the plant starts at `x0 + L e` (`L L^T = Sigma0`, `e ~ N(0, I)`, the run's
    /// first draw) instead of at `x0`.
    #[serde(default)]
    pub x0_covariance: Option<Vec<Vec<f64>>>,
}

/// `[plant.sensors]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSensors {
    /// Rotary encoders (the arms): counts per revolution.
    #[serde(default)]
    pub encoder_counts_per_rev: Option<f64>,
    /// Linear encoders (the X-Y table, the linear motor): counts per metre.
    #[serde(default)]
    pub encoder_counts_per_m: Option<f64>,
    /// Force sensor resolution (N).
    #[serde(default)]
    pub force_resolution: Option<f64>,
}

/// Validated noise settings (matrices checked; the factors are made by the plant).
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseConfig {
    pub seed: u64,
    /// The generator's stream for this seed (0 from a config: one run; `controller montecarlo`
    /// gives realization `i` the stream `i`, so that realizations are independent and each one
    /// is the same whatever the number of parallel jobs).
    pub stream: u64,
    pub system_intensity: Option<Vec<Vec<f64>>>,
    pub measurement_covariance: Option<Vec<Vec<f64>>>,
    /// `Sigma0`, the initial state's covariance (rows of the model's nominal states).
    pub x0_covariance: Option<Vec<Vec<f64>>>,
}

/// The plant's mode with its parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantMode {
    /// Integrates on the wall clock, publishing a sample every `step`.
    Realtime { step: Duration },
    /// Integrates one requested interval at a time with `substeps` RK4 steps.
    Lockstep { substeps: u32 },
}

impl PlantMode {
    /// The name configs write (`plant.mode`).
    pub fn name(&self) -> &'static str {
        match self {
            PlantMode::Realtime { .. } => "realtime",
            PlantMode::Lockstep { .. } => "lockstep",
        }
    }
}

/// For a person: "real time, step 500µs" or "lock-step, 10 RK4 substeps per period".
impl std::fmt::Display for PlantMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlantMode::Realtime { step } => write!(f, "real time, step {step:?}"),
            PlantMode::Lockstep { substeps } => {
                write!(f, "lock-step, {substeps} RK4 substeps per period")
            }
        }
    }
}

/// The finest `[plant] true_state_every`: 100 us, finer than any plant step in use (a real-time
/// plant's is at least its `MIN_REALTIME_STEP`; a lock-step plant records at the end of the
/// first sub-step that reaches each multiple).
pub const MIN_TRUE_STATE_EVERY: Duration = Duration::from_micros(100);

/// A validated `[plant]` section.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    pub preset: Preset,
    pub mode: PlantMode,
    /// Initial state, in the model's own states (a backlash's motor side starts with its joint).
    pub x0: Vec<f64>,
    pub outputs: OutputsName,
    /// The linear motor's barrier contact (its default when not configured).
    pub contact: Option<Contact>,
    pub backlash: Option<BacklashParams>,
    /// DC motors driving the actuated joints (`[plant.actuator] kind = "dc-motor"`), one per
    /// input; `None`: the model's own inputs.
    pub motors: Option<Vec<JointMotor>>,
    pub noise: Option<NoiseConfig>,
    pub sensors: SensorConfig,
    pub rt: settings::RtRequest,
    /// Command periods without a fresh command before a real-time plant's controlled stop.
    pub watchdog_periods: u32,
    /// The hardware backend, when the plant drives hardware (or the stub device) instead of
    /// integrating its model.
    pub hardware: Option<HardwareConfig>,
    /// Test fault injection: the first sample at or after this plant time (ns) carries NaN as
    /// its first output.
    pub inject_nan_output_at_ns: Option<u64>,
    /// The resolution of the true state published between the samples (`[plant]
    /// true_state_every`), ns; `None`: not published.
    pub true_state_every_ns: Option<u64>,
}

impl PlantConfig {
    /// The preset alone, with every option at its default (no noise, no backlash).
    pub fn preset_defaults(preset: Preset, x0: Vec<f64>) -> Self {
        Self {
            preset,
            mode: PlantMode::Lockstep {
                substeps: DEFAULT_SUBSTEPS,
            },
            x0,
            outputs: OutputsName::Sensors,
            contact: None,
            backlash: None,
            motors: None,
            noise: None,
            sensors: SensorConfig::default(),
            rt: settings::RtRequest::default(),
            watchdog_periods: DEFAULT_WATCHDOG_PERIODS,
            hardware: None,
            inject_nan_output_at_ns: None,
            true_state_every_ns: None,
        }
    }

    /// Number of outputs the plant publishes (with DC motors that have inductance,
    /// `outputs = "full-state"` adds the armature currents).
    pub fn n_outputs(&self) -> usize {
        self.preset.n_outputs(self.outputs) + self.n_published_currents()
    }

    /// The armature currents among the outputs: one per input with DC motors that have
    /// inductance and `outputs = "full-state"`, else none.
    fn n_published_currents(&self) -> usize {
        if self.has_current_states() && self.outputs == OutputsName::FullState {
            self.preset.n_inputs()
        } else {
            0
        }
    }

    /// The states a full-state law acts on: the preset's (positions and velocities), and the
    /// armature currents where the plant publishes them (DC motors with inductance,
    /// `outputs = "full-state"`). Backlash states are the plant's own, never the law's.
    pub fn n_law_states(&self) -> usize {
        self.preset.n_states() + self.n_published_currents()
    }

    /// Number of states the plant integrates (the model's, plus two with backlash, plus one
    /// armature current per input with DC motors that have inductance).
    pub fn n_plant_states(&self) -> usize {
        self.preset.n_states()
            + if self.backlash.is_some() { 2 } else { 0 }
            + if self.has_current_states() {
                self.preset.n_inputs()
            } else {
                0
            }
    }

    /// Whether the plant carries the armature currents as states (DC motors with `L > 0`).
    pub fn has_current_states(&self) -> bool {
        self.motors
            .as_ref()
            .is_some_and(|m| m.iter().any(|j| j.inductance_h > 0.0))
    }

    /// The plant's actuator bounds `|u_i| <= b_i`: the drives' voltages with DC motors, else
    /// the preset's (torques, currents, the linear motor's voltage).
    pub fn input_bounds(&self) -> Vec<f64> {
        match &self.motors {
            Some(m) => m.iter().map(|j| j.voltage_max_v).collect(),
            None => self.preset.input_bounds(),
        }
    }

    /// The fastest natural frequency the options add (rad/s): the backlash shaft
    /// `sqrt(k_s / J_m)` and the linear motor's spring-damper barrier `sqrt(k_c / m2)`. An RK4
    /// step must stay well below `1 / omega` to resolve them (RK4 is unstable beyond
    /// `omega h = 2.8`).
    pub fn stiffest_rad_per_s(&self) -> Option<f64> {
        let shaft = self
            .backlash
            .map(|b| (b.stiffness / b.motor_inertia).sqrt());
        let contact = match (
            self.preset,
            self.contact.unwrap_or(MotorParams::BENCH.contact),
        ) {
            (Preset::LinearMotor, Contact::SpringDamper { stiffness_npm, .. }) => {
                Some((stiffness_npm / MotorParams::BENCH.m2_kg).sqrt())
            }
            _ => None,
        };
        shaft.into_iter().chain(contact).reduce(f64::max)
    }

    /// Check an RK4 step `h_s` against the stiffest option: `omega h <= 1`; and against the
    /// DC motors' electrical poles `-R/L`: RK4 is unstable for `h R/L > 2.785`
    /// ([`RK4_REAL_AXIS_LIMIT`]). `field` is the config field that gives the step.
    pub fn check_step(&self, h_s: f64, field: &str) -> Result<(), FieldError> {
        for (j, m) in self.motors.iter().flatten().enumerate() {
            if m.inductance_h > 0.0 && h_s * m.electrical_rate_per_s() > RK4_REAL_AXIS_LIMIT {
                let tau_ms = 1e3 / m.electrical_rate_per_s();
                return Err(FieldError::new(
                    format!("plant.actuator.inductance_h[{j}]"),
                    format!(
                        "{} H with {} ohm is an electrical time constant L/R of {tau_ms:.3} ms, and the RK4 step of {:.3} ms that `{field}` gives is {:.2} of it: RK4 is unstable beyond {RK4_REAL_AXIS_LIMIT:.3} (h R/L). Shorten the step below {:.3} ms (below L/R for accuracy), or set inductance_h = 0 for the reduced model without current states",
                        m.inductance_h,
                        m.resistance_ohm,
                        h_s * 1e3,
                        h_s * m.electrical_rate_per_s(),
                        tau_ms * RK4_REAL_AXIS_LIMIT
                    ),
                ));
            }
        }
        match self.stiffest_rad_per_s() {
            Some(w) if w * h_s > 1.0 => Err(FieldError::new(
                field,
                format!(
                    "gives an RK4 step of {:.3} ms, too long for the stiffest dynamics of this plant (a backlash shaft or a contact of {w:.0} rad/s): keep the step below {:.3} ms",
                    h_s * 1e3,
                    1e3 / w
                ),
            )),
            _ => Ok(()),
        }
    }
}

pub const DEFAULT_STEP: Duration = Duration::from_millis(1);
pub const DEFAULT_SUBSTEPS: u32 = 10;
/// The shortest real-time plant step, `plant.step`: a timerfd step below it would be late at
/// every wake-up (a general-purpose kernel wakes a thread tens of microseconds late), so the
/// plant would sample off its grid all the time.
pub const MIN_REALTIME_STEP: Duration = Duration::from_micros(10);
/// The largest magnitude of an initial state component, `plant.x0`, in SI units (rad, m,
/// rad/s, m/s): beyond it the state is not a manipulator's (a joint at 1000 rad/s turns at
/// 9 500 rpm), and a run from it trips at its first tick on a non-finite input.
pub const MAX_STATE_ABS: f64 = 1e3;

/// The most RK4 sub-steps of a lock-step interval (`plant.substeps`): a step request integrates
/// them in one go, so a count beyond this stalls the pair's every step.
pub const MAX_SUBSTEPS: u32 = 100_000;

impl RawPlantConfig {
    /// Check every value; field names are given as `plant.<field>`.
    pub fn validate(&self) -> Result<PlantConfig, FieldError> {
        let mode = match self.mode {
            ModeName::Realtime => {
                if self.substeps.is_some() {
                    return Err(FieldError::new(
                        "plant.substeps",
                        "applies to mode = \"lockstep\" only; real-time mode uses `step`",
                    ));
                }
                let step = self.step.unwrap_or(DEFAULT_STEP);
                if step.is_zero() {
                    return Err(FieldError::new("plant.step", "must be positive"));
                }
                if step < MIN_REALTIME_STEP {
                    return Err(FieldError::new(
                        "plant.step",
                        format!(
                            "{step:?} is shorter than the shortest real-time step {MIN_REALTIME_STEP:?}: the plant's timer cannot keep it (use lock-step with `substeps` for a finer integration)"
                        ),
                    ));
                }
                if step > Duration::from_secs(1) {
                    return Err(FieldError::new(
                        "plant.step",
                        format!("{step:?} is longer than 1 s; the internal step is a fine grid"),
                    ));
                }
                PlantMode::Realtime { step }
            }
            ModeName::Lockstep => {
                if self.step.is_some() {
                    return Err(FieldError::new(
                        "plant.step",
                        "applies to mode = \"realtime\" only; lock-step mode uses `substeps`",
                    ));
                }
                let substeps = self.substeps.unwrap_or(DEFAULT_SUBSTEPS);
                if substeps == 0 {
                    return Err(FieldError::new("plant.substeps", "must be at least 1"));
                }
                if substeps > MAX_SUBSTEPS {
                    return Err(FieldError::new(
                        "plant.substeps",
                        format!("{substeps} is more than {MAX_SUBSTEPS} sub-steps an interval"),
                    ));
                }
                PlantMode::Lockstep { substeps }
            }
        };
        let nx = self.model.n_states();
        if self.x0.len() != nx {
            return Err(FieldError::new(
                "plant.x0",
                format!(
                    "has {} entries, model {} has {nx} states",
                    self.x0.len(),
                    self.model.name()
                ),
            ));
        }
        if let Some(i) = self.x0.iter().position(|v| !v.is_finite()) {
            return Err(FieldError::new(format!("plant.x0[{i}]"), "must be finite"));
        }
        if let Some(i) = self.x0.iter().position(|v| v.abs() > MAX_STATE_ABS) {
            return Err(FieldError::new(
                format!("plant.x0[{i}]"),
                format!(
                    "{:e} is beyond the largest initial state magnitude {MAX_STATE_ABS:e} (SI units: rad, m, rad/s, m/s)",
                    self.x0[i]
                ),
            ));
        }
        let outputs = self.outputs.unwrap_or_default();
        if outputs == OutputsName::Angles && !self.model.is_arm() {
            return Err(FieldError::new(
                "plant.outputs",
                format!(
                    "\"angles\" applies to the arms; model {} has no joint angles",
                    self.model.name()
                ),
            ));
        }
        let contact = self.validate_contact()?;
        let backlash = self.validate_backlash()?;
        let motors = self.validate_actuator()?;
        let n_outputs = self.model.n_outputs(outputs);
        let noise = match &self.noise {
            None => None,
            Some(n) => {
                let check = |field: &str, rows: &Option<Vec<Vec<f64>>>, dim: usize| {
                    if let Some(rows) = rows {
                        crate::noise::Gaussian::<{ crate::MAX_STATES }>::from_rows(rows, dim)
                            .map_err(|e| {
                                FieldError::new(format!("plant.noise.{field}"), e.to_string())
                            })?;
                    }
                    Ok::<(), FieldError>(())
                };
                check("system_intensity", &n.system_intensity, nx)?;
                check(
                    "measurement_covariance",
                    &n.measurement_covariance,
                    n_outputs,
                )?;
                check("x0_covariance", &n.x0_covariance, nx)?;
                Some(NoiseConfig {
                    seed: n.seed,
                    stream: 0,
                    system_intensity: n.system_intensity.clone(),
                    measurement_covariance: n.measurement_covariance.clone(),
                    x0_covariance: n.x0_covariance.clone(),
                })
            }
        };
        let sensors = self.validate_sensors(outputs)?;
        let rt = self.rt.clone().unwrap_or_default();
        rt.validate("plant.rt")?;
        let watchdog_periods = match &self.watchdog {
            None => DEFAULT_WATCHDOG_PERIODS,
            Some(w) if w.periods == 0 => {
                return Err(FieldError::new(
                    "plant.watchdog.periods",
                    "must be at least 1",
                ));
            }
            Some(w) => w.periods,
        };
        let mut cfg = PlantConfig {
            preset: self.model,
            mode,
            x0: self.x0.clone(),
            outputs,
            contact,
            backlash,
            motors,
            noise,
            sensors,
            rt,
            watchdog_periods,
            hardware: None,
            inject_nan_output_at_ns: self
                .inject
                .as_ref()
                .map(|i| i.nan_output_at.as_nanos() as u64),
            true_state_every_ns: self.validate_true_state_every()?,
        };
        cfg.hardware = match &self.hardware {
            None => None,
            Some(h) => Some(h.validate(
                matches!(cfg.mode, PlantMode::Realtime { .. }),
                cfg.preset,
                cfg.n_outputs(),
            )?),
        };
        if let PlantMode::Realtime { step } = cfg.mode {
            cfg.check_step(step.as_secs_f64(), "plant.step")?;
        }
        Ok(cfg)
    }

    fn validate_true_state_every(&self) -> Result<Option<u64>, FieldError> {
        let Some(every) = self.true_state_every else {
            return Ok(None);
        };
        const FIELD: &str = "plant.true_state_every";
        if self.hardware.is_some() {
            return Err(FieldError::new(
                FIELD,
                "applies to the simulated plant only: a hardware backend has no true state to publish (remove it or [plant.hardware])",
            ));
        }
        if every < MIN_TRUE_STATE_EVERY {
            return Err(FieldError::new(
                FIELD,
                format!(
                    "{every:?} is finer than {MIN_TRUE_STATE_EVERY:?}: the plant's integration step is the finest the true state has (e.g. \"10ms\", the thesis's resolution between the samples)"
                ),
            ));
        }
        if every > Duration::from_secs(1) {
            return Err(FieldError::new(
                FIELD,
                format!("{every:?} is longer than 1 s; it is a resolution between the samples"),
            ));
        }
        Ok(Some(every.as_nanos() as u64))
    }

    fn validate_contact(&self) -> Result<Option<Contact>, FieldError> {
        let Some(c) = &self.contact else {
            return Ok(None);
        };
        if self.model != Preset::LinearMotor {
            return Err(FieldError::new(
                "plant.contact",
                format!(
                    "model {} has no barrier (only linear-motor has)",
                    self.model.name()
                ),
            ));
        }
        let (default_k, default_c) = match MotorParams::BENCH.contact {
            Contact::SpringDamper {
                stiffness_npm,
                damping_nspm,
            } => (stiffness_npm, damping_nspm),
            Contact::Impulsive { .. } => (1e5, 300.0),
        };
        match c.model {
            ContactName::SpringDamper => {
                if c.restitution.is_some() {
                    return Err(FieldError::new(
                        "plant.contact.restitution",
                        "applies to model = \"impulsive\" only",
                    ));
                }
                let k = c.stiffness.unwrap_or(default_k);
                if !(k.is_finite() && k > 0.0) {
                    return Err(FieldError::new(
                        "plant.contact.stiffness",
                        format!("must be positive, got {k}"),
                    ));
                }
                let d = c.damping.unwrap_or(default_c);
                if !(d.is_finite() && d >= 0.0) {
                    return Err(FieldError::new(
                        "plant.contact.damping",
                        format!("must be zero or positive, got {d}"),
                    ));
                }
                Ok(Some(Contact::SpringDamper {
                    stiffness_npm: k,
                    damping_nspm: d,
                }))
            }
            ContactName::Impulsive => {
                if c.stiffness.is_some() || c.damping.is_some() {
                    let f = if c.stiffness.is_some() {
                        "stiffness"
                    } else {
                        "damping"
                    };
                    return Err(FieldError::new(
                        format!("plant.contact.{f}"),
                        "applies to model = \"spring-damper\" only",
                    ));
                }
                let e = c.restitution.unwrap_or(1.0);
                if !(0.0..=1.0).contains(&e) {
                    return Err(FieldError::new(
                        "plant.contact.restitution",
                        format!("must be in [0, 1], got {e}"),
                    ));
                }
                Ok(Some(Contact::Impulsive { restitution: e }))
            }
        }
    }

    fn validate_backlash(&self) -> Result<Option<BacklashParams>, FieldError> {
        let Some(b) = &self.backlash else {
            return Ok(None);
        };
        let joints = self.model.actuated_dofs();
        if b.joint >= joints {
            return Err(FieldError::new(
                "plant.backlash.joint",
                format!(
                    "is {}, model {} has {joints} actuated joint(s), numbered from 0",
                    b.joint,
                    self.model.name()
                ),
            ));
        }
        let check = |field: &str, v: f64, zero_ok: bool| {
            if v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0)) {
                Ok(v)
            } else {
                let what = if zero_ok {
                    "zero or positive"
                } else {
                    "positive"
                };
                Err(FieldError::new(
                    format!("plant.backlash.{field}"),
                    format!("must be {what}, got {v}"),
                ))
            }
        };
        Ok(Some(BacklashParams {
            joint: b.joint,
            width: check("width", b.width, true)?,
            motor_inertia: check("motor_inertia", b.motor_inertia, false)?,
            stiffness: check("stiffness", b.stiffness, false)?,
            damping: check("damping", b.damping.unwrap_or(0.0), true)?,
            encoder: match b.encoder {
                EncoderSideName::Motor => EncoderSide::Motor,
                EncoderSideName::Load => EncoderSide::Load,
            },
        }))
    }

    fn validate_actuator(&self) -> Result<Option<Vec<JointMotor>>, FieldError> {
        let Some(a) = &self.actuator else {
            return Ok(None);
        };
        if a.kind == ActuatorKindName::Direct {
            let given = [
                ("resistance_ohm", a.resistance_ohm.is_some()),
                ("inductance_h", a.inductance_h.is_some()),
                (
                    "torque_constant_nm_per_a",
                    a.torque_constant_nm_per_a.is_some(),
                ),
                ("back_emf_v_s_per_rad", a.back_emf_v_s_per_rad.is_some()),
                ("gear_ratio", a.gear_ratio.is_some()),
                ("rotor_inertia_kgm2", a.rotor_inertia_kgm2.is_some()),
                ("rotor_viscous_nms", a.rotor_viscous_nms.is_some()),
                ("voltage_max_v", a.voltage_max_v.is_some()),
            ];
            if let Some((f, _)) = given.iter().find(|(_, g)| *g) {
                return Err(FieldError::new(
                    format!("plant.actuator.{f}"),
                    "applies to kind = \"dc-motor\" only",
                ));
            }
            return Ok(None);
        }
        let defaults: Vec<JointMotor> = match self.model {
            Preset::Ibm7535 | Preset::Ibm7535Friction | Preset::ArmVertical => {
                vec![JointMotor::ARM_JOINT1, JointMotor::ARM_JOINT2]
            }
            Preset::XyTable => vec![JointMotor::XY_AXIS; 2],
            Preset::LinearMotor => {
                return Err(FieldError::new(
                    "plant.actuator.kind",
                    "\"dc-motor\" is for the arms and the X-Y table: the linear motor's voltage input has its own motor model (52)-(53)",
                ));
            }
        };
        if self.backlash.is_some() {
            return Err(FieldError::new(
                "plant.actuator.kind",
                "\"dc-motor\" with [plant.backlash] is not modelled (the motor would drive the backlash's motor side): use one or the other",
            ));
        }
        let n = defaults.len();
        let mut motors = defaults;
        // (field, value, zero allowed, setter)
        type Set = fn(&mut JointMotor, f64);
        let lists: [(&str, &Option<Vec<f64>>, bool, Set); 8] = [
            ("resistance_ohm", &a.resistance_ohm, false, |m, v| {
                m.resistance_ohm = v
            }),
            ("inductance_h", &a.inductance_h, true, |m, v| {
                m.inductance_h = v
            }),
            (
                "torque_constant_nm_per_a",
                &a.torque_constant_nm_per_a,
                false,
                |m, v| m.torque_constant_nm_per_a = v,
            ),
            (
                "back_emf_v_s_per_rad",
                &a.back_emf_v_s_per_rad,
                false,
                |m, v| m.back_emf_v_s_per_rad = v,
            ),
            ("gear_ratio", &a.gear_ratio, false, |m, v| m.gear_ratio = v),
            ("rotor_inertia_kgm2", &a.rotor_inertia_kgm2, true, |m, v| {
                m.rotor_inertia_kgm2 = v
            }),
            ("rotor_viscous_nms", &a.rotor_viscous_nms, true, |m, v| {
                m.rotor_viscous_nms = v
            }),
            ("voltage_max_v", &a.voltage_max_v, false, |m, v| {
                m.voltage_max_v = v
            }),
        ];
        for (field, list, zero_ok, set) in lists {
            let Some(list) = list else { continue };
            if list.len() != n {
                return Err(FieldError::new(
                    format!("plant.actuator.{field}"),
                    format!(
                        "has {} entries, model {} has {n} inputs",
                        list.len(),
                        self.model.name()
                    ),
                ));
            }
            for (j, &v) in list.iter().enumerate() {
                if !(v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0))) {
                    let what = if zero_ok {
                        "zero or positive"
                    } else {
                        "positive"
                    };
                    return Err(FieldError::new(
                        format!("plant.actuator.{field}[{j}]"),
                        format!("must be {what} and finite, got {v}"),
                    ));
                }
                set(&mut motors[j], v);
            }
        }
        let with_l = motors.iter().filter(|m| m.inductance_h > 0.0).count();
        if with_l != 0 && with_l != n {
            return Err(FieldError::new(
                "plant.actuator.inductance_h",
                "must be zero on every joint (the reduced model, no current states) or positive on every joint (the currents as states), not mixed",
            ));
        }
        Ok(Some(motors))
    }

    fn validate_sensors(&self, outputs: OutputsName) -> Result<SensorConfig, FieldError> {
        let Some(s) = &self.sensors else {
            return Ok(SensorConfig::default());
        };
        let kinds = self.model.output_kinds(outputs);
        let quantum = |field: &str, v: Option<f64>, kind: OutputKind| {
            let Some(v) = v else { return Ok(None) };
            if !kinds.contains(&kind) {
                return Err(FieldError::new(
                    format!("plant.sensors.{field}"),
                    format!("model {} has no {kind:?} output", self.model.name()),
                ));
            }
            if !(v.is_finite() && v > 0.0) {
                return Err(FieldError::new(
                    format!("plant.sensors.{field}"),
                    format!("must be positive, got {v}"),
                ));
            }
            Ok(Some(v))
        };
        let per_rev = quantum(
            "encoder_counts_per_rev",
            s.encoder_counts_per_rev,
            OutputKind::Angle,
        )?;
        let per_m = quantum(
            "encoder_counts_per_m",
            s.encoder_counts_per_m,
            OutputKind::Length,
        )?;
        let force = quantum("force_resolution", s.force_resolution, OutputKind::Force)?;
        Ok(SensorConfig {
            angle_quantum: per_rev.map_or(0.0, |n| std::f64::consts::TAU / n),
            length_quantum: per_m.map_or(0.0, |n| 1.0 / n),
            force_quantum: force.unwrap_or(0.0),
        })
    }
}

/// What the plant process reads of a pair config: `[plant]` strictly; `[controller]` is the
/// controller's and is checked by it.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlantFile {
    plant: RawPlantConfig,
    #[serde(default)]
    #[allow(dead_code)]
    controller: Option<toml::Table>,
    #[serde(default)]
    #[allow(dead_code)]
    design: Option<toml::Table>,
}

/// Parse the plant's part of a pair config from text (`path` is used in messages only).
pub fn parse_plant(path: &Path, text: &str) -> Result<PlantConfig, ConfigError> {
    let file: PlantFile = toml::from_str(text).map_err(|e| parse_error(path, text, &e))?;
    let mut cfg = file.plant.validate().map_err(|e| e.in_file(path))?;
    if let Some(hw) = &mut cfg.hardware {
        hw.config_file = path.to_path_buf();
    }
    Ok(cfg)
}

/// Load and validate the plant's part of a pair config.
pub fn load_plant(path: &Path) -> Result<PlantConfig, ConfigError> {
    parse_plant(path, &read_file(path)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<PlantConfig, String> {
        parse_plant(Path::new("test.toml"), text).map_err(|e| e.to_string())
    }

    const GOOD: &str = r#"
[plant]
model = "ibm7535"
mode = "lockstep"
substeps = 10
x0 = [0.5, -0.3, 0.0, 0.0]
"#;

    #[test]
    fn accepts_a_good_config() {
        let c = parse(GOOD).unwrap();
        assert_eq!(c.mode, PlantMode::Lockstep { substeps: 10 });
        assert_eq!(c.preset, Preset::Ibm7535);
        let rt = parse(
            "[plant]\nmodel = \"ibm7535\"\nmode = \"realtime\"\nstep = \"500us\"\nx0 = [0,0,0,0]\n",
        )
        .unwrap();
        assert_eq!(
            rt.mode,
            PlantMode::Realtime {
                step: Duration::from_micros(500)
            }
        );
    }

    const MOTOR: &str = r#"
[plant]
model = "linear-motor"
mode = "lockstep"
outputs = "full-state"
x0 = [0.0, 0.0, 0.0, 0.0]
"#;

    #[test]
    fn accepts_and_refuses_the_options_naming_the_field() {
        let ok = format!(
            "{MOTOR}[plant.contact]\nmodel = \"impulsive\"\nrestitution = 0.5\n\
             [plant.backlash]\njoint = 0\nwidth = 0.001\nmotor_inertia = 0.2\nstiffness = 1e4\nencoder = \"load\"\n\
             [plant.noise]\nseed = 4\nsystem_intensity = [[1e-6,0,0,0],[0,1e-6,0,0],[0,0,1e-4,0],[0,0,0,1e-4]]\n\
             [plant.sensors]\nencoder_counts_per_m = 1e5\n"
        );
        let c = parse(&ok).unwrap();
        assert_eq!(c.contact, Some(Contact::Impulsive { restitution: 0.5 }));
        assert_eq!(c.n_plant_states(), 6);
        assert_eq!(c.n_outputs(), 4);
        assert!((c.sensors.length_quantum - 1e-5).abs() < 1e-20);
        let cases: &[(String, &str)] = &[
            (
                format!("{MOTOR}[plant.contact]\nmodel = \"impulsive\"\nrestitution = 1.5\n"),
                "plant.contact.restitution",
            ),
            (
                format!("{MOTOR}[plant.contact]\nmodel = \"impulsive\"\nstiffness = 1.0\n"),
                "plant.contact.stiffness",
            ),
            (
                format!("{MOTOR}[plant.contact]\nmodel = \"glue\"\n"),
                "glue",
            ),
            (
                GOOD.to_string() + "[plant.contact]\nmodel = \"impulsive\"\n",
                "plant.contact",
            ),
            (
                format!(
                    "{MOTOR}[plant.backlash]\njoint = 1\nwidth = 0.001\nmotor_inertia = 0.2\nstiffness = 1e4\nencoder = \"load\"\n"
                ),
                "plant.backlash.joint",
            ),
            (
                format!(
                    "{MOTOR}[plant.backlash]\njoint = 0\nwidth = -0.001\nmotor_inertia = 0.2\nstiffness = 1e4\nencoder = \"load\"\n"
                ),
                "plant.backlash.width",
            ),
            (
                format!(
                    "{MOTOR}[plant.backlash]\njoint = 0\nwidth = 0.001\nmotor_inertia = 0.0\nstiffness = 1e4\nencoder = \"load\"\n"
                ),
                "plant.backlash.motor_inertia",
            ),
            (
                format!("{MOTOR}[plant.noise]\nseed = 1\nsystem_intensity = [[1,2],[3,4]]\n"),
                "plant.noise.system_intensity",
            ),
            (
                format!(
                    "{MOTOR}[plant.noise]\nseed = 1\nmeasurement_covariance = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,-1]]\n"
                ),
                "positive semidefinite",
            ),
            (
                format!(
                    "{MOTOR}[plant.noise]\nseed = 1\nsystem_intensity = [[1,0.5,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n"
                ),
                "not symmetric",
            ),
            (
                format!("{MOTOR}[plant.noise]\nseed = 1\nx0_covariance = [[0.01,0],[0,0.01]]\n"),
                "plant.noise.x0_covariance",
            ),
            (
                format!("{MOTOR}[plant.sensors]\nencoder_counts_per_rev = 4096\n"),
                "plant.sensors.encoder_counts_per_rev",
            ),
            (
                format!("{MOTOR}[plant.sensors]\nforce_resolution = 0.01\n"),
                "plant.sensors.force_resolution",
            ),
            (
                GOOD.to_string() + "[plant.sensors]\nencoder_counts_per_rev = 0\n",
                "plant.sensors.encoder_counts_per_rev",
            ),
            (GOOD.replace("x0 =", "outputs = \"all\"\nx0 ="), "all"),
        ];
        for (text, needle) in cases {
            let err = parse(text).expect_err(text);
            assert!(
                err.contains(needle),
                "error {err:?} does not name {needle:?}"
            );
        }
        // The report's own sensors on the linear motor: encoder and force sensor.
        let sensors = parse(&MOTOR.replace("outputs = \"full-state\"\n", "")).unwrap();
        assert_eq!(sensors.n_outputs(), 2);
        let f = parse(
            &(MOTOR.replace("outputs = \"full-state\"\n", "")
                + "[plant.sensors]\nforce_resolution = 0.01\n"),
        );
        assert!((f.unwrap().sensors.force_quantum - 0.01).abs() < 1e-15);
    }

    #[test]
    fn refuses_each_kind_of_bad_value_naming_the_field() {
        let cases: &[(&str, &str)] = &[
            (
                &GOOD.replace("substeps = 10", "substeps = 10\nbogus = 1"),
                "bogus",
            ),
            (
                &GOOD.replace("substeps = 10", "substeps = 0"),
                "plant.substeps",
            ),
            (&GOOD.replace("substeps = 10", "substeps = -3"), "substeps"),
            (&GOOD.replace("\"ibm7535\"", "\"puma560\""), "puma560"),
            (&GOOD.replace("\"lockstep\"", "\"fast\""), "fast"),
            (
                &GOOD.replace("[0.5, -0.3, 0.0, 0.0]", "[0.5, -0.3]"),
                "plant.x0",
            ),
            (
                &GOOD.replace("[0.5, -0.3, 0.0, 0.0]", "[0.5, -0.3, nan, 0.0]"),
                "plant.x0[2]",
            ),
            (
                &GOOD.replace("substeps = 10", "step = \"1ms\""),
                "plant.step",
            ),
            (&GOOD.replace("x0 =", "x_0 ="), "x_0"),
            (&GOOD.replace("[plant]", "[plantt]"), "plantt"),
        ];
        for (text, needle) in cases {
            let err = parse(text).expect_err(text);
            assert!(
                err.contains(needle),
                "error {err:?} does not name {needle:?}"
            );
            assert!(
                err.starts_with("test.toml"),
                "error {err:?} does not name the file"
            );
        }
        let rt =
            "[plant]\nmodel = \"ibm7535\"\nmode = \"realtime\"\nstep = \"0ms\"\nx0 = [0,0,0,0]\n";
        assert!(parse(rt).unwrap_err().contains("plant.step"));
        let rt =
            "[plant]\nmodel = \"ibm7535\"\nmode = \"realtime\"\nstep = \"fast\"\nx0 = [0,0,0,0]\n";
        assert!(parse(rt).unwrap_err().contains("invalid duration"));
    }

    /// The issue-21 cases `check` said ok to: a 1 ns real-time step and `x0 = [1e308, ...]`.
    /// Both are refused naming the field and the documented bound; the bounds themselves pass.
    #[test]
    fn a_step_below_the_minimum_and_an_implausible_x0_are_refused() {
        let rt = |step: &str| {
            format!(
                "[plant]\nmodel = \"ibm7535\"\nmode = \"realtime\"\nstep = \"{step}\"\nx0 = [0,0,0,0]\n"
            )
        };
        let err = parse(&rt("1ns")).unwrap_err();
        assert!(
            err.contains("plant.step") && err.contains("shortest real-time step 10µs"),
            "{err}"
        );
        assert!(parse(&rt("9999ns")).is_err());
        assert!(parse(&rt("10us")).is_ok());
        let err =
            parse(&GOOD.replace("[0.5, -0.3, 0.0, 0.0]", "[1e308, -0.3, 0.0, 0.0]")).unwrap_err();
        assert!(
            err.contains("plant.x0[0]") && err.contains("1e308") && err.contains("1e3"),
            "{err}"
        );
        assert!(parse(&GOOD.replace("[0.5, -0.3, 0.0, 0.0]", "[0.5, -1000.0, 0.0, 0.0]")).is_ok());
        assert!(parse(&GOOD.replace("[0.5, -0.3, 0.0, 0.0]", "[0.5, -1000.5, 0.0, 0.0]")).is_err());
    }

    const DC: &str = "[plant.actuator]\nkind = \"dc-motor\"\n";

    #[test]
    fn the_dc_motor_option_takes_the_presets_motors_and_each_field() {
        let c = parse(&format!("{GOOD}{DC}")).unwrap();
        let m = c.motors.as_ref().unwrap();
        assert_eq!(
            m.as_slice(),
            &[JointMotor::ARM_JOINT1, JointMotor::ARM_JOINT2]
        );
        assert_eq!(c.n_plant_states(), 6);
        assert_eq!(c.input_bounds(), vec![48.0, 48.0]);
        assert_eq!(c.n_outputs(), 4);
        let c = parse(&format!(
            "{GOOD}{DC}inductance_h = [0.0, 0.0]\ngear_ratio = [100, 40]\nvoltage_max_v = [24, 12]\n"
        ))
        .unwrap();
        assert!(!c.has_current_states());
        assert_eq!(c.n_plant_states(), 4);
        assert_eq!(c.input_bounds(), vec![24.0, 12.0]);
        assert_eq!(c.motors.as_ref().unwrap()[1].gear_ratio, 40.0);
        let xy = GOOD.replace("\"ibm7535\"", "\"xy-table\"");
        let c = parse(&format!("{xy}{DC}")).unwrap();
        assert_eq!(c.motors.unwrap(), vec![JointMotor::XY_AXIS; 2]);
        // The model's own inputs.
        assert_eq!(
            parse(&format!("{GOOD}[plant.actuator]\nkind = \"direct\"\n"))
                .unwrap()
                .motors,
            None
        );
    }

    /// `outputs = "full-state"` adds the armature currents where the plant has them (`L > 0`):
    /// the law's state is then 6; the sensors (and the reduced model) publish 4.
    #[test]
    fn full_state_outputs_publish_the_currents_where_there_are_some() {
        use crate::model::Model;
        use crate::presets::{AnyModel, build};
        let xy = GOOD.replace("\"ibm7535\"", "\"xy-table\"");
        let full = parse(&format!(
            "{}{DC}",
            xy.replace("x0 =", "outputs = \"full-state\"\nx0 =")
        ))
        .unwrap();
        assert_eq!((full.n_outputs(), full.n_law_states()), (6, 6));
        let AnyModel::XyTableDcMotorFullState(m) = build(&full) else {
            panic!("the X-Y table with its currents published");
        };
        assert_eq!(m.output_kinds()[4..], [OutputKind::Current; 2]);
        let xd = nalgebra::SVector::<f64, 6>::from_column_slice(&[0.1, 0.2, 0.3, 0.4, 1.5, -2.5]);
        assert_eq!(m.output(&xd), xd);
        let sensors = parse(&format!("{xy}{DC}")).unwrap();
        assert_eq!((sensors.n_outputs(), sensors.n_law_states()), (4, 4));
        assert!(matches!(build(&sensors), AnyModel::XyTableDcMotor(_)));
        let reduced = parse(&format!(
            "{}{DC}inductance_h = [0, 0]\n",
            xy.replace("x0 =", "outputs = \"full-state\"\nx0 =")
        ))
        .unwrap();
        assert_eq!((reduced.n_outputs(), reduced.n_law_states()), (4, 4));
        assert!(matches!(
            build(&reduced),
            AnyModel::XyTableDcMotorReduced(_)
        ));
    }

    /// (e) Every defect of `[plant.actuator]` is refused naming its field.
    #[test]
    fn dc_motor_errors_name_the_field() {
        let motor = MOTOR.replace("outputs = \"full-state\"\n", "");
        let backlash = "[plant.backlash]\njoint = 0\nwidth = 0.001\nmotor_inertia = 0.2\nstiffness = 1e4\nencoder = \"load\"\n";
        let cases: &[(String, &str)] = &[
            (
                format!("{GOOD}{DC}resistance_ohm = [1.0]\n"),
                "plant.actuator.resistance_ohm",
            ),
            (
                format!("{GOOD}{DC}resistance_ohm = [1.0, 0.0]\n"),
                "plant.actuator.resistance_ohm[1]",
            ),
            (
                format!("{GOOD}{DC}inductance_h = [-1e-3, 1e-3]\n"),
                "plant.actuator.inductance_h[0]",
            ),
            (
                format!("{GOOD}{DC}inductance_h = [0.0, 1e-3]\n"),
                "plant.actuator.inductance_h",
            ),
            (
                format!("{GOOD}{DC}torque_constant_nm_per_a = [0.1, nan]\n"),
                "plant.actuator.torque_constant_nm_per_a[1]",
            ),
            (
                format!("{GOOD}{DC}back_emf_v_s_per_rad = [0.0, 0.1]\n"),
                "plant.actuator.back_emf_v_s_per_rad[0]",
            ),
            (
                format!("{GOOD}{DC}gear_ratio = [-50, 30]\n"),
                "plant.actuator.gear_ratio[0]",
            ),
            (
                format!("{GOOD}{DC}rotor_inertia_kgm2 = [-1, 0]\n"),
                "plant.actuator.rotor_inertia_kgm2[0]",
            ),
            (
                format!("{GOOD}{DC}rotor_viscous_nms = [0, -1]\n"),
                "plant.actuator.rotor_viscous_nms[1]",
            ),
            (
                format!("{GOOD}{DC}voltage_max_v = [48, 0]\n"),
                "plant.actuator.voltage_max_v[1]",
            ),
            (format!("{GOOD}{DC}resistance = [1, 1]\n"), "resistance"),
            (
                format!("{GOOD}[plant.actuator]\nkind = \"stepper\"\n"),
                "stepper",
            ),
            (
                format!("{GOOD}[plant.actuator]\nkind = \"direct\"\ngear_ratio = [1, 1]\n"),
                "plant.actuator.gear_ratio",
            ),
            (format!("{motor}{DC}"), "plant.actuator.kind"),
            (format!("{GOOD}{backlash}{DC}"), "plant.actuator.kind"),
        ];
        for (text, needle) in cases {
            let err = parse(text).expect_err(text);
            assert!(
                err.contains(needle),
                "error {err:?} does not name {needle:?}"
            );
        }
    }

    /// (d) A plant step that makes RK4 unstable on the electrical pole `-R/L` is refused,
    /// naming the inductance, the step's field and the numbers; the limit itself passes.
    #[test]
    fn a_step_unstable_on_the_electrical_pole_is_refused() {
        let rt = |step: &str, l: &str| {
            format!(
                "[plant]\nmodel = \"ibm7535\"\nmode = \"realtime\"\nstep = \"{step}\"\nx0 = [0,0,0,0]\n{DC}inductance_h = [{l}, {l}]\n"
            )
        };
        // L/R = 2 ms: the limit is 5.571 ms.
        assert!(parse(&rt("5ms", "2e-3")).is_ok());
        let err = parse(&rt("6ms", "2e-3")).unwrap_err();
        assert!(
            err.contains("plant.actuator.inductance_h[0]")
                && err.contains("plant.step")
                && err.contains("2.000 ms")
                && err.contains("6.000 ms")
                && err.contains("2.785")
                && err.contains("5.571 ms")
                && err.contains("inductance_h = 0"),
            "{err}"
        );
        // The reduced model has no electrical pole: any step.
        assert!(parse(&rt("100ms", "0")).is_ok());
        // The lock-step step (period / substeps) is the controller's check, same function.
        let c = parse(&format!("{GOOD}{DC}inductance_h = [1e-4, 1e-4]\n")).unwrap();
        assert!(c.check_step(2.7e-4, "plant.substeps").is_ok());
        let err = c.check_step(2.9e-4, "plant.substeps").unwrap_err();
        let err = format!("{}: {}", err.field, err.reason);
        assert!(
            err.contains("plant.actuator.inductance_h[0]") && err.contains("plant.substeps"),
            "{err}"
        );
    }

    #[test]
    fn substeps_beyond_the_bound_are_refused() {
        let err = parse(&GOOD.replace("substeps = 10", "substeps = 4000000000")).unwrap_err();
        assert_eq!(
            err,
            "test.toml: field `plant.substeps`: 4000000000 is more than 100000 sub-steps an interval"
        );
        assert!(parse(&GOOD.replace("substeps = 10", "substeps = 100000")).is_ok());
    }

    #[test]
    fn true_state_every_is_a_duration_the_simulated_plant_takes() {
        let with = |v: &str| parse(&GOOD.replace("x0 =", &format!("true_state_every = {v}\nx0 =")));
        assert_eq!(
            with("\"10ms\"").unwrap().true_state_every_ns,
            Some(10_000_000)
        );
        assert_eq!(parse(GOOD).unwrap().true_state_every_ns, None);
        let err = with("\"10us\"").unwrap_err();
        assert!(
            err.contains("field `plant.true_state_every`") && err.contains("finer than"),
            "{err}"
        );
        let err = with("\"2s\"").unwrap_err();
        assert!(
            err.contains("plant.true_state_every") && err.contains("1 s"),
            "{err}"
        );
        // A hardware plant has no true state.
        let hil = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/xy-hil-loopback.toml"),
        )
        .unwrap()
        .replacen("[plant]\n", "[plant]\ntrue_state_every = \"10ms\"\n", 1);
        let err = parse_plant(Path::new("hil.toml"), &hil)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("plant.true_state_every") && err.contains("hardware"),
            "{err}"
        );
    }
}
