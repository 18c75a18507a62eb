//! Lock-step predicts real time: a real-time run's trace against its lock-step twin's (the same
//! model, integration step, reference, tables and seed), sample by sample over the scheduled
//! motion. Per state: the largest and the RMS difference of the measured state the law used,
//! and the largest difference over the lock-step run's largest tracking error `|x - x_ref|`
//! (the figure issue 20 sets its goals in: at most 10 % at 10 ms, 25 % at 1 ms).
//!
//! Samples are matched by the schedule they belong to and their index (`period_ns`, `k`): a
//! real-time tick skipped by a missed deadline has no row, and is counted, not interpolated.

use runtime::trace::TraceData;
use runtime::types::{Phase, TraceRow};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One state's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateFidelity {
    /// Largest |x_realtime - x_lockstep| over the matched samples of the motion.
    pub max_abs_diff: f64,
    /// RMS of x_realtime - x_lockstep over the matched samples.
    pub rms_diff: f64,
    /// The lock-step run's largest |x - x_ref| over its motion.
    pub lockstep_tracking_error_max: f64,
    /// `max_abs_diff / lockstep_tracking_error_max` (`None` where the lock-step run tracks
    /// exactly, and the ratio says nothing).
    pub ratio: Option<f64>,
}

/// The comparison of two traces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fidelity {
    /// Motion samples in both traces (matched by `period_ns` and `k`).
    pub matched_samples: usize,
    /// Motion samples of the real-time run with no lock-step twin, and the other way round
    /// (a real-time run's skipped ticks show as lock-step samples without a twin).
    pub unmatched_realtime: usize,
    pub unmatched_lockstep: usize,
    /// Real-time motion rows left out of the comparison: their tick had no sample of its own
    /// instant (`sample_stamp_mono_ns` is not `tick_mono_ns`: the plant's sample was late and
    /// the tick went on with the previous one, or a restarted plant's first sample). Their state
    /// is an earlier instant's; the effect of the late tick on the plant shows in the samples
    /// after it, which are compared.
    #[serde(default)]
    pub realtime_without_their_sample: usize,
    /// Per state, in the model's order.
    pub states: Vec<StateFidelity>,
    /// The largest of the states' ratios.
    pub max_ratio: Option<f64>,
}

/// Why two traces cannot be compared.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FidelityError {
    #[error(
        "the traces have different sizes: real time {rt_nx} states and {rt_nu} inputs, lock-step {ls_nx} and {ls_nu}"
    )]
    Sizes {
        rt_nx: usize,
        rt_nu: usize,
        ls_nx: usize,
        ls_nu: usize,
    },
    #[error("no motion sample is in both traces (did either run reach its motion?)")]
    NothingMatched,
}

fn motion(t: &TraceData) -> BTreeMap<(u64, u64), &TraceRow> {
    t.rows
        .iter()
        .filter(|r| r.phase == Phase::Run)
        .map(|r| ((r.period_ns, r.k), r))
        .collect()
}

/// Compare a real-time trace with its lock-step twin's (module text).
pub fn compare_traces(
    realtime: &TraceData,
    lockstep: &TraceData,
) -> Result<Fidelity, FidelityError> {
    if (realtime.nx, realtime.nu) != (lockstep.nx, lockstep.nu) {
        return Err(FidelityError::Sizes {
            rt_nx: realtime.nx,
            rt_nu: realtime.nu,
            ls_nx: lockstep.nx,
            ls_nu: lockstep.nu,
        });
    }
    let nx = realtime.nx;
    let rt = motion(realtime);
    let ls = motion(lockstep);
    let mut max = vec![0.0f64; nx];
    let mut sq = vec![0.0f64; nx];
    let mut matched = 0usize;
    let (mut own_sample_missing, mut late_with_twin) = (0usize, 0usize);
    for (key, a) in &rt {
        if a.tick_mono_ns != 0 && a.sample_stamp_mono_ns != a.tick_mono_ns {
            own_sample_missing += 1;
            late_with_twin += usize::from(ls.contains_key(key));
            continue;
        }
        if let Some(b) = ls.get(key) {
            matched += 1;
            for i in 0..nx {
                let d = a.x[i] - b.x[i];
                max[i] = max[i].max(d.abs());
                sq[i] += d * d;
            }
        }
    }
    if matched == 0 {
        return Err(FidelityError::NothingMatched);
    }
    let mut track = vec![0.0f64; nx];
    for r in ls.values() {
        for (i, t) in track.iter_mut().enumerate() {
            *t = t.max((r.x[i] - r.x_ref[i]).abs());
        }
    }
    let states: Vec<StateFidelity> = (0..nx)
        .map(|i| StateFidelity {
            max_abs_diff: max[i],
            rms_diff: (sq[i] / matched as f64).sqrt(),
            lockstep_tracking_error_max: track[i],
            ratio: (track[i] > 0.0).then(|| max[i] / track[i]),
        })
        .collect();
    let max_ratio = states.iter().filter_map(|s| s.ratio).reduce(f64::max);
    Ok(Fidelity {
        matched_samples: matched,
        unmatched_realtime: rt.len() - matched - own_sample_missing,
        realtime_without_their_sample: own_sample_missing,
        unmatched_lockstep: ls.len() - matched - late_with_twin,
        states,
        max_ratio,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use msgs::{MAX_INPUTS, MAX_STATES};

    fn row(phase: Phase, k: u64, x0: f64, xref0: f64) -> TraceRow {
        let mut x = [0.0; MAX_STATES];
        let mut x_ref = [0.0; MAX_STATES];
        x[0] = x0;
        x_ref[0] = xref0;
        TraceRow {
            phase,
            k,
            period_ns: 10_000_000,
            table_id: 1,
            plant_time_ns: k * 10_000_000,
            sample_seq: k,
            x,
            x_ref,
            u: [0.0; MAX_INPUTS],
            cmd_flags: 0,
            true_x: None,
            contact_force_n: None,
            tick_mono_ns: 0,
            sample_stamp_mono_ns: 0,
            tick: 0,
        }
    }

    fn trace(rows: Vec<TraceRow>) -> TraceData {
        TraceData {
            nx: 2,
            nu: 1,
            rows,
            trailing_bytes: 0,
        }
    }

    #[test]
    fn the_figures_of_two_hand_made_traces() {
        // Lock-step: x0 = 0, 1, 2 against x_ref 0, 0, 0 (tracking error max 2).
        let ls = trace(vec![
            row(Phase::Approach, 0, 5.0, 0.0),
            row(Phase::Run, 0, 0.0, 0.0),
            row(Phase::Run, 1, 1.0, 0.0),
            row(Phase::Run, 2, 2.0, 0.0),
        ]);
        // Real time: +0.1 at k = 0, -0.2 at k = 2, k = 1 skipped; an approach row differs a
        // lot and is not counted.
        let rt = trace(vec![
            row(Phase::Approach, 0, -5.0, 0.0),
            row(Phase::Run, 0, 0.1, 0.0),
            row(Phase::Run, 2, 1.8, 0.0),
        ]);
        let f = compare_traces(&rt, &ls).unwrap();
        assert_eq!(f.matched_samples, 2);
        assert_eq!((f.unmatched_realtime, f.unmatched_lockstep), (0, 1));
        let s = &f.states[0];
        assert!((s.max_abs_diff - 0.2).abs() < 1e-12);
        assert!((s.rms_diff - ((0.01 + 0.04) / 2.0f64).sqrt()).abs() < 1e-12);
        assert_eq!(s.lockstep_tracking_error_max, 2.0);
        assert!((s.ratio.unwrap() - 0.1).abs() < 1e-12);
        // The second state tracks exactly in both: no ratio.
        assert_eq!(f.states[1].ratio, None);
        assert_eq!(f.max_ratio, s.ratio);
    }

    /// A real-time tick that went on with the previous sample (its stamp is not the tick's
    /// instant) is left out and counted; the rows with their own sample are compared.
    #[test]
    fn a_tick_without_its_own_sample_is_left_out_and_counted() {
        let ls = trace(vec![
            row(Phase::Run, 0, 0.0, 0.0),
            row(Phase::Run, 1, 1.0, 0.0),
            row(Phase::Run, 2, 2.0, 0.0),
        ]);
        let on_time = |mut r: TraceRow, late_ns: u64| {
            r.tick_mono_ns = 5_000_000_000 + r.k * 10_000_000;
            r.sample_stamp_mono_ns = r.tick_mono_ns - late_ns;
            r
        };
        // k = 1 carries k = 0's state: the late sample, 10 ms old.
        let rt = trace(vec![
            on_time(row(Phase::Run, 0, 0.0, 0.0), 0),
            on_time(row(Phase::Run, 1, 0.0, 0.0), 10_000_000),
            on_time(row(Phase::Run, 2, 2.1, 0.0), 0),
        ]);
        let f = compare_traces(&rt, &ls).unwrap();
        assert_eq!(
            (
                f.matched_samples,
                f.realtime_without_their_sample,
                f.unmatched_realtime,
                f.unmatched_lockstep
            ),
            (2, 1, 0, 0)
        );
        assert!((f.states[0].max_abs_diff - 0.1).abs() < 1e-12);
    }

    #[test]
    fn identical_traces_differ_by_nothing_and_disjoint_ones_are_refused() {
        let ls = trace(vec![
            row(Phase::Run, 0, 0.5, 0.0),
            row(Phase::Run, 1, 1.0, 0.0),
        ]);
        let f = compare_traces(&ls, &ls).unwrap();
        assert_eq!(f.states[0].max_abs_diff, 0.0);
        assert_eq!(f.max_ratio, Some(0.0));
        let other = trace(vec![row(Phase::Run, 7, 0.5, 0.0)]);
        assert_eq!(
            compare_traces(&other, &ls),
            Err(FidelityError::NothingMatched)
        );
        let mut wide = ls.clone();
        wide.nx = 4;
        assert!(matches!(
            compare_traces(&wide, &ls),
            Err(FidelityError::Sizes { .. })
        ));
    }
}
