//! An append-only CSV file a service writes as it goes (`merges.csv`, `changes.csv`): opened
//! with its header when new; a restarted instance goes on after a fresh line break (a killed
//! one may have left half a line); flushed once a second and at the end. Read back whole, a
//! torn or blank line skipped and counted; a file whose header is none of the known ones is
//! an error naming it.

use crate::error::{FileOp, OnFile, Result, ServiceError};
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const FLUSH_PERIOD: Duration = Duration::from_secs(1);

/// The appending writer.
#[derive(Debug)]
pub struct CsvLog {
    path: PathBuf,
    out: BufWriter<File>,
    last_flush: Instant,
}

impl CsvLog {
    /// Opens (or creates, with `header`) `path` for appending.
    pub fn open(path: PathBuf, header: &str) -> Result<Self> {
        let mut file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .on_file(FileOp::Open, &path)?;
        let length = file.metadata().on_file(FileOp::Read, &path)?.len();
        if length == 0 {
            writeln!(file, "{header}").on_file(FileOp::Write, &path)?;
        } else {
            // A killed instance may have left half a line: start on a fresh one.
            file.write_all(b"\n").on_file(FileOp::Write, &path)?;
        }
        Ok(Self {
            path,
            out: BufWriter::new(file),
            last_flush: Instant::now(),
        })
    }

    /// Adds a line (ending in a line break); flushes if a second has passed since the last.
    pub fn append(&mut self, line: &str) -> Result<()> {
        self.out.write_all(line.as_bytes()).on_file(FileOp::Write, &self.path)?;
        if self.last_flush.elapsed() >= FLUSH_PERIOD {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes everything buffered.
    pub fn flush(&mut self) -> Result<()> {
        self.last_flush = Instant::now();
        self.out.flush().on_file(FileOp::Write, &self.path)
    }
}

/// The rows of `path` whose first line is one of `headers`, each parsed by `parse`; blank and
/// torn lines are skipped and counted in the second value.
pub fn read_rows<T>(path: &Path, headers: &[&str], parse: impl Fn(&str) -> Option<T>) -> Result<(Vec<T>, usize)> {
    let text = std::fs::read_to_string(path).on_file(FileOp::Read, path)?;
    let mut lines = text.lines();
    if !lines.next().map(str::trim).is_some_and(|h| headers.contains(&h)) {
        let expected = headers.first().copied().unwrap_or_default();
        return Err(ServiceError::content(
            path,
            format!("line 1 is not the header `{expected}`"),
        ));
    }
    let (mut rows, mut skipped) = (Vec::new(), 0);
    for line in lines.filter(|l| !l.trim().is_empty()) {
        match parse(line) {
            Some(row) => rows.push(row),
            None => skipped += 1,
        }
    }
    Ok((rows, skipped))
}
