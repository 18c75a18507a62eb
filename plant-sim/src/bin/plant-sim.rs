//! `plant-sim`: the plant process of a robotctl pair (the commands are in `plant_sim::cli`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        // Colours for a person at a terminal; none into a file or a pipe.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let code = match plant_sim::cli::run(plant_sim::cli::Cli::parse()) {
        Ok(()) => 0,
        // Stopped by a signal before it served: 128 + N (the sentence on stderr).
        Err(e) => match e.downcast_ref::<plant_sim::cli::Signalled>() {
            Some(s) => {
                eprintln!("plant-sim: {s}");
                s.exit_code()
            }
            None => {
                eprintln!("plant-sim: error: {e:#}");
                1
            }
        },
    };
    // A closed stdout pipe ends quietly; a failed write is exit 1.
    bus::stdout::finish();
    if code == 0 && bus::stdout::failed() {
        return std::process::ExitCode::FAILURE;
    }
    std::process::ExitCode::from(code)
}
