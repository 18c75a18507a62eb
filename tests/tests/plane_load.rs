//! The control plane under load, across processes (issue 21, item 7): connections past the
//! daemon's cap, a `stats` flood past its rate limits, the size of `stats`, and the scheduling
//! of the daemon's threads against both loops. The deadline misses a flood adds are
//! `scripts/plane-flood.sh`'s figure, not asserted here.

use pair_tests::*;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

/// The default config (real time, SCHED_FIFO 80 where permitted) in a scratch directory of
/// the test's own (its table designed there).
fn default_config(instance: &str) -> PathBuf {
    let dir = scratch_dir(instance);
    let text = std::fs::read_to_string(workspace_root().join("configs/default.toml"))
        .unwrap()
        .replace("\"../tables/default.rctl\"", "\"table.rctl\"");
    assert!(text.contains("\"table.rctl\""));
    write(&dir, "default.toml", &text)
}

/// `launch --stay` of the default config in the background.
/// The daemon, stopped and reaped if the test fails before it waits for it (it holds its final
/// point with `--stay` until told).
fn daemon(cfg: &Path, instance: &str) -> pair_tests::Reaped {
    pair_tests::Reaped::new(
        launch_command(cfg, instance, &cfg.with_file_name("run"))
            .arg("--stay")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    )
}

/// One connection to the daemon.
struct Conn(BufReader<UnixStream>);

impl Conn {
    fn open(instance: &str) -> Self {
        let s = UnixStream::connect(socket(instance)).unwrap();
        // Generous: on a loaded machine the plane, at nice 10, waits behind every nice-0 process.
        s.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
        Self(BufReader::new(s))
    }

    fn send(&mut self, line: &str) {
        self.0.get_mut().write_all(line.as_bytes()).unwrap();
        self.0.get_mut().write_all(b"\n").unwrap();
    }

    /// One reply line: its bytes (without the newline) and its JSON.
    fn read(&mut self) -> (usize, serde_json::Value) {
        let mut reply = String::new();
        self.0.read_line(&mut reply).unwrap();
        let v = serde_json::from_str(&reply).unwrap_or_else(|e| panic!("{e}: {reply:?}"));
        (reply.trim_end().len(), v)
    }

    fn ask(&mut self, line: &str) -> (usize, serde_json::Value) {
        self.send(line);
        self.read()
    }
}

/// The test's requests outside the flood, and the rate-limit refusals they got (the daemon
/// counts those too).
struct Asker {
    instance: String,
    refused: u64,
}

impl Asker {
    /// A request on a connection of its own; `Some(result)` when answered `ok`.
    fn ask(&mut self, line: &str) -> Option<serde_json::Value> {
        let (_, v) = Conn::open(&self.instance).ask(line);
        if v["error"]["code"] == "rate_limited" {
            self.refused += 1;
        }
        (v["ok"] == true).then(|| v["result"].clone())
    }

    fn status(&mut self) -> Option<serde_json::Value> {
        self.ask(r#"{"id": 1, "req": "status"}"#)
    }
}

const STATS: &str = r#"{"id": 2, "req": "stats"}"#;
/// Request lines each held connection sends at once in the flood.
const FLOOD_PER_CONNECTION: usize = 300;
/// Connections tried past the cap.
const OVER_CAP: usize = 4;
/// Request lines one connection sends at once, past its own limit (burst 100, 200/s; after a
/// refusal the daemon reads the connection again 5 ms later).
const ONE_CONNECTION_LINES: usize = 400;

/// The replies to a flood: answered, refused (of them by the daemon-wide limit), the largest
/// answer in bytes.
#[derive(Debug, Default)]
struct Tally {
    ok: u64,
    refused: u64,
    daemon_wide: u64,
    largest: usize,
}

impl Tally {
    fn add(&mut self, o: Tally) {
        self.ok += o.ok;
        self.refused += o.refused;
        self.daemon_wide += o.daemon_wide;
        self.largest = self.largest.max(o.largest);
    }
}

/// `n` `stats` lines sent at once on `c`, then their `n` replies read: each answered without
/// the buckets, or refused by one of the two rate limits with its sentence.
fn flood(mut c: Conn, n: usize) -> Tally {
    let lines = format!("{STATS}\n").repeat(n);
    c.0.get_mut().write_all(lines.as_bytes()).unwrap();
    let mut t = Tally::default();
    for _ in 0..n {
        let (bytes, v) = c.read();
        if v["ok"] == true {
            t.ok += 1;
            t.largest = t.largest.max(bytes);
            assert!(v["result"]["stats"].get("histograms").is_none(), "{v}");
        } else {
            assert_eq!(v["error"]["code"], "rate_limited", "{v}");
            let m = v["error"]["message"].as_str().unwrap();
            t.refused += 1;
            if m.contains("more than 2000 requests per second on all connections together") {
                t.daemon_wide += 1;
            } else {
                assert_eq!(m, "more than 200 requests per second on this connection");
            }
        }
    }
    t
}

#[test]
fn a_stats_flood_past_the_limits_trips_nothing_and_its_refusals_are_counted() {
    let instance = unique_instance("plane-load");
    let cfg = default_config(&instance);
    let child = daemon(&cfg, &instance);
    let mut asker = Asker {
        instance: instance.clone(),
        refused: 0,
    };
    pair_tests::wait_for("the socket", Duration::from_secs(60), || {
        socket(&instance).exists()
    });
    pair_tests::wait_for(
        "the loop and a stats snapshot",
        Duration::from_secs(30),
        || {
            asker
                .status()
                .is_some_and(|s| s["counters"]["ticks"].as_u64() > Some(5))
                && asker.ask(STATS).is_some_and(|s| !s["stats"].is_null())
        },
    );
    let limits = asker.status().unwrap()["plane"]["limits"].clone();
    let cap = limits["connections"].as_u64().unwrap() as usize;
    assert_eq!(cap, 16, "{limits}");

    // The default reply is the percentiles and scalars, the buckets only when asked.
    let (bytes, v) = Conn::open(&instance).ask(STATS);
    assert_eq!(v["ok"], true, "{v}");
    let stats = &v["result"]["stats"];
    assert!(bytes < 8 * 1024, "default stats is {bytes} bytes: {v}");
    assert!(stats["percentiles_us"]["round_trip"].is_object(), "{v}");
    assert!(stats["records"].as_u64() > Some(0), "{v}");
    assert!(
        stats.get("histograms").is_none(),
        "no buckets by default: {v}"
    );
    let (big, v) =
        Conn::open(&instance).ask(r#"{"id": 3, "req": "stats", "args": {"buckets": true}}"#);
    let figures = &v["result"]["stats"]["histograms"]["figures"];
    assert_eq!(figures.as_object().map(|f| f.len()), Some(6), "{v}");
    assert!(
        figures["round_trip"]
            .as_array()
            .is_some_and(|b| !b.is_empty()),
        "{v}"
    );
    assert!(big > bytes, "{big} bytes with the buckets, {bytes} without");
    // `ctl stats buckets` asks for them.
    let o = std::process::Command::new(&binaries().controller)
        .args(["ctl", "--json", "--instance", &instance, "stats", "buckets"])
        .output()
        .unwrap();
    assert_ok(&o, "ctl stats buckets");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        v["result"]["stats"]["histograms"]["figures"].is_object(),
        "{v}"
    );

    // The cap: `cap` connections held (each answered once, so each is accepted and open)...
    let mut held: Vec<Conn> = (0..cap)
        .map(|i| {
            let mut c = Conn::open(&instance);
            let (_, v) = c.ask(r#"{"id": 4, "req": "status"}"#);
            assert!(
                v["ok"] == true || v["error"]["code"] == "rate_limited",
                "connection {i}: {v}"
            );
            if v["ok"] != true {
                asker.refused += 1;
            }
            c
        })
        .collect();
    // ...and the next ones are refused at accept with one reply, then closed.
    for i in 0..OVER_CAP {
        let mut c = Conn::open(&instance);
        let (_, v) = c.read();
        assert_eq!(v["ok"], false, "over the cap {i}: {v}");
        assert_eq!(v["error"]["code"], "too_many_connections", "{v}");
        let m = v["error"]["message"].as_str().unwrap();
        assert!(
            m.contains("16 control-plane connections open") && m.contains("closed"),
            "{m}"
        );
        let mut rest = String::new();
        assert_eq!(
            c.0.read_line(&mut rest).unwrap_or(0),
            0,
            "then closed: {rest:?}"
        );
    }

    // `ctl` over the cap says the daemon's sentence (its write may meet the closed socket).
    let o = std::process::Command::new(&binaries().controller)
        .args(["ctl", "--instance", &instance, "status"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && err.contains("status refused (too_many_connections): the daemon has 16"),
        "{err}"
    );

    // The flood: every held connection sends its lines at once, then reads its replies.
    let floods: Vec<_> = held
        .drain(..)
        .map(|c| std::thread::spawn(move || flood(c, FLOOD_PER_CONNECTION)))
        .collect();
    let mut t = Tally::default();
    for f in floods {
        t.add(f.join().unwrap());
    }
    let Tally {
        ok,
        refused,
        daemon_wide,
        largest,
    } = t;
    assert_eq!(ok + refused, (cap * FLOOD_PER_CONNECTION) as u64);
    assert!(largest < 8 * 1024, "a flood reply of {largest} bytes");

    // A normal `status` answers once the flood's connections are closed; the pair is fine.
    let mut st = serde_json::Value::Null;
    pair_tests::wait_for(
        "the flood's connections to close",
        Duration::from_secs(10),
        || match asker.status() {
            Some(s) if s["plane"]["connections"] == 1 => {
                st = s;
                true
            }
            _ => false,
        },
    );
    assert_ne!(st["state"], "tripped", "{st}");
    // One connection past its own limit: many lines at once, refused past its burst unless
    // the plane is slower than the limit itself.
    let one = flood(Conn::open(&instance), ONE_CONNECTION_LINES);
    assert!(
        one.refused > 0,
        "{ONE_CONNECTION_LINES} lines at once on one connection: {one:?}"
    );
    assert_eq!(one.ok + one.refused, ONE_CONNECTION_LINES as u64);
    let refused = refused + one.refused;
    let daemon_wide = daemon_wide + one.daemon_wide;
    pair_tests::wait_for(
        "the connection to close",
        Duration::from_secs(10),
        || match asker.status() {
            Some(s) if s["plane"]["connections"] == 1 => {
                st = s;
                true
            }
            _ => false,
        },
    );
    let plane = &st["plane"];
    assert_eq!(
        plane["connections_refused"],
        OVER_CAP as u64 + 1,
        "and ctl's: {plane}"
    );
    assert_eq!(
        plane["requests_refused"].as_u64(),
        Some(refused + asker.refused),
        "every refusal the clients got is counted: {plane}"
    );
    // The daemon-wide refusals: the flood's, and maybe some of the test's own looks.
    let daemon_counted = plane["requests_refused_daemon"].as_u64().unwrap();
    assert!(
        (daemon_wide..=daemon_wide + asker.refused).contains(&daemon_counted),
        "{daemon_wide} daemon-wide refusals seen: {plane}"
    );
    assert!(
        plane["requests"].as_u64()
            >= Some((cap * FLOOD_PER_CONNECTION + ONE_CONNECTION_LINES) as u64),
        "{plane}"
    );
    eprintln!(
        "flood of {} stats lines on {cap} connections: {ok} answered, {} refused; {ONE_CONNECTION_LINES} on one: {} answered, {} refused; {daemon_wide} of the refusals by the daemon-wide limit; {} connections over the cap refused; plane {plane}",
        cap * FLOOD_PER_CONNECTION,
        refused - one.refused,
        one.ok,
        one.refused,
        OVER_CAP + 1
    );

    // The motion runs to its end (holding: `--stay`), then `stop`.
    pair_tests::wait_for("the end of the motion", Duration::from_secs(30), || {
        asker.status().is_some_and(|s| {
            assert_ne!(s["state"], "tripped", "{s}");
            s["state"] == "holding"
        })
    });
    assert!(asker.ask(r#"{"id": 5, "req": "stop"}"#).is_some());
    let out = child.take().wait_with_output().unwrap();
    assert_ok(&out, "the daemon after the flood");
    let s = json_stdout(&out);
    assert_eq!(
        (&s["outcome"], &s["trips"]),
        (&"completed".into(), &0.into()),
        "{s}"
    );
    eprintln!(
        "deadline misses {} (not asserted: scripts/plane-flood.sh compares)",
        s["missed_deadlines"]
    );
}

/// A thread's comm, scheduling policy (0 SCHED_OTHER, 1 SCHED_FIFO) and nice, from /proc.
fn threads(pid: u32) -> Vec<(String, u32, u32, i64)> {
    let mut out = Vec::new();
    for t in std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .flatten()
    {
        let tid: u32 = t.file_name().to_string_lossy().parse().unwrap();
        let Ok(stat) = std::fs::read_to_string(t.path().join("stat")) else {
            continue;
        };
        // After the comm's closing parenthesis: field 3 on; nice is field 19, policy 41.
        let (head, tail) = stat.rsplit_once(") ").unwrap();
        let comm = head.split_once(" (").unwrap().1.to_string();
        let f: Vec<&str> = tail.split_whitespace().collect();
        out.push((
            comm,
            tid,
            f[41 - 3].parse().unwrap(),
            f[19 - 3].parse().unwrap(),
        ));
    }
    out
}

#[test]
fn the_plane_and_the_collector_run_below_both_loops() {
    let instance = unique_instance("plane-prio");
    let cfg = default_config(&instance);
    let child = daemon(&cfg, &instance);
    let pid = child.id();
    let mut asker = Asker {
        instance: instance.clone(),
        refused: 0,
    };
    pair_tests::wait_for("the socket", Duration::from_secs(60), || {
        socket(&instance).exists()
    });
    pair_tests::wait_for("the loop", Duration::from_secs(30), || {
        asker
            .status()
            .is_some_and(|s| s["counters"]["ticks"].as_u64() > Some(5))
    });
    let daemon = threads(pid);
    let plants = pair_tests::plants_of(&instance);
    assert_eq!(plants.len(), 1, "the daemon's plant: {plants:?}");
    let plant_pid = plants[0];
    let plant = threads(plant_pid);
    assert!(asker.ask(r#"{"id": 5, "req": "stop"}"#).is_some());
    let out = child.take().wait_with_output().unwrap();
    assert_ok(&out, "the daemon");
    let s = json_stdout(&out);
    eprintln!("daemon threads {daemon:?}; plant threads {plant:?}");
    let one = |ts: &[(String, u32, u32, i64)], name: &str| {
        ts.iter()
            .find(|t| t.0 == name)
            .cloned()
            .unwrap_or_else(|| panic!("no thread {name} in {ts:?}"))
    };
    // The supervisor thread (the plane and the supervision) and the collector: SCHED_OTHER,
    // nice 10. The main thread, which may launch again (fidelity, jitter-test), is not lowered.
    let supervisor = one(&daemon, "supervisor");
    assert_eq!(
        (supervisor.2, supervisor.3),
        (0, 10),
        "the plane's thread {supervisor:?}"
    );
    let main = daemon.iter().find(|t| t.1 == pid).unwrap();
    assert_eq!((main.2, main.3), (0, 0), "the main thread {main:?}");
    let collector = one(&daemon, "telemetry");
    assert_eq!((collector.2, collector.3), (0, 10), "{collector:?}");
    // The runtime's blocking threads too.
    for t in daemon.iter().filter(|t| t.0.starts_with("tokio")) {
        assert_eq!((t.2, t.3), (0, 10), "{t:?}");
    }
    // Both loops: SCHED_FIFO where the set-up was applied, else SCHED_OTHER at nice 0 (above
    // nice 10 either way).
    let fifo = s["rt_setup"]
        .as_array()
        .unwrap()
        .iter()
        .any(|i| i["what"] == "sched_fifo" && i["applied"] == true);
    let rt_loop = one(&daemon, "rt-loop");
    let plant_main = plant.iter().find(|t| t.1 == plant_pid).unwrap();
    for t in [&rt_loop, plant_main] {
        if fifo {
            assert_eq!(t.2, 1, "SCHED_FIFO: {t:?}");
        } else {
            assert_eq!((t.2, t.3), (0, 0), "{t:?}");
        }
    }
}

/// The control-plane socket of an instance.
fn socket(instance: &str) -> PathBuf {
    pair_tests::socket_in(None, instance)
}
