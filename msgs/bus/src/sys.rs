//! The plant side's only `unsafe`: borrowing the file descriptor owned by an iceoryx2 listener so
//! that it can be multiplexed with a timerfd in one epoll set.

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
