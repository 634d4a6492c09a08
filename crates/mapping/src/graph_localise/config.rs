//! The pose-graph back end's settings, and the same stated at another scan rate.

use serde::{Deserialize, Serialize};

/// The back end's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraphConfig {
    /// Scans per submap (one graph node each).
    pub submap_scans: usize,
    /// Closed submaps' matchers kept built between closure searches, the most recently used
    /// (the others are built again when a search needs them; a laser submap's is ~2.5 MB).
    pub built_submap_matchers: usize,
    /// The newest submaps that can still move (their scans kept, their nodes free). Older ones
    /// are frozen: their scans go into the robot's frozen map (bounded by the area it covers,
    /// not by time), their nodes are held fixed, and a revisit closes against the frozen map
    /// (issue 29: a long shift in bounded memory and bounded solver cost).
    pub live_submaps: usize,
    /// Older submaps whose origin lies within this of a new one's are closure candidates, metres.
    pub closure_radius_m: f64,
    /// Submaps this close in sequence are neighbours, not a revisit.
    pub closure_min_gap: usize,
    /// A closure's match must explain this weighted share of the submap's points.
    pub closure_min_inlier_fraction: f64,
    /// Correlative search half-width of a closure match, metres (and at most this correction).
    pub closure_search_m: f64,
    /// Correlative search half-width in heading of a closure match, radians.
    pub closure_search_yaw_rad: f64,
    /// Share of a closure match's information believed.
    pub closure_information_scale: f64,
    /// χ² gate of the graph's consistency check (3 degrees of freedom).
    pub closure_chi2_gate: f64,
    /// A closure's weakest direction must carry this share of the information of its
    /// strongest (structure across both axes, not one wall).
    pub closure_min_information_ratio: f64,
    /// A submap with fewer hit points than this searches no closure (an open hall).
    pub closure_min_points: usize,
    /// The front end's relative pose between two submaps is believed this share of the
    /// odometry's covariance where every scan between them matched (the unmatched share keeps
    /// the odometry's): scan-to-map matching drifts far less than the odometry, and a chain
    /// as loose as the odometry lets a wrong closure bend it unnoticed.
    pub matched_covariance_share: f64,
    /// Share of each front-end match's information believed (see
    /// [`crate::localise::ScanLocaliser::believing`]; [`GraphConfig::at_scan_rate`] sets it so the matches
    /// believed per second do not grow with the rate).
    #[serde(default = "one")]
    pub front_information_scale: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for GraphConfig {
    fn default() -> Self {
        Self {
            submap_scans: 10,
            built_submap_matchers: 16,
            live_submaps: 60,
            closure_radius_m: 3.0,
            closure_min_gap: 3,
            closure_min_inlier_fraction: 0.6,
            closure_search_m: 0.6,
            closure_search_yaw_rad: 10f64.to_radians(),
            closure_information_scale: 0.1,
            closure_chi2_gate: 16.3,
            closure_min_information_ratio: 0.05,
            closure_min_points: 150,
            matched_covariance_share: 0.05,
            front_information_scale: 1.0,
        }
    }
}

/// The scan rate [`GraphConfig::default`]'s counts are stated at, scans/s (the shipped 2
/// frames/s: a submap of 10 scans is 5 s of route, 60 live submaps 5 min).
pub const REFERENCE_SCAN_RATE_HZ: f64 = 2.0;

impl GraphConfig {
    /// The default with its submap stated in time, not scans (issue 32): at `scan_rate_hz` a
    /// submap holds as many scans as [`REFERENCE_SCAN_RATE_HZ`]'s 10 take time (5 s of route;
    /// 50 at 10 scans/s), so submaps cover the same stretch — and the live window the same
    /// minutes — at any rate. A rate that is not finite and positive gives the default.
    pub fn at_scan_rate(scan_rate_hz: f64) -> Self {
        let default = Self::default();
        if !(scan_rate_hz.is_finite() && scan_rate_hz > 0.0) {
            return default;
        }
        let scans = (default.submap_scans as f64 * scan_rate_hz / REFERENCE_SCAN_RATE_HZ).round();
        Self {
            submap_scans: scans.clamp(1.0, 10_000.0) as usize,
            front_information_scale: (REFERENCE_SCAN_RATE_HZ / scan_rate_hz).min(1.0),
            ..default
        }
    }
}
