//! The merge pipeline against merging one scan after another, on the box room's hand-made scans.

use crate::aggregator_tests::{lap_scans, lap_truth, laps_truth, scan};
use crate::{AggregatorState, MergePipeline, Outcome};
use config::Localisation;
use pose::Pose2;
use proto::{RangeScan, SensorKind};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// r1 drives the laps from their start, r2 from 20 poses on (the same room, other scans).
fn two_robots_scans() -> Vec<RangeScan> {
    let truth = lap_truth();
    let mut shifted = truth[20..].to_vec();
    shifted.extend_from_slice(&truth[..20]);
    let r1 = lap_scans(&truth);
    let r2 = lap_scans(&shifted).into_iter().map(|mut s| {
        s.robot_id = "r2".into();
        s
    });
    // Interleaved as two robots' scans arrive.
    r1.into_iter().zip(r2).flat_map(|(a, b)| [a, b]).collect()
}

/// The same, with a laser robot t1 (driving a short line and back) whose scan of each tick
/// comes first.
fn with_laser_robot_scans() -> Vec<RangeScan> {
    let cameras = two_robots_scans();
    let ticks = cameras.len() / 2;
    (cameras.chunks(2).enumerate())
        .flat_map(|(k, pair)| {
            let x = 1.0 + 0.05 * (k % 40).min(40 - k % 40) as f64;
            let at = Pose2::new(x, 1.0, 0.0);
            let laser = scan("t1", SensorKind::Laser, k as u64, at, at, 19.8);
            std::iter::once(laser).chain(pair.iter().cloned())
        })
        .take(3 * ticks)
        .collect()
}

fn pipeline(localisation: Localisation, threads: usize, wakes: &Arc<AtomicUsize>) -> MergePipeline<u64> {
    let wakes = Arc::clone(wakes);
    // Drawn as sent, so that the test can rebuild the map from the scans.
    let state = AggregatorState::new(localisation, 3.8).with_moved_in_filter(false);
    MergePipeline::new(
        state,
        threads,
        || 1_000_000_000_000_000, // the clock, long after every stamp (none is from the future)
        move || {
            wakes.fetch_add(1, Ordering::Relaxed);
        },
    )
}

/// Submits every scan at once (so most wait behind their robot's), then drains; returns the
/// outcomes' (robot, tag) in the order they came.
fn submit_all(p: &mut MergePipeline<u64>, scans: &[RangeScan]) -> Vec<(String, u64, bool)> {
    let mut outcomes = Vec::new();
    for (i, s) in scans.iter().enumerate() {
        outcomes.extend(p.submit(&s.robot_id.clone(), s.clone(), i as u64, true));
        outcomes.extend(p.collect().expect("no merging thread panics"));
    }
    outcomes.extend(p.drain().expect("no merging thread panics"));
    outcomes
        .into_iter()
        .map(|o| match o {
            Outcome::Merged { scan, tag, .. } => (scan.robot_id, tag, true),
            Outcome::Refused { scan, tag, .. } => (scan.robot_id, tag, false),
        })
        .collect()
}

#[test]
fn robots_matched_in_parallel_get_the_poses_and_maps_of_one_scan_after_another() {
    let scans = with_laser_robot_scans();
    let mut sequential = AggregatorState::new(Localisation::CooperativeScanMatching, 3.8).with_moved_in_filter(false);
    for s in &scans {
        sequential.merge(&s.robot_id.clone(), s, s.stamp_ns).expect("merged");
    }
    let wakes = Arc::new(AtomicUsize::new(0));
    let mut p = pipeline(Localisation::CooperativeScanMatching, 2, &wakes);
    let outcomes = submit_all(&mut p, &scans);
    assert_eq!(outcomes.len(), scans.len());
    assert!(outcomes.iter().all(|o| o.2), "all merged");
    // Each robot's scans came out in the order they went in.
    for robot in ["t1", "r1", "r2"] {
        let tags: Vec<u64> = outcomes.iter().filter(|o| o.0 == robot).map(|o| o.1).collect();
        assert!(tags.windows(2).all(|w| w[0] < w[1]), "{robot}: {tags:?}");
    }
    let state = p.state_mut().expect("nothing in flight after the drain");
    // Every robot exactly as one after another: a camera scan waits for the laser scan that
    // came before it.
    for robot in ["t1", "r1", "r2"] {
        let (a, b) = (&sequential.tracks[robot], &state.tracks[robot]);
        assert_eq!(
            a.trajectory.poses(),
            b.trajectory.poses(),
            "{robot}: the same poses to the bit"
        );
        assert!(
            a.grid.clone().log_odds().cells == b.grid.clone().log_odds().cells,
            "{robot}: the same map"
        );
        assert_eq!(a.match_counts(), b.match_counts());
        assert!(b.match_counts().matched > 0, "{robot} matched: {:?}", b.match_counts());
    }
    // The merged map holds every scan at its pose, in the order the pipeline merged them (the
    // log-odds clamp makes the order matter where robots overlap).
    let mut expected = mapping::OccupancyGrid::new(mapping::GridConfig::default());
    for (robot, i) in outcomes.iter().map(|o| (o.0.as_str(), o.1 as usize)) {
        let k = state.tracks[robot]
            .trajectory
            .frame_seqs()
            .iter()
            .position(|&f| f == scans[i].frame_seq);
        let pose = state.tracks[robot].trajectory.poses()[k.expect("merged frame")];
        expected.insert(&pose, &crate::aggregator::scan_data(&scans[i]).beams);
    }
    assert!(
        state.merged.clone().log_odds().cells == expected.clone().log_odds().cells,
        "the merged map is its scans in merge order"
    );
    drop(p); // joins the merging threads: each has said all it matched
    // Submitted with more coming, they go to the merging threads; a robot's scan that waited
    // and comes up when nothing else is being matched is matched at once.
    let beside = wakes.load(Ordering::Relaxed);
    assert!(
        (scans.len() / 2..=scans.len()).contains(&beside),
        "{beside} of {} matched on the merging threads",
        scans.len()
    );
}

#[test]
fn a_robots_resend_waiting_behind_its_original_is_refused_and_the_rest_go_on() {
    let truth = lap_truth();
    let mut scans = lap_scans(&truth[..6]);
    let resend = scans[2].clone();
    scans.insert(3, resend);
    let mut stray = scans[4].clone();
    stray.robot_id = "r2".into();
    scans.push(stray); // on r1's key below: a wrong key, refused at once
    let wakes = Arc::new(AtomicUsize::new(0));
    let mut p = pipeline(Localisation::ScanMatching, 1, &wakes);
    let mut outcomes = Vec::new();
    for (i, s) in scans.iter().enumerate() {
        outcomes.extend(p.submit("r1", s.clone(), i as u64, true));
    }
    assert!(p.busy() > 0, "scans wait behind r1's first");
    outcomes.extend(p.drain().expect("drained"));
    let reasons: Vec<(u64, Option<&str>)> = outcomes
        .iter()
        .map(|o| match o {
            Outcome::Merged { tag, .. } => (*tag, None),
            Outcome::Refused { tag, error, .. } => (*tag, Some(error.reason())),
        })
        .collect();
    assert!(reasons.contains(&(7, Some("wrong_key"))), "{reasons:?}");
    assert!(reasons.contains(&(3, Some("duplicate"))), "{reasons:?}");
    let merged: Vec<u64> = reasons.iter().filter(|r| r.1.is_none()).map(|r| r.0).collect();
    assert_eq!(merged, vec![0, 1, 2, 4, 5, 6]);
    assert_eq!(p.state().tracks["r1"].merged, 6);
    assert_eq!(p.busy(), 0);
}

#[test]
fn a_camera_robot_matched_beside_a_laser_robot_localises_on_its_map() {
    let wakes = Arc::new(AtomicUsize::new(0));
    let mut p = pipeline(Localisation::PoseGraph, 2, &wakes);
    let mut error_m = f64::NAN;
    for k in 0..12u32 {
        let laser_at = Pose2::new(1.0 + 0.3 * f64::from(k.min(4)), 1.0, 0.0);
        let laser = scan("t1", SensorKind::Laser, u64::from(k), laser_at, laser_at, 19.8);
        let truth = Pose2::new(5.0 + 0.25 * f64::from(k), 3.0, 0.0);
        let drift = f64::from(k.saturating_sub(5));
        let odometry = Pose2::new(truth.x_m, truth.y_m + 0.02 * drift, (0.4 * drift).to_radians());
        let camera = scan("r1", SensorKind::Omnicam, u64::from(k), truth, odometry, 3.8);
        let mut outcomes = p.submit("t1", laser, 0, true);
        if k >= 5 {
            // r1 starts once the laser robot has mapped the room, and both are then in flight.
            outcomes.extend(p.submit("r1", camera, 1, true));
        }
        outcomes.extend(p.drain().expect("drained"));
        for o in outcomes {
            if let Outcome::Merged { pose, tag: 1, .. } = o {
                error_m = (pose.x_m - truth.x_m).hypot(pose.y_m - truth.y_m);
            }
        }
    }
    assert!(error_m < 0.05, "r1's last error {error_m} m");
}

#[test]
fn a_scan_that_comes_alone_is_merged_at_once_and_one_among_others_beside() {
    let scans = two_robots_scans();
    let wakes = Arc::new(AtomicUsize::new(0));
    let mut p = pipeline(Localisation::CooperativeScanMatching, 2, &wakes);
    let alone = p.submit("r1", scans[0].clone(), 0, false);
    assert!(
        matches!(alone.as_slice(), [Outcome::Merged { tag: 0, .. }]),
        "{alone:?}"
    );
    assert_eq!(p.busy(), 0);
    // r2's scan with more said to be coming goes to a merging thread; r1's next, while r2's is
    // being matched, too.
    assert!(p.submit("r2", scans[1].clone(), 1, true).is_empty());
    assert!(p.submit("r1", scans[2].clone(), 2, false).is_empty());
    let mut tags: Vec<u64> = (p.drain().expect("drained").into_iter())
        .map(|o| match o {
            Outcome::Merged { tag, .. } | Outcome::Refused { tag, .. } => tag,
        })
        .collect();
    tags.sort_unstable();
    assert_eq!(tags, vec![1, 2]);
    drop(p);
    assert_eq!(wakes.load(Ordering::Relaxed), 2, "the two matched beside");
}

#[test]
fn rows_handed_off_while_a_scan_is_matched_are_settled_ones_only() {
    // A pose-graph robot whose scans are always matched on a merging thread (more said to be
    // coming): at each hand-off its localiser is out of its track. 16 laps; 70 submaps live, so
    // that the live scans reach past the last rows kept whatever (`KEEP_ROWS`).
    let truth = laps_truth(16);
    let scans = lap_scans(&truth);
    let graph_config = mapping::GraphConfig {
        live_submaps: 70,
        ..mapping::GraphConfig::default()
    };
    let state = AggregatorState::new(Localisation::PoseGraph, 3.8).with_graph_config(graph_config);
    let mut p = MergePipeline::new(state, 2, || u64::MAX / 2, || {});
    let mut handed = Vec::new();
    for (k, s) in scans.iter().enumerate() {
        let _ = p.submit("r1", s.clone(), (), true);
        let _ = p.collect().expect("no panic");
        if k % 20 == 19 {
            for (_, rows) in p.hand_off_settled_rows() {
                handed.extend(rows);
            }
            let _ = p.drain().expect("no panic");
            p.state_mut().expect("drained").settle();
        }
    }
    let _ = p.drain().expect("no panic");
    let state = p.state_mut().expect("drained");
    state.settle();
    let r1 = &state.tracks["r1"];
    assert!(!handed.is_empty(), "rows were handed off");
    let estimate: Vec<Pose2> = (handed.iter().map(|r| r.pose))
        .chain(r1.trajectory.poses().iter().copied())
        .collect();
    assert_eq!(estimate.len(), scans.len());
    // A row handed off before it settled would hold a pose the graph moved after: the map
    // (every scan at its final pose) would not be these poses' drawing.
    let mut expected = mapping::OccupancyGrid::new(mapping::GridConfig::default());
    for (scan, pose) in scans.iter().zip(&estimate) {
        expected.insert(pose, &crate::aggregator::scan_data(scan).beams);
    }
    assert!(
        r1.grid.clone().log_odds().cells == expected.clone().log_odds().cells,
        "r1's map is not its scans at the poses handed off and held"
    );
}
