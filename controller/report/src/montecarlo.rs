//! The statistics of `controller montecarlo`: N realizations of one scenario (the plant's noise
//! and initial state drawn per realization) reduced, per state and per sampling instant, to the
//! mean, the standard deviation and the 5/50/95 % percentiles of the tracking error
//! `x_true - x_ref`, the same at the end of the motion and of each realization's largest
//! `|x_true - x_ref|` over the motion; for an estimator in the loop (LQG) the sample covariance
//! of the estimation error `x^ - x_true` beside the predictor's covariance `P_k` the design
//! assumed. And the envelope figure. Pure: the realizations come from the caller.
//!
//! Percentiles are the linear interpolation between order statistics (Hyndman and Fan's type 7,
//! numpy's default); standard deviations and covariances are the unbiased sample ones (divided
//! by `n - 1`).

use crate::plot::{Line, LinePanel, LineStyle, PlotError, lines_png};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One realization's record on the scenario's sampling instants (row `i` at `t_s[i]` of the
/// [`Sampled`] it belongs to), `n` values per row, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Realization {
    /// `x_true - x_ref` at each instant.
    pub tracking_error: Vec<f64>,
    /// With an estimator in the loop: `x^ - x_true`, the estimate the tick used.
    pub estimation_error: Option<Vec<f64>>,
}

/// The realizations of one scenario on their common instants.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampled {
    /// The sampling instants, s (motion time: 0 at the motion's start).
    pub t_s: Vec<f64>,
    /// Index into `t_s` of the end of the motion (the sample at `t_f`).
    pub end: usize,
    /// The states' names and units.
    pub states: Vec<(String, String)>,
    pub runs: Vec<Realization>,
    /// With an estimator: `P_k` at each instant, `n x n` row-major per row (the last one held
    /// past the motion's end).
    pub predictor_covariance: Option<Vec<f64>>,
}

/// Mean, standard deviation and percentiles of one quantity over the realizations.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Spread {
    pub mean: f64,
    pub sd: f64,
    pub p5: f64,
    pub p50: f64,
    pub p95: f64,
}

/// One state's tracking error over time (one entry per instant) and its spread at the end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateSeries {
    pub state: String,
    pub unit: String,
    pub mean: Vec<f64>,
    pub sd: Vec<f64>,
    pub p5: Vec<f64>,
    pub p50: Vec<f64>,
    pub p95: Vec<f64>,
    /// At the end of the motion (`t_f`).
    pub at_end: Spread,
    /// Of each realization's largest `|x_true - x_ref|` over the motion (`0 <= t <= t_f`).
    pub max_abs_over_motion: Spread,
}

/// The estimation error beside the predictor's covariance, per instant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Estimation {
    /// Per state: the sample mean of `x^ - x_true` at each instant.
    pub mean: Vec<Vec<f64>>,
    /// Per state: `sqrt(P_k[i][i])`, the standard deviation the predictor assumes.
    pub predictor_sd: Vec<Vec<f64>>,
    /// Per state: the sample standard deviation of `x^ - x_true`.
    pub sample_sd: Vec<Vec<f64>>,
    /// Per instant, `n x n` row-major: `P_k`.
    pub predictor_covariance: Vec<Vec<f64>>,
    /// Per instant, `n x n` row-major: the sample covariance of `x^ - x_true`.
    pub sample_covariance: Vec<Vec<f64>>,
    /// Per state, over the motion's instants: the median of sample variance / `P_k[i][i]` (1
    /// where the linearized predictor's covariance is the estimator's true one).
    pub median_variance_ratio: Vec<f64>,
}

/// The statistics of a Monte Carlo run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Statistics {
    /// Realizations the statistics are over.
    pub runs: usize,
    pub t_s: Vec<f64>,
    /// The motion's end, s.
    pub t_final_s: f64,
    pub tracking_error: Vec<StateSeries>,
    pub estimation: Option<Estimation>,
}

/// Why the realizations cannot be reduced.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    #[error("{0} realizations: the statistics need at least 2")]
    TooFew(usize),
    #[error(
        "realization {run} has {found} values, expected {expected} ({rows} instants x {n} states)"
    )]
    Shape {
        run: usize,
        found: usize,
        expected: usize,
        rows: usize,
        n: usize,
    },
    #[error(
        "realization {run} has no estimation error but the scenario has an estimator (or the other way round)"
    )]
    Estimator { run: usize },
    #[error("the end of the motion, instant {end}, is beyond the {rows} instants")]
    End { end: usize, rows: usize },
}

/// The type-7 quantile `q` of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The spread of `values` (at least 2; sorted in place).
fn spread(values: &mut [f64]) -> Spread {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    values.sort_by(f64::total_cmp);
    Spread {
        mean,
        sd: var.sqrt(),
        p5: quantile(values, 0.05),
        p50: quantile(values, 0.5),
        p95: quantile(values, 0.95),
    }
}

impl Sampled {
    /// The statistics over every realization.
    pub fn statistics(&self) -> Result<Statistics, StatsError> {
        let (rows, n, m) = (self.t_s.len(), self.states.len(), self.runs.len());
        if m < 2 {
            return Err(StatsError::TooFew(m));
        }
        if self.end >= rows {
            return Err(StatsError::End {
                end: self.end,
                rows,
            });
        }
        let expected = rows * n;
        for (run, r) in self.runs.iter().enumerate() {
            let shape = |found| StatsError::Shape {
                run,
                found,
                expected,
                rows,
                n,
            };
            if r.tracking_error.len() != expected {
                return Err(shape(r.tracking_error.len()));
            }
            match (&r.estimation_error, &self.predictor_covariance) {
                (Some(e), Some(_)) if e.len() != expected => return Err(shape(e.len())),
                (Some(_), Some(_)) | (None, None) => {}
                _ => return Err(StatsError::Estimator { run }),
            }
        }
        let mut column = vec![0.0; m];
        let tracking_error = (0..n)
            .map(|j| {
                let (name, unit) = self.states[j].clone();
                let mut s = StateSeries {
                    state: name,
                    unit,
                    mean: Vec::with_capacity(rows),
                    sd: Vec::with_capacity(rows),
                    p5: Vec::with_capacity(rows),
                    p50: Vec::with_capacity(rows),
                    p95: Vec::with_capacity(rows),
                    at_end: Spread::default(),
                    max_abs_over_motion: Spread::default(),
                };
                for i in 0..rows {
                    for (c, r) in column.iter_mut().zip(&self.runs) {
                        *c = r.tracking_error[i * n + j];
                    }
                    let sp = spread(&mut column);
                    if i == self.end {
                        s.at_end = sp;
                    }
                    s.mean.push(sp.mean);
                    s.sd.push(sp.sd);
                    s.p5.push(sp.p5);
                    s.p50.push(sp.p50);
                    s.p95.push(sp.p95);
                }
                for (c, r) in column.iter_mut().zip(&self.runs) {
                    *c = (0..=self.end)
                        .map(|i| r.tracking_error[i * n + j].abs())
                        .fold(0.0, f64::max);
                }
                s.max_abs_over_motion = spread(&mut column);
                s
            })
            .collect();
        let estimation = self
            .predictor_covariance
            .as_ref()
            .map(|p| self.estimation(p, rows, n));
        Ok(Statistics {
            runs: m,
            t_final_s: self.t_s[self.end],
            t_s: self.t_s.clone(),
            tracking_error,
            estimation,
        })
    }

    fn estimation(&self, p: &[f64], rows: usize, n: usize) -> Estimation {
        let m = self.runs.len() as f64;
        let err = |r: &Realization, i: usize, j: usize| {
            r.estimation_error.as_ref().map_or(0.0, |e| e[i * n + j])
        };
        let mut est = Estimation {
            mean: vec![Vec::with_capacity(rows); n],
            predictor_sd: vec![Vec::with_capacity(rows); n],
            sample_sd: vec![Vec::with_capacity(rows); n],
            predictor_covariance: Vec::with_capacity(rows),
            sample_covariance: Vec::with_capacity(rows),
            median_variance_ratio: Vec::with_capacity(n),
        };
        for i in 0..rows {
            let mean: Vec<f64> = (0..n)
                .map(|j| self.runs.iter().map(|r| err(r, i, j)).sum::<f64>() / m)
                .collect();
            let cov: Vec<f64> = (0..n * n)
                .map(|ab| {
                    let (a, b) = (ab / n, ab % n);
                    self.runs
                        .iter()
                        .map(|r| (err(r, i, a) - mean[a]) * (err(r, i, b) - mean[b]))
                        .sum::<f64>()
                        / (m - 1.0)
                })
                .collect();
            let pk = &p[i * n * n..(i + 1) * n * n];
            for j in 0..n {
                est.mean[j].push(mean[j]);
                est.sample_sd[j].push(cov[j * n + j].sqrt());
                est.predictor_sd[j].push(pk[j * n + j].max(0.0).sqrt());
            }
            est.predictor_covariance.push(pk.to_vec());
            est.sample_covariance.push(cov);
        }
        for j in 0..n {
            let mut ratios: Vec<f64> = (0..=self.end)
                .filter(|&i| est.predictor_sd[j][i] > 0.0)
                .map(|i| (est.sample_sd[j][i] / est.predictor_sd[j][i]).powi(2))
                .collect();
            ratios.sort_by(f64::total_cmp);
            est.median_variance_ratio.push(if ratios.is_empty() {
                f64::NAN
            } else {
                quantile(&ratios, 0.5)
            });
        }
        est
    }
}

impl Statistics {
    /// For a person: per state the tracking error's spread at the end and of its largest
    /// magnitude over the motion, and with an estimator the variance ratios.
    pub fn to_text(&self) -> String {
        let mut out = format!(
            "{} realizations; tracking error x_true - x_ref (mean, sd; 5/50/95 %):\n",
            self.runs
        );
        for s in &self.tracking_error {
            let e = &s.at_end;
            let x = &s.max_abs_over_motion;
            out.push_str(&format!(
                "  {:<4} at t_f = {:.3} s: {:+.3e} {u}, sd {:.3e} {u}; {:+.3e} / {:+.3e} / {:+.3e} {u}\n       \
                 max over the motion |e|: mean {:.3e} {u}; {:.3e} / {:.3e} / {:.3e} {u}\n",
                s.state,
                self.t_final_s,
                e.mean,
                e.sd,
                e.p5,
                e.p50,
                e.p95,
                x.mean,
                x.p5,
                x.p50,
                x.p95,
                u = s.unit,
            ));
        }
        if let Some(est) = &self.estimation {
            out.push_str(
                "estimation error x^ - x_true: sample variance / predictor's P_k[i][i], median over the motion:\n ",
            );
            for (s, r) in self.tracking_error.iter().zip(&est.median_variance_ratio) {
                out.push_str(&format!(" {} {r:.2}", s.state));
            }
            out.push('\n');
        }
        out
    }

    /// The envelope figure: per state the tracking error's mean, median and 5-95 % band over
    /// time; with an estimator a second row, the estimation error's sample standard deviation
    /// beside the predictor's `sqrt(P_k[i][i])`.
    pub fn envelope_png(&self, path: &Path) -> Result<(), PlotError> {
        let pts = |v: &[f64]| -> Vec<(f64, f64)> {
            self.t_s.iter().copied().zip(v.iter().copied()).collect()
        };
        let mut panels: Vec<LinePanel> = self
            .tracking_error
            .iter()
            .map(|s| LinePanel {
                title: format!("tracking error {} ({} runs)", s.state, self.runs),
                x_label: "t (s)".into(),
                y_label: format!("{} - ref ({})", s.state, s.unit),
                lines: vec![
                    Line {
                        label: "5 %".into(),
                        points: pts(&s.p5),
                        style: LineStyle::Dashed,
                        colour: 0,
                    },
                    Line {
                        label: "95 %".into(),
                        points: pts(&s.p95),
                        style: LineStyle::Dashed,
                        colour: 1,
                    },
                    Line {
                        label: "median".into(),
                        points: pts(&s.p50),
                        style: LineStyle::Thin,
                        colour: 5,
                    },
                    Line {
                        label: "mean".into(),
                        points: pts(&s.mean),
                        style: LineStyle::Solid,
                        colour: 2,
                    },
                ],
                bounds: vec![0.0],
                bound_label: String::new(),
            })
            .collect();
        if let Some(est) = &self.estimation {
            for (j, s) in self.tracking_error.iter().enumerate() {
                panels.push(LinePanel {
                    title: format!("estimation error {}: standard deviation", s.state),
                    x_label: "t (s)".into(),
                    y_label: format!("sd of {}^ - {} ({})", s.state, s.state, s.unit),
                    lines: vec![
                        Line {
                            label: "predictor sqrt(P_k)".into(),
                            points: pts(&est.predictor_sd[j]),
                            style: LineStyle::Dashed,
                            colour: 5,
                        },
                        Line {
                            label: "sample".into(),
                            points: pts(&est.sample_sd[j]),
                            style: LineStyle::Solid,
                            colour: 3,
                        },
                    ],
                    bounds: Vec::new(),
                    bound_label: String::new(),
                });
            }
        }
        let cols = self.tracking_error.len().clamp(1, 4);
        lines_png(path, &panels, cols, (420, 320))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn states(n: usize) -> Vec<(String, String)> {
        (0..n).map(|i| (format!("x{i}"), "m".to_string())).collect()
    }

    #[test]
    fn quantiles_are_numpy_s_linear_ones() {
        // numpy.percentile([1, 2, 3, 4, 10], [5, 50, 95]) = [1.2, 3.0, 8.8].
        let mut v = [10.0, 2.0, 4.0, 1.0, 3.0];
        let s = spread(&mut v);
        assert!((s.p5 - 1.2).abs() < 1e-12, "{s:?}");
        assert_eq!(s.p50, 3.0);
        assert!((s.p95 - 8.8).abs() < 1e-12, "{s:?}");
        assert_eq!(s.mean, 4.0);
        // Sample variance: (9 + 4 + 1 + 0 + 36) / 4 = 12.5.
        assert!((s.sd - 12.5f64.sqrt()).abs() < 1e-12);
    }

    /// Realizations whose errors are known functions of the realization index: the statistics
    /// are those of the index's values, computed independently here.
    #[test]
    fn the_statistics_are_per_instant_and_per_state() {
        let (rows, n, m) = (3usize, 2usize, 11usize);
        let runs: Vec<Realization> = (0..m)
            .map(|r| {
                let v = r as f64 - 5.0; // -5 ..= 5
                Realization {
                    tracking_error: (0..rows)
                        .flat_map(|i| [v * (i + 1) as f64, -2.0 * v + i as f64])
                        .collect(),
                    estimation_error: Some(
                        (0..rows)
                            .flat_map(|i| [v * 0.1, v * 0.2 * i as f64])
                            .collect(),
                    ),
                }
            })
            .collect();
        let p = (0..rows)
            .flat_map(|_| [0.11, 0.0, 0.0, 0.44])
            .collect::<Vec<f64>>();
        let s = Sampled {
            t_s: vec![0.0, 0.1, 0.2],
            end: 1,
            states: states(n),
            runs,
            predictor_covariance: Some(p),
        }
        .statistics()
        .unwrap();
        // -5..=5: mean 0, sample variance 110 / 10 = 11, 5 % = -4.5, 95 % = 4.5.
        let x0 = &s.tracking_error[0];
        assert_eq!(x0.mean[2], 0.0);
        assert!((x0.sd[2] - 3.0 * 11f64.sqrt()).abs() < 1e-12);
        assert!((x0.p5[2] + 13.5).abs() < 1e-12 && (x0.p95[2] - 13.5).abs() < 1e-12);
        let x1 = &s.tracking_error[1];
        assert!((x1.mean[1] - 1.0).abs() < 1e-12);
        assert!((x1.at_end.mean - 1.0).abs() < 1e-12, "{:?}", x1.at_end);
        assert_eq!(s.t_final_s, 0.1);
        // max over instants 0..=1 of |v (i + 1)| is 2 |v|: 10, 8, ..., 0, ..., 10 over the runs.
        assert!((x0.max_abs_over_motion.p50 - 6.0).abs() < 1e-12);
        assert!((x0.max_abs_over_motion.mean - 60.0 / 11.0).abs() < 1e-12);
        let e = s.estimation.unwrap();
        // sd of 0.1 v = 0.1 sqrt(11), against sqrt(0.11): the variance ratio is 1.
        assert!((e.sample_sd[0][0] - 0.1 * 11f64.sqrt()).abs() < 1e-12);
        assert!((e.predictor_sd[0][0] - 0.11f64.sqrt()).abs() < 1e-12);
        assert!((e.median_variance_ratio[0] - 1.0).abs() < 1e-12);
        // x1's error at instant 1 is 0.2 v (variance 0.44), at 0 it is 0: median of {0, 1}.
        assert!((e.median_variance_ratio[1] - 0.5).abs() < 1e-12);
        // The covariance of (0.1 v, 0.2 v) at instant 1: 0.02 * 11.
        assert!((e.sample_covariance[1][1] - 0.22).abs() < 1e-12);
        assert_eq!(e.predictor_covariance[2], vec![0.11, 0.0, 0.0, 0.44]);
    }

    #[test]
    fn bad_shapes_are_refused_naming_the_realization() {
        let good = Realization {
            tracking_error: vec![0.0; 4],
            estimation_error: None,
        };
        let mut s = Sampled {
            t_s: vec![0.0, 0.1],
            end: 1,
            states: states(2),
            runs: vec![good.clone(), good.clone()],
            predictor_covariance: None,
        };
        assert!(s.statistics().is_ok());
        s.runs[1].tracking_error.pop();
        let e = s.statistics().unwrap_err();
        assert!(
            e.to_string().starts_with("realization 1 has 3 values"),
            "{e}"
        );
        s.runs = vec![good.clone()];
        assert_eq!(s.statistics().unwrap_err(), StatsError::TooFew(1));
        s.runs = vec![good.clone(), good];
        s.predictor_covariance = Some(vec![0.0; 8]);
        assert_eq!(
            s.statistics().unwrap_err(),
            StatsError::Estimator { run: 0 }
        );
    }
}
