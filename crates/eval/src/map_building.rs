//! The map-building experiment (§4.3, §5.2): {omnicam, laser} x {dead reckoning on ground
//! truth, scan matching seeded by INS}, each map measured against the ground truth.

use crate::accuracy::{AccuracyError, train, trainer_index, training_frames};
use mapping::grid::{BeamKind, GridConfig, OccupancyGrid};
use mapping::matcher::MatcherConfig;
use mapping::metrics::{MapMetrics, TrajectoryMetrics, TruthGrid, map_metrics, trajectory_metrics};
use mapping::{RangeSensor, ScanData, ScanLocaliser};
use pose::Pose2;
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

impl Sensor {
    /// The range noise model of its scans.
    pub fn range_sensor(self) -> mapping::RangeSensor {
        match self {
            Sensor::Omnicam => mapping::RangeSensor::Omnicam,
            Sensor::Laser => mapping::RangeSensor::Laser,
        }
    }
}

/// How the robot was localised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// Dead reckoning with the ground truth: the map shows the sensor alone.
    GroundTruth,
    /// Scan matching against the map so far, seeded by the INS/odometry motion.
    ScanMatching,
    /// The same, each match fused with the odometry prediction by their covariances
    /// (`mapping::PoseFilter`; the fleet's `cooperative_scan_matching` localises this way).
    FusedScanMatching,
    /// The fused front end with a pose-graph back end: submaps, verified loop closures at
    /// revisits, the map drawn at the optimised poses (`mapping::GraphLocaliser`).
    GraphScanMatching,
}

impl PoseSource {
    /// Its name in file names and reports.
    pub fn file_name(self) -> &'static str {
        match self {
            PoseSource::GroundTruth => "ground_truth",
            PoseSource::ScanMatching => "scan_matching",
            PoseSource::FusedScanMatching => "fused_scan_matching",
            PoseSource::GraphScanMatching => "graph_scan_matching",
        }
    }
}

/// One map and its figures.
#[derive(Debug, Clone, Serialize)]
pub struct MappingRun {
    /// Sensor.
    pub sensor: Sensor,
    /// PoseSource.
    pub localisation: PoseSource,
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
    /// Loop closures tried / kept / refused by the match or by the graph (`graph_scan_matching`).
    pub closures: mapping::ClosureCounts,
    /// The map.
    #[serde(skip)]
    pub grid: OccupancyGrid,
    /// The estimated trajectory.
    #[serde(skip)]
    pub estimate: Vec<Pose2>,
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
    pub truth: Vec<Pose2>,
}

pub(crate) fn omnicam_data(scan: &RangeScan) -> ScanData {
    let kind = |flag| match flag {
        BeamFlag::Hit => BeamKind::Hit,
        BeamFlag::Max => BeamKind::Max,
        BeamFlag::Min | BeamFlag::Rejected => BeamKind::Ignore,
    };
    ScanData::of_beams(
        RangeSensor::Omnicam,
        (0..scan.len()).map(|i| (scan.bearing_rad[i], scan.range_m[i], kind(scan.flag[i]))),
    )
}

pub(crate) fn laser_data(scan: &world::LaserScan) -> ScanData {
    let kind = |r| {
        if r < scan.max_range_m {
            BeamKind::Hit
        } else {
            BeamKind::Max
        }
    };
    ScanData::of_beams(
        RangeSensor::Laser,
        scan.ranges_m
            .iter()
            .enumerate()
            .map(|(i, &r)| (scan.bearing_rad(i), r, kind(r))),
    )
}

/// The ground truth of a world at `resolution_m`: every wall segment and closed object that
/// never moves (no actor, robot body or changed object: see [`truth_grid_of`]).
pub fn truth_grid(world: &SimWorld, resolution_m: f64) -> TruthGrid {
    truth_grid_of(&world.static_outlines(), resolution_m)
}

/// The truth grid of `outlines` (e.g. `SimWorld::outlines_standing_at` a time).
pub fn truth_grid_of(outlines: &[world::movers::TruthOutline], resolution_m: f64) -> TruthGrid {
    let mut segments = Vec::new();
    let mut polygons = Vec::new();
    for (closed, points) in outlines {
        let pts: Vec<(f64, f64)> = points.iter().map(|p| (p.x, p.y)).collect();
        if *closed {
            polygons.push(pts);
        } else {
            segments.extend(pts.windows(2).map(|w| (w[0], w[1])));
        }
    }
    TruthGrid::new(resolution_m, &segments, &polygons)
}

/// Runs the experiment: trains on the training segment, then maps the whole route four ways.
pub fn run_mapping(scenario: Scenario, robot: Option<&str>) -> Result<MappingReport, AccuracyError> {
    let mut params = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let index = trainer_index(&sim, robot)?;
    let training_frames = training_frames(&sim, &params)?;
    if params.is_auto() {
        let choice = crate::auto_select::choose(&mut sim, index, training_frames, &params)?;
        params = choice.applied_to(&params);
    }
    let trained = train(&mut sim, index, training_frames, &params)?;
    let camera = *sim.robots[index].camera();
    let g = camera.geometry;
    let stride = g.packed_stride_bytes();
    let model = RangeModel::Lookup(trained.lookup.clone());
    let scanner = PolarScanner::new(g, stride, &model, params.scanner_params())?;
    let mut frame = vec![0u8; g.packed_frame_bytes()];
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
        truth.push(sim.true_pose(index, k));
        odometry.push(sim.robots[index].odometry[k as usize]);
    }
    let grid_config = GridConfig::default();
    let matcher_config = MatcherConfig::default();
    let truth_raster = truth_grid(&sim.world, grid_config.resolution_m);
    let reach_m = params.max_range_m;
    let mut runs = Vec::new();
    for sensor in [Sensor::Omnicam, Sensor::Laser] {
        let data = if sensor == Sensor::Omnicam { &omni } else { &laser };
        for localisation in [
            PoseSource::GroundTruth,
            PoseSource::ScanMatching,
            PoseSource::FusedScanMatching,
            PoseSource::GraphScanMatching,
        ] {
            let o = &sim.robots[index].config.odometry;
            let noise = mapping::OdometryNoise::from_sigmas(
                o.translation_sigma_m_per_sqrt_m,
                o.heading_sigma_rad_per_sqrt_m,
                o.rotation_sigma_rad_per_sqrt_rad,
            );
            let (estimate, counts, closures) =
                localise(localisation, sensor.range_sensor(), noise, data, &odometry, &truth);
            // Drawn at the final poses (the graph moves earlier scans).
            let mut grid = OccupancyGrid::new(grid_config);
            for (pose, scan) in estimate.iter().zip(data) {
                grid.insert(pose, &scan.beams);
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
                matched: counts.matched as usize,
                poor: counts.poor as usize,
                unmatched: counts.unmatched as usize,
                closures,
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

/// Every scan's final pose by one localisation (the robot's known start: `truth[0]`), the scan
/// matcher's outcomes and the pose graph's closures.
fn localise(
    localisation: PoseSource,
    sensor: mapping::RangeSensor,
    noise: mapping::OdometryNoise,
    data: &[ScanData],
    odometry: &[Pose2],
    truth: &[Pose2],
) -> (Vec<Pose2>, mapping::MatchCounts, mapping::ClosureCounts) {
    let start = Some(truth[0]);
    let fused = MatcherConfig::fusing(sensor);
    match localisation {
        PoseSource::GroundTruth => (truth.to_vec(), Default::default(), Default::default()),
        PoseSource::GraphScanMatching => {
            let mut graph = mapping::GraphLocaliser::new(fused, noise, mapping::GraphConfig::default(), start, None);
            let mut poses = Vec::with_capacity(data.len());
            for (scan, o) in data.iter().zip(odometry) {
                let (pose, moved) = graph.localise_and_close(*o, &scan.points, None);
                poses.push(pose);
                if moved {
                    graph.write_live_poses(&mut poses);
                }
            }
            (poses, graph.counts(), graph.closures)
        }
        PoseSource::ScanMatching | PoseSource::FusedScanMatching => {
            let mut localiser = if localisation == PoseSource::FusedScanMatching {
                ScanLocaliser::fusing(fused, noise, start)
            } else {
                ScanLocaliser::new(MatcherConfig::default(), start)
            };
            let poses = data
                .iter()
                .zip(odometry)
                .map(|(scan, o)| localiser.localise(*o, &scan.points))
                .collect();
            (poses, localiser.counts, Default::default())
        }
    }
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
        "| sensor | localisation | occupied precision | recall | F1 | free IoU | coverage | ATE RMSE | max error | RPE per m | matched / poor / unmatched | closures kept / tried |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for run in &r.runs {
        let _ = writeln!(
            out,
            "| {:?} | {:?} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} m | {:.3} m | {:.4} | {} / {} / {} | {} / {} |",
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
            run.unmatched,
            run.closures.accepted,
            run.closures.tried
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
        "\nMaps: `map_{{omnicam,laser}}_{{ground_truth,scan_matching,fused_scan_matching,graph_scan_matching}}.png` (obstacles black, cleared grey, free white, unknown blue-grey; true trajectory green, estimate red) with `.pgm` + `.yaml` for ROS map_server."
    );
    out
}
