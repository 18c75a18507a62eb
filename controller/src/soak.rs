//! The soak run (`controller soak`, `scripts/soak.sh`): a real-time pair for hours, the motion
//! repeated through the control plane (`arm`: approach back to the start, `start`: the motion),
//! the sampling period swapped every few seconds, and `status`/`stats` traffic all the while.
//! It writes the counters and histograms at the end and fails (non-zero exit) if the pair
//! tripped, a command was non-finite, or the plant stopped on its own.
//!
//! Nothing here is real-time: it is a client of the control plane (the same requests as
//! `controller ctl`) beside a daemon launched in this process, and a parent of the plant process.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde::Serialize;
use serde_json::{Value, json};

use crate::config::PairConfig;
use crate::launch::{LaunchOptions, LaunchResult};

#[derive(Debug, thiserror::Error)]
pub enum SoakError {
    #[error("{path}: the soak needs a real-time plant (mode = \"realtime\")")]
    NotRealtime { path: PathBuf },
    #[error("plant binary {0} not found (build it: cargo build --release -p plant-sim)")]
    PlantBinaryMissing(PathBuf),
    #[error("{what}: {error}")]
    Io { what: String, error: std::io::Error },
    #[error("the control plane of instance {instance:?} did not come up within {waited:?}")]
    PlaneNotUp { instance: String, waited: Duration },
    #[error("the daemon failed: {0}")]
    Launch(crate::launch::LaunchError),
    #[error("the daemon's thread panicked")]
    Panicked,
}

// By hand, not `#[from]`: the cause is in the message, so it is not also the `source()`
// (a chain printer would repeat it; ARCHITECTURE.md, "Errors").
impl From<crate::launch::LaunchError> for SoakError {
    fn from(e: crate::launch::LaunchError) -> Self {
        Self::Launch(e)
    }
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> SoakError {
    let what = what.into();
    move |error| SoakError::Io { what, error }
}

#[derive(Debug, Clone)]
pub struct SoakOptions {
    pub instance: String,
    pub duration: Duration,
    /// A period swap request this often (cycling through the table's periods).
    pub swap_every: Duration,
    /// A `status` request this often (and a `stats` request every 25th time).
    pub poll_every: Duration,
    pub out: PathBuf,
    pub plant_bin: PathBuf,
    /// Serve the live view (Foxglove on a free loopback port) and watch it all along with one
    /// Foxglove WebSocket client subscribed to every channel and one `subscribe` client of the
    /// plane (`--live-view`): the load the feed adds, for `scripts/feed-load.sh`.
    pub live_view: bool,
}

/// What the live view's two clients received (`soak --live-view`).
#[derive(Debug, Default, Clone, Serialize)]
pub struct LiveViewCounts {
    /// The daemon's Foxglove server, `ws://HOST:PORT`.
    pub foxglove_url: Option<String>,
    /// Channels it advertised, and the data messages the client received on them.
    pub foxglove_channels: u64,
    pub foxglove_messages: u64,
    /// Lines the plane's `subscribe` client read, and the messages it was reported to have
    /// missed (`/lagged`).
    pub subscribe_lines: u64,
    pub subscribe_missed: u64,
    /// Why a client stopped early, if one did.
    pub errors: Vec<String>,
}

/// Requests of one kind: sent, answered `ok`, refused (with the refusal codes), failed (no
/// reply: a transport error or a timeout).
#[derive(Debug, Default, Clone, Serialize)]
pub struct RequestCount {
    pub sent: u64,
    pub ok: u64,
    pub refused: u64,
    pub failed: u64,
    pub refusal_codes: std::collections::BTreeMap<String, u64>,
}

#[derive(Debug, Default, Clone, Serialize)]
pub struct SoakCounters {
    pub motions_started: u64,
    pub motions_completed: u64,
    pub approaches_completed: u64,
    pub status: RequestCount,
    pub stats: RequestCount,
    pub set_period: RequestCount,
    pub arm: RequestCount,
    pub start: RequestCount,
    pub record: RequestCount,
    pub stop: RequestCount,
    /// Replies slower than a second (the control plane is not real-time, but it should answer).
    pub slow_replies: u64,
    pub reply_max_ms: f64,
}

#[derive(Debug, Serialize)]
pub struct SoakReport {
    pub schema: &'static str,
    pub instance: String,
    pub config: String,
    pub duration_s: f64,
    pub wall_time_s: f64,
    pub passed: bool,
    /// Why it failed (empty when it passed).
    pub failures: Vec<String>,
    pub counters: SoakCounters,
    /// The daemon's summary (ticks, deadline misses, freshness counters, latency percentiles).
    pub summary: report::summary::Summary,
    /// The plant's own counters (`plant-sim run --out`), if it wrote them.
    pub plant: Option<Value>,
    /// The daemon's run directory (`OUT/run`).
    pub out_dir: String,
    /// The soak's directory (`--out`): `soak.json`, `plant.json`, the run directory.
    pub run_dir: String,
    /// `--live-view`: what its clients received.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live_view: Option<LiveViewCounts>,
}

const REPLY_TIMEOUT: Duration = Duration::from_secs(5);

struct Client {
    socket: PathBuf,
    counters: SoakCounters,
    next_id: u64,
}

impl Client {
    /// One request; `Some(result)` on an `ok` reply, `None` otherwise (counted).
    fn ask(&mut self, req: &str, args: Value) -> Option<Value> {
        self.next_id += 1;
        let line = if args.is_null() {
            json!({ "id": self.next_id, "req": req })
        } else {
            json!({ "id": self.next_id, "req": req, "args": args })
        }
        .to_string();
        let started = Instant::now();
        let reply = crate::plane::request(&self.socket, &line, REPLY_TIMEOUT);
        let ms = started.elapsed().as_secs_f64() * 1e3;
        let c = &mut self.counters;
        c.reply_max_ms = c.reply_max_ms.max(ms);
        if ms > 1e3 {
            c.slow_replies += 1;
        }
        let count = match req {
            "status" => &mut c.status,
            "stats" => &mut c.stats,
            "set-period" => &mut c.set_period,
            "arm" => &mut c.arm,
            "start" => &mut c.start,
            "record" => &mut c.record,
            _ => &mut c.stop,
        };
        count.sent += 1;
        let v: Value = match reply.ok().and_then(|r| serde_json::from_str(&r).ok()) {
            Some(v) => v,
            None => {
                count.failed += 1;
                return None;
            }
        };
        if v.get("ok").and_then(Value::as_bool) == Some(true) {
            count.ok += 1;
            Some(v.get("result").cloned().unwrap_or(Value::Null))
        } else {
            count.refused += 1;
            let code = v
                .pointer("/error/code")
                .and_then(Value::as_str)
                .unwrap_or("?")
                .to_string();
            *count.refusal_codes.entry(code).or_default() += 1;
            None
        }
    }
}

fn period_arg(period_s: f64) -> Value {
    json!({ "period": format!("{}us", (period_s * 1e6).round() as u64) })
}

/// Run the soak. The report is written to `out/soak.json` as well.
pub fn run(cfg: &PairConfig, opts: &SoakOptions) -> Result<SoakReport, SoakError> {
    if !matches!(
        cfg.plant.mode,
        plant_model::config::PlantMode::Realtime { .. }
    ) {
        return Err(SoakError::NotRealtime {
            path: cfg.path.clone(),
        });
    }
    if !opts.plant_bin.exists() {
        return Err(SoakError::PlantBinaryMissing(opts.plant_bin.clone()));
    }
    std::fs::create_dir_all(&opts.out)
        .map_err(io(format!("cannot create {}", opts.out.display())))?;
    let plant_json = opts.out.join("plant.json");
    let mut plant = Command::new(&opts.plant_bin)
        .arg("run")
        .arg("--config")
        .arg(&cfg.path)
        .arg("--instance")
        .arg(&opts.instance)
        .arg("--out")
        .arg(&plant_json)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .map_err(io(format!("cannot start {}", opts.plant_bin.display())))?;
    let started = Instant::now();

    let daemon = {
        let cfg = cfg.clone();
        let lo = LaunchOptions {
            out: Some(opts.out.join("run")),
            stay: true,
            // Hours at 1 kHz: no trace (the counters, histograms and aggregates are kept).
            record: false,
            foxglove: opts
                .live_view
                .then(|| std::net::SocketAddr::from(([127, 0, 0, 1], 0))),
            ..LaunchOptions::scenario(opts.instance.clone())
        };
        std::thread::Builder::new()
            .name("soak-daemon".into())
            .spawn(move || crate::launch::launch(&cfg, &lo))
            .map_err(io("cannot start the daemon's thread"))?
    };
    let socket = crate::plane::socket_path(&opts.instance);
    let mut client = Client {
        socket,
        counters: SoakCounters::default(),
        next_id: 0,
    };
    let viewers = opts
        .live_view
        .then(|| watch_live_view(client.socket.clone()));
    let traffic = drive(&mut client, opts, &daemon);
    // Stop the daemon (whatever happened), then the plant.
    if !daemon.is_finished() {
        client.ask("stop", Value::Null);
    }
    let result = daemon.join().map_err(|_| SoakError::Panicked);
    stop_plant(&mut plant);
    // The daemon is gone: both clients' connections have closed.
    let live_view = viewers.map(|v| v.join().unwrap_or_default());
    let LaunchResult {
        summary, out_dir, ..
    } = result??;
    traffic?;

    let plant_stats = settings::read_text_bounded(
        &plant_json,
        "the plant's stats",
        report::run::MAX_RUN_FILE_BYTES,
    )
    .ok()
    .and_then(|t| serde_json::from_str::<Value>(&t).ok());
    let mut failures = Vec::new();
    if summary.trips > 0 {
        failures.push(format!(
            "the controller tripped {} time(s), the last: {}",
            summary.trips,
            summary.trip_reason.as_deref().unwrap_or("?")
        ));
    }
    match &plant_stats {
        None => failures.push(format!(
            "the plant wrote no counters ({})",
            plant_json.display()
        )),
        Some(p) => {
            let n = |k: &str| p.get(k).and_then(Value::as_u64).unwrap_or(0);
            if n("commands_rejected") > 0 {
                failures.push(format!(
                    "the plant refused {} command(s) (non-finite or malformed)",
                    n("commands_rejected")
                ));
            }
            if n("stops_category0") + n("stops_category1") > 0 {
                failures.push(format!(
                    "the plant stopped on its own: {} category-0 and {} category-1 stop(s)",
                    n("stops_category0"),
                    n("stops_category1")
                ));
            }
        }
    }
    let c = &client.counters;
    if c.motions_completed == 0 {
        failures.push("no motion completed".into());
    }
    let failed_requests = [
        &c.status,
        &c.stats,
        &c.set_period,
        &c.arm,
        &c.start,
        &c.record,
    ]
    .iter()
    .map(|r| r.failed)
    .sum::<u64>();
    if failed_requests > 0 {
        failures.push(format!(
            "{failed_requests} control-plane request(s) got no reply"
        ));
    }
    if let Some(v) = &live_view
        && (v.foxglove_messages == 0 || v.subscribe_lines == 0)
    {
        failures.push(format!(
            "the live view's clients received {} Foxglove messages and {} subscribe lines ({})",
            v.foxglove_messages,
            v.subscribe_lines,
            v.errors.join("; ")
        ));
    }
    let report = SoakReport {
        schema: "robotctl.soak.v1",
        instance: opts.instance.clone(),
        config: cfg.path.display().to_string(),
        duration_s: opts.duration.as_secs_f64(),
        wall_time_s: started.elapsed().as_secs_f64(),
        passed: failures.is_empty(),
        failures,
        counters: client.counters,
        summary,
        plant: plant_stats,
        out_dir: out_dir.display().to_string(),
        run_dir: opts.out.display().to_string(),
        live_view,
    };
    write_json(&opts.out.join("soak.json"), &report)?;
    Ok(report)
}

fn write_json(path: &Path, v: &impl Serialize) -> Result<(), SoakError> {
    let text = serde_json::to_string_pretty(v).map_err(|e| SoakError::Io {
        what: "cannot serialise the soak report".into(),
        error: std::io::Error::other(e),
    })?;
    std::fs::write(path, text + "\n").map_err(io(format!("cannot write {}", path.display())))
}

/// The live view's two clients, on threads of their own until the daemon closes their
/// connections: a Foxglove WebSocket client (the SDK's protocol `foxglove.sdk.v1`) subscribed
/// to every channel it advertises, and a `subscribe` client of the plane.
fn watch_live_view(socket: PathBuf) -> std::thread::JoinHandle<LiveViewCounts> {
    std::thread::spawn(move || {
        let _ = bus::rtsetup::lower_this_thread("live view clients");
        let mut counts = LiveViewCounts::default();
        // The daemon's plane, then its Foxglove address.
        let waited = Instant::now();
        let url = loop {
            let line = json!({"id": 1, "req": "status"}).to_string();
            let url = crate::plane::request(&socket, &line, REPLY_TIMEOUT)
                .ok()
                .and_then(|r| serde_json::from_str::<Value>(&r).ok())
                .and_then(|v| v.pointer("/result/foxglove")?.as_str().map(str::to_string));
            if let Some(u) = url {
                break u;
            }
            if waited.elapsed() > Duration::from_secs(60) {
                counts
                    .errors
                    .push("the daemon's Foxglove server never came up".into());
                return counts;
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        counts.foxglove_url = Some(url.clone());
        let sub = std::thread::spawn(move || subscribe_client(&socket));
        match foxglove_client(&url) {
            Ok((channels, messages)) => {
                counts.foxglove_channels = channels;
                counts.foxglove_messages = messages;
            }
            Err(e) => counts.errors.push(format!("Foxglove client: {e}")),
        }
        match sub.join() {
            Ok(Ok((lines, missed))) => {
                counts.subscribe_lines = lines;
                counts.subscribe_missed = missed;
            }
            Ok(Err(e)) => counts.errors.push(format!("subscribe client: {e}")),
            Err(_) => counts.errors.push("subscribe client panicked".into()),
        }
        counts
    })
}

/// Subscribe to every channel the server advertises and count the data messages until the
/// server closes the connection: (channels, messages).
fn foxglove_client(url: &str) -> Result<(u64, u64), String> {
    use tungstenite::client::IntoClientRequest;
    let mut req = url.into_client_request().map_err(|e| e.to_string())?;
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        tungstenite::http::HeaderValue::from_static("foxglove.sdk.v1"),
    );
    let (mut ws, _) = tungstenite::connect(req).map_err(|e| e.to_string())?;
    let (mut channels, mut messages) = (0u64, 0u64);
    loop {
        match ws.read() {
            Ok(tungstenite::Message::Text(t)) => {
                let v: Value = serde_json::from_str(t.as_str()).map_err(|e| e.to_string())?;
                if v["op"] == "advertise" {
                    let subs: Vec<Value> = v["channels"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .filter_map(|c| c["id"].as_u64())
                        .map(|id| json!({"id": id, "channelId": id}))
                        .collect();
                    channels += subs.len() as u64;
                    ws.send(tungstenite::Message::text(
                        json!({"op": "subscribe", "subscriptions": subs}).to_string(),
                    ))
                    .map_err(|e| e.to_string())?;
                }
            }
            Ok(tungstenite::Message::Binary(_)) => messages += 1,
            Ok(tungstenite::Message::Close(_)) => return Ok((channels, messages)),
            Ok(_) => {}
            // The daemon stopped its server: the end of the soak.
            Err(
                tungstenite::Error::ConnectionClosed
                | tungstenite::Error::AlreadyClosed
                | tungstenite::Error::Protocol(_)
                | tungstenite::Error::Io(_),
            ) => return Ok((channels, messages)),
            Err(e) => return Err(e.to_string()),
        }
    }
}

/// Subscribe to the plane's live feed and read it until the daemon closes the connection:
/// (lines, messages reported missed).
fn subscribe_client(socket: &Path) -> Result<(u64, u64), String> {
    use std::io::{BufRead, Write};
    let mut s = std::os::unix::net::UnixStream::connect(socket).map_err(|e| e.to_string())?;
    s.write_all(b"{\"id\":1,\"req\":\"subscribe\"}\n")
        .map_err(|e| e.to_string())?;
    let (mut lines, mut missed) = (0u64, 0u64);
    for line in std::io::BufReader::new(s).lines() {
        let Ok(line) = line else { break };
        lines += 1;
        if line.starts_with("{\"topic\":\"/lagged\"") {
            missed += serde_json::from_str::<Value>(&line)
                .ok()
                .and_then(|v| v["missed"].as_u64())
                .unwrap_or(0);
        }
    }
    Ok((lines, missed))
}

/// The traffic: until the duration is over or the daemon ends (a trip ends the soak).
fn drive(
    client: &mut Client,
    opts: &SoakOptions,
    daemon: &std::thread::JoinHandle<Result<LaunchResult, crate::launch::LaunchError>>,
) -> Result<(), SoakError> {
    // The control plane comes up once the daemon has loaded its tables.
    let waited = Instant::now();
    let up = Duration::from_secs(60);
    loop {
        if daemon.is_finished() {
            return Ok(());
        }
        if client.ask("status", Value::Null).is_some() {
            break;
        }
        if waited.elapsed() > up {
            return Err(SoakError::PlaneNotUp {
                instance: opts.instance.clone(),
                waited: up,
            });
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    // The requests before the plane was up are not the soak's.
    client.counters = SoakCounters::default();
    // The recording switch is control-plane traffic too (the daemon started without one).
    client.ask("record", json!({ "action": "stop" }));
    let deadline = Instant::now() + opts.duration;
    let progress = crate::progress::Progress::timed("soak", opts.duration);
    let mut next_swap = Instant::now() + opts.swap_every;
    let mut polls = 0u64;
    let mut last_phase = String::new();
    let mut swap_index = 0usize;
    while Instant::now() < deadline && !daemon.is_finished() {
        std::thread::sleep(opts.poll_every);
        polls += 1;
        if polls.is_multiple_of(25) {
            client.ask("stats", Value::Null);
        }
        let Some(st) = client.ask("status", Value::Null) else {
            continue;
        };
        if progress.is_drawn() {
            let counter = |name: &str| st["counters"][name].as_u64().unwrap_or(0);
            progress.message(format!(
                "{} motions, {} deadline misses, {} swaps",
                client.counters.motions_completed,
                counter("deadline_misses"),
                counter("swaps")
            ));
        }
        let phase = st
            .get("phase")
            .and_then(Value::as_str)
            .unwrap_or("")
            .to_string();
        if phase != last_phase {
            match phase.as_str() {
                "run" => client.counters.motions_started += 1,
                "done" => client.counters.motions_completed += 1,
                "armed" => client.counters.approaches_completed += 1,
                _ => {}
            }
            tracing::debug!(from = %last_phase, to = %phase, "soak: phase");
            last_phase = phase.clone();
        }
        match phase.as_str() {
            "done" => {
                client.ask("arm", Value::Null);
            }
            "armed" => {
                client.ask("start", Value::Null);
            }
            "tripped" | "approach_timed_out" => break,
            _ => {}
        }
        if Instant::now() >= next_swap {
            next_swap += opts.swap_every;
            let periods: Vec<f64> = st
                .get("periods_s")
                .and_then(Value::as_array)
                .map(|a| a.iter().filter_map(Value::as_f64).collect())
                .unwrap_or_default();
            if periods.len() > 1 {
                swap_index = (swap_index + 1) % periods.len();
                client.ask("set-period", period_arg(periods[swap_index]));
            }
        }
    }
    Ok(())
}

/// SIGTERM, up to 5 s, then SIGKILL.
fn stop_plant(plant: &mut Child) {
    let pid = nix::unistd::Pid::from_raw(plant.id() as i32);
    let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    let until = Instant::now() + Duration::from_secs(5);
    while Instant::now() < until {
        if let Ok(Some(_)) = plant.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = plant.kill();
    let _ = plant.wait();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn period_arguments_are_whole_microseconds() {
        assert_eq!(period_arg(0.001)["period"], "1000us");
        assert_eq!(period_arg(0.005)["period"], "5000us");
        assert_eq!(period_arg(0.0625)["period"], "62500us");
    }
}
