//! The aggregator's report (`run/aggregator.report.json`, its status file while it runs, and
//! the run summary's source): scans merged and refused, latencies and costs per robot.

use mapping::MatchCounts;
use proto::SensorKind;
use service_cores::aggregator::quantile;
use service_cores::durations::Durations;
use std::collections::BTreeMap;

/// Latency percentiles, milliseconds.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct LatencyMs {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl LatencyMs {
    /// The quantiles of `values` (nanoseconds; sorted in place), in milliseconds.
    pub fn of(values: &mut [u64]) -> Self {
        values.sort_unstable();
        let ms = |q| quantile(values, q) as f64 / 1e6;
        Self {
            p50: ms(0.5),
            p90: ms(0.9),
            p99: ms(0.99),
            max: ms(1.0),
        }
    }

    /// The quantiles of counted durations, in milliseconds (within 1 %, the largest exact).
    pub fn of_counted(values: &Durations) -> Self {
        let ms = |q| values.quantile_ns(q) / 1e6;
        Self {
            p50: ms(0.5),
            p90: ms(0.9),
            p99: ms(0.99),
            max: ms(1.0),
        }
    }
}

/// One robot in the aggregator's report.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RobotMerge {
    /// Robot id.
    pub robot_id: String,
    /// Sensor of its scans.
    pub sensor: SensorKind,
    /// Scans merged.
    pub merged: u64,
    /// Frame stamp to merged, milliseconds.
    pub latency_ms: LatencyMs,
    /// The aggregator's cost per scan of this robot (localise + merge), milliseconds.
    #[serde(default)]
    pub merge_cost_ms: LatencyMs,
    /// Its scan put on zenoh to merged (zenoh + wait + merge), milliseconds; scans with our
    /// timing attachment only (`transport::reliable::Timing`), live ones only (not replays).
    #[serde(default)]
    pub published_to_merged_ms: LatencyMs,
    /// Its frame out of shared memory to merged (scan + put + zenoh + merge), milliseconds.
    #[serde(default)]
    pub received_to_merged_ms: LatencyMs,
    /// Scan matching: matched, poor (seed kept), nothing to match.
    pub match_outcomes: MatchCounts,
    /// The pose graph's loop closures and optimisations (`pose_graph` only).
    #[serde(default)]
    pub closures: mapping::ClosureCounts,
    /// Scan points left out of matching since the aggregator started where this robot's own
    /// map saw the floor free and nothing stand (something that moved in, issue 33).
    #[serde(default)]
    pub points_moved_in: u64,
    /// Scan points left out of matching because they lay on another robot of the fleet, where
    /// that robot's own estimate puts it (whether its body is seen or not).
    #[serde(default)]
    pub points_on_robots: u64,
}

/// What the aggregator did.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct AggregatorReport {
    /// Scans merged (all robots).
    pub scans_merged: u64,
    /// Scans merged per robot (kept current while running).
    pub merged_by_robot: std::collections::BTreeMap<String, u64>,
    /// Scans decoded but refused (see `service_cores::admission`).
    pub scans_refused: u64,
    /// Scans replayed from the scan log at start (an earlier instance's).
    #[serde(default)]
    pub replayed_from_log: u64,
    /// Milliseconds the restart took: restoring the snapshot and replaying the log after it.
    #[serde(default)]
    pub replay_ms: u64,
    /// Scans restored from a snapshot at start (issue 29: the log compacted).
    #[serde(default)]
    pub restored_from_snapshot: u64,
    /// Snapshots that could not be used at start (moved aside; an older one was used).
    #[serde(default)]
    pub snapshots_quarantined: u64,
    /// Snapshots written (each lets the log segments before it go).
    #[serde(default)]
    pub compactions: u64,
    /// Snapshots that could not be written (the log kept every scan).
    #[serde(default)]
    pub compaction_errors: u64,
    /// The last snapshot's size, bytes.
    #[serde(default)]
    pub snapshot_bytes: u64,
    /// Trajectory rows taken out of memory once settled (appended to `trajectory_<id>.csv`).
    #[serde(default)]
    pub trajectory_rows_handed_off: u64,
    /// Settled trajectory rows a restart found missing from the files (handed off, not written).
    #[serde(default)]
    pub trajectory_rows_lost: u64,
    /// Map or trajectory writes that failed (said loudly; the next period tries again).
    #[serde(default)]
    pub map_write_errors: u64,
    /// Bytes of a torn log tail cut at start.
    #[serde(default)]
    pub log_cut_bytes: u64,
    /// Bytes of corrupt records in the middle of the scan log, moved to `scans.quarantine`.
    #[serde(default)]
    pub log_quarantined_bytes: u64,
    /// Scans the log could not take.
    #[serde(default)]
    pub log_errors: u64,
    /// Scans whose matching panicked (a bug; each merged by dead reckoning, see
    /// `MergePipeline::take_panicked`).
    #[serde(default)]
    pub merge_panics: u64,
    /// Map updates and snapshot replies that could not be sent (logged; the aggregator goes on).
    #[serde(default)]
    pub publish_errors: u64,
    /// Refused scans by reason (`unknown_robot`, `wrong_key`, `duplicate`, `out_of_order`,
    /// `no_ground_truth`, and the implausible: `outside_area`, `too_fast`, `from_the_future`,
    /// `range_past_sensor`, `too_many_beams`, `no_such_sensor`; `service_cores::plausibility`).
    #[serde(default)]
    pub refused_by_reason: BTreeMap<String, u64>,
    /// Refused scans by the robot of their key (at most 64 robots, the rest as `(others)`).
    #[serde(default)]
    pub refused_by_robot: BTreeMap<String, u64>,
    /// The first refusal of each robot's scans (a configuration error; at most 64).
    #[serde(default)]
    pub errors: Vec<RobotError>,
    /// Messages that did not decode (logged with key and reason).
    pub decode_rejected: u64,
    /// Per robot.
    pub robots: Vec<RobotMerge>,
    /// Liveliness: (id, milliseconds since start) of every join.
    pub joined: Vec<(String, u64)>,
    /// Liveliness: (id, milliseconds since start) of every leave.
    pub left: Vec<(String, u64)>,
    /// Joins and leaves past the first 4096, counted only (a flood must not grow the report).
    #[serde(default)]
    pub liveliness_events_not_kept: u64,
    /// The aggregator's resident memory at the end and at its peak, bytes (`/proc/self/status`
    /// VmRSS and VmHWM; 0 where there is none).
    #[serde(default)]
    pub rss_bytes: u64,
    /// See [`Self::rss_bytes`].
    #[serde(default)]
    pub peak_rss_bytes: u64,
    /// `MapUpdate`s published.
    pub map_updates_published: u64,
    /// `MapChanges` published (issue 33).
    #[serde(default)]
    pub map_changes_published: u64,
    /// Cells that flipped between free and occupied, in them.
    #[serde(default)]
    pub map_cells_changed: u64,
    /// Cells of the merged map as it is drawn now whose evidence a laser dropped: it had hit
    /// them solidly, then saw through them twice in a row (something left; issue 33).
    #[serde(default)]
    pub laser_dropped_cells: u64,
    /// The same, dropped by cameras: cells cameras had hit solidly and then saw through twice
    /// in a row.
    #[serde(default)]
    pub camera_dropped_cells: u64,
    /// What `map/changes` named, gathered into objects (`service_cores::change_objects`): the
    /// `MAX_REPORTED_OBJECTS` (256) largest so far, each as it stood when it last grew (one merged
    /// into another stays as it was then, inside the other's box).
    #[serde(default)]
    pub changed_objects: Vec<service_cores::change_objects::ChangedObject>,
    /// Objects named so far (the list keeps only the largest).
    #[serde(default)]
    pub changed_objects_named: u64,
    /// `PoseCorrection`s published (one per robot per update period it had scans merged in).
    #[serde(default)]
    pub pose_corrections_published: u64,
    /// `MapSnapshot` queries answered.
    pub snapshots_served: u64,
    /// Map file sets written.
    pub map_writes: u64,
    /// Frame stamp to merged over all scans, milliseconds.
    pub latency_ms: LatencyMs,
    /// The aggregator's own cost per scan (localise + merge into both maps), milliseconds.
    #[serde(default)]
    pub merge_cost_ms: LatencyMs,
    /// Times the maps were redrawn from pose-graph-corrected poses (`pose_graph` only).
    #[serde(default)]
    pub map_redraws: u64,
    /// CPU time (user + system), seconds (at the end).
    #[serde(default)]
    pub cpu_s: f64,
}

/// Why a robot's scans were refused (its first refusal).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RobotError {
    /// Robot (from the key).
    pub robot_id: String,
    /// What was wrong and what to do.
    pub message: String,
}

/// Changed objects the report keeps, at most (the largest; `changed_objects_named` counts all).
pub const MAX_REPORTED_OBJECTS: usize = 256;

impl AggregatorReport {
    /// Takes the objects `map/changes` named in one update (new, or grown since: each
    /// replaces its earlier self), keeping the `MAX_REPORTED_OBJECTS` largest.
    pub fn name_changed_objects(&mut self, named: Vec<service_cores::change_objects::ChangedObject>) {
        for object in named {
            match self.changed_objects.iter_mut().find(|o| o.id == object.id) {
                Some(kept) => *kept = object,
                None => {
                    self.changed_objects_named += 1;
                    self.changed_objects.push(object);
                }
            }
        }
        if self.changed_objects.len() > MAX_REPORTED_OBJECTS {
            self.changed_objects.sort_by_key(|o| std::cmp::Reverse(o.cells));
            self.changed_objects.truncate(MAX_REPORTED_OBJECTS);
            self.changed_objects.sort_by_key(|o| o.id);
        }
    }
}
