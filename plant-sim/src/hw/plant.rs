//! The real-time plant loop over a hardware backend: the same bus, the same command handling
//! (duplicates, `TRIP`, `RESET`, the command watchdog) as the simulated plant, but the outputs
//! come from the drive's sensor frames through the calibration, and the inputs go out as
//! actuator frames. No true state: the samples leave `TRUE_STATE_VALID` cleared.
//!
//! The loop itself is the plant's real-time step loop ([`crate::step_loop::realtime`]); this
//! module is its source. Each plant step: take the newest sensor frame, check the link
//! (no fresh frame for `link_timeout_cycles` steps latches a fault: `TRIPPED | STOPPING`, quick
//! stop requested), send the actuator frame, publish the sample. A command is applied when it
//! arrives and its set-points go out at once. The drive's own faults (its watchdog) come in the
//! status word and latch here too; a `RESET` command clears both and sends a fault reset.
//!
//! The controller's sampling instants (once its commands give them): each instant goes to the
//! drive in a SYNC frame as soon as it is known (`Source::schedule`, a period ahead); the
//! drive latches its sensors at the instant on its own clock and answers at once; the answer
//! (matched by the SYNC's sequence, latched exactly at the instant) is published as the
//! instant's sample, stamped with it (`ON_GRID`), when the socket becomes readable
//! (`Source::readable`; the loopback answers at once, in `Source::sample`). With a grid the
//! link cycle's frames still feed the link check and the drive's status but are not published:
//! the samples are the instants'. An instant without an answer has no sample (counted).

use crate::drive::{Fault, PlantState, PlantStats};
use crate::error::PlantError;
use crate::hw::frame::{ActuatorFrame, SensorFrame, SyncFrame, control, status};
use crate::hw::loopback::Loopback;
use crate::hw::udp::UdpBackend;
use crate::hw::{HardwareBackend, HwError, HwStats, io};
use crate::step_loop::{self, Arrival, GridStep, SampleAt, Source};
use bus::clock::monotonic_ns;
use msgs::{ActuatorCommand, MAX_INPUTS, MAX_OUTPUTS, PlantSample, sample_flags};
use plant_model::calibration::Calibration;
use plant_model::config::{PlantConfig, PlantMode};
use plant_model::hardware::{BackendConfig, HardwareConfig};
use plant_model::model::Model;
use std::net::SocketAddr;
use std::os::fd::BorrowedFd;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long the plant waits for the device's first sensor frame.
pub const FIRST_FRAME_TIMEOUT: Duration = Duration::from_secs(10);

/// The stub device as the plant's child: stopped (SIGTERM, then SIGKILL) and reaped on exit.
pub struct DeviceChild {
    child: Option<Child>,
}

impl DeviceChild {
    /// Start `plant-sim device` (this executable) on `config`, sending to `backend`.
    pub fn spawn(config: &Path, backend: SocketAddr) -> Result<Self, HwError> {
        let exe = std::env::current_exe().map_err(io("the plant's own executable"))?;
        let child = Command::new(exe)
            .arg("device")
            .arg("--config")
            .arg(config)
            .arg("--backend")
            .arg(backend.to_string())
            .arg("--parent-pid")
            .arg(std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .map_err(io("spawn the stub device"))?;
        tracing::info!(pid = child.id(), %backend, "stub device started");
        Ok(Self { child: Some(child) })
    }

    /// `Some(status)` if the device has exited.
    fn exited(&mut self) -> Option<String> {
        let c = self.child.as_mut()?;
        match c.try_wait() {
            Ok(Some(s)) => Some(s.to_string()),
            _ => None,
        }
    }

    /// Stop the device and return its report (the JSON it prints on exit).
    pub fn stop(mut self) -> Option<serde_json::Value> {
        let mut c = self.child.take()?;
        let pid = nix::unistd::Pid::from_raw(c.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let t0 = Instant::now();
        while matches!(c.try_wait(), Ok(None)) {
            if t0.elapsed() > Duration::from_secs(3) {
                let _ = c.kill();
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let out = c.wait_with_output().ok()?;
        serde_json::from_slice(out.stdout.trim_ascii()).ok()
    }
}

impl Drop for DeviceChild {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Plant steps (the backend's cycles) after its instant by which a SYNC's answer has come: a
/// drive latches at the instant and answers in its next cycle (the stub device at once, its
/// answer 0.3-0.5 ms after the instant on this machine, a few ms under load; an injected delay
/// holds a frame back one cycle). Later, the answer counts as lost and the newest streamed
/// measurement stands in for it (`sample_flags::SUBSTITUTE`).
pub const SYNC_ANSWER_TIMEOUT_CYCLES: u64 = 3;

/// The link as the loop tracks it.
#[derive(Default)]
struct Link {
    /// The newest sensor frame.
    last: SensorFrame,
    /// Plant step of the newest fresh frame.
    last_fresh_step: u64,
    /// A latched link fault (cleared by `RESET`), and the step it was detected at.
    fault: bool,
    fault_step: u64,
    /// A fault reset is on its way to the drive: its `FAULT` status is ignored until a frame
    /// that answers a frame sent from `reset_seq` on.
    reset_pending: bool,
    reset_seq: u64,
    /// The set-points in the last frame sent, in counts, and whether the calibration's limit
    /// or the DAC's range clipped one.
    sent: [i32; MAX_INPUTS],
    clipped: bool,
    seq: u64,
    hw: HwStats,
    /// The SYNC of the next sampling instant, sent ahead, its instant not yet come.
    next_sync: Option<PendingSync>,
    /// The SYNC of the instant that has come, its answer awaited.
    awaited_sync: Option<PendingSync>,
    /// The last SYNC's sequence.
    sync_seq: u64,
    /// The sum of the SYNC answers' latencies (for the mean), ns.
    sync_latency_sum_ns: u64,
}

/// A SYNC sent, and the sampling instant it latches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PendingSync {
    seq: u64,
    at: SampleAt,
}

/// Run the hardware plant until `stop`.
pub fn run<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    cfg: &PlantConfig,
    hw: &HardwareConfig,
    instance: &str,
    stop: &AtomicBool,
) -> Result<PlantStats, PlantError> {
    let PlantMode::Realtime { step } = cfg.mode else {
        return Err(HwError::NotRealtime.into());
    };
    let rt_setup = bus::rtsetup::apply(&cfg.rt);
    bus::rtsetup::log(&rt_setup, "the plant", &cfg.rt);
    bus::rtsetup::required(&rt_setup, &cfg.rt).map_err(PlantError::RtRefused)?;
    let st = PlantState::<NX, NU, NY>::new(model, cfg)?;
    let (mut backend, mut device, name): (Box<dyn HardwareBackend>, Option<DeviceChild>, _) =
        match &hw.backend {
            BackendConfig::Loopback => (
                Box::new(Loopback::new(hw.calibration.clone())),
                None,
                "loopback",
            ),
            BackendConfig::Udp { local, device } => {
                let b = UdpBackend::bind(*local, device.address)?;
                let child = if device.spawn {
                    Some(DeviceChild::spawn(&hw.config_file, b.local_addr()?)?)
                } else {
                    None
                };
                (Box::new(b), child, "udp")
            }
        };
    let r = serve(
        model,
        st,
        step,
        &mut *backend,
        device.as_mut(),
        hw,
        instance,
        stop,
    );
    let report = device.and_then(DeviceChild::stop);
    let (mut stats, mut link_hw) = r?;
    link_hw.backend = name.into();
    link_hw.link = backend.link();
    link_hw.device = report;
    stats.hardware = Some(link_hw);
    Ok(stats)
}

#[allow(clippy::too_many_arguments)]
fn serve<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    mut st: PlantState<NX, NU, NY>,
    step: Duration,
    backend: &mut dyn HardwareBackend,
    mut device: Option<&mut DeviceChild>,
    hw: &HardwareConfig,
    instance: &str,
    stop: &AtomicBool,
) -> Result<(PlantStats, HwStats), PlantError> {
    let cal = &hw.calibration;
    let mut link = Link::default();
    // The device first: no sample before the first sensor frame (the state is unknown).
    let t0 = Instant::now();
    let first = loop {
        if stop.load(Ordering::Relaxed) {
            return Ok((st.stats, link.hw));
        }
        send(&mut st, &mut link, backend, cal)?;
        if let Some(f) = backend.read()? {
            break f;
        }
        if let Some(status) = device.as_mut().and_then(|d| d.exited()) {
            return Err(HwError::DeviceExited(status).into());
        }
        if t0.elapsed() > FIRST_FRAME_TIMEOUT {
            return Err(HwError::NoDevice {
                waited_ms: FIRST_FRAME_TIMEOUT.as_millis() as u64,
                detail: format!("{:?}", hw.backend),
            }
            .into());
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    link.last = first;

    let mut source = Hardware {
        model,
        st,
        link,
        backend,
        cal,
        timeout_cycles: hw.link_timeout_cycles,
        step_ns: u64::try_from(step.as_nanos()).unwrap_or(u64::MAX).max(1),
    };
    step_loop::realtime(&mut source, step, instance, stop)?;
    let Hardware {
        mut st, mut link, ..
    } = source;
    st.stats.plant_time_ns = st.t_ns;
    link.hw.sync_answer_latency_mean_ns = link.sync_latency_sum_ns / link.hw.sync_answers.max(1);
    Ok((st.stats, link.hw))
}

/// The hardware backend as the real-time loop's source: the drive state, the link, and the
/// calibration between them.
struct Hardware<'a, M, const NX: usize, const NU: usize, const NY: usize> {
    model: &'a M,
    st: PlantState<NX, NU, NY>,
    link: Link,
    backend: &'a mut dyn HardwareBackend,
    cal: &'a Calibration,
    timeout_cycles: u32,
    /// The backend's cycle (the plant's step), ns.
    step_ns: u64,
}

impl<M: Model<NX, NU, NY>, const NX: usize, const NU: usize, const NY: usize> Source
    for Hardware<'_, M, NX, NU, NY>
{
    const READY: &'static str = "hardware plant ready";
    const STEPS_WITH_GRID: bool = true;

    fn first_sample(&mut self, mono_ns: u64) -> PlantSample {
        sample(&mut self.st, &mut self.link, self.cal, mono_ns)
    }

    /// Take the newest sensor frame (and check the link), send the actuator frame, and give the
    /// sample of a fresh frame.
    fn step(
        &mut self,
        at: GridStep,
        free_running: bool,
    ) -> Result<Option<PlantSample>, PlantError> {
        self.st.stats.missed_steps += at.missed;
        self.st.t_ns = at.plant_ns;
        let fresh = receive(
            &mut self.st,
            &mut self.link,
            self.backend,
            self.model,
            at.k,
            self.timeout_cycles,
        )?;
        send(&mut self.st, &mut self.link, self.backend, self.cal)?;
        // A sample is a measurement: none while the link is silent (the controller's
        // freshness check sees it as a plant that stopped talking). Once the controller gave
        // its grid, the samples are its instants' (the SYNC answers).
        if free_running {
            return Ok(fresh.then(|| sample(&mut self.st, &mut self.link, self.cal, at.mono_ns)));
        }
        // An answer that has not come within SYNC_ANSWER_TIMEOUT_CYCLES steps of its instant
        // is lost (dropped or corrupted on the link): the newest streamed measurement stands
        // in for it, stamped when the drive took it, so that the controller's tick does not
        // wait out its whole sample wait and then use the previous instant's sample.
        let link = &mut self.link;
        let Some(p) = link.awaited_sync else {
            return Ok(None);
        };
        if at.mono_ns < p.at.mono_ns + SYNC_ANSWER_TIMEOUT_CYCLES * self.step_ns
            || link.last.latched_mono_ns == 0
            || link.fault
        {
            return Ok(None);
        }
        link.awaited_sync = None;
        link.hw.sync_answers_missed += 1;
        link.hw.sync_substitutes += 1;
        let stamp = link.last.latched_mono_ns;
        let mut s = sample(&mut self.st, &mut self.link, self.cal, stamp);
        s.flags |= msgs::sample_flags::SUBSTITUTE;
        Ok(Some(s))
    }

    /// Apply the command; its set-points go out at once.
    fn command(&mut self, cmd: &ActuatorCommand, at: Arrival) -> Result<(), PlantError> {
        command(&mut self.st, &mut self.link, self.model, cmd, at.mono_ns);
        send(&mut self.st, &mut self.link, self.backend, self.cal)?;
        Ok(())
    }

    /// As in the simulated plant (its stop goes out with the next step's frame).
    fn watchdog(&mut self, now_ns: u64) {
        self.st.watchdog(self.model, now_ns);
    }

    /// The instant has come: its SYNC's answer, if it is in already (the loopback answers at
    /// once); otherwise it is awaited ([`Self::readable`]).
    fn sample(&mut self, at: SampleAt) -> Result<Option<PlantSample>, PlantError> {
        let link = &mut self.link;
        if link.awaited_sync.take().is_some() {
            // The previous instant's answer never came.
            link.hw.sync_answers_missed += 1;
        }
        match link.next_sync.take() {
            Some(p) if p.at.mono_ns == at.mono_ns => link.awaited_sync = Some(p),
            // No SYNC went out for it: the instant was past when it was known (a late
            // command), or the grid changed after the SYNC.
            _ => {
                link.hw.sync_answers_missed += 1;
                return Ok(None);
            }
        }
        self.answer()
    }

    /// Send the instant's SYNC, ahead.
    fn schedule(&mut self, next: SampleAt) -> Result<(), PlantError> {
        let link = &mut self.link;
        link.sync_seq += 1;
        link.next_sync = Some(PendingSync {
            seq: link.sync_seq,
            at: next,
        });
        link.hw.syncs_sent += 1;
        self.backend.sync(&SyncFrame {
            seq: link.sync_seq,
            sample_at_mono_ns: next.mono_ns,
        })?;
        Ok(())
    }

    fn fd(&self) -> Option<BorrowedFd<'_>> {
        self.backend.fd()
    }

    /// The socket is readable: the awaited instant's sample, if its answer came.
    fn readable(&mut self) -> Result<Option<PlantSample>, PlantError> {
        self.answer()
    }

    fn missed_samples(&mut self, n: u64) {
        self.st.stats.missed_samples = n;
    }
}

impl<M: Model<NX, NU, NY>, const NX: usize, const NU: usize, const NY: usize>
    Hardware<'_, M, NX, NU, NY>
{
    /// Take the newest SYNC answer: the sample of the awaited instant if it answers its SYNC
    /// and was latched exactly at it (stamped with it); an answer latched later (the SYNC
    /// reached the drive after its instant) is refused and counted, and one of an older SYNC
    /// is dropped.
    fn answer(&mut self) -> Result<Option<PlantSample>, PlantError> {
        let Some(f) = self.backend.read_sync()? else {
            return Ok(None);
        };
        let link = &mut self.link;
        let Some(p) = link.awaited_sync.filter(|p| p.seq == f.sync_seq) else {
            return Ok(None);
        };
        link.awaited_sync = None;
        if f.latched_mono_ns != p.at.mono_ns {
            link.hw.sync_answers_off_grid += 1;
            return Ok(None);
        }
        let latency_ns = monotonic_ns().saturating_sub(p.at.mono_ns);
        link.hw.sync_answers += 1;
        link.hw.sync_answer_latency_max_ns = link.hw.sync_answer_latency_max_ns.max(latency_ns);
        link.sync_latency_sum_ns += latency_ns;
        let mut s = sample_of(&mut self.st, link, self.cal, &f, p.at.mono_ns);
        s.plant_time_ns = p.at.plant_ns;
        Ok(Some(s))
    }
}

/// Apply a command from the controller; a `RESET` clears the link fault too and starts the
/// drive's fault reset (sent from the next frame on, until the drive answers one of them).
fn command<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    st: &mut PlantState<NX, NU, NY>,
    link: &mut Link,
    model: &M,
    cmd: &ActuatorCommand,
    applied_ns: u64,
) {
    let had_fault = st.fault.is_some() || link.fault || link.last.status & status::FAULT != 0;
    st.apply(model, cmd, applied_ns);
    if cmd.flags & msgs::command_flags::RESET != 0 && had_fault && st.fault.is_none() {
        link.fault = false;
        link.reset_pending = true;
        link.reset_seq = link.seq + 1;
    }
}

/// Take the newest sensor frame and check the link and the drive's status; `true` with a
/// fresh frame.
fn receive<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    st: &mut PlantState<NX, NU, NY>,
    link: &mut Link,
    backend: &mut dyn HardwareBackend,
    model: &M,
    step: u64,
    timeout_cycles: u32,
) -> Result<bool, HwError> {
    if let Some(f) = backend.read()? {
        let was_fault = link.last.status & status::FAULT != 0;
        link.last = f;
        link.last_fresh_step = step;
        if link.reset_pending && f.ack_seq >= link.reset_seq {
            link.reset_pending = false;
        }
        let fault = f.status & status::FAULT != 0 && !link.reset_pending;
        if fault && !was_fault {
            link.hw.drive_faults += 1;
            tracing::warn!("hardware plant: the drive reports a fault");
        }
        if fault && st.fault.is_none() {
            // The drive stopped by itself (its watchdog): latched here too.
            st.fault = Some(Fault::ControlledStop {
                direction: [0.0; NU],
                stopped: [false; NU],
            });
        }
        return Ok(true);
    }
    let silence = step.saturating_sub(link.last_fresh_step);
    link.hw.longest_silence_cycles = link.hw.longest_silence_cycles.max(silence);
    if silence > u64::from(timeout_cycles) && !link.fault {
        link.fault = true;
        link.fault_step = step;
        link.hw.link_faults += 1;
        tracing::warn!(silence, "hardware plant: no sensor frame: link fault");
        if st.fault.is_none() {
            st.controlled_stop(model);
        }
    }
    Ok(false)
}

/// Send the actuator frame of the plant's state: the set-points, or the safe action.
fn send<const NX: usize, const NU: usize, const NY: usize>(
    st: &mut PlantState<NX, NU, NY>,
    link: &mut Link,
    backend: &mut dyn HardwareBackend,
    cal: &Calibration,
) -> Result<(), HwError> {
    link.seq += 1;
    let mut f = ActuatorFrame {
        seq: link.seq,
        n_channels: NU as u8,
        ..Default::default()
    };
    f.control = match st.fault {
        None if st.brake => 0,
        None => control::ENABLE,
        // Category 0: torque off at once (zero current, power stage on, no brake).
        Some(Fault::ZeroTorque) => control::ENABLE,
        Some(Fault::ControlledStop { .. }) => control::ENABLE | control::QUICK_STOP,
    };
    if link.reset_pending {
        f.control |= control::FAULT_RESET;
    }
    link.clipped = false;
    if f.control & control::ENABLE != 0 && st.fault.is_none() {
        link.clipped = cal.encode_inputs(st.u.as_slice(), &mut f.counts);
        link.hw.setpoints_clipped += u64::from(link.clipped);
    } else {
        for (i, a) in cal.actuators.iter().enumerate() {
            f.counts[i] = a.offset_counts;
        }
    }
    link.sent = f.counts;
    backend.write(&f)
}

/// The sample of the newest sensor frame.
fn sample<const NX: usize, const NU: usize, const NY: usize>(
    st: &mut PlantState<NX, NU, NY>,
    link: &mut Link,
    cal: &Calibration,
    stamp_mono_ns: u64,
) -> PlantSample {
    let f = link.last;
    sample_of(st, link, cal, &f, stamp_mono_ns)
}

/// The sample of sensor frame `frame`.
fn sample_of<const NX: usize, const NU: usize, const NY: usize>(
    st: &mut PlantState<NX, NU, NY>,
    link: &mut Link,
    cal: &Calibration,
    frame: &SensorFrame,
    stamp_mono_ns: u64,
) -> PlantSample {
    let mut y = [0.0; MAX_OUTPUTS];
    cal.decode_outputs(&frame.counts, &mut y);
    let mut s = PlantSample {
        seq: st.seq,
        plant_time_ns: st.t_ns,
        stamp_mono_ns,
        n_outputs: NY as u32,
        n_states: 0,
        n_inputs: NU as u32,
        flags: 0,
        ..Default::default()
    };
    s.outputs[..NY].copy_from_slice(&y[..NY]);
    for (i, a) in cal.actuators.iter().enumerate() {
        s.applied_inputs[i] = a.to_si(link.sent[i]);
    }
    if let Some((seq, stamp)) = st.last_cmd {
        s.last_cmd_seq = seq;
        s.last_cmd_applied_mono_ns = stamp;
        s.flags |= sample_flags::COMMAND_APPLIED;
    }
    if st.saturated || link.clipped {
        s.flags |= sample_flags::SATURATED;
    }
    let drive = frame.status;
    if drive & status::BRAKE != 0 {
        s.flags |= sample_flags::DRIVE_DISABLED;
    }
    if st.fault.is_some() || (drive & status::FAULT != 0 && !link.reset_pending) {
        s.flags |= sample_flags::TRIPPED;
    }
    // Stopping: the drive says so, or the link is down (the drive's own watchdog stops it).
    if drive & status::STOPPING != 0 || (link.fault && link.last_fresh_step < link.fault_step) {
        s.flags |= sample_flags::STOPPING;
    }
    link.hw.samples_tripped += u64::from(s.flags & sample_flags::TRIPPED != 0);
    link.hw.samples_stopping += u64::from(s.flags & sample_flags::STOPPING != 0);
    st.seq += 1;
    st.stats.samples += 1;
    s
}

#[cfg(test)]
mod tests {
    /// An X-Y table over UDP (as in `plant_model::hardware`'s tests).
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

    use super::*;
    use crate::hw::LinkStats;
    use std::sync::{Arc, Mutex};

    /// A [`Script`] the test keeps a hand on while the source drives it.
    struct Shared(Arc<Mutex<Script>>);

    impl HardwareBackend for Shared {
        fn write(&mut self, frame: &ActuatorFrame) -> Result<(), HwError> {
            self.0.lock().unwrap().write(frame)
        }
        fn read(&mut self) -> Result<Option<SensorFrame>, HwError> {
            self.0.lock().unwrap().read()
        }
        fn link(&self) -> LinkStats {
            LinkStats::default()
        }
        fn sync(&mut self, frame: &SyncFrame) -> Result<(), HwError> {
            self.0.lock().unwrap().sync(frame)
        }
        fn read_sync(&mut self) -> Result<Option<SensorFrame>, HwError> {
            self.0.lock().unwrap().read_sync()
        }
    }
    use msgs::command_flags;
    use plant_model::xy_table::{XyParams, XyTable};
    use std::collections::VecDeque;

    /// A backend that hands out scripted sensor frames (and SYNC answers) and keeps what was
    /// sent.
    #[derive(Default)]
    struct Script {
        frames: VecDeque<Option<SensorFrame>>,
        answers: VecDeque<SensorFrame>,
        sent: Vec<ActuatorFrame>,
        syncs: Vec<SyncFrame>,
    }

    impl HardwareBackend for Script {
        fn write(&mut self, frame: &ActuatorFrame) -> Result<(), HwError> {
            self.sent.push(*frame);
            Ok(())
        }
        fn read(&mut self) -> Result<Option<SensorFrame>, HwError> {
            Ok(self.frames.pop_front().flatten())
        }
        fn link(&self) -> LinkStats {
            LinkStats::default()
        }
        fn sync(&mut self, frame: &SyncFrame) -> Result<(), HwError> {
            self.syncs.push(*frame);
            Ok(())
        }
        fn read_sync(&mut self) -> Result<Option<SensorFrame>, HwError> {
            Ok(self.answers.pop_front())
        }
    }

    fn setup() -> (XyTable, PlantState<4, 2, 4>, HardwareConfig, Link, Script) {
        let cfg = plant_model::config::parse_plant(Path::new("hw.toml"), XY_UDP).unwrap();
        let m = XyTable::new(XyParams::TABLE);
        let st = PlantState::new(&m, &cfg).unwrap();
        (
            m,
            st,
            cfg.hardware.unwrap(),
            Link::default(),
            Script::default(),
        )
    }

    fn frame(seq: u64, ack: u64, word: u16) -> SensorFrame {
        let mut f = SensorFrame {
            seq,
            ack_seq: ack,
            status: word,
            n_channels: 4,
            ..Default::default()
        };
        // 0.25 m on X; the Y encoder counts the other way (sign -1): -0.1 m reads +10000.
        f.counts[..4].copy_from_slice(&[25_000, 10_000, 5_000, 0]);
        f
    }

    fn cmd(seq: u64, u: [f64; 2], flags: u32) -> ActuatorCommand {
        let mut inputs = [0.0; MAX_INPUTS];
        inputs[..2].copy_from_slice(&u);
        ActuatorCommand {
            seq,
            stamp_mono_ns: 1000 + seq,
            period_ns: 10_000_000,
            inputs,
            n_inputs: 2,
            flags,
            ..Default::default()
        }
    }

    #[test]
    fn missing_sensor_frames_latch_a_link_fault_until_a_reset_that_the_drive_answers() {
        let (m, mut st, hw, mut link, mut b) = setup();
        let cal = &hw.calibration;
        let timeout = hw.link_timeout_cycles as u64; // 30
        command(
            &mut st,
            &mut link,
            &m,
            &cmd(0, [1.0, -2.0], command_flags::RESET),
            1,
        );
        for step in 1..=5 {
            b.frames
                .push_back(Some(frame(step, link.seq, status::ENABLED)));
            assert!(receive(&mut st, &mut link, &mut b, &m, step, 30).unwrap());
            send(&mut st, &mut link, &mut b, cal).unwrap();
        }
        let f = b.sent.last().unwrap();
        assert_eq!(f.control, control::ENABLE);
        assert_eq!(&f.counts[..2], &[3277, -6553], "1 A and -2 A in DAC counts");
        let s = sample(&mut st, &mut link, cal, 0);
        assert_eq!(s.flags & sample_flags::TRUE_STATE_VALID, 0, "no true state");
        assert_eq!(s.n_states, 0);
        assert_eq!(&s.outputs[..4], &[0.25, -0.1, 0.5, 0.0]);
        assert_eq!(
            s.flags & (sample_flags::TRIPPED | sample_flags::STOPPING),
            0
        );
        // Silence: tolerated for `timeout` steps, then latched.
        for step in 6..=5 + timeout {
            assert!(!receive(&mut st, &mut link, &mut b, &m, step, 30).unwrap());
        }
        assert!(!link.fault && st.fault.is_none());
        receive(&mut st, &mut link, &mut b, &m, 6 + timeout, 30).unwrap();
        assert!(link.fault);
        assert_eq!(link.hw.link_faults, 1);
        send(&mut st, &mut link, &mut b, cal).unwrap();
        let f = b.sent.last().unwrap();
        assert_eq!(f.control, control::ENABLE | control::QUICK_STOP);
        assert_eq!(&f.counts[..2], &[0, 0]);
        let s = sample(&mut st, &mut link, cal, 0);
        assert_eq!(
            s.flags & (sample_flags::TRIPPED | sample_flags::STOPPING),
            sample_flags::TRIPPED | sample_flags::STOPPING
        );
        // The link is back; the drive has stopped (its watchdog) and reports its fault.
        b.frames
            .push_back(Some(frame(40, 5, status::FAULT | status::BRAKE)));
        receive(&mut st, &mut link, &mut b, &m, 40, 30).unwrap();
        assert_eq!(link.hw.drive_faults, 1);
        let s = sample(&mut st, &mut link, cal, 0);
        assert_ne!(s.flags & sample_flags::TRIPPED, 0, "latched");
        assert_eq!(s.flags & sample_flags::STOPPING, 0, "at rest, braked");
        assert_ne!(s.flags & sample_flags::DRIVE_DISABLED, 0);
        // Latched: a plain command is ignored, a RESET command starts the fault reset.
        command(&mut st, &mut link, &m, &cmd(1, [1.0, 1.0], 0), 2);
        assert_eq!(st.stats.commands_ignored_tripped, 1);
        command(
            &mut st,
            &mut link,
            &m,
            &cmd(2, [1.0, 1.0], command_flags::RESET),
            3,
        );
        assert!(link.reset_pending && !link.fault && st.fault.is_none());
        send(&mut st, &mut link, &mut b, cal).unwrap();
        let f = *b.sent.last().unwrap();
        assert_eq!(f.control, control::ENABLE | control::FAULT_RESET);
        assert_eq!(&f.counts[..2], &[3277, 3277]);
        // A frame from before the reset still says FAULT: not latched again.
        b.frames
            .push_back(Some(frame(41, f.seq - 1, status::FAULT | status::BRAKE)));
        receive(&mut st, &mut link, &mut b, &m, 41, 30).unwrap();
        assert!(st.fault.is_none() && link.reset_pending);
        assert_eq!(
            sample(&mut st, &mut link, cal, 0).flags & sample_flags::TRIPPED,
            0
        );
        // The drive answered: the reset is done, the set-points flow.
        b.frames.push_back(Some(frame(42, f.seq, status::ENABLED)));
        receive(&mut st, &mut link, &mut b, &m, 42, 30).unwrap();
        assert!(!link.reset_pending);
        send(&mut st, &mut link, &mut b, cal).unwrap();
        assert_eq!(b.sent.last().unwrap().control, control::ENABLE);
    }

    #[test]
    fn a_fault_in_the_drive_s_status_latches_and_trips_the_samples() {
        let (m, mut st, hw, mut link, mut b) = setup();
        let cal = &hw.calibration;
        command(
            &mut st,
            &mut link,
            &m,
            &cmd(0, [11.0, 0.0], command_flags::RESET),
            1,
        );
        b.frames.push_back(Some(frame(1, 0, status::ENABLED)));
        receive(&mut st, &mut link, &mut b, &m, 1, 30).unwrap();
        send(&mut st, &mut link, &mut b, cal).unwrap();
        // 11 A is clipped to the model's (and the calibration's) 10 A.
        assert_eq!(b.sent.last().unwrap().counts[0], 32767);
        let s = sample(&mut st, &mut link, cal, 0);
        assert_ne!(s.flags & sample_flags::SATURATED, 0);
        assert!((s.applied_inputs[0] - 10.0).abs() < 1e-3);
        b.frames.push_back(Some(frame(
            2,
            1,
            status::ENABLED | status::STOPPING | status::FAULT,
        )));
        receive(&mut st, &mut link, &mut b, &m, 2, 30).unwrap();
        assert_eq!(link.hw.drive_faults, 1);
        assert!(matches!(st.fault, Some(Fault::ControlledStop { .. })));
        let s = sample(&mut st, &mut link, cal, 0);
        assert_eq!(
            s.flags & (sample_flags::TRIPPED | sample_flags::STOPPING),
            sample_flags::TRIPPED | sample_flags::STOPPING
        );
        send(&mut st, &mut link, &mut b, cal).unwrap();
        assert_ne!(b.sent.last().unwrap().control & control::QUICK_STOP, 0);
        // A TRIP from the controller (it saw the stop in the samples) does not cut the
        // controlled stop short: the quick stop goes on, the command is counted as ignored.
        command(
            &mut st,
            &mut link,
            &m,
            &cmd(1, [0.0, 0.0], command_flags::TRIP),
            2,
        );
        send(&mut st, &mut link, &mut b, cal).unwrap();
        let f = b.sent.last().unwrap();
        assert_eq!(
            (f.control, f.counts[0]),
            (control::ENABLE | control::QUICK_STOP, 0)
        );
        assert!(matches!(st.fault, Some(Fault::ControlledStop { .. })));
        assert_eq!(st.stats.commands_ignored_tripped, 1);
    }

    /// The answer to SYNC `seq`, latched at `at_ns`: 0.3 m on X.
    fn answer(seq: u64, sync_seq: u64, at_ns: u64) -> SensorFrame {
        let mut f = frame(seq, 0, status::ENABLED | status::SYNC_ANSWER);
        f.counts[0] = 30_000;
        f.sync_seq = sync_seq;
        f.latched_mono_ns = at_ns;
        f
    }

    #[test]
    fn the_sync_of_each_instant_goes_ahead_and_its_answer_is_the_instant_s_sample() {
        let (m, st, hw, link, b) = setup();
        let script = Arc::new(Mutex::new(b));
        let mut shared = Shared(script.clone());
        let mut src = Hardware {
            model: &m,
            st,
            link,
            backend: &mut shared,
            cal: &hw.calibration,
            timeout_cycles: 30,
            step_ns: 1_000_000,
        };
        let at = |k: u64| SampleAt {
            plant_ns: k * 100_000_000,
            mono_ns: 7_000_000_000 + k * 100_000_000,
        };
        // The instant's SYNC goes out as soon as it is known.
        src.schedule(at(1)).unwrap();
        assert_eq!(src.link.hw.syncs_sent, 1);
        assert_eq!(
            script.lock().unwrap().syncs[0],
            SyncFrame {
                seq: 1,
                sample_at_mono_ns: at(1).mono_ns
            }
        );
        // The instant comes before the answer: nothing yet; the answer completes it.
        assert_eq!(src.sample(at(1)).unwrap(), None);
        script
            .lock()
            .unwrap()
            .answers
            .push_back(answer(1, 1, at(1).mono_ns));
        let s = src.readable().unwrap().expect("the instant's sample");
        assert_eq!(
            (s.stamp_mono_ns, s.plant_time_ns),
            (at(1).mono_ns, at(1).plant_ns)
        );
        assert_eq!(s.outputs[0], 0.3);
        assert_eq!(s.flags & sample_flags::TRUE_STATE_VALID, 0);
        assert_eq!(src.readable().unwrap(), None, "answered once");
        // The loopback's way: answered by the time the instant comes.
        src.schedule(at(2)).unwrap();
        script
            .lock()
            .unwrap()
            .answers
            .push_back(answer(2, 2, at(2).mono_ns));
        assert!(src.sample(at(2)).unwrap().is_some());
        // An answer latched after its instant (the SYNC reached the drive late): refused.
        src.schedule(at(3)).unwrap();
        assert_eq!(src.sample(at(3)).unwrap(), None);
        script
            .lock()
            .unwrap()
            .answers
            .push_back(answer(3, 3, at(3).mono_ns + 40_000));
        assert_eq!(src.readable().unwrap(), None);
        // An answer of an older SYNC is not this instant's.
        src.schedule(at(4)).unwrap();
        assert_eq!(src.sample(at(4)).unwrap(), None);
        script
            .lock()
            .unwrap()
            .answers
            .push_back(answer(4, 3, at(3).mono_ns));
        assert_eq!(src.readable().unwrap(), None);
        // Its answer lost: missed when the next instant comes; an instant without its SYNC
        // (the grid moved) is missed too.
        src.schedule(at(5)).unwrap();
        assert_eq!(src.sample(at(6)).unwrap(), None);
        let h = &src.link.hw;
        assert_eq!(
            (
                h.syncs_sent,
                h.sync_answers,
                h.sync_answers_off_grid,
                h.sync_answers_missed
            ),
            (5, 2, 1, 2)
        );
        // The link cycle's frames are published only while free-running.
        let step = |k| GridStep {
            k,
            missed: 0,
            plant_ns: k * 1_000_000,
            mono_ns: 7_000_000_000 + k * 1_000_000,
        };
        script
            .lock()
            .unwrap()
            .frames
            .push_back(Some(frame(10, 0, status::ENABLED)));
        assert_eq!(src.step(step(1), false).unwrap(), None);
        script
            .lock()
            .unwrap()
            .frames
            .push_back(Some(frame(11, 0, status::ENABLED)));
        let s = src.step(step(2), true).unwrap().expect("free-running");
        assert_eq!(s.flags & sample_flags::ON_GRID, 0);
        assert_eq!(src.link.last.seq, 11);
    }

    #[test]
    fn a_lost_answer_is_stood_in_for_by_the_newest_measurement_after_the_timeout() {
        let (m, st, hw, link, b) = setup();
        let script = Arc::new(Mutex::new(b));
        let mut shared = Shared(script.clone());
        let mut src = Hardware {
            model: &m,
            st,
            link,
            backend: &mut shared,
            cal: &hw.calibration,
            timeout_cycles: 30,
            step_ns: 1_000_000,
        };
        let t0 = 7_000_000_000;
        let at = SampleAt {
            plant_ns: 100_000_000,
            mono_ns: t0 + 100_000_000,
        };
        let step = |k: u64| GridStep {
            k,
            missed: 0,
            plant_ns: 100_000_000 + k * 1_000_000,
            mono_ns: at.mono_ns + k * 1_000_000,
        };
        // The streamed frame the drive sends every cycle, taken 0.5 ms after the instant.
        let streamed = |seq: u64| {
            let mut f = frame(seq, 0, status::ENABLED);
            f.counts[0] = 20_000;
            f.latched_mono_ns = at.mono_ns + 500_000;
            f
        };
        src.schedule(at).unwrap();
        assert_eq!(src.sample(at).unwrap(), None);
        // Within the timeout: the answer is still awaited.
        for k in 1..SYNC_ANSWER_TIMEOUT_CYCLES {
            script.lock().unwrap().frames.push_back(Some(streamed(k)));
            assert_eq!(src.step(step(k), false).unwrap(), None, "step {k}");
        }
        // At the timeout: the newest measurement, stamped when it was taken, flagged.
        let k = SYNC_ANSWER_TIMEOUT_CYCLES;
        script.lock().unwrap().frames.push_back(Some(streamed(k)));
        let s = src.step(step(k), false).unwrap().expect("the substitute");
        assert_eq!(s.stamp_mono_ns, at.mono_ns + 500_000);
        assert_eq!(s.outputs[0], 0.2);
        assert_ne!(s.flags & sample_flags::SUBSTITUTE, 0);
        assert_eq!(s.flags & sample_flags::ON_GRID, 0);
        assert_eq!(
            (
                src.link.hw.sync_answers_missed,
                src.link.hw.sync_substitutes
            ),
            (1, 1)
        );
        // Once: the next steps give nothing, nor does the answer if it comes after all.
        assert_eq!(src.step(step(k + 1), false).unwrap(), None);
        script
            .lock()
            .unwrap()
            .answers
            .push_back(answer(9, 1, at.mono_ns));
        assert_eq!(src.readable().unwrap(), None);
        assert_eq!(src.link.hw.sync_answers, 0);
    }

    #[test]
    fn the_loopback_answers_the_instant_s_sync_when_it_comes() {
        let (m, st, hw, link, _) = setup();
        let mut lb = Loopback::new(hw.calibration.clone());
        let mut src = Hardware {
            model: &m,
            st,
            link,
            backend: &mut lb,
            cal: &hw.calibration,
            timeout_cycles: 30,
            step_ns: 1_000_000,
        };
        command(
            &mut src.st,
            &mut src.link,
            &m,
            &cmd(0, [1.5, -2.0], command_flags::RESET),
            1,
        );
        send(&mut src.st, &mut src.link, src.backend, src.cal).unwrap();
        let at = SampleAt {
            plant_ns: 5_000_000,
            mono_ns: 9_005_000_000,
        };
        src.schedule(at).unwrap();
        let s = src.sample(at).unwrap().expect("answered at once");
        assert_eq!(
            (s.stamp_mono_ns, s.plant_time_ns),
            (at.mono_ns, at.plant_ns)
        );
        // Sensor 0 reads actuator 0 back: 1.5 A (to a DAC count), as a position.
        assert!((s.outputs[0] - 1.5).abs() < 1e-3, "{}", s.outputs[0]);
        assert_eq!(src.link.hw.sync_answers, 1);
        assert_eq!(src.readable().unwrap(), None);
    }
}
