//! The ranger's logic: it accepts histogram updates and calibrations (as published by the
//! trainer), and turns each camera frame into a `proto::RangeScan`. Until it has both a
//! histogram and a calibration it produces nothing (and says why).

use crate::convert;

mod learning;
pub mod map_labels;
mod map_pose;
mod map_teacher;
use crate::version_gate::{VersionError, VersionGate, VersionVerdict};
pub use map_teacher::MapTeachingCounts;
use omnicam::{ImageGeometry, PixelFormat};
use proto::{CameraCalibration, FrameHeader, HistogramUpdate, SensorKind};
use rangefinder::response_estimate::ResponseEstimator;
use rangefinder::self_supervision::{FootprintCheck, SelfSupervisedLearner};
use rangefinder::{
    CellBins, ChannelTransfer, ColourHistogram, ColourModel, FreeSpaceClassifier, HistogramError, PolarScanner,
    RangeModel, RangeScan, ScanError, ScannerParams,
};

/// Why the ranger refused an input.
#[derive(Debug, thiserror::Error)]
pub enum RangerError {
    /// A histogram update could not be applied.
    #[error("histogram update version {version}: {source}")]
    Histogram {
        /// The update's version.
        version: u64,
        /// Why.
        source: HistogramError,
    },
    /// An increment arrived before any full histogram.
    #[error("histogram increment version {0} before any full histogram: waiting for a full one")]
    IncrementFirst(u64),
    /// The scanner could not be built or run.
    #[error(transparent)]
    Scan(#[from] ScanError),
    /// The frame is not from this camera.
    #[error(transparent)]
    Frame(#[from] proto::FrameError),
    /// A histogram or calibration version out of bounds (`version_gate`).
    #[error("{what}: {source}")]
    Version {
        /// `histogram` or `calibration`.
        what: &'static str,
        /// Why.
        source: VersionError,
    },
    /// A histogram from a sender or of a layout the fleet configuration does not have.
    #[error("histogram update version {version}: {why}")]
    Source {
        /// The update's version.
        version: u64,
        /// What disagrees with the configuration.
        why: String,
    },
}

impl RangerError {
    /// A short name for counting refusals by reason.
    pub fn reason(&self) -> &'static str {
        match self {
            Self::Histogram { .. } => "histogram",
            Self::IncrementFirst(_) => "increment_first",
            Self::Scan(_) => "scan",
            Self::Frame(_) => "frame",
            Self::Version { .. } => "version",
            Self::Source { .. } => "source",
        }
    }
}

/// What the fleet configuration says a colour model looks like and who sends it
/// (`RangerCore::expect_models`); `None` fields are not checked.
#[derive(Debug, Clone, Default)]
pub struct ExpectedModels {
    /// The trainers' robot ids.
    pub trainers: Option<std::collections::BTreeSet<String>>,
    /// Bins per colour axis.
    pub bins_per_channel: Option<u32>,
    /// The colour spaces the trainer may choose.
    pub colour_spaces: Option<Vec<proto::ColourSpace>>,
}

impl ExpectedModels {
    fn check(&self, update: &HistogramUpdate) -> Result<(), String> {
        if let Some(trainers) = &self.trainers
            && !trainers.contains(&update.trainer_id)
        {
            return Err(format!(
                "sender '{}' is not a trainer of the fleet configuration",
                update.trainer_id
            ));
        }
        if let Some(bins) = self.bins_per_channel
            && update.bins_per_channel != bins
        {
            return Err(format!(
                "{} bins per channel, the fleet configuration has {bins}",
                update.bins_per_channel
            ));
        }
        if let Some(spaces) = &self.colour_spaces
            && !spaces.contains(&update.colour_space)
        {
            return Err(format!(
                "colour space {:?} is not one the fleet configuration allows ({spaces:?})",
                update.colour_space
            ));
        }
        Ok(())
    }
}

/// What the ranger still waits for before it can publish scans.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waiting {
    /// No histogram yet.
    Histogram,
    /// No calibration yet.
    Calibration,
}

/// The ranger's state.
#[derive(Debug)]
pub struct RangerCore {
    robot_id: String,
    geometry: ImageGeometry,
    params: ScannerParams,
    model: Option<ColourModel>,
    classifier: Option<FreeSpaceClassifier>,
    /// The model (or the transfer, or what self-supervision learned) changed since the
    /// classifiers were made: they are made again before the next frame is scanned, once
    /// however many updates came in between.
    classifiers_stale: bool,
    /// Each lookup-table cell's bin, for the model's layout through the transfer.
    cells: Option<CellBins>,
    /// The per-bin decisions the classifier and the gatekeeper were made of.
    made_of: (Option<Vec<bool>>, Option<Vec<bool>>),
    /// Times the classifiers could not be made again from an accepted model (the previous
    /// ones stay in use).
    pub classifier_failures: u64,
    model_range: Option<RangeModel>,
    calibration_version: u64,
    scanner: Option<PolarScanner>,
    /// Row stride the scanner was built for (frames with another stride rebuild it).
    scanner_stride_bytes: usize,
    /// Pixel format the scanner reads (frames in another format rebuild it).
    scanner_format: PixelFormat,
    radii: Vec<Option<f64>>,
    scan: RangeScan,
    seq: u64,
    /// This camera's colours → the trainer camera's (`None`: the same): the estimated gains,
    /// if any, then the declared transfer.
    transfer: Option<ChannelTransfer>,
    /// The transfer the configuration declares (`set_colour_transfer`).
    declared_transfer: Option<ChannelTransfer>,
    /// The estimate of this camera's colour response from its own footprint, if enabled.
    estimator: Option<ResponseEstimator>,
    /// Self-supervision, if enabled, with the classifier that decides what it may learn.
    learner: Option<SelfSupervisedLearner>,
    gatekeeper: Option<FreeSpaceClassifier>,
    /// Competence below which a scan's hits are sent as [`proto::messages::FLAG_HIT_UNTRUSTED`]
    /// (0: never; needs the footprint, [`RangerCore::enable_self_supervision`]).
    competence_threshold: f64,
    /// What the footprint said of the model on the latest frame.
    last_check: Option<FootprintCheck>,
    /// Scans whose hits went out untrusted (competence below the threshold).
    pub scans_untrusted: u64,
    /// Frames self-supervision could not learn from (the scan still went out).
    pub learn_failures: u64,
    /// A frame of another layout as packed RGB8, for self-supervision (reused).
    rgb_scratch: Vec<u8>,
    /// The camera's scene pixels in polar form, made once (a new calibration reuses them).
    polar_pixels: Option<rangefinder::footprint::PolarPixels>,
    /// The aggregator's correction of this robot's odometry into the map frame.
    map_pose: crate::pose_correction::MapPose,
    /// The stamp and odometry pose of the newest frame scanned.
    newest_scan: Option<(u64, pose::Pose2)>,
    /// What the fleet's map teaches, if enabled.
    teacher: Option<map_teacher::MapTeacher>,
    /// Which frames the footprint learns from (at most two a second), and the camera's
    /// nominal frame rate it times them by, where known.
    learning_clock: crate::learning_clock::LearningClock,
    camera_frame_rate_hz: Option<f64>,
    /// Which histogram versions are taken.
    histogram_gate: VersionGate,
    /// Which calibration versions are taken.
    calibration_gate: VersionGate,
    /// What the fleet's colour models look like.
    expected: ExpectedModels,
}

/// Floor pixels of the self-supervision table: every this many pixels per axis.
const SELF_SUPERVISION_PIXEL_STEP: u32 = 2;

impl RangerCore {
    /// A ranger for a camera geometry and scanner parameters. Frames may have any row stride
    /// and pixel format their header names (the scanner is rebuilt when they change; it reads
    /// the pixels in place).
    pub fn new(robot_id: &str, geometry: ImageGeometry, params: ScannerParams) -> Self {
        Self {
            robot_id: robot_id.to_owned(),
            geometry,
            params,
            model: None,
            classifier: None,
            classifiers_stale: false,
            cells: None,
            made_of: (None, None),
            classifier_failures: 0,
            model_range: None,
            calibration_version: 0,
            scanner: None,
            scanner_stride_bytes: geometry.packed_stride_bytes(),
            scanner_format: PixelFormat::Rgb8,
            radii: Vec::new(),
            scan: RangeScan::default(),
            seq: 0,
            transfer: None,
            declared_transfer: None,
            estimator: None,
            learner: None,
            gatekeeper: None,
            competence_threshold: 0.0,
            last_check: None,
            scans_untrusted: 0,
            learn_failures: 0,
            rgb_scratch: Vec::new(),
            polar_pixels: None,
            map_pose: crate::pose_correction::MapPose::default(),
            newest_scan: None,
            teacher: None,
            learning_clock: Default::default(),
            camera_frame_rate_hz: None,
            histogram_gate: VersionGate::default(),
            calibration_gate: VersionGate::default(),
            expected: ExpectedModels::default(),
        }
    }

    /// Maps this camera's colours to those of the camera the histograms are learned through
    /// before classifying (`None`: the same colours).
    pub fn set_colour_transfer(&mut self, transfer: Option<ChannelTransfer>) -> Result<(), RangerError> {
        self.declared_transfer = transfer;
        self.update_transfer();
        self.rebuild_classifiers()
    }

    /// The classifiers made again if anything they are made of changed (before a scan).
    fn refresh_classifiers(&mut self) {
        if self.classifiers_stale && self.rebuild_classifiers().is_err() {
            self.classifier_failures += 1;
        }
    }

    /// The classifier (and self-supervision's gatekeeper) of a model, fused with what this
    /// robot learned itself. A table whose per-bin decisions are those it was last made of is
    /// kept, not made again (most increments move no bin across the rule).
    fn classifiers_of(
        &mut self,
        model: &ColourModel,
    ) -> Result<(FreeSpaceClassifier, Option<FreeSpaceClassifier>), HistogramError> {
        let (layout, transfer) = (model.layout(), self.transfer.as_ref());
        if !self.cells.as_ref().is_some_and(|c| c.fits(layout, transfer)) {
            self.cells = None;
            self.made_of = (None, None);
        }
        let cells = self.cells.get_or_insert_with(|| CellBins::new(layout, transfer));
        let remade =
            |kept: Option<&FreeSpaceClassifier>, made_of: &mut Option<Vec<bool>>, decisions: Vec<bool>| match kept {
                Some(kept) if made_of.as_ref() == Some(&decisions) => Ok(kept.clone()),
                _ => {
                    let classifier = cells.classifier(&decisions)?;
                    *made_of = Some(decisions);
                    Ok::<_, HistogramError>(classifier)
                }
            };
        match self.learner.as_mut().filter(|l| l.learns()) {
            Some(l) => {
                let fused = l.fused(model)?;
                let mut decisions = fused.free_bins()?;
                l.veto(&mut decisions);
                let classifier = remade(self.classifier.as_ref(), &mut self.made_of.0, decisions)?;
                let gatekeeper = match l.gatekeeper_model(&fused) {
                    Some(relaxed) => {
                        let mut decisions = relaxed.free_bins()?;
                        l.veto(&mut decisions);
                        remade(self.gatekeeper.as_ref(), &mut self.made_of.1, decisions)?
                    }
                    None => FreeSpaceClassifier::all_free(),
                };
                Ok((classifier, Some(gatekeeper)))
            }
            None => Ok((
                remade(self.classifier.as_ref(), &mut self.made_of.0, model.free_bins()?)?,
                None,
            )),
        }
    }

    /// Makes the classifiers of the model in use now (an error changes nothing).
    fn rebuild_classifiers(&mut self) -> Result<(), RangerError> {
        let Some(model) = self.model.take() else {
            return Ok(());
        };
        let made = self.classifiers_of(&model).map_err(|source| RangerError::Histogram {
            version: model.floor.version(),
            source,
        });
        self.model = Some(model);
        if made.is_err() {
            // Half made: the decisions noted may not be those of the classifiers kept.
            self.made_of = (None, None);
        }
        let (classifier, gatekeeper) = made?;
        self.classifier = Some(classifier);
        self.gatekeeper = gatekeeper;
        self.classifiers_stale = false;
        Ok(())
    }

    /// Refuses histogram updates that disagree with `expected` (a sender that is not a trainer,
    /// another layout: a 256-bin RGB update would make two 16.7M-bin tables).
    pub fn expect_models(&mut self, expected: ExpectedModels) {
        self.expected = expected;
    }

    /// The histogram version in use (0 before any).
    pub fn histogram_version(&self) -> u64 {
        self.model.as_ref().map_or(0, |m| m.floor.version())
    }

    /// The calibration version in use (0: none yet, or the robot's own).
    pub fn calibration_version(&self) -> u64 {
        self.calibration_version
    }

    /// Image radius of the maximum range under the calibration in use (where scanlines end).
    pub fn max_range_radius_px(&self) -> Option<f64> {
        self.model_range.as_ref().map(|m| m.radius_px(self.params.max_range_m))
    }

    /// What the ranger waits for, if anything.
    pub fn waiting_for(&self) -> Option<Waiting> {
        if self.classifier.is_none() && self.model.is_none() {
            Some(Waiting::Histogram)
        } else if self.scanner.is_none() {
            Some(Waiting::Calibration)
        } else {
            None
        }
    }

    /// The classifier frames are scanned with now (made again first if the model changed).
    pub fn current_classifier(&mut self) -> Option<&FreeSpaceClassifier> {
        self.refresh_classifiers();
        self.classifier.as_ref()
    }

    /// The colour model in use, if any.
    pub fn model(&self) -> Option<&ColourModel> {
        self.model.as_ref()
    }

    /// The scanner parameters in use (N and K as the trainer last published them).
    pub fn scanner_params(&self) -> ScannerParams {
        self.params
    }

    /// Applies a model update: a full model replaces ours if it is newer; an increment decays
    /// ours and adds its counts. The rule and the scanner's N and K become the update's.
    /// Nothing changes if the update is invalid.
    pub fn on_histogram(&mut self, update: &HistogramUpdate) -> Result<(), RangerError> {
        self.expected.check(update).map_err(|why| RangerError::Source {
            version: update.version,
            why,
        })?;
        let current = self.model.as_ref().map(|m| m.floor.version());
        let verdict = self
            .histogram_gate
            .judge(current, update.version, update.full)
            .map_err(|source| RangerError::Version {
                what: "histogram",
                source,
            })?;
        if verdict == VersionVerdict::Stale {
            return Ok(()); // an older or repeated snapshot or increment: keep ours
        }
        let (floor, obstacles) = convert::sparse_of(update);
        let err = |source| RangerError::Histogram {
            version: update.version,
            source,
        };
        let rule = convert::rule_of(update.rule);
        // Checked completely before anything changes; the classifiers are made before the
        // next frame (`refresh_classifiers`), not once per update.
        let full = if update.full {
            let next = ColourModel {
                floor: ColourHistogram::from_sparse(&floor).map_err(err)?,
                obstacles: ColourHistogram::from_sparse(&obstacles).map_err(err)?,
                rule,
            };
            next.free_bins().map_err(err)?;
            Some(next)
        } else {
            let Some(current) = &self.model else {
                return Err(RangerError::IncrementFirst(update.version));
            };
            current
                .check_increment(update.decay, &floor, &obstacles, rule)
                .map_err(err)?;
            None
        };
        let params = ScannerParams {
            nonfree_run: update.nonfree_pixels,
            grouped_free: update.grouped_pixels,
            ..self.params
        };
        if params != self.params
            && let Some(model) = &self.model_range
        {
            self.scanner = Some(self.build_scanner(model, params)?);
        }
        self.params = params;
        match (full, &mut self.model) {
            (Some(next), _) => self.model = Some(next),
            (None, Some(current)) => current
                .apply_increment(update.decay, &floor, &obstacles, rule)
                .map_err(err)?,
            (None, None) => return Err(RangerError::IncrementFirst(update.version)),
        }
        self.classifiers_stale = true;
        Ok(())
    }

    /// Uses a calibration for this camera: builds the scanner out to the maximum range. Returns
    /// false (and changes nothing) for a version older than or equal to the one in use, once
    /// there is one (a late query reply, a repeat).
    pub fn on_calibration(&mut self, calibration: &CameraCalibration) -> Result<bool, RangerError> {
        let current = self.scanner.is_some().then_some(self.calibration_version);
        let verdict = self
            .calibration_gate
            .judge(current, calibration.version, true)
            .map_err(|source| RangerError::Version {
                what: "calibration",
                source,
            })?;
        if verdict == VersionVerdict::Stale {
            return Ok(false);
        }
        let model = convert::range_model_of(&calibration.range_model);
        let scanner = self.build_scanner(&model, self.params)?;
        self.model_range = Some(model);
        self.scanner = Some(scanner);
        self.calibration_version = calibration.version;
        self.rebuild_floor_pixels();
        Ok(true)
    }

    /// Runs the rangefinder on one frame. `Ok(None)` while waiting for a histogram or a
    /// calibration (see [`RangerCore::waiting_for`]).
    pub fn scan_frame(&mut self, header: &FrameHeader, pixels: &[u8]) -> Result<Option<proto::RangeScan>, RangerError> {
        header.check(pixels.len(), self.geometry.width_px, self.geometry.height_px)?;
        self.refresh_classifiers();
        let stride_bytes = header.stride_bytes as usize;
        let format = crate::convert::pixel_format_of(header.pixel_format)?;
        if (stride_bytes, format) != (self.scanner_stride_bytes, self.scanner_format) {
            // A camera driver with padded rows or another layout (checked against the payload
            // above).
            self.scanner_stride_bytes = stride_bytes;
            self.scanner_format = format;
            if let Some(model) = &self.model_range {
                self.scanner = Some(self.build_scanner(model, self.params)?);
            }
        }
        let (Some(classifier), Some(model), Some(scanner)) = (&self.classifier, &self.model_range, &self.scanner)
        else {
            return Ok(None);
        };
        scanner.scan(pixels, classifier, model, &mut self.radii, &mut self.scan)?;
        let mut message = convert::scan_message(
            &self.robot_id,
            self.seq,
            header,
            SensorKind::Omnicam,
            &self.scan,
            self.histogram_version(),
            self.calibration_version,
        );
        self.seq += 1;
        if self.newest_scan.is_none_or(|(at, _)| header.stamp_ns >= at) {
            let [x, y, yaw] = header.odometry_pose;
            self.newest_scan = Some((header.stamp_ns, pose::Pose2::new(x, y, yaw)));
        }
        // The footprint checks the classifier this frame was scanned with, then learns.
        self.learn_from(header, pixels);
        if self.untrusted() {
            convert::untrust_hits(&mut message);
            self.scans_untrusted += 1;
        }
        Ok(Some(message))
    }

    /// The scanner for the current frame layout.
    fn build_scanner(&self, model: &RangeModel, params: ScannerParams) -> Result<PolarScanner, RangerError> {
        let packed = PolarScanner::new(self.geometry, self.geometry.packed_stride_bytes(), model, params)?;
        if (self.scanner_stride_bytes, self.scanner_format) == (packed.stride_bytes(), PixelFormat::Rgb8) {
            return Ok(packed);
        }
        Ok(packed.relaid(self.scanner_stride_bytes, self.scanner_format)?)
    }
}
