//! The design tools through the controller binary: `dlq`, `design`, `table info`, `launch`
//! designing and caching a scenario's gain table, and `montecarlo` over the LQG scenario.

use pair_tests::*;
use std::process::Command;

fn controller(args: &[&str]) -> std::process::Output {
    Command::new(&binaries().controller)
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run controller")
}

/// A shipped scenario in a scratch directory, its table kept there too.
fn scenario(shipped: &str, instance: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let dir = scratch_dir(instance);
    let text = std::fs::read_to_string(workspace_root().join("configs").join(shipped)).unwrap();
    let table_line = text
        .lines()
        .find(|l| l.starts_with("table = "))
        .expect("a [design] table line");
    let mut text = text.replace(table_line, "table = \"table.rctl\"");
    // A trajectory file stays where the shipped config has it.
    if let Some(line) = text
        .lines()
        .find(|l| l.starts_with("path = "))
        .map(str::to_string)
    {
        let rel = line.trim_start_matches("path = ").trim_matches('"');
        let abs = workspace_root().join("configs").join(rel);
        text = text.replace(&line, &format!("path = {:?}", abs.display().to_string()));
    }
    (write(&dir, "pair.toml", &text), dir.join("table.rctl"))
}

#[test]
fn dlq_prints_the_regulator_as_json() {
    let instance = unique_instance("dlq");
    let dir = scratch_dir(&instance);
    let p = write(
        &dir,
        "p.json",
        r#"{"A": [[0,1],[0,0]], "B": [[0],[1]], "Q": [[1,0],[0,0]], "R": [[0]], "T": 0.1, "N": 3}"#,
    );
    let out = controller(&["dlq", "--problem", p.to_str().unwrap()]);
    assert_ok(&out, "");
    let s = json_stdout(&out);
    assert!((s["Phi"][0][1].as_f64().unwrap() - 0.1).abs() < 1e-14);
    assert!((s["Gamma"][0][0].as_f64().unwrap() - 0.005).abs() < 1e-14);
    // R = 0, yet R_k = q1 T^5 / 20 > 0.
    assert!((s["Rk"][0][0].as_f64().unwrap() - 0.1f64.powi(5) / 20.0).abs() < 1e-15);
    assert_eq!(s["gains"].as_array().unwrap().len(), 3);
    for key in ["Qk", "Mk", "F", "S"] {
        assert!(s[key].is_array(), "{key}");
    }
    let bad = write(
        &dir,
        "bad.json",
        r#"{"A": [[0,1],[0,0]], "B": [[0],[1]], "Q": [[0,0],[0,0]], "R": [[0]], "T": 0.1}"#,
    );
    let out = controller(&["dlq", "--problem", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not positive definite"));
}

#[test]
fn design_writes_a_table_that_table_info_reads_and_a_corrupted_one_is_refused() {
    let instance = unique_instance("design-info");
    let (cfg, _) = scenario("xy-tracker-100ms.toml", &instance);
    let table = cfg.with_file_name("out.rctl");
    let out = controller(&[
        "design",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        table.to_str().unwrap(),
        "--json",
    ]);
    assert_ok(&out, "");
    let mut designed = json_stdout(&out);
    // The first-order checks of each period (the X-Y table: constant, every window alike).
    let gramian = designed
        .as_object_mut()
        .unwrap()
        .remove("gramian")
        .expect("design --json has the checks");
    let checks = gramian.as_array().unwrap();
    assert_eq!(checks.len(), 3);
    for c in checks {
        let n = c["k"].as_array().unwrap().len();
        assert_eq!(c["window_intervals"], 4);
        let s = c["controllability"]["sigma_min"].as_array().unwrap();
        assert_eq!((s.len(), c["t_k_s"].as_array().unwrap().len()), (n, n));
        assert!(s.iter().all(|v| v.as_f64().unwrap() > 0.0), "{c}");
        assert!(c["reconstructibility"].is_null());
    }
    let out = controller(&["table", "info", table.to_str().unwrap(), "--json"]);
    assert_ok(&out, "");
    let info = json_stdout(&out);
    assert_eq!(info, designed);
    assert_eq!(info["model"], "xy-table");
    assert_eq!(info["t_final_s"].as_f64().unwrap(), 1.2);
    let horizons: Vec<u64> = info["periods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["horizon"].as_u64().unwrap())
        .collect();
    assert_eq!(horizons, vec![20, 12, 6]);
    let mut bytes = std::fs::read(&table).unwrap();
    let i = bytes.len() / 2;
    bytes[i] ^= 0x10;
    std::fs::write(&table, &bytes).unwrap();
    let out = controller(&["table", "info", table.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("corrupted") && err.contains("out.rctl"),
        "{err}"
    );
}

#[test]
fn launch_designs_the_table_caches_it_and_redesigns_when_the_design_changes() {
    let instance = unique_instance("launch-cache");
    let (cfg, table) = scenario("xy-tracker-100ms.toml", &instance);
    let run = |tag: &str| {
        let out = launch(
            &cfg,
            &format!("{instance}-{tag}"),
            &cfg.with_file_name(format!("run-{tag}")),
        );
        assert_ok(&out, "");
        json_stdout(&out)
    };
    let s = run("a");
    assert_eq!(s["outcome"], "completed");
    // The motion at T = 100 ms stays within 1 cm at the samples (noise and backlash included).
    let max = s["tracking_error_max"].as_array().unwrap();
    assert!(
        max[0].as_f64().unwrap() < 0.01 && max[1].as_f64().unwrap() < 0.01,
        "{s}"
    );
    let first = std::fs::read(&table).expect("launch wrote the table");
    let mtime = std::fs::metadata(&table).unwrap().modified().unwrap();
    run("b");
    assert_eq!(
        std::fs::metadata(&table).unwrap().modified().unwrap(),
        mtime,
        "a fresh table was designed again"
    );
    // Another terminal weight: another design hash, a new table.
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("h = [3e3, 3e3, 1e3, 1e3]", "h = [1e3, 1e3, 1e3, 1e3]");
    std::fs::write(&cfg, text).unwrap();
    run("c");
    assert_ne!(
        std::fs::read(&table).unwrap(),
        first,
        "a stale table was used"
    );
}

#[test]
fn the_perturbation_scenario_runs_within_1_cm_at_the_samples() {
    let instance = unique_instance("perturbation");
    let (cfg, _) = scenario("xy-perturbation-100ms.toml", &instance);
    let s = launch_ok(&cfg, &instance, &cfg.with_file_name("run"), &[], "");
    assert_eq!(s["outcome"], "completed");
    let max = s["tracking_error_max"].as_array().unwrap();
    assert!(
        max[0].as_f64().unwrap() < 0.01 && max[1].as_f64().unwrap() < 0.01,
        "{s}"
    );
}

#[test]
fn the_lqg_scenarios_design_their_compensator_and_run_on_the_measured_angles() {
    for (shipped, outputs) in [
        ("ibm7535-lqg-70ms.toml", 2),
        ("ibm7535-lqg-70ms-full.toml", 4),
    ] {
        let instance = unique_instance("lqg");
        let (cfg, table) = scenario(shipped, &instance);
        let s = launch_ok(
            &cfg,
            &instance,
            &cfg.with_file_name("run"),
            &[],
            format_args!("{shipped}"),
        );
        assert_eq!(s["outcome"], "completed");
        let info = json_stdout(&controller(&[
            "table",
            "info",
            table.to_str().unwrap(),
            "--json",
        ]));
        assert_eq!(info["n_outputs"], outputs);
        assert_eq!(info["periods"][0]["has_estimator"], true);
        assert_eq!(
            info["periods"][0]["horizon"], 23,
            "the time-optimal plan on the 70 ms grid: 23 periods = 1.61 s"
        );
        assert_eq!(info["t_final_s"], 1.61, "{info}");
    }
}

/// RMS over the trace of `true_i - xref_i` for the joint angles.
fn rms_true_deviation(trace: &str) -> [f64; 2] {
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    };
    let (t1, t2, r1, r2) = (col("true1"), col("true2"), col("xref1"), col("xref2"));
    let (mut sq, mut n) = ([0.0f64; 2], 0.0);
    for l in lines {
        let v: Vec<f64> = l
            .split(',')
            .map(|s| s.parse().unwrap_or(f64::NAN))
            .collect();
        sq[0] += (v[t1] - v[r1]).powi(2);
        sq[1] += (v[t2] - v[r2]).powi(2);
        n += 1.0;
    }
    sq.map(|s| (s / n).sqrt())
}

#[test]
fn in_lock_step_the_lqg_compensator_keeps_the_arm_near_its_trajectory_where_open_loop_drifts() {
    for shipped in ["ibm7535-lqg-70ms.toml", "ibm7535-lqg-70ms-full.toml"] {
        let mut rms = Vec::new();
        for open_loop in [false, true] {
            let instance = unique_instance("lqg-open-loop");
            let (cfg, _) = scenario(shipped, &instance);
            if open_loop {
                let text = std::fs::read_to_string(&cfg)
                    .unwrap()
                    .replace("kind = \"table\"", "kind = \"table\"\nopen_loop = true");
                std::fs::write(&cfg, text).unwrap();
            }
            let out = launch(&cfg, &instance, &cfg.with_file_name("run"));
            assert_ok(&out, "");
            let trace =
                std::fs::read_to_string(cfg.with_file_name("run").join("trace.csv")).unwrap();
            rms.push(rms_true_deviation(&trace));
        }
        let weighted = |r: &[f64; 2]| (10.0 * r[0] * r[0] + r[1] * r[1]).sqrt();
        eprintln!(
            "{shipped}: RMS true deviation at the samples, closed loop {:?} rad, open loop {:?} rad",
            rms[0], rms[1]
        );
        assert!(
            weighted(&rms[0]) < 0.5 * weighted(&rms[1]),
            "{shipped}: closed {:?} vs open {:?}",
            rms[0],
            rms[1]
        );
    }
}

#[test]
fn place_prints_the_weights_and_refuses_an_infeasible_request_with_the_reason() {
    let example = workspace_root().join("configs/place/example.json");
    let out = controller(&["place", "--json", "--problem", example.to_str().unwrap()]);
    assert_ok(&out, "");
    let s = json_stdout(&out);
    let problem: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&example).unwrap()).unwrap();
    let n = problem["G"].as_array().unwrap().len();
    for key in ["Q", "P"] {
        assert_eq!(s[key].as_array().unwrap().len(), n, "{key}: {s}");
    }
    assert_eq!(s["achieved_poles"].as_array().unwrap().len(), n);
    // Every prescribed pole achieved (as a set).
    let want = problem["poles"].as_array().unwrap();
    for p in want {
        let (re, im) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
        assert!(
            s["achieved_poles"].as_array().unwrap().iter().any(|a| {
                (a[0].as_f64().unwrap() - re).abs() < 1e-6
                    && (a[1].as_f64().unwrap() - im).abs() < 1e-6
            }),
            "{re}+{im}i not achieved: {s}"
        );
    }

    // lambda = 2 to mu = 0.9: lambda * mu > 1, no Q >= 0 gives it.
    let instance = unique_instance("place");
    let dir = scratch_dir(&instance);
    let bad = write(
        &dir,
        "bad.json",
        r#"{"G": [[2.0]], "H": [[1.0]], "R": [[1.0]], "poles": [[0.9, 0.0]]}"#,
    );
    let out = controller(&["place", "--json", "--problem", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("infeasible") && err.contains("lambda*mu"),
        "{err}"
    );
}

#[test]
fn bangbang_and_trajopt_print_their_json_and_write_trajectory_files() {
    let instance = unique_instance("timeopt");
    let dir = scratch_dir(&instance);
    let bb = dir.join("bb.csv");
    let out = controller(&[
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
        bb.to_str().unwrap(),
    ]);
    assert_ok(&out, "");
    let s = json_stdout(&out);
    // The thesis' 3-switch solution: t_f about 1.085 s, u1 switching once, u2 twice.
    assert!((f64_at(&s, "t_final") - 1.085).abs() < 0.005, "{s}");
    assert_eq!(s["switch_times"][0].as_array().unwrap().len(), 1);
    assert_eq!(s["switch_times"][1].as_array().unwrap().len(), 2);
    assert!(f64_at(&s, "terminal_error") < 1e-6);
    assert_eq!(s["pmp"]["satisfied"], true, "{s}");
    assert_eq!(s["pmp"]["rank"], 4);
    for key in ["costate0", "max_mismatch"] {
        assert!(!s["pmp"][key].is_null(), "{key}");
    }
    let text = std::fs::read_to_string(&bb).unwrap();
    assert!(text.starts_with("# robotctl trajectory v1"), "{text:.200}");

    let tr = dir.join("tr.csv");
    let out = controller(&[
        "trajopt",
        "--model",
        "ibm7535",
        "--x0",
        "0,0,0,0",
        "--xf",
        "0.3,0,0,0",
        "--intervals",
        "6",
        "--json",
        "--out",
        tr.to_str().unwrap(),
    ]);
    assert_ok(&out, "");
    let s = json_stdout(&out);
    let u = s["u"].as_array().unwrap();
    assert_eq!(u.len(), 6);
    for row in u {
        let row = row.as_array().unwrap();
        assert!(row[0].as_f64().unwrap().abs() <= 25.0 + 1e-9);
        assert!(row[1].as_f64().unwrap().abs() <= 9.0 + 1e-9);
    }
    assert!(f64_at(&s, "terminal_error") < 1e-4, "{s}");
    for key in ["t_final", "iterations", "seconds"] {
        assert!(s[key].is_number(), "{key}: {s}");
    }
    assert!(
        std::fs::read_to_string(&tr)
            .unwrap()
            .starts_with("# robotctl trajectory v1")
    );
}

#[test]
fn every_shipped_config_passes_check() {
    let mut checked = 0;
    for entry in std::fs::read_dir(workspace_root().join("configs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let out = controller(&["check", "--config", path.to_str().unwrap()]);
        assert_ok(&out, format_args!("{}", path.display()));
        checked += 1;
    }
    assert!(checked >= 16, "only {checked} configs");
}

/// One X-Y time-optimal tracker scenario, lock-step in process: its summary and its table's
/// `table info`.
fn timeopt_run(shipped: &str, tag: &str) -> (serde_json::Value, serde_json::Value) {
    let instance = unique_instance(tag);
    let (cfg, table) = scenario(shipped, &instance);
    let out = launch_with(
        &cfg,
        &instance,
        &cfg.with_file_name("run"),
        &["--in-process"],
    );
    assert_ok(&out, shipped);
    let s = json_stdout(&out);
    assert_eq!(s["outcome"], "completed", "{shipped}: {s}");
    let info = json_stdout(&controller(&[
        "table",
        "info",
        table.to_str().unwrap(),
        "--json",
    ]));
    (s, info)
}

/// The thesis' claim (tracker chapter, section 3.4, Figs. 3.7-3.10): "using sampling times up
/// to 100mS results in tracking errors smaller than 1 cm". The run's error at the samples
/// (the measured state, X on the motor-side encoder, against the reference), both axes.
fn assert_within_1_cm(shipped: &str, s: &serde_json::Value) {
    let max = s["tracking_error_max"].as_array().unwrap();
    let (x, y) = (max[0].as_f64().unwrap(), max[1].as_f64().unwrap());
    eprintln!(
        "{shipped}: max |x - x_ref| at the samples X {:.3} cm, Y {:.3} cm",
        x * 100.0,
        y * 100.0
    );
    assert!(x < 0.01 && y < 0.01, "{shipped}: {s}");
}

#[test]
fn the_x_y_tracker_follows_the_time_optimal_reference_planned_with_the_conservative_bound() {
    let shipped = "xy-tracker-timeopt-100ms.toml";
    let (s, info) = timeopt_run(shipped, "xy-timeopt");
    assert_within_1_cm(shipped, &s);
    assert_eq!(
        s["saturated_ticks"], 0,
        "the conservative plan leaves room: {s}"
    );
    // Planned on the 100 ms grid: 8 periods, not time-scaled.
    assert_eq!(info["t_final_s"], 0.8, "{info}");
    assert_eq!(info["periods"][0]["horizon"], 8, "{info}");
}

/// `controller montecarlo` over the LQG scenario (angles measured, the initial state drawn from
/// N(x0, Sigma0)): the files, the statistics' known answers at the start (the estimate is x0 for
/// every realization, so its error's sample covariance is Sigma0 = P_0), the predictor's
/// covariance beside the sample one along the motion, and its refusals.
#[test]
fn montecarlo_of_the_lqg_scenario_sets_the_sample_covariance_beside_the_predictor_s() {
    let instance = unique_instance("montecarlo-lqg");
    let (cfg, _) = scenario("ibm7535-lqg-70ms.toml", &instance);
    let out_dir = cfg.with_file_name("mc");
    let runs = 160usize;
    let out = controller(&[
        "montecarlo",
        "--config",
        cfg.to_str().unwrap(),
        "--runs",
        &runs.to_string(),
        "--jobs",
        "2",
        "--out",
        out_dir.to_str().unwrap(),
        "--json",
    ]);
    assert_ok(&out, "montecarlo");
    let report = json_stdout(&out);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("montecarlo.json")).unwrap())
            .unwrap();
    assert_eq!(file, report, "montecarlo.json is what --json printed");
    let png = std::fs::read(out_dir.join("envelope.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    assert_eq!(report["runs"], runs);
    assert_eq!(report["seed"], 1, "the config's seed");
    let s = &report["statistics"];
    let est = &s["estimation"];
    let sigma0 = [0.01, 0.01, 0.09, 0.09];
    let t_s = s["t_s"].as_array().unwrap();
    assert_eq!(t_s.len(), 43, "ticks 0..=42 of the 3 s run at 70 ms");
    assert!((s["t_final_s"].as_f64().unwrap() - 1.61).abs() < 1e-9);
    // At t = 0: the sample covariance of x^ - x = x0_bar - x0 is Sigma0, which is P_0.
    // Sampling error of a variance over 160 draws: sqrt(2/159) = 11 % of it; bounds at 4 of
    // those (the bound on an off-diagonal entry: 4 sqrt(s_ii s_jj / 159)).
    let p0 = est["predictor_covariance"][0].as_array().unwrap();
    let c0 = est["sample_covariance"][0].as_array().unwrap();
    for i in 0..4 {
        for j in 0..4 {
            let (p, c) = (
                p0[4 * i + j].as_f64().unwrap(),
                c0[4 * i + j].as_f64().unwrap(),
            );
            if i == j {
                assert!((p - sigma0[i]).abs() < 1e-15, "P_0[{i}][{i}] = {p}");
                assert!(
                    (c / p - 1.0).abs() < 0.45,
                    "sample variance {i}: {c} vs {p}"
                );
            } else {
                assert_eq!(p, 0.0);
                let bound = 4.0 * (sigma0[i] * sigma0[j] / 159.0).sqrt();
                assert!(c.abs() < bound, "sample covariance [{i}][{j}] = {c}");
            }
        }
    }
    // Along the motion the predictor's variances, made on the linearized model, are the sample
    // ones within what the linearization leaves (about 1.1-1.3 measured at 200 runs: the
    // deviations of 0.1 rad are not small for the arm's nonlinearity).
    for (i, r) in est["median_variance_ratio"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let r = r.as_f64().unwrap();
        assert!((0.7..1.8).contains(&r), "state {i}: variance ratio {r}");
    }
    // The tracking error's spread at the start is Sigma0's, and percentiles are ordered.
    for (i, e) in s["tracking_error"].as_array().unwrap().iter().enumerate() {
        let sd0 = e["sd"][0].as_f64().unwrap();
        assert!(
            (sd0 / sigma0[i].sqrt() - 1.0).abs() < 0.25,
            "state {i}: {sd0}"
        );
        let end = &e["at_end"];
        assert!(
            end["p5"].as_f64() <= end["p50"].as_f64() && end["p50"].as_f64() <= end["p95"].as_f64()
        );
    }

    // Refusals: one realization; a plant without noise.
    let one = controller(&[
        "montecarlo",
        "--config",
        cfg.to_str().unwrap(),
        "--runs",
        "1",
    ]);
    assert!(!one.status.success());
    assert!(String::from_utf8_lossy(&one.stderr).contains("--runs 1"));
    let quiet = std::fs::read_to_string(&cfg).unwrap();
    let quiet: String = quiet
        .lines()
        .scan(false, |in_noise, l| {
            if l.starts_with('[') {
                *in_noise = l.trim() == "[plant.noise]";
            }
            Some(if *in_noise {
                String::new()
            } else {
                format!("{l}\n")
            })
        })
        .collect();
    let quiet_cfg = write(&scratch_dir(&instance), "quiet.toml", &quiet);
    let none = controller(&[
        "montecarlo",
        "--config",
        quiet_cfg.to_str().unwrap(),
        "--runs",
        "4",
    ]);
    assert!(!none.status.success());
    let err = String::from_utf8_lossy(&none.stderr);
    assert!(
        err.contains("quiet.toml") && err.contains("[plant.noise]"),
        "{err}"
    );
}

/// The thesis' Figs. 3.6 and 3.10: the time-optimal reference of the less conservative bound
/// (44), 8 A, tracked directly by the digital optimal tracker at 100 ms.
#[test]
fn the_x_y_tracker_follows_the_time_optimal_reference_planned_with_the_8_a_bound() {
    let shipped = "xy-tracker-timeopt-8A-100ms.toml";
    let (s, info) = timeopt_run(shipped, "xy-timeopt-8a");
    assert_within_1_cm(shipped, &s);
    // 8 A planned on the preset's model leaves 2 A for the feedback and the heavier X axis of
    // the plant (its motor side): the tick at t = 0.1 s asks for more than 10 A on X.
    assert!(s["saturated_ticks"].as_u64().unwrap() <= 1, "{s}");
    // Planned on the 100 ms grid: 6 periods, not time-scaled.
    assert!(
        (info["t_final_s"].as_f64().unwrap() - 0.6).abs() < 1e-12,
        "{info}"
    );
    assert_eq!(info["periods"][0]["horizon"], 6, "{info}");
}

/// DC-motor actuators (Shieh & McInnis (3)-(5)) end to end, lock-step in process, the X-Y
/// tracker on the 0.3 m / 0.2 m quintic with the armature voltages as inputs: designed on the
/// reduced motor model (5) against the plant with its inductance (L/R = 2 ms) and without it,
/// and designed on the full model with the currents fed back (a 6-state table). Each completes
/// without saturating, within 2.5 mm at the samples; the reduced design's error on the plant
/// with inductance is that on the plant without it to a few per cent (L/R is a fifth of the
/// 10 ms period). The arm's set-point law on voltages brings the IBM 7535 to the origin.
#[test]
fn dc_motor_designs_on_the_full_and_the_reduced_model_run_closed_loop_in_lock_step() {
    let mut position_error = Vec::new();
    for (shipped, n_states) in [
        ("xy-dc-motor.toml", 4),
        ("xy-dc-motor-reduced.toml", 4),
        ("xy-dc-motor-full.toml", 6),
    ] {
        let (s, info) = timeopt_run(shipped, "dc-motor");
        assert_eq!(info["n_states"], n_states, "{shipped}: {info}");
        assert_eq!(s["saturated_ticks"], 0, "{shipped}: {s}");
        let max = s["tracking_error_max"].as_array().unwrap();
        assert_eq!(max.len(), n_states, "{shipped}: {s}");
        let (x, y) = (max[0].as_f64().unwrap(), max[1].as_f64().unwrap());
        eprintln!(
            "{shipped}: max |x - x_ref| at the samples X {:.3} mm, Y {:.3} mm; peak |u| {} V",
            x * 1e3,
            y * 1e3,
            s["input_abs_max"]
        );
        assert!(x < 2.5e-3 && y < 2.5e-3, "{shipped}: {s}");
        assert!(
            s["input_abs_max"]
                .as_array()
                .unwrap()
                .iter()
                .all(|u| u.as_f64().unwrap() < 48.0),
            "{shipped}: {s}"
        );
        position_error.push(x);
    }
    let ratio = position_error[0] / position_error[1];
    assert!(
        (0.95..1.05).contains(&ratio),
        "reduced design, plant with L over plant without: {ratio}"
    );

    let instance = unique_instance("dc-motor-arm");
    let dir = scratch_dir(&instance);
    let cfg = workspace_root().join("configs/ibm7535-dc-motor.toml");
    let out = launch_with(&cfg, &instance, &dir.join("run"), &["--in-process"]);
    assert_ok(&out, "ibm7535-dc-motor.toml");
    let s = json_stdout(&out);
    assert_eq!(s["outcome"], "completed", "{s}");
    let last = s["tracking_error_final"].as_array().unwrap();
    assert!(
        last.iter().all(|e| e.as_f64().unwrap().abs() < 1e-3),
        "the arm at the origin within 1 mrad: {s}"
    );
}

/// The IBM 7535 on DC motors (plant with L/R = 2 ms, the currents states) under the report's
/// perturbation controller designed on the reduced motor model (5) (4 states, the voltages as
/// inputs), lock-step in process at 10 ms: it completes without saturating, within 0.5 mrad of
/// the nominal at the samples on both joints (measured 0.17 and 0.05 mrad), at most 10 V
/// (6.0 and 2.8 V).
#[test]
fn the_arm_perturbation_design_on_the_reduced_motor_model_tracks_in_lock_step() {
    let shipped = "ibm7535-dc-motor-perturbation.toml";
    let (s, info) = timeopt_run(shipped, "dc-motor-arm-pert");
    assert_eq!(info["n_states"], 4, "{info}");
    assert_eq!(s["saturated_ticks"], 0, "{s}");
    let max = s["tracking_error_max"].as_array().unwrap();
    let (e1, e2) = (max[0].as_f64().unwrap(), max[1].as_f64().unwrap());
    let u = s["input_abs_max"].as_array().unwrap();
    eprintln!(
        "{shipped}: max |q - q_ref| at the samples {:.3} mrad, {:.3} mrad; peak |v| {} V",
        e1 * 1e3,
        e2 * 1e3,
        s["input_abs_max"]
    );
    assert!(e1 < 5e-4 && e2 < 5e-4, "{s}");
    assert!(u.iter().all(|v| v.as_f64().unwrap() < 10.0), "{s}");
}
