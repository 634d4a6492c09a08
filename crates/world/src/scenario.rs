//! The scenario file model (TOML). Every field is documented in `scenarios/README.md`.
//! Parsing and validation live in [`crate::load`].

use omnicam::CameraModel;
use serde::Deserialize;

/// An 8-bit RGB colour.
pub type Rgb = [u8; 3];

/// A whole scenario: run settings, the world and the robots.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Timing and randomness.
    pub run: RunConfig,
    /// The static world.
    pub world: WorldConfig,
    /// The robots, in file order.
    pub robots: Vec<RobotConfig>,
    /// Rangefinder parameters (paper Table 1) and the training segment of the experiments.
    #[serde(default)]
    pub rangefinder: RangefinderConfig,
    /// How `omnirange run` runs the scenario as a fleet of services.
    #[serde(default)]
    pub fleet: FleetConfig,
}

/// How the aggregator places each robot's scans in the common frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Localisation {
    /// The simulator's ground-truth pose (dead reckoning on ground truth).
    GroundTruth,
    /// The odometry / INS pose alone.
    Odometry,
    /// Scan-to-map matching seeded by the odometry increment.
    ScanMatching,
}

/// How simulator drivers pace their frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Pacing {
    /// Each frame waits until the robot's consumer has taken the previous one (reproducible).
    LockStep,
    /// Frames at the scenario frame rate in wall-clock time; a slow consumer drops frames.
    RealTime,
}

/// The fleet settings of a scenario (`[fleet]`).
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct FleetConfig {
    /// Fleet name, the second part of every zenoh key (letters, digits, `_`, `-`).
    pub name: String,
    /// How the aggregator localises each robot.
    pub localisation: Localisation,
    /// Frame pacing of the simulator drivers.
    pub pacing: Pacing,
    /// The aggregator writes its maps every this many seconds (and on shutdown).
    pub map_write_period_s: f64,
    /// The aggregator publishes changed map tiles every this many seconds.
    pub map_update_period_s: f64,
    /// The trainer publishes the full histogram after every this many increments.
    pub full_histogram_every: u32,
    /// Frames the trainer trains on before it publishes its first histogram.
    pub warmup_frames: u32,
    /// Trainer frames of calibration samples (after the warm-up) before it publishes its
    /// camera's calibration (also the window of latest frames a re-fit uses).
    pub calibration_frames: u32,
    /// The trainer re-fits and re-publishes the calibration every this many frames after the
    /// first fit, on the latest `calibration_frames` frames' samples (0: fits once).
    pub recalibrate_every_frames: u32,
}

impl Default for FleetConfig {
    fn default() -> Self {
        Self {
            name: "fleet".into(),
            localisation: Localisation::GroundTruth,
            pacing: Pacing::LockStep,
            map_write_period_s: 5.0,
            map_update_period_s: 1.0,
            full_histogram_every: 10,
            warmup_frames: 6,
            calibration_frames: 6,
            recalibrate_every_frames: 20,
        }
    }
}

/// Rangefinder parameters (paper Table 1) and experiment settings.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RangefinderConfig {
    /// Scanlines over 360 degrees ("ScanLines").
    pub scanlines: u32,
    /// Non-free pixels that confirm a hit ("Nonfreepixels", N).
    pub nonfree_pixels: u32,
    /// Free pixels that break a hit sequence ("Groupedpixels", K).
    pub grouped_pixels: u32,
    /// Histogram probability threshold theta ("Probabilitythreshold").
    pub probability_threshold: f64,
    /// Outlier rejection distance R, metres ("Rejectiondistance").
    pub rejection_distance_m: f64,
    /// Colour histogram bins per RGB channel (a power of two, 2..=256).
    pub bins_per_channel: u32,
    /// Maximum range, metres.
    pub max_range_m: f64,
    /// Minimum range, metres.
    pub min_range_m: f64,
    /// Laser free space is shrunk by this margin before training, metres.
    pub training_margin_m: f64,
    /// Fraction of the trainer's frames (from the start) used for training and calibration.
    pub training_fraction: f64,
}

impl Default for RangefinderConfig {
    fn default() -> Self {
        Self {
            scanlines: 360,
            nonfree_pixels: 20,
            grouped_pixels: 2,
            probability_threshold: 0.075,
            rejection_distance_m: 1.25,
            bins_per_channel: 8,
            max_range_m: 3.8,
            min_range_m: 0.3,
            training_margin_m: 0.1,
            training_fraction: 0.3,
        }
    }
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

/// A surface material: base colour with multiplicative procedural noise.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialConfig {
    /// Base colour.
    pub colour: Rgb,
    /// Relative brightness variation of the texture, 0..=1.
    #[serde(default)]
    pub noise_amplitude: f64,
    /// Size of one texture blob, metres, > 0.
    #[serde(default = "default_noise_scale_m")]
    pub noise_scale_m: f64,
    /// Independent per-channel variation, 0..=1 (colour speckle, e.g. grass blades).
    #[serde(default)]
    pub hue_noise: f64,
}

fn default_noise_scale_m() -> f64 {
    0.25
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

/// How a laser beam treats an obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Default)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum LaserBehaviour {
    /// Stops every beam.
    #[default]
    Opaque,
    /// Seen by the camera, invisible to the laser (an empty cabinet, glass).
    Transparent,
    /// Each beam passes with a probability (small holes in a hedge).
    Porous {
        /// Probability that one beam passes, 0..=1.
        pass_probability: f64,
    },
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

/// What a robot does in the fleet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Carries a laser and an omnicam; trains the colour histogram.
    Trainer,
    /// Camera only; runs the colour rangefinder.
    Ranger,
}

/// A robot.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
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

/// The omnicam rig.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Mirror model: `{ unified = { xi, gamma_px } }` or `{ equiangular = { alpha_px_per_rad } }`.
    pub model: CameraModel,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Effective viewpoint height above the floor, metres.
    pub viewpoint_height_m: f64,
    /// Nadir angle of the mirror rim, degrees (> 90 sees above the horizon).
    pub rim_beta_deg: f64,
    /// Radius of the robot's own image in the middle, pixels.
    pub self_mask_radius_px: f64,
    /// Optical centre in the image; default: the image centre.
    #[serde(default)]
    pub centre_px: Option<[f64; 2]>,
    /// Mirror the image left-right.
    #[serde(default)]
    pub flip_lr: bool,
    /// Gaussian pixel noise, standard deviation in 8-bit levels, 0..=64.
    #[serde(default)]
    pub pixel_noise_sigma: f64,
    /// Supersampling factor per axis, 1..=4 (1 = off).
    #[serde(default = "one")]
    pub supersampling: u32,
    /// Azimuth bins of the renderer's per-frame wall cast (power of two, 256..=16384).
    #[serde(default = "default_azimuth_bins")]
    pub azimuth_bins: u32,
}

fn one() -> u32 {
    1
}

fn default_azimuth_bins() -> u32 {
    2048
}

/// A 2-D scanning laser centred on the robot.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaserConfig {
    /// Field of view, degrees, centred on forward, 1..=360.
    #[serde(default = "default_fov")]
    pub fov_deg: f64,
    /// Number of beams, >= 2.
    #[serde(default = "default_beams")]
    pub beams: u32,
    /// Maximum range, metres.
    #[serde(default = "default_max_range")]
    pub max_range_m: f64,
    /// Height of the scan plane above the floor, metres.
    #[serde(default = "default_mount")]
    pub mount_height_m: f64,
    /// Gaussian range noise, metres.
    #[serde(default = "default_laser_noise")]
    pub range_noise_sigma_m: f64,
}

fn default_fov() -> f64 {
    180.0
}
fn default_beams() -> u32 {
    181
}
fn default_max_range() -> f64 {
    19.8
}
fn default_mount() -> f64 {
    0.3
}
fn default_laser_noise() -> f64 {
    0.01
}

/// Odometry / INS noise, as random walks per distance driven and angle turned.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometryConfig {
    /// Position error growth, metres per sqrt(metre driven).
    pub translation_sigma_m_per_sqrt_m: f64,
    /// Heading error growth while driving, radians per sqrt(metre driven).
    pub heading_sigma_rad_per_sqrt_m: f64,
    /// Heading error growth while turning, radians per sqrt(radian turned).
    pub rotation_sigma_rad_per_sqrt_rad: f64,
    /// Systematic heading drift, radians per metre driven (gyro bias).
    pub heading_bias_rad_per_m: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        Self {
            translation_sigma_m_per_sqrt_m: 0.01,
            heading_sigma_rad_per_sqrt_m: 0.005,
            rotation_sigma_rad_per_sqrt_rad: 0.01,
            heading_bias_rad_per_m: 0.0,
        }
    }
}
