//! `robotctl-bridge`: the pairs of a host on a Zenoh network (the commands are in
//! `bridge::cli`).

use clap::Parser;
use std::process::ExitCode;

/// Without `RUST_LOG`: the bridge's INFO, Zenoh's WARN, but not the routing's warning that
/// gossip is off at every session's start (gossip off is what `--allow-insecure` asks for).
const DEFAULT_LOG: &str = "info,zenoh=warn,zenoh::net::routing::hat::peer=error";

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG)),
        )
        .with_writer(std::io::stderr)
        // Colours for a person at a terminal; none into a file or a pipe.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    match bridge::cli::run(bridge::cli::Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("robotctl-bridge: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
