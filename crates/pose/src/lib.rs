//! The one 2-D rigid pose of omnirange: a robot's position in metres and heading in radians
//! (counter-clockwise from world +x), used by the simulator (true and odometry poses) and the
//! mapping (estimates, scan matching) alike, and its algebra.

use serde::{Deserialize, Serialize};

/// Position in metres and heading in radians (counter-clockwise from world x).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    /// x, metres.
    pub x_m: f64,
    /// y, metres.
    pub y_m: f64,
    /// Heading, radians, counter-clockwise from the world x axis.
    pub yaw_rad: f64,
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(angle_rad: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let a = angle_rad.rem_euclid(tau);
    if a > std::f64::consts::PI { a - tau } else { a }
}

impl Pose2 {
    /// A pose.
    pub const fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Self { x_m, y_m, yaw_rad }
    }

    /// A robot-frame point in the world frame.
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = self.yaw_rad.sin_cos();
        (self.x_m + c * x - s * y, self.y_m + s * x + c * y)
    }

    /// `self ∘ other`: `other` expressed in `self`'s frame, composed.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (x, y) = self.apply(other.x_m, other.y_m);
        Pose2::new(x, y, wrap_angle(self.yaw_rad + other.yaw_rad))
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.yaw_rad.sin_cos();
        Pose2::new(
            -(c * self.x_m + s * self.y_m),
            s * self.x_m - c * self.y_m,
            wrap_angle(-self.yaw_rad),
        )
    }

    /// The motion from `self` to `other` in `self`'s frame (`self⁻¹ ∘ other`).
    pub fn between(&self, other: &Pose2) -> Pose2 {
        self.inverse().compose(other)
    }

    /// True if every field is finite.
    pub fn is_finite(&self) -> bool {
        self.x_m.is_finite() && self.y_m.is_finite() && self.yaw_rad.is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_inverse_between() {
        let a = Pose2::new(1.0, 2.0, 0.5);
        let b = Pose2::new(-0.3, 0.7, -1.2);
        let ab = a.compose(&b);
        let back = a.between(&ab);
        assert!(
            (back.x_m - b.x_m).abs() < 1e-12
                && (back.y_m - b.y_m).abs() < 1e-12
                && (back.yaw_rad - b.yaw_rad).abs() < 1e-12
        );
        let id = a.compose(&a.inverse());
        assert!(id.x_m.abs() < 1e-12 && id.y_m.abs() < 1e-12 && id.yaw_rad.abs() < 1e-12);
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
        assert!((wrap_angle(-std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    }
}
