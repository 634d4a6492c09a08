//! `run/merges.csv`: one line per live scan the aggregator merged, with the timing of each
//! stage, for the summary's plots (latency per stage, scans merged over time, histogram
//! versions over time). Scans replayed from the scan log after a restart are not in it again.
//!
//! Appended by every aggregator instance (a restarted one goes on after the killed one's last
//! whole line); flushed once a second and at the end, so a kill loses at most the last
//! second of lines, never a merged scan (those are in the scan log). A torn last line is
//! skipped when read.

use crate::csv_log::{CsvLog, read_rows};
use crate::error::Result;
use std::path::Path;

/// The file's name in a run folder.
pub const MERGES_CSV: &str = "merges.csv";

/// Its first line.
pub const MERGES_CSV_HEADER: &str =
    "robot_id,frame_seq,stamp_ns,merged_ns,histogram_version,received_ns,published_ns,merge_cost_ns,arrived_ns";

/// The header before `arrived_ns` was added (such files still read; their `arrived_ns` is 0).
const MERGES_CSV_HEADER_8: &str =
    "robot_id,frame_seq,stamp_ns,merged_ns,histogram_version,received_ns,published_ns,merge_cost_ns";

/// One merged scan. Times are nanoseconds since the UNIX epoch: `stamp_ns` and the robot's
/// stages on the robot's clock, `merged_ns` on the aggregator's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MergeRow {
    /// Robot id (from the key).
    pub robot_id: String,
    /// The frame the scan came from.
    pub frame_seq: u64,
    /// The frame's capture stamp.
    pub stamp_ns: u64,
    /// When the aggregator had merged it.
    pub merged_ns: u64,
    /// The colour model version the scan was made with.
    pub histogram_version: u64,
    /// The robot took the frame out of shared memory (our timing attachment; 0 without one).
    pub received_ns: u64,
    /// The robot put the scan (0 without a timing attachment).
    pub published_ns: u64,
    /// The aggregator's localise + merge time.
    pub merge_cost_ns: u64,
    /// When the aggregator had decoded it off zenoh (its clock; 0 in older files): from
    /// `published_ns` to here is zenoh and the aggregator's receive loop, from here to
    /// `merged_ns` its wait for a merging thread and the merge.
    pub arrived_ns: u64,
}

impl MergeRow {
    fn line(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{}\n",
            self.robot_id,
            self.frame_seq,
            self.stamp_ns,
            self.merged_ns,
            self.histogram_version,
            self.received_ns,
            self.published_ns,
            self.merge_cost_ns,
            self.arrived_ns
        )
    }

    pub(crate) fn parse(line: &str) -> Option<Self> {
        let mut fields = line.split(',');
        let robot_id = fields.next()?.to_owned();
        let mut number = || fields.next()?.trim().parse::<u64>().ok();
        let row = Self {
            robot_id,
            frame_seq: number()?,
            stamp_ns: number()?,
            merged_ns: number()?,
            histogram_version: number()?,
            received_ns: number()?,
            published_ns: number()?,
            merge_cost_ns: number()?,
            arrived_ns: 0,
        };
        let row = match fields.next() {
            Some(arrived) => Self {
                arrived_ns: arrived.trim().parse().ok()?,
                ..row
            },
            None => row,
        };
        (fields.next().is_none() && !row.robot_id.is_empty()).then_some(row)
    }
}

/// The aggregator's appending writer of `merges.csv`.
#[derive(Debug)]
pub struct MergeLog(CsvLog);

impl MergeLog {
    /// Opens (or creates, with its header) `dir/merges.csv` for appending.
    pub fn open(dir: &Path) -> Result<Self> {
        Ok(Self(CsvLog::open(dir.join(MERGES_CSV), MERGES_CSV_HEADER)?))
    }

    /// Adds a row; flushes if a second has passed since the last flush.
    pub fn append(&mut self, row: &MergeRow) -> Result<()> {
        self.0.append(&row.line())
    }

    /// Writes everything buffered.
    pub fn flush(&mut self) -> Result<()> {
        self.0.flush()
    }
}

/// The rows of a merges file. Blank and torn lines (a killed aggregator's last) are skipped
/// and counted in the second value; a file whose header is not [`MERGES_CSV_HEADER`] is an
/// error naming it.
pub fn read_merges(path: &Path) -> Result<(Vec<MergeRow>, usize)> {
    read_rows(path, &[MERGES_CSV_HEADER, MERGES_CSV_HEADER_8], MergeRow::parse)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs::OpenOptions;
    use std::io::Write as _;

    fn row(seq: u64) -> MergeRow {
        MergeRow {
            robot_id: "r1".into(),
            frame_seq: seq,
            stamp_ns: 1_000 + seq,
            merged_ns: 2_000 + seq,
            histogram_version: 3,
            received_ns: 1_500,
            published_ns: 1_600,
            merge_cost_ns: 77,
            arrived_ns: 1_700 + seq,
        }
    }

    #[test]
    fn rows_come_back_across_a_restart_and_a_torn_line_is_skipped() {
        let dir = std::env::temp_dir().join(format!("merge_log_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut log = MergeLog::open(&dir).unwrap();
        log.append(&row(1)).unwrap();
        log.append(&row(2)).unwrap();
        log.flush().unwrap();
        drop(log);
        // A kill in the middle of a line.
        let path = dir.join(MERGES_CSV);
        let mut file = OpenOptions::new().append(true).open(&path).unwrap();
        file.write_all(b"r1,3,10").unwrap();
        drop(file);
        let mut log = MergeLog::open(&dir).unwrap();
        log.append(&row(4)).unwrap();
        log.flush().unwrap();
        let (rows, skipped) = read_merges(&path).unwrap();
        assert_eq!(rows, vec![row(1), row(2), row(4)]);
        assert_eq!(skipped, 1);
        // A file from before `arrived_ns`: its rows read, with 0 there.
        let old = format!("{MERGES_CSV_HEADER_8}\nr1,5,1005,2005,3,1500,1600,77\n");
        std::fs::write(&path, old).unwrap();
        let old_row = MergeRow {
            arrived_ns: 0,
            ..row(5)
        };
        assert_eq!(read_merges(&path).unwrap(), (vec![old_row], 0));
        std::fs::write(&path, "robot,seq\n").unwrap();
        let e = read_merges(&path).unwrap_err().to_string();
        assert!(e.contains("merges.csv") && e.contains("header"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
