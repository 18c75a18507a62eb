//! `controller dlq --problem p.json`: the digital optimal regulator of a constant system, from
//! and to JSON, for any size the bus carries (n <= 8 states, m <= 4 inputs).
//!
//! Input: `{"A": [[..]], "B": [[..]], "Q": [[..]], "R": [[..]], "T": seconds}`, optionally
//! `"N"` (a horizon in intervals) with `"S_N"` (the terminal weight, zero when absent).
//! Output: `{"Phi", "Gamma", "Qk", "Mk", "Rk", "F", "S", "eigenvalues"}` with `F` the
//! steady-state gain (`u_k = -F x_k`), `S` its Riccati solution and `eigenvalues` the closed
//! loop's (`[re, im]` each, by decreasing modulus, as `dlqr`'s `E`), and `"gains"`
//! (`F_0..F_{N-1}`) when `N` is given. Matrices are arrays of rows. `"T"` (and
//! `"input_delay_s"`) take a number of seconds or a duration string such as `"100ms"`.
//!
//! With `"input_delay_s"` (`0 <= tau < T`: the input computed from `x_k` acts from
//! `t_k + tau`, [`design::dlq::delay`]) the design is that of `z_k = [x_k; u_{k-1}]`: `F`
//! (m x (n+m), `u_k = -F z_k`, its first n columns `K_x`, its last m `K_u`), `gains` and `S`
//! ((n+m) x (n+m)) are those of `z`, and so are `Qk` ((n+m) x (n+m)), `Mk` ((n+m) x m) and `Rk`
//! (the interval's cost split at `tau`); `Phi` and `Gamma` stay the plant's `e^{A T}` and
//! undelayed `Gamma`, and `"Gamma0"` (the new input's, over `[tau, T)`) and `"Gamma1"` (the old
//! input's, over `[0, tau)`) are added: `x_{k+1} = Phi x_k + Gamma0 u_k + Gamma1 u_{k-1}`. `S_N`
//! stays n x n (the terminal cost of `x_N`). The predictor (`L`, `P`) does not depend on the
//! input delay. Without `"input_delay_s"` the output is exactly the undelayed one.

use design::dlq::{self, DlqError, delay};
use nalgebra::SMatrix;
use serde::{Deserialize, Serialize};

type Rows = Vec<Vec<f64>>;

/// The largest JSON problem file `dlq` and `place` read, 1 MiB: a problem is a few matrices of
/// at most 8 x 8 (a few kB). Checked on the file's size before it is read.
pub const MAX_PROBLEM_BYTES: u64 = 1 << 20;

/// The longest horizon `"N"` of a `dlq` problem, 100 000 intervals (100 s at 1 kHz): the design
/// holds an interval's discretization, gain and Riccati solution for each (about 2.5 kB at
/// n = 8, m = 4: 250 MB at the bound) and prints N gains. Checked before anything is allocated.
pub const MAX_DLQ_HORIZON: usize = 100_000;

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
    /// The sampling period: seconds, or a duration such as `"100ms"`.
    #[serde(rename = "T", deserialize_with = "de_seconds")]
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
    /// The input delay `tau` in seconds (or a duration such as `"80us"`), `0 <= tau < T`.
    #[serde(default, deserialize_with = "de_opt_seconds")]
    pub input_delay_s: Option<f64>,
}

/// A time as a number of seconds or a duration string.
#[derive(Deserialize)]
#[serde(untagged)]
enum Seconds {
    Number(f64),
    Text(String),
}

impl Seconds {
    fn value<E: serde::de::Error>(self) -> Result<f64, E> {
        match self {
            Seconds::Number(v) => Ok(v),
            Seconds::Text(t) => humantime::parse_duration(t.trim())
                .map(|d| d.as_secs_f64())
                .map_err(|e| {
                    E::custom(format!(
                        "invalid duration {t:?}: {e} (a number of seconds, or e.g. \"100ms\")"
                    ))
                }),
        }
    }
}

fn de_seconds<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Seconds::deserialize(d)?.value()
}

fn de_opt_seconds<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    Option::<Seconds>::deserialize(d)?
        .map(Seconds::value)
        .transpose()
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
    /// The closed loop's eigenvalues under the steady-state gain, `[re, im]` by decreasing
    /// modulus (as `dlqr`'s `E`): of `Phi - Gamma F`, with an input delay of the augmented
    /// `[[Phi, Gamma1], [0, 0]] - [Gamma0; I] F` (n + m of them).
    pub eigenvalues: Vec<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gains: Option<Vec<Rows>>,
    /// The steady-state one-step predictor gain `H` of (26a) (n x p), when `C` is given.
    #[serde(rename = "L", skip_serializing_if = "Option::is_none")]
    pub l: Option<Rows>,
    /// Its error covariance `P` (n x n).
    #[serde(rename = "P", skip_serializing_if = "Option::is_none")]
    pub p: Option<Rows>,
    /// With an input delay: the new input's `Gamma0` (n x m).
    #[serde(rename = "Gamma0", skip_serializing_if = "Option::is_none")]
    pub gamma0: Option<Rows>,
    /// With an input delay: the old input's `Gamma1` (n x m).
    #[serde(rename = "Gamma1", skip_serializing_if = "Option::is_none")]
    pub gamma1: Option<Rows>,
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
    if let Some(n) = p.n
        && n > MAX_DLQ_HORIZON
    {
        return Err(shape(
            "N",
            format!("{n} intervals is more than the {MAX_DLQ_HORIZON} a dlq problem may have"),
        ));
    }
    if let Some(tau) = p.input_delay_s {
        // A bad T is the period's error (from the discretization).
        if p.t.is_finite() && p.t > 0.0 && !(tau.is_finite() && tau >= 0.0 && tau < p.t) {
            return Err(shape(
                "input_delay_s",
                format!("must be in [0, T) = [0, {}) s, got {tau}", p.t),
            ));
        }
    }
    macro_rules! sizes {
        ($( ($nn:literal, $mm:literal) ),*) => {
            match (n, m) {
                $( ($nn, $mm) => solve_sized::<$nn, $mm, { $nn + $mm }>(p), )*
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

/// `NZ = N + M`: the size of `[x_k; u_{k-1}]` with an input delay.
fn solve_sized<const N: usize, const M: usize, const NZ: usize>(
    p: &Problem,
) -> Result<Solution, ProblemError> {
    let d = dlq::discretize_lti::<N, M>(&to_s(&p.a), &to_s(&p.b), &to_s(&p.q), &to_s(&p.r), p.t)?;
    let mut out = match p.input_delay_s {
        None => regulator_of(p, &d)?,
        Some(tau) => regulator_delayed_of::<N, M, NZ>(p, tau)?,
    };
    (out.l, out.p) = predictor_of(p, &d)?;
    Ok(out)
}

/// The undelayed regulator; `L`, `P` left empty.
fn regulator_of<const N: usize, const M: usize>(
    p: &Problem,
    d: &dlq::Discretized<N, M>,
) -> Result<Solution, ProblemError> {
    let (f, s) = dlq::regulator_steady(d)?;
    let gains = match p.n {
        None => None,
        Some(horizon) => {
            let s_n = p.s_n.as_ref().map_or_else(SMatrix::zeros, to_s);
            let (g, _) = dlq::regulator(&vec![*d; horizon], &s_n)?;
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
        eigenvalues: eigenvalues(&(d.phi - d.gamma * f)),
        gains,
        l: None,
        p: None,
        gamma0: None,
        gamma1: None,
    })
}

/// The regulator of `[x_k; u_{k-1}]` with the input delay `tau`; `L`, `P` left empty.
fn regulator_delayed_of<const N: usize, const M: usize, const NZ: usize>(
    p: &Problem,
    tau: f64,
) -> Result<Solution, ProblemError> {
    let d = delay::discretize_lti_delayed::<N, M>(
        &to_s(&p.a),
        &to_s(&p.b),
        &to_s(&p.q),
        &to_s(&p.r),
        p.t,
        tau,
    )?;
    let (f, s) = delay::regulator_delayed_steady::<N, M, NZ>(&d)?;
    let gains = match p.n {
        None => None,
        Some(horizon) => {
            let s_n = p.s_n.as_ref().map_or_else(SMatrix::zeros, to_s);
            let (g, _) = delay::regulator_delayed::<N, M, NZ>(&vec![d; horizon], &s_n)?;
            Some(g.iter().map(rows).collect())
        }
    };
    let aug = d.augmented::<NZ>();
    Ok(Solution {
        phi: rows(&d.phi),
        gamma: rows(&d.gamma),
        qk: rows(&aug.qk),
        mk: rows(&aug.mk),
        rk: rows(&aug.rk),
        f: rows(&f),
        s: rows(&s),
        eigenvalues: eigenvalues(&(aug.phi - aug.gamma * f)),
        gains,
        l: None,
        p: None,
        gamma0: Some(rows(&d.gamma0)),
        gamma1: Some(rows(&d.gamma1)),
    })
}

/// The eigenvalues of `a`, `[re, im]` by decreasing modulus (then decreasing real part, then
/// decreasing imaginary part).
fn eigenvalues<const K: usize>(a: &SMatrix<f64, K, K>) -> Vec<[f64; 2]> {
    let d = nalgebra::DMatrix::from_fn(K, K, |i, j| a[(i, j)]);
    let mut e: Vec<[f64; 2]> = d
        .complex_eigenvalues()
        .iter()
        .map(|z| [z.re, z.im])
        .collect();
    let modulus = |z: &[f64; 2]| z[0].hypot(z[1]);
    e.sort_by(|a, b| {
        modulus(b)
            .total_cmp(&modulus(a))
            .then(b[0].total_cmp(&a[0]))
            .then(b[1].total_cmp(&a[1]))
    });
    e
}

/// The steady-state predictor gain `L` and its covariance `P`, when `C`, `Xi`, `Theta` are
/// given.
type Predictor = (Option<Rows>, Option<Rows>);

fn predictor_of<const N: usize, const M: usize>(
    p: &Problem,
    d: &dlq::Discretized<N, M>,
) -> Result<Predictor, ProblemError> {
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
    Ok((l, pcov))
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

    /// The closed loop's eigenvalues are those of `Phi - Gamma F`: for a scalar system the one
    /// number `e^(aT) - Gamma F`, for the double integrator the roots of
    /// `z^2 - tr z + det` of its 2x2 closed loop; inside the unit circle. A duration string
    /// for `T` is the same problem.
    #[test]
    fn the_closed_loop_eigenvalues_are_returned_as_dlqr_does() {
        let s = solve(&problem(
            r#"{"A": [[-1]], "B": [[1]], "Q": [[1]], "R": [[1]], "T": 0.5}"#,
        ))
        .unwrap();
        let expected = s.phi[0][0] - s.gamma[0][0] * s.f[0][0];
        assert_eq!(s.eigenvalues.len(), 1);
        assert!((s.eigenvalues[0][0] - expected).abs() < 1e-14 && s.eigenvalues[0][1] == 0.0);
        let text = r#"{"A": [[0,1],[0,0]], "B": [[0],[1]], "Q": [[1,0],[0,0.1]], "R": [[0.01]], "T": 0.1}"#;
        let s = solve(&problem(text)).unwrap();
        let acl = |i: usize, j: usize| s.phi[i][j] - s.gamma[i][0] * s.f[0][j];
        let (tr, det) = (
            acl(0, 0) + acl(1, 1),
            acl(0, 0) * acl(1, 1) - acl(0, 1) * acl(1, 0),
        );
        let disc = tr * tr - 4.0 * det;
        let roots: Vec<[f64; 2]> = if disc >= 0.0 {
            vec![
                [(tr + disc.sqrt()) / 2.0, 0.0],
                [(tr - disc.sqrt()) / 2.0, 0.0],
            ]
        } else {
            vec![
                [tr / 2.0, (-disc).sqrt() / 2.0],
                [tr / 2.0, -(-disc).sqrt() / 2.0],
            ]
        };
        for (e, r) in s.eigenvalues.iter().zip(&roots) {
            assert!(
                (e[0] - r[0]).abs() < 1e-12 && (e[1] - r[1]).abs() < 1e-12,
                "{:?} {roots:?}",
                s.eigenvalues
            );
        }
        assert!(s.eigenvalues.iter().all(|z| z[0].hypot(z[1]) < 1.0));
        let with_string = solve(&problem(&text.replace("\"T\": 0.1", "\"T\": \"100ms\""))).unwrap();
        assert_eq!(with_string, s);
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["eigenvalues"].as_array().unwrap().len(), 2);
        // With an input delay: n + m eigenvalues of the augmented loop, stable too.
        let delayed = solve(&problem(
            &text.replace("\"T\": 0.1", "\"T\": 0.1, \"input_delay_s\": \"20ms\""),
        ))
        .unwrap();
        assert_eq!(delayed.eigenvalues.len(), 3);
        assert!(delayed.eigenvalues.iter().all(|z| z[0].hypot(z[1]) < 1.0));
        let err = serde_json::from_str::<Problem>(&text.replace("\"T\": 0.1", "\"T\": \"soon\""))
            .unwrap_err();
        assert!(
            err.to_string().contains("invalid duration \"soon\""),
            "{err}"
        );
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

    const P1: &str = r#"{"A": [[-1]], "B": [[1]], "Q": [[1]], "R": [[1]], "T": 0.5}"#;
    const G1: &str = r#"{"Phi":[[0.6065306597126334]],"Gamma":[[0.3934693402873666]],"Qk":[[0.31606027941427883]],"Mk":[[0.07740906087308773]],"Rk":[[0.5291215988395457]],"F":[[0.2979051311312121]],"S":[[0.4166568035157852]]}"#;
    const P2: &str = r#"{"A": [[0,1],[0,0]], "B": [[0],[1]], "Q": [[1,0],[0,0.1]], "R": [[0.01]], "T": 0.1, "N": 3, "S_N": [[1,0],[0,1]], "C": [[1,0]], "Xi": [[0,0],[0,1]], "Theta": [[0.01]]}"#;
    const G2: &str = r#"{"Phi":[[1.0,0.1],[0.0,1.0]],"Gamma":[[0.005000000000000001],[0.1]],"Qk":[[0.1,0.005000000000000001],[0.005000000000000001,0.010333333333333337]],"Mk":[[0.0001666666666666667],[0.0005125000000000002]],"Rk":[[0.0010338333333333334]],"F":[[7.665296221129769,4.605026499166554]],"S":[[0.5507630189779167,0.10125328487018392],[0.10125328487018392,0.0553075956740608]],"gains":[[[9.166777323056165,5.065981938866885]],[[5.456221766823461,5.580556541209479]],[[0.46719816737751124,9.13410094494597]]],"L":[[0.7610064196629692],[2.1247879256588664]],"P":[[0.01214974957537513,0.04706352045412467],[0.04706352045412467,0.3081564119752698]]}"#;

    /// What `controller dlq` printed for these problems before the input delay existed (the
    /// no-delay output is a contract: the same fields, the same numbers; extended since by
    /// `eigenvalues` only).
    #[test]
    fn without_input_delay_the_output_is_unchanged() {
        for (json, golden) in [(P1, G1), (P2, G2)] {
            let out = serde_json::to_value(solve(&problem(json)).unwrap()).unwrap();
            let golden: serde_json::Value = serde_json::from_str(golden).unwrap();
            let (out, golden) = (out.as_object().unwrap(), golden.as_object().unwrap());
            for (key, value) in golden {
                assert_eq!(
                    serde_json::to_string(&out[key]).unwrap(),
                    serde_json::to_string(value).unwrap(),
                    "{json}: {key}"
                );
            }
            let added: Vec<&String> = out.keys().filter(|k| !golden.contains_key(*k)).collect();
            assert_eq!(added, ["eigenvalues"], "{json}");
        }
    }

    #[test]
    fn input_delay_s_outside_zero_to_t_is_refused_naming_the_field() {
        for tau in ["-0.001", "0.1", "0.25", "1e300"] {
            let json = format!(
                r#"{{"A": [[0,1],[0,0]], "B": [[0],[1]], "Q": [[1,0],[0,0]], "R": [[0.1]], "T": 0.1, "input_delay_s": {tau}}}"#
            );
            let e = solve(&problem(&json)).unwrap_err().to_string();
            assert!(
                e.contains("input_delay_s") && e.contains("[0, T)"),
                "{tau}: {e}"
            );
        }
        // A bad period is still the period's error.
        let e = solve(&problem(
            r#"{"A": [[0]], "B": [[1]], "Q": [[1]], "R": [[1]], "T": -1, "input_delay_s": 0}"#,
        ))
        .unwrap_err();
        assert!(e.to_string().contains("period"), "{e}");
    }

    #[test]
    fn with_input_delay_the_design_is_that_of_the_state_and_the_previous_input() {
        // The X-Y table's linear part, n = 4, m = 2: F is 2 x 6.
        let base = r#""A": [[0,0,1,0],[0,0,0,1],[0,0,-2,0],[0,0,0,-3]],
            "B": [[0,0],[0,0],[5,0],[0,4]], "Q": [[1,0,0,0],[0,1,0,0],[0,0,0,0],[0,0,0,0]],
            "R": [[0,0],[0,0]], "T": 0.1, "N": 12, "S_N": [[3,0,0,0],[0,3,0,0],[0,0,1,0],[0,0,0,1]],
            "C": [[1,0,0,0],[0,1,0,0]], "Xi": [[0,0,0,0],[0,0,0,0],[0,0,1,0],[0,0,0,1]],
            "Theta": [[1e-4,0],[0,1e-4]]"#;
        let undelayed = solve(&problem(&format!("{{{base}}}"))).unwrap();
        let delayed = solve(&problem(&format!("{{{base}, \"input_delay_s\": 0.04}}"))).unwrap();
        let shape = |m: &Rows| (m.len(), m[0].len());
        assert_eq!(shape(&delayed.f), (2, 6));
        assert_eq!(shape(&delayed.s), (6, 6));
        assert_eq!(shape(&delayed.qk), (6, 6));
        assert_eq!(shape(&delayed.mk), (6, 2));
        assert_eq!(shape(&delayed.rk), (2, 2));
        let gains = delayed.gains.as_ref().unwrap();
        assert_eq!(gains.len(), 12);
        assert!(gains.iter().all(|g| shape(g) == (2, 6)));
        // Going backwards the finite-horizon gains settle on the steady-state one.
        let f_max = delayed
            .f
            .iter()
            .flatten()
            .fold(0.0f64, |a, v| a.max(v.abs()));
        for (g, f) in gains[0].iter().flatten().zip(delayed.f.iter().flatten()) {
            assert!((g - f).abs() < 1e-6 * f_max, "{g} vs {f}");
        }
        // The plant's matrices, and Gamma0 + Gamma1 = Gamma.
        assert_eq!(
            (&delayed.phi, &delayed.gamma),
            (&undelayed.phi, &undelayed.gamma)
        );
        let (g0, g1) = (delayed.gamma0.unwrap(), delayed.gamma1.unwrap());
        assert_eq!((shape(&g0), shape(&g1)), ((4, 2), (4, 2)));
        for i in 0..4 {
            for j in 0..2 {
                let sum = g0[i][j] + g1[i][j];
                assert!((sum - delayed.gamma[i][j]).abs() < 1e-15, "{sum}");
            }
        }
        // The delay is felt: K_u is not zero. The predictor does not depend on it.
        assert!(
            delayed
                .f
                .iter()
                .any(|row| row[4..].iter().any(|v| v.abs() > 1e-3))
        );
        assert_eq!((&delayed.l, &delayed.p), (&undelayed.l, &undelayed.p));
        // The JSON: the old names and the two new ones.
        let json = serde_json::to_value(problem_solution(&format!(
            "{{{base}, \"input_delay_s\": 0.04}}"
        )))
        .unwrap();
        for key in [
            "Phi", "Gamma", "Qk", "Mk", "Rk", "F", "S", "gains", "L", "P", "Gamma0", "Gamma1",
        ] {
            assert!(json.get(key).is_some(), "{key} missing");
        }
        assert_eq!(json["F"][0].as_array().unwrap().len(), 6);
    }

    #[test]
    fn input_delay_zero_gives_the_undelayed_gains_with_zero_k_u() {
        let base = r#""A": [[0,1],[-4,-0.1]], "B": [[0],[1]], "Q": [[1,0],[0,0.1]],
            "R": [[0.01]], "T": 0.2, "N": 8, "S_N": [[1,0],[0,1]]"#;
        let undelayed = solve(&problem(&format!("{{{base}}}"))).unwrap();
        let zero = solve(&problem(&format!("{{{base}, \"input_delay_s\": 0}}"))).unwrap();
        assert_eq!(
            zero.f,
            vec![vec![undelayed.f[0][0], undelayed.f[0][1], 0.0]]
        );
        for (g, g0) in zero
            .gains
            .unwrap()
            .iter()
            .zip(undelayed.gains.unwrap().iter())
        {
            assert_eq!(g[0][..2], g0[0][..]);
            assert_eq!(g[0][2], 0.0);
        }
        for i in 0..3 {
            for j in 0..3 {
                let expect = if i < 2 && j < 2 {
                    undelayed.s[i][j]
                } else {
                    0.0
                };
                assert_eq!(zero.s[i][j], expect);
            }
        }
        assert_eq!(zero.gamma0.unwrap(), undelayed.gamma);
        assert_eq!(zero.gamma1.unwrap(), vec![vec![0.0], vec![0.0]]);
    }

    fn problem_solution(json: &str) -> Solution {
        solve(&problem(json)).unwrap()
    }

    /// N = 1e12 and 2^61 (an abort on a 104 TB allocation and a capacity overflow before the
    /// bound) are refused naming the field and the bound, before anything is allocated.
    #[test]
    fn a_horizon_beyond_the_bound_is_refused_before_it_is_allocated() {
        let base = r#""A": [[0, 1], [0, 0]], "B": [[0], [1]], "Q": [[1, 0], [0, 1]], "R": [[1]], "T": 0.1"#;
        for n in [
            1_000_000_000_000usize,
            1 << 61,
            usize::MAX,
            MAX_DLQ_HORIZON + 1,
        ] {
            let err = solve(&problem(&format!("{{{base}, \"N\": {n}}}"))).unwrap_err();
            assert_eq!(
                err.to_string(),
                format!("N: {n} intervals is more than the 100000 a dlq problem may have")
            );
        }
        let s = solve(&problem(&format!("{{{base}, \"N\": 2}}"))).unwrap();
        assert_eq!(s.gains.unwrap().len(), 2);
    }
}
