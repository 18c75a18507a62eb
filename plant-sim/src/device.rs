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
//! SYNC (as CANopen's, or an EtherCAT SYNC0 event): a SYNC frame names a sampling instant t_k
//! on CLOCK_MONOTONIC (the plant's clock too: same machine). The device waits on its socket
//! with `ppoll`, its timeout the next deadline (its cycle's, or an armed latch's), so a frame
//! is taken when it arrives, not at the next cycle. A SYNC that comes ahead of its instant is
//! armed (a newer one replaces it); at t_k the device integrates its model to exactly t_k (a
//! split step, the input held as applied at its cycles), measures there (noise, counts) and
//! sends the answer at once: a sensor frame flagged `SYNC_ANSWER`, with the SYNC's sequence
//! and `latched_mono_ns = t_k`. The latched reading is not delayed by `sensor_delay_cycles`
//! (that is the drive's cyclic pipeline; the latch is a sample-and-hold at t_k, read out
//! when the SYNC is served). A SYNC that comes after its instant is latched at its reception
//! (`latched_mono_ns` says when; counted `syncs_late`), as a drive latching on reception would.
//! Actuator frames are still applied at the cycles.
//!
//! The drive's watchdog: no fresh actuator frame for `watchdog_cycles` cycles starts the
//! plant's controlled stop (category 1), latched until a frame with `FAULT_RESET`; so does a
//! `QUICK_STOP` in the control word. A frame without `ENABLE` holds the brakes.
//!
//! Test injections (`[plant.hardware.device.inject]` or the command line): every n-th sensor
//! frame dropped, corrupted, duplicated or held back behind the next one, and a blackout. SYNC
//! answers are sensor frames of the same sequence: the n-th frame is hit whichever it is (a
//! delayed answer comes behind a newer frame and is refused as late: that instant has no
//! sample); a blackout cuts SYNC frames (rx) and answers (tx) too.

use crate::drive::{PlantState, PlantStats, advance};
use crate::error::PlantError;
use crate::hw::frame::{
    ACTUATOR_LEN, ActuatorFrame, Fresh, SENSOR_LEN, SYNC_LEN, SensorFrame, SeqCheck, SyncFrame,
    control, status,
};
use crate::hw::{HwError, LinkStats, io};
use bus::clock::{monotonic_ns, ns_to_timespec};
use msgs::{ActuatorCommand, MAX_OUTPUTS, command_flags, sample_flags};
use nix::poll::{PollFd, PollFlags, ppoll};
use plant_model::calibration::Calibration;
use plant_model::config::{PlantConfig, PlantMode};
use plant_model::hardware::{BackendConfig, Blackout, DeviceConfig, Inject};
use plant_model::model::Model;
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsFd;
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
    /// Cycles within the blackout.
    pub blackout_cycles: u64,
    /// SYNC frames taken (fresh, valid); refused ones are counted in `link`.
    pub syncs_received: u64,
    /// SYNCs that came after their instant: latched at their reception.
    pub syncs_late: u64,
    /// Armed SYNCs replaced by a newer one before their instant.
    pub syncs_superseded: u64,
    /// SYNC answers sent (or dropped by an injection, or cut by a blackout).
    pub sync_answers: u64,
    /// How long after a SYNC's instant the device came to serve its latch (its wake-up
    /// latency; the reading itself is the model's at the instant), ns.
    pub sync_serve_delay_max_ns: u64,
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

/// The drive's readings and status word of its state now: measured (noise, then counts).
fn measure<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    st: &mut PlantState<NX, NU, NY>,
    cal: &Calibration,
    stamp_mono_ns: u64,
) -> ([i32; MAX_OUTPUTS], u16) {
    let s = st.sample(model, stamp_mono_ns, 0);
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
    (counts, word)
}

/// Latch the sensors at `at_mono_ns` (device time `at_mono_ns - origin_ns`): the model
/// integrated to exactly that instant (RK4 steps no longer than `max_step_s`, the last one
/// split to end there; the input held), then measured. The model cannot go back: an instant
/// it has passed is latched where it is.
pub(crate) fn latch<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    st: &mut PlantState<NX, NU, NY>,
    cal: &Calibration,
    origin_ns: u64,
    at_mono_ns: u64,
    max_step_s: f64,
) -> ([i32; MAX_OUTPUTS], u16) {
    advance(model, st, at_mono_ns.saturating_sub(origin_ns), max_step_s);
    measure(model, st, cal, at_mono_ns)
}

/// The device's sending side: the sensor frames' sequence, the peer, the injections.
struct Tx {
    socket: UdpSocket,
    peer: Option<SocketAddr>,
    inject: Inject,
    seq_out: u64,
    /// A frame held back (injected delay), sent behind the next.
    held: Option<[u8; SENSOR_LEN]>,
}

impl Tx {
    /// Number `frame` in the sequence and send it, through the injections; `cut`: the
    /// blackout's tx side.
    fn send(&mut self, mut frame: SensorFrame, cut: bool, stats: &mut DeviceStats) {
        self.seq_out += 1;
        frame.seq = self.seq_out;
        let mut out = [0u8; SENSOR_LEN];
        frame.encode(&mut out);
        let late = self.held.take();
        let Some(to) = self.peer else { return };
        if cut {
            return;
        }
        let inject = self.inject;
        let seq_out = self.seq_out;
        let every = |n: u64| n > 0 && seq_out.is_multiple_of(n);
        if every(inject.drop_every) {
            stats.injected_dropped += 1;
        } else if every(inject.delay_every) {
            stats.injected_delayed += 1;
            self.held = Some(out);
        } else {
            if every(inject.corrupt_every) {
                out[40] ^= 0xA5;
                stats.injected_corrupted += 1;
            }
            send(&self.socket, &out, to, &mut stats.link);
            if every(inject.duplicate_every) {
                send(&self.socket, &out, to, &mut stats.link);
                stats.injected_duplicated += 1;
            }
        }
        if let Some(late) = late {
            send(&self.socket, &late, to, &mut stats.link);
        }
    }
}

/// Wait until the socket is readable or `deadline_ns` (CLOCK_MONOTONIC) has come.
fn wait_readable(socket: &UdpSocket, deadline_ns: u64) -> Result<(), HwError> {
    let now = monotonic_ns();
    if deadline_ns <= now {
        return Ok(());
    }
    let mut fds = [PollFd::new(socket.as_fd(), PollFlags::POLLIN)];
    match ppoll(&mut fds, Some(ns_to_timespec(deadline_ns - now)), None) {
        Ok(_) | Err(nix::errno::Errno::EINTR) => Ok(()),
        Err(e) => Err(io("ppoll the socket")(std::io::Error::from(e))),
    }
}

fn device_loop<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    cfg: &PlantConfig,
    cal: &Calibration,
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
    let mut ring = [([0i32; MAX_OUTPUTS], 0u16, 0u64);
        plant_model::hardware::MAX_SENSOR_DELAY_CYCLES as usize + 1];
    let mut stats = DeviceStats::default();
    let mut seq_in = SeqCheck::default();
    let mut sync_in = SeqCheck::default();
    let mut cmd_seq: u64 = 0;
    let mut applied_seq: u64 = 0;
    let mut enabled_at: Option<u64> = None;
    tracing::info!(listen = %socket.local_addr().map_err(io("local address"))?, peer = %opts.backend.map_or_else(|| "the first actuator frame's sender".to_string(), |a| a.to_string()), "stub device ready");
    let mut tx = Tx {
        socket,
        peer: opts.backend,
        inject: opts.inject.unwrap_or(dev.inject),
        seq_out: 0,
        held: None,
    };
    let inject = tx.inject;
    bus::clock::minimise_timer_slack();

    let origin = monotonic_ns();
    // The cycle last run, and the SYNC armed for its instant.
    let mut k: u64 = 0;
    let mut armed: Option<SyncFrame> = None;
    // The newest valid actuator frame, applied at the next cycle.
    let mut newest: Option<ActuatorFrame> = None;
    while !stop.load(Ordering::Relaxed) {
        let cycle_at = origin + (k + 1) * cycle_ns;
        let wake_at = armed.map_or(cycle_at, |a| a.sample_at_mono_ns.min(cycle_at));
        wait_readable(&tx.socket, wake_at)?;
        let now = monotonic_ns();
        // The blackout counts from the first enabled frame (the controller's first command),
        // so a test can place it within the motion.
        let blackout = match enabled_at {
            Some(e) if inject.blackout_cycles > 0 => {
                let c = (k + 1).saturating_sub(e);
                c > inject.blackout_after_cycles
                    && c <= inject.blackout_after_cycles + inject.blackout_cycles
            }
            _ => false,
        };
        let rx_cut = blackout && matches!(inject.blackout, Blackout::Rx | Blackout::Both);
        let tx_cut = blackout && matches!(inject.blackout, Blackout::Tx | Blackout::Both);

        // The armed latch, when its instant has come: at exactly that instant (before the
        // cycle below moves the model on, and before a newer SYNC waiting in the socket can
        // replace it).
        if let Some(y) = armed.filter(|y| y.sample_at_mono_ns <= now) {
            armed = None;
            let at = y.sample_at_mono_ns;
            stats.sync_serve_delay_max_ns = stats.sync_serve_delay_max_ns.max(now - at);
            let reading = latch(model, &mut st, cal, origin, at, max_step_s);
            let f = sync_answer(&y, at, k, applied_seq, reading, NY as u8);
            stats.sync_answers += 1;
            tx.send(f, tx_cut, &mut stats);
        }

        // Every waiting frame: the newest valid actuator frame kept for the cycle, a SYNC
        // armed (or latched at once when it is late).
        let mut buf = [0u8; 256];
        loop {
            let (n, from) = match tx.socket.recv_from(&mut buf) {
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
            if n == SYNC_LEN {
                let y = match SyncFrame::decode(&buf[..n]) {
                    Ok(y) => y,
                    Err(e) => {
                        stats.link.refused(e);
                        continue;
                    }
                };
                if let Err(e) = sync_in.check(y.seq) {
                    stats.link.refused(e);
                    continue;
                }
                stats.syncs_received += 1;
                if tx.peer.is_none() {
                    tx.peer = Some(from);
                }
                // The clock at the frame's reception (`now` is the wake-up's, which a frame
                // sent after it and drained in this loop would precede).
                let received = monotonic_ns();
                if y.sample_at_mono_ns <= received {
                    // Late: latched at its reception.
                    stats.syncs_late += 1;
                    let reading = latch(model, &mut st, cal, origin, received, max_step_s);
                    let f = sync_answer(&y, received, k, applied_seq, reading, NY as u8);
                    stats.sync_answers += 1;
                    tx.send(f, tx_cut, &mut stats);
                    continue;
                }
                if armed.replace(y).is_some() {
                    stats.syncs_superseded += 1;
                }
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
            if tx.peer.is_none() {
                tx.peer = Some(from);
            }
            newest = Some(f);
        }
        debug_assert!(ACTUATOR_LEN < buf.len() && SYNC_LEN < buf.len());

        if now < cycle_at {
            continue;
        }

        // The cycle.
        k += 1;
        let due = (now - origin) / cycle_ns;
        if due > k {
            stats.late_cycles += due - k;
            k = due;
        }
        stats.cycles += 1;
        stats.blackout_cycles += u64::from(blackout);
        // Up to now with the old input, then the frame's.
        let t_ns = now - origin;
        advance(model, &mut st, t_ns, max_step_s);
        if let Some(f) = newest.take() {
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
        let (counts, word) = measure(model, &mut st, cal, now);
        // Indexed by the cycles run (a late wake-up skips cycles, not readings).
        let (slots, run) = (ring.len() as u64, stats.cycles);
        ring[(run % slots) as usize] = (counts, word, now);
        let (counts, word, measured_at) =
            ring[(run.saturating_sub(delay as u64).max(1) % slots) as usize];
        let frame = SensorFrame {
            ack_seq: applied_seq,
            device_cycle: k,
            latched_mono_ns: measured_at,
            status: word,
            n_channels: NY as u8,
            counts,
            ..Default::default()
        };
        tx.send(frame, tx_cut, &mut stats);
    }
    st.stats.plant_time_ns = st.t_ns;
    st.stats.final_actuator_speed = (0..NU)
        .map(|i| model.actuator_velocity(&st.x, i).abs())
        .fold(0.0, f64::max);
    stats.drive = st.stats.clone();
    Ok(stats)
}

/// The answer to SYNC `y`: `reading` (counts, status word) latched at `latched_mono_ns`.
fn sync_answer(
    y: &SyncFrame,
    latched_mono_ns: u64,
    cycle: u64,
    applied_seq: u64,
    (counts, word): ([i32; MAX_OUTPUTS], u16),
    n_channels: u8,
) -> SensorFrame {
    SensorFrame {
        ack_seq: applied_seq,
        device_cycle: cycle,
        sync_seq: y.seq,
        latched_mono_ns,
        status: word | status::SYNC_ANSWER,
        n_channels,
        counts,
        ..Default::default()
    }
}

fn send(socket: &UdpSocket, buf: &[u8], to: SocketAddr, link: &mut LinkStats) {
    match socket.send_to(buf, to) {
        Ok(_) => link.frames_sent += 1,
        Err(_) => link.send_errors += 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::HardwareBackend;
    use crate::hw::udp::UdpBackend;
    use plant_model::xy_table::{XyParams, XyTable};
    use std::path::Path;
    use std::time::{Duration, Instant};

    /// An X-Y table drive over UDP, no noise; fine sensors (1e8 counts/m, 1e6 counts/(m/s))
    /// so that a latch 0.35 ms off its instant shows in hundreds of counts.
    const XY_DEVICE: &str = r#"
[plant]
model = "xy-table"
mode = "realtime"
step = "1ms"
x0 = [0.0, 0.0, 0.2, -0.1]

[plant.hardware]
backend = "udp"

[[plant.hardware.actuators]]
counts_per_unit = 3276.7
dac_range_counts = [-32768, 32767]
limit = 10.0

[[plant.hardware.actuators]]
counts_per_unit = 3276.7
dac_range_counts = [-32768, 32767]
limit = 10.0

[[plant.hardware.sensors]]
counts_per_unit = 100000000

[[plant.hardware.sensors]]
counts_per_unit = 100000000
sign = -1

[[plant.hardware.sensors]]
counts_per_unit = 1000000

[[plant.hardware.sensors]]
counts_per_unit = 1000000

[plant.hardware.device]
spawn = true
cycle = "1ms"
sensor_delay_cycles = 2
watchdog_cycles = 100000
"#;

    fn config() -> PlantConfig {
        plant_model::config::parse_plant(Path::new("device.toml"), XY_DEVICE).unwrap()
    }

    /// A moving drive: 5 A and -3 A applied at device time 0.
    fn moving(m: &XyTable, cfg: &PlantConfig) -> PlantState<4, 2, 4> {
        let mut st = PlantState::new(m, cfg).unwrap();
        let mut cmd = ActuatorCommand {
            period_ns: 1_000_000,
            n_inputs: 2,
            ..Default::default()
        };
        cmd.inputs[..2].copy_from_slice(&[5.0, -3.0]);
        st.apply(m, &cmd, 0);
        assert!(!st.brake);
        st
    }

    #[test]
    fn a_latch_measures_the_model_integrated_to_exactly_its_instant() {
        let cfg = config();
        let hw = cfg.hardware.clone().unwrap();
        let cal = &hw.calibration;
        let m = XyTable::new(XyParams::TABLE);
        let origin = 5_000_000_000;
        // Between two device cycles (1 ms), after a cycle that moved the model to 12 ms.
        let t_k = 12_345_678;
        let mut st = moving(&m, &cfg);
        advance(&m, &mut st, 12_000_000, 1e-3);
        let (counts, word) = latch(&m, &mut st, cal, origin, origin + t_k, 1e-3);
        assert_eq!(st.t_ns, t_k, "the model is at the instant");
        assert_eq!(word, status::ENABLED);
        // The reference: the same model integrated to t_k in 1 us steps.
        let mut r = moving(&m, &cfg);
        advance(&m, &mut r, t_k, 1e-6);
        let mut at_cycle = moving(&m, &cfg);
        advance(&m, &mut at_cycle, 12_000_000, 1e-6);
        for (i, sensor) in cal.sensors.iter().enumerate() {
            let want = sensor.to_counts(r.x[i]);
            assert!(
                (counts[i] - want).abs() <= 1,
                "channel {i}: {} vs {want} counts",
                counts[i]
            );
            // The last cycle's reading is far off: the latch is not the cycle's.
            let cycle = sensor.to_counts(at_cycle.x[i]);
            assert!((counts[i] - cycle).abs() > 100, "channel {i}");
        }
        // An instant the model has passed is latched where the model is (it cannot go back).
        let (late, _) = latch(&m, &mut st, cal, origin, origin + t_k - 1000, 1e-3);
        assert_eq!(st.t_ns, t_k);
        assert!((late[0] - counts[0]).abs() <= 1);
    }

    /// A device on its thread, and a backend that knows it.
    fn device() -> (
        UdpBackend,
        std::thread::JoinHandle<DeviceStats>,
        std::sync::Arc<AtomicBool>,
    ) {
        let mut backend = UdpBackend::bind("127.0.0.1:0".parse().unwrap(), None).unwrap();
        let opts = DeviceOptions {
            backend: Some(backend.local_addr().unwrap()),
            listen: Some("127.0.0.1:0".parse().unwrap()),
            inject: None,
        };
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let cfg = config();
        let h = std::thread::spawn(move || run(&cfg, &opts, &s).unwrap());
        let t0 = Instant::now();
        while backend.read().unwrap().is_none() {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "no frame from the device"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        (backend, h, stop)
    }

    /// The answer to the last SYNC, waited for up to 2 s: (frame, its arrival after `at`).
    fn answer_of(backend: &mut UdpBackend, at: u64) -> (SensorFrame, i64) {
        let t0 = Instant::now();
        loop {
            if let Some(f) = backend.read_sync().unwrap() {
                return (f, monotonic_ns() as i64 - at as i64);
            }
            assert!(t0.elapsed() < Duration::from_secs(2), "no SYNC answer");
            std::thread::sleep(Duration::from_micros(20));
        }
    }

    #[test]
    fn the_device_latches_a_sync_sent_ahead_at_its_instant_and_answers_at_once() {
        let (mut backend, h, stop) = device();
        let mut latency_ns = Vec::new();
        for seq in 1..=20u64 {
            // An instant 5.37 ms ahead, between the device's cycles.
            let at = monotonic_ns() + 5_370_000;
            backend
                .sync(&SyncFrame {
                    seq,
                    sample_at_mono_ns: at,
                })
                .unwrap();
            let (f, after_ns) = answer_of(&mut backend, at);
            assert_ne!(f.status & status::SYNC_ANSWER, 0);
            assert_eq!((f.sync_seq, f.latched_mono_ns), (seq, at));
            assert!(after_ns >= 0, "answered before its instant: {after_ns} ns");
            latency_ns.push(after_ns);
        }
        latency_ns.sort_unstable();
        eprintln!(
            "SYNC answer after its instant: median {} us, max {} us",
            latency_ns[latency_ns.len() / 2] / 1000,
            latency_ns[latency_ns.len() - 1] / 1000
        );
        // A SYNC after its instant: latched at its reception, later than the instant.
        let at = monotonic_ns() - 3_000_000;
        backend
            .sync(&SyncFrame {
                seq: 21,
                sample_at_mono_ns: at,
            })
            .unwrap();
        let (f, _) = answer_of(&mut backend, at);
        assert_eq!(f.sync_seq, 21);
        assert!(f.latched_mono_ns >= at + 3_000_000);
        // A SYNC replaced by a newer one before its instant: only the newer is answered.
        let at = monotonic_ns() + 20_000_000;
        for (seq, at) in [(22, at), (23, at + 1_000_000)] {
            backend
                .sync(&SyncFrame {
                    seq,
                    sample_at_mono_ns: at,
                })
                .unwrap();
        }
        let (f, _) = answer_of(&mut backend, at);
        assert_eq!((f.sync_seq, f.latched_mono_ns), (23, at + 1_000_000));
        // A repeated SYNC is refused by its sequence.
        backend
            .sync(&SyncFrame {
                seq: 23,
                sample_at_mono_ns: monotonic_ns() + 1_000_000,
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(backend.read_sync().unwrap(), None);
        stop.store(true, Ordering::Relaxed);
        let stats = h.join().unwrap();
        assert_eq!(stats.syncs_received, 23, "{stats:?}");
        assert_eq!(
            (stats.syncs_late, stats.syncs_superseded, stats.sync_answers),
            (1, 1, 22)
        );
        assert_eq!(stats.link.frames_duplicate, 1);
        assert!(stats.cycles > 100);
        eprintln!(
            "device: serve delay max {} us, late cycles {}",
            stats.sync_serve_delay_max_ns / 1000,
            stats.late_cycles
        );
    }
}
