//! The map aggregator service: every robot's `RangeScan`s in over zenoh, one merged occupancy
//! map (and one per robot) out: `MapUpdate`s of the changed tiles every period, `MapSnapshot`s
//! to whoever asks, PNG + PGM/YAML files every few seconds and at shutdown (written whole, then
//! renamed). Robots joining and leaving are tracked with zenoh liveliness.

use crate::Shutdown;
use crate::aggregator_state::{AggregatorState, quantile};
use crate::session::{ReportDir, ZenohSetup};
use anyhow::{Context, Result};
use mapping::{MapMetrics, TrajectoryMetrics};
use proto::{MapSnapshot, MapUpdate, RangeScan, SensorKind, keys};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use transport::{DecodeStats, decode_sample, publish};
use world::Scenario;
use zenoh::sample::SampleKind;

/// The aggregator's configuration.
#[derive(Debug, Clone)]
pub struct AggregatorConfig {
    /// The scenario (fleet settings; in simulation also the truth for the final metrics).
    pub scenario: Scenario,
    /// zenoh.
    pub zenoh: ZenohSetup,
    /// Status and report files.
    pub report: ReportDir,
    /// Where the map files go.
    pub out_dir: PathBuf,
    /// After a stop request, keep merging until no scan came for this long.
    pub drain_quiet: Duration,
    /// Compare the final maps with the scenario's ground truth.
    pub evaluate: bool,
}

/// Latency percentiles, milliseconds.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct LatencyMs {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl LatencyMs {
    fn of(values: &mut [u64]) -> Self {
        values.sort_unstable();
        let ms = |q| quantile(values, q) as f64 / 1e6;
        Self {
            p50: ms(0.5),
            p90: ms(0.9),
            p99: ms(0.99),
            max: ms(1.0),
        }
    }
}

/// One robot in the aggregator's report.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RobotMerge {
    /// Robot id.
    pub robot_id: String,
    /// Sensor of its scans.
    pub sensor: SensorKind,
    /// Scans merged.
    pub merged: u64,
    /// Frame stamp to merged, milliseconds.
    pub latency_ms: LatencyMs,
    /// Scan matching: matched, poor (seed kept), nothing to match.
    pub match_outcomes: [u64; 3],
    /// Estimated against true trajectory (simulation).
    pub trajectory: Option<TrajectoryMetrics>,
    /// This robot's own map against the truth (simulation).
    pub map: Option<MapMetrics>,
}

/// What the aggregator did.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct AggregatorReport {
    /// Scans merged (all robots).
    pub scans_merged: u64,
    /// Scans merged per robot (kept current while running).
    pub merged_by_robot: std::collections::BTreeMap<String, u64>,
    /// Scans decoded but refused (wrong key, missing pose).
    pub scans_refused: u64,
    /// Messages that did not decode (logged with key and reason).
    pub decode_rejected: u64,
    /// Per robot.
    pub robots: Vec<RobotMerge>,
    /// Liveliness: (id, milliseconds since start) of every join.
    pub joined: Vec<(String, u64)>,
    /// Liveliness: (id, milliseconds since start) of every leave.
    pub left: Vec<(String, u64)>,
    /// `MapUpdate`s published.
    pub map_updates_published: u64,
    /// `MapSnapshot` queries answered.
    pub snapshots_served: u64,
    /// Map file sets written.
    pub map_writes: u64,
    /// Frame stamp to merged over all scans, milliseconds.
    pub latency_ms: LatencyMs,
    /// The merged map against the truth (simulation).
    pub merged_map: Option<MapMetrics>,
}

/// Runs the aggregator until `shutdown`, then drains, writes the maps and the report.
pub fn run(config: AggregatorConfig, shutdown: &Shutdown) -> Result<AggregatorReport> {
    crate::service_runtime()?.block_on(run_async(config, shutdown))
}

fn robot_of_key(key: &str) -> &str {
    // omnirange/<fleet>/robot/<id>/scan
    key.rsplit('/').nth(1).unwrap_or("")
}

struct Aggregator {
    config: AggregatorConfig,
    state: AggregatorState,
    report: AggregatorReport,
    started: Instant,
}

impl Aggregator {
    fn on_scan(&mut self, key: &str, scan: &RangeScan) {
        match self.state.merge(robot_of_key(key), scan, crate::now_ns()) {
            Ok(_) => self.report.scans_merged += 1,
            Err(e) => {
                self.report.scans_refused += 1;
                tracing::error!(key, error = %e, "refused a scan");
            }
        }
    }

    fn on_liveliness(&mut self, key: &str, kind: SampleKind) {
        let id = key.rsplit('/').next().unwrap_or("").to_owned();
        let at_ms = self.started.elapsed().as_millis() as u64;
        match kind {
            SampleKind::Put => {
                tracing::info!(id, "joined");
                self.report.joined.push((id, at_ms));
            }
            SampleKind::Delete => {
                tracing::warn!(id, "left");
                self.report.left.push((id, at_ms));
            }
        }
    }

    fn snapshot(&self) -> MapSnapshot {
        MapSnapshot {
            fleet: self.config.scenario.fleet.name.clone(),
            scans_merged: self.state.scans_merged(),
            resolution_m: self.state.merged.config.resolution_m,
            tiles: self.state.all_tiles(),
        }
    }

    fn write_maps(&mut self) -> Result<()> {
        crate::map_files::write_all(&self.config.out_dir, &self.state)?;
        self.report.map_writes += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        self.write_maps()?;
        let truth = if self.config.evaluate {
            let world = world::SimWorld::build(&self.config.scenario);
            Some(eval::mapping::truth_grid(&world, self.state.merged.config.resolution_m))
        } else {
            None
        };
        let reach_m = self.config.scenario.rangefinder.max_range_m;
        let mut all_truth = Vec::new();
        let mut all_latencies = Vec::new();
        self.report.robots.clear();
        for (id, track) in &mut self.state.tracks {
            all_truth.extend_from_slice(&track.truth);
            all_latencies.extend_from_slice(&track.latencies_ns);
            let evaluated = truth.as_ref().filter(|_| track.truth.len() == track.estimate.len());
            self.report.robots.push(RobotMerge {
                robot_id: id.clone(),
                sensor: track.sensor,
                merged: track.merged,
                latency_ms: LatencyMs::of(&mut track.latencies_ns),
                match_outcomes: track.outcomes,
                trajectory: evaluated.map(|_| mapping::trajectory_metrics(&track.estimate, &track.truth)),
                map: evaluated.map(|t| mapping::map_metrics(&track.grid, t, &track.truth, reach_m, 2)),
            });
        }
        self.report.latency_ms = LatencyMs::of(&mut all_latencies);
        self.report.merged_by_robot = self.state.tracks.iter().map(|(id, t)| (id.clone(), t.merged)).collect();
        self.report.merged_map = truth
            .as_ref()
            .map(|t| mapping::map_metrics(&self.state.merged, t, &all_truth, reach_m, 2));
        Ok(())
    }
}

async fn run_async(config: AggregatorConfig, shutdown: &Shutdown) -> Result<AggregatorReport> {
    let fleet = config.scenario.fleet.name.clone();
    let update_period = Duration::from_secs_f64(config.scenario.fleet.map_update_period_s);
    let write_period = Duration::from_secs_f64(config.scenario.fleet.map_write_period_s);
    std::fs::create_dir_all(&config.out_dir).with_context(|| format!("creating {}", config.out_dir.display()))?;
    let (session, listen) = config.zenoh.open_listening().await?;
    let zerr = |what: &str, e: zenoh::Error| anyhow::anyhow!("{what}: {e}");
    let scans = session
        .declare_subscriber(keys::all_scans(&fleet))
        .await
        .map_err(|e| zerr("subscribe to scans", e))?;
    let alive = session
        .liveliness()
        .declare_subscriber(keys::all_alive(&fleet))
        .history(true)
        .await
        .map_err(|e| zerr("liveliness subscriber", e))?;
    let snapshots = session
        .declare_queryable(keys::map_snapshot(&fleet))
        .await
        .map_err(|e| zerr("map queryable", e))?;
    let _token = crate::session::declare_alive(&session, &fleet, "aggregator").await?;
    let stats = DecodeStats::default();
    let mut agg = Aggregator {
        state: AggregatorState::new(
            config.scenario.fleet.localisation,
            config.scenario.rangefinder.max_range_m,
        ),
        report: AggregatorReport::default(),
        started: Instant::now(),
        config,
    };
    agg.config.report.mark_ready(&listen)?;
    tracing::info!(fleet, "aggregator ready");
    let (mut last_update, mut last_write, mut last_status) = (Instant::now(), Instant::now(), Instant::now());
    let mut last_scan = Instant::now();
    let mut update_seq = 0u64;
    loop {
        tokio::select! {
            sample = scans.recv_async() => {
                let sample = sample.map_err(|e| zerr("scan subscriber", e))?;
                if let Some((key, scan)) = decode_sample::<RangeScan>(&sample, &stats) {
                    agg.on_scan(&key, &scan);
                }
                last_scan = Instant::now();
            }
            sample = alive.recv_async() => {
                let sample = sample.map_err(|e| zerr("liveliness subscriber", e))?;
                agg.on_liveliness(sample.key_expr().as_str(), sample.kind());
            }
            query = snapshots.recv_async() => {
                let query = query.map_err(|e| zerr("map queryable", e))?;
                let bytes = proto::encode(&agg.snapshot())?;
                query.reply(query.key_expr().clone(), bytes).await.map_err(|e| zerr("map reply", e))?;
                agg.report.snapshots_served += 1;
            }
            () = tokio::time::sleep(Duration::from_millis(50)) => {}
        }
        agg.report.decode_rejected = stats.rejected();
        if last_update.elapsed() >= update_period {
            let tiles = agg.state.take_dirty_tiles();
            if !tiles.is_empty() {
                let update = MapUpdate {
                    fleet: fleet.clone(),
                    seq: update_seq,
                    resolution_m: agg.state.merged.config.resolution_m,
                    tiles,
                };
                publish(&session, &keys::map_update(&fleet), &update).await?;
                update_seq += 1;
                agg.report.map_updates_published += 1;
            }
            last_update = Instant::now();
        }
        if last_write.elapsed() >= write_period {
            agg.write_maps()?;
            last_write = Instant::now();
        }
        if last_status.elapsed() >= Duration::from_millis(200) {
            agg.report.merged_by_robot = agg.state.tracks.iter().map(|(id, t)| (id.clone(), t.merged)).collect();
            agg.config.report.status(&agg.report);
            last_status = Instant::now();
        }
        if shutdown.is_set() && last_scan.elapsed() >= agg.config.drain_quiet {
            break;
        }
    }
    agg.finish()?;
    agg.config.report.status(&agg.report);
    agg.config.report.report(&agg.report);
    tracing::info!(merged = agg.report.scans_merged, "aggregator stopped");
    session.close().await.map_err(|e| zerr("closing the session", e))?;
    Ok(agg.report)
}
