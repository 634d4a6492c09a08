//! The aggregator's durable state (issue 13): an append-only log of every scan it merged, in
//! merge order, replayed through a fresh `AggregatorState` when the aggregator starts again.
//!
//! Record: `u32` little-endian length, `u64` FNV-1a of the bytes, then the scan as
//! `proto::encode` wrote it. A torn last record (a kill in the middle of a write) fails its
//! length or checksum; the log is cut there and the rest is kept.
//!
//! Durability: each record is one `write` call straight after the merge, so a killed aggregator
//! (SIGKILL, a panic) loses nothing the kernel has; `fdatasync` runs at most once a second, on a
//! thread beside the merging (`periodic_sync`), and at shutdown, so a power cut loses at most the
//! last second of records. Those scans are then still in the publishers' caches
//! (`transport::reliable`) unless the publishers restarted too.
//!
//! The log is the only snapshot: replaying it re-runs the localisation (a few ms per scan,
//! measured in BENCHMARKS.md), which gives the same map without a second format to keep in step
//! with `AggregatorState`. It grows by one scan (≈ 3 KB) per merge.

use crate::periodic_sync::PeriodicSync;
pub use crate::periodic_sync::SYNC_PERIOD;
use anyhow::{Context, Result};
use proto::RangeScan;
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

const HEADER_BYTES: usize = 12;

/// An open scan log.
#[derive(Debug)]
pub struct ScanLog {
    file: File,
    path: PathBuf,
    syncing: PeriodicSync,
    /// Records appended by this process.
    pub appended: u64,
}

/// What opening a log found.
#[derive(Debug, Default)]
pub struct Recovered {
    /// The scans, in the order they were merged.
    pub scans: Vec<RangeScan>,
    /// Bytes of a torn or corrupt tail that were cut off.
    pub cut_bytes: u64,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

impl ScanLog {
    /// Opens (or creates) `dir/scans.log`, reads every whole record and cuts a torn tail.
    pub fn open(dir: &Path) -> Result<(Self, Recovered)> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join("scans.log");
        let mut file = OpenOptions::new()
            .read(true)
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes)
            .with_context(|| format!("reading {}", path.display()))?;
        let (recovered, good_len) = parse(&bytes);
        if good_len < bytes.len() {
            tracing::warn!(
                path = %path.display(),
                cut_bytes = bytes.len() - good_len,
                "scan log: cutting a torn or corrupt tail"
            );
            file.set_len(good_len as u64)
                .with_context(|| format!("truncating {}", path.display()))?;
            file.seek(SeekFrom::End(0))?;
        }
        let log = Self {
            file,
            path,
            syncing: PeriodicSync::new(),
            appended: 0,
        };
        Ok((log, recovered))
    }

    /// Appends one merged scan (one `write`; synced by [`ScanLog::sync_if_due`]).
    pub fn append(&mut self, scan: &RangeScan) -> Result<()> {
        let record = record_of(scan)?;
        self.file
            .write_all(&record)
            .with_context(|| format!("appending to {}", self.path.display()))?;
        self.appended += 1;
        self.syncing.wrote();
        Ok(())
    }

    /// Syncs if [`SYNC_PERIOD`] has passed since the last sync and something was written.
    pub fn sync_if_due(&mut self) -> Result<()> {
        self.syncing.sync_if_due(&self.file, &self.path)
    }

    /// Syncs now.
    pub fn sync(&mut self) -> Result<()> {
        self.syncing.sync(&self.file, &self.path)
    }
}

/// One record: length, checksum, the encoded scan (also the robots' outbox format, `outbox`).
pub(crate) fn record_of(scan: &RangeScan) -> Result<Vec<u8>> {
    let body = proto::encode(scan)?;
    let mut record = Vec::with_capacity(HEADER_BYTES + body.len());
    record.extend_from_slice(&(body.len() as u32).to_le_bytes());
    record.extend_from_slice(&fnv1a(&body).to_le_bytes());
    record.extend_from_slice(&body);
    Ok(record)
}

/// The whole records of `bytes` and the length they cover.
pub(crate) fn parse(bytes: &[u8]) -> (Recovered, usize) {
    let mut recovered = Recovered::default();
    let mut at = 0;
    while bytes.len() - at >= HEADER_BYTES {
        let len = u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]) as usize;
        let mut sum = [0u8; 8];
        sum.copy_from_slice(&bytes[at + 4..at + HEADER_BYTES]);
        let Some(body) = bytes.get(at + HEADER_BYTES..at + HEADER_BYTES + len) else {
            break;
        };
        if fnv1a(body) != u64::from_le_bytes(sum) {
            break;
        }
        let Ok(scan) = proto::decode::<RangeScan>(body) else {
            break;
        };
        recovered.scans.push(scan);
        at += HEADER_BYTES + len;
    }
    recovered.cut_bytes = (bytes.len() - at) as u64;
    (recovered, at)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(seq: u64) -> RangeScan {
        RangeScan {
            robot_id: "r1".into(),
            seq,
            stamp_ns: 1_000 + seq,
            sensor: proto::SensorKind::Omnicam,
            bearings_rad: vec![0.0, 1.0],
            ranges_m: vec![1.5, 2.5],
            flags: vec![0, 1],
            odometry_pose: proto::Pose2D {
                x_m: seq as f64,
                y_m: 0.0,
                yaw_rad: 0.0,
            },
            ground_truth_pose: None,
            histogram_version: 1,
            calibration_version: 0,
            frame_seq: seq,
        }
    }

    #[test]
    fn scans_come_back_in_order_and_a_torn_tail_is_cut_not_fatal() {
        let dir = std::env::temp_dir().join(format!("omr-scanlog-{}-{}", std::process::id(), crate::now_ns()));
        let (mut log, recovered) = ScanLog::open(&dir).expect("open");
        assert!(recovered.scans.is_empty());
        for seq in 0..5 {
            log.append(&scan(seq)).expect("append");
        }
        log.sync().expect("sync");
        drop(log);
        // A kill in the middle of the sixth record.
        let path = dir.join("scans.log");
        let mut torn = std::fs::read(&path).expect("read");
        let whole = torn.len();
        let mut record = Vec::new();
        let body = proto::encode(&scan(5)).expect("encode");
        record.extend_from_slice(&(body.len() as u32).to_le_bytes());
        record.extend_from_slice(&fnv1a(&body).to_le_bytes());
        record.extend_from_slice(&body[..body.len() / 2]);
        torn.extend_from_slice(&record);
        std::fs::write(&path, &torn).expect("write");
        let (mut log, recovered) = ScanLog::open(&dir).expect("reopen");
        let seqs: Vec<u64> = recovered.scans.iter().map(|s| s.seq).collect();
        assert_eq!(seqs, vec![0, 1, 2, 3, 4]);
        assert_eq!(
            std::fs::metadata(&path).expect("meta").len() as usize,
            whole,
            "tail cut"
        );
        log.append(&scan(5)).expect("append after the cut");
        drop(log);
        let (_, recovered) = ScanLog::open(&dir).expect("reopen");
        assert_eq!(recovered.scans.len(), 6);
        assert_eq!(recovered.scans[5], scan(5));
        // A flipped byte in the middle ends the log there.
        let mut bytes = std::fs::read(&path).expect("read");
        bytes[HEADER_BYTES + 3] ^= 0x40;
        let (parsed, good) = parse(&bytes);
        assert_eq!((parsed.scans.len(), good), (0, 0));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
