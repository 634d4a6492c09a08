//! Scan matching with a pose-graph back end: the fused front end ([`ScanLocaliser::fusing`])
//! places each scan; every `submap_scans` scans form a submap whose origin is a graph node,
//! chained to the previous one by the front end's relative pose with the odometry's covariance.
//! A closed submap is matched against older submaps near it (a revisit) and against the
//! reference map of other robots, if any (where another robot mapped); a match that is good
//! and small enough becomes a checked closure edge. When one is added the graph is optimised,
//! every scan moves with its submap's origin, and the front end's map is rebuilt from the
//! corrected scans.

use crate::localise::{MatchCounts, ScanLocaliser};
use crate::matcher::{MatchOutcome, MatcherConfig, ScanMatcher, WeightedPoint};
use crate::pose_filter::{Mat3, OdometryNoise, PoseFilter, inverse};
use crate::pose_graph::{Edge, Kernel, PoseGraph};
use pose::Pose2;
use serde::{Deserialize, Serialize};

/// The back end's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraphConfig {
    /// Scans per submap (one graph node each).
    pub submap_scans: usize,
    /// Older submaps whose origin lies within this of a new one's are closure candidates, metres.
    pub closure_radius_m: f64,
    /// Submaps this close in sequence are neighbours, not a revisit.
    pub closure_min_gap: usize,
    /// A closure's match must explain this weighted share of the submap's points.
    pub closure_min_inlier_fraction: f64,
    /// Correlative search half-width of a closure match, metres (and at most this correction).
    pub closure_search_m: f64,
    /// Correlative search half-width in heading of a closure match, radians.
    pub closure_search_yaw_rad: f64,
    /// Share of a closure match's information believed.
    pub closure_information_scale: f64,
    /// χ² gate of the graph's consistency check (3 degrees of freedom).
    pub closure_chi2_gate: f64,
    /// The front end's relative pose between two submaps is believed this share of the
    /// odometry's covariance where every scan between them matched (the unmatched share keeps
    /// the odometry's): scan-to-map matching drifts far less than the odometry, and a chain
    /// as loose as the odometry lets a wrong closure bend it unnoticed.
    pub matched_covariance_share: f64,
}

impl Default for GraphConfig {
    fn default() -> Self {
        Self {
            submap_scans: 10,
            closure_radius_m: 3.0,
            closure_min_gap: 3,
            closure_min_inlier_fraction: 0.6,
            closure_search_m: 0.6,
            closure_search_yaw_rad: 10f64.to_radians(),
            closure_information_scale: 0.1,
            closure_chi2_gate: 16.3,
            matched_covariance_share: 0.05,
        }
    }
}

/// What the back end did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClosureCounts {
    /// Closure matches attempted.
    pub tried: u64,
    /// Added to the graph and kept by its consistency check.
    pub accepted: u64,
    /// Refused by the match (poor, too small an overlap).
    pub refused_by_match: u64,
    /// Switched off by the graph's consistency check.
    pub refused_by_graph: u64,
    /// Optimisations run.
    pub optimisations: u64,
}

/// A closure match uses at most this many of a submap's points.
const CLOSURE_POINTS: usize = 600;

struct Submap {
    node: usize,
    first_scan: usize,
    /// Its scans' points in its origin's frame, and a matcher over them (once closed).
    closed: Option<(Vec<WeightedPoint>, ScanMatcher)>,
}

struct StoredScan {
    pose: Pose2,
    odometry: Pose2,
    /// The front end matched it.
    matched: bool,
    points: Vec<WeightedPoint>,
}

/// One robot's localiser: fused front end, submaps, pose graph.
pub struct GraphLocaliser {
    front: ScanLocaliser,
    front_config: MatcherConfig,
    noise: OdometryNoise,
    config: GraphConfig,
    graph: PoseGraph,
    /// The fixed node standing for the common frame (closures against the reference).
    world: usize,
    submaps: Vec<Submap>,
    scans: Vec<StoredScan>,
    /// What the back end did.
    pub closures: ClosureCounts,
}

impl std::fmt::Debug for GraphLocaliser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraphLocaliser")
            .field("scans", &self.scans.len())
            .field("submaps", &self.submaps.len())
            .field("closures", &self.closures)
            .finish_non_exhaustive()
    }
}

/// `points` seen from `pose`, in the frame of `origin`.
fn relative_points(origin: &Pose2, pose: &Pose2, points: &[WeightedPoint]) -> impl Iterator<Item = WeightedPoint> {
    let rel = origin.between(pose);
    points.iter().map(move |p| {
        let (x_m, y_m) = rel.apply(p.x_m, p.y_m);
        WeightedPoint { x_m, y_m, ..*p }
    })
}

fn scaled(m: &Mat3, s: f64) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| s * m[i][j]))
}

/// A closure match, verified: the same points matched again from seeds half a search window
/// away on each side must land on the same pose (5 cm, 1°). A place that looks alike at two
/// offsets (the two sides of a hedge, a row of equal shelves) fails this and is refused as
/// [`MatchOutcome::Poor`].
fn verified_match(
    matcher: &ScanMatcher,
    search: &MatcherConfig,
    seed: &Pose2,
    points: &[WeightedPoint],
    config: &GraphConfig,
) -> MatchOutcome {
    let outcome = matcher.match_scan_with(search, seed, points);
    let MatchOutcome::Matched {
        pose, inlier_fraction, ..
    } = outcome
    else {
        return outcome;
    };
    let d = 0.5 * config.closure_search_m;
    let agrees = [(d, 0.0), (-d, 0.0), (0.0, d), (0.0, -d)].iter().all(|&(dx, dy)| {
        let shifted = seed.compose(&Pose2::new(dx, dy, 0.0));
        match matcher.match_scan_with(search, &shifted, points) {
            MatchOutcome::Matched { pose: other, .. } => {
                let diff = pose.between(&other);
                diff.x_m.hypot(diff.y_m) <= 0.05 && diff.yaw_rad.abs() <= 1f64.to_radians()
            }
            _ => false,
        }
    });
    if agrees {
        outcome
    } else {
        MatchOutcome::Poor { pose, inlier_fraction }
    }
}

impl GraphLocaliser {
    /// A localiser whose first scan sits at `start` (`None`: at its odometry pose); `reference`:
    /// other robots' scans in the common frame so far, which the front end matches against.
    pub fn new(
        front_config: MatcherConfig,
        noise: OdometryNoise,
        config: GraphConfig,
        start: Option<Pose2>,
        reference: Option<&ScanMatcher>,
    ) -> Self {
        let mut front = ScanLocaliser::fusing(front_config, noise, start);
        if let Some(reference) = reference {
            front = front.with_reference(reference);
        }
        let mut graph = PoseGraph::default();
        let world = graph.add_node(Pose2::new(0.0, 0.0, 0.0), true);
        Self {
            front,
            front_config,
            noise,
            config,
            graph,
            world,
            submaps: Vec::new(),
            scans: Vec::new(),
            closures: ClosureCounts::default(),
        }
    }

    /// The front end's match outcomes.
    pub fn counts(&self) -> MatchCounts {
        self.front.counts
    }

    /// Adds another robot's scan to the map the front end matches against.
    pub fn add_reference(&mut self, pose: &Pose2, points: &[WeightedPoint]) {
        self.front.add_reference(pose, points);
    }

    /// Every scan's pose so far, corrected by the graph.
    pub fn poses(&self) -> Vec<Pose2> {
        self.scans.iter().map(|s| s.pose).collect()
    }

    /// Localises one scan (see [`ScanLocaliser::localise`]); returns its pose and whether the
    /// graph moved earlier scans (then [`Self::poses`] has their corrected poses). `reference`:
    /// the other robots' scans (as added by [`Self::add_reference`]), for closures where the
    /// robot re-enters their map.
    pub fn localise(
        &mut self,
        odometry: Pose2,
        points: &[WeightedPoint],
        reference: Option<&ScanMatcher>,
    ) -> (Pose2, bool) {
        let matched_before = self.front.counts.matched;
        let pose = self.front.localise(odometry, points);
        let k = self.scans.len();
        self.scans.push(StoredScan {
            pose,
            odometry,
            matched: self.front.counts.matched > matched_before,
            points: points.to_vec(),
        });
        let mut corrected = false;
        if k % self.config.submap_scans.max(1) == 0 {
            if !self.submaps.is_empty() {
                corrected = self.close_last_submap(reference);
            }
            self.open_submap(k);
        }
        (self.scans[k].pose, corrected)
    }

    fn open_submap(&mut self, first_scan: usize) {
        let pose = self.scans[first_scan].pose;
        let fixed = self.submaps.is_empty();
        let node = self.graph.add_node(pose, false);
        if fixed {
            // The first submap sits at the robot's known start.
            self.graph.add_edge(Edge {
                from: self.world,
                to: node,
                measured: pose,
                information: [[1e8, 0.0, 0.0], [0.0, 1e8, 0.0], [0.0, 0.0, 1e8]],
                kernel: Kernel::Trusted,
            });
        } else if let Some(previous) = self.submaps.last() {
            let from = previous.node;
            let measured = self.graph.poses[from].between(&pose);
            let covariance = self.chain_covariance(previous.first_scan, first_scan);
            if let Some(information) = inverse(&covariance) {
                self.graph.add_edge(Edge {
                    from,
                    to: node,
                    measured,
                    information,
                    kernel: Kernel::Trusted,
                });
            }
        }
        self.submaps.push(Submap {
            node,
            first_scan,
            closed: None,
        });
    }

    /// The covariance of scan `to`'s pose in scan `from`'s frame as the front end found it:
    /// the odometry's, shrunk where the scans between matched.
    fn chain_covariance(&self, from: usize, to: usize) -> Mat3 {
        let mut filter = PoseFilter::at(Pose2::new(0.0, 0.0, 0.0));
        let span = &self.scans[from..=to];
        for w in span.windows(2) {
            filter.predict(&w[0].odometry.between(&w[1].odometry), &self.noise);
        }
        let unmatched = span[1..].iter().filter(|s| !s.matched).count() as f64 / (span.len() - 1).max(1) as f64;
        let share = self.config.matched_covariance_share;
        scaled(&filter.covariance, share + (1.0 - share) * unmatched)
    }

    /// Closes the last submap (all scans but the newest), looks for closures, optimises if it
    /// found one and applies the correction. True if poses moved.
    fn close_last_submap(&mut self, reference: Option<&ScanMatcher>) -> bool {
        let last = self.submaps.len() - 1;
        let origin = self.graph.poses[self.submaps[last].node];
        let end = self.scans.len() - 1;
        let points: Vec<WeightedPoint> = self.scans[self.submaps[last].first_scan..end]
            .iter()
            .flat_map(|s| relative_points(&origin, &s.pose, &s.points))
            .collect();
        let mut matcher = ScanMatcher::new(self.closure_config());
        matcher.add(&Pose2::new(0.0, 0.0, 0.0), &points);
        // Matched with at most CLOSURE_POINTS of its points (the cost of a closure match grows
        // with them; the map side keeps all).
        let step = points.len().div_ceil(CLOSURE_POINTS).max(1);
        let sample: Vec<WeightedPoint> = points.iter().step_by(step).copied().collect();
        let mut added = self.revisit_closures(last, &sample);
        if let Some(reference) = reference.filter(|r| !r.is_empty()) {
            added |= self.reference_closure(last, &sample, reference);
        }
        self.submaps[last].closed = Some((points, matcher));
        added && self.optimise(reference)
    }

    fn closure_config(&self) -> MatcherConfig {
        MatcherConfig {
            search_xy_m: self.config.closure_search_m,
            search_yaw_rad: self.config.closure_search_yaw_rad,
            min_inlier_fraction: self.config.closure_min_inlier_fraction,
            ..self.front_config
        }
    }

    /// Matches submap `c`'s points against each older submap near it; adds the good matches.
    fn revisit_closures(&mut self, c: usize, points: &[WeightedPoint]) -> bool {
        let node_c = self.submaps[c].node;
        let origin_c = self.graph.poses[node_c];
        let mut added = false;
        for s in 0..c.saturating_sub(self.config.closure_min_gap.max(1) - 1) {
            let node_s = self.submaps[s].node;
            let origin_s = self.graph.poses[node_s];
            let near = (origin_s.x_m - origin_c.x_m).hypot(origin_s.y_m - origin_c.y_m) <= self.config.closure_radius_m;
            let Some((_, matcher)) = self.submaps[s].closed.as_ref().filter(|_| near) else {
                continue;
            };
            let seed = origin_s.between(&origin_c);
            let outcome = verified_match(matcher, &matcher.config, &seed, points, &self.config);
            added |= self.add_closure(node_s, node_c, &outcome);
        }
        added
    }

    /// Matches submap `c`'s points against the other robots' reference map.
    fn reference_closure(&mut self, c: usize, points: &[WeightedPoint], reference: &ScanMatcher) -> bool {
        let node_c = self.submaps[c].node;
        let search = self.closure_config();
        let outcome = verified_match(reference, &search, &self.graph.poses[node_c], points, &self.config);
        self.add_closure(self.world, node_c, &outcome)
    }

    fn add_closure(&mut self, from: usize, to: usize, outcome: &MatchOutcome) -> bool {
        self.closures.tried += 1;
        match *outcome {
            MatchOutcome::Matched {
                pose,
                inlier_fraction,
                information,
            } if inlier_fraction >= self.config.closure_min_inlier_fraction => {
                self.graph.add_edge(Edge {
                    from,
                    to,
                    measured: pose,
                    information: scaled(&information, self.config.closure_information_scale),
                    kernel: Kernel::Checked {
                        chi2_gate: self.config.closure_chi2_gate,
                    },
                });
                self.closures.accepted += 1;
                true
            }
            _ => {
                self.closures.refused_by_match += 1;
                false
            }
        }
    }

    /// Optimises the graph and moves every scan with its submap's origin; rebuilds the front
    /// end's map (the reference and the robot's scans) if a scan moved by more than 1 cm or
    /// 0.2°. True if poses moved.
    fn optimise(&mut self, reference: Option<&ScanMatcher>) -> bool {
        let before: Vec<Pose2> = self.submaps.iter().map(|s| self.graph.poses[s.node]).collect();
        let result = self.graph.optimise(10);
        self.closures.optimisations += 1;
        self.closures.accepted -= result.rejected.len() as u64;
        self.closures.refused_by_graph += result.rejected.len() as u64;
        let mut bounds: Vec<usize> = self.submaps.iter().map(|s| s.first_scan).collect();
        bounds.push(self.scans.len());
        let mut moved = false;
        for (i, submap) in self.submaps.iter().enumerate() {
            let delta = self.graph.poses[submap.node].compose(&before[i].inverse());
            for scan in &mut self.scans[bounds[i]..bounds[i + 1]] {
                let corrected = delta.compose(&scan.pose);
                let step = scan.pose.between(&corrected);
                moved |= step.x_m.hypot(step.y_m) > 0.01 || step.yaw_rad.abs() > 0.2f64.to_radians();
                scan.pose = corrected;
            }
        }
        let last = self.scans.last().map_or(Pose2::new(0.0, 0.0, 0.0), |s| s.pose);
        if moved {
            let mut map = reference
                .cloned()
                .unwrap_or_else(|| ScanMatcher::new(self.front_config));
            for scan in &self.scans {
                map.add(&scan.pose, &scan.points);
            }
            self.front.rebase(Some(map), last);
        } else {
            self.front.rebase(None, last);
        }
        moved
    }
}

#[cfg(test)]
mod tests;
