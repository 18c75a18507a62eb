//! `cargo bench -p plant-sim --bench models`: one sampling interval (10 ms, 10 RK4 sub-steps)
//! of each plant model, through the same lock-step stepper the plant process uses.

use criterion::{Criterion, criterion_group, criterion_main};
use msgs::{ActuatorCommand, MAX_INPUTS, StepRequest};
use plant_model::config::{PlantConfig, PlantMode, Preset};
use plant_sim::process::stepper;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    for &preset in Preset::ALL {
        let mut cfg = PlantConfig::preset_defaults(preset, vec![0.01, 0.02, 0.3, -0.2]);
        cfg.mode = PlantMode::Lockstep { substeps: 10 };
        let mut plant = stepper(&cfg).expect("a lock-step plant");
        let mut inputs = [0.0; MAX_INPUTS];
        inputs[..preset.n_inputs()].fill(0.5);
        let mut req = StepRequest {
            command: ActuatorCommand {
                seq: 0,
                answers_sample_seq: 0,
                stamp_mono_ns: 0,
                period_ns: 10_000_000,
                table_id: 0,
                k: 0,
                sample_at_mono_ns: 0,
                inputs,
                n_inputs: preset.n_inputs() as u32,
                flags: 0,
            },
            interval_ns: 10_000_000,
            input_delay_ns: 0,
        };
        c.bench_function(
            &format!("one 10 ms interval, 10 RK4 sub-steps: {}", preset.name()),
            |b| {
                b.iter(|| {
                    req.command.seq += 1;
                    black_box(plant.step(black_box(&req)))
                })
            },
        );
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
