//! The 2-D scanning laser and the ground-truth floor-boundary ranges.

use crate::SimWorld;
use crate::geometry::Vec2;
use crate::noise::Rng;
use crate::scenario::LaserBehaviour;
use crate::scene::{CastScratch, RayHit};
use config::LaserConfig;
use pose::Pose2;

/// One laser scan in the robot frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserScan {
    /// Bearing of beam 0 relative to forward, radians (CCW positive).
    pub angle_min_rad: f64,
    /// Bearing step between beams, radians.
    pub angle_increment_rad: f64,
    /// Range per beam, metres; `max_range_m` where nothing was hit.
    pub ranges_m: Vec<f64>,
    /// The laser's maximum range, metres.
    pub max_range_m: f64,
}

impl LaserScan {
    /// Robot-frame bearing of beam `i`, radians.
    pub fn bearing_rad(&self, i: usize) -> f64 {
        self.angle_min_rad + i as f64 * self.angle_increment_rad
    }
}

/// A laser scanner and its reusable cast buffers.
#[derive(Debug, Clone)]
pub struct Laser {
    /// Its configuration.
    pub config: LaserConfig,
    scratch: CastScratch,
    hits: Vec<RayHit>,
}

impl Laser {
    /// A laser of a validated configuration.
    pub fn new(config: LaserConfig) -> Self {
        Self {
            config,
            scratch: CastScratch::default(),
            hits: Vec::new(),
        }
    }

    /// Bearings of the beams, radians relative to forward.
    pub fn angles(&self) -> (f64, f64) {
        let fov = self.config.fov_deg.to_radians();
        let beams = self.config.beams.max(2);
        let step = if self.config.fov_deg >= 360.0 {
            fov / f64::from(beams)
        } else {
            fov / f64::from(beams - 1)
        };
        (-fov / 2.0, step)
    }

    /// Scans from `pose`. Obstacles no taller than the mount height are missed; `transparent`
    /// obstacles are ignored; a `porous` one stops each beam with probability 1 - p.
    /// `seed` fixes this scan's noise and porous draws.
    pub fn scan(&mut self, world: &SimWorld, pose: Pose2, seed: u64) -> LaserScan {
        let (angle_min_rad, angle_increment_rad) = self.angles();
        let c = &self.config;
        // Range noise and porous draws come from two streams, one draw of each per beam
        // whatever the beam meets: the same seed gives the same noise in a world with more or
        // fewer things in it (a busy plant and the static one compare beam for beam).
        let mut noise_rng = Rng::new(seed);
        let mut porous_rng = Rng::new(seed ^ 0x9E37_79B9_7F4A_7C15);
        let mut ranges_m = Vec::with_capacity(c.beams as usize);
        for i in 0..c.beams {
            let dir = Vec2::from_angle(pose.yaw_rad + angle_min_rad + f64::from(i) * angle_increment_rad);
            let noise = noise_rng.gaussian();
            let obstacles = &world.scene.obstacles;
            let mount = c.mount_height_m;
            let mut blocked_at_m = None;
            world.scene.cast(
                Vec2::of_pose(&pose),
                dir,
                c.max_range_m,
                &mut self.scratch,
                &mut self.hits,
                |hit| {
                    let o = &obstacles[hit.obstacle as usize];
                    if !hit.entering || o.height_m <= mount {
                        return false;
                    }
                    let stops = match o.laser {
                        LaserBehaviour::Opaque => true,
                        LaserBehaviour::Transparent => false,
                        LaserBehaviour::Porous { pass_probability } => porous_rng.uniform() >= pass_probability,
                    };
                    if stops {
                        blocked_at_m = Some(hit.s_m);
                    }
                    stops
                },
            );
            let range = match blocked_at_m {
                Some(s) => (s + c.range_noise_sigma_m * noise).clamp(0.0, c.max_range_m),
                None => c.max_range_m,
            };
            ranges_m.push(range);
        }
        LaserScan {
            angle_min_rad,
            angle_increment_rad,
            ranges_m,
            max_range_m: c.max_range_m,
        }
    }
}

/// Distance (metres) from `pose` along a robot-frame bearing to the first obstacle boundary at
/// floor level, whatever its height or laser behaviour: what a perfect floor-boundary sensor
/// sees. `None` if nothing is within `max_range_m`.
pub fn ground_truth_range(
    world: &SimWorld,
    pose: Pose2,
    bearing_rad: f64,
    max_range_m: f64,
    scratch: &mut CastScratch,
    hits: &mut Vec<RayHit>,
) -> Option<f64> {
    let dir = Vec2::from_angle(pose.yaw_rad + bearing_rad);
    world
        .scene
        .cast(Vec2::of_pose(&pose), dir, max_range_m, scratch, hits, |hit| {
            hit.entering
        });
    hits.last().filter(|h| h.entering).map(|h| h.s_m)
}
