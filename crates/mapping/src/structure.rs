//! How much a scan's surfaces say about each direction of motion: surface normals from
//! neighbouring points, the weak direction of a 2×2 constraint, and the yes/no degeneracy guard
//! of plain scan matching (keep the seed along a corridor).

use crate::moments::weak_direction;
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
