//! The map-building experiment (§4.3, §5.2): {omnicam, laser} x {dead reckoning on ground
//! truth, scan matching seeded by INS}, each map measured against the ground truth.

use crate::accuracy::{AccuracyError, scanner_params, train, trainer_index, training_frames};
use mapping::grid::{Beam, BeamKind, GridConfig, OccupancyGrid};
use mapping::matcher::{MatchOutcome, MatcherConfig, ScanMatcher, WeightedPoint};
use mapping::metrics::{MapMetrics, TrajectoryMetrics, TruthGrid, map_metrics, trajectory_metrics};
use mapping::pose::Pose;
use rangefinder::{BeamFlag, PolarScanner, RangeModel, RangeScan};
use serde::Serialize;
use world::{Scenario, SimWorld, Simulation};

/// Which sensor built a map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Sensor {
    /// The omnicam rangefinder (lookup-table range model).
    Omnicam,
    /// The trainer's laser.
    Laser,
}

/// How the robot was localised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Localisation {
    /// Dead reckoning with the ground truth: the map shows the sensor alone.
    GroundTruth,
    /// Scan matching against the map so far, seeded by the INS/odometry motion.
    ScanMatching,
}

/// One map and its figures.
#[derive(Debug, Clone, Serialize)]
pub struct MappingRun {
    /// Sensor.
    pub sensor: Sensor,
    /// Localisation.
    pub localisation: Localisation,
    /// Map quality.
    pub map: MapMetrics,
    /// Trajectory quality (zero error for ground truth).
    pub trajectory: TrajectoryMetrics,
    /// Scans matched well / poorly (kept the INS seed) / not matched (no map or few points).
    pub matched: usize,
    /// Poor matches.
    pub poor: usize,
    /// Scans not matched.
    pub unmatched: usize,
    /// The map.
    #[serde(skip)]
    pub grid: OccupancyGrid,
    /// The estimated trajectory.
    #[serde(skip)]
    pub estimate: Vec<Pose>,
    /// Per obstacle the laser cannot see (laser-transparent, or lower than the laser's scan
    /// plane): the share of its outline cells with an occupied map cell within 2 cells.
    pub laser_invisible_seen: Vec<(String, f64)>,
}

/// The whole experiment.
#[derive(Debug, Clone, Serialize)]
pub struct MappingReport {
    /// World name.
    pub world: String,
    /// Robot id.
    pub robot: String,
    /// Seed.
    pub seed: u64,
    /// Frames mapped.
    pub frames: u64,
    /// Frames used to train and calibrate first.
    pub training_frames: u64,
    /// Grid parameters.
    pub grid: GridConfig,
    /// Matcher parameters.
    pub matcher: MatcherConfig,
    /// Reach for the metrics (the omnicam's maximum range), metres.
    pub reach_m: f64,
    /// The INS/odometry trajectory's own error.
    pub odometry: TrajectoryMetrics,
    /// The four maps.
    pub runs: Vec<MappingRun>,
    /// Ground-truth trajectory.
    #[serde(skip)]
    pub truth: Vec<Pose>,
}

/// Range standard deviation of the omnicam at a distance: about half a pixel of range, which
/// grows with the square of the distance (≈1 cm at 1 m, ≈6 cm at 3.8 m at 1024x768).
pub fn omnicam_sigma_m(range_m: f64) -> f64 {
    0.01 + 0.004 * range_m * range_m
}

/// Range standard deviation of the laser, metres.
pub const LASER_SIGMA_M: f64 = 0.02;

/// A scan as the grid (beams) and the matcher (weighted hit points, robot frame) use it.
#[derive(Debug, Clone, Default)]
pub struct ScanData {
    /// Every beam.
    pub beams: Vec<Beam>,
    /// The hits as matcher points.
    pub points: Vec<WeightedPoint>,
}

impl ScanData {
    /// Adds a beam; a hit also becomes a matcher point weighted 1/σ².
    pub fn push(&mut self, bearing_rad: f64, range_m: f64, kind: BeamKind, sigma_m: f64) {
        if kind == BeamKind::Hit {
            self.points.push(WeightedPoint {
                x_m: range_m * bearing_rad.cos(),
                y_m: range_m * bearing_rad.sin(),
                weight: sigma_m.powi(-2),
            });
        }
        self.beams.push(Beam {
            bearing_rad,
            range_m,
            kind,
        });
    }
}

pub(crate) fn omnicam_data(scan: &RangeScan) -> ScanData {
    let mut data = ScanData::default();
    for i in 0..scan.len() {
        let kind = match scan.flag[i] {
            BeamFlag::Hit => BeamKind::Hit,
            BeamFlag::Max => BeamKind::Max,
            BeamFlag::Min | BeamFlag::Rejected => BeamKind::Ignore,
        };
        data.push(
            scan.bearing_rad[i],
            scan.range_m[i],
            kind,
            omnicam_sigma_m(scan.range_m[i]),
        );
    }
    data
}

pub(crate) fn laser_data(scan: &world::LaserScan) -> ScanData {
    let mut data = ScanData::default();
    for (i, &r) in scan.ranges_m.iter().enumerate() {
        let kind = if r < scan.max_range_m {
            BeamKind::Hit
        } else {
            BeamKind::Max
        };
        data.push(scan.bearing_rad(i), r, kind, LASER_SIGMA_M);
    }
    data
}

fn pose_of(p: world::Pose2) -> Pose {
    Pose::new(p.x_m, p.y_m, p.yaw_rad)
}

/// The ground truth of a world at `resolution_m`: every wall segment and closed object.
pub fn truth_grid(world: &SimWorld, resolution_m: f64) -> TruthGrid {
    let mut segments = Vec::new();
    let mut polygons = Vec::new();
    for o in &world.scene.obstacles {
        let pts: Vec<(f64, f64)> = o.points.iter().map(|p| (p.x, p.y)).collect();
        if o.closed {
            polygons.push(pts);
        } else {
            segments.extend(pts.windows(2).map(|w| (w[0], w[1])));
        }
    }
    TruthGrid::new(resolution_m, &segments, &polygons)
}

/// Runs the experiment: trains on the training segment, then maps the whole route four ways.
pub fn run_mapping(scenario: Scenario, robot: Option<&str>) -> Result<MappingReport, AccuracyError> {
    let params = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let index = trainer_index(&sim, robot)?;
    let training_frames = training_frames(&sim, &params)?;
    let trained = train(&mut sim, index, training_frames, &params)?;
    let camera = *sim.robots[index].camera();
    let g = camera.geometry;
    let stride = g.width_px as usize * 3;
    let model = RangeModel::Lookup(trained.lookup.clone());
    let scanner = PolarScanner::new(g, stride, &model, scanner_params(&params))?;
    let mut frame = vec![0u8; g.pixel_count() * 3];
    let (mut radii, mut scan) = (Vec::new(), RangeScan::default());
    let mut omni = Vec::new();
    let mut laser = Vec::new();
    let mut truth = Vec::new();
    let mut odometry = Vec::new();
    for k in 0..sim.frame_count {
        sim.render_frame(index, k, &mut frame, stride, None)
            .map_err(|source| AccuracyError::Render { frame: k, source })?;
        scanner.scan(&frame, &trained.classifier, &model, &mut radii, &mut scan)?;
        omni.push(omnicam_data(&scan));
        let Some(l) = sim.laser_scan(index, k) else {
            return Err(AccuracyError::NoTrainer);
        };
        laser.push(laser_data(&l));
        truth.push(pose_of(sim.true_pose(index, k)));
        odometry.push(pose_of(sim.robots[index].odometry[k as usize]));
    }
    let grid_config = GridConfig::default();
    let matcher_config = MatcherConfig::default();
    let truth_raster = truth_grid(&sim.world, grid_config.resolution_m);
    let reach_m = params.max_range_m;
    let mut runs = Vec::new();
    for sensor in [Sensor::Omnicam, Sensor::Laser] {
        let data = if sensor == Sensor::Omnicam { &omni } else { &laser };
        for localisation in [Localisation::GroundTruth, Localisation::ScanMatching] {
            let mut grid = OccupancyGrid::new(grid_config);
            let mut matcher = ScanMatcher::new(matcher_config);
            let mut estimate: Vec<Pose> = Vec::with_capacity(data.len());
            let (mut matched, mut poor, mut unmatched) = (0, 0, 0);
            for (k, scan) in data.iter().enumerate() {
                let pose = match localisation {
                    Localisation::GroundTruth => truth[k],
                    Localisation::ScanMatching => {
                        let predicted = match estimate.last() {
                            None => truth[0], // known start pose in the common frame
                            Some(last) => last.compose(&odometry[k - 1].between(&odometry[k])),
                        };
                        match matcher.match_scan(&predicted, &scan.points) {
                            MatchOutcome::Matched { pose, .. } => {
                                matched += 1;
                                pose
                            }
                            MatchOutcome::Poor { .. } => {
                                poor += 1;
                                predicted
                            }
                            MatchOutcome::NoMap | MatchOutcome::TooFewPoints(_) => {
                                unmatched += 1;
                                predicted
                            }
                        }
                    }
                };
                grid.insert(&pose, &scan.beams);
                if localisation == Localisation::ScanMatching {
                    matcher.add(&pose, &scan.points);
                }
                estimate.push(pose);
            }
            let laser_invisible_seen = laser_invisible(&sim, index)
                .iter()
                .map(|o| (o.name.clone(), outline_seen(&grid, o)))
                .collect();
            runs.push(MappingRun {
                laser_invisible_seen,
                sensor,
                localisation,
                map: map_metrics(&grid, &truth_raster, &truth, reach_m, 2),
                trajectory: trajectory_metrics(&estimate, &truth),
                matched,
                poor,
                unmatched,
                grid,
                estimate,
            });
        }
    }
    Ok(MappingReport {
        world: sim.world.name.clone(),
        robot: sim.robots[index].config.id.clone(),
        seed: sim.scenario.run.seed,
        frames: sim.frame_count,
        training_frames,
        grid: grid_config,
        matcher: matcher_config,
        reach_m,
        odometry: trajectory_metrics(&odometry, &truth),
        runs,
        truth,
    })
}

fn laser_invisible(sim: &Simulation, robot: usize) -> Vec<&world::scene::Obstacle> {
    let mount = sim.robots[robot]
        .laser
        .as_ref()
        .map_or(0.0, |l| l.config.mount_height_m);
    sim.world
        .scene
        .obstacles
        .iter()
        .filter(|o| o.laser == world::scenario::LaserBehaviour::Transparent || o.height_m <= mount)
        .collect()
}

/// Share of an obstacle's outline (sampled every 5 cm) with an occupied cell within 2 cells.
fn outline_seen(grid: &OccupancyGrid, o: &world::scene::Obstacle) -> f64 {
    let n = o.points.len();
    let edges = if o.closed { n } else { n - 1 };
    let (mut seen, mut total) = (0usize, 0usize);
    let r = grid.config.resolution_m;
    for e in 0..edges {
        let (a, b) = (o.points[e], o.points[(e + 1) % n]);
        let steps = ((b.x - a.x).hypot(b.y - a.y) / 0.05).ceil().max(1.0) as usize;
        for k in 0..steps {
            let t = k as f64 / steps as f64;
            let (x, y) = (a.x + (b.x - a.x) * t, a.y + (b.y - a.y) * t);
            total += 1;
            let near = (-2..=2).any(|dy| {
                (-2..=2).any(|dx| {
                    grid.state_at(x + f64::from(dx) * r, y + f64::from(dy) * r) == mapping::grid::CellState::Occupied
                })
            });
            seen += usize::from(near);
        }
    }
    seen as f64 / total.max(1) as f64
}

/// The mapping report in Markdown.
pub fn mapping_markdown(r: &MappingReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Map building (§4.3): {} — robot `{}`, seed {}\n",
        r.world, r.robot, r.seed
    );
    let _ = writeln!(
        out,
        "{} frames mapped; the first {} also trained the histogram and calibrated the lookup table. \
         Grid {} m; metrics within {} m of the true trajectory, occupied cells matched within {} cells. \
         The INS/odometry alone ends with ATE RMSE {:.3} m (max {:.3} m) over {:.1} m.\n",
        r.frames,
        r.training_frames,
        r.grid.resolution_m,
        r.reach_m,
        r.runs.first().map_or(0, |x| x.map.tolerance_cells),
        r.odometry.ate_rmse_m,
        r.odometry.max_error_m,
        r.odometry.path_m
    );
    let _ = writeln!(
        out,
        "| sensor | localisation | occupied precision | recall | F1 | free IoU | coverage | ATE RMSE | max error | RPE per m | matched / poor / unmatched |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|");
    for run in &r.runs {
        let _ = writeln!(
            out,
            "| {:?} | {:?} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} m | {:.3} m | {:.4} | {} / {} / {} |",
            run.sensor,
            run.localisation,
            run.map.occupied_precision,
            run.map.occupied_recall,
            run.map.occupied_f1,
            run.map.free_iou,
            run.map.coverage,
            run.trajectory.ate_rmse_m,
            run.trajectory.max_error_m,
            run.trajectory.rpe_per_m,
            run.matched,
            run.poor,
            run.unmatched
        );
    }
    let invisible: Vec<String> = r
        .runs
        .first()
        .map(|x| x.laser_invisible_seen.iter().map(|(n, _)| n.clone()).collect())
        .unwrap_or_default();
    if !invisible.is_empty() {
        let _ = writeln!(
            out,
            "\nObstacles the laser cannot see (laser-transparent or below its scan plane): share of each outline present in each map.\n"
        );
        let _ = writeln!(out, "| sensor | localisation | {} |", invisible.join(" | "));
        let _ = writeln!(out, "|---|---|{}", "---|".repeat(invisible.len()));
        for run in &r.runs {
            let cells: Vec<String> = run
                .laser_invisible_seen
                .iter()
                .map(|(_, f)| format!("{f:.2}"))
                .collect();
            let _ = writeln!(
                out,
                "| {:?} | {:?} | {} |",
                run.sensor,
                run.localisation,
                cells.join(" | ")
            );
        }
    }
    let _ = writeln!(
        out,
        "\nMaps: `map_{{omnicam,laser}}_{{ground_truth,scan_matching}}.png` (obstacles black, cleared grey, free white, unknown blue-grey; true trajectory green, estimate red) with `.pgm` + `.yaml` for ROS map_server."
    );
    out
}
