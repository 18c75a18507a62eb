//! The robotctl daemon and CLI: supervision of a pair, the control plane, and thin commands
//! over the libraries (`design`, `gain-table`, `runtime`, `report`).
//!
//! - [`cli`]: the command line, each subcommand a call into the libraries.
//! - [`config`]: the pair config (`[plant]` + `[controller]` + `[design]`), validated.
//! - [`launch`]: starts the plant, runs the loop, stops both, writes the run directory.
//! - [`plane`]: the control plane (a Unix socket, JSON lines) on tokio; its client side and
//!   the replies for a person (`controller ctl` without `--json`) are the `plane` crate's.
//! - [`fidelity`]: a real-time run against its lock-step twin.
//! - [`montecarlo`]: N lock-step realizations of a noisy scenario in parallel, and their
//!   statistics.
//! - [`flood`]: a control-plane flood (a test tool: `controller plane-flood`).
//! - [`soak`], [`jitter`], [`rawlat`]: the long run, the latency and jitter test, the raw bus
//!   latency.
//! - [`progress`]: the long commands' progress bars on a terminal.
//! - [`dlq_problem`], [`place_problem`], [`timeopt_cli`]: the JSON problems and options of the
//!   offline commands.

pub mod cli;
pub mod config;
pub mod dlq_problem;
pub mod export;
pub mod feed;
pub mod fidelity;
pub mod flood;
pub mod forceloop;
pub mod jitter;
pub mod launch;
pub mod montecarlo;
pub mod place_problem;
pub mod plane;
pub mod progress;
pub mod rawlat;
pub mod soak;
pub mod tables;
pub mod timeopt_cli;
