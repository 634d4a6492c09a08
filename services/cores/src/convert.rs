//! Between wire types (`proto`) and the rangefinder's types.

use proto::messages::{FLAG_HIT, FLAG_MAX};
use proto::{FrameHeader, HistogramUpdate, LaserHeader, Pose2D, RangeModelWire, SensorKind};
use rangefinder::{ColourSpace, LookupTable, RangeModel, RangeScan, SparseHistogram};

/// The sparse histogram of an update.
pub fn sparse_of(update: &HistogramUpdate) -> SparseHistogram {
    SparseHistogram {
        colour_space: match update.colour_space {
            proto::ColourSpace::Rgb => ColourSpace::Rgb,
            proto::ColourSpace::Chromaticity => ColourSpace::Chromaticity,
            proto::ColourSpace::Hsv => ColourSpace::Hsv,
            proto::ColourSpace::C1c2c3 => ColourSpace::C1c2c3,
        },
        bins_per_channel: update.bins_per_channel,
        entries: update.entries.clone(),
        total: update.total,
        version: update.version,
    }
}

/// A histogram update message from a histogram (full or increment).
pub fn update_of(fleet: &str, trainer_id: &str, sparse: &SparseHistogram, theta: f64, full: bool) -> HistogramUpdate {
    HistogramUpdate {
        fleet: fleet.to_owned(),
        trainer_id: trainer_id.to_owned(),
        version: sparse.version,
        colour_space: match sparse.colour_space {
            ColourSpace::Rgb => proto::ColourSpace::Rgb,
            ColourSpace::Chromaticity => proto::ColourSpace::Chromaticity,
            ColourSpace::Hsv => proto::ColourSpace::Hsv,
            ColourSpace::C1c2c3 => proto::ColourSpace::C1c2c3,
        },
        bins_per_channel: sparse.bins_per_channel,
        entries: sparse.entries.clone(),
        total: sparse.total,
        theta,
        full,
    }
}

/// The rangefinder range model of a wire calibration.
pub fn range_model_of(wire: &RangeModelWire) -> RangeModel {
    match wire {
        RangeModelWire::Equiangular {
            viewpoint_height_m,
            alpha_px_per_rad,
        } => RangeModel::Equiangular {
            viewpoint_height_m: *viewpoint_height_m,
            alpha_px_per_rad: *alpha_px_per_rad,
        },
        RangeModelWire::Lookup {
            radius_px,
            distance_m,
            viewpoint_height_m,
            alpha_px_per_rad,
        } => RangeModel::Lookup(LookupTable {
            radius_px: radius_px.clone(),
            distance_m: distance_m.clone(),
            viewpoint_height_m: *viewpoint_height_m,
            alpha_px_per_rad: *alpha_px_per_rad,
        }),
    }
}

/// The wire form of a range model.
pub fn wire_of(model: &RangeModel) -> RangeModelWire {
    match model {
        RangeModel::Equiangular {
            viewpoint_height_m,
            alpha_px_per_rad,
        } => RangeModelWire::Equiangular {
            viewpoint_height_m: *viewpoint_height_m,
            alpha_px_per_rad: *alpha_px_per_rad,
        },
        RangeModel::Lookup(t) => RangeModelWire::Lookup {
            radius_px: t.radius_px.clone(),
            distance_m: t.distance_m.clone(),
            viewpoint_height_m: t.viewpoint_height_m,
            alpha_px_per_rad: t.alpha_px_per_rad,
        },
    }
}

fn pose(p: [f64; 3]) -> Pose2D {
    Pose2D {
        x_m: p[0],
        y_m: p[1],
        yaw_rad: p[2],
    }
}

/// A header's ground-truth pose, if it has one (a real robot's headers carry NaN there).
fn truth(p: [f64; 3]) -> Option<Pose2D> {
    p.iter().all(|v| v.is_finite()).then(|| pose(p))
}

/// A `RangeScan` message from a rangefinder scan of the frame with `header`.
pub fn scan_message(
    robot_id: &str,
    seq: u64,
    header: &FrameHeader,
    sensor: SensorKind,
    scan: &RangeScan,
    histogram_version: u64,
    calibration_version: u64,
) -> proto::RangeScan {
    proto::RangeScan {
        robot_id: robot_id.to_owned(),
        seq,
        stamp_ns: header.stamp_ns,
        sensor,
        bearings_rad: scan.bearing_rad.iter().map(|&b| b as f32).collect(),
        ranges_m: scan.range_m.iter().map(|&r| r as f32).collect(),
        flags: scan.flag.iter().map(|&f| f as u8).collect(),
        odometry_pose: pose(header.odometry_pose),
        ground_truth_pose: truth(header.ground_truth_pose),
        histogram_version,
        calibration_version,
        frame_seq: header.seq,
    }
}

/// A `RangeScan` message from a laser sweep (`ranges_m`, one per beam, with `header`): a range
/// below the laser's maximum is a hit, the maximum means no return.
pub fn laser_scan_message(
    robot_id: &str,
    seq: u64,
    header: &LaserHeader,
    ranges_m: &[f64],
    histogram_version: u64,
) -> proto::RangeScan {
    proto::RangeScan {
        robot_id: robot_id.to_owned(),
        seq,
        stamp_ns: header.stamp_ns,
        sensor: SensorKind::Laser,
        bearings_rad: (0..ranges_m.len())
            .map(|i| (header.angle_min_rad + i as f64 * header.angle_increment_rad) as f32)
            .collect(),
        ranges_m: ranges_m.iter().map(|&r| r as f32).collect(),
        flags: ranges_m
            .iter()
            .map(|&r| if r < header.max_range_m { FLAG_HIT } else { FLAG_MAX })
            .collect(),
        odometry_pose: pose(header.odometry_pose),
        ground_truth_pose: truth(header.ground_truth_pose),
        histogram_version,
        calibration_version: 0,
        frame_seq: header.seq,
    }
}
