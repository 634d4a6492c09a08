//! Robot motion along a route, and the drifting odometry / INS pose.

use crate::geometry::Vec2;
use crate::noise::Rng;
use config::OdometryConfig;
use pose::{Pose2, wrap_angle};
use std::ops::{Add as _, Sub as _};

#[derive(Debug, Clone, Copy)]
enum Phase {
    /// Turn on the spot at `at` from `from_yaw` by `delta_yaw`.
    Turn {
        at: Vec2,
        from_yaw: f64,
        delta_yaw: f64,
        t0: f64,
        duration: f64,
    },
    /// Drive straight from `from` to `to` facing `yaw`.
    Drive {
        from: Vec2,
        to: Vec2,
        yaw: f64,
        t0: f64,
        duration: f64,
    },
}

/// The ground-truth motion of a robot: at each waypoint it turns on the spot to face the next
/// one, then drives to it at constant speed.
#[derive(Debug, Clone)]
pub struct Trajectory {
    phases: Vec<Phase>,
    duration_s: f64,
    end: Pose2,
}

impl Trajectory {
    /// The motion from `start_yaw_rad` along `waypoints` (first = start position).
    pub fn new(start_yaw_rad: f64, waypoints: &[Vec2], speed_m_s: f64, turn_rate_rad_s: f64) -> Self {
        let mut phases = Vec::new();
        let mut t = 0.0;
        let mut yaw = start_yaw_rad;
        for pair in waypoints.windows(2) {
            let (from, to) = (pair[0], pair[1]);
            let d = to.sub(from);
            let target = d.y.atan2(d.x);
            let delta = wrap_angle(target - yaw);
            if delta.abs() > 1e-9 {
                let duration = delta.abs() / turn_rate_rad_s;
                phases.push(Phase::Turn {
                    at: from,
                    from_yaw: yaw,
                    delta_yaw: delta,
                    t0: t,
                    duration,
                });
                t += duration;
            }
            yaw = target;
            let duration = d.norm() / speed_m_s;
            phases.push(Phase::Drive {
                from,
                to,
                yaw,
                t0: t,
                duration,
            });
            t += duration;
        }
        let last = waypoints.last().copied().unwrap_or_default();
        Self {
            phases,
            duration_s: t,
            end: Pose2::new(last.x, last.y, wrap_angle(yaw)),
        }
    }

    /// Time to drive the whole route, seconds.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Ground-truth pose at time `t_s` (the end pose after the route ends).
    pub fn pose_at(&self, t_s: f64) -> Pose2 {
        for phase in &self.phases {
            match *phase {
                Phase::Turn {
                    at,
                    from_yaw,
                    delta_yaw,
                    t0,
                    duration,
                } if t_s < t0 + duration => {
                    let f = ((t_s - t0) / duration).clamp(0.0, 1.0);
                    return Pose2::new(at.x, at.y, wrap_angle(from_yaw + f * delta_yaw));
                }
                Phase::Drive {
                    from,
                    to,
                    yaw,
                    t0,
                    duration,
                } if t_s < t0 + duration => {
                    let f = ((t_s - t0) / duration).clamp(0.0, 1.0);
                    let p = from.add(to.sub(from).scale(f));
                    return Pose2::new(p.x, p.y, yaw);
                }
                _ => {}
            }
        }
        match self.phases.first() {
            Some(Phase::Turn { at, from_yaw, t0, .. }) if t_s < *t0 => Pose2::new(at.x, at.y, *from_yaw),
            _ => self.end,
        }
    }
}

/// Integrates noisy odometry along a sequence of ground-truth poses: the result starts at the
/// first true pose and drifts as configured. Deterministic for a seed.
pub fn odometry_poses(true_poses: &[Pose2], config: &OdometryConfig, seed: u64) -> Vec<Pose2> {
    let mut rng = Rng::new(seed);
    let mut out = Vec::with_capacity(true_poses.len());
    let Some(&first) = true_poses.first() else { return out };
    let mut estimate = first;
    out.push(estimate);
    for pair in true_poses.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        // True motion in the frame of the previous pose.
        let (s, c) = a.yaw_rad.sin_cos();
        let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
        let (fwd, left) = (c * dx + s * dy, -s * dx + c * dy);
        let dyaw = wrap_angle(b.yaw_rad - a.yaw_rad);
        let dist = fwd.hypot(left);
        let t_sigma = config.translation_sigma_m_per_sqrt_m * dist.sqrt();
        let fwd = fwd + t_sigma * rng.gaussian();
        let left = left + t_sigma * rng.gaussian();
        let dyaw = dyaw
            + config.heading_sigma_rad_per_sqrt_m * dist.sqrt() * rng.gaussian()
            + config.rotation_sigma_rad_per_sqrt_rad * dyaw.abs().sqrt() * rng.gaussian()
            + config.heading_bias_rad_per_m * dist;
        let moved = Vec2::in_world(&estimate, Vec2::new(fwd, left));
        estimate = Pose2::new(moved.x, moved.y, wrap_angle(estimate.yaw_rad + dyaw));
        out.push(estimate);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drives_and_turns_on_schedule() {
        let route = [Vec2::new(0.0, 0.0), Vec2::new(2.0, 0.0), Vec2::new(2.0, 2.0)];
        let t = Trajectory::new(0.0, &route, 0.5, std::f64::consts::FRAC_PI_2);
        // 4 s to drive 2 m, 1 s to turn 90 degrees, 4 s more.
        assert!((t.duration_s() - 9.0).abs() < 1e-9);
        let p = t.pose_at(2.0);
        assert!((p.x_m - 1.0).abs() < 1e-9 && p.y_m.abs() < 1e-9 && p.yaw_rad.abs() < 1e-9);
        let p = t.pose_at(4.5);
        assert!((p.x_m - 2.0).abs() < 1e-9 && (p.yaw_rad - std::f64::consts::FRAC_PI_4).abs() < 1e-9);
        let p = t.pose_at(100.0);
        assert!((p.y_m - 2.0).abs() < 1e-9 && (p.yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }

    #[test]
    fn noiseless_odometry_is_exact_and_noisy_odometry_drifts() {
        let route = [Vec2::new(0.0, 0.0), Vec2::new(5.0, 0.0), Vec2::new(5.0, 5.0)];
        let t = Trajectory::new(0.0, &route, 0.5, 1.0);
        let poses: Vec<Pose2> = (0..200).map(|k| t.pose_at(f64::from(k) * 0.1)).collect();
        let zero = OdometryConfig {
            translation_sigma_m_per_sqrt_m: 0.0,
            heading_sigma_rad_per_sqrt_m: 0.0,
            rotation_sigma_rad_per_sqrt_rad: 0.0,
            heading_bias_rad_per_m: 0.0,
        };
        let exact = odometry_poses(&poses, &zero, 1);
        let last = (exact[199], poses[199]);
        assert!((last.0.x_m - last.1.x_m).abs() < 1e-9 && (last.0.y_m - last.1.y_m).abs() < 1e-9);
        let noisy = odometry_poses(&poses, &OdometryConfig::default(), 1);
        let err = (noisy[199].x_m - poses[199].x_m).hypot(noisy[199].y_m - poses[199].y_m);
        assert!(err > 1e-4, "noisy odometry did not drift: {err}");
        assert_eq!(noisy, odometry_poses(&poses, &OdometryConfig::default(), 1));
    }
}
