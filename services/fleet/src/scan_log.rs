//! The aggregator's durable state (issue 13): an append-only log of every scan it merged, in
//! merge order, replayed through a fresh `AggregatorState` when the aggregator starts again.
//!
//! Record: `u32` little-endian length, `u64` FNV-1a of the bytes, then the scan as
//! `proto::encode` wrote it. A torn last record (a kill in the middle of a write) fails its
//! length or checksum; the log is cut there and the rest is kept. A bad record in the middle (a
//! flipped bit on disk) is moved aside into `scans.quarantine` (appended, bytes as found) and
//! the good records after it are kept (issue 29: it used to cut everything after it): parsing
//! goes on at the next offset where a whole record with a good checksum starts.
//!
//! Durability: each record is one `write` call straight after the merge, so a killed aggregator
//! (SIGKILL, a panic) loses nothing the kernel has; `fdatasync` runs at most once a second, on a
//! thread beside the merging (`periodic_sync`), and at shutdown, so a power cut loses at most the
//! last second of records. Those scans are then still in the publishers' caches
//! (`transport::reliable`) unless the publishers restarted too.
//!
//! Segments (issue 29): the log is a series of files `scans-<g>.log`. Every
//! `[fleet] compact_every_scans` the aggregator starts the next segment and writes a snapshot
//! of its state that covers every segment before it (`state_store`); segments the snapshots
//! cover are removed. A restart restores the snapshot and replays the segments after it
//! through the localisation (a few ms per scan): replay time and disk stay bounded.

use crate::error::{FileOp, OnFile, Result};
use crate::periodic_sync::PeriodicSync;
pub use crate::periodic_sync::SYNC_PERIOD;
use proto::RangeScan;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

const HEADER_BYTES: usize = 12;

/// An open scan log.
#[derive(Debug)]
pub struct ScanLog {
    file: File,
    path: PathBuf,
    dir: PathBuf,
    /// The number of the segment being written.
    segment: u64,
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
    /// Corrupt spans between good records, as found (moved aside, not replayed).
    pub quarantined: Vec<Vec<u8>>,
}

impl Recovered {
    /// Bytes moved aside.
    pub fn quarantined_bytes(&self) -> u64 {
        self.quarantined.iter().map(|q| q.len() as u64).sum()
    }
}

/// Appends corrupt spans to `path` (the quarantine beside a log), durably.
pub(crate) fn quarantine(path: &Path, spans: &[Vec<u8>]) -> Result<()> {
    let mut file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .on_file(FileOp::Open, path)?;
    for span in spans {
        file.write_all(span).on_file(FileOp::Write, path)?;
    }
    file.sync_all().on_file(FileOp::Sync, path)
}

/// FNV-1a of `bytes`: the records' checksum (and the state store's snapshots').
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

impl ScanLog {
    /// Opens the log in `dir`: reads every whole record of the segments from `from_segment` on
    /// (those before are covered by the snapshot in use, `state_store`), moving corrupt spans
    /// aside and cutting torn tails, and starts a new segment for appends.
    pub fn open(dir: &Path, from_segment: u64) -> Result<(Self, Recovered)> {
        std::fs::create_dir_all(dir).on_file(FileOp::Create, dir)?;
        let legacy = dir.join("scans.log");
        if legacy.exists() {
            // One file before issue 29's segments: it is segment 0.
            std::fs::rename(&legacy, segment_path(dir, 0)).on_file(FileOp::Rename, &legacy)?;
        }
        let segments = segments(dir)?;
        let mut recovered = Recovered::default();
        for &g in segments.iter().filter(|&&g| g >= from_segment) {
            let part = recover_segment(dir, &segment_path(dir, g))?;
            recovered.scans.extend(part.scans);
            recovered.cut_bytes += part.cut_bytes;
            recovered.quarantined.extend(part.quarantined);
        }
        let segment = segments.last().map_or(from_segment, |&g| g.max(from_segment)) + 1;
        let log = Self::create(dir, segment)?;
        Ok((log, recovered))
    }

    fn create(dir: &Path, segment: u64) -> Result<Self> {
        let path = segment_path(dir, segment);
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .on_file(FileOp::Open, &path)?;
        Ok(Self {
            file,
            path,
            dir: dir.to_owned(),
            segment,
            syncing: PeriodicSync::new(),
            appended: 0,
        })
    }

    /// Starts the next segment; returns its number and a handle of the one before, which the
    /// caller syncs (with the folder) beside the merging — the fsyncs took milliseconds on the
    /// merging thread. A snapshot of the state taken now (before the next append) covers every
    /// segment before the new one.
    pub fn rotate(&mut self) -> Result<(u64, File)> {
        let old = (self.file.try_clone()).on_file(FileOp::Open, &self.path)?;
        let next = Self::create(&self.dir, self.segment + 1)?;
        let appended = self.appended;
        *self = next;
        self.appended = appended;
        Ok((self.segment, old))
    }

    /// The segment being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one merged scan (one `write`; synced by [`ScanLog::sync_if_due`]).
    pub fn append(&mut self, scan: &RangeScan) -> Result<()> {
        let record = record_of(scan)?;
        self.file.write_all(&record).on_file(FileOp::Append, &self.path)?;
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

/// Segment `g` of the log in `dir`.
pub fn segment_path(dir: &Path, g: u64) -> PathBuf {
    dir.join(format!("scans-{g:010}.log"))
}

/// The log's segment numbers in `dir`, ascending.
pub fn segments(dir: &Path) -> Result<Vec<u64>> {
    let mut found = numbered_files(dir, "scans-", ".log")?;
    found.sort_unstable();
    Ok(found)
}

/// The numbers `n` of the files `<prefix><n><suffix>` in `dir`.
pub(crate) fn numbered_files(dir: &Path, prefix: &str, suffix: &str) -> Result<Vec<u64>> {
    let entries = std::fs::read_dir(dir).on_file(FileOp::Read, dir)?;
    let mut found = Vec::new();
    for entry in entries {
        let name = entry.on_file(FileOp::Read, dir)?.file_name();
        let number = (name.to_str()).and_then(|n| n.strip_prefix(prefix)?.strip_suffix(suffix)?.parse::<u64>().ok());
        found.extend(number);
    }
    Ok(found)
}

/// Removes the segments before `g` (a snapshot covers them); returns how many.
pub fn remove_segments_below(dir: &Path, g: u64) -> Result<usize> {
    let old: Vec<u64> = segments(dir)?.into_iter().filter(|&s| s < g).collect();
    for &s in &old {
        let path = segment_path(dir, s);
        std::fs::remove_file(&path).on_file(FileOp::Remove, &path)?;
    }
    Ok(old.len())
}

/// Reads one segment's whole records; a corrupt span in the middle is moved aside (the
/// segment rewritten without it), a torn tail cut.
fn recover_segment(dir: &Path, path: &Path) -> Result<Recovered> {
    let bytes = std::fs::read(path).on_file(FileOp::Read, path)?;
    let (recovered, good_len) = parse(&bytes);
    if !recovered.quarantined.is_empty() {
        let aside = dir.join("scans.quarantine");
        tracing::error!(
            path = %path.display(),
            quarantine = %aside.display(),
            spans = recovered.quarantined.len(),
            bytes = recovered.quarantined_bytes(),
            kept = recovered.scans.len(),
            "scan log: corrupt records in the middle moved aside; the good ones after them are kept"
        );
        quarantine(&aside, &recovered.quarantined)?;
        let mut whole = Vec::new();
        for scan in &recovered.scans {
            whole.extend_from_slice(&record_of(scan)?);
        }
        crate::files::write_durable(path, &whole, 0o644).on_file(FileOp::Write, path)?;
    } else if good_len < bytes.len() {
        tracing::warn!(
            path = %path.display(),
            cut_bytes = bytes.len() - good_len,
            "scan log: cutting a torn or corrupt tail"
        );
        let file = OpenOptions::new().write(true).open(path).on_file(FileOp::Open, path)?;
        file.set_len(good_len as u64).on_file(FileOp::Truncate, path)?;
        file.sync_all().on_file(FileOp::Sync, path)?;
    }
    Ok(recovered)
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

/// The whole record at `at`, if one starts there: its scan and where the next starts.
fn record_at(bytes: &[u8], at: usize) -> Option<(RangeScan, usize)> {
    let header = bytes.get(at..at.checked_add(HEADER_BYTES)?)?;
    let len = u32::from_le_bytes([header[0], header[1], header[2], header[3]]) as usize;
    if len > proto::MAX_MESSAGE_BYTES {
        return None;
    }
    let mut sum = [0u8; 8];
    sum.copy_from_slice(&header[4..]);
    let end = at + HEADER_BYTES + len;
    let body = bytes.get(at + HEADER_BYTES..end)?;
    if fnv1a(body) != u64::from_le_bytes(sum) {
        return None;
    }
    Some((proto::decode::<RangeScan>(body).ok()?, end))
}

/// The first offset at or after `from` where a whole record starts (its body begins with the
/// codec's magic and its checksum holds).
fn next_record(bytes: &[u8], from: usize) -> Option<usize> {
    let magic = b"OMNR";
    (from..bytes.len().saturating_sub(HEADER_BYTES + magic.len()))
        .filter(|&p| &bytes[p + HEADER_BYTES..p + HEADER_BYTES + magic.len()] == magic)
        .find(|&p| record_at(bytes, p).is_some())
}

/// The whole records of `bytes`, the corrupt spans between them, and the length up to the end
/// of the last whole record (what follows it is a torn or corrupt tail).
pub(crate) fn parse(bytes: &[u8]) -> (Recovered, usize) {
    let mut recovered = Recovered::default();
    let mut at = 0;
    while at < bytes.len() {
        if let Some((scan, next)) = record_at(bytes, at) {
            recovered.scans.push(scan);
            at = next;
            continue;
        }
        let Some(next) = next_record(bytes, at + 1) else {
            break;
        };
        recovered.quarantined.push(bytes[at..next].to_vec());
        at = next;
    }
    recovered.cut_bytes = (bytes.len() - at) as u64;
    (recovered, at)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A small scan of r1 (the state store's tests use it too).
    pub(crate) fn scan(seq: u64) -> RangeScan {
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
        let (mut log, recovered) = ScanLog::open(&dir, 0).expect("open");
        assert!(recovered.scans.is_empty());
        let path = log.path().to_owned();
        for seq in 0..5 {
            log.append(&scan(seq)).expect("append");
        }
        log.sync().expect("sync");
        drop(log);
        // A kill in the middle of the sixth record.
        let mut torn = std::fs::read(&path).expect("read");
        let whole = torn.len();
        let mut record = Vec::new();
        let body = proto::encode(&scan(5)).expect("encode");
        record.extend_from_slice(&(body.len() as u32).to_le_bytes());
        record.extend_from_slice(&fnv1a(&body).to_le_bytes());
        record.extend_from_slice(&body[..body.len() / 2]);
        torn.extend_from_slice(&record);
        std::fs::write(&path, &torn).expect("write");
        let (mut log, recovered) = ScanLog::open(&dir, 0).expect("reopen");
        let seqs: Vec<u64> = recovered.scans.iter().map(|s| s.seq).collect();
        assert_eq!(seqs, vec![0, 1, 2, 3, 4]);
        assert_eq!(
            std::fs::metadata(&path).expect("meta").len() as usize,
            whole,
            "tail cut"
        );
        log.append(&scan(5)).expect("append after the cut");
        drop(log);
        let (_, recovered) = ScanLog::open(&dir, 0).expect("reopen");
        assert_eq!(recovered.scans.len(), 6);
        assert_eq!(recovered.scans[5], scan(5));
        // A flipped byte in the first record: it is moved aside, the five after it are kept
        // (issue 29: they used to be cut with it).
        let mut bytes = std::fs::read(&path).expect("read");
        let first_len = record_of(&scan(0)).expect("record").len();
        bytes[HEADER_BYTES + 3] ^= 0x40;
        std::fs::write(&path, &bytes).expect("write");
        let (mut log, recovered) = ScanLog::open(&dir, 0).expect("reopen");
        let seqs: Vec<u64> = recovered.scans.iter().map(|s| s.seq).collect();
        assert_eq!(seqs, vec![1, 2, 3, 4, 5]);
        assert_eq!(recovered.quarantined_bytes() as usize, first_len);
        let aside = std::fs::read(dir.join("scans.quarantine")).expect("quarantine");
        assert_eq!(aside.len(), first_len, "the bad record, as found");
        log.append(&scan(6)).expect("append after the quarantine");
        drop(log);
        let (_, recovered) = ScanLog::open(&dir, 0).expect("reopen");
        let seqs: Vec<u64> = recovered.scans.iter().map(|s| s.seq).collect();
        assert_eq!(seqs, vec![1, 2, 3, 4, 5, 6], "the rewritten log takes appends");
        assert!(recovered.quarantined.is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
