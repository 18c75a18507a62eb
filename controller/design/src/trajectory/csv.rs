//! The trajectory file's text: [`Trajectory::to_csv`] and [`Trajectory::parse_csv`], and
//! [`Trajectory::read_file`]. Writing a file is the writers' own (the design crate writes no file).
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

use crate::trajectory::{Expect, Trajectory, TrajectoryMeta, is_hex};
use settings::clip;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The first line of every trajectory file.
pub const MAGIC: &str = "# robotctl trajectory v1";

/// Why a trajectory file was not read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{file}: line {line}: {reason}")]
    Parse {
        file: PathBuf,
        line: usize,
        reason: String,
    },
    /// Not read: missing, unreadable, over [`MAX_TRAJECTORY_BYTES`], not UTF-8 (the cause is
    /// in the message, not a `source`, so a chain printer does not repeat it).
    #[error(transparent)]
    Read(#[from] settings::FileError),
}

/// The largest trajectory file read, 32 MiB: a million samples (1000 s at 1 ms) of a 4-state,
/// 2-input reference at about 30 bytes a row. The shipped references are under 100 kB.
/// Checked on the file's size before it is read, and the read stops after the limit.
pub const MAX_TRAJECTORY_BYTES: u64 = 32 << 20;

/// The most lines of a trajectory file (header and samples), checked before any is parsed: a
/// sample every millisecond for 1000 s.
pub const MAX_TRAJECTORY_LINES: usize = 1_000_000;

/// Read a trajectory file's bytes (at most [`MAX_TRAJECTORY_BYTES`]); the design hash covers
/// them.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, ReadError> {
    Ok(settings::read_bounded(
        path,
        "a trajectory file",
        MAX_TRAJECTORY_BYTES,
    )?)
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

impl Trajectory {
    /// The trajectory file's text (see the module documentation). Not validated: see
    /// [`Trajectory::validate`] (a writer validates first).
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
    pub fn parse_csv(file: &Path, text: &str, expect: &Expect) -> Result<Trajectory, ReadError> {
        let err = |line: usize, reason: String| ReadError::Parse {
            file: file.to_path_buf(),
            line,
            reason,
        };
        let (n, m) = (expect.n_states, expect.n_inputs);
        let last_line = text.lines().count().max(1);
        if last_line > MAX_TRAJECTORY_LINES {
            return Err(err(
                MAX_TRAJECTORY_LINES + 1,
                format!(
                    "the file has {last_line} lines, more than the {MAX_TRAJECTORY_LINES} of a trajectory file"
                ),
            ));
        }
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));

        match lines.next() {
            Some((_, l)) if l.trim_end() == MAGIC => {}
            Some((no, l)) => {
                return Err(err(
                    no,
                    format!("the first line is {:?}, expected {MAGIC:?}", clip(l)),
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
                    format!("{:?} is not a `# key = value` header line", clip(line)),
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
                            format!("model: expected {want:?}, found {:?}", clip(value)),
                        ));
                    }
                    model = Some((no, value.to_string()));
                }
                "model_hash" => {
                    if let Some((first, _)) = model_hash {
                        return Err(duplicate(no, key, first));
                    }
                    if !is_hex(value) {
                        return Err(err(
                            no,
                            format!("model_hash {:?} is not hexadecimal", clip(value)),
                        ));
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
                                err(
                                    no,
                                    format!("bound {} is not a number: {:?}", j + 1, clip(cell)),
                                )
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
                        format!(
                            "unknown header key {:?} (known: model, model_hash, bounds)",
                            clip(other)
                        ),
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
                    "the column header is {:?}, expected {expected_header:?} \
                     ({n} states, {m} inputs)",
                    clip(header)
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
                        format!("{} is not a number: {:?}", column_name(j, n), clip(cell)),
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
    pub fn read_file(path: &Path, expect: &Expect) -> Result<Trajectory, ReadError> {
        let text = settings::read_text_bounded(path, "a trajectory file", MAX_TRAJECTORY_BYTES)?;
        Self::parse_csv(path, &text, expect)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::quintic_point_to_point;
    use crate::trajectory::tests::xy_meta;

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

    #[test]
    fn csv_over_its_line_bound_or_with_a_long_line_is_refused_briefly() {
        let many = format!("{SAMPLE}{}", "\n".repeat(MAX_TRAJECTORY_LINES));
        assert_refused(
            &many,
            &xy_expect(),
            MAX_TRAJECTORY_LINES + 1,
            "more than the 1000000",
        );
        let long = edit(1, Some(&"#".repeat(100_000)));
        match Trajectory::parse_csv(Path::new("ref.csv"), &long, &xy_expect()) {
            Ok(_) => panic!("accepted a long first line"),
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.len() < 200, "{msg}");
                assert!(msg.contains(&format!("\"{}…\"", "#".repeat(80))), "{msg}");
            }
        }
    }

    #[test]
    fn a_file_over_the_limit_is_refused_by_its_size() {
        let path =
            std::env::temp_dir().join(format!("robotctl-csv-limit-{}.csv", std::process::id()));
        std::fs::File::create(&path)
            .unwrap()
            .set_len(MAX_TRAJECTORY_BYTES + 1)
            .unwrap();
        let err = Trajectory::read_file(&path, &xy_expect()).unwrap_err();
        let _ = std::fs::remove_file(&path);
        assert!(
            err.to_string()
                .ends_with(": 33554433 bytes, over the 33554432-byte limit of a trajectory file: refused without reading it"),
            "{err}"
        );
        assert!(read_bytes(&path).is_err());
    }
}
