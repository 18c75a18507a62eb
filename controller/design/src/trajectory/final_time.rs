//! The common final time of a set of sampling periods (thesis section 3.3, (21), (38)): the
//! final time of a reference time-scaled so that every period divides it.

/// Why there is no common final time.
#[derive(Debug, thiserror::Error)]
#[error("common final time: {0}")]
pub struct TimeGridError(pub String);

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// The final time (ns) of a reference of `duration_s` (s) time-scaled to a grid common to all
/// `periods_ns` (thesis section 3.3, (21), (38)): the smallest multiple of the least common
/// multiple of the periods that is at least the duration ("the nearest multiple higher than the
/// original final time"; a duration already on the grid stays). The duration is first rounded
/// to the nearest nanosecond, so floating-point noise does not add a whole period.
///
/// Refuses no periods, a zero period, a duration that is not positive and finite, and
/// overflow of `u64` nanoseconds.
pub fn common_final_time_ns(duration_s: f64, periods_ns: &[u64]) -> Result<u64, TimeGridError> {
    let bad = |reason: String| Err(TimeGridError(reason));
    if periods_ns.is_empty() {
        return bad("no sampling periods given".into());
    }
    if let Some(i) = periods_ns.iter().position(|&p| p == 0) {
        return bad(format!("sampling period {} is 0 ns", i + 1));
    }
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return bad(format!(
            "the duration must be positive and finite, got {duration_s} s"
        ));
    }
    let Some(lcm) = periods_ns
        .iter()
        .try_fold(1u64, |acc, &p| (acc / gcd(acc, p)).checked_mul(p))
    else {
        return bad(format!(
            "the least common multiple of the periods {periods_ns:?} ns overflows"
        ));
    };
    let duration_ns = (duration_s * 1e9).round();
    if duration_ns >= u64::MAX as f64 {
        return bad(format!(
            "the duration {duration_s} s overflows u64 nanoseconds"
        ));
    }
    let multiples = (duration_ns as u64).div_ceil(lcm).max(1);
    match multiples.checked_mul(lcm) {
        Some(t_ns) => {
            // Before anything is designed (allocated) over the horizon.
            let shortest = periods_ns.iter().copied().min().unwrap_or(1);
            let horizon = t_ns / shortest;
            if horizon > u64::from(gain_table::MAX_HORIZON) {
                return bad(format!(
                    "the final time {} s is {horizon} periods of {shortest} ns, more than the {} intervals of a gain table (gain_table::MAX_HORIZON)",
                    t_ns as f64 / 1e9,
                    gain_table::MAX_HORIZON
                ));
            }
            Ok(t_ns)
        }
        None => bad(format!(
            "{multiples} times the least common multiple {lcm} ns overflows"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn common_final_time_is_the_next_multiple_of_the_lcm() {
        let periods = [60_000_000, 100_000_000, 200_000_000];
        assert_eq!(common_final_time_ns(0.95, &periods).unwrap(), 1_200_000_000);
        assert_eq!(common_final_time_ns(0.6, &periods).unwrap(), 600_000_000);
        assert_eq!(
            common_final_time_ns(0.6000001, &periods).unwrap(),
            1_200_000_000
        );
        assert_eq!(
            common_final_time_ns(0.95, &[100_000_000]).unwrap(),
            1_000_000_000
        );
        assert_eq!(
            common_final_time_ns(0.95, &[60_000_000]).unwrap(),
            960_000_000
        );
        // Float noise below half a nanosecond does not add a period.
        assert_eq!(
            common_final_time_ns(0.1 + 0.2 + 0.3, &[100_000_000]).unwrap(),
            600_000_000
        );
        assert_eq!(common_final_time_ns(1e-12, &[10]).unwrap(), 10);
    }

    #[test]
    fn common_final_time_refuses_bad_arguments() {
        let msg = |r: Result<u64, TimeGridError>| r.unwrap_err().to_string();
        assert!(msg(common_final_time_ns(1.0, &[])).contains("no sampling periods"));
        assert!(msg(common_final_time_ns(1.0, &[100, 0])).contains("period 2 is 0 ns"));
        assert!(msg(common_final_time_ns(0.0, &[100])).contains("positive"));
        assert!(msg(common_final_time_ns(-1.0, &[100])).contains("positive"));
        assert!(msg(common_final_time_ns(f64::NAN, &[100])).contains("positive"));
        assert!(msg(common_final_time_ns(1.0, &[u64::MAX, u64::MAX - 1])).contains("overflows"));
        assert!(msg(common_final_time_ns(1e30, &[100])).contains("overflows"));
    }

    #[test]
    fn a_final_time_beyond_the_tables_horizon_is_refused() {
        // 1000 s at 1 ms is the bound; a millisecond more is over it.
        assert_eq!(
            common_final_time_ns(1000.0, &[1_000_000]).unwrap(),
            1_000_000_000_000
        );
        let err = common_final_time_ns(1000.001, &[1_000_000, 2_000_000]).unwrap_err();
        assert!(
            err.to_string().contains(
                "is 1000002 periods of 1000000 ns, more than the 1000000 intervals of a gain table"
            ),
            "{err}"
        );
        assert!(common_final_time_ns(1e12, &[1_000_000]).is_err());
    }
}
