//! Gain tables: the file a controller design writes and a run loads, with its codec.
//!
//! One file per controller design. For each sampling period of a scenario it holds the sequence
//! of gains `K_k` (m×n), feed-forwards `u_ff_k` (m) and reference states `x_ref_k` (n), the
//! regulator gain that holds the final reference after the final time, optionally the arrays an
//! estimator in the loop needs, and a header naming the model and the design it came from.
//!
//! # File layout
//!
//! All integers little-endian:
//!
//! | offset | size | field |
//! | --- | --- | --- |
//! | 0 | 8 | [`MAGIC`], the bytes `RCTLGAIN` |
//! | 8 | 4 | [`FORMAT_VERSION`], `u32` |
//! | 12 | 8 | payload length in bytes, `u64` |
//! | 20 | 4 | CRC-32 (IEEE, as computed by `crc32fast`) of the payload, `u32` |
//! | 24 | length | payload |
//!
//! The payload is the bincode 2 encoding of a [`GainTable`] with
//! `bincode::config::standard()` (variable-length integers, little-endian, `f64` as 8 raw
//! bytes), through serde. Nothing follows the payload. This module is the only place that
//! encodes or decodes it (the project keeps bincode behind one codec module); bump
//! [`FORMAT_VERSION`] with any change of the types below or of their meaning.
//!
//! # Arrays
//!
//! Matrices are flat `Vec<f64>` in row-major order, one block per sampling interval
//! `k = 0..N-1`, with `N = t_final / period` ([`PeriodTable::horizon`]):
//!
//! | array | length | block of interval k |
//! | --- | --- | --- |
//! | `gain` | N·m·n | `K_k`, m×n |
//! | `u_ff` | N·m | `u_ff_k` |
//! | `x_ref` | (N+1)·n | `x_ref_k`; the last block is the final reference `x_ref_N` |
//! | `hold_gain` | m·n | one m×n gain, used after the final time |
//! | `gain_u` | N·m·m | `K_u_k`, m×m: the gain on `u_{k-1} - u_ff_{k-1}` (zeros without input delay) |
//! | `hold_gain_u` | m·m | the hold gain's `K_u` block |
//! | `estimator.phi_minus_hc` | N·n·n | `Phi_k - H_k C_k` |
//! | `estimator.h` | N·n·p | `H_k` |
//! | `estimator.gamma` | N·n·m | `Gamma_k` (with an input delay `Gamma0_k`) |
//! | `estimator.gamma1` | N·n·m | `Gamma1_k`, the previous input's (zeros without input delay) |
//! | `estimator.c` | N·p·n | `C_k` |
//!
//! Each period also holds `input_delay_ns`, the delay `tau` (`0 <= tau < period`) from the
//! sampling instant to the input's application it was designed for; the law is then
//! `u_k = u_ff_k - K_k (x_k - x_ref_k) - K_u_k (u_{k-1} - u_ff_{k-1})`. Format version 1 (without
//! them) is still read, as a table without input delay.
//!
//! A period may be sampled unequally (thesis (19c), format version 4): `intervals_ns` then holds
//! its N intervals `t_(k+1) - t_k` (positive, summing to the final time, each above the input
//! delay), `N` is their number rather than `t_final / period`, and `period_ns` is the schedule's
//! key and the interval of the hold after the final time. Empty, every interval is `period_ns`
//! (every table of versions 1 to 3).
//!
//! A decoded table is always [validated](GainTable::validate): after [`decode`] or
//! [`read_file`] the accessors ([`PeriodTable::gain_at`], ...) index within bounds for the
//! header's sizes, without allocating, so they can run in the real-time tick.

//! # Modules
//!
//! - `types`: the table ([`GainTable`], [`TableHeader`], [`PeriodTable`], [`EstimatorTable`])
//!   and its accessors;
//! - `validate`: [`GainTable::validate`], the table's own consistency ([`InvalidTable`]);
//! - `expect`: [`GainTable::expect`] and [`GainTable::expect_runnable`], the table against what
//!   a config asks ([`StaleTable`]);
//! - `codec`: [`encode`] and [`decode`] of the file's bytes ([`EncodeError`], [`DecodeError`]);
//! - `file`: [`read_file`] and the atomic [`write_file`] ([`ReadError`], [`WriteError`]);
//! - `info`: the summary `controller table info` prints ([`info`], [`TableInfo`]).
//!
//! Every item is re-exported here: the crate's paths are `gain_table::Item`.

mod codec;
mod expect;
mod file;
mod info;
mod show;
mod types;
mod validate;

pub use codec::{
    DecodeError, EncodeError, FORMAT_VERSION, HEADER_BYTES, MAGIC, MAX_PAYLOAD_BYTES,
    OLDEST_READ_VERSION, decode, encode,
};
pub use expect::StaleTable;
pub use file::{ReadError, WriteError, read_file, write_file};
pub use info::{PeriodInfo, TableInfo, info};
pub use types::{
    EstimatorTable, GainTable, MAX_HORIZON, MAX_INPUTS, MAX_OUTPUTS, MAX_STATES, PeriodTable,
    TableHeader,
};
pub use validate::InvalidTable;

#[cfg(test)]
mod testing;
