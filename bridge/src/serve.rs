//! `robotctl-bridge serve`: every pair of this host and user on Zenoh.
//!
//! - **Discovery.** Every [`SCAN_EVERY`] the bridge lists the control sockets of its user
//!   (`plane::instances`, filtered by `--instances`); a socket it does not serve yet is taken
//!   up: one `status` request (what does not change), then one connection that `subscribe`s to
//!   the live feed and stays open. A socket nobody answers on (left by a daemon that is gone)
//!   is tried again at the next scans. When the feed ends (the daemon stopped) the pair is
//!   withdrawn: its liveliness token undeclared, its status deleted.
//! - **Per pair** ([`serve_pair`]), from the feed's lines: `/events` lines on `.../events` as
//!   they come; the other topics on `.../telemetry`, each topic at most `--telemetry-rate`
//!   times a second (the daemon's feed is decimated already, at its `--live-rate`); the
//!   status ([`crate::status`]) on `.../status` at once when the state, phase, period, table or
//!   trips change, else every [`STATUS_EVERY`].
//! - **Queryables**: `robotctl/<host>/*/status` answers the latest status of each pair it
//!   serves that the query's key names; `robotctl/<host>/*/ctl` takes one request line per
//!   query for one pair's concrete key, forwards it to the daemon on a connection of its own
//!   and answers the daemon's reply line, as the Unix socket does (the policy of
//!   [`crate::security`] and `--read-only` first).
//!
//! Nothing here runs in a real-time loop: the bridge is a process of its own, the daemon's feed
//! is made by its collector and supervisor threads, and a bridge that stops or hangs costs the
//! daemon one subscriber connection, which it closes after a write timeout.

use crate::keys::{self, Leaf, PairName};
use crate::security::CtlPolicy;
use crate::status::PairStatus;
use serde_json::{Value, json};
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use zenoh::Session;
use zenoh::bytes::Encoding;

/// How often the socket directory is listed.
pub const SCAN_EVERY: Duration = Duration::from_millis(500);
/// The status heartbeat (a change is published at once).
pub const STATUS_EVERY: Duration = Duration::from_secs(1);
/// The telemetry's default rate per topic, messages a second.
pub const DEFAULT_TELEMETRY_RATE_HZ: f64 = 10.0;
/// How long a forwarded request waits for the daemon's reply.
/// Shorter than the client's default `--timeout` (5 s), so that `unreachable` reaches it.
pub const DAEMON_REPLY_TIMEOUT: Duration = Duration::from_secs(3);
/// A feed without a line for this long is a daemon that hangs: the pair is withdrawn (and
/// taken up again when its daemon answers). The feed's `/daemon` line comes at least every
/// period (paced lock-step included), at most at the subscriber's rate.
pub const FEED_SILENCE: Duration = Duration::from_secs(5);
/// The longest request line a query may carry (the daemon's own limit).
pub const MAX_REQUEST_BYTES: usize = 4096;
/// The requests `--read-only` forwards.
pub const READ_ONLY_REQUESTS: [&str; 2] = ["status", "stats"];

/// What `serve` was asked for.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// The host's key chunk.
    pub host: String,
    /// `--instances`: a glob over instance names.
    pub instances: String,
    pub read_only: bool,
    pub telemetry_rate_hz: f64,
    pub policy: CtlPolicy,
    /// The directory of the control sockets (`plane::socket_dir`).
    pub socket_dir: PathBuf,
}

impl ServeOptions {
    /// The status's `ctl` field.
    pub fn ctl_name(&self) -> String {
        if self.read_only {
            format!("{} read-only", self.policy.name())
        } else {
            self.policy.name().to_string()
        }
    }
}

/// What the queryables need of the pairs served.
#[derive(Default)]
struct Pairs {
    by_instance: BTreeMap<String, Served>,
}

struct Served {
    socket: PathBuf,
    status: PairStatus,
}

type Shared = Arc<Mutex<Pairs>>;

/// Why a pair could not be taken up.
#[derive(Debug, thiserror::Error)]
pub enum PairError {
    #[error("{0}")]
    Unreachable(String),
    #[error("the daemon refused {what}: {message}")]
    Refused { what: &'static str, message: String },
    #[error("the daemon answered {what} with something else than a reply: {line:?}")]
    BadReply { what: &'static str, line: String },
    #[error(
        "another bridge serves {0} already (a second bridge with the same --host on this network?): give each bridge its own --host"
    )]
    Duplicate(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zerr(e: zenoh::Error) -> PairError {
    PairError::Zenoh(e.to_string())
}

/// Run the bridge until `stop` resolves.
pub async fn serve(
    session: Session,
    opts: ServeOptions,
    stop: impl std::future::Future<Output = ()>,
) -> Result<(), zenoh::Error> {
    let opts = Arc::new(opts);
    let shared: Shared = Arc::default();
    let status_q = session
        .declare_queryable(keys::host_wildcard(&opts.host, Leaf::Status))
        .await?;
    let ctl_q = session
        .declare_queryable(keys::host_wildcard(&opts.host, Leaf::Ctl))
        .await?;
    match &opts.policy {
        CtlPolicy::Withheld(why) => tracing::warn!("bridge: ctl withheld: {why}"),
        p => tracing::info!(
            policy = p.name(),
            read_only = opts.read_only,
            "bridge: serving ctl"
        ),
    }
    tracing::info!(
        host = %opts.host,
        instances = %opts.instances,
        sockets = %opts.socket_dir.display(),
        zid = %session.zid(),
        "bridge: up; pairs are published under robotctl/{}/<instance>/",
        opts.host
    );
    let mut running: HashMap<String, tokio::task::JoinHandle<()>> = HashMap::new();
    // Sockets nobody answered on, and when: tried again at a later scan, logged once.
    let mut silent: HashMap<String, Instant> = HashMap::new();
    let (ended_tx, mut ended_rx) =
        tokio::sync::mpsc::unbounded_channel::<(String, Result<&'static str, PairError>)>();
    let mut scan = tokio::time::interval(SCAN_EVERY);
    scan.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tokio::pin!(stop);
    loop {
        tokio::select! {
            () = &mut stop => break,
            _ = scan.tick() => {
                for instance in plane::instances_in(&opts.socket_dir) {
                    if running.contains_key(&instance)
                        || !keys::matches_pattern(&opts.instances, &instance)
                        || silent.get(&instance).is_some_and(|t| t.elapsed() < Duration::from_secs(1))
                    {
                        continue;
                    }
                    let Ok(name) = PairName::new(&opts.host, &instance) else { continue };
                    let (session, opts2, shared2, tx) =
                        (session.clone(), opts.clone(), shared.clone(), ended_tx.clone());
                    let inst = instance.clone();
                    running.insert(
                        instance,
                        tokio::spawn(async move {
                            let r = serve_pair(&session, &name, &opts2, &shared2).await;
                            let _ = tx.send((inst, r));
                        }),
                    );
                }
            }
            Some((instance, result)) = ended_rx.recv() => {
                running.remove(&instance);
                match result {
                    Ok(why) => {
                        silent.remove(&instance);
                        tracing::info!(%instance, "bridge: pair withdrawn ({why})");
                    }
                    Err(PairError::Unreachable(why)) => {
                        if silent.insert(instance.clone(), Instant::now()).is_none() {
                            tracing::info!(%instance, "bridge: not served: {why}");
                        }
                    }
                    Err(e) => {
                        // Logged once until the pair is served (tried again every second).
                        if silent.insert(instance.clone(), Instant::now()).is_none() {
                            tracing::warn!(%instance, "bridge: pair not served: {e}");
                        }
                    }
                }
            }
            Ok(q) = status_q.recv_async() => answer_status(&q, &opts, &shared).await,
            Ok(q) = ctl_q.recv_async() => {
                let (opts, shared) = (opts.clone(), shared.clone());
                tokio::spawn(async move { answer_ctl(q, &opts, &shared).await });
            }
        }
    }
    for (_, task) in running {
        task.abort();
    }
    // The pairs' tokens and publishers went with their tasks; the status keys are deleted.
    let served: Vec<String> = shared
        .lock()
        .map(|p| p.by_instance.keys().cloned().collect())
        .unwrap_or_default();
    for instance in served {
        if let Ok(name) = PairName::new(&opts.host, &instance) {
            let _ = session.delete(name.key(Leaf::Status)).await;
        }
    }
    Ok(())
}

/// One request to the daemon's socket, off the runtime's threads.
async fn daemon_request(socket: PathBuf, instance: String, line: String) -> Result<String, String> {
    tokio::task::spawn_blocking(move || {
        plane::request_for_person(&instance, &socket, &line, DAEMON_REPLY_TIMEOUT)
    })
    .await
    .unwrap_or_else(|e| Err(format!("the request's task failed: {e}")))
}

/// Serve one pair until its feed ends (`Ok`), or fail to take it up.
async fn serve_pair(
    session: &Session,
    name: &PairName,
    opts: &ServeOptions,
    shared: &Shared,
) -> Result<&'static str, PairError> {
    let socket = opts.socket_dir.join(format!("{}.sock", name.instance));
    // One bridge per pair on the network: another session serving the same key (a second
    // bridge with this --host) would run every ctl request twice.
    if let Ok(holders) = session
        .liveliness()
        .get(name.key(Leaf::Alive))
        .timeout(Duration::from_millis(500))
        .await
        && let Ok(reply) = holders.recv_async().await
        && reply.result().is_ok()
    {
        return Err(PairError::Duplicate(name.to_string()));
    }
    // What does not change, once.
    let line = plane::request_line(1, "status", None)
        .map_err(|e| PairError::Unreachable(e.to_string()))?;
    let reply = daemon_request(socket.clone(), name.instance.clone(), line)
        .await
        .map_err(PairError::Unreachable)?;
    let status = ok_result(&reply, "status")?;
    let mut pair_status = PairStatus::from_status(&opts.host, &opts.ctl_name(), &status);
    // The feed, on a connection of its own.
    let stream = tokio::net::UnixStream::connect(&socket)
        .await
        .map_err(|e| PairError::Unreachable(plane::connect_failure(&name.instance, &socket, &e)))?;
    let (read, mut write) = stream.into_split();
    // The daemon decimates the feed to the telemetry's rate (events never).
    let subscribe =
        json!({"id": 2, "req": "subscribe", "args": {"rate_hz": opts.telemetry_rate_hz}})
            .to_string();
    write
        .write_all(format!("{subscribe}\n").as_bytes())
        .await
        .map_err(|e| {
            PairError::Unreachable(format!("the subscribe request could not be written: {e}"))
        })?;
    let mut lines = BufReader::new(read).lines();
    let first = match tokio::time::timeout(FEED_SILENCE, lines.next_line()).await {
        Err(_) => {
            return Err(PairError::Unreachable(format!(
                "the daemon did not answer subscribe within {FEED_SILENCE:?}"
            )));
        }
        Ok(Ok(Some(l))) => l,
        Ok(Ok(None)) => {
            return Err(PairError::Unreachable(
                "the daemon closed the feed before answering subscribe".into(),
            ));
        }
        Ok(Err(e)) => {
            return Err(PairError::Unreachable(format!(
                "reading the subscribe reply failed: {e}"
            )));
        }
    };
    let _topics = ok_result(&first, "subscribe")?;

    let put = |leaf: Leaf| {
        session
            .declare_publisher(name.key(leaf))
            .encoding(Encoding::APPLICATION_JSON)
    };
    let status_pub = put(Leaf::Status).await.map_err(zerr)?;
    let telemetry_pub = put(Leaf::Telemetry).await.map_err(zerr)?;
    let events_pub = put(Leaf::Events).await.map_err(zerr)?;
    let alive = session
        .liveliness()
        .declare_token(name.key(Leaf::Alive))
        .await
        .map_err(zerr)?;
    if let Ok(mut p) = shared.lock() {
        p.by_instance.insert(
            name.instance.clone(),
            Served {
                socket: socket.clone(),
                status: pair_status.clone(),
            },
        );
    }
    tracing::info!(
        pair = %name,
        model = pair_status.get("model").as_str().unwrap_or("?"),
        mode = pair_status.get("mode").as_str().unwrap_or("?"),
        state = pair_status.get("state").as_str().unwrap_or("?"),
        "bridge: serving pair"
    );
    let _ = status_pub.put(pair_status.to_json()).await;

    let mut heartbeat = tokio::time::interval(STATUS_EVERY);
    heartbeat.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    heartbeat.tick().await;
    let mut lagged = 0u64;
    let ended = loop {
        tokio::select! {
            line = tokio::time::timeout(FEED_SILENCE, lines.next_line()) => match line {
                Err(_) => break "its feed went silent: the daemon hangs",
                Ok(Ok(Some(line))) => {
                    let topic = topic_of(&line);
                    match topic {
                        Some("/events") => {
                            let _ = events_pub.put(line).await;
                        }
                        Some("/lagged") => {
                            lagged += 1;
                            tracing::debug!(pair = %name, "bridge: the daemon's feed lagged: {line}");
                        }
                        Some(topic) => {
                            if topic == "/daemon"
                                && let Ok(v) = serde_json::from_str::<Value>(&line)
                                && pair_status.apply_daemon(&v["data"])
                            {
                                publish_status(&status_pub, &pair_status, shared, &name.instance).await;
                            }
                            let _ = telemetry_pub.put(line).await;
                        }
                        None => tracing::debug!(pair = %name, "bridge: a feed line without a topic: {line:?}"),
                    }
                }
                Ok(Ok(None)) => break "its feed ended: the daemon stopped",
                Ok(Err(e)) => {
                    tracing::info!(pair = %name, "bridge: the feed failed: {e}");
                    break "its feed failed";
                }
            },
            _ = heartbeat.tick() => publish_status(&status_pub, &pair_status, shared, &name.instance).await,
        }
    };
    if let Ok(mut p) = shared.lock() {
        p.by_instance.remove(&name.instance);
    }
    drop(alive);
    let _ = session.delete(name.key(Leaf::Status)).await;
    if lagged > 0 {
        tracing::info!(pair = %name, lagged, "bridge: the daemon's feed lagged (lines lost to a slow bridge)");
    }
    Ok(ended)
}

async fn publish_status(
    publisher: &zenoh::pubsub::Publisher<'_>,
    status: &PairStatus,
    shared: &Shared,
    instance: &str,
) {
    if let Ok(mut p) = shared.lock()
        && let Some(s) = p.by_instance.get_mut(instance)
    {
        s.status = status.clone();
    }
    let _ = publisher.put(status.to_json()).await;
}

/// The topic of a feed line, `{"topic":"/state",...}`, without parsing the rest.
pub fn topic_of(line: &str) -> Option<&str> {
    let rest = line.strip_prefix("{\"topic\":\"")?;
    rest.split('"').next().filter(|t| t.starts_with('/'))
}

/// The `result` of an ok reply line, or why not.
fn ok_result(line: &str, what: &'static str) -> Result<Value, PairError> {
    let v: Value = serde_json::from_str(line.trim()).map_err(|_| PairError::BadReply {
        what,
        line: settings::clip(line.trim()).into_owned(),
    })?;
    if v["ok"] == true {
        Ok(v["result"].clone())
    } else {
        Err(PairError::Refused {
            what,
            message: format!(
                "{} ({})",
                v["error"]["message"].as_str().unwrap_or("?"),
                v["error"]["code"].as_str().unwrap_or("?")
            ),
        })
    }
}

/// A reply line in the daemon's form, refusing.
pub fn refusal(id: &Value, code: &str, message: &str) -> String {
    json!({"id": id, "ok": false, "error": {"code": code, "message": message}}).to_string()
}

async fn answer_status(q: &zenoh::query::Query, opts: &ServeOptions, shared: &Shared) {
    let replies: Vec<(String, String)> = match shared.lock() {
        Ok(p) => p
            .by_instance
            .iter()
            .filter_map(|(instance, s)| {
                let key = PairName::new(&opts.host, instance).ok()?.key(Leaf::Status);
                let ke = zenoh::key_expr::KeyExpr::try_from(key.clone()).ok()?;
                q.key_expr()
                    .intersects(&ke)
                    .then(|| (key, s.status.to_json()))
            })
            .collect(),
        Err(_) => Vec::new(),
    };
    for (key, payload) in replies {
        let _ = q
            .reply(key, payload)
            .encoding(Encoding::APPLICATION_JSON)
            .await;
    }
}

/// What a ctl query asks, checked against the policy; the line to forward or the refusal.
pub fn check_ctl(
    body: Option<&str>,
    instance_served: bool,
    opts: &ServeOptions,
    pair: &PairName,
) -> Result<String, String> {
    let null = Value::Null;
    if let CtlPolicy::Withheld(why) = &opts.policy {
        return Err(refusal(&null, "ctl_not_served", why));
    }
    let Some(body) = body else {
        return Err(refusal(
            &null,
            "malformed",
            "the query carries no request line (its payload is the control plane's request, {\"id\": 1, \"req\": \"status\"})",
        ));
    };
    let body = body.trim_end_matches('\n');
    if body.len() > MAX_REQUEST_BYTES {
        return Err(refusal(
            &null,
            "too_large",
            &format!(
                "the request line is longer than {MAX_REQUEST_BYTES} bytes; a request is at most {MAX_REQUEST_BYTES} bytes"
            ),
        ));
    }
    let v: Value = serde_json::from_str(body)
        .map_err(|e| refusal(&null, "malformed", &format!("not JSON: {e}")))?;
    let id = v.get("id").cloned().unwrap_or(Value::Null);
    let Some(req) = v.get("req").and_then(Value::as_str) else {
        return Err(refusal(
            &id,
            "malformed",
            "the request has no \"req\" string",
        ));
    };
    if req == "subscribe" {
        return Err(refusal(
            &id,
            "not_over_the_bridge",
            &format!(
                "subscribe streams; over Zenoh the feed is {} and {}",
                pair.key(Leaf::Telemetry),
                pair.key(Leaf::Events)
            ),
        ));
    }
    if opts.read_only && !READ_ONLY_REQUESTS.contains(&req) {
        return Err(refusal(
            &id,
            "read_only",
            &format!(
                "the bridge of {} is read-only: it answers status and stats, not {req}",
                pair.host
            ),
        ));
    }
    if !instance_served {
        return Err(refusal(
            &id,
            "no_such_pair",
            &format!(
                "the bridge of host {} serves no pair {:?} (see `robotctl-bridge fleet`)",
                pair.host, pair.instance
            ),
        ));
    }
    // Forwarded in serde's compact form: one line whatever the query held (a raw newline
    // between JSON tokens would reach the daemon as a second request).
    Ok(v.to_string())
}

async fn answer_ctl(q: zenoh::query::Query, opts: &ServeOptions, shared: &Shared) {
    let Some(pair) = PairName::of_key(q.key_expr().as_str(), Leaf::Ctl) else {
        let refused = refusal(
            &Value::Null,
            "one_pair",
            &format!(
                "ctl takes one pair's key, robotctl/{}/<instance>/ctl, not {}",
                opts.host,
                q.key_expr()
            ),
        );
        let _ = q
            .reply_err(refused)
            .encoding(Encoding::APPLICATION_JSON)
            .await;
        return;
    };
    let socket = shared
        .lock()
        .ok()
        .and_then(|p| p.by_instance.get(&pair.instance).map(|s| s.socket.clone()));
    let body = q
        .payload()
        .and_then(|p| p.try_to_string().ok())
        .map(|s| s.into_owned());
    let answer = match check_ctl(body.as_deref(), socket.is_some(), opts, &pair) {
        Err(refused) => refused,
        Ok(line) => {
            let socket = socket.expect("checked: the pair is served");
            tracing::debug!(pair = %pair, "bridge: ctl {line}");
            match daemon_request(socket, pair.instance.clone(), line.clone()).await {
                Ok(reply) => reply.trim_end().to_string(),
                Err(why) => {
                    let id = serde_json::from_str::<Value>(&line)
                        .ok()
                        .and_then(|v| v.get("id").cloned())
                        .unwrap_or(Value::Null);
                    refusal(&id, "unreachable", &why)
                }
            }
        }
    };
    let _ = q
        .reply(pair.key(Leaf::Ctl), answer)
        .encoding(Encoding::APPLICATION_JSON)
        .await;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(policy: CtlPolicy, read_only: bool) -> ServeOptions {
        ServeOptions {
            host: "h".into(),
            instances: "*".into(),
            read_only,
            telemetry_rate_hz: 10.0,
            policy,
            socket_dir: PathBuf::from("/nonexistent"),
        }
    }

    fn code(r: Result<String, String>) -> String {
        let v: Value = serde_json::from_str(&r.unwrap_err()).unwrap();
        assert_eq!(v["ok"], false);
        v["error"]["code"].as_str().unwrap().to_string()
    }

    #[test]
    fn ctl_queries_are_checked_before_they_reach_a_daemon() {
        let pair = PairName::new("h", "a").unwrap();
        let o = opts(CtlPolicy::InsecureLoopback, false);
        let set = r#"{"id": 3, "req": "set-period", "args": {"period": "60ms"}}"#;
        let forwarded: Value =
            serde_json::from_str(&check_ctl(Some(set), true, &o, &pair).unwrap()).unwrap();
        assert_eq!(forwarded, serde_json::from_str::<Value>(set).unwrap());
        // A raw newline inside the JSON does not become a second request on the socket.
        let hidden = "{\"id\":1,\"req\":\"status\",\"x\":[\n{\"id\":2,\"req\":\"arm\"}\n]}";
        let line = check_ctl(Some(hidden), true, &o, &pair).unwrap();
        assert!(!line.contains('\n') && !line.contains('\r'), "{line}");
        let ro_hidden =
            check_ctl(Some(hidden), true, &opts(CtlPolicy::MutualTls, true), &pair).unwrap();
        assert!(!ro_hidden.contains('\n'), "{ro_hidden}");
        assert_eq!(code(check_ctl(Some(set), false, &o, &pair)), "no_such_pair");
        assert_eq!(code(check_ctl(None, true, &o, &pair)), "malformed");
        assert_eq!(code(check_ctl(Some("{"), true, &o, &pair)), "malformed");
        assert_eq!(
            code(check_ctl(Some(r#"{"id":1}"#), true, &o, &pair)),
            "malformed"
        );
        assert_eq!(
            code(check_ctl(
                Some(r#"{"id":1,"req":"subscribe"}"#),
                true,
                &o,
                &pair
            )),
            "not_over_the_bridge"
        );
        let long = format!(r#"{{"id":1,"req":"status","pad":"{}"}}"#, "x".repeat(5000));
        assert_eq!(code(check_ctl(Some(&long), true, &o, &pair)), "too_large");
        // Read-only: status and stats pass, the rest is refused with the id kept.
        let ro = opts(CtlPolicy::MutualTls, true);
        assert!(check_ctl(Some(r#"{"id":1,"req":"status"}"#), true, &ro, &pair).is_ok());
        assert!(check_ctl(Some(r#"{"id":1,"req":"stats"}"#), true, &ro, &pair).is_ok());
        let r = check_ctl(Some(set), true, &ro, &pair).unwrap_err();
        let v: Value = serde_json::from_str(&r).unwrap();
        assert_eq!(
            (v["id"].clone(), v["error"]["code"].clone()),
            (json!(3), json!("read_only"))
        );
        // Withheld: everything refused, saying why.
        let w = opts(CtlPolicy::Withheld("no TLS".into()), false);
        let r = check_ctl(Some(r#"{"id":1,"req":"status"}"#), true, &w, &pair).unwrap_err();
        assert!(r.contains("ctl_not_served") && r.contains("no TLS"), "{r}");
        assert_eq!(o.ctl_name(), "insecure-loopback");
        assert_eq!(ro.ctl_name(), "mutual-tls read-only");
    }

    #[test]
    fn the_topic_of_a_feed_line_is_read_from_its_prefix() {
        assert_eq!(
            topic_of(r#"{"topic":"/state","log_time_ns":1,"data":{}}"#),
            Some("/state")
        );
        assert_eq!(
            topic_of(r#"{"topic":"/lagged","missed":3}"#),
            Some("/lagged")
        );
        assert_eq!(topic_of(r#"{"id":1,"ok":true}"#), None);
        assert_eq!(topic_of(r#"{"topic":"state"}"#), None);
    }
}
