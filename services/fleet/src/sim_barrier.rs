//! Lock step's fleet-wide barrier. Each simulator driver paces to its own consumer, so without
//! a barrier a fast camera robot runs its route to the end while the trainer, the slowest, is
//! still at its start: the merged map then mixes views of different simulated times, and in a
//! world that changes the trainer keeps drawing what the cameras saw leave long ago.
//!
//! Every driver publishes the simulated time of the next frame it will send (after its
//! consumer acknowledged the one before) on the fleet's clock, and sends a frame only while no
//! other driver is more than [`LEAD_FRAMES`] frames behind it. A driver that has not moved for
//! [`STALLED_AFTER`] (killed, or its consumer holding frames until the trainer's first model
//! arrives) is not waited for until it moves again, so the barrier can never deadlock the
//! fleet; a driver never heard of (an external camera) is not waited for at all.

use proto::{SimProgress, id_of};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// How far (frames) a driver may run ahead of the slowest other driver.
pub const LEAD_FRAMES: u64 = 1;

/// A driver whose clock has not moved for this long is not waited for until it moves.
pub const STALLED_AFTER: Duration = Duration::from_secs(3);

/// Drivers one barrier tracks; progress from further drivers is counted and ignored.
pub const MAX_PEERS: usize = transport::sim_clock::SIM_CLOCK_MAX_DRIVERS;

/// What the barrier did (in the driver's report).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BarrierCounts {
    /// Frames held back for a slower driver.
    pub waits: u64,
    /// Wall time spent holding them, seconds.
    pub waited_s: f64,
    /// Times a stalled driver was passed without waiting.
    pub stalled_passed: u64,
    /// Progress samples ignored: from a driver past [`MAX_PEERS`].
    pub peers_ignored: u64,
}

#[derive(Debug, Clone, Copy)]
struct Peer {
    next_frame_ns: u64,
    driver_id: u64,
    moved_at: Instant,
}

/// One driver's view of where the others are on the simulated clock.
#[derive(Debug)]
pub struct FleetClock {
    robot_id: String,
    peers: BTreeMap<String, Peer>,
    /// What it did.
    pub counts: BarrierCounts,
}

impl FleetClock {
    /// The clock of the driver of `robot_id` (its own progress is ignored when read back).
    pub fn new(robot_id: &str) -> Self {
        Self {
            robot_id: robot_id.to_owned(),
            peers: BTreeMap::new(),
            counts: BarrierCounts::default(),
        }
    }

    /// Takes one driver's progress, read at `now`.
    pub fn observe(&mut self, progress: SimProgress, now: Instant) {
        let id = id_of(&progress.robot_id);
        if id == self.robot_id {
            return;
        }
        if !self.peers.contains_key(&id) && self.peers.len() >= MAX_PEERS {
            self.counts.peers_ignored += 1;
            return;
        }
        let peer = self.peers.entry(id).or_insert(Peer {
            next_frame_ns: progress.next_frame_ns,
            driver_id: progress.driver_id,
            moved_at: now,
        });
        if peer.next_frame_ns != progress.next_frame_ns || peer.driver_id != progress.driver_id {
            *peer = Peer {
                next_frame_ns: progress.next_frame_ns,
                driver_id: progress.driver_id,
                moved_at: now,
            };
        }
    }

    /// The other driver this one must wait for before sending the frame at `next_frame_ns`
    /// (more than `lead_ns` behind it and not stalled), if any.
    pub fn waiting_for(&self, next_frame_ns: u64, lead_ns: u64, now: Instant) -> Option<&str> {
        self.behind(next_frame_ns, lead_ns)
            .find(|(_, p)| now.saturating_duration_since(p.moved_at) < STALLED_AFTER)
            .map(|(id, _)| id.as_str())
    }

    /// Whether some driver behind by more than `lead_ns` is stalled (passed without waiting).
    pub fn passes_stalled(&self, next_frame_ns: u64, lead_ns: u64, now: Instant) -> bool {
        self.behind(next_frame_ns, lead_ns)
            .any(|(_, p)| now.saturating_duration_since(p.moved_at) >= STALLED_AFTER)
    }

    /// The drivers still on their route more than `lead_ns` behind `next_frame_ns`.
    fn behind(&self, next_frame_ns: u64, lead_ns: u64) -> impl Iterator<Item = (&String, &Peer)> {
        self.peers.iter().filter(move |(_, p)| {
            p.next_frame_ns != SimProgress::DONE_NS && p.next_frame_ns.saturating_add(lead_ns) < next_frame_ns
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::id_bytes;

    fn progress(id: &str, next_frame_ns: u64, driver_id: u64) -> SimProgress {
        SimProgress {
            robot_id: id_bytes(id),
            next_frame_ns,
            driver_id,
        }
    }

    const FRAME_NS: u64 = 500_000_000;

    #[test]
    fn a_driver_waits_for_one_more_than_a_frame_behind_and_not_for_one_a_frame_behind() {
        let t0 = Instant::now();
        let mut clock = FleetClock::new("r1");
        clock.observe(progress("t1", 3 * FRAME_NS, 7), t0);
        clock.observe(progress("r1", 0, 1), t0);
        assert_eq!(clock.waiting_for(4 * FRAME_NS, FRAME_NS, t0), None, "one frame ahead");
        assert_eq!(clock.waiting_for(5 * FRAME_NS, FRAME_NS, t0), Some("t1"), "two ahead");
        clock.observe(progress("t1", 4 * FRAME_NS, 7), t0);
        assert_eq!(clock.waiting_for(5 * FRAME_NS, FRAME_NS, t0), None, "it moved");
        clock.observe(progress("t1", SimProgress::DONE_NS, 7), t0);
        assert_eq!(
            clock.waiting_for(100 * FRAME_NS, FRAME_NS, t0),
            None,
            "its route is over"
        );
    }

    #[test]
    fn a_stalled_driver_is_passed_until_it_moves_again_and_a_restarted_one_counts_as_moved() {
        let t0 = Instant::now();
        let mut clock = FleetClock::new("t1");
        clock.observe(progress("r1", 0, 1), t0);
        let later = t0 + STALLED_AFTER;
        assert_eq!(clock.waiting_for(5 * FRAME_NS, FRAME_NS, t0), Some("r1"));
        assert_eq!(clock.waiting_for(5 * FRAME_NS, FRAME_NS, later), None, "stalled");
        assert!(clock.passes_stalled(5 * FRAME_NS, FRAME_NS, later));
        clock.observe(progress("r1", 0, 1), later);
        assert_eq!(
            clock.waiting_for(5 * FRAME_NS, FRAME_NS, later),
            None,
            "the same progress again is no move"
        );
        clock.observe(progress("r1", FRAME_NS, 1), later);
        assert_eq!(clock.waiting_for(5 * FRAME_NS, FRAME_NS, later), Some("r1"), "it moved");
        let restarted = later + STALLED_AFTER;
        clock.observe(progress("r1", FRAME_NS, 2), restarted);
        assert_eq!(
            clock.waiting_for(5 * FRAME_NS, FRAME_NS, restarted),
            Some("r1"),
            "a new driver"
        );
    }

    #[test]
    fn drivers_past_the_bound_are_counted_and_ignored() {
        let t0 = Instant::now();
        let mut clock = FleetClock::new("me");
        for i in 0..MAX_PEERS + 3 {
            clock.observe(progress(&format!("r{i}"), 0, 1), t0);
        }
        assert_eq!(clock.peers.len(), MAX_PEERS);
        assert_eq!(clock.counts.peers_ignored, 3);
    }
}
