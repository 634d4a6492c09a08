//! The hard bounds every receiver applies to poses in headers and messages, whatever the fleet
//! (issue 29: a pose 100 km away must not make a service allocate a map that size). The fleet's
//! own, tighter, bounds (its area, a robot's speed) are the aggregator's
//! (`service_cores::plausibility`).

/// No pose coordinate of a header or a message is farther from the fleet frame's origin than
/// this, metres (1 000 km: any site on Earth fits in a local frame of that size).
pub const MAX_POSE_ABS_M: f64 = 1.0e6;

/// Why a pose (x m, y m, yaw rad) is unusable, or `None` when it is finite and within
/// [`MAX_POSE_ABS_M`].
pub fn pose_problem(x_m: f64, y_m: f64, yaw_rad: f64) -> Option<String> {
    if !(x_m.is_finite() && y_m.is_finite() && yaw_rad.is_finite()) {
        return Some(format!("pose ({x_m}, {y_m}, {yaw_rad}) is not finite"));
    }
    if x_m.abs() > MAX_POSE_ABS_M || y_m.abs() > MAX_POSE_ABS_M {
        return Some(format!(
            "pose ({x_m}, {y_m}, {yaw_rad}) is more than {MAX_POSE_ABS_M} m from the fleet frame's origin"
        ));
    }
    None
}

/// A header's ground-truth pose: `Ok(None)` when it says "none" (every value NaN, as on a real
/// robot), `Ok(Some)` when usable, `Err` when partly NaN or out of bounds.
pub fn optional_pose(p: [f64; 3]) -> Result<Option<[f64; 3]>, String> {
    if p.iter().all(|v| v.is_nan()) {
        return Ok(None);
    }
    match pose_problem(p[0], p[1], p[2]) {
        None => Ok(Some(p)),
        Some(problem) => Err(problem),
    }
}

/// A header's two poses: the odometry must be usable, the ground truth none or usable. The
/// field that is not and why.
pub fn header_poses_problem(odometry: [f64; 3], truth: [f64; 3]) -> Option<(&'static str, String)> {
    if let Some(problem) = pose_problem(odometry[0], odometry[1], odometry[2]) {
        return Some(("odometry_pose", problem));
    }
    optional_pose(truth).err().map(|problem| ("ground_truth_pose", problem))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_are_finite_and_bounded_and_an_all_nan_truth_means_none() {
        assert_eq!(pose_problem(1.0, -2.0, 7.0), None);
        assert!(pose_problem(f64::NAN, 0.0, 0.0).is_some_and(|p| p.contains("not finite")));
        assert!(pose_problem(0.0, 0.0, f64::INFINITY).is_some());
        assert!(pose_problem(2.0e6, 0.0, 0.0).is_some_and(|p| p.contains("from the fleet frame's origin")));
        assert_eq!(optional_pose([f64::NAN; 3]), Ok(None));
        assert_eq!(optional_pose([1.0, 2.0, 0.5]), Ok(Some([1.0, 2.0, 0.5])));
        assert!(optional_pose([1.0, f64::NAN, 0.5]).is_err());
    }
}
