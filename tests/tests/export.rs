//! `controller table export` (issue 24 item 2): a run's gain table exported as JSON and as CSV,
//! held against the run that applied it: the trace's `x_ref` is the export's, and the law
//! `u_k = u_ff_k - K_k (x_k - x_ref_k)` recomputed from the export's arrays is the trace's `u_k`
//! (so the gain's layout, rows by input, is the one the loop applied).

use pair_tests::{assert_ok, binaries, launch_ok, scratch_dir, unique_instance, workspace_root};
use std::process::Command;

fn export(table: &std::path::Path, format: &str) -> String {
    let out = Command::new(&binaries().controller)
        .args(["table", "export"])
        .arg(table)
        .args(["--format", format])
        .output()
        .unwrap();
    assert_ok(&out, format_args!("table export --format {format}"));
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn the_exported_table_is_the_one_the_run_applied() {
    let instance = unique_instance("export");
    let dir = scratch_dir(&instance);
    let config = workspace_root().join("configs/xy-tracker-realizable-100ms.toml");
    let run = dir.join("run");
    let summary = launch_ok(&config, &instance, &run, &["--in-process"], &instance);
    assert_eq!(summary["outcome"], "completed", "{summary}");
    let table = run.join("gain_table.rctl");

    let j: serde_json::Value = serde_json::from_str(&export(&table, "json")).unwrap();
    assert_eq!(j["schema"], "robotctl.table-export.v1");
    assert_eq!(j["model"], "xy-table");
    assert_eq!(j["states"][0]["name"], "X");
    assert_eq!(j["states"][2]["unit"], "m/s");
    assert_eq!(j["inputs"][1]["unit"], "A");
    let p = &j["periods"][0];
    assert_eq!(p["period_s"].as_f64(), Some(0.1));
    let horizon = p["horizon"].as_u64().unwrap() as usize;
    assert_eq!(horizon, 8, "0.8 s of 100 ms");
    assert_eq!(p["gain"].as_array().unwrap().len(), horizon);
    assert_eq!(p["x_ref"].as_array().unwrap().len(), horizon + 1);
    assert!(p["gain_u"].is_null() && p["estimator"].is_null(), "{p}");
    let at = |v: &serde_json::Value| v.as_f64().unwrap();

    // The trace: each tick of the motion against the export.
    let trace = std::fs::read_to_string(run.join("trace.csv")).unwrap();
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let mut checked = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let k: usize = f[col("k")].parse().unwrap();
        if f[col("phase")] != "run" || k >= horizon {
            continue;
        }
        let num = |name: String| f[col(&name)].parse::<f64>().unwrap();
        let x: Vec<f64> = (1..=4).map(|i| num(format!("x{i}"))).collect();
        for i in 0..4 {
            assert_eq!(
                num(format!("xref{}", i + 1)),
                at(&p["x_ref"][k][i]),
                "k {k}"
            );
        }
        for j in 0..2 {
            let mut u = at(&p["u_ff"][k][j]);
            for i in 0..4 {
                u -= at(&p["gain"][k][j][i]) * (x[i] - at(&p["x_ref"][k][i]));
            }
            let applied = num(format!("u{}", j + 1));
            assert!(
                (u - applied).abs() <= 1e-9 * (1.0 + applied.abs()),
                "k {k} input {j}: the export's law gives {u}, the run applied {applied}"
            );
        }
        checked += 1;
    }
    assert_eq!(checked, horizon, "every interval of the motion");

    // The CSV export: the same numbers, one row per k (and the final reference).
    let csv = export(&table, "csv");
    let mut rows = csv.lines();
    let h: Vec<&str> = rows.next().unwrap().split(',').collect();
    assert_eq!(&h[..4], ["period_s", "k", "t_s", "x_ref_X"]);
    let kx = h.iter().position(|c| *c == "K_u_Y_Y'").unwrap();
    let rows: Vec<Vec<&str>> = rows.map(|r| r.split(',').collect()).collect();
    assert_eq!(rows.len(), horizon + 1);
    for (k, r) in rows.iter().enumerate().take(horizon) {
        assert_eq!(
            r[kx].parse::<f64>().unwrap(),
            at(&p["gain"][k][1][3]),
            "k {k}"
        );
    }
    assert_eq!(rows[horizon][kx], "", "no gain at the final reference");

    // To a file, atomically.
    let out = Command::new(&binaries().controller)
        .args(["table", "export"])
        .arg(&table)
        .args(["--format", "csv", "--out"])
        .arg(dir.join("t.csv"))
        .output()
        .unwrap();
    assert_ok(&out, "table export --out");
    assert_eq!(std::fs::read_to_string(dir.join("t.csv")).unwrap(), csv);
    let _ = std::fs::remove_dir_all(&dir);
}
