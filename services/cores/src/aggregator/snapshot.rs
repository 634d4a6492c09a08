//! The aggregator's state as a snapshot (issue 29: the scan log compacted, so that a restart
//! replays a bounded tail instead of the whole shift). A snapshot holds the maps, the laser
//! robots' reference as points, and per robot its map, its per-scan records (pose, frame,
//! stamp, latency, cost) and where its localiser stood ([`ResumePoint`]). Restored, every scan
//! in it is frozen (the frozen base is the snapshot's maps): a closure found after a restart
//! no longer moves the scans before it, which is the price of a bounded replay.

use super::Trajectory;
use super::{AggregatorState, Track};
use crate::durations::Durations;
use crate::localise_step::Localiser;
use crate::redraw::Drawn;
use config::Localisation;
use mapping::matcher::{MatcherConfig, ScanMatcher, WeightedPoint};
use mapping::{
    GraphLocaliser, GridParts, GridPartsError, LastScan, OccupancyGrid, OwnScans, ReferenceSnapshot, ResumePoint,
    ScanLocaliser,
};
use pose::Pose2;
use proto::SensorKind;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// One robot in a snapshot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackSnapshot {
    /// Its sensor.
    pub sensor: SensorKind,
    /// Its own map.
    pub grid: GridParts,
    /// Its trajectory: the rows not handed off to disk and a sparse path of those that were.
    pub trajectory: Trajectory,
    /// The odometry pose and stamp (ns) of the last merged scan.
    pub last_odometry: Option<(Pose2, u64)>,
    /// Scans merged.
    pub merged: u64,
    /// Stamp-to-merge latencies of the live merges, counted.
    pub latencies: Durations,
    /// Merge costs of the live merges, counted.
    pub merge_costs: Durations,
    /// Where its localiser stood (`None`: it has none).
    pub localiser: Option<ResumePoint>,
}

/// Everything merged, as a snapshot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AggregatorSnapshot {
    /// The merged map.
    pub merged: GridParts,
    /// The laser robots' scans as points in the common frame (what robots match against).
    pub laser_reference: Vec<WeightedPoint>,
    /// Per robot.
    pub tracks: BTreeMap<String, TrackSnapshot>,
}

impl AggregatorSnapshot {
    /// Scans it holds over all robots.
    pub fn scans(&self) -> u64 {
        self.tracks.values().map(|t| t.merged).sum()
    }
}

/// A snapshot to draw: the grids copied, the scans shared ([`AggregatorState::snapshot_job`]).
#[derive(Debug)]
pub struct SnapshotJob {
    merged: OccupancyGrid,
    laser_reference: ReferenceSnapshot,
    tracks: BTreeMap<String, TrackJob>,
}

#[derive(Debug)]
struct TrackJob {
    grid: OccupancyGrid,
    own: Option<OwnScans>,
    /// Everything else, its grid and own points not yet drawn.
    snapshot: TrackSnapshot,
}

impl SnapshotJob {
    /// The snapshot (run it anywhere).
    pub fn finish(self) -> AggregatorSnapshot {
        let tracks = (self.tracks.into_iter())
            .map(|(id, job)| {
                let mut snapshot = job.snapshot;
                snapshot.grid = job.grid.into_parts();
                if let (Some(point), Some(own)) = (snapshot.localiser.as_mut(), job.own) {
                    point.own_points = own.points();
                }
                (id, snapshot)
            })
            .collect();
        AggregatorSnapshot {
            merged: self.merged.into_parts(),
            laser_reference: self.laser_reference.mean_points(),
            tracks,
        }
    }
}

/// Why a snapshot cannot be restored.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// Restoring is for a fresh state only.
    #[error("snapshot: the state already holds {0} merged scans (restore into a fresh one)")]
    NotFresh(u64),
    /// A robot's records disagree or are not plausible.
    #[error("snapshot: robot '{robot}': {why}")]
    Track {
        /// The robot.
        robot: String,
        /// What is wrong.
        why: String,
    },
    /// The merged map or the laser reference reaches beyond the area and the sensors' reach.
    #[error("snapshot: the merged map or the laser reference reaches outside ±{0} m")]
    OutsideArea(f64),
    /// A map is not a grid.
    #[error("snapshot: {map}: {error}")]
    Grid {
        /// Which map.
        map: String,
        /// What is wrong.
        error: GridPartsError,
    },
}

/// Every x and y of `points` lies within ±`bound_m`.
fn within(bound_m: f64, mut points: impl Iterator<Item = (f64, f64)>) -> bool {
    points.all(|(x, y)| x.abs() <= bound_m && y.abs() <= bound_m)
}

/// The grid's whole extent lies within ±`bound_m` (a map far out would make the next scan
/// grow it across the distance).
fn grid_within(bound_m: f64, g: &GridParts) -> bool {
    let size = |n: usize| n as f64 * g.config.resolution_m;
    let (x1, y1) = (g.origin_x_m + size(g.width), g.origin_y_m + size(g.height));
    within(bound_m, [(g.origin_x_m, g.origin_y_m), (x1, y1)].into_iter())
}

fn check_track(robot: &str, t: &TrackSnapshot, bounds: (f64, f64)) -> Result<(), SnapshotError> {
    let (area_m, reach_m) = bounds;
    let bad = |why: String| {
        Err(SnapshotError::Track {
            robot: robot.to_owned(),
            why,
        })
    };
    if let Err(why) = proto::keys::check_id(robot) {
        return bad(why);
    }
    let n = t.trajectory.len();
    if let Err(why) = t.trajectory.check() {
        return bad(format!("its trajectory: {why}"));
    }
    if t.merged != n as u64 {
        return bad(format!("{} merged, {n} scans in its trajectory", t.merged));
    }
    let counted = [&t.latencies, &t.merge_costs];
    if counted.iter().any(|d| !d.is_consistent() || d.count() > t.merged) {
        return bad("latencies or costs: counts that do not add up, or more than scans".into());
    }
    if let Some(i) =
        (t.trajectory.kept_poses()).position(|p| !p.is_finite() || !within(area_m, [(p.x_m, p.y_m)].into_iter()))
    {
        return bad(format!("pose {i} is not finite or outside the area (±{area_m} m)"));
    }
    if !grid_within(area_m + reach_m, &t.grid) {
        return bad(format!(
            "its map reaches outside the area (±{area_m} m and the sensors' reach)"
        ));
    }
    if t.last_odometry.is_some_and(|(p, _)| !p.is_finite()) || (n > 0) != t.last_odometry.is_some() {
        return bad("its last odometry is missing or not finite".into());
    }
    let points = t
        .localiser
        .iter()
        .flat_map(|l| l.front_points.iter().chain(&l.own_points));
    if points
        .into_iter()
        .any(|p| !(p.x_m.is_finite() && p.y_m.is_finite() && p.weight.is_finite()))
    {
        return bad("a localiser map point is not finite".into());
    }
    Ok(())
}

fn grid_of(map: &str, parts: GridParts) -> Result<OccupancyGrid, SnapshotError> {
    OccupancyGrid::from_parts(parts).map_err(|error| SnapshotError::Grid {
        map: map.to_owned(),
        error,
    })
}

impl AggregatorState {
    /// The state as a snapshot, drawn at once (see [`Self::snapshot_job`]).
    pub fn snapshot(&self) -> AggregatorSnapshot {
        self.snapshot_job().finish()
    }

    /// What a snapshot is drawn from, taken cheaply here (copies of the grids and the per-scan
    /// records, shared scans): draw it with [`SnapshotJob::finish`] beside the merging (a
    /// pose-graph robot's own map alone took ~80 ms). Take it when no localiser is out on a
    /// merging thread ([`crate::MergePipeline::snapshot_job`]): a robot whose localiser is out
    /// is taken without one and starts matching afresh after a restore.
    pub fn snapshot_job(&self) -> SnapshotJob {
        let tracks = (self.tracks.iter())
            .map(|(id, t)| {
                let (localiser, own) = match &t.localiser {
                    Some(Localiser::Step(l)) => (Some(l.resume_point()), None),
                    Some(Localiser::Graph(l)) => {
                        let (point, own) = l.resume_parts();
                        (Some(point), Some(own))
                    }
                    None => (None, None),
                };
                let track = TrackJob {
                    grid: t.grid.clone(),
                    own,
                    snapshot: TrackSnapshot {
                        sensor: t.sensor,
                        grid: GridParts::default(),
                        trajectory: t.trajectory.clone(),
                        last_odometry: t.last_odometry,
                        merged: t.merged,
                        latencies: t.latencies.clone(),
                        merge_costs: t.merge_costs.clone(),
                        localiser,
                    },
                };
                (id.clone(), track)
            })
            .collect();
        SnapshotJob {
            merged: self.merged.clone(),
            laser_reference: self.laser_reference.snapshot(),
            tracks,
        }
    }

    /// Goes on from `snapshot` (into a fresh state; this state's configuration stays, the
    /// localisers are rebuilt for it). Every scan in the snapshot is frozen; all map tiles are
    /// dirty (a restarted aggregator publishes its whole map).
    pub fn restore(&mut self, snapshot: AggregatorSnapshot) -> Result<(), SnapshotError> {
        let held = self.scans_merged();
        if held > 0 {
            return Err(SnapshotError::NotFresh(held));
        }
        let p = &self.plausibility;
        let laser_m = p
            .laser_max_range_m
            .values()
            .copied()
            .fold(p.unknown_laser_max_range_m, f64::max);
        let bounds = (p.area_half_extent_m, laser_m.max(p.omnicam_max_range_m) + 1.0);
        for (robot, track) in &snapshot.tracks {
            check_track(robot, track, bounds)?;
        }
        let everywhere = bounds.0 + bounds.1;
        if !grid_within(everywhere, &snapshot.merged)
            || !within(everywhere, snapshot.laser_reference.iter().map(|p| (p.x_m, p.y_m)))
        {
            return Err(SnapshotError::OutsideArea(everywhere));
        }
        // Every grid checked before anything here changes: a refused snapshot leaves the state
        // fresh (the caller may try an older one).
        let merged = grid_of("the merged map", snapshot.merged)?;
        let mut grids = BTreeMap::new();
        for (robot, t) in &snapshot.tracks {
            grids.insert(
                robot.clone(),
                grid_of(&format!("robot '{robot}''s map"), t.grid.clone())?,
            );
        }
        let mut reference = ScanMatcher::new(MatcherConfig::default());
        reference.add(&Pose2::new(0.0, 0.0, 0.0), &snapshot.laser_reference);
        self.laser_reference = mapping::SharedReference::new(reference);
        let mut tracks = BTreeMap::new();
        for ((robot, t), grid) in snapshot.tracks.into_iter().zip(grids.into_values()) {
            let localiser = match (&t.localiser, t.trajectory.last(), t.last_odometry) {
                (Some(point), Some(&pose), Some((odometry, _))) => {
                    let last = LastScan { pose, odometry };
                    let path: Vec<Pose2> = t.trajectory.kept_poses().copied().collect();
                    let trajectory = (t.trajectory.len(), path.as_slice());
                    self.resumed_localiser(&robot, t.sensor, point, last, trajectory)
                }
                _ => self.new_track(&robot, t.sensor).localiser,
            };
            let n = t.trajectory.len();
            let track = Track {
                sensor: t.sensor,
                grid,
                localises: localiser.is_some(),
                localiser,
                beams: Vec::new(),
                beams_from: n,
                frozen_scans: n,
                closure_job: None,
                pending_reference: Vec::new(),
                trajectory: t.trajectory,
                last_odometry: t.last_odometry,
                merged: t.merged,
                latencies: t.latencies,
                merge_costs: t.merge_costs,
                last_merge_cost_ns: 0,
                moved_in_points: 0,
                points_on_robots: 0,
                reach_m: self.reach_m,
            };
            tracks.insert(robot, track);
        }
        let robots = (tracks.iter())
            .map(|(id, t)| (id.clone(), (t.grid.clone(), t.trajectory.len())))
            .collect();
        self.frozen = Arc::new(Drawn {
            merged: merged.clone(),
            robots,
            caught_up: false,
        });
        self.merged = merged;
        self.tracks = tracks;
        self.mark_all_dirty();
        Ok(())
    }

    /// A robot's localiser going on from `point` after `last` (`trajectory`: its poses so far).
    fn resumed_localiser(
        &self,
        robot: &str,
        sensor: SensorKind,
        point: &ResumePoint,
        last: LastScan,
        trajectory: (usize, &[Pose2]),
    ) -> Option<Localiser> {
        let noise = self.odometry_noise.get(robot).copied().unwrap_or_default();
        let fused = MatcherConfig::fusing(super::range_sensor(sensor));
        match self.localisation {
            Localisation::ScanMatching => Some(Localiser::Step(Box::new(
                ScanLocaliser::new(self.matcher_config, None).resumed(point, last.pose, last.odometry),
            ))),
            Localisation::CooperativeScanMatching => Some(Localiser::Step(Box::new(
                ScanLocaliser::fusing(fused, noise, None).resumed(point, last.pose, last.odometry),
            ))),
            Localisation::PoseGraph => Some(Localiser::Graph(Box::new(GraphLocaliser::resumed(
                fused,
                noise,
                self.graph_config,
                point,
                last,
                trajectory,
            )))),
            Localisation::GroundTruth | Localisation::Odometry => None,
        }
    }
}
