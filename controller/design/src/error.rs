//! Why a design fails: [`DesignError`] (every kind), with the soft-contact design's own reasons
//! in [`SoftContactError`].

use crate::dlq::DlqError;
use crate::gramian::GramianError;
use crate::kalman::KalmanError;
use crate::place::{PlaceError, Poles};
use crate::trajectory::{ReadError, TimeGridError};
use gain_table::InvalidTable;
use std::path::PathBuf;

/// Why a design failed.
#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    #[error(transparent)]
    Dlq(#[from] DlqError),
    /// The trajectory file the spec names.
    #[error(transparent)]
    Trajectory(#[from] ReadError),
    /// No common final time of the periods.
    #[error(transparent)]
    TimeGrid(#[from] TimeGridError),
    /// The designed table is inconsistent (never for a correct design).
    #[error(transparent)]
    Table(#[from] InvalidTable),
    #[error(transparent)]
    Kalman(#[from] KalmanError),
    /// The linearized system is not first-order controllable or reconstructible on a window
    /// (LQG chapter, section 4; [`crate::gramian`]).
    #[error(transparent)]
    Gramian(#[from] GramianError),
    #[error(transparent)]
    SoftContact(Box<SoftContactError>),
    #[error("{0}")]
    Unsupported(String),
    #[error(
        "period {period_ms} ms, interval {k}: the designed input u{input} = {value:.3} is beyond the bound {bound}: the reference is too fast for the robot at this period (the thesis: choose another reference, or make R > 0)"
    )]
    BeyondBounds {
        period_ms: f64,
        k: usize,
        input: usize,
        value: f64,
        bound: f64,
    },
    #[error(
        "{}: the trajectory lasts {duration_s} s, which is not a multiple of the periods {periods} (the common final time would be {t_final_s} s), and it does not end at rest (final velocities {final_velocity:?}), so it cannot be held there until then; its input is not stretched (a time-scaled time-optimal input is not the time-optimal input of the longer motion, nor consistent with the dynamics): produce the file with a duration on the grid of the periods, or ending at rest",
        file.display()
    )]
    FileOffGrid {
        file: PathBuf,
        duration_s: f64,
        periods: String,
        t_final_s: f64,
        final_velocity: Vec<f64>,
    },
    #[error(
        "interval {k}: the reference angles ({q1_rad}, {q2_rad}) rad are outside the grid of [design.regions] (q_min_rad {q_min_rad:?}, q_max_rad {q_max_rad:?})"
    )]
    OutsideRegions {
        k: usize,
        q1_rad: f64,
        q2_rad: f64,
        q_min_rad: [f64; 2],
        q_max_rad: [f64; 2],
    },
}

/// Why a soft-contact design fails.
#[derive(Debug, thiserror::Error)]
pub enum SoftContactError {
    #[error("period {period_ms} ms: the prescribed poles {poles}: {error}")]
    Place {
        period_ms: f64,
        poles: Poles,
        error: PlaceError,
    },
    #[error(
        "period {period_ms} ms: the position loop pushes away from its reference (K1 + K2 = {sum} <= 0): no static contact force"
    )]
    NoStiffness { period_ms: f64, sum: f64 },
    #[error(
        "period {period_ms} ms: the predictor is not stable (|eig(Phi - HC)| = {abs}): is (Phi, C) detectable?"
    )]
    PredictorUnstable { period_ms: f64, abs: f64 },
    #[error(
        "period {period_ms} ms: in contact with the barrier the loop is unstable (|z| = {abs} of the in-contact plant under the free-motion compensator{with_force}): choose slower poles or a slower force loop"
    )]
    InContactUnstable {
        period_ms: f64,
        abs: f64,
        with_force: &'static str,
    },
    #[error(
        "period {period_ms} ms: max_correction_m = {max_m} m leaves no room: the force loop needs {needed_m:.6} m of correction for the preload at this static stiffness, and twice that is the bound's minimum"
    )]
    CorrectionBound {
        period_ms: f64,
        max_m: f64,
        needed_m: f64,
    },
}

impl From<SoftContactError> for DesignError {
    fn from(e: SoftContactError) -> Self {
        DesignError::SoftContact(Box::new(e))
    }
}
