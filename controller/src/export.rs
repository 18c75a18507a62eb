//! `controller table export FILE --format json|csv [--out PATH]`: a gain table's arrays for a
//! Python or MATLAB user, with the names and units of the model's states and inputs.
//!
//! # JSON (`robotctl.table-export.v1`)
//!
//! `{schema, model, design_hash, created_by, t_final_s, t_final_ns, states: [{name, unit}],
//! inputs: [{name, unit}], periods: [...]}`; each period `{period_s, period_ns, horizon,
//! input_delay_s, t_s (N + 1 instants t_k: k T, or an unequally sampled period's), uniform
//! (false: the intervals t_(k+1) - t_k vary, `[design] intervals`), gain (N matrices m x n, rows by input: K_k, in the
//! input's unit per the state's), u_ff (N vectors of m), x_ref (N + 1 vectors of n), hold_gain
//! (m x n), gain_u (N matrices m x m) and hold_gain_u (m x m) where the table has the delay
//! blocks (`null` otherwise), estimator (`null`, or {phi_minus_hc: N n x n, h: N n x p, gamma:
//! N n x m, gamma1: N n x m, c: N p x n, covariance: N n x n or `null`})}`.
//!
//! # CSV
//!
//! One row per period and `k = 0..=N`: `period_s,k,t_s,x_ref_<state>..,u_ff_<input>..,
//! K_<input>_<state>..`, the input columns and the gains empty at `k = N` (the final
//! reference). Names are the model's (`q1`, `X'`, `tau1`, ...), units in the JSON export and
//! in the README.

use anyhow::Context as _;
use gain_table::{GainTable, PeriodTable};
use serde_json::{Value, json};
use std::fmt::Write as _;

/// The export's schema name.
pub const SCHEMA: &str = "robotctl.table-export.v1";

/// Names with their units, `(name, unit)`.
type Named = Vec<(String, String)>;

/// The names and units of a table's states and inputs (the model's, from the report's labels).
fn names(table: &GainTable) -> (Named, Named) {
    let (n, m) = (
        table.header.n_states as usize,
        table.header.n_inputs as usize,
    );
    let (states, inputs) = report::run::axis_names(&table.header.model, n, m);
    // Inputs are labelled `name (unit)`.
    let inputs = inputs
        .into_iter()
        .map(|l| match l.split_once(" (") {
            Some((name, unit)) => (name.to_string(), unit.trim_end_matches(')').to_string()),
            None => (l, String::new()),
        })
        .collect();
    (states, inputs)
}

/// `rows x cols` row-major blocks of `v`, one per k.
fn blocks(v: &[f64], rows: usize, cols: usize) -> Vec<Vec<Vec<f64>>> {
    if rows * cols == 0 {
        return Vec::new();
    }
    v.chunks(rows * cols)
        .map(|b| b.chunks(cols).map(<[f64]>::to_vec).collect())
        .collect()
}

fn vectors(v: &[f64], n: usize) -> Vec<Vec<f64>> {
    if n == 0 {
        return Vec::new();
    }
    v.chunks(n).map(<[f64]>::to_vec).collect()
}

fn has_delay_blocks(p: &PeriodTable) -> bool {
    p.input_delay_ns > 0 || p.gain_u.iter().any(|&g| g != 0.0)
}

/// The JSON export (module text).
pub fn to_json(table: &GainTable) -> Value {
    let h = &table.header;
    let (n, m, p_out) = (
        h.n_states as usize,
        h.n_inputs as usize,
        h.n_outputs as usize,
    );
    let (states, inputs) = names(table);
    let named = |v: &[(String, String)]| -> Vec<Value> {
        v.iter()
            .map(|(name, unit)| json!({ "name": name, "unit": unit }))
            .collect()
    };
    let periods: Vec<Value> = table
        .periods
        .iter()
        .map(|p| {
            let t_s: Vec<f64> = p.times_ns().iter().map(|&t| t as f64 * 1e-9).collect();
            let delay = has_delay_blocks(p);
            let estimator = p.estimator.as_ref().map(|e| {
                json!({
                    "phi_minus_hc": blocks(&e.phi_minus_hc, n, n),
                    "h": blocks(&e.h, n, p_out),
                    "gamma": blocks(&e.gamma, n, m),
                    "gamma1": blocks(&e.gamma1, n, m),
                    "c": blocks(&e.c, p_out, n),
                    "covariance": (!e.covariance.is_empty()).then(|| blocks(&e.covariance, n, n)),
                })
            });
            json!({
                "period_s": p.period_ns as f64 * 1e-9,
                "period_ns": p.period_ns,
                "horizon": p.horizon,
                "input_delay_s": p.input_delay_s(),
                "t_s": t_s,
                "uniform": p.is_uniform(),
                "gain": blocks(&p.gain, m, n),
                "u_ff": vectors(&p.u_ff, m),
                "x_ref": vectors(&p.x_ref, n),
                "hold_gain": vectors(&p.hold_gain, n),
                "gain_u": delay.then(|| blocks(&p.gain_u, m, m)),
                "hold_gain_u": delay.then(|| vectors(&p.hold_gain_u, m)),
                "estimator": estimator,
            })
        })
        .collect();
    json!({
        "schema": SCHEMA,
        "model": h.model,
        "design_hash": h.design_hash,
        "created_by": h.created_by,
        "t_final_s": h.t_final_ns as f64 * 1e-9,
        "t_final_ns": h.t_final_ns,
        "states": named(&states),
        "inputs": named(&inputs),
        "periods": periods,
    })
}

/// The CSV export (module text).
pub fn to_csv(table: &GainTable) -> String {
    let (n, m) = (
        table.header.n_states as usize,
        table.header.n_inputs as usize,
    );
    let (states, inputs) = names(table);
    let mut out = String::from("period_s,k,t_s");
    for (s, _) in &states {
        let _ = write!(out, ",x_ref_{s}");
    }
    for (u, _) in &inputs {
        let _ = write!(out, ",u_ff_{u}");
    }
    for (u, _) in &inputs {
        for (s, _) in &states {
            let _ = write!(out, ",K_{u}_{s}");
        }
    }
    out.push('\n');
    for p in &table.periods {
        let period_s = p.period_ns as f64 * 1e-9;
        for (k, t_ns) in p.times_ns().into_iter().enumerate() {
            let _ = write!(out, "{period_s},{k},{}", t_ns as f64 * 1e-9);
            for v in p.x_ref_at(k, n) {
                let _ = write!(out, ",{v}");
            }
            if k < p.horizon as usize {
                for v in p.u_ff_at(k, m).iter().chain(p.gain_at(k, n, m)) {
                    let _ = write!(out, ",{v}");
                }
            } else {
                out.push_str(&",".repeat(m + m * n));
            }
            out.push('\n');
        }
    }
    out
}

/// The formats of `table export`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Json,
    Csv,
}

/// Export `file` as `format`, to `out` or stdout.
pub fn export(
    file: &std::path::Path,
    format: Format,
    out: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let table = gain_table::read_file(file)?;
    let text = match format {
        Format::Json => serde_json::to_string(&to_json(&table))? + "\n",
        Format::Csv => to_csv(&table),
    };
    match out {
        Some(path) => crate::launch::write_atomically(path, text.as_bytes())
            .with_context(|| format!("cannot write {}", path.display())),
        None => {
            bus::out!("{text}");
            Ok(())
        }
    }
}
