//! The command line of `robotctl-bridge`: `serve`, `ctl`, `fleet`.

use crate::client;
use crate::keys::{self, PairName};
use crate::security;
use crate::serve::{self, ServeOptions};
use anyhow::Context as _;
use clap::{Parser, Subcommand};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "robotctl-bridge",
    version,
    about = "The pairs of a host on a Zenoh network: status, telemetry, events and the control plane, for fleets and remote operators."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Publish every pair of this host and user on Zenoh and serve their control planes
    /// (robotctl/<host>/<instance>/{status,telemetry,events,ctl}); pairs that start later are
    /// taken up, pairs that stop are withdrawn.
    Serve {
        /// The Zenoh config (JSON5). Without one: Zenoh's defaults (peer mode, multicast
        /// scouting, listening on every interface), and ctl withheld.
        #[arg(long, value_name = "FILE")]
        zenoh_config: Option<PathBuf>,
        /// Serve only the instances whose names match this glob (`*`, `?`).
        #[arg(long, value_name = "PATTERN", default_value = "*")]
        instances: String,
        /// Publish, and answer only `status` and `stats` on ctl.
        #[arg(long)]
        read_only: bool,
        /// Serve ctl without TLS client certificates: allowed only when every endpoint of the
        /// Zenoh config is on loopback and scouting is off.
        #[arg(long)]
        allow_insecure: bool,
        /// The host's name in the keys (default: this machine's host name).
        #[arg(long, value_name = "NAME")]
        host: Option<String>,
        /// Telemetry messages per topic per second, at most, 0.01 to 1000 (the daemon decimates
        /// its feed to it; its own --live-rate bounds it).
        #[arg(long, value_name = "HZ", default_value_t = serve::DEFAULT_TELEMETRY_RATE_HZ)]
        telemetry_rate: f64,
    },
    /// Send one request to a pair on the network through its host's bridge and print the reply
    /// (as `controller ctl` does).
    Ctl {
        #[arg(long, value_name = "FILE")]
        zenoh_config: Option<PathBuf>,
        /// Print the reply as one JSON line (default: a table for a person).
        #[arg(long)]
        json: bool,
        /// How long to wait for the bridge and the daemon.
        #[arg(long, value_name = "DURATION", default_value = "5s")]
        timeout: humantime::Duration,
        /// The pair: HOST/INSTANCE, as `fleet` lists it.
        pair: String,
        /// status, stats [buckets], set-period PERIOD, arm, disarm, start, hold, stop, record start|stop.
        request: String,
        /// The request's argument.
        #[arg(allow_hyphen_values = true)]
        arg: Option<String>,
    },
    /// Print what the bridges publish (status, telemetry, events) as JSON lines,
    /// `{"key", "kind", "payload"}`, until interrupted.
    Watch {
        #[arg(long, value_name = "FILE")]
        zenoh_config: Option<PathBuf>,
        /// The key expression (default: every pair's every publication).
        #[arg(default_value = "robotctl/**")]
        key: String,
        /// Print nothing but, at the end, the messages counted per key, as one JSON line.
        #[arg(long)]
        count_only: bool,
    },
    /// A benchmark: `status` round trips through the bridge and, in the same run, straight to
    /// the daemon's socket (the reference), as JSON percentiles in µs.
    #[command(hide = true)]
    Latency {
        #[arg(long, value_name = "FILE")]
        zenoh_config: Option<PathBuf>,
        /// Round trips of each kind.
        #[arg(long, default_value_t = 500)]
        count: usize,
        /// The pair: HOST/INSTANCE (its socket must be on this host, for the reference).
        pair: String,
    },
    /// List every pair on the network with its state, period, deadline misses and trips: a
    /// live table on a terminal, once otherwise (`--json`: once, as JSON).
    Fleet {
        #[arg(long, value_name = "FILE")]
        zenoh_config: Option<PathBuf>,
        /// Print the list once as one JSON line.
        #[arg(long)]
        json: bool,
        /// How long to wait for the first bridge and for the answers.
        #[arg(long, value_name = "DURATION", default_value = "3s")]
        timeout: humantime::Duration,
    },
}

/// The Zenoh config of a command: the file, or Zenoh's defaults.
pub fn zenoh_config(path: Option<&Path>) -> anyhow::Result<zenoh::Config> {
    match path {
        None => Ok(zenoh::Config::default()),
        Some(p) => zenoh::Config::from_file(p)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("the Zenoh config {}", p.display())),
    }
}

/// A config value as JSON (`Null` where unset).
fn config_value(cfg: &zenoh::Config, key: &str) -> serde_json::Value {
    cfg.get_json(key)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or(serde_json::Value::Null)
}

async fn open(cfg: zenoh::Config) -> anyhow::Result<zenoh::Session> {
    zenoh::open(cfg)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("opening the Zenoh session")
}

/// Resolves at SIGINT or SIGTERM.
async fn signalled() {
    use tokio::signal::unix::{SignalKind, signal};
    let (Ok(mut int), Ok(mut term)) = (
        signal(SignalKind::interrupt()),
        signal(SignalKind::terminate()),
    ) else {
        return std::future::pending().await;
    };
    tokio::select! {
        _ = int.recv() => {}
        _ = term.recv() => {}
    }
}

fn out(text: &str) -> anyhow::Result<()> {
    let mut o = std::io::stdout().lock();
    match o.write_all(text.as_bytes()).and_then(|()| o.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r.context("writing to stdout"),
    }
}

pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    // Zenoh runs on a multi-thread runtime only.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    rt.block_on(run_async(cli))
}

async fn run_async(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Serve {
            zenoh_config: path,
            instances,
            read_only,
            allow_insecure,
            host,
            telemetry_rate,
        } => {
            if !(0.01..=1000.0).contains(&telemetry_rate) {
                anyhow::bail!(
                    "--telemetry-rate {telemetry_rate}: give messages per topic per second, from 0.01 to 1000 (the daemon's subscribe takes that range)"
                );
            }
            let host = match host {
                Some(h) => keys::host_chunk(&h)?,
                None => keys::this_host()?,
            };
            let cfg = zenoh_config(path.as_deref())?;
            let view = |k: &str| config_value(&cfg, k);
            let policy =
                security::ctl_policy(&view, allow_insecure).with_context(|| match &path {
                    Some(p) => format!("the Zenoh config {}", p.display()),
                    None => "Zenoh's default config (no --zenoh-config)".to_string(),
                })?;
            let opts = ServeOptions {
                host,
                instances,
                read_only,
                telemetry_rate_hz: telemetry_rate,
                policy,
                socket_dir: plane::socket_dir(),
            };
            let session = open(cfg).await?;
            serve::serve(session.clone(), opts, signalled())
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))
                .context("the bridge failed")?;
            let _ = session.close().await;
            Ok(ExitCode::SUCCESS)
        }
        Command::Ctl {
            zenoh_config: path,
            json,
            timeout,
            pair,
            request,
            arg,
        } => {
            let pair = PairName::parse(&pair)?;
            // The arguments are checked before the network is touched.
            plane::request_line(1, &request, arg.as_deref())?;
            let session = open(zenoh_config(path.as_deref())?).await?;
            let v = client::ctl(&session, &pair, &request, arg.as_deref(), *timeout).await?;
            let _ = session.close().await;
            let ok = v["ok"] == true;
            if json {
                out(&format!("{v}\n"))?;
            } else {
                match plane::text::reply_for_person(&request, &v) {
                    Ok(text) => out(&format!("{text}\n"))?,
                    Err(refused) => eprintln!("{refused}"),
                }
            }
            Ok(if ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Watch {
            zenoh_config: path,
            key,
            count_only,
        } => {
            let session = open(zenoh_config(path.as_deref())?).await?;
            let counts = client::watch(&session, &key, !count_only, signalled()).await?;
            if count_only {
                out(&format!("{}\n", serde_json::json!(counts)))?;
            }
            let _ = session.close().await;
            Ok(ExitCode::SUCCESS)
        }
        Command::Latency {
            zenoh_config: path,
            count,
            pair,
        } => {
            let pair = PairName::parse(&pair)?;
            let session = open(zenoh_config(path.as_deref())?).await?;
            let report = client::status_latency(&session, &pair, count).await?;
            out(&format!("{report}\n"))?;
            let _ = session.close().await;
            Ok(ExitCode::SUCCESS)
        }
        Command::Fleet {
            zenoh_config: path,
            json,
            timeout,
        } => {
            let session = open(zenoh_config(path.as_deref())?).await?;
            let live = !json && std::io::IsTerminal::is_terminal(&std::io::stdout());
            if live {
                client::fleet_live(
                    &session,
                    *timeout,
                    |t| {
                        // Clear the screen and draw the table at the top.
                        let _ = out(&format!("\x1b[2J\x1b[H{}", client::fleet_table(t)));
                    },
                    signalled(),
                )
                .await?;
            } else {
                let table = client::fleet_once(&session, *timeout).await?;
                if table.is_none() {
                    eprintln!(
                        "robotctl-bridge: no bridge answered within {}: the fleet is empty (is a bridge running, and does --zenoh-config reach it?)",
                        humantime::format_duration(*timeout)
                    );
                }
                let table = table.unwrap_or_default();
                if json {
                    out(&format!("{}\n", client::fleet_json(&table)))?;
                } else {
                    out(&client::fleet_table(&table))?;
                }
            }
            let _ = session.close().await;
            Ok(ExitCode::SUCCESS)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_file_that_is_wrong_is_named() {
        let dir = std::env::temp_dir().join(format!("bridge-cli-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.json5");
        std::fs::write(&bad, "{ mode: \"peer\", no_such_key: 1 }").unwrap();
        let e = zenoh_config(Some(&bad)).unwrap_err();
        assert!(format!("{e:#}").contains("bad.json5"), "{e:#}");
        let ok = dir.join("ok.json5");
        std::fs::write(
            &ok,
            "{ mode: \"peer\", listen: { endpoints: [\"tcp/127.0.0.1:0\"] }, scouting: { multicast: { enabled: false }, gossip: { enabled: false } } }",
        )
        .unwrap();
        let cfg = zenoh_config(Some(&ok)).unwrap();
        let view = |k: &str| config_value(&cfg, k);
        assert_eq!(
            security::ctl_policy(&view, true).unwrap(),
            security::CtlPolicy::InsecureLoopback
        );
        assert!(matches!(
            security::ctl_policy(&view, false).unwrap(),
            security::CtlPolicy::Withheld(_)
        ));
        // Zenoh's default config listens everywhere: --allow-insecure refuses it.
        let d = zenoh::Config::default();
        let view = |k: &str| config_value(&d, k);
        assert!(security::ctl_policy(&view, true).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
