//! The aggregator's map files (`map_files`), written on a thread beside the merging; the
//! trajectory rows that settled since the last write go with each job (issue 29).

use super::Aggregator;
use crate::error::{Result, ServiceError};
use std::time::{Duration, Instant};

/// A map write hands the allocator's freed pages back to the kernel at most this often
/// (`service_cores::return_freed_memory`): a trim walks the whole heap under the allocator's
/// locks (tens of milliseconds on a loaded 2-core host at ~75 MiB of heap), and resident
/// memory grows by a few MiB an hour without it, not by the second.
pub(super) const TRIM_PERIOD: Duration = Duration::from_secs(60);

impl Aggregator {
    pub(super) fn write_maps(&mut self) -> Result<()> {
        self.wait_for_map_writer()?;
        let mut job = self.next_map_job();
        let written = job.write(&self.config.out_dir);
        self.spare_map_job = Some(job);
        written?;
        self.report.map_writes += 1;
        Ok(())
    }

    /// The next map files job: the spare one refreshed, with the trajectory rows that settled
    /// since the last (taken out of memory here: the job appends them to the files).
    fn next_map_job(&mut self) -> crate::map_files::MapFilesJob {
        let handed = self.merging.hand_off_settled_rows();
        self.report.trajectory_rows_handed_off += handed.iter().map(|(_, rows)| rows.len() as u64).sum::<u64>();
        let mut job = self.spare_map_job.take().unwrap_or_default();
        job.refresh(self.merging.state(), handed);
        job
    }

    /// The periodic map files, encoded and written on a thread of their own from a copy of the
    /// grids: a scan arriving meanwhile is merged at once instead of waiting tens of
    /// milliseconds for the PNGs (issue 14: the tail of published → merged). A write still
    /// running when the next is due is not doubled: that period is skipped. The thread runs at
    /// the back end's lower priority (`service_cores::background`): encoding the PNGs took a
    /// core for tens of milliseconds every period, and scans arriving then waited. After a
    /// write, once per [`TRIM_PERIOD`], the thread hands the allocator's free pages back.
    pub(super) fn write_maps_beside(&mut self) -> Result<()> {
        if self.map_writer.as_ref().is_some_and(|h| !h.is_finished()) {
            return Ok(());
        }
        self.wait_for_map_writer()?;
        let mut job = self.next_map_job();
        let dir = self.config.out_dir.clone();
        let trim = self.last_trim.elapsed() >= TRIM_PERIOD;
        if trim {
            self.last_trim = Instant::now();
        }
        self.map_writer = Some(service_cores::background::spawn(move || {
            let written = job.write(&dir);
            // Freed pages (map writes' encoders, snapshots' and scans' transient copies) go
            // back to the kernel: resident memory follows the live heap over a shift.
            if trim {
                service_cores::return_freed_memory();
            }
            (job, written)
        }));
        self.report.map_writes += 1;
        Ok(())
    }

    pub(super) fn wait_for_map_writer(&mut self) -> Result<()> {
        if let Some(handle) = self.map_writer.take() {
            let (job, written) = handle
                .join()
                .map_err(|_| ServiceError::Internal("the map writer thread panicked".into()))?;
            self.spare_map_job = Some(job);
            if let Err(e) = written {
                self.report.map_write_errors += 1;
                tracing::error!(error = %format!("{e:#}"), "map files: a write failed (the next period tries again)");
            }
        }
        Ok(())
    }
}
