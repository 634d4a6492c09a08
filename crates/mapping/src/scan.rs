//! A range scan as the map uses it: beams for the occupancy grid and weighted hit points for the
//! scan matcher, with each sensor's range noise model.

use crate::grid::{Beam, BeamKind};

/// A scan point in the robot frame with its weight (1 / variance of its range).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WeightedPoint {
    /// Forward, metres.
    pub x_m: f64,
    /// Left, metres.
    pub y_m: f64,
    /// Weight, > 0.
    pub weight: f64,
}

/// Range standard deviation of the omnicam at a distance: about half a pixel of range, which
/// grows with the square of the distance (≈1 cm at 1 m, ≈6 cm at 3.8 m at 1024x768).
pub fn omnicam_sigma_m(range_m: f64) -> f64 {
    0.01 + 0.004 * range_m * range_m
}

/// Range standard deviation of the laser, metres.
pub const LASER_SIGMA_M: f64 = 0.02;

/// Which sensor measured a scan (it picks the range noise model).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RangeSensor {
    /// The colour rangefinder on an omnicam: [`omnicam_sigma_m`].
    Omnicam,
    /// A laser scanner: [`LASER_SIGMA_M`].
    Laser,
}

impl RangeSensor {
    /// Range standard deviation at `range_m`, metres.
    pub fn sigma_m(self, range_m: f64) -> f64 {
        match self {
            RangeSensor::Omnicam => omnicam_sigma_m(range_m),
            RangeSensor::Laser => LASER_SIGMA_M,
        }
    }
}

/// A scan as the grid (beams) and the matcher (weighted hit points, robot frame) use it.
#[derive(Debug, Clone, Default)]
pub struct ScanData {
    /// Every beam.
    pub beams: Vec<Beam>,
    /// The hits as matcher points.
    pub points: Vec<WeightedPoint>,
}

impl ScanData {
    /// Adds a beam of `sensor`; a hit also becomes a matcher point weighted 1/σ².
    pub fn push(&mut self, bearing_rad: f64, range_m: f64, kind: BeamKind, sensor: RangeSensor) {
        let sigma_m = sensor.sigma_m(range_m);
        if kind == BeamKind::Hit {
            self.points.push(WeightedPoint {
                x_m: range_m * bearing_rad.cos(),
                y_m: range_m * bearing_rad.sin(),
                weight: sigma_m.powi(-2),
            });
        }
        self.beams.push(Beam {
            bearing_rad,
            range_m,
            kind,
            laser: sensor == RangeSensor::Laser,
        });
    }

    /// A scan of `sensor` from (bearing, range, kind) beams.
    pub fn of_beams(sensor: RangeSensor, beams: impl IntoIterator<Item = (f64, f64, BeamKind)>) -> Self {
        let mut data = Self::default();
        for (bearing_rad, range_m, kind) in beams {
            data.push(bearing_rad, range_m, kind, sensor);
        }
        data
    }
}
