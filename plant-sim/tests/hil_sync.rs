//! The sampling contract through the hardware path, across processes: the plant process
//! (`plant-sim run`, UDP backend) and the stub device it spawns, with this test as the
//! controller on the bus. The test gives a sampling grid (a `SYNC` command with the first
//! instant, then every command with the next); the plant sends each instant to the device in a
//! SYNC frame ahead, the device latches at the instant and answers, and the plant publishes
//! the answer stamped with the instant, flagged `ON_GRID`. Asserted in counts and exact
//! stamps; the latencies are printed, not asserted (a shared machine).

use bus::Port;
use bus::clock::monotonic_ns;
use msgs::{ActuatorCommand, MAX_INPUTS, command_flags, sample_flags};
use pair_tests::*;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The controller's period here, and the number of instants.
const PERIOD_NS: u64 = 20_000_000;
const TICKS: u64 = 50;

/// What the test-controller saw of a run.
struct Run {
    /// Instants whose sample came (on grid, stamped with the instant), and those without.
    on_grid: u64,
    missing: u64,
    /// Samples published without `ON_GRID` once the grid was given (substitutes apart).
    off_grid_after: u64,
    /// Substitutes for a lost answer (`SUBSTITUTE`, stamped when measured: after the instant
    /// before the lost one, before the next).
    substitutes: u64,
    /// Substitutes measured outside `(t_k - T, t_k + T)`: the plant's cycle frames stalled (a
    /// process of the three held up by the machine); such a run is not clean.
    stale_substitutes: u64,
    /// On-grid samples of an instant already sampled.
    repeated: u64,
    /// The plant's report.
    plant: serde_json::Value,
}

/// The shipped HIL plant with `inject` lines in `[plant.hardware.device.inject]`, this test as
/// its controller for [`TICKS`] instants.
fn run(name: &str, inject: &str) -> Run {
    let instance = unique_instance(name);
    // Dropped last (after the ports and the plant): nothing of the instance is left in
    // /dev/shm or /tmp/iceoryx2, also when an assertion fails midway.
    let _domain = bus::DomainGuard::new(&instance).unwrap();
    let dir = scratch_dir(&instance);
    let text = std::fs::read_to_string(workspace_root().join("configs/xy-tracker-hil.toml"))
        .expect("shipped HIL config");
    // The plant's part, with a tolerant command watchdog (this test is the controller).
    let plant_part = &text[..text.find("[controller]").unwrap()];
    let inject = if inject.is_empty() {
        String::new()
    } else {
        format!("\n[plant.hardware.device.inject]\n{inject}\n")
    };
    let cfg = write(
        &dir,
        "hil.toml",
        &format!("{plant_part}{inject}\n[plant.watchdog]\nperiods = 1000\n"),
    );
    let plant = Command::new(&binaries().plant_sim)
        .args(["run", "--json", "--instance", &instance, "--config"])
        .arg(&cfg)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let plant = pair_tests::Reaped::new(plant);

    let node = bus::node(&instance, "controller").unwrap();
    let samples = bus::sample_service(&node, &instance).unwrap();
    let commands = bus::command_service(&node, &instance).unwrap();
    let event = bus::event_service(&node, &instance, msgs::TOPIC_COMMAND_EVENT).unwrap();
    let subscriber = samples
        .subscriber_builder()
        .create()
        .map_err(bus::create_failed(Port::SampleSubscriber))
        .unwrap();
    let publisher = commands
        .publisher_builder()
        .create()
        .map_err(bus::create_failed(Port::CommandPublisher))
        .unwrap();
    let notifier = event
        .notifier_builder()
        .create()
        .map_err(bus::create_failed(Port::CommandNotifier))
        .unwrap();
    let send = |cmd: ActuatorCommand| {
        publisher.send_copy(cmd).unwrap();
        notifier.notify().unwrap();
    };

    // The plant is up (and its device answered) when its first sample comes: free-running,
    // not on a grid.
    let t0 = Instant::now();
    loop {
        if let Some(s) = subscriber.receive().unwrap() {
            assert_eq!(s.flags & sample_flags::ON_GRID, 0);
            assert_ne!(s.flags & sample_flags::FREE_RUNNING, 0);
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no sample from the plant"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut inputs = [0.0; MAX_INPUTS];
    inputs[..2].copy_from_slice(&[0.3, -0.2]);
    let first_ns = monotonic_ns() + 3 * PERIOD_NS;
    send(ActuatorCommand {
        seq: 0,
        stamp_mono_ns: monotonic_ns(),
        period_ns: PERIOD_NS,
        sample_at_mono_ns: first_ns,
        n_inputs: 2,
        flags: command_flags::SYNC,
        ..Default::default()
    });

    let (mut on_grid, mut missing, mut off_grid_after, mut repeated) = (0u64, 0u64, 0u64, 0u64);
    let (mut substitutes, mut stale_substitutes) = (0u64, 0u64);
    let mut last_stamp = 0;
    let mut latency_ns = Vec::new();
    for k in 0..TICKS {
        let t_k = first_ns + k * PERIOD_NS;
        // The sample of t_k, waited for up to 10 ms after it.
        let mut got = false;
        while monotonic_ns() < t_k + 10_000_000 && !got {
            while let Some(s) = subscriber.receive().unwrap() {
                if s.flags & sample_flags::SUBSTITUTE != 0 {
                    assert_eq!(s.flags & sample_flags::ON_GRID, 0);
                    // The newest measurement the plant had at the timeout: taken after the
                    // previous instant (the cycle frames come every 1 ms, a reading one cycle
                    // old, every 3rd frame dropped), before the next; unless the machine
                    // stalled the frames (asserted on clean runs, see `clean_run`).
                    let fresh =
                        s.stamp_mono_ns + PERIOD_NS > t_k && s.stamp_mono_ns < t_k + PERIOD_NS;
                    if !fresh {
                        eprintln!(
                            "{name}: a substitute measured at {} (t_k {t_k})",
                            s.stamp_mono_ns
                        );
                    }
                    stale_substitutes += u64::from(!fresh);
                    substitutes += 1;
                    continue;
                }
                if s.flags & sample_flags::ON_GRID == 0 {
                    off_grid_after += u64::from(s.stamp_mono_ns >= first_ns);
                    continue;
                }
                assert_eq!(s.flags & sample_flags::FREE_RUNNING, 0, "{s:?}");
                assert!(
                    (s.stamp_mono_ns - first_ns).is_multiple_of(PERIOD_NS),
                    "an on-grid sample off the grid: {}",
                    s.stamp_mono_ns
                );
                assert_eq!(s.flags & sample_flags::TRUE_STATE_VALID, 0);
                repeated += u64::from(s.stamp_mono_ns <= last_stamp);
                last_stamp = last_stamp.max(s.stamp_mono_ns);
                if s.stamp_mono_ns == t_k {
                    latency_ns.push(monotonic_ns() - t_k);
                    on_grid += 1;
                    got = true;
                }
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        missing += u64::from(!got);
        // The tick's command, with the next instant.
        send(ActuatorCommand {
            seq: k + 1,
            stamp_mono_ns: monotonic_ns(),
            period_ns: PERIOD_NS,
            sample_at_mono_ns: t_k + PERIOD_NS,
            k,
            inputs,
            n_inputs: 2,
            flags: if k == 0 { command_flags::RESET } else { 0 },
            ..Default::default()
        });
    }

    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(plant.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let out = plant.take().wait_with_output().unwrap();
    let p: serde_json::Value = serde_json::from_slice(out.stdout.trim_ascii())
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    let hw = &p["hardware"];
    latency_ns.sort_unstable();
    eprintln!(
        "{name}: on grid {on_grid}/{TICKS}, missing {missing}; the sample of t_k at the test \
         after t_k: median {} us, max {} us; the answer in the plant after t_k: mean {} us, \
         max {} us; the device served its latch up to {} us after t_k",
        latency_ns.get(latency_ns.len() / 2).copied().unwrap_or(0) / 1000,
        latency_ns.last().copied().unwrap_or(0) / 1000,
        hw["sync_answer_latency_mean_ns"].as_u64().unwrap_or(0) / 1000,
        hw["sync_answer_latency_max_ns"].as_u64().unwrap_or(0) / 1000,
        hw["device"]["sync_serve_delay_max_ns"]
            .as_u64()
            .unwrap_or(0)
            / 1000,
    );
    eprintln!("{name}: plant {hw}");
    Run {
        on_grid,
        missing,
        off_grid_after,
        substitutes,
        stale_substitutes,
        repeated,
        plant: p,
    }
}

fn n(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

/// [`run`] until a clean run, up to four times: on a shared machine a process of the three
/// (the test, the plant, the device) is now and then stalled for tens of milliseconds, which
/// costs instants; a run is clean when the plant had every answer within 8 ms of its instant
/// (this test waits 10 ms for each) and every substitute was measured within a period of its
/// instant (asserted: a clean run has no stale substitute), and, without injected faults
/// (`lossless`), the device answered all but three of the instants (a device stalled past its
/// cycles supersedes the syncs it missed: `sync_answers_missed`, seen on CI under load with
/// every answer it did give on time).
fn clean_run(name: &str, inject: &str) -> Run {
    let lossless = inject.is_empty();
    for attempt in 1..=4 {
        let r = run(&format!("{name}-{attempt}"), inject);
        let hw = &r.plant["hardware"];
        if n(&hw["sync_answer_latency_max_ns"]) < 8_000_000
            && r.stale_substitutes == 0
            && (!lossless || n(&hw["sync_answers_missed"]) <= 3)
        {
            return r;
        }
        eprintln!("{name}: attempt {attempt} stalled, run again");
    }
    panic!("{name}: no clean run in 4 attempts");
}

#[test]
fn each_sampling_instant_is_the_device_s_sync_answer_stamped_with_it_on_grid() {
    let r = clean_run("hil-sync", "");
    let hw = &r.plant["hardware"];
    assert!(r.substitutes <= r.missing, "{hw}");
    // A stalled process may cost an instant or two; the rest are on grid, exactly stamped.
    assert!(
        r.on_grid + 3 >= TICKS,
        "{} of {TICKS} on grid; plant {hw}",
        r.on_grid
    );
    assert_eq!((r.off_grid_after, r.repeated), (0, 0), "{hw}");
    assert!(n(&hw["syncs_sent"]) >= TICKS, "{hw}");
    assert!(n(&hw["sync_answers"]) + 3 >= TICKS, "{hw}");
    assert_eq!(n(&hw["sync_answers_off_grid"]), 0, "{hw}");
    let dev = &hw["device"];
    assert!(n(&dev["sync_answers"]) + 3 >= TICKS, "{dev}");
    assert_eq!(n(&dev["syncs_late"]), 0, "sent a period ahead: {dev}");
}

#[test]
fn a_lost_or_corrupted_answer_is_stood_in_for_by_the_newest_measurement_and_a_duplicate_is_refused()
{
    // Every n-th sensor frame, cycle frame or answer alike (about 20 cycle frames per instant:
    // the answers are hit now and then).
    let r = clean_run(
        "hil-sync-inject",
        "drop_every = 3\ncorrupt_every = 5\nduplicate_every = 7\ndelay_every = 11",
    );
    let hw = &r.plant["hardware"];
    let dev = &hw["device"];
    assert_eq!(r.on_grid + r.missing, TICKS);
    // An instant is sampled once, or not at all; no link-cycle sample in between, but a
    // substitute (the newest measurement, flagged) for each answer lost after its SYNC went
    // out, as the plant counted them.
    assert_eq!((r.off_grid_after, r.repeated), (0, 0), "{hw}");
    assert_eq!(r.substitutes, n(&hw["sync_substitutes"]), "{hw}");
    assert!(r.substitutes > 0 && r.substitutes <= r.missing, "{hw}");
    assert!(
        r.missing > 0 && r.on_grid > TICKS / 4,
        "{} on grid, {hw}",
        r.on_grid
    );
    // What the plant published is what it counted; every missing instant is counted missed
    // (the last one may still be awaited at the stop).
    assert_eq!(n(&hw["sync_answers"]), r.on_grid, "{hw}");
    let missed = n(&hw["sync_answers_missed"]);
    assert!(missed <= r.missing && missed + 1 >= r.missing, "{hw}");
    assert!(n(&hw["link"]["frames_duplicate"]) > 0, "{hw}");
    assert_eq!(n(&dev["syncs_late"]), 0, "{dev}");
}
