//! The omnirange command line: argument parsing and the subcommands. Each subcommand is a
//! library function so that tests can call it in-process.

pub mod draw;
pub mod eval_cmd;
pub mod fleet_cmd;
pub mod fleet_eval;
pub mod fuzz_cmd;
pub mod host_port;
pub mod output;
pub mod record_cmd;
pub mod render_cmd;
pub mod run_eval;
pub mod scenario_file;
pub mod summarize_cmd;
pub mod summary_plots;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::ffi::OsString;

/// A colour-based rangefinder for omnidirectional cameras, run as a multi-robot fleet.
#[derive(Debug, Parser)]
#[command(name = "omnirange", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Render a robot's omnicam frames, bird's-eye views and a top-down world picture to PNG.
    Render(render_cmd::RenderArgs),
    /// Run one of the paper's experiments on a scenario.
    #[command(subcommand)]
    Eval(eval_cmd::EvalCommand),
    /// Run a scenario's whole fleet on this host as real processes (default: scenarios/fleet.toml):
    /// merged map, per-robot maps and summary.md / summary.json in --out.
    Run(fleet_cmd::RunArgs),
    /// Service: one robot's simulator driver (frames and laser over iceoryx2).
    Sim(fleet::spec::SimSpec),
    /// Service: the trainer (histogram and calibration out over zenoh).
    Trainer(fleet::spec::TrainerSpec),
    /// Service: a camera-only robot's rangefinder (scans out over zenoh).
    Ranger(fleet::spec::RangerSpec),
    /// Service: the map aggregator (merged map, map updates and snapshots, map files).
    Aggregator(fleet::spec::AggregatorSpec),
    /// A zenoh router for fleets spread over several hosts.
    Router(fleet_cmd::RouterArgs),
    /// Fuzz the decoders, header checks and configuration loaders (seeded; a panic fails).
    Fuzz(fuzz_cmd::FuzzArgs),
    /// A fleet CA, one TLS certificate per service and the fleet's access control (acl.json).
    Certs(fleet_cmd::CertsArgs),
    /// The summary of a fleet that ran across hosts, from every host's run folder: published
    /// (robot side) against merged.
    Summarize(summarize_cmd::SummarizeArgs),
    /// Service: record every zenoh message of a fleet to MCAP and/or serve a live Foxglove view.
    Record(fleet::spec::RecordSpec),
    /// Send a recording's scans again to a fresh aggregator, which writes the map.
    Replay(record_cmd::ReplayArgs),
}

/// Parses `args` (program name first) and runs the subcommand.
pub fn run_cli<I, T>(args: I) -> Result<()>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(err) if !err.use_stderr() => {
            // --help and --version: clap prints them; not an error.
            err.print()?;
            return Ok(());
        }
        Err(err) => return Err(anyhow::anyhow!("{err}")),
    };
    match cli.command {
        Command::Render(args) => render_cmd::run(&args),
        Command::Eval(command) => eval_cmd::run(&command),
        Command::Run(args) => fleet_cmd::run(&args),
        Command::Sim(args) => fleet_cmd::sim(&args),
        Command::Trainer(args) => fleet_cmd::trainer(&args),
        Command::Ranger(args) => fleet_cmd::ranger(&args),
        Command::Aggregator(args) => fleet_cmd::aggregator(&args),
        Command::Router(args) => fleet_cmd::router(&args),
        Command::Fuzz(args) => fuzz_cmd::run(&args),
        Command::Certs(args) => fleet_cmd::certs(&args),
        Command::Summarize(args) => summarize_cmd::run(&args),
        Command::Record(args) => record_cmd::run(&args),
        Command::Replay(args) => record_cmd::replay(&args),
    }
}

/// Logs to stderr, filtered by `RUST_LOG` (default `info`).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
