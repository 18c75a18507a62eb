//! The plant process: serves the bus until asked to stop, from the simulated model (real time
//! or lock-step) or a hardware backend (real time), and the in-process lock-step plant.
//!
//! This module dispatches: the config's model to its concrete type, the hardware path to
//! [`crate::hw::plant`], the simulated one ([`crate::simulated`]) to the step loop of its mode
//! ([`crate::step_loop`]). The drive state is [`crate::drive`].

use crate::simulated::Simulated;
use crate::step_loop;
use plant_model::config::{PlantConfig, PlantMode};
use plant_model::model::Model;
use std::sync::atomic::{AtomicBool, Ordering};

pub use crate::drive::PlantStats;
pub use crate::error::PlantError;
pub use crate::step_loop::Stepper;

/// Run the plant of `cfg` on instance `instance` until `stop` becomes true.
pub fn run(cfg: &PlantConfig, instance: &str, stop: &AtomicBool) -> Result<PlantStats, PlantError> {
    // A non-real-time thread removes a crashed controller's resources (iceoryx2's dead-node
    // state), so a restarted one can join without manual clean-up.
    let janitor_stop = std::sync::Arc::new(AtomicBool::new(false));
    let janitor = {
        let (stop, instance) = (janitor_stop.clone(), instance.to_string());
        std::thread::Builder::new()
            .name("janitor".into())
            .spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    bus::clean_dead_nodes(&instance);
                    std::thread::sleep(bus::JANITOR_PERIOD);
                }
            })
            .ok()
    };
    let r = if let Some(hw) = &cfg.hardware {
        plant_model::with_model!(plant_model::presets::build(cfg), |m| crate::hw::plant::run(
            &m, cfg, hw, instance, stop
        ))
    } else {
        plant_model::with_model!(plant_model::presets::build(cfg), |m| run_model(
            m, cfg, instance, stop
        ))
    };
    janitor_stop.store(true, Ordering::Relaxed);
    if let Some(j) = janitor {
        let _ = j.join();
    }
    r
}

fn run_model<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY> + Send>(
    model: M,
    cfg: &PlantConfig,
    instance: &str,
    stop: &AtomicBool,
) -> Result<PlantStats, PlantError> {
    let plant = Simulated::<M, NX, NU, NY>::new(model, cfg)?;
    let rt_setup = bus::rtsetup::apply(&cfg.rt);
    bus::rtsetup::log(&rt_setup, "the plant", &cfg.rt);
    bus::rtsetup::required(&rt_setup, &cfg.rt).map_err(PlantError::RtRefused)?;
    match cfg.mode {
        PlantMode::Realtime { step } => {
            let mut plant = plant.realtime(step);
            step_loop::realtime(&mut plant, step, instance, stop)?;
            Ok(plant.finish())
        }
        PlantMode::Lockstep { substeps } => {
            let mut plant = plant.lockstep(substeps);
            step_loop::lockstep(&mut plant, substeps, instance, stop)?;
            Ok(plant.finish())
        }
    }
}

/// Build the plant of `cfg` as the plant process would (its model, sensors and noise), without
/// a bus or a clock: what `controller check` runs so that it refuses what the plant would.
pub fn validate(cfg: &PlantConfig) -> Result<(), PlantError> {
    plant_model::with_model!(plant_model::presets::build(cfg), |m| {
        Simulated::new(m, cfg).map(drop)
    })
}

/// The in-process lock-step plant of `cfg` (its mode must be lock-step).
pub fn stepper(cfg: &PlantConfig) -> Result<Box<dyn Stepper>, PlantError> {
    let PlantMode::Lockstep { substeps } = cfg.mode else {
        return Err(PlantError::NotLockstep);
    };
    plant_model::with_model!(plant_model::presets::build(cfg), |m| {
        let plant = Simulated::new(m, cfg)?.lockstep(substeps);
        Ok(Box::new(plant) as Box<dyn Stepper>)
    })
}
