//! The plumbing both processes of the pair use, and nothing of either side's logic.
//!
//! - [`service`] (re-exported at the root): the instance's iceoryx2 domain, service names and
//!   port settings.
//! - [`error`] (re-exported at the root): the bus's typed errors, one per operation, and the
//!   [`Port`]s they name.
//! - [`domain`]: what an instance's domain leaves in /dev/shm and /tmp/iceoryx2, the
//!   [`DomainGuard`] that removes it, the refusal of another user's files, the live nodes.
//! - [`svc`]: the bus's iceoryx2 service flavour, `ipc::Service` whose loans allocate nothing
//!   (their shared state comes from a pool of the thread).
//! - [`publish`] (re-exported at the root): the loops' sends and notifications, with their typed
//!   errors.
//! - [`clock`]: CLOCK_MONOTONIC stamps and absolute-deadline sleep.
//! - [`rtsetup`]: the real-time set-up of a process or thread (mlockall, SCHED_FIFO, pinning).
//! - [`probe`]: marks at a real-time loop's first and last iteration, for the tests that measure
//!   a loop's thread.
//! - [`sys`]: the one `unsafe` of the bus (borrowing an iceoryx2 listener's descriptor).
//!
//! Knows nothing about plant models, designs, gain tables or the controller's loop.

pub mod clock;
pub mod domain;
pub mod error;
pub mod probe;
pub mod publish;
pub mod rtsetup;
pub mod service;
pub mod stdout;
pub mod svc;
pub mod sys;

pub use domain::{DomainGuard, check_instance, config, domain_prefix};
pub use error::*;
pub use publish::*;
pub use service::*;
