//! `cargo bench -p controller --bench bus`: the bus round trip (publish a sample, receive it,
//! publish a command, receive it) between two threads over iceoryx2 shared memory, through the
//! project's bus layer (`bus`: its services, settings and payloads) and through a
//! raw iceoryx2 ping-pong of the same payloads with default service settings; the ratio is the
//! overhead of the project's layer. Both sides poll (no events), so this is the data path.

use criterion::{Criterion, criterion_group, criterion_main};
use msgs::{ActuatorCommand, MAX_INPUTS, PlantSample};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

fn sample() -> PlantSample {
    PlantSample {
        n_outputs: 4,
        n_states: 4,
        n_inputs: 2,
        ..Default::default()
    }
}

fn command(seq: u64) -> ActuatorCommand {
    ActuatorCommand {
        seq,
        answers_sample_seq: seq,
        stamp_mono_ns: 0,
        period_ns: 1,
        table_id: 0,
        k: 0,
        sample_at_mono_ns: 0,
        inputs: [0.0; MAX_INPUTS],
        n_inputs: 2,
        flags: 0,
    }
}

// The bus's service flavour on both (`bus::node` makes its nodes): the layers differ in their
// service settings.
type SamplePort = bus::SampleService;
type CommandPort = bus::CommandService;

/// Open the two services either through the project's bus layer or raw.
fn services(node: &bus::BusNode, instance: &str, raw: bool) -> (SamplePort, CommandPort) {
    if raw {
        let s = node
            .service_builder(
                &format!("raw/{instance}/sample")
                    .as_str()
                    .try_into()
                    .expect("name"),
            )
            .publish_subscribe::<PlantSample>()
            .open_or_create()
            .expect("raw sample service");
        let c = node
            .service_builder(
                &format!("raw/{instance}/command")
                    .as_str()
                    .try_into()
                    .expect("name"),
            )
            .publish_subscribe::<ActuatorCommand>()
            .open_or_create()
            .expect("raw command service");
        (s, c)
    } else {
        (
            bus::sample_service(node, instance).expect("sample service"),
            bus::command_service(node, instance).expect("command service"),
        )
    }
}

fn round_trip(c: &mut Criterion, raw: bool) {
    let instance = format!(
        "bench-{}-{}",
        std::process::id(),
        if raw { "raw" } else { "bus" }
    );
    // Declared before the ports and the responder: dropped after them, it removes the
    // instance's files in /dev/shm and /tmp/iceoryx2, also when the bench panics midway.
    let _domain = bus::DomainGuard::new(&instance).expect("instance name");
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(AtomicBool::new(false));
    let (stop2, ready2, inst2) = (Arc::clone(&stop), Arc::clone(&ready), instance.clone());
    // The "plant": answers every sample with a command.
    let responder = std::thread::spawn(move || {
        let node = bus::node(&inst2, "bench-plant").expect("node");
        let (s, c) = services(&node, &inst2, raw);
        let sub = s.subscriber_builder().create().expect("subscriber");
        let publ = c.publisher_builder().create().expect("publisher");
        ready2.store(true, Ordering::Release);
        while !stop2.load(Ordering::Relaxed) {
            if let Some(smp) = sub.receive().expect("receive") {
                publ.send_copy(command(smp.seq)).expect("send");
            }
        }
    });
    while !ready.load(Ordering::Acquire) {
        assert!(!responder.is_finished(), "the responder failed to start");
        std::thread::yield_now();
    }
    let node = bus::node(&instance, "bench-controller").expect("node");
    let (samples, commands) = services(&node, &instance, raw);
    let publ = samples.publisher_builder().create().expect("publisher");
    let sub = commands.subscriber_builder().create().expect("subscriber");
    let mut smp = sample();
    let name = if raw {
        "round trip sample -> command, raw iceoryx2 (default settings)"
    } else {
        "round trip sample -> command, the project's bus layer"
    };
    c.bench_function(name, |b| {
        b.iter(|| {
            smp.seq += 1;
            publ.send_copy(smp).expect("send");
            loop {
                match sub.receive().expect("receive") {
                    Some(cmd) if cmd.answers_sample_seq == smp.seq => break,
                    Some(_) => {}
                    // A responder that failed would leave this loop waiting for ever.
                    None => assert!(!responder.is_finished(), "the responder failed"),
                }
            }
        })
    });
    stop.store(true, Ordering::Relaxed);
    responder.join().expect("responder");
}

fn bench(c: &mut Criterion) {
    round_trip(c, false);
    round_trip(c, true);
}

// No plots: criterion's plotters backend needs a system font (it panics with `FontUnavailable`
// on a machine without one); the estimates are in target/criterion and on stdout.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
