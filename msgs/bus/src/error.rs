//! The bus's typed errors: one small error per operation (the domain's config, a node, a
//! service, a port's creation, receive, send, notify, wait), each holding iceoryx2's own error,
//! and [`BusError`] over them.
//!
//! The context of a port's error is a [`Port`], a `Copy` value: the real-time loops map their
//! results with [`receive_failed`], [`send_failed`], [`notify_failed`], [`wait_failed`] (and
//! [`create_failed`] at set-up), which build nothing unless there is an error, and the message
//! is formatted only when it is shown. Set-up errors (nodes, services) name what they opened as
//! a `String`, made on error only.
//!
//! The iceoryx2 error is part of each message (its `Display` names its type and variant), not a
//! `source()`, so that `{e}` and `{e:#}` say it once.

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::client::RequestSendError;
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::prelude::SemanticStringError;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::builder::request_response::RequestResponseOpenOrCreateError;
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::server::ServerCreateError;
use iceoryx2::service::service_name::ServiceNameError;
use std::fmt;

/// One port of the bus, by its role (both sides' ports); each role is one port of one service
/// ([`Port::topic`]), and its `Display` (the role in words) is what the messages say.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Port {
    /// The plant's publisher of [`msgs::PlantSample`]s (real time).
    SamplePublisher,
    /// The controller's subscriber of samples (real time).
    SampleSubscriber,
    /// The controller's publisher of [`msgs::ActuatorCommand`]s (real time).
    CommandPublisher,
    /// The plant's subscriber of commands (real time).
    CommandSubscriber,
    /// The controller's notifier of the command event (real time).
    CommandNotifier,
    /// The plant's listener of the command event (real time).
    CommandListener,
    /// The plant's server of step requests (lock-step).
    StepServer,
    /// The controller's client of step requests (lock-step).
    StepClient,
    /// The controller's notifier of the step-request event (lock-step).
    StepRequestNotifier,
    /// The plant's listener of the step-request event (lock-step).
    StepRequestListener,
    /// The plant's notifier of the step-response event (lock-step).
    StepResponseNotifier,
    /// The controller's listener of the step-response event (lock-step).
    StepResponseListener,
}

impl Port {
    /// What the port is, in words.
    pub const fn role(self) -> &'static str {
        match self {
            Port::SamplePublisher => "sample publisher",
            Port::SampleSubscriber => "sample subscriber",
            Port::CommandPublisher => "command publisher",
            Port::CommandSubscriber => "command subscriber",
            Port::CommandNotifier => "command-event notifier",
            Port::CommandListener => "command-event listener",
            Port::StepServer => "step server",
            Port::StepClient => "step client",
            Port::StepRequestNotifier => "step-request notifier",
            Port::StepRequestListener => "step-request listener",
            Port::StepResponseNotifier => "step-response notifier",
            Port::StepResponseListener => "step-response listener",
        }
    }

    /// The topic of the port's service (`robotctl/<instance>/<topic>`).
    pub const fn topic(self) -> &'static str {
        match self {
            Port::SamplePublisher | Port::SampleSubscriber => msgs::TOPIC_SAMPLE,
            Port::CommandPublisher | Port::CommandSubscriber => msgs::TOPIC_COMMAND,
            Port::CommandNotifier | Port::CommandListener => msgs::TOPIC_COMMAND_EVENT,
            Port::StepServer | Port::StepClient => msgs::TOPIC_STEP,
            Port::StepRequestNotifier | Port::StepRequestListener => msgs::TOPIC_STEP_REQUEST_EVENT,
            Port::StepResponseNotifier | Port::StepResponseListener => {
                msgs::TOPIC_STEP_RESPONSE_EVENT
            }
        }
    }
}

impl fmt::Display for Port {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.role())
    }
}

/// The iceoryx2 config of an instance's domain cannot be made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid iceoryx2 file prefix {prefix:?}: {error}")]
pub struct DomainError {
    pub prefix: String,
    pub error: SemanticStringError,
}

/// A node cannot be made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NodeError {
    #[error("invalid iceoryx2 node name {name:?}: {error}")]
    Name {
        name: String,
        error: SemanticStringError,
    },
    #[error("cannot create iceoryx2 node {name:?}: {error}")]
    Create {
        name: String,
        error: NodeCreationFailure,
    },
}

/// A service cannot be opened (or created).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ServiceError {
    #[error("invalid service name {name:?}: {error}")]
    Name {
        name: String,
        error: ServiceNameError,
    },
    #[error("cannot open service {service}: {error}")]
    PublishSubscribe {
        service: String,
        error: PublishSubscribeOpenOrCreateError,
    },
    #[error("cannot open service {service}: {error}")]
    Event {
        service: String,
        error: EventOpenOrCreateError,
    },
    #[error("cannot open service {service}: {error}")]
    RequestResponse {
        service: String,
        error: RequestResponseOpenOrCreateError,
    },
}

/// A port cannot be created.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PortError {
    #[error("cannot create the {port}: {error}")]
    Publisher {
        port: Port,
        error: PublisherCreateError,
    },
    #[error("cannot create the {port}: {error}")]
    Subscriber {
        port: Port,
        error: SubscriberCreateError,
    },
    #[error("cannot create the {port}: {error}")]
    Notifier {
        port: Port,
        error: NotifierCreateError,
    },
    #[error("cannot create the {port}: {error}")]
    Listener {
        port: Port,
        error: ListenerCreateError,
    },
    #[error("cannot create the {port}: {error}")]
    Server {
        port: Port,
        error: ServerCreateError,
    },
    #[error("cannot create the {port}: {error}")]
    Client {
        port: Port,
        error: ClientCreateError,
    },
}

/// A receive (a sample, a command, a request, a response) failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cannot receive on the {port}: {error}")]
pub struct ReceiveError {
    pub port: Port,
    pub error: iceoryx2::port::ReceiveError,
}

/// A send (with its loan of shared memory) failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SendError {
    /// A sample, a command or a response.
    #[error("cannot send on the {port}: {error}")]
    Send {
        port: Port,
        error: iceoryx2::port::SendError,
    },
    /// A request.
    #[error("cannot send a request on the {port}: {error}")]
    Request { port: Port, error: RequestSendError },
}

/// A notification failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cannot notify on the {port}: {error}")]
pub struct NotifyError {
    pub port: Port,
    pub error: NotifierNotifyError,
}

/// Waiting for (or draining) a listener's events failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cannot wait for events on the {port}: {error}")]
pub struct WaitError {
    pub port: Port,
    pub error: ListenerWaitError,
}

/// Anything of the bus that failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("invalid instance name {0:?}: use 1-64 characters of letters, digits, '-' and '_'")]
    InvalidInstance(String),
    #[error(transparent)]
    Domain(#[from] DomainError),
    #[error(transparent)]
    Node(#[from] NodeError),
    #[error(transparent)]
    Service(#[from] ServiceError),
    #[error(transparent)]
    Port(#[from] PortError),
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    #[error(transparent)]
    Send(#[from] SendError),
    #[error(transparent)]
    Notify(#[from] NotifyError),
    #[error(transparent)]
    Wait(#[from] WaitError),
}

/// An iceoryx2 port-creation error, with the port it was for.
pub trait CreateFailure {
    fn at(self, port: Port) -> PortError;
}

macro_rules! create_failure {
    ($($ty:ty => $variant:ident),* $(,)?) => {$(
        impl CreateFailure for $ty {
            fn at(self, port: Port) -> PortError {
                PortError::$variant { port, error: self }
            }
        }
    )*};
}

create_failure! {
    PublisherCreateError => Publisher,
    SubscriberCreateError => Subscriber,
    NotifierCreateError => Notifier,
    ListenerCreateError => Listener,
    ServerCreateError => Server,
    ClientCreateError => Client,
}

/// An iceoryx2 send error, with the port it was sent on.
pub trait SendFailure {
    fn at(self, port: Port) -> SendError;
}

impl SendFailure for iceoryx2::port::SendError {
    fn at(self, port: Port) -> SendError {
        SendError::Send { port, error: self }
    }
}

impl SendFailure for RequestSendError {
    fn at(self, port: Port) -> SendError {
        SendError::Request { port, error: self }
    }
}

/// `map_err` of a port's creation: `builder.create().map_err(create_failed(Port::…))`.
pub fn create_failed<E: CreateFailure>(port: Port) -> impl FnOnce(E) -> BusError {
    move |e| e.at(port).into()
}

/// `map_err` of a receive (subscriber, server, pending response).
pub fn receive_failed(port: Port) -> impl FnOnce(iceoryx2::port::ReceiveError) -> BusError {
    move |error| ReceiveError { port, error }.into()
}

/// `map_err` of a send (publisher, active request, client).
pub fn send_failed<E: SendFailure>(port: Port) -> impl FnOnce(E) -> BusError {
    move |e| e.at(port).into()
}

/// `map_err` of a notification.
pub fn notify_failed(port: Port) -> impl FnOnce(NotifierNotifyError) -> BusError {
    move |error| NotifyError { port, error }.into()
}

/// `map_err` of a listener's wait or drain (`try_wait`, `timed_wait`).
pub fn wait_failed(port: Port) -> impl FnOnce(ListenerWaitError) -> BusError {
    move |error| WaitError { port, error }.into()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_port_and_what_failed() {
        let e = send_failed(Port::SamplePublisher)(iceoryx2::port::SendError::ConnectionCorrupted);
        assert_eq!(
            e.to_string(),
            "cannot send on the sample publisher: SendError::ConnectionCorrupted"
        );
        assert!(matches!(
            e,
            BusError::Send(SendError::Send {
                port: Port::SamplePublisher,
                ..
            })
        ));
        let e = receive_failed(Port::CommandSubscriber)(
            iceoryx2::port::ReceiveError::ExceedsMaxBorrows,
        );
        assert_eq!(
            e.to_string(),
            "cannot receive on the command subscriber: ReceiveError::ExceedsMaxBorrows"
        );
        let e = create_failed(Port::StepServer)(ServerCreateError::ExceedsMaxSupportedServers);
        assert!(matches!(
            e,
            BusError::Port(PortError::Server {
                port: Port::StepServer,
                error: ServerCreateError::ExceedsMaxSupportedServers
            })
        ));
        assert!(
            e.to_string()
                .starts_with("cannot create the step server: ServerCreateError::")
        );
        let e = send_failed(Port::StepClient)(RequestSendError::ExceedsMaxActiveRequests);
        assert!(
            e.to_string()
                .starts_with("cannot send a request on the step client: RequestSendError::")
        );
        let e = notify_failed(Port::StepResponseNotifier)(NotifierNotifyError::MissedDeadline);
        assert!(e.to_string().contains("step-response notifier"), "{e}");
        let e = wait_failed(Port::CommandListener)(ListenerWaitError::InternalFailure);
        assert!(
            e.to_string()
                .starts_with("cannot wait for events on the command-event listener"),
            "{e}"
        );
    }

    #[test]
    fn every_port_has_its_topic() {
        use Port::*;
        for p in [
            SamplePublisher,
            SampleSubscriber,
            CommandPublisher,
            CommandSubscriber,
            CommandNotifier,
            CommandListener,
            StepServer,
            StepClient,
            StepRequestNotifier,
            StepRequestListener,
            StepResponseNotifier,
            StepResponseListener,
        ] {
            assert_eq!(p.to_string(), p.role());
            assert!(!p.topic().is_empty());
        }
        // Small enough to pass around by value in the loops' results.
        assert!(size_of::<BusError>() <= 64, "{}", size_of::<BusError>());
    }
}
