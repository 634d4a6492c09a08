//! Tests of the simulator on real rendered frames.

mod geometry_of_images;
mod lasers;
mod movers;
mod scenario_errors;

use crate::{Scenario, Simulation, parse_scenario};

/// Camera section shared by the tests: the OmniP2DX rig without noise.
pub const CAMERA: &str = r#"
[robots.camera]
model = { unified = { xi = 0.9, gamma_px = 342.0 } }
width_px = 1024
height_px = 768
viewpoint_height_m = 0.931
rim_beta_deg = 100.0
self_mask_radius_px = 56.0
"#;

/// A scenario: uniform grey floor, full ambient light (colours render exactly), one trainer at
/// the origin facing +x with a noiseless laser, plus `world_extra` (walls, objects, regions).
pub fn scenario_text(world_extra: &str, robot_extra: &str) -> String {
    format!(
        r#"
[run]
seed = 1
frame_rate_hz = 1.0

[world]
name = "test"
sky_colour = [200, 220, 255]

[world.lighting]
ambient = 1.0
diffuse = 0.0

[world.floor]
texel_m = 0.005

[world.floor.material]
colour = [100, 100, 100]

{world_extra}

[[robots]]
id = "r0"
role = "trainer"
start = {{ x_m = 0.0, y_m = 0.0, yaw_deg = 0.0 }}
route = {{ waypoints = [[0.0, 0.0], [1.0, 0.0]], speed_m_s = 0.5 }}
{CAMERA}
{robot_extra}
[robots.laser]
range_noise_sigma_m = 0.0
"#
    )
}

pub fn scenario(world_extra: &str) -> Scenario {
    match parse_scenario(&scenario_text(world_extra, ""), "test.toml") {
        Ok(s) => s,
        Err(err) => panic!("test scenario rejected: {err}"),
    }
}

/// Renders frame 0 of robot 0, returning (rgb, labels).
pub fn render(sim: &mut Simulation) -> (Vec<u8>, Vec<u8>) {
    let g = sim.robots[0].camera().geometry;
    let mut rgb = vec![0u8; g.packed_frame_bytes()];
    let mut labels = vec![0u8; g.pixel_count()];
    sim.render_frame(0, 0, &mut rgb, g.packed_stride_bytes(), Some(&mut labels))
        .expect("render");
    (rgb, labels)
}
