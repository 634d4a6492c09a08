//! The merged map in tiles: which changed since the last publication, and each tile's cells.

use super::{AggregatorState, TILE_CELLS};
use crate::change_objects::SeenAt;
use mapping::grid::Beam;
use pose::Pose2;
use proto::MapTile;
use std::collections::BTreeSet;

impl AggregatorState {
    pub(super) fn mark_dirty(&mut self, pose: &Pose2, beams: &[Beam], seen: SeenAt) {
        // The box of the robot and every beam's end (a laser's reach beyond the cameras').
        let (mut x0, mut y0, mut x1, mut y1) = (pose.x_m, pose.y_m, pose.x_m, pose.y_m);
        for b in beams {
            let (s, c) = (pose.yaw_rad + b.bearing_rad).sin_cos();
            let (x, y) = (pose.x_m + b.range_m * c, pose.y_m + b.range_m * s);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        let cell = self.grid_config.resolution_m * TILE_CELLS as f64;
        let tile = |v: f64| (v / cell).floor() as i64;
        // Half a metre beyond: a cell the footprint clears, rounding at a tile's edge.
        for ty in tile(y0 - 0.5)..=tile(y1 + 0.5) {
            for tx in tile(x0 - 0.5)..=tile(x1 + 0.5) {
                // The latest scan that reached the tile since its last publication.
                let at = self.dirty.entry((tx, ty)).or_insert(seen);
                if seen.frame_seq >= at.frame_seq {
                    *at = seen;
                }
            }
        }
    }

    /// Marks every tile of the merged map's extent changed (a restored map is published whole).
    pub(super) fn mark_all_dirty(&mut self) {
        let (w, h, x0, y0) = self.merged.extent();
        if w == 0 || h == 0 {
            return;
        }
        let cell = self.grid_config.resolution_m * TILE_CELLS as f64;
        let tile = |v: f64| (v / cell).floor() as i64;
        let (x1, y1) = (
            x0 + w as f64 * self.grid_config.resolution_m,
            y0 + h as f64 * self.grid_config.resolution_m,
        );
        for ty in tile(y0)..=tile(y1) {
            for tx in tile(x0)..=tile(x1) {
                self.dirty.insert((tx, ty), self.latest_seen);
            }
        }
    }

    /// Adds the tiles a scan from each of `poses` whose beams reach `reach_m` (at least the
    /// cameras' reach) can change to `tiles`.
    pub(super) fn tiles_near(&self, poses: &[Pose2], reach_m: f64, tiles: &mut BTreeSet<(i64, i64)>) {
        let r = reach_m.max(self.reach_m) + 0.5;
        let cell = self.grid_config.resolution_m * TILE_CELLS as f64;
        let tile = |v: f64| (v / cell).floor() as i64;
        for pose in poses {
            for ty in tile(pose.y_m - r)..=tile(pose.y_m + r) {
                for tx in tile(pose.x_m - r)..=tile(pose.x_m + r) {
                    tiles.insert((tx, ty));
                }
            }
        }
    }

    /// The tiles changed since the last call (and forgets them).
    pub fn take_dirty_tiles(&mut self) -> Vec<MapTile> {
        self.take_dirty_tiles_seen().0
    }

    /// The same, with when each was last reached: the stamp and frame of the latest scan that
    /// reached it (a redraw's or a restore's tiles: the latest merged).
    pub fn take_dirty_tiles_seen(&mut self) -> (Vec<MapTile>, Vec<SeenAt>) {
        let dirty = std::mem::take(&mut self.dirty);
        dirty
            .into_iter()
            .map(|((tx, ty), seen)| (self.tile(tx, ty), seen))
            .unzip()
    }

    /// Every tile of the merged map.
    pub fn all_tiles(&self) -> Vec<MapTile> {
        let (w, h, ox, oy) = self.merged.extent();
        if w == 0 || h == 0 {
            return Vec::new();
        }
        let cell = self.grid_config.resolution_m * TILE_CELLS as f64;
        let tile = |v: f64| (v / cell).floor() as i64;
        let res = self.grid_config.resolution_m;
        let (x1, y1) = (ox + w as f64 * res, oy + h as f64 * res);
        let mut tiles = Vec::new();
        for ty in tile(oy)..=tile(y1) {
            for tx in tile(ox)..=tile(x1) {
                let t = self.tile(tx, ty);
                if t.log_odds_q4.iter().any(|&v| v != 0) {
                    tiles.push(t);
                }
            }
        }
        tiles
    }

    /// One tile of the merged map: log-odds in units of 1/16, cells in world-anchored indices.
    fn tile(&self, tx: i64, ty: i64) -> MapTile {
        let res = self.grid_config.resolution_m;
        let raster = self.merged.log_odds();
        let (x0, y0) = (tx * TILE_CELLS, ty * TILE_CELLS);
        let mut cells = Vec::with_capacity((TILE_CELLS * TILE_CELLS) as usize);
        for cy in y0..y0 + TILE_CELLS {
            for cx in x0..x0 + TILE_CELLS {
                let (x, y) = ((cx as f64 + 0.5) * res, (cy as f64 + 0.5) * res);
                let (rx, ry) = raster.cell_of(x, y);
                cells.push((raster.get(rx, ry) * 16.0).round().clamp(-127.0, 127.0) as i8);
            }
        }
        MapTile {
            x0_cell: x0,
            y0_cell: y0,
            width: TILE_CELLS as u32,
            height: TILE_CELLS as u32,
            log_odds_q4: cells,
        }
    }
}
