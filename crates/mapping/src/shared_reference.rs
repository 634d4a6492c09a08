//! The laser robots' map that camera robots match against, kept without a map on the merge
//! path: the last copy built (shared, never changed) and the scans added since. A closure
//! search needs the map as it is when it starts; copying the whole field (megabytes) for each
//! search cost the merging thread 1.5–3 ms a time on a busy host, and adding each laser scan to
//! it another 0.1–0.5 ms. Instead a search gets the copy and the list and builds its own map on
//! its thread; the map it builds becomes the next starting copy. Where no search runs, the
//! owner builds a copy beside the merging every [`COPY_EVERY_SCANS`] scans
//! ([`SharedReference::wants_copy`]). Every map built is the same scans added in the same order:
//! the same map, to the bit.

use crate::matcher::{ScanMatcher, WeightedPoint};
use pose::Pose2;
use std::sync::Arc;

type AddedScan = (Pose2, Arc<Vec<WeightedPoint>>);

/// Scans since the last built copy past which the owner should build one beside the merging
/// (≈ 20 s of a 10 Hz laser): the list stays short, and so does each search's building.
pub const COPY_EVERY_SCANS: usize = 200;

/// The reference map: its last built copy and the scans since (what a snapshot holds too).
#[derive(Debug, Clone)]
pub struct SharedReference {
    listed: ReferenceSnapshot,
}

/// What a search needs to build the reference as it was when the search started.
#[derive(Debug, Clone)]
pub struct ReferenceSnapshot {
    base: Arc<ScanMatcher>,
    /// Scans added to `base` (the first `base_adds` added).
    base_adds: usize,
    /// The scans added since `base`, in order.
    since: Vec<AddedScan>,
}

/// A reference a search built: the map after its first `adds` scans.
#[derive(Debug, Clone)]
pub struct BuiltReference {
    /// The map.
    pub matcher: Arc<ScanMatcher>,
    adds: usize,
}

impl SharedReference {
    /// An empty reference of `matcher`'s settings.
    pub fn new(matcher: ScanMatcher) -> Self {
        Self {
            listed: ReferenceSnapshot {
                base: Arc::new(matcher),
                base_adds: 0,
                since: Vec::new(),
            },
        }
    }

    /// The map as it is now, built here (a robot that joins starts from it: once per robot).
    pub fn build_now(&self) -> ScanMatcher {
        self.listed.drawn()
    }

    /// True before any point is added.
    pub fn is_empty(&self) -> bool {
        self.listed.is_empty()
    }

    /// Adds a scan seen from `pose` (see [`ScanMatcher::add`]): listed, not drawn.
    pub fn add(&mut self, pose: &Pose2, points: Arc<Vec<WeightedPoint>>) {
        self.listed.since.push((*pose, points));
    }

    /// True once [`COPY_EVERY_SCANS`] scans wait since the last copy: build a
    /// [`Self::snapshot`] beside the merging and [`Self::offer`] it.
    pub fn wants_copy(&self) -> bool {
        self.listed.since.len() >= COPY_EVERY_SCANS
    }

    /// The reference as it is now, for a search on another thread: no map is copied here
    /// (the copy's `Arc` and the list of scans since).
    pub fn snapshot(&self) -> ReferenceSnapshot {
        self.listed.clone()
    }

    /// A search's built copy becomes the starting point of the next snapshots if it is newer
    /// than the current one.
    pub fn offer(&mut self, built: BuiltReference) {
        let listed = &mut self.listed;
        if built.adds > listed.base_adds {
            listed.since.drain(..built.adds - listed.base_adds);
            listed.base = built.matcher;
            listed.base_adds = built.adds;
        }
    }
}

impl ReferenceSnapshot {
    /// A snapshot of a map no one else adds to (the synchronous path and tests).
    pub fn of(matcher: &ScanMatcher) -> Self {
        Self {
            base: Arc::new(matcher.clone()),
            base_adds: 0,
            since: Vec::new(),
        }
    }

    /// True if the map it builds has no points.
    pub fn is_empty(&self) -> bool {
        self.base.is_empty() && self.since.iter().all(|(_, points)| points.is_empty())
    }

    /// The map's points (one per point cell), without drawing its likelihood field (a
    /// snapshot of the state: see [`ScanMatcher::binned_points`]).
    pub fn mean_points(&self) -> Vec<WeightedPoint> {
        let base = self.base.mean_points();
        let since = (self.since.iter()).flat_map(|(pose, points)| points.iter().map(|p| pose.apply(p.x_m, p.y_m)));
        let all = base.iter().map(|p| (p.x_m, p.y_m)).chain(since);
        ScanMatcher::binned_points(all, self.base.config.point_cell_m)
    }

    /// The starting copy with the scans since drawn into a new map.
    fn drawn(&self) -> ScanMatcher {
        let mut matcher = (*self.base).clone();
        for (pose, points) in &self.since {
            matcher.add(pose, points);
        }
        matcher
    }

    /// The map: the starting copy (shared as it is if nothing was added since) plus the scans
    /// added since. Run it on the searching thread.
    pub fn build(self) -> BuiltReference {
        let adds = self.base_adds + self.since.len();
        let matcher = if self.since.is_empty() {
            self.base
        } else {
            Arc::new(self.drawn())
        };
        BuiltReference { matcher, adds }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matcher::MatcherConfig;
    use crate::matcher::tests::room_scan;

    fn pose(k: usize) -> Pose2 {
        Pose2::new(0.3 * k as f64, 0.1 * k as f64, 0.05 * k as f64)
    }

    #[test]
    fn a_built_snapshot_is_the_map_at_its_time_and_seeds_the_next() {
        let mut shared = SharedReference::new(ScanMatcher::new(MatcherConfig::default()));
        assert!(shared.is_empty() && shared.snapshot().is_empty());
        let mut direct = ScanMatcher::new(MatcherConfig::default());
        let add = |shared: &mut SharedReference, direct: &mut ScanMatcher, k: usize| {
            let points = room_scan(&pose(k % 7));
            direct.add(&pose(k), &points);
            shared.add(&pose(k), Arc::new(points));
        };
        for k in 0..3 {
            add(&mut shared, &mut direct, k);
        }
        let first = shared.snapshot();
        let at_first = direct.clone();
        add(&mut shared, &mut direct, 3);
        let built = first.build();
        assert!(
            *built.matcher == at_first,
            "the snapshot's map is the map when it was taken"
        );
        assert!(*built.matcher != direct, "and lacks the later scan");
        assert!(shared.build_now() == direct, "the map now is every scan, in order");
        shared.offer(built);
        assert_eq!(
            shared.listed.since.len(),
            1,
            "the next snapshot starts from the built copy"
        );
        assert!(*shared.snapshot().build().matcher == direct);
        assert!(shared.build_now() == direct);
        // The owner is told to build a copy before the list grows long.
        while !shared.wants_copy() {
            let k = shared.listed.base_adds + shared.listed.since.len();
            add(&mut shared, &mut direct, k);
        }
        assert_eq!(shared.listed.since.len(), COPY_EVERY_SCANS);
        shared.offer(shared.snapshot().build());
        assert!(shared.listed.since.is_empty() && *shared.listed.base == direct);
        // An older copy offered late does not replace a newer one.
        shared.offer(ReferenceSnapshot::of(&ScanMatcher::new(MatcherConfig::default())).build());
        assert!(*shared.listed.base == direct);
    }
}
