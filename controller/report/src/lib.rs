//! Reports of robotctl runs.
//!
//! Read top-down:
//! - [`pages`]: `controller report RUN_DIR` and `controller compare RUN_A RUN_B`;
//!   [`trajplot`]: `controller plot-trajectory`.
//! - [`figures`]: the figures of recorded runs, as the thesis draws them; [`html`]: the pages.
//! - [`intersample`]: the true state between the samples against the continuous reference.
//! - [`fidelity`]: a real-time trace against its lock-step twin's, sample by sample.
//! - [`montecarlo`]: the statistics and the envelope figure of `controller montecarlo`.
//! - [`run`]: a run directory, read (the summary through its type, the trace, the copies).
//! - [`names`]: each model's state and input names with their units.
//! - [`summary`]: the run summary (`summary.json`), written and read back through one type.
//! - [`plot`]: the figures' drawing (plotters).
//!
//! Knows nothing about tokio, iceoryx2 ports or the control plane.

pub mod fidelity;
pub mod figures;
pub mod html;
pub mod intersample;
pub mod montecarlo;
pub mod names;
pub mod pages;
pub mod plot;
pub mod run;
pub mod summary;
pub mod trajplot;

pub use pages::{compare, report};
pub use trajplot::plot_trajectory;
