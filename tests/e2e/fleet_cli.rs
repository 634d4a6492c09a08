//! `omnirange run` end to end: every service a real child process, real zenoh on loopback and
//! real iceoryx2 shared memory.

use super::{robot, scratch_dir, u, workspace_root};
use serde_json::Value;
use std::process::{Child, Command};

const SCENARIO: &str = "tests/data/small_fleet.toml";

fn start_run(out: &std::path::Path, extra: &[&str]) -> Child {
    super::spawn_run(std::path::Path::new(SCENARIO), out, extra)
}

use super::finish;

fn f1(robot: &Value) -> f64 {
    robot["map"]["occupied_f1"].as_f64().expect("map F1")
}

#[test]
fn two_runs_at_once_each_merge_every_scan_and_match_the_offline_maps() {
    let outs = [scratch_dir("fleet-a"), scratch_dir("fleet-b")];
    let children: Vec<Child> = outs.iter().map(|o| start_run(o, &[])).collect();
    let summaries: Vec<Value> = children.into_iter().zip(&outs).map(|(c, o)| finish(c, o)).collect();

    let scenario = world::parse_scenario(
        &std::fs::read_to_string(workspace_root().join(SCENARIO)).expect("scenario"),
        SCENARIO,
    )
    .expect("valid scenario");
    let offline = eval::map_building::run_mapping(scenario, None).expect("offline mapping");
    let offline_f1 = |sensor: eval::map_building::Sensor| {
        offline
            .runs
            .iter()
            .find(|r| r.sensor == sensor && r.localisation == eval::map_building::PoseSource::GroundTruth)
            .expect("run")
            .map
            .occupied_f1
    };

    for (summary, out) in summaries.iter().zip(&outs) {
        assert_eq!(summary["no_scan_lost"], true, "{summary}");
        // If the two runs saw each other, the merged counts would exceed the published ones.
        assert_eq!(summary["robots"].as_array().expect("robots").len(), 3);
        for id in ["t1", "r1", "r2"] {
            let r = robot(summary, id);
            assert_eq!(u(&r["scans_merged"]), u(&r["scans_published"]), "{id}: {r}");
            assert_eq!(u(&r["frames_dropped"]), 0, "{id}: {r}");
            assert_eq!(
                u(&r["frames_used"]),
                u(&r["frames_published"]),
                "{id}: lock step uses every frame"
            );
        }
        let t1 = robot(summary, "t1");
        assert_eq!(
            u(&t1["scans_published"]),
            u(&t1["frames_published"]),
            "one laser scan per frame"
        );
        assert!(u(&robot(summary, "r1")["scans_published"]) > 10);
        assert_eq!(robot(summary, "r1")["calibration"], "published");
        assert_eq!(robot(summary, "r2")["calibration"], "intrinsic");
        // The trainer's laser map equals the offline laser map (same sweeps, same poses); the
        // ranger with the trainer's rig on its route is within 0.05 of the offline omnicam map.
        let laser = offline_f1(eval::map_building::Sensor::Laser);
        assert!(
            (f1(t1) - laser).abs() < 0.01,
            "trainer F1 {} vs offline {laser}",
            f1(t1)
        );
        let omni = offline_f1(eval::map_building::Sensor::Omnicam);
        let r1 = f1(robot(summary, "r1"));
        assert!((r1 - omni).abs() < 0.05, "r1 F1 {r1} vs offline omnicam {omni}");
        let merged = summary["merged_map"]["occupied_f1"].as_f64().expect("merged F1");
        assert!(merged > 0.85, "merged map F1 {merged}");
        let p50 = summary["latency_ms"]["p50"].as_f64().expect("latency");
        assert!(p50 > 0.0, "latency measured");
        for file in [
            "map.png",
            "map.pgm",
            "map.yaml",
            "map_r1.png",
            "map_t1.pgm",
            "summary.md",
        ] {
            assert!(out.join(file).exists(), "{file} in {}", out.display());
        }
        // The plots (issue 15): drawn, linked from the summary, and fed by one line per merge.
        let md = std::fs::read_to_string(out.join("summary.md")).expect("summary.md");
        for plot in [
            "latency_stages.png",
            "merged_over_time.png",
            "histogram_versions.png",
            "position_error.png",
        ] {
            let image = image::open(out.join(plot)).unwrap_or_else(|e| panic!("{plot}: {e}"));
            assert!(image.width() > 400 && image.height() > 300, "{plot}");
            assert!(md.contains(&format!("]({plot})")), "{plot} not linked from summary.md");
        }
        // Every ranger learns where the map has it (issue 30): the aggregator's pose corrections
        // reach it, each for a scan it sent.
        let report = |name: &str| -> Value {
            serde_json::from_str(&std::fs::read_to_string(out.join(format!("run/{name}.report.json"))).expect(name))
                .expect(name)
        };
        assert!(u(&report("aggregator")["pose_corrections_published"]) > 0);
        for ranger in ["ranger-r1", "ranger-r2"] {
            let r = report(ranger);
            assert!(u(&r["pose_corrections_taken"]) > 0, "{ranger}: {r}");
            assert_eq!(u(&r["pose_corrections_refused"]), 0, "{ranger}: {r}");
            assert!(r["map_correction_offset_m"].as_f64().is_some(), "{ranger}: {r}");
            // ... and learns its camera's colours from the map's updates at that pose.
            let taught = &r["map_teaching"];
            assert!(u(&taught["updates"]["updates_taken"]) > 0, "{ranger}: {taught}");
            assert_eq!(u(&taught["updates"]["updates_refused"]), 0, "{ranger}: {taught}");
            assert!(u(&taught["frames_taught"]) > 0, "{ranger}: {taught}");
            assert!(u(&taught["floor_pixels"]) > 0, "{ranger}: {taught}");
        }
        // A static room: the trainer's laser leaves out of matching (almost) nothing as moved
        // in on floor it saw free (issue 33; < 1 % of its points). Its points near the other
        // robots' estimates are counted apart (`points_on_robots`): these robots have no body,
        // so what lies behind them is left out too, as much as timing puts it there.
        let t1_merge = report("aggregator")["robots"]
            .as_array()
            .and_then(|robots| robots.iter().find(|r| r["robot_id"] == "t1").cloned())
            .expect("t1 in the aggregator's report");
        assert!(
            u(&t1_merge["points_moved_in"]) * 100 < u(&t1_merge["merged"]) * 181,
            "{t1_merge}"
        );
        let (rows, torn) = fleet::merge_log::read_merges(&out.join("run").join("merges.csv")).expect("merges.csv");
        assert_eq!(torn, 0);
        assert_eq!(
            rows.len() as u64,
            u(&summary["scans_merged"]),
            "one line per merged scan"
        );
        let timed = rows
            .iter()
            .filter(|r| r.robot_id == "r1" && r.published_ns >= r.received_ns && r.received_ns > 0);
        assert_eq!(
            timed.count() as u64,
            u(&robot(summary, "r1")["scans_merged"]),
            "every r1 scan carries its stage timing"
        );
    }
}

#[test]
fn a_person_walking_beside_the_robots_leaves_no_ghost_and_is_never_matched_against() {
    let scenario = std::path::Path::new("tests/data/small_fleet_walker.toml");
    let out = scratch_dir("fleet-walker");
    let summary = finish(super::spawn_run(scenario, &out, &[]), &out);
    assert_eq!(summary["no_scan_lost"], true, "{summary}");
    let merged = summary["merged_map"]["occupied_f1"].as_f64().expect("merged F1");
    assert!(merged > 0.85, "merged map F1 {merged} against what never moves");
    let moving = &summary["moving_world"];
    let ghosts = &moving["ghosts"];
    assert!(u(&ghosts["occupied_cells"]) > 0, "{moving}");
    assert!(ghosts["share"].as_f64().expect("ghost share") <= 0.01, "{moving}");
    // The trainer's laser saw the walker where it had seen the floor free: left out of matching.
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("run/aggregator.report.json")).expect("aggregator report"),
    )
    .expect("aggregator report");
    let t1 = report["robots"]
        .as_array()
        .and_then(|robots| robots.iter().find(|r| r["robot_id"] == "t1"))
        .expect("t1");
    assert!(u(&t1["points_moved_in"]) > 20, "{t1}");
    // The cells it left went from occupied to free: `map/changes` said so.
    assert!(u(&report["map_changes_published"]) > 0, "{report}");
    assert!(u(&report["map_cells_changed"]) > 0, "{report}");
    // Every object `map/changes` named is in `run/changes.csv` (the report keeps the largest).
    let csv = std::fs::read_to_string(out.join("run/changes.csv")).expect("changes.csv");
    let mut lines = csv.lines();
    assert!(
        lines.next().is_some_and(|h| h.starts_with("id,occupied,cells")),
        "{csv}"
    );
    let ids: std::collections::BTreeSet<&str> = lines
        .filter_map(|l| l.split(',').next())
        .filter(|id| !id.is_empty())
        .collect();
    assert!(!ids.is_empty(), "the walker's trail is named: {csv}");
    assert_eq!(ids.len() as u64, u(&report["changed_objects_named"]), "{csv}");
    assert!(
        ids.len() >= report["changed_objects"].as_array().map_or(0, Vec::len),
        "{csv}"
    );
    let md = std::fs::read_to_string(out.join("summary.md")).expect("summary.md");
    assert!(md.contains("Things move in this world"), "{md}");
}

#[test]
fn a_killed_ranger_leaves_rejoins_and_its_scans_merge_again() {
    let out = scratch_dir("fleet-chaos");
    // Real time (2 frames/s) so that the kill lands mid-route whatever the machine's speed.
    let summary = finish(
        start_run(&out, &["--chaos-kill", "r2@8", "--pacing", "real_time"]),
        &out,
    );
    let restarts = summary["restarts"].as_array().expect("restarts");
    assert_eq!(restarts.len(), 1, "{summary}");
    let restart = &restarts[0];
    assert_eq!(restart["service"], "ranger-r2");
    let ids = |list: &str| -> Vec<String> {
        summary[list]
            .as_array()
            .expect(list)
            .iter()
            .map(|e| e[0].as_str().expect("id").to_owned())
            .collect()
    };
    let count = |list: &Vec<String>, id: &str| list.iter().filter(|x| *x == id).count();
    let (joined, left) = (ids("joined"), ids("left"));
    assert_eq!(count(&joined, "r2"), 2, "joined twice: {joined:?}");
    assert_eq!(count(&left, "r2"), 2, "left at the kill and at the end: {left:?}");
    assert_eq!(count(&left, "aggregator"), 0, "the aggregator kept running");
    let r2 = robot(&summary, "r2");
    let merged_before = u(&restart["merged_when_restarted"]);
    assert!(merged_before > 0, "r2 had merged scans before the kill: {restart}");
    assert!(
        u(&r2["scans_merged"]) > merged_before,
        "r2's scans merge again after the restart: {r2}"
    );
    assert_eq!(r2["restarted"], true);
    assert_eq!(summary["pacing"], "RealTime");
    assert_eq!(
        summary["no_scan_lost"], true,
        "the other robots lost nothing: {summary}"
    );
    for id in ["t1", "r1"] {
        let r = robot(&summary, id);
        assert_eq!(u(&r["scans_merged"]), u(&r["scans_published"]), "{id}");
    }
}

#[test]
fn an_interrupted_run_stops_every_child_and_writes_a_partial_summary() {
    let out = scratch_dir("fleet-interrupt");
    // Real time (2 frames/s): the interrupt lands mid-route.
    let child = start_run(&out, &["--pacing", "real_time"]);
    // Interrupt once r1 (which waits for the trainer's calibration) has had scans merged.
    let status = out.join("run/aggregator.status.json");
    let started = std::time::Instant::now();
    let merged_r1 = || -> u64 {
        std::fs::read_to_string(&status)
            .ok()
            .and_then(|t| serde_json::from_str::<Value>(&t).ok())
            .and_then(|v| v["merged_by_robot"]["r1"].as_u64())
            .unwrap_or(0)
    };
    while merged_r1() < 2 {
        assert!(started.elapsed().as_secs() < 120, "no scan of r1 merged within 120 s");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(sent.success());
    let output = child.wait_with_output().expect("wait for omnirange run");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "an interrupted run exits non-zero");
    assert!(stderr.contains("interrupted"), "{stderr}");
    // No child outlives the supervisor (each has `--run-dir <out>/run` on its command line).
    let left = Command::new("pgrep")
        .args(["-f", &out.join("run").display().to_string()])
        .output()
        .expect("pgrep");
    assert!(
        left.stdout.is_empty(),
        "children left behind: {}",
        String::from_utf8_lossy(&left.stdout)
    );
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json"))
            .expect("summary json");
    assert_eq!(summary["interrupted"], true);
    assert_eq!(
        summary["missing_reports"].as_array().map(Vec::len),
        Some(0),
        "{summary}"
    );
    // Stopped in order, the services drained what was in flight: nothing published was lost.
    assert_eq!(summary["no_scan_lost"], true, "{summary}");
    let r1 = robot(&summary, "r1");
    assert!(u(&r1["scans_merged"]) > 0, "{r1}");
    let full = world::Simulation::frame_count_of(
        &world::parse_scenario(
            &std::fs::read_to_string(workspace_root().join(SCENARIO)).expect("scenario"),
            SCENARIO,
        )
        .expect("valid scenario"),
    );
    assert!(
        u(&r1["frames_published"]) < full,
        "stopped before the route's end: {r1}"
    );
    let md = std::fs::read_to_string(out.join("summary.md")).expect("summary.md");
    assert!(md.contains("**Interrupted**"), "{md}");
    assert!(out.join("map.png").exists());
}

#[test]
fn a_killed_aggregator_replays_its_log_recovers_what_it_missed_and_loses_nothing() {
    let (plain_out, chaos_out) = (scratch_dir("fleet-agg-plain"), scratch_dir("fleet-agg-chaos"));
    // Real time, so that the kill lands mid-route and scans are published while it is down.
    let plain = start_run(&plain_out, &["--pacing", "real_time"]);
    let chaos = start_run(&chaos_out, &["--chaos-kill", "aggregator@10", "--pacing", "real_time"]);
    let (plain, summary) = (finish(plain, &plain_out), finish(chaos, &chaos_out));
    assert_eq!(summary["restarts"][0]["service"], "aggregator", "{summary}");
    assert!(
        u(&summary["restarts"][0]["merged_when_restarted"]) > 0,
        "it had merged scans: {summary}"
    );
    // The log is compacted every 10 scans in this scenario. An instance killed after logging
    // 25 or more had written a snapshot (each is written beside within a few scans' time):
    // the new one restores it and replays only the scans after it. (A loaded host may merge
    // fewer before the kill at frame 10: then the whole short log is replayed.)
    let (restored, replayed) = (
        u(&summary["aggregator_restored_from_snapshot"]),
        u(&summary["aggregator_replayed"]),
    );
    if restored + replayed >= 25 {
        assert!(restored > 0, "the new instance restored a snapshot: {summary}");
    }
    assert!(
        replayed < 30,
        "it replayed only the tail: {restored} restored, {replayed} replayed"
    );

    for id in ["t1", "r1", "r2"] {
        let r = robot(&summary, id);
        assert_eq!(
            u(&r["scans_merged"]),
            u(&r["scans_published"]),
            "{id}: every scan exactly once"
        );
        assert_eq!(r["restarted"], false, "{id}");
    }
    assert_eq!((u(&summary["scans_lost"]), u(&summary["unexpected_extra"])), (0, 0));
    // The kill costs the map nothing: not worse than the run without it by more than 0.005
    // (a real-time run applies its closure searches when they finish, so two runs differ a
    // little either way; one with the kill came out 0.005 better, which is no failure).
    let f1 = |s: &Value| s["merged_map"]["occupied_f1"].as_f64().expect("F1");
    assert!(
        f1(&summary) >= f1(&plain) - 0.005,
        "merged map F1 {} with the kill, {} without",
        f1(&summary),
        f1(&plain)
    );
}

#[test]
fn a_chaos_target_that_is_no_service_of_the_fleet_is_refused_at_start() {
    let out = scratch_dir("fleet-chaos-bad");
    let output = start_run(&out, &["--chaos-kill", "r9@3"])
        .wait_with_output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("r9") && stderr.contains("aggregator or a robot: t1, r1, r2"),
        "{stderr}"
    );
    assert!(!out.join("run/aggregator.ready").exists(), "nothing was started");
}

#[test]
fn a_killed_trainer_goes_on_from_its_saved_model_and_the_rangers_follow_it() {
    let out = scratch_dir("fleet-trainer-chaos");
    let summary = finish(
        start_run(&out, &["--chaos-kill", "t1@10", "--pacing", "real_time"]),
        &out,
    );
    assert_eq!(summary["restarts"][0]["service"], "trainer-t1", "{summary}");
    let read = |name: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(out.join(format!("run/{name}.report.json"))).expect(name))
            .expect("json")
    };
    let trainer = read("trainer-t1");
    let restored = u(&trainer["restored_histogram_version"]);
    assert!(restored > 0, "the new instance went on from the saved model: {trainer}");
    let last = u(&trainer["histogram_version"]);
    assert!(last > restored, "and its versions kept increasing: {restored} → {last}");
    for id in ["r1", "r2"] {
        let ranger = read(&format!("ranger-{id}"));
        assert_eq!(
            u(&ranger["last_histogram_version"]),
            last,
            "{id} follows the restarted trainer"
        );
        assert_eq!(u(&ranger["histogram_refused"]), 0, "{id}: {ranger}");
        // Asked the trainer again when its token was there at start and when it came back.
        assert!(u(&ranger["refetches"]) >= 2, "{id}: {ranger}");
        let r = robot(&summary, id);
        assert_eq!(u(&r["scans_merged"]), u(&r["scans_published"]), "{id}");
    }
}

fn shm_files_of(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn every_child_sigkilled_leaves_no_shared_memory_and_the_next_run_on_the_prefix_works() {
    let prefix = format!("omrkill{}_", std::process::id());
    let (first, second) = (scratch_dir("fleet-killall-1"), scratch_dir("fleet-killall-2"));
    let mut run = start_run(&first, &["--iox-prefix", &prefix, "--pacing", "real_time"]);
    let endpoints = first.join("run/endpoints.json");
    let started = std::time::Instant::now();
    while !endpoints.exists() {
        assert!(run.try_wait().expect("poll").is_none(), "the run ended early");
        assert!(started.elapsed().as_secs() < 120, "not ready");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // Until the drivers have created their frame services (polled, not a fixed sleep).
    while shm_files_of(&prefix).is_empty() {
        assert!(started.elapsed().as_secs() < 120, "the run has no shared memory");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // Every child (they, not the supervisor, carry --name), at once, whatever the order of
    // their options.
    let killed = Command::new("pkill")
        .args([
            "-KILL",
            "-f",
            &format!("(--iox-prefix {prefix}.*--name |--name .*--iox-prefix {prefix}( |$))"),
        ])
        .status()
        .expect("pkill");
    assert!(killed.success());
    let output = run.wait_with_output().expect("run");
    assert!(!output.status.success(), "a run whose children were killed fails");
    assert_eq!(
        shm_files_of(&prefix),
        Vec::<String>::new(),
        "the failed run removed its files"
    );
    let summary = finish(start_run(&second, &["--iox-prefix", &prefix]), &second);
    assert_eq!(summary["no_scan_lost"], true);
    assert_eq!(shm_files_of(&prefix), Vec::<String>::new(), "and so did the next one");
}

#[test]
fn a_service_that_dies_outside_chaos_fails_the_run_with_the_end_of_its_log() {
    let out = scratch_dir("fleet-child-dies");
    let child = start_run(&out, &["--pacing", "real_time"]);
    super::wait_until_exists(&out.join("run/ranger-r1.ready"), "ranger-r1");
    // Not a chaos kill: nobody restarts it, the supervisor must notice and fail the run.
    let run = out.join("run").display().to_string();
    let pattern = format!("ranger .*({run}.*--name ranger-r1( |$)|--name ranger-r1 .*{run})");
    let killed = Command::new("pkill")
        .args(["-KILL", "-f", &pattern])
        .status()
        .expect("pkill");
    assert!(killed.success(), "no process matched {pattern}");
    let output = child.wait_with_output().expect("wait for omnirange run");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "a run whose service died exits non-zero");
    assert!(stderr.contains("service ranger-r1 exited with signal: 9"), "{stderr}");
    // The error names the service's log and quotes its end (its last line; with RUST_LOG=warn
    // it may have none, which the error says).
    assert!(stderr.contains("run/ranger-r1.log"), "{stderr}");
    let log = std::fs::read_to_string(out.join("run/ranger-r1.log")).unwrap_or_default();
    match log.lines().last() {
        Some(last) => assert!(
            stderr.contains(last),
            "the log's last line {last:?} is not in: {stderr}"
        ),
        None => assert!(stderr.contains("(the log is empty"), "{stderr}"),
    }
    let left = Command::new("pgrep")
        .args(["-f", &out.join("run").display().to_string()])
        .output()
        .expect("pgrep");
    assert!(left.stdout.is_empty(), "children left behind");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_second_run_into_the_same_output_folder_is_refused_while_the_first_runs() {
    let out = scratch_dir("fleet-out-lock");
    let first = start_run(&out, &["--pacing", "real_time"]);
    super::wait_until_exists(&out.join("run/aggregator.ready"), "the first run's aggregator");
    let second = super::spawn_run(std::path::Path::new(SCENARIO), &out, &[])
        .wait_with_output()
        .expect("second run");
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "the second run must not start");
    assert!(stderr.contains("is in use by another omnirange run"), "{stderr}");
    assert!(
        out.join("run/aggregator.ready").exists(),
        "the first run's files are untouched"
    );
    let sent = Command::new("kill")
        .args(["-INT", &first.id().to_string()])
        .status()
        .expect("kill");
    assert!(sent.success());
    let _ = first.wait_with_output();
    assert!(!out.join("run.lock").exists(), "the lock goes with its run");
    let _ = std::fs::remove_dir_all(&out);
}
