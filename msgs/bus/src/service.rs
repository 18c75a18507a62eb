//! The bus: service names built from an instance name, and the service settings both processes
//! open with (iceoryx2 treats the opener's settings as minimum requirements, so both sides must
//! ask for the same).
//!
//! Services of instance `I` (see `msgs` for the topics):
//! - `robotctl/I/sample`: [`PlantSample`] publish-subscribe (real-time mode);
//! - `robotctl/I/command`: [`ActuatorCommand`] publish-subscribe (real-time mode);
//! - `robotctl/I/command_event`: event raised after each command (wakes the plant);
//! - `robotctl/I/step`: [`StepRequest`] -> [`PlantSample`] request-response (lock-step mode);
//! - `robotctl/I/step_request_event`, `robotctl/I/step_response_event`: wake-ups of both sides.
//! - `robotctl/I/truth`: [`TrueStateBatch`] publish-subscribe, the true state between the samples
//!   (both modes, where the plant config asks for it; read by the controller's collector).

use crate::domain::{check_instance, config};
use crate::error::{BusError, NodeError, Port, ServiceError, WaitError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::builder::request_response::RequestResponseOpenOrCreateError;
use iceoryx2::service::port_factory::{event, publish_subscribe, request_response};
use msgs::{ActuatorCommand, PlantSample, StepRequest, TrueStateBatch};

/// The iceoryx2 service flavour of the bus: inter-process, shared memory; `ipc::Service` with
/// pooled shared states, so that a send allocates nothing ([`crate::svc`]).
pub type Svc = crate::svc::PairService;
pub type BusNode = Node<Svc>;
pub type SampleService = publish_subscribe::PortFactory<Svc, PlantSample, ()>;
pub type CommandService = publish_subscribe::PortFactory<Svc, ActuatorCommand, ()>;
pub type TruthService = publish_subscribe::PortFactory<Svc, TrueStateBatch, ()>;
pub type TruthPublisher = iceoryx2::port::publisher::Publisher<Svc, TrueStateBatch, ()>;
pub type TruthSubscriber = iceoryx2::port::subscriber::Subscriber<Svc, TrueStateBatch, ()>;
pub type EventService = event::PortFactory<Svc>;
pub type StepService = request_response::PortFactory<Svc, StepRequest, (), PlantSample, ()>;

/// Samples a subscriber buffers; the newest overwrites the oldest (safe overflow).
pub const SAMPLE_BUFFER: usize = 4;
/// Commands a subscriber buffers; the newest overwrites the oldest (safe overflow).
pub const COMMAND_BUFFER: usize = 4;
/// True-state batches a subscriber buffers (safe overflow: the newest overwrites the oldest, and
/// the collector counts the gap in `seq`). A lock-step plant runs flat out: 256 batches of
/// [`msgs::TRUTH_POINTS`] are 8192 points, 82 s of motion at a 10 ms resolution, between two
/// drains of the collector.
pub const TRUTH_BUFFER: usize = 256;

/// `robotctl/<instance>/<topic>`.
pub fn service_name_string(instance: &str, topic: &str) -> String {
    format!("{}/{instance}/{topic}", msgs::SERVICE_PREFIX)
}

fn service_name(instance: &str, topic: &str) -> Result<ServiceName, BusError> {
    check_instance(instance)?;
    let name = service_name_string(instance, topic);
    ServiceName::new(&name).map_err(|error| ServiceError::Name { name, error }.into())
}

/// At a clean shutdown, after this process dropped its nodes: when no other process has a
/// node of the instance (the peer is gone too), remove every file of the instance's domain
/// ([`crate::domain::sweep`]: the global management segment iceoryx2 keeps after its last node,
/// and whatever a crashed process left). Returns whether anything was removed. Not for the
/// real-time loop. [`crate::DomainGuard`] does it when dropped.
pub fn release_domain(instance: &str) -> bool {
    crate::domain::sweep(instance).is_ok_and(|n| n > 0)
}

/// A node of this process; iceoryx2's own signal handling is off (the binaries handle SIGINT and
/// SIGTERM themselves).
pub fn node(instance: &str, role: &str) -> Result<BusNode, BusError> {
    check_instance(instance)?;
    // Another user's file under the instance's prefix: refused with its name (iceoryx2 would
    // fail on it naming no file).
    crate::domain::check_owner(instance)?;
    // A crashed predecessor's ports would block ours (one publisher per service).
    clean_dead_nodes(instance);
    let name = format!("{role}-{instance}");
    let node_name = match NodeName::new(&name) {
        Ok(n) => n,
        Err(error) => return Err(NodeError::Name { name, error }.into()),
    };
    // iceoryx2's built-in defaults, explicitly: no iceoryx2.toml of the machine is read, so both
    // processes agree on the settings, which live in this module.
    NodeBuilder::new()
        .config(&config(instance)?)
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|error| {
            let hint = crate::domain::hint(&error, instance);
            NodeError::Create { name, error, hint }.into()
        })
}

/// How long a service that another process is creating or removing at the same moment (a
/// relaunch while the previous pair's last process is still going: iceoryx2 answers
/// `HangsInCreation`, `IsMarkedForDestruction`, `IsBeingCreatedByAnotherInstance`,
/// `SystemInFlux`) is tried again before its error stands.
pub const SERVICE_SETTLE: std::time::Duration = std::time::Duration::from_secs(5);

/// `open_or_create` tried again while its error is `transient` (see [`SERVICE_SETTLE`]).
fn settled<T, E>(
    transient: impl Fn(&E) -> bool,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, E> {
    let since = std::time::Instant::now();
    loop {
        match f() {
            Err(e) if transient(&e) && since.elapsed() < SERVICE_SETTLE => {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            r => return r,
        }
    }
}

fn pubsub_transient(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use iceoryx2::service::builder::publish_subscribe::{
        PublishSubscribeCreateError as C, PublishSubscribeOpenError as O,
    };
    matches!(
        e,
        PublishSubscribeOpenOrCreateError::SystemInFlux
            | PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                O::HangsInCreation | O::IsMarkedForDestruction
            )
            | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                C::IsBeingCreatedByAnotherInstance | C::AlreadyExists
            )
    )
}

fn event_transient(e: &EventOpenOrCreateError) -> bool {
    use iceoryx2::service::builder::event::{EventCreateError as C, EventOpenError as O};
    matches!(
        e,
        EventOpenOrCreateError::SystemInFlux
            | EventOpenOrCreateError::EventOpenError(
                O::HangsInCreation | O::IsMarkedForDestruction
            )
            | EventOpenOrCreateError::EventCreateError(
                C::IsBeingCreatedByAnotherInstance | C::AlreadyExists
            )
    )
}

fn request_response_transient(e: &RequestResponseOpenOrCreateError) -> bool {
    use iceoryx2::service::builder::request_response::{
        RequestResponseCreateError as C, RequestResponseOpenError as O,
    };
    matches!(
        e,
        RequestResponseOpenOrCreateError::SystemInFlux
            | RequestResponseOpenOrCreateError::RequestResponseOpenError(
                O::HangsInCreation | O::IsMarkedForDestruction
            )
            | RequestResponseOpenOrCreateError::RequestResponseCreateError(
                C::IsBeingCreatedByAnotherInstance | C::AlreadyExists
            )
    )
}

/// The settings of a publish-subscribe service of the bus, identical on both sides.
struct PubSub {
    topic: &'static str,
    buffer: usize,
    history: usize,
    subscribers: usize,
}

/// Open or create a publish-subscribe service of `T` (one publisher, safe overflow).
fn pubsub<T>(
    node: &BusNode,
    instance: &str,
    c: PubSub,
) -> Result<publish_subscribe::PortFactory<Svc, T, ()>, BusError>
where
    T: std::fmt::Debug + ZeroCopySend + 'static,
{
    let name = service_name(instance, c.topic)?;
    settled(pubsub_transient, || {
        node.service_builder(&name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(c.buffer)
            .history_size(c.history)
            .max_publishers(1)
            .max_subscribers(c.subscribers)
            .open_or_create()
    })
    .map_err(|error| {
        ServiceError::PublishSubscribe {
            service: name.to_string(),
            hint: crate::domain::hint(&error, instance),
            error,
        }
        .into()
    })
}

pub fn sample_service(node: &BusNode, instance: &str) -> Result<SampleService, BusError> {
    pubsub::<PlantSample>(
        node,
        instance,
        PubSub {
            topic: msgs::TOPIC_SAMPLE,
            buffer: SAMPLE_BUFFER,
            history: 1,
            subscribers: 8,
        },
    )
}

pub fn command_service(node: &BusNode, instance: &str) -> Result<CommandService, BusError> {
    pubsub::<ActuatorCommand>(
        node,
        instance,
        PubSub {
            topic: msgs::TOPIC_COMMAND,
            buffer: COMMAND_BUFFER,
            history: 0,
            subscribers: 8,
        },
    )
}

pub fn truth_service(node: &BusNode, instance: &str) -> Result<TruthService, BusError> {
    pubsub::<TrueStateBatch>(
        node,
        instance,
        PubSub {
            topic: msgs::TOPIC_TRUTH,
            buffer: TRUTH_BUFFER,
            history: 0,
            subscribers: 2,
        },
    )
}

pub fn event_service(
    node: &BusNode,
    instance: &str,
    topic: &str,
) -> Result<EventService, BusError> {
    let name = service_name(instance, topic)?;
    settled(event_transient, || {
        node.service_builder(&name).event().open_or_create()
    })
    .map_err(|error| {
        ServiceError::Event {
            service: name.to_string(),
            hint: crate::domain::hint(&error, instance),
            error,
        }
        .into()
    })
}

pub fn step_service(node: &BusNode, instance: &str) -> Result<StepService, BusError> {
    let name = service_name(instance, msgs::TOPIC_STEP)?;
    settled(request_response_transient, || {
        node.service_builder(&name)
            .request_response::<StepRequest, PlantSample>()
            .max_active_requests_per_client(2)
            .max_response_buffer_size(2)
            .max_servers(1)
            .max_clients(1)
            .open_or_create()
    })
    .map_err(|error| {
        ServiceError::RequestResponse {
            service: name.to_string(),
            hint: crate::domain::hint(&error, instance),
            error,
        }
        .into()
    })
}

/// Wait up to `timeout` for events on `listener` (the `port`) and drain them. A signal
/// interrupting the wait is a normal wake-up (the caller looks at its stop flag next).
pub fn wait(
    listener: &iceoryx2::port::listener::Listener<Svc>,
    timeout: std::time::Duration,
    port: Port,
) -> Result<(), BusError> {
    use iceoryx2::port::listener::ListenerWaitError;
    match listener.timed_wait(|_| {}, timeout) {
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
        Err(error) => Err(WaitError { port, error }.into()),
    }
}

/// Remove the stale resources of this instance's dead nodes (a peer that crashed: iceoryx2
/// knows it from its released file lock). Returns `(cleaned, failed)`. Not for the real-time
/// loop: it lists the node directory.
pub fn clean_dead_nodes(instance: &str) -> (u64, u64) {
    use iceoryx2::node::NodeView;
    let ours = [
        format!("controller-{instance}"),
        format!("plant-{instance}"),
    ];
    let (mut cleaned, mut failed) = (0, 0);
    let Ok(cfg) = config(instance) else {
        return (0, 0);
    };
    let _ = Node::<Svc>::list(&cfg, |state| {
        if let NodeState::Dead(view) = state {
            let mine = view
                .details()
                .as_ref()
                .is_some_and(|d| ours.iter().any(|o| d.name().as_str() == o));
            if mine {
                match view.try_remove_stale_resources() {
                    Ok(_) => cleaned += 1,
                    Err(_) => failed += 1,
                }
            }
        }
        CallbackProgression::Continue
    });
    if cleaned > 0 {
        tracing::info!(
            instance,
            cleaned,
            failed,
            "removed the resources of dead nodes"
        );
    } else if failed > 0 {
        // Typically a peer that is exiting and removing its own resources right now.
        tracing::debug!(instance, failed, "dead nodes not cleaned (yet)");
    }
    (cleaned, failed)
}

/// The names of the live nodes of the instance's domain (its dead ones cleaned first), e.g.
/// `plant-<instance>` while a plant of it runs.
pub fn alive_nodes(instance: &str) -> Vec<String> {
    use iceoryx2::node::NodeView;
    clean_dead_nodes(instance);
    let mut names = Vec::new();
    let Ok(cfg) = config(instance) else {
        return names;
    };
    let _ = Node::<Svc>::list(&cfg, |state| {
        if let NodeState::Alive(view) = state {
            names.push(view.details().as_ref().map_or_else(
                || "(unnamed)".to_string(),
                |d| d.name().as_str().to_string(),
            ));
        }
        CallbackProgression::Continue
    });
    names
}

/// How often a process's janitor looks for the dead nodes of its instance.
pub const JANITOR_PERIOD: std::time::Duration = std::time::Duration::from_millis(100);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_names_are_checked() {
        assert!(check_instance("pair-1_a").is_ok());
        for bad in ["", "a/b", "a b", "ü", &"x".repeat(65)] {
            assert!(check_instance(bad).is_err(), "{bad:?} accepted");
        }
        assert_eq!(
            service_name_string("t1", msgs::TOPIC_SAMPLE),
            "robotctl/t1/sample"
        );
    }
}
