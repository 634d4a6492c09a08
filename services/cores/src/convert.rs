//! Between wire types (`proto`) and the rangefinder's types.

use proto::messages::{FLAG_HIT, FLAG_HIT_UNTRUSTED, FLAG_MAX, FLAG_REJECTED};
use proto::{FrameHeader, FreeSpaceRuleWire, HistogramUpdate, LaserHeader, Pose2D, RangeModelWire, SensorKind};
use rangefinder::{ColourSpace, FreeSpaceRule, LookupTable, RangeModel, RangeScan, SparseHistogram};

/// The rangefinder's colour space of a wire one.
pub fn colour_space_of(wire: proto::ColourSpace) -> ColourSpace {
    match wire {
        proto::ColourSpace::Rgb => ColourSpace::Rgb,
        proto::ColourSpace::Chromaticity => ColourSpace::Chromaticity,
        proto::ColourSpace::Hsv => ColourSpace::Hsv,
        proto::ColourSpace::C1c2c3 => ColourSpace::C1c2c3,
    }
}

/// The wire colour space of the rangefinder's.
pub fn wire_colour_space(space: ColourSpace) -> proto::ColourSpace {
    match space {
        ColourSpace::Rgb => proto::ColourSpace::Rgb,
        ColourSpace::Chromaticity => proto::ColourSpace::Chromaticity,
        ColourSpace::Hsv => proto::ColourSpace::Hsv,
        ColourSpace::C1c2c3 => proto::ColourSpace::C1c2c3,
    }
}

/// The rangefinder's rule of a wire one.
pub fn rule_of(wire: FreeSpaceRuleWire) -> FreeSpaceRule {
    match wire {
        FreeSpaceRuleWire::OneClass { theta } => FreeSpaceRule::OneClass { theta },
        FreeSpaceRuleWire::TwoClass {
            prior_ratio,
            min_free_share,
        } => FreeSpaceRule::TwoClass {
            prior_ratio,
            min_free_share,
        },
    }
}

/// The wire rule of the rangefinder's.
pub fn wire_rule(rule: FreeSpaceRule) -> FreeSpaceRuleWire {
    match rule {
        FreeSpaceRule::OneClass { theta } => FreeSpaceRuleWire::OneClass { theta },
        FreeSpaceRule::TwoClass {
            prior_ratio,
            min_free_share,
        } => FreeSpaceRuleWire::TwoClass {
            prior_ratio,
            min_free_share,
        },
    }
}

/// The floor and obstacle histograms of an update, as sparse histograms.
pub fn sparse_of(update: &HistogramUpdate) -> (SparseHistogram, SparseHistogram) {
    let sparse = |entries: &Vec<(u32, u64)>, total| SparseHistogram {
        colour_space: colour_space_of(update.colour_space),
        bins_per_channel: update.bins_per_channel,
        entries: entries.clone(),
        total,
        version: update.version,
    };
    (
        sparse(&update.entries, update.total),
        sparse(&update.obstacle_entries, update.obstacle_total),
    )
}

/// What a model update says besides its counts.
#[derive(Debug, Clone, Copy)]
pub struct UpdateMeta<'a> {
    /// Fleet name.
    pub fleet: &'a str,
    /// Trainer id.
    pub trainer_id: &'a str,
    /// The rule.
    pub rule: FreeSpaceRule,
    /// Decay before the counts are added (1 for a full model).
    pub decay: f64,
    /// The scanner's N and K.
    pub nonfree_grouped: (u32, u32),
    /// Whole model or increment.
    pub full: bool,
}

/// A model update message from floor and obstacle counts (a whole model or an increment);
/// the version is the floor's.
pub fn update_of(meta: UpdateMeta<'_>, floor: &SparseHistogram, obstacles: &SparseHistogram) -> HistogramUpdate {
    HistogramUpdate {
        fleet: meta.fleet.to_owned(),
        trainer_id: meta.trainer_id.to_owned(),
        version: floor.version,
        colour_space: wire_colour_space(floor.colour_space),
        bins_per_channel: floor.bins_per_channel,
        entries: floor.entries.clone(),
        total: floor.total,
        obstacle_entries: obstacles.entries.clone(),
        obstacle_total: obstacles.total,
        rule: wire_rule(meta.rule),
        decay: meta.decay,
        nonfree_pixels: meta.nonfree_grouped.0,
        grouped_pixels: meta.nonfree_grouped.1,
        full: meta.full,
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
    proto::plausible::optional_pose(p).ok().flatten().map(pose)
}

/// Marks every hit of a scan untrusted ([`FLAG_HIT_UNTRUSTED`]: free space up to it, no wall).
pub fn untrust_hits(scan: &mut proto::RangeScan) {
    for flag in &mut scan.flags {
        if *flag == FLAG_HIT {
            *flag = FLAG_HIT_UNTRUSTED;
        }
    }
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

/// One laser range as a beam of a message: a hit below the maximum, "no return" at or past it
/// (+inf too), and rejected (range 0) where it is no measurement (NaN, 0 or negative).
fn laser_beam(range_m: f64, max_range_m: f64) -> (f32, u8) {
    if range_m >= max_range_m {
        (max_range_m as f32, FLAG_MAX)
    } else if range_m > 0.0 {
        (range_m as f32, FLAG_HIT)
    } else {
        (0.0, FLAG_REJECTED)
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
        ranges_m: ranges_m.iter().map(|&r| laser_beam(r, header.max_range_m).0).collect(),
        flags: ranges_m.iter().map(|&r| laser_beam(r, header.max_range_m).1).collect(),
        odometry_pose: pose(header.odometry_pose),
        ground_truth_pose: truth(header.ground_truth_pose),
        histogram_version,
        calibration_version: 0,
        frame_seq: header.seq,
    }
}

/// A frame (already checked against its payload) as tightly packed RGB8: the payload itself
/// when it is, else converted into `scratch` (one copy into a buffer the caller keeps). For the
/// trainer and self-supervision, which read packed RGB8; the scanner reads every layout in place.
pub fn packed_rgb8<'a>(
    header: &FrameHeader,
    pixels: &'a [u8],
    scratch: &'a mut Vec<u8>,
) -> Result<&'a [u8], proto::FrameError> {
    let format = pixel_format_of(header.pixel_format)?;
    let packed_bytes = header.width_px as usize * header.height_px as usize * omnicam::RGB_BYTES_PER_PIXEL;
    let packed_stride = header.width_px as usize * omnicam::RGB_BYTES_PER_PIXEL;
    if format == omnicam::pixel::PixelFormat::Rgb8 && header.stride_bytes as usize == packed_stride {
        return pixels.get(..packed_bytes).ok_or(proto::FrameError::PayloadSize {
            actual: pixels.len(),
            needed: packed_bytes,
            width: header.width_px,
            height: header.height_px,
            stride: header.stride_bytes,
        });
    }
    omnicam::pixel::to_rgb8_into(
        pixels,
        header.width_px,
        header.height_px,
        format,
        header.stride_bytes as usize,
        scratch,
    );
    Ok(scratch)
}

/// The pixel layout of a frame header's `pixel_format` code.
pub fn pixel_format_of(code: u32) -> Result<omnicam::PixelFormat, proto::FrameError> {
    match code {
        proto::PIXEL_FORMAT_RGB8 => Ok(omnicam::PixelFormat::Rgb8),
        proto::PIXEL_FORMAT_BGR8 => Ok(omnicam::PixelFormat::Bgr8),
        proto::PIXEL_FORMAT_RGBA8 => Ok(omnicam::PixelFormat::Rgba8),
        proto::PIXEL_FORMAT_BGRA8 => Ok(omnicam::PixelFormat::Bgra8),
        proto::PIXEL_FORMAT_YUYV => Ok(omnicam::PixelFormat::Yuyv),
        other => Err(proto::FrameError::PixelFormat(other)),
    }
}
