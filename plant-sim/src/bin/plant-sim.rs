//! `plant-sim`: the plant process of a robotctl pair (the commands are in `plant_sim::cli`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let ok = match plant_sim::cli::run(plant_sim::cli::Cli::parse()) {
        Ok(()) => true,
        Err(e) => {
            eprintln!("plant-sim: error: {e:#}");
            false
        }
    };
    // A closed stdout pipe ends quietly; a failed write is exit 1.
    bus::stdout::finish();
    if ok && !bus::stdout::failed() {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}
