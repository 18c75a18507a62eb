//! Run recording and reports through the binaries: the trace a lock-step pair streams (CSV and
//! binary) read back and checked against the run's own summary, the gain table's copy,
//! `--no-record`, and `controller report` / `compare` producing real (non-blank) PNGs and their
//! index pages.

use pair_tests::*;
use serde_json::Value;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::Command;

fn controller(args: &[&str]) -> std::process::Output {
    Command::new(&binaries().controller)
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run controller")
}

/// The X-Y tracker scenario (lock-step, as shipped) in a scratch directory with its table
/// there, at `period`.
fn tracker_scenario(instance: &str, period: &str) -> (PathBuf, PathBuf) {
    let dir = scratch_dir(instance);
    let text =
        std::fs::read_to_string(workspace_root().join("configs/xy-tracker-100ms.toml")).unwrap();
    assert!(text.contains("table = \"../tables/xy-tracker.rctl\"") && text.contains("lockstep"));
    let text = text
        .replace(
            "table = \"../tables/xy-tracker.rctl\"",
            "table = \"table.rctl\"",
        )
        .replace("period = \"100ms\"", &format!("period = \"{period}\""));
    (write(&dir, "pair.toml", &text), dir)
}

fn launched(config: &Path, instance: &str, run: &Path, extra: &[&str]) -> Value {
    let out = launch_with(config, instance, run, extra);
    assert_ok(&out, "launch failed");
    json_stdout(&out)
}

/// The CSV trace: its header and rows of cells.
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect::<Vec<_>>();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>())
        .collect::<Vec<_>>();
    for r in &rows {
        assert_eq!(r.len(), header.len());
    }
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

/// `trace.bin` parsed by the layout ARCHITECTURE.md and `runtime::trace` document: the
/// columns named in the header, each record's values by column name.
struct BinTrace {
    nx: usize,
    nu: usize,
    columns: Vec<(String, u8, usize)>,
    records: Vec<Vec<u8>>,
}

impl BinTrace {
    fn read(path: &Path) -> Self {
        let b = std::fs::read(path).unwrap();
        assert_eq!(&b[..8], b"RCTLTRCE");
        let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap()) as usize;
        assert_eq!(u32_at(8), 3, "version");
        let (header_len, record_len, nx, nu, ncols) =
            (u32_at(12), u32_at(16), u32_at(20), u32_at(24), u32_at(28));
        let mut columns = Vec::new();
        let (mut at, mut offset) = (32, 0);
        for _ in 0..ncols {
            let kind = b[at];
            let len = b[at + 1] as usize;
            let name = String::from_utf8(b[at + 2..at + 2 + len].to_vec()).unwrap();
            columns.push((name, kind, offset));
            offset += if kind == b'w' { 4 } else { 8 };
            at += 2 + len;
        }
        assert_eq!((at, offset), (header_len, record_len));
        let body = &b[header_len..];
        assert_eq!(body.len() % record_len, 0, "whole records only");
        let records = body.chunks(record_len).map(<[u8]>::to_vec).collect();
        Self {
            nx,
            nu,
            columns,
            records,
        }
    }

    fn slot(&self, name: &str) -> (u8, usize) {
        self.columns
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, k, o)| (*k, *o))
            .unwrap_or_else(|| panic!("no binary column {name}"))
    }

    fn f64(&self, row: usize, name: &str) -> f64 {
        let (kind, o) = self.slot(name);
        assert_eq!(kind, b'f', "{name}");
        f64::from_le_bytes(self.records[row][o..o + 8].try_into().unwrap())
    }

    fn u64(&self, row: usize, name: &str) -> u64 {
        let (kind, o) = self.slot(name);
        assert_eq!(kind, b'u', "{name}");
        u64::from_le_bytes(self.records[row][o..o + 8].try_into().unwrap())
    }

    fn u32(&self, row: usize, name: &str) -> u32 {
        let (kind, o) = self.slot(name);
        assert_eq!(kind, b'w', "{name}");
        u32::from_le_bytes(self.records[row][o..o + 4].try_into().unwrap())
    }
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn a_recorded_lockstep_run_reads_back_and_agrees_with_its_summary() {
    let instance = unique_instance("record-trace");
    let (cfg, dir) = tracker_scenario(&instance, "100ms");
    let run = dir.join("run");
    let s = launched(&cfg, &instance, &run, &[]);
    assert_eq!(s["outcome"], "completed");
    let ticks = s["ticks"].as_u64().unwrap();
    assert_eq!(ticks, 21, "2 s at 100 ms: k = 0..=20");

    // The CSV: the run phase has as many rows as the summary has ticks, and the errors and
    // input peaks recomputed from it are the summary's.
    let (h, rows) = read_csv(&run.join("trace.csv"));
    assert_eq!(rows.len(), s["trace_rows"].as_u64().unwrap() as usize);
    assert_eq!(s["trace_dropped"], 0);
    assert_eq!(s["records_lost"], 0);
    let phase = col(&h, "phase");
    let run_rows: Vec<&Vec<String>> = rows.iter().filter(|r| r[phase] == "run").collect();
    assert_eq!(run_rows.len() as u64, ticks);
    let num = |r: &Vec<String>, name: &str| -> f64 { r[col(&h, name)].parse().unwrap() };
    let (max, rms) = (
        floats(&s["tracking_error_max"]),
        floats(&s["tracking_error_rms"]),
    );
    assert_eq!(max.len(), 4);
    for i in 1..=4 {
        let errs: Vec<f64> = run_rows
            .iter()
            .map(|r| num(r, &format!("x{i}")) - num(r, &format!("xref{i}")))
            .collect();
        let m = errs.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        assert_eq!(m, max[i - 1], "max error of state {i}");
        assert!(m > 0.0, "a tracking error to check: state {i}");
        let r = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        assert!(
            (r - rms[i - 1]).abs() <= 1e-12 * r.max(1e-30),
            "RMS of state {i}: {r} vs {}",
            rms[i - 1]
        );
    }
    let u_peak = floats(&s["input_abs_max"]);
    for j in 1..=2 {
        let m = rows
            .iter()
            .map(|r| num(r, &format!("u{j}")).abs())
            .fold(0.0, f64::max);
        assert_eq!(m, u_peak[j - 1], "max |u{j}|");
    }
    // The plant is a simulator: every row has its true state; the X-Y table has no contact
    // force (an empty cell).
    assert!(rows.iter().all(|r| !r[col(&h, "true1")].is_empty()));
    assert!(
        rows.iter()
            .all(|r| r[col(&h, "contact_force_n")].is_empty())
    );
    assert!(s["contact_force_max_n"].is_null());

    // The binary form: the same rows, the same values to the bit.
    let b = BinTrace::read(&run.join("trace.bin"));
    assert_eq!((b.nx, b.nu), (4, 2));
    assert_eq!(b.records.len(), rows.len());
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(b.u64(i, "k"), num(r, "k") as u64);
        assert_eq!(b.u64(i, "sample_seq"), num(r, "sample_seq") as u64);
        assert_eq!(b.u32(i, "cmd_flags"), num(r, "cmd_flags") as u32);
        assert_eq!(b.u32(i, "phase") == 1, r[phase] == "run");
        assert_eq!(b.u32(i, "row_flags") & 1, 1, "true state present");
        assert_eq!(
            format!("{:016x}", b.u64(i, "table_id")),
            r[col(&h, "table_id")]
        );
        for name in [
            "x1", "x2", "x3", "x4", "xref1", "xref4", "u1", "u2", "true3",
        ] {
            assert_eq!(b.f64(i, name).to_bits(), num(r, name).to_bits(), "{name}");
        }
        assert_eq!(
            b.u64(i, "plant_time_ns") as f64 * 1e-9,
            num(r, "plant_time_s")
        );
    }
    let bin_max = (0..b.records.len())
        .filter(|&i| b.u32(i, "phase") == 1)
        .map(|i| (b.f64(i, "x1") - b.f64(i, "xref1")).abs())
        .fold(0.0, f64::max);
    assert_eq!(bin_max, max[0]);

    // The run directory keeps the config and a copy of the gain table it ran with.
    assert_eq!(
        std::fs::read(run.join("config.toml")).unwrap(),
        std::fs::read(&cfg).unwrap()
    );
    let copy = run.join("gain_table.rctl");
    assert_eq!(
        std::fs::read(&copy).unwrap(),
        std::fs::read(dir.join("table.rctl")).unwrap()
    );
    let g = &s["gain_table"];
    assert_eq!(g["copy"], "gain_table.rctl");
    assert_eq!(g["file_blake3"].as_str().unwrap().len(), 64);
    let info = controller(&["table", "info", "--json", copy.to_str().unwrap()]);
    assert!(info.status.success());
    assert_eq!(json_stdout(&info)["design_hash"], g["design_hash"]);
    assert!(run.join("histograms.json").exists());
    assert_eq!(s["open_loop"], false);
    assert!(s["saturation_time_s"].as_f64().unwrap() >= 0.0);
}

/// Width and height from a PNG's IHDR, and the number of distinct pixel colours.
fn png_facts(path: &Path) -> (u32, u32, usize) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (w, h));
    let px = info.color_type.samples() * (info.bit_depth as usize / 8).max(1);
    let colours: HashSet<&[u8]> = buf[..info.buffer_size()].chunks(px).collect();
    (w, h, colours.len())
}

fn check_figures(dir: &Path, html: &str, expected: &[&str]) {
    let page = std::fs::read_to_string(dir.join(html)).unwrap();
    assert!(!page.contains("http://") && !page.contains("https://") && !page.contains("<script"));
    for f in expected {
        let p = dir.join(f);
        assert!(p.exists(), "{} missing", p.display());
        let (w, h, colours) = png_facts(&p);
        assert!(w >= 400 && h >= 300, "{f}: {w}x{h}");
        assert!(colours > 2, "{f} looks blank: {colours} colours");
        assert!(page.contains(&format!("src=\"{f}\"")), "{html} lacks {f}");
    }
}

#[test]
fn report_and_compare_write_real_pngs_and_their_index_pages() {
    let instance = unique_instance("record-report");
    let (cfg, dir) = tracker_scenario(&instance, "100ms");
    let run = dir.join("run");
    launched(&cfg, &instance, &run, &["--in-process"]);
    let out = controller(&["report", run.to_str().unwrap()]);
    assert_ok(&out, "");
    let report = run.join("report");
    let figures = [
        "tracking_x1.png",
        "tracking_x2.png",
        "tracking_x3.png",
        "tracking_x4.png",
        "error.png",
        "input.png",
        "gains.png",
        "histograms.png",
    ];
    check_figures(&report, "report.html", &figures);
    let page = std::fs::read_to_string(report.join("report.html")).unwrap();
    assert!(page.contains("tracking_error_rms") && page.contains("max |x - x_ref|"));
    // What the command printed is what it wrote.
    let printed = String::from_utf8_lossy(&out.stdout);
    assert_eq!(printed.lines().count(), figures.len() + 1);

    // The same motion at 200 ms (the table has that period too), overlaid.
    let (cfg_b, dir_b) = tracker_scenario(&format!("{instance}-b"), "200ms");
    let run_b = dir_b.join("run");
    let sb = launched(&cfg_b, &instance, &run_b, &["--in-process"]);
    assert_eq!(sb["ticks"], 11);
    let cmp = dir.join("cmp");
    let out = controller(&[
        "compare",
        run.to_str().unwrap(),
        run_b.to_str().unwrap(),
        "--out",
        cmp.to_str().unwrap(),
    ]);
    assert_ok(&out, "");
    check_figures(&cmp, "compare.html", &figures);
    // A directory that is not a run is refused with its name.
    let out = controller(&["report", dir.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("summary.json"));
}

#[test]
fn no_record_writes_no_trace_but_the_summary_and_the_histograms() {
    let instance = unique_instance("record-off");
    let (cfg, dir) = tracker_scenario(&instance, "100ms");
    let run = dir.join("run");
    let s = launched(&cfg, &instance, &run, &["--no-record"]);
    assert_eq!(s["outcome"], "completed");
    assert!(!run.join("trace.csv").exists() && !run.join("trace.bin").exists());
    assert!(run.join("summary.json").exists() && run.join("histograms.json").exists());
    assert!(run.join("gain_table.rctl").exists());
    assert_eq!(s["trace_rows"], 0);
    // Every tick is counted as not recorded (none silently dropped), and the summary's
    // figures do not need the trace.
    assert_eq!(s["trace_rows_not_recorded"], s["ticks"]);
    assert_eq!(s["trace_dropped"], 0);
    assert!(floats(&s["tracking_error_rms"]).iter().all(|e| *e > 0.0));
    let h: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("histograms.json")).unwrap())
            .unwrap();
    let counted: u64 = h["figures"]["compute_time"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b[1].as_u64().unwrap())
        .sum();
    assert_eq!(counted, s["ticks"].as_u64().unwrap());
    // The report still shows the histograms and the summary.
    let out = controller(&["report", run.to_str().unwrap()]);
    assert_ok(&out, "");
    check_figures(&run.join("report"), "report.html", &["histograms.png"]);
}

#[test]
fn the_linear_motor_trace_carries_the_contact_force() {
    let instance = unique_instance("record-contact");
    let dir = scratch_dir(&instance);
    // Pushed 5 mm into the barrier (at 0.1 m): the spring-damper contact holds a force.
    let text = config_with_mode("linear-motor.toml", LOCKSTEP, "1s").replace(
        "x_ref = [0.09, 0.09, 0.0, 0.0]",
        "x_ref = [0.105, 0.105, 0.0, 0.0]",
    );
    assert!(text.contains("0.105"));
    let cfg = write(&dir, "pair.toml", &text);
    let run = dir.join("run");
    let s = launched(&cfg, &instance, &run, &["--in-process"]);
    let (h, rows) = read_csv(&run.join("trace.csv"));
    let f: Vec<f64> = rows
        .iter()
        .map(|r| r[col(&h, "contact_force_n")].parse().unwrap())
        .collect();
    assert_eq!(f.len(), rows.len());
    let max = f.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(max > 0.0, "the barrier pushes back");
    assert_eq!(s["contact_force_max_n"].as_f64().unwrap(), max);
    assert_eq!(
        s["contact_force_final_n"].as_f64().unwrap(),
        *f.last().unwrap()
    );
    assert!(s["gain_table"].is_null(), "a set-point law has no table");
    let out = controller(&["report", run.to_str().unwrap()]);
    assert!(out.status.success());
    check_figures(
        &run.join("report"),
        "report.html",
        &["contact_force.png", "input.png", "tracking_x2.png"],
    );
}

#[test]
fn a_launch_that_fails_before_its_first_tick_leaves_no_run_directory() {
    let instance = unique_instance("record-failed");
    let (cfg, dir) = tracker_scenario(&instance, "100ms");
    let run = dir.join("new/nested/run");
    let out = Command::new(&binaries().controller)
        .args(["launch", "--instance", &instance, "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&run)
        .args(["--plant-bin", "/nonexistent/plant-sim"])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("plant binary not found"));
    assert!(
        !dir.join("new").exists(),
        "the directories made for the run are gone"
    );
    // The table it designed stays where the config keeps it.
    assert!(dir.join("table.rctl").exists());
}

#[test]
fn record_start_and_stop_on_the_control_plane_record_a_contiguous_stretch_and_count_the_rest() {
    let instance = unique_instance("record-plane");
    let (cfg, dir) = tracker_scenario(&instance, "100ms");
    let run = dir.join("run");
    let b = binaries();
    // A lock-step daemon that runs the motion, then holds until `stop`; recording off.
    let child = Command::new(&b.controller)
        .args([
            "launch",
            "--no-record",
            "--stay",
            "--json",
            "--instance",
            &instance,
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&run)
        .arg("--plant-bin")
        .arg(&b.plant_sim)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let ctl = |req: &[&str]| {
        Command::new(&b.controller)
            .args(["ctl", "--json", "--instance", &instance])
            .args(req)
            .output()
            .unwrap()
    };
    let give_up = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !ctl(&["status"]).status.success() {
        assert!(
            std::time::Instant::now() < give_up,
            "the daemon never answered"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert!(ctl(&["record", "start"]).status.success());
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert!(ctl(&["record", "stop"]).status.success());
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert!(ctl(&["stop"]).status.success());
    let out = child.wait_with_output().unwrap();
    assert_ok(&out, "");
    let s = json_stdout(&out);
    let (h, rows) = read_csv(&run.join("trace.csv"));
    let recorded = s["trace_rows"].as_u64().unwrap();
    let not_recorded = s["trace_rows_not_recorded"].as_u64().unwrap();
    assert_eq!(rows.len() as u64, recorded);
    assert!(recorded > 0 && not_recorded > 0, "{s}");
    // Every tick is in the histograms, and either in the trace or counted as not recorded.
    assert_eq!(s["trace_dropped"], 0);
    assert_eq!(
        recorded + not_recorded,
        s["compute_time_us"]["count"].as_u64().unwrap()
    );
    // What was recorded is one stretch of consecutive ticks (lock-step: one sample each).
    let seq = col(&h, "sample_seq");
    let seqs: Vec<u64> = rows.iter().map(|r| r[seq].parse().unwrap()).collect();
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");
    assert_eq!(
        BinTrace::read(&run.join("trace.bin")).records.len() as u64,
        recorded
    );
}
