//! Map and trajectory quality against the ground truth.

use crate::grid::{CellMap, CellState};
use crate::raster::Raster;
use pose::Pose2;
use serde::{Deserialize, Serialize};

/// The ground truth at the map's resolution: obstacle boundaries (what a floor-level boundary
/// sensor sees) and obstacle interiors.
#[derive(Debug, Clone)]
pub struct TruthGrid {
    /// 0 free, 1 boundary, 2 interior.
    pub cells: Raster<u8>,
}

/// A world point, metres.
pub type Point = (f64, f64);
/// A wall segment between two world points.
pub type Segment = (Point, Point);

const TRUTH_FREE: u8 = 0;
const TRUTH_BOUNDARY: u8 = 1;
const TRUTH_INTERIOR: u8 = 2;

impl TruthGrid {
    /// Rasterises wall segments and closed polygons (world metres) at `resolution_m`.
    pub fn new(resolution_m: f64, segments: &[Segment], polygons: &[Vec<Point>]) -> Self {
        let mut cells = Raster::new(resolution_m, TRUTH_FREE);
        let all = segments
            .iter()
            .flat_map(|(a, b)| [*a, *b])
            .chain(polygons.iter().flatten().copied());
        let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (x, y) in all {
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        if x0.is_finite() {
            cells.ensure(x0, y0, x1, y1);
        }
        for poly in polygons {
            let (px0, py0) = poly
                .iter()
                .fold((f64::INFINITY, f64::INFINITY), |a, p| (a.0.min(p.0), a.1.min(p.1)));
            let (px1, py1) = poly.iter().fold((f64::NEG_INFINITY, f64::NEG_INFINITY), |a, p| {
                (a.0.max(p.0), a.1.max(p.1))
            });
            let (cx0, cy0) = cells.cell_of(px0, py0);
            let (cx1, cy1) = cells.cell_of(px1, py1);
            for cy in cy0..=cy1 {
                for cx in cx0..=cx1 {
                    let (x, y) = cells.centre(cx, cy);
                    if inside(x, y, poly)
                        && let Some(i) = cells.index(cx, cy)
                    {
                        cells.cells[i] = TRUTH_INTERIOR;
                    }
                }
            }
        }
        let edges = segments.iter().copied().chain(
            polygons
                .iter()
                .flat_map(|p| (0..p.len()).map(move |i| (p[i], p[(i + 1) % p.len()]))),
        );
        for (a, b) in edges {
            let n = ((b.0 - a.0).hypot(b.1 - a.1) / (resolution_m / 4.0)).ceil().max(1.0) as usize;
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let (cx, cy) = cells.cell_of(a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
                if let Some(i) = cells.index(cx, cy) {
                    cells.cells[i] = TRUTH_BOUNDARY;
                }
            }
        }
        Self { cells }
    }

    /// Whether the cell containing a world point is an obstacle boundary.
    pub fn is_boundary(&self, x: f64, y: f64) -> bool {
        let (cx, cy) = self.cells.cell_of(x, y);
        self.cells.get(cx, cy) == TRUTH_BOUNDARY
    }

    /// Whether (x, y) is on an obstacle's boundary or inside it.
    pub fn covers(&self, x: f64, y: f64) -> bool {
        let (cx, cy) = self.cells.cell_of(x, y);
        self.cells.get(cx, cy) != TRUTH_FREE
    }
}

fn inside(x: f64, y: f64, poly: &[(f64, f64)]) -> bool {
    let mut result = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a.1 > y) != (b.1 > y) && x < (b.0 - a.0) * (y - a.1) / (b.1 - a.1) + a.0 {
            result = !result;
        }
        j = i;
    }
    result
}

/// Map quality figures.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MapMetrics {
    /// Share of the map's occupied cells within `tolerance` cells of a true boundary.
    pub occupied_precision: f64,
    /// Share of true boundary cells within reach of the trajectory that have a map occupied cell
    /// within `tolerance` cells.
    pub occupied_recall: f64,
    /// Harmonic mean of the two.
    pub occupied_f1: f64,
    /// Intersection over union of map-free (free or cleared) and truly free cells within reach.
    pub free_iou: f64,
    /// Share of truly free cells within reach that the map knows (free, cleared or occupied).
    pub coverage: f64,
    /// Occupied cells in the map.
    pub map_occupied_cells: usize,
    /// True boundary cells within reach.
    pub truth_boundary_cells: usize,
    /// Tolerance used, cells.
    pub tolerance_cells: i64,
}

/// The cells within `reach_m` of a trajectory pose (poses closer than 0.1 m to the last one
/// marked are skipped), on the truth raster's geometry.
fn reach_raster(t: &Raster<u8>, trajectory: &[Pose2], reach_m: f64) -> Raster<bool> {
    let mut reach = Raster::like(t, false);
    // Every few centimetres along the trajectory, mark the disc of radius reach_m.
    let r_cells = (reach_m / t.cell_m).ceil() as i64;
    let mut last: Option<(f64, f64)> = None;
    for p in trajectory {
        if last.is_some_and(|(x, y)| (p.x_m - x).hypot(p.y_m - y) < 0.1) {
            continue;
        }
        last = Some((p.x_m, p.y_m));
        let (cx, cy) = reach.cell_of(p.x_m, p.y_m);
        for dy in -r_cells..=r_cells {
            for dx in -r_cells..=r_cells {
                if ((dx * dx + dy * dy) as f64) * t.cell_m * t.cell_m <= reach_m * reach_m
                    && let Some(i) = reach.index(cx + dx, cy + dy)
                {
                    reach.cells[i] = true;
                }
            }
        }
    }
    reach
}

/// Compares a map with the truth. "Within reach" means within `reach_m` of a trajectory pose
/// (the same region for every sensor, so that maps are compared on equal terms).
pub fn map_metrics(
    map: &impl CellMap,
    truth: &TruthGrid,
    trajectory: &[Pose2],
    reach_m: f64,
    tolerance_cells: i64,
) -> MapMetrics {
    let t = &truth.cells;
    let reach = reach_raster(t, trajectory, reach_m);
    let map_state = |x: f64, y: f64| map.state_at(x, y);
    let near = |x: f64, y: f64, pred: &dyn Fn(f64, f64) -> bool| {
        (-tolerance_cells..=tolerance_cells).any(|dy| {
            (-tolerance_cells..=tolerance_cells).any(|dx| pred(x + dx as f64 * t.cell_m, y + dy as f64 * t.cell_m))
        })
    };
    // Precision over the map's occupied cells.
    let (w, h, ox, oy) = map.extent();
    let res = map.resolution_m();
    let (mut map_occ, mut map_occ_ok) = (0usize, 0usize);
    for cy in 0..h as i64 {
        for cx in 0..w as i64 {
            if map.state(cx, cy) == CellState::Occupied {
                map_occ += 1;
                let (x, y) = (ox + (cx as f64 + 0.5) * res, oy + (cy as f64 + 0.5) * res);
                if near(x, y, &|x, y| truth.is_boundary(x, y)) {
                    map_occ_ok += 1;
                }
            }
        }
    }
    let (mut truth_b, mut truth_b_ok, mut free_t, mut free_m, mut free_both, mut known) =
        (0usize, 0usize, 0usize, 0usize, 0usize, 0usize);
    for cy in 0..t.height as i64 {
        for cx in 0..t.width as i64 {
            if !reach.get(cx, cy) {
                continue;
            }
            let (x, y) = t.centre(cx, cy);
            let truth_cell = t.get(cx, cy);
            let m = map_state(x, y);
            let map_free = matches!(m, CellState::Free | CellState::Cleared);
            if truth_cell == TRUTH_BOUNDARY {
                truth_b += 1;
                if near(x, y, &|x, y| map_state(x, y) == CellState::Occupied) {
                    truth_b_ok += 1;
                }
            }
            let truly_free = truth_cell == TRUTH_FREE;
            free_t += usize::from(truly_free);
            free_m += usize::from(map_free);
            free_both += usize::from(truly_free && map_free);
            known += usize::from(truly_free && m != CellState::Unknown);
        }
    }
    let precision = map_occ_ok as f64 / map_occ.max(1) as f64;
    let recall = truth_b_ok as f64 / truth_b.max(1) as f64;
    MapMetrics {
        occupied_precision: precision,
        occupied_recall: recall,
        occupied_f1: if precision + recall > 0.0 {
            2.0 * precision * recall / (precision + recall)
        } else {
            0.0
        },
        free_iou: free_both as f64 / (free_t + free_m - free_both).max(1) as f64,
        coverage: known as f64 / free_t.max(1) as f64,
        map_occupied_cells: map_occ,
        truth_boundary_cells: truth_b,
        tolerance_cells,
    }
}

/// Trajectory error figures.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryMetrics {
    /// Absolute trajectory error, RMS of position errors, metres.
    pub ate_rmse_m: f64,
    /// Largest position error, metres.
    pub max_error_m: f64,
    /// Mean relative translation error over 1 m of travel, metres per metre.
    pub rpe_per_m: f64,
    /// Path length of the truth, metres.
    pub path_m: f64,
}

/// Compares an estimated trajectory with the truth (same length, same frames).
pub fn trajectory_metrics(estimate: &[Pose2], truth: &[Pose2]) -> TrajectoryMetrics {
    let n = estimate.len().min(truth.len());
    if n == 0 {
        return TrajectoryMetrics::default();
    }
    let errors: Vec<f64> = (0..n)
        .map(|i| (estimate[i].x_m - truth[i].x_m).hypot(estimate[i].y_m - truth[i].y_m))
        .collect();
    let mut along = vec![0.0; n];
    for i in 1..n {
        along[i] = along[i - 1] + (truth[i].x_m - truth[i - 1].x_m).hypot(truth[i].y_m - truth[i - 1].y_m);
    }
    let (mut rpe_sum, mut rpe_n) = (0.0, 0usize);
    let mut j = 0;
    for i in 0..n {
        while j < n && along[j] - along[i] < 1.0 {
            j += 1;
        }
        if j >= n {
            break;
        }
        let d_true = truth[i].between(&truth[j]);
        let d_est = estimate[i].between(&estimate[j]);
        rpe_sum += (d_true.x_m - d_est.x_m).hypot(d_true.y_m - d_est.y_m) / (along[j] - along[i]);
        rpe_n += 1;
    }
    TrajectoryMetrics {
        ate_rmse_m: (errors.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt(),
        max_error_m: errors.iter().copied().fold(0.0, f64::max),
        rpe_per_m: if rpe_n > 0 { rpe_sum / rpe_n as f64 } else { 0.0 },
        path_m: along[n - 1],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Beam, BeamKind, GridConfig, OccupancyGrid};

    #[test]
    fn truth_raster_matches_hand_computed_cells() {
        // 0.25 m cells; the raster origin is at (-4, -4) (bounds less the 4 m growth margin), so
        // world x = 0 is the left edge of column 16. A 1 m x 0.5 m box from the origin touches
        // columns 16..=20 (x = 1.0 is the left edge of column 20) and rows 16..=18; its edges
        // make a ring of 12 cells. A wall from (2, 0) to (2, 1) is column 24, rows 16..=20.
        let truth = TruthGrid::new(
            0.25,
            &[((2.0, 0.0), (2.0, 1.0))],
            &[vec![(0.0, 0.0), (1.0, 0.0), (1.0, 0.5), (0.0, 0.5)]],
        );
        let c = &truth.cells;
        assert_eq!((c.origin_x_m, c.origin_y_m), (-4.0, -4.0));
        let mut expected = Vec::new();
        for col in 16..=20 {
            expected.push((col, 16));
            expected.push((col, 18));
        }
        expected.extend([(16, 17), (20, 17)]);
        expected.extend((16..=20).map(|row| (24, row)));
        expected.sort();
        let mut actual: Vec<(i64, i64)> = (0..c.height as i64)
            .flat_map(|y| (0..c.width as i64).map(move |x| (x, y)))
            .filter(|&(x, y)| c.get(x, y) == TRUTH_BOUNDARY)
            .collect();
        actual.sort();
        assert_eq!(actual, expected);
        // Interior cells of a larger box are marked as such.
        let big = TruthGrid::new(0.25, &[], &[vec![(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]]);
        let (cx, cy) = big.cells.cell_of(1.1, 1.1);
        assert_eq!(big.cells.get(cx, cy), TRUTH_INTERIOR);
    }

    #[test]
    fn a_perfect_map_scores_one_and_an_empty_map_zero_recall() {
        // A wall along x = 2 for y in [-1, 1]; a robot at the origin scanning it.
        let truth = TruthGrid::new(0.05, &[((2.0, -1.0), (2.0, 1.0))], &[]);
        let mut map = OccupancyGrid::new(GridConfig::default());
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let beams: Vec<Beam> = (-300..=300)
            .map(|i| {
                let y = f64::from(i) / 300.0;
                Beam {
                    bearing_rad: y.atan2(2.0),
                    range_m: 2.0f64.hypot(y) + 0.01,
                    kind: BeamKind::Hit,
                    laser: false,
                }
            })
            .collect();
        for _ in 0..2 {
            map.insert(&pose, &beams);
        }
        let m = map_metrics(&map, &truth, &[pose], 3.0, 1);
        assert!(m.occupied_precision > 0.999 && m.occupied_recall > 0.999, "{m:?}");
        assert!((m.occupied_f1 - 1.0).abs() < 1e-3);
        let empty = OccupancyGrid::new(GridConfig::default());
        let e = map_metrics(&empty, &truth, &[pose], 3.0, 1);
        assert_eq!(e.occupied_recall, 0.0);
        assert_eq!(e.coverage, 0.0);
    }

    #[test]
    fn trajectory_errors() {
        let truth: Vec<Pose2> = (0..50).map(|i| Pose2::new(0.1 * f64::from(i), 0.0, 0.0)).collect();
        let shifted: Vec<Pose2> = truth.iter().map(|p| Pose2::new(p.x_m, p.y_m + 0.2, 0.0)).collect();
        let t = trajectory_metrics(&shifted, &truth);
        assert!((t.ate_rmse_m - 0.2).abs() < 1e-9 && t.rpe_per_m < 1e-9, "{t:?}");
        let same = trajectory_metrics(&truth, &truth);
        assert_eq!(same.ate_rmse_m, 0.0);
    }
}
