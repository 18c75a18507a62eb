//! The controller's real-time runtime: everything the loop thread runs, and what carries its
//! records out.
//!
//! Read top-down (each module uses only those below it):
//! - [`rt`]: the loop driver (real-time deadlines, lock-step over the bus, in process).
//! - [`swap`]: period swaps and the loop's requests from the control plane.
//! - [`tick`]: one tick on one sample, allocation-free.
//! - [`schedule`]: `K[k]`, `u_ff[k]`, `x_ref[k]` on a period, and the clamped law.
//! - [`force`]: the outer force loop of a soft-contact table.
//! - [`telemetry`]: tick records out of the loop (SPSC ring), histograms, live counters.
//! - [`trace`]: the trace on disk (`trace.csv`, `trace.bin`), streamed by the collector;
//!   [`figures`]: what the collector computes from the rows as they stream past.
//! - [`truth`]: the plant's true state between the samples (`truth.csv`), its collector thread
//!   (off the loop) and reader.
//! - [`types`]: what several of them share (phases, daemon states, requests and refusals, trip
//!   reasons, the trace row and the tick record).
//!
//! Knows nothing about tokio, the design mathematics or the optimizers.

pub mod figures;
pub mod force;
pub mod rt;
pub mod schedule;
pub mod swap;
pub mod telemetry;
pub mod tick;
pub mod trace;
pub mod truth;
pub mod types;

// A table the runtime loads fits the bus.
const _: () = assert!(gain_table::MAX_STATES as usize == msgs::MAX_STATES);
const _: () = assert!(gain_table::MAX_INPUTS as usize == msgs::MAX_INPUTS);
const _: () = assert!(gain_table::MAX_OUTPUTS as usize == msgs::MAX_OUTPUTS);
