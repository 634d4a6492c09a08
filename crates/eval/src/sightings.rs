//! What the fleet's mapping sensors could see of a changed object's places after its change
//! (issue 33: "a moved pallet leaves the map within two passes of a robot that can see its old
//! place"): for each point of an outline, the frames in which some robot had it in range, in
//! its field of view and in line of sight, from the robots' true poses with every mover where
//! it stood then; and how many passes that made. A robot maps with its laser if it has one
//! (its range and field of view), else with its omnicam's rangefinder (its maximum range, all
//! round). The line of sight is the laser's where the laser maps (transparent and low things
//! let it through), and stops at anything entered otherwise.

use world::geometry::Vec2;
use world::looks::LaserBehaviour;
use world::scene::CastScratch;
use world::{SimWorld, Simulation};

/// A point is seen once it was in view in at least this many frames.
pub const MIN_FRAMES: u32 = 2;

/// A robot is on a pass while it sees at least this share of the outline's points; a gap of
/// up to [`PASS_GAP_FRAMES`] frames does not end the pass.
pub const PASS_SHARE: f64 = 0.1;

/// See [`PASS_SHARE`].
pub const PASS_GAP_FRAMES: u64 = 2;

/// Points nearer a robot than this are under its body, metres.
const MIN_RANGE_M: f64 = 0.3;

/// How far short of or past the point the line of sight may end and still reach it, metres
/// (the point is a boundary cell's centre, up to 3.5 cm off the face).
const REACH_TOLERANCE_M: f64 = 0.1;

/// What was seen of an outline's points.
#[derive(Debug, Clone, PartialEq)]
pub struct Sightings {
    /// Per point: seen in at least [`MIN_FRAMES`] frames.
    pub seen: Vec<bool>,
    /// Passes of any robot that saw at least [`PASS_SHARE`] of the points.
    pub passes: u32,
}

/// How a robot maps: range, field of view, and whether through a laser's eyes.
#[derive(Debug, Clone, Copy)]
struct Sensor {
    max_range_m: f64,
    half_fov_rad: f64,
    laser: Option<f64>,
}

fn sensor_of(sim: &Simulation, index: usize) -> Sensor {
    match &sim.robots[index].config.laser {
        Some(l) => Sensor {
            max_range_m: l.max_range_m,
            half_fov_rad: 0.5 * l.fov_deg.to_radians(),
            laser: Some(l.mount_height_m),
        },
        None => Sensor {
            max_range_m: sim.scenario.rangefinder.max_range_m,
            half_fov_rad: std::f64::consts::PI,
            laser: None,
        },
    }
}

/// The sightings of `points` (world metres) from `from_s` to the end of the run. `surface`:
/// the points are a face that stands there (seen where the line of sight ends at it); else a
/// place that stands empty (seen where the line of sight passes it).
pub fn sightings(sim: &Simulation, points: &[(f64, f64)], from_s: f64, surface: bool) -> Sightings {
    let mut frames_seen = vec![0u32; points.len()];
    let mut passes = 0;
    if points.is_empty() {
        return Sightings {
            seen: Vec::new(),
            passes,
        };
    }
    let mut world: SimWorld = sim.world.clone();
    let mut scratch = CastScratch::default();
    let mut hits = Vec::new();
    let first = (from_s * sim.scenario.run.frame_rate_hz).ceil().max(0.0) as u64;
    for index in 0..sim.robots.len() {
        let sensor = sensor_of(sim, index);
        let mut last_on: Option<u64> = None;
        for frame in first..sim.frame_count {
            let t_s = sim.frame_time_s(frame);
            world.place_movers(t_s, |i| sim.robots[i].trajectory.pose_at(t_s), Some(index));
            let pose = sim.true_pose(index, frame);
            let origin = Vec2::new(pose.x_m, pose.y_m);
            let mut seen_now = 0usize;
            for (k, &(x, y)) in points.iter().enumerate() {
                let to = Vec2::new(x, y) - origin;
                let d = to.norm();
                if !(MIN_RANGE_M..=sensor.max_range_m).contains(&d) {
                    continue;
                }
                let bearing = (to.y.atan2(to.x) - pose.yaw_rad + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                if bearing.abs() > sensor.half_fov_rad {
                    continue;
                }
                let obstacles = &world.scene.obstacles;
                let mut blocked_at_m = f64::INFINITY;
                world.scene.cast(
                    origin,
                    to.scale(1.0 / d),
                    d + REACH_TOLERANCE_M,
                    &mut scratch,
                    &mut hits,
                    |hit| {
                        let o = &obstacles[hit.obstacle as usize];
                        let stops = hit.entering
                            && match sensor.laser {
                                Some(mount_m) => {
                                    o.height_m > mount_m && !matches!(o.laser, LaserBehaviour::Transparent)
                                }
                                None => true,
                            };
                        if stops {
                            blocked_at_m = hit.s_m;
                        }
                        stops
                    },
                );
                let visible = if surface {
                    (blocked_at_m - d).abs() <= REACH_TOLERANCE_M
                } else {
                    blocked_at_m >= d - REACH_TOLERANCE_M
                };
                if visible {
                    frames_seen[k] += 1;
                    seen_now += 1;
                }
            }
            if seen_now as f64 >= PASS_SHARE * points.len() as f64 && seen_now > 0 {
                if last_on.is_none_or(|at| frame > at + PASS_GAP_FRAMES + 1) {
                    passes += 1;
                }
                last_on = Some(frame);
            }
        }
    }
    Sightings {
        seen: frames_seen.iter().map(|&n| n >= MIN_FRAMES).collect(),
        passes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use world::parse_scenario;

    const ROOM: &str = include_str!("../../../tests/data/small_room.toml");

    /// The small room with its first box taken away at 1 s.
    fn room_with_a_box_taken_away() -> Simulation {
        let text = ROOM.replacen(
            "[[world.objects]]\npolygon = [[3.0, 0.2]",
            "[[world.objects]]\nname = \"box\"\npolygon = [[3.0, 0.2]",
            1,
        ) + "\n[[world.changes]]\nat_s = 1.0\nobject = \"box\"\naction = \"disappear\"\n";
        assert_ne!(text, ROOM);
        Simulation::new(parse_scenario(&text, "room.toml").expect("room"))
    }

    /// Points every 5 cm along a polygon's edges.
    fn along(polygon: &[(f64, f64)]) -> Vec<(f64, f64)> {
        let mut points = Vec::new();
        for w in polygon.windows(2) {
            let ((x0, y0), (x1, y1)) = (w[0], w[1]);
            let n = ((x1 - x0).hypot(y1 - y0) / 0.05).round() as usize;
            points.extend((0..n).map(|k| {
                let f = k as f64 / n as f64;
                (x0 + f * (x1 - x0), y0 + f * (y1 - y0))
            }));
        }
        points
    }

    #[test]
    fn the_place_a_box_left_is_seen_from_the_route_and_what_is_behind_a_wall_never() {
        let sim = room_with_a_box_taken_away();
        // The box's north face, seen through from t1's route along y = 2.5 (its laser looks
        // ahead, east, and south over it).
        let old_place = along(&[(3.0, 1.0), (4.0, 1.0)]);
        let s = sightings(&sim, &old_place, 1.0, false);
        let seen = s.seen.iter().filter(|v| **v).count();
        assert!(seen * 10 >= old_place.len() * 8, "{seen} of {} seen", old_place.len());
        assert!(s.passes >= 1, "{s:?}");
        // Outside the room, behind its south wall: never.
        let behind = along(&[(3.0, -0.5), (4.0, -0.5)]);
        let s = sightings(&sim, &behind, 1.0, false);
        assert!(s.seen.iter().all(|v| !v) && s.passes == 0, "{s:?}");
        // The other box's south face stands: seen as a surface, its hidden north face not.
        let south = along(&[(5.0, 4.4), (6.0, 4.4)]);
        // (its corners lie on the faces in view too)
        let north = along(&[(5.15, 5.2), (5.85, 5.2)]);
        let s_south = sightings(&sim, &south, 1.0, true);
        let s_north = sightings(&sim, &north, 1.0, true);
        assert!(
            s_south.seen.iter().filter(|v| **v).count() * 2 >= south.len(),
            "{s_south:?}"
        );
        assert!(s_north.seen.iter().all(|v| !v), "{s_north:?}");
    }
}
