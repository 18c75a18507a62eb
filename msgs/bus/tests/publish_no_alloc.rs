//! The loops' sends allocate nothing on the bus's service flavour (`bus::svc::PairService`):
//! a sample, a command and its notification, from the first send on, on the thread that made
//! the ports, counted per thread under the counting global allocator. And what iceoryx2 0.10
//! allocates that the pool cannot take away: its own `ipc::Service` one `Rc` per send (the
//! reason for the flavour), and a server's receive one `Arc` per request (lock-step).

use bus::Port;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use msgs::{ActuatorCommand, PlantSample, StepRequest};
use pair_tests::alloc::allocations;

#[global_allocator]
static GLOBAL: pair_tests::alloc::Counting = pair_tests::alloc::Counting;

const SENDS: u64 = 2_000;

#[test]
fn publish_and_notify_allocate_nothing_from_the_first_send() {
    let instance = pair_tests::unique_instance("publish-no-alloc");
    // Dropped last: removes the instance\'s files, also when the test fails midway.
    let _domain = bus::DomainGuard::new(&instance).unwrap();
    {
        let node = bus::node(&instance, "plant").unwrap();
        let samples = bus::sample_service(&node, &instance).unwrap();
        let commands = bus::command_service(&node, &instance).unwrap();
        let event = bus::event_service(&node, &instance, msgs::TOPIC_COMMAND_EVENT).unwrap();
        // Both ends up and connected before the first send (a port connects to a later peer
        // at its next send or receive, and that allocates): the subscribers, up first, connect
        // to the publishers as the controller's loop does before its first tick.
        let sub = samples.subscriber_builder().create().unwrap();
        let cmd_sub = commands.subscriber_builder().create().unwrap();
        let listener = event.listener_builder().create().unwrap();
        let publisher = samples.publisher_builder().create().unwrap();
        let cmd_pub = commands.publisher_builder().create().unwrap();
        let notifier = event.notifier_builder().create().unwrap();
        sub.update_connections().unwrap();
        cmd_sub.update_connections().unwrap();

        let before = allocations();
        let (mut got, mut events) = (0u64, 0u64);
        for k in 0..SENDS {
            let s = PlantSample {
                seq: k,
                ..Default::default()
            };
            assert_eq!(
                bus::publish(&publisher, s, Port::SamplePublisher).unwrap(),
                1
            );
            let c = ActuatorCommand {
                seq: k,
                ..Default::default()
            };
            assert_eq!(
                bus::publish(&cmd_pub, c, Port::CommandPublisher).unwrap(),
                1
            );
            assert_eq!(bus::notify(&notifier, Port::CommandNotifier).unwrap(), 1);
            while let Some(s) = sub.receive().unwrap() {
                assert_eq!(s.payload().seq, k);
                got += 1;
            }
            while let Some(c) = cmd_sub.receive().unwrap() {
                assert_eq!(c.payload().seq, k);
                got += 1;
            }
            listener.try_wait(|_| events += 1).unwrap();
        }
        let allocs = allocations() - before;
        assert_eq!((got, events), (2 * SENDS, SENDS));
        assert_eq!(allocs, 0, "allocations over {SENDS} sends of each");
    }
}

#[test]
fn ipc_service_allocates_one_rc_per_send() {
    // The reason for the flavour: the same send on iceoryx2's own `ipc::Service`.
    let instance = pair_tests::unique_instance("publish-ipc-alloc");
    // Dropped last: removes the instance\'s files, also when the test fails midway.
    let _domain = bus::DomainGuard::new(&instance).unwrap();
    {
        let node = NodeBuilder::new()
            .config(&bus::config(&instance).unwrap())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap();
        let name = ServiceName::new(&bus::service_name_string(&instance, "sample")).unwrap();
        let service = node
            .service_builder(&name)
            .publish_subscribe::<PlantSample>()
            .open_or_create()
            .unwrap();
        let sub = service.subscriber_builder().create().unwrap();
        let publisher = service.publisher_builder().create().unwrap();
        sub.update_connections().unwrap();
        let before = allocations();
        for _ in 0..SENDS {
            publisher.send_copy(PlantSample::default()).unwrap();
            while sub.receive().unwrap().is_some() {}
        }
        assert_eq!(allocations() - before, SENDS);
    }
}

#[test]
fn lock_step_allocates_only_the_servers_arc_per_request() {
    let instance = pair_tests::unique_instance("request-no-alloc");
    // Dropped last: removes the instance\'s files, also when the test fails midway.
    let _domain = bus::DomainGuard::new(&instance).unwrap();
    {
        let node = bus::node(&instance, "plant").unwrap();
        let step = bus::step_service(&node, &instance).unwrap();
        let server = step.server_builder().create().unwrap();
        let client = step.client_builder().create().unwrap();
        // Connect both ways before counting.
        server.update_connections().unwrap();
        let (mut client_allocs, mut server_allocs) = (0u64, 0u64);
        for k in 0..SENDS {
            let a = allocations();
            let pending = bus::request(
                &client,
                StepRequest {
                    interval_ns: k,
                    ..Default::default()
                },
                Port::StepClient,
            )
            .unwrap();
            let b = allocations();
            let active = server.receive().unwrap().expect("the request");
            assert_eq!(active.payload().interval_ns, k);
            let sample = PlantSample {
                seq: k,
                ..Default::default()
            };
            bus::respond(&active, sample, Port::StepServer).unwrap();
            drop(active);
            let c = allocations();
            let response = pending.receive().unwrap().expect("the response");
            assert_eq!(response.payload().seq, k);
            drop(response);
            drop(pending);
            client_allocs += (b - a) + (allocations() - c);
            server_allocs += c - b;
        }
        assert_eq!(client_allocs, 0, "the client's allocations");
        // `Server::receive` -> `create_active_request`: `Arc::new(AtomicUsize::new(0))`
        // (iceoryx2 0.10, `src/port/server.rs`).
        assert_eq!(server_allocs, SENDS, "the server's allocations");
    }
}
