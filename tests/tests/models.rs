//! The plant models through the binaries: offline simulation against the thesis' published
//! time-optimal motion, and every preset run by the plant process in both modes.

use pair_tests::*;
use std::process::Command;

fn simulate(args: &[&str]) -> std::process::Output {
    Command::new(&binaries().plant_sim)
        .arg("simulate")
        .args(args)
        .output()
        .expect("run simulate")
}

/// Thesis Fig. 3 (time-optimal chapter, V.III): from rest at 0 to [0.975, 0, 0, 0]; `u1` switches
/// once at 0.5423 s, `u2` twice at 0.088 s and 0.588 s, `t_f = 1.085 s`. The text suggests
/// starting with `u1` positive and `u2` negative (u2 then adds to u1's acceleration of link 1).
fn fig3_input(u1_sign: f64, u2_sign: f64) -> String {
    let (a, b) = (25.0 * u1_sign, 9.0 * u2_sign);
    format!(
        "t_s,u1,u2\n0,{a},{b}\n0.088,{a},{}\n0.5423,{},{}\n0.588,{},{b}\n",
        -b, -a, -b, -a
    )
}

#[test]
fn the_published_bang_bang_motion_of_the_ibm7535_lands_near_its_target() {
    let instance = unique_instance("fig3");
    let dir = scratch_dir(&instance);
    let u = write(&dir, "u.csv", &fig3_input(1.0, -1.0));
    let traj = dir.join("traj.csv");
    let out = simulate(&[
        "--model",
        "ibm7535",
        "--x0",
        "0,0,0,0",
        "--input",
        u.to_str().unwrap(),
        "--t-final",
        "1.085",
        "--json",
        "--out",
        traj.to_str().unwrap(),
    ]);
    assert_ok(&out, "");
    let r = json_stdout(&out);
    assert_eq!(f64_at(&r, "t_final"), 1.085);
    let x: Vec<f64> = r["x_final"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    // Switching times printed to 3-4 digits: close to the target, not on it.
    let target = [0.975, 0.0, 0.0, 0.0];
    let tol = [0.01, 0.015, 0.01, 0.025];
    for i in 0..4 {
        assert!(
            (x[i] - target[i]).abs() < tol[i],
            "x_final {x:?} vs target {target:?}"
        );
    }
    assert!(r["steps"].as_u64().unwrap() > 10);
    let csv = std::fs::read_to_string(&traj).unwrap();
    assert!(csv.contains("# model = ibm7535"));
    assert!(csv.lines().any(|l| l == "t_s,x1,x2,x3,x4,u1,u2"));
    let last = csv.lines().last().unwrap();
    assert!(last.starts_with("1.085,"), "last row {last}");

    // The other sign patterns miss by far: the published one is (+, -).
    for (s1, s2) in [(1.0, 1.0), (-1.0, -1.0), (-1.0, 1.0)] {
        let u = write(&dir, "u2.csv", &fig3_input(s1, s2));
        let out = simulate(&[
            "--model",
            "ibm7535",
            "--x0",
            "0,0,0,0",
            "--input",
            u.to_str().unwrap(),
            "--t-final",
            "1.085",
            "--json",
        ]);
        let r = json_stdout(&out);
        let miss = (r["x_final"][0].as_f64().unwrap() - 0.975).abs();
        assert!(
            miss > 0.5,
            "pattern ({s1}, {s2}) also lands near the target"
        );
    }
}

#[test]
fn simulate_refuses_bad_input_naming_the_line() {
    let instance = unique_instance("simulate-bad");
    let dir = scratch_dir(&instance);
    let u = write(&dir, "u.csv", "t_s,u1,u2\n0,25,-9\n0.5,30,0\n");
    let out = simulate(&[
        "--model",
        "ibm7535",
        "--x0",
        "0,0,0,0",
        "--input",
        u.to_str().unwrap(),
        "--t-final",
        "1",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("u.csv") && err.contains("line 3") && err.contains("beyond the bound"),
        "{err}"
    );
    let out = simulate(&[
        "--model",
        "ibm7535",
        "--x0",
        "0,0",
        "--input",
        u.to_str().unwrap(),
        "--t-final",
        "1",
    ]);
    assert!(!out.status.success());
}

#[test]
fn every_preset_runs_in_both_modes() {
    let shipped = [
        ("ibm7535-setpoint.toml", "ibm7535"),
        ("ibm7535-friction.toml", "ibm7535-friction"),
        ("arm-vertical.toml", "arm-vertical"),
        ("xy-table.toml", "xy-table"),
    ];
    for (file, model) in shipped {
        for (mode_lines, mode) in [(LOCKSTEP, "lockstep"), (REALTIME, "realtime")] {
            let instance = unique_instance(&format!("preset-{model}-{mode}"));
            let dir = scratch_dir(&instance);
            let cfg = write(
                &dir,
                "pair.toml",
                &config_with_mode(file, mode_lines, "500ms"),
            );
            let s = launch_ok(
                &cfg,
                &instance,
                &dir.join("run"),
                &[],
                format_args!("{model} {mode}"),
            );
            assert_eq!(s["model"], model);
            assert_eq!(s["mode"], mode);
            assert_eq!(s["outcome"], "completed");
            let ticks = s["ticks"].as_u64().unwrap() + s["skipped_ticks"].as_u64().unwrap();
            assert_eq!(ticks, 51, "{model} {mode}: {s}");
        }
    }
}
