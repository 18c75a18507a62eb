//! Standard output for the binaries (`controller`, `plant-sim`): [`outln!`](crate::outln) and
//! [`out!`](crate::out) instead of `println!` and `print!`, which panic when stdout is a closed
//! pipe (`ctl stats | head`) or a full device (`> /dev/full`).
//!
//! - A closed pipe (`EPIPE`) ends the output quietly: later writes are dropped and the command
//!   goes on to its end (a run's files are written, its plant stopped) and exits with the
//!   status it would have had.
//! - Another error (a full device, an I/O error) is reported once on stderr, later writes are
//!   dropped, the command goes on to its end and [`failed`] says so: the binaries then exit 1.
//!
//! [`finish`] flushes what is buffered (the binaries call it before they exit: an error at that
//! last flush is one too).

use std::io::Write;
use std::sync::atomic::{AtomicU8, Ordering};

const OPEN: u8 = 0;
const CLOSED: u8 = 1;
const FAILED: u8 = 2;

static STATE: AtomicU8 = AtomicU8::new(OPEN);

/// Write to stdout (the macros' body); see the module.
pub fn write_fmt(args: std::fmt::Arguments<'_>) {
    if STATE.load(Ordering::Relaxed) != OPEN {
        return;
    }
    let r = std::io::stdout().lock().write_fmt(args);
    settle(r);
}

/// Flush stdout; an error is handled as in [`write_fmt`].
pub fn finish() {
    if STATE.load(Ordering::Relaxed) == OPEN {
        settle(std::io::stdout().lock().flush());
    }
}

/// Whether writing to stdout failed (not a closed pipe: that ends quietly).
pub fn failed() -> bool {
    STATE.load(Ordering::Relaxed) == FAILED
}

fn settle(r: std::io::Result<()>) {
    match r {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            STATE.store(CLOSED, Ordering::Relaxed);
        }
        Err(e) => {
            STATE.store(FAILED, Ordering::Relaxed);
            eprintln!(
                "error: cannot write to standard output: {e}; the rest of the output is dropped, the command goes on to its end (its files are written) and exits 1"
            );
        }
    }
}

/// `println!` to stdout without its panics (see [`crate::stdout`]).
#[macro_export]
macro_rules! outln {
    () => {
        $crate::stdout::write_fmt(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::stdout::write_fmt(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` to stdout without its panics (see [`crate::stdout`]).
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::stdout::write_fmt(format_args!($($arg)*))
    };
}
