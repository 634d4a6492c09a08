//! The scenario file model (TOML): a fleet configuration (`config`: fleet settings,
//! rangefinder parameters, robot rigs) plus what only a simulation has: the run's clock and
//! seed, the world, and each robot's start and route. Every field is documented in
//! `scenarios/README.md`. Parsing and validation live in `crate::load`.

use config::{CameraConfig, FleetConfig, LaserConfig, OdometryConfig, RangefinderConfig, Role};
use serde::Deserialize;

pub use crate::looks::{LaserBehaviour, MaterialConfig, Rgb};

/// A whole scenario: run settings, the world and the robots.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Timing and randomness.
    pub run: RunConfig,
    /// The static world.
    pub world: WorldConfig,
    /// The robots, in file order.
    pub robots: Vec<ScenarioRobot>,
    /// Rangefinder parameters (paper Table 1) and the training segment of the experiments.
    #[serde(default)]
    pub rangefinder: RangefinderConfig,
    /// How `omnirange run` runs the scenario as a fleet of services.
    #[serde(default)]
    pub fleet: FleetConfig,
}

/// Timing and randomness of a run.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Base seed of every random stream.
    pub seed: u64,
    /// Camera and laser frame rate, Hz.
    pub frame_rate_hz: f64,
    /// Run length in seconds; default: until the slowest robot reaches its route's end.
    #[serde(default)]
    pub duration_s: Option<f64>,
}

/// The static world.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Human name.
    pub name: String,
    /// Colour of rays that hit nothing (sky or ceiling).
    pub sky_colour: Rgb,
    /// Lighting.
    #[serde(default)]
    pub lighting: LightingConfig,
    /// The floor.
    pub floor: FloorConfig,
    /// Open polylines extruded to a height (zero thickness, both faces visible).
    #[serde(default)]
    pub walls: Vec<WallConfig>,
    /// Closed polygons extruded to a height (boxes, cabinets, hedges, pipes).
    #[serde(default)]
    pub objects: Vec<ObjectConfig>,
    /// Moving actors: people, forklifts, carts (issue 33).
    #[serde(default)]
    pub actors: Vec<crate::moving::ActorConfig>,
    /// Scheduled changes of named objects (issue 33).
    #[serde(default)]
    pub changes: Vec<crate::moving::ChangeConfig>,
}

/// Ambient light plus a directional "sun" that shades wall faces by their orientation.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LightingConfig {
    /// Ambient light factor, 0..=2.
    pub ambient: f64,
    /// Directional light factor, 0..=2.
    pub diffuse: f64,
    /// Direction the light comes from, degrees CCW from world +x.
    pub sun_azimuth_deg: f64,
    /// Light elevation above the horizon, degrees, 0..=90.
    pub sun_elevation_deg: f64,
    /// Regions where all light is multiplied by a factor.
    pub dim_regions: Vec<DimRegionConfig>,
}

impl Default for LightingConfig {
    fn default() -> Self {
        Self {
            ambient: 0.6,
            diffuse: 0.4,
            sun_azimuth_deg: 30.0,
            sun_elevation_deg: 50.0,
            dim_regions: Vec::new(),
        }
    }
}

/// A polygon where light is dimmed.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DimRegionConfig {
    /// Region outline, metres.
    pub polygon: Vec<[f64; 2]>,
    /// Light factor inside, 0..=1.
    pub factor: f64,
}

/// The floor: one base material and optional regions of another material.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorConfig {
    /// The material everywhere outside the regions.
    pub material: MaterialConfig,
    /// Size of one baked floor texel, metres, 0.002..=0.2.
    #[serde(default = "default_texel_m")]
    pub texel_m: f64,
    /// Regions of another material; a later region paints over an earlier one.
    #[serde(default)]
    pub regions: Vec<FloorRegionConfig>,
}

fn default_texel_m() -> f64 {
    0.01
}

/// A floor region (a painted line, a darker patch).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorRegionConfig {
    /// Region outline, metres.
    pub polygon: Vec<[f64; 2]>,
    /// Its material.
    pub material: MaterialConfig,
}

/// An open polyline wall.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallConfig {
    /// Optional name (for pictures and errors).
    #[serde(default)]
    pub name: Option<String>,
    /// Polyline vertices, metres; at least 2.
    pub points: Vec<[f64; 2]>,
    /// Height above the floor, metres, > 0.
    pub height_m: f64,
    /// Thickness, metres, 0 < t <= 5: each segment becomes a closed box this thick (hedges,
    /// brick walls). Default: zero thickness.
    #[serde(default)]
    pub thickness_m: Option<f64>,
    /// Face material.
    pub material: MaterialConfig,
    /// Laser behaviour.
    #[serde(default)]
    pub laser: LaserBehaviour,
}

/// A closed polygon object.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectConfig {
    /// Optional name (for pictures and errors).
    #[serde(default)]
    pub name: Option<String>,
    /// Outline vertices, metres; at least 3, not self-intersecting.
    pub polygon: Vec<[f64; 2]>,
    /// Height above the floor, metres, > 0.
    pub height_m: f64,
    /// Side material.
    pub material: MaterialConfig,
    /// Colour of the top face (seen when the object is lower than the camera); default: the
    /// side colour.
    #[serde(default)]
    pub top_colour: Option<Rgb>,
    /// Laser behaviour.
    #[serde(default)]
    pub laser: LaserBehaviour,
}

/// A simulated robot: its rig (the fields of a [`config::RobotConfig`], in the same table)
/// plus its start pose and route.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioRobot {
    /// Unique id (letters, digits, `_`, `-`).
    pub id: String,
    /// Trainer or ranger.
    pub role: Role,
    /// Start pose; its position must equal the first route waypoint.
    pub start: StartPose,
    /// The route driven.
    pub route: RouteConfig,
    /// The omnicam.
    pub camera: CameraConfig,
    /// The laser (trainers only; a ranger with a laser is rejected).
    #[serde(default)]
    pub laser: Option<LaserConfig>,
    /// Odometry / INS noise.
    #[serde(default)]
    pub odometry: OdometryConfig,
    /// What the other robots see of it (simulation only; none: invisible, as before issue 33).
    #[serde(default)]
    pub body: Option<crate::moving::BodyConfig>,
}

/// A pose in the world frame.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartPose {
    /// x, metres.
    pub x_m: f64,
    /// y, metres.
    pub y_m: f64,
    /// Heading, degrees CCW from +x.
    pub yaw_deg: f64,
}

/// A route: waypoints driven in order at a constant speed, turning on the spot at each.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouteConfig {
    /// Waypoints, metres; at least 2, the first at the start position.
    pub waypoints: Vec<[f64; 2]>,
    /// Driving speed, m/s, > 0.
    pub speed_m_s: f64,
    /// Turning rate on the spot, degrees/s, > 0.
    #[serde(default = "default_turn_rate")]
    pub turn_rate_deg_s: f64,
}

fn default_turn_rate() -> f64 {
    60.0
}

impl ScenarioRobot {
    /// The robot's rig, as a configuration without a world has it.
    pub fn rig(&self) -> config::RobotConfig {
        config::RobotConfig {
            id: self.id.clone(),
            role: self.role,
            camera: self.camera.clone(),
            laser: self.laser.clone(),
            odometry: self.odometry.clone(),
        }
    }
}

impl Scenario {
    /// The fleet configuration of this scenario (no world, no routes): what every service but
    /// the simulator driver runs from.
    pub fn config(&self) -> config::Config {
        config::Config {
            fleet: self.fleet.clone(),
            rangefinder: self.rangefinder.clone(),
            robots: self.robots.iter().map(ScenarioRobot::rig).collect(),
            camera_frame_rate_hz: Some(self.run.frame_rate_hz),
        }
    }

    /// The robot with this id.
    pub fn robot(&self, id: &str) -> Option<&ScenarioRobot> {
        self.robots.iter().find(|r| r.id == id)
    }
}
