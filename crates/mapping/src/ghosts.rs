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
    /// What the fleet's mapping sensors could see of its old place after its last change
    /// (`None`: it did not stand before).
    #[serde(default)]
    pub old_place_seen: Option<PlaceSeen>,
    /// What they could see of its place at the end after its last change (`None`: it does not
    /// stand then).
    #[serde(default)]
    pub new_place_seen: Option<PlaceSeen>,
    /// Seconds after its last change when the aggregator's `map/changes` first named something
    /// that left over its old place (`None`: never, or it did not stand before).
    #[serde(default)]
    pub old_place_named_after_s: Option<f64>,
    /// The same for something that arrived over its place at the end.
    #[serde(default)]
    pub new_place_named_after_s: Option<f64>,
}

/// A group of cells that `map/changes` named as having changed the same way (an object that
/// arrived or left), in simulated time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NamedChange {
    /// Its cells went occupied (something arrived); false: they went free (it left).
    pub occupied: bool,
    /// Its box (x0, y0, x1, y1), metres.
    pub box_m: (f64, f64, f64, f64),
    /// When its first cell flipped, seconds.
    pub first_s: f64,
}

impl NamedChange {
    /// Whether its box comes within `margin_m` of the box of `points` (x, y metres).
    pub fn over(&self, points: &[(f64, f64)], margin_m: f64) -> bool {
        let Some(((x0, y0), (x1, y1))) = points
            .iter()
            .fold(None, |b: Option<((f64, f64), (f64, f64))>, &(x, y)| {
                Some(b.map_or(((x, y), (x, y)), |((a, b), (c, d))| {
                    ((a.min(x), b.min(y)), (c.max(x), d.max(y)))
                }))
            })
        else {
            return false;
        };
        let (bx0, by0, bx1, by1) = self.box_m;
        bx0 <= x1 + margin_m && x0 - margin_m <= bx1 && by0 <= y1 + margin_m && y0 - margin_m <= by1
    }
}

impl ChangeOutcome {
    /// One line of figures: `old place: 12 % of the outline still occupied; 80 % seen after
    /// the change, 3 passes, 5 % of that still occupied · new place: …`.
    pub fn figures(&self) -> String {
        let share = |v: Option<f64>| v.map_or("–".to_owned(), |v| format!("{:.0} %", 100.0 * v));
        let seen = |p: &Option<PlaceSeen>, what: &str| {
            p.map_or(String::new(), |p| {
                format!(
                    "; {} seen after the change, {} passes, {} of that {what}",
                    share(Some(p.seen_share)),
                    p.passes,
                    share(p.occupied_of_seen)
                )
            })
        };
        let named = |after_s: Option<f64>, stood: bool| match after_s {
            Some(s) => format!("; named by map/changes {s:.1} s after"),
            None if stood => "; not named by map/changes".to_owned(),
            None => String::new(),
        };
        format!(
            "old place: {} of the outline still occupied{}{} · new place: {} found{}{}",
            share(self.old_place_still_occupied),
            seen(&self.old_place_seen, "still occupied"),
            named(self.old_place_named_after_s, self.old_place_still_occupied.is_some()),
            share(self.new_place_found),
            seen(&self.new_place_seen, "found"),
            named(self.new_place_named_after_s, self.new_place_found.is_some()),
        )
    }
}

/// What the fleet could see of one place of a changed object after its change, and what the
/// map holds there.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct PlaceSeen {
    /// Share of the place's boundary cells some robot's mapping sensor had in line of sight in
    /// at least two frames after the change.
    pub seen_share: f64,
    /// Of those cells, the share the map holds occupied (`None`: none seen). For an old place,
    /// what should have gone; for a new place, what was found.
    pub occupied_of_seen: Option<f64>,
    /// Passes: a robot seeing at least a tenth of the place, gaps of two frames at most.
    pub passes: u32,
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
    share_occupied(map, &boundary_points(outline, except, tolerance_cells), tolerance_cells)
}

/// The centres of `outline`'s boundary cells, leaving out those within `tolerance_cells` of
/// `except`'s obstacles.
pub fn boundary_points(outline: &TruthGrid, except: Option<&TruthGrid>, tolerance_cells: i64) -> Vec<(f64, f64)> {
    let t = &outline.cells;
    let res = t.cell_m;
    let mut points = Vec::new();
    for cy in 0..t.height as i64 {
        for cx in 0..t.width as i64 {
            let (x, y) = t.centre(cx, cy);
            if outline.is_boundary(x, y)
                && !except.is_some_and(|e| near(x, y, res, tolerance_cells, |x, y| e.covers(x, y)))
            {
                points.push((x, y));
            }
        }
    }
    points
}

/// Of `points`, the share within `tolerance_cells` of an occupied cell of `map` (`None`: no
/// points).
pub fn share_occupied(map: &impl CellMap, points: &[(f64, f64)], tolerance_cells: i64) -> Option<f64> {
    let res = map.resolution_m();
    let occupied = points
        .iter()
        .filter(|&&(x, y)| {
            near(x, y, res, tolerance_cells, |x, y| {
                map.state_at(x, y) == CellState::Occupied
            })
        })
        .count();
    (!points.is_empty()).then(|| occupied as f64 / points.len() as f64)
}

/// Whether `pred` holds within `tolerance_cells` (a square of `res` cells) of (x, y).
fn near(x: f64, y: f64, res: f64, tolerance_cells: i64, pred: impl Fn(f64, f64) -> bool) -> bool {
    (-tolerance_cells..=tolerance_cells)
        .any(|dy| (-tolerance_cells..=tolerance_cells).any(|dx| pred(x + dx as f64 * res, y + dy as f64 * res)))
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
