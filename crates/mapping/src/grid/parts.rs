//! A grid as plain parts, for a state snapshot on disk (issue 29: the aggregator's scan log
//! compacted): the cells of its shape only, and checked when read back.

use super::{GridConfig, OccupancyGrid};
use crate::raster::Raster;
use serde::{Deserialize, Serialize};

/// An occupancy grid's shape and cells (row-major, row 0 at the smallest y).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GridParts {
    /// Its parameters.
    pub config: GridConfig,
    /// World x of the lower-left corner of cell (0, 0), metres.
    pub origin_x_m: f64,
    /// World y of the lower-left corner of cell (0, 0), metres.
    pub origin_y_m: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Log-odds per cell.
    pub log_odds: Vec<f32>,
    /// The "cleared" layer per cell.
    pub cleared: Vec<bool>,
    /// The lasers' memory per cell (empty: a grid that remembers nothing, or a snapshot made
    /// before the memory existed).
    #[serde(default)]
    pub laser: Vec<u8>,
    /// Cells whose evidence a laser dropped so far.
    #[serde(default)]
    pub laser_changes: u64,
    /// The cameras' memory per cell (empty as [`GridParts::laser`], or made before it existed).
    #[serde(default)]
    pub camera: Vec<u8>,
    /// Cells whose evidence a camera dropped so far.
    #[serde(default)]
    pub camera_changes: u64,
}

/// Parts that cannot be a grid, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("grid parts: {0}")]
pub struct GridPartsError(pub String);

impl OccupancyGrid {
    /// The grid as parts (a copy of its shape's cells).
    pub fn to_parts(&self) -> GridParts {
        self.clone().into_parts()
    }

    /// The grid as parts, its layers moved when they are the shape's size already (a clone's
    /// are), copied to the shape's cells otherwise.
    pub fn into_parts(self) -> GridParts {
        let fits = |w: usize, h: usize| w == self.shape.width && h == self.shape.height;
        let compact = if self.offset == (0, 0)
            && fits(self.log_odds.width, self.log_odds.height)
            && fits(self.cleared.width, self.cleared.height)
            && (!self.config.remembers() || fits(self.memory.width, self.memory.height))
        {
            self
        } else {
            self.clone()
        };
        GridParts {
            config: compact.config,
            origin_x_m: compact.shape.origin_x_m,
            origin_y_m: compact.shape.origin_y_m,
            width: compact.shape.width,
            height: compact.shape.height,
            log_odds: compact.log_odds.cells,
            cleared: compact.cleared.cells,
            laser: compact.memory.cells.iter().map(|m| m[0]).collect(),
            laser_changes: compact.laser_changes,
            camera: compact.memory.cells.iter().map(|m| m[1]).collect(),
            camera_changes: compact.camera_changes,
        }
    }

    /// The grid the parts describe, if they are consistent: a positive cell size, a finite
    /// origin, both layers as long as the shape, and log-odds finite within the clamp.
    pub fn from_parts(parts: GridParts) -> Result<Self, GridPartsError> {
        let GridParts {
            config,
            origin_x_m,
            origin_y_m,
            width,
            height,
            log_odds,
            cleared,
            laser,
            laser_changes,
            camera,
            camera_changes,
        } = parts;
        let bad = |why: String| Err(GridPartsError(why));
        let cell_m = config.resolution_m;
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return bad(format!("resolution_m {cell_m} is not a positive size"));
        }
        if !(origin_x_m.is_finite() && origin_y_m.is_finite()) {
            return bad(format!("origin ({origin_x_m}, {origin_y_m}) is not finite"));
        }
        let cells = width.checked_mul(height);
        if cells != Some(log_odds.len()) || cells != Some(cleared.len()) {
            return bad(format!(
                "{width} x {height} cells but {} log-odds and {} cleared",
                log_odds.len(),
                cleared.len()
            ));
        }
        let mut memory = Vec::new(); // a grid that forgets by neither keeps no memory
        if config.remembers() {
            for (name, layer) in [("laser", &laser), ("camera", &camera)] {
                if !layer.is_empty() && layer.len() != log_odds.len() {
                    return bad(format!("{width} x {height} cells but {} {name} memories", layer.len()));
                }
            }
            let at = |layer: &[u8], i: usize| layer.get(i).copied().unwrap_or(0);
            memory = (0..log_odds.len()).map(|i| [at(&laser, i), at(&camera, i)]).collect();
        }
        let limit = config.log_odds_limit;
        if let Some(i) = log_odds.iter().position(|v| !v.is_finite() || v.abs() > limit.abs()) {
            return bad(format!("log-odds {} at cell {i} is outside ±{limit}", log_odds[i]));
        }
        let (origin, size) = ((origin_x_m, origin_y_m), (width, height));
        Ok(Self {
            config,
            shape: Raster::from_cells(cell_m, origin, size, vec![(); width * height], ()),
            offset: (0, 0),
            log_odds: Raster::from_cells(cell_m, origin, size, log_odds, 0.0),
            cleared: Raster::from_cells(cell_m, origin, size, cleared, false),
            memory: if config.remembers() {
                Raster::from_cells(cell_m, origin, size, memory, [0; 2])
            } else {
                Raster::new(cell_m, [0; 2])
            },
            laser_changes,
            camera_changes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Beam, BeamKind};
    use pose::Pose2;

    #[test]
    fn a_grid_comes_back_from_its_parts_cell_for_cell_and_bad_parts_are_named() {
        let mut grid = OccupancyGrid::new(GridConfig::default());
        let beams: Vec<Beam> = (0..90)
            .map(|i| Beam {
                bearing_rad: f64::from(i) * 0.07,
                range_m: 2.0 + 0.01 * f64::from(i),
                kind: if i % 5 == 0 { BeamKind::Max } else { BeamKind::Hit },
                laser: false,
            })
            .collect();
        grid.insert(&Pose2::new(1.0, -2.0, 0.3), &beams);
        grid.insert(&Pose2::new(1.5, -2.0, 0.3), &beams);
        // A grown grid's layers have room to spare; a clone's are its shape: the same parts.
        assert_eq!(grid.clone().into_parts(), grid.to_parts());
        let back = OccupancyGrid::from_parts(grid.to_parts()).expect("consistent parts");
        assert_eq!(back.extent(), grid.extent());
        let (w, h, _, _) = grid.extent();
        for cy in 0..h as i64 {
            for cx in 0..w as i64 {
                assert_eq!(back.state(cx, cy), grid.state(cx, cy), "cell ({cx}, {cy})");
            }
        }
        let mut more = back;
        more.insert(&Pose2::new(4.0, 3.0, 0.0), &beams);
        assert!(more.extent().0 > w, "a restored grid grows as any other");

        let mut short = grid.to_parts();
        short.cleared.pop();
        let e = OccupancyGrid::from_parts(short).expect_err("short layer");
        assert!(e.to_string().contains("cleared"), "{e}");
        let mut nan = grid.to_parts();
        nan.log_odds[7] = f32::NAN;
        let e = OccupancyGrid::from_parts(nan).expect_err("NaN cell");
        assert!(e.to_string().contains("cell 7"), "{e}");
        let mut huge = grid.to_parts();
        huge.width = usize::MAX;
        assert!(OccupancyGrid::from_parts(huge).is_err(), "overflowing shape");
        // The grown grid itself (layers larger than its shape): copied to the same parts.
        let expected = grid.to_parts();
        assert_eq!(grid.into_parts(), expected);
    }
}
