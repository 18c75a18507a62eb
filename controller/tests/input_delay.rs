//! The lock-step loop with an input delay, end to end in one process: the controller's own
//! loop driver (`runtime::rt::run_in_process`) and `Ticker` on a table designed for
//! `[design] input_delay = tau`, against the plant library's lock-step stepper, whose step
//! requests carry the schedule's `tau` (the plant holds the previous input for it). The X-Y
//! tracker of `configs/xy-tracker-60ms.toml` without its noise and backlash.

use controller::config::{PairConfig, load_pair};
use controller::tables::load_or_design;
use msgs::{PlantSample, StepRequest};
use nalgebra::Vector2;
use runtime::rt::{Drive, LoopSettings, run_in_process};
use runtime::schedule::Schedule;
use runtime::tick::Ticker;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// The plant stepper, recording the delay of each request; with `force_ns`, the requests'
/// delay replaced (a table designed for another delay on this plant).
struct Plant {
    inner: Box<dyn plant_sim::process::Stepper>,
    force_ns: Option<u64>,
    seen_ns: Vec<u64>,
}

impl runtime::rt::InProcessPlant for Plant {
    fn step(&mut self, req: &StepRequest) -> PlantSample {
        let mut req = *req;
        if req.interval_ns > 0 {
            self.seen_ns.push(req.input_delay_ns);
        }
        if let Some(tau) = self.force_ns {
            req.input_delay_ns = tau;
        }
        self.inner.step(&req)
    }
}

fn config(tau_ns: u64) -> PairConfig {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let mut cfg = load_pair(&root.join("configs/xy-tracker-60ms.toml")).unwrap();
    cfg.plant.noise = None;
    cfg.plant.backlash = None;
    let design = cfg.design.as_mut().unwrap();
    design.input_delay_ns = tau_ns;
    design.table = std::env::temp_dir().join(format!(
        "robotctl-input-delay-{}-{tau_ns}.rctl",
        std::process::id()
    ));
    cfg
}

/// The per-axis RMS position error over the motion and the delays the plant was asked for.
fn run(design_tau_ns: u64, plant_tau_ns: Option<u64>) -> ([f64; 2], Vec<u64>) {
    let cfg = config(design_tau_ns);
    let scratch = cfg.design.as_ref().unwrap().table.clone();
    let table = load_or_design(&cfg, &scratch).unwrap();
    let _ = std::fs::remove_file(&scratch);
    let period_ns = cfg.controller.period_ns.get();
    let schedule =
        Schedule::<4, 2>::from_table(&table, cfg.plant.preset.name(), period_ns).unwrap();
    assert_eq!(schedule.input_delay_ns(), design_tau_ns);
    let u_max = Vector2::new(cfg.controller.u_max[0], cfg.controller.u_max[1]);
    let ticker = Ticker::new(schedule, u_max, None, cfg.controller.motion_ticks);
    let settings = LoopSettings {
        instance: "input-delay-test".into(),
        drive: Drive::Lockstep,
        bus_timeout: Duration::from_secs(1),
        rt: Default::default(),
        spin: Duration::ZERO,
        trace_capacity: 0,
        trace_out: None,
        contact: Default::default(),
        live: Default::default(),
        swaps: Vec::new(),
        stay: false,
        sink: None,
        sample_wait: None,
    };
    let mut plant = Plant {
        inner: plant_sim::process::stepper(&cfg.plant).unwrap(),
        force_ns: plant_tau_ns,
        seen_ns: Vec::new(),
    };
    let report = run_in_process(ticker, &mut plant, &settings, &AtomicBool::new(false)).unwrap();
    let rms = report.telemetry.trace_stats.error_rms();
    ([rms[0], rms[1]], plant.seen_ns)
}

#[test]
fn a_table_designed_for_the_delay_tracks_the_delayed_lock_step_plant_and_the_undelayed_one_does_not()
 {
    let tau_ns = 20_000_000; // a third of the 60 ms period
    let (delayed, seen) = run(tau_ns, None);
    // Every step request carried the schedule's delay.
    assert!(
        !seen.is_empty() && seen.iter().all(|t| *t == tau_ns),
        "{seen:?}"
    );
    let (today, seen0) = run(0, None);
    assert!(seen0.iter().all(|t| *t == 0));
    let (mismatched, _) = run(0, Some(tau_ns));
    eprintln!(
        "RMS position error (m): designed for 20 ms on the 20 ms plant {delayed:?}, designed for 0 on the undelayed plant {today:?}, designed for 0 on the 20 ms plant {mismatched:?}"
    );
    for j in 0..2 {
        // The delayed design on its plant tracks about as well as today's design on today's.
        assert!(
            delayed[j] < 2.0 * today[j] + 1e-4,
            "axis {j}: {delayed:?} vs {today:?}"
        );
        // And much better than today's design on the delayed plant.
        assert!(
            delayed[j] < 0.5 * mismatched[j],
            "axis {j}: {delayed:?} vs {mismatched:?}"
        );
    }
}
