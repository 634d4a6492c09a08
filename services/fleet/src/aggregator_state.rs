//! The aggregator's logic, free of middleware: localises each robot's scans (ground truth,
//! odometry, or scan matching seeded by the odometry increment), merges them into one
//! occupancy grid and a grid per robot, tracks which map tiles changed, and keeps the
//! statistics of the run (scans merged, end-to-end latency).

use eval::mapping::{LASER_SIGMA_M, ScanData, omnicam_sigma_m};
use mapping::grid::{BeamKind, GridConfig};
use mapping::matcher::{MatchOutcome, MatcherConfig, ScanMatcher};
use mapping::{OccupancyGrid, Pose};
use proto::messages::{FLAG_HIT, FLAG_MAX};
use proto::{MapTile, SensorKind};
use std::collections::{BTreeMap, BTreeSet};
use world::scenario::Localisation;

/// Map tiles are this many cells square.
pub const TILE_CELLS: i64 = 64;

/// Why a scan was not merged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MergeError {
    /// The key names another robot than the message.
    #[error("scan of robot '{message}' arrived on the key of robot '{key}'")]
    WrongKey {
        /// Robot in the key.
        key: String,
        /// Robot in the message.
        message: String,
    },
    /// Ground-truth localisation needs a ground-truth pose.
    #[error("scan {seq} of robot '{robot}' has no ground-truth pose (localisation = ground_truth)")]
    NoGroundTruth {
        /// Robot.
        robot: String,
        /// Scan sequence.
        seq: u64,
    },
}

/// One robot as the aggregator sees it.
#[derive(Debug)]
pub struct Track {
    /// Its sensor.
    pub sensor: SensorKind,
    /// Its own map.
    pub grid: OccupancyGrid,
    matcher: Option<ScanMatcher>,
    last_odometry: Option<Pose>,
    /// Estimated poses, one per merged scan.
    pub estimate: Vec<Pose>,
    /// Ground-truth poses (simulation), one per merged scan that had one.
    pub truth: Vec<Pose>,
    /// Scans merged.
    pub merged: u64,
    /// Frame stamp to merge, nanoseconds, per merged scan.
    pub latencies_ns: Vec<u64>,
    /// Scan-matching outcomes: matched, poor, no map or too few points.
    pub outcomes: [u64; 3],
}

/// Everything merged so far.
#[derive(Debug)]
pub struct AggregatorState {
    localisation: Localisation,
    grid_config: GridConfig,
    matcher_config: MatcherConfig,
    /// The merged map.
    pub merged: OccupancyGrid,
    /// Per-robot tracks by id.
    pub tracks: BTreeMap<String, Track>,
    dirty: BTreeSet<(i64, i64)>,
    reach_m: f64,
}

fn pose_of(p: &proto::Pose2D) -> Pose {
    Pose::new(p.x_m, p.y_m, p.yaw_rad)
}

/// Beams for the grid and weighted points for the matcher.
fn scan_data(scan: &proto::RangeScan) -> ScanData {
    let mut data = ScanData::default();
    for ((&b, &r), &flag) in scan.bearings_rad.iter().zip(&scan.ranges_m).zip(&scan.flags) {
        let (b, r) = (f64::from(b), f64::from(r));
        let kind = match flag {
            FLAG_HIT => BeamKind::Hit,
            FLAG_MAX => BeamKind::Max,
            _ => BeamKind::Ignore,
        };
        let sigma = match scan.sensor {
            SensorKind::Omnicam => omnicam_sigma_m(r),
            SensorKind::Laser => LASER_SIGMA_M,
        };
        data.push(b, r, kind, sigma);
    }
    data
}

impl AggregatorState {
    /// An empty map. `reach_m` bounds the area a scan can change (for tile tracking).
    pub fn new(localisation: Localisation, reach_m: f64) -> Self {
        let grid_config = GridConfig::default();
        Self {
            localisation,
            grid_config,
            matcher_config: MatcherConfig::default(),
            merged: OccupancyGrid::new(grid_config),
            tracks: BTreeMap::new(),
            dirty: BTreeSet::new(),
            reach_m,
        }
    }

    /// Scans merged over all robots.
    pub fn scans_merged(&self) -> u64 {
        self.tracks.values().map(|t| t.merged).sum()
    }

    /// Localises and merges one scan that arrived on `key_robot`'s key at `now_ns`.
    pub fn merge(&mut self, key_robot: &str, scan: &proto::RangeScan, now_ns: u64) -> Result<Pose, MergeError> {
        if key_robot != scan.robot_id {
            return Err(MergeError::WrongKey {
                key: key_robot.to_owned(),
                message: scan.robot_id.clone(),
            });
        }
        if self.localisation == Localisation::GroundTruth && scan.ground_truth_pose.is_none() {
            return Err(MergeError::NoGroundTruth {
                robot: scan.robot_id.clone(),
                seq: scan.seq,
            });
        }
        let (grid_config, matcher_config, localisation) = (self.grid_config, self.matcher_config, self.localisation);
        let track = self.tracks.entry(scan.robot_id.clone()).or_insert_with(|| Track {
            sensor: scan.sensor,
            grid: OccupancyGrid::new(grid_config),
            matcher: (localisation == Localisation::ScanMatching).then(|| ScanMatcher::new(matcher_config)),
            last_odometry: None,
            estimate: Vec::new(),
            truth: Vec::new(),
            merged: 0,
            latencies_ns: Vec::new(),
            outcomes: [0; 3],
        });
        let ScanData { beams, points } = scan_data(scan);
        let odometry = pose_of(&scan.odometry_pose);
        let pose = match localisation {
            Localisation::GroundTruth => scan.ground_truth_pose.as_ref().map_or(odometry, pose_of),
            Localisation::Odometry => odometry,
            Localisation::ScanMatching => {
                // The first scan sits at the robot's known start (its odometry origin).
                let predicted = match (track.estimate.last(), track.last_odometry) {
                    (Some(last), Some(odo)) => last.compose(&odo.between(&odometry)),
                    _ => odometry,
                };
                let matcher = track.matcher.get_or_insert_with(|| ScanMatcher::new(matcher_config));
                let pose = match matcher.match_scan(&predicted, &points) {
                    MatchOutcome::Matched { pose, .. } => {
                        track.outcomes[0] += 1;
                        pose
                    }
                    MatchOutcome::Poor { .. } => {
                        track.outcomes[1] += 1;
                        predicted
                    }
                    MatchOutcome::NoMap | MatchOutcome::TooFewPoints(_) => {
                        track.outcomes[2] += 1;
                        predicted
                    }
                };
                matcher.add(&pose, &points);
                pose
            }
        };
        track.last_odometry = Some(odometry);
        track.grid.insert(&pose, &beams);
        track.estimate.push(pose);
        if let Some(t) = &scan.ground_truth_pose {
            track.truth.push(pose_of(t));
        }
        track.merged += 1;
        track.latencies_ns.push(now_ns.saturating_sub(scan.stamp_ns));
        self.merged.insert(&pose, &beams);
        self.mark_dirty(&pose);
        Ok(pose)
    }

    fn mark_dirty(&mut self, pose: &Pose) {
        let r = self.reach_m + 0.5;
        let cell = self.grid_config.resolution_m * TILE_CELLS as f64;
        let tile = |v: f64| (v / cell).floor() as i64;
        for ty in tile(pose.y_m - r)..=tile(pose.y_m + r) {
            for tx in tile(pose.x_m - r)..=tile(pose.x_m + r) {
                self.dirty.insert((tx, ty));
            }
        }
    }

    /// The tiles changed since the last call (and forgets them).
    pub fn take_dirty_tiles(&mut self) -> Vec<MapTile> {
        let dirty = std::mem::take(&mut self.dirty);
        dirty.into_iter().map(|(tx, ty)| self.tile(tx, ty)).collect()
    }

    /// Every tile of the merged map.
    pub fn all_tiles(&self) -> Vec<MapTile> {
        let (w, h, ox, oy) = self.merged.extent();
        if w == 0 || h == 0 {
            return Vec::new();
        }
        let cell = self.grid_config.resolution_m * TILE_CELLS as f64;
        let tile = |v: f64| (v / cell).floor() as i64;
        let res = self.grid_config.resolution_m;
        let (x1, y1) = (ox + w as f64 * res, oy + h as f64 * res);
        let mut tiles = Vec::new();
        for ty in tile(oy)..=tile(y1) {
            for tx in tile(ox)..=tile(x1) {
                let t = self.tile(tx, ty);
                if t.log_odds_q4.iter().any(|&v| v != 0) {
                    tiles.push(t);
                }
            }
        }
        tiles
    }

    /// One tile of the merged map: log-odds in units of 1/16, cells in world-anchored indices.
    fn tile(&self, tx: i64, ty: i64) -> MapTile {
        let res = self.grid_config.resolution_m;
        let raster = self.merged.log_odds();
        let (x0, y0) = (tx * TILE_CELLS, ty * TILE_CELLS);
        let mut cells = Vec::with_capacity((TILE_CELLS * TILE_CELLS) as usize);
        for cy in y0..y0 + TILE_CELLS {
            for cx in x0..x0 + TILE_CELLS {
                let (x, y) = ((cx as f64 + 0.5) * res, (cy as f64 + 0.5) * res);
                let (rx, ry) = raster.cell_of(x, y);
                cells.push((raster.get(rx, ry) * 16.0).round().clamp(-127.0, 127.0) as i8);
            }
        }
        MapTile {
            x0_cell: x0,
            y0_cell: y0,
            width: TILE_CELLS as u32,
            height: TILE_CELLS as u32,
            log_odds_q4: cells,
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
