//! "Localise this scan": one robot's pose for each of its scans, from its odometry alone or by
//! scan-to-map matching seeded by the odometry increment. Used by the map-building experiment
//! and the fleet's aggregator alike.

use crate::matcher::{MatchOutcome, MatcherConfig, ScanMatcher, WeightedPoint};
use pose::Pose2;
use serde::{Deserialize, Serialize};

/// Scan-matching outcomes of one robot so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MatchCounts {
    /// Matched well: the refined pose was used.
    pub matched: u64,
    /// A poor match: the odometry prediction was kept.
    pub poor: u64,
    /// Nothing to match against yet, or too few points: the prediction was kept.
    pub unmatched: u64,
}

/// Localises one robot's scans by matching each against the map of its earlier scans.
#[derive(Debug)]
pub struct ScanLocaliser {
    matcher: ScanMatcher,
    start: Option<Pose2>,
    last: Option<(Pose2, Pose2)>,
    /// What the matcher did with each scan.
    pub counts: MatchCounts,
}

impl ScanLocaliser {
    /// A localiser whose first scan sits at `start` (the robot's known start pose in the common
    /// frame; `None`: at the first scan's odometry pose).
    pub fn new(config: MatcherConfig, start: Option<Pose2>) -> Self {
        Self {
            matcher: ScanMatcher::new(config),
            start,
            last: None,
            counts: MatchCounts::default(),
        }
    }

    /// The pose of a scan taken where the odometry says `odometry`: the last estimate moved by
    /// the odometry increment since the last scan, refined by matching `points` against the
    /// map so far (kept as predicted when the match is poor or impossible); then the scan joins
    /// the map at that pose.
    pub fn localise(&mut self, odometry: Pose2, points: &[WeightedPoint]) -> Pose2 {
        let predicted = match self.last {
            Some((estimate, last_odometry)) => estimate.compose(&last_odometry.between(&odometry)),
            None => self.start.unwrap_or(odometry),
        };
        let pose = match self.matcher.match_scan(&predicted, points) {
            MatchOutcome::Matched { pose, .. } => {
                self.counts.matched += 1;
                pose
            }
            MatchOutcome::Poor { .. } => {
                self.counts.poor += 1;
                predicted
            }
            MatchOutcome::NoMap | MatchOutcome::TooFewPoints(_) => {
                self.counts.unmatched += 1;
                predicted
            }
        };
        self.matcher.add(&pose, points);
        self.last = Some((pose, odometry));
        pose
    }
}
