//! From configuration to the algorithms' types: a camera section to an [`Omnicam`], a camera to
//! the id its calibration is published under, the rangefinder section to scanner parameters.

use crate::schema::{CameraConfig, RangefinderConfig};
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
    /// The colour histogram's bin layout.
    pub fn colour_layout(&self) -> rangefinder::ColourLayout {
        rangefinder::ColourLayout {
            space: self.colour_space,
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
