//! `controller`: launch a controller+plant pair, or run the controller against a running plant
//! (the commands are in `controller::cli`).

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        // Colours for a person at a terminal; none into a file or a pipe.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let code = match controller::cli::run(controller::cli::Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("controller: error: {e:#}");
            ExitCode::FAILURE
        }
    };
    // A closed stdout pipe ends quietly with the command's status; a failed write is exit 1.
    bus::stdout::finish();
    if bus::stdout::failed() && code == ExitCode::SUCCESS {
        return ExitCode::FAILURE;
    }
    code
}
