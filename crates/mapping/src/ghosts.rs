//! Ghost cells (issue 33): a map's occupied cells where something once stood (an actor's or a
//! robot's path, a moved object's old place) but nothing has for a while, and that nothing
//! standing now explains. The truth grids come from the caller (the simulator's movers).

use crate::metrics::{MapMetrics, TruthGrid};
use crate::{CellMap, CellState};
use serde::{Deserialize, Serialize};

/// The ghost cells of a map.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct GhostCells {
    /// Occupied cells where something stood, but nothing has for `recent_s` seconds and
    /// nothing stands at the end.
    pub ghost_cells: u64,
    /// The map's occupied cells.
    pub occupied_cells: u64,
    /// `ghost_cells / occupied_cells`.
    pub share: f64,
    /// The window, seconds.
    pub recent_s: f64,
}

/// A moving world's map against the truth at the end of the run.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MovingWorldMetrics {
    /// The end of the run, seconds of simulated time.
    pub end_s: f64,
    /// The map against what stands at `end_s`.
    pub map_at_end: MapMetrics,
    /// Its ghost cells.
    pub ghosts: GhostCells,
    /// Each changed object: what the map kept of where it stood and found of where it stands.
    #[serde(default)]
    pub changes: Vec<ChangeOutcome>,
}

/// What the map says at the end about one changed object.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ChangeOutcome {
    /// The object's name.
    pub object: String,
    /// Its last change, seconds.
    pub last_change_s: f64,
    /// Of its outline where it stood before its first change (if it stood), the share of
    /// boundary cells the map still holds occupied (0: it left the map), leaving out cells
    /// where something stands at the end.
    pub old_place_still_occupied: Option<f64>,
    /// Of its outline where it stands at the end (if it stands), the share of boundary cells
    /// the map holds occupied within the tolerance (1: its new place is in the map).
    pub new_place_found: Option<f64>,
}

/// Of `outline`'s boundary cells (a truth grid of it alone), the share within `tolerance_cells`
/// of an occupied cell of `map`, leaving out cells within the tolerance of `except`'s
/// obstacles (`None`: no boundary cell counted).
pub fn boundary_share_occupied(
    map: &impl CellMap,
    outline: &TruthGrid,
    except: Option<&TruthGrid>,
    tolerance_cells: i64,
) -> Option<f64> {
    let t = &outline.cells;
    let res = t.cell_m;
    let near = |x: f64, y: f64, pred: &dyn Fn(f64, f64) -> bool| {
        (-tolerance_cells..=tolerance_cells)
            .any(|dy| (-tolerance_cells..=tolerance_cells).any(|dx| pred(x + dx as f64 * res, y + dy as f64 * res)))
    };
    let (mut counted, mut occupied) = (0usize, 0usize);
    for cy in 0..t.height as i64 {
        for cx in 0..t.width as i64 {
            let (x, y) = t.centre(cx, cy);
            if !outline.is_boundary(x, y) || except.is_some_and(|e| near(x, y, &|x, y| e.covers(x, y))) {
                continue;
            }
            counted += 1;
            occupied += usize::from(near(x, y, &|x, y| map.state_at(x, y) == CellState::Occupied));
        }
    }
    (counted > 0).then(|| occupied as f64 / counted as f64)
}

/// The truth grids ghost cells are judged with.
#[derive(Debug, Clone, Copy)]
pub struct GhostTruth<'a> {
    /// What stands at the end.
    pub at_end: &'a TruthGrid,
    /// Everywhere something moving ever stood.
    pub ever: &'a TruthGrid,
    /// Where something moving stood in the last `recent_s`.
    pub recent: &'a TruthGrid,
    /// The window, seconds.
    pub recent_s: f64,
}

/// Counts `map`'s ghost cells, a cell counting as near a truth within `tolerance_cells`.
pub fn ghost_cells(map: &impl CellMap, truth: &GhostTruth, tolerance_cells: i64) -> GhostCells {
    let res = map.resolution_m();
    let near = |x: f64, y: f64, grid: &TruthGrid| {
        (-tolerance_cells..=tolerance_cells).any(|dy| {
            (-tolerance_cells..=tolerance_cells).any(|dx| grid.covers(x + dx as f64 * res, y + dy as f64 * res))
        })
    };
    let (w, h, ox, oy) = map.extent();
    let (mut occupied, mut ghosts) = (0u64, 0u64);
    for cy in 0..h as i64 {
        for cx in 0..w as i64 {
            if map.state(cx, cy) != CellState::Occupied {
                continue;
            }
            occupied += 1;
            let (x, y) = (ox + (cx as f64 + 0.5) * res, oy + (cy as f64 + 0.5) * res);
            if near(x, y, truth.ever) && !near(x, y, truth.recent) && !near(x, y, truth.at_end) {
                ghosts += 1;
            }
        }
    }
    GhostCells {
        ghost_cells: ghosts,
        occupied_cells: occupied,
        share: ghosts as f64 / occupied.max(1) as f64,
        recent_s: truth.recent_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Beam, BeamKind, GridConfig, OccupancyGrid};
    use pose::Pose2;

    #[test]
    fn a_trail_where_an_actor_walked_long_ago_is_ghost_and_a_wall_that_stands_is_not() {
        let config = GridConfig::default();
        let mut grid = OccupancyGrid::new(config);
        // Hits at x = 2 (a wall that stands) and at x = 4 (where an actor walked long ago).
        for y in [-0.5f64, -0.25, 0.0, 0.25, 0.5] {
            for x in [2.0f64, 4.0] {
                for _ in 0..5 {
                    let bearing = y.atan2(x);
                    let beam = Beam {
                        bearing_rad: bearing,
                        range_m: x.hypot(y),
                        kind: BeamKind::Hit,
                        laser: false,
                    };
                    grid.insert(&Pose2::default(), &[beam]);
                }
            }
        }
        let res = config.resolution_m;
        let wall = TruthGrid::new(res, &[((2.0, -0.6), (2.0, 0.6))], &[]);
        let trail = TruthGrid::new(res, &[], &[vec![(3.8, -0.6), (4.2, -0.6), (4.2, 0.6), (3.8, 0.6)]]);
        let nothing = TruthGrid::new(res, &[], &[]);
        let truth = GhostTruth {
            at_end: &wall,
            ever: &trail,
            recent: &nothing,
            recent_s: 10.0,
        };
        let g = ghost_cells(&grid, &truth, 2);
        assert!(g.occupied_cells > 0 && g.ghost_cells > 0, "{g:?}");
        assert!(
            g.ghost_cells < g.occupied_cells,
            "the wall's cells are no ghosts: {g:?}"
        );
        // Something stood there recently: not a ghost.
        let truth = GhostTruth {
            at_end: &wall,
            ever: &trail,
            recent: &trail,
            recent_s: 10.0,
        };
        assert_eq!(ghost_cells(&grid, &truth, 2).ghost_cells, 0);
    }
}
