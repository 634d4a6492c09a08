//! `run/changes.csv`: every object `map/changes` named (`service_cores::change_objects`), one
//! line each time it is named or has grown since, appended as the aggregator publishes
//! (`crate::csv_log`). The report keeps only the largest objects (its status file is written
//! five times a second); this file keeps every one, on disk and not in memory, for the
//! evaluation and for anyone asking later what changed where and when. Read back, an object's
//! last line is the object.

use crate::csv_log::{CsvLog, read_rows};
use crate::error::Result;
use service_cores::change_objects::ChangedObject;
use std::collections::BTreeMap;
use std::path::Path;

/// The file's name in a run folder.
pub const CHANGES_CSV: &str = "changes.csv";

/// Its first line.
pub const CHANGES_CSV_HEADER: &str =
    "id,occupied,cells,min_col,min_row,max_col,max_row,first_stamp_ns,last_stamp_ns,first_frame_seq,last_frame_seq";

fn line(o: &ChangedObject) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{},{}\n",
        o.id,
        u8::from(o.occupied),
        o.cells,
        o.min_cell.0,
        o.min_cell.1,
        o.max_cell.0,
        o.max_cell.1,
        o.first_stamp_ns,
        o.last_stamp_ns,
        o.first_frame_seq,
        o.last_frame_seq
    )
}

fn parse(line: &str) -> Option<ChangedObject> {
    let f: Vec<&str> = line.trim().split(',').collect();
    let [
        id,
        occupied,
        cells,
        min_col,
        min_row,
        max_col,
        max_row,
        first_stamp,
        last_stamp,
        first_frame,
        last_frame,
    ] = f.as_slice()
    else {
        return None;
    };
    let u = |s: &str| s.parse::<u64>().ok();
    let i = |s: &str| s.parse::<i64>().ok();
    Some(ChangedObject {
        id: u(id)?,
        occupied: match *occupied {
            "1" => true,
            "0" => false,
            _ => return None,
        },
        cells: cells.parse().ok()?,
        min_cell: (i(min_col)?, i(min_row)?),
        max_cell: (i(max_col)?, i(max_row)?),
        first_stamp_ns: u(first_stamp)?,
        last_stamp_ns: u(last_stamp)?,
        first_frame_seq: u(first_frame)?,
        last_frame_seq: u(last_frame)?,
    })
}

/// The aggregator's appending writer of `changes.csv`.
#[derive(Debug)]
pub struct ChangeLog(CsvLog);

impl ChangeLog {
    /// Opens (or creates, with its header) `dir/changes.csv` for appending.
    pub fn open(dir: &Path) -> Result<Self> {
        Ok(Self(CsvLog::open(dir.join(CHANGES_CSV), CHANGES_CSV_HEADER)?))
    }

    /// Adds the objects named in one update.
    pub fn append(&mut self, named: &[ChangedObject]) -> Result<()> {
        named.iter().try_for_each(|o| self.0.append(&line(o)))
    }

    /// Writes everything buffered.
    pub fn flush(&mut self) -> Result<()> {
        self.0.flush()
    }
}

/// Every line of a changes file in its order (an object each time it was named or grew);
/// torn lines skipped and counted.
pub fn read_change_rows(path: &Path) -> Result<(Vec<ChangedObject>, usize)> {
    read_rows(path, &[CHANGES_CSV_HEADER], parse)
}

/// Every object of a changes file as last named, by id; torn lines skipped and counted. A
/// restarted aggregator numbers its objects from 0 again: its objects replace the killed
/// one's of the same number (the file is a record of what was said, not a database).
pub fn read_changes(path: &Path) -> Result<(Vec<ChangedObject>, usize)> {
    let (rows, skipped) = read_change_rows(path)?;
    let last: BTreeMap<u64, ChangedObject> = rows.into_iter().map(|o| (o.id, o)).collect();
    Ok((last.into_values().collect(), skipped))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write as _;

    fn object(id: u64, cells: u32) -> ChangedObject {
        ChangedObject {
            id,
            occupied: id & 1 == 0,
            cells,
            min_cell: (-3, 7),
            max_cell: (4, 9),
            first_stamp_ns: 1_000 + id,
            last_stamp_ns: 2_000 + id,
            first_frame_seq: 10 + id,
            last_frame_seq: 20 + id,
        }
    }

    #[test]
    fn every_object_comes_back_as_last_named_and_a_torn_line_is_skipped() {
        let dir = std::env::temp_dir().join(format!("change_log_{}_{}", std::process::id(), crate::now_ns()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut log = ChangeLog::open(&dir).unwrap();
        log.append(&[object(0, 4), object(1, 5)]).unwrap();
        log.append(&[object(0, 9)]).unwrap();
        log.flush().unwrap();
        drop(log);
        let path = dir.join(CHANGES_CSV);
        let mut file = std::fs::OpenOptions::new().append(true).open(&path).unwrap();
        file.write_all(b"2,1,4,0").unwrap();
        drop(file);
        let mut log = ChangeLog::open(&dir).unwrap();
        log.append(&[object(3, 6)]).unwrap();
        log.flush().unwrap();
        let (objects, skipped) = read_changes(&path).unwrap();
        assert_eq!(objects, vec![object(0, 9), object(1, 5), object(3, 6)]);
        assert_eq!(skipped, 1);
        std::fs::write(&path, "id,cells\n").unwrap();
        let e = read_changes(&path).unwrap_err().to_string();
        assert!(e.contains("changes.csv") && e.contains("header"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
