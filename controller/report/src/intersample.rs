//! The deviation between the samples (tracker chapter, Figs. 3.1-3.5: "prescribed and
//! realizable translation", the maximum deviation over the whole motion): the plant's true
//! state recorded between the samples (`truth.csv`, [`runtime::truth`]) against the design's
//! continuous reference `x_r(t)` (`reference.csv`, the trajectory file the daemon writes at the
//! start of a run whose design has one), beside the same at the samples (the trace's true state
//! against its `x_ref`).
//!
//! Time: a point at plant time `t` is compared with `x_r(t - t_0)`, `t_0` the plant time of the
//! motion's first tick (the report's time origin); over the run's ticks, from the first to the
//! last (after the reference's end its final state, as the table's `x_ref` holds it).

use design::trajectory::Trajectory;
use runtime::trace::TraceData;
use runtime::truth::TruthData;
use serde::{Deserialize, Serialize};

/// The reference's file name in a run directory.
pub const REFERENCE_FILE: &str = "reference.csv";

/// The deviation over t and at the samples, per state of the reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InterSampleError {
    /// max over the recorded points of the run of |x_true(t) - x_r(t)|, per state (SI).
    pub true_error_max: Vec<f64>,
    /// The same at the samples: max over the run's ticks of |x_true(t_k) - x_ref_k|.
    pub true_error_max_at_samples: Vec<f64>,
    /// The plant time (from the motion's start, s) of each state's largest deviation over t.
    pub true_error_max_at_s: Vec<f64>,
    /// Points compared (those within the run's ticks).
    pub points_compared: u64,
}

/// `truth.csv` against `reference` over the run of `trace` (module text). `None` without a
/// tick of the run or a point within it.
pub fn deviation(
    truth: &TruthData,
    reference: &Trajectory,
    trace: &TraceData,
    t0_ns: u64,
) -> Option<InterSampleError> {
    let n = reference.n_states().min(truth.n_states).min(trace.nx);
    let mut run = trace.run_rows();
    let first = run.next()?;
    let last = trace.run_rows().last().unwrap_or(first);
    let (from_s, to_s) = (
        first.plant_time_ns as f64 * 1e-9,
        last.plant_time_ns as f64 * 1e-9,
    );
    let t0_s = t0_ns as f64 * 1e-9;
    let mut max = vec![0.0f64; n];
    let mut at = vec![0.0f64; n];
    let mut xr = vec![0.0; reference.n_states()];
    let mut compared = 0u64;
    // A point at a sampling instant is the instant's own sample: within 1 ns of the window.
    let tol_s = 1e-9;
    for (t, x) in truth.t_s.iter().zip(&truth.x) {
        if *t < from_s - tol_s || *t > to_s + tol_s {
            continue;
        }
        reference.state_at_into(t - t0_s, &mut xr);
        compared += 1;
        for i in 0..n {
            let d = (x[i] - xr[i]).abs();
            if d > max[i] {
                max[i] = d;
                at[i] = t - t0_s;
            }
        }
    }
    if compared == 0 {
        return None;
    }
    let at_samples = (0..n)
        .map(|i| true_error_max_at_samples(trace, i).unwrap_or(0.0))
        .collect();
    Some(InterSampleError {
        true_error_max: max,
        true_error_max_at_samples: at_samples,
        true_error_max_at_s: at,
        points_compared: compared,
    })
}

/// Max |x_true(t_k) - x_ref_k| of state `i` over the run's ticks that carry the true state.
pub fn true_error_max_at_samples(trace: &TraceData, i: usize) -> Option<f64> {
    trace
        .run_rows()
        .filter_map(|r| r.true_x.map(|x| (x[i] - r.x_ref[i]).abs()))
        .reduce(f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use design::trajectory::TrajectoryMeta;
    use runtime::types::{Phase, TraceRow};

    /// A reference `x = t^2` (velocity `2t`) sampled finely, one state pair.
    fn parabola() -> Trajectory {
        let t_s: Vec<f64> = (0..=100).map(|i| f64::from(i) * 0.01).collect();
        Trajectory {
            x: t_s.iter().map(|t| vec![t * t, 2.0 * t]).collect(),
            u: t_s.iter().map(|_| vec![2.0]).collect(),
            t_s,
            meta: TrajectoryMeta {
                model: "test".into(),
                model_hash: String::new(),
                bounds: vec![10.0],
            },
        }
    }

    fn row(t_ns: u64, x_ref: [f64; 2], true_x: [f64; 2]) -> TraceRow {
        let mut r = TraceRow {
            phase: Phase::Run,
            k: 0,
            period_ns: 0,
            table_id: 0,
            plant_time_ns: t_ns,
            sample_seq: 0,
            x: [0.0; msgs::MAX_STATES],
            x_ref: [0.0; msgs::MAX_STATES],
            u: [0.0; msgs::MAX_INPUTS],
            cmd_flags: 0,
            true_x: Some([0.0; msgs::MAX_STATES]),
            contact_force_n: None,
            tick_mono_ns: 0,
            sample_stamp_mono_ns: 0,
            tick: 0,
        };
        r.x_ref[..2].copy_from_slice(&x_ref);
        r.true_x.as_mut().unwrap()[..2].copy_from_slice(&true_x);
        r
    }

    /// A plant that holds `x(t) = t` between samples 0.5 s apart against the reference `t^2`
    /// from plant time 2 s: the deviation |t - t^2| is largest at t = 0.5 within [0, 1]
    /// (0.25), 0 at the samples 0, 0.5 (0.25 there too) and 1.
    #[test]
    fn the_deviation_over_t_is_found_between_the_samples_at_its_instant() {
        let t0_ns = 2_000_000_000;
        let trace = TraceData {
            nx: 2,
            nu: 1,
            rows: vec![
                row(t0_ns, [0.0, 0.0], [0.0, 0.0]),
                row(t0_ns + 400_000_000, [0.16, 0.8], [0.16, 0.8]),
                row(t0_ns + 1_000_000_000, [1.0, 2.0], [1.0, 2.0]),
            ],
            trailing_bytes: 0,
        };
        let truth = TruthData {
            n_states: 2,
            // Before the run (ignored), then every 10 ms over it, then after it (ignored).
            t_s: std::iter::once(1.0)
                .chain((0..=100).map(|i| 2.0 + f64::from(i) * 0.01))
                .chain(std::iter::once(3.5))
                .collect(),
            x: std::iter::once(vec![9.0, 9.0])
                .chain((0..=100).map(|i| {
                    let t = f64::from(i) * 0.01;
                    vec![t, 1.0]
                }))
                .chain(std::iter::once(vec![9.0, 9.0]))
                .collect(),
        };
        let d = deviation(&truth, &parabola(), &trace, t0_ns).unwrap();
        assert_eq!(d.points_compared, 101);
        assert!((d.true_error_max[0] - 0.25).abs() < 1e-6, "{d:?}");
        assert!((d.true_error_max_at_s[0] - 0.5).abs() < 1e-9, "{d:?}");
        // |1 - 2t| is largest at the ends: 1 at t = 0 and t = 1.
        assert!((d.true_error_max[1] - 1.0).abs() < 1e-9, "{d:?}");
        // The trace's true state equals its x_ref at every sample.
        assert_eq!(d.true_error_max_at_samples, vec![0.0, 0.0]);
    }

    #[test]
    fn no_point_within_the_run_is_no_figure() {
        let trace = TraceData {
            nx: 2,
            nu: 1,
            rows: vec![row(0, [0.0; 2], [0.0; 2])],
            trailing_bytes: 0,
        };
        let truth = TruthData {
            n_states: 2,
            t_s: vec![5.0],
            x: vec![vec![0.0, 0.0]],
        };
        assert_eq!(deviation(&truth, &parabola(), &trace, 0), None);
    }
}
