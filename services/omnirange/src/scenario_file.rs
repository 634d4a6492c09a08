//! Reading scenario and configuration files from disk.

use anyhow::{Context, Result};
use std::path::Path;
use world::{Scenario, parse_scenario};

/// Reads and validates a scenario file; errors name the file, line and field.
pub fn load(path: &Path) -> Result<Scenario> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read scenario {}", path.display()))?;
    Ok(parse_scenario(&text, &path.display().to_string())?)
}

/// Reads and validates a fleet configuration file (no world); errors name the file, line and
/// field.
pub fn load_config(path: &Path) -> Result<config::Config> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read configuration {}", path.display()))?;
    Ok(config::parse_config(&text, &path.display().to_string())?)
}
