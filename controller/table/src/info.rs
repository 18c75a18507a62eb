//! The summary of a table `controller table info` prints (as JSON, or as text).

use crate::codec::FORMAT_VERSION;
use crate::show::show_period;
use crate::types::GainTable;
use serde::Serialize;
use std::fmt;

/// One period in [`TableInfo`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeriodInfo {
    pub period_s: f64,
    pub horizon: u32,
    pub has_estimator: bool,
    /// Largest |entry| of the gains `K_k` and of the hold gain.
    pub max_abs_gain: f64,
    /// The input delay the period was designed for, in seconds.
    pub input_delay_s: f64,
    /// Largest |entry| of the previous input's gains `K_u_k` and of the hold gain's (0 without
    /// input delay).
    pub max_abs_gain_u: f64,
    /// Every interval is `period_s` (false: sampled unequally, `intervals_ns` in the table).
    pub uniform: bool,
    /// The shortest sampling interval, s (`period_s` when uniform).
    pub shortest_interval_s: f64,
}

/// What `controller table info FILE` prints (as JSON, or as text through `Display`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableInfo {
    pub format_version: u32,
    pub model: String,
    pub design_hash: String,
    pub n_states: u32,
    pub n_inputs: u32,
    pub n_outputs: u32,
    pub t_final_s: f64,
    pub periods: Vec<PeriodInfo>,
    pub created_by: String,
}

/// A summary of a table: its header and, per period, the horizon, whether it has an estimator
/// and the largest gain.
pub fn info(table: &GainTable) -> TableInfo {
    let h = &table.header;
    TableInfo {
        format_version: FORMAT_VERSION,
        model: h.model.clone(),
        design_hash: h.design_hash.clone(),
        n_states: h.n_states,
        n_inputs: h.n_inputs,
        n_outputs: h.n_outputs,
        t_final_s: h.t_final_ns as f64 / 1e9,
        periods: table
            .periods
            .iter()
            .map(|p| PeriodInfo {
                period_s: p.period_s(),
                horizon: p.horizon,
                has_estimator: p.estimator.is_some(),
                max_abs_gain: p
                    .gain
                    .iter()
                    .chain(&p.hold_gain)
                    .fold(0.0_f64, |acc, v| acc.max(v.abs())),
                input_delay_s: p.input_delay_s(),
                max_abs_gain_u: p
                    .gain_u
                    .iter()
                    .chain(&p.hold_gain_u)
                    .fold(0.0_f64, |acc, v| acc.max(v.abs())),
                uniform: p.is_uniform(),
                shortest_interval_s: p.shortest_interval_ns() as f64 / 1e9,
            })
            .collect(),
        created_by: h.created_by.clone(),
    }
}

impl fmt::Display for TableInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "gain table, format version {}", self.format_version)?;
        writeln!(f, "  model:       {}", self.model)?;
        writeln!(f, "  design hash: {}", self.design_hash)?;
        writeln!(
            f,
            "  sizes:       n = {} states, m = {} inputs, p = {} outputs",
            self.n_states, self.n_inputs, self.n_outputs
        )?;
        writeln!(f, "  final time:  {} s", self.t_final_s)?;
        writeln!(f, "  created by:  {}", self.created_by)?;
        write!(f, "  periods:")?;
        for p in &self.periods {
            write!(
                f,
                "\n    {}: N = {}, estimator: {}, max |K| = {:.6e}, input delay {} us, max |K_u| = {:.6e}",
                show_period((p.period_s * 1e9).round() as u64),
                p.horizon,
                if p.has_estimator { "yes" } else { "no" },
                p.max_abs_gain,
                p.input_delay_s * 1e6,
                p.max_abs_gain_u
            )?;
            if !p.uniform {
                write!(
                    f,
                    ", sampled unequally (shortest interval {}, {} after the final time)",
                    show_period((p.shortest_interval_s * 1e9).round() as u64),
                    show_period((p.period_s * 1e9).round() as u64)
                )?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::sample;

    #[test]
    fn info_reports_the_right_numbers() {
        let mut table = sample();
        table.periods[0].gain[17] = -7.5;
        table.periods[1].hold_gain[3] = 9.25;
        table.periods[1].hold_gain_u[2] = -3.5;
        let u_max_0 = table.periods[0]
            .gain_u
            .iter()
            .chain(&table.periods[0].hold_gain_u)
            .fold(0.0_f64, |a, v| a.max(v.abs()));
        let info = info(&table);
        assert_eq!(info.format_version, 4);
        assert_eq!(info.model, "xy-table");
        assert_eq!(info.design_hash, table.header.design_hash);
        assert_eq!((info.n_states, info.n_inputs, info.n_outputs), (4, 2, 2));
        assert_eq!(info.t_final_s, 1.0);
        assert_eq!(info.created_by, "controller test");
        assert_eq!(
            info.periods,
            vec![
                PeriodInfo {
                    period_s: 0.05,
                    horizon: 20,
                    has_estimator: true,
                    max_abs_gain: 7.5,
                    input_delay_s: 0.005,
                    max_abs_gain_u: u_max_0,
                    uniform: true,
                    shortest_interval_s: 0.05,
                },
                PeriodInfo {
                    period_s: 0.1,
                    horizon: 10,
                    has_estimator: false,
                    max_abs_gain: 9.25,
                    input_delay_s: 0.01,
                    max_abs_gain_u: 3.5,
                    uniform: true,
                    shortest_interval_s: 0.1,
                },
            ]
        );

        let text = info.to_string();
        assert!(text.contains("xy-table"), "{text}");
        assert!(
            text.contains("n = 4 states, m = 2 inputs, p = 2 outputs"),
            "{text}"
        );
        assert!(text.contains("50 ms: N = 20, estimator: yes"), "{text}");
        assert!(text.contains("100 ms: N = 10, estimator: no"), "{text}");
        assert!(text.contains("input delay 10000 us"), "{text}");

        let json = serde_json::to_value(&info).unwrap();
        assert_eq!(json["periods"][1]["horizon"], 10);
        assert_eq!(json["t_final_s"], 1.0);
        assert_eq!(json["format_version"], 4);
        assert_eq!(json["periods"][0]["input_delay_s"], 0.005);

        let uneven = super::info(&crate::testing::unequally_sampled());
        assert_eq!(
            (uneven.periods[1].uniform, uneven.periods[1].horizon),
            (false, 18)
        );
        assert_eq!(uneven.periods[1].shortest_interval_s, 0.02);
        let text = uneven.to_string();
        assert!(
            text.contains(
                "sampled unequally (shortest interval 20 ms, 100 ms after the final time)"
            ),
            "{text}"
        );
    }
}
