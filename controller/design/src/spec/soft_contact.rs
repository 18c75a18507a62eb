//! `[design.soft_contact]`: the soft-positioning design of the linear motor against its
//! barrier ([`crate::softcontact`]) as written and validated against the plant.

use crate::place::C64;
use nalgebra::Complex;
use plant_model::config::{FieldError, PlantConfig, Preset, de_duration, de_opt_duration};
use plant_model::linear_motor::MotorParams;
use serde::Deserialize;
use std::time::Duration;

/// The contact threshold is at least this many standard deviations of the force sensor's noise
/// (`sqrt(theta[1])`): noise alone is not taken for contact.
pub const NOISE_MARGIN: f64 = 4.0;

/// What the compensator measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Hash)]
pub enum Measure {
    /// The encoder `x1` and the force sensor `k (x1 - x2)`.
    #[serde(rename = "encoder+force")]
    EncoderForce,
    /// The encoder only: position feedback.
    #[serde(rename = "encoder")]
    Encoder,
}

/// `[design.soft_contact]` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSoftContact {
    /// `"encoder+force"` or `"encoder"`.
    pub measure: Measure,
    /// Duration of the approach motion (rounded up to a multiple of every period).
    #[serde(deserialize_with = "de_duration")]
    pub duration: Duration,
    /// The contact force to hold (N).
    pub preload_n: f64,
    /// Force design: the static contact force the reference's end point alone gives (N).
    #[serde(default)]
    pub approach_force_n: Option<f64>,
    /// Force design: contact is detected once the measured force exceeds this (N).
    #[serde(default)]
    pub contact_threshold_n: Option<f64>,
    /// Force design: the time constant of the force loop, e.g. `"200ms"`.
    #[serde(default, deserialize_with = "de_opt_duration")]
    pub force_time_constant: Option<Duration>,
    /// Force design: the bound of the force loop's reference correction (m).
    #[serde(default)]
    pub max_correction_m: Option<f64>,
    /// The prescribed closed-loop poles in the s-plane, `[re, im]` in 1/s (all four; complex
    /// ones in conjugate pairs); at period `T` they are `exp(s T)`.
    pub poles_per_s: Vec<[f64; 2]>,
    /// Diagonal of the predictor's system-noise intensity `Xi` (per state, SI per second).
    pub xi: Vec<f64>,
    /// Measurement covariance of the encoder (m^2) and the force sensor (N^2).
    pub theta: Vec<f64>,
}

/// The force loop of a validated force design.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceLoopSpec {
    pub approach_force_n: f64,
    pub contact_threshold_n: f64,
    pub time_constant_s: f64,
    pub max_correction_m: f64,
}

/// A validated `[design.soft_contact]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SoftContactSpec {
    pub measure: Measure,
    pub duration_s: f64,
    pub preload_n: f64,
    /// Present for `measure = "encoder+force"`.
    pub force_loop: Option<ForceLoopSpec>,
    pub poles_per_s: Vec<C64>,
    pub xi: [f64; 4],
    pub theta: [f64; 2],
    /// The start, `x1 = x2` at rest (the plant's `x0`).
    pub start_m: f64,
}

fn field(name: &str) -> String {
    format!("design.soft_contact.{name}")
}

fn positive(name: &str, v: f64) -> Result<f64, FieldError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(FieldError::new(
            field(name),
            format!("must be positive and finite, got {v}"),
        ))
    }
}

impl RawSoftContact {
    pub fn validate(&self, plant: &PlantConfig) -> Result<SoftContactSpec, FieldError> {
        if plant.preset != Preset::LinearMotor {
            return Err(FieldError::new(
                "design.kind",
                format!(
                    "\"soft_contact\" is designed for the linear motor; model {} is not it",
                    plant.preset.name()
                ),
            ));
        }
        if plant.outputs != plant_model::config::OutputsName::Sensors {
            return Err(FieldError::new(
                "plant.outputs",
                "a soft-contact design reads the report's sensors (encoder and force sensor): set outputs = \"sensors\"",
            ));
        }
        if plant.backlash.is_some() {
            return Err(FieldError::new(
                "plant.backlash",
                "the soft-contact design has no model of a backlash",
            ));
        }
        let x0 = &plant.x0;
        if x0.len() != 4 || x0[0] != x0[1] || x0[2] != 0.0 || x0[3] != 0.0 {
            return Err(FieldError::new(
                "plant.x0",
                format!(
                    "the soft-contact motion starts at rest with the spring relaxed (x1 = x2, zero velocities), got {x0:?}"
                ),
            ));
        }
        let d = MotorParams::BENCH.barrier_m;
        if x0[1] >= d {
            return Err(FieldError::new(
                "plant.x0",
                format!("m2 must start short of the barrier at x2 = {d} m"),
            ));
        }
        if self.duration.is_zero() {
            return Err(FieldError::new(field("duration"), "must be positive"));
        }
        let preload_n = positive("preload_n", self.preload_n)?;
        let force_only = [
            ("approach_force_n", self.approach_force_n.is_some()),
            ("contact_threshold_n", self.contact_threshold_n.is_some()),
            ("force_time_constant", self.force_time_constant.is_some()),
            ("max_correction_m", self.max_correction_m.is_some()),
        ];
        let force_loop = match self.measure {
            Measure::Encoder => {
                if let Some((name, _)) = force_only.iter().find(|(_, set)| *set) {
                    return Err(FieldError::new(
                        field(name),
                        "applies to measure = \"encoder+force\" only: without the force sensor there is no force loop, and the reference's end point alone holds the preload",
                    ));
                }
                None
            }
            Measure::EncoderForce => {
                let need = |name: &str, v: Option<f64>| {
                    v.ok_or_else(|| {
                        FieldError::new(
                            field(name),
                            "is required with measure = \"encoder+force\" (the force loop)",
                        )
                    })
                    .and_then(|v| positive(name, v))
                };
                let approach_force_n = need("approach_force_n", self.approach_force_n)?;
                let contact_threshold_n = need("contact_threshold_n", self.contact_threshold_n)?;
                let time_constant_s = need(
                    "force_time_constant",
                    self.force_time_constant.map(|d| d.as_secs_f64()),
                )?;
                let max_correction_m = need("max_correction_m", self.max_correction_m)?;
                if approach_force_n >= preload_n {
                    return Err(FieldError::new(
                        field("approach_force_n"),
                        format!(
                            "{approach_force_n} N must be below the preload {preload_n} N (the force loop supplies the rest)"
                        ),
                    ));
                }
                let sigma = self.theta.get(1).copied().unwrap_or(0.0).max(0.0).sqrt();
                if contact_threshold_n < NOISE_MARGIN * sigma {
                    return Err(FieldError::new(
                        field("contact_threshold_n"),
                        format!(
                            "{contact_threshold_n} N is within {NOISE_MARGIN} standard deviations ({sigma:.4} N, theta[1]) of the force sensor's noise: noise would be taken for contact"
                        ),
                    ));
                }
                if contact_threshold_n >= approach_force_n {
                    return Err(FieldError::new(
                        field("contact_threshold_n"),
                        format!(
                            "{contact_threshold_n} N must be below approach_force_n = {approach_force_n} N, or the motion's end may never be detected as contact"
                        ),
                    ));
                }
                Some(ForceLoopSpec {
                    approach_force_n,
                    contact_threshold_n,
                    time_constant_s,
                    max_correction_m,
                })
            }
        };
        if self.poles_per_s.len() != 4 {
            return Err(FieldError::new(
                field("poles_per_s"),
                format!(
                    "has {} poles, expected 4 (one per state; complex ones in conjugate pairs)",
                    self.poles_per_s.len()
                ),
            ));
        }
        if let Some(i) = self
            .poles_per_s
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite() && p[0] < 0.0))
        {
            return Err(FieldError::new(
                format!("{}[{i}]", field("poles_per_s")),
                format!(
                    "{:?}: an s-plane pole (1/s) with a negative real part is expected",
                    self.poles_per_s[i]
                ),
            ));
        }
        let four = |name: &str, v: &[f64], len: usize, strict: bool| -> Result<(), FieldError> {
            if v.len() != len {
                return Err(FieldError::new(
                    field(name),
                    format!("has {} entries, expected {len}", v.len()),
                ));
            }
            if let Some(i) = v
                .iter()
                .position(|x| !(x.is_finite() && (*x > 0.0 || (!strict && *x == 0.0))))
            {
                return Err(FieldError::new(
                    format!("{}[{i}]", field(name)),
                    format!(
                        "must be {} and finite, got {}",
                        if strict {
                            "positive"
                        } else {
                            "zero or positive"
                        },
                        v[i]
                    ),
                ));
            }
            Ok(())
        };
        four("xi", &self.xi, 4, false)?;
        four("theta", &self.theta, 2, true)?;
        Ok(SoftContactSpec {
            measure: self.measure,
            duration_s: self.duration.as_secs_f64(),
            preload_n,
            force_loop,
            poles_per_s: self
                .poles_per_s
                .iter()
                .map(|p| Complex::new(p[0], p[1]))
                .collect(),
            xi: [self.xi[0], self.xi[1], self.xi[2], self.xi[3]],
            theta: [self.theta[0], self.theta[1]],
            start_m: x0[0],
        })
    }
}
