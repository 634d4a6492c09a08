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
            }),
        }
    }
    (beams, points)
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
}

criterion_group!(mapping_benches, benches);
criterion_main!(mapping_benches);
