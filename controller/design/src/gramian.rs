//! The checks the LQG chapter's section 4 makes before a design: first-order controllability
//! and reconstructibility of the system linearized along the trajectory, over a window of
//! intervals of the digital (sampled, piecewise-constant input) system.
//!
//! **What the thesis asks.** Section 4 of the LQG chapter: if the linearized dynamics (7) are
//! *differentially uncontrollable* over `(t1, t2)`, "certain deviations `dx(t)` from the
//! trajectory cannot be controlled to zero within `(t1, t2)`", so the premise of the design
//! (the perturbations stay small) fails; if they are *differentially unreconstructible*,
//! "certain deviations `dx(t)` do not affect the measurements during `(t1, t2)`" and the
//! estimate becomes unreliable. For the digital controller of section 3 the properties are to be
//! reconsidered for sampled measurements and a piecewise-constant control, over a finite time
//! interval (the thesis leaves that open). This module is that finite-interval, digital
//! version: the properties of `x_{k+1} = Phi_k x_k + Gamma_k u_k`, `y_k = C_k x_k` over a
//! window `[k, k+W)` of `W` intervals.
//!
//! **Which Gramians (which end of the window).** Controllability in the thesis' sense is
//! control *to zero* of a deviation at the window's start, so its Gramian is referred to `t_k`:
//!
//! `W_c(k, k+W) = Phi(k+W, k)^-1 R(k, k+W) Phi(k+W, k)^-T`, with the reachability Gramian
//! `R(k, k+W) = sum_{j=k}^{k+W-1} Phi(k+W, j+1) Gamma_j Gamma_j' Phi(k+W, j+1)'`;
//!
//! `x_k' W_c^-1 x_k` is the least `sum_j |u_j|^2` that brings `x_k` to zero at `t_{k+W}`.
//! Reconstructibility (Kwakernaak and Sivan's, whose word the thesis uses) is the recovery of
//! the state at the window's *end* from the measurements over it, as the one-step predictor
//! [25]-[27] does (`y_k .. y_{k+W-1}` give `x_{k+W}`), so its Gramian is referred to `t_{k+W}`:
//!
//! `M_r(k, k+W) = Phi(k+W, k)^-T O(k, k+W) Phi(k+W, k)^-1`, with the observability Gramian
//! `O(k, k+W) = sum_{j=k}^{k+W-1} Phi(j, k)' C_j' C_j Phi(j, k)` (referred to `t_k`).
//!
//! A sampled continuous-time system has invertible `Phi_k = Phi(t_{k+1}, t_k)`, so each pair is
//! singular together (congruent matrices); their smallest singular values differ by the
//! conditioning of `Phi(k+W, k)`, and the referred ones are those with the meaning above. All
//! four are here ([`reachability`], [`observability`], [`controllability`],
//! [`reconstructibility`]). With an input delay `tau` ([`crate::dlq::delay`]) the interval's
//! input splits into `Gamma0_k u_k + Gamma1_k u_{k-1}` ([`Step::gamma`], [`Step::gamma1`]):
//! the reachability Gramian is then that of the inputs `u_k .. u_{k+W-1}` on `x_{k+W}`
//! (`u_{k-1}` is part of the state at `t_k`, held), computed by the recursion on the covariance
//! of `[x_j; u_{j-1}]`.
//!
//! **Scaling.** A singular value of a Gramian has the units of the states it mixes, so the
//! Gramians are those of the system in scaled variables `x~ = Dx^-1 x`, `u~ = Du^-1 u`,
//! `y~ = Dy^-1 y` (diagonal scales in each variable's SI unit, [`Scales`]). The designs
//! ([`crate::lqg`], [`crate::armdesign`], [`crate::design_checked`]) choose:
//! - controllability: `Dx` the deviation the regulator's weights call acceptable (Bryson's
//!   rule, [`bryson_scale`]: `1/sqrt(q_i)`, else `1/sqrt(h_i)`, else 1), `Du` the actuator
//!   bounds. Then `1/sigma_min(W_c)` is the largest `sum_j |u~_j|^2` (inputs as fractions of
//!   the bounds, summed over the window's intervals) needed to remove an acceptable-size
//!   deviation at `t_k` by `t_{k+W}`: `sigma_min >= 1` means every such deviation can be undone
//!   within the window at no more than the bounds' energy of one interval;
//! - reconstructibility (LQG): `Dx = sqrt(diag Sigma0)` (the initial-state standard deviations
//!   [41]), `Dy = sqrt(diag Theta)` (the measurement noise's [43]-[44]). Then `M_r` is the
//!   Fisher information of the window's measurements about `x~_{k+W}` and `1/sigma_min(M_r)`
//!   the largest variance of its least-squares reconstruction from them alone (no prior, no
//!   system noise) relative to `Sigma0`: `sigma_min >= 1` means the window's measurements fix
//!   every direction of the state at least as well as the prior does.
//!
//! A zero scale (a zero weight or variance) is replaced by 1 (the SI unit).
//!
//! **Refusal.** A window whose scaled Gramian has `sigma_min <= SINGULAR_RATIO * sigma_max`
//! (relative: [`SINGULAR_RATIO`] `= 1e-10`, some six orders above the rounding of an exactly
//! singular 4x4 Gramian, about `1e-16 cond(Phi(k+W, k))^2`, and many below the smallest ratio of
//! the shipped designs, see [`crate::lqg`]) is numerically singular: the system is not first-
//! order controllable (reconstructible) there, and the design is refused naming the window
//! ([`GramianError::NotFirstOrder`]). Windows lie wholly inside the horizon: `k = 0 ..= N-W`
//! (with `W = min(window, N)`).
//!
//! **Where it drops.** [`PropertyReport`] per window: `sigma_min`, `sigma_max`, their ratio; the
//! window where `sigma_min` is smallest; and the windows where it is below [`DROP_FRACTION`]
//! (a tenth) of the median over the trajectory.

use crate::dlq::Discretized;
use crate::dlq::delay::DelayedDiscretized;
use nalgebra::{DMatrix, SMatrix, SVector};
use serde::Serialize;

/// A window's scaled Gramian is numerically singular when its smallest singular value is at
/// most this fraction of its largest.
pub const SINGULAR_RATIO: f64 = 1e-10;

/// A window's `sigma_min` below this fraction of the trajectory's median is reported as a drop.
pub const DROP_FRACTION: f64 = 0.1;

/// The default window (`[design] gramian_window`) in intervals is the number of states, the
/// Cayley-Hamilton bound of a constant system (controllable at all: controllable in `n` steps).
/// The most is [`MAX_WINDOW`].
pub const MAX_WINDOW: u32 = 10_000;

/// One interval of `x_{k+1} = Phi_k x_k + Gamma_k u_k + Gamma1_k u_{k-1}` (`Gamma1_k = 0`
/// without input delay).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step<const N: usize, const M: usize> {
    pub phi: SMatrix<f64, N, N>,
    /// The input `u_k`'s (`Gamma0_k` of [`crate::dlq::delay`] with a delay).
    pub gamma: SMatrix<f64, N, M>,
    /// The previous input `u_{k-1}`'s over `[t_k, t_k + tau)` (zero without delay).
    pub gamma1: SMatrix<f64, N, M>,
}

impl<const N: usize, const M: usize> Step<N, M> {
    /// An interval without input delay.
    pub fn new(phi: SMatrix<f64, N, N>, gamma: SMatrix<f64, N, M>) -> Self {
        Self {
            phi,
            gamma,
            gamma1: SMatrix::zeros(),
        }
    }
}

impl<const N: usize, const M: usize> From<&Discretized<N, M>> for Step<N, M> {
    fn from(d: &Discretized<N, M>) -> Self {
        Self::new(d.phi, d.gamma)
    }
}

impl<const N: usize, const M: usize> From<&DelayedDiscretized<N, M>> for Step<N, M> {
    fn from(d: &DelayedDiscretized<N, M>) -> Self {
        Self {
            phi: d.phi,
            gamma: d.gamma0,
            gamma1: d.gamma1,
        }
    }
}

/// `Phi(end, k) = Phi_{end-1} ... Phi_k` (the identity for `end = k`).
pub fn transition<const N: usize, const M: usize>(
    steps: &[Step<N, M>],
    k: usize,
    end: usize,
) -> SMatrix<f64, N, N> {
    steps[k..end]
        .iter()
        .fold(SMatrix::identity(), |acc, s| s.phi * acc)
}

/// The reachability Gramian `R(k, end)` of the inputs `u_k .. u_{end-1}` on `x_end`:
/// `sum_j Phi(end, j+1) Gamma_j Gamma_j' Phi(end, j+1)'` without delay; with `Gamma1`, the
/// `x`-block of the covariance of `[x_end; u_{end-1}]` under unit white inputs from `x_k = 0`,
/// `u_{k-1} = 0`.
pub fn reachability<const N: usize, const M: usize>(
    steps: &[Step<N, M>],
    k: usize,
    end: usize,
) -> SMatrix<f64, N, N> {
    // Z = [[x, xv], [xv', v]] is the covariance of [x_j; u_{j-1}].
    let mut x = SMatrix::<f64, N, N>::zeros();
    let mut xv = SMatrix::<f64, N, M>::zeros();
    let mut v = SMatrix::<f64, M, M>::zeros();
    for s in &steps[k..end] {
        let cross = s.phi * xv * s.gamma1.transpose();
        x = s.phi * x * s.phi.transpose()
            + cross
            + cross.transpose()
            + s.gamma1 * v * s.gamma1.transpose()
            + s.gamma * s.gamma.transpose();
        xv = s.gamma;
        v = SMatrix::identity();
    }
    symmetrize(&x)
}

/// The observability Gramian `O(k, end) = sum_{j=k}^{end-1} Phi(j, k)' C_j' C_j Phi(j, k)`,
/// referred to `x_k`; `c[j]` is `C_j`.
pub fn observability<const N: usize, const M: usize, const P: usize>(
    steps: &[Step<N, M>],
    c: &[SMatrix<f64, P, N>],
    k: usize,
    end: usize,
) -> SMatrix<f64, N, N> {
    // Backwards: O_j = C_j' C_j + Phi_j' O_{j+1} Phi_j.
    let mut o = SMatrix::<f64, N, N>::zeros();
    for j in (k..end).rev() {
        o = c[j].transpose() * c[j] + steps[j].phi.transpose() * o * steps[j].phi;
    }
    symmetrize(&o)
}

/// The controllability Gramian (to zero) referred to `x_k`:
/// `Phi(end, k)^-1 R(k, end) Phi(end, k)^-T`; `None` when `Phi(end, k)` is singular.
pub fn controllability<const N: usize, const M: usize>(
    steps: &[Step<N, M>],
    k: usize,
    end: usize,
) -> Option<SMatrix<f64, N, N>> {
    let inv = transition(steps, k, end).try_inverse()?;
    Some(symmetrize(
        &(inv * reachability(steps, k, end) * inv.transpose()),
    ))
}

/// The reconstructibility Gramian referred to `x_end`:
/// `Phi(end, k)^-T O(k, end) Phi(end, k)^-1`; `None` when `Phi(end, k)` is singular.
pub fn reconstructibility<const N: usize, const M: usize, const P: usize>(
    steps: &[Step<N, M>],
    c: &[SMatrix<f64, P, N>],
    k: usize,
    end: usize,
) -> Option<SMatrix<f64, N, N>> {
    let inv = transition(steps, k, end).try_inverse()?;
    Some(symmetrize(
        &(inv.transpose() * observability(steps, c, k, end) * inv),
    ))
}

/// The singular values of `g`, largest first.
pub fn singular_values<const N: usize>(g: &SMatrix<f64, N, N>) -> Vec<f64> {
    let mut s: Vec<f64> = DMatrix::from_fn(N, N, |i, j| g[(i, j)])
        .singular_values()
        .iter()
        .copied()
        .collect();
    s.sort_by(|a, b| b.total_cmp(a));
    s
}

fn symmetrize<const K: usize>(m: &SMatrix<f64, K, K>) -> SMatrix<f64, K, K> {
    (m + m.transpose()) * 0.5
}

/// Diagonal scales of the states, inputs and outputs, each in its variable's SI unit: the
/// Gramians are those of `x~ = Dx^-1 x`, `u~ = Du^-1 u`, `y~ = Dy^-1 y`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scales<const N: usize, const M: usize, const P: usize> {
    pub x: SVector<f64, N>,
    pub u: SVector<f64, M>,
    pub y: SVector<f64, P>,
}

impl<const N: usize, const M: usize, const P: usize> Scales<N, M, P> {
    /// The scales of the slices, a zero (or non-finite) entry replaced by 1.
    pub fn new(x: &[f64], u: &[f64], y: &[f64]) -> Self {
        let fix = |v: f64| if v > 0.0 && v.is_finite() { v } else { 1.0 };
        Self {
            x: SVector::from_fn(|i, _| fix(x[i])),
            u: SVector::from_fn(|i, _| fix(u[i])),
            y: SVector::from_fn(|i, _| fix(y[i])),
        }
    }

    /// The interval in the scaled variables: `Dx^-1 Phi Dx`, `Dx^-1 Gamma Du`.
    pub fn step(&self, s: &Step<N, M>) -> Step<N, M> {
        let (dx, du) = (&self.x, &self.u);
        Step {
            phi: SMatrix::from_fn(|i, j| s.phi[(i, j)] * dx[j] / dx[i]),
            gamma: SMatrix::from_fn(|i, j| s.gamma[(i, j)] * du[j] / dx[i]),
            gamma1: SMatrix::from_fn(|i, j| s.gamma1[(i, j)] * du[j] / dx[i]),
        }
    }

    /// The output matrix in the scaled variables: `Dy^-1 C Dx`.
    pub fn output(&self, c: &SMatrix<f64, P, N>) -> SMatrix<f64, P, N> {
        SMatrix::from_fn(|i, j| c[(i, j)] * self.x[j] / self.y[i])
    }
}

/// Bryson's rule read backwards: the deviation of state `i` the weights call acceptable,
/// `1/sqrt(q_i)`, else `1/sqrt(h_i)` where `q_i = 0`, else 1 (SI unit).
pub fn bryson_scale(q: &[f64], h: &[f64]) -> Vec<f64> {
    q.iter()
        .zip(h)
        .map(|(&q, &h)| {
            if q > 0.0 {
                1.0 / q.sqrt()
            } else if h > 0.0 {
                1.0 / h.sqrt()
            } else {
                1.0
            }
        })
        .collect()
}

/// Which property a Gramian checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Property {
    Controllability,
    Reconstructibility,
}

impl Property {
    fn adjective(self) -> &'static str {
        match self {
            Property::Controllability => "controllable",
            Property::Reconstructibility => "reconstructible",
        }
    }

    fn consequence(self) -> &'static str {
        match self {
            Property::Controllability => {
                "some deviation from the trajectory at the window's start cannot be steered back to it by the inputs within the window, and a regulator designed on this linearization cannot be expected to keep it small"
            }
            Property::Reconstructibility => {
                "some deviation of the state at the window's end leaves no trace in the measurements over the window, and the predictor cannot estimate it"
            }
        }
    }

    fn remedy(self) -> &'static str {
        match self {
            Property::Controllability => {
                "choose a trajectory along which every input acts on the state there, or a longer design.gramian_window if the inputs act again within it"
            }
            Property::Reconstructibility => {
                "measure more of the state ([design.lqg] outputs = \"full-state\"), or a longer design.gramian_window if the measurements see it again within it"
            }
        }
    }
}

impl std::fmt::Display for Property {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Property::Controllability => "controllability",
            Property::Reconstructibility => "reconstructibility",
        })
    }
}

/// Why the checks refuse a design.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GramianError {
    #[error(
        "period {period_ms} ms, intervals {k} to {last} (t_k = {t_k_s:.3} s to {t_end_s:.3} s): the system linearized along the trajectory is not first-order {} there (LQG chapter, section 4): the smallest singular value of its scaled {property} Gramian over the window is {ratio:.1e} of the largest (numerically singular below {tolerance:.0e}), so {}; {}",
        property.adjective(),
        property.consequence(),
        property.remedy()
    )]
    NotFirstOrder {
        property: Property,
        period_ms: f64,
        /// The window's first interval.
        k: usize,
        /// Its last interval (`k + W - 1`).
        last: usize,
        t_k_s: f64,
        t_end_s: f64,
        /// `sigma_min / sigma_max` of the scaled Gramian (0 when it is zero or not finite).
        ratio: f64,
        tolerance: f64,
    },
    #[error(
        "period {period_ms} ms, intervals {k} to {last}: the state transition matrix over the window is singular, so the {property} Gramian referred to the window's end does not exist (the transition of a sampled continuous-time system never is)"
    )]
    SingularTransition {
        property: Property,
        period_ms: f64,
        k: usize,
        last: usize,
    },
}

/// One property's check along a period's windows (the arrays indexed as
/// [`GramianReport::k`]); dimensionless (scaled Gramians).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PropertyReport {
    pub property: Property,
    /// The scale of each state (its SI unit), `Dx`.
    pub state_scale: Vec<f64>,
    /// The scale of each input (controllability) or output (reconstructibility), `Du` or `Dy`.
    pub signal_scale: Vec<f64>,
    /// Per window: the smallest singular value of the scaled Gramian.
    pub sigma_min: Vec<f64>,
    /// Per window: its largest.
    pub sigma_max: Vec<f64>,
    /// Per window: `sigma_min / sigma_max` (what the refusal compares with [`SINGULAR_RATIO`]).
    pub sigma_ratio: Vec<f64>,
    /// The window (its first interval `k`) where `sigma_min` is smallest, and that value.
    pub smallest_k: Option<usize>,
    pub smallest_sigma_min: Option<f64>,
    /// The median of `sigma_min` over the windows.
    pub median_sigma_min: Option<f64>,
    /// The windows (first intervals) whose `sigma_min` is below [`DROP_FRACTION`] of the
    /// median.
    pub drops_k: Vec<usize>,
}

/// The checks of one period: windows `[k, k+W)` for `k = 0 ..= N-W`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GramianReport {
    pub period_s: f64,
    /// `W`, intervals (the configured window, or the horizon where that is shorter).
    pub window_intervals: usize,
    /// Each window's first interval.
    pub k: Vec<usize>,
    /// Its start `t_k` and end `t_{k+W}`, seconds.
    pub t_k_s: Vec<f64>,
    pub t_end_s: Vec<f64>,
    pub controllability: PropertyReport,
    /// With an estimator (the LQG design) only.
    pub reconstructibility: Option<PropertyReport>,
}

/// The windows of a horizon of `n` intervals for a configured `window`: `W = min(window, n)`
/// (at least 1) and the starts `0 ..= n-W` (none without intervals).
fn windows(n: usize, window: usize) -> (usize, Vec<usize>) {
    let w = window.clamp(1, n.max(1));
    if n == 0 {
        return (w, Vec::new());
    }
    (w, (0..=n - w).collect())
}

struct Sigmas {
    min: Vec<f64>,
    max: Vec<f64>,
}

fn summarize(
    property: Property,
    state_scale: &[f64],
    signal_scale: &[f64],
    starts: &[usize],
    s: Sigmas,
) -> PropertyReport {
    let ratio: Vec<f64> = s
        .min
        .iter()
        .zip(&s.max)
        .map(|(a, b)| if *b > 0.0 { a / b } else { 0.0 })
        .collect();
    let smallest = (0..s.min.len()).min_by(|&a, &b| s.min[a].total_cmp(&s.min[b]));
    let median = median(&s.min);
    let drops_k = match median {
        Some(m) => starts
            .iter()
            .zip(&s.min)
            .filter(|(_, v)| **v < DROP_FRACTION * m)
            .map(|(k, _)| *k)
            .collect(),
        None => Vec::new(),
    };
    PropertyReport {
        property,
        state_scale: state_scale.to_vec(),
        signal_scale: signal_scale.to_vec(),
        smallest_k: smallest.map(|i| starts[i]),
        smallest_sigma_min: smallest.map(|i| s.min[i]),
        median_sigma_min: median,
        sigma_min: s.min,
        sigma_max: s.max,
        sigma_ratio: ratio,
        drops_k,
    }
}

fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    Some(if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    })
}

/// What the checks of a period share: its period and the configured window (intervals).
#[derive(Debug, Clone)]
pub struct Horizon {
    pub period_ns: u64,
    pub window: usize,
    /// The instants `t_0..=t_N` of an unequally sampled period, s (empty: `t_k = k T`).
    pub times_s: Vec<f64>,
}

impl Horizon {
    fn period_s(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }

    /// `t_k`, s.
    fn t_s(&self, k: usize) -> f64 {
        self.times_s
            .get(k)
            .copied()
            .unwrap_or(k as f64 * self.period_s())
    }

    fn refuse_singular(
        &self,
        property: Property,
        (k, w): (usize, usize),
        s: &[f64],
    ) -> Result<(f64, f64), GramianError> {
        let (max, min) = (s[0], s[s.len() - 1]);
        let ratio = if max > 0.0 && max.is_finite() && min.is_finite() {
            min / max
        } else {
            0.0
        };
        if ratio <= SINGULAR_RATIO {
            return Err(GramianError::NotFirstOrder {
                property,
                period_ms: self.period_s() * 1e3,
                k,
                last: k + w - 1,
                t_k_s: self.t_s(k),
                t_end_s: self.t_s(k + w),
                ratio,
                tolerance: SINGULAR_RATIO,
            });
        }
        Ok((min, max))
    }

    fn singular_transition(&self, property: Property, k: usize, w: usize) -> GramianError {
        GramianError::SingularTransition {
            property,
            period_ms: self.period_s() * 1e3,
            k,
            last: k + w - 1,
        }
    }

    /// The controllability check of the intervals `steps` (unscaled) with the scales `x`, `u`
    /// (`scales.y` unused): refused at the first numerically singular window.
    pub fn controllability<const N: usize, const M: usize>(
        &self,
        steps: &[Step<N, M>],
        scales: &Scales<N, M, 1>,
    ) -> Result<GramianReport, GramianError> {
        let scaled: Vec<Step<N, M>> = steps.iter().map(|s| scales.step(s)).collect();
        let (w, starts) = windows(steps.len(), self.window);
        let mut sig = Sigmas {
            min: Vec::with_capacity(starts.len()),
            max: Vec::with_capacity(starts.len()),
        };
        for &k in &starts {
            let g = controllability(&scaled, k, k + w)
                .ok_or_else(|| self.singular_transition(Property::Controllability, k, w))?;
            let (min, max) =
                self.refuse_singular(Property::Controllability, (k, w), &singular_values(&g))?;
            sig.min.push(min);
            sig.max.push(max);
        }
        let t_s = self.period_s();
        let report = GramianReport {
            period_s: t_s,
            window_intervals: w,
            t_k_s: starts.iter().map(|&k| self.t_s(k)).collect(),
            t_end_s: starts.iter().map(|&k| self.t_s(k + w)).collect(),
            controllability: summarize(
                Property::Controllability,
                scales.x.as_slice(),
                scales.u.as_slice(),
                &starts,
                sig,
            ),
            k: starts,
            reconstructibility: None,
        };
        Ok(report)
    }

    /// The reconstructibility check of the intervals `steps` and outputs `c` (unscaled) with the
    /// scales `x`, `y` (`scales.u` unused), added to `report` (the same period's
    /// controllability): refused at the first numerically singular window.
    pub fn reconstructibility<const N: usize, const M: usize, const P: usize>(
        &self,
        report: &mut GramianReport,
        steps: &[Step<N, M>],
        c: &[SMatrix<f64, P, N>],
        scales: &Scales<N, M, P>,
    ) -> Result<(), GramianError> {
        let scaled: Vec<Step<N, M>> = steps.iter().map(|s| scales.step(s)).collect();
        let cs: Vec<SMatrix<f64, P, N>> = c.iter().map(|c| scales.output(c)).collect();
        let w = report.window_intervals;
        let mut sig = Sigmas {
            min: Vec::with_capacity(report.k.len()),
            max: Vec::with_capacity(report.k.len()),
        };
        for &k in &report.k {
            let g = reconstructibility(&scaled, &cs, k, k + w)
                .ok_or_else(|| self.singular_transition(Property::Reconstructibility, k, w))?;
            let (min, max) =
                self.refuse_singular(Property::Reconstructibility, (k, w), &singular_values(&g))?;
            sig.min.push(min);
            sig.max.push(max);
        }
        report.reconstructibility = Some(summarize(
            Property::Reconstructibility,
            scales.x.as_slice(),
            scales.y.as_slice(),
            &report.k,
            sig,
        ));
        Ok(())
    }
}

#[cfg(test)]
mod tests;
