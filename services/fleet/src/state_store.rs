//! The aggregator's durable state (issue 29): its scan log in segments (`scan_log`) and,
//! every `[fleet] compact_every_scans` merged scans, a snapshot of its state that covers the
//! segments before it, so that a restart restores the snapshot and replays only the scans
//! after it (bounded time, bounded disk) — a database's checkpoint and write-ahead log.
//!
//! Snapshot file `snapshot-<g>.bin` (covers segments < g): `OMNS`, format `u32`, body length
//! `u64`, FNV-1a of the body `u64` (all little-endian), then the body: bincode (serde, standard)
//! of `service_cores::aggregator::snapshot::AggregatorSnapshot`. Written durably (temporary
//! file fsynced, renamed, folder fsynced) on a thread beside the merging.
//!
//! The newest two snapshots are kept, and the segments after the older one: a snapshot that
//! cannot be read (a flipped bit, a restore that refuses it) is moved aside
//! (`.quarantine`, counted) and the one before it is used with the segments after that one.

use crate::error::{FileOp, OnFile, Result, ServiceError, SnapshotFileError};
use crate::scan_log::{self, Recovered, ScanLog, fnv1a};
use service_cores::AggregatorState;
use service_cores::aggregator::snapshot::{AggregatorSnapshot, SnapshotJob};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

const MAGIC: &[u8; 4] = b"OMNS";
/// 2: latencies and costs counted in buckets (`service_cores::durations`), not listed.
const FORMAT: u32 = 2;
const HEADER_BYTES: usize = 24;

/// Snapshots kept: the newest and the one before it (a fallback).
const SNAPSHOTS_KEPT: usize = 2;

/// Bytes of a snapshot in its file format.
pub fn encode_snapshot(snapshot: &AggregatorSnapshot) -> Result<Vec<u8>, SnapshotFileError> {
    let body =
        bincode::serde::encode_to_vec(snapshot, bincode::config::standard()).map_err(SnapshotFileError::Encode)?;
    Ok(wrap_snapshot_body(&body))
}

/// A snapshot body under its header (magic, format, length, checksum).
pub fn wrap_snapshot_body(body: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(HEADER_BYTES + body.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&FORMAT.to_le_bytes());
    bytes.extend_from_slice(&(body.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&fnv1a(body).to_le_bytes());
    bytes.extend_from_slice(body);
    bytes
}

/// A snapshot from its file's bytes; the error names what is wrong. The checksum is checked
/// before the body is decoded; behind it, a length in the body cannot make the decoder
/// allocate beyond the body's own size (bincode's serde path reads sequences element by
/// element, serde preallocating at most 1 MiB), and the restore checks every pose, point and
/// map against the area (`AggregatorState::restore`).
pub fn decode_snapshot(bytes: &[u8]) -> Result<AggregatorSnapshot, SnapshotFileError> {
    let header = bytes.get(..HEADER_BYTES).ok_or(SnapshotFileError::Short {
        len: bytes.len(),
        header: HEADER_BYTES,
    })?;
    if &header[..4] != MAGIC {
        return Err(SnapshotFileError::Magic(header[..4].try_into().unwrap_or([0; 4])));
    }
    let word = |at: usize| u64::from_le_bytes(header[at..at + 8].try_into().unwrap_or([0; 8]));
    let format = u32::from_le_bytes(header[4..8].try_into().unwrap_or([0; 4]));
    if format != FORMAT {
        return Err(SnapshotFileError::Format {
            found: format,
            reads: FORMAT,
        });
    }
    let body = &bytes[HEADER_BYTES..];
    if word(8) != body.len() as u64 {
        return Err(SnapshotFileError::Length {
            said: word(8),
            has: body.len(),
        });
    }
    if fnv1a(body) != word(16) {
        return Err(SnapshotFileError::Checksum);
    }
    let (snapshot, read) =
        bincode::serde::decode_from_slice(body, bincode::config::standard()).map_err(SnapshotFileError::Decode)?;
    if read != body.len() {
        return Err(SnapshotFileError::Trailing(body.len() - read));
    }
    Ok(snapshot)
}

/// A snapshot another build wrote (its header whole, its format not this build's) is not
/// corrupt: moving it aside would lose the scans it covers (their log segments are gone). The
/// aggregator does not start; nothing is changed on disk.
fn refuse_other_format(path: &Path) -> Result<()> {
    use std::io::Read;
    let mut header = [0u8; 8];
    let read = std::fs::File::open(path).and_then(|mut f| f.read_exact(&mut header));
    if read.is_ok() && &header[..4] == MAGIC {
        let format = u32::from_le_bytes([header[4], header[5], header[6], header[7]]);
        if format != FORMAT {
            return Err(ServiceError::content(
                path,
                format!(
                    "snapshot format {format}, this build reads {FORMAT}; run the build that wrote it, \
                     or move the state folder aside to start empty (nothing was changed)"
                ),
            ));
        }
    }
    Ok(())
}

fn snapshot_path(dir: &Path, g: u64) -> PathBuf {
    dir.join(format!("snapshot-{g:010}.bin"))
}

/// What a restart found and did.
#[derive(Debug, Default)]
pub struct Restored {
    /// Scans restored from the snapshot.
    pub from_snapshot: u64,
    /// The scans of the log after it, to replay.
    pub log: Recovered,
    /// Snapshots that could not be used (moved aside).
    pub snapshots_quarantined: u64,
}

/// A compaction written beside the merging: (its segment boundary, bytes) or why not.
type Written = Result<(u64, usize)>;

/// The aggregator's scan log and snapshots.
#[derive(Debug)]
pub struct StateStore {
    dir: PathBuf,
    log: ScanLog,
    compact_every_scans: u64,
    /// Scans appended since the last compaction started.
    since_compaction: u64,
    writer: Option<JoinHandle<Written>>,
    /// Compactions written.
    pub compactions: u64,
    /// Compactions that failed (the log keeps every scan; the next one tries again).
    pub compaction_errors: u64,
    /// The last snapshot's size, bytes.
    pub snapshot_bytes: u64,
}

impl StateStore {
    /// Opens the state in `dir` and restores it into the fresh `state`: the newest usable
    /// snapshot, then returns the log's scans after it (the caller replays them).
    pub fn open(dir: &Path, compact_every_scans: u64, state: &mut AggregatorState) -> Result<(Self, Restored)> {
        std::fs::create_dir_all(dir).on_file(FileOp::Create, dir)?;
        let mut restored = Restored::default();
        let mut numbers = scan_log::numbered_files(dir, "snapshot-", ".bin")?;
        numbers.sort_unstable_by(|a, b| b.cmp(a));
        let mut from_segment = 0;
        for g in numbers {
            let path = snapshot_path(dir, g);
            refuse_other_format(&path)?;
            let used = std::fs::read(&path)
                .on_file(FileOp::Read, &path)
                .and_then(|bytes| Ok(decode_snapshot(&bytes)?))
                .and_then(|snapshot| {
                    let scans = snapshot.scans();
                    state.restore(snapshot)?;
                    Ok(scans)
                });
            match used {
                Ok(scans) => {
                    tracing::info!(path = %path.display(), scans, "restored the snapshot");
                    (restored.from_snapshot, from_segment) = (scans, g);
                    break;
                }
                Err(e) => {
                    let aside = path.with_extension("bin.quarantine");
                    tracing::error!(
                        path = %path.display(),
                        quarantine = %aside.display(),
                        error = %format!("{e:#}"),
                        "snapshot: cannot be used; moved aside, the one before it and more of the log are used"
                    );
                    std::fs::rename(&path, &aside).on_file(FileOp::Rename, &path)?;
                    restored.snapshots_quarantined += 1;
                }
            }
        }
        let (log, recovered) = ScanLog::open(dir, from_segment)?;
        restored.log = recovered;
        let store = Self {
            dir: dir.to_owned(),
            log,
            compact_every_scans: compact_every_scans.max(1),
            since_compaction: restored.log.scans.len() as u64,
            writer: None,
            compactions: 0,
            compaction_errors: 0,
            snapshot_bytes: 0,
        };
        Ok((store, restored))
    }

    /// Appends one merged scan to the log.
    pub fn append(&mut self, scan: &proto::RangeScan) -> Result<()> {
        self.log.append(scan)?;
        self.since_compaction += 1;
        Ok(())
    }

    /// Syncs the log if a sync is due; collects a finished compaction.
    pub fn sync_if_due(&mut self) -> Result<()> {
        self.collect(false);
        self.log.sync_if_due()
    }

    /// Syncs the log and waits for a compaction being written.
    pub fn sync(&mut self) -> Result<()> {
        self.collect(true);
        self.log.sync()
    }

    /// A compaction is due: enough scans since the last and none being written.
    pub fn compaction_due(&self) -> bool {
        self.since_compaction >= self.compact_every_scans && self.writer.is_none()
    }

    /// Starts the next segment and draws and writes the snapshot of `job` (the state after
    /// every scan appended so far) beside the merging; the segments and snapshots it makes
    /// redundant are removed once it is written.
    pub fn compact(&mut self, job: SnapshotJob) -> Result<()> {
        let (boundary, before) = self.log.rotate()?;
        self.since_compaction = 0;
        let dir = self.dir.clone();
        self.writer = Some(service_cores::background::spawn(move || {
            // The segment the snapshot covers, and the new one's name, on the disk first.
            before.sync_data().on_file(FileOp::Sync, &dir)?;
            crate::files::sync_dir(&dir).on_file(FileOp::Sync, &dir)?;
            let bytes = encode_snapshot(&job.finish())?;
            let path = snapshot_path(&dir, boundary);
            crate::files::write_durable(&path, &bytes, 0o644).on_file(FileOp::Write, &path)?;
            prune(&dir)?;
            Ok((boundary, bytes.len()))
        }));
        Ok(())
    }

    fn collect(&mut self, wait: bool) {
        let Some(writer) = self.writer.take_if(|w| wait || w.is_finished()) else {
            return;
        };
        match writer.join() {
            Ok(Ok((boundary, bytes))) => {
                self.compactions += 1;
                self.snapshot_bytes = bytes as u64;
                tracing::debug!(boundary, bytes, "compacted the scan log into a snapshot");
            }
            Ok(Err(e)) => {
                self.compaction_errors += 1;
                tracing::error!(error = %format!("{e:#}"), "snapshot: not written (the log keeps every scan; retried later)");
            }
            Err(_) => {
                self.compaction_errors += 1;
                tracing::error!("snapshot: the writing thread panicked (the log keeps every scan)");
            }
        }
    }
}

/// Keeps the newest [`SNAPSHOTS_KEPT`] snapshots and the segments after the oldest of them.
fn prune(dir: &Path) -> Result<()> {
    let mut numbers = scan_log::numbered_files(dir, "snapshot-", ".bin")?;
    numbers.sort_unstable_by(|a, b| b.cmp(a));
    let Some(&oldest_kept) = numbers.get(..SNAPSHOTS_KEPT.min(numbers.len())).and_then(<[u64]>::last) else {
        return Ok(());
    };
    for &g in numbers.iter().skip(SNAPSHOTS_KEPT) {
        let path = snapshot_path(dir, g);
        std::fs::remove_file(&path).on_file(FileOp::Remove, &path)?;
    }
    scan_log::remove_segments_below(dir, oldest_kept)?;
    crate::files::sync_dir(dir).on_file(FileOp::Sync, dir)
}

#[cfg(test)]
mod tests;
