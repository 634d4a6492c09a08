//! The run's summary (from every service's report; maps and trajectories against the truth are
//! added by whoever evaluates them) and the progress bar.

use fleet::aggregator::{AggregatorReport, LatencyMs};
use fleet::files::read_json;
use fleet::ranger_service::{CalibrationSource, RangerReport};

mod markdown;
use crate::error::Result;
use config::Role;
use fleet::error::{FileOp, OnFile};
use fleet::sim::SimReport;
use fleet::trainer_service::TrainerReport;
use mapping::{MapMetrics, TrajectoryMetrics};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use world::Scenario;

/// A fault injected by `--chaos-kill` and what followed.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Restart {
    /// The service killed.
    pub service: String,
    /// Driver frames published when it was killed.
    pub at_frame: u64,
    /// Scans the killed instance had published (its last status, up to 200 ms old).
    pub scans_published_before: u64,
    /// Frames the killed instance had used (same status).
    pub frames_used_before: u64,
    /// Scans of that robot the aggregator had merged when the new instance was ready.
    pub merged_when_restarted: u64,
    /// Seconds from the kill until the new instance was ready.
    pub restart_s: f64,
}

/// One robot in the summary.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct RobotSummary {
    /// Robot id.
    pub robot_id: String,
    /// `trainer` or `ranger`.
    pub role: String,
    /// Camera model id.
    pub camera_model_id: String,
    /// Calibration source (rangers).
    pub calibration: Option<CalibrationSource>,
    /// Calibration version at the end (trainer: the last it published; ranger: the one in
    /// use, 0 for its own).
    pub calibration_version: u64,
    /// Image radius of the maximum range under the ranger's calibration, pixels (a wrong
    /// calibration shows here first).
    pub max_range_radius_px: Option<f64>,
    /// Frames its driver published. For an external camera (no driver of ours): the frames its
    /// service received or found missing by sequence number.
    pub frames_published: u64,
    /// Its frames came from an outside process (`omnirange run --external-camera`).
    #[serde(default)]
    pub external_camera: bool,
    /// Frames per second its driver achieved.
    pub achieved_fps: f64,
    /// Its driver's mean render time, milliseconds.
    pub render_ms_mean: f64,
    /// Frames its service used.
    pub frames_used: u64,
    /// Frames dropped (sequence gaps) before its service.
    pub frames_dropped: u64,
    /// Frames rejected (bad header).
    pub frames_rejected: u64,
    /// Frames rejected for a non-finite or far-off pose (a glitching sensor: counted, not a
    /// run error).
    #[serde(default)]
    pub frames_implausible: u64,
    /// Frames ignored for a sequence number far ahead of the expected one.
    #[serde(default)]
    pub frames_out_of_window: u64,
    /// Frames before a histogram and calibration were in, never scanned (rangers).
    pub frames_waiting: u64,
    /// Frames before the model that were kept and scanned once it came (rangers, real time).
    #[serde(default)]
    pub frames_scanned_late: u64,
    /// Scans published (all instances: the robot's outbox count, `outbox`).
    pub scans_published: u64,
    /// Scans a restarted service sent again from its outbox (the aggregator refuses the ones
    /// it has as duplicates).
    #[serde(default)]
    pub outbox_replayed: u64,
    /// Times a ranger asked the trainer again for its latest model, after the trainer's
    /// liveliness came back (a restart, or a link cut longer than the lease).
    #[serde(default)]
    pub histogram_refetches: u64,
    /// Scans the aggregator merged.
    pub scans_merged: u64,
    /// Histogram version of the first scan / at the end.
    pub histogram_versions: (u64, u64),
    /// Histogram updates applied (rangers) or published (trainer: increments + full).
    pub histogram_updates: u64,
    /// Frame stamp to merged, milliseconds.
    pub latency_ms: LatencyMs,
    /// Latency per stage and CPU (`stages`).
    #[serde(default)]
    pub stages: fleet::stages::Stages,
    /// A ranger's colour response estimated from its own floor, in use at the end.
    #[serde(default)]
    pub colour_estimate: Option<rangefinder::response_estimate::ResponseEstimate>,
    /// A ranger's competence over time and its scans sent untrusted (its last instance's).
    #[serde(default)]
    pub competence: fleet::competence::CompetenceTrace,
    /// What the fleet's map taught a ranger (its last instance's; `None`: off).
    #[serde(default)]
    pub map_teaching: Option<service_cores::ranger::MapTeachingCounts>,
    /// The aggregator's cost per scan of this robot, milliseconds.
    #[serde(default)]
    pub merge_cost_ms: LatencyMs,
    /// The pose graph's loop closures for this robot (`pose_graph` only).
    #[serde(default)]
    pub closures: mapping::ClosureCounts,
    /// Trajectory error of the aggregator's localisation (after the run, simulation only).
    pub trajectory: Option<TrajectoryMetrics>,
    /// Its own map against the truth (after the run, simulation only).
    pub map: Option<MapMetrics>,
    /// Whether a fault was injected (its frame and scan counts then add two instances, the
    /// killed one's from its last status file, up to 200 ms old).
    pub restarted: bool,
}

/// The whole run.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    /// World name.
    pub world: String,
    /// Fleet name.
    pub fleet: String,
    /// Localisation mode.
    pub localisation: String,
    /// Pacing.
    pub pacing: String,
    /// Wall time of the run, seconds.
    pub wall_s: f64,
    /// Simulated time, seconds.
    pub sim_s: f64,
    /// Per robot.
    pub robots: Vec<RobotSummary>,
    /// Scans published, all robots.
    pub scans_published: u64,
    /// Scans merged, all robots.
    pub scans_merged: u64,
    /// Every robot had every published scan merged (restarted ones too: their outbox counts
    /// every instance's scans).
    pub no_scan_lost: bool,
    /// Published but not merged, over every robot.
    #[serde(default)]
    pub scans_lost: u64,
    /// Merged beyond what the robot's own services published (scans from outside the run on a
    /// fleet robot's key: forged, or a second publisher), over every robot.
    #[serde(default)]
    pub unexpected_extra: u64,
    /// Scans the last aggregator instance replayed from its log at start (after a restart).
    #[serde(default)]
    pub aggregator_replayed: u64,
    /// Milliseconds that restart took (the snapshot restored and the log after it replayed).
    #[serde(default)]
    pub aggregator_replay_ms: u64,
    /// Scans the last aggregator instance restored from its newest snapshot at start.
    #[serde(default)]
    pub aggregator_restored_from_snapshot: u64,
    /// Snapshots the last aggregator instance wrote (the scan log compacted).
    #[serde(default)]
    pub aggregator_compactions: u64,
    /// Scans the aggregator refused, by reason (`service_cores::admission`).
    #[serde(default)]
    pub refused_by_reason: BTreeMap<String, u64>,
    /// Scans the aggregator refused, by the robot of their key (robots outside the fleet too).
    #[serde(default)]
    pub refused_by_robot: BTreeMap<String, u64>,
    /// Frame stamp to merged over all scans, milliseconds.
    pub latency_ms: LatencyMs,
    /// The aggregator's cost per scan (localise + merge), milliseconds.
    pub merge_cost_ms: LatencyMs,
    /// The aggregator's CPU time, seconds.
    #[serde(default)]
    pub aggregator_cpu_s: f64,
    /// The aggregator's resident memory at the end and at its peak, bytes.
    #[serde(default)]
    pub aggregator_rss_bytes: u64,
    /// See [`Self::aggregator_rss_bytes`].
    #[serde(default)]
    pub aggregator_peak_rss_bytes: u64,
    /// Times the maps were redrawn from pose-graph-corrected poses.
    #[serde(default)]
    pub map_redraws: u64,
    /// The merged map against the truth (after the run, simulation only; in a world with
    /// movers, against what never moves).
    pub merged_map: Option<MapMetrics>,
    /// A world with movers (issue 33): the merged map against what stands at the end, and its
    /// ghost cells.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moving_world: Option<mapping::ghosts::MovingWorldMetrics>,
    /// Messages that failed to decode at the aggregator.
    pub decode_rejected: u64,
    /// Liveliness joins and leaves seen by the aggregator: (id, ms since its start).
    pub joined: Vec<(String, u64)>,
    /// Liveliness leaves.
    pub left: Vec<(String, u64)>,
    /// Injected faults.
    pub restarts: Vec<Restart>,
    /// Configuration errors: the first refusal of each robot's scans by the aggregator (e.g.
    /// no ground truth under `localisation = ground_truth`) and robots with rejected frames.
    /// `omnirange run` fails if any.
    #[serde(default)]
    pub errors: Vec<fleet::aggregator::RobotError>,
    /// The run was interrupted (Ctrl-C / SIGTERM): the figures cover what it did until then.
    pub interrupted: bool,
    /// The plots drawn beside the summary (file name, caption), linked from `summary.md`.
    #[serde(default)]
    pub plots: Vec<(String, String)>,
    /// Services of an interrupted run without a report (never started, or a report that could
    /// not be read); their figures come from their last status file, or are zero.
    pub missing_reports: Vec<String>,
}

/// The first of `run_dirs` (one per host of a multi-host fleet) that holds `file`, else the
/// first folder.
fn find_in(run_dirs: &[PathBuf], file: &str) -> PathBuf {
    run_dirs
        .iter()
        .map(|d| d.join(file))
        .find(|p| p.exists())
        .unwrap_or_else(|| run_dirs.first().map_or_else(|| PathBuf::from(file), |d| d.join(file)))
}

/// Frames the driver of `robot` has published so far (from its status file).
pub fn driver_frames(run_dir: &Path, robot: &str) -> u64 {
    read_json::<SimReport>(&run_dir.join(format!("sim-{robot}.status.json"))).map_or(0, |r| r.frames_published)
}

/// Scans of `robot` merged so far (from the aggregator's status file).
pub fn merged_of(run_dir: &Path, robot: &str) -> u64 {
    read_json::<AggregatorReport>(&run_dir.join("aggregator.status.json"))
        .ok()
        .and_then(|r| r.merged_by_robot.get(robot).copied())
        .unwrap_or(0)
}

/// Scans a robot published over every instance: its outbox's count, or (a report without
/// one) this instance's plus the killed instances' last statuses.
/// A robot's scans published over every instance: the outbox's count, or what the instances'
/// reports counted if that is more (an outbox lost with its disk restarts its count; the
/// scans it held are then lost, and must show as lost, not as never published).
fn published_total(outbox_total: u64, counted: u64) -> u64 {
    outbox_total.max(counted)
}

/// Scans the aggregator has merged or refused so far, every robot (from its status file).
pub fn scans_handled(run_dir: &Path) -> u64 {
    read_json::<AggregatorReport>(&run_dir.join("aggregator.status.json"))
        .map_or(0, |r| r.scans_merged + r.scans_refused + r.decode_rejected)
}

/// Reads `name`'s report. In a partial summary a missing report falls back to the service's
/// last status file, then to zeros, and is listed in `missing`; otherwise it is an error.
fn report_of<T: serde::de::DeserializeOwned + Default>(
    run_dirs: &[PathBuf],
    name: &str,
    partial: bool,
    missing: &mut Vec<String>,
) -> Result<T> {
    match read_json(&find_in(run_dirs, &format!("{name}.report.json"))) {
        Ok(report) => Ok(report),
        Err(e) if partial => {
            tracing::warn!(service = name, error = %e, "no report: using its last status");
            missing.push(name.to_owned());
            Ok(read_json(&find_in(run_dirs, &format!("{name}.status.json"))).unwrap_or_default())
        }
        Err(e) => Err(e.into()),
    }
}

/// Builds the summary from the reports in `run_dirs` (one folder on one host; one per host,
/// copied together, for a fleet across hosts: each report is taken from the first folder
/// that has it). `interrupted`: a partial summary, see [`Summary::missing_reports`].
pub fn build_summary(
    scenario: &Scenario,
    run_dirs: &[PathBuf],
    wall_s: f64,
    restarts: Vec<Restart>,
    interrupted: bool,
    external_cameras: &[String],
) -> Result<Summary> {
    let mut missing = Vec::new();
    let agg: AggregatorReport = report_of(run_dirs, "aggregator", interrupted, &mut missing)?;
    let mut robots = Vec::new();
    let mut sim_s: f64 = 0.0;
    for r in &scenario.robots {
        let external = external_cameras.contains(&r.id);
        let sim: SimReport = if external {
            SimReport::default()
        } else {
            report_of(run_dirs, &format!("sim-{}", r.id), interrupted, &mut missing)?
        };
        sim_s = sim_s.max(sim.sim_time_s);
        // Every killed instance of this robot's service (a chaos run may kill one twice).
        let killed: Vec<&Restart> = restarts
            .iter()
            .filter(|x| x.service == fleet::robot_service(r.role, &r.id))
            .collect();
        let restart = killed.first().copied();
        let used_before: u64 = killed.iter().map(|x| x.frames_used_before).sum();
        let published_before: u64 = killed.iter().map(|x| x.scans_published_before).sum();
        let mut s = RobotSummary {
            robot_id: r.id.clone(),
            frames_published: sim.frames_published,
            achieved_fps: sim.achieved_fps,
            render_ms_mean: sim.render_ms_mean,
            restarted: restart.is_some(),
            stages: fleet::stages::Stages {
                capture_to_shm_ms: sim.capture_to_shm_ms,
                driver_cpu_s: sim.cpu_s,
                ..Default::default()
            },
            external_camera: external,
            ..RobotSummary::default()
        };
        match r.role {
            Role::Trainer => {
                let t: TrainerReport = report_of(run_dirs, &format!("trainer-{}", r.id), interrupted, &mut missing)?;
                s.role = "trainer".into();
                s.camera_model_id = t.camera_model_id;
                s.frames_used = t.feed.frames_used + used_before;
                s.frames_dropped = t.feed.frames_dropped;
                s.frames_rejected = t.feed.frames_rejected;
                s.frames_implausible = t.feed.frames_implausible;
                s.frames_out_of_window = t.feed.frames_out_of_window;
                s.scans_published =
                    published_total(t.outbox.scans_published_total, t.scans_published + published_before);
                s.outbox_replayed = t.outbox.outbox_replayed;
                s.stages.service_cpu_s = t.cpu_s;
                s.histogram_versions = (t.first_histogram_version, t.histogram_version);
                s.histogram_updates = t.increments_published + t.full_published;
                s.calibration_version = t.calibration_version;
            }
            Role::Ranger => {
                let g: RangerReport = report_of(run_dirs, &format!("ranger-{}", r.id), interrupted, &mut missing)?;
                s.role = "ranger".into();
                s.camera_model_id = g.camera_model_id;
                s.calibration = g.calibration;
                s.max_range_radius_px = g.max_range_radius_px;
                s.calibration_version = g.calibration_version;
                s.frames_used = g.feed.frames_used + used_before;
                s.frames_dropped = g.feed.frames_dropped;
                s.frames_rejected = g.feed.frames_rejected;
                s.frames_implausible = g.feed.frames_implausible;
                s.frames_out_of_window = g.feed.frames_out_of_window;
                s.frames_waiting = g.frames_waiting;
                s.frames_scanned_late = g.frames_scanned_late;
                s.scans_published =
                    published_total(g.outbox.scans_published_total, g.scans_published + published_before);
                s.outbox_replayed = g.outbox.outbox_replayed;
                s.histogram_refetches = g.refetches;
                s.colour_estimate = g.colour_estimate;
                s.competence = g.competence.clone();
                s.map_teaching = g.map_teaching;
                s.stages.capture_to_received_ms = g.capture_to_received_ms;
                s.stages.received_to_published_ms = g.received_to_published_ms;
                s.stages.service_cpu_s = g.cpu_s;
                if g.scans_published > 1 && g.cpu_s_at_first_scan > 0.0 {
                    s.stages.service_cpu_ms_per_scan =
                        1e3 * (g.cpu_s - g.cpu_s_at_first_scan) / (g.scans_published - 1) as f64;
                }
                s.histogram_versions = (g.first_histogram_version, g.last_histogram_version);
                s.histogram_updates = g.histogram_updates;
            }
        }
        if external {
            // No driver of ours: what its service saw (received, or skipped by sequence number).
            s.frames_published = s.frames_used + s.frames_rejected + s.frames_implausible + s.frames_dropped;
        }
        if let Some(m) = agg.robots.iter().find(|m| m.robot_id == r.id) {
            s.scans_merged = m.merged;
            s.latency_ms = m.latency_ms;
            s.merge_cost_ms = m.merge_cost_ms;
            s.stages.published_to_merged_ms = m.published_to_merged_ms;
            s.stages.received_to_merged_ms = m.received_to_merged_ms;
            s.closures = m.closures;
        }
        robots.push(s);
    }
    let mut errors = agg.errors;
    for r in robots.iter().filter(|r| r.frames_rejected > 0) {
        // A camera driver whose frames do not match the camera is a defect to fix, not noise.
        errors.push(fleet::aggregator::RobotError {
            robot_id: r.robot_id.clone(),
            message: format!(
                "{} of its frames were rejected (header disagrees with the payload or the camera; \
                 the reason is in run/{}-{}.log)",
                r.frames_rejected, r.role, r.robot_id
            ),
        });
    }
    let fleet = &scenario.fleet;
    Ok(Summary {
        world: scenario.world.name.clone(),
        fleet: fleet.name.clone(),
        localisation: format!("{:?}", fleet.localisation),
        pacing: format!("{:?}", fleet.pacing),
        wall_s,
        sim_s,
        scans_published: robots.iter().map(|r| r.scans_published).sum(),
        scans_merged: robots.iter().map(|r| r.scans_merged).sum(),
        no_scan_lost: robots.iter().all(|r| r.scans_merged >= r.scans_published),
        scans_lost: robots
            .iter()
            .map(|r| r.scans_published.saturating_sub(r.scans_merged))
            .sum(),
        unexpected_extra: robots
            .iter()
            .map(|r| r.scans_merged.saturating_sub(r.scans_published))
            .sum(),
        aggregator_replayed: agg.replayed_from_log,
        aggregator_replay_ms: agg.replay_ms,
        aggregator_restored_from_snapshot: agg.restored_from_snapshot,
        aggregator_compactions: agg.compactions,
        refused_by_reason: agg.refused_by_reason.clone(),
        refused_by_robot: agg.refused_by_robot.clone(),
        robots,
        latency_ms: agg.latency_ms,
        merge_cost_ms: agg.merge_cost_ms,
        aggregator_cpu_s: agg.cpu_s,
        aggregator_rss_bytes: agg.rss_bytes,
        aggregator_peak_rss_bytes: agg.peak_rss_bytes,
        map_redraws: agg.map_redraws,
        merged_map: None,
        moving_world: None,
        decode_rejected: agg.decode_rejected,
        joined: agg.joined,
        left: agg.left,
        restarts,
        errors,
        interrupted,
        plots: Vec::new(),
        missing_reports: missing,
    })
}

impl Summary {
    /// Writes `summary.json` and `summary.md` into `out_dir`.
    pub fn write(&self, out_dir: &Path) -> Result<()> {
        std::fs::create_dir_all(out_dir).on_file(FileOp::Create, out_dir)?;
        let json = out_dir.join("summary.json");
        fleet::files::write_json(&json, self).on_file(FileOp::Write, &json)?;
        let md = out_dir.join("summary.md");
        fleet::files::write_atomic(&md, self.markdown().as_bytes()).on_file(FileOp::Write, &md)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_lost_outbox_does_not_hide_scans_published_before_it() {
        // The outbox counts every instance's scans, the reports' sum the same or fewer.
        assert_eq!(super::published_total(40, 38), 40);
        // An outbox lost with its disk starts again at the new instance's scans: the reports'
        // count (the killed instance's 30 and the new one's 8) shows the scans it held.
        assert_eq!(super::published_total(8, 38), 38);
        assert_eq!(super::published_total(0, 12), 12);
    }
}
