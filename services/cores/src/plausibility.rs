//! Which well-formed scans are plausible (issue 29): a scan that decodes and passes the wire's
//! field checks can still name a pose 100 km away, a range past its sensor or a stamp from next
//! century. One such scan used to make the aggregator grow its maps to that pose and abort on a
//! 6.4 PB allocation. The aggregator refuses, counts by reason and robot, and logs (rate-limited)
//! every scan that fails one of these checks, before anything is allocated for it:
//!
//! - at most `max_beams` beams, every range within its sensor's maximum (the robot's laser's
//!   for a laser scan, the rangefinder's for an omnicam scan);
//! - the odometry (and any ground-truth) pose within the fleet's area, a square of
//!   `area_half_extent_m` about the fleet frame's origin: that bounds every map a scan can grow;
//! - no farther from the robot's last merged scan than its speed allows: `max_speed_m_s` times
//!   the stamps' difference plus `max_step_m` (a lock-step simulation stamps frames at the pace
//!   its consumers take them, faster than real time, so one step is allowed whatever the time);
//! - stamped at most `max_clock_skew_s` after the aggregator's clock (a stamp in the future would
//!   refuse every real scan after it as out of order). The past is not bounded: an outbox
//!   replays scans hours old after a link cut, in order.

use pose::Pose2;
use proto::{RangeScan, SensorKind};
use std::collections::BTreeMap;

/// The bounds, from the fleet configuration ([`Plausibility::of_config`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Plausibility {
    /// Poses lie within ±this of the fleet frame's origin in x and y, metres.
    pub area_half_extent_m: f64,
    /// Fastest a robot moves between two of its scans, m/s.
    pub max_speed_m_s: f64,
    /// What a scan may be farther from the robot's last one beyond the speed, metres.
    pub max_step_m: f64,
    /// Latest a stamp may be after the receiver's clock, nanoseconds.
    pub max_clock_skew_ns: u64,
    /// Most beams in one scan.
    pub max_beams: usize,
    /// Each robot's laser's maximum range (robots without a laser send no laser scans).
    pub laser_max_range_m: BTreeMap<String, f64>,
    /// The omnicam rangefinder's maximum range, metres.
    pub omnicam_max_range_m: f64,
    /// A robot not in the configuration (a fleet without a robot list): its laser's maximum.
    pub unknown_laser_max_range_m: f64,
}

impl Default for Plausibility {
    /// The configuration's defaults, for a fleet without a robot list (lasers up to 80 m).
    fn default() -> Self {
        let fleet = config::FleetConfig::default();
        Self {
            area_half_extent_m: fleet.area_half_extent_m,
            max_speed_m_s: fleet.max_speed_m_s,
            max_step_m: fleet.max_step_m,
            max_clock_skew_ns: (fleet.max_clock_skew_s * 1e9) as u64,
            max_beams: 10_000,
            laser_max_range_m: BTreeMap::new(),
            omnicam_max_range_m: config::RangefinderConfig::default().max_range_m,
            unknown_laser_max_range_m: 80.0,
        }
    }
}

/// A range may exceed its sensor's maximum by this share (f32 rounding, a calibration's last
/// knot) plus [`RANGE_SLACK_M`].
const RANGE_SLACK_SHARE: f64 = 0.001;
/// See [`RANGE_SLACK_SHARE`], metres.
const RANGE_SLACK_M: f64 = 0.01;

/// Why a scan is implausible.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Implausible {
    /// More beams than any sensor of the fleet has.
    #[error("{beams} beams, at most {max} are plausible")]
    TooManyBeams {
        /// Beams in the scan.
        beams: usize,
        /// The bound.
        max: usize,
    },
    /// A laser scan from a robot that has no laser.
    #[error("a laser scan, and this robot has no laser in the fleet configuration")]
    NoSuchSensor,
    /// A range past the sensor's maximum.
    #[error("beam {beam}: range {range_m} m is past the sensor's maximum of {max_m} m")]
    RangePastSensor {
        /// Beam index.
        beam: usize,
        /// Its range.
        range_m: f64,
        /// The sensor's maximum.
        max_m: f64,
    },
    /// A pose outside the fleet's area.
    #[error("{field} ({x_m}, {y_m}) is outside the fleet's area (±{half_extent_m} m)")]
    OutsideArea {
        /// Which pose.
        field: &'static str,
        /// x.
        x_m: f64,
        /// y.
        y_m: f64,
        /// The area's half extent.
        half_extent_m: f64,
    },
    /// Farther from the last merged scan than the robot can have driven.
    #[error("{moved_m:.2} m from the robot's last merged scan in {dt_s:.3} s: at most {allowed_m:.2} m is plausible")]
    TooFast {
        /// How far the odometry moved.
        moved_m: f64,
        /// In this time.
        dt_s: f64,
        /// What the speed allows.
        allowed_m: f64,
    },
    /// Stamped after the receiver's clock by more than the allowed skew.
    #[error("stamped {ahead_s:.3} s after the aggregator's clock (at most {max_s} s of clock skew)")]
    FromTheFuture {
        /// How far ahead.
        ahead_s: f64,
        /// The allowed skew.
        max_s: f64,
    },
}

impl Implausible {
    /// A short name for counting refusals by reason.
    pub fn reason(&self) -> &'static str {
        match self {
            Self::TooManyBeams { .. } => "too_many_beams",
            Self::NoSuchSensor => "no_such_sensor",
            Self::RangePastSensor { .. } => "range_past_sensor",
            Self::OutsideArea { .. } => "outside_area",
            Self::TooFast { .. } => "too_fast",
            Self::FromTheFuture { .. } => "from_the_future",
        }
    }
}

impl Plausibility {
    /// The bounds of a fleet configuration: its `[fleet]` area, speed and clock skew, its
    /// robots' lasers and its rangefinder.
    pub fn of_config(config: &config::Config) -> Self {
        let f = &config.fleet;
        let lasers = config
            .robots
            .iter()
            .filter_map(|r| Some((r.id.clone(), r.laser.as_ref()?.max_range_m)));
        let laser_max_range_m: BTreeMap<String, f64> = lasers.collect();
        let most_laser_beams = config.robots.iter().filter_map(|r| Some(r.laser.as_ref()?.beams));
        let max_beams = most_laser_beams
            .chain([config.rangefinder.scanlines])
            .max()
            .unwrap_or(0) as usize;
        Self {
            area_half_extent_m: f.area_half_extent_m,
            max_speed_m_s: f.max_speed_m_s,
            max_step_m: f.max_step_m,
            max_clock_skew_ns: (f.max_clock_skew_s * 1e9) as u64,
            max_beams,
            unknown_laser_max_range_m: laser_max_range_m.values().copied().fold(0.0, f64::max),
            laser_max_range_m,
            omnicam_max_range_m: config.rangefinder.max_range_m,
        }
    }

    fn max_range_m(&self, scan: &RangeScan, known_robot: bool) -> Result<f64, Implausible> {
        match scan.sensor {
            SensorKind::Omnicam => Ok(self.omnicam_max_range_m),
            SensorKind::Laser => match self.laser_max_range_m.get(&scan.robot_id) {
                Some(&m) => Ok(m),
                None if !known_robot || self.laser_max_range_m.is_empty() => Ok(self.unknown_laser_max_range_m),
                None => Err(Implausible::NoSuchSensor),
            },
        }
    }

    fn in_area(&self, field: &'static str, p: &proto::Pose2D) -> Result<(), Implausible> {
        let e = self.area_half_extent_m;
        if p.x_m.abs() <= e && p.y_m.abs() <= e {
            return Ok(());
        }
        Err(Implausible::OutsideArea {
            field,
            x_m: p.x_m,
            y_m: p.y_m,
            half_extent_m: e,
        })
    }

    /// Checks one scan against the bounds and the receiver's clock, whatever came before it.
    /// `known_robot`: the robot is in the fleet configuration.
    pub fn check(&self, scan: &RangeScan, known_robot: bool, now_ns: u64) -> Result<(), Implausible> {
        if scan.ranges_m.len() > self.max_beams {
            return Err(Implausible::TooManyBeams {
                beams: scan.ranges_m.len(),
                max: self.max_beams,
            });
        }
        let max_m = self.max_range_m(scan, known_robot)?;
        let bound = max_m * (1.0 + RANGE_SLACK_SHARE) + RANGE_SLACK_M;
        if let Some((beam, &r)) = scan.ranges_m.iter().enumerate().find(|(_, r)| f64::from(**r) > bound) {
            return Err(Implausible::RangePastSensor {
                beam,
                range_m: f64::from(r),
                max_m,
            });
        }
        self.in_area("odometry_pose", &scan.odometry_pose)?;
        if let Some(truth) = &scan.ground_truth_pose {
            self.in_area("ground_truth_pose", truth)?;
        }
        if scan.stamp_ns > now_ns.saturating_add(self.max_clock_skew_ns) {
            return Err(Implausible::FromTheFuture {
                ahead_s: (scan.stamp_ns - now_ns) as f64 * 1e-9,
                max_s: self.max_clock_skew_ns as f64 * 1e-9,
            });
        }
        Ok(())
    }

    /// Checks a scan newer than the robot's last merged one (its odometry pose and stamp, ns;
    /// `None`: its first) against how far the robot can have driven since (a resend or a
    /// replay is judged by its order first, in `admission`).
    pub fn check_motion(&self, scan: &RangeScan, last_odometry: Option<(Pose2, u64)>) -> Result<(), Implausible> {
        if let Some((last_pose, last_ns)) = last_odometry {
            let odometry = Pose2::from(scan.odometry_pose);
            let moved_m = (odometry.x_m - last_pose.x_m).hypot(odometry.y_m - last_pose.y_m);
            let dt_s = scan.stamp_ns.saturating_sub(last_ns) as f64 * 1e-9;
            let allowed_m = self.max_speed_m_s * dt_s + self.max_step_m;
            if moved_m > allowed_m {
                return Err(Implausible::TooFast {
                    moved_m,
                    dt_s,
                    allowed_m,
                });
            }
        }
        Ok(())
    }
}
