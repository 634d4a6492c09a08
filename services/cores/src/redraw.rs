//! Redrawing the maps after a pose graph moved a robot's earlier scans, beside the merging: a
//! thread draws fresh grids from a snapshot of every robot's scans at their corrected poses;
//! when it is done, the scans merged meanwhile are drawn on top and the fresh grids replace
//! the old ones. Until then the old grids stay in use (slightly out of date, never blocked).
//! If more than [`CATCH_UP_HERE_SCANS`] were merged meanwhile, they are drawn on top beside
//! too (one more round on a thread, [`Redraw::catch_up_beside`]), and only the few merged
//! during that round on the merging thread: 40 scans drawn there held a merge 10–12 ms.
//!
//! A redraw starts from the frozen maps (issue 29), not from empty grids: the scans of
//! submaps the pose graph froze no longer move, so they are drawn once into a frozen base and
//! their beams are let go. The same thread first folds the scans frozen since into the base
//! (a fold may run alone, when no pose moved), then draws the live scans on a copy of it.

use mapping::grid::{Beam, GridConfig, OccupancyGrid};
use pose::Pose2;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::thread::JoinHandle;

/// One robot's scans as drawn: poses and their beams.
pub type Scans = (Vec<Pose2>, Vec<Arc<[Beam]>>);

/// Scans merged during a redraw that the merging thread draws on top itself; past this, they
/// are drawn beside first.
pub const CATCH_UP_HERE_SCANS: usize = 4;

/// Fresh grids and how many of each robot's scans they hold.
#[derive(Debug, Clone)]
pub struct Drawn {
    /// The merged map.
    pub merged: OccupancyGrid,
    /// Each robot's map and the number of its scans drawn.
    pub robots: BTreeMap<String, (OccupancyGrid, usize)>,
    /// The scans merged during the redraw were drawn on top beside already (once is enough).
    pub caught_up: bool,
}

impl Drawn {
    /// How many of `robot`'s scans it holds.
    pub fn scans_of(&self, robot: &str) -> usize {
        self.robots.get(robot).map_or(0, |(_, n)| *n)
    }
}

impl Drawn {
    /// No scans drawn.
    pub fn empty(config: GridConfig) -> Self {
        Self {
            merged: OccupancyGrid::new(config.forgetting_by_sight()),
            robots: BTreeMap::new(),
            caught_up: false,
        }
    }
}

/// Draws every robot's scans into its own grid and the merged one.
pub fn draw(config: GridConfig, snapshot: &BTreeMap<String, Scans>) -> Drawn {
    draw_on(config, Drawn::empty(config), snapshot)
}

/// What a redraw thread made: the frozen base with the newly frozen scans folded in, and
/// fresh grids (the base plus the live scans) if poses had moved.
#[derive(Debug)]
pub struct Redrawn {
    /// The new frozen base (none from a catch-up round).
    pub frozen: Option<Drawn>,
    /// Fresh grids holding every scan of the snapshot.
    pub fresh: Option<Drawn>,
}

/// What a redraw starts from: the frozen base, the scans to fold into it, and the live scans
/// to draw on a copy of it (`None`: a fold only).
#[derive(Debug)]
pub struct Snapshot {
    /// The frozen base now.
    pub base: Arc<Drawn>,
    /// Scans frozen since the base was drawn, per robot.
    pub fold: BTreeMap<String, Scans>,
    /// The live scans, per robot.
    pub live: Option<BTreeMap<String, Scans>>,
}

/// Folds and draws a snapshot (on the redraw's thread).
pub fn fold_and_draw(config: GridConfig, snapshot: Snapshot) -> Redrawn {
    let Snapshot { base, fold, live } = snapshot;
    let base = Arc::unwrap_or_clone(base);
    let frozen = if fold.values().all(|(poses, _)| poses.is_empty()) {
        base
    } else {
        draw_on(config, base, &fold)
    };
    let fresh = live.map(|live| draw_on(config, frozen.clone(), &live));
    Redrawn {
        frozen: Some(frozen),
        fresh,
    }
}

/// Draws each robot's scans in `since` on top of `drawn` (its scans after those drawn).
pub fn draw_on(config: GridConfig, mut drawn: Drawn, since: &BTreeMap<String, Scans>) -> Drawn {
    for (id, (poses, beams)) in since {
        let (grid, count) = drawn
            .robots
            .entry(id.clone())
            .or_insert_with(|| (OccupancyGrid::new(config), 0));
        for (pose, beams) in poses.iter().zip(beams) {
            grid.insert(pose, beams);
            drawn.merged.insert(pose, beams);
        }
        *count += poses.len();
    }
    drawn
}

/// A redraw in progress, or wanted.
#[derive(Debug, Default)]
pub struct Redraw {
    running: Option<JoinHandle<Redrawn>>,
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

    /// Starts a redraw from `snapshot` (its argument: whether fresh grids are wanted) if one
    /// is wanted or `fold` and none runs.
    pub fn start_if_wanted(&mut self, config: GridConfig, fold: bool, snapshot: impl FnOnce(bool) -> Snapshot) {
        if (self.wanted || fold) && self.running.is_none() {
            let snapshot = snapshot(std::mem::take(&mut self.wanted));
            self.running = Some(crate::background::spawn(move || fold_and_draw(config, snapshot)));
        }
    }

    /// Draws `since` on top of a finished redraw on a thread ([`draw_on`]); it is then taken
    /// again, [`Drawn::caught_up`].
    pub fn catch_up_beside(&mut self, config: GridConfig, drawn: Drawn, since: BTreeMap<String, Scans>) {
        self.running = Some(crate::background::spawn(move || Redrawn {
            frozen: None,
            fresh: Some(Drawn {
                caught_up: true,
                ..draw_on(config, drawn, &since)
            }),
        }));
    }

    /// The finished redraw, if one has finished (`wait`: waits for a running one). Count it in
    /// [`Self::finished`] once it replaces the maps.
    pub fn take_finished(&mut self, wait: bool) -> Option<Redrawn> {
        if !wait && !self.running.as_ref().is_some_and(JoinHandle::is_finished) {
            return None;
        }
        self.running.take()?.join().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mapping::grid::BeamKind;

    fn scans(robot: usize, from: usize, to: usize) -> Scans {
        let poses: Vec<Pose2> = (from..to)
            .map(|k| Pose2::new(0.2 * k as f64, robot as f64, 0.1 * k as f64))
            .collect();
        let beams = poses
            .iter()
            .map(|_| {
                (0..90)
                    .map(|i| Beam {
                        bearing_rad: f64::from(i) * 0.07,
                        range_m: 1.0 + 0.02 * f64::from(i),
                        kind: BeamKind::Hit,
                        laser: false,
                    })
                    .collect()
            })
            .collect();
        (poses, beams)
    }

    #[test]
    fn drawing_on_top_beside_gives_each_robot_the_map_of_drawing_everything_at_once() {
        let config = GridConfig::default();
        let (first, second): (BTreeMap<_, _>, BTreeMap<_, _>) = (
            (0..3).map(|r| (format!("r{r}"), scans(r, 0, 10))).collect(),
            // r3 only appears after the snapshot.
            (0..4).map(|r| (format!("r{r}"), scans(r, 10, 10 + 3 * r))).collect(),
        );
        let all: BTreeMap<_, _> = (0..4)
            .map(|r| (format!("r{r}"), scans(r, if r == 3 { 10 } else { 0 }, 10 + 3 * r)))
            .collect();
        // The merged map (which forgets by sight) in the order the scans go in: the
        // snapshot's, then those since.
        let mut merged = OccupancyGrid::new(config.forgetting_by_sight());
        for (poses, beams) in first.values().chain(second.values()) {
            for (pose, beams) in poses.iter().zip(beams) {
                merged.insert(pose, beams);
            }
        }
        let mut redraw = Redraw {
            running: Some(std::thread::spawn(move || Redrawn {
                frozen: None,
                fresh: Some(draw(config, &first)),
            })),
            ..Redraw::default()
        };
        let drawn = redraw.take_finished(true).and_then(|r| r.fresh).expect("drawn");
        assert!(!drawn.caught_up);
        redraw.catch_up_beside(config, drawn, second);
        let caught_up = redraw.take_finished(true).and_then(|r| r.fresh).expect("caught up");
        let expected = draw(config, &all);
        assert!(caught_up.caught_up);
        let cells = |g: &OccupancyGrid| g.clone().log_odds().cells.clone();
        assert!(cells(&caught_up.merged) == cells(&merged), "the merged map");
        for (id, (grid, n)) in &expected.robots {
            assert_eq!(caught_up.scans_of(id), *n, "{id}");
            assert!(cells(&caught_up.robots[id].0) == cells(grid), "{id}'s map");
        }
    }
}
