//! What a ranger learns of its own camera (beyond the paper, issue 30): the colour response
//! estimated from its floor, self-supervision from its own path, and the competence of its
//! model on the floor it just drove over (`rangefinder::self_supervision`).

use super::{RangerCore, RangerError, SELF_SUPERVISION_PIXEL_STEP};
use crate::convert;
use crate::learning_clock::learning_time_ns;
use proto::FrameHeader;
use rangefinder::FreeSpaceClassifier;
use rangefinder::footprint::{FloorPixelTable, PolarPixels};
use rangefinder::response_estimate::{ResponseEstimate, ResponseEstimateSettings, ResponseEstimator, gain_transfer};
use rangefinder::self_supervision::{SelfSupervisedLearner, SelfSupervisionSettings};

impl RangerCore {
    /// Also estimates this camera's colour response from the floor it drives over and maps
    /// its colours with the estimate before the declared transfer (see
    /// `rangefinder::response_estimate`).
    pub fn enable_response_estimation(&mut self, settings: ResponseEstimateSettings) {
        self.estimator = Some(ResponseEstimator::new(settings));
        self.rebuild_floor_pixels();
    }

    /// The estimated colour response in use, if any.
    pub fn response_estimate(&self) -> Option<ResponseEstimate> {
        self.estimator.as_ref().and_then(ResponseEstimator::estimate)
    }

    /// The transfer in use made again from the estimate and the declared transfer.
    pub(super) fn update_transfer(&mut self) {
        let estimate = self.response_estimate();
        self.transfer = match estimate {
            Some(e) => Some(gain_transfer(e.gains, self.declared_transfer.as_ref())),
            None => self.declared_transfer,
        };
        if let Some(l) = &mut self.learner {
            l.set_transfer(self.transfer);
        }
        self.classifiers_stale = true;
    }

    /// Also learns from the floor this robot drives over (see
    /// `rangefinder::self_supervision`).
    pub fn enable_self_supervision(&mut self, settings: SelfSupervisionSettings) -> Result<(), RangerError> {
        let mut learner = SelfSupervisedLearner::new(settings);
        learner.set_transfer(self.transfer);
        self.learner = Some(learner);
        self.rebuild_floor_pixels();
        self.rebuild_classifiers()
    }

    /// Sends a scan's hits untrusted when the footprint's competence is below `threshold`
    /// (see `rangefinder::self_supervision`; needs [`RangerCore::enable_self_supervision`],
    /// with or without learning). Unknown competence (too little footprint yet, a robot
    /// standing still) trusts the model, as the paper does.
    pub fn set_competence_threshold(&mut self, threshold: f64) {
        self.competence_threshold = if threshold.is_finite() {
            threshold.clamp(0.0, 1.0)
        } else {
            0.0
        };
    }

    /// The competence of the latest frame (`None`: unknown, or no footprint kept).
    pub fn competence(&self) -> Option<f64> {
        self.last_check.and_then(|c| c.competence())
    }

    /// Whether the latest frame's competence is below the threshold (its scan's hits, if any,
    /// went out untrusted).
    pub fn untrusted(&self) -> bool {
        self.competence().is_some_and(|c| c < self.competence_threshold)
    }

    /// Pixels self-supervision has learned (0 without it).
    pub fn pixels_self_learned(&self) -> u64 {
        self.learner.as_ref().map_or(0, |l| l.pixels_learned)
    }

    pub(super) fn rebuild_floor_pixels(&mut self) {
        let Some(model) = &self.model_range else {
            return;
        };
        if self.learner.is_none() && self.estimator.is_none() {
            return;
        }
        // Both read packed RGB8 (any other layout is converted first); the pixels' polar
        // form is made once, a calibration only maps it to the floor again.
        let polar = self.polar_pixels.get_or_insert_with(|| {
            PolarPixels::new(
                self.geometry,
                self.geometry.packed_stride_bytes(),
                SELF_SUPERVISION_PIXEL_STEP,
            )
        });
        let table = FloorPixelTable::of_polar(polar, model, self.params.max_range_m);
        self.set_teaching_pixels(&table);
        if let Some(estimator) = &mut self.estimator {
            estimator.set_floor_pixels(table.clone(), self.params.max_range_m);
        }
        if let Some(learner) = &mut self.learner {
            learner.set_floor_pixels(table, self.params.max_range_m);
        }
    }

    /// The camera's nominal frame rate, frames/s, where known (a simulated camera): the
    /// footprint's learning frames are then timed by frame number, else by the frames' stamps
    /// (see [`crate::learning_clock`]).
    pub fn set_camera_frame_rate(&mut self, camera_frame_rate_hz: Option<f64>) {
        self.camera_frame_rate_hz = camera_frame_rate_hz;
    }

    /// The footprint's step after a scan, on learning frames (at most two a second, see
    /// [`crate::learning_clock`]: every count of frames the learners keep counts these):
    /// check the model on this frame's footprint pixels (the competence), learn them, rebuild
    /// the classifiers when due; and the colour response estimate's. A failure is counted,
    /// never fatal (the scan went out).
    pub(super) fn learn_from(&mut self, header: &FrameHeader, pixels: &[u8]) {
        if self.learner.is_none() && self.estimator.is_none() {
            return;
        }
        let time_ns = learning_time_ns(header.seq, header.stamp_ns, self.camera_frame_rate_hz);
        if !self.learning_clock.admit(time_ns) {
            return;
        }
        // All read packed RGB8: another layout is converted first (one copy, into a scratch
        // buffer taken out for the call and put back).
        let mut scratch = std::mem::take(&mut self.rgb_scratch);
        match convert::packed_rgb8(header, pixels, &mut scratch) {
            Ok(rgb) => self.learn_from_rgb(header, rgb),
            Err(_) => self.learn_failures += 1,
        }
        self.rgb_scratch = scratch;
    }

    fn learn_from_rgb(&mut self, header: &FrameHeader, rgb: &[u8]) {
        let mut estimate_changed = false;
        if let (Some(estimator), Some(model)) = (&mut self.estimator, &self.model) {
            match estimator.observe(rgb, header.odometry_pose) {
                Ok(true) => estimate_changed = estimator.update(&model.floor, self.declared_transfer.as_ref()),
                Ok(false) => {}
                Err(_) => self.learn_failures += 1,
            }
        }
        if let (Some(learner), Some(classifier), Some(model)) = (&mut self.learner, &self.classifier, &self.model) {
            let all_free = FreeSpaceClassifier::all_free();
            let gatekeeper = self.gatekeeper.as_ref().unwrap_or(&all_free);
            match learner.learn(rgb, header.odometry_pose, classifier, gatekeeper, model.layout()) {
                Ok(check) => self.last_check = Some(check),
                Err(_) => {
                    self.last_check = None;
                    self.learn_failures += 1;
                }
            }
            if learner.refresh_due() {
                self.classifiers_stale = true;
            }
        }
        // What the map taught reaches the classifiers at the learner's next refresh (every
        // `refresh_every` frames), not at once: no rebuild of its own.
        self.teach_from_map(header, rgb);
        if estimate_changed {
            self.update_transfer();
        }
    }
}
