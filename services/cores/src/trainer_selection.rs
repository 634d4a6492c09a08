//! The frames the trainer keeps for its automatic selection, and the selection run beside the
//! frames (`TrainerSettings::select_beside`). At 10 Hz real-time pacing the full selection held
//! the trainer's frame loop for about 2.4 s at its 30th frame. The camera's buffer holds four
//! frames, so 9–21 frames and their laser scans were lost in every run of the default fleet.
//! Beside the loop, the frames go on: the provisional model stays in use, later frames are
//! kept, and the chosen model is trained on every kept frame once the selection lands.

use crate::TrainerError;
use omnicam::Omnicam;
use rangefinder::LaserScanView;
use rangefinder::selection::{GROUPED_FREE, NONFREE_RUNS, Selection, SelectionFrame, SelectionSettings, select};
use std::sync::Arc;
use std::thread::JoinHandle;

/// A kept frame (tightly packed RGB8) with its laser sweep; shared with a selection running
/// beside the trainer.
pub(crate) type KeptFrame = Arc<(Vec<u8>, KeptLaser)>;

/// A laser sweep kept with its frame (and where the frame was taken).
#[derive(Debug, Clone)]
pub(crate) struct KeptLaser {
    angle_min_rad: f64,
    angle_increment_rad: f64,
    ranges_m: Vec<f64>,
    max_range_m: f64,
    /// The frame's odometry pose, if the caller gave it.
    odometry: Option<pose::Pose2>,
}

impl KeptLaser {
    pub(crate) fn of(l: &LaserScanView<'_>, odometry: Option<pose::Pose2>) -> Self {
        Self {
            angle_min_rad: l.angle_min_rad,
            angle_increment_rad: l.angle_increment_rad,
            ranges_m: l.ranges_m.to_vec(),
            max_range_m: l.max_range_m,
            odometry,
        }
    }

    pub(crate) fn view(&self) -> LaserScanView<'_> {
        LaserScanView {
            angle_min_rad: self.angle_min_rad,
            angle_increment_rad: self.angle_increment_rad,
            ranges_m: &self.ranges_m,
            max_range_m: self.max_range_m,
        }
    }
}

/// The selection on `frames`, here.
pub(crate) fn run_selection(
    camera: &Omnicam,
    frames: &[KeptFrame],
    auto: &SelectionSettings,
) -> Result<Selection, TrainerError> {
    let frames: Vec<SelectionFrame<'_>> = frames
        .iter()
        .map(|kept| SelectionFrame {
            rgb: &kept.0,
            laser: kept.1.view(),
            pose: kept.1.odometry,
        })
        .collect();
    Ok(select(camera, &frames, auto)?)
}

/// A selection running on a thread of its own (at the background priority).
#[derive(Debug)]
pub(crate) struct SelectionJob {
    /// On the provisional frames (else the full selection).
    pub(crate) provisional: bool,
    job: JoinHandle<Result<Selection, TrainerError>>,
}

impl SelectionJob {
    /// Starts the selection on `frames` (shared, not copied).
    pub(crate) fn start(camera: Omnicam, frames: Vec<KeptFrame>, auto: SelectionSettings, provisional: bool) -> Self {
        let job = crate::background::spawn(move || run_selection(&camera, &frames, &auto));
        Self { provisional, job }
    }

    /// Whether its result is in.
    pub(crate) fn is_finished(&self) -> bool {
        self.job.is_finished()
    }

    /// Its result (waiting for it if it is not in); a selection thread that panicked is a
    /// failed selection: the model in use stays.
    pub(crate) fn join(self) -> Result<Selection, TrainerError> {
        self.job.join().unwrap_or(Err(TrainerError::SelectionThread))
    }
}

/// The provisional selection's settings (`provisional_frames`): colour space and rule chosen
/// as the full selection chooses them, but the false-positive filter is not tuned on so few
/// frames: it is the strictest of the candidates (the longest non-free run and the largest
/// free groups, `selection::NONFREE_RUNS` and `GROUPED_FREE`). The camera robots scan with this
/// model until the full selection replaces it; a laxer filter then read phantom walls into
/// their first corridors (issue 32: seed 6's merged F1 0.769 against 0.873–0.888, ten seeds' worst
/// 0.769 against 0.873, BENCHMARKS.md "The provisional model's filter").
pub(crate) fn provisional_settings(auto: &SelectionSettings) -> SelectionSettings {
    let mut strictest = auto.clone();
    strictest.tune_scanner = false;
    strictest.scanner.nonfree_run = NONFREE_RUNS.into_iter().max().unwrap_or(strictest.scanner.nonfree_run);
    strictest.scanner.grouped_free = GROUPED_FREE.into_iter().max().unwrap_or(strictest.scanner.grouped_free);
    strictest
}
