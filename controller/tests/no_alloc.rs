//! The tick allocates nothing: thousands of ticks under a counting global allocator that counts
//! per thread (the test harness's other threads allocate too).

use msgs::{MAX_OUTPUTS, PlantSample, sample_flags};
use nalgebra::{Matrix2x4, Vector2, Vector4};
use runtime::schedule::{Schedule, ScheduleEntry};
use runtime::telemetry::{Collector, FullPolicy, RecordProducer, spawn_collector};
use runtime::tick::{ApproachTicks, Ticker};
use std::sync::Arc;

#[global_allocator]
static GLOBAL: pair_tests::alloc::Counting = pair_tests::alloc::Counting;

use pair_tests::alloc::allocations;

fn sample(seq: u64, x: &Vector4<f64>) -> PlantSample {
    let mut outputs = [0.0; MAX_OUTPUTS];
    outputs[..4].copy_from_slice(x.as_slice());
    PlantSample {
        seq,
        plant_time_ns: seq * 10_000_000,
        stamp_mono_ns: 1_000_000 + seq * 10_000_000,
        last_cmd_seq: seq.saturating_sub(1),
        last_cmd_applied_mono_ns: 1_000_000 + seq * 10_000_000 + 200_000,
        outputs,
        n_outputs: 4,
        n_states: 4,
        n_inputs: 2,
        flags: sample_flags::COMMAND_APPLIED,
        ..Default::default()
    }
}

fn ticker() -> Ticker<4, 2> {
    let e = |r: f64| ScheduleEntry {
        gain: Matrix2x4::new(135.7, 34.71, 61.07, 15.62, 34.71, 13.08, 15.62, 5.885),
        // A table designed for an input delay: the law's K_u (u_(k-1) - u_ff_(k-1)) term too.
        gain_u: nalgebra::Matrix2::new(0.1, 0.02, 0.0, 0.2),
        u_ff: Vector2::new(0.1, -0.1),
        x_ref: Vector4::new(r, -r, 0.0, 0.0),
    };
    let entries = (0..100).map(|k| e(f64::from(k) * 1e-3)).collect();
    let schedule = Schedule::new(10_000_000, entries, Vector2::zeros()).unwrap();
    let approach = ApproachTicks {
        tolerance: 0.05,
        settle_ticks: 3,
        timeout_ticks: 1_000,
    };
    Ticker::new(schedule, Vector2::new(25.0, 9.0), Some(approach), 20_000)
}

/// The telemetry ring and its collector thread, as the loop has them.
fn records(policy: FullPolicy, trace_capacity: usize) -> (RecordProducer, Collector) {
    spawn_collector(trace_capacity, policy, Arc::default()).unwrap()
}

fn run_ticks(t: &mut Ticker<4, 2>, records: &mut RecordProducer, n: u64) {
    let mut x = Vector4::new(0.3, -0.2, 0.0, 0.0);
    for seq in 0..n {
        // A crude closed loop so every branch (approach, run, clamp, skip, stale) is taken.
        let s = sample(seq / 2 * 2, &x); // every other sample is stale
        let cmd = t.tick(&s, 5_000_000 + seq * 10_000_000);
        let mut r = *t.last_record();
        r.compute_ns = Some(100 + seq % 7);
        r.wake_latency_ns = Some(10_000 + seq % 13);
        records.push(r);
        x[0] += 1e-4 * cmd.inputs[0];
        x[1] += 1e-4 * cmd.inputs[1];
        x *= 0.99;
        if seq % 97 == 0 {
            t.skip(2);
        }
    }
}

#[test]
fn ticks_allocate_nothing_after_set_up() {
    // The tick and the hand-over of its record to the telemetry ring, with the collector
    // thread draining it (its allocations are on its own thread): dropping (real time) and
    // waiting (lock-step) when the ring is full, a trace large enough for every row and one
    // that keeps only a few.
    for (policy, capacity) in [(FullPolicy::Drop, 30_000), (FullPolicy::Wait, 50)] {
        let mut t = ticker();
        let (mut producer, collector) = records(policy, capacity);
        let before = allocations();
        run_ticks(&mut t, &mut producer, 10_000);
        let during = allocations() - before;
        assert_eq!(
            during, 0,
            "{during} allocations in 10000 ticks ({policy:?}, trace capacity {capacity})"
        );
        let lost = producer.lost();
        drop(producer);
        let telemetry = collector.join(lost);
        assert_eq!(telemetry.records + lost, 10_000);
        assert_eq!(
            telemetry.rows.len(),
            capacity.min(telemetry.records as usize)
        );
        assert!(!telemetry.round_trip_ns.is_empty() && !telemetry.sample_age_ns.is_empty());
        assert!(
            t.stats.run_ticks > 9_000,
            "the run phase was reached: {:?}",
            t.stats
        );
        assert!(
            t.stats.saturated_ticks > 0 && t.stats.stale_ticks > 0 && t.stats.skipped_ticks > 0
        );
    }
}

#[test]
fn the_counter_sees_allocations_on_this_thread() {
    // Guard against a counter that cannot fail.
    let before = allocations();
    let v: Vec<u64> = std::hint::black_box(Vec::with_capacity(16));
    drop(v);
    assert!(allocations() > before);
}

#[test]
fn lqg_ticks_allocate_nothing_after_set_up() {
    // A designed LQG table (angles only): the tick runs the compensator's products too.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap();
    let mut cfg =
        controller::config::load_pair(&root.join("configs/ibm7535-lqg-70ms.toml")).unwrap();
    let scratch =
        std::env::temp_dir().join(format!("robotctl-no-alloc-{}.rctl", std::process::id()));
    cfg.design.as_mut().unwrap().table = scratch.clone();
    let table = controller::tables::load_or_design(&cfg, &scratch).unwrap();
    let _ = std::fs::remove_file(&scratch);
    let schedule = Schedule::<4, 2>::from_table(&table, "ibm7535", 70_000_000).unwrap();
    assert!(schedule.estimator().is_some());
    let mut t = Ticker::new(schedule, Vector2::new(25.0, 9.0), None, 5_000);
    let (mut producer, collector) = records(FullPolicy::Drop, 100);
    let before = allocations();
    let mut s = sample(0, &Vector4::zeros());
    s.n_outputs = 2;
    for seq in 0..5_000u64 {
        s.seq = seq;
        s.outputs[0] = 1e-3 * (seq as f64).sin();
        s.outputs[1] = -1e-3 * (seq as f64).cos();
        let cmd = t.tick(&s, 0);
        producer.push(*t.last_record());
        assert!(cmd.inputs[0].is_finite());
    }
    assert_eq!(allocations() - before, 0, "allocations in 5000 LQG ticks");
    drop(producer);
    assert_eq!(collector.join(0).rows.len(), 100);
    assert_eq!(t.stats.run_ticks, 5_000);
}

#[test]
fn tracker_and_perturbation_ticks_allocate_nothing_after_set_up() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap();
    for (config, period_ns) in [
        ("xy-tracker-100ms.toml", 100_000_000),
        ("xy-perturbation-100ms.toml", 100_000_000),
    ] {
        let mut cfg = controller::config::load_pair(&root.join("configs").join(config)).unwrap();
        let scratch = std::env::temp_dir().join(format!(
            "robotctl-no-alloc-{}-{config}.rctl",
            std::process::id()
        ));
        cfg.design.as_mut().unwrap().table = scratch.clone();
        let table = controller::tables::load_or_design(&cfg, &scratch).unwrap();
        let _ = std::fs::remove_file(&scratch);
        let schedule = Schedule::<4, 2>::from_table(&table, "xy-table", period_ns).unwrap();
        let mut t = Ticker::new(schedule, Vector2::new(10.0, 10.0), None, 5_000);
        let (mut producer, collector) = records(FullPolicy::Wait, 1_000);
        let before = allocations();
        let mut x = Vector4::zeros();
        for seq in 0..5_000u64 {
            let s = sample(seq, &x);
            let cmd = t.tick(&s, s.stamp_mono_ns + 200_000);
            producer.push(*t.last_record());
            x[0] += 1e-3 * cmd.inputs[0];
            x[1] += 1e-3 * cmd.inputs[1];
        }
        assert_eq!(
            allocations() - before,
            0,
            "{config}: allocations in 5000 ticks"
        );
        drop(producer);
        assert_eq!(collector.join(0).records, 5_000);
        assert_eq!(t.stats.run_ticks, 5_000);
    }
}

#[test]
fn soft_contact_ticks_with_the_force_loop_allocate_nothing_after_set_up() {
    // The soft-contact force design: the compensator on the encoder and the force sensor, and
    // the outer force loop (contact latched half-way, the integral running and clamped).
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap();
    let mut cfg =
        controller::config::load_pair(&root.join("configs/linear-motor-soft-force.toml")).unwrap();
    let scratch = std::env::temp_dir().join(format!(
        "robotctl-no-alloc-soft-{}.rctl",
        std::process::id()
    ));
    cfg.design.as_mut().unwrap().table = scratch.clone();
    let table = controller::tables::load_or_design(&cfg, &scratch).unwrap();
    let _ = std::fs::remove_file(&scratch);
    let schedule = Schedule::<4, 1>::from_table(&table, "linear-motor", 2_000_000).unwrap();
    let sc = cfg.design.as_ref().unwrap().soft_contact.clone().unwrap();
    let fl = controller::forceloop::force_loop(&cfg.plant, &sc, &schedule)
        .unwrap()
        .unwrap();
    let schedule = schedule.with_force_loop(fl);
    let mut t = Ticker::new(schedule, nalgebra::Vector1::new(24.0), None, 5_000);
    let (mut producer, collector) = records(FullPolicy::Drop, 100);
    let before = allocations();
    let mut s = sample(0, &Vector4::zeros());
    s.n_outputs = 2;
    s.n_inputs = 1;
    s.flags |= sample_flags::CONTACT_FORCE_VALID;
    for seq in 0..5_000u64 {
        s.seq = seq;
        s.outputs[0] = 0.1 * (seq as f64 / 2_500.0).min(1.0);
        s.outputs[1] = if seq > 2_500 { 1.0 } else { 0.0 };
        s.contact_force_n = s.outputs[1];
        let cmd = t.tick(&s, 0);
        producer.push(*t.last_record());
        assert!(cmd.inputs[0].is_finite());
    }
    assert_eq!(
        allocations() - before,
        0,
        "allocations in 5000 soft-contact ticks"
    );
    drop(producer);
    assert_eq!(collector.join(0).rows.len(), 100);
    let last = t.last_record().row;
    assert_eq!(last.contact_force_n, Some(1.0));
    // The force loop moved the law's reference beyond the table's end point.
    let end = table.periods[0].x_ref_at(table.periods[0].horizon as usize, 4)[0];
    assert!(last.x_ref[0] > end, "{} vs {end}", last.x_ref[0]);
}
