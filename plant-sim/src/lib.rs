//! The plant process of the robotctl pair: it integrates a model (from `plant-model`) or drives
//! a hardware backend, and talks to the controller over the iceoryx2 bus (`bus`).
//!
//! - [`process`]: the plant process (real-time and lock-step modes) and the in-process
//!   [`process::Stepper`].
//! - [`hw`]: the hardware backend (frames, calibration, UDP and loopback backends) and its
//!   plant loop; [`device`]: the stub device that stands in for a drive.
//! - [`simulate`]: open-loop integration with the adaptive integrator.

pub mod device;
pub mod hw;
pub mod process;
pub mod simulate;

// The wire format carries exactly the largest model.
const _: () = assert!(plant_model::MAX_STATES == msgs::MAX_STATES);
const _: () = assert!(plant_model::MAX_INPUTS == msgs::MAX_INPUTS);
const _: () = assert!(plant_model::MAX_OUTPUTS == msgs::MAX_OUTPUTS);
