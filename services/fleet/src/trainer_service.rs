//! The trainer service: reads its robot's frames and laser sweeps over iceoryx2, trains the
//! colour histogram and calibrates its camera ([`service_cores::TrainerCore`]), and publishes over
//! zenoh: histogram updates (the first and every few in full), the calibration of its camera
//! model, and its laser sweeps as `RangeScan`s for the map. Queryables answer late joiners
//! with the latest full histogram and the calibration.

use crate::Shutdown;
use crate::error::{FileOp, OnFile, Result, ServiceError};
use crate::feed::{FeedCounts, FrameFeed};
use crate::host::Turn;
use crate::report_dir::ReportDir;
use proto::{FrameHeader, LaserHeader, keys};
use rangefinder::LaserScanView;
use service_cores::convert::laser_scan_message;
use service_cores::learning_clock::learning_time_ns;
use service_cores::{TrainerCore, TrainerError, TrainerOutput, TrainerSettings};
use std::collections::BTreeMap;
use transport::{LaserSubscriber, Queryable, Session, ZenohSetup, answer_waiting, publish};

/// The trainer's configuration.
#[derive(Debug, Clone)]
pub struct TrainerConfig {
    /// The fleet configuration (this robot's camera, rangefinder and fleet settings).
    pub config: config::Config,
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
    /// Where the trainer keeps its model between runs of the process (`trainer-<id>.json`):
    /// written before every publication, read at start (a restart goes on from it).
    pub state_dir: std::path::PathBuf,
}

/// What the trainer did.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct TrainerReport {
    /// Robot id.
    pub robot_id: String,
    /// The histogram version a restart went on from (0: started afresh).
    #[serde(default)]
    pub restored_histogram_version: u64,
    /// Times the state could not be saved.
    #[serde(default)]
    pub state_write_errors: u64,
    /// Outputs (increments, full models, calibrations) held back because the state could not
    /// be saved; the next successful save publishes the full model instead.
    #[serde(default)]
    pub publications_held: u64,
    /// Its camera model id.
    pub camera_model_id: String,
    /// Frame feed counts.
    pub feed: FeedCounts,
    /// Frames with no laser sweep of the same instant (not trained on).
    pub frames_without_laser: u64,
    /// Laser sweeps rejected (header disagrees with payload).
    pub lasers_rejected: u64,
    /// Beams of accepted sweeps that were no measurement (NaN, negative): neither trained on
    /// nor mapped.
    #[serde(default)]
    pub laser_beams_invalid: u64,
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
    /// Laser scans published to the map by this instance.
    pub scans_published: u64,
    /// CPU time of this instance (user + system), seconds.
    #[serde(default)]
    pub cpu_s: f64,
    /// The robot's outbox: scans published over every restart, sent again at start.
    #[serde(flatten)]
    pub outbox: crate::outbox::OutboxCounts,
    /// Queries answered (late joiners).
    pub queries_answered: u64,
    /// What the automatic parameters chose (colour space, rule, N, K), if they ran.
    pub selected: Option<String>,
    /// Its held-back score, metres.
    pub selection_score_m: Option<f64>,
    /// Why the automatic parameters failed, if they did.
    pub selection_error: Option<String>,
    /// What the provisional selection (`fleet.provisional_frames`) chose, if it ran.
    #[serde(default)]
    pub provisional_selected: Option<String>,
    /// The free-space rule last published.
    pub rule_published: String,
    /// Bytes of histogram messages published (increments and full models, encoded).
    pub histogram_bytes_published: u64,
}

/// Runs the trainer until `shutdown` (then drains the frames already delivered).
pub fn run(config: TrainerConfig, shutdown: &Shutdown) -> Result<TrainerReport> {
    let files = config.report.clone();
    crate::host::host::<TrainerService>(config, &files, shutdown)
}

/// Laser sweeps waiting for the frame of the same instant, by sequence number.
type PendingSweeps = BTreeMap<u64, (LaserHeader, Vec<f64>)>;

struct Trainer {
    fleet: String,
    robot_id: String,
    core: TrainerCore,
    /// A frame of another layout than packed RGB8, converted for training (reused).
    rgb_scratch: Vec<u8>,
    /// The camera's nominal frame rate, where known (the learning frames' clock).
    camera_frame_rate_hz: Option<f64>,
    /// Laser scans out: the outbox, then cached for a restarted aggregator (`transport::reliable`).
    scans: crate::outbox::ScanOut,
    /// The persisted state ([`TrainerConfig::state_dir`]).
    state_path: std::path::PathBuf,
    /// A save failed: nothing has gone out since, and the next successful save publishes the
    /// full model and the calibration (which hold everything held back).
    held_back: bool,
    session: Session,
    histogram_queries: Queryable,
    calibration_queries: Queryable,
    report: TrainerReport,
    _token: transport::AliveToken,
}

impl Trainer {
    /// Setup: the core, the zenoh declarations (alive token, the two queryables) and the
    /// shared-memory inputs.
    async fn start(config: &TrainerConfig) -> Result<(Self, LaserSubscriber, FrameFeed, Vec<String>)> {
        let c = &config.config;
        let fleet = c.fleet.name.clone();
        let (camera, camera_model_id) = crate::robot_camera(c, &config.robot_id)?;
        let settings = TrainerSettings::of_config(&c.rangefinder, &c.fleet, &config.robot_id, &camera_model_id);
        let mut core = TrainerCore::new(settings, camera)?;
        let state_path = config.state_dir.join(format!("trainer-{}.json", config.robot_id));
        let restored = restore(&mut core, &state_path)?;
        let (session, listen) = config.zenoh.open_listening().await?;
        let _token = transport::declare_alive(&session, &fleet, &config.robot_id).await?;
        let histogram_queries = transport::declare_queryable(&session, &keys::histogram(&fleet)).await?;
        let calibration_queries =
            transport::declare_queryable(&session, &keys::calibration(&fleet, &camera_model_id)).await?;
        let g = camera.geometry;
        let bus = transport::FrameBus::open(&config.iox_prefix, config.iox_config.as_deref())?;
        let lasers = LaserSubscriber::open(&bus, &fleet, &config.robot_id)?;
        let feed = FrameFeed::open(&bus, &fleet, &config.robot_id, g.width_px, g.height_px)?;
        let scans = crate::outbox::ScanOut::open(
            &session,
            &keys::scan(&fleet, &config.robot_id),
            &config.state_dir,
            &config.robot_id,
        )
        .await?;
        tracing::info!(robot = %config.robot_id, "trainer ready");
        let trainer = Trainer {
            fleet,
            robot_id: config.robot_id.clone(),
            core,
            rgb_scratch: Vec::new(),
            camera_frame_rate_hz: c.camera_frame_rate_hz,
            session,
            histogram_queries,
            calibration_queries,
            report: TrainerReport {
                robot_id: config.robot_id.clone(),
                camera_model_id,
                restored_histogram_version: restored,
                outbox: scans.counts.clone(),
                ..TrainerReport::default()
            },
            scans,
            state_path,
            held_back: false,
            _token,
        };
        Ok((trainer, lasers, feed, listen))
    }

    /// Answers late joiners' queries with the latest full histogram and the calibration.
    async fn answer_queries(&mut self) -> Result<()> {
        let core = &self.core;
        let answered = answer_waiting(&self.histogram_queries, || core.latest_full()).await?
            + answer_waiting(&self.calibration_queries, || core.calibration().cloned()).await?;
        self.report.queries_answered += answered;
        Ok(())
    }

    /// Trains on one frame with the laser sweep of the same instant.
    fn train(
        &mut self,
        header: &FrameHeader,
        pixels: &[u8],
        pending: &mut PendingSweeps,
    ) -> Option<(Result<TrainerOutput, TrainerError>, LaserHeader, Vec<f64>)> {
        let (laser_header, ranges) = pending.remove(&header.seq)?;
        let view = LaserScanView {
            angle_min_rad: laser_header.angle_min_rad,
            angle_increment_rad: laser_header.angle_increment_rad,
            ranges_m: &ranges,
            max_range_m: laser_header.max_range_m,
        };
        // The trainer reads packed RGB8: a camera driver's other layout is converted (one copy).
        let output = match service_cores::convert::packed_rgb8(header, pixels, &mut self.rgb_scratch) {
            Ok(rgb) => {
                let time_ns = learning_time_ns(header.seq, header.stamp_ns, self.camera_frame_rate_hz);
                let [x_m, y_m, yaw_rad] = header.odometry_pose;
                let odometry = Some(pose::Pose2::new(x_m, y_m, yaw_rad)).filter(pose::Pose2::is_finite);
                self.core.on_frame_at(rgb, &view, time_ns, odometry)
            }
            Err(e) => Err(TrainerError::Frame(e)),
        };
        Some((output, laser_header, ranges))
    }

    async fn publish_output(&mut self, out: TrainerOutput) -> Result<()> {
        if let Some(e) = &out.calibration_error {
            self.report.calibration_failures += 1;
            tracing::warn!(error = %e, "calibration fit failed: keeping the one in use, trying again later");
        }
        match &out.selection {
            Some(Ok(selection)) => {
                let chosen = selection.chosen.describe();
                let which = if out.provisional { "provisional" } else { "full" };
                tracing::info!(
                    chosen,
                    which,
                    score_cm = selection.score_m * 100.0,
                    "automatic parameters chosen"
                );
                if out.provisional {
                    self.report.provisional_selected = Some(chosen);
                } else {
                    self.report.selected = Some(chosen);
                    self.report.selection_score_m = Some(selection.score_m);
                }
            }
            Some(Err(e)) if out.provisional => {
                tracing::warn!(error = %e, "provisional automatic parameters failed: the configured colour space and θ until the full selection");
            }
            Some(Err(e)) => {
                tracing::warn!(error = %e, "automatic parameters failed: using the configured colour space and θ");
                self.report.selection_error = Some(e.to_string());
            }
            None => {}
        }
        let rule = self.core.rule_published().describe();
        if self.report.rule_published != rule {
            if self.core.model().uses_obstacles() && !self.core.rule_published().eq(&self.core.model().rule) {
                tracing::warn!(
                    obstacle_pixels = self.core.model().obstacles.total(),
                    "two-class rule: too few obstacle pixels so far, publishing the one-class rule"
                );
            }
            tracing::info!(rule, "free-space rule published");
            self.report.rule_published = rule;
        }
        if (out.increment.is_some() || out.full.is_some() || out.calibration.is_some()) && !self.save_state() {
            // Written before it goes out: a restart never goes on from less than the rangers
            // have. A save that fails holds everything back until one succeeds.
            self.held_back = true;
            self.report.publications_held += 1;
            self.report.histogram_version = self.core.histogram().version();
            return Ok(());
        }
        let mut out = out;
        if std::mem::take(&mut self.held_back) {
            // Saved again: the full model holds every increment held back, and the calibration
            // in use any fit held back.
            tracing::warn!(
                held = self.report.publications_held,
                "the trainer's state is saved again: publishing the full model and the calibration"
            );
            out.increment = None;
            out.full = self.core.latest_full();
            out.calibration = self.core.calibration().cloned();
        }
        let hist_key = keys::histogram(&self.fleet);
        if let Some(increment) = &out.increment {
            self.report.histogram_bytes_published += publish(&self.session, &hist_key, increment).await? as u64;
            self.report.increments_published += 1;
        }
        if let Some(full) = &out.full {
            if self.report.full_published == 0 {
                self.report.first_histogram_version = full.version;
            }
            self.report.histogram_bytes_published += publish(&self.session, &hist_key, full).await? as u64;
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

    /// Saves the state durably (fsynced, then its folder); false if that failed (said loudly).
    fn save_state(&mut self) -> bool {
        let Some(state) = self.core.saved_state() else {
            return true;
        };
        match crate::files::write_json_durable(&self.state_path, &state) {
            Ok(()) => true,
            Err(e) => {
                self.report.state_write_errors += 1;
                tracing::error!(
                    path = %self.state_path.display(),
                    error = %e,
                    "cannot save the trainer's state: publishing nothing until a save succeeds"
                );
                false
            }
        }
    }

    async fn publish_laser(&mut self, header: &LaserHeader, ranges_m: &[f64]) -> Result<()> {
        let scan = laser_scan_message(
            &self.robot_id,
            self.report.scans_published,
            header,
            ranges_m,
            self.core.histogram().version(),
        );
        // The sweep was matched to its frame just now: its timing starts here.
        if self.scans.publish(&scan, crate::now_ns()).await?.is_some() {
            self.report.scans_published += 1;
        }
        self.report.outbox = self.scans.counts.clone();
        Ok(())
    }

    /// Shutdown: the last scans synced, then the session closes.
    async fn stop(mut self) -> Result<TrainerReport> {
        self.scans.sync()?;
        self.report.cpu_s = crate::process_cpu_s();
        tracing::info!(report = ?self.report, "trainer stopped");
        transport::close(&self.session).await?;
        Ok(self.report)
    }
}

/// The trainer reads tightly packed frames only (its own driver's).
fn take_sweeps(lasers: &mut LaserSubscriber, pending: &mut PendingSweeps) {
    loop {
        match lasers.try_receive() {
            Ok(Some((header, ranges))) => {
                pending.insert(header.seq, (header, ranges));
            }
            Ok(None) => break,
            Err(e) => tracing::error!(error = %e, "rejected a laser sweep"),
        }
    }
}

/// The trainer as the host runs it: the service, its inputs, the loop's state.
struct TrainerService {
    trainer: Trainer,
    lasers: LaserSubscriber,
    feed: FrameFeed,
    pending: PendingSweeps,
    /// Its status file, written after every frame trained.
    files: ReportDir,
    idle: crate::feed::IdleBackoff,
}

impl crate::host::Service for TrainerService {
    type Config = TrainerConfig;
    type Report = TrainerReport;

    async fn start(config: TrainerConfig) -> Result<(Self, Vec<String>)> {
        let (trainer, lasers, feed, listen) = Trainer::start(&config).await?;
        let service = Self {
            trainer,
            lasers,
            feed,
            pending: PendingSweeps::new(),
            files: config.report,
            idle: crate::feed::IdleBackoff::default(),
        };
        Ok((service, listen))
    }

    async fn turn(&mut self, shutdown: &Shutdown) -> Result<Turn> {
        let Self {
            trainer,
            lasers,
            feed,
            pending,
            ..
        } = self;
        trainer.answer_queries().await?;
        take_sweeps(lasers, pending);
        trainer.report.lasers_rejected = lasers.rejected;
        trainer.report.laser_beams_invalid = lasers.invalid_beams;
        let polled = feed.poll(|header, pixels| trainer.train(header, pixels, pending))?;
        trainer.report.feed = feed.counts;
        if polled.is_some() {
            self.idle.on_frame();
        }
        match polled {
            Some((header, Some((output, laser_header, ranges)))) => {
                pending.retain(|&seq, _| seq > header.seq);
                match output {
                    Ok(out) => trainer.publish_output(out).await?,
                    Err(e) => tracing::error!(frame = header.seq, error = %e, "training on a frame failed"),
                }
                trainer.publish_laser(&laser_header, &ranges).await?;
                // Right away, not at the next tick: a killed trainer's count is then exact for
                // the summary (fault injection).
                self.files.status(&trainer.report);
            }
            Some((header, None)) => {
                trainer.report.frames_without_laser += 1;
                tracing::warn!(frame = header.seq, "no laser sweep for this frame: not trained on");
            }
            None => return Ok(feed.after_empty_poll(&mut self.idle, shutdown).await),
        }
        Ok(Turn::Continue)
    }

    fn report(&self) -> &TrainerReport {
        &self.trainer.report
    }

    async fn stop(self) -> Result<TrainerReport> {
        self.trainer.stop().await
    }
}

/// Goes on from the state an earlier process saved, if any; returns the histogram version
/// restored (0 if none). A state that does not read is an error naming the file: a trainer must
/// not silently start over below the version the rangers already have.
fn restore(core: &mut TrainerCore, path: &std::path::Path) -> Result<u64> {
    if !path.exists() {
        return Ok(0);
    }
    let restored = read_state(path).and_then(|state| {
        core.restore(&state)
            .map_err(|e| ServiceError::content(path, e.to_string()))?;
        Ok(state)
    });
    let state = match restored {
        Ok(state) => state,
        Err(e) => {
            // A bad state must not become a crash loop: moved aside, and the trainer starts
            // afresh (a warm-up, then a new model the rangers take).
            let aside = path.with_extension(format!("bad-{}", crate::now_ns()));
            std::fs::rename(path, &aside).on_file(FileOp::Rename, path)?;
            tracing::error!(
                path = %path.display(),
                moved_to = %aside.display(),
                error = %format!("{e:#}"),
                "trainer state unusable: moved aside, starting afresh"
            );
            return Ok(0);
        }
    };
    tracing::info!(
        histogram_version = state.published.version,
        calibration_version = state.calibration.as_ref().map_or(0, |c| c.version),
        "restarted: going on from the saved state"
    );
    Ok(state.published.version)
}

/// Reads a saved state and checks its messages as the wire would (`proto::encode` runs every
/// field check).
pub(crate) fn read_state(path: &std::path::Path) -> Result<service_cores::TrainerState> {
    let state: service_cores::TrainerState = crate::files::read_json(path)?;
    proto::encode(&state.published).map_err(|e| ServiceError::content(path, format!("the saved model: {e}")))?;
    if let Some(c) = &state.calibration {
        proto::encode(c).map_err(|e| ServiceError::content(path, format!("the saved calibration: {e}")))?;
    }
    Ok(state)
}
