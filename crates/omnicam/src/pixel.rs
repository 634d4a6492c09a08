//! The pixel layouts a camera driver may hand over, and how one pixel's RGB is read from each
//! without converting the frame: RGB8, BGR8 (OpenCV), RGBA8, BGRA8 (3 or 4 bytes per pixel, the
//! colour channels in either order) and YUYV 4:2:2 (two pixels in four bytes `Y0 U Y1 V`, the
//! chroma shared by the pair; converted per pixel with ITU-R BT.601 limited range, the V4L2 and
//! UVC-camera default).

use serde::{Deserialize, Serialize};

/// A frame's pixel layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PixelFormat {
    /// R, G, B: 3 bytes.
    Rgb8,
    /// B, G, R: 3 bytes (OpenCV's default).
    Bgr8,
    /// R, G, B, A: 4 bytes.
    Rgba8,
    /// B, G, R, A: 4 bytes.
    Bgra8,
    /// Y0 U Y1 V for each pair of pixels: 2 bytes per pixel, even widths only.
    Yuyv,
}

/// Where one pixel's bytes are, for [`PixelFormat::rgb`]: the offset of its pixel (packed
/// formats) or of its YUYV pair, with the pair's second pixel marked in the top bit.
pub type PixelOffset = u32;

const SECOND_OF_PAIR: u32 = 1 << 31;

impl PixelFormat {
    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Rgb8 | PixelFormat::Bgr8 => 3,
            PixelFormat::Rgba8 | PixelFormat::Bgra8 => 4,
            PixelFormat::Yuyv => 2,
        }
    }

    /// Bytes of one unpadded row of `width_px` pixels.
    pub fn row_bytes(self, width_px: u32) -> usize {
        width_px as usize * self.bytes_per_pixel()
    }

    /// Bytes a frame of `height_px` rows `stride_bytes` apart needs (the last row unpadded).
    pub fn frame_bytes(self, width_px: u32, height_px: u32, stride_bytes: usize) -> usize {
        match height_px {
            0 => 0,
            h => stride_bytes * (h as usize - 1) + self.row_bytes(width_px),
        }
    }

    /// The offset of pixel (`u`, `v`) in a frame with rows `stride_bytes` apart. Frames are
    /// below 2 GiB (the top bit marks a YUYV pair's second pixel).
    pub fn offset(self, u: usize, v: usize, stride_bytes: usize) -> PixelOffset {
        match self {
            PixelFormat::Yuyv => {
                let pair = (v * stride_bytes + (u / 2) * 4) as u32;
                if u % 2 == 1 { pair | SECOND_OF_PAIR } else { pair }
            }
            _ => (v * stride_bytes + u * self.bytes_per_pixel()) as u32,
        }
    }

    /// The pixel's (R, G, B) at `offset` (from [`Self::offset`]).
    #[inline(always)]
    pub fn rgb(self, frame: &[u8], offset: PixelOffset) -> (u8, u8, u8) {
        match self {
            PixelFormat::Rgb8 | PixelFormat::Rgba8 => {
                let o = offset as usize;
                (frame[o], frame[o + 1], frame[o + 2])
            }
            PixelFormat::Bgr8 | PixelFormat::Bgra8 => {
                let o = offset as usize;
                (frame[o + 2], frame[o + 1], frame[o])
            }
            PixelFormat::Yuyv => {
                let (y, u, v) = yuyv_sample(frame, offset);
                yuv_to_rgb(y, u, v)
            }
        }
    }
}

/// The (Y, U, V) of the YUYV pixel at `offset` (from [`PixelFormat::offset`]): its own luma
/// and its pair's chroma.
#[inline(always)]
pub fn yuyv_sample(frame: &[u8], offset: PixelOffset) -> (u8, u8, u8) {
    let pair = (offset & !SECOND_OF_PAIR) as usize;
    let y = frame[pair + if offset & SECOND_OF_PAIR != 0 { 2 } else { 0 }];
    (y, frame[pair + 1], frame[pair + 3])
}

/// ITU-R BT.601 limited range (Y 16–235, U/V 16–240) to RGB8, in integers. Inlined: the
/// scanner calls it per YUYV sample from another crate.
#[inline]
pub fn yuv_to_rgb(y: u8, u: u8, v: u8) -> (u8, u8, u8) {
    let c = 298 * (i32::from(y) - 16);
    let (d, e) = (i32::from(u) - 128, i32::from(v) - 128);
    let clamp = |x: i32| ((x + 128) >> 8).clamp(0, 255) as u8;
    (clamp(c + 409 * e), clamp(c - 100 * d - 208 * e), clamp(c + 516 * d))
}

/// RGB8 to BT.601 limited-range (Y, U, V), rounded: for drivers and tests that make YUYV.
pub fn rgb_to_yuv(r: u8, g: u8, b: u8) -> (u8, u8, u8) {
    let (r, g, b) = (i32::from(r), i32::from(g), i32::from(b));
    let y = ((66 * r + 129 * g + 25 * b + 128) >> 8) + 16;
    let u = ((-38 * r - 74 * g + 112 * b + 128) >> 8) + 128;
    let v = ((112 * r - 94 * g - 18 * b + 128) >> 8) + 128;
    (y.clamp(0, 255) as u8, u.clamp(0, 255) as u8, v.clamp(0, 255) as u8)
}

/// A packed RGB8 frame (`width_px` × `height_px`) in `format` with rows `stride_bytes` apart
/// (padding bytes 0xAB, alpha 255). YUYV shares each pair's chroma: its mean U and V.
pub fn from_rgb8(rgb: &[u8], width_px: u32, height_px: u32, format: PixelFormat, stride_bytes: usize) -> Vec<u8> {
    let (w, h) = (width_px as usize, height_px as usize);
    let mut out = vec![0xAB; format.frame_bytes(width_px, height_px, stride_bytes)];
    for v in 0..h {
        for u in 0..w {
            let i = (v * w + u) * 3;
            let (r, g, b) = (rgb[i], rgb[i + 1], rgb[i + 2]);
            let o = v * stride_bytes + u * format.bytes_per_pixel();
            match format {
                PixelFormat::Rgb8 => out[o..o + 3].copy_from_slice(&[r, g, b]),
                PixelFormat::Bgr8 => out[o..o + 3].copy_from_slice(&[b, g, r]),
                PixelFormat::Rgba8 => out[o..o + 4].copy_from_slice(&[r, g, b, 255]),
                PixelFormat::Bgra8 => out[o..o + 4].copy_from_slice(&[b, g, r, 255]),
                PixelFormat::Yuyv if u % 2 == 0 => {
                    let j = i + if u + 1 < w { 3 } else { 0 };
                    let (y0, u0, v0) = rgb_to_yuv(r, g, b);
                    let (y1, u1, v1) = rgb_to_yuv(rgb[j], rgb[j + 1], rgb[j + 2]);
                    let mean = |a: u8, b: u8| u8::try_from((u16::from(a) + u16::from(b)).div_ceil(2)).unwrap_or(255);
                    out[o..o + 4].copy_from_slice(&[y0, mean(u0, u1), y1, mean(v0, v1)]);
                }
                PixelFormat::Yuyv => {}
            }
        }
    }
    out
}

/// The RGB8 frame a scanner sees in `frame` (any format and stride), packed: what an RGB8
/// camera would have to send for the same scan.
pub fn to_rgb8(frame: &[u8], width_px: u32, height_px: u32, format: PixelFormat, stride_bytes: usize) -> Vec<u8> {
    let mut out = Vec::new();
    to_rgb8_into(frame, width_px, height_px, format, stride_bytes, &mut out);
    out
}

/// [`to_rgb8`] into a buffer the caller keeps (no allocation once it is large enough).
pub fn to_rgb8_into(
    frame: &[u8],
    width_px: u32,
    height_px: u32,
    format: PixelFormat,
    stride_bytes: usize,
    out: &mut Vec<u8>,
) {
    out.clear();
    out.reserve(width_px as usize * height_px as usize * 3);
    for v in 0..height_px as usize {
        for u in 0..width_px as usize {
            let (r, g, b) = format.rgb(frame, format.offset(u, v, stride_bytes));
            out.extend_from_slice(&[r, g, b]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_format_reads_back_the_rgb_it_was_made_from() {
        let (w, h) = (6u32, 3u32);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 37 % 251) as u8).collect();
        for format in [
            PixelFormat::Rgb8,
            PixelFormat::Bgr8,
            PixelFormat::Rgba8,
            PixelFormat::Bgra8,
        ] {
            for stride in [format.row_bytes(w), format.row_bytes(w) + 13] {
                let frame = from_rgb8(&rgb, w, h, format, stride);
                assert_eq!(to_rgb8(&frame, w, h, format, stride), rgb, "{format:?} stride {stride}");
            }
        }
    }

    #[test]
    fn yuyv_keeps_luma_per_pixel_and_grey_exactly() {
        // Grey pixels have neutral chroma: YUYV round-trips them to within one level.
        let grey: Vec<u8> = [16u8, 80, 128, 200, 235, 255].iter().flat_map(|&g| [g, g, g]).collect();
        let frame = from_rgb8(&grey, 6, 1, PixelFormat::Yuyv, 12);
        let back = to_rgb8(&frame, 6, 1, PixelFormat::Yuyv, 12);
        for (a, b) in grey.iter().zip(&back) {
            assert!(a.abs_diff(*b) <= 1, "{grey:?} -> {back:?}");
        }
        // A saturated colour keeps its dominant channel.
        let (r, g, b) = {
            let (y, u, v) = rgb_to_yuv(200, 40, 30);
            yuv_to_rgb(y, u, v)
        };
        assert!(r > 180 && g < 60 && b < 60, "{r} {g} {b}");
        assert_eq!(PixelFormat::Yuyv.offset(3, 2, 100), (200 + 4) | SECOND_OF_PAIR);
    }
}
