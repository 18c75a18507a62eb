//! The sampling instants of one period's design: `t_k = k T`, or the unequal intervals of
//! `[design] intervals` (thesis (19c): the interval integrals (25), (28) and the recursions
//! (24), (27) are per interval, so nothing else changes).
//!
//! The instants in seconds are computed per run of equal intervals as
//! `t_k = t_start + (k - k_start) T_run`, so that a single run from 0 (a uniform period) gives
//! `k as f64 * T`, bit for bit what the uniform design computes.

use crate::error::DesignError;
use crate::spec::IntervalSegment;

/// The instants of one period's design over `[0, t_final]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleGrid {
    /// The period: the interval of a uniform grid, and of the hold after the final time.
    pub period_ns: u64,
    /// `t_(k+1) - t_k`, N of them (empty for a uniform grid, see [`Self::intervals_ns`]).
    intervals_ns: Vec<u64>,
    /// `t_k` in seconds, `k = 0..=N`.
    times_s: Vec<f64>,
    /// `t_(k+1) - t_k` in seconds.
    lengths_s: Vec<f64>,
}

impl SampleGrid {
    /// `t_k = k period` up to `t_final_ns` (a multiple of it).
    pub fn uniform(period_ns: u64, t_final_ns: u64) -> Self {
        let n = (t_final_ns / period_ns) as usize;
        let t_s = period_ns as f64 * 1e-9;
        Self {
            period_ns,
            intervals_ns: Vec::new(),
            times_s: (0..=n).map(|k| k as f64 * t_s).collect(),
            lengths_s: vec![t_s; n],
        }
    }

    /// The segments of `[design] intervals`, then `period_ns` up to `t_final_ns` (a multiple
    /// of it). Refused when the segments end after the final time.
    pub fn segments(
        segments: &[IntervalSegment],
        period_ns: u64,
        t_final_ns: u64,
    ) -> Result<Self, DesignError> {
        if segments.is_empty() {
            return Ok(Self::uniform(period_ns, t_final_ns));
        }
        let end_ns = segments.last().map_or(0, |s| s.until_ns);
        if end_ns > t_final_ns {
            return Err(DesignError::Unsupported(format!(
                "design.intervals: the segments end at {} s, after the design's final time {} s (the reference time-scaled to a multiple of the period): end them earlier, or make the reference longer",
                end_ns as f64 * 1e-9,
                t_final_ns as f64 * 1e-9
            )));
        }
        // Runs of equal intervals: (start, count, interval).
        let mut runs: Vec<(u64, u64, u64)> = Vec::new();
        let mut from = 0u64;
        let tail = IntervalSegment {
            until_ns: t_final_ns,
            interval_ns: period_ns,
        };
        for seg in segments.iter().chain(std::iter::once(&tail)) {
            if seg.until_ns <= from {
                continue;
            }
            let count = (seg.until_ns - from) / seg.interval_ns;
            match runs.last_mut() {
                Some(r) if r.2 == seg.interval_ns => r.1 += count,
                _ => runs.push((from, count, seg.interval_ns)),
            }
            from = seg.until_ns;
        }
        let n: u64 = runs.iter().map(|r| r.1).sum();
        if n > u64::from(gain_table::MAX_HORIZON) {
            return Err(DesignError::Unsupported(format!(
                "design.intervals: {n} sampling intervals, more than the {} of a gain table",
                gain_table::MAX_HORIZON
            )));
        }
        let mut intervals_ns = Vec::with_capacity(n as usize);
        let mut times_s = Vec::with_capacity(n as usize + 1);
        let mut lengths_s = Vec::with_capacity(n as usize);
        for &(start, count, interval) in &runs {
            let (start_s, t_s) = (start as f64 * 1e-9, interval as f64 * 1e-9);
            for i in 0..count {
                intervals_ns.push(interval);
                times_s.push(start_s + i as f64 * t_s);
                lengths_s.push(t_s);
            }
        }
        let &(start, count, interval) = runs.last().expect("the tail makes a run");
        times_s.push(start as f64 * 1e-9 + count as f64 * (interval as f64 * 1e-9));
        let uniform = runs.len() == 1 && interval == period_ns;
        Ok(Self {
            period_ns,
            intervals_ns: if uniform { Vec::new() } else { intervals_ns },
            times_s,
            lengths_s,
        })
    }

    /// N, the number of intervals.
    pub fn len(&self) -> usize {
        self.lengths_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.lengths_s.is_empty()
    }

    /// `t_k`, s (`k = 0..=N`).
    pub fn t_s(&self, k: usize) -> f64 {
        self.times_s[k]
    }

    /// The instants `t_0..=t_N`, s.
    pub fn times_s(&self) -> &[f64] {
        &self.times_s
    }

    /// `t_(k+1) - t_k`, s.
    pub fn length_s(&self, k: usize) -> f64 {
        self.lengths_s[k]
    }

    /// The final time `t_N`, s.
    pub fn t_final_s(&self) -> f64 {
        self.times_s[self.len()]
    }

    /// The period, s.
    pub fn period_s(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }

    /// The table's `intervals_ns`: empty when every interval is the period.
    pub fn intervals_ns(&self) -> &[u64] {
        &self.intervals_ns
    }

    pub fn is_uniform(&self) -> bool {
        self.intervals_ns.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_uniform_grid_is_k_times_t_to_the_bit() {
        let g = SampleGrid::uniform(60 * MS, 780 * MS);
        assert_eq!(g.len(), 13);
        for k in 0..=13 {
            assert_eq!(g.t_s(k).to_bits(), (k as f64 * (60e6 * 1e-9)).to_bits());
        }
        // A segment at the period itself is the same grid, uniform.
        let s = SampleGrid::segments(
            &[IntervalSegment {
                until_ns: 360 * MS,
                interval_ns: 60 * MS,
            }],
            60 * MS,
            780 * MS,
        )
        .unwrap();
        assert_eq!(s, g);
        assert!(s.is_uniform());
    }

    #[test]
    fn segments_then_the_period_up_to_the_final_time() {
        let g = SampleGrid::segments(
            &[
                IntervalSegment {
                    until_ns: 100 * MS,
                    interval_ns: 50 * MS,
                },
                IntervalSegment {
                    until_ns: 400 * MS,
                    interval_ns: 20 * MS,
                },
            ],
            100 * MS,
            800 * MS,
        )
        .unwrap();
        let mut expected = vec![50 * MS; 2];
        expected.extend([20 * MS; 15]);
        expected.extend([100 * MS; 4]);
        assert_eq!(g.intervals_ns(), expected.as_slice());
        assert_eq!(g.len(), 21);
        assert_eq!(g.t_s(2), 0.1);
        assert!((g.t_s(17) - 0.4).abs() < 1e-15);
        assert!((g.t_final_s() - 0.8).abs() < 1e-15);
        let sum: u64 = g.intervals_ns().iter().sum();
        assert_eq!(sum, 800 * MS);
        for k in 0..g.len() {
            let next = g.t_s(k) + g.length_s(k);
            assert!((next - g.t_s(k + 1)).abs() < 1e-15, "{k}");
        }
        let err = SampleGrid::segments(
            &[IntervalSegment {
                until_ns: 900 * MS,
                interval_ns: 20 * MS,
            }],
            100 * MS,
            800 * MS,
        )
        .unwrap_err();
        assert!(err.to_string().contains("design.intervals"), "{err}");
    }
}
