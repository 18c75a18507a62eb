//! The run's feed: every recorded tick into `trace.mcap`, and a decimated live view of the same
//! channels for Foxglove's WebSocket protocol (`--foxglove [ADDR]`) and the control plane's
//! `subscribe` request (the fleet bridge's source).
//!
//! It is the runtime's [`RecordSink`]: the telemetry collector thread hands it every record and
//! the run's events, never the loop. The MCAP file is written as the run goes, through the
//! official Foxglove SDK (`foxglove::McapWriter`, LZ4 chunks), channel by channel with a JSON
//! Schema each; the live server is the SDK's `WebSocketServer`, on the daemon's tokio runtime.
//!
//! # Channels
//!
//! Every message is JSON (`message_encoding` `json`, schema encoding `jsonschema`), log time =
//! the sample's plant time in ns (shifted after a plant restart, whose time starts at 0 again,
//! so that it never goes back). Keys carry their unit: the model's state and input names with
//! `'` spelled `_dot`, then the unit (`X_m`, `X_dot_m_s`, `q1_rad`, `tau1_nm`, `u_X_a`).
//!
//! | topic | schema | fields |
//! | --- | --- | --- |
//! | `/state` | `robotctl.State` | `tick`, `k`, `t_s` (motion time `t_k`), `plant_time_s`, `phase`, the state the law used |
//! | `/reference` | `robotctl.Reference` | `tick`, `k`, `t_s`, `x_ref_k` |
//! | `/input` | `robotctl.Input` | `tick`, `k`, `t_s`, the inputs, `saturated`, `disabled`, `cmd_flags` |
//! | `/error` | `robotctl.Error` | `tick`, `k`, `t_s`, `x - x_ref` of the law's state |
//! | `/true_state` | `robotctl.TrueState` | `tick`, `k`, `t_s`, the plant's true state (only where the plant reports it) |
//! | `/latency` | `robotctl.Latency` | `tick`, `interval_s`, the six figures in µs (`null` where not measured) |
//! | `/daemon` | `robotctl.Daemon` | `tick`, `k`, `state`, `phase`, `period_s`, `table_id`, `trip`, `plant_restarts`, `trips`, `missed_deadlines`, `records_lost`, `recording` |
//! | `/events` | `foxglove.Log` | Foxglove's log message (`timestamp`, `level` 2 info / 3 warning, `message`, `name`, `file`, `line`) and `kind`, `tick`, `k` |
//!
//! `trace.mcap` has one message per channel for every row of `trace.csv` (the recorded ticks;
//! `/true_state` where the row has a true state) and every event. The live view has the same
//! channels at most `rate_hz` times a second (by the collector's clock), and every event (not
//! decimated; a client too slow for the stream can still lose lines).
//!
//! # `subscribe`
//!
//! The plane's `subscribe` answers `{"topics": [{topic, schema_name, schema}], "rate_hz"}`, then
//! streams one line per message, `{"topic", "log_time_ns", "data"}` (the channel's JSON), until
//! the client closes the connection; a client too slow for the feed gets `{"topic": "/lagged",
//! "missed": n}` (lines of every topic) and the stream goes on from the newest line.

use runtime::telemetry::{Live, RecordSink, RunEvent, SinkReport};
use runtime::types::TickRecord;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// The MCAP file's name in a run directory.
pub const MCAP_FILE: &str = "trace.mcap";
/// The live view's default rate, messages per channel per second.
pub const DEFAULT_RATE_HZ: f64 = 50.0;
/// The Foxglove server's address when `--foxglove` names none (Foxglove's own default).
pub const DEFAULT_FOXGLOVE_ADDR: &str = "127.0.0.1:8765";
/// How often the MCAP is flushed, its write errors looked for.
const MCAP_FLUSH_EVERY: Duration = Duration::from_secs(1);
/// Lines the `subscribe` stream buffers per client before it reports `/lagged`.
pub const SUBSCRIBE_BACKLOG: usize = 4096;

/// The channels, in their order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    State,
    Reference,
    Input,
    Error,
    TrueState,
    Latency,
    Daemon,
    Events,
}

impl Topic {
    pub const ALL: [Topic; 8] = [
        Topic::State,
        Topic::Reference,
        Topic::Input,
        Topic::Error,
        Topic::TrueState,
        Topic::Latency,
        Topic::Daemon,
        Topic::Events,
    ];

    pub fn topic(self) -> &'static str {
        match self {
            Topic::State => "/state",
            Topic::Reference => "/reference",
            Topic::Input => "/input",
            Topic::Error => "/error",
            Topic::TrueState => "/true_state",
            Topic::Latency => "/latency",
            Topic::Daemon => "/daemon",
            Topic::Events => "/events",
        }
    }

    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::State => "robotctl.State",
            Topic::Reference => "robotctl.Reference",
            Topic::Input => "robotctl.Input",
            Topic::Error => "robotctl.Error",
            Topic::TrueState => "robotctl.TrueState",
            Topic::Latency => "robotctl.Latency",
            Topic::Daemon => "robotctl.Daemon",
            Topic::Events => "foxglove.Log",
        }
    }
}

/// One named value of a vector: its key in the messages, and its name and unit.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    pub key: String,
    pub name: String,
    pub unit: String,
}

/// A key with its unit: `X'` in m/s is `X_dot_m_s`, `tau1` in N m `tau1_nm`.
fn key(name: &str, unit: &str) -> String {
    let clean = |s: &str| -> String {
        s.replace('\'', "_dot")
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect()
    };
    let unit: String = unit
        .to_ascii_lowercase()
        .replace(' ', "")
        .replace('/', "_")
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect();
    if unit.is_empty() {
        clean(name)
    } else {
        format!("{}_{unit}", clean(name))
    }
}

/// The names of a run's vectors: the model's (the report's labels).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    pub states: Vec<Field>,
    pub inputs: Vec<Field>,
}

impl Layout {
    pub fn new(model: &str, nx: usize, nu: usize) -> Self {
        let (states, inputs) = report::run::axis_names(model, nx, nu);
        let states = states
            .into_iter()
            .map(|(name, unit)| Field {
                key: key(&name, &unit),
                name,
                unit,
            })
            .collect();
        let inputs = inputs
            .into_iter()
            .map(|l| {
                let (name, unit) = match l.split_once(" (") {
                    Some((n, u)) => (n.to_string(), u.trim_end_matches(')').to_string()),
                    None => (l, String::new()),
                };
                Field {
                    key: key(&name, &unit),
                    name,
                    unit,
                }
            })
            .collect();
        Self { states, inputs }
    }

    /// The JSON Schema of a topic's messages.
    pub fn schema(&self, topic: Topic) -> serde_json::Value {
        use serde_json::json;
        let mut p = Props::default();
        let int = |d: &str| json!({"type": "integer", "description": d});
        let num = |d: &str| json!({"type": "number", "description": d});
        let text = |d: &str| json!({"type": "string", "description": d});
        let boolean = |d: &str| json!({"type": "boolean", "description": d});
        let head = |p: &mut Props| {
            p.add(
                "tick",
                int("the tick's index since the loop's first tick (monotone)"),
            );
            p.add(
                "k",
                int("the schedule index (starts again at a swap and at arm)"),
            );
            p.add("t_s", num("the motion time t_k of k on its schedule, s"));
        };
        let vector = |p: &mut Props, fields: &[Field], what: &str| {
            for f in fields {
                let d = if f.unit.is_empty() {
                    format!("{what} {}", f.name)
                } else {
                    format!("{what} {}, {}", f.name, f.unit)
                };
                // A value that is not finite is written null.
                p.add(
                    &f.key,
                    json!({"type": ["number", "null"], "description": d}),
                );
            }
        };
        match topic {
            Topic::State => {
                head(&mut p);
                p.add(
                    "plant_time_s",
                    num("plant time of the sample the tick used, s"),
                );
                p.add(
                    "phase",
                    text("approach, run, done, approach_timed_out, disarmed, armed, hold, tripped"),
                );
                vector(&mut p, &self.states, "the state the law used:");
            }
            Topic::Reference => {
                head(&mut p);
                vector(&mut p, &self.states, "the reference x_ref_k:");
            }
            Topic::Input => {
                head(&mut p);
                vector(&mut p, &self.inputs, "the command's input");
                p.add(
                    "saturated",
                    boolean("the law's input was clamped to the actuator's limits"),
                );
                p.add("disabled", boolean("the drive is disabled (disarmed)"));
                p.add("cmd_flags", int("msgs::command_flags bits"));
            }
            Topic::Error => {
                head(&mut p);
                vector(&mut p, &self.states, "x - x_ref of the law's state:");
            }
            Topic::TrueState => {
                head(&mut p);
                vector(&mut p, &self.states, "the plant's true state:");
            }
            Topic::Latency => {
                p.add("tick", int("the tick's index since the loop's first tick"));
                p.add("interval_s", num("how long the tick's command holds, s"));
                for f in runtime::telemetry::FIGURES {
                    p.add(
                        &format!("{f}_us"),
                        json!({"type": ["number", "null"], "description": format!("{f}, µs (null where the drive does not measure it)")}),
                    );
                }
            }
            Topic::Daemon => {
                p.add("tick", int("the tick's index since the loop's first tick"));
                p.add("k", int("the schedule index"));
                p.add("state", text("disarmed, armed, running, holding, tripped"));
                p.add("phase", text("the phase, as in /state"));
                p.add("period_s", num("the period of the schedule applied, s"));
                p.add("table_id", text("the gain table's id, 16 hex digits"));
                p.add(
                    "trip",
                    json!({"type": ["string", "null"], "description": "the latched trip's reason"}),
                );
                p.add("plant_restarts", int("restarted plants seen"));
                p.add("trips", int("trips latched so far"));
                p.add(
                    "missed_deadlines",
                    int("deadlines missed so far (real time)"),
                );
                p.add("records_lost", int("records the loop dropped (ring full)"));
                p.add("recording", boolean("trace rows are being recorded"));
            }
            Topic::Events => {
                p.add(
                    "timestamp",
                    json!({"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}}, "description": "plant time of the tick"}),
                );
                p.add("level", int("foxglove.LogLevel: 2 INFO, 3 WARNING"));
                p.add("message", text("what happened, a sentence"));
                p.add("name", text("robotctl"));
                p.add("file", text("empty"));
                p.add("line", int("0"));
                p.add(
                    "kind",
                    text("arm, at_start, start, hold, done, disarm, approach_timed_out, tripped, swap, trip, plant_restart"),
                );
                p.add("tick", int("the tick's index"));
                p.add("k", int("the schedule index"));
            }
        }
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": topic.schema_name(),
            "type": "object",
            "properties": p.props,
            "required": p.required,
        })
    }

    /// Every topic with its schema, as `subscribe` answers them.
    pub fn topics_json(&self) -> serde_json::Value {
        Topic::ALL
            .iter()
            .map(|t| {
                serde_json::json!({
                    "topic": t.topic(),
                    "schema_name": t.schema_name(),
                    "schema": self.schema(*t),
                })
            })
            .collect()
    }
}

/// A schema's properties, each required.
#[derive(Default)]
struct Props {
    props: serde_json::Map<String, serde_json::Value>,
    required: Vec<String>,
}

impl Props {
    fn add(&mut self, key: &str, v: serde_json::Value) {
        self.props.insert(key.to_string(), v);
        self.required.push(key.to_string());
    }
}

/// Seconds of ns, as trace.csv writes them (`ns as f64 * 1e-9`: the same `f64`).
fn secs(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// A value as JSON: shortest round-trip digits, `null` where it is not finite.
fn num(out: &mut String, v: f64) {
    if v.is_finite() {
        let _ = write!(out, "{v}");
    } else {
        out.push_str("null");
    }
}

fn opt_us(out: &mut String, v: Option<u64>) {
    match v {
        Some(ns) => num(out, ns as f64 * 1e-3),
        None => out.push_str("null"),
    }
}

/// The messages of one record and of one event (module text), into reused strings.
struct Messages {
    layout: Layout,
    bufs: [String; 8],
}

impl Messages {
    fn new(layout: Layout) -> Self {
        Self {
            layout,
            bufs: std::array::from_fn(|_| String::with_capacity(512)),
        }
    }

    fn head(out: &mut String, r: &TickRecord) {
        let _ = write!(out, "{{\"tick\":{},\"k\":{},\"t_s\":", r.row.tick, r.row.k);
        num(out, secs(r.motion_time_ns));
    }

    fn vector(out: &mut String, fields: &[Field], v: &[f64]) {
        for (f, x) in fields.iter().zip(v) {
            let _ = write!(out, ",\"{}\":", f.key);
            num(out, *x);
        }
    }

    /// Fill the record's messages; which topics have one (`/true_state` only with a true
    /// state; `/events` never).
    fn record(&mut self, r: &TickRecord, live: &Live, recording: bool) -> [bool; 8] {
        let (nx, nu) = (self.layout.states.len(), self.layout.inputs.len());
        let row = &r.row;
        for b in &mut self.bufs {
            b.clear();
        }
        let [state, reference, input, error, truth, latency, daemon, _] = &mut self.bufs;
        Self::head(state, r);
        state.push_str(",\"plant_time_s\":");
        num(state, secs(row.plant_time_ns));
        let _ = write!(
            state,
            ",\"phase\":\"{}\"",
            runtime::trace::phase_name(row.phase)
        );
        Self::vector(state, &self.layout.states, &row.x[..nx]);
        state.push('}');

        Self::head(reference, r);
        Self::vector(reference, &self.layout.states, &row.x_ref[..nx]);
        reference.push('}');

        Self::head(input, r);
        Self::vector(input, &self.layout.inputs, &row.u[..nu]);
        let flag = |b: u32| row.cmd_flags & b != 0;
        let _ = write!(
            input,
            ",\"saturated\":{},\"disabled\":{},\"cmd_flags\":{}}}",
            flag(msgs::command_flags::SATURATED),
            flag(msgs::command_flags::DISABLED),
            row.cmd_flags
        );

        Self::head(error, r);
        let e: [f64; msgs::MAX_STATES] = std::array::from_fn(|i| row.x[i] - row.x_ref[i]);
        Self::vector(error, &self.layout.states, &e[..nx]);
        error.push('}');

        let has_truth = match row.true_x {
            Some(t) => {
                Self::head(truth, r);
                Self::vector(truth, &self.layout.states, &t[..nx]);
                truth.push('}');
                true
            }
            None => false,
        };

        let _ = write!(latency, "{{\"tick\":{},\"interval_s\":", row.tick);
        let interval = if r.interval_ns > 0 {
            r.interval_ns
        } else {
            row.period_ns
        };
        num(latency, secs(interval));
        for (name, v) in runtime::telemetry::FIGURES.iter().zip([
            r.wake_latency_ns,
            r.period_error_ns,
            r.compute_ns,
            r.sample_age_ns,
            r.command_latency_ns,
            r.round_trip_ns,
        ]) {
            let _ = write!(latency, ",\"{name}_us\":");
            opt_us(latency, v);
        }
        latency.push('}');

        let _ = write!(
            daemon,
            "{{\"tick\":{},\"k\":{},\"state\":\"{}\",\"phase\":\"{}\",\"period_s\":",
            row.tick,
            row.k,
            row.phase.state().name(),
            runtime::trace::phase_name(row.phase)
        );
        num(daemon, secs(row.period_ns));
        let _ = write!(daemon, ",\"table_id\":\"{:016x}\",\"trip\":", row.table_id);
        match runtime::types::TripReason::from_code(r.trip_code) {
            Some(t) => {
                let _ = write!(daemon, "{}", serde_json::Value::from(t.describe()));
            }
            None => daemon.push_str("null"),
        }
        let _ = write!(
            daemon,
            ",\"plant_restarts\":{},\"trips\":{},\"missed_deadlines\":{},\"records_lost\":{},\"recording\":{}}}",
            r.plant_restarts,
            r.trips,
            live.missed_deadlines.load(Ordering::Relaxed),
            live.records_lost.load(Ordering::Relaxed),
            recording
        );
        [true, true, true, true, has_truth, true, true, false]
    }

    /// The event's message (in the `/events` buffer).
    fn event(&mut self, e: &RunEvent) -> &str {
        let out = &mut self.bufs[7];
        out.clear();
        let level = if e.kind.is_warning() { 3 } else { 2 };
        let _ = write!(
            out,
            "{{\"timestamp\":{{\"sec\":{},\"nsec\":{}}},\"level\":{level},\"message\":{},\"name\":\"robotctl\",\"file\":\"\",\"line\":0,\"kind\":\"{}\",\"tick\":{},\"k\":{}}}",
            e.plant_time_ns / 1_000_000_000,
            e.plant_time_ns % 1_000_000_000,
            serde_json::Value::from(e.kind.describe()),
            e.kind.name(),
            e.tick,
            e.k
        );
        out
    }
}

/// Why the feed could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum FeedError {
    #[error("cannot create {path}: {error}")]
    Mcap {
        path: PathBuf,
        error: foxglove::FoxgloveError,
    },
    #[error("cannot make the channel {topic}: {error}")]
    Channel {
        topic: &'static str,
        error: foxglove::FoxgloveError,
    },
    #[error(
        "cannot serve the Foxglove live view on {addr}: {error} (another process on the port? choose one with --foxglove HOST:PORT)"
    )]
    Serve {
        addr: std::net::SocketAddr,
        error: foxglove::FoxgloveError,
    },
}

/// The channels of one context, in [`Topic::ALL`]'s order.
struct Channels([Arc<foxglove::RawChannel>; 8]);

impl Channels {
    fn new(ctx: &Arc<foxglove::Context>, layout: &Layout) -> Result<Self, FeedError> {
        let mut made = Vec::with_capacity(8);
        for t in Topic::ALL {
            let schema = foxglove::Schema::new(
                t.schema_name(),
                "jsonschema",
                layout.schema(t).to_string().into_bytes(),
            );
            let ch = ctx
                .channel_builder(t.topic())
                .schema(schema)
                .message_encoding("json")
                .build_raw()
                .map_err(|error| FeedError::Channel {
                    topic: t.topic(),
                    error,
                })?;
            made.push(ch);
        }
        let arr: [Arc<foxglove::RawChannel>; 8] = made
            .try_into()
            .unwrap_or_else(|_| unreachable!("eight topics make eight channels"));
        Ok(Self(arr))
    }

    fn log(&self, i: usize, msg: &str, log_time_ns: u64) {
        self.0[i].log_with_meta(
            msg.as_bytes(),
            foxglove::PartialMetadata {
                log_time: Some(log_time_ns),
            },
        );
    }

    fn has_sinks(&self) -> bool {
        self.0.iter().any(|c| c.has_sinks())
    }
}

/// The live side of the feed: the Foxglove server's context and the `subscribe` stream, both
/// fed at most `rate_hz` times a second. Cloned into the plane for `subscribe`.
#[derive(Clone)]
pub struct LiveView {
    pub context: Arc<foxglove::Context>,
    pub lines: tokio::sync::broadcast::Sender<Arc<str>>,
    pub layout: Layout,
    pub rate_hz: f64,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView")
            .field("rate_hz", &self.rate_hz)
            .finish_non_exhaustive()
    }
}

impl LiveView {
    /// A view of a run of `layout` at `rate_hz` (a rate that is not positive and finite is
    /// [`DEFAULT_RATE_HZ`]), nobody watching yet.
    pub fn new(layout: Layout, rate_hz: f64) -> Self {
        let (lines, _) = tokio::sync::broadcast::channel(SUBSCRIBE_BACKLOG);
        let rate_hz = if rate_hz.is_finite() && rate_hz > 0.0 {
            rate_hz
        } else {
            DEFAULT_RATE_HZ
        };
        Self {
            context: foxglove::Context::new(),
            lines,
            layout,
            rate_hz,
        }
    }

    /// Serve the view to Foxglove on `addr` (call on the daemon's tokio runtime); the server's
    /// handle (stop it at the end of the run) and its address.
    pub async fn serve(
        &self,
        addr: std::net::SocketAddr,
        instance: &str,
    ) -> Result<(foxglove::WebSocketServerHandle, std::net::SocketAddr), FeedError> {
        let handle = foxglove::WebSocketServer::new()
            .name(format!("robotctl {instance}"))
            .bind(addr.ip().to_string(), addr.port())
            .context(&self.context)
            .start()
            .await
            .map_err(|error| FeedError::Serve { addr, error })?;
        let bound = std::net::SocketAddr::new(addr.ip(), handle.port());
        Ok((handle, bound))
    }
}

/// The runtime's sink of the run's records (module text).
pub struct FeedSink {
    messages: Messages,
    live: Arc<Live>,
    mcap: Option<(
        Channels,
        foxglove::McapWriterHandle<std::io::BufWriter<std::fs::File>>,
        Arc<foxglove::Context>,
    )>,
    mcap_path: PathBuf,
    view: Channels,
    view_lines: tokio::sync::broadcast::Sender<Arc<str>>,
    every: Duration,
    next_view: Option<Instant>,
    /// When the MCAP is next flushed (a write error shows there: the SDK's log calls return
    /// nothing).
    next_flush: Instant,
    /// The log time's shift after plant restarts (a restarted plant's time starts at 0 again:
    /// the log time never goes back), the restarts it is for, and the last log time.
    offset_ns: u64,
    restarts: u64,
    last_log_ns: u64,
    written: u64,
    error: Option<String>,
}

impl std::fmt::Debug for FeedSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeedSink")
            .field("mcap", &self.mcap_path)
            .field("written", &self.written)
            .finish_non_exhaustive()
    }
}

/// Make the feed of a run: `trace.mcap` in `dir` (created now: an error shows before the first
/// tick) and the live view at `rate_hz`.
pub fn feed(
    dir: &Path,
    model: &str,
    nx: usize,
    nu: usize,
    rate_hz: f64,
    live: Arc<Live>,
    metadata: std::collections::BTreeMap<String, String>,
) -> Result<(FeedSink, LiveView), FeedError> {
    let layout = Layout::new(model, nx, nu);
    let mcap_path = dir.join(MCAP_FILE);
    let mcap_err = |error| FeedError::Mcap {
        path: mcap_path.clone(),
        error,
    };
    let ctx = foxglove::Context::new();
    let channels = Channels::new(&ctx, &layout)?;
    let file = std::fs::File::create(&mcap_path)
        .map_err(|e| mcap_err(foxglove::FoxgloveError::IoError(e)))?;
    let options = foxglove::McapWriteOptions::default()
        .compression(Some(foxglove::McapCompression::Lz4))
        .profile("robotctl");
    let handle = foxglove::McapWriter::with_options(options)
        .context(&ctx)
        .create(std::io::BufWriter::with_capacity(1 << 16, file))
        .map_err(mcap_err)?;
    handle
        .write_metadata("robotctl", metadata)
        .map_err(mcap_err)?;
    let view = LiveView::new(layout.clone(), rate_hz);
    let view_channels = Channels::new(&view.context, &layout)?;
    Ok((
        FeedSink {
            messages: Messages::new(layout.clone()),
            live,
            mcap: Some((channels, handle, ctx)),
            mcap_path,
            view: view_channels,
            view_lines: view.lines.clone(),
            every: Duration::from_secs_f64(1.0 / view.rate_hz),
            next_view: None,
            next_flush: Instant::now() + MCAP_FLUSH_EVERY,
            offset_ns: 0,
            restarts: 0,
            last_log_ns: 0,
            written: 0,
            error: None,
        },
        view,
    ))
}

impl FeedSink {
    /// The log time of a sample's plant time: shifted after each plant restart (`restarts`, the
    /// restarts seen so far) so that it never goes back.
    fn log_time(&mut self, plant_time_ns: u64, restarts: u64, interval_ns: u64) -> u64 {
        if restarts > self.restarts {
            self.restarts = restarts;
            self.offset_ns = self
                .last_log_ns
                .saturating_add(interval_ns.max(1))
                .saturating_sub(plant_time_ns);
        }
        let t = plant_time_ns.saturating_add(self.offset_ns);
        self.last_log_ns = self.last_log_ns.max(t);
        t
    }

    /// Flush the MCAP now and then; at its first error, stop writing it (the error is the
    /// summary's).
    fn check_mcap(&mut self, now: Instant) {
        if now < self.next_flush {
            return;
        }
        self.next_flush = now + MCAP_FLUSH_EVERY;
        let failed = match &self.mcap {
            Some((_, handle, _)) => handle.flush().err(),
            None => None,
        };
        if let Some(e) = failed {
            self.error.get_or_insert(format!(
                "cannot write {}: {e} (the recording stops there)",
                self.mcap_path.display()
            ));
            tracing::error!("cannot write {}: {e}", self.mcap_path.display());
            // Unregistered from its context: no more messages go to it.
            self.mcap = None;
        }
    }

    /// Whether the live view has anyone to feed.
    fn view_wanted(&self) -> bool {
        self.view_lines.receiver_count() > 0 || self.view.has_sinks()
    }

    fn to_view(&self, i: usize, msg: &str, log_time_ns: u64) {
        self.view.log(i, msg, log_time_ns);
        if self.view_lines.receiver_count() > 0 {
            let mut line = String::with_capacity(msg.len() + 64);
            let _ = writeln!(
                line,
                "{{\"topic\":\"{}\",\"log_time_ns\":{log_time_ns},\"data\":{msg}}}",
                Topic::ALL[i].topic()
            );
            let _ = self.view_lines.send(Arc::from(line));
        }
    }
}

impl RecordSink for FeedSink {
    fn record(&mut self, r: &TickRecord, recorded: bool) {
        let now = Instant::now();
        let view = self.view_wanted() && self.next_view.is_none_or(|t| now >= t);
        if !recorded && !view {
            return;
        }
        let recording = self.live.recording.load(Ordering::Relaxed);
        let has = self.messages.record(r, &self.live, recording);
        let t = self.log_time(r.row.plant_time_ns, r.plant_restarts, r.interval_ns);
        self.check_mcap(now);
        if recorded && let Some((ch, _, _)) = &self.mcap {
            for (i, msg) in self.messages.bufs.iter().enumerate() {
                if has[i] {
                    ch.log(i, msg, t);
                    self.written += 1;
                }
            }
        }
        if view {
            self.next_view = Some(now + self.every);
            for (i, msg) in self.messages.bufs.iter().enumerate() {
                if has[i] {
                    self.to_view(i, msg, t);
                }
            }
        }
    }

    fn event(&mut self, e: &RunEvent) {
        let restarts = match e.kind {
            runtime::telemetry::EventKind::PlantRestart { restarts } => restarts,
            _ => self.restarts,
        };
        let t = self.log_time(e.plant_time_ns, restarts, 0);
        let warn = e.kind.is_warning();
        let kind = e.kind;
        let e = *e;
        let msg = self.messages.event(&e).to_string();
        if let Some((ch, _, _)) = &self.mcap {
            ch.log(7, &msg, t);
            self.written += 1;
        }
        if self.view_wanted() {
            self.to_view(7, &msg, t);
        }
        // The daemon's log of what happened (the collector's thread; names, not codes).
        if warn {
            tracing::warn!(
                event = kind.name(),
                tick = e.tick,
                k = e.k,
                "{}",
                kind.describe()
            );
        } else {
            tracing::info!(
                event = kind.name(),
                tick = e.tick,
                k = e.k,
                "{}",
                kind.describe()
            );
        }
    }

    fn finish(&mut self) -> SinkReport {
        if let Some((_, handle, _ctx)) = self.mcap.take() {
            match handle.close() {
                Ok(w) => {
                    if let Err(e) = w.into_inner() {
                        self.error.get_or_insert(format!(
                            "cannot flush {}: {}",
                            self.mcap_path.display(),
                            e.error()
                        ));
                    }
                }
                Err(e) => {
                    self.error
                        .get_or_insert(format!("cannot finish {}: {e}", self.mcap_path.display()));
                }
            }
        }
        SinkReport {
            messages: self.written,
            error: self.error.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_carry_their_units() {
        assert_eq!(key("X'", "m/s"), "X_dot_m_s");
        assert_eq!(key("tau1", "N m"), "tau1_nm");
        assert_eq!(key("q1", "rad"), "q1_rad");
        assert_eq!(key("x3", ""), "x3");
        let l = Layout::new("xy-table", 4, 2);
        let keys: Vec<&str> = l.states.iter().map(|f| f.key.as_str()).collect();
        assert_eq!(keys, ["X_m", "Y_m", "X_dot_m_s", "Y_dot_m_s"]);
        assert_eq!(l.inputs[1].key, "u_Y_a");
    }

    #[test]
    fn every_message_is_json_its_schema_names() {
        let layout = Layout::new("xy-table", 4, 2);
        let mut m = Messages::new(layout.clone());
        let mut r = TickRecord::EMPTY;
        r.row.tick = 12;
        r.row.k = 3;
        r.row.x[0] = 0.125;
        r.row.x_ref[0] = 0.5;
        r.row.x[1] = f64::NAN;
        r.row.u[1] = -2.5;
        r.row.true_x = Some([1.0; msgs::MAX_STATES]);
        r.row.period_ns = 100_000_000;
        r.motion_time_ns = 300_000_000;
        r.wake_latency_ns = Some(1500);
        let has = m.record(&r, &Live::default(), true);
        assert_eq!(has, [true, true, true, true, true, true, true, false]);
        for (i, t) in Topic::ALL.iter().enumerate().take(7) {
            let v: serde_json::Value = serde_json::from_str(&m.bufs[i]).unwrap();
            let schema = layout.schema(*t);
            for req in schema["required"].as_array().unwrap() {
                let k = req.as_str().unwrap();
                assert!(v.get(k).is_some(), "{} lacks {k}: {}", t.topic(), m.bufs[i]);
            }
            assert_eq!(
                v.as_object().unwrap().len(),
                schema["properties"].as_object().unwrap().len(),
                "{}",
                t.topic()
            );
        }
        let state: serde_json::Value = serde_json::from_str(&m.bufs[0]).unwrap();
        assert_eq!(state["X_m"], 0.125);
        assert!(state["Y_m"].is_null(), "a NaN is null");
        assert_eq!(
            state["t_s"],
            300_000_000_f64 * 1e-9,
            "as trace.csv computes it"
        );
        let error: serde_json::Value = serde_json::from_str(&m.bufs[3]).unwrap();
        assert_eq!(error["X_m"], -0.375);
        let lat: serde_json::Value = serde_json::from_str(&m.bufs[5]).unwrap();
        assert_eq!(lat["wakeup_latency_us"], 1.5);
        assert!(lat["round_trip_us"].is_null());
        let e = RunEvent {
            kind: runtime::telemetry::EventKind::Trip(runtime::types::TripReason::StaleSamples),
            tick: 12,
            k: 3,
            plant_time_ns: 2_500_000_001,
        };
        let ev: serde_json::Value = serde_json::from_str(m.event(&e)).unwrap();
        assert_eq!(ev["timestamp"]["sec"], 2);
        assert_eq!(ev["timestamp"]["nsec"], 500_000_001);
        assert_eq!(ev["level"], 3);
        assert_eq!(ev["kind"], "trip");
        for req in layout.schema(Topic::Events)["required"].as_array().unwrap() {
            assert!(ev.get(req.as_str().unwrap()).is_some());
        }
    }
}
