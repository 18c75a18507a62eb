//! `cargo bench -p controller`: the design of a 1000-interval time-varying table (the X-Y
//! tracker over 10 s at T = 10 ms, integrals with 10 RK4 sub-steps per interval), and one
//! interval's discretization on its own.

use criterion::{Criterion, criterion_group, criterion_main};
use design::design;
use design::dlq::discretize_tv;
use design::spec::{DesignKind, DesignSpec, TrajectorySpec, Weights};
use nalgebra::{Matrix2, Matrix4, SVector, Vector4};
use plant_model::config::{PlantConfig, Preset};
use std::hint::black_box;

fn spec() -> (PlantConfig, DesignSpec) {
    let plant = PlantConfig::preset_defaults(Preset::XyTable, vec![0.0; 4]);
    let spec = DesignSpec {
        kind: DesignKind::Tracker,
        table: "unused.rctl".into(),
        periods_ns: vec![10_000_000],
        intervals: Vec::new(),
        substeps: 10,
        coulomb_feedforward: true,
        backlash_inertia: false,
        actuator_model: design::spec::ActuatorModel::Reduced,
        input_delay_ns: 0,
        gramian_window: 4,
        tracker: Weights {
            q: vec![1e4, 1e4, 0.0, 0.0],
            r: vec![0.0, 0.0],
            h: vec![3e3, 3e3, 1e3, 1e3],
        },
        perturbation: None,
        lqg: None,
        trajectory: TrajectorySpec::Quintic {
            start: vec![0.0; 4],
            end: vec![0.6, 0.4, 0.0, 0.0],
            duration_s: 10.0,
        },
        soft_contact: None,
    };
    (plant, spec)
}

fn bench(c: &mut Criterion) {
    let (plant, spec) = spec();
    let t = design(&plant, &spec, |_, _| {}).expect("the bench design is valid");
    assert_eq!(t.periods[0].horizon, 1000);
    c.bench_function("design 1000-interval tracker table, 10 sub-steps", |b| {
        b.iter(|| design(black_box(&plant), black_box(&spec), |_, _| {}).expect("valid"))
    });
    let (a, bm) =
        plant_model::xy_table::XyTable::new(plant_model::xy_table::XyParams::TABLE).linear_part();
    let q = Matrix4::from_diagonal(&Vector4::new(1e4, 1e4, 0.0, 0.0));
    c.bench_function(
        "discretize one interval (time-varying, 10 sub-steps, tracker integrals)",
        |b| {
            b.iter(|| {
                let mut xr =
                    |t: f64, out: &mut SVector<f64, 4>| *out = Vector4::new(t, t, 1.0, 1.0);
                discretize_tv(
                    |_| (a, bm),
                    &q,
                    &Matrix2::zeros(),
                    0.5,
                    0.01,
                    10,
                    Some(&mut xr),
                )
                .expect("valid")
            })
        },
    );
}

// No plots: criterion's plotters backend needs a system font (it panics with `FontUnavailable`
// on a machine without one); the estimates are in target/criterion and on stdout.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
