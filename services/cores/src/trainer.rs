//! The trainer's logic, free of middleware: every frame with its laser sweep adds the pixels
//! inside the laser's free space to the colour histogram (paper §3) and, until the camera is
//! calibrated, pairs scanner hit radii with laser distances. It says what to publish:
//! the first histogram in full after a warm-up, then increments (and the full histogram every few increments
//! for late joiners), and the camera's calibration once enough samples are in — re-fitted every
//! few frames on the latest samples if so configured, as the histogram matures.
//!
//! With automatic parameters the trainer keeps its first `warmup_frames` frames, runs
//! [`rangefinder::selection::select`] on them (colour space, rule, θ, N, K), trains the chosen
//! model on all of them, fits its calibration at once and publishes both. With
//! `provisional_frames` it does the same on its first few frames before that, a provisional
//! model that lets the camera robots scan from near their start (a robot that drives on
//! unscanned while the trainer chooses starts its map where its odometry has drifted); the
//! full selection's model replaces it, numbered after it. Every trained frame
//! first decays the model (the half-life) and then adds its pixels; an increment carries the
//! decay factor and that frame's counts, so a ranger that applies them holds the trainer's model
//! bin for bin.

mod settings;
pub use settings::TrainerSettings;

use crate::convert::{UpdateMeta, update_of, wire_of};
use crate::learning_clock::LearningClock;
use crate::trainer_selection::{KeptFrame, KeptLaser, SelectionJob, provisional_settings, run_selection};
use omnicam::Omnicam;
use proto::{CameraCalibration, HistogramUpdate};
use rangefinder::selection::{Selection, SelectionError};
use rangefinder::{
    BinSettings, CalibrationBins, CalibrationError, ColourHistogram, ColourModel, FreeSpaceClassifier, FreeSpaceRule,
    HistogramError, LaserScanView, LookupTable, PolarScanner, RangeModel, ScanError, ScannerParams, TrainingError,
    TrainingPixels, intrinsic_tail, pair_calibration_samples,
};
use std::sync::Arc;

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
    /// The automatic selection.
    #[error("automatic parameters: {0}")]
    Selection(#[from] SelectionError),
    /// The thread the automatic selection ran on panicked (a bug).
    #[error("automatic parameters: the selection's thread panicked")]
    SelectionThread,
    /// The frame's layout cannot be read.
    #[error("frame: {0}")]
    Frame(#[from] proto::FrameError),
    /// The frame's rows are padded; [`TrainerCore::on_frame`] reads tightly packed RGB8 only
    /// (`convert::packed_rgb8` turns any layout into that).
    #[error("frame rows are {stride_bytes} bytes apart; the trainer needs packed rows of {packed_bytes}")]
    Stride {
        /// The frame's row stride.
        stride_bytes: usize,
        /// Bytes of one packed row.
        packed_bytes: usize,
    },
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
    /// The automatic selection, on the frame it ran: what it chose, or why it failed (then the
    /// fixed layout and rule are used, or the provisional selection's if that one succeeded).
    pub selection: Option<Result<Selection, TrainerError>>,
    /// The selection and model of this output are the provisional ones (`provisional_frames`).
    pub provisional: bool,
}

/// A trainer's state as it persists it ([`TrainerCore::saved_state`], [`TrainerCore::restore`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainerState {
    /// The model as last published, as a full update (its version included).
    pub published: HistogramUpdate,
    /// The model's own rule.
    pub rule: proto::FreeSpaceRuleWire,
    /// The calibration in use, if fitted.
    pub calibration: Option<CameraCalibration>,
    /// The published model is the provisional one: a restarted trainer still runs the full
    /// selection (on the frames it gets from then on).
    #[serde(default)]
    pub awaiting_selection: bool,
}

/// Distance bins (0.1 m) a first fit needs: half a metre of the band.
const MIN_COVERED_BINS: usize = 5;

/// The trainer's state.
#[derive(Debug)]
pub struct TrainerCore {
    settings: TrainerSettings,
    camera: Omnicam,
    training: TrainingPixels,
    model: ColourModel,
    published: Option<ColourModel>,
    /// Frames (and laser sweeps) kept for the automatic selection, until it runs.
    kept: Option<Vec<KeptFrame>>,
    /// A selection running beside the frames (`select_beside`).
    selecting: Option<SelectionJob>,
    /// How many of the kept frames the model holds (the provisional model's).
    kept_trained: usize,
    increments: u32,
    frames_trained: u32,
    calibration_scanner: PolarScanner,
    /// Calibration samples kept across time in distance bins over the scanner's band.
    bins: CalibrationBins,
    /// The camera's own mirror model: the calibration beyond the sampled band.
    tail: Option<LookupTable>,
    /// Which frames are learned from (every frame counted here is a learning frame).
    clock: LearningClock,
    /// Frames that gave calibration samples, and how many of them since the last fit.
    intakes: u32,
    intakes_since_fit: u32,
    calibration: Option<CameraCalibration>,
    /// The table of `calibration` (what the newest samples are checked against).
    table_in_use: Option<LookupTable>,
    pixels: Vec<[u8; 3]>,
    obstacle_pixels: Vec<[u8; 3]>,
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
            model: ColourModel::new(settings.colour_layout, settings.rule)?,
            camera,
            published: None,
            kept: settings.auto.is_some().then(Vec::new),
            selecting: None,
            kept_trained: 0,
            increments: 0,
            frames_trained: 0,
            calibration_scanner,
            bins: CalibrationBins::new(BinSettings::over(
                settings.scanner.min_range_m,
                settings.scanner.max_range_m,
            )),
            tail: intrinsic_tail(&camera, settings.scanner.max_range_m),
            clock: LearningClock::default(),
            intakes: 0,
            intakes_since_fit: 0,
            calibration: None,
            table_in_use: None,
            pixels: Vec::new(),
            obstacle_pixels: Vec::new(),
            radii: Vec::new(),
            settings,
        })
    }

    /// What a restarted trainer needs to go on where this one stopped: the model as last
    /// published (with its version), the model's own rule (the published one may be the
    /// one-class fallback) and the calibration. `None` before the first publication.
    pub fn saved_state(&self) -> Option<TrainerState> {
        Some(TrainerState {
            published: self.latest_full()?,
            rule: crate::convert::wire_rule(self.published.as_ref()?.rule),
            calibration: self.calibration.clone(),
            awaiting_selection: self.kept.is_some(),
        })
    }

    /// Goes on from a saved state (a restarted trainer): the published model with its version,
    /// its rule and scanner parameters, and the calibration with its version. No warm-up and no
    /// selection run again; the next update is an increment on the restored version.
    pub fn restore(&mut self, state: &TrainerState) -> Result<(), TrainerError> {
        let full = &state.published;
        let (floor, obstacles) = crate::convert::sparse_of(full);
        let model = ColourModel {
            floor: ColourHistogram::from_sparse(&floor)?,
            obstacles: ColourHistogram::from_sparse(&obstacles)?,
            rule: crate::convert::rule_of(state.rule),
        };
        self.settings.scanner.nonfree_run = full.nonfree_pixels;
        self.settings.scanner.grouped_free = full.grouped_pixels;
        let g = self.camera.geometry;
        self.calibration_scanner = PolarScanner::to_rim(g, g.packed_stride_bytes(), self.settings.scanner)?;
        self.published = Some(model.clone());
        self.model = model;
        self.kept = (state.awaiting_selection && self.settings.auto.is_some()).then(Vec::new);
        self.selecting = None;
        self.kept_trained = 0;
        self.calibration = state.calibration.clone();
        self.table_in_use = match state
            .calibration
            .as_ref()
            .map(|c| crate::convert::range_model_of(&c.range_model))
        {
            Some(RangeModel::Lookup(table)) => Some(table),
            _ => None,
        };
        Ok(())
    }

    /// The selection running beside the frames, if one is: `Some(true)` for the provisional one.
    #[cfg(test)]
    pub(crate) fn selection_running(&self) -> Option<bool> {
        self.selecting.as_ref().map(|job| job.provisional)
    }

    /// Frames kept for the automatic selection so far (0 once the full selection is published).
    #[cfg(test)]
    pub(crate) fn frames_kept(&self) -> usize {
        self.kept.as_ref().map_or(0, Vec::len)
    }

    /// Frames trained into the model in use (the kept frames count from their selection on).
    #[cfg(test)]
    pub(crate) fn frames_trained(&self) -> u32 {
        self.frames_trained
    }

    /// The floor histogram so far.
    pub fn histogram(&self) -> &ColourHistogram {
        &self.model.floor
    }

    /// The model so far (histograms and the configured or chosen rule).
    pub fn model(&self) -> &ColourModel {
        &self.model
    }

    /// The rule published: the model's, or the one-class fallback while a two-class model has
    /// too few obstacle pixels.
    pub fn rule_published(&self) -> FreeSpaceRule {
        let s = &self.settings;
        self.model.rule_or_fallback(s.min_obstacle_pixels, s.fallback_theta)
    }

    /// The scanner's parameters (N and K chosen by the selection, if it ran).
    pub fn scanner_params(&self) -> ScannerParams {
        self.settings.scanner
    }

    /// The whole model as last published (for a late joiner's query), if any.
    pub fn latest_full(&self) -> Option<HistogramUpdate> {
        self.published.as_ref().map(|m| self.full_message(m))
    }

    /// The calibration, once fitted.
    pub fn calibration(&self) -> Option<&CameraCalibration> {
        self.calibration.as_ref()
    }

    fn meta(&self, decay: f64, full: bool) -> UpdateMeta<'_> {
        let s = &self.settings;
        UpdateMeta {
            fleet: &s.fleet,
            trainer_id: &s.trainer_id,
            rule: self.rule_published(),
            decay,
            nonfree_grouped: (s.scanner.nonfree_run, s.scanner.grouped_free),
            full,
        }
    }

    fn full_message(&self, m: &ColourModel) -> HistogramUpdate {
        update_of(self.meta(1.0, true), &m.floor.to_sparse(), &m.obstacles.to_sparse())
    }

    /// Trains on one frame and its laser sweep (taken at the same instant, `stamp_ns`) if it
    /// is a learning frame (at most two a second, see [`crate::learning_clock`]: every count
    /// of frames in [`TrainerSettings`] counts learning frames); any other frame gives an
    /// empty output.
    pub fn on_frame(
        &mut self,
        frame: &[u8],
        laser: &LaserScanView<'_>,
        stamp_ns: u64,
    ) -> Result<TrainerOutput, TrainerError> {
        self.on_frame_at(frame, laser, stamp_ns, None)
    }

    /// [`TrainerCore::on_frame`](Self::on_frame) with the frame's odometry pose: the automatic selection then
    /// neither calibrates on nor judges a camera hit the laser sees through when other frames
    /// see it at the same world point (`rangefinder::consistency`; a hedge, a glass pane).
    pub fn on_frame_at(
        &mut self,
        frame: &[u8],
        laser: &LaserScanView<'_>,
        stamp_ns: u64,
        odometry: Option<pose::Pose2>,
    ) -> Result<TrainerOutput, TrainerError> {
        let mut out = TrainerOutput::default();
        if !self.clock.admit(stamp_ns) {
            return Ok(out);
        }
        if self.kept.is_some() {
            self.check_packed(frame)?;
        }
        let most_kept = 2 * self.warmup_len();
        if let Some(kept) = &mut self.kept {
            // While a selection runs beside, frames are kept up to twice the warm-up (a slow
            // selection on a busy host must not hold gigabytes); the rest are not trained on.
            if kept.len() < most_kept || self.selecting.is_none() {
                kept.push(Arc::new((frame.to_vec(), KeptLaser::of(laser, odometry))));
            }
            let kept = kept.len();
            if let Some(job) = self.selecting.take_if(|job| job.is_finished()) {
                let provisional = job.provisional;
                return self.publish_selection(out, job.join(), provisional);
            }
            if self.selecting.is_some() {
                return Ok(out);
            }
            if kept >= self.warmup_len() {
                return self.select(out, false);
            }
            if self.published.is_none() && kept == self.settings.provisional_frames as usize && kept >= 4 {
                return self.select(out, true);
            }
            return Ok(out);
        }
        if self.published.is_some() && (self.calibration.is_none() || self.settings.recalibrate_every > 0) {
            match self.calibrate(frame, laser) {
                Ok(calibration) => out.calibration = calibration,
                Err(e) => out.calibration_error = Some(e),
            }
        }
        if !self.collect(frame, laser)? {
            return Ok(out);
        }
        let decay = self.settings.decay_per_frame;
        self.model.decay(decay);
        let layout = self.model.layout();
        let mut floor_delta = ColourHistogram::with_layout(layout)?;
        floor_delta.add_pixels(self.pixels.iter().copied());
        let mut obstacle_delta = ColourHistogram::with_layout(layout)?;
        obstacle_delta.add_pixels(self.obstacle_pixels.iter().copied());
        self.model.floor.merge(&floor_delta)?;
        self.model.obstacles.merge(&obstacle_delta)?;
        self.frames_trained += 1;
        // The warm-up holds back only the first model: once one is out, every trained frame
        // is published (a ranger that missed one would hold another model).
        if self.published.is_none() && self.frames_trained < self.settings.warmup_frames {
            return Ok(out);
        }
        if self.published.is_none() {
            out.full = Some(self.full_message(&self.model));
        } else {
            let mut floor = floor_delta.to_sparse();
            floor.version = self.model.floor.version();
            out.increment = Some(update_of(self.meta(decay, false), &floor, &obstacle_delta.to_sparse()));
            self.increments += 1;
            if self.increments.is_multiple_of(self.settings.full_every) {
                out.full = Some(self.full_message(&self.model));
            }
        }
        self.published = Some(self.model.clone());
        Ok(out)
    }

    fn check_packed(&self, frame: &[u8]) -> Result<(), TrainerError> {
        let g = self.camera.geometry;
        if frame.len() != g.packed_frame_bytes() {
            return Err(TrainerError::Stride {
                stride_bytes: frame.len() / g.height_px.max(1) as usize,
                packed_bytes: g.packed_stride_bytes(),
            });
        }
        Ok(())
    }

    /// This frame's floor (and, for a two-class model, obstacle) pixels; false if there are
    /// no floor pixels.
    fn collect(&mut self, frame: &[u8], laser: &LaserScanView<'_>) -> Result<bool, TrainerError> {
        let margin_m = self.settings.margin_m;
        self.pixels.clear();
        self.obstacle_pixels.clear();
        self.training.collect(frame, laser, margin_m, &mut self.pixels)?;
        if self.pixels.is_empty() {
            return Ok(false);
        }
        if self.model.uses_obstacles() {
            self.training
                .collect_obstacles(frame, laser, margin_m, &mut self.obstacle_pixels)?;
        }
        Ok(true)
    }

    /// Frames the full selection runs on.
    fn warmup_len(&self) -> usize {
        self.settings.warmup_frames.max(4) as usize
    }

    /// Runs the selection on the kept frames, here or beside (`select_beside`: then its result
    /// is published by a later frame).
    fn select(&mut self, out: TrainerOutput, provisional: bool) -> Result<TrainerOutput, TrainerError> {
        let (Some(kept), Some(auto)) = (&self.kept, &self.settings.auto) else {
            return Ok(out);
        };
        let strictest;
        let auto = if provisional {
            strictest = provisional_settings(auto);
            &strictest
        } else {
            auto
        };
        if self.settings.select_beside {
            self.selecting = Some(SelectionJob::start(
                self.camera,
                kept.clone(),
                auto.clone(),
                provisional,
            ));
            return Ok(out);
        }
        let selected = run_selection(&self.camera, kept, auto);
        self.publish_selection(out, selected, provisional)
    }

    /// Trains the chosen model on all the kept frames, fits the calibration, and publishes
    /// both, numbered after any model published before. A failed selection keeps the model in
    /// use (the provisional one's, or the fixed layout and rule). A provisional run keeps the
    /// frames for the full one.
    fn publish_selection(
        &mut self,
        mut out: TrainerOutput,
        selected: Result<Selection, TrainerError>,
        provisional: bool,
    ) -> Result<TrainerOutput, TrainerError> {
        let Some(kept) = self.kept.take() else {
            return Ok(out);
        };
        let published = self.publish_selected(&kept, selected, &mut out);
        if provisional {
            self.kept_trained = kept.len();
            self.kept = Some(kept);
            out.provisional = true;
        }
        published.map(|()| out)
    }

    fn publish_selected(
        &mut self,
        kept: &[KeptFrame],
        selected: Result<Selection, TrainerError>,
        out: &mut TrainerOutput,
    ) -> Result<(), TrainerError> {
        let mut trained = self.kept_trained;
        match selected {
            Ok(selection) => {
                // A new model: every kept frame goes into it.
                (trained, self.frames_trained) = (0, 0);
                self.model = ColourModel::new(selection.model.layout(), selection.chosen.rule)?;
                self.settings.scanner.nonfree_run = selection.chosen.nonfree_run;
                self.settings.scanner.grouped_free = selection.chosen.grouped_free;
                let g = self.camera.geometry;
                self.calibration_scanner = PolarScanner::to_rim(g, g.packed_stride_bytes(), self.settings.scanner)?;
                out.selection = Some(Ok(selection));
            }
            Err(e) => out.selection = Some(Err(e)),
        }
        for frame in kept.iter().skip(trained) {
            let (rgb, laser) = &**frame;
            if self.collect(rgb, &laser.view())? {
                self.model.floor.add_pixels(self.pixels.iter().copied());
                self.model.obstacles.add_pixels(self.obstacle_pixels.iter().copied());
                self.frames_trained += 1;
            }
        }
        if self.model.floor.total() == 0 {
            return Ok(());
        }
        if let Some(before) = &self.published {
            // Rangers take a full model only if it is newer than theirs.
            self.model.floor.renumber_after(before.floor.version());
        }
        out.full = Some(self.full_message(&self.model));
        self.published = Some(self.model.clone());
        // The calibration of the chosen model on the kept frames, at once (fresh bins: the
        // samples of another model's classifier do not stay).
        let classifier = self.published_classifier()?;
        let s = &self.settings.scanner;
        self.bins = CalibrationBins::new(BinSettings::over(s.min_range_m, s.max_range_m));
        for frame in kept.iter() {
            let (rgb, laser) = &**frame;
            self.add_samples(rgb, &laser.view(), &classifier)?;
        }
        match self.fit() {
            Ok(c) => out.calibration = Some(c),
            Err(e) => out.calibration_error = Some(e),
        }
        Ok(())
    }

    /// Pairs the scanner's hit radii (the histogram as published) with the laser's distances
    /// (learning frames: at most two a second) into the distance bins. The first fit after `calibration_frames`
    /// such frames; then a re-fit when the bins say one is due (coverage grew, the table in use
    /// disagrees with the newest samples, or half the samples are newer than it), at least
    /// `recalibrate_every` such frames after the last (0: fit once).
    fn calibrate(
        &mut self,
        frame: &[u8],
        laser: &LaserScanView<'_>,
    ) -> Result<Option<CameraCalibration>, TrainerError> {
        let classifier = self.published_classifier()?;
        self.add_samples(frame, laser, &classifier)?;
        if self.intakes < self.settings.calibration_frames.max(1) {
            return Ok(None);
        }
        let due = match self.bins.refit_due(MIN_COVERED_BINS) {
            None => false,
            Some(_) if self.calibration.is_none() => true,
            Some(_) => self.settings.recalibrate_every > 0 && self.intakes_since_fit >= self.settings.recalibrate_every,
        };
        if !due {
            return Ok(None);
        }
        self.fit().map(Some)
    }

    /// The classifier of the model as published (its rule may be the one-class fall-back).
    fn published_classifier(&self) -> Result<FreeSpaceClassifier, TrainerError> {
        Ok(ColourModel {
            rule: self.rule_published(),
            ..self.model.clone()
        }
        .classifier()?)
    }

    /// One frame's calibration samples under `classifier` into the window.
    fn add_samples(
        &mut self,
        frame: &[u8],
        laser: &LaserScanView<'_>,
        classifier: &FreeSpaceClassifier,
    ) -> Result<(), TrainerError> {
        self.calibration_scanner.hit_radii(frame, classifier, &mut self.radii)?;
        let p = &self.settings.scanner;
        let mut batch = Vec::new();
        pair_calibration_samples(&self.radii, laser, p.min_range_m, p.max_range_m, &mut batch);
        self.bins.add(&batch, self.table_in_use.as_ref());
        self.intakes += 1;
        self.intakes_since_fit += 1;
        Ok(())
    }

    /// Fits the lookup table on every binned sample, the mirror model beyond them: the next
    /// calibration version.
    fn fit(&mut self) -> Result<CameraCalibration, TrainerError> {
        let table = self.bins.fit(self.camera.viewpoint_height_m, self.tail.as_ref())?;
        self.intakes_since_fit = 0;
        self.table_in_use = Some(table.clone());
        let calibration = CameraCalibration {
            fleet: self.settings.fleet.clone(),
            camera_model_id: self.settings.camera_model_id.clone(),
            version: self.calibration.as_ref().map_or(1, |c| c.version + 1),
            range_model: wire_of(&RangeModel::Lookup(table)),
        };
        self.calibration = Some(calibration.clone());
        Ok(calibration)
    }
}
