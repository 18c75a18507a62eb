//! Nothing of an instance is left in /dev/shm or /tmp/iceoryx2 when a process of it ends
//! (cleanly, by a panic, by a signal while it waits for the bus), a launch after `kill -9`s at
//! service-creation time recovers on its own, another user's file under the instance's prefix
//! is refused with a sentence, and two plants on one instance name the pid of the first.
//! Issue 21, items 8 and 9. Each test has its own instances; they run in parallel.
//!
//! The children that panic or run a bench's round trip are this test binary itself, running
//! one of its `#[ignore]`d tests (`child_*`) with `RCTL_CLEANUP_CHILD` set to the instance.

use pair_tests::{
    LOCKSTEP, REALTIME, Reaped, arm_config, binaries, domain_entries, launch_command, scratch_dir,
    unique_instance, write,
};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const CHILD: &str = "RCTL_CLEANUP_CHILD";

/// Wait (up to 30 s) until `f` holds.
#[track_caller]
fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let since = Instant::now();
    while !f() {
        assert!(since.elapsed() < Duration::from_secs(30), "{what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// This test binary running its ignored test `name` as a child process on `instance`.
fn child(name: &str, instance: &str) -> std::process::Output {
    Command::new(std::env::current_exe().unwrap())
        .args([
            name,
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD, instance)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}

/// The instance a child role was given.
fn child_instance() -> String {
    std::env::var(CHILD).expect("run by its parent test, with RCTL_CLEANUP_CHILD set")
}

/// Read `child`'s stderr until a line contains `what` (the rest is drained on a thread and
/// returned when joined).
fn stderr_until(child: &mut Child, what: &str) -> std::thread::JoinHandle<String> {
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut seen = String::new();
    loop {
        let line = lines
            .next()
            .unwrap_or_else(|| panic!("stderr ended before {what:?}: {seen}"))
            .unwrap();
        seen.push_str(&line);
        seen.push('\n');
        if line.contains(what) {
            break;
        }
    }
    std::thread::spawn(move || {
        for l in lines.map_while(Result::ok) {
            seen.push_str(&l);
            seen.push('\n');
        }
        seen
    })
}

/// A plant run by hand that ends cleanly (SIGTERM, exit 0), and a whole launch to its end:
/// nothing of their instances is left.
#[test]
fn processes_that_end_cleanly_leave_nothing_of_their_instance() {
    let instance = unique_instance("clean-end");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "300ms", ""));
    let plant = Command::new(&binaries().plant_sim)
        .args(["run", "--instance", &instance, "--config"])
        .arg(&cfg)
        .env("RUST_LOG", "warn")
        .spawn()
        .unwrap();
    let plant = Reaped::new(plant);
    let plant_node = format!("plant-{instance}");
    wait_until("the plant's node", || {
        bus::domain::live_nodes(&instance)
            .iter()
            .any(|n| n.name == plant_node && n.pid == plant.id())
    });
    assert!(!domain_entries(&instance).is_empty());
    let mut plant = plant.take();
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(plant.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    assert_eq!(plant.wait().unwrap().code(), Some(0));
    assert_eq!(domain_entries(&instance), Vec::<std::path::PathBuf>::new());

    let instance = unique_instance("clean-launch");
    let out = launch_command(&cfg, &instance, &dir.join("run"))
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(domain_entries(&instance), Vec::<std::path::PathBuf>::new());
}

/// A process that panics with its ports open, and a thread of it (a bench's responder) still
/// holding a node: its guard, dropped while the main thread unwinds, removes everything.
#[test]
fn a_process_that_panics_midway_leaves_nothing_of_its_instance() {
    let instance = unique_instance("panic-midway");
    let out = child("child_panics_with_its_ports_open", &instance);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(101), "{stdout}{stderr}");
    assert!(
        stdout.contains("midway, with the ports open")
            || stderr.contains("midway, with the ports open"),
        "{stdout}{stderr}"
    );
    assert_eq!(domain_entries(&instance), Vec::<std::path::PathBuf>::new());
}

#[test]
#[ignore = "a child process of a_process_that_panics_midway_leaves_nothing_of_its_instance"]
fn child_panics_with_its_ports_open() {
    let instance = child_instance();
    let _domain = bus::DomainGuard::new(&instance).unwrap();
    let node = bus::node(&instance, "controller").unwrap();
    let samples = bus::sample_service(&node, &instance).unwrap();
    let _sub = samples.subscriber_builder().create().unwrap();
    // A responder thread with a node and a publisher, never stopped.
    let up = Arc::new(AtomicBool::new(false));
    let (i2, up2) = (instance.clone(), up.clone());
    std::thread::spawn(move || {
        let node = bus::node(&i2, "plant").unwrap();
        let s = bus::sample_service(&node, &i2).unwrap();
        let _p = s.publisher_builder().create().unwrap();
        up2.store(true, Ordering::Release);
        loop {
            std::thread::park();
        }
    });
    wait_until("the responder's ports", || up.load(Ordering::Acquire));
    assert!(domain_entries(&instance).len() > 5);
    assert_eq!(bus::domain::live_nodes(&instance).len(), 2);
    panic!("midway, with the ports open");
}

/// A bench's use (two threads of one process, round trips over the bus's services, the guard
/// around them), as `controller/benches/bus.rs`, in a process of its own: nothing is left.
#[test]
fn a_bench_like_run_leaves_nothing_of_its_instance() {
    let instance = unique_instance("bench-like");
    let out = child("child_bench_round_trips", &instance);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(domain_entries(&instance), Vec::<std::path::PathBuf>::new());
}

#[test]
#[ignore = "a child process of a_bench_like_run_leaves_nothing_of_its_instance"]
fn child_bench_round_trips() {
    let instance = child_instance();
    let _domain = bus::DomainGuard::new(&instance).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(AtomicBool::new(false));
    let (stop2, ready2, i2) = (stop.clone(), ready.clone(), instance.clone());
    let responder = std::thread::spawn(move || {
        let node = bus::node(&i2, "bench-plant").unwrap();
        let s = bus::sample_service(&node, &i2).unwrap();
        let c = bus::command_service(&node, &i2).unwrap();
        let sub = s.subscriber_builder().create().unwrap();
        let publ = c.publisher_builder().create().unwrap();
        ready2.store(true, Ordering::Release);
        while !stop2.load(Ordering::Relaxed) {
            if let Some(smp) = sub.receive().unwrap() {
                publ.send_copy(msgs::ActuatorCommand {
                    answers_sample_seq: smp.seq,
                    ..Default::default()
                })
                .unwrap();
            }
        }
    });
    wait_until("the responder", || ready.load(Ordering::Acquire));
    let node = bus::node(&instance, "bench-controller").unwrap();
    let s = bus::sample_service(&node, &instance).unwrap();
    let c = bus::command_service(&node, &instance).unwrap();
    let publ = s.publisher_builder().create().unwrap();
    let sub = c.subscriber_builder().create().unwrap();
    for seq in 1..=1000u64 {
        publ.send_copy(msgs::PlantSample {
            seq,
            ..Default::default()
        })
        .unwrap();
        let since = Instant::now();
        loop {
            if let Some(cmd) = sub.receive().unwrap()
                && cmd.answers_sample_seq == seq
            {
                break;
            }
            assert!(
                since.elapsed() < Duration::from_secs(10),
                "round trip {seq}"
            );
        }
    }
    stop.store(true, Ordering::Relaxed);
    responder.join().unwrap();
}

/// SIGINT (and SIGTERM) to `controller run` while it waits for a plant that is not there:
/// exit 130 (143), a sentence, nothing of the instance left.
#[test]
fn a_signal_while_the_controller_waits_for_the_bus_exits_128_plus_n() {
    for (sig, code, name) in [
        (nix::sys::signal::Signal::SIGINT, 130, "SIGINT"),
        (nix::sys::signal::Signal::SIGTERM, 143, "SIGTERM"),
    ] {
        let instance = unique_instance("sigint-wait");
        let dir = scratch_dir(&instance);
        for mode in [LOCKSTEP, REALTIME] {
            let cfg = write(
                &dir,
                "pair.toml",
                &arm_config(mode, "300ms", "bus_timeout = \"60s\""),
            );
            let mut run = Command::new(&binaries().controller)
                .args(["run", "--instance", &instance, "--config"])
                .arg(&cfg)
                .arg("--out")
                .arg(dir.join("run"))
                .env("RUST_LOG", "info")
                .env("XDG_RUNTIME_DIR", &dir)
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            let rest = stderr_until(&mut run, "waiting for the plant of the instance");
            // Its loop's node is up (the wait is the bus's, not the start's).
            wait_until("the controller's node", || {
                !bus::domain::live_nodes(&instance).is_empty()
            });
            nix::sys::signal::kill(nix::unistd::Pid::from_raw(run.id() as i32), sig).unwrap();
            let status = run.wait().unwrap();
            let stderr = rest.join().unwrap();
            assert_eq!(status.code(), Some(code), "{stderr}");
            assert!(
                stderr.contains(&format!(
                    "controller: stopped by {name} while waiting for the plant of instance \"{instance}\" on the bus"
                )),
                "{stderr}"
            );
            assert_eq!(domain_entries(&instance), Vec::<std::path::PathBuf>::new());
            assert!(!dir.join("run").join("trace.csv").exists(), "nothing ran");
        }
    }
}

/// Two plants on one instance: the second waits for the first's port; SIGINT while it waits
/// is exit 130 with a sentence; one left to wait gives up after 10 s naming the first's pid.
#[test]
fn a_second_plant_on_an_instance_names_the_first_s_pid_or_exits_130_on_sigint() {
    let instance = unique_instance("two-plants");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "300ms", ""));
    let plant = |log: &str| {
        Command::new(&binaries().plant_sim)
            .args(["run", "--instance", &instance, "--config"])
            .arg(&cfg)
            .env("RUST_LOG", log)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let first = Reaped::new(plant("warn"));
    let first_node = format!("plant-{instance}");
    wait_until("the first plant's step server", || {
        bus::domain::live_nodes(&instance)
            .iter()
            .any(|n| n.name == first_node && n.pid == first.id())
    });
    // Its node is up; its server follows at once (wait for the port, not just the node).
    std::thread::sleep(Duration::from_millis(300));
    let mut waiting = plant("warn");
    let mut interrupted = plant("warn");
    let rest_w = stderr_until(&mut waiting, "a previous plant of this instance holds");
    let rest_i = stderr_until(&mut interrupted, "a previous plant of this instance holds");
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(interrupted.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let status = interrupted.wait().unwrap();
    let stderr = rest_i.join().unwrap();
    assert_eq!(status.code(), Some(130), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "plant-sim: stopped while waiting for a previous plant of instance \"{instance}\" to give up its step server (by signal 2); nothing was served"
        )),
        "{stderr}"
    );
    let status = waiting.wait().unwrap();
    let stderr = rest_w.join().unwrap();
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "instance \"{instance}\" is in use by pid {} (plant-{instance}): the step server is another plant's still after 10 s",
            first.id()
        )),
        "{stderr}"
    );
    drop(first);
    wait_until("the first plant's files gone", || {
        domain_entries(&instance).is_empty()
    });
}

/// A file of uid 65534 planted under the instance's prefix in /dev/shm (the domain's global
/// management segment, the name iceoryx2 gives it): `launch` refuses before anything runs,
/// naming the file and its owner, and leaves the file as it is.
#[test]
fn a_file_of_another_user_under_the_instance_prefix_is_refused_and_left() {
    assert!(
        nix::unistd::geteuid().is_root(),
        "this test plants a file of another uid: it runs as root (as CI does)"
    );
    let instance = unique_instance("planted");
    let dir = scratch_dir(&instance);
    let planted = std::path::PathBuf::from(format!(
        "/dev/shm/rctl_{instance}_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt"
    ));
    std::fs::write(&planted, b"not iceoryx2's").unwrap();
    nix::unistd::chown(
        &planted,
        Some(nix::unistd::Uid::from_raw(65534)),
        Some(nix::unistd::Gid::from_raw(65534)),
    )
    .unwrap();
    // Removed at the end whatever happens.
    struct Remove(std::path::PathBuf);
    impl Drop for Remove {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }
    let _remove = Remove(planted.clone());
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "300ms", ""));
    let out = launch_command(&cfg, &instance, &dir.join("run"))
        .env("XDG_RUNTIME_DIR", &dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "instance \"{instance}\" cannot be used: {} belongs to uid 65534, not to this user (uid 0)",
            planted.display()
        )),
        "{stderr}"
    );
    assert!(!dir.join("run").join("trace.csv").exists(), "nothing ran");
    // Left as it was, and nothing else of the instance made.
    let meta = std::fs::metadata(&planted).unwrap();
    assert_eq!(std::os::unix::fs::MetadataExt::uid(&meta), 65534);
    assert_eq!(std::fs::read(&planted).unwrap(), b"not iceoryx2's");
    assert_eq!(domain_entries(&instance), vec![planted.clone()]);
    drop(_remove);
    assert!(domain_entries(&instance).is_empty());
}

/// 16 × (launch, `kill -9` of it and its plant (its process group) within their first
/// ~150 ms: while they make their iceoryx2 services), then a launch on the same instance: it
/// recovers on its own (what the killed ones left, half-made services included, is removed
/// once no process of the instance is alive) and runs to its end, and nothing of the instance
/// is left. (After a `kill -9` of the daemon alone its plant stops on its parent's death; a
/// spawned plant leaves the sweep to its daemon, here to the next launch.)
#[test]
fn a_launch_after_kill_9_at_service_creation_recovers_without_manual_cleanup() {
    use std::os::unix::process::CommandExt;
    let instance = unique_instance("kill9-create");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(REALTIME, "300ms", ""));
    let mut left_after_kill = 0;
    for i in 0..16u64 {
        let mut daemon = launch_command(&cfg, &instance, &dir.join(format!("run{i}")))
            .env("XDG_RUNTIME_DIR", &dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()
            .unwrap();
        // Spread over the start: the daemon's and its plant's node and service creation.
        std::thread::sleep(Duration::from_millis(10 + 9 * i));
        let group = nix::unistd::Pid::from_raw(daemon.id() as i32);
        nix::sys::signal::killpg(group, nix::sys::signal::Signal::SIGKILL).unwrap();
        let _ = daemon.wait();
        wait_until("the killed plant gone", || {
            bus::domain::live_nodes(&instance).is_empty()
        });
        left_after_kill += usize::from(!domain_entries(&instance).is_empty());
    }
    eprintln!("{left_after_kill} of 16 kills left files of the instance");
    let out = launch_command(&cfg, &instance, &dir.join("last"))
        .env("XDG_RUNTIME_DIR", &dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("last/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["outcome"], "completed", "{summary}");
    // The plants of the killed daemons stop on their parent's death; then nothing is left.
    wait_until("the instance's files gone", || {
        bus::domain::live_nodes(&instance).is_empty() && domain_entries(&instance).is_empty()
    });
}

/// A service left half made, as iceoryx2 leaves it when its maker is killed between making its
/// static config and finishing it (the file still at its initial mode 0600, not 0400): opening
/// it fails after the settle time with a sentence saying so and what to do, and the next launch
/// on the instance removes it (no process of the instance is alive) and runs.
#[test]
fn a_service_left_half_made_is_said_as_such_and_removed_by_the_next_launch() {
    use std::os::unix::fs::PermissionsExt;
    let instance = unique_instance("half-made");
    let dir = scratch_dir(&instance);
    let services = bus::domain::root_dir().join("services");
    let prefix = format!("rctl_{instance}_");
    let of_instance = || -> Vec<std::path::PathBuf> {
        std::fs::read_dir(&services)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .map(|e| e.path())
            .collect()
    };
    // The step service's static config file, by its name: made once, then gone with its node.
    let file = {
        let node = bus::node(&instance, "probe").unwrap();
        let _step = bus::step_service(&node, &instance).unwrap();
        let files = of_instance();
        assert_eq!(files.len(), 1, "{files:?}");
        files[0].clone()
    };
    assert!(bus::domain::sweep(&instance).is_ok());
    assert!(of_instance().is_empty());
    std::fs::write(&file, b"half").unwrap();
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600)).unwrap();

    let node = bus::node(&instance, "probe").unwrap();
    let e = bus::step_service(&node, &instance).expect_err("a half-made service");
    let said = e.to_string();
    assert!(
        said.starts_with(&format!(
            "cannot open service robotctl/{instance}/step: instance \"{instance}\" has this service half made: a process of the instance died while making it (killed at its start), and no process of the instance is alive; with no process of the instance running, `controller launch --instance {instance}` removes its leftovers"
        )),
        "{said}"
    );
    assert!(said.contains("(iceoryx2: "), "{said}");
    drop(node);

    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "300ms", ""));
    let out = launch_command(&cfg, &instance, &dir.join("run"))
        .env("XDG_RUNTIME_DIR", &dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(!file.exists());
    assert_eq!(domain_entries(&instance), Vec::<std::path::PathBuf>::new());
}

/// A plant run by another user (uid 65534) while iceoryx2's folder /tmp/iceoryx2 is root's
/// with mode 0750 (as iceoryx2 makes it): refused with a sentence naming the folder, its owner
/// and mode and what to do, not iceoryx2's bare `InternalError`; nothing of the instance is
/// left.
#[test]
fn a_plant_of_another_user_is_told_whose_tmp_iceoryx2_it_is() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    use std::os::unix::process::CommandExt;
    assert!(
        nix::unistd::geteuid().is_root(),
        "this test runs a process as another uid: it runs as root (as CI does)"
    );
    let instance = unique_instance("other-user");
    // iceoryx2's folder exists, root's (a node of this process makes it where it is absent).
    drop(bus::node(&instance, "probe").unwrap());
    bus::domain::sweep(&instance).unwrap();
    let root = bus::domain::root_dir();
    let meta = std::fs::metadata(&root).unwrap();
    assert_eq!(meta.uid(), 0);
    let mode = meta.permissions().mode() & 0o7777;
    assert_eq!(mode & 0o002, 0, "{} is open to everyone", root.display());
    let dir = scratch_dir(&instance);
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "300ms", ""));
    let plant_sim = pair_tests::copy_for_other_users(&binaries().plant_sim, &dir);
    let out = pair_tests::output_when_not_busy(
        Command::new(&plant_sim)
            .args(["run", "--instance", &instance, "--config"])
            .arg(&cfg)
            .env("RUST_LOG", "warn")
            .current_dir("/")
            .uid(65534)
            .gid(65534),
    );
    let _ = std::fs::remove_file(&plant_sim);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "{} belongs to uid 0, not to this user (uid 65534), with mode {mode:04o}: iceoryx2 keeps the files of every program's domains there; ask uid 0 to remove it",
            root.display()
        )),
        "{stderr}"
    );
    assert_eq!(domain_entries(&instance), Vec::<std::path::PathBuf>::new());
}
