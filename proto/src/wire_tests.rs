//! The wire as `proto/WIRE.md` specifies it: bincode 2 standard-configuration rules, checked on
//! single values, and the test vectors in `proto/testdata/` (`<name>.bin` and the decoded
//! `<name>.json`), decoded and re-encoded byte for byte. `OMR_WRITE_TESTDATA=1 cargo test -p
//! proto` rewrites the vectors (then review the diff: a changed byte is a wire change).

use crate::messages::{
    CameraCalibration, CellChange, ColourSpace, FreeSpaceRuleWire, HistogramUpdate, MapChanges, MapSnapshot, MapTile,
    MapUpdate, Pose2D, PoseCorrection, RangeModelWire, RangeScan, SensorKind,
};
use crate::{Message, decode, encode};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::PathBuf;

fn body<T: Serialize>(value: &T) -> Vec<u8> {
    bincode::serde::encode_to_vec(value, bincode::config::standard()).expect("encodes")
}

#[test]
fn the_bincode_rules_written_in_wire_md_hold() {
    // Unsigned integers wider than a byte: a varint (< 251: one byte; 251 + u16, 252 + u32,
    // 253 + u64, little-endian).
    assert_eq!(body(&250u64), [250]);
    assert_eq!(body(&251u64), [251, 251, 0]);
    assert_eq!(body(&65_535u32), [251, 255, 255]);
    assert_eq!(body(&65_536u32), [252, 0, 0, 1, 0]);
    assert_eq!(body(&(1u64 << 32)), [253, 0, 0, 0, 0, 1, 0, 0, 0]);
    // Signed: zig-zag (0, -1, 1, -2 … → 0, 1, 2, 3 …), then the varint.
    assert_eq!(body(&-1i64), [1]);
    assert_eq!(body(&1i64), [2]);
    assert_eq!(body(&-200i64), [251, 143, 1]);
    // u8 and i8: one raw byte (two's complement), no varint.
    assert_eq!(body(&255u8), [255]);
    assert_eq!(body(&-1i8), [255]);
    // bool: 0 / 1. f32 / f64: IEEE 754, little-endian.
    assert_eq!(body(&true), [1]);
    assert_eq!(body(&1.5f32), 1.5f32.to_le_bytes());
    assert_eq!(body(&-0.25f64), (-0.25f64).to_le_bytes());
    // Strings: varint byte length, UTF-8. Vectors: varint count, the items. Tuples and structs:
    // the fields in order, nothing between.
    assert_eq!(body(&"r1"), [2, b'r', b'1']);
    assert_eq!(body(&vec![1u8, 2]), [2, 1, 2]);
    assert_eq!(body(&vec![(3u32, 300u64)]), [1, 3, 251, 44, 1]);
    // Option: 0, or 1 then the value.
    assert_eq!(body(&None::<u64>), [0]);
    assert_eq!(body(&Some(7u64)), [1, 7]);
    // Enums: the variant's index as a varint u32, then its fields.
    assert_eq!(body(&SensorKind::Laser), [1]);
    assert_eq!(
        body(&FreeSpaceRuleWire::OneClass { theta: 0.5 }),
        [&[0u8][..], &0.5f64.to_le_bytes()].concat()
    );
}

fn testdata(name: &str, ext: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("testdata")
        .join(format!("{name}.{ext}"))
}

/// The vector `name` decodes to `message`, `message` encodes to it, and its JSON is `message`.
fn check_vector<M: Message + PartialEq + std::fmt::Debug>(name: &str, message: &M) {
    let bytes = encode(message).expect("encodes");
    if std::env::var_os("OMR_WRITE_TESTDATA").is_some() {
        std::fs::create_dir_all(testdata(name, "bin").parent().expect("dir")).expect("testdata dir");
        std::fs::write(testdata(name, "bin"), &bytes).expect("write bin");
        let json = serde_json::to_string_pretty(message).expect("json");
        std::fs::write(testdata(name, "json"), json + "\n").expect("write json");
    }
    let stored = std::fs::read(testdata(name, "bin")).unwrap_or_else(|e| panic!("{name}.bin: {e}"));
    let decoded: M = decode(&stored).unwrap_or_else(|e| panic!("{name}.bin: {e}"));
    let text = std::fs::read_to_string(testdata(name, "json")).unwrap_or_else(|e| panic!("{name}.json: {e}"));
    let from_json: M = json(&text, name);
    assert_eq!(&decoded, message, "{name}.bin decodes to another message");
    assert_eq!(from_json, decoded, "{name}.json and {name}.bin disagree");
    assert_eq!(
        encode(&from_json).expect("encodes"),
        stored,
        "{name}: re-encoding changes bytes"
    );
}

fn json<M: DeserializeOwned>(text: &str, name: &str) -> M {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{name}.json: {e}"))
}

fn tile() -> MapTile {
    MapTile {
        x0_cell: -64,
        y0_cell: 128,
        width: 2,
        height: 2,
        log_odds_q4: vec![-127, 0, 16, 127],
    }
}

#[test]
fn the_test_vectors_decode_and_re_encode_byte_for_byte() {
    check_vector(
        "histogram_update_full",
        &HistogramUpdate {
            fleet: "plant".into(),
            trainer_id: "t1".into(),
            version: 300,
            colour_space: ColourSpace::Hsv,
            bins_per_channel: 16,
            entries: vec![(5, 1000), (1000, 2)],
            total: 1002,
            obstacle_entries: vec![(9, 40)],
            obstacle_total: 40,
            rule: FreeSpaceRuleWire::TwoClass {
                prior_ratio: 1.5,
                min_free_share: 0.001,
            },
            decay: 1.0,
            nonfree_pixels: 20,
            grouped_pixels: 2,
            full: true,
        },
    );
    check_vector(
        "camera_calibration_lookup",
        &CameraCalibration {
            fleet: "plant".into(),
            camera_model_id: "omni1024x768-u900-g342-h931".into(),
            version: 2,
            range_model: RangeModelWire::Lookup {
                radius_px: vec![60.0, 200.5, 330.25],
                distance_m: vec![0.3, 1.25, 3.8],
                viewpoint_height_m: 0.931,
                alpha_px_per_rad: 216.0,
            },
        },
    );
    let scan = RangeScan {
        robot_id: "r1".into(),
        seq: 41,
        stamp_ns: 1_765_756_800_000_000_000,
        sensor: SensorKind::Omnicam,
        bearings_rad: vec![0.0, std::f32::consts::FRAC_PI_2, -std::f32::consts::PI],
        ranges_m: vec![2.5, 3.8, 0.3],
        flags: vec![0, 1, 2],
        odometry_pose: Pose2D {
            x_m: 10.5,
            y_m: -2.25,
            yaw_rad: 0.125,
        },
        ground_truth_pose: None,
        histogram_version: 12,
        calibration_version: 2,
        frame_seq: 41,
    };
    check_vector("range_scan_real_camera", &scan);
    check_vector(
        "range_scan_simulated",
        &RangeScan {
            sensor: SensorKind::Laser,
            ground_truth_pose: Some(Pose2D {
                x_m: 10.0,
                y_m: -2.0,
                yaw_rad: 0.0,
            }),
            ..scan
        },
    );
    check_vector(
        "map_update",
        &MapUpdate {
            fleet: "plant".into(),
            seq: 7,
            resolution_m: 0.05,
            tiles: vec![tile()],
        },
    );
    check_vector(
        "map_snapshot",
        &MapSnapshot {
            fleet: "plant".into(),
            scans_merged: 756,
            resolution_m: 0.05,
            tiles: vec![tile(), MapTile { x0_cell: 0, ..tile() }],
        },
    );
    check_vector(
        "map_changes",
        &MapChanges {
            fleet: "plant".into(),
            seq: 3,
            resolution_m: 0.05,
            stamp_ns: 1_766_000_130_000_000_000,
            cells: vec![
                CellChange {
                    x_cell: 250,
                    y_cell: -3,
                    occupied: true,
                },
                CellChange {
                    x_cell: 251,
                    y_cell: 220,
                    occupied: false,
                },
            ],
        },
    );
    check_vector(
        "pose_correction",
        &PoseCorrection {
            fleet: "plant".into(),
            robot_id: "r2".into(),
            seq: 12,
            frame_seq: 240,
            stamp_ns: 1_766_000_120_000_000_000,
            odometry_pose: [10.5, 6.25, 1.5],
            map_pose: [10.25, 6.5, 1.5625],
        },
    );
}
