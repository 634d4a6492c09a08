//! Redrawing the maps after a pose graph moved a robot's earlier scans, beside the merging: a
//! thread draws fresh grids from a snapshot of every robot's scans at their corrected poses;
//! when it is done, the scans merged meanwhile are drawn on top and the fresh grids replace
//! the old ones. Until then the old grids stay in use (slightly out of date, never blocked).

use mapping::grid::{Beam, GridConfig, OccupancyGrid};
use pose::Pose2;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::thread::JoinHandle;

/// One robot's scans as drawn: poses and their beams.
pub type Scans = (Vec<Pose2>, Vec<Arc<[Beam]>>);

/// Fresh grids and how many of each robot's scans they hold.
#[derive(Debug)]
pub struct Drawn {
    /// The merged map.
    pub merged: OccupancyGrid,
    /// Each robot's map and the number of its scans drawn.
    pub robots: BTreeMap<String, (OccupancyGrid, usize)>,
}

/// Draws every robot's scans into its own grid and the merged one.
pub fn draw(config: GridConfig, snapshot: &BTreeMap<String, Scans>) -> Drawn {
    let mut merged = OccupancyGrid::new(config);
    let mut robots = BTreeMap::new();
    for (id, (poses, beams)) in snapshot {
        let mut grid = OccupancyGrid::new(config);
        for (pose, beams) in poses.iter().zip(beams) {
            grid.insert(pose, beams);
            merged.insert(pose, beams);
        }
        robots.insert(id.clone(), (grid, poses.len()));
    }
    Drawn { merged, robots }
}

/// A redraw in progress, or wanted.
#[derive(Debug, Default)]
pub struct Redraw {
    running: Option<JoinHandle<Drawn>>,
    /// Poses moved since the last snapshot was taken.
    pub wanted: bool,
    /// Redraws finished.
    pub finished: u64,
}

impl Redraw {
    /// A redraw runs or is wanted.
    pub fn busy(&self) -> bool {
        self.wanted || self.running.is_some()
    }

    /// Starts a redraw from `snapshot` if one is wanted and none runs.
    pub fn start_if_wanted(&mut self, config: GridConfig, snapshot: impl FnOnce() -> BTreeMap<String, Scans>) {
        if self.wanted && self.running.is_none() {
            self.wanted = false;
            let snapshot = snapshot();
            self.running = Some(crate::background::spawn(move || draw(config, &snapshot)));
        }
    }

    /// The finished redraw, if one has finished (`wait`: waits for a running one).
    pub fn take_finished(&mut self, wait: bool) -> Option<Drawn> {
        if !wait && !self.running.as_ref().is_some_and(JoinHandle::is_finished) {
            return None;
        }
        let drawn = self.running.take()?.join().ok()?;
        self.finished += 1;
        Some(drawn)
    }
}
