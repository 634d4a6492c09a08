//! The ranger service of a camera-only robot: the trainer's histogram (and, for the trainer's
//! camera model, its calibration) over zenoh, frames over iceoryx2, the rangefinder run on
//! each frame where it lies in shared memory, `RangeScan`s out over zenoh. Until it has a
//! histogram and a calibration it publishes nothing and says so.

use crate::Shutdown;
use crate::feed::{FeedCounts, FrameFeed};
use crate::session::{ReportDir, ZenohSetup};
use anyhow::Result;
use proto::{CameraCalibration, HistogramUpdate, keys};
use ranger::{RangerCore, Waiting};
use std::time::{Duration, Instant};
use transport::{DecodeStats, publish, query, try_receive};
use world::Scenario;

/// Where the ranger's calibration comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationSource {
    /// The trainer's, published for this camera model (the trainer has the same rig).
    Published,
    /// From this camera's own mirror model (no trainer shares the rig).
    Intrinsic,
}

/// The ranger's configuration.
#[derive(Debug, Clone)]
pub struct RangerConfig {
    /// The scenario (robot, camera, rangefinder and fleet settings).
    pub scenario: Scenario,
    /// This robot.
    pub robot_id: String,
    /// Calibration source.
    pub calibration: CalibrationSource,
    /// iceoryx2 file prefix.
    pub iox_prefix: String,
    /// iceoryx2 configuration file, if any.
    pub iox_config: Option<std::path::PathBuf>,
    /// zenoh.
    pub zenoh: ZenohSetup,
    /// Status and report files.
    pub report: ReportDir,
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
    /// Frames that arrived before a histogram or a calibration (no scan).
    pub frames_waiting: u64,
    /// Frames the rangefinder failed on.
    pub frames_failed: u64,
    /// Scans published.
    pub scans_published: u64,
    /// Histogram updates applied.
    pub histogram_updates: u64,
    /// Histogram updates refused (invalid or an increment before any full histogram).
    pub histogram_refused: u64,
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
}

/// Runs the ranger until `shutdown` (then drains the frames already delivered).
pub fn run(config: RangerConfig, shutdown: &Shutdown) -> Result<RangerReport> {
    crate::service_runtime()?.block_on(run_async(config, shutdown))
}

fn apply_histogram(core: &mut RangerCore, update: &HistogramUpdate, report: &mut RangerReport, started: Instant) {
    match core.on_histogram(update) {
        Ok(()) => {
            report.histogram_updates += 1;
            report.last_histogram_version = core.histogram_version();
            if report.first_histogram_after_ms.is_none() && core.histogram_version() > 0 {
                report.first_histogram_after_ms = Some(started.elapsed().as_millis() as u64);
                tracing::info!(version = core.histogram_version(), "first histogram");
            }
        }
        Err(e) => {
            report.histogram_refused += 1;
            tracing::warn!(error = %e, "histogram update refused");
        }
    }
}

fn apply_calibration(core: &mut RangerCore, calibration: &CameraCalibration) {
    match core.on_calibration(calibration) {
        Ok(true) => tracing::info!(
            camera = %calibration.camera_model_id,
            version = calibration.version,
            max_range_radius_px = ?core.max_range_radius_px(),
            "calibration in use"
        ),
        Ok(false) => tracing::debug!(version = calibration.version, "older or repeated calibration ignored"),
        Err(e) => tracing::error!(error = %e, "calibration refused"),
    }
}

async fn run_async(config: RangerConfig, shutdown: &Shutdown) -> Result<RangerReport> {
    let started = Instant::now();
    let s = &config.scenario;
    let fleet = s.fleet.name.clone();
    let (camera, camera_model_id) = crate::robot_camera(s, &config.robot_id)?;
    let g = camera.geometry;
    let mut core = RangerCore::new(&config.robot_id, g, eval::accuracy::scanner_params(&s.rangefinder));
    let mut report = RangerReport {
        robot_id: config.robot_id.clone(),
        camera_model_id: camera_model_id.clone(),
        calibration: Some(config.calibration),
        ..RangerReport::default()
    };
    if config.calibration == CalibrationSource::Intrinsic {
        let model = ranger::intrinsic_range_model(&camera, s.rangefinder.max_range_m)?;
        apply_calibration(
            &mut core,
            &CameraCalibration {
                fleet: fleet.clone(),
                camera_model_id: camera_model_id.clone(),
                version: 0,
                range_model: ranger::convert::wire_of(&model),
            },
        );
    }
    let (session, listen) = config.zenoh.open_listening().await?;
    let _token = crate::session::declare_alive(&session, &fleet, &config.robot_id).await?;
    let zerr = |what: &str, e: zenoh::Error| anyhow::anyhow!("{what}: {e}");
    let hist_key = keys::histogram(&fleet);
    let cal_key = keys::calibration(&fleet, &camera_model_id);
    let hist_sub = session
        .declare_subscriber(&hist_key)
        .await
        .map_err(|e| zerr("subscribe", e))?;
    let cal_sub = session
        .declare_subscriber(&cal_key)
        .await
        .map_err(|e| zerr("subscribe", e))?;
    let stats = DecodeStats::default();
    // Late joiner: ask the trainer's queryables for what it has published so far.
    if let Some(update) = query::<HistogramUpdate>(&session, &hist_key, Duration::from_secs(1), &stats).await? {
        apply_histogram(&mut core, &update, &mut report, started);
    }
    if config.calibration == CalibrationSource::Published
        && let Some(c) = query::<CameraCalibration>(&session, &cal_key, Duration::from_secs(1), &stats).await?
    {
        apply_calibration(&mut core, &c);
    }
    let bus = crate::session::frame_bus(&config.iox_prefix, config.iox_config.as_deref())?;
    let mut feed = FrameFeed::open(&bus, &fleet, &config.robot_id, g.width_px, g.height_px)?;
    config.report.mark_ready(&listen)?;
    tracing::info!(robot = %config.robot_id, camera = %camera_model_id, calibration = ?config.calibration, "ranger ready");
    let scan_key = keys::scan(&fleet, &config.robot_id);
    let hold_frames = s.fleet.pacing == world::scenario::Pacing::LockStep;
    let mut said_waiting = None;
    let mut last_status = Instant::now();
    let mut idle_after_shutdown = 0;
    loop {
        if last_status.elapsed() > Duration::from_millis(200) {
            config.report.status(&report);
            last_status = Instant::now();
        }
        while let Some((_, update)) = try_receive::<HistogramUpdate>(&hist_sub, &stats)? {
            apply_histogram(&mut core, &update, &mut report, started);
        }
        while let Some((_, c)) = try_receive::<CameraCalibration>(&cal_sub, &stats)? {
            if config.calibration == CalibrationSource::Published {
                apply_calibration(&mut core, &c);
            }
        }
        report.decode_rejected = stats.rejected();
        report.max_range_radius_px = core.max_range_radius_px();
        report.calibration_version = core.calibration_version();
        let waiting = core.waiting_for();
        if hold_frames && waiting.is_some() {
            // Lock step: leave the frame in shared memory, unacknowledged, so the simulator waits
            // for the histogram and calibration instead of running the route unseen.
            if said_waiting != waiting {
                tracing::info!(
                    ?waiting,
                    "holding frames until the trainer's histogram and calibration arrive"
                );
                said_waiting = waiting;
            }
            if shutdown.is_set() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
            continue;
        }
        let polled = feed.poll(|header, pixels| core.scan_frame(header, pixels))?;
        report.feed = feed.counts;
        match polled {
            Some((_, Ok(Some(scan)))) => {
                if report.scans_published == 0 {
                    report.first_histogram_version = scan.histogram_version;
                }
                publish(&session, &scan_key, &scan).await?;
                report.scans_published += 1;
            }
            Some((header, Ok(None))) => {
                report.frames_waiting += 1;
                if said_waiting != waiting {
                    let what = match waiting {
                        Some(Waiting::Histogram) => "a histogram from the trainer",
                        _ => "a calibration for this camera",
                    };
                    tracing::info!(frame = header.seq, "waiting for {what}: publishing no scans yet");
                    said_waiting = waiting;
                }
            }
            Some((header, Err(e))) => {
                report.frames_failed += 1;
                tracing::error!(frame = header.seq, error = %e, "rangefinder failed on a frame");
            }
            None => {
                if crate::feed::drained(&mut idle_after_shutdown, shutdown) {
                    break;
                }
                tokio::time::sleep(Duration::from_micros(500)).await;
            }
        }
    }
    report.last_histogram_version = core.histogram_version();
    config.report.status(&report);
    config.report.report(&report);
    tracing::info!(report = ?report, "ranger stopped");
    session.close().await.map_err(|e| zerr("closing the session", e))?;
    Ok(report)
}
