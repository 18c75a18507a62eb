//! Whether the bridge may serve the control plane (`.../ctl`), decided from the Zenoh config it
//! runs with, before anything is declared.
//!
//! A Zenoh query carries no link information, so the decision is the config's: the bridge
//! serves `ctl` only when every session it can have is authenticated both ways, or the person
//! said `--allow-insecure` and nothing can reach it from off this host.
//!
//! - **Mutual TLS** ([`CtlPolicy::MutualTls`]): every listen and connect endpoint is `tls/`
//!   (without per-endpoint `#` overrides, which would replace the checked settings),
//!   `transport/link/tls/enable_mtls` is true, a root CA is set (it verifies the other side's
//!   certificate), the listen certificate and key are set where it listens and the connect
//!   certificate and key where it connects, multicast scouting is off and
//!   `transport/link/protocols` is `["tls"]` (no link of another kind, a peer learnt by gossip
//!   included). With `enable_mtls` the listener refuses, at the handshake, a peer without a
//!   certificate of that CA. A router the bridge connects to admits whom it admits.
//! - **Insecure on loopback** ([`CtlPolicy::InsecureLoopback`], `--allow-insecure`): every
//!   endpoint on a loopback address (127.0.0.0/8, `::1`, `localhost`), the listen endpoints
//!   given explicitly (Zenoh's default listens on every interface), and multicast and gossip
//!   scouting off (either could connect the bridge to a peer elsewhere), peer mode, and no
//!   connect endpoint (a router or peer it connects to, even on loopback, may admit others from
//!   anywhere). Anything else with `--allow-insecure` is an error that names it: the bridge
//!   does not start. Any local user can reach a loopback port: this mode is for a single-user
//!   host or a test, not for a shared machine.
//! - Otherwise **`ctl` is withheld** ([`CtlPolicy::Withheld`]): the bridge publishes, and its
//!   `ctl` answers every request with the refusal `ctl_not_served`, saying why.

use serde_json::Value;

/// What the bridge does with `.../ctl`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CtlPolicy {
    MutualTls,
    InsecureLoopback,
    /// Not served; the sentence says what the config lacks.
    Withheld(String),
}

impl CtlPolicy {
    pub fn serves(&self) -> bool {
        !matches!(self, CtlPolicy::Withheld(_))
    }

    /// For the log and the status: `mutual-tls`, `insecure-loopback`, `withheld`.
    pub fn name(&self) -> &'static str {
        match self {
            CtlPolicy::MutualTls => "mutual-tls",
            CtlPolicy::InsecureLoopback => "insecure-loopback",
            CtlPolicy::Withheld(_) => "withheld",
        }
    }
}

/// `--allow-insecure` with a config that lets someone off this host reach the bridge.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SecurityError {
    #[error(
        "--allow-insecure serves ctl without authentication, on loopback only: {what} {endpoint:?} is not a loopback address (use tcp/127.0.0.1:PORT, or TLS with client certificates instead of --allow-insecure)"
    )]
    NotLoopback {
        what: &'static str,
        endpoint: String,
    },
    #[error(
        "--allow-insecure serves ctl without authentication, on loopback only: the bridge may not connect out (connect endpoint {endpoint:?}: what it connects to may admit peers from elsewhere); let the clients connect to its loopback listen endpoint"
    )]
    Connects { endpoint: String },
    #[error(
        "--allow-insecure serves ctl without authentication, on loopback only: mode {mode:?} (only peer mode, listening on loopback)"
    )]
    NotPeer { mode: String },
    #[error(
        "--allow-insecure serves ctl without authentication, on loopback only: the Zenoh config gives no listen/endpoints, and Zenoh's default listens on every interface (set listen.endpoints to [\"tcp/127.0.0.1:PORT\"], or [] to only connect)"
    )]
    DefaultListen,
    #[error(
        "--allow-insecure serves ctl without authentication, on loopback only: {setting} must be false (it can connect the bridge to peers on other hosts)"
    )]
    Scouting { setting: &'static str },
}

/// A read-only view of a Zenoh config: the JSON value at a `/`-separated key, `Null` where
/// unset (`zenoh::Config::get_json`, parsed).
pub trait ConfigView {
    fn value(&self, key: &str) -> Value;
}

impl<F: Fn(&str) -> Value> ConfigView for F {
    fn value(&self, key: &str) -> Value {
        self(key)
    }
}

/// The endpoints of `listen/endpoints` or `connect/endpoints` for the config's mode: a list,
/// or one list per mode (`{router: [...], peer: [...], client: [...]}`); a connect entry may
/// be `{locators: [...]}`. `None` where the config gives none (Zenoh's default applies).
pub fn endpoints(cfg: &dyn ConfigView, key: &str) -> Option<Vec<String>> {
    let mode = cfg.value("mode").as_str().unwrap_or("peer").to_string();
    let v = match cfg.value(key) {
        Value::Object(m) => m.get(&mode).cloned().unwrap_or(Value::Null),
        v => v,
    };
    let list = v.as_array()?;
    let mut out = Vec::new();
    for e in list {
        match e {
            Value::String(s) => out.push(s.clone()),
            Value::Object(o) => o
                .get("locators")
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
                .filter_map(Value::as_str)
                .for_each(|s| out.push(s.to_string())),
            _ => {}
        }
    }
    Some(out)
}

/// Whether an endpoint (`tcp/127.0.0.1:7447`, `tls/[::1]:7447`, `tcp/localhost:7447#...`)
/// is on a loopback address.
pub fn is_loopback(endpoint: &str) -> bool {
    let Some((proto, rest)) = endpoint.split_once('/') else {
        return false;
    };
    let addr = rest.split(['#', '?']).next().unwrap_or("");
    if proto.starts_with("unixsock") {
        // A Unix socket is local by construction.
        return true;
    }
    let host = if let Some(v6) = addr.strip_prefix('[') {
        v6.split(']').next().unwrap_or("")
    } else {
        addr.rsplit_once(':').map_or(addr, |(h, _)| h)
    };
    if host.eq_ignore_ascii_case("localhost") {
        return true;
    }
    host.parse::<std::net::IpAddr>()
        .is_ok_and(|ip| ip.is_loopback())
}

/// Why the config is not mutual TLS (`Err`: a sentence), or `Ok`.
pub fn mutual_tls(cfg: &dyn ConfigView) -> Result<(), String> {
    let listen = endpoints(cfg, "listen/endpoints");
    let connect = endpoints(cfg, "connect/endpoints").unwrap_or_default();
    let Some(listen) = listen else {
        return Err(
            "the Zenoh config gives no listen/endpoints (Zenoh's default is plain TCP on every interface)"
                .into(),
        );
    };
    if listen.is_empty() && connect.is_empty() {
        return Err("the Zenoh config has no endpoints".into());
    }
    for e in listen.iter().chain(&connect) {
        if !e.starts_with("tls/") {
            return Err(format!("endpoint {e:?} is not TLS (tls/HOST:PORT)"));
        }
        if e.contains('#') {
            return Err(format!(
                "endpoint {e:?} overrides the TLS settings after '#' (give them in transport.link.tls)"
            ));
        }
    }
    let tls = |k: &str| cfg.value(&format!("transport/link/tls/{k}"));
    let set = |k: &str| !tls(k).is_null() || !tls(&format!("{k}_base64")).is_null();
    if tls("enable_mtls") != Value::Bool(true) {
        return Err(
            "transport.link.tls.enable_mtls is not true (without it a peer needs no certificate)"
                .into(),
        );
    }
    if !set("root_ca_certificate") {
        return Err("transport.link.tls.root_ca_certificate is not set".into());
    }
    let pair_set = |cert: &str, key: &str| set(cert) && set(key);
    if !listen.is_empty() && !pair_set("listen_certificate", "listen_private_key") {
        return Err(
            "transport.link.tls.listen_certificate or listen_private_key is not set".into(),
        );
    }
    if !connect.is_empty() && !pair_set("connect_certificate", "connect_private_key") {
        return Err(
            "transport.link.tls.connect_certificate or connect_private_key is not set".into(),
        );
    }
    if cfg.value("scouting/multicast/enabled") != Value::Bool(false) {
        return Err("scouting.multicast.enabled is not false".into());
    }
    // Only TLS links at all: else a peer learnt by gossip could be dialled over plain TCP.
    if cfg.value("transport/link/protocols") != serde_json::json!(["tls"]) {
        return Err(
            "transport.link.protocols is not [\"tls\"] (without it a peer learnt by gossip is dialled over plain TCP)"
                .into(),
        );
    }
    Ok(())
}

/// What the bridge does with `ctl` under this config (module docs).
pub fn ctl_policy(cfg: &dyn ConfigView, allow_insecure: bool) -> Result<CtlPolicy, SecurityError> {
    let why = match mutual_tls(cfg) {
        Ok(()) => return Ok(CtlPolicy::MutualTls),
        Err(why) => why,
    };
    if !allow_insecure {
        return Ok(CtlPolicy::Withheld(format!(
            "ctl is served only over TLS with client certificates, or with --allow-insecure on loopback endpoints: {why}"
        )));
    }
    let mode = cfg.value("mode");
    if !(mode.is_null() || mode == "peer") {
        return Err(SecurityError::NotPeer {
            mode: mode.as_str().unwrap_or("?").to_string(),
        });
    }
    let listen = endpoints(cfg, "listen/endpoints").ok_or(SecurityError::DefaultListen)?;
    for e in &listen {
        if !is_loopback(e) {
            return Err(SecurityError::NotLoopback {
                what: "listen endpoint",
                endpoint: e.clone(),
            });
        }
    }
    // Not even to loopback: a router or peer there may admit others from anywhere, and their
    // queries would reach ctl through it.
    if let Some(e) = endpoints(cfg, "connect/endpoints")
        .unwrap_or_default()
        .into_iter()
        .next()
    {
        return Err(SecurityError::Connects { endpoint: e });
    }
    for setting in ["scouting/multicast/enabled", "scouting/gossip/enabled"] {
        if cfg.value(setting) != Value::Bool(false) {
            return Err(SecurityError::Scouting {
                setting: if setting.contains("multicast") {
                    "scouting.multicast.enabled"
                } else {
                    "scouting.gossip.enabled"
                },
            });
        }
    }
    Ok(CtlPolicy::InsecureLoopback)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A config as nested JSON, read at `/`-separated keys.
    fn view(cfg: Value) -> impl Fn(&str) -> Value {
        move |key: &str| {
            let mut v = &cfg;
            for part in key.split('/') {
                v = match v.get(part) {
                    Some(x) => x,
                    None => return Value::Null,
                };
            }
            v.clone()
        }
    }

    fn mtls() -> Value {
        json!({
            "mode": "peer",
            "listen": {"endpoints": ["tls/127.0.0.1:7447"]},
            "connect": {"endpoints": ["tls/10.0.0.2:7447"]},
            "scouting": {"multicast": {"enabled": false}},
            "transport": {"link": {"protocols": ["tls"], "tls": {
                "enable_mtls": true,
                "root_ca_certificate": "/etc/ca.pem",
                "listen_certificate": "/etc/n.pem", "listen_private_key": "/etc/n.key",
                "connect_certificate": "/etc/n.pem", "connect_private_key": "/etc/n.key"
            }}}
        })
    }

    fn loopback() -> Value {
        json!({
            "mode": "peer",
            "listen": {"endpoints": ["tcp/127.0.0.1:7447", "tcp/[::1]:7448", "tcp/localhost:7449"]},
            "connect": {"endpoints": []},
            "scouting": {"multicast": {"enabled": false}, "gossip": {"enabled": false}}
        })
    }

    #[test]
    fn mutual_tls_serves_ctl_whatever_the_addresses() {
        assert_eq!(
            ctl_policy(&view(mtls()), false).unwrap(),
            CtlPolicy::MutualTls
        );
        assert_eq!(
            ctl_policy(&view(mtls()), true).unwrap(),
            CtlPolicy::MutualTls
        );
    }

    #[test]
    fn each_missing_piece_of_mutual_tls_withholds_ctl_naming_it() {
        type Change = Box<dyn Fn(&mut Value)>;
        let cases: [(&str, Change); 8] = [
            (
                "protocols",
                Box::new(|c| {
                    c["transport"]["link"]
                        .as_object_mut()
                        .unwrap()
                        .remove("protocols");
                }),
            ),
            (
                "enable_mtls",
                Box::new(|c| c["transport"]["link"]["tls"]["enable_mtls"] = json!(false)),
            ),
            (
                "root_ca_certificate",
                Box::new(|c| {
                    c["transport"]["link"]["tls"]
                        .as_object_mut()
                        .unwrap()
                        .remove("root_ca_certificate");
                }),
            ),
            (
                "connect_certificate",
                Box::new(|c| {
                    c["transport"]["link"]["tls"]
                        .as_object_mut()
                        .unwrap()
                        .remove("connect_private_key");
                }),
            ),
            (
                "is not TLS",
                Box::new(|c| c["connect"]["endpoints"] = json!(["tcp/10.0.0.2:7447"])),
            ),
            (
                "overrides",
                Box::new(|c| {
                    c["listen"]["endpoints"] = json!(["tls/127.0.0.1:7447#enable_mtls=false"])
                }),
            ),
            (
                "no listen/endpoints",
                Box::new(|c| {
                    c.as_object_mut().unwrap().remove("listen");
                }),
            ),
            (
                "multicast",
                Box::new(|c| c["scouting"]["multicast"]["enabled"] = json!(true)),
            ),
        ];
        for (what, change) in cases {
            let mut c = mtls();
            change(&mut c);
            match ctl_policy(&view(c), false).unwrap() {
                CtlPolicy::Withheld(why) => assert!(why.contains(what), "{what}: {why}"),
                other => panic!("{what}: {other:?}"),
            }
        }
        // The base64 form of a certificate counts as set.
        let mut c = mtls();
        let tls = c["transport"]["link"]["tls"].as_object_mut().unwrap();
        tls.remove("root_ca_certificate");
        tls.insert("root_ca_certificate_base64".into(), json!("LS0t"));
        assert_eq!(ctl_policy(&view(c), false).unwrap(), CtlPolicy::MutualTls);
    }

    #[test]
    fn insecure_is_for_loopback_only_and_says_what_is_not() {
        assert_eq!(
            ctl_policy(&view(loopback()), true).unwrap(),
            CtlPolicy::InsecureLoopback
        );
        // Without --allow-insecure the same config publishes only.
        assert!(matches!(
            ctl_policy(&view(loopback()), false).unwrap(),
            CtlPolicy::Withheld(_)
        ));
        let mut c = loopback();
        c["listen"]["endpoints"] = json!(["tcp/0.0.0.0:7447"]);
        assert_eq!(
            ctl_policy(&view(c), true),
            Err(SecurityError::NotLoopback {
                what: "listen endpoint",
                endpoint: "tcp/0.0.0.0:7447".into()
            })
        );
        // No connect endpoint at all, loopback included (a router there admits others).
        for e in ["tcp/192.168.1.5:7447", "tcp/127.0.0.1:7447"] {
            let mut c = loopback();
            c["connect"]["endpoints"] = json!([e]);
            assert_eq!(
                ctl_policy(&view(c), true),
                Err(SecurityError::Connects {
                    endpoint: e.to_string()
                })
            );
        }
        let mut c = loopback();
        c["mode"] = json!("client");
        assert!(matches!(
            ctl_policy(&view(c), true),
            Err(SecurityError::NotPeer { .. })
        ));
        let mut c = loopback();
        c.as_object_mut().unwrap().remove("listen");
        assert_eq!(
            ctl_policy(&view(c), true),
            Err(SecurityError::DefaultListen)
        );
        let mut c = loopback();
        c["scouting"]["gossip"]["enabled"] = json!(true);
        assert_eq!(
            ctl_policy(&view(c), true),
            Err(SecurityError::Scouting {
                setting: "scouting.gossip.enabled"
            })
        );
        let mut c = loopback();
        c["scouting"]["multicast"] = json!({});
        assert!(matches!(
            ctl_policy(&view(c), true),
            Err(SecurityError::Scouting { .. })
        ));
    }

    #[test]
    fn endpoints_per_mode_and_loopback_addresses() {
        let c = json!({"mode": "client", "connect": {"endpoints": {"client": ["tcp/127.0.0.1:1"], "peer": ["tcp/10.0.0.1:1"]}}});
        assert_eq!(
            endpoints(&view(c), "connect/endpoints"),
            Some(vec!["tcp/127.0.0.1:1".to_string()])
        );
        let c = json!({"connect": {"endpoints": [{"locators": ["tcp/127.0.0.1:2"]}]}});
        assert_eq!(
            endpoints(&view(c), "connect/endpoints"),
            Some(vec!["tcp/127.0.0.1:2".to_string()])
        );
        assert_eq!(endpoints(&view(json!({})), "listen/endpoints"), None);
        for (e, want) in [
            ("tcp/127.0.0.1:7447", true),
            ("tcp/127.3.2.1:7447", true),
            ("tcp/[::1]:7447", true),
            ("tls/localhost:7447", true),
            ("tcp/localhost:7447#iface=lo", true),
            ("unixsock-stream//tmp/z.sock", true),
            ("tcp/0.0.0.0:7447", false),
            ("tcp/[::]:0", false),
            ("tcp/10.1.2.3:7447", false),
            ("tcp/lab-host:7447", false),
            ("nonsense", false),
        ] {
            assert_eq!(is_loopback(e), want, "{e}");
        }
    }
}
