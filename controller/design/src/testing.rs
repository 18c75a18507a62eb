//! Test fixtures: the `[plant]` and `[design]` sections of a pair config, read as the daemon's
//! `config::parse_pair` reads them (the controller's own section and the cross-checks between
//! sections are the daemon's, and tested there).

use crate::spec::{DesignSpec, RawDesign};
use plant_model::config::{ConfigError, PlantConfig, parse_error, parse_plant};
use std::path::Path;

/// What the design tests read of a pair config.
#[derive(Debug)]
pub struct Sections {
    pub plant: PlantConfig,
    pub controller: ControllerSection,
    pub design: Option<DesignSpec>,
}

/// What the design tests read of `[controller]`.
#[derive(Debug, serde::Deserialize)]
pub struct ControllerSection {
    #[serde(deserialize_with = "plant_model::config::de_duration")]
    pub period: std::time::Duration,
}

#[derive(serde::Deserialize)]
struct DesignFile {
    controller: ControllerSection,
    design: Option<RawDesign>,
}

/// The `[plant]` and `[design]` of a pair config's text (`path` names it in messages and is the
/// base of its relative paths).
pub fn parse_pair(path: &Path, text: &str) -> Result<Sections, ConfigError> {
    let plant = parse_plant(path, text)?;
    let file: DesignFile = toml::from_str(text).map_err(|e| parse_error(path, text, &e))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let design = file
        .design
        .as_ref()
        .map(|d| d.validate(&plant, base))
        .transpose()
        .map_err(|e| e.in_file(path))?;
    Ok(Sections {
        plant,
        controller: file.controller,
        design,
    })
}
