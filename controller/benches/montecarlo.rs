//! `cargo bench -p controller --bench montecarlo`: `controller montecarlo` over the IBM 7535
//! LQG scenario (angles measured, 3 s at 70 ms, the initial state, system and measurement
//! noise drawn per realization), 1000 realizations on every core (the goal: under 30 s
//! on this machine), and one realization on one job for the per-realization cost. The table is
//! designed once before; the measured time is the realizations' and their statistics'.

use controller::config::load_pair;
use controller::montecarlo::{MonteCarloOptions, run};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace");
    let mut cfg = load_pair(&root.join("configs/ibm7535-lqg-70ms.toml")).expect("scenario");
    let scratch =
        std::env::temp_dir().join(format!("robotctl-bench-mc-{}.rctl", std::process::id()));
    cfg.design.as_mut().expect("design").table = scratch.clone();
    let table_file = match &mut cfg.controller.schedule {
        controller::config::ScheduleConfig::Table { file, .. } => {
            *file = scratch.clone();
            file.clone()
        }
        _ => panic!("the LQG scenario has a table"),
    };
    controller::tables::load_or_design(&cfg, &table_file).expect("design");
    let opts = |runs, jobs| MonteCarloOptions {
        runs,
        jobs,
        seed: Some(1),
        out: None,
        progress: None,
    };
    let mut g = c.benchmark_group("montecarlo");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    g.bench_function(
        "1000 realizations of the IBM 7535 LQG scenario, every core",
        |b| b.iter(|| run(black_box(&cfg), &opts(1000, None)).expect("runs")),
    );
    g.finish();
    let mut g = c.benchmark_group("montecarlo");
    g.bench_function(
        "2 realizations of the IBM 7535 LQG scenario, one job",
        |b| b.iter(|| run(black_box(&cfg), &opts(2, Some(1))).expect("runs")),
    );
    g.finish();
    let _ = std::fs::remove_file(&scratch);
}

// No plots: criterion's plotters backend needs a system font (it panics with `FontUnavailable`
// on a machine without one); the estimates are in target/criterion and on stdout.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
