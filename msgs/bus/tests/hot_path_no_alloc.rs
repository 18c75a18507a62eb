//! The error mapping of the loops' bus calls allocates nothing: the typed helpers neither on
//! success nor on error (their context is a `Copy` [`bus::Port`]; a message is formatted only
//! when shown), and the deprecated `port_error` not on success (its context becomes a `String`
//! on error only). Counted per thread under a counting global allocator.

use bus::{BusError, Port};
use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::port::notifier::NotifierNotifyError;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::{ReceiveError, SendError};

#[global_allocator]
static GLOBAL: pair_tests::alloc::Counting = pair_tests::alloc::Counting;

use pair_tests::alloc::allocations;

/// `n` ticks' worth of mapped results, `ok` or failed; how many were errors.
fn ticks(n: u32, ok: bool) -> u32 {
    let mut errors = 0;
    for _ in 0..n {
        let r: [Result<(), BusError>; 6] = [
            (if ok {
                Ok(())
            } else {
                Err(ReceiveError::ExceedsMaxBorrows)
            })
            .map_err(bus::receive_failed(Port::CommandSubscriber)),
            (if ok {
                Ok(())
            } else {
                Err(SendError::ConnectionCorrupted)
            })
            .map_err(bus::send_failed(Port::SamplePublisher)),
            (if ok {
                Ok(())
            } else {
                Err(NotifierNotifyError::MissedDeadline)
            })
            .map_err(bus::notify_failed(Port::StepResponseNotifier)),
            (if ok {
                Ok(())
            } else {
                Err(ListenerWaitError::InternalFailure)
            })
            .map_err(bus::wait_failed(Port::CommandListener)),
            (if ok {
                Ok(())
            } else {
                Err(PublisherCreateError::UnableToCreateDataSegment)
            })
            .map_err(bus::create_failed(Port::SamplePublisher)),
            Ok::<(), SendError>(()).map_err(bus::send_failed(Port::SamplePublisher)),
        ];
        errors += r.iter().filter(|r| r.is_err()).count() as u32;
        std::hint::black_box(&r);
    }
    errors
}

#[test]
fn mapping_the_loops_bus_results_allocates_nothing() {
    // Warm-up (thread-local set-up, lazy statics).
    ticks(10, true);
    ticks(10, false);
    let before = allocations();
    assert_eq!(ticks(10_000, true), 0);
    assert_eq!(ticks(10_000, false), 50_000);
    assert_eq!(allocations(), before, "an allocation per tick");
    // The counter counts: the message is made when shown.
    let e = Err::<(), _>(SendError::ConnectionCorrupted)
        .map_err(bus::send_failed(Port::SamplePublisher))
        .unwrap_err();
    let shown = e.to_string();
    assert!(allocations() > before);
    assert!(shown.contains("sample publisher"), "{shown}");
}

/// The loop's wait (`[controller.rt] spin`: sleep to the deadline minus the spin, then spin on
/// the clock) allocates nothing, with and without a spin.
#[test]
fn the_spin_wait_allocates_nothing() {
    let wait = |spin_ns: u64| {
        for _ in 0..50 {
            let deadline = bus::clock::monotonic_ns() + 100_000;
            let woke = bus::clock::sleep_spin_until_ns(deadline, spin_ns);
            assert!(woke >= deadline, "woke before the deadline");
        }
    };
    wait(30_000);
    let before = allocations();
    wait(0);
    wait(30_000);
    wait(200_000);
    assert_eq!(allocations(), before, "the wait allocated");
}
