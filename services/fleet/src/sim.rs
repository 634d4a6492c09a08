//! The simulator driver of one robot: moves it along its route, renders each omnicam frame
//! straight into an iceoryx2 loan, and publishes the laser sweep (trainers) of the same instant
//! first. Odometry and (simulation only) ground-truth poses travel in both headers.
//!
//! Pacing: `lock_step` sends frame k+1 only after the consumer acknowledged frame k (and sends
//! a frame again when the consumer repeats its request); `real_time` sends at the scenario
//! frame rate whatever the consumer does. In lock step the drivers of a run also keep each
//! other within a frame on the simulated clock (`crate::sim_barrier`).

use crate::Shutdown;
use crate::error::{Result, ServiceError};
use crate::host::Turn;
use crate::report_dir::ReportDir;
use crate::sim_barrier::{BarrierCounts, FleetClock, LEAD_FRAMES};
use config::Pacing;
use proto::{FrameAck, FrameHeader, LaserHeader, SimProgress, id_bytes};
use std::time::{Duration, Instant};
use transport::{AckSubscriber, FramePublisher, LaserPublisher, SimClock};
use world::{Scenario, Simulation};

/// The driver's configuration.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// The scenario.
    pub scenario: Scenario,
    /// The robot driven.
    pub robot_id: String,
    /// iceoryx2 file prefix of the run.
    pub iox_prefix: String,
    /// iceoryx2 configuration file, if any.
    pub iox_config: Option<std::path::PathBuf>,
    /// Status and report files.
    pub report: ReportDir,
    /// Wait at most this long for the consumer to appear, and for each acknowledgement.
    pub consumer_timeout: Duration,
    /// If set, start driving only once this file exists (the supervisor creates it when every
    /// driver is ready, so that all robots start together).
    pub start_gate: Option<std::path::PathBuf>,
    /// Start at this frame (a restarted driver goes on where the killed one stopped).
    pub first_frame: u64,
}

/// What the driver did (status while running, report at the end).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct SimReport {
    /// Robot id.
    pub robot_id: String,
    /// Frames in the run.
    pub frame_count: u64,
    /// Frames published (each once); a driver started at `first_frame` counts from there.
    pub frames_published: u64,
    /// Frames sent again because the consumer asked again.
    pub frames_resent: u64,
    /// Simulated time of the last frame published, seconds.
    pub sim_time_s: f64,
    /// Mean render time, milliseconds.
    pub render_ms_mean: f64,
    /// Per frame: capture stamp to the frame sent in shared memory (laser, render, send),
    /// milliseconds (at the end).
    #[serde(default)]
    pub capture_to_shm_ms: crate::aggregator::LatencyMs,
    /// CPU time (user + system), seconds (at the end).
    #[serde(default)]
    pub cpu_s: f64,
    /// Wall time from the first frame to the last, seconds.
    pub driving_s: f64,
    /// Frames per second achieved (published frames over driving time); in real time below
    /// the scenario's rate when the driver cannot render in time (it sends late, it never skips).
    pub achieved_fps: f64,
    /// All frames published and (lock step) acknowledged.
    pub done: bool,
    /// Lock step: frames held back for slower drivers (`crate::sim_barrier`).
    #[serde(default)]
    pub barrier: BarrierCounts,
}

struct Driver {
    sim: Simulation,
    index: usize,
    frames: FramePublisher,
    laser: Option<LaserPublisher>,
    acks: AckSubscriber,
    /// Lock step: the fleet's simulated clock and this driver's view of it.
    clock: Option<(SimClock, FleetClock)>,
    /// Random id of this driver process.
    driver_id: u64,
    render_s: f64,
    /// Capture stamp to sent, per frame, nanoseconds.
    capture_to_shm_ns: Vec<u64>,
}

impl Driver {
    fn publish(&mut self, k: u64) -> Result<()> {
        let id = self.sim.robots[self.index].config.id.clone();
        let g = self.sim.robots[self.index].camera().geometry;
        let truth = self.sim.true_pose(self.index, k);
        let odo = self.sim.robots[self.index].odometry[k as usize];
        let stamp_ns = crate::now_ns();
        let (truth, odo) = ([truth.x_m, truth.y_m, truth.yaw_rad], [odo.x_m, odo.y_m, odo.yaw_rad]);
        if let Some(laser) = &self.laser
            && let Some(scan) = self.sim.laser_scan(self.index, k)
        {
            let header = LaserHeader {
                robot_id: id_bytes(&id),
                seq: k,
                stamp_ns,
                angle_min_rad: scan.angle_min_rad,
                angle_increment_rad: scan.angle_increment_rad,
                max_range_m: scan.max_range_m,
                beams: 0,
                reserved: 0,
                odometry_pose: odo,
                ground_truth_pose: truth,
            };
            laser.publish(header, &scan.ranges_m)?;
        }
        let mut header = FrameHeader::rgb8(&id, k, stamp_ns, g.width_px, g.height_px);
        header.odometry_pose = odo;
        header.ground_truth_pose = truth;
        let started = Instant::now();
        let (sim, index) = (&mut self.sim, self.index);
        self.frames.update_connections()?;
        self.frames
            .publish(header, |out| {
                sim.render_frame(index, k, out, g.packed_stride_bytes(), None)
            })
            .map_err(|source| ServiceError::Frame {
                robot: id.clone(),
                frame: k,
                source,
            })?;
        self.render_s += started.elapsed().as_secs_f64();
        if self.capture_to_shm_ns.len() < crate::ranger_service::MAX_STAGE_SAMPLES {
            self.capture_to_shm_ns.push(crate::now_ns().saturating_sub(stamp_ns));
        }
        Ok(())
    }

    /// Lock step: tells the other drivers that frame `k` is the next to send (`u64::MAX`: the
    /// route is over).
    fn tell_clock(&self, k: u64) -> Result<()> {
        if let Some((clock, _)) = &self.clock {
            let next_frame_ns = match k {
                u64::MAX => SimProgress::DONE_NS,
                k => self.frame_ns(k),
            };
            clock.publish(SimProgress {
                robot_id: id_bytes(&self.sim.robots[self.index].config.id),
                next_frame_ns,
                driver_id: self.driver_id,
            })?;
        }
        Ok(())
    }

    /// Lock step: hands this driver's progress to drivers that opened the clock since.
    fn hand_on_clock(&self) -> Result<()> {
        if let Some((clock, _)) = &self.clock {
            clock.update_connections()?;
        }
        Ok(())
    }

    fn frame_ns(&self, k: u64) -> u64 {
        (self.sim.frame_time_s(k) * 1e9).round() as u64
    }

    /// Lock step: holds frame `k` while another driver is more than [`LEAD_FRAMES`] behind.
    fn await_slower_drivers(&mut self, k: u64, shutdown: &Shutdown, report: &mut SimReport) -> Result<()> {
        let next_ns = self.frame_ns(k);
        let lead_ns = self.frame_ns(LEAD_FRAMES) - self.frame_ns(0);
        let Some((clock, view)) = &mut self.clock else {
            return Ok(());
        };
        let since = Instant::now();
        let mut waited = false;
        loop {
            while let Some(progress) = clock.try_receive()? {
                view.observe(progress, Instant::now());
            }
            let now = Instant::now();
            if shutdown.is_set() || view.waiting_for(next_ns, lead_ns, now).is_none() {
                view.counts.stalled_passed += u64::from(view.passes_stalled(next_ns, lead_ns, now));
                break;
            }
            waited = true;
            std::thread::sleep(Duration::from_micros(500));
        }
        if waited {
            view.counts.waits += 1;
            view.counts.waited_s += since.elapsed().as_secs_f64();
        }
        report.barrier = view.counts;
        Ok(())
    }

    /// Waits until the consumer has taken frame `k` (an acknowledgement asking for more);
    /// sends `k` again when the consumer repeats an older request after a quiet spell.
    fn await_ack(&mut self, k: u64, shutdown: &Shutdown, timeout: Duration, report: &mut SimReport) -> Result<()> {
        let mut sent = Instant::now();
        let mut last_heard = Instant::now();
        loop {
            while let Some(FrameAck { next_seq, .. }) = self.acks.try_receive()? {
                last_heard = Instant::now();
                if next_seq > k {
                    return Ok(());
                }
                if sent.elapsed() >= crate::feed::REQUEST_REPEAT - Duration::from_millis(50) {
                    tracing::debug!(frame = k, next_seq, "consumer asks again: resending");
                    self.publish(k)?;
                    report.frames_resent += 1;
                    sent = Instant::now();
                }
            }
            if shutdown.is_set() {
                return Ok(());
            }
            if last_heard.elapsed() > timeout {
                return Err(ServiceError::Peer(format!(
                    "no acknowledgement of frame {k} for {:.0} s: is the consumer running?",
                    timeout.as_secs_f64()
                )));
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

impl Driver {
    /// Setup: the simulation of the robot and its shared-memory outputs.
    fn open(config: &SimConfig) -> Result<Self> {
        let fleet = &config.scenario.fleet.name;
        let sim = Simulation::new(config.scenario.clone());
        let index = sim
            .robot_index(&config.robot_id)
            .ok_or_else(|| ServiceError::Setup(format!("robot '{}' is not in the scenario", config.robot_id)))?;
        let robot = &sim.robots[index];
        let g = robot.camera().geometry;
        let bus = transport::FrameBus::open(&config.iox_prefix, config.iox_config.as_deref())?;
        let frames = FramePublisher::open(&bus, fleet, &config.robot_id, g.width_px, g.height_px)?;
        let laser = match &robot.laser {
            Some(l) => Some(LaserPublisher::open(
                &bus,
                fleet,
                &config.robot_id,
                l.config.beams.max(2) as usize,
            )?),
            None => None,
        };
        let acks = AckSubscriber::open(&bus, fleet, &config.robot_id)?;
        let clock = match config.scenario.fleet.pacing {
            Pacing::LockStep => Some((SimClock::open(&bus, fleet)?, FleetClock::new(&config.robot_id))),
            Pacing::RealTime => None,
        };
        Ok(Self {
            sim,
            index,
            frames,
            laser,
            acks,
            clock,
            driver_id: crate::now_ns() ^ u64::from(std::process::id()).rotate_left(32),
            render_s: 0.0,
            capture_to_shm_ns: Vec::new(),
        })
    }

    /// Waits for the start gate (if any), then for the consumer: frames sent before it
    /// subscribes would be lost. `false` if a stop came first.
    fn wait_for_start(&self, config: &SimConfig, shutdown: &Shutdown) -> Result<bool> {
        if let Some(gate) = &config.start_gate {
            while !gate.exists() {
                if shutdown.is_set() {
                    return Ok(false);
                }
                self.hand_on_clock()?;
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        let waiting_since = Instant::now();
        while self.frames.subscribers() == 0 {
            if shutdown.is_set() {
                return Ok(false);
            }
            self.hand_on_clock()?;
            if waiting_since.elapsed() > config.consumer_timeout {
                return Err(ServiceError::Peer(format!(
                    "no consumer subscribed to robot '{}' frames within {:?}",
                    config.robot_id, config.consumer_timeout
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(true)
    }

    /// Sends frame `k`, paced: in real time at its due time (`since` the first frame sent), in
    /// lock step once no other driver is more than a frame behind, then awaiting its
    /// acknowledgement.
    fn drive_frame(
        &mut self,
        k: u64,
        config: &SimConfig,
        since: Instant,
        shutdown: &Shutdown,
        report: &mut SimReport,
    ) -> Result<()> {
        let pacing = config.scenario.fleet.pacing;
        let first = config.first_frame.min(report.frame_count);
        if pacing == Pacing::RealTime {
            let frame_period = Duration::from_secs_f64(1.0 / config.scenario.run.frame_rate_hz);
            let due = since + frame_period.mul_f64((k - first) as f64);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            while self.acks.try_receive()?.is_some() {}
        }
        if pacing == Pacing::LockStep {
            self.tell_clock(k)?;
            self.await_slower_drivers(k, shutdown, report)?;
        }
        self.publish(k)?;
        report.frames_published = k + 1;
        report.sim_time_s = self.sim.frame_time_s(k);
        if pacing == Pacing::LockStep {
            self.await_ack(k, shutdown, config.consumer_timeout, report)?;
        }
        let rendered = (k + 1 - first) as f64;
        report.render_ms_mean = 1e3 * self.render_s / rendered;
        Ok(())
    }

    /// The route is over (or stopped): the clock told, the report's totals.
    fn finish(&mut self, config: &SimConfig, since: Option<Instant>, report: &mut SimReport) -> Result<()> {
        if report.frames_published == report.frame_count {
            self.tell_clock(u64::MAX)?;
        }
        let first = config.first_frame.min(report.frame_count);
        let rendered = report.frames_published.saturating_sub(first);
        report.render_ms_mean = 1e3 * self.render_s / rendered.max(1) as f64;
        report.capture_to_shm_ms = crate::aggregator::LatencyMs::of(&mut self.capture_to_shm_ns);
        report.cpu_s = crate::process_cpu_s();
        report.driving_s = since.map_or(0.0, |t| t.elapsed().as_secs_f64());
        if rendered > 1 {
            report.achieved_fps = (rendered - 1) as f64 / report.driving_s.max(1e-9);
        }
        report.done = report.frames_published == report.frame_count;
        Ok(())
    }
}

/// Runs the driver until the route ends or `shutdown`.
pub fn run(config: SimConfig, shutdown: &Shutdown) -> Result<SimReport> {
    let files = config.report.clone();
    crate::host::host::<SimService>(config, &files, shutdown)
}

/// The driver as the host runs it: one frame a turn.
struct SimService {
    driver: Driver,
    config: SimConfig,
    report: SimReport,
    /// When the first frame was sent (after the start gate and the consumer).
    since: Option<Instant>,
    /// The next frame.
    next: u64,
}

impl crate::host::Service for SimService {
    type Config = SimConfig;
    type Report = SimReport;

    async fn start(config: SimConfig) -> Result<(Self, Vec<String>)> {
        let driver = Driver::open(&config)?;
        let report = SimReport {
            robot_id: config.robot_id.clone(),
            frame_count: driver.sim.frame_count,
            frames_published: config.first_frame.min(driver.sim.frame_count),
            ..SimReport::default()
        };
        // Lock step: the other drivers know this one before any of them starts.
        driver.tell_clock(report.frames_published)?;
        let next = report.frames_published;
        let service = Self {
            driver,
            config,
            report,
            since: None,
            next,
        };
        Ok((service, Vec::new()))
    }

    async fn turn(&mut self, shutdown: &Shutdown) -> Result<Turn> {
        let since = match self.since {
            Some(since) => since,
            None => {
                if !self.driver.wait_for_start(&self.config, shutdown)? {
                    return Ok(Turn::Stop);
                }
                let pacing = self.config.scenario.fleet.pacing;
                tracing::info!(robot = %self.config.robot_id, frames = self.report.frame_count, ?pacing, "consumer connected: driving");
                *self.since.insert(Instant::now())
            }
        };
        if shutdown.is_set() || self.next >= self.report.frame_count {
            return Ok(Turn::Stop);
        }
        self.driver
            .drive_frame(self.next, &self.config, since, shutdown, &mut self.report)?;
        self.next += 1;
        Ok(Turn::Continue)
    }

    fn report(&self) -> &SimReport {
        &self.report
    }

    async fn stop(mut self) -> Result<SimReport> {
        self.driver.finish(&self.config, self.since, &mut self.report)?;
        tracing::info!(robot = %self.config.robot_id, published = self.report.frames_published, resent = self.report.frames_resent, "driver done");
        Ok(self.report)
    }
}
