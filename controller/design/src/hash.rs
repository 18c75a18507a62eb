//! The identity of a design: stable hashes of the model's parameters, of its nominal dynamics
//! (what a trajectory file carries) and of everything a table depends on (its header's
//! `design_hash`).

use crate::spec::{DesignSpec, TrajectorySpec};
use crate::trajectory::ReadError;
use plant_model::config::PlantConfig;

/// A stable identifier of the model's parameters ([`plant_model::presets::model_hash`]).
pub fn model_hash(plant: &PlantConfig) -> String {
    plant_model::presets::model_hash(plant)
}

/// The hash of the nominal dynamics a trajectory file carries (outputs, sensors, noise and
/// backlash of the running plant left out).
pub fn dynamics_hash(plant: &PlantConfig) -> String {
    plant_model::presets::dynamics_hash(plant)
}

/// A stable hash of everything the table depends on: the model's parameters, the design (the
/// trajectory file's contents included) and the table format.
pub fn design_hash(plant: &PlantConfig, spec: &DesignSpec) -> Result<String, ReadError> {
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
        TrajectorySpec::File(p) => h.update(&crate::trajectory::csv::read_bytes(p)?),
    };
    h.update(&gain_table::FORMAT_VERSION.to_le_bytes());
    h.update(format!("input_delay_ns={}", spec.input_delay_ns).as_bytes());
    if spec.backlash_inertia {
        // (Appended only when set: the hashes of the tables without it are unchanged.)
        h.update(b"backlash_inertia");
    }
    if spec.actuator_model == crate::spec::ActuatorModel::Full {
        // (Appended only when set, as above.)
        h.update(b"actuator_model=full");
    }
    if !spec.intervals.is_empty() {
        // (Appended only when set, as above.)
        h.update(format!("intervals={:?}", spec.intervals).as_bytes());
    }
    Ok(h.finalize().to_hex().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::DesignKind;

    #[test]
    fn the_design_hash_changes_with_the_design_and_the_model() {
        let (plant, spec) = crate::testing::xy_spec(DesignKind::Tracker, &[100]);
        let h0 = design_hash(&plant, &spec).unwrap();
        assert_eq!(h0, design_hash(&plant, &spec).unwrap());
        let mut other = spec.clone();
        other.tracker.h[0] = 1.0;
        assert_ne!(h0, design_hash(&plant, &other).unwrap());
        let mut delayed = spec.clone();
        delayed.input_delay_ns = 80_000;
        assert_ne!(h0, design_hash(&plant, &delayed).unwrap());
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
}
