//! Unequal sampling intervals (issue 23, item 6; thesis (19c)): `[design] intervals` designs one
//! period's table on a sequence of intervals, and the same tick runs it. Checked from the user's
//! side: the table's instants (`controller table export`) are where the lock-step run's ticks
//! fall, to the nanosecond, and where the real-time run's deadlines fall; the finer sampling
//! where the uniform 100 ms run's deviation peaks tracks better than the uniform 100 ms on both
//! axes.

use pair_tests::{
    REALTIME, assert_ok, binaries, config_with_mode, json_stdout, launch_ok, scratch_dir,
    unique_instance, workspace_root, write,
};
use std::path::{Path, PathBuf};

const SHIPPED: &str = "xy-tracker-realizable-unequal.toml";

/// `text` with its table in `dir` (tests run in parallel: none shares a table file) and its
/// trajectory from the shipped configs.
fn localized(text: &str, dir: &Path) -> String {
    let root = workspace_root().join("configs");
    text.replace("\"../tables/", &format!("\"{}/", dir.display()))
        .replace(
            "\"trajectories/",
            &format!("\"{}/", root.join("trajectories").display()),
        )
}

fn shipped_in(dir: &Path, name: &str) -> PathBuf {
    let text = std::fs::read_to_string(workspace_root().join("configs").join(name)).unwrap();
    write(dir, name, &localized(&text, dir))
}

/// The trace's run rows: (k, plant time ns, tick stamp ns, saturated).
fn run_rows(dir: &Path) -> Vec<(u64, u64, u64)> {
    let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (ck, cphase, ct, cmono) = (
        col("k"),
        col("phase"),
        col("plant_time_s"),
        col("tick_mono_ns"),
    );
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r[cphase] == "run")
        .map(|r| {
            let t_s: f64 = r[ct].parse().unwrap();
            (
                r[ck].parse().unwrap(),
                (t_s * 1e9).round() as u64,
                r[cmono].parse().unwrap(),
            )
        })
        .collect()
}

/// The table's instants `t_k`, ns, and its period (`controller table export --format json`).
fn table_instants(table: &Path) -> (Vec<u64>, u64) {
    let out = std::process::Command::new(&binaries().controller)
        .args(["table", "export"])
        .arg(table)
        .args(["--format", "json"])
        .output()
        .unwrap();
    assert_ok(&out, "table export");
    let json = json_stdout(&out);
    let p = &json["periods"][0];
    assert_eq!(p["uniform"], false, "{p}");
    let t: Vec<u64> = p["t_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| (v.as_f64().unwrap() * 1e9).round() as u64)
        .collect();
    (t, p["period_ns"].as_u64().unwrap())
}

/// `t_k` past the table's end: on at the period.
fn instant(times: &[u64], period_ns: u64, k: u64) -> u64 {
    let n = times.len() as u64 - 1;
    if k <= n {
        times[k as usize]
    } else {
        times[n as usize] + (k - n) * period_ns
    }
}

fn over_t(summary: &serde_json::Value) -> [f64; 2] {
    let d = &summary["inter_sample"]["deviation"]["true_error_max"];
    [d[0].as_f64().unwrap(), d[1].as_f64().unwrap()]
}

#[test]
fn a_lock_step_run_ticks_on_the_sequence_and_tracks_better_than_its_coarse_period() {
    let instance = unique_instance("unequal-ls");
    let dir = scratch_dir(&instance);
    let config = shipped_in(&dir, SHIPPED);
    let out = dir.join("run");
    let summary = launch_ok(&config, &instance, &out, &[], &instance);
    assert_eq!(summary["outcome"], "completed", "{summary}");
    let (times, period_ns) = table_instants(&dir.join("xy-tracker-realizable-unequal.rctl"));
    // 50 ms over [0, 0.2] and [0.6, 0.8] s, 100 ms between: 12 intervals.
    let ms: Vec<u64> = times.iter().map(|t| t / 1_000_000).collect();
    assert_eq!(
        ms,
        [0, 50, 100, 150, 200, 300, 400, 500, 600, 650, 700, 750, 800]
    );
    let rows = run_rows(&out);
    // The motion and the hold up to the 1.2 s duration: k = 0..=16.
    assert_eq!(rows.len(), 17, "{rows:?}");
    for (i, &(k, plant_ns, _)) in rows.iter().enumerate() {
        assert_eq!(k, i as u64);
        assert_eq!(plant_ns, instant(&times, period_ns, k), "k = {k}: {rows:?}");
    }
    assert_eq!(summary["saturated_ticks"], 0, "{summary}");

    // The uniform 100 ms scenario (the same plant, reference and weights).
    let instance100 = unique_instance("unequal-100");
    let config100 = shipped_in(&dir, "xy-tracker-realizable-100ms.toml");
    let out100 = dir.join("run100");
    let uniform = launch_ok(&config100, &instance100, &out100, &[], &instance100);
    let (fine, coarse) = (over_t(&summary), over_t(&uniform));
    eprintln!(
        "max |true - x_r(t)| over t: the sequence X {:.2} mm, Y {:.2} mm; uniform 100 ms X {:.2} mm, Y {:.2} mm",
        fine[0] * 1e3,
        fine[1] * 1e3,
        coarse[0] * 1e3,
        coarse[1] * 1e3
    );
    for i in 0..2 {
        assert!(
            fine[i] < 0.8 * coarse[i],
            "axis {i}: {fine:?} m against uniform 100 ms {coarse:?} m"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// In real time the deadlines are the sequence's instants: between two run ticks the clock
/// advanced by exactly the table's `t_(k') - t_k` (deadlines are absolute, so this holds to
/// the nanosecond whatever the wake-up latency, and across skipped ticks).
#[test]
fn a_real_time_run_s_deadlines_are_the_sequence_s_instants() {
    let instance = unique_instance("unequal-rt");
    let dir = scratch_dir(&instance);
    let text = localized(&config_with_mode(SHIPPED, REALTIME, "1.2s"), &dir);
    let config = write(&dir, "realtime.toml", &text);
    let out = dir.join("run");
    let summary = launch_ok(&config, &instance, &out, &[], &instance);
    assert_eq!(summary["mode"], "realtime", "{summary}");
    let (times, period_ns) = table_instants(&dir.join("xy-tracker-realizable-unequal.rctl"));
    let rows = run_rows(&out);
    assert!(rows.len() >= 13, "{rows:?}");
    for w in rows.windows(2) {
        let ((k0, _, m0), (k1, _, m1)) = (w[0], w[1]);
        assert_eq!(
            m1 - m0,
            instant(&times, period_ns, k1) - instant(&times, period_ns, k0),
            "ticks k = {k0} and {k1}: {rows:?}"
        );
    }
    // The 50 ms and the 100 ms intervals both occur between consecutive ticks.
    let gaps: Vec<u64> = rows.windows(2).map(|w| w[1].2 - w[0].2).collect();
    assert!(
        gaps.contains(&50_000_000) && gaps.contains(&100_000_000),
        "{gaps:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
