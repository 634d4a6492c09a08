//! Which scans the aggregator merges (issue 13, application-level checks; they hold without
//! authentication too): the robot is in the fleet configuration, the key names the message's
//! robot, the scan is not one already merged (a resend) and not older than the robot's last
//! merged scan (a replay or a reordering), and ground-truth localisation has a ground truth.
//!
//! Order is judged by the scan's capture stamp (`stamp_ns`), not by its sequence numbers: a
//! camera driver or ranger that restarts counts from 0 again, but its clock goes on.

use crate::plausibility::{Implausible, Plausibility};
use config::Localisation;
use pose::Pose2;
use std::collections::BTreeSet;

/// Why the aggregator refused a scan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MergeError {
    /// The key names another robot than the message.
    #[error("scan of robot '{message}' arrived on the key of robot '{key}'")]
    WrongKey {
        /// Robot in the key.
        key: String,
        /// Robot in the message.
        message: String,
    },
    /// The robot is not in the fleet configuration.
    #[error("robot '{robot}' is not in the fleet configuration")]
    UnknownRobot {
        /// Robot.
        robot: String,
    },
    /// This very scan was merged before (same frame and capture stamp).
    #[error("scan of robot '{robot}' for frame {frame_seq} was merged already")]
    Duplicate {
        /// Robot.
        robot: String,
        /// Its frame.
        frame_seq: u64,
    },
    /// Captured before the robot's last merged scan.
    #[error("scan of robot '{robot}' for frame {frame_seq} is {behind_ms} ms older than its last merged scan")]
    OutOfOrder {
        /// Robot.
        robot: String,
        /// Its frame.
        frame_seq: u64,
        /// How much older, milliseconds.
        behind_ms: u64,
    },
    /// Well formed but implausible (`service_cores::plausibility`).
    #[error("scan of robot '{robot}' for frame {frame_seq}: {why}")]
    Implausible {
        /// Robot.
        robot: String,
        /// Its frame.
        frame_seq: u64,
        /// What is implausible.
        why: Implausible,
    },
    /// Ground-truth localisation needs a ground-truth pose.
    #[error("scan {seq} of robot '{robot}' has no ground-truth pose (localisation = ground_truth)")]
    NoGroundTruth {
        /// Robot.
        robot: String,
        /// Scan sequence.
        seq: u64,
    },
}

impl MergeError {
    /// A short name for counting refusals by reason.
    pub fn reason(&self) -> &'static str {
        match self {
            Self::WrongKey { .. } => "wrong_key",
            Self::UnknownRobot { .. } => "unknown_robot",
            Self::Duplicate { .. } => "duplicate",
            Self::OutOfOrder { .. } => "out_of_order",
            Self::NoGroundTruth { .. } => "no_ground_truth",
            Self::Implausible { why, .. } => why.reason(),
        }
    }

    /// A configuration error of the fleet (not a resend, a stray or a forged message).
    pub fn is_configuration_error(&self) -> bool {
        matches!(self, Self::NoGroundTruth { .. })
    }
}

/// What a scan is admitted against: the fleet, its bounds and the receiver's clock.
#[derive(Debug, Clone, Copy)]
pub struct Admission<'a> {
    /// The robots of the fleet configuration (`None`: any robot).
    pub fleet_robots: Option<&'a BTreeSet<String>>,
    /// How the aggregator localises.
    pub localisation: Localisation,
    /// The plausibility bounds.
    pub plausibility: &'a Plausibility,
    /// The receiver's clock, nanoseconds since the UNIX epoch.
    pub now_ns: u64,
}

/// What admission reads of a robot's merged scans so far (its track's, in the aggregator).
#[derive(Debug, Clone, Copy)]
pub struct MergedSoFar<'a> {
    /// The odometry pose and stamp (ns) of the last merged scan.
    pub last_odometry: Option<(Pose2, u64)>,
    /// The capture stamps of the merged scans in memory, oldest first (never decreasing).
    pub stamps_ns: &'a [u64],
    /// Their frame sequence numbers, row by row.
    pub frame_seqs: &'a [u64],
}

/// Checks one scan against the fleet and the robot's merged scans so far (`None`: its first
/// scan).
pub fn admit(
    scan: &proto::RangeScan,
    key_robot: &str,
    track: Option<MergedSoFar<'_>>,
    fleet: &Admission<'_>,
) -> Result<(), MergeError> {
    let (fleet_robots, localisation) = (fleet.fleet_robots, fleet.localisation);
    let robot = || scan.robot_id.clone();
    if key_robot != scan.robot_id {
        return Err(MergeError::WrongKey {
            key: key_robot.to_owned(),
            message: robot(),
        });
    }
    if fleet_robots.is_some_and(|ids| !ids.contains(&scan.robot_id)) {
        return Err(MergeError::UnknownRobot { robot: robot() });
    }
    let known_robot = fleet_robots.is_some_and(|ids| ids.contains(&scan.robot_id));
    let implausible = |why| MergeError::Implausible {
        robot: robot(),
        frame_seq: scan.frame_seq,
        why,
    };
    fleet
        .plausibility
        .check(scan, known_robot, fleet.now_ns)
        .map_err(implausible)?;
    if let Some(track) = track
        && let Some((_, last_ns)) = track.last_odometry
        && scan.stamp_ns <= last_ns
    {
        // Stamps of merged scans never decrease: the ones at or after this stamp are at the end
        // (of the rows in memory: a resend older than them is refused as out of order).
        let (stamps, frames) = (track.stamps_ns, track.frame_seqs);
        let from = stamps.partition_point(|&s| s < scan.stamp_ns);
        let merged_before = (from..stamps.len())
            .take_while(|&i| stamps[i] == scan.stamp_ns)
            .any(|i| frames[i] == scan.frame_seq);
        if merged_before {
            return Err(MergeError::Duplicate {
                robot: robot(),
                frame_seq: scan.frame_seq,
            });
        }
        if scan.stamp_ns < last_ns {
            return Err(MergeError::OutOfOrder {
                robot: robot(),
                frame_seq: scan.frame_seq,
                behind_ms: (last_ns - scan.stamp_ns) / 1_000_000,
            });
        }
    }
    // After the order: a resend of an old scan is a duplicate, not a jump back in time.
    (fleet.plausibility)
        .check_motion(scan, track.and_then(|t| t.last_odometry))
        .map_err(implausible)?;
    if localisation == Localisation::GroundTruth && scan.ground_truth_pose.is_none() {
        return Err(MergeError::NoGroundTruth {
            robot: robot(),
            seq: scan.seq,
        });
    }
    Ok(())
}
