//! The loop driver's per-tick sequence allocates nothing: the one driver (the same over the bus
//! and in process) runs in process under a counting global allocator, and the plant counts, on
//! the loop's thread, the allocations between two of its steps (the wait, the swaps and
//! requests, the tick, the command and the record of one tick each).

use bus::clock::monotonic_ns;
use msgs::{MAX_OUTPUTS, PlantSample, StepRequest, sample_flags};
use nalgebra::{Matrix1x2, Vector1, Vector2};
use runtime::rt::{Drive, InProcessPlant, LoopSettings, run_in_process};
use runtime::schedule::{Schedule, ScheduleEntry};
use runtime::swap::ScriptedSwap;
use runtime::tick::{FaultLimits, Ticker};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

#[global_allocator]
static GLOBAL: pair_tests::alloc::Counting = pair_tests::alloc::Counting;

use pair_tests::alloc::allocations;

/// A double integrator `x1' = x2`, `x2' = u`, counting the allocations between its steps.
#[derive(Default)]
struct Plant {
    x: [f64; 2],
    t_ns: u64,
    steps: u64,
    /// Allocations when the last step returned.
    after_last: u64,
    /// Allocations between the end of one step and the start of the next.
    between: u64,
}

impl InProcessPlant for Plant {
    fn step(&mut self, req: &StepRequest) -> PlantSample {
        let now = allocations();
        if self.steps > 0 {
            self.between += now - self.after_last;
        }
        self.steps += 1;
        let dt = req.interval_ns as f64 * 1e-9;
        let u = req.command.inputs[0];
        self.x = [
            self.x[0] + dt * self.x[1] + 0.5 * dt * dt * u,
            self.x[1] + dt * u,
        ];
        self.t_ns += req.interval_ns;
        let mut outputs = [0.0; MAX_OUTPUTS];
        outputs[..2].copy_from_slice(&self.x);
        let stamp = monotonic_ns();
        let s = PlantSample {
            seq: self.steps - 1,
            plant_time_ns: self.t_ns,
            stamp_mono_ns: stamp,
            last_cmd_seq: req.command.seq,
            last_cmd_applied_mono_ns: stamp,
            outputs,
            n_outputs: 2,
            n_states: 2,
            n_inputs: 1,
            flags: sample_flags::COMMAND_APPLIED,
            ..Default::default()
        };
        self.after_last = allocations();
        s
    }
}

/// A ramp to 1 m over 1 s on a period of `period_ms`.
fn schedule(period_ms: u64) -> Schedule<2, 1> {
    let n = 1000 / period_ms;
    let entries = (0..=n)
        .map(|k| ScheduleEntry {
            gain: Matrix1x2::new(400.0, 40.0),
            gain_u: nalgebra::SMatrix::zeros(),
            u_ff: Vector1::zeros(),
            x_ref: Vector2::new((k * period_ms) as f64 * 1e-3, 1.0),
        })
        .collect();
    Schedule::new(period_ms * 1_000_000, entries, Vector1::zeros()).unwrap()
}

#[test]
fn the_driver_allocates_nothing_per_tick() {
    let ticker = Ticker::new(schedule(10), Vector1::new(50.0), None, 100)
        .with_other_periods(vec![schedule(4)])
        .with_faults(FaultLimits {
            // Plant time is not wall time (as a launch in lock-step sets it).
            max_sample_age_ns: u64::MAX,
            ..FaultLimits::defaults(10_000_000)
        });
    let settings = LoopSettings {
        instance: "driver-no-alloc".into(),
        drive: Drive::Lockstep,
        bus_timeout: Duration::from_secs(1),
        rt: Default::default(),
        spin: Duration::ZERO,
        sample_wait: None,
        trace_capacity: 10_000,
        trace_out: None,
        contact: Default::default(),
        live: Arc::default(),
        // Off the 4 ms grid: one shortened interval, then the new period.
        swaps: vec![ScriptedSwap {
            at_ns: 300_000_000,
            period_ns: 4_000_000,
        }],
        stay: false,
        sink: None,
    };
    let mut plant = Plant::default();
    let report = run_in_process(ticker, &mut plant, &settings, &AtomicBool::new(false)).unwrap();
    assert_eq!(plant.between, 0, "allocations in {} ticks", plant.steps);
    let t = &report.ticker;
    assert_eq!(t.schedule().period_ns(), 4_000_000, "the swap was applied");
    assert!(t.stats.run_ticks > 200, "{:?}", t.stats);
    assert_eq!(t.trip(), None);
    // One step per tick but the last (its command is not stepped in process), and the first.
    assert_eq!(plant.steps, t.stats.run_ticks);
    assert_eq!(report.telemetry.records, t.stats.run_ticks);
    assert_eq!(report.telemetry.rows.len() as u64, t.stats.run_ticks);
    assert!(!report.interrupted);
}

#[test]
fn the_counter_sees_allocations_on_this_thread() {
    // Guard against a counter that cannot fail.
    let before = allocations();
    let v: Vec<u64> = std::hint::black_box(Vec::with_capacity(16));
    drop(v);
    assert!(allocations() > before);
}
