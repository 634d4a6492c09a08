//! The robot's services' errors: what was being done, to what, and why, with the cause kept as
//! the error's source (never flattened into a string). Only the binary turns them into
//! `anyhow` reports.

use std::fmt;
use std::path::{Path, PathBuf};

/// What was being done to a file or directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileOp {
    /// Creating a file or directory.
    Create,
    /// Opening a file.
    Open,
    /// Reading a file, or listing a directory.
    Read,
    /// Writing a file.
    Write,
    /// Appending to a file.
    Append,
    /// Syncing a file or directory to disk.
    Sync,
    /// Renaming (moving aside) a file.
    Rename,
    /// Removing a file.
    Remove,
    /// Cutting a file short.
    Truncate,
}

impl fmt::Display for FileOp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FileOp::Create => "creating",
            FileOp::Open => "opening",
            FileOp::Read => "reading",
            FileOp::Write => "writing",
            FileOp::Append => "appending to",
            FileOp::Sync => "syncing",
            FileOp::Rename => "renaming",
            FileOp::Remove => "removing",
            FileOp::Truncate => "truncating",
        })
    }
}

/// An error of a robot's service.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The middleware (zenoh or iceoryx2).
    #[error(transparent)]
    Transport(#[from] transport::TransportError),
    /// A simulated frame could not be rendered into shared memory and sent.
    #[error("robot '{robot}' frame {frame}: {source}")]
    Frame {
        /// The robot.
        robot: String,
        /// The frame.
        frame: u64,
        /// Why.
        #[source]
        source: transport::TransportError,
    },
    /// The async runtime did not start.
    #[error("starting the async runtime: {0}")]
    Runtime(#[source] std::io::Error),
    /// The ranger's core refused its setup or a frame.
    #[error(transparent)]
    Ranger(#[from] service_cores::RangerError),
    /// The trainer's core refused its setup or a state.
    #[error(transparent)]
    Trainer(#[from] service_cores::TrainerError),
    /// A camera's range calibration could not be made.
    #[error(transparent)]
    Calibration(#[from] rangefinder::calibration::CalibrationError),
    /// The aggregator's merging thread panicked.
    #[error(transparent)]
    Merging(#[from] service_cores::merge_pipeline::MergingThreadPanicked),
    /// The recording or the live view (foxglove's MCAP writer and WebSocket server).
    #[error("{what}: {source}")]
    Foxglove {
        /// What was being done.
        what: String,
        /// foxglove's error.
        #[source]
        source: foxglove::FoxgloveError,
    },
    /// A file or directory operation failed.
    #[error("{op} {}: {source}", path.display())]
    File {
        /// What was being done.
        op: FileOp,
        /// To what.
        path: PathBuf,
        /// The OS's error.
        #[source]
        source: std::io::Error,
    },
    /// A file (or a recording) holds what this build cannot take.
    #[error("{}: {problem}", path.display())]
    Content {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// A message that fails its checks on the way out (`proto::encode`).
    #[error("encoding a message: {0}")]
    Message(#[from] proto::EncodeError),
    /// A snapshot file that does not read (`crate::state_store`).
    #[error(transparent)]
    SnapshotFile(#[from] SnapshotFileError),
    /// A snapshot that reads but cannot be restored.
    #[error("restoring a snapshot: {0}")]
    Restore(#[from] service_cores::aggregator::snapshot::SnapshotError),
    /// Encoding or decoding something the service keeps or sends.
    #[error("{what}: {source}")]
    Codec {
        /// What was being encoded or decoded.
        what: String,
        /// The codec's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The service's configuration does not fit what it is asked to do.
    #[error("{0}")]
    Setup(String),
    /// A peer the service depends on did not answer in time.
    #[error("{0}")]
    Peer(String),
    /// Something the service relies on internally broke (a worker thread panicked, work left
    /// over after a drain).
    #[error("{0}")]
    Internal(String),
}

/// Why a snapshot file's bytes (`crate::state_store`) are not a snapshot this build reads (or why one cannot be written).
#[derive(Debug, thiserror::Error)]
pub enum SnapshotFileError {
    /// Shorter than the header.
    #[error("{len} bytes: shorter than the {header}-byte header")]
    Short {
        /// The file's bytes.
        len: usize,
        /// The header's.
        header: usize,
    },
    /// The magic is not a snapshot's.
    #[error("not a snapshot (magic {0:?})")]
    Magic([u8; 4]),
    /// Another build's format.
    #[error("snapshot format {found}, this build reads {reads}")]
    Format {
        /// The file's format.
        found: u32,
        /// This build's.
        reads: u32,
    },
    /// The header's length disagrees with the file's.
    #[error("the header says {said} body bytes, the file has {has}")]
    Length {
        /// Body bytes the header says.
        said: u64,
        /// Body bytes the file has.
        has: usize,
    },
    /// The body's checksum is not the header's.
    #[error("checksum mismatch")]
    Checksum,
    /// The body does not decode.
    #[error("decoding the body: {0}")]
    Decode(#[source] bincode::error::DecodeError),
    /// Bytes follow the decoded body.
    #[error("{0} bytes after the body")]
    Trailing(usize),
    /// The snapshot does not encode.
    #[error("encoding a snapshot: {0}")]
    Encode(#[source] bincode::error::EncodeError),
}

/// A service's result.
pub type Result<T, E = ServiceError> = std::result::Result<T, E>;

impl ServiceError {
    /// A codec error about `what`.
    pub fn codec(what: impl Into<String>, source: impl std::error::Error + Send + Sync + 'static) -> Self {
        ServiceError::Codec {
            what: what.into(),
            source: Box::new(source),
        }
    }

    /// A file whose content is wrong.
    pub fn content(path: &Path, problem: impl Into<String>) -> Self {
        ServiceError::Content {
            path: path.to_path_buf(),
            problem: problem.into(),
        }
    }
}

/// Names the file an I/O result was about.
pub trait OnFile<T> {
    /// The error as a [`ServiceError::File`] doing `op` to `path`.
    fn on_file(self, op: FileOp, path: &Path) -> Result<T>;
}

impl<T> OnFile<T> for std::io::Result<T> {
    fn on_file(self, op: FileOp, path: &Path) -> Result<T> {
        self.map_err(|source| ServiceError::File {
            op,
            path: path.to_path_buf(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn a_file_error_names_the_operation_and_the_path_and_keeps_the_os_error_as_its_source() {
        let missing = Path::new("/nonexistent/omnirange/state");
        let e = std::fs::read(missing).on_file(FileOp::Read, missing).unwrap_err();
        assert!(
            e.to_string().starts_with("reading /nonexistent/omnirange/state: "),
            "{e}"
        );
        let source = e.source().expect("source");
        let io = source.downcast_ref::<std::io::Error>().expect("an io::Error");
        assert_eq!(io.kind(), std::io::ErrorKind::NotFound);
    }
}
