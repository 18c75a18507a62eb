//! Helpers of the cross-process tests: the binaries (built here if needed), unique instance
//! names so tests never see each other's services, scratch directories, launching a pair and
//! reading its summary, and ([`alloc`]) the counting allocator of the no-allocation tests.

pub mod alloc;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering};

pub struct Binaries {
    pub controller: PathBuf,
    pub plant_sim: PathBuf,
    /// The fleet bridge, `robotctl-bridge`.
    pub bridge: PathBuf,
}

/// The profile directory this test executable was built into (`target/<profile>`).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test-binary>
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps layout")
        .to_path_buf()
}

/// Build `controller`, `plant-sim` and `robotctl-bridge` into the same target directory and
/// profile as the tests (once per test binary), and return their paths.
pub fn binaries() -> &'static Binaries {
    static BINS: OnceLock<Binaries> = OnceLock::new();
    BINS.get_or_init(|| {
        let profile_dir = profile_dir();
        let target_dir = profile_dir.parent().expect("target dir").to_path_buf();
        let profile = profile_dir
            .file_name()
            .and_then(|s| s.to_str())
            .unwrap_or("debug")
            .to_string();
        let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .expect("workspace root");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(workspace)
            .args([
                "build",
                "--bins",
                "-p",
                "controller",
                "-p",
                "plant-sim",
                "-p",
                "robotctl-bridge",
                "--target-dir",
            ])
            .arg(&target_dir);
        match profile.as_str() {
            "debug" => {}
            "release" => {
                cmd.arg("--release");
            }
            other => {
                cmd.args(["--profile", other]);
            }
        }
        let status = cmd.status().expect("run cargo build for the binaries");
        assert!(
            status.success(),
            "cargo build of controller, plant-sim and robotctl-bridge failed"
        );
        let bins = Binaries {
            controller: profile_dir.join("controller"),
            plant_sim: profile_dir.join("plant-sim"),
            bridge: profile_dir.join("robotctl-bridge"),
        };
        assert!(bins.controller.exists() && bins.plant_sim.exists() && bins.bridge.exists());
        bins
    })
}

/// An instance name no other test (or test run) uses.
pub fn unique_instance(test: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "{test}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A fresh scratch directory for one test.
pub fn scratch_dir(instance: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("robotctl-tests/{instance}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// Fault limits for the tests that are not about faults: a shared, loaded test machine can
/// starve a real-time pair's processes for tens of milliseconds, which the default freshness
/// limit (3 ticks) and command watchdog (5 periods) rightly trip on. The fault tests
/// (`tests/faults.rs`) run with the defaults, under SCHED_FIFO.
pub const TOLERANT_FAULTS: &str = "
[controller.faults]
stale_ticks = 1000
max_sample_age = \"10s\"

[plant.watchdog]
periods = 1000
";

/// A pair config for the IBM 7535 arm with a set-point law (the default config's gain), with
/// [`TOLERANT_FAULTS`].
pub fn arm_config(plant_mode: &str, duration: &str, extra_controller: &str) -> String {
    arm_config_strict(plant_mode, duration, extra_controller) + TOLERANT_FAULTS
}

/// [`arm_config`] with the default fault limits.
pub fn arm_config_strict(plant_mode: &str, duration: &str, extra_controller: &str) -> String {
    format!(
        r#"
[plant]
model = "ibm7535"
{plant_mode}
x0 = [0.3, -0.2, 0.0, 0.0]

[controller]
period = "10ms"
duration = "{duration}"
u_max = [25.0, 9.0]
{extra_controller}

[controller.schedule]
kind = "setpoint"
x_ref = [0.1, 0.2, 0.0, 0.0]
gain = [
  [135.7, 34.71, 61.07, 15.62],
  [34.71, 13.08, 15.62, 5.885],
]
"#
    )
}

pub const LOCKSTEP: &str = "mode = \"lockstep\"\nsubsteps = 10";
pub const REALTIME: &str = "mode = \"realtime\"\nstep = \"1ms\"";

pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write file");
    p
}

/// Run `controller launch --json` on a config; returns the process output.
pub fn launch(config: &Path, instance: &str, out: &Path) -> Output {
    launch_with(config, instance, out, &[])
}

/// `controller launch --json` on a config with its plant binary and `RUST_LOG=warn`, not
/// started: a test adds its flags, environment and standard streams.
pub fn launch_command(config: &Path, instance: &str, out: &Path) -> Command {
    let mut c = launch_command_text(config, instance, out);
    c.arg("--json");
    c
}

/// [`launch_command`] without `--json`: the summary in its text form.
pub fn launch_command_text(config: &Path, instance: &str, out: &Path) -> Command {
    let b = binaries();
    let mut c = Command::new(&b.controller);
    c.arg("launch")
        .arg("--config")
        .arg(config)
        .args(["--instance", instance, "--out"])
        .arg(out)
        .arg("--plant-bin")
        .arg(&b.plant_sim)
        .env("RUST_LOG", "warn");
    c
}

/// `controller launch --json` with extra flags (`--rt-priority`, `--in-process`, ...).
pub fn launch_with(config: &Path, instance: &str, out: &Path, extra: &[&str]) -> Output {
    launch_command(config, instance, out)
        .args(extra)
        .output()
        .expect("run controller launch")
}

/// Assert that a command exited 0; otherwise fail with `context` and its stderr.
#[track_caller]
pub fn assert_ok(out: &Output, context: impl std::fmt::Display) {
    assert!(
        out.status.success(),
        "{context}: exit {:?}\nstderr: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `controller launch --json` (with `extra` flags) that must succeed: its summary.
#[track_caller]
pub fn launch_ok(
    config: &Path,
    instance: &str,
    out: &Path,
    extra: &[&str],
    context: impl std::fmt::Display,
) -> serde_json::Value {
    let o = launch_with(config, instance, out, extra);
    assert_ok(&o, context);
    json_stdout(&o)
}

/// Parse the single JSON object a `--json` command printed.
pub fn json_stdout(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "stdout is not one JSON object ({e}): {text:?}\nstderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

pub fn f64_at(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("summary field {key:?} missing or not a number: {v}"))
}

/// The workspace root (where `configs/` is).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// A shipped config with its plant mode and the motion's duration replaced.
pub fn config_with_mode(shipped: &str, mode_lines: &str, duration: &str) -> String {
    let text = std::fs::read_to_string(workspace_root().join("configs").join(shipped))
        .expect("read shipped config");
    let mut out = String::new();
    for line in text.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        match key {
            "mode" | "step" | "substeps" => continue,
            "duration" => out.push_str(&format!("duration = \"{duration}\"\n")),
            _ => {
                out.push_str(line);
                out.push('\n');
                if line.trim() == "[plant]" {
                    out.push_str(mode_lines);
                    out.push('\n');
                }
            }
        }
    }
    out + TOLERANT_FAULTS
}

/// The files of an instance's iceoryx2 domain (prefix `rctl_<instance>_`, see
/// `bus::config`): in `/dev/shm` and anywhere under iceoryx2's root folder, plus the
/// node directories that hold one. Only this instance's: tests run in parallel.
pub fn domain_entries(instance: &str) -> Vec<PathBuf> {
    let prefix = format!("rctl_{instance}_");
    let mut found = Vec::new();
    fn walk(dir: &Path, prefix: &str, found: &mut Vec<PathBuf>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            let mine = e.file_name().to_string_lossy().starts_with(prefix);
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                let before = found.len();
                walk(&p, prefix, found);
                if found.len() > before {
                    found.push(p);
                }
            } else if mine {
                found.push(p);
            }
        }
    }
    walk(Path::new("/dev/shm"), &prefix, &mut found);
    walk(Path::new("/tmp/iceoryx2"), &prefix, &mut found);
    found.sort();
    found
}

/// Open file descriptors of a process (`/proc/<pid>/fd`).
pub fn open_fds(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| d.count())
        .unwrap_or(0)
}

/// The pids of the plant processes of `instance` (`plant-sim run … --instance NAME`).
pub fn plants_of(instance: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<&[u8]> = cmd.split(|b| *b == 0).collect();
        let is_plant =
            args.iter().any(|a| a.ends_with(b"plant-sim")) && args.iter().any(|a| *a == b"run");
        let ours = args
            .windows(2)
            .any(|w| w[0] == b"--instance" && w[1] == instance.as_bytes());
        if is_plant && ours {
            pids.push(pid);
        }
    }
    pids
}

/// The daemon's tick count, asked on its control socket (`None`: no answer yet).
pub fn daemon_ticks(socket: &std::path::Path) -> Option<u64> {
    use std::io::{BufRead, Write};
    let mut s = std::os::unix::net::UnixStream::connect(socket).ok()?;
    s.set_read_timeout(Some(std::time::Duration::from_secs(2)))
        .ok()?;
    s.write_all(b"{\"id\":1,\"req\":\"status\"}\n").ok()?;
    let mut line = String::new();
    std::io::BufReader::new(s).read_line(&mut line).ok()?;
    let v: serde_json::Value = serde_json::from_str(&line).ok()?;
    v["result"]["counters"]["ticks"].as_u64()
}

/// A child process that is stopped (SIGTERM, then SIGKILL after 5 s) and reaped when dropped,
/// also when the test panics first: a test's plant never outlives it.
pub struct Reaped(Option<std::process::Child>);

impl Reaped {
    pub fn new(child: std::process::Child) -> Self {
        Self(Some(child))
    }

    /// The child, for a test that waits for it itself.
    pub fn take(mut self) -> std::process::Child {
        self.0.take().expect("the child")
    }

    pub fn id(&self) -> u32 {
        self.0.as_ref().map_or(0, std::process::Child::id)
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        let Some(mut child) = self.0.take() else {
            return;
        };
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        let pid = nix::unistd::Pid::from_raw(child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let since = std::time::Instant::now();
        while since.elapsed() < std::time::Duration::from_secs(5) {
            if let Ok(Some(_)) = child.try_wait() {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let _ = child.kill();
        let _ = child.wait();
    }
}

/// A copy of `bin` in `dir` with mode 0755, for a test that runs it as another uid: the
/// workspace's target directory may be under a directory closed to others (CI's fresh clone
/// is in a `mktemp -d`, mode 0700).
pub fn copy_for_other_users(bin: &Path, dir: &Path) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let copy = dir.join(bin.file_name().expect("a binary's file name"));
    std::fs::copy(bin, &copy).expect("copy the binary");
    std::fs::set_permissions(&copy, std::fs::Permissions::from_mode(0o755))
        .expect("make the copy executable");
    copy
}

/// `cmd.output()`, again while its freshly written binary is "text file busy": a child forked
/// meanwhile by another test's thread holds the copy's write descriptor until it execs (the
/// descriptor is close-on-exec), for a few milliseconds at most.
pub fn output_when_not_busy(cmd: &mut Command) -> Output {
    let since = std::time::Instant::now();
    loop {
        match cmd.output() {
            Err(e)
                if e.kind() == std::io::ErrorKind::ExecutableFileBusy
                    && since.elapsed() < std::time::Duration::from_secs(5) =>
            {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            r => return r.expect("run the command"),
        }
    }
}

/// The control-plane socket of an instance (as `controller::plane::socket_path`), under
/// `xdg` as `XDG_RUNTIME_DIR` when given, else the environment's.
pub fn socket_in(xdg: Option<&Path>, instance: &str) -> PathBuf {
    let dir = match xdg
        .map(|p| p.as_os_str().to_owned())
        .or(std::env::var_os("XDG_RUNTIME_DIR"))
    {
        Some(d) if !d.is_empty() => PathBuf::from(d).join("robotctl"),
        _ => std::env::temp_dir().join(format!("robotctl-{}", nix::unistd::geteuid().as_raw())),
    };
    dir.join(format!("{instance}.sock"))
}

/// Poll `f` every 10 ms until it holds; fail after `timeout`, naming `what`.
#[track_caller]
pub fn wait_for(what: &str, timeout: std::time::Duration, mut f: impl FnMut() -> bool) {
    let t0 = std::time::Instant::now();
    while !f() {
        assert!(t0.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// Run a command to its end with `RUST_LOG=warn` and its output captured; one still running
/// after `limit` (far beyond any refusal) is killed and fails the test.
pub fn run_to_end(mut cmd: Command, what: &str, limit: std::time::Duration) -> Output {
    use std::process::Stdio;
    let mut child = cmd
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{what}: cannot start: {e}"));
    let t0 = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("{what}: still running after {limit:?} instead of refusing");
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}
