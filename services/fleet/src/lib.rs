//! The omnirange fleet's services, what runs on a robot or a base station: each is a library
//! function `run(config, shutdown)` that the `omnirange` command line wraps in a subcommand
//! (the orchestration of a whole run on one host, `omnirange run`, is the `orchestration`
//! crate's). A service only moves messages between the
//! middleware (`transport`) and its middleware-free core (`service_cores`); every service but
//! the simulator driver runs from a fleet configuration (`config`) with no world.
//!
//! | service | input | output |
//! |---|---|---|
//! | [`sim`] (one per robot) | scenario | frames, laser sweeps (iceoryx2) |
//! | [`trainer_service`] | its frames + laser (iceoryx2) | histogram, calibration, laser scans (zenoh) |
//! | [`ranger_service`] | its frames (iceoryx2), histogram + calibration (zenoh) | omnicam scans (zenoh) |
//! | [`aggregator`] | every scan (zenoh), liveliness | map updates, map snapshots, map files |

pub mod aggregator;
mod aggregator_report;
pub mod change_log;
pub mod competence;
pub mod csv_log;
pub mod error;
pub mod feed;
pub mod files;
pub mod fuzz_files;
pub mod host;
pub mod map_feedback;
pub mod map_files;
pub mod merge_log;
pub mod observe;
pub mod outbox;
mod periodic_sync;
pub mod ranger_report;
pub mod ranger_service;
pub mod report_dir;
pub mod router;
pub mod scan_log;
pub mod security;
#[cfg(test)]
mod security_tests;
pub mod seq_window;
pub mod sim;
pub mod sim_barrier;
pub mod spec;
pub mod stages;
pub mod state_store;
pub mod trainer_service;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A stop request shared by a service's loops: set by SIGINT / SIGTERM or by the caller.
#[derive(Debug, Clone, Default)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    /// Not set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether a stop was requested.
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Requests a stop.
    pub fn trigger(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// A shutdown set by the first SIGINT or SIGTERM this process receives.
    pub fn on_signals() -> std::io::Result<Self> {
        let shutdown = Self::new();
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        let flag = shutdown.clone();
        std::thread::Builder::new().name("signals".into()).spawn(move || {
            runtime.block_on(async {
                use tokio::signal::unix::{SignalKind, signal};
                let (Ok(mut term), Ok(mut int)) = (signal(SignalKind::terminate()), signal(SignalKind::interrupt()))
                else {
                    tracing::error!("cannot install signal handlers");
                    return;
                };
                tokio::select! {
                    _ = term.recv() => tracing::info!("SIGTERM: stopping"),
                    _ = int.recv() => tracing::info!("SIGINT: stopping"),
                }
                flag.trigger();
            });
        })?;
        Ok(shutdown)
    }
}

pub use transport::now_ns;

pub use service_cores::process_rss_bytes;

/// CPU time this process has used so far (user + system, all threads), seconds; 0 where
/// `/proc/self/stat` cannot be read. Its tick is the kernel's USER_HZ, 100 on Linux.
pub fn process_cpu_s() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the command name (which may hold spaces, inside parentheses): utime and
    // stime are the 12th and 13th.
    let after = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
    let ticks: Vec<u64> = after
        .split_whitespace()
        .skip(11)
        .take(2)
        .filter_map(|f| f.parse().ok())
        .collect();
    ticks.iter().sum::<u64>() as f64 / 100.0
}

/// The kind of a robot's consumer service: `trainer` or `ranger`.
pub fn role_name(role: config::Role) -> &'static str {
    match role {
        config::Role::Trainer => "trainer",
        config::Role::Ranger => "ranger",
    }
}

/// The name of a robot's consumer service (`trainer-<id>` or `ranger-<id>`): its report files'
/// stem, its certificate's common name, a chaos target's service.
pub fn robot_service(role: config::Role, robot_id: &str) -> String {
    format!("{}-{robot_id}", role_name(role))
}

/// A robot's camera in a fleet configuration and its camera model id.
pub fn robot_camera(config: &config::Config, robot_id: &str) -> error::Result<(omnicam::Omnicam, String)> {
    let robot = config
        .robot(robot_id)
        .ok_or_else(|| error::ServiceError::Setup(format!("robot '{robot_id}' is not in the configuration")))?;
    let camera = config::camera_of(&robot.camera)
        .map_err(|e| error::ServiceError::Setup(format!("robot '{robot_id}' camera: {e}")))?;
    let id = config::camera_model_id(&camera);
    Ok((camera, id))
}

/// A tokio runtime for a zenoh service (zenoh needs the multi-thread flavour).
pub fn service_runtime() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
}

#[cfg(test)]
mod tests;
