//! `omnirange record`: every zenoh message of a deployed fleet into an MCAP file and/or a live
//! Foxglove view (`fleet::observe`). `omnirange run --record / --foxglove` starts the same
//! service as one of the run's children.

use crate::fleet_cmd::{fleet_config_of, shutdown};
use anyhow::{Context, Result, bail};
use clap::Args;
use fleet::spec::CommonSpec;
use std::path::PathBuf;

/// The scenario or configuration file's text, for the recording.
fn recorded_configuration(service: &CommonSpec) -> Result<Option<fleet::observe::RecordedConfiguration>> {
    let (kind, path) = match (&service.scenario, &service.config) {
        (Some(p), _) => ("scenario", p),
        (None, Some(p)) => ("config", p),
        (None, None) => return Ok(None),
    };
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(Some(fleet::observe::RecordedConfiguration {
        kind: kind.into(),
        text,
        origin: path.display().to_string(),
    }))
}

/// `omnirange record`.
pub fn run(args: &fleet::spec::RecordSpec) -> Result<()> {
    if args.out.is_none() && args.foxglove.is_none() {
        bail!("give --out FILE.mcap, --foxglove HOST:PORT or both");
    }
    let config = fleet::observe::ObserveConfig {
        fleet: fleet_config_of(&args.common)?.fleet.name,
        zenoh: args.zenoh.setup()?,
        record: args.out.clone(),
        foxglove: args
            .foxglove
            .as_deref()
            .map(crate::host_port::parse_host_port)
            .transpose()?,
        report: args.common.report("observer".into())?,
        configuration: recorded_configuration(&args.common)?,
    };
    fleet::observe::run(config, &shutdown()?)?;
    Ok(())
}

/// Arguments of `omnirange replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The MCAP recording (`omnirange run --record` or `omnirange record`).
    pub recording: PathBuf,
    /// The scenario to replay with (default: the configuration the recording carries).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Or the fleet configuration.
    #[arg(long, conflicts_with = "scenario")]
    pub config: Option<PathBuf>,
    /// Where the replayed map goes (map.png, map.pgm + map.yaml, per robot, run/ reports).
    #[arg(long)]
    pub out: PathBuf,
    /// As fast as the aggregator takes the scans, not with their recorded spacing.
    #[arg(long)]
    pub fast: bool,
}

/// `omnirange replay`.
pub fn replay(args: &ReplayArgs) -> Result<()> {
    let config = match (&args.scenario, &args.config) {
        (Some(path), _) => Some(crate::scenario_file::load(path)?.config()),
        (None, Some(path)) => Some(crate::scenario_file::load_config(path)?),
        (None, None) => None,
    };
    let report = orchestration::replay::run(orchestration::replay::ReplayConfig {
        config,
        recording: args.recording.clone(),
        out_dir: args.out.clone(),
        fast: args.fast,
    })?;
    fleet::files::write_json(&args.out.join("replay.json"), &report)?;
    eprintln!(
        "replayed {} scans ({:.1} s recorded) in {:.1} s: {} merged, {} refused; map in {}",
        report.scans_sent,
        report.recorded_s,
        report.replay_s,
        report.aggregator.scans_merged,
        report.aggregator.scans_refused,
        args.out.display()
    );
    Ok(())
}
