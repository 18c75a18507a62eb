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

#[test]
fn each_sampling_instant_is_the_device_s_sync_answer_stamped_with_it_on_grid() {
    let instance = unique_instance("hil-sync");
    let dir = scratch_dir(&instance);
    let text = std::fs::read_to_string(workspace_root().join("configs/xy-tracker-hil.toml"))
        .expect("shipped HIL config");
    // The plant's part, with a tolerant command watchdog (this test is the controller).
    let plant_part = &text[..text.find("[controller]").unwrap()];
    let cfg = write(
        &dir,
        "hil.toml",
        &format!("{plant_part}\n[plant.watchdog]\nperiods = 1000\n"),
    );
    let plant = Command::new(&binaries().plant_sim)
        .args(["run", "--json", "--instance", &instance, "--config"])
        .arg(&cfg)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();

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

    let (mut on_grid, mut missing, mut off_grid_after) = (0u64, 0u64, 0u64);
    let mut latency_ns = Vec::new();
    for k in 0..TICKS {
        let t_k = first_ns + k * PERIOD_NS;
        // The sample of t_k, waited for up to 10 ms after it.
        let mut got = false;
        while monotonic_ns() < t_k + 10_000_000 && !got {
            while let Some(s) = subscriber.receive().unwrap() {
                if s.flags & sample_flags::ON_GRID == 0 {
                    off_grid_after += u64::from(s.stamp_mono_ns >= first_ns);
                    continue;
                }
                assert!(
                    (s.stamp_mono_ns - first_ns).is_multiple_of(PERIOD_NS),
                    "an on-grid sample off the grid: {}",
                    s.stamp_mono_ns
                );
                assert_eq!(s.flags & sample_flags::TRUE_STATE_VALID, 0);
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
    let out = plant.wait_with_output().unwrap();
    let p: serde_json::Value = serde_json::from_slice(out.stdout.trim_ascii())
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    let hw = &p["hardware"];
    latency_ns.sort_unstable();
    eprintln!(
        "on grid {on_grid}/{TICKS}, missing {missing}; sample of t_k at the test after t_k: \
         median {} us, max {} us",
        latency_ns.get(latency_ns.len() / 2).copied().unwrap_or(0) / 1000,
        latency_ns.last().copied().unwrap_or(0) / 1000
    );
    eprintln!("plant: {hw}");
    // A stalled process may cost an instant or two; the rest are on grid, exactly stamped.
    assert!(
        on_grid + 3 >= TICKS,
        "{on_grid} of {TICKS} on grid; plant {hw}"
    );
    assert_eq!(
        off_grid_after, 0,
        "link-cycle samples published with a grid"
    );
    let n = |v: &serde_json::Value| v.as_u64().unwrap_or_else(|| panic!("{v}"));
    assert!(n(&hw["syncs_sent"]) >= TICKS, "{hw}");
    assert!(n(&hw["sync_answers"]) + 3 >= TICKS, "{hw}");
    assert_eq!(n(&hw["sync_answers_off_grid"]), 0, "{hw}");
    let dev = &hw["device"];
    assert!(n(&dev["sync_answers"]) + 3 >= TICKS, "{dev}");
    assert_eq!(n(&dev["syncs_late"]), 0, "sent a period ahead: {dev}");
}
