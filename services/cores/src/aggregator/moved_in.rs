//! What moved in (issue 33): a scan's points that land where the robot's own map saw the floor
//! free and nothing stand — a person, a forklift, another robot — are left out of matching and
//! of the maps that are matched against, and their hits enter the maps tentatively.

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

/// Leaves out of a scan's points (robot frame) those that the robot's predicted pose (its last
/// estimate moved by its odometry since) puts where its own map saw the floor free and nothing
/// stand: a person, a forklift or another robot that moved in (issue 33). They are not matched
/// and never join a map that is matched against; their beams go into the maps as tentative hits
/// (`BeamKind::TentativeHit`). The robot's own map only, which changes only with its own
/// merges: the same scans in the same order leave out the same points (a replay localises as
/// the live merge did). Returns how many were left out.
pub(super) fn leave_out(track: &Track, odometry: Pose2, data: &mut ScanData) -> u64 {
    let (Some(last), Some((last_odometry, _))) = (track.trajectory.last(), track.last_odometry) else {
        return 0;
    };
    let predicted = last.compose(&last_odometry.between(&odometry));
    let moved_in = |x_m: f64, y_m: f64| {
        let (x, y) = predicted.apply(x_m, y_m);
        track
            .grid
            .moved_in_at(x, y, MOVED_IN_RADIUS_CELLS, SEEN_FREE_LOG_ODDS, SEEN_FREE_SHARE)
    };
    let before = data.points.len();
    data.points.retain(|p| !moved_in(p.x_m, p.y_m));
    // Its hits enter the maps tentatively: what passes never becomes a wall.
    for beam in data.beams.iter_mut().filter(|b| b.kind == BeamKind::Hit) {
        let (s, c) = beam.bearing_rad.sin_cos();
        if moved_in(beam.range_m * c, beam.range_m * s) {
            beam.kind = BeamKind::TentativeHit;
        }
    }
    (before - data.points.len()) as u64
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
