//! The occupancy grid: log-odds occupancy plus a "cleared" layer (paper §5.2: space the robot
//! drove through or measured closely), scan insertion, and the paper-style picture.

use crate::raster::Raster;
use image::{Rgb, RgbImage};
use pose::Pose2;
use serde::{Deserialize, Serialize};

mod parts;
mod sight_memory;
pub use parts::{GridParts, GridPartsError};

/// What a beam contributes to the map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BeamKind {
    /// An obstacle at the range: free along the beam, occupied at its end.
    Hit,
    /// Nothing within the (maximum) range: free along the beam, nothing marked.
    Max,
    /// Not to be used (rejected outliers, min-range returns): changes nothing.
    Ignore,
    /// A boundary not trusted (a colour model that failed here): free along the beam, its
    /// end cell unchanged.
    FreeTo,
    /// An obstacle where this map saw the floor free and nothing stand (something that moved
    /// in, issue 33): free along the beam, its end cell raised by a share
    /// ([`TENTATIVE_HIT_SHARE`]) of a hit's log-odds. What stays (a pallet put down, a person
    /// who stops) is drawn after a few scans, and its later hits count in full; what passes (a
    /// person walking, a forklift) never reaches the occupied threshold.
    TentativeHit,
}

/// The share of a hit's log-odds a [`BeamKind::TentativeHit`] adds.
pub const TENTATIVE_HIT_SHARE: f32 = 0.35;

/// A [`BeamKind::TentativeHit`] first lifts its cell to at least this log-odds (seen free a few
/// times, not the −4 of a floor seen free all shift): a pallet put down on old floor is drawn
/// after about six scans of it, not twenty, while a walker's single hits leave the cell free.
pub const TENTATIVE_FLOOR_LOG_ODDS: f32 = -1.2;

/// One beam in the robot frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Beam {
    /// Bearing, radians from forward.
    pub bearing_rad: f64,
    /// Range, metres.
    pub range_m: f64,
    /// How it is used.
    pub kind: BeamKind,
    /// Measured by a laser (else by a camera): each keeps its own memory of what it hit
    /// (`grid::sight_memory`; a cell a laser hit solidly and now sees through twice in a row has
    /// changed, and its old evidence is dropped; the same for a camera).
    #[serde(default)]
    pub laser: bool,
}

/// Grid parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GridConfig {
    /// Cell size, metres. Default 0.05: the omnicam's range resolution at its 3.8 m limit
    /// (~5 cm per pixel at 1024x768), so no camera measurement is finer than a cell.
    pub resolution_m: f64,
    /// Log-odds added to a cell a beam passes through (negative).
    pub log_odds_free: f32,
    /// Log-odds added to a beam's end cell.
    pub log_odds_occupied: f32,
    /// Log-odds are clamped to ±this.
    pub log_odds_limit: f32,
    /// Log-odds at or above which a cell is drawn occupied.
    pub occupied_threshold: f32,
    /// Log-odds at or below which a cell is drawn free.
    pub free_threshold: f32,
    /// Free cells measured closer than this become "cleared", metres.
    pub cleared_range_m: f64,
    /// Cells within this radius of the robot's position become "cleared", metres.
    pub robot_radius_m: f64,
    /// Whether a laser that sees through what it hit solidly drops it (`grid::sight_memory`): on
    /// for a fleet's merged map, off for a robot's own (which judges what moved in, and must
    /// not lose a wall its laser grazed by a pose error).
    #[serde(default)]
    pub laser_forgetting: bool,
    /// The same for cameras: a camera that sees through what cameras hit solidly drops it (on
    /// for a fleet's merged map: a pallet's face only camera robots saw leaves when they see
    /// the floor where it stood).
    #[serde(default)]
    pub camera_forgetting: bool,
}

impl GridConfig {
    /// The same with [`GridConfig::laser_forgetting`] on.
    pub fn forgetting_by_laser(self) -> Self {
        Self {
            laser_forgetting: true,
            ..self
        }
    }

    /// The same with both [`GridConfig::laser_forgetting`] and
    /// [`GridConfig::camera_forgetting`] on (the merged map's).
    pub fn forgetting_by_sight(self) -> Self {
        Self {
            laser_forgetting: true,
            camera_forgetting: true,
            ..self
        }
    }

    /// Whether the grid keeps a memory of what its sensors hit (either kind forgets).
    pub fn remembers(&self) -> bool {
        self.laser_forgetting || self.camera_forgetting
    }

    /// Whether a beam measured by a laser (`laser`) or a camera drops what it sees through.
    pub(crate) fn forgets_by(&self, laser: bool) -> bool {
        if laser {
            self.laser_forgetting
        } else {
            self.camera_forgetting
        }
    }
}

/// A cell's memories (`grid::sight_memory`): the lasers' (0) and the cameras' (1).
type Memories = [u8; 2];

/// Which memory a beam writes.
fn slot(laser: bool) -> usize {
    usize::from(!laser)
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            resolution_m: 0.05,
            log_odds_free: -0.4,
            log_odds_occupied: 0.85,
            log_odds_limit: 4.0,
            occupied_threshold: 0.6,
            free_threshold: -0.6,
            cleared_range_m: 1.0,
            robot_radius_m: 0.25,
            laser_forgetting: false,
            camera_forgetting: false,
        }
    }
}

/// How a cell is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CellState {
    /// Never observed, or observations that cancel out.
    Unknown,
    /// Seen free from a distance.
    Free,
    /// Driven through or seen free up close.
    Cleared,
    /// An obstacle.
    Occupied,
}

/// A map of cell states on a regular grid: an [`OccupancyGrid`] being built, or one read back
/// from map_server files ([`crate::ReadMap`]). What the map metrics need.
pub trait CellMap {
    /// (width, height) in cells and the world position of the lower-left corner.
    fn extent(&self) -> (usize, usize, f64, f64);
    /// Cell size, metres.
    fn resolution_m(&self) -> f64;
    /// State of the cell at integer coordinates (cell (0, 0) at the lower-left corner;
    /// `Unknown` outside).
    fn state(&self, cx: i64, cy: i64) -> CellState;
    /// State of the cell containing a world point.
    fn state_at(&self, x_m: f64, y_m: f64) -> CellState {
        let (_, _, ox, oy) = self.extent();
        let r = self.resolution_m();
        self.state(((x_m - ox) / r).floor() as i64, ((y_m - oy) / r).floor() as i64)
    }
}

impl CellMap for OccupancyGrid {
    fn extent(&self) -> (usize, usize, f64, f64) {
        OccupancyGrid::extent(self)
    }
    fn resolution_m(&self) -> f64 {
        self.config.resolution_m
    }
    fn state(&self, cx: i64, cy: i64) -> CellState {
        OccupancyGrid::state(self, cx, cy)
    }
    fn state_at(&self, x_m: f64, y_m: f64) -> CellState {
        OccupancyGrid::state_at(self, x_m, y_m)
    }
}

/// A log-odds occupancy grid that grows with the explored area.
///
/// Its shape (extent, cell coordinates, what the files and metrics see) grows 4 m beyond what
/// is written, as it always did. Its two layers are allocated with room to spare, growing by
/// half their size at a time: a map that grows every few metres is then copied O(log size)
/// times instead of at each step (issue 14: one copy of the merged map cost 2–5 ms on the merge
/// path). Cells of the layers outside the shape are never written.
#[derive(Debug)]
pub struct OccupancyGrid {
    /// Its parameters.
    pub config: GridConfig,
    /// The geometry, without cells.
    shape: Raster<()>,
    /// Cells of `shape` cell (0, 0) in the layers.
    offset: (i64, i64),
    log_odds: Raster<f32>,
    cleared: Raster<bool>,
    /// What the lasers and the cameras saw of each cell since its last change
    /// (`grid::sight_memory`); empty (no cells) in a grid that forgets by neither.
    memory: Raster<Memories>,
    /// Cells whose evidence a laser dropped: it had hit them solidly and then saw through
    /// them twice in a row (something that stood there left).
    pub laser_changes: u64,
    /// The same, dropped by cameras.
    pub camera_changes: u64,
}

impl Clone for OccupancyGrid {
    /// A copy of the shape's cells only (the map files' copy every few seconds stays as cheap
    /// as the map is small).
    fn clone(&self) -> Self {
        let mut copy = Self {
            config: self.config,
            shape: self.shape.clone(),
            offset: (0, 0),
            log_odds: Raster::like(&self.shape, 0.0),
            cleared: Raster::like(&self.shape, false),
            memory: Raster::new(self.config.resolution_m, [0; 2]),
            laser_changes: self.laser_changes,
            camera_changes: self.camera_changes,
        };
        let forgetting = self.config.remembers();
        if forgetting {
            copy.memory = Raster::like(&self.shape, [0; 2]);
        }
        let (w, (ox, oy)) = (self.shape.width, self.offset);
        for row in 0..self.shape.height {
            let from = (row + oy as usize) * self.log_odds.width + ox as usize;
            copy.log_odds.cells[row * w..(row + 1) * w].copy_from_slice(&self.log_odds.cells[from..from + w]);
            copy.cleared.cells[row * w..(row + 1) * w].copy_from_slice(&self.cleared.cells[from..from + w]);
            if forgetting {
                copy.memory.cells[row * w..(row + 1) * w].copy_from_slice(&self.memory.cells[from..from + w]);
            }
        }
        copy
    }

    /// The same copy into `self`'s own layers: no allocation once they are large enough (the
    /// map files' copy every few seconds: fresh layers cost a page fault per 4 KB).
    fn clone_from(&mut self, source: &Self) {
        self.config = source.config;
        self.shape.clone_from(&source.shape);
        self.offset = (0, 0);
        self.log_odds
            .copy_shape_cells(&source.shape, &source.log_odds, source.offset);
        self.cleared
            .copy_shape_cells(&source.shape, &source.cleared, source.offset);
        if source.config.remembers() {
            self.memory
                .copy_shape_cells(&source.shape, &source.memory, source.offset);
        } else if !self.memory.cells.is_empty() {
            self.memory = Raster::new(source.config.resolution_m, [0; 2]);
        }
        self.laser_changes = source.laser_changes;
        self.camera_changes = source.camera_changes;
    }
}

impl OccupancyGrid {
    /// An empty grid.
    pub fn new(config: GridConfig) -> Self {
        Self {
            config,
            shape: Raster::new(config.resolution_m, ()),
            offset: (0, 0),
            log_odds: Raster::new(config.resolution_m, 0.0),
            cleared: Raster::new(config.resolution_m, false),
            memory: Raster::new(config.resolution_m, [0; 2]),
            laser_changes: 0,
            camera_changes: 0,
        }
    }

    /// The log-odds layer (world coordinates through its own origin; it may reach beyond
    /// [`Self::extent`], with 0 there).
    pub fn log_odds(&self) -> &Raster<f32> {
        &self.log_odds
    }

    /// The layers' index of cell (cx, cy) of the shape, if it is inside the shape.
    #[inline]
    fn index(&self, cx: i64, cy: i64) -> Option<usize> {
        self.shape.index(cx, cy)?;
        let (ox, oy) = self.offset;
        Some((cy + oy) as usize * self.log_odds.width + (cx + ox) as usize)
    }

    /// Grows the shape (4 m beyond the box) and, when the shape outgrows them, the layers.
    fn ensure(&mut self, x0: f64, y0: f64, x1: f64, y1: f64) {
        self.shape.ensure(x0, y0, x1, y1);
        // The shape's corner cells, by their centres (clear of any boundary rounding).
        let half = 0.5 * self.shape.cell_m;
        let (sx0, sy0) = (self.shape.origin_x_m + half, self.shape.origin_y_m + half);
        let (sx1, sy1) = (
            self.shape.origin_x_m + self.shape.width as f64 * self.shape.cell_m - half,
            self.shape.origin_y_m + self.shape.height as f64 * self.shape.cell_m - half,
        );
        self.log_odds.ensure_amortised(sx0, sy0, sx1, sy1);
        self.cleared.ensure_amortised(sx0, sy0, sx1, sy1);
        if self.config.remembers() {
            self.memory.ensure_amortised(sx0, sy0, sx1, sy1);
        }
        let (ox, oy) = self.log_odds.cell_of(sx0, sy0);
        debug_assert_eq!((ox, oy), self.cleared.cell_of(sx0, sy0));
        self.offset = (ox, oy);
    }

    /// State of the cell at integer coordinates.
    pub fn state(&self, cx: i64, cy: i64) -> CellState {
        let (l, cleared) = self
            .index(cx, cy)
            .map_or((0.0, false), |i| (self.log_odds.cells[i], self.cleared.cells[i]));
        if l >= self.config.occupied_threshold {
            CellState::Occupied
        } else if cleared {
            CellState::Cleared
        } else if l <= self.config.free_threshold {
            CellState::Free
        } else {
            CellState::Unknown
        }
    }

    /// Whether a point at (x, y) lies where this map saw the floor free and nothing stand: no
    /// cell within `radius_cells` (a square) of its cell holds positive log-odds (nothing hit
    /// there more than it was seen through), and at least `free_share` of them hold log-odds
    /// at most `free_at_most` (seen free several times; a share, since a far beam's rays cross
    /// only some cells). A point there now is something that moved in (issue 33).
    pub fn moved_in_at(&self, x_m: f64, y_m: f64, radius_cells: i64, free_at_most: f32, free_share: f64) -> bool {
        let (cx, cy) = self.shape.cell_of(x_m, y_m);
        let r = radius_cells;
        let mut free = 0usize;
        for dy in -r..=r {
            for dx in -r..=r {
                let Some(i) = self.index(cx + dx, cy + dy) else {
                    return false;
                };
                let l = self.log_odds.cells[i];
                if l > 0.0 {
                    return false;
                }
                free += usize::from(l <= free_at_most);
            }
        }
        let side = (2 * r + 1) as f64;
        free as f64 >= free_share * side * side
    }

    /// State of the cell containing a world point.
    pub fn state_at(&self, x_m: f64, y_m: f64) -> CellState {
        let (cx, cy) = self.shape.cell_of(x_m, y_m);
        self.state(cx, cy)
    }

    /// Inserts a scan taken from `pose`. Returns the number of beams used; a non-finite pose or
    /// beam is skipped (and not counted), never inserted.
    pub fn insert(&mut self, pose: &Pose2, beams: &[Beam]) -> usize {
        if !pose.is_finite() {
            return 0;
        }
        let (mut x0, mut y0, mut x1, mut y1) = (pose.x_m, pose.y_m, pose.x_m, pose.y_m);
        for b in beams
            .iter()
            .filter(|b| b.kind != BeamKind::Ignore && b.range_m.is_finite() && b.bearing_rad.is_finite())
        {
            let (x, y) = pose.apply(b.range_m * b.bearing_rad.cos(), b.range_m * b.bearing_rad.sin());
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        let r = self.config.robot_radius_m;
        self.ensure(x0 - r, y0 - r, x1 + r, y1 + r);
        self.clear_disc(pose.x_m, pose.y_m, r);
        let mut used = 0;
        for b in beams {
            if b.kind == BeamKind::Ignore || !b.range_m.is_finite() || !b.bearing_rad.is_finite() || b.range_m < 0.0 {
                continue;
            }
            self.trace(pose, b);
            used += 1;
        }
        used
    }

    fn clear_disc(&mut self, x: f64, y: f64, r: f64) {
        let (cx0, cy0) = self.shape.cell_of(x - r, y - r);
        let (cx1, cy1) = self.shape.cell_of(x + r, y + r);
        for cy in cy0..=cy1 {
            for cx in cx0..=cx1 {
                let (px, py) = self.shape.centre(cx, cy);
                if (px - x).hypot(py - y) <= r
                    && let Some(i) = self.index(cx, cy)
                {
                    self.cleared.cells[i] = true;
                }
            }
        }
    }

    /// Walks the cells from the robot to the beam's end (Amanatides-Woo), updating log-odds.
    fn trace(&mut self, pose: &Pose2, beam: &Beam) {
        let c = self.config;
        let (dx, dy) = (pose.yaw_rad + beam.bearing_rad).sin_cos();
        let (dir_x, dir_y) = (dy, dx);
        let g = &self.shape;
        let (mut cx, mut cy) = g.cell_of(pose.x_m, pose.y_m);
        let (end_x, end_y) = (pose.x_m + dir_x * beam.range_m, pose.y_m + dir_y * beam.range_m);
        let (ex, ey) = g.cell_of(end_x, end_y);
        let step_x = if dir_x > 0.0 { 1 } else { -1 };
        let step_y = if dir_y > 0.0 { 1 } else { -1 };
        let cell = g.cell_m;
        let boundary = |i: i64, step: i64, o: f64, p: f64, d: f64| {
            if d == 0.0 {
                f64::INFINITY
            } else {
                (o + (i + i64::from(step > 0)) as f64 * cell - p) / d
            }
        };
        let mut t_x = boundary(cx, step_x, g.origin_x_m, pose.x_m, dir_x);
        let mut t_y = boundary(cy, step_y, g.origin_y_m, pose.y_m, dir_y);
        let dt_x = if dir_x == 0.0 {
            f64::INFINITY
        } else {
            cell / dir_x.abs()
        };
        let dt_y = if dir_y == 0.0 {
            f64::INFINITY
        } else {
            cell / dir_y.abs()
        };
        let limit = c.log_odds_limit;
        let (forgets, sensor) = (c.forgets_by(beam.laser), slot(beam.laser));
        let steps = ((ex - cx).abs() + (ey - cy).abs()) as usize + 2;
        for _ in 0..steps {
            if (cx, cy) == (ex, ey) {
                break;
            }
            let t = t_x.min(t_y);
            if let Some(i) = self.index(cx, cy) {
                if forgets && self.proves(i, (cx, cy), (dir_x, dir_y), beam.range_m - t, beam.laser) {
                    let (memory, changed) = sight_memory::passed(self.memory.cells[i][sensor]);
                    self.memory.cells[i][sensor] = memory;
                    if changed {
                        let was_occupied = u64::from(self.log_odds.cells[i] >= c.occupied_threshold);
                        if beam.laser {
                            self.laser_changes += was_occupied;
                        } else {
                            self.camera_changes += was_occupied;
                        }
                        self.log_odds.cells[i] = self.log_odds.cells[i].min(0.0);
                    }
                }
                self.log_odds.cells[i] = (self.log_odds.cells[i] + c.log_odds_free).max(-limit);
                if t <= c.cleared_range_m {
                    self.cleared.cells[i] = true;
                }
            }
            if t_x < t_y {
                cx += step_x;
                t_x += dt_x;
            } else {
                cy += step_y;
                t_y += dt_y;
            }
        }
        if let Some(i) = self.index(ex, ey)
            && beam.kind != BeamKind::FreeTo
        {
            let (from, delta) = match beam.kind {
                BeamKind::Hit => (self.log_odds.cells[i], c.log_odds_occupied),
                // A laser that hit this cell the last time it saw it, and hits it again, sees
                // something that stays: a hit in full (the merged map only).
                BeamKind::TentativeHit
                    if beam.laser && forgets && sight_memory::hit_last(self.memory.cells[i][sensor]) =>
                {
                    (self.log_odds.cells[i], c.log_odds_occupied)
                }
                BeamKind::TentativeHit => (
                    self.log_odds.cells[i].max(TENTATIVE_FLOOR_LOG_ODDS),
                    c.log_odds_occupied * TENTATIVE_HIT_SHARE,
                ),
                _ => (self.log_odds.cells[i], c.log_odds_free),
            };
            self.log_odds.cells[i] = (from + delta).clamp(-limit, limit);
            if forgets && matches!(beam.kind, BeamKind::Hit | BeamKind::TentativeHit) {
                self.memory.cells[i][sensor] = sight_memory::hit(self.memory.cells[i][sensor]);
            }
        }
    }

    /// Integer bounds of the grid: (width, height) in cells and the world origin.
    pub fn extent(&self) -> (usize, usize, f64, f64) {
        (
            self.shape.width,
            self.shape.height,
            self.shape.origin_x_m,
            self.shape.origin_y_m,
        )
    }

    /// The paper-style picture: obstacles black, cleared grey, free white, unknown light blue;
    /// each trajectory drawn as a polyline in its colour. `px_per_cell` >= 1.
    pub fn render(&self, px_per_cell: u32, trajectories: &[(Rgb<u8>, &[Pose2])]) -> RgbImage {
        let (w, h, ox, oy) = self.extent();
        let k = px_per_cell.max(1);
        let mut image = RgbImage::new((w as u32 * k).max(1), (h as u32 * k).max(1));
        for cy in 0..h {
            for cx in 0..w {
                let colour = match self.state(cx as i64, cy as i64) {
                    CellState::Occupied => Rgb([0, 0, 0]),
                    CellState::Cleared => Rgb([170, 170, 170]),
                    CellState::Free => Rgb([255, 255, 255]),
                    CellState::Unknown => Rgb([205, 215, 232]),
                };
                for dy in 0..k {
                    for dx in 0..k {
                        image.put_pixel(cx as u32 * k + dx, (h - 1 - cy) as u32 * k + dy, colour);
                    }
                }
            }
        }
        let res = self.config.resolution_m;
        let to_px = |x: f64, y: f64| {
            (
                (x - ox) / res * f64::from(k),
                (h as f64 - (y - oy) / res) * f64::from(k),
            )
        };
        for (colour, poses) in trajectories {
            for pair in poses.windows(2) {
                let (a, b) = (to_px(pair[0].x_m, pair[0].y_m), to_px(pair[1].x_m, pair[1].y_m));
                let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
                for i in 0..=n {
                    let t = i as f64 / n as f64;
                    let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
                    if x >= 0.0 && y >= 0.0 && (x as u32) < image.width() && (y as u32) < image.height() {
                        image.put_pixel(x as u32, y as u32, *colour);
                    }
                }
            }
        }
        image
    }
}

#[cfg(test)]
mod tests;
