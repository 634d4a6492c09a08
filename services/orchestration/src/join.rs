//! What lets processes that are not ours join `omnirange run`: external cameras (a robot whose
//! frames come from another process on the run's iceoryx2 prefix instead of a simulator
//! driver), a fixed iceoryx2 prefix, public zenoh endpoints, and `run/endpoints.json`, which
//! names all of them (README, "Joining a run").

use crate::error::{Result, usage};
use fleet::error::{FileOp, OnFile};
use std::path::Path;
use std::time::{Duration, Instant};
use world::Scenario;

/// How outside processes join a run.
#[derive(Debug, Clone)]
pub struct JoinOptions {
    /// Robots whose camera (and laser, for a trainer) is an outside process: no simulator
    /// driver is started for them.
    pub external_cameras: Vec<String>,
    /// The run's iceoryx2 prefix (default: one unique to the run).
    pub iox_prefix: Option<String>,
    /// Public zenoh endpoints (the aggregator listens on them besides its loopback port).
    pub listen: Vec<String>,
    /// The run ends once the simulated drivers are done and every external camera has been
    /// quiet this long after its last frame.
    pub external_idle: Duration,
}

impl Default for JoinOptions {
    fn default() -> Self {
        Self {
            external_cameras: Vec::new(),
            iox_prefix: None,
            listen: Vec::new(),
            external_idle: Duration::from_secs(5),
        }
    }
}

impl JoinOptions {
    /// Checks the options against the scenario: every external camera is one of its robots
    /// (named once), the prefix is letters, digits and `_`, every endpoint is `<proto>/<address>`.
    pub fn check(&self, scenario: &Scenario) -> Result<()> {
        for (i, id) in self.external_cameras.iter().enumerate() {
            if !scenario.robots.iter().any(|r| &r.id == id) {
                let ids: Vec<&str> = scenario.robots.iter().map(|r| r.id.as_str()).collect();
                return Err(usage!(
                    "--external-camera {id}: no such robot (robots: {})",
                    ids.join(", ")
                ));
            }
            if self.external_cameras[..i].contains(id) {
                return Err(usage!("--external-camera {id}: given twice"));
            }
        }
        if let Some(prefix) = &self.iox_prefix {
            let ok = !prefix.is_empty() && prefix.len() <= 64;
            if !ok || !prefix.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(usage!("--iox-prefix '{prefix}': need 1-64 letters, digits or '_'"));
            }
        }
        for endpoint in &self.listen {
            match endpoint.split_once('/') {
                Some((proto, address)) if !proto.is_empty() && address.contains(':') => {}
                _ => {
                    return Err(usage!(
                        "--listen '{endpoint}': expected <protocol>/<host>:<port>, e.g. tcp/127.0.0.1:7447"
                    ));
                }
            }
        }
        if self.external_idle.is_zero() {
            return Err(usage!("--external-idle-s must be > 0"));
        }
        Ok(())
    }

    /// Whether `robot` has an external camera.
    pub fn is_external(&self, robot: &str) -> bool {
        self.external_cameras.iter().any(|id| id == robot)
    }
}

/// One external camera in `endpoints.json`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct ExternalCamera {
    /// Robot id.
    pub robot_id: String,
    /// Its role: `ranger` or `trainer` (a trainer's laser is external too).
    pub role: String,
    /// The iceoryx2 frame service to publish to.
    pub frame_service: String,
    /// The acknowledgements of its consumer (lock-step pacing).
    pub frame_ack_service: String,
    /// The laser service (trainers only).
    pub laser_service: Option<String>,
    /// The frame size its service expects.
    pub width_px: u32,
    /// The frame size its service expects.
    pub height_px: u32,
}

/// `run/endpoints.json`: everything an outside process needs to join the run.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Endpoints {
    /// The fleet name (the second part of every key, e.g. `omnirange/<fleet>/map`).
    pub fleet: String,
    /// The run's iceoryx2 prefix (every shared-memory service of the run).
    pub iox_prefix: String,
    /// The public zenoh endpoints given with `--listen`, as the aggregator bound them (a port
    /// 0 given is its real port here; connect to one as a zenoh client).
    pub listen: Vec<String>,
    /// Every service's loopback zenoh endpoint (peers on this host may connect to these).
    pub services: Vec<(String, String)>,
    /// The fleet's pacing: `lock_step` (an external camera should wait for its consumer's
    /// acknowledgement before the next frame) or `real_time`.
    pub pacing: String,
    /// External cameras.
    pub external_cameras: Vec<ExternalCamera>,
    /// Robot ids and roles.
    pub robots: Vec<(String, String)>,
}

impl Endpoints {
    /// The run's endpoints, for the services now running.
    pub fn of(scenario: &Scenario, join: &JoinOptions, iox_prefix: &str, services: Vec<(String, String)>) -> Self {
        let fleet = scenario.fleet.name.clone();
        let external_cameras = scenario
            .robots
            .iter()
            .filter(|r| join.is_external(&r.id))
            .map(|r| ExternalCamera {
                robot_id: r.id.clone(),
                role: fleet::role_name(r.role).into(),
                frame_service: proto::keys::frame_service(&fleet, &r.id),
                frame_ack_service: proto::keys::ack_service(&fleet, &r.id),
                laser_service: (r.role == config::Role::Trainer).then(|| proto::keys::laser_service(&fleet, &r.id)),
                width_px: r.camera.width_px,
                height_px: r.camera.height_px,
            })
            .collect();
        Self {
            pacing: match scenario.fleet.pacing {
                config::Pacing::LockStep => "lock_step".into(),
                config::Pacing::RealTime => "real_time".into(),
            },
            robots: scenario
                .robots
                .iter()
                .map(|r| (r.id.clone(), fleet::role_name(r.role).into()))
                .collect(),
            fleet,
            iox_prefix: iox_prefix.to_owned(),
            listen: join.listen.clone(),
            services,
            external_cameras,
        }
    }

    /// Writes `run_dir/endpoints.json` (atomically: a reader never sees half of it).
    pub fn write(&self, run_dir: &Path) -> Result<()> {
        let path = run_dir.join("endpoints.json");
        fleet::files::write_json(&path, self).on_file(FileOp::Write, &path)?;
        Ok(())
    }
}

/// Watches the external cameras' services: frames seen, and since when none came.
#[derive(Debug)]
pub struct ExternalWatch {
    cameras: Vec<Watched>,
    idle: Duration,
    last_said: Instant,
}

#[derive(Debug)]
struct Watched {
    service: String,
    frames_seen: u64,
    last_change: Instant,
}

impl ExternalWatch {
    /// Watches the services of these robots (`ranger-<id>` or `trainer-<id>`).
    pub fn new(services: Vec<String>, idle: Duration) -> Self {
        let now = Instant::now();
        Self {
            cameras: services
                .into_iter()
                .map(|service| Watched {
                    service,
                    frames_seen: 0,
                    last_change: now,
                })
                .collect(),
            idle,
            last_said: now,
        }
    }

    /// Reads the services' status files; true when every external camera has sent at least one
    /// frame and none has sent another for the idle time. A camera that has sent nothing yet is
    /// waited for (logged every 10 s).
    pub fn all_quiet(&mut self, run_dir: &Path) -> bool {
        let now = Instant::now();
        let mut waiting_first = Vec::new();
        for c in &mut self.cameras {
            let seen = frames_seen(run_dir, &c.service);
            if seen != c.frames_seen {
                c.frames_seen = seen;
                c.last_change = now;
            }
            if c.frames_seen == 0 {
                waiting_first.push(c.service.as_str());
            }
        }
        if !waiting_first.is_empty() && self.last_said.elapsed() >= Duration::from_secs(10) {
            tracing::info!(services = ?waiting_first, "waiting for the first frame of external cameras");
            self.last_said = now;
        }
        waiting_first.is_empty() && self.cameras.iter().all(|c| c.last_change.elapsed() >= self.idle)
    }
}

/// Frames a service has received so far (used, rejected, duplicate or skipped by sequence
/// number), from its status file's `feed` counts.
fn frames_seen(run_dir: &Path, service: &str) -> u64 {
    let Ok(status) = fleet::files::read_json::<serde_json::Value>(&run_dir.join(format!("{service}.status.json")))
    else {
        return 0;
    };
    ["frames_used", "frames_rejected", "frames_duplicate", "frames_dropped"]
        .iter()
        .filter_map(|k| status["feed"][k].as_u64())
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_fleet() -> Scenario {
        world::parse_scenario(include_str!("../../../tests/data/small_fleet.toml"), "small_fleet.toml")
            .expect("scenario")
    }

    #[test]
    fn join_options_name_what_is_wrong() {
        let scenario = small_fleet();
        let check = |join: JoinOptions| join.check(&scenario).map_err(|e| e.to_string());
        let ok = JoinOptions {
            external_cameras: vec!["r1".into(), "t1".into()],
            iox_prefix: Some("demo_1".into()),
            listen: vec!["tcp/0.0.0.0:7447".into()],
            ..JoinOptions::default()
        };
        assert_eq!(check(ok.clone()), Ok(()));
        let unknown = check(JoinOptions {
            external_cameras: vec!["r7".into()],
            ..JoinOptions::default()
        });
        assert!(
            unknown
                .as_ref()
                .is_err_and(|e| e.contains("r7") && e.contains("t1, r1, r2")),
            "{unknown:?}"
        );
        let twice = check(JoinOptions {
            external_cameras: vec!["r1".into(), "r1".into()],
            ..JoinOptions::default()
        });
        assert!(twice.is_err_and(|e| e.contains("twice")));
        let prefix = check(JoinOptions {
            iox_prefix: Some("a/b".into()),
            ..JoinOptions::default()
        });
        assert!(prefix.is_err_and(|e| e.contains("'a/b'")));
        let endpoint = check(JoinOptions {
            listen: vec!["7447".into()],
            ..JoinOptions::default()
        });
        assert!(endpoint.is_err_and(|e| e.contains("<protocol>/<host>:<port>")));
        let idle = check(JoinOptions {
            external_idle: Duration::ZERO,
            ..ok
        });
        assert!(idle.is_err());
    }

    #[test]
    fn endpoints_name_the_external_cameras_services_and_the_trainers_laser() {
        let scenario = small_fleet();
        let join = JoinOptions {
            external_cameras: vec!["t1".into()],
            ..JoinOptions::default()
        };
        let e = Endpoints::of(
            &scenario,
            &join,
            "p_",
            vec![("aggregator".into(), "tcp/127.0.0.1:1".into())],
        );
        assert_eq!((e.fleet.as_str(), e.iox_prefix.as_str()), ("small", "p_"));
        let t1 = &e.external_cameras[0];
        assert_eq!(t1.frame_service, "omnirange/small/t1/frame");
        assert_eq!(t1.laser_service.as_deref(), Some("omnirange/small/t1/laser"));
        assert_eq!((t1.width_px, t1.height_px), (640, 480));
        assert_eq!(e.robots.len(), 3);
    }

    #[test]
    fn a_camera_is_quiet_only_after_its_first_frame_and_the_idle_time() {
        let dir = std::env::temp_dir().join(format!("omr-join-{}-{}", std::process::id(), fleet::now_ns()));
        std::fs::create_dir_all(&dir).expect("dir");
        let mut watch = ExternalWatch::new(vec!["ranger-r1".into()], Duration::from_millis(100));
        std::thread::sleep(Duration::from_millis(150));
        assert!(!watch.all_quiet(&dir), "no frame yet: waited for");
        let status = |n: u64| {
            fleet::files::write_json(
                &dir.join("ranger-r1.status.json"),
                &serde_json::json!({"feed": {"frames_used": n, "frames_rejected": 0}}),
            )
            .expect("status")
        };
        status(3);
        assert!(!watch.all_quiet(&dir), "a frame just came");
        std::thread::sleep(Duration::from_millis(150));
        assert!(watch.all_quiet(&dir), "quiet for the idle time after its last frame");
        status(4);
        assert!(!watch.all_quiet(&dir));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
