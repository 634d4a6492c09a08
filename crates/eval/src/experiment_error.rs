//! What the experiments share below the accuracy experiment and the automatic selection: why
//! an experiment could not run, and the simulator's laser scan as the rangefinder reads it (a
//! file of their own: the accuracy experiment runs the selection, and the selection returns
//! these errors).

use rangefinder::{CalibrationError, HistogramError, LaserScanView, ScanError, TrainingError};
use world::LaserScan;

/// Why the experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum AccuracyError {
    /// The scenario has no trainer (robot with a laser).
    #[error("the scenario has no trainer robot (role = \"trainer\" with a laser)")]
    NoTrainer,
    /// The named robot does not exist or is not a trainer.
    #[error("robot '{0}' is not a trainer of this scenario")]
    NotATrainer(String),
    /// The automatic selection found no candidate that calibrates.
    #[error("automatic parameters: no colour space, rule and θ could be calibrated on the held-back frames")]
    NoCandidate,
    /// Too few frames for a training segment and an evaluation segment.
    #[error("{frames} frames: need at least 2 (one to train, one to evaluate)")]
    TooFewFrames {
        /// Frames in the run.
        frames: u64,
    },
    /// Rendering failed.
    #[error("rendering frame {frame}")]
    Render {
        /// Frame.
        frame: u64,
        /// Cause.
        source: world::RenderError,
    },
    /// Training failed.
    #[error("training")]
    Training(#[from] TrainingError),
    /// Histogram error.
    #[error("histogram")]
    Histogram(#[from] HistogramError),
    /// Calibration failed.
    #[error("calibration")]
    Calibration(#[from] CalibrationError),
    /// Scanner error.
    #[error("scanner")]
    Scan(#[from] ScanError),
    /// Self-supervision.
    #[error("self-supervision")]
    SelfSupervision(#[from] rangefinder::self_supervision::LearnError),
}

/// A borrowed view of a simulated laser scan.
pub fn laser_view(scan: &LaserScan) -> LaserScanView<'_> {
    LaserScanView {
        angle_min_rad: scan.angle_min_rad,
        angle_increment_rad: scan.angle_increment_rad,
        ranges_m: &scan.ranges_m,
        max_range_m: scan.max_range_m,
    }
}
