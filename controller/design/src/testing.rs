//! Test fixtures: the `[plant]` and `[design]` sections of a pair config, read as the daemon's
//! `config::parse_pair` reads them (the controller's own section and the cross-checks between
//! sections are the daemon's, and tested there), and the X-Y table's spec of the thesis.

use crate::spec::{DesignKind, DesignSpec, RawDesign, TrajectorySpec, Weights};
use plant_model::config::{ConfigError, PlantConfig, Preset, parse_error, parse_plant};
use std::path::{Path, PathBuf};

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

/// The X-Y table's tracker or perturbation spec: 0.6 m, 0.4 m in 1.125 s, the weights of the
/// thesis, at the periods (ms).
pub fn xy_spec(kind: DesignKind, periods_ms: &[u64]) -> (PlantConfig, DesignSpec) {
    let plant = PlantConfig::preset_defaults(Preset::XyTable, vec![0.0; 4]);
    let spec = DesignSpec {
        kind,
        table: PathBuf::from("unused.rctl"),
        periods_ns: periods_ms.iter().map(|p| p * 1_000_000).collect(),
        intervals: Vec::new(),
        substeps: 10,
        coulomb_feedforward: true,
        backlash_inertia: false,
        actuator_model: crate::spec::ActuatorModel::Reduced,
        input_delay_ns: 0,
        gramian_window: 4,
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

/// A small deterministic generator for the sampled tests (a 64-bit LCG, Knuth's MMIX constants).
pub(crate) struct Lcg(pub u64);

impl Lcg {
    /// Uniform in `[0, 1)`.
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `[a, b)`.
    pub fn uniform(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }

    /// Uniform in `lo..=hi`.
    pub fn int(&mut self, lo: usize, hi: usize) -> usize {
        lo + ((self.next() * (hi - lo + 1) as f64) as usize).min(hi - lo)
    }

    /// A matrix of entries uniform in `[-1, 1)`.
    pub fn matrix(&mut self, r: usize, c: usize) -> nalgebra::DMatrix<f64> {
        nalgebra::DMatrix::from_fn(r, c, |_, _| self.uniform(-1.0, 1.0))
    }
}
