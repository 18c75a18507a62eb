//! Issue 22, item 4, across the processes: the LQG scenario's ideal input is planned on the
//! 70 ms grid (`trajopt --period 70ms`), so the table's `u0_k` is the plan's input of period `k`
//! and, applied alone without noise, it drives the arm to the target: in lock-step through the
//! plant process (the open-loop config without `[plant.noise]`), and re-simulated by
//! `plant-sim simulate` (the adaptive integrator) from the inputs the run applied.
//!
//! Before (the 25-interval plan re-planned on 1.61 s and resampled onto 23 periods) the same run
//! ended at (2.4841, -0.0351) rad, (-0.0278, 0.1088) rad/s.

use pair_tests::*;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The target of the LQG motion [38].
const TARGET: [f64; 4] = [2.5, 0.0, 0.0, 0.0];
/// The plan: 23 periods of 70 ms.
const PERIODS: usize = 23;
const PERIOD_S: f64 = 0.07;

/// The shipped open-loop LQG config in a scratch directory without its plant noise: its table
/// there, its trajectory file where the shipped config has it.
fn noise_free_open_loop(instance: &str) -> PathBuf {
    let dir = scratch_dir(instance);
    let shipped = workspace_root().join("configs/ibm7535-lqg-70ms-open-loop.toml");
    let text = std::fs::read_to_string(&shipped).unwrap();
    let mut out = String::new();
    let mut in_noise = false;
    for line in text.lines() {
        if line.starts_with('[') {
            in_noise = line.trim() == "[plant.noise]";
        }
        if in_noise {
            continue;
        }
        let line = if line.starts_with("table = ") {
            "table = \"table.rctl\"".to_string()
        } else if let Some(rel) = line.strip_prefix("path = ") {
            let abs = workspace_root().join("configs").join(rel.trim_matches('"'));
            format!("path = {:?}", abs.display().to_string())
        } else {
            line.to_string()
        };
        out.push_str(&line);
        out.push('\n');
    }
    assert!(!out.contains("[plant.noise]") && !out.contains("system_intensity"));
    assert!(out.contains("open_loop = true") && out.contains("mode = \"lockstep\""));
    write(&dir, "pair.toml", &out)
}

/// The trace's rows as columns by name.
struct Trace {
    header: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Trace {
    fn read(path: &Path) -> Self {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let header = lines
            .next()
            .unwrap()
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .map(|l| {
                l.split(',')
                    .map(|s| s.parse().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        Self { header, rows }
    }

    fn col(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    }

    /// The row of sample `k`.
    fn sample(&self, k: usize) -> &[f64] {
        let c = self.col("k");
        self.rows
            .iter()
            .find(|r| r[c] == k as f64)
            .unwrap_or_else(|| panic!("no row k = {k}"))
    }

    fn true_state(&self, row: &[f64]) -> [f64; 4] {
        [1, 2, 3, 4].map(|i| row[self.col(&format!("true{i}"))])
    }
}

/// The plan's input of each period: the trajectory file's row at `k T` (10 rows a period).
fn plan_inputs() -> Vec<[f64; 2]> {
    let text = std::fs::read_to_string(
        workspace_root().join("configs/trajectories/ibm7535-2.5rad-conservative.csv"),
    )
    .unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("t_s"))
        .map(|l| l.split(',').map(|s| s.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), PERIODS * 10 + 1, "10 rows a period");
    (0..PERIODS)
        .map(|k| {
            let r = &rows[10 * k];
            assert_eq!(r[0], k as f64 * PERIOD_S, "period {k} starts at k T");
            [r[5], r[6]]
        })
        .collect()
}

#[track_caller]
fn assert_at_target(x: &[f64], what: &str) {
    let e: Vec<f64> = x.iter().zip(TARGET).map(|(a, b)| a - b).collect();
    assert!(
        e.iter().all(|v| v.abs() < 1e-3),
        "{what}: ends at {x:?} (error {e:?}), not within 1e-3 rad and 1e-3 rad/s of {TARGET:?}"
    );
}

#[test]
fn the_lqg_ideal_input_alone_ends_at_the_target_in_lock_step_and_re_simulated() {
    let instance = unique_instance("lqg-grid");
    let cfg = noise_free_open_loop(&instance);
    let run = cfg.with_file_name("run");
    let out = launch(&cfg, &instance, &run);
    assert_ok(&out, "the noise-free open-loop LQG run");
    assert_eq!(json_stdout(&out)["outcome"], "completed");
    let trace = Trace::read(&run.join("trace.csv"));

    // The inputs applied at the samples are the plan's own (never a resampled plan).
    let plan = plan_inputs();
    let (u1, u2, t) = (trace.col("u1"), trace.col("u2"), trace.col("plant_time_s"));
    for (k, u) in plan.iter().enumerate() {
        let row = trace.sample(k);
        assert_eq!([row[u1], row[u2]], *u, "sample {k}: applied input");
    }

    // (b) Lock-step through the plant process: at the final time 23 T, and at the run's end
    // (the arm at rest after the motion, the input zero).
    let at_tf = trace.sample(PERIODS);
    assert!(
        (at_tf[t] - PERIODS as f64 * PERIOD_S).abs() < 1e-9,
        "{}",
        at_tf[t]
    );
    let x_tf = trace.true_state(at_tf);
    assert_at_target(&x_tf, "lock-step at t_f = 1.61 s");
    let last = trace.rows.last().unwrap();
    assert_at_target(&trace.true_state(last), "lock-step at the run's end");
    eprintln!(
        "lock-step: at t_f {x_tf:?}, at {} s {:?}",
        last[t],
        trace.true_state(last)
    );

    // (c) `plant-sim simulate` re-simulating the inputs the run applied, adaptively.
    let mut input = String::from("t_s,u1,u2\n");
    for k in 0..PERIODS {
        let row = trace.sample(k);
        input.push_str(&format!("{},{},{}\n", row[t], row[u1], row[u2]));
    }
    let input = write(cfg.parent().unwrap(), "applied.csv", &input);
    let out = Command::new(&binaries().plant_sim)
        .arg("simulate")
        .arg("--config")
        .arg(&cfg)
        .arg("--input")
        .arg(&input)
        .args(["--t-final", "1.61", "--json"])
        .env("RUST_LOG", "warn")
        .output()
        .expect("run plant-sim simulate");
    assert_ok(&out, "plant-sim simulate of the applied input");
    let s = json_stdout(&out);
    let x: Vec<f64> = s["x_final"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    eprintln!("plant-sim simulate: {x:?}");
    assert_at_target(&x, "plant-sim simulate at t_f = 1.61 s");
}
