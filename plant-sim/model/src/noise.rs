//! Noise of the plant: additive white system noise and measurement noise, from a seeded
//! generator (ChaCha8 from `rand_chacha`, normal deviates from `rand_distr`): the same seed gives
//! the same run.
//!
//! - System noise `x' = f(x, u) + w`, `w` white with intensity `Xi` (thesis [5], [42]): over an
//!   integration step of length `h` the state receives the increment `L e sqrt(h)` with
//!   `L L^T = Xi` and `e ~ N(0, I)`, so the increment's covariance is `Xi h` and the statistics
//!   of the run do not depend on the step (Euler-Maruyama for additive noise, on top of the RK4
//!   step of the deterministic part). This needs a fixed-step integrator; an adaptive one would
//!   take its step-size decisions on noise (the thesis, LQG chapter), so the configuration refuses
//!   noise with it.
//! - Measurement noise `v ~ N(0, Theta)` ([6], [43]-[44]) on each sample's outputs.

use nalgebra::{DMatrix, SMatrix, SVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Why a covariance matrix cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CovarianceError {
    #[error("has {rows} rows, expected {n}")]
    Rows { rows: usize, n: usize },
    #[error("row {row} has {cols} entries, expected {n}")]
    Cols { row: usize, cols: usize, n: usize },
    #[error("entry [{row}][{col}] is not finite")]
    NonFinite { row: usize, col: usize },
    #[error("is not symmetric: [{row}][{col}] = {a} but [{col}][{row}] = {b}")]
    NotSymmetric {
        row: usize,
        col: usize,
        a: f64,
        b: f64,
    },
    #[error("is not positive semidefinite: it has the eigenvalue {eigenvalue}")]
    Indefinite { eigenvalue: f64 },
}

/// A zero-mean Gaussian of dimension `N` with a given covariance, drawn as `L e`.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian<const N: usize> {
    /// `L` with `L L^T = covariance` (from the symmetric eigendecomposition, so a semidefinite
    /// covariance, e.g. with zero rows, is fine).
    pub factor: SMatrix<f64, N, N>,
}

impl<const N: usize> Gaussian<N> {
    /// From a covariance of dimension `n <= N` (rows as written in a config); the remaining
    /// `N - n` components get no noise (states a wrapper added, such as backlash).
    pub fn from_rows(rows: &[Vec<f64>], n: usize) -> Result<Self, CovarianceError> {
        if rows.len() != n {
            return Err(CovarianceError::Rows {
                rows: rows.len(),
                n,
            });
        }
        for (r, row) in rows.iter().enumerate() {
            if row.len() != n {
                return Err(CovarianceError::Cols {
                    row: r,
                    cols: row.len(),
                    n,
                });
            }
            if let Some(c) = row.iter().position(|v| !v.is_finite()) {
                return Err(CovarianceError::NonFinite { row: r, col: c });
            }
        }
        let scale = rows
            .iter()
            .flatten()
            .fold(0.0f64, |m, v| m.max(v.abs()))
            .max(f64::MIN_POSITIVE);
        for (r, row) in rows.iter().enumerate() {
            for (c, &a) in row.iter().enumerate().take(r) {
                let b = rows[c][r];
                if (a - b).abs() > 1e-12 * scale {
                    return Err(CovarianceError::NotSymmetric {
                        row: r,
                        col: c,
                        a,
                        b,
                    });
                }
            }
        }
        let m = DMatrix::from_fn(n, n, |r, c| rows[r][c]);
        let eig = m.symmetric_eigen();
        let mut factor = SMatrix::<f64, N, N>::zeros();
        for k in 0..n {
            let lambda = eig.eigenvalues[k];
            if lambda < -1e-12 * scale {
                return Err(CovarianceError::Indefinite { eigenvalue: lambda });
            }
            let s = lambda.max(0.0).sqrt();
            for r in 0..n {
                factor[(r, k)] = eig.eigenvectors[(r, k)] * s;
            }
        }
        Ok(Self { factor })
    }

    /// One draw, scaled by `scale` (`sqrt(h)` for a system-noise increment).
    pub fn draw(&self, rng: &mut ChaCha8Rng, scale: f64) -> SVector<f64, N> {
        let e = SVector::<f64, N>::from_fn(|_, _| StandardNormal.sample(rng));
        self.factor * e * scale
    }
}

/// The generator of a plant run.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// The generator of realization `stream` of `seed`: ChaCha8's independent stream `stream` of the
/// key [`rng`] makes from `seed` (stream 0 is [`rng`]'s own sequence).
pub fn rng_stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix2;

    fn sample_covariance<const N: usize>(draws: &[SVector<f64, N>]) -> SMatrix<f64, N, N> {
        let n = draws.len() as f64;
        let mean = draws.iter().fold(SVector::zeros(), |a, d| a + d) / n;
        draws.iter().fold(SMatrix::zeros(), |a, d| {
            a + (d - mean) * (d - mean).transpose()
        }) / (n - 1.0)
    }

    #[test]
    fn draws_have_the_configured_covariance() {
        let rows = vec![vec![0.25, 0.1], vec![0.1, 0.5]];
        let g = Gaussian::<2>::from_rows(&rows, 2).unwrap();
        let mut r = rng(42);
        let draws: Vec<_> = (0..200_000).map(|_| g.draw(&mut r, 1.0)).collect();
        let c = sample_covariance(&draws);
        let want = Matrix2::new(0.25, 0.1, 0.1, 0.5);
        // Sampling error of a covariance entry ~ sqrt(2/n) * sigma^2: about 0.003 here.
        assert!((c - want).amax() < 0.01, "sample covariance {c} vs {want}");
    }

    #[test]
    fn a_semidefinite_covariance_is_fine_and_a_bad_one_is_refused() {
        let g = Gaussian::<3>::from_rows(&[vec![0.0, 0.0], vec![0.0, 2.0]], 2).unwrap();
        let mut r = rng(1);
        let d = g.draw(&mut r, 1.0);
        assert_eq!(d[0], 0.0);
        assert_eq!(
            d[2], 0.0,
            "components beyond the configured ones get no noise"
        );
        assert_ne!(d[1], 0.0);
        let bad = |rows: &[Vec<f64>]| Gaussian::<2>::from_rows(rows, 2).unwrap_err().to_string();
        assert!(bad(&[vec![1.0, 0.5], vec![0.4, 1.0]]).contains("not symmetric"));
        assert!(bad(&[vec![1.0, 2.0], vec![2.0, 1.0]]).contains("positive semidefinite"));
        assert!(bad(&[vec![1.0, 0.0]]).contains("rows"));
        assert!(bad(&[vec![1.0, f64::NAN], vec![0.0, 1.0]]).contains("not finite"));
    }

    #[test]
    fn one_seed_repeats_and_two_seeds_differ() {
        let g = Gaussian::<2>::from_rows(&[vec![1.0, 0.0], vec![0.0, 1.0]], 2).unwrap();
        let run = |seed| {
            let mut r = rng(seed);
            (0..10).map(|_| g.draw(&mut r, 1.0)).collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }

    #[test]
    fn stream_zero_is_the_seed_s_own_sequence_and_other_streams_are_uncorrelated() {
        let g = Gaussian::<1>::from_rows(&[vec![1.0]], 1).unwrap();
        let draws = |mut r: ChaCha8Rng| {
            (0..20_000)
                .map(|_| g.draw(&mut r, 1.0)[0])
                .collect::<Vec<_>>()
        };
        assert_eq!(draws(rng_stream(7, 0)), draws(rng(7)));
        let (a, b) = (draws(rng_stream(7, 1)), draws(rng_stream(7, 2)));
        assert_ne!(a, b);
        // The correlation of independent streams: about N(0, 1/n), |r| < 0.03 at 4 sigma.
        let n = a.len() as f64;
        let corr = a.iter().zip(&b).map(|(x, y)| x * y).sum::<f64>() / n;
        assert!(corr.abs() < 0.03, "streams 1 and 2 correlate: {corr}");
    }
}
