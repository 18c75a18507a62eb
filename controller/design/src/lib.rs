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
//! - [`gramian`]: the checks of the LQG chapter's section 4 before a design: first-order
//!   controllability and reconstructibility of the linearized, discretized system over windows
//!   of intervals (the report per period, [`design_checked`], and the refusal).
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
pub mod grid;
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
///
/// The table of [`design_checked`] (the same checks and refusals), without the report.
pub fn design(
    plant: &PlantConfig,
    spec: &DesignSpec,
    progress: impl FnMut(usize, usize),
) -> Result<GainTable, DesignError> {
    design_checked(plant, spec, progress).map(|d| d.table)
}

/// A design's table and its first-order checks per period ([`gramian`]).
#[derive(Debug, Clone)]
pub struct Designed {
    pub table: GainTable,
    /// One per period where the kind is checked, in the table's order: the LQG design
    /// (controllability and reconstructibility), the arm's perturbation design and the X-Y
    /// table's tracker and perturbation controller (controllability); empty for
    /// `"gravity_regions"` and `"soft_contact"`.
    pub gramians: Vec<gramian::GramianReport>,
}

/// Design the table of `spec` (see [`design()`]) with the checks of the LQG chapter's section 4
/// on the linearized, discretized intervals of each period ([`gramian`]): refused
/// ([`gramian::GramianError`] in [`DesignError::Gramian`]) where a window is not first-order
/// controllable or reconstructible, reported per window otherwise.
pub fn design_checked(
    plant: &PlantConfig,
    spec: &DesignSpec,
    progress: impl FnMut(usize, usize),
) -> Result<Designed, DesignError> {
    let (table, gramians) = match spec.kind {
        DesignKind::Lqg => lqg::design_lqg(plant, spec, progress)?,
        DesignKind::SoftContact => (
            softcontact::design_soft_contact(plant, spec, progress)?,
            Vec::new(),
        ),
        DesignKind::GravityRegions(_) => armdesign::design_arm(plant, spec, progress)?,
        DesignKind::Perturbation if plant.preset.is_arm() => {
            armdesign::design_arm(plant, spec, progress)?
        }
        DesignKind::Tracker | DesignKind::Perturbation => {
            let table = xy::design_xy(plant, spec, progress)?;
            let gramians = xy_checks(plant, spec, &table)?;
            (table, gramians)
        }
    };
    Ok(Designed { table, gramians })
}

/// The X-Y table's checks: its linear part is constant, so every interval of a period is the
/// zero-order-hold discretization of `(A, B)` (with the input delay's split), checked over the
/// table's horizon with the states scaled by the regulator's weights (the tracker's, or the
/// perturbation controller's; Bryson's rule) and the inputs by the actuator bounds.
fn xy_checks(
    plant: &PlantConfig,
    spec: &DesignSpec,
    table: &GainTable,
) -> Result<Vec<gramian::GramianReport>, DesignError> {
    // The design's own model (the backlash axis's inertia, the DC motors' reduced form). A
    // design on the full DC-motor model (`actuator_model = "full"`) is checked on its reduced
    // model too: the electrical poles (`e^(-T R/L)` per interval, 0.7 % at 10 ms and 2 ms)
    // make the transition over a window nearly singular, and the Gramian to zero
    // `Phi^-1 R Phi^-T` then numerically singular (the currents' directions grow as
    // `e^(2 W T R/L)` against the mechanical ones) although they are the easiest to bring to
    // zero: they decay by themselves. The mechanical part is what the check is for.
    let xy = plant_model::xy_table::XyTable::new(xy::design_params(plant, spec));
    let (a, b) = xy.linear_part();
    xy_checks_n::<4>(plant, spec, table, (&a, &b))
}

fn xy_checks_n<const N: usize>(
    plant: &PlantConfig,
    spec: &DesignSpec,
    table: &GainTable,
    (a, b): (&nalgebra::SMatrix<f64, N, N>, &nalgebra::SMatrix<f64, N, 2>),
) -> Result<Vec<gramian::GramianReport>, DesignError> {
    let w = spec.perturbation.as_ref().unwrap_or(&spec.tracker);
    let scales = gramian::Scales::new(
        &gramian::bryson_scale(&w.q, &w.h),
        &plant.input_bounds(),
        &[1.0],
    );
    let zero = (
        nalgebra::SMatrix::<f64, N, N>::zeros(),
        nalgebra::Matrix2::zeros(),
    );
    table
        .periods
        .iter()
        .map(|p| {
            let tau_s = spec.input_delay_ns as f64 * 1e-9;
            // Per interval (an unequally sampled period's lengths vary), one discretization
            // per run of equal lengths.
            let mut steps = Vec::with_capacity(p.horizon as usize);
            let mut last: Option<(u64, gramian::Step<N, 2>)> = None;
            for k in 0..p.horizon as usize {
                let len_ns = p.interval_ns(k);
                let step = match last {
                    Some((l, st)) if l == len_ns => st,
                    _ => {
                        let t_s = len_ns as f64 * 1e-9;
                        let d =
                            dlq::delay::discretize_lti_delayed(a, b, &zero.0, &zero.1, t_s, tau_s)?;
                        gramian::Step::from(&d)
                    }
                };
                last = Some((len_ns, step));
                steps.push(step);
            }
            let h = gramian::Horizon {
                period_ns: p.period_ns,
                window: spec.gramian_window,
                times_s: if p.is_uniform() {
                    Vec::new()
                } else {
                    p.times_ns().iter().map(|&t| t as f64 * 1e-9).collect()
                },
            };
            Ok(h.controllability(&steps, &scales)?)
        })
        .collect()
}

#[cfg(test)]
mod testing;
