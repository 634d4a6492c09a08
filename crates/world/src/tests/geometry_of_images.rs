//! Rendered frames against the geometry they must show.

use super::{render, scenario};
use crate::{PixelLabel, Simulation};
use omnicam::{BirdsEyeView, MirrorModel, birds_eye_view};
use std::f64::consts::FRAC_PI_2;

#[test]
fn a_floor_marker_renders_at_the_predicted_radius_and_bearing() {
    // A 10 cm red square painted on the floor, centred 2.0 m ahead and 1.0 m to the left.
    let mut sim = Simulation::new(scenario(
        r#"
[[world.floor.regions]]
polygon = [[1.95, 0.95], [2.05, 0.95], [2.05, 1.05], [1.95, 1.05]]
material = { colour = [255, 0, 0] }
"#,
    ));
    let (rgb, _) = render(&mut sim);
    let camera = *sim.robots[0].camera();
    let width = camera.geometry.width_px as usize;
    let (mut sum_u, mut sum_v, mut n) = (0.0, 0.0, 0.0);
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        if px[0] > 200 && px[1] < 60 {
            sum_u += (i % width) as f64 + 0.5;
            sum_v += (i / width) as f64 + 0.5;
            n += 1.0;
        }
    }
    assert!(n > 4.0, "marker not found ({n} pixels)");
    let [pu, pv] = camera.pixel_of_floor_point(2.0, 1.0).expect("visible");
    let (u, v) = (sum_u / n, sum_v / n);
    assert!(
        (u - pu).abs() <= 1.0 && (v - pv).abs() <= 1.0,
        "marker at ({u:.2}, {v:.2}), predicted ({pu:.2}, {pv:.2})"
    );
    // Left of forward: the marker is up and to the left of the centre.
    assert!(u < camera.geometry.centre_px[0] && v < camera.geometry.centre_px[1]);
}

/// Labels along the scanline at robot-frame azimuth `azimuth_rad`, one per pixel of radius.
fn scanline_labels(sim: &Simulation, labels: &[u8], azimuth_rad: f64, max_radius: usize) -> Vec<u8> {
    let g = sim.robots[0].camera().geometry;
    (0..max_radius)
        .map(|r| {
            let [u, v] = g.polar_to_image(r as f64 + 0.5, azimuth_rad);
            labels[v.floor() as usize * g.width_px as usize + u.floor() as usize]
        })
        .collect()
}

/// Radii (pixel index) at which the label changes.
fn transitions(line: &[u8]) -> Vec<(usize, u8, u8)> {
    line.windows(2)
        .enumerate()
        .filter(|(_, w)| w[0] != w[1])
        .map(|(i, w)| (i + 1, w[0], w[1]))
        .collect()
}

#[test]
fn a_low_wall_spans_exactly_its_bottom_and_top_angles() {
    // 0.5 m high wall 2 m ahead: bottom edge at atan(2/h), top edge at atan2(2, h - 0.5); the
    // floor behind it is visible above its top.
    let mut sim = Simulation::new(scenario(
        r#"
[[world.walls]]
points = [[2.0, -3.0], [2.0, 3.0]]
height_m = 0.5
material = { colour = [200, 40, 40] }
"#,
    ));
    let (_, labels) = render(&mut sim);
    let camera = *sim.robots[0].camera();
    let h = camera.viewpoint_height_m;
    let line = scanline_labels(&sim, &labels, 0.0, 384);
    let bottom = camera.model.radius_px((2.0 / h).atan()).expect("r");
    let top = camera.model.radius_px(2.0f64.atan2(h - 0.5)).expect("r");
    let t = transitions(&line);
    let floor = PixelLabel::Floor as u8;
    let obstacle = PixelLabel::Obstacle as u8;
    let rise = t.iter().find(|x| x.1 == floor && x.2 == obstacle).expect("wall bottom");
    let fall = t.iter().find(|x| x.1 == obstacle && x.2 == floor).expect("wall top");
    assert!(
        (rise.0 as f64 - bottom).abs() <= 1.0,
        "bottom at {} px, geometry says {bottom:.2}",
        rise.0
    );
    assert!(
        (fall.0 as f64 - top).abs() <= 1.0,
        "top at {} px, geometry says {top:.2}",
        fall.0
    );
}

#[test]
fn a_tall_wall_rises_above_the_horizon_to_its_top_then_sky() {
    // 1.2 m wall 3 m to the left: top edge above the horizon at 90 deg + atan((1.2 - h) / 3).
    let mut sim = Simulation::new(scenario(
        r#"
[[world.walls]]
points = [[-5.0, 3.0], [5.0, 3.0]]
height_m = 1.2
material = { colour = [40, 40, 200] }
"#,
    ));
    let (_, labels) = render(&mut sim);
    let camera = *sim.robots[0].camera();
    let h = camera.viewpoint_height_m;
    let line = scanline_labels(&sim, &labels, FRAC_PI_2, camera.geometry.rim_radius_px as usize);
    let bottom = camera.model.radius_px((3.0 / h).atan()).expect("r");
    let top = camera.model.radius_px(FRAC_PI_2 + ((1.2 - h) / 3.0).atan()).expect("r");
    let horizon = camera.model.radius_px(FRAC_PI_2).expect("r");
    assert!(top > horizon, "the top must be above the horizon");
    let t = transitions(&line);
    let rise = t
        .iter()
        .find(|x| x.2 == PixelLabel::Obstacle as u8)
        .expect("wall bottom");
    let fall = t
        .iter()
        .find(|x| x.1 == PixelLabel::Obstacle as u8 && x.2 == PixelLabel::Sky as u8)
        .expect("wall top");
    assert!(
        (rise.0 as f64 - bottom).abs() <= 1.0,
        "bottom at {} px, geometry says {bottom:.2}",
        rise.0
    );
    assert!(
        (fall.0 as f64 - top).abs() <= 1.0,
        "top at {} px, geometry says {top:.2}",
        fall.0
    );
}

#[test]
fn self_mask_and_outside_of_the_rim_are_dark() {
    let mut sim = Simulation::new(scenario(""));
    let (rgb, labels) = render(&mut sim);
    let g = sim.robots[0].camera().geometry;
    let w = g.width_px as usize;
    let centre = (g.centre_px[1] as usize) * w + g.centre_px[0] as usize;
    assert_eq!(labels[centre], PixelLabel::SelfMask as u8);
    assert!(rgb[centre * 3] < 50);
    // The top-left corner is outside the rim (463 px) of a 1024x768 image centred at (512, 384).
    assert_eq!(labels[0], PixelLabel::Outside as u8);
    assert_eq!(&rgb[0..3], &[0, 0, 0]);
    // Floor shows the floor colour exactly (full ambient light, no noise).
    let floor_pixel = centre + 150;
    assert_eq!(labels[floor_pixel], PixelLabel::Floor as u8);
    assert_eq!(&rgb[floor_pixel * 3..floor_pixel * 3 + 3], &[100, 100, 100]);
}

#[test]
fn birds_eye_view_of_a_painted_grid_has_straight_evenly_spaced_lines() {
    // White lines 4 cm wide every 0.5 m across the forward axis (x = const).
    let mut regions = String::new();
    for k in -5..=5 {
        let x = 0.5 * f64::from(k);
        regions.push_str(&format!(
            "[[world.floor.regions]]\npolygon = [[{}, -4.0], [{}, -4.0], [{}, 4.0], [{}, 4.0]]\nmaterial = {{ colour = [255, 255, 255] }}\n",
            x - 0.02,
            x + 0.02,
            x + 0.02,
            x - 0.02
        ));
    }
    let mut sim = Simulation::new(scenario(&regions));
    let (rgb, _) = render(&mut sim);
    let camera = *sim.robots[0].camera();
    let view = BirdsEyeView {
        size_px: 300,
        metres_per_px: 0.02,
    };
    let mut out = vec![0u8; 300 * 300 * 3];
    birds_eye_view(&camera, &rgb, camera.geometry.packed_stride_bytes(), view, &mut out).expect("bev");
    // Lines of constant x are rows of the view (forward is up). Measure line centres in several
    // columns away from the self-mask.
    let mut per_column = Vec::new();
    for col in [40usize, 80, 220, 260] {
        let bright: Vec<usize> = (0..300).filter(|&row| out[(row * 300 + col) * 3] > 178).collect();
        let mut centres = Vec::new();
        let mut run: Vec<usize> = Vec::new();
        for &row in &bright {
            if run.last().is_some_and(|&last| row != last + 1) {
                centres.push(run.iter().sum::<usize>() as f64 / run.len() as f64);
                run.clear();
            }
            run.push(row);
        }
        if !run.is_empty() {
            centres.push(run.iter().sum::<usize>() as f64 / run.len() as f64);
        }
        per_column.push(centres);
    }
    let spacing_px = 0.5 / 0.02;
    for centres in &per_column {
        assert_eq!(centres.len(), 11, "expected 11 lines in a column: {centres:?}");
        for pair in centres.windows(2) {
            let gap = pair[1] - pair[0];
            assert!(
                (gap - spacing_px).abs() <= 1.0,
                "line spacing {gap:.2} px, expected {spacing_px} ({centres:?})"
            );
        }
    }
    // Straight: the same line sits on the same row in every column.
    for centres in &per_column[1..] {
        for (a, b) in centres.iter().zip(&per_column[0]) {
            assert!((a - b).abs() <= 1.0, "line bends: row {a:.2} vs {b:.2}");
        }
    }
}

#[test]
fn the_renderer_writes_every_byte_of_its_frame() {
    // The frame publisher hands the renderer a shared-memory loan holding an older frame's
    // bytes (transport `shm_bytes`): a byte it skipped would leak that frame. Two buffers
    // that start different must end equal, for the shipped fleet (2x2 supersampling) and
    // the test rig.
    for text in [
        include_str!("../../../../scenarios/fleet.toml").to_owned(),
        super::scenario_text("", ""),
    ] {
        let mut sim = Simulation::new(crate::parse_scenario(&text, "test").expect("scenario"));
        let g = sim.robots[0].camera().geometry;
        let stride = g.packed_stride_bytes();
        let mut a = vec![0xAA; g.packed_frame_bytes()];
        let mut b = vec![0x55; g.packed_frame_bytes()];
        sim.render_frame(0, 3, &mut a, stride, None).expect("render");
        sim.render_frame(0, 3, &mut b, stride, None).expect("render");
        assert!(a == b, "a byte the renderer did not write keeps what was there before");
    }
}

/// The mean colour of the floor pixels of robot 0's frame `k`.
fn floor_colour(sim: &mut Simulation, k: u64) -> [f64; 3] {
    let g = sim.robots[0].camera().geometry;
    let mut rgb = vec![0u8; g.packed_frame_bytes()];
    let mut labels = vec![0u8; g.pixel_count()];
    sim.render_frame(0, k, &mut rgb, g.packed_stride_bytes(), Some(&mut labels))
        .expect("render");
    let mut sum = [0.0; 3];
    let mut n = 0.0;
    for (px, &label) in rgb.chunks_exact(3).zip(&labels) {
        if label == crate::PixelLabel::Floor as u8 {
            for c in 0..3 {
                sum[c] += f64::from(px[c]);
            }
            n += 1.0;
        }
    }
    sum.map(|s| s / n)
}

/// Issue 30: a camera whose real colours are not the declared ones renders through its true
/// response (the declared one stays what the services see), and a drifting camera's colours
/// move with time.
#[test]
fn a_camera_renders_through_its_true_response_and_drifts_over_time() {
    let parse = |extra: &str| crate::parse_scenario(&super::scenario_text("", extra), "test.toml").expect("scenario");
    let mut faithful = Simulation::new(parse(""));
    let warm = parse("true_colour_response = { white_balance = [1.2, 1.0, 0.8] }");
    assert!(
        warm.robots[0].camera.colour_response.is_neutral(),
        "the declared response stays"
    );
    let mut warm = Simulation::new(warm);
    let drifting = parse("colour_drift = { exposure_amplitude = 0.3, period_s = 4.0 }");
    let mut drifting = Simulation::new(drifting);
    let near = |a: [f64; 3], b: [f64; 3]| (0..3).all(|c| (a[c] - b[c]).abs() < 1.5);
    // The floor is grey 100 under full ambient light.
    assert!(near(floor_colour(&mut faithful, 0), [100.0; 3]));
    assert!(near(floor_colour(&mut warm, 0), [120.0, 100.0, 80.0]));
    // 1 frame a second: frame 0 at the swing's middle, frame 1 at its top, frame 3 at its foot.
    assert!(near(floor_colour(&mut drifting, 0), [100.0; 3]));
    assert!(near(floor_colour(&mut drifting, 1), [130.0; 3]));
    assert!(near(floor_colour(&mut drifting, 3), [70.0; 3]));
}
