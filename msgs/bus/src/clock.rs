//! CLOCK_MONOTONIC: stamps shared by every process of the machine, and absolute-deadline sleep.

use nix::errno::Errno;
use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

/// Nanoseconds on CLOCK_MONOTONIC (a vDSO call, no syscall on Linux).
pub fn monotonic_ns() -> u64 {
    match clock_gettime(ClockId::CLOCK_MONOTONIC) {
        Ok(ts) => timespec_to_ns(&ts),
        // CLOCK_MONOTONIC always exists on Linux; clock_gettime can only fail for a bad clock id.
        Err(_) => 0,
    }
}

/// Sleep until the absolute CLOCK_MONOTONIC instant `deadline_ns` (`clock_nanosleep` with
/// `TIMER_ABSTIME`): no drift, no rounding to milliseconds. Resumes after signal interruptions.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = ns_to_timespec(deadline_ns);
    loop {
        match clock_nanosleep(
            ClockId::CLOCK_MONOTONIC,
            ClockNanosleepFlags::TIMER_ABSTIME,
            &ts,
        ) {
            Err(Errno::EINTR) => continue,
            _ => return,
        }
    }
}

/// Ask the kernel to wake this thread within 1 ns of its timers (the default slack of a normal
/// thread is 50 us, which would show up as wake-up latency). Returns whether it was applied.
pub fn minimise_timer_slack() -> bool {
    nix::sys::prctl::set_timerslack(1).is_ok()
}

pub fn ns_to_timespec(ns: u64) -> TimeSpec {
    TimeSpec::new((ns / 1_000_000_000) as i64, (ns % 1_000_000_000) as i64)
}

fn timespec_to_ns(ts: &TimeSpec) -> u64 {
    (ts.tv_sec() as u64) * 1_000_000_000 + ts.tv_nsec() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_never_goes_back_and_sleep_reaches_its_deadline() {
        let a = monotonic_ns();
        let deadline = a + 2_000_000;
        sleep_until_ns(deadline);
        let b = monotonic_ns();
        assert!(b >= deadline, "woke before the deadline");
        assert_eq!(
            timespec_to_ns(&ns_to_timespec(1_234_567_890_123)),
            1_234_567_890_123
        );
    }
}
