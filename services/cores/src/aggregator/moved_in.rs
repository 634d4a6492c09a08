//! What moved in (issue 33): a scan's points that land where the robot's own map saw the floor
//! free and nothing stand — a person, a forklift, another robot — or on another robot of the
//! fleet where its own estimate puts it, are left out of matching and of the maps that are
//! matched against, and their hits enter the maps tentatively.

use super::Track;
use mapping::matcher::WeightedPoint;
use mapping::{BeamKind, OccupancyGrid, ScanData};
use pose::Pose2;

/// Log-odds at or below which a cell was seen free (three passes and more, nothing held).
const SEEN_FREE_LOG_ODDS: f32 = -1.2;

/// A scan point is left out of matching only if nothing stood within this many cells of where
/// the robot's predicted pose puts it (0.15 m: more than the prediction from the last estimate
/// errs between two scans, so a wall's points are kept; less than a person's step).
const MOVED_IN_RADIUS_CELLS: i64 = 3;

/// The share of those cells that must have been seen free (a far beam's rays cross only some).
const SEEN_FREE_SHARE: f64 = 0.25;

/// Another robot's body reaches this far from its estimated position, metres (the fleet's
/// bases are ~0.55 × 0.45 m: half the diagonal and a margin for its pose error).
const ROBOT_BODY_RADIUS_M: f64 = 0.45;

/// Another robot's estimated position is carried to a scan's time at its last speed for at
/// most this long; a robot not heard for longer is not placed, seconds.
const OTHER_ROBOT_HORIZON_S: f64 = 2.0;

/// How far off that carried position may be per second carried, metres.
const CARRY_SLACK_M_PER_S: f64 = 0.5;

/// Where the other robots of the fleet stand at `stamp_ns` by their own estimates (their
/// last pose carried at their last speed), each with the radius around it that is their body:
/// a robot seen by another is not a landmark (issue 33). Robots not heard within
/// [`OTHER_ROBOT_HORIZON_S`] of the stamp are left out.
pub(super) fn other_robots<'a>(
    tracks: impl Iterator<Item = (&'a String, &'a Track)>,
    robot: &str,
    stamp_ns: u64,
) -> Vec<(f64, f64, f64)> {
    let mut out = Vec::new();
    for (id, track) in tracks {
        let (poses, stamps) = (track.trajectory.poses(), track.trajectory.stamps_ns());
        let (Some(last), Some(&at_ns)) = (poses.last(), stamps.last()) else {
            continue;
        };
        let dt_s = (stamp_ns as f64 - at_ns as f64) * 1e-9;
        if id == robot || dt_s.abs() > OTHER_ROBOT_HORIZON_S {
            continue;
        }
        // Its speed from its last two poses (none: standing).
        let velocity = match (poses.len().checked_sub(2), stamps.len().checked_sub(2)) {
            (Some(i), Some(j)) if at_ns > stamps[j] => {
                let span_s = (at_ns - stamps[j]) as f64 * 1e-9;
                ((last.x_m - poses[i].x_m) / span_s, (last.y_m - poses[i].y_m) / span_s)
            }
            _ => (0.0, 0.0),
        };
        let carry_s = dt_s.max(0.0);
        out.push((
            last.x_m + velocity.0 * carry_s,
            last.y_m + velocity.1 * carry_s,
            ROBOT_BODY_RADIUS_M + CARRY_SLACK_M_PER_S * dt_s.abs(),
        ));
    }
    out
}

/// Leaves out of a scan's points (robot frame) those that the robot's predicted pose (its last
/// estimate moved by its odometry since) puts where its own map saw the floor free and nothing
/// stand: a person, a forklift or another robot that moved in (issue 33). They are not matched
/// and never join a map that is matched against; their beams go into the maps as tentative hits
/// (`BeamKind::TentativeHit`). So are those within `others` (x, y, radius: the other robots,
/// [`other_robots`]). The robot's own map changes only with its own merges, and the others'
/// estimates are those merged before: the same scans in the same order leave out the same
/// points (a replay localises as a serial merge did). Returns how many were left out: those
/// on another robot, and the others (on floor seen free).
pub(super) fn leave_out(track: &Track, odometry: Pose2, others: &[(f64, f64, f64)], data: &mut ScanData) -> (u64, u64) {
    // Its first scan is placed at its odometry (as the localisers place it).
    let predicted = match (track.trajectory.last(), track.last_odometry) {
        (Some(last), Some((last_odometry, _))) => last.compose(&last_odometry.between(&odometry)),
        _ => odometry,
    };
    let on_a_robot = |x_m: f64, y_m: f64| {
        let (x, y) = predicted.apply(x_m, y_m);
        others.iter().any(|&(rx, ry, radius)| (x - rx).hypot(y - ry) <= radius)
    };
    let on_free_floor = |x_m: f64, y_m: f64| {
        let (x, y) = predicted.apply(x_m, y_m);
        (track.grid).moved_in_at(x, y, MOVED_IN_RADIUS_CELLS, SEEN_FREE_LOG_ODDS, SEEN_FREE_SHARE)
    };
    let moved_in = |x_m: f64, y_m: f64| on_a_robot(x_m, y_m) || on_free_floor(x_m, y_m);
    let before = data.points.len();
    let on_robots = data.points.iter().filter(|p| on_a_robot(p.x_m, p.y_m)).count();
    data.points.retain(|p| !moved_in(p.x_m, p.y_m));
    // Its hits enter the maps tentatively: what passes never becomes a wall.
    for beam in data.beams.iter_mut().filter(|b| b.kind == BeamKind::Hit) {
        let (s, c) = beam.bearing_rad.sin_cos();
        if moved_in(beam.range_m * c, beam.range_m * s) {
            beam.kind = BeamKind::TentativeHit;
        }
    }
    let left_out = before - data.points.len();
    (on_robots as u64, (left_out - on_robots) as u64)
}

/// `points` (robot frame, at `pose`) without those `grid` holds as moved in (within 0.1 m), and
/// how many those were: a laser's points checked once more at its final pose before they join
/// the reference every other robot matches against.
pub(super) fn static_points(
    grid: &OccupancyGrid,
    pose: &Pose2,
    points: Vec<WeightedPoint>,
) -> (Vec<WeightedPoint>, u64) {
    let before = points.len();
    let kept: Vec<WeightedPoint> = points
        .into_iter()
        .filter(|p| {
            let (x, y) = pose.apply(p.x_m, p.y_m);
            !grid.moved_in_at(x, y, 2, SEEN_FREE_LOG_ODDS, SEEN_FREE_SHARE)
        })
        .collect();
    let moved_in = (before - kept.len()) as u64;
    (kept, moved_in)
}
