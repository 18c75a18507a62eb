//! `controller place --problem p.json --json`: optimal pole placement ([`design::place`]) from
//! and to JSON.
//!
//! Input: `{"G": [[..]], "H": [[..]], "R": [[..]], "poles": [[re, im], ..]}`: the discrete
//! model `x(k+1) = G x(k) + H u(k)` (19a) (n x n, n x m, n <= 8), the control weight `R > 0`
//! (m x m) and all `n` desired closed-loop eigenvalues (reals with `im = 0`, both members of
//! each complex pair). Output: `{"Q", "P", "F", "achieved_poles"}`: the state weight `Q >= 0`,
//! the Riccati solution `P` of (23d), the gain `F` of (23b) (`u = -F x`) and `eig(G - HF)` in
//! the order of the request. Matrices are arrays of rows. An infeasible request is a
//! [`PlaceError`] naming the condition that fails.

pub use design::place::PlaceError;
use design::place::{self, C64};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

type Rows = Vec<Vec<f64>>;

#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlaceProblem {
    #[serde(rename = "G")]
    pub g: Rows,
    #[serde(rename = "H")]
    pub h: Rows,
    #[serde(rename = "R")]
    pub r: Rows,
    /// `[re, im]` of each desired closed-loop eigenvalue.
    pub poles: Vec<[f64; 2]>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PlaceSolution {
    #[serde(rename = "Q")]
    pub q: Rows,
    #[serde(rename = "P")]
    pub p: Rows,
    #[serde(rename = "F")]
    pub f: Rows,
    /// `[re, im]` of `eig(G - HF)`, in the order of the requested poles.
    pub achieved_poles: Vec<[f64; 2]>,
}

fn shape(field: &'static str, reason: String) -> PlaceError {
    PlaceError::Shape { field, reason }
}

/// Rows into a matrix, refusing ragged or empty input.
fn matrix(field: &'static str, m: &Rows) -> Result<DMatrix<f64>, PlaceError> {
    let rows = m.len();
    if rows == 0 {
        return Err(shape(field, "is empty".into()));
    }
    let cols = m[0].len();
    if cols == 0 {
        return Err(shape(field, "has an empty row".into()));
    }
    if let Some(r) = m.iter().position(|row| row.len() != cols) {
        return Err(shape(
            field,
            format!("row {r} has {} entries, row 0 has {cols}", m[r].len()),
        ));
    }
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err(shape(field, "has a non-finite entry".into()));
    }
    Ok(DMatrix::from_fn(rows, cols, |i, j| m[i][j]))
}

fn rows(m: &DMatrix<f64>) -> Rows {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// Solve a pole-placement problem of any supported size.
pub fn solve(problem: &PlaceProblem) -> Result<PlaceSolution, PlaceError> {
    let g = matrix("G", &problem.g)?;
    let h = matrix("H", &problem.h)?;
    let r = matrix("R", &problem.r)?;
    let poles: Vec<C64> = problem
        .poles
        .iter()
        .map(|[re, im]| C64::new(*re, *im))
        .collect();
    let d = place::place(&g, &h, &r, &poles)?;
    Ok(PlaceSolution {
        q: rows(&d.q),
        p: rows(&d.p),
        f: rows(&d.f),
        achieved_poles: d.achieved.iter().map(|z| [z.re, z.im]).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use design::dlq::{self, Discretized};
    use nalgebra::{Matrix1, Matrix4, SMatrix, Vector4};

    fn problem(json: &str) -> PlaceProblem {
        serde_json::from_str(json).unwrap()
    }

    fn example() -> PlaceProblem {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/place/example.json");
        let text = std::fs::read_to_string(path).unwrap();
        serde_json::from_str(&text).unwrap()
    }

    #[test]
    fn the_example_problem_parses_and_solves() {
        let p = example();
        // G, H are the linear motor (52)-(53) sampled at 10 ms.
        let a = Matrix4::new(
            0.0, 0.0, 1.0, 0.0, //
            0.0, 0.0, 0.0, 1.0, //
            -1000.0, 1000.0, -27.0, 0.0, //
            2000.0, -2000.0, 0.0, -4.0,
        );
        let b = Vector4::new(0.0, 0.0, 2.5, 0.0);
        let d = dlq::discretize_lti(&a, &b, &Matrix4::zeros(), &Matrix1::new(1.0), 0.01).unwrap();
        for i in 0..4 {
            for j in 0..4 {
                assert!((p.g[i][j] - d.phi[(i, j)]).abs() < 1e-12 * (1.0 + d.phi[(i, j)].abs()));
            }
            assert!((p.h[i][0] - d.gamma[i]).abs() < 1e-15);
        }
        let s = solve(&p).unwrap();
        // The independent check: the digital LQ tools' Riccati solver with (Q, R).
        let m = |rows: &Rows| SMatrix::<f64, 4, 4>::from_fn(|i, j| rows[i][j]);
        let q = m(&s.q);
        assert!((q - q.transpose()).amax() == 0.0);
        assert!(dlq::min_eigenvalue(&q) >= -1e-10 * q.amax());
        let dd = Discretized::<4, 1> {
            phi: m(&p.g),
            gamma: SMatrix::from_fn(|i, _| p.h[i][0]),
            qk: q,
            mk: SMatrix::zeros(),
            rk: Matrix1::new(p.r[0][0]),
        };
        let (f, pp) = dlq::regulator_steady(&dd).unwrap();
        let f_err = (0..4).map(|j| (f[j] - s.f[0][j]).abs()).fold(0.0, f64::max) / f.amax();
        assert!(f_err < 1e-8, "F off by {f_err:e}");
        assert!((pp - m(&s.p)).amax() < 1e-8 * pp.amax());
        // The achieved poles, in the order of the request.
        for (want, got) in p.poles.iter().zip(&s.achieved_poles) {
            let e = ((want[0] - got[0]).powi(2) + (want[1] - got[1]).powi(2)).sqrt();
            assert!(e < 1e-8, "{want:?} vs {got:?}");
        }
        let closed = dd.phi - dd.gamma * f;
        let eig = nalgebra::DMatrix::from_fn(4, 4, |i, j| closed[(i, j)]).complex_eigenvalues();
        for want in &p.poles {
            let z = C64::new(want[0], want[1]);
            assert!(
                eig.iter().any(|e| (e - z).norm() < 1e-8),
                "{z} not in {eig:?}"
            );
        }
        // The wire format.
        let json = serde_json::to_value(&s).unwrap();
        for key in ["Q", "P", "F", "achieved_poles"] {
            assert!(json.get(key).is_some(), "{key} missing");
        }
        assert_eq!(json.as_object().unwrap().len(), 4);
    }

    #[test]
    fn refuses_bad_input_naming_the_field_or_the_condition() {
        let cases = [
            (
                r#"{"G": [[0.5, 1]], "H": [[1]], "R": [[1]], "poles": [[0.3, 0]]}"#,
                "G",
            ),
            (
                r#"{"G": [[0.5]], "H": [[1], [1]], "R": [[1]], "poles": [[0.3, 0]]}"#,
                "H",
            ),
            (
                r#"{"G": [[0.5]], "H": [[1]], "R": [[1, 0]], "poles": [[0.3, 0]]}"#,
                "R",
            ),
            (
                r#"{"G": [], "H": [[1]], "R": [[1]], "poles": [[0.3, 0]]}"#,
                "G: is empty",
            ),
            (
                r#"{"G": [[0.5]], "H": [[1]], "R": [[-1]], "poles": [[0.3, 0]]}"#,
                "positive definite",
            ),
            (
                r#"{"G": [[0.5]], "H": [[1]], "R": [[1]], "poles": []}"#,
                "0 target poles",
            ),
            (
                r#"{"G": [[0.5]], "H": [[1]], "R": [[1]], "poles": [[0.9, 0]]}"#,
                "0 < mu/lambda <= 1",
            ),
            (
                r#"{"G": [[2]], "H": [[1]], "R": [[1]], "poles": [[0.9, 0]]}"#,
                "lambda*mu <= 1",
            ),
            (
                r#"{"G": [[0.5]], "H": [[0]], "R": [[1]], "poles": [[0.3, 0]]}"#,
                "uncontrollable",
            ),
            (
                r#"{"G": [[0.5, 0], [0, 0.7]], "H": [[1], [1]], "R": [[1]], "poles": [[0.3, 0.1], [0.3, 0.2]]}"#,
                "conjugate",
            ),
        ];
        for (json, needle) in cases {
            let e = solve(&problem(json)).unwrap_err().to_string();
            assert!(e.contains(needle), "{json}: {e}");
        }
        assert!(
            serde_json::from_str::<PlaceProblem>(
                r#"{"G": [[0.5]], "H": [[1]], "R": [[1]], "poles": [[0.3, 0]], "Q": [[1]]}"#
            )
            .is_err()
        );
        assert!(
            serde_json::from_str::<PlaceProblem>(
                r#"{"G": [[0.5]], "H": [[1]], "R": [[1]], "poles": [[0.3]]}"#
            )
            .is_err()
        );
    }

    #[test]
    fn a_scalar_problem_round_trips_through_json() {
        let s = solve(&problem(
            r#"{"G": [[0.9]], "H": [[0.5]], "R": [[2]], "poles": [[0.6, 0]]}"#,
        ))
        .unwrap();
        // Corollary 2: p = (0.9/0.6 - 1)/(0.25/2) = 4, q = p (1 - 0.54) = 1.84, F = 0.6.
        assert!((s.p[0][0] - 4.0).abs() < 1e-13 && (s.q[0][0] - 1.84).abs() < 1e-13);
        assert!((s.f[0][0] - 0.6).abs() < 1e-13);
        let text = serde_json::to_string(&s).unwrap();
        let back: PlaceSolution = serde_json::from_str(&text).unwrap();
        assert_eq!(back, s);
    }
}
