//! Time-optimal control of the IBM 7535 from rest at 0 to rest at [0.975, 0, 0, 0] (thesis
//! (29)): control parameterization with 20 intervals (section VI) from the plain default start,
//! the default strategy (`best`) with 20 and 40 intervals, and the 3-switch bang-bang search
//! (section V.III).

use criterion::{Criterion, criterion_group, criterion_main};
use design::timeopt::Transfer;
use design::timeopt::bangbang::{self, BangBangOptions, Pattern};
use design::timeopt::best::{self, BestOptions};
use design::timeopt::param::{self, InitialGuess, ParamOptions};
use nalgebra::{Vector2, Vector4};
use plant_model::arm::{ArmParams, TwoLinkArm};
use std::hint::black_box;

fn transfer() -> Transfer<4, 2> {
    Transfer {
        x0: Vector4::zeros(),
        xf: Vector4::new(0.975, 0.0, 0.0, 0.0),
        bounds: Vector2::new(25.0, 9.0),
    }
}

fn bench(c: &mut Criterion) {
    let arm = TwoLinkArm::new(ArmParams::IBM7535);
    let tr = transfer();
    let mut g = c.benchmark_group("timeopt");
    g.sample_size(10);
    let opt = ParamOptions {
        intervals: 20,
        substeps: 10,
        ..ParamOptions::default()
    };
    g.bench_function("trajopt_20_intervals_10_substeps", |b| {
        b.iter(|| {
            param::solve(&arm, black_box(&tr), &opt, &InitialGuess::Default)
                .expect("the 20-interval problem solves")
        })
    });
    for n in [20, 40] {
        let best = BestOptions {
            param: ParamOptions {
                intervals: n,
                substeps: 10,
                ..ParamOptions::default()
            },
            ..BestOptions::default()
        };
        g.bench_function(format!("trajopt_default_strategy_{n}_intervals"), |b| {
            b.iter(|| {
                best::solve_best(&arm, black_box(&tr), &best)
                    .expect("the strategy solves the problem")
            })
        });
    }
    let pattern = Pattern {
        initial_signs: Vector2::new(1.0, -1.0),
        switches: [1, 2],
    };
    g.bench_function("bangbang_3_switches_1ms", |b| {
        b.iter(|| {
            bangbang::solve(&arm, black_box(&tr), &pattern, &BangBangOptions::default())
                .expect("the 3-switch problem solves")
        })
    });
    g.finish();
}

// No plots: criterion's plotters backend needs a system font (it panics with `FontUnavailable`
// on a machine without one); the estimates are in target/criterion and on stdout.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
