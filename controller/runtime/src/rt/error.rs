//! How the loop fails, one enum per stage: setting up ([`SetupError`]: the bus, the plant's
//! first sample and its sizes, the collector thread) and running ([`RunError`]: the bus, a
//! lock-step plant that stops answering). [`LoopError`] is either, for the entry points that do
//! both.

use crate::tick::SizeError;
use bus::BusError;
use std::time::Duration;

/// Why the loop did not get to its first tick.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("no {what} from the plant of instance {instance:?} within {timeout:?}: is it running?")]
    PlantSilent {
        what: &'static str,
        instance: String,
        timeout: Duration,
    },
    #[error(transparent)]
    Sizes(#[from] SizeError),
    #[error("stopped before the bus came up")]
    StoppedBeforeStart,
    #[error("cannot start the telemetry collector thread: {0}")]
    Collector(std::io::Error),
    /// `--require-rt` (`[controller.rt] require`) and a real-time step was refused.
    #[error(
        "the loop's real-time set-up was refused and --require-rt asks for all of it: {0}; grant it (README: Prerequisites and permissions) or run without --require-rt"
    )]
    RtRefused(String),
}

/// Why the running loop stopped short.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("no {what} from the plant of instance {instance:?} within {timeout:?}: is it running?")]
    PlantSilent {
        what: &'static str,
        instance: String,
        timeout: Duration,
    },
}

/// A failure while waiting for the plant's first answer is a set-up failure.
impl From<RunError> for SetupError {
    fn from(e: RunError) -> Self {
        match e {
            RunError::Bus(e) => SetupError::Bus(e),
            RunError::PlantSilent {
                what,
                instance,
                timeout,
            } => SetupError::PlantSilent {
                what,
                instance,
                timeout,
            },
        }
    }
}

/// Why [`crate::rt::run_loop`] or [`crate::rt::run_in_process`] failed.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error(transparent)]
    Setup(#[from] SetupError),
    #[error(transparent)]
    Run(#[from] RunError),
}
