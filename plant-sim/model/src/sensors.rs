//! Sensor resolution ([`SensorConfig`], the validated `[plant.sensors]`): encoder counts and
//! force-sensor resolution, applied to the outputs of the matching kind. Quantization rounds to the nearest multiple of the quantum (an encoder that
//! counts edges and reports the nearest count; half-way values round away from zero).

use crate::model::OutputKind;

/// Validated quantization steps (0: none).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorConfig {
    /// Encoder quantum of angles (rad).
    pub angle_quantum: f64,
    /// Encoder quantum of lengths (m).
    pub length_quantum: f64,
    /// Force-sensor resolution (N).
    pub force_quantum: f64,
}

/// `v` rounded to the nearest multiple of `quantum`; `quantum == 0` leaves it as it is.
pub fn quantize(v: f64, quantum: f64) -> f64 {
    if quantum > 0.0 {
        (v / quantum).round() * quantum
    } else {
        v
    }
}

impl SensorConfig {
    /// The quantum of an output of kind `kind` (0: not quantized).
    pub fn quantum(&self, kind: OutputKind) -> f64 {
        match kind {
            OutputKind::Angle => self.angle_quantum,
            OutputKind::Length => self.length_quantum,
            OutputKind::Force => self.force_quantum,
            OutputKind::AngularRate | OutputKind::Speed | OutputKind::Current => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantization_rounds_to_the_nearest_count() {
        // 4096 counts per revolution: one count is 2 pi / 4096 rad.
        let q = std::f64::consts::TAU / 4096.0;
        assert_eq!(quantize(0.0, q), 0.0);
        assert_eq!(quantize(0.4 * q, q), 0.0);
        assert_eq!(quantize(0.6 * q, q), q);
        assert_eq!(quantize(-1.6 * q, q), -2.0 * q);
        assert_eq!(quantize(1.5 * q, q), 2.0 * q);
        assert_eq!(quantize(0.123456, 0.0), 0.123456);
        // 0.01 N force resolution.
        assert!((quantize(1.23456, 0.01) - 1.23).abs() < 1e-12);
        let s = SensorConfig {
            angle_quantum: q,
            length_quantum: 1e-6,
            force_quantum: 0.01,
        };
        assert_eq!(s.quantum(OutputKind::Angle), q);
        assert_eq!(s.quantum(OutputKind::Speed), 0.0);
    }
}
