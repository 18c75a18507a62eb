//! The minimum-jerk rest-to-rest reference (the X-Y robot's point-to-point motions) and the
//! shortest duration of one within speed and acceleration limits.

use crate::trajectory::{Trajectory, TrajectoryMeta};

/// Peak speed of the minimum-jerk quintic over a distance `d` in a time `T`: `15/8 d/T`
/// (at `t = T/2`).
pub const QUINTIC_PEAK_SPEED: f64 = 1.875;

/// Peak acceleration of the minimum-jerk quintic over a distance `d` in a time `T`:
/// `10/sqrt(3) d/T^2` (at `t/T = 1/2 -+ sqrt(3)/6`).
pub const QUINTIC_PEAK_ACCELERATION: f64 = 5.773_502_691_896_258;

/// The minimum-jerk rest-to-rest reference from `start` to `end` (positions, `np` entries) in
/// `duration_s` (s), sampled every `dt_s` (s) from 0 with the last sample exactly at
/// `duration_s` (a shorter last interval when the duration is not a multiple of the step).
///
/// Each axis follows `p(t) = p0 + (p1 - p0) (10 tau^3 - 15 tau^4 + 6 tau^5)`, `tau = t/T`;
/// the state is `[positions, velocities]` (`2 np` entries), exactly `start` and `end` at rest at
/// the ends. Inputs are zeros (`np` of them, one per axis, as for the X-Y robot and the arms).
/// The meta is empty (no model, no hash, unbounded inputs): set it before writing the file.
///
/// # Panics
///
/// If `start` is empty or not as long as `end`, a position is not finite, `duration_s` or `dt_s`
/// is not positive and finite, or the sampling would need more than 10^8 samples.
pub fn quintic_point_to_point(
    start: &[f64],
    end: &[f64],
    duration_s: f64,
    dt_s: f64,
) -> Trajectory {
    assert!(
        !start.is_empty() && start.len() == end.len(),
        "quintic_point_to_point: start has {} positions, end {}",
        start.len(),
        end.len()
    );
    assert!(
        start.iter().chain(end).all(|p| p.is_finite()),
        "quintic_point_to_point: a position is not finite"
    );
    assert!(
        duration_s.is_finite() && duration_s > 0.0,
        "quintic_point_to_point: the duration must be positive and finite, got {duration_s}"
    );
    assert!(
        dt_s.is_finite() && dt_s > 0.0,
        "quintic_point_to_point: the step must be positive and finite, got {dt_s}"
    );
    let steps_f = (duration_s / dt_s - 1e-9).ceil().max(1.0);
    assert!(
        steps_f <= 1e8,
        "quintic_point_to_point: {duration_s} s in steps of {dt_s} s is too many samples"
    );
    let steps = steps_f as usize;
    let np = start.len();
    let t_s: Vec<f64> = (0..=steps)
        .map(|k| {
            if k == steps {
                duration_s
            } else {
                k as f64 * dt_s
            }
        })
        .collect();
    let x = t_s
        .iter()
        .map(|&t| {
            let tau = t / duration_s;
            let s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
            let ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / duration_s;
            let mut row = Vec::with_capacity(2 * np);
            row.extend(
                start
                    .iter()
                    .zip(end)
                    .map(|(p0, p1)| p0 * (1.0 - s) + p1 * s),
            );
            row.extend(start.iter().zip(end).map(|(p0, p1)| (p1 - p0) * ds));
            row
        })
        .collect();
    Trajectory {
        u: vec![vec![0.0; np]; t_s.len()],
        t_s,
        x,
        meta: TrajectoryMeta {
            model: String::new(),
            model_hash: String::new(),
            bounds: vec![f64::INFINITY; np],
        },
    }
}

/// The shortest duration (s) of a minimum-jerk quintic over `distance_m` (its absolute value)
/// whose peak speed `15/8 d/T` stays within `v_max_mps` and whose peak acceleration
/// `10/sqrt(3) d/T^2` stays within `a_max_mps2` (the same in rad, rad/s, rad/s^2 for a joint).
/// An infinite limit does not constrain.
///
/// # Panics
///
/// If the distance is not finite or a limit is not positive.
pub fn quintic_min_duration_s(distance_m: f64, v_max_mps: f64, a_max_mps2: f64) -> f64 {
    assert!(
        distance_m.is_finite(),
        "quintic_min_duration_s: the distance is not finite ({distance_m})"
    );
    assert!(
        v_max_mps > 0.0 && a_max_mps2 > 0.0,
        "quintic_min_duration_s: the limits must be positive (v {v_max_mps}, a {a_max_mps2})"
    );
    let d = distance_m.abs();
    let t_speed_s = QUINTIC_PEAK_SPEED * d / v_max_mps;
    let t_accel_s = (QUINTIC_PEAK_ACCELERATION * d / a_max_mps2).sqrt();
    t_speed_s.max(t_accel_s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::tests::quintic;

    /// Peak |velocity state| and peak |central-difference acceleration| of axis `i`.
    fn sampled_peaks(tr: &Trajectory, i: usize) -> (f64, f64) {
        let np = tr.n_states() / 2;
        let v_peak = tr.x.iter().map(|r| r[np + i].abs()).fold(0.0, f64::max);
        let a_peak = (1..tr.t_s.len() - 1)
            .map(|k| {
                ((tr.x[k + 1][np + i] - tr.x[k - 1][np + i]) / (tr.t_s[k + 1] - tr.t_s[k - 1]))
                    .abs()
            })
            .fold(0.0, f64::max);
        (v_peak, a_peak)
    }

    #[test]
    fn quintic_boundary_conditions() {
        let start = [0.1, -0.2];
        let end = [0.7, 0.3];
        let tr = quintic_point_to_point(&start, &end, 1.125, 0.01);
        assert_eq!(tr.n_states(), 4);
        assert_eq!(tr.n_inputs(), 2);
        assert_eq!(tr.x[0], vec![0.1, -0.2, 0.0, 0.0]);
        assert_eq!(tr.x.last().unwrap(), &vec![0.7, 0.3, 0.0, 0.0]);
        assert!(tr.u.iter().all(|u| u == &vec![0.0, 0.0]));
        assert_eq!(tr.x.len(), tr.t_s.len());
        assert_eq!(tr.u.len(), tr.t_s.len());
    }

    #[test]
    fn quintic_samples_every_step_including_both_ends() {
        let tr = quintic_point_to_point(&[0.0], &[0.6], 0.6, 0.01);
        assert_eq!(tr.t_s.len(), 61);
        assert_eq!(tr.t_s[0], 0.0);
        assert_eq!(*tr.t_s.last().unwrap(), 0.6);
        assert_eq!(tr.duration_s(), 0.6);
        for w in tr.t_s.windows(2) {
            assert!((w[1] - w[0] - 0.01).abs() < 1e-12, "{w:?}");
        }
        // Not a multiple of the step: a shorter last interval, last sample still at T.
        let tr = quintic_point_to_point(&[0.0], &[0.6], 0.605, 0.01);
        assert_eq!(tr.t_s.len(), 62);
        assert_eq!(*tr.t_s.last().unwrap(), 0.605);
        assert!((tr.t_s[60] - 0.6).abs() < 1e-12);
        assert!(tr.t_s.windows(2).all(|w| w[1] > w[0]));
    }

    #[test]
    fn quintic_peak_constants_match_sampling() {
        assert!((QUINTIC_PEAK_ACCELERATION - 10.0 / 3f64.sqrt()).abs() < 1e-15);
        let (d, t) = (0.6, 1.2);
        let tr = quintic_point_to_point(&[0.0, 0.0], &[d, -d], t, 1e-4);
        for i in 0..2 {
            let (v_peak, a_peak) = sampled_peaks(&tr, i);
            let v_want = QUINTIC_PEAK_SPEED * d / t;
            let a_want = QUINTIC_PEAK_ACCELERATION * d / (t * t);
            assert!(
                (v_peak - v_want).abs() < 1e-9 * v_want,
                "{v_peak} vs {v_want}"
            );
            assert!(
                (a_peak - a_want).abs() < 1e-5 * a_want,
                "{a_peak} vs {a_want}"
            );
        }
    }

    #[test]
    fn quintic_min_duration_respects_both_limits() {
        // The thesis' X-Y robot: a 0.6 m motion with link speeds about 1 m/s.
        let d = 0.6;
        let t = quintic_min_duration_s(d, 1.0, 5.0);
        assert!((t - 1.125).abs() < 1e-12, "{t}");
        // Speed-limited, acceleration-limited, and a negative distance.
        for (dist, v_max, a_max) in [(0.6, 1.0, 5.0), (0.6, 10.0, 2.0), (-0.3, 0.5, 1.0)] {
            let t = quintic_min_duration_s(dist, v_max, a_max);
            let tr = quintic_point_to_point(&[0.0], &[dist], t, 1e-4);
            let (v_peak, a_peak) = sampled_peaks(&tr, 0);
            assert!(v_peak <= v_max * (1.0 + 1e-9), "{v_peak} > {v_max}");
            assert!(a_peak <= a_max * (1.0 + 1e-6), "{a_peak} > {a_max}");
            // Shortest: one of the limits is reached.
            let reached =
                (v_peak - v_max).abs() < 1e-6 * v_max || (a_peak - a_max).abs() < 1e-5 * a_max;
            assert!(reached, "v {v_peak}/{v_max}, a {a_peak}/{a_max}");
            // Any shorter violates one.
            let tr = quintic_point_to_point(&[0.0], &[dist], 0.98 * t, 1e-4);
            let (v_peak, a_peak) = sampled_peaks(&tr, 0);
            assert!(v_peak > v_max || a_peak > a_max);
        }
        let t = quintic_min_duration_s(0.6, f64::INFINITY, 4.0);
        assert!((t - (QUINTIC_PEAK_ACCELERATION * 0.6 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(quintic_min_duration_s(0.0, 1.0, 1.0), 0.0);
    }

    #[test]
    fn quintic_velocity_states_are_the_derivative_of_positions() {
        let tr = quintic_point_to_point(&[0.0, 0.2], &[0.6, -0.4], 1.125, 1e-4);
        let mut worst: f64 = 0.0;
        for k in 1..tr.t_s.len() - 1 {
            for i in 0..2 {
                let dp = (tr.x[k + 1][i] - tr.x[k - 1][i]) / (tr.t_s[k + 1] - tr.t_s[k - 1]);
                worst = worst.max((dp - tr.x[k][2 + i]).abs());
            }
        }
        assert!(worst < 1e-6, "{worst}");
        // The analytic quintic at the samples.
        for (k, &t) in tr.t_s.iter().enumerate().step_by(97) {
            let (p, v, _) = quintic(0.0, 0.6, 1.125, t);
            assert!((tr.x[k][0] - p).abs() < 1e-12 && (tr.x[k][2] - v).abs() < 1e-12);
        }
    }
}
