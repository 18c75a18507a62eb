//! Discrete optimal control with prescribed closed-loop eigenvalues: the recursive method of
//! Shieh & McInnis (1987), section 4 (Lemmas 1-5, Theorem 1, Corollaries 1-2, design steps
//! 1-6), after Solheim (1974, the report's \[6\]) and Amin (1984, \[2\]).
//!
//! Given `x(k+1) = G x(k) + H u(k)` (19a), `R > 0` and all `n` desired closed-loop eigenvalues,
//! [`place`] returns a state weight `Q >= 0`, the Riccati solution `P` and the gain `F` such that
//! `F = (R + H'PH)^-1 H'PG` (23b) is the LQ-optimal gain of (21) for `(Q, R)`, `P` solves
//! (23d), and `eig(G - HF)` (22) are the prescribed poles. Pure mathematics, no I/O, no units
//! beyond those of the caller's model (a discrete model: `G` and `H` are per sampling interval).
//!
//! The sizes come from JSON at run time, so this module works on [`nalgebra::DMatrix`]; the
//! problems are small (n <= 8, the grouping search below is exhaustive) and this is set-up
//! code, never on the real-time path.
//!
//! # The recursion (Lemma 1, after Amin 1984)
//!
//! Step `i` works on the current closed loop `G_i` (`G_1 = G`) with the modified control
//! weighting `R_i`, (24)-(25): it chooses `Q_i` and a solution `P_i` of the Riccati equation
//! (23d) of `(G_i, H, Q_i, R_i)`, and sets
//! `F_i = (R_i + H'P_i H)^-1 H'P_i G_i` (23b with `R_i`), `G_{i+1} = G_i - H F_i` (24),
//! `R_{i+1} = R_i + H'P_i H` (25). Then `F = sum F_i` (26) is the optimal gain of
//! `Q = sum Q_i`, `R` (27) with `P = sum P_i` (28). (Checked here algebraically: with
//! `W = R + H'PH = R_j + H'P_j H` the sums satisfy `W F = H'PG` and (23d); the tests check it
//! numerically against [`crate::dlq`].) The final closed loop is stable, so `P` is the
//! stabilizing solution and `F` the LQ-optimal gain, even though an intermediate `P_i` is not
//! stabilizing for `G_i` (the poles not yet moved may be unstable).
//!
//! Each step moves one real pole or one pair and keeps the others. It works in modal
//! coordinates without block-diagonalizing `G` (design step 1, (48a)): let the `k` columns of
//! `V` (orthonormal, `k` = 1 or 2) span the left invariant subspace of `G_i` of the poles to
//! move, `V'G_i = Lambda V'` with `Lambda = V'G_i V` (the null space of `G_i' - lambda I`, or of
//! `G_i'^2 - (lambda_1 + lambda_2) G_i' + lambda_1 lambda_2 I` for a pair, by SVD). With
//! `P_i = V X V'`, the gain is `F_i = F~ V'`, so `F_i w = 0` for every right eigenvector `w`
//! of the other modes: they keep their eigenvalues (and right eigenvectors), and the step is the
//! `k`-state problem `(Lambda, V'H, R_i)`. Its closed loop is
//! `Lambda_c = (I + S X)^-1 Lambda`, `S = V'H R_i^-1 H'V` (the report's (30), (23c):
//! `G_c = D~ G`), and its weight `Q~ = X - Lambda' X Lambda_c` ((39b)); `Q_i = V Q~ V'` (here
//! computed as `P_i - G_i' P_i G_{i+1}` in full coordinates, equal in exact arithmetic and
//! consistent with (23d) to rounding, which is what the final check needs).
//!
//! This replaces design steps 4-5 (the explicit block-diagonalization (50)-(51) and its
//! Lyapunov equation (51d)): the left invariant subspace of the current closed loop is what
//! the re-block-diagonalization of step 5 provides. The gain update is Lemma 1's (23b) with
//! `R_i` and `G_i` in the same (original) coordinates; the printed (50d),
//! `K = K + (R + H'P^H)^-1 H'P^ G-bar`, mixes the modal `G-bar` with the original-coordinate
//! `P^` and uses `R` for `R_i`: a misprint (the test `misprint_50d_...` shows that `R` in place
//! of `R_i` does not give the LQ gain).
//!
//! # One real pole (Corollary 2)
//!
//! `k = 1`: `Lambda = lambda`, `s = h' R_i^-1 h` with `h = H'v`. Then
//! `mu = lambda / (1 + p s)` ((23c) for a scalar), so
//! `p = (lambda/mu - 1) / s` and, from (23d) as `p = q + lambda p mu`,
//! `q = p (1 - lambda mu)` (46a). In the report's terms `d = 1 - mu/lambda` and
//! `p = d / ((1 - d) s)` (Lemma 4, (36b) with `Lambda_2 Lambda_r = Lambda`, (44b)).
//! Feasible iff `p >= 0` and `q >= 0`: `0 < mu/lambda <= 1` and `lambda mu <= 1`. (46b),
//! `0 <= lambda mu < 1`, alone is not enough (`lambda = 0.5, mu = 0.9` satisfies it with
//! `p < 0`); its strict `< 1` excludes the mirror `mu = 1/lambda` of an unstable pole, which is
//! optimal at zero weight (`q = 0`, the stabilizing solution of the Riccati equation with that
//! mode unweighted). `mu = lambda` keeps the pole (`p = q = 0`, no step).
//!
//! # A pair in one 2x2 step (Lemmas 2-5, Theorem 1, Corollary 1)
//!
//! `k = 2`, for a complex pair, a (nearly) repeated real pair, or two distinct real poles moved
//! together (which can reach targets that two 1x1 steps cannot, e.g. a complex pair). With
//! `delta = mu_1 mu_2 / det(Lambda)`, (33a)-(33c) read `det(I + S X) = 1/delta`, and since
//! `S X` has non-negative eigenvalues for `S, X >= 0`, (32) is necessary in the form
//! `0 < delta <= 1` (0 is excluded: `G_c` is nonsingular). The trace condition (33b)/(33d) is
//! `tr(Lambda_c) = mu_1 + mu_2`. Symmetric `X` has three entries, so the solutions form a
//! one-parameter family (the report's free `t_1, t_4` and `T_d`, Lemma 5); a step is feasible
//! iff some member has `Q~ >= 0` (then `X >= 0` follows from the Lyapunov form below, since
//! `Lambda_c` is stable). This is the PSD condition of Theorem 1 made exact:
//!
//! - `S` of rank one (one input, Corollary 1; `S = s s'`): the closed loop is unique,
//!   `Lambda_c = Lambda - s k'` (Ackermann), optimality is `s'X Lambda_c = k'`, i.e.
//!   `X s = Lambda_c^-T k`: the line `X = X_0 + t e e'` (`e` orthogonal to `s`), and by the
//!   Joseph form of (23d) `Q~ = X - Lambda_c' X Lambda_c - k k'`, affine in `t`.
//!   `det Q~(t)` is a quadratic with negative leading coefficient `-|e x Lambda_c'e|^2`;
//!   feasible iff its discriminant is `>= 0` and the trace is `>= 0` between its roots; the
//!   design takes the vertex (the largest `det Q~`). The feasibility depends only on the open-
//!   and closed-loop characteristic polynomials (a single-input pair is similar to its
//!   controllable canonical form), which the grouping search uses to prune.
//! - `S` of rank two (Theorem 1: `H` of rank 2): with `S = L L'` and `Y = (I + L'XL)^-1`,
//!   the closed loop is `L^-1 Lambda_c L = Y L^-1 Lambda L`, `det Y = delta`,
//!   `tr(Y Lambda') = mu_1 + mu_2` and `L'Q~L = Y^-1 - I - Lambda''(I - Y) Lambda'`
//!   (`Lambda' = L^-1 Lambda L`); `X >= 0` is `Y <= I`. The family is a conic on the sheet
//!   `det Y = delta` inside `Y <= I`; it is sampled and refined for the largest smallest
//!   eigenvalue of `Q~`. An empty family is the trace condition failing (the report's (38l)),
//!   a family without `Q~ >= 0` is the PSD condition failing.
//!
//! # Groupings
//!
//! Which open-loop poles go with which targets, and whether two real poles share a 2x2 step,
//! decides feasibility. [`place`] searches the groupings depth-first in a deterministic order
//! (nearest targets first, 1x1 steps before 2x2 ones), pruning with the closed-form conditions,
//! and refuses a request only when none works, naming the condition that fails for the first
//! (nearest) grouping and the conditions that failed across all of them.
//!
//! Refused as outside the method: a singular `G` (the report assumes it nonsingular), repeated
//! target poles (Lemma 2 needs `d_1 != d_3`), open-loop eigenvalues of multiplicity above two,
//! uncontrollable modes (PBH), targets not closed under conjugation, on or outside the unit
//! circle, or at the origin.
//!
//! # Limits
//!
//! For two states one 2x2 step covers every weight, so there the method is complete: every
//! pole set of an LQ design with some `Q >= 0` is placed (tested on sampled weights). For more
//! states the recursion's `Q` is a sum of modal blocks, so a refusal means that no grouping of
//! this method works, not that no `Q >= 0` exists: of the poles of random full-`Q` LQ designs
//! it accepted 62-83 % for n = 3 and 52-64 % for n = 4 in the samples tried (test
//! `random_designs_of_order_3_and_4_that_are_accepted_check_out`). Feasibility is a real
//! restriction, not a numerical one: e.g. with `S` normalized to `I` a normal 2x2 block can
//! only lose pair angle (`tr(Y R(theta)) = cos(theta) tr Y >= 2 cos(theta) sqrt(det Y)`), and a
//! single-input lightly damped pair can be damped but hardly slowed. The rank-two family is
//! searched by sampling (2048 points a branch, then golden-section refinement), so a family
//! whose feasible part is far below the sampling resolution can be missed; the rank-one family
//! is exact.
//!
//! The relations for a real mode (`mu = lambda/(1 + p s)`, `q = p (1 - lambda mu)`) are the
//! rank-one modal weighting of Solheim (1974) and Amin (1984) as used in the report's
//! Corollary 2; they are derived here from (23c)-(23d) (the papers themselves were not at
//! hand, so their notation is not compared). The 2x2 parametrization replaces the report's
//! `T_s`, `T_d` construction (Lemmas 3-5, (35)-(38)) by the equivalent free parameter of the
//! symmetric `X`, and makes the PSD requirement of Theorem 1 exact instead of "T_d can be
//! chosen".
//!
//! # Misprints of the report found on the way
//!
//! - (17c): `B = [0; D^-1 Q-bar]` should read `B = [0; D^-1]` (from (14),
//!   `dq'' = -D^-1 Q-bar dq - D^-1 P-bar dq' + D^-1 dtau`).
//! - (50d): the gain update mixes coordinates and uses `R` for `R_i`; Lemma 1's form
//!   `F_i = (R_i + H'P_i H)^-1 H'P_i G_i` in one set of coordinates is the consistent one
//!   (tested: `R` in place of `R_i` gives neither the LQ gain nor the poles).
//! - (46b): `0 <= lambda mu < 1` is not sufficient; `0 < mu/lambda <= 1` is needed too
//!   (`P >= 0`), and `lambda mu = 1` is allowed (the zero-weight mirror of an unstable pole).
//!   (46a)'s `q > 0` is likewise `q >= 0`, and Corollary 2's `A = lambda` means `G = lambda`.
//! - (32): the lower bound is strict, `0 < det(G_c)/det(G)`: `G_c = (I + S P)^-1 G` is
//!   nonsingular.
//! - Design step 5 block-diagonalizes "the partially designed system matrix in Eq. (50b)": it
//!   is (50e) (`G-bar`); (50b) is `Q-bar`.
//! - The labels (37c) and (39a) are each used for two different equations.

use nalgebra::{Complex, DMatrix, Matrix2, Vector2};
use std::fmt;

/// Complex number of the poles.
pub type C64 = Complex<f64>;

/// Largest state dimension: the grouping search is exhaustive.
pub const MAX_STATES: usize = 8;

/// A pole, for messages: `0.5`, `0.3+0.4i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pole(pub C64);

fn fmt_num(x: f64) -> String {
    let s = format!("{x:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

impl fmt::Display for Pole {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.im == 0.0 {
            write!(f, "{}", fmt_num(self.0.re))
        } else {
            let sign = if self.0.im < 0.0 { '-' } else { '+' };
            write!(
                f,
                "{}{sign}{}i",
                fmt_num(self.0.re),
                fmt_num(self.0.im.abs())
            )
        }
    }
}

/// A set of poles, for messages: `{0.9, 0.5+0.1i}`.
#[derive(Debug, Clone, PartialEq)]
pub struct Poles(pub Vec<C64>);

impl fmt::Display for Poles {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{{")?;
        for (i, z) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, ", ")?;
            }
            write!(f, "{}", Pole(*z))?;
        }
        write!(f, "}}")
    }
}

/// Why one step (one grouping of open-loop poles with targets) is infeasible.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepFailure {
    #[error(
        "moving the real pole {lambda} to {mu} needs 0 < mu/lambda <= 1 (P_i >= 0: p = (lambda/mu - 1)/(h'R_i^-1 h), Lemma 4 (36b), Corollary 2); mu/lambda = {ratio}"
    )]
    Ratio { lambda: Pole, mu: Pole, ratio: f64 },
    #[error(
        "moving the real pole {lambda} to {mu} needs lambda*mu <= 1 (Q_i = p (1 - lambda mu) >= 0, (46a)-(46b)); lambda*mu = {product}"
    )]
    Product {
        lambda: Pole,
        mu: Pole,
        product: f64,
    },
    #[error(
        "moving {from} to {to} in one 2x2 step needs 0 < det(G_c)/det(G) <= 1 (32); the ratio is {ratio}"
    )]
    DetRatio { from: Poles, to: Poles, ratio: f64 },
    #[error(
        "moving {from} to {to} in one 2x2 step: no P_i >= 0 gives the prescribed trace (33b)/(33d) (the report's (38l))"
    )]
    Trace { from: Poles, to: Poles },
    #[error(
        "moving {from} to {to} in one 2x2 step: no member of the one-parameter family of solutions gives Q_i >= 0 (Theorem 1, (39b)/(44a)); the best smallest eigenvalue of Q_i is {best:e} (relative)"
    )]
    NoPsdBlock { from: Poles, to: Poles, best: f64 },
    #[error(
        "the poles {from} coincide with already placed targets in every order of the steps (the modal step needs them distinct from the other eigenvalues of G_i)"
    )]
    Coincident { from: Poles },
    #[error("numerical failure moving {from} to {to}: {why}")]
    Numerical { from: Poles, to: Poles, why: String },
}

impl StepFailure {
    /// Rank of the condition in messages.
    fn rank(&self) -> usize {
        match self {
            StepFailure::Ratio { .. } => 0,
            StepFailure::Product { .. } => 1,
            StepFailure::DetRatio { .. } => 2,
            StepFailure::Trace { .. } => 3,
            StepFailure::NoPsdBlock { .. } => 4,
            StepFailure::Coincident { .. } => 5,
            StepFailure::Numerical { .. } => 6,
        }
    }

    /// The condition that failed, briefly.
    pub fn condition(&self) -> &'static str {
        match self {
            StepFailure::Ratio { .. } => "0 < mu/lambda <= 1",
            StepFailure::Product { .. } => "lambda*mu <= 1 (46b)",
            StepFailure::DetRatio { .. } => "(32)",
            StepFailure::Trace { .. } => "the trace (33d)",
            StepFailure::NoPsdBlock { .. } => "Q_i >= 0 (44a)",
            StepFailure::Coincident { .. } => "distinct modes",
            StepFailure::Numerical { .. } => "numerics",
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlaceError {
    #[error("{field}: {reason}")]
    Shape { field: &'static str, reason: String },
    #[error("R must be symmetric positive definite: {0}")]
    BadR(String),
    #[error(
        "G is singular (eigenvalue {pole}): the method assumes G nonsingular (section 4, after (19b); det(G_c) = det(D~) det(G), (33a))"
    )]
    SingularG { pole: Pole },
    #[error(
        "{got} target poles for {n} states: give all n, reals and both members of each complex pair"
    )]
    PoleCount { n: usize, got: usize },
    #[error(
        "target pole {pole} has no conjugate partner: the poles of a real closed loop come in conjugate pairs"
    )]
    NotConjugate { pole: Pole },
    #[error(
        "target poles {a} and {b} are repeated: the method places distinct eigenvalues (Lemma 2: d_1 != d_3; each step moves distinct modes)"
    )]
    RepeatedTarget { a: Pole, b: Pole },
    #[error(
        "target pole {pole} is not strictly inside the unit circle (|z| = {abs}): an LQ-optimal closed loop is asymptotically stable"
    )]
    NotStable { pole: Pole, abs: f64 },
    #[error(
        "target pole 0: an LQ-optimal closed loop with R > 0 and G nonsingular is nonsingular, det(G_c)/det(G) = det(D~) > 0 ((32), (33c), (46b))"
    )]
    AtOrigin,
    #[error(
        "the open-loop mode {pole} is uncontrollable (PBH: the smallest singular value of [G - zI, H] is {rel:e} relative): no gain moves it, and the method assumes (G, H) controllable (19)"
    )]
    Uncontrollable { pole: Pole, rel: f64 },
    #[error(
        "G has the eigenvalue {pole} {mult} times: the recursive method moves distinct modes, or a pair in one 2x2 step, not higher multiplicities"
    )]
    RepeatedOpenLoop { pole: Pole, mult: usize },
    #[error(
        "infeasible: no grouping of the open-loop poles with the targets works ({examined} examined; conditions failing: {conditions}); the nearest grouping fails: {reason}"
    )]
    Infeasible {
        examined: usize,
        conditions: String,
        reason: StepFailure,
    },
}

/// One step of the recursion: the open-loop poles moved and their targets.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    pub from: Vec<C64>,
    pub to: Vec<C64>,
}

/// The design: `u = -F x` is LQ-optimal for `(Q, R)` with Riccati solution `P`, and
/// `eig(G - HF)` are the prescribed poles.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    pub q: DMatrix<f64>,
    pub p: DMatrix<f64>,
    pub f: DMatrix<f64>,
    /// `eig(G - HF)`, in the order of the requested poles.
    pub achieved: Vec<C64>,
    /// The steps taken (kept poles take none).
    pub steps: Vec<StepRecord>,
}

// ---------------------------------------------------------------------------------------------
// Small helpers.

fn sym(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

fn scale_of(m: &DMatrix<f64>) -> f64 {
    m.amax().max(f64::MIN_POSITIVE)
}

/// Relative closeness of two poles.
fn near(a: C64, b: C64, tol: f64) -> bool {
    (a - b).norm() <= tol * (1.0f64).max(a.norm()).max(b.norm())
}

/// Smallest eigenvalue of a symmetric 2x2 matrix.
fn min_eig2(m: &Matrix2<f64>) -> f64 {
    let a = m[(0, 0)];
    let d = m[(1, 1)];
    let b = 0.5 * (m[(0, 1)] + m[(1, 0)]);
    0.5 * (a + d) - (0.25 * (a - d) * (a - d) + b * b).sqrt()
}

fn sym2(m: &Matrix2<f64>) -> Matrix2<f64> {
    (m + m.transpose()) * 0.5
}

fn det2(m: &Matrix2<f64>) -> f64 {
    m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)]
}

/// `det(A + t B) = c0 + c1 t + c2 t^2` for 2x2 matrices.
fn det_pencil(a: &Matrix2<f64>, b: &Matrix2<f64>) -> (f64, f64, f64) {
    let c1 = a[(0, 0)] * b[(1, 1)] + a[(1, 1)] * b[(0, 0)]
        - a[(0, 1)] * b[(1, 0)]
        - a[(1, 0)] * b[(0, 1)];
    (det2(a), c1, det2(b))
}

fn to2(m: &DMatrix<f64>) -> Matrix2<f64> {
    Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)])
}

fn from2(m: &Matrix2<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(2, 2, |i, j| m[(i, j)])
}

/// The real polynomial of a group of one real pole or a conjugate/real pair:
/// `(sum, product)` for two poles.
fn pair_poly(z: &[C64]) -> (f64, f64) {
    let s = z[0] + z[1];
    let p = z[0] * z[1];
    (s.re, p.re)
}

// ---------------------------------------------------------------------------------------------
// The reduced steps.

/// Closed-form check of moving the real pole `lambda` to `mu` (Corollary 2).
fn check_real(lambda: f64, mu: f64) -> Result<(), StepFailure> {
    let ratio = mu / lambda;
    if !(ratio > 0.0 && ratio <= 1.0 + 1e-12) {
        return Err(StepFailure::Ratio {
            lambda: Pole(C64::new(lambda, 0.0)),
            mu: Pole(C64::new(mu, 0.0)),
            ratio,
        });
    }
    let product = lambda * mu;
    if product > 1.0 + 1e-12 {
        return Err(StepFailure::Product {
            lambda: Pole(C64::new(lambda, 0.0)),
            mu: Pole(C64::new(mu, 0.0)),
            product,
        });
    }
    Ok(())
}

/// Corollary 2 in closed form: `(p, q)` for the scalar mode `x+ = lambda x + h u` with the
/// control weight `R` (`s = h R^-1 h'`) and the target `mu`:
/// `p = (lambda/mu - 1)/s`, `q = p (1 - lambda mu)` (46a).
pub fn scalar_weights(lambda: f64, mu: f64, s: f64) -> (f64, f64) {
    let p = (lambda / mu - 1.0) / s;
    (p, p * (1.0 - lambda * mu))
}

/// The rank-one 2x2 step: `S = s s'`. Returns `X` (the reduced `P_i`).
fn solve_rank1(
    lam: &Matrix2<f64>,
    s: &Vector2<f64>,
    sum: f64,
    prod: f64,
    from: &[C64],
    to: &[C64],
) -> Result<Matrix2<f64>, StepFailure> {
    let numerical = |why: &str| StepFailure::Numerical {
        from: Poles(from.to_vec()),
        to: Poles(to.to_vec()),
        why: why.into(),
    };
    let ctrb = Matrix2::from_columns(&[*s, lam * s]);
    let ctrb_inv = ctrb
        .try_inverse()
        .ok_or_else(|| numerical("the 2x2 block is not controllable"))?;
    let phi = lam * lam - lam * sum + Matrix2::identity() * prod;
    // Ackermann: k' = [0 1] C^-1 phi(Lambda), Lambda_c = Lambda - s k'.
    let k = (ctrb_inv * phi).row(1).transpose();
    let lam_c = lam - s * k.transpose();
    let w = lam_c
        .transpose()
        .try_inverse()
        .ok_or_else(|| numerical("singular closed loop"))?
        * k;
    let s2 = s.norm_squared();
    let x0 =
        (w * s.transpose() + s * w.transpose()) / s2 - s * s.transpose() * (s.dot(&w) / (s2 * s2));
    let e = Vector2::new(-s[1], s[0]) / s2.sqrt();
    let n = e * e.transpose();
    let a0 = sym2(&(x0 - lam_c.transpose() * x0 * lam_c - k * k.transpose()));
    let a1 = sym2(&(n - lam_c.transpose() * n * lam_c));
    let (c0, c1, _) = det_pencil(&a0, &a1);
    // det(A1) = -|e x g|^2 with g = Lambda_c' e: negative for a controllable block.
    let g = lam_c.transpose() * e;
    let c2 = -(e[0] * g[1] - e[1] * g[0]).powi(2);
    let scale = a0.amax().max(f64::MIN_POSITIVE);
    if c2 >= -1e-14 * scale.min(1.0) {
        return Err(numerical("degenerate weight pencil"));
    }
    let disc = c1 * c1 - 4.0 * c2 * c0;
    let t = -c1 / (2.0 * c2);
    let q = a0 + a1 * t;
    let rel = q.amax().max(scale);
    if disc < -1e-10 * (c1 * c1 + (4.0 * c2 * c0).abs()) || q.trace() < -1e-12 * rel {
        // The best smallest eigenvalue over the line, for the message: max over t of the
        // concave min eigenvalue, by golden section around the vertex.
        let width = 10.0 * (a0.amax() + t.abs() * a1.amax()) / a1.amax().max(f64::MIN_POSITIVE);
        let best = golden_max(|t| min_eig2(&(a0 + a1 * t)), t - width, t + width);
        return Err(StepFailure::NoPsdBlock {
            from: Poles(from.to_vec()),
            to: Poles(to.to_vec()),
            best: best.1 / rel,
        });
    }
    Ok(sym2(&(x0 + n * t)))
}

/// Golden-section maximization of `f` on `[a, b]`: `(argmax, max)`.
fn golden_max(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> (f64, f64) {
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let mut x1 = b - r * (b - a);
    let mut x2 = a + r * (b - a);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..200 {
        if (b - a).abs() <= 1e-15 * (a.abs() + b.abs()).max(1e-300) {
            break;
        }
        if f1 < f2 {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + r * (b - a);
            f2 = f(x2);
        } else {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - r * (b - a);
            f1 = f(x1);
        }
    }
    if f1 > f2 { (x1, f1) } else { (x2, f2) }
}

/// The rank-two 2x2 step (Theorem 1): `S = L L'` nonsingular. Returns `X`.
fn solve_rank2(
    lam: &Matrix2<f64>,
    s_mat: &Matrix2<f64>,
    sum: f64,
    delta: f64,
    from: &[C64],
    to: &[C64],
) -> Result<Matrix2<f64>, StepFailure> {
    let numerical = |why: &str| StepFailure::Numerical {
        from: Poles(from.to_vec()),
        to: Poles(to.to_vec()),
        why: why.into(),
    };
    let chol = s_mat
        .cholesky()
        .ok_or_else(|| numerical("S is not positive definite"))?;
    let l = chol.l();
    let l_inv = l.try_inverse().ok_or_else(|| numerical("S is singular"))?;
    let lp = l_inv * lam * l; // Lambda'
    let tau = lp.trace();
    let c1 = lp[(0, 0)] - lp[(1, 1)];
    let c2 = lp[(0, 1)] + lp[(1, 0)];
    let c = c1.hypot(c2);
    let (u, u_perp) = if c > 1e-14 * lp.amax() {
        (Vector2::new(c1 / c, c2 / c), Vector2::new(-c2 / c, c1 / c))
    } else {
        (Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0))
    };
    let r_max = 0.5 * (1.0 - delta);
    // Y from the disk coordinates (d', b'), with det Y = delta exactly.
    let y_of = |dp: f64, bp: f64| -> Option<Matrix2<f64>> {
        let r2 = dp * dp + bp * bp;
        if r2 > r_max * r_max * (1.0 + 1e-12) + 1e-300 {
            return None;
        }
        if tau.abs() > 1e-14 * lp.amax() && (sum - c * dp) / tau < -1e-12 {
            return None;
        }
        let a = (delta + r2).sqrt();
        let d = dp * u[0] + bp * u_perp[0];
        let b = dp * u[1] + bp * u_perp[1];
        Some(Matrix2::new(a + d, b, b, a - d))
    };
    // The merit: the smallest eigenvalue of Q~ = L^-T Q' L^-1 relative to its size, in the
    // step's own coordinates (in the normalized ones a tolerance would be stretched by S).
    let l_inv_t = l_inv.transpose();
    let merit_y = |y: &Matrix2<f64>| -> f64 {
        let Some(y_inv) = y.try_inverse() else {
            return f64::NEG_INFINITY;
        };
        let qp = y_inv - Matrix2::identity() - lp.transpose() * (Matrix2::identity() - y) * lp;
        let q = sym2(&(l_inv_t * qp * l_inv));
        min_eig2(&q) / q.amax().max(f64::MIN_POSITIVE)
    };
    // The conic tau^2 (delta + d'^2 + b'^2) = (sum - c d')^2 in (d', b'):
    // alpha d'^2 + tau^2 b'^2 + 2 sum c d' + tau^2 delta - sum^2 = 0.
    let alpha = tau * tau - c * c;
    let beta = tau * tau;
    // A parametrization of the curve by one parameter and a branch.
    enum Curve {
        Ellipse { d0: f64, ad: f64, ab: f64 },
        OverB,
        Whole,
    }
    let curve = if alpha > 1e-12 * (tau * tau + c * c) {
        let k = beta * (sum * sum / alpha - delta);
        if k < 0.0 {
            return Err(StepFailure::Trace {
                from: Poles(from.to_vec()),
                to: Poles(to.to_vec()),
            });
        }
        Curve::Ellipse {
            d0: -sum * c / alpha,
            ad: (k / alpha).sqrt(),
            ab: (k / beta).sqrt(),
        }
    } else if tau.abs() <= 1e-14 * lp.amax() && c <= 1e-14 * lp.amax() {
        if sum.abs() > 1e-12 {
            return Err(StepFailure::Trace {
                from: Poles(from.to_vec()),
                to: Poles(to.to_vec()),
            });
        }
        Curve::Whole
    } else {
        Curve::OverB
    };
    // Points of the curve for parameter t and branch (0 or 1).
    let point = |t: f64, branch: usize| -> Option<Matrix2<f64>> {
        match curve {
            Curve::Ellipse { d0, ad, ab } => y_of(d0 + ad * t.cos(), ab * t.sin()),
            Curve::OverB => {
                let bp = t;
                let gamma = beta * (delta + bp * bp) - sum * sum;
                let lin = 2.0 * sum * c;
                let dp = if alpha.abs() <= 1e-12 * (tau * tau + c * c) {
                    if lin == 0.0 {
                        return None;
                    }
                    if branch == 1 {
                        return None;
                    }
                    -gamma / lin
                } else {
                    let disc = lin * lin - 4.0 * alpha * gamma;
                    if disc < 0.0 {
                        return None;
                    }
                    let sq = disc.sqrt();
                    if branch == 0 {
                        (-lin + sq) / (2.0 * alpha)
                    } else {
                        (-lin - sq) / (2.0 * alpha)
                    }
                };
                y_of(dp, bp)
            }
            Curve::Whole => {
                // t in [0, 1) over a polar grid of the disk: branch = ring index.
                let rho = r_max * branch as f64 / 16.0;
                let th = t * std::f64::consts::TAU;
                y_of(rho * th.cos(), rho * th.sin())
            }
        }
    };
    let (t_lo, t_hi, branches) = match curve {
        Curve::Ellipse { .. } => (0.0, std::f64::consts::TAU, 1usize),
        Curve::OverB => (-r_max, r_max, 2usize),
        Curve::Whole => (0.0, 1.0, 17usize),
    };
    const SAMPLES: usize = 2048;
    let h = (t_hi - t_lo) / SAMPLES as f64;
    let mut best: Option<(f64, usize, f64)> = None;
    for branch in 0..branches {
        for i in 0..=SAMPLES {
            let t = t_lo + h * i as f64;
            if let Some(y) = point(t, branch) {
                let m = merit_y(&y);
                if best.is_none_or(|(_, _, bm)| m > bm) {
                    best = Some((t, branch, m));
                }
            }
        }
    }
    let Some((t0, branch, _)) = best else {
        return Err(StepFailure::Trace {
            from: Poles(from.to_vec()),
            to: Poles(to.to_vec()),
        });
    };
    let merit_t = |t: f64| point(t, branch).map_or(f64::NEG_INFINITY, |y| merit_y(&y));
    let (t_best, m_best) = golden_max(merit_t, t0 - h, t0 + h);
    let (t_best, m_best) = if m_best >= merit_t(t0) {
        (t_best, m_best)
    } else {
        (t0, merit_t(t0))
    };
    if m_best < -1e-11 {
        return Err(StepFailure::NoPsdBlock {
            from: Poles(from.to_vec()),
            to: Poles(to.to_vec()),
            best: m_best,
        });
    }
    let y = point(t_best, branch).ok_or_else(|| numerical("lost the solution curve"))?;
    let y_inv = y.try_inverse().ok_or_else(|| numerical("singular Y"))?;
    let xp = y_inv - Matrix2::identity();
    Ok(sym2(&(l_inv_t * xp * l_inv)))
}

/// The reduced 2x2 step on `(Lambda, B~ = V'H, R_i)`: `X` with `Lambda_c` having the targets.
fn solve_2x2(
    lam: &Matrix2<f64>,
    bt: &DMatrix<f64>,
    ri: &DMatrix<f64>,
    from: &[C64],
    to: &[C64],
) -> Result<Matrix2<f64>, StepFailure> {
    let (sum, prod) = pair_poly(to);
    let delta = prod / det2(lam);
    check_det_ratio(delta, from, to)?;
    let chol = ri
        .clone()
        .cholesky()
        .ok_or_else(|| StepFailure::Numerical {
            from: Poles(from.to_vec()),
            to: Poles(to.to_vec()),
            why: "R_i is not positive definite".into(),
        })?;
    let s_full = sym(&(bt * chol.solve(&bt.transpose())));
    let s_mat = to2(&s_full);
    let eig = s_mat.symmetric_eigen();
    let (imax, imin) = if eig.eigenvalues[0] >= eig.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let (smax, smin) = (eig.eigenvalues[imax], eig.eigenvalues[imin]);
    if smin <= 1e-9 * smax {
        let s = eig.eigenvectors.column(imax) * smax.max(0.0).sqrt();
        solve_rank1(lam, &s.into_owned(), sum, prod, from, to)
    } else {
        solve_rank2(lam, &s_mat, sum, delta.min(1.0), from, to)
    }
}

fn check_det_ratio(delta: f64, from: &[C64], to: &[C64]) -> Result<(), StepFailure> {
    if !(delta > 0.0 && delta <= 1.0 + 1e-12) {
        return Err(StepFailure::DetRatio {
            from: Poles(from.to_vec()),
            to: Poles(to.to_vec()),
            ratio: delta,
        });
    }
    Ok(())
}

/// The order-independent check of a 2x2 group: (32), and for a single input the exact
/// condition on the controllable canonical form (the feasibility of a rank-one step depends
/// only on the two characteristic polynomials).
fn precheck_pair(from: &[C64], to: &[C64], single_input: bool) -> Result<(), StepFailure> {
    let (s0, p0) = pair_poly(from);
    let (sum, prod) = pair_poly(to);
    check_det_ratio(prod / p0, from, to)?;
    if single_input {
        let lam = Matrix2::new(0.0, 1.0, -p0, s0);
        solve_rank1(&lam, &Vector2::new(0.0, 1.0), sum, prod, from, to)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Executing a grouping: the recursion of Lemma 1.

#[derive(Debug, Clone)]
struct Group {
    from: Vec<C64>,
    to: Vec<C64>,
}

impl Group {
    fn keeps(&self) -> bool {
        match (self.from.len(), self.to.len()) {
            (1, 1) => near(self.from[0], self.to[0], 1e-12),
            _ => {
                (near(self.from[0], self.to[0], 1e-12) && near(self.from[1], self.to[1], 1e-12))
                    || (near(self.from[0], self.to[1], 1e-12)
                        && near(self.from[1], self.to[0], 1e-12))
            }
        }
    }
}

/// Orthonormal basis of the left invariant subspace of `g` for the poles `from`: the null
/// space of `p(G')` with `p` their real polynomial, by SVD. Also the gap (the next singular
/// value, relative).
fn left_subspace(g: &DMatrix<f64>, from: &[C64]) -> Option<(DMatrix<f64>, f64)> {
    let n = g.nrows();
    let gt = g.transpose();
    let eye = DMatrix::<f64>::identity(n, n);
    let m = if from.len() == 1 {
        &gt - &eye * from[0].re
    } else {
        let (s, p) = pair_poly(from);
        &gt * &gt - &gt * s + &eye * p
    };
    let k = from.len();
    let scale = scale_of(&m);
    let svd = m.svd(false, true);
    let v_t = svd.v_t?;
    let sv = &svd.singular_values;
    let gap = if n > k { sv[n - k - 1] / scale } else { 1.0 };
    let v = DMatrix::from_fn(n, k, |i, j| v_t[(n - 1 - j, i)]);
    Some((v, gap))
}

/// `(Q, P, F, steps)` of a design.
type Design = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, Vec<StepRecord>);

fn execute(
    g: &DMatrix<f64>,
    h: &DMatrix<f64>,
    r: &DMatrix<f64>,
    groups: &[Group],
) -> Result<Design, StepFailure> {
    let n = g.nrows();
    let m = h.ncols();
    let mut todo: Vec<&Group> = groups.iter().filter(|gr| !gr.keeps()).collect();
    let mut placed: Vec<C64> = Vec::new();
    let mut gi = g.clone();
    let mut ri = r.clone();
    let mut q = DMatrix::<f64>::zeros(n, n);
    let mut p = DMatrix::<f64>::zeros(n, n);
    let mut f = DMatrix::<f64>::zeros(m, n);
    let mut steps = Vec::new();
    while !todo.is_empty() {
        // The first group whose poles are distinct from the targets placed so far.
        let sep = |gr: &Group| {
            gr.from
                .iter()
                .all(|z| placed.iter().all(|w| !near(*z, *w, 1e-6)))
        };
        let Some(idx) = todo.iter().position(|gr| sep(gr)) else {
            return Err(StepFailure::Coincident {
                from: Poles(todo[0].from.clone()),
            });
        };
        let gr = todo.remove(idx);
        let numerical = |why: String| StepFailure::Numerical {
            from: Poles(gr.from.clone()),
            to: Poles(gr.to.clone()),
            why,
        };
        let (v, gap) = left_subspace(&gi, &gr.from)
            .ok_or_else(|| numerical("no SVD of the modal polynomial".into()))?;
        if gap < 1e-10 {
            return Err(numerical(format!(
                "the modes are not separated from the other eigenvalues of G_i (gap {gap:e})"
            )));
        }
        let lam = v.transpose() * &gi * &v;
        let bt = v.transpose() * h;
        let x = if gr.from.len() == 1 {
            let lambda = lam[(0, 0)];
            let mu = gr.to[0].re;
            check_real(gr.from[0].re, mu)?;
            let chol = ri
                .clone()
                .cholesky()
                .ok_or_else(|| numerical("R_i is not positive definite".into()))?;
            let s = (&bt * chol.solve(&bt.transpose()))[(0, 0)];
            if s <= 0.0 {
                return Err(numerical("the mode is not controllable".into()));
            }
            let (pp, _) = scalar_weights(lambda, mu, s);
            DMatrix::from_element(1, 1, pp.max(0.0))
        } else {
            from2(&solve_2x2(&to2(&lam), &bt, &ri, &gr.from, &gr.to)?)
        };
        // P_i = V X V', F_i (23b with R_i), G_{i+1} (24), R_{i+1} (25), Q_i from (23d).
        let pi = sym(&(&v * x * v.transpose()));
        let wi = sym(&(&ri + h.transpose() * &pi * h));
        let chol = wi
            .clone()
            .cholesky()
            .ok_or_else(|| numerical("R_i + H'P_i H is not positive definite".into()))?;
        let fi = chol.solve(&(h.transpose() * &pi * &gi));
        let g_next = &gi - h * &fi;
        let qi = sym(&(&pi - gi.transpose() * &pi * &g_next));
        q += qi;
        p += &pi;
        f += fi;
        ri = wi;
        gi = g_next;
        placed.extend(gr.to.iter().copied());
        steps.push(StepRecord {
            from: gr.from.clone(),
            to: gr.to.clone(),
        });
    }
    // The design must do what it claims: the prescribed poles and Q >= 0.
    let all: Vec<C64> = groups.iter().flat_map(|gr| gr.to.iter().copied()).collect();
    let eig: Vec<C64> = (g - h * &f).complex_eigenvalues().iter().copied().collect();
    let (_, worst) = match_poles(&all, &eig);
    let q = sym(&q);
    let q_min = q.clone().symmetric_eigenvalues().min() / scale_of(&q);
    if worst > 1e-6 || q_min < -1e-10 {
        return Err(StepFailure::Numerical {
            from: Poles(
                groups
                    .iter()
                    .flat_map(|gr| gr.from.iter().copied())
                    .collect(),
            ),
            to: Poles(all),
            why: format!(
                "the closed loop misses the targets by {worst:e} relative, or Q has the relative eigenvalue {q_min:e}"
            ),
        });
    }
    Ok((q, sym(&p), f, steps))
}

// ---------------------------------------------------------------------------------------------
// Validation and the grouping search.

/// Match `got` to `want` greedily in the order of `want`; returns `got` reordered and the
/// largest relative distance.
fn match_poles(want: &[C64], got: &[C64]) -> (Vec<C64>, f64) {
    let mut used = vec![false; got.len()];
    let mut out = Vec::with_capacity(want.len());
    let mut worst = 0.0f64;
    for w in want {
        let mut best: Option<(usize, f64)> = None;
        for (j, z) in got.iter().enumerate() {
            if used[j] {
                continue;
            }
            let d = (z - w).norm();
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((j, d));
            }
        }
        if let Some((j, d)) = best {
            used[j] = true;
            out.push(got[j]);
            worst = worst.max(d / w.norm().max(1e-300));
        }
    }
    (out, worst)
}

fn check_shapes(
    g: &DMatrix<f64>,
    h: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(usize, usize), PlaceError> {
    let shape = |field, reason: String| PlaceError::Shape { field, reason };
    let n = g.nrows();
    if n == 0 || g.ncols() != n {
        return Err(shape(
            "G",
            format!("must be square and non-empty, is {}x{}", n, g.ncols()),
        ));
    }
    if n > MAX_STATES {
        return Err(shape(
            "G",
            format!("{n} states: at most {MAX_STATES} (the grouping search is exhaustive)"),
        ));
    }
    let m = h.ncols();
    if h.nrows() != n || m == 0 {
        return Err(shape(
            "H",
            format!("must be {n}xm with m >= 1, is {}x{m}", h.nrows()),
        ));
    }
    if r.nrows() != m || r.ncols() != m {
        return Err(shape(
            "R",
            format!("must be {m}x{m}, is {}x{}", r.nrows(), r.ncols()),
        ));
    }
    for (field, mat) in [("G", g), ("H", h), ("R", r)] {
        if !mat.iter().all(|v| v.is_finite()) {
            return Err(shape(field, "has a non-finite entry".into()));
        }
    }
    if (r - r.transpose()).amax() > 1e-12 * scale_of(r) {
        return Err(PlaceError::BadR("it is not symmetric".into()));
    }
    if r.clone().cholesky().is_none() {
        let min = r.clone().symmetric_eigenvalues().min();
        return Err(PlaceError::BadR(format!(
            "its smallest eigenvalue is {min:e}"
        )));
    }
    Ok((n, m))
}

/// The targets as atoms: single reals and conjugate pairs (the member with positive imaginary
/// part first), sorted by decreasing modulus.
fn target_atoms(poles: &[C64], n: usize) -> Result<Vec<Vec<C64>>, PlaceError> {
    if poles.len() != n {
        return Err(PlaceError::PoleCount {
            n,
            got: poles.len(),
        });
    }
    for z in poles {
        if !(z.re.is_finite() && z.im.is_finite()) {
            return Err(PlaceError::Shape {
                field: "poles",
                reason: format!("{} is not finite", Pole(*z)),
            });
        }
        if z.norm() == 0.0 {
            return Err(PlaceError::AtOrigin);
        }
        if z.norm() >= 1.0 {
            return Err(PlaceError::NotStable {
                pole: Pole(*z),
                abs: z.norm(),
            });
        }
    }
    for (i, a) in poles.iter().enumerate() {
        for b in &poles[i + 1..] {
            if near(*a, *b, 1e-8) {
                return Err(PlaceError::RepeatedTarget {
                    a: Pole(*a),
                    b: Pole(*b),
                });
            }
        }
    }
    let is_real = |z: &C64| z.im.abs() <= 1e-14 * z.norm();
    let mut atoms = Vec::new();
    let mut used = vec![false; poles.len()];
    for i in 0..poles.len() {
        if used[i] {
            continue;
        }
        used[i] = true;
        let z = poles[i];
        if is_real(&z) {
            atoms.push(vec![C64::new(z.re, 0.0)]);
            continue;
        }
        let partner = (0..poles.len())
            .find(|&j| !used[j] && near(poles[j], z.conj(), 1e-12) && !is_real(&poles[j]));
        let Some(j) = partner else {
            return Err(PlaceError::NotConjugate { pole: Pole(z) });
        };
        used[j] = true;
        let up = if z.im > 0.0 { z } else { z.conj() };
        // 2|im| is the distance of the pair: near(…, 1e-8) above refused a near-real pair.
        atoms.push(vec![up, up.conj()]);
    }
    atoms.sort_by(|a, b| {
        b[0].norm()
            .total_cmp(&a[0].norm())
            .then(b[0].re.total_cmp(&a[0].re))
    });
    Ok(atoms)
}

/// The open-loop poles as atoms: single distinct reals, conjugate pairs, and real pairs of a
/// (nearly) repeated eigenvalue (moved together in a 2x2 step).
fn open_atoms(g: &DMatrix<f64>, h: &DMatrix<f64>) -> Result<Vec<Vec<C64>>, PlaceError> {
    let n = g.nrows();
    let eig: Vec<C64> = g.complex_eigenvalues().iter().copied().collect();
    let gs = scale_of(g);
    for z in &eig {
        if z.norm() <= 1e-12 * gs {
            return Err(PlaceError::SingularG { pole: Pole(*z) });
        }
    }
    // Clusters of (nearly) equal eigenvalues.
    const CLUSTER: f64 = 1e-6;
    let mut cluster_of: Vec<usize> = (0..n).collect();
    for i in 0..n {
        for j in 0..i {
            if near(eig[i], eig[j], CLUSTER) {
                let (ci, cj) = (cluster_of[i], cluster_of[j]);
                for c in cluster_of.iter_mut() {
                    if *c == ci {
                        *c = cj;
                    }
                }
            }
        }
    }
    let mut atoms: Vec<Vec<C64>> = Vec::new();
    let mut done = vec![false; n];
    for i in 0..n {
        if done[i] {
            continue;
        }
        let members: Vec<usize> = (0..n).filter(|&j| cluster_of[j] == cluster_of[i]).collect();
        for &j in &members {
            done[j] = true;
        }
        let z = eig[i];
        match members.len() {
            1 => {
                if z.im.abs() <= CLUSTER * z.norm().max(1.0) {
                    atoms.push(vec![C64::new(z.re, 0.0)]);
                } else if z.im > 0.0 {
                    atoms.push(vec![z, z.conj()]);
                }
            }
            2 => {
                let (a, b) = (eig[members[0]], eig[members[1]]);
                if (a + b).im.abs() <= CLUSTER * a.norm().max(1.0) {
                    // A real double eigenvalue (computed as two reals or a narrow pair).
                    let (s, p) = pair_poly(&[a, b]);
                    let disc = s * s - 4.0 * p;
                    let pair = if disc >= 0.0 {
                        let sq = disc.sqrt();
                        vec![C64::new(0.5 * (s + sq), 0.0), C64::new(0.5 * (s - sq), 0.0)]
                    } else {
                        let w = 0.5 * (-disc).sqrt();
                        vec![C64::new(0.5 * s, w), C64::new(0.5 * s, -w)]
                    };
                    atoms.push(pair);
                } else {
                    return Err(PlaceError::RepeatedOpenLoop {
                        pole: Pole(z),
                        mult: 2,
                    });
                }
            }
            mult => {
                return Err(PlaceError::RepeatedOpenLoop {
                    pole: Pole(z),
                    mult,
                });
            }
        }
    }
    // PBH: rank [G - zI, H] = n at every eigenvalue.
    let hs = scale_of(h);
    for atom in &atoms {
        let z = if atom.len() == 2 && atom[0].im == 0.0 {
            0.5 * (atom[0] + atom[1])
        } else {
            atom[0]
        };
        let m = h.ncols();
        let pbh = DMatrix::<C64>::from_fn(n, n + m, |i, j| {
            if j < n {
                C64::new(g[(i, j)], 0.0) - if i == j { z } else { C64::new(0.0, 0.0) }
            } else {
                C64::new(h[(i, j - n)], 0.0)
            }
        });
        let scale = gs.max(hs).max(z.norm());
        let sv = pbh.svd(false, false).singular_values;
        let rel = sv[n - 1] / scale;
        if rel <= 1e-10 {
            return Err(PlaceError::Uncontrollable { pole: Pole(z), rel });
        }
    }
    atoms.sort_by(|a, b| {
        b[0].norm()
            .total_cmp(&a[0].norm())
            .then(b[0].re.total_cmp(&a[0].re))
    });
    Ok(atoms)
}

struct Search<'a> {
    g: &'a DMatrix<f64>,
    h: &'a DMatrix<f64>,
    r: &'a DMatrix<f64>,
    open: Vec<Vec<C64>>,
    targets: Vec<Vec<C64>>,
    single_input: bool,
    examined: usize,
    first: Option<StepFailure>,
    conditions: Vec<(usize, &'static str)>,
}

/// Search budget: leaves executed (each an O(n^3) recursion).
const MAX_EXAMINED: usize = 200_000;

impl Search<'_> {
    fn fail(&mut self, f: StepFailure) {
        let key = (f.rank(), f.condition());
        if !self.conditions.contains(&key) {
            self.conditions.push(key);
            self.conditions.sort();
        }
        if self.first.is_none() {
            self.first = Some(f);
        }
    }

    fn run(
        &mut self,
        open_used: &mut [bool],
        targ_used: &mut [bool],
        groups: &mut Vec<Group>,
    ) -> Option<Design> {
        if self.examined >= MAX_EXAMINED {
            return None;
        }
        let Some(i) = open_used.iter().position(|u| !u) else {
            self.examined += 1;
            return match execute(self.g, self.h, self.r, groups) {
                Ok(d) => Some(d),
                Err(f) => {
                    self.fail(f);
                    None
                }
            };
        };
        // Candidates: (open atoms, target atoms, cost, is 2x2).
        let mut cands: Vec<(Vec<usize>, Vec<usize>, f64)> = Vec::new();
        let free_t: Vec<usize> = (0..self.targets.len()).filter(|&j| !targ_used[j]).collect();
        let mut pair_targets = Vec::new();
        for (a, &j1) in free_t.iter().enumerate() {
            if self.targets[j1].len() == 2 {
                pair_targets.push(vec![j1]);
            } else {
                for &j2 in &free_t[a + 1..] {
                    if self.targets[j2].len() == 1 {
                        pair_targets.push(vec![j1, j2]);
                    }
                }
            }
        }
        let poles_of = |atoms: &[Vec<C64>], idx: &[usize]| -> Vec<C64> {
            idx.iter().flat_map(|&k| atoms[k].iter().copied()).collect()
        };
        let cost = |from: &[C64], to: &[C64]| -> f64 {
            if from.len() == 1 {
                (from[0] - to[0]).norm()
            } else {
                let direct = (from[0] - to[0]).norm() + (from[1] - to[1]).norm();
                let swapped = (from[0] - to[1]).norm() + (from[1] - to[0]).norm();
                direct.min(swapped)
            }
        };
        let mut singles = Vec::new();
        let mut doubles = Vec::new();
        if self.open[i].len() == 1 {
            for &j in &free_t {
                if self.targets[j].len() == 1 {
                    let c = cost(&self.open[i], &self.targets[j]);
                    singles.push((vec![i], vec![j], c));
                }
            }
            for (i2, used) in open_used.iter().enumerate().skip(i + 1) {
                if *used || self.open[i2].len() != 1 {
                    continue;
                }
                for tj in &pair_targets {
                    let from = poles_of(&self.open, &[i, i2]);
                    let to = poles_of(&self.targets, tj);
                    doubles.push((vec![i, i2], tj.clone(), cost(&from, &to)));
                }
            }
        } else {
            for tj in &pair_targets {
                let to = poles_of(&self.targets, tj);
                doubles.push((vec![i], tj.clone(), cost(&self.open[i], &to)));
            }
        }
        singles.sort_by(|a, b| a.2.total_cmp(&b.2));
        doubles.sort_by(|a, b| a.2.total_cmp(&b.2));
        cands.extend(singles);
        cands.extend(doubles);
        for (oi, tj, _) in cands {
            let from = poles_of(&self.open, &oi);
            let to = poles_of(&self.targets, &tj);
            let pre = if from.len() == 1 {
                check_real(from[0].re, to[0].re)
            } else {
                precheck_pair(&from, &to, self.single_input)
            };
            if let Err(f) = pre {
                self.examined += 1;
                self.fail(f);
                continue;
            }
            for &k in &oi {
                open_used[k] = true;
            }
            for &k in &tj {
                targ_used[k] = true;
            }
            groups.push(Group { from, to });
            let found = self.run(open_used, targ_used, groups);
            groups.pop();
            for &k in &oi {
                open_used[k] = false;
            }
            for &k in &tj {
                targ_used[k] = false;
            }
            if found.is_some() {
                return found;
            }
            if self.examined >= MAX_EXAMINED {
                return None;
            }
        }
        None
    }
}

/// Optimal pole placement: `Q >= 0`, `P`, `F` with `F` the LQ-optimal gain of `(Q, R)` for
/// `(G, H)` and `eig(G - HF)` the prescribed `poles` (all `n`; complex ones in conjugate pairs).
pub fn place(
    g: &DMatrix<f64>,
    h: &DMatrix<f64>,
    r: &DMatrix<f64>,
    poles: &[C64],
) -> Result<Placement, PlaceError> {
    let (n, m) = check_shapes(g, h, r)?;
    let targets = target_atoms(poles, n)?;
    let open = open_atoms(g, h)?;
    let rank_h = h
        .clone()
        .svd(false, false)
        .singular_values
        .iter()
        .filter(|s| **s > 1e-12 * scale_of(h))
        .count();
    let mut search = Search {
        g,
        h,
        r,
        open,
        targets,
        single_input: m == 1 || rank_h == 1,
        examined: 0,
        first: None,
        conditions: Vec::new(),
    };
    let mut open_used = vec![false; search.open.len()];
    let mut targ_used = vec![false; search.targets.len()];
    let found = search.run(&mut open_used, &mut targ_used, &mut Vec::new());
    let Some((q, p, f, steps)) = found else {
        let reason = search.first.take().unwrap_or(StepFailure::Numerical {
            from: Poles(Vec::new()),
            to: Poles(poles.to_vec()),
            why: format!("the search budget of {MAX_EXAMINED} groupings ran out"),
        });
        return Err(PlaceError::Infeasible {
            examined: search.examined,
            conditions: search
                .conditions
                .iter()
                .map(|(_, c)| *c)
                .collect::<Vec<_>>()
                .join(", "),
            reason,
        });
    };
    let closed = g - h * &f;
    let eig: Vec<C64> = closed.complex_eigenvalues().iter().copied().collect();
    let (achieved, _) = match_poles(poles, &eig);
    Ok(Placement {
        q,
        p,
        f,
        achieved,
        steps,
    })
}

#[cfg(test)]
mod tests;
