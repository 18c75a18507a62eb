//! The table against what a config asks: its model, sizes, periods and design hash
//! ([`GainTable::expect`], [`GainTable::expect_runnable`]). This is how a stale table (the model
//! or the design changed since it was written) is detected.

use crate::show::{show_period, show_periods};
use crate::types::GainTable;

/// Why a table is not the one a config asks for.
#[derive(Debug, thiserror::Error)]
pub enum StaleTable {
    #[error("stale table: designed for {found} states, the config's model has {expected}")]
    StatesMismatch { expected: usize, found: u32 },
    #[error("stale table: designed for {found} inputs, the config's model has {expected}")]
    InputsMismatch { expected: usize, found: u32 },
    #[error(
        "stale table: it holds periods {}, the config asks for {}",
        show_periods(.found),
        show_periods(.expected)
    )]
    PeriodsMismatch { expected: Vec<u64>, found: Vec<u64> },
    #[error(
        "stale table: it has no period of {} for the config's `{field}` (it holds {})",
        show_period(*.period_ns),
        show_periods(.found)
    )]
    MissingPeriod {
        field: String,
        period_ns: u64,
        found: Vec<u64>,
    },
    #[error("stale table: designed for model {found:?}, the config asks for {expected:?}")]
    ModelMismatch { expected: String, found: String },
    #[error(
        "stale table: design hash {found}, the config's model and design give {expected} (redesign)"
    )]
    DesignMismatch { expected: String, found: String },
}

impl GainTable {
    /// Refuses a table that was not designed for what the config asks: its sizes, its set of
    /// periods (in any order), its model preset or its design hash differ. This is how a stale
    /// table (the model or the design changed since it was written) is detected.
    pub fn expect(
        &self,
        n_states: usize,
        n_inputs: usize,
        periods_ns: &[u64],
        model: &str,
        design_hash: &str,
    ) -> Result<(), StaleTable> {
        let h = &self.header;
        if h.model != model {
            return Err(StaleTable::ModelMismatch {
                expected: model.to_owned(),
                found: h.model.clone(),
            });
        }
        if u64::from(h.n_states) != n_states as u64 {
            return Err(StaleTable::StatesMismatch {
                expected: n_states,
                found: h.n_states,
            });
        }
        if u64::from(h.n_inputs) != n_inputs as u64 {
            return Err(StaleTable::InputsMismatch {
                expected: n_inputs,
                found: h.n_inputs,
            });
        }
        let mut expected: Vec<u64> = periods_ns.to_vec();
        expected.sort_unstable();
        expected.dedup();
        let mut found: Vec<u64> = self.periods.iter().map(|p| p.period_ns).collect();
        found.sort_unstable();
        found.dedup();
        if expected != found {
            return Err(StaleTable::PeriodsMismatch { expected, found });
        }
        if h.design_hash != design_hash {
            return Err(StaleTable::DesignMismatch {
                expected: design_hash.to_owned(),
                found: h.design_hash.clone(),
            });
        }
        Ok(())
    }

    /// Refuses a table a config without `[design]` cannot run: another model preset or sizes,
    /// or a period the config asks for (`(field, period)`: the run's period, each scripted swap's)
    /// that the table has not. Other periods of the table are allowed.
    pub fn expect_runnable(
        &self,
        n_states: usize,
        n_inputs: usize,
        model: &str,
        periods: &[(String, u64)],
    ) -> Result<(), StaleTable> {
        let h = &self.header;
        if h.model != model {
            return Err(StaleTable::ModelMismatch {
                expected: model.to_owned(),
                found: h.model.clone(),
            });
        }
        if u64::from(h.n_states) != n_states as u64 {
            return Err(StaleTable::StatesMismatch {
                expected: n_states,
                found: h.n_states,
            });
        }
        if u64::from(h.n_inputs) != n_inputs as u64 {
            return Err(StaleTable::InputsMismatch {
                expected: n_inputs,
                found: h.n_inputs,
            });
        }
        if let Some((field, period_ns)) = periods.iter().find(|(_, p)| self.period(*p).is_none()) {
            return Err(StaleTable::MissingPeriod {
                field: field.clone(),
                period_ns: *period_ns,
                found: self.periods.iter().map(|p| p.period_ns).collect(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{MS, sample};

    #[test]
    fn expect_accepts_the_matching_config_in_any_period_order() {
        let table = sample();
        let hash = table.header.design_hash.clone();
        table
            .expect(4, 2, &[50 * MS, 100 * MS], "xy-table", &hash)
            .unwrap();
        table
            .expect(4, 2, &[100 * MS, 50 * MS], "xy-table", &hash)
            .unwrap();
    }

    #[test]
    fn expect_refuses_a_stale_table() {
        let table = sample();
        let hash = table.header.design_hash.clone();
        let periods = [50 * MS, 100 * MS];

        let err = table.expect(6, 2, &periods, "xy-table", &hash).unwrap_err();
        assert!(
            matches!(
                err,
                StaleTable::StatesMismatch {
                    expected: 6,
                    found: 4
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("stale"), "{err}");

        let err = table.expect(4, 3, &periods, "xy-table", &hash).unwrap_err();
        assert!(
            matches!(
                err,
                StaleTable::InputsMismatch {
                    expected: 3,
                    found: 2
                }
            ),
            "{err:?}"
        );

        let err = table
            .expect(4, 2, &[50 * MS], "xy-table", &hash)
            .unwrap_err();
        assert!(
            matches!(&err, StaleTable::PeriodsMismatch { expected, found }
                if expected == &[50 * MS] && found == &periods),
            "{err:?}"
        );
        let message = err.to_string();
        assert!(message.contains("[50 ms, 100 ms]"), "{message}");

        let err = table
            .expect(4, 2, &[50 * MS, 100 * MS, 200 * MS], "xy-table", &hash)
            .unwrap_err();
        assert!(matches!(err, StaleTable::PeriodsMismatch { .. }), "{err:?}");

        let err = table.expect(4, 2, &periods, "ibm7535", &hash).unwrap_err();
        assert!(
            matches!(&err, StaleTable::ModelMismatch { expected, found }
                if expected == "ibm7535" && found == "xy-table"),
            "{err:?}"
        );

        let other = blake3::hash(b"another design").to_hex().to_string();
        let err = table
            .expect(4, 2, &periods, "xy-table", &other)
            .unwrap_err();
        assert!(
            matches!(&err, StaleTable::DesignMismatch { expected, found }
                if expected == &other && found == &hash),
            "{err:?}"
        );
        assert!(err.to_string().contains(&other), "{err}");
    }

    #[test]
    fn expect_runnable_refuses_another_model_sizes_or_a_missing_period() {
        let table = sample();
        let run = |p: u64| vec![("controller.period".to_string(), p)];
        table
            .expect_runnable(4, 2, "xy-table", &run(50 * MS))
            .unwrap();
        let err = table
            .expect_runnable(4, 2, "xy-table", &run(70 * MS))
            .unwrap_err();
        let message = err.to_string();
        assert!(
            matches!(err, StaleTable::MissingPeriod { period_ns, .. } if period_ns == 70 * MS),
            "{err:?}"
        );
        for needle in ["no period of 70 ms", "controller.period", "[50 ms, 100 ms]"] {
            assert!(message.contains(needle), "{needle:?} not in {message}");
        }
        let swap = vec![
            ("controller.period".to_string(), 50 * MS),
            ("controller.swap[0].period".to_string(), 20 * MS),
        ];
        let message = table
            .expect_runnable(4, 2, "xy-table", &swap)
            .unwrap_err()
            .to_string();
        assert!(message.contains("controller.swap[0].period"), "{message}");
        let err = table
            .expect_runnable(4, 1, "xy-table", &run(50 * MS))
            .unwrap_err();
        assert!(
            matches!(
                err,
                StaleTable::InputsMismatch {
                    expected: 1,
                    found: 2
                }
            ),
            "{err:?}"
        );
        let err = table
            .expect_runnable(6, 2, "xy-table", &run(50 * MS))
            .unwrap_err();
        assert!(err.to_string().contains("6"), "{err}");
        let err = table
            .expect_runnable(4, 2, "ibm7535", &run(50 * MS))
            .unwrap_err();
        assert!(
            err.to_string()
                .contains("designed for model \"xy-table\", the config asks for \"ibm7535\""),
            "{err}"
        );
    }
}
