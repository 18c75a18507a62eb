//! The NASA report's two manipulator linearizations (Shieh and McInnis 1987, section 3) as gain
//! tables for the vertical-plane arm, run through `controller launch --in-process`: the
//! gravity-cancellation design (`configs/arm-vertical-gravity-regions.toml`) and the
//! perturbation design (`configs/arm-vertical-perturbation.toml`) keep the arm on its 2-s
//! motion from (0.5, 0.3) to (1.4, -0.6) rad at T = 10 and 20 ms, where the same nominal input
//! applied open loop (`open_loop = true`) falls away under gravity.

use pair_tests::*;

/// A shipped scenario in a scratch directory (its table kept there), at `period`, open loop
/// or not.
fn scenario(
    shipped: &str,
    instance: &str,
    period: &str,
    open_loop: bool,
    x0: Option<&str>,
) -> std::path::PathBuf {
    let dir = scratch_dir(instance);
    let text = std::fs::read_to_string(workspace_root().join("configs").join(shipped)).unwrap();
    let table_line = text
        .lines()
        .find(|l| l.starts_with("table = "))
        .expect("a [design] table line");
    let mut text = text
        .replace(table_line, "table = \"table.rctl\"")
        .replace("period = \"10ms\"", &format!("period = \"{period}\""));
    if open_loop {
        text = text.replace("kind = \"table\"", "kind = \"table\"\nopen_loop = true");
    }
    if let Some(x0) = x0 {
        text = text.replace("x0 = [0.5, 0.3, 0.0, 0.0]", &format!("x0 = {x0}"));
    }
    write(&dir, "pair.toml", &text)
}

/// From the trace: per joint the largest and the last |true - xref| (rad), and the largest |u|
/// (N m), over the run phase.
fn figures(trace: &str) -> ([f64; 2], [f64; 2], [f64; 2]) {
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    };
    let (phase, t, r, u) = (
        col("phase"),
        [col("true1"), col("true2")],
        [col("xref1"), col("xref2")],
        [col("u1"), col("u2")],
    );
    let (mut max, mut last, mut umax) = ([0.0f64; 2], [0.0f64; 2], [0.0f64; 2]);
    let mut rows = 0;
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        if v[phase] != "run" {
            continue;
        }
        let num = |i: usize| v[i].parse::<f64>().unwrap_or(f64::NAN);
        for j in 0..2 {
            let e = num(t[j]) - num(r[j]);
            max[j] = max[j].max(e.abs());
            last[j] = e;
            umax[j] = umax[j].max(num(u[j]).abs());
        }
        rows += 1;
    }
    assert!(rows > 50, "only {rows} run rows in the trace");
    (max, last, umax)
}

#[test]
fn both_linearizations_keep_the_vertical_arm_on_its_trajectory_and_open_loop_falls_away() {
    // Bound on max |q - q_ref| at the samples, closed loop (the in-crate simulation gives
    // 0.04-0.23 mrad; 2 mrad leaves room for the plant's own integration).
    const BOUND_RAD: f64 = 2e-3;
    for shipped in [
        "arm-vertical-gravity-regions.toml",
        "arm-vertical-perturbation.toml",
    ] {
        for period in ["10ms", "20ms"] {
            let mut max_err = [[0.0; 2]; 2];
            for (i, open_loop) in [false, true].into_iter().enumerate() {
                let instance = unique_instance("armdesign");
                let cfg = scenario(shipped, &instance, period, open_loop, None);
                let run = cfg.with_file_name("run");
                let s = launch_ok(
                    &cfg,
                    &instance,
                    &run,
                    &["--in-process"],
                    format_args!("{shipped} {period}"),
                );
                assert_eq!(s["outcome"], "completed", "{s}");
                let trace = std::fs::read_to_string(run.join("trace.csv")).unwrap();
                let (max, last, umax) = figures(&trace);
                eprintln!(
                    "{shipped} T = {period}{}: max |q - q_ref| = [{:.3e}, {:.3e}] rad, final q - q_ref = [{:.3e}, {:.3e}] rad, max |u| = [{:.2}, {:.2}] N m (bounds 40, 10), saturated ticks {}",
                    if open_loop { " open loop" } else { "" },
                    max[0],
                    max[1],
                    last[0],
                    last[1],
                    umax[0],
                    umax[1],
                    s["saturated_ticks"]
                );
                max_err[i] = max;
                if !open_loop {
                    assert!(
                        max[0] < BOUND_RAD && max[1] < BOUND_RAD,
                        "{shipped} {period}: {max:?}"
                    );
                    assert!(umax[0] < 40.0 && umax[1] < 10.0, "{umax:?}");
                    // The summary's measured error agrees (lock-step, no noise).
                    let m = s["tracking_error_max"].as_array().unwrap();
                    assert!(
                        m[0].as_f64().unwrap() < BOUND_RAD && m[1].as_f64().unwrap() < BOUND_RAD
                    );
                }
            }
            // The feedback matters: open loop, the arm leaves the trajectory by far more.
            let (closed, open) = (max_err[0], max_err[1]);
            assert!(
                open[0].max(open[1]) > 100.0 * closed[0].max(closed[1]),
                "{shipped} {period}: closed {closed:?}, open {open:?}"
            );
        }
    }
}

#[test]
fn both_linearizations_pull_the_vertical_arm_back_onto_its_trajectory_from_an_offset_start() {
    // Started 0.05 rad off on both joints (x0 = (0.55, 0.25) rad, at rest) at T = 10 ms: the
    // feedback brings the arm back onto the motion well before its end.
    for shipped in [
        "arm-vertical-gravity-regions.toml",
        "arm-vertical-perturbation.toml",
    ] {
        let instance = unique_instance("armdesign-offset");
        let cfg = scenario(
            shipped,
            &instance,
            "10ms",
            false,
            Some("[0.55, 0.25, 0.0, 0.0]"),
        );
        let run = cfg.with_file_name("run");
        let s = launch_ok(
            &cfg,
            &instance,
            &run,
            &["--in-process"],
            format_args!("{shipped}"),
        );
        assert_eq!(s["outcome"], "completed", "{s}");
        let trace = std::fs::read_to_string(run.join("trace.csv")).unwrap();
        let (max, last, umax) = figures(&trace);
        eprintln!(
            "{shipped} from 0.05 rad off: max |q - q_ref| = [{:.3e}, {:.3e}] rad, final q - q_ref = [{:.3e}, {:.3e}] rad, max |u| = [{:.2}, {:.2}] N m, saturated ticks {}",
            max[0], max[1], last[0], last[1], umax[0], umax[1], s["saturated_ticks"]
        );
        assert!(max[0] <= 0.0501 && max[1] <= 0.0501, "{max:?}");
        assert!(last[0].abs() < 2e-3 && last[1].abs() < 2e-3, "{last:?}");
    }
}
