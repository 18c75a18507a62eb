//! The schedule a controller applies: per sampling interval `k`, the gain `K[k]`, the
//! feed-forward `u_ff[k]` and the reference state `x_ref[k]`, on a fixed period or on the
//! instants `t_k` of an unequally sampled table (thesis (19c), [`Schedule::time_ns`]; after the
//! last instant the hold goes on at the period).
//!
//! The law is `u_k = u_ff[k] - K[k] (x_k - x_ref[k]) - K_u[k] (u_(k-1) - u_ff_(k-1))`, clamped
//! to the actuator bounds; `K_u` (zero without input delay) acts on the previous tick's applied
//! input in the schedule's perturbation coordinates (a table designed for an input delay `tau`,
//! [`Schedule::input_delay_ns`]). Past the
//! last entry the last one holds (a constant set-point schedule has exactly one entry). The
//! design issues fill schedules with digital optimal gains; here a constant-gain set-point
//! schedule from the config is enough to run.

use gain_table::GainTable;
use nalgebra::{SMatrix, SVector};

/// A validated set-point schedule: `u = u_ff - K (x - x_ref)` on a fixed reference
/// (`[controller.schedule] kind = "setpoint"`).
#[derive(Debug, Clone, PartialEq)]
pub struct SetpointConfig {
    pub x_ref: Vec<f64>,
    pub u_ff: Vec<f64>,
    /// Row-major, `n_inputs x n_states`.
    pub gain: Vec<Vec<f64>>,
}

/// One sampling interval of a schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduleEntry<const NX: usize, const NU: usize> {
    pub gain: SMatrix<f64, NU, NX>,
    /// `K_u`, the gain on the previous input's deviation `u_(k-1) - u_ff_(k-1)` (zero without
    /// input delay).
    pub gain_u: SMatrix<f64, NU, NU>,
    pub u_ff: SVector<f64, NU>,
    pub x_ref: SVector<f64, NX>,
}

/// One interval of the linearized compensator \[28a\]: with `p` outputs, `h` and `c` are padded
/// to `NX` (zero columns of `h`, zero rows of `c`), so the tick stays fixed-size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorEntry<const NX: usize, const NU: usize> {
    /// `Phi_k - H_k C_k`.
    pub a: SMatrix<f64, NX, NX>,
    /// `H_k`, the predictor gain.
    pub h: SMatrix<f64, NX, NX>,
    /// `Gamma_k` (with an input delay `Gamma0_k`, the input's from `t_k + tau`).
    pub gamma: SMatrix<f64, NX, NU>,
    /// `Gamma1_k`, the previous input's over `[t_k, t_k + tau)` (zero without input delay).
    pub gamma1: SMatrix<f64, NX, NU>,
    /// `C_k`.
    pub c: SMatrix<f64, NX, NX>,
}

/// The compensator's matrices per interval (past the end, the last holds).
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator<const NX: usize, const NU: usize> {
    /// Number of outputs it reads.
    pub p: usize,
    pub entries: Vec<EstimatorEntry<NX, NU>>,
}

impl<const NX: usize, const NU: usize> Estimator<NX, NU> {
    pub fn entry(&self, k: u64) -> &EstimatorEntry<NX, NU> {
        let last = self.entries.len() - 1;
        &self.entries[usize::try_from(k).map_or(last, |k| k.min(last))]
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Schedule<const NX: usize, const NU: usize> {
    /// The key of the schedule (the table's period), and its interval where `times_ns` has none.
    period_ns: u64,
    /// The instants `t_0 = 0 .. t_N` of an unequally sampled schedule, ns from the motion's
    /// start; empty: `t_k = k period_ns`.
    times_ns: Vec<u64>,
    /// The input delay the schedule was designed for (0: none).
    input_delay_ns: u64,
    table_id: u64,
    entries: Vec<ScheduleEntry<NX, NU>>,
    /// Input that holds the plant at the first reference state (used by the approach).
    hold_u: SVector<f64, NU>,
    /// The linearized compensator of an LQG table: the law then acts on the estimate.
    estimator: Option<Estimator<NX, NU>>,
    /// No feedback: the law reads no output.
    open_loop: bool,
    /// The outer force loop of a soft-contact force design ([`crate::force`]).
    force_loop: Option<crate::force::ForceLoop<NX>>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScheduleError {
    #[error("a schedule needs at least one entry")]
    Empty,
    #[error("the period must be positive")]
    ZeroPeriod,
    #[error("entry {k}: {what} is not finite")]
    NonFinite { k: usize, what: &'static str },
    #[error("the gain table has no period of {period_ms} ms (it has {have})")]
    NoSuchPeriod { period_ms: f64, have: String },
    #[error(
        "unequal instants must start at 0, increase, and be one per entry: {instants} instants for {entries} entries"
    )]
    BadInstants { entries: usize, instants: usize },
    #[error("the gain table is for {found} (n = {n}, m = {m}), the controller runs {expected}")]
    TableModel {
        expected: String,
        found: String,
        n: u32,
        m: u32,
    },
}

impl<const NX: usize, const NU: usize> Schedule<NX, NU> {
    pub fn new(
        period_ns: u64,
        entries: Vec<ScheduleEntry<NX, NU>>,
        hold_u: SVector<f64, NU>,
    ) -> Result<Self, ScheduleError> {
        if entries.is_empty() {
            return Err(ScheduleError::Empty);
        }
        if period_ns == 0 {
            return Err(ScheduleError::ZeroPeriod);
        }
        for (k, e) in entries.iter().enumerate() {
            let finite = |s: &[f64]| s.iter().all(|v| v.is_finite());
            if !finite(e.gain.as_slice()) || !finite(e.gain_u.as_slice()) {
                return Err(ScheduleError::NonFinite {
                    k,
                    what: "the gain",
                });
            }
            if !finite(e.u_ff.as_slice()) {
                return Err(ScheduleError::NonFinite {
                    k,
                    what: "the feed-forward",
                });
            }
            if !finite(e.x_ref.as_slice()) {
                return Err(ScheduleError::NonFinite {
                    k,
                    what: "the reference",
                });
            }
        }
        let table_id = content_id(period_ns, &entries);
        Ok(Self {
            times_ns: Vec::new(),
            input_delay_ns: 0,
            estimator: None,
            open_loop: false,
            force_loop: None,
            period_ns,
            table_id,
            entries,
            hold_u,
        })
    }

    /// The schedule of one period of a gain table: its `N` intervals, then the hold entry
    /// (`x_ref[N]` with the table's hold gain and no feed-forward) for after the final time.
    pub fn from_table(
        table: &GainTable,
        model: &str,
        period_ns: u64,
    ) -> Result<Self, ScheduleError> {
        let h = &table.header;
        if h.model != model || h.n_states as usize != NX || h.n_inputs as usize != NU {
            return Err(ScheduleError::TableModel {
                expected: format!("{model} (n = {NX}, m = {NU})"),
                found: h.model.clone(),
                n: h.n_states,
                m: h.n_inputs,
            });
        }
        let p = table
            .period(period_ns)
            .ok_or_else(|| ScheduleError::NoSuchPeriod {
                period_ms: period_ns as f64 * 1e-6,
                have: table
                    .periods
                    .iter()
                    .map(|p| format!("{} ms", p.period_ns as f64 * 1e-6))
                    .collect::<Vec<_>>()
                    .join(", "),
            })?;
        let n = p.horizon as usize;
        let mut entries = Vec::with_capacity(n + 1);
        for k in 0..n {
            entries.push(ScheduleEntry {
                gain: SMatrix::from_row_slice(p.gain_at(k, NX, NU)),
                gain_u: SMatrix::from_row_slice(p.gain_u_at(k, NU)),
                u_ff: SVector::from_column_slice(p.u_ff_at(k, NU)),
                x_ref: SVector::from_column_slice(p.x_ref_at(k, NX)),
            });
        }
        entries.push(ScheduleEntry {
            gain: SMatrix::from_row_slice(&p.hold_gain),
            gain_u: SMatrix::from_row_slice(&p.hold_gain_u),
            u_ff: SVector::zeros(),
            x_ref: SVector::from_column_slice(p.x_ref_at(n, NX)),
        });
        let mut s = Self::new(period_ns, entries, SVector::zeros())?;
        s.input_delay_ns = p.input_delay_ns;
        if !p.is_uniform() {
            s.times_ns = p.times_ns();
        }
        if let Some(e) = &p.estimator {
            let np = h.n_outputs as usize;
            let mut est = Vec::with_capacity(n);
            for k in 0..n {
                let hk = e.h_at(k, NX, np);
                let ck = e.c_at(k, np, NX);
                est.push(EstimatorEntry {
                    a: SMatrix::from_row_slice(e.phi_minus_hc_at(k, NX)),
                    h: SMatrix::from_fn(|i, j| if j < np { hk[i * np + j] } else { 0.0 }),
                    gamma: SMatrix::from_row_slice(e.gamma_at(k, NX, NU)),
                    gamma1: SMatrix::from_row_slice(e.gamma1_at(k, NX, NU)),
                    c: SMatrix::from_fn(|i, j| if i < np { ck[i * NX + j] } else { 0.0 }),
                });
            }
            s.estimator = Some(Estimator {
                p: np,
                entries: est,
            });
        }
        // The table's design hash identifies it (first 64 bits; it covers the intervals).
        if let Ok(id) = u64::from_str_radix(h.design_hash.get(..16).unwrap_or(""), 16) {
            s.table_id = id;
        }
        Ok(s)
    }

    /// A constant-gain set-point schedule (validated config: sizes already checked).
    pub fn setpoint(period_ns: u64, c: &SetpointConfig) -> Result<Self, ScheduleError> {
        let gain = SMatrix::<f64, NU, NX>::from_fn(|r, col| c.gain[r][col]);
        let u_ff = SVector::<f64, NU>::from_iterator(c.u_ff.iter().copied());
        let x_ref = SVector::<f64, NX>::from_iterator(c.x_ref.iter().copied());
        Self::new(
            period_ns,
            vec![ScheduleEntry {
                gain,
                gain_u: SMatrix::zeros(),
                u_ff,
                x_ref,
            }],
            u_ff,
        )
    }

    /// The schedule's period: its key among a table's, and its interval (an unequally sampled
    /// one's after its last instant: [`Self::interval_ns`]).
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Every interval is the period.
    pub fn is_uniform(&self) -> bool {
        self.times_ns.is_empty()
    }

    /// `t_k`, ns from the motion's start: `k T`, or the table's instant (past the last, on at
    /// the period). Saturates at `u64::MAX`. No allocation.
    pub fn time_ns(&self, k: u64) -> u64 {
        let Some((&last, _)) = self.times_ns.split_last() else {
            return k.saturating_mul(self.period_ns);
        };
        let n = (self.times_ns.len() - 1) as u64;
        if k <= n {
            self.times_ns[k as usize]
        } else {
            last.saturating_add((k - n).saturating_mul(self.period_ns))
        }
    }

    /// `t_(k+1) - t_k`, ns.
    pub fn interval_ns(&self, k: u64) -> u64 {
        if self.is_uniform() {
            return self.period_ns;
        }
        // (At least 1: past u64::MAX ns the instants saturate.)
        (self.time_ns(k.saturating_add(1)) - self.time_ns(k)).max(1)
    }

    /// The first index whose instant is at or after `t_ns` (binary search; no allocation).
    pub fn index_at_or_after(&self, t_ns: u64) -> u64 {
        let Some(&last) = self.times_ns.last() else {
            return t_ns.div_ceil(self.period_ns);
        };
        let n = (self.times_ns.len() - 1) as u64;
        if t_ns <= last {
            self.times_ns.partition_point(|&t| t < t_ns) as u64
        } else {
            n + (t_ns - last).div_ceil(self.period_ns)
        }
    }

    /// The last index whose instant is at or before `t_ns`.
    pub fn index_at_or_before(&self, t_ns: u64) -> u64 {
        let Some(&last) = self.times_ns.last() else {
            return t_ns / self.period_ns;
        };
        let n = (self.times_ns.len() - 1) as u64;
        if t_ns < last {
            // times_ns[0] = 0 <= t_ns: at least one instant is at or before it.
            self.times_ns.partition_point(|&t| t <= t_ns) as u64 - 1
        } else {
            n + (t_ns - last) / self.period_ns
        }
    }

    /// The input delay `tau` the schedule was designed for, ns (0: the input acts at the
    /// sampling instant). A lock-step plant holds the previous input for it after each sample.
    pub fn input_delay_ns(&self) -> u64 {
        self.input_delay_ns
    }

    /// Identifier of the schedule's contents (carried in every command).
    pub fn table_id(&self) -> u64 {
        self.table_id
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Entry of interval `k`; past the end, the last entry holds.
    pub fn entry(&self, k: u64) -> &ScheduleEntry<NX, NU> {
        let last = self.entries.len() - 1;
        let i = usize::try_from(k).map_or(last, |k| k.min(last));
        &self.entries[i]
    }

    /// The same entries at unequal instants `t_0 = 0 < t_1 < .. < t_N`, ns, one per entry (the
    /// last is the hold entry's, the motion's end; a table's come with `from_table`).
    pub fn with_instants(mut self, times_ns: Vec<u64>) -> Result<Self, ScheduleError> {
        if times_ns.len() != self.entries.len()
            || times_ns.first() != Some(&0)
            || times_ns.windows(2).any(|w| w[1] <= w[0])
        {
            return Err(ScheduleError::BadInstants {
                entries: self.entries.len(),
                instants: times_ns.len(),
            });
        }
        self.times_ns = times_ns;
        Ok(self)
    }

    /// A compensator for the tests (a table's comes with `from_table`).
    #[cfg(test)]
    pub(crate) fn with_estimator(mut self, e: Estimator<NX, NU>) -> Self {
        self.estimator = Some(e);
        self
    }

    /// Fault injection for the tests (a validated schedule holds no NaN otherwise).
    #[cfg(test)]
    pub(crate) fn entries_mut(&mut self) -> &mut [ScheduleEntry<NX, NU>] {
        &mut self.entries
    }

    pub fn hold_input(&self) -> &SVector<f64, NU> {
        &self.hold_u
    }

    /// The same feed-forward and reference with no feedback and no estimator: the ideal input
    /// applied open loop (thesis LQG chapter, Fig. 9).
    pub fn open_loop(&self) -> Self {
        let entries = self
            .entries
            .iter()
            .map(|e| ScheduleEntry {
                gain: SMatrix::zeros(),
                gain_u: SMatrix::zeros(),
                ..*e
            })
            .collect();
        Self {
            entries,
            estimator: None,
            open_loop: true,
            force_loop: None,
            ..self.clone()
        }
    }

    pub fn estimator(&self) -> Option<&Estimator<NX, NU>> {
        self.estimator.as_ref()
    }

    /// The outer force loop applied before the law (set-up).
    pub fn with_force_loop(mut self, force_loop: crate::force::ForceLoop<NX>) -> Self {
        self.force_loop = Some(force_loop);
        self
    }

    pub fn force_loop(&self) -> Option<&crate::force::ForceLoop<NX>> {
        self.force_loop.as_ref()
    }

    /// How many outputs the law reads: the estimator's, the full state, or (open loop) any.
    pub fn n_outputs(&self) -> Option<usize> {
        if self.open_loop {
            return None;
        }
        Some(self.estimator.as_ref().map_or(NX, |e| e.p))
    }
}

/// FNV-1a over the period and every number of the schedule: a stable id of its contents.
fn content_id<const NX: usize, const NU: usize>(
    period_ns: u64,
    entries: &[ScheduleEntry<NX, NU>],
) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bits: u64| {
        for b in bits.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat(period_ns);
    for e in entries {
        for v in e.gain.iter().chain(e.u_ff.iter()).chain(e.x_ref.iter()) {
            eat(v.to_bits());
        }
        // Only a non-zero K_u enters (the ids of schedules without one are unchanged).
        if e.gain_u.iter().any(|v| *v != 0.0) {
            for v in e.gain_u.iter() {
                eat(v.to_bits());
            }
        }
    }
    h
}

/// `u = u_ff - K (x - x_ref) - K_u du_prev` with `du_prev = u_(k-1) - u_ff_(k-1)` (the previous
/// applied input's deviation), clamped to `[-u_max, u_max]` (a non-finite component comes out as
/// NaN, never clamped into a finite input: the tick trips on it). Returns the input and whether any
/// component was clamped.
pub fn control_law<const NX: usize, const NU: usize>(
    entry: &ScheduleEntry<NX, NU>,
    u_ff: &SVector<f64, NU>,
    x: &SVector<f64, NX>,
    du_prev: &SVector<f64, NU>,
    u_max: &SVector<f64, NU>,
) -> (SVector<f64, NU>, bool) {
    clamp(
        u_ff - entry.gain * (x - entry.x_ref) - entry.gain_u * du_prev,
        u_max,
    )
}

/// `u` clamped to `|u_i| <= u_max_i`, and whether a component was; a component that is not
/// finite becomes NaN (the caller trips on it).
pub fn clamp<const NU: usize>(
    mut u: SVector<f64, NU>,
    u_max: &SVector<f64, NU>,
) -> (SVector<f64, NU>, bool) {
    let mut saturated = false;
    for i in 0..NU {
        let b = u_max[i];
        if !u[i].is_finite() {
            // Never clamp an infinity into a finite input: the caller sees NaN and trips.
            u[i] = f64::NAN;
        } else if u[i] > b {
            u[i] = b;
            saturated = true;
        } else if u[i] < -b {
            u[i] = -b;
            saturated = true;
        }
    }
    (u, saturated)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2x4, Vector2, Vector4};

    fn entry() -> ScheduleEntry<4, 2> {
        ScheduleEntry {
            gain: Matrix2x4::new(10.0, 0.0, 1.0, 0.0, 0.0, 20.0, 0.0, 2.0),
            gain_u: SMatrix::zeros(),
            u_ff: Vector2::new(0.5, -0.5),
            x_ref: Vector4::new(1.0, 2.0, 0.0, 0.0),
        }
    }

    #[test]
    fn law_is_feedforward_minus_gain_times_error() {
        let e = entry();
        let x = Vector4::new(1.1, 1.9, 0.2, -0.1);
        let (u, sat) = control_law(
            &e,
            &e.u_ff,
            &x,
            &Vector2::zeros(),
            &Vector2::new(100.0, 100.0),
        );
        // u1 = 0.5 - (10*0.1 + 1*0.2) = -0.7; u2 = -0.5 - (20*(-0.1) + 2*(-0.1)) = 1.7
        assert!(
            (u[0] + 0.7).abs() < 1e-12 && (u[1] - 1.7).abs() < 1e-12,
            "{u}"
        );
        assert!(!sat);
    }

    #[test]
    fn law_subtracts_k_u_times_the_previous_inputs_deviation() {
        let mut e = entry();
        e.gain_u = nalgebra::Matrix2::new(0.5, 0.0, 0.25, -1.0);
        let x = Vector4::new(1.1, 1.9, 0.2, -0.1);
        let du = Vector2::new(2.0, 1.0);
        let (u, _) = control_law(&e, &e.u_ff, &x, &du, &Vector2::new(100.0, 100.0));
        // Today's law (-0.7, 1.7) minus K_u du = (1.0, 0.5 - 1.0).
        assert!(
            (u[0] + 1.7).abs() < 1e-12 && (u[1] - 2.2).abs() < 1e-12,
            "{u}"
        );
    }

    #[test]
    fn from_table_reads_k_u_and_the_input_delay() {
        let mut p = gain_table::PeriodTable {
            period_ns: 100_000_000,
            horizon: 2,
            gain: vec![1.0; 16],
            u_ff: vec![0.0; 4],
            x_ref: vec![0.0; 12],
            hold_gain: vec![2.0; 8],
            input_delay_ns: 0,
            gain_u: vec![0.0; 8],
            hold_gain_u: vec![0.0; 4],
            estimator: None,
            intervals_ns: Vec::new(),
        };
        let table = |p: &gain_table::PeriodTable| test_table(200_000_000, p.clone());
        let s = Schedule::<4, 2>::from_table(&table(&p), "xy-table", 100_000_000).unwrap();
        assert_eq!(s.input_delay_ns(), 0);
        assert_eq!(s.entry(0).gain_u, SMatrix::<f64, 2, 2>::zeros());
        p.input_delay_ns = 8_000_000;
        p.gain_u = (0..8).map(f64::from).collect();
        p.hold_gain_u = vec![9.0, 8.0, 7.0, 6.0];
        let s = Schedule::<4, 2>::from_table(&table(&p), "xy-table", 100_000_000).unwrap();
        assert_eq!(s.input_delay_ns(), 8_000_000);
        assert_eq!(
            s.entry(1).gain_u,
            nalgebra::Matrix2::new(4.0, 5.0, 6.0, 7.0)
        );
        assert_eq!(
            s.entry(2).gain_u,
            nalgebra::Matrix2::new(9.0, 8.0, 7.0, 6.0)
        );
    }

    /// An xy-table table (n = 4, m = 2) of one period ending at `t_final_ns`.
    fn test_table(t_final_ns: u64, period: gain_table::PeriodTable) -> GainTable {
        GainTable {
            header: gain_table::TableHeader {
                n_states: 4,
                n_inputs: 2,
                n_outputs: 0,
                model: "xy-table".into(),
                design_hash: "00".repeat(32),
                t_final_ns,
                created_by: "test".into(),
            },
            periods: vec![period],
        }
    }

    /// A table period sampled at 20 ms over the first 0.2 s, then 100 ms up to 1 s.
    pub(crate) fn unequal_table() -> GainTable {
        let mut intervals_ns = vec![20_000_000u64; 10];
        intervals_ns.extend([100_000_000u64; 8]);
        let n = intervals_ns.len();
        test_table(
            1_000_000_000,
            gain_table::PeriodTable {
                period_ns: 100_000_000,
                horizon: n as u32,
                gain: vec![1.0; n * 8],
                u_ff: vec![0.0; n * 2],
                x_ref: (0..(n + 1) * 4).map(|i| i as f64).collect(),
                hold_gain: vec![2.0; 8],
                input_delay_ns: 0,
                gain_u: vec![0.0; n * 4],
                hold_gain_u: vec![0.0; 4],
                estimator: None,
                intervals_ns,
            },
        )
    }

    #[test]
    fn an_unequally_sampled_table_gives_its_instants_and_the_period_after_them() {
        const MS: u64 = 1_000_000;
        let table = unequal_table();
        table.validate().unwrap();
        let s = Schedule::<4, 2>::from_table(&table, "xy-table", 100 * MS).unwrap();
        assert!(!s.is_uniform());
        assert_eq!(s.len(), 19);
        let expect = |k: u64| {
            if k <= 10 {
                k * 20 * MS
            } else {
                200 * MS + (k - 10) * 100 * MS
            }
        };
        for k in 0..25 {
            assert_eq!(s.time_ns(k), expect(k), "k = {k}");
            assert_eq!(s.interval_ns(k), expect(k + 1) - expect(k), "k = {k}");
            assert_eq!(s.index_at_or_after(expect(k)), k);
            assert_eq!(s.index_at_or_before(expect(k)), k);
            assert_eq!(s.index_at_or_after(expect(k) + 1), k + 1);
            assert_eq!(s.index_at_or_before(expect(k + 1) - 1), k);
        }
        assert_eq!(s.time_ns(u64::MAX), u64::MAX, "saturates");
        let entries = vec![*s.entry(0); 3];
        let plain = || Schedule::<4, 2>::new(100 * MS, entries.clone(), SVector::zeros()).unwrap();
        for bad in [vec![0, 5], vec![1, 2, 3], vec![0, 2, 2]] {
            assert!(matches!(
                plain().with_instants(bad),
                Err(ScheduleError::BadInstants { .. })
            ));
        }
        assert_eq!(
            plain().with_instants(vec![0, 5, 9]).unwrap().time_ns(3),
            9 + 100 * MS
        );
        // The same schedule uniform: k T.
        let mut uniform = table.clone();
        let p = &mut uniform.periods[0];
        p.intervals_ns.clear();
        p.horizon = 10;
        p.gain.truncate(80);
        p.u_ff.truncate(20);
        p.x_ref.truncate(44);
        p.gain_u.truncate(40);
        uniform.validate().unwrap();
        let u = Schedule::<4, 2>::from_table(&uniform, "xy-table", 100 * MS).unwrap();
        assert!(u.is_uniform());
        assert_eq!((u.time_ns(7), u.interval_ns(7)), (700 * MS, 100 * MS));
        assert_eq!(
            (
                u.index_at_or_after(650 * MS),
                u.index_at_or_before(650 * MS)
            ),
            (7, 6)
        );
    }

    #[test]
    fn law_clamps_to_the_bounds_and_says_so() {
        let e = entry();
        let bounds = Vector2::new(25.0, 9.0);
        let (u, sat) = control_law(
            &e,
            &e.u_ff,
            &Vector4::new(-100.0, 100.0, 0.0, 0.0),
            &Vector2::zeros(),
            &bounds,
        );
        assert_eq!(u, Vector2::new(25.0, -9.0));
        assert!(sat);
        let (u, sat) = control_law(
            &e,
            &e.u_ff,
            &Vector4::new(100.0, -100.0, 0.0, 0.0),
            &Vector2::zeros(),
            &bounds,
        );
        assert_eq!(u, Vector2::new(-25.0, 9.0));
        assert!(sat);
    }

    #[test]
    fn past_the_end_the_last_entry_holds() {
        let mut e2 = entry();
        e2.x_ref[0] = 3.0;
        let s = Schedule::new(1_000_000, vec![entry(), e2], Vector2::zeros()).unwrap();
        assert_eq!(s.entry(0).x_ref[0], 1.0);
        assert_eq!(s.entry(1).x_ref[0], 3.0);
        assert_eq!(s.entry(u64::MAX).x_ref[0], 3.0);
        assert_ne!(
            s.table_id(),
            Schedule::new(1_000_000, vec![entry()], Vector2::zeros())
                .unwrap()
                .table_id()
        );
    }

    #[test]
    fn refuses_empty_zero_period_and_non_finite() {
        assert_eq!(
            Schedule::<4, 2>::new(1, vec![], Vector2::zeros()),
            Err(ScheduleError::Empty)
        );
        assert_eq!(
            Schedule::new(0, vec![entry()], Vector2::zeros()),
            Err(ScheduleError::ZeroPeriod)
        );
        let mut bad = entry();
        bad.gain[(1, 3)] = f64::NAN;
        assert_eq!(
            Schedule::new(1, vec![entry(), bad], Vector2::zeros()),
            Err(ScheduleError::NonFinite {
                k: 1,
                what: "the gain"
            })
        );
    }
}
