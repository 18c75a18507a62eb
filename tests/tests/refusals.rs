//! Bad input through the binaries (issue 12): configs, gain tables, trajectory files and
//! control-plane requests are refused with a message naming the file, the field or line and the
//! defect; a refused config, table or trajectory starts nothing (no plant process, no iceoryx2
//! service, no control-plane socket, no run directory).

use pair_tests::*;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Where iceoryx2 keeps its services and nodes (its built-in default config).
const ICEORYX2_ROOT: &str = "/tmp/iceoryx2";

/// Every file under `dir` whose name or contents mention `needle`.
fn files_mentioning(dir: &Path, needle: &str) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return found;
    };
    for e in entries.flatten() {
        let path = e.path();
        let Ok(kind) = e.file_type() else { continue };
        if kind.is_dir() {
            found.extend(files_mentioning(&path, needle));
        } else if path.to_string_lossy().contains(needle)
            || std::fs::read(&path)
                .map(|b| b.windows(needle.len()).any(|w| w == needle.as_bytes()))
                .unwrap_or(false)
        {
            found.push(path);
        }
    }
    found
}

/// A stand-in for `plant-sim` that only leaves a mark: if the controller ever starts a plant,
/// the mark is there.
fn marking_plant(dir: &Path) -> (PathBuf, PathBuf) {
    let mark = dir.join("plant-was-started");
    let bin = dir.join("fake-plant-sim");
    std::fs::write(
        &bin,
        format!("#!/bin/sh\ntouch '{}'\nexit 0\n", mark.display()),
    )
    .unwrap();
    std::fs::set_permissions(&bin, std::fs::Permissions::from_mode(0o755)).unwrap();
    (bin, mark)
}

/// `controller launch` (and, with `also_run`, `controller run`) on `config`: each exits
/// non-zero, its stderr contains every needle, and nothing was started.
fn assert_refused_before_anything_starts(
    what: &str,
    config: &Path,
    needles: &[&str],
    also_run: bool,
) {
    let dir = config.parent().unwrap();
    let (plant_bin, mark) = marking_plant(dir);
    let commands: &[&str] = if also_run {
        &["launch", "run"]
    } else {
        &["launch"]
    };
    for command in commands {
        let instance = unique_instance("refused");
        let out_dir = dir.join(format!("run-{instance}"));
        let mut cmd = Command::new(&binaries().controller);
        cmd.arg(command)
            .arg("--config")
            .arg(config)
            .args(["--instance", &instance, "--json", "--out"])
            .arg(&out_dir);
        if *command == "launch" {
            cmd.arg("--plant-bin").arg(&plant_bin);
        }
        let out = run_to_end(cmd, &format!("{what}: controller {command}"));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success(),
            "{what}: controller {command} accepted the input:\n{stderr}"
        );
        assert_eq!(
            out.status.code(),
            Some(1),
            "{what}: controller {command}: exit status {:?} is not the error status\n{stderr}",
            out.status
        );
        assert!(
            stderr.contains("controller: error: "),
            "{what}: controller {command}: no error on stderr: {stderr:?}"
        );
        for needle in needles {
            assert!(
                stderr.contains(needle),
                "{what}: controller {command}: {needle:?} not in the message:\n{stderr}"
            );
        }
        assert!(
            out.stdout.is_empty(),
            "{what}: controller {command} printed a summary: {}",
            String::from_utf8_lossy(&out.stdout)
        );
        // Nothing started.
        assert!(
            !mark.exists(),
            "{what}: controller {command} started a plant"
        );
        let services = files_mentioning(Path::new(ICEORYX2_ROOT), &instance);
        assert!(
            services.is_empty(),
            "{what}: controller {command} created iceoryx2 resources: {services:?}"
        );
        assert!(
            !socket(&instance).exists(),
            "{what}: controller {command} opened its control plane"
        );
        assert!(
            !out_dir.exists(),
            "{what}: controller {command} made its run directory"
        );
    }
}

/// The checks above see a start: a good config launched on the marking plant leaves the mark
/// (the stand-in never opens the bus, so the controller gives up after its bus timeout).
#[test]
fn the_nothing_started_checks_see_a_started_plant() {
    let text = arm_config(LOCKSTEP, "1s", "").replace(
        "u_max = [25.0, 9.0]",
        "u_max = [25.0, 9.0]\nbus_timeout = \"1s\"",
    );
    let cfg = config_file("started", &text);
    let dir = cfg.parent().unwrap();
    let (plant_bin, mark) = marking_plant(dir);
    let instance = unique_instance("started");
    let mut cmd = Command::new(&binaries().controller);
    cmd.arg("launch")
        .arg("--config")
        .arg(&cfg)
        .args(["--instance", &instance, "--out"])
        .arg(dir.join("run"))
        .arg("--plant-bin")
        .arg(&plant_bin);
    let out = run_to_end(cmd, "launch on the marking plant");
    assert!(
        mark.exists(),
        "the plant was not started: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!out.status.success(), "no plant answered, yet it succeeded");
}

/// A scratch directory holding `text` as `pair.toml`.
fn config_file(name: &str, text: &str) -> PathBuf {
    let dir = scratch_dir(&unique_instance(name));
    write(&dir, "pair.toml", text)
}

fn shipped(name: &str) -> String {
    std::fs::read_to_string(workspace_root().join("configs").join(name)).unwrap()
}

// --- configs -------------------------------------------------------------------------------

/// `base` with the first `from` replaced by `to`; `from` must be there (a case that changes
/// nothing would test the good config).
#[track_caller]
fn edit(base: &str, from: &str, to: &str) -> String {
    assert!(base.contains(from), "{from:?} is not in the base config");
    base.replacen(from, to, 1)
}

/// One case per config defect of issue 12: (what, config text, words the message must have).
fn config_cases() -> Vec<(&'static str, String, Vec<&'static str>)> {
    let arm = arm_config(LOCKSTEP, "1s", "");
    let tracker = shipped("xy-tracker-100ms.toml").replace(
        "table = \"../tables/xy-tracker.rctl\"",
        "table = \"table.rctl\"",
    );
    vec![
        (
            "unknown field",
            edit(&arm, "duration = \"1s\"", "duration = \"1s\"\nspeed = 3"),
            vec!["pair.toml", "unknown field `speed`", "line 11"],
        ),
        (
            "wrong type",
            edit(&arm, "period = \"10ms\"", "period = 10"),
            vec!["pair.toml", "period = 10", "invalid type"],
        ),
        (
            "negative period",
            edit(&arm, "period = \"10ms\"", "period = \"-10ms\""),
            vec!["pair.toml", "period = \"-10ms\"", "negative"],
        ),
        (
            "zero period",
            edit(&arm, "period = \"10ms\"", "period = \"0s\""),
            vec!["pair.toml", "`controller.period`", "must be positive"],
        ),
        (
            "period off the real-time plant's step grid",
            arm_config("mode = \"realtime\"\nstep = \"3ms\"", "1s", ""),
            vec![
                "pair.toml",
                "`controller.period`",
                "not a multiple of the plant's step 3ms",
            ],
        ),
        (
            "non-symmetric weight (noise intensity)",
            arm.clone()
                + "[plant.noise]\nseed = 1\n\
                   system_intensity = [[1,0.5,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n",
            vec![
                "pair.toml",
                "`plant.noise.system_intensity`",
                "not symmetric",
            ],
        ),
        (
            "indefinite weight (measurement covariance)",
            arm.clone()
                + "[plant.noise]\nseed = 1\n\
                   measurement_covariance = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,-1]]\n",
            vec![
                "pair.toml",
                "`plant.noise.measurement_covariance`",
                "positive semidefinite",
            ],
        ),
        (
            "indefinite weight (design Q)",
            edit(
                &tracker,
                "q = [1e4, 1e4, 0.0, 0.0]",
                "q = [1e4, -1e4, 0.0, 0.0]",
            ),
            vec!["pair.toml", "`design.q[1]`", "indefinite"],
        ),
        (
            "wrong dimensions (x0)",
            edit(&arm, "x0 = [0.3, -0.2, 0.0, 0.0]", "x0 = [0.3, -0.2]"),
            vec!["pair.toml", "`plant.x0`", "has 2 entries", "4 states"],
        ),
        (
            "wrong dimensions (gain)",
            edit(
                &arm,
                "[34.71, 13.08, 15.62, 5.885],",
                "[34.71, 13.08, 15.62],",
            ),
            vec![
                "pair.toml",
                "`controller.schedule.gain[1]`",
                "has 3 entries, expected 4",
            ],
        ),
        (
            "bound of the wrong sign",
            edit(&arm, "u_max = [25.0, 9.0]", "u_max = [25.0, -9.0]"),
            vec![
                "pair.toml",
                "`controller.u_max[1]`",
                "must be positive",
                "-9",
            ],
        ),
        (
            "spin of a whole period",
            arm_config(LOCKSTEP, "1s", "[controller.rt]\nspin = \"10ms\""),
            vec![
                "pair.toml",
                "`controller.rt.spin`",
                "not shorter than the period 10ms",
            ],
        ),
        (
            "spin in the plant's real-time set-up",
            arm.clone() + "[plant.rt]\nspin = \"30us\"\n",
            vec![
                "pair.toml",
                "unknown field `spin`",
                "expected one of `mlockall`, `priority`, `cpu`",
            ],
        ),
        (
            "a real-time plant step below the documented minimum",
            arm_config("mode = \"realtime\"\nstep = \"1ns\"", "1s", ""),
            vec![
                "pair.toml",
                "`plant.step`",
                "shorter than the shortest real-time step 10µs",
            ],
        ),
        (
            "an initial state no manipulator has",
            edit(
                &arm,
                "x0 = [0.3, -0.2, 0.0, 0.0]",
                "x0 = [1e308, -0.2, 0.0, 0.0]",
            ),
            vec![
                "pair.toml",
                "`plant.x0[0]`",
                "beyond the largest initial state magnitude",
            ],
        ),
        (
            "missing table file",
            edit(
                &arm,
                "kind = \"setpoint\"\nx_ref = [0.1, 0.2, 0.0, 0.0]\ngain = [\n  [135.7, 34.71, 61.07, 15.62],\n  [34.71, 13.08, 15.62, 5.885],\n]",
                "kind = \"table\"\nfile = \"no-such-table.rctl\"",
            ),
            vec![
                "pair.toml",
                "`controller.schedule.file`",
                "no-such-table.rctl",
                "cannot be read",
            ],
        ),
    ]
}

#[test]
fn each_bad_config_is_refused_by_launch_and_run_before_anything_starts() {
    for (what, text, needles) in config_cases() {
        let cfg = config_file("bad-config", &text);
        assert_refused_before_anything_starts(what, &cfg, &needles, true);
    }
}

#[test]
fn check_refuses_each_bad_config_with_the_same_message() {
    for (what, text, needles) in config_cases() {
        let cfg = config_file("bad-config-check", &text);
        let mut cmd = Command::new(&binaries().controller);
        cmd.args(["check", "--config"]).arg(&cfg);
        let out = run_to_end(cmd, what);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what}: check accepted it");
        for needle in &needles {
            assert!(
                stderr.contains(needle),
                "{what}: check: {needle:?} not in {stderr}"
            );
        }
    }
}

/// With a `[design]` and no table file yet, `check` says that `launch` will design it, and
/// writes nothing (no table, no directory).
#[test]
fn check_reports_a_table_launch_will_design_and_writes_nothing() {
    let text = shipped("xy-tracker-100ms.toml").replace(
        "table = \"../tables/xy-tracker.rctl\"",
        "table = \"tables/table.rctl\"",
    );
    let cfg = config_file("check-will-design", &text);
    let dir = cfg.parent().unwrap();
    for json in [false, true] {
        let mut cmd = Command::new(&binaries().controller);
        cmd.arg("check").arg("--config").arg(&cfg);
        if json {
            cmd.arg("--json");
        }
        let out = run_to_end(cmd, "check");
        assert_ok(&out, "check");
        let stdout = String::from_utf8_lossy(&out.stdout);
        if json {
            let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
            assert_eq!(v["table"]["status"], "launch-will-design", "{v}");
            assert_eq!(v["mode"], "lockstep", "{v}");
            assert_eq!(v["table"]["reason"], "there is no table file yet", "{v}");
            assert!(
                v["table"]["file"]
                    .as_str()
                    .is_some_and(|f| f.ends_with("tables/table.rctl")),
                "{v}"
            );
        } else {
            assert!(
                stdout.contains("table.rctl: launch will design it (there is no table file yet)"),
                "{stdout}"
            );
        }
    }
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        left,
        vec![std::ffi::OsString::from("pair.toml")],
        "check wrote something"
    );
}

#[test]
fn the_plant_refuses_a_bad_plant_section_naming_the_field() {
    let text = arm_config(LOCKSTEP, "1s", "").replace("substeps = 10", "substeps = 0");
    let cfg = config_file("bad-plant", &text);
    let instance = unique_instance("bad-plant");
    let mut cmd = Command::new(&binaries().plant_sim);
    cmd.args(["run", "--instance", &instance, "--config"])
        .arg(&cfg);
    let out = run_to_end(cmd, "plant-sim run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "plant-sim accepted substeps = 0");
    for needle in ["pair.toml", "`plant.substeps`", "at least 1"] {
        assert!(stderr.contains(needle), "{needle:?} not in {stderr}");
    }
    let services = files_mentioning(Path::new(ICEORYX2_ROOT), &instance);
    assert!(services.is_empty(), "the plant created {services:?}");
}

#[test]
fn simulate_refuses_noise_naming_the_file_and_section() {
    let text = arm_config(LOCKSTEP, "1s", "")
        + "[plant.noise]\nseed = 1\n\
           system_intensity = [[0,0,0,0],[0,0,0,0],[0,0,1e-3,0],[0,0,0,1e-3]]\n";
    let cfg = config_file("simulate-noise", &text);
    let dir = cfg.parent().unwrap();
    let u = write(dir, "u.csv", "t_s,u1,u2\n0,0,0\n");
    let traj = dir.join("traj.csv");
    let mut cmd = Command::new(&binaries().plant_sim);
    cmd.args(["simulate", "--t-final", "1", "--config"])
        .arg(&cfg)
        .arg("--input")
        .arg(&u)
        .arg("--out")
        .arg(&traj);
    let out = run_to_end(cmd, "plant-sim simulate");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "simulate accepted noise");
    for needle in ["pair.toml", "[plant.noise]", "fixed-step", "adaptive"] {
        assert!(stderr.contains(needle), "{needle:?} not in {stderr}");
    }
    assert!(!traj.exists(), "simulate wrote a trajectory");
}

// --- gain tables -----------------------------------------------------------------------------

/// The X-Y tracker's table (60, 100, 200 ms), designed once per test binary, and a config that
/// runs it as a file (no `[design]`: nothing can redesign it).
fn designed_table() -> &'static Vec<u8> {
    static TABLE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let dir = scratch_dir(&unique_instance("table-design"));
        let text = shipped("xy-tracker-100ms.toml").replace(
            "table = \"../tables/xy-tracker.rctl\"",
            "table = \"table.rctl\"",
        );
        let cfg = write(&dir, "pair.toml", &text);
        let table = dir.join("good.rctl");
        let mut cmd = Command::new(&binaries().controller);
        cmd.args(["design", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&table);
        let out = run_to_end(cmd, "controller design");
        assert_ok(&out, "design");
        std::fs::read(&table).unwrap()
    })
}

/// The tracker scenario without `[design]`, running `table.rctl` at `period`.
fn table_config(preset: &str, period: &str) -> String {
    let text = shipped("xy-tracker-100ms.toml");
    let head = &text[..text.find("\n[design]").unwrap()];
    let text = head
        .replace(
            "kind = \"table\"",
            "kind = \"table\"\nfile = \"table.rctl\"",
        )
        .replace("period = \"100ms\"", &format!("period = \"{period}\""));
    match preset {
        "xy-table" => text,
        // The linear motor: 4 states, 1 input; no backlash, noise or sensors of the X-Y table.
        _ => {
            let plant_end = text.find("\n[controller]").unwrap();
            format!(
                "[plant]\nmodel = \"linear-motor\"\nmode = \"lockstep\"\nsubsteps = 200\noutputs = \"full-state\"\nx0 = [0.0, 0.0, 0.0, 0.0]\n{}",
                &text[plant_end..]
            )
            .replace("u_max = [10.0, 10.0]", "u_max = [24.0]")
        }
    }
}

#[test]
fn each_bad_gain_table_is_refused_before_anything_starts() {
    let good = designed_table();
    let payload = 24;
    let mut magic = good.clone();
    magic[0..8].copy_from_slice(b"RCTLGAIX");
    let mut version = good.clone();
    version[8..12].copy_from_slice(&7u32.to_le_bytes());
    let truncated = good[..good.len() - 100].to_vec();
    let mut flipped = good.clone();
    flipped[payload + (good.len() - payload) / 2] ^= 0x04;
    let cases: Vec<(&str, Vec<u8>, String, Vec<&str>)> = vec![
        (
            "wrong magic",
            magic,
            table_config("xy-table", "100ms"),
            vec!["table.rctl", "not a gain table", "RCTLGAIX"],
        ),
        (
            "wrong version",
            version,
            table_config("xy-table", "100ms"),
            vec!["table.rctl", "format version 7", "version 1"],
        ),
        (
            "truncated",
            truncated,
            table_config("xy-table", "100ms"),
            vec!["table.rctl", "truncated", "bytes follow it"],
        ),
        (
            "a flipped bit",
            flipped,
            table_config("xy-table", "100ms"),
            vec!["table.rctl", "corrupted: checksum"],
        ),
        (
            "dimensions not matching the config (model, inputs)",
            good.clone(),
            table_config("linear-motor", "100ms"),
            vec![
                "table.rctl",
                "stale table",
                "designed for model \"xy-table\"",
                "\"linear-motor\"",
            ],
        ),
        (
            "period not matching the config",
            good.clone(),
            table_config("xy-table", "50ms"),
            vec![
                "table.rctl",
                "no period of 50 ms",
                "`controller.period`",
                "[60 ms, 100 ms, 200 ms]",
            ],
        ),
        (
            "swap period not matching the config",
            good.clone(),
            table_config("xy-table", "100ms")
                + "\n[[controller.swap]]\nat = \"500ms\"\nperiod = \"80ms\"\n",
            vec![
                "table.rctl",
                "no period of 80 ms",
                "`controller.swap[0].period`",
            ],
        ),
    ];
    for (what, bytes, text, needles) in cases {
        let cfg = config_file("bad-table", &text);
        std::fs::write(cfg.with_file_name("table.rctl"), &bytes).unwrap();
        assert_refused_before_anything_starts(what, &cfg, &needles, false);
        // `check` runs the validations `launch` runs: it refuses the same table, as it says.
        let mut cmd = Command::new(&binaries().controller);
        cmd.args(["check", "--config"]).arg(&cfg);
        let out = run_to_end(cmd, &format!("{what}: check"));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{what}: check accepted it");
        for needle in &needles {
            assert!(
                stderr.contains(needle),
                "{what}: check: {needle:?} not in {stderr}"
            );
        }
    }
    // The good table with the matching config is accepted (the cases above are refusals of
    // their defect, not of the set-up), by `check` too, which names its periods.
    let cfg = config_file("good-table", &table_config("xy-table", "100ms"));
    std::fs::write(cfg.with_file_name("table.rctl"), good).unwrap();
    let mut cmd = Command::new(&binaries().controller);
    cmd.args(["check", "--json", "--config"]).arg(&cfg);
    let out = run_to_end(cmd, "check of the good table");
    assert_ok(&out, "check");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["table"]["status"], "ready", "{v}");
    assert_eq!(
        v["table"]["periods_s"],
        serde_json::json!([0.06, 0.1, 0.2]),
        "{v}"
    );
    let mut cmd = Command::new(&binaries().controller);
    cmd.args(["table", "info"])
        .arg(cfg.with_file_name("table.rctl"));
    let out = run_to_end(cmd, "table info");
    assert_ok(&out, "");
}

#[test]
fn table_info_refuses_each_damaged_file_naming_it() {
    let good = designed_table();
    let dir = scratch_dir(&unique_instance("table-info"));
    let mut flipped = good.clone();
    let last = flipped.len() - 1;
    flipped[last] ^= 0x80;
    for (what, bytes, needle) in [
        ("empty", Vec::new(), "shorter than the 24-byte header"),
        (
            "wrong magic",
            b"PNG\0\0\0\0\0".repeat(4),
            "not a gain table",
        ),
        ("truncated", good[..40].to_vec(), "truncated"),
        (
            "trailing bytes",
            [good.as_slice(), b"x"].concat(),
            "trailing bytes",
        ),
        ("a flipped bit", flipped, "corrupted"),
    ] {
        let path = write(&dir, "damaged.rctl", "");
        std::fs::write(&path, &bytes).unwrap();
        let mut cmd = Command::new(&binaries().controller);
        cmd.args(["table", "info"]).arg(&path);
        let out = run_to_end(cmd, what);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what}: accepted");
        assert!(
            stderr.contains("damaged.rctl") && stderr.contains(needle),
            "{what}: {needle:?} or the file not in {stderr}"
        );
    }
}

// --- trajectory files ------------------------------------------------------------------------

/// The time-optimal tracker scenario with its trajectory file replaced by `edit` of the shipped
/// one (lines are 1-based).
fn trajectory_case(edit: impl Fn(&mut Vec<String>)) -> PathBuf {
    let dir = scratch_dir(&unique_instance("bad-trajectory"));
    let shipped_csv =
        std::fs::read_to_string(workspace_root().join("configs/trajectories/xy-0.6-0.4m-5A.csv"))
            .unwrap();
    let mut lines: Vec<String> = shipped_csv.lines().map(str::to_string).collect();
    edit(&mut lines);
    write(&dir, "ref.csv", &(lines.join("\n") + "\n"));
    let text = shipped("xy-tracker-timeopt-100ms.toml")
        .replace(
            "table = \"../tables/xy-tracker-timeopt.rctl\"",
            "table = \"table.rctl\"",
        )
        .replace(
            "path = \"trajectories/xy-0.6-0.4m-5A.csv\"",
            "path = \"ref.csv\"",
        );
    assert!(text.contains("path = \"ref.csv\""));
    write(&dir, "pair.toml", &text)
}

#[test]
fn each_bad_trajectory_file_is_refused_before_anything_starts() {
    // Line 6 is the first data row (t_s = 0), line 7 the second.
    let cases: Vec<(&str, PathBuf, Vec<&str>)> = vec![
        (
            "bad header (first line)",
            trajectory_case(|l| l[0] = "# robotctl trajectory v9".into()),
            vec!["ref.csv: line 1:", "expected \"# robotctl trajectory v1\""],
        ),
        (
            "bad header (model hash of another model)",
            trajectory_case(|l| l[2] = format!("# model_hash = {}", "ab".repeat(32))),
            vec!["ref.csv: line 3:", "model_hash: expected", "another model"],
        ),
        (
            "wrong column header",
            trajectory_case(|l| l[4] = "t_s,x1,x2,x3,x4,u1".into()),
            vec![
                "ref.csv: line 5:",
                "column header",
                "expected \"t_s,x1,x2,x3,x4,u1,u2\"",
            ],
        ),
        (
            "wrong number of columns in a row",
            trajectory_case(|l| {
                let row = l[6].rsplit_once(',').unwrap().0.to_string();
                l[6] = row;
            }),
            vec!["ref.csv: line 7:", "6 columns, expected 7"],
        ),
        (
            "non-monotonic time",
            trajectory_case(|l| l.swap(7, 8)),
            vec!["ref.csv: line 9:", "times must increase strictly"],
        ),
        (
            "value beyond the bounds",
            trajectory_case(|l| {
                let mut cells: Vec<&str> = l[6].split(',').collect();
                cells[5] = "10.5";
                l[6] = cells.join(",");
            }),
            vec!["ref.csv: line 7:", "u1 = 10.5 is beyond the bound 10"],
        ),
        (
            "a value that is not a number",
            trajectory_case(|l| {
                let mut cells: Vec<&str> = l[6].split(',').collect();
                cells[2] = "abc";
                l[6] = cells.join(",");
            }),
            vec!["ref.csv: line 7:", "x2 is not a number: \"abc\""],
        ),
    ];
    for (what, cfg, needles) in cases {
        assert_refused_before_anything_starts(what, &cfg, &needles, false);
        assert!(
            !cfg.with_file_name("table.rctl").exists(),
            "{what}: a table was written"
        );
    }
}

// --- control-plane requests ------------------------------------------------------------------

#[test]
fn each_bad_control_plane_request_is_refused_and_the_daemon_goes_on() {
    let instance = unique_instance("bad-requests");
    let cfg = config_file("bad-requests", &arm_config(REALTIME, "1s", ""));
    let run = cfg.with_file_name("run");
    let b = binaries();
    let mut child = Command::new(&b.controller)
        .arg("launch")
        .arg("--wait")
        .arg("--config")
        .arg(&cfg)
        .args(["--instance", &instance, "--json", "--out"])
        .arg(&run)
        .arg("--plant-bin")
        .arg(&b.plant_sim)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !socket(&instance).exists() {
        if t0.elapsed() > Duration::from_secs(60) || child.try_wait().unwrap().is_some() {
            let _ = child.kill();
            panic!("the daemon did not open its control plane");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // The "nothing started" check of the other tests sees a running pair's services.
    let t0 = Instant::now();
    while files_mentioning(Path::new(ICEORYX2_ROOT), &instance).is_empty() {
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("no iceoryx2 file mentions the running instance {instance}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let ctl = |args: &[&str]| -> (bool, serde_json::Value) {
        let mut cmd = Command::new(&b.controller);
        cmd.args(["ctl", "--json", "--instance", &instance])
            .args(args);
        let out = run_to_end(cmd, &format!("ctl {args:?}"));
        let text = String::from_utf8_lossy(&out.stdout);
        let v = serde_json::from_str(text.trim()).unwrap_or_else(|e| {
            panic!(
                "ctl {args:?}: {e}: {text:?} {}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
        (out.status.success(), v)
    };
    // Through `controller ctl`.
    for (args, code, needles) in [
        (
            &["fly"][..],
            "unknown_request",
            &["unknown request \"fly\"", "set-period"][..],
        ),
        (
            &["set-period", "-5ms"],
            "bad_args",
            &["set-period", "\"-5ms\"", "negative"],
        ),
        (
            &["set-period", "abc"],
            "bad_args",
            &["set-period", "\"abc\"", "not a duration"],
        ),
        (&["set-period", "0ms"], "bad_args", &["set-period", "zero"]),
        (
            &["set-period", "70ms"],
            "unavailable_period",
            &["no gain table for 70ms", "10ms"],
        ),
        (&["record", "pause"], "bad_args", &["record", "\"pause\""]),
    ] {
        let (ok, r) = ctl(args);
        assert!(!ok, "ctl {args:?} exited 0: {r}");
        assert_eq!(r["ok"], false, "ctl {args:?}: {r}");
        assert_eq!(r["error"]["code"], code, "ctl {args:?}: {r}");
        let message = r["error"]["message"].as_str().unwrap();
        for needle in needles {
            assert!(
                message.contains(needle),
                "ctl {args:?}: {needle:?} not in {message:?}"
            );
        }
    }
    // Raw lines on one connection: malformed JSON, an oversized line, then a good request on
    // the same connection.
    let mut conn = BufReader::new(UnixStream::connect(socket(&instance)).unwrap());
    let mut exchange = |line: &[u8]| -> serde_json::Value {
        conn.get_mut().write_all(line).unwrap();
        conn.get_mut().write_all(b"\n").unwrap();
        let mut reply = String::new();
        conn.read_line(&mut reply).unwrap();
        serde_json::from_str(&reply).unwrap_or_else(|e| panic!("{e}: {reply:?}"))
    };
    let big = format!(
        "{{\"id\": 1, \"req\": \"status\", \"pad\": \"{}\"}}",
        "x".repeat(5000)
    );
    for (line, code, needle) in [
        (&b"{\"id\": 1, \"req\": "[..], "malformed", "not JSON"),
        (b"status", "malformed", "not JSON"),
        (big.as_bytes(), "too_large", "4096 bytes"),
        (
            b"{\"id\": 2, \"req\": \"status\", \"extra\": 1}",
            "malformed",
            "unknown field \"extra\"",
        ),
    ] {
        let r = exchange(line);
        assert_eq!(r["ok"], false, "{r}");
        assert_eq!(r["error"]["code"], code, "{r}");
        let message = r["error"]["message"].as_str().unwrap();
        assert!(message.contains(needle), "{needle:?} not in {message:?}");
    }
    let r = exchange(b"{\"id\": 9, \"req\": \"status\"}");
    assert_eq!(r["ok"], true, "the connection survives bad lines: {r}");
    assert_eq!(r["id"], 9);
    drop(conn);
    // The daemon is still there and stops on request.
    let (ok, r) = ctl(&["stop"]);
    assert!(ok && r["ok"] == true, "stop: {r}");
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("the daemon did not stop");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// [`pair_tests::run_to_end`] with 300 s: a hang, far beyond any refusal.
fn run_to_end(cmd: Command, what: &str) -> Output {
    pair_tests::run_to_end(cmd, what, Duration::from_secs(300))
}

/// The control-plane socket of an instance.
fn socket(instance: &str) -> PathBuf {
    pair_tests::socket_in(None, instance)
}

/// `--out` on a directory that is not empty is refused before anything starts, naming it and
/// `--force`; with `--force` the run writes into it (its files replaced, the others kept).
#[test]
fn a_non_empty_out_directory_is_refused_without_force() {
    let instance = unique_instance("out-force");
    let dir = scratch_dir(&instance);
    let out = dir.join("run");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    // A lock-step set-point scenario (no table to design), in process.
    let config = workspace_root().join("configs/ibm7535-lockstep.toml");
    let o = launch_with(&config, &instance, &out, &["--in-process"]);
    assert!(!o.status.success(), "a non-empty --out ran");
    let err = String::from_utf8_lossy(&o.stderr);
    for needle in [out.display().to_string().as_str(), "not empty", "--force"] {
        assert!(err.contains(needle), "{needle:?} not in {err}");
    }
    assert!(!out.join("summary.json").exists(), "nothing written");
    let summary = launch_ok(
        &config,
        &instance,
        &out,
        &["--in-process", "--force"],
        "--force",
    );
    assert_eq!(summary["outcome"], "completed", "{summary}");
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A real-time step the machine refuses (here a CPU that does not exist): without
/// `--require-rt` the run goes on and its summary warns, naming the step; with it nothing runs,
/// for the loop's `[controller.rt]` and for the plant's `[plant.rt]` alike.
#[test]
fn a_refused_real_time_step_warns_and_with_require_rt_is_fatal() {
    let instance = unique_instance("require-rt");
    let dir = scratch_dir(&instance);
    let loop_cpu = write(
        &dir,
        "loop-cpu.toml",
        &arm_config(LOCKSTEP, "200ms", "[controller.rt]\ncpu = 100000"),
    );
    let summary = launch_ok(&loop_cpu, &instance, &dir.join("warned"), &[], "without");
    assert_eq!(summary["outcome"], "completed", "{summary}");
    let cpu = summary["rt_setup"]
        .as_array()
        .unwrap()
        .iter()
        .find(|i| i["what"] == "cpu_affinity")
        .unwrap()
        .clone();
    assert_eq!(
        (cpu["requested"].as_bool(), cpu["applied"].as_bool()),
        (Some(true), Some(false))
    );
    let warned = summary["warnings"].as_array().unwrap();
    assert!(
        warned.iter().any(|w| {
            let w = w.as_str().unwrap();
            w.contains("cpu_affinity (no CPU 100000") && w.contains("--require-rt")
        }),
        "{summary}"
    );
    let plant_cpu = write(
        &dir,
        "plant-cpu.toml",
        &(arm_config(LOCKSTEP, "200ms", "") + "\n[plant.rt]\ncpu = 100000\n"),
    );
    for (what, config, whose) in [
        (
            "the loop's",
            &loop_cpu,
            "the loop's real-time set-up was refused",
        ),
        (
            "the plant's",
            &plant_cpu,
            "the plant's real-time set-up was refused",
        ),
    ] {
        let out = dir.join(format!("required-{}", &whose[4..9]));
        let o = launch_with(config, &instance, &out, &["--require-rt"]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{what}: ran with --require-rt\n{err}");
        for needle in [whose, "cpu_affinity (no CPU 100000", "--require-rt"] {
            assert!(err.contains(needle), "{what}: {needle:?} not in\n{err}");
        }
        assert!(
            o.stdout.is_empty() || what == "the plant's",
            "{what}: a summary"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
