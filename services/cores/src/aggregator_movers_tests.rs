//! Something moves through the laser robot's view (issue 33): a walker crossing the box room of
//! `aggregator_tests`. Its points are mapped (and cleared again), but once the laser has seen
//! the floor there free they never join the reference the others match against.

use crate::AggregatorState;
use crate::aggregator_tests::scan;
use config::Localisation;
use mapping::{CellMap, CellState};
use pose::Pose2;
use proto::SensorKind;
use proto::messages::FLAG_HIT;

/// The walker: a 0.4 m square crossing the room at x = 7 m, from y = 1 (scan 0) to y = 5
/// (scan 20), 0.2 m a scan.
fn walker_at(k: u64) -> (f64, f64) {
    (7.0, 1.0 + 0.2 * k as f64)
}

/// The range along a world ray from (x, y) to the walker's square at `centre`, if it hits it.
fn walker_range(x: f64, y: f64, yaw: f64, centre: (f64, f64)) -> Option<f64> {
    let (dx, dy) = (yaw.cos(), yaw.sin());
    let h = 0.2;
    let (x0, x1, y0, y1) = (centre.0 - h, centre.0 + h, centre.1 - h, centre.1 + h);
    let slab = |o: f64, d: f64, lo: f64, hi: f64| {
        if d.abs() < 1e-12 {
            return if (lo..=hi).contains(&o) {
                Some((f64::NEG_INFINITY, f64::INFINITY))
            } else {
                None
            };
        }
        let (a, b) = ((lo - o) / d, (hi - o) / d);
        Some((a.min(b), a.max(b)))
    };
    let (tx0, tx1) = slab(x, dx, x0, x1)?;
    let (ty0, ty1) = slab(y, dy, y0, y1)?;
    let (t0, t1) = (tx0.max(ty0), tx1.min(ty1));
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

#[test]
fn a_walker_is_mapped_and_cleared_but_never_matched_against_once_the_floor_was_seen_free() {
    let mut state = AggregatorState::new(Localisation::PoseGraph, 3.8);
    // t1 stands at (2, 3) facing +x and scans the room, the walker crossing it at x = 7.
    let pose = Pose2::new(2.0, 3.0, 0.0);
    for k in 0..=25u64 {
        let mut laser = scan("t1", SensorKind::Laser, k, pose, pose, 19.8);
        if k <= 20 {
            for i in 0..laser.bearings_rad.len() {
                let yaw = pose.yaw_rad + f64::from(laser.bearings_rad[i]);
                if let Some(r) = walker_range(pose.x_m, pose.y_m, yaw, walker_at(k))
                    && r < f64::from(laser.ranges_m[i])
                {
                    laser.ranges_m[i] = r as f32;
                    laser.flags[i] = FLAG_HIT;
                }
            }
        }
        state.merge("t1", &laser, laser.stamp_ns).expect("merged");
    }
    let left_out = state.tracks["t1"].moved_in_points;
    assert!(
        left_out > 20,
        "the walker's points where the floor was seen free: {left_out}"
    );
    // In the reference: the walker only where the laser had not seen the floor before (its
    // first steps, at y < 2), never further up its path.
    let on_path = |x: f64, y: f64| (x - 7.0).abs() < 0.35 && (2.2..=5.3).contains(&y);
    let trail: Vec<(f64, f64)> = state
        .laser_reference_points()
        .iter()
        .map(|p| (p.x_m, p.y_m))
        .filter(|&(x, y)| on_path(x, y))
        .collect();
    assert!(trail.is_empty(), "the walker's trail in the reference: {trail:?}");
    // And the map let it go: five scans after it left, nothing on its path is occupied.
    let grid = &state.merged;
    let (w, h, ox, oy) = grid.extent();
    let res = grid.resolution_m();
    let mut ghosts = 0;
    for cy in 0..h as i64 {
        for cx in 0..w as i64 {
            let (x, y) = (ox + (cx as f64 + 0.5) * res, oy + (cy as f64 + 0.5) * res);
            if on_path(x, y) && y < 4.5 && grid.state(cx, cy) == CellState::Occupied {
                ghosts += 1;
            }
        }
    }
    assert_eq!(ghosts, 0, "occupied cells left on the walker's path");
}

/// t1 scanning the room from (2, 3) while r1 stands at (5, 3) in view from the first scan on
/// (so t1's map never saw the floor there free): t1's points on r1's body.
fn laser_seeing_a_robot(state: &mut AggregatorState) {
    let (t1, r1) = (Pose2::new(2.0, 3.0, 0.0), Pose2::new(5.0, 3.0, 0.0));
    for k in 0..10u64 {
        let camera = scan("r1", SensorKind::Omnicam, k, r1, r1, 3.8);
        state.merge("r1", &camera, camera.stamp_ns).expect("merged");
        let mut laser = scan("t1", SensorKind::Laser, k, t1, t1, 19.8);
        for i in 0..laser.bearings_rad.len() {
            let yaw = t1.yaw_rad + f64::from(laser.bearings_rad[i]);
            if let Some(r) = walker_range(t1.x_m, t1.y_m, yaw, (r1.x_m, r1.y_m))
                && r < f64::from(laser.ranges_m[i])
            {
                laser.ranges_m[i] = r as f32;
                laser.flags[i] = FLAG_HIT;
            }
        }
        state.merge("t1", &laser, laser.stamp_ns).expect("merged");
    }
}

#[test]
fn a_robot_another_sees_is_not_a_landmark() {
    let on_r1 = |state: &AggregatorState| {
        (state.laser_reference_points().iter())
            .filter(|p| (p.x_m - 5.0).abs() < 0.3 && (p.y_m - 3.0).abs() < 0.3)
            .count()
    };
    let mut state = AggregatorState::new(Localisation::PoseGraph, 3.8);
    laser_seeing_a_robot(&mut state);
    assert_eq!(on_r1(&state), 0, "r1's body in the reference t1's matches use");
    assert!(state.tracks["t1"].points_on_robots > 0);
    // Without the filter its body is a landmark (what the filter is there to stop).
    let mut unfiltered = AggregatorState::new(Localisation::PoseGraph, 3.8).with_moved_in_filter(false);
    laser_seeing_a_robot(&mut unfiltered);
    assert!(on_r1(&unfiltered) > 0);
}
