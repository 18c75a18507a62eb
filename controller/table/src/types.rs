//! The gain table's types: the header, one schedule per sampling period, the estimator's
//! arrays, and the accessors that index them (row-major blocks per interval, see the crate
//! documentation).

use serde::{Deserialize, Serialize};

/// The largest table: the bus maxima (`msgs::MAX_STATES`, `MAX_INPUTS`, `MAX_OUTPUTS`; the
/// runtime asserts at compile time that they agree, this crate knows nothing of the bus).
pub const MAX_STATES: u32 = 8;
/// See [`MAX_STATES`].
pub const MAX_INPUTS: u32 = 4;
/// See [`MAX_STATES`].
pub const MAX_OUTPUTS: u32 = 8;

/// The longest horizon N of a period (`t_final / period`), 1 000 000 intervals: 1000 s at
/// 1 kHz. A design holds each interval's discretization and gains (the X-Y tracker's about
/// 0.5 kB an interval, 500 MB at the bound), so the design refuses a longer one before it
/// allocates (`design::trajectory::common_final_time_ns`), and a decoded table with a longer
/// one is invalid.
pub const MAX_HORIZON: u32 = 1_000_000;

/// What every period of a table shares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableHeader {
    /// n, the number of states (1..=8).
    pub n_states: u32,
    /// m, the number of inputs (1..=4).
    pub n_inputs: u32,
    /// p, the number of outputs of the estimator arrays (0..=8; at least 1 when any period has an
    /// estimator).
    pub n_outputs: u32,
    /// Model preset name, e.g. `"xy-table"`.
    pub model: String,
    /// Hex blake3 of the model parameters and the design config (computed by the designer).
    pub design_hash: String,
    /// Final time shared by all periods, in nanoseconds; every period divides it.
    pub t_final_ns: u64,
    /// The program that wrote the table, e.g. `"controller 0.1.0"`.
    pub created_by: String,
}

/// What an estimator in the loop needs, per sampling interval `k = 0..N-1`, row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorTable {
    /// `Phi_k - H_k C_k`, N × n × n.
    pub phi_minus_hc: Vec<f64>,
    /// Predictor gains `H_k`, N × n × p.
    pub h: Vec<f64>,
    /// Input matrices `Gamma_k`, N × n × m (with an input delay: `Gamma0_k`, the input's over
    /// `[t_k + tau, t_{k+1})`).
    pub gamma: Vec<f64>,
    /// The previous input's `Gamma1_k` (over `[t_k, t_k + tau)`), N × n × m: the prediction
    /// adds `Gamma1_k (u_{k-1} - u0_{k-1})`; zeros without input delay (format version 2).
    pub gamma1: Vec<f64>,
    /// Output matrices `C_k`, N × p × n.
    pub c: Vec<f64>,
    /// The predictor's covariances `P_k` of `x_k - x^_k` (the estimate the tick at `t_k` uses,
    /// predicted before `y_k`; `P_0 = Sigma_0`), N × n × n, of the linearized model the design
    /// assumed; empty where the design has none (a table of format version 2 or older, an
    /// observer designed without a noise model) (format version 3).
    pub covariance: Vec<f64>,
}

/// The schedule of one sampling period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeriodTable {
    /// The sampling period, in nanoseconds.
    pub period_ns: u64,
    /// N, the number of intervals: `t_final_ns / period_ns`, or the number of `intervals_ns`
    /// of an unequally sampled period.
    pub horizon: u32,
    /// `K_k`, N × m × n, row-major per k.
    pub gain: Vec<f64>,
    /// `u_ff_k`, N × m.
    pub u_ff: Vec<f64>,
    /// `x_ref_k`, (N + 1) × n: includes the final reference state `x_ref_N`.
    pub x_ref: Vec<f64>,
    /// m × n regulator gain that holds `x_ref_N` after the final time.
    pub hold_gain: Vec<f64>,
    /// The input delay `tau` the period was designed for, in nanoseconds (`0 <= tau < period`):
    /// the input computed from the sample at `t_k` acts from `t_k + tau` (format version 2).
    pub input_delay_ns: u64,
    /// `K_u_k`, N × m × m, row-major per k: the gain on the previous input's deviation,
    /// `u_k = u_ff_k - K_k (x_k - x_ref_k) - K_u_k (u_{k-1} - u_ff_{k-1})`; zeros when
    /// `input_delay_ns = 0` (format version 2).
    pub gain_u: Vec<f64>,
    /// m × m: the hold gain's `K_u` block (zeros when `input_delay_ns = 0`).
    pub hold_gain_u: Vec<f64>,
    /// The estimator's arrays, when the design has an estimator in the loop.
    pub estimator: Option<EstimatorTable>,
    /// The sampling intervals `t_(k+1) - t_k` of an unequally sampled schedule (thesis (19c)),
    /// N of them, in nanoseconds, summing to the final time; `period_ns` is then the schedule's
    /// key and the interval of the hold after the final time. Empty: every interval is
    /// `period_ns` (format version 4; older tables are uniform).
    pub intervals_ns: Vec<u64>,
}

/// A whole gain table: the header and one schedule per period, by increasing period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GainTable {
    pub header: TableHeader,
    pub periods: Vec<PeriodTable>,
}

impl PeriodTable {
    /// `K_k`, the m×n row-major gain of interval `k` (n states, m inputs).
    ///
    /// # Panics
    /// If `k >= horizon` or the sizes are not the table's (never for a validated table with its
    /// header's sizes and `k < horizon`).
    #[inline]
    pub fn gain_at(&self, k: usize, n: usize, m: usize) -> &[f64] {
        let block = m * n;
        &self.gain[k * block..(k + 1) * block]
    }

    /// `K_u_k`, the m×m row-major gain on the previous input of interval `k`. Panics as
    /// [`Self::gain_at`].
    #[inline]
    pub fn gain_u_at(&self, k: usize, m: usize) -> &[f64] {
        let block = m * m;
        &self.gain_u[k * block..(k + 1) * block]
    }

    /// The input delay in seconds.
    pub fn input_delay_s(&self) -> f64 {
        self.input_delay_ns as f64 / 1e9
    }

    /// `u_ff_k`, the feed-forward of interval `k` (m inputs). Panics as [`Self::gain_at`].
    #[inline]
    pub fn u_ff_at(&self, k: usize, m: usize) -> &[f64] {
        &self.u_ff[k * m..(k + 1) * m]
    }

    /// `x_ref_k`, the reference state at step `k = 0..=N` (n states); `k = N` is the final
    /// reference. Panics if `k > horizon`.
    #[inline]
    pub fn x_ref_at(&self, k: usize, n: usize) -> &[f64] {
        &self.x_ref[k * n..(k + 1) * n]
    }

    /// The period in seconds.
    pub fn period_s(&self) -> f64 {
        self.period_ns as f64 / 1e9
    }

    /// Every interval is `period_ns` (no `intervals_ns`).
    pub fn is_uniform(&self) -> bool {
        self.intervals_ns.is_empty()
    }

    /// `t_k`, the instant of step `k = 0..=N` from the motion's start, ns (past `N`, the hold's
    /// steps of `period_ns`). O(k) for an unequally sampled schedule: set-up code (the runtime
    /// keeps the instants, `runtime::schedule`).
    pub fn time_ns(&self, k: usize) -> u64 {
        if self.is_uniform() {
            return (k as u64).saturating_mul(self.period_ns);
        }
        let n = self.intervals_ns.len();
        let head = self.intervals_ns[..k.min(n)]
            .iter()
            .fold(0u64, |a, &t| a.saturating_add(t));
        head.saturating_add((k.saturating_sub(n) as u64).saturating_mul(self.period_ns))
    }

    /// The instants `t_0..=t_N`, ns.
    pub fn times_ns(&self) -> Vec<u64> {
        let mut t = Vec::with_capacity(self.horizon as usize + 1);
        let mut now = 0u64;
        t.push(0);
        for k in 0..self.horizon as usize {
            now = now.saturating_add(self.interval_ns(k));
            t.push(now);
        }
        t
    }

    /// `t_(k+1) - t_k`, ns (`period_ns` past the end and for a uniform schedule).
    pub fn interval_ns(&self, k: usize) -> u64 {
        self.intervals_ns.get(k).copied().unwrap_or(self.period_ns)
    }

    /// The shortest interval, ns.
    pub fn shortest_interval_ns(&self) -> u64 {
        self.intervals_ns
            .iter()
            .copied()
            .min()
            .unwrap_or(self.period_ns)
    }
}

impl EstimatorTable {
    /// `P_k`, n×n row-major, where the table has the covariances. Panics if `k` is out of
    /// range of a table that has them.
    #[inline]
    pub fn covariance_at(&self, k: usize, n: usize) -> Option<&[f64]> {
        let block = n * n;
        (!self.covariance.is_empty()).then(|| &self.covariance[k * block..(k + 1) * block])
    }

    /// `Phi_k - H_k C_k`, n×n row-major. Panics if `k` is out of range.
    #[inline]
    pub fn phi_minus_hc_at(&self, k: usize, n: usize) -> &[f64] {
        let block = n * n;
        &self.phi_minus_hc[k * block..(k + 1) * block]
    }

    /// `H_k`, n×p row-major. Panics if `k` is out of range.
    #[inline]
    pub fn h_at(&self, k: usize, n: usize, p: usize) -> &[f64] {
        let block = n * p;
        &self.h[k * block..(k + 1) * block]
    }

    /// `Gamma_k`, n×m row-major. Panics if `k` is out of range.
    #[inline]
    pub fn gamma_at(&self, k: usize, n: usize, m: usize) -> &[f64] {
        let block = n * m;
        &self.gamma[k * block..(k + 1) * block]
    }

    /// `Gamma1_k`, n×m row-major. Panics if `k` is out of range.
    #[inline]
    pub fn gamma1_at(&self, k: usize, n: usize, m: usize) -> &[f64] {
        let block = n * m;
        &self.gamma1[k * block..(k + 1) * block]
    }

    /// `C_k`, p×n row-major. Panics if `k` is out of range.
    #[inline]
    pub fn c_at(&self, k: usize, p: usize, n: usize) -> &[f64] {
        let block = p * n;
        &self.c[k * block..(k + 1) * block]
    }
}

impl GainTable {
    /// The schedule of one period, if the table has it.
    pub fn period(&self, period_ns: u64) -> Option<&PeriodTable> {
        self.periods.iter().find(|p| p.period_ns == period_ns)
    }
}

#[cfg(test)]
mod tests {
    use crate::testing::{MS, sample};

    #[test]
    fn period_lookup_and_accessors_index_the_right_blocks() {
        let table = sample();
        assert!(table.period(75 * MS).is_none());
        let p = table.period(50 * MS).unwrap();
        assert_eq!(p.period_ns, 50 * MS);
        let (n, m, np) = (4, 2, 2);
        assert_eq!(p.gain_at(0, n, m), &p.gain[0..8]);
        assert_eq!(p.gain_at(19, n, m), &p.gain[152..160]);
        assert_eq!(p.gain_u_at(19, m), &p.gain_u[76..80]);
        assert_eq!(p.u_ff_at(3, m), &p.u_ff[6..8]);
        assert_eq!(p.x_ref_at(20, n), &p.x_ref[80..84]);
        let est = p.estimator.as_ref().unwrap();
        assert_eq!(est.phi_minus_hc_at(1, n), &est.phi_minus_hc[16..32]);
        assert_eq!(est.h_at(2, n, np), &est.h[16..24]);
        assert_eq!(est.gamma_at(2, n, m), &est.gamma[16..24]);
        assert_eq!(est.c_at(19, np, n), &est.c[152..160]);
        assert_eq!(table.period(100 * MS).unwrap().horizon, 10);
    }
}
