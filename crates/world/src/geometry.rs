//! 2-D geometry: points, segments, polygons.

use pose::Pose2;
use serde::{Deserialize, Serialize};
use std::ops::Sub as _;

/// A 2-D point or vector in metres (world frame unless named otherwise).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vec2 {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
}

impl Vec2 {
    /// A point.
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    /// Scaled by `k`.
    pub fn scale(self, k: f64) -> Self {
        Self::new(self.x * k, self.y * k)
    }
    /// Dot product.
    pub fn dot(self, other: Self) -> f64 {
        self.x * other.x + self.y * other.y
    }
    /// z of the cross product.
    pub fn cross(self, other: Self) -> f64 {
        self.x * other.y - self.y * other.x
    }
    /// Length.
    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }
    /// Unit vector at an angle.
    pub fn from_angle(angle_rad: f64) -> Self {
        let (s, c) = angle_rad.sin_cos();
        Self::new(c, s)
    }
}

impl std::ops::Add for Vec2 {
    type Output = Self;
    fn add(self, other: Self) -> Self {
        Self::new(self.x + other.x, self.y + other.y)
    }
}

impl std::ops::Sub for Vec2 {
    type Output = Self;
    fn sub(self, other: Self) -> Self {
        Self::new(self.x - other.x, self.y - other.y)
    }
}

impl From<[f64; 2]> for Vec2 {
    fn from([x, y]: [f64; 2]) -> Self {
        Self::new(x, y)
    }
}

impl Vec2 {
    /// The position of a pose.
    pub fn of_pose(pose: &Pose2) -> Self {
        Self::new(pose.x_m, pose.y_m)
    }

    /// A robot-frame point of `pose` expressed in the world frame.
    pub fn in_world(pose: &Pose2, robot_point: Vec2) -> Self {
        let (x, y) = pose.apply(robot_point.x, robot_point.y);
        Self::new(x, y)
    }
}

/// Distance along the ray `origin + t*dir` (t >= 0, `dir` unit) at which it crosses segment
/// `a`-`b`, and the crossing's position along the segment (0..1).
pub fn ray_segment(origin: Vec2, dir: Vec2, a: Vec2, b: Vec2) -> Option<(f64, f64)> {
    let edge = b.sub(a);
    let denom = dir.cross(edge);
    if denom.abs() < 1e-12 {
        return None;
    }
    let rel = a.sub(origin);
    let t = rel.cross(edge) / denom;
    let u = rel.cross(dir) / denom;
    (t >= 0.0 && (0.0..=1.0).contains(&u)).then_some((t, u))
}

/// Whether two closed segments intersect (touching counts).
pub fn segments_intersect(p1: Vec2, p2: Vec2, q1: Vec2, q2: Vec2) -> bool {
    let d1 = q2.sub(q1).cross(p1.sub(q1));
    let d2 = q2.sub(q1).cross(p2.sub(q1));
    let d3 = p2.sub(p1).cross(q1.sub(p1));
    let d4 = p2.sub(p1).cross(q2.sub(p1));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0)) {
        return true;
    }
    let on = |p: Vec2, a: Vec2, b: Vec2, d: f64| {
        d.abs() < 1e-12 && p.x >= a.x.min(b.x) && p.x <= a.x.max(b.x) && p.y >= a.y.min(b.y) && p.y <= a.y.max(b.y)
    };
    on(p1, q1, q2, d1) || on(p2, q1, q2, d2) || on(q1, p1, p2, d3) || on(q2, p1, p2, d4)
}

/// Signed area (positive for counter-clockwise vertex order).
pub fn signed_area(polygon: &[Vec2]) -> f64 {
    let n = polygon.len();
    (0..n).map(|i| polygon[i].cross(polygon[(i + 1) % n])).sum::<f64>() / 2.0
}

/// The first pair of non-adjacent edges `(i, j)` of a closed polygon that intersect, if any.
pub fn first_self_intersection(polygon: &[Vec2]) -> Option<(usize, usize)> {
    let n = polygon.len();
    for i in 0..n {
        for j in i + 1..n {
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            if adjacent {
                continue;
            }
            let (a1, a2) = (polygon[i], polygon[(i + 1) % n]);
            let (b1, b2) = (polygon[j], polygon[(j + 1) % n]);
            if segments_intersect(a1, a2, b1, b2) {
                return Some((i, j));
            }
        }
    }
    None
}

/// Even-odd point-in-polygon test.
pub fn point_in_polygon(p: Vec2, polygon: &[Vec2]) -> bool {
    let n = polygon.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_hits_segment_at_expected_distance() {
        let hit = ray_segment(
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(2.0, -1.0),
            Vec2::new(2.0, 1.0),
        );
        let (t, u) = hit.expect("hit");
        assert!((t - 2.0).abs() < 1e-12 && (u - 0.5).abs() < 1e-12);
        assert!(
            ray_segment(
                Vec2::new(3.0, 0.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(2.0, -1.0),
                Vec2::new(2.0, 1.0)
            )
            .is_none()
        );
    }

    #[test]
    fn bowtie_is_self_intersecting_and_square_is_not() {
        let square = [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(0.0, 1.0),
        ];
        assert!(first_self_intersection(&square).is_none());
        assert!((signed_area(&square) - 1.0).abs() < 1e-12);
        let bowtie = [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(0.0, 1.0),
        ];
        assert_eq!(first_self_intersection(&bowtie), Some((0, 2)));
        assert!(point_in_polygon(Vec2::new(0.5, 0.5), &square));
        assert!(!point_in_polygon(Vec2::new(1.5, 0.5), &square));
    }
}
