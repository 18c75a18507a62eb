//! The plant process's errors: the bus, the OS (epoll, timerfd), the noise settings, the
//! hardware path.

use crate::hw::HwError;
use bus::BusError;
use nix::errno::Errno;

#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("noise: {0}")]
    Noise(String),
    #[error("an in-process plant runs in lock-step mode only (plant.mode = \"lockstep\")")]
    NotLockstep,
    #[error("{what}: {source}")]
    Os { what: &'static str, source: Errno },
    #[error("hardware: {0}")]
    Hardware(#[from] HwError),
    #[error(
        "instance {instance:?} is in use by another plant: its {port} is still there after {waited_s} s (a plant started by hand, or one that does not stop); stop it (`pkill -f 'plant-sim run.*--instance {instance}'`) or use another --instance"
    )]
    InstanceInUse {
        instance: String,
        port: bus::Port,
        waited_s: u64,
    },
}

pub(crate) fn os(what: &'static str) -> impl FnOnce(Errno) -> PlantError {
    move |source| PlantError::Os { what, source }
}
