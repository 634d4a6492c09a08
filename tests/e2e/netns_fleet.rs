//! A fleet across three network namespaces (base station, two robot hosts) with host B's link
//! cut for 5 s and for 60 s (longer than zenoh's 10 s lease) and r1's ranger SIGKILLed and
//! restarted in the middle of the long cut (issue 13, item 6): `tools/netns_fleet.py` does it;
//! this test runs it and checks its summary. Skipped, saying why, where namespaces cannot be
//! made (not root, no `ip`), except under CI (`CI` set: CI runs as root), where that fails.

use crate::{robot, u, workspace_root};
use std::process::Command;

/// Runs `tools/netns_fleet.py` with `extra` and checks what every variant must hold: nothing
/// lost, each robot's published = merged, r1's restarted ranger replayed its outbox, r2 asked
/// the trainer again after at least `cuts` cuts and ends on the trainer's newest histogram.
/// `None` when skipped.
fn netns_fleet(tag: &str, extra: &[&str], cuts: u64) -> Option<()> {
    let out = crate::scratch_dir(tag);
    let run = Command::new("python3")
        .arg(workspace_root().join("tools/netns_fleet.py"))
        .args(["--bin", env!("CARGO_BIN_EXE_omnirange"), "--out"])
        .arg(&out)
        .args(extra)
        .current_dir(workspace_root())
        .output()
        .expect("start python3 tools/netns_fleet.py");
    let stderr = String::from_utf8_lossy(&run.stderr);
    if run.status.code() == Some(77) {
        // CI runs as root on a machine that makes namespaces: there a skip hides a broken test.
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set, and network namespaces cannot be made: {stderr}"
        );
        eprintln!("SKIPPED: network namespaces cannot be made here: {stderr}");
        return None;
    }
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "netns fleet failed: {stdout}\n{stderr}");
    let line: serde_json::Value = serde_json::from_str(stdout.trim()).expect("the script's JSON line");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary/summary.json")).expect("summary.json"))
            .expect("summary JSON");
    let context = format!("{line}");
    assert_eq!(u(&summary["scans_lost"]), 0, "{context}");
    for id in ["t1", "r1", "r2"] {
        let r = robot(&summary, id);
        let published = u(&r["scans_published"]);
        assert!(published > 100, "{id} published {published}: {context}");
        assert_eq!(
            u(&r["scans_merged"]),
            published,
            "{id}: published (robot side) = merged: {context}"
        );
    }
    // The restarted ranger sent its outbox again; the aggregator refused what it had.
    let r1 = robot(&summary, "r1");
    assert!(u(&r1["outbox_replayed"]) > 0, "{context}");
    assert!(u(&summary["refused_by_reason"]["duplicate"]) > 0, "{context}");
    // The ranger that lived through the cuts asked the trainer again after each and ends on
    // the trainer's newest histogram.
    let r2 = robot(&summary, "r2");
    assert!(u(&r2["histogram_refetches"]) >= cuts, "{context}");
    let trainer_last = u(&robot(&summary, "t1")["histogram_versions"][1]);
    assert_eq!(u(&r2["histogram_versions"][1]), trainer_last, "{context}");
    let _ = std::fs::remove_dir_all(&out);
    Some(())
}

#[test]
fn a_fleet_across_hosts_loses_no_scan_to_link_cuts_or_a_ranger_restart() {
    netns_fleet("netns", &["--cut", "15:5", "--cut", "30:60", "--restart-ranger"], 2);
}

/// Issue 29: the same under `--secure` (TLS, one certificate bundle per host, the router
/// enforcing the ACL): the advanced publishers' recovery must pass the access control.
#[test]
fn a_secure_fleet_across_hosts_loses_no_scan_to_a_60_s_link_cut_or_a_ranger_restart() {
    netns_fleet("netns-secure", &["--cut", "15:60", "--restart-ranger", "--secure"], 1);
}
