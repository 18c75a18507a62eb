//! Plant models and integrators, and the `[plant]` section of a pair config.
//!
//! - [`model`]: the model interface `x' = f(x, u, t)`, `y = g(x)`.
//! - [`arm`]: the two-link rigid arm (IBM 7535 B 04 of the thesis, and a vertical arm).
//! - [`xy_table`]: the X-Y cartesian robot of the tracker chapter.
//! - [`linear_motor`]: the two-mass/spring linear motor with a force sensor (Shieh & McInnis).
//! - [`friction`]: Coulomb friction with a stick-slip treatment; [`backlash`]: a dead zone
//!   between motor and load; [`dcmotor`]: armature-controlled DC motors driving the joints
//!   (Shieh & McInnis (3)-(5)), the armature voltages as inputs.
//! - [`noise`], [`sensors`]: process and measurement noise, sensor quantization (and its
//!   validated settings).
//! - [`catalog`]: the presets by name, with their sizes and bounds, and the choice of outputs;
//!   [`presets`]: the model a config describes, as its concrete type (`with_model!`).
//! - [`integrate`]: fixed-step RK4 and adaptive Dormand-Prince 5(4).
//! - [`config`]: the `[plant]` section of a pair config, validated into typed values;
//!   [`hardware`]: its `[plant.hardware]` part; [`calibration`]: a drive's counts to SI and back.
//! - [`MAX_STATES`], [`MAX_INPUTS`], [`MAX_OUTPUTS`]: the largest model (the wire format carries
//!   exactly these; the plant process asserts they agree with `msgs` at compile time).
//!
//! Knows nothing about iceoryx2, processes, threads or the controller.

pub mod arm;
pub mod backlash;
pub mod calibration;
pub mod catalog;
pub mod config;
pub mod dcmotor;
pub mod friction;
pub mod hardware;
pub mod integrate;
pub mod linear_motor;
pub mod model;
pub mod noise;
pub mod presets;
pub mod sensors;
pub mod xy_table;

/// The most states a model has (`msgs::MAX_STATES` carries them).
pub const MAX_STATES: usize = 8;
/// The most actuator inputs a model has (`msgs::MAX_INPUTS`).
pub const MAX_INPUTS: usize = 4;
/// The most measured outputs a model has (`msgs::MAX_OUTPUTS`).
pub const MAX_OUTPUTS: usize = 8;
