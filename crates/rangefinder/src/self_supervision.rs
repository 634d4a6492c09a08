//! A camera-only robot's own floor histogram (beyond the paper): every frame, the pixels of the
//! floor it has itself driven over (see [`crate::footprint`]) that the fused model already
//! half-accepts are added to a local histogram, which forgets with a half-life; the classifier
//! the robot scans with is the trainer's model fused with it (the local share capped).
//!
//! Guards against learning an obstacle as floor: only footprints at least `min_age_m` behind
//! (an obstacle that appeared there since would have had to move in behind the robot), only
//! pixels the fused model accepts under a rule `accept_factor` times as lenient (a colour the
//! model has never seen as floor is never learned), and at most `max_share` of the fused floor
//! counts from the robot itself (the trainer's laser-checked model always dominates).
//!
//! The same footprint says whether the model applies here (issue 30): its **competence** is the
//! share of the footprint's pixels (floor the robot drove over) that the scanning classifier
//! calls free ([`FootprintCheck`]). A model that calls the floor just driven an obstacle does
//! not apply (a floor the trainer never crossed, a camera whose colours are not the trainer's):
//! below `open_guard_below` the guard opens and every footprint pixel is learned — what the
//! robot drove over was floor whatever its colour — until the fused model accepts this floor:
//! the guard closes again only once the competence is back at [`CLOSE_GUARD_AT`] (without
//! that hysteresis a camera half-known to the model stayed at ~0.55 for most of a run, the
//! guard shut by every frame it had just taught).

use crate::footprint::{FloorPixelTable, FootprintSettings, PathFootprint};
use crate::histogram::ChannelTransfer;
use crate::map_teaching::Labelled;
use crate::{CellBins, ColourHistogram, ColourLayout, ColourModel, FreeSpaceClassifier, HistogramError, TrainingError};

/// How a ranger learns from its own path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelfSupervisionSettings {
    /// Which part of the path.
    pub footprint: FootprintSettings,
    /// Most of the fused floor histogram the local counts may make up.
    pub max_share: f64,
    /// The local histogram's half-life in frames (0: never forget).
    pub half_life_frames: f64,
    /// A pixel is learned only if the model accepts it with θ (or the prior odds) times this
    /// (0: every footprint pixel is learned).
    pub accept_factor: f64,
    /// The fused classifier is rebuilt every this many frames.
    pub refresh_every: u32,
    /// Whether footprint pixels are learned at all (false: the footprint only checks the
    /// model, [`FootprintCheck`]).
    pub learn: bool,
    /// Competence below which the guard opens: every footprint pixel is learned (0: never).
    pub open_guard_below: f64,
}

/// Obstacle pixels a robot must hold before they veto any bin ([`SelfSupervisedLearner::veto`]).
pub const VETO_MIN_PIXELS: u64 = 500;

/// Obstacle pixels in one bin before it may be vetoed.
pub const VETO_BIN_PIXELS: u64 = 10;

/// Competence at which an open guard closes again.
pub const CLOSE_GUARD_AT: f64 = 0.9;

/// The local share of the fused floor once the guard has opened (at least; `max_share` if
/// larger; a `max_share` of 0 keeps 0), and from then on: where the trainer's model has shown
/// it does not fit this camera or floor, the robot's own floor may outweigh it. Kept after the
/// guard closes (dropping back to `max_share` undid the lesson: a cool, darker camera went
/// 0.55 → 0.97 → 0.55).
pub const OPEN_GUARD_SHARE: f64 = 0.7;

/// What one frame's footprint said of the model.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FootprintCheck {
    /// Footprint pixels in the frame (floor the robot drove over).
    pub pixels: usize,
    /// Of them, those the scanning classifier calls free.
    pub called_free: usize,
    /// Of them, those learned.
    pub learned: usize,
}

impl FootprintCheck {
    /// Fewer footprint pixels than this and the competence is unknown.
    pub const MIN_PIXELS: usize = 200;

    /// The share of the footprint the model calls free (`None`: too little footprint seen,
    /// e.g. before the robot has driven `min_age_m`).
    pub fn competence(&self) -> Option<f64> {
        (self.pixels >= Self::MIN_PIXELS).then(|| self.called_free as f64 / self.pixels as f64)
    }
}

/// The local histogram and the path it is learned from.
#[derive(Debug, Clone)]
pub struct SelfSupervisedLearner {
    settings: SelfSupervisionSettings,
    path: PathFootprint,
    table: Option<FloorPixelTable>,
    transfer: Option<ChannelTransfer>,
    max_distance_m: f64,
    local: Option<ColourHistogram>,
    /// Obstacle pixels taught by the fleet's map ([`SelfSupervisedLearner::teach`]).
    local_obstacles: Option<ColourHistogram>,
    pixels: Vec<[u8; 3]>,
    frames: u32,
    /// Every footprint pixel is learned (competence fell below `open_guard_below` and has not
    /// come back to [`CLOSE_GUARD_AT`]).
    guard_open: bool,
    /// The guard has opened once: the local share is [`OPEN_GUARD_SHARE`] from then on.
    leaning: bool,
    /// Pixels learned so far (before forgetting).
    pub pixels_learned: u64,
    /// Floor and obstacle pixels the fleet's map has taught so far (before forgetting).
    pub pixels_taught: (u64, u64),
}

impl SelfSupervisedLearner {
    /// A learner with nothing learned.
    pub fn new(settings: SelfSupervisionSettings) -> Self {
        Self {
            settings,
            path: PathFootprint::new(settings.footprint),
            table: None,
            transfer: None,
            max_distance_m: 0.0,
            local: None,
            local_obstacles: None,
            pixels: Vec::new(),
            frames: 0,
            guard_open: false,
            leaning: false,
            pixels_learned: 0,
            pixels_taught: (0, 0),
        }
    }

    /// The camera's floor pixels (from its calibration) out to `max_distance_m`; nothing is
    /// learned before this is set.
    pub fn set_floor_pixels(&mut self, table: FloorPixelTable, max_distance_m: f64) {
        self.table = Some(table);
        self.max_distance_m = max_distance_m;
    }

    /// The colour transfer from this camera to the trainer's (`None`: the same colours).
    pub fn set_transfer(&mut self, transfer: Option<ChannelTransfer>) {
        self.transfer = transfer;
    }

    /// The trainer's model fused with the local histograms (local histograms of another
    /// layout, from before a change of layout, are dropped).
    pub fn fused(&mut self, model: &ColourModel) -> Result<ColourModel, HistogramError> {
        let layout = model.layout();
        for local in [&mut self.local, &mut self.local_obstacles] {
            if local.as_ref().is_some_and(|l| l.layout() != layout) {
                *local = None;
            }
        }
        let share = self.share();
        match (&self.local, &self.local_obstacles) {
            (Some(floor), Some(obstacles)) => model.fused_with_both(floor, obstacles, share),
            (Some(floor), None) => model.fused_with(floor, share),
            (None, Some(obstacles)) => model.fused_with_both(&ColourHistogram::with_layout(layout)?, obstacles, share),
            (None, None) => Ok(model.clone()),
        }
    }

    /// Where this robot's own labelled pixels say a bin is an obstacle's colour, it is not free
    /// whatever the fused model says: its obstacle pixels (taught by the map, in its own
    /// camera's colours) are at least [`VETO_MIN_PIXELS`] and at least [`VETO_BIN_PIXELS`] in
    /// the bin, and their likelihood there beats its own floor's (both Laplace-smoothed). The
    /// trainer's one-class model has no obstacle class: a camera whose cast makes a wall look
    /// like the trainer's floor is told otherwise only so. Returns the bins vetoed.
    pub fn veto(&self, decisions: &mut [bool]) -> usize {
        let (Some(obstacles), Some(floor)) = (&self.local_obstacles, &self.local) else {
            return 0;
        };
        if obstacles.total() < VETO_MIN_PIXELS || obstacles.layout() != floor.layout() {
            return 0;
        }
        let bins = decisions.len().min(obstacles.counts().len()) as f64;
        let (o_norm, f_norm) = (obstacles.total() as f64 + bins, floor.total() as f64 + bins);
        let mut vetoed = 0;
        for ((free, &o), &f) in decisions.iter_mut().zip(obstacles.counts()).zip(floor.counts()) {
            if *free && o >= VETO_BIN_PIXELS && (o as f64 + 1.0) / o_norm > (f as f64 + 1.0) / f_norm {
                *free = false;
                vetoed += 1;
            }
        }
        vetoed
    }

    /// Adds pixels the fleet's map labelled (see [`crate::map_teaching`]), mapped to the
    /// trainer camera's colours by the transfer: floor to the local floor histogram, obstacles
    /// to the local obstacle histogram. They forget as the footprint's do.
    pub fn teach(&mut self, labelled: &Labelled, layout: ColourLayout) -> Result<(), HistogramError> {
        let transfer = self.transfer;
        let map = |p: &[u8; 3]| match &transfer {
            Some(t) => [t[0][p[0] as usize], t[1][p[1] as usize], t[2][p[2] as usize]],
            None => *p,
        };
        for (slot, pixels) in [
            (&mut self.local, &labelled.floor),
            (&mut self.local_obstacles, &labelled.obstacles),
        ] {
            if pixels.is_empty() {
                continue;
            }
            let local = match slot {
                Some(l) if l.layout() == layout => l,
                slot => slot.insert(ColourHistogram::with_layout(layout)?),
            };
            local.add_pixels(pixels.iter().map(map));
        }
        self.pixels_taught.0 += labelled.floor.len() as u64;
        self.pixels_taught.1 += labelled.obstacles.len() as u64;
        Ok(())
    }

    /// The classifier that decides what may be learned: the fused model, relaxed.
    pub fn gatekeeper(&self, fused: &ColourModel) -> Result<FreeSpaceClassifier, HistogramError> {
        self.gatekeeper_in(fused, &CellBins::new(fused.layout(), self.transfer.as_ref()))
    }

    /// [`SelfSupervisedLearner::gatekeeper`] on the cells of the fused model's layout through
    /// this learner's transfer, made once by the caller.
    pub fn gatekeeper_in(&self, fused: &ColourModel, cells: &CellBins) -> Result<FreeSpaceClassifier, HistogramError> {
        match self.gatekeeper_model(fused) {
            Some(relaxed) => relaxed.classifier_in(cells),
            None => Ok(FreeSpaceClassifier::all_free()),
        }
    }

    /// The model the gatekeeper decides by: the fused model, relaxed (`None`: every colour
    /// may be learned, `accept_factor` 0).
    pub fn gatekeeper_model(&self, fused: &ColourModel) -> Option<ColourModel> {
        (self.settings.accept_factor > 0.0).then(|| fused.relaxed(self.settings.accept_factor))
    }

    /// The local share of the fused floor now.
    fn share(&self) -> f64 {
        if self.leaning && self.settings.max_share > 0.0 {
            self.settings.max_share.max(OPEN_GUARD_SHARE)
        } else {
            self.settings.max_share
        }
    }

    /// Whether footprint pixels are learned (otherwise the footprint only checks the model).
    pub fn learns(&self) -> bool {
        self.settings.learn
    }

    /// Whether the fused classifier is due for a rebuild after this frame.
    pub fn refresh_due(&self) -> bool {
        self.frames.is_multiple_of(self.settings.refresh_every.max(1))
    }

    /// Checks the model on, and learns from, one frame taken at odometry pose `pose` (x m,
    /// y m, yaw rad): counts the footprint pixels `scanning` calls free; decays the local
    /// histogram and adds the footprint pixels `gatekeeper` accepts (every one below
    /// `open_guard_below`), mapped to the trainer camera's colours by the transfer.
    pub fn learn(
        &mut self,
        frame: &[u8],
        pose: [f64; 3],
        scanning: &FreeSpaceClassifier,
        gatekeeper: &FreeSpaceClassifier,
        layout: ColourLayout,
    ) -> Result<FootprintCheck, LearnError> {
        self.frames += 1;
        self.path.push(pose);
        let Some(table) = &self.table else {
            return Ok(FootprintCheck::default());
        };
        if !self.path.has_footprint() {
            return Ok(FootprintCheck::default());
        }
        self.pixels.clear();
        let mask = self.path.mask(self.max_distance_m);
        table.collect(frame, &mask, |_| true, &mut self.pixels)?;
        let mut check = FootprintCheck {
            pixels: self.pixels.len(),
            called_free: self
                .pixels
                .iter()
                .filter(|p| scanning.is_free(p[0], p[1], p[2]))
                .count(),
            learned: 0,
        };
        if !self.settings.learn {
            return Ok(check);
        }
        if let Some(c) = check.competence() {
            if c < self.settings.open_guard_below {
                self.guard_open = true;
                self.leaning = true;
            } else if c >= CLOSE_GUARD_AT {
                self.guard_open = false;
            }
        }
        if !self.guard_open {
            self.pixels.retain(|p| gatekeeper.is_free(p[0], p[1], p[2]));
        }
        let local = match &mut self.local {
            Some(l) if l.layout() == layout => l,
            slot => slot.insert(ColourHistogram::with_layout(layout)?),
        };
        let decay = crate::decay_per_frame(self.settings.half_life_frames);
        local.scale(decay);
        if let Some(obstacles) = &mut self.local_obstacles {
            obstacles.scale(decay);
        }
        match &self.transfer {
            Some(t) => local.add_pixels(
                self.pixels
                    .iter()
                    .map(|p| [t[0][p[0] as usize], t[1][p[1] as usize], t[2][p[2] as usize]]),
            ),
            None => local.add_pixels(self.pixels.iter().copied()),
        }
        check.learned = self.pixels.len();
        self.pixels_learned += check.learned as u64;
        Ok(check)
    }
}

/// Why a frame could not be learned from.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// The frame.
    #[error(transparent)]
    Frame(#[from] TrainingError),
    /// The histogram.
    #[error(transparent)]
    Histogram(#[from] HistogramError),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::footprint::FootprintSettings;

    fn learner() -> SelfSupervisedLearner {
        SelfSupervisedLearner::new(SelfSupervisionSettings {
            footprint: FootprintSettings {
                min_age_m: 0.6,
                max_age_m: 8.0,
                radius_m: 0.2,
            },
            max_share: 0.3,
            half_life_frames: 20.0,
            accept_factor: 0.5,
            refresh_every: 4,
            learn: true,
            open_guard_below: 0.5,
        })
    }

    #[test]
    fn taught_obstacle_pixels_veto_only_the_bins_where_they_beat_the_robots_own_floor() {
        let layout = ColourLayout::rgb(8);
        let (grey, wall, rare) = ([128, 128, 128], [200, 60, 60], [20, 200, 20]);
        let mut l = learner();
        let bins = layout.bins();
        let mut decisions = vec![true; bins];
        // Too few obstacle pixels: nothing vetoed.
        let few = Labelled {
            floor: vec![grey; 2000],
            obstacles: vec![wall; 100],
        };
        l.teach(&few, layout).expect("taught");
        assert_eq!(l.veto(&mut decisions), 0);
        // Enough: the wall's bin goes, the floor's stays, though some floor pixels were
        // mislabelled obstacle (a map pose a little off); a bin with a handful goes not.
        let more = Labelled {
            floor: vec![grey; 2000],
            obstacles: [vec![wall; 900], vec![grey; 100], vec![rare; 5]].concat(),
        };
        l.teach(&more, layout).expect("taught");
        let h = ColourHistogram::with_layout(layout).expect("layout");
        assert_eq!(l.veto(&mut decisions), 1);
        assert!(!decisions[h.bin(wall)]);
        assert!(decisions[h.bin(grey)] && decisions[h.bin(rare)]);
        assert_eq!(l.pixels_taught, (4000, 1105));
        // A bin already not free is not counted again.
        assert_eq!(l.veto(&mut decisions), 0);
    }
}
