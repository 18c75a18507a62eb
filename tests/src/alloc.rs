//! The counting global allocator of the no-allocation tests (`controller/tests/no_alloc.rs`,
//! `plant-sim/tests/hw_no_alloc.rs`): it counts the allocations (and reallocations) of each
//! thread, since the test harness's other threads allocate too. A test binary installs it with
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: pair_tests::alloc::Counting = pair_tests::alloc::Counting;
//! ```
//!
//! and reads [`allocations`] on the thread it measures (or [`total`] across threads).
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

/// Counts per thread, defers to the system allocator.
pub struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

static TOTAL: AtomicU64 = AtomicU64::new(0);

fn count() {
    ALLOCS.with(|c| c.set(c.get() + 1));
    TOTAL.fetch_add(1, Ordering::Relaxed);
}

// SAFETY: defers every operation to the system allocator with the caller's arguments; it only
// counts, per thread with a const-initialised thread-local and in one atomic, neither of which
// allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations made so far by the calling thread (only counted while [`Counting`] is the
/// global allocator).
pub fn allocations() -> u64 {
    ALLOCS.with(|c| c.get())
}

/// Allocations made so far by every thread.
pub fn total() -> u64 {
    TOTAL.load(Ordering::Relaxed)
}
