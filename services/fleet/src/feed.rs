//! A frame consumer's end of the iceoryx2 frame service: receives frames in shared memory,
//! drops duplicates, counts gaps, and acknowledges every frame so that a lock-step simulator
//! knows when to render the next one. While idle it repeats its request, so that a frame lost
//! before the subscriber was connected (or a consumer restarted after a crash) is sent again.

use crate::seq_window::{SeqVerdict, SeqWindow};
use proto::{FrameAck, FrameHeader};
use std::time::{Duration, Instant};
use transport::{AckPublisher, FrameBus, FrameSubscriber, TransportError};

/// Silence after which the consumer repeats its request.
pub const REQUEST_REPEAT: Duration = Duration::from_millis(250);

/// Silence after which a consumer says once where it listens (re-armed by the next frame).
pub const NO_FRAME_WARNING: Duration = Duration::from_secs(5);

/// Empty polls in a row after a stop request before a consumer stops (the frames already in
/// shared memory are drained first).
pub const IDLE_POLLS_TO_STOP: u32 = 20;

/// The longest a consumer waits on the driver's frame notification before it polls anyway (the
/// zenoh inputs, the status file and a repeated request are looked at then). With a driver that
/// notifies, a consumer at 10 frames/s wakes ~3 times between two frames instead of ~28.
pub const FRAME_EVENT_WAIT: Duration = Duration::from_millis(50);

/// The sleep after the first empty poll since a frame.
pub const IDLE_SLEEP_MIN: Duration = Duration::from_micros(500);

/// The longest sleep between two empty polls: what a frame that comes while a consumer sleeps
/// may wait at most.
pub const IDLE_SLEEP_MAX: Duration = Duration::from_millis(4);

/// How long a consumer sleeps after an empty poll: [`IDLE_SLEEP_MIN`] after a frame, doubling
/// with every empty poll up to [`IDLE_SLEEP_MAX`]. A poll (shared memory, the zenoh
/// subscribers, the status) costs ~20 µs of CPU: polling every 0.5 ms made a ranger at
/// 10 frames/s spend ~4 ms of CPU per frame waiting (issue 30); backing off, it wakes ~28
/// times between two frames instead of ~200.
#[derive(Debug, Clone, Copy)]
pub struct IdleBackoff {
    next: Duration,
    /// Empty polls since the shutdown.
    empty_after_shutdown: u32,
}

impl Default for IdleBackoff {
    fn default() -> Self {
        Self {
            next: IDLE_SLEEP_MIN,
            empty_after_shutdown: 0,
        }
    }
}

impl IdleBackoff {
    /// A frame came: the next sleep is the shortest again.
    pub fn on_frame(&mut self) {
        self.next = IDLE_SLEEP_MIN;
    }

    /// Whether the feed is drained: more than [`IDLE_POLLS_TO_STOP`] empty polls since the
    /// shutdown (a frame delivered before it is still taken).
    pub fn drained(&mut self, shutdown: &crate::Shutdown) -> bool {
        if shutdown.is_set() {
            self.empty_after_shutdown += 1;
        }
        self.empty_after_shutdown > IDLE_POLLS_TO_STOP
    }

    /// The sleep after this empty poll (the one after it twice as long, up to the cap).
    pub fn sleep_for(&mut self) -> Duration {
        let now = self.next;
        self.next = (now * 2).min(IDLE_SLEEP_MAX);
        now
    }
}

/// What the feed counted.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct FeedCounts {
    /// Frames handed to the consumer.
    pub frames_used: u64,
    /// Frames skipped by sequence number (the simulator ran ahead or the buffer overflowed).
    pub frames_dropped: u64,
    /// Frames received twice (a repeated request crossed the frame) and ignored.
    pub frames_duplicate: u64,
    /// Frames whose header disagreed with the payload or the camera.
    pub frames_rejected: u64,
    /// Frames whose header was well formed but whose pose was not finite or far off (a
    /// glitching base driver): rejected and acknowledged like a bad header, but counted apart,
    /// since they are the sensor's fault, not a misconfigured driver's.
    #[serde(default)]
    pub frames_implausible: u64,
    /// Frames far ahead of the expected one, ignored (a glitch or a forged sequence number;
    /// `seq_window`).
    #[serde(default)]
    pub frames_out_of_window: u64,
    /// Times the sequence was re-anchored (a driver that restarted its count or jumped).
    #[serde(default)]
    pub sequence_resyncs: u64,
}

/// One robot's frames and the acknowledgements back to its simulator.
#[derive(Debug)]
pub struct FrameFeed {
    frames: FrameSubscriber,
    acks: AckPublisher,
    consumer_id: u64,
    window: SeqWindow,
    last_activity: Instant,
    last_frame: Instant,
    said_no_frame: bool,
    prefix: String,
    rejections_log: transport::log_limit::LogLimiter,
    /// Counts so far.
    pub counts: FeedCounts,
}

impl FrameFeed {
    /// Subscribes to `robot_id`'s frames (`width` x `height` RGB8) and announces itself.
    pub fn open(bus: &FrameBus, fleet: &str, robot_id: &str, width: u32, height: u32) -> Result<Self, TransportError> {
        let frames = FrameSubscriber::open(bus, fleet, robot_id, width, height)?;
        let acks = AckPublisher::open(bus, fleet, robot_id)?;
        let consumer_id = crate::now_ns() ^ u64::from(std::process::id()).rotate_left(32);
        let feed = Self {
            frames,
            acks,
            consumer_id,
            window: SeqWindow::default(),
            last_activity: Instant::now(),
            last_frame: Instant::now(),
            said_no_frame: false,
            prefix: bus.prefix().to_owned(),
            rejections_log: transport::log_limit::LogLimiter::new(Duration::from_secs(1)),
            counts: FeedCounts::default(),
        };
        feed.request()?;
        Ok(feed)
    }

    /// After [`NO_FRAME_WARNING`] without a frame, says once which service and prefix this
    /// consumer listens on and how many publishers are connected (a wrong prefix or fleet name
    /// shows as 0).
    fn say_if_silent(&mut self) {
        if self.said_no_frame || self.last_frame.elapsed() < NO_FRAME_WARNING {
            return;
        }
        self.said_no_frame = true;
        tracing::warn!(
            service = self.frames.service_name(),
            iox_prefix = %self.prefix,
            publishers_connected = self.frames.publishers(),
            frames_so_far = self.counts.frames_used,
            "no frame for {} s",
            NO_FRAME_WARNING.as_secs()
        );
    }

    /// Waits for the driver's "a frame was sent" up to `timeout`; returns at once with
    /// [`transport::Woken::NoNotifier`] when no driver notifies (then poll with
    /// [`IdleBackoff`]). Blocking: call it through `tokio::task::block_in_place`.
    pub fn wait(&self, timeout: Duration) -> Result<transport::Woken, TransportError> {
        self.frames.wait(timeout)
    }

    /// After an empty poll: [`Turn::Stop`](crate::host::Turn) once drained after `shutdown`
    /// ([`IdleBackoff::drained`]), else [`FrameFeed::idle`] and go on.
    pub async fn after_empty_poll(&mut self, idle: &mut IdleBackoff, shutdown: &crate::Shutdown) -> crate::host::Turn {
        if idle.drained(shutdown) {
            return crate::host::Turn::Stop;
        }
        self.idle(idle, shutdown.is_set()).await;
        crate::host::Turn::Continue
    }

    /// Sleeps until the next frame is likely there: on the driver's notification (at most
    /// [`FRAME_EVENT_WAIT`], or the back-off after a stop request so that draining is quick),
    /// or, with no driver notifying (a foreign camera), the back-off's sleep.
    /// A failed wait is logged (at most once a second) and replaced by the back-off's sleep:
    /// the frames are polled as before the event existed.
    pub async fn idle(&mut self, idle: &mut IdleBackoff, stopping: bool) {
        let backoff = idle.sleep_for();
        let timeout = if stopping { backoff } else { FRAME_EVENT_WAIT };
        let woken = tokio::task::block_in_place(|| self.wait(timeout));
        let poll_instead = match woken {
            Ok(woken) => woken == transport::Woken::NoNotifier,
            Err(e) => {
                if let Some(held_back) = self.rejections_log.allow("frame event", Instant::now()) {
                    tracing::warn!(error = %e, more_since_last_line = held_back, "waiting for a frame failed: polling");
                }
                true
            }
        };
        if poll_instead {
            tokio::time::sleep(backoff).await;
        }
    }

    fn request(&self) -> Result<(), TransportError> {
        self.acks.send(FrameAck {
            consumer_id: self.consumer_id,
            next_seq: self.window.next_seq(),
        })
    }

    /// Runs `use_frame` on the next new frame, if any, then acknowledges it. A rejected frame
    /// is counted, logged and acknowledged (the simulator must not stall on it).
    pub fn poll<R>(
        &mut self,
        use_frame: impl FnOnce(&FrameHeader, &[u8]) -> R,
    ) -> Result<Option<(FrameHeader, R)>, TransportError> {
        let window = &mut self.window;
        let received = self.frames.try_receive(|header, pixels| {
            let verdict = window.judge(header.seq);
            let result = matches!(verdict, SeqVerdict::Take { .. }).then(|| use_frame(header, pixels));
            (*header, verdict, result)
        });
        let (header, verdict, result) = match received {
            Ok(None) => {
                self.say_if_silent();
                if self.last_activity.elapsed() >= REQUEST_REPEAT {
                    self.request()?;
                    self.last_activity = Instant::now();
                }
                return Ok(None);
            }
            Ok(Some(received)) => received,
            Err(TransportError::Frame { robot, seq, source }) => {
                self.counts.frames_implausible += u64::from(matches!(source, proto::FrameError::Pose { .. }));
                self.counts.frames_rejected = self.frames.rejected.saturating_sub(self.counts.frames_implausible);
                // At most one line a second: a misconfigured driver sends every frame wrong.
                if let Some(held_back) = self.rejections_log.allow("frame", Instant::now()) {
                    tracing::error!(robot, seq, error = %source, more_rejected_since_last_line = held_back, "rejected a frame");
                }
                self.window.skip_rejected(seq);
                self.last_activity = Instant::now();
                self.last_frame = self.last_activity;
                self.request()?;
                return Ok(None);
            }
            Err(e) => return Err(e),
        };
        self.last_activity = Instant::now();
        self.last_frame = self.last_activity;
        self.said_no_frame = false;
        let (SeqVerdict::Take { dropped, resynced }, Some(result)) = (verdict, result) else {
            if verdict == SeqVerdict::Duplicate {
                self.counts.frames_duplicate += 1;
                tracing::debug!(seq = header.seq, "duplicate frame ignored");
            } else {
                self.counts.frames_out_of_window += 1;
                if let Some(held_back) = self.rejections_log.allow("window", Instant::now()) {
                    tracing::warn!(
                        seq = header.seq,
                        expected = self.window.next_seq(),
                        more_ignored_since_last_line = held_back,
                        "frame far ahead of the expected one ignored"
                    );
                }
            }
            self.request()?;
            return Ok(None);
        };
        self.counts.frames_dropped += dropped;
        if resynced {
            self.counts.sequence_resyncs += 1;
            tracing::warn!(
                seq = header.seq,
                "frame sequence re-anchored (the driver restarted its count)"
            );
        }
        self.counts.frames_used += 1;
        self.request()?;
        Ok(Some((header, result)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use transport::FramePublisher;

    #[test]
    fn a_real_time_consumer_counts_the_frames_it_missed_by_their_sequence_numbers() {
        let prefix = format!("omrfeed{}_{:x}_", std::process::id(), crate::now_ns() % 0xFFFF_FFFF);
        let bus = FrameBus::new(&prefix).expect("bus");
        let (w, h) = (8, 6);
        let mut feed = FrameFeed::open(&bus, "feedtest", "r1", w, h).expect("feed");
        let frames = FramePublisher::open(&bus, "feedtest", "r1", w, h).expect("publisher");
        frames.update_connections().expect("connections");
        let send = |seq: u64| {
            frames
                .publish(
                    FrameHeader::rgb8("r1", seq, crate::now_ns(), w, h),
                    |px: &mut [u8]| {
                        px.fill(seq as u8);
                        Ok::<(), String>(())
                    },
                )
                .expect("publish");
        };
        let mut used = Vec::new();
        let take = |feed: &mut FrameFeed, used: &mut Vec<u64>| {
            while let Some((header, first_byte)) = feed.poll(|_, px| px[0]).expect("poll") {
                assert_eq!(u64::from(first_byte), header.seq, "the pixels of that very frame");
                used.push(header.seq);
            }
        };
        // A driver that does not wait: frames 2 and 3 never reach the consumer (the driver ran
        // ahead, a restart skipped them), then a burst larger than the subscriber's buffer.
        for seq in [0, 1, 4, 5] {
            send(seq);
            take(&mut feed, &mut used);
        }
        assert_eq!(used, vec![0, 1, 4, 5]);
        assert_eq!(feed.counts.frames_dropped, 2, "{:?}", feed.counts);
        for seq in 6..40 {
            send(seq);
        }
        take(&mut feed, &mut used);
        let c = feed.counts;
        assert_eq!(used.last(), Some(&39), "the newest frame is kept: {used:?}");
        assert!(c.frames_dropped > 2, "the burst overflowed the buffer: {c:?}");
        assert_eq!(
            c.frames_used + c.frames_dropped,
            40,
            "every frame used or counted missing: {c:?}"
        );
        drop((feed, frames));
        FrameBus::remove_prefix(&prefix).expect("clean up");
    }
}
