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
        let Self {
            matcher,
            start,
            last,
            counts,
        } = self;
        step(matcher, *start, last, counts, odometry, points)
    }

    /// [`ScanLocaliser::localise`] against a map shared with other robots (`shared`; this
    /// localiser's own map stays unused).
    pub fn localise_on(&mut self, shared: &mut ScanMatcher, odometry: Pose2, points: &[WeightedPoint]) -> Pose2 {
        step(shared, self.start, &mut self.last, &mut self.counts, odometry, points)
    }
}

fn step(
    matcher: &mut ScanMatcher,
    start: Option<Pose2>,
    last: &mut Option<(Pose2, Pose2)>,
    counts: &mut MatchCounts,
    odometry: Pose2,
    points: &[WeightedPoint],
) -> Pose2 {
    let predicted = match *last {
        Some((estimate, last_odometry)) => estimate.compose(&last_odometry.between(&odometry)),
        None => start.unwrap_or(odometry),
    };
    let pose = match matcher.match_scan(&predicted, points) {
        MatchOutcome::Matched { pose, .. } => {
            counts.matched += 1;
            pose
        }
        MatchOutcome::Poor { .. } => {
            counts.poor += 1;
            predicted
        }
        MatchOutcome::NoMap | MatchOutcome::TooFewPoints(_) => {
            counts.unmatched += 1;
            predicted
        }
    };
    matcher.add(&pose, points);
    *last = Some((pose, odometry));
    pose
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matcher::tests::room_scan;

    #[test]
    fn a_robot_localises_on_a_map_another_robot_built() {
        // Robot A maps the room from the origin; robot B's odometry puts its first scan 25 cm
        // and 6° off. On its own (empty) map B keeps the error; on A's map it is corrected.
        let mut shared = ScanMatcher::new(MatcherConfig::default());
        let mut a = ScanLocaliser::new(MatcherConfig::default(), None);
        let origin = Pose2::new(0.0, 0.0, 0.0);
        a.localise_on(&mut shared, origin, &room_scan(&origin));
        let truth = Pose2::new(0.5, 0.3, 0.0);
        let odometry = Pose2::new(0.7, 0.45, 6f64.to_radians());
        let mut alone = ScanLocaliser::new(MatcherConfig::default(), None);
        assert_eq!(alone.localise(odometry, &room_scan(&truth)), odometry);
        assert_eq!(alone.counts.unmatched, 1);
        let mut b = ScanLocaliser::new(MatcherConfig::default(), None);
        let pose = b.localise_on(&mut shared, odometry, &room_scan(&truth));
        assert_eq!(b.counts.matched, 1, "{:?}", b.counts);
        assert!(
            (pose.x_m - truth.x_m).abs() < 0.03 && (pose.y_m - truth.y_m).abs() < 0.03,
            "{pose:?}"
        );
        assert!((pose.yaw_rad - truth.yaw_rad).abs() < 1f64.to_radians(), "{pose:?}");
    }
}
