//! The real-time sampling contract, across processes: the plant samples at the controller's
//! sampling instants, and every tick uses the sample stamped with its own instant (ARCHITECTURE.md,
//! "Sampling at the tick"), through an approach, the motion, period swaps on and off the grid,
//! the hold after the motion and a restarted plant.

use pair_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The X-Y tracker (one table for 60, 100 and 200 ms) in a real-time plant started apart from
/// the controller, displaced from the motion's start (an approach first), with swaps to 60 ms
/// at 0.3 s (on its grid) and to 200 ms at 0.7 s (off it), and a sample wait long enough that
/// a loaded test machine's late plant wake-up is still waited for.
fn scenario(instance: &str) -> PathBuf {
    let dir = scratch_dir(instance);
    let text =
        std::fs::read_to_string(workspace_root().join("configs/xy-tracker-100ms.toml")).unwrap();
    let mut out = String::new();
    for line in text.lines() {
        let key = line.split('=').next().unwrap_or("").trim();
        if line.starts_with("table = ") {
            // One table per test directory (designed once, by this test).
            out.push_str("table = \"table.rctl\"\n");
        } else if key == "mode" || (key == "substeps" && line.contains("plant")) {
            continue;
        } else if line.starts_with("x0 = ") {
            out.push_str("x0 = [0.004, -0.003, 0.0, 0.0]\n");
        } else {
            out.push_str(line);
            out.push('\n');
            if line.trim() == "[plant]" {
                out.push_str("mode = \"realtime\"\nstep = \"1ms\"\n");
            }
        }
    }
    out.push_str(
        "\n[controller.rt]\nsample_wait = \"40ms\"\n\n[controller.approach]\ntolerance = 0.01\nsettle_ticks = 2\ntimeout = \"20s\"\n",
    );
    out.push_str(
        "\n[[controller.swap]]\nat = \"300ms\"\nperiod = \"60ms\"\n\n[[controller.swap]]\nat = \"700ms\"\nperiod = \"200ms\"\n",
    );
    out.push_str(TOLERANT_FAULTS);
    write(&dir, "pair.toml", &out)
}

/// A child killed when the test ends, also by a failed assertion (a `--stay` daemon would
/// otherwise outlive it).
struct Reaped(Option<Child>);

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn plant(cfg: &Path, instance: &str) -> Child {
    Command::new(&binaries().plant_sim)
        .args(["run", "--json", "--instance", instance, "--config"])
        .arg(cfg)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn ctl(instance: &str, args: &[&str]) -> serde_json::Value {
    let o = Command::new(&binaries().controller)
        .args(["ctl", "--json", "--instance", instance])
        .args(args)
        .output()
        .unwrap();
    serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim())
        .unwrap_or(serde_json::Value::Null)
}

/// One trace row: (phase, plant time s, sample seq, period s, tick instant, sample stamp).
type Row = (String, f64, u64, f64, u64, u64);

fn trace(run: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(run.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| {
        header
            .iter()
            .position(|h| *h == n)
            .unwrap_or_else(|| panic!("no column {n}"))
    };
    let c = [
        col("phase"),
        col("plant_time_s"),
        col("sample_seq"),
        col("period_s"),
        col("tick_mono_ns"),
        col("sample_stamp_mono_ns"),
    ];
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[c[0]].to_string(),
                f[c[1]].parse().unwrap(),
                f[c[2]].parse().unwrap(),
                f[c[3]].parse().unwrap(),
                f[c[4]].parse().unwrap(),
                f[c[5]].parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn every_fresh_sample_is_stamped_with_the_instant_of_the_tick_that_uses_it() {
    let instance = unique_instance("sample-at-tick");
    let cfg = scenario(&instance);
    let run = cfg.with_file_name("run");
    let mut p1 = Reaped(Some(plant(&cfg, &instance)));
    let mut c = Reaped(Some(
        Command::new(&binaries().controller)
            .args([
                "run",
                "--stay",
                "--json",
                "--instance",
                &instance,
                "--config",
            ])
            .arg(&cfg)
            .arg("--out")
            .arg(&run)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    ));
    // Through the approach and the motion's swaps to the hold, then a plant restart.
    pair_tests::wait_for("the hold after the motion", Duration::from_secs(60), || {
        ctl(&instance, &["status"])["result"]["state"] == "holding"
    });
    std::thread::sleep(Duration::from_millis(500));
    drop(p1.0.take().map(|mut p| p.kill().map(|()| p.wait())));
    std::thread::sleep(Duration::from_millis(300));
    let mut p2 = Reaped(Some(plant(&cfg, &instance)));
    pair_tests::wait_for("the new plant's samples", Duration::from_secs(20), || {
        ctl(&instance, &["status"])["result"]["plant_time_s"].as_f64() < Some(0.5)
    });
    // A second of the new plant (the tracker holding the final point from its state).
    std::thread::sleep(Duration::from_secs(1));
    assert_eq!(ctl(&instance, &["stop"])["ok"], true);
    let out = c.0.take().unwrap().wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    if let Some(mut p) = p2.0.take() {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(p.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        );
        let _ = p.wait();
    }
    assert!(s["plant_restarts"].as_u64() >= Some(1), "{s}");

    let rows = trace(&run);
    let phases = |p: &str| rows.iter().filter(|r| r.0 == p).count();
    assert!(
        phases("approach") > 0 && phases("run") > 0 && phases("done") > 0,
        "{s}"
    );
    let periods: Vec<u64> =
        rows.iter()
            .map(|r| (r.3 * 1e3).round() as u64)
            .fold(Vec::new(), |mut v, p| {
                if v.last() != Some(&p) {
                    v.push(p);
                }
                v
            });
    assert!(periods.starts_with(&[100, 60, 200]), "{periods:?}");
    // The restarted plant: its plant time starts again.
    let restart = (1..rows.len())
        .find(|&i| rows[i].1 < rows[i - 1].1)
        .expect("a row from the restarted plant");
    let (mut fresh, mut off_grid, mut stale) = (0, Vec::new(), 0);
    for i in 0..rows.len() {
        let r = &rows[i];
        assert!(r.4 > 0, "row {i}: no tick instant: {r:?}");
        if i > 0 && r.2 == rows[i - 1].2 && i != restart {
            stale += 1; // no new sample (the plant was dead): judged by the freshness checks
            continue;
        }
        fresh += 1;
        if r.5 != r.4 {
            off_grid.push(i);
        }
    }
    eprintln!(
        "{} rows ({fresh} fresh, {stale} stale), periods {periods:?}, restart at row {restart}, off-grid fresh rows {off_grid:?}",
        rows.len()
    );
    // Only the restarted plant's samples before it had the controller's grid (its first
    // command) are off the grid: at most the two ticks after it came.
    assert!(
        off_grid.iter().all(|&i| i >= restart && i < restart + 2),
        "off-grid samples at rows {off_grid:?} (restart at {restart})"
    );
    assert!(fresh > 20 && stale < 20, "{fresh} fresh, {stale} stale");
    // Each tick instant follows the last: by a whole number of periods at one period (a tick
    // skipped by a late wake-up), by less than the longer one at a swap.
    for i in 1..rows.len() {
        let dt = rows[i].4 - rows[i - 1].4;
        let (p, q) = (
            (rows[i - 1].3 * 1e9).round() as u64,
            (rows[i].3 * 1e9).round() as u64,
        );
        assert!(dt > 0, "row {i}: the tick instant went back");
        if p == q {
            assert_eq!(dt % p, 0, "row {i}: tick instants {dt} ns apart at {p} ns");
        } else {
            assert!(dt <= p.max(q), "row {i}: {dt} ns at a swap {p} -> {q} ns");
        }
    }
}
