//! No lost results (issue 21, item 3): the summary reaches stdout, text or JSON, whatever
//! happened to the run's files or to the plant, with the failure in it; the run directory's
//! files are whole or absent, never empty or partial.

use pair_tests::{
    LOCKSTEP, REALTIME, arm_config, daemon_ticks, launch_command, launch_command_text, plants_of,
    scratch_dir, unique_instance, write,
};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A filesystem that is full after a few kilobytes, mounted for the test's lifetime: a tmpfs of
/// 16 KiB (the tests run as root in CI). Unmounted on drop, also when the test fails.
struct FullFs(PathBuf);

impl FullFs {
    fn mount(dir: &Path) -> Self {
        std::fs::create_dir_all(dir).unwrap();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=16k", "tmpfs"])
            .arg(dir)
            .output()
            .expect("run mount");
        assert!(
            out.status.success(),
            "this test mounts a 16 KiB tmpfs and needs root (as CI runs): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Self(dir.to_path_buf())
    }
}

impl Drop for FullFs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// `--out` on a full filesystem: the run goes to its end; the trace stops at its write error;
/// `histograms.json` and `summary.json` cannot be written. The summary reaches stdout with the
/// three errors (text and `--json`), exit 1, and the directory holds no empty or temporary
/// file.
#[test]
fn a_full_filesystem_under_out_still_gives_the_summary_with_its_errors() {
    let instance = unique_instance("full-fs");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "2s", ""));
    for json in [true, false] {
        let full = FullFs::mount(&dir.join(if json { "full-json" } else { "full-text" }));
        let run = full.0.join("run");
        let out = if json {
            launch_command(&cfg, &instance, &run)
        } else {
            launch_command_text(&cfg, &instance, &run)
        }
        .output()
        .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stdout}\n{stderr}");
        let errors: Vec<String> = if json {
            let v: serde_json::Value = serde_json::from_str(&stdout)
                .unwrap_or_else(|e| panic!("no JSON summary on stdout ({e}): {stdout:?}"));
            assert_eq!(v["outcome"], "completed", "{v}");
            v["errors"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| e.as_str().unwrap().to_string())
                .collect()
        } else {
            assert!(stdout.contains("run directory"), "{stdout}");
            stdout
                .lines()
                .filter_map(|l| l.trim().strip_prefix("error: "))
                .map(str::to_string)
                .collect()
        };
        for what in ["trace", "histograms.json", "summary.json"] {
            assert!(
                errors
                    .iter()
                    .any(|e| e.contains(what) && e.contains("No space left on device")),
                "no error for {what}: {errors:?}"
            );
        }
        // Whole files or none: no empty summary.json, no temporary left.
        let files = files_in(&run);
        assert!(!files.iter().any(|f| f.contains("summary")), "{files:?}");
        assert!(!files.iter().any(|f| f.contains(".tmp")), "{files:?}");
        assert!(files.contains(&"config.toml".to_string()), "{files:?}");
        assert!(
            std::fs::metadata(run.join("config.toml")).unwrap().len() > 0,
            "an empty config copy"
        );
    }
}

/// Wait until the daemon behind `socket` has ticked `n` times (or panic after 30 s, with the
/// daemon's stderr).
fn wait_for_ticks(socket: &Path, n: u64, daemon: &mut std::process::Child, stderr: &Path) {
    let since = Instant::now();
    while daemon_ticks(socket).is_none_or(|t| t < n) {
        if let Ok(Some(status)) = daemon.try_wait() {
            panic!(
                "launch ended ({status}) before its run: {}",
                std::fs::read_to_string(stderr).unwrap_or_default()
            );
        }
        assert!(
            since.elapsed() < Duration::from_secs(30),
            "launch did not reach its run"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The plant dies (kill -9) in the middle of a real-time run: `launch` stops the loop and still
/// prints the summary, `outcome` `plant_exited` with the plant's exit in `errors`, writes
/// `summary.json` and the histograms, and exits 1.
#[test]
fn a_plant_dying_during_launch_is_in_the_summary_on_stdout_and_in_the_files() {
    for json in [true, false] {
        let instance = unique_instance(if json {
            "plant-dies-json"
        } else {
            "plant-dies"
        });
        let dir = scratch_dir(&instance);
        let runtime = dir.join("xdg");
        std::fs::create_dir_all(&runtime).unwrap();
        std::fs::set_permissions(&runtime, std::fs::Permissions::from_mode(0o700)).unwrap();
        let socket = runtime.join("robotctl").join(format!("{instance}.sock"));
        let cfg = write(&dir, "pair.toml", &arm_config(REALTIME, "60s", ""));
        let run = dir.join("run");
        let stderr_file = dir.join("launch.stderr");
        let mut daemon = if json {
            launch_command(&cfg, &instance, &run)
        } else {
            launch_command_text(&cfg, &instance, &run)
        }
        .env("XDG_RUNTIME_DIR", &runtime)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&stderr_file).unwrap())
        .spawn()
        .unwrap();
        wait_for_ticks(&socket, 10, &mut daemon, &stderr_file);
        let plants = plants_of(&instance);
        assert_eq!(plants.len(), 1, "{plants:?}");
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(plants[0] as i32),
            nix::sys::signal::Signal::SIGKILL,
        )
        .unwrap();
        let out: Output = daemon.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = std::fs::read_to_string(&stderr_file).unwrap();
        assert_eq!(out.status.code(), Some(1), "{stdout}\n{stderr}");
        let file: serde_json::Value =
            serde_json::from_slice(&std::fs::read(run.join("summary.json")).unwrap()).unwrap();
        for v in [&file].into_iter().chain(
            json.then(|| serde_json::from_str(&stdout).unwrap())
                .as_ref(),
        ) {
            assert_eq!(v["outcome"], "plant_exited", "{v}");
            let errors = v["errors"].as_array().unwrap();
            assert!(
                errors.iter().any(|e| e
                    .as_str()
                    .unwrap()
                    .contains("the plant process exited during the run (signal: 9")),
                "{v}"
            );
            assert!(v["ticks"].as_u64().unwrap() >= 10, "{v}");
        }
        if !json {
            assert!(stdout.contains("): plant_exited\n"), "{stdout}");
            assert!(
                stdout.contains("error: the plant process exited during the run"),
                "{stdout}"
            );
        }
        assert!(run.join("histograms.json").is_file());
        assert!(
            pair_tests::domain_entries(&instance).is_empty(),
            "{:?}",
            pair_tests::domain_entries(&instance)
        );
    }
}
