//! Every zenoh key expression and shared-memory service name, in one place.
//!
//! | key / service | type | publisher | subscribers |
//! |---|---|---|---|
//! | `omnirange/<fleet>/histogram` | `HistogramUpdate` | trainer | rangers (queryable: latest full) |
//! | `omnirange/<fleet>/calibration/<camera_model>` | `CameraCalibration` | trainer | rangers |
//! | `omnirange/<fleet>/robot/<id>/scan` | `RangeScan` | trainer, rangers | aggregator |
//! | `omnirange/<fleet>/map/update` | `MapUpdate` | aggregator | anyone |
//! | `omnirange/<fleet>/map` | `MapSnapshot` (queryable) | aggregator | anyone |
//! | `omnirange/<fleet>/alive/<id>` | liveliness token | every service | aggregator |
//! | `omnirange/<fleet>/<id>/frame` (iceoryx2) | `[u8]` + `FrameHeader` | sim / camera driver | trainer or ranger on the same host |
//! | `omnirange/<fleet>/<id>/laser` (iceoryx2) | `[f32]` + `LaserHeader` | sim / laser driver | trainer on the same host |
//! | `omnirange/<fleet>/<id>/frame_ack` (iceoryx2) | `FrameAck` | trainer or ranger | sim driver (lock-step pacing) |

/// Checks a fleet, robot or camera-model id: 1-64 of `[A-Za-z0-9_-]` (no key-expression
/// wildcards or separators).
pub fn check_id(id: &str) -> Result<(), String> {
    if !id.is_empty() && id.len() <= 64 && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
        Ok(())
    } else {
        Err(format!("'{id}' is not a valid id: 1-64 letters, digits, '_' or '-'"))
    }
}

/// Histogram updates.
pub fn histogram(fleet: &str) -> String {
    format!("omnirange/{fleet}/histogram")
}

/// Calibration of one camera model.
pub fn calibration(fleet: &str, camera_model: &str) -> String {
    format!("omnirange/{fleet}/calibration/{camera_model}")
}

/// Calibrations of every camera model (subscription).
pub fn all_calibrations(fleet: &str) -> String {
    format!("omnirange/{fleet}/calibration/*")
}

/// One robot's scans.
pub fn scan(fleet: &str, robot_id: &str) -> String {
    format!("omnirange/{fleet}/robot/{robot_id}/scan")
}

/// Every robot's scans (subscription).
pub fn all_scans(fleet: &str) -> String {
    format!("omnirange/{fleet}/robot/*/scan")
}

/// The aggregator's pose corrections for one robot ([`crate::PoseCorrection`]).
pub fn pose_correction(fleet: &str, robot_id: &str) -> String {
    format!("omnirange/{fleet}/robot/{robot_id}/pose")
}

/// Map updates.
pub fn map_update(fleet: &str) -> String {
    format!("omnirange/{fleet}/map/update")
}

/// What changed in the map (`MapChanges`).
pub fn map_changes(fleet: &str) -> String {
    format!("omnirange/{fleet}/map/changes")
}

/// The map snapshot queryable.
pub fn map_snapshot(fleet: &str) -> String {
    format!("omnirange/{fleet}/map")
}

/// A service's liveliness token.
pub fn alive(fleet: &str, id: &str) -> String {
    format!("omnirange/{fleet}/alive/{id}")
}

/// Every liveliness token of a fleet (subscription).
pub fn all_alive(fleet: &str) -> String {
    format!("omnirange/{fleet}/alive/*")
}

/// The iceoryx2 service carrying one robot's laser sweeps.
pub fn laser_service(fleet: &str, robot_id: &str) -> String {
    format!("omnirange/{fleet}/{robot_id}/laser")
}

/// The iceoryx2 service carrying a frame consumer's acknowledgements (lock-step pacing).
pub fn ack_service(fleet: &str, robot_id: &str) -> String {
    format!("omnirange/{fleet}/{robot_id}/frame_ack")
}

/// The iceoryx2 service on which a fleet's simulator drivers tell each other where they are
/// on the simulated clock (lock step's barrier).
pub fn sim_clock_service(fleet: &str) -> String {
    format!("omnirange/{fleet}/sim_clock")
}

/// The iceoryx2 service carrying one robot's camera frames.
pub fn frame_service(fleet: &str, robot_id: &str) -> String {
    format!("omnirange/{fleet}/{robot_id}/frame")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_ids() {
        assert_eq!(scan("f1", "r2"), "omnirange/f1/robot/r2/scan");
        assert_eq!(all_scans("f1"), "omnirange/f1/robot/*/scan");
        assert!(check_id("ranger-1_b").is_ok());
        for bad in ["", "a/b", "a*", "$x", "a b", &"x".repeat(65)] {
            assert!(check_id(bad).is_err(), "{bad}");
        }
    }
}
