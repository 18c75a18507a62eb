//! Soft positioning against the barrier (issue 8 item 4): the two shipped designs of the linear
//! motor, with and without the force sensor, run as plant and controller processes in
//! lock-step over the bus with sensor noise and quantization.

use pair_tests::*;

/// A shipped soft-contact config in a scratch directory, its table kept there.
fn scenario(shipped: &str, instance: &str) -> std::path::PathBuf {
    let dir = scratch_dir(instance);
    let text = std::fs::read_to_string(workspace_root().join("configs").join(shipped))
        .expect("read shipped config");
    assert!(text.contains("mode = \"lockstep\"") && text.contains("[plant.noise]"));
    let table_line = text
        .lines()
        .find(|l| l.starts_with("table = "))
        .expect("a [design] table line");
    let text = text.replace(table_line, "table = \"table.rctl\"");
    write(&dir, "pair.toml", &text)
}

struct Figures {
    peak_n: f64,
    final_n: f64,
    impact_mps: f64,
    settling_s: Option<f64>,
    preload_n: f64,
}

fn run(shipped: &str, name: &str) -> Figures {
    let instance = unique_instance(name);
    let cfg = scenario(shipped, &instance);
    let s = launch_ok(
        &cfg,
        &instance,
        &cfg.with_file_name("run"),
        &[],
        format_args!("{shipped}"),
    );
    assert_eq!(s["outcome"], "completed", "{shipped}: {s}");
    assert_eq!(s["transport"], "iceoryx2");
    assert_eq!(s["mode"], "lockstep");
    let c = &s["contact"];
    assert!(c.is_object(), "{shipped}: no contact figures: {s}");
    // The trace carries the contact force (before the sampling instants and the tick index).
    let trace = std::fs::read_to_string(cfg.with_file_name("run").join("trace.csv")).unwrap();
    assert!(
        trace
            .lines()
            .next()
            .unwrap()
            .ends_with(",contact_force_n,tick_mono_ns,sample_stamp_mono_ns,tick")
    );
    Figures {
        peak_n: f64_at(c, "peak_force_n"),
        final_n: f64_at(c, "final_force_n"),
        impact_mps: f64_at(c, "impact_velocity_mps"),
        settling_s: c["settling_time_s"].as_f64(),
        preload_n: f64_at(c, "preload_n"),
    }
}

fn show(name: &str, f: &Figures) {
    println!(
        "{name:>14}: peak {:.3} N, final {:.3} N (preload {} N), impact velocity {:.2} mm/s, settling time {}",
        f.peak_n,
        f.final_n,
        f.preload_n,
        f.impact_mps * 1e3,
        f.settling_s
            .map_or("none".to_string(), |t| format!("{t:.3} s (5 %)"))
    );
}

#[test]
fn the_force_feedback_design_touches_the_barrier_softer_than_the_position_only_design() {
    let force = run("linear-motor-soft-force.toml", "soft-force");
    let position = run("linear-motor-soft-position.toml", "soft-position");
    show("force sensor", &force);
    show("position only", &position);
    assert!(
        force.impact_mps > 0.0 && position.impact_mps > 0.0,
        "both approach the barrier"
    );
    assert!(
        force.peak_n < position.peak_n,
        "peak contact force: force design {} N, position only {} N",
        force.peak_n,
        position.peak_n
    );
    assert!(
        force.impact_mps < position.impact_mps,
        "impact velocity: force design {} m/s, position only {} m/s",
        force.impact_mps,
        position.impact_mps
    );
    // The force design holds the preload: settled within 5 %, and at the end within 5 %.
    assert_eq!(force.preload_n, 2.0);
    assert!(
        force.settling_s.is_some(),
        "the force design never settled within 5 % of the preload"
    );
    assert!(
        (force.final_n - force.preload_n).abs() <= 0.05 * force.preload_n,
        "final force {} N",
        force.final_n
    );
}
