//! A restarted aggregator resumes from a snapshot (issue 29): the state before it comes back
//! exactly, and the scans after it localise and map as well as without the restart.

use crate::AggregatorState;
use crate::aggregator::snapshot::SnapshotError;
use crate::aggregator_tests::{lap_scans, laps_truth, scan};
use config::Localisation;
use mapping::{CellState, OccupancyGrid};
use pose::Pose2;
use proto::{RangeScan, SensorKind};

/// The laser robot t1 maps the room's corner first; then r1 drives four laps.
fn run() -> (Vec<RangeScan>, Vec<Pose2>) {
    let mut scans: Vec<RangeScan> = (0..5u32)
        .map(|k| {
            let pose = Pose2::new(1.0 + 0.3 * f64::from(k), 1.0, 0.0);
            scan("t1", SensorKind::Laser, u64::from(k), pose, pose, 19.8)
        })
        .collect();
    let truth = laps_truth(4);
    scans.extend(lap_scans(&truth));
    (scans, truth)
}

fn merge_all(state: &mut AggregatorState, scans: &[RangeScan]) {
    for scan in scans {
        state.merge(&scan.robot_id, scan, scan.stamp_ns).expect("merged");
    }
    state.settle();
}

/// Every robot of `b` has in `a` the same poses (to the bit) and closures.
fn assert_localised_alike(a: &AggregatorState, b: &AggregatorState) {
    for (id, track) in &b.tracks {
        assert_eq!(
            a.tracks[id].trajectory.poses(),
            track.trajectory.poses(),
            "{id}'s poses"
        );
        assert_eq!(a.tracks[id].closures(), track.closures(), "{id}'s closures");
    }
}

fn cells(grid: &OccupancyGrid) -> Vec<CellState> {
    let (w, h, _, _) = grid.extent();
    (0..h as i64)
        .flat_map(|cy| (0..w as i64).map(move |cx| (cx, cy)))
        .map(|(cx, cy)| grid.state(cx, cy))
        .collect()
}

/// Share of `a`'s known cells that `b` draws the same at the same world point (two maps of
/// slightly different poses may differ in extent by a cell: compared by position, not index).
fn agreement(a: &OccupancyGrid, b: &OccupancyGrid) -> f64 {
    let (w, h, x0, y0) = a.extent();
    let r = a.config.resolution_m;
    let (mut known, mut same) = (0usize, 0usize);
    for cy in 0..h as i64 {
        for cx in 0..w as i64 {
            let state = a.state(cx, cy);
            if state == CellState::Unknown {
                continue;
            }
            known += 1;
            let (x, y) = (x0 + (cx as f64 + 0.5) * r, y0 + (cy as f64 + 0.5) * r);
            same += usize::from(b.state_at(x, y) == state);
        }
    }
    same as f64 / known.max(1) as f64
}

#[test]
fn a_restored_state_is_the_snapshot_and_goes_on_mapping_as_well_as_without_a_restart() {
    let (scans, truth) = run();
    let half = 5 + truth.len() / 2;
    let mut whole = AggregatorState::new(Localisation::PoseGraph, 3.8);
    merge_all(&mut whole, &scans);

    let mut before = AggregatorState::new(Localisation::PoseGraph, 3.8);
    merge_all(&mut before, &scans[..half]);
    let snapshot = before.snapshot();
    assert_eq!(snapshot.scans(), half as u64);
    let mut restored = AggregatorState::new(Localisation::PoseGraph, 3.8);
    restored.restore(snapshot.clone()).expect("restored");
    // The state before the snapshot, exactly.
    assert_eq!(restored.scans_merged(), half as u64);
    for (id, track) in &before.tracks {
        let back = &restored.tracks[id];
        assert_eq!(back.trajectory.poses(), track.trajectory.poses(), "{id}'s poses");
        assert_eq!(back.trajectory.frame_seqs(), track.trajectory.frame_seqs());
        assert_eq!(cells(&back.grid), cells(&track.grid), "{id}'s map");
        assert_eq!(back.match_counts(), track.match_counts());
        assert_eq!(back.closures(), track.closures());
    }
    assert_eq!(cells(&restored.merged), cells(&before.merged), "the merged map");
    assert!(!restored.take_dirty_tiles().is_empty(), "a restored map is published");
    // A scan merged before the snapshot is still a resend after it.
    let resent = &scans[half - 1];
    let error = restored.merge(&resent.robot_id, resent, resent.stamp_ns);
    assert!(error.is_err(), "a resend after the restore: {error:?}");

    // The rest, after the restore.
    let accepted_before = restored.tracks["r1"].closures().accepted;
    merge_all(&mut restored, &scans[half..]);
    let r1 = (&whole.tracks["r1"], &restored.tracks["r1"]);
    assert_eq!(r1.1.trajectory.poses().len(), truth.len());
    let rms = |estimate: &[Pose2]| mapping::trajectory_metrics(estimate, &truth).ate_rmse_m;
    let (rms_whole, rms_restored) = (rms(r1.0.trajectory.poses()), rms(r1.1.trajectory.poses()));
    eprintln!(
        "r1 RMS: {rms_whole:.3} m without a restart, {rms_restored:.3} m with; closures {:?} / {:?}",
        r1.0.closures(),
        r1.1.closures()
    );
    assert!(
        rms_restored <= rms_whole + 0.05 && rms_restored < 0.2,
        "after the restore r1 localises as well: RMS {rms_restored:.3} m against {rms_whole:.3} m"
    );
    assert!(
        r1.1.closures().accepted > accepted_before,
        "the resumed back end closes its revisits of the frozen part too"
    );
    let same = agreement(&whole.merged, &restored.merged);
    assert!(
        same > 0.97,
        "the merged maps agree on {:.1} % of known cells",
        100.0 * same
    );
}

#[test]
fn a_snapshot_goes_into_a_fresh_state_only_and_inconsistent_records_are_named() {
    let (scans, _) = run();
    let mut state = AggregatorState::new(Localisation::PoseGraph, 3.8);
    merge_all(&mut state, &scans[..40]);
    let snapshot = state.snapshot();
    let e = state.restore(snapshot.clone()).expect_err("not fresh");
    assert!(matches!(e, SnapshotError::NotFresh(40)), "{e}");
    let mut short = snapshot.clone();
    short.tracks.get_mut("r1").expect("r1").trajectory.columns_mut().1.pop();
    let e = AggregatorState::new(Localisation::PoseGraph, 3.8)
        .restore(short)
        .expect_err("a frame missing");
    assert!(
        e.to_string().contains("'r1'") && e.to_string().contains("frames"),
        "{e}"
    );
    let mut nan = snapshot.clone();
    nan.tracks.get_mut("t1").expect("t1").trajectory.poses_mut()[2].x_m = f64::NAN;
    let e = AggregatorState::new(Localisation::PoseGraph, 3.8)
        .restore(nan)
        .expect_err("a NaN pose");
    assert!(e.to_string().contains("pose 2"), "{e}");
    let mut grid = snapshot;
    grid.merged.log_odds.pop();
    let e = AggregatorState::new(Localisation::PoseGraph, 3.8)
        .restore(grid)
        .expect_err("a short map");
    assert!(e.to_string().contains("merged map"), "{e}");
}

#[test]
fn taking_snapshots_changes_nothing_in_the_state_it_is_taken_of() {
    // Merged one after another with every closure search awaited (as a replay does), the
    // same scans give the same state to the bit, snapshots taken every 25 scans or not.
    let (scans, _) = run();
    let mut plain = AggregatorState::new(Localisation::PoseGraph, 3.8);
    let mut snapshotted = AggregatorState::new(Localisation::PoseGraph, 3.8);
    for (k, scan) in scans.iter().enumerate() {
        plain.merge_replayed(scan, scan.stamp_ns).expect("merged");
        snapshotted.merge_replayed(scan, scan.stamp_ns).expect("merged");
        if k % 25 == 24 {
            let _ = snapshotted.snapshot();
        }
    }
    plain.settle();
    snapshotted.settle();
    assert_localised_alike(&snapshotted, &plain);
    assert_eq!(cells(&snapshotted.merged), cells(&plain.merged), "the merged map");
}

#[test]
fn a_snapshot_after_rows_were_handed_off_restores_the_rest_and_goes_on() {
    // 1 000 scans of a robot driving to and fro: the settled rows leave memory first.
    let pose_of = |k: u64| Pose2::new(1.0 + 0.01 * ((k % 200).min(200 - k % 200)) as f64, 1.5, 0.0);
    let scans: Vec<RangeScan> = (0..1_000u64)
        .map(|k| scan("r1", SensorKind::Omnicam, k, pose_of(k), pose_of(k), 3.8))
        .collect();
    let mut state = AggregatorState::new(Localisation::Odometry, 3.8);
    merge_all(&mut state, &scans[..900]);
    let handed = state.hand_off_settled_rows();
    assert_eq!(handed.len(), 1);
    assert_eq!(handed[0].1.len(), 900 - crate::aggregator::KEEP_ROWS);
    let snapshot = state.snapshot();
    let mut back = AggregatorState::new(Localisation::Odometry, 3.8);
    back.restore(snapshot).expect("restored");
    let (was, is) = (&state.tracks["r1"].trajectory, &back.tracks["r1"].trajectory);
    assert_eq!((is.first(), is.len()), (was.first(), 900));
    assert_eq!(is.poses(), was.poses());
    assert_eq!(cells(&back.merged), cells(&state.merged));
    // It goes on; a resend of a row handed off is refused (out of order), one kept is a duplicate.
    merge_all(&mut back, &scans[900..]);
    assert_eq!(back.tracks["r1"].trajectory.len(), 1_000);
    let reason = |s: &RangeScan, st: &mut AggregatorState| {
        st.merge("r1", s, 200_000_000_000).map(|_| ()).map_err(|e| e.reason())
    };
    assert_eq!(reason(&scans[10], &mut back), Err("out_of_order"));
    assert_eq!(reason(&scans[990], &mut back), Err("duplicate"));
}

#[test]
fn a_lock_step_merge_that_awaits_its_closure_search_localises_as_a_replay_does() {
    // Lock step (`with_back_end_awaited`): live merges, latencies and costs recorded, give the
    // poses a replay of the same scans gives, to the bit: the searches' timing plays no part.
    let (scans, _) = run();
    let mut live = AggregatorState::new(Localisation::PoseGraph, 3.8).with_back_end_awaited(true);
    let mut replayed = AggregatorState::new(Localisation::PoseGraph, 3.8);
    for scan in &scans {
        live.merge(&scan.robot_id.clone(), scan, scan.stamp_ns).expect("merged");
        // Other work on the host between scans: a search that is slow to finish still counts.
        std::thread::yield_now();
        replayed.merge_replayed(scan, scan.stamp_ns).expect("merged");
    }
    live.settle();
    replayed.settle();
    assert_localised_alike(&live, &replayed);
    for id in replayed.tracks.keys() {
        assert!(
            live.tracks[id].merge_costs.count() > 0,
            "{id}: live merges count their cost"
        );
    }
    assert_eq!(cells(&live.merged), cells(&replayed.merged), "the merged map");
}
