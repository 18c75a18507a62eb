//! A pair's status as the bridge publishes it on `robotctl/<host>/<instance>/status`: the
//! daemon's `status` reply once, when the bridge takes the pair up (what does not change:
//! model, mode, periods, the live view's address), then every `/daemon` line of its live feed
//! (what does). Never polled: the feed streams it.
//!
//! The payload, JSON (`application/json`):
//!
//! | field | type | unit | meaning |
//! | --- | --- | --- | --- |
//! | `host`, `instance` | string | | the pair's name on the network |
//! | `model`, `mode` | string | | the plant preset; `realtime` or `lockstep` |
//! | `state`, `phase` | string | | the daemon's state and the loop's phase |
//! | `period_s` | f64 | s | the period of the schedule applied |
//! | `periods_s` | [f64] | s | the periods its table has (`set-period` takes these) |
//! | `table_id` | string | | the schedule's id, 16 hex digits |
//! | `k` | u64 | | the schedule index |
//! | `trip` | string or null | | the latched trip's reason |
//! | `trips` | u64 | | trips latched since the daemon started |
//! | `deadline_misses` | u64 | | deadlines missed since the daemon started (real time) |
//! | `plant_restarts`, `records_lost` | u64 | | as in `ctl status` |
//! | `recording` | bool | | trace rows are being recorded |
//! | `foxglove` | string or null | | the daemon's live view (`ws://HOST:PORT`) |
//! | `ctl` | string | | what the bridge serves of ctl: `mutual-tls`, `insecure-loopback`, `withheld`; `read-only` appended with `--read-only` |
//! | `updated_unix_s` | f64 | s | the bridge's wall clock when it published this |

use serde_json::{Value, json};

/// The fields of a status that make a publication at once (not at the next heartbeat).
const CHANGES: [&str; 6] = ["state", "phase", "period_s", "table_id", "trip", "trips"];

/// The latest status of one pair.
#[derive(Debug, Clone, PartialEq)]
pub struct PairStatus {
    fields: serde_json::Map<String, Value>,
}

impl PairStatus {
    /// From the daemon's `status` result when the bridge takes the pair up.
    pub fn from_status(host: &str, ctl: &str, status: &Value) -> Self {
        let take = |k: &str| status.get(k).cloned().unwrap_or(Value::Null);
        let counter = |k: &str| status["counters"].get(k).cloned().unwrap_or(json!(0));
        let mut fields = serde_json::Map::new();
        for (k, v) in [
            ("host", json!(host)),
            ("instance", take("instance")),
            ("model", take("model")),
            ("mode", take("mode")),
            ("state", take("state")),
            ("phase", take("phase")),
            ("period_s", take("period_s")),
            ("periods_s", take("periods_s")),
            ("table_id", take("table_id")),
            ("k", take("k")),
            ("trip", take("trip_reason")),
            ("trips", counter("trips")),
            ("deadline_misses", counter("deadline_misses")),
            ("plant_restarts", counter("plant_restarts")),
            ("records_lost", counter("records_lost")),
            ("recording", take("recording")),
            ("foxglove", take("foxglove")),
            ("ctl", json!(ctl)),
        ] {
            fields.insert(k.to_string(), v);
        }
        Self { fields }
    }

    /// A `/daemon` message's `data` of the live feed: true when a field that makes a
    /// publication at once changed.
    pub fn apply_daemon(&mut self, data: &Value) -> bool {
        let mut changed = false;
        for (from, to) in [
            ("state", "state"),
            ("phase", "phase"),
            ("period_s", "period_s"),
            ("table_id", "table_id"),
            ("k", "k"),
            ("trip", "trip"),
            ("trips", "trips"),
            ("missed_deadlines", "deadline_misses"),
            ("plant_restarts", "plant_restarts"),
            ("records_lost", "records_lost"),
            ("recording", "recording"),
        ] {
            let Some(v) = data.get(from) else { continue };
            // The feed's seconds are `ns * 1e-9` (as trace.csv's); the status's are `ns / 1e9`
            // (as `ctl status`'s): 0.06, not 0.060000000000000005.
            let rounded;
            let v = match v.as_f64() {
                Some(x) if to == "period_s" => {
                    rounded = json!((x * 1e9).round() / 1e9);
                    &rounded
                }
                _ => v,
            };
            if self.fields.get(to) != Some(v) {
                changed |= CHANGES.contains(&to);
                self.fields.insert(to.to_string(), v.clone());
            }
        }
        changed
    }

    pub fn get(&self, key: &str) -> &Value {
        self.fields.get(key).unwrap_or(&Value::Null)
    }

    /// The payload, stamped with the wall clock now.
    pub fn to_json(&self) -> String {
        let mut f = self.fields.clone();
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        f.insert("updated_unix_s".into(), json!(now));
        Value::Object(f).to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status() -> Value {
        json!({
            "instance": "a", "model": "xy-table", "mode": "realtime", "state": "disarmed",
            "phase": "disarmed", "period_s": 0.01, "periods_s": [0.01, 0.02], "table_id": "00000000000000aa",
            "k": 0, "trip_reason": null, "recording": true, "foxglove": null, "uptime_s": 1.0,
            "counters": {"ticks": 5, "deadline_misses": 2, "plant_restarts": 0, "records_lost": 0, "trips": 1}
        })
    }

    #[test]
    fn the_status_starts_from_the_reply_and_follows_the_feed() {
        let mut s = PairStatus::from_status("h", "insecure-loopback", &status());
        assert_eq!(s.get("host"), "h");
        assert_eq!(s.get("deadline_misses"), 2);
        assert_eq!(s.get("trips"), 1);
        assert_eq!(s.get("periods_s"), &json!([0.01, 0.02]));
        assert_eq!(s.get("ctl"), "insecure-loopback");
        // Only counters moved: the next heartbeat carries them.
        let d = json!({"tick": 9, "k": 3, "state": "disarmed", "phase": "disarmed", "period_s": 0.01,
                       "table_id": "00000000000000aa", "trip": null, "plant_restarts": 0, "trips": 1,
                       "missed_deadlines": 3, "records_lost": 0, "recording": true});
        assert!(!s.apply_daemon(&d));
        assert_eq!(s.get("deadline_misses"), 3);
        assert_eq!(s.get("k"), 3);
        // A swap is published at once.
        let mut d2 = d.clone();
        d2["period_s"] = json!(60_000_000.0 * 1e-9);
        assert!(s.apply_daemon(&d2));
        assert!(!s.apply_daemon(&d2));
        assert_eq!(s.get("period_s"), 0.06);
        let mut d3 = d2.clone();
        d3["state"] = json!("tripped");
        d3["trip"] = json!("stale samples");
        d3["trips"] = json!(2);
        assert!(s.apply_daemon(&d3));
        let v: Value = serde_json::from_str(&s.to_json()).unwrap();
        assert_eq!(v["state"], "tripped");
        assert_eq!(v["trips"], 2);
        assert!(v["updated_unix_s"].as_f64().unwrap() > 1.7e9);
    }
}
