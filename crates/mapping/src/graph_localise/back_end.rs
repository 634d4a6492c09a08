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

/// How far re-seeded closure matches may land from the first along its best-observed
/// direction of (x, y, yaw): 5 cm, 5 cm, 1°.
const AGREE: [f64; 3] = [0.05, 0.05, 0.017_453_292_519_943_295];

/// Whether a re-seeded match `diff` (x m, y m, yaw rad, in the frame of `information`) from
/// the first agrees with it: measured in units of `tolerance` per axis, `uᵀ J u ≤ λ_max(J)`
/// with `J` the match's information in those units. Along the best-observed combination of
/// position and heading that is the tolerance itself; along a combination the submap observes
/// k times more weakly it is √k wider — where the closure's edge, carrying the same
/// information, pulls k times less. Within the tolerance in position and in heading (the test
/// before issue 32) always agrees. Offsets along well-observed directions (two sides of a
/// hedge, a row of equal shelves) stay refused.
fn agree_within(information: &Mat3, diff: [f64; 3], tolerance: [f64; 3]) -> bool {
    let u: [f64; 3] = std::array::from_fn(|i| diff[i] / tolerance[i]);
    let j = nalgebra::Matrix3::from_fn(|r, c| tolerance[r] * information[r][c] * tolerance[c]);
    let strongest = j.symmetric_eigenvalues().max();
    // Within the tolerance of position and of heading: agrees however the match observes them.
    let within = u[0].hypot(u[1]) <= 1.0 && u[2].abs() <= 1.0;
    if within || !(strongest.is_finite() && strongest > 0.0) {
        return within;
    }
    let u = nalgebra::Vector3::from(u);
    (u.transpose() * j * u)[0] <= strongest
}

/// A closure match, verified: the same points matched again from seeds half a search window
/// away on each side must land on the same pose (5 cm and 1° along the best-observed
/// direction, more along directions the submap observes weakly: see [`agree_within`]). A
/// place that looks alike at two offsets (the two sides of a hedge, a row of equal shelves:
/// offsets along directions the match observes well) fails this and is refused as
/// [`MatchOutcome::Poor`]. Before issue 32 the 5 cm and 1° held in every direction, and a
/// camera robot's one closure in the open hall (a wall and a crate's corner; heading and
/// cross-wall position observed together, 1.7° apart on re-seeding) was refused in some runs
/// of a seed and kept in others (seed 6: r1's ATE 0.24–0.46 against 0.05–0.07 m).
fn verified_match(
    matcher: &ScanMatcher,
    search: &MatcherConfig,
    seed: &Pose2,
    points: &[WeightedPoint],
    config: &GraphConfig,
) -> MatchOutcome {
    let outcome = matcher.match_scan_with(search, seed, points);
    let MatchOutcome::Matched {
        pose,
        inlier_fraction,
        information,
    } = outcome
    else {
        return outcome;
    };
    let d = 0.5 * config.closure_search_m;
    let agrees = [(d, 0.0), (-d, 0.0), (0.0, d), (0.0, -d)].iter().all(|&(dx, dy)| {
        let shifted = seed.compose(&Pose2::new(dx, dy, 0.0));
        match matcher.match_scan_with(search, &shifted, points) {
            MatchOutcome::Matched { pose: other, .. } => {
                let diff = [other.x_m - pose.x_m, other.y_m - pose.y_m, pose.between(&other).yaw_rad];
                agree_within(&information, diff, AGREE)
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

/// What a closure search found, for [`GraphLocaliser::apply`](crate::GraphLocaliser::apply).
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

#[cfg(test)]
mod agreement_tests {
    use super::{AGREE, agree_within};
    use crate::pose_filter::diag;

    #[test]
    fn a_re_seeded_match_may_wander_only_along_what_the_submap_observes_weakly() {
        // One long wall along x: y and heading (in units of their tolerances) observed 100×
        // better than x.
        let wall = diag(1e2, 1e4, 1e4 * (AGREE[0] / AGREE[2]).powi(2));
        assert!(agree_within(&wall, [0.15, 0.0, 0.0], AGREE), "15 cm along the wall");
        assert!(!agree_within(&wall, [0.0, 0.07, 0.0], AGREE), "7 cm across the wall");
        assert!(
            !agree_within(&wall, [0.0, 0.0, 2f64.to_radians()], AGREE),
            "2° of heading"
        );
        // Observed alike in every direction: the old 5 cm and 1°, a little tighter on their
        // diagonal.
        let even = diag(1e4, 1e4, 1e4 * (AGREE[0] / AGREE[2]).powi(2));
        assert!(!agree_within(&even, [0.06, 0.0, 0.0], AGREE));
        assert!(!agree_within(&even, [0.0, 0.0, 1.5f64.to_radians()], AGREE));
        // Within 5 cm and 1° always agrees, even with no information at all.
        for information in [even, wall, diag(0.0, 0.0, 0.0), diag(f64::NAN, 1.0, 1.0)] {
            assert!(agree_within(&information, [0.03, -0.03, 0.9f64.to_radians()], AGREE));
        }
        assert!(!agree_within(&diag(0.0, 0.0, 0.0), [0.08, 0.0, 0.0], AGREE));
    }

    #[test]
    fn heading_and_position_observed_together_agree_along_their_weak_combination() {
        // Seed 6's closure of r1 (the information of the match, x y yaw): the re-seeded match
        // 4.6 cm / −4.5 cm / 1.71° away, which the old test refused for the heading.
        let seen = [
            [31_332.4, -8_438.2, -59_953.2],
            [-8_438.2, 367_736.1, 515_122.3],
            [-59_953.2, 515_122.3, 796_473.2],
        ];
        assert!(agree_within(&seen, [0.046, -0.045, 1.71f64.to_radians()], AGREE));
        // Offsets along the combination it observes best (y with heading) are refused.
        assert!(!agree_within(&seen, [0.0, 0.045, 1.71f64.to_radians()], AGREE));
        assert!(!agree_within(&seen, [0.0, 0.06, 0.0], AGREE));
        assert!(!agree_within(&seen, [0.0, 0.0, 3f64.to_radians()], AGREE));
    }
}
