//! The loopback backend, for bring-up without a device (as ros2_control's mock hardware): each
//! sensor channel `i` reads back the set-point of actuator `i mod n_actuators`, in SI units,
//! through both calibrations (actuator counts to SI, SI to sensor counts). The control word
//! is mirrored into the status: enabled or braked, and a quick stop latches a fault (at rest at
//! once) until a fault reset. Wiring, channel order, signs and scales can be checked alone.
//! A SYNC is answered at once (the mirror has no dynamics: its reading at the instant is the
//! last set-point), latched at the SYNC's instant.

use crate::hw::frame::{ActuatorFrame, SensorFrame, SyncFrame, control, status};
use crate::hw::{HardwareBackend, HwError, LinkStats};
use plant_model::calibration::Calibration;

pub struct Loopback {
    cal: Calibration,
    last: ActuatorFrame,
    fault: bool,
    seq: u64,
    stats: LinkStats,
    /// The SYNC not yet answered.
    sync: Option<SyncFrame>,
}

impl Loopback {
    pub fn new(cal: Calibration) -> Self {
        Self {
            cal,
            last: ActuatorFrame::default(),
            fault: false,
            seq: 0,
            stats: LinkStats::default(),
            sync: None,
        }
    }
}

impl HardwareBackend for Loopback {
    fn write(&mut self, frame: &ActuatorFrame) -> Result<(), HwError> {
        if frame.control & control::FAULT_RESET != 0 {
            self.fault = false;
        }
        if frame.control & control::QUICK_STOP != 0 {
            self.fault = true;
        }
        self.last = *frame;
        self.stats.frames_sent += 1;
        Ok(())
    }

    fn read(&mut self) -> Result<Option<SensorFrame>, HwError> {
        Ok(Some(self.mirror()))
    }

    fn link(&self) -> LinkStats {
        self.stats
    }

    fn sync(&mut self, frame: &SyncFrame) -> Result<(), HwError> {
        self.sync = Some(*frame);
        self.stats.frames_sent += 1;
        Ok(())
    }

    /// The answer to the last SYNC, at once.
    fn read_sync(&mut self) -> Result<Option<SensorFrame>, HwError> {
        let Some(sync) = self.sync.take() else {
            return Ok(None);
        };
        let mut f = self.mirror();
        f.status |= status::SYNC_ANSWER;
        f.sync_seq = sync.seq;
        f.latched_mono_ns = sync.sample_at_mono_ns;
        Ok(Some(f))
    }
}

impl Loopback {
    /// The sensor frame of the last actuator frame.
    fn mirror(&mut self) -> SensorFrame {
        let enabled = self.last.control & control::ENABLE != 0 && !self.fault;
        let mut f = SensorFrame {
            seq: self.seq,
            ack_seq: self.last.seq,
            device_cycle: self.seq,
            status: if enabled {
                status::ENABLED
            } else {
                status::BRAKE
            } | if self.fault { status::FAULT } else { 0 },
            n_channels: self.cal.sensors.len() as u8,
            ..Default::default()
        };
        let na = self.cal.actuators.len().max(1);
        for (i, s) in self.cal.sensors.iter().enumerate() {
            let j = i % na;
            let si = match self.cal.actuators.get(j) {
                Some(a) if enabled => a.to_si(self.last.counts[j]),
                _ => 0.0,
            };
            f.counts[i] = s.to_counts(si);
        }
        self.seq += 1;
        self.stats.frames_received += 1;
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant_model::calibration::{ActuatorCal, SensorCal};

    #[test]
    fn set_points_come_back_in_si_through_both_calibrations() {
        let a = ActuatorCal {
            counts_per_unit: 3276.7,
            offset_counts: 0,
            sign: 1.0,
            dac_min_counts: -32768,
            dac_max_counts: 32767,
            limit_si: 10.0,
        };
        let s = SensorCal {
            counts_per_unit: 1e5,
            offset_counts: 0,
            sign: -1.0,
        };
        let cal = Calibration {
            actuators: vec![a, a],
            sensors: vec![s; 4],
        };
        let mut lb = Loopback::new(cal.clone());
        let mut out = ActuatorFrame {
            seq: 3,
            control: control::ENABLE,
            n_channels: 2,
            ..Default::default()
        };
        cal.encode_inputs(&[1.5, -2.0], &mut out.counts);
        lb.write(&out).unwrap();
        let f = lb.read().unwrap().unwrap();
        assert_eq!((f.ack_seq, f.status), (3, status::ENABLED));
        let mut y = [0.0; msgs::MAX_OUTPUTS];
        cal.decode_outputs(&f.counts, &mut y);
        for (i, want) in [1.5, -2.0, 1.5, -2.0].iter().enumerate() {
            assert!((y[i] - want).abs() < 1.0 / 3276.7, "{i}: {}", y[i]);
        }
        // A quick stop latches a fault until a fault reset; disabled reads zero and braked.
        out.control |= control::QUICK_STOP;
        lb.write(&out).unwrap();
        let f = lb.read().unwrap().unwrap();
        assert_eq!(f.status, status::BRAKE | status::FAULT);
        assert_eq!(f.counts[0], 0);
        out.control = control::FAULT_RESET;
        lb.write(&out).unwrap();
        assert_eq!(lb.read().unwrap().unwrap().status, status::BRAKE);
        // A SYNC is answered at once, latched at its instant, once.
        assert_eq!(lb.read_sync().unwrap(), None);
        lb.sync(&SyncFrame {
            seq: 4,
            sample_at_mono_ns: 123_456,
        })
        .unwrap();
        let a = lb.read_sync().unwrap().unwrap();
        assert_eq!(
            (a.status, a.sync_seq, a.latched_mono_ns),
            (status::BRAKE | status::SYNC_ANSWER, 4, 123_456)
        );
        assert_eq!(lb.read_sync().unwrap(), None);
    }
}
