//! The closure search of [`super::GraphLocaliser`], detached from it: matching closed submaps
//! against older ones and the reference, verifying each match, optimising the graph and
//! rebuilding the front end's map — pure, so it runs on any thread.

use super::{ClosureCounts, GraphConfig, scaled};
use crate::matcher::{MatchOutcome, MatcherConfig, ScanMatcher, WeightedPoint};
use crate::pose_filter::Mat3;
use crate::pose_graph::{Edge, Kernel, PoseGraph};
use crate::shared_reference::{BuiltReference, ReferenceSnapshot};
use pose::Pose2;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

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

/// A closed submap's matcher, built the first time a closure search needs it — on the
/// search's thread, not on the merging one (a laser submap's took 3–5 ms there, every tenth
/// scan), and never for a submap no later one comes near. The same matcher either way.
///
/// A built matcher is dropped again when it has not been used by the latest searches
/// ([`super::GraphLocaliser`] keeps `GraphConfig::built_submap_matchers` of them): a laser
/// submap's likelihood field is about 2.5 MB, and keeping every one made the aggregator grow by
/// about 145 KB per merged scan over a long run (issue 29). A dropped one is built again, the
/// same, if a later search needs it.
pub(super) struct LazyMatcher {
    points: Arc<Vec<WeightedPoint>>,
    config: MatcherConfig,
    built: Mutex<Option<Arc<ScanMatcher>>>,
    /// When a search last asked for it ([`USES`]' count then).
    last_used: AtomicU64,
}

/// Uses of any submap matcher so far: the order in which they were last used.
static USES: AtomicU64 = AtomicU64::new(0);

impl LazyMatcher {
    pub(super) fn new(points: Arc<Vec<WeightedPoint>>, config: MatcherConfig) -> Self {
        Self {
            points,
            config,
            built: Mutex::new(None),
            last_used: AtomicU64::new(0),
        }
    }

    /// The submap's points, in its origin's frame.
    pub(super) fn points(&self) -> &[WeightedPoint] {
        &self.points
    }

    /// Built now?
    pub(super) fn is_built(&self) -> bool {
        self.built.lock().is_ok_and(|b| b.is_some())
    }

    /// When it was last used (0: never).
    pub(super) fn last_used(&self) -> u64 {
        self.last_used.load(Ordering::Relaxed)
    }

    /// Drops the built matcher (a search holding it keeps its own handle).
    pub(super) fn drop_built(&self) {
        if let Ok(mut built) = self.built.lock() {
            *built = None;
        }
    }

    /// The matcher over the points, in the submap origin's frame.
    pub(super) fn get(&self) -> Arc<ScanMatcher> {
        self.last_used
            .store(USES.fetch_add(1, Ordering::Relaxed) + 1, Ordering::Relaxed);
        let build = || {
            let mut matcher = ScanMatcher::new(self.config);
            matcher.add(&Pose2::new(0.0, 0.0, 0.0), &self.points);
            Arc::new(matcher)
        };
        match self.built.lock() {
            Ok(mut built) => Arc::clone(built.get_or_insert_with(build)),
            // A search panicked while building it: build one for this search alone.
            Err(_) => build(),
        }
    }
}

/// One submap's closure search.
pub(super) struct Closing {
    pub(super) node: usize,
    pub(super) sample: Vec<WeightedPoint>,
    /// Older submaps near it: their origin node and matcher.
    pub(super) candidates: Vec<(usize, Arc<LazyMatcher>)>,
    /// It comes near a frozen submap: match it against the frozen map too.
    pub(super) frozen: bool,
}

/// A closure search with what it needs, detached from the localiser so that it can run on
/// another thread while the robot's scans go on merging.
pub struct ClosureJob {
    pub(super) graph: PoseGraph,
    pub(super) world: usize,
    pub(super) closing: Vec<Closing>,
    pub(super) reference: Option<ReferenceSnapshot>,
    /// The robot's frozen scans' map (world frame) and its points.
    pub(super) frozen_map: Option<Arc<ScanMatcher>>,
    pub(super) frozen_points: Arc<Vec<WeightedPoint>>,
    /// Every live scan: pose, points, its submap's origin node.
    pub(super) scans: Vec<(Pose2, Arc<Vec<WeightedPoint>>, usize)>,
    pub(super) config: GraphConfig,
    pub(super) search: MatcherConfig,
    pub(super) front_config: MatcherConfig,
}

impl std::fmt::Debug for ClosureJob {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClosureJob")
            .field("submaps", &self.closing.len())
            .field("scans", &self.scans.len())
            .finish_non_exhaustive()
    }
}

/// What a closure search found, for [`GraphLocaliser::apply`].
#[derive(Debug)]
pub struct ClosureResult {
    pub(super) graph: PoseGraph,
    /// The snapshot's node poses before the optimisation.
    pub(super) before: Vec<Pose2>,
    pub(super) counts: ClosureCounts,
    /// The front end's map rebuilt at the corrected poses, if any scan moved.
    pub(super) front_map: Option<ScanMatcher>,
    /// The reference the search built (for [`crate::SharedReference::offer`]).
    pub(super) reference: Option<BuiltReference>,
    pub(super) snapshot_scans: usize,
    pub(super) snapshot_edges: usize,
}

impl ClosureResult {
    /// The reference map the search built, if it had one: offer it to the
    /// [`crate::SharedReference`] it came from, so the next searches start from it.
    pub fn take_reference(&mut self) -> Option<BuiltReference> {
        self.reference.take()
    }
}

impl ClosureJob {
    /// Matches each closed submap against the older submaps near it and the reference, adds
    /// the verified matches as checked edges, optimises if it added any and rebuilds the front
    /// end's map if a scan moved by more than 1 cm or 0.2°.
    pub fn run(self) -> ClosureResult {
        let Self {
            mut graph,
            world,
            closing,
            reference,
            frozen_map,
            frozen_points,
            scans,
            config,
            search,
            front_config,
        } = self;
        // The reference is built here, on the search's thread, not on the merging one.
        let reference = reference.map(ReferenceSnapshot::build);
        let before = graph.poses.clone();
        let snapshot_edges = graph.edges.len();
        let mut counts = ClosureCounts::default();
        let mut added = false;
        for c in &closing {
            let origin_c = graph.poses[c.node];
            for (node_s, matcher) in &c.candidates {
                let matcher = matcher.get();
                let seed = graph.poses[*node_s].between(&origin_c);
                let outcome = verified_match(&matcher, &matcher.config, &seed, &c.sample, &config);
                added |= add_closure(&mut graph, &mut counts, &config, *node_s, c.node, &outcome);
            }
            if let Some(reference) = &reference {
                let outcome = verified_match(&reference.matcher, &search, &origin_c, &c.sample, &config);
                added |= add_closure(&mut graph, &mut counts, &config, world, c.node, &outcome);
            }
            if let Some(frozen) = frozen_map.as_ref().filter(|_| c.frozen) {
                let outcome = verified_match(frozen, &search, &origin_c, &c.sample, &config);
                added |= add_closure(&mut graph, &mut counts, &config, world, c.node, &outcome);
            }
        }
        let mut front_map = None;
        if added {
            let result = graph.optimise(10);

            counts.optimisations += 1;
            counts.accepted -= result.rejected.len() as u64;
            counts.refused_by_graph += result.rejected.len() as u64;
            let corrected: Vec<Pose2> = (scans.iter())
                .map(|(pose, _, node)| graph.poses[*node].compose(&before[*node].inverse()).compose(pose))
                .collect();
            let moved = scans.iter().zip(&corrected).any(|((pose, _, _), c)| {
                let step = pose.between(c);
                step.x_m.hypot(step.y_m) > 0.01 || step.yaw_rad.abs() > 0.2f64.to_radians()
            });
            if moved {
                let mut map = reference
                    .as_ref()
                    .map_or_else(|| ScanMatcher::new(front_config), |r| (*r.matcher).clone());
                map.add(&Pose2::new(0.0, 0.0, 0.0), &frozen_points);
                for ((_, points, _), pose) in scans.iter().zip(&corrected) {
                    map.add(pose, points);
                }
                front_map = Some(map);
            }
        }
        ClosureResult {
            graph,
            before,
            counts,
            front_map,
            reference,
            snapshot_scans: scans.len(),
            snapshot_edges,
        }
    }
}

/// Whether a closure's information pins the position in every direction: its weakest direction
/// carries at least `closure_min_information_ratio` of its strongest. A submap that sees one
/// wall (or one side of a box in an open hall) cannot say where along it the robot is.
fn pins_every_direction(information: &Mat3, config: &GraphConfig) -> bool {
    let (a, b, d) = (information[0][0], information[0][1], information[1][1]);
    let spread = (0.25 * (a - d).powi(2) + b * b).sqrt();
    let (weakest, strongest) = (0.5 * (a + d) - spread, 0.5 * (a + d) + spread);
    strongest > 0.0 && weakest >= config.closure_min_information_ratio * strongest
}

fn add_closure(
    graph: &mut PoseGraph,
    counts: &mut ClosureCounts,
    config: &GraphConfig,
    from: usize,
    to: usize,
    outcome: &MatchOutcome,
) -> bool {
    counts.tried += 1;
    match *outcome {
        MatchOutcome::Matched {
            pose,
            inlier_fraction,
            information,
        } if inlier_fraction >= config.closure_min_inlier_fraction && pins_every_direction(&information, config) => {
            graph.add_edge(Edge {
                from,
                to,
                measured: pose,
                information: scaled(&information, config.closure_information_scale),
                kernel: Kernel::Checked {
                    chi2_gate: config.closure_chi2_gate,
                },
            });
            counts.accepted += 1;
            true
        }
        _ => {
            counts.refused_by_match += 1;
            false
        }
    }
}
