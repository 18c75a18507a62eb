//! The outer force loop of a soft-contact force design, built for one period's schedule: the
//! design's parameters ([`design::softcontact::force_loop`]) for the schedule's compensator,
//! checked by the runtime's [`ForceLoop::new`].

use design::error::DesignError;
use design::softcontact::{Compensator, SoftContactSpec};
use nalgebra::{Matrix1x4, Matrix4, Matrix4x2, SMatrix, SVector, Vector4};
use plant_model::config::PlantConfig;
use runtime::force::{ForceLoop, ForceLoopError};
use runtime::schedule::Schedule;

/// Why a schedule's force loop was not built.
#[derive(Debug, thiserror::Error)]
pub enum ForceLoopSetupError {
    #[error(transparent)]
    Design(#[from] DesignError),
    #[error(transparent)]
    Loop(#[from] ForceLoopError),
}

/// The compensator of a schedule of the linear motor (its hold gain and last predictor entry).
pub fn schedule_compensator<const NX: usize, const NU: usize>(
    schedule: &Schedule<NX, NU>,
) -> Option<Compensator> {
    if NX != 4 || NU != 1 {
        return None;
    }
    let est = schedule.estimator()?;
    let e = est.entry(u64::MAX);
    let hc = e.h * e.c;
    Some(Compensator {
        phi: Matrix4::from_fn(|i, j| e.a[(i, j)] + hc[(i, j)]),
        gamma: Vector4::from_fn(|i, _| e.gamma[(i, 0)]),
        gain: Matrix1x4::from_fn(|_, j| schedule.entry(u64::MAX).gain[(0, j)]),
        h: Matrix4x2::from_fn(|i, j| e.h[(i, j)]),
        c: SMatrix::<f64, 2, 4>::from_fn(|i, j| e.c[(i, j)]),
        t_s: schedule.period_ns() as f64 * 1e-9,
    })
}

/// The force loop of a schedule of a force design (`None` for the position-only design).
pub fn force_loop<const NX: usize, const NU: usize>(
    plant: &PlantConfig,
    sc: &SoftContactSpec,
    schedule: &Schedule<NX, NU>,
) -> Result<Option<ForceLoop<NX>>, ForceLoopSetupError> {
    if sc.force_loop.is_none() {
        return Ok(None);
    }
    let comp = schedule_compensator(schedule).ok_or_else(|| {
        DesignError::Unsupported(format!(
            "the soft-contact force loop is for the linear motor's table with its predictor (4 states, 1 input), not {NX} states and {NU} inputs"
        ))
    })?;
    let Some(p) = design::softcontact::force_loop(plant, sc, &comp)? else {
        return Ok(None);
    };
    let pad = |v: [f64; 4]| SVector::<f64, NX>::from_fn(|i, _| if i < 4 { v[i] } else { 0.0 });
    Ok(Some(ForceLoop::new(
        p.output_index,
        pad(p.sensor_row),
        p.threshold_n,
        p.preload_n,
        p.gain_m_per_ns,
        p.max_correction_m,
        p.period_s,
        pad(p.shift),
    )?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use design::softcontact::{design_period, force_gain_m_per_ns};
    use design::trajectory::common_final_time_ns;

    fn shipped(name: &str) -> crate::config::PairConfig {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs")
            .join(name);
        crate::config::load_pair(&path).unwrap()
    }

    fn design(name: &str) -> (crate::config::PairConfig, design::softcontact::PeriodDesign) {
        let cfg = shipped(name);
        let spec = cfg.design.clone().unwrap();
        let sc = spec.soft_contact.clone().unwrap();
        let t_final = common_final_time_ns(sc.duration_s, &spec.periods_ns).unwrap();
        let pd = design_period(
            &cfg.plant,
            &sc,
            spec.tracker.r[0],
            spec.periods_ns[0],
            t_final,
        )
        .unwrap();
        (cfg, pd)
    }

    #[test]
    fn the_launch_force_loop_has_the_design_gain() {
        let cfg = shipped("linear-motor-soft-force.toml");
        let spec = cfg.design.clone().unwrap();
        let table = design::design(&cfg.plant, &spec, |_, _| {}).unwrap();
        let s = Schedule::<4, 1>::from_table(&table, "linear-motor", 2_000_000).unwrap();
        let sc = spec.soft_contact.clone().unwrap();
        let fl = force_loop(&cfg.plant, &sc, &s).unwrap().unwrap();
        let (_, pd) = design("linear-motor-soft-force.toml");
        let g = force_gain_m_per_ns(pd.stiffness_npm, 0.2);
        assert!((fl.gain_m_per_ns() - g).abs() < 1e-9 * g);
        assert_eq!(fl.preload_n(), 2.0);
        // None for the position-only design.
        let cfg = shipped("linear-motor-soft-position.toml");
        let spec = cfg.design.clone().unwrap();
        let table = design::design(&cfg.plant, &spec, |_, _| {}).unwrap();
        let s = Schedule::<4, 1>::from_table(&table, "linear-motor", 2_000_000).unwrap();
        assert!(
            force_loop(&cfg.plant, spec.soft_contact.as_ref().unwrap(), &s)
                .unwrap()
                .is_none()
        );
    }
}
