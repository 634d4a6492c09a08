//! End-to-end tests: they run the real `omnirange` executable.
#![allow(clippy::expect_used)] // test helpers: a failed set-up step should fail the test loudly

mod eval_cli;
mod fleet_cli;
mod python_client;
mod render_cli;
mod robot_config_cli;

use std::path::PathBuf;
use std::process::{Command, Output};

/// The workspace root (scenarios live there).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A fresh, empty folder for one test's outputs.
pub fn scratch_dir(name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let dir = std::env::temp_dir().join(format!("omnirange-e2e-{name}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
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
