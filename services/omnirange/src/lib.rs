//! The omnirange command line: argument parsing and the subcommands. Each subcommand is a
//! library function so that tests can call it in-process.

pub mod draw;
pub mod eval_cmd;
pub mod render_cmd;
pub mod scenario_file;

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
