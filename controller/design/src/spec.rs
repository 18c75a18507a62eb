//! Designing a gain table (offline): the digital optimal tracker (27) or the perturbation
//! controller (45)-(48) about a reference trajectory, for every sampling period of a scenario,
//! all sharing the time origin and the final time (thesis tracker chapter, section 3.3).
//!
//! Pipeline: the reference `x_r(t)` (a minimum-jerk point-to-point motion or a trajectory file)
//! is time-scaled once so its final time is a multiple of every period; per period the
//! interval integrals (25), (28) are computed with RK4 sub-steps (the thesis uses 10) and the
//! backward recursions give the gains. In the gain table each interval holds
//! `K[k]`, `u_ff[k]`, `x_ref[k]` of the law `u_k = u_ff[k] - K[k] (x_k - x_ref[k])`:
//! - tracker: `K = F_k`, `x_ref = x_r(t_k)`, `u_ff = g_k - F_k x_r(t_k)` (so that the law is
//!   `u = -F_k x + g_k`, (27a));
//! - perturbation controller: the tracker's input `u_d` applied open loop with its state
//!   response `x_d` on the nominal model, plus a regulator on the deviations (47)-(48):
//!   `K = F_k` of that regulator, `x_ref = x_d(t_k)`, `u_ff = u_d(t_k)`. (47) prints
//!   `+F_k dx`; the regulator is `-F_k dx` (with `+` the loop is unstable).
//!
//! Coulomb friction of the X-Y table is compensated by feed-forward (29b)-(32):
//! `u = u' + m_k sign(x'_r(t_k)) c / b` with `m_k = 0` in an interval where the reference
//! velocity changes sign (there a piecewise-constant input cannot compensate it).
//!
//! After the final time the table's hold gain (the steady-state regulator of the same weights)
//! keeps the final reference state.
//!
//! The arms have their own designs: `kind = "lqg"` ([`crate::lqg`]), and the NASA report's two
//! linearizations ([`crate::armdesign`]): `kind = "gravity_regions"` with `[design.regions]`,
//! and `kind = "perturbation"` on an arm preset (the top-level `q, r, h` are then the
//! regulator's weights, and there is no `[design.perturbation]`). All three read
//! `[design.trajectory] kind = "file"` with the file's input as the nominal input.
//!
//! Units: SI. The thesis works in cm and A: a weight of 1 per cm^2 is 1e4 per m^2 (and per
//! (cm/s)^2, 1e4 per (m/s)^2); weights on the inputs (A^2) are the same in both.

use crate::dlq::{self, Discretized, DlqError, TrackerIntegrals};
use crate::trajectory::{self, Expect, Trajectory, TrajectoryError, TrajectoryMeta};
use gain_table::{self, GainTable, PeriodTable, TableHeader};
use nalgebra::{Matrix2, Matrix4, SMatrix, SVector, Vector2, Vector4};
use plant_model::config::{FieldError, PlantConfig, Preset, de_duration};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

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
    /// RK4 sub-steps per interval for the integrals (default 10, as in the thesis).
    #[serde(default)]
    pub substeps: Option<u32>,
    /// Coulomb friction feed-forward (29b)-(32) (default true where the model has friction).
    #[serde(default)]
    pub coulomb_feedforward: Option<bool>,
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
    pub soft_contact: Option<crate::softcontact::RawSoftContact>,
}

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
    pub substeps: u32,
    pub coulomb_feedforward: bool,
    pub tracker: Weights,
    pub perturbation: Option<Weights>,
    pub lqg: Option<LqgSpec>,
    pub trajectory: TrajectorySpec,
    /// The soft-contact design (kind = "soft_contact").
    pub soft_contact: Option<crate::softcontact::SoftContactSpec>,
}

pub const DEFAULT_SUBSTEPS: u32 = 10;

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
    /// Validate against the plant; `base` is the config file's directory.
    pub fn validate(&self, plant: &PlantConfig, base: &Path) -> Result<DesignSpec, FieldError> {
        let (n, m) = (plant.preset.n_states(), plant.preset.n_inputs());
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
        let substeps = self.substeps.unwrap_or(DEFAULT_SUBSTEPS);
        if substeps == 0 {
            return Err(FieldError::new("design.substeps", "must be at least 1"));
        }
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
            check_diag("design.q", &self.q, n)?;
            check_diag("design.r", &self.r, m)?;
            check_diag("design.h", &self.h, n)?;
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
                check_diag("design.perturbation.q", &w.q, n)?;
                check_diag("design.perturbation.r", &w.r, m)?;
                check_diag("design.perturbation.h", &w.h, n)?;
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
            substeps,
            coulomb_feedforward: self.coulomb_feedforward.unwrap_or(true),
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

#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    #[error(transparent)]
    Dlq(#[from] DlqError),
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    #[error(transparent)]
    Table(#[from] gain_table::TableError),
    #[error(transparent)]
    Kalman(#[from] crate::kalman::KalmanError),
    #[error(transparent)]
    SoftContact(Box<crate::softcontact::SoftContactError>),
    #[error("{0}")]
    Unsupported(String),
    #[error(
        "period {period_ms} ms, interval {k}: the designed input u{input} = {value:.3} is beyond the bound {bound}: the reference is too fast for the robot at this period (the thesis: choose another reference, or make R > 0)"
    )]
    BeyondBounds {
        period_ms: f64,
        k: usize,
        input: usize,
        value: f64,
        bound: f64,
    },
    #[error(
        "{}: the trajectory lasts {duration_s} s, which is not a multiple of the periods {periods} (the common final time would be {t_final_s} s), and it does not end at rest (final velocities {final_velocity:?}), so it cannot be held there until then; its input is not stretched (a time-scaled time-optimal input is not the time-optimal input of the longer motion, nor consistent with the dynamics): produce the file with a duration on the grid of the periods, or ending at rest",
        file.display()
    )]
    FileOffGrid {
        file: PathBuf,
        duration_s: f64,
        periods: String,
        t_final_s: f64,
        final_velocity: Vec<f64>,
    },
    #[error(
        "interval {k}: the reference angles ({q1_rad}, {q2_rad}) rad are outside the grid of [design.regions] (q_min_rad {q_min_rad:?}, q_max_rad {q_max_rad:?})"
    )]
    OutsideRegions {
        k: usize,
        q1_rad: f64,
        q2_rad: f64,
        q_min_rad: [f64; 2],
        q_max_rad: [f64; 2],
    },
}

/// A stable identifier of the model's parameters ([`plant_model::presets::model_hash`]).
pub fn model_hash(plant: &PlantConfig) -> String {
    plant_model::presets::model_hash(plant)
}

/// The hash of the nominal dynamics a trajectory file carries (outputs, sensors, noise and
/// backlash of the running plant left out).
pub fn dynamics_hash(plant: &PlantConfig) -> String {
    plant_model::presets::dynamics_hash(plant)
}

/// The gain table of a design: its header (`(n_states, n_inputs, n_outputs)`, the model, the
/// design hash, the final time) over the designed periods, validated.
pub(crate) fn assemble_table(
    plant: &PlantConfig,
    spec: &DesignSpec,
    (n_states, n_inputs, n_outputs): (u32, u32, u32),
    t_final_ns: u64,
    periods: Vec<PeriodTable>,
) -> Result<GainTable, DesignError> {
    let table = GainTable {
        header: TableHeader {
            n_states,
            n_inputs,
            n_outputs,
            model: plant.preset.name().to_string(),
            design_hash: design_hash(plant, spec)?,
            t_final_ns,
            created_by: format!("controller {}", env!("CARGO_PKG_VERSION")),
        },
        periods,
    };
    table.validate()?;
    Ok(table)
}

/// A stable hash of everything the table depends on: the model's parameters, the design (the
/// trajectory file's contents included) and the table format.
pub fn design_hash(plant: &PlantConfig, spec: &DesignSpec) -> Result<String, DesignError> {
    let mut h = blake3::Hasher::new();
    h.update(model_hash(plant).as_bytes());
    h.update(
        format!(
            "{:?}",
            (
                spec.kind,
                &spec.periods_ns,
                spec.substeps,
                spec.coulomb_feedforward
            )
        )
        .as_bytes(),
    );
    h.update(format!("{:?}{:?}{:?}", spec.tracker, spec.perturbation, spec.lqg).as_bytes());
    if let Some(sc) = &spec.soft_contact {
        // (Appended only here: the hashes of the other kinds' tables are unchanged.)
        h.update(format!("{sc:?}").as_bytes());
    }
    match &spec.trajectory {
        TrajectorySpec::Quintic { .. } | TrajectorySpec::Designed => {
            h.update(format!("{:?}", spec.trajectory).as_bytes())
        }
        TrajectorySpec::File(p) => {
            h.update(&std::fs::read(p).map_err(|error| TrajectoryError::Read {
                file: p.clone(),
                error,
            })?)
        }
    };
    h.update(&gain_table::FORMAT_VERSION.to_le_bytes());
    Ok(h.finalize().to_hex().to_string())
}

/// The reference, before the time scaling.
pub fn reference(plant: &PlantConfig, spec: &DesignSpec) -> Result<Trajectory, DesignError> {
    Ok(match &spec.trajectory {
        TrajectorySpec::Quintic {
            start,
            end,
            duration_s,
        } => {
            let np = start.len() / 2;
            let mut t =
                trajectory::quintic_point_to_point(&start[..np], &end[..np], *duration_s, 1e-3);
            t.u = vec![vec![0.0; plant.preset.n_inputs()]; t.t_s.len()];
            t.meta = TrajectoryMeta::for_preset(plant.preset, dynamics_hash(plant));
            t
        }
        TrajectorySpec::File(path) => Trajectory::read_file(
            path,
            &Expect::for_preset(plant.preset, Some(dynamics_hash(plant))),
        )?,
        TrajectorySpec::Designed => {
            return Err(DesignError::Unsupported(
                "this design makes its own reference; it has no trajectory".into(),
            ));
        }
    })
}

type Mat = SMatrix<f64, 4, 4>;

/// One period's law before the Coulomb feed-forward: gains, reference, feed-forward, hold gain.
type PeriodLaw = (
    Vec<SMatrix<f64, 2, 4>>,
    Vec<Vector4<f64>>,
    Vec<Vector2<f64>>,
    SMatrix<f64, 2, 4>,
);

/// The sign function of (29b)-(32): `sign(0) = 0` (a reference at rest needs no compensation).
fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

fn diag4(v: &[f64]) -> Mat {
    Matrix4::from_diagonal(&Vector4::new(v[0], v[1], v[2], v[3]))
}

fn diag2(v: &[f64]) -> Matrix2<f64> {
    Matrix2::from_diagonal(&Vector2::new(v[0], v[1]))
}

/// Design the table of `spec`. `progress(done, total)` is called per period.
pub fn design(
    plant: &PlantConfig,
    spec: &DesignSpec,
    progress: impl FnMut(usize, usize),
) -> Result<GainTable, DesignError> {
    match spec.kind {
        DesignKind::Lqg => crate::lqg::design_lqg(plant, spec, progress),
        DesignKind::SoftContact => crate::softcontact::design_soft_contact(plant, spec, progress),
        DesignKind::GravityRegions(_) => crate::armdesign::design_arm(plant, spec, progress),
        DesignKind::Perturbation if plant.preset.is_arm() => {
            crate::armdesign::design_arm(plant, spec, progress)
        }
        DesignKind::Tracker | DesignKind::Perturbation => design_xy(plant, spec, progress),
    }
}

fn design_xy(
    plant: &PlantConfig,
    spec: &DesignSpec,
    mut progress: impl FnMut(usize, usize),
) -> Result<GainTable, DesignError> {
    let xy = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
    let (a, b) = xy.linear_part();
    let bounds = plant.preset.input_bounds();
    let coulomb = if spec.coulomb_feedforward {
        [0, 1].map(|j| xy.params.coulomb_mps2[j] / xy.params.gain_mps2_per_a[j])
    } else {
        [0.0, 0.0]
    };
    let reference0 = reference(plant, spec)?;
    let t_final_ns = trajectory::common_final_time_ns(reference0.duration_s(), &spec.periods_ns)?;
    let t_final_s = t_final_ns as f64 * 1e-9;
    let reference = reference0.time_scaled(t_final_s);
    let xr_at = |t: f64| {
        let mut v = [0.0; 4];
        reference.state_at_into(t, &mut v);
        Vector4::from(v)
    };

    let mut periods = Vec::with_capacity(spec.periods_ns.len());
    for (done, &period_ns) in spec.periods_ns.iter().enumerate() {
        let t_s = period_ns as f64 * 1e-9;
        let n_int = (t_final_ns / period_ns) as usize;
        let (q, r, h) = (
            diag4(&spec.tracker.q),
            diag2(&spec.tracker.r),
            diag4(&spec.tracker.h),
        );
        let mut intervals: Vec<(Discretized<4, 2>, TrackerIntegrals<4, 2>)> =
            Vec::with_capacity(n_int);
        for k in 0..n_int {
            let mut xr = |t: f64, out: &mut SVector<f64, 4>| *out = xr_at(t);
            intervals.push(dlq::discretize_tv(
                |_| (a, b),
                &q,
                &r,
                k as f64 * t_s,
                t_s,
                spec.substeps,
                Some(&mut xr),
            )?);
        }
        let sol = dlq::tracker(&intervals, &h, &xr_at(t_final_s))?;
        let times: Vec<f64> = (0..=n_int).map(|k| k as f64 * t_s).collect();

        // The law per interval, without the Coulomb feed-forward.
        let (gains, x_ref, u_ff, hold): PeriodLaw = match spec.kind {
            DesignKind::Tracker => {
                let x_ref: Vec<_> = times.iter().map(|&t| xr_at(t)).collect();
                let u_ff = (0..n_int)
                    .map(|k| sol.feedforward[k] - sol.gains[k] * x_ref[k])
                    .collect();
                let (hold, _) = dlq::regulator_steady(&intervals[0].0)?;
                (sol.gains.clone(), x_ref, u_ff, hold)
            }
            DesignKind::GravityRegions(_) => {
                return Err(DesignError::Unsupported(
                    "the gravity-cancellation design is for the arms".into(),
                ));
            }
            DesignKind::SoftContact => {
                return Err(DesignError::Unsupported(
                    "the soft-contact design is for the linear motor".into(),
                ));
            }
            DesignKind::Perturbation | DesignKind::Lqg => {
                // u_d, x_d: the tracker's input applied to the nominal model from x_r(0).
                let d = intervals[0].0;
                let mut x_d = Vec::with_capacity(n_int + 1);
                let mut u_d = Vec::with_capacity(n_int);
                let mut x = xr_at(0.0);
                x_d.push(x);
                for k in 0..n_int {
                    let u = -sol.gains[k] * x + sol.feedforward[k];
                    x = d.phi * x + d.gamma * u;
                    u_d.push(u);
                    x_d.push(x);
                }
                let w = spec.perturbation.as_ref().ok_or_else(|| {
                    DesignError::Unsupported(
                        "a perturbation design needs its regulator weights".into(),
                    )
                })?;
                let dp = dlq::discretize_lti(&a, &b, &diag4(&w.q), &diag2(&w.r), t_s)?;
                let (f, _) = dlq::regulator(&vec![dp; n_int], &diag4(&w.h))?;
                let (hold, _) = dlq::regulator_steady(&dp)?;
                (f, x_d, u_d, hold)
            }
        };

        let mut gain_flat = Vec::with_capacity(n_int * 8);
        let mut u_flat = Vec::with_capacity(n_int * 2);
        for k in 0..n_int {
            gain_flat.extend(
                (0..2)
                    .flat_map(|i| (0..4).map(move |j| (i, j)))
                    .map(|(i, j)| gains[k][(i, j)]),
            );
            let mut u = u_ff[k];
            for j in 0..2 {
                // (32): compensate only if the reference velocity keeps its sign over the interval.
                let (v0, v1) = (xr_at(times[k])[2 + j], xr_at(times[k + 1])[2 + j]);
                if sign(v0) == sign(v1) && sign(v0) != 0.0 {
                    u[j] += sign(v0) * coulomb[j];
                }
                if u[j].abs() > bounds[j] + 1e-9 {
                    return Err(DesignError::BeyondBounds {
                        period_ms: t_s * 1e3,
                        k,
                        input: j + 1,
                        value: u[j],
                        bound: bounds[j],
                    });
                }
            }
            u_flat.extend(u.iter());
        }
        periods.push(PeriodTable {
            period_ns,
            horizon: n_int as u32,
            gain: gain_flat,
            u_ff: u_flat,
            x_ref: x_ref
                .iter()
                .flat_map(|x| x.iter().copied().collect::<Vec<_>>())
                .collect(),
            hold_gain: (0..2)
                .flat_map(|i| (0..4).map(move |j| (i, j)))
                .map(|(i, j)| hold[(i, j)])
                .collect(),
            estimator: None,
        });
        progress(done + 1, spec.periods_ns.len());
    }
    crate::spec::assemble_table(plant, spec, (4, 2, 0), t_final_ns, periods)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn xy_spec(kind: DesignKind, periods_ms: &[u64]) -> (PlantConfig, DesignSpec) {
        let plant = PlantConfig::preset_defaults(Preset::XyTable, vec![0.0; 4]);
        let spec = DesignSpec {
            kind,
            table: PathBuf::from("unused.rctl"),
            periods_ns: periods_ms.iter().map(|p| p * 1_000_000).collect(),
            substeps: 10,
            coulomb_feedforward: true,
            tracker: Weights {
                q: vec![1e4, 1e4, 0.0, 0.0],
                r: vec![0.0, 0.0],
                h: vec![3e3, 3e3, 1e3, 1e3],
            },
            lqg: None,
            perturbation: (kind == DesignKind::Perturbation).then(|| Weights {
                q: vec![1e4, 1e4, 0.0, 0.0],
                r: vec![6.0, 0.5],
                h: vec![3e3, 3e3, 1e3, 1e3],
            }),
            trajectory: TrajectorySpec::Quintic {
                start: vec![0.0; 4],
                end: vec![0.6, 0.4, 0.0, 0.0],
                duration_s: 1.125,
            },
            soft_contact: None,
        };
        (plant, spec)
    }

    fn max_position_gain(t: &GainTable, period_ms: u64) -> f64 {
        let p = t.period(period_ms * 1_000_000).unwrap();
        // K = [[k_x, 0, k_vx, 0], [0, k_y, 0, k_vy]]: the position entries of every interval.
        p.gain
            .chunks(8)
            .map(|k| k[0].abs().max(k[5].abs()))
            .fold(0.0, f64::max)
    }

    #[test]
    fn feedback_decreases_as_the_sampling_time_increases() {
        // The thesis (section 3.3, Figs. 3.3c,d-3.5c,d): larger sampling times, smaller gains.
        let (plant, spec) = xy_spec(DesignKind::Tracker, &[60, 100, 200]);
        let t = design(&plant, &spec, |_, _| {}).unwrap();
        let k: Vec<f64> = [60, 100, 200]
            .iter()
            .map(|&p| max_position_gain(&t, p))
            .collect();
        assert!(
            k[0] > k[1] && k[1] > k[2],
            "position gains {k:?} A/m at 60, 100, 200 ms"
        );
        // All periods share the time origin and the final time (1.125 s scaled to 1.2 s).
        assert_eq!(t.header.t_final_ns, 1_200_000_000);
        assert_eq!(
            t.periods.iter().map(|p| p.horizon).collect::<Vec<_>>(),
            vec![20, 12, 6]
        );
    }

    #[test]
    fn the_r_zero_tracker_follows_the_reference_on_the_nominal_model() {
        // On the linear model (29a) from x_r(0), the tracker's law keeps the sampled state on
        // the reference to a fraction of a millimetre at 60 ms.
        let (plant, mut spec) = xy_spec(DesignKind::Tracker, &[60]);
        spec.coulomb_feedforward = false;
        let t = design(&plant, &spec, |_, _| {}).unwrap();
        let p = t.period(60_000_000).unwrap();
        let xy = plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE);
        let (a, b) = xy.linear_part();
        let d = dlq::discretize_lti(&a, &b, &Matrix4::zeros(), &Matrix2::zeros(), 0.06).unwrap();
        let mut x = Vector4::zeros();
        let mut worst = 0.0f64;
        for k in 0..p.horizon as usize {
            let kk = SMatrix::<f64, 2, 4>::from_row_slice(p.gain_at(k, 4, 2));
            let xr = Vector4::from_column_slice(p.x_ref_at(k, 4));
            let u = Vector2::from_column_slice(p.u_ff_at(k, 2)) - kk * (x - xr);
            x = d.phi * x + d.gamma * u;
            let xr1 = Vector4::from_column_slice(p.x_ref_at(k + 1, 4));
            worst = worst.max((x[0] - xr1[0]).abs()).max((x[1] - xr1[1]).abs());
        }
        assert!(
            worst < 5e-4,
            "sampled deviation {worst} m on the nominal model"
        );
        let end = Vector4::from_column_slice(p.x_ref_at(p.horizon as usize, 4));
        assert!((end - Vector4::new(0.6, 0.4, 0.0, 0.0)).amax() < 1e-12);
    }

    #[test]
    fn the_perturbation_table_holds_the_open_loop_response_and_the_regulator() {
        let (plant, spec) = xy_spec(DesignKind::Perturbation, &[100]);
        let t = design(&plant, &spec, |_, _| {}).unwrap();
        let p = t.period(100_000_000).unwrap();
        // The regulator's gains are much smaller than the R = 0 tracker's.
        let (plant_t, spec_t) = xy_spec(DesignKind::Tracker, &[100]);
        let tracker = design(&plant_t, &spec_t, |_, _| {}).unwrap();
        assert!(max_position_gain(&t, 100) < 0.5 * max_position_gain(&tracker, 100));
        // x_ref starts at the reference's start and ends near its end (the tracker's response).
        assert_eq!(p.x_ref_at(0, 4), &[0.0; 4]);
        let end = p.x_ref_at(p.horizon as usize, 4);
        assert!(
            (end[0] - 0.6).abs() < 2e-3 && (end[1] - 0.4).abs() < 2e-3,
            "{end:?}"
        );
    }

    #[test]
    fn coulomb_feedforward_follows_29b_to_32() {
        let (plant, mut spec) = xy_spec(DesignKind::Tracker, &[100]);
        spec.coulomb_feedforward = false;
        let without = design(&plant, &spec, |_, _| {}).unwrap();
        spec.coulomb_feedforward = true;
        let with = design(&plant, &spec, |_, _| {}).unwrap();
        let (a, b) = (
            without.period(100_000_000).unwrap(),
            with.period(100_000_000).unwrap(),
        );
        let n = a.horizon as usize;
        // Moving forward the whole motion (rest to rest: the first interval starts at zero
        // velocity, where sign(0) gives no compensation): +c/b = 0.5 A on both axes.
        for k in 1..n - 1 {
            let du: Vec<f64> = (0..2)
                .map(|j| b.u_ff_at(k, 2)[j] - a.u_ff_at(k, 2)[j])
                .collect();
            assert!(
                (du[0] - 0.5).abs() < 1e-12 && (du[1] - 0.5).abs() < 1e-12,
                "k = {k}: {du:?}"
            );
        }
        // The last interval ends at rest (velocity 0): no compensation there (m = 0).
        assert_eq!(b.u_ff_at(n - 1, 2), a.u_ff_at(n - 1, 2));
    }

    #[test]
    fn the_design_hash_changes_with_the_design_and_the_model() {
        let (plant, spec) = xy_spec(DesignKind::Tracker, &[100]);
        let h0 = design_hash(&plant, &spec).unwrap();
        assert_eq!(h0, design_hash(&plant, &spec).unwrap());
        let mut other = spec.clone();
        other.tracker.h[0] = 1.0;
        assert_ne!(h0, design_hash(&plant, &other).unwrap());
        let mut with_backlash = plant.clone();
        with_backlash.backlash = Some(plant_model::backlash::BacklashParams {
            joint: 0,
            width: 1e-3,
            motor_inertia: 0.2,
            stiffness: 1e4,
            damping: 1.0,
            encoder: plant_model::backlash::EncoderSide::Motor,
        });
        assert_ne!(h0, design_hash(&with_backlash, &spec).unwrap());
    }

    #[test]
    fn a_reference_too_fast_for_the_bounds_is_refused() {
        let (plant, mut spec) = xy_spec(DesignKind::Tracker, &[60]);
        spec.trajectory = TrajectorySpec::Quintic {
            start: vec![0.0; 4],
            end: vec![0.6, 0.4, 0.0, 0.0],
            duration_s: 0.3,
        };
        let e = design(&plant, &spec, |_, _| {}).unwrap_err();
        assert!(matches!(e, DesignError::BeyondBounds { .. }), "{e}");
    }

    #[test]
    fn a_trajectory_written_by_plant_sim_simulate_is_read_and_designed_for() {
        use plant_sim::simulate::{InputPiece, simulate, trajectory_csv};
        let plant = PlantConfig::preset_defaults(Preset::XyTable, vec![0.0; 4]);
        let pieces = [
            InputPiece {
                t_s: 0.0,
                u: vec![3.0, 2.0],
            },
            InputPiece {
                t_s: 0.4,
                u: vec![-3.0, -2.0],
            },
        ];
        let tol = plant_model::integrate::Tolerances::default();
        let r = simulate(&plant, &pieces, 0.8, tol, true).unwrap();
        let csv = trajectory_csv(&plant, &pieces, &r.trajectory);
        let expect = Expect::for_preset(Preset::XyTable, Some(dynamics_hash(&plant)));
        let t = Trajectory::parse_csv(Path::new("sim.csv"), &csv, &expect).unwrap();
        assert_eq!(t.x.last().unwrap(), &r.x_final);
        // Another model's hash is refused.
        let other = Expect::for_preset(Preset::XyTable, Some("00ff".into()));
        assert!(Trajectory::parse_csv(Path::new("sim.csv"), &csv, &other).is_err());
        // And the design tools take it as a reference.
        let dir = std::env::temp_dir().join(format!("robotctl-design-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("sim.csv");
        std::fs::write(&file, &csv).unwrap();
        let (_, mut spec) = xy_spec(DesignKind::Tracker, &[100]);
        spec.trajectory = TrajectorySpec::File(file);
        let table = design(&plant, &spec, |_, _| {}).unwrap();
        assert_eq!(table.header.t_final_ns, 800_000_000);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
