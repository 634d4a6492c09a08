//! The progress bar of `omnirange run`: simulated time (the slowest driver) and scans merged,
//! read from the services' status files.

use crate::summary::driver_frames;
use fleet::aggregator::AggregatorReport;
use fleet::files::read_json;
use std::path::{Path, PathBuf};
use world::Scenario;

/// The progress bar: simulated time (slowest driver) and scans merged.
#[derive(Debug)]
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    run_dir: PathBuf,
    robots: Vec<String>,
    frame_rate_hz: f64,
}

impl Progress {
    /// A bar over the run's frames (hidden if `show` is false).
    pub fn new(show: bool, scenario: &Scenario, run_dir: &Path) -> Self {
        let sim = world::Simulation::frame_count_of(scenario);
        let bar = show.then(|| {
            let bar = indicatif::ProgressBar::new(sim);
            if let Ok(style) = indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:32}] {msg}") {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        Self {
            bar,
            run_dir: run_dir.to_owned(),
            robots: scenario.robots.iter().map(|r| r.id.clone()).collect(),
            frame_rate_hz: scenario.run.frame_rate_hz,
        }
    }

    /// Reads the status files and redraws.
    pub fn update(&self) {
        let Some(bar) = &self.bar else { return };
        let frames = self
            .robots
            .iter()
            .map(|r| driver_frames(&self.run_dir, r))
            .min()
            .unwrap_or(0);
        let merged =
            read_json::<AggregatorReport>(&self.run_dir.join("aggregator.status.json")).map_or(0, |r| r.scans_merged);
        bar.set_position(frames);
        bar.set_message(format!(
            "sim {:.1} s, {merged} scans merged",
            frames as f64 / self.frame_rate_hz
        ));
    }

    /// Removes the bar.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
