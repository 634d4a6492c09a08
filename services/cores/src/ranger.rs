//! The ranger's logic: it accepts histogram updates and calibrations (as published by the
//! trainer), and turns each camera frame into a `proto::RangeScan`. Until it has both a
//! histogram and a calibration it produces nothing (and says why).

use crate::convert;
use omnicam::ImageGeometry;
use proto::{CameraCalibration, FrameHeader, HistogramUpdate, SensorKind};
use rangefinder::{
    ColourHistogram, ColourModel, FreeSpaceClassifier, HistogramError, PolarScanner, RangeModel, RangeScan, ScanError,
    ScannerParams,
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
    model_range: Option<RangeModel>,
    calibration_version: u64,
    scanner: Option<PolarScanner>,
    /// Row stride the scanner was built for (frames with another stride rebuild it).
    scanner_stride_bytes: usize,
    radii: Vec<Option<f64>>,
    scan: RangeScan,
    seq: u64,
}

impl RangerCore {
    /// A ranger for a camera geometry and scanner parameters. Frames may have any row stride
    /// their header names (the scanner is rebuilt when it changes).
    pub fn new(robot_id: &str, geometry: ImageGeometry, params: ScannerParams) -> Self {
        Self {
            robot_id: robot_id.to_owned(),
            geometry,
            params,
            model: None,
            classifier: None,
            model_range: None,
            calibration_version: 0,
            scanner: None,
            scanner_stride_bytes: geometry.packed_stride_bytes(),
            radii: Vec::new(),
            scan: RangeScan::default(),
            seq: 0,
        }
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
        if self.classifier.is_none() {
            Some(Waiting::Histogram)
        } else if self.scanner.is_none() {
            Some(Waiting::Calibration)
        } else {
            None
        }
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
        let (floor, obstacles) = convert::sparse_of(update);
        let err = |source| RangerError::Histogram {
            version: update.version,
            source,
        };
        let rule = convert::rule_of(update.rule);
        let next = if update.full {
            if update.version <= self.histogram_version() {
                return Ok(()); // an older or repeated snapshot: keep ours
            }
            ColourModel {
                floor: ColourHistogram::from_sparse(&floor).map_err(err)?,
                obstacles: ColourHistogram::from_sparse(&obstacles).map_err(err)?,
                rule,
            }
        } else {
            let Some(current) = &self.model else {
                return Err(RangerError::IncrementFirst(update.version));
            };
            let mut next = current.clone();
            next.decay(update.decay);
            next.floor.apply_update(&floor).map_err(err)?;
            next.obstacles.apply_update(&obstacles).map_err(err)?;
            next.rule = rule;
            next
        };
        let classifier = next.classifier().map_err(err)?;
        let params = ScannerParams {
            nonfree_run: update.nonfree_pixels,
            grouped_free: update.grouped_pixels,
            ..self.params
        };
        if params != self.params
            && let Some(model) = &self.model_range
        {
            self.scanner = Some(PolarScanner::new(
                self.geometry,
                self.scanner_stride_bytes,
                model,
                params,
            )?);
        }
        self.params = params;
        self.classifier = Some(classifier);
        self.model = Some(next);
        Ok(())
    }

    /// Uses a calibration for this camera: builds the scanner out to the maximum range. Returns
    /// false (and changes nothing) for a version older than or equal to the one in use, once
    /// there is one (a late query reply, a repeat).
    pub fn on_calibration(&mut self, calibration: &CameraCalibration) -> Result<bool, RangerError> {
        if self.scanner.is_some() && calibration.version <= self.calibration_version {
            return Ok(false);
        }
        let model = convert::range_model_of(&calibration.range_model);
        let scanner = PolarScanner::new(self.geometry, self.scanner_stride_bytes, &model, self.params)?;
        self.model_range = Some(model);
        self.scanner = Some(scanner);
        self.calibration_version = calibration.version;
        Ok(true)
    }

    /// Runs the rangefinder on one frame. `Ok(None)` while waiting for a histogram or a
    /// calibration (see [`RangerCore::waiting_for`]).
    pub fn scan_frame(&mut self, header: &FrameHeader, pixels: &[u8]) -> Result<Option<proto::RangeScan>, RangerError> {
        header.check(pixels.len(), self.geometry.width_px, self.geometry.height_px)?;
        let stride_bytes = header.stride_bytes as usize;
        if stride_bytes != self.scanner_stride_bytes
            && let Some(model) = &self.model_range
        {
            // A camera driver with padded rows (checked against the payload above).
            self.scanner = Some(PolarScanner::new(self.geometry, stride_bytes, model, self.params)?);
            self.scanner_stride_bytes = stride_bytes;
        }
        let (Some(classifier), Some(model), Some(scanner)) = (&self.classifier, &self.model_range, &self.scanner)
        else {
            return Ok(None);
        };
        scanner.scan(pixels, classifier, model, &mut self.radii, &mut self.scan)?;
        let message = convert::scan_message(
            &self.robot_id,
            self.seq,
            header,
            SensorKind::Omnicam,
            &self.scan,
            self.histogram_version(),
            self.calibration_version,
        );
        self.seq += 1;
        Ok(Some(message))
    }
}
