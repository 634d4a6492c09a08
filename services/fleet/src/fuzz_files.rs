//! Seeded fuzzing of every on-disk parser (issue 29): the scan log and the outbox records
//! (`scan_log::parse`), `merges.csv` lines, the trainer's saved state and the aggregator's
//! snapshots (decoded and restored; the body mutated behind a checksum made to match, so that
//! the decoder and the restore's checks are reached), under mutations of valid files. A panic is the failure; every input must end parsed or refused. A CI-sized run
//! is a unit test; `omnirange fuzz` the long one.

use proto::fuzz::{FuzzCounts, Rng, mutate};

fn scan(seq: u64) -> proto::RangeScan {
    proto::RangeScan {
        robot_id: "r1".into(),
        seq,
        stamp_ns: 1_000 + seq,
        sensor: proto::SensorKind::Omnicam,
        bearings_rad: vec![0.0, 1.0, 2.0],
        ranges_m: vec![1.5, 2.5, 3.8],
        flags: vec![0, 1, 3],
        odometry_pose: proto::Pose2D::default(),
        ground_truth_pose: None,
        histogram_version: 1,
        calibration_version: 0,
        frame_seq: seq,
    }
}

/// A snapshot of a state that merged a few scans, in its file format.
fn snapshot_seed() -> Vec<u8> {
    let mut state = service_cores::AggregatorState::new(config::Localisation::PoseGraph, 3.8);
    for seq in 0..4 {
        let _ = state.merge("r1", &scan(seq), 2_000 + seq);
    }
    crate::state_store::encode_snapshot(&state.snapshot()).unwrap_or_default()
}

/// A mutated snapshot body under a header that matches it; true if it decoded and restored.
fn snapshot_case(rng: &mut Rng, seed: &[u8]) -> bool {
    let body = mutate(rng, seed.get(24..).unwrap_or_default());
    let bytes = crate::state_store::wrap_snapshot_body(&body);
    crate::state_store::decode_snapshot(&bytes).is_ok_and(|snapshot| {
        let mut state = service_cores::AggregatorState::new(config::Localisation::PoseGraph, 3.8);
        state.restore(snapshot).is_ok()
    })
}

/// Three seed files: a scan log of a few records, `merges.csv` lines, a trainer state.
fn seeds() -> (Vec<u8>, String, String) {
    let mut log = Vec::new();
    for seq in 0..4 {
        if let Ok(record) = crate::scan_log::record_of(&scan(seq)) {
            log.extend_from_slice(&record);
        }
    }
    let csv = "r1,3,1003,2000,1,1500,1600,100,1700\nt1,4,1004,2100,1,1510,1610,90\n".to_owned();
    let state = include_str!("fuzz_trainer_state.json").to_owned();
    (log, csv, state)
}

/// Mutated scan logs, `merges.csv` lines and trainer states through their parsers.
pub fn fuzz_files(seed: u64, inputs: u64) -> FuzzCounts {
    let mut rng = Rng::new(seed);
    let mut counts = FuzzCounts::default();
    let (log, csv, state) = seeds();
    let dir = std::env::temp_dir().join(format!("omr-fuzz-files-{}-{seed}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let state_path = dir.join("state.json");
    let snapshot = snapshot_seed();
    for i in 0..inputs {
        let ok = match i % 4 {
            0 => {
                let bytes = mutate(&mut rng, &log);
                let (recovered, good) = crate::scan_log::parse(&bytes);
                assert!(good <= bytes.len(), "input {i}: parsed past the end");
                let covered = recovered.cut_bytes + recovered.quarantined_bytes();
                assert!(
                    covered <= bytes.len() as u64,
                    "input {i}: more bytes set aside than read"
                );
                recovered.quarantined.is_empty() && recovered.cut_bytes == 0
            }
            1 => {
                let bytes = mutate(&mut rng, csv.as_bytes());
                let text = String::from_utf8_lossy(&bytes);
                text.lines().all(|l| crate::merge_log::MergeRow::parse(l).is_some())
            }
            2 => snapshot_case(&mut rng, &snapshot),
            _ => {
                let bytes = mutate(&mut rng, state.as_bytes());
                std::fs::write(&state_path, &bytes).is_ok() && crate::trainer_service::read_state(&state_path).is_ok()
            }
        };
        counts.add(ok);
    }
    let _ = std::fs::remove_dir_all(&dir);
    counts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_seed_files_parse_whole() {
        let (log, csv, state) = seeds();
        let (recovered, good) = crate::scan_log::parse(&log);
        assert_eq!((recovered.scans.len(), good), (4, log.len()));
        assert!(csv.lines().all(|l| crate::merge_log::MergeRow::parse(l).is_some()));
        let path = std::env::temp_dir().join(format!("omr-fuzz-state-{}.json", std::process::id()));
        std::fs::write(&path, state).expect("write");
        crate::trainer_service::read_state(&path).expect("the seed state reads");
        let snapshot = crate::state_store::decode_snapshot(&snapshot_seed()).expect("the seed snapshot reads");
        assert_eq!(snapshot.scans(), 4);
        let mut state = service_cores::AggregatorState::new(config::Localisation::PoseGraph, 3.8);
        state.restore(snapshot).expect("and restores");
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn mutated_files_never_panic_their_parsers() {
        let counts = fuzz_files(7, 3_000);
        assert_eq!(counts.inputs, 3_000);
        assert!(counts.accepted > 50 && counts.refused > 500, "{counts:?}");
    }
}
