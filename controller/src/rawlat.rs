//! The machine's floor for the command latency: a raw iceoryx2 event-notified one-way latency.
//!
//! Two threads of this process, set up as the pair's two sides are (the same SCHED_FIFO
//! priority, the sender on the loop's CPU and the receiver on the plant's), talk through raw
//! iceoryx2 services made here with iceoryx2's default settings (in a domain of their own,
//! `rctl_rawlat-<pid>-<n>_`, removed at the end), not through the project's bus layer: every period the sender stamps a command (`CLOCK_MONOTONIC`), publishes it and raises
//! an event; the receiver sleeps in the listener's blocking wait, wakes, takes the command and
//! records `now - stamp`. That is what a command costs at the least on this machine: a publish,
//! a notification and a scheduler wake-up of another thread. The pair's command latency adds
//! what the plant does before it applies a command (its epoll loop, the integration up to the
//! arrival instant) and whatever it is doing when the command arrives.

use bus::clock::{monotonic_ns, sleep_until_ns};
use bus::rtsetup::{RtItem, RtRequest};
use bus::{BusError, NodeError, Port, ServiceError};
use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use msgs::ActuatorCommand;
use runtime::telemetry::new_histogram;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum RawLatencyError {
    #[error("raw iceoryx2 latency: {0}")]
    Bus(BusError),
    #[error("raw iceoryx2 latency: cannot start a thread: {0}")]
    Thread(std::io::Error),
    #[error("raw iceoryx2 latency: the receiver thread panicked")]
    Panicked,
}

// By hand, not `#[from]`: the cause is in the message, so it is not also the `source()`.
impl From<BusError> for RawLatencyError {
    fn from(e: BusError) -> Self {
        Self::Bus(e)
    }
}

/// What the measurement found.
pub struct RawLatency {
    /// Publish stamp to the receiver's wake-up with the command in hand, ns.
    pub one_way_ns: Histogram<u64>,
    /// Commands sent; those not received within a period are counted in `lost`.
    pub sent: u64,
    pub lost: u64,
    pub rt_setup: Vec<RtItem>,
    /// The measurement's iceoryx2 domain (gone when `measure` returns).
    pub domain: String,
}

type Svc = ipc::Service;

type DataService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, ActuatorCommand, ()>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<Svc>;

fn services(node: &Node<Svc>, name: &str) -> Result<(DataService, EventService), RawLatencyError> {
    let failed = |e: ServiceError| RawLatencyError::Bus(e.into());
    let service_name = |name: String| match ServiceName::new(&name) {
        Ok(n) => Ok(n),
        Err(error) => Err(failed(ServiceError::Name { name, error })),
    };
    let data = service_name(format!("{name}/data"))?;
    let event = service_name(format!("{name}/event"))?;
    let ps = node
        .service_builder(&data)
        .publish_subscribe::<ActuatorCommand>()
        .subscriber_max_buffer_size(64)
        .open_or_create()
        .map_err(|error| {
            failed(ServiceError::PublishSubscribe {
                service: data.to_string(),
                hint: String::new(),
                error,
            })
        })?;
    let ev = node
        .service_builder(&event)
        .event()
        .open_or_create()
        .map_err(|error| {
            failed(ServiceError::Event {
                service: event.to_string(),
                hint: String::new(),
                error,
            })
        })?;
    Ok((ps, ev))
}

fn node(domain: &str, name: &str) -> Result<Node<Svc>, RawLatencyError> {
    let failed = |e: NodeError| RawLatencyError::Bus(e.into());
    let n = NodeName::new(name).map_err(|error| {
        failed(NodeError::Name {
            name: name.to_string(),
            error,
        })
    })?;
    NodeBuilder::new()
        .config(&bus::config(domain)?)
        .name(&n)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|error| {
            failed(NodeError::Create {
                name: name.to_string(),
                hint: bus::domain::hint(&error, domain),
                error,
            })
        })
}

/// Measure for `duration` at `period`; `sender_rt` and `receiver_rt` set the threads up
/// (priority, CPU). `name` makes the services unique (e.g. the jitter test's instance).
pub fn measure(
    name: &str,
    period: Duration,
    duration: Duration,
    sender_rt: &RtRequest,
    receiver_rt: &RtRequest,
) -> Result<RawLatency, RawLatencyError> {
    let service = format!("robotctl-rawlat/{name}");
    // A domain of its own per measurement (iceoryx2's default settings but for the file
    // prefix), removed when it ends, also by a panic: nothing is left in /dev/shm or
    // /tmp/iceoryx2, and the machine's default domain (`iox2_`) is not touched.
    let domain = {
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        format!(
            "rawlat-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        )
    };
    let _domain = bus::DomainGuard::new(&domain)?;
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(AtomicBool::new(false));
    let receiver = {
        let (stop, ready, service, rt, domain) = (
            stop.clone(),
            ready.clone(),
            service.clone(),
            receiver_rt.clone(),
            domain.clone(),
        );
        std::thread::Builder::new()
            .name("rawlat-receiver".into())
            .spawn(
                move || -> Result<(Histogram<u64>, u64, Vec<RtItem>), RawLatencyError> {
                    let setup = bus::rtsetup::apply(&rt);
                    let node = node(&domain, &format!("rawlat-rx-{}", std::process::id()))?;
                    let (ps, ev) = services(&node, &service)?;
                    let sub = ps
                        .subscriber_builder()
                        .create()
                        .map_err(bus::create_failed(Port::CommandSubscriber))?;
                    let listener = ev
                        .listener_builder()
                        .create()
                        .map_err(bus::create_failed(Port::CommandListener))?;
                    let mut h = new_histogram();
                    let mut received = 0u64;
                    ready.store(true, Ordering::Release);
                    while !stop.load(Ordering::Relaxed) {
                        // The plant's wait, without its timer: sleep until notified.
                        let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
                        let now = monotonic_ns();
                        while let Some(s) = sub
                            .receive()
                            .map_err(bus::receive_failed(Port::CommandSubscriber))?
                        {
                            h.saturating_record(now.saturating_sub(s.stamp_mono_ns).max(1));
                            received += 1;
                        }
                    }
                    Ok((h, received, setup))
                },
            )
            .map_err(RawLatencyError::Thread)?
    };
    while !ready.load(Ordering::Acquire) {
        if receiver.is_finished() {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let sender = || -> Result<(u64, Vec<RtItem>), RawLatencyError> {
        let setup = bus::rtsetup::apply(sender_rt);
        let node = node(&domain, &format!("rawlat-tx-{}", std::process::id()))?;
        let (ps, ev) = services(&node, &service)?;
        let publisher = ps
            .publisher_builder()
            .create()
            .map_err(bus::create_failed(Port::CommandPublisher))?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(bus::create_failed(Port::CommandNotifier))?;
        let period_ns = period.as_nanos() as u64;
        let n = (duration.as_nanos() / period.as_nanos().max(1)) as u64;
        let mut deadline = monotonic_ns() + period_ns;
        for seq in 0..n {
            sleep_until_ns(deadline);
            let cmd = ActuatorCommand {
                seq,
                stamp_mono_ns: monotonic_ns(),
                period_ns,
                ..Default::default()
            };
            publisher
                .send_copy(cmd)
                .map_err(bus::send_failed(Port::CommandPublisher))?;
            notifier
                .notify()
                .map_err(bus::notify_failed(Port::CommandNotifier))?;
            deadline += period_ns;
        }
        Ok((n, setup))
    };
    let sent = sender();
    // Let the last command arrive, then stop the receiver.
    std::thread::sleep(period.max(Duration::from_millis(10)));
    stop.store(true, Ordering::Relaxed);
    let received = receiver.join().map_err(|_| RawLatencyError::Panicked)?;
    let (sent, mut setup) = sent?;
    let (one_way_ns, got, rx_setup) = received?;
    for mut item in rx_setup {
        item.what = format!("receiver {}", item.what);
        setup.push(item);
    }
    Ok(RawLatency {
        one_way_ns,
        sent,
        lost: sent.saturating_sub(got),
        rt_setup: setup,
        domain: domain.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_arrive_and_are_measured() {
        let r = measure(
            &format!("test-{}", std::process::id()),
            Duration::from_millis(2),
            Duration::from_millis(200),
            &RtRequest::default(),
            &RtRequest::default(),
        )
        .unwrap();
        assert_eq!(r.sent, 100);
        // A receiver delayed by more than its 64-command buffer on a loaded machine loses
        // commands; they are counted, never measured.
        assert!(r.lost <= 10, "{} of 100 lost", r.lost);
        assert_eq!(r.one_way_ns.len() + r.lost, 100);
        assert!(r.one_way_ns.min() >= 1);
        let left = bus::domain::domain_files(&r.domain);
        assert!(left.is_empty(), "left behind: {left:?}");
    }
}
