//! The `[design]` section: as written (`Raw*`, deserialized) and validated against the plant
//! into a [`DesignSpec`] ([`RawDesign::validate`]), and the reference a spec names
//! ([`reference()`]: its quintic, or the trajectory file it names, read).
//!
//! The kinds: `"tracker"` and `"perturbation"` on the X-Y table ([`crate::xy`]); on an arm
//! `"perturbation"`, `"gravity_regions"` with `[design.regions]` ([`crate::armdesign`]) and
//! `"lqg"` with `[design.lqg]` ([`crate::lqg`]); `"soft_contact"` on the linear motor with
//! `[design.soft_contact]` ([`soft_contact`], [`crate::softcontact`]).
//!
//! Units: SI. The thesis works in cm and A: a weight of 1 per cm^2 is 1e4 per m^2 (and per
//! (cm/s)^2, 1e4 per (m/s)^2); weights on the inputs (A^2) are the same in both.

pub mod soft_contact;

use crate::error::DesignError;
use crate::trajectory::{Expect, Trajectory, TrajectoryMeta, quintic_point_to_point};
use plant_model::config::{FieldError, PlantConfig, Preset, de_duration};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The longest quintic reference (`[design.trajectory] duration`), 1000 s: it is sampled every
/// millisecond, so at most [`MAX_TRAJECTORY_LINES`](crate::trajectory::csv::MAX_TRAJECTORY_LINES)
/// samples, as a trajectory file.
pub const MAX_QUINTIC_DURATION: std::time::Duration = std::time::Duration::from_secs(1000);

/// `[design]` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDesign {
    /// `"tracker"`, `"perturbation"`, `"lqg"`, `"gravity_regions"` or `"soft_contact"`.
    pub kind: RawDesignKind,
    /// Where the designed table is kept (relative paths: to the config file's directory).
    pub table: PathBuf,
    /// Every sampling period the scenario may run at.
    pub periods: Vec<String>,
    /// Unequal sampling intervals (thesis (19c)): segments `{ until = "0.3s", interval =
    /// "20ms" }` from the motion's start, each sampled at its interval up to its `until`; after
    /// the last, the one period of `periods` up to the final time and in the hold after it.
    #[serde(default)]
    pub intervals: Vec<RawIntervalSegment>,
    /// RK4 sub-steps per interval for the integrals (default 10, as in the thesis).
    #[serde(default)]
    pub substeps: Option<u32>,
    /// Coulomb friction feed-forward (29b)-(32) (default true where the model has friction).
    #[serde(default)]
    pub coulomb_feedforward: Option<bool>,
    /// The X-Y design's model carries the motor-side inertia of `[plant.backlash]` on its
    /// axis (default false): the rigid-body model of that axis in contact, mass
    /// `1 + motor_inertia` per unit of load mass, what an identification of the table measures.
    #[serde(default)]
    pub backlash_inertia: Option<bool>,
    /// With `[plant.actuator] kind = "dc-motor"`: the motor model the X-Y design is made on,
    /// `"reduced"` (default: `L = 0`, the report's form (5), the mechanical states with the
    /// voltages as inputs) or `"full"` (the armature currents as states too; the plant must
    /// publish them, `outputs = "full-state"`).
    #[serde(default)]
    pub actuator_model: Option<ActuatorModel>,
    /// The input delay `tau` from the sampling instant to the input's application (a
    /// humantime duration such as `"80us"`, default 0, `0 <= tau <` every period): the design
    /// is then for an input that changes at `t_k + tau` ([`crate::dlq::delay`]).
    #[serde(default)]
    pub input_delay: Option<String>,
    /// The window of the first-order controllability and reconstructibility checks
    /// ([`crate::gramian`]), in intervals (default: the number of states; 1 to
    /// [`MAX_WINDOW`](crate::gramian::MAX_WINDOW)). Kinds `"lqg"`, `"perturbation"` and
    /// `"tracker"` only; it changes no table (the design hash leaves it out), only what the
    /// checks report and refuse.
    #[serde(default)]
    pub gramian_window: Option<u32>,
    /// Tracker weights, diagonals, SI units: Q (per state), R (per input), H (per state).
    /// `kind = "soft_contact"` takes `r` only (the control weight of the pole placement).
    #[serde(default)]
    pub q: Vec<f64>,
    pub r: Vec<f64>,
    #[serde(default)]
    pub h: Vec<f64>,
    /// The reference (every kind but `"soft_contact"`, which makes its own).
    #[serde(default)]
    pub trajectory: Option<RawTrajectory>,
    /// Regulator weights of the perturbation controller (kind = "perturbation").
    #[serde(default)]
    pub perturbation: Option<RawWeights>,
    /// The stochastic model of the LQG compensator (kind = "lqg").
    #[serde(default)]
    pub lqg: Option<RawLqg>,
    /// The segmentation of the workspace of the gravity-cancellation design
    /// (kind = "gravity_regions", [`crate::armdesign`]).
    #[serde(default)]
    pub regions: Option<RawRegions>,
    /// Soft positioning against the barrier (kind = "soft_contact", [`crate::softcontact`]).
    #[serde(default)]
    pub soft_contact: Option<soft_contact::RawSoftContact>,
}

/// One segment of `[design] intervals`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawIntervalSegment {
    /// The segment's end, from the motion's start (a duration such as `"0.3s"`).
    pub until: String,
    /// Its sampling interval (`"20ms"`): the segment's length is a whole number of them.
    pub interval: String,
}

/// A validated segment of `[design] intervals`: sampled every `interval_ns` up to `until_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IntervalSegment {
    pub until_ns: u64,
    pub interval_ns: u64,
}

/// The kinds and models `[design] intervals` is designed for.
const INTERVALS_FOR: &str = "kind = \"tracker\" and \"perturbation\" on the X-Y table";

/// `[design.regions]`: where the gravity-cancellation design (NASA report eqs (6)-(8),
/// Remark 1) freezes `D(q)` and `E(q, q')`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "lowercase")]
pub enum RawRegions {
    /// A grid of `cells[0] x cells[1]` equal cells over `[q_min_rad, q_max_rad]` of the joint
    /// angles; a cell's representative point is its centre at rest (so `E = 0` there).
    Grid {
        cells: Vec<u32>,
        q_min_rad: Vec<f64>,
        q_max_rad: Vec<f64>,
        #[serde(default)]
        gains: Option<RegionGains>,
    },
    /// `count` equal time segments of the nominal trajectory; a segment's representative point
    /// is the nominal state (angles and velocities) at its middle.
    Trajectory {
        count: u32,
        #[serde(default)]
        gains: Option<RegionGains>,
    },
}

/// How a region's gain is designed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RegionGains {
    /// The steady-state digital LQ gain of the region's frozen model (default): a gain table
    /// over the workspace that needs no knowledge of the path (Remark 2).
    Steady,
    /// The finite-horizon recursion (24) through the regions' frozen models along the nominal,
    /// ending with `S_N = H`.
    FiniteHorizon,
}

/// The segmentation of a validated `[design.regions]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Regions {
    Grid {
        cells: [u32; 2],
        q_min_rad: [f64; 2],
        q_max_rad: [f64; 2],
    },
    Trajectory {
        count: u32,
    },
}

/// A validated `[design.regions]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegionSpec {
    pub regions: Regions,
    pub gains: RegionGains,
}

/// `[design.lqg]`: the LQG chapter's steps 4-6 and the outputs of step 2.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLqg {
    /// `"full-state"` (36) or `"angles"` (37): what the compensator measures.
    pub outputs: plant_model::config::OutputsName,
    /// Diagonal of `Sigma_0`, the initial-state covariance [41].
    pub sigma0: Vec<f64>,
    /// Diagonal of the system-noise intensity `Xi` (continuous, as the plant's
    /// `[plant.noise].system_intensity`).
    pub xi: Vec<f64>,
    /// Diagonal of the measurement covariance `Theta`, one per output [43]-[44].
    pub theta: Vec<f64>,
    /// The bounds the ideal input must stay within, below the actuators' so that the feedback
    /// has room (step 3: the bounds (39) must be conservative); default 0.8 of the actuators'.
    #[serde(default)]
    pub plan_bounds: Option<Vec<f64>>,
}

/// A validated `[design.lqg]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LqgSpec {
    pub angles_only: bool,
    pub sigma0: Vec<f64>,
    pub xi: Vec<f64>,
    pub theta: Vec<f64>,
    pub plan_bounds: Vec<f64>,
}

/// `[design] kind` as written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Hash)]
#[serde(rename_all = "lowercase")]
pub enum RawDesignKind {
    Tracker,
    Perturbation,
    Lqg,
    #[serde(rename = "gravity_regions")]
    GravityRegions,
    #[serde(rename = "soft_contact")]
    SoftContact,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DesignKind {
    /// The digital optimal tracker (27) (X-Y table).
    Tracker,
    /// The perturbation controller: on the X-Y table (45)-(48) about the tracker's response; on
    /// an arm the NASA report's perturbation equations (9)-(18) about the inverse-dynamics
    /// nominal ([`crate::armdesign`]).
    Perturbation,
    /// The digital LQG compensator about an ideal input-state response (LQG chapter).
    Lqg,
    /// Feed-forward cancellation of gravity with piecewise-constant `D`, `E` per region (NASA
    /// report (6)-(8), Remark 1; arms, [`crate::armdesign`]).
    GravityRegions(RegionSpec),
    /// Soft positioning of the linear motor against its barrier, with or without the force
    /// sensor ([`crate::softcontact`]).
    SoftContact,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawWeights {
    pub q: Vec<f64>,
    pub r: Vec<f64>,
    pub h: Vec<f64>,
}

/// `[design.trajectory]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "lowercase")]
pub enum RawTrajectory {
    /// A rest-to-rest minimum-jerk motion of the positions from `start` to `end`.
    Quintic {
        start: Vec<f64>,
        end: Vec<f64>,
        #[serde(deserialize_with = "de_duration")]
        duration: Duration,
    },
    /// A trajectory file (`# robotctl trajectory v1`), relative to the config's directory.
    File { path: PathBuf },
}

/// Diagonal weights, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    pub q: Vec<f64>,
    pub r: Vec<f64>,
    pub h: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum TrajectorySpec {
    Quintic {
        start: Vec<f64>,
        end: Vec<f64>,
        duration_s: f64,
    },
    File(PathBuf),
    /// The design makes its own reference (`kind = "soft_contact"`: [`crate::softcontact`]).
    Designed,
}

/// A validated `[design]`.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignSpec {
    pub kind: DesignKind,
    pub table: PathBuf,
    pub periods_ns: Vec<u64>,
    /// `[design] intervals`: the one period's schedule sampled unequally (empty: every period
    /// uniformly). The segments' ends increase; after the last, the period.
    pub intervals: Vec<IntervalSegment>,
    pub substeps: u32,
    pub coulomb_feedforward: bool,
    /// The X-Y design's model includes the backlash axis's motor-side inertia
    /// (`[design] backlash_inertia`, [`crate::xy`]).
    pub backlash_inertia: bool,
    /// The DC-motor model the design is made on (`[design] actuator_model`; `Reduced` without
    /// DC motors, where it changes nothing).
    pub actuator_model: ActuatorModel,
    /// The input delay `tau` designed for, in nanoseconds (`[design] input_delay`; 0 without).
    pub input_delay_ns: u64,
    /// The window of the Gramian checks in intervals (`[design] gramian_window`, default the
    /// number of states; [`crate::gramian`]).
    pub gramian_window: usize,
    pub tracker: Weights,
    pub perturbation: Option<Weights>,
    pub lqg: Option<LqgSpec>,
    pub trajectory: TrajectorySpec,
    /// The soft-contact design (kind = "soft_contact").
    pub soft_contact: Option<soft_contact::SoftContactSpec>,
}

pub const DEFAULT_SUBSTEPS: u32 = 10;

/// The most sub-steps of an interval's discretization (`design.substeps`): each interval's
/// integrals take that many steps, for every interval of every period.
pub const MAX_SUBSTEPS: u32 = 10_000;

fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

fn check_diag(field: &str, v: &[f64], len: usize) -> Result<(), FieldError> {
    if v.len() != len {
        return Err(FieldError::new(
            field,
            format!("has {} entries, expected {len}", v.len()),
        ));
    }
    if let Some(i) = v.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
        return Err(FieldError::new(
            format!("{field}[{i}]"),
            format!(
                "a weight must be zero or positive and finite, got {} (a negative diagonal weight makes the weight matrix indefinite)",
                v[i]
            ),
        ));
    }
    Ok(())
}

fn validate_regions(r: &RawRegions) -> Result<RegionSpec, FieldError> {
    let (regions, gains) = match r {
        RawRegions::Grid {
            cells,
            q_min_rad,
            q_max_rad,
            gains,
        } => {
            for (field, len) in [
                ("cells", cells.len()),
                ("q_min_rad", q_min_rad.len()),
                ("q_max_rad", q_max_rad.len()),
            ] {
                if len != 2 {
                    return Err(FieldError::new(
                        format!("design.regions.{field}"),
                        format!("has {len} entries, expected 2 (one per joint)"),
                    ));
                }
            }
            if let Some(i) = (0..2).find(|&i| cells[i] == 0 || cells[i] > 1000) {
                return Err(FieldError::new(
                    format!("design.regions.cells[{i}]"),
                    format!("must be 1 to 1000, got {}", cells[i]),
                ));
            }
            if let Some(i) = (0..2).find(|&i| {
                !(q_min_rad[i].is_finite()
                    && q_max_rad[i].is_finite()
                    && q_max_rad[i] > q_min_rad[i])
            }) {
                return Err(FieldError::new(
                    format!("design.regions.q_max_rad[{i}]"),
                    format!(
                        "must be finite and above q_min_rad[{i}] = {}, got {}",
                        q_min_rad[i], q_max_rad[i]
                    ),
                ));
            }
            (
                Regions::Grid {
                    cells: [cells[0], cells[1]],
                    q_min_rad: [q_min_rad[0], q_min_rad[1]],
                    q_max_rad: [q_max_rad[0], q_max_rad[1]],
                },
                gains,
            )
        }
        RawRegions::Trajectory { count, gains } => {
            if *count == 0 || *count > 100_000 {
                return Err(FieldError::new(
                    "design.regions.count",
                    format!("must be 1 to 100000, got {count}"),
                ));
            }
            (Regions::Trajectory { count: *count }, gains)
        }
    };
    Ok(RegionSpec {
        regions,
        gains: gains.unwrap_or(RegionGains::Steady),
    })
}

impl RawDesign {
    /// The X-Y table's tracker or perturbation design (what `backlash_inertia`,
    /// `actuator_model = "full"` and `intervals` are for).
    fn is_xy_tracking(&self, plant: &PlantConfig) -> bool {
        plant.preset == Preset::XyTable
            && matches!(
                self.kind,
                RawDesignKind::Tracker | RawDesignKind::Perturbation
            )
    }

    /// `[design] intervals`: one period, the X-Y tracker or perturbation design, positive
    /// intervals, increasing ends, each segment a whole number of its intervals and the last
    /// end on the period's grid.
    fn validate_intervals(
        &self,
        plant: &PlantConfig,
        periods_ns: &[u64],
    ) -> Result<Vec<IntervalSegment>, FieldError> {
        if self.intervals.is_empty() {
            return Ok(Vec::new());
        }
        if !self.is_xy_tracking(plant) {
            return Err(FieldError::new(
                "design.intervals",
                format!("unequal sampling intervals are designed for {INTERVALS_FOR} only"),
            ));
        }
        let &[period_ns] = periods_ns else {
            return Err(FieldError::new(
                "design.intervals",
                format!(
                    "apply to one period, the one design.periods lists (it lists {}): the interval after the last segment",
                    periods_ns.len()
                ),
            ));
        };
        let parse = |i: usize, name: &str, text: &str| -> Result<u64, FieldError> {
            let field = format!("design.intervals[{i}].{name}");
            let d = humantime::parse_duration(text.trim())
                .map_err(|e| FieldError::new(&field, format!("invalid duration {text:?}: {e}")))?;
            if d.is_zero() {
                return Err(FieldError::new(&field, "must be positive"));
            }
            Ok(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        };
        let mut out: Vec<IntervalSegment> = Vec::with_capacity(self.intervals.len());
        let mut from_ns = 0u64;
        for (i, seg) in self.intervals.iter().enumerate() {
            let until_ns = parse(i, "until", &seg.until)?;
            let interval_ns = parse(i, "interval", &seg.interval)?;
            if until_ns <= from_ns {
                return Err(FieldError::new(
                    format!("design.intervals[{i}].until"),
                    format!(
                        "{} s is not after the previous segment's end {} s (the ends increase)",
                        until_ns as f64 * 1e-9,
                        from_ns as f64 * 1e-9
                    ),
                ));
            }
            if interval_ns > period_ns {
                return Err(FieldError::new(
                    format!("design.intervals[{i}].interval"),
                    format!(
                        "{} s is longer than the period {} s: the plant's watchdog and the fault limits count in periods (sample finer than the period, not coarser)",
                        interval_ns as f64 * 1e-9,
                        period_ns as f64 * 1e-9
                    ),
                ));
            }
            if !(until_ns - from_ns).is_multiple_of(interval_ns) {
                return Err(FieldError::new(
                    format!("design.intervals[{i}].interval"),
                    format!(
                        "{} s does not divide the segment from {} s to {} s",
                        interval_ns as f64 * 1e-9,
                        from_ns as f64 * 1e-9,
                        until_ns as f64 * 1e-9
                    ),
                ));
            }
            out.push(IntervalSegment {
                until_ns,
                interval_ns,
            });
            from_ns = until_ns;
        }
        if !from_ns.is_multiple_of(period_ns) {
            return Err(FieldError::new(
                format!("design.intervals[{}].until", out.len() - 1),
                format!(
                    "{} s is not on the grid of the period {} s that samples the rest of the motion",
                    from_ns as f64 * 1e-9,
                    period_ns as f64 * 1e-9
                ),
            ));
        }
        Ok(out)
    }

    /// `[design] actuator_model` against the plant: only with DC motors; `"full"` for the X-Y
    /// table's tracker and perturbation designs on a plant with inductance that publishes its
    /// currents, without an input delay, with design sub-steps RK4 keeps stable on `-R/L`
    /// (the arm designs are on the reduced model only); `"reduced"` on a plant that publishes
    /// the mechanical states (the table's, the arm's).
    fn validate_actuator_model(&self, plant: &PlantConfig) -> Result<ActuatorModel, FieldError> {
        const F: &str = "design.actuator_model";
        let model = self.actuator_model.unwrap_or_default();
        if self.actuator_model.is_some() && plant.motors.is_none() {
            return Err(FieldError::new(
                F,
                "applies to a plant with [plant.actuator] kind = \"dc-motor\"",
            ));
        }
        let publishes_currents = plant.n_law_states() > plant.preset.n_states();
        match model {
            ActuatorModel::Reduced if publishes_currents => Err(FieldError::new(
                F,
                "\"reduced\" designs on the mechanical states, but the plant publishes its armature currents too (outputs = \"full-state\"): set actuator_model = \"full\", or plant.outputs = \"sensors\"",
            )),
            ActuatorModel::Reduced => Ok(model),
            ActuatorModel::Full => {
                if plant.preset.is_arm() {
                    return Err(FieldError::new(
                        F,
                        "the arm designs are made on the reduced motor model (5) (the 4 mechanical states, the voltages as inputs, L = 0): \"full\" (the armature currents as states) is for the X-Y table's tracker and perturbation designs; use \"reduced\"",
                    ));
                }
                if !self.is_xy_tracking(plant) {
                    return Err(FieldError::new(
                        F,
                        "\"full\" is for the X-Y table's tracker and perturbation designs",
                    ));
                }
                if !plant.has_current_states() {
                    return Err(FieldError::new(
                        F,
                        "\"full\" needs armature inductance (plant.actuator.inductance_h > 0): with L = 0 the full model is the reduced one",
                    ));
                }
                if !publishes_currents {
                    return Err(FieldError::new(
                        F,
                        "\"full\" feeds back the armature currents: set plant.outputs = \"full-state\" (the drives' current sensors)",
                    ));
                }
                if self.input_delay.is_some() {
                    return Err(FieldError::new(
                        "design.input_delay",
                        "is not designed on the full DC-motor model (actuator_model = \"full\"); use \"reduced\"",
                    ));
                }
                let substeps = self.substeps.unwrap_or(DEFAULT_SUBSTEPS);
                for text in &self.periods {
                    if let Ok(p) = humantime::parse_duration(text.trim()) {
                        plant
                            .check_step(p.as_secs_f64() / f64::from(substeps), "design.substeps")?;
                    }
                }
                Ok(model)
            }
        }
    }
}

/// `[design] actuator_model`: which DC-motor model a design is made on
/// ([`plant_model::dcmotor`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ActuatorModel {
    /// `L = 0`: the currents algebraic, the design's states the mechanical ones (4).
    #[default]
    Reduced,
    /// The armature currents as states: the design's states `[x, y, x', y', i_x, i_y]`.
    Full,
}

impl RawDesign {
    /// Validate against the plant; `base` is the config file's directory.
    pub fn validate(&self, plant: &PlantConfig, base: &Path) -> Result<DesignSpec, FieldError> {
        let (n, m) = (plant.preset.n_states(), plant.preset.n_inputs());
        if plant.motors.is_some() && plant.preset.is_arm() && self.kind == RawDesignKind::Lqg {
            return Err(FieldError::new(
                "design.kind",
                format!(
                    "\"lqg\" is designed on the torque-driven arm (2) with its friction and its noise intensities in torque; model {} with [plant.actuator] kind = \"dc-motor\" takes voltages: design \"perturbation\" or \"gravity_regions\" (on the reduced motor model (5)), or leave out [plant.actuator]",
                    plant.preset.name()
                ),
            ));
        }
        let lqg = match (self.kind, &self.lqg) {
            (RawDesignKind::Lqg, None) => {
                return Err(FieldError::new(
                    "design.lqg",
                    "kind = \"lqg\" needs [design.lqg]",
                ));
            }
            (RawDesignKind::Lqg, Some(l)) => {
                if !plant.preset.is_arm() {
                    return Err(FieldError::new(
                        "design.kind",
                        format!(
                            "\"lqg\" is designed for the arms; model {} is not one",
                            plant.preset.name()
                        ),
                    ));
                }
                let angles_only = match l.outputs {
                    plant_model::config::OutputsName::Angles => true,
                    plant_model::config::OutputsName::FullState
                    | plant_model::config::OutputsName::Sensors => false,
                };
                let p = if angles_only { 2 } else { n };
                if plant.n_outputs() != p {
                    return Err(FieldError::new(
                        "design.lqg.outputs",
                        format!(
                            "the compensator reads {p} outputs, the plant publishes {} (set plant.outputs to match)",
                            plant.n_outputs()
                        ),
                    ));
                }
                check_diag("design.lqg.sigma0", &l.sigma0, n)?;
                check_diag("design.lqg.xi", &l.xi, n)?;
                check_diag("design.lqg.theta", &l.theta, p)?;
                if l.theta.iter().any(|v| *v <= 0.0) {
                    return Err(FieldError::new(
                        "design.lqg.theta",
                        "every measurement needs some noise (> 0) for the predictor",
                    ));
                }
                let bounds = plant.preset.input_bounds();
                let plan_bounds = l
                    .plan_bounds
                    .clone()
                    .unwrap_or_else(|| bounds.iter().map(|b| 0.8 * b).collect());
                check_diag("design.lqg.plan_bounds", &plan_bounds, m)?;
                if let Some(i) =
                    (0..m).find(|&i| plan_bounds[i] > bounds[i] || plan_bounds[i] == 0.0)
                {
                    return Err(FieldError::new(
                        format!("design.lqg.plan_bounds[{i}]"),
                        format!(
                            "must be positive and within the actuator bound {}",
                            bounds[i]
                        ),
                    ));
                }
                Some(LqgSpec {
                    angles_only,
                    sigma0: l.sigma0.clone(),
                    xi: l.xi.clone(),
                    theta: l.theta.clone(),
                    plan_bounds,
                })
            }
            (_, Some(_)) => {
                return Err(FieldError::new(
                    "design.lqg",
                    "applies to kind = \"lqg\" only",
                ));
            }
            (_, None) => None,
        };
        let arm = plant.preset.is_arm();
        match self.kind {
            RawDesignKind::Tracker if plant.preset != Preset::XyTable => {
                return Err(FieldError::new(
                    "design.kind",
                    format!(
                        "the tracker needs a linear nominal model; model {} has none (the X-Y table has; for an arm use \"perturbation\", \"gravity_regions\" or \"lqg\")",
                        plant.preset.name()
                    ),
                ));
            }
            RawDesignKind::Perturbation if !arm && plant.preset != Preset::XyTable => {
                return Err(FieldError::new(
                    "design.kind",
                    format!(
                        "\"perturbation\" is designed for the X-Y table and the arms; model {} is neither",
                        plant.preset.name()
                    ),
                ));
            }
            RawDesignKind::GravityRegions if !arm => {
                return Err(FieldError::new(
                    "design.kind",
                    format!(
                        "\"gravity_regions\" is designed for the arms; model {} is not one",
                        plant.preset.name()
                    ),
                ));
            }
            _ => {}
        }
        let regions = match (self.kind, &self.regions) {
            (RawDesignKind::GravityRegions, None) => {
                return Err(FieldError::new(
                    "design.regions",
                    "kind = \"gravity_regions\" needs [design.regions] (kind = \"grid\" or \"trajectory\")",
                ));
            }
            (RawDesignKind::GravityRegions, Some(r)) => Some(validate_regions(r)?),
            (_, Some(_)) => {
                return Err(FieldError::new(
                    "design.regions",
                    "applies to kind = \"gravity_regions\" only",
                ));
            }
            (_, None) => None,
        };
        if self.periods.is_empty() {
            return Err(FieldError::new("design.periods", "lists no period"));
        }
        let mut periods_ns = Vec::new();
        for (i, p) in self.periods.iter().enumerate() {
            let d = humantime::parse_duration(p.trim()).map_err(|e| {
                FieldError::new(
                    format!("design.periods[{i}]"),
                    format!("invalid duration {p:?}: {e}"),
                )
            })?;
            if d.is_zero() {
                return Err(FieldError::new(
                    format!("design.periods[{i}]"),
                    "must be positive",
                ));
            }
            periods_ns.push(d.as_nanos() as u64);
        }
        periods_ns.sort_unstable();
        if periods_ns.windows(2).any(|w| w[0] == w[1]) {
            return Err(FieldError::new("design.periods", "lists a period twice"));
        }
        let intervals = self.validate_intervals(plant, &periods_ns)?;
        let substeps = self.substeps.unwrap_or(DEFAULT_SUBSTEPS);
        if substeps == 0 {
            return Err(FieldError::new("design.substeps", "must be at least 1"));
        }
        if substeps > MAX_SUBSTEPS {
            return Err(FieldError::new(
                "design.substeps",
                format!("{substeps} is more than {MAX_SUBSTEPS} sub-steps an interval"),
            ));
        }
        let backlash_inertia = self.backlash_inertia.unwrap_or(false);
        if backlash_inertia {
            if !self.is_xy_tracking(plant) {
                return Err(FieldError::new(
                    "design.backlash_inertia",
                    "is for the X-Y table's tracker and perturbation designs",
                ));
            }
            if plant.backlash.is_none() {
                return Err(FieldError::new(
                    "design.backlash_inertia",
                    "needs [plant.backlash] (the motor-side inertia it adds to the design's model)",
                ));
            }
        }
        let actuator_model = self.validate_actuator_model(plant)?;
        let input_delay_ns = match &self.input_delay {
            None => 0,
            Some(text) => humantime::parse_duration(text.trim())
                .map_err(|e| {
                    FieldError::new(
                        "design.input_delay",
                        format!("invalid duration {text:?}: {e}"),
                    )
                })?
                .as_nanos() as u64,
        };
        if let Some(&shortest) = periods_ns.first()
            && input_delay_ns >= shortest
        {
            return Err(FieldError::new(
                "design.input_delay",
                format!(
                    "{input_delay_ns} ns is not below the shortest period {shortest} ns (0 <= input delay < every period)"
                ),
            ));
        }
        if let Some((i, seg)) = intervals
            .iter()
            .enumerate()
            .find(|(_, s)| input_delay_ns >= s.interval_ns)
        {
            return Err(FieldError::new(
                "design.input_delay",
                format!(
                    "{input_delay_ns} ns is not below design.intervals[{i}].interval, {} ns (0 <= input delay < every interval)",
                    seg.interval_ns
                ),
            ));
        }
        if input_delay_ns > 0 {
            let refused = match self.kind {
                RawDesignKind::SoftContact => Some(
                    "kind = \"soft_contact\" (a pole placement) is designed for an input applied at the sampling instant: remove design.input_delay or set it to \"0s\"",
                ),
                _ => None,
            };
            if let Some(why) = refused {
                return Err(FieldError::new("design.input_delay", why));
            }
        }
        let gramian_window = match (self.kind, self.gramian_window) {
            (_, None) => n,
            (RawDesignKind::GravityRegions | RawDesignKind::SoftContact, Some(_)) => {
                return Err(FieldError::new(
                    "design.gramian_window",
                    "applies to kind = \"lqg\", \"perturbation\" and \"tracker\" only (the designs whose checks it sets)",
                ));
            }
            (_, Some(w)) if w == 0 || w > crate::gramian::MAX_WINDOW => {
                return Err(FieldError::new(
                    "design.gramian_window",
                    format!(
                        "must be 1 to {} intervals, got {w}",
                        crate::gramian::MAX_WINDOW
                    ),
                ));
            }
            (_, Some(w)) => w as usize,
        };
        let soft_contact = match (self.kind, &self.soft_contact) {
            (RawDesignKind::SoftContact, None) => {
                return Err(FieldError::new(
                    "design.soft_contact",
                    "kind = \"soft_contact\" needs [design.soft_contact]",
                ));
            }
            (RawDesignKind::SoftContact, Some(s)) => Some(s.validate(plant)?),
            (_, Some(_)) => {
                return Err(FieldError::new(
                    "design.soft_contact",
                    "applies to kind = \"soft_contact\" only",
                ));
            }
            (_, None) => None,
        };
        if soft_contact.is_some() {
            for (name, v) in [("design.q", &self.q), ("design.h", &self.h)] {
                if !v.is_empty() {
                    return Err(FieldError::new(
                        name,
                        "is not used by kind = \"soft_contact\" (its weights come from the prescribed poles; r is the control weight)",
                    ));
                }
            }
            check_diag("design.r", &self.r, m)?;
            if self.r[0] <= 0.0 {
                return Err(FieldError::new(
                    "design.r[0]",
                    "the pole placement needs a control weight R > 0",
                ));
            }
        } else {
            // The full motor model's weights cover the armature currents too.
            let nw = n + if actuator_model == ActuatorModel::Full {
                m
            } else {
                0
            };
            check_diag("design.q", &self.q, nw)?;
            check_diag("design.r", &self.r, m)?;
            check_diag("design.h", &self.h, nw)?;
        }
        let perturbation = match (self.kind, &self.perturbation) {
            (RawDesignKind::Perturbation, Some(_)) if arm => {
                return Err(FieldError::new(
                    "design.perturbation",
                    "on an arm the perturbation regulator's weights are the top-level q, r, h (its nominal is the inverse dynamics of the reference, not a tracker's response): remove [design.perturbation]",
                ));
            }
            (RawDesignKind::Perturbation, None) if !arm => {
                return Err(FieldError::new(
                    "design.perturbation",
                    "kind = \"perturbation\" needs the regulator weights [design.perturbation] q, r, h",
                ));
            }
            (
                RawDesignKind::Tracker | RawDesignKind::GravityRegions | RawDesignKind::SoftContact,
                Some(_),
            ) => {
                return Err(FieldError::new(
                    "design.perturbation",
                    "applies to kind = \"perturbation\" only",
                ));
            }
            (_, Some(w)) => {
                let nw = n + if actuator_model == ActuatorModel::Full {
                    m
                } else {
                    0
                };
                check_diag("design.perturbation.q", &w.q, nw)?;
                check_diag("design.perturbation.r", &w.r, m)?;
                check_diag("design.perturbation.h", &w.h, nw)?;
                Some(Weights {
                    q: w.q.clone(),
                    r: w.r.clone(),
                    h: w.h.clone(),
                })
            }
            (_, None) => None,
        };
        let trajectory = match &self.trajectory {
            None if soft_contact.is_some() => TrajectorySpec::Designed,
            Some(_) if soft_contact.is_some() => {
                return Err(FieldError::new(
                    "design.trajectory",
                    "kind = \"soft_contact\" makes its own approach motion ([design.soft_contact] duration): remove [design.trajectory]",
                ));
            }
            None => {
                return Err(FieldError::new(
                    "design.trajectory",
                    "is required (kind = \"quintic\" or \"file\")",
                ));
            }
            Some(RawTrajectory::Quintic {
                start,
                end,
                duration,
            }) => {
                for (field, v) in [("start", start), ("end", end)] {
                    if v.len() != n {
                        return Err(FieldError::new(
                            format!("design.trajectory.{field}"),
                            format!("has {} entries, expected {n} (a state)", v.len()),
                        ));
                    }
                    if v.iter().any(|x| !x.is_finite()) {
                        return Err(FieldError::new(
                            format!("design.trajectory.{field}"),
                            "must be finite",
                        ));
                    }
                    if v[n / 2..].iter().any(|x| *x != 0.0) {
                        return Err(FieldError::new(
                            format!("design.trajectory.{field}"),
                            "a point-to-point motion is rest to rest: the velocities must be 0",
                        ));
                    }
                }
                if duration.is_zero() {
                    return Err(FieldError::new(
                        "design.trajectory.duration",
                        "must be positive",
                    ));
                }
                if *duration > MAX_QUINTIC_DURATION {
                    return Err(FieldError::new(
                        "design.trajectory.duration",
                        format!(
                            "{duration:?} is longer than the {MAX_QUINTIC_DURATION:?} of a quintic (sampled every millisecond)"
                        ),
                    ));
                }
                TrajectorySpec::Quintic {
                    start: start.clone(),
                    end: end.clone(),
                    duration_s: duration.as_secs_f64(),
                }
            }
            Some(RawTrajectory::File { path }) => TrajectorySpec::File(resolve(base, path)),
        };
        let kind = match (self.kind, regions) {
            (RawDesignKind::Tracker, _) => DesignKind::Tracker,
            (RawDesignKind::Perturbation, _) => DesignKind::Perturbation,
            (RawDesignKind::Lqg, _) => DesignKind::Lqg,
            (RawDesignKind::GravityRegions, Some(r)) => DesignKind::GravityRegions(r),
            (RawDesignKind::GravityRegions, None) => {
                return Err(FieldError::new("design.regions", "is missing"));
            }
            (RawDesignKind::SoftContact, _) => DesignKind::SoftContact,
        };
        Ok(DesignSpec {
            kind,
            table: resolve(base, &self.table),
            periods_ns,
            intervals,
            substeps,
            coulomb_feedforward: self.coulomb_feedforward.unwrap_or(true),
            backlash_inertia,
            actuator_model,
            input_delay_ns,
            gramian_window,
            tracker: Weights {
                q: self.q.clone(),
                r: self.r.clone(),
                h: self.h.clone(),
            },
            perturbation,
            lqg,
            trajectory,
            soft_contact,
        })
    }
}

/// The reference `spec` names, before the time scaling: its quintic (with the nominal model's
/// meta), or its trajectory file, read and checked against the model.
pub fn reference(plant: &PlantConfig, spec: &DesignSpec) -> Result<Trajectory, DesignError> {
    Ok(match &spec.trajectory {
        TrajectorySpec::Quintic {
            start,
            end,
            duration_s,
        } => {
            let np = start.len() / 2;
            let mut t = quintic_point_to_point(&start[..np], &end[..np], *duration_s, 1e-3);
            t.u = vec![vec![0.0; plant.preset.n_inputs()]; t.t_s.len()];
            t.meta = TrajectoryMeta::for_preset(
                plant.preset,
                plant_model::presets::dynamics_hash(plant),
            );
            // The plant's bounds: with DC motors the drives' voltages.
            t.meta.bounds = plant.input_bounds();
            t
        }
        TrajectorySpec::File(path) => Trajectory::read_file(
            path,
            &Expect {
                bounds: Some(plant.input_bounds()),
                ..Expect::for_preset(
                    plant.preset,
                    Some(plant_model::presets::dynamics_hash(plant)),
                )
            },
        )?,
        TrajectorySpec::Designed => {
            return Err(DesignError::Unsupported(
                "this design makes its own reference; it has no trajectory".into(),
            ));
        }
    })
}

#[cfg(test)]
mod tests {
    use crate::testing::parse_pair;
    use std::path::{Path, PathBuf};

    fn shipped(name: &str) -> (PathBuf, String) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs")
            .join(name);
        let text = std::fs::read_to_string(&path).unwrap();
        (path, text)
    }

    /// `[design] intervals` of the shipped unequally sampled config replaced by `segments`
    /// (`None`: as shipped), and `extra` lines added to its `[design]`.
    fn with_intervals(segments: Option<&str>, extra: &str) -> Result<Vec<(u64, u64)>, String> {
        let (path, text) = shipped("xy-tracker-realizable-unequal.toml");
        let mut text = text.replacen("[design]\n", &format!("[design]\n{extra}\n"), 1);
        if let Some(seg) = segments {
            let i = text.find("intervals = [").unwrap();
            let j = i + text[i..].find("]\n").unwrap() + 2;
            text.replace_range(i..j, &format!("intervals = [{seg}]\n"));
        }
        parse_pair(&path, &text)
            .map(|s| {
                s.design
                    .unwrap()
                    .intervals
                    .iter()
                    .map(|g| (g.until_ns / 1_000_000, g.interval_ns / 1_000_000))
                    .collect()
            })
            .map_err(|e| e.to_string())
    }

    #[test]
    fn unequal_intervals_are_validated_naming_the_field() {
        assert_eq!(
            with_intervals(None, ""),
            Ok(vec![(200, 50), (600, 100), (800, 50)])
        );
        let refused = |seg: &str, extra: &str, needles: &[&str]| {
            let err = with_intervals(Some(seg), extra).unwrap_err();
            for n in needles {
                assert!(err.contains(n), "{seg} / {extra}: {err}");
            }
        };
        refused(
            r#"{ until = "0.2s", interval = "30ms" }"#,
            "",
            &["design.intervals[0].interval", "does not divide"],
        );
        refused(
            r#"{ until = "0.2s", interval = "50ms" }, { until = "0.2s", interval = "20ms" }"#,
            "",
            &["design.intervals[1].until", "not after"],
        );
        refused(
            r#"{ until = "0.25s", interval = "50ms" }"#,
            "",
            &["design.intervals[0].until", "not on the grid of the period"],
        );
        refused(
            r#"{ until = "0.4s", interval = "200ms" }"#,
            "",
            &["design.intervals[0].interval", "longer than the period"],
        );
        refused(
            r#"{ until = "0.2s", interval = "0s" }"#,
            "",
            &["design.intervals[0].interval", "positive"],
        );
        refused(
            r#"{ until = "soon", interval = "50ms" }"#,
            "",
            &["design.intervals[0].until", "invalid duration"],
        );
        refused(
            r#"{ until = "0.2s", interval = "50ms" }"#,
            "input_delay = \"50ms\"",
            &["design.input_delay", "design.intervals[0].interval"],
        );
        // One period only.
        let (path, text) = shipped("xy-tracker-realizable-unequal.toml");
        let two = text.replace("periods = [\"100ms\"]", "periods = [\"100ms\", \"200ms\"]");
        let err = parse_pair(&path, &two).unwrap_err().to_string();
        assert!(
            err.contains("design.intervals") && err.contains("one period"),
            "{err}"
        );
        // The arm and the LQG design are not designed on unequal intervals.
        let (path, text) = shipped("ibm7535-lqg-70ms.toml");
        let text = text.replacen(
            "[design]\n",
            "[design]\nintervals = [{ until = \"0.14s\", interval = \"35ms\" }]\n",
            1,
        );
        let err = parse_pair(&path, &text).unwrap_err().to_string();
        assert!(
            err.contains("design.intervals") && err.contains("X-Y table"),
            "{err}"
        );
    }

    /// The config with `input_delay = value` added to its `[design]`.
    fn with_delay(name: &str, value: &str) -> Result<u64, String> {
        let (path, text) = shipped(name);
        let text = text.replacen(
            "[design]\n",
            &format!("[design]\ninput_delay = \"{value}\"\n"),
            1,
        );
        parse_pair(&path, &text)
            .map(|s| s.design.unwrap().input_delay_ns)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn input_delay_defaults_to_zero_and_is_parsed_as_a_duration() {
        let (path, text) = shipped("xy-tracker-60ms.toml");
        let spec = parse_pair(&path, &text).unwrap().design.unwrap();
        assert_eq!(spec.input_delay_ns, 0);
        assert_eq!(with_delay("xy-tracker-60ms.toml", "80us"), Ok(80_000));
        assert_eq!(with_delay("xy-tracker-60ms.toml", "0s"), Ok(0));
        assert_eq!(
            with_delay("xy-perturbation-100ms.toml", "1ms"),
            Ok(1_000_000)
        );
    }

    #[test]
    fn input_delay_outside_zero_to_every_period_is_refused_naming_the_field() {
        // The shortest period of xy-tracker-60ms.toml is 60 ms.
        for bad in ["60ms", "70ms", "1s", "fast", "-1ms"] {
            let e = with_delay("xy-tracker-60ms.toml", bad).unwrap_err();
            assert!(e.contains("design.input_delay"), "{bad}: {e}");
        }
        assert!(with_delay("xy-tracker-60ms.toml", "59ms").is_ok());
    }

    #[test]
    fn gramian_window_defaults_to_the_states_and_is_refused_out_of_range_naming_the_field() {
        let window = |name: &str, line: &str| {
            let (path, text) = shipped(name);
            let text = text.replacen("[design]\n", &format!("[design]\n{line}\n"), 1);
            parse_pair(&path, &text)
                .map(|s| s.design.unwrap().gramian_window)
                .map_err(|e| e.to_string())
        };
        assert_eq!(window("ibm7535-lqg-70ms.toml", ""), Ok(4));
        assert_eq!(window("ibm7535-lqg-70ms.toml", "gramian_window = 8"), Ok(8));
        assert_eq!(window("xy-tracker-60ms.toml", "gramian_window = 2"), Ok(2));
        for bad in ["gramian_window = 0", "gramian_window = 10001"] {
            let e = window("ibm7535-lqg-70ms.toml", bad).unwrap_err();
            assert!(
                e.contains("field `design.gramian_window`: must be 1 to 10000"),
                "{e}"
            );
        }
        let e = window("linear-motor-soft-position.toml", "gramian_window = 4").unwrap_err();
        assert!(e.contains("design.gramian_window"), "{e}");
        let e = window("ibm7535-lqg-70ms.toml", "gramian_windows = 4").unwrap_err();
        assert!(e.contains("gramian_windows"), "{e}");
    }

    #[test]
    fn kinds_without_a_delayed_design_refuse_a_positive_input_delay() {
        // Soft contact is a pole placement: designed for an input at the sampling instant.
        let name = "linear-motor-soft-position.toml";
        let e = with_delay(name, "100us").unwrap_err();
        assert!(e.contains("design.input_delay"), "{name}: {e}");
        assert_eq!(with_delay(name, "0s"), Ok(0), "{name}");
        // The arm's LQ regulators take it.
        for name in [
            "arm-vertical-gravity-regions.toml",
            "arm-vertical-perturbation.toml",
        ] {
            assert_eq!(with_delay(name, "100us"), Ok(100_000), "{name}");
        }
    }

    #[test]
    fn backlash_inertia_is_for_the_x_y_designs_with_a_backlash() {
        let with = |name: &str, drop_backlash: bool| {
            let (path, text) = shipped(name);
            let mut text = text.replacen("[design]\n", "[design]\nbacklash_inertia = true\n", 1);
            if drop_backlash {
                let start = text.find("[plant.backlash]").unwrap();
                let end = start + text[start..].find("\n\n").unwrap();
                text.replace_range(start..end, "");
            }
            parse_pair(&path, &text)
                .map(|s| s.design.unwrap().backlash_inertia)
                .map_err(|e| e.to_string())
        };
        let (path, text) = shipped("xy-tracker-100ms.toml");
        assert!(
            !parse_pair(&path, &text)
                .unwrap()
                .design
                .unwrap()
                .backlash_inertia
        );
        assert_eq!(with("xy-tracker-100ms.toml", false), Ok(true));
        assert_eq!(with("xy-perturbation-100ms.toml", false), Ok(true));
        let e = with("xy-tracker-100ms.toml", true).unwrap_err();
        assert!(
            e.contains("design.backlash_inertia") && e.contains("[plant.backlash]"),
            "{e}"
        );
        let e = with("arm-vertical-perturbation.toml", false).unwrap_err();
        assert!(e.contains("design.backlash_inertia"), "{e}");
    }

    /// `[design] actuator_model`: the reduced model by default, the full one where the plant
    /// publishes its currents; each mismatch refused naming the field.
    #[test]
    fn actuator_model_follows_what_the_plant_publishes() {
        use super::ActuatorModel;
        let parse = |name: &str, edit: &dyn Fn(String) -> String| {
            let (path, text) = shipped(name);
            parse_pair(&path, &edit(text))
                .map(|s| s.design.unwrap().actuator_model)
                .map_err(|e| e.to_string())
        };
        let same = |t: String| t;
        assert_eq!(parse("xy-dc-motor.toml", &same), Ok(ActuatorModel::Reduced));
        assert_eq!(
            parse("xy-dc-motor-reduced.toml", &same),
            Ok(ActuatorModel::Reduced)
        );
        assert_eq!(
            parse("xy-dc-motor-full.toml", &same),
            Ok(ActuatorModel::Full)
        );
        type Edit<'a> = &'a dyn Fn(String) -> String;
        let cases: &[(&str, Edit, &str)] = &[
            // The plant publishes 6 states; a reduced design has 4.
            (
                "xy-dc-motor-full.toml",
                &|t| t.replace("actuator_model = \"full\"", "actuator_model = \"reduced\""),
                "design.actuator_model",
            ),
            // The full design feeds back the currents: the plant must publish them.
            (
                "xy-dc-motor-full.toml",
                &|t| t.replace("outputs = \"full-state\"", "outputs = \"sensors\""),
                "plant.outputs = \"full-state\"",
            ),
            // Without inductance the full model is the reduced one.
            (
                "xy-dc-motor-full.toml",
                &|t| {
                    t.replace(
                        "kind = \"dc-motor\"",
                        "kind = \"dc-motor\"\ninductance_h = [0, 0]",
                    )
                },
                "inductance_h > 0",
            ),
            // Weights of 6 states.
            (
                "xy-dc-motor-full.toml",
                &|t| {
                    t.replace(
                        "q = [1e4, 1e4, 0.0, 0.0, 0.0, 0.0]",
                        "q = [1e4, 1e4, 0.0, 0.0]",
                    )
                },
                "design.q",
            ),
            // Design sub-steps RK4 cannot integrate on -R/L: 10 ms / 2 = 5 ms, h R/L = 2.5 passes;
            // 10 ms / 1 fails.
            (
                "xy-dc-motor-full.toml",
                &|t| t.replace("substeps = 20\nq", "substeps = 1\nq"),
                "design.substeps",
            ),
            (
                "xy-dc-motor-full.toml",
                &|t| t.replacen("[design]\n", "[design]\ninput_delay = \"100us\"\n", 1),
                "design.input_delay",
            ),
            // Not without DC motors.
            (
                "xy-tracker-100ms.toml",
                &|t| t.replacen("[design]\n", "[design]\nactuator_model = \"reduced\"\n", 1),
                "design.actuator_model",
            ),
        ];
        for (name, edit, needle) in cases {
            let e = parse(name, *edit).expect_err(needle);
            assert!(e.contains(needle), "{name}: {e:?} does not name {needle:?}");
        }
        assert_eq!(
            parse("xy-dc-motor-full.toml", &|t| t
                .replace("substeps = 20\nq", "substeps = 2\nq")),
            Ok(ActuatorModel::Full)
        );
        // The arm designs on a DC-motor plant: the reduced model (5) by default; "full" and
        // "lqg" refused naming the field.
        let with_motors = |t: String| {
            t.replacen(
                "[controller]",
                "[plant.actuator]\nkind = \"dc-motor\"\n\n[controller]",
                1,
            )
        };
        assert_eq!(
            parse("arm-vertical-perturbation.toml", &with_motors),
            Ok(ActuatorModel::Reduced)
        );
        let e = parse("arm-vertical-perturbation.toml", &|t| {
            with_motors(t)
                .replace(
                    "[plant.actuator]\n",
                    "[plant.actuator]\ninductance_h = [2e-3, 2e-3]\n",
                )
                .replacen("[design]\n", "[design]\nactuator_model = \"full\"\n", 1)
        })
        .unwrap_err();
        assert!(
            e.contains("design.actuator_model") && e.contains("reduced motor model (5)"),
            "{e}"
        );
        let e = parse("ibm7535-lqg-70ms.toml", &|t| {
            with_motors(t).replace(
                "[plant.actuator]\n",
                "[plant.actuator]\ninductance_h = [0.0, 0.0]\n",
            )
        })
        .unwrap_err();
        assert!(e.contains("design.kind") && e.contains("dc-motor"), "{e}");
    }

    #[test]
    fn counts_beyond_their_bounds_are_refused_naming_the_field() {
        let (path, text) = shipped("xy-tracker-100ms.toml");
        assert!(
            text.contains("duration = \"1125ms\""),
            "the shipped quintic"
        );
        let long = text.replacen("duration = \"1125ms\"", "duration = \"1001s\"", 1);
        let err = parse_pair(&path, &long).unwrap_err().to_string();
        assert!(
            err.contains(
                "field `design.trajectory.duration`: 1001s is longer than the 1000s of a quintic"
            ),
            "{err}"
        );
        assert!(
            text.contains("substeps = 10\nq ="),
            "the shipped design's substeps"
        );
        let many = text.replacen("substeps = 10\nq =", "substeps = 10001\nq =", 1);
        let err = parse_pair(&path, &many).unwrap_err().to_string();
        assert!(
            err.contains("field `design.substeps`: 10001 is more than 10000 sub-steps an interval"),
            "{err}"
        );
    }
}
