//! End-to-end tests: they run the real `omnirange` executable.
#![allow(clippy::expect_used)] // test helpers: a failed set-up step should fail the test loudly

mod chaos_cli;
mod eval_cli;
mod fleet_cli;
mod netns_fleet;
mod python_client;
mod recording;
mod render_cli;
mod robot_config_cli;

use std::path::PathBuf;
use std::process::{Command, Output};

/// The workspace root (scenarios live there).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A fresh, empty folder for one test's outputs, removed when the test passes (kept for a look
/// when it fails).
pub fn scratch_dir(name: &str) -> Scratch {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let dir = std::env::temp_dir().join(format!("omnirange-e2e-{name}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    Scratch(dir)
}

/// A test's output folder (see [`scratch_dir`]).
#[derive(Debug)]
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = PathBuf;
    fn deref(&self) -> &PathBuf {
        &self.0
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for Scratch {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Waits up to 120 s for `path` to exist (a service's ready mark); fails naming `what`.
pub fn wait_until_exists(path: &std::path::Path, what: &str) {
    let started = std::time::Instant::now();
    while !path.exists() {
        assert!(started.elapsed().as_secs() < 120, "{what} not ready within 120 s");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// Runs `omnirange` with arguments from the workspace root.
pub fn omnirange(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_omnirange"))
        .args(args)
        .current_dir(workspace_root())
        .env("RUST_LOG", "warn")
        .output()
        .expect("start omnirange")
}

/// Robot `id`'s entry in a run's `summary.json`.
pub fn robot<'a>(summary: &'a serde_json::Value, id: &str) -> &'a serde_json::Value {
    summary["robots"]
        .as_array()
        .expect("robots")
        .iter()
        .find(|r| r["robot_id"] == id)
        .unwrap_or_else(|| panic!("robot {id} in {summary}"))
}

/// A count in a JSON report.
pub fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

/// Waits for a run that must succeed and reads its `summary.json`.
pub fn finish(child: std::process::Child, out: &std::path::Path) -> serde_json::Value {
    let output = child.wait_with_output().expect("wait for omnirange run");
    assert!(
        output.status.success(),
        "run into {} failed: {}",
        out.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary json")
}

/// Starts `omnirange run SCENARIO --quiet --out OUT EXTRA…` from the workspace root (stderr piped).
pub fn spawn_run(scenario: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_omnirange"))
        .arg("run")
        .arg(scenario)
        .args(["--quiet", "--out"])
        .arg(out)
        .args(extra)
        .current_dir(workspace_root())
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start omnirange run")
}
