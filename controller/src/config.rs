//! A pair config: `[plant]` (read by the plant process too) and `[controller]`, validated into
//! typed values. Every table denies unknown fields; an error names the file and the field.

use design::spec::{DesignSpec, RawDesign};
use nalgebra::SVector;
use plant_model::config::{
    ConfigError, FieldError, PlantConfig, PlantMode, RawPlantConfig, de_duration, de_opt_duration,
    parse_error, read_file,
};
use runtime::tick::{
    DEFAULT_ARM_AFTER_SAMPLES, DEFAULT_SAMPLE_AGE_PERIODS, DEFAULT_STALE_TICKS, FaultLimits,
};
use serde::Deserialize;
use std::num::NonZeroU64;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The whole file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPairConfig {
    pub plant: RawPlantConfig,
    pub controller: RawControllerConfig,
    /// How to design the gain table a `kind = "table"` schedule runs.
    #[serde(default)]
    pub design: Option<RawDesign>,
}

/// `[controller]` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawControllerConfig {
    /// Sampling period, e.g. `"10ms"`.
    #[serde(deserialize_with = "de_duration")]
    pub period: Duration,
    /// How long the scheduled motion runs (after the approach), e.g. `"3s"`.
    #[serde(deserialize_with = "de_duration")]
    pub duration: Duration,
    /// Actuator bounds the law clamps to, `|u_i| <= u_max[i]`, in the model's input units
    /// (N m for the arms).
    pub u_max: Vec<f64>,
    /// How long to wait for the plant's bus before giving up (default 10 s).
    #[serde(default, deserialize_with = "de_opt_duration")]
    pub bus_timeout: Option<Duration>,
    pub schedule: RawSchedule,
    /// Bring the plant to the reference's initial state before the motion.
    #[serde(default)]
    pub approach: Option<RawApproach>,
    /// Real-time set-up of the loop thread (mlockall, SCHED_FIFO, CPU) and its wait (spin).
    #[serde(default)]
    pub rt: Option<RawControllerRt>,
    /// Period swaps at motion times (`[[controller.swap]]`), to another period of the table.
    #[serde(default)]
    pub swap: Vec<RawSwap>,
    /// Fault detection and the safe action (`[controller.faults]`).
    #[serde(default)]
    pub faults: Option<RawFaults>,
}

/// `[controller.rt]`: the loop thread's real-time set-up (the fields of `[plant.rt]`,
/// [`bus::rtsetup::RtRequest`]) and, the controller's only, how it waits for a deadline.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawControllerRt {
    /// Lock all current and future pages in memory.
    #[serde(default)]
    pub mlockall: bool,
    /// SCHED_FIFO with this priority (1-99).
    #[serde(default)]
    pub priority: Option<u8>,
    /// Pin the loop thread to this CPU.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Refuse to run when a step asked for is refused (`--require-rt`).
    #[serde(default)]
    pub require: bool,
    /// Real time: sleep (`clock_nanosleep`) to each deadline minus this, then spin on the clock
    /// to the deadline, e.g. `"30us"` (default: no spin, sleep to the deadline).
    #[serde(default, deserialize_with = "de_opt_duration")]
    pub spin: Option<Duration>,
    /// Real time: how long past its deadline a tick waits for the plant's sample of that
    /// instant (an on-grid plant publishes it there), e.g. `"200us"` (default: a quarter of
    /// the period). Positive, shorter than the period and every swap's.
    #[serde(default, deserialize_with = "de_opt_duration")]
    pub sample_wait: Option<Duration>,
}

impl RawControllerRt {
    /// The real-time set-up as `bus::rtsetup` applies it.
    pub fn request(&self) -> bus::rtsetup::RtRequest {
        bus::rtsetup::RtRequest {
            mlockall: self.mlockall,
            priority: self.priority,
            cpu: self.cpu,
            require: self.require,
        }
    }

    /// The spin: `0 <= spin < period`, and shorter than every period a scripted swap runs
    /// (a spin of a whole period would never sleep).
    fn spin(&self, period: Duration, swaps: &[RawSwap]) -> Result<Duration, FieldError> {
        let spin = self.spin.unwrap_or(Duration::ZERO);
        if spin >= period {
            return Err(FieldError::new(
                "controller.rt.spin",
                format!(
                    "{spin:?} is not shorter than the period {period:?} (controller.period): the loop would spin instead of sleeping"
                ),
            ));
        }
        if let Some((i, s)) = swaps
            .iter()
            .enumerate()
            .find(|(_, s)| !s.period.is_zero() && spin >= s.period)
        {
            return Err(FieldError::new(
                "controller.rt.spin",
                format!(
                    "{spin:?} is not shorter than the period {:?} of controller.swap[{i}]",
                    s.period
                ),
            ));
        }
        Ok(spin)
    }

    /// The sample wait: `0 < wait < period` and every scripted swap's period.
    fn sample_wait(
        &self,
        period: Duration,
        swaps: &[RawSwap],
    ) -> Result<Option<Duration>, FieldError> {
        let Some(wait) = self.sample_wait else {
            return Ok(None);
        };
        let shortest = swaps
            .iter()
            .map(|s| s.period)
            .filter(|p| !p.is_zero())
            .fold(period, Duration::min);
        if wait.is_zero() || wait >= shortest {
            return Err(FieldError::new(
                "controller.rt.sample_wait",
                format!(
                    "{wait:?} is not between 0 and the shortest period {shortest:?} (controller.period, controller.swap): a tick would wait past the next deadline"
                ),
            ));
        }
        Ok(Some(wait))
    }
}

/// `[controller.faults]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFaults {
    /// Consecutive ticks without a fresh sample that trip the controller (default 3).
    #[serde(default)]
    pub stale_ticks: Option<u32>,
    /// A sample older than this at its tick is stale (default three periods; real time only).
    #[serde(default, deserialize_with = "de_opt_duration")]
    pub max_sample_age: Option<Duration>,
    /// Per-state following-error limit during the motion, SI units (default none).
    #[serde(default)]
    pub following_error: Option<Vec<f64>>,
    /// `"zero-torque"` (default: commands flagged TRIP, the drive's stop category 0) or
    /// `"disable"` (commands flagged DISABLED: the drive stands still).
    #[serde(default)]
    pub safe_action: Option<String>,
    /// `arm` needs this many consecutive valid (fresh, finite) samples (default 3).
    #[serde(default)]
    pub arm_after_samples: Option<u32>,
}

/// A validated `[controller.faults]`.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultsConfig {
    pub stale_ticks: u32,
    pub max_sample_age: Duration,
    pub following_error: Option<Vec<f64>>,
    pub safe_action: runtime::tick::SafeAction,
    pub arm_after_samples: u32,
}

impl FaultsConfig {
    /// The runtime's fault limits for a model of `NX` states (the following-error limits have
    /// its size, checked at validation). In lock-step plant time is not wall time: a sample's
    /// age says nothing there, and none is too old.
    pub fn limits<const NX: usize>(&self, mode: PlantMode) -> FaultLimits<NX> {
        FaultLimits {
            stale_ticks: self.stale_ticks,
            max_sample_age_ns: match mode {
                PlantMode::Realtime { .. } => self.max_sample_age.as_nanos() as u64,
                PlantMode::Lockstep { .. } => u64::MAX,
            },
            following_error: self
                .following_error
                .as_ref()
                .map(|v| SVector::<f64, NX>::from_iterator(v.iter().copied())),
            safe_action: self.safe_action,
            arm_after_samples: self.arm_after_samples,
        }
    }
}

/// `[[controller.swap]]`: at motion time `at`, swap to the table of `period`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSwap {
    #[serde(deserialize_with = "de_duration")]
    pub at: Duration,
    #[serde(deserialize_with = "de_duration")]
    pub period: Duration,
}

/// `[controller.schedule]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "lowercase")]
pub enum RawSchedule {
    /// A constant-gain set-point regulator `u = u_ff - K (x - x_ref)`.
    Setpoint {
        x_ref: Vec<f64>,
        /// Feed-forward (equilibrium) input; zeros when absent.
        #[serde(default)]
        u_ff: Option<Vec<f64>>,
        /// Gain `K`, one row per input, one column per state.
        gain: Vec<Vec<f64>>,
    },
    /// A designed gain table (`controller design`, or designed by `launch` from `[design]`).
    Table {
        /// The table file (default: `[design].table`); relative to the config's directory.
        #[serde(default)]
        file: Option<PathBuf>,
        /// Apply the table's feed-forward only, without feedback or estimator (the ideal input
        /// open loop, as in the thesis' LQG chapter, Fig. 9). Default false.
        #[serde(default)]
        open_loop: bool,
    },
}

/// `[controller.approach]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawApproach {
    /// Largest absolute state error (per state, SI units) counted as arrived.
    pub tolerance: f64,
    /// Consecutive ticks within tolerance before the motion starts (default 5).
    #[serde(default)]
    pub settle_ticks: Option<u32>,
    /// Give up (and stop) when not arrived after this long, e.g. `"5s"`.
    #[serde(deserialize_with = "de_duration")]
    pub timeout: Duration,
}

pub use runtime::schedule::SetpointConfig;

#[derive(Debug, Clone, PartialEq)]
pub enum ScheduleConfig {
    Setpoint(SetpointConfig),
    /// A gain table file; designed from `PairConfig::design` when missing or stale.
    Table {
        file: PathBuf,
        open_loop: bool,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApproachConfig {
    pub tolerance: f64,
    pub settle_ticks: u32,
    pub timeout: Duration,
    /// `timeout` in ticks of the period (rounded down).
    pub timeout_ticks: u64,
}

/// A validated `[controller]`: checked, typed values, each derived figure computed here once.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// The sampling period, ns (positive, on the plant's step grid in real time).
    pub period_ns: NonZeroU64,
    /// The scheduled motion's length.
    pub duration: Duration,
    /// Ticks of the scheduled motion: `duration / period`, rounded down (at least 1).
    pub motion_ticks: u64,
    pub u_max: Vec<f64>,
    pub bus_timeout: Duration,
    pub schedule: ScheduleConfig,
    pub approach: Option<ApproachConfig>,
    pub rt: bus::rtsetup::RtRequest,
    /// `[controller.rt] spin`: sleep to each deadline minus this, then spin on the clock (zero:
    /// no spin). Shorter than the period.
    pub spin: Duration,
    /// `[controller.rt] sample_wait` (`None`: the runtime's default, a quarter of the period
    /// up to 1 ms).
    pub sample_wait: Option<Duration>,
    /// Scripted period swaps, by motion time.
    pub swaps: Vec<runtime::swap::ScriptedSwap>,
    pub faults: FaultsConfig,
}

/// A validated pair config.
#[derive(Debug, Clone, PartialEq)]
pub struct PairConfig {
    /// The file it came from (the plant process is started on the same file).
    pub path: PathBuf,
    pub plant: PlantConfig,
    pub controller: ControllerConfig,
    pub design: Option<DesignSpec>,
}

impl ControllerConfig {
    /// The sampling period.
    pub fn period(&self) -> Duration {
        Duration::from_nanos(self.period_ns.get())
    }
}

pub const DEFAULT_BUS_TIMEOUT: Duration = Duration::from_secs(10);
pub const DEFAULT_SETTLE_TICKS: u32 = 5;

fn check_vector(field: &str, v: &[f64], len: usize, what: &str) -> Result<(), FieldError> {
    if v.len() != len {
        return Err(FieldError::new(
            field,
            format!("has {} entries, expected {len} ({what})", v.len()),
        ));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(FieldError::new(format!("{field}[{i}]"), "must be finite"));
    }
    Ok(())
}

impl RawControllerConfig {
    pub fn validate(&self, plant: &PlantConfig) -> Result<ControllerConfig, FieldError> {
        let nx = plant.n_law_states();
        let nu = plant.preset.n_inputs();
        let model = plant.preset.name();
        if self.period.is_zero() {
            return Err(FieldError::new("controller.period", "must be positive"));
        }
        if let PlantMode::Lockstep { substeps } = plant.mode {
            plant.check_step(
                self.period.as_secs_f64() / f64::from(substeps),
                "plant.substeps",
            )?;
        }
        if self.period.as_nanos() > u128::from(u64::MAX) {
            return Err(FieldError::new("controller.period", "is too long"));
        }
        if let PlantMode::Realtime { step } = plant.mode
            && self.period < step
        {
            return Err(FieldError::new(
                "controller.period",
                format!(
                    "{:?} is shorter than the plant's step {step:?}: the controller would see the same sample twice",
                    self.period
                ),
            ));
        }
        if let PlantMode::Realtime { step } = plant.mode
            && !self.period.as_nanos().is_multiple_of(step.as_nanos())
        {
            return Err(FieldError::new(
                "controller.period",
                format!(
                    "{:?} is not a multiple of the plant's step {step:?} (plant.step): the plant publishes a sample on its step grid only, so the samples' age would vary from tick to tick",
                    self.period
                ),
            ));
        }
        if self.duration < self.period {
            return Err(FieldError::new(
                "controller.duration",
                format!(
                    "{:?} is shorter than one period ({:?})",
                    self.duration, self.period
                ),
            ));
        }
        // Positive and at most u64::MAX ns: checked above.
        let period_ns = NonZeroU64::new(self.period.as_nanos() as u64)
            .ok_or_else(|| FieldError::new("controller.period", "must be positive"))?;
        check_vector(
            "controller.u_max",
            &self.u_max,
            nu,
            &format!("one per input of {model}"),
        )?;
        if let Some(i) = self.u_max.iter().position(|b| *b <= 0.0) {
            return Err(FieldError::new(
                format!("controller.u_max[{i}]"),
                format!("must be positive (a bound |u| <= b), got {}", self.u_max[i]),
            ));
        }
        let bus_timeout = self.bus_timeout.unwrap_or(DEFAULT_BUS_TIMEOUT);
        if bus_timeout.is_zero() {
            return Err(FieldError::new(
                "controller.bus_timeout",
                "must be positive",
            ));
        }
        let schedule = match &self.schedule {
            RawSchedule::Setpoint { x_ref, u_ff, gain } => {
                let states = format!("one per state of {model}");
                check_vector("controller.schedule.x_ref", x_ref, nx, &states)?;
                let u_ff = u_ff.clone().unwrap_or_else(|| vec![0.0; nu]);
                check_vector("controller.schedule.u_ff", &u_ff, nu, "one per input")?;
                if let Some(i) = (0..nu).find(|&i| u_ff[i].abs() > self.u_max[i]) {
                    return Err(FieldError::new(
                        format!("controller.schedule.u_ff[{i}]"),
                        format!(
                            "{} is beyond the bound u_max[{i}] = {}",
                            u_ff[i], self.u_max[i]
                        ),
                    ));
                }
                if gain.len() != nu {
                    return Err(FieldError::new(
                        "controller.schedule.gain",
                        format!(
                            "has {} rows, expected {nu} (one per input of {model})",
                            gain.len()
                        ),
                    ));
                }
                for (r, row) in gain.iter().enumerate() {
                    check_vector(
                        &format!("controller.schedule.gain[{r}]"),
                        row,
                        nx,
                        "one column per state",
                    )?;
                }
                ScheduleConfig::Setpoint(SetpointConfig {
                    x_ref: x_ref.clone(),
                    u_ff,
                    gain: gain.clone(),
                })
            }
            // The file is resolved, and checked against [design], in `parse_pair`.
            RawSchedule::Table { file, open_loop } => ScheduleConfig::Table {
                file: file.clone().unwrap_or_default(),
                open_loop: *open_loop,
            },
        };
        let approach = match &self.approach {
            None => None,
            Some(a) => {
                if !(a.tolerance.is_finite() && a.tolerance > 0.0) {
                    return Err(FieldError::new(
                        "controller.approach.tolerance",
                        format!("must be positive and finite, got {}", a.tolerance),
                    ));
                }
                let settle_ticks = a.settle_ticks.unwrap_or(DEFAULT_SETTLE_TICKS);
                if settle_ticks == 0 {
                    return Err(FieldError::new(
                        "controller.approach.settle_ticks",
                        "must be at least 1",
                    ));
                }
                if a.timeout < self.period {
                    return Err(FieldError::new(
                        "controller.approach.timeout",
                        "is shorter than one period",
                    ));
                }
                Some(ApproachConfig {
                    tolerance: a.tolerance,
                    settle_ticks,
                    timeout: a.timeout,
                    timeout_ticks: (a.timeout.as_nanos() / self.period.as_nanos()) as u64,
                })
            }
        };
        let raw_rt = self.rt.clone().unwrap_or_default();
        let rt = raw_rt.request();
        rt.validate("controller.rt")?;
        let spin = raw_rt.spin(self.period, &self.swap)?;
        let sample_wait = raw_rt.sample_wait(self.period, &self.swap)?;
        let mut swaps = Vec::with_capacity(self.swap.len());
        for (i, s) in self.swap.iter().enumerate() {
            if s.period.is_zero() {
                return Err(FieldError::new(
                    format!("controller.swap[{i}].period"),
                    "must be positive",
                ));
            }
            if let PlantMode::Realtime { step } = plant.mode
                && !s.period.as_nanos().is_multiple_of(step.as_nanos())
            {
                return Err(FieldError::new(
                    format!("controller.swap[{i}].period"),
                    format!(
                        "{:?} is not a multiple of the plant's step {step:?} (plant.step)",
                        s.period
                    ),
                ));
            }
            if s.at > self.duration {
                return Err(FieldError::new(
                    format!("controller.swap[{i}].at"),
                    format!(
                        "{:?} is after the end of the motion ({:?})",
                        s.at, self.duration
                    ),
                ));
            }
            if !matches!(self.schedule, RawSchedule::Table { .. }) {
                return Err(FieldError::new(
                    format!("controller.swap[{i}]"),
                    "a swap needs a gain table with several periods (kind = \"table\")",
                ));
            }
            swaps.push(runtime::swap::ScriptedSwap {
                at_ns: s.at.as_nanos() as u64,
                period_ns: s.period.as_nanos() as u64,
            });
        }
        let f = self.faults.clone().unwrap_or(RawFaults {
            stale_ticks: None,
            max_sample_age: None,
            following_error: None,
            safe_action: None,
            arm_after_samples: None,
        });
        let stale_ticks = f.stale_ticks.unwrap_or(DEFAULT_STALE_TICKS);
        if stale_ticks == 0 {
            return Err(FieldError::new(
                "controller.faults.stale_ticks",
                "must be at least 1",
            ));
        }
        let max_sample_age = f
            .max_sample_age
            .unwrap_or(self.period * DEFAULT_SAMPLE_AGE_PERIODS);
        if max_sample_age.is_zero() {
            return Err(FieldError::new(
                "controller.faults.max_sample_age",
                "must be positive",
            ));
        }
        let n = plant.n_law_states();
        if let Some(fe) = &f.following_error {
            if fe.len() != n {
                return Err(FieldError::new(
                    "controller.faults.following_error",
                    format!("has {} entries, the model has {n} states", fe.len()),
                ));
            }
            if let Some(i) = fe.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(FieldError::new(
                    format!("controller.faults.following_error[{i}]"),
                    format!("a limit must be positive and finite, got {}", fe[i]),
                ));
            }
        }
        let safe_action = match f.safe_action.as_deref() {
            None | Some("zero-torque") => runtime::tick::SafeAction::ZeroTorque,
            Some("disable") => runtime::tick::SafeAction::Disable,
            Some(other) => {
                return Err(FieldError::new(
                    "controller.faults.safe_action",
                    format!("{other:?} is not \"zero-torque\" or \"disable\""),
                ));
            }
        };
        let arm_after_samples = match f.arm_after_samples {
            None => DEFAULT_ARM_AFTER_SAMPLES,
            Some(0) => {
                return Err(FieldError::new(
                    "controller.faults.arm_after_samples",
                    "must be at least 1 (arm needs a measured state)",
                ));
            }
            Some(n) => n,
        };
        let faults = FaultsConfig {
            stale_ticks,
            max_sample_age,
            following_error: f.following_error.clone(),
            safe_action,
            arm_after_samples,
        };
        Ok(ControllerConfig {
            rt,
            spin,
            sample_wait,
            swaps,
            faults,
            period_ns,
            duration: self.duration,
            motion_ticks: (self.duration.as_nanos() / u128::from(period_ns.get())) as u64,
            u_max: self.u_max.clone(),
            bus_timeout,
            schedule,
            approach,
        })
    }
}

/// Parse and validate a pair config from text (`path` is used in messages and kept).
pub fn parse_pair(path: &Path, text: &str) -> Result<PairConfig, ConfigError> {
    let raw: RawPairConfig = toml::from_str(text).map_err(|e| parse_error(path, text, &e))?;
    let plant = raw.plant.validate().map_err(|e| e.in_file(path))?;
    let mut controller = raw
        .controller
        .validate(&plant)
        .map_err(|e| e.in_file(path))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let design = raw
        .design
        .as_ref()
        .map(|d| d.validate(&plant, base))
        .transpose()
        .map_err(|e| e.in_file(path))?;
    // A real-time plant samples on its step grid: every period the run may swap to is on it.
    if let (Some(d), PlantMode::Realtime { step }) = (&design, plant.mode)
        && let Some(p) = d
            .periods_ns
            .iter()
            .find(|p| !u128::from(**p).is_multiple_of(step.as_nanos()))
    {
        return Err(FieldError::new(
            "design.periods",
            format!(
                "{:?} is not a multiple of the plant's step {step:?} (plant.step): a swap to it would sample off the plant's grid",
                Duration::from_nanos(*p)
            ),
        )
        .in_file(path));
    }
    // So is every interval of an unequally sampled period.
    if let (Some(d), PlantMode::Realtime { step }) = (&design, plant.mode)
        && let Some((i, seg)) = d
            .intervals
            .iter()
            .enumerate()
            .find(|(_, s)| !u128::from(s.interval_ns).is_multiple_of(step.as_nanos()))
    {
        return Err(FieldError::new(
            format!("design.intervals[{i}].interval"),
            format!(
                "{:?} is not a multiple of the plant's step {step:?} (plant.step): it would sample off the plant's grid",
                Duration::from_nanos(seg.interval_ns)
            ),
        )
        .in_file(path));
    }
    // The law reads the full state unless a table's estimator reads the outputs.
    let nx = plant.n_law_states();
    let estimator = matches!(
        &design,
        Some(d) if matches!(
            d.kind,
            design::spec::DesignKind::Lqg | design::spec::DesignKind::SoftContact
        )
    );
    let table_file_only =
        matches!(controller.schedule, ScheduleConfig::Table { .. }) && design.is_none();
    if !estimator && !table_file_only && plant.n_outputs() != nx {
        return Err(FieldError::new(
            "plant.outputs",
            format!(
                "model {} publishes {} outputs with these sensors; this law needs the full state ({nx}): set outputs = \"full-state\", or use an LQG table whose estimator reads them",
                plant.preset.name(),
                plant.n_outputs()
            ),
        )
        .in_file(path));
    }
    if estimator && controller.approach.is_some() {
        return Err(FieldError::new(
            "controller.approach",
            "the approach regulates the measured full state; an LQG or soft-contact scenario starts at the ideal response's initial state instead",
        )
        .in_file(path));
    }
    if let ScheduleConfig::Table { file, .. } = &mut controller.schedule {
        let period_ns = controller.period_ns.get();
        match &design {
            Some(d) => {
                if file.as_os_str().is_empty() {
                    *file = d.table.clone();
                } else {
                    *file = base.join(&*file);
                }
                for (i, s) in controller.swaps.iter().enumerate() {
                    if !d.periods_ns.contains(&s.period_ns) {
                        return Err(FieldError::new(
                            format!("controller.swap[{i}].period"),
                            format!(
                                "{} ms is not one of the design's periods ({})",
                                s.period_ns as f64 * 1e-6,
                                d.periods_ns
                                    .iter()
                                    .map(|p| format!("{} ms", *p as f64 * 1e-6))
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            ),
                        )
                        .in_file(path));
                    }
                }
                if !d.periods_ns.contains(&period_ns) {
                    return Err(FieldError::new(
                        "controller.period",
                        format!(
                            "{:?} is not one of the design's periods ({})",
                            controller.period(),
                            d.periods_ns
                                .iter()
                                .map(|p| format!("{} ms", *p as f64 * 1e-6))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    )
                    .in_file(path));
                }
            }
            None if file.as_os_str().is_empty() => {
                return Err(FieldError::new(
                    "controller.schedule.file",
                    "kind = \"table\" needs a file, or a [design] section to design it",
                )
                .in_file(path));
            }
            None => *file = base.join(&*file),
        }
    } else if design.is_some() {
        return Err(
            FieldError::new("design", "is only used by a schedule of kind = \"table\"")
                .in_file(path),
        );
    }
    Ok(PairConfig {
        path: path.to_path_buf(),
        plant,
        controller,
        design,
    })
}

/// Load and validate a pair config. Besides [`parse_pair`], the files it names are checked
/// where nothing can make them: a table schedule without `[design]` needs its table file.
pub fn load_pair(path: &Path) -> Result<PairConfig, ConfigError> {
    let cfg = parse_pair(path, &read_file(path)?)?;
    if let ScheduleConfig::Table { file, .. } = &cfg.controller.schedule
        && cfg.design.is_none()
        && !file.is_file()
    {
        let why = match std::fs::metadata(file) {
            Ok(_) => "is not a regular file".to_string(),
            Err(e) => format!("cannot be read: {e}"),
        };
        return Err(FieldError::new(
            "controller.schedule.file",
            format!(
                "the gain table {} {why} (without a [design] section nothing can design it: run `controller design`, or add [design])",
                file.display()
            ),
        )
        .in_file(path));
    }
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const GOOD: &str = r#"
[plant]
model = "ibm7535"
mode = "lockstep"
substeps = 10
x0 = [0.3, -0.2, 0.0, 0.0]

[controller]
period = "10ms"
duration = "2s"
u_max = [25.0, 9.0]

[controller.schedule]
kind = "setpoint"
x_ref = [0.0, 0.0, 0.0, 0.0]
gain = [[100.0, 0.0, 20.0, 0.0], [0.0, 30.0, 0.0, 5.0]]

[controller.approach]
tolerance = 0.01
timeout = "5s"
"#;

    fn parse(text: &str) -> Result<PairConfig, String> {
        parse_pair(Path::new("pair.toml"), text).map_err(|e| e.to_string())
    }

    #[test]
    fn accepts_a_good_config() {
        let c = parse(GOOD).unwrap();
        assert_eq!(c.controller.period(), Duration::from_millis(10));
        assert_eq!(c.controller.period_ns.get(), 10_000_000);
        assert_eq!(
            c.controller.approach.unwrap().settle_ticks,
            DEFAULT_SETTLE_TICKS
        );
        let ScheduleConfig::Setpoint(s) = &c.controller.schedule else {
            panic!("not a set-point schedule")
        };
        assert_eq!(s.u_ff, vec![0.0, 0.0]);
    }

    /// `[controller.rt] spin`: none by default; a duration with a unit, `0 <= spin < period`
    /// (and below a swap's period), refused naming the field; `[plant.rt]` has no spin.
    #[test]
    fn controller_rt_spin_is_validated_and_the_plant_has_none() {
        let rt = |body: &str| {
            GOOD.replace(
                "[controller.schedule]",
                &format!("[controller.rt]\n{body}\n\n[controller.schedule]"),
            )
        };
        assert_eq!(parse(GOOD).unwrap().controller.spin, Duration::ZERO);
        let c = parse(&rt("priority = 10\nspin = \"30us\""))
            .unwrap()
            .controller;
        assert_eq!(c.spin, Duration::from_micros(30));
        assert_eq!(c.sample_wait, None);
        let w = parse(&rt("sample_wait = \"300us\"")).unwrap().controller;
        assert_eq!(w.sample_wait, Some(Duration::from_micros(300)));
        for bad in [
            "sample_wait = \"0s\"",
            "sample_wait = \"10ms\"",
            "sample_wait = 3",
        ] {
            let e = parse(&rt(bad)).unwrap_err().to_string();
            assert!(e.contains("sample_wait"), "{bad}: {e}");
        }
        assert_eq!(c.rt.priority, Some(10));
        assert_eq!(
            parse(&rt("spin = \"0s\"")).unwrap().controller.spin,
            Duration::ZERO
        );
        assert_eq!(
            parse(&rt("spin = \"9999us\"")).unwrap().controller.spin,
            Duration::from_micros(9999)
        );
        for (body, needles) in [
            (
                "spin = \"10ms\"",
                &[
                    "pair.toml",
                    "`controller.rt.spin`",
                    "not shorter than the period 10ms",
                ][..],
            ),
            (
                "spin = \"1s\"",
                &["`controller.rt.spin`", "not shorter"][..],
            ),
            (
                "spin = \"-30us\"",
                &["pair.toml", "spin = \"-30us\"", "negative"][..],
            ),
            (
                "spin = \"30\"",
                &["pair.toml", "spin = \"30\"", "invalid duration"][..],
            ),
            ("spin = 30", &["pair.toml", "spin = 30", "invalid type"][..]),
        ] {
            let e = parse(&rt(body)).unwrap_err();
            for n in needles {
                assert!(e.contains(n), "{body}: {n:?} not in {e}");
            }
        }
        let plant = GOOD.replace(
            "[controller]",
            "[plant.rt]\nspin = \"30us\"\n\n[controller]",
        );
        let e = parse(&plant).unwrap_err();
        assert!(e.contains("unknown field `spin`"), "{e}");
        // The line of `[plant.rt]`'s `spin` (GOOD starts with a newline).
        assert!(e.contains("line 9") && e.contains("pair.toml"), "{e}");
    }

    #[test]
    fn refuses_each_kind_of_bad_config_naming_the_field() {
        let cases: &[(&str, &str, &str)] = &[
            ("duration = \"2s\"", "duration = \"2s\"\nspeed = 3", "speed"),
            ("period = \"10ms\"", "period = \"0ms\"", "controller.period"),
            ("period = \"10ms\"", "period = \"-10ms\"", "period"),
            ("period = \"10ms\"", "period = 10", "period"),
            (
                "duration = \"2s\"",
                "duration = \"1ms\"",
                "controller.duration",
            ),
            (
                "u_max = [25.0, 9.0]",
                "u_max = [25.0, -9.0]",
                "controller.u_max[1]",
            ),
            ("u_max = [25.0, 9.0]", "u_max = [25.0]", "controller.u_max"),
            (
                "x_ref = [0.0, 0.0, 0.0, 0.0]",
                "x_ref = [0.0, 0.0]",
                "controller.schedule.x_ref",
            ),
            (
                "[0.0, 30.0, 0.0, 5.0]]",
                "[0.0, 30.0, 0.0]]",
                "controller.schedule.gain[1]",
            ),
            (
                "gain = [[100.0, 0.0, 20.0, 0.0], ",
                "gain = [",
                "controller.schedule.gain",
            ),
            ("kind = \"setpoint\"", "kind = \"trajectory\"", "trajectory"),
            (
                "tolerance = 0.01",
                "tolerance = 0.0",
                "controller.approach.tolerance",
            ),
            (
                "timeout = \"5s\"",
                "timeout = \"5s\"\nsettle_ticks = 0",
                "controller.approach.settle_ticks",
            ),
            ("[controller.approach]", "[controller.approch]", "approch"),
            (
                "gain = [[100.0",
                "u_ff = [30.0, 0.0]\ngain = [[100.0",
                "controller.schedule.u_ff[0]",
            ),
        ];
        for (from, to, needle) in cases {
            assert!(GOOD.contains(from), "case {from:?} does not apply");
            let text = GOOD.replacen(from, to, 1);
            let err = parse(&text).expect_err(&text);
            assert!(
                err.contains(needle),
                "error {err:?} does not name {needle:?}"
            );
            assert!(
                err.starts_with("pair.toml"),
                "error {err:?} does not name the file"
            );
        }
    }

    /// The refusals of issue 12 at the parser: each names the file, the field and the defect.
    #[test]
    fn refuses_the_issue_12_defects_naming_file_field_and_defect() {
        let realtime = GOOD.replace(
            "mode = \"lockstep\"\nsubsteps = 10",
            "mode = \"realtime\"\nstep = \"3ms\"",
        );
        let tracker = include_str!("../../configs/xy-tracker-100ms.toml");
        let cases: Vec<(&str, String, &[&str])> = vec![
            (
                "unknown field",
                GOOD.replace("duration = \"2s\"", "duration = \"2s\"\nspeed = 3"),
                &["unknown field `speed`", "line 11"],
            ),
            (
                "wrong type",
                GOOD.replace("period = \"10ms\"", "period = 10"),
                &["period = 10", "invalid type", "line 9"],
            ),
            (
                "negative period",
                GOOD.replace("period = \"10ms\"", "period = \"-10ms\""),
                &["period = \"-10ms\"", "negative"],
            ),
            (
                "zero period",
                GOOD.replace("period = \"10ms\"", "period = \"0ms\""),
                &["`controller.period`", "must be positive"],
            ),
            (
                "period off the real-time plant's step grid",
                realtime.clone(),
                &[
                    "`controller.period`",
                    "not a multiple of the plant's step 3ms",
                ],
            ),
            (
                "non-symmetric noise intensity",
                GOOD.to_string()
                    + "[plant.noise]\nseed = 1\nsystem_intensity = [[1,0.5,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n",
                &["`plant.noise.system_intensity`", "not symmetric"],
            ),
            (
                "indefinite noise covariance",
                GOOD.to_string()
                    + "[plant.noise]\nseed = 1\nmeasurement_covariance = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,-1]]\n",
                &[
                    "`plant.noise.measurement_covariance`",
                    "positive semidefinite",
                ],
            ),
            (
                "indefinite design weight",
                tracker.replace("q = [1e4, 1e4, 0.0, 0.0]", "q = [1e4, -1e4, 0.0, 0.0]"),
                &["`design.q[1]`", "indefinite", "-10000"],
            ),
            (
                "wrong dimensions of x0",
                GOOD.replace("x0 = [0.3, -0.2, 0.0, 0.0]", "x0 = [0.3, -0.2]"),
                &["`plant.x0`", "has 2 entries", "4 states"],
            ),
            (
                "wrong dimensions of a gain row",
                GOOD.replace("[0.0, 30.0, 0.0, 5.0]]", "[0.0, 30.0, 0.0]]"),
                &["`controller.schedule.gain[1]`", "has 3 entries, expected 4"],
            ),
            (
                "wrong dimensions of a design weight",
                tracker.replace("r = [0.0, 0.0]", "r = [0.0]"),
                &["`design.r`", "has 1 entries, expected 2"],
            ),
            (
                "bound of the wrong sign",
                GOOD.replace("u_max = [25.0, 9.0]", "u_max = [25.0, -9.0]"),
                &["`controller.u_max[1]`", "must be positive", "-9"],
            ),
        ];
        for (what, text, needles) in &cases {
            let err = match parse_pair(Path::new("dir/pair.toml"), text) {
                Ok(_) => panic!("{what}: accepted"),
                Err(e) => e.to_string(),
            };
            assert!(
                err.starts_with("dir/pair.toml: "),
                "{what}: the file is not named: {err}"
            );
            for needle in *needles {
                assert!(err.contains(needle), "{what}: {needle:?} not in {err:?}");
            }
        }
        // The design's periods are on the grid too.
        let rt_tracker = tracker
            .replace("mode = \"lockstep\"", "mode = \"realtime\"\nstep = \"20ms\"")
            .replace(
                "substeps = 200                   # plant RK4 steps per interval: at most 1 ms, below the backlash shaft's 4.5 ms\n",
                "",
            )
            .replace("[plant.backlash]", "[plant.unused]")
            .replace("periods = [\"60ms\", \"100ms\", \"200ms\"]", "periods = [\"100ms\", \"150ms\"]");
        let rt_tracker = rt_tracker[..rt_tracker.find("[plant.unused]").unwrap()].to_string()
            + &rt_tracker[rt_tracker.find("[plant.noise]").unwrap()..];
        let err = parse_pair(Path::new("pair.toml"), &rt_tracker)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`design.periods`")
                && err.contains("150ms is not a multiple of the plant's step 20ms"),
            "{err}"
        );
        // On its grid the real-time period is fine, and so is any period in lock-step.
        let on_grid = realtime.replace("step = \"3ms\"", "step = \"2ms\"");
        parse_pair(Path::new("pair.toml"), &on_grid).unwrap();
        parse_pair(
            Path::new("pair.toml"),
            &GOOD.replace("\"10ms\"", "\"3333us\""),
        )
        .unwrap();
    }

    #[test]
    fn a_missing_table_file_without_design_is_refused_at_load() {
        let dir = std::env::temp_dir().join(format!("controller-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = GOOD
            .replace(
                "kind = \"setpoint\"\nx_ref = [0.0, 0.0, 0.0, 0.0]\ngain = [[100.0, 0.0, 20.0, 0.0], [0.0, 30.0, 0.0, 5.0]]",
                "kind = \"table\"\nfile = \"missing.rctl\"",
            )
            .replace("[controller.approach]\ntolerance = 0.01\ntimeout = \"5s\"\n", "")
            .replace("x0 = [0.3, -0.2, 0.0, 0.0]", "x0 = [0.3, -0.2, 0.0, 0.0]\noutputs = \"full-state\"");
        assert!(text.contains("missing.rctl"));
        let path = dir.join("pair.toml");
        std::fs::write(&path, &text).unwrap();
        // Parsing alone does not look at files...
        parse_pair(&path, &text).unwrap();
        // ...loading does.
        let err = load_pair(&path).unwrap_err().to_string();
        for needle in [
            "pair.toml: field `controller.schedule.file`",
            "missing.rctl",
            "cannot be read",
            "[design]",
        ] {
            assert!(err.contains(needle), "{needle:?} not in {err:?}");
        }
        std::fs::write(dir.join("missing.rctl"), b"x").unwrap();
        load_pair(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn realtime_period_must_not_be_shorter_than_the_plant_step() {
        let text = GOOD.replace(
            "mode = \"lockstep\"\nsubsteps = 10",
            "mode = \"realtime\"\nstep = \"20ms\"",
        );
        let err = parse(&text).unwrap_err();
        assert!(err.contains("controller.period"), "{err}");
    }
}
