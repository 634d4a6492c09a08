//! The middle step of a merge, the one that may run on another thread: a robot's localiser,
//! taken out of its track with the laser scans it has not seen yet ([`Localise`], from
//! `AggregatorState::begin_merge`), adds those and matches the scan ([`Localise::run`]); the
//! [`Localised`] scan goes back to `AggregatorState::end_merge`.

use mapping::matcher::WeightedPoint;
use mapping::{GraphLocaliser, ScanData, ScanLocaliser};
use pose::Pose2;
use std::sync::Arc;

/// How one robot's scans are localised by matching.
#[derive(Debug)]
pub(crate) enum Localiser {
    /// Scan by scan (`scan_matching`, `cooperative_scan_matching`).
    Step(Box<ScanLocaliser>),
    /// With a pose-graph back end (`pose_graph`).
    Graph(Box<GraphLocaliser>),
}

impl Localiser {
    pub(crate) fn add_reference(&mut self, pose: &Pose2, points: &[WeightedPoint]) {
        match self {
            Localiser::Step(l) => l.add_reference(pose, points),
            Localiser::Graph(l) => l.add_reference(pose, points),
        }
    }
}

/// A scan's localisation, taken out of the merging thread's state ([`crate::AggregatorState::begin_merge`]).
#[derive(Debug)]
pub struct Localise {
    pub(crate) localiser: Option<Localiser>,
    pub(crate) pending_reference: Vec<(Pose2, Arc<Vec<WeightedPoint>>)>,
    pub(crate) data: ScanData,
    pub(crate) odometry: Pose2,
    /// Known without matching (ground truth, odometry): nothing to run.
    pub(crate) fixed_pose: Option<Pose2>,
    pub(crate) begin_ns: u64,
}

/// A localised scan, for [`crate::AggregatorState::end_merge`].
#[derive(Debug)]
pub struct Localised {
    pub(crate) localiser: Option<Localiser>,
    pub(crate) data: ScanData,
    pub(crate) pose: Pose2,
    /// Wall time of the steps so far, nanoseconds.
    pub(crate) cost_ns: u64,
}

impl Localise {
    /// Whether running it is worth a thread of its own: it matches (the other modes' pose is
    /// known at once).
    pub fn matches(&self) -> bool {
        self.fixed_pose.is_none()
    }

    /// Adds the laser scans the robot has not seen yet to its matcher and localises the scan.
    pub fn run(mut self) -> Localised {
        let started = std::time::Instant::now();
        let pose = match (self.fixed_pose, &mut self.localiser) {
            (Some(pose), _) => pose,
            (None, Some(localiser)) => {
                for (pose, points) in self.pending_reference.drain(..) {
                    localiser.add_reference(&pose, &points);
                }
                match localiser {
                    Localiser::Step(l) => l.localise(self.odometry, &self.data.points),
                    Localiser::Graph(l) => l.localise(self.odometry, &self.data.points),
                }
            }
            (None, None) => self.odometry,
        };
        Localised {
            localiser: self.localiser,
            data: self.data,
            pose,
            cost_ns: self.begin_ns + started.elapsed().as_nanos() as u64,
        }
    }
}
