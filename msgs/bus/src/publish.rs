//! The loops' sends and notifications, each with its typed error: [`publish`] (a sample, a
//! command), [`request`] (a lock-step client's step request), [`respond`] (a lock-step server's
//! response), [`notify`] (an event).
//!
//! On the bus's service flavour ([`crate::svc::PairService`]) a send allocates nothing once its
//! thread made its ports (a loan's shared state comes from the thread's pool):
//! `msgs/bus/tests/publish_no_alloc.rs`. Each is iceoryx2's loan, write and send (what
//! `send_copy` does), with the error mapped to the [`Port`] (built on error only).
//!
//! What iceoryx2 0.10 still allocates on these paths, whatever the flavour: a server's
//! [`receive`](iceoryx2::port::server::Server::receive) makes one `Arc<AtomicUsize>` per request
//! (`create_active_request`, `iceoryx2/src/port/server.rs`), so the lock-step plant allocates
//! once per step; and a port connecting to a peer that joined after it (at its next send or
//! receive) allocates that connection's resources.

use crate::error::{BusError, Port, notify_failed, send_failed};
use crate::service::Svc;
use core::fmt::Debug;
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::ZeroCopySend;

/// Send `value` on `publisher` (the `port`); the number of subscribers it reached.
#[inline]
pub fn publish<T: Debug + ZeroCopySend>(
    publisher: &Publisher<Svc, T, ()>,
    value: T,
    port: Port,
) -> Result<usize, BusError> {
    let sample = publisher
        .loan_uninit()
        .map_err(|e| send_failed(port)(iceoryx2::port::SendError::from(e)))?;
    sample
        .write_payload(value)
        .send()
        .map_err(send_failed(port))
}

/// Send the request `value` on `client` (the `port`); its pending response.
#[inline]
pub fn request<Req: Debug + ZeroCopySend, Res: Debug + ZeroCopySend>(
    client: &Client<Svc, Req, (), Res, ()>,
    value: Req,
    port: Port,
) -> Result<PendingResponse<Svc, Req, (), Res, ()>, BusError> {
    client.send_copy(value).map_err(send_failed(port))
}

/// Send the response `value` to `request` (on the server's `port`).
#[inline]
pub fn respond<Req: Debug + ZeroCopySend, Res: Debug + ZeroCopySend>(
    request: &ActiveRequest<Svc, Req, (), Res, ()>,
    value: Res,
    port: Port,
) -> Result<(), BusError> {
    request.send_copy(value).map_err(send_failed(port))
}

/// Raise `notifier`'s event (the `port`); the number of listeners it reached.
#[inline]
pub fn notify(notifier: &Notifier<Svc>, port: Port) -> Result<usize, BusError> {
    notifier.notify().map_err(notify_failed(port))
}
