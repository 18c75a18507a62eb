//! The X-Y robot tracking the 0.6 m motion in closed loop, with the documented noise and
//! backlash of the scenario configs, observed between the samples as the thesis does (every
//! 10 ms): the law is the controller's own `Ticker` on the designed gain table, the plant the
//! plant library's model with its backlash, system and measurement noise and encoder counts.
//! (The cross-process runs of the same configs are in `tests/`; this harness sees the true
//! state between the samples, which a lock-step plant does not publish.)

use controller::config::{PairConfig, ScheduleConfig, load_pair};
use controller::tables::load_or_design;
use design::spec;
use msgs::PlantSample;
use nalgebra::{SVector, Vector2};
use plant_model::integrate::rk4_substeps_with;
use plant_model::model::Model;
use plant_model::noise::{Gaussian, rng};
use plant_model::presets::AnyModel;
use plant_model::sensors::quantize;
use runtime::schedule::Schedule;
use runtime::tick::Ticker;
use std::path::Path;

struct Deviation {
    /// RMS of |x - x_r(t)| per axis over the 10 ms grid (m or rad).
    rms: [f64; 2],
    /// Largest |x - x_r(t)| per axis, sampled every 10 ms over the whole run (m).
    inter_sample_m: [f64; 2],
    /// The same at the sampling instants only (m).
    at_samples_m: [f64; 2],
}

fn run(config: &str) -> Deviation {
    run_with(config, false)
}

fn run_with(config: &str, open_loop: bool) -> Deviation {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let mut cfg: PairConfig = load_pair(&root.join("configs").join(config)).unwrap();
    // Design into a scratch table, so the test never touches the shared cache.
    let scratch = std::env::temp_dir().join(format!(
        "robotctl-closed-loop-{}-{config}.rctl",
        std::process::id()
    ));
    cfg.design.as_mut().unwrap().table = scratch.clone();
    let table = load_or_design(&cfg, &scratch).unwrap();
    let _ = std::fs::remove_file(&scratch);
    assert!(matches!(
        cfg.controller.schedule,
        ScheduleConfig::Table { .. }
    ));
    let period_ns = cfg.controller.period_ns.get();
    let mut schedule =
        Schedule::<4, 2>::from_table(&table, cfg.plant.preset.name(), period_ns).unwrap();
    if open_loop {
        schedule = schedule.open_loop();
    }
    let k_final = cfg.controller.motion_ticks;
    let u_max = Vector2::new(cfg.controller.u_max[0], cfg.controller.u_max[1]);
    let ticker = Ticker::new(schedule, u_max, None, k_final);
    let spec = cfg.design.clone().unwrap();
    let reference = spec::reference(&cfg.plant, &spec)
        .unwrap()
        .time_scaled(table.header.t_final_ns as f64 * 1e-9);
    match plant_model::presets::build(&cfg.plant) {
        AnyModel::XyTableBacklash(m) => simulate(&m, &cfg, ticker, &reference),
        AnyModel::XyTable(m) => simulate(&m, &cfg, ticker, &reference),
        AnyModel::Arm(m) => simulate(&m, &cfg, ticker, &reference),
        AnyModel::ArmAngles(m) => simulate(&m, &cfg, ticker, &reference),
        other => panic!("the X-Y scenarios only, got {other:?}"),
    }
}

fn simulate<const NX: usize, const NY: usize, M: Model<NX, 2, NY>>(
    model: &M,
    cfg: &PairConfig,
    mut ticker: Ticker<4, 2>,
    reference: &design::trajectory::Trajectory,
) -> Deviation {
    let noise = cfg.plant.noise.as_ref().unwrap();
    let mut noise_rng = rng(noise.seed);
    let system = Gaussian::<NX>::from_rows(noise.system_intensity.as_ref().unwrap(), 4).unwrap();
    let measurement =
        Gaussian::<NY>::from_rows(noise.measurement_covariance.as_ref().unwrap(), NY).unwrap();
    let kinds = model.output_kinds();
    let mut x = model.state_from_nominal(&cfg.plant.x0);
    let period_s = cfg.controller.period().as_secs_f64();
    let fine = (period_s / 1e-3).round() as u32; // 1 ms integration steps
    let observe_every = 10; // ms
    let mut dev = Deviation {
        rms: [0.0; 2],
        inter_sample_m: [0.0; 2],
        at_samples_m: [0.0; 2],
    };
    let mut sq = [0.0f64; 2];
    let mut count = 0usize;
    let mut xr = [0.0; 4];
    let mut xr2 = [0.0; 4];
    let mut record = |t: f64, x: &SVector<f64, NX>, into: &mut [f64; 2]| {
        reference.state_at_into(t, &mut xr);
        for i in 0..2 {
            into[i] = into[i].max((x[i] - xr[i]).abs());
        }
    };
    let mut t = 0.0f64;
    let mut seq = 0;
    while !ticker.is_finished() {
        // The sensors: outputs plus noise, in encoder counts.
        let mut y = model.output(&x) + measurement.draw(&mut noise_rng, 1.0);
        for (i, k) in kinds.iter().enumerate() {
            y[i] = quantize(y[i], cfg.plant.sensors.quantum(*k));
        }
        let mut s = PlantSample {
            seq,
            plant_time_ns: (t * 1e9).round() as u64,
            n_outputs: NY as u32,
            n_states: NX as u32,
            n_inputs: 2,
            ..Default::default()
        };
        s.outputs[..NY].copy_from_slice(y.as_slice());
        record(t, &x, &mut dev.at_samples_m);
        let cmd = ticker.tick(&s, 0);
        let bounds = model.input_bounds();
        let u = Vector2::new(
            cmd.inputs[0].clamp(-bounds[0], bounds[0]),
            cmd.inputs[1].clamp(-bounds[1], bounds[1]),
        );
        for j in 0..fine {
            x = rk4_substeps_with(model, t, &x, &u, 1e-3, 1, |h, x| {
                *x += system.draw(&mut noise_rng, h.sqrt())
            });
            t += 1e-3;
            if (j + 1) % observe_every == 0 {
                record(t, &x, &mut dev.inter_sample_m);
                reference.state_at_into(t, &mut xr2);
                for i in 0..2 {
                    sq[i] += (x[i] - xr2[i]).powi(2);
                }
                count += 1;
            }
        }
        seq += 1;
    }
    dev.rms = sq.map(|v| (v / count.max(1) as f64).sqrt());
    dev
}

#[test]
fn tracker_keeps_the_x_y_robot_within_1_cm_of_the_motion_at_100_ms() {
    for (config, bound_m) in [
        ("xy-tracker-60ms.toml", 0.01),
        ("xy-tracker-100ms.toml", 0.01),
        ("xy-tracker-200ms.toml", f64::INFINITY),
    ] {
        let d = run(config);
        eprintln!(
            "{config}: max deviation X {:.2} mm, Y {:.2} mm every 10 ms; at the samples X {:.2} mm, Y {:.2} mm",
            d.inter_sample_m[0] * 1e3,
            d.inter_sample_m[1] * 1e3,
            d.at_samples_m[0] * 1e3,
            d.at_samples_m[1] * 1e3
        );
        assert!(
            d.inter_sample_m.iter().all(|e| *e < bound_m),
            "{config}: {:?} m",
            d.inter_sample_m
        );
        assert!(d.inter_sample_m[0] >= d.at_samples_m[0]);
    }
}

#[test]
fn perturbation_controller_keeps_the_x_y_robot_within_1_cm_at_100_ms() {
    let d = run("xy-perturbation-100ms.toml");
    eprintln!(
        "xy-perturbation-100ms.toml: max deviation X {:.2} mm, Y {:.2} mm every 10 ms; at the samples X {:.2} mm, Y {:.2} mm",
        d.inter_sample_m[0] * 1e3,
        d.inter_sample_m[1] * 1e3,
        d.at_samples_m[0] * 1e3,
        d.at_samples_m[1] * 1e3
    );
    assert!(
        d.inter_sample_m.iter().all(|e| *e < 0.01),
        "{:?} m",
        d.inter_sample_m
    );
}

/// The thesis' claim for the time-optimal references (tracker chapter, section 3.4, Figs.
/// 3.7-3.10, the 8 A one of Figs. 3.6 and 3.10): "using sampling times up to 100mS results in
/// tracking errors smaller than 1 cm", here of the load's true position against `x_r(t)` every
/// 10 ms, between the samples as well as at them.
#[test]
fn tracker_keeps_the_x_y_robot_within_1_cm_of_the_time_optimal_motions_at_100_ms() {
    for config in [
        "xy-tracker-timeopt-100ms.toml",
        "xy-tracker-timeopt-8A-100ms.toml",
    ] {
        let d = run(config);
        eprintln!(
            "{config}: max deviation X {:.2} mm, Y {:.2} mm every 10 ms; at the samples X {:.2} mm, Y {:.2} mm",
            d.inter_sample_m[0] * 1e3,
            d.inter_sample_m[1] * 1e3,
            d.at_samples_m[0] * 1e3,
            d.at_samples_m[1] * 1e3
        );
        assert!(
            d.inter_sample_m.iter().all(|e| *e < 0.01),
            "{config}: {:?} m",
            d.inter_sample_m
        );
        assert!(d.inter_sample_m[0] >= d.at_samples_m[0]);
    }
}

/// The LQG chapter's example (Figs. 5-9): the compensator keeps the arm near its ideal
/// response where the ideal input applied open loop drifts away under the system noise, for
/// both output cases.
#[test]
fn the_lqg_compensator_keeps_the_ibm7535_near_its_trajectory_where_open_loop_drifts() {
    for config in ["ibm7535-lqg-70ms.toml", "ibm7535-lqg-70ms-full.toml"] {
        let closed = run_with(config, false);
        let open = run_with(config, true);
        eprintln!(
            "{config}: closed loop max deviation theta1 {:.4} rad, theta2 {:.4} rad (RMS {:.4}, {:.4}); open loop max {:.4}, {:.4} (RMS {:.4}, {:.4})",
            closed.inter_sample_m[0],
            closed.inter_sample_m[1],
            closed.rms[0],
            closed.rms[1],
            open.inter_sample_m[0],
            open.inter_sample_m[1],
            open.rms[0],
            open.rms[1]
        );
        // The criterion weighs theta1 ten times theta2 ([45]): the compensator trades a little
        // of theta2 for much of theta1. Judge it by the weighted deviation, and theta1 alone.
        let weighted = |d: &Deviation| (10.0 * d.rms[0] * d.rms[0] + d.rms[1] * d.rms[1]).sqrt();
        assert!(
            weighted(&closed) < 0.5 * weighted(&open),
            "{config}: weighted RMS closed {} vs open {}",
            weighted(&closed),
            weighted(&open)
        );
        assert!(
            closed.rms[0] < 0.5 * open.rms[0]
                && closed.inter_sample_m[0] < 0.5 * open.inter_sample_m[0],
            "{config}: theta1"
        );
    }
}
