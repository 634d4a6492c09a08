//! "Localise this scan": one robot's pose for each of its scans, from its odometry alone or by
//! scan-to-map matching seeded by the odometry increment — either taking a good match as it is,
//! or fusing it with the odometry prediction by their covariances ([`PoseFilter`]). Used by the
//! map-building experiment and the fleet's aggregator alike.

use crate::matcher::{MatchOutcome, MatcherConfig, ScanMatcher, WeightedPoint};
use crate::pose_filter::{OdometryNoise, PoseFilter};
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

impl MatchCounts {
    /// Counts an outcome; a good match's pose and information, if it was one.
    fn record(&mut self, outcome: &MatchOutcome) -> Option<(Pose2, crate::pose_filter::Mat3)> {
        match *outcome {
            MatchOutcome::Matched { pose, information, .. } => {
                self.matched += 1;
                Some((pose, information))
            }
            MatchOutcome::Poor { .. } => {
                self.poor += 1;
                None
            }
            MatchOutcome::NoMap | MatchOutcome::TooFewPoints(_) => {
                self.unmatched += 1;
                None
            }
        }
    }
}

/// Where a robot's localiser stood, to go on from after a restart (issue 29: the aggregator
/// resumes from a snapshot instead of replaying every scan): its maps as points in the common
/// frame (bounded by the area covered) and its counts. Its last pose and odometry are the
/// track's.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ResumePoint {
    /// The map the front end matches against (other robots' scans and its own).
    pub front_points: Vec<WeightedPoint>,
    /// Its own scans' points at their final poses (a pose graph's revisits close against them;
    /// empty for a localiser without a back end).
    pub own_points: Vec<WeightedPoint>,
    /// The front end's outcomes so far.
    pub counts: MatchCounts,
    /// The back end's so far.
    pub closures: crate::ClosureCounts,
}

/// Localises one robot's scans by matching each against the map of its earlier scans.
#[derive(Debug)]
pub struct ScanLocaliser {
    matcher: ScanMatcher,
    start: Option<Pose2>,
    last: Option<(Pose2, Pose2)>,
    /// The odometry noise model when matches are fused with the prediction.
    fusion: Option<Fusion>,
    /// What the matcher did with each scan.
    pub counts: MatchCounts,
    /// The odometry at the last scan added to the map (see [`KEY_DISTANCE_M`]).
    last_key_odometry: Option<Pose2>,
    /// Whether the latest scan was added to the map.
    last_was_key: bool,
}

/// Every scan is matched, but one joins the front end's map only once the odometry has moved
/// this far since the last that did, metres (or turned [`KEY_TURN_RAD`]): at 2 frames/s every
/// scan of a robot at 0.4 m/s or faster, at 10 frames/s about every fourth, so the map is
/// made of as many scans per metre — each smearing its pose error into the likelihood field —
/// at any frame rate (issue 32). The first scan always joins.
pub const KEY_DISTANCE_M: f64 = 0.18;
/// See [`KEY_DISTANCE_M`], radians (10°).
pub const KEY_TURN_RAD: f64 = 0.174_532_925_199_432_95;

#[derive(Debug, Clone, Copy)]
struct Fusion {
    noise: OdometryNoise,
    filter: Option<PoseFilter>,
    /// Share of each match's information believed (see [`ScanLocaliser::believing`]).
    information_scale: f64,
}

impl ScanLocaliser {
    /// A localiser whose first scan sits at `start` (the robot's known start pose in the common
    /// frame; `None`: at the first scan's odometry pose).
    pub fn new(config: MatcherConfig, start: Option<Pose2>) -> Self {
        Self {
            matcher: ScanMatcher::new(config),
            start,
            last: None,
            fusion: None,
            counts: MatchCounts::default(),
            last_key_odometry: None,
            last_was_key: false,
        }
    }

    /// A localiser that fuses each match with the odometry prediction by their covariances
    /// (the odometry's from `noise`, the match's from the scan's information), so that
    /// directions a scan cannot observe follow the odometry.
    pub fn fusing(config: MatcherConfig, noise: OdometryNoise, start: Option<Pose2>) -> Self {
        let mut localiser = Self::new(config, start);
        localiser.fusion = Some(Fusion {
            noise,
            filter: None,
            information_scale: 1.0,
        });
        localiser
    }

    /// A fusing localiser believes this share (0–1] of each match's information (default 1).
    /// Successive matches against the same map are not independent: at five times the scan
    /// rate, believing each fully makes the filter five times as sure per metre of what its
    /// matcher's bias says. Not fusing: no effect.
    pub fn believing(mut self, information_scale: f64) -> Self {
        if let Some(f) = self.fusion.as_mut() {
            f.information_scale = if information_scale.is_finite() {
                information_scale.clamp(1e-3, 1.0)
            } else {
                1.0
            };
        }
        self
    }

    /// Adds another robot's scan, seen from `pose`, to the map this robot matches against.
    pub fn add_reference(&mut self, pose: &Pose2, points: &[WeightedPoint]) {
        self.matcher.add(pose, points);
    }

    /// A localiser whose map starts as a copy of `reference`'s points (another robot's scans;
    /// this localiser's matcher settings stay).
    pub fn with_reference(mut self, reference: &ScanMatcher) -> Self {
        let config = self.matcher.config;
        self.matcher = reference.clone();
        self.matcher.config = config;
        self
    }

    /// Where it stands ([`ResumePoint`]: its map's points and its counts).
    pub fn resume_point(&self) -> ResumePoint {
        ResumePoint {
            front_points: self.matcher.mean_points(),
            counts: self.counts,
            ..ResumePoint::default()
        }
    }

    /// Goes on from `point` (this localiser's settings stay): its map holds the point's map,
    /// its last scan sat at `last_pose` where the odometry said `last_odometry`.
    pub fn resumed(mut self, point: &ResumePoint, last_pose: Pose2, last_odometry: Pose2) -> Self {
        self.matcher.add(&Pose2::new(0.0, 0.0, 0.0), &point.front_points);
        self.last = Some((last_pose, last_odometry));
        if let Some(fusion) = self.fusion.as_mut() {
            fusion.filter = Some(PoseFilter::at(last_pose).estimating_heading_bias());
        }
        self.counts = point.counts;
        self
    }

    /// After a back end moved the scans: the corrected pose of the last scan, and (if given)
    /// `map` — the reference and the robot's scans at their corrected poses; this localiser's
    /// matcher settings stay — to match against from now on.
    pub fn rebase(&mut self, map: Option<ScanMatcher>, last_pose: Pose2) {
        if let Some(map) = map {
            let config = self.matcher.config;
            self.matcher = map;
            self.matcher.config = config;
        }
        if let Some((pose, _)) = self.last.as_mut() {
            *pose = last_pose;
        }
        if let Some(filter) = self.fusion.as_mut().and_then(|f| f.filter.as_mut()) {
            filter.pose = last_pose;
        }
    }

    /// The pose of a scan taken where the odometry says `odometry`: the last estimate moved by
    /// the odometry increment since the last scan, refined by matching `points` against the
    /// map so far (kept as predicted when the match is poor or impossible); then the scan joins
    /// the map at that pose.
    ///
    /// The scan joins the map only if it is a key scan (see [`KEY_DISTANCE_M`]).
    pub fn localise(&mut self, odometry: Pose2, points: &[WeightedPoint]) -> Pose2 {
        let key = self.last_key_odometry.is_none_or(|at| {
            let step = at.between(&odometry);
            step.x_m.hypot(step.y_m) >= KEY_DISTANCE_M || step.yaw_rad.abs() >= KEY_TURN_RAD
        });
        self.last_was_key = key;
        if key {
            self.last_key_odometry = Some(odometry);
        }
        let Self {
            matcher,
            start,
            last,
            fusion,
            counts,
            ..
        } = self;
        let pose = match fusion {
            Some(fusion) => fused_step(matcher, *start, last, fusion, counts, odometry, points),
            None => step(matcher, *start, last, counts, odometry, points),
        };
        if key {
            matcher.add(&pose, points);
        }
        pose
    }

    /// Whether the latest scan joined the map (a key scan; see [`KEY_DISTANCE_M`]).
    pub fn last_was_key(&self) -> bool {
        self.last_was_key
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
    let pose = counts
        .record(&matcher.match_scan(&predicted, points))
        .map_or(predicted, |(pose, _)| pose);
    *last = Some((pose, odometry));
    pose
}

fn fused_step(
    matcher: &mut ScanMatcher,
    start: Option<Pose2>,
    last: &mut Option<(Pose2, Pose2)>,
    fusion: &mut Fusion,
    counts: &mut MatchCounts,
    odometry: Pose2,
    points: &[WeightedPoint],
) -> Pose2 {
    let filter = match (fusion.filter.as_mut(), *last) {
        (Some(filter), Some((_, last_odometry))) => {
            filter.predict(&last_odometry.between(&odometry), &fusion.noise);
            filter
        }
        _ => fusion
            .filter
            .insert(PoseFilter::at(start.unwrap_or(odometry)).estimating_heading_bias()),
    };
    if let Some((pose, information)) = counts.record(&matcher.match_scan(&filter.pose, points)) {
        let s = fusion.information_scale;
        filter.correct(
            &pose,
            &std::array::from_fn(|i| std::array::from_fn(|j| s * information[i][j])),
        );
    }
    let pose = filter.pose;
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
        let origin = Pose2::new(0.0, 0.0, 0.0);
        let mut reference = ScanMatcher::new(MatcherConfig::default());
        reference.add(&origin, &room_scan(&origin));
        let truth = Pose2::new(0.5, 0.3, 0.0);
        let odometry = Pose2::new(0.7, 0.45, 6f64.to_radians());
        let mut alone = ScanLocaliser::new(MatcherConfig::default(), None);
        assert_eq!(alone.localise(odometry, &room_scan(&truth)), odometry);
        assert_eq!(alone.counts.unmatched, 1);
        // (A fusing localiser holds its first pose: it is the robot's known start.)
        let mut b = ScanLocaliser::new(MatcherConfig::default(), None).with_reference(&reference);
        let pose = b.localise(odometry, &room_scan(&truth));
        assert_eq!(b.counts.matched, 1, "{:?}", b.counts);
        assert!(
            (pose.x_m - truth.x_m).abs() < 0.03 && (pose.y_m - truth.y_m).abs() < 0.03,
            "{pose:?}"
        );
        assert!((pose.yaw_rad - truth.yaw_rad).abs() < 1f64.to_radians(), "{pose:?}");
    }

    #[test]
    fn in_a_corridor_the_fused_pose_follows_the_odometry_along_it_and_the_walls_across_it() {
        // Two parallel walls 1.6 m apart along x: a match cannot tell where along x the robot
        // is. The odometry says it drove 0.5 m and drifted 10 cm towards a wall; the truth drove
        // 0.5 m along the middle. Fused: x from the odometry, y from the walls.
        let walls = |pose: &Pose2| -> Vec<WeightedPoint> {
            let inv = pose.inverse();
            (0..2)
                .flat_map(|side| {
                    (0..300).map(move |i| (-3.0 + 0.02 * f64::from(i), if side == 0 { 0.8 } else { -0.8 }))
                })
                .map(|(x, y)| {
                    let (x, y) = inv.apply(x, y);
                    WeightedPoint {
                        x_m: x,
                        y_m: y,
                        weight: 400.0,
                    }
                })
                .collect()
        };
        let start = Pose2::new(0.0, 0.0, 0.0);
        let config = MatcherConfig::fusing(crate::RangeSensor::Omnicam);
        let mut localiser = ScanLocaliser::fusing(config, OdometryNoise::default(), Some(start));
        localiser.localise(start, &walls(&start));
        let truth = Pose2::new(0.5, 0.0, 0.0);
        let pose = localiser.localise(Pose2::new(0.5, 0.1, 0.0), &walls(&truth));
        assert_eq!(localiser.counts.matched, 1, "{:?}", localiser.counts);
        assert!((pose.x_m - 0.5).abs() < 0.02, "along the corridor: {pose:?}");
        assert!(pose.y_m.abs() < 0.02, "across the corridor: {pose:?}");
    }
}
