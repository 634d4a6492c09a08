//! `omnirange router`: a zenoh router for a fleet across hosts (instead of `zenohd`), with the
//! services' own zenoh setup (TLS, access control) and shutdown.

use crate::Shutdown;
use std::time::Duration;
use transport::{TransportError, ZenohSetup};

/// Opens the router's session and holds it until `stop` is set.
pub fn run(setup: &ZenohSetup, stop: &Shutdown) -> Result<(), RouterError> {
    crate::service_runtime().map_err(RouterError::Runtime)?.block_on(async {
        let session = setup.open().await?;
        tracing::info!(zid = %session.id(), "zenoh router running");
        while !stop.is_set() {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        Ok(session.close().await?)
    })
}

/// Why the router stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RouterError {
    /// The async runtime could not start.
    #[error("starting the router's runtime: {0}")]
    Runtime(#[source] std::io::Error),
    /// zenoh refused (open, close).
    #[error(transparent)]
    Transport(#[from] TransportError),
}
