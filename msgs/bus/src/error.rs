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
    /// The plant's publisher of [`msgs::TrueStateBatch`]es (both modes).
    TruthPublisher,
    /// The controller's subscriber of the true state between the samples (its collector).
    TruthSubscriber,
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
            Port::TruthPublisher => "true-state publisher",
            Port::TruthSubscriber => "true-state subscriber",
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
            Port::TruthPublisher | Port::TruthSubscriber => msgs::TOPIC_TRUTH,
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
    #[error("cannot create iceoryx2 node {name:?}: {}", said(.hint, .error))]
    Create {
        name: String,
        error: NodeCreationFailure,
        /// What it means and what to do ([`sentence`]), empty when there is nothing to add.
        hint: String,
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
    #[error("cannot open service {service}: {}", said(.hint, .error))]
    PublishSubscribe {
        service: String,
        error: PublishSubscribeOpenOrCreateError,
        hint: String,
    },
    #[error("cannot open service {service}: {}", said(.hint, .error))]
    Event {
        service: String,
        error: EventOpenOrCreateError,
        hint: String,
    },
    #[error("cannot open service {service}: {}", said(.hint, .error))]
    RequestResponse {
        service: String,
        error: RequestResponseOpenOrCreateError,
        hint: String,
    },
}

/// A port cannot be created.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PortError {
    #[error("cannot create the {port}: {}", port_said(.error))]
    Publisher {
        port: Port,
        error: PublisherCreateError,
    },
    #[error("cannot create the {port}: {}", port_said(.error))]
    Subscriber {
        port: Port,
        error: SubscriberCreateError,
    },
    #[error("cannot create the {port}: {}", port_said(.error))]
    Notifier {
        port: Port,
        error: NotifierCreateError,
    },
    #[error("cannot create the {port}: {}", port_said(.error))]
    Listener {
        port: Port,
        error: ListenerCreateError,
    },
    #[error("cannot create the {port}: {}", port_said(.error))]
    Server {
        port: Port,
        error: ServerCreateError,
    },
    #[error("cannot create the {port}: {}", port_said(.error))]
    Client {
        port: Port,
        error: ClientCreateError,
    },
}

/// The sentence of a port's creation error a user can meet: a second process of the kind on
/// the instance (each of the bus's services has one publisher, one server, one client).
fn port_hint(error: &dyn fmt::Display) -> Option<&'static str> {
    let name = error.to_string();
    let [_, variant] = name.split("::").collect::<Vec<_>>()[..] else {
        return None;
    };
    match variant {
        "ExceedsMaxSupportedPublishers"
        | "ExceedsMaxSupportedServers"
        | "ExceedsMaxSupportedClients" => Some(
            "another process of the instance holds it (one per instance: a second plant or controller on it, or one still stopping); stop that process, or use another --instance",
        ),
        "ExceedsMaxSupportedSubscribers"
        | "ExceedsMaxSupportedNotifiers"
        | "ExceedsMaxSupportedListeners" => Some(
            "the instance has all the ports of this kind its service allows (more processes on it than a pair and its watchers); stop those that are not the pair's, or use another --instance",
        ),
        _ => None,
    }
}

/// A port error's sentence, then iceoryx2's name in parentheses (or the name alone).
fn port_said(error: &dyn fmt::Display) -> String {
    match port_hint(error) {
        Some(h) => format!("{h} (iceoryx2: {error})"),
        None => error.to_string(),
    }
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

/// A file of an instance's domain that belongs to another user.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "instance {instance:?} cannot be used: {} belongs to uid {uid}, not to this user (uid {ours}); it is another user's file under the instance's prefix rctl_{instance}_ and is not touched: ask its owner (or root) to remove it, or use another --instance",
    .path.display()
)]
pub struct ForeignFile {
    pub instance: String,
    pub path: std::path::PathBuf,
    pub uid: u32,
    pub ours: u32,
}

/// Anything of the bus that failed.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("invalid instance name {0:?}: use 1-64 characters of letters, digits, '-' and '_'")]
    InvalidInstance(String),
    #[error(transparent)]
    Domain(#[from] DomainError),
    #[error(transparent)]
    ForeignFile(Box<ForeignFile>),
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

/// The iceoryx2 set-up failures a user can meet, by what they mean for the instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trouble {
    /// The service exists with other message types or settings (another build, version or
    /// program on the instance).
    Incompatible,
    /// The service was left half made (its maker died while making it) or is damaged.
    HalfMade,
    /// This user may not open or create the instance's files.
    Permissions,
    /// iceoryx2 failed inside: typically a damaged file of the instance's domain.
    Internal,
    /// The domain's node ids cannot be made: its management segment is damaged or not
    /// iceoryx2's.
    NodeId,
    /// More processes on the instance than its services allow.
    TooManyNodes,
    /// A signal interrupted the call.
    Interrupted,
}

/// What a failure of iceoryx2 means, where it is one a user can meet.
pub trait Classify {
    fn trouble(&self) -> Option<Trouble>;
}

impl Classify for NodeCreationFailure {
    fn trouble(&self) -> Option<Trouble> {
        Some(match self {
            NodeCreationFailure::InsufficientPermissions => Trouble::Permissions,
            NodeCreationFailure::InternalError | NodeCreationFailure::SystemCorrupted => {
                Trouble::Internal
            }
            NodeCreationFailure::UnableToGenerateUniqueNodeId => Trouble::NodeId,
        })
    }
}

impl Classify for PublishSubscribeOpenOrCreateError {
    fn trouble(&self) -> Option<Trouble> {
        use iceoryx2::service::builder::publish_subscribe::{
            PublishSubscribeCreateError as C, PublishSubscribeOpenError as O,
        };
        match self {
            Self::SystemInFlux => Some(Trouble::HalfMade),
            Self::PublishSubscribeOpenError(e) => match e {
                O::Interrupt => Some(Trouble::Interrupted),
                O::DoesNotExist => None,
                O::InternalFailure | O::UnableToCreateServiceTag => Some(Trouble::Internal),
                O::InsufficientPermissions => Some(Trouble::Permissions),
                O::ServiceInCorruptedState | O::HangsInCreation | O::IsMarkedForDestruction => {
                    Some(Trouble::HalfMade)
                }
                O::ExceedsMaxNumberOfNodes => Some(Trouble::TooManyNodes),
                _ => Some(Trouble::Incompatible),
            },
            Self::PublishSubscribeCreateError(e) => match e {
                C::Interrupt => Some(Trouble::Interrupted),
                C::InsufficientPermissions => Some(Trouble::Permissions),
                C::ServiceInCorruptedState
                | C::HangsInCreation
                | C::AlreadyExists
                | C::IsBeingCreatedByAnotherInstance => Some(Trouble::HalfMade),
                C::SubscriberBufferMustBeLargerThanHistorySize => None,
                _ => Some(Trouble::Internal),
            },
        }
    }
}

impl Classify for EventOpenOrCreateError {
    fn trouble(&self) -> Option<Trouble> {
        use iceoryx2::service::builder::event::{EventCreateError as C, EventOpenError as O};
        match self {
            Self::SystemInFlux => Some(Trouble::HalfMade),
            Self::EventOpenError(e) => match e {
                O::Interrupt => Some(Trouble::Interrupted),
                O::DoesNotExist => None,
                O::InternalFailure | O::UnableToCreateServiceTag => Some(Trouble::Internal),
                O::InsufficientPermissions => Some(Trouble::Permissions),
                O::ServiceInCorruptedState | O::HangsInCreation | O::IsMarkedForDestruction => {
                    Some(Trouble::HalfMade)
                }
                O::ExceedsMaxNumberOfNodes => Some(Trouble::TooManyNodes),
                _ => Some(Trouble::Incompatible),
            },
            Self::EventCreateError(e) => match e {
                C::Interrupt => Some(Trouble::Interrupted),
                C::InsufficientPermissions => Some(Trouble::Permissions),
                C::ServiceInCorruptedState
                | C::AlreadyExists
                | C::IsBeingCreatedByAnotherInstance => Some(Trouble::HalfMade),
                C::EventIdExceedsMaxSupportedValue => None,
                _ => Some(Trouble::Internal),
            },
        }
    }
}

impl Classify for RequestResponseOpenOrCreateError {
    fn trouble(&self) -> Option<Trouble> {
        use iceoryx2::service::builder::request_response::{
            RequestResponseCreateError as C, RequestResponseOpenError as O,
        };
        match self {
            Self::SystemInFlux => Some(Trouble::HalfMade),
            Self::RequestResponseOpenError(e) => match e {
                O::Interrupt => Some(Trouble::Interrupted),
                O::DoesNotExist => None,
                O::InternalFailure | O::UnableToCreateServiceTag => Some(Trouble::Internal),
                O::InsufficientPermissions => Some(Trouble::Permissions),
                O::ServiceInCorruptedState | O::HangsInCreation | O::IsMarkedForDestruction => {
                    Some(Trouble::HalfMade)
                }
                O::ExceedsMaxNumberOfNodes => Some(Trouble::TooManyNodes),
                _ => Some(Trouble::Incompatible),
            },
            Self::RequestResponseCreateError(e) => match e {
                C::Interrupt => Some(Trouble::Interrupted),
                C::InsufficientPermissions => Some(Trouble::Permissions),
                C::ServiceInCorruptedState
                | C::HangsInCreation
                | C::AlreadyExists
                | C::IsBeingCreatedByAnotherInstance => Some(Trouble::HalfMade),
                _ => Some(Trouble::Internal),
            },
        }
    }
}

/// A live node of an instance: its name and the pid of its process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveNode {
    pub name: String,
    pub pid: u32,
}

/// The machine's state that a sentence names: the live nodes of the instance in other
/// processes, iceoryx2's root folder when it is not this user's, the instance's files.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Scene {
    /// The live nodes of the instance in other processes.
    pub others: Vec<LiveNode>,
    /// iceoryx2's root folder, when it belongs to another user: (path, owner, mode).
    pub foreign_root: Option<(String, u32, u32)>,
    /// This process's effective uid.
    pub ours: u32,
    /// Files of the instance's domain in /dev/shm and /tmp/iceoryx2.
    pub files: usize,
}

/// `pid N (name), pid M (name)`.
pub fn holders(nodes: &[LiveNode]) -> String {
    let mut s = String::new();
    for (i, n) in nodes.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        s.push_str(&format!("pid {} ({})", n.pid, n.name));
    }
    s
}

/// What `trouble` means for `instance` on the machine `scene` shows, and what to do: the
/// sentence of a node's or a service's error.
pub fn sentence(trouble: Trouble, instance: &str, scene: &Scene) -> String {
    let alive = if scene.others.is_empty() {
        "no process of the instance is alive".to_string()
    } else {
        format!("alive on the instance: {}", holders(&scene.others))
    };
    let cleanup = format!(
        "with no process of the instance running, `controller launch --instance {instance}` removes its leftovers (or remove /tmp/iceoryx2/services/rctl_{instance}_*, /tmp/iceoryx2/nodes/rctl_{instance}_* and /dev/shm/rctl_{instance}_*)"
    );
    // iceoryx2's folder of another user, closed to this one: whatever iceoryx2 says of it
    // (`InsufficientPermissions`, `InternalError` at a node's creation), that is the cause.
    if let (Some((root, uid, mode)), Trouble::Permissions | Trouble::Internal | Trouble::NodeId) =
        (&scene.foreign_root, trouble)
    {
        return format!(
            "{root} belongs to uid {uid}, not to this user (uid {}), with mode {mode:04o}: iceoryx2 keeps the files of every program's domains there; ask uid {uid} to remove it (with no iceoryx2 program running; it is made again by the next one) or to open it to this user, or run as uid {uid}",
            scene.ours
        );
    }
    match trouble {
        Trouble::Incompatible => format!(
            "instance {instance:?} has this service with other message types or settings (made by another build or version of robotctl, or another program; {alive}): stop that process, or use another --instance"
        ),
        Trouble::HalfMade if scene.others.is_empty() => format!(
            "instance {instance:?} has this service half made: a process of the instance died while making it (killed at its start), and {alive}; {cleanup}"
        ),
        Trouble::HalfMade => format!(
            "instance {instance:?} has this service half made or being made by another process ({alive}): stop those processes, then launch again"
        ),
        Trouble::Permissions => format!(
            "files of instance {instance:?} in /dev/shm or /tmp/iceoryx2 cannot be opened by this user (uid {}) ({alive}): use another --instance, or run as their owner",
            scene.ours
        ),
        Trouble::Internal => format!(
            "iceoryx2 failed inside, typically on a damaged file of instance {instance:?} ({} of its files in /dev/shm and /tmp/iceoryx2; {alive}); {cleanup}; or use another --instance",
            scene.files
        ),
        Trouble::NodeId => format!(
            "the node ids of instance {instance:?} cannot be made: its management segment /dev/shm/rctl_{instance}_*.global_mgmt is damaged or not iceoryx2's ({alive}); {cleanup}; or use another --instance"
        ),
        Trouble::TooManyNodes => format!(
            "more processes use instance {instance:?} than its services allow ({alive}): stop those that are not the pair's, or use another --instance"
        ),
        Trouble::Interrupted => "interrupted by a signal".to_string(),
    }
}

/// `hint (iceoryx2: error)`, or the error alone without a hint.
fn said<'a>(hint: &'a str, error: &'a dyn fmt::Display) -> impl fmt::Display + 'a {
    struct Said<'a>(&'a str, &'a dyn fmt::Display);
    impl fmt::Display for Said<'_> {
        fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            if self.0.is_empty() {
                write!(f, "{}", self.1)
            } else {
                write!(f, "{} (iceoryx2: {})", self.0, self.1)
            }
        }
    }
    Said(hint, error)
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
        assert_eq!(
            e.to_string(),
            "cannot create the step server: another process of the instance holds it (one per instance: a second plant or controller on it, or one still stopping); stop that process, or use another --instance (iceoryx2: ServerCreateError::ExceedsMaxSupportedServers)"
        );
        let e = create_failed(Port::CommandSubscriber)(
            SubscriberCreateError::ExceedsMaxSupportedSubscribers,
        );
        assert!(
            e.to_string().starts_with(
                "cannot create the command subscriber: the instance has all the ports of this kind"
            ),
            "{e}"
        );
        let e = create_failed(Port::CommandListener)(ListenerCreateError::ResourceCreationFailed);
        assert_eq!(
            e.to_string(),
            "cannot create the command-event listener: ListenerCreateError::ResourceCreationFailed"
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
    fn the_errors_a_user_meets_are_classified() {
        use iceoryx2::service::builder::event::EventOpenError;
        use iceoryx2::service::builder::publish_subscribe::{
            PublishSubscribeCreateError as C, PublishSubscribeOpenError as O,
        };
        use iceoryx2::service::builder::request_response::RequestResponseOpenError;
        type Ps = PublishSubscribeOpenOrCreateError;
        for (e, t) in [
            (
                Ps::PublishSubscribeOpenError(O::IncompatibleTypes),
                Trouble::Incompatible,
            ),
            (
                Ps::PublishSubscribeOpenError(O::DoesNotSupportRequestedAmountOfPublishers),
                Trouble::Incompatible,
            ),
            (
                Ps::PublishSubscribeOpenError(O::HangsInCreation),
                Trouble::HalfMade,
            ),
            (
                Ps::PublishSubscribeOpenError(O::InsufficientPermissions),
                Trouble::Permissions,
            ),
            (
                Ps::PublishSubscribeOpenError(O::InternalFailure),
                Trouble::Internal,
            ),
            (
                Ps::PublishSubscribeOpenError(O::ExceedsMaxNumberOfNodes),
                Trouble::TooManyNodes,
            ),
            (
                Ps::PublishSubscribeCreateError(C::InsufficientPermissions),
                Trouble::Permissions,
            ),
            (
                Ps::PublishSubscribeCreateError(C::IsBeingCreatedByAnotherInstance),
                Trouble::HalfMade,
            ),
            (Ps::SystemInFlux, Trouble::HalfMade),
        ] {
            assert_eq!(e.trouble(), Some(t), "{e}");
        }
        assert_eq!(
            Ps::PublishSubscribeOpenError(O::DoesNotExist).trouble(),
            None
        );
        assert_eq!(
            EventOpenOrCreateError::EventOpenError(EventOpenError::HangsInCreation).trouble(),
            Some(Trouble::HalfMade)
        );
        assert_eq!(
            RequestResponseOpenOrCreateError::RequestResponseOpenError(
                RequestResponseOpenError::IncompatibleRequestOrResponseType
            )
            .trouble(),
            Some(Trouble::Incompatible)
        );
        for (e, t) in [
            (
                NodeCreationFailure::InsufficientPermissions,
                Trouble::Permissions,
            ),
            (NodeCreationFailure::InternalError, Trouble::Internal),
            (
                NodeCreationFailure::UnableToGenerateUniqueNodeId,
                Trouble::NodeId,
            ),
        ] {
            assert_eq!(e.trouble(), Some(t));
        }
    }

    #[test]
    fn sentences_name_the_instance_the_pids_and_the_owner() {
        use LiveNode;
        let alone = Scene {
            ours: 1000,
            files: 3,
            ..Scene::default()
        };
        let peer = Scene {
            others: vec![LiveNode {
                name: "plant-p1".into(),
                pid: 4242,
            }],
            ..alone.clone()
        };
        let s = sentence(Trouble::HalfMade, "p1", &alone);
        assert!(
            s.starts_with("instance \"p1\" has this service half made: a process of the instance died while making it (killed at its start), and no process of the instance is alive; with no process of the instance running, `controller launch --instance p1` removes its leftovers (or remove /tmp/iceoryx2/services/rctl_p1_*"),
            "{s}"
        );
        let s = sentence(Trouble::HalfMade, "p1", &peer);
        assert!(
            s.contains("alive on the instance: pid 4242 (plant-p1)"),
            "{s}"
        );
        let s = sentence(Trouble::Incompatible, "p1", &peer);
        assert!(
            s.starts_with("instance \"p1\" has this service with other message types or settings")
                && s.contains("pid 4242 (plant-p1)")
                && s.ends_with("stop that process, or use another --instance"),
            "{s}"
        );
        let s = sentence(Trouble::Internal, "p1", &alone);
        assert!(
            s.contains("3 of its files") && s.contains("controller launch --instance p1"),
            "{s}"
        );
        let s = sentence(Trouble::NodeId, "p1", &alone);
        assert!(
            s.contains("/dev/shm/rctl_p1_*.global_mgmt is damaged"),
            "{s}"
        );
        let s = sentence(Trouble::TooManyNodes, "p1", &peer);
        assert!(s.contains("more processes use instance \"p1\""), "{s}");
        // Permissions: iceoryx2's folder of another user, or the instance's files.
        let root = Scene {
            foreign_root: Some(("/tmp/iceoryx2".into(), 0, 0o750)),
            ..alone.clone()
        };
        assert_eq!(
            sentence(Trouble::Permissions, "p1", &root),
            "/tmp/iceoryx2 belongs to uid 0, not to this user (uid 1000), with mode 0750: iceoryx2 keeps the files of every program's domains there; ask uid 0 to remove it (with no iceoryx2 program running; it is made again by the next one) or to open it to this user, or run as uid 0"
        );
        assert_eq!(
            sentence(Trouble::Internal, "p1", &root),
            sentence(Trouble::Permissions, "p1", &root)
        );
        let s = sentence(Trouble::Permissions, "p1", &alone);
        assert!(s.starts_with("files of instance \"p1\" in /dev/shm or /tmp/iceoryx2 cannot be opened by this user (uid 1000)"), "{s}");
        // In the error: the sentence, then iceoryx2's own name in parentheses.
        let e = NodeError::Create {
            name: "plant-p1".into(),
            error: NodeCreationFailure::UnableToGenerateUniqueNodeId,
            hint: sentence(Trouble::NodeId, "p1", &alone),
        };
        let m = e.to_string();
        assert!(m.starts_with("cannot create iceoryx2 node \"plant-p1\": the node ids of instance \"p1\" cannot be made"), "{m}");
        assert!(
            m.ends_with("(iceoryx2: NodeCreationFailure::UnableToGenerateUniqueNodeId)"),
            "{m}"
        );
        let e = NodeError::Create {
            name: "plant-p1".into(),
            error: NodeCreationFailure::InternalError,
            hint: String::new(),
        };
        assert_eq!(
            e.to_string(),
            "cannot create iceoryx2 node \"plant-p1\": NodeCreationFailure::InternalError"
        );
        let f = BusError::ForeignFile(Box::new(ForeignFile {
            instance: "p1".into(),
            path: "/dev/shm/rctl_p1_x".into(),
            uid: 65534,
            ours: 0,
        }));
        assert_eq!(
            f.to_string(),
            "instance \"p1\" cannot be used: /dev/shm/rctl_p1_x belongs to uid 65534, not to this user (uid 0); it is another user's file under the instance's prefix rctl_p1_ and is not touched: ask its owner (or root) to remove it, or use another --instance"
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
