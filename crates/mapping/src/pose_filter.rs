//! One robot's pose estimate with its covariance: predicted through the odometry increment with
//! the odometry's noise model, corrected by a scan match weighted by the information the scan
//! carries (an extended Kalman filter step on SE(2)). Where a scan cannot observe a direction —
//! along a corridor, in an open hall with one pillar in view — its information there is near
//! zero and the prediction wins; where it can, the match wins. No yes/no guard.

use pose::{Pose2, wrap_angle};
use serde::{Deserialize, Serialize};

/// A 3×3 matrix over (x m, y m, yaw rad), row major.
pub type Mat3 = [[f64; 3]; 3];

/// The odometry's error growth, as a scenario's `[robots.odometry]` states it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OdometryNoise {
    /// Position error growth, metres per sqrt(metre driven).
    pub translation_sigma_m_per_sqrt_m: f64,
    /// Heading error growth while driving, radians per sqrt(metre driven).
    pub heading_sigma_rad_per_sqrt_m: f64,
    /// Heading error growth while turning, radians per sqrt(radian turned).
    pub rotation_sigma_rad_per_sqrt_rad: f64,
}

impl Default for OdometryNoise {
    fn default() -> Self {
        Self {
            translation_sigma_m_per_sqrt_m: 0.02,
            heading_sigma_rad_per_sqrt_m: 0.01,
            rotation_sigma_rad_per_sqrt_rad: 0.02,
        }
    }
}

impl OdometryNoise {
    /// The model from its three growth rates (a scenario's `[robots.odometry]` fields).
    pub fn from_sigmas(
        translation_m_per_sqrt_m: f64,
        heading_rad_per_sqrt_m: f64,
        rotation_rad_per_sqrt_rad: f64,
    ) -> Self {
        Self {
            translation_sigma_m_per_sqrt_m: translation_m_per_sqrt_m,
            heading_sigma_rad_per_sqrt_m: heading_rad_per_sqrt_m,
            rotation_sigma_rad_per_sqrt_rad: rotation_rad_per_sqrt_rad,
        }
    }

    /// Covariance of one odometry increment, in the frame of the pose it starts from. A floor
    /// of (1 mm, 0.05°) keeps it invertible when the robot stands still.
    pub fn increment_covariance(&self, increment: &Pose2) -> Mat3 {
        let d = increment.x_m.hypot(increment.y_m);
        let turned = increment.yaw_rad.abs();
        let var_t = self.translation_sigma_m_per_sqrt_m.powi(2) * d + 1e-6;
        let var_yaw = self.heading_sigma_rad_per_sqrt_m.powi(2) * d
            + self.rotation_sigma_rad_per_sqrt_rad.powi(2) * turned
            + 1e-3f64.to_radians().powi(2);
        diag(var_t, var_t, var_yaw)
    }
}

/// A pose and its covariance, optionally with the odometry's heading bias as a fourth state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseFilter {
    /// The estimate.
    pub pose: Pose2,
    /// Its covariance (x, y, yaw).
    pub covariance: Mat3,
    /// The heading bias estimated beside the pose, if it is ([`PoseFilter::estimating_heading_bias`]).
    heading_bias: Option<HeadingBias>,
}

/// The odometry's heading bias as a filter state: radians of heading the odometry misses per
/// metre driven (a gyro's or a wheel base's constant error, which bends a map in open spaces
/// where matches observe the heading only now and then; issue 32).
#[derive(Debug, Clone, Copy, PartialEq)]
struct HeadingBias {
    /// The estimate, rad/m (added to each increment's heading change per metre driven).
    rad_per_m: f64,
    /// Its covariance with (x, y, yaw).
    cross: [f64; 3],
    /// Its variance, (rad/m)².
    variance: f64,
}

/// The prior standard deviation of an unknown heading bias, rad/m (a cheap gyro's or a wheel
/// base's few tenths of a degree per metre; the shipped scenarios simulate 0.002).
pub const HEADING_BIAS_PRIOR_RAD_PER_M: f64 = 0.005;

/// How fast the heading bias may wander, rad/m per √m driven.
pub const HEADING_BIAS_WALK_RAD_PER_M_PER_SQRT_M: f64 = 2e-4;

impl PoseFilter {
    /// A filter at a known start (1 mm, 0.05° standard deviation).
    pub fn at(pose: Pose2) -> Self {
        Self {
            pose,
            covariance: diag(1e-6, 1e-6, 1e-3f64.to_radians().powi(2)),
            heading_bias: None,
        }
    }

    /// The same, estimating the odometry's heading bias beside the pose (prior 0 ±
    /// [`HEADING_BIAS_PRIOR_RAD_PER_M`]): each prediction turns the increment by the bias times
    /// the distance driven, and each match that observes the heading tells the bias too, through
    /// their covariance.
    pub fn estimating_heading_bias(mut self) -> Self {
        self.heading_bias = Some(HeadingBias {
            rad_per_m: 0.0,
            cross: [0.0; 3],
            variance: HEADING_BIAS_PRIOR_RAD_PER_M.powi(2),
        });
        self
    }

    /// The estimated heading bias, rad/m (`None`: not estimated).
    pub fn heading_bias_rad_per_m(&self) -> Option<f64> {
        self.heading_bias.map(|b| b.rad_per_m)
    }

    /// Moves the estimate by an odometry increment (robot frame) and grows the covariance.
    pub fn predict(&mut self, increment: &Pose2, noise: &OdometryNoise) {
        let (s, c) = self.pose.yaw_rad.sin_cos();
        // Jacobian of x ⊕ u in x, and the rotation that takes u's noise to the world frame.
        let f = [
            [1.0, 0.0, -s * increment.x_m - c * increment.y_m],
            [0.0, 1.0, c * increment.x_m - s * increment.y_m],
            [0.0, 0.0, 1.0],
        ];
        let g = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
        let q = noise.increment_covariance(increment);
        let Some(bias) = self.heading_bias else {
            self.covariance = add(&sandwich(&f, &self.covariance), &sandwich(&g, &q));
            self.pose = self.pose.compose(increment);
            return;
        };
        let d = increment.x_m.hypot(increment.y_m);
        let mut f4 = embedded(&f);
        f4[(2, 3)] = d;
        f4[(3, 3)] = 1.0;
        let mut q4 = embedded(&sandwich(&g, &q));
        q4[(3, 3)] = HEADING_BIAS_WALK_RAD_PER_M_PER_SQRT_M.powi(2) * d;
        let p4 = f4 * self.full_covariance(&bias) * f4.transpose() + q4;
        self.pose = self.pose.compose(&Pose2::new(
            increment.x_m,
            increment.y_m,
            increment.yaw_rad + bias.rad_per_m * d,
        ));
        self.set_full_covariance(&p4, bias.rad_per_m);
    }

    /// (x, y, yaw, bias) covariance.
    fn full_covariance(&self, bias: &HeadingBias) -> nalgebra::Matrix4<f64> {
        nalgebra::Matrix4::from_fn(|i, j| match (i, j) {
            (3, 3) => bias.variance,
            (3, k) | (k, 3) => bias.cross[k],
            (i, j) => self.covariance[i][j],
        })
    }

    fn set_full_covariance(&mut self, p4: &nalgebra::Matrix4<f64>, rad_per_m: f64) {
        let p4 = 0.5 * (p4 + p4.transpose());
        self.covariance = std::array::from_fn(|i| std::array::from_fn(|j| p4[(i, j)]));
        self.heading_bias = Some(HeadingBias {
            rad_per_m,
            cross: std::array::from_fn(|k| p4[(3, k)]),
            variance: p4[(3, 3)],
        });
    }

    /// Fuses a measured pose with its information matrix (inverse covariance, world frame):
    /// the information-weighted mean of prediction and measurement (and, with a heading-bias
    /// state, the bias moved by its covariance with the pose).
    pub fn correct(&mut self, measured: &Pose2, information: &Mat3) {
        if let Some(bias) = self.heading_bias {
            return self.correct_with_bias(&bias, measured, information);
        }
        let Some(prior_information) = inverse(&self.covariance) else {
            return;
        };
        let Some(covariance) = inverse(&add(&prior_information, information)) else {
            return;
        };
        let innovation = [
            measured.x_m - self.pose.x_m,
            measured.y_m - self.pose.y_m,
            wrap_angle(measured.yaw_rad - self.pose.yaw_rad),
        ];
        let gain = mul(&covariance, information);
        let step = apply(&gain, &innovation);
        if step.iter().all(|v| v.is_finite()) {
            self.pose = Pose2::new(
                self.pose.x_m + step[0],
                self.pose.y_m + step[1],
                wrap_angle(self.pose.yaw_rad + step[2]),
            );
            self.covariance = symmetric(&covariance);
        }
    }

    /// [`Self::correct`] with the heading-bias state: the measurement observes (x, y, yaw), the
    /// bias moves through its covariance with them.
    fn correct_with_bias(&mut self, bias: &HeadingBias, measured: &Pose2, information: &Mat3) {
        let Some(prior_information) = self.full_covariance(bias).try_inverse() else {
            return;
        };
        let h_info = embedded(information);
        let Some(covariance) = (prior_information + h_info).try_inverse() else {
            return;
        };
        let innovation = nalgebra::Vector4::new(
            measured.x_m - self.pose.x_m,
            measured.y_m - self.pose.y_m,
            wrap_angle(measured.yaw_rad - self.pose.yaw_rad),
            0.0,
        );
        let step = covariance * h_info * innovation;
        if step.iter().all(|v| v.is_finite()) && covariance.iter().all(|v| v.is_finite()) {
            self.pose = Pose2::new(
                self.pose.x_m + step[0],
                self.pose.y_m + step[1],
                wrap_angle(self.pose.yaw_rad + step[2]),
            );
            self.set_full_covariance(&covariance, bias.rad_per_m + step[3]);
        }
    }
}

/// `m` as the (x, y, yaw) block of a (x, y, yaw, bias) matrix, zeros elsewhere.
fn embedded(m: &Mat3) -> nalgebra::Matrix4<f64> {
    nalgebra::Matrix4::from_fn(|i, j| if i < 3 && j < 3 { m[i][j] } else { 0.0 })
}

/// A diagonal matrix.
pub fn diag(a: f64, b: f64, c: f64) -> Mat3 {
    [[a, 0.0, 0.0], [0.0, b, 0.0], [0.0, 0.0, c]]
}

/// `a + b`.
pub fn add(a: &Mat3, b: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| a[i][j] + b[i][j]))
}

/// `a · b`.
pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

/// `a · v`.
pub fn apply(a: &Mat3, v: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| (0..3).map(|k| a[i][k] * v[k]).sum())
}

/// `a · m · aᵀ`.
pub fn sandwich(a: &Mat3, m: &Mat3) -> Mat3 {
    let at: Mat3 = std::array::from_fn(|i| std::array::from_fn(|j| a[j][i]));
    mul(&mul(a, m), &at)
}

fn symmetric(m: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| 0.5 * (m[i][j] + m[j][i])))
}

/// The inverse, or `None` when (nearly) singular.
pub fn inverse(m: &Mat3) -> Option<Mat3> {
    let cof = |r0: usize, r1: usize, c0: usize, c1: usize| m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0];
    let adj = [
        [cof(1, 2, 1, 2), -cof(0, 2, 1, 2), cof(0, 1, 1, 2)],
        [-cof(1, 2, 0, 2), cof(0, 2, 0, 2), -cof(0, 1, 0, 2)],
        [cof(1, 2, 0, 1), -cof(0, 2, 0, 1), cof(0, 1, 0, 1)],
    ];
    let det = m[0][0] * adj[0][0] + m[0][1] * adj[1][0] + m[0][2] * adj[2][0];
    let scale = m.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
    if !det.is_finite() || det.abs() <= 1e-300 || det.abs() <= 1e-15 * scale.powi(3) {
        return None;
    }
    Some(std::array::from_fn(|i| std::array::from_fn(|j| adj[i][j] / det)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_of_a_known_matrix() {
        let m = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let product = mul(&m, &inverse(&m).expect("invertible"));
        for (i, row) in product.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                assert!((v - f64::from(u8::from(i == j))).abs() < 1e-12, "{product:?}");
            }
        }
        assert!(inverse(&diag(1.0, 0.0, 1.0)).is_none());
    }

    #[test]
    fn a_match_that_sees_only_one_direction_corrects_only_that_one() {
        // 2 m driven along x; the scan sees a wall ahead (pins x strongly) but nothing that pins
        // y or yaw: the correction moves x to the measurement and leaves y and yaw predicted.
        let mut filter = PoseFilter::at(Pose2::new(0.0, 0.0, 0.0));
        filter.predict(&Pose2::new(2.0, 0.0, 0.0), &OdometryNoise::default());
        let before = filter.pose;
        let measured = Pose2::new(2.1, 0.3, 0.05);
        filter.correct(&measured, &diag(1e6, 0.0, 0.0));
        assert!((filter.pose.x_m - 2.1).abs() < 1e-3, "{:?}", filter.pose);
        assert!((filter.pose.y_m - before.y_m).abs() < 1e-9, "{:?}", filter.pose);
        assert!((filter.pose.yaw_rad - before.yaw_rad).abs() < 1e-9, "{:?}", filter.pose);
        // The x variance collapsed, y's did not.
        assert!(
            filter.covariance[0][0] < 1e-5 && filter.covariance[1][1] > 1e-4,
            "{:?}",
            filter.covariance
        );
    }

    #[test]
    fn equal_information_lands_halfway() {
        let mut filter = PoseFilter::at(Pose2::new(0.0, 0.0, 0.0));
        filter.covariance = diag(0.01, 0.01, 0.01);
        filter.correct(&Pose2::new(0.2, -0.2, 0.1), &diag(100.0, 100.0, 100.0));
        assert!((filter.pose.x_m - 0.1).abs() < 1e-9 && (filter.pose.y_m + 0.1).abs() < 1e-9);
        assert!((filter.pose.yaw_rad - 0.05).abs() < 1e-9);
    }

    /// Drives `metres` in 0.1 m steps along a slow arc whose odometry misses `bias` rad/m of
    /// heading; a match observes the true pose (1 cm, 0.2°) every `every_m`. Returns the worst
    /// heading error, radians.
    fn drive_biased(filter: &mut PoseFilter, bias: f64, metres: f64, every_m: f64) -> f64 {
        let noise = OdometryNoise::default();
        let mut truth = filter.pose;
        let mut worst: f64 = 0.0;
        let steps = (metres / 0.1).round() as usize;
        let every = (every_m / 0.1).round() as usize;
        for k in 1..=steps {
            let true_step = Pose2::new(0.1, 0.0, 0.004);
            truth = truth.compose(&true_step);
            // The odometry reports the turn short by bias × distance.
            filter.predict(&Pose2::new(0.1, 0.0, 0.004 - bias * 0.1), &noise);
            worst = worst.max(wrap_angle(filter.pose.yaw_rad - truth.yaw_rad).abs());
            if k % every == 0 {
                filter.correct(&truth, &diag(1e4, 1e4, 1.0 / 0.2f64.to_radians().powi(2)));
            }
        }
        worst
    }

    #[test]
    fn the_heading_bias_is_learned_from_matches_and_bends_the_prediction_back() {
        let bias = 0.003;
        let start = Pose2::new(0.0, 0.0, 0.0);
        let mut estimating = PoseFilter::at(start).estimating_heading_bias();
        let mut plain = PoseFilter::at(start);
        // Learning: a match every metre for 30 m.
        drive_biased(&mut estimating, bias, 30.0, 1.0);
        drive_biased(&mut plain, bias, 30.0, 1.0);
        let learned = estimating.heading_bias_rad_per_m().expect("estimated");
        assert!((learned - bias).abs() < 0.0005, "learned {learned} rad/m, true {bias}");
        assert_eq!(plain.heading_bias_rad_per_m(), None);
        // Then 8 m between matches (an open hall): the plain filter's heading drifts by the
        // bias × distance, the estimating one's by what is left of it.
        let plain_worst = drive_biased(&mut plain, bias, 8.0, 8.0);
        let estimating_worst = drive_biased(&mut estimating, bias, 8.0, 8.0);
        assert!(plain_worst > 0.8 * bias * 8.0, "plain {plain_worst}");
        assert!(
            estimating_worst < 0.25 * plain_worst,
            "{estimating_worst} against {plain_worst}"
        );
    }

    #[test]
    fn without_a_bias_the_estimate_stays_near_zero_and_costs_nothing_in_heading() {
        let start = Pose2::new(1.0, 2.0, 0.3);
        let mut estimating = PoseFilter::at(start).estimating_heading_bias();
        let mut plain = PoseFilter::at(start);
        let a = drive_biased(&mut estimating, 0.0, 30.0, 1.0);
        let b = drive_biased(&mut plain, 0.0, 30.0, 1.0);
        let learned = estimating.heading_bias_rad_per_m().expect("estimated");
        assert!(
            learned.abs() < 0.0003,
            "learned {learned} rad/m from an unbiased odometry"
        );
        assert!(a <= b + 1e-4, "{a} against {b}");
        // And the two end within a centimetre of each other.
        let d = estimating.pose.between(&plain.pose);
        assert!(d.x_m.hypot(d.y_m) < 0.01, "{d:?}");
    }
}
