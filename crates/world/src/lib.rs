//! The omnirange simulator: scenario files, the 2.5-D world, the omnicam renderer, the laser,
//! robot motion and odometry noise. Pure: no I/O (callers read files and pass text in).

pub mod floor;
pub mod geometry;
pub mod laser;
mod load;
pub mod looks;
pub mod motion;
pub mod movers;
pub mod moving;
pub mod noise;
pub mod render;
pub mod scenario;
pub mod scene;

pub use geometry::Vec2;
pub use laser::{Laser, LaserScan, ground_truth_range};
pub use load::{ScenarioError, parse_scenario};
use pose::Pose2;
pub use render::{FrameRenderer, PixelLabel, RenderError, RenderSettings, frame_noise_seed};
pub use scenario::{Scenario, ScenarioRobot};

use config::camera_of;
use floor::FloorRaster;
use motion::Trajectory;
use noise::{NoiseTile, derive_seed};
use omnicam::Omnicam;
use scenario::{LightingConfig, Rgb};
use scene::Scene;

/// The static world of a scenario, compiled for rendering and ray casting.
#[derive(Debug, Clone)]
pub struct SimWorld {
    /// Human name.
    pub name: String,
    /// Obstacles and their spatial index.
    pub scene: Scene,
    /// The baked floor.
    pub floor: FloorRaster,
    /// Lighting settings.
    pub lighting: LightingConfig,
    /// Colour of rays that hit nothing.
    pub sky_rgb: Rgb,
    /// Wall texture.
    pub tile: NoiseTile,
    /// Dim regions (outline, factor).
    pub dim_regions: Vec<(Vec<Vec2>, f64)>,
    /// Horizontal part of the unit vector towards the sun.
    pub sun_horizontal: Vec2,
    /// Light on horizontal surfaces.
    pub floor_light: f64,
    /// What moves (robot bodies, actors, changed objects), each an obstacle of `scene` after
    /// the static ones, in the same order.
    pub movers: Vec<movers::Mover>,
}

impl SimWorld {
    /// Places every mover where it stands at `t_s` (`robot_pose`: a robot's true pose then),
    /// leaving out robot `viewer`'s own body (its camera and laser are inside it).
    pub fn place_movers(&mut self, t_s: f64, robot_pose: impl Fn(usize) -> Pose2, viewer: Option<usize>) {
        for (i, mover) in self.movers.iter().enumerate() {
            let own = matches!(mover.timeline, movers::Timeline::Body { robot } if Some(robot) == viewer);
            let pose = if own {
                None
            } else {
                mover.timeline.pose_at(t_s, &robot_pose)
            };
            self.scene.place_mover(i, pose);
        }
    }

    /// Compiles the world of a validated scenario.
    pub fn build(s: &Scenario) -> Self {
        let bounds = scene::world_bounds(s);
        let w = &s.world;
        let l = &w.lighting;
        let elevation = l.sun_elevation_deg.to_radians();
        let mut scene = Scene::build(w, bounds);
        let starts: Vec<Pose2> = s.robots.iter().map(|r| trajectory_of(r).pose_at(0.0)).collect();
        let movers = movers::build(s, &mut scene, |i| starts[i]);
        Self {
            name: w.name.clone(),
            scene,
            movers,
            floor: FloorRaster::bake(&w.floor, l, bounds, s.run.seed),
            lighting: l.clone(),
            sky_rgb: w.sky_colour,
            tile: NoiseTile::new(s.run.seed),
            dim_regions: l
                .dim_regions
                .iter()
                .map(|d| (d.polygon.iter().copied().map(Vec2::from).collect(), d.factor))
                .collect(),
            sun_horizontal: Vec2::from_angle(l.sun_azimuth_deg.to_radians()).scale(elevation.cos()),
            floor_light: floor::floor_light(l),
        }
    }
}

/// One simulated robot: its camera, renderer, motion, odometry and laser.
#[derive(Debug, Clone)]
pub struct RobotSim {
    /// Index in the scenario's robot list.
    pub index: usize,
    /// Its scenario section.
    pub config: ScenarioRobot,
    /// Its omnicam renderer (holds the camera).
    pub renderer: FrameRenderer,
    /// Ground-truth motion.
    pub trajectory: Trajectory,
    /// Odometry pose per frame of the run.
    pub odometry: Vec<Pose2>,
    /// The laser (trainers).
    pub laser: Option<Laser>,
}

impl RobotSim {
    /// Its camera.
    pub fn camera(&self) -> &Omnicam {
        self.renderer.camera()
    }
}

/// A whole simulated run: the world, every robot, and the frame clock.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// The scenario it was built from.
    pub scenario: Scenario,
    /// The world.
    pub world: SimWorld,
    /// The robots, in scenario order.
    pub robots: Vec<RobotSim>,
    /// Frames in the run (per robot).
    pub frame_count: u64,
}

impl Simulation {
    /// Frames per robot a scenario's run has (without building the world).
    pub fn frame_count_of(scenario: &Scenario) -> u64 {
        let duration_s = scenario.run.duration_s.unwrap_or_else(|| {
            scenario
                .robots
                .iter()
                .map(|r| trajectory_of(r).duration_s())
                .fold(0.0, f64::max)
        });
        (duration_s * scenario.run.frame_rate_hz).floor() as u64 + 1
    }

    /// Builds a run from a validated scenario.
    pub fn new(scenario: Scenario) -> Self {
        let world = SimWorld::build(&scenario);
        let trajectories: Vec<Trajectory> = scenario.robots.iter().map(trajectory_of).collect();
        let frame_count = Self::frame_count_of(&scenario);
        let seed = scenario.run.seed;
        let robots = scenario
            .robots
            .iter()
            .zip(trajectories)
            .enumerate()
            .map(|(index, (config, trajectory))| {
                // Validation built this camera successfully already (parse_scenario).
                #[allow(clippy::expect_used)]
                let camera = camera_of(&config.camera).expect("camera validated by parse_scenario");
                let c = &config.camera;
                let settings = RenderSettings {
                    supersampling: c.supersampling,
                    adaptive: c.adaptive_supersampling,
                    azimuth_bins: c.azimuth_bins,
                    pixel_noise_sigma: c.pixel_noise_sigma,
                    colour_response: c.true_colour_response.unwrap_or(c.colour_response),
                };
                let renderer = FrameRenderer::new(camera, settings, derive_seed(seed, &[0x7AB, index as u64]));
                let poses: Vec<Pose2> = (0..frame_count)
                    .map(|k| trajectory.pose_at(k as f64 / scenario.run.frame_rate_hz))
                    .collect();
                let odometry =
                    motion::odometry_poses(&poses, &config.odometry, derive_seed(seed, &[0x0D0, index as u64]));
                RobotSim {
                    index,
                    config: config.clone(),
                    renderer,
                    trajectory,
                    odometry,
                    laser: config.laser.clone().map(Laser::new),
                }
            })
            .collect();
        Self {
            scenario,
            world,
            robots,
            frame_count,
        }
    }

    /// Simulated time of frame `k`, seconds.
    pub fn frame_time_s(&self, frame: u64) -> f64 {
        frame as f64 / self.scenario.run.frame_rate_hz
    }

    /// Index of the robot with this id.
    pub fn robot_index(&self, id: &str) -> Option<usize> {
        self.robots.iter().position(|r| r.config.id == id)
    }

    /// Ground-truth pose of robot `index` at frame `k`.
    pub fn true_pose(&self, index: usize, frame: u64) -> Pose2 {
        self.robots[index].trajectory.pose_at(self.frame_time_s(frame))
    }

    /// Places every mover where it stands at frame `k`, as robot `viewer` sees the world
    /// (without its own body). Rendering and laser scans do this themselves.
    pub fn place_movers(&mut self, viewer: usize, frame: u64) {
        if self.world.movers.is_empty() {
            return;
        }
        let t_s = self.frame_time_s(frame);
        let robots = &self.robots;
        self.world
            .place_movers(t_s, |i| robots[i].trajectory.pose_at(t_s), Some(viewer));
    }

    /// Renders robot `index`'s frame `k` into `frame` (RGB8, `stride_bytes` per row).
    pub fn render_frame(
        &mut self,
        index: usize,
        frame_number: u64,
        frame: &mut [u8],
        stride_bytes: usize,
        labels: Option<&mut [u8]>,
    ) -> Result<(), RenderError> {
        self.place_movers(index, frame_number);
        let pose = self.true_pose(index, frame_number);
        let seed = frame_noise_seed(self.scenario.run.seed, index, frame_number);
        let robot = &mut self.robots[index];
        let camera = &robot.config.camera;
        if let Some(drift) = camera.colour_drift {
            let t_s = frame_number as f64 / self.scenario.run.frame_rate_hz;
            let base = camera.true_colour_response.unwrap_or(camera.colour_response);
            robot.renderer.set_colour_response(drift.at(&base, t_s));
        }
        robot
            .renderer
            .render(&self.world, pose, seed, frame, stride_bytes, labels)
    }

    /// Robot `index`'s laser scan at frame `k` (`None` for robots without a laser).
    pub fn laser_scan(&mut self, index: usize, frame_number: u64) -> Option<LaserScan> {
        self.place_movers(index, frame_number);
        let pose = self.true_pose(index, frame_number);
        let seed = derive_seed(self.scenario.run.seed, &[0x1A5, index as u64, frame_number]);
        let world = &self.world;
        self.robots[index]
            .laser
            .as_mut()
            .map(|laser| laser.scan(world, pose, seed))
    }
}

fn trajectory_of(r: &ScenarioRobot) -> Trajectory {
    let waypoints: Vec<Vec2> = r.route.waypoints.iter().copied().map(Vec2::from).collect();
    Trajectory::new(
        r.start.yaw_deg.to_radians(),
        &waypoints,
        r.route.speed_m_s,
        r.route.turn_rate_deg_s.to_radians(),
    )
}

#[cfg(test)]
mod tests;
