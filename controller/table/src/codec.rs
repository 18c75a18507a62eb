//! The codec of the gain-table file: the fixed header (magic, format version, payload length,
//! checksum) and the bincode payload (see the crate documentation). The only place that encodes
//! or decodes it.
//!
//! Versions: 2 (written) adds to each period the input delay and the `K_u` blocks
//! (`input_delay_ns`, `gain_u`, `hold_gain_u`) and to the estimator the previous input's
//! `gamma1`; 3 adds the estimator's predictor covariances `covariance`; 4 (written) adds to
//! each period the sampling intervals of an unequally sampled schedule `intervals_ns`. Older
//! files are still read: version 1 migrated to a table designed for no input delay
//! (`input_delay_ns = 0`, the `K_u` blocks zero), versions 1 and 2 without covariances (empty),
//! versions 1 to 3 uniformly sampled (`intervals_ns` empty).

use crate::show::show_magic;
use crate::types::{EstimatorTable, GainTable, PeriodTable, TableHeader};
use crate::validate::InvalidTable;
use serde::Deserialize;

/// The first 8 bytes of every gain-table file.
pub const MAGIC: [u8; 8] = *b"RCTLGAIN";

/// The format version this build writes (it reads this one and every older one it migrates:
/// [`OLDEST_READ_VERSION`]..=`FORMAT_VERSION`).
pub const FORMAT_VERSION: u32 = 4;

/// The oldest format version this build still reads (migrated on decode).
pub const OLDEST_READ_VERSION: u32 = 1;

/// The estimator of a version 1 table: no `Gamma1`.
#[derive(Deserialize)]
struct EstimatorTableV1 {
    phi_minus_hc: Vec<f64>,
    h: Vec<f64>,
    gamma: Vec<f64>,
    c: Vec<f64>,
}

/// A period of a version 1 table: no input delay, no `K_u` blocks.
#[derive(Deserialize)]
struct PeriodTableV1 {
    period_ns: u64,
    horizon: u32,
    gain: Vec<f64>,
    u_ff: Vec<f64>,
    x_ref: Vec<f64>,
    hold_gain: Vec<f64>,
    estimator: Option<EstimatorTableV1>,
}

/// A version 1 table.
#[derive(Deserialize)]
struct GainTableV1 {
    header: TableHeader,
    periods: Vec<PeriodTableV1>,
}

impl GainTableV1 {
    /// The same table in today's types: designed for no input delay.
    fn migrate(self) -> GainTable {
        let m = self.header.n_inputs as usize;
        GainTable {
            header: self.header,
            periods: self
                .periods
                .into_iter()
                .map(|p| PeriodTable {
                    gain_u: vec![0.0; p.horizon as usize * m * m],
                    hold_gain_u: vec![0.0; m * m],
                    input_delay_ns: 0,
                    period_ns: p.period_ns,
                    horizon: p.horizon,
                    gain: p.gain,
                    u_ff: p.u_ff,
                    x_ref: p.x_ref,
                    hold_gain: p.hold_gain,
                    intervals_ns: Vec::new(),
                    estimator: p.estimator.map(|e| EstimatorTable {
                        gamma1: vec![0.0; e.gamma.len()],
                        phi_minus_hc: e.phi_minus_hc,
                        h: e.h,
                        gamma: e.gamma,
                        c: e.c,
                        covariance: Vec::new(),
                    }),
                })
                .collect(),
        }
    }
}

/// The estimator of a version 2 table: no covariances.
#[derive(Deserialize)]
struct EstimatorTableV2 {
    phi_minus_hc: Vec<f64>,
    h: Vec<f64>,
    gamma: Vec<f64>,
    gamma1: Vec<f64>,
    c: Vec<f64>,
}

/// A period of a version 2 or 3 table (uniformly sampled), with its version's estimator `E`.
#[derive(Deserialize)]
struct PeriodTableUniform<E> {
    period_ns: u64,
    horizon: u32,
    gain: Vec<f64>,
    u_ff: Vec<f64>,
    x_ref: Vec<f64>,
    hold_gain: Vec<f64>,
    input_delay_ns: u64,
    gain_u: Vec<f64>,
    hold_gain_u: Vec<f64>,
    estimator: Option<E>,
}

/// A version 2 (`E = EstimatorTableV2`) or 3 (`E = EstimatorTable`) table.
#[derive(Deserialize)]
struct GainTableUniform<E> {
    header: TableHeader,
    periods: Vec<PeriodTableUniform<E>>,
}

/// A version 2 table: its estimators without covariances.
type GainTableV2 = GainTableUniform<EstimatorTableV2>;
/// A version 3 table.
type GainTableV3 = GainTableUniform<EstimatorTable>;

impl<E: Into<EstimatorTable>> GainTableUniform<E> {
    /// The same table in today's types: every period uniformly sampled.
    fn migrate(self) -> GainTable {
        GainTable {
            header: self.header,
            periods: self
                .periods
                .into_iter()
                .map(|p| PeriodTable {
                    period_ns: p.period_ns,
                    horizon: p.horizon,
                    gain: p.gain,
                    u_ff: p.u_ff,
                    x_ref: p.x_ref,
                    hold_gain: p.hold_gain,
                    input_delay_ns: p.input_delay_ns,
                    gain_u: p.gain_u,
                    hold_gain_u: p.hold_gain_u,
                    estimator: p.estimator.map(Into::into),
                    intervals_ns: Vec::new(),
                })
                .collect(),
        }
    }
}

impl From<EstimatorTableV2> for EstimatorTable {
    /// A version 2 estimator: no covariances.
    fn from(e: EstimatorTableV2) -> Self {
        EstimatorTable {
            phi_minus_hc: e.phi_minus_hc,
            h: e.h,
            gamma: e.gamma,
            gamma1: e.gamma1,
            c: e.c,
            covariance: Vec::new(),
        }
    }
}

/// Length of the fixed header before the payload: magic, version, length, checksum.
pub const HEADER_BYTES: usize = 8 + 4 + 8 + 4;

/// Largest payload written or read (1 GiB). It bounds what a crafted length prefix inside the
/// payload can make the decoder allocate.
pub const MAX_PAYLOAD_BYTES: u64 = 1 << 30;

/// [`MAX_PAYLOAD_BYTES`] as the decoder's limit.
const MAX_PAYLOAD_LEN: usize = 1 << 30;

/// Why a table was not encoded.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// The table is inconsistent: an inconsistent table is never encoded.
    #[error(transparent)]
    Invalid(#[from] InvalidTable),
    #[error("cannot encode the table: {0}")]
    Bincode(bincode::error::EncodeError),
    #[error("the payload is {len} bytes, more than the {max}-byte limit of a gain table")]
    TooLarge { len: u64, max: u64 },
}

/// Why bytes were not decoded as a gain table.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error(
        "not a gain table: {len} bytes, shorter than the {HEADER_BYTES}-byte header of a gain table"
    )]
    TooShort { len: usize },
    #[error("not a gain table: the file starts with {} instead of \"RCTLGAIN\"", show_magic(.found))]
    BadMagic { found: [u8; 8] },
    #[error(
        "unsupported gain-table format version {found}: this build reads version {OLDEST_READ_VERSION} (migrated) to version {supported} (redesign the table with this build)"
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
    Payload(bincode::error::DecodeError),
    #[error("corrupted: the payload decodes with {unread} bytes left over")]
    UnreadPayload { unread: usize },
    /// The payload decodes to an inconsistent table: a decoded table is always validated.
    #[error(transparent)]
    Invalid(#[from] InvalidTable),
}

/// Encodes a table into the bytes of a gain-table file (see the module documentation). The
/// table is validated first: an inconsistent table is never encoded.
pub fn encode(table: &GainTable) -> Result<Vec<u8>, EncodeError> {
    table.validate()?;
    let payload = bincode::serde::encode_to_vec(table, bincode::config::standard())
        .map_err(EncodeError::Bincode)?;
    let len = payload.len() as u64;
    if len > MAX_PAYLOAD_BYTES {
        return Err(EncodeError::TooLarge {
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
pub fn decode(bytes: &[u8]) -> Result<GainTable, DecodeError> {
    let header = decode_header(bytes)?;
    let payload = &bytes[HEADER_BYTES..];
    check_payload_len(header.payload_len, payload.len() as u64)?;
    decode_payload(&header, payload)
}

/// The fixed header of a gain-table file, its magic and version checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct FileHeader {
    pub version: u32,
    /// The payload length the header states (not checked yet: [`check_payload_len`]).
    pub payload_len: u64,
    pub checksum: u32,
}

/// The header from the first [`HEADER_BYTES`] of `bytes` (what follows is not looked at):
/// refuses fewer bytes, a wrong magic (before anything else is read), another version.
pub(crate) fn decode_header(bytes: &[u8]) -> Result<FileHeader, DecodeError> {
    let too_short = || DecodeError::TooShort { len: bytes.len() };
    let mut rest = bytes;
    let magic = take::<8>(&mut rest).ok_or_else(too_short)?;
    if *magic != MAGIC {
        return Err(DecodeError::BadMagic { found: *magic });
    }
    let version = u32::from_le_bytes(*take::<4>(&mut rest).ok_or_else(too_short)?);
    if !(OLDEST_READ_VERSION..=FORMAT_VERSION).contains(&version) {
        return Err(DecodeError::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let payload_len = u64::from_le_bytes(*take::<8>(&mut rest).ok_or_else(too_short)?);
    let checksum = u32::from_le_bytes(*take::<4>(&mut rest).ok_or_else(too_short)?);
    Ok(FileHeader {
        version,
        payload_len,
        checksum,
    })
}

/// The stated payload length against the `available` bytes after the header (a file's size
/// minus the header, before the payload is read): refuses fewer (truncated), more (trailing),
/// and a length over [`MAX_PAYLOAD_BYTES`].
pub(crate) fn check_payload_len(stated: u64, available: u64) -> Result<(), DecodeError> {
    if available < stated {
        return Err(DecodeError::Truncated {
            stated,
            found: available,
        });
    }
    if available > stated {
        return Err(DecodeError::Trailing {
            stated,
            extra: available - stated,
        });
    }
    if stated > MAX_PAYLOAD_BYTES {
        return Err(DecodeError::TooLarge {
            len: stated,
            max: MAX_PAYLOAD_BYTES,
        });
    }
    Ok(())
}

/// The table from a payload of the length its header states: checksum, bincode, validation.
pub(crate) fn decode_payload(
    header: &FileHeader,
    payload: &[u8],
) -> Result<GainTable, DecodeError> {
    let found_crc = crc32fast::hash(payload);
    if found_crc != header.checksum {
        return Err(DecodeError::Checksum {
            stated: header.checksum,
            found: found_crc,
        });
    }
    // Same wire format as `standard()`; the limit only bounds what a length prefix may claim.
    let config = bincode::config::standard().with_limit::<MAX_PAYLOAD_LEN>();
    let (table, used): (GainTable, usize) = match header.version {
        1 => {
            let (old, used): (GainTableV1, usize) =
                bincode::serde::decode_from_slice(payload, config).map_err(DecodeError::Payload)?;
            (old.migrate(), used)
        }
        2 => {
            let (old, used): (GainTableV2, usize) =
                bincode::serde::decode_from_slice(payload, config).map_err(DecodeError::Payload)?;
            (old.migrate(), used)
        }
        3 => {
            let (old, used): (GainTableV3, usize) =
                bincode::serde::decode_from_slice(payload, config).map_err(DecodeError::Payload)?;
            (old.migrate(), used)
        }
        _ => bincode::serde::decode_from_slice(payload, config).map_err(DecodeError::Payload)?,
    };
    if used != payload.len() {
        return Err(DecodeError::UnreadPayload {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{raw_payload, sample, wrap};
    use crate::validate::InvalidTable;

    #[test]
    fn round_trip_through_bytes_with_the_documented_layout() {
        let table = sample();
        let bytes = encode(&table).unwrap();
        assert_eq!(bytes[0..8], MAGIC);
        assert_eq!(bytes[8..12], 4u32.to_le_bytes());
        let payload = &bytes[HEADER_BYTES..];
        assert_eq!(bytes[12..20], (payload.len() as u64).to_le_bytes());
        assert_eq!(bytes[20..24], crc32fast::hash(payload).to_le_bytes());
        assert_eq!(payload, raw_payload(&table).as_slice());
        assert_eq!(decode(&bytes).unwrap(), table);
        // Deterministic: the same table gives the same bytes.
        assert_eq!(encode(&table).unwrap(), bytes);
    }

    #[test]
    fn wrong_magic_refused() {
        let mut bytes = encode(&sample()).unwrap();
        bytes[0..8].copy_from_slice(b"RCTLGAIM");
        let err = decode(&bytes).unwrap_err();
        assert!(
            matches!(err, DecodeError::BadMagic { found } if &found == b"RCTLGAIM"),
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
                DecodeError::UnsupportedVersion {
                    found: 7,
                    supported: FORMAT_VERSION
                }
            ),
            "{err:?}"
        );
        let message = err.to_string();
        assert!(message.contains("version 7"), "{message}");
        assert!(
            message.contains("version 1 (migrated) to version 4"),
            "{message}"
        );
    }

    /// A version 1 file (the payload of the old types, without the input delay and the `K_u`
    /// blocks) decodes to the same table designed for no delay.
    #[test]
    fn a_version_1_table_is_read_as_one_without_input_delay() {
        #[derive(serde::Serialize)]
        struct E<'a> {
            phi_minus_hc: &'a [f64],
            h: &'a [f64],
            gamma: &'a [f64],
            c: &'a [f64],
        }
        #[derive(serde::Serialize)]
        struct P<'a> {
            period_ns: u64,
            horizon: u32,
            gain: &'a [f64],
            u_ff: &'a [f64],
            x_ref: &'a [f64],
            hold_gain: &'a [f64],
            estimator: Option<E<'a>>,
        }
        #[derive(serde::Serialize)]
        struct T<'a> {
            header: &'a TableHeader,
            periods: Vec<P<'a>>,
        }
        let mut table = sample();
        for p in &mut table.periods {
            p.input_delay_ns = 0;
            p.gain_u.iter_mut().for_each(|v| *v = 0.0);
            p.hold_gain_u.iter_mut().for_each(|v| *v = 0.0);
            if let Some(e) = p.estimator.as_mut() {
                e.gamma1.iter_mut().for_each(|v| *v = 0.0);
                e.covariance.clear();
            }
        }
        let old = T {
            header: &table.header,
            periods: table
                .periods
                .iter()
                .map(|p| P {
                    period_ns: p.period_ns,
                    horizon: p.horizon,
                    gain: &p.gain,
                    u_ff: &p.u_ff,
                    x_ref: &p.x_ref,
                    hold_gain: &p.hold_gain,
                    estimator: p.estimator.as_ref().map(|e| E {
                        phi_minus_hc: &e.phi_minus_hc,
                        h: &e.h,
                        gamma: &e.gamma,
                        c: &e.c,
                    }),
                })
                .collect(),
        };
        let payload = bincode::serde::encode_to_vec(&old, bincode::config::standard()).unwrap();
        let mut bytes = wrap(&payload);
        bytes[8..12].copy_from_slice(&1u32.to_le_bytes());
        assert_eq!(decode(&bytes).unwrap(), table);
        // The same payload labelled version 2 is not a version 2 table.
        bytes[8..12].copy_from_slice(&2u32.to_le_bytes());
        assert!(decode(&bytes).is_err());
        // Version 0 is refused.
        bytes[8..12].copy_from_slice(&0u32.to_le_bytes());
        assert!(matches!(
            decode(&bytes).unwrap_err(),
            DecodeError::UnsupportedVersion { found: 0, .. }
        ));
    }

    /// A version 2 file (the payload of the old types, without the covariances) decodes to the
    /// same table with none.
    #[test]
    fn a_version_2_table_is_read_without_covariances() {
        #[derive(serde::Serialize)]
        struct E<'a> {
            phi_minus_hc: &'a [f64],
            h: &'a [f64],
            gamma: &'a [f64],
            gamma1: &'a [f64],
            c: &'a [f64],
        }
        #[derive(serde::Serialize)]
        struct P<'a> {
            period_ns: u64,
            horizon: u32,
            gain: &'a [f64],
            u_ff: &'a [f64],
            x_ref: &'a [f64],
            hold_gain: &'a [f64],
            input_delay_ns: u64,
            gain_u: &'a [f64],
            hold_gain_u: &'a [f64],
            estimator: Option<E<'a>>,
        }
        #[derive(serde::Serialize)]
        struct T<'a> {
            header: &'a TableHeader,
            periods: Vec<P<'a>>,
        }
        let mut table = sample();
        for p in &mut table.periods {
            if let Some(e) = p.estimator.as_mut() {
                e.covariance.clear();
            }
        }
        let old = T {
            header: &table.header,
            periods: table
                .periods
                .iter()
                .map(|p| P {
                    period_ns: p.period_ns,
                    horizon: p.horizon,
                    gain: &p.gain,
                    u_ff: &p.u_ff,
                    x_ref: &p.x_ref,
                    hold_gain: &p.hold_gain,
                    input_delay_ns: p.input_delay_ns,
                    gain_u: &p.gain_u,
                    hold_gain_u: &p.hold_gain_u,
                    estimator: p.estimator.as_ref().map(|e| E {
                        phi_minus_hc: &e.phi_minus_hc,
                        h: &e.h,
                        gamma: &e.gamma,
                        gamma1: &e.gamma1,
                        c: &e.c,
                    }),
                })
                .collect(),
        };
        let payload = bincode::serde::encode_to_vec(&old, bincode::config::standard()).unwrap();
        let mut bytes = wrap(&payload);
        bytes[8..12].copy_from_slice(&2u32.to_le_bytes());
        let read = decode(&bytes).unwrap();
        assert_eq!(read, table);
        assert_eq!(
            read.periods[0]
                .estimator
                .as_ref()
                .unwrap()
                .covariance_at(0, 4),
            None
        );
        // The same payload labelled version 3 is not a version 3 table.
        bytes[8..12].copy_from_slice(&3u32.to_le_bytes());
        assert!(decode(&bytes).is_err());
    }

    /// A version 3 file (the payload of the old types, without the intervals) decodes to the
    /// same table, uniformly sampled; an unequally sampled one round-trips in version 4.
    #[test]
    fn a_version_3_table_is_read_as_uniformly_sampled() {
        #[derive(serde::Serialize)]
        struct P<'a> {
            period_ns: u64,
            horizon: u32,
            gain: &'a [f64],
            u_ff: &'a [f64],
            x_ref: &'a [f64],
            hold_gain: &'a [f64],
            input_delay_ns: u64,
            gain_u: &'a [f64],
            hold_gain_u: &'a [f64],
            estimator: &'a Option<EstimatorTable>,
        }
        #[derive(serde::Serialize)]
        struct T<'a> {
            header: &'a TableHeader,
            periods: Vec<P<'a>>,
        }
        let table = sample();
        let old = T {
            header: &table.header,
            periods: table
                .periods
                .iter()
                .map(|p| P {
                    period_ns: p.period_ns,
                    horizon: p.horizon,
                    gain: &p.gain,
                    u_ff: &p.u_ff,
                    x_ref: &p.x_ref,
                    hold_gain: &p.hold_gain,
                    input_delay_ns: p.input_delay_ns,
                    gain_u: &p.gain_u,
                    hold_gain_u: &p.hold_gain_u,
                    estimator: &p.estimator,
                })
                .collect(),
        };
        let payload = bincode::serde::encode_to_vec(&old, bincode::config::standard()).unwrap();
        let mut bytes = wrap(&payload);
        bytes[8..12].copy_from_slice(&3u32.to_le_bytes());
        let read = decode(&bytes).unwrap();
        assert_eq!(read, table);
        assert!(read.periods.iter().all(PeriodTable::is_uniform));
        // The same payload labelled version 4 is not a version 4 table.
        bytes[8..12].copy_from_slice(&4u32.to_le_bytes());
        assert!(decode(&bytes).is_err());
        let uneven = crate::testing::unequally_sampled();
        assert_eq!(decode(&encode(&uneven).unwrap()).unwrap(), uneven);
    }

    #[test]
    fn every_truncation_refused() {
        let bytes = encode(&sample()).unwrap();
        let payload_len = (bytes.len() - HEADER_BYTES) as u64;
        for len in 0..bytes.len() {
            let err = decode(&bytes[..len]).unwrap_err();
            if len < HEADER_BYTES {
                assert!(
                    matches!(err, DecodeError::TooShort { len: l } if l == len),
                    "{len}: {err:?}"
                );
            } else {
                let found = (len - HEADER_BYTES) as u64;
                assert!(
                    matches!(err, DecodeError::Truncated { stated, found: f }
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
                    0..8 => matches!(err, DecodeError::BadMagic { .. }),
                    // A flip to an older version this build reads (3 to 2 or 1): the payload
                    // is not that version's.
                    8..12 => matches!(
                        err,
                        DecodeError::UnsupportedVersion { .. }
                            | DecodeError::Payload(_)
                            | DecodeError::UnreadPayload { .. }
                    ),
                    12..20 => matches!(
                        err,
                        DecodeError::Truncated { .. } | DecodeError::Trailing { .. }
                    ),
                    _ => matches!(err, DecodeError::Checksum { .. }),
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
            matches!(err, DecodeError::Trailing { stated: s, extra: 1 } if s == stated),
            "{err:?}"
        );
        // A whole second table appended is refused too.
        let second = encode(&sample()).unwrap();
        bytes.pop();
        bytes.extend_from_slice(&second);
        assert!(matches!(
            decode(&bytes).unwrap_err(),
            DecodeError::Trailing { .. }
        ));
    }

    #[test]
    fn crafted_payloads_with_a_valid_checksum_refused() {
        // Not bincode of a table.
        let err = decode(&wrap(&[0xff; 40])).unwrap_err();
        assert!(matches!(err, DecodeError::Payload(_)), "{err:?}");
        assert!(err.to_string().starts_with("corrupted"), "{err}");

        // An empty payload.
        assert!(matches!(
            decode(&wrap(&[])).unwrap_err(),
            DecodeError::Payload(_)
        ));

        // A table followed by a byte inside the payload.
        let mut payload = raw_payload(&sample());
        payload.push(0);
        let err = decode(&wrap(&payload)).unwrap_err();
        assert!(
            matches!(err, DecodeError::UnreadPayload { unread: 1 }),
            "{err:?}"
        );

        // A model name claiming 2^62 bytes: refused by the limit, without allocating.
        let mut payload = vec![4, 2, 2, 253];
        payload.extend_from_slice(&(1u64 << 62).to_le_bytes());
        payload.extend_from_slice(b"xy-table");
        let err = decode(&wrap(&payload)).unwrap_err();
        assert!(matches!(err, DecodeError::Payload(_)), "{err:?}");

        // A well-formed payload of an inconsistent table: decode validates.
        let mut table = sample();
        table.periods[0].gain[3] = f64::NAN;
        let err = decode(&wrap(&raw_payload(&table))).unwrap_err();
        assert!(
            matches!(
                err,
                DecodeError::Invalid(InvalidTable::NonFinite {
                    array: "gain",
                    index: 3,
                    ..
                })
            ),
            "{err:?}"
        );
    }
}
