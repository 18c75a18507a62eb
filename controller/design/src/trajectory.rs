//! Reference trajectories: samples of a reference state `x_r(t)` (thesis (22), (30)) and of an
//! input `u(t)`, their interpolation and time scaling, the minimum-jerk point-to-point reference
//! for the X-Y robot, the common final time of a set of sampling periods, and the text of the
//! trajectory file every tool reads and writes.
//!
//! The digital tracker (27) needs `x_r(t)` at any instant of `[t_0, t_f]` (the integrals (28)),
//! not only at the samples: [`Trajectory::state_at`] interpolates. Its final time must be a
//! multiple of the sampling time ((21), (38)); section 3.3 time-scales the reference "such that
//! the final time of the time-scaled trajectory equals the nearest multiple higher than the
//! original final time": [`common_final_time_ns`] and [`Trajectory::time_scaled`].
//!
//! # State layout
//!
//! A state with an even number `n` of entries is taken as `[positions..., velocities...]`: the
//! first `n/2` are positions, the next `n/2` their time derivatives, in the same order (the X-Y
//! robot (30): `x_p, y_p, x_p', y_p'`; the arms: `q1, q2, q1', q2'`; the linear motor:
//! `x1, x2, x1', x2'`). Positions are then interpolated by cubic Hermite interpolation with the
//! velocity states as their slopes, velocities linearly, and time scaling divides the velocities
//! by the stretch factor. A state with an odd number of entries is interpolated linearly and only
//! its time axis is stretched.
//!
//! # Modules
//!
//! - here: the type, its interpolation, time scaling and validation;
//! - [`csv`]: the trajectory file's text, to and from a string, and reading a file (writing one is
//!   the writers' own: the design crate writes no file);
//! - [`quintic`]: the minimum-jerk point-to-point reference and its shortest duration;
//! - [`final_time`]: the common final time of a set of sampling periods.

pub mod csv;
pub mod final_time;
pub mod quintic;

pub use csv::{MAGIC, ReadError};
pub use final_time::{TimeGridError, common_final_time_ns};
pub use quintic::{
    QUINTIC_PEAK_ACCELERATION, QUINTIC_PEAK_SPEED, quintic_min_duration_s, quintic_point_to_point,
};

use plant_model::config::Preset;

/// Why a trajectory is not one the file format allows ([`Trajectory::validate`]).
#[derive(Debug, thiserror::Error)]
#[error("invalid trajectory: {0}")]
pub struct InvalidTrajectory(pub String);

/// What a trajectory belongs to, from its file header.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryMeta {
    /// The model's preset name (`xy-table`, ...).
    pub model: String,
    /// Hexadecimal hash of the model the trajectory was computed for.
    pub model_hash: String,
    /// Input bounds, `|u_i| <= bounds[i]`, one per input (SI units of the input).
    pub bounds: Vec<f64>,
}

impl TrajectoryMeta {
    /// The meta of a trajectory for `preset`'s model: its name and input bounds.
    pub fn for_preset(preset: Preset, model_hash: impl Into<String>) -> Self {
        Self {
            model: preset.name().to_string(),
            model_hash: model_hash.into(),
            bounds: preset.input_bounds(),
        }
    }
}

/// Samples of a reference state trajectory `x_r(t)` and of an input `u(t)`.
///
/// `t_s[k]` (s) is the time of sample `k`, `x[k]` its state (`n` entries, see the module's state
/// layout), `u[k]` its input (`m` entries; zeros when the trajectory has no input).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub t_s: Vec<f64>,
    pub x: Vec<Vec<f64>>,
    pub u: Vec<Vec<f64>>,
    pub meta: TrajectoryMeta,
}

/// What a reader expects of a trajectory file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Expect {
    /// The model name the header must carry, if any.
    pub model: Option<String>,
    /// The model hash the header must carry, if any.
    pub model_hash: Option<String>,
    pub n_states: usize,
    pub n_inputs: usize,
    /// The bounds the header must carry, if any (compared exactly).
    pub bounds: Option<Vec<f64>>,
}

impl Expect {
    /// Expect a trajectory of `preset`'s model: its name, its state and input counts (without
    /// the states options such as backlash add) and its input bounds.
    pub fn for_preset(preset: Preset, model_hash: Option<String>) -> Self {
        Self {
            model: Some(preset.name().to_string()),
            model_hash,
            n_states: preset.n_states(),
            n_inputs: preset.n_inputs(),
            bounds: Some(preset.input_bounds()),
        }
    }
}

/// The number of positions if a state of `n` entries has the `[positions, velocities]` layout.
fn position_count(n: usize) -> Option<usize> {
    (n >= 2 && n.is_multiple_of(2)).then_some(n / 2)
}

fn is_hex(s: &str) -> bool {
    !s.is_empty() && s.bytes().all(|b| b.is_ascii_hexdigit())
}

impl Trajectory {
    /// Number of states `n` (of the first sample; 0 without samples).
    pub fn n_states(&self) -> usize {
        self.x.first().map_or(0, Vec::len)
    }

    /// Number of inputs `m` (of the first sample; 0 without samples).
    pub fn n_inputs(&self) -> usize {
        self.u.first().map_or(0, Vec::len)
    }

    /// Time from the first to the last sample (s); 0 without samples.
    pub fn duration_s(&self) -> f64 {
        match (self.t_s.first(), self.t_s.last()) {
            (Some(first), Some(last)) => last - first,
            _ => 0.0,
        }
    }

    /// The reference state at `t_s` (s), interpolated; see [`Trajectory::state_at_into`].
    pub fn state_at(&self, t_s: f64) -> Vec<f64> {
        let mut out = vec![0.0; self.n_states()];
        self.state_at_into(t_s, &mut out);
        out
    }

    /// Write the reference state at `t_s` (s) into `out`, without allocating.
    ///
    /// With the `[positions, velocities]` layout (even `n`), positions by cubic Hermite
    /// interpolation on the velocity states, velocities linearly; otherwise linearly. Exact at
    /// the samples; before the first sample the first, after the last the last; a NaN time gives
    /// NaN states.
    ///
    /// # Panics
    ///
    /// If the trajectory has no samples, `x` and `t_s` differ in length, or `out.len()` is not
    /// the number of states. Times must increase (as [`Trajectory::validate`] checks).
    pub fn state_at_into(&self, t_s: f64, out: &mut [f64]) {
        assert!(
            !self.t_s.is_empty() && self.x.len() == self.t_s.len(),
            "state_at on a trajectory with {} times and {} states",
            self.t_s.len(),
            self.x.len()
        );
        let n = self.n_states();
        assert_eq!(out.len(), n, "state_at_into: out has the wrong length");
        let last = self.t_s.len() - 1;
        if t_s.is_nan() {
            out.fill(f64::NAN);
            return;
        }
        if t_s <= self.t_s[0] {
            out.copy_from_slice(&self.x[0]);
            return;
        }
        if t_s >= self.t_s[last] {
            out.copy_from_slice(&self.x[last]);
            return;
        }
        // t_s[0] < t_s < t_s[last]: the segment [t_s[k], t_s[k + 1]) holding t_s.
        let k = self.t_s.partition_point(|&s| s <= t_s) - 1;
        let (t0, t1) = (self.t_s[k], self.t_s[k + 1]);
        let (x0, x1) = (&self.x[k], &self.x[k + 1]);
        let h = t1 - t0;
        let tau = (t_s - t0) / h;
        match position_count(n) {
            Some(np) => {
                let tau2 = tau * tau;
                let tau3 = tau2 * tau;
                let h00 = 2.0 * tau3 - 3.0 * tau2 + 1.0;
                let h10 = tau3 - 2.0 * tau2 + tau;
                let h01 = -2.0 * tau3 + 3.0 * tau2;
                let h11 = tau3 - tau2;
                let (pos, vel) = out.split_at_mut(np);
                for (i, p) in pos.iter_mut().enumerate() {
                    *p = h00 * x0[i] + h10 * h * x0[np + i] + h01 * x1[i] + h11 * h * x1[np + i];
                }
                for (i, v) in vel.iter_mut().enumerate() {
                    let j = np + i;
                    *v = x0[j] + tau * (x1[j] - x0[j]);
                }
            }
            None => {
                for (i, o) in out.iter_mut().enumerate() {
                    *o = x0[i] + tau * (x1[i] - x0[i]);
                }
            }
        }
    }

    /// The same path traversed in `new_duration_s` (s): times stretched by
    /// `s = new_duration_s / duration_s()` (the last sample exactly at `t_0 + new_duration_s`),
    /// velocity states divided by `s` (`[positions, velocities]` layout only).
    ///
    /// The inputs are kept as they are: those of a time-scaled trajectory are no longer
    /// consistent with the dynamics (they would produce the original, unscaled motion) and are
    /// kept only for reference; a design recomputes them. The meta is kept.
    ///
    /// # Panics
    ///
    /// If `new_duration_s` is not positive and finite or the trajectory has no positive duration.
    pub fn time_scaled(&self, new_duration_s: f64) -> Trajectory {
        assert!(
            new_duration_s.is_finite() && new_duration_s > 0.0,
            "time_scaled: the new duration must be positive and finite, got {new_duration_s}"
        );
        let old_s = self.duration_s();
        assert!(
            old_s > 0.0,
            "time_scaled: the trajectory has no positive duration ({old_s} s)"
        );
        let s = new_duration_s / old_s;
        let t0 = self.t_s[0];
        let mut t_s: Vec<f64> = self.t_s.iter().map(|&t| t0 + (t - t0) * s).collect();
        if let Some(last) = t_s.last_mut() {
            *last = t0 + new_duration_s;
        }
        let mut x = self.x.clone();
        if let Some(np) = position_count(self.n_states()) {
            for row in &mut x {
                for v in &mut row[np..] {
                    *v /= s;
                }
            }
        }
        Trajectory {
            t_s,
            x,
            u: self.u.clone(),
            meta: self.meta.clone(),
        }
    }

    /// Check everything the file format requires: the meta (non-empty model, hexadecimal hash,
    /// one non-negative bound per input), at least 2 samples, the first at 0, times strictly
    /// increasing, rows of `n >= 1` states and `m` inputs, all finite, inputs within the bounds.
    pub fn validate(&self) -> Result<(), InvalidTrajectory> {
        let bad = |reason: String| Err(InvalidTrajectory(reason));
        let meta = &self.meta;
        if meta.model.is_empty() || meta.model.trim() != meta.model || meta.model.contains('\n') {
            return bad(format!(
                "model name {:?} is empty or has surrounding white space or a line break",
                meta.model
            ));
        }
        if !is_hex(&meta.model_hash) {
            return bad(format!(
                "model hash {:?} is not hexadecimal",
                meta.model_hash
            ));
        }
        if let Some(i) = meta.bounds.iter().position(|b| b.is_nan() || *b < 0.0) {
            return bad(format!(
                "bound {} is {}, not non-negative",
                i + 1,
                meta.bounds[i]
            ));
        }
        let n = self.n_states();
        let m = meta.bounds.len();
        if n == 0 {
            return bad("no states".into());
        }
        if self.x.len() != self.t_s.len() || self.u.len() != self.t_s.len() {
            return bad(format!(
                "{} times, {} states and {} inputs",
                self.t_s.len(),
                self.x.len(),
                self.u.len()
            ));
        }
        if self.t_s.len() < 2 {
            return bad(format!(
                "{} samples; a trajectory needs at least 2",
                self.t_s.len()
            ));
        }
        if self.t_s[0] != 0.0 {
            return bad(format!(
                "the first sample is at t_s = {}, not 0",
                self.t_s[0]
            ));
        }
        for (k, ((&t, x), u)) in self.t_s.iter().zip(&self.x).zip(&self.u).enumerate() {
            if !t.is_finite() || (k > 0 && t <= self.t_s[k - 1]) {
                return bad(format!(
                    "sample {k}: t_s = {t} is not finite or not after the previous sample"
                ));
            }
            if x.len() != n || u.len() != m {
                return bad(format!(
                    "sample {k}: {} states and {} inputs, expected {n} and {m}",
                    x.len(),
                    u.len()
                ));
            }
            if x.iter().chain(u).any(|v| !v.is_finite()) {
                return bad(format!("sample {k}: a value is not finite"));
            }
            for (j, (uj, bj)) in u.iter().zip(&meta.bounds).enumerate() {
                if uj.abs() > *bj {
                    return bad(format!(
                        "sample {k}: u{} = {uj} is beyond the bound {bj}",
                        j + 1
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    pub(super) fn xy_meta() -> TrajectoryMeta {
        TrajectoryMeta {
            model: "xy-table".into(),
            model_hash: "0123abcd".into(),
            bounds: vec![10.0, 10.0],
        }
    }

    /// Position, velocity and acceleration of the analytic quintic.
    pub(super) fn quintic(p0: f64, p1: f64, duration_s: f64, t_s: f64) -> (f64, f64, f64) {
        let tau = t_s / duration_s;
        let d = p1 - p0;
        let p = p0 + d * (10.0 * tau.powi(3) - 15.0 * tau.powi(4) + 6.0 * tau.powi(5));
        let v = d / duration_s * (30.0 * tau.powi(2) - 60.0 * tau.powi(3) + 30.0 * tau.powi(4));
        let a = d / duration_s.powi(2) * (60.0 * tau - 180.0 * tau.powi(2) + 120.0 * tau.powi(3));
        (p, v, a)
    }

    #[test]
    fn interpolation_is_exact_at_samples() {
        let tr = quintic_point_to_point(&[0.0, 0.1], &[0.6, 0.5], 0.6, 0.01);
        for (k, &t) in tr.t_s.iter().enumerate() {
            assert_eq!(tr.state_at(t), tr.x[k], "sample {k}");
        }
        let odd = Trajectory {
            t_s: vec![0.0, 0.3, 1.0],
            x: vec![
                vec![1.0, 2.0, 3.0],
                vec![0.1, 0.2, 0.3],
                vec![7.0, 8.0, 9.0],
            ],
            u: vec![vec![]; 3],
            meta: xy_meta(),
        };
        for (k, &t) in odd.t_s.iter().enumerate() {
            assert_eq!(odd.state_at(t), odd.x[k]);
        }
    }

    #[test]
    fn hermite_reproduces_the_quintic_between_samples() {
        let (d, t_f) = (0.6, 1.2);
        let tr = quintic_point_to_point(&[0.0], &[d], t_f, 0.01);
        let mut hermite_err: f64 = 0.0;
        let mut linear_err: f64 = 0.0;
        let mut t = 0.000_37;
        while t < t_f {
            let (p, _, _) = quintic(0.0, d, t_f, t);
            hermite_err = hermite_err.max((tr.state_at(t)[0] - p).abs());
            // What plain linear interpolation of the positions would give.
            let k = tr.t_s.partition_point(|&s| s <= t) - 1;
            let tau = (t - tr.t_s[k]) / (tr.t_s[k + 1] - tr.t_s[k]);
            let lin = tr.x[k][0] + tau * (tr.x[k + 1][0] - tr.x[k][0]);
            linear_err = linear_err.max((lin - p).abs());
            t += 0.001;
        }
        assert!(hermite_err < 1e-6, "Hermite error {hermite_err} m");
        assert!(
            linear_err > 1e-6,
            "linear error {linear_err} m: the check discriminates"
        );
    }

    #[test]
    fn odd_state_counts_interpolate_linearly() {
        let tr = Trajectory {
            t_s: vec![0.0, 1.0, 3.0],
            x: vec![
                vec![0.0, 10.0, -1.0],
                vec![1.0, 20.0, 1.0],
                vec![5.0, 0.0, 1.0],
            ],
            u: vec![vec![0.0]; 3],
            meta: xy_meta(),
        };
        assert_eq!(tr.state_at(0.5), vec![0.5, 15.0, 0.0]);
        assert_eq!(tr.state_at(2.0), vec![3.0, 10.0, 1.0]);
        // Time scaling stretches the time only.
        let scaled = tr.time_scaled(6.0);
        assert_eq!(scaled.t_s, vec![0.0, 2.0, 6.0]);
        assert_eq!(scaled.x, tr.x);
    }

    #[test]
    fn interpolation_clamps_outside_the_range() {
        let tr = quintic_point_to_point(&[0.0, 0.1], &[0.6, 0.5], 0.6, 0.01);
        assert_eq!(tr.state_at(-1.0), tr.x[0]);
        assert_eq!(tr.state_at(-1e-9), tr.x[0]);
        assert_eq!(tr.state_at(0.6 + 1e-9), *tr.x.last().unwrap());
        assert_eq!(tr.state_at(100.0), *tr.x.last().unwrap());
        assert!(tr.state_at(f64::NAN).iter().all(|v| v.is_nan()));
    }

    #[test]
    fn state_at_into_equals_state_at() {
        let tr = quintic_point_to_point(&[0.0, 0.1], &[0.6, 0.5], 0.6, 0.01);
        let mut out = [f64::NAN; 4];
        for t in [-0.1, 0.0, 0.004, 0.0137, 0.3, 0.3333, 0.599, 0.6, 0.7] {
            tr.state_at_into(t, &mut out);
            assert_eq!(out.to_vec(), tr.state_at(t), "t = {t}");
        }
        // Between samples the result is not simply a sample (the interpolation ran).
        tr.state_at_into(0.0137, &mut out);
        assert!(out[0] > tr.x[1][0] && out[0] < tr.x[2][0]);
    }

    #[test]
    fn time_scaled_stretches_time_and_scales_velocities() {
        let (d, old_s) = (0.6, 0.95);
        let mut tr = quintic_point_to_point(&[0.0, 0.0], &[d, d / 2.0], old_s, 0.01);
        for (k, u) in tr.u.iter_mut().enumerate() {
            *u = vec![k as f64 * 0.01, -1.0];
        }
        let new_s = common_final_time_ns(old_s, &[60_000_000, 100_000_000, 200_000_000]).unwrap()
            as f64
            / 1e9;
        assert_eq!(new_s, 1.2);
        let s = new_s / old_s;
        let sc = tr.time_scaled(new_s);
        assert_eq!(sc.duration_s(), 1.2);
        assert_eq!(*sc.t_s.last().unwrap(), 1.2);
        assert_eq!(sc.t_s.len(), tr.t_s.len());
        assert_eq!(sc.u, tr.u, "inputs are kept");
        assert_eq!(sc.meta, tr.meta);
        for k in 0..tr.t_s.len() {
            assert!((sc.t_s[k] - s * tr.t_s[k]).abs() < 1e-12);
            assert_eq!(sc.x[k][..2], tr.x[k][..2], "positions at sample {k}");
            for i in 2..4 {
                assert!(
                    (sc.x[k][i] - tr.x[k][i] / s).abs() < 1e-15,
                    "velocity at {k}"
                );
            }
        }
        // Between samples: positions at corresponding times equal, velocities scaled by 1/s.
        for t in [0.0123, 0.31, 0.5, 0.777, 0.949] {
            let (a, b) = (tr.state_at(t), sc.state_at(t * s));
            for i in 0..2 {
                assert!((a[i] - b[i]).abs() < 1e-12, "position {i} at {t}");
                assert!(
                    (a[2 + i] / s - b[2 + i]).abs() < 1e-12,
                    "velocity {i} at {t}"
                );
            }
        }
        // The last sample lands exactly on the new final time, even where `T s` rounds off it
        // (0.6 * (0.9 / 0.6) = 0.8999999999999999).
        let tr6 = quintic_point_to_point(&[0.0], &[0.6], 0.6, 0.01);
        for new_s in [0.9, 0.7, 1.2] {
            assert_eq!(*tr6.time_scaled(new_s).t_s.last().unwrap(), new_s);
        }
        // The scaled quintic is the quintic of the new duration.
        for t in [0.1, 0.6, 1.1] {
            let (p, v, _) = quintic(0.0, d, new_s, t);
            let x = sc.state_at(t);
            assert!(
                (x[0] - p).abs() < 1e-6 && (x[2] - v).abs() < 1e-3,
                "{t}: {x:?}"
            );
        }
    }

    #[test]
    fn meta_and_expect_for_a_preset() {
        let meta = TrajectoryMeta::for_preset(Preset::XyTable, "ab");
        assert_eq!(meta.model, "xy-table");
        assert_eq!(meta.bounds, Preset::XyTable.input_bounds());
        let e = Expect::for_preset(Preset::XyTable, Some("ab".into()));
        assert_eq!((e.n_states, e.n_inputs), (4, 2));
        let mut tr = quintic_point_to_point(&[0.0, 0.0], &[0.6, 0.0], 1.2, 0.1);
        tr.meta = meta;
        let back = Trajectory::parse_csv(Path::new("x.csv"), &tr.to_csv(), &e).unwrap();
        assert_eq!(back, tr);
    }
}
