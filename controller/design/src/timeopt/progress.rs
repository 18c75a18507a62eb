//! How far a search has got, and why it stopped.
//!
//! A [`Meter`] is a few atomics the solvers of [`super`] update after every iteration (when
//! their options carry one): the iterations so far, the last final time and the last
//! infeasibility. Another thread reads it to draw a progress line (`trajopt`, `bangbang` on a
//! terminal); the solver never waits for it, prints or allocates for it.
//!
//! [`Stop`] is why one run ended.

use std::fmt;
use std::sync::atomic::{AtomicU64, Ordering};

/// The figures of a running search (module text).
#[derive(Debug, Default)]
pub struct Meter {
    iterations: AtomicU64,
    t_final_bits: AtomicU64,
    violation_bits: AtomicU64,
}

/// One reading of a [`Meter`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Iterations of every run so far (SQP and Levenberg-Marquardt).
    pub iterations: u64,
    /// The final time of the last iterate (s); `NaN` before the first.
    pub t_final_s: f64,
    /// The last iterate's constraint violation (infinity norm; the terminal residual's norm
    /// in the Levenberg-Marquardt phase); `NaN` before the first.
    pub violation: f64,
}

impl Meter {
    /// A meter with no iterations yet (usable in a `static`).
    pub const fn new() -> Self {
        Self {
            iterations: AtomicU64::new(0),
            // f64::NAN's bits.
            t_final_bits: AtomicU64::new(0x7ff8_0000_0000_0000),
            violation_bits: AtomicU64::new(0x7ff8_0000_0000_0000),
        }
    }

    /// One more iteration ended at `t_final_s` with this violation.
    pub fn iteration(&self, t_final_s: f64, violation: f64) {
        self.iterations.fetch_add(1, Ordering::Relaxed);
        self.t_final_bits
            .store(t_final_s.to_bits(), Ordering::Relaxed);
        self.violation_bits
            .store(violation.to_bits(), Ordering::Relaxed);
    }

    pub fn read(&self) -> Reading {
        Reading {
            iterations: self.iterations.load(Ordering::Relaxed),
            t_final_s: f64::from_bits(self.t_final_bits.load(Ordering::Relaxed)),
            violation: f64::from_bits(self.violation_bits.load(Ordering::Relaxed)),
        }
    }
}

/// Two meters are equal when they are the same meter (options compare by the meter they feed).
impl PartialEq for Meter {
    fn eq(&self, other: &Self) -> bool {
        std::ptr::eq(self, other)
    }
}

/// Why one run of a solver ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stop {
    /// Its convergence test was met (feasible and stationary).
    Converged,
    /// Feasible for many iterations in a row over which the objective no longer fell (by at
    /// most a relative 1e-7 over 30 iterations, [`super::sqp::SqpOptions::settle_iterations`],
    /// or over 10 before the trust region collapsed): a converged end where the trust region
    /// holds the step small, as at a kink of the Coulomb friction's stick-slip band. Counts as
    /// converged.
    Settled,
    /// It used all its iterations.
    IterationCap,
    /// Its step shrank to nothing before the test was met (the trust region, or the
    /// Levenberg-Marquardt damping, found no step that makes progress).
    StepTooSmall,
}

impl Stop {
    /// The name in JSON results: `converged`, `settled`, `iteration_cap`, `step_too_small`.
    pub fn name(self) -> &'static str {
        match self {
            Stop::Converged => "converged",
            Stop::Settled => "settled",
            Stop::IterationCap => "iteration_cap",
            Stop::StepTooSmall => "step_too_small",
        }
    }
}

impl Stop {
    /// Whether the run counts as converged (`Converged` or `Settled`).
    pub fn converged(self) -> bool {
        matches!(self, Stop::Converged | Stop::Settled)
    }
}

impl fmt::Display for Stop {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Stop::Converged => "converged",
            Stop::Settled => "settled (the final time no longer fell)",
            Stop::IterationCap => "the iteration cap was reached",
            Stop::StepTooSmall => "the step became too small to make progress",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_meter_counts_and_keeps_the_last_iterate() {
        static M: Meter = Meter::new();
        let r = M.read();
        assert_eq!(r.iterations, 0);
        assert!(r.t_final_s.is_nan() && r.violation.is_nan());
        M.iteration(1.5, 1e-3);
        M.iteration(1.25, 2e-9);
        assert_eq!(
            M.read(),
            Reading {
                iterations: 2,
                t_final_s: 1.25,
                violation: 2e-9
            }
        );
        let other = Meter::new();
        assert_eq!(M, M);
        assert_ne!(&M, &other);
    }

    #[test]
    fn stops_have_names_and_sentences() {
        assert_eq!(Stop::IterationCap.name(), "iteration_cap");
        assert_eq!(Stop::StepTooSmall.name(), "step_too_small");
        assert_eq!(
            Stop::IterationCap.to_string(),
            "the iteration cap was reached"
        );
    }
}
