//! How a service joins zenoh and where it reports: the options every fleet service shares.

use std::path::{Path, PathBuf};
use transport::{TransportError, ZenohConfig};
use zenoh::Session;

/// How to open the zenoh session.
#[derive(Debug, Clone, PartialEq)]
pub enum ZenohSetup {
    /// Explicit mode and endpoints (multicast scouting off).
    Endpoints(ZenohConfig),
    /// A zenoh JSON5 configuration file.
    File(PathBuf),
}

impl ZenohSetup {
    /// Opens the session.
    pub async fn open(&self) -> Result<Session, TransportError> {
        Ok(self.open_listening().await?.0)
    }

    /// Opens the session; also returns the endpoints it listens on (a `tcp/<ip>:0` endpoint
    /// resolved to the port it got; none are known for a configuration file).
    pub async fn open_listening(&self) -> Result<(Session, Vec<String>), TransportError> {
        match self {
            ZenohSetup::Endpoints(c) => transport::open_session_listening(c).await,
            ZenohSetup::File(path) => Ok((transport::open_session_from_file(path).await?, Vec::new())),
        }
    }
}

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
    pub fn mark_ready(&self, listen: &[String]) -> std::io::Result<()> {
        crate::status::write_json(
            &self.ready_path(),
            &Ready {
                listen: listen.to_vec(),
            },
        )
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
pub fn read_ready(path: &Path) -> anyhow::Result<Ready> {
    crate::status::read_json(path).map_err(|e| anyhow::anyhow!("ready mark {}: {e}", path.display()))
}

fn write_json_logged<T: serde::Serialize>(path: &Path, value: &T) {
    if let Err(e) = crate::status::write_json(path, value) {
        tracing::error!(path = %path.display(), error = %e, "cannot write");
    }
}

/// The iceoryx2 node of a service: a per-host (or per-run) file prefix, optionally on top of an
/// iceoryx2 configuration file.
pub fn frame_bus(prefix: &str, config_file: Option<&Path>) -> Result<transport::FrameBus, TransportError> {
    match config_file {
        Some(path) => transport::FrameBus::from_config_file(path, prefix),
        None => transport::FrameBus::new(prefix),
    }
}

/// Declares this service's liveliness token `omnirange/<fleet>/alive/<id>` (it disappears when
/// the token is dropped or the process dies).
pub async fn declare_alive(
    session: &Session,
    fleet: &str,
    id: &str,
) -> anyhow::Result<zenoh::liveliness::LivelinessToken> {
    session
        .liveliness()
        .declare_token(proto::keys::alive(fleet, id))
        .await
        .map_err(|e| anyhow::anyhow!("liveliness token {}: {e}", proto::keys::alive(fleet, id)))
}
