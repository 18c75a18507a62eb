//! Offline open-loop simulation with the adaptive integrator: how a person checks a model against
//! a published trajectory (`plant-sim simulate`).
//!
//! The input file `u.csv` has a header `t_s,u1,...,um`; each row starts a piece of constant input
//! at `t_s` (the first row at 0), held until the next row or the final time. Lines starting with
//! `#` and empty lines are skipped.

use nalgebra::SVector;
use plant_model::config::PlantConfig;
use plant_model::integrate::{AdaptiveStats, Dopri5, IntegrateError, Tolerances};
use plant_model::model::Model;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    #[error("{file}: line {line}: {reason}")]
    Input {
        file: PathBuf,
        line: usize,
        reason: String,
    },
    #[error("{0}")]
    Argument(String),
    #[error(transparent)]
    Integrate(#[from] IntegrateError),
}

/// The largest input file `simulate --input` reads, 32 MiB (a million rows of a 4-input model);
/// checked on the file's size before it is read, and the read stops after the limit.
pub const MAX_INPUT_BYTES: u64 = 32 << 20;

/// The most lines of an input file, checked before any is parsed: a piece every millisecond for
/// 1000 s.
pub const MAX_INPUT_LINES: usize = 1_000_000;

/// One piece of constant input, from `t_s` on.
#[derive(Debug, Clone, PartialEq)]
pub struct InputPiece {
    pub t_s: f64,
    pub u: Vec<f64>,
}

/// Parse an input file for a model with `bounds.len()` inputs bounded by `|u_i| <= bounds[i]`.
pub fn parse_input_csv(
    file: &Path,
    text: &str,
    bounds: &[f64],
) -> Result<Vec<InputPiece>, SimulateError> {
    let err = |line: usize, reason: String| SimulateError::Input {
        file: file.to_path_buf(),
        line,
        reason,
    };
    let m = bounds.len();
    let lines = text.lines().count();
    if lines > MAX_INPUT_LINES {
        return Err(err(
            MAX_INPUT_LINES + 1,
            format!("the file has {lines} lines, more than the {MAX_INPUT_LINES} of an input file"),
        ));
    }
    let mut header_seen = false;
    let mut pieces: Vec<InputPiece> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        // At most one column more than a row has: a line of a million commas is not split whole.
        let cols: Vec<&str> = line.split(',').map(str::trim).take(m + 2).collect();
        if !header_seen {
            let expected: Vec<String> = std::iter::once("t_s".to_string())
                .chain((1..=m).map(|j| format!("u{j}")))
                .collect();
            if cols != expected {
                return Err(err(
                    line_no,
                    format!(
                        "header is {:?}, expected {:?} for a model with {m} inputs",
                        settings::clip(line),
                        expected.join(",")
                    ),
                ));
            }
            header_seen = true;
            continue;
        }
        if cols.len() != m + 1 {
            return Err(err(
                line_no,
                format!(
                    "has {} columns, expected {}",
                    line.split(',').count(),
                    m + 1
                ),
            ));
        }
        let mut vals = Vec::with_capacity(m + 1);
        for (j, c) in cols.iter().enumerate() {
            let v: f64 = c.parse().map_err(|_| {
                err(
                    line_no,
                    format!("column {} is not a number: {:?}", j + 1, settings::clip(c)),
                )
            })?;
            if !v.is_finite() {
                return Err(err(line_no, format!("column {} is not finite", j + 1)));
            }
            vals.push(v);
        }
        let t = vals[0];
        match pieces.last() {
            None if t != 0.0 => {
                return Err(err(
                    line_no,
                    format!("the first piece must start at t_s = 0, not {t}"),
                ));
            }
            Some(prev) if t <= prev.t_s => {
                return Err(err(
                    line_no,
                    format!("t_s = {t} does not increase (previous row {})", prev.t_s),
                ));
            }
            _ => {}
        }
        for j in 0..m {
            if vals[j + 1].abs() > bounds[j] {
                return Err(err(
                    line_no,
                    format!(
                        "u{} = {} is beyond the bound {}",
                        j + 1,
                        vals[j + 1],
                        bounds[j]
                    ),
                ));
            }
        }
        pieces.push(InputPiece {
            t_s: t,
            u: vals[1..].to_vec(),
        });
    }
    if !header_seen {
        return Err(err(1, "no header line (expected t_s,u1,...)".into()));
    }
    if pieces.is_empty() {
        return Err(err(1, "no input rows".into()));
    }
    Ok(pieces)
}

/// Result of a simulation.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SimResult {
    pub model: String,
    /// The final time, s (kept for the scripts that read it; `t_final_s` is its SI twin).
    pub t_final: f64,
    pub t_final_s: f64,
    pub x_final: Vec<f64>,
    /// Accepted steps.
    pub steps: u64,
    pub rejected_steps: u64,
    pub evaluations: u64,
    #[serde(skip)]
    pub trajectory: Vec<(f64, Vec<f64>)>,
}

/// Simulate the plant of `cfg` (its model and options, from `cfg.x0`) under `pieces` up to
/// `t_final` (s) with the adaptive integrator. With `record`, every accepted step's state is
/// kept. Noise is refused: it needs the plant's fixed-step integrator.
pub fn simulate(
    cfg: &PlantConfig,
    pieces: &[InputPiece],
    t_final: f64,
    tol: Tolerances,
    record: bool,
) -> Result<SimResult, SimulateError> {
    let preset = cfg.preset;
    let x0 = cfg.x0.as_slice();
    if cfg.noise.is_some() {
        return Err(SimulateError::Argument(
            "noise ([plant.noise]) runs only with the fixed-step integrator of the plant process; \
             simulate integrates adaptively, and an adaptive integrator cannot integrate a noisy \
             system: remove the noise for simulate"
                .into(),
        ));
    }
    if x0.len() != preset.n_states() {
        return Err(SimulateError::Argument(format!(
            "x0 has {} entries, model {} has {} states",
            x0.len(),
            preset.name(),
            preset.n_states()
        )));
    }
    if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
        return Err(SimulateError::Argument(format!("x0[{i}] is not finite")));
    }
    if !(t_final.is_finite() && t_final > 0.0) {
        return Err(SimulateError::Argument(format!(
            "t-final must be positive, got {t_final}"
        )));
    }
    if pieces.iter().any(|p| p.u.len() != preset.n_inputs()) {
        return Err(SimulateError::Argument(format!(
            "every input piece needs {} values",
            preset.n_inputs()
        )));
    }
    let (x, stats, trajectory) =
        plant_model::with_model!(plant_model::presets::build(cfg), |m| run(
            &m, x0, pieces, t_final, tol, record
        ))?;
    Ok(SimResult {
        model: preset.name().to_string(),
        t_final,
        t_final_s: t_final,
        x_final: x,
        steps: stats.accepted,
        rejected_steps: stats.rejected,
        evaluations: stats.evaluations,
        trajectory,
    })
}

type Trajectory = Vec<(f64, Vec<f64>)>;

fn run<const NX: usize, const NU: usize, const NY: usize, M: Model<NX, NU, NY>>(
    model: &M,
    x0: &[f64],
    pieces: &[InputPiece],
    t_final: f64,
    tol: Tolerances,
    record: bool,
) -> Result<(Vec<f64>, AdaptiveStats, Trajectory), SimulateError> {
    let mut d = Dopri5::new(tol)?;
    let mut x = model.state_from_nominal(x0);
    let mut traj: Trajectory = Vec::new();
    if record {
        traj.push((0.0, x.iter().copied().collect()));
    }
    for (i, p) in pieces.iter().enumerate() {
        if p.t_s >= t_final {
            break;
        }
        let end = pieces.get(i + 1).map_or(t_final, |n| n.t_s.min(t_final));
        let u = SVector::<f64, NU>::from_iterator(p.u.iter().copied());
        x = d.integrate(model, p.t_s, &x, &u, end, |t, xs| {
            if record {
                traj.push((t, xs.iter().copied().collect()));
            }
        })?;
    }
    Ok((x.iter().copied().collect(), d.stats, traj))
}

/// The trajectory in the project's trajectory file format (`# robotctl trajectory v1`, read by
/// the controller's design tools): `#` header lines (model, model hash, bounds), then
/// `t_s,x1..xn,u1..um`, where each row's input is the one applied from that instant on.
pub fn trajectory_csv(
    cfg: &PlantConfig,
    pieces: &[InputPiece],
    traj: &[(f64, Vec<f64>)],
) -> String {
    let preset = cfg.preset;
    let mut s = String::new();
    let bounds: Vec<String> = cfg.input_bounds().iter().map(|b| b.to_string()).collect();
    let _ = writeln!(s, "# robotctl trajectory v1");
    let _ = writeln!(s, "# model = {}", preset.name());
    let _ = writeln!(
        s,
        "# model_hash = {}",
        plant_model::presets::dynamics_hash(cfg)
    );
    let _ = writeln!(s, "# bounds = {}", bounds.join(","));
    s.push_str("t_s");
    let nx = traj.first().map_or(preset.n_states(), |(_, x)| x.len());
    for i in 1..=nx {
        let _ = write!(s, ",x{i}");
    }
    for i in 1..=preset.n_inputs() {
        let _ = write!(s, ",u{i}");
    }
    s.push('\n');
    let mut piece = 0;
    for (t, x) in traj {
        while piece + 1 < pieces.len() && pieces[piece + 1].t_s <= *t {
            piece += 1;
        }
        let _ = write!(s, "{t}");
        for v in x.iter().chain(&pieces[piece].u) {
            let _ = write!(s, ",{v}");
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant_model::presets::Preset;

    fn defaults(preset: Preset, x0: &[f64]) -> PlantConfig {
        PlantConfig::preset_defaults(preset, x0.to_vec())
    }

    fn parse(text: &str) -> Result<Vec<InputPiece>, String> {
        parse_input_csv(Path::new("u.csv"), text, &[25.0, 9.0]).map_err(|e| e.to_string())
    }

    #[test]
    fn parses_pieces_and_refuses_bad_rows_with_the_line() {
        let ok = parse("# comment\nt_s,u1,u2\n0,25,-9\n0.5,-25,9\n").unwrap();
        assert_eq!(ok.len(), 2);
        assert_eq!(
            ok[1],
            InputPiece {
                t_s: 0.5,
                u: vec![-25.0, 9.0]
            }
        );
        let cases = [
            ("t,u1,u2\n0,1,1\n", "line 1", "header"),
            ("t_s,u1,u2\n0,1\n", "line 2", "columns"),
            ("t_s,u1,u2\n0.1,1,1\n", "line 2", "t_s = 0"),
            ("t_s,u1,u2\n0,1,1\n0,1,1\n", "line 3", "does not increase"),
            ("t_s,u1,u2\n0,1,x\n", "line 2", "not a number"),
            ("t_s,u1,u2\n0,1,10\n", "line 2", "beyond the bound"),
            ("t_s,u1,u2\n", "line 1", "no input rows"),
        ];
        for (text, line, what) in cases {
            let e = parse(text).unwrap_err();
            assert!(
                e.contains(line) && e.contains(what) && e.starts_with("u.csv"),
                "{e}"
            );
        }
    }

    /// Final state minus [0.975, 0, 0, 0] for the thesis Fig. 3 pattern with switching times
    /// `p = (u1 switch, first u2 switch, second u2 switch, t_f)`.
    fn fig3_miss(p: &[f64; 4]) -> [f64; 4] {
        let pieces = [
            InputPiece {
                t_s: 0.0,
                u: vec![25.0, -9.0],
            },
            InputPiece {
                t_s: p[1],
                u: vec![25.0, 9.0],
            },
            InputPiece {
                t_s: p[0],
                u: vec![-25.0, 9.0],
            },
            InputPiece {
                t_s: p[2],
                u: vec![-25.0, -9.0],
            },
        ];
        let tol = Tolerances {
            rtol: 1e-11,
            atol: 1e-13,
        };
        let r = simulate(
            &defaults(Preset::Ibm7535, &[0.0; 4]),
            &pieces,
            p[3],
            tol,
            false,
        )
        .unwrap();
        [
            r.x_final[0] - 0.975,
            r.x_final[1],
            r.x_final[2],
            r.x_final[3],
        ]
    }

    #[test]
    fn the_corrected_arm_reproduces_the_published_switching_times_to_their_digits() {
        // Newton on the three switching times and t_f so that the motion ends exactly on the
        // target; the solution must agree with the printed values (0.5423, 0.088, 0.588, 1.085)
        // to the digits printed, an independent check of the dynamics (and of the corrected
        // M12 and centrifugal sign).
        let mut p = [0.5423, 0.088, 0.588, 1.085];
        for _ in 0..10 {
            let f = fig3_miss(&p);
            if f.iter().all(|v| v.abs() < 1e-9) {
                break;
            }
            let mut jac = nalgebra::Matrix4::zeros();
            for j in 0..4 {
                let mut q = p;
                q[j] += 1e-6;
                let fj = fig3_miss(&q);
                for i in 0..4 {
                    jac[(i, j)] = (fj[i] - f[i]) / 1e-6;
                }
            }
            let dp = jac.lu().solve(&-nalgebra::Vector4::from(f)).unwrap();
            for i in 0..4 {
                p[i] += dp[i];
            }
        }
        let miss = fig3_miss(&p);
        assert!(
            miss.iter().all(|v| v.abs() < 1e-8),
            "Newton did not converge: {miss:?}"
        );
        let published = [0.5423, 0.088, 0.588, 1.085];
        for i in 0..4 {
            assert!(
                (p[i] - published[i]).abs() < 1e-3,
                "solved {p:?} vs published {published:?}"
            );
        }
    }

    #[test]
    fn dc_motor_axes_reach_their_analytic_terminal_velocity_in_volts() {
        // The X-Y table through the preset's DC motors (L = 2 mH, integrated adaptively: the
        // electrical pole is no limit here), constant voltages: at the terminal speed the
        // current holds friction, b i = v x' + c, and the voltage is R i + K_b n x', so
        // x' = (u - R c / b) / (K_b n + R v / b): X (10 - 0.5) / (31.416 + 2),
        // Y (20 - 0.5) / (31.416 + 2).
        let mut cfg = defaults(Preset::XyTable, &[0.0; 4]);
        let motor = plant_model::dcmotor::JointMotor::XY_AXIS;
        cfg.motors = Some(vec![motor; 2]);
        let pieces = [InputPiece {
            t_s: 0.0,
            u: vec![10.0, 20.0],
        }];
        let r = simulate(&cfg, &pieces, 2.0, Tolerances::default(), true).unwrap();
        let kbn = motor.back_emf_v_s_per_rad * motor.gear_ratio;
        let expect = [(10.0 - 0.5) / (kbn + 2.0), (20.0 - 0.5) / (kbn + 2.0)];
        for (j, e) in expect.iter().enumerate() {
            let got = r.x_final[2 + j];
            assert!((got - e).abs() < 1e-6, "axis {j}: {got} vs {e}");
        }
        // The trajectory file carries the drives' voltage bounds.
        let csv = trajectory_csv(&cfg, &pieces, &r.trajectory);
        assert!(csv.contains("# bounds = 48,48"), "{csv:.300}");
    }

    #[test]
    fn xy_axis_reaches_its_analytic_terminal_velocity() {
        // x'' = -v x' + b u - c: terminal x' = (b u - c) / v = (5 - 0.5) / 2 = 2.25 m/s;
        // y'' = -3 y' + 1.5 u - 0.75: (1.5*4 - 0.75) / 3 = 1.75 m/s.
        let pieces = [InputPiece {
            t_s: 0.0,
            u: vec![5.0, 4.0],
        }];
        let r = simulate(
            &defaults(Preset::XyTable, &[0.0; 4]),
            &pieces,
            8.0,
            Tolerances::default(),
            false,
        )
        .unwrap();
        assert!((r.x_final[2] - 2.25).abs() < 1e-6, "x' = {}", r.x_final[2]);
        assert!((r.x_final[3] - 1.75).abs() < 1e-6, "y' = {}", r.x_final[3]);
        // Position: the exact solution of the first-order velocity lag.
        let (v, vt) = (2.0f64, 2.25f64);
        let x_exact = vt * 8.0 - vt / v * (1.0 - (-v * 8.0).exp());
        assert!(
            (r.x_final[0] - x_exact).abs() < 1e-6,
            "x = {} vs {x_exact}",
            r.x_final[0]
        );
    }

    #[test]
    fn stick_slip_holds_an_axis_at_rest_below_the_coulomb_level() {
        // b u = 0.4 < c = 0.5 on X; 1.5 * 0.4 = 0.6 < 0.75 on Y.
        let pieces = [InputPiece {
            t_s: 0.0,
            u: vec![0.4, 0.4],
        }];
        let r = simulate(
            &defaults(Preset::XyTable, &[0.1, -0.2, 0.0, 0.0]),
            &pieces,
            5.0,
            Tolerances::default(),
            false,
        )
        .unwrap();
        assert_eq!(r.x_final, vec![0.1, -0.2, 0.0, 0.0]);
        // Just above the level it moves.
        let pieces = [InputPiece {
            t_s: 0.0,
            u: vec![0.6, 0.0],
        }];
        let r = simulate(
            &defaults(Preset::XyTable, &[0.0; 4]),
            &pieces,
            1.0,
            Tolerances::default(),
            false,
        )
        .unwrap();
        assert!(r.x_final[0] > 0.01);
        assert_eq!(r.x_final[1], 0.0);
    }

    #[test]
    fn a_moving_axis_with_no_input_comes_to_rest_without_chatter() {
        let pieces = [InputPiece {
            t_s: 0.0,
            u: vec![0.0, 0.0],
        }];
        let r = simulate(
            &defaults(Preset::XyTable, &[0.0, 0.0, 1.0, -1.0]),
            &pieces,
            5.0,
            Tolerances::default(),
            true,
        )
        .unwrap();
        assert!(
            r.x_final[2].abs() < 1e-9 && r.x_final[3].abs() < 1e-9,
            "{:?}",
            r.x_final
        );
        // Once stopped it stays: the position at the end equals the position at 4 s.
        let at4 = r.trajectory.iter().find(|(t, _)| *t >= 4.0).unwrap();
        assert!((at4.1[0] - r.x_final[0]).abs() < 1e-9);
        assert!(
            r.steps < 20_000,
            "{} steps: the integrator chattered",
            r.steps
        );
    }

    #[test]
    fn an_input_over_its_line_bound_or_with_a_long_cell_is_refused_briefly() {
        let many = format!("t_s,u1,u2\n{}", "\n".repeat(MAX_INPUT_LINES));
        let err = parse(&many).unwrap_err();
        assert_eq!(
            err,
            format!(
                "u.csv: line 1000001: the file has {} lines, more than the 1000000 of an input file",
                MAX_INPUT_LINES + 1
            )
        );
        // A row of a million columns is not split whole, and the cell is quoted clipped.
        let wide = format!("t_s,u1,u2\n0,1,{}\n", "1,".repeat(1_000_000));
        assert_eq!(
            parse(&wide).unwrap_err(),
            "u.csv: line 2: has 1000003 columns, expected 3"
        );
        let long = format!("t_s,u1,u2\n0,1,{}\n", "x".repeat(100_000));
        let err = parse(&long).unwrap_err();
        assert!(err.len() < 150, "{err}");
        assert!(err.ends_with(&format!("{}…\"", "x".repeat(80))), "{err}");
    }
}
