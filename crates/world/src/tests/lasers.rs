//! The laser's opaque / transparent / porous semantics, mount height, and determinism.

use super::{render, scenario};
use crate::scenario::Scenario;
use crate::scene::CastScratch;
use crate::{PixelLabel, Simulation, ground_truth_range};
use omnicam::MirrorModel;
use pose::Pose2;

/// Index of the laser beam pointing forward (181 beams over 180 degrees).
const FORWARD_BEAM: usize = 90;

fn label_at_floor_distance(sim: &Simulation, labels: &[u8], distance_m: f64) -> u8 {
    let camera = sim.robots[0].camera();
    let r = camera.radius_of_floor_distance_px(distance_m).expect("visible");
    let [u, v] = camera.geometry.polar_to_image(r, 0.0);
    labels[v as usize * camera.geometry.width_px as usize + u as usize]
}

#[test]
fn a_low_box_is_seen_by_the_camera_but_not_by_a_laser_mounted_above_it() {
    let mut sim = Simulation::new(scenario(
        r#"
[[world.objects]]
polygon = [[1.5, -0.2], [1.8, -0.2], [1.8, 0.2], [1.5, 0.2]]
height_m = 0.15
material = { colour = [150, 90, 40] }

[[world.walls]]
points = [[4.0, -5.0], [4.0, 5.0]]
height_m = 2.0
material = { colour = [60, 60, 160] }
"#,
    ));
    let scan = sim.laser_scan(0, 0).expect("trainer has a laser");
    assert!(
        (scan.ranges_m[FORWARD_BEAM] - 4.0).abs() < 1e-6,
        "laser saw {}",
        scan.ranges_m[FORWARD_BEAM]
    );
    let (_, labels) = render(&mut sim);
    // Just beyond the box's near face the camera sees the box, before it the floor.
    assert_eq!(label_at_floor_distance(&sim, &labels, 1.55), PixelLabel::Obstacle as u8);
    assert_eq!(label_at_floor_distance(&sim, &labels, 1.40), PixelLabel::Floor as u8);
    // The perfect floor-boundary sensor sees the box.
    let mut scratch = CastScratch::default();
    let mut hits = Vec::new();
    let gt = ground_truth_range(&sim.world, Pose2::default(), 0.0, 10.0, &mut scratch, &mut hits);
    assert!((gt.expect("boundary") - 1.5).abs() < 1e-9);
}

#[test]
fn a_transparent_cabinet_is_in_the_image_but_not_in_the_laser_scan() {
    let mut sim = Simulation::new(scenario(
        r#"
[[world.objects]]
polygon = [[2.0, -0.5], [2.5, -0.5], [2.5, 0.5], [2.0, 0.5]]
height_m = 1.8
material = { colour = [40, 60, 120] }
laser = "transparent"
"#,
    ));
    let scan = sim.laser_scan(0, 0).expect("laser");
    assert_eq!(
        scan.ranges_m[FORWARD_BEAM], scan.max_range_m,
        "the laser must look through"
    );
    let (rgb, labels) = render(&mut sim);
    assert_eq!(label_at_floor_distance(&sim, &labels, 2.1), PixelLabel::Obstacle as u8);
    let camera = sim.robots[0].camera();
    let r = camera
        .model
        .radius_px((2.1f64 / camera.viewpoint_height_m).atan())
        .expect("r");
    let [u, v] = camera.geometry.polar_to_image(r, 0.0);
    let i = (v as usize * camera.geometry.width_px as usize + u as usize) * 3;
    assert_eq!(&rgb[i..i + 3], &[40, 60, 120], "the cabinet's face colour");
}

fn porous_wall(pass_probability: f64) -> Scenario {
    scenario(&format!(
        r#"
[[world.walls]]
points = [[3.0, -20.0], [3.0, 20.0]]
height_m = 1.5
material = {{ colour = [60, 100, 40] }}
laser = {{ porous = {{ pass_probability = {pass_probability} }} }}
"#
    ))
}

#[test]
fn a_porous_hedge_passes_the_configured_fraction_of_beams() {
    let p = 0.3;
    let mut sim = Simulation::new(porous_wall(p));
    let (mut crossings, mut passed) = (0u32, 0u32);
    for seed in 0..40 {
        let world = &sim.world;
        let scan = sim.robots[0]
            .laser
            .as_mut()
            .expect("laser")
            .scan(world, Pose2::default(), seed);
        for (i, &range) in scan.ranges_m.iter().enumerate() {
            let bearing = scan.bearing_rad(i);
            // Beams that reach x = 3 within the wall's extent (|y| <= 20).
            if bearing.cos() > 0.0 && (3.0 * bearing.tan()).abs() < 19.0 && 3.0 / bearing.cos() < scan.max_range_m {
                crossings += 1;
                if range == scan.max_range_m {
                    passed += 1;
                } else {
                    assert!(
                        (range * bearing.cos() - 3.0).abs() < 1e-6,
                        "a stopped beam ends on the hedge"
                    );
                }
            }
        }
    }
    let n = f64::from(crossings);
    let expected = n * p;
    let sigma = (n * p * (1.0 - p)).sqrt();
    assert!(crossings > 2000, "{crossings} crossings");
    assert!(
        (f64::from(passed) - expected).abs() < 4.0 * sigma,
        "{passed} of {crossings} beams passed; expected {expected:.0} ± {:.0}",
        4.0 * sigma
    );
}

#[test]
fn same_seed_same_bytes_other_seed_other_noise() {
    let noisy = |seed: u64| {
        let mut s = porous_wall(0.5);
        s.run.seed = seed;
        s.robots[0].camera.pixel_noise_sigma = 3.0;
        s.robots[0].camera.width_px = 320;
        s.robots[0].camera.height_px = 240;
        s.robots[0].camera.model = omnicam::CameraModel::Unified(omnicam::UnifiedModel {
            xi: 0.9,
            gamma_px: 110.0,
        });
        s.robots[0].camera.self_mask_radius_px = 18.0;
        if let Some(l) = s.robots[0].laser.as_mut() {
            l.range_noise_sigma_m = 0.02;
        }
        let mut sim = Simulation::new(s);
        let (rgb, labels) = render(&mut sim);
        let scan = sim.laser_scan(0, 0).expect("laser");
        (rgb, labels, scan.ranges_m)
    };
    let a = noisy(7);
    let b = noisy(7);
    assert!(a.0 == b.0, "same seed, different frame bytes");
    assert_eq!(a.2, b.2, "same seed, different laser scan");
    let c = noisy(8);
    assert!(a.0 != c.0, "different seed, identical frame noise");
    assert_eq!(a.1, c.1, "labels do not depend on noise");
    assert_ne!(a.2, c.2, "different seed, identical laser noise");
}

#[test]
fn a_thing_in_view_changes_only_the_beams_it_stops() {
    // The same seed with and without a box 2 m ahead, in a gap between two walls (beams
    // through the gap meet nothing without it): every beam that misses the box reads the
    // same, noise and all (a busy world and the static one compare beam for beam).
    let wall = r#"
[[world.walls]]
points = [[4.0, -20.0], [4.0, -1.0]]
height_m = 2.0
material = { colour = [60, 60, 160] }

[[world.walls]]
points = [[4.0, 1.0], [4.0, 20.0]]
height_m = 2.0
material = { colour = [60, 60, 160] }
"#;
    let boxed = format!(
        "{wall}\n[[world.objects]]\npolygon = [[2.0, -0.3], [2.4, -0.3], [2.4, 0.3], [2.0, 0.3]]\nheight_m = 1.0\nmaterial = {{ colour = [150, 90, 40] }}\n"
    );
    let noisy = |world: &str| {
        let text = super::scenario_text(world, "").replace("range_noise_sigma_m = 0.0", "range_noise_sigma_m = 0.01");
        Simulation::new(crate::parse_scenario(&text, "test.toml").expect("scenario"))
            .laser_scan(0, 0)
            .expect("laser")
    };
    let (plain, with_box) = (noisy(wall), noisy(&boxed));
    let (mut same, mut stopped) = (0, 0);
    for (a, b) in plain.ranges_m.iter().zip(&with_box.ranges_m) {
        if (b - 2.0).abs() < 0.2 {
            stopped += 1;
        } else {
            assert_eq!(a, b, "a beam that misses the box");
            same += 1;
        }
    }
    assert!(stopped >= 10 && same > 100, "{stopped} stopped, {same} the same");
}
