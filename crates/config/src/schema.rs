//! The configuration model (TOML) of a fleet and its robots, with no world: what a service on a
//! real robot needs. Every field is documented in `deploy/README.md` (and, as part of a
//! simulation scenario, in `scenarios/README.md`). Parsing and validation live in
//! [`crate::load`].

use crate::threshold::Threshold;
use omnicam::CameraModel;
use serde::Deserialize;

/// A fleet's configuration: its settings, the rangefinder parameters and its robots' rigs.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Fleet settings.
    #[serde(default)]
    pub fleet: FleetConfig,
    /// Rangefinder parameters (paper Table 1).
    #[serde(default)]
    pub rangefinder: RangefinderConfig,
    /// The robots, in file order.
    pub robots: Vec<RobotConfig>,
    /// The nominal frame rate of the run's simulated cameras, frames/s (a scenario's `[run]
    /// frame_rate_hz`; not in a fleet configuration file: `None`). Where known, learners time
    /// their learning frames by frame number at this rate (a lock-step run's stamps are wall
    /// clock, compressed or stretched by the host), else by the frames' stamps (see
    /// `service_cores::learning_clock`).
    #[serde(skip)]
    pub camera_frame_rate_hz: Option<f64>,
}

impl Config {
    /// The robot with this id.
    pub fn robot(&self, id: &str) -> Option<&RobotConfig> {
        self.robots.iter().find(|r| r.id == id)
    }
}

/// One robot's rig: what it is and what it carries.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Unique id (letters, digits, `_`, `-`).
    pub id: String,
    /// Trainer or ranger.
    pub role: Role,
    /// The omnicam.
    pub camera: CameraConfig,
    /// The laser (trainers only; a ranger with a laser is rejected).
    #[serde(default)]
    pub laser: Option<LaserConfig>,
    /// Odometry / INS noise.
    #[serde(default)]
    pub odometry: OdometryConfig,
}

/// How the aggregator places each robot's scans in the common frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Localisation {
    /// The simulator's ground-truth pose (dead reckoning on ground truth).
    GroundTruth,
    /// The odometry / INS pose alone.
    Odometry,
    /// Scan-to-map matching seeded by the odometry increment, each robot against its own map.
    ScanMatching,
    /// Every robot matches against the laser robots' scans (wherever they cover
    /// its view) and its own, through its sensor's robust kernel, and fuses each match with its
    /// odometry by their covariances (directions a scan cannot observe follow the odometry).
    /// Needs no ground truth.
    CooperativeScanMatching,
    /// The default: cooperative scan matching with a pose-graph back end per robot: submaps of its scans,
    /// loop closures where it revisits a place or re-enters the laser robots' map, checked by
    /// the graph; the maps are redrawn (beside the merging) from the corrected poses. Needs no
    /// ground truth.
    PoseGraph,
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
    /// Learning frames the trainer trains on before it publishes its first histogram. Every
    /// count of frames a learner keeps counts learning frames: at most two a second (every
    /// frame at 2 frames/s, every fifth at 10; `service_cores::learning_clock`), so it means
    /// the same time at any frame rate from 2 up.
    pub warmup_frames: u32,
    /// With automatic parameters: after this many frames (0: off; else at least 4; off too
    /// unless fewer than `warmup_frames`) the trainer runs the selection on them (colour space
    /// and rule; the false-positive filter is the strictest candidate until the full selection
    /// tunes it) and publishes that provisional model and its calibration, so the camera robots
    /// scan from near their start; the selection on all `warmup_frames` frames replaces it.
    pub provisional_frames: u32,
    /// Learning frames of calibration samples (after the warm-up) before the trainer fits and
    /// publishes its camera's calibration. Samples are kept in 0.1 m distance bins over the
    /// scanner's band, refreshed, never dropped for age (`rangefinder::calibration_bins`).
    pub calibration_frames: u32,
    /// After the first fit, the trainer re-fits (version + 1) when the bins say one is due —
    /// the covered band grew, the table in use disagrees with the newest samples, or half the
    /// samples are newer than it — and at least this many learning frames after the last fit
    /// (0: fits once).
    pub recalibrate_every_frames: u32,
    /// Every pose the aggregator merges lies within ±this of the fleet frame's origin in x and
    /// y, metres: it bounds the maps one scan can grow (a site larger than 200 m × 200 m sets
    /// it larger; every map then may grow to that size).
    pub area_half_extent_m: f64,
    /// The fastest a robot moves, m/s: a scan farther from the robot's last merged scan than
    /// this speed (plus `max_step_m`) allows is refused as implausible.
    pub max_speed_m_s: f64,
    /// What one scan may be farther from the robot's last merged one beyond the speed, metres
    /// (a lock-step simulation stamps frames faster than real time).
    pub max_step_m: f64,
    /// Latest a scan's stamp may be after the aggregator's clock, seconds (clock skew between
    /// hosts; a later stamp is refused).
    pub max_clock_skew_s: f64,
    /// The aggregator compacts its scan log into a snapshot every this many merged scans, so
    /// that a restart replays at most about this many (10..=1000000).
    pub compact_every_scans: u32,
}

impl Default for FleetConfig {
    fn default() -> Self {
        Self {
            name: "fleet".into(),
            localisation: Localisation::PoseGraph,
            pacing: Pacing::LockStep,
            map_write_period_s: 5.0,
            map_update_period_s: 1.0,
            full_histogram_every: 10,
            warmup_frames: 6,
            provisional_frames: 4,
            calibration_frames: 6,
            recalibrate_every_frames: 20,
            area_half_extent_m: 100.0,
            max_speed_m_s: 3.0,
            max_step_m: 2.0,
            max_clock_skew_s: 10.0,
            compact_every_scans: 1000,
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
    /// Histogram probability threshold θ ("Probabilitythreshold"): a number, or `"auto"` (the
    /// default): the trainer chooses the colour space (unless `colour_space` pins one), the
    /// rule, θ, N and K by agreement with its laser on held-back frames.
    pub probability_threshold: Threshold,
    /// How a colour is judged free: the paper's one-class rule (`P ≥ θ`) or the two-class
    /// (Bayes) rule against an obstacle histogram.
    pub decision: Decision,
    /// Two-class rule: the prior odds of an obstacle (a colour is free where its floor
    /// likelihood is at least this times its obstacle likelihood).
    pub obstacle_prior_ratio: f64,
    /// Two-class rule: fewer obstacle pixels than this and the one-class rule is used (and the
    /// report says so).
    pub min_obstacle_pixels: u64,
    /// The accuracy experiment's protocol: `paper` (train on the first `training_fraction` of
    /// the frames, then test) or `online` (keep learning: each frame is scanned with the model
    /// learned from the frames before it). Experiments only.
    pub protocol: Protocol,
    /// Forgetting: the histograms' half-life in frames (0: never forget); the fleet's trainer
    /// (learning frames, two a second: see `warmup_frames`) and the `online` protocol.
    pub half_life_frames: f64,
    /// Self-supervision (rangers): also learn from the floor the robot itself drove over (see
    /// `rangefinder::self_supervision`).
    pub self_supervised: bool,
    /// Self-supervision: most of the fused floor histogram the robot's own counts may make up.
    pub self_supervision_max_share: f64,
    /// Self-supervision: only footprints at least this far back along the path, metres.
    pub self_supervision_min_age_m: f64,
    /// Self-supervision: the local histogram's half-life, learning frames (two a second, see
    /// `warmup_frames`; 0: never forget).
    pub self_supervision_half_life_frames: f64,
    /// Self-supervision: a footprint pixel is learned only if the fused model accepts it with θ
    /// (or the prior odds) times this; 0 learns every footprint pixel.
    pub self_supervision_accept_factor: f64,
    /// Competence (issue 30): the share of the floor a ranger just drove over that its model
    /// calls free. Below this a scan's hits go out untrusted (free space, no walls) and
    /// self-supervision's guard opens (every footprint pixel is learned); 0: never.
    pub competence_threshold: f64,
    /// Self-supervision: the robot's footprint radius, metres.
    pub footprint_radius_m: f64,
    /// Rangers map their camera's colours to the trainer camera's with both cameras'
    /// `colour_response` before classifying (nothing to do when they are equal).
    pub colour_transfer: bool,
    /// Rangers estimate their camera's colour response (per-channel gains) from the floor they
    /// drive over, on top of the declared transfer (see `rangefinder::response_estimate`). Off
    /// by default until it is shown on more worlds: in the small test world a faithful camera
    /// took gains on its tenth frame.
    pub estimate_colour_response: bool,
    /// Rangers also learn their camera's colours from the fleet's map (issue 30): pixels over
    /// confidently free cells as floor, pixels over occupied cells' faces as obstacle, from
    /// their map pose (the aggregator's pose corrections). Needs `self_supervised`.
    pub map_teaching: bool,
    /// Map teaching: a cell teaches once its class has held while the ranger drove this far,
    /// metres (its own recent scans cannot make a label; a cell that changed recently teaches
    /// nothing). Metres of its own path, not seconds: frames carry wall-clock stamps, which a
    /// lock-step run compresses.
    pub map_teaching_settled_m: f64,
    /// Map teaching: one square metre of the map teaches at most this many pixels within the
    /// place budget's half-life (2 m driven).
    pub map_teaching_place_cap_pixels: f64,
    /// Map teaching: a frame is labelled at most once per this much driving, metres.
    pub map_teaching_every_m: f64,
    /// `"auto"` without a pinned `colour_space`: the spaces searched (c1c2c3 is left out by
    /// default: its maps were measured worse than HSV's at an equal held-back score).
    pub auto_colour_spaces: Vec<rangefinder::ColourSpace>,
    /// `"auto"`: the held-back frames are also judged with their pixels scaled by these
    /// factors (light that changes; see `rangefinder::selection`).
    pub auto_light_factors: Vec<f64>,
    /// Outlier rejection distance R, metres ("Rejectiondistance").
    pub rejection_distance_m: f64,
    /// The colour space of the histogram's bins (`rgb`, the paper's; `chromaticity`, `hsv`,
    /// `c1c2c3`; see `rangefinder::colour`). Unset: RGB with a fixed θ, every space with
    /// `"auto"`.
    pub colour_space: Option<rangefinder::ColourSpace>,
    /// Colour histogram bins per colour axis (a power of two, 2..=256; 2..=64 outside RGB).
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
            probability_threshold: Threshold::Auto,
            decision: Decision::OneClass,
            obstacle_prior_ratio: 1.0,
            min_obstacle_pixels: 5000,
            protocol: Protocol::Paper,
            half_life_frames: 40.0,
            self_supervised: true,
            self_supervision_max_share: 0.3,
            self_supervision_min_age_m: 0.6,
            self_supervision_half_life_frames: 20.0,
            self_supervision_accept_factor: 0.5,
            competence_threshold: 0.5,
            footprint_radius_m: 0.2,
            colour_transfer: true,
            estimate_colour_response: false,
            map_teaching: true,
            map_teaching_settled_m: 3.0,
            map_teaching_place_cap_pixels: 3000.0,
            map_teaching_every_m: 0.5,
            auto_light_factors: vec![1.0, 0.7, 1.3],
            auto_colour_spaces: vec![
                rangefinder::ColourSpace::Rgb,
                rangefinder::ColourSpace::Chromaticity,
                rangefinder::ColourSpace::Hsv,
            ],
            rejection_distance_m: 1.25,
            colour_space: None,
            bins_per_channel: 8,
            max_range_m: 3.8,
            min_range_m: 0.3,
            training_margin_m: 0.1,
            training_fraction: 0.3,
        }
    }
}

/// The accuracy experiment's protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// Train on the first frames, then test (the paper's; comparable with its tables).
    Paper,
    /// Learning never stops: every frame is scanned with the model of the frames before it.
    Online,
}

/// How the rangefinder decides that a colour is free floor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Decision {
    /// The paper's rule: free where the floor histogram's share is at least θ (eq. 5).
    OneClass,
    /// Free where the floor likelihood beats the obstacle likelihood (pixels behind the laser's
    /// returns) by the prior odds.
    TwoClass,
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
    /// The camera's colour response (gain, white balance, gamma; default neutral): the
    /// simulator renders through it, and a ranger maps its colours to the trainer's camera's
    /// with it (see `omnicam::ColourResponse`).
    #[serde(default)]
    pub colour_response: omnicam::ColourResponse,
    /// Simulation only: the response the camera really has, when it is not the declared
    /// `colour_response` (a camera whose sheet is wrong or was never measured). The simulator
    /// renders through this one; the services only know `colour_response`. Default: the
    /// declared one.
    #[serde(default)]
    pub true_colour_response: Option<omnicam::ColourResponse>,
    /// Simulation only: automatic exposure and white balance drifting over the run around the
    /// true response (`omnicam::ColourDrift`). Default: none.
    #[serde(default)]
    pub colour_drift: Option<omnicam::ColourDrift>,
    /// Gaussian pixel noise, standard deviation in 8-bit levels, 0..=64.
    #[serde(default)]
    pub pixel_noise_sigma: f64,
    /// Supersampling factor per axis, 1..=4 (1 = off).
    #[serde(default = "one")]
    pub supersampling: u32,
    /// With `supersampling = 2`: shade two diagonal samples of each pixel and the other two
    /// only where those two meet different surfaces (an edge); off: all four everywhere.
    #[serde(default)]
    pub adaptive_supersampling: bool,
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
