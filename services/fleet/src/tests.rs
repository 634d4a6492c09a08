//! The services in one process, each on its own threads with its own zenoh session and
//! iceoryx2 node (real middleware: loopback endpoints, multicast off, a per-test iceoryx2
//! prefix), so that tests can watch what crosses the wire.

use crate::Shutdown;
use crate::aggregator::{AggregatorConfig, AggregatorReport};
use crate::ranger_service::{CalibrationSource, RangerConfig, RangerReport};
use crate::report_dir::ReportDir;
use crate::sim::SimConfig;
use crate::trainer_service::{TrainerConfig, TrainerReport};
use proto::{CameraCalibration, HistogramUpdate, RangeScan, keys};
use std::path::PathBuf;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use transport::{DecodeStats, ZenohConfig, ZenohSetup, decode_sample};
use world::Scenario;

const SMALL_FLEET: &str = include_str!("../../../tests/data/small_fleet.toml");

fn scenario() -> Scenario {
    world::parse_scenario(SMALL_FLEET, "small_fleet.toml").expect("scenario")
}

/// One test's endpoints, prefix and report folder.
struct Harness {
    dir: PathBuf,
    prefix: String,
    endpoints: Vec<String>,
    shutdown: Shutdown,
}

/// A passing test's folder is removed (a failing one's is kept for a look).
impl Drop for Harness {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

impl Harness {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!(
            "omnirange-fleet-{name}-{}-{}",
            std::process::id(),
            crate::now_ns()
        ));
        std::fs::create_dir_all(&dir).expect("dir");
        Self {
            dir,
            prefix: format!("omt{}_{}_", std::process::id(), crate::now_ns() % 1_000_000),
            endpoints: Vec::new(),
            shutdown: Shutdown::new(),
        }
    }

    /// A new peer: listens on a port of its own choosing and connects to every service ready
    /// so far (their ready marks name their endpoints).
    fn zenoh(&self) -> ZenohSetup {
        ZenohSetup::Endpoints(ZenohConfig {
            mode: "peer".into(),
            listen: vec!["tcp/127.0.0.1:0".into()],
            connect: self.endpoints.clone(),
            security: None,
        })
    }

    /// A test's own peer (observer, tester): every service started afterwards connects to it.
    fn open_peer(&mut self, rt: &tokio::runtime::Runtime) -> transport::Session {
        let (session, listen) = rt.block_on(self.zenoh().open_listening()).expect("test peer session");
        self.endpoints.extend(listen);
        session
    }

    fn report(&self, name: &str) -> ReportDir {
        ReportDir {
            dir: self.dir.clone(),
            name: name.to_owned(),
        }
    }

    fn wait_ready(&mut self, name: &str) {
        let start = Instant::now();
        let path = self.report(name).ready_path();
        while !path.exists() {
            assert!(start.elapsed() < Duration::from_secs(60), "{name} not ready");
            std::thread::sleep(Duration::from_millis(10));
        }
        let ready = crate::report_dir::read_ready(&path).expect("ready mark");
        assert!(!ready.listen.is_empty(), "{name} names no endpoint");
        self.endpoints.extend(ready.listen);
    }

    fn sim(&self, robot: &str, shutdown: &Shutdown) -> JoinHandle<crate::sim::SimReport> {
        self.sim_with(robot, shutdown, None)
    }

    /// A driver that starts once `gate` exists.
    fn sim_gated(&self, robot: &str, shutdown: &Shutdown, gate: &std::path::Path) -> JoinHandle<crate::sim::SimReport> {
        self.sim_with(robot, shutdown, Some(gate.to_path_buf()))
    }

    fn sim_with(
        &self,
        robot: &str,
        shutdown: &Shutdown,
        start_gate: Option<PathBuf>,
    ) -> JoinHandle<crate::sim::SimReport> {
        let config = SimConfig {
            scenario: scenario(),
            robot_id: robot.into(),
            iox_prefix: self.prefix.clone(),
            iox_config: None,
            report: self.report(&format!("sim-{robot}")),
            consumer_timeout: Duration::from_secs(60),
            start_gate,
            first_frame: 0,
        };
        let shutdown = shutdown.clone();
        std::thread::spawn(move || crate::sim::run(config, &shutdown).expect("sim driver"))
    }

    fn trainer(&mut self, robot: &str) -> JoinHandle<TrainerReport> {
        let config = TrainerConfig {
            config: scenario().config(),
            robot_id: robot.into(),
            iox_prefix: self.prefix.clone(),
            iox_config: None,
            zenoh: self.zenoh(),
            report: self.report(&format!("trainer-{robot}")),
            state_dir: self.dir.join("state"),
        };
        let shutdown = self.shutdown.clone();
        let handle = std::thread::spawn(move || crate::trainer_service::run(config, &shutdown).expect("trainer"));
        self.wait_ready(&format!("trainer-{robot}"));
        handle
    }

    fn ranger(&mut self, robot: &str, calibration: CalibrationSource) -> JoinHandle<RangerReport> {
        self.ranger_with(robot, calibration, |_| {})
    }

    /// [`Harness::ranger`] with its configuration edited first.
    fn ranger_with(
        &mut self,
        robot: &str,
        calibration: CalibrationSource,
        edit: impl FnOnce(&mut config::RangefinderConfig),
    ) -> JoinHandle<RangerReport> {
        let mut config = scenario().config();
        edit(&mut config.rangefinder);
        let config = RangerConfig {
            config,
            robot_id: robot.into(),
            calibration,
            iox_prefix: self.prefix.clone(),
            iox_config: None,
            zenoh: self.zenoh(),
            report: self.report(&format!("ranger-{robot}")),
            state_dir: self.dir.join("state"),
        };
        let shutdown = self.shutdown.clone();
        let handle = std::thread::spawn(move || crate::ranger_service::run(config, &shutdown).expect("ranger"));
        self.wait_ready(&format!("ranger-{robot}"));
        handle
    }

    fn aggregator(&mut self) -> JoinHandle<AggregatorReport> {
        let config = AggregatorConfig {
            config: scenario().config(),
            zenoh: self.zenoh(),
            report: self.report("aggregator"),
            out_dir: self.dir.join("maps"),
            drain_quiet: Duration::from_millis(300),
        };
        let shutdown = self.shutdown.clone();
        let handle = std::thread::spawn(move || crate::aggregator::run(config, &shutdown).expect("aggregator"));
        self.wait_ready("aggregator");
        handle
    }

    fn status<T: serde::de::DeserializeOwned + Default>(&self, name: &str) -> T {
        crate::files::read_json(&self.report(name).status_path()).unwrap_or_default()
    }

    /// Polls `name`'s status until `done` holds (or fails after `timeout`).
    fn wait_status<T: serde::de::DeserializeOwned + Default>(
        &self,
        name: &str,
        timeout: Duration,
        done: impl Fn(&T) -> bool,
    ) -> T {
        let start = Instant::now();
        loop {
            let status: T = self.status(name);
            if done(&status) {
                return status;
            }
            assert!(
                start.elapsed() < timeout,
                "{name}: condition not reached within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn runtime() -> tokio::runtime::Runtime {
    crate::service_runtime().expect("runtime")
}

mod barrier;
mod faults;
mod lock_step;
