//! A range scan: bearing, range and flag per beam; the outlier rejection filter of §3.2.3.

use serde::{Deserialize, Serialize};

/// What a beam's range means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum BeamFlag {
    /// An obstacle boundary was found at the range.
    Hit = 0,
    /// No boundary within the maximum range; the range is the maximum range.
    Max = 1,
    /// The boundary is closer than the minimum range; the range is the minimum range.
    Min = 2,
    /// A hit rejected as an outlier (range kept for inspection, not to be used).
    Rejected = 3,
}

/// One scan of the omnicam rangefinder, in the robot frame.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RangeScan {
    /// Bearing of each beam, radians, counter-clockwise from forward.
    pub bearing_rad: Vec<f64>,
    /// Range of each beam, metres.
    pub range_m: Vec<f64>,
    /// Meaning of each range.
    pub flag: Vec<BeamFlag>,
    /// Image radius of the hit, pixels (NaN without a hit).
    pub hit_radius_px: Vec<f64>,
}

impl RangeScan {
    /// Number of beams.
    pub fn len(&self) -> usize {
        self.range_m.len()
    }

    /// True without beams.
    pub fn is_empty(&self) -> bool {
        self.range_m.is_empty()
    }
}

/// Flags as `Rejected` every hit farther than `rejection_m` from the mean of the hit ranges
/// (the paper's filter: the mean measured distance plus or minus R). Max- and min-range beams
/// are not measurements and neither enter the mean nor get rejected. Returns the mean.
pub fn reject_outliers(scan: &mut RangeScan, rejection_m: f64) -> Option<f64> {
    let hits: Vec<f64> = scan
        .range_m
        .iter()
        .zip(&scan.flag)
        .filter(|(_, f)| **f == BeamFlag::Hit)
        .map(|(r, _)| *r)
        .collect();
    if hits.is_empty() {
        return None;
    }
    let mean = hits.iter().sum::<f64>() / hits.len() as f64;
    for (range, flag) in scan.range_m.iter().zip(scan.flag.iter_mut()) {
        if *flag == BeamFlag::Hit && (range - mean).abs() > rejection_m {
            *flag = BeamFlag::Rejected;
        }
    }
    Some(mean)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outliers_beyond_r_of_the_mean_are_flagged_not_removed() {
        let mut scan = RangeScan {
            bearing_rad: (0..6).map(f64::from).collect(),
            range_m: vec![1.0, 1.2, 0.8, 3.6, 3.8, 0.3],
            flag: vec![
                BeamFlag::Hit,
                BeamFlag::Hit,
                BeamFlag::Hit,
                BeamFlag::Hit,
                BeamFlag::Max,
                BeamFlag::Min,
            ],
            hit_radius_px: vec![f64::NAN; 6],
        };
        let mean = reject_outliers(&mut scan, 1.25).expect("mean");
        assert!((mean - 1.65).abs() < 1e-12);
        assert_eq!(
            scan.flag,
            vec![
                BeamFlag::Hit,
                BeamFlag::Hit,
                BeamFlag::Hit,
                BeamFlag::Rejected,
                BeamFlag::Max,
                BeamFlag::Min
            ]
        );
        assert_eq!(scan.len(), 6);
        assert_eq!(scan.range_m[3], 3.6);
    }
}
