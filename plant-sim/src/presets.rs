//! Model presets, by name in configs and on the command line, and dispatch to their types.

use crate::arm::{ArmParams, TwoLinkArm};
use crate::xy_table::{XyParams, XyTable};
use serde::Deserialize;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Preset {
    /// The IBM 7535 B 04 two-link arm, horizontal plane, no friction (thesis (A6)).
    #[serde(rename = "ibm7535")]
    Ibm7535,
    /// The IBM 7535 with the (A6) Coulomb and viscous friction.
    #[serde(rename = "ibm7535-friction")]
    Ibm7535Friction,
    /// A two-link arm in a vertical plane that can hold itself against gravity.
    #[serde(rename = "arm-vertical")]
    ArmVertical,
    /// The X-Y cartesian robot of the tracker chapter (29a).
    #[serde(rename = "xy-table")]
    XyTable,
}

/// A preset's model, as a value of its concrete type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnyModel {
    Arm(TwoLinkArm),
    XyTable(XyTable),
}

impl Preset {
    pub const ALL: &'static [Preset] = &[
        Preset::Ibm7535,
        Preset::Ibm7535Friction,
        Preset::ArmVertical,
        Preset::XyTable,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Ibm7535 => "ibm7535",
            Preset::Ibm7535Friction => "ibm7535-friction",
            Preset::ArmVertical => "arm-vertical",
            Preset::XyTable => "xy-table",
        }
    }

    pub fn model(self) -> AnyModel {
        match self {
            Preset::Ibm7535 => AnyModel::Arm(TwoLinkArm::new(ArmParams::IBM7535)),
            Preset::Ibm7535Friction => AnyModel::Arm(TwoLinkArm::new(ArmParams::IBM7535_FRICTION)),
            Preset::ArmVertical => AnyModel::Arm(TwoLinkArm::new(ArmParams::ARM_VERTICAL)),
            Preset::XyTable => AnyModel::XyTable(XyTable::new(XyParams::TABLE)),
        }
    }

    /// Number of states of the preset's model.
    pub fn n_states(self) -> usize {
        4
    }

    /// Number of inputs of the preset's model.
    pub fn n_inputs(self) -> usize {
        2
    }

    /// Number of measured outputs of the preset's model.
    pub fn n_outputs(self) -> usize {
        4
    }

    /// Actuator bounds of the physical device, `|u_i| <= b_i`.
    pub fn input_bounds(self) -> Vec<f64> {
        match self.model() {
            AnyModel::Arm(a) => a.params.tau_max_nm.to_vec(),
            AnyModel::XyTable(t) => t.params.i_max_a.to_vec(),
        }
    }
}

/// Run `$body` with `$m` bound to the preset's model as its concrete type (monomorphised per
/// model type).
#[macro_export]
macro_rules! with_model {
    ($preset:expr, |$m:ident| $body:expr) => {
        match $preset.model() {
            $crate::presets::AnyModel::Arm($m) => $body,
            $crate::presets::AnyModel::XyTable($m) => $body,
        }
    };
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Preset::ALL
            .iter()
            .copied()
            .find(|p| p.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = Preset::ALL.iter().map(|p| p.name()).collect();
                format!("unknown model preset {s:?} (known: {})", names.join(", "))
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Model;

    #[test]
    fn sizes_and_bounds_match_the_models() {
        for &p in Preset::ALL {
            assert_eq!(p.name().parse::<Preset>().unwrap(), p);
            let bounds = with_model!(p, |m| m.input_bounds().iter().copied().collect::<Vec<_>>());
            assert_eq!(bounds, p.input_bounds());
            assert_eq!(bounds.len(), p.n_inputs());
        }
        assert_eq!(Preset::Ibm7535.input_bounds(), vec![25.0, 9.0]);
        assert!("puma".parse::<Preset>().unwrap_err().contains("xy-table"));
    }
}
