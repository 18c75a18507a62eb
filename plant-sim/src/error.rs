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
    #[error("{what}: {error}")]
    Os { what: &'static str, error: Errno },
    #[error("hardware: {0}")]
    Hardware(HwError),
    /// `--require-rt` (`[plant.rt] require`) and a real-time step was refused.
    #[error(
        "the plant's real-time set-up was refused and --require-rt asks for all of it: {0}; grant it (README: Prerequisites and permissions) or run without --require-rt"
    )]
    RtRefused(String),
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

// By hand, not `#[from]`: the cause is in the message, so it is not also the `source()`
// (a chain printer would repeat it; ARCHITECTURE.md, "Errors").
impl From<HwError> for PlantError {
    fn from(e: HwError) -> Self {
        Self::Hardware(e)
    }
}

pub(crate) fn os(what: &'static str) -> impl FnOnce(Errno) -> PlantError {
    move |error| PlantError::Os { what, error }
}
