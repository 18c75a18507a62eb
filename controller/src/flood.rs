//! A control-plane flood, a test tool (`controller plane-flood`, hidden; `scripts/plane-flood.sh`
//! runs it against a real-time pair): `connections` connections opened at once to a daemon's
//! socket, then one request line sent on each in turn at `rate_per_s / connections` per second
//! per connection for `duration` (each waits for its reply before the next), and every reply
//! classified: answered `ok`, `rate_limited`, another error, none. A connection the daemon
//! refused at accept (`too_many_connections`, [`crate::plane::MAX_CONNECTIONS`]) is counted and
//! not used again.

use serde::Serialize;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum FloodError {
    #[error("plane-flood: {what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    #[error("plane-flood: {0}")]
    Options(String),
    #[error("plane-flood: a connection's thread panicked")]
    Panicked,
}

#[derive(Debug, Clone)]
pub struct FloodOptions {
    /// The daemon's socket ([`crate::plane::socket_path`]).
    pub socket: PathBuf,
    /// Connections opened before the first request.
    pub connections: usize,
    /// Requests per second over all connections together (asked; what the replies allow is
    /// `achieved_per_s`).
    pub rate_per_s: f64,
    pub duration: Duration,
    /// The request line, without its newline.
    pub line: String,
}

/// What the flood did and what the daemon answered.
#[derive(Debug, Default, Clone, Serialize)]
pub struct FloodReport {
    pub connections: usize,
    pub rate_per_s_asked: f64,
    pub duration_s: f64,
    pub request: String,
    /// Connections refused by the daemon at accept (`too_many_connections`).
    pub connections_refused: u64,
    /// The refusal's message, as the daemon wrote it.
    pub connection_refusal: Option<String>,
    /// Connections that could not be made, or closed without a reply.
    pub connections_failed: u64,
    pub requests_sent: u64,
    pub replies_ok: u64,
    pub replies_rate_limited: u64,
    pub replies_other_error: u64,
    /// Requests without a reply (the connection closed, or no reply within 5 s).
    pub no_reply: u64,
    /// The longest `ok` reply line, bytes.
    pub ok_reply_bytes_max: usize,
    /// Requests per second sent over the flood's wall time.
    pub achieved_per_s: f64,
    pub wall_time_s: f64,
}

impl FloodReport {
    fn add(&mut self, o: &FloodReport) {
        self.connections_refused += o.connections_refused;
        if self.connection_refusal.is_none() {
            self.connection_refusal.clone_from(&o.connection_refusal);
        }
        self.connections_failed += o.connections_failed;
        self.requests_sent += o.requests_sent;
        self.replies_ok += o.replies_ok;
        self.replies_rate_limited += o.replies_rate_limited;
        self.replies_other_error += o.replies_other_error;
        self.no_reply += o.no_reply;
        self.ok_reply_bytes_max = self.ok_reply_bytes_max.max(o.ok_reply_bytes_max);
    }
}

const REPLY_TIMEOUT: Duration = Duration::from_secs(5);

/// One connection's share of the flood, on its own thread.
fn one_connection(
    stream: std::io::Result<UnixStream>,
    line: &[u8],
    every: Duration,
    until: Instant,
) -> FloodReport {
    let mut r = FloodReport::default();
    let Ok(stream) = stream else {
        r.connections_failed = 1;
        return r;
    };
    if stream.set_read_timeout(Some(REPLY_TIMEOUT)).is_err() {
        r.connections_failed = 1;
        return r;
    }
    let mut writer = &stream;
    let mut reader = BufReader::new(&stream);
    let mut reply = String::new();
    let mut next = Instant::now();
    while next < until {
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        next += every;
        r.requests_sent += 1;
        // A refused connection's reply is there to read even when the write fails.
        let _ = writer.write_all(line);
        reply.clear();
        match reader.read_line(&mut reply) {
            Ok(n) if n > 0 => {}
            _ => {
                r.no_reply += 1;
                if r.requests_sent == 1 {
                    r.connections_failed = 1;
                }
                return r;
            }
        }
        if reply.contains("\"too_many_connections\"") {
            r.requests_sent -= 1;
            r.connections_refused = 1;
            r.connection_refusal = serde_json::from_str::<serde_json::Value>(&reply)
                .ok()
                .and_then(|v| v["error"]["message"].as_str().map(str::to_string));
            return r;
        } else if reply.contains("\"ok\":true") {
            r.replies_ok += 1;
            r.ok_reply_bytes_max = r.ok_reply_bytes_max.max(reply.len());
        } else if reply.contains("\"rate_limited\"") {
            r.replies_rate_limited += 1;
        } else {
            r.replies_other_error += 1;
        }
    }
    r
}

/// Run the flood.
pub fn run(opts: &FloodOptions) -> Result<FloodReport, FloodError> {
    let rate_ok = opts.rate_per_s.is_finite() && opts.rate_per_s > 0.0;
    if opts.connections == 0 || !rate_ok || opts.duration.is_zero() {
        return Err(FloodError::Options(format!(
            "connections ({}), rate ({}/s) and duration ({:?}) must be positive",
            opts.connections, opts.rate_per_s, opts.duration
        )));
    }
    let per_connection = opts.rate_per_s / opts.connections as f64;
    let every = Duration::from_secs_f64(1.0 / per_connection);
    let mut line = opts.line.clone().into_bytes();
    line.push(b'\n');
    // Every connection first (the daemon accepts them in order: those past its cap are
    // refused), then the requests.
    let streams: Vec<_> = (0..opts.connections)
        .map(|_| UnixStream::connect(&opts.socket))
        .collect();
    let started = Instant::now();
    let until = started + opts.duration;
    let threads = streams
        .into_iter()
        .enumerate()
        .map(|(i, s)| {
            let line = line.clone();
            std::thread::Builder::new()
                .name(format!("flood-{i}"))
                .spawn(move || one_connection(s, &line, every, until))
                .map_err(|source| FloodError::Io {
                    what: "cannot start a connection's thread".into(),
                    source,
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut report = FloodReport {
        connections: opts.connections,
        rate_per_s_asked: opts.rate_per_s,
        duration_s: opts.duration.as_secs_f64(),
        request: opts.line.clone(),
        ..Default::default()
    };
    for t in threads {
        report.add(&t.join().map_err(|_| FloodError::Panicked)?);
    }
    report.wall_time_s = started.elapsed().as_secs_f64();
    report.achieved_per_s = report.requests_sent as f64 / report.wall_time_s.max(1e-9);
    Ok(report)
}
