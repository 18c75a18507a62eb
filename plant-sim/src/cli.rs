//! The `plant-sim` command line: `run` (the plant process on a pair config), `device` (the stub
//! device), `simulate` (open loop, offline). The binary (`src/bin/plant-sim.rs`) only sets up
//! logging and calls [`run`].

use anyhow::Context;
use clap::{Parser, Subcommand};
use plant_model::config::{PlantConfig, Preset};
use plant_model::integrate::Tolerances;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Parser)]
#[command(
    name = "plant-sim",
    version,
    about = "Plant simulator of a robotctl controller+plant pair"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the plant process on the bus until SIGINT or SIGTERM.
    Run {
        /// Pair config (TOML); the plant reads its `[plant]` section.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        config: PathBuf,
        /// Instance name: services are `robotctl/<instance>/...`.
        #[arg(
            long,
            value_name = "NAME",
            default_value = "default",
            allow_hyphen_values = true
        )]
        instance: String,
        /// Print the plant's statistics as one JSON object on stdout when it stops.
        #[arg(long)]
        json: bool,
        /// Also write the statistics as JSON to this file when the plant stops.
        #[arg(long, value_name = "PATH", allow_hyphen_values = true)]
        out: Option<PathBuf>,
        /// Stop (as on SIGTERM) when this process, the one that spawned the plant, dies
        /// (`controller launch` passes its pid; a plant started by hand has none).
        #[arg(long, value_name = "PID")]
        parent_pid: Option<u32>,
        /// Refuse to run when a real-time step of `[plant.rt]` is refused, instead of running
        /// without it (`[plant.rt] require`).
        #[arg(long)]
        require_rt: bool,
    },
    /// The stub device: a drive and its mechanics behind the UDP link of `[plant.hardware]`
    /// (started by the plant when `[plant.hardware.device] spawn = true`, or by hand). Prints
    /// its statistics as one JSON object on stdout when it stops.
    Device {
        /// Pair config: the device runs the `[plant]` model with `[plant.hardware]`'s figures.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        config: PathBuf,
        /// Send sensor frames here from the start (otherwise: to the first backend heard).
        #[arg(long, value_name = "ADDR")]
        backend: Option<std::net::SocketAddr>,
        /// Listen here (default: `[plant.hardware.device] address`, else a free port).
        #[arg(long, value_name = "ADDR")]
        listen: Option<std::net::SocketAddr>,
        /// Exit when this process (the plant that spawned the device) exits.
        #[arg(long, value_name = "PID")]
        parent_pid: Option<u32>,
        /// Tests: drop every N-th sensor frame.
        #[arg(long, value_name = "N")]
        drop_every: Option<u64>,
        /// Tests: corrupt every N-th sensor frame (its CRC no longer matches).
        #[arg(long, value_name = "N")]
        corrupt_every: Option<u64>,
        /// Tests: send every N-th sensor frame twice.
        #[arg(long, value_name = "N")]
        duplicate_every: Option<u64>,
        /// Tests: hold every N-th sensor frame back behind the next one.
        #[arg(long, value_name = "N")]
        delay_every: Option<u64>,
        /// Tests: a blackout of `--blackout-cycles` device cycles after this cycle.
        #[arg(long, value_name = "CYCLE")]
        blackout_after: Option<u64>,
        #[arg(long, value_name = "N")]
        blackout_cycles: Option<u64>,
        /// Which way the blackout cuts the link: rx, tx or both.
        #[arg(long, value_parser = parse_blackout)]
        blackout: Option<plant_model::hardware::Blackout>,
    },
    /// Integrate a model open loop with the adaptive integrator (Dormand-Prince 5(4)).
    Simulate {
        /// Model preset (overrides the config's `plant.model`).
        #[arg(long, value_name = "PRESET")]
        model: Option<Preset>,
        /// Pair config whose `[plant]` gives the model and x0 when the flags do not.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        config: Option<PathBuf>,
        /// Initial state, comma separated (overrides the config's `plant.x0`).
        #[arg(
            long,
            value_name = "A,B,..",
            allow_hyphen_values = true,
            value_delimiter = ','
        )]
        x0: Option<Vec<f64>>,
        /// Piecewise-constant input: header `t_s,u1,..,um`, each row starts a piece at `t_s`.
        #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
        input: PathBuf,
        /// Final time: seconds (`1.5`) or a duration (`1.5s`, `250ms`).
        #[arg(long, value_name = "T", allow_hyphen_values = true, value_parser = settings::parse_seconds)]
        t_final: f64,
        /// Relative tolerance.
        #[arg(long, default_value_t = 1e-9, allow_hyphen_values = true)]
        rtol: f64,
        /// Absolute tolerance.
        #[arg(long, default_value_t = 1e-12, allow_hyphen_values = true)]
        atol: f64,
        /// Write the trajectory (`t_s,x1..xn,u1..um`, every accepted step) to this CSV file.
        #[arg(long, value_name = "PATH", allow_hyphen_values = true)]
        out: Option<PathBuf>,
        /// Print one JSON object `{"t_final", "t_final_s", "x_final", "steps", ...}` on stdout
        /// (`t_final` and `t_final_s` are the same seconds).
        #[arg(long)]
        json: bool,
    },
}

/// The plant was stopped by a signal before it served the bus: the process exits 128 + N.
#[derive(Debug, thiserror::Error)]
#[error("{what} (by signal {signal}); nothing was served")]
pub struct Signalled {
    pub signal: i32,
    pub what: String,
}

impl Signalled {
    /// 128 + N.
    pub fn exit_code(&self) -> u8 {
        128u8.saturating_add(self.signal as u8)
    }
}

/// Run one command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run {
            config,
            instance,
            json,
            out,
            parent_pid,
            require_rt,
        } => {
            let mut cfg = plant_model::config::load_plant(&config)?;
            cfg.rt.require |= require_rt;
            bus::check_instance(&instance)?;
            // Dropped last, also by a panic: when the plant's node is gone and no other process
            // has one of the instance, its files in /dev/shm and /tmp/iceoryx2 are removed. A
            // spawned plant (`--parent-pid`) leaves that to its daemon, which does it after
            // reaping the plant (and the next launch after a `kill -9` of the daemon): a plant
            // still ending when a relaunch's processes start would remove their new files.
            let _domain = match parent_pid {
                None => Some(bus::DomainGuard::new(&instance)?),
                Some(_) => None,
            };
            let stop = Arc::new(AtomicBool::new(false));
            let signal = Arc::new(std::sync::atomic::AtomicUsize::new(0));
            for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
                signal_hook::flag::register(sig, Arc::clone(&stop))
                    .context("cannot install the signal handler")?;
                signal_hook::flag::register_usize(sig, Arc::clone(&signal), sig as usize)
                    .context("cannot install the signal handler")?;
            }
            if let Some(pid) = parent_pid {
                // A spawned plant does not outlive its daemon: its death is a SIGTERM here
                // (the plant's stop), checked once for a parent that died before this line.
                nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)
                    .context("cannot set the parent-death signal")?;
                if nix::unistd::getppid().as_raw() as u32 != pid {
                    anyhow::bail!("the daemon {pid} that started the plant is gone");
                }
            }
            tracing::info!(config = %config.display(), instance, model = cfg.preset.name(), "plant starting");
            let ran = crate::process::run(&cfg, &instance, &stop);
            let stats = match ran {
                Ok(s) => s,
                // Stopped by a signal before it served: the sentence, and 128 + N.
                Err(e @ crate::process::PlantError::StoppedWaiting { .. }) => {
                    let sig = signal.load(Ordering::Relaxed);
                    return Err(Signalled {
                        signal: sig as i32,
                        what: e.to_string(),
                    }
                    .into());
                }
                Err(e) => {
                    return Err(anyhow::Error::new(e)
                        .context(format!("plant of instance {instance:?} failed")));
                }
            };
            let mut value = serde_json::to_value(&stats)?;
            add_seconds_twins(&mut value);
            let text = serde_json::to_string(&value)?;
            tracing::info!("plant stopped: {}", stats.brief());
            tracing::debug!(stats = %text, "the plant's counters");
            if let Some(path) = out {
                std::fs::write(&path, format!("{text}\n"))
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            if json {
                bus::outln!("{text}");
            }
            Ok(())
        }
        Command::Device {
            config,
            backend,
            listen,
            parent_pid,
            drop_every,
            corrupt_every,
            duplicate_every,
            delay_every,
            blackout_after,
            blackout_cycles,
            blackout,
        } => {
            if let Some(pid) = parent_pid {
                // A spawned device does not outlive its plant.
                nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)
                    .context("cannot set the parent-death signal")?;
                if nix::unistd::getppid().as_raw() as u32 != pid {
                    anyhow::bail!("the plant {pid} that started the device is gone");
                }
            }
            let cfg = plant_model::config::load_plant(&config)?;
            let stop = Arc::new(AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
                signal_hook::flag::register(sig, Arc::clone(&stop))
                    .context("cannot install the signal handler")?;
            }
            let configured = match &cfg.hardware.as_ref().map(|h| &h.backend) {
                Some(plant_model::hardware::BackendConfig::Udp { device, .. }) => device.inject,
                _ => Default::default(),
            };
            let or = |cli: Option<u64>, cfg: u64| cli.unwrap_or(cfg);
            let inject = plant_model::hardware::Inject {
                drop_every: or(drop_every, configured.drop_every),
                corrupt_every: or(corrupt_every, configured.corrupt_every),
                duplicate_every: or(duplicate_every, configured.duplicate_every),
                delay_every: or(delay_every, configured.delay_every),
                blackout_after_cycles: or(blackout_after, configured.blackout_after_cycles),
                blackout_cycles: or(blackout_cycles, configured.blackout_cycles),
                blackout: blackout.unwrap_or(configured.blackout),
            };
            let opts = crate::device::DeviceOptions {
                backend,
                listen,
                inject: Some(inject),
            };
            let stats = crate::device::run(&cfg, &opts, &stop)
                .with_context(|| format!("stub device of {} failed", config.display()))?;
            bus::outln!("{}", serde_json::to_string(&stats)?);
            Ok(())
        }
        Command::Simulate {
            model,
            config,
            x0,
            input,
            t_final,
            rtol,
            atol,
            out,
            json,
        } => {
            let from_config = config
                .as_deref()
                .map(plant_model::config::load_plant)
                .transpose()?;
            let mut cfg = match (from_config, model) {
                (Some(c), Some(m)) if c.preset != m => anyhow::bail!(
                    "--model {} contradicts the config's model {}: give one of them",
                    m.name(),
                    c.preset.name()
                ),
                (Some(c), _) => c,
                (None, Some(m)) => {
                    let x0 = x0
                        .clone()
                        .context("give the initial state with --x0 or --config")?;
                    PlantConfig::preset_defaults(m, x0)
                }
                (None, None) => anyhow::bail!("give the model with --model or --config"),
            };
            if let Some(x0) = x0 {
                cfg.x0 = x0;
            }
            let text = settings::read_text_bounded(
                &input,
                "an input file",
                crate::simulate::MAX_INPUT_BYTES,
            )?;
            let pieces = crate::simulate::parse_input_csv(&input, &text, &cfg.input_bounds())?;
            let tol = Tolerances { rtol, atol };
            let r = crate::simulate::simulate(&cfg, &pieces, t_final, tol, out.is_some())
                .with_context(|| match &config {
                    Some(c) => format!("simulate on {}", c.display()),
                    None => "simulate".to_string(),
                })?;
            if let Some(path) = &out {
                let csv = crate::simulate::trajectory_csv(&cfg, &pieces, &r.trajectory);
                std::fs::write(path, csv)
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            if json {
                bus::outln!("{}", serde_json::to_string(&r)?);
            } else {
                bus::outln!(
                    "{}: t_final {} s, x_final {:?}, {} steps ({} rejected, {} evaluations)",
                    r.model,
                    r.t_final,
                    r.x_final,
                    r.steps,
                    r.rejected_steps,
                    r.evaluations
                );
            }
            Ok(())
        }
    }
}

/// `--blackout rx|tx|both` (the values of `[plant.hardware.device.inject] blackout`).
/// Beside every integer field `NAME_ns` of `v` (nested objects too), `NAME_s`, the same time
/// in seconds (`ns * 1e-9`), where no field of that name is there already: the statistics keep
/// their exact nanoseconds and give the SI unit too.
fn add_seconds_twins(v: &mut serde_json::Value) {
    let serde_json::Value::Object(map) = v else {
        return;
    };
    let twins: Vec<(String, f64)> = map
        .iter()
        .filter_map(|(k, x)| {
            let stem = k.strip_suffix("_ns")?;
            let twin = format!("{stem}_s");
            (!map.contains_key(&twin))
                .then(|| x.as_u64().map(|ns| (twin, ns as f64 * 1e-9)))
                .flatten()
        })
        .collect();
    for (k, s) in twins {
        map.insert(k, serde_json::json!(s));
    }
    for x in map.values_mut() {
        add_seconds_twins(x);
    }
}

fn parse_blackout(s: &str) -> Result<plant_model::hardware::Blackout, String> {
    use plant_model::hardware::Blackout;
    match s {
        "rx" => Ok(Blackout::Rx),
        "tx" => Ok(Blackout::Tx),
        "both" => Ok(Blackout::Both),
        other => Err(format!("{other:?} is not a blackout: write rx, tx or both")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_nanosecond_field_gets_its_seconds_twin() {
        let mut v = serde_json::json!({
            "plant_time_ns": 10_312_260_104u64,
            "samples": 3,
            "hardware": {"sync_answer_latency_max_ns": 250_000, "frames": 2},
            "period_ns": 5, "period_s": 9.0
        });
        add_seconds_twins(&mut v);
        assert_eq!(v["plant_time_s"], 10_312_260_104_f64 * 1e-9);
        assert_eq!(v["plant_time_ns"], 10_312_260_104u64);
        assert_eq!(v["hardware"]["sync_answer_latency_max_s"], 250_000.0 * 1e-9);
        assert_eq!(v["period_s"], 9.0, "a field already there is kept");
        assert!(v.get("samples_s").is_none());
    }

    #[test]
    fn values_beginning_with_a_dash_are_values() {
        let cli = Cli::try_parse_from([
            "plant-sim",
            "run",
            "--config",
            "-c.toml",
            "--instance",
            "-a",
            "--out",
            "-o",
        ])
        .unwrap();
        let Command::Run {
            config,
            instance,
            out,
            ..
        } = cli.command
        else {
            panic!("not run")
        };
        assert_eq!(config, PathBuf::from("-c.toml"));
        assert_eq!(instance, "-a");
        assert_eq!(out, Some(PathBuf::from("-o")));
        // Negative numbers in lists and as values.
        let cli = Cli::try_parse_from([
            "plant-sim",
            "simulate",
            "--model",
            "xy-table",
            "--x0",
            "-0.5,0.25,-1e-3,0",
            "--input",
            "u.csv",
            "--t-final",
            "1.5",
        ])
        .unwrap();
        let Command::Simulate {
            x0, model, t_final, ..
        } = cli.command
        else {
            panic!("not simulate")
        };
        assert_eq!(x0, Some(vec![-0.5, 0.25, -1e-3, 0.0]));
        assert_eq!(model, Some(Preset::XyTable));
        assert_eq!(t_final, 1.5);
        let with_unit = Cli::try_parse_from([
            "plant-sim",
            "simulate",
            "--model",
            "xy-table",
            "--input",
            "u.csv",
            "--t-final",
            "250ms",
        ])
        .unwrap();
        let Command::Simulate { t_final, .. } = with_unit.command else {
            panic!("not simulate")
        };
        assert_eq!(t_final, 0.25);
    }
}
