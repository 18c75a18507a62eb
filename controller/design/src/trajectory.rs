//! Reference trajectories: samples of a reference state `x_r(t)` (thesis (22), (30)) and of an
//! input `u(t)`, their interpolation and time scaling, the minimum-jerk point-to-point reference
//! for the X-Y robot, the common final time of a set of sampling periods, and the trajectory file
//! every tool reads and writes.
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
//! # File format
//!
//! ```text
//! # robotctl trajectory v1
//! # model = xy-table
//! # model_hash = 0123abcd  (plant_model::presets::dynamics_hash: the nominal dynamics)
//! # bounds = 10,10
//! t_s,x1,x2,x3,x4,u1,u2
//! 0,0,0,0,0,0,0
//! 0.01,0.0000005,...
//! ```
//!
//! The first line is exactly `# robotctl trajectory v1`. Then the header lines `# key = value`,
//! each of `model`, `model_hash` (hexadecimal) and `bounds` (one non-negative bound per input,
//! comma-separated; `inf` for none) exactly once, in any order, no other key. Then the column
//! header `t_s,x1,...,xn,u1,...,um`, then one row per sample: the first at `t_s = 0`, times
//! strictly increasing, at least two rows, every value finite, every input within its bound
//! (`|u_i| <= bounds[i]`). Empty lines are ignored (except as the first line). Numbers are
//! written with Rust's shortest round-trip formatting, so writing and reading back is exact.

use plant_model::config::Preset;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The first line of every trajectory file.
pub const MAGIC: &str = "# robotctl trajectory v1";

/// Peak speed of the minimum-jerk quintic over a distance `d` in a time `T`: `15/8 d/T`
/// (at `t = T/2`).
pub const QUINTIC_PEAK_SPEED: f64 = 1.875;

/// Peak acceleration of the minimum-jerk quintic over a distance `d` in a time `T`:
/// `10/sqrt(3) d/T^2` (at `t/T = 1/2 -+ sqrt(3)/6`).
pub const QUINTIC_PEAK_ACCELERATION: f64 = 5.773_502_691_896_258;

#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    #[error("{file}: line {line}: {reason}")]
    Parse {
        file: PathBuf,
        line: usize,
        reason: String,
    },
    // The I/O error is in the message, not a `source`, so a chain printer does not repeat it.
    #[error("{file}: cannot read: {error}")]
    Read {
        file: PathBuf,
        error: std::io::Error,
    },
    #[error("{file}: cannot write: {source}")]
    Write {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: not written: {reason}")]
    Refused { file: PathBuf, reason: String },
    #[error("invalid trajectory: {0}")]
    Invalid(String),
    #[error("common final time: {0}")]
    TimeGrid(String),
}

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

/// The column header `t_s,x1,...,xn,u1,...,um`.
fn column_header(n: usize, m: usize) -> String {
    let mut s = String::from("t_s");
    for i in 1..=n {
        let _ = write!(s, ",x{i}");
    }
    for j in 1..=m {
        let _ = write!(s, ",u{j}");
    }
    s
}

/// The name of column `j` (0-based) for `n` states.
fn column_name(j: usize, n: usize) -> String {
    match j {
        0 => "t_s".to_string(),
        j if j <= n => format!("x{j}"),
        j => format!("u{}", j - n),
    }
}

fn join(values: &[f64]) -> String {
    let mut s = String::new();
    for (i, v) in values.iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        let _ = write!(s, "{v}");
    }
    s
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
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        let bad = |reason: String| Err(TrajectoryError::Invalid(reason));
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

    /// The trajectory file's text (see the module documentation). Not validated: see
    /// [`Trajectory::validate`] ([`Trajectory::write_file`] validates).
    pub fn to_csv(&self) -> String {
        let n = self.n_states();
        let m = self.n_inputs();
        let mut s = String::with_capacity(64 + self.t_s.len() * (1 + n + m) * 12);
        let _ = writeln!(s, "{MAGIC}");
        let _ = writeln!(s, "# model = {}", self.meta.model);
        let _ = writeln!(s, "# model_hash = {}", self.meta.model_hash);
        let _ = writeln!(s, "# bounds = {}", join(&self.meta.bounds));
        let _ = writeln!(s, "{}", column_header(n, m));
        for ((t, x), u) in self.t_s.iter().zip(&self.x).zip(&self.u) {
            let _ = write!(s, "{t}");
            for v in x.iter().chain(u) {
                let _ = write!(s, ",{v}");
            }
            s.push('\n');
        }
        s
    }

    /// Parse a trajectory file's text; `file` names it in errors. Refuses, naming the file and
    /// the line, everything the format (module documentation) does not allow and whatever does
    /// not match `expect`.
    pub fn parse_csv(
        file: &Path,
        text: &str,
        expect: &Expect,
    ) -> Result<Trajectory, TrajectoryError> {
        let err = |line: usize, reason: String| TrajectoryError::Parse {
            file: file.to_path_buf(),
            line,
            reason,
        };
        let (n, m) = (expect.n_states, expect.n_inputs);
        let last_line = text.lines().count().max(1);
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));

        match lines.next() {
            Some((_, l)) if l.trim_end() == MAGIC => {}
            Some((no, l)) => {
                return Err(err(
                    no,
                    format!("the first line is {l:?}, expected {MAGIC:?}"),
                ));
            }
            None => {
                return Err(err(
                    1,
                    format!("the file is empty, expected {MAGIC:?} on the first line"),
                ));
            }
        }

        let mut model: Option<(usize, String)> = None;
        let mut model_hash: Option<(usize, String)> = None;
        let mut bounds: Option<(usize, Vec<f64>)> = None;
        let mut header: Option<(usize, &str)> = None;
        let duplicate = |no: usize, key: &str, first: usize| {
            err(no, format!("`{key}` given twice (first on line {first})"))
        };
        for (no, raw) in lines.by_ref() {
            let line = raw.trim();
            if line.is_empty() {
                continue;
            }
            let Some(rest) = line.strip_prefix('#') else {
                header = Some((no, line));
                break;
            };
            let Some((key, value)) = rest.split_once('=') else {
                return Err(err(
                    no,
                    format!("{line:?} is not a `# key = value` header line"),
                ));
            };
            let (key, value) = (key.trim(), value.trim());
            match key {
                "model" => {
                    if let Some((first, _)) = model {
                        return Err(duplicate(no, key, first));
                    }
                    if value.is_empty() {
                        return Err(err(no, "the model name is empty".into()));
                    }
                    if let Some(want) = &expect.model
                        && want != value
                    {
                        return Err(err(
                            no,
                            format!("model: expected {want:?}, found {value:?}"),
                        ));
                    }
                    model = Some((no, value.to_string()));
                }
                "model_hash" => {
                    if let Some((first, _)) = model_hash {
                        return Err(duplicate(no, key, first));
                    }
                    if !is_hex(value) {
                        return Err(err(no, format!("model_hash {value:?} is not hexadecimal")));
                    }
                    if let Some(want) = &expect.model_hash
                        && want != value
                    {
                        return Err(err(
                            no,
                            format!(
                                "model_hash: expected {want:?}, found {value:?} (the trajectory \
                                 was computed for another model)"
                            ),
                        ));
                    }
                    model_hash = Some((no, value.to_string()));
                }
                "bounds" => {
                    if let Some((first, _)) = bounds {
                        return Err(duplicate(no, key, first));
                    }
                    let mut found = Vec::new();
                    if !value.is_empty() {
                        for (j, cell) in value.split(',').map(str::trim).enumerate() {
                            let b: f64 = cell.parse().map_err(|_| {
                                err(no, format!("bound {} is not a number: {cell:?}", j + 1))
                            })?;
                            if b.is_nan() || b < 0.0 {
                                return Err(err(
                                    no,
                                    format!("bound {} is {cell}, not non-negative", j + 1),
                                ));
                            }
                            found.push(b);
                        }
                    }
                    if found.len() != m {
                        return Err(err(
                            no,
                            format!("{} bounds, expected one per input ({m})", found.len()),
                        ));
                    }
                    if let Some(want) = &expect.bounds
                        && *want != found
                    {
                        return Err(err(
                            no,
                            format!("bounds: expected {}, found {}", join(want), join(&found)),
                        ));
                    }
                    bounds = Some((no, found));
                }
                other => {
                    return Err(err(
                        no,
                        format!("unknown header key {other:?} (known: model, model_hash, bounds)"),
                    ));
                }
            }
        }

        let at = header.map_or(last_line, |(no, _)| no);
        let missing = |key: &str| {
            err(
                at,
                format!("no `# {key} = ...` line before the column header"),
            )
        };
        let (_, model) = model.ok_or_else(|| missing("model"))?;
        let (_, model_hash) = model_hash.ok_or_else(|| missing("model_hash"))?;
        let (_, bounds) = bounds.ok_or_else(|| missing("bounds"))?;
        let expected_header = column_header(n, m);
        let Some((header_no, header)) = header else {
            return Err(err(
                last_line,
                format!("no column header (expected {expected_header:?})"),
            ));
        };
        if header != expected_header {
            return Err(err(
                header_no,
                format!(
                    "the column header is {header:?}, expected {expected_header:?} \
                     ({n} states, {m} inputs)"
                ),
            ));
        }

        let width = 1 + n + m;
        let mut t_s: Vec<f64> = Vec::new();
        let mut x = Vec::new();
        let mut u = Vec::new();
        let mut vals = Vec::with_capacity(width);
        for (no, raw) in lines {
            let line = raw.trim();
            if line.is_empty() {
                continue;
            }
            if line.starts_with('#') {
                return Err(err(no, "`#` lines belong before the column header".into()));
            }
            let cols = line.split(',').count();
            if cols != width {
                return Err(err(
                    no,
                    format!("{cols} columns, expected {width} ({expected_header})"),
                ));
            }
            vals.clear();
            for (j, cell) in line.split(',').map(str::trim).enumerate() {
                let v: f64 = cell.parse().map_err(|_| {
                    err(
                        no,
                        format!("{} is not a number: {cell:?}", column_name(j, n)),
                    )
                })?;
                if !v.is_finite() {
                    return Err(err(
                        no,
                        format!("{} = {cell} is not finite", column_name(j, n)),
                    ));
                }
                vals.push(v);
            }
            let t = vals[0];
            match t_s.last() {
                None if t != 0.0 => {
                    return Err(err(
                        no,
                        format!("the first row must be at t_s = 0, found {t}"),
                    ));
                }
                Some(&prev) if t <= prev => {
                    return Err(err(
                        no,
                        format!(
                            "t_s = {t} is not after the previous row's {prev}: times must \
                             increase strictly"
                        ),
                    ));
                }
                _ => {}
            }
            for (j, (uj, bj)) in vals[1 + n..].iter().zip(&bounds).enumerate() {
                if uj.abs() > *bj {
                    return Err(err(
                        no,
                        format!(
                            "u{} = {uj} is beyond the bound {bj} (|u{}| <= {bj})",
                            j + 1,
                            j + 1
                        ),
                    ));
                }
            }
            t_s.push(t);
            x.push(vals[1..1 + n].to_vec());
            u.push(vals[1 + n..].to_vec());
        }
        if t_s.len() < 2 {
            return Err(err(
                last_line,
                format!(
                    "{} data rows; a trajectory needs at least 2 (t_s = 0 and the final time)",
                    t_s.len()
                ),
            ));
        }
        Ok(Trajectory {
            t_s,
            x,
            u,
            meta: TrajectoryMeta {
                model,
                model_hash,
                bounds,
            },
        })
    }

    /// Read and parse a trajectory file (see [`Trajectory::parse_csv`]).
    pub fn read_file(path: &Path, expect: &Expect) -> Result<Trajectory, TrajectoryError> {
        let text = std::fs::read_to_string(path).map_err(|error| TrajectoryError::Read {
            file: path.to_path_buf(),
            error,
        })?;
        Self::parse_csv(path, &text, expect)
    }

    /// Validate and write the trajectory file atomically: to a temporary file in the same
    /// directory, synced, then renamed over `path` (readers see the old file or the whole new
    /// one, never a part).
    pub fn write_file(&self, path: &Path) -> Result<(), TrajectoryError> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        if let Err(e) = self.validate() {
            let reason = match e {
                TrajectoryError::Invalid(reason) => reason,
                other => other.to_string(),
            };
            return Err(TrajectoryError::Refused {
                file: path.to_path_buf(),
                reason,
            });
        }
        let Some(name) = path.file_name() else {
            return Err(TrajectoryError::Refused {
                file: path.to_path_buf(),
                reason: "the path names no file".into(),
            });
        };
        let tmp = path.with_file_name(format!(
            ".{}.tmp-{}-{}",
            name.to_string_lossy(),
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        let text = self.to_csv();
        let written = (|| {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(text.as_bytes())?;
            f.sync_all()?;
            std::fs::rename(&tmp, path)
        })();
        if let Err(source) = written {
            // The write error is what matters; a leftover temporary file cannot be helped.
            let _ = std::fs::remove_file(&tmp);
            return Err(TrajectoryError::Write {
                file: path.to_path_buf(),
                source,
            });
        }
        Ok(())
    }
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// The final time (ns) of a reference of `duration_s` (s) time-scaled to a grid common to all
/// `periods_ns` (thesis section 3.3, (21), (38)): the smallest multiple of the least common
/// multiple of the periods that is at least the duration ("the nearest multiple higher than the
/// original final time"; a duration already on the grid stays). The duration is first rounded
/// to the nearest nanosecond, so floating-point noise does not add a whole period.
///
/// Refuses no periods, a zero period, a duration that is not positive and finite, and
/// overflow of `u64` nanoseconds.
pub fn common_final_time_ns(duration_s: f64, periods_ns: &[u64]) -> Result<u64, TrajectoryError> {
    let bad = |reason: String| Err(TrajectoryError::TimeGrid(reason));
    if periods_ns.is_empty() {
        return bad("no sampling periods given".into());
    }
    if let Some(i) = periods_ns.iter().position(|&p| p == 0) {
        return bad(format!("sampling period {} is 0 ns", i + 1));
    }
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return bad(format!(
            "the duration must be positive and finite, got {duration_s} s"
        ));
    }
    let Some(lcm) = periods_ns
        .iter()
        .try_fold(1u64, |acc, &p| (acc / gcd(acc, p)).checked_mul(p))
    else {
        return bad(format!(
            "the least common multiple of the periods {periods_ns:?} ns overflows"
        ));
    };
    let duration_ns = (duration_s * 1e9).round();
    if duration_ns >= u64::MAX as f64 {
        return bad(format!(
            "the duration {duration_s} s overflows u64 nanoseconds"
        ));
    }
    let multiples = (duration_ns as u64).div_ceil(lcm).max(1);
    match multiples.checked_mul(lcm) {
        Some(t_ns) => Ok(t_ns),
        None => bad(format!(
            "{multiples} times the least common multiple {lcm} ns overflows"
        )),
    }
}

/// The minimum-jerk rest-to-rest reference from `start` to `end` (positions, `np` entries) in
/// `duration_s` (s), sampled every `dt_s` (s) from 0 with the last sample exactly at
/// `duration_s` (a shorter last interval when the duration is not a multiple of the step).
///
/// Each axis follows `p(t) = p0 + (p1 - p0) (10 tau^3 - 15 tau^4 + 6 tau^5)`, `tau = t/T`;
/// the state is `[positions, velocities]` (`2 np` entries), exactly `start` and `end` at rest at
/// the ends. Inputs are zeros (`np` of them, one per axis, as for the X-Y robot and the arms).
/// The meta is empty (no model, no hash, unbounded inputs): set it before writing the file.
///
/// # Panics
///
/// If `start` is empty or not as long as `end`, a position is not finite, `duration_s` or `dt_s`
/// is not positive and finite, or the sampling would need more than 10^8 samples.
pub fn quintic_point_to_point(
    start: &[f64],
    end: &[f64],
    duration_s: f64,
    dt_s: f64,
) -> Trajectory {
    assert!(
        !start.is_empty() && start.len() == end.len(),
        "quintic_point_to_point: start has {} positions, end {}",
        start.len(),
        end.len()
    );
    assert!(
        start.iter().chain(end).all(|p| p.is_finite()),
        "quintic_point_to_point: a position is not finite"
    );
    assert!(
        duration_s.is_finite() && duration_s > 0.0,
        "quintic_point_to_point: the duration must be positive and finite, got {duration_s}"
    );
    assert!(
        dt_s.is_finite() && dt_s > 0.0,
        "quintic_point_to_point: the step must be positive and finite, got {dt_s}"
    );
    let steps_f = (duration_s / dt_s - 1e-9).ceil().max(1.0);
    assert!(
        steps_f <= 1e8,
        "quintic_point_to_point: {duration_s} s in steps of {dt_s} s is too many samples"
    );
    let steps = steps_f as usize;
    let np = start.len();
    let t_s: Vec<f64> = (0..=steps)
        .map(|k| {
            if k == steps {
                duration_s
            } else {
                k as f64 * dt_s
            }
        })
        .collect();
    let x = t_s
        .iter()
        .map(|&t| {
            let tau = t / duration_s;
            let s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
            let ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / duration_s;
            let mut row = Vec::with_capacity(2 * np);
            row.extend(
                start
                    .iter()
                    .zip(end)
                    .map(|(p0, p1)| p0 * (1.0 - s) + p1 * s),
            );
            row.extend(start.iter().zip(end).map(|(p0, p1)| (p1 - p0) * ds));
            row
        })
        .collect();
    Trajectory {
        u: vec![vec![0.0; np]; t_s.len()],
        t_s,
        x,
        meta: TrajectoryMeta {
            model: String::new(),
            model_hash: String::new(),
            bounds: vec![f64::INFINITY; np],
        },
    }
}

/// The shortest duration (s) of a minimum-jerk quintic over `distance_m` (its absolute value)
/// whose peak speed `15/8 d/T` stays within `v_max_mps` and whose peak acceleration
/// `10/sqrt(3) d/T^2` stays within `a_max_mps2` (the same in rad, rad/s, rad/s^2 for a joint).
/// An infinite limit does not constrain.
///
/// # Panics
///
/// If the distance is not finite or a limit is not positive.
pub fn quintic_min_duration_s(distance_m: f64, v_max_mps: f64, a_max_mps2: f64) -> f64 {
    assert!(
        distance_m.is_finite(),
        "quintic_min_duration_s: the distance is not finite ({distance_m})"
    );
    assert!(
        v_max_mps > 0.0 && a_max_mps2 > 0.0,
        "quintic_min_duration_s: the limits must be positive (v {v_max_mps}, a {a_max_mps2})"
    );
    let d = distance_m.abs();
    let t_speed_s = QUINTIC_PEAK_SPEED * d / v_max_mps;
    let t_accel_s = (QUINTIC_PEAK_ACCELERATION * d / a_max_mps2).sqrt();
    t_speed_s.max(t_accel_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Position, velocity and acceleration of the analytic quintic.
    fn quintic(p0: f64, p1: f64, duration_s: f64, t_s: f64) -> (f64, f64, f64) {
        let tau = t_s / duration_s;
        let d = p1 - p0;
        let p = p0 + d * (10.0 * tau.powi(3) - 15.0 * tau.powi(4) + 6.0 * tau.powi(5));
        let v = d / duration_s * (30.0 * tau.powi(2) - 60.0 * tau.powi(3) + 30.0 * tau.powi(4));
        let a = d / duration_s.powi(2) * (60.0 * tau - 180.0 * tau.powi(2) + 120.0 * tau.powi(3));
        (p, v, a)
    }

    fn xy_meta() -> TrajectoryMeta {
        TrajectoryMeta {
            model: "xy-table".into(),
            model_hash: "0123abcd".into(),
            bounds: vec![10.0, 10.0],
        }
    }

    /// Peak |velocity state| and peak |central-difference acceleration| of axis `i`.
    fn sampled_peaks(tr: &Trajectory, i: usize) -> (f64, f64) {
        let np = tr.n_states() / 2;
        let v_peak = tr.x.iter().map(|r| r[np + i].abs()).fold(0.0, f64::max);
        let a_peak = (1..tr.t_s.len() - 1)
            .map(|k| {
                ((tr.x[k + 1][np + i] - tr.x[k - 1][np + i]) / (tr.t_s[k + 1] - tr.t_s[k - 1]))
                    .abs()
            })
            .fold(0.0, f64::max);
        (v_peak, a_peak)
    }

    #[test]
    fn quintic_boundary_conditions() {
        let start = [0.1, -0.2];
        let end = [0.7, 0.3];
        let tr = quintic_point_to_point(&start, &end, 1.125, 0.01);
        assert_eq!(tr.n_states(), 4);
        assert_eq!(tr.n_inputs(), 2);
        assert_eq!(tr.x[0], vec![0.1, -0.2, 0.0, 0.0]);
        assert_eq!(tr.x.last().unwrap(), &vec![0.7, 0.3, 0.0, 0.0]);
        assert!(tr.u.iter().all(|u| u == &vec![0.0, 0.0]));
        assert_eq!(tr.x.len(), tr.t_s.len());
        assert_eq!(tr.u.len(), tr.t_s.len());
    }

    #[test]
    fn quintic_samples_every_step_including_both_ends() {
        let tr = quintic_point_to_point(&[0.0], &[0.6], 0.6, 0.01);
        assert_eq!(tr.t_s.len(), 61);
        assert_eq!(tr.t_s[0], 0.0);
        assert_eq!(*tr.t_s.last().unwrap(), 0.6);
        assert_eq!(tr.duration_s(), 0.6);
        for w in tr.t_s.windows(2) {
            assert!((w[1] - w[0] - 0.01).abs() < 1e-12, "{w:?}");
        }
        // Not a multiple of the step: a shorter last interval, last sample still at T.
        let tr = quintic_point_to_point(&[0.0], &[0.6], 0.605, 0.01);
        assert_eq!(tr.t_s.len(), 62);
        assert_eq!(*tr.t_s.last().unwrap(), 0.605);
        assert!((tr.t_s[60] - 0.6).abs() < 1e-12);
        assert!(tr.t_s.windows(2).all(|w| w[1] > w[0]));
    }

    #[test]
    fn quintic_peak_constants_match_sampling() {
        assert!((QUINTIC_PEAK_ACCELERATION - 10.0 / 3f64.sqrt()).abs() < 1e-15);
        let (d, t) = (0.6, 1.2);
        let tr = quintic_point_to_point(&[0.0, 0.0], &[d, -d], t, 1e-4);
        for i in 0..2 {
            let (v_peak, a_peak) = sampled_peaks(&tr, i);
            let v_want = QUINTIC_PEAK_SPEED * d / t;
            let a_want = QUINTIC_PEAK_ACCELERATION * d / (t * t);
            assert!(
                (v_peak - v_want).abs() < 1e-9 * v_want,
                "{v_peak} vs {v_want}"
            );
            assert!(
                (a_peak - a_want).abs() < 1e-5 * a_want,
                "{a_peak} vs {a_want}"
            );
        }
    }

    #[test]
    fn quintic_min_duration_respects_both_limits() {
        // The thesis' X-Y robot: a 0.6 m motion with link speeds about 1 m/s.
        let d = 0.6;
        let t = quintic_min_duration_s(d, 1.0, 5.0);
        assert!((t - 1.125).abs() < 1e-12, "{t}");
        // Speed-limited, acceleration-limited, and a negative distance.
        for (dist, v_max, a_max) in [(0.6, 1.0, 5.0), (0.6, 10.0, 2.0), (-0.3, 0.5, 1.0)] {
            let t = quintic_min_duration_s(dist, v_max, a_max);
            let tr = quintic_point_to_point(&[0.0], &[dist], t, 1e-4);
            let (v_peak, a_peak) = sampled_peaks(&tr, 0);
            assert!(v_peak <= v_max * (1.0 + 1e-9), "{v_peak} > {v_max}");
            assert!(a_peak <= a_max * (1.0 + 1e-6), "{a_peak} > {a_max}");
            // Shortest: one of the limits is reached.
            let reached =
                (v_peak - v_max).abs() < 1e-6 * v_max || (a_peak - a_max).abs() < 1e-5 * a_max;
            assert!(reached, "v {v_peak}/{v_max}, a {a_peak}/{a_max}");
            // Any shorter violates one.
            let tr = quintic_point_to_point(&[0.0], &[dist], 0.98 * t, 1e-4);
            let (v_peak, a_peak) = sampled_peaks(&tr, 0);
            assert!(v_peak > v_max || a_peak > a_max);
        }
        let t = quintic_min_duration_s(0.6, f64::INFINITY, 4.0);
        assert!((t - (QUINTIC_PEAK_ACCELERATION * 0.6 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(quintic_min_duration_s(0.0, 1.0, 1.0), 0.0);
    }

    #[test]
    fn quintic_velocity_states_are_the_derivative_of_positions() {
        let tr = quintic_point_to_point(&[0.0, 0.2], &[0.6, -0.4], 1.125, 1e-4);
        let mut worst: f64 = 0.0;
        for k in 1..tr.t_s.len() - 1 {
            for i in 0..2 {
                let dp = (tr.x[k + 1][i] - tr.x[k - 1][i]) / (tr.t_s[k + 1] - tr.t_s[k - 1]);
                worst = worst.max((dp - tr.x[k][2 + i]).abs());
            }
        }
        assert!(worst < 1e-6, "{worst}");
        // The analytic quintic at the samples.
        for (k, &t) in tr.t_s.iter().enumerate().step_by(97) {
            let (p, v, _) = quintic(0.0, 0.6, 1.125, t);
            assert!((tr.x[k][0] - p).abs() < 1e-12 && (tr.x[k][2] - v).abs() < 1e-12);
        }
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
    fn common_final_time_is_the_next_multiple_of_the_lcm() {
        let periods = [60_000_000, 100_000_000, 200_000_000];
        assert_eq!(common_final_time_ns(0.95, &periods).unwrap(), 1_200_000_000);
        assert_eq!(common_final_time_ns(0.6, &periods).unwrap(), 600_000_000);
        assert_eq!(
            common_final_time_ns(0.6000001, &periods).unwrap(),
            1_200_000_000
        );
        assert_eq!(
            common_final_time_ns(0.95, &[100_000_000]).unwrap(),
            1_000_000_000
        );
        assert_eq!(
            common_final_time_ns(0.95, &[60_000_000]).unwrap(),
            960_000_000
        );
        // Float noise below half a nanosecond does not add a period.
        assert_eq!(
            common_final_time_ns(0.1 + 0.2 + 0.3, &[100_000_000]).unwrap(),
            600_000_000
        );
        assert_eq!(common_final_time_ns(1e-12, &[10]).unwrap(), 10);
    }

    #[test]
    fn common_final_time_refuses_bad_arguments() {
        let msg = |r: Result<u64, TrajectoryError>| r.unwrap_err().to_string();
        assert!(msg(common_final_time_ns(1.0, &[])).contains("no sampling periods"));
        assert!(msg(common_final_time_ns(1.0, &[100, 0])).contains("period 2 is 0 ns"));
        assert!(msg(common_final_time_ns(0.0, &[100])).contains("positive"));
        assert!(msg(common_final_time_ns(-1.0, &[100])).contains("positive"));
        assert!(msg(common_final_time_ns(f64::NAN, &[100])).contains("positive"));
        assert!(msg(common_final_time_ns(1.0, &[u64::MAX, u64::MAX - 1])).contains("overflows"));
        assert!(msg(common_final_time_ns(1e30, &[100])).contains("overflows"));
    }

    const SAMPLE: &str = "\
# robotctl trajectory v1
# model = xy-table
# model_hash = 0123abcd
# bounds = 10,10
t_s,x1,x2,x3,x4,u1,u2
0,0,0,0,0,1,-1
0.5,0.1,0.2,0.3,0.4,2,-2
1,0.6,0.6,0,0,0,0
";

    fn xy_expect() -> Expect {
        Expect {
            model: Some("xy-table".into()),
            model_hash: Some("0123abcd".into()),
            n_states: 4,
            n_inputs: 2,
            bounds: Some(vec![10.0, 10.0]),
        }
    }

    /// SAMPLE with line `no` (1-based) replaced by `with` (`None`: removed).
    fn edit(no: usize, with: Option<&str>) -> String {
        let mut out = String::new();
        for (i, l) in SAMPLE.lines().enumerate() {
            let l = if i + 1 == no { with } else { Some(l) };
            if let Some(l) = l {
                out.push_str(l);
                out.push('\n');
            }
        }
        out
    }

    /// SAMPLE with `line` inserted before line `no`.
    fn insert(no: usize, line: &str) -> String {
        let mut lines: Vec<&str> = SAMPLE.lines().collect();
        lines.insert(no - 1, line);
        lines.join("\n") + "\n"
    }

    #[track_caller]
    fn assert_refused(text: &str, expect: &Expect, line: usize, needle: &str) {
        match Trajectory::parse_csv(Path::new("dir/ref.csv"), text, expect) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => {
                let msg = e.to_string();
                assert!(
                    msg.starts_with(&format!("dir/ref.csv: line {line}: ")),
                    "wrong file or line: {msg}"
                );
                assert!(msg.contains(needle), "{needle:?} not in {msg:?}");
            }
        }
    }

    #[test]
    fn csv_sample_parses() {
        let tr = Trajectory::parse_csv(Path::new("ref.csv"), SAMPLE, &xy_expect()).unwrap();
        assert_eq!(tr.t_s, vec![0.0, 0.5, 1.0]);
        assert_eq!(tr.x[1], vec![0.1, 0.2, 0.3, 0.4]);
        assert_eq!(tr.u[0], vec![1.0, -1.0]);
        assert_eq!(tr.meta, xy_meta());
        // Nothing expected of model, hash and bounds: taken from the file.
        let loose = Expect {
            n_states: 4,
            n_inputs: 2,
            ..Expect::default()
        };
        let tr2 = Trajectory::parse_csv(Path::new("ref.csv"), SAMPLE, &loose).unwrap();
        assert_eq!(tr, tr2);
        // CRLF line endings and empty lines are accepted.
        let crlf = SAMPLE.replace('\n', "\r\n\r\n");
        let tr3 = Trajectory::parse_csv(Path::new("ref.csv"), &crlf, &xy_expect()).unwrap();
        assert_eq!(tr, tr3);
    }

    #[test]
    fn csv_round_trip_is_exact() {
        let mut tr = quintic_point_to_point(&[0.1, -0.2], &[0.7, 0.3], 1.125, 0.01);
        tr.meta = xy_meta();
        let awkward = [
            0.1 + 0.2,
            1.0 / 3.0,
            -1e-7,
            -0.0,
            9.999_999_999_999_998,
            5e-324,
        ];
        for (k, u) in tr.u.iter_mut().enumerate() {
            *u = vec![
                awkward[k % awkward.len()],
                -awkward[(k + 1) % awkward.len()],
            ];
        }
        tr.validate().unwrap();
        let text = tr.to_csv();
        let head: Vec<&str> = text.lines().take(6).collect();
        assert_eq!(
            head,
            [
                "# robotctl trajectory v1",
                "# model = xy-table",
                "# model_hash = 0123abcd",
                "# bounds = 10,10",
                "t_s,x1,x2,x3,x4,u1,u2",
                "0,0.1,-0.2,0,0,0.30000000000000004,-0.3333333333333333",
            ]
        );
        let back = Trajectory::parse_csv(Path::new("ref.csv"), &text, &xy_expect()).unwrap();
        assert_eq!(back, tr);
        for (a, b) in back.u.iter().flatten().zip(tr.u.iter().flatten()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(back.to_csv(), text);
        // The empty meta of a fresh quintic (unbounded inputs) also survives.
        let mut free = quintic_point_to_point(&[0.0], &[1.0], 1.0, 0.25);
        free.meta.model = "m".into();
        free.meta.model_hash = "ff".into();
        let loose = Expect {
            n_states: 2,
            n_inputs: 1,
            ..Expect::default()
        };
        let back = Trajectory::parse_csv(Path::new("f.csv"), &free.to_csv(), &loose).unwrap();
        assert_eq!(back, free);
    }

    #[test]
    fn csv_refuses_a_missing_or_wrong_first_line() {
        let e = xy_expect();
        assert_refused(
            &edit(1, Some("# robotctl trajectory v2")),
            &e,
            1,
            "expected",
        );
        assert_refused(
            &edit(1, None),
            &e,
            1,
            "first line is \"# model = xy-table\"",
        );
        assert_refused(&insert(1, ""), &e, 1, "first line");
        assert_refused("", &e, 1, "empty");
    }

    #[test]
    fn csv_refuses_missing_header_lines() {
        let e = xy_expect();
        // Removing a line moves the column header to line 4.
        assert_refused(&edit(2, None), &e, 4, "no `# model = ...` line");
        assert_refused(&edit(3, None), &e, 4, "no `# model_hash = ...` line");
        assert_refused(&edit(4, None), &e, 4, "no `# bounds = ...` line");
        // No column header at all.
        let only_header: String = SAMPLE.lines().take(4).map(|l| format!("{l}\n")).collect();
        assert_refused(&only_header, &e, 4, "no column header");
        let no_bounds: String = SAMPLE.lines().take(3).map(|l| format!("{l}\n")).collect();
        assert_refused(&no_bounds, &e, 3, "no `# bounds = ...` line");
    }

    #[test]
    fn csv_refuses_unknown_malformed_or_duplicate_header_lines() {
        let e = xy_expect();
        assert_refused(
            &insert(3, "# author = me"),
            &e,
            3,
            "unknown header key \"author\"",
        );
        assert_refused(&insert(2, "# a comment"), &e, 2, "not a `# key = value`");
        assert_refused(
            &insert(4, "# model = xy-table"),
            &e,
            4,
            "`model` given twice (first on line 2)",
        );
        assert_refused(&edit(2, Some("# model =")), &e, 2, "model name is empty");
    }

    #[test]
    fn csv_refuses_another_model_or_hash() {
        let mut e = xy_expect();
        e.model = Some("ibm7535".into());
        assert_refused(
            SAMPLE,
            &e,
            2,
            "model: expected \"ibm7535\", found \"xy-table\"",
        );
        let mut e = xy_expect();
        e.model_hash = Some("ffff".into());
        assert_refused(
            SAMPLE,
            &e,
            3,
            "model_hash: expected \"ffff\", found \"0123abcd\"",
        );
        assert_refused(
            &edit(3, Some("# model_hash = 12xz")),
            &xy_expect(),
            3,
            "not hexadecimal",
        );
    }

    #[test]
    fn csv_refuses_a_wrong_column_header() {
        let e = xy_expect();
        assert_refused(
            &edit(5, Some("t_s,x1,x2,x3,x4,u1")),
            &e,
            5,
            "expected \"t_s,x1,x2,x3,x4,u1,u2\"",
        );
        assert_refused(
            &edit(5, Some("t,x1,x2,x3,x4,u1,u2")),
            &e,
            5,
            "column header",
        );
        let mut two = xy_expect();
        two.n_states = 2;
        assert_refused(
            SAMPLE,
            &two,
            5,
            "expected \"t_s,x1,x2,u1,u2\" (2 states, 2 inputs)",
        );
    }

    #[test]
    fn csv_refuses_bad_rows() {
        let e = xy_expect();
        assert_refused(
            &edit(7, Some("0.5,0.1,0.2,0.3,0.4,2")),
            &e,
            7,
            "6 columns, expected 7",
        );
        assert_refused(
            &edit(7, Some("0.5,0.1,0.2,0.3,0.4,2,-2,9")),
            &e,
            7,
            "8 columns",
        );
        assert_refused(
            &edit(7, Some("0.5,abc,0.2,0.3,0.4,2,-2")),
            &e,
            7,
            "x1 is not a number: \"abc\"",
        );
        assert_refused(
            &edit(7, Some("0.5,0.1,0.2,0.3,NaN,2,-2")),
            &e,
            7,
            "x4 = NaN is not finite",
        );
        assert_refused(
            &edit(8, Some("1,0.6,0.6,0,0,inf,0")),
            &e,
            8,
            "u1 = inf is not finite",
        );
        assert_refused(
            &insert(7, "# late = 1"),
            &e,
            7,
            "belong before the column header",
        );
    }

    #[test]
    fn csv_refuses_bad_times() {
        let e = xy_expect();
        assert_refused(
            &edit(7, Some("0,0.1,0.2,0.3,0.4,2,-2")),
            &e,
            7,
            "not after the previous row's 0",
        );
        assert_refused(
            &edit(8, Some("0.5,0.6,0.6,0,0,0,0")),
            &e,
            8,
            "increase strictly",
        );
        assert_refused(&edit(8, Some("0.4,0.6,0.6,0,0,0,0")), &e, 8, "not after");
        assert_refused(
            &edit(6, Some("0.1,0,0,0,0,1,-1")),
            &e,
            6,
            "first row must be at t_s = 0, found 0.1",
        );
        let one_row: String = SAMPLE.lines().take(6).map(|l| format!("{l}\n")).collect();
        assert_refused(
            &one_row,
            &e,
            6,
            "1 data rows; a trajectory needs at least 2",
        );
        let no_row: String = SAMPLE.lines().take(5).map(|l| format!("{l}\n")).collect();
        assert_refused(&no_row, &e, 5, "0 data rows");
    }

    #[test]
    fn csv_checks_input_bounds() {
        let e = xy_expect();
        assert_refused(
            &edit(7, Some("0.5,0.1,0.2,0.3,0.4,10.5,-2")),
            &e,
            7,
            "u1 = 10.5 is beyond the bound 10",
        );
        assert_refused(
            &edit(7, Some("0.5,0.1,0.2,0.3,0.4,2,-10.000001")),
            &e,
            7,
            "u2 = -10.000001 is beyond the bound 10",
        );
        // On the bound is allowed.
        let on = edit(7, Some("0.5,0.1,0.2,0.3,0.4,10,-10"));
        assert!(Trajectory::parse_csv(Path::new("ref.csv"), &on, &e).is_ok());
        // The file's bounds apply when nothing is expected of them...
        let tight = edit(4, Some("# bounds = 1,2"));
        let mut free = xy_expect();
        free.bounds = None;
        assert_refused(&tight, &free, 7, "u1 = 2 is beyond the bound 1");
        // ...and must match the expected ones when given.
        assert_refused(&tight, &e, 4, "bounds: expected 10,10, found 1,2");
        assert_refused(
            &edit(4, Some("# bounds = 10")),
            &e,
            4,
            "1 bounds, expected one per input (2)",
        );
        assert_refused(
            &edit(4, Some("# bounds = 10,-1")),
            &e,
            4,
            "bound 2 is -1, not non-negative",
        );
        assert_refused(
            &edit(4, Some("# bounds = 10,x")),
            &e,
            4,
            "bound 2 is not a number",
        );
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "controller-trajectory-{}-{name}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn files_round_trip_and_write_atomically() {
        let dir = temp_dir("files");
        let path = dir.join("ref.csv");
        let mut tr = quintic_point_to_point(&[0.0, 0.0], &[0.6, 0.3], 1.2, 0.01);
        tr.meta = xy_meta();
        tr.write_file(&path).unwrap();
        // Overwrite in place.
        let tr2 = tr.time_scaled(1.8);
        tr2.write_file(&path).unwrap();
        let back = Trajectory::read_file(&path, &xy_expect()).unwrap();
        assert_eq!(back, tr2);
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(
            names,
            vec![std::ffi::OsString::from("ref.csv")],
            "no temporary file left"
        );
        let missing = Trajectory::read_file(&dir.join("none.csv"), &xy_expect()).unwrap_err();
        assert!(
            missing.to_string().contains("none.csv: cannot read"),
            "{missing}"
        );
        // A write into a missing directory fails and names the file.
        let nowhere = dir.join("no-such-dir").join("ref.csv");
        let e = tr.write_file(&nowhere).unwrap_err();
        assert!(e.to_string().contains("ref.csv: cannot write"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn write_file_refuses_what_cannot_be_read_back() {
        let dir = temp_dir("refuse");
        let path = dir.join("ref.csv");
        // A fresh quintic has no model yet.
        let tr = quintic_point_to_point(&[0.0, 0.0], &[0.6, 0.3], 1.2, 0.01);
        let e = tr.write_file(&path).unwrap_err();
        assert!(
            e.to_string().contains("ref.csv: not written: model name"),
            "{e}"
        );
        let mut tr = tr;
        tr.meta = xy_meta();
        tr.u[3][1] = 11.0;
        let e = tr.write_file(&path).unwrap_err();
        assert!(
            e.to_string()
                .contains("sample 3: u2 = 11 is beyond the bound 10"),
            "{e}"
        );
        tr.u[3][1] = 0.0;
        tr.t_s[5] = tr.t_s[4];
        let e = tr.write_file(&path).unwrap_err();
        assert!(e.to_string().contains("sample 5"), "{e}");
        assert!(!path.exists());
        std::fs::remove_dir_all(&dir).unwrap();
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
