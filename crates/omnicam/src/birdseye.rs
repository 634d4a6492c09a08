//! The bird's-eye view (paper eq. 1-3, after Nayar): an image of the floor around the robot,
//! resampled from the omnicam image assuming nothing stands on the floor.

use crate::{Omnicam, RGB_BYTES_PER_PIXEL};

/// Size and scale of a bird's-eye view. The robot is at the image centre, forward up, left left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BirdsEyeView {
    /// Width and height of the (square) view in pixels.
    pub size_px: u32,
    /// Floor metres per view pixel.
    pub metres_per_px: f64,
}

/// Why a bird's-eye view could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BirdsEyeError {
    /// The source frame buffer does not match the camera geometry.
    #[error(
        "source frame has {actual} bytes, the camera's {width}x{height} RGB8 frame with stride {stride} needs {needed}"
    )]
    SourceSize {
        /// Bytes given.
        actual: usize,
        /// Bytes needed.
        needed: usize,
        /// Camera width in pixels.
        width: u32,
        /// Camera height in pixels.
        height: u32,
        /// Row stride in bytes.
        stride: usize,
    },
    /// The output buffer does not hold `size_px * size_px` RGB8 pixels.
    #[error("output buffer has {actual} bytes, a {size}x{size} RGB8 view needs {needed}")]
    OutputSize {
        /// Bytes given.
        actual: usize,
        /// Bytes needed.
        needed: usize,
        /// View size in pixels.
        size: u32,
    },
    /// The scale is not a positive finite number.
    #[error("metres_per_px = {0} must be > 0")]
    Scale(f64),
}

impl BirdsEyeView {
    /// Robot-frame floor point (metres) at the centre of view pixel (col, row).
    pub fn floor_point_m(&self, col: u32, row: u32) -> (f64, f64) {
        let half = f64::from(self.size_px) / 2.0;
        let x_forward = (half - (f64::from(row) + 0.5)) * self.metres_per_px;
        let y_left = (half - (f64::from(col) + 0.5)) * self.metres_per_px;
        (x_forward, y_left)
    }
}

/// Renders the bird's-eye view of `frame` (RGB8, `stride_bytes` per row) into `out`
/// (`size_px * size_px` RGB8, tightly packed), sampling bilinearly. Floor points the camera
/// does not see (beyond the rim, inside the self-mask) are black.
pub fn birds_eye_view(
    camera: &Omnicam,
    frame: &[u8],
    stride_bytes: usize,
    view: BirdsEyeView,
    out: &mut [u8],
) -> Result<(), BirdsEyeError> {
    let g = camera.geometry;
    let (width, height) = (g.width_px as usize, g.height_px as usize);
    let needed = stride_bytes * (height - 1) + width * RGB_BYTES_PER_PIXEL;
    if stride_bytes < width * RGB_BYTES_PER_PIXEL || frame.len() < needed {
        return Err(BirdsEyeError::SourceSize {
            actual: frame.len(),
            needed,
            width: g.width_px,
            height: g.height_px,
            stride: stride_bytes,
        });
    }
    let out_needed = view.size_px as usize * view.size_px as usize * RGB_BYTES_PER_PIXEL;
    if out.len() != out_needed {
        return Err(BirdsEyeError::OutputSize {
            actual: out.len(),
            needed: out_needed,
            size: view.size_px,
        });
    }
    if view.metres_per_px.is_nan() || view.metres_per_px <= 0.0 || view.metres_per_px.is_infinite() {
        return Err(BirdsEyeError::Scale(view.metres_per_px));
    }
    for row in 0..view.size_px {
        for col in 0..view.size_px {
            let (x, y) = view.floor_point_m(col, row);
            let index = (row as usize * view.size_px as usize + col as usize) * RGB_BYTES_PER_PIXEL;
            let pixel = &mut out[index..index + RGB_BYTES_PER_PIXEL];
            match camera.pixel_of_floor_point(x, y) {
                Some([u, v]) => sample_bilinear(frame, stride_bytes, width, height, u, v, pixel),
                None => pixel.fill(0),
            }
        }
    }
    Ok(())
}

/// Bilinear RGB8 sample at continuous pixel-centre coordinates (pixel (i, j) centred at i+0.5).
fn sample_bilinear(frame: &[u8], stride: usize, width: usize, height: usize, u: f64, v: f64, out: &mut [u8]) {
    let x = (u - 0.5).clamp(0.0, (width - 1) as f64);
    let y = (v - 0.5).clamp(0.0, (height - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |xx: usize, yy: usize, c: usize| f64::from(frame[yy * stride + xx * RGB_BYTES_PER_PIXEL + c]);
    for (c, value) in out.iter_mut().enumerate() {
        let top = at(x0, y0, c) * (1.0 - fx) + at(x1, y0, c) * fx;
        let bottom = at(x0, y1, c) * (1.0 - fx) + at(x1, y1, c) * fx;
        *value = (top * (1.0 - fy) + bottom * fy).round() as u8;
    }
}
