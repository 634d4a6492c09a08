//! Map teaching (issue 30, deliverable 1) on rendered frames: a camera whose colours its
//! configuration does not declare learns them from a map of the room.

use crate::aggregator::TILE_CELLS;
use crate::ranger::map_labels::MapLabelSettings;
use crate::tests::{ROOM, hit_ranges, trained_room};
use proto::{FrameHeader, MapTile, MapUpdate, PoseCorrection};
use world::{Simulation, parse_scenario};

/// The small room's map as the aggregator would publish it once every robot had mapped it:
/// walls and boxes occupied (log-odds 4), the floor inside free (−3).
fn room_map() -> MapUpdate {
    let res = 0.05;
    let boxes = [((3.0, 0.2), (4.0, 1.0)), ((5.0, 4.4), (6.0, 5.2))];
    let q4 = |x: f64, y: f64| -> i8 {
        let on_wall = [x.abs(), (x - 8.0).abs(), y.abs(), (y - 6.0).abs()]
            .iter()
            .any(|d| *d < 0.08)
            && (-0.1..=8.1).contains(&x)
            && (-0.1..=6.1).contains(&y);
        let in_box = boxes
            .iter()
            .any(|((x0, y0), (x1, y1))| (*x0..=*x1).contains(&x) && (*y0..=*y1).contains(&y));
        if on_wall || in_box {
            64
        } else if (0.0..8.0).contains(&x) && (0.0..6.0).contains(&y) {
            -48
        } else {
            0
        }
    };
    let mut tiles = Vec::new();
    for ty in -1..2 {
        for tx in -1..3 {
            let (x0, y0) = (tx * TILE_CELLS, ty * TILE_CELLS);
            let mut cells = Vec::new();
            for cy in y0..y0 + TILE_CELLS {
                for cx in x0..x0 + TILE_CELLS {
                    cells.push(q4((cx as f64 + 0.5) * res, (cy as f64 + 0.5) * res));
                }
            }
            tiles.push(MapTile {
                x0_cell: x0,
                y0_cell: y0,
                width: TILE_CELLS as u32,
                height: TILE_CELLS as u32,
                log_odds_q4: cells,
            });
        }
    }
    MapUpdate {
        fleet: "f".into(),
        seq: 1,
        resolution_m: res,
        tiles,
    }
}

/// The aggregator's correction for the frame `header`, which has the robot where its odometry
/// says (odometry = map).
fn where_it_is(header: &FrameHeader) -> PoseCorrection {
    PoseCorrection {
        fleet: "f".into(),
        robot_id: "r1".into(),
        seq: 1,
        frame_seq: header.seq,
        stamp_ns: header.stamp_ns,
        odometry_pose: header.odometry_pose,
        map_pose: header.odometry_pose,
    }
}

#[test]
fn the_map_teaches_an_undeclared_warm_camera_its_own_floor() {
    let (inputs, mut neutral_sim) = trained_room(4);
    // A strong warm cast the configuration does not declare.
    let warm_text = ROOM.replacen(
        "pixel_noise_sigma = 2.0",
        "pixel_noise_sigma = 2.0\ncolour_response = { gain = 1.2, white_balance = [1.3, 1.0, 0.7], gamma = 1.0 }",
        1,
    );
    let mut warm_sim = Simulation::new(parse_scenario(&warm_text, "warm.toml").expect("warm"));
    let g = warm_sim.robots[0].camera().geometry;
    let r = inputs.rangefinder.clone();
    let mut reference = inputs.ranger(g);
    let mut footprint_only = inputs.self_supervised(g, &r);
    let mut taught = inputs.self_supervised(g, &r);
    let labels = MapLabelSettings {
        settled_m: 0.0,
        ..MapLabelSettings::default()
    };
    taught.enable_map_teaching(labels, Default::default(), 0.2);
    let map = room_map();
    taught.offer_map_update(&map).expect("the room's map");
    let (mut frame, mut warm) = (vec![0u8; g.packed_frame_bytes()], vec![0u8; g.packed_frame_bytes()]);
    let (mut agree_footprint, mut agree_taught, mut lines) = (0usize, 0usize, 0usize);
    let frames = warm_sim.frame_count.min(24);
    for k in 0..frames {
        neutral_sim
            .render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        warm_sim
            .render_frame(0, k, &mut warm, g.packed_stride_bytes(), None)
            .expect("render");
        let pose = warm_sim.true_pose(0, k);
        let mut header = FrameHeader::rgb8("r1", k, (k + 1) * 500_000_000, g.width_px, g.height_px);
        header.odometry_pose = [pose.x_m, pose.y_m, pose.yaw_rad];
        let want = hit_ranges(&reference.scan_frame(&header, &frame).expect("scan").expect("a scan"));
        let got_f = hit_ranges(
            &footprint_only
                .scan_frame(&header, &warm)
                .expect("scan")
                .expect("a scan"),
        );
        let got_t = hit_ranges(&taught.scan_frame(&header, &warm).expect("scan").expect("a scan"));
        if k == 0 {
            assert!(taught.offer_pose_correction(&where_it_is(&header)).expect("taken"));
        }
        if k < frames / 2 {
            continue;
        }
        let same = |a: f32, b: f32| (a.is_nan() && b.is_nan()) || (a - b).abs() < 0.15;
        for i in 0..want.len() {
            lines += 1;
            agree_footprint += usize::from(same(want[i], got_f[i]));
            agree_taught += usize::from(same(want[i], got_t[i]));
        }
    }
    let counts = taught.map_teaching_counts().expect("on");
    assert!(counts.floor_pixels > 10_000, "{counts:?}");
    assert!(counts.obstacle_pixels > 1_000, "{counts:?}");
    let (f, t) = (
        agree_footprint as f64 / lines as f64,
        agree_taught as f64 / lines as f64,
    );
    println!("scanlines agreeing with the faithful camera: footprint only {f:.3}, map-taught {t:.3}; {counts:?}");
    // Measured: footprint only 0.661 (the cast makes the walls look like the trainer's floor,
    // and its one-class model has no obstacle class), map-taught 0.978.
    assert!(
        t > 0.9,
        "the map-taught warm camera agrees with the faithful one on {t:.3} of its scanlines"
    );
    assert!(
        t > f + 0.1,
        "map teaching beats the footprint alone: {t:.3} against {f:.3}"
    );
}

#[test]
fn no_teaching_before_a_map_pose_or_from_an_unsettled_map() {
    let (inputs, mut sim) = trained_room(4);
    let g = sim.robots[0].camera().geometry;
    let r = inputs.rangefinder.clone();
    let mut no_pose = inputs.self_supervised(g, &r);
    let mut unsettled = inputs.self_supervised(g, &r);
    no_pose.enable_map_teaching(
        MapLabelSettings {
            settled_m: 0.0,
            ..MapLabelSettings::default()
        },
        Default::default(),
        0.0,
    );
    unsettled.enable_map_teaching(MapLabelSettings::default(), Default::default(), 0.0);
    let map = room_map();
    no_pose.offer_map_update(&map).expect("map");
    unsettled.offer_map_update(&map).expect("map");
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    for k in 0..6u64 {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let pose = sim.true_pose(0, k);
        let mut header = FrameHeader::rgb8("r1", k, (k + 1) * 500_000_000, g.width_px, g.height_px);
        header.odometry_pose = [pose.x_m, pose.y_m, pose.yaw_rad];
        no_pose.scan_frame(&header, &frame).expect("scan");
        unsettled.scan_frame(&header, &frame).expect("scan");
        if k == 0 {
            unsettled.offer_pose_correction(&where_it_is(&header)).expect("taken");
        }
    }
    let (a, b) = (
        no_pose.map_teaching_counts().expect("on"),
        unsettled.map_teaching_counts().expect("on"),
    );
    assert_eq!(
        (a.floor_pixels, a.obstacle_pixels),
        (0, 0),
        "no map pose, nothing taught: {a:?}"
    );
    // ~1.5 m of driving against 3 m to settle.
    assert_eq!(
        (b.floor_pixels, b.obstacle_pixels),
        (0, 0),
        "a map just received teaches nothing: {b:?}"
    );
    assert!(b.frames_taught > 0, "its frames were labelled: {b:?}");
}

#[test]
fn a_person_walking_beside_the_ranger_is_not_taught_as_floor() {
    let (inputs, _) = trained_room(4);
    // A person in a blue jacket (the outer wall's hue) walks ahead of the robot, 0.8 m to its
    // left, on floor the map holds free.
    let actor = "[[world.actors]]\nname = \"walker\"\nfootprint = { circle = { radius_m = 0.25 } }\nheight_m = 1.7\n\
                 material = { colour = [52, 70, 118], noise_amplitude = 0.08, noise_scale_m = 0.1 }\n\
                 route = { waypoints = [[2.5, 3.3], [6.5, 3.3]], speed_m_s = 0.5 }\n\n[[robots]]";
    let text = ROOM.replacen("[[robots]]", actor, 1);
    let mut sim = Simulation::new(parse_scenario(&text, "walker.toml").expect("walker room"));
    let g = sim.robots[0].camera().geometry;
    let r = inputs.rangefinder.clone();
    let labels = MapLabelSettings {
        settled_m: 0.0,
        ..MapLabelSettings::default()
    };
    let unguarded_settings = rangefinder::map_teaching::MapTeachingSettings {
        mover_width_m: 0.0,
        ..Default::default()
    };
    let mut guarded = inputs.self_supervised(g, &r);
    let mut unguarded = inputs.self_supervised(g, &r);
    guarded.enable_map_teaching(labels, Default::default(), 0.2);
    unguarded.enable_map_teaching(labels, unguarded_settings, 0.2);
    let map = room_map();
    let bluish = |p: &&[u8; 3]| i32::from(p[2]) > i32::from(p[0]) + 30 && i32::from(p[2]) > i32::from(p[1]) + 20;
    let (mut blue, mut floor) = ([0usize; 2], [0usize; 2]);
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    for k in 0..sim.frame_count.min(16) {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let pose = sim.true_pose(0, k);
        let mut header = FrameHeader::rgb8("r1", k, (k + 1) * 500_000_000, g.width_px, g.height_px);
        header.odometry_pose = [pose.x_m, pose.y_m, pose.yaw_rad];
        for (i, ranger) in [&mut guarded, &mut unguarded].into_iter().enumerate() {
            let before = ranger.map_teaching_counts().expect("on").frames_taught;
            ranger.offer_map_update(&map).expect("the room's map");
            ranger.scan_frame(&header, &frame).expect("scan");
            if k == 0 {
                assert!(ranger.offer_pose_correction(&where_it_is(&header)).expect("taken"));
            }
            if ranger.map_teaching_counts().expect("on").frames_taught > before {
                let taught = ranger.last_labelled().expect("on");
                blue[i] += taught.floor.iter().filter(bluish).count();
                floor[i] += taught.floor.len();
            }
        }
    }
    let (g_counts, u_counts) = (
        guarded.map_teaching_counts().expect("on"),
        unguarded.map_teaching_counts().expect("on"),
    );
    println!(
        "blue floor pixels guarded {} / unguarded {}; floor {} / {}; {g_counts:?}",
        blue[0], blue[1], floor[0], floor[1]
    );
    assert!(
        blue[1] > 100,
        "without the guard the person is taught as floor: {}",
        blue[1]
    );
    assert!(
        blue[0] * 10 <= blue[1],
        "the guard leaves out the person: {} against {} blue floor pixels",
        blue[0],
        blue[1]
    );
    assert!(g_counts.mover_beams_cut > 0, "{g_counts:?}");
    assert_eq!(u_counts.mover_beams_cut, 0);
    // Measured: 74 against 1594 blue floor pixels, floor 33 061 against 34 897, 167 beams
    // cut; in the room without the walker the guard cuts 2 beams and 7 of 34 897 pixels.
    assert!(
        floor[0] * 10 >= floor[1] * 8,
        "the guard costs little of the floor: {} against {}",
        floor[0],
        floor[1]
    );
}
