//! Pure design mathematics of robotctl: what the offline tools compute, and nothing else.
//!
//! Read top-down:
//! - [`spec`]: the `[design]` section validated into a [`spec::DesignSpec`], the dispatch
//!   [`spec::design`] to the design of each kind, and the X-Y robot's tracker and regulator.
//! - [`dlq`]: the digital LQ regulator and tracker with the inter-sample behaviour of a
//!   zero-order-hold input (thesis eqs. (24)-(28)), and the discretizations it rests on.
//! - [`kalman`]: the one-step Kalman predictor ([22]-[28]); [`lqg`]: the digital LQG
//!   compensator of the IBM 7535 arm ([35]-[47]).
//! - [`linearize`]: analytic and numerical Jacobians; [`armdesign`]: the NASA report's two
//!   linearizations of an arm (gravity regions, perturbation about a nominal).
//! - [`place`]: discrete LQ regulators with prescribed eigenvalues (optimal pole placement);
//!   [`softcontact`]: soft positioning of the linear motor against the barrier.
//! - [`trajectory`]: reference trajectories (type, interpolation, CSV text, quintic motions).
//! - [`timeopt`]: time-optimal control (bang-bang, the Pontryagin test, control
//!   parameterization).
//!
//! Knows nothing about iceoryx2, tokio, clap, plotters, the runtime or the control plane.

pub mod armdesign;
pub mod dlq;
pub mod kalman;
pub mod linearize;
pub mod lqg;
pub mod place;
pub mod softcontact;
pub mod spec;
pub mod timeopt;
pub mod trajectory;

#[cfg(test)]
mod testing;
