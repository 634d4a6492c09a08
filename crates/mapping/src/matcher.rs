//! A weighted scan matcher against the points accumulated so far (WSM-style, after the paper's
//! QWSM): a small correlative search around the INS/odometry seed on a likelihood field, then
//! weighted point-to-point ICP against a hash grid of map points. A poor match says so (and the
//! caller keeps the seed) instead of returning a wrong confident pose.

use crate::pose_filter::Mat3;
use crate::raster::Raster;
use crate::scan::RangeSensor;
pub use crate::scan::WeightedPoint;
use crate::structure::keep_seed_along_weak_direction;
use pose::Pose2;
use serde::{Deserialize, Serialize};

/// Matcher parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MatcherConfig {
    /// Likelihood-field cell, metres.
    pub likelihood_cell_m: f64,
    /// Likelihood-field spread around each map point, metres.
    pub likelihood_sigma_m: f64,
    /// Correlative search half-width in x and y around the seed, metres.
    pub search_xy_m: f64,
    /// Correlative search step in x and y, metres.
    pub search_xy_step_m: f64,
    /// Correlative search half-width in heading, radians.
    pub search_yaw_rad: f64,
    /// Correlative search step in heading, radians.
    pub search_yaw_step_rad: f64,
    /// Penalty on the mean likelihood (0..1) at the edge of the search window, growing with
    /// the squared distance from the seed: the odometry prior.
    pub prior_weight: f64,
    /// ICP iterations at most.
    pub icp_iterations: u32,
    /// Cell of the map-point hash grid (also the ICP correspondence reach), metres.
    pub point_cell_m: f64,
    /// A point is an inlier if its nearest map point is closer than this, metres.
    pub inlier_m: f64,
    /// Fewer scan points than this: no match attempted.
    pub min_points: usize,
    /// Weighted inlier fraction below this: a poor match.
    pub min_inlier_fraction: f64,
    /// Degeneracy guard: where the scan's surfaces constrain one direction less than this
    /// fraction of the other (a corridor's parallel walls), the match keeps the seed's position
    /// along the weak direction. 0 disables it.
    pub degenerate_ratio: f64,
    /// Scale of the Cauchy kernel on ICP pairs, metres: a pair `d` apart keeps `c² / (c² + d²)`
    /// of its weight (misclassified points pull less). 0: no kernel.
    #[serde(default)]
    pub cauchy_m: f64,
    /// Share of the match's information matrix Σ w J Jᵀ that is believed (neighbouring points
    /// of one surface are not independent measurements).
    #[serde(default = "default_information_scale")]
    pub information_scale: f64,
}

fn default_information_scale() -> f64 {
    0.1
}

impl Default for MatcherConfig {
    fn default() -> Self {
        Self {
            likelihood_cell_m: 0.05,
            likelihood_sigma_m: 0.1,
            search_xy_m: 0.4,
            search_xy_step_m: 0.1,
            search_yaw_rad: 12f64.to_radians(),
            search_yaw_step_rad: 3f64.to_radians(),
            prior_weight: 0.05,
            icp_iterations: 15,
            point_cell_m: 0.15,
            inlier_m: 0.1,
            min_points: 15,
            min_inlier_fraction: 0.5,
            degenerate_ratio: 0.15,
            cauchy_m: 0.0,
            information_scale: default_information_scale(),
        }
    }
}

impl MatcherConfig {
    /// The settings for matches fused with the odometry ([`crate::PoseFilter`]): no yes/no
    /// degeneracy guard (the fusion weighs each direction), the sensor's robust kernel.
    pub fn fusing(sensor: RangeSensor) -> Self {
        // Measured over five seeds of the default fleet (BENCHMARKS.md, "Cooperative matching"):
        // the omnicam's points through a 2 cm Cauchy kernel and its match believed at 10× the
        // point sum (few, noisy points: the kernel takes the outliers' pull, the scale lets the
        // inliers beat the odometry prior); the laser's 181 points at 0.1×.
        match sensor {
            RangeSensor::Omnicam => Self {
                degenerate_ratio: 0.0,
                cauchy_m: 0.02,
                information_scale: 10.0,
                ..Self::default()
            },
            RangeSensor::Laser => Self {
                degenerate_ratio: 0.0,
                ..Self::default()
            },
        }
    }
}

/// The result of matching one scan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MatchOutcome {
    /// Nothing to match against yet.
    NoMap,
    /// Too few points in the scan.
    TooFewPoints(usize),
    /// A good match.
    Matched {
        /// The refined pose.
        pose: Pose2,
        /// Weighted share of points within `inlier_m` of a map point.
        inlier_fraction: f64,
        /// What the scan's surfaces say about the pose (x, y, yaw; world frame): inverse
        /// covariance of the match, near zero along directions the scan cannot observe.
        information: Mat3,
    },
    /// The best pose found does not explain the scan: keep the seed.
    Poor {
        /// The pose the search ended at (not to be used).
        pose: Pose2,
        /// Its weighted inlier fraction.
        inlier_fraction: f64,
    },
}

/// The matcher's map: a likelihood field and a hash grid of mean map points.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanMatcher {
    /// Parameters.
    pub config: MatcherConfig,
    likelihood: Raster<f32>,
    /// Per cell: sum of x, sum of y, count.
    points: Raster<[f32; 3]>,
    point_count: usize,
}

impl ScanMatcher {
    /// An empty matcher.
    pub fn new(config: MatcherConfig) -> Self {
        Self {
            config,
            likelihood: Raster::new(config.likelihood_cell_m, 0.0),
            points: Raster::new(config.point_cell_m, [0.0; 3]),
            point_count: 0,
        }
    }

    /// Map points added so far.
    pub fn len(&self) -> usize {
        self.point_count
    }

    /// True before the first scan is added.
    pub fn is_empty(&self) -> bool {
        self.point_count == 0
    }

    /// The map's points, one per occupied point cell at the mean of its points (weight 1:
    /// the map side of a match uses positions only). Bounded by the area covered, not by the
    /// scans added: what a frozen part of a map is kept as (issue 29).
    pub fn mean_points(&self) -> Vec<WeightedPoint> {
        (self.points.cells.iter())
            .filter(|c| c[2] > 0.0)
            .map(|c| WeightedPoint {
                x_m: f64::from(c[0] / c[2]),
                y_m: f64::from(c[1] / c[2]),
                weight: 1.0,
            })
            .collect()
    }

    /// `points` (world frame) one per `cell_m` cell at the mean of those in it, as
    /// [`Self::mean_points`] keeps them, without a likelihood field (what a snapshot of a map
    /// needs: drawing the field for it cost tens of MB and a core for a laser's map).
    pub fn binned_points(points: impl Iterator<Item = (f64, f64)>, cell_m: f64) -> Vec<WeightedPoint> {
        let mut cells: std::collections::HashMap<(i64, i64), (f64, f64, u32)> = std::collections::HashMap::new();
        for (x, y) in points.filter(|(x, y)| x.is_finite() && y.is_finite()) {
            let key = ((x / cell_m).floor() as i64, (y / cell_m).floor() as i64);
            let cell = cells.entry(key).or_insert((0.0, 0.0, 0));
            *cell = (cell.0 + x, cell.1 + y, cell.2 + 1);
        }
        let mut out: Vec<WeightedPoint> = (cells.into_values())
            .map(|(x, y, n)| WeightedPoint {
                x_m: x / f64::from(n),
                y_m: y / f64::from(n),
                weight: 1.0,
            })
            .collect();
        // A stable order (the map's cells are a hash's): snapshots of one state are equal.
        out.sort_by(|a, b| {
            (a.x_m, a.y_m)
                .partial_cmp(&(b.x_m, b.y_m))
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        out
    }

    /// Adds a scan's points, seen from `pose`, to the map.
    pub fn add(&mut self, pose: &Pose2, scan: &[WeightedPoint]) {
        if !pose.is_finite() {
            return;
        }
        let world: Vec<(f64, f64)> = scan
            .iter()
            .filter(|p| p.x_m.is_finite() && p.y_m.is_finite())
            .map(|p| pose.apply(p.x_m, p.y_m))
            .collect();
        let Some(bounds) = bounds(&world) else { return };
        let reach = 3.0 * self.config.likelihood_sigma_m;
        self.likelihood
            .ensure_amortised(bounds.0 - reach, bounds.1 - reach, bounds.2 + reach, bounds.3 + reach);
        self.points.ensure_amortised(bounds.0, bounds.1, bounds.2, bounds.3);
        let cells = (reach / self.likelihood.cell_m).ceil() as i64;
        let two_sigma2 = 2.0 * self.config.likelihood_sigma_m.powi(2);
        let span = (2 * cells + 1) as usize;
        let (mut along_x, mut along_y) = (vec![0.0; span], vec![0.0; span]);
        let mut row = vec![0.0f32; span];
        for &(x, y) in &world {
            let (cx, cy) = self.likelihood.cell_of(x, y);
            let (x_first, y_first) = self.likelihood.centre(cx - cells, cy - cells);
            // The Gaussian is separable: one factor per column and per row, not per cell.
            gaussian_steps(x_first - x, self.likelihood.cell_m, two_sigma2, &mut along_x);
            gaussian_steps(y_first - y, self.likelihood.cell_m, two_sigma2, &mut along_y);
            // The columns inside the raster (it was grown to hold every point's reach).
            let first_col = (cx - cells).max(0);
            let last_col = (cx + cells).min(self.likelihood.width as i64 - 1);
            if first_col > last_col {
                continue;
            }
            let skip = (first_col - (cx - cells)) as usize;
            let len = (last_col - first_col + 1) as usize;
            for (ky, dy) in (-cells..=cells).enumerate() {
                let row_y = cy + dy;
                if row_y < 0 || row_y as usize >= self.likelihood.height {
                    continue;
                }
                for (r, &ax) in row.iter_mut().zip(&along_x[skip..skip + len]) {
                    *r = (ax * along_y[ky]) as f32;
                }
                let start = row_y as usize * self.likelihood.width + first_col as usize;
                for (cell, &v) in self.likelihood.cells[start..start + len].iter_mut().zip(&row) {
                    *cell = cell.max(v);
                }
            }
            let (px, py) = self.points.cell_of(x, y);
            if let Some(i) = self.points.index(px, py) {
                let c = &mut self.points.cells[i];
                *c = [c[0] + x as f32, c[1] + y as f32, c[2] + 1.0];
            }
            self.point_count += 1;
        }
    }

    /// Matches a scan against the map, starting from `seed` (the INS/odometry prediction).
    pub fn match_scan(&self, seed: &Pose2, scan: &[WeightedPoint]) -> MatchOutcome {
        self.match_scan_with(&self.config, seed, scan)
    }

    /// The same with other search settings (window, kernel, thresholds; the map's own cell
    /// sizes and spread stay those it was built with).
    pub fn match_scan_with(&self, c: &MatcherConfig, seed: &Pose2, scan: &[WeightedPoint]) -> MatchOutcome {
        let scan: Vec<WeightedPoint> = scan
            .iter()
            .copied()
            .filter(|p| p.x_m.is_finite() && p.y_m.is_finite() && p.weight > 0.0)
            .collect();
        if self.is_empty() {
            return MatchOutcome::NoMap;
        }
        if scan.len() < c.min_points || !seed.is_finite() {
            return MatchOutcome::TooFewPoints(scan.len());
        }
        let start = self.correlative(c, seed, &scan);
        let pose = keep_seed_along_weak_direction(seed, self.icp(c, start, &scan), &scan, c.degenerate_ratio);
        let inlier_fraction = self.inlier_fraction(c, &pose, &scan);
        if inlier_fraction >= c.min_inlier_fraction {
            let information = self.information(c, &pose, &scan);
            MatchOutcome::Matched {
                pose,
                inlier_fraction,
                information,
            }
        } else {
            MatchOutcome::Poor { pose, inlier_fraction }
        }
    }

    /// The best pose of a grid around the seed, scored on the likelihood field.
    fn correlative(&self, c: &MatcherConfig, seed: &Pose2, scan: &[WeightedPoint]) -> Pose2 {
        let l = &self.likelihood;
        let n_xy = (c.search_xy_m / c.search_xy_step_m).round() as i64;
        let n_yaw = (c.search_yaw_rad / c.search_yaw_step_rad).round() as i64;
        let step_cells = c.search_xy_step_m / l.cell_m;
        let total_weight: f64 = scan.iter().map(|p| p.weight).sum::<f64>().max(1e-12);
        let mut best = (f64::NEG_INFINITY, *seed);
        let mut rotated: Vec<(f64, f64, f64)> = Vec::with_capacity(scan.len());
        let mut floored: Vec<(i64, i64, f64)> = Vec::with_capacity(scan.len());
        let mut indexed = Indexed::default();
        let mut sums = vec![0.0; (2 * n_xy + 1).max(0) as usize];
        for k in -n_yaw..=n_yaw {
            let yaw = seed.yaw_rad + k as f64 * c.search_yaw_step_rad;
            let base = Pose2::new(seed.x_m, seed.y_m, yaw);
            rotated.clear();
            // Points in (fractional) likelihood cells at the seed position.
            rotated.extend(scan.iter().map(|p| {
                let (x, y) = base.apply(p.x_m, p.y_m);
                ((x - l.origin_x_m) / l.cell_m, (y - l.origin_y_m) / l.cell_m, p.weight)
            }));
            // A step of whole cells (the default: 0.1 m on 0.05 m cells) moves every point by
            // whole cells: floor once per heading, then add integers.
            let whole_step = (step_cells.fract() == 0.0).then_some(step_cells as i64);
            floored.clear();
            floored.extend(rotated.iter().map(|&(x, y, w)| (x.floor() as i64, y.floor() as i64, w)));
            // Where every shifted point stays inside the field (the usual case), each is one
            // cell index plus the shift's: no bounds to check per point and shift.
            let linear = whole_step.and_then(|s| linear_cells(l, &floored, n_xy * s, &mut indexed));
            for iy in -n_xy..=n_xy {
                if let (Some(s), Some(())) = (whole_step, linear) {
                    row_sums(l, &indexed, iy * s * l.width as i64 - n_xy * s, s, &mut sums);
                }
                for ix in -n_xy..=n_xy {
                    let (ox, oy) = (ix as f64 * step_cells, iy as f64 * step_cells);
                    let sum: f64 = match (whole_step, linear) {
                        (Some(_), Some(())) => sums[(ix + n_xy) as usize],
                        (Some(s), None) => floored
                            .iter()
                            .map(|&(x, y, w)| w * f64::from(l.get(x + ix * s, y + iy * s)))
                            .sum(),
                        (None, _) => rotated
                            .iter()
                            .map(|&(x, y, w)| w * f64::from(l.get((x + ox).floor() as i64, (y + oy).floor() as i64)))
                            .sum(),
                    };
                    let likelihood = sum / total_weight;
                    // The seed is evidence too: where the scan cannot tell candidates apart
                    // (along a corridor's walls), stay near the INS/odometry prediction.
                    let prior = c.prior_weight
                        * ((ix * ix + iy * iy) as f64 / (n_xy * n_xy).max(1) as f64
                            + (k * k) as f64 / (n_yaw * n_yaw).max(1) as f64);
                    let score = likelihood - prior;
                    if score > best.0 {
                        best = (
                            score,
                            Pose2::new(
                                seed.x_m + ix as f64 * c.search_xy_step_m,
                                seed.y_m + iy as f64 * c.search_xy_step_m,
                                yaw,
                            ),
                        );
                    }
                }
            }
        }
        best.1
    }

    /// The mean map point nearest to a world point within the 3x3 hash cells around it.
    fn nearest(&self, x: f64, y: f64) -> Option<(f64, f64, f64)> {
        let (cx, cy) = self.points.cell_of(x, y);
        let mut best: Option<(f64, f64, f64)> = None;
        for dy in -1..=1 {
            for dx in -1..=1 {
                let [sx, sy, n] = self.points.get(cx + dx, cy + dy);
                if n > 0.0 {
                    let (px, py) = (f64::from(sx / n), f64::from(sy / n));
                    let d2 = (px - x).powi(2) + (py - y).powi(2);
                    if best.is_none_or(|b| d2 < b.2) {
                        best = Some((px, py, d2));
                    }
                }
            }
        }
        best
    }

    /// Weighted point-to-point ICP from `start`.
    fn icp(&self, c: &MatcherConfig, start: Pose2, scan: &[WeightedPoint]) -> Pose2 {
        let reach2 = c.point_cell_m.powi(2);
        let mut pose = start;
        let mut pairs = Vec::with_capacity(scan.len());
        for _ in 0..c.icp_iterations {
            let (mut sw, mut sx, mut sy, mut tx, mut ty) = (0.0, 0.0, 0.0, 0.0, 0.0);
            pairs.clear();
            for p in scan {
                let (x, y) = pose.apply(p.x_m, p.y_m);
                if let Some((qx, qy, d2)) = self.nearest(x, y)
                    && d2 <= reach2
                {
                    let w = p.weight * Self::kernel(c, d2);
                    pairs.push((x, y, qx, qy, w));
                    sw += w;
                    sx += w * x;
                    sy += w * y;
                    tx += w * qx;
                    ty += w * qy;
                }
            }
            if pairs.len() < c.min_points || sw <= 0.0 {
                break;
            }
            let (sx, sy, tx, ty) = (sx / sw, sy / sw, tx / sw, ty / sw);
            let (mut num, mut den) = (0.0, 0.0);
            for &(x, y, qx, qy, w) in &pairs {
                let (ax, ay, bx, by) = (x - sx, y - sy, qx - tx, qy - ty);
                num += w * (ax * by - ay * bx);
                den += w * (ax * bx + ay * by);
            }
            let dtheta = num.atan2(den);
            let (s, c) = dtheta.sin_cos();
            // Rotate about the source centroid, then move it onto the target centroid.
            let (px, py) = (pose.x_m - sx, pose.y_m - sy);
            let next = Pose2::new(tx + c * px - s * py, ty + s * px + c * py, pose.yaw_rad + dtheta);
            let moved = (next.x_m - pose.x_m).hypot(next.y_m - pose.y_m) + dtheta.abs();
            pose = next;
            if moved < 1e-4 {
                break;
            }
        }
        pose
    }

    /// The share of a pair's weight the robust kernel keeps at squared distance `d2`.
    fn kernel(c: &MatcherConfig, d2: f64) -> f64 {
        let c2 = c.cauchy_m.powi(2);
        if c2 > 0.0 { c2 / (c2 + d2) } else { 1.0 }
    }

    /// The match's information matrix at `pose`: Σ w J Jᵀ over the inlier points, J the
    /// derivative in (x, y, yaw) of the point's distance to the map's surface (its normal from
    /// the map points around it: averaged, so a noisy scan does not invent constraints), w the
    /// point's weight through the robust kernel; times `information_scale`.
    fn information(&self, c: &MatcherConfig, pose: &Pose2, scan: &[WeightedPoint]) -> Mat3 {
        let limit2 = c.inlier_m.powi(2);
        let mut h = [[0.0; 3]; 3];
        for p in scan {
            let (x, y) = pose.apply(p.x_m, p.y_m);
            let Some((_, _, d2)) = self.nearest(x, y).filter(|n| n.2 <= limit2) else {
                continue;
            };
            let Some((wx, wy)) = self.map_normal(x, y) else {
                continue;
            };
            // The point relative to the robot (for the yaw derivative).
            let (rx, ry) = (x - pose.x_m, y - pose.y_m);
            let j = [wx, wy, wx * -ry + wy * rx];
            let weight = p.weight * Self::kernel(c, d2) * c.information_scale;
            for (a, row) in h.iter_mut().enumerate() {
                for (b, v) in row.iter_mut().enumerate() {
                    *v += weight * j[a] * j[b];
                }
            }
        }
        h
    }

    /// The normal of the map's surface at a world point: the weakest principal direction of the
    /// mean map points within 0.3 m, if they lie along a line (none at a corner or a blob).
    fn map_normal(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let (cx, cy) = self.points.cell_of(x, y);
        let reach2 = 0.3f64.powi(2);
        let mut moments = crate::moments::Moments::default();
        for dy in -2..=2 {
            for dx in -2..=2 {
                let [px, py, count] = self.points.get(cx + dx, cy + dy);
                if count > 0.0 {
                    let (px, py) = (f64::from(px / count) - x, f64::from(py / count) - y);
                    if px * px + py * py <= reach2 {
                        moments.add(px, py);
                    }
                }
            }
        }
        let (normal, strong, weak) = moments.line()?;
        (strong > 0.0 && weak <= 0.1 * strong).then_some(normal)
    }

    fn inlier_fraction(&self, c: &MatcherConfig, pose: &Pose2, scan: &[WeightedPoint]) -> f64 {
        let limit2 = c.inlier_m.powi(2);
        let (mut inside, mut total) = (0.0, 0.0);
        for p in scan {
            let (x, y) = pose.apply(p.x_m, p.y_m);
            total += p.weight;
            if self.nearest(x, y).is_some_and(|(_, _, d2)| d2 <= limit2) {
                inside += p.weight;
            }
        }
        if total > 0.0 { inside / total } else { 0.0 }
    }
}

/// A heading's points as cell indices less the smallest (`min`): a shift by `d` cells is the
/// slice of the field from `min + d`.
#[derive(Default)]
struct Indexed {
    points: Vec<(u32, f64)>,
    min: i64,
}

/// Fills `out` if every point of `floored`, shifted by up to `reach_cells` along x and y, is
/// inside the field; `None` otherwise (the caller checks bounds per point).
fn linear_cells(l: &Raster<f32>, floored: &[(i64, i64, f64)], reach_cells: i64, out: &mut Indexed) -> Option<()> {
    let (w, h) = (l.width as i64, l.height as i64);
    let inside = floored
        .iter()
        .all(|&(x, y, _)| x - reach_cells >= 0 && y - reach_cells >= 0 && x + reach_cells < w && y + reach_cells < h);
    if !inside {
        return None;
    }
    out.min = floored.iter().map(|&(x, y, _)| y * w + x).min()?;
    out.points.clear();
    out.points
        .extend(floored.iter().map(|&(x, y, wt)| ((y * w + x - out.min) as u32, wt)));
    Some(())
}

/// The weighted likelihood sums of one row of shifts: `sums[j]` for the shift by
/// `first_shift + j·step` cells, each summed in point order (as one shift at a time would),
/// all of the row in one pass over the points (independent sums: no wait on one add chain).
fn row_sums(l: &Raster<f32>, indexed: &Indexed, first_shift: i64, step: i64, sums: &mut [f64]) {
    // Inside by `linear_cells`: every shifted point is a cell of the field.
    let cells = &l.cells[(indexed.min + first_shift) as usize..];
    let step = step as usize;
    let mut chunks = sums.chunks_exact_mut(4);
    let mut first = 0;
    for chunk in chunks.by_ref() {
        let mut acc = [0.0f64; 4];
        for &(i, w) in &indexed.points {
            let at = i as usize + first * step;
            for (j, a) in acc.iter_mut().enumerate() {
                *a += w * f64::from(cells[at + j * step]);
            }
        }
        chunk.copy_from_slice(&acc);
        first += 4;
    }
    for (j, sum) in chunks.into_remainder().iter_mut().enumerate() {
        let at = (first + j) * step;
        *sum = indexed
            .points
            .iter()
            .map(|&(i, w)| w * f64::from(cells[i as usize + at]))
            .sum();
    }
}

/// `out[k]` = exp(−(d0 + k·step)² / two_sigma2): the Gaussian at evenly spaced offsets, by
/// the recurrence g(k+1) = g(k) · r(k), r(k+1) = r(k) · q (three exps, not one per offset).
fn gaussian_steps(d0: f64, step: f64, two_sigma2: f64, out: &mut [f64]) {
    let mut g = (-(d0 * d0) / two_sigma2).exp();
    let mut r = (-(2.0 * d0 * step + step * step) / two_sigma2).exp();
    let q = (-(2.0 * step * step) / two_sigma2).exp();
    for v in out.iter_mut() {
        *v = g;
        g *= r;
        r *= q;
    }
}

fn bounds(points: &[(f64, f64)]) -> Option<(f64, f64, f64, f64)> {
    let first = points.first()?;
    Some(points.iter().fold((first.0, first.1, first.0, first.1), |b, &(x, y)| {
        (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y))
    }))
}

#[cfg(test)]
pub(crate) mod tests;
