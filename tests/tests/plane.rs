//! The daemon's control plane and the period swap, across processes.

use pair_tests::*;
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The X-Y tracker scenario (one table for 60, 100 and 200 ms) in a scratch directory, with
/// the plant mode and the period replaced and `extra` appended.
fn xy_scenario(instance: &str, realtime: bool, period: &str, extra: &str) -> PathBuf {
    let dir = scratch_dir(instance);
    let text =
        std::fs::read_to_string(workspace_root().join("configs/xy-tracker-100ms.toml")).unwrap();
    let mut out = String::new();
    for line in text.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        if line.starts_with("table = ") {
            // One table per test directory (designed once per test).
            out.push_str("table = \"table.rctl\"\n");
        } else if line.starts_with("period = ") {
            out.push_str(&format!("period = \"{period}\"\n"));
        } else if realtime && (key == "mode" || (key == "substeps" && line.contains("plant"))) {
            continue;
        } else {
            out.push_str(line);
            out.push('\n');
            if realtime && line.trim() == "[plant]" {
                out.push_str("mode = \"realtime\"\nstep = \"1ms\"\n");
            }
        }
    }
    out.push_str(extra);
    if realtime {
        out.push_str(TOLERANT_FAULTS);
    }
    write(&dir, &format!("pair-{period}.toml"), &out)
}

/// One run row of a trace.
#[derive(Debug, Clone)]
struct Row {
    k: u64,
    phase: String,
    plant_time_s: f64,
    x: [f64; 4],
    x_ref: [f64; 4],
    period_s: f64,
    table_id: String,
}

fn rows(run_dir: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(run_dir.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
    };
    let (k, ph, t, per, id) = (
        col("k"),
        col("phase"),
        col("plant_time_s"),
        col("period_s"),
        col("table_id"),
    );
    let xs = [col("x1"), col("x2"), col("x3"), col("x4")];
    let xr = [col("xref1"), col("xref2"), col("xref3"), col("xref4")];
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f[i].parse::<f64>().unwrap();
            Row {
                k: f[k].parse().unwrap(),
                phase: f[ph].to_string(),
                plant_time_s: num(t),
                x: xs.map(num),
                x_ref: xr.map(num),
                period_s: num(per),
                table_id: f[id].to_string(),
            }
        })
        .collect()
}

fn period_ms(r: &Row) -> u64 {
    (r.period_s * 1e3).round() as u64
}

/// The lock-step runs at one period each: (period ms, k) -> the row, and period -> table id.
type Baseline = (HashMap<(u64, u64), Row>, HashMap<u64, String>, f64);

fn baselines(instance: &str) -> HashMap<u64, Baseline> {
    let mut out = HashMap::new();
    for period in ["60ms", "100ms", "200ms"] {
        let cfg = xy_scenario(instance, false, period, "");
        let run = cfg.with_file_name(format!("base-{period}"));
        let o = launch(&cfg, &format!("{instance}-b{period}"), &run);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s = json_stdout(&o);
        let max_pos = s["tracking_error_max"].as_array().unwrap()[..2]
            .iter()
            .map(|v| v.as_f64().unwrap())
            .fold(0.0, f64::max);
        let mut by_k = HashMap::new();
        let mut ids = HashMap::new();
        for r in rows(&run).into_iter().filter(|r| r.phase == "run") {
            ids.insert(period_ms(&r), r.table_id.clone());
            by_k.insert((period_ms(&r), r.k), r);
        }
        out.insert(
            period.trim_end_matches("ms").parse().unwrap(),
            (by_k, ids, max_pos),
        );
    }
    out
}

/// Every run row applied exactly one period's table: its table id is that period's, and its
/// reference is that table's `x_ref[k]` (from the baseline run at that period); the motion time
/// `k T` never goes back and the reference has no jump.
fn check_swapped_trace(rows: &[Row], base: &HashMap<u64, Baseline>, lockstep: bool) -> Vec<u64> {
    let run: Vec<&Row> = rows.iter().filter(|r| r.phase == "run").collect();
    assert!(!run.is_empty());
    let origin = run[0].plant_time_s;
    let mut periods = vec![period_ms(run[0])];
    let v_max = run
        .iter()
        .map(|r| r.x_ref[2].abs().max(r.x_ref[3].abs()))
        .fold(0.0, f64::max);
    for (i, r) in run.iter().enumerate() {
        let p = period_ms(r);
        let (by_k, ids, _) = &base[&p];
        assert_eq!(&r.table_id, &ids[&p], "row {i}: table id of {p} ms: {r:?}");
        let b = by_k
            .get(&(p, r.k))
            .unwrap_or_else(|| panic!("row {i}: no k = {} at {p} ms", r.k));
        assert_eq!(
            r.x_ref, b.x_ref,
            "row {i}: not the {p} ms table's x_ref[{}]",
            r.k
        );
        let t_motion = r.k as f64 * r.period_s;
        if lockstep {
            // On its own grid, in plant time.
            assert!(
                (r.plant_time_s - origin - t_motion).abs() < 1e-9,
                "row {i}: plant time {} is not {origin} + {t_motion}",
                r.plant_time_s
            );
        }
        if i > 0 {
            let q = run[i - 1];
            let dt = t_motion - q.k as f64 * q.period_s;
            assert!(dt > 0.0, "row {i}: motion time went back: {q:?} -> {r:?}");
            for j in 0..2 {
                let jump = (r.x_ref[j] - q.x_ref[j]).abs();
                assert!(
                    jump <= 1.05 * v_max * dt + 1e-12,
                    "row {i}: reference jump {jump} m in {dt} s"
                );
            }
            if p != *periods.last().unwrap() {
                periods.push(p);
            }
        }
    }
    periods
}

fn max_position_error(rows: &[Row]) -> f64 {
    rows.iter()
        .filter(|r| r.phase == "run")
        .map(|r| (r.x[0] - r.x_ref[0]).abs().max((r.x[1] - r.x_ref[1]).abs()))
        .fold(0.0, f64::max)
}

#[test]
fn lock_step_swaps_100_60_200_ms_keep_every_tick_on_one_table() {
    let instance = unique_instance("swap-ls");
    let base = baselines(&instance);
    let swaps = "\n[[controller.swap]]\nat = \"300ms\"\nperiod = \"60ms\"\n\n[[controller.swap]]\nat = \"700ms\"\nperiod = \"200ms\"\n";
    let cfg = xy_scenario(&instance, false, "100ms", swaps);
    let run = cfg.with_file_name("swapped");
    let o = launch(&cfg, &instance, &run);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = json_stdout(&o);
    assert_eq!(s["outcome"], "completed", "{s}");
    let rows = rows(&run);
    let periods = check_swapped_trace(&rows, &base, true);
    assert_eq!(periods, vec![100, 60, 200]);
    // The swaps' ticks: 0.3 s is on the 60 ms grid (swapped at once); 0.72 s is not on the
    // 200 ms grid (the 60 ms input is held to 0.8 s).
    let first = |p: u64| {
        rows.iter()
            .find(|r| r.phase == "run" && period_ms(r) == p)
            .map(|r| r.k as f64 * r.period_s)
            .unwrap()
    };
    assert!((first(60) - 0.3).abs() < 1e-9 && (first(200) - 0.8).abs() < 1e-9);
    let slowest = base[&200].2;
    let err = max_position_error(&rows);
    eprintln!(
        "lock-step swaps: max position error {err:.5} m; without swaps 60 ms {:.5}, 100 ms {:.5}, 200 ms {slowest:.5}",
        base[&60].2, base[&100].2
    );
    assert!(err <= slowest, "{err} above the 200 ms run's {slowest}");
}

fn ctl(instance: &str, args: &[&str]) -> serde_json::Value {
    ctl_in(None, instance, args)
}

/// `controller ctl` with the daemon's `XDG_RUNTIME_DIR` (where the test set one).
fn ctl_in(xdg: Option<&Path>, instance: &str, args: &[&str]) -> serde_json::Value {
    let mut c = Command::new(&binaries().controller);
    c.args(["ctl", "--json", "--instance", instance]).args(args);
    if let Some(x) = xdg {
        c.env("XDG_RUNTIME_DIR", x);
    }
    let o = c.output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "ctl {args:?}: {e}: {text:?} {}",
            String::from_utf8_lossy(&o.stderr)
        )
    })
}

/// A daemon (`launch --wait`), in the background.
fn daemon(cfg: &Path, instance: &str, run: &Path, extra: &[&str]) -> pair_tests::Reaped {
    daemon_in(None, cfg, instance, run, extra)
}

/// The daemon, stopped and reaped if the test fails before it waits for it.
fn daemon_in(
    xdg: Option<&Path>,
    cfg: &Path,
    instance: &str,
    run: &Path,
    extra: &[&str],
) -> pair_tests::Reaped {
    let b = binaries();
    let mut c = Command::new(&b.controller);
    if let Some(x) = xdg {
        c.env("XDG_RUNTIME_DIR", x);
    }
    c.arg("launch")
        .args(extra)
        .arg("--config")
        .arg(cfg)
        .args(["--instance", instance, "--json", "--out"])
        .arg(run)
        .arg("--plant-bin")
        .arg(&b.plant_sim)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    pair_tests::Reaped::new(c.spawn().unwrap())
}

fn socket(instance: &str) -> PathBuf {
    pair_tests::socket_in(None, instance)
}

fn status(instance: &str) -> serde_json::Value {
    let r = ctl(instance, &["status"]);
    assert_eq!(r["ok"], true, "{r}");
    r["result"].clone()
}

/// A lock-step daemon waiting for `arm` advances its plant at the speed of the wall clock (a
/// tick a period), not as fast as the processes compute: plant time never runs ahead of the
/// daemon's uptime while disarmed. An upper bound only: a loaded machine makes it slower, never
/// faster.
#[test]
fn a_lock_step_daemon_waits_on_the_wall_clock_while_disarmed() {
    let instance = unique_instance("ls-wait");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "300ms", ""));
    let child = daemon(&cfg, &instance, &dir.join("run"), &["--wait"]);
    pair_tests::wait_for("the socket", Duration::from_secs(20), || {
        socket(&instance).exists()
    });
    pair_tests::wait_for("the loop", Duration::from_secs(20), || {
        ctl(&instance, &["status"])["result"]["counters"]["ticks"].as_u64() > Some(3)
    });
    let before = status(&instance);
    std::thread::sleep(Duration::from_millis(600));
    let after = status(&instance);
    assert_eq!(after["state"], "disarmed", "{after}");
    let f = |v: &serde_json::Value, key: &str| v[key].as_f64().unwrap();
    let plant = f(&after, "plant_time_s") - f(&before, "plant_time_s");
    let wall = f(&after, "uptime_s") - f(&before, "uptime_s");
    let ticks = after["counters"]["ticks"].as_u64().unwrap()
        - before["counters"]["ticks"].as_u64().unwrap();
    // At most the wall clock's time, give or take the period of a tick in flight at either end.
    assert!(
        plant <= wall + 0.02 && ticks as f64 <= wall / 0.01 + 2.0,
        "plant time {plant} s and {ticks} ticks in {wall} s of wall time"
    );
    assert!(ticks > 0, "the loop went on ticking");
    // The motion itself still runs as fast as it computes, and ends the run.
    assert_eq!(ctl(&instance, &["arm"])["ok"], true);
    pair_tests::wait_for("at the start", Duration::from_secs(20), || {
        status(&instance)["at_start"] == true
    });
    assert_eq!(ctl(&instance, &["start"])["ok"], true);
    let out = child.take().wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(summary["outcome"], "completed", "{summary}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn real_time_swaps_through_the_control_plane() {
    let instance = unique_instance("swap-rt");
    let base = baselines(&instance);
    let cfg = xy_scenario(&instance, true, "100ms", "");
    let run = cfg.with_file_name("swapped-rt");
    let child = daemon(&cfg, &instance, &run, &["--wait"]);
    pair_tests::wait_for("the socket", Duration::from_secs(20), || {
        socket(&instance).exists()
    });
    pair_tests::wait_for("the loop", Duration::from_secs(20), || {
        // `arm` needs 3 valid samples (controller.faults.arm_after_samples).
        ctl(&instance, &["status"])["result"]["counters"]["ticks"].as_u64() > Some(5)
    });
    assert_eq!(status(&instance)["state"], "disarmed");
    // Without --json, a person's form: names, values with units, the latencies as a table.
    let o = Command::new(&binaries().controller)
        .args(["ctl", "--instance", &instance, "status"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    let line = |name: &str| {
        text.lines()
            .find(|l| l.split("  ").next() == Some(name))
            .unwrap_or_else(|| panic!("no line {name:?} in {text}"))
            .to_string()
    };
    assert!(o.status.success(), "{text}");
    assert!(line("period").ends_with(" 100 ms"), "{text}");
    assert!(line("state").ends_with(" disarmed"), "{text}");
    assert!(text.contains("telemetry:\n  (µs)"), "{text}");
    assert!(!text.contains('{') && !text.contains('"'), "{text}");
    // Not armed: start is refused, with the reason.
    let r = ctl(&instance, &["start"]);
    assert_eq!(
        (r["ok"].as_bool(), r["error"]["code"].as_str()),
        (Some(false), Some("not_armed"))
    );
    let r = ctl(&instance, &["set-period", "70ms"]);
    assert_eq!(r["error"]["code"], "unavailable_period", "{r}");
    assert!(r["error"]["message"].as_str().unwrap().contains("60ms"));
    assert_eq!(ctl(&instance, &["arm"])["ok"], true);
    pair_tests::wait_for("at_start", Duration::from_secs(10), || {
        status(&instance)["at_start"] == true
    });
    let r = ctl(&instance, &["start"]);
    assert_eq!(r["result"]["state"], "running", "{r}");
    let t0 = Instant::now();
    let k_final_100 = status(&instance)["k_final"].as_u64().unwrap();
    std::thread::sleep(Duration::from_millis(350).saturating_sub(t0.elapsed()));
    let r = ctl(&instance, &["set-period", "60ms"]);
    assert_eq!(r["ok"], true, "{r}");
    // The status's last index follows the swap: the same final time on the 60 ms grid.
    pair_tests::wait_for("the 60 ms schedule", Duration::from_secs(2), || {
        status(&instance)["period_s"] == 0.06
    });
    assert_eq!(
        status(&instance)["k_final"].as_u64(),
        Some(k_final_100 * 100 / 60),
        "k_final after the swap"
    );
    std::thread::sleep(Duration::from_millis(750).saturating_sub(t0.elapsed()));
    let r = ctl(&instance, &["set-period", "200ms"]);
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(r["result"]["period_s"], 0.2);
    let out = child.take().wait_with_output().unwrap();
    assert_ok(&out, "");
    let s: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(s["outcome"], "completed", "{s}");
    let trace = rows(&run);
    let periods = check_swapped_trace(&trace, &base, false);
    assert_eq!(periods, vec![100, 60, 200], "swapped as asked");
    let err = max_position_error(&trace);
    // The slowest period's run without swaps, in real time too: a real-time run differs from
    // the lock-step one by its timing (sample age, the moments of the swaps).
    let cfg200 = xy_scenario(&instance, true, "200ms", "");
    let run200 = cfg200.with_file_name("rt-200");
    let o = launch(&cfg200, &format!("{instance}-rt200"), &run200);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rt200 = max_position_error(&rows(&run200));
    let bound = 1.25 * base[&200].2.max(rt200);
    eprintln!(
        "real-time swaps: max position error {err:.5} m; 200 ms without swaps {:.5} (lock-step), {rt200:.5} (real time)",
        base[&200].2
    );
    assert!(err <= bound, "{err} above 1.25 x the 200 ms runs' {bound}");
}

/// Send one line, read one reply line.
fn exchange(conn: &mut BufReader<UnixStream>, line: &[u8]) -> serde_json::Value {
    conn.get_mut().write_all(line).unwrap();
    conn.get_mut().write_all(b"\n").unwrap();
    let mut reply = String::new();
    conn.read_line(&mut reply).unwrap();
    serde_json::from_str(&reply).unwrap_or_else(|e| panic!("{e}: {reply:?}"))
}

fn flood_run(instance: &str, flood: bool) -> (serde_json::Value, u64) {
    let cfg = xy_scenario(instance, true, "60ms", "");
    let run = cfg.with_file_name(format!("flood-{flood}"));
    let child = daemon(&cfg, instance, &run, &[]);
    pair_tests::wait_for("the socket", Duration::from_secs(20), || {
        socket(instance).exists()
    });
    let mut errors = 0u64;
    if flood {
        pair_tests::wait_for("running", Duration::from_secs(20), || {
            status(instance)["state"] == "running"
        });
        let mut conn = BufReader::new(UnixStream::connect(socket(instance)).unwrap());
        let big = vec![b'x'; 5000];
        let t0 = Instant::now();
        let mut round = 0;
        while t0.elapsed() < Duration::from_millis(800) {
            round += 1;
            for (line, code) in [
                (&b"{\"id\": 1, \"req\""[..], "malformed"),
                (&big[..], "too_large"),
                (
                    &b"{\"id\": 2, \"req\": \"launch-missiles\"}"[..],
                    "unknown_request",
                ),
                (
                    &b"{\"id\": 3, \"req\": \"arm\", \"args\": {\"now\": true}}"[..],
                    "bad_args",
                ),
            ] {
                let r = exchange(&mut conn, line);
                assert_eq!(r["ok"], false, "{r}");
                let got = r["error"]["code"].as_str().unwrap();
                assert!(got == code || got == "rate_limited", "{code}: {r}");
                errors += 1;
            }
            let r = exchange(&mut conn, b"{\"id\": 4, \"req\": \"status\"}");
            if r["ok"] == true {
                assert_eq!(r["result"]["state"], "running", "round {round}: {r}");
            } else {
                assert_eq!(r["error"]["code"], "rate_limited", "{r}");
            }
        }
        assert!(round > 10);
    }
    let out = child.take().wait_with_output().unwrap();
    assert_ok(&out, "");
    let s: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    (s, errors)
}

#[test]
fn bad_requests_during_a_real_time_run_get_errors_and_never_disturb_the_loop() {
    let instance = unique_instance("flood");
    let (quiet, _) = flood_run(&format!("{instance}-q"), false);
    let (flooded, errors) = flood_run(&instance, true);
    for s in [&quiet, &flooded] {
        assert_eq!(s["outcome"], "completed", "{s}");
        // Unbroken: every scheduled tick ran or was counted as skipped (k_final + 1 = 2 s / 60 ms + 1).
        let ticks = s["ticks"].as_u64().unwrap() + s["skipped_ticks"].as_u64().unwrap();
        assert_eq!(ticks, 2000 / 60 + 1, "{s}");
    }
    eprintln!(
        "flood: {errors} bad requests answered with errors; deadline misses {} with the flood, {} without",
        flooded["missed_deadlines"], quiet["missed_deadlines"]
    );
}

#[test]
fn another_user_cannot_reach_the_control_plane() {
    use std::os::unix::process::CommandExt;
    if !nix::unistd::geteuid().is_root() {
        eprintln!(
            "not root: the refusal of another uid is covered by the unit test of the check only"
        );
        return;
    }
    use std::os::unix::fs::PermissionsExt;
    let instance = unique_instance("uid");
    // A runtime directory every user can enter; the daemon makes its robotctl/ in it, 0700.
    let tmp = std::env::temp_dir().join(format!("robotctl-uid-test-{}", std::process::id()));
    let xdg = tmp.join("xdg");
    std::fs::create_dir_all(&xdg).unwrap();
    std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o755)).unwrap();
    std::fs::set_permissions(&xdg, std::fs::Permissions::from_mode(0o755)).unwrap();
    let cfg = xy_scenario(&instance, true, "100ms", "");
    let run = cfg.with_file_name("uid-run");
    let child = daemon_in(Some(&xdg), &cfg, &instance, &run, &["--wait"]);
    pair_tests::wait_for("the socket", Duration::from_secs(20), || {
        pair_tests::socket_in(Some(&xdg), &instance).exists()
    });
    let dir_mode = std::fs::metadata(xdg.join("robotctl"))
        .unwrap()
        .permissions()
        .mode();
    let sock_mode = std::fs::metadata(pair_tests::socket_in(Some(&xdg), &instance))
        .unwrap()
        .permissions()
        .mode();
    assert_eq!((dir_mode & 0o777, sock_mode & 0o777), (0o700, 0o600));
    // The client binary where user nobody can run it (the checkout may be private).
    let bin = pair_tests::copy_for_other_users(&binaries().controller, &tmp);
    let o = pair_tests::output_when_not_busy(
        Command::new(&bin)
            .args(["ctl", "--instance", &instance, "status"])
            .env("XDG_RUNTIME_DIR", &xdg)
            .uid(65534)
            .gid(65534),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    // Refused by the directory's mode 0700 (connect: permission denied) before SO_PEERCRED.
    assert!(
        err.contains("permission denied") && err.contains("another user"),
        "{err}"
    );
    // The owner still gets in.
    let x = Some(xdg.as_path());
    pair_tests::wait_for("the loop", Duration::from_secs(20), || {
        ctl_in(x, &instance, &["status"])["result"]["counters"]["ticks"].as_u64() > Some(0)
    });
    assert_eq!(
        ctl_in(x, &instance, &["status"])["result"]["state"],
        "disarmed"
    );
    assert_eq!(ctl_in(x, &instance, &["stop"])["ok"], true);
    let out = child.take().wait_with_output().unwrap();
    assert_ok(&out, "");
    let _ = std::fs::remove_dir_all(&tmp);
}
