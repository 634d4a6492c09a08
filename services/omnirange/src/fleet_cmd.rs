//! The fleet subcommands: `run` (the whole fleet as child processes) and one subcommand per
//! service (`sim`, `trainer`, `ranger`, `aggregator`, `router`), which is how `run` starts them
//! and how a robot host or base station runs them (see deploy/).

use crate::scenario_file;
use anyhow::{Context, Result, bail};
use clap::Args;
use config::Pacing;
use fleet::Shutdown;
use std::path::PathBuf;
use std::time::Duration;

/// The shipped default scenario of `omnirange run`.
pub const DEFAULT_SCENARIO: &str = include_str!("../../../scenarios/fleet.toml");

use fleet::spec::{AggregatorSpec, CommonSpec, RangerSpec, SimSpec, TrainerSpec};

pub(crate) use fleet::spec::parse_pacing;

/// The simulation scenario (`sim` only), with the overrides.
fn scenario_of(common: &CommonSpec) -> Result<world::Scenario> {
    let Some(path) = &common.scenario else {
        bail!("the simulator needs a world: give --scenario, not --config");
    };
    let mut scenario = scenario_file::load(path)?;
    if let Some(pacing) = common.pacing {
        scenario.fleet.pacing = pacing;
    }
    if let Some(hz) = common.frame_rate_hz {
        scenario.run.frame_rate_hz = check_rate(hz)?;
    }
    Ok(scenario)
}

/// The fleet configuration: the --config file, or the --scenario's robots and settings.
pub(crate) fn fleet_config_of(common: &CommonSpec) -> Result<config::Config> {
    let mut config = match (&common.config, &common.scenario) {
        (Some(path), _) => scenario_file::load_config(path)?,
        (None, Some(path)) => scenario_file::load(path)?.config(),
        (None, None) => bail!("give --config (a fleet configuration) or --scenario"),
    };
    if let Some(pacing) = common.pacing {
        config.fleet.pacing = pacing;
    }
    if let Some(hz) = common.frame_rate_hz {
        config.camera_frame_rate_hz = Some(check_rate(hz)?);
    }
    Ok(config)
}

/// Arguments of `omnirange router`.
#[derive(Debug, Args)]
pub struct RouterArgs {
    /// Endpoint to listen on (repeatable).
    #[arg(long, default_value = "tcp/0.0.0.0:7447")]
    listen: Vec<String>,
    /// A zenoh JSON5 config file instead (deploy/zenoh/router.json5); --tls-dir and --acl are
    /// an error beside it.
    #[arg(long, conflicts_with_all = ["tls_dir", "acl"])]
    zenoh_config: Option<PathBuf>,
    /// TLS with mutual authentication (`omnirange certs` output); the router's certificate is
    /// `router`. Needs --acl: the router enforces the fleet's access control on every link (a
    /// TLS router without one would let any certificate of the CA write anything).
    #[arg(long, requires = "acl")]
    tls_dir: Option<PathBuf>,
    /// The fleet's access control (acl.json from `omnirange certs`); needs --tls-dir.
    #[arg(long, requires = "tls_dir")]
    acl: Option<PathBuf>,
}

/// Arguments of `omnirange run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario file (default: the shipped scenarios/fleet.toml).
    pub scenario: Option<PathBuf>,
    /// Record every zenoh message of the run to this MCAP file (raw channels + Foxglove
    /// schemas; `omnirange replay` reads it).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve a live Foxglove WebSocket view of the run on HOST:PORT.
    #[arg(long, value_name = "HOST:PORT")]
    pub foxglove: Option<String>,
    /// Output folder: maps, summary.md / summary.json, run/ (logs and reports).
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Fault injection: SIGKILL a service once FRAME frames were published, then restart it
    /// (TARGET@FRAME; TARGET: `aggregator` (counts the first robot's frames), or a robot id:
    /// its ranger or trainer (counts its own frames)).
    #[arg(long, value_name = "TARGET@FRAME")]
    pub chaos_kill: Vec<String>,
    /// Fault injection: `random:K[:SEED]` SIGKILLs K services of any kind (aggregator, trainer,
    /// rangers, simulator drivers) at random moments between 10 % and 80 % of the first
    /// robot's route, and restarts each.
    #[arg(long, value_name = "random:K[:SEED]")]
    pub chaos: Option<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Override the scenario's `fleet.pacing`: lock_step or real_time.
    #[arg(long, value_parser = parse_pacing)]
    pub pacing: Option<Pacing>,
    /// Override the scenario's `run.frame_rate_hz` (e.g. to find the highest rate the fleet
    /// sustains in real time).
    #[arg(long)]
    pub frame_rate_hz: Option<f64>,
    /// This robot's frames (and laser, for a trainer) come from another process on the run's
    /// iceoryx2 prefix, not from the simulator (repeatable). See README, "Joining a run".
    #[arg(long = "external-camera", value_name = "ROBOT")]
    pub external_cameras: Vec<String>,
    /// The run's iceoryx2 prefix (letters, digits, `_`); default: one unique to the run.
    #[arg(long, value_name = "NAME")]
    pub iox_prefix: Option<String>,
    /// A public zenoh endpoint of the run (repeatable), e.g. tcp/127.0.0.1:7447: outside
    /// clients and peers connect there and reach every key.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// With external cameras, the run ends once the simulated robots are done and every
    /// external camera has sent nothing for this many seconds.
    #[arg(long, default_value_t = 5.0)]
    pub external_idle_s: f64,
    /// zenoh over TLS with mutual authentication and default-deny access control per service
    /// (certificates and acl.json in OUT/run/certs; public --listen endpoints must be tls/…).
    #[arg(long)]
    pub secure: bool,
}

pub(crate) fn check_rate(hz: f64) -> Result<f64> {
    if hz.is_finite() && hz > 0.0 && hz <= 1000.0 {
        Ok(hz)
    } else {
        bail!("--frame-rate-hz {hz}: need a number in (0, 1000]")
    }
}

pub(crate) fn shutdown() -> Result<Shutdown> {
    Shutdown::on_signals().context("installing the signal handlers")
}

/// `omnirange sim`.
pub fn sim(args: &SimSpec) -> Result<()> {
    let config = fleet::sim::SimConfig {
        scenario: scenario_of(&args.common)?,
        robot_id: args.robot.robot.clone(),
        iox_prefix: args.robot.iox_prefix.clone(),
        iox_config: args.robot.iox_config.clone(),
        report: args.common.report(format!("sim-{}", args.robot.robot))?,
        consumer_timeout: Duration::from_secs_f64(args.consumer_timeout_s),
        start_gate: args.start_gate.clone(),
        first_frame: args.first_frame,
    };
    fleet::sim::run(config, &shutdown()?)?;
    Ok(())
}

/// `omnirange trainer`.
pub fn trainer(args: &TrainerSpec) -> Result<()> {
    let config = fleet::trainer_service::TrainerConfig {
        config: fleet_config_of(&args.common)?,
        robot_id: args.robot.robot.clone(),
        iox_prefix: args.robot.iox_prefix.clone(),
        iox_config: args.robot.iox_config.clone(),
        zenoh: args.zenoh.setup()?,
        report: args.common.report(format!("trainer-{}", args.robot.robot))?,
        state_dir: args.common.state_dir_or_default(args.state_dir.as_ref()),
    };
    fleet::trainer_service::run(config, &shutdown()?)?;
    Ok(())
}

/// `omnirange ranger`.
pub fn ranger(args: &RangerSpec) -> Result<()> {
    let config = fleet::ranger_service::RangerConfig {
        config: fleet_config_of(&args.common)?,
        robot_id: args.robot.robot.clone(),
        calibration: args.calibration,
        iox_prefix: args.robot.iox_prefix.clone(),
        iox_config: args.robot.iox_config.clone(),
        zenoh: args.zenoh.setup()?,
        report: args.common.report(format!("ranger-{}", args.robot.robot))?,
        state_dir: args.common.state_dir_or_default(args.state_dir.as_ref()),
    };
    fleet::ranger_service::run(config, &shutdown()?)?;
    Ok(())
}

/// `omnirange aggregator`.
pub fn aggregator(args: &AggregatorSpec) -> Result<()> {
    let config = fleet::aggregator::AggregatorConfig {
        config: fleet_config_of(&args.common)?,
        zenoh: args.zenoh.setup()?,
        report: args.common.report("aggregator".into())?,
        out_dir: args.out.clone(),
        drain_quiet: Duration::from_millis(750),
    };
    fleet::aggregator::run(config, &shutdown()?)?;
    Ok(())
}

/// `omnirange router`: a zenoh router for a fleet across hosts (instead of `zenohd`).
pub fn router(args: &RouterArgs) -> Result<()> {
    // The services' zenoh setup, as the router: its certificate is `router` in --tls-dir.
    let setup = fleet::spec::ZenohSpec {
        mode: "router".into(),
        listen: args.listen.clone(),
        connect: Vec::new(),
        zenoh_config: args.zenoh_config.clone(),
        tls_dir: args.tls_dir.clone(),
        tls_name: args.tls_dir.as_ref().map(|_| "router".to_owned()),
        acl: args.acl.clone(),
    }
    .setup()?;
    Ok(fleet::router::run(&setup, &shutdown()?)?)
}

/// Runs the fleet, judges the maps and trajectories it wrote against the truth, and writes the
/// summary into the run's folder.
pub fn run_and_judge(
    options: &orchestration::supervisor::RunOptions,
    shutdown: &Shutdown,
) -> Result<orchestration::summary::Summary> {
    let mut summary = orchestration::supervisor::run(options, shutdown)?;
    let scenario = orchestration::supervisor::scenario_of(options)?;
    let evaluation = match crate::run_eval::evaluate(scenario, &options.out_dir) {
        Ok(evaluation) => {
            crate::run_eval::attach(&mut summary, &evaluation);
            Some(evaluation)
        }
        Err(e) if summary.interrupted => {
            tracing::warn!(error = %format!("{e:#}"), "no evaluation of the partial run");
            None
        }
        Err(e) => return Err(e.context("evaluating the run's maps against the truth")),
    };
    let run_dir = options.out_dir.join("run");
    if let Err(e) = crate::summary_plots::draw(&mut summary, &[run_dir], &options.out_dir, evaluation.as_ref()) {
        // The summary is written without them: its figures matter more than its pictures.
        tracing::error!(error = %format!("{e:#}"), "the summary's plots could not be drawn");
    }
    summary.write(&options.out_dir)?;
    Ok(summary)
}

/// The signal handlers every command installs.
pub fn signals() -> Result<Shutdown> {
    shutdown()
}

/// `omnirange run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let (scenario_text, scenario_origin) = match &args.scenario {
        Some(path) => (
            std::fs::read_to_string(path).with_context(|| format!("cannot read scenario {}", path.display()))?,
            path.display().to_string(),
        ),
        None => (
            DEFAULT_SCENARIO.to_owned(),
            "scenarios/fleet.toml (built in)".to_owned(),
        ),
    };
    let mut chaos = args
        .chaos_kill
        .iter()
        .map(|spec| orchestration::chaos::parse_kill(spec))
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(spec) = &args.chaos {
        let scenario = world::parse_scenario(&scenario_text, &scenario_origin)?;
        chaos.extend(orchestration::chaos::random_plan(
            spec,
            &scenario,
            &args.external_cameras,
        )?);
    }
    let options = orchestration::supervisor::RunOptions {
        scenario_text,
        scenario_origin,
        out_dir: args.out.clone(),
        exe: std::env::current_exe().context("locating the omnirange executable")?,
        chaos,
        pacing: args.pacing,
        frame_rate_hz: args.frame_rate_hz.map(check_rate).transpose()?,
        progress: !args.quiet,
        ready_timeout: Duration::from_secs(120),
        join: orchestration::join::JoinOptions {
            external_cameras: args.external_cameras.clone(),
            iox_prefix: args.iox_prefix.clone(),
            listen: args.listen.clone(),
            external_idle: Duration::try_from_secs_f64(args.external_idle_s)
                .ok()
                .filter(|d| !d.is_zero())
                .with_context(|| {
                    format!(
                        "--external-idle-s {}: need a number of seconds > 0",
                        args.external_idle_s
                    )
                })?,
        },
        secure: args.secure,
        record: args.record.clone(),
        foxglove: args.foxglove.clone(),
    };
    if let Some(hp) = &args.foxglove {
        crate::host_port::parse_host_port(hp)?;
    }
    let summary = run_and_judge(&options, &shutdown()?)?;
    eprintln!("{}", summary.markdown());
    let summary_md = args.out.join("summary.md");
    if summary.interrupted {
        bail!("interrupted; partial summary in {}", summary_md.display());
    }
    if let Some(e) = summary.errors.first() {
        bail!("robot {}: {} (see {})", e.robot_id, e.message, summary_md.display());
    }
    if !summary.no_scan_lost {
        bail!("scans were lost: see {}", summary_md.display());
    }
    Ok(())
}

/// Arguments of `omnirange certs`.
#[derive(Debug, Args)]
pub struct CertsArgs {
    /// The fleet configuration (deploy/fleet.toml) or a scenario: its services get certificates.
    #[arg(long, conflicts_with = "scenario")]
    pub config: Option<PathBuf>,
    /// A scenario instead of a configuration.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Output folder: `ca/` (the CA's certificate and key: keep it off the robots),
    /// `hosts/<bundle>/` (one folder per host: `ca.pem` and that host's key pairs; `base`,
    /// `robot-<id>`, `client`) and `acl.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Host names or addresses the router's certificate is valid for besides localhost and
    /// 127.0.0.1 (repeatable: the base station's addresses).
    #[arg(long)]
    pub host: Vec<String>,
    /// Days every service certificate is valid (the CA: ten times as long).
    #[arg(long, default_value_t = orchestration::certs::DEFAULT_VALID_DAYS, value_parser = clap::value_parser!(u32).range(1..=3650))]
    pub valid_days: u32,
    /// Issue every service a fresh key pair and certificate from the CA already in `--out`
    /// (`ca/ca.key`) instead of making a new CA.
    #[arg(long)]
    pub renew: bool,
}

/// `omnirange certs`: a fleet CA, one certificate per service (and `client`, an observer), and
/// the fleet's access control (`fleet::security`).
pub fn certs(args: &CertsArgs) -> Result<()> {
    let config = match (&args.config, &args.scenario) {
        (Some(path), _) => scenario_file::load_config(path)?,
        (None, Some(path)) => scenario_file::load(path)?.config(),
        (None, None) => bail!("give --config (a fleet configuration) or --scenario"),
    };
    let names = fleet::security::service_names(&config);
    if args.renew {
        orchestration::certs::renew_bundles(&args.out, &names, &args.host, args.valid_days)?;
    } else {
        orchestration::certs::write_bundles(&args.out, &names, &args.host, args.valid_days)?;
    }
    let acl = fleet::security::access_control(&config.fleet.name, &names);
    fleet::files::write_json(&args.out.join("acl.json"), &acl)?;
    let mut hosts: Vec<String> = names.iter().map(|n| orchestration::certs::bundle_of(n)).collect();
    hosts.sort();
    hosts.dedup();
    eprintln!(
        "wrote {}: ca/, hosts/ ({}; copy each folder to its host only), {} certificates valid {} days, acl.json",
        args.out.display(),
        hosts.join(", "),
        names.len(),
        args.valid_days
    );
    Ok(())
}
