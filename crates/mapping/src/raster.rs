//! A dense 2-D raster over the world that grows to cover whatever is written into it.

/// Cells of `cell_m` metres; cell (0, 0) has its lower-left corner at `origin`.
#[derive(Debug, Clone, PartialEq)]
pub struct Raster<T> {
    /// Cell size, metres.
    pub cell_m: f64,
    /// World x of the lower-left corner of cell (0, 0).
    pub origin_x_m: f64,
    /// World y of the lower-left corner of cell (0, 0).
    pub origin_y_m: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Row-major cells, row 0 at the bottom (smallest y).
    pub cells: Vec<T>,
    fill: T,
}

/// Growth happens in steps of this many metres beyond what is needed.
const GROW_MARGIN_M: f64 = 4.0;

impl<T: Copy + PartialEq> Raster<T> {
    /// An empty raster.
    pub fn new(cell_m: f64, fill: T) -> Self {
        Self {
            cell_m,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            width: 0,
            height: 0,
            cells: Vec::new(),
            fill,
        }
    }

    /// A raster of `size` (width, height) cells of `cell_m` whose cell (0, 0) has its lower-left
    /// corner at `origin`; `cells` must hold width × height values (the caller checks).
    pub(crate) fn from_cells(cell_m: f64, origin: (f64, f64), size: (usize, usize), cells: Vec<T>, fill: T) -> Self {
        debug_assert_eq!(cells.len(), size.0 * size.1);
        Self {
            cell_m,
            origin_x_m: origin.0,
            origin_y_m: origin.1,
            width: size.0,
            height: size.1,
            cells,
            fill,
        }
    }

    /// A raster with the same geometry as `other`, filled with `fill`.
    pub fn like<U>(other: &Raster<U>, fill: T) -> Self {
        Self {
            cell_m: other.cell_m,
            origin_x_m: other.origin_x_m,
            origin_y_m: other.origin_y_m,
            width: other.width,
            height: other.height,
            cells: vec![fill; other.width * other.height],
            fill,
        }
    }

    /// Becomes `shape`'s geometry, its cells `from`'s cells under `shape` (`shape`'s cell (0, 0)
    /// is `from`'s cell `offset`), reusing this raster's allocation.
    pub fn copy_shape_cells<U>(&mut self, shape: &Raster<U>, from: &Raster<T>, offset: (i64, i64))
    where
        T: Copy,
    {
        (self.cell_m, self.origin_x_m, self.origin_y_m) = (shape.cell_m, shape.origin_x_m, shape.origin_y_m);
        (self.width, self.height, self.fill) = (shape.width, shape.height, from.fill);
        self.cells.clear();
        let (w, (ox, oy)) = (shape.width, offset);
        for row in 0..shape.height {
            let start = (row + oy as usize) * from.width + ox as usize;
            self.cells.extend_from_slice(&from.cells[start..start + w]);
        }
    }

    /// Integer cell coordinates of a world point (may be outside the raster).
    #[inline]
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> (i64, i64) {
        (
            ((x_m - self.origin_x_m) / self.cell_m).floor() as i64,
            ((y_m - self.origin_y_m) / self.cell_m).floor() as i64,
        )
    }

    /// World centre of a cell.
    pub fn centre(&self, cx: i64, cy: i64) -> (f64, f64) {
        (
            self.origin_x_m + (cx as f64 + 0.5) * self.cell_m,
            self.origin_y_m + (cy as f64 + 0.5) * self.cell_m,
        )
    }

    /// Index of a cell, if inside.
    #[inline]
    pub fn index(&self, cx: i64, cy: i64) -> Option<usize> {
        (cx >= 0 && cy >= 0 && (cx as usize) < self.width && (cy as usize) < self.height)
            .then(|| cy as usize * self.width + cx as usize)
    }

    /// The cell value (the fill value outside).
    #[inline]
    pub fn get(&self, cx: i64, cy: i64) -> T {
        self.index(cx, cy).map_or(self.fill, |i| self.cells[i])
    }

    /// Grows (never shrinks) so that the world box [x0, x1] x [y0, y1] is inside.
    pub fn ensure(&mut self, x0: f64, y0: f64, x1: f64, y1: f64) {
        self.ensure_with_margin(x0, y0, x1, y1, GROW_MARGIN_M);
    }

    /// [`Raster::ensure`], growing by at least half the current size when it grows, so a map
    /// that keeps growing is copied O(log size) times, not every few metres (for rasters no one
    /// looks at, e.g. the scan matcher's).
    pub fn ensure_amortised(&mut self, x0: f64, y0: f64, x1: f64, y1: f64) {
        let half_m = 0.5 * self.width.max(self.height) as f64 * self.cell_m;
        self.ensure_with_margin(x0, y0, x1, y1, half_m.max(GROW_MARGIN_M));
    }

    fn ensure_with_margin(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, margin_m: f64) {
        if self.width > 0 {
            let (cx0, cy0) = self.cell_of(x0, y0);
            let (cx1, cy1) = self.cell_of(x1, y1);
            if cx0 >= 0
                && cy0 >= 0
                && (cx1 as usize) < self.width
                && (cy1 as usize) < self.height
                && cx1 >= 0
                && cy1 >= 0
            {
                return;
            }
        }
        let (mut nx0, mut ny0, mut nx1, mut ny1) = (x0 - margin_m, y0 - margin_m, x1 + margin_m, y1 + margin_m);
        if self.width > 0 {
            nx0 = nx0.min(self.origin_x_m);
            ny0 = ny0.min(self.origin_y_m);
            nx1 = nx1.max(self.origin_x_m + self.width as f64 * self.cell_m);
            ny1 = ny1.max(self.origin_y_m + self.height as f64 * self.cell_m);
        }
        // Keep cell boundaries aligned with the old ones (whole cells of shift).
        let shift_x = if self.width > 0 {
            ((self.origin_x_m - nx0) / self.cell_m).ceil()
        } else {
            0.0
        };
        let shift_y = if self.width > 0 {
            ((self.origin_y_m - ny0) / self.cell_m).ceil()
        } else {
            0.0
        };
        // A new raster's cell boundaries fall on whole multiples of the cell size.
        let origin_x = if self.width > 0 {
            self.origin_x_m - shift_x * self.cell_m
        } else {
            (nx0 / self.cell_m).floor() * self.cell_m
        };
        let origin_y = if self.width > 0 {
            self.origin_y_m - shift_y * self.cell_m
        } else {
            (ny0 / self.cell_m).floor() * self.cell_m
        };
        let width = ((nx1 - origin_x) / self.cell_m).ceil() as usize;
        let height = ((ny1 - origin_y) / self.cell_m).ceil() as usize;
        let mut cells = vec![self.fill; width * height];
        for row in 0..self.height {
            let dst = (row + shift_y as usize) * width + shift_x as usize;
            cells[dst..dst + self.width].copy_from_slice(&self.cells[row * self.width..(row + 1) * self.width]);
        }
        *self = Self {
            cell_m: self.cell_m,
            origin_x_m: origin_x,
            origin_y_m: origin_y,
            width,
            height,
            cells,
            fill: self.fill,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn growing_keeps_values_at_their_world_position() {
        let mut r = Raster::new(0.5, 0u8);
        r.ensure(0.0, 0.0, 1.0, 1.0);
        let (cx, cy) = r.cell_of(0.3, 0.7);
        let i = r.index(cx, cy).expect("inside");
        r.cells[i] = 7;
        r.ensure(-20.0, -3.0, 30.0, 2.0);
        let (cx, cy) = r.cell_of(0.3, 0.7);
        assert_eq!(r.get(cx, cy), 7);
        assert_eq!(r.cells.iter().filter(|&&v| v == 7).count(), 1);
        assert!(r.index(r.cell_of(-19.9, -2.9).0, r.cell_of(-19.9, -2.9).1).is_some());
    }
}
