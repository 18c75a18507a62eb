//! The plant's true state between the samples, as the run directory keeps it: `truth.csv`,
//! written by a collector thread of the daemon (never by the loop, never by the plant) from the
//! plant's `robotctl/I/truth` batches ([`msgs::TrueStateBatch`], published where `[plant]
//! true_state_every` asks for them), and read back for the report.
//!
//! # `truth.csv`
//!
//! One header line, `plant_time_s,true1..trueN` (`N` the plant's integrated states, the
//! model's own first and any backlash or actuator states after them), then one line per point in
//! plant time order: the plant's true state at the end of the first integration step that
//! reaches each multiple of the resolution (a lock-step plant's sub-step grid, a real-time
//! plant's RK4 steps). Values use Rust's shortest round-trip formatting. Points the plant could
//! not fit into a batch and batches the collector's buffer lost are counted
//! ([`TruthStats`]), never filled in.
//!
//! The collector subscribes before the plant starts and drains every [`DRAIN_EVERY`]; its last
//! drain is after the plant has stopped (a lock-step plant publishes an interval's points
//! before it answers the interval's step, so everything up to the run's last sample is in).

use bus::Port;
use msgs::TrueStateBatch;
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The file's name in a run directory.
pub const TRUTH_FILE: &str = "truth.csv";

/// How often the collector drains its subscriber.
pub const DRAIN_EVERY: Duration = Duration::from_millis(5);

/// The largest `truth.csv` read back (1 GiB, as the trace).
pub const MAX_TRUTH_BYTES: u64 = 1 << 30;

/// What the collector wrote.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TruthStats {
    /// Points written.
    pub points: u64,
    /// Batches received.
    pub batches: u64,
    /// Batches missing from the sequence (the subscriber's buffer overflowed).
    pub batches_lost: u64,
    /// Points the plant had no room for in a batch.
    pub points_dropped: u64,
}

/// Why the true state could not be collected.
#[derive(Debug, thiserror::Error)]
pub enum TruthError {
    #[error(transparent)]
    Bus(#[from] bus::BusError),
    #[error("cannot {action} {}: {error}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("the true-state collector thread panicked")]
    Panicked,
}

/// The header of a file of `n` states.
pub fn csv_header(n: usize) -> String {
    let mut h = String::from("plant_time_s");
    for i in 1..=n {
        let _ = write!(h, ",true{i}");
    }
    h
}

/// The lines of a batch (its first `n` states; a batch of fewer states leaves the rest empty).
pub fn csv_lines(out: &mut String, b: &TrueStateBatch, n: usize) {
    let live = (b.n_points as usize).min(msgs::TRUTH_POINTS);
    let ns = (b.n_states as usize).min(msgs::MAX_STATES);
    for p in 0..live {
        let _ = write!(out, "{}", b.plant_time_ns[p] as f64 * 1e-9);
        for i in 0..n {
            if i < ns {
                let _ = write!(out, ",{}", b.true_state[p][i]);
            } else {
                out.push(',');
            }
        }
        out.push('\n');
    }
}

/// The sequence bookkeeping of received batches: gaps are lost batches.
#[derive(Debug, Default)]
struct Sequence {
    next: Option<u64>,
}

impl Sequence {
    /// Batches lost before `seq` (a first batch after 0 lost those before it).
    fn lost_before(&mut self, seq: u64) -> u64 {
        let expected = self.next.unwrap_or(0);
        self.next = Some(seq + 1);
        seq.saturating_sub(expected)
    }
}

/// A running collector: its thread, its stop flag.
pub struct TruthCollector {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Result<TruthStats, TruthError>>,
}

impl TruthCollector {
    /// Subscribe to instance `instance`'s true-state batches and write them into
    /// `dir/truth.csv` (`n_states` columns) until [`Self::finish`]. Returns once the
    /// subscriber exists, or with the error that kept it from being made.
    pub fn start(instance: &str, dir: &Path, n_states: usize) -> Result<Self, TruthError> {
        let path = dir.join(TRUTH_FILE);
        let file = File::create(&path).map_err(|error| TruthError::Io {
            action: "create",
            path: path.clone(),
            error,
        })?;
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<(), TruthError>>(1);
        let (instance, stop_t, path_t) = (instance.to_string(), stop.clone(), path.clone());
        let thread = std::thread::Builder::new()
            .name("truth".into())
            .spawn(move || {
                let _ = bus::rtsetup::lower_this_thread("true-state collector");
                let ports = (|| {
                    let node = bus::node(&instance, "truth")?;
                    let service = bus::truth_service(&node, &instance)?;
                    let sub = service
                        .subscriber_builder()
                        .create()
                        .map_err(bus::create_failed(Port::TruthSubscriber))?;
                    Ok::<_, bus::BusError>((node, service, sub))
                })();
                let (_node, _service, sub) = match ports {
                    Ok(p) => {
                        let _ = ready_tx.send(Ok(()));
                        p
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.into()));
                        return Ok(TruthStats::default());
                    }
                };
                collect(&sub, BufWriter::new(file), n_states, &stop_t, &path_t)
            })
            .map_err(|error| TruthError::Io {
                action: "start the collector for",
                path: path.clone(),
                error,
            })?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self { stop, thread }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => Err(TruthError::Panicked),
        }
    }

    /// Drain what is left (call after the plant has stopped) and close the file.
    pub fn finish(self) -> Result<TruthStats, TruthError> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().map_err(|_| TruthError::Panicked)?
    }
}

fn collect(
    sub: &bus::TruthSubscriber,
    mut w: BufWriter<File>,
    n: usize,
    stop: &AtomicBool,
    path: &Path,
) -> Result<TruthStats, TruthError> {
    let io = |action: &'static str| {
        move |error| TruthError::Io {
            action,
            path: path.to_owned(),
            error,
        }
    };
    writeln!(w, "{}", csv_header(n)).map_err(io("write"))?;
    let mut stats = TruthStats::default();
    let mut seq = Sequence::default();
    let mut text = String::new();
    loop {
        // The flag is read before the drain: the drain after it was set is the last.
        let last = stop.load(Ordering::Relaxed);
        while let Some(b) = sub
            .receive()
            .map_err(bus::receive_failed(Port::TruthSubscriber))?
        {
            let b: TrueStateBatch = *b;
            stats.batches += 1;
            stats.batches_lost += seq.lost_before(b.seq);
            stats.points_dropped += b.dropped_points;
            stats.points += u64::from(b.n_points.min(msgs::TRUTH_POINTS as u32));
            text.clear();
            csv_lines(&mut text, &b, n);
            w.write_all(text.as_bytes()).map_err(io("write"))?;
        }
        if last {
            break;
        }
        std::thread::sleep(DRAIN_EVERY);
    }
    w.flush().map_err(io("write"))?;
    Ok(stats)
}

/// `truth.csv` read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TruthData {
    /// Number of state columns.
    pub n_states: usize,
    /// Plant time of each point, s.
    pub t_s: Vec<f64>,
    /// The state of each point (NaN where a column was empty).
    pub x: Vec<Vec<f64>>,
}

/// Parse the text of a `truth.csv`.
pub fn parse_csv(text: &str) -> Result<TruthData, String> {
    let mut lines = text.lines();
    let header = lines.next().ok_or("empty file (no header)")?;
    let cols: Vec<&str> = header.split(',').collect();
    if cols.first() != Some(&"plant_time_s") {
        return Err(format!(
            "the header starts with {:?}, not plant_time_s",
            settings::clip(cols.first().copied().unwrap_or(""))
        ));
    }
    let n = cols.len() - 1;
    for (i, c) in cols[1..].iter().enumerate() {
        if *c != format!("true{}", i + 1) {
            return Err(format!(
                "column {} is {:?}, not true{}",
                i + 2,
                settings::clip(c),
                i + 1
            ));
        }
    }
    let mut out = TruthData {
        n_states: n,
        ..TruthData::default()
    };
    for (ln, line) in lines.enumerate() {
        if line.is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != n + 1 {
            return Err(format!(
                "line {}: {} fields, the header has {}",
                ln + 2,
                f.len(),
                n + 1
            ));
        }
        let num = |s: &str| -> Result<f64, String> {
            if s.is_empty() {
                return Ok(f64::NAN);
            }
            s.parse::<f64>()
                .map_err(|_| format!("line {}: {:?} is not a number", ln + 2, settings::clip(s)))
        };
        out.t_s.push(num(f[0])?);
        out.x
            .push(f[1..].iter().map(|s| num(s)).collect::<Result<_, _>>()?);
    }
    Ok(out)
}

/// Read a run directory's `truth.csv`, if it has one.
pub fn read_run_truth(dir: &Path) -> Result<Option<TruthData>, TruthReadError> {
    let path = dir.join(TRUTH_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text = settings::read_text_bounded(&path, "a true-state file", MAX_TRUTH_BYTES)?;
    parse_csv(&text)
        .map(Some)
        .map_err(|what| TruthReadError::Invalid { path, what })
}

/// Why `truth.csv` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TruthReadError {
    #[error(transparent)]
    File(#[from] settings::FileError),
    #[error("{}: {what}", path.display())]
    Invalid { path: PathBuf, what: String },
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(seq: u64, points: &[(u64, [f64; 2])]) -> TrueStateBatch {
        let mut b = TrueStateBatch {
            seq,
            n_points: points.len() as u32,
            n_states: 2,
            ..TrueStateBatch::default()
        };
        for (i, (t, x)) in points.iter().enumerate() {
            b.plant_time_ns[i] = *t;
            b.true_state[i][..2].copy_from_slice(x);
        }
        b
    }

    #[test]
    fn lines_round_trip_through_the_reader_to_the_bit() {
        let b = batch(
            0,
            &[(10_000_000, [0.1, -1.0 / 3.0]), (20_000_000, [1e-300, 2.5])],
        );
        let mut text = csv_header(2) + "\n";
        csv_lines(&mut text, &b, 2);
        let d = parse_csv(&text).unwrap();
        assert_eq!(d.n_states, 2);
        assert_eq!(d.t_s, vec![0.01, 0.02]);
        assert_eq!(d.x, vec![vec![0.1, -1.0 / 3.0], vec![1e-300, 2.5]]);
    }

    #[test]
    fn a_gap_in_the_sequence_is_counted_as_lost_batches() {
        let mut s = Sequence::default();
        assert_eq!(s.lost_before(0), 0);
        assert_eq!(s.lost_before(1), 0);
        assert_eq!(s.lost_before(5), 3);
        assert_eq!(s.lost_before(6), 0);
        // A collector that joined late: the batches before its first count as lost.
        assert_eq!(Sequence::default().lost_before(2), 2);
    }

    #[test]
    fn a_malformed_file_is_refused_naming_the_line() {
        let e = parse_csv("plant_time_s,true1\n0.1,abc\n").unwrap_err();
        assert!(e.contains("line 2") && e.contains("abc"), "{e}");
        let e = parse_csv("t,true1\n").unwrap_err();
        assert!(e.contains("plant_time_s"), "{e}");
        let e = parse_csv("plant_time_s,true1,true2\n0.1,1\n").unwrap_err();
        assert!(e.contains("2 fields"), "{e}");
    }
}
