//! Faults end to end (issue 29, deliverable 7): a ranger killed while the aggregator is stopped
//! (its outbox sent again, every scan merged once), and `--chaos random` with a simulator
//! driver, a robot service and the aggregator killed. Neither needs root.

use super::{finish, robot, scratch_dir, spawn_run, u, workspace_root};
use serde_json::Value;
use std::path::Path;
use std::time::{Duration, Instant};

const SCENARIO: &str = "tests/data/small_fleet.toml";

/// A count from a service's status file in the run folder (0 while it is not there).
fn status_count(out: &Path, service: &str, field: &str) -> u64 {
    std::fs::read_to_string(out.join("run").join(format!("{service}.status.json")))
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .and_then(|v| v[field].as_u64())
        .unwrap_or(0)
}

/// Polls `condition` every 50 ms for up to 120 s; fails naming `what`.
fn wait_for(what: &str, mut condition: impl FnMut() -> bool) {
    let started = Instant::now();
    while !condition() {
        assert!(started.elapsed() < Duration::from_secs(120), "{what}: not within 120 s");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The pid of this run's aggregator (its command line names the run's output folder).
fn aggregator_pid(out: &Path) -> u32 {
    let out = out.display().to_string();
    let found = std::fs::read_dir("/proc").expect("/proc").flatten().find_map(|entry| {
        let pid: u32 = entry.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(entry.path().join("cmdline")).ok()?;
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_ours = args.get(1).is_some_and(|a| a == "aggregator") && args.contains(&out);
        is_ours.then_some(pid)
    });
    found.expect("this run's aggregator process")
}

fn signal(pid: u32, name: &str) {
    let status = std::process::Command::new("kill")
        .args([&format!("-{name}"), &pid.to_string()])
        .status()
        .expect("kill");
    assert!(status.success(), "kill -{name} {pid}");
}

fn assert_nothing_lost(summary: &Value) {
    assert_eq!(
        (u(&summary["scans_lost"]), u(&summary["unexpected_extra"])),
        (0, 0),
        "{summary}"
    );
    for id in ["t1", "r1", "r2"] {
        let r = robot(summary, id);
        assert_eq!(u(&r["scans_merged"]), u(&r["scans_published"]), "{id}: {r}");
    }
}

#[test]
fn a_ranger_killed_while_the_aggregator_is_stopped_sends_its_outbox_and_nothing_is_lost() {
    let out = scratch_dir("chaos-outbox");
    // Real time: r2 is killed at the first robot's frame 10 while the aggregator is stopped
    // (SIGSTOP); the restarted r2 sends its outbox again before it scans on. (The scans r2
    // sent during the stop wait in the stopped aggregator's socket buffers, so the outbox's
    // copies are refused as duplicates: this shows the replay and exactly-once merging, not
    // a scan only the outbox had — the network-namespace test cuts the link for that.)
    let child = spawn_run(
        Path::new(SCENARIO),
        &out,
        &["--chaos-kill", "r2@10", "--pacing", "real_time"],
    );
    wait_for("the aggregator merging", || {
        status_count(&out, "aggregator", "scans_merged") > 5
    });
    let pid = aggregator_pid(&out);
    signal(pid, "STOP");
    let published_at_stop = status_count(&out, "ranger-r2", "scans_published");
    // The restarted r2 has sent its outbox again.
    wait_for("r2 restarted and its outbox sent", || {
        status_count(&out, "ranger-r2", "outbox_replayed") > 0
    });
    signal(pid, "CONT");
    let summary = finish(child, &out);
    let restarts = summary["restarts"].as_array().expect("restarts");
    assert_eq!(restarts.len(), 1, "{summary}");
    assert_eq!(restarts[0]["service"], "ranger-r2");
    let r2 = robot(&summary, "r2");
    assert!(u(&r2["outbox_replayed"]) > 0, "{r2}");
    assert!(
        summary["refused_by_reason"]["duplicate"].as_u64().unwrap_or(0) > 0,
        "the outbox's copies of merged scans are refused as duplicates: {summary}"
    );
    assert!(
        u(&r2["scans_merged"]) > published_at_stop,
        "r2's scans from before and after its kill merged: {r2}"
    );
    assert_nothing_lost(&summary);
}

#[test]
fn random_chaos_kills_a_driver_a_robot_service_and_the_aggregator_and_nothing_is_lost() {
    let scenario = world::parse_scenario(
        &std::fs::read_to_string(workspace_root().join(SCENARIO)).expect("scenario"),
        SCENARIO,
    )
    .expect("valid scenario");
    // The first seed whose three kills hit a simulator driver, a trainer or ranger and the
    // aggregator (the plan is a pure function of the seed).
    let (seed, plan) = (1..1000u64)
        .find_map(|seed| {
            let plan = orchestration::chaos::random_plan(&format!("random:3:{seed}"), &scenario, &[]).ok()?;
            let targets: Vec<&str> = plan.iter().map(|k| k.target.as_str()).collect();
            let sim = targets.iter().any(|t| t.starts_with("sim-"));
            let robot = targets.iter().any(|t| ["t1", "r1", "r2"].contains(t));
            (sim && robot && targets.contains(&"aggregator")).then_some((seed, plan))
        })
        .expect("a seed with every kind of kill");
    let out = scratch_dir("chaos-random");
    let spec = format!("random:3:{seed}");
    let summary = finish(
        spawn_run(Path::new(SCENARIO), &out, &["--chaos", &spec, "--pacing", "real_time"]),
        &out,
    );
    let killed: Vec<String> = (summary["restarts"].as_array().expect("restarts").iter())
        .map(|r| r["service"].as_str().expect("service").to_owned())
        .collect();
    let planned: Vec<String> = (plan.iter())
        .map(|k| orchestration::chaos::service_of(&scenario, &[], &k.target).expect("a service"))
        .collect();
    assert_eq!(killed, planned, "every planned kill happened, in order: {summary}");
    assert_nothing_lost(&summary);
}

#[test]
fn a_run_whose_scans_are_lost_fails_and_says_so() {
    // Scans the aggregator refuses are published and never merged: lost. Here every moving
    // robot's scans after its first are implausibly fast for a fleet configured to 1 cm/s.
    let dir = scratch_dir("chaos-lost");
    let text = std::fs::read_to_string(workspace_root().join(SCENARIO)).expect("scenario");
    let scenario = dir.join("slow_fleet.toml");
    std::fs::write(
        &scenario,
        text.replacen("[fleet]\n", "[fleet]\nmax_speed_m_s = 0.01\nmax_step_m = 0.0\n", 1),
    )
    .expect("scenario variant");
    let out = dir.join("out");
    let output = spawn_run(&scenario, &out, &[])
        .wait_with_output()
        .expect("wait for omnirange run");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "a run that lost scans must fail: {stderr}");
    assert!(stderr.contains("scans were lost"), "{stderr}");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json")).expect("json");
    assert_eq!(summary["no_scan_lost"], false, "{summary}");
    let lost = u(&summary["scans_lost"]);
    assert!(lost > 10, "{summary}");
    assert_eq!(
        summary["refused_by_reason"]["too_fast"].as_u64(),
        Some(lost),
        "every lost scan is a refused one, by its reason: {summary}"
    );
}
