//! Wire types of the controller/plant bus.
//!
//! Everything here is `#[repr(C)]`, `Copy` and `ZeroCopySend`, with a versioned iceoryx2
//! `type_name`: a controller and a plant built from different versions of this crate refuse to
//! connect instead of misreading shared memory. Bump the `vN` suffix of a type whenever its layout
//! or the meaning of a field changes.
//!
//! This crate holds no logic: sizes, field layouts, flag bits and service-name parts only.
//! Arrays have fixed maximum sizes; the live sizes travel in the message (`n_*` fields) and the
//! unused tail is zero.
//!
//! Units: SI throughout. Times are integer nanoseconds: `*_time_ns` on the plant's own time axis
//! (starts at 0 when the plant starts), `*_mono_ns` stamps of `CLOCK_MONOTONIC` (shared by all
//! processes of one machine).

use iceoryx2::prelude::ZeroCopySend;

/// Maximum number of plant states carried on the bus.
pub const MAX_STATES: usize = 8;
/// Maximum number of actuator inputs carried on the bus.
pub const MAX_INPUTS: usize = 4;
/// Maximum number of measured outputs carried on the bus.
pub const MAX_OUTPUTS: usize = 8;

/// Prefix of every service name; the full name is `<prefix>/<instance>/<topic>`.
pub const SERVICE_PREFIX: &str = "robotctl";
/// Topic of [`PlantSample`] publish-subscribe (real-time mode).
pub const TOPIC_SAMPLE: &str = "sample";
/// Topic of [`ActuatorCommand`] publish-subscribe (real-time mode).
pub const TOPIC_COMMAND: &str = "command";
/// Topic of the event the controller raises after publishing a command (real-time mode).
pub const TOPIC_COMMAND_EVENT: &str = "command_event";
/// Topic of [`StepRequest`] -> [`PlantSample`] request-response (lock-step mode).
pub const TOPIC_STEP: &str = "step";
/// Topic of the event the controller raises after sending a step request (lock-step mode).
pub const TOPIC_STEP_REQUEST_EVENT: &str = "step_request_event";
/// Topic of the event the plant raises after answering a step request (lock-step mode).
pub const TOPIC_STEP_RESPONSE_EVENT: &str = "step_response_event";
/// Topic of [`TrueStateBatch`] publish-subscribe: the plant's true state between the samples
/// (both modes, where `[plant] true_state_every` asks for it).
pub const TOPIC_TRUTH: &str = "truth";

/// Points of the true state one [`TrueStateBatch`] carries.
pub const TRUTH_POINTS: usize = 32;

/// Named bits of [`PlantSample::flags`].
pub mod sample_flags {
    /// `true_state` holds the simulator's true state (never set by a hardware plant).
    pub const TRUE_STATE_VALID: u32 = 1 << 0;
    /// `contact_force_n` holds a measured/modelled contact or spring force.
    pub const CONTACT_FORCE_VALID: u32 = 1 << 1;
    /// At least one command has been applied (`last_cmd_*` fields are meaningful).
    pub const COMMAND_APPLIED: u32 = 1 << 2;
    /// The applied input was clipped to the plant's actuator limits.
    pub const SATURATED: u32 = 1 << 3;
    /// The plant is executing a stop (safe action in progress).
    pub const STOPPING: u32 = 1 << 4;
    /// The plant has tripped (latched fault).
    pub const TRIPPED: u32 = 1 << 5;
    /// The sample was produced in lock-step mode (plant time is driven by the controller).
    pub const LOCKSTEP: u32 = 1 << 6;
    /// The drive is not enabled (no command yet, or the last one said [`super::command_flags::DISABLED`]):
    /// the plant stands still, its brakes held.
    pub const DRIVE_DISABLED: u32 = 1 << 7;
    /// Real time: the sample was taken at the controller's sampling instant (its
    /// `stamp_mono_ns` is the `sample_at_mono_ns` of a command); without it the plant samples
    /// on its own grid (no controller's grid yet, or a source that cannot sample on it).
    pub const ON_GRID: u32 = 1 << 8;
    /// Real time, a plant on the controller's grid: the sample of an instant was lost (a
    /// hardware drive's SYNC answer that did not come within
    /// `SYNC_ANSWER_TIMEOUT_CYCLES` of the backend's cycle) and this is the plant's newest
    /// measurement instead, stamped when it was taken. The controller takes it at once, as a
    /// late sample.
    pub const SUBSTITUTE: u32 = 1 << 9;
    /// Real time: the plant had no controller's grid when it published this sample (its own
    /// `step` grid: no `SYNC` or command with a sampling instant read yet; a restarted plant
    /// until the controller's next command). Such a sample says nothing of whether the plant
    /// samples on the grid: a `SYNC` sent but not yet read by the plant is not a plant that
    /// cannot sample at the instants.
    pub const FREE_RUNNING: u32 = 1 << 10;
}

/// Named bits of [`ActuatorCommand::flags`].
pub mod command_flags {
    /// The controller has tripped: the inputs are its safe action.
    pub const TRIP: u32 = 1 << 0;
    /// Hold: the controller regulates a fixed reference point (no motion in progress).
    pub const HOLD: u32 = 1 << 1;
    /// Approach: the controller brings the plant to the reference's initial state.
    pub const APPROACH: u32 = 1 << 2;
    /// At least one input was clamped to the actuator bounds.
    pub const SATURATED: u32 = 1 << 3;
    /// The last command of a run; the plant keeps holding it.
    pub const FINAL: u32 = 1 << 4;
    /// The controller is disarmed: the drive is to be disabled (the plant stands still, as
    /// before the first command); the inputs are ignored.
    pub const DISABLED: u32 = 1 << 5;
    /// Clears a latched plant trip (the first command of a run, and the first after `arm`).
    pub const RESET: u32 = 1 << 6;
    /// Carries only the sampling clock (`sample_at_mono_ns`, `period_ns`): the controller's
    /// first sampling instant, sent before its first tick. Inputs and other flags are ignored;
    /// the drive's state does not change.
    pub const SYNC: u32 = 1 << 7;
}

/// One sample of the plant, published by the plant process.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("robotctl.msgs.PlantSample.v2")]
pub struct PlantSample {
    /// Sequence number, incremented by one for every published sample, from 0.
    pub seq: u64,
    /// Plant time of the sample in ns (0 at plant start; lock-step: sum of requested intervals).
    pub plant_time_ns: u64,
    /// CLOCK_MONOTONIC stamp of the moment the sample was taken, in ns (with `ON_GRID`: the
    /// controller's sampling instant, exactly).
    pub stamp_mono_ns: u64,
    /// Sequence number of the last command applied (valid with `COMMAND_APPLIED`).
    pub last_cmd_seq: u64,
    /// CLOCK_MONOTONIC stamp of the moment the last command was applied, in ns.
    pub last_cmd_applied_mono_ns: u64,
    /// Measured outputs (with sensor noise and quantization where the plant has them).
    pub outputs: [f64; MAX_OUTPUTS],
    /// The simulator's true state, for logging only (valid with `TRUE_STATE_VALID`).
    pub true_state: [f64; MAX_STATES],
    /// The input the plant applied over the interval that ended with this sample.
    pub applied_inputs: [f64; MAX_INPUTS],
    /// Contact or spring force in N (valid with `CONTACT_FORCE_VALID`).
    pub contact_force_n: f64,
    /// Live number of `outputs`.
    pub n_outputs: u32,
    /// Live number of `true_state` entries.
    pub n_states: u32,
    /// Live number of `applied_inputs`.
    pub n_inputs: u32,
    /// Bits of [`sample_flags`].
    pub flags: u32,
}

/// The plant's true state at instants between the samples (every `[plant] true_state_every` of
/// plant time, at the end of the first integration step that reaches each multiple), published by
/// the plant after the step or sample that completed them, for logging only: the controller's
/// collector writes them into the run directory, the loop never reads them.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("robotctl.msgs.TrueStateBatch.v1")]
pub struct TrueStateBatch {
    /// Sequence number, incremented by one for every published batch, from 0 (a gap is a
    /// batch the subscriber's buffer lost).
    pub seq: u64,
    /// Plant time of each point in ns (the first `n_points`).
    pub plant_time_ns: [u64; TRUTH_POINTS],
    /// The true state of each point (the first `n_states` entries of the first `n_points`).
    pub true_state: [[f64; MAX_STATES]; TRUTH_POINTS],
    /// Points the plant could not record since the previous batch because this one was full
    /// (an integration interval longer than `TRUTH_POINTS` resolutions).
    pub dropped_points: u64,
    /// Live number of points.
    pub n_points: u32,
    /// Live number of states per point.
    pub n_states: u32,
}

/// One actuator command, published by the controller.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("robotctl.msgs.ActuatorCommand.v2")]
pub struct ActuatorCommand {
    /// Sequence number, incremented by one for every command, from 0.
    pub seq: u64,
    /// `seq` of the plant sample this command was computed from.
    pub answers_sample_seq: u64,
    /// CLOCK_MONOTONIC stamp taken by the controller just before publishing, in ns.
    pub stamp_mono_ns: u64,
    /// Sampling period the command was computed for, in ns.
    pub period_ns: u64,
    /// Identifier of the gain table (schedule) the command came from.
    pub table_id: u64,
    /// Index `k` of the sampling interval within the schedule.
    pub k: u64,
    /// CLOCK_MONOTONIC instant of the controller's next sampling instant (its next tick), in ns:
    /// a real-time plant samples its state exactly there, integrating to it (0: none given;
    /// the plant keeps the last grid, `period_ns` apart). Lock-step ignores it.
    pub sample_at_mono_ns: u64,
    /// Inputs, held by the plant until the next command (zero-order hold).
    pub inputs: [f64; MAX_INPUTS],
    /// Live number of `inputs`.
    pub n_inputs: u32,
    /// Bits of [`command_flags`].
    pub flags: u32,
}

/// Lock-step request: hold `command` over `interval_ns` of plant time, answer with the sample at
/// the end of the interval. `interval_ns == 0` integrates nothing and answers the current sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("robotctl.msgs.StepRequest.v2")]
pub struct StepRequest {
    /// The command to apply over the interval.
    pub command: ActuatorCommand,
    /// Length of the interval in ns of plant time.
    pub interval_ns: u64,
    /// The command's input delay τ in ns of plant time: the previous input is held over the
    /// first τ of the interval, the command's from there on (0: from the interval's start).
    /// Clipped to the interval.
    pub input_delay_ns: u64,
}

// The layouts, pinned at compile time: `#[repr(C)]` with the 8-byte fields first and the 4-byte
// ones last, so there is no padding anywhere and each size is the sum of its fields. A change of
// layout fails here first (and then needs a new `vN` of the type's name).
const U64: usize = size_of::<u64>();
const U32: usize = size_of::<u32>();
const F64: usize = size_of::<f64>();

const _: () = assert!(
    size_of::<PlantSample>()
        == 5 * U64 // seq, plant_time_ns, stamp_mono_ns, last_cmd_seq, last_cmd_applied_mono_ns
            + (MAX_OUTPUTS + MAX_STATES + MAX_INPUTS) * F64 // outputs, true_state, applied_inputs
            + F64 // contact_force_n
            + 4 * U32 // n_outputs, n_states, n_inputs, flags
);
// With today's maxima (8 outputs, 8 states, 4 inputs): the numbers a peer's build must agree on.
const _: () = assert!(size_of::<PlantSample>() == 224);
const _: () = assert!(align_of::<PlantSample>() == align_of::<u64>());
const _: () = assert!(
    core::mem::offset_of!(PlantSample, n_outputs)
        == 5 * U64 + (MAX_OUTPUTS + MAX_STATES + MAX_INPUTS + 1) * F64
);

const _: () = assert!(
    size_of::<ActuatorCommand>()
        == 7 * U64 // seq, answers_sample_seq, stamp_mono_ns, period_ns, table_id, k, sample_at_mono_ns
            + MAX_INPUTS * F64 // inputs
            + 2 * U32 // n_inputs, flags
);
const _: () = assert!(size_of::<ActuatorCommand>() == 96);
const _: () = assert!(align_of::<ActuatorCommand>() == align_of::<u64>());
const _: () =
    assert!(core::mem::offset_of!(ActuatorCommand, n_inputs) == 7 * U64 + MAX_INPUTS * F64);

const _: () = assert!(
    size_of::<TrueStateBatch>()
        == U64 // seq
            + TRUTH_POINTS * U64 // plant_time_ns
            + TRUTH_POINTS * MAX_STATES * F64 // true_state
            + U64 // dropped_points
            + 2 * U32 // n_points, n_states
);
const _: () = assert!(size_of::<TrueStateBatch>() == 2328);
const _: () = assert!(align_of::<TrueStateBatch>() == align_of::<u64>());

const _: () = assert!(
    size_of::<StepRequest>() == size_of::<ActuatorCommand>() + 2 * U64 // command, interval_ns, input_delay_ns
);
const _: () = assert!(size_of::<StepRequest>() == 112);
const _: () = assert!(align_of::<StepRequest>() == align_of::<u64>());
const _: () =
    assert!(core::mem::offset_of!(StepRequest, interval_ns) == size_of::<ActuatorCommand>());
