//! `controller fidelity`: a real-time pair and its lock-step twin, compared at the samples.

use pair_tests::*;
use std::process::Command;

#[test]
fn fidelity_runs_both_twins_and_reports_every_state() {
    let instance = unique_instance("fidelity");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(REALTIME, "500ms", ""));
    let out = dir.join("out");
    let b = binaries();
    let o = Command::new(&b.controller)
        .args([
            "fidelity",
            "--json",
            "--plot",
            "--instance",
            &instance,
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .arg("--plant-bin")
        .arg(&b.plant_sim)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run controller fidelity");
    assert_ok(&o, "fidelity");
    let r = json_stdout(&o);
    assert_eq!(r["schema"], "robotctl.fidelity.v1");
    assert_eq!(
        r["lockstep_substeps"], 10,
        "10 ms period on a 1 ms step: {r}"
    );
    assert_eq!(r["realtime"]["outcome"], "completed", "{r}");
    assert_eq!(r["lockstep"]["outcome"], "completed", "{r}");
    let f = &r["fidelity"];
    // 500 ms at 10 ms: 50 motion samples in the lock-step run; the real-time run's are the
    // same instants unless a deadline was missed, or a tick went on without the sample of its
    // instant (late on a loaded machine: left out of the comparison and counted).
    let matched = f["matched_samples"].as_u64().unwrap();
    let unmatched = f["unmatched_lockstep"].as_u64().unwrap();
    let late = f["realtime_without_their_sample"].as_u64().unwrap();
    assert_eq!(
        matched + unmatched + late,
        r["lockstep"]["ticks"].as_u64().unwrap(),
        "{r}"
    );
    assert!(matched > 0, "{r}");
    let states = f["states"].as_array().unwrap();
    assert_eq!(states.len(), 4);
    assert_eq!(r["states"][0], "q1");
    for s in states {
        let max = s["max_abs_diff"].as_f64().unwrap();
        let rms = s["rms_diff"].as_f64().unwrap();
        assert!(max.is_finite() && rms.is_finite() && rms <= max, "{s}");
    }
    // The files: the two run directories, fidelity.json (the same object), the overlay.
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("fidelity.json")).unwrap()).unwrap();
    assert_eq!(file, r);
    for run in ["realtime", "lockstep"] {
        assert!(out.join(run).join("summary.json").is_file(), "{run}");
    }
    assert!(out.join("plot").join("compare.html").is_file());
}

#[test]
fn fidelity_refuses_a_lock_step_config_naming_the_field() {
    let instance = unique_instance("fidelity-ls");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "500ms", ""));
    let o = Command::new(&binaries().controller)
        .args(["fidelity", "--instance", &instance, "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .expect("run controller fidelity");
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("plant.mode"), "{e}");
    assert!(!dir.join("out").exists(), "nothing ran");
}
