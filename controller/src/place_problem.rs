//! `controller place --problem p.json --json`: optimal pole placement ([`crate::place`]) from
//! and to JSON.
//!
//! Input: `{"G": [[..]], "H": [[..]], "R": [[..]], "poles": [[re, im], ..]}`: the discrete
//! model `x(k+1) = G x(k) + H u(k)` (19a) (n x n, n x m, n <= 8), the control weight `R > 0`
//! (m x m) and all `n` desired closed-loop eigenvalues (reals with `im = 0`, both members of
//! each complex pair). Output: `{"Q", "P", "F", "achieved_poles"}`: the state weight `Q >= 0`,
//! the Riccati solution `P` of (23d), the gain `F` of (23b) (`u = -F x`) and `eig(G - HF)` in
//! the order of the request. Matrices are arrays of rows. An infeasible request is a
//! [`PlaceError`] naming the condition that fails.

pub use crate::place::PlaceError;
use crate::place::{self, C64};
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
