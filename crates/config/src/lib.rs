//! The configuration of a fleet and its robots, apart from any simulated world: the fleet's
//! settings (`[fleet]`), the rangefinder parameters (`[rangefinder]`) and each robot's rig
//! (`[[robots]]`: id, role, camera, laser, odometry noise). A service on a real robot starts
//! from such a file; a simulation scenario (`world`) is this configuration plus a world and a
//! route per robot, checked by the same functions. Errors name the file, line and field.
//! Pure: no I/O (callers read files and pass text in).

mod load;
mod rig;
mod schema;
mod threshold;
pub mod toml_check;

pub use load::{
    check_camera, check_config, check_fleet, check_rangefinder, check_robot, check_robot_list, parse_config,
};
pub use rig::{camera_model_id, camera_of};
pub use schema::{
    CameraConfig, Config, Decision, FleetConfig, LaserConfig, Localisation, OdometryConfig, Pacing, Protocol,
    RangefinderConfig, RobotConfig, Role,
};
pub use threshold::{TABLE_1_THETA, Threshold};
pub use toml_check::{ConfigError, parse_checked};

#[cfg(test)]
mod tests;
