//! `omnirange summarize`: the summary of a fleet that ran across hosts. Each host's services
//! wrote their reports into that host's `--run-dir`; copied side by side (or, in the
//! network-namespace test, on one disk), `summarize` reads them together and compares what the
//! robots published (their outboxes' counts, robot side) with what the aggregator merged. With
//! `--maps` (the aggregator's `--out`) and a scenario that has a world, the maps and
//! trajectories are judged against the simulator's truth as in `omnirange run`.

use crate::{run_eval, scenario_file};
use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `omnirange summarize`.
#[derive(Debug, Args)]
pub struct SummarizeArgs {
    /// The scenario the fleet ran (its robots are the rows).
    #[arg(long)]
    pub scenario: PathBuf,
    /// A host's run folder with its services' reports (repeatable; each report is taken from the
    /// first folder that has it).
    #[arg(long = "run-dir", required = true)]
    pub run_dirs: Vec<PathBuf>,
    /// The aggregator's map folder (its `--out`): judge the maps against the world's truth.
    #[arg(long)]
    pub maps: Option<PathBuf>,
    /// Where summary.md and summary.json go.
    #[arg(long)]
    pub out: PathBuf,
    /// Use the last status file of a service without a report (a service that was killed).
    #[arg(long)]
    pub partial: bool,
}

/// `omnirange summarize`. Fails (after writing the summary) if a scan was lost.
pub fn run(args: &SummarizeArgs) -> Result<()> {
    let scenario = scenario_file::load(&args.scenario)?;
    for dir in &args.run_dirs {
        if !dir.is_dir() {
            bail!("--run-dir {}: no such folder", dir.display());
        }
    }
    let mut summary =
        orchestration::summary::build_summary(&scenario, &args.run_dirs, 0.0, Vec::new(), args.partial, &[])
            .context("reading the services' reports")?;
    let evaluation = match &args.maps {
        Some(maps) => {
            let evaluation = run_eval::evaluate(scenario, maps)?;
            run_eval::attach(&mut summary, &evaluation);
            Some(evaluation)
        }
        None => None,
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    if let Err(e) = crate::summary_plots::draw(&mut summary, &args.run_dirs, &args.out, evaluation.as_ref()) {
        // The summary is written without them: its figures matter more than its pictures.
        tracing::error!(error = %format!("{e:#}"), "the summary's plots could not be drawn");
    }
    summary.write(&args.out)?;
    eprintln!("{}", summary.markdown());
    if !summary.no_scan_lost {
        bail!(
            "{} scans were lost: see {}",
            summary.scans_lost,
            args.out.join("summary.md").display()
        );
    }
    Ok(())
}
