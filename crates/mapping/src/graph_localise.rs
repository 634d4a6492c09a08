//! Scan matching with a pose-graph back end: the fused front end ([`ScanLocaliser::fusing`])
//! places each scan; every `submap_scans` scans form a submap whose origin is a graph node,
//! chained to the previous one by the front end's relative pose with the odometry's covariance.
//! A closed submap is matched against older submaps near it (a revisit) and against the
//! reference map of other robots, if any (where another robot mapped); a match that is good
//! and small enough becomes a checked closure edge. When one is added the graph is optimised,
//! every scan moves with its submap's origin, and the front end's map is rebuilt from the
//! corrected scans.

use crate::localise::{MatchCounts, ScanLocaliser};
use crate::matcher::{MatcherConfig, ScanMatcher, WeightedPoint};
use crate::pose_filter::{Mat3, OdometryNoise, PoseFilter, inverse};
use crate::pose_graph::{Edge, Kernel, PoseGraph};
use crate::shared_reference::ReferenceSnapshot;
use pose::Pose2;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::sync::Arc;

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
    /// Submaps frozen before their closure search ran (the searches fell behind the scans).
    #[serde(default)]
    pub frozen_unsearched: u64,
}

/// A closure match uses at most this many of a submap's points.
const CLOSURE_POINTS: usize = 600;

/// Submaps are frozen this many at a time once more than `live_submaps` are live.
const FREEZE_BATCH_SUBMAPS: usize = 10;

/// A closure job searches at most this many submaps (the oldest waiting): a job's time, and
/// its optimisation's (each new closure is verified by re-optimising without it), stay
/// bounded when the searches fall behind the scans; the others wait for the next job.
const MAX_CLOSING_PER_JOB: usize = 8;

/// A closed submap is matched against at most this many older submaps, the nearest (each
/// match is three: the match and its two re-seeded checks).
const MAX_CANDIDATES_PER_SUBMAP: usize = 4;

struct Submap {
    node: usize,
    first_scan: usize,
    /// Once closed: its scans' points in its origin's frame, with a matcher over them built
    /// when a closure search first needs it.
    closed: Option<Arc<LazyMatcher>>,
}

struct StoredScan {
    pose: Pose2,
    odometry: Pose2,
    /// The front end matched it.
    matched: bool,
    points: Arc<Vec<WeightedPoint>>,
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
    /// The live scans (after the first `frozen_scans`).
    scans: Vec<StoredScan>,
    /// Scans frozen so far (the oldest; no longer kept here).
    frozen_scans: usize,
    /// The frozen scans' points at their final poses, world frame (what revisits close against).
    frozen_map: Option<Arc<ScanMatcher>>,
    /// The frozen map's points, one per occupied point cell, world frame: what a rebuilt front
    /// map starts from.
    frozen_points: Arc<Vec<WeightedPoint>>,
    /// Cells (`closure_radius_m` square) holding a frozen submap's origin: where a new submap
    /// is a revisit of the frozen part.
    frozen_cells: BTreeSet<(i64, i64)>,
    /// Closed submaps whose closure search has not run yet.
    pending: Vec<usize>,
    /// A job's result is awaited.
    job_out: bool,
    /// Other robots' scans added since the job's snapshot (its rebuilt map lacks them).
    reference_since_job: Vec<(Pose2, Vec<WeightedPoint>)>,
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
        let mut front = ScanLocaliser::fusing(front_config, noise, start).believing(config.front_information_scale);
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
            frozen_scans: 0,
            frozen_map: None,
            frozen_points: Arc::new(Vec::new()),
            frozen_cells: BTreeSet::new(),
            pending: Vec::new(),
            job_out: false,
            reference_since_job: Vec::new(),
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
        if self.job_out {
            self.reference_since_job.push((*pose, points.to_vec()));
        }
    }

    /// The live scans' poses (every scan after the first [`Self::frozen_scans`]), corrected
    /// by the graph.
    pub fn poses(&self) -> Vec<Pose2> {
        self.scans.iter().map(|s| s.pose).collect()
    }

    /// Writes the live scans' poses over the last of `all` (one pose per scan localised; the
    /// frozen ones before them no longer move).
    pub fn write_live_poses(&self, all: &mut [Pose2]) {
        let from = all.len().saturating_sub(self.scans.len());
        for (pose, scan) in all[from..].iter_mut().zip(&self.scans) {
            *pose = scan.pose;
        }
    }

    /// Scans frozen so far: the oldest, whose poses no longer move.
    pub fn frozen_scans(&self) -> usize {
        self.frozen_scans
    }

    /// Freezes the oldest submaps once more than `live_submaps` + [`FREEZE_BATCH_SUBMAPS`]
    /// are live (never while a job is out: it holds node and scan indices). A frozen submap
    /// whose closure search has not run is not searched (counted: `frozen_unsearched`).
    fn freeze_old(&mut self) {
        let live = self.config.live_submaps.max(self.config.closure_min_gap + 2);
        if self.job_out || self.submaps.len() < live.saturating_add(FREEZE_BATCH_SUBMAPS) {
            return;
        }
        let frozen = self.submaps.len() - live;
        let waiting = self.pending.len();
        self.pending.retain(|&c| c >= frozen);
        self.closures.frozen_unsearched += (waiting - self.pending.len()) as u64;
        let cut = self.submaps[frozen].first_scan;
        let config = self.closure_config();
        let map = Arc::make_mut(
            self.frozen_map
                .get_or_insert_with(|| Arc::new(ScanMatcher::new(config))),
        );
        for scan in self.scans.drain(..cut) {
            map.add(&scan.pose, &scan.points);
        }
        self.frozen_points = Arc::new(map.mean_points());
        let nodes: Vec<usize> = self.submaps.drain(..frozen).map(|s| s.node).collect();
        for &node in &nodes {
            let cell = self.frozen_cell(&self.graph.poses[node]);
            self.frozen_cells.insert(cell);
        }
        self.graph.fix_nodes(nodes);
        for submap in &mut self.submaps {
            submap.first_scan -= cut;
        }
        for c in &mut self.pending {
            *c -= frozen;
        }
        self.frozen_scans += cut;
    }

    fn frozen_cell(&self, pose: &Pose2) -> (i64, i64) {
        let size = self.config.closure_radius_m.max(0.1);
        ((pose.x_m / size).floor() as i64, (pose.y_m / size).floor() as i64)
    }

    /// A frozen submap's origin lies within `closure_radius_m` of `origin` (roughly: the
    /// 3 × 3 cells around it).
    fn revisits_frozen(&self, origin: &Pose2) -> bool {
        let (cx, cy) = self.frozen_cell(origin);
        (-1..=1).any(|dy| (-1..=1).any(|dx| self.frozen_cells.contains(&(cx + dx, cy + dy))))
    }

    /// Localises one scan with the front end (see [`ScanLocaliser::localise`]) and keeps it in
    /// its submap; a submap that fills up waits for the next [`Self::closure_job`].
    pub fn localise(&mut self, odometry: Pose2, points: &[WeightedPoint]) -> Pose2 {
        self.freeze_old();
        let matched_before = self.front.counts.matched;
        let pose = self.front.localise(odometry, points);
        let k = self.scans.len();
        // Only key scans' points are kept (for the submap's closure match and the rebuilt
        // front-end map): as many per metre at any frame rate.
        let key = self.front.last_was_key();
        self.scans.push(StoredScan {
            pose,
            odometry,
            matched: self.front.counts.matched > matched_before,
            points: Arc::new(if key { points.to_vec() } else { Vec::new() }),
        });
        if k.is_multiple_of(self.config.submap_scans.max(1)) {
            if !self.submaps.is_empty() {
                self.close_last_submap();
            }
            self.open_submap(k);
        }
        pose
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

    /// Closes the last submap (all scans but the newest): its points in its origin's frame and
    /// a matcher over them; its closure search waits for the next job.
    fn close_last_submap(&mut self) {
        let last = self.submaps.len() - 1;
        let origin = self.graph.poses[self.submaps[last].node];
        let end = self.scans.len() - 1;
        let points: Vec<WeightedPoint> = self.scans[self.submaps[last].first_scan..end]
            .iter()
            .flat_map(|s| relative_points(&origin, &s.pose, &s.points))
            .collect();
        let matcher = LazyMatcher::new(Arc::new(points), self.closure_config());
        self.submaps[last].closed = Some(Arc::new(matcher));
        self.pending.push(last);
    }

    /// Keeps the `built_submap_matchers` most recently used submap matchers built and drops
    /// the others (they are built again if a search needs them).
    fn trim_built_matchers(&mut self) {
        let mut built: Vec<&Arc<LazyMatcher>> = (self.submaps.iter())
            .filter_map(|s| s.closed.as_ref())
            .filter(|m| m.is_built())
            .collect();
        built.sort_by_key(|m| std::cmp::Reverse(m.last_used()));
        for m in built.iter().skip(self.config.built_submap_matchers) {
            m.drop_built();
        }
    }

    fn closure_config(&self) -> MatcherConfig {
        MatcherConfig {
            search_xy_m: self.config.closure_search_m,
            search_yaw_rad: self.config.closure_search_yaw_rad,
            min_inlier_fraction: self.config.closure_min_inlier_fraction,
            ..self.front_config
        }
    }

    /// The closure search for the submaps closed since the last job, with a snapshot of the
    /// graph and the scans — or `None` if there is nothing to search or a job is out (its
    /// result not yet applied). `reference`: the other robots' scans, for closures where the
    /// robot re-enters their map (asked for only when a job starts; the job builds the map on
    /// its own thread, see [`crate::SharedReference`]). Run it anywhere ([`ClosureJob::run`]),
    /// then [`Self::apply`] its result.
    pub fn closure_job(&mut self, reference: impl FnOnce() -> Option<ReferenceSnapshot>) -> Option<ClosureJob> {
        if self.job_out || self.pending.is_empty() {
            return None;
        }
        let mut closing = Vec::new();
        let searched = self.pending.len().min(MAX_CLOSING_PER_JOB);
        for c in self.pending.drain(..searched).collect::<Vec<_>>() {
            let node = self.submaps[c].node;
            let origin = self.graph.poses[node];
            let Some(points) = self.submaps[c].closed.as_ref().map(|m| m.points()) else {
                continue;
            };
            // Matched with at most CLOSURE_POINTS of its points (a closure match costs in
            // proportion to them; the map side keeps all).
            if points.len() < self.config.closure_min_points {
                continue;
            }
            let step = points.len().div_ceil(CLOSURE_POINTS).max(1);
            let sample: Vec<WeightedPoint> = points.iter().step_by(step).copied().collect();
            let mut near: Vec<(f64, usize, Arc<LazyMatcher>)> = (0..c
                .saturating_sub(self.config.closure_min_gap.max(1) - 1))
                .filter_map(|s| {
                    let o = self.graph.poses[self.submaps[s].node];
                    let distance_m = (o.x_m - origin.x_m).hypot(o.y_m - origin.y_m);
                    let matcher =
                        (self.submaps[s].closed.as_ref()).filter(|_| distance_m <= self.config.closure_radius_m)?;
                    Some((distance_m, self.submaps[s].node, Arc::clone(matcher)))
                })
                .collect();
            // The nearest few: a route that circles one spot has every submap in reach.
            near.sort_by(|a, b| a.0.total_cmp(&b.0));
            near.truncate(MAX_CANDIDATES_PER_SUBMAP);
            let candidates = near.into_iter().map(|(_, node, m)| (node, m)).collect();
            closing.push(Closing {
                node,
                sample,
                candidates,
                frozen: self.revisits_frozen(&origin),
            });
        }
        if closing.is_empty() {
            // Every closed submap was too sparse to search: no snapshot, no thread.
            return None;
        }
        self.job_out = true;
        let node_of_scan = self.node_of_scan();
        Some(ClosureJob {
            graph: self.graph.clone(),
            world: self.world,
            closing,
            reference: reference().filter(|r| !r.is_empty()),
            frozen_map: self.frozen_map.clone(),
            frozen_points: Arc::clone(&self.frozen_points),
            scans: (self.scans.iter().zip(node_of_scan))
                .map(|(s, node)| (s.pose, Arc::clone(&s.points), node))
                .collect(),
            config: self.config,
            search: self.closure_config(),
            front_config: self.front_config,
        })
    }

    /// Each scan's submap origin node.
    fn node_of_scan(&self) -> Vec<usize> {
        let mut nodes = Vec::with_capacity(self.scans.len());
        for (i, submap) in self.submaps.iter().enumerate() {
            let end = self.submaps.get(i + 1).map_or(self.scans.len(), |n| n.first_scan);
            nodes.extend(std::iter::repeat_n(submap.node, end - submap.first_scan));
        }
        nodes
    }

    /// Applies a job's result: its closures and optimised poses join the graph (nodes added
    /// since its snapshot follow the newest snapshot node), every scan moves with its submap's
    /// origin and the front end matches against the rebuilt map from now on. True if scans
    /// moved (then [`Self::poses`] has their corrected poses).
    pub fn apply(&mut self, result: ClosureResult) -> bool {
        self.job_out = false;
        let moved = self.apply_result(result);
        // Between jobs: the only time old submaps can be frozen when searches run back to back.
        self.freeze_old();
        moved
    }

    fn apply_result(&mut self, result: ClosureResult) -> bool {
        self.trim_built_matchers();
        let reference_since_job = std::mem::take(&mut self.reference_since_job);
        let ClosureResult {
            graph,
            before,
            counts,
            front_map,
            snapshot_scans,
            snapshot_edges,
            ..
        } = result;
        self.closures.tried += counts.tried;
        self.closures.accepted += counts.accepted;
        self.closures.refused_by_match += counts.refused_by_match;
        self.closures.refused_by_graph += counts.refused_by_graph;
        self.closures.optimisations += counts.optimisations;
        if counts.optimisations == 0 {
            return false;
        }
        let deltas: Vec<Pose2> = (graph.poses.iter().zip(&before))
            .map(|(after, b)| after.compose(&b.inverse()))
            .collect();
        let newest = deltas.last().copied().unwrap_or(Pose2::new(0.0, 0.0, 0.0));
        let node_of_scan = self.node_of_scan();
        self.graph = self.graph.rebased_on(graph, before.len(), snapshot_edges, &newest);
        for (scan, node) in self.scans.iter_mut().zip(node_of_scan) {
            scan.pose = deltas.get(node).unwrap_or(&newest).compose(&scan.pose);
        }
        let last = self.scans.last().map_or(Pose2::new(0.0, 0.0, 0.0), |s| s.pose);
        let map = front_map.map(|mut map| {
            for (pose, points) in &reference_since_job {
                map.add(pose, points);
            }
            for scan in &self.scans[snapshot_scans..] {
                map.add(&scan.pose, &scan.points);
            }
            map
        });
        let moved = map.is_some();
        self.front.rebase(map, last);
        moved
    }

    /// Forgets a job whose result will never come (its thread failed); its submaps are not
    /// searched again.
    pub fn abandon_job(&mut self) {
        self.job_out = false;
        self.reference_since_job.clear();
    }

    /// Localises one scan and runs any closure search at once (no thread: the map-building
    /// experiment and tests); returns the pose and whether earlier scans moved.
    pub fn localise_and_close(
        &mut self,
        odometry: Pose2,
        points: &[WeightedPoint],
        reference: Option<&ScanMatcher>,
    ) -> (Pose2, bool) {
        let pose = self.localise(odometry, points);
        let moved = self
            .closure_job(|| reference.map(ReferenceSnapshot::of))
            .is_some_and(|job| self.apply(job.run()));
        (self.scans.last().map_or(pose, |s| s.pose), moved)
    }
}

mod back_end;
use back_end::{Closing, LazyMatcher};
mod config;
pub use back_end::{ClosureJob, ClosureResult};
pub use config::{GraphConfig, REFERENCE_SCAN_RATE_HZ};
mod resume;
pub use resume::{LastScan, OwnScans};

#[cfg(test)]
mod tests;
