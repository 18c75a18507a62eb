//! Marks at a real-time loop's first and last iteration, for a test that measures what happens
//! on the loop's thread in between (`controller/tests/loop_no_alloc.rs` counts its
//! allocations).
//!
//! The loops (the controller's driver, the plant's step loops) call [`first`] just before their
//! first iteration and [`last`] just after their last one (not on an error's early return);
//! each calls the [`LoopProbe`] installed on the calling thread ([`install`]), if any. A probe
//! is a `&'static` made before the loop starts; without one each mark is a read of a
//! const-initialised thread-local: no allocation, no syscall, and nothing per iteration.

use std::cell::Cell;

/// What a test runs at a loop's marks, on the loop's thread. It must not allocate or block
/// if it is to measure the loop (it runs between the loop's set-up and its first iteration).
pub trait LoopProbe: Sync {
    /// Just before the first iteration.
    fn first(&self);
    /// Just after the last iteration.
    fn last(&self);
}

thread_local! {
    static PROBE: Cell<Option<&'static dyn LoopProbe>> = const { Cell::new(None) };
}

/// Install `probe` on the calling thread (replacing any), for the loop this thread runs next.
pub fn install(probe: &'static dyn LoopProbe) {
    PROBE.with(|p| p.set(Some(probe)));
}

/// Remove the calling thread's probe.
pub fn uninstall() {
    PROBE.with(|p| p.set(None));
}

/// The loop's first iteration is about to start.
#[inline]
pub fn first() {
    if let Some(p) = PROBE.with(Cell::get) {
        p.first();
    }
}

/// The loop's last iteration has ended.
#[inline]
pub fn last() {
    if let Some(p) = PROBE.with(Cell::get) {
        p.last();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU32, Ordering};

    struct Count(AtomicU32, AtomicU32);
    impl LoopProbe for Count {
        fn first(&self) {
            self.0.fetch_add(1, Ordering::Relaxed);
        }
        fn last(&self) {
            self.1.fetch_add(1, Ordering::Relaxed);
        }
    }

    #[test]
    fn marks_reach_only_the_probe_of_their_thread() {
        static C: Count = Count(AtomicU32::new(0), AtomicU32::new(0));
        first();
        install(&C);
        std::thread::spawn(|| {
            first();
            last();
        })
        .join()
        .unwrap();
        first();
        last();
        uninstall();
        last();
        assert_eq!(
            (C.0.load(Ordering::Relaxed), C.1.load(Ordering::Relaxed)),
            (1, 1)
        );
    }
}
