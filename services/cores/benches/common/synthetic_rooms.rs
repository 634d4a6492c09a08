//! Synthetic omnicam-like scans for the aggregator benches: R robots, each driving a 2 m
//! circle in a 6 m square room of its own (the rooms side by side along x), 360 beams, hits
//! within 3.8 m and max-range beams otherwise, at 10 Hz of simulated time.

use proto::{Pose2D, RangeScan, SensorKind};

pub const ROOM_M: f64 = 6.0;
pub const BEAMS: usize = 360;
pub const MAX_RANGE_M: f64 = 3.8;
pub const RATE_HZ: f64 = 10.0;

/// Distance from (x, y) along `angle` to the walls of the square [x0, x0 + ROOM] x [0, ROOM].
fn to_wall(x: f64, y: f64, angle: f64, x0: f64) -> f64 {
    let (dx, dy) = (angle.cos(), angle.sin());
    let tx = if dx > 1e-12 {
        (x0 + ROOM_M - x) / dx
    } else if dx < -1e-12 {
        (x0 - x) / dx
    } else {
        f64::INFINITY
    };
    let ty = if dy > 1e-12 {
        (ROOM_M - y) / dy
    } else if dy < -1e-12 {
        -y / dy
    } else {
        f64::INFINITY
    };
    tx.min(ty)
}

/// Robot `robot`'s true pose at its `k`-th scan: a 2 m circle at 0.3 m/s in its own room, each
/// robot starting at another phase.
pub fn truth(robot: usize, k: u64) -> Pose2D {
    let x0 = robot as f64 * (ROOM_M + 1.0);
    let t = k as f64 / RATE_HZ;
    let phase = robot as f64 * 0.7 + t * 0.15;
    Pose2D {
        x_m: x0 + ROOM_M / 2.0 + 2.0 * phase.cos(),
        y_m: ROOM_M / 2.0 + 2.0 * phase.sin(),
        yaw_rad: phase + std::f64::consts::FRAC_PI_2,
    }
}

/// Robot `robot`'s `k`-th scan with odometry equal to the truth.
#[allow(dead_code)] // each bench uses its part of this module
pub fn scan(robot: usize, k: u64) -> RangeScan {
    let pose = truth(robot, k);
    scan_at(robot, k, pose, pose)
}

/// Robot `robot`'s `k`-th scan, taken at `pose`, reported at `odometry`.
pub fn scan_at(robot: usize, k: u64, pose: Pose2D, odometry: Pose2D) -> RangeScan {
    let x0 = robot as f64 * (ROOM_M + 1.0);
    let (x, y, yaw) = (pose.x_m, pose.y_m, pose.yaw_rad);
    let bearings: Vec<f32> = (0..BEAMS)
        .map(|i| (i as f64 * std::f64::consts::TAU / BEAMS as f64 - std::f64::consts::PI) as f32)
        .collect();
    let (mut ranges, mut flags) = (Vec::with_capacity(BEAMS), Vec::with_capacity(BEAMS));
    for &b in &bearings {
        let d = to_wall(x, y, yaw + f64::from(b), x0);
        if d > MAX_RANGE_M {
            ranges.push(MAX_RANGE_M as f32);
            flags.push(proto::messages::FLAG_MAX);
        } else {
            ranges.push(d as f32);
            flags.push(proto::messages::FLAG_HIT);
        }
    }
    RangeScan {
        robot_id: format!("r{robot}"),
        seq: k,
        stamp_ns: 1_000_000_000 + k * 100_000_000,
        sensor: SensorKind::Omnicam,
        bearings_rad: bearings,
        ranges_m: ranges,
        flags,
        odometry_pose: odometry,
        ground_truth_pose: Some(pose),
        histogram_version: 1,
        calibration_version: 1,
        frame_seq: k,
    }
}
