//! What the aggregator's plausibility checks cost per scan (issue 29): the static checks
//! (beams, ranges, area, clock) and the speed check on a 360-beam omnicam scan and a 181-beam
//! laser scan, beside the whole admission of a refused scan.
//! Run: `cargo bench -p service_cores --bench plausibility`.
#![allow(clippy::expect_used)] // a benchmark: failing loudly is right

use config::Localisation;
use criterion::{Criterion, criterion_group, criterion_main};
use proto::{Pose2D, RangeScan, SensorKind};
use service_cores::{AggregatorState, Plausibility, Track};
use std::hint::black_box;

fn scan(robot: &str, sensor: SensorKind, beams: usize, max_range_m: f32, x_m: f64) -> RangeScan {
    RangeScan {
        robot_id: robot.into(),
        seq: 1,
        stamp_ns: 1_000_000_000,
        sensor,
        bearings_rad: (0..beams).map(|i| i as f32 * 0.0175).collect(),
        ranges_m: (0..beams).map(|i| (i % 37) as f32 / 37.0 * max_range_m).collect(),
        flags: vec![0; beams],
        odometry_pose: Pose2D {
            x_m,
            y_m: 3.0,
            yaw_rad: 0.0,
        },
        ground_truth_pose: None,
        histogram_version: 1,
        calibration_version: 1,
        frame_seq: 1,
    }
}

fn bench(c: &mut Criterion) {
    let mut plausibility = Plausibility::default();
    plausibility.laser_max_range_m.insert("t1".into(), 19.8);
    let omnicam = scan("r1", SensorKind::Omnicam, 360, 3.8, 5.0);
    let laser = scan("t1", SensorKind::Laser, 181, 19.8, 5.0);
    let now_ns = 2_000_000_000;
    c.bench_function("plausibility_static_360_beams_omnicam", |b| {
        b.iter(|| black_box(plausibility.check(black_box(&omnicam), true, now_ns)))
    });
    c.bench_function("plausibility_static_181_beams_laser", |b| {
        b.iter(|| black_box(plausibility.check(black_box(&laser), true, now_ns)))
    });
    // A robot with a merged scan: the speed check against it, and a whole refused admission.
    let mut state = AggregatorState::new(Localisation::Odometry, 3.8)
        .with_fleet_robots(["r1".to_owned(), "t1".to_owned()])
        .with_plausibility(plausibility.clone());
    state.merge("r1", &omnicam, now_ns).expect("merged");
    let mut next = omnicam.clone();
    next.stamp_ns += 100_000_000;
    next.frame_seq = 2;
    c.bench_function("plausibility_motion_against_the_last_scan", |b| {
        b.iter(|| {
            black_box(
                plausibility.check_motion(black_box(&next), state.tracks.get("r1").and_then(Track::last_odometry)),
            )
        })
    });
    let mut far = next.clone();
    far.odometry_pose.x_m = 1.0e5;
    c.bench_function("admission_of_a_scan_100_km_away_refused", |b| {
        b.iter(|| black_box(state.merge("r1", black_box(&far), now_ns).is_err()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
