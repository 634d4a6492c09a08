//! The aggregator's localisation on hand-made scans of a box room: no ground truth anywhere.

use crate::AggregatorState;
use config::Localisation;
use pose::Pose2;
use proto::messages::{FLAG_HIT, FLAG_MAX};
use proto::{RangeScan, SensorKind};

/// The walls of a 10 m × 6 m room with a 0.5 m pillar at (3, 2).
const WALLS: [((f64, f64), (f64, f64)); 8] = [
    ((0.0, 0.0), (10.0, 0.0)),
    ((10.0, 0.0), (10.0, 6.0)),
    ((10.0, 6.0), (0.0, 6.0)),
    ((0.0, 6.0), (0.0, 0.0)),
    ((3.0, 2.0), (3.5, 2.0)),
    ((3.5, 2.0), (3.5, 2.5)),
    ((3.5, 2.5), (3.0, 2.5)),
    ((3.0, 2.5), (3.0, 2.0)),
];

/// The range along a world ray to the nearest wall, if any.
fn cast(x: f64, y: f64, yaw: f64) -> Option<f64> {
    let (dx, dy) = (yaw.cos(), yaw.sin());
    WALLS
        .iter()
        .filter_map(|&((x0, y0), (x1, y1))| {
            let (ex, ey) = (x1 - x0, y1 - y0);
            let den = dx * ey - dy * ex;
            if den.abs() < 1e-12 {
                return None;
            }
            let t = ((x0 - x) * ey - (y0 - y) * ex) / den;
            let u = ((x0 - x) * dy - (y0 - y) * dx) / den;
            (t > 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
        })
        .min_by(f64::total_cmp)
}

/// A scan seen from `truth` by a sensor of `max_range_m`, reported at `odometry`, without a
/// ground-truth pose (as a real robot sends it).
pub(crate) fn scan(
    robot: &str,
    sensor: SensorKind,
    seq: u64,
    truth: Pose2,
    odometry: Pose2,
    max_range_m: f64,
) -> RangeScan {
    let beams = 360;
    let (mut bearings_rad, mut ranges_m, mut flags) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..beams {
        let bearing = -std::f64::consts::PI + std::f64::consts::TAU * f64::from(i) / f64::from(beams);
        let range = cast(truth.x_m, truth.y_m, truth.yaw_rad + bearing).filter(|&r| r < max_range_m);
        bearings_rad.push(bearing as f32);
        ranges_m.push(range.unwrap_or(max_range_m) as f32);
        flags.push(if range.is_some() { FLAG_HIT } else { FLAG_MAX });
    }
    RangeScan {
        robot_id: robot.to_owned(),
        seq,
        stamp_ns: seq * 100_000_000,
        sensor,
        bearings_rad,
        ranges_m,
        flags,
        odometry_pose: odometry.into(),
        ground_truth_pose: None,
        histogram_version: 0,
        calibration_version: 0,
        frame_seq: seq,
    }
}

/// The laser robot t1 maps the room from (1, 1) first; the camera robot r1 (3.8 m range) then
/// drives from (5, 3) along x while its odometry drifts 2 cm sideways and 0.4° per step. Returns
/// r1's final position error.
fn camera_robot_error(localisation: Localisation) -> f64 {
    let mut state = AggregatorState::new(localisation, 3.8);
    for k in 0..5u32 {
        let pose = Pose2::new(1.0 + 0.3 * f64::from(k), 1.0, 0.0);
        let laser = scan("t1", SensorKind::Laser, u64::from(k), pose, pose, 19.8);
        state.merge("t1", &laser, laser.stamp_ns).expect("merged");
    }
    let mut error = 0.0;
    for k in 0..12u32 {
        let truth = Pose2::new(5.0 + 0.25 * f64::from(k), 3.0, 0.0);
        let drift = f64::from(k);
        let odometry = Pose2::new(truth.x_m, truth.y_m + 0.02 * drift, (0.4 * drift).to_radians());
        let scan = scan("r1", SensorKind::Omnicam, u64::from(k), truth, odometry, 3.8);
        let pose = state
            .merge("r1", &scan, scan.stamp_ns)
            .expect("a scan without ground truth merges");
        error = (pose.x_m - truth.x_m).hypot(pose.y_m - truth.y_m);
    }
    error
}

#[test]
fn a_camera_robot_without_ground_truth_localises_on_the_laser_robots_map() {
    let odometry = camera_robot_error(Localisation::Odometry);
    let cooperative = camera_robot_error(Localisation::CooperativeScanMatching);
    assert!(odometry > 0.2, "the odometry alone drifts: {odometry}");
    assert!(
        cooperative < 0.05,
        "on the laser map: {cooperative} (odometry alone {odometry})"
    );
}

/// A camera robot that falls silent while the laser robot maps: the scans waiting for its
/// matcher stay few, and are added a couple at a time on the laser robot's merges (not all at
/// once: that held one merge for milliseconds), so its next scan still matches on all of them.
#[test]
fn a_silent_robot_keeps_a_short_list_of_laser_scans_and_localises_on_all_of_them() {
    let mut state = AggregatorState::new(Localisation::PoseGraph, 3.8);
    let start = Pose2::new(5.0, 3.0, 0.0);
    let first = scan("r1", SensorKind::Omnicam, 0, start, start, 3.8);
    state.merge("r1", &first, first.stamp_ns).expect("merged");
    let (mut longest, mut shortest_once_full) = (0, usize::MAX);
    for k in 0..150u32 {
        // Back and forth along the room: the laser map keeps changing.
        let x = 1.0 + 0.05 * f64::from(k % 100);
        let pose = Pose2::new(x, 1.0, 0.0);
        let mut laser = scan("t1", SensorKind::Laser, u64::from(k), pose, pose, 19.8);
        // 2 s apart: the jump back along the room is one a robot can drive.
        laser.stamp_ns = u64::from(k) * 2_000_000_000;
        state.merge("t1", &laser, laser.stamp_ns).expect("merged");
        let waiting = state.tracks["r1"].pending_reference_scans();
        longest = longest.max(waiting);
        if longest >= 49 {
            shortest_once_full = shortest_once_full.min(waiting);
        }
    }
    assert!((49..=50).contains(&longest), "the list grew to {longest}");
    assert!(
        shortest_once_full >= 47,
        "{shortest_once_full}: many added on one merge"
    );
    // r1 comes back 0.5 m on with odometry 15 cm and 3° off: it localises on the laser map.
    let truth = Pose2::new(5.5, 3.0, 0.0);
    let odometry = Pose2::new(5.6, 3.1, 3f64.to_radians());
    let back = scan("r1", SensorKind::Omnicam, 1, truth, odometry, 3.8);
    let pose = state.merge("r1", &back, back.stamp_ns).expect("merged");
    assert_eq!(state.tracks["r1"].pending_reference_scans(), 0);
    let error = (pose.x_m - truth.x_m).hypot(pose.y_m - truth.y_m);
    assert!(error < 0.05, "r1 is {error} m off");
}

#[test]
fn ground_truth_localisation_refuses_a_scan_without_truth_and_the_default_does_not() {
    let pose = Pose2::new(2.0, 2.0, 0.0);
    let laser = scan("t1", SensorKind::Laser, 0, pose, pose, 19.8);
    let mut truth_only = AggregatorState::new(Localisation::GroundTruth, 3.8);
    assert!(truth_only.merge("t1", &laser, laser.stamp_ns).is_err());
    let default = config::FleetConfig::default().localisation;
    assert_ne!(
        default,
        Localisation::GroundTruth,
        "the default must not need the simulator's truth"
    );
    let mut state = AggregatorState::new(default, 3.8);
    assert_eq!(state.merge("t1", &laser, laser.stamp_ns).expect("merged"), pose);
}

/// Camera robot r1 alone drives two laps of a rectangle around the pillar, its odometry turning
/// 0.8° per metre too far. Returns the state and r1's true poses.
fn two_laps(localisation: Localisation) -> (AggregatorState, Vec<Pose2>) {
    let truth = lap_truth();
    // Drawn as sent, so that the test can rebuild the map from the scans.
    let mut state = AggregatorState::new(localisation, 3.8).with_moved_in_filter(false);
    for scan in lap_scans(&truth) {
        state.merge("r1", &scan, scan.stamp_ns).expect("merged");
    }
    state.settle();
    (state, truth)
}

/// Two laps of a rectangle around the pillar, a pose every 0.2 m.
pub(crate) fn lap_truth() -> Vec<Pose2> {
    laps_truth(2)
}

/// `laps` laps of [`lap_truth`]'s rectangle.
pub(crate) fn laps_truth(laps: usize) -> Vec<Pose2> {
    let corners: [(f64, f64); 4] = [(1.5, 1.2), (8.5, 1.2), (8.5, 4.8), (1.5, 4.8)];
    let mut truth = Vec::new();
    for _lap in 0..laps {
        for i in 0..4 {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            let yaw = (b.1 - a.1).atan2(b.0 - a.0);
            let n = ((b.0 - a.0).hypot(b.1 - a.1) / 0.2).round() as u32;
            truth.extend((0..n).map(|k| {
                let t = f64::from(k) / f64::from(n);
                Pose2::new(a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t, yaw)
            }));
        }
    }
    truth
}

/// r1's scans along `truth`, reported at an odometry that turns 0.8° per metre too far.
pub(crate) fn lap_scans(truth: &[Pose2]) -> Vec<RangeScan> {
    let mut odometry = truth[0];
    (truth.iter().enumerate())
        .map(|(k, t)| {
            if k > 0 {
                let step = truth[k - 1].between(t);
                let d = step.x_m.hypot(step.y_m);
                odometry = odometry.compose(&Pose2::new(step.x_m, step.y_m, step.yaw_rad + 0.8f64.to_radians() * d));
            }
            scan("r1", SensorKind::Omnicam, k as u64, *t, odometry, 3.8)
        })
        .collect()
}

fn rms_m(estimate: &[Pose2], truth: &[Pose2]) -> f64 {
    mapping::trajectory_metrics(estimate, truth).ate_rmse_m
}

#[test]
fn the_pose_graph_closes_the_second_lap_and_the_maps_are_redrawn_at_the_corrected_poses() {
    let (cooperative, truth) = two_laps(Localisation::CooperativeScanMatching);
    let (graph, _) = two_laps(Localisation::PoseGraph);
    let (c, g) = (&cooperative.tracks["r1"], &graph.tracks["r1"]);
    let (error_c, error_g) = (rms_m(c.trajectory.poses(), &truth), rms_m(g.trajectory.poses(), &truth));
    assert!(g.closures().accepted >= 1, "{:?}", g.closures());
    assert!(
        error_g < error_c,
        "RMS: pose graph {error_g:.3} m, cooperative {error_c:.3} m"
    );
    assert!(graph.redraws() >= 1, "the corrections reach the maps");
    // The merged map is exactly the scans drawn at the final estimate (into a grid that
    // forgets by sight, as the merged one does).
    let mut expected = mapping::OccupancyGrid::new(mapping::GridConfig::default().forgetting_by_sight());
    for (scan, pose) in lap_scans(&truth).iter().zip(g.trajectory.poses()) {
        expected.insert(pose, &crate::aggregator::scan_data(scan).beams);
    }
    assert_eq!(graph.merged.extent(), expected.extent());
    // Compared as clones: a clone holds the shape's cells only, so two grids with the same
    // cells compare equal however far their layers have grown.
    assert!(
        graph.merged.clone().log_odds().cells == expected.clone().log_odds().cells,
        "redrawn map differs"
    );
}

#[test]
fn a_long_run_lets_go_of_its_frozen_scans_beams_and_its_maps_are_still_every_scan_at_its_final_pose() {
    // 16 laps (1 696 scans, 170 submaps); 6 submaps (60 scans) stay live.
    let truth = laps_truth(16);
    let graph_config = mapping::GraphConfig {
        live_submaps: 6,
        ..mapping::GraphConfig::default()
    };
    let mut state = AggregatorState::new(Localisation::PoseGraph, 3.8).with_graph_config(graph_config);
    let scans = lap_scans(&truth);
    let (mut most_held, mut most_rows, mut handed) = (0, 0, Vec::new());
    for (k, scan) in scans.iter().enumerate() {
        state.merge("r1", scan, scan.stamp_ns).expect("merged");
        most_held = most_held.max(state.tracks["r1"].beams_held());
        most_rows = most_rows.max(state.tracks["r1"].trajectory.poses().len());
        if k % 20 == 19 {
            // The work beside the merging catches up, as between scans arriving at a robot's
            // rate (here they come as fast as they merge); the settled rows leave memory, as
            // at a map write.
            state.settle();
            for (_, rows) in state.hand_off_settled_rows() {
                handed.extend(rows);
            }
        }
    }
    state.settle();
    let r1 = &state.tracks["r1"];
    // Every row once, in order: the ones handed off, then the ones in memory.
    let frames: Vec<u64> = (handed.iter().map(|r| r.frame_seq))
        .chain(r1.trajectory.frame_seqs().iter().copied())
        .collect();
    assert_eq!(frames, (0..scans.len() as u64).collect::<Vec<_>>());
    let bound = (graph_config.live_submaps + 11) * graph_config.submap_scans + 200 + 20;
    // In memory at most: a batch, the rows kept, and the rows not settled (live, or frozen and
    // not yet folded: the beams' bound).
    let rows_bound = crate::aggregator::HAND_OFF_ROWS + crate::aggregator::KEEP_ROWS + bound;
    assert!(
        most_rows <= rows_bound && r1.trajectory.first() >= scans.len() - rows_bound,
        "{} handed off, at most {most_rows} rows in memory (bound {rows_bound})",
        r1.trajectory.first()
    );
    let estimate: Vec<Pose2> = (handed.iter().map(|r| r.pose))
        .chain(r1.trajectory.poses().iter().copied())
        .collect();
    // Live scans (at most 17 submaps' worth), the frozen ones not yet folded (a fold starts
    // at 200) and the 20 merged between catch-ups: well under the run's scans.
    assert!(
        most_held <= bound,
        "{most_held} of {} scans' beams held at once (bound {bound})",
        scans.len()
    );
    assert!(r1.frozen_scans() > scans.len() - bound, "{} frozen", r1.frozen_scans());
    let lap = truth.len() / 16;
    let (first, last) = (rms_m(&estimate[..lap], &truth[..lap]), rms_m(&estimate, &truth));
    eprintln!("RMS first lap {first:.3} m, all {last:.3} m, {:?}", r1.closures());
    assert!(
        last < 0.2,
        "the frozen laps still hold the robot: RMS {last:.3} m (first lap {first:.3} m)"
    );
    // Both maps are exactly every scan drawn at its final estimate, frozen or not (the merged
    // one into a grid that forgets by sight, as it does). (A row handed off holds that pose:
    // it never moved after.)
    let drawn = |config: mapping::GridConfig| {
        let mut expected = mapping::OccupancyGrid::new(config);
        for (scan, pose) in scans.iter().zip(&estimate) {
            expected.insert(pose, &crate::aggregator::scan_data(scan).beams);
        }
        expected
    };
    let cells = |g: &mapping::OccupancyGrid| g.clone().log_odds().cells.clone();
    let config = mapping::GridConfig::default();
    assert!(
        cells(&state.merged) == cells(&drawn(config.forgetting_by_sight())),
        "the merged map differs"
    );
    assert!(cells(&r1.grid) == cells(&drawn(config)), "r1's map differs");
}

#[test]
fn strays_resends_replays_and_wrong_keys_are_refused_by_reason_and_a_restart_is_not() {
    use crate::MergeError;
    let mut state = AggregatorState::new(Localisation::Odometry, 3.8).with_fleet_robots(["r1".to_owned()]);
    let at = Pose2::new(2.0, 3.0, 0.0);
    let reason = |r: Result<Pose2, MergeError>| r.map(|_| ()).map_err(|e| e.reason());
    for seq in 0..3 {
        let s = scan("r1", SensorKind::Omnicam, seq, at, at, 3.8);
        assert_eq!(reason(state.merge("r1", &s, s.stamp_ns)), Ok(()), "scan {seq}");
    }
    let stray = scan("x9", SensorKind::Omnicam, 3, at, at, 3.8);
    assert_eq!(reason(state.merge("x9", &stray, stray.stamp_ns)), Err("unknown_robot"));
    let resent = scan("r1", SensorKind::Omnicam, 1, at, at, 3.8);
    assert_eq!(
        reason(state.merge("r1", &resent, resent.stamp_ns)),
        Err("duplicate"),
        "frame 1 again"
    );
    let mut late = scan("r1", SensorKind::Omnicam, 7, at, at, 3.8);
    late.stamp_ns = 150_000_000;
    assert_eq!(
        reason(state.merge("r1", &late, late.stamp_ns)),
        Err("out_of_order"),
        "taken before frame 2"
    );
    let last = scan("r1", SensorKind::Omnicam, 2, at, at, 3.8);
    assert_eq!(reason(state.merge("r2", &last, last.stamp_ns)), Err("wrong_key"));
    // A restarted camera driver counts from 0 again; its clock goes on: merged.
    let mut restarted = scan("r1", SensorKind::Omnicam, 0, at, at, 3.8);
    restarted.stamp_ns = 10_000_000_000;
    assert_eq!(reason(state.merge("r1", &restarted, restarted.stamp_ns)), Ok(()));
    assert_eq!(state.tracks["r1"].merged, 4);
    assert!(
        !state.tracks.contains_key("x9"),
        "no track for a robot outside the fleet"
    );
}

#[test]
fn implausible_scans_are_refused_by_reason_before_any_map_grows_and_good_ones_go_on() {
    use crate::{MergeError, Plausibility};
    let mut plausibility = Plausibility::default();
    plausibility.laser_max_range_m.insert("t1".to_owned(), 10.0);
    let mut state = AggregatorState::new(Localisation::PoseGraph, 3.8)
        .with_fleet_robots(["r1".to_owned(), "t1".to_owned()])
        .with_plausibility(plausibility);
    let reason = |r: Result<Pose2, MergeError>| r.map(|_| ()).map_err(|e| e.reason());
    let at = Pose2::new(2.0, 3.0, 0.0);
    let first = scan("r1", SensorKind::Omnicam, 1, at, at, 3.8);
    let now_ns = first.stamp_ns;
    assert_eq!(reason(state.merge("r1", &first, now_ns)), Ok(()));
    let extent = state.merged.extent();
    // The scan: finite, well formed, 100 km away (it made the aggregator abort).
    let far = Pose2::new(1.0e5, 3.0, 0.0);
    let next = |seq: u64, odometry: Pose2| scan("r1", SensorKind::Omnicam, seq, at, odometry, 3.8);
    assert_eq!(reason(state.merge("r1", &next(2, far), now_ns)), Err("outside_area"));
    // Inside the area but 30 m from the last scan 0.1 s earlier.
    let jump = Pose2::new(32.0, 3.0, 0.0);
    assert_eq!(reason(state.merge("r1", &next(2, jump), now_ns)), Err("too_fast"));
    let mut future = next(2, at);
    future.stamp_ns = now_ns + 3_600_000_000_000;
    assert_eq!(reason(state.merge("r1", &future, now_ns)), Err("from_the_future"));
    let mut past_sensor = next(2, at);
    past_sensor.ranges_m[7] = 50.0;
    assert_eq!(
        reason(state.merge("r1", &past_sensor, now_ns)),
        Err("range_past_sensor")
    );
    let mut many = next(2, at);
    many.ranges_m.resize(20_000, 1.0);
    many.bearings_rad.resize(20_000, 0.0);
    many.flags.resize(20_000, FLAG_HIT);
    assert_eq!(reason(state.merge("r1", &many, now_ns)), Err("too_many_beams"));
    let laser_from_a_ranger = scan("r1", SensorKind::Laser, 2, at, at, 3.8);
    assert_eq!(
        reason(state.merge("r1", &laser_from_a_ranger, now_ns)),
        Err("no_such_sensor")
    );
    let mut long_laser = scan("t1", SensorKind::Laser, 2, at, at, 19.8);
    long_laser.ranges_m[0] = 19.8;
    assert_eq!(reason(state.merge("t1", &long_laser, now_ns)), Err("range_past_sensor"));
    assert_eq!(state.merged.extent(), extent, "no refused scan grew the map");
    // The robot goes on: its next plausible scan (0.3 m on, 0.1 s later) merges, and so does
    // one after a long silence that the speed allows.
    assert_eq!(
        reason(state.merge("r1", &next(2, Pose2::new(2.3, 3.0, 0.0)), now_ns)),
        Ok(())
    );
    let mut later = next(3, Pose2::new(8.0, 3.0, 0.0));
    later.stamp_ns += 10_000_000_000;
    assert_eq!(reason(state.merge("r1", &later, later.stamp_ns)), Ok(()));
    assert_eq!(state.tracks["r1"].merged, 3);
}

#[test]
fn each_robot_gets_one_pose_correction_per_period_it_had_scans_merged_in_naming_its_latest() {
    use crate::pose_correction::{MapPose, corrections_due};
    let mut state = AggregatorState::new(Localisation::GroundTruth, 3.8);
    let mut published = std::collections::BTreeMap::new();
    assert!(corrections_due(&state, "plant", &mut published).is_empty());
    // r1's odometry is 0.2 m and 0.05 rad off its truth.
    let truth = |k: u64| Pose2::new(2.0 + 0.1 * k as f64, 2.0, 0.0);
    let odometry = |k: u64| Pose2::new(1.8 + 0.1 * k as f64, 2.0, 0.05);
    let with_truth = |k: u64| RangeScan {
        ground_truth_pose: Some(truth(k).into()),
        ..scan("r1", SensorKind::Omnicam, k, truth(k), odometry(k), 3.8)
    };
    for k in 0..3 {
        let s = with_truth(k);
        state.merge("r1", &s, s.stamp_ns).expect("merged");
    }
    let due = corrections_due(&state, "plant", &mut published);
    assert_eq!(due.len(), 1);
    let c = &due[0];
    let last = with_truth(2);
    assert_eq!(
        (c.robot_id.as_str(), c.seq, c.frame_seq, c.stamp_ns),
        ("r1", 1, 2, last.stamp_ns)
    );
    assert_eq!(c.map_pose, [truth(2).x_m, truth(2).y_m, truth(2).yaw_rad]);
    // Nothing merged since: nothing due.
    assert!(corrections_due(&state, "plant", &mut published).is_empty());
    // The robot's map pose from its odometry: the truth, at that scan and one more step on.
    let mut map_pose = MapPose::default();
    assert_eq!(map_pose.offer(c, "r1", last.stamp_ns), Ok(true));
    let at = map_pose.of(odometry(2)).expect("corrected");
    assert!(
        (at.x_m - truth(2).x_m).abs() < 1e-9 && (at.yaw_rad - 0.0).abs() < 1e-9,
        "{at:?}"
    );
    let s = with_truth(3);
    state.merge("r1", &s, s.stamp_ns).expect("merged");
    let due = corrections_due(&state, "plant", &mut published);
    assert_eq!((due.len(), due[0].seq, due[0].frame_seq), (1, 2, 3));
}

#[test]
fn a_laser_scan_publishes_the_tiles_its_far_beams_changed() {
    // t1 at (1, 1) sees the room's east wall 9 m away, beyond the cameras' 3.8 m: the tiles
    // there changed and go out with the next update (they did not before).
    let pose = Pose2::new(1.0, 1.0, 0.0);
    let laser = scan("t1", SensorKind::Laser, 0, pose, pose, 19.8);
    let mut state = AggregatorState::new(Localisation::Odometry, 3.8);
    state.merge("t1", &laser, laser.stamp_ns).expect("merged");
    let tiles = state.take_dirty_tiles();
    let resolution_m = state.merged.config.resolution_m;
    let wall_hit = tiles.iter().any(|t| {
        let x0_m = t.x0_cell as f64 * resolution_m;
        let x1_m = (t.x0_cell + i64::from(t.width)) as f64 * resolution_m;
        (x0_m..x1_m).contains(&9.99) && t.log_odds_q4.iter().any(|&v| v > 0)
    });
    assert!(wall_hit, "the east wall's tile is published");
}
