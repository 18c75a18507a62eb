//! The tick's unit tests: phases, freshness, latencies, trips and sizes.

use super::*;
use crate::schedule::{Schedule, ScheduleEntry, control_law};
use crate::types::{DaemonState, Phase, Refusal, StateRequest, TripReason};
use msgs::{ActuatorCommand, MAX_OUTPUTS, PlantSample, command_flags, sample_flags};
use nalgebra::{Matrix2x4, Vector2, Vector4};

pub(crate) fn sample(seq: u64, x: [f64; 4]) -> PlantSample {
    let mut outputs = [0.0; MAX_OUTPUTS];
    outputs[..4].copy_from_slice(&x);
    PlantSample {
        seq,
        plant_time_ns: seq * 10_000_000,
        stamp_mono_ns: 1_000 + seq * 10_000_000,
        last_cmd_seq: seq.saturating_sub(1),
        last_cmd_applied_mono_ns: 1_000 + seq * 10_000_000 + 300_000,
        outputs,
        n_outputs: 4,
        n_states: 4,
        n_inputs: 2,
        flags: if seq > 0 {
            sample_flags::COMMAND_APPLIED
        } else {
            0
        },
        ..Default::default()
    }
}

fn ticker(approach: Option<ApproachTicks>, k_final: u64) -> Ticker<4, 2> {
    let e = ScheduleEntry {
        gain: Matrix2x4::new(10.0, 0.0, 1.0, 0.0, 0.0, 10.0, 0.0, 1.0),
        gain_u: nalgebra::SMatrix::zeros(),
        u_ff: Vector2::zeros(),
        x_ref: Vector4::new(1.0, 0.0, 0.0, 0.0),
    };
    let s = Schedule::new(10_000_000, vec![e], Vector2::zeros()).unwrap();
    Ticker::new(s, Vector2::new(25.0, 9.0), approach, k_final)
}

#[test]
fn runs_k_final_plus_one_ticks_and_tracks_the_error() {
    let mut t = ticker(None, 3);
    for seq in 0..4 {
        assert_eq!(t.phase(), Phase::Run);
        let c = t.tick(&sample(seq, [0.5, 0.0, 0.0, 0.0]), 0);
        assert_eq!(c.k, seq);
        assert_eq!(c.inputs[0], 5.0);
    }
    assert_eq!(t.phase(), Phase::Done);
    assert_eq!(t.stats.run_ticks, 4);
    assert_eq!(t.final_error[0], -0.5);
    assert_eq!(t.max_error[0], 0.5);
    assert_eq!(t.last_record().row.k, 3);
    assert_eq!(t.last_record().row.x[0], 0.5);
}

#[test]
fn approach_waits_for_settled_ticks_then_runs() {
    let a = ApproachTicks {
        tolerance: 0.01,
        settle_ticks: 2,
        timeout_ticks: 100,
    };
    let mut t = ticker(Some(a), 1);
    let c = t.tick(&sample(0, [0.0, 0.0, 0.0, 0.0]), 0);
    assert_ne!(c.flags & command_flags::APPROACH, 0);
    t.tick(&sample(1, [1.0, 0.0, 0.0, 0.0]), 0);
    assert_eq!(t.phase(), Phase::Approach);
    t.tick(&sample(2, [1.0, 0.0, 0.0, 0.0]), 0);
    assert_eq!(t.phase(), Phase::Run);
    assert_eq!(t.stats.approach_ticks, 3);
}

#[test]
fn approach_times_out() {
    let a = ApproachTicks {
        tolerance: 0.01,
        settle_ticks: 2,
        timeout_ticks: 3,
    };
    let mut t = ticker(Some(a), 1);
    for seq in 0..3 {
        t.tick(&sample(seq, [0.0, 0.0, 0.0, 0.0]), 0);
    }
    assert_eq!(t.phase(), Phase::ApproachTimedOut);
    assert!(t.is_finished());
}

#[test]
fn counts_stale_samples_and_measures_latency() {
    let mut t = ticker(None, 10);
    t.tick(&sample(0, [1.0, 0.0, 0.0, 0.0]), 0);
    t.tick(&sample(0, [1.0, 0.0, 0.0, 0.0]), 0);
    assert_eq!(t.stats.stale_ticks, 1);
    // Sample 2 reports command 1 applied; command 1 answered sample 0 (stamp 1000).
    let s = sample(2, [1.0, 0.0, 0.0, 0.0]);
    t.tick(&s, 0);
    let expected = s.last_cmd_applied_mono_ns - 1_000;
    assert_eq!(t.last_record().round_trip_ns, Some(expected));
    // The same command reported again is not measured twice.
    t.tick(&sample(2, [1.0, 0.0, 0.0, 0.0]), 0);
    assert_eq!(t.last_record().round_trip_ns, None);
}

#[test]
fn skipping_moves_the_schedule_index() {
    let mut t = ticker(None, 10);
    t.tick(&sample(0, [1.0, 0.0, 0.0, 0.0]), 0);
    t.skip(3);
    let c = t.tick(&sample(1, [1.0, 0.0, 0.0, 0.0]), 0);
    assert_eq!(c.k, 4);
    assert_eq!(t.stats.skipped_ticks, 3);
}

fn assert_safe(c: &ActuatorCommand) {
    assert!(c.inputs.iter().all(|v| v.is_finite()), "{c:?}");
    assert_eq!(c.inputs[..2], [0.0, 0.0]);
    assert_ne!(c.flags & command_flags::TRIP, 0);
}

#[test]
fn a_nan_in_a_sample_trips_in_the_same_tick_and_nothing_non_finite_is_published() {
    let mut t = ticker(None, 10);
    t.tick(&sample(0, [0.9, 0.0, 0.0, 0.0]), 0);
    let mut s = sample(1, [0.9, 0.0, 0.0, 0.0]);
    s.outputs[2] = f64::NAN;
    let c = t.tick(&s, 0);
    assert_safe(&c);
    assert_eq!(t.trip(), Some(TripReason::NonFiniteSample));
    assert_eq!(t.state(), DaemonState::Tripped);
    // Latched: good samples do not clear it; arm does.
    let c = t.tick(&sample(2, [0.9, 0.0, 0.0, 0.0]), 0);
    assert_safe(&c);
    assert_eq!(t.request(StateRequest::Start), Err(Refusal::Tripped));
    assert_eq!(t.request(StateRequest::Arm), Ok(DaemonState::Armed));
    let c = t.tick(&sample(3, [1.0, 0.0, 0.0, 0.0]), 0);
    assert_eq!(c.flags & command_flags::TRIP, 0);
    assert_ne!(
        c.flags & command_flags::RESET,
        0,
        "the first command after arm resets the plant"
    );
    assert_eq!(t.stats.trips, 1);
    // The record carries the count to the live counters (`status`, the feed's `/daemon`).
    assert_eq!(t.last_record().trips, 1);
}

#[test]
fn arm_waits_for_the_configured_valid_samples() {
    let mut t = ticker(None, 10)
        .with_faults(FaultLimits {
            arm_after_samples: 3,
            ..FaultLimits::defaults(10_000_000)
        })
        .start_disarmed();
    assert_eq!(
        t.request(StateRequest::Arm),
        Err(Refusal::NoValidSamples),
        "no sample yet"
    );
    t.tick(&sample(0, [0.9, 0.0, 0.0, 0.0]), 0);
    t.tick(&sample(1, [0.9, 0.0, 0.0, 0.0]), 0);
    assert_eq!(t.request(StateRequest::Arm), Err(Refusal::NoValidSamples));
    // A stale tick (the same sample again) starts the count anew.
    t.tick(&sample(1, [0.9, 0.0, 0.0, 0.0]), 0);
    t.tick(&sample(2, [0.9, 0.0, 0.0, 0.0]), 0);
    t.tick(&sample(3, [0.9, 0.0, 0.0, 0.0]), 0);
    assert_eq!(t.request(StateRequest::Arm), Err(Refusal::NoValidSamples));
    t.tick(&sample(4, [0.9, 0.0, 0.0, 0.0]), 0);
    assert_eq!(t.request(StateRequest::Arm), Ok(DaemonState::Armed));
}

#[test]
fn a_plant_stop_after_the_reset_trips_but_the_stop_it_clears_does_not() {
    let mut t = ticker(None, 10);
    // Samples stamped 1 ms before their tick; `applied` is when the plant applied the
    // command `last_cmd` (ms).
    let ms = 1_000_000u64;
    let stopped = |seq: u64, last_cmd: u64, applied: u64| {
        let mut s = sample(seq, [0.9, 0.0, 0.0, 0.0]);
        s.flags |= sample_flags::TRIPPED | sample_flags::COMMAND_APPLIED;
        s.stamp_mono_ns = (100 + seq) * ms - ms;
        s.last_cmd_seq = last_cmd;
        s.last_cmd_applied_mono_ns = applied * ms;
        s
    };
    let at = |seq: u64| (100 + seq) * ms;
    // The plant is still tripped from before, by a previous controller whose last applied
    // command had a larger sequence number: the first command carries RESET.
    let c0 = t.tick(&stopped(0, 5000, 50), at(0));
    assert_ne!(c0.flags & command_flags::RESET, 0);
    assert_eq!(t.trip(), None, "a previous controller's stop");
    // Samples that have not applied the RESET command yet still say TRIPPED: no trip.
    let c1 = t.tick(&stopped(1, 5000, 50), at(1));
    assert_eq!(t.trip(), None, "a stop from before the reset");
    assert_eq!(c1.flags & command_flags::RESET, 0);
    // Cleared, running; then the plant stops on its own after it applied c1.
    let mut ok = sample(2, [0.9, 0.0, 0.0, 0.0]);
    ok.stamp_mono_ns = at(2) - ms;
    ok.flags |= sample_flags::COMMAND_APPLIED;
    ok.last_cmd_seq = c1.seq;
    ok.last_cmd_applied_mono_ns = at(1) + 1;
    t.tick(&ok, at(2));
    assert_eq!(t.trip(), None);
    let c = t.tick(&stopped(3, c1.seq, 101), at(3));
    assert_safe(&c);
    assert_eq!(t.trip(), Some(TripReason::PlantStopped));
    // Arm sends a new RESET; the plant's old stop does not trip again until it applied it.
    assert_eq!(t.request(StateRequest::Arm), Ok(DaemonState::Armed));
    let c = t.tick(&stopped(4, c1.seq, 101), at(4));
    assert_ne!(c.flags & command_flags::RESET, 0);
    assert_eq!(t.trip(), None);
    let mut stopping = stopped(5, c.seq, 105);
    stopping.flags = (stopping.flags & !sample_flags::TRIPPED) | sample_flags::STOPPING;
    t.tick(&stopping, at(5));
    assert_eq!(
        t.trip(),
        Some(TripReason::PlantStopped),
        "STOPPING counts too"
    );
}

#[test]
fn a_nan_gain_trips_and_the_limiter_never_passes_nan() {
    // The limiter alone passes NaN through (its comparisons are false for NaN).
    let e = ScheduleEntry {
        gain: Matrix2x4::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0),
        gain_u: nalgebra::SMatrix::zeros(),
        u_ff: Vector2::zeros(),
        x_ref: Vector4::zeros(),
    };
    let (u, _) = control_law(
        &e,
        &e.u_ff,
        &Vector4::new(0.1, 0.0, 0.0, 0.0),
        &Vector2::zeros(),
        &Vector2::new(1.0, 1.0),
    );
    assert!(u[0].is_nan(), "the law's clamp is not where NaN is caught");
    // In a schedule (bypassing the table's validation): the tick trips instead.
    let mut t = ticker(None, 10);
    t.schedules[0].entries_mut()[0].gain[(0, 0)] = f64::NAN;
    let c = t.tick(&sample(0, [0.5, 0.0, 0.0, 0.0]), 0);
    assert_safe(&c);
    assert_eq!(t.trip(), Some(TripReason::NonFiniteCommand));
    let mut t = ticker(None, 10);
    t.schedules[0].entries_mut()[0].u_ff[1] = f64::INFINITY;
    assert_safe(&t.tick(&sample(0, [0.5, 0.0, 0.0, 0.0]), 0));
}

#[test]
fn stale_samples_trip_after_the_configured_ticks() {
    let mut t = ticker(None, 100);
    let s = sample(0, [1.0, 0.0, 0.0, 0.0]);
    t.tick(&s, 0);
    // The same sample again: stale 1 and 2 are tolerated, the third trips.
    assert_eq!(t.tick(&s, 0).flags & command_flags::TRIP, 0);
    assert_eq!(t.tick(&s, 0).flags & command_flags::TRIP, 0);
    assert_safe(&t.tick(&s, 0));
    assert_eq!(t.trip(), Some(TripReason::StaleSamples));
    // Too old counts as stale too (a hung plant keeps its last sample).
    let mut t = ticker(None, 100).with_faults(FaultLimits {
        stale_ticks: 2,
        ..FaultLimits::defaults(10_000_000)
    });
    let mut s = sample(0, [1.0, 0.0, 0.0, 0.0]);
    s.stamp_mono_ns = 1_000_000_000;
    t.tick(&s, 1_000_100_000);
    s.seq = 1;
    t.tick(&s, 1_040_000_000);
    assert_eq!(t.stats.old_samples, 1);
    s.seq = 2;
    let c = t.tick(&s, 1_080_000_000);
    assert_safe(&c);
    // A stamp after the tick is counted and not fresh.
    let mut t = ticker(None, 100);
    let mut s = sample(0, [1.0, 0.0, 0.0, 0.0]);
    s.stamp_mono_ns = 2_000;
    t.tick(&s, 1_000);
    assert_eq!(t.stats.future_samples, 1);
}

#[test]
fn duplicates_gaps_and_a_restarted_plant_are_told_apart() {
    let mut t = ticker(None, 10);
    t.observe(&sample(5, [0.0; 4]));
    t.observe(&sample(5, [0.0; 4]));
    t.observe(&sample(9, [0.0; 4]));
    let mut restarted = sample(0, [0.0; 4]);
    restarted.stamp_mono_ns = u64::MAX / 2;
    t.observe(&restarted);
    assert_eq!(
        (
            t.stats.duplicate_samples,
            t.stats.gap_samples,
            t.stats.plant_restarts
        ),
        (1, 3, 1)
    );
}

#[test]
fn a_following_error_beyond_its_limit_trips() {
    let mut t = ticker(None, 10).with_faults(FaultLimits {
        following_error: Some(Vector4::new(0.2, 1.0, 1.0, 1.0)),
        ..FaultLimits::defaults(10_000_000)
    });
    assert_eq!(
        t.tick(&sample(0, [0.9, 0.0, 0.0, 0.0]), 0).flags & command_flags::TRIP,
        0
    );
    assert_safe(&t.tick(&sample(1, [0.7, 0.0, 0.0, 0.0]), 0));
    assert_eq!(t.trip(), Some(TripReason::FollowingError { state: 0 }));
}

#[test]
fn sizes_are_checked() {
    let mut s = sample(0, [0.0; 4]);
    assert!(check_sizes::<4, 2>(&s, Some(4)).is_ok());
    s.n_outputs = 2;
    assert_eq!(
        check_sizes::<4, 2>(&s, Some(4)),
        Err(SizeError::Outputs { got: 2, need: 4 })
    );
}

/// With `K_u` the law acts on the previous command's deviation from its feed-forward:
/// `u_k = u_ff_k - K (x_k - x_ref_k) - K_u (u_(k-1) - u_ff_(k-1))`, and `u_(k-1)` carries over a
/// period swap.
#[test]
fn the_law_acts_on_the_previous_inputs_deviation_and_keeps_it_across_a_swap() {
    let entry = |k: usize, ku: f64| ScheduleEntry {
        gain: Matrix2x4::new(10.0, 0.0, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0),
        gain_u: nalgebra::Matrix2::new(ku, 0.0, 0.0, 2.0 * ku),
        u_ff: Vector2::new(k as f64, -(k as f64)),
        x_ref: Vector4::zeros(),
    };
    let s10 = Schedule::new(
        10_000_000,
        (0..6).map(|k| entry(k, 0.5)).collect(),
        Vector2::zeros(),
    )
    .unwrap();
    let s20 = Schedule::new(
        20_000_000,
        (0..3).map(|k| entry(2 * k, 0.25)).collect(),
        Vector2::zeros(),
    )
    .unwrap();
    let mut t = Ticker::new(s10, Vector2::new(25.0, 25.0), None, 5).with_other_periods(vec![s20]);
    let x = [0.1, -0.2, 0.0, 0.0];
    // k = 0: u_(-1) = u_ff_(-1) = 0.
    let c0 = t.tick(&sample(0, x), 0);
    let u0 = Vector2::new(0.0 - 1.0, 0.0 + 2.0);
    assert_eq!(Vector2::new(c0.inputs[0], c0.inputs[1]), u0);
    assert_eq!(t.previous_input_deviation(), u0 - Vector2::new(0.0, 0.0));
    // k = 1: u_ff = (1, -1); the deviation of u_0 from u_ff_0 = 0 is u_0.
    let c1 = t.tick(&sample(1, x), 0);
    let u1 = Vector2::new(1.0 - 1.0 - 0.5 * u0[0], -1.0 + 2.0 - 1.0 * u0[1]);
    assert!(
        (Vector2::new(c1.inputs[0], c1.inputs[1]) - u1).amax() < 1e-12,
        "{:?} vs {u1}",
        &c1.inputs[..2]
    );
    // Swap to 20 ms at k_new = 1 (motion time 20 ms): the deviation u_1 - u_ff_1 carries over.
    let dev = u1 - Vector2::new(1.0, -1.0);
    assert!((t.previous_input_deviation() - dev).amax() < 1e-12);
    t.swap(1, 1, 1.0);
    assert!((t.previous_input_deviation() - dev).amax() < 1e-12);
    let c2 = t.tick(&sample(2, x), 0);
    assert_eq!(c2.period_ns, 20_000_000);
    let u2 = Vector2::new(2.0 - 1.0 - 0.25 * dev[0], -2.0 + 2.0 - 0.5 * dev[1]);
    assert!(
        (Vector2::new(c2.inputs[0], c2.inputs[1]) - u2).amax() < 1e-12,
        "{:?} vs {u2}",
        &c2.inputs[..2]
    );
}

/// Disarmed (nothing applied, nothing planned) and tripped ticks leave no deviation for `K_u`.
#[test]
fn disarmed_and_tripped_ticks_leave_no_previous_input_deviation() {
    let e = ScheduleEntry {
        gain: Matrix2x4::zeros(),
        gain_u: nalgebra::Matrix2::identity(),
        u_ff: Vector2::new(3.0, -2.0),
        x_ref: Vector4::zeros(),
    };
    let s = Schedule::new(10_000_000, vec![e], Vector2::zeros()).unwrap();
    let mut t = Ticker::new(s, Vector2::new(25.0, 25.0), None, 5).start_disarmed();
    let c = t.tick(&sample(0, [0.0; 4]), 0);
    assert_ne!(c.flags & command_flags::DISABLED, 0);
    assert_eq!(t.previous_input_deviation(), Vector2::zeros());
    let mut t = ticker(None, 5);
    t.tick(&sample(0, [f64::NAN, 0.0, 0.0, 0.0]), 0);
    assert_eq!(t.phase(), Phase::Tripped);
    assert_eq!(t.previous_input_deviation(), Vector2::zeros());
}

/// A tick without a fresh sample (the previous one again) holds the previous correction on the
/// new feed-forward, u_k = u_ff_k + (u_(k-1) - u_ff_(k-1)), instead of feeding the old state
/// back against this instant's reference; the next fresh sample is fed back again.
#[test]
fn a_stale_tick_holds_the_previous_correction_on_the_new_feed_forward() {
    let entry = |u_ff: [f64; 2], x_ref: f64| ScheduleEntry {
        gain: Matrix2x4::new(10.0, 0.0, 1.0, 0.0, 0.0, 10.0, 0.0, 1.0),
        gain_u: nalgebra::SMatrix::zeros(),
        u_ff: Vector2::new(u_ff[0], u_ff[1]),
        x_ref: Vector4::new(x_ref, 0.0, 0.0, 0.0),
    };
    let entries = vec![
        entry([1.0, 0.0], 0.0),
        entry([2.0, 0.5], 0.1),
        entry([3.0, 1.0], 0.2),
    ];
    let s = Schedule::new(10_000_000, entries, Vector2::zeros()).unwrap();
    let mut t = Ticker::new(s, Vector2::new(25.0, 9.0), None, 2);
    let x = sample(0, [0.05, 0.02, 0.0, 0.0]);
    // k = 0: u = u_ff - K (x - x_ref) = (1 - 0.5, 0 - 0.2).
    let c0 = t.tick(&x, 0);
    assert_eq!(&c0.inputs[..2], &[0.5, -0.2]);
    // k = 1, the same sample: the correction (-0.5, -0.2) held on u_ff_1 = (2, 0.5); with the
    // old state fed back it would have been (2 - 10 (0.05 - 0.1), 0.5 - 0.2) = (2.5, 0.3).
    let c1 = t.tick(&x, 0);
    assert_eq!(t.stats.stale_ticks, 1);
    assert!((c1.inputs[0] - 1.5).abs() < 1e-12 && (c1.inputs[1] - 0.3).abs() < 1e-12);
    // k = 2, fresh again: fed back.
    let c2 = t.tick(&sample(2, [0.25, 0.0, 0.0, 0.0]), 0);
    assert!((c2.inputs[0] - 2.5).abs() < 1e-12 && (c2.inputs[1] - 1.0).abs() < 1e-12);
}

/// The compensator on a stale tick predicts without the measurement: dx_hat' = Phi dx_hat +
/// Gamma (u - u_ff), Phi = (Phi - H C) + H C.
#[test]
fn a_stale_tick_s_prediction_leaves_the_measurement_out() {
    use crate::schedule::{Estimator, EstimatorEntry};
    use nalgebra::{Matrix4, Matrix4x2};
    let phi = Matrix4::new(
        1.0, 0.0, 0.01, 0.0, 0.0, 1.0, 0.0, 0.01, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    );
    let h = Matrix4::identity() * 0.3;
    let gamma = Matrix4x2::new(0.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.01);
    let est = Estimator {
        p: 4,
        entries: vec![EstimatorEntry {
            a: phi - h,
            h,
            gamma,
            gamma1: Matrix4x2::zeros(),
            c: Matrix4::identity(),
        }],
    };
    let e = ScheduleEntry {
        gain: Matrix2x4::new(10.0, 0.0, 1.0, 0.0, 0.0, 10.0, 0.0, 1.0),
        gain_u: nalgebra::SMatrix::zeros(),
        u_ff: Vector2::zeros(),
        x_ref: Vector4::zeros(),
    };
    let s = Schedule::new(10_000_000, vec![e; 3], Vector2::zeros())
        .unwrap()
        .with_estimator(est);
    let mut t = Ticker::new(s, Vector2::new(25.0, 9.0), None, 2);
    let y = sample(0, [0.1, -0.1, 0.0, 0.0]);
    // k = 0, fresh: dx_hat_1 = (Phi - H) 0 + H y + Gamma u_0 with u_0 = -K 0 = 0.
    t.tick(&y, 0);
    let dx1 = h * Vector4::new(0.1, -0.1, 0.0, 0.0);
    // k = 1, stale: u_1 = -K dx_hat_1 all the same (the one-step prediction does not use
    // y_1); dx_hat_2 = Phi dx_hat_1 + Gamma u_1, y_1 left out.
    let c1 = t.tick(&y, 0);
    let u1 = -(e.gain * dx1);
    assert!((c1.inputs[0] - u1[0]).abs() < 1e-12 && (c1.inputs[1] - u1[1]).abs() < 1e-12);
    let dx2 = phi * dx1 + gamma * u1;
    // k = 2, fresh: u_2 = -K dx_hat_2 (x_ref = 0) shows the prediction.
    let c2 = t.tick(&sample(2, [0.0; 4]), 0);
    let u2 = -(e.gain * dx2);
    assert!(
        (c2.inputs[0] - u2[0]).abs() < 1e-12 && (c2.inputs[1] - u2[1]).abs() < 1e-12,
        "{:?} vs {u2}",
        &c2.inputs[..2]
    );
}
