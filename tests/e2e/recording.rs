//! Recordings and the live view (issue 15): a run with `--record` and `--foxglove`; a Foxglove
//! WebSocket client written from the protocol spec (`clients/python/examples/foxglove_probe.py`)
//! receives messages of every kind of channel while the run goes; afterwards the reference
//! MCAP reader (PyPI `mcap`) finds every published scan in the recording, and the Foxglove
//! schemas; `omnirange replay` of it into a fresh aggregator gives the run's map back.

use crate::python_client::{python, run_ok};
use crate::{robot, scratch_dir, u, workspace_root};
use serde_json::Value;
use std::process::Command;

/// The live view's kinds of channel, each of which must deliver a message.
const WANTED: [&str; 4] = [
    "foxglove.LaserScan",
    "foxglove.FrameTransform",
    "foxglove.Grid",
    "omnirange.RangeScan",
];

#[test]
fn a_recorded_run_holds_every_scan_the_live_view_serves_every_channel_and_a_replay_gives_the_map_back() {
    let python = python(); // the venv first: making it takes longer than the run
    let out = scratch_dir("recording");
    let mcap = out.join("run.mcap");
    let mcap_arg = mcap.display().to_string();
    // Port 0: the observer binds one and names it in its status before it is ready (no
    // free-port race).
    let run = crate::spawn_run(
        &workspace_root().join("tests/data/small_fleet.toml"),
        &out,
        &[
            "--pacing",
            "real_time",
            "--record",
            &mcap_arg,
            "--foxglove",
            "127.0.0.1:0",
        ],
    );
    crate::wait_until_exists(&out.join("run/observer.ready"), "the observer");
    let status: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run/observer.status.json")).expect("observer status"))
            .expect("json");
    let port = status["foxglove_port"].as_u64().expect("the bound Foxglove port");
    let live = format!("127.0.0.1:{port}");
    let probe = run_ok(
        Command::new(&python)
            .arg(workspace_root().join("clients/python/examples/foxglove_probe.py"))
            .arg(format!("ws://{live}"))
            // Until every kind of channel has sent a message (a loaded machine starts the
            // fleet slowly), a minute at most.
            .args(["--seconds", "60", "--until-schemas", &WANTED.join(",")]),
        "foxglove_probe.py",
    );
    let live_view: Value = serde_json::from_slice(&probe.stdout).expect("probe JSON");
    let topics = live_view["topics"].as_object().expect("topics");
    let schema_count = |schema: &str| -> u64 {
        topics
            .values()
            .filter(|t| t["schema"] == schema)
            .map(|t| u(&t["messages"]))
            .sum()
    };
    for schema in WANTED {
        assert!(
            schema_count(schema) > 0,
            "no {schema} message in the live view: {live_view}"
        );
    }
    let output = run.wait_with_output().expect("run exit");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let summary: Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).expect("summary")).expect("json");
    let inspected = run_ok(
        Command::new(&python)
            .arg(workspace_root().join("clients/python/examples/inspect_recording.py"))
            .arg(&mcap),
        "inspect_recording.py",
    );
    let recording: Value = serde_json::from_slice(&inspected.stdout).expect("inspect JSON");
    for id in ["t1", "r1", "r2"] {
        let published = u(&robot(&summary, id)["scans_published"]);
        assert!(published > 0, "{id} published nothing");
        assert_eq!(
            u(&recording["scans_by_robot"][id]),
            published,
            "every scan {id} published is in the recording: {recording}"
        );
    }
    // The aggregator's pose corrections are recorded too, and decode in the Python client.
    for id in ["r1", "r2"] {
        assert!(
            u(&recording["pose_corrections_by_robot"][id]) > 0,
            "no pose correction for {id} in the recording: {recording}"
        );
    }
    let schemas = recording["schemas"].to_string();
    for schema in ["foxglove.LaserScan", "foxglove.FrameTransform", "foxglove.Grid"] {
        assert!(schemas.contains(schema), "{schema} missing: {schemas}");
    }
    // Replayed into a fresh aggregator, the recording gives the run's map back (with the
    // fleet configuration the recording carries: no scenario given).
    let replay_dir = out.join("replay");
    let replayed = crate::omnirange(&[
        "replay",
        &mcap_arg,
        "--out",
        &replay_dir.display().to_string(),
        "--fast",
    ]);
    assert!(
        replayed.status.success(),
        "{}",
        String::from_utf8_lossy(&replayed.stderr)
    );
    let (recorded_map, replayed_map) = (pgm(&out.join("map.pgm")), pgm(&replay_dir.join("map.pgm")));
    assert_eq!(recorded_map.0, replayed_map.0, "map sizes");
    // Over the cells either map knows (205: unknown), not the empty surroundings.
    let known: Vec<(&u8, &u8)> = recorded_map
        .1
        .iter()
        .zip(&replayed_map.1)
        .filter(|(a, b)| **a != 205 || **b != 205)
        .collect();
    let same = known.iter().filter(|(a, b)| a == b).count();
    let share = same as f64 / known.len() as f64;
    assert!(known.len() > 1000, "the maps know {} cells", known.len());
    assert!(
        share >= 0.99,
        "only {:.2} % of the known cells are identical",
        100.0 * share
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// A P5 PGM's size and pixels.
fn pgm(path: &std::path::Path) -> ((usize, usize), Vec<u8>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut fields = Vec::new();
    let mut at = 0;
    while fields.len() < 4 {
        while bytes[at].is_ascii_whitespace() {
            at += 1;
        }
        let start = at;
        while !bytes[at].is_ascii_whitespace() {
            at += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[start..at]).to_string());
    }
    assert_eq!(fields[0], "P5", "{}", path.display());
    let (w, h): (usize, usize) = (fields[1].parse().expect("width"), fields[2].parse().expect("height"));
    ((w, h), bytes[at + 1..].to_vec())
}
