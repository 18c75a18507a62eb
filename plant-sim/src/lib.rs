//! The plant process of the robotctl pair: it integrates a model (from `plant-model`) or drives
//! a hardware backend, and talks to the controller over the iceoryx2 bus (`bus`).
//!
//! - [`process`]: the plant process (dispatch to the simulated or the hardware plant, in real
//!   time or lock-step) and the in-process [`process::Stepper`].
//! - [`step_loop`]: the real-time and lock-step loops on the bus, over a pluggable source;
//!   `simulated`: the model as a source; [`drive`]: the drive state both sources keep
//!   (commands, watchdog, stops, samples); [`error`]: the plant's errors.
//! - [`hw`]: the hardware backend (frames, UDP and loopback backends) and the hardware source
//!   ([`hw::plant`]); [`device`]: the stub device that stands in for a drive.
//! - [`simulate`]: open-loop integration with the adaptive integrator.
//! - [`cli`]: the command line (`run`, `device`, `simulate`); the binary is a few lines over it.

pub mod cli;
pub mod device;
pub mod drive;
pub mod error;
pub mod hw;
pub mod process;
pub mod simulate;
mod simulated;
pub mod step_loop;

// The wire format carries exactly the largest model.
const _: () = assert!(plant_model::MAX_STATES == msgs::MAX_STATES);
const _: () = assert!(plant_model::MAX_INPUTS == msgs::MAX_INPUTS);
const _: () = assert!(plant_model::MAX_OUTPUTS == msgs::MAX_OUTPUTS);
