//! The hardware path: the plant process drives a drive interface instead of integrating its
//! model, and publishes and consumes exactly the same bus messages.
//!
//! - [`HardwareBackend`]: what a drive interface does each cycle: send a raw actuator frame
//!   (DAC or current set-points in counts, a control word), take the newest raw sensor frame
//!   (encoder, tacho/ADC, force-sensor counts, a status word); and at the controller's
//!   sampling instants, send a SYNC (latch the sensors at that instant) and take its answer.
//! - [`frame`]: the fixed-size frames with sequence and CRC-32; [`calibration`]: counts to SI
//!   and back; `plant_model::hardware`: `[plant.hardware]`.
//! - [`udp::UdpBackend`]: frames over UDP to the stub device (`plant-sim device`), or any
//!   device speaking the same frames; [`loopback::Loopback`]: commands mirrored into the
//!   sensor frame, for bring-up without a device.
//! - [`plant`]: the real-time plant loop over a backend (bus, command handling, watchdogs).
//!
//! A real driver implements [`HardwareBackend`] over its fieldbus (see ARCHITECTURE.md).

pub mod frame;
pub mod loopback;
pub mod plant;
pub mod udp;

use crate::hw::frame::{ActuatorFrame, FrameError, SensorFrame, SyncFrame};
use std::os::fd::BorrowedFd;

#[derive(Debug, thiserror::Error)]
pub enum HwError {
    #[error("{what}: {error}")]
    Io { what: String, error: std::io::Error },
    #[error("no sensor frame from the device within {waited_ms} ms ({detail})")]
    NoDevice { waited_ms: u64, detail: String },
    #[error("a hardware plant runs in real time only (plant.mode = \"realtime\")")]
    NotRealtime,
    #[error("the device exited: {0}")]
    DeviceExited(String),
}

pub(crate) fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> HwError {
    let what = what.into();
    move |error| HwError::Io { what, error }
}

/// A drive interface as the plant loop sees it. Called from the real-time loop: an
/// implementation does not allocate, block or log per call.
pub trait HardwareBackend: Send {
    /// Send one actuator frame (the loop sends one every plant step, and at once on a new
    /// command).
    fn write(&mut self, frame: &ActuatorFrame) -> Result<(), HwError>;
    /// The newest fresh sensor frame received since the last call, if any (older, duplicate,
    /// corrupted frames are refused and counted); a SYNC answer is one too.
    fn read(&mut self) -> Result<Option<SensorFrame>, HwError>;
    /// The link's counters.
    fn link(&self) -> LinkStats;
    /// Send a SYNC: the drive is to latch its sensors at `frame.sample_at_mono_ns` and answer
    /// (sent ahead of the instant, as soon as it is known). A backend without it ignores it.
    fn sync(&mut self, _frame: &SyncFrame) -> Result<(), HwError> {
        Ok(())
    }
    /// The newest fresh SYNC answer (a sensor frame flagged `SYNC_ANSWER`) received since the
    /// last call, if any; what it receives besides is kept for [`Self::read`].
    fn read_sync(&mut self) -> Result<Option<SensorFrame>, HwError> {
        Ok(None)
    }
    /// A descriptor that becomes readable when a frame may have come (the socket), for the
    /// loop to wait on; `None`: answers come at once (loopback) or never.
    fn fd(&self) -> Option<BorrowedFd<'_>> {
        None
    }
}

/// What the link saw, backend side.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkStats {
    pub frames_sent: u64,
    /// Fresh sensor frames taken.
    pub frames_received: u64,
    /// Sensor frames missing in the sequence (a late frame that arrives after all is also
    /// counted in `frames_late`).
    pub frames_lost: u64,
    /// Sensor frames older than the newest (arrived out of order), refused.
    pub frames_late: u64,
    /// Sensor frames received twice, refused.
    pub frames_duplicate: u64,
    /// Sensor frames with a bad CRC, magic, kind or channel count, refused.
    pub frames_corrupted: u64,
    /// Datagrams of the wrong length, refused.
    pub frames_wrong_length: u64,
    /// The device's sequence began again.
    pub device_restarts: u64,
    /// Sends that failed (no buffer, nobody listening).
    pub send_errors: u64,
}

impl LinkStats {
    /// Count a refused frame.
    pub fn refused(&mut self, e: FrameError) {
        match e {
            FrameError::Length { .. } => self.frames_wrong_length += 1,
            FrameError::Duplicate { .. } => self.frames_duplicate += 1,
            FrameError::Old { .. } => self.frames_late += 1,
            FrameError::Magic
            | FrameError::Kind { .. }
            | FrameError::Crc
            | FrameError::Channels(_) => self.frames_corrupted += 1,
        }
    }
}

/// A hardware plant's report: the link, its own watchdogs, and the stub device's report.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct HwStats {
    /// `"udp"` or `"loopback"`.
    pub backend: String,
    pub link: LinkStats,
    /// Latched link faults: `link_timeout_cycles` plant steps without a fresh sensor frame.
    pub link_faults: u64,
    /// The longest run of plant steps without a fresh sensor frame (after the first).
    pub longest_silence_cycles: u64,
    /// Latched faults the drive reported in its status word (its watchdog, a quick stop).
    pub drive_faults: u64,
    /// Actuator frames with a set-point clipped by the calibration's limit or the DAC's range.
    pub setpoints_clipped: u64,
    /// Samples published flagged `TRIPPED`, and `STOPPING`.
    pub samples_tripped: u64,
    pub samples_stopping: u64,
    /// SYNC frames sent (one per sampling instant of the controller's grid).
    pub syncs_sent: u64,
    /// SYNC answers latched at their instant and published as its sample (`ON_GRID`).
    pub sync_answers: u64,
    /// Sampling instants that came without an answer to their SYNC (lost, corrupted, late
    /// behind a newer frame, or never sent: the instant was already past when it was known).
    pub sync_answers_missed: u64,
    /// Of those, the instants whose answer was lost after its SYNC went out (none within
    /// [`plant::SYNC_ANSWER_TIMEOUT_CYCLES`] steps): the newest streamed measurement was
    /// published in its place, flagged `SUBSTITUTE`.
    pub sync_substitutes: u64,
    /// SYNC answers latched later than their instant (the SYNC reached the drive after it),
    /// refused as a sample of the instant.
    pub sync_answers_off_grid: u64,
    /// From a sampling instant to its answer's arrival (the drive's latch, the frame's way
    /// back), ns: the largest and the mean.
    pub sync_answer_latency_max_ns: u64,
    pub sync_answer_latency_mean_ns: u64,
    /// The spawned stub device's report (its JSON), when it is the plant's child.
    pub device: Option<serde_json::Value>,
}
