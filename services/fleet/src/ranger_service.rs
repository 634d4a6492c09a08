//! The ranger service of a camera-only robot: the trainer's histogram (and, for the trainer's
//! camera model, its calibration) over zenoh, frames over iceoryx2, the rangefinder run on
//! each frame where it lies in shared memory, `RangeScan`s out over zenoh. Until it has a
//! histogram and a calibration it publishes nothing and says so.

use crate::Shutdown;
use crate::error::Result;
use crate::feed::FrameFeed;
use crate::report_dir::ReportDir;
use proto::{CameraCalibration, FrameHeader, HistogramUpdate, MapUpdate, PoseCorrection, RangeScan, keys};
use service_cores::{RangerCore, RangerError, Waiting};
use std::time::{Duration, Instant};
use transport::{DecodeStats, PresenceSubscriber, Session, Subscriber, ZenohSetup, query, try_receive};

mod service;

pub use crate::ranger_report::CalibrationSource;

/// The ranger's configuration.
#[derive(Debug, Clone)]
pub struct RangerConfig {
    /// The fleet configuration (this robot's camera, rangefinder and fleet settings).
    pub config: config::Config,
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
    /// Where the robot's outbox lives (`outbox`): survives a restart of this service.
    pub state_dir: std::path::PathBuf,
}

pub use crate::ranger_report::RangerReport;

/// Stage latencies kept per service (the first ones of a run longer than a day at 10 Hz).
pub const MAX_STAGE_SAMPLES: usize = 1_000_000;

/// Runs the ranger until `shutdown` (then drains the frames already delivered).
pub fn run(config: RangerConfig, shutdown: &Shutdown) -> Result<RangerReport> {
    let files = config.report.clone();
    crate::host::host::<service::RangerService>(config, &files, shutdown)
}

/// The ranger's zenoh declarations.
struct Endpoints {
    session: Session,
    histograms: Subscriber,
    calibrations: Subscriber,
    /// The aggregator's corrections of this robot's odometry into the map frame.
    poses: Subscriber,
    /// The aggregator's map updates (map teaching on only: every ranger decoding every tile of
    /// the fleet's map costs CPU).
    map: Option<Subscriber>,
    /// Scans out: the outbox, then cached for a restarted aggregator (`transport::reliable`).
    scans: crate::outbox::ScanOut,
    /// Liveliness of the fleet: a trainer that (re)appears is asked for its latest model.
    alive: PresenceSubscriber,
    _token: transport::AliveToken,
}

/// A running ranger: its core, its inputs and what it did.
struct Ranger {
    config: RangerConfig,
    core: RangerCore,
    report: RangerReport,
    stats: DecodeStats,
    started: Instant,
    said_waiting: Option<Waiting>,
    /// The trainer whose camera the colour transfer maps to, once an update named one.
    transfer_to: Option<String>,
    /// Stage latencies per scan, nanoseconds (capture → received, received → published).
    stages_ns: (Vec<u64>, Vec<u64>),
    /// Frames that came before the model (copied out of shared memory), oldest first.
    kept: std::collections::VecDeque<(FrameHeader, Vec<u8>)>,
    /// Refused models are logged at most once a second per reason.
    refusal_log: transport::log_limit::LogLimiter,
    /// Lock step: holds frames until the map's feedback caught up.
    feedback: crate::map_feedback::FeedbackGate,
    /// A trainer's liveliness token is up (last seen).
    trainer_alive: bool,
    /// When a histogram update was last taken, and when the watchdog last asked for one.
    last_histogram_at: Instant,
    last_watchdog_at: Instant,
}

/// No histogram taken for this long while a trainer is alive: ask the trainer for its latest
/// (a subscription that stopped delivering after a long link cut, seen under `--secure`).
const HISTOGRAM_STALE: Duration = Duration::from_secs(10);

/// The watchdog asks at most this often.
const HISTOGRAM_WATCHDOG_EVERY: Duration = Duration::from_secs(5);

/// What became of a frame the ranger took up.
enum Scanned {
    /// A frame from the feed as it came: its scan, or `Ok(None)` before the model (`kept`: a
    /// copy waits for the model).
    Now {
        result: Result<Option<RangeScan>, RangerError>,
        kept: bool,
    },
    /// A kept frame, scanned once the model came.
    Late(Result<Option<RangeScan>, RangerError>),
}

/// Real-time pacing: how many of the frames that arrive before the model a ranger keeps and
/// scans once it comes (the first ones: near the robot's start, where its pose is best known;
/// a robot's map is pinned to its first scan). 4 × 2.4 MB at 1024 × 768. In lock step the
/// frames wait in shared memory instead.
pub const FRAMES_KEPT_FOR_MODEL: usize = 4;

/// What the fleet configuration says its colour models look like: sent by one of its
/// trainers, with its bins per channel, in a colour space its trainer may choose.
fn expected_models(config: &config::Config) -> service_cores::ExpectedModels {
    let r = &config.rangefinder;
    let spaces = match (r.colour_space, &r.probability_threshold) {
        (Some(space), _) => vec![space],
        (None, config::Threshold::Auto) => r.auto_colour_spaces.clone(),
        (None, config::Threshold::Fixed(_)) => vec![rangefinder::ColourSpace::Rgb],
    };
    let trainers = config.robots.iter().filter(|r| r.role == config::Role::Trainer);
    service_cores::ExpectedModels {
        trainers: Some(trainers.map(|r| r.id.clone()).collect()),
        bins_per_channel: Some(r.bins_per_channel),
        colour_spaces: Some(
            spaces
                .into_iter()
                .map(service_cores::convert::wire_colour_space)
                .collect(),
        ),
    }
}

impl Ranger {
    /// Setup: the core (with its own calibration if intrinsic), the zenoh declarations, what
    /// the trainer has published so far (late joiner), the frame feed; then the ready mark.
    async fn start(config: RangerConfig) -> Result<(Self, Endpoints, FrameFeed, Vec<String>)> {
        let fleet = config.config.fleet.name.clone();
        let (camera, camera_model_id) = crate::robot_camera(&config.config, &config.robot_id)?;
        let g = camera.geometry;
        let rangefinder = config.config.rangefinder.clone();
        let mut core = RangerCore::new(&config.robot_id, g, rangefinder.scanner_params());
        core.expect_models(expected_models(&config.config));
        core.set_camera_frame_rate(config.config.camera_frame_rate_hz);
        if let Some(settings) = rangefinder.response_estimation() {
            core.enable_response_estimation(settings);
        }
        if let Some(settings) = rangefinder.self_supervision() {
            core.enable_self_supervision(settings)?;
            core.set_competence_threshold(rangefinder.competence_threshold);
            tracing::info!(?settings, "footprint on (self-supervision, competence)");
            if rangefinder.map_teaching && settings.learn {
                let labels = service_cores::ranger::map_labels::MapLabelSettings {
                    settled_m: rangefinder.map_teaching_settled_m,
                    place_cap_pixels: rangefinder.map_teaching_place_cap_pixels,
                    ..Default::default()
                };
                let every_m = rangefinder.map_teaching_every_m;
                core.enable_map_teaching(labels, Default::default(), every_m);
                tracing::info!(?labels, every_m, "map teaching on");
            }
        }
        let mut ranger = Ranger {
            report: RangerReport {
                robot_id: config.robot_id.clone(),
                camera_model_id: camera_model_id.clone(),
                calibration: Some(config.calibration),
                ..RangerReport::default()
            },
            core,
            stats: DecodeStats::default(),
            started: Instant::now(),
            said_waiting: None,
            transfer_to: None,
            stages_ns: (Vec::new(), Vec::new()),
            kept: std::collections::VecDeque::new(),
            refusal_log: transport::log_limit::LogLimiter::new(Duration::from_secs(1)),
            feedback: crate::map_feedback::FeedbackGate::default(),
            trainer_alive: false,
            last_histogram_at: Instant::now(),
            last_watchdog_at: Instant::now(),
            config,
        };
        if ranger.config.calibration == CalibrationSource::Intrinsic {
            let model = service_cores::intrinsic_range_model(&camera, rangefinder.max_range_m)?;
            ranger.calibrate(&CameraCalibration {
                fleet: fleet.clone(),
                camera_model_id: camera_model_id.clone(),
                version: 0,
                range_model: service_cores::convert::wire_of(&model),
            });
        }
        let (session, listen) = ranger.config.zenoh.open_listening().await?;
        let _token = transport::declare_alive(&session, &fleet, &ranger.config.robot_id).await?;
        let hist_key = keys::histogram(&fleet);
        let cal_key = keys::calibration(&fleet, &camera_model_id);
        let histograms = transport::subscribe(&session, &hist_key).await?;
        let calibrations = transport::subscribe(&session, &cal_key).await?;
        let poses = transport::subscribe(&session, &keys::pose_correction(&fleet, &ranger.config.robot_id)).await?;
        let map = match ranger.core.map_teaching_counts() {
            Some(_) => Some(transport::subscribe(&session, &keys::map_update(&fleet)).await?),
            None => None,
        };
        let alive = transport::subscribe_presence(&session, &keys::all_alive(&fleet)).await?;
        // Late joiner: ask the trainer's queryables for what it has published so far.
        if let Some(update) =
            query::<HistogramUpdate>(&session, &hist_key, Duration::from_secs(1), &ranger.stats).await?
        {
            ranger.apply_histogram(&update);
        }
        if ranger.config.calibration == CalibrationSource::Published
            && let Some(c) =
                query::<CameraCalibration>(&session, &cal_key, Duration::from_secs(1), &ranger.stats).await?
        {
            ranger.calibrate(&c);
        }
        let bus = transport::FrameBus::open(&ranger.config.iox_prefix, ranger.config.iox_config.as_deref())?;
        let feed = FrameFeed::open(&bus, &fleet, &ranger.config.robot_id, g.width_px, g.height_px)?;
        let scan_key = keys::scan(&fleet, &ranger.config.robot_id);
        let scans =
            crate::outbox::ScanOut::open(&session, &scan_key, &ranger.config.state_dir, &ranger.config.robot_id)
                .await?;
        ranger.report.outbox = scans.counts.clone();
        tracing::info!(
            robot = %ranger.config.robot_id,
            camera = %camera_model_id,
            calibration = ?ranger.config.calibration,
            "ranger ready"
        );
        let endpoints = Endpoints {
            scans,
            session,
            histograms,
            alive,
            calibrations,
            poses,
            map,
            _token,
        };
        Ok((ranger, endpoints, feed, listen))
    }

    /// The colour transfer from this robot's camera to the camera of the trainer that sent
    /// `update` (both `colour_response`s from the configuration), set when the trainer changes.
    fn follow_trainer_camera(&mut self, update: &HistogramUpdate) {
        let c = &self.config.config;
        if !c.rangefinder.colour_transfer || self.transfer_to.as_deref() == Some(update.trainer_id.as_str()) {
            return;
        }
        let (Some(own), Some(trainer)) = (c.robot(&self.config.robot_id), c.robot(&update.trainer_id)) else {
            tracing::warn!(trainer = %update.trainer_id, "trainer not in the configuration: no colour transfer");
            self.transfer_to = Some(update.trainer_id.clone());
            return;
        };
        let transfer = rangefinder::channel_transfer(&own.camera.colour_response, &trainer.camera.colour_response);
        if transfer.is_some() {
            tracing::info!(trainer = %update.trainer_id, "colour transfer to the trainer's camera on");
        }
        if let Err(e) = self.core.set_colour_transfer(transfer) {
            tracing::warn!(error = %e, "colour transfer: classifier not rebuilt");
        }
        self.transfer_to = Some(update.trainer_id.clone());
    }

    /// Applies a histogram update (counted; a refused one is logged and counted).
    fn apply_histogram(&mut self, update: &HistogramUpdate) {
        self.follow_trainer_camera(update);
        let (core, report, started) = (&mut self.core, &mut self.report, self.started);
        match core.on_histogram(update) {
            Ok(()) => {
                self.last_histogram_at = Instant::now();
                report.histogram_updates += 1;
                report.last_histogram_version = core.histogram_version();
                if report.first_histogram_after_ms.is_none() && core.histogram_version() > 0 {
                    report.first_histogram_after_ms = Some(started.elapsed().as_millis() as u64);
                    tracing::info!(version = core.histogram_version(), "first histogram");
                }
            }
            Err(e) => {
                report.histogram_refused += 1;
                self.refused(&e, "histogram update refused");
            }
        }
    }

    /// Counts a refused model by reason and logs it at most once a second per reason.
    fn refused(&mut self, e: &service_cores::RangerError, what: &str) {
        *self
            .report
            .models_refused_by_reason
            .entry(e.reason().to_owned())
            .or_default() += 1;
        if let Some(held_back) = self.refusal_log.allow(e.reason(), Instant::now()) {
            tracing::warn!(error = %e, more_refused_since_last_line = held_back, "{what}");
        }
    }

    /// Uses a calibration if it is newer than the one in use.
    fn calibrate(&mut self, calibration: &CameraCalibration) {
        let core = &mut self.core;
        match core.on_calibration(calibration) {
            Ok(true) => tracing::info!(
                camera = %calibration.camera_model_id,
                version = calibration.version,
                max_range_radius_px = ?core.max_range_radius_px(),
                "calibration in use"
            ),
            Ok(false) => tracing::debug!(version = calibration.version, "older or repeated calibration ignored"),
            Err(e) => {
                self.report.calibration_refused += 1;
                self.refused(&e, "calibration refused");
            }
        }
    }

    /// When a trainer's liveliness token appears (it restarted, or its link came back after a
    /// lease expired), asks its queryables for the latest model and calibration: updates
    /// published while this ranger could not hear them are then not missed for good.
    async fn refetch_on_rejoin(&mut self, io: &Endpoints) -> Result<()> {
        let mut trainer_back = false;
        while let Some(presence) = io.alive.try_recv()? {
            let is_trainer = self
                .config
                .config
                .robot(presence.id())
                .is_some_and(|r| r.role == config::Role::Trainer);
            trainer_back |= is_trainer && presence.joined;
            if is_trainer {
                self.trainer_alive = presence.joined;
            }
        }
        if !trainer_back {
            return Ok(());
        }
        self.report.refetches += 1;
        let fleet = self.config.config.fleet.name.clone();
        if let Some(update) = query::<HistogramUpdate>(
            &io.session,
            &keys::histogram(&fleet),
            Duration::from_secs(1),
            &self.stats,
        )
        .await?
        {
            self.apply_histogram(&update);
        }
        if self.config.calibration == CalibrationSource::Published {
            let key = keys::calibration(&fleet, &self.report.camera_model_id);
            if let Some(c) = query::<CameraCalibration>(&io.session, &key, Duration::from_secs(1), &self.stats).await? {
                self.calibrate(&c);
            }
        }
        Ok(())
    }

    /// While a trainer is alive and no histogram came for [`HISTOGRAM_STALE`], asks it for its
    /// latest (at most every [`HISTOGRAM_WATCHDOG_EVERY`]). A newer one than in use means the
    /// subscription stopped delivering: it is declared again.
    async fn watch_histograms(&mut self, io: &mut Endpoints) -> Result<()> {
        if !self.trainer_alive
            || self.last_histogram_at.elapsed() < HISTOGRAM_STALE
            || self.last_watchdog_at.elapsed() < HISTOGRAM_WATCHDOG_EVERY
        {
            return Ok(());
        }
        self.last_watchdog_at = Instant::now();
        self.report.histogram_watchdog_queries += 1;
        let key = keys::histogram(&self.config.config.fleet.name);
        let Some(update) = query::<HistogramUpdate>(&io.session, &key, Duration::from_secs(1), &self.stats).await?
        else {
            return Ok(());
        };
        if update.version <= self.core.histogram_version() {
            return Ok(());
        }
        tracing::warn!(
            version = update.version,
            in_use = self.core.histogram_version(),
            "no histogram for a while, the trainer has a newer one: subscribing again"
        );
        self.apply_histogram(&update);
        io.histograms = transport::subscribe(&io.session, &key).await?;
        self.report.histogram_resubscribes += 1;
        Ok(())
    }

    /// Applies every histogram update and calibration that arrived.
    fn take_updates(&mut self, io: &Endpoints) -> Result<()> {
        while let Some((_, update)) = try_receive::<HistogramUpdate>(&io.histograms, &self.stats)? {
            self.apply_histogram(&update);
        }
        while let Some((_, c)) = try_receive::<CameraCalibration>(&io.calibrations, &self.stats)? {
            if self.config.calibration == CalibrationSource::Published {
                self.calibrate(&c);
            }
        }
        while let Some((key, c)) = try_receive::<PoseCorrection>(&io.poses, &self.stats)? {
            if let Err(e) = self.core.offer_pose_correction(&c)
                && let Some(held_back) = self.refusal_log.allow("pose correction", Instant::now())
            {
                tracing::warn!(key, error = %e, more_refused_since_last_line = held_back, "pose correction refused");
            }
        }
        while let Some(map) = &io.map
            && let Some((key, update)) = try_receive::<MapUpdate>(map, &self.stats)?
        {
            if let Err(e) = self.core.offer_map_update(&update)
                && let Some(held_back) = self.refusal_log.allow("map update", Instant::now())
            {
                tracing::warn!(key, error = %e, more_refused_since_last_line = held_back, "map update refused");
            }
        }
        self.report.map_teaching = self.core.map_teaching_counts();
        (
            self.report.pose_corrections_taken,
            self.report.pose_corrections_refused,
            self.report.pose_corrections_stale,
        ) = self.core.pose_correction_counts();
        self.report.map_correction_offset_m = self.core.map_correction_offset_m();
        self.report.decode_rejected = self.stats.rejected();
        self.report.max_range_radius_px = self.core.max_range_radius_px();
        self.report.calibration_version = self.core.calibration_version();
        Ok(())
    }

    /// Says once (per state) what the ranger waits for.
    fn say_waiting(&mut self, waiting: Option<Waiting>, frame: Option<u64>) {
        if self.said_waiting == waiting {
            return;
        }
        let what = match waiting {
            Some(Waiting::Histogram) => "a histogram from the trainer",
            _ => "a calibration for this camera",
        };
        match frame {
            None => tracing::info!(
                ?waiting,
                "holding frames until the trainer's histogram and calibration arrive"
            ),
            Some(frame) => tracing::info!(frame, "waiting for {what}: publishing no scans yet"),
        }
        self.said_waiting = waiting;
    }

    /// What became of one polled frame.
    async fn on_polled(
        &mut self,
        io: &mut Endpoints,
        header: &FrameHeader,
        received_ns: u64,
        scanned: Scanned,
    ) -> Result<()> {
        let (result, late, kept) = match scanned {
            Scanned::Now { result, kept } => (result, false, kept),
            Scanned::Late(result) => (result, true, false),
        };
        match result {
            Ok(Some(scan)) => {
                if self.report.scans_published == 0 {
                    self.report.first_histogram_version = scan.histogram_version;
                    self.report.cpu_s_at_first_scan = crate::process_cpu_s();
                }
                self.report
                    .competence
                    .push(scan.stamp_ns, self.core.competence(), self.core.untrusted());
                if let Some(timing) = io.scans.publish(&scan, received_ns).await? {
                    self.feedback.on_published(scan.stamp_ns);
                    self.report.scans_published += 1;
                    self.report.frames_scanned_late += u64::from(late);
                    if !late && self.stages_ns.0.len() < MAX_STAGE_SAMPLES {
                        self.stages_ns.0.push(received_ns.saturating_sub(header.stamp_ns));
                        self.stages_ns.1.push(timing.published_ns.saturating_sub(received_ns));
                    }
                }
                self.report.outbox = io.scans.counts.clone();
                // The status file follows at the next tick (every `StatusTicker::PERIOD`;
                // written after every scan it was ~8 % of a ranger's CPU): a killed ranger's
                // exact count is its outbox's (`scans_published_total`).
                self.report.pixels_self_learned = self.core.pixels_self_learned();
                self.report.self_learn_failures = self.core.learn_failures;
                self.report.colour_estimate = self.core.response_estimate();
            }
            Ok(None) => {
                // A kept frame is counted when it is scanned (or here, if it never can be).
                if late || !kept {
                    self.report.frames_waiting += 1;
                }
                self.say_waiting(self.core.waiting_for(), Some(header.seq));
            }
            Err(e) => {
                self.report.frames_failed += 1;
                tracing::error!(frame = header.seq, error = %e, "rangefinder failed on a frame");
            }
        }
        Ok(())
    }

    /// Shutdown: the final status and report, then the session closes.
    async fn stop(mut self, mut io: Endpoints) -> Result<RangerReport> {
        io.scans.sync()?;
        // Kept for a model that never came: never scanned.
        self.report.frames_waiting += self.kept.len() as u64;
        self.report.capture_to_received_ms = crate::aggregator::LatencyMs::of(&mut self.stages_ns.0);
        self.report.received_to_published_ms = crate::aggregator::LatencyMs::of(&mut self.stages_ns.1);
        self.report.cpu_s = crate::process_cpu_s();
        self.report.last_histogram_version = self.core.histogram_version();
        tracing::info!(report = ?self.report, "ranger stopped");
        transport::close(&io.session).await?;
        Ok(self.report)
    }
}
