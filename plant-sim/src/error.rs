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
}

pub(crate) fn os(what: &'static str) -> impl FnOnce(Errno) -> PlantError {
    move |source| PlantError::Os { what, source }
}
