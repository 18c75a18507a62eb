//! Hostile-user cases (issue 21) across processes: a planted socket directory, a closed stdout
//! pipe, a full device on stdout. Each test has its own instance and directories.

use pair_tests::{
    LOCKSTEP, arm_config, binaries, scratch_dir, unique_instance, workspace_root, write,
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
    let b = binaries();
    let out = Command::new(&b.controller)
        .args(["launch", "--json", "--instance", &instance, "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--plant-bin")
        .arg(&b.plant_sim)
        .env("XDG_RUNTIME_DIR", &runtime)
        .env("RUST_LOG", "warn")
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
    let b = binaries();
    let mut child = Command::new(&b.controller)
        .args(["launch", "--json", "--instance", &instance, "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--plant-bin")
        .arg(&b.plant_sim)
        .env("RUST_LOG", "warn")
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
