//! `omnirange replay` (issue 15): the scans of a recording (`observe`'s raw channels) sent
//! again over zenoh, on their recorded keys, to a fresh aggregator that writes the map. With
//! their recorded spacing (log times), or as fast as the aggregator takes them (`fast`).
//!
//! The aggregator runs in this process with its own loopback zenoh endpoint, so a replay
//! never reaches a live fleet. It is the service itself (admission, localisation, map files),
//! not a copy of its logic: the replayed map is what that aggregator would have made of the
//! scans in that order. The recording is read whole into memory (the `mcap` crate reads a
//! byte slice; mapping a large file would take `unsafe`).

use crate::error::{Result, RunError};
use fleet::aggregator::{AggregatorConfig, AggregatorReport};
use fleet::error::{FileOp, OnFile, ServiceError};
use fleet::report_dir::ReportDir;
use fleet::{Shutdown, observe::RAW_ENCODING};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use transport::{ZenohConfig, ZenohSetup};

/// What to replay and where.
#[derive(Debug, Clone)]
pub struct ReplayConfig {
    /// The fleet configuration the recording was made with (its robots are admitted); `None`:
    /// the one the recording carries (`observe::RecordedConfiguration`).
    pub config: Option<config::Config>,
    /// The MCAP recording.
    pub recording: PathBuf,
    /// The map folder (the aggregator's `--out`); its reports go to `out/run`.
    pub out_dir: PathBuf,
    /// Send as fast as possible instead of with the recorded spacing.
    pub fast: bool,
}

/// What the replay did.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct ReplayReport {
    /// Scans sent again.
    pub scans_sent: u64,
    /// Messages of the recording that are not scans (left out).
    pub other_messages: u64,
    /// Seconds the recording spans.
    pub recorded_s: f64,
    /// Seconds the replay took.
    pub replay_s: f64,
    /// The aggregator's report.
    pub aggregator: AggregatorReport,
}

/// A recorded scan: its key, log time and bytes.
struct Recorded {
    key: String,
    log_time_ns: u64,
    bytes: Vec<u8>,
}

/// The configuration of a recording's bytes (`path` for errors).
fn recorded_configuration(bytes: &[u8], path: &Path) -> Result<config::Config> {
    let Some(c) = fleet::observe::RecordedConfiguration::of_recording(bytes)? else {
        return Err(RunError::Replay(format!(
            "{} carries no fleet configuration (recorded without one): give --scenario or --config",
            path.display()
        )));
    };
    let origin = format!("{} (in {})", c.origin, path.display());
    match c.kind.as_str() {
        "scenario" => Ok(world::parse_scenario(&c.text, &origin)?.config()),
        "config" => Ok(config::parse_config(&c.text, &origin)?),
        other => Err(RunError::Replay(format!(
            "{}: unknown configuration kind '{other}'",
            path.display()
        ))),
    }
}

/// The scans of a recording, in log-time order; the other messages counted.
fn recorded_scans(path: &Path, bytes: &[u8]) -> Result<(Vec<Recorded>, u64)> {
    let mut scans = Vec::new();
    let mut others = 0;
    for message in mcap::MessageStream::new(bytes)
        .map_err(|e| ServiceError::codec(format!("{} is not an MCAP file", path.display()), e))?
    {
        let message =
            message.map_err(|e| ServiceError::codec(format!("reading a message of {}", path.display()), e))?;
        let is_scan = message.channel.message_encoding == RAW_ENCODING
            && message
                .channel
                .schema
                .as_ref()
                .is_some_and(|s| s.name == "omnirange.RangeScan");
        if is_scan {
            scans.push(Recorded {
                key: message.channel.topic.clone(),
                log_time_ns: message.log_time,
                bytes: message.data.into_owned(),
            });
        } else {
            others += 1;
        }
    }
    scans.sort_by_key(|s| s.log_time_ns);
    Ok((scans, others))
}

/// Replays the recording's scans into a fresh aggregator; returns when it has written the map.
pub fn run(config: ReplayConfig) -> Result<ReplayReport> {
    let bytes = std::fs::read(&config.recording).on_file(FileOp::Read, &config.recording)?;
    let fleet_config = match &config.config {
        Some(c) => c.clone(),
        None => recorded_configuration(&bytes, &config.recording)?,
    };
    let (scans, other_messages) = recorded_scans(&config.recording, &bytes)?;
    drop(bytes);
    if scans.is_empty() {
        return Err(RunError::Replay(format!(
            "{} holds no omnirange scans (no channel with schema omnirange.RangeScan)",
            config.recording.display()
        )));
    }
    let run_dir = config.out_dir.join("run");
    std::fs::create_dir_all(&run_dir).on_file(FileOp::Create, &run_dir)?;
    let report = ReportDir {
        dir: run_dir.clone(),
        name: "aggregator".into(),
    };
    let _ = std::fs::remove_file(report.ready_path());
    let state_dir = config.out_dir.join(fleet::aggregator::STATE_DIR);
    if state_dir.exists() {
        // A fresh aggregator: an earlier replay's scan log is not this one's.
        std::fs::remove_dir_all(&state_dir).on_file(FileOp::Remove, &state_dir)?;
    }
    let aggregator = AggregatorConfig {
        config: fleet_config,
        zenoh: ZenohSetup::Endpoints(ZenohConfig {
            mode: "peer".into(),
            listen: vec!["tcp/127.0.0.1:0".into()],
            connect: vec![],
            security: None,
        }),
        report: report.clone(),
        out_dir: config.out_dir.clone(),
        drain_quiet: Duration::from_millis(750),
    };
    let shutdown = Shutdown::new();
    let handle = {
        let shutdown = shutdown.clone();
        std::thread::spawn(move || fleet::aggregator::run(aggregator, &shutdown))
    };
    let started = Instant::now();
    while !report.ready_path().exists() {
        if handle.is_finished() || started.elapsed() > Duration::from_secs(60) {
            shutdown.trigger();
            let e = handle
                .join()
                .map_err(|_| RunError::Replay("the replay's aggregator panicked".into()))?;
            e?;
            return Err(RunError::Replay("the replay's aggregator did not become ready".into()));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let listen = fleet::report_dir::read_ready(&report.ready_path())?.listen;
    let sent = fleet::service_runtime()
        .map_err(ServiceError::Runtime)?
        .block_on(send(&scans, &listen, config.fast));
    // Let it merge what it has, then stop it: it writes the map files at shutdown.
    let expected = scans.len() as u64;
    let waited = Instant::now();
    while crate::summary::scans_handled(&run_dir) < expected && waited.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(50));
    }
    shutdown.trigger();
    let aggregator = handle
        .join()
        .map_err(|_| RunError::Replay("the replay's aggregator panicked".into()))??;
    let replay_s = sent?;
    let first = scans.first().map_or(0, |s| s.log_time_ns);
    let last = scans.last().map_or(0, |s| s.log_time_ns);
    Ok(ReplayReport {
        scans_sent: expected,
        other_messages,
        recorded_s: (last - first) as f64 / 1e9,
        replay_s,
        aggregator,
    })
}

/// Puts every scan on its key through a session linked to the aggregator.
async fn send(scans: &[Recorded], aggregator: &[String], fast: bool) -> Result<f64> {
    let session = ZenohSetup::Endpoints(ZenohConfig {
        mode: "peer".into(),
        listen: vec![],
        connect: aggregator.to_vec(),
        security: None,
    })
    .open()
    .await?;
    // The aggregator's subscription must have reached this session before the first put.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let started = Instant::now();
    let first = scans.first().map_or(0, |s| s.log_time_ns);
    for scan in scans {
        if !fast {
            let due = Duration::from_nanos(scan.log_time_ns - first);
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                tokio::time::sleep(wait).await;
            }
        }
        transport::publish_bytes(&session, &scan.key, scan.bytes.clone()).await?;
    }
    let took = started.elapsed().as_secs_f64();
    transport::close(&session).await?;
    Ok(took)
}
