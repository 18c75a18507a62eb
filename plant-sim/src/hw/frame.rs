//! The fixed-size process-image frames between the hardware backend and a drive (the stub
//! device), as a fieldbus exchanges them: little-endian, a magic and a kind, a sequence number,
//! the process image, and a CRC-32 (IEEE, `crc32fast`) over everything before it. Encoding and
//! decoding work on fixed-size byte arrays: no allocation per frame.
//!
//! Version 2 (magic `RCT2`; version 1's `RCTL` frames are refused by their magic): the SYNC
//! frame, and the sensor frame's SYNC answer (its status bit, the SYNC's sequence and the
//! latch instant).
//!
//! Actuator frame (backend to drive), [`ACTUATOR_LEN`] bytes:
//!
//! | bytes | field |
//! | --- | --- |
//! | 0..4 | magic `RCT2` |
//! | 4 | kind 1 |
//! | 5 | channels in use |
//! | 6..8 | control word ([`control`]) |
//! | 8..16 | sequence |
//! | 16..32 | 4 x i32 set-points (DAC or current counts) |
//! | 32..36 | CRC-32 of bytes 0..32 |
//!
//! SYNC frame (backend to drive), [`SYNC_LEN`] bytes: latch the sensors at the instant (as a
//! CANopen SYNC, or an EtherCAT SYNC0 event at a distributed-clock time) and answer with a
//! sensor frame flagged [`status::SYNC_ANSWER`]. Sent ahead, as soon as the instant is known;
//! its own sequence (a newer SYNC replaces one not yet latched).
//!
//! | bytes | field |
//! | --- | --- |
//! | 0..4 | magic `RCT2` |
//! | 4 | kind 3 |
//! | 5 | 0 |
//! | 6..8 | 0 (reserved) |
//! | 8..16 | SYNC sequence (from 1) |
//! | 16..24 | the sampling instant, CLOCK_MONOTONIC ns (the plant's and the device's clock) |
//! | 24..28 | CRC-32 of bytes 0..24 |
//!
//! Sensor frame (drive to backend), [`SENSOR_LEN`] bytes: the drive's cycle frame, or the
//! answer to a SYNC (in the same sequence):
//!
//! | bytes | field |
//! | --- | --- |
//! | 0..4 | magic `RCT2` |
//! | 4 | kind 2 |
//! | 5 | channels in use |
//! | 6..8 | status word ([`status`]) |
//! | 8..16 | sequence |
//! | 16..24 | sequence of the last actuator frame the drive applied |
//! | 24..32 | the drive's cycle counter |
//! | 32..40 | with [`status::SYNC_ANSWER`]: the sequence of the SYNC answered (else 0) |
//! | 40..48 | the instant the readings were latched, CLOCK_MONOTONIC ns (a SYNC answer latched on time: the SYNC's instant exactly) |
//! | 48..80 | 8 x i32 readings (encoder, tacho/ADC, force-sensor counts) |
//! | 80..84 | CRC-32 of bytes 0..80 |

use msgs::{MAX_INPUTS, MAX_OUTPUTS};

/// The frames' magic: version 2 (version 1 was `RCTL`).
pub const MAGIC: [u8; 4] = *b"RCT2";
pub const KIND_ACTUATOR: u8 = 1;
pub const KIND_SENSOR: u8 = 2;
pub const KIND_SYNC: u8 = 3;
pub const ACTUATOR_LEN: usize = 36;
pub const SENSOR_LEN: usize = 84;
pub const SYNC_LEN: usize = 28;

/// Bits of the actuator frame's control word (after CiA 402's, reduced).
pub mod control {
    /// The power stage follows the set-points; without it the drive holds its brakes.
    pub const ENABLE: u16 = 1 << 0;
    /// Controlled stop (category 1): full bound against the velocity, then brakes; latched.
    pub const QUICK_STOP: u16 = 1 << 1;
    /// Clears the drive's latched fault.
    pub const FAULT_RESET: u16 = 1 << 2;
}

/// Bits of the sensor frame's status word.
pub mod status {
    /// The power stage is on.
    pub const ENABLED: u16 = 1 << 0;
    /// A controlled stop is in progress.
    pub const STOPPING: u16 = 1 << 1;
    /// A latched fault (the drive's watchdog, or a quick stop): torque off after the stop.
    pub const FAULT: u16 = 1 << 2;
    /// The holding brakes are on.
    pub const BRAKE: u16 = 1 << 3;
    /// The frame answers a SYNC: its readings were latched at `latched_mono_ns` (the SYNC's
    /// instant when the SYNC came ahead of it), not delayed by the drive's cycles.
    pub const SYNC_ANSWER: u16 = 1 << 4;
}

/// What the backend sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ActuatorFrame {
    pub seq: u64,
    pub control: u16,
    pub n_channels: u8,
    pub counts: [i32; MAX_INPUTS],
}

/// What the backend sends to have the sensors latched at a sampling instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SyncFrame {
    /// From 1, one per instant.
    pub seq: u64,
    /// The instant to latch at, CLOCK_MONOTONIC ns.
    pub sample_at_mono_ns: u64,
}

/// What the drive sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SensorFrame {
    pub seq: u64,
    /// `seq` of the last actuator frame the drive applied (0 before the first).
    pub ack_seq: u64,
    pub device_cycle: u64,
    /// With [`status::SYNC_ANSWER`]: the `seq` of the SYNC frame answered.
    pub sync_seq: u64,
    /// When the readings were latched, CLOCK_MONOTONIC ns.
    pub latched_mono_ns: u64,
    pub status: u16,
    pub n_channels: u8,
    pub counts: [i32; MAX_OUTPUTS],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("frame of {got} bytes, expected {want}")]
    Length { got: usize, want: usize },
    #[error("not a robotctl frame (magic)")]
    Magic,
    #[error("frame kind {got}, expected {want}")]
    Kind { got: u8, want: u8 },
    #[error("CRC mismatch")]
    Crc,
    #[error("{0} channels, more than the frame holds")]
    Channels(u8),
    #[error("sequence {seq} already received")]
    Duplicate { seq: u64 },
    #[error("sequence {seq} older than the newest {newest}")]
    Old { seq: u64, newest: u64 },
}

fn crc(bytes: &[u8]) -> [u8; 4] {
    crc32fast::hash(bytes).to_le_bytes()
}

fn header(buf: &mut [u8], kind: u8, n: u8, word: u16, seq: u64) {
    buf[0..4].copy_from_slice(&MAGIC);
    buf[4] = kind;
    buf[5] = n;
    buf[6..8].copy_from_slice(&word.to_le_bytes());
    buf[8..16].copy_from_slice(&seq.to_le_bytes());
}

/// Length, magic, kind and CRC of a received frame.
fn check(buf: &[u8], want: usize, kind: u8, max_channels: usize) -> Result<(), FrameError> {
    if buf.len() != want {
        return Err(FrameError::Length {
            got: buf.len(),
            want,
        });
    }
    if buf[0..4] != MAGIC {
        return Err(FrameError::Magic);
    }
    if crc(&buf[..want - 4]) != buf[want - 4..] {
        return Err(FrameError::Crc);
    }
    if buf[4] != kind {
        return Err(FrameError::Kind {
            got: buf[4],
            want: kind,
        });
    }
    if usize::from(buf[5]) > max_channels {
        return Err(FrameError::Channels(buf[5]));
    }
    Ok(())
}

fn u64_at(buf: &[u8], at: usize) -> u64 {
    let mut b = [0; 8];
    b.copy_from_slice(&buf[at..at + 8]);
    u64::from_le_bytes(b)
}

fn i32_at(buf: &[u8], at: usize) -> i32 {
    let mut b = [0; 4];
    b.copy_from_slice(&buf[at..at + 4]);
    i32::from_le_bytes(b)
}

impl ActuatorFrame {
    pub fn encode(&self, buf: &mut [u8; ACTUATOR_LEN]) {
        header(buf, KIND_ACTUATOR, self.n_channels, self.control, self.seq);
        for (i, c) in self.counts.iter().enumerate() {
            buf[16 + 4 * i..20 + 4 * i].copy_from_slice(&c.to_le_bytes());
        }
        let c = crc(&buf[..ACTUATOR_LEN - 4]);
        buf[ACTUATOR_LEN - 4..].copy_from_slice(&c);
    }

    pub fn decode(buf: &[u8]) -> Result<Self, FrameError> {
        check(buf, ACTUATOR_LEN, KIND_ACTUATOR, MAX_INPUTS)?;
        let mut counts = [0; MAX_INPUTS];
        for (i, c) in counts.iter_mut().enumerate() {
            *c = i32_at(buf, 16 + 4 * i);
        }
        Ok(Self {
            seq: u64_at(buf, 8),
            control: u16::from_le_bytes([buf[6], buf[7]]),
            n_channels: buf[5],
            counts,
        })
    }
}

impl SyncFrame {
    pub fn encode(&self, buf: &mut [u8; SYNC_LEN]) {
        header(buf, KIND_SYNC, 0, 0, self.seq);
        buf[16..24].copy_from_slice(&self.sample_at_mono_ns.to_le_bytes());
        let c = crc(&buf[..SYNC_LEN - 4]);
        buf[SYNC_LEN - 4..].copy_from_slice(&c);
    }

    pub fn decode(buf: &[u8]) -> Result<Self, FrameError> {
        check(buf, SYNC_LEN, KIND_SYNC, 0)?;
        Ok(Self {
            seq: u64_at(buf, 8),
            sample_at_mono_ns: u64_at(buf, 16),
        })
    }
}

impl SensorFrame {
    pub fn encode(&self, buf: &mut [u8; SENSOR_LEN]) {
        header(buf, KIND_SENSOR, self.n_channels, self.status, self.seq);
        buf[16..24].copy_from_slice(&self.ack_seq.to_le_bytes());
        buf[24..32].copy_from_slice(&self.device_cycle.to_le_bytes());
        buf[32..40].copy_from_slice(&self.sync_seq.to_le_bytes());
        buf[40..48].copy_from_slice(&self.latched_mono_ns.to_le_bytes());
        for (i, c) in self.counts.iter().enumerate() {
            buf[48 + 4 * i..52 + 4 * i].copy_from_slice(&c.to_le_bytes());
        }
        let c = crc(&buf[..SENSOR_LEN - 4]);
        buf[SENSOR_LEN - 4..].copy_from_slice(&c);
    }

    pub fn decode(buf: &[u8]) -> Result<Self, FrameError> {
        check(buf, SENSOR_LEN, KIND_SENSOR, MAX_OUTPUTS)?;
        let mut counts = [0; MAX_OUTPUTS];
        for (i, c) in counts.iter_mut().enumerate() {
            *c = i32_at(buf, 48 + 4 * i);
        }
        Ok(Self {
            seq: u64_at(buf, 8),
            ack_seq: u64_at(buf, 16),
            device_cycle: u64_at(buf, 24),
            sync_seq: u64_at(buf, 32),
            latched_mono_ns: u64_at(buf, 40),
            status: u16::from_le_bytes([buf[6], buf[7]]),
            n_channels: buf[5],
            counts,
        })
    }
}

/// A sequence far enough behind the newest counts as a peer that started again.
pub const RESTART_WINDOW: u64 = 1 << 16;

/// The receiver's sequence check: only newer frames are taken.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqCheck {
    newest: Option<u64>,
}

/// A fresh frame's place in the sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fresh {
    /// Newer than the newest, with `lost` frames missing in between.
    Next { lost: u64 },
    /// Far behind the newest: the peer started again.
    Restart,
}

impl SeqCheck {
    pub fn check(&mut self, seq: u64) -> Result<Fresh, FrameError> {
        let fresh = match self.newest {
            None => Fresh::Next { lost: 0 },
            Some(n) if seq > n => Fresh::Next { lost: seq - n - 1 },
            Some(n) if seq == n => return Err(FrameError::Duplicate { seq }),
            Some(n) if n - seq >= RESTART_WINDOW => Fresh::Restart,
            Some(n) => return Err(FrameError::Old { seq, newest: n }),
        };
        self.newest = Some(seq);
        Ok(fresh)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensor() -> SensorFrame {
        SensorFrame {
            seq: 41,
            ack_seq: 40,
            device_cycle: 1234,
            sync_seq: 9,
            latched_mono_ns: 1_234_567_890_123,
            status: status::ENABLED | status::SYNC_ANSWER,
            n_channels: 4,
            counts: [60_000, -40_000, 123, -7, 0, 0, 0, 0],
        }
    }

    #[test]
    fn frames_round_trip_and_have_their_fixed_sizes() {
        let s = sensor();
        let mut b = [0; SENSOR_LEN];
        s.encode(&mut b);
        assert_eq!(SensorFrame::decode(&b), Ok(s));
        let a = ActuatorFrame {
            seq: 7,
            control: control::ENABLE | control::FAULT_RESET,
            n_channels: 2,
            counts: [32767, -32768, 0, 0],
        };
        let mut b = [0; ACTUATOR_LEN];
        a.encode(&mut b);
        assert_eq!(&b[0..4], b"RCT2");
        assert_eq!(ActuatorFrame::decode(&b), Ok(a));
        let y = SyncFrame {
            seq: 3,
            sample_at_mono_ns: u64::MAX - 5,
        };
        let mut b = [0; SYNC_LEN];
        y.encode(&mut b);
        assert_eq!((b[4], b[5]), (KIND_SYNC, 0));
        assert_eq!(SyncFrame::decode(&b), Ok(y));
    }

    #[test]
    fn a_version_1_frame_is_refused_by_its_magic() {
        let mut b = [0; SENSOR_LEN];
        sensor().encode(&mut b);
        b[0..4].copy_from_slice(b"RCTL");
        assert_eq!(SensorFrame::decode(&b), Err(FrameError::Magic));
    }

    /// A deterministic xorshift, for the fuzzing below.
    fn xorshift(state: &mut u64) -> u64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        *state
    }

    #[test]
    fn random_bytes_and_random_bit_flips_are_refused_without_a_panic() {
        let mut rng = 0x9E37_79B9_7F4A_7C15u64;
        let mut valid = [[0u8; SENSOR_LEN]; 1];
        sensor().encode(&mut valid[0]);
        let mut a = [0; ACTUATOR_LEN];
        ActuatorFrame::default().encode(&mut a);
        let mut y = [0; SYNC_LEN];
        SyncFrame::default().encode(&mut y);
        let mut buf = [0u8; 128];
        for _ in 0..20_000 {
            // Random bytes of any length up to 128 (with the magic, often): never taken.
            let n = (xorshift(&mut rng) % 129) as usize;
            for b in buf[..n].iter_mut() {
                *b = xorshift(&mut rng) as u8;
            }
            if n >= 4 && xorshift(&mut rng).is_multiple_of(2) {
                buf[0..4].copy_from_slice(&MAGIC);
            }
            assert!(SensorFrame::decode(&buf[..n]).is_err());
            assert!(ActuatorFrame::decode(&buf[..n]).is_err());
            assert!(SyncFrame::decode(&buf[..n]).is_err());
            // One to three flipped bits in a valid frame of each kind: refused (CRC-32 finds
            // every error of up to three bits in frames this short).
            for frame in [&valid[0][..], &a[..], &y[..]] {
                let len = frame.len();
                buf[..len].copy_from_slice(frame);
                for _ in 0..1 + xorshift(&mut rng) % 3 {
                    let bit = (xorshift(&mut rng) % (8 * len as u64)) as usize;
                    buf[bit / 8] ^= 1 << (bit % 8);
                }
                if buf[..len] == *frame {
                    continue; // the same bit twice
                }
                let refused = match len {
                    SENSOR_LEN => SensorFrame::decode(&buf[..len]).is_err(),
                    ACTUATOR_LEN => ActuatorFrame::decode(&buf[..len]).is_err(),
                    _ => SyncFrame::decode(&buf[..len]).is_err(),
                };
                assert!(refused, "{:?}", &buf[..len]);
            }
        }
    }

    #[test]
    fn a_corrupted_crc_a_wrong_length_or_kind_is_refused() {
        let mut b = [0; SENSOR_LEN];
        sensor().encode(&mut b);
        for byte in [0, 5, 8, 33, 41, 63, 79, 82] {
            let mut c = b;
            c[byte] ^= 0x10;
            let e = SensorFrame::decode(&c).unwrap_err();
            assert!(
                matches!(e, FrameError::Crc | FrameError::Magic),
                "{byte}: {e}"
            );
        }
        assert_eq!(
            SensorFrame::decode(&b[..SENSOR_LEN - 1]),
            Err(FrameError::Length {
                got: SENSOR_LEN - 1,
                want: SENSOR_LEN
            })
        );
        let mut long = [0; SENSOR_LEN + 1];
        long[..SENSOR_LEN].copy_from_slice(&b);
        assert!(matches!(
            SensorFrame::decode(&long),
            Err(FrameError::Length { .. })
        ));
        // A sensor frame where an actuator frame is expected: refused by its length; one of
        // the right length but the other kind, by its kind.
        assert!(matches!(
            ActuatorFrame::decode(&b),
            Err(FrameError::Length { .. })
        ));
        let mut a = [0; ACTUATOR_LEN];
        ActuatorFrame::default().encode(&mut a);
        a[4] = KIND_SENSOR;
        let c = crc(&a[..ACTUATOR_LEN - 4]);
        a[ACTUATOR_LEN - 4..].copy_from_slice(&c);
        assert_eq!(
            ActuatorFrame::decode(&a),
            Err(FrameError::Kind { got: 2, want: 1 })
        );
    }

    #[test]
    fn old_and_duplicate_sequences_are_refused_and_gaps_counted() {
        let mut s = SeqCheck::default();
        assert_eq!(s.check(5), Ok(Fresh::Next { lost: 0 }));
        assert_eq!(s.check(6), Ok(Fresh::Next { lost: 0 }));
        assert_eq!(s.check(6), Err(FrameError::Duplicate { seq: 6 }));
        assert_eq!(s.check(9), Ok(Fresh::Next { lost: 2 }));
        assert_eq!(s.check(8), Err(FrameError::Old { seq: 8, newest: 9 }));
        assert_eq!(s.check(10), Ok(Fresh::Next { lost: 0 }));
        // A peer that started again from 0, long after.
        let mut s = SeqCheck::default();
        s.check(RESTART_WINDOW + 10).unwrap();
        assert_eq!(s.check(0), Ok(Fresh::Restart));
        assert_eq!(s.check(1), Ok(Fresh::Next { lost: 0 }));
    }
}
