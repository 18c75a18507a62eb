//! Hardware in the loop, across processes: the unchanged controller, the plant process with the
//! UDP hardware backend, and the stub device it spawns, running the X-Y tracker in real time;
//! the loopback backend; injected frame faults reaching both watchdogs. Asserted in counts,
//! tracking errors and trips, never in wall-clock figures.

use pair_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// `configs/xy-tracker-hil.toml` with the table in the test's directory, the link and drive
/// watchdogs set, `inject` lines in `[plant.hardware.device.inject]`, and `faults` appended.
fn hil_text(link_timeout: u32, drive_watchdog: u32, inject: &str, faults: &str) -> String {
    let text = std::fs::read_to_string(workspace_root().join("configs/xy-tracker-hil.toml"))
        .expect("shipped HIL config");
    let mut out = String::new();
    for line in text.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        match key {
            "table" => out.push_str("table = \"table.rctl\"\n"),
            "link_timeout_cycles" => {
                out.push_str(&format!("link_timeout_cycles = {link_timeout}\n"))
            }
            "watchdog_cycles" => out.push_str(&format!("watchdog_cycles = {drive_watchdog}\n")),
            _ if line.trim() == "[controller]" => {
                if !inject.is_empty() {
                    out.push_str(&format!("[plant.hardware.device.inject]\n{inject}\n\n"));
                }
                out.push_str("[controller]\n");
            }
            _ => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    out + faults
}

/// The same scenario with the simulated plant: `[plant.hardware...]` left out.
fn sim_text(hil: &str) -> String {
    let (a, b) = (
        hil.find("[plant.hardware]").unwrap(),
        hil.find("[controller]").unwrap(),
    );
    format!("{}{}", &hil[..a], &hil[b..])
}

fn plant(cfg: &Path, instance: &str) -> Child {
    Command::new(&binaries().plant_sim)
        .args(["run", "--json", "--instance", instance, "--config"])
        .arg(cfg)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap()
}

fn json_of(out: std::process::Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "{e}: {text:?}\nstderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// A plant process and `controller run` on `cfg`; (controller summary, plant statistics).
fn pair(cfg: &Path, instance: &str, run: &Path) -> (serde_json::Value, serde_json::Value) {
    pair_then(cfg, instance, run, std::time::Duration::ZERO)
}

/// [`pair`], the plant (and its device) left running `linger` after the controller's exit.
fn pair_then(
    cfg: &Path,
    instance: &str,
    run: &Path,
    linger: std::time::Duration,
) -> (serde_json::Value, serde_json::Value) {
    let p = plant(cfg, instance);
    let c = Command::new(&binaries().controller)
        .args(["run", "--json", "--instance", instance, "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(run)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    std::thread::sleep(linger);
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(p.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let stats = json_of(p.wait_with_output().unwrap());
    (json_of(c), stats)
}

fn errors(s: &serde_json::Value, key: &str) -> Vec<f64> {
    s[key]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap().abs())
        .collect()
}

fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

/// The trace column `name` of every row (empty strings where the field is empty).
fn column(run: &Path, name: &str) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let i = header.iter().position(|h| *h == name).unwrap();
    lines
        .map(|l| l.split(',').nth(i).unwrap().to_string())
        .collect()
}

#[test]
fn the_tracker_through_backend_and_stub_device_tracks_within_a_small_factor_of_the_simulation() {
    let instance = unique_instance("hil-tracker");
    let dir = scratch_dir(&instance);
    // Tolerant watchdogs (a loaded machine stalls processes for 100+ ms), isolated frame
    // faults injected all along.
    let inject = "drop_every = 37\ncorrupt_every = 53\nduplicate_every = 71\ndelay_every = 97";
    let hil = hil_text(1000, 1000, inject, TOLERANT_FAULTS);
    let sim_cfg = write(&dir, "sim.toml", &sim_text(&hil));
    let hil_cfg = write(&dir, "hil.toml", &hil);

    // Both runs in real time on a shared machine: a stall of 100+ ms moves either run's
    // error; a pair of runs spoilt that way is run again, up to four times.
    let mut attempt = 0;
    let (sim, s, p) = loop {
        attempt += 1;
        let (sim, _) = pair(
            &sim_cfg,
            &format!("{instance}-sim{attempt}"),
            &dir.join("sim"),
        );
        let (s, p) = pair(&hil_cfg, &format!("{instance}-{attempt}"), &dir.join("hil"));
        for r in [&sim, &s] {
            assert_eq!(r["outcome"], "completed", "{r}");
            assert_eq!(r["ticks"], 21);
            assert_eq!(r["trips"], 0, "{r}");
        }
        let (sim_max, hil_max) = (
            errors(&sim, "tracking_error_max"),
            errors(&s, "tracking_error_max"),
        );
        let (sim_fin, hil_fin) = (
            errors(&sim, "tracking_error_final"),
            errors(&s, "tracking_error_final"),
        );
        eprintln!(
            "attempt {attempt}: tracking error max   sim {sim_max:.5?}\n                   hil {hil_max:.5?}"
        );
        eprintln!(
            "attempt {attempt}: tracking error final sim {sim_fin:.5?}\n                   hil {hil_fin:.5?}"
        );
        eprintln!(
            "attempt {attempt}: skipped ticks sim {} hil {}, sample age max us sim {} hil {}",
            sim["skipped_ticks"],
            s["skipped_ticks"],
            sim["sample_age_us"]["max"],
            s["sample_age_us"]["max"]
        );
        // A run is clean when no tick was skipped and no sample was older than 20 ms (a
        // process of the pair or the device stalled otherwise): only clean runs are compared.
        let clean = [&sim, &s]
            .iter()
            .all(|r| r["skipped_ticks"] == 0 && r["sample_age_us"]["max"].as_f64().unwrap() < 20e3);
        if !clean {
            assert!(attempt < 4, "no clean pair of runs in 4 attempts");
            continue;
        }
        // Positions: the hardware path adds a few ms of transport and sensor delay and the
        // counts' quantization: within a factor 2 of the simulation's error (+ 2 mm).
        for i in 0..2 {
            assert!(
                hil_max[i] <= 2.0 * sim_max[i] + 2e-3 && hil_fin[i] <= 2.0 * sim_fin[i] + 2e-3,
                "axis {i}: HIL max {} final {} vs simulated max {} final {}",
                hil_max[i],
                hil_fin[i],
                sim_max[i],
                sim_fin[i]
            );
        }
        break (sim, s, p);
    };
    let _ = (&sim, &s);

    // No true state from a hardware plant; the simulation has one.
    assert!(
        column(&dir.join("hil"), "true1")
            .iter()
            .all(|v| v.is_empty())
    );
    assert!(
        column(&dir.join("sim"), "true1")
            .iter()
            .all(|v| !v.is_empty())
    );

    let hw = &p["hardware"];
    let (link, dev) = (&hw["link"], &hw["device"]);
    eprintln!("backend: {hw}");
    assert_eq!(hw["backend"], "udp");
    assert_eq!(u(&hw["link_faults"]), 0, "{hw}");
    assert_eq!(u(&hw["drive_faults"]), 0, "{hw}");
    assert_eq!(u(&hw["samples_tripped"]), 0, "{hw}");
    assert!(u(&link["frames_received"]) > 1000, "{link}");
    // Every injected fault is seen by the backend (a couple may be in flight at the stop).
    for (seen, injected) in [
        ("frames_corrupted", "injected_corrupted"),
        ("frames_duplicate", "injected_duplicated"),
        ("frames_late", "injected_delayed"),
    ] {
        let (a, b) = (u(&link[seen]), u(&dev[injected]));
        assert!(b > 10, "{injected}: {b}");
        assert!(a <= b && a + 3 >= b, "{seen} {a} vs {injected} {b}");
    }
    // Dropped, corrupted and delayed frames are gaps in the sequence when they happen.
    let gaps = u(&dev["injected_dropped"]) + u(&dev["injected_corrupted"]);
    assert!(u(&link["frames_lost"]) >= gaps - 3, "{link} {dev}");
    assert_eq!(u(&link["frames_wrong_length"]), 0);
    // The device took the backend's frames and its drive never stopped by itself.
    assert!(u(&dev["link"]["frames_received"]) > 1000, "{dev}");
    assert_eq!(u(&dev["watchdog_stops"]), 0, "{dev}");
    assert_eq!(u(&dev["link"]["frames_corrupted"]), 0, "{dev}");
}

/// Processes whose command line holds `needle`.
fn processes_with(needle: &str) -> usize {
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| std::fs::read(e.ok()?.path().join("cmdline")).ok())
        .filter(|c| String::from_utf8_lossy(c).contains(needle))
        .count()
}

#[test]
fn launch_runs_the_hil_scenario_and_the_plant_reaps_its_device() {
    let instance = unique_instance("hil-launch");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "hil.toml", &hil_text(1000, 1000, "", TOLERANT_FAULTS));
    let s = launch_ok(&cfg, &instance, &dir.join("run"), &[], "launch failed");
    assert_eq!(s["outcome"], "completed", "{s}");
    assert_eq!(s["ticks"], 21);
    // Positions (the velocities' errors are those of the reference's steps between ticks).
    let (max, fin) = (
        errors(&s, "tracking_error_max"),
        errors(&s, "tracking_error_final"),
    );
    assert!(max[0] < 0.1 && max[1] < 0.1, "{s}");
    assert!(fin[0] < 0.01 && fin[1] < 0.01, "{s}");
    // The device was the plant's child: gone with it.
    let needle = format!("device\0--config\0{}", cfg.display());
    assert_eq!(
        processes_with(&needle),
        0,
        "a stub device outlived its plant"
    );
}

#[test]
fn the_loopback_backend_mirrors_the_commands_into_the_measurements() {
    let instance = unique_instance("hil-loopback");
    let dir = scratch_dir(&instance);
    let text = std::fs::read_to_string(workspace_root().join("configs/xy-hil-loopback.toml"))
        .unwrap()
        + TOLERANT_FAULTS;
    let cfg = write(&dir, "loopback.toml", &text);
    let run = dir.join("run");
    let s = launch_ok(&cfg, &instance, &run, &[], "");
    assert_eq!(s["outcome"], "completed", "{s}");
    let x: Vec<Vec<f64>> = ["x1", "x2", "x3", "x4"]
        .iter()
        .map(|c| column(&run, c).iter().map(|v| v.parse().unwrap()).collect())
        .collect();
    let n = x[0].len();
    assert!(n > 50);
    // Once the first command is applied, the measurements are the set-points (sensor i reads
    // actuator i mod 2), to one DAC count through the offset and sign of the sensors.
    let dac = 1.0 / 3276.7;
    for (i, want) in [1.5, -2.0, 1.5, -2.0].iter().enumerate() {
        let last = x[i][n - 1];
        assert!((last - want).abs() <= dac, "x{}: {last} vs {want}", i + 1);
    }
    assert!(column(&run, "true1").iter().all(|v| v.is_empty()));
}

/// One blackout of the link during the motion; (summary, plant statistics).
fn blackout(kind: &str) -> (serde_json::Value, serde_json::Value, PathBuf) {
    let instance = unique_instance(&format!("hil-blackout-{kind}"));
    let dir = scratch_dir(&instance);
    // 300 ms without frames from 400 ms into the motion; both watchdogs at 50 cycles (50 ms).
    // The controller trips when its samples report the drive's stop; its following-error limit
    // (0.15 m: well after the watchdogs' 50 ms, the reference runs on at up to 1 m/s) is the
    // fallback.
    let faults = "
[controller.faults]
stale_ticks = 1000
max_sample_age = \"10s\"
following_error = [0.15, 0.15, 1000.0, 1000.0]

[plant.watchdog]
periods = 1000
";
    let inject =
        format!("blackout_after_cycles = 400\nblackout_cycles = 300\nblackout = \"{kind}\"");
    let cfg = write(&dir, "hil.toml", &hil_text(50, 50, &inject, faults));
    // The controller stops at its trip; the drive is given the time to finish its stop.
    let linger = std::time::Duration::from_millis(800);
    let (s, p) = pair_then(&cfg, &instance, &dir.join("run"), linger);
    eprintln!(
        "blackout {kind}: summary trip {}, plant {}",
        s["trip_reason"], p["hardware"]
    );
    (s, p, dir)
}

#[test]
fn lost_frames_stop_the_drive_by_its_watchdog_and_latch_a_backend_fault_that_trips_the_controller()
{
    // The device hears nothing: its drive watchdog stops the axes (category 1) and reports the
    // fault; the backend latches it.
    let (s, p, _) = blackout("rx");
    let (hw, dev) = (&p["hardware"], &p["hardware"]["device"]);
    assert!(u(&dev["blackout_cycles"]) > 0, "{dev}");
    assert_eq!(u(&dev["watchdog_stops"]), 1, "{dev}");
    assert_eq!(u(&dev["drive"]["stops_category1"]), 1, "{dev}");
    assert!(
        dev["drive"]["final_actuator_speed"].as_f64().unwrap() < 0.01,
        "{dev}"
    );
    assert!(u(&hw["drive_faults"]) >= 1, "{hw}");
    assert!(u(&hw["samples_tripped"]) > 0, "{hw}");
    assert!(u(&hw["samples_stopping"]) > 0, "{hw}");
    assert_eq!(s["outcome"], "tripped", "{s}");
    // It sees the drive's stop in the samples (TRIPPED/STOPPING after its reset), before the
    // following error grows to its limit.
    assert!(
        s["trip_reason"]
            .to_string()
            .contains("plant stopped on its own"),
        "{s}"
    );

    // The backend hears nothing: after 50 steps it latches a link fault (samples stop, then
    // come back flagged), and its quick stop stops the drive.
    let (s, p, _) = blackout("tx");
    let (hw, dev) = (&p["hardware"], &p["hardware"]["device"]);
    assert!(u(&hw["link_faults"]) >= 1, "{hw}");
    assert!(u(&hw["longest_silence_cycles"]) > 50, "{hw}");
    assert!(u(&hw["samples_tripped"]) > 0, "{hw}");
    // The quick stop reaches the drive, unless the controller's trip (zero current at once,
    // category 0) came first.
    if u(&p["stops_category0"]) == 0 {
        assert_eq!(u(&dev["quick_stops"]), 1, "{dev}");
        assert!(
            dev["drive"]["final_actuator_speed"].as_f64().unwrap() < 0.01,
            "{dev}"
        );
    }
    assert_eq!(s["outcome"], "tripped", "{s}");

    // Both ways: both watchdogs.
    let (s, p, _) = blackout("both");
    let (hw, dev) = (&p["hardware"], &p["hardware"]["device"]);
    assert!(u(&hw["link_faults"]) >= 1, "{hw}");
    assert_eq!(u(&dev["watchdog_stops"]), 1, "{dev}");
    assert!(u(&hw["drive_faults"]) >= 1, "{hw}");
    assert!(
        dev["drive"]["final_actuator_speed"].as_f64().unwrap() < 0.01,
        "{dev}"
    );
    assert_eq!(s["outcome"], "tripped", "{s}");
}

#[test]
fn a_device_started_by_hand_serves_a_plant_with_spawn_false() {
    let instance = unique_instance("hil-by-hand");
    let dir = scratch_dir(&instance);
    // A free port for the device (released just before the device binds it).
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let text = hil_text(1000, 1000, "", TOLERANT_FAULTS).replace(
        "spawn = true",
        &format!("spawn = false\naddress = \"127.0.0.1:{port}\""),
    );
    let cfg = write(&dir, "hil.toml", &text);
    let device = Command::new(&binaries().plant_sim)
        .args(["device", "--config"])
        .arg(&cfg)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let (s, p) = pair(&cfg, &instance, &dir.join("run"));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(device.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let d = json_of(device.wait_with_output().unwrap());
    assert_eq!(s["outcome"], "completed", "{s}");
    let hw = &p["hardware"];
    assert!(hw["device"].is_null(), "not the plant's child: {hw}");
    assert!(u(&hw["link"]["frames_received"]) > 1000, "{hw}");
    assert!(u(&d["link"]["frames_received"]) > 1000, "{d}");
    assert_eq!(u(&d["watchdog_stops"]), 0, "{d}");
    let max = errors(&s, "tracking_error_max");
    assert!(max[0] < 0.1 && max[1] < 0.1, "{s}");
}
