//! The orchestration's errors: a run's options that do not fit, the services it supervises,
//! the certificates it makes, the recordings it replays; the robots' services' own errors
//! ([`fleet::error::ServiceError`], files among them) kept as they are.

/// An error of the orchestration of a run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A service's own error, or a file of the run (its operation and path named).
    #[error(transparent)]
    Service(#[from] fleet::error::ServiceError),
    /// The middleware (the replay's own session).
    #[error(transparent)]
    Transport(#[from] transport::TransportError),
    /// A scenario or fleet configuration that does not load.
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    /// A spec that does not turn into a command line.
    #[error(transparent)]
    Spec(#[from] fleet::spec::SpecError),
    /// A command-line option or scenario setting the run cannot take.
    #[error("{0}")]
    Usage(String),
    /// A certificate or key that could not be made or read.
    #[error("{what}: {source}")]
    Certificate {
        /// Which, and what was being done.
        what: String,
        /// rcgen's error.
        #[source]
        source: rcgen::Error,
    },
    /// A supervised service that failed to start, exited, or did not stop.
    #[error("{0}")]
    Supervision(String),
    /// Starting, signalling or reaping a service's process failed.
    #[error("{what}: {source}")]
    Process {
        /// What was being done, to which service.
        what: String,
        /// The OS's error.
        #[source]
        source: std::io::Error,
    },
    /// A stop asked for (Ctrl-C) while the run was still starting.
    #[error("{0}")]
    Interrupted(&'static str),
    /// A recording that does not replay.
    #[error("{0}")]
    Replay(String),
}

/// An orchestration result.
pub type Result<T, E = RunError> = std::result::Result<T, E>;

/// Names the certificate work an rcgen result was about.
pub(crate) trait OnCertificate<T> {
    /// The error as a [`RunError::Certificate`] about `what`.
    fn on_certificate(self, what: impl FnOnce() -> String) -> Result<T>;
}

impl<T> OnCertificate<T> for std::result::Result<T, rcgen::Error> {
    fn on_certificate(self, what: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|source| RunError::Certificate { what: what(), source })
    }
}

/// A [`RunError::Usage`] from a format string.
macro_rules! usage {
    ($($arg:tt)*) => {
        $crate::error::RunError::Usage(format!($($arg)*))
    };
}
pub(crate) use usage;
