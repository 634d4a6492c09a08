//! The camera frame header that travels with every frame in shared memory. Its layout is fixed
//! (`#[repr(C)]`, little-endian on every supported host) and documented byte by byte in
//! `proto/README.md` so that a C++ or Python publisher can feed omnirange rangers.

#[cfg(feature = "shm")]
use iceoryx2::prelude::ZeroCopySend;

/// Pixel format code: 8-bit R, G, B, 3 bytes per pixel, rows `stride` bytes apart.
pub const PIXEL_FORMAT_RGB8: u32 = 1;
/// Pixel format code: B, G, R (OpenCV's default), 3 bytes per pixel.
pub const PIXEL_FORMAT_BGR8: u32 = 2;
/// Pixel format code: R, G, B, A, 4 bytes per pixel (alpha ignored).
pub const PIXEL_FORMAT_RGBA8: u32 = 3;
/// Pixel format code: B, G, R, A, 4 bytes per pixel (alpha ignored).
pub const PIXEL_FORMAT_BGRA8: u32 = 4;
/// Pixel format code: YUYV 4:2:2 (`Y0 U Y1 V` per pixel pair, BT.601 limited range), 2 bytes
/// per pixel, even widths only.
pub const PIXEL_FORMAT_YUYV: u32 = 5;

/// Bytes per pixel of a pixel format code, or `None` for a code not defined.
pub fn bytes_per_pixel(pixel_format: u32) -> Option<u32> {
    match pixel_format {
        PIXEL_FORMAT_RGB8 | PIXEL_FORMAT_BGR8 => Some(3),
        PIXEL_FORMAT_RGBA8 | PIXEL_FORMAT_BGRA8 => Some(4),
        PIXEL_FORMAT_YUYV => Some(2),
        _ => None,
    }
}

/// Header of one camera frame (112 bytes), the iceoryx2 user header of the frame service.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("omnirange::FrameHeader"))]
#[repr(C)]
pub struct FrameHeader {
    /// Robot id, UTF-8, zero-padded.
    pub robot_id: [u8; 32],
    /// Frame sequence number (from 0, per robot).
    pub seq: u64,
    /// Capture time, nanoseconds.
    pub stamp_ns: u64,
    /// Width, pixels.
    pub width_px: u32,
    /// Height, pixels.
    pub height_px: u32,
    /// Bytes from one row to the next (>= width × bytes per pixel; any padding).
    pub stride_bytes: u32,
    /// One of the `PIXEL_FORMAT_*` codes (1 RGB8, 2 BGR8, 3 RGBA8, 4 BGRA8, 5 YUYV).
    pub pixel_format: u32,
    /// Odometry / INS pose at capture: x m, y m, yaw rad.
    pub odometry_pose: [f64; 3],
    /// Ground-truth pose (simulation); NaN on a real robot.
    pub ground_truth_pose: [f64; 3],
}

/// Why a frame is rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// Pixel format not supported.
    #[error("pixel format {0} is not supported (1 RGB8, 2 BGR8, 3 RGBA8, 4 BGRA8, 5 YUYV)")]
    PixelFormat(u32),
    /// The stride cannot hold a row.
    #[error("stride {stride} bytes is shorter than a {width}-pixel row of pixel format {pixel_format}")]
    Stride {
        /// Stride.
        stride: u32,
        /// Width.
        width: u32,
        /// Pixel format code.
        pixel_format: u32,
    },
    /// YUYV pairs pixels.
    #[error("a YUYV frame needs an even width, not {0}")]
    OddYuyvWidth(u32),
    /// The payload length disagrees with the header.
    #[error("payload of {actual} bytes, the header's {width}x{height} stride {stride} frame needs {needed}")]
    PayloadSize {
        /// Bytes received.
        actual: usize,
        /// Bytes the header implies.
        needed: usize,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Stride.
        stride: u32,
    },
    /// The frame does not have the size the receiver's camera has.
    #[error("frame is {width}x{height}, this camera is {expected_width}x{expected_height}")]
    Geometry {
        /// Width received.
        width: u32,
        /// Height received.
        height: u32,
        /// Width expected.
        expected_width: u32,
        /// Height expected.
        expected_height: u32,
    },
    /// A pose in the header is not finite, partly NaN, or beyond
    /// [`crate::plausible::MAX_POSE_ABS_M`].
    #[error("{field}: {problem}")]
    Pose {
        /// `odometry_pose` or `ground_truth_pose`.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
}

impl FrameHeader {
    /// A header for an RGB8 frame.
    pub fn rgb8(robot_id: &str, seq: u64, stamp_ns: u64, width_px: u32, height_px: u32) -> Self {
        let mut id = [0u8; 32];
        let bytes = robot_id.as_bytes();
        let n = bytes.len().min(32);
        id[..n].copy_from_slice(&bytes[..n]);
        Self {
            robot_id: id,
            seq,
            stamp_ns,
            width_px,
            height_px,
            stride_bytes: width_px.saturating_mul(3),
            pixel_format: PIXEL_FORMAT_RGB8,
            odometry_pose: [0.0; 3],
            ground_truth_pose: [f64::NAN; 3],
        }
    }

    /// Bytes of pixel data the header implies.
    pub fn payload_bytes(&self) -> usize {
        if self.height_px == 0 {
            return 0;
        }
        let bpp = bytes_per_pixel(self.pixel_format).unwrap_or(3) as usize;
        // Saturating: a forged header's u32 fields must not overflow (it is refused as too big).
        (self.stride_bytes as usize)
            .saturating_mul(self.height_px as usize - 1)
            .saturating_add((self.width_px as usize).saturating_mul(bpp))
    }

    /// The robot id as text (up to the first zero byte).
    pub fn robot_id(&self) -> String {
        let end = self.robot_id.iter().position(|&b| b == 0).unwrap_or(32);
        String::from_utf8_lossy(&self.robot_id[..end]).into_owned()
    }

    /// Checks the header against the payload received and the camera expected.
    pub fn check(&self, payload_len: usize, expected_width: u32, expected_height: u32) -> Result<(), FrameError> {
        let Some(bpp) = bytes_per_pixel(self.pixel_format) else {
            return Err(FrameError::PixelFormat(self.pixel_format));
        };
        if u64::from(self.stride_bytes) < u64::from(self.width_px) * u64::from(bpp) {
            return Err(FrameError::Stride {
                stride: self.stride_bytes,
                width: self.width_px,
                pixel_format: self.pixel_format,
            });
        }
        if self.pixel_format == PIXEL_FORMAT_YUYV && self.width_px % 2 == 1 {
            return Err(FrameError::OddYuyvWidth(self.width_px));
        }
        if (self.width_px, self.height_px) != (expected_width, expected_height) {
            return Err(FrameError::Geometry {
                width: self.width_px,
                height: self.height_px,
                expected_width,
                expected_height,
            });
        }
        if let Some((field, problem)) =
            crate::plausible::header_poses_problem(self.odometry_pose, self.ground_truth_pose)
        {
            return Err(FrameError::Pose { field, problem });
        }
        let needed = self.payload_bytes();
        if payload_len < needed {
            return Err(FrameError::PayloadSize {
                actual: payload_len,
                needed,
                width: self.width_px,
                height: self.height_px,
                stride: self.stride_bytes,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_fixed() {
        assert_eq!(std::mem::size_of::<FrameHeader>(), 112);
        assert_eq!(std::mem::align_of::<FrameHeader>(), 8);
        // The offsets documented in proto/README.md.
        use std::mem::offset_of;
        let offsets = [
            offset_of!(FrameHeader, robot_id),
            offset_of!(FrameHeader, seq),
            offset_of!(FrameHeader, stamp_ns),
            offset_of!(FrameHeader, width_px),
            offset_of!(FrameHeader, height_px),
            offset_of!(FrameHeader, stride_bytes),
            offset_of!(FrameHeader, pixel_format),
            offset_of!(FrameHeader, odometry_pose),
            offset_of!(FrameHeader, ground_truth_pose),
        ];
        assert_eq!(offsets, [0, 32, 40, 48, 52, 56, 60, 64, 88]);
    }

    #[test]
    fn a_header_that_disagrees_with_its_payload_is_rejected() {
        let h = FrameHeader::rgb8("ranger-1", 3, 10, 640, 480);
        assert_eq!(h.robot_id(), "ranger-1");
        assert!(h.check(640 * 480 * 3, 640, 480).is_ok());
        assert!(matches!(
            h.check(640 * 480 * 3 - 1, 640, 480),
            Err(FrameError::PayloadSize { needed: 921_600, .. })
        ));
        assert!(matches!(
            h.check(640 * 480 * 3, 1024, 768),
            Err(FrameError::Geometry { .. })
        ));
        let bad = FrameHeader { stride_bytes: 100, ..h };
        assert!(matches!(
            bad.check(usize::MAX, 640, 480),
            Err(FrameError::Stride { .. })
        ));
        let bad = FrameHeader { pixel_format: 7, ..h };
        assert_eq!(bad.check(640 * 480 * 3, 640, 480), Err(FrameError::PixelFormat(7)));
    }

    #[test]
    fn every_pixel_format_checks_its_own_row_size() {
        let h = FrameHeader::rgb8("r1", 0, 0, 640, 480);
        for (format, bpp) in [
            (PIXEL_FORMAT_RGB8, 3),
            (PIXEL_FORMAT_BGR8, 3),
            (PIXEL_FORMAT_RGBA8, 4),
            (PIXEL_FORMAT_BGRA8, 4),
            (PIXEL_FORMAT_YUYV, 2),
        ] {
            // 64-byte aligned rows: the last row needs no padding.
            let stride = (640 * bpp as u32).div_ceil(64) * 64 + 64;
            let padded = FrameHeader {
                pixel_format: format,
                stride_bytes: stride,
                ..h
            };
            let needed = stride as usize * 479 + 640 * bpp;
            assert_eq!(padded.payload_bytes(), needed);
            assert!(padded.check(needed, 640, 480).is_ok(), "format {format}");
            assert!(padded.check(needed - 1, 640, 480).is_err(), "format {format}");
            let short = FrameHeader {
                stride_bytes: 640 * bpp as u32 - 1,
                ..padded
            };
            assert!(matches!(
                short.check(usize::MAX, 640, 480),
                Err(FrameError::Stride { .. })
            ));
        }
        let odd = FrameHeader {
            pixel_format: PIXEL_FORMAT_YUYV,
            width_px: 641,
            stride_bytes: 1282,
            ..h
        };
        assert_eq!(odd.check(usize::MAX, 641, 480), Err(FrameError::OddYuyvWidth(641)));
    }
}
