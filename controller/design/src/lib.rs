//! Pure design mathematics of robotctl: what the offline tools compute, and nothing else.
//!
//! Read top-down:
//! - [`design()`]: the design of a validated spec, dispatched to the design of its kind.
//! - [`spec`]: the `[design]` section as written and validated into a [`spec::DesignSpec`]
//!   (with [`spec::soft_contact`]), and the reference it names; [`error`]: why a design fails.
//! - [`xy`]: the X-Y robot's tracker and perturbation controller; [`armdesign`]: the NASA
//!   report's two linearizations of an arm (gravity regions, perturbation about a nominal);
//!   [`lqg`]: the digital LQG compensator of the IBM 7535 arm ([35]-[47]); [`softcontact`]:
//!   soft positioning of the linear motor against the barrier.
//! - [`assemble`]: a design's periods into a validated gain table; [`hash`]: the model's and
//!   the design's hashes in its header.
//! - [`dlq`]: the digital LQ regulator and tracker with the inter-sample behaviour of a
//!   zero-order-hold input (thesis eqs. (24)-(28)), and the discretizations it rests on.
//! - [`kalman`]: the one-step Kalman predictor ([22]-[28]).
//! - [`linearize`]: analytic and numerical Jacobians.
//! - [`place`]: discrete LQ regulators with prescribed eigenvalues (optimal pole placement).
//! - [`trajectory`]: reference trajectories (type, interpolation, CSV text, quintic motions, the
//!   common final time).
//! - [`timeopt`]: time-optimal control (bang-bang, the Pontryagin test, control
//!   parameterization).
//!
//! Knows nothing about iceoryx2, tokio, clap, plotters, the runtime or the control plane, and
//! writes no file (it reads the trajectory file a `[design]` names).

pub mod armdesign;
pub mod assemble;
pub mod dlq;
pub mod error;
pub mod gramian;
pub mod hash;
pub mod kalman;
pub mod linearize;
pub mod lqg;
pub mod place;
pub mod softcontact;
pub mod spec;
pub mod timeopt;
pub mod trajectory;
pub mod xy;

use error::DesignError;
use gain_table::GainTable;
use plant_model::config::PlantConfig;
use spec::{DesignKind, DesignSpec};

/// Design the table of `spec`. `progress(done, total)` is called per period.
///
/// The X-Y table has the tracker and the perturbation controller ([`xy`]); the arms their own
/// designs: `kind = "lqg"` ([`lqg`]), and the NASA report's two linearizations
/// ([`armdesign`]): `kind = "gravity_regions"` with `[design.regions]`, and
/// `kind = "perturbation"` on an arm preset (the top-level `q, r, h` are then the regulator's
/// weights, and there is no `[design.perturbation]`). All three read
/// `[design.trajectory] kind = "file"` with the file's input as the nominal input. The linear
/// motor has `kind = "soft_contact"` ([`softcontact`]).
pub fn design(
    plant: &PlantConfig,
    spec: &DesignSpec,
    progress: impl FnMut(usize, usize),
) -> Result<GainTable, DesignError> {
    match spec.kind {
        DesignKind::Lqg => lqg::design_lqg(plant, spec, progress),
        DesignKind::SoftContact => softcontact::design_soft_contact(plant, spec, progress),
        DesignKind::GravityRegions(_) => armdesign::design_arm(plant, spec, progress),
        DesignKind::Perturbation if plant.preset.is_arm() => {
            armdesign::design_arm(plant, spec, progress)
        }
        DesignKind::Tracker | DesignKind::Perturbation => xy::design_xy(plant, spec, progress),
    }
}

#[cfg(test)]
mod testing;
