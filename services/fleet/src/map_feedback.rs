//! Lock step's map feedback: a lock-step ranger holds its next frame until the aggregator's
//! pose correction covers one of its last [`LAG_SCANS`] + 1 scans, so that the fleet's map
//! reaches it (its map pose, the map updates that teach its colours) after the same number of
//! its own scans whatever the host's load. Without it the feedback followed the wall clock:
//! an idle host ran a small fleet's route before the first correction arrived, a busy one
//! after several (issue 30's teaching then varied from run to run).
//!
//! The aggregator of a lock-step run publishes its map updates and corrections after every
//! batch of merges (`fleet::aggregator`), so a hold lasts one merge and one round trip. The
//! gate is armed by the first correction taken (a run without an aggregator never waits); a
//! hold past its timeout (an aggregator killed, still replaying) is counted and disarms the gate
//! until a newer correction comes.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Scans a correction may lag behind the frame about to be scanned.
pub const LAG_SCANS: usize = 2;

/// Holds at most this long for one correction.
pub const HOLD_TIMEOUT: Duration = Duration::from_secs(5);

/// What the gate did (the ranger's report).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FeedbackCounts {
    /// Frames held for a correction.
    pub holds: u64,
    /// Holds given up after [`HOLD_TIMEOUT`].
    pub timeouts: u64,
}

/// The gate.
#[derive(Debug, Clone)]
pub struct FeedbackGate {
    lag_scans: usize,
    timeout: Duration,
    /// Stamps of the last `lag_scans + 1` scans published, oldest first.
    published_ns: VecDeque<u64>,
    /// The correction's scan stamp when last seen.
    last_correction_ns: Option<u64>,
    armed: bool,
    holding_since: Option<Instant>,
    /// What it did.
    pub counts: FeedbackCounts,
}

impl Default for FeedbackGate {
    fn default() -> Self {
        Self::new(LAG_SCANS, HOLD_TIMEOUT)
    }
}

impl FeedbackGate {
    /// A gate letting corrections lag `lag_scans` scans, holding at most `timeout` for one.
    pub fn new(lag_scans: usize, timeout: Duration) -> Self {
        Self {
            lag_scans,
            timeout,
            published_ns: VecDeque::with_capacity(lag_scans + 2),
            last_correction_ns: None,
            armed: false,
            holding_since: None,
            counts: FeedbackCounts::default(),
        }
    }

    /// A scan of capture stamp `stamp_ns` was published.
    pub fn on_published(&mut self, stamp_ns: u64) {
        self.published_ns.push_back(stamp_ns);
        while self.published_ns.len() > self.lag_scans + 1 {
            self.published_ns.pop_front();
        }
    }

    /// Whether to hold the next frame, given the stamp of the scan the correction in use is
    /// for (`None`: none taken) at `now`.
    pub fn hold(&mut self, correction_ns: Option<u64>, now: Instant) -> bool {
        if correction_ns.is_some() && correction_ns > self.last_correction_ns {
            self.last_correction_ns = correction_ns;
            self.armed = true;
        }
        let due_ns = match self.published_ns.len() > self.lag_scans {
            true => self.published_ns.front().copied(),
            false => None,
        };
        let (true, Some(due_ns), Some(have_ns)) = (self.armed, due_ns, self.last_correction_ns) else {
            self.holding_since = None;
            return false;
        };
        if have_ns >= due_ns {
            self.holding_since = None;
            return false;
        }
        let since = *self.holding_since.get_or_insert_with(|| {
            self.counts.holds += 1;
            now
        });
        if now.duration_since(since) > self.timeout {
            self.counts.timeouts += 1;
            self.armed = false;
            self.holding_since = None;
            return false;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gate_holds_until_the_correction_covers_the_scan_lag_scans_back() {
        let mut gate = FeedbackGate::new(2, Duration::from_secs(5));
        let t0 = Instant::now();
        assert!(!gate.hold(None, t0), "no correction yet: never armed");
        for stamp in [10, 20, 30] {
            gate.on_published(stamp);
        }
        assert!(!gate.hold(None, t0), "still unarmed");
        assert!(!gate.hold(Some(10), t0), "armed, and the correction covers scan 10");
        gate.on_published(40);
        assert!(gate.hold(Some(10), t0), "scan 20 is due");
        assert!(gate.hold(Some(10), t0 + Duration::from_millis(10)), "one hold, still");
        assert!(!gate.hold(Some(20), t0 + Duration::from_millis(20)), "it came");
        assert_eq!(gate.counts, FeedbackCounts { holds: 1, timeouts: 0 });
    }

    #[test]
    fn a_hold_past_its_timeout_disarms_the_gate_until_a_newer_correction() {
        let mut gate = FeedbackGate::new(1, Duration::from_secs(5));
        let t0 = Instant::now();
        gate.on_published(10);
        assert!(!gate.hold(Some(10), t0));
        gate.on_published(20);
        gate.on_published(30);
        assert!(gate.hold(Some(10), t0));
        assert!(
            !gate.hold(Some(10), t0 + Duration::from_secs(6)),
            "the aggregator is gone"
        );
        gate.on_published(40);
        assert!(
            !gate.hold(Some(10), t0 + Duration::from_secs(7)),
            "disarmed: no second wait"
        );
        assert!(
            gate.hold(Some(20), t0 + Duration::from_secs(8)),
            "a newer correction re-arms it"
        );
        assert_eq!(gate.counts, FeedbackCounts { holds: 2, timeouts: 1 });
    }
}
