//! `plant-sim`: the plant process of a robotctl pair.

use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

#[derive(Parser)]
#[command(
    name = "plant-sim",
    version,
    about = "Plant simulator of a robotctl controller+plant pair"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the plant process on the bus until SIGINT or SIGTERM.
    Run {
        /// Pair config (TOML); the plant reads its `[plant]` section.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        config: PathBuf,
        /// Instance name: services are `robotctl/<instance>/...`.
        #[arg(
            long,
            value_name = "NAME",
            default_value = "default",
            allow_hyphen_values = true
        )]
        instance: String,
        /// Print the plant's statistics as one JSON object on stdout when it stops.
        #[arg(long)]
        json: bool,
        /// Also write the statistics as JSON to this file when the plant stops.
        #[arg(long, value_name = "PATH", allow_hyphen_values = true)]
        out: Option<PathBuf>,
    },
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("plant-sim: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run {
            config,
            instance,
            json,
            out,
        } => {
            let cfg = plant_sim::config::load_plant(&config)?;
            plant_sim::bus::check_instance(&instance)?;
            let stop = Arc::new(AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
                signal_hook::flag::register(sig, Arc::clone(&stop))
                    .context("cannot install the signal handler")?;
            }
            tracing::info!(config = %config.display(), instance, model = cfg.preset.name(), "plant starting");
            let stats = plant_sim::process::run(&cfg, &instance, &stop)
                .with_context(|| format!("plant of instance {instance:?} failed"))?;
            tracing::info!(?stats, "plant stopped");
            let text = serde_json::to_string(&stats)?;
            if let Some(path) = out {
                std::fs::write(&path, format!("{text}\n"))
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            if json {
                println!("{text}");
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_beginning_with_a_dash_are_values() {
        let cli = Cli::try_parse_from([
            "plant-sim",
            "run",
            "--config",
            "-c.toml",
            "--instance",
            "-a",
            "--out",
            "-o",
        ])
        .unwrap();
        let Command::Run {
            config,
            instance,
            out,
            ..
        } = cli.command;
        assert_eq!(config, PathBuf::from("-c.toml"));
        assert_eq!(instance, "-a");
        assert_eq!(out, Some(PathBuf::from("-o")));
    }
}
