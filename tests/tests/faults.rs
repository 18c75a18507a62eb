//! Dead and hung peers, across processes: the controller trips on stale samples, the plant's
//! watchdog stops it, trips latch, and a restarted peer joins again without manual clean-up.

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pair_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn plant(cfg: &Path, instance: &str) -> Child {
    Command::new(&binaries().plant_sim)
        .args(["run", "--json", "--instance", instance, "--config"])
        .arg(cfg)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// `controller run` (attached to a plant started separately).
fn controller(cfg: &Path, instance: &str, out: &Path, extra: &[&str]) -> Child {
    Command::new(&binaries().controller)
        .arg("run")
        .args(extra)
        .args(["--json", "--instance", instance, "--config"])
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn ctl(instance: &str, args: &[&str]) -> serde_json::Value {
    let o = Command::new(&binaries().controller)
        .args(["ctl", "--json", "--instance", instance])
        .args(args)
        .output()
        .unwrap();
    serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim())
        .unwrap_or(serde_json::Value::Null)
}

fn status(instance: &str) -> serde_json::Value {
    ctl(instance, &["status"])["result"].clone()
}

fn signal(child: &Child, sig: Signal) {
    kill(Pid::from_raw(child.id() as i32), sig).unwrap();
}

fn finish(child: Child) -> serde_json::Value {
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "{e}: {text:?}\nstderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// The trace: (phase, sample_seq, the inputs, cmd_flags) per row.
fn trace(run: &Path) -> Vec<(String, u64, Vec<f64>, u32)> {
    let text = std::fs::read_to_string(run.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (ph, seq, u1, u2, fl) = (
        col("phase"),
        col("sample_seq"),
        col("u1"),
        col("u2"),
        col("cmd_flags"),
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[ph].to_string(),
                f[seq].parse().unwrap(),
                vec![f[u1].parse().unwrap(), f[u2].parse().unwrap()],
                f[fl].parse().unwrap(),
            )
        })
        .collect()
}

/// The arm's set-point pair in real time, both sides under SCHED_FIFO where the test may set
/// it (as root; elsewhere the set-up reports it not applied and the pair runs anyway): the
/// default freshness limit (3 ticks) must trip on a dead peer, not on a busy test machine.
fn scenario(instance: &str, duration: &str) -> (PathBuf, PathBuf) {
    let dir = scratch_dir(instance);
    let text = arm_config_strict(REALTIME, duration, "")
        + "\n[plant.rt]\npriority = 60\n\n[controller.rt]\npriority = 60\n";
    let cfg = write(&dir, "pair.toml", &text);
    (cfg, dir.join("run"))
}

#[test]
fn kill_9_of_the_plant_trips_the_controller_and_a_restarted_plant_runs_again_after_arm() {
    let instance = unique_instance("kill-plant");
    let (cfg, run) = scenario(&instance, "2s");
    let mut p1 = plant(&cfg, &instance);
    let c = controller(&cfg, &instance, &run, &["--stay"]);
    pair_tests::wait_for("running", Duration::from_secs(20), || {
        let s = status(&instance);
        s["state"] == "running" && s["counters"]["ticks"].as_u64() > Some(20)
    });
    std::thread::sleep(Duration::from_millis(300));
    p1.kill().unwrap(); // SIGKILL
    let _ = p1.wait();
    let killed = Instant::now();
    pair_tests::wait_for("the trip", Duration::from_secs(5), || {
        status(&instance)["state"] == "tripped"
    });
    eprintln!(
        "kill -9 plant: tripped {:?} after the kill (as seen by status)",
        killed.elapsed()
    );
    // No plant: no valid samples, arm is refused (and the trip stays).
    let r = ctl(&instance, &["arm"]);
    assert_eq!(r["error"]["code"], "no_valid_samples", "{r}");
    assert_eq!(
        status(&instance)["trip_reason"],
        "no fresh sample for too many ticks"
    );
    // A new plant on the same instance, with no clean-up by hand.
    let p2 = plant(&cfg, &instance);
    pair_tests::wait_for("the new plant's samples", Duration::from_secs(20), || {
        status(&instance)["plant_time_s"].as_f64() < Some(0.5)
    });
    assert_eq!(status(&instance)["state"], "tripped", "latched until arm");
    assert_eq!(ctl(&instance, &["start"])["error"]["code"], "tripped");
    // Arm once the new plant's samples are valid for 3 ticks in a row (from its measured state).
    pair_tests::wait_for("arm accepted", Duration::from_secs(10), || {
        ctl(&instance, &["arm"])["ok"] == true
    });
    pair_tests::wait_for("at_start", Duration::from_secs(10), || {
        status(&instance)["at_start"] == true
    });
    assert_eq!(ctl(&instance, &["start"])["ok"], true);
    pair_tests::wait_for("the motion's end", Duration::from_secs(20), || {
        let s = status(&instance);
        assert_ne!(s["state"], "tripped", "tripped again: {s}");
        s["state"] == "holding"
    });
    assert_eq!(ctl(&instance, &["stop"])["ok"], true);
    let s = finish(c);
    signal(&p2, Signal::SIGTERM);
    let p = finish(p2);
    assert!(s["plant_restarts"].as_u64() >= Some(1), "{s}");
    assert_eq!(s["trips"], 1);
    assert!(
        p["commands_applied"].as_u64() > Some(100),
        "the new plant was driven: {p}"
    );

    let rows = trace(&run);
    // No non-finite input was ever commanded.
    assert!(rows.iter().all(|r| r.2.iter().all(|v| v.is_finite())));
    // The trip within 4 periods of the last fresh sample.
    let first_trip = rows.iter().position(|r| r.0 == "tripped").unwrap();
    let last_fresh = (1..first_trip)
        .rev()
        .find(|&i| rows[i].1 != rows[i - 1].1)
        .unwrap();
    let ticks = first_trip - last_fresh;
    eprintln!("kill -9 plant: tripped {ticks} ticks after the last fresh sample");
    assert!(ticks <= 4, "{ticks} ticks");
    assert_ne!(rows[first_trip].3 & 1, 0, "the trip command says TRIP");
    // After the re-arm the motion ran again.
    assert!(rows[first_trip..].iter().any(|r| r.0 == "run"));
}

#[test]
fn kill_9_of_the_controller_stops_the_plant_within_5_command_periods() {
    let instance = unique_instance("kill-ctrl");
    let (cfg, run) = scenario(&instance, "3s");
    let p = plant(&cfg, &instance);
    let mut c = controller(&cfg, &instance, &run, &[]);
    pair_tests::wait_for("running", Duration::from_secs(20), || {
        let s = status(&instance);
        s["state"] == "running" && s["counters"]["ticks"].as_u64() > Some(20)
    });
    std::thread::sleep(Duration::from_millis(200));
    c.kill().unwrap();
    let _ = c.wait();
    std::thread::sleep(Duration::from_millis(1500));
    // The controller's socket stays behind after a kill -9; a new daemon replaces it, and
    // while it is disarmed the tripped plant stays stopped.
    let c2 = controller(&cfg, &instance, &run.with_file_name("run2"), &["--wait"]);
    pair_tests::wait_for("the new daemon", Duration::from_secs(20), || {
        let s = status(&instance);
        s["state"] == "disarmed" && s["counters"]["ticks"].as_u64() > Some(10)
    });
    assert_eq!(ctl(&instance, &["stop"])["ok"], true);
    let _ = finish(c2);
    signal(&p, Signal::SIGTERM);
    let stats = finish(p);
    assert_eq!(stats["stops_category1"], 1, "{stats}");
    let silence = stats["watchdog_silence_ns"].as_u64().unwrap();
    let period = stats["watchdog_period_ns"].as_u64().unwrap();
    eprintln!(
        "kill -9 controller: controlled stop after {:.1} ms without a command ({:.2} periods of {} ms); final speed {}",
        silence as f64 * 1e-6,
        silence as f64 / period as f64,
        period / 1_000_000,
        stats["final_actuator_speed"]
    );
    // Five of the command's periods: the stop began at the plant's first look after them (its
    // look before saw at most five). How long after is the plant's scheduling: in the note.
    assert_eq!(period, 10_000_000);
    let previous = stats["watchdog_previous_look_ns"].as_u64().unwrap();
    assert!(previous <= 5 * period && silence > 5 * period, "{stats}");
    assert!(
        stats["final_actuator_speed"].as_f64().unwrap() < 0.01,
        "{stats}"
    );
}

#[test]
fn sigstop_of_the_plant_trips_the_controller_and_the_trip_stays_latched_after_sigcont() {
    let instance = unique_instance("stop-plant");
    let (cfg, run) = scenario(&instance, "3s");
    let p = plant(&cfg, &instance);
    let c = controller(&cfg, &instance, &run, &["--stay"]);
    pair_tests::wait_for("running", Duration::from_secs(20), || {
        let s = status(&instance);
        s["state"] == "running" && s["counters"]["ticks"].as_u64() > Some(20)
    });
    signal(&p, Signal::SIGSTOP);
    pair_tests::wait_for("the trip", Duration::from_secs(5), || {
        status(&instance)["state"] == "tripped"
    });
    signal(&p, Signal::SIGCONT);
    let t = status(&instance)["plant_time_s"].as_f64().unwrap();
    pair_tests::wait_for("samples again", Duration::from_secs(5), || {
        status(&instance)["plant_time_s"].as_f64() > Some(t + 0.1)
    });
    assert_eq!(
        status(&instance)["state"],
        "tripped",
        "latched after the resume"
    );
    assert_eq!(ctl(&instance, &["stop"])["ok"], true);
    let s = finish(c);
    assert_eq!(s["outcome"], "tripped", "{s}");
    signal(&p, Signal::SIGTERM);
    let stats = finish(p);
    // The controller's TRIP commands took the torque off at the plant (category 0).
    assert!(stats["stops_category0"].as_u64() >= Some(1), "{stats}");
    let _ = run;
}

#[test]
fn sigstop_of_the_controller_starts_the_plant_s_controlled_stop_which_stays_latched() {
    let instance = unique_instance("stop-ctrl");
    let (cfg, run) = scenario(&instance, "3s");
    let p = plant(&cfg, &instance);
    let c = controller(&cfg, &instance, &run, &["--stay"]);
    pair_tests::wait_for("running", Duration::from_secs(20), || {
        let s = status(&instance);
        s["state"] == "running" && s["counters"]["ticks"].as_u64() > Some(20)
    });
    signal(&c, Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(300));
    signal(&c, Signal::SIGCONT);
    std::thread::sleep(Duration::from_millis(300));
    // The resumed controller sees the plant's stop in the samples and trips too (latched on
    // both sides); its commands are ignored by the tripped plant until it re-arms.
    assert_eq!(status(&instance)["state"], "tripped");
    assert_eq!(ctl(&instance, &["stop"])["ok"], true);
    let s = finish(c);
    eprintln!(
        "SIGSTOP controller: resumed, {} ticks skipped while stopped; {}",
        s["skipped_ticks"], s["trip_reason"]
    );
    assert_eq!(s["outcome"], "tripped", "{s}");
    assert!(
        s["trip_reason"]
            .as_str()
            .unwrap_or("")
            .contains("plant stopped"),
        "{s}"
    );
    signal(&p, Signal::SIGTERM);
    let stats = finish(p);
    assert_eq!(stats["stops_category1"], 1, "{stats}");
    assert!(
        stats["commands_ignored_tripped"].as_u64() > Some(0),
        "{stats}"
    );
}

/// Wait until `f` holds, or give up after `timeout` (then the caller's assertion says why).
fn settle(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while !f() {
        if t0.elapsed() > timeout {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    true
}

/// Counts the survivor and the instance's domain must come back to.
fn resources(instance: &str, survivor: &Child) -> (usize, usize) {
    (domain_entries(instance).len(), open_fds(survivor.id()))
}

#[test]
fn a_hundred_plant_crashes_leave_nothing_behind_and_the_controller_s_descriptors_come_back() {
    let instance = unique_instance("cycles-plant");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(REALTIME, "2s", ""));
    let mut p = plant(&cfg, &instance);
    let c = controller(&cfg, &instance, &dir.join("run"), &["--stay"]);
    let restarts = || status(&instance)["counters"]["plant_restarts"].as_u64();
    pair_tests::wait_for("the pair", Duration::from_secs(30), || {
        let s = status(&instance);
        s["counters"]["ticks"].as_u64() > Some(0) && s["plant_time_s"].as_f64() > Some(0.05)
    });
    let start = resources(&instance, &c);
    eprintln!(
        "cycles: at the start {} domain entries, {} controller descriptors",
        start.0, start.1
    );
    let cycles = 100;
    for i in 0..cycles {
        p.kill().unwrap(); // SIGKILL
        let _ = p.wait();
        p = plant(&cfg, &instance);
        // The controller sees the new plant's samples (their sequence begins again).
        pair_tests::wait_for(
            &format!("plant {i}'s samples"),
            Duration::from_secs(30),
            || {
                if let Ok(Some(status)) = p.try_wait() {
                    let out = std::mem::replace(&mut p, plant(&cfg, &instance))
                        .wait_with_output()
                        .unwrap();
                    panic!(
                        "plant {i} exited ({status}): {}",
                        String::from_utf8_lossy(&out.stderr)
                    );
                }
                restarts() == Some(i + 1)
            },
        );
    }
    // The janitors (100 ms) remove the last dead plant's resources.
    let back = settle(Duration::from_secs(10), || {
        resources(&instance, &c) == start
    });
    let end = resources(&instance, &c);
    eprintln!(
        "cycles: after {cycles} kill -9 of the plant {} domain entries, {} controller descriptors",
        end.0, end.1
    );
    assert!(
        back,
        "after {cycles} plant crashes: {end:?} (entries, descriptors) vs {start:?} at the start: {:#?}",
        domain_entries(&instance)
    );
    assert_eq!(ctl(&instance, &["stop"])["ok"], true);
    let s = finish(c);
    assert_eq!(s["plant_restarts"], cycles, "{s}");
    signal(&p, Signal::SIGTERM);
    let _ = finish(p);
    assert!(
        settle(Duration::from_secs(5), || domain_entries(&instance)
            .is_empty()),
        "after a clean shutdown: {:#?}",
        domain_entries(&instance)
    );
}

#[test]
fn a_hundred_controller_crashes_leave_nothing_behind_and_the_plant_s_descriptors_come_back() {
    let instance = unique_instance("cycles-ctrl");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(REALTIME, "2s", ""));
    let p = plant(&cfg, &instance);
    let up = |instance: &str| {
        let s = status(instance);
        s["counters"]["ticks"].as_u64() > Some(2)
    };
    let mut c = controller(&cfg, &instance, &dir.join("run"), &["--wait"]);
    pair_tests::wait_for("the pair", Duration::from_secs(30), || up(&instance));
    let start = resources(&instance, &p);
    eprintln!(
        "cycles: at the start {} domain entries, {} plant descriptors",
        start.0, start.1
    );
    let cycles = 100;
    for i in 0..cycles {
        c.kill().unwrap(); // SIGKILL
        let _ = c.wait();
        c = controller(&cfg, &instance, &dir.join(format!("run{i}")), &["--wait"]);
        pair_tests::wait_for(&format!("controller {i}"), Duration::from_secs(30), || {
            up(&instance)
        });
    }
    let back = settle(Duration::from_secs(10), || {
        resources(&instance, &p) == start
    });
    let end = resources(&instance, &p);
    eprintln!(
        "cycles: after {cycles} kill -9 of the controller {} domain entries, {} plant descriptors",
        end.0, end.1
    );
    assert!(
        back,
        "after {cycles} controller crashes: {end:?} (entries, descriptors) vs {start:?} at the start: {:#?}",
        domain_entries(&instance)
    );
    assert_eq!(ctl(&instance, &["stop"])["ok"], true);
    let _ = finish(c);
    signal(&p, Signal::SIGTERM);
    let stats = finish(p);
    assert!(
        stats["controller_restarts"].as_u64() >= Some(cycles / 2),
        "the plant saw the controllers come back: {stats}"
    );
    assert!(
        settle(Duration::from_secs(5), || domain_entries(&instance)
            .is_empty()),
        "after a clean shutdown: {:#?}",
        domain_entries(&instance)
    );
}

#[test]
fn a_clean_shutdown_of_a_pair_leaves_nothing_in_dev_shm_or_the_iceoryx2_folder() {
    for (mode, name) in [(LOCKSTEP, "clean-lockstep"), (REALTIME, "clean-realtime")] {
        let instance = unique_instance(name);
        let dir = scratch_dir(&instance);
        let cfg = write(&dir, "pair.toml", &arm_config(mode, "300ms", ""));
        let out = launch(&cfg, &instance, &dir.join("run"));
        assert_ok(&out, "");
        let left = domain_entries(&instance);
        assert!(left.is_empty(), "{name}: left behind: {left:#?}");
        let socket_left = ["/run/user", "/tmp"]
            .iter()
            .any(|root| walkdir_contains(Path::new(root), &format!("{instance}.sock")));
        assert!(!socket_left, "{name}: the control socket is left behind");
    }
}

/// Whether a file of this name is in `dir` or its `robotctl*` subfolders.
fn walkdir_contains(dir: &Path, name: &str) -> bool {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return false;
    };
    rd.flatten().any(|e| {
        let n = e.file_name().to_string_lossy().to_string();
        n == name
            || (e.file_type().is_ok_and(|t| t.is_dir())
                && (n.starts_with("robotctl") || n.chars().all(|c| c.is_ascii_digit()))
                && walkdir_contains(&e.path(), name))
    })
}

#[test]
fn a_nan_injected_in_a_sample_trips_in_that_tick_and_no_non_finite_command_is_published() {
    let instance = unique_instance("nan-sample");
    let dir = scratch_dir(&instance);
    let text = arm_config(LOCKSTEP, "1s", "") + "\n[plant.inject]\nnan_output_at = \"500ms\"\n";
    let cfg = write(&dir, "pair.toml", &text);
    let run = dir.join("run");
    let p = plant(&cfg, &instance);
    let c = controller(&cfg, &instance, &run, &[]);
    let s = finish(c);
    signal(&p, Signal::SIGTERM);
    let stats = finish(p);
    assert_eq!(s["outcome"], "tripped", "{s}");
    assert_eq!(s["trips"], 1, "{s}");
    assert!(
        s["trip_reason"]
            .as_str()
            .unwrap_or("")
            .contains("non-finite value in a sample"),
        "{s}"
    );
    // The plant never received a non-finite command; it got the TRIP (zero torque).
    assert_eq!(stats["commands_rejected"], 0, "{stats}");
    assert_eq!(stats["stops_category0"], 1, "{stats}");

    let text = std::fs::read_to_string(run.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (ph, u1, u2, fl, t) = (
        col("phase"),
        col("u1"),
        col("u2"),
        col("cmd_flags"),
        col("plant_time_s"),
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let time = |i: usize| rows[i][t].parse::<f64>().unwrap();
    // The NaN sample is the first at or after 0.5 s of plant time (lock-step: the controller's
    // ticks are the plant's sampling instants); the trace shows a NaN sample's values as 0.
    let nan_row = (0..rows.len())
        .find(|&i| time(i) >= 0.5 - 1e-9)
        .expect("the run reached 0.5 s");
    let first_trip = rows.iter().position(|r| r[ph] == "tripped").unwrap();
    assert_eq!(first_trip, nan_row, "tripped in the tick of the NaN sample");
    let at = time(nan_row);
    assert_ne!(rows[first_trip][fl].parse::<u32>().unwrap() & 1, 0, "TRIP");
    for r in &rows {
        for c in [u1, u2] {
            let u: f64 = r[c].parse().unwrap();
            assert!(u.is_finite(), "a non-finite input in the trace: {r:?}");
        }
    }
    eprintln!(
        "NaN sample at plant time {at} s: tripped in its own tick (row {first_trip} of {})",
        rows.len()
    );
}
