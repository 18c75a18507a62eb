//! `cargo bench -p controller --bench ticks`: one tick of each law on its designed table
//! (set-point regulator, X-Y tracker, perturbation controller); the LQG tick is in `lqg`.

use controller::config::load_pair;
use controller::tables::load_or_design;
use criterion::{Criterion, criterion_group, criterion_main};
use msgs::{MAX_OUTPUTS, PlantSample};
use nalgebra::{Matrix2x4, Vector2, Vector4};
use runtime::schedule::{Schedule, ScheduleEntry};
use runtime::tick::Ticker;
use std::hint::black_box;

fn sample() -> PlantSample {
    let mut outputs = [0.0; MAX_OUTPUTS];
    outputs[..4].copy_from_slice(&[0.01, -0.02, 0.1, 0.05]);
    PlantSample {
        outputs,
        n_outputs: 4,
        n_states: 4,
        n_inputs: 2,
        ..Default::default()
    }
}

fn table_schedule(config: &str) -> Schedule<4, 2> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace");
    let mut cfg = load_pair(&root.join("configs").join(config)).expect("scenario");
    let scratch = std::env::temp_dir().join(format!(
        "robotctl-bench-{}-{config}.rctl",
        std::process::id()
    ));
    cfg.design.as_mut().expect("design").table = scratch.clone();
    let table = load_or_design(&cfg, &scratch).expect("design");
    let _ = std::fs::remove_file(&scratch);
    Schedule::from_table(&table, "xy-table", cfg.controller.period_ns.get()).expect("schedule")
}

fn bench(c: &mut Criterion) {
    let setpoint = Schedule::new(
        10_000_000,
        vec![ScheduleEntry {
            gain: Matrix2x4::new(135.7, 34.71, 61.07, 15.62, 34.71, 13.08, 15.62, 5.885),
            gain_u: nalgebra::SMatrix::zeros(),
            u_ff: Vector2::zeros(),
            x_ref: Vector4::zeros(),
        }],
        Vector2::zeros(),
    )
    .expect("schedule");
    for (name, schedule) in [
        ("set-point regulator", setpoint),
        (
            "X-Y tracker (100 ms table)",
            table_schedule("xy-tracker-100ms.toml"),
        ),
        (
            "X-Y perturbation controller (100 ms table)",
            table_schedule("xy-perturbation-100ms.toml"),
        ),
    ] {
        let mut ticker = Ticker::new(schedule, Vector2::new(25.0, 10.0), None, u64::MAX / 2);
        let mut s = sample();
        c.bench_function(&format!("one tick: {name}"), |b| {
            b.iter(|| {
                s.seq += 1;
                black_box(ticker.tick(black_box(&s), 0))
            })
        });
    }
}

// No plots: criterion's plotters backend needs a system font (it panics with `FontUnavailable`
// on a machine without one); the estimates are in target/criterion and on stdout.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
