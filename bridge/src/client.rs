//! The remote client: `robotctl-bridge ctl HOST/INSTANCE REQUEST [ARG]` (one request to one
//! pair's control plane through its host's bridge) and `robotctl-bridge fleet` (every pair on
//! the network with its state, period, deadline misses and trips).

use crate::keys::{self, Leaf, PairName};
use serde_json::Value;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use zenoh::Session;
use zenoh::bytes::Encoding;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::sample::SampleKind;

/// How long after the first peer is connected the one-shot `fleet` waits for the bridges'
/// declarations before it asks.
pub const FLEET_SETTLE: Duration = Duration::from_millis(300);

/// Why a remote request got no answer.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error(
        "no bridge serves {pair} on this Zenoh network: nothing answered on {key} within {waited:?} (is `robotctl-bridge serve` running on host {host}, and does your --zenoh-config reach it?)"
    )]
    NoBridge {
        pair: PairName,
        key: String,
        host: String,
        waited: Duration,
    },
    #[error("the bridge of {pair} answered with an error: {message}")]
    BridgeError { pair: PairName, message: String },
    #[error("the bridge of {pair} answered something else than a reply line: {reply:?}")]
    NotAReply { pair: PairName, reply: String },
    #[error(transparent)]
    Request(#[from] plane::RequestLineError),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zerr(e: zenoh::Error) -> ClientError {
    ClientError::Zenoh(e.to_string())
}

/// Wait until a queryable matches `key` (a query before its declaration arrived gets no reply at
/// once), at most `timeout`: whether one does.
pub async fn wait_for_queryable(
    session: &Session,
    key: &str,
    timeout: Duration,
) -> Result<bool, ClientError> {
    let querier = session
        .declare_querier(key.to_string())
        .target(QueryTarget::All)
        .await
        .map_err(zerr)?;
    let t0 = Instant::now();
    loop {
        if querier.matching_status().await.map_err(zerr)?.matching() {
            return Ok(true);
        }
        if t0.elapsed() >= timeout {
            return Ok(false);
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Wait until the session has a peer (or a router), at most `timeout`: whether it has.
pub async fn wait_for_peer(session: &Session, timeout: Duration) -> bool {
    let t0 = Instant::now();
    loop {
        if session.info().peers_zid().await.next().is_some()
            || session.info().routers_zid().await.next().is_some()
        {
            return true;
        }
        if t0.elapsed() >= timeout {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// One request to a pair's control plane through its bridge: the daemon's reply line (parsed).
pub async fn ctl(
    session: &Session,
    pair: &PairName,
    request: &str,
    arg: Option<&str>,
    timeout: Duration,
) -> Result<Value, ClientError> {
    let line = plane::request_line(1, request, arg)?;
    let key = pair.key(Leaf::Ctl);
    let t0 = Instant::now();
    let no_bridge = || ClientError::NoBridge {
        pair: pair.clone(),
        key: key.clone(),
        host: pair.host.clone(),
        waited: timeout,
    };
    if !wait_for_queryable(session, &key, timeout).await? {
        return Err(no_bridge());
    }
    let replies = session
        .get(key.clone())
        .payload(line)
        .encoding(Encoding::APPLICATION_JSON)
        .timeout(
            timeout
                .saturating_sub(t0.elapsed())
                .max(Duration::from_millis(100)),
        )
        .await
        .map_err(zerr)?;
    // The first reply is the answer (one bridge serves a host's pairs).
    let Ok(reply) = replies.recv_async().await else {
        return Err(no_bridge());
    };
    match reply.result() {
        Ok(sample) => {
            let text = sample
                .payload()
                .try_to_string()
                .map(|s| s.into_owned())
                .unwrap_or_default();
            serde_json::from_str(text.trim()).map_err(|_| ClientError::NotAReply {
                pair: pair.clone(),
                reply: settings::clip(&text).into_owned(),
            })
        }
        Err(e) => Err(ClientError::BridgeError {
            pair: pair.clone(),
            message: e
                .payload()
                .try_to_string()
                .map(|s| s.into_owned())
                .unwrap_or_default(),
        }),
    }
}

/// Every pair's latest status, by name: one query to every bridge's status queryable. `None`
/// when no bridge answered within `timeout`.
pub async fn fleet_once(
    session: &Session,
    timeout: Duration,
) -> Result<Option<BTreeMap<PairName, Value>>, ClientError> {
    let key = keys::fleet_wildcard(Leaf::Status);
    // A querier on the fleet's wildcard does not report the bridges' `robotctl/<host>/*/status`
    // as matching (zenoh 1.10): wait for a peer, then for its declarations.
    if !wait_for_peer(session, timeout).await {
        return Ok(None);
    }
    tokio::time::sleep(FLEET_SETTLE).await;
    let replies = session
        .get(key)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(timeout)
        .await
        .map_err(zerr)?;
    let mut out = BTreeMap::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result()
            && let Some(name) = PairName::of_key(sample.key_expr().as_str(), Leaf::Status)
            && let Ok(text) = sample.payload().try_to_string()
            && let Ok(v) = serde_json::from_str::<Value>(&text)
        {
            out.insert(name, v);
        }
    }
    Ok(Some(out))
}

/// The live fleet: the status publications and the liveliness tokens, `render` called with the
/// whole table at every change (and at least every second) until `stop` resolves.
pub async fn fleet_live(
    session: &Session,
    timeout: Duration,
    mut render: impl FnMut(&BTreeMap<PairName, Value>),
    stop: impl std::future::Future<Output = ()>,
) -> Result<(), ClientError> {
    let mut table = fleet_once(session, timeout).await?.unwrap_or_default();
    let statuses = session
        .declare_subscriber(keys::fleet_wildcard(Leaf::Status))
        .await
        .map_err(zerr)?;
    let alive = session
        .liveliness()
        .declare_subscriber(keys::fleet_wildcard(Leaf::Alive))
        .history(true)
        .await
        .map_err(zerr)?;
    render(&table);
    let mut every = tokio::time::interval(Duration::from_secs(1));
    tokio::pin!(stop);
    loop {
        tokio::select! {
            () = &mut stop => return Ok(()),
            Ok(s) = statuses.recv_async() => {
                if let Some(name) = PairName::of_key(s.key_expr().as_str(), Leaf::Status) {
                    match s.kind() {
                        SampleKind::Delete => { table.remove(&name); }
                        SampleKind::Put => {
                            if let Ok(v) = s.payload().try_to_string().map(|t| serde_json::from_str::<Value>(&t)) && let Ok(v) = v {
                                table.insert(name, v);
                            }
                        }
                    }
                }
            }
            Ok(s) = alive.recv_async() => {
                if s.kind() == SampleKind::Delete
                    && let Some(name) = PairName::of_key(s.key_expr().as_str(), Leaf::Alive)
                {
                    table.remove(&name);
                }
            }
            _ = every.tick() => {}
        }
        render(&table);
    }
}

/// Every publication under `key` until `stop`: printed as JSON lines when `print`; the
/// messages counted per key.
pub async fn watch(
    session: &Session,
    key: &str,
    print: bool,
    stop: impl std::future::Future<Output = ()>,
) -> Result<BTreeMap<String, u64>, ClientError> {
    use std::io::Write as _;
    let sub = session
        .declare_subscriber(key.to_string())
        .await
        .map_err(zerr)?;
    let mut counts = BTreeMap::new();
    tokio::pin!(stop);
    loop {
        tokio::select! {
            () = &mut stop => return Ok(counts),
            got = sub.recv_async() => {
                let Ok(s) = got else { return Ok(counts) };
                *counts.entry(s.key_expr().to_string()).or_insert(0) += 1;
                if print {
                    let text = s.payload().try_to_string().map(|t| t.into_owned()).unwrap_or_default();
                    let payload = serde_json::from_str::<Value>(&text).unwrap_or(Value::String(text));
                    let kind = if s.kind() == SampleKind::Delete { "delete" } else { "put" };
                    let line = serde_json::json!({"key": s.key_expr().as_str(), "kind": kind, "payload": payload});
                    let mut o = std::io::stdout().lock();
                    if writeln!(o, "{line}").is_err() {
                        return Ok(counts);
                    }
                }
            }
        }
    }
}

/// p50, p90, p99, max of samples in ns, as µs.
fn percentiles_us(mut ns: Vec<u64>) -> Value {
    ns.sort_unstable();
    let at = |q: f64| {
        if ns.is_empty() {
            return Value::Null;
        }
        // Nearest rank.
        let i = ((q * ns.len() as f64).ceil() as usize).clamp(1, ns.len()) - 1;
        serde_json::json!(ns[i] as f64 / 1e3)
    };
    serde_json::json!({"count": ns.len(), "p50": at(0.5), "p90": at(0.9), "p99": at(0.99), "max": at(1.0)})
}

/// `count` status round trips through the bridge, and as many straight to the daemon's socket
/// in the same run (interleaved: the machine's load falls on both alike), as percentiles in µs
/// and their ratios.
pub async fn status_latency(
    session: &Session,
    pair: &PairName,
    count: usize,
) -> Result<Value, ClientError> {
    let key = pair.key(Leaf::Ctl);
    let timeout = Duration::from_secs(5);
    if !wait_for_queryable(session, &key, timeout).await? {
        return Err(ClientError::NoBridge {
            pair: pair.clone(),
            key,
            host: pair.host.clone(),
            waited: timeout,
        });
    }
    let querier = session
        .declare_querier(key.clone())
        .timeout(timeout)
        .await
        .map_err(zerr)?;
    let line = plane::request_line(1, "status", None)?;
    let socket = plane::socket_path(&pair.instance);
    let (mut bridge, mut direct) = (Vec::with_capacity(count), Vec::with_capacity(count));
    // Only answered statuses count; anything else is counted by its code.
    let mut refused: BTreeMap<String, u64> = BTreeMap::new();
    let mut refuse = |code: &str| *refused.entry(code.to_string()).or_insert(0) += 1;
    let code_of = |text: &str| -> Option<String> {
        let v: Value = serde_json::from_str(text.trim()).ok()?;
        if v["ok"] == true {
            None
        } else {
            Some(
                v["error"]["code"]
                    .as_str()
                    .unwrap_or("not_a_reply")
                    .to_string(),
            )
        }
    };
    for _ in 0..count {
        let t0 = Instant::now();
        let replies = querier.get().payload(line.clone()).await.map_err(zerr)?;
        match replies.recv_async().await {
            Ok(r) => match r.result() {
                Ok(s) => {
                    let ns = t0.elapsed().as_nanos() as u64;
                    let text = s
                        .payload()
                        .try_to_string()
                        .map(|t| t.into_owned())
                        .unwrap_or_default();
                    match code_of(&text) {
                        None => bridge.push(ns),
                        Some(code) => refuse(&format!("bridge: {code}")),
                    }
                }
                Err(_) => refuse("bridge: error reply"),
            },
            Err(_) => refuse("bridge: no reply"),
        }
        let (s, l) = (socket.clone(), line.clone());
        let took = tokio::task::spawn_blocking(move || {
            let t0 = Instant::now();
            plane::request(&s, &l, timeout).map(|r| (t0.elapsed().as_nanos() as u64, r))
        })
        .await;
        match took {
            Ok(Ok((ns, reply))) => match code_of(&reply) {
                None => direct.push(ns),
                Some(code) => refuse(&format!("direct: {code}")),
            },
            _ => refuse("direct: no reply"),
        }
        // Paced well under the daemon's request limit (2000/s, both kinds together).
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let (b, d) = (percentiles_us(bridge), percentiles_us(direct));
    let ratio = |k: &str| match (b[k].as_f64(), d[k].as_f64()) {
        (Some(x), Some(y)) if y > 0.0 => serde_json::json!(x / y),
        _ => Value::Null,
    };
    Ok(serde_json::json!({
        "pair": pair.to_string(),
        "through_bridge_us": b,
        "direct_us": d,
        "p50_ratio": ratio("p50"),
        "p99_ratio": ratio("p99"),
        "refused": refused,
    }))
}

/// The fleet as a table for a person: a row per pair.
pub fn fleet_table(table: &BTreeMap<PairName, Value>) -> String {
    use std::fmt::Write as _;
    let mut rows = vec![[
        "HOST".to_string(),
        "INSTANCE".to_string(),
        "STATE".to_string(),
        "PHASE".to_string(),
        "PERIOD".to_string(),
        "MISSES".to_string(),
        "TRIPS".to_string(),
        "MODEL".to_string(),
        "CTL".to_string(),
    ]];
    for (name, v) in table {
        let text = |k: &str| v[k].as_str().unwrap_or("-").to_string();
        let count = |k: &str| v[k].as_u64().map_or("-".to_string(), |n| n.to_string());
        let period = v["period_s"]
            .as_f64()
            .map_or("-".to_string(), plane::text::duration_text);
        rows.push([
            name.host.clone(),
            name.instance.clone(),
            text("state"),
            text("phase"),
            period,
            count("deadline_misses"),
            count("trips"),
            text("model"),
            text("ctl"),
        ]);
    }
    let widths: Vec<usize> = (0..rows[0].len())
        .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
        .collect();
    let mut s = String::new();
    for r in &rows {
        let mut line = String::new();
        for (c, cell) in r.iter().enumerate() {
            let _ = write!(line, "{cell:<w$}  ", w = widths[c]);
        }
        let _ = writeln!(s, "{}", line.trim_end());
    }
    if table.is_empty() {
        s.push_str("(no pair)\n");
    }
    s
}

/// The fleet as JSON: `[{"host", "instance", ...status}]`, sorted by host and instance.
pub fn fleet_json(table: &BTreeMap<PairName, Value>) -> Value {
    Value::Array(table.values().cloned().collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn percentiles_are_nearest_rank_in_microseconds() {
        let v = percentiles_us((1..=100).map(|i| i * 1000).collect());
        assert_eq!(v["count"], 100);
        assert_eq!(v["p50"], 50.0);
        assert_eq!(v["p90"], 90.0);
        assert_eq!(v["p99"], 99.0);
        assert_eq!(v["max"], 100.0);
        assert_eq!(percentiles_us(vec![7000])["p50"], 7.0);
        assert_eq!(percentiles_us(Vec::new())["p50"], Value::Null);
    }

    #[test]
    fn the_fleet_table_has_a_row_per_pair_with_units() {
        let mut t = BTreeMap::new();
        t.insert(
            PairName::new("h", "b").unwrap(),
            json!({"host": "h", "instance": "b", "state": "running", "phase": "run", "period_s": 0.06,
                   "deadline_misses": 3, "trips": 0, "model": "xy-table", "ctl": "insecure-loopback"}),
        );
        t.insert(
            PairName::new("h", "a").unwrap(),
            json!({"host": "h", "instance": "a", "state": "tripped", "period_s": 0.001, "deadline_misses": 0, "trips": 2}),
        );
        let s = fleet_table(&t);
        let lines: Vec<&str> = s.lines().collect();
        assert_eq!(lines.len(), 3, "{s}");
        assert!(lines[0].starts_with("HOST  INSTANCE  STATE"), "{s}");
        assert!(lines[1].starts_with("h     a         tripped"), "{s}");
        assert!(lines[1].contains("1 ms") && lines[1].contains(" 2 "), "{s}");
        assert!(
            lines[2].contains("60 ms") && lines[2].contains("xy-table"),
            "{s}"
        );
        assert_eq!(fleet_json(&t)[0]["instance"], "a");
        assert!(fleet_table(&BTreeMap::new()).ends_with("(no pair)\n"));
    }
}
