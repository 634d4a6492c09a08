//! The messages. Every field that carries a unit names it.

use crate::codec::Message;
use serde::{Deserialize, Serialize};

/// A planar pose in the fleet's common world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2D {
    /// x, metres.
    pub x_m: f64,
    /// y, metres.
    pub y_m: f64,
    /// Heading, radians, counter-clockwise from x.
    pub yaw_rad: f64,
}

impl From<Pose2D> for pose::Pose2 {
    fn from(p: Pose2D) -> Self {
        pose::Pose2::new(p.x_m, p.y_m, p.yaw_rad)
    }
}

impl From<pose::Pose2> for Pose2D {
    fn from(p: pose::Pose2) -> Self {
        Self {
            x_m: p.x_m,
            y_m: p.y_m,
            yaw_rad: p.yaw_rad,
        }
    }
}

impl Pose2D {
    fn check(&self, field: &str) -> Result<(), (String, String)> {
        match crate::plausible::pose_problem(self.x_m, self.y_m, self.yaw_rad) {
            None => Ok(()),
            Some(problem) => Err((field.to_owned(), problem)),
        }
    }
}

/// Colour space of a histogram's bins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ColourSpace {
    /// 8-bit RGB, `bins_per_channel` bins per channel, bin = (r, g, b) most significant first.
    Rgb,
    /// Normalised chromaticity: bin = (r-bin · b + g-bin) · 4 + brightness level (see
    /// `rangefinder::colour`, where every layout is defined).
    Chromaticity,
    /// HSV: bin = (hue-bin · b + saturation-bin) · 4 + value level.
    Hsv,
    /// The c1c2c3 angles: bin = (c1, c2, c3 bins most significant first) · 2 + dark flag.
    C1c2c3,
}

impl ColourSpace {
    /// Bins of this space's layout with `bins_per_channel` bins per colour axis (the layouts
    /// are defined in `rangefinder::colour`; a test in `service_cores` checks that they agree).
    pub fn bins(self, bins_per_channel: u32) -> u64 {
        let b = u64::from(bins_per_channel);
        match self {
            ColourSpace::Rgb => b * b * b,
            ColourSpace::Chromaticity | ColourSpace::Hsv => b * b * 4,
            ColourSpace::C1c2c3 => b * b * b * 2,
        }
    }
}

/// How a colour is judged free floor (the trainer's choice, published with its histograms).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum FreeSpaceRuleWire {
    /// The paper's rule: free where the floor histogram's share `count / total ≥ theta`.
    OneClass {
        /// θ in [0, 1].
        theta: f64,
    },
    /// The Bayes rule: free where `(f + 1) / (F + B) ≥ prior_ratio · (o + 1) / (O + B)` and
    /// `f ≥ min_free_share · F` (f, o: the colour's floor and obstacle counts; F, O: the
    /// totals; B: the layout's bin count).
    TwoClass {
        /// Prior odds of an obstacle, finite and > 0.
        prior_ratio: f64,
        /// Least floor share of a free colour, in [0, 1].
        min_free_share: f64,
    },
}

/// A colour model update from a trainer: counts to add (`full = false`) or the whole model
/// (`full = true`, for late joiners and after a change of layout). An increment is applied as:
/// every count already held (floor and obstacle) becomes `floor(count · decay + 0.5)` (IEEE
/// double arithmetic; nothing changes when `decay` is 1), the totals become the sums of the new
/// counts, then the entries are added.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistogramUpdate {
    /// Fleet name.
    pub fleet: String,
    /// Trainer robot id.
    pub trainer_id: String,
    /// Histogram version after this update (grows by at least one per update).
    pub version: u64,
    /// Colour space.
    pub colour_space: ColourSpace,
    /// Bins per channel (a power of two, 2..=256).
    pub bins_per_channel: u32,
    /// Free-floor histogram: (bin index, count) of every non-empty bin, ascending.
    pub entries: Vec<(u32, u64)>,
    /// Sum of the floor counts.
    pub total: u64,
    /// Obstacle histogram (empty unless the rule is `TwoClass`), like `entries`.
    pub obstacle_entries: Vec<(u32, u64)>,
    /// Sum of the obstacle counts.
    pub obstacle_total: u64,
    /// The free-space rule.
    pub rule: FreeSpaceRuleWire,
    /// Forgetting factor in (0, 1] applied before an increment's counts are added (1 on a full
    /// model).
    pub decay: f64,
    /// The scanner's N ("Nonfreepixels") the trainer calibrated with, ≥ 1.
    pub nonfree_pixels: u32,
    /// The scanner's K ("Groupedpixels"), ≥ 1.
    pub grouped_pixels: u32,
    /// True for the whole model, false for an increment.
    pub full: bool,
}

/// Checks a sparse histogram's entries against a layout of `bins` bins and their total.
fn check_entries(field: &str, entries: &[(u32, u64)], total: u64, bins: u64) -> Result<(), (String, String)> {
    let mut sum = 0u64;
    let mut last: Option<u32> = None;
    for (i, &(index, count)) in entries.iter().enumerate() {
        if u64::from(index) >= bins {
            return Err((
                format!("{field}[{i}]"),
                format!("bin index {index} out of range (< {bins})"),
            ));
        }
        if last.is_some_and(|l| index <= l) {
            return Err((format!("{field}[{i}]"), "bin indices must ascend".into()));
        }
        last = Some(index);
        sum = sum
            .checked_add(count)
            .ok_or_else(|| (format!("{field}[{i}]"), "count overflow".to_owned()))?;
    }
    if sum != total {
        let total_field = if field == "entries" { "total" } else { "obstacle_total" };
        return Err((
            total_field.into(),
            format!("{total} disagrees with the sum of the counts {sum}"),
        ));
    }
    Ok(())
}

fn ids_ok(field: &str, id: &str) -> Result<(), (String, String)> {
    crate::keys::check_id(id).map_err(|reason| (field.to_owned(), reason))
}

impl Message for HistogramUpdate {
    const KIND: u8 = 1;
    const NAME: &'static str = "HistogramUpdate";
    fn validate(&self) -> Result<(), (String, String)> {
        ids_ok("fleet", &self.fleet)?;
        ids_ok("trainer_id", &self.trainer_id)?;
        let b = self.bins_per_channel;
        if !b.is_power_of_two() || !(2..=256).contains(&b) {
            return Err((
                "bins_per_channel".into(),
                format!("{b}: need a power of two in 2..=256"),
            ));
        }
        match self.rule {
            FreeSpaceRuleWire::OneClass { theta } if !(0.0..=1.0).contains(&theta) => {
                return Err(("rule.theta".into(), format!("{theta} is outside [0, 1]")));
            }
            FreeSpaceRuleWire::TwoClass {
                prior_ratio,
                min_free_share,
            } => {
                if !(prior_ratio.is_finite() && prior_ratio > 0.0) {
                    return Err((
                        "rule.prior_ratio".into(),
                        format!("{prior_ratio}: need a finite ratio > 0"),
                    ));
                }
                if !(0.0..=1.0).contains(&min_free_share) {
                    return Err((
                        "rule.min_free_share".into(),
                        format!("{min_free_share} is outside [0, 1]"),
                    ));
                }
            }
            FreeSpaceRuleWire::OneClass { .. } => {}
        }
        if !(self.decay > 0.0 && self.decay <= 1.0) {
            return Err(("decay".into(), format!("{} is outside (0, 1]", self.decay)));
        }
        if self.nonfree_pixels == 0 {
            return Err(("nonfree_pixels".into(), "0: need at least 1".into()));
        }
        if self.grouped_pixels == 0 {
            return Err(("grouped_pixels".into(), "0: need at least 1".into()));
        }
        let bins = self.colour_space.bins(b);
        check_entries("entries", &self.entries, self.total, bins)?;
        check_entries("obstacle_entries", &self.obstacle_entries, self.obstacle_total, bins)
    }
}

/// How a camera turns a hit radius into metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum RangeModelWire {
    /// Paper eq. 6: d = h tan(rho / alpha).
    Equiangular {
        /// h, metres.
        viewpoint_height_m: f64,
        /// alpha, pixels per radian.
        alpha_px_per_rad: f64,
    },
    /// A monotone lookup table with eq. 6 beyond its knots.
    Lookup {
        /// Knot radii, pixels, ascending.
        radius_px: Vec<f64>,
        /// Distance per knot, metres, non-decreasing.
        distance_m: Vec<f64>,
        /// h, metres.
        viewpoint_height_m: f64,
        /// alpha, pixels per radian.
        alpha_px_per_rad: f64,
    },
}

/// A camera calibration published for one camera model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    /// Fleet name.
    pub fleet: String,
    /// Camera model id (robots with the same id share a calibration).
    pub camera_model_id: String,
    /// Calibration version: 1 for the first fit, +1 per re-fit (0: the robot's own, not
    /// published). A ranger uses the highest it has seen.
    pub version: u64,
    /// The range model.
    pub range_model: RangeModelWire,
}

impl Message for CameraCalibration {
    const KIND: u8 = 2;
    const NAME: &'static str = "CameraCalibration";
    fn validate(&self) -> Result<(), (String, String)> {
        ids_ok("fleet", &self.fleet)?;
        ids_ok("camera_model_id", &self.camera_model_id)?;
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((field.to_owned(), format!("{v} must be a finite number > 0")))
            }
        };
        match &self.range_model {
            RangeModelWire::Equiangular {
                viewpoint_height_m,
                alpha_px_per_rad,
            } => {
                positive("range_model.viewpoint_height_m", *viewpoint_height_m)?;
                positive("range_model.alpha_px_per_rad", *alpha_px_per_rad)
            }
            RangeModelWire::Lookup {
                radius_px,
                distance_m,
                viewpoint_height_m,
                alpha_px_per_rad,
            } => {
                positive("range_model.viewpoint_height_m", *viewpoint_height_m)?;
                positive("range_model.alpha_px_per_rad", *alpha_px_per_rad)?;
                if radius_px.len() != distance_m.len() || radius_px.len() < 2 {
                    return Err((
                        "range_model".into(),
                        format!(
                            "{} radii and {} distances: need equal lengths >= 2",
                            radius_px.len(),
                            distance_m.len()
                        ),
                    ));
                }
                for i in 1..radius_px.len() {
                    let ascending = radius_px[i].partial_cmp(&radius_px[i - 1]) == Some(std::cmp::Ordering::Greater);
                    let not_decreasing = matches!(
                        distance_m[i].partial_cmp(&distance_m[i - 1]),
                        Some(std::cmp::Ordering::Greater | std::cmp::Ordering::Equal)
                    );
                    if !ascending || !not_decreasing || !distance_m[i].is_finite() {
                        return Err((
                            format!("range_model.knots[{i}]"),
                            "radii must ascend and distances not decrease".into(),
                        ));
                    }
                }
                Ok(())
            }
        }
    }
}

/// Which sensor produced a scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SensorKind {
    /// The colour rangefinder on an omnicam.
    Omnicam,
    /// A laser scanner.
    Laser,
}

/// Beam flags (same numbering as `rangefinder::BeamFlag`).
pub const FLAG_HIT: u8 = 0;
/// No boundary within the maximum range.
pub const FLAG_MAX: u8 = 1;
/// Closer than the minimum range.
pub const FLAG_MIN: u8 = 2;
/// Rejected as an outlier.
pub const FLAG_REJECTED: u8 = 3;
/// A boundary the ranger does not trust: its colour model failed on the floor the robot just
/// drove over (competence below its threshold, issue 30). The beam's free space counts; its
/// end marks nothing.
pub const FLAG_HIT_UNTRUSTED: u8 = 4;

/// One range scan of one robot, in its robot frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangeScan {
    /// Robot id.
    pub robot_id: String,
    /// Sequence number (per robot and sensor, from 0).
    pub seq: u64,
    /// Time of the frame the scan was made from, nanoseconds.
    pub stamp_ns: u64,
    /// Sensor.
    pub sensor: SensorKind,
    /// Bearing per beam, radians from forward.
    pub bearings_rad: Vec<f32>,
    /// Range per beam, metres.
    pub ranges_m: Vec<f32>,
    /// Flag per beam (`FLAG_*`).
    pub flags: Vec<u8>,
    /// Odometry / INS pose at the frame.
    pub odometry_pose: Pose2D,
    /// Ground-truth pose (simulation only).
    pub ground_truth_pose: Option<Pose2D>,
    /// Histogram version the scan was made with (0 for a laser).
    pub histogram_version: u64,
    /// Calibration version the scan was made with (0 for a laser or a robot's own calibration).
    pub calibration_version: u64,
    /// Sequence number of the camera frame (or laser sweep) this scan was computed from.
    pub frame_seq: u64,
}

impl Message for RangeScan {
    const KIND: u8 = 3;
    const NAME: &'static str = "RangeScan";
    fn validate(&self) -> Result<(), (String, String)> {
        ids_ok("robot_id", &self.robot_id)?;
        let n = self.bearings_rad.len();
        if self.ranges_m.len() != n || self.flags.len() != n {
            return Err((
                "ranges_m".into(),
                format!(
                    "{n} bearings, {} ranges, {} flags: need equal lengths",
                    self.ranges_m.len(),
                    self.flags.len()
                ),
            ));
        }
        for i in 0..n {
            if !self.bearings_rad[i].is_finite() {
                return Err((
                    format!("bearings_rad[{i}]"),
                    format!("{} is not finite", self.bearings_rad[i]),
                ));
            }
            if !(self.ranges_m[i].is_finite() && self.ranges_m[i] >= 0.0) {
                return Err((
                    format!("ranges_m[{i}]"),
                    format!("{} is not a finite range >= 0", self.ranges_m[i]),
                ));
            }
            if self.flags[i] > FLAG_HIT_UNTRUSTED {
                return Err((format!("flags[{i}]"), format!("unknown flag {}", self.flags[i])));
            }
        }
        self.odometry_pose.check("odometry_pose")?;
        if let Some(p) = &self.ground_truth_pose {
            p.check("ground_truth_pose")?;
        }
        Ok(())
    }
}

/// A rectangle of map cells: log-odds quantised to i8 (value / 16 = log-odds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapTile {
    /// Cell x of the tile's lower-left cell (world x = cell * resolution).
    pub x0_cell: i64,
    /// Cell y of the tile's lower-left cell.
    pub y0_cell: i64,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Row-major, bottom row first.
    pub log_odds_q4: Vec<i8>,
}

fn check_tiles(resolution_m: f64, tiles: &[MapTile]) -> Result<(), (String, String)> {
    if !(resolution_m.is_finite() && resolution_m > 0.0) {
        return Err(("resolution_m".into(), format!("{resolution_m} must be > 0")));
    }
    for (i, t) in tiles.iter().enumerate() {
        if t.log_odds_q4.len() as u64 != u64::from(t.width) * u64::from(t.height) {
            return Err((
                format!("tiles[{i}]"),
                format!("{} cells for {}x{}", t.log_odds_q4.len(), t.width, t.height),
            ));
        }
    }
    Ok(())
}

/// Most tiles in one `MapUpdate` or `MapSnapshot`: 4096 tiles of 64 × 64 cells are about
/// 16.9 MB encoded, half the codec's 32 MiB limit. A larger map goes out as several messages
/// (a snapshot as several replies to one query), each with part of the tiles.
pub const MAX_TILES_PER_MESSAGE: usize = 4096;

/// Changed map tiles, published by the aggregator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapUpdate {
    /// Fleet name.
    pub fleet: String,
    /// Update sequence number.
    pub seq: u64,
    /// Cell size, metres.
    pub resolution_m: f64,
    /// The changed tiles.
    pub tiles: Vec<MapTile>,
}

impl Message for MapUpdate {
    const KIND: u8 = 4;
    const NAME: &'static str = "MapUpdate";
    fn validate(&self) -> Result<(), (String, String)> {
        ids_ok("fleet", &self.fleet)?;
        check_tiles(self.resolution_m, &self.tiles)
    }
}

/// Most cell changes in one `MapChanges` (~1.3 MB encoded at worst): more go out in several.
pub const MAX_CELL_CHANGES_PER_MESSAGE: usize = 65_536;

/// Cell indices beyond this from the map origin are implausible (100 km at 5 cm cells).
pub const MAX_CELL_INDEX: i64 = 2_000_000;

/// What changed in the map (issue 33): the cells whose state flipped between free and occupied
/// since the last `MapChanges` (something arrived, something left), published by the
/// aggregator with its map updates. A cell first mapped is no change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapChanges {
    /// Fleet name.
    pub fleet: String,
    /// Sequence number.
    pub seq: u64,
    /// Cell size, metres.
    pub resolution_m: f64,
    /// When the aggregator saw them, ns since the UNIX epoch (its clock).
    pub stamp_ns: u64,
    /// The changed cells.
    pub cells: Vec<CellChange>,
}

/// One cell that changed state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellChange {
    /// Cell column (x = (x_cell + 0.5) · resolution_m).
    pub x_cell: i64,
    /// Cell row.
    pub y_cell: i64,
    /// Occupied now (it was free); false: free now (it was occupied).
    pub occupied: bool,
}

impl Message for MapChanges {
    const KIND: u8 = 7;
    const NAME: &'static str = "MapChanges";
    fn validate(&self) -> Result<(), (String, String)> {
        ids_ok("fleet", &self.fleet)?;
        if !(self.resolution_m.is_finite() && self.resolution_m > 0.0) {
            return Err(("resolution_m".into(), format!("{} must be > 0", self.resolution_m)));
        }
        if self.cells.len() > MAX_CELL_CHANGES_PER_MESSAGE {
            return Err((
                "cells".into(),
                format!("{} cells, at most {MAX_CELL_CHANGES_PER_MESSAGE}", self.cells.len()),
            ));
        }
        if let Some((i, c)) = (self.cells.iter().enumerate())
            .find(|(_, c)| c.x_cell.abs() > MAX_CELL_INDEX || c.y_cell.abs() > MAX_CELL_INDEX)
        {
            return Err((
                format!("cells[{i}]"),
                format!(
                    "cell ({}, {}) is beyond {MAX_CELL_INDEX} cells of the origin",
                    c.x_cell, c.y_cell
                ),
            ));
        }
        Ok(())
    }
}

/// The whole map, answered to snapshot queries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSnapshot {
    /// Fleet name.
    pub fleet: String,
    /// Scans merged so far.
    pub scans_merged: u64,
    /// Cell size, metres.
    pub resolution_m: f64,
    /// The map as one or more tiles.
    pub tiles: Vec<MapTile>,
}

impl Message for MapSnapshot {
    const KIND: u8 = 5;
    const NAME: &'static str = "MapSnapshot";
    fn validate(&self) -> Result<(), (String, String)> {
        ids_ok("fleet", &self.fleet)?;
        check_tiles(self.resolution_m, &self.tiles)
    }
}

/// The aggregator's estimate of where a robot was in the fleet's map frame at one of its merged
/// scans (issue 30: a ranger that knows its map pose can learn from the fleet's map). The
/// correction maps the robot's odometry frame to the map frame: `map_pose ⊕ odometry_pose⁻¹`;
/// applied to the robot's odometry since, it gives its map pose now.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseCorrection {
    /// Fleet name.
    pub fleet: String,
    /// The robot.
    pub robot_id: String,
    /// Counts this aggregator's corrections for the robot from 1 (a restarted aggregator starts
    /// again; receivers order corrections by `stamp_ns`).
    pub seq: u64,
    /// The scan's frame number.
    pub frame_seq: u64,
    /// The scan's capture stamp, ns since the UNIX epoch (a receiver takes a correction only for
    /// a stamp it has itself sent, newer than the last it took).
    pub stamp_ns: u64,
    /// The scan's odometry pose (x m, y m, yaw rad), as the robot sent it.
    pub odometry_pose: [f64; 3],
    /// Where the aggregator has the robot at that scan now (x m, y m, yaw rad, map frame).
    pub map_pose: [f64; 3],
}

impl Message for PoseCorrection {
    const KIND: u8 = 6;
    const NAME: &'static str = "PoseCorrection";
    fn validate(&self) -> Result<(), (String, String)> {
        ids_ok("fleet", &self.fleet)?;
        ids_ok("robot_id", &self.robot_id)?;
        for (field, p) in [("odometry_pose", self.odometry_pose), ("map_pose", self.map_pose)] {
            if let Some(problem) = crate::plausible::pose_problem(p[0], p[1], p[2]) {
                return Err((field.into(), problem));
            }
        }
        Ok(())
    }
}
