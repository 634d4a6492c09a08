//! A robot's outbox (issue 13, item 6): every scan a ranger or trainer publishes is first
//! written to `STATE_DIR/outbox-<robot>.log` on the robot's own disk, then put through the
//! cached zenoh publisher (`transport::reliable`). The publisher's cache covers a link cut or an
//! aggregator restart while the service lives; the outbox covers a restart of the service itself
//! (SIGKILL, a crash, a reboot): a restarted service publishes its outbox again first, and the
//! aggregator refuses what it has merged already (admission: same frame and stamp), so every
//! scan is merged once.
//!
//! File: the magic `OMOUTBX1`, a `u64` little-endian count of scans compacted away, then records
//! in the aggregator's scan-log format (`scan_log`). Write-ahead: a scan is appended (one
//! `write`) before it is sent, so a kill between the two loses nothing; `fdatasync` at most once
//! a second. The outbox keeps the last [`OUTBOX_KEEP`] scans (the publisher cache's size):
//! past twice that it is rewritten with the newest ones (temporary file, then rename).
//!
//! The count of every scan the robot ever published (`scans_published_total`) survives
//! restarts too: it is what the robot side of a multi-host summary compares with merged.

use crate::error::{FileOp, OnFile, Result, ServiceError};
use crate::periodic_sync::PeriodicSync;
use crate::scan_log::{parse, record_of};
use proto::RangeScan;
use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Scans an outbox keeps (and sends again after a restart).
pub const OUTBOX_KEEP: usize = transport::reliable::SCAN_CACHE;

const MAGIC: &[u8; 8] = b"OMOUTBX1";
const FILE_HEADER_BYTES: usize = 16;

/// A kept scan: its identity (capture stamp, frame) and its record bytes.
#[derive(Debug)]
struct Kept {
    stamp_ns: u64,
    frame_seq: u64,
    record: Vec<u8>,
}

/// An open outbox.
#[derive(Debug)]
pub struct Outbox {
    file: File,
    path: PathBuf,
    kept: VecDeque<Kept>,
    compacted: u64,
    syncing: PeriodicSync,
}

/// What the outbox did, for the service's report.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct OutboxCounts {
    /// Scans this robot ever published, over every restart (the outbox's count).
    #[serde(default)]
    pub scans_published_total: u64,
    /// Scans sent again at start from the outbox of an earlier instance.
    #[serde(default)]
    pub outbox_replayed: u64,
    /// Scans not sent because the very scan (same frame and stamp) was in the outbox already:
    /// a frame scanned again after a restart.
    #[serde(default)]
    pub outbox_repeats: u64,
}

impl Outbox {
    /// The outbox file of `robot_id` in `state_dir`.
    pub fn path_of(state_dir: &Path, robot_id: &str) -> PathBuf {
        state_dir.join(format!("outbox-{robot_id}.log"))
    }

    /// Opens (or creates) the outbox; returns it and the scans it holds, oldest first. A torn
    /// last record is cut; a file that is not an outbox is an error naming it.
    pub fn open(state_dir: &Path, robot_id: &str) -> Result<(Self, Vec<RangeScan>)> {
        std::fs::create_dir_all(state_dir).on_file(FileOp::Create, state_dir)?;
        let path = Self::path_of(state_dir, robot_id);
        let mut bytes = Vec::new();
        if path.exists() {
            File::open(&path)
                .and_then(|mut f| f.read_to_end(&mut bytes))
                .on_file(FileOp::Read, &path)?;
        }
        let (compacted, scans) = if bytes.is_empty() {
            (0, Vec::new())
        } else {
            if bytes.len() < FILE_HEADER_BYTES || &bytes[..8] != MAGIC {
                return Err(ServiceError::content(
                    &path,
                    "not an omnirange outbox (no OMOUTBX1 header): move it away",
                ));
            }
            let mut count = [0u8; 8];
            count.copy_from_slice(&bytes[8..FILE_HEADER_BYTES]);
            let (recovered, good) = parse(&bytes[FILE_HEADER_BYTES..]);
            if recovered.cut_bytes > 0 {
                tracing::warn!(path = %path.display(), cut_bytes = recovered.cut_bytes, "outbox: cutting a torn tail");
            }
            if !recovered.quarantined.is_empty() {
                // The file is rewritten below from the good records only.
                let aside = path.with_extension("quarantine");
                tracing::error!(
                    path = %path.display(),
                    quarantine = %aside.display(),
                    bytes = recovered.quarantined_bytes(),
                    "outbox: corrupt records in the middle moved aside; the good ones after them are kept"
                );
                crate::scan_log::quarantine(&aside, &recovered.quarantined)?;
            }
            bytes.truncate(FILE_HEADER_BYTES + good);
            (u64::from_le_bytes(count), recovered.scans)
        };
        let kept = scans
            .iter()
            .map(|s| Ok(kept_of(s, record_of(s)?)))
            .collect::<Result<VecDeque<_>>>()?;
        let mut outbox = Self {
            file: write_whole(&path, compacted, &kept)?,
            path,
            kept,
            compacted,
            syncing: PeriodicSync::new(),
        };
        outbox.compact_if_due()?;
        Ok((outbox, scans))
    }

    /// Appends `scan` before it is sent. `false`: this very scan (same frame and capture
    /// stamp) is in the outbox already and must not count or be sent again.
    pub fn append(&mut self, scan: &RangeScan) -> Result<bool> {
        let repeat = self
            .kept
            .iter()
            .rev()
            .take_while(|k| k.stamp_ns >= scan.stamp_ns)
            .any(|k| k.stamp_ns == scan.stamp_ns && k.frame_seq == scan.frame_seq);
        if repeat {
            return Ok(false);
        }
        let record = record_of(scan)?;
        self.file.write_all(&record).on_file(FileOp::Append, &self.path)?;
        self.kept.push_back(kept_of(scan, record));
        self.syncing.wrote();
        self.compact_if_due()?;
        Ok(true)
    }

    /// Every scan ever appended (compacted ones included).
    pub fn total(&self) -> u64 {
        self.compacted + self.kept.len() as u64
    }

    /// Syncs at most once a second.
    pub fn sync_if_due(&mut self) -> Result<()> {
        self.syncing.sync_if_due(&self.file, &self.path)
    }

    /// Syncs now.
    pub fn sync(&mut self) -> Result<()> {
        self.syncing.sync(&self.file, &self.path)
    }

    fn compact_if_due(&mut self) -> Result<()> {
        if self.kept.len() <= 2 * OUTBOX_KEEP {
            return Ok(());
        }
        let drop = self.kept.len() - OUTBOX_KEEP;
        self.kept.drain(..drop);
        self.compacted += drop as u64;
        self.file = write_whole(&self.path, self.compacted, &self.kept)?;
        self.syncing = PeriodicSync::new(); // written whole and synced
        Ok(())
    }
}

fn kept_of(scan: &RangeScan, record: Vec<u8>) -> Kept {
    Kept {
        stamp_ns: scan.stamp_ns,
        frame_seq: scan.frame_seq,
        record,
    }
}

/// Writes the whole outbox to a temporary file, syncs it and renames it over `path`; returns
/// the file opened for appending.
fn write_whole(path: &Path, compacted: u64, kept: &VecDeque<Kept>) -> Result<File> {
    let tmp = path.with_extension("log.tmp");
    let mut bytes = Vec::with_capacity(FILE_HEADER_BYTES + kept.iter().map(|k| k.record.len()).sum::<usize>());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&compacted.to_le_bytes());
    for k in kept {
        bytes.extend_from_slice(&k.record);
    }
    let mut f = File::create(&tmp).on_file(FileOp::Create, &tmp)?;
    f.write_all(&bytes)
        .and_then(|()| f.sync_data())
        .on_file(FileOp::Write, &tmp)?;
    std::fs::rename(&tmp, path).on_file(FileOp::Rename, &tmp)?;
    OpenOptions::new().append(true).open(path).on_file(FileOp::Open, path)
}

/// Scans out: the outbox, then the cached publisher.
pub struct ScanOut {
    publisher: transport::reliable::CachedPublisher,
    outbox: Outbox,
    /// What the outbox did.
    pub counts: OutboxCounts,
}

impl std::fmt::Debug for ScanOut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScanOut")
            .field("key", &self.publisher.key())
            .field("outbox", &self.outbox)
            .field("counts", &self.counts)
            .finish()
    }
}

impl ScanOut {
    /// Declares the cached publisher on `key` and sends the outbox of an earlier instance of
    /// this robot's service again (the aggregator refuses what it has).
    pub async fn open(session: &transport::Session, key: &str, state_dir: &Path, robot_id: &str) -> Result<Self> {
        let publisher = transport::reliable::declare_cached_publisher(session, key).await?;
        let (outbox, earlier) = Outbox::open(state_dir, robot_id)?;
        for scan in &earlier {
            transport::reliable::publish_cached(&publisher, scan).await?;
        }
        if !earlier.is_empty() {
            tracing::info!(
                scans = earlier.len(),
                total = outbox.total(),
                "outbox: sent the earlier scans again"
            );
        }
        let counts = OutboxCounts {
            scans_published_total: outbox.total(),
            outbox_replayed: earlier.len() as u64,
            outbox_repeats: 0,
        };
        Ok(Self {
            publisher,
            outbox,
            counts,
        })
    }

    /// Appends `scan` to the outbox and sends it with its timing (`received_ns`: when its
    /// frame or sweep left shared memory); `None`: a repeat, not sent (see [`Outbox::append`]).
    pub async fn publish(&mut self, scan: &RangeScan, received_ns: u64) -> Result<Option<transport::reliable::Timing>> {
        if !self.outbox.append(scan)? {
            self.counts.outbox_repeats += 1;
            tracing::debug!(frame = scan.frame_seq, "scan already in the outbox: not sent again");
            return Ok(None);
        }
        self.counts.scans_published_total = self.outbox.total();
        let timing = transport::reliable::publish_cached_timed(&self.publisher, scan, received_ns).await?;
        self.outbox.sync_if_due()?;
        Ok(Some(timing))
    }

    /// Syncs the outbox (at shutdown).
    pub fn sync(&mut self) -> Result<()> {
        self.outbox.sync()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan(frame_seq: u64) -> RangeScan {
        RangeScan {
            robot_id: "r1".into(),
            seq: frame_seq,
            stamp_ns: 5_000 + 10 * frame_seq,
            sensor: proto::SensorKind::Omnicam,
            bearings_rad: vec![0.0, 1.0],
            ranges_m: vec![1.5, 2.5],
            flags: vec![0, 1],
            odometry_pose: proto::Pose2D::default(),
            ground_truth_pose: None,
            histogram_version: 1,
            calibration_version: 0,
            frame_seq,
        }
    }

    fn temp_dir(what: &str) -> PathBuf {
        std::env::temp_dir().join(format!("omr-{what}-{}-{}", std::process::id(), crate::now_ns()))
    }

    #[test]
    fn an_outbox_survives_a_restart_skips_repeats_and_keeps_counting_past_compaction() {
        let dir = temp_dir("outbox");
        let (mut outbox, earlier) = Outbox::open(&dir, "r1").expect("open");
        assert!(earlier.is_empty());
        for f in 0..3 {
            assert!(outbox.append(&scan(f)).expect("append"));
        }
        // The frame a lock-step driver sends again after a restart gives the same scan.
        assert!(!outbox.append(&scan(2)).expect("repeat"), "a repeat is refused");
        drop(outbox);
        let (mut outbox, earlier) = Outbox::open(&dir, "r1").expect("reopen");
        assert_eq!(earlier.iter().map(|s| s.frame_seq).collect::<Vec<_>>(), vec![0, 1, 2]);
        assert!(!outbox.append(&scan(2)).expect("repeat after restart"));
        let n = 2 * OUTBOX_KEEP as u64 + 5;
        for f in 3..n {
            assert!(outbox.append(&scan(f)).expect("append"));
        }
        assert_eq!(outbox.total(), n, "compaction keeps the count");
        drop(outbox);
        let (outbox, earlier) = Outbox::open(&dir, "r1").expect("reopen after compaction");
        assert_eq!(outbox.total(), n);
        assert!(earlier.len() <= 2 * OUTBOX_KEEP && earlier.len() >= OUTBOX_KEEP);
        assert_eq!(earlier.last().map(|s| s.frame_seq), Some(n - 1), "the newest are kept");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_torn_outbox_tail_is_cut_and_a_foreign_file_is_named() {
        let dir = temp_dir("outbox-torn");
        let (mut outbox, _) = Outbox::open(&dir, "r1").expect("open");
        for f in 0..4 {
            outbox.append(&scan(f)).expect("append");
        }
        drop(outbox);
        let path = Outbox::path_of(&dir, "r1");
        let bytes = std::fs::read(&path).expect("read");
        std::fs::write(&path, &bytes[..bytes.len() - 7]).expect("tear");
        let (outbox, earlier) = Outbox::open(&dir, "r1").expect("reopen torn");
        assert_eq!(earlier.len(), 3);
        assert_eq!(outbox.total(), 3);
        drop(outbox);
        std::fs::write(&path, b"not an outbox at all").expect("write");
        let e = Outbox::open(&dir, "r1").expect_err("a foreign file");
        assert!(e.to_string().contains("outbox-r1.log"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
