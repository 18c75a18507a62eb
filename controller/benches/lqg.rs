//! `cargo bench -p controller --bench lqg`: one LQG tick (the compensator's products and the
//! law, angles only) and the design of the IBM 7535 scenario's table.

use controller::config::load_pair;
use controller::tables::load_or_design;
use criterion::{Criterion, criterion_group, criterion_main};
use design::design;
use msgs::PlantSample;
use nalgebra::Vector2;
use runtime::schedule::Schedule;
use runtime::tick::Ticker;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace");
    let mut cfg = load_pair(&root.join("configs/ibm7535-lqg-70ms.toml")).expect("scenario");
    let scratch = std::env::temp_dir().join(format!("robotctl-bench-{}.rctl", std::process::id()));
    cfg.design.as_mut().expect("design").table = scratch.clone();
    let table = load_or_design(&cfg, &scratch).expect("design");
    let _ = std::fs::remove_file(&scratch);
    let schedule = Schedule::<4, 2>::from_table(&table, "ibm7535", 70_000_000).expect("schedule");
    // A horizon far beyond the table: the hold entry keeps ticking without finishing.
    let mut ticker = Ticker::new(schedule, Vector2::new(25.0, 9.0), None, u64::MAX / 2);
    let mut s = PlantSample {
        n_outputs: 2,
        n_states: 4,
        n_inputs: 2,
        ..Default::default()
    };
    c.bench_function("one LQG tick (2-link arm, angles only)", |b| {
        b.iter(|| {
            s.seq += 1;
            black_box(ticker.tick(black_box(&s), 0))
        })
    });
    let spec = cfg.design.clone().expect("design");
    c.bench_function("design the IBM 7535 LQG table (70 ms, 36 intervals)", |b| {
        b.iter(|| design(black_box(&cfg.plant), black_box(&spec), |_, _| {}).expect("valid"))
    });
}

// No plots: criterion's plotters backend needs a system font (it panics with `FontUnavailable`
// on a machine without one); the estimates are in target/criterion and on stdout.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
