//! Which frames a learner learns from (issue 32): at most one every [`LEARNING_PERIOD_NS`]
//! (0.5 s), so that every count of frames a learner keeps — the trainer's warm-up, its
//! calibration frames, a histogram's half-life, a ranger's self-supervision — means the same
//! time whatever the camera's frame rate. At the shipped 2 frames/s every frame is a learning
//! frame (the old defaults hold unchanged); at 10 frames/s every fifth; a slower camera learns
//! from every frame it has. Scanning is not paced: every frame is still scanned.
//!
//! A frame is admitted from [`LEARNING_JITTER_NS`] before it is due, so real-time stamps that
//! jitter around 0.5 s apart all count. A stamp that goes backwards (a restarted driver, a
//! glitch) restarts the clock rather than stopping learning until the old stamps come round
//! again; so does one from far ahead, once stamps return to the present.

/// Learning frames are at most this far apart on average, nanoseconds.
pub const LEARNING_PERIOD_NS: u64 = 500_000_000;
/// A frame this much earlier than due is still admitted, nanoseconds.
pub const LEARNING_JITTER_NS: u64 = 150_000_000;

/// The time a learner goes by for a frame, nanoseconds: its number at the camera's nominal
/// rate where that is known (a simulated camera: a lock-step run stamps frames with the wall
/// clock, as fast or slow as the host runs), else its capture stamp.
pub fn learning_time_ns(seq: u64, stamp_ns: u64, camera_frame_rate_hz: Option<f64>) -> u64 {
    match camera_frame_rate_hz {
        Some(hz) if hz.is_finite() && hz > 0.0 => (seq as f64 * 1e9 / hz).min(u64::MAX as f64) as u64,
        _ => stamp_ns,
    }
}

/// When the next learning frame is due.
#[derive(Debug, Clone, Default)]
pub struct LearningClock {
    due_ns: Option<u64>,
    last_ns: Option<u64>,
}

impl LearningClock {
    /// Whether the frame stamped `stamp_ns` is a learning frame (and, if so, counts it).
    pub fn admit(&mut self, stamp_ns: u64) -> bool {
        // (`due_ns` and `last_ns` are set together: the first frame starts the clock.)
        let restart = self.last_ns.is_none_or(|last| stamp_ns < last);
        let due = self.due_ns.unwrap_or(0);
        if !restart && stamp_ns.saturating_add(LEARNING_JITTER_NS) < due {
            return false;
        }
        // On the regular beat; after a gap (frames dropped, a slow camera) no sooner than a
        // period after this frame, less the jitter, so the beat does not race to catch up.
        let after_this = stamp_ns.saturating_add(LEARNING_PERIOD_NS);
        self.due_ns = Some(if restart {
            after_this
        } else {
            due.saturating_add(LEARNING_PERIOD_NS)
                .max(after_this - LEARNING_JITTER_NS)
        });
        self.last_ns = Some(stamp_ns);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn admitted(rate_hz: f64, seconds: f64, jitter_ns: impl Fn(u64) -> i64) -> Vec<u64> {
        let mut clock = LearningClock::default();
        let n = (seconds * rate_hz) as u64;
        (0..n)
            .filter(|&k| {
                let stamp = (k as f64 / rate_hz * 1e9) as i64 + jitter_ns(k);
                clock.admit(stamp.max(0) as u64)
            })
            .collect()
    }

    #[test]
    fn two_learning_frames_a_second_at_any_rate_from_two_up_every_frame_below() {
        assert_eq!(admitted(2.0, 60.0, |_| 0).len(), 120, "2 frames/s: every frame");
        assert_eq!(admitted(1.0, 60.0, |_| 0).len(), 60, "1 frame/s: every frame");
        for rate in [3.0, 5.0, 10.0, 25.0, 30.0] {
            let n = admitted(rate, 60.0, |_| 0).len();
            assert!((119..=121).contains(&n), "{rate} frames/s: {n} in 60 s");
        }
        assert_eq!(
            admitted(10.0, 2.0, |_| 0),
            vec![0, 4, 9, 14, 19],
            "every fifth at 10 frames/s"
        );
    }

    #[test]
    fn real_time_jitter_keeps_every_frame_at_two_per_second() {
        // +-60 ms around the beat, an alternating pattern.
        let jitter = |k: u64| if k.is_multiple_of(2) { 60_000_000 } else { -60_000_000 };
        assert_eq!(admitted(2.0, 60.0, jitter).len(), 120);
    }

    #[test]
    fn stamps_that_go_backwards_or_jump_ahead_do_not_stop_learning() {
        let mut clock = LearningClock::default();
        assert!(clock.admit(10_000_000_000));
        // A glitch from next century, then the present again.
        assert!(clock.admit(4_000_000_000_000_000_000));
        assert!(clock.admit(10_500_000_000), "back to the present: admitted");
        assert!(!clock.admit(10_600_000_000));
        assert!(clock.admit(11_000_000_000));
        // A restarted driver: stamps from zero.
        assert!(clock.admit(0));
        assert!(clock.admit(500_000_000));
    }
}
