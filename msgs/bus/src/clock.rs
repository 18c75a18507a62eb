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

/// Wake at the absolute CLOCK_MONOTONIC instant `deadline_ns` with a spin of `spin_ns`: sleep
/// ([`sleep_until_ns`]) to `deadline_ns - spin_ns`, then read the clock (with
/// [`std::hint::spin_loop`] between readings) until it reaches the deadline. Returns the wake-up,
/// the first reading at or after the deadline (never before it; later where the sleep itself
/// overshot). A spin of 0 is the plain sleep and one reading. Nothing but the sleep and the clock
/// (vDSO): no allocation, no other syscall.
pub fn sleep_spin_until_ns(deadline_ns: u64, spin_ns: u64) -> u64 {
    if spin_ns == 0 {
        sleep_until_ns(deadline_ns);
        return monotonic_ns();
    }
    let coarse = deadline_ns.saturating_sub(spin_ns);
    if monotonic_ns() < coarse {
        sleep_until_ns(coarse);
    }
    loop {
        let now = monotonic_ns();
        if now >= deadline_ns {
            return now;
        }
        std::hint::spin_loop();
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

    /// The spin wait returns at or after its deadline, never before, and its wake-up is a reading
    /// of the clock (no later reading is earlier): with no spin, a spin shorter than the wait, a
    /// spin longer than the whole wait, and a deadline already past. Orderings only, no durations.
    #[test]
    fn spin_wait_returns_at_or_after_its_deadline() {
        for spin_ns in [0, 30_000, 200_000, 10_000_000] {
            for ahead_ns in [0, 1, 50_000, 2_000_000] {
                let deadline = monotonic_ns() + ahead_ns;
                let woke = sleep_spin_until_ns(deadline, spin_ns);
                let after = monotonic_ns();
                assert!(
                    woke >= deadline,
                    "spin {spin_ns} ns, {ahead_ns} ns ahead: woke before the deadline"
                );
                assert!(
                    after >= woke,
                    "the wake-up is later than the clock after it"
                );
            }
        }
        let past = monotonic_ns();
        let woke = sleep_spin_until_ns(past.saturating_sub(1_000_000), 30_000);
        assert!(
            woke >= past,
            "a deadline already past: the wake-up went back in time"
        );
    }
}
