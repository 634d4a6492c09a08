//! Mirror projection models: the radius in the image of a ray's nadir angle, and its inverse.

use serde::{Deserialize, Serialize};

/// A radially symmetric central projection: image radius (pixels from the image centre) as a
/// function of the ray's angle from the nadir, and back.
pub trait MirrorModel {
    /// Image radius in pixels of a ray at `beta_rad` from the nadir, or `None` where the model
    /// does not image that ray.
    fn radius_px(&self, beta_rad: f64) -> Option<f64>;
    /// Nadir angle of the ray imaged at `radius_px`, or `None` outside the model's domain.
    fn beta_rad(&self, radius_px: f64) -> Option<f64>;
}

/// The unified (sphere) model of central catadioptric cameras: `r = gamma * sin(beta) / (xi + cos(beta))`.
///
/// `xi = 1` is Nayar's paraboloid (`r = gamma * tan(beta / 2)`); `0 < xi < 1` is a hyperbolic
/// mirror (`xi = 2e / (1 + e^2)` for eccentricity `e`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnifiedModel {
    /// Mirror parameter, `0 < xi <= 1`.
    pub xi: f64,
    /// Generalised focal length in pixels, `> 0`.
    pub gamma_px: f64,
}

impl MirrorModel for UnifiedModel {
    fn radius_px(&self, beta_rad: f64) -> Option<f64> {
        let denominator = self.xi + beta_rad.cos();
        if !(0.0..=std::f64::consts::PI).contains(&beta_rad) || denominator <= 1e-9 {
            return None;
        }
        Some(self.gamma_px * beta_rad.sin() / denominator)
    }

    fn beta_rad(&self, radius_px: f64) -> Option<f64> {
        if radius_px.is_nan() || radius_px < 0.0 {
            return None;
        }
        let m = radius_px / self.gamma_px;
        let m2 = m * m;
        let lambda = (self.xi + (1.0 + (1.0 - self.xi * self.xi) * m2).sqrt()) / (1.0 + m2);
        // Point on the unit sphere: (lambda*m, lambda - xi) in the (radial, down) plane.
        Some((lambda * m).atan2(lambda - self.xi))
    }
}

/// The paper's equiangular model (eq. 6, 8): `radius = alpha * beta`, so a floor point is at
/// `d = h * tan(radius / alpha)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EquiangularModel {
    /// Pixels per radian of nadir angle, `> 0`.
    pub alpha_px_per_rad: f64,
}

impl MirrorModel for EquiangularModel {
    fn radius_px(&self, beta_rad: f64) -> Option<f64> {
        (0.0..=std::f64::consts::PI)
            .contains(&beta_rad)
            .then_some(self.alpha_px_per_rad * beta_rad)
    }

    fn beta_rad(&self, radius_px: f64) -> Option<f64> {
        let beta = radius_px / self.alpha_px_per_rad;
        (0.0..=std::f64::consts::PI).contains(&beta).then_some(beta)
    }
}

/// A camera model chosen at run time (scenario files, calibration messages).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum CameraModel {
    /// The unified sphere model.
    Unified(UnifiedModel),
    /// The equiangular model of the paper.
    Equiangular(EquiangularModel),
}

impl MirrorModel for CameraModel {
    fn radius_px(&self, beta_rad: f64) -> Option<f64> {
        match self {
            CameraModel::Unified(m) => m.radius_px(beta_rad),
            CameraModel::Equiangular(m) => m.radius_px(beta_rad),
        }
    }

    fn beta_rad(&self, radius_px: f64) -> Option<f64> {
        match self {
            CameraModel::Unified(m) => m.beta_rad(radius_px),
            CameraModel::Equiangular(m) => m.beta_rad(radius_px),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip(model: &dyn MirrorModel, max_beta_rad: f64) {
        for i in 0..=200 {
            let beta = max_beta_rad * f64::from(i) / 200.0;
            let r = model.radius_px(beta).expect("beta in domain");
            let back = model.beta_rad(r).expect("radius in domain");
            assert!((back - beta).abs() < 1e-9, "beta {beta} -> r {r} -> {back}");
        }
    }

    #[test]
    fn unified_hyperbolic_round_trip() {
        round_trip(
            &UnifiedModel {
                xi: 0.9,
                gamma_px: 333.0,
            },
            1.9,
        );
    }

    #[test]
    fn unified_paraboloid_round_trip() {
        round_trip(
            &UnifiedModel {
                xi: 1.0,
                gamma_px: 360.0,
            },
            2.5,
        );
    }

    #[test]
    fn equiangular_round_trip() {
        round_trip(
            &EquiangularModel {
                alpha_px_per_rad: 250.0,
            },
            1.8,
        );
    }

    #[test]
    fn unified_with_xi_one_is_the_paraboloid() {
        let model = UnifiedModel {
            xi: 1.0,
            gamma_px: 360.0,
        };
        for i in 0..=100 {
            let beta = 2.5 * f64::from(i) / 100.0;
            let expected = 360.0 * (beta / 2.0).tan();
            let r = model.radius_px(beta).expect("in domain");
            assert!((r - expected).abs() < 1e-9 * expected.max(1.0), "{r} vs {expected}");
        }
    }

    #[test]
    fn unified_rejects_rays_behind_the_mirror() {
        let model = UnifiedModel {
            xi: 0.5,
            gamma_px: 300.0,
        };
        // xi + cos(beta) <= 0 once beta >= acos(-0.5) = 120 degrees.
        assert!(model.radius_px(121f64.to_radians()).is_none());
        assert!(model.radius_px(-0.1).is_none());
        assert!(model.beta_rad(-1.0).is_none());
        assert!(model.beta_rad(f64::NAN).is_none());
    }
}
