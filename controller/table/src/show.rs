//! How the messages and the summary show periods and bytes.

/// `50 ms` when whole milliseconds, else `12345 ns`.
pub(crate) fn show_period(ns: u64) -> String {
    if ns != 0 && ns.is_multiple_of(1_000_000) {
        format!("{} ms", ns / 1_000_000)
    } else {
        format!("{ns} ns")
    }
}

/// `[50 ms, 100 ms]`.
pub(crate) fn show_periods(periods_ns: &[u64]) -> String {
    let list: Vec<String> = periods_ns.iter().map(|&ns| show_period(ns)).collect();
    format!("[{}]", list.join(", "))
}

/// The bytes as a quoted string (invalid UTF-8 replaced).
pub(crate) fn show_magic(bytes: &[u8; 8]) -> String {
    format!("{:?}", String::from_utf8_lossy(bytes))
}
