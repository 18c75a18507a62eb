//! `[plant.hardware]`: the backend, its calibration and the stub device, as written and
//! validated (the errors name the field, as the rest of `[plant]`).
//!
//! ```toml
//! [plant.hardware]
//! backend = "udp"                  # or "loopback" (commands mirrored into the sensor frame)
//! link_timeout_cycles = 20         # plant steps without a fresh sensor frame: latched fault
//! [[plant.hardware.actuators]]     # one per model input, in order
//! counts_per_unit = 3276.7         # DAC counts per A
//! dac_range_counts = [-32768, 32767]
//! limit = 10.0                     # A
//! [[plant.hardware.sensors]]       # one per output, in order
//! counts_per_unit = 100000         # encoder counts per m (tachos: per m/s)
//! [plant.hardware.device]          # backend = "udp"
//! spawn = true                     # the plant starts the stub device as its child
//! cycle = "1ms"
//! sensor_delay_cycles = 1
//! watchdog_cycles = 20
//! ```

use crate::calibration::{ActuatorCal, Calibration, SensorCal};
use crate::catalog::Preset;
use serde::Deserialize;
use settings::{FieldError, de_opt_duration};
use std::net::SocketAddr;
use std::time::Duration;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendName {
    Udp,
    Loopback,
}

/// `[plant.hardware]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawHardware {
    pub backend: BackendName,
    /// Consecutive plant steps without a fresh sensor frame before the backend latches a link
    /// fault (default 20).
    #[serde(default)]
    pub link_timeout_cycles: Option<u32>,
    /// The backend's socket (default `127.0.0.1:0`: a free port of the loopback interface).
    #[serde(default)]
    pub local: Option<String>,
    pub actuators: Vec<RawActuator>,
    pub sensors: Vec<RawSensor>,
    #[serde(default)]
    pub device: Option<RawDevice>,
}

/// `[[plant.hardware.actuators]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawActuator {
    pub counts_per_unit: f64,
    #[serde(default)]
    pub offset_counts: Option<i32>,
    #[serde(default)]
    pub sign: Option<i32>,
    pub dac_range_counts: [i32; 2],
    pub limit: f64,
}

/// `[[plant.hardware.sensors]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSensor {
    pub counts_per_unit: f64,
    #[serde(default)]
    pub offset_counts: Option<i32>,
    #[serde(default)]
    pub sign: Option<i32>,
}

/// `[plant.hardware.device]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDevice {
    /// The plant starts the stub device as its child (and stops it on exit).
    pub spawn: bool,
    /// `spawn = false`: where the device listens.
    #[serde(default)]
    pub address: Option<String>,
    /// The device's own cycle (default 1 ms).
    #[serde(default, deserialize_with = "de_opt_duration")]
    pub cycle: Option<Duration>,
    /// Cycles between a measurement and its frame (default 1).
    #[serde(default)]
    pub sensor_delay_cycles: Option<u32>,
    /// Device cycles without a fresh actuator frame before the drive's controlled stop
    /// (default 20).
    #[serde(default)]
    pub watchdog_cycles: Option<u32>,
    /// Fault injection, for tests.
    #[serde(default)]
    pub inject: Option<Inject>,
}

/// Which way a blackout cuts the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Blackout {
    /// The device receives nothing (its drive watchdog fires; the backend still hears it).
    Rx,
    /// The device sends nothing (the backend's link watchdog fires).
    Tx,
    /// Both.
    #[default]
    Both,
}

/// `[plant.hardware.device.inject]`: every `n`-th sensor frame dropped, corrupted, sent twice
/// or held back behind the next one; a blackout of `blackout_cycles` device cycles,
/// `blackout_after_cycles` after the first enabled actuator frame. 0 or absent: never.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Inject {
    #[serde(default)]
    pub drop_every: u64,
    #[serde(default)]
    pub corrupt_every: u64,
    #[serde(default)]
    pub duplicate_every: u64,
    #[serde(default)]
    pub delay_every: u64,
    #[serde(default)]
    pub blackout_after_cycles: u64,
    #[serde(default)]
    pub blackout_cycles: u64,
    #[serde(default)]
    pub blackout: Blackout,
}

/// The validated stub device.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceConfig {
    pub spawn: bool,
    pub address: Option<SocketAddr>,
    pub cycle: Duration,
    pub sensor_delay_cycles: u32,
    pub watchdog_cycles: u32,
    pub inject: Inject,
}

#[derive(Debug, Clone, PartialEq)]
pub enum BackendConfig {
    Udp {
        local: SocketAddr,
        device: DeviceConfig,
    },
    Loopback,
}

/// A validated `[plant.hardware]`.
#[derive(Debug, Clone, PartialEq)]
pub struct HardwareConfig {
    pub backend: BackendConfig,
    /// The config file (set when it is loaded from one): a spawned device reads it too.
    pub config_file: std::path::PathBuf,
    pub link_timeout_cycles: u32,
    pub calibration: Calibration,
}

pub const DEFAULT_LINK_TIMEOUT_CYCLES: u32 = 20;
pub const DEFAULT_DEVICE_CYCLE: Duration = Duration::from_millis(1);
pub const DEFAULT_SENSOR_DELAY_CYCLES: u32 = 1;
pub const DEFAULT_DEVICE_WATCHDOG_CYCLES: u32 = 20;
/// Sensor readings the device can hold back.
pub const MAX_SENSOR_DELAY_CYCLES: u32 = 64;

fn sign(field: String, v: Option<i32>) -> Result<f64, FieldError> {
    match v.unwrap_or(1) {
        1 => Ok(1.0),
        -1 => Ok(-1.0),
        s => Err(FieldError::new(field, format!("must be 1 or -1, got {s}"))),
    }
}

fn per_unit(field: String, v: f64) -> Result<f64, FieldError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(FieldError::new(field, format!("must be positive, got {v}")))
    }
}

fn address(field: &str, s: &str) -> Result<SocketAddr, FieldError> {
    s.parse().map_err(|e| {
        FieldError::new(
            field,
            format!("{s:?} is not an address with a port ({e}), e.g. \"127.0.0.1:0\""),
        )
    })
}

impl RawHardware {
    /// Check against the rest of the plant's config: its mode (`realtime`), its model's inputs
    /// and the outputs it publishes.
    pub fn validate(
        &self,
        realtime: bool,
        preset: Preset,
        n_outputs: usize,
    ) -> Result<HardwareConfig, FieldError> {
        if !realtime {
            return Err(FieldError::new(
                "plant.hardware",
                "a hardware backend runs in real time only (plant.mode = \"realtime\")",
            ));
        }
        let (nu, ny) = (preset.n_inputs(), n_outputs);
        if self.actuators.len() != nu {
            return Err(FieldError::new(
                "plant.hardware.actuators",
                format!(
                    "has {} channels, model {} has {nu} inputs",
                    self.actuators.len(),
                    preset.name()
                ),
            ));
        }
        if self.sensors.len() != ny {
            return Err(FieldError::new(
                "plant.hardware.sensors",
                format!(
                    "has {} channels, the plant publishes {ny} outputs",
                    self.sensors.len()
                ),
            ));
        }
        let mut actuators = Vec::with_capacity(nu);
        for (i, a) in self.actuators.iter().enumerate() {
            let f = |name: &str| format!("plant.hardware.actuators[{i}].{name}");
            let [lo, hi] = a.dac_range_counts;
            let offset = a.offset_counts.unwrap_or(0);
            if lo >= hi {
                return Err(FieldError::new(
                    f("dac_range_counts"),
                    format!("must be [min, max] with min < max, got [{lo}, {hi}]"),
                ));
            }
            if !(lo..=hi).contains(&offset) {
                return Err(FieldError::new(
                    f("offset_counts"),
                    format!("{offset} (zero input) is outside the DAC range [{lo}, {hi}]"),
                ));
            }
            if !(a.limit.is_finite() && a.limit > 0.0) {
                return Err(FieldError::new(
                    f("limit"),
                    format!("must be positive, got {}", a.limit),
                ));
            }
            actuators.push(ActuatorCal {
                counts_per_unit: per_unit(f("counts_per_unit"), a.counts_per_unit)?,
                offset_counts: offset,
                sign: sign(f("sign"), a.sign)?,
                dac_min_counts: lo,
                dac_max_counts: hi,
                limit_si: a.limit,
            });
        }
        let mut sensors = Vec::with_capacity(ny);
        for (i, s) in self.sensors.iter().enumerate() {
            let f = |name: &str| format!("plant.hardware.sensors[{i}].{name}");
            sensors.push(SensorCal {
                counts_per_unit: per_unit(f("counts_per_unit"), s.counts_per_unit)?,
                offset_counts: s.offset_counts.unwrap_or(0),
                sign: sign(f("sign"), s.sign)?,
            });
        }
        let link_timeout_cycles = self
            .link_timeout_cycles
            .unwrap_or(DEFAULT_LINK_TIMEOUT_CYCLES);
        if link_timeout_cycles == 0 {
            return Err(FieldError::new(
                "plant.hardware.link_timeout_cycles",
                "must be at least 1",
            ));
        }
        let backend = match (self.backend, &self.device) {
            (BackendName::Loopback, Some(_)) => {
                return Err(FieldError::new(
                    "plant.hardware.device",
                    "applies to backend = \"udp\" only; the loopback backend has no device",
                ));
            }
            (BackendName::Loopback, None) => {
                if self.local.is_some() {
                    return Err(FieldError::new(
                        "plant.hardware.local",
                        "applies to backend = \"udp\" only",
                    ));
                }
                BackendConfig::Loopback
            }
            (BackendName::Udp, None) => {
                return Err(FieldError::new(
                    "plant.hardware.device",
                    "is required with backend = \"udp\" (spawn = true, or the device's address)",
                ));
            }
            (BackendName::Udp, Some(d)) => BackendConfig::Udp {
                local: address(
                    "plant.hardware.local",
                    self.local.as_deref().unwrap_or("127.0.0.1:0"),
                )?,
                device: d.validate()?,
            },
        };
        Ok(HardwareConfig {
            backend,
            config_file: std::path::PathBuf::new(),
            link_timeout_cycles,
            calibration: Calibration { actuators, sensors },
        })
    }
}

impl RawDevice {
    fn validate(&self) -> Result<DeviceConfig, FieldError> {
        let address = match (self.spawn, &self.address) {
            (true, Some(_)) => {
                return Err(FieldError::new(
                    "plant.hardware.device.address",
                    "applies to spawn = false: a spawned device is told the backend's address",
                ));
            }
            (true, None) => None,
            (false, None) => {
                return Err(FieldError::new(
                    "plant.hardware.device.address",
                    "is required with spawn = false (where the device listens)",
                ));
            }
            (false, Some(a)) => {
                let a = address("plant.hardware.device.address", a)?;
                if a.port() == 0 {
                    return Err(FieldError::new(
                        "plant.hardware.device.address",
                        "needs the device's port (not 0)",
                    ));
                }
                Some(a)
            }
        };
        let cycle = self.cycle.unwrap_or(DEFAULT_DEVICE_CYCLE);
        if cycle.is_zero() || cycle > Duration::from_millis(100) {
            return Err(FieldError::new(
                "plant.hardware.device.cycle",
                format!("must be positive and at most 100 ms, got {cycle:?}"),
            ));
        }
        let sensor_delay_cycles = self
            .sensor_delay_cycles
            .unwrap_or(DEFAULT_SENSOR_DELAY_CYCLES);
        if sensor_delay_cycles > MAX_SENSOR_DELAY_CYCLES {
            return Err(FieldError::new(
                "plant.hardware.device.sensor_delay_cycles",
                format!("must be at most {MAX_SENSOR_DELAY_CYCLES}, got {sensor_delay_cycles}"),
            ));
        }
        let watchdog_cycles = self
            .watchdog_cycles
            .unwrap_or(DEFAULT_DEVICE_WATCHDOG_CYCLES);
        if watchdog_cycles == 0 {
            return Err(FieldError::new(
                "plant.hardware.device.watchdog_cycles",
                "must be at least 1",
            ));
        }
        Ok(DeviceConfig {
            spawn: self.spawn,
            address,
            cycle,
            sensor_delay_cycles,
            watchdog_cycles,
            inject: self.inject.unwrap_or_default(),
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::config::parse_plant;
    use std::path::Path;

    const XY_UDP: &str = r#"
[plant]
model = "xy-table"
mode = "realtime"
step = "1ms"
x0 = [0.0, 0.0, 0.0, 0.0]

[plant.hardware]
backend = "udp"
link_timeout_cycles = 30

[[plant.hardware.actuators]]
counts_per_unit = 3276.7
dac_range_counts = [-32768, 32767]
limit = 10.0

[[plant.hardware.actuators]]
counts_per_unit = 3276.7
dac_range_counts = [-32768, 32767]
limit = 10.0

[[plant.hardware.sensors]]
counts_per_unit = 100000

[[plant.hardware.sensors]]
counts_per_unit = 100000
sign = -1

[[plant.hardware.sensors]]
counts_per_unit = 10000

[[plant.hardware.sensors]]
counts_per_unit = 10000

[plant.hardware.device]
spawn = true
cycle = "1ms"
"#;

    fn parse(text: &str) -> Result<crate::config::PlantConfig, String> {
        parse_plant(Path::new("hw.toml"), text).map_err(|e| e.to_string())
    }

    #[test]
    fn accepts_a_udp_backend_with_a_spawned_device_and_a_loopback_one() {
        let c = parse(XY_UDP).unwrap();
        let hw = c.hardware.unwrap();
        assert_eq!(hw.link_timeout_cycles, 30);
        assert_eq!(hw.calibration.sensors[1].sign, -1.0);
        let super::BackendConfig::Udp { local, device } = hw.backend else {
            panic!("udp")
        };
        assert_eq!(local.port(), 0);
        assert!(device.spawn && device.address.is_none());
        assert_eq!(
            device.watchdog_cycles,
            super::DEFAULT_DEVICE_WATCHDOG_CYCLES
        );
        let lb = XY_UDP.replace("\"udp\"", "\"loopback\"").replace(
            "[plant.hardware.device]\nspawn = true\ncycle = \"1ms\"\n",
            "",
        );
        assert_eq!(
            parse(&lb).unwrap().hardware.unwrap().backend,
            super::BackendConfig::Loopback
        );
        let by_hand = XY_UDP.replace(
            "spawn = true",
            "spawn = false\naddress = \"127.0.0.1:40001\"",
        );
        assert!(parse(&by_hand).is_ok());
    }

    #[test]
    fn refuses_bad_hardware_fields_naming_them() {
        let cases: &[(String, &str)] = &[
            (
                XY_UDP.replacen("counts_per_unit = 3276.7", "counts_per_unit = 0", 1),
                "plant.hardware.actuators[0].counts_per_unit",
            ),
            (
                XY_UDP.replacen("counts_per_unit = 100000", "counts_per_unit = -1e5", 1),
                "plant.hardware.sensors[0].counts_per_unit",
            ),
            (
                XY_UDP.replacen("[-32768, 32767]", "[32767, -32768]", 2),
                "plant.hardware.actuators[0].dac_range_counts",
            ),
            (
                XY_UDP.replacen(
                    "dac_range_counts = [-32768, 32767]",
                    "dac_range_counts = [0, 4095]\noffset_counts = -1",
                    1,
                ),
                "plant.hardware.actuators[0].offset_counts",
            ),
            (
                XY_UDP.replacen("limit = 10.0", "limit = 0.0", 1),
                "plant.hardware.actuators[0].limit",
            ),
            (
                XY_UDP.replace("sign = -1", "sign = 2"),
                "plant.hardware.sensors[1].sign",
            ),
            (
                XY_UDP.replacen(
                    "[[plant.hardware.sensors]]\ncounts_per_unit = 10000\n",
                    "",
                    1,
                ),
                "plant.hardware.sensors",
            ),
            (
                XY_UDP.replace("link_timeout_cycles = 30", "link_timeout_cycles = 0"),
                "plant.hardware.link_timeout_cycles",
            ),
            (
                XY_UDP.replace("spawn = true", "spawn = false"),
                "plant.hardware.device.address",
            ),
            (
                XY_UDP.replace("spawn = true", "spawn = false\naddress = \"localhost\""),
                "plant.hardware.device.address",
            ),
            (
                XY_UDP.replace("cycle = \"1ms\"", "cycle = \"0ms\""),
                "plant.hardware.device.cycle",
            ),
            (
                XY_UDP.replace("cycle = \"1ms\"", "watchdog_cycles = 0"),
                "plant.hardware.device.watchdog_cycles",
            ),
            (
                XY_UDP.replace("cycle = \"1ms\"", "sensor_delay_cycles = 1000"),
                "plant.hardware.device.sensor_delay_cycles",
            ),
            (
                XY_UDP.replace("\"udp\"", "\"loopback\""),
                "plant.hardware.device",
            ),
            (
                XY_UDP.replace("mode = \"realtime\"\nstep = \"1ms\"", "mode = \"lockstep\""),
                "plant.hardware",
            ),
            (XY_UDP.replace("\"udp\"", "\"ethercat\""), "ethercat"),
            (
                XY_UDP.replace("cycle = \"1ms\"", "cycle = \"1ms\"\nbaud = 9600"),
                "baud",
            ),
            (
                XY_UDP.replace(
                    "cycle = \"1ms\"",
                    "[plant.hardware.device.inject]\ndrop_evry = 3",
                ),
                "drop_evry",
            ),
        ];
        for (text, needle) in cases {
            let err = parse(text).expect_err(text);
            assert!(
                err.contains(needle),
                "error {err:?} does not name {needle:?}"
            );
            assert!(err.starts_with("hw.toml"), "{err}");
        }
    }
}
