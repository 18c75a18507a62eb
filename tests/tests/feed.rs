//! The run's feed (issue 24, item 1): `trace.mcap` read back with the `mcap` crate and compared
//! with `trace.csv` row by row; a Foxglove WebSocket client (the protocol
//! `foxglove.sdk.v1` of the Foxglove SDK, over tungstenite) connected to a live pair receives its channels;
//! the control plane's `subscribe` streams the same feed.

use pair_tests::*;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::time::{Duration, Instant};

/// The CSV trace as rows of named cells.
fn csv_rows(dir: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(str::to_string))
                .collect()
        })
        .collect()
}

/// Every message of an MCAP file, per topic, in file order: (log time, JSON), and each
/// channel's schema (name, encoding, the schema's JSON).
type Mcap = (
    BTreeMap<String, Vec<(u64, Value)>>,
    BTreeMap<String, (String, String, Value)>,
);

fn read_mcap(path: &Path) -> Mcap {
    let bytes = std::fs::read(path).unwrap();
    let mut by_topic: BTreeMap<String, Vec<(u64, Value)>> = BTreeMap::new();
    let mut schemas = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        assert_eq!(m.channel.message_encoding, "json", "{topic}");
        let s = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        schemas.entry(topic.clone()).or_insert_with(|| {
            (
                s.name.clone(),
                s.encoding.clone(),
                serde_json::from_slice(&s.data).unwrap(),
            )
        });
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        by_topic.entry(topic).or_default().push((m.log_time, v));
    }
    (by_topic, schemas)
}

/// The JSON number of a CSV cell (`null` where the cell is not finite).
fn same(csv: &str, json: &Value) -> bool {
    let x: f64 = csv.parse().unwrap();
    if x.is_finite() {
        json.as_f64() == Some(x)
    } else {
        json.is_null()
    }
}

#[test]
fn trace_mcap_holds_every_row_of_trace_csv_channel_by_channel() {
    let instance = unique_instance("feed-mcap");
    let dir = scratch_dir(&instance);
    // The default scenario (the X-Y tracker: approach, motion, end) in lock-step, its table in
    // this test's directory.
    let text = std::fs::read_to_string(workspace_root().join("configs/default.toml"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with("step = "))
        .map(|l| match l.starts_with("mode = ") {
            true => LOCKSTEP.to_string(),
            // One period: the 1 ms table is the real-time config's, not this test's.
            false if l.starts_with("periods = [") => "periods = [\"10ms\"]".to_string(),
            false => l.replace("\"../tables/", &format!("\"{}/", dir.display())),
        })
        .collect::<Vec<_>>()
        .join("\n");
    let cfg = write(&dir, "pair.toml", &text);
    let out = dir.join("run");
    let s = launch_ok(&cfg, &instance, &out, &[], "lock-step launch");
    let rows = csv_rows(&out);
    assert!(rows.len() > 50, "{} rows", rows.len());
    let (topics, schemas) = read_mcap(&out.join("trace.mcap"));

    // Every channel has a JSON Schema that names its fields; the messages have them all.
    let names: BTreeSet<&str> = schemas.keys().map(String::as_str).collect();
    for t in [
        "/state",
        "/reference",
        "/input",
        "/error",
        "/true_state",
        "/latency",
        "/daemon",
        "/events",
    ] {
        assert!(names.contains(t), "no channel {t} in {names:?}");
        let (name, encoding, schema) = &schemas[t];
        assert_eq!(encoding, "jsonschema", "{t}");
        assert!(
            name.starts_with("robotctl.") || name == "foxglove.Log",
            "{name}"
        );
        for (_, msg) in &topics[t] {
            for req in schema["required"].as_array().unwrap() {
                let k = req.as_str().unwrap();
                assert!(msg.get(k).is_some(), "{t} message lacks {k}: {msg}");
            }
        }
    }
    let keys = ["X_m", "Y_m", "X_dot_m_s", "Y_dot_m_s"];
    let inputs = ["u_X_a", "u_Y_a"];

    // One message per channel for every row, in the rows' order, with the rows' values to the
    // bit (both are shortest round-trip decimal).
    for t in [
        "/state",
        "/reference",
        "/input",
        "/error",
        "/latency",
        "/daemon",
    ] {
        assert_eq!(topics[t].len(), rows.len(), "{t}");
    }
    let with_truth = rows.iter().filter(|r| !r["true1"].is_empty()).count();
    assert_eq!(topics["/true_state"].len(), with_truth);
    assert!(
        with_truth > 0,
        "a lock-step simulator reports its true state"
    );
    let mut truth = topics["/true_state"].iter();
    for (i, row) in rows.iter().enumerate() {
        let (t_ns, st) = &topics["/state"][i];
        let plant_time_s: f64 = row["plant_time_s"].parse().unwrap();
        assert_eq!(*t_ns, (plant_time_s * 1e9).round() as u64, "row {i}");
        assert_eq!(
            st["tick"].as_u64().unwrap().to_string(),
            row["tick"],
            "row {i}"
        );
        assert_eq!(st["tick"], i as u64, "the tick index counts every tick");
        assert_eq!(st["k"].as_u64().unwrap().to_string(), row["k"], "row {i}");
        assert_eq!(st["phase"], row["phase"].as_str(), "row {i}");
        // Seconds as trace.csv computes them (`ns * 1e-9`), to the bit.
        assert!(same(&row["plant_time_s"], &st["plant_time_s"]), "row {i}");
        let (_, rf) = &topics["/reference"][i];
        let (_, er) = &topics["/error"][i];
        for (j, key) in keys.iter().enumerate() {
            let x = &row[&format!("x{}", j + 1)];
            let xr = &row[&format!("xref{}", j + 1)];
            assert!(same(x, &st[key]), "row {i} {key}: {x} vs {}", st[key]);
            assert!(same(xr, &rf[key]), "row {i} {key}: {xr} vs {}", rf[key]);
            let e = x.parse::<f64>().unwrap() - xr.parse::<f64>().unwrap();
            assert_eq!(er[key].as_f64(), Some(e), "row {i} {key}");
        }
        let (_, inp) = &topics["/input"][i];
        for (j, key) in inputs.iter().enumerate() {
            assert!(
                same(&row[&format!("u{}", j + 1)], &inp[key]),
                "row {i} {key}"
            );
        }
        assert_eq!(
            inp["cmd_flags"].as_u64().unwrap().to_string(),
            row["cmd_flags"]
        );
        let (_, d) = &topics["/daemon"][i];
        assert_eq!(d["table_id"], row["table_id"].as_str());
        assert!(same(&row["period_s"], &d["period_s"]));
        if !row["true1"].is_empty() {
            let (_, tr) = truth.next().unwrap();
            assert_eq!(tr["tick"], st["tick"]);
            for (j, key) in keys.iter().enumerate() {
                assert!(same(&row[&format!("true{}", j + 1)], &tr[key]), "row {i}");
            }
        }
    }
    // The run's events: the motion starts where the approach arrived (the run ends at its
    // last scheduled tick, in phase run), at the tick where the phase in the trace changes.
    let events: Vec<(&str, u64)> = topics["/events"]
        .iter()
        .map(|(_, e)| (e["kind"].as_str().unwrap(), e["tick"].as_u64().unwrap()))
        .collect();
    let kinds: Vec<&str> = events.iter().map(|e| e.0).collect();
    assert_eq!(kinds, ["start"], "{events:?}");
    assert_eq!(rows[events[0].1 as usize - 1]["phase"], "approach");
    for (kind, tick) in &events {
        let row = &rows[*tick as usize];
        let prev = &rows[*tick as usize - 1];
        assert_ne!(row["phase"], prev["phase"], "{kind} at tick {tick}");
    }
    // The summary counts what the file holds.
    let total: usize = topics.values().map(Vec::len).sum();
    assert_eq!(s["mcap"]["messages"], total as u64, "{}", s["mcap"]);
    assert!(s["mcap"]["error"].is_null());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A control-plane request line to a daemon's socket; its reply.
fn ctl(socket: &Path, req: &str) -> Value {
    let mut s = std::os::unix::net::UnixStream::connect(socket).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    writeln!(s, "{{\"id\":1,\"req\":\"{req}\"}}").unwrap();
    let mut line = String::new();
    BufReader::new(s).read_line(&mut line).unwrap();
    serde_json::from_str(&line).unwrap()
}

#[test]
fn a_foxglove_client_and_a_subscriber_receive_a_live_pairs_channels() {
    let instance = unique_instance("feed-live");
    let dir = scratch_dir(&instance);
    let cfg = write(&dir, "pair.toml", &arm_config(REALTIME, "1s", ""));
    let out = dir.join("run");
    let daemon = Reaped::new(
        launch_command(&cfg, &instance, &out)
            .args(["--wait", "--stay", "--foxglove", "127.0.0.1:0"])
            .args(["--live-rate", "100"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let socket = socket_in(None, &instance);
    let mut status = Value::Null;
    wait_for("the daemon's plane", Duration::from_secs(60), || {
        if !socket.exists() {
            return false;
        }
        status = ctl(&socket, "status");
        status["ok"] == true && status["result"]["counters"]["ticks"].as_u64() > Some(0)
    });
    let url = status["result"]["foxglove"].as_str().unwrap().to_string();
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");
    assert_eq!(status["result"]["live_rate_hz"], 100.0);

    // The plane's subscriber, to two topics.
    let mut sub = std::os::unix::net::UnixStream::connect(&socket).unwrap();
    sub.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    writeln!(
        sub,
        r#"{{"id":7,"req":"subscribe","args":{{"topics":["/state","/events"]}}}}"#
    )
    .unwrap();
    let mut sub = BufReader::new(sub);
    let mut line = String::new();
    sub.read_line(&mut line).unwrap();
    let reply: Value = serde_json::from_str(&line).unwrap();
    assert_eq!(reply["ok"], true, "{reply}");
    let topics: Vec<&str> = reply["result"]["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["topic"].as_str().unwrap())
        .collect();
    assert_eq!(topics, ["/state", "/events"]);
    assert_eq!(
        reply["result"]["topics"][0]["schema"]["properties"]["q1_rad"]["type"],
        serde_json::json!(["number", "null"])
    );

    // The Foxglove client: its protocol's handshake, the advertised channels, a subscription
    // to each.
    let mut req =
        tungstenite::client::IntoClientRequest::into_client_request(url.as_str()).unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::connect(req).unwrap();
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
    }
    let mut channels: BTreeMap<u64, String> = BTreeMap::new();
    let mut server_name = String::new();
    let mut subscribed = false;
    let mut got: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    let want = [
        "/state",
        "/reference",
        "/input",
        "/error",
        "/latency",
        "/daemon",
        "/events",
    ];
    let t0 = Instant::now();
    let mut armed = false;
    let mut started = false;
    while want.iter().any(|t| !got.contains_key(*t)) || !started {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "channels received: {:?} of {channels:?}",
            got.keys().collect::<Vec<_>>()
        );
        match ws.read() {
            Ok(tungstenite::Message::Text(t)) => {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                match v["op"].as_str() {
                    Some("serverInfo") => server_name = v["name"].as_str().unwrap().into(),
                    Some("advertise") => {
                        for c in v["channels"].as_array().unwrap() {
                            assert_eq!(c["encoding"], "json");
                            assert_eq!(c["schemaEncoding"], "jsonschema");
                            channels.insert(
                                c["id"].as_u64().unwrap(),
                                c["topic"].as_str().unwrap().into(),
                            );
                        }
                    }
                    _ => {}
                }
            }
            Ok(tungstenite::Message::Binary(b)) => {
                // Message data: op 1, subscription id u32, log time u64, the message.
                assert_eq!(b[0], 1);
                let sub_id = u32::from_le_bytes(b[1..5].try_into().unwrap()) as u64;
                let topic = channels[&sub_id].clone();
                let v: Value = serde_json::from_slice(&b[13..]).unwrap();
                got.entry(topic).or_default().push(v);
            }
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => panic!("websocket: {e}"),
        }
        if !subscribed && channels.len() >= want.len() {
            // Subscription id = channel id: the data frames name the channel.
            let subs: Vec<Value> = channels
                .keys()
                .map(|id| serde_json::json!({"id": id, "channelId": id}))
                .collect();
            ws.send(tungstenite::Message::text(
                serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string(),
            ))
            .unwrap();
            subscribed = true;
        }
        if subscribed && !armed && got.contains_key("/state") {
            // Refused until the plant has sent enough valid samples: asked again.
            let a = ctl(&socket, "arm");
            match a["ok"] == true {
                true => armed = true,
                false => assert_eq!(a["error"]["code"], "no_valid_samples", "{a}"),
            }
        }
        if armed && !started {
            let s = ctl(&socket, "status");
            if s["result"]["at_start"] == true {
                let a = ctl(&socket, "start");
                assert_eq!(a["ok"], true, "{a}");
                started = true;
            }
        }
    }
    assert_eq!(server_name, format!("robotctl {instance}"));
    assert!(channels.values().any(|t| t == "/true_state"));
    // The state is the model's, named with units; the events say what happened.
    let st = &got["/state"][0];
    assert!(st["q1_rad"].is_number() && st["tick"].is_u64(), "{st}");
    let kinds: Vec<&str> = got["/events"]
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert!(kinds.contains(&"arm"), "{kinds:?}");
    // The live state comes in tick order (its rate is a wall-clock figure: not asserted here).
    let ticks: Vec<u64> = got["/state"]
        .iter()
        .map(|s| s["tick"].as_u64().unwrap())
        .collect();
    assert!(
        ticks.windows(2).all(|w| w[1] > w[0]),
        "the live state's ticks increase: {ticks:?}"
    );

    // The subscriber had the same feed, only its two topics, the events among them.
    let mut sub_topics = BTreeSet::new();
    let mut sub_kinds = Vec::new();
    let t1 = Instant::now();
    while !sub_kinds.contains(&"start".to_string()) {
        assert!(t1.elapsed() < Duration::from_secs(30), "{sub_kinds:?}");
        line.clear();
        sub.read_line(&mut line).unwrap();
        let v: Value = serde_json::from_str(&line).unwrap();
        let topic = v["topic"].as_str().unwrap().to_string();
        if topic == "/events" {
            sub_kinds.push(v["data"]["kind"].as_str().unwrap().to_string());
        }
        assert!(v["log_time_ns"].is_u64());
        sub_topics.insert(topic);
    }
    assert!(sub_topics.iter().all(|t| t == "/state" || t == "/events"));
    assert!(sub_kinds.contains(&"arm".to_string()), "{sub_kinds:?}");

    let stop = ctl(&socket, "stop");
    assert_eq!(stop["ok"], true, "{stop}");
    let o = daemon.take().wait_with_output().unwrap();
    assert_ok(&o, "the live daemon");
    let s = json_stdout(&o);
    assert_eq!(s["foxglove"], url.as_str());
    assert!(s["mcap"]["messages"].as_u64().unwrap() > 0);
    let _ = std::fs::remove_dir_all(&dir);
}
