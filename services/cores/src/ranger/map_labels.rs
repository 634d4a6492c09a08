//! What the fleet's map may teach a ranger (issue 30, deliverable 1): the aggregator's map
//! updates (`proto::MapUpdate`, log-odds tiles) kept near the robot, each cell's class (free,
//! occupied, neither) and since when it has held it, and the guards that decide which cells
//! label pixels (`rangefinder::map_teaching`):
//!
//! - **Confident**: free at log-odds ≤ `free_at_most` (several passes: one pass adds −0.4),
//!   occupied at ≥ `occupied_at_least` (more than two hits).
//! - **Settled, and not this ranger's own recent making**: a cell teaches only once its class
//!   has held while this ranger drove `settled_m`. A class this ranger's own scans of its last
//!   `settled_m` of driving made (a phantom wall of a model that does not fit, the free space
//!   it inferred) has not held that long, so the ranger cannot teach itself what it just
//!   claimed; what another robot's sensor or its own earlier passes established, and its recent
//!   scans only kept, teaches. A cell that changed recently does not teach either (something
//!   moved).
//! - **A cap per place** ([`PlaceBudget`]): one square metre teaches at most `place_cap_pixels`
//!   within a half-life of `place_half_life_m` driven, so no one place outweighs the rest.
//!
//! The clock is the ranger's own path (odometry metres driven), not time: frames are stamped
//! on the wall clock, which a lock-step run compresses and a real-time one does not, and a
//! ranger that stands still sees nothing new to settle or to teach.
//!
//! Bounded: at most `max_tiles` tiles are held (the farthest from the robot go first, counted);
//! an update of another resolution, of tiles not on the aggregator's tile grid or implausibly far
//! away is refused whole and counted.

use crate::aggregator::TILE_CELLS;
use proto::{MapTile, MapUpdate};
use rangefinder::map_teaching::CellLabel;
use std::collections::HashMap;

/// The guards.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapLabelSettings {
    /// The map's cell size, metres (updates of another are refused).
    pub resolution_m: f64,
    /// A cell is free at log-odds at most this.
    pub free_at_most: f32,
    /// A cell is occupied at log-odds at least this.
    pub occupied_at_least: f32,
    /// A cell teaches once its class has held while this ranger drove this far, metres.
    pub settled_m: f64,
    /// Tiles held at most.
    pub max_tiles: usize,
    /// Pixels one place (a square metre) teaches at most within `place_half_life_m`.
    pub place_cap_pixels: f64,
    /// The place budget's half-life, metres driven.
    pub place_half_life_m: f64,
}

impl Default for MapLabelSettings {
    fn default() -> Self {
        Self {
            resolution_m: mapping::GridConfig::default().resolution_m,
            free_at_most: -1.2,
            occupied_at_least: 2.0,
            settled_m: 3.0,
            max_tiles: 1024,
            place_cap_pixels: 3000.0,
            place_half_life_m: 2.0,
        }
    }
}

/// Tile origins beyond this many cells from the map origin are refused (100 km at 5 cm).
const MAX_CELL_INDEX: i64 = 2_000_000;

/// Why a map update was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapUpdateRefused {
    /// Another cell size than the ranger's map.
    #[error("map update of {got_m} m cells; this ranger maps {want_m} m cells")]
    Resolution {
        /// The update's.
        got_m: f64,
        /// The ranger's.
        want_m: f64,
    },
    /// A tile not on the aggregator's grid of `TILE_CELLS`-cell tiles, or implausibly far.
    #[error(
        "map update tiles[{index}] at cell ({x0}, {y0}), {width}x{height}: not a {TILE_CELLS}-cell tile of the map"
    )]
    Tile {
        /// Which tile.
        index: usize,
        /// Its origin.
        x0: i64,
        /// Its origin.
        y0: i64,
        /// Its size.
        width: u32,
        /// Its size.
        height: u32,
    },
}

const CELLS: usize = (TILE_CELLS * TILE_CELLS) as usize;

/// One tile's cells: class and since when (the ranger's path, metres).
#[derive(Debug, Clone)]
struct LabelTile {
    class: Vec<CellLabel>,
    since_m: Vec<f32>,
}

/// The cells held and their classes.
#[derive(Debug, Clone)]
pub struct MapLabels {
    settings: MapLabelSettings,
    tiles: HashMap<(i64, i64), LabelTile>,
    /// The ranger's path so far (the clock of `since_m`), and its map position.
    now_m: f64,
    near_m: (f64, f64),
    /// Updates taken and refused, and tiles let go to stay within `max_tiles`.
    pub counts: MapLabelCounts,
}

/// What became of map updates.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct MapLabelCounts {
    /// Updates taken.
    pub updates_taken: u64,
    /// Updates refused.
    pub updates_refused: u64,
    /// Tiles let go (the farthest from the robot, `max_tiles` reached).
    pub tiles_evicted: u64,
}

impl MapLabels {
    /// Nothing held.
    pub fn new(settings: MapLabelSettings) -> Self {
        Self {
            settings,
            tiles: HashMap::new(),
            now_m: 0.0,
            near_m: (0.0, 0.0),
            counts: MapLabelCounts::default(),
        }
    }

    /// The guards.
    pub fn settings(&self) -> &MapLabelSettings {
        &self.settings
    }

    /// Tiles held.
    pub fn tiles_held(&self) -> usize {
        self.tiles.len()
    }

    /// The clock: the ranger's path so far, metres, and where it stands in the map.
    pub fn set_now(&mut self, path_m: f64, map_position_m: Option<(f64, f64)>) {
        if path_m.is_finite() {
            self.now_m = self.now_m.max(path_m);
        }
        if let Some(p) = map_position_m {
            self.near_m = p;
        }
    }

    /// Takes an update's tiles (all or none: a refused update changes nothing).
    pub fn offer(&mut self, update: &MapUpdate) -> Result<(), MapUpdateRefused> {
        if let Err(e) = self.check(update) {
            self.counts.updates_refused += 1;
            return Err(e);
        }
        for tile in &update.tiles {
            self.take(tile);
        }
        self.counts.updates_taken += 1;
        self.evict();
        Ok(())
    }

    fn check(&self, update: &MapUpdate) -> Result<(), MapUpdateRefused> {
        let want_m = self.settings.resolution_m;
        if (update.resolution_m - want_m).abs() > 1e-9 {
            return Err(MapUpdateRefused::Resolution {
                got_m: update.resolution_m,
                want_m,
            });
        }
        for (index, t) in update.tiles.iter().enumerate() {
            let on_grid = t.x0_cell.rem_euclid(TILE_CELLS) == 0
                && t.y0_cell.rem_euclid(TILE_CELLS) == 0
                && i64::from(t.width) == TILE_CELLS
                && i64::from(t.height) == TILE_CELLS
                && t.log_odds_q4.len() == CELLS
                && t.x0_cell.abs() <= MAX_CELL_INDEX
                && t.y0_cell.abs() <= MAX_CELL_INDEX;
            if !on_grid {
                return Err(MapUpdateRefused::Tile {
                    index,
                    x0: t.x0_cell,
                    y0: t.y0_cell,
                    width: t.width,
                    height: t.height,
                });
            }
        }
        Ok(())
    }

    fn class_of(&self, log_odds_q4: i8) -> CellLabel {
        let l = f32::from(log_odds_q4) / 16.0;
        if l <= self.settings.free_at_most {
            CellLabel::Floor
        } else if l >= self.settings.occupied_at_least {
            CellLabel::Obstacle
        } else {
            CellLabel::Unknown
        }
    }

    fn take(&mut self, tile: &MapTile) {
        let key = (tile.x0_cell / TILE_CELLS, tile.y0_cell / TILE_CELLS);
        let now = self.now_m as f32;
        let classes: Vec<CellLabel> = tile.log_odds_q4.iter().map(|&q| self.class_of(q)).collect();
        let held = self.tiles.entry(key).or_insert_with(|| LabelTile {
            class: vec![CellLabel::Unknown; CELLS],
            since_m: vec![now; CELLS],
        });
        for ((class, since), new) in held.class.iter_mut().zip(&mut held.since_m).zip(classes) {
            if *class != new {
                *class = new;
                *since = now;
            }
        }
    }

    fn evict(&mut self) {
        let tile_m = TILE_CELLS as f64 * self.settings.resolution_m;
        while self.tiles.len() > self.settings.max_tiles {
            let (x, y) = self.near_m;
            let far = |&(tx, ty): &(i64, i64)| ((tx as f64 + 0.5) * tile_m - x).hypot((ty as f64 + 0.5) * tile_m - y);
            let Some(key) = self.tiles.keys().copied().max_by(|a, b| far(a).total_cmp(&far(b))) else {
                return;
            };
            self.tiles.remove(&key);
            self.counts.tiles_evicted += 1;
        }
    }

    /// What the cell at a world point may teach now (`Unknown`: not held, not confident, or
    /// not settled).
    pub fn label_at(&self, x_m: f64, y_m: f64) -> CellLabel {
        self.labeller().label(x_m, y_m)
    }

    /// A reader of [`MapLabels::label_at`] that keeps the last tile it read (a cast reads
    /// ~10⁴ cells, nearly all in the tile of the one before).
    pub fn labeller(&self) -> Labeller<'_> {
        Labeller {
            labels: self,
            last: None,
        }
    }
}

/// See [`MapLabels::labeller`].
#[derive(Debug)]
pub struct Labeller<'a> {
    labels: &'a MapLabels,
    last: Option<((i64, i64), Option<&'a LabelTile>)>,
}

impl Labeller<'_> {
    /// [`MapLabels::label_at`].
    pub fn label(&mut self, x_m: f64, y_m: f64) -> CellLabel {
        let labels = self.labels;
        let r = labels.settings.resolution_m;
        let (cx, cy) = ((x_m / r).floor() as i64, (y_m / r).floor() as i64);
        let key = (cx.div_euclid(TILE_CELLS), cy.div_euclid(TILE_CELLS));
        let tile = match self.last {
            Some((k, tile)) if k == key => tile,
            _ => {
                let tile = labels.tiles.get(&key);
                self.last = Some((key, tile));
                tile
            }
        };
        let Some(tile) = tile else {
            return CellLabel::Unknown;
        };
        let i = (cy.rem_euclid(TILE_CELLS) * TILE_CELLS + cx.rem_euclid(TILE_CELLS)) as usize;
        let settled = labels.now_m - f64::from(tile.since_m[i]) >= labels.settings.settled_m;
        if settled { tile.class[i] } else { CellLabel::Unknown }
    }
}

/// Pixels each place (a square metre of the map) has taught, forgotten with a half-life of the
/// ranger's path.
#[derive(Debug, Clone, Default)]
pub struct PlaceBudget {
    places: HashMap<(i32, i32), (f64, f64)>,
    /// Labelled pixels refused because their place had taught enough.
    pub pixels_capped: u64,
}

/// Places kept at most (those that taught next to nothing lately go first).
const MAX_PLACES: usize = 16_384;

impl PlaceBudget {
    /// What each place within `reach_m` of `centre` (world metres) may still teach now, for
    /// one frame's pixels: one look-up per place, not per pixel. [`PlaceBudget::commit`] takes
    /// back what the frame used.
    pub fn window(&mut self, centre: (f64, f64), reach_m: f64, now_m: f64, settings: &MapLabelSettings) -> PlaceWindow {
        let side = 2 * reach_m.max(0.0).ceil() as i32 + 1;
        let origin = (centre.0.floor() as i32 - side / 2, centre.1.floor() as i32 - side / 2);
        let half_life = settings.place_half_life_m.max(1e-3);
        let mut left = Vec::with_capacity((side * side) as usize);
        for j in 0..side {
            for i in 0..side {
                let used = self
                    .places
                    .get(&(origin.0 + i, origin.1 + j))
                    .map_or(0.0, |(count, at)| {
                        count * 0.5f64.powf((now_m - at).max(0.0) / half_life)
                    });
                left.push((settings.place_cap_pixels - used).max(0.0));
            }
        }
        PlaceWindow {
            origin,
            side,
            used: vec![0.0; left.len()],
            left,
            now_m,
            capped: 0,
        }
    }

    /// Counts what a frame taught against its places (and the pixels refused).
    pub fn commit(&mut self, window: PlaceWindow, settings: &MapLabelSettings) {
        let half_life = settings.place_half_life_m.max(1e-3);
        for (k, &used) in window.used.iter().enumerate().filter(|(_, u)| **u > 0.0) {
            let key = (
                window.origin.0 + k as i32 % window.side,
                window.origin.1 + k as i32 / window.side,
            );
            let (count, at) = self.places.entry(key).or_insert((0.0, window.now_m));
            *count = *count * 0.5f64.powf((window.now_m - *at).max(0.0) / half_life) + used;
            *at = window.now_m;
        }
        self.pixels_capped += window.capped;
        self.prune(window.now_m, settings);
    }

    /// Forgets places that taught less than a pixel's worth lately; if still too many, all of
    /// them.
    fn prune(&mut self, now_m: f64, settings: &MapLabelSettings) {
        if self.places.len() <= MAX_PLACES / 2 {
            return;
        }
        let half_life = settings.place_half_life_m.max(1e-3);
        self.places
            .retain(|_, (count, at)| *count * 0.5f64.powf((now_m - *at) / half_life) >= 1.0);
        if self.places.len() > MAX_PLACES {
            self.places.clear();
        }
    }
}

/// One frame's budget per place (see [`PlaceBudget::window`]).
#[derive(Debug, Clone)]
pub struct PlaceWindow {
    origin: (i32, i32),
    side: i32,
    left: Vec<f64>,
    used: Vec<f64>,
    now_m: f64,
    capped: u64,
}

impl PlaceWindow {
    /// Whether the place of a world point may teach one more pixel (and counts it); a point
    /// outside the window is refused.
    pub fn allow(&mut self, x_m: f64, y_m: f64) -> bool {
        if !(x_m.is_finite() && y_m.is_finite()) {
            return false;
        }
        let (i, j) = (
            x_m.floor() as i64 - i64::from(self.origin.0),
            y_m.floor() as i64 - i64::from(self.origin.1),
        );
        let side = i64::from(self.side);
        if !(0..side).contains(&i) || !(0..side).contains(&j) {
            return false;
        }
        let k = (j * side + i) as usize;
        if self.used[k] + 1.0 > self.left[k] {
            self.capped += 1;
            return false;
        }
        self.used[k] += 1.0;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn update(tiles: Vec<MapTile>) -> MapUpdate {
        MapUpdate {
            fleet: "plant".into(),
            seq: 0,
            resolution_m: 0.05,
            tiles,
        }
    }

    fn tile(tx: i64, ty: i64, q4: i8) -> MapTile {
        MapTile {
            x0_cell: tx * TILE_CELLS,
            y0_cell: ty * TILE_CELLS,
            width: TILE_CELLS as u32,
            height: TILE_CELLS as u32,
            log_odds_q4: vec![q4; CELLS],
        }
    }

    #[test]
    fn a_cell_teaches_only_once_its_confident_class_has_settled() {
        let mut labels = MapLabels::new(MapLabelSettings::default());
        labels.set_now(10.0, Some((0.0, 0.0)));
        labels
            .offer(&update(vec![tile(0, 0, -32), tile(1, 0, 48), tile(2, 0, -8)]))
            .unwrap();
        // Just arrived: nothing settled yet.
        assert_eq!(labels.label_at(1.0, 1.0), CellLabel::Unknown);
        labels.set_now(13.1, None);
        assert_eq!(labels.label_at(1.0, 1.0), CellLabel::Floor);
        assert_eq!(labels.label_at(4.0, 1.0), CellLabel::Obstacle);
        // Log-odds −0.5 (one pass): not confident.
        assert_eq!(labels.label_at(7.0, 1.0), CellLabel::Unknown);
        // Outside every tile held.
        assert_eq!(labels.label_at(-1.0, 1.0), CellLabel::Unknown);
        // The floor tile turns occupied (something arrived): it teaches nothing until settled.
        labels.offer(&update(vec![tile(0, 0, 48)])).unwrap();
        assert_eq!(labels.label_at(1.0, 1.0), CellLabel::Unknown);
        labels.set_now(15.0, None);
        assert_eq!(labels.label_at(1.0, 1.0), CellLabel::Unknown);
        labels.set_now(16.2, None);
        assert_eq!(labels.label_at(1.0, 1.0), CellLabel::Obstacle);
        // The same class again restarts nothing.
        labels.offer(&update(vec![tile(0, 0, 60)])).unwrap();
        assert_eq!(labels.label_at(1.0, 1.0), CellLabel::Obstacle);
    }

    #[test]
    fn a_malformed_or_foreign_update_is_refused_whole() {
        let mut labels = MapLabels::new(MapLabelSettings::default());
        let mut shifted = tile(0, 0, -32);
        shifted.x0_cell += 1;
        let mut small = tile(0, 0, -32);
        small.width = 8;
        let far = tile(MAX_CELL_INDEX / TILE_CELLS + 2, 0, -32);
        for bad in [shifted, small, far] {
            let e = labels.offer(&update(vec![tile(5, 5, -32), bad])).unwrap_err();
            assert!(matches!(e, MapUpdateRefused::Tile { index: 1, .. }), "{e}");
        }
        let mut coarse = update(vec![tile(0, 0, -32)]);
        coarse.resolution_m = 0.1;
        assert!(matches!(
            labels.offer(&coarse),
            Err(MapUpdateRefused::Resolution { .. })
        ));
        assert_eq!(labels.tiles_held(), 0, "nothing of a refused update is kept");
        assert_eq!(labels.counts.updates_refused, 4);
    }

    #[test]
    fn the_tiles_held_stay_bounded_and_the_nearest_are_kept() {
        let settings = MapLabelSettings {
            max_tiles: 4,
            ..MapLabelSettings::default()
        };
        let mut labels = MapLabels::new(settings);
        labels.set_now(0.0, Some((0.0, 0.0)));
        labels
            .offer(&update((0..10).map(|k| tile(k, 0, -32)).collect()))
            .unwrap();
        assert_eq!(labels.tiles_held(), 4);
        assert_eq!(labels.counts.tiles_evicted, 6);
        labels.set_now(10.0, None);
        assert_eq!(
            labels.label_at(1.0, 1.0),
            CellLabel::Floor,
            "the robot's own tile is kept"
        );
        assert_eq!(labels.label_at(30.0, 1.0), CellLabel::Unknown, "a far one went");
    }

    #[test]
    fn one_place_teaches_at_most_its_cap_within_a_half_life() {
        let settings = MapLabelSettings {
            place_cap_pixels: 100.0,
            ..MapLabelSettings::default()
        };
        let mut budget = PlaceBudget::default();
        let mut window = budget.window((0.0, 0.0), 4.2, 0.0, &settings);
        let allowed = (0..300).filter(|_| window.allow(0.5, 0.5)).count();
        assert_eq!(allowed, 100);
        assert!(window.allow(1.5, 0.5), "another place has its own budget");
        assert!(!window.allow(9.5, 0.5), "outside the window");
        assert!(!window.allow(f64::NAN, 0.5));
        budget.commit(window, &settings);
        assert_eq!(budget.pixels_capped, 200);
        // The same place in the next frame: spent.
        let mut window = budget.window((0.2, 0.0), 4.2, 0.0, &settings);
        assert!(!window.allow(0.5, 0.5));
        budget.commit(window, &settings);
        // Two half-lives later three quarters of the budget are back.
        let later = 2.0 * settings.place_half_life_m;
        let mut window = budget.window((0.0, 0.0), 4.2, later, &settings);
        let allowed = (0..300).filter(|_| window.allow(0.5, 0.5)).count();
        assert_eq!(allowed, 75);
    }
}
