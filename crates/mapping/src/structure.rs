//! How much a scan's surfaces say about each direction of motion: surface normals from
//! neighbouring points, the weak direction of a 2×2 constraint, and the yes/no degeneracy guard
//! of plain scan matching (keep the seed along a corridor).

use crate::scan::WeightedPoint;
use pose::Pose2;

/// The unit normal of the surface through two neighbouring scan points (closer than 0.3 m).
fn surface_normal(a: &WeightedPoint, b: &WeightedPoint) -> Option<(f64, f64)> {
    let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
    let len = dx.hypot(dy);
    (1e-6..0.3).contains(&len).then(|| (-dy / len, dx / len))
}

/// How well a scan's surfaces pin down each translation direction (robot frame): the weighted
/// sum of n nᵀ over surface normals estimated from neighbouring points (consecutive points
/// closer than 0.3 m). Returns the weak direction and the ratio of the weak to the strong
/// eigenvalue (1 for a corner, 0 for one straight wall or two parallel ones).
pub fn translation_constraint(scan: &[WeightedPoint]) -> Option<((f64, f64), f64)> {
    let (mut a, mut b, mut c) = (0.0, 0.0, 0.0); // [[a, b], [b, c]]
    for w in scan.windows(3) {
        let Some((nx, ny)) = surface_normal(&w[0], &w[2]) else {
            continue;
        };
        let weight = w[1].weight;
        a += weight * nx * nx;
        b += weight * nx * ny;
        c += weight * ny * ny;
    }
    if a + c <= 0.0 {
        return None;
    }
    let (direction, strong, weak) = weak_direction(a, b, c);
    Some((direction, (weak / strong.max(1e-12)).max(0.0)))
}

/// The spread of points in the plane: add them, then ask for the line they draw.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Moments {
    n: f64,
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    syy: f64,
}

impl Moments {
    /// Adds a point.
    pub(crate) fn add(&mut self, x: f64, y: f64) {
        self.n += 1.0;
        (self.sx, self.sy) = (self.sx + x, self.sy + y);
        (self.sxx, self.sxy, self.syy) = (self.sxx + x * x, self.sxy + x * y, self.syy + y * y);
    }

    /// Of at least three points: the unit normal of the line they draw (the weakest principal
    /// direction), the variance along it and across it.
    pub(crate) fn line(&self) -> Option<((f64, f64), f64, f64)> {
        if self.n < 3.0 {
            return None;
        }
        let n = self.n;
        let (mx, my) = (self.sx / n, self.sy / n);
        Some(weak_direction(
            self.sxx / n - mx * mx,
            self.sxy / n - mx * my,
            self.syy / n - my * my,
        ))
    }
}

/// Of the symmetric 2×2 matrix [[a, b], [b, c]]: the unit eigenvector of the smaller
/// eigenvalue, the larger eigenvalue and the smaller.
pub(crate) fn weak_direction(a: f64, b: f64, c: f64) -> ((f64, f64), f64, f64) {
    let mean = (a + c) / 2.0;
    let spread = (((a - c) / 2.0).powi(2) + b * b).sqrt();
    let (strong, weak) = (mean + spread, mean - spread);
    let (vx, vy) = if b.abs() > 1e-12 {
        (weak - c, b)
    } else if a <= c {
        (1.0, 0.0)
    } else {
        (0.0, 1.0)
    };
    let norm = vx.hypot(vy).max(1e-12);
    ((vx / norm, vy / norm), strong, weak)
}

/// The matched pose, but with the seed's position along the scan's weak direction when the scan
/// is degenerate (ratio below `min_ratio`): the matcher cannot observe motion along a corridor.
pub(crate) fn keep_seed_along_weak_direction(
    seed: &Pose2,
    matched: Pose2,
    scan: &[WeightedPoint],
    min_ratio: f64,
) -> Pose2 {
    let Some(((ux, uy), ratio)) = translation_constraint(scan) else {
        return matched;
    };
    if ratio >= min_ratio {
        return matched;
    }
    // The weak direction in the world frame (the scan is in the robot frame at `matched`).
    let (s, c) = matched.yaw_rad.sin_cos();
    let (ex, ey) = (c * ux - s * uy, s * ux + c * uy);
    let along = (seed.x_m - matched.x_m) * ex + (seed.y_m - matched.y_m) * ey;
    Pose2::new(matched.x_m + along * ex, matched.y_m + along * ey, matched.yaw_rad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matcher::tests::wall;

    #[test]
    fn a_corridor_is_degenerate_along_its_walls_and_a_corner_is_not() {
        let corridor: Vec<WeightedPoint> = wall(0.8, 60, 0.1, 1.0).chain(wall(-0.8, 60, 0.1, 1.0)).collect();
        let ((ux, uy), ratio) = translation_constraint(&corridor).expect("constraint");
        assert!(ratio < 0.01, "{ratio}");
        assert!(ux.abs() > 0.99 && uy.abs() < 0.1, "weak direction ({ux}, {uy})");
        let mut corner: Vec<WeightedPoint> = wall(0.8, 60, 0.1, 1.0).collect();
        corner.extend((0..40).map(|i| WeightedPoint {
            x_m: 2.0,
            y_m: 0.8 - 0.1 * f64::from(i),
            weight: 1.0,
        }));
        assert!(translation_constraint(&corner).expect("constraint").1 > 0.3);
        // A match in a corridor keeps the seed's position along it, whatever the search found.
        let seed = Pose2::new(1.0, 2.0, 0.5);
        let matched = Pose2::new(1.3, 2.05, 0.5);
        let kept = keep_seed_along_weak_direction(&seed, matched, &corridor, 0.15);
        let (c, s) = (0.5f64.cos(), 0.5f64.sin());
        let along = |p: &Pose2| p.x_m * c + p.y_m * s;
        let across = |p: &Pose2| -p.x_m * s + p.y_m * c;
        assert!((along(&kept) - along(&seed)).abs() < 1e-9);
        assert!((across(&kept) - across(&matched)).abs() < 1e-9);
    }
}
