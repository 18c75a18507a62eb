//! The fleet bridge across processes, on loopback only: Zenoh in peer mode, multicast and
//! gossip scouting off, explicit `tcp/127.0.0.1:PORT` endpoints. Each test has its own
//! `XDG_RUNTIME_DIR` (so its bridge sees its own pairs only), its own ports and its own host
//! name in the keys.

use pair_tests::{Reaped, binaries, scratch_dir, unique_instance, wait_for, workspace_root, write};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

/// A free TCP port on loopback (bound and released: a tiny race, retried by the caller's wait).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The bridge's Zenoh config (listening on `port`) and a client's (connecting to it).
fn zenoh_configs(dir: &Path, port: u16) -> (PathBuf, PathBuf) {
    let scouting = "scouting: { multicast: { enabled: false }, gossip: { enabled: false } }";
    let bridge = write(
        dir,
        "bridge.json5",
        &format!(
            "{{ mode: \"peer\", listen: {{ endpoints: [\"tcp/127.0.0.1:{port}\"] }}, connect: {{ endpoints: [] }}, {scouting} }}\n"
        ),
    );
    let client = write(
        dir,
        "client.json5",
        &format!(
            "{{ mode: \"peer\", listen: {{ endpoints: [] }}, connect: {{ endpoints: [\"tcp/127.0.0.1:{port}\"] }}, {scouting} }}\n"
        ),
    );
    (bridge, client)
}

/// The X-Y tracker with its three periods (60, 100, 200 ms) in lock-step, its table in `dir`.
fn pair_config(dir: &Path) -> PathBuf {
    let text =
        std::fs::read_to_string(workspace_root().join("configs/xy-tracker-100ms.toml")).unwrap();
    let text = text.replace(
        "table = \"../tables/xy-tracker.rctl\"",
        "table = \"table.rctl\"",
    );
    assert!(text.contains("table = \"table.rctl\""));
    write(dir, "pair.toml", &text)
}

/// A daemon waiting for `arm` and staying, its socket under `xdg`.
fn daemon(xdg: &Path, cfg: &Path, instance: &str, run: &Path) -> Reaped {
    let b = binaries();
    let mut c = Command::new(&b.controller);
    c.env("XDG_RUNTIME_DIR", xdg)
        .args(["launch", "--wait", "--stay", "--config"])
        .arg(cfg)
        .args(["--instance", instance, "--json", "--out"])
        .arg(run)
        .arg("--plant-bin")
        .arg(&b.plant_sim)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    Reaped::new(c.spawn().unwrap())
}

/// A bridge, its log in `<xdg>/../bridge-<host>-<n>.log` (a file: a pipe nobody reads would
/// block its writes once full).
fn bridge(xdg: &Path, cfg: &Path, host: &str, extra: &[&str]) -> Reaped {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let log = std::fs::File::create(xdg.with_file_name(format!("bridge-{host}-{n}.log"))).unwrap();
    let mut c = Command::new(&binaries().bridge);
    c.env("XDG_RUNTIME_DIR", xdg)
        .args(["serve", "--zenoh-config"])
        .arg(cfg)
        .args(["--host", host])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(log);
    Reaped::new(c.spawn().unwrap())
}

/// `robotctl-bridge` as a client, its stdout parsed as JSON (with its stderr on failure).
fn client_json(args: &[&str]) -> (bool, Value, String) {
    let o = Command::new(&binaries().bridge)
        .args(args)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    let v = serde_json::from_str(text.trim()).unwrap_or(Value::Null);
    (o.status.success(), v, stderr)
}

fn fleet(client: &Path) -> Value {
    let (_, v, _) = client_json(&[
        "fleet",
        "--json",
        "--timeout",
        "2s",
        "--zenoh-config",
        client.to_str().unwrap(),
    ]);
    v
}

fn remote_ctl(client: &Path, pair: &str, args: &[&str]) -> Value {
    let mut all = vec![
        "ctl",
        "--json",
        "--timeout",
        "5s",
        "--zenoh-config",
        client.to_str().unwrap(),
        pair,
    ];
    all.extend_from_slice(args);
    let (_, v, stderr) = client_json(&all);
    assert!(v.is_object(), "ctl {args:?} through the bridge: {stderr}");
    v
}

/// `controller ctl` on the daemon's own socket (the bridge not involved).
fn local_status(xdg: &Path, instance: &str) -> Value {
    let o = Command::new(&binaries().controller)
        .env("XDG_RUNTIME_DIR", xdg)
        .args(["ctl", "--json", "--instance", instance, "status"])
        .output()
        .unwrap();
    let v: Value =
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap_or(Value::Null);
    assert_eq!(v["ok"], true, "{v} {}", String::from_utf8_lossy(&o.stderr));
    v["result"].clone()
}

fn stop(xdg: &Path, instance: &str, daemon: Reaped) {
    let o = Command::new(&binaries().controller)
        .env("XDG_RUNTIME_DIR", xdg)
        .args(["ctl", "--json", "--instance", instance, "stop"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = daemon.take().wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{instance}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn listed<'a>(fleet: &'a Value, instance: &str) -> Option<&'a Value> {
    fleet.as_array()?.iter().find(|p| p["instance"] == instance)
}

/// A bridge started before its pairs finds them; a client lists both, swaps one's period and
/// sees the swap in its status; the bridge killed leaves both pairs running, untripped.
#[test]
fn a_client_lists_two_pairs_swaps_one_and_a_killed_bridge_leaves_them_running() {
    let name = unique_instance("bridge");
    let dir = scratch_dir(&name);
    let xdg = dir.join("xdg");
    std::fs::create_dir_all(&xdg).unwrap();
    let port = free_port();
    let (bcfg, ccfg) = zenoh_configs(&dir, port);
    let host = format!("host-{name}");
    // The bridge first: the pairs start after it.
    let mut served = bridge(&xdg, &bcfg, &host, &["--allow-insecure"]);
    let cfg = pair_config(&dir);
    let (a, b) = (format!("{name}-a"), format!("{name}-b"));
    let pa = daemon(&xdg, &cfg, &a, &dir.join("run-a"));
    // The second after the first designed the table they share.
    wait_for("pair a's socket", Duration::from_secs(120), || {
        pair_tests::socket_in(Some(&xdg), &a).exists()
    });
    let pb = daemon(&xdg, &cfg, &b, &dir.join("run-b"));
    let mut f = Value::Null;
    wait_for(
        "the fleet lists both pairs",
        Duration::from_secs(60),
        || {
            f = fleet(&ccfg);
            listed(&f, &a).is_some() && listed(&f, &b).is_some()
        },
    );
    for inst in [&a, &b] {
        let p = listed(&f, inst).unwrap();
        assert_eq!(p["host"], host.as_str(), "{p}");
        assert_eq!(p["model"], "xy-table", "{p}");
        assert_eq!(p["state"], "disarmed", "{p}");
        assert_eq!(p["period_s"], 0.1, "{p}");
        assert_eq!(p["trips"], 0, "{p}");
        assert_eq!(p["ctl"], "insecure-loopback", "{p}");
    }

    // A swap of pair a through the bridge, seen in its status (both the daemon's, through the
    // bridge's ctl, and the bridge's own publication in the fleet).
    let pair_a = format!("{host}/{a}");
    let r = remote_ctl(&ccfg, &pair_a, &["set-period", "60ms"]);
    assert_eq!(r["ok"], true, "{r}");
    wait_for("the swap in a's status", Duration::from_secs(20), || {
        remote_ctl(&ccfg, &pair_a, &["status"])["result"]["period_s"] == 0.06
    });
    wait_for("the swap in the fleet", Duration::from_secs(20), || {
        let f = fleet(&ccfg);
        listed(&f, &a).is_some_and(|p| p["period_s"] == 0.06)
            && listed(&f, &b).is_some_and(|p| p["period_s"] == 0.1)
    });
    // A request the daemon refuses comes back as the daemon's refusal.
    let r = remote_ctl(&ccfg, &pair_a, &["set-period", "70ms"]);
    assert_eq!(r["ok"], false, "{r}");
    assert_eq!(r["error"]["code"], "unavailable_period", "{r}");
    // A pair the bridge does not serve.
    let r = remote_ctl(&ccfg, &format!("{host}/nobody"), &["status"]);
    assert_eq!(r["error"]["code"], "no_such_pair", "{r}");

    // The bridge killed: the pairs run on, untripped.
    let before: Vec<u64> = [&a, &b]
        .iter()
        .map(|i| local_status(&xdg, i)["counters"]["ticks"].as_u64().unwrap())
        .collect();
    let pid = nix::unistd::Pid::from_raw(served.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGKILL).unwrap();
    let _ = served.take().wait();
    std::thread::sleep(Duration::from_millis(500));
    for (i, inst) in [&a, &b].iter().enumerate() {
        wait_for("the pair ticking on", Duration::from_secs(20), || {
            local_status(&xdg, inst)["counters"]["ticks"].as_u64() > Some(before[i] + 5)
        });
        let s = local_status(&xdg, inst);
        assert_eq!(s["state"], "disarmed", "{s}");
        assert_eq!(s["counters"]["trips"], 0, "{s}");
        assert_eq!(s["trip_reason"], Value::Null, "{s}");
    }
    // A new bridge takes the running pairs up again.
    served = bridge(&xdg, &bcfg, &host, &["--allow-insecure", "--read-only"]);
    wait_for("the new bridge lists both", Duration::from_secs(60), || {
        let f = fleet(&ccfg);
        listed(&f, &a)
            .is_some_and(|p| p["period_s"] == 0.06 && p["ctl"] == "insecure-loopback read-only")
            && listed(&f, &b).is_some()
    });
    // Read-only: status answers, a swap is refused.
    assert_eq!(remote_ctl(&ccfg, &pair_a, &["status"])["ok"], true);
    let r = remote_ctl(&ccfg, &pair_a, &["set-period", "100ms"]);
    assert_eq!(r["error"]["code"], "read_only", "{r}");
    // A pair that stops is withdrawn.
    stop(&xdg, &b, pb);
    wait_for("b withdrawn", Duration::from_secs(20), || {
        let f = fleet(&ccfg);
        listed(&f, &a).is_some() && listed(&f, &b).is_none()
    });
    stop(&xdg, &a, pa);
    drop(served);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Without TLS client certificates and without `--allow-insecure`, the bridge publishes but
/// refuses every ctl request, saying why; with `--allow-insecure` on an address off loopback it
/// does not start.
#[test]
fn ctl_is_withheld_without_mutual_tls_and_insecure_is_loopback_only() {
    let name = unique_instance("bridge-sec");
    let dir = scratch_dir(&name);
    let xdg = dir.join("xdg");
    std::fs::create_dir_all(&xdg).unwrap();
    let port = free_port();
    let (bcfg, ccfg) = zenoh_configs(&dir, port);
    let host = format!("host-{name}");
    let _served = bridge(&xdg, &bcfg, &host, &[]);
    // Retried while the bridge starts (Zenoh retries a failed connect after a second or more).
    let mut r = Value::Null;
    wait_for("the bridge's ctl", Duration::from_secs(60), || {
        let (_, v, _) = client_json(&[
            "ctl",
            "--json",
            "--timeout",
            "3s",
            "--zenoh-config",
            ccfg.to_str().unwrap(),
            &format!("{host}/any"),
            "status",
        ]);
        r = v;
        r.is_object()
    });
    assert_eq!(r["ok"], false, "{r}");
    assert_eq!(r["error"]["code"], "ctl_not_served", "{r}");
    let why = r["error"]["message"].as_str().unwrap();
    assert!(why.contains("TLS with client certificates"), "{why}");

    let wide = write(
        &dir,
        "wide.json5",
        "{ mode: \"peer\", listen: { endpoints: [\"tcp/0.0.0.0:0\"] }, scouting: { multicast: { enabled: false }, gossip: { enabled: false } } }\n",
    );
    let o = Command::new(&binaries().bridge)
        .env("XDG_RUNTIME_DIR", &xdg)
        .args(["serve", "--allow-insecure", "--zenoh-config"])
        .arg(&wide)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("tcp/0.0.0.0:0") && e.contains("wide.json5") && e.contains("loopback"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
