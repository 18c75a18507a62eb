//! `controller dlq --problem p.json`: the digital optimal regulator of a constant system, from
//! and to JSON, for any size the bus carries (n <= 8 states, m <= 4 inputs).
//!
//! Input: `{"A": [[..]], "B": [[..]], "Q": [[..]], "R": [[..]], "T": seconds}`, optionally
//! `"N"` (a horizon in intervals) with `"S_N"` (the terminal weight, zero when absent).
//! Output: `{"Phi", "Gamma", "Qk", "Mk", "Rk", "F", "S"}` with `F` the steady-state gain
//! (`u_k = -F x_k`) and `S` its Riccati solution, and `"gains"` (`F_0..F_{N-1}`) when `N` is
//! given. Matrices are arrays of rows.

use design::dlq::{self, DlqError};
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
    /// Output matrix (p x n, p <= n): with `Xi` and `Theta`, the steady-state predictor gain.
    #[serde(rename = "C", default)]
    pub c: Option<Rows>,
    /// Intensity of the continuous white system noise (n x n).
    #[serde(rename = "Xi", default)]
    pub xi: Option<Rows>,
    /// Covariance of each sample's measurement noise (p x p).
    #[serde(rename = "Theta", default)]
    pub theta: Option<Rows>,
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
    /// The steady-state one-step predictor gain `H` of (26a) (n x p), when `C` is given.
    #[serde(rename = "L", skip_serializing_if = "Option::is_none")]
    pub l: Option<Rows>,
    /// Its error covariance `P` (n x n).
    #[serde(rename = "P", skip_serializing_if = "Option::is_none")]
    pub p: Option<Rows>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProblemError {
    #[error("{field}: {reason}")]
    Shape { field: &'static str, reason: String },
    #[error(transparent)]
    Dlq(#[from] DlqError),
    #[error(transparent)]
    Kalman(#[from] design::kalman::KalmanError),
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
    match (&p.c, &p.xi, &p.theta) {
        (None, None, None) => {}
        (Some(c), Some(xi), Some(theta)) => {
            let (pc, nc) = dims("C", c)?;
            if nc != n || pc > n {
                return Err(shape(
                    "C",
                    format!("must be p x {n} with p <= {n}, is {pc}x{nc}"),
                ));
            }
            if dims("Xi", xi)? != (n, n) {
                return Err(shape("Xi", format!("must be {n}x{n}")));
            }
            if dims("Theta", theta)? != (pc, pc) {
                return Err(shape("Theta", format!("must be {pc}x{pc}")));
            }
        }
        _ => {
            return Err(shape(
                "C",
                "the predictor needs all of C, Xi and Theta".into(),
            ));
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
    let (l, pcov) = match (&p.c, &p.xi, &p.theta) {
        (Some(c), Some(xi), Some(theta)) => {
            // Pad to n outputs: zero rows of C with unit measurement noise give zero gain columns.
            let pc = c.len();
            let c_pad = SMatrix::<f64, N, N>::from_fn(|i, j| if i < pc { c[i][j] } else { 0.0 });
            let th = SMatrix::<f64, N, N>::from_fn(|i, j| match (i < pc, j < pc) {
                (true, true) => theta[i][j],
                _ if i == j => 1.0,
                _ => 0.0,
            });
            let xi_k = design::kalman::noise_integral_lti(&to_s::<N, N>(&p.a), &to_s(xi), p.t)?;
            let (h, pc_cov) = design::kalman::predictor_steady(&d.phi, &c_pad, &xi_k, &th)?;
            let l: Rows = (0..N)
                .map(|i| (0..pc).map(|j| h[(i, j)]).collect())
                .collect();
            (Some(l), Some(rows(&pc_cov)))
        }
        _ => (None, None),
    };
    Ok(Solution {
        l,
        p: pcov,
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
        let e = solve(&problem(
            r#"{"A": [[0]], "B": [[1]], "Q": [[1]], "R": [[1]], "T": 0.1, "C": [[1]]}"#,
        ))
        .unwrap_err();
        assert!(e.to_string().contains("C, Xi and Theta"), "{e}");
    }

    #[test]
    fn the_predictor_gain_of_a_scalar_system_matches_its_riccati_equation() {
        // x' = -x + w (intensity 2), y = x + v (variance 0.5), T = 0.2: P solves
        // P = phi^2 P - phi^2 P^2 / (P + theta) + xi_k, and H = phi P / (P + theta).
        let s = solve(&problem(
            r#"{"A": [[-1]], "B": [[1]], "Q": [[1]], "R": [[1]], "T": 0.2, "C": [[1]], "Xi": [[2]], "Theta": [[0.5]]}"#,
        ))
        .unwrap();
        let (phi, theta) = ((-0.2f64).exp(), 0.5);
        let xi_k = 2.0 * (1.0 - (-0.4f64).exp()) / 2.0;
        let p = s.p.unwrap()[0][0];
        let residual = phi * phi * p - phi * phi * p * p / (p + theta) + xi_k - p;
        assert!(residual.abs() < 1e-12, "residual {residual}");
        assert!((s.l.unwrap()[0][0] - phi * p / (p + theta)).abs() < 1e-12);
    }
}
