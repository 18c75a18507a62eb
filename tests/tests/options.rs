//! Plant options through the processes: backlash, noise, sensors, on every preset in both modes.

use pair_tests::*;
use std::process::Command;

/// Peak-to-peak of column `col` of a trace over plant times after `t_from` s.
fn peak_to_peak(trace: &str, col: &str, t_from: f64) -> f64 {
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let ti = header.iter().position(|h| *h == "plant_time_s").unwrap();
    let ci = header.iter().position(|h| *h == col).unwrap();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        if v[ti].parse::<f64>().unwrap() > t_from {
            let x: f64 = v[ci].parse().unwrap();
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    hi - lo
}

fn run(name: &str, text: &str) -> (serde_json::Value, String) {
    let instance = unique_instance(name);
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", text);
    let out = launch(&cfg, &instance, &dir.join("run"));
    assert_ok(&out, format_args!("{name}"));
    (
        json_stdout(&out),
        std::fs::read_to_string(dir.join("run/trace.csv")).unwrap(),
    )
}

#[test]
fn backlash_with_large_gains_sustains_a_limit_cycle() {
    let shipped =
        std::fs::read_to_string(workspace_root().join("configs/xy-table-backlash.toml")).unwrap();
    let (_, with) = run("backlash-large-gain", &shipped);
    let cycle = peak_to_peak(&with, "x1", 3.0);
    assert!(
        cycle > 0.5 * 0.002,
        "with backlash the axis should hunt: {cycle} m peak to peak"
    );

    let start = shipped.find("\n[plant.backlash]").unwrap();
    let end = shipped.find("\n[controller]").unwrap();
    let without = format!("{}{}", &shipped[..start], &shipped[end..]);
    let (_, trace) = run("no-backlash-large-gain", &without);
    let still = peak_to_peak(&trace, "x1", 3.0);
    assert!(
        still < 1e-6,
        "without backlash it comes to rest: {still} m peak to peak"
    );

    let low = shipped.replace("[400.0, 0.0, 30.0, 0.0]", "[40.0, 0.0, 8.0, 0.0]");
    let (_, trace) = run("backlash-low-gain", &low);
    let still = peak_to_peak(&trace, "x1", 3.0);
    assert!(
        still < 1e-6,
        "with a low gain it comes to rest despite the gap: {still} m"
    );
}

const NOISE: &str = "[plant.noise]\nseed = SEED\n\
    system_intensity = [[0,0,0,0],[0,0,0,0],[0,0,1e-3,0],[0,0,0,1e-3]]\n\
    measurement_covariance = [[1e-8,0,0,0],[0,1e-8,0,0],[0,0,1e-6,0],[0,0,0,1e-6]]\n";

#[test]
fn one_seed_repeats_a_noisy_run_and_two_seeds_differ() {
    let base = arm_config(LOCKSTEP, "1s", "");
    let noisy = |seed: u64| format!("{base}{}", NOISE.replace("SEED", &seed.to_string()));
    let (_, a) = run("noise-seed-1a", &noisy(1));
    let (_, b) = run("noise-seed-1b", &noisy(1));
    let (_, c) = run("noise-seed-2", &noisy(2));
    let (_, quiet) = run("noise-none", &base);
    assert_eq!(a, b, "one seed, two different runs");
    assert_ne!(a, c, "two seeds, the same run");
    assert_ne!(a, quiet, "the noise does nothing");
}

#[test]
fn encoder_counts_quantize_the_measured_angles() {
    let text =
        arm_config(LOCKSTEP, "500ms", "") + "[plant.sensors]\nencoder_counts_per_rev = 4096\n";
    let (_, trace) = run("encoder-counts", &text);
    let q = std::f64::consts::TAU / 4096.0;
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let x1 = header.iter().position(|h| *h == "x1").unwrap();
    let x3 = header.iter().position(|h| *h == "x3").unwrap();
    let mut speeds_off_grid = 0;
    for l in lines {
        let cols: Vec<&str> = l.split(',').collect();
        let angle: f64 = cols[x1].parse().unwrap();
        let counts = angle / q;
        assert!(
            (counts - counts.round()).abs() < 1e-6,
            "angle {angle} is not a whole count"
        );
        let speed: f64 = cols[x3].parse().unwrap();
        speeds_off_grid += usize::from(((speed / q) - (speed / q).round()).abs() > 1e-3);
    }
    assert!(
        speeds_off_grid > 10,
        "tachos are not quantized by the encoder option"
    );
}

#[test]
fn simulate_refuses_noise() {
    let instance = unique_instance("simulate-noise");
    let dir = scratch_dir(&instance);
    let cfg = write(
        &dir,
        "pair.toml",
        &format!(
            "{}{}",
            arm_config(LOCKSTEP, "1s", ""),
            NOISE.replace("SEED", "1")
        ),
    );
    let u = write(&dir, "u.csv", "t_s,u1,u2\n0,0,0\n");
    let out = Command::new(&binaries().plant_sim)
        .args(["simulate", "--t-final", "1", "--config"])
        .arg(&cfg)
        .arg("--input")
        .arg(&u)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("noise") && err.contains("fixed-step"), "{err}");
}

#[test]
fn every_option_on_every_preset_in_both_modes() {
    let presets = [
        ("ibm7535-setpoint.toml", "encoder_counts_per_rev = 4096"),
        ("ibm7535-friction.toml", "encoder_counts_per_rev = 4096"),
        ("arm-vertical.toml", "encoder_counts_per_rev = 4096"),
        ("xy-table.toml", "encoder_counts_per_m = 100000"),
        ("linear-motor.toml", "encoder_counts_per_m = 100000"),
    ];
    let backlash = "[plant.backlash]\njoint = 0\nwidth = 0.001\nmotor_inertia = 0.2\n\
        stiffness = 5000.0\ndamping = 5.0\nencoder = \"motor\"\n";
    let noise = "[plant.noise]\nseed = 9\n\
        system_intensity = [[0,0,0,0],[0,0,0,0],[0,0,1e-4,0],[0,0,0,1e-4]]\n\
        measurement_covariance = [[1e-8,0,0,0],[0,1e-8,0,0],[0,0,1e-6,0],[0,0,0,1e-6]]\n";
    for (file, sensors) in presets {
        let options = [
            ("backlash", backlash.to_string()),
            ("noise", noise.to_string()),
            ("sensors", format!("[plant.sensors]\n{sensors}\n")),
        ];
        for (option, table) in &options {
            for (mode_lines, mode) in [(LOCKSTEP, "lockstep"), (REALTIME, "realtime")] {
                let text = config_with_mode(file, mode_lines, "300ms") + table;
                let (s, trace) = run(&format!("opt-{option}-{mode}"), &text);
                assert_eq!(s["outcome"], "completed", "{file} {option} {mode}: {s}");
                assert_eq!(s["mode"], mode);
                assert!(
                    trace.lines().count() > 10,
                    "{file} {option} {mode}: no trace"
                );
            }
        }
    }
}

#[test]
fn the_linear_motor_runs_with_the_impulsive_barrier_in_both_modes() {
    for (mode_lines, mode) in [(LOCKSTEP, "lockstep"), (REALTIME, "realtime")] {
        let text = config_with_mode("linear-motor.toml", mode_lines, "500ms").replace(
            "model = \"spring-damper\"\nstiffness = 1e5\ndamping = 300.0",
            "model = \"impulsive\"\nrestitution = 0.3",
        );
        assert!(
            text.contains("impulsive"),
            "the shipped contact table changed"
        );
        let (s, _) = run(&format!("impulsive-{mode}"), &text);
        assert_eq!(s["outcome"], "completed", "{mode}: {s}");
    }
}
