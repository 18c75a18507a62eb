//! The calibration layer between raw frames and the bus: counts to SI units and back, with each
//! channel's offset, sign and limits.
//!
//! A sensor channel reads `si = sign * (counts - offset_counts) / counts_per_unit`; an actuator
//! channel writes `counts = offset_counts + sign * round(si * counts_per_unit)`, the SI value
//! first clamped to `±limit` and the counts then to the DAC's range. The stub device uses the
//! same figures as its data sheet, so a round trip is exact to one count.

use crate::{MAX_INPUTS, MAX_OUTPUTS};

/// One sensor channel: encoder, tacho/ADC or force-sensor counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorCal {
    /// Counts per SI unit of the channel (m, rad, m/s, rad/s, N).
    pub counts_per_unit: f64,
    /// The reading at zero.
    pub offset_counts: i32,
    /// +1 or -1: the sensor's direction against the model's.
    pub sign: f64,
}

/// One actuator channel: a DAC or a current set-point in counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorCal {
    /// Counts per SI unit of the input (A, V, N m).
    pub counts_per_unit: f64,
    /// The counts of a zero input.
    pub offset_counts: i32,
    /// +1 or -1: the drive's direction against the model's.
    pub sign: f64,
    /// The DAC's range, inclusive (`min < max`, the offset within it).
    pub dac_min_counts: i32,
    pub dac_max_counts: i32,
    /// `|input| <= limit_si`, applied before the conversion.
    pub limit_si: f64,
}

/// Every channel of one drive interface, in the model's order of inputs and outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub actuators: Vec<ActuatorCal>,
    pub sensors: Vec<SensorCal>,
}

fn to_i32(v: f64) -> i32 {
    // `as` saturates at the i32 range and maps NaN to 0.
    v.round() as i32
}

impl SensorCal {
    pub fn to_si(&self, counts: i32) -> f64 {
        self.sign * f64::from(counts.saturating_sub(self.offset_counts)) / self.counts_per_unit
    }

    /// What the sensor would read for `si` (the stub device's side).
    pub fn to_counts(&self, si: f64) -> i32 {
        self.offset_counts
            .saturating_add(to_i32(self.sign * si * self.counts_per_unit))
    }
}

impl ActuatorCal {
    /// The counts of an input; `true` when the limit or the DAC's range clipped it.
    pub fn to_counts(&self, si: f64) -> (i32, bool) {
        let v = if si.is_finite() { si } else { 0.0 };
        let limited = v.clamp(-self.limit_si, self.limit_si);
        let raw =
            f64::from(self.offset_counts) + self.sign * (limited * self.counts_per_unit).round();
        let counts = raw.clamp(
            f64::from(self.dac_min_counts),
            f64::from(self.dac_max_counts),
        );
        (
            counts as i32,
            limited != v || counts != raw || !si.is_finite(),
        )
    }

    /// The input the drive produces from `counts` (the stub device's side; clipped to the DAC).
    pub fn to_si(&self, counts: i32) -> f64 {
        let c = counts.clamp(self.dac_min_counts, self.dac_max_counts);
        self.sign * f64::from(c - self.offset_counts) / self.counts_per_unit
    }
}

impl Calibration {
    /// Encode the inputs `u` into `out`; returns whether any channel was clipped.
    pub fn encode_inputs(&self, u: &[f64], out: &mut [i32; MAX_INPUTS]) -> bool {
        let mut clipped = false;
        for (i, c) in self.actuators.iter().enumerate() {
            let (counts, clip) = c.to_counts(u.get(i).copied().unwrap_or(0.0));
            out[i] = counts;
            clipped |= clip;
        }
        clipped
    }

    /// Decode sensor counts into SI outputs.
    pub fn decode_outputs(&self, counts: &[i32; MAX_OUTPUTS], y: &mut [f64; MAX_OUTPUTS]) {
        for (i, c) in self.sensors.iter().enumerate() {
            y[i] = c.to_si(counts[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encoder() -> SensorCal {
        SensorCal {
            counts_per_unit: 1e5,
            offset_counts: 1000,
            sign: -1.0,
        }
    }

    fn dac() -> ActuatorCal {
        ActuatorCal {
            counts_per_unit: 3276.7,
            offset_counts: 0,
            sign: 1.0,
            dac_min_counts: -32768,
            dac_max_counts: 32767,
            limit_si: 8.0,
        }
    }

    #[test]
    fn sensor_counts_and_si_round_trip_within_one_count_with_offset_and_sign() {
        let e = encoder();
        for si in [0.0, 0.123_456, -0.6, 0.4] {
            let c = e.to_counts(si);
            assert!((e.to_si(c) - si).abs() <= 0.5 / 1e5 + 1e-15, "{si} -> {c}");
        }
        assert_eq!(e.to_counts(0.0), 1000, "the offset is the reading at zero");
        assert_eq!(e.to_counts(0.01), 0, "the sign: +10 mm is 1000 counts down");
        assert_eq!(e.to_si(0), 0.01);
        for c in [-5000, 0, 1000, 77_777] {
            assert_eq!(
                e.to_counts(e.to_si(c)),
                c,
                "counts -> SI -> counts is exact"
            );
        }
    }

    #[test]
    fn actuator_limits_and_dac_range_are_applied_and_reported() {
        let d = dac();
        assert_eq!(d.to_counts(1.0), (3277, false));
        assert!((d.to_si(3277) - 1.0).abs() < 0.5 / 3276.7);
        // The SI limit (8 A) before the DAC.
        assert_eq!(d.to_counts(9.0), (d.to_counts(8.0).0, true));
        assert_eq!(d.to_counts(-100.0).0, to_i32(-8.0 * 3276.7));
        // The DAC range: a wide limit meets the rails.
        let wide = ActuatorCal {
            limit_si: 100.0,
            ..d
        };
        assert_eq!(wide.to_counts(50.0), (32767, true));
        assert_eq!(wide.to_counts(-50.0), (-32768, true));
        assert_eq!(
            wide.to_si(40_000),
            wide.to_si(32767),
            "the drive clips to its DAC"
        );
        // A non-finite input is no current.
        assert_eq!(d.to_counts(f64::NAN), (0, true));
        // A unipolar DAC with its zero at mid-scale and the drive wired the other way round.
        let uni = ActuatorCal {
            offset_counts: 2048,
            sign: -1.0,
            dac_min_counts: 0,
            dac_max_counts: 4095,
            counts_per_unit: 204.8,
            limit_si: 10.0,
        };
        assert_eq!(uni.to_counts(0.0), (2048, false));
        assert_eq!(uni.to_counts(10.0), (0, false));
        assert_eq!(
            uni.to_counts(-10.0),
            (4095, true),
            "4096 is beyond the range"
        );
        assert_eq!(uni.to_si(0), 10.0);
        let cal = Calibration {
            actuators: vec![d, uni],
            sensors: vec![encoder()],
        };
        let mut out = [0; MAX_INPUTS];
        assert!(!cal.encode_inputs(&[1.0, 0.0], &mut out));
        assert_eq!(&out[..2], &[3277, 2048]);
        assert!(cal.encode_inputs(&[1.0, -11.0], &mut out));
        let mut y = [0.0; MAX_OUTPUTS];
        let mut counts = [0; MAX_OUTPUTS];
        counts[0] = 1000 - 25_000;
        cal.decode_outputs(&counts, &mut y);
        assert_eq!(y[0], 0.25);
    }
}
