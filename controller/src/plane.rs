//! The control plane: a tokio server on a Unix socket, newline-delimited JSON.
//!
//! - Socket: `$XDG_RUNTIME_DIR/robotctl/<instance>.sock`; where `XDG_RUNTIME_DIR` is unset,
//!   `/tmp/robotctl-<uid>/<instance>.sock`. The directory is made with mode 0700 and must be
//!   owned by this user (else the daemon refuses to start), the socket is 0600, and every peer's
//!   uid is checked with `SO_PEERCRED` against the daemon's effective uid ([`check_peer`]).
//! - Request: `{"id": n, "req": "...", "args": {...}}`; reply `{"id": n, "ok": true, "result":
//!   ...}` or `{"id": n, "ok": false, "error": {"code": "...", "message": "..."}}`. A line over
//!   [`MAX_REQUEST_BYTES`], malformed JSON, an unknown request or bad arguments get an error
//!   reply (the connection stays open).
//! - Requests: `status`, `stats` (`{"buckets": true}` adds the raw histogram buckets),
//!   `set-period {"period": "60ms"}`, `arm`, `disarm`, `start`, `hold`, `stop`,
//!   `record {"action": "start"|"stop"}`, and `subscribe {"topics": ["/state", ...],
//!   "rate_hz": 10}` (all topics without `topics`; each at most `rate_hz` lines a second, the
//!   feed's rate without it; events never decimated): the reply names the feed's topics with their JSON Schemas and
//!   its rate, and then the connection streams the live feed, one line per message (`{"topic",
//!   "log_time_ns", "data"}`), until the client closes it ([`crate::feed`]). A subscribed
//!   connection reads no more requests; at most [`MAX_SUBSCRIBERS`] (4) at once
//!   (`too_many_subscribers`), and one that does not take a line within
//!   [`SUBSCRIBER_WRITE_TIMEOUT`] (2 s) is closed.
//!
//! # Limits
//!
//! | limit | value | over it |
//! | --- | --- | --- |
//! | request line | [`MAX_REQUEST_BYTES`] (4096 bytes) | `too_large` reply, the line skipped |
//! | requests of one connection | [`RATE_PER_S`] (200/s), burst [`RATE_BURST`] (100) | `rate_limited` reply |
//! | requests of all connections together | [`DAEMON_RATE_PER_S`] (2000/s), burst [`DAEMON_RATE_BURST`] (400) | `rate_limited` reply, except `stop`, `hold` and `disarm` |
//! | connections open at once | [`MAX_CONNECTIONS`] (16) | one `too_many_connections` reply at accept, then closed |
//!
//! Sized for the daemon's own clients with room to spare: `controller soak` and `jitter-test`
//! make one connection per request, about 6 requests/s (a `status` every 200 ms, a `stats`
//! every 25th, swaps, `arm`/`start`); a fleet bridge holds one connection per pair and may use
//! all of its connection's 200/s; `ctl` is one short connection. Together about 210/s on two
//! connections: the daemon-wide limit is ten times that, the cap eight times. A refused
//! request costs a read and one write of a reply made once (no allocation, no parsing), and
//! its connection is not read again for 5 ms (one interval of its own limit): a client that
//! pipelines past a limit gets at most 200 refusals a second per connection, so the plane's
//! work under any flood is at most the daemon-wide rate plus 200 refusals a second for each of
//! the 16 connections. A refused connection costs one write, without a task. Both are counted ([`PlaneLoad`]: `status`
//! and `stats` carry them as `plane`).
//!
//! The plane and the supervision share the run's "supervisor" thread, which runs at `SCHED_OTHER`
//! nice [`bus::rtsetup::NON_RT_NICE`] once the loop thread and the plant are started, below
//! both loops (`crate::launch`); so does the telemetry collector.
//!
//! The loop and the plane share state only through lock-free hand-offs: requests and replies
//! through two SPSC rings ([`runtime::swap::link`]), owned on this side by one task
//! ([`loop_client`]) that every connection talks to through a channel; `status` reads the
//! loop's relaxed atomics ([`runtime::telemetry::Live`]); `stats` the collector thread's latest
//! snapshot (a lock between two non-real-time threads; the loop never takes it).

use runtime::swap::{Accepted, LoopReply, LoopRequest, LoopRequestKind, PlaneLink};
use runtime::telemetry::Live;
use runtime::types::{DaemonState, Phase, StateRequest};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{mpsc, oneshot};

/// Longest request line, bytes (without the newline).
pub const MAX_REQUEST_BYTES: usize = 4096;
/// Requests per second a connection may sustain, and its burst.
pub const RATE_PER_S: f64 = 200.0;
pub const RATE_BURST: f64 = 100.0;
/// Requests per second all connections together may sustain (a token bucket the connections
/// share), and their burst: ten times what the soak and a fleet bridge ask together (module
/// docs, "Limits").
pub const DAEMON_RATE_PER_S: u64 = 2000;
pub const DAEMON_RATE_BURST: u64 = 400;
/// Connections open at once; the next one gets one `too_many_connections` error reply and is
/// closed at accept.
pub const MAX_CONNECTIONS: u64 = 16;
/// Connections streaming the live feed at once (`subscribe`); the next is refused
/// (`too_many_subscribers`), so that the connections left serve requests such as `stop`.
pub const MAX_SUBSCRIBERS: u64 = 4;
/// How long one line of the feed may take to write to a subscriber before it is dropped (a
/// client that stopped reading).
pub const SUBSCRIBER_WRITE_TIMEOUT: Duration = Duration::from_secs(2);
/// The range of `subscribe`'s `rate_hz` (lines a second per topic).
pub const MIN_SUBSCRIBE_RATE_HZ: f64 = 0.01;
pub const MAX_SUBSCRIBE_RATE_HZ: f64 = 1000.0;
/// How long a request waits for the loop's reply (the loop takes requests at every tick).
pub const LOOP_REPLY_TIMEOUT: Duration = Duration::from_secs(2);

#[derive(Debug, thiserror::Error)]
pub enum PlaneError {
    #[error("control plane directory {dir}: {what}")]
    Directory { dir: PathBuf, what: String },
    #[error("control plane socket {path}: {what}")]
    Socket { path: PathBuf, what: String },
}

pub use ::plane::{socket_dir, socket_path};

// The sockets' directory is named as the bus's services are.
const _: () = assert!(const_str_eq(::plane::SOCKET_DIR_NAME, msgs::SERVICE_PREFIX));

const fn const_str_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// A peer may talk to the daemon only as the daemon's own user.
pub fn check_peer(peer_uid: u32, own_uid: u32) -> Result<(), String> {
    if peer_uid == own_uid {
        Ok(())
    } else {
        Err(format!(
            "peer uid {peer_uid} is not the daemon's uid {own_uid}"
        ))
    }
}

/// Make the socket directory (0700, ours) and bind the socket (0600). A stale socket (nobody
/// listening) is removed; a live one is an error (the instance runs already).
pub fn bind(instance: &str) -> Result<(UnixListener, PathBuf), PlaneError> {
    bind_in(&socket_dir(), instance)
}

/// The socket directory `dir`, made safely ours: created with mode 0700 where it is absent,
/// never followed where it is a symbolic link (opened `O_NOFOLLOW | O_DIRECTORY`), and the
/// opened directory checked (owned by this user, mode 0700) before anything is made in it.
/// Nothing is changed in a directory that fails a check (no chmod: a link planted by another
/// user must not get its target's mode changed). Its parents are not ours to check.
pub fn private_dir(dir: &Path) -> Result<(), PlaneError> {
    use nix::fcntl::{OFlag, open};
    use nix::sys::stat::{Mode, fstat};
    use std::os::unix::fs::DirBuilderExt;
    let derr = |what: String| PlaneError::Directory {
        dir: dir.to_path_buf(),
        what,
    };
    if let Some(parent) = dir.parent()
        && !parent.as_os_str().is_empty()
    {
        std::fs::create_dir_all(parent)
            .map_err(|e| derr(format!("cannot create its parent: {e}")))?;
    }
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(derr(format!("cannot create: {e}"))),
    }
    let fd = open(
        dir,
        OFlag::O_RDONLY | OFlag::O_DIRECTORY | OFlag::O_NOFOLLOW | OFlag::O_CLOEXEC,
        Mode::empty(),
    )
    .map_err(|e| match e {
        // Linux answers a link with ENOTDIR (O_DIRECTORY) or ELOOP (O_NOFOLLOW).
        nix::errno::Errno::ELOOP | nix::errno::Errno::ENOTDIR
            if std::fs::symlink_metadata(dir).is_ok_and(|m| m.file_type().is_symlink()) =>
        {
            derr(
            "is a symbolic link: refused (robotctl never follows a link to its socket directory; remove the link, or set XDG_RUNTIME_DIR)".into(),
        )
        }
        nix::errno::Errno::ENOTDIR => derr("is not a directory: remove it, or set XDG_RUNTIME_DIR".into()),
        e => derr(format!("cannot open: {e}")),
    })?;
    let st = fstat(&fd).map_err(|e| derr(format!("cannot stat: {e}")))?;
    let uid = nix::unistd::geteuid().as_raw();
    if st.st_uid != uid {
        return Err(derr(format!(
            "owned by uid {}, not by this user ({uid}): refused (remove it, or set XDG_RUNTIME_DIR to a directory of yours)",
            st.st_uid
        )));
    }
    let mode = st.st_mode & 0o7777;
    if mode != 0o700 {
        return Err(derr(format!(
            "has mode {mode:04o}, not 0700: refused (other users could reach the control sockets; `chmod 700 {}`)",
            dir.display()
        )));
    }
    Ok(())
}

/// [`bind`] in the directory `dir` (checked by [`private_dir`]).
pub fn bind_in(dir: &Path, instance: &str) -> Result<(UnixListener, PathBuf), PlaneError> {
    use std::os::unix::fs::PermissionsExt;
    private_dir(dir)?;
    let path = dir.join(format!("{instance}.sock"));
    let serr = |what: String| PlaneError::Socket {
        path: path.clone(),
        what,
    };
    if path.exists() {
        if std::os::unix::net::UnixStream::connect(&path).is_ok() {
            return Err(serr(format!(
                "a daemon of instance {instance:?} is already listening"
            )));
        }
        std::fs::remove_file(&path).map_err(|e| serr(format!("cannot remove stale: {e}")))?;
    }
    let listener = UnixListener::bind(&path).map_err(|e| serr(format!("cannot bind: {e}")))?;
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
        .map_err(|e| serr(format!("cannot set mode 0600: {e}")))?;
    Ok((listener, path))
}

/// What the plane knows besides the loop's atomics.
pub struct PlaneContext {
    pub instance: String,
    pub model: String,
    pub mode: String,
    pub live: Arc<Live>,
    /// The periods with a table (a swap to another is refused), ns.
    pub periods_ns: Vec<u64>,
    /// The input delay the table was designed for (`[design] input_delay`), ns.
    pub input_delay_ns: u64,
    pub k_final: u64,
    pub started: Instant,
    /// The run's stop flag: `stop` sets it too, so a daemon still waiting for its plant (not
    /// ticking yet) stops as well.
    pub stop: Arc<std::sync::atomic::AtomicBool>,
    /// The plane's own counters and its daemon-wide rate limit.
    pub load: PlaneLoad,
    /// The run's live feed (`subscribe`).
    pub view: crate::feed::LiveView,
    /// The Foxglove live view's address, `ws://HOST:PORT` (`--foxglove`).
    pub foxglove: Option<String>,
}

/// The plane's counters (relaxed atomics: figures, not synchronisation) and the token bucket
/// all connections share.
#[derive(Debug, Default)]
pub struct PlaneLoad {
    /// Connections open now.
    pub connections: AtomicU64,
    /// Connections accepted and served since the start.
    pub connections_accepted: AtomicU64,
    /// Connections refused at accept: [`MAX_CONNECTIONS`] were open.
    pub connections_refused: AtomicU64,
    /// Request lines read (refused ones included).
    pub requests: AtomicU64,
    /// Request lines refused by a rate limit (their connection's or the daemon's).
    pub requests_refused: AtomicU64,
    /// Of those, refused by the daemon-wide limit.
    pub requests_refused_daemon: AtomicU64,
    /// Connections streaming the live feed now (`subscribe`).
    pub subscribers: AtomicU64,
    /// The daemon-wide limit.
    pub rate: DaemonRate,
}

impl PlaneLoad {
    /// The counters and the limits, as `status` and `stats` show them (`plane`).
    pub fn json(&self) -> Value {
        let c = |a: &AtomicU64| a.load(Ordering::Relaxed);
        json!({
            "connections": c(&self.connections),
            "connections_accepted": c(&self.connections_accepted),
            "connections_refused": c(&self.connections_refused),
            "requests": c(&self.requests),
            "requests_refused": c(&self.requests_refused),
            "requests_refused_daemon": c(&self.requests_refused_daemon),
            "subscribers": c(&self.subscribers),
            "limits": {
                "subscribers": MAX_SUBSCRIBERS,
                "connections": MAX_CONNECTIONS,
                "rate_per_s": DAEMON_RATE_PER_S,
                "rate_burst": DAEMON_RATE_BURST,
                "connection_rate_per_s": RATE_PER_S,
                "connection_rate_burst": RATE_BURST,
            },
        })
    }
}

/// The daemon-wide token bucket as a generic cell rate algorithm on one atomic: the
/// theoretical arrival time of the next request (ns since the bucket's origin) moves on by
/// `1 / rate` per request allowed, and a request is allowed while it is no more than the
/// burst's worth ahead of now. No lock, no allocation; a compare-exchange retried only when
/// another thread allowed one meanwhile.
#[derive(Debug)]
pub struct DaemonRate {
    origin: Instant,
    tat_ns: AtomicU64,
}

impl Default for DaemonRate {
    fn default() -> Self {
        Self {
            origin: Instant::now(),
            tat_ns: AtomicU64::new(0),
        }
    }
}

impl DaemonRate {
    const INTERVAL_NS: u64 = 1_000_000_000 / DAEMON_RATE_PER_S;
    const TOLERANCE_NS: u64 = (DAEMON_RATE_BURST - 1) * Self::INTERVAL_NS;

    /// One request now: allowed (and counted against the bucket) or not.
    pub fn allow(&self) -> bool {
        let now = u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.allow_at(now)
    }

    /// One request at `now_ns` (since the origin).
    fn allow_at(&self, now_ns: u64) -> bool {
        let mut tat = self.tat_ns.load(Ordering::Relaxed);
        loop {
            let base = tat.max(now_ns);
            if base - now_ns > Self::TOLERANCE_NS {
                return false;
            }
            match self.tat_ns.compare_exchange_weak(
                tat,
                base + Self::INTERVAL_NS,
                Ordering::Relaxed,
                Ordering::Relaxed,
            ) {
                Ok(_) => return true,
                Err(t) => tat = t,
            }
        }
    }
}

/// An open connection, counted in [`PlaneLoad::connections`] while it lives.
struct Counted(Arc<PlaneContext>);

impl Drop for Counted {
    fn drop(&mut self) {
        self.0.load.connections.fetch_sub(1, Ordering::Relaxed);
    }
}

/// The refusal of a connection over [`MAX_CONNECTIONS`] (one line, made once).
pub fn too_many_connections_reply() -> &'static str {
    static LINE: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    LINE.get_or_init(|| {
        error_reply(
            &Value::Null,
            "too_many_connections",
            &format!(
                "the daemon has {MAX_CONNECTIONS} control-plane connections open, its most: this one is closed (close another, or try again later)"
            ),
        )
    })
}

/// The refusal of a request over its connection's limit (one line, made once).
fn connection_rate_reply() -> &'static str {
    static LINE: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    LINE.get_or_init(|| {
        error_reply(
            &Value::Null,
            "rate_limited",
            &format!("more than {RATE_PER_S} requests per second on this connection"),
        )
    })
}

/// The refusal of a request over the daemon-wide limit (one line, made once).
fn daemon_rate_reply() -> &'static str {
    static LINE: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    LINE.get_or_init(|| {
        error_reply(
            &Value::Null,
            "rate_limited",
            &format!(
                "more than {DAEMON_RATE_PER_S} requests per second on all connections together (the daemon's limit): try again later"
            ),
        )
    })
}

/// The loop's reply, or why there is none (`busy`).
type ReplyTx = oneshot::Sender<Result<LoopReply, &'static str>>;
type ToLoop = (LoopRequestKind, ReplyTx);

/// The one owner of the plane's ends of the rings: forwards requests, matches replies.
async fn loop_client(mut link: PlaneLink, mut rx: mpsc::Receiver<ToLoop>) {
    let mut waiting: HashMap<u64, (Instant, ReplyTx)> = HashMap::new();
    let mut next_id: u64 = 1;
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            msg = rx.recv() => {
                let Some((kind, reply)) = msg else { return };
                let id = next_id;
                next_id += 1;
                match link.requests.push(LoopRequest { id, kind }) {
                    Ok(()) => {
                        waiting.insert(id, (Instant::now(), reply));
                    }
                    Err(_) => {
                        let _ = reply.send(Err("busy"));
                    }
                }
            }
            _ = tick.tick(), if !waiting.is_empty() => {
                while let Ok(r) = link.replies.pop() {
                    if let Some((_, tx)) = waiting.remove(&r.id) {
                        let _ = tx.send(Ok(r));
                    }
                }
                let now = Instant::now();
                waiting.retain(|_, (since, _)| now.duration_since(*since) < LOOP_REPLY_TIMEOUT);
            }
        }
    }
}

/// Serve the control plane until the listener is dropped (the task is aborted at the end of
/// the run).
pub async fn serve(listener: UnixListener, ctx: Arc<PlaneContext>, link: PlaneLink) {
    let (tx, rx) = mpsc::channel::<ToLoop>(64);
    tokio::spawn(loop_client(link, rx));
    let own_uid = nix::unistd::geteuid().as_raw();
    loop {
        let Ok((stream, _)) = listener.accept().await else {
            continue;
        };
        let load = &ctx.load;
        if load.connections.load(Ordering::Relaxed) >= MAX_CONNECTIONS {
            // Refused here, without a task: one write (a fresh socket has room for it), then
            // closed.
            load.connections_refused.fetch_add(1, Ordering::Relaxed);
            if let Ok(s) = stream.into_std() {
                use std::io::Write;
                let _ = (&s).write(too_many_connections_reply().as_bytes());
            }
            continue;
        }
        load.connections.fetch_add(1, Ordering::Relaxed);
        load.connections_accepted.fetch_add(1, Ordering::Relaxed);
        let counted = Counted(ctx.clone());
        let ctx = ctx.clone();
        let tx = tx.clone();
        tokio::spawn(async move {
            let _counted = counted;
            let peer = stream.peer_cred().map(|c| c.uid());
            match peer {
                Ok(uid) => match check_peer(uid, own_uid) {
                    Ok(()) => {
                        tracing::debug!(uid, "control plane: connection accepted");
                        connection(stream, ctx, tx).await;
                        tracing::debug!(uid, "control plane: connection closed");
                    }
                    Err(why) => {
                        tracing::warn!(%why, "control plane: connection refused");
                        refuse(stream, &why).await;
                    }
                },
                Err(e) => refuse(stream, &format!("cannot read the peer's credentials: {e}")).await,
            }
        });
    }
}

async fn refuse(mut stream: UnixStream, why: &str) {
    let line = error_reply(&Value::Null, "forbidden", why);
    let _ = stream.write_all(line.as_bytes()).await;
}

fn error_reply(id: &Value, code: &str, message: &str) -> String {
    let mut s =
        json!({"id": id, "ok": false, "error": {"code": code, "message": message}}).to_string();
    s.push('\n');
    s
}

fn ok_reply(id: &Value, result: Value) -> String {
    let mut s = json!({"id": id, "ok": true, "result": result}).to_string();
    s.push('\n');
    s
}

/// A token bucket.
struct Rate {
    tokens: f64,
    last: Instant,
}

impl Rate {
    fn new() -> Self {
        Self {
            tokens: RATE_BURST,
            last: Instant::now(),
        }
    }

    fn allow(&mut self) -> bool {
        let now = Instant::now();
        self.tokens = (self.tokens + now.duration_since(self.last).as_secs_f64() * RATE_PER_S)
            .min(RATE_BURST);
        self.last = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// The requests the daemon-wide limit never refuses: those that stop or hold the motion
/// (`stop`, `hold`, `disarm`), so that a flood on other connections cannot keep an operator from
/// stopping the pair (their own connection's limit still applies). A look for the names' bytes
/// first: the parser runs only on a line that has one, never on a flood of `stats`.
fn stops_the_motion(line: &[u8]) -> bool {
    const NAMES: [&[u8]; 3] = [b"\"stop\"", b"\"hold\"", b"\"disarm\""];
    NAMES.iter().any(|n| line.windows(n.len()).any(|w| w == *n))
        && matches!(
            parse_request(line),
            Ok((
                _,
                Request::Stop | Request::State(StateRequest::Hold | StateRequest::Disarm)
            ))
        )
}

/// A reply line: made for the request, or one of the refusals made once.
enum Reply {
    Made(String),
    Fixed(&'static str),
}

impl Reply {
    fn as_bytes(&self) -> &[u8] {
        match self {
            Reply::Made(s) => s.as_bytes(),
            Reply::Fixed(s) => s.as_bytes(),
        }
    }
}

async fn connection(stream: UnixStream, ctx: Arc<PlaneContext>, tx: mpsc::Sender<ToLoop>) {
    let (read, mut write) = stream.into_split();
    let mut reader = BufReader::new(read);
    let mut rate = Rate::new();
    let mut buf = Vec::with_capacity(1024);
    loop {
        buf.clear();
        // At most MAX_REQUEST_BYTES + the newline; a longer line is refused and skipped.
        let mut limited = (&mut reader).take(MAX_REQUEST_BYTES as u64 + 1);
        let n = match limited.read_until(b'\n', &mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        let complete = buf.last() == Some(&b'\n');
        let reply = if !complete && n > MAX_REQUEST_BYTES {
            // Skip the rest of the line.
            let mut rest = Vec::new();
            loop {
                rest.clear();
                match (&mut reader)
                    .take(64 * 1024)
                    .read_until(b'\n', &mut rest)
                    .await
                {
                    Ok(0) | Err(_) => break,
                    Ok(_) if rest.last() == Some(&b'\n') => break,
                    Ok(_) => {}
                }
            }
            ctx.load.requests.fetch_add(1, Ordering::Relaxed);
            Reply::Made(error_reply(
                &Value::Null,
                "too_large",
                &format!(
                    "the request line is longer than {MAX_REQUEST_BYTES} bytes; a request is at most {MAX_REQUEST_BYTES} bytes"
                ),
            ))
        } else {
            let load = &ctx.load;
            load.requests.fetch_add(1, Ordering::Relaxed);
            if !rate.allow() {
                load.requests_refused.fetch_add(1, Ordering::Relaxed);
                Reply::Fixed(connection_rate_reply())
            } else if !load.rate.allow() && !stops_the_motion(&buf) {
                load.requests_refused.fetch_add(1, Ordering::Relaxed);
                load.requests_refused_daemon.fetch_add(1, Ordering::Relaxed);
                Reply::Fixed(daemon_rate_reply())
            } else if let Ok((id, Request::Subscribe { topics, rate_hz })) = parse_request(&buf) {
                return subscribe(reader, write, &ctx, id, topics, rate_hz).await;
            } else {
                Reply::Made(handle(&buf, &ctx, &tx).await)
            }
        };
        if write.write_all(reply.as_bytes()).await.is_err() {
            return;
        }
        if matches!(reply, Reply::Fixed(_)) {
            // Refused: this connection is not read again for one interval of its own limit,
            // so a client pipelining past a limit makes the plane write at most RATE_PER_S
            // refusals a second per connection (without it, as many as the thread can).
            tokio::time::sleep(REFUSED_PAUSE).await;
        }
    }
}

/// Stream the live feed on a connection (`subscribe`): the reply with the topics, then one line
/// per message of the chosen topics until the client closes its end (or the run ends). A
/// client that falls [`crate::feed::SUBSCRIBE_BACKLOG`] lines behind gets a `/lagged` line
/// saying how many it missed, and the stream goes on from the newest.
async fn subscribe(
    mut reader: BufReader<tokio::net::unix::OwnedReadHalf>,
    mut write: tokio::net::unix::OwnedWriteHalf,
    ctx: &PlaneContext,
    id: Value,
    topics: Option<Vec<String>>,
    rate_hz: Option<f64>,
) {
    use tokio::sync::broadcast::error::RecvError;
    struct Subscribed<'a>(&'a AtomicU64);
    impl Drop for Subscribed<'_> {
        fn drop(&mut self) {
            self.0.fetch_sub(1, Ordering::Relaxed);
        }
    }
    if ctx.load.subscribers.fetch_add(1, Ordering::Relaxed) >= MAX_SUBSCRIBERS {
        ctx.load.subscribers.fetch_sub(1, Ordering::Relaxed);
        let line = error_reply(
            &id,
            "too_many_subscribers",
            &format!(
                "{MAX_SUBSCRIBERS} connections stream the live feed already, the daemon's most: close one, or try again later"
            ),
        );
        let _ = write.write_all(line.as_bytes()).await;
        return;
    }
    let _subscribed = Subscribed(&ctx.load.subscribers);
    let mut rx = ctx.view.lines.subscribe();
    let all: Vec<Value> = match ctx.view.layout.topics_json() {
        Value::Array(v) => v,
        _ => Vec::new(),
    };
    let chosen: Vec<Value> = all
        .into_iter()
        .filter(|t| {
            topics.as_ref().is_none_or(|want| {
                want.iter()
                    .any(|w| t.get("topic").and_then(Value::as_str) == Some(w))
            })
        })
        .collect();
    // Each line begins `{"topic":"<name>"`: the filter is a prefix test.
    let prefixes: Option<Vec<String>> = topics.map(|t| {
        t.iter()
            .map(|name| format!("{{\"topic\":\"{name}\""))
            .collect()
    });
    tracing::info!(
        topics = chosen.len(),
        "control plane: a client subscribed to the live feed"
    );
    let reply = ok_reply(
        &id,
        json!({ "topics": chosen, "rate_hz": ctx.view.rate_hz }),
    );
    if write.write_all(reply.as_bytes()).await.is_err() {
        return;
    }
    let mut scratch = [0u8; 256];
    let mut decimate = rate_hz.map(Decimator::new);
    loop {
        tokio::select! {
            got = rx.recv() => match got {
                Ok(line) => {
                    let wanted = prefixes
                        .as_ref()
                        .is_none_or(|p| p.iter().any(|p| line.starts_with(p.as_str())))
                        && decimate.as_mut().is_none_or(|d| d.due(&line, Instant::now()));
                    if wanted && !write_within(&mut write, line.as_bytes()).await {
                        return;
                    }
                }
                Err(RecvError::Lagged(missed)) => {
                    // On from the newest line, not the oldest still buffered.
                    rx = rx.resubscribe();
                    let line = format!("{{\"topic\":\"/lagged\",\"missed\":{missed}}}\n");
                    if !write_within(&mut write, line.as_bytes()).await {
                        return;
                    }
                }
                Err(RecvError::Closed) => return,
            },
            // Anything the client sends is ignored; its end closed ends the stream.
            n = reader.read(&mut scratch) => match n {
                Ok(0) | Err(_) => return,
                Ok(_) => {}
            },
        }
    }
}

/// A subscriber's own rate (`subscribe {"rate_hz"}`): each topic's lines on a grid of
/// `1/rate_hz` by the supervisor's clock (a line at most half an interval early is due, so a
/// feed slightly faster than the rate is not halved); `/events` and `/lagged` always pass.
#[derive(Debug)]
pub struct Decimator {
    interval: Duration,
    /// Topic (the line's prefix up to its name's closing quote) and when its next line is due.
    next: Vec<(String, Instant)>,
}

impl Decimator {
    pub fn new(rate_hz: f64) -> Self {
        Self {
            interval: Duration::from_secs_f64(1.0 / rate_hz),
            next: Vec::new(),
        }
    }

    /// Whether `line` (`{"topic":"/state",...}`) is sent at `now`.
    pub fn due(&mut self, line: &str, now: Instant) -> bool {
        let Some(topic) = line
            .strip_prefix("{\"topic\":\"")
            .and_then(|r| r.split('"').next())
        else {
            return true;
        };
        if topic == "/events" || topic == "/lagged" {
            return true;
        }
        let half = self.interval / 2;
        match self.next.iter_mut().find(|(t, _)| t == topic) {
            None => {
                self.next.push((topic.to_string(), now + self.interval));
                true
            }
            Some((_, next)) if now + half >= *next => {
                *next = (*next + self.interval).max(now + half);
                true
            }
            Some(_) => false,
        }
    }
}

/// Write a line to a subscriber within [`SUBSCRIBER_WRITE_TIMEOUT`]: false when it failed or
/// the client stopped reading (the subscription ends).
async fn write_within(write: &mut tokio::net::unix::OwnedWriteHalf, line: &[u8]) -> bool {
    matches!(
        tokio::time::timeout(SUBSCRIBER_WRITE_TIMEOUT, write.write_all(line)).await,
        Ok(Ok(()))
    )
}

/// How long a connection is not read after a refused request: one interval of its limit.
const REFUSED_PAUSE: Duration = Duration::from_micros((1e6 / RATE_PER_S) as u64);

/// A checked request: what [`handle`] acts on.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    Status,
    /// `stats`, `{"buckets": true}` to add the raw histogram buckets.
    Stats {
        buckets: bool,
    },
    /// `record {"action": "start"|"stop"}`: true to start.
    Record(bool),
    /// `set-period {"period": "60ms"}`: the text as given and its value in ns (positive; whether
    /// a table has it is checked against the daemon's periods by [`handle`]).
    SetPeriod {
        text: String,
        ns: u64,
    },
    State(StateRequest),
    Stop,
    /// `subscribe {"topics": [...], "rate_hz": 10}`: the live feed's topics to stream (`None`:
    /// all), each at most `rate_hz` lines a second (`None`: the feed's rate; events are never
    /// decimated).
    Subscribe {
        topics: Option<Vec<String>>,
        rate_hz: Option<f64>,
    },
}

/// Why a request line is refused: the reply's `id` (null when unknown), a stable code and a
/// sentence naming the request, the field or argument and the defect.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{code}: {message}")]
pub struct RequestError {
    pub id: Value,
    pub code: &'static str,
    pub message: String,
}

/// The names of the requests, for messages.
pub use ::plane::REQUESTS;

/// Parse and check one request line (without or with its newline): size, JSON, the fields
/// `id`, `req`, `args`, the request's name and its arguments. Pure (no daemon state): the server
/// runs it on every line, and it is what the `plane_request` fuzz target exercises.
pub fn parse_request(line: &[u8]) -> Result<(Value, Request), RequestError> {
    let fail = |id: &Value, code: &'static str, message: String| RequestError {
        id: id.clone(),
        code,
        message,
    };
    let null = Value::Null;
    let body = line.strip_suffix(b"\n").unwrap_or(line);
    if body.len() > MAX_REQUEST_BYTES {
        return Err(fail(
            &null,
            "too_large",
            format!(
                "the request line is {} bytes; a request is at most {MAX_REQUEST_BYTES} bytes",
                body.len()
            ),
        ));
    }
    let v: Value = serde_json::from_slice(body)
        .map_err(|e| fail(&null, "malformed", format!("not JSON: {e}")))?;
    let id = v.get("id").cloned().unwrap_or(Value::Null);
    if !(id.is_u64() || id.is_null()) {
        return Err(fail(
            &null,
            "malformed",
            format!("\"id\" must be a non-negative integer, got {id}"),
        ));
    }
    let Some(obj) = v.as_object() else {
        return Err(fail(&id, "malformed", "a request is a JSON object".into()));
    };
    if let Some(k) = obj
        .keys()
        .find(|k| !["id", "req", "args"].contains(&k.as_str()))
    {
        return Err(fail(
            &id,
            "malformed",
            format!("unknown field {k:?} (known: id, req, args)"),
        ));
    }
    let Some(req) = obj.get("req").and_then(Value::as_str) else {
        return Err(fail(
            &id,
            "malformed",
            "\"req\" (a string) is missing".into(),
        ));
    };
    let args = obj.get("args").cloned().unwrap_or(Value::Null);
    if !(args.is_null() || args.is_object()) {
        return Err(fail(
            &id,
            "bad_args",
            format!("{req}: \"args\" must be an object, got {args}"),
        ));
    }
    let no_args = |what: &str| -> Result<(), RequestError> {
        match args.as_object() {
            Some(a) if !a.is_empty() => Err(fail(
                &id,
                "bad_args",
                format!(
                    "{what} takes no arguments (got {})",
                    a.keys()
                        .map(|k| format!("{k:?}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )),
            _ => Ok(()),
        }
    };
    let request = match req {
        "status" => {
            no_args(req)?;
            Request::Status
        }
        "stats" => {
            let a = args.as_object();
            if let Some(k) = a.and_then(|a| a.keys().find(|k| k.as_str() != "buckets")) {
                return Err(fail(
                    &id,
                    "bad_args",
                    format!(
                        "stats: unknown argument {k:?}; stats takes only {{\"buckets\": true}} (the raw histogram buckets)"
                    ),
                ));
            }
            let buckets = match a.and_then(|a| a.get("buckets")) {
                None => false,
                Some(Value::Bool(b)) => *b,
                Some(other) => {
                    return Err(fail(
                        &id,
                        "bad_args",
                        format!("stats: argument \"buckets\" must be true or false, got {other}"),
                    ));
                }
            };
            Request::Stats { buckets }
        }
        "record" => match args.get("action").and_then(Value::as_str) {
            Some("start") => Request::Record(true),
            Some("stop") => Request::Record(false),
            other => {
                return Err(fail(
                    &id,
                    "bad_args",
                    format!(
                        "record: argument \"action\" is {}; record needs {{\"action\": \"start\"}} or {{\"action\": \"stop\"}}",
                        other.map_or("missing".to_string(), |a| format!("{a:?}"))
                    ),
                ));
            }
        },
        "set-period" => {
            let Some(p) = args.get("period").and_then(Value::as_str) else {
                return Err(fail(
                    &id,
                    "bad_args",
                    "set-period needs {\"period\": \"<duration>\"}, e.g. \"60ms\"".into(),
                ));
            };
            let t = p.trim();
            if t.starts_with('-') {
                return Err(fail(
                    &id,
                    "bad_args",
                    format!("set-period: period {p:?} is negative; the period must be positive"),
                ));
            }
            let d = humantime::parse_duration(t).map_err(|e| {
                fail(
                    &id,
                    "bad_args",
                    format!(
                        "set-period: period {p:?} is not a duration ({e}); write a number with a unit, e.g. \"60ms\""
                    ),
                )
            })?;
            if d.is_zero() {
                return Err(fail(
                    &id,
                    "bad_args",
                    format!("set-period: period {p:?} is zero; the period must be positive"),
                ));
            }
            let Ok(ns) = u64::try_from(d.as_nanos()) else {
                return Err(fail(
                    &id,
                    "bad_args",
                    format!("set-period: period {p:?} is too long"),
                ));
            };
            Request::SetPeriod {
                text: p.to_string(),
                ns,
            }
        }
        "arm" | "disarm" | "start" | "hold" => {
            no_args(req)?;
            Request::State(match req {
                "arm" => StateRequest::Arm,
                "disarm" => StateRequest::Disarm,
                "start" => StateRequest::Start,
                _ => StateRequest::Hold,
            })
        }
        "stop" => {
            no_args(req)?;
            Request::Stop
        }
        "subscribe" => {
            let a = args.as_object();
            if let Some(k) = a.and_then(|a| {
                a.keys()
                    .find(|k| k.as_str() != "topics" && k.as_str() != "rate_hz")
            }) {
                return Err(fail(
                    &id,
                    "bad_args",
                    format!(
                        "subscribe: unknown argument {k:?}; subscribe takes {{\"topics\": [\"/state\", ...], \"rate_hz\": 10}}"
                    ),
                ));
            }
            let rate_hz = match a.and_then(|a| a.get("rate_hz")) {
                None => None,
                Some(v) => match v.as_f64() {
                    Some(r)
                        if r.is_finite()
                            && (MIN_SUBSCRIBE_RATE_HZ..=MAX_SUBSCRIBE_RATE_HZ).contains(&r) =>
                    {
                        Some(r)
                    }
                    _ => {
                        return Err(fail(
                            &id,
                            "bad_args",
                            format!(
                                "subscribe: \"rate_hz\" must be a number of lines a second per topic from {MIN_SUBSCRIBE_RATE_HZ} to {MAX_SUBSCRIBE_RATE_HZ}, got {v}"
                            ),
                        ));
                    }
                },
            };
            let known: Vec<&str> = crate::feed::Topic::ALL.iter().map(|t| t.topic()).collect();
            let topics = match a.and_then(|a| a.get("topics")) {
                None => None,
                Some(Value::Array(list)) => {
                    let mut out = Vec::with_capacity(list.len());
                    for t in list {
                        match t.as_str() {
                            Some(name) if known.contains(&name) => out.push(name.to_string()),
                            _ => {
                                return Err(fail(
                                    &id,
                                    "bad_args",
                                    format!(
                                        "subscribe: {t} is not a topic of the feed; known: {}",
                                        known.join(", ")
                                    ),
                                ));
                            }
                        }
                    }
                    Some(out)
                }
                Some(other) => {
                    return Err(fail(
                        &id,
                        "bad_args",
                        format!("subscribe: \"topics\" must be a list of topic names, got {other}"),
                    ));
                }
            };
            Request::Subscribe { topics, rate_hz }
        }
        other => {
            return Err(fail(
                &id,
                "unknown_request",
                format!("unknown request {other:?}; known: {REQUESTS}"),
            ));
        }
    };
    Ok((id, request))
}

/// `stats`: the collector's snapshot (its percentiles and record count; its raw histogram
/// buckets, `histograms`, only with `buckets`), and beside it the design's input delay, the
/// sampling -> applied figures (`round_trip`) over the current period and the plane's counters.
/// Only what the reply shows is copied out of the snapshot: by default not the buckets (some
/// 100 KB of them on a long run).
fn stats_reply(ctx: &PlaneContext, buckets: bool) -> Value {
    let (snap, round_trip) = match ctx.live.snapshot.lock() {
        Ok(g) => match g.as_ref() {
            Some(s) => {
                let mut v = json!({
                    "percentiles_us": s.percentiles_us,
                    "records": s.records,
                });
                if buckets {
                    v["histograms"] = serde_json::to_value(&s.histograms).unwrap_or(Value::Null);
                }
                (v, s.percentiles_us.get("round_trip").cloned().flatten())
            }
            None => (Value::Null, None),
        },
        Err(_) => (Value::Null, None),
    };
    let period_us = ctx.live.period_ns.load(Ordering::Relaxed) as f64 * 1e-3;
    let over = |f: fn(&runtime::figures::LatencyUs) -> f64| {
        round_trip
            .as_ref()
            .filter(|_| period_us > 0.0)
            .map(|l| f(l) / period_us)
    };
    json!({
        "stats": snap,
        "input_delay_us": ctx.input_delay_ns as f64 * 1e-3,
        "round_trip_p50_over_period": over(|l| l.p50),
        "round_trip_p99_over_period": over(|l| l.p99),
        "plane": ctx.load.json(),
    })
}

/// One request line to its reply line.
pub async fn handle(line: &[u8], ctx: &PlaneContext, tx: &mpsc::Sender<ToLoop>) -> String {
    let reply = answer(line, ctx, tx).await;
    if tracing::enabled!(tracing::Level::DEBUG) {
        let request = String::from_utf8_lossy(line);
        tracing::debug!(
            request = %request.trim_end(),
            ok = !reply.contains("\"ok\":false"),
            reply_bytes = reply.len(),
            "control plane: answered"
        );
    }
    reply
}

async fn answer(line: &[u8], ctx: &PlaneContext, tx: &mpsc::Sender<ToLoop>) -> String {
    let (id, request) = match parse_request(line) {
        Ok(r) => r,
        Err(e) => return error_reply(&e.id, e.code, &e.message),
    };
    let state_req = match request {
        Request::Status => return ok_reply(&id, status(ctx)),
        Request::Stats { buckets } => return ok_reply(&id, stats_reply(ctx, buckets)),
        Request::Record(on) => {
            ctx.live.recording.store(on, Ordering::Relaxed);
            tracing::info!(recording = on, "control plane: record");
            return ok_reply(&id, json!({ "recording": on }));
        }
        Request::SetPeriod { text, ns } => {
            if !ctx.periods_ns.contains(&ns) {
                return error_reply(
                    &id,
                    "unavailable_period",
                    &format!(
                        "set-period: no gain table for {text}; available: {}",
                        available(&ctx.periods_ns)
                    ),
                );
            }
            return match ask_loop(tx, LoopRequestKind::SetPeriod(ns)).await {
                Ok(a) => {
                    tracing::info!(period = text, "control plane: period swap");
                    ok_reply(&id, accepted_json(&a))
                }
                Err((code, msg)) => error_reply(&id, code, &msg),
            };
        }
        Request::Stop => {
            tracing::info!("control plane: stop");
            ctx.stop.store(true, Ordering::Relaxed);
            // The loop ends at its next tick (or its next look at the flag while it waits for
            // the plant): the reply does not wait for it.
            return ok_reply(&id, json!({ "stopping": true }));
        }
        Request::State(s) => s,
        // The connection streams it (`connection`); a reply alone would be no subscription.
        Request::Subscribe { .. } => {
            return error_reply(
                &id,
                "internal",
                "subscribe is served by its connection, not as one reply",
            );
        }
    };
    match ask_loop(tx, LoopRequestKind::State(state_req)).await {
        Ok(a) => {
            tracing::info!(
                request = state_req.name(),
                state = a.state.name(),
                "control plane: transition"
            );
            ok_reply(&id, accepted_json(&a))
        }
        Err((code, msg)) => error_reply(&id, code, &msg),
    }
}

fn available(periods_ns: &[u64]) -> String {
    periods_ns
        .iter()
        .map(|p| format!("{}ms", *p as f64 / 1e6))
        .collect::<Vec<_>>()
        .join(", ")
}

fn accepted_json(a: &Accepted) -> Value {
    serde_json::to_value(a).unwrap_or(Value::Null)
}

async fn ask_loop(
    tx: &mpsc::Sender<ToLoop>,
    kind: LoopRequestKind,
) -> Result<Accepted, (&'static str, String)> {
    let (rtx, rrx) = oneshot::channel();
    if tx.send((kind, rtx)).await.is_err() {
        return Err(("internal", "the loop link is closed".into()));
    }
    match tokio::time::timeout(LOOP_REPLY_TIMEOUT, rrx).await {
        Ok(Ok(Ok(LoopReply { result: Ok(a), .. }))) => Ok(a),
        Ok(Ok(Ok(LoopReply { result: Err(r), .. }))) => Err((r.code(), r.message().to_string())),
        Ok(Ok(Err(busy))) => Err((busy, "the loop has too many requests pending".into())),
        Ok(Err(_)) | Err(_) => Err((
            "timeout",
            format!(
                "no answer from the loop within {LOOP_REPLY_TIMEOUT:?}: is it ticking (plant up)?"
            ),
        )),
    }
}

/// Decode a phase code of [`Live::phase`].
fn phase_of(code: u64) -> Phase {
    match code {
        1 => Phase::Run,
        2 => Phase::Done,
        3 => Phase::ApproachTimedOut,
        4 => Phase::Disarmed,
        5 => Phase::Armed,
        6 => Phase::Hold,
        7 => Phase::Tripped,
        _ => Phase::Approach,
    }
}

/// `status`: the loop's atomics and the collector's percentiles.
pub fn status(ctx: &PlaneContext) -> Value {
    let s = ctx.live.snapshot();
    let phase = phase_of(s.phase);
    let state: DaemonState = phase.state();
    let pct = ctx
        .live
        .snapshot
        .lock()
        .ok()
        .and_then(|g| g.as_ref().map(|s| s.percentiles_us.clone()));
    json!({
        "instance": ctx.instance,
        "model": ctx.model,
        "mode": ctx.mode,
        "state": state.name(),
        "phase": phase,
        "at_start": phase == Phase::Armed,
        // Why it tripped (the latched trip as the last tick began), while it is tripped.
        "trip_reason": (phase == Phase::Tripped)
            .then(|| runtime::types::TripReason::from_code(s.trip).map(|r| r.describe()))
            .flatten(),
        "period_s": s.period_ns as f64 / 1e9,
        "periods_s": ctx.periods_ns.iter().map(|p| *p as f64 / 1e9).collect::<Vec<_>>(),
        "table_id": format!("{:016x}", s.table_id),
        "k": s.k,
        "trajectory_time_s": if matches!(phase, Phase::Run | Phase::Hold | Phase::Done) {
            // t_k on the schedule (k T, or an unequally sampled table's instant).
            Some(s.motion_time_ns as f64 / 1e9)
        } else {
            None
        },
        "plant_time_s": s.plant_time_ns as f64 / 1e9,
        "uptime_s": ctx.started.elapsed().as_secs_f64(),
        "recording": ctx.live.recording.load(Ordering::Relaxed),
        "counters": {
            "ticks": s.ticks,
            "deadline_misses": s.missed_deadlines,
            "records_lost": s.records_lost,
            "swaps": s.swaps,
            "plant_restarts": s.plant_restarts,
            "trips": s.trips,
            "wake_latency_max_us": s.wake_latency_max_ns as f64 / 1e3,
        },
        "telemetry_us": pct,
        // The schedule in force's (a swap changes it); the launch's before the first tick.
        "k_final": if s.k_final > 0 { s.k_final } else { ctx.k_final },
        "foxglove": ctx.foxglove,
        "live_rate_hz": ctx.view.rate_hz,
        "plane": ctx.load.json(),
    })
}

/// The client side (`controller ctl`, the soak, `jitter-test`): [`::plane::request`] and
/// [`::plane::request_for_person`].
pub use ::plane::{request, request_for_person};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn another_uid_is_refused() {
        assert!(check_peer(1000, 1000).is_ok());
        let e = check_peer(1001, 1000).unwrap_err();
        assert!(e.contains("1001") && e.contains("1000"), "{e}");
        assert!(check_peer(0, 1000).is_err(), "not even root");
    }

    /// A scratch directory of this test's own.
    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("robotctl-plane-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn mode_of(p: &Path) -> u32 {
        use std::os::unix::fs::MetadataExt;
        std::fs::symlink_metadata(p).unwrap().mode() & 0o7777
    }

    fn chmod(p: &Path, mode: u32) {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
    }

    #[tokio::test]
    async fn an_absent_socket_directory_is_made_0700_and_the_socket_bound_0600() {
        let base = scratch("absent");
        let dir = base.join("robotctl");
        let (_l, path) = bind_in(&dir, "i").unwrap();
        assert_eq!(mode_of(&dir), 0o700);
        assert_eq!(mode_of(&path), 0o600);
        let _ = std::fs::remove_dir_all(&base);
    }

    /// A link is never followed, even to a directory of ours: its target keeps its mode and
    /// gets no socket.
    #[tokio::test]
    async fn a_symlinked_socket_directory_is_refused_and_its_target_untouched() {
        let base = scratch("link");
        let target = base.join("target");
        std::fs::create_dir(&target).unwrap();
        chmod(&target, 0o755);
        let link = base.join("robotctl");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let e = bind_in(&link, "i").unwrap_err().to_string();
        assert!(e.contains("symbolic link") && e.contains("robotctl"), "{e}");
        assert_eq!(mode_of(&target), 0o755);
        assert_eq!(std::fs::read_dir(&target).unwrap().count(), 0);
        let _ = std::fs::remove_dir_all(&base);
    }

    /// Another user's directory is refused and not changed: as root (CI) one made and given to
    /// uid 65534; otherwise /tmp itself (root's).
    #[tokio::test]
    async fn a_socket_directory_of_another_user_is_refused_and_untouched() {
        let base = scratch("owner");
        let dir = if nix::unistd::geteuid().is_root() {
            let d = base.join("robotctl");
            std::fs::create_dir(&d).unwrap();
            chmod(&d, 0o755);
            nix::unistd::chown(&d, Some(nix::unistd::Uid::from_raw(65534)), None).unwrap();
            d
        } else {
            PathBuf::from("/tmp")
        };
        let before = mode_of(&dir);
        let e = bind_in(&dir, "robotctl-owner-test")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("owned by uid") && e.contains("not by this user"),
            "{e}"
        );
        assert_eq!(mode_of(&dir), before);
        assert!(!dir.join("robotctl-owner-test.sock").exists());
        let _ = std::fs::remove_dir_all(&base);
    }

    #[tokio::test]
    async fn a_socket_directory_of_ours_open_to_others_is_refused_not_chmodded() {
        let base = scratch("mode");
        let dir = base.join("robotctl");
        std::fs::create_dir(&dir).unwrap();
        chmod(&dir, 0o755);
        let e = bind_in(&dir, "i").unwrap_err().to_string();
        assert!(
            e.contains("mode 0755, not 0700") && e.contains("chmod 700"),
            "{e}"
        );
        assert_eq!(mode_of(&dir), 0o755);
        // A file where the directory should be.
        let file = base.join("file");
        std::fs::write(&file, "x").unwrap();
        let e = bind_in(&file, "i").unwrap_err().to_string();
        assert!(e.contains("not a directory"), "{e}");
        let _ = std::fs::remove_dir_all(&base);
    }

    /// `ctl`'s failures are sentences about the daemon: no socket, a stale one.
    #[test]
    fn a_missing_or_stale_daemon_is_said_as_such() {
        let base = scratch("ctl");
        let path = base.join("gone.sock");
        let e = request_for_person("gone", &path, "{}", Duration::from_secs(1)).unwrap_err();
        assert!(
            e.contains("no daemon of instance \"gone\"") && e.contains("controller launch"),
            "{e}"
        );
        // A socket file nobody listens on (its daemon killed).
        drop(std::os::unix::net::UnixListener::bind(&path).unwrap());
        let e = request_for_person("gone", &path, "{}", Duration::from_secs(1)).unwrap_err();
        assert!(
            e.contains("no daemon answers") && e.contains("not running"),
            "{e}"
        );
        assert!(!e.contains("os error"), "{e}");
        let _ = std::fs::remove_dir_all(&base);
    }

    fn ctx() -> PlaneContext {
        PlaneContext {
            instance: "t".into(),
            model: "xy-table".into(),
            mode: "lockstep".into(),
            live: Arc::default(),
            periods_ns: vec![60_000_000, 100_000_000],
            input_delay_ns: 80_000,
            k_final: 10,
            started: Instant::now(),
            stop: Arc::default(),
            load: PlaneLoad::default(),
            view: crate::feed::LiveView::new(crate::feed::Layout::new("xy-table", 4, 2), 50.0),
            foxglove: None,
        }
    }

    fn run(line: &str) -> Value {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let c = ctx();
        let (tx, _rx) = mpsc::channel(4);
        let reply = rt.block_on(handle(line.as_bytes(), &c, &tx));
        assert!(reply.ends_with('\n'));
        serde_json::from_str(&reply).unwrap()
    }

    #[test]
    fn stats_carries_the_design_input_delay_beside_the_snapshot() {
        let r = run(r#"{"id": 1, "req": "stats"}"#);
        assert_eq!(r["ok"], true, "{r}");
        let res = &r["result"];
        assert_eq!(res["input_delay_us"], 80.0, "{r}");
        // No snapshot yet: no figures, no ratios.
        assert!(res["stats"].is_null() && res["round_trip_p99_over_period"].is_null());
        assert!(res.get("round_trip_p50_over_period").is_some(), "{r}");
    }

    #[test]
    fn bad_requests_get_error_replies_with_a_code() {
        for (line, code) in [
            ("{not json", "malformed"),
            ("[1,2]", "malformed"),
            (r#"{"id": 3}"#, "malformed"),
            (r#"{"id": -1, "req": "status"}"#, "malformed"),
            (r#"{"id": 4, "req": "status", "extra": 1}"#, "malformed"),
            (r#"{"id": 5, "req": "fly"}"#, "unknown_request"),
            (r#"{"id": 6, "req": "status", "args": [1]}"#, "bad_args"),
            (
                r#"{"id": 7, "req": "status", "args": {"x": 1}}"#,
                "bad_args",
            ),
            (r#"{"id": 8, "req": "set-period"}"#, "bad_args"),
            (
                r#"{"id": 9, "req": "set-period", "args": {"period": "fast"}}"#,
                "bad_args",
            ),
            (
                r#"{"id": 10, "req": "set-period", "args": {"period": "70ms"}}"#,
                "unavailable_period",
            ),
            (
                r#"{"id": 11, "req": "record", "args": {"action": "pause"}}"#,
                "bad_args",
            ),
        ] {
            let r = run(line);
            assert_eq!(r["ok"], false, "{line}: {r}");
            assert_eq!(r["error"]["code"], code, "{line}: {r}");
            assert!(!r["error"]["message"].as_str().unwrap().is_empty());
        }
        let r = run(r#"{"id": 10, "req": "set-period", "args": {"period": "70ms"}}"#);
        let m = r["error"]["message"].as_str().unwrap();
        assert!(
            m.contains("60ms") && m.contains("100ms"),
            "lists the available: {m}"
        );
        assert_eq!(r["id"], 10);
    }

    /// Each refusal of the request parser: its code and words naming the request, the field
    /// or argument and the defect.
    #[test]
    fn parse_request_refuses_each_bad_request_naming_the_defect() {
        let long = format!(
            r#"{{"id": 1, "req": "status", "pad": "{}"}}"#,
            "x".repeat(MAX_REQUEST_BYTES)
        );
        let cases: &[(&str, &str, &[&str])] = &[
            (
                r#"{"id": 1, "req": "fly"}"#,
                "unknown_request",
                &["unknown request \"fly\"", "set-period"],
            ),
            ("{\"id\": 1, \"req\": ", "malformed", &["not JSON", "EOF"]),
            ("{not json", "malformed", &["not JSON", "line 1"]),
            ("", "malformed", &["not JSON"]),
            (&long, "too_large", &["4096 bytes"]),
            (
                r#"{"id": 2, "req": "set-period", "args": {"period": "-5ms"}}"#,
                "bad_args",
                &["set-period", "\"-5ms\"", "negative"],
            ),
            (
                r#"{"id": 3, "req": "set-period", "args": {"period": "abc"}}"#,
                "bad_args",
                &["set-period", "\"abc\"", "not a duration"],
            ),
            (
                r#"{"id": 4, "req": "set-period", "args": {"period": "0ms"}}"#,
                "bad_args",
                &["set-period", "zero"],
            ),
            (
                r#"{"id": 5, "req": "set-period", "args": {"period": 60}}"#,
                "bad_args",
                &["set-period needs {\"period\""],
            ),
            (
                r#"{"id": 6, "req": "record", "args": {"action": "pause"}}"#,
                "bad_args",
                &["record", "\"action\"", "\"pause\""],
            ),
            (
                r#"{"id": 7, "req": "arm", "args": {"now": true}}"#,
                "bad_args",
                &["arm takes no arguments", "\"now\""],
            ),
            (
                r#"{"id": 8, "req": "stop", "args": [1]}"#,
                "bad_args",
                &["stop", "\"args\" must be an object"],
            ),
            (
                r#"{"id": 11, "req": "stats", "args": {"buckets": 1}}"#,
                "bad_args",
                &["stats", "\"buckets\" must be true or false", "1"],
            ),
            (
                r#"{"id": 12, "req": "stats", "args": {"raw": true}}"#,
                "bad_args",
                &["stats: unknown argument \"raw\"", "{\"buckets\": true}"],
            ),
            (
                r#"{"id": 9, "req": "status", "extra": 1}"#,
                "malformed",
                &["unknown field \"extra\""],
            ),
            (r#"{"id": 10}"#, "malformed", &["\"req\"", "missing"]),
            (
                r#"{"id": "x", "req": "status"}"#,
                "malformed",
                &["\"id\"", "non-negative integer"],
            ),
            ("[1, 2]", "malformed", &["JSON object"]),
        ];
        for (line, code, needles) in cases {
            let e = parse_request(line.as_bytes()).expect_err(line);
            assert_eq!(e.code, *code, "{line:.80}: {e}");
            for needle in *needles {
                assert!(
                    e.message.contains(needle),
                    "{line:.80}: {needle:?} not in {:?}",
                    e.message
                );
            }
        }
        // The id is echoed where there is one.
        let e = parse_request(br#"{"id": 6, "req": "fly"}"#).unwrap_err();
        assert_eq!(e.id, json!(6));
        // The longest allowed line parses; its newline does not count.
        let pad = MAX_REQUEST_BYTES - r#"{"id":1,"req":"status"}"#.len();
        let max = format!(r#"{{"id":1,"req":"status"}}{}"#, " ".repeat(pad));
        assert_eq!(max.len(), MAX_REQUEST_BYTES);
        assert_eq!(
            parse_request(format!("{max}\n").as_bytes()).unwrap(),
            (json!(1), Request::Status)
        );
        assert_eq!(
            parse_request(format!("{max} ").as_bytes())
                .unwrap_err()
                .code,
            "too_large"
        );
    }

    #[test]
    fn parse_request_accepts_every_request() {
        let ok = |line: &str| parse_request(line.as_bytes()).unwrap().1;
        assert_eq!(ok(r#"{"id": 1, "req": "status"}"#), Request::Status);
        assert_eq!(
            ok(r#"{"req": "stats", "args": {}}"#),
            Request::Stats { buckets: false }
        );
        assert_eq!(ok(r#"{"req": "stats"}"#), Request::Stats { buckets: false });
        assert_eq!(
            ok(r#"{"req": "stats", "args": {"buckets": true}}"#),
            Request::Stats { buckets: true }
        );
        assert_eq!(
            ok(r#"{"id": 2, "req": "set-period", "args": {"period": "60ms"}}"#),
            Request::SetPeriod {
                text: "60ms".into(),
                ns: 60_000_000
            }
        );
        assert_eq!(
            ok(r#"{"req": "record", "args": {"action": "start"}}"#),
            Request::Record(true)
        );
        assert_eq!(ok(r#"{"req": "arm"}"#), Request::State(StateRequest::Arm));
        assert_eq!(
            ok(r#"{"req": "disarm"}"#),
            Request::State(StateRequest::Disarm)
        );
        assert_eq!(
            ok(r#"{"req": "start"}"#),
            Request::State(StateRequest::Start)
        );
        assert_eq!(ok(r#"{"req": "hold"}"#), Request::State(StateRequest::Hold));
        assert_eq!(ok(r#"{"req": "stop"}"#), Request::Stop);
    }

    #[test]
    fn status_and_record_answer_without_the_loop() {
        let r = run(r#"{"id": 1, "req": "status"}"#);
        assert_eq!(r["ok"], true, "{r}");
        assert_eq!(r["result"]["state"], "armed");
        assert_eq!(r["result"]["periods_s"], json!([0.06, 0.1]));
        let r = run(r#"{"id": 2, "req": "record", "args": {"action": "stop"}}"#);
        assert_eq!(r["result"]["recording"], false);
    }

    /// `stats` carries the percentiles and the plane's counters; the raw buckets only when
    /// asked.
    #[test]
    fn stats_has_the_buckets_only_when_asked() {
        let c = ctx();
        let mut t = runtime::telemetry::Telemetry::new(0);
        let mut rec = runtime::types::TickRecord::EMPTY;
        rec.round_trip_ns = Some(150_000);
        t.add(&rec, 0);
        *c.live.snapshot.lock().unwrap() = Some(t.stats());
        let plain = stats_reply(&c, false);
        assert!(
            plain["stats"]["percentiles_us"]["round_trip"].is_object(),
            "{plain}"
        );
        assert_eq!(plain["stats"]["records"], 1);
        assert!(plain["stats"].get("histograms").is_none(), "{plain}");
        assert_eq!(plain["plane"]["limits"]["connections"], MAX_CONNECTIONS);
        let full = stats_reply(&c, true);
        assert_eq!(
            full["stats"]["histograms"]["figures"]["round_trip"]
                .as_array()
                .map(Vec::len),
            Some(1),
            "{full}"
        );
        assert_eq!(
            full["stats"]["percentiles_us"],
            plain["stats"]["percentiles_us"]
        );
    }

    /// The daemon-wide bucket: its burst at once, then one request per `1 / rate`, shared by
    /// every thread (connection) that asks.
    #[test]
    fn the_daemon_wide_limit_is_shared_and_refills_at_its_rate() {
        let r = DaemonRate::default();
        let t0 = 1_000_000_000;
        let allowed = (0..1000).filter(|_| r.allow_at(t0)).count();
        assert_eq!(allowed as u64, DAEMON_RATE_BURST);
        let step = 1_000_000_000 / DAEMON_RATE_PER_S;
        assert!(!r.allow_at(t0 + step - 1));
        assert!(r.allow_at(t0 + step));
        assert!(!r.allow_at(t0 + step));
        // A second later: a second's worth, capped at the burst.
        let later = t0 + 10 * 1_000_000_000;
        assert_eq!(
            (0..10_000).filter(|_| r.allow_at(later)).count() as u64,
            DAEMON_RATE_BURST
        );
        // Four threads at once share one burst.
        let shared = Arc::new(DaemonRate::default());
        let counts: Vec<usize> = (0..4)
            .map(|_| {
                let s = shared.clone();
                std::thread::spawn(move || (0..1000).filter(|_| s.allow_at(5)).count())
            })
            .collect::<Vec<_>>()
            .into_iter()
            .map(|h| h.join().unwrap())
            .collect();
        assert_eq!(counts.iter().sum::<usize>() as u64, DAEMON_RATE_BURST);
        // Stopping and holding pass the daemon-wide limit; nothing else does.
        for line in [
            r#"{"id": 1, "req": "stop"}"#,
            r#"{"req":"hold"}"#,
            r#"{"id": 2, "req": "disarm", "args": {}}"#,
        ] {
            assert!(stops_the_motion(line.as_bytes()), "{line}");
        }
        for line in [
            r#"{"id": 1, "req": "stats"}"#,
            r#"{"id": 1, "req": "arm"}"#,
            r#"{"id": 1, "req": "stats", "args": {"stop": true}}"#,
            r#"{"id": 1, "req": "record", "args": {"action": "stop"}}"#,
            r#"{"id": "stop", "req": "status"}"#,
        ] {
            assert!(!stops_the_motion(line.as_bytes()), "{line}");
        }
        // The refusals are lines made once.
        assert!(std::ptr::eq(daemon_rate_reply(), daemon_rate_reply()));
        let v: Value = serde_json::from_str(too_many_connections_reply()).unwrap();
        assert_eq!(v["error"]["code"], "too_many_connections");
    }

    #[test]
    fn the_rate_limit_refuses_a_flood() {
        let mut r = Rate::new();
        let allowed = (0..1000).filter(|_| r.allow()).count();
        assert!(
            (RATE_BURST as usize..RATE_BURST as usize + 50).contains(&allowed),
            "{allowed}"
        );
    }

    #[test]
    fn subscribe_takes_a_rate_within_its_range() {
        let parse = |l: &str| parse_request(l.as_bytes());
        assert_eq!(
            parse(r#"{"id":1,"req":"subscribe","args":{"rate_hz":10}}"#)
                .unwrap()
                .1,
            Request::Subscribe {
                topics: None,
                rate_hz: Some(10.0)
            }
        );
        for bad in [r#"0"#, r#"-1"#, r#""fast""#, r#"1e6"#] {
            let e = parse(&format!(
                r#"{{"id":1,"req":"subscribe","args":{{"rate_hz":{bad}}}}}"#
            ))
            .unwrap_err();
            assert_eq!(e.code, "bad_args", "{bad}");
            assert!(e.message.contains("rate_hz"), "{}", e.message);
        }
    }

    #[test]
    fn a_subscriber_rate_keeps_each_topic_on_its_grid_and_every_event() {
        let mut d = Decimator::new(10.0);
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        // A 50 Hz feed of two topics for 2 s: about 10 lines a second of each.
        let mut sent = [0u32; 2];
        for i in 0..100u64 {
            for (j, topic) in ["/state", "/daemon"].iter().enumerate() {
                let line = format!("{{\"topic\":\"{topic}\",\"data\":{{}}}}");
                if d.due(&line, ms(i * 20)) {
                    sent[j] += 1;
                }
            }
        }
        assert!(sent.iter().all(|&n| (19..=21).contains(&n)), "{sent:?}");
        // Events and lagged lines always pass, however close.
        for i in 0..5 {
            assert!(d.due(r#"{"topic":"/events","data":{}}"#, ms(2000 + i)));
            assert!(d.due(r#"{"topic":"/lagged","missed":1}"#, ms(2000 + i)));
        }
        // A feed slower than the rate passes whole.
        let mut slow = Decimator::new(10.0);
        let n = (0..20u64)
            .filter(|i| slow.due(r#"{"topic":"/state"}"#, ms(i * 200)))
            .count();
        assert_eq!(n, 20);
    }
}
