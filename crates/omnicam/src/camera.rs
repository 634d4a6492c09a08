//! A complete omnicam: mirror model + image geometry + viewpoint height.

use crate::{CameraModel, ImageGeometry, MirrorModel};
use std::f64::consts::FRAC_PI_2;

/// Why a camera description is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// A parameter is outside its valid range.
    #[error("{field} = {value} is invalid: {expected}")]
    InvalidParameter {
        /// Which parameter.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What would be valid.
        expected: &'static str,
    },
}

/// A downward-looking catadioptric camera with a single effective viewpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Omnicam {
    /// The mirror projection.
    pub model: CameraModel,
    /// Where the mirror lands in the image.
    pub geometry: ImageGeometry,
    /// Height of the effective viewpoint above the floor, metres.
    pub viewpoint_height_m: f64,
}

fn check(field: &'static str, value: f64, ok: bool, expected: &'static str) -> Result<(), CameraError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(CameraError::InvalidParameter { field, value, expected })
    }
}

impl Omnicam {
    /// Checks every parameter and builds the camera.
    pub fn new(model: CameraModel, geometry: ImageGeometry, viewpoint_height_m: f64) -> Result<Self, CameraError> {
        match model {
            CameraModel::Unified(m) => {
                check("xi", m.xi, m.xi > 0.0 && m.xi <= 1.0, "0 < xi <= 1")?;
                check("gamma_px", m.gamma_px, m.gamma_px > 0.0, "> 0")?;
            }
            CameraModel::Equiangular(m) => {
                check("alpha_px_per_rad", m.alpha_px_per_rad, m.alpha_px_per_rad > 0.0, "> 0")?;
            }
        }
        check(
            "viewpoint_height_m",
            viewpoint_height_m,
            viewpoint_height_m > 0.0,
            "> 0",
        )?;
        let width = f64::from(geometry.width_px);
        let height = f64::from(geometry.height_px);
        check("width_px", width, geometry.width_px > 0, ">= 1")?;
        check("height_px", height, geometry.height_px > 0, ">= 1")?;
        let [cu, cv] = geometry.centre_px;
        check("centre_px[0]", cu, (0.0..=width).contains(&cu), "inside the image")?;
        check("centre_px[1]", cv, (0.0..=height).contains(&cv), "inside the image")?;
        let mask = geometry.self_mask_radius_px;
        check("self_mask_radius_px", mask, mask >= 0.0, ">= 0")?;
        let rim = geometry.rim_radius_px;
        check("rim_radius_px", rim, rim > mask, "> self_mask_radius_px")?;
        check(
            "rim_radius_px",
            rim,
            model.beta_rad(rim).is_some(),
            "a radius the mirror model images",
        )?;
        Ok(Self {
            model,
            geometry,
            viewpoint_height_m,
        })
    }

    /// Nadir angle (radians) and robot-frame azimuth of the ray seen at continuous image
    /// coordinates, or `None` outside the mirror or inside the self-mask.
    pub fn ray_of_pixel(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let polar = self.geometry.image_to_polar(u, v);
        if !self.geometry.sees_scene(polar.radius_px) {
            return None;
        }
        Some((self.model.beta_rad(polar.radius_px)?, polar.azimuth_rad))
    }

    /// Horizontal floor distance (metres) seen at an image radius, if that ray hits the floor.
    pub fn floor_distance_m(&self, radius_px: f64) -> Option<f64> {
        let beta = self.model.beta_rad(radius_px)?;
        (beta < FRAC_PI_2).then(|| self.viewpoint_height_m * beta.tan())
    }

    /// Image radius (pixels) at which a floor point `distance_m` away is seen.
    pub fn radius_of_floor_distance_px(&self, distance_m: f64) -> Option<f64> {
        if distance_m.is_nan() || distance_m < 0.0 {
            return None;
        }
        self.model.radius_px((distance_m / self.viewpoint_height_m).atan())
    }

    /// Image coordinates of a floor point given in the robot frame (metres), if it is inside the
    /// mirror rim and outside the self-mask.
    pub fn pixel_of_floor_point(&self, x_m: f64, y_m: f64) -> Option<[f64; 2]> {
        let radius = self.radius_of_floor_distance_px(x_m.hypot(y_m))?;
        if !self.geometry.sees_scene(radius) {
            return None;
        }
        Some(self.geometry.polar_to_image(radius, y_m.atan2(x_m)))
    }

    /// The largest floor distance the camera sees (at the rim, or the horizon if the rim is
    /// above it).
    pub fn max_floor_distance_m(&self) -> f64 {
        self.floor_distance_m(self.geometry.rim_radius_px)
            .unwrap_or(f64::INFINITY)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::UnifiedModel;

    pub(crate) fn test_camera() -> Omnicam {
        Omnicam::new(
            CameraModel::Unified(UnifiedModel {
                xi: 0.9,
                gamma_px: 333.0,
            }),
            ImageGeometry {
                width_px: 1024,
                height_px: 768,
                centre_px: [512.0, 384.0],
                rim_radius_px: 400.0,
                self_mask_radius_px: 40.0,
                flip_lr: false,
            },
            0.931,
        )
        .expect("valid camera")
    }

    #[test]
    fn floor_point_round_trip() {
        let cam = test_camera();
        for &(x, y) in &[(1.0, 0.0), (0.0, 2.0), (-3.0, 1.5), (2.5, -2.5)] {
            let [u, v] = cam.pixel_of_floor_point(x, y).expect("visible");
            let (beta, az) = cam.ray_of_pixel(u, v).expect("in scene");
            let d = cam.viewpoint_height_m * beta.tan();
            assert!((d * az.cos() - x).abs() < 1e-9 && (d * az.sin() - y).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_parameters_are_named() {
        let cam = test_camera();
        let err = Omnicam::new(cam.model, cam.geometry, -1.0).unwrap_err();
        assert!(err.to_string().contains("viewpoint_height_m = -1"), "{err}");
        let bad = CameraModel::Unified(UnifiedModel {
            xi: 1.5,
            gamma_px: 10.0,
        });
        let err = Omnicam::new(bad, cam.geometry, 1.0).unwrap_err();
        assert!(err.to_string().starts_with("xi = 1.5"), "{err}");
        let mut geometry = cam.geometry;
        geometry.rim_radius_px = 10.0;
        let err = Omnicam::new(cam.model, geometry, 1.0).unwrap_err();
        assert!(err.to_string().contains("rim_radius_px"), "{err}");
    }
}
