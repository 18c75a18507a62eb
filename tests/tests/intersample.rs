//! The true state between the samples (issue 23, item 3; tracker chapter, Figs. 3.3-3.5): the
//! plant publishes it (`[plant] true_state_every`), the daemon's collector writes `truth.csv`
//! into the run directory beside `reference.csv` (the design's continuous reference), the
//! summary gives the deviation over t beside the one at the samples, and the report draws the
//! continuous trajectory. Checked against what the pair's own files must agree with: the point
//! at each sampling instant is the sample's true state to the bit, and the deviation over t is
//! recomputed here from the two files with an interpolation of the reference of its own.

use pair_tests::{
    REALTIME, config_with_mode, launch_ok, scratch_dir, unique_instance, workspace_root, write,
};
use std::collections::HashMap;
use std::path::Path;

/// A CSV file: its header and its rows, each field as text.
fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

fn num(s: &str) -> f64 {
    s.parse()
        .unwrap_or_else(|_| panic!("{s:?} is not a number"))
}

/// The reference file's state `i` at `t` by linear interpolation between its (fine, 200 per
/// interval) points: independent of the design's Hermite interpolation, and within its
/// second-order error of it (below 1e-6 m on the 0.19 ms grid of this reference).
fn reference_at(reference: &[(f64, Vec<f64>)], t: f64, i: usize) -> f64 {
    let j = reference.partition_point(|(tj, _)| *tj <= t);
    if j == 0 {
        return reference[0].1[i];
    }
    if j == reference.len() {
        return reference[j - 1].1[i];
    }
    let ((ta, xa), (tb, xb)) = (&reference[j - 1], &reference[j]);
    xa[i] + (xb[i] - xa[i]) * (t - ta) / (tb - ta)
}

struct Checked {
    over_t_m: [f64; 2],
    at_samples_m: [f64; 2],
}

/// A run's files against each other and against its summary.
fn check_run(dir: &Path, summary: &serde_json::Value, every_s: f64, what: &str) -> Checked {
    let inter = &summary["inter_sample"];
    assert_eq!(inter["file"], "truth.csv", "{what}: {inter}");
    assert_eq!(inter["every_s"].as_f64(), Some(every_s), "{what}");
    assert_eq!(inter["batches_lost"], 0, "{what}: {inter}");
    assert_eq!(inter["points_dropped"], 0, "{what}: {inter}");

    let (th, truth) = csv(&dir.join("truth.csv"));
    assert_eq!(th[0], "plant_time_s", "{what}");
    assert_eq!(inter["points"].as_u64(), Some(truth.len() as u64), "{what}");
    let times: Vec<f64> = truth.iter().map(|r| num(&r[0])).collect();
    assert!(
        times.windows(2).all(|w| w[1] > w[0]),
        "{what}: the points are in plant time order"
    );
    // One point a resolution, and no more: the gaps are the resolution (to the plant's step).
    let gaps_ok = times
        .windows(2)
        .all(|w| w[1] - w[0] > 0.5 * every_s && w[1] - w[0] < 1.5 * every_s);
    assert!(gaps_ok, "{what}: gaps between points {every_s} s apart");

    let (h, trace) = csv(&dir.join("trace.csv"));
    let (t_col, phase) = (col(&h, "plant_time_s"), col(&h, "phase"));
    let run: Vec<&Vec<String>> = trace.iter().filter(|r| r[phase] == "run").collect();
    let t0 = num(&run[0][t_col]);
    let t_end = num(&run.last().unwrap()[t_col]);
    let by_time: HashMap<String, &Vec<String>> = truth.iter().map(|r| (r[0].clone(), r)).collect();
    let mut at_samples = [0.0f64; 2];
    let mut matched = 0;
    for r in &run {
        for i in 0..2 {
            let d = num(&r[col(&h, &format!("true{}", i + 1))])
                - num(&r[col(&h, &format!("xref{}", i + 1))]);
            at_samples[i] = at_samples[i].max(d.abs());
        }
        // A sampling instant on the resolution's grid has its point: the sample's true state,
        // written by two different writers from the plant's one integration.
        if let Some(p) = by_time.get(&r[t_col]) {
            for i in 0..4 {
                assert_eq!(
                    num(&p[1 + i]),
                    num(&r[col(&h, &format!("true{}", i + 1))]),
                    "{what}: state {i} at t = {} s",
                    r[t_col]
                );
            }
            matched += 1;
        }
    }
    assert!(
        matched >= run.len() - 1,
        "{what}: {matched} of {} samples have their point",
        run.len()
    );

    // The deviation over t, recomputed from the files.
    let (rh, rrows) = csv(&dir.join("reference.csv"));
    let rt = col(&rh, "t_s");
    let reference: Vec<(f64, Vec<f64>)> = rrows
        .iter()
        .map(|r| {
            (
                num(&r[rt]),
                (1..=4)
                    .map(|i| num(&r[col(&rh, &format!("x{i}"))]))
                    .collect(),
            )
        })
        .collect();
    let mut over_t = [0.0f64; 2];
    for (t, p) in times.iter().zip(&truth) {
        if *t < t0 - 1e-9 || *t > t_end + 1e-9 {
            continue;
        }
        for i in 0..2 {
            let d = num(&p[1 + i]) - reference_at(&reference, t - t0, i);
            over_t[i] = over_t[i].max(d.abs());
        }
    }
    let dev = &inter["deviation"];
    for i in 0..2 {
        let s_over = dev["true_error_max"][i].as_f64().unwrap();
        let s_at = dev["true_error_max_at_samples"][i].as_f64().unwrap();
        assert!(
            (s_over - over_t[i]).abs() < 1e-6,
            "{what}: state {i} over t, summary {s_over} vs recomputed {}",
            over_t[i]
        );
        assert!(
            (s_at - at_samples[i]).abs() < 1e-12,
            "{what}: state {i} at the samples, summary {s_at} vs the trace's {}",
            at_samples[i]
        );
        assert!(s_over >= s_at, "{what}: the samples are points of t");
    }
    Checked {
        over_t_m: over_t,
        at_samples_m: at_samples,
    }
}

/// The realizable scenarios of Figs. 3.3-3.5 in lock-step: the deviation exists between the
/// samples (the piecewise-constant input), and smaller sampling times track better ("Clearly,
/// expected, smaller sampling times allow better tracking of the reference state trajectory").
#[test]
fn the_realizable_scenarios_record_the_deviation_between_the_samples() {
    let mut found = Vec::new();
    for t in ["60ms", "100ms", "200ms"] {
        let instance = unique_instance(&format!("between-{t}"));
        let dir = scratch_dir(&instance);
        let config = workspace_root().join(format!("configs/xy-tracker-realizable-{t}.toml"));
        let out = dir.join("run");
        let summary = launch_ok(&config, &instance, &out, &[], &instance);
        assert_eq!(summary["outcome"], "completed", "{t}: {summary}");
        assert_eq!(summary["run_dir"], out.display().to_string(), "{t}");
        let c = check_run(&out, &summary, 0.01, t);
        eprintln!(
            "{t}: max |true - x_r(t)| over t X {:.2} mm, Y {:.2} mm; at the samples X {:.2} mm, Y {:.2} mm",
            c.over_t_m[0] * 1e3,
            c.over_t_m[1] * 1e3,
            c.at_samples_m[0] * 1e3,
            c.at_samples_m[1] * 1e3
        );
        // Between the samples the deviation is larger than at them on both axes.
        assert!(
            (0..2).all(|i| c.over_t_m[i] > c.at_samples_m[i]),
            "{t}: over t {:?} m, at the samples {:?} m",
            c.over_t_m,
            c.at_samples_m
        );
        // The report draws the continuous trajectory: its figure exists and decodes.
        let report = std::process::Command::new(&pair_tests::binaries().controller)
            .arg("report")
            .arg(&out)
            .output()
            .unwrap();
        pair_tests::assert_ok(&report, "controller report");
        let png = std::fs::File::open(out.join("report/tracking_x1.png")).unwrap();
        png::Decoder::new(png).read_info().unwrap();
        found.push(c.over_t_m);
        let _ = std::fs::remove_dir_all(&dir);
    }
    for i in 0..2 {
        assert!(
            found[0][i] < found[1][i] && found[1][i] < found[2][i],
            "state {i}: the deviation over t at 60, 100, 200 ms is {:?} m",
            found.iter().map(|f| f[i]).collect::<Vec<_>>()
        );
    }
}

/// A real-time plant records between the samples too, at the end of its own RK4 steps.
#[test]
fn a_real_time_run_records_the_true_state_between_the_samples() {
    let instance = unique_instance("between-rt");
    let dir = scratch_dir(&instance);
    let root = workspace_root().join("configs");
    let text = config_with_mode("xy-tracker-realizable-100ms.toml", REALTIME, "1.2s")
        .replace(
            "\"../tables/",
            &format!("\"{}/", root.join("../tables").display()),
        )
        .replace(
            "\"trajectories/",
            &format!("\"{}/", root.join("trajectories").display()),
        );
    let config = write(&dir, "realtime.toml", &text);
    let out = dir.join("run");
    let summary = launch_ok(&config, &instance, &out, &[], &instance);
    assert_eq!(summary["mode"], "realtime", "{summary}");
    let inter = &summary["inter_sample"];
    assert_eq!(inter["batches_lost"], 0, "{inter}");
    // 1.2 s of motion at 10 ms, and the approach's or the last interval's few more.
    let points = inter["points"].as_u64().unwrap();
    assert!((119..=140).contains(&points), "{points} points: {inter}");
    let (_, truth) = csv(&out.join("truth.csv"));
    assert_eq!(truth.len() as u64, points);
    let dev = &inter["deviation"]["true_error_max"];
    assert!(
        dev[0].as_f64().unwrap() < 0.05,
        "X within 5 cm of x_r(t) in real time: {dev}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
