//! A weighted scan matcher against the points accumulated so far (WSM-style, after the paper's
//! QWSM): a small correlative search around the INS/odometry seed on a likelihood field, then
//! weighted point-to-point ICP against a hash grid of map points. A poor match says so (and the
//! caller keeps the seed) instead of returning a wrong confident pose.

use crate::pose_filter::Mat3;
use crate::raster::Raster;
use crate::scan::RangeSensor;
use crate::structure::{keep_seed_along_weak_direction, weak_direction};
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

/// A scan point in the robot frame with its weight (1 / variance of its range).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WeightedPoint {
    /// Forward, metres.
    pub x_m: f64,
    /// Left, metres.
    pub y_m: f64,
    /// Weight, > 0.
    pub weight: f64,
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
#[derive(Debug, Clone)]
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
        for &(x, y) in &world {
            let (cx, cy) = self.likelihood.cell_of(x, y);
            // The Gaussian is separable: one exp per column and per row, not per cell.
            for (k, d) in (-cells..=cells).enumerate() {
                let (px, py) = self.likelihood.centre(cx + d, cy + d);
                along_x[k] = (-(px - x).powi(2) / two_sigma2).exp();
                along_y[k] = (-(py - y).powi(2) / two_sigma2).exp();
            }
            for (ky, dy) in (-cells..=cells).enumerate() {
                let row_y = cy + dy;
                if row_y < 0 || row_y as usize >= self.likelihood.height {
                    continue;
                }
                for (kx, dx) in (-cells..=cells).enumerate() {
                    if let Some(i) = self.likelihood.index(cx + dx, row_y) {
                        let v = (along_x[kx] * along_y[ky]) as f32;
                        self.likelihood.cells[i] = self.likelihood.cells[i].max(v);
                    }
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
            for iy in -n_xy..=n_xy {
                for ix in -n_xy..=n_xy {
                    let (ox, oy) = (ix as f64 * step_cells, iy as f64 * step_cells);
                    let sum: f64 = match whole_step {
                        Some(s) => floored
                            .iter()
                            .map(|&(x, y, w)| w * f64::from(l.get(x + ix * s, y + iy * s)))
                            .sum(),
                        None => rotated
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
        let (mut n, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for dy in -2..=2 {
            for dx in -2..=2 {
                let [px, py, count] = self.points.get(cx + dx, cy + dy);
                if count > 0.0 {
                    let (px, py) = (f64::from(px / count) - x, f64::from(py / count) - y);
                    if px * px + py * py <= reach2 {
                        n += 1.0;
                        (sx, sy) = (sx + px, sy + py);
                        (sxx, sxy, syy) = (sxx + px * px, sxy + px * py, syy + py * py);
                    }
                }
            }
        }
        if n < 3.0 {
            return None;
        }
        let (mx, my) = (sx / n, sy / n);
        let (a, b, c) = (sxx / n - mx * mx, sxy / n - mx * my, syy / n - my * my);
        let (normal, strong, weak) = weak_direction(a, b, c);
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

fn bounds(points: &[(f64, f64)]) -> Option<(f64, f64, f64, f64)> {
    let first = points.first()?;
    Some(points.iter().fold((first.0, first.1, first.0, first.1), |b, &(x, y)| {
        (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y))
    }))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Points on the walls of an L-shaped room seen from `pose`, every 2 cm.
    pub(crate) fn room_scan(pose: &Pose2) -> Vec<WeightedPoint> {
        let walls: [((f64, f64), (f64, f64)); 6] = [
            ((-2.0, -1.5), (3.0, -1.5)),
            ((3.0, -1.5), (3.0, 2.0)),
            ((3.0, 2.0), (0.5, 2.0)),
            ((0.5, 2.0), (0.5, 1.0)),
            ((0.5, 1.0), (-2.0, 1.0)),
            ((-2.0, 1.0), (-2.0, -1.5)),
        ];
        let inv = pose.inverse();
        let mut out = Vec::new();
        for ((x0, y0), (x1, y1)) in walls {
            let n = ((x1 - x0).hypot(y1 - y0) / 0.02) as usize;
            for i in 0..n {
                let t = i as f64 / n as f64;
                let (x, y) = inv.apply(x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
                out.push(WeightedPoint {
                    x_m: x,
                    y_m: y,
                    weight: 1.0,
                });
            }
        }
        out
    }

    #[test]
    fn recovers_a_known_offset_and_refuses_a_hopeless_seed() {
        let mut matcher = ScanMatcher::new(MatcherConfig::default());
        let first = Pose2::new(0.0, 0.0, 0.0);
        matcher.add(&first, &room_scan(&first));
        let truth = Pose2::new(0.3, -0.2, 10f64.to_radians());
        let scan = room_scan(&truth);
        match matcher.match_scan(&first, &scan) {
            MatchOutcome::Matched {
                pose,
                inlier_fraction,
                information,
            } => {
                // Corners pin every direction.
                assert!(
                    information[0][0] > 10.0 && information[1][1] > 10.0 && information[2][2] > 10.0,
                    "{information:?}"
                );
                assert!(
                    (pose.x_m - truth.x_m).abs() < 0.02 && (pose.y_m - truth.y_m).abs() < 0.02,
                    "{pose:?}"
                );
                assert!((pose.yaw_rad - truth.yaw_rad).abs() < 0.5f64.to_radians(), "{pose:?}");
                assert!(inlier_fraction > 0.9);
            }
            other => panic!("expected a match, got {other:?}"),
        }
        let hopeless = Pose2::new(2.0, 1.5, 1.2);
        assert!(matches!(
            matcher.match_scan(&hopeless, &scan),
            MatchOutcome::Poor { .. }
        ));
        assert!(matches!(
            matcher.match_scan(&first, &scan[..5]),
            MatchOutcome::TooFewPoints(5)
        ));
        assert!(matches!(
            ScanMatcher::new(MatcherConfig::default()).match_scan(&first, &scan),
            MatchOutcome::NoMap
        ));
    }

    /// A wall at `y_m` from x = -3 m, `n` points `step_m` apart, each of `weight`.
    pub(crate) fn wall(y_m: f64, n: u32, step_m: f64, weight: f64) -> impl Iterator<Item = WeightedPoint> {
        (0..n).map(move |i| WeightedPoint {
            x_m: -3.0 + step_m * f64::from(i),
            y_m,
            weight,
        })
    }

    #[test]
    fn a_corridor_match_carries_information_across_the_walls_and_almost_none_along_them() {
        let corridor: Vec<WeightedPoint> = wall(0.8, 120, 0.05, 400.0)
            .chain(wall(-0.8, 120, 0.05, 400.0))
            .collect();
        let mut matcher = ScanMatcher::new(MatcherConfig::fusing(RangeSensor::Omnicam));
        let pose = Pose2::new(0.0, 0.0, 0.0);
        matcher.add(&pose, &corridor);
        let MatchOutcome::Matched { information, .. } = matcher.match_scan(&pose, &corridor) else {
            panic!("expected a match");
        };
        assert!(information[1][1] > 1e5, "across: {information:?}");
        assert!(information[0][0] < 1e-3 * information[1][1], "along: {information:?}");
        assert!(information[2][2] > 1e4, "heading: {information:?}");
    }
}
