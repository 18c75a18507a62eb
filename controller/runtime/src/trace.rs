//! The run's trace on disk, in two forms written side by side by the telemetry collector thread
//! (never by the loop): `trace.csv` for people and other tools, and `trace.bin`, a compact
//! binary form of the same rows. Both are streamed through a [`BufWriter`] while the run goes
//! on ([`TraceWriter`]), so a long run does not grow the controller's memory. Both read back
//! into [`TraceRow`]s ([`read_csv`], [`read_bin`], [`read_run_trace`]) for reports.
//!
//! # `trace.csv`
//!
//! One header line, then one line per recorded tick:
//! `k,phase,plant_time_s,sample_seq,x1..xn,xref1..xrefn,u1..um,cmd_flags,true1..truen,period_s,table_id,contact_force_n,tick_mono_ns,sample_stamp_mono_ns,tick`.
//! `x` is the state the law used (measured, or estimated by an LQG compensator); `true` the
//! plant's true state and `contact_force_n` the sample's contact force, both empty where the
//! plant has none; `table_id` is 16 hex digits; `tick_mono_ns` the tick's sampling instant
//! and `sample_stamp_mono_ns` the stamp of the sample it used (real time; both 0 in lock-step)
//! (integers, CLOCK_MONOTONIC ns); `tick` is the tick's index since the loop's first tick
//! (monotone: `k` starts again at a period swap and at every `arm`, `tick` never does). Values are written with Rust's shortest
//! round-trip formatting: parsing them gives the very `f64`s the loop had, and equal runs give
//! equal files. Readers look columns up by name (columns are only ever added at the end).
//!
//! # `trace.bin`
//!
//! All integers and floats little-endian. A header, then fixed-size records, one per row, in
//! the order of the CSV lines:
//!
//! | offset | size | field |
//! | --- | --- | --- |
//! | 0 | 8 | [`BIN_MAGIC`], the bytes `RCTLTRCE` |
//! | 8 | 4 | [`BIN_VERSION`], `u32` |
//! | 12 | 4 | header length in bytes (the offset of the first record), `u32` |
//! | 16 | 4 | record length in bytes, `u32` |
//! | 20 | 4 | n, the number of states, `u32` |
//! | 24 | 4 | m, the number of inputs, `u32` |
//! | 28 | 4 | number of columns, `u32` |
//! | 32 | ... | per column: its type (`u8`: `b'u'` u64, `b'w'` u32, `b'f'` f64), its name's length (`u8`), the name (UTF-8) |
//!
//! The columns of version 1, in record order (5·8 + 3·4 + 8·(3n + m + 1) bytes):
//! `k` u64, `plant_time_ns` u64, `sample_seq` u64, `period_ns` u64, `table_id` u64, `phase` u32
//! ([`Phase::code`]), `cmd_flags` u32, `row_flags` u32 ([`ROW_TRUE_STATE`],
//! [`ROW_CONTACT_FORCE`]: which of the optional values are present), `x1..xn` f64,
//! `xref1..xrefn` f64, `u1..um` f64, `true1..truen` f64 (0 where absent), `contact_force_n` f64
//! (0 where absent). Version 2 adds `tick_mono_ns` u64 and `sample_stamp_mono_ns` u64 at the end
//! (version 1 files read with them 0); version 3 adds `tick` u64 (the monotone tick index; read 0
//! from older files). A reader finds each column by name through the header, so a
//! later version that only adds columns (at the end of a record) needs only its version accepted;
//! this build refuses versions above [`BIN_VERSION`] (with a message naming both). A record cut short at the end of
//! the file (a run killed while writing) is not a row ([`TraceData::trailing_bytes`]).
//!
//! The records are written by hand with `to_le_bytes` (the project keeps bincode behind the
//! gain table's codec, [`gain_table`]).

use crate::types::{Phase, TraceRow};
use msgs::{MAX_INPUTS, MAX_STATES};
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The CSV form's file name in a run directory.
pub const CSV_FILE: &str = "trace.csv";
/// The binary form's file name in a run directory.
pub const BIN_FILE: &str = "trace.bin";
/// First bytes of `trace.bin`.
pub const BIN_MAGIC: [u8; 8] = *b"RCTLTRCE";
/// Version of the binary layout (module text).
pub const BIN_VERSION: u32 = 3;
/// `row_flags` bit: the `true*` columns hold the plant's true state.
pub const ROW_TRUE_STATE: u32 = 1 << 0;
/// `row_flags` bit: `contact_force_n` holds the sample's contact force.
pub const ROW_CONTACT_FORCE: u32 = 1 << 1;

/// Why a trace was not written.
#[derive(Debug, thiserror::Error)]
pub enum TraceWriteError {
    #[error("cannot {action} {path}: {error}")]
    Io {
        action: &'static str,
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("trace of {nx} states and {nu} inputs: at most {MAX_STATES} and {MAX_INPUTS}")]
    Sizes { nx: usize, nu: usize },
}

/// Why a trace was not read.
#[derive(Debug, thiserror::Error)]
pub enum TraceReadError {
    #[error("{path}: {what}")]
    Format { path: PathBuf, what: String },
    /// Not read: missing, unreadable, over [`MAX_TRACE_BYTES`], not UTF-8.
    #[error(transparent)]
    File(#[from] settings::FileError),
}

/// The largest trace file read back (`trace.bin`, `trace.csv` of a run directory: `report`,
/// `compare`, `fidelity`), 1 GiB: about 4 million rows of `trace.bin` (over an hour at 1 kHz).
/// A longer run is recorded in part (`--no-record`, `record start`/`stop`). Checked on the
/// file's size before it is read.
pub const MAX_TRACE_BYTES: u64 = 1 << 30;

/// The name of a phase in the CSV trace.
pub fn phase_name(p: Phase) -> &'static str {
    match p {
        Phase::Approach => "approach",
        Phase::Run => "run",
        Phase::Done => "done",
        Phase::ApproachTimedOut => "approach_timed_out",
        Phase::Tripped => "tripped",
        Phase::Disarmed => "disarmed",
        Phase::Armed => "armed",
        Phase::Hold => "hold",
    }
}

const PHASES: [Phase; 8] = [
    Phase::Approach,
    Phase::Run,
    Phase::Done,
    Phase::ApproachTimedOut,
    Phase::Disarmed,
    Phase::Armed,
    Phase::Hold,
    Phase::Tripped,
];

/// The phase of a CSV name ([`phase_name`]).
pub fn phase_from_name(name: &str) -> Option<Phase> {
    PHASES.into_iter().find(|p| phase_name(*p) == name)
}

/// The phase of a [`Phase::code`].
pub fn phase_from_code(code: u32) -> Option<Phase> {
    PHASES.into_iter().find(|p| u32::from(p.code()) == code)
}

/// The CSV header line (with its newline) of a trace of `nx` states and `nu` inputs.
pub fn csv_header(nx: usize, nu: usize) -> String {
    let mut s = String::from("k,phase,plant_time_s,sample_seq");
    for i in 1..=nx {
        let _ = write!(s, ",x{i}");
    }
    for i in 1..=nx {
        let _ = write!(s, ",xref{i}");
    }
    for i in 1..=nu {
        let _ = write!(s, ",u{i}");
    }
    s.push_str(",cmd_flags");
    for i in 1..=nx {
        let _ = write!(s, ",true{i}");
    }
    s.push_str(",period_s,table_id,contact_force_n,tick_mono_ns,sample_stamp_mono_ns,tick\n");
    s
}

/// Append one CSV line (with its newline) for `r` to `out`. Allocates only to grow `out`.
pub fn csv_row(out: &mut String, r: &TraceRow, nx: usize, nu: usize) {
    let _ = write!(
        out,
        "{},{},{},{}",
        r.k,
        phase_name(r.phase),
        r.plant_time_ns as f64 * 1e-9,
        r.sample_seq
    );
    for v in r.x[..nx].iter().chain(&r.x_ref[..nx]).chain(&r.u[..nu]) {
        let _ = write!(out, ",{v}");
    }
    let _ = write!(out, ",{}", r.cmd_flags);
    for i in 0..nx {
        match r.true_x {
            Some(t) => {
                let _ = write!(out, ",{}", t[i]);
            }
            None => out.push(','),
        }
    }
    let _ = write!(out, ",{},{:016x},", r.period_ns as f64 * 1e-9, r.table_id);
    if let Some(f) = r.contact_force_n {
        let _ = write!(out, "{f}");
    }
    let _ = write!(
        out,
        ",{},{},{}",
        r.tick_mono_ns, r.sample_stamp_mono_ns, r.tick
    );
    out.push('\n');
}

/// A column of the binary form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    U64,
    U32,
    F64,
}

impl Kind {
    fn code(self) -> u8 {
        match self {
            Kind::U64 => b'u',
            Kind::U32 => b'w',
            Kind::F64 => b'f',
        }
    }
    fn from_code(c: u8) -> Option<Self> {
        match c {
            b'u' => Some(Kind::U64),
            b'w' => Some(Kind::U32),
            b'f' => Some(Kind::F64),
            _ => None,
        }
    }
    fn size(self) -> usize {
        match self {
            Kind::U32 => 4,
            Kind::U64 | Kind::F64 => 8,
        }
    }
}

/// The columns of this version ([`BIN_VERSION`]) for `nx` states and `nu` inputs, in record
/// order.
fn bin_columns(nx: usize, nu: usize) -> Vec<(String, Kind)> {
    let mut c: Vec<(String, Kind)> = [
        ("k", Kind::U64),
        ("plant_time_ns", Kind::U64),
        ("sample_seq", Kind::U64),
        ("period_ns", Kind::U64),
        ("table_id", Kind::U64),
        ("phase", Kind::U32),
        ("cmd_flags", Kind::U32),
        ("row_flags", Kind::U32),
    ]
    .into_iter()
    .map(|(n, k)| (n.to_string(), k))
    .collect();
    for prefix in ["x", "xref"] {
        c.extend((1..=nx).map(|i| (format!("{prefix}{i}"), Kind::F64)));
    }
    c.extend((1..=nu).map(|i| (format!("u{i}"), Kind::F64)));
    c.extend((1..=nx).map(|i| (format!("true{i}"), Kind::F64)));
    c.push(("contact_force_n".into(), Kind::F64));
    c.push(("tick_mono_ns".into(), Kind::U64));
    c.push(("sample_stamp_mono_ns".into(), Kind::U64));
    c.push(("tick".into(), Kind::U64));
    c
}

/// The bytes of one record (of [`BIN_VERSION`]) of `r`, appended to `out`.
pub fn bin_record(out: &mut Vec<u8>, r: &TraceRow, nx: usize, nu: usize) {
    let flags = if r.true_x.is_some() {
        ROW_TRUE_STATE
    } else {
        0
    } | if r.contact_force_n.is_some() {
        ROW_CONTACT_FORCE
    } else {
        0
    };
    for v in [r.k, r.plant_time_ns, r.sample_seq, r.period_ns, r.table_id] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [u32::from(r.phase.code()), r.cmd_flags, flags] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let truth = r.true_x.unwrap_or([0.0; MAX_STATES]);
    for v in r.x[..nx]
        .iter()
        .chain(&r.x_ref[..nx])
        .chain(&r.u[..nu])
        .chain(&truth[..nx])
        .chain(std::iter::once(&r.contact_force_n.unwrap_or(0.0)))
    {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [r.tick_mono_ns, r.sample_stamp_mono_ns, r.tick] {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// The header of `trace.bin` for `nx` states and `nu` inputs.
pub fn bin_header(nx: usize, nu: usize) -> Vec<u8> {
    let cols = bin_columns(nx, nu);
    let record: usize = cols.iter().map(|(_, k)| k.size()).sum();
    let mut names = Vec::new();
    for (name, kind) in &cols {
        names.push(kind.code());
        names.push(name.len() as u8);
        names.extend_from_slice(name.as_bytes());
    }
    let header_len = 32 + names.len();
    let mut h = Vec::with_capacity(header_len);
    h.extend_from_slice(&BIN_MAGIC);
    for v in [
        BIN_VERSION,
        header_len as u32,
        record as u32,
        nx as u32,
        nu as u32,
        cols.len() as u32,
    ] {
        h.extend_from_slice(&v.to_le_bytes());
    }
    h.extend_from_slice(&names);
    h
}

/// Where a run's trace goes: its directory (the files are [`CSV_FILE`] and [`BIN_FILE`]) and
/// the sizes of its rows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TraceOut {
    pub dir: PathBuf,
    pub nx: usize,
    pub nu: usize,
}

/// Both forms of a trace, streamed row by row through buffered writers (the collector thread's;
/// never the loop's).
pub struct TraceWriter {
    csv: BufWriter<File>,
    bin: BufWriter<File>,
    csv_path: PathBuf,
    bin_path: PathBuf,
    nx: usize,
    nu: usize,
    line: String,
    record: Vec<u8>,
    rows: u64,
}

impl TraceWriter {
    /// Create (truncate) both files in `out.dir` and write their headers.
    pub fn create(out: &TraceOut) -> Result<Self, TraceWriteError> {
        if out.nx > MAX_STATES || out.nu > MAX_INPUTS {
            return Err(TraceWriteError::Sizes {
                nx: out.nx,
                nu: out.nu,
            });
        }
        let open = |name: &str| -> Result<(PathBuf, BufWriter<File>), TraceWriteError> {
            let path = out.dir.join(name);
            let f = File::create(&path).map_err(|error| TraceWriteError::Io {
                action: "create",
                path: path.clone(),
                error,
            })?;
            Ok((path, BufWriter::with_capacity(1 << 16, f)))
        };
        let (csv_path, mut csv) = open(CSV_FILE)?;
        let (bin_path, mut bin) = open(BIN_FILE)?;
        csv.write_all(csv_header(out.nx, out.nu).as_bytes())
            .map_err(|error| TraceWriteError::Io {
                action: "write",
                path: csv_path.clone(),
                error,
            })?;
        bin.write_all(&bin_header(out.nx, out.nu))
            .map_err(|error| TraceWriteError::Io {
                action: "write",
                path: bin_path.clone(),
                error,
            })?;
        Ok(Self {
            csv,
            bin,
            csv_path,
            bin_path,
            nx: out.nx,
            nu: out.nu,
            line: String::with_capacity(1024),
            record: Vec::with_capacity(512),
            rows: 0,
        })
    }

    /// Append one row to both files.
    pub fn write(&mut self, r: &TraceRow) -> Result<(), TraceWriteError> {
        self.line.clear();
        csv_row(&mut self.line, r, self.nx, self.nu);
        self.record.clear();
        bin_record(&mut self.record, r, self.nx, self.nu);
        self.csv
            .write_all(self.line.as_bytes())
            .map_err(|error| TraceWriteError::Io {
                action: "write",
                path: self.csv_path.clone(),
                error,
            })?;
        self.bin
            .write_all(&self.record)
            .map_err(|error| TraceWriteError::Io {
                action: "write",
                path: self.bin_path.clone(),
                error,
            })?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flush both files; the number of rows written.
    pub fn finish(mut self) -> Result<u64, TraceWriteError> {
        self.csv.flush().map_err(|error| TraceWriteError::Io {
            action: "flush",
            path: self.csv_path.clone(),
            error,
        })?;
        self.bin.flush().map_err(|error| TraceWriteError::Io {
            action: "flush",
            path: self.bin_path.clone(),
            error,
        })?;
        Ok(self.rows)
    }
}

/// A trace read back.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceData {
    pub nx: usize,
    pub nu: usize,
    pub rows: Vec<TraceRow>,
    /// Bytes after the last whole record (binary form; 0 for a complete file).
    pub trailing_bytes: usize,
}

impl TraceData {
    /// The rows of the scheduled motion.
    pub fn run_rows(&self) -> impl Iterator<Item = &TraceRow> {
        self.rows.iter().filter(|r| r.phase == Phase::Run)
    }
}

/// Read `trace.bin` (module text).
pub fn read_bin(path: &Path) -> Result<TraceData, TraceReadError> {
    let bytes = settings::read_bounded(path, "a trace file", MAX_TRACE_BYTES)?;
    parse_bin(&bytes).map_err(|what| TraceReadError::Format {
        path: path.to_owned(),
        what,
    })
}

fn u32_at(b: &[u8], at: usize) -> Result<u32, String> {
    b.get(at..at + 4)
        .and_then(|s| s.try_into().ok())
        .map(u32::from_le_bytes)
        .ok_or_else(|| format!("file ends inside the header (at byte {at})"))
}

/// Parse the bytes of a `trace.bin` (module text).
pub fn parse_bin(b: &[u8]) -> Result<TraceData, String> {
    if b.len() < 32 || b[..8] != BIN_MAGIC {
        return Err("not a robotctl binary trace (no RCTLTRCE magic)".into());
    }
    let version = u32_at(b, 8)?;
    if !(1..=BIN_VERSION).contains(&version) {
        return Err(format!(
            "binary trace version {version}, this program reads 1 to {BIN_VERSION}"
        ));
    }
    let header_len = u32_at(b, 12)? as usize;
    let record_len = u32_at(b, 16)? as usize;
    let nx = u32_at(b, 20)? as usize;
    let nu = u32_at(b, 24)? as usize;
    let ncols = u32_at(b, 28)? as usize;
    if nx > MAX_STATES || nu > MAX_INPUTS || record_len == 0 || header_len > b.len() {
        return Err(format!(
            "inconsistent header: {nx} states, {nu} inputs, records of {record_len} bytes, header of {header_len}"
        ));
    }
    // Columns: name -> (offset in the record, kind).
    let mut cols = std::collections::HashMap::new();
    let (mut at, mut offset) = (32usize, 0usize);
    for _ in 0..ncols {
        let (Some(&code), Some(&len)) = (b.get(at), b.get(at + 1)) else {
            return Err("file ends inside the column list".into());
        };
        let kind = Kind::from_code(code)
            .ok_or_else(|| format!("unknown column type {code:#04x} at byte {at}"))?;
        let name = b
            .get(at + 2..at + 2 + len as usize)
            .and_then(|n| std::str::from_utf8(n).ok())
            .ok_or_else(|| format!("bad column name at byte {at}"))?;
        cols.insert(name.to_string(), (offset, kind));
        offset += kind.size();
        at += 2 + len as usize;
    }
    if at != header_len || offset != record_len {
        return Err(format!(
            "the column list ({at} bytes, records of {offset}) disagrees with the header ({header_len}, {record_len})"
        ));
    }
    let find = |name: &str, kind: Kind| -> Result<usize, String> {
        match cols.get(name) {
            Some((o, k)) if *k == kind => Ok(*o),
            Some(_) => Err(format!("column {name} has an unexpected type")),
            None => Err(format!("no column {name}")),
        }
    };
    let named = |prefix: &str, n: usize| -> Result<Vec<usize>, String> {
        (1..=n)
            .map(|i| find(&format!("{prefix}{i}"), Kind::F64))
            .collect()
    };
    let o_k = find("k", Kind::U64)?;
    let o_t = find("plant_time_ns", Kind::U64)?;
    let o_seq = find("sample_seq", Kind::U64)?;
    let o_p = find("period_ns", Kind::U64)?;
    let o_id = find("table_id", Kind::U64)?;
    let o_phase = find("phase", Kind::U32)?;
    let o_flags = find("cmd_flags", Kind::U32)?;
    let o_row = find("row_flags", Kind::U32)?;
    let (o_x, o_r, o_u, o_true) = (
        named("x", nx)?,
        named("xref", nx)?,
        named("u", nu)?,
        named("true", nx)?,
    );
    let o_f = find("contact_force_n", Kind::F64)?;
    // Version 2's columns (absent from version 1: 0).
    let o_tick = find("tick_mono_ns", Kind::U64).ok();
    let o_stamp = find("sample_stamp_mono_ns", Kind::U64).ok();
    // Version 3's (absent before: 0).
    let o_index = find("tick", Kind::U64).ok();
    let body = &b[header_len..];
    let n = body.len() / record_len;
    let mut rows = Vec::with_capacity(n);
    for rec in body.chunks_exact(record_len) {
        let u64_at = |o: usize| u64::from_le_bytes(rec[o..o + 8].try_into().unwrap_or([0; 8]));
        let f64_at = |o: usize| f64::from_le_bytes(rec[o..o + 8].try_into().unwrap_or([0; 8]));
        let w_at = |o: usize| u32::from_le_bytes(rec[o..o + 4].try_into().unwrap_or([0; 4]));
        let code = w_at(o_phase);
        let phase = phase_from_code(code)
            .ok_or_else(|| format!("record {} has an unknown phase code {code}", rows.len() + 1))?;
        let row_flags = w_at(o_row);
        let mut x = [0.0; MAX_STATES];
        let mut x_ref = [0.0; MAX_STATES];
        let mut u = [0.0; MAX_INPUTS];
        let mut truth = [0.0; MAX_STATES];
        for i in 0..nx {
            x[i] = f64_at(o_x[i]);
            x_ref[i] = f64_at(o_r[i]);
            truth[i] = f64_at(o_true[i]);
        }
        for i in 0..nu {
            u[i] = f64_at(o_u[i]);
        }
        rows.push(TraceRow {
            phase,
            k: u64_at(o_k),
            period_ns: u64_at(o_p),
            table_id: u64_at(o_id),
            plant_time_ns: u64_at(o_t),
            sample_seq: u64_at(o_seq),
            x,
            x_ref,
            u,
            cmd_flags: w_at(o_flags),
            true_x: (row_flags & ROW_TRUE_STATE != 0).then_some(truth),
            contact_force_n: (row_flags & ROW_CONTACT_FORCE != 0).then_some(f64_at(o_f)),
            tick_mono_ns: o_tick.map_or(0, u64_at),
            sample_stamp_mono_ns: o_stamp.map_or(0, u64_at),
            tick: o_index.map_or(0, u64_at),
        });
    }
    Ok(TraceData {
        nx,
        nu,
        rows,
        trailing_bytes: body.len() % record_len,
    })
}

/// Whether the binary trace at `path` holds at least one whole record (reads its header only).
pub fn bin_has_rows(path: &Path) -> bool {
    use std::io::Read;
    let mut h = [0u8; 32];
    let (Ok(mut f), Ok(meta)) = (File::open(path), std::fs::metadata(path)) else {
        return false;
    };
    if f.read_exact(&mut h).is_err() || h[..8] != BIN_MAGIC {
        return false;
    }
    let (Ok(header_len), Ok(record_len)) = (u32_at(&h, 12), u32_at(&h, 16)) else {
        return false;
    };
    meta.len() >= (header_len as u64) + (record_len as u64).max(1)
}

/// Read `trace.csv` (module text): columns by name; `contact_force_n` may be absent (traces
/// written before it existed).
pub fn read_csv(path: &Path) -> Result<TraceData, TraceReadError> {
    let text = settings::read_text_bounded(path, "a trace file", MAX_TRACE_BYTES)?;
    parse_csv(&text).map_err(|what| TraceReadError::Format {
        path: path.to_owned(),
        what,
    })
}

/// Parse the text of a `trace.csv` (module text).
pub fn parse_csv(text: &str) -> Result<TraceData, String> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or("empty file")?.split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let need = |name: &str| col(name).ok_or_else(|| format!("no column {name}"));
    let count = |prefix: &str| {
        (1..)
            .take_while(|i| col(&format!("{prefix}{i}")).is_some())
            .count()
    };
    let (nx, nu) = (count("x"), count("u"));
    if nx == 0 || nx > MAX_STATES || nu == 0 || nu > MAX_INPUTS {
        return Err(format!("{nx} state and {nu} input columns"));
    }
    let named = |prefix: &str, n: usize| -> Result<Vec<usize>, String> {
        (1..=n).map(|i| need(&format!("{prefix}{i}"))).collect()
    };
    let (c_k, c_phase, c_t, c_seq) = (
        need("k")?,
        need("phase")?,
        need("plant_time_s")?,
        need("sample_seq")?,
    );
    let (c_x, c_r, c_u, c_true) = (
        named("x", nx)?,
        named("xref", nx)?,
        named("u", nu)?,
        named("true", nx)?,
    );
    let (c_flags, c_p, c_id) = (need("cmd_flags")?, need("period_s")?, need("table_id")?);
    let c_f = col("contact_force_n");
    let (c_tick, c_stamp) = (col("tick_mono_ns"), col("sample_stamp_mono_ns"));
    let c_index = col("tick");
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let line_no = i + 2;
        let f: Vec<&str> = line.split(',').collect();
        let cell = |c: usize| {
            f.get(c)
                .copied()
                .ok_or_else(|| format!("line {line_no}: only {} fields", f.len()))
        };
        let num = |c: usize| -> Result<f64, String> {
            let s = cell(c)?;
            s.parse::<f64>().map_err(|_| {
                format!(
                    "line {line_no}: {s:?} in column {} is not a number",
                    header[c]
                )
            })
        };
        let int = |c: usize| -> Result<u64, String> {
            let s = cell(c)?;
            s.parse::<u64>().map_err(|_| {
                format!(
                    "line {line_no}: {s:?} in column {} is not an integer",
                    header[c]
                )
            })
        };
        let phase_s = cell(c_phase)?;
        let phase = phase_from_name(phase_s)
            .ok_or_else(|| format!("line {line_no}: unknown phase {phase_s:?}"))?;
        let mut x = [0.0; MAX_STATES];
        let mut x_ref = [0.0; MAX_STATES];
        let mut u = [0.0; MAX_INPUTS];
        for j in 0..nx {
            x[j] = num(c_x[j])?;
            x_ref[j] = num(c_r[j])?;
        }
        for j in 0..nu {
            u[j] = num(c_u[j])?;
        }
        let true_x = if cell(c_true[0])?.is_empty() {
            None
        } else {
            let mut t = [0.0; MAX_STATES];
            for j in 0..nx {
                t[j] = num(c_true[j])?;
            }
            Some(t)
        };
        let contact_force_n = match c_f {
            Some(c) if !cell(c)?.is_empty() => Some(num(c)?),
            _ => None,
        };
        let id = cell(c_id)?;
        let table_id = u64::from_str_radix(id, 16)
            .map_err(|_| format!("line {line_no}: table_id {id:?} is not hex"))?;
        rows.push(TraceRow {
            phase,
            k: int(c_k)?,
            period_ns: (num(c_p)? * 1e9).round() as u64,
            table_id,
            plant_time_ns: (num(c_t)? * 1e9).round() as u64,
            sample_seq: int(c_seq)?,
            x,
            x_ref,
            u,
            cmd_flags: int(c_flags)? as u32,
            true_x,
            contact_force_n,
            tick_mono_ns: c_tick.map_or(Ok(0), int)?,
            sample_stamp_mono_ns: c_stamp.map_or(Ok(0), int)?,
            tick: c_index.map_or(Ok(0), int)?,
        });
    }
    Ok(TraceData {
        nx,
        nu,
        rows,
        trailing_bytes: 0,
    })
}

/// The trace of a run directory: the binary form where there is one, else the CSV.
pub fn read_run_trace(dir: &Path) -> Result<TraceData, TraceReadError> {
    let bin = dir.join(BIN_FILE);
    if bin.exists() {
        read_bin(&bin)
    } else {
        read_csv(&dir.join(CSV_FILE))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(k: u64, with_truth: bool) -> TraceRow {
        let mut x = [0.0; MAX_STATES];
        let mut x_ref = [0.0; MAX_STATES];
        for i in 0..4 {
            x[i] = 0.1 * k as f64 + i as f64 / 3.0;
            x_ref[i] = -1.0 / (k as f64 + 7.0) + i as f64;
        }
        TraceRow {
            phase: if k < 2 { Phase::Approach } else { Phase::Run },
            k,
            period_ns: 70_000_000,
            table_id: 0xdead_beef_0000_0001 ^ k,
            plant_time_ns: k * 70_000_000 + 1,
            sample_seq: k + 3,
            x,
            x_ref,
            u: [1.5e-7 * k as f64, -2.0, 0.0, 0.0],
            cmd_flags: (k % 4) as u32,
            true_x: with_truth.then_some(x_ref),
            contact_force_n: k.is_multiple_of(2).then_some(k as f64 * 0.125),
            tick_mono_ns: 1_000_000_007 + k * 70_000_000,
            sample_stamp_mono_ns: 1_000_000_007 + k * 70_000_000 - k % 2,
            tick: 2 * k + 1,
        }
    }

    #[test]
    fn both_forms_round_trip_every_row_exactly() {
        let dir = std::env::temp_dir().join(format!("robotctl-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = TraceOut {
            dir: dir.clone(),
            nx: 4,
            nu: 2,
        };
        let rows: Vec<TraceRow> = (0..50).map(|k| row(k, k % 3 != 0)).collect();
        let mut w = TraceWriter::create(&out).unwrap();
        for r in &rows {
            w.write(r).unwrap();
        }
        assert_eq!(w.finish().unwrap(), 50);
        let bin = read_bin(&dir.join(BIN_FILE)).unwrap();
        assert_eq!((bin.nx, bin.nu, bin.trailing_bytes), (4, 2, 0));
        assert_eq!(bin.rows, rows);
        let csv = read_csv(&dir.join(CSV_FILE)).unwrap();
        assert_eq!(csv.rows, rows);
        assert_eq!(bin.run_rows().count(), 48);
        // The record length is what the module text says: 5*8 + 3*4 + 8*(3n + m + 1) for
        // version 1, two u64 more for version 2, one more for version 3.
        let bytes = std::fs::read(dir.join(BIN_FILE)).unwrap();
        let header = bin_header(4, 2);
        assert_eq!(bytes.len() - header.len(), 50 * (52 + 8 * 15 + 24));
        assert!(bin_has_rows(&dir.join(BIN_FILE)));
        std::fs::write(dir.join("empty.bin"), bin_header(4, 2)).unwrap();
        assert!(!bin_has_rows(&dir.join("empty.bin")));
        assert!(!bin_has_rows(&dir.join("missing.bin")));
        // A record cut short is not a row.
        let cut = parse_bin(&bytes[..bytes.len() - 5]).unwrap();
        assert_eq!((cut.rows.len(), cut.trailing_bytes), (49, 196 - 5));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_csv_header_keeps_the_old_columns_first() {
        let h = csv_header(4, 2);
        assert!(h.starts_with(
            "k,phase,plant_time_s,sample_seq,x1,x2,x3,x4,xref1,xref2,xref3,xref4,u1,u2,cmd_flags,true1"
        ));
        assert!(h.contains(",period_s,table_id,contact_force_n,"));
        assert!(h.ends_with(",contact_force_n,tick_mono_ns,sample_stamp_mono_ns,tick\n"));
        let mut line = String::new();
        csv_row(&mut line, &row(3, false), 4, 2);
        assert_eq!(line.split(',').count(), h.split(',').count());
    }

    #[test]
    fn damaged_files_are_errors_not_panics() {
        assert!(parse_bin(b"RCTLGAIN................................").is_err());
        let mut h = bin_header(4, 2);
        h[8] = 9;
        assert!(parse_bin(&h).unwrap_err().contains("version 9"));
        let h = bin_header(4, 2);
        assert!(parse_bin(&h[..40]).is_err());
        assert!(parse_csv("").is_err());
        assert!(parse_csv("k,phase\n1,run\n").is_err());
        let mut text = csv_header(4, 2);
        csv_row(&mut text, &row(2, true), 4, 2);
        let bad = text.replace(",run,", ",sprint,");
        assert!(parse_csv(&bad).unwrap_err().contains("sprint"));
        assert_eq!(parse_csv(&text).unwrap().rows.len(), 1);
    }
}
