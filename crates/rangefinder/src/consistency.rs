//! Camera hits that stay put in the world (issue 30, deliverable 5).
//!
//! The trainer judges and calibrates the camera against its laser, and a laser is wrong where
//! it sees through what the camera sees: a hedge, a glass pane, a low pallet below its plane.
//! There a true camera hit pairs with a laser range far beyond it: the calibration learns a
//! wrong distance, and the automatic choice scores the hit as an invention. What tells such a
//! hit from a colour mistake is the world: a boundary that is there is seen at the same world
//! point from other places along the route; a misread pixel moves with the robot. Given each
//! frame's pose (the odometry over a warm-up drifts centimetres), a hit is **world-consistent**
//! when at least [`ConsistencySettings::min_agreeing_views`] frames taken elsewhere put a hit
//! at the same point, and no more of them look through that point to a boundary beyond it.

use crate::{LaserScanView, LookupTable, scanline_of};
use pose::Pose2;

/// How a hit is checked against the other views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConsistencySettings {
    /// Only views at least this far from the one checked count (another viewpoint, not the
    /// same pixels again), metres.
    pub min_baseline_m: f64,
    /// Views that put a hit at the same point needed, at least.
    pub min_agreeing_views: usize,
    /// Two hits are at the same point within `tolerance_m + tolerance_per_m · distance`
    /// (along the ray; the table used to place them errs more with distance).
    pub tolerance_m: f64,
    /// See `tolerance_m`.
    pub tolerance_per_m: f64,
    /// Hits are placed and looked for within this band of distances, metres.
    pub min_range_m: f64,
    /// See `min_range_m`.
    pub max_range_m: f64,
}

impl ConsistencySettings {
    /// Over the band `min_range_m..=max_range_m`: views 0.3 m apart, two agreeing, 10 cm + 8 %.
    pub fn over(min_range_m: f64, max_range_m: f64) -> Self {
        Self {
            min_baseline_m: 0.3,
            min_agreeing_views: 2,
            tolerance_m: 0.10,
            tolerance_per_m: 0.08,
            min_range_m,
            max_range_m,
        }
    }

    fn tolerance_at(&self, distance_m: f64) -> f64 {
        self.tolerance_m + self.tolerance_per_m * distance_m
    }
}

/// One frame's hits: where it was taken and each scanline's hit distance (robot frame,
/// metres; scanline `s` at bearing `2π s / n` counter-clockwise from forward, as
/// [`scanline_of`] counts them), `None` where the scanline has no hit.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewedHits {
    /// The frame's pose (odometry is enough).
    pub pose: Pose2,
    /// Per scanline.
    pub hit_m: Vec<Option<f64>>,
}

/// For each view and scanline: whether its hit is world-consistent (module docs); `false`
/// where there is no hit.
pub fn world_consistent(views: &[ViewedHits], settings: &ConsistencySettings) -> Vec<Vec<bool>> {
    (0..views.len()).map(|k| consistent_in(views, k, settings)).collect()
}

/// [`world_consistent`] for view `k` alone (a trainer checks its newest frame against the
/// frames before it).
pub fn consistent_in(views: &[ViewedHits], k: usize, settings: &ConsistencySettings) -> Vec<bool> {
    let view = &views[k];
    let n = view.hit_m.len();
    (0..n)
        .map(|s| {
            let Some(d) = view.hit_m[s] else { return false };
            if !(settings.min_range_m..=settings.max_range_m).contains(&d) {
                return false;
            }
            let bearing = std::f64::consts::TAU * s as f64 / n as f64;
            let point = view.pose.apply(d * bearing.cos(), d * bearing.sin());
            let (agree, disagree) = votes(views, k, point, settings);
            agree >= settings.min_agreeing_views && agree >= disagree
        })
        .collect()
}

/// For each scanline of one view: whether its hit is world-consistent (`consistent`, from
/// [`world_consistent`]) and the laser of the same instant sees through it (its nearest beam
/// reads more than `margin_m` beyond the hit). Such a scanline is neither a calibration sample
/// nor judged against the laser: there the laser is the one that is wrong.
pub fn seen_through(consistent: &[bool], hit_m: &[Option<f64>], laser: &LaserScanView<'_>, margin_m: f64) -> Vec<bool> {
    let n = hit_m.len();
    (0..n)
        .map(|s| {
            let (Some(true), Some(Some(d))) = (consistent.get(s), hit_m.get(s)) else {
                return false;
            };
            let bearing = std::f64::consts::TAU * s as f64 / n as f64;
            let bearing = if bearing > std::f64::consts::PI {
                bearing - std::f64::consts::TAU
            } else {
                bearing
            };
            laser.nearest_range(bearing).is_some_and(|range| range > d + margin_m)
        })
        .collect()
}

/// For every frame (its pose, its laser, its hit radii per scanline): which scanlines' hits
/// are world-consistent and seen through by the laser ([`seen_through`]), the hits placed
/// with `place` (the mirror's own model: the calibration being checked is not known yet).
pub fn seen_through_frames(
    frames: &[(Pose2, LaserScanView<'_>)],
    radii: &[Vec<Option<f64>>],
    place: &LookupTable,
    settings: &ConsistencySettings,
    margin_m: f64,
) -> Vec<Vec<bool>> {
    let views: Vec<ViewedHits> = (frames.iter().zip(radii))
        .map(|((pose, _), radii)| ViewedHits {
            pose: *pose,
            hit_m: radii.iter().map(|r| r.map(|r| place.distance_m(r))).collect(),
        })
        .collect();
    let consistent = world_consistent(&views, settings);
    (views.iter().zip(&consistent).zip(frames))
        .map(|((view, consistent), (_, laser))| seen_through(consistent, &view.hit_m, laser, margin_m))
        .collect()
}

/// Clears the hits `marked` (from [`seen_through_frames`]) out of one frame's radii.
pub fn drop_marked(radii: &mut [Option<f64>], marked: &[bool]) {
    for (r, &m) in radii.iter_mut().zip(marked) {
        r.take_if(|_| m);
    }
}

/// Of the views far enough from view `k`: how many put a hit at `point` (world frame), and how
/// many see past it (a hit farther along the same ray).
fn votes(views: &[ViewedHits], k: usize, point: (f64, f64), settings: &ConsistencySettings) -> (usize, usize) {
    let origin = &views[k].pose;
    let (mut agree, mut disagree) = (0, 0);
    for (j, other) in views.iter().enumerate() {
        let baseline = (other.pose.x_m - origin.x_m).hypot(other.pose.y_m - origin.y_m);
        if j == k || baseline < settings.min_baseline_m || other.hit_m.is_empty() {
            continue;
        }
        let seen_from = other.pose.between(&Pose2::new(point.0, point.1, 0.0));
        let (x, y) = (seen_from.x_m, seen_from.y_m);
        let distance = x.hypot(y);
        if !(settings.min_range_m..=settings.max_range_m).contains(&distance) {
            continue;
        }
        let line = scanline_of(y.atan2(x), other.hit_m.len());
        let Some(seen) = other.hit_m[line] else { continue };
        let tolerance = settings.tolerance_at(distance);
        if (seen - distance).abs() <= tolerance {
            agree += 1;
        } else if seen > distance + tolerance {
            disagree += 1;
        }
    }
    (agree, disagree)
}

#[cfg(test)]
mod tests {
    use super::*;

    const LINES: usize = 360;

    /// The hits of a robot at `pose` in a world with one wall along x = 2 (y in −1..1), a
    /// boundary at `phantom_m` straight ahead if given (a colour mistake that moves with it).
    fn view(pose: Pose2, phantom_m: Option<f64>) -> ViewedHits {
        let hit_m = (0..LINES)
            .map(|s| {
                let bearing = std::f64::consts::TAU * s as f64 / LINES as f64 + pose.yaw_rad;
                if let (0, Some(d)) = (s, phantom_m) {
                    return Some(d);
                }
                let (c, sn) = (bearing.cos(), bearing.sin());
                if c <= 1e-9 {
                    return None;
                }
                let t = (2.0 - pose.x_m) / c;
                let y = pose.y_m + t * sn;
                (t > 0.0 && (-1.0..=1.0).contains(&y)).then_some(t)
            })
            .collect();
        ViewedHits { pose, hit_m }
    }

    fn route() -> Vec<Pose2> {
        (0..8)
            .map(|i| Pose2::new(-1.0 + 0.15 * f64::from(i), -0.6 + 0.15 * f64::from(i), 0.0))
            .collect()
    }

    #[test]
    fn a_wall_seen_from_along_the_route_is_consistent() {
        let views: Vec<ViewedHits> = route().into_iter().map(|p| view(p, None)).collect();
        let consistent = world_consistent(&views, &ConsistencySettings::over(0.3, 3.8));
        // The hit straight ahead of the middle view (the wall at x = 2).
        assert!(views[4].hit_m[0].is_some());
        assert!(consistent[4][0], "a wall every view sees is consistent");
        let hits = views.iter().flat_map(|v| v.hit_m.iter().flatten()).count();
        let kept = consistent.iter().flatten().filter(|c| **c).count();
        assert!(kept * 10 >= hits * 8, "{kept} of {hits} wall hits consistent");
    }

    #[test]
    fn a_boundary_that_moves_with_the_robot_is_not() {
        // Every view misreads the floor 1.2 m ahead as a boundary: in the world it moves.
        let views: Vec<ViewedHits> = route().into_iter().map(|p| view(p, Some(1.2))).collect();
        let consistent = world_consistent(&views, &ConsistencySettings::over(0.3, 3.8));
        assert!(consistent.iter().all(|v| !v[0]), "a phantom ahead is never consistent");
    }

    #[test]
    fn views_from_the_same_place_do_not_count() {
        let views: Vec<ViewedHits> = (0..8).map(|_| view(Pose2::new(0.0, 0.0, 0.0), Some(1.2))).collect();
        let consistent = world_consistent(&views, &ConsistencySettings::over(0.3, 3.8));
        assert!(consistent.iter().flatten().all(|c| !c), "no baseline, no evidence");
    }
}
