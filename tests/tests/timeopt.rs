//! `trajopt` and `bangbang` as a user runs them (issue 22, item 3): exit 3 with a sentence
//! when a search does not converge, the best feasible point still printed and written;
//! `--init`, `--starts`, `--max-iter`; a progress line on a terminal and nothing else on stdout.

use pair_tests::*;
use std::path::Path;
use std::process::{Command, Output};

fn controller(args: &[&str]) -> Output {
    Command::new(&binaries().controller)
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run controller")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `trajopt` from rest at 0 to `xf` (IBM 7535) on `n` intervals with `extra` flags.
fn trajopt(xf: &str, n: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "trajopt",
        "--model",
        "ibm7535",
        "--x0",
        "0,0,0,0",
        "--xf",
        xf,
        "--intervals",
        n,
        "--json",
    ];
    args.extend_from_slice(extra);
    controller(&args)
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_converged_search_exits_0_with_its_stop_and_writes_nothing_on_stderr() {
    let o = trajopt("0.3,0,0,0", "6", &[]);
    assert_ok(&o, "trajopt");
    let s = json_stdout(&o);
    assert_eq!(s["converged"], true, "{s}");
    assert!(
        ["converged", "settled"].contains(&s["stop"].as_str().unwrap()),
        "{s}"
    );
    // Off a terminal no progress line: stderr stays empty.
    assert_eq!(stderr(&o), "");
}

#[test]
fn a_search_stopped_by_its_iteration_cap_exits_3_and_still_writes_its_best_feasible_point() {
    let instance = unique_instance("timeopt-cap");
    let dir = scratch_dir(&instance);
    // A feasible start far from the optimum: the reference re-planned on 1 s (the minimum is
    // 0.63 s), and two SQP iterations from it.
    let slow = dir.join("slow.csv");
    let o = trajopt("0.3,0,0,0", "6", &["--periods", "1s", "--out", path(&slow)]);
    assert_ok(&o, "trajopt --periods 1s");
    let out = dir.join("capped.csv");
    let o = trajopt(
        "0.3,0,0,0",
        "6",
        &[
            "--init",
            path(&slow),
            "--max-iter",
            "2",
            "--out",
            path(&out),
        ],
    );
    assert_eq!(o.status.code(), Some(3), "stderr: {}", stderr(&o));
    let s = json_stdout(&o);
    assert_eq!(s["converged"], false, "{s}");
    assert_eq!(s["stop"], "iteration_cap", "{s}");
    assert_eq!(s["starts"], 1, "{s}");
    // The best feasible iterate of the two: no later than the start's 1 s.
    let t_f = f64_at(&s, "t_final");
    assert!(t_f <= 1.0 + 1e-12 && t_f > 0.6, "{s}");
    assert!(f64_at(&s, "terminal_error_rk4") < 1e-6, "{s}");
    let e = stderr(&o);
    assert!(
        e.contains("trajopt: not converged: the iteration cap was reached")
            && e.contains("--max-iter 2")
            && e.contains(&format!("written to {}", out.display())),
        "{e}"
    );
    let text = std::fs::read_to_string(&out).expect("the best feasible point is written");
    assert!(text.starts_with("# robotctl trajectory v1"), "{text:.100}");
}

#[test]
fn an_unreachable_target_exits_3_with_the_closest_approach_and_writes_nothing() {
    let instance = unique_instance("timeopt-far");
    let dir = scratch_dir(&instance);
    let out = dir.join("never.csv");
    // One interval: three unknowns (two inputs and t_f) for four terminal conditions.
    let o = trajopt("3,-2,0,0", "1", &["--out", path(&out)]);
    assert_eq!(o.status.code(), Some(3), "stderr: {}", stderr(&o));
    let s = json_stdout(&o);
    assert_eq!(s["stop"], "infeasible", "{s}");
    assert_eq!(s["converged"], false, "{s}");
    let e = stderr(&o);
    assert!(
        e.starts_with("trajopt: no feasible point: ") && e.contains("nothing written"),
        "{e}"
    );
    assert!(!out.exists());
}

#[test]
fn init_from_an_earlier_result_or_a_trajectory_file_starts_there() {
    let instance = unique_instance("timeopt-init");
    let dir = scratch_dir(&instance);
    // An earlier --json result: the same problem from it is one start ending at the same t_f.
    let first = trajopt("0.3,0,0,0", "6", &[]);
    assert_ok(&first, "trajopt");
    let a = json_stdout(&first);
    let earlier = write(&dir, "earlier.json", &a.to_string());
    let o = trajopt("0.3,0,0,0", "6", &["--init", path(&earlier)]);
    assert_ok(&o, "trajopt --init result");
    let b = json_stdout(&o);
    assert_eq!(b["starts"], 1, "{b}");
    assert!(
        (f64_at(&a, "t_final") - f64_at(&b, "t_final")).abs() < 1e-6,
        "{a}\n{b}"
    );

    // A bang-bang trajectory file (the thesis' 3-switch motion): its t_f is a lower bound of
    // every piecewise-constant solution of the same transfer.
    let bb = dir.join("bb.csv");
    let o = controller(&[
        "bangbang",
        "--model",
        "ibm7535",
        "--x0",
        "0,0,0,0",
        "--xf",
        "0.975,0,0,0",
        "--initial-signs",
        "+,-",
        "--switches",
        "1,2",
        "--json",
        "--out",
        path(&bb),
    ]);
    assert_ok(&o, "bangbang");
    let t_bb = f64_at(&json_stdout(&o), "t_final");
    let o = trajopt("0.975,0,0,0", "10", &["--init", path(&bb)]);
    assert_ok(&o, "trajopt --init trajectory");
    let p = json_stdout(&o);
    let t_p = f64_at(&p, "t_final");
    assert!(
        t_p >= t_bb - 1e-9 && t_p < 1.01 * t_bb,
        "{t_p} against {t_bb}"
    );
    assert_eq!(p["starts"], 1);

    // A file that is neither is refused with its name.
    let bad = write(&dir, "bad.json", "{\"t_final\": 1.0}");
    let o = trajopt("0.3,0,0,0", "6", &["--init", path(&bad)]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("bad.json") && e.contains("not a trajopt --json result"),
        "{e}"
    );
}

#[test]
fn bangbang_exits_3_when_its_search_finds_no_transfer_and_starts_from_an_earlier_result() {
    let instance = unique_instance("timeopt-bb");
    let dir = scratch_dir(&instance);
    let args = |extra: &[&str]| {
        let mut a = vec![
            "bangbang",
            "--model",
            "ibm7535",
            "--x0",
            "0,0,0,0",
            "--xf",
            "0.975,0,0,0",
            "--initial-signs",
            "+,-",
            "--switches",
            "1,2",
            "--json",
        ];
        a.extend_from_slice(extra);
        controller(&a)
    };
    let o = args(&["--max-iter", "1", "--starts", "1"]);
    assert_eq!(o.status.code(), Some(3), "stderr: {}", stderr(&o));
    let s = json_stdout(&o);
    assert_eq!(s["stop"], "infeasible", "{s}");
    assert!(
        stderr(&o).starts_with("bangbang: no transfer of this structure: "),
        "{}",
        stderr(&o)
    );

    let o = args(&[]);
    assert_ok(&o, "bangbang");
    let a = json_stdout(&o);
    let earlier = write(&dir, "bb.json", &a.to_string());
    let o = args(&["--init", path(&earlier)]);
    assert_ok(&o, "bangbang --init");
    let b = json_stdout(&o);
    assert!(
        (f64_at(&a, "t_final") - f64_at(&b, "t_final")).abs() < 1e-9,
        "{a}\n{b}"
    );
    // Fewer iterations from the answer than from the multi-start.
    assert!(
        b["iterations"].as_u64() < a["iterations"].as_u64(),
        "{a}\n{b}"
    );
}

/// On a terminal (a pseudo-terminal from util-linux's `script`), stderr carries the progress
/// line and stdout, redirected to a file, only the JSON object.
#[test]
fn on_a_terminal_a_progress_line_goes_to_stderr_and_stdout_keeps_only_the_result() {
    let instance = unique_instance("timeopt-tty");
    let dir = scratch_dir(&instance);
    let json = dir.join("result.json");
    let cmd = format!(
        "{} trajopt --model ibm7535 --x0 0,0,0,0 --xf 0.975,0,0,0 --intervals 20 --json > {}",
        binaries().controller.display(),
        json.display()
    );
    let o = Command::new("script")
        .args(["-qec", &cmd, "/dev/null"])
        .env("RUST_LOG", "warn")
        .output()
        .expect("run script (util-linux)");
    assert_ok(&o, "script");
    let tty = String::from_utf8_lossy(&o.stdout);
    assert!(
        tty.contains("trajopt (20 intervals): ") && tty.contains("iteration "),
        "{tty:?}"
    );
    let text = std::fs::read_to_string(&json).unwrap();
    let v: serde_json::Value = serde_json::from_str(text.trim()).expect("one JSON object");
    assert!(v["t_final"].is_number(), "{v}");
}
