//! The one host of every robot-side service: it owns the runtime, the ready mark, the status
//! and report files and the shutdown, so a service is its logic and its wiring only
//! (set up → handle events → drain → report).

use crate::Shutdown;
use crate::error::{Result, ServiceError};
use crate::report_dir::{ReportDir, StatusTicker};
use std::future::Future;

/// What a service's turn says about the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Turn {
    /// Go on: call [`Service::turn`] again.
    Continue,
    /// Drained after the shutdown (or done): call [`Service::stop`].
    Stop,
}

/// A robot-side service the [`host`] runs.
pub trait Service: Sized {
    /// What it is started with.
    type Config;
    /// Its report: the status file while it runs, the report file at the end.
    type Report: serde::Serialize;

    /// Sets up (the core, the declarations, the inputs, what a restart recovers); returns the
    /// service and the zenoh endpoints it listens on (named in its ready mark).
    fn start(config: Self::Config) -> impl Future<Output = Result<(Self, Vec<String>)>>;

    /// Handles what has arrived, waiting a little if nothing has; [`Turn::Stop`] once
    /// `shutdown` is set and what was delivered before it is drained (or its work is done).
    fn turn(&mut self, shutdown: &Shutdown) -> impl Future<Output = Result<Turn>>;

    /// The report so far.
    fn report(&self) -> &Self::Report;

    /// Finishes (flushes, closes its session) and returns the final report.
    fn stop(self) -> impl Future<Output = Result<Self::Report>>;
}

/// Runs `S` on its own runtime: start, its status and then its ready mark, turns until it
/// stops (the status file refreshed between turns), then its final status and report in
/// `files`.
pub fn host<S: Service>(config: S::Config, files: &ReportDir, shutdown: &Shutdown) -> Result<S::Report> {
    crate::service_runtime()
        .map_err(ServiceError::Runtime)?
        .block_on(async {
            let (mut service, listen) = S::start(config).await?;
            // The status first: an observer's `--foxglove HOST:0` names its bound port there.
            files.status(service.report());
            files.mark_ready(&listen)?;
            let mut status = StatusTicker::default();
            while service.turn(shutdown).await? == Turn::Continue {
                status.tick(files, service.report());
            }
            let report = service.stop().await?;
            files.status(&report);
            files.report(&report);
            Ok(report)
        })
}
