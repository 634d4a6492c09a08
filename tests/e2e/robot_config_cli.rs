//! A service on a real robot starts from a fleet configuration with no world
//! (`deploy/fleet.toml`): it reaches ready, stops cleanly on SIGTERM, and bad files or a
//! simulator without a world are refused with the file, line and field.

use super::{omnirange, scratch_dir, workspace_root};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const CONFIG: &str = "deploy/fleet.toml";

/// Starts a ranger from `config` for `robot` (intrinsic calibration, no camera), waits until it
/// is ready, stops it with SIGTERM and returns its report.
fn ranger_until_sigterm(config: &str, robot: &str) -> serde_json::Value {
    let run_dir = scratch_dir("robot-config");
    let prefix = format!("omre2e{}_", std::process::id());
    let mut child = Command::new(env!("CARGO_BIN_EXE_omnirange"))
        .args([
            "ranger",
            "--config",
            config,
            "--robot",
            robot,
            "--calibration",
            "intrinsic",
        ])
        .args(["--listen", "tcp/127.0.0.1:0", "--iox-prefix", &prefix, "--run-dir"])
        .arg(&run_dir)
        .current_dir(workspace_root())
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the ranger");
    let ready = run_dir.join(format!("ranger-{robot}.ready"));
    let started = Instant::now();
    while !ready.exists() {
        if let Some(status) = child.try_wait().expect("poll") {
            let out = child.wait_with_output().expect("output");
            panic!("ranger exited ({status}): {}", String::from_utf8_lossy(&out.stderr));
        }
        assert!(started.elapsed() < Duration::from_secs(60), "not ready within 60 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mark: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&ready).expect("ready mark")).expect("json");
    let listen = mark["listen"].as_array().expect("listen");
    assert!(
        listen.iter().any(|e| e
            .as_str()
            .is_some_and(|e| e.starts_with("tcp/127.0.0.1:") && !e.ends_with(":0"))),
        "{mark}"
    );
    let sent = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(sent.success());
    let out = child.wait_with_output().expect("wait");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run_dir.join(format!("ranger-{robot}.report.json"))).expect("report"),
    )
    .expect("report json");
    let _ = std::fs::remove_dir_all(&run_dir);
    report
}

#[test]
fn a_ranger_starts_from_the_example_robot_configuration_and_stops_on_sigterm() {
    let report = ranger_until_sigterm(CONFIG, "r2");
    // The rig comes from the configuration: r2's own camera, calibrated from its mirror model.
    assert_eq!(report["camera_model_id"], "omni640x480-u800-g170-h600", "{report}");
    assert_eq!(report["calibration"], "intrinsic", "{report}");
    assert_eq!(report["scans_published"], 0, "no camera, no scans: {report}");
}

#[test]
fn the_real_robot_example_configures_its_measured_camera() {
    let report = ranger_until_sigterm("deploy/robot-r1.toml", "r1");
    assert_eq!(report["camera_model_id"], "omni1280x960-u850-g420-h740", "{report}");
    assert_eq!(report["calibration"], "intrinsic", "{report}");
    assert!(
        report["max_range_radius_px"].as_f64().is_some_and(|r| r > 100.0),
        "{report}"
    );
}

#[test]
fn a_bad_configuration_and_a_simulator_without_a_world_are_refused_with_where_and_why() {
    let dir = scratch_dir("robot-config-bad");
    let text = std::fs::read_to_string(workspace_root().join(CONFIG)).expect("config");
    let bad = text.replace("viewpoint_height_m = 0.6", "viewpoint_height_m = -0.6");
    let line = bad.lines().position(|l| l.contains("= -0.6")).expect("line") + 1;
    let path = dir.join("bad.toml");
    std::fs::write(&path, bad).expect("write");
    let run_dir = dir.join("run");
    let path_text = path.display().to_string();
    let run_text = run_dir.display().to_string();
    let out = omnirange(&[
        "ranger",
        "--config",
        &path_text,
        "--robot",
        "r2",
        "--run-dir",
        &run_text,
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "bad.toml:{line}: robots[2].camera.viewpoint_height_m: -0.6 must be a finite number > 0"
        )),
        "{err}"
    );
    let out = omnirange(&["sim", "--config", CONFIG, "--robot", "r1", "--run-dir", &run_text]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("the simulator needs a world"), "{err}");
    let out = omnirange(&["ranger", "--config", CONFIG, "--robot", "r9", "--run-dir", &run_text]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("robot 'r9' is not in the configuration"), "{err}");
}

/// `omnirange certs` writes one bundle per host (no robot holds the router's key or another
/// robot's), and options that would silently drop TLS or the ACL are refused (issue 29).
#[test]
fn certs_come_in_one_bundle_per_host_and_options_that_would_drop_tls_are_refused() {
    let dir = scratch_dir("certs-cli");
    let out_text = dir.join("certs").display().to_string();
    let made = omnirange(&["certs", "--config", CONFIG, "--out", &out_text, "--valid-days", "30"]);
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let listing = |bundle: &str| -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir.join("certs/hosts").join(bundle))
            .unwrap_or_else(|e| panic!("bundle {bundle}: {e}"))
            .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
            .collect();
        names.sort();
        names
    };
    let r1 = listing("robot-r1");
    assert_eq!(r1, ["ca.pem", "ranger-r1.key", "ranger-r1.pem"]);
    assert!(listing("base").contains(&"router.key".to_owned()));
    assert!(dir.join("certs/ca/ca.key").exists() && dir.join("certs/acl.json").exists());
    let renewed = omnirange(&["certs", "--config", CONFIG, "--out", &out_text, "--renew"]);
    assert!(renewed.status.success(), "{}", String::from_utf8_lossy(&renewed.stderr));
    // A zenoh configuration file beside TLS options, and a TLS router without an ACL.
    let refused = omnirange(&[
        "ranger",
        "--config",
        CONFIG,
        "--robot",
        "r1",
        "--zenoh-config",
        "deploy/zenoh/robot.json5",
        "--tls-dir",
        &out_text,
        "--tls-name",
        "ranger-r1",
    ]);
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("--zenoh-config") && err.contains("cannot be used with"),
        "{err}"
    );
    let router = omnirange(&["router", "--tls-dir", &out_text]);
    assert!(!router.status.success());
    let err = String::from_utf8_lossy(&router.stderr);
    assert!(err.contains("--acl"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
