//! The gain table a table schedule runs: read from its file, or designed from the config's
//! `[design]` and cached in that file when the file is missing, unreadable or stale. The design
//! mathematics is pure (`design`); the reading, writing and logging are here.

use design::design;
use design::error::DesignError;
use design::hash::design_hash;
use gain_table::GainTable;
use std::path::{Path, PathBuf};

/// Why the table of a table schedule is not there.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// Without a `[design]`: the file is not a readable table.
    #[error(transparent)]
    Read(#[from] gain_table::ReadError),
    /// Without a `[design]`: the table is not one the config can run.
    #[error("{}: {error}", .path.display())]
    Stale {
        path: PathBuf,
        error: gain_table::StaleTable,
    },
    /// The trajectory file the design hash covers is not readable.
    #[error(transparent)]
    Hash(#[from] design::trajectory::ReadError),
    #[error(transparent)]
    Design(#[from] DesignError),
    #[error("cannot create {}: {error}", .path.display())]
    CreateDir {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error(transparent)]
    Write(#[from] gain_table::WriteError),
}

/// What a table schedule's file holds for its config, found without designing or writing
/// anything (`check`; and the first step of [`load_or_design`]).
#[derive(Debug)]
pub enum TableStatus {
    /// The file is a table the config runs as it is.
    Ready(GainTable),
    /// With a `[design]`: the file is missing, unreadable or stale, and `launch` will design
    /// the table and write it there; why.
    WillDesign(String),
}

/// Read `file` and match it against the config: without a `[design]` it must be the config's
/// table as it is (model, sizes, every period the run may use), else the error says why; with
/// one, a missing, unreadable or stale file is [`TableStatus::WillDesign`].
pub fn inspect(cfg: &crate::config::PairConfig, file: &Path) -> Result<TableStatus, LoadError> {
    let Some(spec) = &cfg.design else {
        // Nothing can design it: the table must be the config's as it is.
        let t = gain_table::read_file(file)?;
        let c = &cfg.controller;
        let mut periods = vec![("controller.period".to_string(), c.period_ns.get())];
        periods.extend(
            c.swaps
                .iter()
                .enumerate()
                .map(|(i, s)| (format!("controller.swap[{i}].period"), s.period_ns)),
        );
        t.expect_runnable(
            cfg.plant.n_law_states(),
            cfg.plant.preset.n_inputs(),
            cfg.plant.preset.name(),
            &periods,
        )
        .map_err(|error| LoadError::Stale {
            path: file.to_path_buf(),
            error,
        })?;
        return Ok(TableStatus::Ready(t));
    };
    let hash = design_hash(&cfg.plant, spec)?;
    let (n, m) = (cfg.plant.n_law_states(), cfg.plant.preset.n_inputs());
    if std::fs::symlink_metadata(file).is_err_and(|e| e.kind() == std::io::ErrorKind::NotFound) {
        return Ok(TableStatus::WillDesign("there is no table file yet".into()));
    }
    Ok(match gain_table::read_file(file) {
        Ok(t) => match t.expect(n, m, &spec.periods_ns, cfg.plant.preset.name(), &hash) {
            Ok(()) => TableStatus::Ready(t),
            Err(e) => TableStatus::WillDesign(e.to_string()),
        },
        Err(e) => TableStatus::WillDesign(e.to_string()),
    })
}

/// The table a table schedule runs: read from `file`; with a `[design]`, designed (and written
/// to `file`) when the file is missing, unreadable or stale (another model, sizes, periods or
/// design hash). The table is complete and checked before anything uses it.
pub fn load_or_design(
    cfg: &crate::config::PairConfig,
    file: &Path,
) -> Result<GainTable, LoadError> {
    let why = match inspect(cfg, file)? {
        TableStatus::Ready(t) => {
            tracing::debug!(
                file = %file.display(),
                periods = t.periods.len(),
                "the gain table is current for the config: reused"
            );
            return Ok(t);
        }
        TableStatus::WillDesign(why) => why,
    };
    let Some(spec) = &cfg.design else {
        unreachable!("a table is designed only from a [design]")
    };
    tracing::info!(file = %file.display(), reason = %why, "designing the gain table");
    let progress = crate::progress::Progress::steps(
        "designing the gain table",
        spec.periods_ns.len() as u64,
        "periods",
    );
    let t = design(&cfg.plant, spec, |done, total| {
        if progress.is_drawn() {
            progress.set(done as u64);
        } else {
            tracing::info!(done, total, "designed period");
        }
    })?;
    drop(progress);
    if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|error| LoadError::CreateDir {
            path: dir.to_path_buf(),
            error,
        })?;
    }
    gain_table::write_file(file, &t)?;
    Ok(t)
}
