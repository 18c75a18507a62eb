//! The dispatch from a validated plant config to the concrete model type (with its options:
//! outputs, contact, backlash), the model hashes, and the `with_model!` dispatch over it. The
//! presets' names and sizes are in [`crate::catalog`] ([`Preset`] is re-exported here).

use crate::arm::{ArmAngles, ArmParams, TwoLinkArm};
use crate::backlash::Backlash;
use crate::catalog::OutputsName;
pub use crate::catalog::Preset;
use crate::config::PlantConfig;
use crate::dcmotor::{DcMotor, DcMotorFullState, DcMotorReduced, JointMotor};
use crate::linear_motor::{LinearMotor, LinearMotorFullState, MotorParams};
use crate::sensors::SensorConfig;
use crate::xy_table::{XyParams, XyTable};

/// A plant's model as a value of its concrete type. Backlash adds two states (4 + 2 = 6); DC
/// motors with inductance one current per input (4 + 2 = 6), without it none.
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
    ArmDcMotor(DcMotor<TwoLinkArm, 4, 2, 6>),
    ArmAnglesDcMotor(DcMotor<ArmAngles, 4, 2, 6>),
    XyTableDcMotor(DcMotor<XyTable, 4, 2, 6>),
    ArmDcMotorReduced(DcMotorReduced<TwoLinkArm, 4, 2>),
    ArmAnglesDcMotorReduced(DcMotorReduced<ArmAngles, 4, 2>),
    XyTableDcMotorReduced(DcMotorReduced<XyTable, 4, 2>),
    ArmDcMotorFullState(DcMotorFullState<TwoLinkArm, 4, 2, 6>),
    XyTableDcMotorFullState(DcMotorFullState<XyTable, 4, 2, 6>),
}

impl Preset {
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
    if let Some(motors) = &cfg.motors {
        // Validated: one motor per input, the arms and the X-Y table only, no backlash.
        let m = [motors[0], motors[1]];
        let model = with_motors(plain, m, cfg.has_current_states());
        return match (model, cfg.outputs) {
            (AnyModel::ArmDcMotor(d), OutputsName::FullState) => {
                AnyModel::ArmDcMotorFullState(DcMotorFullState(d))
            }
            (AnyModel::XyTableDcMotor(d), OutputsName::FullState) => {
                AnyModel::XyTableDcMotorFullState(DcMotorFullState(d))
            }
            (other, _) => other,
        };
    }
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

/// The model `plain` (an arm or the X-Y table) driven by DC motors `m`, with the currents as
/// states (`full`) or algebraic.
fn with_motors(plain: AnyModel, m: [JointMotor; 2], full: bool) -> AnyModel {
    match (plain, full) {
        (AnyModel::Arm(a), true) => AnyModel::ArmDcMotor(DcMotor::new(a, m)),
        (AnyModel::ArmAngles(a), true) => AnyModel::ArmAnglesDcMotor(DcMotor::new(a, m)),
        (AnyModel::XyTable(a), true) => AnyModel::XyTableDcMotor(DcMotor::new(a, m)),
        (AnyModel::Arm(a), false) => AnyModel::ArmDcMotorReduced(DcMotorReduced::new(a, m)),
        (AnyModel::ArmAngles(a), false) => {
            AnyModel::ArmAnglesDcMotorReduced(DcMotorReduced::new(a, m))
        }
        (AnyModel::XyTable(a), false) => AnyModel::XyTableDcMotorReduced(DcMotorReduced::new(a, m)),
        (other, _) => other,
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
        outputs: OutputsName::FullState,
        backlash: None,
        noise: None,
        sensors: SensorConfig::default(),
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
            $crate::presets::AnyModel::ArmDcMotor($m) => $body,
            $crate::presets::AnyModel::ArmAnglesDcMotor($m) => $body,
            $crate::presets::AnyModel::XyTableDcMotor($m) => $body,
            $crate::presets::AnyModel::ArmDcMotorReduced($m) => $body,
            $crate::presets::AnyModel::ArmAnglesDcMotorReduced($m) => $body,
            $crate::presets::AnyModel::XyTableDcMotorReduced($m) => $body,
            $crate::presets::AnyModel::ArmDcMotorFullState($m) => $body,
            $crate::presets::AnyModel::XyTableDcMotorFullState($m) => $body,
        }
    };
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
