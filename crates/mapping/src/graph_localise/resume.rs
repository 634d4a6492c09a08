//! A pose-graph localiser that goes on from where an earlier one stood (issue 29: a restarted
//! aggregator resumes from a snapshot instead of replaying every scan). Everything before the
//! resume is frozen: the earlier scans' points are its frozen map (revisits close against it
//! from the fixed world node), its trajectory marks where frozen submaps were, and the first
//! submap after the resume is anchored where the front end placed its first scan.

use super::GraphLocaliser;
use crate::GraphConfig;
use crate::localise::{ResumePoint, ScanLocaliser};
use crate::matcher::{MatcherConfig, ScanMatcher, WeightedPoint};
use crate::pose_filter::OdometryNoise;
use pose::Pose2;
use std::sync::Arc;

/// Where a robot stood when its localiser's state was taken.
#[derive(Debug, Clone, Copy)]
pub struct LastScan {
    /// The last scan's estimated pose (common frame).
    pub pose: Pose2,
    /// Its odometry pose.
    pub odometry: Pose2,
}

/// A pose-graph robot's own scans as a resume needs them: its frozen map's points and its
/// live scans.
#[derive(Debug, Clone)]
pub struct OwnScans {
    frozen: Arc<Vec<WeightedPoint>>,
    live: Vec<(Pose2, Arc<Vec<WeightedPoint>>)>,
    cell_m: f64,
}

impl OwnScans {
    /// Their points at their poses, one per point cell (what revisits close against).
    pub fn points(self) -> Vec<WeightedPoint> {
        let frozen = self.frozen.iter().map(|p| (p.x_m, p.y_m));
        let live = (self.live.iter()).flat_map(|(pose, points)| points.iter().map(|p| pose.apply(p.x_m, p.y_m)));
        ScanMatcher::binned_points(frozen.chain(live), self.cell_m)
    }
}

impl GraphLocaliser {
    /// Where it stands: the front end's map and counts now, and its own scans to draw into
    /// [`ResumePoint::own_points`] beside ([`OwnScans::points`]: cheap to take, not to draw).
    pub fn resume_parts(&self) -> (ResumePoint, OwnScans) {
        let point = ResumePoint {
            closures: self.closures,
            ..self.front.resume_point()
        };
        let own = OwnScans {
            frozen: Arc::clone(&self.frozen_points),
            live: (self.scans.iter()).map(|s| (s.pose, Arc::clone(&s.points))).collect(),
            cell_m: self.closure_config().point_cell_m,
        };
        (point, own)
    }

    /// [`Self::resume_parts`] drawn at once.
    pub fn resume_point(&self) -> ResumePoint {
        let (mut point, own) = self.resume_parts();
        point.own_points = own.points();
        point
    }

    /// A localiser that goes on from `point` after `last`, after `scans` earlier scans; `path`
    /// is poses along their route (every one, or a sparse sample of them: a new submap near
    /// one of them is a revisit of the frozen part).
    pub fn resumed(
        front_config: MatcherConfig,
        noise: OdometryNoise,
        config: GraphConfig,
        point: &ResumePoint,
        last: LastScan,
        (scans, path): (usize, &[Pose2]),
    ) -> Self {
        let mut localiser = Self::new(front_config, noise, config, None, None);
        localiser.front = ScanLocaliser::fusing(front_config, noise, None).resumed(point, last.pose, last.odometry);
        if !point.own_points.is_empty() {
            let mut map = ScanMatcher::new(localiser.closure_config());
            map.add(&Pose2::new(0.0, 0.0, 0.0), &point.own_points);
            localiser.frozen_map = Some(Arc::new(map));
            localiser.frozen_points = Arc::new(point.own_points.clone());
        }
        for pose in path {
            let cell = localiser.frozen_cell(pose);
            localiser.frozen_cells.insert(cell);
        }
        localiser.frozen_scans = scans;
        localiser.closures = point.closures;
        localiser
    }
}
