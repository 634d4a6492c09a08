//! What moves (issue 33): a robot's body in another's laser and camera, an actor on a looping
//! route, scheduled changes, and the static truth that leaves them out.

use super::{CAMERA, render, scenario_text};
use crate::scene::CastScratch;
use crate::{PixelLabel, Simulation, ground_truth_range, parse_scenario};
use pose::Pose2;

/// Index of the laser beam pointing forward (181 beams over 180 degrees).
const FORWARD_BEAM: usize = 90;

/// The test scenario with a 20 s run, `world_extra`, and `more_robots` after the trainer.
fn sim(world_extra: &str, more_robots: &str) -> Simulation {
    let text = scenario_text(world_extra, "").replace("frame_rate_hz = 1.0", "frame_rate_hz = 1.0\nduration_s = 20.0")
        + more_robots;
    match parse_scenario(&text, "test.toml") {
        Ok(s) => Simulation::new(s),
        Err(e) => panic!("test scenario rejected: {e}"),
    }
}

/// r1, a ranger with a red 0.6 m x 0.4 m body, driving +y from (2, 0) at 0.5 m/s.
fn body_robot() -> String {
    format!(
        r#"
[[robots]]
id = "r1"
role = "ranger"
start = {{ x_m = 2.0, y_m = 0.0, yaw_deg = 90.0 }}
route = {{ waypoints = [[2.0, 0.0], [2.0, 4.0]], speed_m_s = 0.5 }}
{CAMERA}
[robots.body]
footprint = {{ box = {{ length_m = 0.6, width_m = 0.4 }} }}
height_m = 0.8
material = {{ colour = [200, 40, 40] }}
"#
    )
}

fn forward_range(sim: &mut Simulation, frame: u64) -> f64 {
    sim.laser_scan(0, frame).expect("trainer laser").ranges_m[FORWARD_BEAM]
}

#[test]
fn a_robots_body_is_in_the_others_laser_and_camera_where_it_is_then_and_never_in_its_own() {
    let mut sim = sim("", &body_robot());
    // Frame 0: r1's body spans x 1.8..2.2 across r0's forward beam.
    let range = forward_range(&mut sim, 0);
    assert!((range - 1.8).abs() < 1e-6, "laser at frame 0: {range}");
    let (_, labels) = render(&mut sim);
    let camera = *sim.robots[0].camera();
    let label_at = |labels: &[u8], d: f64| {
        let r = camera.radius_of_floor_distance_px(d).expect("visible");
        let [u, v] = camera.geometry.polar_to_image(r, 0.0);
        labels[v as usize * camera.geometry.width_px as usize + u as usize]
    };
    assert_eq!(
        label_at(&labels, 1.85),
        PixelLabel::Obstacle as u8,
        "the body in r0's camera"
    );
    assert_eq!(label_at(&labels, 1.70), PixelLabel::Floor as u8);
    // Frame 3: r1 is at y = 1.5 and r0 at x = 1.0: the beam passes behind it.
    let range = forward_range(&mut sim, 3);
    assert_eq!(
        range,
        sim.robots[0].laser.as_ref().expect("laser").config.max_range_m,
        "{range}"
    );
    // r1 never sees its own body.
    sim.place_movers(1, 0);
    assert_eq!(sim.world.scene.placed_movers().count(), 0);
    sim.place_movers(0, 0);
    assert_eq!(sim.world.scene.placed_movers().count(), 1);
    // Bodies are not in the static world.
    assert!(sim.world.scene.static_obstacles().iter().all(|o| o.name != "r1"));
}

#[test]
fn an_actor_walks_its_looping_route_and_appears_only_after_it_starts() {
    let actor = r#"
[[world.actors]]
name = "walker"
footprint = { circle = { radius_m = 0.25 } }
height_m = 1.7
material = { colour = [30, 30, 200] }
route = { waypoints = [[3.0, -2.0], [3.0, 2.0]], speed_m_s = 1.0, loop = true, start_s = 1.0 }
"#;
    let mut sim = sim(actor, "");
    let max = sim.robots[0].laser.as_ref().expect("laser").config.max_range_m;
    assert_eq!(forward_range(&mut sim, 0), max, "not there before start_s");
    // At t = 3 s it has walked 2 m: at (3, 0), in front of r0 (at x = 1.0 from t = 2 s).
    let at_3 = forward_range(&mut sim, 3);
    assert!((at_3 - 1.75).abs() < 0.02, "at 3 s: {at_3}");
    assert_eq!(forward_range(&mut sim, 4), max, "walked on");
    // The loop: 4 m up, a 1 s turn, 4 m back (9 s), then round again: t = 12 s is t = 3 s.
    let at_12 = forward_range(&mut sim, 12);
    assert!((at_12 - at_3).abs() < 1e-6, "at 12 s: {at_12}");
}

#[test]
fn scheduled_changes_move_remove_and_add_objects_at_their_times() {
    let world = r#"
[[world.objects]]
name = "pallet"
polygon = [[2.0, -0.3], [2.6, -0.3], [2.6, 0.3], [2.0, 0.3]]
height_m = 1.0
material = { colour = [150, 110, 60] }

[[world.objects]]
name = "crate"
polygon = [[4.0, -0.3], [4.6, -0.3], [4.6, 0.3], [4.0, 0.3]]
height_m = 1.0
material = { colour = [60, 150, 60] }

[[world.changes]]
at_s = 4.0
object = "pallet"
action = "move"
offset_m = [0.0, 3.0]

[[world.changes]]
at_s = 6.0
object = "crate"
action = "appear"

[[world.changes]]
at_s = 8.0
object = "crate"
action = "disappear"
"#;
    let mut sim = sim(world, "");
    let max = sim.robots[0].laser.as_ref().expect("laser").config.max_range_m;
    // r0 stands at x = 1.0 from t = 2 s.
    assert!((forward_range(&mut sim, 3) - 1.0).abs() < 1e-6, "the pallet at 3 s");
    assert_eq!(
        forward_range(&mut sim, 5),
        max,
        "moved away at 4 s; the crate not there yet"
    );
    assert!(
        (forward_range(&mut sim, 7) - 3.0).abs() < 1e-6,
        "the crate appeared at 6 s"
    );
    assert_eq!(forward_range(&mut sim, 9), max, "and went at 8 s");
    // Neither is in the static world; both are movers, placed as at the time asked.
    assert!(sim.world.scene.static_obstacles().is_empty());
    let mut scratch = CastScratch::default();
    let mut hits = Vec::new();
    sim.place_movers(0, 5);
    let moved = Pose2::new(1.0, 3.0, 0.0);
    let gt = ground_truth_range(&sim.world, moved, 0.0, 10.0, &mut scratch, &mut hits);
    assert!((gt.expect("the pallet's new place") - 1.0).abs() < 1e-9);
}

#[test]
fn bad_movers_are_refused_with_the_field_that_is_wrong() {
    let cases = [
        (
            "[[world.changes]]\nat_s = 1.0\nobject = \"nothing\"\naction = \"disappear\"\n",
            "world.changes[0].object",
            "no object has this name",
        ),
        (
            "[[world.objects]]\nname = \"box\"\npolygon = [[2.0, 0.0], [3.0, 0.0], [3.0, 1.0]]\nheight_m = 1.0\nmaterial = { colour = [1, 2, 3] }\n[[world.changes]]\nat_s = 1.0\nobject = \"box\"\naction = \"appear\"\n[[world.changes]]\nat_s = 2.0\nobject = \"box\"\naction = \"appear\"\n",
            "world.changes[1].action",
            "already there",
        ),
        (
            "[[world.objects]]\nname = \"box\"\npolygon = [[2.0, 0.0], [3.0, 0.0], [3.0, 1.0]]\nheight_m = 1.0\nmaterial = { colour = [1, 2, 3] }\n[[world.changes]]\nat_s = 1.0\nobject = \"box\"\naction = \"move\"\n",
            "world.changes[0].offset_m",
            "needs offset_m",
        ),
        (
            "[[world.actors]]\nname = \"a\"\nfootprint = { circle = { radius_m = 0.2 } }\nheight_m = 1.7\nmaterial = { colour = [1, 2, 3] }\nroute = { waypoints = [[1.0, 1.0]], speed_m_s = 1.0 }\n",
            "world.actors[0].route.waypoints",
            "at least 2 waypoints",
        ),
        (
            "[[world.actors]]\nname = \"a\"\nfootprint = { circle = { radius_m = -0.2 } }\nheight_m = 1.7\nmaterial = { colour = [1, 2, 3] }\nroute = { waypoints = [[1.0, 1.0], [2.0, 1.0]], speed_m_s = 1.0 }\n",
            "world.actors[0].footprint.circle.radius_m",
            "0.01..=10 m",
        ),
        (
            "[[world.actors]]\nname = \"a\"\nfootprint = { box = { length_m = 1.0, width_m = 1.0 } }\nheight_m = 1.7\nmaterial = { colour = [1, 2, 3] }\nroute = { waypoints = [[1.0, 1.0], [2.0, 1.0]], speed_m_s = 1.0, start_s = 5.0, leave_s = 2.0 }\n",
            "world.actors[0].route.leave_s",
            "after start_s",
        ),
    ];
    for (world, field, why) in cases {
        let text = scenario_text(world, "");
        let msg = match parse_scenario(&text, "bad.toml") {
            Ok(_) => panic!("accepted: {world}"),
            Err(e) => e.to_string(),
        };
        assert!(msg.contains(field) && msg.contains(why), "{field} / {why}: {msg}");
    }
}

/// The clearance between the closest points of two outlines' vertices and edges (0 if they
/// overlap), metres.
fn clearance_m(a: &[crate::Vec2], b: &[crate::Vec2]) -> f64 {
    use crate::geometry::{point_in_polygon, segments_intersect};
    let edges = |p: &[crate::Vec2]| (0..p.len()).map(|i| (p[i], p[(i + 1) % p.len()])).collect::<Vec<_>>();
    let (ea, eb) = (edges(a), edges(b));
    if a.iter().any(|p| point_in_polygon(*p, b))
        || b.iter().any(|p| point_in_polygon(*p, a))
        || ea
            .iter()
            .any(|(p, q)| eb.iter().any(|(r, s)| segments_intersect(*p, *q, *r, *s)))
    {
        return 0.0;
    }
    let point_edge = |p: crate::Vec2, (a, b): (crate::Vec2, crate::Vec2)| {
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        let t = (((p.x - a.x) * dx + (p.y - a.y) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
        (p.x - a.x - t * dx).hypot(p.y - a.y - t * dy)
    };
    let one_way = |pts: &[crate::Vec2], es: &[(crate::Vec2, crate::Vec2)]| {
        pts.iter()
            .flat_map(|p| es.iter().map(|e| point_edge(*p, *e)))
            .fold(f64::INFINITY, f64::min)
    };
    one_way(a, &eb).min(one_way(b, &ea))
}

#[test]
fn the_busy_plants_movers_never_run_through_a_robot_or_each_other() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/fleet_busy.toml");
    let text = std::fs::read_to_string(path).expect("scenarios/fleet_busy.toml");
    let sim = Simulation::new(parse_scenario(&text, path).expect("valid"));
    let end_s = sim.frame_time_s(sim.frame_count - 1);
    let mut closest = f64::INFINITY;
    for k in 0..=(end_s * 10.0) as usize {
        let t = k as f64 / 10.0;
        let outlines = sim
            .world
            .passing_outlines_at(t, |i| sim.robots[i].trajectory.pose_at(t));
        let names: Vec<&str> = (sim.world.movers.iter())
            .filter(|m| m.timeline.pose_at(t, |i| sim.robots[i].trajectory.pose_at(t)).is_some())
            .map(|m| m.name.as_str())
            .collect();
        for i in 0..outlines.len() {
            for j in i + 1..outlines.len() {
                let c = clearance_m(&outlines[i].1, &outlines[j].1);
                assert!(c > 0.2, "at {t:.1} s {} and {} are {c:.2} m apart", names[i], names[j]);
                closest = closest.min(c);
            }
            // Actors (not the robots: their routes are the plant's own) clear the objects.
            if !sim.robots.iter().any(|r| r.config.id == names[i]) {
                for o in sim.world.scene.static_obstacles().iter().filter(|o| o.closed) {
                    let c = clearance_m(&outlines[i].1, &o.points);
                    assert!(c > 0.2, "at {t:.1} s {} and {} are {c:.2} m apart", names[i], o.name);
                }
            }
        }
    }
    assert!(closest.is_finite());
}
