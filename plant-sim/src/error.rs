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
        "instance {instance:?} is in use by {holders}: the {port} is another plant's still after {waited_s} s (a plant started by hand, or one that does not stop); stop it (`kill <pid>`) or use another --instance"
    )]
    InstanceInUse {
        instance: String,
        port: bus::Port,
        /// `pid N (plant-<instance>)`, the instance's live nodes in other processes.
        holders: String,
        waited_s: u64,
    },
    /// A stop (SIGINT, SIGTERM) while waiting for a previous plant's port.
    #[error(
        "stopped while waiting for a previous plant of instance {instance:?} to give up its {port}"
    )]
    StoppedWaiting { instance: String, port: bus::Port },
}

pub(crate) fn os(what: &'static str) -> impl FnOnce(Errno) -> PlantError {
    move |source| PlantError::Os { what, source }
}
