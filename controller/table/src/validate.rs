//! The table's own consistency: sizes within the bus maxima, the periods and the final time,
//! every array of its exact length and finite ([`GainTable::validate`]).

use crate::show::show_period;
use crate::types::{GainTable, MAX_HORIZON, MAX_INPUTS, MAX_OUTPUTS, MAX_STATES, PeriodTable};

/// Why a table is inconsistent ([`GainTable::validate`]).
#[derive(Debug, thiserror::Error)]
pub enum InvalidTable {
    #[error("invalid table: {what} = {found} is out of range {min}..={max}")]
    Size {
        what: &'static str,
        found: u32,
        min: u32,
        max: u32,
    },
    #[error("invalid table: the final time is 0")]
    ZeroFinalTime,
    #[error("invalid table: no periods")]
    NoPeriods,
    #[error("invalid table: a period of 0 ns (period #{index})")]
    ZeroPeriod { index: usize },
    #[error("invalid table: period {} appears twice", show_period(*.period_ns))]
    DuplicatePeriod { period_ns: u64 },
    #[error(
        "invalid table: periods must increase, period {} follows {}",
        show_period(*.period_ns),
        show_period(*.previous_ns)
    )]
    UnsortedPeriods { previous_ns: u64, period_ns: u64 },
    #[error(
        "invalid table: period {} does not divide the final time {}",
        show_period(*.period_ns),
        show_period(*.t_final_ns)
    )]
    PeriodNotDividing { period_ns: u64, t_final_ns: u64 },
    #[error(
        "invalid table: period {}: the final time is {horizon} periods, more than the {MAX_HORIZON} intervals of a gain table",
        show_period(*.period_ns)
    )]
    HorizonTooLong { period_ns: u64, horizon: u64 },
    #[error(
        "invalid table: period {}: horizon N = {found}, expected {expected} (final time / period)",
        show_period(*.period_ns)
    )]
    HorizonMismatch {
        period_ns: u64,
        expected: u64,
        found: u32,
    },
    #[error(
        "invalid table: period {}: {array} has {found} numbers, expected {expected} ({shape})",
        show_period(*.period_ns)
    )]
    ArrayLength {
        period_ns: u64,
        array: &'static str,
        shape: &'static str,
        expected: u64,
        found: usize,
    },
    #[error(
        "invalid table: period {}: {array}[{index}] is {value}, every number must be finite",
        show_period(*.period_ns)
    )]
    NonFinite {
        period_ns: u64,
        array: &'static str,
        index: usize,
        value: f64,
    },
    #[error(
        "invalid table: period {}: the input delay {} is not below the period",
        show_period(*.period_ns),
        show_period(*.input_delay_ns)
    )]
    InputDelay { period_ns: u64, input_delay_ns: u64 },
    #[error(
        "invalid table: period {}: interval {index} is 0 ns, every sampling interval must be positive",
        show_period(*.period_ns)
    )]
    ZeroInterval { period_ns: u64, index: usize },
    #[error(
        "invalid table: period {}: its {horizon} sampling intervals sum to {}, not the final time {}",
        show_period(*.period_ns),
        show_period(*.sum_ns),
        show_period(*.t_final_ns)
    )]
    IntervalsNotFinalTime {
        period_ns: u64,
        horizon: usize,
        sum_ns: u64,
        t_final_ns: u64,
    },
    #[error(
        "invalid table: period {}: the input delay {} is not below its shortest sampling interval {}",
        show_period(*.period_ns),
        show_period(*.input_delay_ns),
        show_period(*.shortest_ns)
    )]
    InputDelayInterval {
        period_ns: u64,
        input_delay_ns: u64,
        shortest_ns: u64,
    },
    #[error(
        "invalid table: period {} has an estimator but the header has n_outputs = 0",
        show_period(*.period_ns)
    )]
    EstimatorWithoutOutputs { period_ns: u64 },
}

/// Checks one array of a period: its length, then that every number is finite.
fn check_array(
    period_ns: u64,
    array: &'static str,
    shape: &'static str,
    values: &[f64],
    expected: u64,
) -> Result<(), InvalidTable> {
    if values.len() as u64 != expected {
        return Err(InvalidTable::ArrayLength {
            period_ns,
            array,
            shape,
            expected,
            found: values.len(),
        });
    }
    if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(InvalidTable::NonFinite {
            period_ns,
            array,
            index,
            value,
        });
    }
    Ok(())
}

fn check_size(what: &'static str, found: u32, min: u32, max: u32) -> Result<(), InvalidTable> {
    if (min..=max).contains(&found) {
        Ok(())
    } else {
        Err(InvalidTable::Size {
            what,
            found,
            min,
            max,
        })
    }
}

/// A uniformly sampled period: it divides the final time, `horizon = t_final / period`.
fn check_uniform(period: &PeriodTable, t_final_ns: u64) -> Result<(), InvalidTable> {
    let period_ns = period.period_ns;
    if !t_final_ns.is_multiple_of(period_ns) {
        return Err(InvalidTable::PeriodNotDividing {
            period_ns,
            t_final_ns,
        });
    }
    let expected = t_final_ns / period_ns;
    if expected > u64::from(MAX_HORIZON) {
        return Err(InvalidTable::HorizonTooLong {
            period_ns,
            horizon: expected,
        });
    }
    if u64::from(period.horizon) != expected {
        return Err(InvalidTable::HorizonMismatch {
            period_ns,
            expected,
            found: period.horizon,
        });
    }
    Ok(())
}

/// An unequally sampled period: `horizon` positive intervals summing to the final time, the
/// input delay below the shortest.
fn check_intervals(period: &PeriodTable, t_final_ns: u64) -> Result<(), InvalidTable> {
    let period_ns = period.period_ns;
    let n = period.intervals_ns.len();
    if n > MAX_HORIZON as usize {
        return Err(InvalidTable::HorizonTooLong {
            period_ns,
            horizon: n as u64,
        });
    }
    if n != period.horizon as usize {
        return Err(InvalidTable::HorizonMismatch {
            period_ns,
            expected: n as u64,
            found: period.horizon,
        });
    }
    if let Some(index) = period.intervals_ns.iter().position(|&t| t == 0) {
        return Err(InvalidTable::ZeroInterval { period_ns, index });
    }
    let sum_ns = period
        .intervals_ns
        .iter()
        .fold(0u64, |a, &t| a.saturating_add(t));
    if sum_ns != t_final_ns {
        return Err(InvalidTable::IntervalsNotFinalTime {
            period_ns,
            horizon: n,
            sum_ns,
            t_final_ns,
        });
    }
    let shortest_ns = period.shortest_interval_ns();
    if period.input_delay_ns >= shortest_ns {
        return Err(InvalidTable::InputDelayInterval {
            period_ns,
            input_delay_ns: period.input_delay_ns,
            shortest_ns,
        });
    }
    Ok(())
}

impl GainTable {
    /// Checks that the table is consistent: sizes within the bus maxima (1 ≤ n ≤ 8,
    /// 1 ≤ m ≤ 4, p ≤ 8), a positive final time, at least one period, periods positive,
    /// strictly increasing, each dividing the final time with `horizon = t_final / period` (an
    /// unequally sampled one: `horizon` positive intervals summing to it, the input delay below
    /// the shortest), every
    /// array of its exact length (see the module documentation), every number finite, and
    /// p ≥ 1 when a period has an estimator.
    pub fn validate(&self) -> Result<(), InvalidTable> {
        let h = &self.header;
        check_size("n_states", h.n_states, 1, MAX_STATES)?;
        check_size("n_inputs", h.n_inputs, 1, MAX_INPUTS)?;
        check_size("n_outputs", h.n_outputs, 0, MAX_OUTPUTS)?;
        if h.t_final_ns == 0 {
            return Err(InvalidTable::ZeroFinalTime);
        }
        if self.periods.is_empty() {
            return Err(InvalidTable::NoPeriods);
        }
        let (n, m, p) = (
            u64::from(h.n_states),
            u64::from(h.n_inputs),
            u64::from(h.n_outputs),
        );
        let mut previous_ns: Option<u64> = None;
        for (index, period) in self.periods.iter().enumerate() {
            let period_ns = period.period_ns;
            if period_ns == 0 {
                return Err(InvalidTable::ZeroPeriod { index });
            }
            if let Some(previous_ns) = previous_ns {
                if period_ns == previous_ns {
                    return Err(InvalidTable::DuplicatePeriod { period_ns });
                }
                if period_ns < previous_ns {
                    return Err(InvalidTable::UnsortedPeriods {
                        previous_ns,
                        period_ns,
                    });
                }
            }
            previous_ns = Some(period_ns);
            if period.is_uniform() {
                check_uniform(period, h.t_final_ns)?;
            } else {
                check_intervals(period, h.t_final_ns)?;
            }
            // N < 2^32 and n, m, p ≤ 8: no product below overflows a u64.
            let big_n = u64::from(period.horizon);
            check_array(period_ns, "gain", "N × m × n", &period.gain, big_n * m * n)?;
            check_array(period_ns, "u_ff", "N × m", &period.u_ff, big_n * m)?;
            check_array(
                period_ns,
                "x_ref",
                "(N + 1) × n",
                &period.x_ref,
                (big_n + 1) * n,
            )?;
            check_array(period_ns, "hold_gain", "m × n", &period.hold_gain, m * n)?;
            if period.input_delay_ns >= period_ns {
                return Err(InvalidTable::InputDelay {
                    period_ns,
                    input_delay_ns: period.input_delay_ns,
                });
            }
            check_array(
                period_ns,
                "gain_u",
                "N × m × m",
                &period.gain_u,
                big_n * m * m,
            )?;
            check_array(
                period_ns,
                "hold_gain_u",
                "m × m",
                &period.hold_gain_u,
                m * m,
            )?;
            if let Some(est) = &period.estimator {
                if p == 0 {
                    return Err(InvalidTable::EstimatorWithoutOutputs { period_ns });
                }
                check_array(
                    period_ns,
                    "estimator.phi_minus_hc",
                    "N × n × n",
                    &est.phi_minus_hc,
                    big_n * n * n,
                )?;
                check_array(period_ns, "estimator.h", "N × n × p", &est.h, big_n * n * p)?;
                check_array(
                    period_ns,
                    "estimator.gamma",
                    "N × n × m",
                    &est.gamma,
                    big_n * n * m,
                )?;
                check_array(
                    period_ns,
                    "estimator.gamma1",
                    "N × n × m",
                    &est.gamma1,
                    big_n * n * m,
                )?;
                check_array(period_ns, "estimator.c", "N × p × n", &est.c, big_n * p * n)?;
                if !est.covariance.is_empty() {
                    check_array(
                        period_ns,
                        "estimator.covariance",
                        "N × n × n (or empty)",
                        &est.covariance,
                        big_n * n * n,
                    )?;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{EncodeError, encode};
    use crate::testing::{MS, T_FINAL_NS, period, sample};
    use crate::types::{PeriodTable, TableHeader};

    #[test]
    fn sample_is_valid() {
        sample().validate().unwrap();
    }

    #[test]
    fn unequal_intervals_must_be_positive_sum_to_the_final_time_and_exceed_the_delay() {
        let table = crate::testing::unequally_sampled();
        table.validate().unwrap();
        let p = &table.periods[1];
        assert_eq!(
            (p.time_ns(10), p.time_ns(18), p.time_ns(19)),
            (200 * MS, T_FINAL_NS, 1_100 * MS)
        );
        assert_eq!(p.times_ns()[11], 300 * MS);
        assert_eq!(
            (
                p.interval_ns(9),
                p.interval_ns(10),
                p.shortest_interval_ns()
            ),
            (20 * MS, 100 * MS, 20 * MS)
        );
        let mut t = table.clone();
        t.periods[1].intervals_ns[3] = 0;
        t.periods[1].intervals_ns[4] += 20 * MS;
        let err = t.validate().unwrap_err();
        assert!(
            matches!(err, InvalidTable::ZeroInterval { index: 3, .. }),
            "{err:?}"
        );
        let mut t = table.clone();
        t.periods[1].intervals_ns[0] += 1;
        let err = t.validate().unwrap_err();
        assert!(err.to_string().contains("sum to 1000000001 ns"), "{err}");
        let mut t = table.clone();
        t.periods[1].input_delay_ns = 20 * MS;
        let err = t.validate().unwrap_err();
        assert!(
            matches!(err, InvalidTable::InputDelayInterval { shortest_ns, .. } if shortest_ns == 20 * MS),
            "{err:?}"
        );
        let mut t = table;
        t.periods[1].intervals_ns.pop();
        let err = t.validate().unwrap_err();
        assert!(
            matches!(
                err,
                InvalidTable::HorizonMismatch {
                    expected: 17,
                    found: 18,
                    ..
                }
            ),
            "{err:?}"
        );
    }

    #[test]
    fn validate_refuses_wrong_array_lengths() {
        type Pick = fn(&mut PeriodTable) -> &mut Vec<f64>;
        let cases: [(&str, Pick, u64); 12] = [
            (
                "estimator.gamma1",
                |p| &mut p.estimator.as_mut().unwrap().gamma1,
                20 * 4 * 2,
            ),
            ("gain", |p| &mut p.gain, 20 * 2 * 4),
            ("gain_u", |p| &mut p.gain_u, 20 * 2 * 2),
            ("hold_gain_u", |p| &mut p.hold_gain_u, 2 * 2),
            ("u_ff", |p| &mut p.u_ff, 20 * 2),
            ("x_ref", |p| &mut p.x_ref, 21 * 4),
            ("hold_gain", |p| &mut p.hold_gain, 2 * 4),
            (
                "estimator.phi_minus_hc",
                |p| &mut p.estimator.as_mut().unwrap().phi_minus_hc,
                20 * 4 * 4,
            ),
            (
                "estimator.h",
                |p| &mut p.estimator.as_mut().unwrap().h,
                20 * 4 * 2,
            ),
            (
                "estimator.gamma",
                |p| &mut p.estimator.as_mut().unwrap().gamma,
                20 * 4 * 2,
            ),
            (
                "estimator.c",
                |p| &mut p.estimator.as_mut().unwrap().c,
                20 * 2 * 4,
            ),
            (
                "estimator.covariance",
                |p| &mut p.estimator.as_mut().unwrap().covariance,
                20 * 4 * 4,
            ),
        ];
        for (name, pick, expected_len) in cases {
            for delta in [-1i64, 1] {
                let mut table = sample();
                let array = pick(&mut table.periods[0]);
                assert_eq!(array.len() as u64, expected_len, "{name}");
                if delta < 0 {
                    array.pop();
                } else {
                    array.push(0.0);
                }
                let found_len = array.len();
                let err = table.validate().unwrap_err();
                assert!(
                    matches!(&err, InvalidTable::ArrayLength { period_ns, array, expected, found, .. }
                        if *period_ns == 50 * MS && *array == name
                            && *expected == expected_len && *found == found_len),
                    "{name}: {err:?}"
                );
                let message = err.to_string();
                assert!(message.contains("period 50 ms"), "{message}");
                assert!(message.contains(name), "{message}");
                assert!(
                    message.contains(&format!("has {found_len} numbers, expected {expected_len}")),
                    "{message}"
                );
                assert!(matches!(
                    encode(&table).unwrap_err(),
                    EncodeError::Invalid(InvalidTable::ArrayLength { .. })
                ));
            }
        }
        // An estimator without covariances (an older table's) is valid.
        let mut table = sample();
        table.periods[0]
            .estimator
            .as_mut()
            .unwrap()
            .covariance
            .clear();
        table.validate().unwrap();
        // The last entry of x_ref (the final reference) is required.
        let mut table = sample();
        table.periods[1].x_ref.truncate(10 * 4);
        assert!(matches!(
            table.validate().unwrap_err(),
            InvalidTable::ArrayLength { period_ns, array: "x_ref", expected: 44, found: 40, .. }
                if period_ns == 100 * MS
        ));
    }

    #[test]
    fn validate_refuses_non_finite_numbers() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut table = sample();
            table.periods[1].x_ref[43] = bad;
            let err = table.validate().unwrap_err();
            assert!(
                matches!(err, InvalidTable::NonFinite { period_ns, array: "x_ref", index: 43, .. }
                    if period_ns == 100 * MS),
                "{err:?}"
            );
            assert!(err.to_string().contains("period 100 ms"), "{err}");

            let mut table = sample();
            table.periods[0].estimator.as_mut().unwrap().h[0] = bad;
            assert!(matches!(
                table.validate().unwrap_err(),
                InvalidTable::NonFinite {
                    array: "estimator.h",
                    index: 0,
                    ..
                }
            ));

            for (array, index) in [("gain_u", 79), ("hold_gain_u", 3)] {
                let mut table = sample();
                let p = &mut table.periods[0];
                if array == "gain_u" {
                    p.gain_u[index] = bad;
                } else {
                    p.hold_gain_u[index] = bad;
                }
                let err = table.validate().unwrap_err();
                assert!(
                    matches!(err, InvalidTable::NonFinite { array: a, index: i, .. }
                        if a == array && i == index),
                    "{array}: {err:?}"
                );
            }

            let mut table = sample();
            table.periods[0].hold_gain[7] = bad;
            assert!(matches!(
                table.validate().unwrap_err(),
                InvalidTable::NonFinite {
                    array: "hold_gain",
                    index: 7,
                    ..
                }
            ));
        }
    }

    #[test]
    fn validate_refuses_a_period_not_dividing_the_final_time() {
        let mut table = sample();
        // 1 s / 30 ms is not an integer.
        table.periods[0] = period(30 * MS, false, 1);
        let err = table.validate().unwrap_err();
        assert!(
            matches!(err, InvalidTable::PeriodNotDividing { period_ns, t_final_ns }
                if period_ns == 30 * MS && t_final_ns == T_FINAL_NS),
            "{err:?}"
        );
        assert!(err.to_string().contains("period 30 ms"), "{err}");

        let mut table = sample();
        table.periods[0].period_ns = 0;
        assert!(matches!(
            table.validate().unwrap_err(),
            InvalidTable::ZeroPeriod { index: 0 }
        ));
    }

    #[test]
    fn validate_refuses_an_input_delay_of_a_period_or_more() {
        let mut table = sample();
        table.periods[1].input_delay_ns = 100 * MS;
        let err = table.validate().unwrap_err();
        assert!(
            matches!(err, InvalidTable::InputDelay { period_ns, input_delay_ns }
                if period_ns == 100 * MS && input_delay_ns == 100 * MS),
            "{err:?}"
        );
        assert!(err.to_string().contains("input delay"), "{err}");
        table.periods[1].input_delay_ns = 100 * MS - 1;
        table.validate().unwrap();
    }

    #[test]
    fn validate_refuses_a_horizon_mismatch() {
        let mut table = sample();
        table.periods[1].horizon = 11;
        let err = table.validate().unwrap_err();
        assert!(
            matches!(err, InvalidTable::HorizonMismatch { period_ns, expected: 10, found: 11 }
                if period_ns == 100 * MS),
            "{err:?}"
        );
    }

    #[test]
    fn validate_refuses_unsorted_or_duplicate_periods() {
        let mut table = sample();
        table.periods.reverse();
        let err = table.validate().unwrap_err();
        assert!(
            matches!(err, InvalidTable::UnsortedPeriods { previous_ns, period_ns }
                if previous_ns == 100 * MS && period_ns == 50 * MS),
            "{err:?}"
        );

        let mut table = sample();
        table.periods[1] = table.periods[0].clone();
        assert!(matches!(
            table.validate().unwrap_err(),
            InvalidTable::DuplicatePeriod { period_ns } if period_ns == 50 * MS
        ));

        let mut table = sample();
        table.periods.clear();
        assert!(matches!(
            table.validate().unwrap_err(),
            InvalidTable::NoPeriods
        ));
    }

    #[test]
    fn validate_refuses_an_estimator_without_outputs() {
        let mut table = sample();
        table.header.n_outputs = 0;
        let err = table.validate().unwrap_err();
        assert!(
            matches!(err, InvalidTable::EstimatorWithoutOutputs { period_ns } if period_ns == 50 * MS),
            "{err:?}"
        );

        // Without any estimator, p = 0 is fine.
        table.periods[0].estimator = None;
        table.validate().unwrap();
    }

    #[test]
    fn validate_refuses_sizes_outside_the_bus_maxima() {
        type Set = fn(&mut TableHeader, u32);
        let cases: [(&str, Set, u32); 5] = [
            ("n_states", |h, v| h.n_states = v, 0),
            ("n_states", |h, v| h.n_states = v, 9),
            ("n_inputs", |h, v| h.n_inputs = v, 0),
            ("n_inputs", |h, v| h.n_inputs = v, 5),
            ("n_outputs", |h, v| h.n_outputs = v, 9),
        ];
        for (name, set, value) in cases {
            let mut table = sample();
            set(&mut table.header, value);
            let err = table.validate().unwrap_err();
            assert!(
                matches!(err, InvalidTable::Size { what, found, .. } if what == name && found == value),
                "{name} = {value}: {err:?}"
            );
        }

        let mut table = sample();
        table.header.t_final_ns = 0;
        assert!(matches!(
            table.validate().unwrap_err(),
            InvalidTable::ZeroFinalTime
        ));
    }

    #[test]
    fn validate_refuses_a_horizon_beyond_the_bound() {
        let mut table = sample();
        table.header.t_final_ns = (u64::from(MAX_HORIZON) + 1) * 50 * MS;
        table.periods.truncate(1);
        table.periods[0].period_ns = 50 * MS;
        let err = table.validate().unwrap_err();
        assert!(
            matches!(err, InvalidTable::HorizonTooLong { horizon, .. } if horizon == u64::from(MAX_HORIZON) + 1),
            "{err:?}"
        );
        assert_eq!(
            err.to_string(),
            "invalid table: period 50 ms: the final time is 1000001 periods, more than the 1000000 intervals of a gain table"
        );
    }
}
