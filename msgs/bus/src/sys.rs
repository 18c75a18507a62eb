//! The bus crate's only `unsafe`: borrowing the file descriptor owned by an iceoryx2 listener so
//! that it can be multiplexed with a timerfd in one epoll set; the calling thread's scheduling
//! policy and nice value (the non-real-time threads lower themselves, [`crate::rtsetup`]).

#![allow(unsafe_code)]

use iceoryx2::prelude::FileDescriptorBased;
use std::os::fd::BorrowedFd;

/// Borrow the descriptor of an iceoryx2 listener (or any other descriptor owner) for as long as
/// the owner lives.
pub fn borrow_fd<T: FileDescriptorBased>(owner: &T) -> BorrowedFd<'_> {
    // SAFETY: `native_handle` requires that the value is not kept beyond the owner's lifetime and
    // not closed by us: it is wrapped at once in a `BorrowedFd` whose lifetime is that of `&owner`
    // (so the descriptor stays open while it exists), and a `BorrowedFd` never closes. A created
    // listener always holds a valid descriptor (never -1), as `borrow_raw` requires.
    unsafe { BorrowedFd::borrow_raw(owner.file_descriptor().native_handle()) }
}

/// Put the calling thread at `SCHED_OTHER` (static priority 0) with nice value `nice`: the
/// policy first (a thread that inherited `SCHED_FIFO` from its creator leaves it), then the
/// nice value. On Linux both calls with id 0 act on the calling thread only, not the process.
/// Lowering one's own priority needs no privilege.
pub fn set_this_thread_normal(nice: i32) -> Result<(), nix::errno::Errno> {
    use nix::libc;
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `sched_setscheduler` reads the `sched_param` behind the pointer during the call
    // only; it points to a live local. Id 0 is the calling thread.
    let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    if r != 0 {
        return Err(nix::errno::Errno::last());
    }
    // SAFETY: `setpriority` takes plain integers and touches no memory of ours.
    let r = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) };
    if r != 0 {
        return Err(nix::errno::Errno::last());
    }
    Ok(())
}

/// The calling thread's scheduling policy (`SCHED_OTHER` = 0, `SCHED_FIFO` = 1, ...) and nice
/// value.
pub fn this_thread_scheduling() -> Result<(i32, i32), nix::errno::Errno> {
    use nix::libc;
    // SAFETY: takes an integer id (0: the calling thread), touches no memory of ours.
    let policy = unsafe { libc::sched_getscheduler(0) };
    if policy < 0 {
        return Err(nix::errno::Errno::last());
    }
    // -1 is a valid nice value: errno tells an error from it.
    nix::errno::Errno::clear();
    // SAFETY: plain integers, no memory of ours.
    let nice = unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) };
    if nice == -1 && nix::errno::Errno::last_raw() != 0 {
        return Err(nix::errno::Errno::last());
    }
    Ok((policy, nice))
}
