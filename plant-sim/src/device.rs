//! The stub device (`plant-sim device`): a drive and its mechanics behind a fieldbus-like UDP
//! link, so the hardware path is exercised without hardware.
//!
//! At its own cycle (absolute deadlines on CLOCK_MONOTONIC) the device takes the newest valid
//! actuator frame (CRC, length, sequence checked; refused frames counted), turns its DAC counts
//! into the model's input through the calibration (clipped to the DAC's range), integrates
//! the plant's model (the same models, RK4 and noise as the simulated plant: the drive logic is
//! the plant's own `PlantState`), measures (measurement noise, then counts: the encoder's and
//! tacho's resolution), holds the reading back `sensor_delay_cycles`, and sends a sensor frame.
//!
//! The drive's watchdog: no fresh actuator frame for `watchdog_cycles` cycles starts the
//! plant's controlled stop (category 1), latched until a frame with `FAULT_RESET`; so does a
//! `QUICK_STOP` in the control word. A frame without `ENABLE` holds the brakes.
//!
//! Test injections (`[plant.hardware.device.inject]` or the command line): every n-th sensor
//! frame dropped, corrupted, duplicated or held back behind the next one, and a blackout.

use crate::drive::{PlantState, PlantStats, advance};
use crate::error::PlantError;
use crate::hw::frame::{
    ACTUATOR_LEN, ActuatorFrame, Fresh, SENSOR_LEN, SensorFrame, SeqCheck, control, status,
};
use crate::hw::{HwError, LinkStats, io};
use bus::clock::{monotonic_ns, sleep_until_ns};
use msgs::{ActuatorCommand, MAX_OUTPUTS, command_flags, sample_flags};
use plant_model::config::{PlantConfig, PlantMode};
use plant_model::hardware::{BackendConfig, Blackout, DeviceConfig, Inject};
use plant_model::model::Model;
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};

/// The command line's part of the device's settings.
#[derive(Debug, Clone, Default)]
pub struct DeviceOptions {
    /// Where to send sensor frames from the start (a spawned device); otherwise the source of
    /// the first valid actuator frame.
    pub backend: Option<SocketAddr>,
    /// Where to listen (default: the config's device address, else any free port).
    pub listen: Option<SocketAddr>,
    /// Injections replacing the config's.
    pub inject: Option<Inject>,
}

/// What the device did, printed as JSON when it stops.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct DeviceStats {
    pub cycles: u64,
    /// Cycles passed without a run of the loop (the device woke late).
    pub late_cycles: u64,
    /// Actuator frames: the link's counters, device side.
    pub link: LinkStats,
    pub quick_stops: u64,
    /// The drive watchdog's controlled stops.
    pub watchdog_stops: u64,
    pub fault_resets: u64,
    pub injected_dropped: u64,
    pub injected_corrupted: u64,
    pub injected_duplicated: u64,
    pub injected_delayed: u64,
    /// Runs of the device loop within the blackout.
    pub blackout_cycles: u64,
    /// The drive's own report (its plant state: stops, final speed, time).
    pub drive: PlantStats,
}

/// Run the stub device of `cfg` (its `[plant.hardware]` must use the UDP backend).
pub fn run(
    cfg: &PlantConfig,
    opts: &DeviceOptions,
    stop: &AtomicBool,
) -> Result<DeviceStats, PlantError> {
    let Some(hw) = &cfg.hardware else {
        return Err(HwError::NoDevice {
            waited_ms: 0,
            detail: "the config has no [plant.hardware]".into(),
        }
        .into());
    };
    let BackendConfig::Udp { device, .. } = &hw.backend else {
        return Err(HwError::NoDevice {
            waited_ms: 0,
            detail: "[plant.hardware] backend is not \"udp\"".into(),
        }
        .into());
    };
    plant_model::with_model!(plant_model::presets::build(cfg), |m| device_loop(
        &m,
        cfg,
        &hw.calibration,
        device,
        opts,
        stop
    ))
}

fn device_loop<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    cfg: &PlantConfig,
    cal: &plant_model::calibration::Calibration,
    dev: &DeviceConfig,
    opts: &DeviceOptions,
    stop: &AtomicBool,
) -> Result<DeviceStats, PlantError> {
    let listen = opts
        .listen
        .or(dev.address)
        .unwrap_or_else(|| "127.0.0.1:0".parse().expect("address"));
    let socket = UdpSocket::bind(listen).map_err(io(format!("bind {listen}")))?;
    socket
        .set_nonblocking(true)
        .map_err(io("set the socket non-blocking"))?;
    let mut peer = opts.backend;
    let inject = opts.inject.unwrap_or(dev.inject);
    let max_step_s = match cfg.mode {
        PlantMode::Realtime { step } => step.as_secs_f64(),
        PlantMode::Lockstep { .. } => 1e-3,
    };
    let mut st = PlantState::<NX, NU, NY>::new(model, cfg)?;
    st.watchdog_periods = dev.watchdog_cycles;
    let cycle_ns = u64::try_from(dev.cycle.as_nanos())
        .unwrap_or(u64::MAX)
        .max(1);
    let delay = dev.sensor_delay_cycles as usize;
    let mut ring =
        [([0i32; MAX_OUTPUTS], 0u16); plant_model::hardware::MAX_SENSOR_DELAY_CYCLES as usize + 1];
    let mut stats = DeviceStats::default();
    let mut seq_in = SeqCheck::default();
    let mut seq_out: u64 = 0;
    let mut cmd_seq: u64 = 0;
    let mut applied_seq: u64 = 0;
    let mut held: Option<[u8; SENSOR_LEN]> = None;
    let mut enabled_at: Option<u64> = None;
    tracing::info!(listen = %socket.local_addr().map_err(io("local address"))?, ?peer, "stub device ready");

    let origin = monotonic_ns();
    let mut k: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        k += 1;
        sleep_until_ns(origin + k * cycle_ns);
        let now = monotonic_ns();
        let due = (now - origin) / cycle_ns;
        if due > k {
            stats.late_cycles += due - k;
            k = due;
        }
        stats.cycles += 1;
        // The blackout counts from the first enabled frame (the controller's first command),
        // so a test can place it within the motion.
        let blackout = match enabled_at {
            Some(e) if inject.blackout_cycles > 0 => {
                let c = k - e;
                c > inject.blackout_after_cycles
                    && c <= inject.blackout_after_cycles + inject.blackout_cycles
            }
            _ => false,
        };
        stats.blackout_cycles += u64::from(blackout);
        let rx_cut = blackout && matches!(inject.blackout, Blackout::Rx | Blackout::Both);
        let tx_cut = blackout && matches!(inject.blackout, Blackout::Tx | Blackout::Both);

        // The newest valid actuator frame.
        let mut newest = None;
        let mut buf = [0u8; 256];
        loop {
            let (n, from) = match socket.recv_from(&mut buf) {
                Ok(r) => r,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::Interrupted
                            | ErrorKind::ConnectionRefused
                            | ErrorKind::ConnectionReset
                    ) =>
                {
                    continue;
                }
                Err(e) => return Err(io("receive")(e).into()),
            };
            if rx_cut {
                continue;
            }
            let f = match ActuatorFrame::decode(&buf[..n]) {
                Ok(f) => f,
                Err(e) => {
                    stats.link.refused(e);
                    continue;
                }
            };
            match seq_in.check(f.seq) {
                Ok(Fresh::Next { lost }) => stats.link.frames_lost += lost,
                Ok(Fresh::Restart) => stats.link.device_restarts += 1,
                Err(e) => {
                    stats.link.refused(e);
                    continue;
                }
            }
            stats.link.frames_received += 1;
            if peer.is_none() {
                peer = Some(from);
            }
            newest = Some(f);
        }
        debug_assert!(ACTUATOR_LEN < buf.len());

        // Up to now with the old input, then the frame's.
        let t_ns = now - origin;
        advance(model, &mut st, t_ns, max_step_s);
        if let Some(f) = newest {
            let mut cmd = ActuatorCommand {
                seq: cmd_seq,
                stamp_mono_ns: now,
                period_ns: cycle_ns,
                n_inputs: NU as u32,
                ..Default::default()
            };
            cmd_seq += 1;
            for (i, a) in cal.actuators.iter().enumerate() {
                cmd.inputs[i] = a.to_si(f.counts[i]);
            }
            if f.control & control::ENABLE == 0 {
                cmd.flags |= command_flags::DISABLED;
            } else if enabled_at.is_none() {
                enabled_at = Some(k);
            }
            if f.control & control::FAULT_RESET != 0 && st.fault.is_some() {
                cmd.flags |= command_flags::RESET;
                stats.fault_resets += 1;
            }
            st.apply(model, &cmd, now);
            if f.control & control::QUICK_STOP != 0 && st.fault.is_none() && !st.brake {
                st.controlled_stop(model);
                stats.quick_stops += 1;
            }
            applied_seq = f.seq;
        }
        let stops = st.stats.stops_category1;
        st.watchdog(model, now);
        stats.watchdog_stops += st.stats.stops_category1 - stops;

        // Measure; the frame carries the reading of `delay` cycles ago.
        let s = st.sample(model, now, 0);
        let mut counts = [0i32; MAX_OUTPUTS];
        for (i, c) in cal.sensors.iter().enumerate() {
            counts[i] = c.to_counts(s.outputs[i]);
        }
        let mut word = 0;
        if s.flags & sample_flags::DRIVE_DISABLED != 0 {
            word |= status::BRAKE;
        } else {
            word |= status::ENABLED;
        }
        if s.flags & sample_flags::TRIPPED != 0 {
            word |= status::FAULT;
        }
        if s.flags & sample_flags::STOPPING != 0 {
            word |= status::STOPPING;
        }
        // Indexed by the loop's runs (a late wake-up skips cycles, not readings).
        let (slots, run) = (ring.len() as u64, stats.cycles);
        ring[(run % slots) as usize] = (counts, word);
        let (counts, word) = ring[(run.saturating_sub(delay as u64).max(1) % slots) as usize];
        seq_out += 1;
        let frame = SensorFrame {
            seq: seq_out,
            ack_seq: applied_seq,
            device_cycle: k,
            status: word,
            n_channels: NY as u8,
            counts,
        };
        let mut out = [0u8; SENSOR_LEN];
        frame.encode(&mut out);
        let late = held.take();
        let Some(to) = peer else { continue };
        if tx_cut {
            continue;
        }
        let every = |n: u64| n > 0 && seq_out.is_multiple_of(n);
        if every(inject.drop_every) {
            stats.injected_dropped += 1;
        } else if every(inject.delay_every) {
            stats.injected_delayed += 1;
            held = Some(out);
        } else {
            if every(inject.corrupt_every) {
                out[40] ^= 0xA5;
                stats.injected_corrupted += 1;
            }
            send(&socket, &out, to, &mut stats.link);
            if every(inject.duplicate_every) {
                send(&socket, &out, to, &mut stats.link);
                stats.injected_duplicated += 1;
            }
        }
        if let Some(late) = late {
            send(&socket, &late, to, &mut stats.link);
        }
    }
    st.stats.plant_time_ns = st.t_ns;
    st.stats.final_actuator_speed = (0..NU)
        .map(|i| model.actuator_velocity(&st.x, i).abs())
        .fold(0.0, f64::max);
    stats.drive = st.stats.clone();
    Ok(stats)
}

fn send(socket: &UdpSocket, buf: &[u8], to: SocketAddr, link: &mut LinkStats) {
    match socket.send_to(buf, to) {
        Ok(_) => link.frames_sent += 1,
        Err(_) => link.send_errors += 1,
    }
}
