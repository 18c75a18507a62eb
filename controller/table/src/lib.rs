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
//! | `estimator.phi_minus_hc` | N·n·n | `Phi_k - H_k C_k` |
//! | `estimator.h` | N·n·p | `H_k` |
//! | `estimator.gamma` | N·n·m | `Gamma_k` |
//! | `estimator.c` | N·p·n | `C_k` |
//!
//! A decoded table is always [validated](GainTable::validate): after [`decode`] or
//! [`read_file`] the accessors ([`PeriodTable::gain_at`], ...) index within bounds for the
//! header's sizes, without allocating, so they can run in the real-time tick.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The first 8 bytes of every gain-table file.
pub const MAGIC: [u8; 8] = *b"RCTLGAIN";

/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// Length of the fixed header before the payload: magic, version, length, checksum.
pub const HEADER_BYTES: usize = 8 + 4 + 8 + 4;

/// Largest payload written or read (1 GiB). It bounds what a crafted length prefix inside the
/// payload can make the decoder allocate.
pub const MAX_PAYLOAD_BYTES: u64 = 1 << 30;

/// [`MAX_PAYLOAD_BYTES`] as the decoder's limit.
const MAX_PAYLOAD_LEN: usize = 1 << 30;

/// The largest table: the bus maxima (`msgs::MAX_STATES`, `MAX_INPUTS`, `MAX_OUTPUTS`; the
/// runtime asserts at compile time that they agree, this crate knows nothing of the bus).
pub const MAX_STATES: u32 = 8;
/// See [`MAX_STATES`].
pub const MAX_INPUTS: u32 = 4;
/// See [`MAX_STATES`].
pub const MAX_OUTPUTS: u32 = 8;

/// What every period of a table shares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableHeader {
    /// n, the number of states (1..=8).
    pub n_states: u32,
    /// m, the number of inputs (1..=4).
    pub n_inputs: u32,
    /// p, the number of outputs of the estimator arrays (0..=8; at least 1 when any period has an
    /// estimator).
    pub n_outputs: u32,
    /// Model preset name, e.g. `"xy-table"`.
    pub model: String,
    /// Hex blake3 of the model parameters and the design config (computed by the designer).
    pub design_hash: String,
    /// Final time shared by all periods, in nanoseconds; every period divides it.
    pub t_final_ns: u64,
    /// The program that wrote the table, e.g. `"controller 0.1.0"`.
    pub created_by: String,
}

/// What an estimator in the loop needs, per sampling interval `k = 0..N-1`, row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorTable {
    /// `Phi_k - H_k C_k`, N × n × n.
    pub phi_minus_hc: Vec<f64>,
    /// Predictor gains `H_k`, N × n × p.
    pub h: Vec<f64>,
    /// Input matrices `Gamma_k`, N × n × m.
    pub gamma: Vec<f64>,
    /// Output matrices `C_k`, N × p × n.
    pub c: Vec<f64>,
}

/// The schedule of one sampling period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeriodTable {
    /// The sampling period, in nanoseconds.
    pub period_ns: u64,
    /// N, the number of intervals: `t_final_ns / period_ns`.
    pub horizon: u32,
    /// `K_k`, N × m × n, row-major per k.
    pub gain: Vec<f64>,
    /// `u_ff_k`, N × m.
    pub u_ff: Vec<f64>,
    /// `x_ref_k`, (N + 1) × n: includes the final reference state `x_ref_N`.
    pub x_ref: Vec<f64>,
    /// m × n regulator gain that holds `x_ref_N` after the final time.
    pub hold_gain: Vec<f64>,
    /// The estimator's arrays, when the design has an estimator in the loop.
    pub estimator: Option<EstimatorTable>,
}

/// A whole gain table: the header and one schedule per period, by increasing period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GainTable {
    pub header: TableHeader,
    pub periods: Vec<PeriodTable>,
}

/// Why a table was not read, written or accepted.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    // --- container ---
    #[error(
        "not a gain table: {len} bytes, shorter than the {HEADER_BYTES}-byte header of a gain table"
    )]
    TooShort { len: usize },
    #[error("not a gain table: the file starts with {} instead of \"RCTLGAIN\"", show_magic(.found))]
    BadMagic { found: [u8; 8] },
    #[error(
        "unsupported gain-table format version {found}: this build reads version {supported} (redesign the table with this build)"
    )]
    UnsupportedVersion { found: u32, supported: u32 },
    #[error("truncated: the header states a {stated}-byte payload, only {found} bytes follow it")]
    Truncated { stated: u64, found: u64 },
    #[error("trailing bytes: {extra} bytes follow the {stated}-byte payload")]
    Trailing { stated: u64, extra: u64 },
    #[error("the payload is {len} bytes, more than the {max}-byte limit of a gain table")]
    TooLarge { len: u64, max: u64 },
    #[error("corrupted: checksum of the payload is {found:08x}, the header says {stated:08x}")]
    Checksum { stated: u32, found: u32 },
    #[error("corrupted: cannot decode the payload: {0}")]
    Decode(bincode::error::DecodeError),
    #[error("corrupted: the payload decodes with {unread} bytes left over")]
    UnreadPayload { unread: usize },
    #[error("cannot encode the table: {0}")]
    Encode(bincode::error::EncodeError),

    // --- validation ---
    #[error("invalid table: {what} = {found} is out of range {min}..={max}")]
    Size {
        what: &'static str,
        found: u32,
        min: u32,
        max: u32,
    },
    #[error("invalid table: the final time is 0")]
    ZeroFinalTime,
    #[error("invalid table: no periods")]
    NoPeriods,
    #[error("invalid table: a period of 0 ns (period #{index})")]
    ZeroPeriod { index: usize },
    #[error("invalid table: period {} appears twice", show_period(*.period_ns))]
    DuplicatePeriod { period_ns: u64 },
    #[error(
        "invalid table: periods must increase, period {} follows {}",
        show_period(*.period_ns),
        show_period(*.previous_ns)
    )]
    UnsortedPeriods { previous_ns: u64, period_ns: u64 },
    #[error(
        "invalid table: period {} does not divide the final time {}",
        show_period(*.period_ns),
        show_period(*.t_final_ns)
    )]
    PeriodNotDividing { period_ns: u64, t_final_ns: u64 },
    #[error(
        "invalid table: period {}: horizon N = {found}, expected {expected} (final time / period)",
        show_period(*.period_ns)
    )]
    HorizonMismatch {
        period_ns: u64,
        expected: u64,
        found: u32,
    },
    #[error(
        "invalid table: period {}: {array} has {found} numbers, expected {expected} ({shape})",
        show_period(*.period_ns)
    )]
    ArrayLength {
        period_ns: u64,
        array: &'static str,
        shape: &'static str,
        expected: u64,
        found: usize,
    },
    #[error(
        "invalid table: period {}: {array}[{index}] is {value}, every number must be finite",
        show_period(*.period_ns)
    )]
    NonFinite {
        period_ns: u64,
        array: &'static str,
        index: usize,
        value: f64,
    },
    #[error(
        "invalid table: period {} has an estimator but the header has n_outputs = 0",
        show_period(*.period_ns)
    )]
    EstimatorWithoutOutputs { period_ns: u64 },

    // --- stale tables (GainTable::expect) ---
    #[error("stale table: designed for {found} states, the config's model has {expected}")]
    StatesMismatch { expected: usize, found: u32 },
    #[error("stale table: designed for {found} inputs, the config's model has {expected}")]
    InputsMismatch { expected: usize, found: u32 },
    #[error(
        "stale table: it holds periods {}, the config asks for {}",
        show_periods(.found),
        show_periods(.expected)
    )]
    PeriodsMismatch { expected: Vec<u64>, found: Vec<u64> },
    #[error(
        "stale table: it has no period of {} for the config's `{field}` (it holds {})",
        show_period(*.period_ns),
        show_periods(.found)
    )]
    MissingPeriod {
        field: String,
        period_ns: u64,
        found: Vec<u64>,
    },
    #[error("stale table: designed for model {found:?}, the config asks for {expected:?}")]
    ModelMismatch { expected: String, found: String },
    #[error(
        "stale table: design hash {found}, the config's model and design give {expected} (redesign)"
    )]
    DesignMismatch { expected: String, found: String },

    // --- files ---
    #[error("cannot {action} {}: {source}", .path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {source}", .path.display())]
    File {
        path: PathBuf,
        source: Box<TableError>,
    },
}

impl TableError {
    /// The error itself, or the one a [`TableError::File`] wraps.
    pub fn inner(&self) -> &TableError {
        match self {
            TableError::File { source, .. } => source.inner(),
            other => other,
        }
    }
}

/// `50 ms` when whole milliseconds, else `12345 ns`.
fn show_period(ns: u64) -> String {
    if ns != 0 && ns.is_multiple_of(1_000_000) {
        format!("{} ms", ns / 1_000_000)
    } else {
        format!("{ns} ns")
    }
}

fn show_periods(periods_ns: &[u64]) -> String {
    let list: Vec<String> = periods_ns.iter().map(|&ns| show_period(ns)).collect();
    format!("[{}]", list.join(", "))
}

fn show_magic(bytes: &[u8; 8]) -> String {
    format!("{:?}", String::from_utf8_lossy(bytes))
}

impl PeriodTable {
    /// `K_k`, the m×n row-major gain of interval `k` (n states, m inputs).
    ///
    /// # Panics
    /// If `k >= horizon` or the sizes are not the table's (never for a validated table with its
    /// header's sizes and `k < horizon`).
    #[inline]
    pub fn gain_at(&self, k: usize, n: usize, m: usize) -> &[f64] {
        let block = m * n;
        &self.gain[k * block..(k + 1) * block]
    }

    /// `u_ff_k`, the feed-forward of interval `k` (m inputs). Panics as [`Self::gain_at`].
    #[inline]
    pub fn u_ff_at(&self, k: usize, m: usize) -> &[f64] {
        &self.u_ff[k * m..(k + 1) * m]
    }

    /// `x_ref_k`, the reference state at step `k = 0..=N` (n states); `k = N` is the final
    /// reference. Panics if `k > horizon`.
    #[inline]
    pub fn x_ref_at(&self, k: usize, n: usize) -> &[f64] {
        &self.x_ref[k * n..(k + 1) * n]
    }

    /// The period in seconds.
    pub fn period_s(&self) -> f64 {
        self.period_ns as f64 / 1e9
    }
}

impl EstimatorTable {
    /// `Phi_k - H_k C_k`, n×n row-major. Panics if `k` is out of range.
    #[inline]
    pub fn phi_minus_hc_at(&self, k: usize, n: usize) -> &[f64] {
        let block = n * n;
        &self.phi_minus_hc[k * block..(k + 1) * block]
    }

    /// `H_k`, n×p row-major. Panics if `k` is out of range.
    #[inline]
    pub fn h_at(&self, k: usize, n: usize, p: usize) -> &[f64] {
        let block = n * p;
        &self.h[k * block..(k + 1) * block]
    }

    /// `Gamma_k`, n×m row-major. Panics if `k` is out of range.
    #[inline]
    pub fn gamma_at(&self, k: usize, n: usize, m: usize) -> &[f64] {
        let block = n * m;
        &self.gamma[k * block..(k + 1) * block]
    }

    /// `C_k`, p×n row-major. Panics if `k` is out of range.
    #[inline]
    pub fn c_at(&self, k: usize, p: usize, n: usize) -> &[f64] {
        let block = p * n;
        &self.c[k * block..(k + 1) * block]
    }
}

/// Checks one array of a period: its length, then that every number is finite.
fn check_array(
    period_ns: u64,
    array: &'static str,
    shape: &'static str,
    values: &[f64],
    expected: u64,
) -> Result<(), TableError> {
    if values.len() as u64 != expected {
        return Err(TableError::ArrayLength {
            period_ns,
            array,
            shape,
            expected,
            found: values.len(),
        });
    }
    if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(TableError::NonFinite {
            period_ns,
            array,
            index,
            value,
        });
    }
    Ok(())
}

fn check_size(what: &'static str, found: u32, min: u32, max: u32) -> Result<(), TableError> {
    if (min..=max).contains(&found) {
        Ok(())
    } else {
        Err(TableError::Size {
            what,
            found,
            min,
            max,
        })
    }
}

impl GainTable {
    /// Checks that the table is consistent: sizes within the bus maxima (1 ≤ n ≤ 8,
    /// 1 ≤ m ≤ 4, p ≤ 8), a positive final time, at least one period, periods positive,
    /// strictly increasing, each dividing the final time with `horizon = t_final / period`, every
    /// array of its exact length (see the module documentation), every number finite, and
    /// p ≥ 1 when a period has an estimator.
    pub fn validate(&self) -> Result<(), TableError> {
        let h = &self.header;
        check_size("n_states", h.n_states, 1, MAX_STATES)?;
        check_size("n_inputs", h.n_inputs, 1, MAX_INPUTS)?;
        check_size("n_outputs", h.n_outputs, 0, MAX_OUTPUTS)?;
        if h.t_final_ns == 0 {
            return Err(TableError::ZeroFinalTime);
        }
        if self.periods.is_empty() {
            return Err(TableError::NoPeriods);
        }
        let (n, m, p) = (
            u64::from(h.n_states),
            u64::from(h.n_inputs),
            u64::from(h.n_outputs),
        );
        let mut previous_ns: Option<u64> = None;
        for (index, period) in self.periods.iter().enumerate() {
            let period_ns = period.period_ns;
            if period_ns == 0 {
                return Err(TableError::ZeroPeriod { index });
            }
            if let Some(previous_ns) = previous_ns {
                if period_ns == previous_ns {
                    return Err(TableError::DuplicatePeriod { period_ns });
                }
                if period_ns < previous_ns {
                    return Err(TableError::UnsortedPeriods {
                        previous_ns,
                        period_ns,
                    });
                }
            }
            previous_ns = Some(period_ns);
            if !h.t_final_ns.is_multiple_of(period_ns) {
                return Err(TableError::PeriodNotDividing {
                    period_ns,
                    t_final_ns: h.t_final_ns,
                });
            }
            let expected = h.t_final_ns / period_ns;
            if u64::from(period.horizon) != expected {
                return Err(TableError::HorizonMismatch {
                    period_ns,
                    expected,
                    found: period.horizon,
                });
            }
            // N < 2^32 and n, m, p ≤ 8: no product below overflows a u64.
            let big_n = u64::from(period.horizon);
            check_array(period_ns, "gain", "N × m × n", &period.gain, big_n * m * n)?;
            check_array(period_ns, "u_ff", "N × m", &period.u_ff, big_n * m)?;
            check_array(
                period_ns,
                "x_ref",
                "(N + 1) × n",
                &period.x_ref,
                (big_n + 1) * n,
            )?;
            check_array(period_ns, "hold_gain", "m × n", &period.hold_gain, m * n)?;
            if let Some(est) = &period.estimator {
                if p == 0 {
                    return Err(TableError::EstimatorWithoutOutputs { period_ns });
                }
                check_array(
                    period_ns,
                    "estimator.phi_minus_hc",
                    "N × n × n",
                    &est.phi_minus_hc,
                    big_n * n * n,
                )?;
                check_array(period_ns, "estimator.h", "N × n × p", &est.h, big_n * n * p)?;
                check_array(
                    period_ns,
                    "estimator.gamma",
                    "N × n × m",
                    &est.gamma,
                    big_n * n * m,
                )?;
                check_array(period_ns, "estimator.c", "N × p × n", &est.c, big_n * p * n)?;
            }
        }
        Ok(())
    }

    /// Refuses a table that was not designed for what the config asks: its sizes, its set of
    /// periods (in any order), its model preset or its design hash differ. This is how a stale
    /// table (the model or the design changed since it was written) is detected.
    pub fn expect(
        &self,
        n_states: usize,
        n_inputs: usize,
        periods_ns: &[u64],
        model: &str,
        design_hash: &str,
    ) -> Result<(), TableError> {
        let h = &self.header;
        if h.model != model {
            return Err(TableError::ModelMismatch {
                expected: model.to_owned(),
                found: h.model.clone(),
            });
        }
        if u64::from(h.n_states) != n_states as u64 {
            return Err(TableError::StatesMismatch {
                expected: n_states,
                found: h.n_states,
            });
        }
        if u64::from(h.n_inputs) != n_inputs as u64 {
            return Err(TableError::InputsMismatch {
                expected: n_inputs,
                found: h.n_inputs,
            });
        }
        let mut expected: Vec<u64> = periods_ns.to_vec();
        expected.sort_unstable();
        expected.dedup();
        let mut found: Vec<u64> = self.periods.iter().map(|p| p.period_ns).collect();
        found.sort_unstable();
        found.dedup();
        if expected != found {
            return Err(TableError::PeriodsMismatch { expected, found });
        }
        if h.design_hash != design_hash {
            return Err(TableError::DesignMismatch {
                expected: design_hash.to_owned(),
                found: h.design_hash.clone(),
            });
        }
        Ok(())
    }

    /// Refuses a table a config without `[design]` cannot run: another model preset or sizes,
    /// or a period the config asks for (`(field, period)`: the run's period, each scripted swap's)
    /// that the table has not. Other periods of the table are allowed.
    pub fn expect_runnable(
        &self,
        n_states: usize,
        n_inputs: usize,
        model: &str,
        periods: &[(String, u64)],
    ) -> Result<(), TableError> {
        let h = &self.header;
        if h.model != model {
            return Err(TableError::ModelMismatch {
                expected: model.to_owned(),
                found: h.model.clone(),
            });
        }
        if u64::from(h.n_states) != n_states as u64 {
            return Err(TableError::StatesMismatch {
                expected: n_states,
                found: h.n_states,
            });
        }
        if u64::from(h.n_inputs) != n_inputs as u64 {
            return Err(TableError::InputsMismatch {
                expected: n_inputs,
                found: h.n_inputs,
            });
        }
        if let Some((field, period_ns)) = periods.iter().find(|(_, p)| self.period(*p).is_none()) {
            return Err(TableError::MissingPeriod {
                field: field.clone(),
                period_ns: *period_ns,
                found: self.periods.iter().map(|p| p.period_ns).collect(),
            });
        }
        Ok(())
    }

    /// The schedule of one period, if the table has it.
    pub fn period(&self, period_ns: u64) -> Option<&PeriodTable> {
        self.periods.iter().find(|p| p.period_ns == period_ns)
    }
}

/// Encodes a table into the bytes of a gain-table file (see the module documentation). The
/// table is validated first: an inconsistent table is never encoded.
pub fn encode(table: &GainTable) -> Result<Vec<u8>, TableError> {
    table.validate()?;
    let payload = bincode::serde::encode_to_vec(table, bincode::config::standard())
        .map_err(TableError::Encode)?;
    let len = payload.len() as u64;
    if len > MAX_PAYLOAD_BYTES {
        return Err(TableError::TooLarge {
            len,
            max: MAX_PAYLOAD_BYTES,
        });
    }
    let mut bytes = Vec::with_capacity(HEADER_BYTES + payload.len());
    bytes.extend_from_slice(&MAGIC);
    bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    bytes.extend_from_slice(&len.to_le_bytes());
    bytes.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    bytes.extend_from_slice(&payload);
    Ok(bytes)
}

/// Decodes the bytes of a gain-table file. Refuses, in this order: fewer bytes than the header,
/// a wrong magic, another format version, a payload shorter than stated (truncated) or bytes
/// after it, a payload over [`MAX_PAYLOAD_BYTES`], a checksum mismatch, a payload bincode cannot
/// decode (or does not consume whole), and a table that does not
/// [validate](GainTable::validate).
pub fn decode(bytes: &[u8]) -> Result<GainTable, TableError> {
    let too_short = || TableError::TooShort { len: bytes.len() };
    if bytes.len() < HEADER_BYTES {
        return Err(too_short());
    }
    let mut rest = bytes;
    let magic = take::<8>(&mut rest).ok_or_else(too_short)?;
    if *magic != MAGIC {
        return Err(TableError::BadMagic { found: *magic });
    }
    let version = u32::from_le_bytes(*take::<4>(&mut rest).ok_or_else(too_short)?);
    if version != FORMAT_VERSION {
        return Err(TableError::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let stated = u64::from_le_bytes(*take::<8>(&mut rest).ok_or_else(too_short)?);
    let stated_crc = u32::from_le_bytes(*take::<4>(&mut rest).ok_or_else(too_short)?);
    let available = rest.len() as u64;
    if available < stated {
        return Err(TableError::Truncated {
            stated,
            found: available,
        });
    }
    if available > stated {
        return Err(TableError::Trailing {
            stated,
            extra: available - stated,
        });
    }
    if stated > MAX_PAYLOAD_BYTES {
        return Err(TableError::TooLarge {
            len: stated,
            max: MAX_PAYLOAD_BYTES,
        });
    }
    let payload = rest;
    let found_crc = crc32fast::hash(payload);
    if found_crc != stated_crc {
        return Err(TableError::Checksum {
            stated: stated_crc,
            found: found_crc,
        });
    }
    // Same wire format as `standard()`; the limit only bounds what a length prefix may claim.
    let config = bincode::config::standard().with_limit::<MAX_PAYLOAD_LEN>();
    let (table, used): (GainTable, usize) =
        bincode::serde::decode_from_slice(payload, config).map_err(TableError::Decode)?;
    if used != payload.len() {
        return Err(TableError::UnreadPayload {
            unread: payload.len() - used,
        });
    }
    table.validate()?;
    Ok(table)
}

/// Takes the next `N` bytes off the front of `bytes`.
fn take<'a, const N: usize>(bytes: &mut &'a [u8]) -> Option<&'a [u8; N]> {
    let (head, tail) = bytes.split_first_chunk::<N>()?;
    *bytes = tail;
    Some(head)
}

/// Distinguishes the temporary files of concurrent writers in one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes a table to `path` atomically: encodes it (validating it), writes a temporary file in
/// the same directory, flushes it to disk and renames it over `path`, so a reader sees either
/// the old file or the whole new one, never a half-written table.
pub fn write_file(path: &Path, table: &GainTable) -> Result<(), TableError> {
    let bytes = encode(table).map_err(|e| TableError::File {
        path: path.to_owned(),
        source: Box::new(e),
    })?;
    let io = |action: &'static str, p: &Path| {
        let p = p.to_owned();
        move |source| TableError::Io {
            action,
            path: p,
            source,
        }
    };
    let Some(name) = path.file_name() else {
        return Err(TableError::Io {
            action: "write",
            path: path.to_owned(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"),
        });
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut temp_name = std::ffi::OsString::from(".");
    temp_name.push(name);
    temp_name.push(format!(
        ".tmp-{}-{}",
        std::process::id(),
        TEMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let temp = dir.join(temp_name);
    let written = (|| {
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temp)
            .map_err(io("create", &temp))?;
        file.write_all(&bytes).map_err(io("write", &temp))?;
        file.sync_all().map_err(io("flush", &temp))?;
        drop(file);
        std::fs::rename(&temp, path).map_err(io("rename the temporary file onto", path))
    })();
    if let Err(e) = written {
        // Best effort: the temporary file may not exist (creation failed).
        let _ = std::fs::remove_file(&temp);
        return Err(e);
    }
    // Make the rename itself durable.
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io("flush the directory", dir))?;
    Ok(())
}

/// Reads and decodes a gain-table file. Errors name the file.
pub fn read_file(path: &Path) -> Result<GainTable, TableError> {
    let bytes = std::fs::read(path).map_err(|source| TableError::Io {
        action: "read",
        path: path.to_owned(),
        source,
    })?;
    decode(&bytes).map_err(|e| TableError::File {
        path: path.to_owned(),
        source: Box::new(e),
    })
}

/// One period in [`TableInfo`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeriodInfo {
    pub period_s: f64,
    pub horizon: u32,
    pub has_estimator: bool,
    /// Largest |entry| of the gains `K_k` and of the hold gain.
    pub max_abs_gain: f64,
}

/// What `controller table info FILE` prints (as JSON, or as text through `Display`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableInfo {
    pub format_version: u32,
    pub model: String,
    pub design_hash: String,
    pub n_states: u32,
    pub n_inputs: u32,
    pub n_outputs: u32,
    pub t_final_s: f64,
    pub periods: Vec<PeriodInfo>,
    pub created_by: String,
}

/// A summary of a table: its header and, per period, the horizon, whether it has an estimator
/// and the largest gain.
pub fn info(table: &GainTable) -> TableInfo {
    let h = &table.header;
    TableInfo {
        format_version: FORMAT_VERSION,
        model: h.model.clone(),
        design_hash: h.design_hash.clone(),
        n_states: h.n_states,
        n_inputs: h.n_inputs,
        n_outputs: h.n_outputs,
        t_final_s: h.t_final_ns as f64 / 1e9,
        periods: table
            .periods
            .iter()
            .map(|p| PeriodInfo {
                period_s: p.period_s(),
                horizon: p.horizon,
                has_estimator: p.estimator.is_some(),
                max_abs_gain: p
                    .gain
                    .iter()
                    .chain(&p.hold_gain)
                    .fold(0.0_f64, |acc, v| acc.max(v.abs())),
            })
            .collect(),
        created_by: h.created_by.clone(),
    }
}

impl fmt::Display for TableInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "gain table, format version {}", self.format_version)?;
        writeln!(f, "  model:       {}", self.model)?;
        writeln!(f, "  design hash: {}", self.design_hash)?;
        writeln!(
            f,
            "  sizes:       n = {} states, m = {} inputs, p = {} outputs",
            self.n_states, self.n_inputs, self.n_outputs
        )?;
        writeln!(f, "  final time:  {} s", self.t_final_s)?;
        writeln!(f, "  created by:  {}", self.created_by)?;
        write!(f, "  periods:")?;
        for p in &self.periods {
            write!(
                f,
                "\n    {}: N = {}, estimator: {}, max |K| = {:.6e}",
                show_period((p.period_s * 1e9).round() as u64),
                p.horizon,
                if p.has_estimator { "yes" } else { "no" },
                p.max_abs_gain
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const N_STATES: u32 = 4;
    const N_INPUTS: u32 = 2;
    const N_OUTPUTS: u32 = 2;
    const MS: u64 = 1_000_000;
    const T_FINAL_NS: u64 = 1_000 * MS;

    /// `len` distinct finite numbers in [-1, 1), different for each `seed`.
    fn values(len: u64, seed: u64) -> Vec<f64> {
        (0..len)
            .map(|i| (((i * 7919 + seed * 104_729) % 2000) as f64) / 1000.0 - 1.0)
            .collect()
    }

    fn period(period_ns: u64, with_estimator: bool, seed: u64) -> PeriodTable {
        let (n, m, p) = (
            u64::from(N_STATES),
            u64::from(N_INPUTS),
            u64::from(N_OUTPUTS),
        );
        let big_n = T_FINAL_NS / period_ns;
        PeriodTable {
            period_ns,
            horizon: big_n as u32,
            gain: values(big_n * m * n, seed),
            u_ff: values(big_n * m, seed + 1),
            x_ref: values((big_n + 1) * n, seed + 2),
            hold_gain: values(m * n, seed + 3),
            estimator: with_estimator.then(|| EstimatorTable {
                phi_minus_hc: values(big_n * n * n, seed + 4),
                h: values(big_n * n * p, seed + 5),
                gamma: values(big_n * n * m, seed + 6),
                c: values(big_n * p * n, seed + 7),
            }),
        }
    }

    /// n = 4, m = 2, p = 2; periods 50 ms (N = 20, with an estimator) and 100 ms (N = 10).
    fn sample() -> GainTable {
        GainTable {
            header: TableHeader {
                n_states: N_STATES,
                n_inputs: N_INPUTS,
                n_outputs: N_OUTPUTS,
                model: "xy-table".to_owned(),
                design_hash: blake3::hash(b"test design").to_hex().to_string(),
                t_final_ns: T_FINAL_NS,
                created_by: "controller test".to_owned(),
            },
            periods: vec![period(50 * MS, true, 10), period(100 * MS, false, 20)],
        }
    }

    /// A file around `payload` with a correct header (length and checksum).
    fn wrap(payload: &[u8]) -> Vec<u8> {
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&MAGIC);
        bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
        bytes.extend_from_slice(payload);
        bytes
    }

    fn raw_payload(table: &GainTable) -> Vec<u8> {
        bincode::serde::encode_to_vec(table, bincode::config::standard()).unwrap()
    }

    /// A fresh directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);
    impl TempDir {
        fn new(name: &str) -> Self {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos();
            let dir = std::env::temp_dir().join(format!(
                "controller-table-{name}-{}-{nanos}",
                std::process::id()
            ));
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }
    }
    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn sample_is_valid() {
        sample().validate().unwrap();
    }

    #[test]
    fn round_trip_through_bytes_with_the_documented_layout() {
        let table = sample();
        let bytes = encode(&table).unwrap();
        assert_eq!(bytes[0..8], MAGIC);
        assert_eq!(bytes[8..12], 1u32.to_le_bytes());
        let payload = &bytes[HEADER_BYTES..];
        assert_eq!(bytes[12..20], (payload.len() as u64).to_le_bytes());
        assert_eq!(bytes[20..24], crc32fast::hash(payload).to_le_bytes());
        assert_eq!(payload, raw_payload(&table).as_slice());
        assert_eq!(decode(&bytes).unwrap(), table);
        // Deterministic: the same table gives the same bytes.
        assert_eq!(encode(&table).unwrap(), bytes);
    }

    #[test]
    fn round_trip_through_a_file_leaves_no_temporary_file() {
        let dir = TempDir::new("roundtrip");
        let path = dir.0.join("design.gains");
        let table = sample();
        write_file(&path, &table).unwrap();
        assert_eq!(read_file(&path).unwrap(), table);

        // Overwriting replaces the whole file.
        let mut other = sample();
        other.header.model = "ibm7535".to_owned();
        other.periods.truncate(1);
        write_file(&path, &other).unwrap();
        assert_eq!(read_file(&path).unwrap(), other);

        let names: Vec<_> = std::fs::read_dir(&dir.0)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("design.gains")]);
    }

    #[test]
    fn write_file_refuses_an_invalid_table_and_writes_nothing() {
        let dir = TempDir::new("invalid");
        let path = dir.0.join("bad.gains");
        let mut table = sample();
        table.periods[1].u_ff.pop();
        let err = write_file(&path, &table).unwrap_err();
        assert!(matches!(
            err.inner(),
            TableError::ArrayLength { array: "u_ff", .. }
        ));
        assert!(err.to_string().contains("bad.gains"), "{err}");
        assert_eq!(std::fs::read_dir(&dir.0).unwrap().count(), 0);
    }

    #[test]
    fn file_errors_name_the_file() {
        let dir = TempDir::new("errors");
        let missing = dir.0.join("missing.gains");
        let err = read_file(&missing).unwrap_err();
        assert!(
            matches!(err, TableError::Io { action: "read", .. }),
            "{err:?}"
        );
        assert!(err.to_string().contains("missing.gains"), "{err}");

        let path = dir.0.join("corrupt.gains");
        let mut bytes = encode(&sample()).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x10;
        std::fs::write(&path, &bytes).unwrap();
        let err = read_file(&path).unwrap_err();
        assert!(
            matches!(&err, TableError::File { path: p, source }
                if p == &path && matches!(**source, TableError::Checksum { .. })),
            "{err:?}"
        );
        let message = err.to_string();
        assert!(message.contains("corrupt.gains"), "{message}");
        assert!(message.contains("corrupted: checksum"), "{message}");

        let err = write_file(&dir.0.join("no-such-dir").join("x.gains"), &sample()).unwrap_err();
        assert!(
            matches!(
                err,
                TableError::Io {
                    action: "create",
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("no-such-dir"), "{err}");
    }

    #[test]
    fn wrong_magic_refused() {
        let mut bytes = encode(&sample()).unwrap();
        bytes[0..8].copy_from_slice(b"RCTLGAIM");
        let err = decode(&bytes).unwrap_err();
        assert!(
            matches!(err, TableError::BadMagic { found } if &found == b"RCTLGAIM"),
            "{err:?}"
        );
        assert!(err.to_string().contains("not a gain table"), "{err}");
    }

    #[test]
    fn wrong_version_refused_naming_both_versions() {
        let mut bytes = encode(&sample()).unwrap();
        bytes[8..12].copy_from_slice(&7u32.to_le_bytes());
        let err = decode(&bytes).unwrap_err();
        assert!(
            matches!(
                err,
                TableError::UnsupportedVersion {
                    found: 7,
                    supported: FORMAT_VERSION
                }
            ),
            "{err:?}"
        );
        let message = err.to_string();
        assert!(message.contains("version 7"), "{message}");
        assert!(message.contains("version 1"), "{message}");
    }

    #[test]
    fn every_truncation_refused() {
        let bytes = encode(&sample()).unwrap();
        let payload_len = (bytes.len() - HEADER_BYTES) as u64;
        for len in 0..bytes.len() {
            let err = decode(&bytes[..len]).unwrap_err();
            if len < HEADER_BYTES {
                assert!(
                    matches!(err, TableError::TooShort { len: l } if l == len),
                    "{len}: {err:?}"
                );
            } else {
                let found = (len - HEADER_BYTES) as u64;
                assert!(
                    matches!(err, TableError::Truncated { stated, found: f }
                        if stated == payload_len && f == found),
                    "{len}: {err:?}"
                );
                assert!(err.to_string().starts_with("truncated"), "{err}");
            }
        }
    }

    #[test]
    fn every_single_bit_flip_refused() {
        let bytes = encode(&sample()).unwrap();
        let mut flipped = bytes.clone();
        for i in 0..bytes.len() {
            for bit in 0..8 {
                flipped[i] ^= 1 << bit;
                let err = decode(&flipped).unwrap_err();
                let expected = match i {
                    0..8 => matches!(err, TableError::BadMagic { .. }),
                    8..12 => matches!(err, TableError::UnsupportedVersion { .. }),
                    12..20 => matches!(
                        err,
                        TableError::Truncated { .. } | TableError::Trailing { .. }
                    ),
                    _ => matches!(err, TableError::Checksum { .. }),
                };
                assert!(expected, "byte {i} bit {bit}: {err:?}");
                flipped[i] ^= 1 << bit;
            }
        }
        assert_eq!(flipped, bytes);
    }

    #[test]
    fn trailing_bytes_refused() {
        let mut bytes = encode(&sample()).unwrap();
        let stated = (bytes.len() - HEADER_BYTES) as u64;
        bytes.push(0);
        let err = decode(&bytes).unwrap_err();
        assert!(
            matches!(err, TableError::Trailing { stated: s, extra: 1 } if s == stated),
            "{err:?}"
        );
        // A whole second table appended is refused too.
        let second = encode(&sample()).unwrap();
        bytes.pop();
        bytes.extend_from_slice(&second);
        assert!(matches!(
            decode(&bytes).unwrap_err(),
            TableError::Trailing { .. }
        ));
    }

    #[test]
    fn crafted_payloads_with_a_valid_checksum_refused() {
        // Not bincode of a table.
        let err = decode(&wrap(&[0xff; 40])).unwrap_err();
        assert!(matches!(err, TableError::Decode(_)), "{err:?}");
        assert!(err.to_string().starts_with("corrupted"), "{err}");

        // An empty payload.
        assert!(matches!(
            decode(&wrap(&[])).unwrap_err(),
            TableError::Decode(_)
        ));

        // A table followed by a byte inside the payload.
        let mut payload = raw_payload(&sample());
        payload.push(0);
        let err = decode(&wrap(&payload)).unwrap_err();
        assert!(
            matches!(err, TableError::UnreadPayload { unread: 1 }),
            "{err:?}"
        );

        // A model name claiming 2^62 bytes: refused by the limit, without allocating.
        let mut payload = vec![4, 2, 2, 253];
        payload.extend_from_slice(&(1u64 << 62).to_le_bytes());
        payload.extend_from_slice(b"xy-table");
        let err = decode(&wrap(&payload)).unwrap_err();
        assert!(matches!(err, TableError::Decode(_)), "{err:?}");

        // A well-formed payload of an inconsistent table: decode validates.
        let mut table = sample();
        table.periods[0].gain[3] = f64::NAN;
        let err = decode(&wrap(&raw_payload(&table))).unwrap_err();
        assert!(
            matches!(
                err,
                TableError::NonFinite {
                    array: "gain",
                    index: 3,
                    ..
                }
            ),
            "{err:?}"
        );
    }

    #[test]
    fn validate_refuses_wrong_array_lengths() {
        type Pick = fn(&mut PeriodTable) -> &mut Vec<f64>;
        let cases: [(&str, Pick, u64); 8] = [
            ("gain", |p| &mut p.gain, 20 * 2 * 4),
            ("u_ff", |p| &mut p.u_ff, 20 * 2),
            ("x_ref", |p| &mut p.x_ref, 21 * 4),
            ("hold_gain", |p| &mut p.hold_gain, 2 * 4),
            (
                "estimator.phi_minus_hc",
                |p| &mut p.estimator.as_mut().unwrap().phi_minus_hc,
                20 * 4 * 4,
            ),
            (
                "estimator.h",
                |p| &mut p.estimator.as_mut().unwrap().h,
                20 * 4 * 2,
            ),
            (
                "estimator.gamma",
                |p| &mut p.estimator.as_mut().unwrap().gamma,
                20 * 4 * 2,
            ),
            (
                "estimator.c",
                |p| &mut p.estimator.as_mut().unwrap().c,
                20 * 2 * 4,
            ),
        ];
        for (name, pick, expected_len) in cases {
            for delta in [-1i64, 1] {
                let mut table = sample();
                let array = pick(&mut table.periods[0]);
                assert_eq!(array.len() as u64, expected_len, "{name}");
                if delta < 0 {
                    array.pop();
                } else {
                    array.push(0.0);
                }
                let found_len = array.len();
                let err = table.validate().unwrap_err();
                assert!(
                    matches!(&err, TableError::ArrayLength { period_ns, array, expected, found, .. }
                        if *period_ns == 50 * MS && *array == name
                            && *expected == expected_len && *found == found_len),
                    "{name}: {err:?}"
                );
                let message = err.to_string();
                assert!(message.contains("period 50 ms"), "{message}");
                assert!(message.contains(name), "{message}");
                assert!(
                    message.contains(&format!("has {found_len} numbers, expected {expected_len}")),
                    "{message}"
                );
                assert!(matches!(
                    encode(&table).unwrap_err(),
                    TableError::ArrayLength { .. }
                ));
            }
        }
        // The last entry of x_ref (the final reference) is required.
        let mut table = sample();
        table.periods[1].x_ref.truncate(10 * 4);
        assert!(matches!(
            table.validate().unwrap_err(),
            TableError::ArrayLength { period_ns, array: "x_ref", expected: 44, found: 40, .. }
                if period_ns == 100 * MS
        ));
    }

    #[test]
    fn validate_refuses_non_finite_numbers() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut table = sample();
            table.periods[1].x_ref[43] = bad;
            let err = table.validate().unwrap_err();
            assert!(
                matches!(err, TableError::NonFinite { period_ns, array: "x_ref", index: 43, .. }
                    if period_ns == 100 * MS),
                "{err:?}"
            );
            assert!(err.to_string().contains("period 100 ms"), "{err}");

            let mut table = sample();
            table.periods[0].estimator.as_mut().unwrap().h[0] = bad;
            assert!(matches!(
                table.validate().unwrap_err(),
                TableError::NonFinite {
                    array: "estimator.h",
                    index: 0,
                    ..
                }
            ));

            let mut table = sample();
            table.periods[0].hold_gain[7] = bad;
            assert!(matches!(
                table.validate().unwrap_err(),
                TableError::NonFinite {
                    array: "hold_gain",
                    index: 7,
                    ..
                }
            ));
        }
    }

    #[test]
    fn validate_refuses_a_period_not_dividing_the_final_time() {
        let mut table = sample();
        // 1 s / 30 ms is not an integer.
        table.periods[0] = period(30 * MS, false, 1);
        let err = table.validate().unwrap_err();
        assert!(
            matches!(err, TableError::PeriodNotDividing { period_ns, t_final_ns }
                if period_ns == 30 * MS && t_final_ns == T_FINAL_NS),
            "{err:?}"
        );
        assert!(err.to_string().contains("period 30 ms"), "{err}");

        let mut table = sample();
        table.periods[0].period_ns = 0;
        assert!(matches!(
            table.validate().unwrap_err(),
            TableError::ZeroPeriod { index: 0 }
        ));
    }

    #[test]
    fn validate_refuses_a_horizon_mismatch() {
        let mut table = sample();
        table.periods[1].horizon = 11;
        let err = table.validate().unwrap_err();
        assert!(
            matches!(err, TableError::HorizonMismatch { period_ns, expected: 10, found: 11 }
                if period_ns == 100 * MS),
            "{err:?}"
        );
    }

    #[test]
    fn validate_refuses_unsorted_or_duplicate_periods() {
        let mut table = sample();
        table.periods.reverse();
        let err = table.validate().unwrap_err();
        assert!(
            matches!(err, TableError::UnsortedPeriods { previous_ns, period_ns }
                if previous_ns == 100 * MS && period_ns == 50 * MS),
            "{err:?}"
        );

        let mut table = sample();
        table.periods[1] = table.periods[0].clone();
        assert!(matches!(
            table.validate().unwrap_err(),
            TableError::DuplicatePeriod { period_ns } if period_ns == 50 * MS
        ));

        let mut table = sample();
        table.periods.clear();
        assert!(matches!(
            table.validate().unwrap_err(),
            TableError::NoPeriods
        ));
    }

    #[test]
    fn validate_refuses_an_estimator_without_outputs() {
        let mut table = sample();
        table.header.n_outputs = 0;
        let err = table.validate().unwrap_err();
        assert!(
            matches!(err, TableError::EstimatorWithoutOutputs { period_ns } if period_ns == 50 * MS),
            "{err:?}"
        );

        // Without any estimator, p = 0 is fine.
        table.periods[0].estimator = None;
        table.validate().unwrap();
    }

    #[test]
    fn validate_refuses_sizes_outside_the_bus_maxima() {
        type Set = fn(&mut TableHeader, u32);
        let cases: [(&str, Set, u32); 5] = [
            ("n_states", |h, v| h.n_states = v, 0),
            ("n_states", |h, v| h.n_states = v, 9),
            ("n_inputs", |h, v| h.n_inputs = v, 0),
            ("n_inputs", |h, v| h.n_inputs = v, 5),
            ("n_outputs", |h, v| h.n_outputs = v, 9),
        ];
        for (name, set, value) in cases {
            let mut table = sample();
            set(&mut table.header, value);
            let err = table.validate().unwrap_err();
            assert!(
                matches!(err, TableError::Size { what, found, .. } if what == name && found == value),
                "{name} = {value}: {err:?}"
            );
        }

        let mut table = sample();
        table.header.t_final_ns = 0;
        assert!(matches!(
            table.validate().unwrap_err(),
            TableError::ZeroFinalTime
        ));
    }

    #[test]
    fn expect_accepts_the_matching_config_in_any_period_order() {
        let table = sample();
        let hash = table.header.design_hash.clone();
        table
            .expect(4, 2, &[50 * MS, 100 * MS], "xy-table", &hash)
            .unwrap();
        table
            .expect(4, 2, &[100 * MS, 50 * MS], "xy-table", &hash)
            .unwrap();
    }

    #[test]
    fn expect_refuses_a_stale_table() {
        let table = sample();
        let hash = table.header.design_hash.clone();
        let periods = [50 * MS, 100 * MS];

        let err = table.expect(6, 2, &periods, "xy-table", &hash).unwrap_err();
        assert!(
            matches!(
                err,
                TableError::StatesMismatch {
                    expected: 6,
                    found: 4
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("stale"), "{err}");

        let err = table.expect(4, 3, &periods, "xy-table", &hash).unwrap_err();
        assert!(
            matches!(
                err,
                TableError::InputsMismatch {
                    expected: 3,
                    found: 2
                }
            ),
            "{err:?}"
        );

        let err = table
            .expect(4, 2, &[50 * MS], "xy-table", &hash)
            .unwrap_err();
        assert!(
            matches!(&err, TableError::PeriodsMismatch { expected, found }
                if expected == &[50 * MS] && found == &periods),
            "{err:?}"
        );
        let message = err.to_string();
        assert!(message.contains("[50 ms, 100 ms]"), "{message}");

        let err = table
            .expect(4, 2, &[50 * MS, 100 * MS, 200 * MS], "xy-table", &hash)
            .unwrap_err();
        assert!(matches!(err, TableError::PeriodsMismatch { .. }), "{err:?}");

        let err = table.expect(4, 2, &periods, "ibm7535", &hash).unwrap_err();
        assert!(
            matches!(&err, TableError::ModelMismatch { expected, found }
                if expected == "ibm7535" && found == "xy-table"),
            "{err:?}"
        );

        let other = blake3::hash(b"another design").to_hex().to_string();
        let err = table
            .expect(4, 2, &periods, "xy-table", &other)
            .unwrap_err();
        assert!(
            matches!(&err, TableError::DesignMismatch { expected, found }
                if expected == &other && found == &hash),
            "{err:?}"
        );
        assert!(err.to_string().contains(&other), "{err}");
    }

    #[test]
    fn expect_runnable_refuses_another_model_sizes_or_a_missing_period() {
        let table = sample();
        let run = |p: u64| vec![("controller.period".to_string(), p)];
        table
            .expect_runnable(4, 2, "xy-table", &run(50 * MS))
            .unwrap();
        let err = table
            .expect_runnable(4, 2, "xy-table", &run(70 * MS))
            .unwrap_err();
        let message = err.to_string();
        assert!(
            matches!(err, TableError::MissingPeriod { period_ns, .. } if period_ns == 70 * MS),
            "{err:?}"
        );
        for needle in ["no period of 70 ms", "controller.period", "[50 ms, 100 ms]"] {
            assert!(message.contains(needle), "{needle:?} not in {message}");
        }
        let swap = vec![
            ("controller.period".to_string(), 50 * MS),
            ("controller.swap[0].period".to_string(), 20 * MS),
        ];
        let message = table
            .expect_runnable(4, 2, "xy-table", &swap)
            .unwrap_err()
            .to_string();
        assert!(message.contains("controller.swap[0].period"), "{message}");
        let err = table
            .expect_runnable(4, 1, "xy-table", &run(50 * MS))
            .unwrap_err();
        assert!(
            matches!(
                err,
                TableError::InputsMismatch {
                    expected: 1,
                    found: 2
                }
            ),
            "{err:?}"
        );
        let err = table
            .expect_runnable(6, 2, "xy-table", &run(50 * MS))
            .unwrap_err();
        assert!(err.to_string().contains("6"), "{err}");
        let err = table
            .expect_runnable(4, 2, "ibm7535", &run(50 * MS))
            .unwrap_err();
        assert!(
            err.to_string()
                .contains("designed for model \"xy-table\", the config asks for \"ibm7535\""),
            "{err}"
        );
    }

    #[test]
    fn period_lookup_and_accessors_index_the_right_blocks() {
        let table = sample();
        assert!(table.period(75 * MS).is_none());
        let p = table.period(50 * MS).unwrap();
        assert_eq!(p.period_ns, 50 * MS);
        let (n, m, np) = (4, 2, 2);
        assert_eq!(p.gain_at(0, n, m), &p.gain[0..8]);
        assert_eq!(p.gain_at(19, n, m), &p.gain[152..160]);
        assert_eq!(p.u_ff_at(3, m), &p.u_ff[6..8]);
        assert_eq!(p.x_ref_at(20, n), &p.x_ref[80..84]);
        let est = p.estimator.as_ref().unwrap();
        assert_eq!(est.phi_minus_hc_at(1, n), &est.phi_minus_hc[16..32]);
        assert_eq!(est.h_at(2, n, np), &est.h[16..24]);
        assert_eq!(est.gamma_at(2, n, m), &est.gamma[16..24]);
        assert_eq!(est.c_at(19, np, n), &est.c[152..160]);
        assert_eq!(table.period(100 * MS).unwrap().horizon, 10);
    }

    #[test]
    fn info_reports_the_right_numbers() {
        let mut table = sample();
        table.periods[0].gain[17] = -7.5;
        table.periods[1].hold_gain[3] = 9.25;
        let info = info(&table);
        assert_eq!(info.format_version, 1);
        assert_eq!(info.model, "xy-table");
        assert_eq!(info.design_hash, table.header.design_hash);
        assert_eq!((info.n_states, info.n_inputs, info.n_outputs), (4, 2, 2));
        assert_eq!(info.t_final_s, 1.0);
        assert_eq!(info.created_by, "controller test");
        assert_eq!(
            info.periods,
            vec![
                PeriodInfo {
                    period_s: 0.05,
                    horizon: 20,
                    has_estimator: true,
                    max_abs_gain: 7.5
                },
                PeriodInfo {
                    period_s: 0.1,
                    horizon: 10,
                    has_estimator: false,
                    max_abs_gain: 9.25
                },
            ]
        );

        let text = info.to_string();
        assert!(text.contains("xy-table"), "{text}");
        assert!(
            text.contains("n = 4 states, m = 2 inputs, p = 2 outputs"),
            "{text}"
        );
        assert!(text.contains("50 ms: N = 20, estimator: yes"), "{text}");
        assert!(text.contains("100 ms: N = 10, estimator: no"), "{text}");

        let json = serde_json::to_value(&info).unwrap();
        assert_eq!(json["periods"][1]["horizon"], 10);
        assert_eq!(json["t_final_s"], 1.0);
        assert_eq!(json["format_version"], 1);
    }
}
