//! The latencies a tick measures from the plant's reports: each command's sequence number is
//! remembered with the stamp of the sample it answered and the stamp of its publication, so
//! that a later sample saying "command `n` applied at `t`" gives the command latency
//! (publication to application) and the round trip (sample to application). A fixed ring: no
//! allocation.

use msgs::{PlantSample, sample_flags};

/// Number of recent commands whose answered sample stamp is remembered for the latency.
pub const LATENCY_RING: usize = 64;

/// The latencies one sample reports, ns (`None`: not measured by this sample).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Measured {
    /// Sample stamp to plant applied stamp of the command that answered that sample.
    pub round_trip_ns: Option<u64>,
    /// Controller publish stamp to plant applied stamp.
    pub command_latency_ns: Option<u64>,
}

/// The recent commands and the last one measured.
#[derive(Debug, Clone)]
pub struct LatencyRing {
    /// (command seq, stamp of the sample it answered, stamp of its publication)
    ring: [(u64, u64, u64); LATENCY_RING],
    last_measured_cmd: Option<u64>,
}

impl Default for LatencyRing {
    fn default() -> Self {
        Self {
            ring: [(u64::MAX, 0, 0); LATENCY_RING],
            last_measured_cmd: None,
        }
    }
}

impl LatencyRing {
    /// Remember command `cmd_seq`, answering the sample stamped `sample_stamp_ns`, published at
    /// `publish_stamp_ns`.
    pub fn remember(&mut self, cmd_seq: u64, sample_stamp_ns: u64, publish_stamp_ns: u64) {
        self.ring[(cmd_seq % LATENCY_RING as u64) as usize] =
            (cmd_seq, sample_stamp_ns, publish_stamp_ns);
    }

    /// What `s` reports of the command it says applied (each command measured once).
    pub fn measure(&mut self, s: &PlantSample) -> Measured {
        let mut m = Measured::default();
        if s.flags & sample_flags::COMMAND_APPLIED == 0 {
            return m;
        }
        if self.last_measured_cmd == Some(s.last_cmd_seq) {
            return m;
        }
        let (seq, sample_stamp, publish_stamp) =
            self.ring[(s.last_cmd_seq % LATENCY_RING as u64) as usize];
        if seq == s.last_cmd_seq && s.last_cmd_applied_mono_ns >= sample_stamp {
            let applied = s.last_cmd_applied_mono_ns;
            m.round_trip_ns = Some((applied - sample_stamp).max(1));
            if applied >= publish_stamp {
                m.command_latency_ns = Some((applied - publish_stamp).max(1));
            }
            self.last_measured_cmd = Some(s.last_cmd_seq);
        }
        m
    }
}
