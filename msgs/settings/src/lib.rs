//! The vocabulary of validated configs that every crate of the pair shares, and nothing else:
//! the errors that name a file, a field and the defect ([`ConfigError`], [`FieldError`]),
//! durations written with their unit, the TOML error turned into one line, and the real-time
//! request of a loop ([`RtRequest`], applied by `bus::rtsetup`).
//!
//! Knows nothing about the bus, the models or the controller.

use serde::{Deserialize, Deserializer};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A config that cannot be used, with where and why.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: PathBuf,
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
    if s.trim().starts_with('-') {
        return Err(serde::de::Error::custom(format!(
            "invalid duration {s:?}: a duration is negative, it must be positive"
        )));
    }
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

/// `[plant.rt]` / `[controller.rt]`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtRequest {
    /// Lock all current and future pages in memory.
    #[serde(default)]
    pub mlockall: bool,
    /// SCHED_FIFO with this priority (1-99).
    #[serde(default)]
    pub priority: Option<u8>,
    /// Pin the loop thread to this CPU.
    #[serde(default)]
    pub cpu: Option<usize>,
}

impl RtRequest {
    /// Check the values; the field names are given relative to `section` (e.g. `plant.rt`).
    pub fn validate(&self, section: &str) -> Result<(), FieldError> {
        if let Some(p) = self.priority
            && !(1..=99).contains(&p)
        {
            return Err(FieldError::new(
                format!("{section}.priority"),
                format!("SCHED_FIFO priorities are 1 to 99, got {p}"),
            ));
        }
        Ok(())
    }
}
