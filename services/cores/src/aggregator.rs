//! The aggregator's logic, free of middleware: localises each robot's scans (ground truth,
//! odometry, or scan matching seeded by the odometry increment), merges them into one
//! occupancy grid and a grid per robot, tracks which map tiles changed, and keeps the
//! statistics of the run (scans merged, end-to-end latency). It never sees the simulator's
//! world: maps and trajectories are judged against the truth after the run (`eval`).

use crate::change_objects::SeenAt;
use crate::durations::Durations;
use crate::localise_step::Localiser;
pub use crate::localise_step::{Localise, Localised};
use crate::plausibility::Plausibility;
use crate::redraw::{Drawn, Redraw};
use config::Localisation;
use mapping::grid::{Beam, BeamKind, GridConfig};
use mapping::matcher::{MatcherConfig, ScanMatcher, WeightedPoint};
use mapping::{
    BuiltReference, ClosureCounts, GraphConfig, GraphLocaliser, MatchCounts, OccupancyGrid, OdometryNoise, RangeSensor,
    ScanData, ScanLocaliser, SharedReference,
};
use pose::Pose2;
use proto::SensorKind;
use proto::messages::{FLAG_HIT, FLAG_HIT_UNTRUSTED, FLAG_MAX};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// Map tiles are this many cells square.
pub const TILE_CELLS: i64 = 64;

/// Why a scan was not merged.
pub use crate::admission::MergeError;

/// One robot as the aggregator sees it.
#[derive(Debug)]
pub struct Track {
    /// Its sensor.
    pub sensor: SensorKind,
    /// Its own map.
    pub grid: OccupancyGrid,
    localiser: Option<Localiser>,
    /// It localises by matching (its localiser may be out on a merging thread).
    localises: bool,
    /// The beams of each merged scan from `beams_from` on (to redraw the maps when a pose graph
    /// moves the poses); earlier ones are in the frozen maps.
    beams: Vec<Arc<[Beam]>>,
    /// Merged scans before the first whose beams are held.
    beams_from: usize,
    /// Scans its localiser froze (their poses no longer move): they go into the frozen maps.
    frozen_scans: usize,
    /// The pose graph's closure search in progress.
    closure_job: Option<std::thread::JoinHandle<mapping::ClosureResult>>,
    /// Laser robots' scans merged since this robot's last, for its matcher: added before its
    /// next scan is localised (in the same order as when added at once), not on the laser
    /// robot's merge.
    pending_reference: Vec<(Pose2, Arc<Vec<WeightedPoint>>)>,
    /// Estimated pose, frame number and stamp per merged scan (the settled ones handed off:
    /// [`AggregatorState::hand_off_settled_rows`]).
    pub trajectory: Trajectory,
    /// The odometry pose and stamp of the last merged scan (the plausibility of the next).
    last_odometry: Option<(Pose2, u64)>,
    /// Scans merged.
    pub merged: u64,
    /// Frame stamp to merge of the live merges (counted: a shift's worth in kilobytes).
    pub latencies: Durations,
    /// Wall time the aggregator spent on each live merge (localise + both maps), counted.
    pub merge_costs: Durations,
    /// The last live merge's cost, nanoseconds (for `merges.csv`).
    pub last_merge_cost_ns: u64,
    /// Its scan points left out of matching (and of the reference) since start: where its own
    /// map saw the floor free and nothing stand (something that moved in, issue 33).
    pub moved_in_points: u64,
    /// Its scan points left out of matching because they lay on another robot of the fleet
    /// (where that robot's own estimate puts it), since start.
    pub points_on_robots: u64,
    /// Its longest beam merged, metres: how far from its poses its scans change the maps (a
    /// laser's reaches beyond the cameras' `reach_m`).
    reach_m: f64,
}

/// Trajectory rows handed off at once at least ([`AggregatorState::hand_off_settled_rows`]).
pub const HAND_OFF_ROWS: usize = 200;
/// A robot's last trajectory rows kept in memory whatever has settled.
pub const KEEP_ROWS: usize = 600;

/// Laser scans waiting for one robot's matcher at most (5 s of a 10 Hz laser).
const PENDING_REFERENCE_SCANS: usize = 50;

impl Track {
    /// Adds the oldest `scans` of the laser robots' scans merged since to this robot's matcher
    /// (in order: the rest follow before its next scan is matched).
    fn add_pending_reference(&mut self, scans: usize) {
        if let Some(localiser) = self.localiser.as_mut() {
            let scans = scans.min(self.pending_reference.len());
            for (pose, points) in self.pending_reference.drain(..scans) {
                localiser.add_reference(&pose, &points);
            }
        }
    }

    /// Scans its localiser froze: their poses no longer move.
    pub fn frozen_scans(&self) -> usize {
        self.frozen_scans
    }

    /// Scans whose beams it holds (the others are in the frozen maps).
    pub fn beams_held(&self) -> usize {
        self.beams.len()
    }

    /// Scans whose rows can never change again: frozen by its pose graph and folded into the
    /// frozen maps (every scan where poses never move). Not whether its localiser is here: it
    /// is out on a merging thread while a scan is matched (a robot whose localiser went with a
    /// panic has every scan frozen).
    fn settled_scans(&self, localisation: Localisation) -> usize {
        if localisation == Localisation::PoseGraph {
            self.frozen_scans.min(self.beams_from)
        } else {
            self.trajectory.len()
        }
    }

    /// The odometry pose and stamp (ns) of the last merged scan.
    pub fn last_odometry(&self) -> Option<(Pose2, u64)> {
        self.last_odometry
    }

    /// What admission reads of it.
    pub fn merged_so_far(&self) -> crate::admission::MergedSoFar<'_> {
        crate::admission::MergedSoFar {
            last_odometry: self.last_odometry,
            stamps_ns: self.trajectory.stamps_ns(),
            frame_seqs: self.trajectory.frame_seqs(),
        }
    }

    /// Laser robots' scans waiting for this robot's matcher.
    #[cfg(test)]
    pub(crate) fn pending_reference_scans(&self) -> usize {
        self.pending_reference.len()
    }

    /// Scan-matching outcomes so far (all zero unless localising by scan matching).
    pub fn match_counts(&self) -> MatchCounts {
        match &self.localiser {
            Some(Localiser::Step(l)) => l.counts,
            Some(Localiser::Graph(l)) => l.counts(),
            None => MatchCounts::default(),
        }
    }

    /// What the pose graph did (all zero unless `pose_graph`).
    pub fn closures(&self) -> ClosureCounts {
        match &self.localiser {
            Some(Localiser::Graph(l)) => l.closures,
            _ => ClosureCounts::default(),
        }
    }
}

/// Everything merged so far.
#[derive(Debug)]
pub struct AggregatorState {
    localisation: Localisation,
    grid_config: GridConfig,
    matcher_config: MatcherConfig,
    /// Each pose-graph robot's back end.
    graph_config: GraphConfig,
    /// The merged map.
    pub merged: OccupancyGrid,
    /// Every laser robot's scans at their estimated poses: the map a robot that joins starts
    /// matching against, and the map camera robots' closures are searched in
    /// (`cooperative_scan_matching`, `pose_graph`).
    laser_reference: SharedReference,
    /// Each robot's odometry noise model (robots not named: the default).
    odometry_noise: BTreeMap<String, OdometryNoise>,
    /// Per-robot tracks by id.
    pub tracks: BTreeMap<String, Track>,
    dirty: BTreeMap<(i64, i64), SeenAt>,
    /// The latest stamp and frame merged (the time of a redraw's or a restore's changes).
    latest_seen: SeenAt,
    reach_m: f64,
    redraw: Redraw,
    /// Every robot's frozen scans drawn (`Drawn::scans_of`: how many of each robot's).
    frozen: Arc<Drawn>,
    /// Tiles where scans moved since the running redraw's snapshot was taken.
    redraw_tiles: BTreeSet<(i64, i64)>,
    /// Tiles where scans moved before it: the running redraw changes them.
    tiles_in_redraw: BTreeSet<(i64, i64)>,
    /// A copy of the laser reference being built beside the merging.
    reference_copy: Option<std::thread::JoinHandle<BuiltReference>>,
    /// The robots of the fleet configuration (`None`: any robot is merged).
    fleet_robots: Option<BTreeSet<String>>,
    /// Which well-formed scans are plausible.
    plausibility: Plausibility,
    /// Each merge waits for its robot's closure search (as a replay does), so that where the
    /// scans come in the same order the poses come out the same (`with_back_end_awaited`).
    back_end_awaited: bool,
    /// Leave what moved in out of matching and enter its hits tentatively (default on;
    /// [`Self::with_moved_in_filter`]).
    moved_in_filter: bool,
}

fn range_sensor(sensor: SensorKind) -> RangeSensor {
    match sensor {
        SensorKind::Omnicam => RangeSensor::Omnicam,
        SensorKind::Laser => RangeSensor::Laser,
    }
}

/// Beams for the grid and weighted points for the matcher.
pub fn scan_data(scan: &proto::RangeScan) -> ScanData {
    let sensor = range_sensor(scan.sensor);
    let kind = |flag| match flag {
        FLAG_HIT => BeamKind::Hit,
        FLAG_MAX => BeamKind::Max,
        FLAG_HIT_UNTRUSTED => BeamKind::FreeTo,
        _ => BeamKind::Ignore,
    };
    let beams = (scan.bearings_rad.iter().zip(&scan.ranges_m).zip(&scan.flags))
        .map(|((&b, &r), &flag)| (f64::from(b), f64::from(r), kind(flag)));
    ScanData::of_beams(sensor, beams)
}

impl AggregatorState {
    /// An empty map. `reach_m` bounds the area a scan can change (for tile tracking).
    pub fn new(localisation: Localisation, reach_m: f64) -> Self {
        let grid_config = GridConfig::default();
        Self {
            localisation,
            grid_config,
            matcher_config: MatcherConfig::default(),
            graph_config: GraphConfig::default(),
            merged: OccupancyGrid::new(grid_config.forgetting_by_sight()),
            laser_reference: SharedReference::new(ScanMatcher::new(MatcherConfig::default())),
            odometry_noise: BTreeMap::new(),
            tracks: BTreeMap::new(),
            dirty: BTreeMap::new(),
            latest_seen: SeenAt::default(),
            reach_m,
            redraw: Redraw::default(),
            frozen: Arc::new(Drawn::empty(grid_config)),
            redraw_tiles: BTreeSet::new(),
            tiles_in_redraw: BTreeSet::new(),
            reference_copy: None,
            fleet_robots: None,
            plausibility: Plausibility::default(),
            back_end_awaited: false,
            moved_in_filter: true,
        }
    }

    /// Merges only these robots' scans (the fleet configuration's); others are refused.
    pub fn with_fleet_robots(mut self, ids: impl IntoIterator<Item = String>) -> Self {
        self.fleet_robots = Some(ids.into_iter().collect());
        self
    }

    /// Pose-graph robots' back ends use `config` (default: [`GraphConfig::default`]).
    pub fn with_graph_config(mut self, config: GraphConfig) -> Self {
        self.graph_config = config;
        self
    }

    /// Each merge waits for its robot's closure search to finish (default: no, the search
    /// runs beside and is applied when done). For lock-step runs: a live run's poses then
    /// depend on the order the scans came in only, not on when each search finished. The
    /// long shift's live map varied 0.94–0.98 in F1 with the searches' timing alone; its
    /// scans replayed in the same order, searches awaited, gave 0.980–0.984 (BENCHMARKS.md).
    pub fn with_back_end_awaited(mut self, awaited: bool) -> Self {
        self.back_end_awaited = awaited;
        self
    }

    /// Whether points that moved in (where a robot's own map saw the floor free and nothing
    /// stand) are left out of matching and their hits entered tentatively (default true;
    /// issue 33). Off, every scan is matched and drawn as it came (tests that rebuild a map
    /// from the scans as sent).
    pub fn with_moved_in_filter(mut self, on: bool) -> Self {
        self.moved_in_filter = on;
        self
    }

    /// Refuses scans outside these bounds (default: [`Plausibility::default`]).
    pub fn with_plausibility(mut self, plausibility: Plausibility) -> Self {
        self.plausibility = plausibility;
        self
    }

    /// Tells the localiser each robot's odometry noise (from the scenario's `[robots.odometry]`).
    pub fn with_odometry_noise(mut self, noise: BTreeMap<String, OdometryNoise>) -> Self {
        self.odometry_noise = noise;
        self
    }

    /// Whether a laser robot's merged scan joins what the other robots match against
    /// (`cooperative_scan_matching`, `pose_graph`): then a scan must not be matched before an
    /// earlier laser scan is merged, or it would miss it.
    pub fn shares_laser_scans(&self) -> bool {
        matches!(
            self.localisation,
            Localisation::CooperativeScanMatching | Localisation::PoseGraph
        )
    }

    /// Scans merged over all robots.
    pub fn scans_merged(&self) -> u64 {
        self.tracks.values().map(|t| t.merged).sum()
    }

    /// Takes every robot's settled trajectory rows out of memory, for the caller to keep on
    /// disk (the aggregator appends them to `trajectory_<id>.csv`), in batches of at least
    /// [`HAND_OFF_ROWS`] and keeping the last [`KEEP_ROWS`] (a resent scan is told a
    /// duplicate against them). Returns each robot's rows handed off, oldest first.
    pub fn hand_off_settled_rows(&mut self) -> Vec<(String, Vec<mapping::TrajectoryRow>)> {
        let localisation = self.localisation;
        let mut handed = Vec::new();
        for (id, track) in &mut self.tracks {
            let t = &track.trajectory;
            let upto = track.settled_scans(localisation).min(t.len().saturating_sub(KEEP_ROWS));
            if upto >= t.first() + HAND_OFF_ROWS {
                handed.push((id.clone(), track.trajectory.hand_off(upto)));
            }
        }
        handed
    }

    /// Localises and merges one scan that arrived on `key_robot`'s key at `now_ns`.
    /// `now_ns` is the aggregator's clock (nanoseconds since the UNIX epoch): the latency's end
    /// and what a stamp from the future is judged by.
    pub fn merge(&mut self, key_robot: &str, scan: &proto::RangeScan, now_ns: u64) -> Result<Pose2, MergeError> {
        let job = self.begin_merge(key_robot, scan, now_ns)?;
        let localised = job.run();
        Ok(self.end_merge(scan, localised, Some(now_ns)))
    }

    /// Merges a scan again from the aggregator's log after a restart: the same checks (against
    /// the clock `now_ns`) and localisation, but no latency or cost is recorded (they were, the
    /// first time).
    pub fn merge_replayed(&mut self, scan: &proto::RangeScan, now_ns: u64) -> Result<Pose2, MergeError> {
        let job = self.begin_merge(&scan.robot_id.clone(), scan, now_ns)?;
        let localised = job.run();
        Ok(self.end_merge(scan, localised, None))
    }

    /// The first step of a merge, on the merging thread: admits the scan and takes its robot's
    /// localiser out of its track with the laser scans it has not seen yet. The second step,
    /// [`Localise::run`], may run on another thread ([`crate::merge_pipeline`]) while other
    /// robots' scans are merged; the third, [`Self::end_merge`], puts the scan into the maps.
    /// Until then the robot's next scan must wait (its localiser is out).
    pub fn begin_merge(
        &mut self,
        key_robot: &str,
        scan: &proto::RangeScan,
        now_ns: u64,
    ) -> Result<Localise, MergeError> {
        let fleet = crate::admission::Admission {
            fleet_robots: self.fleet_robots.as_ref(),
            localisation: self.localisation,
            plausibility: &self.plausibility,
            now_ns,
        };
        let merged = self.tracks.get(&scan.robot_id).map(Track::merged_so_far);
        crate::admission::admit(scan, key_robot, merged, &fleet)?;
        let started = std::time::Instant::now();
        let others = if self.moved_in_filter {
            moved_in::other_robots(self.tracks.iter(), &scan.robot_id, scan.stamp_ns)
        } else {
            Vec::new()
        };
        if !self.tracks.contains_key(&scan.robot_id) {
            let track = self.new_track(&scan.robot_id, scan.sensor);
            self.tracks.insert(scan.robot_id.clone(), track);
        }
        let track = self
            .tracks
            .get_mut(&scan.robot_id)
            .ok_or_else(|| MergeError::UnknownRobot {
                robot: scan.robot_id.clone(),
            })?;
        let odometry = Pose2::from(scan.odometry_pose);
        let fixed_pose = match (self.localisation, &track.localiser) {
            (Localisation::GroundTruth, _) => Some(scan.ground_truth_pose.map_or(odometry, Pose2::from)),
            (_, None) => Some(odometry),
            (_, Some(_)) => None,
        };
        let mut data = scan_data(scan);
        if fixed_pose.is_none() && self.moved_in_filter {
            let (on_robots, on_free_floor) = moved_in::leave_out(track, odometry, &others, &mut data);
            track.points_on_robots += on_robots;
            track.moved_in_points += on_free_floor;
        }
        Ok(Localise {
            localiser: track.localiser.take(),
            pending_reference: std::mem::take(&mut track.pending_reference),
            data,
            odometry,
            fixed_pose,
            begin_ns: started.elapsed().as_nanos() as u64,
        })
    }

    /// A scan whose matching failed (its merging thread panicked: a bug), placed by dead
    /// reckoning from its robot's last merged scan, so that it is not lost. The robot's
    /// localiser went with the panic: its later scans follow its odometry.
    pub(crate) fn dead_reckoned(&self, scan: &proto::RangeScan) -> Localised {
        let odometry = Pose2::from(scan.odometry_pose);
        let last = self
            .tracks
            .get(&scan.robot_id)
            .and_then(|t| Some((*t.trajectory.last()?, t.last_odometry?.0)));
        let pose = last.map_or(odometry, |(estimate, last_odometry)| {
            estimate.compose(&last_odometry.between(&odometry))
        });
        Localised {
            localiser: None,
            data: scan_data(scan),
            pose,
            cost_ns: 0,
        }
    }

    /// The last step of a merge, on the merging thread: gives the robot its localiser back and
    /// puts the localised scan into its map and the merged map (and, from a laser robot, into
    /// the reference the others match against). `now_ns` is the merge's time for the latency
    /// (`None`: a replay, nothing recorded).
    pub fn end_merge(&mut self, scan: &proto::RangeScan, localised: Localised, now_ns: Option<u64>) -> Pose2 {
        let started = std::time::Instant::now();
        let Localised {
            localiser,
            data: ScanData { beams, points },
            pose,
            cost_ns,
        } = localised;
        // Out of the map while it is merged, so the laser robots' scans go to the others only.
        let mut track = match self.tracks.remove(&scan.robot_id) {
            Some(track) => track,
            None => self.new_track(&scan.robot_id, scan.sensor),
        };
        if localiser.is_some() {
            track.localiser = localiser;
        }
        if matches!(
            self.localisation,
            Localisation::CooperativeScanMatching | Localisation::PoseGraph
        ) && scan.sensor == SensorKind::Laser
        {
            // What moved in where this laser saw the floor free several times (a person, a
            // forklift, another robot) is mapped, but never matched against (issue 33).
            let (points, moved_in) = moved_in::static_points(&track.grid, &pose, points);
            track.moved_in_points += moved_in;
            self.share_laser_scan(&pose, &points);
        }
        track.grid.insert(&pose, &beams);
        self.merged.insert(&pose, &beams);
        let seen = SeenAt {
            stamp_ns: scan.stamp_ns,
            frame_seq: scan.frame_seq,
        };
        self.latest_seen = SeenAt {
            stamp_ns: self.latest_seen.stamp_ns.max(seen.stamp_ns),
            frame_seq: self.latest_seen.frame_seq.max(seen.frame_seq),
        };
        self.mark_dirty(&pose, &beams, seen);
        // Plausible ranges only reach here (admission refuses a range past the sensor).
        track.reach_m = (beams.iter().map(|b| b.range_m)).fold(track.reach_m, f64::max);
        if self.localisation == Localisation::PoseGraph {
            // Kept for redraws until its submap is frozen and folded into the frozen maps.
            track.beams.push(beams.into());
        } else {
            // Poses that never move are never redrawn.
            track.beams_from += 1;
        }
        track.trajectory.push(pose, scan.frame_seq, scan.stamp_ns);
        track.last_odometry = Some((Pose2::from(scan.odometry_pose), scan.stamp_ns));
        track.merged += 1;
        if let Some(now_ns) = now_ns {
            track.latencies.record(now_ns.saturating_sub(scan.stamp_ns));
        }
        // A replay merges hundreds of scans a second: waiting for each closure search keeps the
        // searches in step with the scans, as they were when the scans first came.
        self.back_end(&mut track, now_ns.is_none() || self.back_end_awaited);
        self.tracks.insert(scan.robot_id.clone(), track);
        self.redraw_beside(false);
        if let Some(track) = self.tracks.get_mut(&scan.robot_id)
            && now_ns.is_some()
        {
            track.last_merge_cost_ns = cost_ns + started.elapsed().as_nanos() as u64;
            track.merge_costs.record(track.last_merge_cost_ns);
        }
        pose
    }

    /// Brings the maps up to date with every pose correction so far: finishes every closure
    /// search, waits for a redraw in progress and draws one more if poses moved since it
    /// started. Call before the final maps.
    pub fn settle(&mut self) {
        let mut tracks = std::mem::take(&mut self.tracks);
        for track in tracks.values_mut() {
            while track.closure_job.is_some() {
                self.back_end(track, true);
            }
        }
        self.tracks = tracks;
        while self.redraw.busy() {
            self.redraw_beside(true);
        }
    }

    /// Redraws finished so far (pose corrections drawn into the maps).
    pub fn redraws(&self) -> u64 {
        self.redraw.finished
    }

    /// A robot seen for the first time. Its first scan sits at its known start (its odometry
    /// origin); in `cooperative_scan_matching` it matches against the laser robots' scans so far
    /// and its own, fusing each match with its odometry.
    fn new_track(&self, robot: &str, sensor: SensorKind) -> Track {
        let noise = self.odometry_noise.get(robot).copied().unwrap_or_default();
        let fused = MatcherConfig::fusing(range_sensor(sensor));
        let localiser = match self.localisation {
            Localisation::ScanMatching => {
                Some(Localiser::Step(Box::new(ScanLocaliser::new(self.matcher_config, None))))
            }
            Localisation::CooperativeScanMatching => Some(Localiser::Step(Box::new(
                ScanLocaliser::fusing(fused, noise, None).with_reference(&self.laser_reference.build_now()),
            ))),
            Localisation::PoseGraph => {
                let reference = (!self.laser_reference.is_empty()).then(|| self.laser_reference.build_now());
                let graph = GraphLocaliser::new(fused, noise, self.graph_config, None, reference.as_ref());
                Some(Localiser::Graph(Box::new(graph)))
            }
            Localisation::GroundTruth | Localisation::Odometry => None,
        };
        Track {
            sensor,
            grid: OccupancyGrid::new(self.grid_config),
            localises: localiser.is_some(),
            localiser,
            beams: Vec::new(),
            beams_from: 0,
            frozen_scans: 0,
            closure_job: None,
            pending_reference: Vec::new(),
            trajectory: Trajectory::default(),
            last_odometry: None,
            merged: 0,
            latencies: Durations::default(),
            merge_costs: Durations::default(),
            last_merge_cost_ns: 0,
            moved_in_points: 0,
            points_on_robots: 0,
            reach_m: self.reach_m,
        }
    }
}

/// The `q`-quantile (0..=1, nearest rank) of ascending `values`, or 0 for none.
pub fn quantile(values: &[u64], q: f64) -> u64 {
    if values.is_empty() {
        return 0;
    }
    let i = ((values.len() - 1) as f64 * q).round() as usize;
    values[i.min(values.len() - 1)]
}

mod back_end;
mod moved_in;
mod redrawing;
mod reference;
pub mod snapshot;
mod tiles;
pub mod trajectory;
pub use trajectory::Trajectory;
