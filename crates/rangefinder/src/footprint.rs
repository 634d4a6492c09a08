//! Self-supervision (beyond the paper): the floor a camera-only robot has itself driven over was
//! free. Its recent path, kept from its odometry, is drawn into a small grid in the robot's
//! current frame (a disc of the robot's radius at every pose at least `min_age_m` of driving
//! ago, so that the robot's own body and what is just ahead of it are never taken); the frame's
//! floor pixels whose floor point falls in that grid are floor samples of its own camera.

use crate::{RangeModel, TrainingError};
use omnicam::{ImageGeometry, RGB_BYTES_PER_PIXEL};
use std::collections::VecDeque;

/// What of the path is used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootprintSettings {
    /// Only poses at least this far back along the path, metres.
    pub min_age_m: f64,
    /// Poses further back than this are forgotten, metres.
    pub max_age_m: f64,
    /// Radius of the robot's footprint, metres.
    pub radius_m: f64,
}

/// The robot's recent path (odometry poses, oldest first) and the path length at each.
#[derive(Debug, Clone)]
pub struct PathFootprint {
    settings: FootprintSettings,
    poses: VecDeque<([f64; 3], f64)>,
    path_m: f64,
    cells: Vec<bool>,
    /// The indices of the cells set, each once.
    set: Vec<u32>,
}

/// Cells of the footprint grid, metres.
const CELL_M: f64 = 0.05;

impl PathFootprint {
    /// An empty path.
    pub fn new(settings: FootprintSettings) -> Self {
        Self {
            settings,
            poses: VecDeque::new(),
            path_m: 0.0,
            cells: Vec::new(),
            set: Vec::new(),
        }
    }

    /// Adds the pose of the current frame (x m, y m, yaw rad); a non-finite pose is ignored.
    pub fn push(&mut self, pose: [f64; 3]) {
        if !pose.iter().all(|v| v.is_finite()) {
            return;
        }
        if let Some((last, _)) = self.poses.back() {
            self.path_m += (pose[0] - last[0]).hypot(pose[1] - last[1]);
        }
        self.poses.push_back((pose, self.path_m));
        while self
            .poses
            .front()
            .is_some_and(|(_, at)| self.path_m - at > self.settings.max_age_m)
        {
            self.poses.pop_front();
        }
    }

    /// Whether any pose is old enough to be used.
    pub fn has_footprint(&self) -> bool {
        self.poses
            .front()
            .is_some_and(|(_, at)| self.path_m - at >= self.settings.min_age_m)
    }

    /// Draws the grid of old-enough footprints in the frame of the latest pose, out to
    /// `half_extent_m` each way; then [`FootprintMask::contains`] answers per floor point.
    pub fn mask(&mut self, half_extent_m: f64) -> FootprintMask<'_> {
        let side = grid_side(half_extent_m);
        self.cells.clear();
        self.cells.resize(side * side, false);
        self.set.clear();
        let Some(&(now, _)) = self.poses.back() else {
            return FootprintMask {
                cells: &self.cells,
                set: &self.set,
                side,
                half_extent_m,
            };
        };
        let (sin, cos) = now[2].sin_cos();
        let r = self.settings.radius_m;
        let r_cells = (r / CELL_M).ceil() as i64;
        for (pose, at) in &self.poses {
            if self.path_m - at < self.settings.min_age_m {
                break;
            }
            // The old pose in the current robot frame.
            let (dx, dy) = (pose[0] - now[0], pose[1] - now[1]);
            let (x, y) = (cos * dx + sin * dy, -sin * dx + cos * dy);
            let (cx, cy) = (
                ((x + half_extent_m) / CELL_M).floor() as i64,
                ((y + half_extent_m) / CELL_M).floor() as i64,
            );
            for j in cy - r_cells..=cy + r_cells {
                for i in cx - r_cells..=cx + r_cells {
                    if i < 0 || j < 0 || i >= side as i64 || j >= side as i64 {
                        continue;
                    }
                    let (px, py) = (
                        (i as f64 + 0.5) * CELL_M - half_extent_m,
                        (j as f64 + 0.5) * CELL_M - half_extent_m,
                    );
                    let index = j as usize * side + i as usize;
                    if !self.cells[index] && (px - x).hypot(py - y) <= r {
                        self.cells[index] = true;
                        self.set.push(index as u32);
                    }
                }
            }
        }
        FootprintMask {
            cells: &self.cells,
            set: &self.set,
            side,
            half_extent_m,
        }
    }
}

/// Cells per side of a footprint grid reaching `half_extent_m` each way.
fn grid_side(half_extent_m: f64) -> usize {
    (2.0 * half_extent_m / CELL_M).ceil() as usize + 1
}

/// The cell of floor point (`x_m`, `y_m`) in a grid of `side` cells reaching `half_extent_m`
/// each way (`None`: outside).
fn grid_cell(x_m: f64, y_m: f64, half_extent_m: f64, side: usize) -> Option<usize> {
    let i = ((x_m + half_extent_m) / CELL_M).floor();
    let j = ((y_m + half_extent_m) / CELL_M).floor();
    if i < 0.0 || j < 0.0 || i >= side as f64 || j >= side as f64 {
        return None;
    }
    Some(j as usize * side + i as usize)
}

/// The drawn footprint grid.
#[derive(Debug, Clone, Copy)]
pub struct FootprintMask<'a> {
    cells: &'a [bool],
    set: &'a [u32],
    side: usize,
    half_extent_m: f64,
}

impl FootprintMask<'_> {
    /// Whether the floor point (`x_m` forward, `y_m` left, robot frame) lies in the footprint.
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        grid_cell(x_m, y_m, self.half_extent_m, self.side).is_some_and(|c| self.cells[c])
    }
}

/// A camera's floor pixels under a range model (a ranger has its calibration, not the mirror):
/// every `step`-th scene pixel whose radius maps to a floor distance within `max_distance_m`.
/// The pixels are kept bucketed by the footprint grid cell their floor point falls in (a grid
/// reaching `max_distance_m`, the one [`PathFootprint::mask`] draws for it), so that a frame's
/// footprint pixels are found from the footprint's cells, not by testing every floor pixel.
#[derive(Debug, Clone)]
pub struct FloorPixelTable {
    /// (byte offset, x m forward, y m left) per pixel, ordered by grid cell.
    pixels: Vec<(u32, f32, f32)>,
    /// `pixels[starts[c]..starts[c + 1]]` are those of cell `c`.
    starts: Vec<u32>,
    half_extent_m: f64,
    side: usize,
    needed_bytes: usize,
}

/// A range model's distance sampled every [`RadiusDistances::STEP_PX`] of radius.
struct RadiusDistances(Vec<f64>);

impl RadiusDistances {
    /// Quarter pixels: the models are smooth, and a pixel's floor point moves by well under a
    /// millimetre within a quarter pixel inside the 3.8 m range.
    const STEP_PX: f64 = 0.25;

    fn of(model: &RangeModel, max_radius_px: f64) -> Self {
        let n = (max_radius_px.max(0.0) / Self::STEP_PX).ceil() as usize + 2;
        Self((0..n).map(|i| model.distance_m(i as f64 * Self::STEP_PX)).collect())
    }

    /// The distance at `radius_px`, interpolated (the model itself where a sample is not
    /// finite or the radius is beyond the samples).
    fn at(&self, radius_px: f64, model: &RangeModel) -> f64 {
        let f = radius_px / Self::STEP_PX;
        let i = f.floor() as usize;
        match (self.0.get(i), self.0.get(i + 1)) {
            (Some(&a), Some(&b)) if a.is_finite() && b.is_finite() && f >= 0.0 => {
                let t = f - i as f64;
                a + (b - a) * t
            }
            _ => model.distance_m(radius_px),
        }
    }
}

/// A camera's scene pixels in polar form (every `step`-th one between the self mask and the
/// rim): geometry only, so that a new calibration re-makes a [`FloorPixelTable`] without the
/// trigonometry of every pixel (a trainer re-fits its calibration every few seconds).
#[derive(Debug, Clone)]
pub struct PolarPixels {
    /// (byte offset, radius px, cos, sin of the azimuth) per pixel.
    pixels: Vec<(u32, f32, f32, f32)>,
    needed_bytes: usize,
    rim_radius_px: f64,
}

impl PolarPixels {
    /// The scene pixels of a geometry and row stride.
    pub fn new(geometry: ImageGeometry, stride_bytes: usize, step: u32) -> Self {
        let g = geometry;
        let step = step.max(1) as usize;
        let mut pixels = Vec::new();
        for v in (0..g.height_px).step_by(step) {
            for u in (0..g.width_px).step_by(step) {
                let p = g.image_to_polar(f64::from(u) + 0.5, f64::from(v) + 0.5);
                if p.radius_px <= g.self_mask_radius_px || p.radius_px > g.rim_radius_px {
                    continue;
                }
                let (sin, cos) = p.azimuth_rad.sin_cos();
                pixels.push((
                    (v as usize * stride_bytes + u as usize * RGB_BYTES_PER_PIXEL) as u32,
                    p.radius_px as f32,
                    cos as f32,
                    sin as f32,
                ));
            }
        }
        Self {
            pixels,
            needed_bytes: g.frame_bytes(stride_bytes),
            rim_radius_px: g.rim_radius_px,
        }
    }
}

impl FloorPixelTable {
    /// The table for a geometry, row stride and range model.
    pub fn new(
        geometry: ImageGeometry,
        stride_bytes: usize,
        model: &RangeModel,
        max_distance_m: f64,
        step: u32,
    ) -> Self {
        Self::of_polar(&PolarPixels::new(geometry, stride_bytes, step), model, max_distance_m)
    }

    /// The table of a camera's polar pixels under a range model (no trigonometry: a lookup
    /// per pixel, then a counting sort by grid cell).
    pub fn of_polar(polar: &PolarPixels, model: &RangeModel, max_distance_m: f64) -> Self {
        let max_radius = model.radius_px(max_distance_m).min(polar.rim_radius_px);
        let side = grid_side(max_distance_m);
        let mut floor = Vec::with_capacity(polar.pixels.len());
        let mut cells = Vec::with_capacity(polar.pixels.len());
        let mut starts = vec![0u32; side * side + 2];
        // The model at every quarter pixel of radius, interpolated per pixel: a lookup table's
        // ends extrapolate with eq. 6 (a tangent each), which per pixel was a fifth of a
        // ranger's CPU at 10 frames/s (each trainer calibration re-makes the table).
        let distances = RadiusDistances::of(model, max_radius);
        for &(offset, radius_px, cos, sin) in &polar.pixels {
            let radius_px = f64::from(radius_px);
            if radius_px > max_radius {
                continue;
            }
            let d = distances.at(radius_px, model);
            if !(d.is_finite() && d > 0.0 && d <= max_distance_m) {
                continue;
            }
            let (x, y) = ((d * f64::from(cos)) as f32, (d * f64::from(sin)) as f32);
            let cell = grid_cell(f64::from(x), f64::from(y), max_distance_m, side).unwrap_or(side * side);
            floor.push((offset, x, y));
            cells.push(cell as u32);
            starts[cell + 1] += 1;
        }
        for c in 1..starts.len() {
            starts[c] += starts[c - 1];
        }
        // Counting sort: each pixel to the next free place of its cell (the order within a
        // cell is the scan order, as a stable sort left it).
        let mut next: Vec<u32> = starts[..starts.len() - 1].to_vec();
        let mut pixels = vec![(0u32, 0f32, 0f32); floor.len()];
        for (p, &c) in floor.into_iter().zip(&cells) {
            let at = &mut next[c as usize];
            pixels[*at as usize] = p;
            *at += 1;
        }
        Self {
            pixels,
            starts,
            half_extent_m: max_distance_m,
            side,
            needed_bytes: polar.needed_bytes,
        }
    }

    /// Every pixel: (byte offset, floor point x m forward, y m left).
    pub fn pixels(&self) -> impl Iterator<Item = (u32, f32, f32)> + '_ {
        self.pixels.iter().copied()
    }

    /// Bytes a frame needs for every pixel of the table.
    pub fn needed_bytes(&self) -> usize {
        self.needed_bytes
    }

    /// Appends the colours of the pixels whose floor point `mask` contains and `keep` accepts.
    pub fn collect(
        &self,
        frame: &[u8],
        mask: &FootprintMask<'_>,
        keep: impl Fn([u8; 3]) -> bool,
        out: &mut Vec<[u8; 3]>,
    ) -> Result<usize, TrainingError> {
        if frame.len() < self.needed_bytes {
            return Err(TrainingError::FrameSize {
                actual: frame.len(),
                needed: self.needed_bytes,
            });
        }
        let before = out.len();
        let mut take = |&(offset, _, _): &(u32, f32, f32)| {
            let o = offset as usize;
            let rgb = [frame[o], frame[o + 1], frame[o + 2]];
            if keep(rgb) {
                out.push(rgb);
            }
        };
        if (mask.side, mask.half_extent_m) == (self.side, self.half_extent_m) {
            // The footprint's cells, each with its pixels.
            for &c in mask.set {
                let c = c as usize;
                self.pixels[self.starts[c] as usize..self.starts[c + 1] as usize]
                    .iter()
                    .for_each(&mut take);
            }
        } else {
            (self.pixels.iter())
                .filter(|&&(_, x, y)| mask.contains(f64::from(x), f64::from(y)))
                .for_each(take);
        }
        Ok(out.len() - before)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_distances_agree_with_the_model_within_a_millimetre_inside_the_range() {
        let model = RangeModel::Equiangular {
            viewpoint_height_m: 0.6,
            alpha_px_per_rad: 250.0,
        };
        let max_radius = model.radius_px(3.8);
        let sampled = RadiusDistances::of(&model, max_radius);
        let mut r = 0.0;
        while r <= max_radius {
            let (got, want) = (sampled.at(r, &model), model.distance_m(r));
            assert!((got - want).abs() < 1e-3, "at {r} px: {got} against {want}");
            r += 0.37;
        }
        // Beyond the samples: the model itself.
        assert_eq!(
            sampled.at(max_radius + 10.0, &model),
            model.distance_m(max_radius + 10.0)
        );
    }

    #[test]
    fn the_footprint_lies_behind_a_robot_driving_forward_and_not_under_it() {
        let mut path = PathFootprint::new(FootprintSettings {
            min_age_m: 0.5,
            max_age_m: 3.0,
            radius_m: 0.25,
        });
        // Driving along +y (yaw 90°) in 10 cm steps to (0, 2).
        for k in 0..=20 {
            path.push([0.0, f64::from(k) * 0.1, std::f64::consts::FRAC_PI_2]);
        }
        assert!(path.has_footprint());
        let mask = path.mask(4.0);
        // Behind the robot (negative x in its frame), from 0.5 m on; never ahead or under it.
        assert!(mask.contains(-1.0, 0.0));
        assert!(mask.contains(-0.6, 0.1));
        assert!(!mask.contains(0.0, 0.0), "under the robot: too recent");
        assert!(!mask.contains(0.5, 0.0), "ahead");
        assert!(!mask.contains(-1.0, 0.5), "beside the path");
        assert!(!mask.contains(-3.5, 0.0), "older than max_age_m");
    }
}
