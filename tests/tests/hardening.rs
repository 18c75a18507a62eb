//! Hostile-user cases (issue 21) across processes: a planted socket directory, a closed stdout
//! pipe, a full device on stdout. Each test has its own instance and directories.

use pair_tests::{
    LOCKSTEP, arm_config, binaries, daemon_ticks, launch_command, plants_of, scratch_dir,
    unique_instance, workspace_root, write,
};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::process::{Command, Stdio};

fn mode_of(p: &std::path::Path) -> u32 {
    std::fs::symlink_metadata(p).unwrap().mode() & 0o7777
}

/// `XDG_RUNTIME_DIR/robotctl` a symbolic link to a directory of ours with mode 0755 (as a link
/// planted by another user would be): `launch` refuses before anything runs, naming the
/// directory, and the link's target is neither chmodded nor given a socket.
#[test]
fn launch_refuses_a_symlinked_socket_directory_and_leaves_its_target_alone() {
    let instance = unique_instance("symlink-dir");
    let dir = scratch_dir(&instance);
    let runtime = dir.join("xdg");
    let target = dir.join("target");
    std::fs::create_dir_all(&runtime).unwrap();
    std::fs::create_dir(&target).unwrap();
    std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o755)).unwrap();
    std::os::unix::fs::symlink(&target, runtime.join("robotctl")).unwrap();
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "200ms", ""));
    let out = launch_command(&cfg, &instance, &dir.join("run"))
        .env("XDG_RUNTIME_DIR", &runtime)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("symbolic link") && stderr.contains("robotctl"),
        "{stderr}"
    );
    assert_eq!(mode_of(&target), 0o755);
    assert_eq!(std::fs::read_dir(&target).unwrap().count(), 0);
    assert!(!dir.join("run").join("trace.csv").exists(), "nothing ran");
}

/// `launch … | true`: the reader is gone before the summary is printed. The run goes to its
/// end, writes its files, and exits with its own status (0: completed), without a panic.
#[test]
fn a_closed_stdout_pipe_ends_launch_quietly_with_its_files_written() {
    let instance = unique_instance("closed-pipe");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "300ms", ""));
    let mut child = launch_command(&cfg, &instance, &dir.join("run"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("run/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["outcome"], "completed");
}

/// `check … > /dev/full`: an error with a message on stderr, exit 1, no panic.
#[test]
fn a_full_device_on_stdout_is_an_error_with_a_message() {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .expect("/dev/full");
    let out = Command::new(&binaries().controller)
        .args(["check", "--config"])
        .arg(workspace_root().join("configs/ibm7535-setpoint.toml"))
        .env("RUST_LOG", "warn")
        .stdout(full)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("cannot write to standard output"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// 20 × (launch, kill -9 of launch once it ticks, relaunch at once on the same instance):
/// every plant a killed daemon spawned stops (its parent-death signal), each relaunch runs
/// (waiting for a plant that is still stopping), and after a last run to its end nothing of
/// the instance is left in /dev/shm or /tmp/iceoryx2.
#[test]
fn a_relaunch_after_kill_9_of_launch_works_and_leaves_no_plant_behind() {
    let instance = unique_instance("kill9");
    let dir = scratch_dir(&instance);
    let runtime = dir.join("xdg");
    std::fs::create_dir_all(&runtime).unwrap();
    std::fs::set_permissions(&runtime, std::fs::Permissions::from_mode(0o700)).unwrap();
    let socket = runtime.join("robotctl").join(format!("{instance}.sock"));
    let long = write(
        &dir,
        "long.toml",
        &arm_config(pair_tests::REALTIME, "60s", ""),
    );
    let short = write(
        &dir,
        "short.toml",
        &arm_config(pair_tests::REALTIME, "300ms", ""),
    );
    let launch = |cfg: &std::path::Path, out: &str| {
        launch_command(cfg, &instance, &dir.join(out))
            .env("XDG_RUNTIME_DIR", &runtime)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join(format!("{out}.stderr"))).unwrap())
            .spawn()
            .unwrap()
    };
    let mut spawned_plants = Vec::new();
    for i in 0..20 {
        let mut daemon = launch(&long, &format!("run{i}"));
        // Running: the daemon ticks against its plant (both have made their ports: a crash
        // in the middle of making them is another case, see docs/hardening.md).
        let since = std::time::Instant::now();
        while daemon_ticks(&socket).is_none_or(|t| t < 10) {
            if let Ok(Some(status)) = daemon.try_wait() {
                panic!(
                    "launch {i} ended ({status}) before its run: {}",
                    std::fs::read_to_string(dir.join(format!("run{i}.stderr"))).unwrap()
                );
            }
            assert!(
                since.elapsed() < std::time::Duration::from_secs(30),
                "launch {i} did not reach its run"
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        spawned_plants.extend(plants_of(&instance));
        daemon.kill().unwrap();
        let _ = daemon.wait();
    }
    // A last relaunch runs to its end.
    let out = launch(&short, "last").wait_with_output().unwrap();
    let stderr = std::fs::read_to_string(dir.join("last.stderr")).unwrap();
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("last/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["outcome"], "completed", "{summary}");
    // Every plant a killed daemon left has stopped.
    spawned_plants.sort_unstable();
    spawned_plants.dedup();
    assert!(spawned_plants.len() >= 20, "{spawned_plants:?}");
    let since = std::time::Instant::now();
    loop {
        let alive: Vec<_> = spawned_plants
            .iter()
            .filter(|p| {
                // A zombie has exited (its reaper, init here, may take a second or two).
                std::fs::read_to_string(format!("/proc/{p}/stat")).is_ok_and(|st| {
                    st.rsplit(')')
                        .next()
                        .is_some_and(|r| !r.trim_start().starts_with('Z'))
                })
            })
            .collect();
        if alive.is_empty() {
            break;
        }
        assert!(
            since.elapsed() < std::time::Duration::from_secs(15),
            "plants still alive: {alive:?}"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(plants_of(&instance).is_empty());
    let left = pair_tests::domain_entries(&instance);
    assert!(left.is_empty(), "left behind: {left:?}");
}
