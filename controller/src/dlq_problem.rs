//! `controller dlq --problem p.json`: the digital optimal regulator of a constant system, from
//! and to JSON, for any size the bus carries (n <= 8 states, m <= 4 inputs).
//!
//! Input: `{"A": [[..]], "B": [[..]], "Q": [[..]], "R": [[..]], "T": seconds}`, optionally
//! `"N"` (a horizon in intervals) with `"S_N"` (the terminal weight, zero when absent).
//! Output: `{"Phi", "Gamma", "Qk", "Mk", "Rk", "F", "S"}` with `F` the steady-state gain
//! (`u_k = -F x_k`) and `S` its Riccati solution, and `"gains"` (`F_0..F_{N-1}`) when `N` is
//! given. Matrices are arrays of rows.

use crate::dlq::{self, DlqError};
use nalgebra::SMatrix;
use serde::{Deserialize, Serialize};

type Rows = Vec<Vec<f64>>;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Problem {
    #[serde(rename = "A")]
    pub a: Rows,
    #[serde(rename = "B")]
    pub b: Rows,
    #[serde(rename = "Q")]
    pub q: Rows,
    #[serde(rename = "R")]
    pub r: Rows,
    #[serde(rename = "T")]
    pub t: f64,
    #[serde(rename = "N", default)]
    pub n: Option<usize>,
    #[serde(rename = "S_N", default)]
    pub s_n: Option<Rows>,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Solution {
    #[serde(rename = "Phi")]
    pub phi: Rows,
    #[serde(rename = "Gamma")]
    pub gamma: Rows,
    #[serde(rename = "Qk")]
    pub qk: Rows,
    #[serde(rename = "Mk")]
    pub mk: Rows,
    #[serde(rename = "Rk")]
    pub rk: Rows,
    #[serde(rename = "F")]
    pub f: Rows,
    #[serde(rename = "S")]
    pub s: Rows,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gains: Option<Vec<Rows>>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProblemError {
    #[error("{field}: {reason}")]
    Shape { field: &'static str, reason: String },
    #[error(transparent)]
    Dlq(#[from] DlqError),
}

fn shape(field: &'static str, reason: String) -> ProblemError {
    ProblemError::Shape { field, reason }
}

fn dims(field: &'static str, m: &Rows) -> Result<(usize, usize), ProblemError> {
    let rows = m.len();
    if rows == 0 {
        return Err(shape(field, "is empty".into()));
    }
    let cols = m[0].len();
    if let Some(r) = m.iter().position(|row| row.len() != cols) {
        return Err(shape(
            field,
            format!("row {r} has {} entries, row 0 has {cols}", m[r].len()),
        ));
    }
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err(shape(field, "has a non-finite entry".into()));
    }
    Ok((rows, cols))
}

fn to_s<const R: usize, const C: usize>(m: &Rows) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|i, j| m[i][j])
}

fn rows<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> Rows {
    (0..R)
        .map(|i| (0..C).map(|j| m[(i, j)]).collect())
        .collect()
}

/// Solve a problem of any supported size.
pub fn solve(p: &Problem) -> Result<Solution, ProblemError> {
    let (n, na) = dims("A", &p.a)?;
    if n != na {
        return Err(shape("A", format!("must be square, is {n}x{na}")));
    }
    let (nb, m) = dims("B", &p.b)?;
    if nb != n {
        return Err(shape("B", format!("has {nb} rows, A has {n}")));
    }
    if dims("Q", &p.q)? != (n, n) {
        return Err(shape("Q", format!("must be {n}x{n}")));
    }
    if dims("R", &p.r)? != (m, m) {
        return Err(shape("R", format!("must be {m}x{m}")));
    }
    if let Some(s) = &p.s_n {
        if p.n.is_none() {
            return Err(shape("S_N", "needs a horizon N".into()));
        }
        if dims("S_N", s)? != (n, n) {
            return Err(shape("S_N", format!("must be {n}x{n}")));
        }
    }
    if p.n == Some(0) {
        return Err(shape("N", "must be at least 1".into()));
    }
    macro_rules! sizes {
        ($( ($nn:literal, $mm:literal) ),*) => {
            match (n, m) {
                $( ($nn, $mm) => solve_sized::<$nn, $mm>(p), )*
                _ => Err(shape("A", format!("sizes n = {n}, m = {m} are beyond n <= 8, m <= 4"))),
            }
        };
    }
    sizes!(
        (1, 1),
        (1, 2),
        (1, 3),
        (1, 4),
        (2, 1),
        (2, 2),
        (2, 3),
        (2, 4),
        (3, 1),
        (3, 2),
        (3, 3),
        (3, 4),
        (4, 1),
        (4, 2),
        (4, 3),
        (4, 4),
        (5, 1),
        (5, 2),
        (5, 3),
        (5, 4),
        (6, 1),
        (6, 2),
        (6, 3),
        (6, 4),
        (7, 1),
        (7, 2),
        (7, 3),
        (7, 4),
        (8, 1),
        (8, 2),
        (8, 3),
        (8, 4)
    )
}

fn solve_sized<const N: usize, const M: usize>(p: &Problem) -> Result<Solution, ProblemError> {
    let d = dlq::discretize_lti::<N, M>(&to_s(&p.a), &to_s(&p.b), &to_s(&p.q), &to_s(&p.r), p.t)?;
    let (f, s) = dlq::regulator_steady(&d)?;
    let gains = match p.n {
        None => None,
        Some(horizon) => {
            let s_n = p.s_n.as_ref().map_or_else(SMatrix::zeros, to_s);
            let (g, _) = dlq::regulator(&vec![d; horizon], &s_n)?;
            Some(g.iter().map(rows).collect())
        }
    };
    Ok(Solution {
        phi: rows(&d.phi),
        gamma: rows(&d.gamma),
        qk: rows(&d.qk),
        mk: rows(&d.mk),
        rk: rows(&d.rk),
        f: rows(&f),
        s: rows(&s),
        gains,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(json: &str) -> Problem {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn solves_the_double_integrator_and_its_horizon() {
        let p = problem(
            r#"{"A": [[0,1],[0,0]], "B": [[0],[1]], "Q": [[1,0],[0,0]], "R": [[0]], "T": 0.1,
                "N": 50, "S_N": [[1,0],[0,1]]}"#,
        );
        let s = solve(&p).unwrap();
        assert!((s.phi[0][1] - 0.1).abs() < 1e-14 && (s.gamma[0][0] - 0.005).abs() < 1e-14);
        let gains = s.gains.unwrap();
        assert_eq!(gains.len(), 50);
        // Going backwards the finite-horizon gains settle on the steady-state one.
        assert!((gains[0][0][0] - s.f[0][0]).abs() < 1e-8 * s.f[0][0].abs());
        let json = serde_json::to_value(
            solve(&problem(
                r#"{"A": [[-1]], "B": [[1]], "Q": [[1]], "R": [[1]], "T": 0.5}"#,
            ))
            .unwrap(),
        )
        .unwrap();
        for key in ["Phi", "Gamma", "Qk", "Mk", "Rk", "F", "S"] {
            assert!(json.get(key).is_some(), "{key} missing");
        }
        assert!(json.get("gains").is_none());
        // First-order system: Phi = e^-T.
        assert!((json["Phi"][0][0].as_f64().unwrap() - (-0.5f64).exp()).abs() < 1e-14);
    }

    #[test]
    fn refuses_bad_shapes_naming_the_field() {
        let cases = [
            (
                r#"{"A": [[0,1]], "B": [[0]], "Q": [[1]], "R": [[1]], "T": 0.1}"#,
                "A",
            ),
            (
                r#"{"A": [[0]], "B": [[0],[1]], "Q": [[1]], "R": [[1]], "T": 0.1}"#,
                "B",
            ),
            (
                r#"{"A": [[0]], "B": [[1]], "Q": [[1,0]], "R": [[1]], "T": 0.1}"#,
                "Q",
            ),
            (
                r#"{"A": [[0]], "B": [[1]], "Q": [[1]], "R": [[1]], "T": 0.1, "S_N": [[1]]}"#,
                "S_N",
            ),
            (
                r#"{"A": [[0]], "B": [[1]], "Q": [[1]], "R": [[1]], "T": -1}"#,
                "period",
            ),
        ];
        for (json, needle) in cases {
            let e = solve(&problem(json)).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
        assert!(
            serde_json::from_str::<Problem>(
                r#"{"A": [[0]], "B": [[1]], "Q": [[1]], "R": [[1]], "T": 1, "X": 2}"#
            )
            .is_err()
        );
    }
}
