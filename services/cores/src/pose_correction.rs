//! A robot's pose in the fleet's map frame (issue 30, deliverable 1's first part): the
//! aggregator says, for each robot's latest merged scan, where it has the robot in the map
//! ([`corrections_due`] → `proto::PoseCorrection`); the robot applies that correction to its
//! odometry since ([`MapPose`]). What a ranger needs to learn from the fleet's map.

use pose::Pose2;
use proto::PoseCorrection;
use std::collections::BTreeMap;

use crate::AggregatorState;

/// The corrections due: one per robot that had a scan merged since its last correction
/// (`published`: per robot, the merged count at its last one, and its sequence number).
pub fn corrections_due(
    state: &AggregatorState,
    fleet: &str,
    published: &mut BTreeMap<String, (u64, u64)>,
) -> Vec<PoseCorrection> {
    let mut due = Vec::new();
    for (id, track) in &state.tracks {
        let (Some(map_pose), Some((odometry, stamp_ns)), Some(&frame_seq)) = (
            track.trajectory.last(),
            track.last_odometry(),
            track.trajectory.frame_seqs().last(),
        ) else {
            continue;
        };
        let (merged_then, seq) = published.entry(id.clone()).or_insert((0, 0));
        if *merged_then == track.merged {
            continue;
        }
        *merged_then = track.merged;
        *seq += 1;
        due.push(PoseCorrection {
            fleet: fleet.to_owned(),
            robot_id: id.clone(),
            seq: *seq,
            frame_seq,
            stamp_ns,
            odometry_pose: [odometry.x_m, odometry.y_m, odometry.yaw_rad],
            map_pose: [map_pose.x_m, map_pose.y_m, map_pose.yaw_rad],
        });
    }
    due
}

/// The transform a correction names: map frame ← the robot's odometry frame
/// (`map_pose ⊕ odometry_pose⁻¹`).
pub fn map_from_odometry(c: &PoseCorrection) -> Pose2 {
    let [ox, oy, oyaw] = c.odometry_pose;
    let [mx, my, myaw] = c.map_pose;
    Pose2::new(mx, my, myaw).compose(&Pose2::new(ox, oy, oyaw).inverse())
}

/// Why a robot did not take a correction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CorrectionRefused {
    /// Meant for another robot.
    #[error("correction for robot '{0}', not this one")]
    OtherRobot(String),
    /// A stamp this robot has not sent yet (from the future, or a forged one).
    #[error("stamp {stamp_ns} ns is newer than this robot's newest frame ({newest_ns} ns)")]
    FromTheFuture {
        /// The correction's stamp.
        stamp_ns: u64,
        /// This robot's newest frame stamp.
        newest_ns: u64,
    },
}

/// A robot's map pose from the latest correction it took and its odometry.
#[derive(Debug, Clone, Default)]
pub struct MapPose {
    /// Map frame ← odometry frame, and the stamp of the scan it came from.
    correction: Option<(Pose2, u64)>,
    /// Corrections taken.
    pub taken: u64,
    /// Corrections refused (another robot's, a stamp never sent).
    pub refused: u64,
    /// Corrections older than the one in use (a late one, a restarted aggregator's replay).
    pub stale: u64,
}

impl MapPose {
    /// The stamp of the scan the correction in use came from (`None`: none taken).
    pub fn stamp_ns(&self) -> Option<u64> {
        self.correction.map(|(_, stamp_ns)| stamp_ns)
    }

    /// Takes `c` if it is `robot_id`'s, for a stamp no newer than `newest_stamp_ns` (the robot's
    /// newest frame) and newer than the correction in use. Returns whether it was taken.
    pub fn offer(
        &mut self,
        c: &PoseCorrection,
        robot_id: &str,
        newest_stamp_ns: u64,
    ) -> Result<bool, CorrectionRefused> {
        let refused = if c.robot_id != robot_id {
            Some(CorrectionRefused::OtherRobot(c.robot_id.clone()))
        } else if c.stamp_ns > newest_stamp_ns {
            Some(CorrectionRefused::FromTheFuture {
                stamp_ns: c.stamp_ns,
                newest_ns: newest_stamp_ns,
            })
        } else {
            None
        };
        if let Some(refused) = refused {
            self.refused += 1;
            return Err(refused);
        }
        if self.correction.is_some_and(|(_, at)| c.stamp_ns <= at) {
            self.stale += 1;
            return Ok(false);
        }
        self.correction = Some((map_from_odometry(c), c.stamp_ns));
        self.taken += 1;
        Ok(true)
    }

    /// The map pose of odometry pose `odometry` (`None`: no correction yet).
    pub fn of(&self, odometry: Pose2) -> Option<Pose2> {
        self.correction.map(|(c, _)| c.compose(&odometry))
    }

    /// How far the correction in use moves the robot's odometry origin, metres (`None`: none).
    pub fn offset_m(&self) -> Option<f64> {
        self.correction.map(|(c, _)| c.x_m.hypot(c.y_m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn correction(robot: &str, stamp_ns: u64, odometry: Pose2, map: Pose2) -> PoseCorrection {
        PoseCorrection {
            fleet: "plant".into(),
            robot_id: robot.into(),
            seq: 1,
            frame_seq: 1,
            stamp_ns,
            odometry_pose: [odometry.x_m, odometry.y_m, odometry.yaw_rad],
            map_pose: [map.x_m, map.y_m, map.yaw_rad],
        }
    }

    #[test]
    fn the_correction_carries_the_odometry_since_into_the_map_frame() {
        // Odometry drifted: it has the robot at (5, 0, 0) where the map has it at (5.2, 0.3, 0.1).
        let (odom_then, map_then) = (Pose2::new(5.0, 0.0, 0.0), Pose2::new(5.2, 0.3, 0.1));
        let mut map_pose = MapPose::default();
        assert_eq!(map_pose.of(odom_then), None);
        assert_eq!(
            map_pose.offer(&correction("r2", 100, odom_then, map_then), "r2", 200),
            Ok(true)
        );
        let at_then = map_pose.of(odom_then).expect("a correction");
        assert!((at_then.x_m - 5.2).abs() < 1e-12 && (at_then.y_m - 0.3).abs() < 1e-12);
        // One metre forward by odometry since: one metre along the map heading (0.1 rad).
        let moved = map_pose.of(Pose2::new(6.0, 0.0, 0.0)).expect("a correction");
        assert!((moved.x_m - (5.2 + 0.1f64.cos())).abs() < 1e-12, "{moved:?}");
        assert!((moved.y_m - (0.3 + 0.1f64.sin())).abs() < 1e-12, "{moved:?}");
        assert!((moved.yaw_rad - 0.1).abs() < 1e-12);
    }

    #[test]
    fn another_robots_a_future_and_an_older_correction_change_nothing() {
        let p = Pose2::new(1.0, 2.0, 0.3);
        let mut map_pose = MapPose::default();
        map_pose.offer(&correction("r2", 100, p, p), "r2", 100).expect("taken");
        let moved = Pose2::new(9.0, 9.0, 1.0);
        assert!(matches!(
            map_pose.offer(&correction("r3", 150, p, moved), "r2", 200),
            Err(CorrectionRefused::OtherRobot(_))
        ));
        assert!(matches!(
            map_pose.offer(&correction("r2", u64::MAX, p, moved), "r2", 200),
            Err(CorrectionRefused::FromTheFuture { .. })
        ));
        assert_eq!(map_pose.offer(&correction("r2", 90, p, moved), "r2", 200), Ok(false));
        assert_eq!((map_pose.taken, map_pose.refused, map_pose.stale), (1, 2, 1));
        assert!(
            map_pose.offset_m().expect("in use") < 1e-12,
            "the first one is still in use"
        );
        let same = map_pose.of(p).expect("in use");
        assert!((same.x_m - p.x_m).abs() < 1e-12 && (same.y_m - p.y_m).abs() < 1e-12);
    }
}
