//! Every `InvalidField` case proto/README.md lists, one row each: a valid test vector
//! (`proto/testdata/*.json`) with one field made invalid, written to the wire *without* the
//! encoder's checks (a foreign or broken publisher), must decode as `InvalidField` naming that
//! field — and `encode` must refuse the same message.

use crate::codec::{DecodeError, ENVELOPE_BYTES, EncodeError, MAGIC, SCHEMA_VERSION};
use crate::messages::{
    CameraCalibration, FreeSpaceRuleWire, HistogramUpdate, MapSnapshot, MapUpdate, PoseCorrection, RangeModelWire,
    RangeScan,
};
use crate::{Message, decode, encode};
use serde::de::DeserializeOwned;

fn vector<M: DeserializeOwned>(name: &str) -> M {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("testdata/{name}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The envelope and the bincode body, no field checks.
fn unchecked<M: Message>(message: &M) -> Vec<u8> {
    let mut out = Vec::with_capacity(ENVELOPE_BYTES);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    out.extend_from_slice(&[M::KIND, 0]);
    out.extend(bincode::serde::encode_to_vec(message, bincode::config::standard()).expect("bincode"));
    out
}

/// `message` is refused as invalid in `field` by both the decoder and the encoder.
fn refused<M: Message + std::fmt::Debug>(case: &str, message: &M, field: &str) {
    match decode::<M>(&unchecked(message)) {
        Err(DecodeError::InvalidField { field: f, reason, .. }) => {
            assert_eq!(
                f, field,
                "{case}: decoded as invalid in {f} ({reason}), expected {field}"
            )
        }
        other => panic!("{case}: expected InvalidField({field}), got {other:?}"),
    }
    match encode(message) {
        Err(EncodeError::InvalidField { field: f, .. }) => assert_eq!(f, field, "{case}: encoder"),
        other => panic!("{case}: the encoder should refuse it, got {other:?}"),
    }
}

/// Changes a lookup model's radii, distances, viewpoint height and alpha.
type LookupEdit = dyn Fn(&mut Vec<f64>, &mut Vec<f64>, &mut f64, &mut f64);

#[test]
fn every_invalid_field_case_of_the_readme_decodes_as_that_error() {
    let scan: RangeScan = vector("range_scan_real_camera");
    decode::<RangeScan>(&unchecked(&scan)).expect("the untouched vector is valid");
    let mut m = scan.clone();
    m.ranges_m[1] = f32::NAN;
    refused("NaN range", &m, "ranges_m[1]");
    let mut m = scan.clone();
    m.ranges_m[0] = -0.5;
    refused("negative range", &m, "ranges_m[0]");
    let mut m = scan.clone();
    m.flags[2] = crate::messages::FLAG_HIT_UNTRUSTED;
    decode::<RangeScan>(&unchecked(&m)).expect("an untrusted hit is a flag");
    m.flags[2] = 5;
    refused("flag > 4", &m, "flags[2]");
    let mut m = scan.clone();
    m.bearings_rad[0] = f32::INFINITY;
    refused("infinite bearing", &m, "bearings_rad[0]");
    let mut m = scan.clone();
    m.flags.pop();
    refused("lengths differ", &m, "ranges_m");
    let mut m = scan.clone();
    m.odometry_pose.yaw_rad = f64::NAN;
    refused("non-finite pose", &m, "odometry_pose");
    let mut m: RangeScan = vector("range_scan_simulated");
    if let Some(p) = m.ground_truth_pose.as_mut() {
        p.x_m = f64::INFINITY;
    } else {
        panic!("the simulated vector carries a ground-truth pose");
    }
    refused("non-finite truth", &m, "ground_truth_pose");
    let mut m = scan.clone();
    m.robot_id = "r1/../t1".into();
    refused("bad id", &m, "robot_id");

    let hist: HistogramUpdate = vector("histogram_update_full");
    decode::<HistogramUpdate>(&unchecked(&hist)).expect("valid");
    let mut m = hist.clone();
    m.entries[1].0 = 16 * 16 * 16;
    refused("bin index beyond the layout", &m, "entries[1]");
    let mut m = hist.clone();
    m.entries.swap(0, 1);
    refused("bins not ascending", &m, "entries[1]");
    let mut m = hist.clone();
    m.total += 1;
    refused("counts do not sum to the total", &m, "total");
    let mut m = hist.clone();
    m.obstacle_total = 0;
    refused("obstacle counts do not sum", &m, "obstacle_total");
    let mut m = hist.clone();
    m.bins_per_channel = 12;
    refused("bins not a power of two", &m, "bins_per_channel");
    let mut m = hist.clone();
    m.rule = FreeSpaceRuleWire::OneClass { theta: 1.5 };
    refused("theta outside [0, 1]", &m, "rule.theta");
    let mut m = hist.clone();
    m.rule = FreeSpaceRuleWire::TwoClass {
        prior_ratio: 0.0,
        min_free_share: 0.01,
    };
    refused("prior ratio 0", &m, "rule.prior_ratio");
    let mut m = hist.clone();
    m.rule = FreeSpaceRuleWire::TwoClass {
        prior_ratio: 1.0,
        min_free_share: 2.0,
    };
    refused("free share > 1", &m, "rule.min_free_share");
    let mut m = hist.clone();
    m.decay = 0.0;
    refused("decay 0", &m, "decay");
    let mut m = hist.clone();
    m.decay = 1.5;
    refused("decay > 1", &m, "decay");
    let mut m = hist.clone();
    m.nonfree_pixels = 0;
    refused("N = 0", &m, "nonfree_pixels");
    let mut m = hist.clone();
    m.grouped_pixels = 0;
    refused("K = 0", &m, "grouped_pixels");
    let mut m = hist.clone();
    m.fleet = String::new();
    refused("empty fleet", &m, "fleet");
    let mut m = hist.clone();
    m.trainer_id = "t 1".into();
    refused("bad trainer id", &m, "trainer_id");

    let cal: CameraCalibration = vector("camera_calibration_lookup");
    decode::<CameraCalibration>(&unchecked(&cal)).expect("valid");
    let with_model = |f: &LookupEdit| {
        let mut m = cal.clone();
        if let RangeModelWire::Lookup {
            radius_px,
            distance_m,
            viewpoint_height_m,
            alpha_px_per_rad,
        } = &mut m.range_model
        {
            f(radius_px, distance_m, viewpoint_height_m, alpha_px_per_rad);
        }
        m
    };
    refused(
        "lookup lengths differ",
        &with_model(&|r, _, _, _| {
            r.pop();
        }),
        "range_model",
    );
    refused(
        "radii not ascending",
        &with_model(&|r, _, _, _| r.swap(0, 1)),
        "range_model.knots[1]",
    );
    refused(
        "viewpoint height 0",
        &with_model(&|_, _, h, _| *h = 0.0),
        "range_model.viewpoint_height_m",
    );
    refused(
        "alpha NaN",
        &with_model(&|_, _, _, a| *a = f64::NAN),
        "range_model.alpha_px_per_rad",
    );
    let mut m = cal.clone();
    m.camera_model_id = "a/b".into();
    refused("bad camera model id", &m, "camera_model_id");

    let update: MapUpdate = vector("map_update");
    decode::<MapUpdate>(&unchecked(&update)).expect("valid");
    let mut m = update.clone();
    m.resolution_m = 0.0;
    refused("resolution 0", &m, "resolution_m");
    let mut m = update.clone();
    m.tiles[0].log_odds_q4.pop();
    refused("tile cells disagree with its size", &m, "tiles[0]");
    let snapshot: MapSnapshot = vector("map_snapshot");
    decode::<MapSnapshot>(&unchecked(&snapshot)).expect("valid");
    let mut m = snapshot.clone();
    m.resolution_m = f64::NAN;
    refused("snapshot resolution NaN", &m, "resolution_m");
    let mut m = snapshot.clone();
    m.fleet = "plant floor".into();
    refused("bad fleet", &m, "fleet");

    let correction: PoseCorrection = vector("pose_correction");
    decode::<PoseCorrection>(&unchecked(&correction)).expect("valid");
    let mut m = correction.clone();
    m.map_pose[0] = f64::NAN;
    refused("map pose NaN", &m, "map_pose");
    let mut m = correction.clone();
    m.odometry_pose[1] = 1.0e5 * 100.0;
    refused("odometry pose 10 000 km away", &m, "odometry_pose");
    let mut m = correction;
    m.robot_id = String::new();
    refused("no robot id", &m, "robot_id");
}
