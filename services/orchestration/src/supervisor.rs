//! `omnirange run`: starts every service of a scenario as a real child process on this host
//! and supervises them. zenoh: each service is a peer listening on a loopback port it picks itself
//! (`tcp/127.0.0.1:0`; it names the port in its ready mark) and connecting to the services
//! running before it (an explicit full mesh, multicast scouting off: two runs never see each
//! other). iceoryx2: one file prefix per run.
//!
//! Order: aggregator, trainers, rangers (each waits until the previous ones are ready), then
//! one simulator driver per robot (none for an external camera: `join`). When every driver has
//! finished and every external camera has been quiet for a while, trainers and rangers are
//! stopped (SIGTERM: they drain the frames already delivered), then the aggregator (it drains
//! the scans in flight, writes the maps and its report). A child that fails stops the run.

use crate::chaos::ChaosKill;
use crate::error::{Result, RunError, usage};
use crate::join::{Endpoints, ExternalWatch, JoinOptions};
use crate::summary::{Restart, Summary, build_summary};
use crate::supervisor_child::{Child, ChildSpec};
use config::{Pacing, Role};
use fleet::Shutdown;
use fleet::error::{FileOp, OnFile};
use fleet::ranger_service::CalibrationSource;
use fleet::spec::{
    AggregatorSpec, CommonSpec, RangerSpec, RecordSpec, RobotSpec, ServiceSpec, SimSpec, TrainerSpec, ZenohSpec,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use world::Scenario;

/// What `omnirange run` is asked to do.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The scenario text.
    pub scenario_text: String,
    /// Where it came from (for error messages).
    pub scenario_origin: String,
    /// Output folder.
    pub out_dir: PathBuf,
    /// The `omnirange` executable that runs each service.
    pub exe: PathBuf,
    /// Fault injection: services to SIGKILL and start again, and when (`chaos`).
    pub chaos: Vec<ChaosKill>,
    /// Override of the scenario's pacing (passed to every service).
    pub pacing: Option<Pacing>,
    /// Override of the scenario's frame rate (passed to every service).
    pub frame_rate_hz: Option<f64>,
    /// Show a progress bar.
    pub progress: bool,
    /// How long a child may take to become ready.
    pub ready_timeout: Duration,
    /// External cameras, a fixed iceoryx2 prefix, public zenoh endpoints.
    pub join: JoinOptions,
    /// zenoh over TLS with mutual authentication and default-deny access control: certificates
    /// and `acl.json` are made in `run/certs/` (`security`).
    pub secure: bool,
    /// Record every zenoh message to this MCAP file (`fleet::observe`).
    pub record: Option<PathBuf>,
    /// Serve a live Foxglove view on this HOST:PORT.
    pub foxglove: Option<String>,
}

struct Fleet {
    run_dir: PathBuf,
    children: Vec<Child>,
    /// `run/certs` when the run is secure.
    certs: Option<PathBuf>,
}

impl Fleet {
    /// Starts a child and waits until it is ready; a zenoh peer listens on a port of its own
    /// choosing (it names it in its ready mark) and connects to every running peer.
    fn start(&mut self, spec: ChildSpec, exe: &Path, timeout: Duration) -> Result<()> {
        let mut service = spec.service.clone();
        if let (true, Some(zenoh)) = (spec.zenoh_peer, service.zenoh_mut()) {
            // The loopback port first: the others connect to each child's first endpoint only
            // (a public one may be a wildcard address, `tcp/0.0.0.0:7447`).
            let proto = if self.certs.is_some() { "tls" } else { "tcp" };
            zenoh.listen = vec![format!("{proto}/127.0.0.1:0")];
            zenoh.listen.extend(spec.public_listen.iter().cloned());
            if let Some(certs) = &self.certs {
                zenoh.tls_dir = Some(certs.clone());
                zenoh.tls_name = Some(spec.name.clone());
                zenoh.acl = Some(certs.join("acl.json"));
            }
            zenoh.connect = self.children.iter().filter_map(|c| c.listen.first().cloned()).collect();
        }
        let common = service.common_mut();
        common.run_dir = self.run_dir.clone();
        common.name = Some(spec.name.clone());
        let mut child = Child::spawn(spec, &service.to_args()?, exe, &self.run_dir)?;
        child.wait_ready(timeout)?;
        self.children.push(child);
        Ok(())
    }

    fn find(&mut self, name: &str) -> Option<&mut Child> {
        self.children.iter_mut().find(|c| c.spec.name == name)
    }

    /// Stops every child of `kind` (SIGTERM) and waits; errors if one fails.
    fn stop_kind(&mut self, kind: &str, timeout: Duration) -> Result<()> {
        for c in self.children.iter_mut().filter(|c| c.spec.kind == kind) {
            c.terminate();
        }
        for c in self.children.iter_mut().filter(|c| c.spec.kind == kind) {
            c.wait_exit(timeout)?;
        }
        Ok(())
    }

    fn stop_all(&mut self) {
        for kind in ["sim", "trainer", "ranger", "aggregator"] {
            if let Err(e) = self.stop_kind(kind, Duration::from_secs(20)) {
                tracing::error!(error = %e, "stopping {kind} services");
            }
        }
    }

    /// The first child that exited when it should not have.
    fn failed(&mut self) -> Option<RunError> {
        self.children.iter_mut().find_map(Child::unexpected_exit)
    }
}

/// The services of a scenario, in start order (no simulator driver for an external camera).
fn plan(
    scenario: &Scenario,
    scenario_path: &Path,
    prefix: &str,
    out_dir: &Path,
    join: &JoinOptions,
    observe: Option<RecordSpec>,
) -> Result<Vec<ChildSpec>> {
    let mut specs = Vec::new();
    let trainer_models: Vec<String> = scenario
        .robots
        .iter()
        .filter(|r| r.role == Role::Trainer)
        .map(|r| {
            config::camera_of(&r.camera)
                .map(|c| config::camera_model_id(&c))
                .map_err(|e| usage!("robot '{}' camera: {e}", r.id))
        })
        .collect::<Result<_>>()?;
    // `--run-dir` and `--name` are the child's (set at spawn time).
    let common = CommonSpec {
        scenario: Some(scenario_path.to_path_buf()),
        pacing: Some(scenario.fleet.pacing),
        frame_rate_hz: Some(scenario.run.frame_rate_hz),
        ..CommonSpec::default()
    };
    let robot = |id: &str| RobotSpec {
        robot: id.to_owned(),
        iox_prefix: prefix.to_owned(),
        iox_config: None,
    };
    let aggregator = ServiceSpec::Aggregator(AggregatorSpec {
        common: common.clone(),
        zenoh: ZenohSpec::peer(),
        out: out_dir.to_path_buf(),
        iox_prefix: Some(prefix.to_owned()),
    });
    let mut aggregator = ChildSpec::zenoh_peer("aggregator", "aggregator".into(), aggregator);
    aggregator.public_listen = join.listen.clone();
    specs.push(aggregator);
    if let Some(observe) = observe {
        // Second, so that it hears every robot from its first message; stopped last.
        let observer = ServiceSpec::Record(RecordSpec {
            common: common.clone(),
            zenoh: ZenohSpec::peer(),
            iox_prefix: Some(prefix.to_owned()),
            ..observe
        });
        specs.push(ChildSpec::zenoh_peer("observer", "observer".into(), observer));
    }
    // The trainer's model and both roles' outboxes (cleared with the map at the start).
    let state_dir = Some(out_dir.join(fleet::aggregator::STATE_DIR));
    for role in [Role::Trainer, Role::Ranger] {
        for r in scenario.robots.iter().filter(|r| r.role == role) {
            let (kind, service) = match role {
                Role::Trainer => (
                    "trainer",
                    ServiceSpec::Trainer(TrainerSpec {
                        common: common.clone(),
                        zenoh: ZenohSpec::peer(),
                        robot: robot(&r.id),
                        state_dir: state_dir.clone(),
                    }),
                ),
                Role::Ranger => {
                    let camera = config::camera_of(&r.camera).map_err(|e| usage!("robot '{}' camera: {e}", r.id))?;
                    let model = config::camera_model_id(&camera);
                    let calibration = if trainer_models.contains(&model) {
                        CalibrationSource::Published
                    } else {
                        CalibrationSource::Intrinsic
                    };
                    (
                        "ranger",
                        ServiceSpec::Ranger(RangerSpec {
                            common: common.clone(),
                            zenoh: ZenohSpec::peer(),
                            robot: robot(&r.id),
                            calibration,
                            state_dir: state_dir.clone(),
                        }),
                    )
                }
            };
            specs.push(ChildSpec::zenoh_peer(kind, format!("{kind}-{}", r.id), service));
        }
    }
    for r in scenario.robots.iter().filter(|r| !join.is_external(&r.id)) {
        let service = ServiceSpec::Sim(SimSpec {
            common: common.clone(),
            robot: robot(&r.id),
            consumer_timeout_s: 120.0,
            start_gate: Some(start_gate(&out_dir.join("run"))),
            first_frame: 0,
        });
        let mut sim = ChildSpec::new("sim", format!("sim-{}", r.id), service);
        sim.nice = crate::supervisor_child::SIM_NICE;
        specs.push(sim);
    }
    Ok(specs)
}

/// The file whose creation starts every simulator driver at once.
fn start_gate(run_dir: &Path) -> PathBuf {
    run_dir.join("start")
}

/// A prefix unique to this run (process id and time): letters, digits and `_`.
fn run_prefix() -> String {
    format!("omr{}_{:x}_", std::process::id(), fleet::now_ns() % 0xFFFF_FFFF)
}

/// The scenario as the run's services see it: parsed, with the pacing and frame-rate overrides.
pub fn scenario_of(options: &RunOptions) -> Result<Scenario> {
    let mut scenario = world::parse_scenario(&options.scenario_text, &options.scenario_origin)?;
    if let Some(pacing) = options.pacing {
        scenario.fleet.pacing = pacing;
    }
    if let Some(hz) = options.frame_rate_hz {
        scenario.run.frame_rate_hz = hz;
    }
    Ok(scenario)
}

/// Runs the scenario's fleet; returns the summary of the services' reports (an interrupted
/// run's is marked so). The caller adds the evaluation and writes it ([`Summary::write`]).
pub fn run(options: &RunOptions, shutdown: &Shutdown) -> Result<Summary> {
    let scenario = scenario_of(options)?;
    let _lock = OutLock::take(&options.out_dir)?;
    let run_dir = options.out_dir.join("run");
    std::fs::create_dir_all(&run_dir).on_file(FileOp::Create, &run_dir)?;
    for entry in std::fs::read_dir(&run_dir).on_file(FileOp::Read, &run_dir)?.flatten() {
        // Reports of an earlier run in the same folder must not be mistaken for this run's.
        let _ = std::fs::remove_file(entry.path());
    }
    // A fresh run starts from an empty map: the scan log of an earlier run in this folder is
    // not this run's (a restarted aggregator of *this* run replays it).
    let state_dir = options.out_dir.join(fleet::aggregator::STATE_DIR);
    if state_dir.exists() {
        std::fs::remove_dir_all(&state_dir).on_file(FileOp::Remove, &state_dir)?;
    }
    let scenario_path = run_dir.join("scenario.toml");
    std::fs::write(&scenario_path, &options.scenario_text).on_file(FileOp::Write, &scenario_path)?;
    options.join.check(&scenario)?;
    for kill in &options.chaos {
        crate::chaos::service_of(&scenario, &options.join.external_cameras, &kill.target)?;
    }
    let prefix = options.join.iox_prefix.clone().unwrap_or_else(run_prefix);
    let observe = (options.record.is_some() || options.foxglove.is_some()).then(|| RecordSpec {
        common: CommonSpec::default(),
        zenoh: ZenohSpec::peer(),
        out: options.record.clone(),
        foxglove: options.foxglove.clone(),
        iox_prefix: None,
    });
    let specs = plan(
        &scenario,
        &scenario_path,
        &prefix,
        &options.out_dir,
        &options.join,
        observe,
    )?;
    let certs = if options.secure {
        let dir = run_dir.join("certs");
        let config = scenario.config();
        let names = fleet::security::service_names(&config);
        crate::certs::write_flat(&dir, &names, crate::certs::DEFAULT_VALID_DAYS)?;
        let acl = fleet::security::access_control(&config.fleet.name, &names);
        let path = dir.join("acl.json");
        fleet::files::write_json(&path, &acl).on_file(FileOp::Write, &path)?;
        Some(dir)
    } else {
        None
    };
    let mut fleet = Fleet {
        run_dir: run_dir.clone(),
        children: Vec::new(),
        certs,
    };
    let started = Instant::now();
    let outcome = supervise(options, &scenario, &prefix, specs, &mut fleet, shutdown);
    if outcome.is_err() {
        fleet.stop_all();
    }
    // Every child has exited: nothing of this run's shared memory stays behind.
    match transport::FrameBus::remove_prefix(&prefix) {
        Ok(files) => tracing::debug!(prefix, files, "iceoryx2 prefix removed"),
        Err(e) => tracing::warn!(prefix, error = %e, "could not remove the run's iceoryx2 files"),
    }
    let (restarts, interrupted) = match outcome {
        Ok(restarts) => (restarts, false),
        // Interrupted: every service was stopped in order and wrote its report; say what the
        // run did so far (a service never started has no report: counted as missing).
        Err(e) if shutdown.is_set() => {
            tracing::warn!(error = %e, "interrupted: writing a partial summary");
            (Vec::new(), true)
        }
        Err(e) => return Err(e),
    };
    build_summary(
        &scenario,
        std::slice::from_ref(&run_dir),
        started.elapsed().as_secs_f64(),
        restarts,
        interrupted,
        &options.join.external_cameras,
    )
}

/// One run per output folder: `OUT/run.lock` holds the process id of the run writing there.
/// Two runs into one folder would clear and overwrite each other's reports, maps and scan
/// log (seen: a summary with "unexpected extra" scans); the second is refused instead. A lock
/// whose process is gone (a killed run) is taken over.
struct OutLock(PathBuf);

impl OutLock {
    fn take(out_dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(out_dir).on_file(FileOp::Create, out_dir)?;
        let path = out_dir.join("run.lock");
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    use std::io::Write as _;
                    writeln!(f, "{}", std::process::id()).on_file(FileOp::Write, &path)?;
                    return Ok(Self(path));
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = std::fs::read_to_string(&path).unwrap_or_default();
                    let pid: Option<u32> = holder.trim().parse().ok();
                    if let Some(pid) = pid.filter(|p| Path::new(&format!("/proc/{p}")).exists()) {
                        return Err(usage!(
                            "{} is in use by another omnirange run (process {pid}, {}): give another --out",
                            out_dir.display(),
                            path.display()
                        ));
                    }
                    tracing::warn!(path = %path.display(), holder = holder.trim(), "taking over the lock of a run that is gone");
                    std::fs::remove_file(&path).on_file(FileOp::Remove, &path)?;
                }
                Err(e) => return Err(e).on_file(FileOp::Create, &path).map_err(RunError::from),
            }
        }
        Err(RunError::Supervision(format!("could not take {}", path.display())))
    }
}

impl Drop for OutLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn supervise(
    options: &RunOptions,
    scenario: &Scenario,
    prefix: &str,
    specs: Vec<ChildSpec>,
    fleet: &mut Fleet,
    shutdown: &Shutdown,
) -> Result<Vec<Restart>> {
    for spec in specs {
        if shutdown.is_set() {
            return Err(RunError::Interrupted("interrupted while starting the services"));
        }
        tracing::info!(service = %spec.name, "starting");
        fleet.start(spec, &options.exe, options.ready_timeout)?;
    }
    let services = fleet
        .children
        .iter()
        .filter_map(|c| Some((c.spec.name.clone(), c.listen.first()?.clone())))
        .collect();
    let mut endpoints = Endpoints::of(scenario, &options.join, prefix, services);
    if let Some(aggregator) = fleet.children.iter().find(|c| c.spec.kind == "aggregator")
        && aggregator.listen.len() > 1
    {
        // The public endpoints as bound (`--listen tcp/127.0.0.1:0` names its port here).
        endpoints.listen = aggregator.listen[1..].to_vec();
    }
    endpoints.write(&fleet.run_dir)?;
    let external_services = scenario
        .robots
        .iter()
        .filter(|r| options.join.is_external(&r.id))
        .map(|r| fleet::robot_service(r.role, &r.id))
        .collect();
    let mut external = ExternalWatch::new(external_services, options.join.external_idle);
    let gate = start_gate(&fleet.run_dir);
    fleet::files::write_atomic(&gate, b"go\n").on_file(FileOp::Write, &gate)?;
    let progress = crate::progress::Progress::new(options.progress, scenario, &fleet.run_dir);
    let mut restarts = Vec::new();
    let mut chaos = options.chaos.clone();
    loop {
        if shutdown.is_set() {
            progress.finish();
            tracing::warn!("interrupted: stopping every service");
            fleet.stop_all();
            return Err(RunError::Interrupted("interrupted"));
        }
        if let Some(e) = fleet.failed() {
            progress.finish();
            return Err(e);
        }
        let drivers_done = fleet
            .children
            .iter_mut()
            .filter(|c| c.spec.kind == "sim")
            .all(|c| c.exited_ok());
        if drivers_done && external.all_quiet(&fleet.run_dir) {
            break;
        }
        if let Some(kill) = chaos.first().cloned()
            && let Some(frames) = crate::chaos::due(&kill, &fleet.run_dir, scenario)
        {
            restarts.push(kill_and_restart(fleet, scenario, &kill.target, frames, options)?);
            chaos.remove(0);
        }
        progress.update();
        std::thread::sleep(Duration::from_millis(100));
    }
    progress.finish();
    fleet.stop_kind("sim", Duration::from_secs(10))?;
    fleet.stop_kind("trainer", Duration::from_secs(60))?;
    fleet.stop_kind("ranger", Duration::from_secs(60))?;
    fleet.stop_kind("aggregator", Duration::from_secs(120))?;
    fleet.stop_kind("observer", Duration::from_secs(30))?;
    Ok(restarts)
}

fn kill_and_restart(
    fleet: &mut Fleet,
    scenario: &Scenario,
    target: &str,
    at_frame: u64,
    options: &RunOptions,
) -> Result<Restart> {
    let name = crate::chaos::service_of(scenario, &options.join.external_cameras, target)?;
    let run_dir = fleet.run_dir.clone();
    let child = fleet
        .find(&name)
        .ok_or_else(|| usage!("--chaos-kill: service {name} is not running"))?;
    tracing::warn!(service = %name, at_frame, "chaos: SIGKILL");
    let killed_at = Instant::now();
    child.kill()?;
    let before: serde_json::Value =
        fleet::files::read_json(&run_dir.join(format!("{name}.status.json"))).unwrap_or_default();
    let mut spec = child.spec.clone();
    if spec.kind == "sim" {
        // A driver goes on where the killed one stopped (its last status, up to 200 ms old:
        // a frame sent twice is dropped as a duplicate by its consumer).
        if let ServiceSpec::Sim(sim) = &mut spec.service {
            sim.first_frame = before["frames_published"].as_u64().unwrap_or(0);
        }
    }
    fleet.children.retain(|c| c.spec.name != name);
    let _ = std::fs::remove_file(run_dir.join(format!("{name}.ready")));
    fleet.start(spec, &options.exe, options.ready_timeout)?;
    let merged = match target {
        "aggregator" => before["scans_merged"].as_u64().unwrap_or(0),
        t => crate::summary::merged_of(&run_dir, t.strip_prefix("sim-").unwrap_or(t)),
    };
    Ok(Restart {
        service: name,
        at_frame,
        // From the killed service's last status (up to `StatusTicker::PERIOD` old); the
        // summary's published count is the outbox's, which is exact.
        scans_published_before: before["scans_published"].as_u64().unwrap_or(0),
        frames_used_before: before["feed"]["frames_used"].as_u64().unwrap_or(0),
        merged_when_restarted: merged,
        restart_s: killed_at.elapsed().as_secs_f64(),
    })
}
