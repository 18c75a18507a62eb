//! The fleet bridge: the pairs of a host on a Zenoh network, for fleets and remote operators,
//! without touching their real-time path.
//!
//! The shared-memory bus ends at the host. `robotctl-bridge serve` runs beside the pairs, as
//! their user: it finds their control sockets, takes each one's live feed through the plane's
//! `subscribe` request, publishes status, telemetry and events on Zenoh, and serves the control
//! plane as a queryable that forwards each request to the daemon's socket, so the daemon's uid
//! check stays where it is ([`serve`]). `robotctl-bridge ctl` and `fleet` are the remote side
//! ([`client`]). The keys are in [`keys`], what may serve `ctl` in [`security`], the status
//! payload in [`status`].
//!
//! Zenoh (the `zenoh` crate, TCP and TLS links only) is this crate's alone: the runtime, design
//! and model crates never see it (`tests/tests/architecture.rs`).

pub mod cli;
pub mod client;
pub mod keys;
pub mod security;
pub mod serve;
pub mod status;
