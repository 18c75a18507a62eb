//! The catalog of plants a config can name: the model [`Preset`]s (names in configs and on the
//! command line) with what each has (states, inputs, the kinds of its outputs, its actuator
//! bounds), and the choice of outputs ([`OutputsName`]). Names and sizes only: the models are
//! built from a validated config by [`crate::presets::build`].

use crate::arm::ArmParams;
use crate::linear_motor::MotorParams;
use crate::model::OutputKind;
use crate::xy_table::XyParams;
use serde::Deserialize;

/// A model preset, by its name in configs and on the command line.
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

/// What the plant's outputs are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OutputsName {
    /// What the device's sensors measure (the arms and the X-Y table: encoders and tachos, which
    /// is the full state; the linear motor: encoder and force sensor).
    #[default]
    Sensors,
    /// The whole state, for laws that need it until an estimator is in the loop.
    FullState,
    /// The arms: the joint encoders only, no tachos (LQG chapter (37)).
    Angles,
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
