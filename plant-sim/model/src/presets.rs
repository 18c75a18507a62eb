//! Model presets, by name in configs and on the command line, and the dispatch from a validated
//! plant config to the concrete model type (with its options: outputs, contact, backlash).

use crate::arm::{ArmAngles, ArmParams, TwoLinkArm};
use crate::backlash::Backlash;
use crate::config::{OutputsName, PlantConfig};
use crate::linear_motor::{LinearMotor, LinearMotorFullState, MotorParams};
use crate::model::OutputKind;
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
    /// The NASA report's linear motor with a compliant end effector and a barrier (52)-(53).
    #[serde(rename = "linear-motor")]
    LinearMotor,
}

/// A plant's model as a value of its concrete type. Backlash adds two states (4 + 2 = 6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnyModel {
    Arm(TwoLinkArm),
    ArmAngles(ArmAngles),
    XyTable(XyTable),
    LinearMotor(LinearMotor),
    LinearMotorFullState(LinearMotorFullState),
    ArmBacklash(Backlash<TwoLinkArm, 4, 2, 6>),
    ArmAnglesBacklash(Backlash<ArmAngles, 4, 2, 6>),
    XyTableBacklash(Backlash<XyTable, 4, 2, 6>),
    LinearMotorBacklash(Backlash<LinearMotor, 4, 1, 6>),
    LinearMotorFullStateBacklash(Backlash<LinearMotorFullState, 4, 1, 6>),
}

impl Preset {
    pub const ALL: &'static [Preset] = &[
        Preset::Ibm7535,
        Preset::Ibm7535Friction,
        Preset::ArmVertical,
        Preset::XyTable,
        Preset::LinearMotor,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Ibm7535 => "ibm7535",
            Preset::Ibm7535Friction => "ibm7535-friction",
            Preset::ArmVertical => "arm-vertical",
            Preset::XyTable => "xy-table",
            Preset::LinearMotor => "linear-motor",
        }
    }

    /// Number of states of the preset's model (without the states options add).
    pub fn n_states(self) -> usize {
        4
    }

    /// Number of inputs of the preset's model.
    pub fn n_inputs(self) -> usize {
        match self {
            Preset::LinearMotor => 1,
            _ => 2,
        }
    }

    /// Whether the preset is one of the two-link arms.
    pub fn is_arm(self) -> bool {
        matches!(
            self,
            Preset::Ibm7535 | Preset::Ibm7535Friction | Preset::ArmVertical
        )
    }

    /// Number of actuated joints or axes.
    pub fn actuated_dofs(self) -> usize {
        self.n_inputs()
    }

    /// What the outputs measure.
    pub fn output_kinds(self, outputs: OutputsName) -> Vec<OutputKind> {
        use OutputKind::*;
        match (self, outputs) {
            (Preset::LinearMotor, OutputsName::Sensors) => vec![Length, Force],
            (_, OutputsName::Angles) => vec![Angle, Angle],
            (Preset::LinearMotor | Preset::XyTable, _) => vec![Length, Length, Speed, Speed],
            _ => vec![Angle, Angle, AngularRate, AngularRate],
        }
    }

    /// Number of measured outputs.
    pub fn n_outputs(self, outputs: OutputsName) -> usize {
        self.output_kinds(outputs).len()
    }

    /// Actuator bounds of the physical device, `|u_i| <= b_i`.
    pub fn input_bounds(self) -> Vec<f64> {
        match self {
            Preset::Ibm7535 => ArmParams::IBM7535.tau_max_nm.to_vec(),
            Preset::Ibm7535Friction => ArmParams::IBM7535_FRICTION.tau_max_nm.to_vec(),
            Preset::ArmVertical => ArmParams::ARM_VERTICAL.tau_max_nm.to_vec(),
            Preset::XyTable => XyParams::TABLE.i_max_a.to_vec(),
            Preset::LinearMotor => vec![MotorParams::BENCH.v_max],
        }
    }

    /// The preset's model with default options.
    pub fn model(self) -> AnyModel {
        build(&PlantConfig::preset_defaults(
            self,
            vec![0.0; self.n_states()],
        ))
    }
}

/// The model a validated plant config describes.
pub fn build(cfg: &PlantConfig) -> AnyModel {
    let arm = |p| TwoLinkArm::new(p);
    let motor = LinearMotor::new(MotorParams {
        contact: cfg.contact.unwrap_or(MotorParams::BENCH.contact),
        ..MotorParams::BENCH
    });
    let arm_params = match cfg.preset {
        Preset::Ibm7535Friction => ArmParams::IBM7535_FRICTION,
        Preset::ArmVertical => ArmParams::ARM_VERTICAL,
        _ => ArmParams::IBM7535,
    };
    // ("angles" on a model without joint angles is refused by the config; it measures x1 here.)
    let plain = match (cfg.preset, cfg.outputs) {
        (Preset::Ibm7535 | Preset::Ibm7535Friction | Preset::ArmVertical, OutputsName::Angles) => {
            AnyModel::ArmAngles(ArmAngles(arm(arm_params)))
        }
        (Preset::Ibm7535 | Preset::Ibm7535Friction | Preset::ArmVertical, _) => {
            AnyModel::Arm(arm(arm_params))
        }
        (Preset::XyTable, _) => AnyModel::XyTable(XyTable::new(XyParams::TABLE)),
        (Preset::LinearMotor, OutputsName::Sensors | OutputsName::Angles) => {
            AnyModel::LinearMotor(motor)
        }
        (Preset::LinearMotor, OutputsName::FullState) => {
            AnyModel::LinearMotorFullState(LinearMotorFullState(motor))
        }
    };
    let Some(b) = cfg.backlash else { return plain };
    match plain {
        AnyModel::Arm(m) => AnyModel::ArmBacklash(Backlash::new(m, b)),
        AnyModel::ArmAngles(m) => AnyModel::ArmAnglesBacklash(Backlash::new(m, b)),
        AnyModel::XyTable(m) => AnyModel::XyTableBacklash(Backlash::new(m, b)),
        AnyModel::LinearMotor(m) => AnyModel::LinearMotorBacklash(Backlash::new(m, b)),
        AnyModel::LinearMotorFullState(m) => {
            AnyModel::LinearMotorFullStateBacklash(Backlash::new(m, b))
        }
        other => other,
    }
}

/// A stable identifier of a plant's model and its parameters (options included): blake3 of the
/// model value's full description, as hex. Trajectory files and gain tables carry it, so a file
/// made for other parameters is refused.
pub fn model_hash(cfg: &PlantConfig) -> String {
    blake3::hash(format!("{:?}", build(cfg)).as_bytes())
        .to_hex()
        .to_string()
}

/// A stable hash of the nominal dynamics only (what a planned trajectory depends on): the
/// preset's parameters and its contact model, without the outputs, the sensors, the noise and
/// the backlash of the plant that will run it. Trajectory files carry it.
pub fn dynamics_hash(cfg: &PlantConfig) -> String {
    let nominal = PlantConfig {
        outputs: crate::config::OutputsName::FullState,
        backlash: None,
        noise: None,
        sensors: crate::config::SensorConfig::default(),
        ..cfg.clone()
    };
    model_hash(&nominal)
}

/// Run `$body` with `$m` bound to the model as its concrete type (monomorphised per type).
#[macro_export]
macro_rules! with_model {
    ($model:expr, |$m:ident| $body:expr) => {
        match $model {
            $crate::presets::AnyModel::Arm($m) => $body,
            $crate::presets::AnyModel::ArmAngles($m) => $body,
            $crate::presets::AnyModel::ArmAnglesBacklash($m) => $body,
            $crate::presets::AnyModel::XyTable($m) => $body,
            $crate::presets::AnyModel::LinearMotor($m) => $body,
            $crate::presets::AnyModel::LinearMotorFullState($m) => $body,
            $crate::presets::AnyModel::ArmBacklash($m) => $body,
            $crate::presets::AnyModel::XyTableBacklash($m) => $body,
            $crate::presets::AnyModel::LinearMotorBacklash($m) => $body,
            $crate::presets::AnyModel::LinearMotorFullStateBacklash($m) => $body,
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
    fn sizes_kinds_and_bounds_match_the_models() {
        for &p in Preset::ALL {
            assert_eq!(p.name().parse::<Preset>().unwrap(), p);
            for outputs in [
                OutputsName::Sensors,
                OutputsName::FullState,
                OutputsName::Angles,
            ] {
                if outputs == OutputsName::Angles && !p.is_arm() {
                    continue;
                }
                let mut cfg = PlantConfig::preset_defaults(p, vec![0.0; 4]);
                cfg.outputs = outputs;
                let (bounds, kinds) = with_model!(build(&cfg), |m| (
                    m.input_bounds().iter().copied().collect::<Vec<_>>(),
                    m.output_kinds().to_vec()
                ));
                assert_eq!(bounds, p.input_bounds());
                assert_eq!(bounds.len(), p.n_inputs());
                assert_eq!(kinds, p.output_kinds(outputs), "{p:?} {outputs:?}");
            }
        }
        assert_eq!(Preset::Ibm7535.input_bounds(), vec![25.0, 9.0]);
        assert!(
            "puma"
                .parse::<Preset>()
                .unwrap_err()
                .contains("linear-motor")
        );
    }
}
