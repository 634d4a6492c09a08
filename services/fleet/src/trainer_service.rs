//! The trainer service: reads its robot's frames and laser sweeps over iceoryx2, trains the
//! colour histogram and calibrates its camera ([`ranger::TrainerCore`]), and publishes over
//! zenoh: histogram updates (the first and every few in full), the calibration of its camera
//! model, and its laser sweeps as `RangeScan`s for the map. Queryables answer late joiners
//! with the latest full histogram and the calibration.

use crate::Shutdown;
use crate::feed::{FeedCounts, FrameFeed};
use crate::session::{ReportDir, ZenohSetup};
use anyhow::Result;
use proto::{LaserHeader, Pose2D, SensorKind, keys};
use rangefinder::LaserScanView;
use ranger::{TrainerCore, TrainerOutput, TrainerSettings};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use transport::{LaserSubscriber, publish};
use world::Scenario;
use zenoh::Session;

/// The trainer's configuration.
#[derive(Debug, Clone)]
pub struct TrainerConfig {
    /// The scenario (robot, camera, rangefinder and fleet settings).
    pub scenario: Scenario,
    /// This robot.
    pub robot_id: String,
    /// iceoryx2 file prefix.
    pub iox_prefix: String,
    /// iceoryx2 configuration file, if any.
    pub iox_config: Option<std::path::PathBuf>,
    /// zenoh.
    pub zenoh: ZenohSetup,
    /// Status and report files.
    pub report: ReportDir,
}

/// What the trainer did.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct TrainerReport {
    /// Robot id.
    pub robot_id: String,
    /// Its camera model id.
    pub camera_model_id: String,
    /// Frame feed counts.
    pub feed: FeedCounts,
    /// Frames with no laser sweep of the same instant (not trained on).
    pub frames_without_laser: u64,
    /// Laser sweeps rejected (header disagrees with payload).
    pub lasers_rejected: u64,
    /// Histogram version first published (after the warm-up).
    pub first_histogram_version: u64,
    /// Histogram version at the end.
    pub histogram_version: u64,
    /// Histogram increments published.
    pub increments_published: u64,
    /// Full histograms published.
    pub full_published: u64,
    /// Calibrations published (the first fit and every re-fit).
    pub calibrations_published: u64,
    /// Version of the last calibration published.
    pub calibration_version: u64,
    /// Calibration fits that failed (too few samples, say); training went on.
    pub calibration_failures: u64,
    /// Laser scans published to the map.
    pub scans_published: u64,
    /// Queries answered (late joiners).
    pub queries_answered: u64,
}

/// Runs the trainer until `shutdown` (then drains the frames already delivered).
pub fn run(config: TrainerConfig, shutdown: &Shutdown) -> Result<TrainerReport> {
    crate::service_runtime()?.block_on(run_async(config, shutdown))
}

struct Trainer {
    fleet: String,
    robot_id: String,
    core: TrainerCore,
    session: Session,
    report: TrainerReport,
}

impl Trainer {
    async fn publish_output(&mut self, out: TrainerOutput) -> Result<()> {
        if let Some(e) = &out.calibration_error {
            self.report.calibration_failures += 1;
            tracing::warn!(error = %e, "calibration fit failed: keeping the one in use, trying again later");
        }
        let hist_key = keys::histogram(&self.fleet);
        if let Some(increment) = &out.increment {
            publish(&self.session, &hist_key, increment).await?;
            self.report.increments_published += 1;
        }
        if let Some(full) = &out.full {
            if self.report.full_published == 0 {
                self.report.first_histogram_version = full.version;
            }
            publish(&self.session, &hist_key, full).await?;
            self.report.full_published += 1;
        }
        if let Some(calibration) = &out.calibration {
            let key = keys::calibration(&self.fleet, &calibration.camera_model_id);
            publish(&self.session, &key, calibration).await?;
            self.report.calibrations_published += 1;
            self.report.calibration_version = calibration.version;
            tracing::info!(key, version = calibration.version, "calibration published");
        }
        self.report.histogram_version = self.core.histogram().version();
        Ok(())
    }

    async fn publish_laser(&mut self, header: &LaserHeader, ranges_m: &[f64]) -> Result<()> {
        let pose = |p: [f64; 3]| Pose2D {
            x_m: p[0],
            y_m: p[1],
            yaw_rad: p[2],
        };
        let truth = header.ground_truth_pose;
        let scan = proto::RangeScan {
            robot_id: self.robot_id.clone(),
            seq: self.report.scans_published,
            stamp_ns: header.stamp_ns,
            sensor: SensorKind::Laser,
            bearings_rad: (0..ranges_m.len())
                .map(|i| (header.angle_min_rad + i as f64 * header.angle_increment_rad) as f32)
                .collect(),
            ranges_m: ranges_m.iter().map(|&r| r as f32).collect(),
            flags: ranges_m
                .iter()
                .map(|&r| {
                    if r < header.max_range_m {
                        proto::messages::FLAG_HIT
                    } else {
                        proto::messages::FLAG_MAX
                    }
                })
                .collect(),
            odometry_pose: pose(header.odometry_pose),
            ground_truth_pose: truth.iter().all(|v| v.is_finite()).then(|| pose(truth)),
            histogram_version: self.core.histogram().version(),
            calibration_version: 0,
            frame_seq: header.seq,
        };
        publish(&self.session, &keys::scan(&self.fleet, &self.robot_id), &scan).await?;
        self.report.scans_published += 1;
        Ok(())
    }
}

type QueryableOf = zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>;

/// Answers waiting queries with the message `latest` builds (built only when a query waits,
/// and only if there is one yet).
pub(crate) async fn answer<M: proto::Message>(
    queryable: &QueryableOf,
    latest: impl FnOnce() -> Option<M>,
) -> Result<u64> {
    let Ok(Some(first)) = queryable.try_recv() else {
        return Ok(0);
    };
    let Some(message) = latest() else {
        return Ok(0); // dropping the queries ends them with no reply
    };
    let bytes = proto::encode(&message)?;
    let mut answered = 0;
    let mut next = Some(first);
    while let Some(query) = next {
        query
            .reply(query.key_expr().clone(), bytes.clone())
            .await
            .map_err(|e| anyhow::anyhow!("reply to {}: {e}", query.key_expr()))?;
        answered += 1;
        next = queryable.try_recv().ok().flatten();
    }
    Ok(answered)
}

async fn run_async(config: TrainerConfig, shutdown: &Shutdown) -> Result<TrainerReport> {
    let s = &config.scenario;
    let fleet = s.fleet.name.clone();
    let (camera, camera_model_id) = crate::robot_camera(s, &config.robot_id)?;
    let r = &s.rangefinder;
    let settings = TrainerSettings {
        fleet: fleet.clone(),
        trainer_id: config.robot_id.clone(),
        camera_model_id: camera_model_id.clone(),
        bins_per_channel: r.bins_per_channel,
        theta: r.probability_threshold,
        margin_m: r.training_margin_m,
        scanner: eval::accuracy::scanner_params(r),
        full_every: s.fleet.full_histogram_every,
        warmup_frames: s.fleet.warmup_frames,
        calibration_frames: s.fleet.calibration_frames,
        recalibrate_every: s.fleet.recalibrate_every_frames,
    };
    let core = TrainerCore::new(settings, camera)?;
    let (session, listen) = config.zenoh.open_listening().await?;
    let _token = crate::session::declare_alive(&session, &fleet, &config.robot_id).await?;
    let hist_queryable = session
        .declare_queryable(keys::histogram(&fleet))
        .await
        .map_err(|e| anyhow::anyhow!("histogram queryable: {e}"))?;
    let cal_queryable = session
        .declare_queryable(keys::calibration(&fleet, &camera_model_id))
        .await
        .map_err(|e| anyhow::anyhow!("calibration queryable: {e}"))?;
    let g = camera.geometry;
    let bus = crate::session::frame_bus(&config.iox_prefix, config.iox_config.as_deref())?;
    let mut lasers = LaserSubscriber::open(&bus, &fleet, &config.robot_id)?;
    let mut feed = FrameFeed::open(&bus, &fleet, &config.robot_id, g.width_px, g.height_px)?;
    let mut trainer = Trainer {
        fleet,
        robot_id: config.robot_id.clone(),
        core,
        session,
        report: TrainerReport {
            robot_id: config.robot_id.clone(),
            camera_model_id,
            ..TrainerReport::default()
        },
    };
    config.report.mark_ready(&listen)?;
    tracing::info!(robot = %config.robot_id, "trainer ready");
    let mut pending: BTreeMap<u64, (LaserHeader, Vec<f64>)> = BTreeMap::new();
    let mut last_status = Instant::now();
    let mut idle_after_shutdown = 0;
    loop {
        let core = &trainer.core;
        let answered = answer(&hist_queryable, || core.latest_full()).await?
            + answer(&cal_queryable, || core.calibration().cloned()).await?;
        trainer.report.queries_answered += answered;
        loop {
            match lasers.try_receive() {
                Ok(Some((header, ranges))) => {
                    pending.insert(header.seq, (header, ranges));
                }
                Ok(None) => break,
                Err(e) => tracing::error!(error = %e, "rejected a laser sweep"),
            }
        }
        trainer.report.lasers_rejected = lasers.rejected;
        let core = &mut trainer.core;
        let polled = feed.poll(|header, pixels| {
            let (laser_header, ranges) = pending.remove(&header.seq)?;
            let view = LaserScanView {
                angle_min_rad: laser_header.angle_min_rad,
                angle_increment_rad: laser_header.angle_increment_rad,
                ranges_m: &ranges,
                max_range_m: laser_header.max_range_m,
            };
            Some((core.on_frame(pixels, &view), laser_header, ranges))
        })?;
        trainer.report.feed = feed.counts;
        match polled {
            Some((header, Some((output, laser_header, ranges)))) => {
                pending.retain(|&seq, _| seq > header.seq);
                match output {
                    Ok(out) => trainer.publish_output(out).await?,
                    Err(e) => tracing::error!(frame = header.seq, error = %e, "training on a frame failed"),
                }
                trainer.publish_laser(&laser_header, &ranges).await?;
            }
            Some((header, None)) => {
                trainer.report.frames_without_laser += 1;
                tracing::warn!(frame = header.seq, "no laser sweep for this frame: not trained on");
            }
            None => {
                if crate::feed::drained(&mut idle_after_shutdown, shutdown) {
                    break;
                }
                tokio::time::sleep(Duration::from_micros(500)).await;
            }
        }
        if last_status.elapsed() > Duration::from_millis(200) {
            config.report.status(&trainer.report);
            last_status = Instant::now();
        }
    }
    config.report.status(&trainer.report);
    config.report.report(&trainer.report);
    tracing::info!(report = ?trainer.report, "trainer stopped");
    trainer
        .session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the session: {e}"))?;
    Ok(trainer.report)
}
