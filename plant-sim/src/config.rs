//! The `[plant]` section of a pair config (TOML), validated into typed values.
//!
//! A pair config is one file for both processes: `[plant]` is read here, `[controller]` by the
//! controller. Every table denies unknown fields; every value is checked, and an error names the
//! file, the field and the defect. Nothing is started on a config that fails.

use serde::{Deserialize, Deserializer};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A config that cannot be used, with where and why.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Syntax errors, unknown fields, wrong types (the message names the key and the line).
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    /// A value that parses but cannot be used.
    #[error("{file}: field `{field}`: {reason}")]
    Invalid {
        file: PathBuf,
        field: String,
        reason: String,
    },
}

/// A field-level defect before the file name is attached.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    pub field: String,
    pub reason: String,
}

impl FieldError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }

    pub fn in_file(self, file: &Path) -> ConfigError {
        ConfigError::Invalid {
            file: file.to_path_buf(),
            field: self.field,
            reason: self.reason,
        }
    }
}

/// Parse a duration written as a string with its unit (`"100ms"`, `"1.5s"`, `"250us"`).
pub fn de_duration<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
    let s = String::deserialize(d)?;
    humantime::parse_duration(s.trim()).map_err(|e| {
        serde::de::Error::custom(format!(
            "invalid duration {s:?}: {e} (write a number with a unit, e.g. \"100ms\")"
        ))
    })
}

/// Optional variant of [`de_duration`].
pub fn de_opt_duration<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Duration>, D::Error> {
    de_duration(d).map(Some)
}

pub use crate::presets::Preset;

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
}

/// The plant's mode with its parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantMode {
    /// Integrates on the wall clock, publishing a sample every `step`.
    Realtime { step: Duration },
    /// Integrates one requested interval at a time with `substeps` RK4 steps.
    Lockstep { substeps: u32 },
}

/// A validated `[plant]` section.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    pub preset: Preset,
    pub mode: PlantMode,
    pub x0: Vec<f64>,
}

pub const DEFAULT_STEP: Duration = Duration::from_millis(1);
pub const DEFAULT_SUBSTEPS: u32 = 10;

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
        Ok(PlantConfig {
            preset: self.model,
            mode,
            x0: self.x0.clone(),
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
}

/// Read a file, attaching its name to read errors.
pub fn read_file(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        file: path.to_path_buf(),
        source,
    })
}

/// Turn a TOML error into a one-line message that names the key, line and column.
pub fn parse_error(path: &Path, text: &str, e: &toml::de::Error) -> ConfigError {
    let mut message = e.message().trim().to_string();
    if let Some(span) = e.span() {
        let start = span.start.min(text.len());
        let line_start = text[..start].rfind('\n').map_or(0, |p| p + 1);
        let line_end = text[start..].find('\n').map_or(text.len(), |p| start + p);
        let line_no = text[..start].matches('\n').count() + 1;
        let col = start - line_start + 1;
        let source_line = text[line_start..line_end].trim();
        message = format!("line {line_no}, column {col} (`{source_line}`): {message}");
    }
    ConfigError::Parse {
        file: path.to_path_buf(),
        message,
    }
}

/// Parse the plant's part of a pair config from text (`path` is used in messages only).
pub fn parse_plant(path: &Path, text: &str) -> Result<PlantConfig, ConfigError> {
    let file: PlantFile = toml::from_str(text).map_err(|e| parse_error(path, text, &e))?;
    file.plant.validate().map_err(|e| e.in_file(path))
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
}
