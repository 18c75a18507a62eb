//! The gain table of a design from its periods: the header (sizes, model, design hash, final
//! time, the program) over the designed periods, validated.

use crate::error::DesignError;
use crate::hash::design_hash;
use crate::spec::DesignSpec;
use gain_table::{GainTable, PeriodTable, TableHeader};
use plant_model::config::PlantConfig;

/// The gain table of a design: its header (`(n_states, n_inputs, n_outputs)`, the model, the
/// design hash, the final time) over the designed periods, validated.
pub(crate) fn assemble_table(
    plant: &PlantConfig,
    spec: &DesignSpec,
    (n_states, n_inputs, n_outputs): (u32, u32, u32),
    t_final_ns: u64,
    periods: Vec<PeriodTable>,
) -> Result<GainTable, DesignError> {
    let table = GainTable {
        header: TableHeader {
            n_states,
            n_inputs,
            n_outputs,
            model: plant.preset.name().to_string(),
            design_hash: design_hash(plant, spec)?,
            t_final_ns,
            created_by: format!("controller {}", env!("CARGO_PKG_VERSION")),
        },
        periods,
    };
    table.validate()?;
    Ok(table)
}
