//! The reply of `controller ctl` and `robotctl-bridge ctl` for a person: the plane's JSON
//! result as aligned `name  value unit` lines, the latency percentiles as a table in µs
//! (`--json` prints the reply itself).
//!
//! The rendering is generic over the result, so a field a later request adds shows without a
//! change here: scalars first (alphabetical, as the reply has them), then the nested objects
//! as sections. A key's unit suffix becomes the value's unit: `period_s 0.01` reads
//! `period  10 ms`, `live_rate_hz 50` reads `live rate  50 Hz`; an object of percentile objects
//! (`telemetry_us`, `stats.percentiles_us`) is one table, a row per figure.

use serde_json::{Map, Value};
use std::fmt::Write as _;

/// A whole reply line's value for a person (`ctl` without `--json`): `Ok` with the rendered
/// result, or `Err` with the refusal as one sentence (`set-period refused (code): message`).
pub fn reply_for_person(request: &str, reply: &Value) -> Result<String, String> {
    if reply["ok"] == true {
        Ok(render(request, &reply["result"]).trim_end().to_string())
    } else {
        Err(format!(
            "{request} refused ({}): {}",
            reply["error"]["code"].as_str().unwrap_or("?"),
            reply["error"]["message"].as_str().unwrap_or("?")
        ))
    }
}

/// The reply's `result` to `request`, for a person.
pub fn render(request: &str, result: &Value) -> String {
    let mut s = String::new();
    match result {
        Value::Object(map) if !map.is_empty() => section(&mut s, map, 0),
        Value::Object(_) | Value::Null => {
            let _ = writeln!(s, "{request}: done");
        }
        other => {
            let _ = writeln!(s, "{}", scalar("", other));
        }
    }
    s
}

/// The unit a key's suffix names, and the key without it.
fn split_unit(key: &str) -> (&str, Unit) {
    for (suffix, unit) in [
        ("_per_s", Unit::PerSecond),
        ("_s", Unit::Seconds),
        ("_ns", Unit::Nanoseconds),
        ("_us", Unit::Micro),
        ("_hz", Unit::Hertz),
    ] {
        if let Some(stem) = key.strip_suffix(suffix)
            && !stem.is_empty()
        {
            return (stem, unit);
        }
    }
    (key, Unit::None)
}

#[derive(Clone, Copy)]
enum Unit {
    None,
    Seconds,
    Nanoseconds,
    Micro,
    Hertz,
    PerSecond,
}

/// A duration in seconds the way a person reads it: `10 ms`, `250 µs`, `1.5 s`.
pub fn duration_text(seconds: f64) -> String {
    let a = seconds.abs();
    let (v, unit) = if a == 0.0 {
        return "0 s".to_string();
    } else if a < 1e-6 {
        (seconds * 1e9, "ns")
    } else if a < 1e-3 {
        (seconds * 1e6, "µs")
    } else if a < 1.0 {
        (seconds * 1e3, "ms")
    } else {
        (seconds, "s")
    };
    format!("{} {unit}", trim_number(v))
}

/// `v` with at most 3 decimals, trailing zeros dropped: `10`, `2.5`, `0.125`, `-0` as `0`.
fn trim_number(v: f64) -> String {
    let t = format!("{v:.3}");
    let t = t.trim_end_matches('0').trim_end_matches('.');
    if t == "-0" {
        "0".to_string()
    } else {
        t.to_string()
    }
}

/// `v` to 4 significant digits, trailing zeros dropped (`0.01692`, `1.019`, `2000`); a ratio
/// far below 1 keeps its digits instead of reading `0`.
fn significant(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return trim_number(v);
    }
    let magnitude = v.abs().log10().floor() as i32;
    if !(-6..15).contains(&magnitude) {
        return format!("{v:.3e}");
    }
    let decimals = (3 - magnitude).max(0) as usize;
    let t = format!("{v:.decimals$}");
    if t.contains('.') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    }
}

/// Arrays longer than this are counted, not listed (`stats buckets`: `ctl --json` has them).
const MAX_LISTED: usize = 16;

fn number(v: &Value, unit: Unit) -> String {
    let Some(x) = v.as_f64() else {
        return scalar("", v);
    };
    match unit {
        Unit::Seconds => duration_text(x),
        Unit::Nanoseconds => duration_text(x * 1e-9),
        Unit::Micro => format!("{} µs", trim_number(x)),
        Unit::Hertz => format!("{} Hz", trim_number(x)),
        Unit::PerSecond => format!("{} /s", trim_number(x)),
        Unit::None if v.is_u64() || v.is_i64() => v.to_string(),
        Unit::None => significant(x),
    }
}

fn scalar(key: &str, v: &Value) -> String {
    let (_, unit) = split_unit(key);
    match v {
        Value::Null => "-".to_string(),
        Value::Bool(b) => if *b { "yes" } else { "no" }.to_string(),
        Value::String(s) => s.clone(),
        Value::Number(_) => number(v, unit),
        Value::Array(items) => {
            if items.is_empty() {
                return "-".to_string();
            }
            if items.len() > MAX_LISTED {
                return format!("{} entries (ctl --json lists them)", items.len());
            }
            items
                .iter()
                .map(|i| match i {
                    Value::Number(_) => number(i, unit),
                    Value::Array(_) => format!("[{}]", scalar("", i)),
                    other => scalar("", other),
                })
                .collect::<Vec<_>>()
                .join(", ")
        }
        Value::Object(_) => v.to_string(),
    }
}

/// The label of a key: its unit suffix dropped, `_` as a space.
fn label(key: &str) -> String {
    split_unit(key).0.replace('_', " ")
}

/// Whether every entry of `map` is a percentile object (`p50`, `max`, `count`) or `null` (a
/// figure without samples), and one at least is an object.
fn is_percentile_table(map: &Map<String, Value>) -> bool {
    let percentiles = |v: &Value| {
        v.as_object()
            .is_some_and(|o| o.contains_key("p50") && o.contains_key("max"))
    };
    map.values().any(percentiles) && map.values().all(|v| v.is_null() || percentiles(v))
}

const PERCENTILES: [&str; 6] = ["p50", "p90", "p99", "p999", "max", "count"];

fn percentile_table(s: &mut String, map: &Map<String, Value>, indent: usize, unit: &str) {
    let pad = " ".repeat(indent);
    let width = map.keys().map(|k| label(k).len()).max().unwrap_or(0).max(6);
    let _ = write!(s, "{pad}{:<width$}", format!("({unit})"));
    for p in PERCENTILES {
        let _ = write!(s, " {p:>9}");
    }
    s.push('\n');
    for (name, row) in map {
        let _ = write!(s, "{pad}{:<width$}", label(name));
        for p in PERCENTILES {
            let cell = match row.get(p) {
                Some(v) if p == "count" => v.to_string(),
                Some(v) => v.as_f64().map_or("-".to_string(), |x| format!("{x:.1}")),
                None => "-".to_string(),
            };
            let _ = write!(s, " {cell:>9}");
        }
        s.push('\n');
    }
}

fn section(s: &mut String, map: &Map<String, Value>, indent: usize) {
    let pad = " ".repeat(indent);
    let is_table = |v: &Value| v.as_object().is_some_and(is_percentile_table);
    let is_section = |v: &Value| v.as_object().is_some_and(|o| !o.is_empty());
    let scalars: Vec<(&String, &Value)> = map.iter().filter(|(_, v)| !is_section(v)).collect();
    let width = scalars
        .iter()
        .map(|(k, _)| label(k).len())
        .max()
        .unwrap_or(0);
    for (k, v) in &scalars {
        let _ = writeln!(s, "{pad}{:<width$}  {}", label(k), scalar(k, v));
    }
    // Sections after the scalars, the plain ones first, the tables last.
    let sections = map
        .iter()
        .filter(|(_, v)| is_section(v) && !is_table(v))
        .chain(map.iter().filter(|(_, v)| is_table(v)));
    for (k, v) in sections {
        let Some(inner) = v.as_object() else {
            continue;
        };
        let _ = writeln!(s, "{pad}{}:", label(k));
        if is_percentile_table(inner) {
            let unit = match split_unit(k).1 {
                Unit::Nanoseconds => "ns",
                _ => "µs",
            };
            percentile_table(s, inner, indent + 2, unit);
        } else {
            section(s, inner, indent + 2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_reply_is_its_rendered_result_or_its_refusal_as_a_sentence() {
        let ok = serde_json::json!({"id": 1, "ok": true, "result": {"period_s": 0.06}});
        assert_eq!(
            reply_for_person("status", &ok).unwrap(),
            render("status", &ok["result"]).trim_end()
        );
        let refused = serde_json::json!({"id": 1, "ok": false, "error": {"code": "read_only", "message": "status and stats only"}});
        assert_eq!(
            reply_for_person("arm", &refused).unwrap_err(),
            "arm refused (read_only): status and stats only"
        );
    }

    #[test]
    fn durations_read_in_the_unit_a_person_uses() {
        assert_eq!(duration_text(0.01), "10 ms");
        assert_eq!(duration_text(0.001), "1 ms");
        assert_eq!(duration_text(0.00025), "250 µs");
        assert_eq!(duration_text(2.980260104), "2.98 s");
        assert_eq!(duration_text(1.0625), "1.062 s");
        assert_eq!(duration_text(0.0), "0 s");
        assert_eq!(duration_text(5e-8), "50 ns");
        assert_eq!(trim_number(-0.0), "0");
    }

    #[test]
    fn a_status_reads_as_names_values_and_units_with_the_latencies_as_one_table() {
        let status = json!({
            "counters": {"deadline_misses": 0, "ticks": 297, "wake_latency_max_us": 142.01},
            "foxglove": null,
            "k": 0,
            "live_rate_hz": 50.0,
            "period_s": 0.01,
            "periods_s": [0.01, 0.001],
            "phase": "disarmed",
            "recording": true,
            "telemetry_us": {
                "command_latency": {"count": 279, "max": 131.967, "p50": 83.583, "p90": 96.575, "p99": 111.679, "p999": 131.967},
                "period_error": null,
                "round_trip": {"count": 279, "max": 266.751, "p50": 169.215, "p90": 193.151, "p99": 248.447, "p999": 266.751}
            },
            "trajectory_time_s": null
        });
        let text = render("status", &status);
        let lines: Vec<&str> = text.lines().collect();
        // Scalars first, aligned, with their units; no JSON punctuation.
        assert_eq!(lines[0], "foxglove         -");
        assert_eq!(lines[1], "k                0");
        assert_eq!(lines[2], "live rate        50 Hz");
        assert_eq!(lines[3], "period           10 ms");
        assert_eq!(lines[4], "periods          10 ms, 1 ms");
        assert_eq!(lines[5], "phase            disarmed");
        assert_eq!(lines[6], "recording        yes");
        assert_eq!(lines[7], "trajectory time  -");
        assert_eq!(lines[8], "counters:");
        assert_eq!(lines[9], "  deadline misses   0");
        assert_eq!(lines[10], "  ticks             297");
        assert_eq!(lines[11], "  wake latency max  142.01 µs");
        assert_eq!(lines[12], "telemetry:");
        assert_eq!(
            lines[13].split_whitespace().collect::<Vec<_>>(),
            ["(µs)", "p50", "p90", "p99", "p999", "max", "count"]
        );
        assert_eq!(
            lines[14].split_whitespace().collect::<Vec<_>>(),
            [
                "command", "latency", "83.6", "96.6", "111.7", "132.0", "132.0", "279"
            ]
        );
        // A figure without samples (lock-step has no wake-up): its row, empty.
        assert_eq!(
            lines[15].split_whitespace().collect::<Vec<_>>(),
            ["period", "error", "-", "-", "-", "-", "-", "-"]
        );
        assert_eq!(
            lines[16].split_whitespace().collect::<Vec<_>>(),
            [
                "round", "trip", "169.2", "193.2", "248.4", "266.8", "266.8", "279"
            ]
        );
        assert_eq!(lines.len(), 17);
        assert!(!text.contains('{') && !text.contains('"'), "{text}");
    }

    #[test]
    fn a_reply_without_fields_says_it_was_done() {
        assert_eq!(render("arm", &json!({})), "arm: done\n");
        assert_eq!(
            render("stop", &json!({"stopping": true})),
            "stopping  yes\n"
        );
        assert_eq!(
            render("record", &json!({"recording": false})),
            "recording  no\n"
        );
        // Ratios keep their digits; long lists are counted; pairs stay pairs.
        assert_eq!(significant(0.0169215), "0.01692");
        assert_eq!(significant(1.0190847), "1.019");
        assert_eq!(significant(0.0004), "0.0004");
        assert_eq!(significant(2.5e-9), "2.500e-9");
        assert_eq!(significant(12345.678), "12346");
        let buckets: Vec<Value> = (0..100).map(|i| json!([i * 1000, 1])).collect();
        assert_eq!(
            render("stats", &json!({ "buckets": buckets })),
            "buckets  100 entries (ctl --json lists them)\n"
        );
        assert_eq!(
            render("stats", &json!({ "pairs": [[1, 2], [3, 4]] })),
            "pairs  [1, 2], [3, 4]\n"
        );
        // A rate per second is no duration.
        assert_eq!(
            render("status", &json!({"rate_per_s": 2000, "uptime_s": 2.5})),
            "rate    2000 /s\nuptime  2.5 s\n"
        );
    }
}
