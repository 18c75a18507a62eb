//! Reports of robotctl runs.
//!
//! - [`summary`]: the run summary (`summary.json`), written and read back through one type.
//! - [`report`]: PNG reports and HTML pages of run directories, comparisons, time-optimal plots.
//! - [`plot`]: the figures (plotters).
//!
//! Knows nothing about tokio, iceoryx2 ports or the control plane.

pub mod plot;
pub mod report;
pub mod summary;
