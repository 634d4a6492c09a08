//! The map aggregator service: every robot's `RangeScan`s in over zenoh, one merged occupancy
//! map (and one per robot) out: `MapUpdate`s of the changed tiles every period, `MapSnapshot`s
//! to whoever asks, PNG + PGM/YAML files every few seconds and at shutdown (written whole, then
//! renamed), and each robot's estimated trajectory. Robots joining and leaving are tracked
//! with zenoh liveliness. It never sees a simulated world: `omnirange run` judges the maps and
//! trajectories it wrote against the truth afterwards.

use crate::Shutdown;
pub use crate::aggregator_report::{AggregatorReport, LatencyMs, RobotError, RobotMerge};
use crate::error::{Result, ServiceError};
use crate::merge_log::{MergeLog, MergeRow};
use crate::report_dir::ReportDir;
use crate::state_store::StateStore;
use proto::{MapSnapshot, RangeScan, keys};
use service_cores::durations::Durations;
use service_cores::{MergePipeline, Outcome};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use transport::{DecodeStats, Presence, PresenceSubscriber, Query, Queryable, Session, Subscriber, ZenohSetup};

mod map_writing;
mod publishing;
mod service;

/// The aggregator's configuration.
#[derive(Debug, Clone)]
pub struct AggregatorConfig {
    /// The fleet configuration (fleet name, localisation, map periods, maximum range).
    pub config: config::Config,
    /// zenoh.
    pub zenoh: ZenohSetup,
    /// Status and report files.
    pub report: ReportDir,
    /// Where the map files go.
    pub out_dir: PathBuf,
    /// After a stop request, keep merging until no scan came for this long.
    pub drain_quiet: Duration,
}

/// Runs the aggregator until `shutdown`, then drains, writes the maps and the report.
pub fn run(config: AggregatorConfig, shutdown: &Shutdown) -> Result<AggregatorReport> {
    let files = config.report.clone();
    crate::host::host::<service::AggregatorService>(config, &files, shutdown)
}

/// The aggregator's state folder under its output folder (the scan log).
pub const STATE_DIR: &str = "state";

/// Refusal messages kept for the report.
const MAX_ERRORS_KEPT: usize = 64;

/// Scans waiting or being matched at most (`MergePipeline::busy`): 2048 scans of about 3 KB.
const MAX_QUEUED_SCANS: usize = 2048;

/// Joins and leaves kept for the report at most.
const MAX_LIVELINESS_EVENTS: usize = 4096;

/// Robots counted one by one in `refused_by_robot`.
const MAX_REFUSING_ROBOTS: usize = 64;

fn robot_of_key(key: &str) -> &str {
    // omnirange/<fleet>/robot/<id>/scan
    key.rsplit('/').nth(1).unwrap_or("")
}

/// What the service keeps of a scan while it is matched: its timing attachment and when it
/// was decoded here (ns).
type Tag = (Option<transport::reliable::Timing>, u64);

struct Aggregator {
    config: AggregatorConfig,
    /// The merged state, robots matched on merging threads (`service_cores::merge_pipeline`).
    merging: MergePipeline<Tag>,
    report: AggregatorReport,
    started: Instant,
    stats: DecodeStats,
    update_seq: u64,
    /// Per robot: the merged count at its last pose correction, and that correction's number.
    corrections_published: BTreeMap<String, (u64, u64)>,
    /// The last published state of every cell, for `map/changes`.
    changes: service_cores::map_changes::ChangeTracker,
    /// Those changes gathered into objects.
    objects: service_cores::change_objects::ObjectTracker,
    refusal_log: transport::log_limit::LogLimiter,
    /// Every merged scan and the snapshots, for a restart (`state_store`).
    store: Option<StateStore>,
    /// Per robot: (published → merged, received → merged) of live scans with timing, ns.
    stages_ns: BTreeMap<String, (Durations, Durations)>,
    /// The periodic map write running beside the merging, if any; it gives its job back.
    map_writer: Option<std::thread::JoinHandle<(crate::map_files::MapFilesJob, Result<()>)>>,
    /// The last written job, whose buffers the next periodic copy reuses.
    spare_map_job: Option<crate::map_files::MapFilesJob>,
    /// When a map write last handed freed memory back (`map_writing::TRIM_PERIOD`).
    last_trim: Instant,
    /// One line per live merge, for the summary's plots (`merge_log`); `None` after an error.
    merges: Option<MergeLog>,
    /// Every object `map/changes` named (`change_log`); `None` after an error.
    change_log: Option<crate::change_log::ChangeLog>,
}

/// The aggregator's zenoh declarations.
struct Endpoints {
    session: Session,
    scans: Subscriber,
    alive: PresenceSubscriber,
    snapshots: Queryable,
    _token: transport::AliveToken,
}

impl Aggregator {
    fn fleet(&self) -> &str {
        &self.config.config.fleet.name
    }

    /// Restores the state an earlier instance left (a restart): its newest snapshot, then the
    /// scans logged after it; and keeps appending to the log.
    fn recover(&mut self) -> Result<()> {
        let dir = self.config.out_dir.join(STATE_DIR);
        let started = Instant::now();
        let every = u64::from(self.config.config.fleet.compact_every_scans);
        let state = self
            .merging
            .state_mut()
            .ok_or_else(|| ServiceError::Internal("the state is restored before any scan is taken".into()))?;
        let (store, restored) = StateStore::open(&dir, every, state)?;
        self.report.scans_merged += restored.from_snapshot;
        for scan in &restored.log.scans {
            match state.merge_replayed(scan, crate::now_ns()) {
                Ok(_) => self.report.scans_merged += 1,
                Err(e) => tracing::warn!(error = %e, "scan log: a logged scan was refused on replay"),
            }
        }
        self.report.restored_from_snapshot = restored.from_snapshot;
        self.report.snapshots_quarantined = restored.snapshots_quarantined;
        self.report.replayed_from_log = restored.log.scans.len() as u64;
        self.report.log_cut_bytes = restored.log.cut_bytes;
        self.report.log_quarantined_bytes = restored.log.quarantined_bytes();
        if restored.from_snapshot > 0 || !restored.log.scans.is_empty() {
            self.report.replay_ms = started.elapsed().as_millis() as u64;
            tracing::info!(
                from_snapshot = restored.from_snapshot,
                replayed = restored.log.scans.len(),
                ms = self.report.replay_ms,
                "restarted: the snapshot restored and the scan log after it replayed"
            );
        }
        self.store = Some(store);
        let state = self.merging.state();
        let (settled, lost) = crate::map_files::reconcile_trajectories(&self.config.out_dir, state);
        self.report.trajectory_rows_lost = lost;
        self.spare_map_job = Some(crate::map_files::MapFilesJob::new(settled));
        Ok(())
    }

    /// Compacts the log into a snapshot when enough scans were merged since the last: the
    /// scans being matched are merged first (a snapshot holds every robot's localiser), then
    /// the snapshot is written beside the merging.
    fn compact_if_due(&mut self) -> Result<()> {
        if !self.store.as_ref().is_some_and(StateStore::compaction_due) {
            return Ok(());
        }
        let outcomes = self.merging.drain()?;
        self.on_outcomes(outcomes);
        // Every trajectory row the snapshot says was handed off is in its file first.
        self.wait_for_map_writer()?;
        let (Some(store), Some(job)) = (self.store.as_mut(), self.merging.snapshot_job()) else {
            return Ok(());
        };
        if let Err(e) = store.compact(job) {
            store.compaction_errors += 1;
            tracing::error!(error = %format!("{e:#}"), "snapshot: cannot start the next log segment (the log keeps every scan)");
        }
        Ok(())
    }

    /// A scan from zenoh: merged or refused now, or matched beside (then see `on_outcomes`).
    /// `more_coming`: more scans are waiting in the subscriber.
    fn on_scan(&mut self, key: &str, scan: RangeScan, timing: Option<transport::reliable::Timing>, more_coming: bool) {
        let tag = (timing, crate::now_ns());
        let outcomes = self.merging.submit(robot_of_key(key), scan, tag, more_coming);
        self.on_outcomes(outcomes);
    }

    fn on_outcomes(&mut self, outcomes: Vec<Outcome<Tag>>) {
        for outcome in outcomes {
            match outcome {
                Outcome::Merged { scan, tag, .. } => self.on_merged(&scan, tag),
                Outcome::Refused { key_robot, error, .. } => self.on_refused(&key_robot, &error),
            }
        }
        for robot in self.merging.take_panicked() {
            self.report.merge_panics += 1;
            tracing::error!(
                robot,
                "matching a scan panicked (a bug): the scan is merged by dead reckoning, the robot follows its odometry from now on"
            );
        }
    }

    fn on_merged(&mut self, scan: &RangeScan, (timing, arrived_ns): Tag) {
        let robot = scan.robot_id.as_str();
        self.report.scans_merged += 1;
        let now = crate::now_ns();
        self.record_merge(robot, scan, timing, (arrived_ns, now));
        if let Some(t) = timing {
            let (published, received) = self.stages_ns.entry(robot.to_owned()).or_default();
            published.record(now.saturating_sub(t.published_ns));
            received.record(now.saturating_sub(t.received_ns));
        }
        if let Some(store) = &mut self.store
            && let Err(e) = store.append(scan)
        {
            tracing::error!(error = %format!("{e:#}"), "scan log: cannot append (a restart would lose this scan)");
            self.report.log_errors += 1;
        }
    }

    fn on_refused(&mut self, robot: &str, e: &service_cores::MergeError) {
        let key = keys::scan(self.fleet(), robot);
        let key = key.as_str();
        self.report.scans_refused += 1;
        *self.report.refused_by_reason.entry(e.reason().to_owned()).or_default() += 1;
        let by_robot = &mut self.report.refused_by_robot;
        if by_robot.contains_key(robot) || by_robot.len() < MAX_REFUSING_ROBOTS {
            *by_robot.entry(robot.to_owned()).or_default() += 1;
        } else {
            *by_robot.entry("(others)".to_owned()).or_default() += 1;
        }
        let first = !self.report.errors.iter().any(|x| x.robot_id == robot);
        if e.is_configuration_error() && first && self.report.errors.len() < MAX_ERRORS_KEPT {
            // A configuration error (a robot without ground truth under `ground_truth`): said
            // once per robot, in full, and carried to the summary, which makes `run` fail.
            let message = format!(
                "{e}: a real robot (or an external camera) sends NaN there; `ground_truth` \
                 needs the simulator's truth, the other localisation modes do not"
            );
            tracing::error!(
                key,
                "refused a scan (later ones of this robot are counted, not logged): {message}"
            );
            self.report.errors.push(RobotError {
                robot_id: robot.to_owned(),
                message,
            });
        } else if let Some(held_back) = self
            .refusal_log
            .allow(&format!("{}/{robot}", e.reason()), Instant::now())
        {
            // Resends, strays and forgeries: counted per reason, logged at most once a second.
            tracing::warn!(key, error = %e, more_refused_since_last_line = held_back, "refused a scan");
        }
    }

    /// The merge's line in `merges.csv`; an error there is said once and stops the file (the
    /// maps and the scan log go on).
    fn record_merge(
        &mut self,
        robot: &str,
        scan: &RangeScan,
        timing: Option<transport::reliable::Timing>,
        (arrived_ns, merged_ns): (u64, u64),
    ) {
        let Some(merges) = &mut self.merges else {
            return;
        };
        // The cost the merge itself recorded (the report's figures come from the same list).
        let merge_cost_ns = self
            .merging
            .state()
            .tracks
            .get(&scan.robot_id)
            .map_or(0, |t| t.last_merge_cost_ns);
        let row = MergeRow {
            robot_id: robot.to_owned(),
            frame_seq: scan.frame_seq,
            stamp_ns: scan.stamp_ns,
            merged_ns,
            histogram_version: scan.histogram_version,
            received_ns: timing.map_or(0, |t| t.received_ns),
            published_ns: timing.map_or(0, |t| t.published_ns),
            merge_cost_ns,
            arrived_ns,
        };
        if let Err(e) = merges.append(&row) {
            tracing::error!(error = %format!("{e:#}"), "merges.csv: cannot append; the summary's plots stop here");
            self.merges = None;
        }
    }

    fn on_liveliness(&mut self, presence: &Presence) {
        let id = presence.id().to_owned();
        let at_ms = self.started.elapsed().as_millis() as u64;
        let events = self.report.joined.len() + self.report.left.len();
        if events >= MAX_LIVELINESS_EVENTS {
            // A flood of tokens (a stranger, a flapping link): counted, not kept.
            self.report.liveliness_events_not_kept += 1;
            return;
        }
        if presence.joined {
            tracing::info!(id, "joined");
            self.report.joined.push((id, at_ms));
        } else {
            tracing::warn!(id, "left");
            self.report.left.push((id, at_ms));
        }
    }

    /// The whole map as snapshots of at most [`proto::MAX_TILES_PER_MESSAGE`] tiles each (one
    /// for an empty map).
    fn snapshots(&self) -> Vec<MapSnapshot> {
        let state = self.merging.state();
        let snapshot = |tiles: Vec<proto::MapTile>| MapSnapshot {
            fleet: self.fleet().to_owned(),
            scans_merged: state.scans_merged(),
            resolution_m: state.merged.config.resolution_m,
            tiles,
        };
        let tiles = state.all_tiles();
        if tiles.is_empty() {
            return vec![snapshot(tiles)];
        }
        tiles
            .chunks(proto::MAX_TILES_PER_MESSAGE)
            .map(|c| snapshot(c.to_vec()))
            .collect()
    }

    /// Answers a snapshot query, in several replies if the map is large; a reply that fails
    /// is logged and counted (the aggregator goes on).
    async fn answer_snapshot(&mut self, query: &Query) {
        for snapshot in self.snapshots() {
            if let Err(e) = transport::reply(query, &snapshot).await {
                self.report.publish_errors += 1;
                tracing::error!(error = %e, "map snapshot: a reply failed");
                return;
            }
        }
        self.report.snapshots_served += 1;
    }

    fn refresh_counts(&mut self) {
        self.report.decode_rejected = self.stats.rejected();
        if let Some(store) = &self.store {
            self.report.compactions = store.compactions;
            self.report.compaction_errors = store.compaction_errors;
            self.report.snapshot_bytes = store.snapshot_bytes;
        }
        (self.report.rss_bytes, self.report.peak_rss_bytes) = crate::process_rss_bytes();
        self.report.merged_by_robot = self
            .merging
            .state()
            .tracks
            .iter()
            .map(|(id, t)| (id.clone(), t.merged))
            .collect();
    }

    /// Writes the final maps and fills in the per-robot figures.
    fn finish(&mut self) -> Result<()> {
        let outcomes = self.merging.drain()?;
        self.on_outcomes(outcomes);
        let state = self
            .merging
            .state_mut()
            .ok_or_else(|| ServiceError::Internal("scans still being matched after the drain".into()))?;
        state.settle();
        self.report.map_redraws = state.redraws();
        self.write_maps()?;
        let (mut all_latencies, mut all_costs) = (Durations::default(), Durations::default());
        self.report.robots.clear();
        let Some(state) = self.merging.state_mut() else {
            return Err(ServiceError::Internal(
                "scans still being matched after the drain".into(),
            ));
        };
        for (id, track) in &mut state.tracks {
            all_latencies.add(&track.latencies);
            all_costs.add(&track.merge_costs);
            let (published, received) = self.stages_ns.entry(id.clone()).or_default();
            self.report.robots.push(RobotMerge {
                published_to_merged_ms: LatencyMs::of_counted(published),
                received_to_merged_ms: LatencyMs::of_counted(received),
                robot_id: id.clone(),
                sensor: track.sensor,
                merged: track.merged,
                latency_ms: LatencyMs::of_counted(&track.latencies),
                merge_cost_ms: LatencyMs::of_counted(&track.merge_costs),
                match_outcomes: track.match_counts(),
                closures: track.closures(),
                points_moved_in: track.moved_in_points,
                points_on_robots: track.points_on_robots,
            });
        }
        self.report.latency_ms = LatencyMs::of_counted(&all_latencies);
        self.report.merge_cost_ms = LatencyMs::of_counted(&all_costs);
        self.report.cpu_s = crate::process_cpu_s();
        (self.report.rss_bytes, self.report.peak_rss_bytes) = crate::process_rss_bytes();
        self.refresh_counts();
        Ok(())
    }
}

async fn declare(config: &AggregatorConfig) -> Result<(Endpoints, Vec<String>)> {
    let fleet = &config.config.fleet.name;
    let (session, listen) = config.zenoh.open_listening().await?;
    let scans = transport::reliable::subscribe_recovering(&session, &keys::all_scans(fleet)).await?;
    let alive = transport::subscribe_presence(&session, &keys::all_alive(fleet)).await?;
    let snapshots = transport::declare_queryable(&session, &keys::map_snapshot(fleet)).await?;
    let _token = transport::declare_alive(&session, fleet, "aggregator").await?;
    let endpoints = Endpoints {
        session,
        scans,
        alive,
        snapshots,
        _token,
    };
    Ok((endpoints, listen))
}

/// Merging threads: one per core, at most 8 (a robot's scans are matched one at a time, so a
/// fleet of n robots keeps at most n busy).
fn merging_threads() -> usize {
    std::thread::available_parallelism()
        .map_or(1, std::num::NonZero::get)
        .min(8)
}

/// Each robot's odometry noise model, as its scenario states it.
fn odometry_noise(config: &config::Config) -> BTreeMap<String, mapping::OdometryNoise> {
    config
        .robots
        .iter()
        .map(|robot| {
            let o = &robot.odometry;
            let noise = mapping::OdometryNoise::from_sigmas(
                o.translation_sigma_m_per_sqrt_m,
                o.heading_sigma_rad_per_sqrt_m,
                o.rotation_sigma_rad_per_sqrt_rad,
            );
            (robot.id.clone(), noise)
        })
        .collect()
}
