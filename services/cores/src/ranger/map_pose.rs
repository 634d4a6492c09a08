//! Where the fleet's map has this robot (issue 30, deliverable 1's first part): the
//! aggregator's pose corrections (`proto::PoseCorrection`), taken only for scans this ranger has
//! sent, applied to its odometry since (`crate::pose_correction::MapPose`).

use super::RangerCore;
use crate::pose_correction::CorrectionRefused;
use pose::Pose2;
use proto::PoseCorrection;

impl RangerCore {
    /// Offers the aggregator's correction: taken if it is this robot's, for a scan no newer than
    /// the newest frame scanned, and newer than the one in use. Returns whether it was taken.
    pub fn offer_pose_correction(&mut self, correction: &PoseCorrection) -> Result<bool, CorrectionRefused> {
        let newest_ns = self.newest_scan.map_or(0, |(at, _)| at);
        self.map_pose.offer(correction, &self.robot_id, newest_ns)
    }

    /// The newest frame's pose in the map frame (`None`: no correction taken yet).
    pub fn map_pose_now(&self) -> Option<Pose2> {
        self.newest_scan.and_then(|(_, odometry)| self.map_pose.of(odometry))
    }

    /// How far the correction in use moves the odometry's origin, metres.
    pub fn map_correction_offset_m(&self) -> Option<f64> {
        self.map_pose.offset_m()
    }

    /// The stamp of the newest of this robot's scans the aggregator's correction in use is for
    /// (`None`: none taken yet).
    pub fn map_pose_stamp_ns(&self) -> Option<u64> {
        self.map_pose.stamp_ns()
    }

    /// Corrections taken, refused and stale so far.
    pub fn pose_correction_counts(&self) -> (u64, u64, u64) {
        (self.map_pose.taken, self.map_pose.refused, self.map_pose.stale)
    }
}
