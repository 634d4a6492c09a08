//! The trainer's logic, free of middleware: every frame with its laser sweep adds the pixels
//! inside the laser's free space to the colour histogram (paper §3) and, until the camera is
//! calibrated, pairs scanner hit radii with laser distances. It says what to publish:
//! the first histogram in full after a warm-up, then increments (and the full histogram every few increments
//! for late joiners), and the camera's calibration once enough samples are in — re-fitted every
//! few frames on the latest samples if so configured, as the histogram matures.

use crate::convert::{update_of, wire_of};
use omnicam::Omnicam;
use proto::{CameraCalibration, HistogramUpdate};
use rangefinder::{
    CalibrationError, CalibrationSample, ColourHistogram, HistogramError, LaserScanView, LookupTable, PolarScanner,
    RangeModel, ScanError, ScannerParams, TrainingError, TrainingPixels, fit_alpha, pair_calibration_samples,
};

/// Why the trainer could not use a frame.
#[derive(Debug, thiserror::Error)]
pub enum TrainerError {
    /// Histogram.
    #[error(transparent)]
    Histogram(#[from] HistogramError),
    /// Training pixels.
    #[error(transparent)]
    Training(#[from] TrainingError),
    /// Scanner.
    #[error(transparent)]
    Scan(#[from] ScanError),
    /// Calibration fit.
    #[error("calibration: {0}")]
    Calibration(#[from] CalibrationError),
    /// A `[rangefinder]` setting the experiments have and the fleet's trainer not yet.
    #[error("[rangefinder] {0} is implemented in `eval accuracy` only so far, not in the fleet's trainer")]
    NotInFleet(&'static str),
    /// The frame's rows are padded; the trainer reads tightly packed frames only.
    #[error("frame rows are {stride_bytes} bytes apart; the trainer needs packed rows of {packed_bytes}")]
    Stride {
        /// The frame's row stride.
        stride_bytes: usize,
        /// Bytes of one packed row.
        packed_bytes: usize,
    },
}

/// What the trainer is configured with.
#[derive(Debug, Clone)]
pub struct TrainerSettings {
    /// Fleet name.
    pub fleet: String,
    /// This robot's id.
    pub trainer_id: String,
    /// The id its camera's calibration is published under.
    pub camera_model_id: String,
    /// The histogram's bin layout (colour space, bins per axis).
    pub colour_layout: rangefinder::ColourLayout,
    /// Probability threshold theta.
    pub theta: f64,
    /// Laser free space shrunk by this margin, metres.
    pub margin_m: f64,
    /// Scanner parameters (Table 1).
    pub scanner: ScannerParams,
    /// Full histogram after every this many increments.
    pub full_every: u32,
    /// Frames trained on before the first histogram goes out.
    pub warmup_frames: u32,
    /// Frames of calibration samples before the calibration is fitted (and the window of the
    /// latest frames a re-fit uses).
    pub calibration_frames: u32,
    /// Re-fit the calibration every this many frames after the first fit (0: fit once).
    pub recalibrate_every: u32,
}

/// What to publish after a frame.
#[derive(Debug, Default)]
pub struct TrainerOutput {
    /// Counts added by this frame (absent for the very first histogram, which goes out full).
    pub increment: Option<HistogramUpdate>,
    /// The whole histogram.
    pub full: Option<HistogramUpdate>,
    /// The camera calibration, when it is fitted or re-fitted.
    pub calibration: Option<CameraCalibration>,
    /// Why this frame's calibration step failed (the frame still trained the histogram; the
    /// calibration in use, if any, stays; the fit is tried again on a later frame).
    pub calibration_error: Option<TrainerError>,
}

/// The trainer's state.
#[derive(Debug)]
pub struct TrainerCore {
    settings: TrainerSettings,
    camera: Omnicam,
    training: TrainingPixels,
    histogram: ColourHistogram,
    published: Option<ColourHistogram>,
    increments: u32,
    frames_trained: u32,
    calibration_scanner: PolarScanner,
    /// Calibration samples of the latest `calibration_frames` frames, a batch per frame.
    samples: std::collections::VecDeque<Vec<CalibrationSample>>,
    calibration_frames_seen: u32,
    calibration: Option<CameraCalibration>,
    pixels: Vec<[u8; 3]>,
    radii: Vec<Option<f64>>,
}

impl TrainerCore {
    /// A trainer for a camera (tightly packed RGB8 frames: the trainer's own simulator or
    /// driver; [`TrainerCore::on_frame`] rejects another size).
    pub fn new(settings: TrainerSettings, camera: Omnicam) -> Result<Self, TrainerError> {
        let g = camera.geometry;
        let stride = g.packed_stride_bytes();
        // Calibration scans go out to the rim: the range model is not known yet.
        let calibration_scanner = PolarScanner::to_rim(g, stride, settings.scanner)?;
        Ok(Self {
            training: TrainingPixels::new(&camera, stride, settings.scanner.max_range_m),
            histogram: ColourHistogram::with_layout(settings.colour_layout)?,
            camera,
            published: None,
            increments: 0,
            frames_trained: 0,
            calibration_scanner,
            samples: std::collections::VecDeque::new(),
            calibration_frames_seen: 0,
            calibration: None,
            pixels: Vec::new(),
            radii: Vec::new(),
            settings,
        })
    }

    /// The histogram so far.
    pub fn histogram(&self) -> &ColourHistogram {
        &self.histogram
    }

    /// The whole histogram as last published (for a late joiner's query), if any.
    pub fn latest_full(&self) -> Option<HistogramUpdate> {
        self.published.as_ref().map(|h| self.message(h, true))
    }

    /// The calibration, once fitted.
    pub fn calibration(&self) -> Option<&CameraCalibration> {
        self.calibration.as_ref()
    }

    fn message(&self, h: &ColourHistogram, full: bool) -> HistogramUpdate {
        let s = &self.settings;
        update_of(&s.fleet, &s.trainer_id, &h.to_sparse(), s.theta, full)
    }

    /// Trains on one frame and its laser sweep (taken at the same instant).
    pub fn on_frame(&mut self, frame: &[u8], laser: &LaserScanView<'_>) -> Result<TrainerOutput, TrainerError> {
        let mut out = TrainerOutput::default();
        if self.published.is_some() && (self.calibration.is_none() || self.settings.recalibrate_every > 0) {
            match self.calibrate(frame, laser) {
                Ok(calibration) => out.calibration = calibration,
                Err(e) => out.calibration_error = Some(e),
            }
        }
        self.pixels.clear();
        self.training
            .collect(frame, laser, self.settings.margin_m, &mut self.pixels)?;
        if self.pixels.is_empty() {
            return Ok(out);
        }
        self.histogram.add_pixels(self.pixels.iter().copied());
        self.frames_trained += 1;
        if self.frames_trained < self.settings.warmup_frames {
            return Ok(out);
        }
        match &self.published {
            None => out.full = Some(self.message(&self.histogram, true)),
            Some(published) => {
                let delta = self.histogram.update_since(published)?;
                out.increment = Some(update_of(
                    &self.settings.fleet,
                    &self.settings.trainer_id,
                    &delta,
                    self.settings.theta,
                    false,
                ));
                self.increments += 1;
                if self.increments.is_multiple_of(self.settings.full_every) {
                    out.full = Some(self.message(&self.histogram, true));
                }
            }
        }
        self.published = Some(self.histogram.clone());
        Ok(out)
    }

    /// Pairs the scanner's hit radii (the histogram as published) with the laser's distances;
    /// fits the lookup table after `calibration_frames` frames, then every `recalibrate_every`
    /// frames on the latest `calibration_frames` frames' samples.
    fn calibrate(
        &mut self,
        frame: &[u8],
        laser: &LaserScanView<'_>,
    ) -> Result<Option<CameraCalibration>, TrainerError> {
        let classifier = self.histogram.classifier(self.settings.theta)?;
        self.calibration_scanner
            .hit_radii(frame, &classifier, &mut self.radii)?;
        let p = &self.settings.scanner;
        let mut batch = Vec::new();
        pair_calibration_samples(&self.radii, laser, p.min_range_m, p.max_range_m, &mut batch);
        let window = self.settings.calibration_frames.max(1) as usize;
        self.samples.push_back(batch);
        while self.samples.len() > window {
            self.samples.pop_front();
        }
        self.calibration_frames_seen += 1;
        let seen = self.calibration_frames_seen;
        let first = self.settings.calibration_frames.max(1);
        // The first fit once the window is full (again on every frame until one succeeds),
        // then every `recalibrate_every` frames.
        let due = match (seen.checked_sub(first), self.settings.recalibrate_every) {
            (None, _) => false,
            (Some(_), _) if self.calibration.is_none() => true,
            (Some(after), every) => every > 0 && after.is_multiple_of(every),
        };
        if !due {
            return Ok(None);
        }
        let samples: Vec<CalibrationSample> = self.samples.iter().flatten().copied().collect();
        let table = LookupTable::fit(&samples, self.camera.viewpoint_height_m)?;
        let calibration = CameraCalibration {
            fleet: self.settings.fleet.clone(),
            camera_model_id: self.settings.camera_model_id.clone(),
            version: self.calibration.as_ref().map_or(1, |c| c.version + 1),
            range_model: wire_of(&RangeModel::Lookup(table)),
        };
        self.calibration = Some(calibration.clone());
        Ok(Some(calibration))
    }
}

/// A camera's calibration from its own mirror model (what a maker's calibration sheet gives):
/// a lookup table with a knot every pixel of radius from the self-mask out to 1.5 x
/// `max_range_m` (exact at the knots, linear between them), eq. 6 fitted to the same points
/// beyond them. For rangers whose camera no trainer shares.
pub fn intrinsic_range_model(camera: &Omnicam, max_range_m: f64) -> Result<RangeModel, CalibrationError> {
    let g = camera.geometry;
    let mut samples = Vec::new();
    let mut r = g.self_mask_radius_px + 2.0;
    while r < g.rim_radius_px {
        match camera.floor_distance_m(r) {
            Some(d) if d <= max_range_m * 1.5 => samples.push(CalibrationSample {
                radius_px: r,
                distance_m: d,
            }),
            _ => break,
        }
        r += 1.0;
    }
    let fit = fit_alpha(&samples, camera.viewpoint_height_m)?;
    Ok(RangeModel::Lookup(LookupTable {
        radius_px: samples.iter().map(|s| s.radius_px).collect(),
        distance_m: samples.iter().map(|s| s.distance_m).collect(),
        viewpoint_height_m: camera.viewpoint_height_m,
        alpha_px_per_rad: fit.alpha_px_per_rad,
    }))
}
