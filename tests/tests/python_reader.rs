//! The Python reader that ships with the project (`scripts/robotctl_read.py`, issue 24 item 2),
//! run by the machine's `python3` against a real run: it reads `trace.csv` and `trace.bin` to
//! the same rows, and what it reads is what the run wrote (rows, columns, the tick index, the
//! summary's figures). New machines have CPython 3 (the README's prerequisites); without it
//! this test fails and says so.

use pair_tests::*;
use serde_json::Value;

#[test]
fn the_python_reader_reads_a_real_run_as_it_was_written() {
    let instance = unique_instance("py-reader");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(LOCKSTEP, "0.5s", ""));
    let out = dir.join("run");
    let s = launch_ok(&cfg, &instance, &out, &[], "lock-step launch");
    let script = workspace_root().join("scripts/robotctl_read.py");
    let py = std::process::Command::new("python3")
        .arg(&script)
        .arg(&out)
        .args(["--json", "--check"])
        .output()
        .unwrap_or_else(|e| {
            panic!("python3 is needed to test the Python reader (CPython 3.8 or later): {e}")
        });
    assert_ok(&py, "robotctl_read.py --check");
    let r: Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(r["csv_equals_bin"], true, "{r}");
    assert_eq!(r["trace_rows"], s["trace_rows"], "{r}");
    assert_eq!(r["ticks"], s["ticks"]);
    assert_eq!(r["outcome"], s["outcome"]);
    assert_eq!(
        (r["n_states"].as_u64(), r["n_inputs"].as_u64()),
        (Some(4), Some(2))
    );
    // The tick index counts every row from 0.
    assert_eq!(r["last_tick"], s["trace_rows"].as_u64().unwrap() - 1);
    let cols: Vec<&str> = r["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    for c in [
        "k",
        "tick",
        "phase",
        "plant_time_s",
        "x1",
        "xref4",
        "u2",
        "true1",
        "period_s",
    ] {
        assert!(cols.contains(&c), "no column {c} in {cols:?}");
    }
    // The library's own values, from Python, against the CSV as this test reads it.
    let probe = format!(
        "import sys; sys.path.insert(0, {dir:?}); import robotctl_read as rr, json\n\
         run = rr.read_run({out:?})\n\
         t = run.trace\n\
         c = rr.read_trace_csv({csv:?})\n\
         print(json.dumps({{'x1': t['x1'], 'u2': t['u2'], 'tick': t['tick'], 'csv_x1': c['x1'], \
         'version': t.version, 'rms': run.summary['tracking_error_rms']}}))",
        dir = workspace_root().join("scripts").display().to_string(),
        out = out.display().to_string(),
        csv = out.join("trace.csv").display().to_string(),
    );
    let py = std::process::Command::new("python3")
        .args(["-c", &probe])
        .output()
        .unwrap();
    assert_ok(&py, "robotctl_read as a library");
    let v: Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(v["version"], 3);
    assert_eq!(
        v["x1"], v["csv_x1"],
        "trace.bin and trace.csv give the same floats"
    );
    assert_eq!(v["rms"], s["tracking_error_rms"]);
    let text = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (cx, cu) = (
        header.iter().position(|h| *h == "x1").unwrap(),
        header.iter().position(|h| *h == "u2").unwrap(),
    );
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(
            v["x1"][i].as_f64(),
            Some(f[cx].parse::<f64>().unwrap()),
            "row {i}"
        );
        assert_eq!(
            v["u2"][i].as_f64(),
            Some(f[cu].parse::<f64>().unwrap()),
            "row {i}"
        );
        assert_eq!(v["tick"][i], i as u64);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
