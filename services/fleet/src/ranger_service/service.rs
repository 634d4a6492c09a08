//! The ranger as the host runs it (`crate::host`): start (the core, declarations, the late
//! joiner's queries, the feed), one turn (the trainer's models and the map's feedback first;
//! in lock step frames are held while either lags; then the frames kept for the model, then a
//! new frame), stop.

use super::{Endpoints, FRAMES_KEPT_FOR_MODEL, Ranger, RangerConfig, RangerReport, Scanned};
use crate::Shutdown;
use crate::error::Result;
use crate::feed::FrameFeed;
use crate::host::Turn;
use config::Pacing;
use std::time::{Duration, Instant};

/// The ranger as the host runs it: the service, its declarations and frames, the loop's state.
pub(super) struct RangerService {
    ranger: Ranger,
    io: Endpoints,
    feed: FrameFeed,
    /// Lock step: frames are held (unacknowledged) while the models or the map lag.
    hold_frames: bool,
    idle: crate::feed::IdleBackoff,
}

impl crate::host::Service for RangerService {
    type Config = RangerConfig;
    type Report = RangerReport;

    async fn start(config: RangerConfig) -> Result<(Self, Vec<String>)> {
        let (ranger, io, feed, listen) = Ranger::start(config).await?;
        let hold_frames = ranger.config.config.fleet.pacing == Pacing::LockStep;
        let service = Self {
            ranger,
            io,
            feed,
            hold_frames,
            idle: crate::feed::IdleBackoff::default(),
        };
        Ok((service, listen))
    }

    async fn turn(&mut self, shutdown: &Shutdown) -> Result<Turn> {
        let Self { ranger, io, feed, .. } = self;
        ranger.refetch_on_rejoin(io).await?;
        ranger.watch_histograms(io).await?;
        ranger.take_updates(io)?;
        let waiting = ranger.core.waiting_for();
        if self.hold_frames && waiting.is_some() {
            // Lock step: leave the frame in shared memory, unacknowledged, so the simulator waits
            // for the histogram and calibration instead of running the route unseen.
            ranger.say_waiting(waiting, None);
            if shutdown.is_set() {
                return Ok(Turn::Stop);
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
            return Ok(Turn::Continue);
        }
        // Lock step: the map's feedback after the same number of scans whatever the load.
        let hold = self.hold_frames
            && !shutdown.is_set()
            && ranger.feedback.hold(ranger.core.map_pose_stamp_ns(), Instant::now());
        ranger.report.map_feedback = ranger.feedback.counts;
        if hold {
            tokio::time::sleep(Duration::from_millis(1)).await;
            return Ok(Turn::Continue);
        }
        if waiting.is_none()
            && let Some((header, pixels)) = ranger.kept.pop_front()
        {
            // Frames that came before the model first, in their order.
            let received_ns = crate::now_ns();
            let scanned = Scanned::Late(ranger.core.scan_frame(&header, &pixels));
            ranger.on_polled(io, &header, received_ns, scanned).await?;
            return Ok(Turn::Continue);
        }
        let (core, kept) = (&mut ranger.core, &mut ranger.kept);
        let received_ns = crate::now_ns();
        let polled = feed.poll(|header, pixels| {
            let result = core.scan_frame(header, pixels);
            let keep = matches!(result, Ok(None)) && kept.len() < FRAMES_KEPT_FOR_MODEL;
            if keep {
                kept.push_back((*header, pixels.to_vec()));
            }
            Scanned::Now { result, kept: keep }
        })?;
        ranger.report.feed = feed.counts;
        match polled {
            Some((header, scanned)) => {
                self.idle.on_frame();
                ranger.on_polled(io, &header, received_ns, scanned).await?
            }
            None => return Ok(feed.after_empty_poll(&mut self.idle, shutdown).await),
        }
        Ok(Turn::Continue)
    }

    fn report(&self) -> &RangerReport {
        &self.ranger.report
    }

    async fn stop(self) -> Result<RangerReport> {
        self.ranger.stop(self.io).await
    }
}
