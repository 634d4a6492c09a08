//! Mapping benchmarks: scan insertion and scan matching against the map of a whole route, on
//! synthetic omnicam-like scans (360 beams, 3.8 m) of a U-shaped corridor.
#![allow(clippy::expect_used)] // a benchmark: failing loudly is right

use criterion::{Criterion, criterion_group, criterion_main};
use mapping::grid::{Beam, BeamKind, GridConfig, OccupancyGrid};
use mapping::matcher::{MatcherConfig, ScanMatcher, WeightedPoint};
use pose::Pose2;
use std::hint::black_box;

const WALLS: [((f64, f64), (f64, f64)); 8] = [
    ((0.0, 0.0), (30.0, 0.0)),
    ((30.0, 0.0), (30.0, 16.0)),
    ((30.0, 16.0), (0.0, 16.0)),
    ((0.0, 16.0), (0.0, 11.0)),
    ((0.0, 11.0), (25.0, 11.0)),
    ((25.0, 11.0), (25.0, 5.0)),
    ((25.0, 5.0), (0.0, 5.0)),
    ((0.0, 5.0), (0.0, 0.0)),
];

fn cast(pose: &Pose2, bearing: f64) -> Option<f64> {
    let (dx, dy) = ((pose.yaw_rad + bearing).cos(), (pose.yaw_rad + bearing).sin());
    let mut best: Option<f64> = None;
    for ((ax, ay), (bx, by)) in WALLS {
        let (ex, ey) = (bx - ax, by - ay);
        let denom = dx * ey - dy * ex;
        if denom.abs() < 1e-12 {
            continue;
        }
        let (rx, ry) = (ax - pose.x_m, ay - pose.y_m);
        let t = (rx * ey - ry * ex) / denom;
        let u = (rx * dy - ry * dx) / denom;
        if t > 0.0 && (0.0..=1.0).contains(&u) && best.is_none_or(|b| t < b) {
            best = Some(t);
        }
    }
    best
}

fn scan(pose: &Pose2) -> (Vec<Beam>, Vec<WeightedPoint>) {
    let mut beams = Vec::new();
    let mut points = Vec::new();
    for i in 0..360 {
        let b = f64::from(i).to_radians();
        match cast(pose, b) {
            Some(r) if r <= 3.8 => {
                beams.push(Beam {
                    bearing_rad: b,
                    range_m: r,
                    kind: BeamKind::Hit,
                    laser: false,
                });
                let sigma = 0.01 + 0.004 * r * r;
                points.push(WeightedPoint {
                    x_m: r * b.cos(),
                    y_m: r * b.sin(),
                    weight: sigma.powi(-2),
                });
            }
            _ => beams.push(Beam {
                bearing_rad: b,
                range_m: 3.8,
                kind: BeamKind::Max,
                laser: false,
            }),
        }
    }
    (beams, points)
}

/// A laser scan: 181 beams over the half plane ahead, up to 19.8 m.
fn laser_scan(pose: &Pose2) -> Vec<Beam> {
    (0..181)
        .map(|i| {
            let bearing_rad = f64::from(i - 90).to_radians();
            match cast(pose, bearing_rad) {
                Some(range_m) if range_m <= 19.8 => Beam {
                    bearing_rad,
                    range_m,
                    kind: BeamKind::Hit,
                    laser: false,
                },
                _ => Beam {
                    bearing_rad,
                    range_m: 19.8,
                    kind: BeamKind::Max,
                    laser: false,
                },
            }
        })
        .collect()
}

fn route() -> Vec<Pose2> {
    let mut poses: Vec<Pose2> = (0..110)
        .map(|i| Pose2::new(1.0 + 0.25 * f64::from(i), 2.5, 0.0))
        .collect();
    poses.extend((0..44).map(|i| Pose2::new(28.0, 2.5 + 0.25 * f64::from(i), std::f64::consts::FRAC_PI_2)));
    poses.extend((0..100).map(|i| Pose2::new(28.0 - 0.25 * f64::from(i), 13.5, std::f64::consts::PI)));
    poses
}

fn benches(c: &mut Criterion) {
    let poses = route();
    let scans: Vec<(Vec<Beam>, Vec<WeightedPoint>)> = poses.iter().map(scan).collect();
    let mut grid = OccupancyGrid::new(GridConfig::default());
    for (pose, (beams, _)) in poses.iter().zip(&scans) {
        grid.insert(pose, beams);
    }
    let k = 60;
    c.bench_function("insert_360_beams_3.8m_5cm", |b| {
        b.iter(|| grid.insert(black_box(&poses[k]), &scans[k].0))
    });
    // The trainer's SICK laser of the default fleet: 181 beams over 180 degrees, 19.8 m.
    let laser = laser_scan(&poses[k]);
    c.bench_function("insert_181_beams_19.8m_laser_5cm", |b| {
        b.iter(|| grid.insert(black_box(&poses[k]), &laser))
    });
    // The same into a merged map, the beams marked a laser's: the lasers' memory kept and
    // consulted (issue 33).
    let mut merged = OccupancyGrid::new(GridConfig::default().forgetting_by_laser());
    let marked = |beams: Vec<Beam>| -> Vec<Beam> { beams.into_iter().map(|b| Beam { laser: true, ..b }).collect() };
    for pose in &poses {
        merged.insert(pose, &marked(laser_scan(pose)));
    }
    let laser_marked = marked(laser);
    c.bench_function("insert_181_beams_19.8m_laser_5cm_merged_map_laser_memory", |b| {
        b.iter(|| merged.insert(black_box(&poses[k]), &laser_marked))
    });
    // An omnicam scan into a merged map that forgets by sight: the cameras' memory kept and
    // consulted (issue 33), against `insert_360_beams_3.8m_5cm` above.
    let mut merged_by_sight = OccupancyGrid::new(GridConfig::default().forgetting_by_sight());
    for (pose, (beams, _)) in poses.iter().zip(&scans) {
        merged_by_sight.insert(pose, beams);
    }
    c.bench_function("insert_360_beams_3.8m_5cm_merged_map_camera_memory", |b| {
        b.iter(|| merged_by_sight.insert(black_box(&poses[k]), &scans[k].0))
    });
    let mut matcher = ScanMatcher::new(MatcherConfig::default());
    for (pose, (_, points)) in poses.iter().zip(&scans) {
        matcher.add(pose, points);
    }
    let seed = Pose2::new(poses[k].x_m + 0.15, poses[k].y_m - 0.1, poses[k].yaw_rad + 0.05);
    c.bench_function(
        &format!("match_omnicam_scan_against_route_map_{}_points", matcher.len()),
        |b| b.iter(|| matcher.match_scan(black_box(&seed), &scans[k].1)),
    );
    // The fleet default's omnicam settings (Cauchy kernel, information matrix).
    matcher.config = MatcherConfig::fusing(mapping::RangeSensor::Omnicam);
    c.bench_function("match_fused_omnicam_scan_against_route_map", |b| {
        b.iter(|| matcher.match_scan(black_box(&seed), &scans[k].1))
    });
    c.bench_function("add_omnicam_scan_to_matcher_map", |b| {
        b.iter(|| matcher.add(black_box(&poses[k]), &scans[k].1))
    });
    closure_benches(c, &poses, &scans);
}

/// The pose graph's two costs: one closure match (a verified closure takes five), and an
/// optimisation of a robot's graph.
fn closure_benches(c: &mut Criterion, poses: &[Pose2], scans: &[(Vec<Beam>, Vec<WeightedPoint>)]) {
    let graph_config = mapping::GraphConfig::default();
    let search = MatcherConfig {
        search_xy_m: graph_config.closure_search_m,
        search_yaw_rad: graph_config.closure_search_yaw_rad,
        ..MatcherConfig::fusing(mapping::RangeSensor::Omnicam)
    };
    // A submap: ten scans around scan 60 in its first scan's frame; its 600-point sample.
    let origin = poses[60];
    let mut submap = ScanMatcher::new(search);
    let mut points = Vec::new();
    for (pose, (_, scan)) in poses[60..70].iter().zip(&scans[60..70]) {
        let rel = origin.between(pose);
        submap.add(&rel, scan);
        points.extend(scan.iter().map(|p| {
            let (x_m, y_m) = rel.apply(p.x_m, p.y_m);
            WeightedPoint { x_m, y_m, ..*p }
        }));
    }
    let step = points.len().div_ceil(600);
    let sample: Vec<WeightedPoint> = points.iter().step_by(step).copied().collect();
    let seed = Pose2::new(0.2, -0.15, 0.04);
    c.bench_function("closure_match_600_points_0.6m_window", |b| {
        b.iter(|| submap.match_scan_with(&search, black_box(&seed), &sample))
    });
    // 100 nodes around a loop, ten closures across it.
    let mut graph = mapping::pose_graph::PoseGraph::default();
    for i in 0..100 {
        let a = f64::from(i) * std::f64::consts::TAU / 100.0;
        let node = graph.add_node(
            Pose2::new(5.0 * a.cos() + 0.002 * f64::from(i), 5.0 * a.sin(), a + 1.5),
            i == 0,
        );
        if i > 0 {
            let truth_step = Pose2::new(5.0 * (a - 0.0628).cos(), 5.0 * (a - 0.0628).sin(), a - 0.0628 + 1.5)
                .between(&Pose2::new(5.0 * a.cos(), 5.0 * a.sin(), a + 1.5));
            graph.add_edge(mapping::pose_graph::Edge {
                from: node - 1,
                to: node,
                measured: truth_step,
                information: [[1e4, 0.0, 0.0], [0.0, 1e4, 0.0], [0.0, 0.0, 1e4]],
                kernel: mapping::pose_graph::Kernel::Trusted,
            });
        }
    }
    for j in 0..10 {
        let (from, to) = (j * 5, 50 + j * 5);
        let pose = |i: usize| {
            let a = i as f64 * std::f64::consts::TAU / 100.0;
            Pose2::new(5.0 * a.cos(), 5.0 * a.sin(), a + 1.5)
        };
        graph.add_edge(mapping::pose_graph::Edge {
            from,
            to,
            measured: pose(from).between(&pose(to)),
            information: [[1e3, 0.0, 0.0], [0.0, 1e3, 0.0], [0.0, 0.0, 1e3]],
            kernel: mapping::pose_graph::Kernel::Checked { chi2_gate: 16.3 },
        });
    }
    c.bench_function("pose_graph_optimise_100_nodes_10_closures", |b| {
        b.iter(|| black_box(graph.clone()).optimise(10))
    });
}

criterion_group!(mapping_benches, benches);
criterion_main!(mapping_benches);
