use super::*;
use config::Localisation;
use proto::{Pose2D, RangeScan};

/// `robot`'s scan `seq`: 36 beams, 10 cm along x from the last, 100 ms later.
fn scan(robot: &str, seq: u64) -> RangeScan {
    RangeScan {
        robot_id: robot.into(),
        stamp_ns: 1_000_000_000 + seq * 100_000_000,
        bearings_rad: (0..36).map(|i| i as f32 * 0.17).collect(),
        ranges_m: (0..36).map(|i| 1.0 + 0.05 * i as f32).collect(),
        flags: vec![proto::messages::FLAG_HIT; 36],
        odometry_pose: Pose2D {
            x_m: 0.1 * seq as f64,
            ..Pose2D::default()
        },
        ..crate::scan_log::tests::scan(seq)
    }
}

fn fresh() -> AggregatorState {
    AggregatorState::new(Localisation::Odometry, 3.8)
}

/// Merges and logs `scans` as the aggregator does, compacting when due; syncs at the end.
fn merge_logged(store: &mut StateStore, state: &mut AggregatorState, scans: &[RangeScan]) {
    for s in scans {
        state.merge(&s.robot_id, s, s.stamp_ns).expect("merged");
        store.append(s).expect("logged");
        if store.compaction_due() {
            store.compact(state.snapshot_job()).expect("compacted");
            store.sync().expect("written");
        }
    }
    store.sync().expect("synced");
}

/// Restores `dir` into a fresh state, replays the log after the snapshot: the state and what
/// the restart found.
fn restart(dir: &Path) -> (AggregatorState, StateStore, u64, u64, u64) {
    let mut state = fresh();
    let (store, restored) = StateStore::open(dir, 10, &mut state).expect("reopened");
    for s in &restored.log.scans {
        state.merge_replayed(s, s.stamp_ns).expect("replayed");
    }
    let replayed = restored.log.scans.len() as u64;
    (
        state,
        store,
        restored.from_snapshot,
        replayed,
        restored.snapshots_quarantined,
    )
}

#[test]
fn a_restart_restores_the_newest_snapshot_replays_only_the_scans_after_it_and_falls_back_on_a_bad_one() {
    let dir = std::env::temp_dir().join(format!("omr-store-{}-{}", std::process::id(), crate::now_ns()));
    let mut state = fresh();
    let (mut store, restored) = StateStore::open(&dir, 10, &mut state).expect("opened");
    assert_eq!((restored.from_snapshot, restored.log.scans.len()), (0, 0));
    let scans: Vec<RangeScan> = (0..35)
        .map(|k| scan(if k % 2 == 0 { "r1" } else { "r2" }, k / 2))
        .collect();
    merge_logged(&mut store, &mut state, &scans);
    assert_eq!(store.compactions, 3, "every 10 scans");
    drop(store);
    let snapshots = scan_log::numbered_files(&dir, "snapshot-", ".bin").expect("listed");
    assert_eq!(snapshots.len(), 2, "the newest two are kept: {snapshots:?}");
    let oldest = *snapshots.iter().min().expect("one");
    let segments = scan_log::segments(&dir).expect("listed");
    assert!(
        segments.iter().all(|&g| g >= oldest),
        "covered segments removed: {segments:?}"
    );

    let (back, _, from_snapshot, replayed, bad) = restart(&dir);
    assert_eq!(
        (from_snapshot, replayed, bad),
        (30, 5, 0),
        "the newest snapshot and the 5 after it"
    );
    for (id, track) in &state.tracks {
        assert_eq!(back.tracks[id].trajectory.poses(), track.trajectory.poses(), "{id}");
        assert_eq!(
            back.tracks[id].trajectory.frame_seqs(),
            track.trajectory.frame_seqs(),
            "{id}"
        );
    }
    assert_eq!(
        back.merged.clone().log_odds().cells,
        state.merged.clone().log_odds().cells
    );

    // A flipped bit in the newest snapshot: moved aside, the older one and the log after it.
    let newest = snapshot_path(&dir, *snapshots.iter().max().expect("one"));
    let mut bytes = std::fs::read(&newest).expect("read");
    let at = bytes.len() / 2;
    bytes[at] ^= 0x10;
    std::fs::write(&newest, &bytes).expect("written");
    let (back, mut store, from_snapshot, replayed, bad) = restart(&dir);
    assert_eq!(
        (from_snapshot, replayed, bad),
        (20, 15, 1),
        "the older snapshot and the 15 after it"
    );
    assert!(newest.with_extension("bin.quarantine").exists(), "moved aside");
    for (id, track) in &state.tracks {
        assert_eq!(
            back.tracks[id].trajectory.frame_seqs(),
            track.trajectory.frame_seqs(),
            "{id}: every scan once"
        );
    }
    // It goes on compacting after a restart.
    let mut back = back;
    let more: Vec<RangeScan> = (35..60)
        .map(|k| scan(if k % 2 == 0 { "r1" } else { "r2" }, k / 2))
        .collect();
    merge_logged(&mut store, &mut back, &more);
    assert!(store.compactions >= 2, "{}", store.compactions);
    drop(store);
    let (again, _, from_snapshot, replayed, _) = restart(&dir);
    assert_eq!(from_snapshot + replayed, 60);
    assert_eq!(again.scans_merged(), 60);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_snapshot_file_that_is_not_one_is_named_before_it_is_decoded() {
    let mut state = fresh();
    for k in 0..3 {
        let s = scan("r1", k);
        state.merge("r1", &s, s.stamp_ns).expect("merged");
    }
    let bytes = encode_snapshot(&state.snapshot()).expect("encoded");
    assert_eq!(decode_snapshot(&bytes).expect("decoded"), state.snapshot());
    let e = |b: &[u8]| format!("{:#}", decode_snapshot(b).expect_err("refused"));
    assert!(e(&bytes[..10]).contains("header"), "{}", e(&bytes[..10]));
    assert!(e(&bytes[..bytes.len() - 1]).contains("body bytes"));
    let mut magic = bytes.clone();
    magic[0] = b'X';
    assert!(e(&magic).contains("not a snapshot"));
    let mut format = bytes.clone();
    format[4] = 9;
    assert!(e(&format).contains("format 9"));
    let mut flipped = bytes;
    let last = flipped.len() - 1;
    flipped[last] ^= 1;
    assert!(e(&flipped).contains("checksum"));
}

#[test]
fn a_snapshot_of_another_format_stops_the_start_and_is_left_where_it_is() {
    let dir = std::env::temp_dir().join(format!("omr-store-fmt-{}-{}", std::process::id(), crate::now_ns()));
    let mut state = fresh();
    let (mut store, _) = StateStore::open(&dir, 10, &mut state).expect("opened");
    let scans: Vec<RangeScan> = (0..12).map(|k| scan("r1", k)).collect();
    merge_logged(&mut store, &mut state, &scans);
    drop(store);
    let newest = *scan_log::numbered_files(&dir, "snapshot-", ".bin")
        .expect("listed")
        .iter()
        .max()
        .expect("a snapshot");
    let path = snapshot_path(&dir, newest);
    let mut bytes = std::fs::read(&path).expect("read");
    bytes[4..8].copy_from_slice(&(FORMAT + 1).to_le_bytes());
    std::fs::write(&path, &bytes).expect("written");
    let e = StateStore::open(&dir, 10, &mut fresh()).expect_err("another build's snapshot");
    let e = format!("{e:#}");
    assert!(e.contains(&format!("snapshot format {}", FORMAT + 1)), "{e}");
    assert!(
        path.exists() && !path.with_extension("bin.quarantine").exists(),
        "left in place"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
