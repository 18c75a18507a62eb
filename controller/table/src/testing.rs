//! Test fixtures: a sample table (n = 4, m = 2, p = 2; periods 50 ms with an estimator and
//! 100 ms), a file around a payload, and a temporary directory.

use crate::codec::{FORMAT_VERSION, MAGIC};
use crate::types::{EstimatorTable, GainTable, PeriodTable, TableHeader};
use std::path::PathBuf;

pub(crate) const N_STATES: u32 = 4;
pub(crate) const N_INPUTS: u32 = 2;
pub(crate) const N_OUTPUTS: u32 = 2;
pub(crate) const MS: u64 = 1_000_000;
pub(crate) const T_FINAL_NS: u64 = 1_000 * MS;

/// `len` distinct finite numbers in [-1, 1), different for each `seed`.
pub(crate) fn values(len: u64, seed: u64) -> Vec<f64> {
    (0..len)
        .map(|i| (((i * 7919 + seed * 104_729) % 2000) as f64) / 1000.0 - 1.0)
        .collect()
}

pub(crate) fn period(period_ns: u64, with_estimator: bool, seed: u64) -> PeriodTable {
    let (n, m, p) = (
        u64::from(N_STATES),
        u64::from(N_INPUTS),
        u64::from(N_OUTPUTS),
    );
    let big_n = T_FINAL_NS / period_ns;
    PeriodTable {
        period_ns,
        horizon: big_n as u32,
        gain: values(big_n * m * n, seed),
        u_ff: values(big_n * m, seed + 1),
        x_ref: values((big_n + 1) * n, seed + 2),
        hold_gain: values(m * n, seed + 3),
        input_delay_ns: period_ns / 10,
        gain_u: values(big_n * m * m, seed + 8),
        hold_gain_u: values(m * m, seed + 9),
        estimator: with_estimator.then(|| EstimatorTable {
            phi_minus_hc: values(big_n * n * n, seed + 4),
            h: values(big_n * n * p, seed + 5),
            gamma: values(big_n * n * m, seed + 6),
            gamma1: values(big_n * n * m, seed + 10),
            c: values(big_n * p * n, seed + 7),
            covariance: values(big_n * n * n, seed + 11),
        }),
        intervals_ns: Vec::new(),
    }
}

/// [`sample`] with its 100 ms period sampled unequally: 20 ms intervals over the first 0.2 s,
/// then 100 ms (N = 18).
pub(crate) fn unequally_sampled() -> GainTable {
    let mut t = sample();
    let mut intervals = vec![20 * MS; 10];
    intervals.extend([100 * MS; 8]);
    let mut p = period(100 * MS, false, 30);
    let (n, m) = (u64::from(N_STATES), u64::from(N_INPUTS));
    let big_n = intervals.len() as u64;
    p.horizon = big_n as u32;
    p.gain = values(big_n * m * n, 31);
    p.u_ff = values(big_n * m, 32);
    p.x_ref = values((big_n + 1) * n, 33);
    p.gain_u = values(big_n * m * m, 34);
    p.input_delay_ns = 2 * MS;
    p.intervals_ns = intervals;
    t.periods[1] = p;
    t
}

/// n = 4, m = 2, p = 2; periods 50 ms (N = 20, with an estimator) and 100 ms (N = 10).
pub(crate) fn sample() -> GainTable {
    GainTable {
        header: TableHeader {
            n_states: N_STATES,
            n_inputs: N_INPUTS,
            n_outputs: N_OUTPUTS,
            model: "xy-table".to_owned(),
            design_hash: blake3::hash(b"test design").to_hex().to_string(),
            t_final_ns: T_FINAL_NS,
            created_by: "controller test".to_owned(),
        },
        periods: vec![period(50 * MS, true, 10), period(100 * MS, false, 20)],
    }
}

/// A file around `payload` with a correct header (length and checksum).
pub(crate) fn wrap(payload: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::new();
    bytes.extend_from_slice(&MAGIC);
    bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
    bytes.extend_from_slice(payload);
    bytes
}

pub(crate) fn raw_payload(table: &GainTable) -> Vec<u8> {
    bincode::serde::encode_to_vec(table, bincode::config::standard()).unwrap()
}

/// A fresh directory under the system temp dir, removed on drop.
pub(crate) struct TempDir(pub(crate) PathBuf);
impl TempDir {
    pub(crate) fn new(name: &str) -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        let dir = std::env::temp_dir().join(format!(
            "controller-table-{name}-{}-{nanos}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
