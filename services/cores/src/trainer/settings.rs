//! What the trainer is configured with, and how a fleet configuration says it.

use rangefinder::selection::SelectionSettings;
use rangefinder::{ColourLayout, FreeSpaceRule, ScannerParams};

/// What the trainer is configured with.
#[derive(Debug, Clone)]
pub struct TrainerSettings {
    /// Fleet name.
    pub fleet: String,
    /// This robot's id.
    pub trainer_id: String,
    /// The id its camera's calibration is published under.
    pub camera_model_id: String,
    /// The histogram's bin layout (colour space, bins per axis) when the parameters are fixed.
    pub colour_layout: ColourLayout,
    /// The free-space rule when the parameters are fixed.
    pub rule: FreeSpaceRule,
    /// The two-class rule is published only once the obstacle histogram holds this many
    /// pixels; before, the one-class rule at `fallback_theta`.
    pub min_obstacle_pixels: u64,
    /// θ of that fallback (and of a failed selection).
    pub fallback_theta: f64,
    /// Automatic parameters: what to search on the first `warmup_frames` frames (`None`: the
    /// fixed layout and rule above).
    pub auto: Option<SelectionSettings>,
    /// Forgetting: the model is scaled by this before every trained frame adds its pixels
    /// (1: never forget).
    pub decay_per_frame: f64,
    /// Laser free space shrunk by this margin, metres.
    pub margin_m: f64,
    /// Scanner parameters (Table 1).
    pub scanner: ScannerParams,
    /// Full histogram after every this many increments.
    pub full_every: u32,
    /// Frames trained on before the first histogram goes out.
    pub warmup_frames: u32,
    /// Automatic parameters: a provisional selection on this many frames (0: none; used only
    /// from 4 up and below `warmup_frames`).
    pub provisional_frames: u32,
    /// Frames of calibration samples before the calibration is fitted (and the window of the
    /// latest frames a re-fit uses).
    pub calibration_frames: u32,
    /// Re-fit the calibration every this many frames after the first fit (0: fit once).
    pub recalibrate_every: u32,
    /// Run the automatic selection on a thread of its own while frames go on (real-time
    /// pacing: the selection takes seconds and a camera does not wait). Its result is taken on
    /// the first frame after it lands; the frames meanwhile are kept and trained on with the
    /// rest. `false`: the selection runs inside [`TrainerCore::on_frame`](crate::TrainerCore::on_frame) (lock step, tests:
    /// the same frames give the same model).
    pub select_beside: bool,
}

impl TrainerSettings {
    /// The settings a fleet configuration (its `[rangefinder]` and `[fleet]`) gives the
    /// trainer `trainer_id` whose camera's calibration goes out as `camera_model_id`.
    pub fn of_config(
        r: &config::RangefinderConfig,
        f: &config::FleetConfig,
        trainer_id: &str,
        camera_model_id: &str,
    ) -> Self {
        Self {
            fleet: f.name.clone(),
            trainer_id: trainer_id.to_owned(),
            camera_model_id: camera_model_id.to_owned(),
            colour_layout: r.colour_layout(),
            rule: r.rule(),
            min_obstacle_pixels: r.min_obstacle_pixels,
            fallback_theta: r.theta(),
            auto: r.is_auto().then(|| r.selection_settings()),
            decay_per_frame: rangefinder::decay_per_frame(r.half_life_frames),
            margin_m: r.training_margin_m,
            scanner: r.scanner_params(),
            full_every: f.full_histogram_every,
            warmup_frames: f.warmup_frames,
            provisional_frames: f.provisional_frames,
            calibration_frames: f.calibration_frames,
            recalibrate_every: f.recalibrate_every_frames,
            // A real-time camera does not wait for the selection; lock step stays reproducible.
            select_beside: f.pacing == config::Pacing::RealTime,
        }
    }
}
