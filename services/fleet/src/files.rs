//! Files written whole or not at all: write to a temporary name in the same directory, then
//! rename over the target (readers never see half a map or half a report). Every file
//! omnirange writes goes through [`write_atomic`].

use crate::error::{FileOp, OnFile, ServiceError};
use std::io::Write as _;
use std::path::Path;

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
    }
    std::fs::rename(&tmp, path)
}

/// Writes `bytes` to `path` atomically and durably, as a database writes its log (issue 29):
/// the temporary file is created with `mode` (so a key is never readable by others, not even
/// for a moment), written and fsynced, renamed over the target, and the folder fsynced so the
/// rename itself survives a power cut. For state a restart goes on from; maps and status files
/// use [`write_atomic`] (written every few seconds, rebuilt by a replay).
pub fn write_durable(path: &Path, bytes: &[u8], mode: u32) -> std::io::Result<()> {
    use std::os::unix::fs::OpenOptionsExt as _;
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(mode)
            .open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)?;
    sync_dir(dir)
}

/// Fsyncs a folder (a file created, renamed or removed in it survives a power cut).
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

/// Writes `value` as pretty JSON to `path` durably ([`write_durable`], mode 0600).
pub fn write_json_durable<T: serde::Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let text = serde_json::to_vec_pretty(value).map_err(std::io::Error::other)?;
    write_durable(path, &text, 0o600)
}

/// Writes each (name, bytes) into `dir` atomically (a map's PNG, PGM and YAML, say).
pub fn write_file_set(dir: &Path, files: &[(String, Vec<u8>)]) -> crate::error::Result<()> {
    for (name, bytes) in files {
        let path = dir.join(name);
        write_atomic(&path, bytes).on_file(FileOp::Write, &path)?;
    }
    Ok(())
}

/// Writes `value` as pretty JSON to `path` atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let text = serde_json::to_vec_pretty(value).map_err(std::io::Error::other)?;
    write_atomic(path, &text)
}

/// Reads a JSON file written by [`write_json`].
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> crate::error::Result<T> {
    let text = std::fs::read(path).on_file(FileOp::Read, path)?;
    serde_json::from_slice(&text).map_err(|e| ServiceError::content(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt as _;

    #[test]
    fn a_durable_write_replaces_the_file_whole_with_the_mode_it_was_created_with() {
        let dir = std::env::temp_dir().join(format!("omr-durable-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("state.json");
        std::fs::write(&path, b"old").expect("old");
        write_durable(&path, b"new state", 0o600).expect("durable write");
        assert_eq!(std::fs::read(&path).expect("read"), b"new state");
        let mode = std::fs::metadata(&path).expect("metadata").permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "created 0600, not chmodded after");
        let leftovers = std::fs::read_dir(&dir).expect("list").count();
        assert_eq!(leftovers, 1, "no temporary file left behind");
        // A folder that is not there: an error, not a panic, and nothing half written.
        assert!(write_durable(&dir.join("missing/state.json"), b"x", 0o600).is_err());
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
