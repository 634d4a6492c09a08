//! The scan matcher on laser and omnicam scans of a rendered room.

use crate::accuracy::train;
use crate::map_building::{laser_data, omnicam_data};
use mapping::matcher::{MatchOutcome, MatcherConfig, ScanMatcher};
use pose::Pose2;
use rangefinder::{PolarScanner, RangeModel, RangeScan};
use world::{Simulation, parse_scenario};

/// An L-shaped 7 m x 6 m room with a few boxes; the trainer drives a loop inside it.
const ROOM: &str = r#"
[run]
seed = 5
frame_rate_hz = 2.0
[rangefinder]
bins_per_channel = 16
probability_threshold = 0.01
[world]
name = "room"
sky_colour = [90, 90, 95]
[world.floor.material]
colour = [128, 127, 123]
noise_amplitude = 0.08
noise_scale_m = 0.4
[[world.walls]]
points = [[0.0, 0.0], [7.0, 0.0], [7.0, 6.0], [3.0, 6.0], [3.0, 3.5], [0.0, 3.5], [0.0, 0.0]]
height_m = 2.5
material = { colour = [100, 122, 170] }
[[world.objects]]
polygon = [[1.0, 0.0], [1.8, 0.0], [1.8, 0.6], [1.0, 0.6]]
height_m = 1.0
material = { colour = [150, 90, 50] }
[[world.objects]]
polygon = [[5.5, 2.0], [6.2, 2.0], [6.2, 2.7], [5.5, 2.7]]
height_m = 1.2
material = { colour = [40, 120, 60] }
[[robots]]
id = "t"
role = "trainer"
start = { x_m = 1.5, y_m = 1.8, yaw_deg = 0.0 }
route = { waypoints = [[1.5, 1.8], [5.0, 1.8], [5.0, 4.5], [4.0, 4.5], [4.0, 1.2]], speed_m_s = 0.5 }
[robots.camera]
model = { unified = { xi = 0.9, gamma_px = 342.0 } }
width_px = 1024
height_px = 768
viewpoint_height_m = 0.931
rim_beta_deg = 100.0
self_mask_radius_px = 56.0
pixel_noise_sigma = 2.0
[robots.laser]
"#;

struct Room {
    sim: Simulation,
    classifier: rangefinder::FreeSpaceClassifier,
    scanner: PolarScanner,
    model: RangeModel,
}

fn room() -> Room {
    let scenario = parse_scenario(ROOM, "room.toml").expect("room");
    let params = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let frames = sim.frame_count;
    let trained = train(&mut sim, 0, frames, &params).expect("train");
    let g = sim.robots[0].camera().geometry;
    let model = RangeModel::Lookup(trained.lookup);
    let scanner = PolarScanner::new(g, g.packed_stride_bytes(), &model, params.scanner_params()).expect("scanner");
    Room {
        sim,
        classifier: trained.classifier,
        scanner,
        model,
    }
}

fn omnicam_points(room: &mut Room, pose: Pose2) -> Vec<mapping::matcher::WeightedPoint> {
    let g = room.sim.robots[0].camera().geometry;
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let world = &room.sim.world;
    room.sim.robots[0]
        .renderer
        .render(world, pose, 9, &mut frame, g.packed_stride_bytes(), None)
        .expect("render");
    let (mut radii, mut scan) = (Vec::new(), RangeScan::default());
    room.scanner
        .scan(&frame, &room.classifier, &room.model, &mut radii, &mut scan)
        .expect("scan");
    omnicam_data(&scan).points
}

fn laser_points(room: &mut Room, pose: Pose2) -> Vec<mapping::matcher::WeightedPoint> {
    let world = &room.sim.world;
    let scan = room.sim.robots[0].laser.as_mut().expect("laser").scan(world, pose, 3);
    laser_data(&scan).points
}

fn check(
    name: &str,
    first: Vec<mapping::matcher::WeightedPoint>,
    second: Vec<mapping::matcher::WeightedPoint>,
    a: Pose2,
    b: Pose2,
) {
    let mut matcher = ScanMatcher::new(MatcherConfig::default());
    matcher.add(&a, &first);
    // The seed is the first pose: the matcher must find the 0.3 m, 10 degree motion itself.
    match matcher.match_scan(&a, &second) {
        MatchOutcome::Matched {
            pose, inlier_fraction, ..
        } => {
            let err = (pose.x_m - b.x_m).hypot(pose.y_m - b.y_m);
            let yaw_err = (pose.yaw_rad - b.yaw_rad).abs().to_degrees();
            assert!(
                err < 0.05 && yaw_err < 1.0,
                "{name}: {pose:?} vs {b:?} ({err:.3} m, {yaw_err:.2} deg, inliers {inlier_fraction:.2})"
            );
        }
        other => panic!("{name}: expected a match, got {other:?}"),
    }
    let hopeless = Pose2::new(a.x_m + 1.5, a.y_m - 1.0, a.yaw_rad + 1.5);
    let outcome = matcher.match_scan(&hopeless, &second);
    assert!(
        matches!(outcome, MatchOutcome::Poor { .. }),
        "{name}: a hopeless seed gave {outcome:?}"
    );
}

#[test]
fn the_matcher_recovers_a_known_offset_for_laser_and_omnicam_scans() {
    let mut room = room();
    let a = Pose2::new(2.5, 1.8, 0.2);
    let b = Pose2::new(2.8, 1.8, 0.2 + 10f64.to_radians());
    let (pa, pb) = (Pose2::new(a.x_m, a.y_m, a.yaw_rad), Pose2::new(b.x_m, b.y_m, b.yaw_rad));
    let (la, lb) = (laser_points(&mut room, a), laser_points(&mut room, b));
    check("laser", la, lb, pa, pb);
    let (oa, ob) = (omnicam_points(&mut room, a), omnicam_points(&mut room, b));
    assert!(
        oa.len() > 150 && ob.len() > 150,
        "omnicam hits: {} and {}",
        oa.len(),
        ob.len()
    );
    check("omnicam", oa, ob, pa, pb);
}

#[test]
fn automatic_parameters_score_every_candidate_and_pick_the_best_that_calibrates() {
    let mut scenario = parse_scenario(ROOM, "room.toml").expect("room");
    scenario.rangefinder.bins_per_channel = 8;
    scenario.rangefinder.min_obstacle_pixels = 1000;
    let params = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let choice = crate::auto_select::choose(&mut sim, 0, 8, &params).expect("a choice");
    assert_eq!(choice.held_back_frames, 2, "frames 3 and 7 of 0..8");
    // Per space at the configured N and K: the two-class rule where obstacle pixels suffice,
    // else the five one-class thresholds; then the eight other (N, K) pairs for the winner.
    let (n, k) = (params.nonfree_pixels, params.grouped_pixels);
    let first_stage: Vec<_> = choice
        .candidates
        .iter()
        .filter(|c| (c.candidate.nonfree_run, c.candidate.grouped_free) == (n, k))
        .collect();
    for space in &params.auto_colour_spaces {
        let rules: Vec<_> = first_stage
            .iter()
            .filter(|c| c.candidate.colour_space == *space)
            .map(|c| c.candidate.rule)
            .collect();
        let two_class = matches!(rules.as_slice(), [rangefinder::FreeSpaceRule::TwoClass { .. }]);
        let one_class = rules.len() == rangefinder::selection::THETAS.len()
            && rules
                .iter()
                .all(|r| matches!(r, rangefinder::FreeSpaceRule::OneClass { .. }));
        assert!(two_class || one_class, "{space:?}: {rules:?}");
    }
    let second_stage = choice.candidates.len() - first_stage.len();
    assert_eq!(
        second_stage,
        rangefinder::selection::NONFREE_RUNS.len() * rangefinder::selection::GROUPED_FREE.len() - 1
    );
    let scores: Vec<f64> = choice.candidates.iter().filter_map(|c| c.score_m).collect();
    assert!(!scores.is_empty());
    assert!(
        scores.iter().all(|&s| s >= choice.score_m),
        "the chosen score is the lowest"
    );
    assert!(
        choice.score_m < 0.5,
        "the best candidate is within 50 cm on average: {}",
        choice.score_m
    );
    for c in &choice.candidates {
        assert_eq!(c.score_m.is_none(), c.failure.is_some(), "{c:?}");
    }
}

#[test]
fn the_online_learner_learns_a_new_floor_and_forgets_the_old_one() {
    // Trained on the room's bare floor; then the same route over a floor coated green-grey.
    let coated = ROOM.replace("colour = [128, 127, 123]", "colour = [96, 128, 112]");
    let mut bare = Simulation::new(parse_scenario(ROOM, "room.toml").expect("room"));
    let mut params = bare.scenario.rangefinder.clone();
    params.probability_threshold = config::Threshold::Fixed(0.05);
    params.half_life_frames = 2.0;
    let trained = train(&mut bare, 0, 3, &params).expect("train");
    let mut sim = Simulation::new(parse_scenario(&coated, "coated.toml").expect("coated"));
    let camera = *sim.robots[0].camera();
    let g = camera.geometry;
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    // The floors' colours as the camera sees them (lit): the mean of frame 0's floor pixels.
    let mut floor_colour = |sim: &mut Simulation| {
        sim.render_frame(0, 0, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let laser = sim.laser_scan(0, 0).expect("laser");
        let training = rangefinder::TrainingPixels::new(&camera, g.packed_stride_bytes(), 3.8);
        let mut pixels = Vec::new();
        training
            .collect(&frame, &crate::accuracy::laser_view(&laser), 0.1, &mut pixels)
            .expect("pixels");
        let n = pixels.len() as f64;
        let mean = |c: usize| (pixels.iter().map(|p| f64::from(p[c])).sum::<f64>() / n).round() as u8;
        [mean(0), mean(1), mean(2)]
    };
    let (bare_rgb, coated_rgb) = (floor_colour(&mut bare), floor_colour(&mut sim));
    let free = |c: &rangefinder::FreeSpaceClassifier, [r, g, b]: [u8; 3]| c.is_free(r, g, b);
    assert!(
        free(&trained.classifier, bare_rgb) && !free(&trained.classifier, coated_rgb),
        "bare {bare_rgb:?}, coated {coated_rgb:?}"
    );
    let mut learner = crate::accuracy::OnlineLearner::new(&camera, &params, &trained);
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let mut classifier = trained.classifier.clone();
    for k in 0..8 {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let laser = sim.laser_scan(0, k).expect("laser");
        classifier = learner.learn(&frame, &laser).expect("learn");
    }
    assert!(free(&classifier, coated_rgb), "the coating is learned");
    assert!(
        !free(&classifier, bare_rgb),
        "a half-life of 2 frames forgot the bare floor in 8"
    );
}
