//! Bounded input through the binaries (issue 21, item 4, and the double-printed errors of
//! item 8): every reader refuses a file over its documented size from the file's size (or,
//! for a file without one, after the limit), a gain table is judged by its header before its
//! payload is read, every count a user gives has a bound checked before anything is
//! allocated, an error quotes at most about 80 characters of the offending text, and an OS
//! error is printed once.
//!
//! Big files are sparse (`File::set_len`): nothing of them is written, and a reader that read
//! them would fail the test by running out of its time (the run's timeout below), not by a
//! timing assertion.

use pair_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

/// The size limit of a config file (`settings::MAX_CONFIG_BYTES`).
const MAX_CONFIG_BYTES: u64 = 1 << 20;

fn controller(args: &[&str]) -> Command {
    let mut c = Command::new(&binaries().controller);
    c.args(args);
    c
}

/// The one line of a refusal on stderr: the command failed (exit 1, no panic) and said so
/// in one line.
#[track_caller]
fn refusal(out: &Output, what: &str) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{what}: exit {:?}, stderr {}",
        out.status,
        clip(&stderr)
    );
    assert!(!stderr.contains("panicked"), "{what}: {}", clip(&stderr));
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{what}: {}", clip(&stderr));
    lines[0].to_string()
}

/// A test's own view of a long text (a failing assertion does not print megabytes).
fn clip(s: &str) -> String {
    s.chars().take(600).collect()
}

fn sparse(path: &Path, len: u64) {
    std::fs::File::create(path).unwrap().set_len(len).unwrap();
}

fn scratch(test: &str) -> PathBuf {
    scratch_dir(&unique_instance(test))
}

fn shipped(name: &str) -> String {
    std::fs::read_to_string(workspace_root().join("configs").join(name)).unwrap()
}

const DLQ_SYSTEM: &str =
    r#""A": [[0, 1], [0, 0]], "B": [[0], [1]], "Q": [[1, 0], [0, 1]], "R": [[1]], "T": 0.1"#;

#[test]
fn dlq_horizons_of_1e12_and_2_61_are_refused_naming_n_and_its_bound() {
    let dir = scratch("bounds-dlq");
    for n in ["1000000000000", "2305843009213693952", "100001"] {
        let path = write(&dir, "p.json", &format!("{{{DLQ_SYSTEM}, \"N\": {n}}}"));
        let out = run_to_end(
            controller(&["dlq", "--problem", path.to_str().unwrap()]),
            "dlq",
        );
        assert_eq!(
            refusal(&out, n),
            format!(
                "controller: error: {}: N: {n} intervals is more than the 100000 a dlq problem may have",
                path.display()
            )
        );
    }
    // At the bound's scale a horizon is solved (a short one here).
    let path = write(&dir, "p.json", &format!("{{{DLQ_SYSTEM}, \"N\": 3}}"));
    let out = run_to_end(
        controller(&["dlq", "--problem", path.to_str().unwrap()]),
        "dlq N = 3",
    );
    assert_ok(&out, "dlq N = 3");
    let v = json_stdout(&out);
    assert_eq!(v["gains"].as_array().unwrap().len(), 3);
}

#[test]
fn trajopt_and_bangbang_counts_beyond_their_bounds_are_refused() {
    let huge = "2305843009213693952";
    let cases: [(&[&str], String); 3] = [
        (
            &[
                "trajopt",
                "--model",
                "xy-table",
                "--x0",
                "0,0,0,0",
                "--xf",
                "0.1,0.1,0,0",
                "--intervals",
                huge,
            ],
            format!("intervals: {huge} is more than the 10000 intervals of a parameterization"),
        ),
        (
            &[
                "trajopt",
                "--model",
                "xy-table",
                "--x0",
                "0,0,0,0",
                "--xf",
                "0.1,0.1,0,0",
                "--intervals",
                "10000",
                "--substeps",
                huge,
            ],
            format!("intervals x substeps = 10000 x {huge} is more than 1000000 RK4 steps"),
        ),
        (
            &[
                "bangbang",
                "--model",
                "xy-table",
                "--x0",
                "0,0,0,0",
                "--xf",
                "0.1,0.1,0,0",
                "--initial-signs",
                "+,+",
                "--switches",
                &format!("1,{huge}"),
            ],
            format!("switches: {huge} is more than the 100 switches an input may have"),
        ),
    ];
    for (args, words) in cases {
        let out = run_to_end(controller(args), args[0]);
        let line = refusal(&out, args[0]);
        assert!(line.contains(&words), "{line}");
    }
}

#[test]
fn a_config_just_over_its_size_limit_is_refused_by_its_size() {
    let dir = scratch("bounds-config-size");
    let path = dir.join("big.toml");
    // 100 MB would say the same; one byte over the limit is enough.
    sparse(&path, MAX_CONFIG_BYTES + 1);
    let expected = format!(
        "{}: 1048577 bytes, over the 1048576-byte limit of a config file: refused without reading it",
        path.display()
    );
    let p = path.to_str().unwrap();
    for (bin, args) in [
        (&binaries().controller, vec!["check", "--config", p]),
        (&binaries().controller, vec!["design", "--config", p]),
        (
            &binaries().plant_sim,
            vec!["simulate", "--config", p, "--input", p, "--t-final", "1"],
        ),
    ] {
        let mut c = Command::new(bin);
        c.args(&args);
        let line = refusal(&run_to_end(c, args[0]), args[0]);
        assert!(line.ends_with(&expected), "{line}");
    }
    // A file without a size: refused once the read passes the limit.
    let line = refusal(
        &run_to_end(controller(&["check", "--config", "/dev/zero"]), "check"),
        "/dev/zero",
    );
    assert_eq!(
        line,
        "controller: error: /dev/zero: more than the 1048576-byte limit of a config file: the read stopped there and refused it"
    );
}

#[test]
fn a_long_line_under_the_limit_gives_a_short_error() {
    let dir = scratch("bounds-long-line");
    let base = shipped("xy-tracker-100ms.toml");
    // A missing comma at the end of a 1 MB-long x0 (just under the limit).
    let entries = "0.0, ".repeat(((MAX_CONFIG_BYTES as usize) - base.len() - 64) / 5);
    let text = base.replacen(
        "x0 = [0.0, 0.0, 0.0, 0.0]",
        &format!("x0 = [{entries}0.0 0.0]"),
        1,
    );
    assert!(text.len() as u64 <= MAX_CONFIG_BYTES && text.len() > 1_000_000);
    let path = write(&dir, "pair.toml", &text);
    let line = refusal(
        &run_to_end(
            controller(&["check", "--config", path.to_str().unwrap()]),
            "check",
        ),
        "long line",
    );
    let message = line
        .strip_prefix(&format!("controller: error: {}: ", path.display()))
        .unwrap_or_else(|| panic!("{}", clip(&line)));
    assert!(
        message.chars().count() <= 200,
        "{} chars: {message}",
        message.chars().count()
    );
    assert!(message.starts_with("line 25, column "), "{message}");
    assert!(message.contains("(`…0.0, 0.0"), "{message}");

    // A 1 MB string value echoed back: each quote at most 80 characters and an ellipsis.
    let text = base.replacen(
        "model = \"xy-table\"",
        &format!("model = \"{}\"", "z".repeat(1_000_000)),
        1,
    );
    let path = write(&dir, "pair.toml", &text);
    let line = refusal(
        &run_to_end(
            controller(&["check", "--config", path.to_str().unwrap()]),
            "check",
        ),
        "long value",
    );
    assert!(line.len() < 500, "{} bytes: {}", line.len(), clip(&line));
    assert!(
        line.contains(&format!("unknown variant `{}…`", "z".repeat(80))),
        "{line}"
    );
    assert!(!line.contains(&"z".repeat(81)), "{line}");

    // A JSON problem's long string: the same.
    let path = write(
        &dir,
        "p.json",
        &format!(
            "{{\"A\": [[\"{}\"]], \"B\": [[0]], \"Q\": [[1]], \"R\": [[1]], \"T\": 0.1}}",
            "x".repeat(500_000)
        ),
    );
    let line = refusal(
        &run_to_end(
            controller(&["dlq", "--problem", path.to_str().unwrap()]),
            "dlq",
        ),
        "long JSON string",
    );
    let message = line
        .strip_prefix(&format!("controller: error: {}: ", path.display()))
        .unwrap_or_else(|| panic!("{}", clip(&line)));
    assert!(message.chars().count() <= 200, "{message}");
    assert!(
        message.starts_with(&format!(
            "not a dlq problem: invalid type: string \"{}…\", expected f64",
            "x".repeat(80)
        )),
        "{message}"
    );
}

#[test]
fn a_big_x0_array_is_refused_at_once() {
    let dir = scratch("bounds-x0");
    let base = shipped("xy-tracker-100ms.toml");
    let with_x0 = |n: usize| {
        base.replacen(
            "x0 = [0.0, 0.0, 0.0, 0.0]",
            &format!("x0 = [{}0.0]", "0.0, ".repeat(n - 1)),
            1,
        )
    };
    // Just under the limit: parsed (1 MB), then refused by its length.
    let under = with_x0(200_000);
    assert!(under.len() as u64 <= MAX_CONFIG_BYTES);
    let path = write(&dir, "pair.toml", &under);
    let line = refusal(
        &run_to_end(
            controller(&["check", "--config", path.to_str().unwrap()]),
            "check",
        ),
        "x0 under the limit",
    );
    assert!(
        line.ends_with(
            "pair.toml: field `plant.x0`: has 200000 entries, model xy-table has 4 states"
        ),
        "{line}"
    );
    // Over the limit: not parsed.
    let over = with_x0(220_000);
    assert!(over.len() as u64 > MAX_CONFIG_BYTES);
    let path = write(&dir, "pair.toml", &over);
    let line = refusal(
        &run_to_end(
            controller(&["check", "--config", path.to_str().unwrap()]),
            "check",
        ),
        "x0 over the limit",
    );
    assert!(
        line.ends_with(&format!(
            "pair.toml: {} bytes, over the 1048576-byte limit of a config file: refused without reading it",
            over.len()
        )),
        "{line}"
    );
}

/// The header of a gain-table file: magic, version 3, the stated payload length, a checksum.
fn table_header(stated: u64) -> Vec<u8> {
    let mut h = b"RCTLGAIN".to_vec();
    h.extend_from_slice(&3u32.to_le_bytes());
    h.extend_from_slice(&stated.to_le_bytes());
    h.extend_from_slice(&0u32.to_le_bytes());
    h
}

fn table_info(path: &Path) -> String {
    refusal(
        &run_to_end(
            controller(&["table", "info", path.to_str().unwrap()]),
            "table info",
        ),
        &path.display().to_string(),
    )
}

#[test]
fn table_info_judges_a_file_by_its_header_before_reading_it() {
    let dir = scratch("bounds-table");
    let zeros = "the file starts with \"\\0\\0\\0\\0\\0\\0\\0\\0\" instead of \"RCTLGAIN\"";

    assert_eq!(
        table_info(Path::new("/dev/zero")),
        format!("controller: error: /dev/zero: not a gain table: {zeros}")
    );

    let big = dir.join("sparse.gains");
    sparse(&big, 3 << 30);
    assert_eq!(
        table_info(&big),
        format!(
            "controller: error: {}: not a gain table: {zeros}",
            big.display()
        )
    );

    let config = workspace_root().join("configs/xy-tracker-100ms.toml");
    let line = table_info(&config);
    assert!(
        line.ends_with("xy-tracker-100ms.toml: not a gain table: the file starts with \"# The X-\" instead of \"RCTLGAIN\""),
        "{line}"
    );

    // The header states more than the file holds: said before the payload is read.
    let short = dir.join("short.gains");
    let mut bytes = table_header(1000);
    bytes.extend_from_slice(&[0; 10]);
    std::fs::write(&short, &bytes).unwrap();
    assert_eq!(
        table_info(&short),
        format!(
            "controller: error: {}: truncated: the header states a 1000-byte payload, only 10 bytes follow it",
            short.display()
        )
    );

    // The header states 1 KiB, the file is 3 GB (sparse): trailing bytes, said at once.
    let grown = dir.join("grown.gains");
    let mut bytes = table_header(1024);
    bytes.extend_from_slice(&[0; 1024]);
    std::fs::write(&grown, &bytes).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&grown)
        .unwrap()
        .set_len(3 << 30)
        .unwrap();
    let extra = (3u64 << 30) - 24 - 1024;
    assert_eq!(
        table_info(&grown),
        format!(
            "controller: error: {}: trailing bytes: {extra} bytes follow the 1024-byte payload",
            grown.display()
        )
    );

    // A header stating 2 GiB in a file that long: over the payload limit, not read.
    let huge = dir.join("huge.gains");
    std::fs::write(&huge, table_header(2 << 30)).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&huge)
        .unwrap()
        .set_len(24 + (2 << 30))
        .unwrap();
    assert_eq!(
        table_info(&huge),
        format!(
            "controller: error: {}: the payload is 2147483648 bytes, more than the 1073741824-byte limit of a gain table",
            huge.display()
        )
    );
}

#[test]
fn a_missing_file_prints_its_os_error_once() {
    let dir = scratch("bounds-missing");
    let missing = dir.join("missing");
    let m = missing.to_str().unwrap();
    let os = "No such file or directory (os error 2)";
    let cases: [(&PathBuf, Vec<&str>, String); 5] = [
        (
            &binaries().controller,
            vec!["table", "info", m],
            format!("controller: error: cannot read {m}: {os}"),
        ),
        (
            &binaries().controller,
            vec!["check", "--config", m],
            format!("controller: error: {m}: cannot read: {os}"),
        ),
        (
            &binaries().controller,
            vec!["dlq", "--problem", m],
            format!("controller: error: {m}: cannot read: {os}"),
        ),
        (
            &binaries().controller,
            vec!["report", m],
            format!("controller: error: cannot report on {m}: {m}/summary.json: cannot read: {os}"),
        ),
        (
            &binaries().plant_sim,
            vec![
                "simulate",
                "--model",
                "xy-table",
                "--x0",
                "0,0,0,0",
                "--input",
                m,
                "--t-final",
                "1",
            ],
            format!("plant-sim: error: {m}: cannot read: {os}"),
        ),
    ];
    for (bin, args, expected) in cases {
        let mut c = Command::new(bin);
        c.args(&args);
        let line = refusal(&run_to_end(c, args[0]), args[0]);
        assert_eq!(line.matches(os).count(), 1, "{line}");
        assert_eq!(line, expected);
    }
}

#[test]
fn an_input_file_over_its_limit_is_refused_by_its_size() {
    let dir = scratch("bounds-input");
    let input = dir.join("u.csv");
    sparse(&input, (32 << 20) + 1);
    let mut c = Command::new(&binaries().plant_sim);
    c.args([
        "simulate",
        "--model",
        "xy-table",
        "--x0",
        "0,0,0,0",
        "--input",
        input.to_str().unwrap(),
        "--t-final",
        "1",
    ]);
    assert_eq!(
        refusal(&run_to_end(c, "simulate"), "simulate"),
        format!(
            "plant-sim: error: {}: 33554433 bytes, over the 33554432-byte limit of an input file: refused without reading it",
            input.display()
        )
    );
}

/// [`pair_tests::run_to_end`] with 120 s (a reader that read a sparse 3 GB file whole would
/// take that long).
fn run_to_end(cmd: Command, what: &str) -> Output {
    pair_tests::run_to_end(cmd, what, Duration::from_secs(120))
}
