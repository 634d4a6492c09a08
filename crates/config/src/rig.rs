//! From configuration to the algorithms' types: a camera section to an [`Omnicam`], a camera to
//! the id its calibration is published under, the rangefinder section to scanner parameters.

use crate::schema::{CameraConfig, Decision, RangefinderConfig};
use crate::threshold::{TABLE_1_THETA, Threshold};
use omnicam::{CameraModel, ImageGeometry, MirrorModel, Omnicam};
use rangefinder::ScannerParams;

/// Builds the [`Omnicam`] a camera section describes.
pub fn camera_of(c: &CameraConfig) -> Result<Omnicam, omnicam::CameraError> {
    let rim = c.model.radius_px(c.rim_beta_deg.to_radians()).unwrap_or(f64::NAN);
    let geometry = ImageGeometry {
        width_px: c.width_px,
        height_px: c.height_px,
        centre_px: c
            .centre_px
            .unwrap_or([f64::from(c.width_px) / 2.0, f64::from(c.height_px) / 2.0]),
        rim_radius_px: rim,
        self_mask_radius_px: c.self_mask_radius_px,
        flip_lr: c.flip_lr,
    };
    Omnicam::new(c.model, geometry, c.viewpoint_height_m)
}

/// The id a camera's calibration is published under: two robots with equal rigs share it.
/// Example: `omni1024x768-u900-g342-h931`.
pub fn camera_model_id(camera: &Omnicam) -> String {
    let g = camera.geometry;
    let model = match camera.model {
        CameraModel::Unified(m) => format!("u{:.0}-g{:.0}", m.xi * 1000.0, m.gamma_px),
        CameraModel::Equiangular(m) => format!("e{:.0}", m.alpha_px_per_rad * 10.0),
    };
    format!(
        "omni{}x{}-{model}-h{:.0}",
        g.width_px,
        g.height_px,
        camera.viewpoint_height_m * 1000.0
    )
}

impl RangefinderConfig {
    /// Whether the trainer chooses the parameters (`probability_threshold = "auto"`).
    pub fn is_auto(&self) -> bool {
        self.probability_threshold == Threshold::Auto
    }

    /// The fixed θ; under `"auto"` (before a selection is applied) Table 1's factory θ.
    pub fn theta(&self) -> f64 {
        match self.probability_threshold {
            Threshold::Fixed(theta) => theta,
            Threshold::Auto => TABLE_1_THETA,
        }
    }

    /// The free-space rule of a fixed configuration.
    pub fn rule(&self) -> rangefinder::FreeSpaceRule {
        match self.decision {
            Decision::OneClass => rangefinder::FreeSpaceRule::OneClass { theta: self.theta() },
            Decision::TwoClass => rangefinder::FreeSpaceRule::two_class(self.obstacle_prior_ratio),
        }
    }

    /// What `"auto"` searches: the pinned colour space or `auto_colour_spaces`, N and K.
    pub fn selection_settings(&self) -> rangefinder::selection::SelectionSettings {
        rangefinder::selection::SelectionSettings {
            spaces: match self.colour_space {
                Some(space) => vec![space],
                None => self.auto_colour_spaces.clone(),
            },
            bins_per_channel: self.bins_per_channel,
            prior_ratio: self.obstacle_prior_ratio,
            min_obstacle_pixels: self.min_obstacle_pixels,
            margin_m: self.training_margin_m,
            scanner: self.scanner_params(),
            tune_scanner: true,
            light_factors: self.auto_light_factors.clone(),
        }
    }

    /// The rangers' footprint: it learns (`self_supervised`) and checks the model
    /// (`competence_threshold`); `None` when neither is on.
    pub fn self_supervision(&self) -> Option<rangefinder::self_supervision::SelfSupervisionSettings> {
        (self.self_supervised || self.competence_threshold > 0.0).then_some(
            rangefinder::self_supervision::SelfSupervisionSettings {
                footprint: rangefinder::footprint::FootprintSettings {
                    min_age_m: self.self_supervision_min_age_m,
                    max_age_m: 2.0 * self.max_range_m + self.self_supervision_min_age_m,
                    radius_m: self.footprint_radius_m,
                },
                max_share: self.self_supervision_max_share,
                half_life_frames: self.self_supervision_half_life_frames,
                accept_factor: self.self_supervision_accept_factor,
                refresh_every: 4,
                learn: self.self_supervised,
                open_guard_below: self.competence_threshold,
            },
        )
    }

    /// How a ranger estimates its camera's colour response, if it does
    /// (`estimate_colour_response`): from the footprint self-supervision would use.
    pub fn response_estimation(&self) -> Option<rangefinder::response_estimate::ResponseEstimateSettings> {
        self.estimate_colour_response
            .then(|| rangefinder::response_estimate::ResponseEstimateSettings {
                footprint: rangefinder::footprint::FootprintSettings {
                    min_age_m: self.self_supervision_min_age_m,
                    max_age_m: 2.0 * self.max_range_m + self.self_supervision_min_age_m,
                    radius_m: self.footprint_radius_m,
                },
                ..Default::default()
            })
    }

    /// This configuration with a selection's choices fixed in it.
    pub fn with_choice(&self, chosen: &rangefinder::selection::Candidate) -> RangefinderConfig {
        let (decision, theta) = match chosen.rule {
            rangefinder::FreeSpaceRule::OneClass { theta } => (Decision::OneClass, theta),
            rangefinder::FreeSpaceRule::TwoClass { .. } => (Decision::TwoClass, self.theta()),
        };
        RangefinderConfig {
            colour_space: Some(chosen.colour_space),
            decision,
            probability_threshold: Threshold::Fixed(theta),
            nonfree_pixels: chosen.nonfree_run,
            grouped_pixels: chosen.grouped_free,
            ..self.clone()
        }
    }

    /// The colour histogram's bin layout.
    pub fn colour_layout(&self) -> rangefinder::ColourLayout {
        rangefinder::ColourLayout {
            space: self.colour_space.unwrap_or(rangefinder::ColourSpace::Rgb),
            bins_per_channel: self.bins_per_channel,
        }
    }

    /// The polar scanner's parameters (paper Table 1).
    pub fn scanner_params(&self) -> ScannerParams {
        ScannerParams {
            scanlines: self.scanlines,
            nonfree_run: self.nonfree_pixels,
            grouped_free: self.grouped_pixels,
            min_range_m: self.min_range_m,
            max_range_m: self.max_range_m,
            rejection_m: Some(self.rejection_distance_m),
        }
    }
}
