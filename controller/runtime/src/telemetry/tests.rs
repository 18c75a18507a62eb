//! The telemetry's unit tests: the ring's policies, the collector, the histograms file and
//! the streamed trace.

use super::*;
use crate::trace::TraceOut;
use crate::types::{Phase, TickRecord, TraceRow};
use msgs::{MAX_INPUTS, MAX_STATES, command_flags};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

fn record(k: u64) -> TickRecord {
    TickRecord {
        row: TraceRow {
            phase: Phase::Run,
            k,
            period_ns: 1_000_000,
            table_id: 7,
            plant_time_ns: k * 1_000_000,
            sample_seq: k,
            x: [0.0; MAX_STATES],
            x_ref: [0.0; MAX_STATES],
            u: [0.0; MAX_INPUTS],
            cmd_flags: 0,
            true_x: None,
            contact_force_n: None,
            tick_mono_ns: 0,
            sample_stamp_mono_ns: 0,
            tick: 0,
        },
        wake_latency_ns: Some(1000 + k),
        period_error_ns: None,
        compute_ns: Some(50),
        sample_age_ns: Some(300),
        command_latency_ns: None,
        round_trip_ns: Some(20_000),
        plant_restarts: 0,
        trip_code: 0,
        trips: 0,
        interval_ns: 1_000_000,
        motion_time_ns: k * 1_000_000,
    }
}

#[test]
fn waiting_producer_delivers_every_record_in_order() {
    let live = Arc::new(Live::default());
    let (mut p, c) = spawn_collector(100_000, FullPolicy::Wait, live.clone()).unwrap();
    let n = 3 * RING_CAPACITY as u64;
    for k in 0..n {
        p.push(record(k));
    }
    assert_eq!(live.snapshot().ticks, n);
    let lost = p.lost();
    drop(p);
    let t = c.join(lost);
    assert_eq!(t.records, n);
    assert_eq!(t.records_lost, 0);
    assert_eq!(t.rows.len(), n as usize);
    assert!(t.rows.iter().enumerate().all(|(i, r)| r.k == i as u64));
    assert_eq!(t.wake_latency_ns.len(), n);
    assert!(t.period_error_ns.is_empty());
    assert_eq!(t.round_trip_ns.len(), n);
    assert_eq!(
        t.wake_latency_ns.max(),
        t.wake_latency_ns.highest_equivalent(999 + n)
    );
}

#[test]
fn dropping_producer_counts_what_it_drops() {
    // A producer with no consumer draining: the ring fills, the rest is counted.
    let (tx, _rx) = rtrb::RingBuffer::<TickRecord>::new(4);
    let live = Arc::new(Live::default());
    let mut p = RecordProducer {
        tx,
        policy: FullPolicy::Drop,
        live: live.clone(),
        lost: 0,
    };
    for k in 0..10 {
        p.push(record(k));
    }
    assert_eq!(p.lost(), 6);
    let s = live.snapshot();
    assert_eq!((s.records_lost, s.ticks, s.k), (6, 10, 9));
    assert_eq!(s.wake_latency_max_ns, 1009);
}

#[test]
fn histograms_file_keeps_every_count() {
    let mut t = Telemetry::new(0);
    for k in 0..1000 {
        t.add(&record(k), 0);
    }
    let f = t.histograms();
    assert_eq!(f.figures.len(), FIGURES.len());
    let total = |name: &str| f.figures[name].iter().map(|(_, n)| n).sum::<u64>();
    assert_eq!(total("wakeup_latency"), 1000);
    assert_eq!(total("period_error"), 0);
    let w = &f.figures["wakeup_latency"];
    assert!(w.windows(2).all(|p| p[0].0 < p[1].0));
    assert!(w.first().unwrap().0 >= 1000 && w.last().unwrap().0 >= 1999);
    let json = serde_json::to_string(&f).unwrap();
    let back: HistogramsFile = serde_json::from_str(&json).unwrap();
    assert_eq!(back, f);
}

#[test]
fn trace_capacity_limits_rows_not_histograms() {
    let (mut p, c) = spawn_collector(5, FullPolicy::Wait, Arc::default()).unwrap();
    for k in 0..20 {
        p.push(record(k));
    }
    drop(p);
    let t = c.join(0);
    assert_eq!((t.rows.len(), t.rows_beyond_capacity), (5, 15));
    assert_eq!(t.compute_ns.len(), 20);
}

#[test]
fn streaming_collector_writes_what_is_recorded_and_counts_the_rest() {
    let dir = std::env::temp_dir().join(format!("robotctl-stream-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = TraceOut {
        dir: dir.clone(),
        nx: 4,
        nu: 2,
    };
    let live = Arc::new(Live::default());
    let (mut p, c) =
        spawn_streaming_collector(Some(out.clone()), FullPolicy::Wait, live.clone()).unwrap();
    let mut sent = Vec::new();
    for k in 0..100 {
        let mut r = record(k);
        r.row.x[0] = 0.01 * k as f64;
        r.row.u[1] = -(k as f64);
        r.row.cmd_flags = if k % 10 == 0 {
            command_flags::SATURATED
        } else {
            0
        };
        r.row.contact_force_n = (k >= 50).then_some(100.0 - k as f64);
        p.push(r);
        sent.push(r.row);
    }
    // Let the collector take the first 100 in (its snapshot says so), then stop recording
    // for the next rows.
    let drained = || {
        live.snapshot
            .lock()
            .map(|s| s.as_ref().map_or(0, |s| s.records))
            .unwrap_or(0)
    };
    let give_up = std::time::Instant::now() + Duration::from_secs(20);
    while drained() < 100 && std::time::Instant::now() < give_up {
        std::thread::sleep(Duration::from_millis(5));
    }
    live.recording.store(false, Ordering::Relaxed);
    for k in 100..130 {
        p.push(record(k));
    }
    drop(p);
    let t = c.join(0);
    assert_eq!(t.records, 130);
    assert_eq!((t.rows_written, t.rows_not_recorded), (100, 30));
    assert!(t.rows.is_empty(), "streamed rows are not kept in memory");
    assert_eq!(t.trace_rows(), t.rows_written);
    assert!(t.trace_error.is_none());
    let back = crate::trace::read_bin(&dir.join(crate::trace::BIN_FILE)).unwrap();
    assert_eq!(back.rows.len() as u64, t.rows_written);
    assert_eq!(back.rows[..100], sent[..]);
    let csv = crate::trace::read_csv(&dir.join(crate::trace::CSV_FILE)).unwrap();
    assert_eq!(csv.rows, back.rows);
    // The aggregates take every record, recorded or not.
    let st = &t.trace_stats;
    assert_eq!(st.run_ticks, 130);
    let sq: f64 = (0..100).map(|k| (0.01 * k as f64).powi(2)).sum();
    assert!((st.error_rms()[0] - (sq / 130.0).sqrt()).abs() < 1e-15);
    assert_eq!(st.input_abs_max[1], 99.0);
    assert_eq!(st.saturated_ns, 10 * 1_000_000);
    assert_eq!(st.contact_force_max_n, Some(50.0));
    assert_eq!(st.contact_force_final_n, Some(1.0));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_trace_recorded_from_off_opens_no_file_until_recording_starts() {
    let dir = std::env::temp_dir().join(format!("robotctl-off-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let live = Arc::new(Live::default());
    live.recording.store(false, Ordering::Relaxed);
    let out = TraceOut {
        dir: dir.clone(),
        nx: 4,
        nu: 2,
    };
    let (mut p, c) = spawn_streaming_collector(Some(out), FullPolicy::Wait, live).unwrap();
    for k in 0..20 {
        p.push(record(k));
    }
    drop(p);
    let t = c.join(0);
    assert_eq!((t.rows_written, t.rows_not_recorded), (0, 20));
    assert!(!dir.join(crate::trace::CSV_FILE).exists());
    assert!(!dir.join(crate::trace::BIN_FILE).exists());
    assert_eq!(t.compute_ns.len(), 20);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_true_state_error_is_taken_over_the_motion_rows_that_carry_it() {
    let mut st = TraceStats::default();
    let v = |a: f64, d: f64| {
        let mut v = [0.0; MAX_STATES];
        (v[0], v[3]) = (a, d);
        v
    };
    let row = |phase, x: f64, true_x: Option<f64>| TraceRow {
        phase,
        x: v(x, 0.0),
        x_ref: v(1.0, 0.0),
        true_x: true_x.map(|t| v(t, 2.0)),
        ..record(0).row
    };
    assert_eq!(st.true_error_rms(), None);
    // The approach's true state is not the motion's; a row without it does not count.
    st.add(&row(Phase::Approach, 1.0, Some(9.0)));
    st.add(&row(Phase::Run, 1.0, None));
    st.add(&row(Phase::Run, 1.0, Some(4.0)));
    st.add(&row(Phase::Run, 1.0, Some(0.0)));
    assert_eq!(st.run_ticks, 3);
    assert_eq!(st.true_run_ticks, 2);
    // The law's state sits on the reference; the plant is 3 then -1 off, and 2 on x4.
    assert_eq!(st.error_rms()[0], 0.0);
    assert_eq!(st.true_error_max[..4], [3.0, 0.0, 0.0, 2.0]);
    assert_eq!(st.true_error_final[..4], [-1.0, 0.0, 0.0, 2.0]);
    let rms = st.true_error_rms().unwrap();
    assert_eq!(rms[0], 5.0f64.sqrt());
    assert_eq!(rms[3], 2.0);
}
