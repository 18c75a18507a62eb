//! `trajopt --init FILE` and `bangbang --init FILE`: a start read from a file.
//!
//! - `trajopt`: an input sequence and a final time, from a trajectory file (`trajopt --out`,
//!   `bangbang --out`: the input held from each sample to the next) or from an earlier
//!   `trajopt --json` result (`"u"`, `"t_final"`). Put on the problem's `N` equal intervals by
//!   averaging over each (a result with the same `N` is taken as it is).
//! - `bangbang`: switch times and a final time from an earlier `bangbang --json` result
//!   (`"switch_times"`, `"t_final"`).

use anyhow::Context;
use design::timeopt::best::resample;
use design::trajectory::csv::MAX_TRAJECTORY_BYTES;
use design::trajectory::{Expect, Trajectory};
use nalgebra::SVector;
use plant_model::config::Preset;
use serde_json::Value;
use std::path::Path;

/// An input sequence on `n` equal intervals and its final time (module text).
pub fn input_sequence<const NU: usize>(
    path: &Path,
    preset: Preset,
    n: usize,
) -> anyhow::Result<(Vec<SVector<f64, NU>>, f64)> {
    let text = settings::read_text_bounded(path, "an initial input file", MAX_TRAJECTORY_BYTES)?;
    if text.trim_start().starts_with('{') {
        let v: Value = serde_json::from_str(&text).map_err(|e| {
            anyhow::anyhow!(
                "{}: not a trajopt --json result: {}",
                path.display(),
                settings::clip_message(&e.to_string())
            )
        })?;
        let (u, tf) = from_json::<NU>(&v).with_context(|| {
            format!(
                "{}: not a trajopt --json result (it needs \"u\", one row of {NU} inputs per \
                 interval, and \"t_final\" in s)",
                path.display()
            )
        })?;
        return Ok((resample(&u, n), tf));
    }
    let t = Trajectory::parse_csv(path, &text, &Expect::for_preset(preset, None))?;
    held_means::<NU>(&t, n).with_context(|| format!("{}: no input to start from", path.display()))
}

fn from_json<const NU: usize>(v: &Value) -> anyhow::Result<(Vec<SVector<f64, NU>>, f64)> {
    let tf = v
        .get("t_final")
        .and_then(Value::as_f64)
        .context("no number \"t_final\"")?;
    anyhow::ensure!(
        tf.is_finite() && tf > 0.0,
        "\"t_final\" is {tf}, not positive"
    );
    let rows = v
        .get("u")
        .and_then(Value::as_array)
        .context("no array \"u\"")?;
    anyhow::ensure!(!rows.is_empty(), "\"u\" is empty");
    let u = rows
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let r = r
                .as_array()
                .filter(|r| r.len() == NU)
                .with_context(|| format!("\"u\"[{k}] is not {NU} numbers"))?;
            let mut x = SVector::<f64, NU>::zeros();
            for (i, e) in r.iter().enumerate() {
                x[i] = e
                    .as_f64()
                    .filter(|f| f.is_finite())
                    .with_context(|| format!("\"u\"[{k}][{i}] is not a finite number"))?;
            }
            Ok(x)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok((u, tf))
}

/// A trajectory's input, held from each sample to the next, averaged over `n` equal intervals
/// of its span; its final time.
fn held_means<const NU: usize>(
    t: &Trajectory,
    n: usize,
) -> anyhow::Result<(Vec<SVector<f64, NU>>, f64)> {
    anyhow::ensure!(t.n_inputs() == NU, "{} inputs, not {NU}", t.n_inputs());
    let (t0, tf) = (t.t_s[0], t.t_s[t.t_s.len() - 1]);
    let span = tf - t0;
    anyhow::ensure!(span > 0.0, "the trajectory spans no time");
    let h = span / n as f64;
    let mut out = vec![SVector::<f64, NU>::zeros(); n];
    for (j, o) in out.iter_mut().enumerate() {
        let (a, b) = (t0 + j as f64 * h, t0 + (j + 1) as f64 * h);
        for k in 0..t.t_s.len() - 1 {
            let w = t.t_s[k + 1].min(b) - t.t_s[k].max(a);
            if w > 0.0 {
                *o += SVector::<f64, NU>::from_column_slice(&t.u[k]) * w;
            }
        }
        *o /= h;
    }
    Ok((out, span))
}

/// Switch times per input and a final time, from an earlier `bangbang --json` result.
pub fn switch_times(path: &Path) -> anyhow::Result<(Vec<Vec<f64>>, f64)> {
    let text = settings::read_text_bounded(path, "an initial switch-time file", 1 << 20)?;
    let what = || {
        format!(
            "{}: not a bangbang --json result (it needs \"switch_times\", one list per input, \
             and \"t_final\" in s)",
            path.display()
        )
    };
    let v: Value = serde_json::from_str(&text).with_context(what)?;
    let tf = v
        .get("t_final")
        .and_then(Value::as_f64)
        .filter(|t| t.is_finite() && *t > 0.0)
        .with_context(what)?;
    let times = v
        .get("switch_times")
        .and_then(Value::as_array)
        .with_context(what)?
        .iter()
        .map(|l| {
            l.as_array()
                .with_context(what)?
                .iter()
                .map(|t| t.as_f64().filter(|t| t.is_finite()).with_context(what))
                .collect::<anyhow::Result<Vec<f64>>>()
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok((times, tf))
}

#[cfg(test)]
mod tests {
    use super::*;
    use design::trajectory::TrajectoryMeta;
    use nalgebra::Vector2;

    #[test]
    fn a_held_input_is_averaged_over_the_new_intervals() {
        // +1 on [0, 0.3), -1 on [0.3, 1.0] (the last sample's input is not held anywhere).
        let t = Trajectory {
            t_s: vec![0.0, 0.3, 1.0],
            x: vec![vec![0.0; 4]; 3],
            u: vec![vec![1.0, 2.0], vec![-1.0, 2.0], vec![5.0, 5.0]],
            meta: TrajectoryMeta {
                model: "ibm7535".into(),
                model_hash: "0".into(),
                bounds: vec![25.0, 9.0],
            },
        };
        let (u, tf) = held_means::<2>(&t, 2).unwrap();
        assert_eq!(tf, 1.0);
        // [0, 0.5): 0.3 of +1 and 0.2 of -1 over 0.5.
        assert!((u[0] - Vector2::new(0.2, 2.0)).norm() < 1e-12, "{}", u[0]);
        assert!((u[1] - Vector2::new(-1.0, 2.0)).norm() < 1e-12, "{}", u[1]);
    }

    #[test]
    fn a_json_result_needs_its_fields() {
        let ok: Value = serde_json::json!({"t_final": 1.2, "u": [[1.0, -2.0], [3.0, 4.0]]});
        let (u, tf) = from_json::<2>(&ok).unwrap();
        assert_eq!((u.len(), tf), (2, 1.2));
        let short: Value = serde_json::json!({"t_final": 1.2, "u": [[1.0]]});
        let e = from_json::<2>(&short).unwrap_err().to_string();
        assert!(e.contains("\"u\"[0] is not 2 numbers"), "{e}");
        let none: Value = serde_json::json!({"u": [[1.0, 2.0]]});
        assert!(
            from_json::<2>(&none)
                .unwrap_err()
                .to_string()
                .contains("t_final")
        );
    }
}
