//! The other shared-memory types: a laser sweep's header (payload: `[f32]` ranges in metres) and
//! the consumer's frame acknowledgement that paces a lock-step simulator. Both are `#[repr(C)]`
//! with explicit iceoryx2 type names; layouts in `proto/README.md`.

#[cfg(feature = "shm")]
use iceoryx2::prelude::ZeroCopySend;

/// Header of one laser sweep (128 bytes); the payload is one `f32` range per beam, metres,
/// `max_range_m` meaning no return.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("omnirange::LaserHeader"))]
#[repr(C)]
pub struct LaserHeader {
    /// Robot id, UTF-8, zero-padded.
    pub robot_id: [u8; 32],
    /// Sweep sequence number; equals the camera frame's `seq` taken at the same instant.
    pub seq: u64,
    /// Capture time, nanoseconds since the UNIX epoch.
    pub stamp_ns: u64,
    /// Bearing of beam 0 in the robot frame, radians.
    pub angle_min_rad: f64,
    /// Bearing step between beams, radians.
    pub angle_increment_rad: f64,
    /// Maximum range, metres.
    pub max_range_m: f64,
    /// Number of beams (payload length).
    pub beams: u32,
    /// Zero.
    pub reserved: u32,
    /// Odometry / INS pose at capture: x m, y m, yaw rad.
    pub odometry_pose: [f64; 3],
    /// Ground-truth pose (simulation); NaN on a real robot.
    pub ground_truth_pose: [f64; 3],
}

/// Why a laser sweep is rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LaserError {
    /// The payload length disagrees with the header.
    #[error("laser payload of {actual} ranges, the header says {beams} beams")]
    Beams {
        /// Ranges received.
        actual: usize,
        /// Beams in the header.
        beams: u32,
    },
    /// A number in the header is not usable.
    #[error("laser header field {field} = {value} is not a finite positive number")]
    Field {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A pose in the header is not finite, partly NaN, or beyond
    /// [`crate::plausible::MAX_POSE_ABS_M`].
    #[error("laser header {field}: {problem}")]
    Pose {
        /// `odometry_pose` or `ground_truth_pose`.
        field: &'static str,
        /// What is wrong.
        problem: String,
    },
}

impl LaserHeader {
    /// Checks the header against the payload.
    pub fn check(&self, payload_len: usize) -> Result<(), LaserError> {
        if payload_len != self.beams as usize {
            return Err(LaserError::Beams {
                actual: payload_len,
                beams: self.beams,
            });
        }
        for (field, value) in [
            ("max_range_m", self.max_range_m),
            ("angle_increment_rad", self.angle_increment_rad),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(LaserError::Field { field, value });
            }
        }
        if !self.angle_min_rad.is_finite() {
            return Err(LaserError::Field {
                field: "angle_min_rad",
                value: self.angle_min_rad,
            });
        }
        if let Some((field, problem)) =
            crate::plausible::header_poses_problem(self.odometry_pose, self.ground_truth_pose)
        {
            return Err(LaserError::Pose { field, problem });
        }
        Ok(())
    }
}

/// A consumer's acknowledgement (16 bytes): "I have consumed everything before `next_seq`".
/// A consumer that has seen no frame yet sends `next_seq = 0` ("send me anything").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("omnirange::FrameAck"))]
#[repr(C)]
pub struct FrameAck {
    /// Random id of the consumer process (a restarted consumer has a new one).
    pub consumer_id: u64,
    /// The next frame sequence number the consumer wants.
    pub next_seq: u64,
}

/// One simulator driver's place on the fleet's simulated clock (48 bytes), for lock step's
/// fleet-wide barrier: the simulated time of the next frame it will send, and
/// [`SimProgress::DONE_NS`] once its route is over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("omnirange::SimProgress"))]
#[repr(C)]
pub struct SimProgress {
    /// The robot driven (zero-padded).
    pub robot_id: [u8; 32],
    /// Simulated time of the next frame to send (every frame before it is acknowledged in lock
    /// step), nanoseconds since the run's start.
    pub next_frame_ns: u64,
    /// Random id of the driver process (a restarted driver has a new one).
    pub driver_id: u64,
}

impl SimProgress {
    /// `next_frame_ns` of a driver whose route is over: nobody waits for it.
    pub const DONE_NS: u64 = u64::MAX;
}

/// Copies an id into a zero-padded 32-byte field (truncating at 32 bytes).
pub fn id_bytes(id: &str) -> [u8; 32] {
    let mut out = [0u8; 32];
    let bytes = id.as_bytes();
    let n = bytes.len().min(32);
    out[..n].copy_from_slice(&bytes[..n]);
    out
}

/// The id in a zero-padded 32-byte field.
pub fn id_of(bytes: &[u8; 32]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(32);
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn layouts_are_fixed() {
        assert_eq!(size_of::<LaserHeader>(), 128);
        assert_eq!(
            [
                offset_of!(LaserHeader, seq),
                offset_of!(LaserHeader, stamp_ns),
                offset_of!(LaserHeader, angle_min_rad),
                offset_of!(LaserHeader, angle_increment_rad),
                offset_of!(LaserHeader, max_range_m),
                offset_of!(LaserHeader, beams),
                offset_of!(LaserHeader, odometry_pose),
                offset_of!(LaserHeader, ground_truth_pose),
            ],
            [32, 40, 48, 56, 64, 72, 80, 104]
        );
        assert_eq!(size_of::<FrameAck>(), 16);
        assert_eq!(size_of::<SimProgress>(), 48, "proto/README.md: the simulated clock");
        assert_eq!(id_of(&id_bytes("t1")), "t1");
    }

    #[test]
    fn a_laser_header_that_disagrees_with_its_payload_is_rejected() {
        let h = LaserHeader {
            beams: 181,
            max_range_m: 20.0,
            angle_increment_rad: 0.017,
            ..LaserHeader::default()
        };
        assert!(h.check(181).is_ok());
        assert!(matches!(
            h.check(180),
            Err(LaserError::Beams {
                actual: 180,
                beams: 181
            })
        ));
        let nan = LaserHeader {
            max_range_m: f64::NAN,
            ..h
        };
        assert!(matches!(
            nan.check(181),
            Err(LaserError::Field {
                field: "max_range_m",
                ..
            })
        ));
    }
}
