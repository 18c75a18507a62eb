//! Cross-process tests: a controller process and a plant process on the iceoryx2 bus.
//! No wall-clock figure is asserted; only outcomes, counts and tracking errors.

use pair_tests::*;
use std::process::Command;
use std::time::Duration;

#[test]
fn lockstep_pair_drives_the_arm_from_a_displaced_state_to_the_set_point() {
    let instance = unique_instance("lockstep-setpoint");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "3s", ""));
    let s = launch_ok(&cfg, &instance, &dir.join("run"), &[], "launch failed");
    assert_eq!(s["schema"], "robotctl.summary.v1");
    assert_eq!(s["outcome"], "completed");
    assert_eq!(s["mode"], "lockstep");
    assert_eq!(s["ticks"], 301, "3 s at 10 ms is ticks k = 0..=300");
    // Started 0.2 rad and 0.4 rad away; after 3 s within 1e-4 rad and 1e-3 rad/s.
    let max0 = s["tracking_error_max"][0].as_f64().unwrap();
    assert!(
        (max0 - 0.2).abs() < 1e-12,
        "initial error of joint 1 is 0.2 rad, got {max0}"
    );
    let fin = s["tracking_error_final"].as_array().unwrap();
    for (i, e) in fin.iter().enumerate() {
        let e = e.as_f64().unwrap().abs();
        let tol = if i < 2 { 1e-4 } else { 1e-3 };
        assert!(e < tol, "final error of state {i} is {e}");
    }
    assert!(f64_at(&s, "plant_time_final_s") >= 3.0);
    assert_eq!(s["missed_deadlines"], 0);
    assert_eq!(s["stale_ticks"], 0, "lock-step answers every request");
    assert!(
        s["wake_latency_us"].is_null() && s["period_error_us"].is_null(),
        "no deadlines in lock-step"
    );
    assert!(s["compute_time_us"]["count"].as_u64().unwrap() == 301);
    assert!(f64_at(&s, "real_time_factor").is_finite());
    // The run directory holds the summary, the trace and the config.
    let run = dir.join("run");
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(written, s);
    let trace = std::fs::read_to_string(run.join("trace.csv")).unwrap();
    assert_eq!(trace.lines().count(), 1 + 301);
    assert!(trace.starts_with("k,phase,plant_time_s,sample_seq,x1,x2,x3,x4,xref1"));
    assert!(run.join("config.toml").exists());
}

#[test]
fn two_lockstep_runs_give_identical_traces() {
    let mut traces = Vec::new();
    for _ in 0..2 {
        let instance = unique_instance("lockstep-determinism");
        let dir = scratch_dir(&instance);
        let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "1s", ""));
        let out = launch(&cfg, &instance, &dir.join("run"));
        assert_ok(&out, "");
        traces.push(std::fs::read(dir.join("run/trace.csv")).unwrap());
    }
    assert!(traces[0].len() > 1000);
    assert!(
        traces[0] == traces[1],
        "lock-step traces differ between two runs"
    );
}

#[test]
fn lockstep_pair_approaches_the_initial_reference_before_the_motion() {
    let instance = unique_instance("lockstep-approach");
    let dir = scratch_dir(&instance);
    let approach = "[controller.approach]\ntolerance = 0.001\nsettle_ticks = 3\ntimeout = \"5s\"";
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "500ms", approach));
    let s = launch_ok(&cfg, &instance, &dir.join("run"), &[], "");
    assert_eq!(s["outcome"], "completed");
    let approach_ticks = s["approach_ticks"].as_u64().unwrap();
    assert!(approach_ticks > 3, "approach took {approach_ticks} ticks");
    // The motion starts at the reference's initial state: the error never exceeds the tolerance
    // by much during the (constant) motion.
    assert!(f64_at(&s, "tracking_error_max_abs_max") < 2e-3, "{s}");
}

#[test]
fn approach_that_cannot_arrive_times_out_with_a_failure_status() {
    let instance = unique_instance("lockstep-approach-timeout");
    let dir = scratch_dir(&instance);
    let approach = "[controller.approach]\ntolerance = 1e-9\ntimeout = \"200ms\"";
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "500ms", approach));
    let out = launch(&cfg, &instance, &dir.join("run"));
    assert_eq!(out.status.code(), Some(1));
    let s = json_stdout(&out);
    assert_eq!(s["outcome"], "approach_timed_out");
    assert_eq!(s["ticks"], 0);
}

#[test]
fn realtime_pair_at_100_hz_for_two_seconds_converges() {
    let instance = unique_instance("realtime-setpoint");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(REALTIME, "2s", ""));
    let s = launch_ok(&cfg, &instance, &dir.join("run"), &[], "launch failed");
    assert_eq!(s["outcome"], "completed");
    assert_eq!(s["mode"], "realtime");
    // Every scheduled tick k = 0..=200 either ran or was skipped by a missed deadline.
    let ticks = s["ticks"].as_u64().unwrap();
    let skipped = s["skipped_ticks"].as_u64().unwrap();
    assert_eq!(ticks + skipped, 201, "{s}");
    assert!(s["missed_deadlines"].as_u64().unwrap() >= skipped);
    let fin = f64_at(&s, "tracking_error_final_abs_max");
    assert!(fin < 5e-3, "final error {fin} after 2 s");
    assert!(s["latency_sample_to_applied_us"]["count"].as_u64().unwrap() > 100);
    assert!(s["wake_latency_us"]["count"].as_u64().unwrap() > 100);
    for key in [
        "period_error_us",
        "command_latency_us",
        "sample_age_us",
        "compute_time_us",
    ] {
        assert!(s[key]["count"].as_u64().unwrap() > 100, "{key}: {s}");
        assert!(s[key]["p50"].as_f64().unwrap() <= s[key]["p99"].as_f64().unwrap());
    }
    assert!(f64_at(&s, "real_time_factor") > 0.0);
}

#[test]
fn an_unknown_config_field_is_refused_with_its_name_and_nothing_starts() {
    let instance = unique_instance("bad-config");
    let dir = scratch_dir(&instance);
    let text = arm_config(LOCKSTEP, "1s", "").replace("u_max =", "gain_margin = 3\nu_max =");
    let cfg = write(&dir, "pair.toml", &text);
    let out = launch(&cfg, &instance, &dir.join("run"));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("gain_margin"),
        "stderr does not name the field: {err}"
    );
    assert!(
        err.contains("pair.toml"),
        "stderr does not name the file: {err}"
    );
    assert!(out.stdout.is_empty());
    assert!(
        !dir.join("run").exists(),
        "a run directory was written for a refused config"
    );

    // The plant process refuses it too, on its own.
    let text =
        arm_config(LOCKSTEP, "1s", "").replace("substeps = 10", "substeps = 10\nsub_steps = 4");
    let cfg = write(&dir, "plant.toml", &text);
    let out = Command::new(&binaries().plant_sim)
        .args(["run", "--instance", &instance, "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("sub_steps"));
}

#[test]
fn controller_without_a_plant_gives_up_with_a_clear_error() {
    let instance = unique_instance("no-plant");
    let dir = scratch_dir(&instance);
    let cfg = write(
        &dir,
        "pair.toml",
        &arm_config(REALTIME, "1s", "bus_timeout = \"300ms\""),
    );
    let out = Command::new(&binaries().controller)
        .args(["run", "--instance", &instance, "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("is it running?") && err.contains(&instance),
        "{err}"
    );
}

#[test]
fn sigterm_stops_both_processes_cleanly_and_still_prints_the_summary() {
    let instance = unique_instance("sigterm");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(REALTIME, "60s", ""));
    let b = binaries();
    let child = Command::new(&b.controller)
        .args(["launch", "--json", "--instance", &instance, "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--plant-bin")
        .arg(&b.plant_sim)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Let it come up (no timing is asserted: the run is 60 s long, any stop is early).
    std::thread::sleep(Duration::from_millis(1500));
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(128 + 15),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = json_stdout(&out);
    assert_eq!(s["outcome"], "interrupted");
    assert!(dir.join("run/summary.json").exists());
    // The plant child is gone: nothing with this instance name is left running.
    let ps = Command::new("pgrep").args(["-f", &instance]).output();
    if let Ok(ps) = ps {
        assert!(
            ps.stdout.is_empty(),
            "processes left: {}",
            String::from_utf8_lossy(&ps.stdout)
        );
    }
}

#[test]
fn the_real_time_set_up_is_applied_or_reported_with_its_reason() {
    let instance = unique_instance("rt-setup");
    let dir = scratch_dir(&instance);
    let text = arm_config(LOCKSTEP, "200ms", "") + "[plant.rt]\npriority = 10\n";
    let cfg = write(&dir, "pair.toml", &text);
    let out = launch_with(
        &cfg,
        &instance,
        &dir.join("run"),
        &["--rt-priority", "10", "--cpu", "0", "--mlockall"],
    );
    assert_ok(&out, "");
    let s = json_stdout(&out);
    let items = s["rt_setup"].as_array().unwrap();
    let names: Vec<&str> = items.iter().map(|i| i["what"].as_str().unwrap()).collect();
    assert_eq!(names, ["mlockall", "sched_fifo", "cpu_affinity"]);
    // Applied, the detail says what was set; refused, it says why.
    let said = [
        ("locked", "mlockall failed"),
        ("priority 10", "refused"),
        ("CPU 0", "CPU 0"),
    ];
    for (i, (done, why)) in items.iter().zip(said) {
        assert_eq!(i["requested"], true);
        let detail = i["detail"].as_str().unwrap();
        let expected = if i["applied"].as_bool().unwrap() {
            done
        } else {
            why
        };
        assert!(detail.contains(expected), "{i}");
    }
    // A priority out of range is refused before anything starts.
    let bad = arm_config(LOCKSTEP, "200ms", "") + "[plant.rt]\npriority = 120\n";
    let cfg = write(&dir, "bad.toml", &bad);
    let out = launch(&cfg, &instance, &dir.join("bad-run"));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("plant.rt.priority"));
}

#[test]
fn in_process_lock_step_gives_the_same_trace_as_the_two_processes() {
    let instance = unique_instance("in-process");
    let dir = scratch_dir(&instance);
    let text = arm_config(LOCKSTEP, "1s", "")
        + "[plant.noise]\nseed = 5\nsystem_intensity = [[0,0,0,0],[0,0,0,0],[0,0,1e-3,0],[0,0,0,1e-3]]\nmeasurement_covariance = [[1e-6,0,0,0],[0,1e-6,0,0],[0,0,1e-4,0],[0,0,0,1e-4]]\n";
    let cfg = write(&dir, "pair.toml", &text);
    let two = launch(&cfg, &instance, &dir.join("two"));
    assert_ok(&two, "");
    assert_eq!(json_stdout(&two)["transport"], "iceoryx2");
    let one = launch_with(&cfg, &instance, &dir.join("one"), &["--in-process"]);
    assert_ok(&one, "");
    let s = json_stdout(&one);
    assert_eq!(s["transport"], "in-process");
    assert_eq!(s["outcome"], "completed");
    let a = std::fs::read(dir.join("two/trace.csv")).unwrap();
    let b = std::fs::read(dir.join("one/trace.csv")).unwrap();
    assert!(
        a == b,
        "the in-process trace differs from the cross-process one"
    );
    // A real-time config cannot run in process.
    let rt = write(&dir, "rt.toml", &arm_config(REALTIME, "1s", ""));
    let out = Command::new(&binaries().controller)
        .args([
            "launch",
            "--in-process",
            "--instance",
            &instance,
            "--config",
        ])
        .arg(&rt)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("lock-step"));
}

#[test]
fn the_jitter_test_writes_its_report() {
    let instance = unique_instance("jitter");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(REALTIME, "1s", ""));
    let b = binaries();
    let out = Command::new(&b.controller)
        .args([
            "jitter-test",
            "--period",
            "5ms",
            "--duration",
            "1s",
            "--json",
            "--instance",
            &instance,
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("jt"))
        .arg("--plant-bin")
        .arg(&b.plant_sim)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert_ok(&out, "");
    let r = json_stdout(&out);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("jt/report.json")).unwrap())
            .unwrap();
    assert_eq!(file, r);
    for fig in [
        "wakeup_latency",
        "period_error",
        "compute_time",
        "sample_age",
        "command_latency",
        "round_trip",
    ] {
        for key in ["p50", "p90", "p99", "p999", "max"] {
            assert!(r[fig][key].is_number(), "{fig}.{key} missing: {r}");
        }
        assert!(r[fig]["p50"].as_f64().unwrap() <= r[fig]["max"].as_f64().unwrap());
    }
    for key in ["ticks", "deadline_misses", "skipped_ticks"] {
        assert!(r[key].is_u64(), "{key}");
    }
    // cyclictest: either its figures or null with the reason.
    assert!(
        r["cyclictest"].is_null() || r["cyclictest"]["p99"].is_number(),
        "{r}"
    );
    assert!(!r["cyclictest_note"].as_str().unwrap().is_empty());
    // The raw iceoryx2 floor of the command latency, and the ratio to it.
    assert!(r["raw_event_one_way"]["p99"].is_number(), "{r}");
    assert!(r["command_latency_over_raw_p99"].as_f64().unwrap() > 0.0);
    // The histograms: the run's file and the PNG plot.
    let png = std::fs::read(dir.join("jt").join(r["plot"].as_str().unwrap())).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let h: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("jt/run/histograms.json")).unwrap())
            .unwrap();
    let ticks = r["ticks"].as_u64().unwrap();
    let counted: u64 = h["figures"]["compute_time"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b[1].as_u64().unwrap())
        .sum();
    assert!(
        counted >= ticks,
        "{counted} compute times for {ticks} ticks"
    );
}

/// `plant-sim run` and `controller run` started by hand without `--instance` meet on the one
/// default instance (`default`); their logs into a pipe carry no terminal colours.
#[test]
fn a_pair_started_by_hand_without_an_instance_meets_on_the_default_one() {
    let dir = scratch_dir(&unique_instance("default-instance"));
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "1s", ""));
    let b = binaries();
    // Dropped last: the default instance's files go with the test, also when it fails.
    let _domain = bus::DomainGuard::new("default").unwrap();
    let plant = Command::new(&b.plant_sim)
        .args(["run", "--config"])
        .arg(&cfg)
        .env("RUST_LOG", "info")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let plant = Reaped::new(plant);
    let out = Command::new(&b.controller)
        .args(["run", "--json", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("run"))
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    assert_ok(&out, "controller run without --instance");
    let s = json_stdout(&out);
    assert_eq!(s["instance"], "default", "{s}");
    assert_eq!(s["outcome"], "completed", "{s}");
    let pid = nix::unistd::Pid::from_raw(plant.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    let plant_out = plant.take().wait_with_output().unwrap();
    for (who, err) in [("controller", &out.stderr), ("plant", &plant_out.stderr)] {
        let err = String::from_utf8_lossy(err);
        assert!(!err.is_empty(), "{who} logged nothing at RUST_LOG=info");
        assert!(
            !err.contains('\u{1b}'),
            "{who}'s log into a pipe has ANSI escapes: {err:?}"
        );
    }
}
