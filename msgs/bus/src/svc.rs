//! The bus's iceoryx2 service flavour, [`PairService`]: `ipc::Service` (every concept the same:
//! shared memory, connections, events, monitoring, so both processes and any `ipc::Service` peer
//! see the same resources) with one process-local difference, the reference-counted shared
//! state of its ports and loans ([`Pooled`] instead of `SingleThreaded`, an `Rc`).
//!
//! Why: iceoryx2 0.10 makes one shared state per loan, `Service::ArcThreadSafetyPolicy::new` in
//! `ChunkMutSharedState::new` (`iceoryx2/src/port/details/chunk_mut_shared_state.rs`), called by
//! `SampleMutUninit::new` (`sample_mut_uninit.rs`) from every `Publisher::loan*` and so from
//! `send_copy` (`port/publisher.rs`), and likewise by `RequestMutUninit::new` (a client's
//! request) and `ResponseMutUninit::new` (a server's response). `ipc::Service`'s policy is
//! `iceoryx2_cal::arc_sync_policy::single_threaded::SingleThreaded`, whose `new` is an
//! `Rc::new`: one heap allocation per send. [`Pooled`] is the same single-threaded reference
//! count, its small blocks taken from a free list of the calling thread: a loan's state is
//! created and dropped on the loop's thread (the policy is neither `Send` nor `Sync`, as
//! `SingleThreaded`), so after the set-up (every port's creation reserves [`RESERVE`] blocks on
//! its thread) a send takes a block and gives it back, with no allocation.
//!
//! Large values (the ports' own states, made once at set-up) are allocated as `Rc` would.
#![allow(unsafe_code)] // A reference count over raw blocks (what `Rc` does, with a free list).

use core::fmt::{self, Debug};
use core::marker::PhantomData;
use core::ops::Deref;
use core::ptr::NonNull;
use iceoryx2::service::internal::ServiceInternal;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;
use std::alloc::Layout;
use std::cell::Cell;

/// `ipc::Service` with [`Pooled`] shared states (see the module).
#[derive(Debug, Clone)]
pub struct PairService {}

impl iceoryx2::service::Service for PairService {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = event::recommended::Ipc;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = Pooled<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl ServiceInternal<PairService> for PairService {}

/// One pool block: room for a loan's shared state (a port pointer and three atomics, with the
/// count: 40 bytes in iceoryx2 0.10) and then some.
const BLOCK: Layout = match Layout::from_size_align(128, 64) {
    Ok(l) => l,
    Err(_) => panic!("block layout"),
};

/// Free blocks a port's creation makes sure its thread holds: more than a loop ever has loaned
/// at once (a publisher's loan lives from `loan_uninit` to `send`; a client's request and a
/// server's response likewise).
pub const RESERVE: usize = 16;

/// A free block (the first word of its memory).
struct Free {
    next: *mut Free,
}

/// The calling thread's free blocks, freed when the thread ends.
struct FreeList {
    head: Cell<*mut Free>,
    len: Cell<usize>,
}

impl FreeList {
    fn pop(&self) -> Option<NonNull<u8>> {
        let head = NonNull::new(self.head.get())?;
        // SAFETY: `head` is a free block of this list (pushed by `push`, never handed out since).
        self.head.set(unsafe { head.as_ref().next });
        self.len.set(self.len.get() - 1);
        Some(head.cast())
    }

    /// # Safety
    /// `block` was allocated with [`BLOCK`] and nothing else uses it.
    unsafe fn push(&self, block: NonNull<u8>) {
        let free = block.cast::<Free>();
        // SAFETY: the block is ours, aligned and large enough for a `Free`.
        unsafe {
            free.write(Free {
                next: self.head.get(),
            })
        };
        self.head.set(free.as_ptr());
        self.len.set(self.len.get() + 1);
    }

    fn reserve(&self, n: usize) {
        while self.len.get() < n {
            match new_block() {
                // SAFETY: a new block of `BLOCK`'s layout.
                Some(b) => unsafe { self.push(b) },
                None => return,
            }
        }
    }
}

impl Drop for FreeList {
    fn drop(&mut self) {
        while let Some(b) = self.pop() {
            // SAFETY: every block of the list was allocated with `BLOCK`.
            unsafe { std::alloc::dealloc(b.as_ptr(), BLOCK) };
        }
    }
}

thread_local! {
    static FREE: FreeList = const {
        FreeList {
            head: Cell::new(core::ptr::null_mut()),
            len: Cell::new(0),
        }
    };
}

fn new_block() -> Option<NonNull<u8>> {
    // SAFETY: `BLOCK` has a non-zero size.
    NonNull::new(unsafe { std::alloc::alloc(BLOCK) })
}

/// Make sure the calling thread holds at least `n` free blocks (allocating what is missing):
/// for a thread that loans before it made any port. Ports' creation calls it with [`RESERVE`].
pub fn reserve(n: usize) {
    let _ = FREE.try_with(|f| f.reserve(n));
}

/// The calling thread's free blocks.
pub fn free_blocks() -> usize {
    FREE.try_with(|f| f.len.get()).unwrap_or(0)
}

/// A value and its count, in one block or one allocation of its own.
struct Inner<T> {
    count: Cell<usize>,
    value: T,
}

const fn pooled<T>() -> bool {
    let l = Layout::new::<Inner<T>>();
    l.size() <= BLOCK.size() && l.align() <= BLOCK.align()
}

/// A single-threaded reference-counted `T` (an `Rc`), small ones in pooled blocks: iceoryx2's
/// thread-safety policy of [`PairService`].
pub struct Pooled<T> {
    ptr: NonNull<Inner<T>>,
    // Neither `Send` nor `Sync` (the raw pointer), as `Rc`.
    _own: PhantomData<Inner<T>>,
}

impl<T> Pooled<T> {
    fn inner(&self) -> &Inner<T> {
        // SAFETY: the block lives while a `Pooled` (or a guard, which holds a count) points at
        // it; the count is only changed through `Cell` on this thread.
        unsafe { self.ptr.as_ref() }
    }

    fn acquire(&self) {
        let c = &self.inner().count;
        c.set(c.get() + 1);
    }

    /// Drop one count; the last one drops the value and returns its memory.
    ///
    /// # Safety
    /// The caller gives up one count it holds and does not use `ptr` after.
    unsafe fn release(ptr: NonNull<Inner<T>>) {
        // SAFETY: the caller holds a count, so the block is alive.
        let c = unsafe { &ptr.as_ref().count };
        let n = c.get() - 1;
        c.set(n);
        if n > 0 {
            return;
        }
        // SAFETY: the last count: nothing else refers to the value.
        unsafe { core::ptr::drop_in_place(ptr.as_ptr()) };
        // SAFETY: the memory was allocated as `pooled::<T>()` says.
        unsafe { Self::free(ptr.cast()) };
    }

    /// # Safety
    /// `mem` is this type's memory (a block if `pooled::<T>()`), its value dropped.
    unsafe fn free(mem: NonNull<u8>) {
        if pooled::<T>() {
            // SAFETY: a block, unused from now on.
            if FREE.try_with(|f| unsafe { f.push(mem) }).is_err() {
                // The thread's list is gone (a value dropped by a later thread-local's
                // destructor).
                // SAFETY: a block of `BLOCK`'s layout.
                unsafe { std::alloc::dealloc(mem.as_ptr(), BLOCK) };
            }
        } else {
            // SAFETY: allocated with this layout in `new`.
            unsafe { std::alloc::dealloc(mem.as_ptr(), Layout::new::<Inner<T>>()) };
        }
    }
}

impl<T> Clone for Pooled<T> {
    fn clone(&self) -> Self {
        self.acquire();
        Self {
            ptr: self.ptr,
            _own: PhantomData,
        }
    }
}

impl<T> Drop for Pooled<T> {
    fn drop(&mut self) {
        // SAFETY: this `Pooled`'s count, given up.
        unsafe { Self::release(self.ptr) }
    }
}

impl<T: Debug> Debug for Pooled<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Pooled")
            .field("data", &self.inner().value)
            .finish()
    }
}

impl<T: Abandonable> Abandonable for Pooled<T> {
    unsafe fn abandon_in_place(mut this: NonNull<Self>) {
        // As `SingleThreaded`: the only owner abandons the value (and leaks its memory), any
        // other gives up its count.
        // SAFETY: the caller's `this` is a valid `Pooled`, not used after.
        let this = unsafe { this.as_mut() };
        if this.inner().count.get() == 1 {
            // SAFETY: the only owner: the value is ours to abandon.
            unsafe { T::abandon_in_place(NonNull::from_mut(&mut (*this.ptr.as_ptr()).value)) };
        } else {
            // SAFETY: `this` is not used after (the caller's contract).
            unsafe { core::ptr::drop_in_place(this) };
        }
    }
}

/// Access to a [`Pooled`]'s value; holds a count, as `SingleThreaded`'s guard holds an `Rc`.
pub struct Guard<'parent, T> {
    ptr: NonNull<Inner<T>>,
    _parent: PhantomData<&'parent T>,
}

impl<T> Deref for Guard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        // SAFETY: the guard's count keeps the block alive.
        unsafe { &self.ptr.as_ref().value }
    }
}

impl<T> Drop for Guard<'_, T> {
    fn drop(&mut self) {
        // SAFETY: the guard's count, given up.
        unsafe { Pooled::release(self.ptr) }
    }
}

impl<'parent, T: Send + Abandonable> LockGuard<'parent, T> for Guard<'parent, T> {}

impl<T: Send + Debug + Abandonable> ArcSyncPolicy<T> for Pooled<T> {
    type LockGuard<'parent>
        = Guard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        let mem = if pooled::<T>() {
            match FREE.try_with(FreeList::pop).ok().flatten() {
                Some(b) => b,
                None => new_block().ok_or(ArcSyncPolicyCreationError::InsufficientResources)?,
            }
        } else {
            // A port's state, at set-up: the time to fill the thread's list too.
            reserve(RESERVE);
            // SAFETY: `Inner<T>` holds a count, so its size is not zero.
            NonNull::new(unsafe { std::alloc::alloc(Layout::new::<Inner<T>>()) })
                .ok_or(ArcSyncPolicyCreationError::InsufficientResources)?
        };
        let ptr = mem.cast::<Inner<T>>();
        // SAFETY: `mem` is fresh memory of `Inner<T>`'s size and alignment (or a block, larger
        // and at least as aligned).
        unsafe {
            ptr.write(Inner {
                count: Cell::new(1),
                value,
            })
        };
        Ok(Self {
            ptr,
            _own: PhantomData,
        })
    }

    fn lock(&self) -> Self::LockGuard<'_> {
        self.acquire();
        Guard {
            ptr: self.ptr,
            _parent: PhantomData,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::rc::Rc;

    #[derive(Debug)]
    struct Probe(Rc<Cell<u32>>, [u64; 3]);
    impl Drop for Probe {
        fn drop(&mut self) {
            self.0.set(self.0.get() + 1);
        }
    }
    impl Abandonable for Probe {
        unsafe fn abandon_in_place(_: NonNull<Self>) {}
    }
    // SAFETY: test only, used on one thread.
    unsafe impl Send for Probe {}

    #[derive(Debug)]
    struct Big([u8; 4096]);
    impl Abandonable for Big {
        unsafe fn abandon_in_place(_: NonNull<Self>) {}
    }

    #[test]
    fn counts_share_and_drop_once_and_blocks_come_back() {
        assert!(pooled::<Probe>() && !pooled::<Big>());
        let drops = Rc::new(Cell::new(0));
        let big = Pooled::new(Big([7; 4096])).unwrap();
        let free = free_blocks();
        assert!(free >= RESERVE, "{free}");
        for i in 0..100 {
            let a = Pooled::new(Probe(drops.clone(), [1, 2, 3])).unwrap();
            assert_eq!(free_blocks(), free - 1);
            let b = a.clone();
            {
                let g = b.lock();
                assert_eq!(g.1, [1, 2, 3]);
                drop(a);
                assert_eq!(g.1[2], 3);
            }
            assert_eq!(drops.get(), i);
            drop(b);
            assert_eq!(free_blocks(), free);
        }
        assert_eq!(drops.get(), 100);
        assert_eq!(big.lock().0[4095], 7);
        let s = format!("{:?}", Pooled::new(Probe(drops.clone(), [0; 3])).unwrap());
        assert!(s.starts_with("Pooled"), "{s}");
    }
}
