//! Where a service reports: its status file (rewritten while it runs), its report (at exit)
//! and its ready mark (once connected, naming the endpoints it listens on).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Where a service writes its status (while running), its report (at exit) and its ready mark.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportDir {
    /// The directory.
    pub dir: PathBuf,
    /// The service instance name (file stem), e.g. `ranger-r1`.
    pub name: String,
}

impl ReportDir {
    /// `<dir>/<name>.status.json`: rewritten while the service runs.
    pub fn status_path(&self) -> PathBuf {
        self.dir.join(format!("{}.status.json", self.name))
    }

    /// `<dir>/<name>.report.json`: written once at a clean exit.
    pub fn report_path(&self) -> PathBuf {
        self.dir.join(format!("{}.report.json", self.name))
    }

    /// `<dir>/<name>.ready`: created when the service is connected and listening.
    pub fn ready_path(&self) -> PathBuf {
        self.dir.join(format!("{}.ready", self.name))
    }

    /// Marks the service ready, naming the zenoh endpoints it listens on (JSON [`Ready`]).
    pub fn mark_ready(&self, listen: &[String]) -> crate::error::Result<()> {
        use crate::error::OnFile as _;
        let path = self.ready_path();
        crate::files::write_json(
            &path,
            &Ready {
                listen: listen.to_vec(),
            },
        )
        .on_file(crate::error::FileOp::Write, &path)
    }

    /// Writes the status file.
    pub fn status<T: serde::Serialize>(&self, value: &T) {
        write_json_logged(&self.status_path(), value);
    }

    /// Writes the report file.
    pub fn report<T: serde::Serialize>(&self, value: &T) {
        write_json_logged(&self.report_path(), value);
    }
}

/// The content of a ready mark.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ready {
    /// zenoh endpoints the service listens on (empty for a service without zenoh).
    pub listen: Vec<String>,
}

/// Reads a ready mark written by [`ReportDir::mark_ready`].
pub fn read_ready(path: &Path) -> crate::error::Result<Ready> {
    crate::files::read_json(path)
}

fn write_json_logged<T: serde::Serialize>(path: &Path, value: &T) {
    if let Err(e) = crate::files::write_json(path, value) {
        tracing::error!(path = %path.display(), error = %e, "cannot write");
    }
}

/// Writes a service's status file every [`StatusTicker::PERIOD`] (the supervisor and the
/// progress bar read them).
#[derive(Debug)]
pub struct StatusTicker {
    last: Instant,
}

impl Default for StatusTicker {
    fn default() -> Self {
        Self { last: Instant::now() }
    }
}

impl StatusTicker {
    /// How often a status file is rewritten.
    pub const PERIOD: Duration = Duration::from_millis(200);

    /// Writes `value` as the status if the period has passed since the last write.
    pub fn tick<T: serde::Serialize>(&mut self, report: &ReportDir, value: &T) {
        if self.last.elapsed() >= Self::PERIOD {
            report.status(value);
            self.last = Instant::now();
        }
    }
}
