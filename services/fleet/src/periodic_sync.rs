//! `fdatasync` of an append-only file at most once per [`SYNC_PERIOD`] (the aggregator's scan
//! log and the robots' outboxes), on a thread of its own.
//!
//! Why a thread (issue 14): on this machine one `fdatasync` of a second's records took 1 ms at
//! the median, 8 ms at p90 and up to 39 ms. Run in the aggregator's loop, it held back every scan
//! that arrived meanwhile — once a second, for 40 scans a second. Now the writer only asks; the
//! sync thread syncs its own handle of the same open file (`File::try_clone`).
//!
//! Durability is unchanged in kind: each record is still one `write`, so a killed service loses
//! nothing the kernel has; a power cut loses at most the last period plus one sync. A failed
//! background sync is not dropped: the next call returns it, naming the file. [`PeriodicSync::sync`]
//! (at shutdown) syncs on the caller's thread and waits.

use crate::error::{FileOp, OnFile, Result};
use std::fs::File;
use std::path::Path;
use std::sync::mpsc::{SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

/// How often the log is synced to the disk.
pub const SYNC_PERIOD: Duration = Duration::from_secs(1);

/// The sync thread of one file: asked through a channel of one, its last error kept.
#[derive(Debug)]
struct Worker {
    ask: SyncSender<()>,
    failed: Arc<Mutex<Option<std::io::Error>>>,
}

impl Worker {
    /// `None` if the file cannot be cloned or the thread not started (the caller then syncs
    /// inline, as before).
    fn start(file: &File) -> Option<Self> {
        let handle = file.try_clone().ok()?;
        let (ask, asked) = sync_channel::<()>(1);
        let failed = Arc::new(Mutex::new(None));
        let report = Arc::clone(&failed);
        std::thread::Builder::new()
            .name("fdatasync".into())
            .spawn(move || {
                // Ends when the owner drops its sender (shutdown, or a compacted file).
                while asked.recv().is_ok() {
                    if let Err(e) = handle.sync_data() {
                        *report.lock().unwrap_or_else(PoisonError::into_inner) = Some(e);
                    }
                }
            })
            .ok()?;
        Some(Self { ask, failed })
    }

    fn take_failure(&self) -> Option<std::io::Error> {
        self.failed.lock().unwrap_or_else(PoisonError::into_inner).take()
    }
}

/// Syncs an append-only file at most once per period, beside the writer.
#[derive(Debug)]
pub(crate) struct PeriodicSync {
    period: Duration,
    last: Instant,
    pending: bool,
    worker: Option<Worker>,
}

impl PeriodicSync {
    pub(crate) fn new() -> Self {
        Self::every(SYNC_PERIOD)
    }

    pub(crate) fn every(period: Duration) -> Self {
        Self {
            period,
            last: Instant::now(),
            pending: false,
            worker: None,
        }
    }

    /// Something was written since the last sync.
    pub(crate) fn wrote(&mut self) {
        self.pending = true;
    }

    /// Asks for a sync of `file` if the period has passed and something was written; returns
    /// at once. An error: a sync asked for earlier failed. The thread syncs its own handle of
    /// the file this was first given: a file that replaces it needs a new `PeriodicSync` (as
    /// the outbox's rewrite makes).
    pub(crate) fn sync_if_due(&mut self, file: &File, path: &Path) -> Result<()> {
        if let Some(failure) = self.worker.as_ref().and_then(Worker::take_failure) {
            return Err(failure).on_file(FileOp::Sync, path);
        }
        if !self.pending || self.last.elapsed() < self.period {
            return Ok(());
        }
        if self.worker.is_none() {
            self.worker = Worker::start(file);
        }
        let Some(worker) = &self.worker else {
            return self.sync(file, path);
        };
        match worker.ask.try_send(()) {
            // Full: a sync is queued that has not started yet; it covers these writes too.
            Ok(()) | Err(TrySendError::Full(())) => {}
            Err(TrySendError::Disconnected(())) => {
                self.worker = None;
                return self.sync(file, path);
            }
        }
        self.last = Instant::now();
        self.pending = false;
        Ok(())
    }

    /// Syncs `file` now, on this thread (and returns a background failure not yet said).
    pub(crate) fn sync(&mut self, file: &File, path: &Path) -> Result<()> {
        file.sync_data().on_file(FileOp::Sync, path)?;
        if let Some(failure) = self.worker.as_ref().and_then(Worker::take_failure) {
            return Err(failure).on_file(FileOp::Sync, path);
        }
        self.last = Instant::now();
        self.pending = false;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn a_sync_asked_for_returns_at_once_and_syncs_the_file_on_the_thread() {
        let path = std::env::temp_dir().join(format!("omr-psync-{}-{}", std::process::id(), crate::now_ns()));
        let mut file = File::create(&path).unwrap();
        let mut syncing = PeriodicSync::every(Duration::ZERO);
        file.write_all(b"record").unwrap();
        syncing.wrote();
        syncing.sync_if_due(&file, &path).unwrap();
        assert!(!syncing.pending, "asked: nothing is pending any more");
        assert!(syncing.worker.is_some(), "the sync went to the thread");
        // Nothing written since: no second ask, and the thread reports no failure.
        syncing.sync_if_due(&file, &path).unwrap();
        syncing.sync(&file, &path).unwrap();
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_failed_background_sync_is_returned_by_the_next_call_naming_the_file() {
        // fdatasync of /dev/null fails (EINVAL): a sync that cannot work, on the thread.
        let path = Path::new("/dev/null");
        let file = std::fs::OpenOptions::new().write(true).open(path).unwrap();
        let mut syncing = PeriodicSync::every(Duration::ZERO);
        syncing.wrote();
        syncing.sync_if_due(&file, path).expect("the ask itself succeeds");
        let deadline = Instant::now() + Duration::from_secs(10);
        let error = loop {
            syncing.wrote();
            if let Err(e) = syncing.sync_if_due(&file, path) {
                break e;
            }
            assert!(Instant::now() < deadline, "the thread never reported its failed sync");
            std::thread::sleep(Duration::from_millis(5));
        };
        assert!(format!("{error:#}").contains("/dev/null"), "{error:#}");
        let inline = syncing.sync(&file, path).expect_err("a sync on this thread fails too");
        assert!(format!("{inline:#}").contains("syncing /dev/null"), "{inline:#}");
    }
}
