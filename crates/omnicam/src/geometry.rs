//! Where the mirror lands in the image: centre, rim, self-mask, orientation.

use serde::{Deserialize, Serialize};

/// The image-side geometry of an omnicam.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageGeometry {
    /// Image width in pixels.
    pub width_px: u32,
    /// Image height in pixels.
    pub height_px: u32,
    /// Image position of the optical axis (pixel-centre coordinates: pixel (0,0) spans 0..1).
    pub centre_px: [f64; 2],
    /// Pixels farther than this from the centre are outside the mirror (black).
    pub rim_radius_px: f64,
    /// Pixels closer than this show the robot itself (masked).
    pub self_mask_radius_px: f64,
    /// Mirror the image left-right (a raw catadioptric image is mirrored).
    pub flip_lr: bool,
}

/// A pixel position in polar form around the image centre, in the robot frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelPolar {
    /// Distance from the image centre in pixels.
    pub radius_px: f64,
    /// Robot-frame azimuth, counter-clockwise from forward, radians.
    pub azimuth_rad: f64,
}

impl ImageGeometry {
    /// Image coordinates (u right, v down; continuous) of a polar position.
    pub fn polar_to_image(&self, radius_px: f64, azimuth_rad: f64) -> [f64; 2] {
        let (sin, cos) = azimuth_rad.sin_cos();
        let du = -radius_px * sin;
        let du = if self.flip_lr { -du } else { du };
        [self.centre_px[0] + du, self.centre_px[1] - radius_px * cos]
    }

    /// Polar position of continuous image coordinates.
    pub fn image_to_polar(&self, u: f64, v: f64) -> PixelPolar {
        let du = u - self.centre_px[0];
        let du = if self.flip_lr { -du } else { du };
        let dv = v - self.centre_px[1];
        PixelPolar {
            radius_px: du.hypot(dv),
            azimuth_rad: (-du).atan2(-dv),
        }
    }

    /// True where a radius shows the scene (inside the rim, outside the self-mask).
    pub fn sees_scene(&self, radius_px: f64) -> bool {
        radius_px <= self.rim_radius_px && radius_px >= self.self_mask_radius_px
    }

    /// Number of pixels in one frame.
    pub fn pixel_count(&self) -> usize {
        self.width_px as usize * self.height_px as usize
    }

    /// Bytes of one RGB8 row without padding.
    pub fn packed_stride_bytes(&self) -> usize {
        self.width_px as usize * crate::RGB_BYTES_PER_PIXEL
    }

    /// Bytes an RGB8 frame with rows `stride_bytes` apart needs (the last row unpadded).
    pub fn frame_bytes(&self, stride_bytes: usize) -> usize {
        match self.height_px {
            0 => 0,
            h => stride_bytes * (h as usize - 1) + self.packed_stride_bytes(),
        }
    }

    /// Bytes of one tightly packed RGB8 frame.
    pub fn packed_frame_bytes(&self) -> usize {
        self.pixel_count() * crate::RGB_BYTES_PER_PIXEL
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geometry(flip_lr: bool) -> ImageGeometry {
        ImageGeometry {
            width_px: 640,
            height_px: 480,
            centre_px: [320.0, 240.0],
            rim_radius_px: 300.0,
            self_mask_radius_px: 30.0,
            flip_lr,
        }
    }

    #[test]
    fn forward_is_up_and_left_is_left() {
        let g = geometry(false);
        let [u, v] = g.polar_to_image(100.0, 0.0);
        assert!((u - 320.0).abs() < 1e-9 && (v - 140.0).abs() < 1e-9);
        let [u, v] = g.polar_to_image(100.0, std::f64::consts::FRAC_PI_2);
        assert!((u - 220.0).abs() < 1e-9 && (v - 240.0).abs() < 1e-9);
        let flipped = geometry(true).polar_to_image(100.0, std::f64::consts::FRAC_PI_2);
        assert!((flipped[0] - 420.0).abs() < 1e-9);
    }

    #[test]
    fn polar_round_trip() {
        for flip in [false, true] {
            let g = geometry(flip);
            for k in 0..36 {
                let az = -3.0 + f64::from(k) * 0.17;
                let [u, v] = g.polar_to_image(123.0, az);
                let p = g.image_to_polar(u, v);
                assert!((p.radius_px - 123.0).abs() < 1e-9);
                assert!((p.azimuth_rad - az).abs() < 1e-9, "{} vs {az}", p.azimuth_rad);
            }
        }
    }
}
