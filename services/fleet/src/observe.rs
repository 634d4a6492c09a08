//! The observer (issue 15): every zenoh message of a fleet into an MCAP recording and/or a live
//! Foxglove WebSocket server (`foxglove.websocket.v1`), through the Foxglove SDK (its MCAP
//! writer, its server and its message schemas; one `foxglove::Context`, so both sinks get the
//! same channels).
//!
//! Channels:
//! - raw, one per zenoh key (`omnirange/<fleet>/robot/r1/scan`, `…/robot/r1/pose`,
//!   `…/histogram`, `…/calibration/<model>`, `…/map/update`): the message bytes exactly as they crossed the
//!   wire (`proto/WIRE.md`), message encoding `omnirange-bincode`, schema named
//!   `omnirange.<Message>` (encoding `omnirange-wire`; its data names the schema version and
//!   the spec). `omnirange replay` reads these.
//! - `/robots/<id>/scan`: each scan as `foxglove.LaserScan` in the frame `<id>` (beams evenly
//!   spaced from the first bearing to the last, as our scanners make them).
//! - `/tf`: `foxglove.FrameTransform`s in REP 105's chain: `<id>/odom` → `<id>` from each scan's
//!   odometry pose (the robot's own dead reckoning), and `map` → `<id>/odom` from the
//!   aggregator's pose corrections (the identity until the first one), so a robot is drawn
//!   where the fleet's map has it.
//! - `/map`: the merged map as `foxglove.Grid` (field `occupancy`, uint8: 0 free … 100
//!   occupied, 255 unknown), rebuilt from the aggregator's `MapUpdate` tiles at each update.

use crate::Shutdown;
use crate::error::{FileOp, OnFile, Result, ServiceError};
use crate::host::Turn;
use crate::report_dir::ReportDir;
use foxglove::messages::{
    FrameTransform, Grid, LaserScan, PackedElementField, PointCloud, Pose, Quaternion, Timestamp, Vector2, Vector3,
    packed_element_field::NumericType,
};
use foxglove::{Channel, ChannelBuilder, PartialMetadata, RawChannel, Schema};
use proto::{MapTile, MapUpdate, RangeScan, keys};
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use transport::ZenohSetup;

/// Message encoding of the raw channels.
pub const RAW_ENCODING: &str = "omnirange-bincode";

/// The observer's configuration.
#[derive(Debug, Clone)]
pub struct ObserveConfig {
    /// The fleet's name (its key prefix).
    pub fleet: String,
    /// zenoh.
    pub zenoh: ZenohSetup,
    /// Write an MCAP recording here.
    pub record: Option<PathBuf>,
    /// Serve the live view here (host, port).
    pub foxglove: Option<(String, u16)>,
    /// Status and report files.
    pub report: ReportDir,
    /// The fleet's configuration as text, written into the recording (MCAP metadata
    /// `omnirange`: `kind` = `scenario` or `config`, `text`, `origin`) so that a replay needs
    /// nothing else.
    pub configuration: Option<RecordedConfiguration>,
}

/// The configuration a recording carries.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedConfiguration {
    /// `scenario` (a scenario file) or `config` (a fleet configuration without a world).
    pub kind: String,
    /// The file's text.
    pub text: String,
    /// Where it came from.
    pub origin: String,
}

/// Name of the MCAP metadata record with the configuration.
pub const CONFIGURATION_METADATA: &str = "omnirange";

impl RecordedConfiguration {
    fn to_metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("kind".to_owned(), self.kind.clone()),
            ("text".to_owned(), self.text.clone()),
            ("origin".to_owned(), self.origin.clone()),
        ])
    }

    /// The configuration in a recording's bytes, if it carries one.
    pub fn of_recording(mcap_bytes: &[u8]) -> Result<Option<Self>> {
        let Some(summary) =
            mcap::Summary::read(mcap_bytes).map_err(|e| ServiceError::codec("reading the recording's summary", e))?
        else {
            return Ok(None);
        };
        for index in summary
            .metadata_indexes
            .iter()
            .filter(|i| i.name == CONFIGURATION_METADATA)
        {
            let m = mcap::read::metadata(mcap_bytes, index)
                .map_err(|e| ServiceError::codec("reading the recording's metadata", e))?
                .metadata;
            if let (Some(kind), Some(text)) = (m.get("kind"), m.get("text")) {
                return Ok(Some(Self {
                    kind: kind.clone(),
                    text: text.clone(),
                    origin: m.get("origin").cloned().unwrap_or_default(),
                }));
            }
        }
        Ok(None)
    }
}

/// What the observer saw.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct ObserveReport {
    /// Messages recorded, by message kind.
    pub messages: BTreeMap<String, u64>,
    /// Scans per robot.
    pub scans_by_robot: BTreeMap<String, u64>,
    /// Map grids logged.
    pub grids: u64,
    /// Changed cells shown on `/map/changes`.
    #[serde(default)]
    pub cells_changed: u64,
    /// Messages on our keys that did not decode (recorded raw all the same).
    pub decode_rejected: u64,
    /// The live view's port, if served.
    pub foxglove_port: Option<u16>,
}

/// The message kind of a fleet key, if it carries one of ours.
fn kind_of_key(key: &str) -> Option<&'static str> {
    let rest = key.split('/').skip(2).collect::<Vec<_>>();
    match rest.as_slice() {
        ["robot", _, "scan"] => Some("RangeScan"),
        ["robot", _, "pose"] => Some("PoseCorrection"),
        ["histogram"] => Some("HistogramUpdate"),
        ["calibration", _] => Some("CameraCalibration"),
        ["map", "update"] => Some("MapUpdate"),
        ["map", "changes"] => Some("MapChanges"),
        _ => None,
    }
}

struct Observer {
    ctx: Arc<foxglove::Context>,
    raw: HashMap<String, Arc<RawChannel>>,
    scans: HashMap<String, Channel<LaserScan>>,
    tf: Channel<FrameTransform>,
    map: Channel<Grid>,
    /// `/map/changes`: the cells that flipped, as points (`occupied` 1: arrived, 0: left).
    changes: Channel<PointCloud>,
    tiles: BTreeMap<(i64, i64), MapTile>,
    /// Robots whose `map` → `<id>/odom` transform has been logged (the identity at their first
    /// scan, or a correction).
    corrected: std::collections::HashSet<String>,
    resolution_m: f64,
    report: ObserveReport,
}

fn timestamp(ns: u64) -> Option<Timestamp> {
    Some(Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32))
}

fn yaw_quaternion(yaw_rad: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (yaw_rad / 2.0).sin(),
        w: (yaw_rad / 2.0).cos(),
    }
}

impl Observer {
    fn new(ctx: Arc<foxglove::Context>) -> Self {
        Self {
            tf: ChannelBuilder::new("/tf").context(&ctx).build(),
            map: ChannelBuilder::new("/map").context(&ctx).build(),
            changes: ChannelBuilder::new("/map/changes").context(&ctx).build(),
            ctx,
            raw: HashMap::new(),
            scans: HashMap::new(),
            tiles: BTreeMap::new(),
            corrected: std::collections::HashSet::new(),
            resolution_m: 0.05,
            report: ObserveReport::default(),
        }
    }

    fn raw_channel(&mut self, key: &str, kind: &str) -> Result<Arc<RawChannel>> {
        if let Some(c) = self.raw.get(key) {
            return Ok(Arc::clone(c));
        }
        let spec = format!(
            "omnirange wire schema {} (proto/WIRE.md): bincode 2 standard configuration after an 8-byte envelope",
            proto::codec::SCHEMA_VERSION
        );
        let channel = ChannelBuilder::new(key)
            .message_encoding(RAW_ENCODING)
            .schema(Schema::new(
                format!("omnirange.{kind}"),
                "omnirange-wire",
                spec.into_bytes(),
            ))
            .context(&self.ctx)
            .build_raw()
            .map_err(|source| ServiceError::Foxglove {
                what: format!("MCAP channel {key}"),
                source,
            })?;
        self.raw.insert(key.to_owned(), Arc::clone(&channel));
        Ok(channel)
    }

    fn on_sample(&mut self, key: &str, payload: &[u8]) -> Result<()> {
        let Some(kind) = kind_of_key(key) else {
            return Ok(());
        };
        let now = crate::now_ns();
        self.raw_channel(key, kind)?
            .log_with_meta(payload, PartialMetadata { log_time: Some(now) });
        *self.report.messages.entry(kind.to_owned()).or_default() += 1;
        match kind {
            "RangeScan" => match proto::decode::<RangeScan>(payload) {
                Ok(scan) => self.on_scan(&scan, now),
                Err(e) => self.rejected(key, &e.to_string()),
            },
            "MapUpdate" => match proto::decode::<MapUpdate>(payload) {
                Ok(update) => self.on_map_update(update, now),
                Err(e) => self.rejected(key, &e.to_string()),
            },
            "MapChanges" => match proto::decode::<proto::MapChanges>(payload) {
                Ok(changes) => self.on_map_changes(&changes, now),
                Err(e) => self.rejected(key, &e.to_string()),
            },
            "PoseCorrection" => match proto::decode::<proto::PoseCorrection>(payload) {
                Ok(correction) => self.on_pose_correction(&correction, now),
                Err(e) => self.rejected(key, &e.to_string()),
            },
            _ => {}
        }
        Ok(())
    }

    fn rejected(&mut self, key: &str, error: &str) {
        self.report.decode_rejected += 1;
        tracing::warn!(key, error, "recorded raw, but it does not decode");
    }

    fn on_scan(&mut self, scan: &RangeScan, now: u64) {
        let id = scan.robot_id.clone();
        *self.report.scans_by_robot.entry(id.clone()).or_default() += 1;
        let ctx = Arc::clone(&self.ctx);
        let channel = self
            .scans
            .entry(id.clone())
            .or_insert_with(|| ChannelBuilder::new(format!("/robots/{id}/scan")).context(&ctx).build());
        let (first, last) = (
            scan.bearings_rad.first().copied().unwrap_or(0.0),
            scan.bearings_rad.last().copied().unwrap_or(0.0),
        );
        let meta = PartialMetadata { log_time: Some(now) };
        channel.log_with_meta(
            &LaserScan {
                timestamp: timestamp(scan.stamp_ns),
                frame_id: id.clone(),
                pose: Some(Pose {
                    position: Some(Vector3::default()),
                    orientation: Some(yaw_quaternion(0.0)),
                }),
                start_angle: f64::from(first),
                end_angle: f64::from(last),
                ranges: scan.ranges_m.iter().map(|&r| f64::from(r)).collect(),
                intensities: Vec::new(),
            },
            meta,
        );
        // REP 105's chain: map → <id>/odom (the aggregator's correction; the identity until
        // its first one comes) → <id> (the robot's own odometry).
        let odom = format!("{id}/odom");
        if self.corrected.insert(id.clone()) {
            self.log_transform(scan.stamp_ns, "map", &odom, pose::Pose2::default(), now);
        }
        let odometry = pose::Pose2::from(scan.odometry_pose);
        self.log_transform(scan.stamp_ns, &odom, &id, odometry, now);
    }

    /// The aggregator's correction of a robot's odometry: map → `<id>/odom`.
    fn on_pose_correction(&mut self, c: &proto::PoseCorrection, now: u64) {
        let correction = service_cores::pose_correction::map_from_odometry(c);
        self.corrected.insert(c.robot_id.clone());
        self.log_transform(c.stamp_ns, "map", &format!("{}/odom", c.robot_id), correction, now);
    }

    fn log_transform(&self, stamp_ns: u64, parent: &str, child: &str, p: pose::Pose2, now: u64) {
        self.tf.log_with_meta(
            &FrameTransform {
                timestamp: timestamp(stamp_ns),
                parent_frame_id: parent.into(),
                child_frame_id: child.into(),
                translation: Some(Vector3 {
                    x: p.x_m,
                    y: p.y_m,
                    z: 0.0,
                }),
                rotation: Some(yaw_quaternion(p.yaw_rad)),
            },
            PartialMetadata { log_time: Some(now) },
        );
    }

    fn on_map_update(&mut self, update: MapUpdate, now: u64) {
        self.resolution_m = update.resolution_m;
        for tile in update.tiles {
            self.tiles.insert((tile.x0_cell, tile.y0_cell), tile);
        }
        if let Some(grid) = self.grid(now) {
            self.map.log_with_meta(&grid, PartialMetadata { log_time: Some(now) });
            self.report.grids += 1;
        }
    }

    /// The changed cells as a point cloud in the map frame at their cells' centres.
    fn on_map_changes(&mut self, changes: &proto::MapChanges, now: u64) {
        self.report.cells_changed += changes.cells.len() as u64;
        let r = changes.resolution_m;
        let mut data = Vec::with_capacity(changes.cells.len() * 12);
        for c in &changes.cells {
            for v in [
                (c.x_cell as f64 + 0.5) * r,
                (c.y_cell as f64 + 0.5) * r,
                f64::from(u8::from(c.occupied)),
            ] {
                data.extend_from_slice(&(v as f32).to_le_bytes());
            }
        }
        let field = |name: &str, offset: u32| PackedElementField {
            name: name.into(),
            offset,
            r#type: NumericType::Float32 as i32,
        };
        self.changes.log_with_meta(
            &PointCloud {
                timestamp: timestamp(changes.stamp_ns),
                frame_id: "map".into(),
                pose: Some(Pose {
                    position: Some(Vector3::default()),
                    orientation: Some(yaw_quaternion(0.0)),
                }),
                point_stride: 12,
                fields: vec![field("x", 0), field("y", 4), field("occupied", 8)],
                data: data.into(),
            },
            PartialMetadata { log_time: Some(now) },
        );
    }

    /// The tiles so far as one grid (row 0 at the smallest y, as Foxglove draws a Grid).
    fn grid(&self, now: u64) -> Option<Grid> {
        let x0 = self.tiles.values().map(|t| t.x0_cell).min()?;
        let y0 = self.tiles.values().map(|t| t.y0_cell).min()?;
        let x1 = self.tiles.values().map(|t| t.x0_cell + i64::from(t.width)).max()?;
        let y1 = self.tiles.values().map(|t| t.y0_cell + i64::from(t.height)).max()?;
        let (w, h) = ((x1 - x0) as usize, (y1 - y0) as usize);
        let mut data = vec![255u8; w * h];
        for t in self.tiles.values() {
            for row in 0..t.height as usize {
                for col in 0..t.width as usize {
                    let q4 = t.log_odds_q4[row * t.width as usize + col];
                    if q4 == 0 {
                        continue;
                    }
                    let p = 1.0 / (1.0 + (-f64::from(q4) / 16.0).exp());
                    let (gx, gy) = ((t.x0_cell - x0) as usize + col, (t.y0_cell - y0) as usize + row);
                    data[gy * w + gx] = (p * 100.0).round() as u8;
                }
            }
        }
        let r = self.resolution_m;
        Some(Grid {
            timestamp: timestamp(now),
            frame_id: "map".into(),
            pose: Some(Pose {
                position: Some(Vector3 {
                    x: x0 as f64 * r,
                    y: y0 as f64 * r,
                    z: 0.0,
                }),
                orientation: Some(yaw_quaternion(0.0)),
            }),
            column_count: w as u32,
            cell_size: Some(Vector2 { x: r, y: r }),
            row_stride: w as u32,
            cell_stride: 1,
            fields: vec![PackedElementField {
                name: "occupancy".into(),
                offset: 0,
                r#type: NumericType::Uint8 as i32,
            }],
            data: data.into(),
        })
    }
}

/// Runs the observer until `shutdown`.
pub fn run(config: ObserveConfig, shutdown: &Shutdown) -> Result<ObserveReport> {
    let files = config.report.clone();
    crate::host::host::<ObserverService>(config, &files, shutdown)
}

/// The observer as the host runs it: the sinks, the session and its subscribers.
struct ObserverService {
    observer: Observer,
    mcap: Option<foxglove::McapWriterHandle<std::io::BufWriter<std::fs::File>>>,
    server: Option<foxglove::WebSocketServerHandle>,
    /// Before the session: fields drop in order, and the subscribers go before their session
    /// (as the locals of the loop before the host did).
    subscribers: [transport::Subscriber; 5],
    session: transport::Session,
    quiet_since: std::time::Instant,
}

impl crate::host::Service for ObserverService {
    type Config = ObserveConfig;
    type Report = ObserveReport;

    async fn start(config: ObserveConfig) -> Result<(Self, Vec<String>)> {
        let ctx = foxglove::Context::new();
        let mcap = match &config.record {
            Some(path) => {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).on_file(FileOp::Create, dir)?;
                }
                Some(
                    foxglove::McapWriter::new()
                        .context(&ctx)
                        .create_new_buffered_file(path)
                        .map_err(|source| ServiceError::Foxglove {
                            what: format!("creating the recording {}", path.display()),
                            source,
                        })?,
                )
            }
            None => None,
        };
        if let (Some(mcap), Some(c)) = (&mcap, &config.configuration) {
            mcap.write_metadata(CONFIGURATION_METADATA, c.to_metadata())
                .map_err(|source| ServiceError::Foxglove {
                    what: "writing the configuration into the recording".into(),
                    source,
                })?;
        }
        let mut observer = Observer::new(Arc::clone(&ctx));
        let server = match &config.foxglove {
            Some((host, port)) => {
                let server = foxglove::WebSocketServer::new()
                    .name("omnirange")
                    .bind(host.clone(), *port)
                    .context(&ctx)
                    .start()
                    .await
                    .map_err(|source| ServiceError::Foxglove {
                        what: format!("starting the Foxglove WebSocket server on {host}:{port}"),
                        source,
                    })?;
                tracing::info!(url = %format!("ws://{host}:{}", server.port()), "Foxglove live view");
                observer.report.foxglove_port = Some(server.port());
                Some(server)
            }
            None => None,
        };
        let (session, listen) = config.zenoh.open_listening().await?;
        // One subscriber per message key, not `omnirange/<fleet>/**`: in a secure fleet the
        // observer's certificate may read exactly these (`security`, the `client` row).
        let f = &config.fleet;
        let (scans, poses, updates, histograms, calibrations) = (
            transport::subscribe(&session, &keys::all_scans(f)).await?,
            transport::subscribe(&session, &keys::pose_correction(f, "*")).await?,
            transport::subscribe(&session, &keys::map_update(f)).await?,
            transport::subscribe(&session, &keys::histogram(f)).await?,
            transport::subscribe(&session, &keys::all_calibrations(f)).await?,
        );
        tracing::info!(fleet = %f, "observer ready");
        let service = Self {
            observer,
            mcap,
            server,
            subscribers: [scans, poses, updates, histograms, calibrations],
            session,
            quiet_since: std::time::Instant::now(),
        };
        Ok((service, listen))
    }

    async fn turn(&mut self, shutdown: &Shutdown) -> Result<Turn> {
        let [scans, poses, updates, histograms, calibrations] = &self.subscribers;
        let sample = tokio::select! {
            s = scans.recv() => Some(s),
            s = poses.recv() => Some(s),
            s = updates.recv() => Some(s),
            s = histograms.recv() => Some(s),
            s = calibrations.recv() => Some(s),
            () = tokio::time::sleep(Duration::from_millis(100)) => None,
        };
        if let Some(sample) = sample {
            let sample = sample?;
            self.observer.on_sample(sample.key(), &sample.payload())?;
            self.quiet_since = std::time::Instant::now();
        }
        // After shutdown, the last map update of a stopping aggregator still comes in.
        let drained = shutdown.is_set() && self.quiet_since.elapsed() >= Duration::from_millis(750);
        Ok(if drained { Turn::Stop } else { Turn::Continue })
    }

    fn report(&self) -> &ObserveReport {
        &self.observer.report
    }

    async fn stop(self) -> Result<ObserveReport> {
        if let Some(server) = self.server {
            server.stop().wait().await;
        }
        if let Some(mcap) = self.mcap {
            mcap.close().map_err(|source| ServiceError::Foxglove {
                what: "closing the recording".into(),
                source,
            })?;
        }
        transport::close(&self.session).await?;
        Ok(self.observer.report)
    }
}

#[cfg(test)]
mod tests {
    use super::kind_of_key;

    #[test]
    fn keys_name_their_message_kind() {
        assert_eq!(kind_of_key("omnirange/plant/robot/r1/scan"), Some("RangeScan"));
        assert_eq!(kind_of_key("omnirange/plant/robot/r1/pose"), Some("PoseCorrection"));
        assert_eq!(kind_of_key("omnirange/plant/histogram"), Some("HistogramUpdate"));
        assert_eq!(
            kind_of_key("omnirange/plant/calibration/omni1024"),
            Some("CameraCalibration")
        );
        assert_eq!(kind_of_key("omnirange/plant/map/update"), Some("MapUpdate"));
        assert_eq!(kind_of_key("omnirange/plant/alive/r1"), None);
        assert_eq!(kind_of_key("omnirange/plant/map"), None);
    }
}
