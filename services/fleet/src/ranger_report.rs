//! What a ranger did: its report, written at the end of the run and read by the summary.

use crate::feed::FeedCounts;

/// Where the ranger's calibration comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationSource {
    /// The trainer's, published for this camera model (the trainer has the same rig).
    Published,
    /// From this camera's own mirror model (no trainer shares the rig).
    Intrinsic,
}

/// What the ranger did.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct RangerReport {
    /// Robot id.
    pub robot_id: String,
    /// Its camera model id.
    pub camera_model_id: String,
    /// Calibration source.
    pub calibration: Option<CalibrationSource>,
    /// Frame feed counts.
    pub feed: FeedCounts,
    /// Frames that arrived before a histogram or a calibration and were never scanned.
    pub frames_waiting: u64,
    /// Frames that arrived before the model, were kept (the first [`FRAMES_KEPT_FOR_MODEL`](crate::ranger_service::FRAMES_KEPT_FOR_MODEL),
    /// real-time pacing) and scanned once it came; counted in `scans_published`, not in
    /// `frames_waiting` nor in the stage latencies (their wait is the model's, not the
    /// pipeline's; the aggregator's frame-to-merged latency does count it).
    #[serde(default)]
    pub frames_scanned_late: u64,
    /// Frames the rangefinder failed on.
    pub frames_failed: u64,
    /// Times a trainer's liveliness appeared and its latest model was asked for again.
    #[serde(default)]
    pub refetches: u64,
    /// Times no histogram had come for a while with a trainer alive, and its latest was asked
    /// for (`ranger_service`'s watchdog).
    #[serde(default)]
    pub histogram_watchdog_queries: u64,
    /// Times that answer was newer than the model in use, and the histogram subscription was
    /// declared again.
    #[serde(default)]
    pub histogram_resubscribes: u64,
    /// Scans published by this instance.
    pub scans_published: u64,
    /// Per frame scanned: capture stamp to the frame's receipt from shared memory (the
    /// driver's render or readout plus the wait in shared memory), milliseconds.
    #[serde(default)]
    pub capture_to_received_ms: crate::aggregator::LatencyMs,
    /// Per scan: receipt of its frame to its put on zenoh (scan + outbox + put), milliseconds.
    #[serde(default)]
    pub received_to_published_ms: crate::aggregator::LatencyMs,
    /// CPU time of this instance (user + system), seconds.
    #[serde(default)]
    pub cpu_s: f64,
    /// CPU time of this instance when it published its first scan (its start-up, the zenoh
    /// session and the wait for a model before it), seconds.
    #[serde(default)]
    pub cpu_s_at_first_scan: f64,
    /// The robot's outbox: scans published over every restart, sent again at start.
    #[serde(flatten)]
    pub outbox: crate::outbox::OutboxCounts,
    /// Histogram updates applied.
    pub histogram_updates: u64,
    /// Histogram updates refused (invalid or an increment before any full histogram).
    pub histogram_refused: u64,
    /// Calibrations refused (invalid, or a version out of bounds).
    #[serde(default)]
    pub calibration_refused: u64,
    /// Histogram updates and calibrations refused, by reason (`RangerError::reason`).
    #[serde(default)]
    pub models_refused_by_reason: std::collections::BTreeMap<String, u64>,
    /// Histogram version of the first scan published.
    pub first_histogram_version: u64,
    /// Histogram version at the end.
    pub last_histogram_version: u64,
    /// Image radius of the maximum range under the calibration in use, pixels.
    pub max_range_radius_px: Option<f64>,
    /// Calibration version in use at the end (0: its own, or none).
    pub calibration_version: u64,
    /// Milliseconds from start to the first histogram.
    pub first_histogram_after_ms: Option<u64>,
    /// Messages on our keys that did not decode (logged with key and reason).
    pub decode_rejected: u64,
    /// Pixels self-supervision learned from the robot's own path (0 when off).
    pub pixels_self_learned: u64,
    /// Frames self-supervision could not learn from.
    pub self_learn_failures: u64,
    /// The colour response estimated from the robot's own floor, in use at the end (`None`:
    /// off, or the identity kept).
    #[serde(default)]
    pub colour_estimate: Option<rangefinder::response_estimate::ResponseEstimate>,
    /// The competence of its scans over time and the scans whose hits went out untrusted.
    #[serde(default)]
    pub competence: crate::competence::CompetenceTrace,
    /// The aggregator's pose corrections taken (this robot's map pose), refused (another
    /// robot's, a stamp this robot never sent) and stale (older than the one in use).
    #[serde(default)]
    pub pose_corrections_taken: u64,
    /// See [`Self::pose_corrections_taken`].
    #[serde(default)]
    pub pose_corrections_refused: u64,
    /// See [`Self::pose_corrections_taken`].
    #[serde(default)]
    pub pose_corrections_stale: u64,
    /// How far the correction in use at the end moves the odometry's origin, metres.
    #[serde(default)]
    pub map_correction_offset_m: Option<f64>,
    /// What the fleet's map taught this camera (`None`: map teaching off).
    #[serde(default)]
    pub map_teaching: Option<service_cores::ranger::MapTeachingCounts>,
    /// Lock step: frames held until the aggregator's correction caught up (`fleet::map_feedback`).
    #[serde(default)]
    pub map_feedback: crate::map_feedback::FeedbackCounts,
}
