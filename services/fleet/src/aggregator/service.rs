//! The aggregator as the host runs it (`crate::host`): start (the state, its recovery, the
//! declarations), one turn of the loop (scans, merged outcomes, presence, snapshot queries, the
//! periodic update, map write, compaction and sync), stop (the last syncs and flushes).

use super::{Aggregator, AggregatorConfig, Endpoints, MAX_QUEUED_SCANS, declare, merging_threads, odometry_noise};
use crate::Shutdown;
use crate::aggregator_report::AggregatorReport;
use crate::error::{FileOp, OnFile, Result};
use crate::host::Turn;
use crate::merge_log::MergeLog;
use proto::RangeScan;
use service_cores::{AggregatorState, MergePipeline};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use transport::{DecodeStats, decode_sample};

/// The aggregator as the host runs it: the service, its declarations, the loop's clocks.
pub(super) struct AggregatorService {
    agg: Aggregator,
    io: Endpoints,
    /// Woken when the merging threads have outcomes.
    matched: std::sync::Arc<tokio::sync::Notify>,
    lock_step: bool,
    update_period: Duration,
    write_period: Duration,
    last_update: Instant,
    last_write: Instant,
    merged_at_update: u64,
    last_scan: Instant,
}

impl crate::host::Service for AggregatorService {
    type Config = AggregatorConfig;
    type Report = AggregatorReport;

    async fn start(config: AggregatorConfig) -> Result<(Self, Vec<String>)> {
        std::fs::create_dir_all(&config.out_dir).on_file(FileOp::Create, &config.out_dir)?;
        let fleet = &config.config.fleet;
        let (update_period, write_period) = (
            Duration::from_secs_f64(fleet.map_update_period_s),
            Duration::from_secs_f64(fleet.map_write_period_s),
        );
        let lock_step = fleet.pacing == config::Pacing::LockStep;
        let state = AggregatorState::new(fleet.localisation, config.config.rangefinder.max_range_m)
            .with_odometry_noise(odometry_noise(&config.config))
            .with_fleet_robots(config.config.robots.iter().map(|r| r.id.clone()))
            .with_plausibility(service_cores::Plausibility::of_config(&config.config))
            // Submaps in seconds of route, not scans: the cameras' rate where known, else the
            // shipped 2 frames/s.
            .with_graph_config(mapping::GraphConfig::at_scan_rate(
                config
                    .config
                    .camera_frame_rate_hz
                    .unwrap_or(mapping::REFERENCE_SCAN_RATE_HZ),
            ))
            // Lock step is the reproducible pacing: poses that depend on the scans' order only.
            .with_back_end_awaited(lock_step);
        let matched = std::sync::Arc::new(tokio::sync::Notify::new());
        let wake = std::sync::Arc::clone(&matched);
        let mut agg = Aggregator {
            merging: MergePipeline::new(state, merging_threads(), crate::now_ns, move || wake.notify_one()),
            report: AggregatorReport::default(),
            started: Instant::now(),
            stats: DecodeStats::default(),
            update_seq: 0,
            corrections_published: BTreeMap::new(),
            changes: service_cores::map_changes::ChangeTracker::default(),
            objects: service_cores::change_objects::ObjectTracker::default(),
            refusal_log: transport::log_limit::LogLimiter::new(Duration::from_secs(1)),
            store: None,
            stages_ns: BTreeMap::new(),
            map_writer: None,
            spare_map_job: None,
            last_trim: Instant::now(),
            merges: None,
            change_log: None,
            config,
        };
        match MergeLog::open(&agg.config.report.dir) {
            Ok(log) => agg.merges = Some(log),
            Err(e) => {
                tracing::error!(error = %format!("{e:#}"), "merges.csv: cannot open; the summary will have no plots")
            }
        }
        match crate::change_log::ChangeLog::open(&agg.config.report.dir) {
            Ok(log) => agg.change_log = Some(log),
            Err(e) => {
                tracing::error!(error = %format!("{e:#}"), "changes.csv: cannot open; changed objects only in the report")
            }
        }
        // The log first, the recovering subscriber after: what the publishers' caches send again
        // is then refused as already merged.
        agg.recover()?;
        let (io, listen) = declare(&agg.config).await?;
        tracing::info!(fleet = agg.fleet(), "aggregator ready");
        let merged_at_update = agg.merging.state().scans_merged();
        let service = Self {
            agg,
            io,
            matched,
            lock_step,
            update_period,
            write_period,
            last_update: Instant::now(),
            last_write: Instant::now(),
            merged_at_update,
            last_scan: Instant::now(),
        };
        Ok((service, listen))
    }

    async fn turn(&mut self, shutdown: &Shutdown) -> Result<Turn> {
        let Self { agg, io, .. } = self;
        tokio::select! {
            // Bounded: past MAX_QUEUED_SCANS waiting or being matched, no scan is taken from
            // zenoh until some are merged (zenoh's FIFO then fills and holds the publishers back).
            sample = io.scans.recv(), if agg.merging.busy() < MAX_QUEUED_SCANS => {
                let sample = sample?;
                if let Some((key, scan)) = decode_sample::<RangeScan>(&sample, &agg.stats) {
                    agg.on_scan(&key, scan, sample.timing(), !io.scans.is_empty());
                }
                self.last_scan = Instant::now();
            }
            () = self.matched.notified() => {
                let outcomes = agg.merging.collect()?;
                agg.on_outcomes(outcomes);
            }
            presence = io.alive.recv() => {
                agg.on_liveliness(&presence?);
            }
            query = io.snapshots.recv() => {
                agg.answer_snapshot(&query?).await;
            }
            () = tokio::time::sleep(Duration::from_millis(50)) => {}
        }
        // Lock step: the map's feedback follows the merges, not the wall clock (the rangers hold
        // their frames until it has caught up; `fleet::map_feedback`).
        let merged_now = if self.lock_step {
            agg.merging.state().scans_merged()
        } else {
            self.merged_at_update
        };
        if merged_now != self.merged_at_update || self.last_update.elapsed() >= self.update_period {
            self.merged_at_update = merged_now;
            agg.publish_update(&io.session).await;
            self.last_update = Instant::now();
        }
        if self.last_write.elapsed() >= self.write_period {
            agg.write_maps_beside()?;
            self.last_write = Instant::now();
        }
        agg.compact_if_due()?;
        agg.refresh_counts();
        if let Some(store) = &mut agg.store {
            store.sync_if_due()?;
        }
        let drained = shutdown.is_set() && self.last_scan.elapsed() >= agg.config.drain_quiet;
        Ok(if drained { Turn::Stop } else { Turn::Continue })
    }

    fn report(&self) -> &AggregatorReport {
        &self.agg.report
    }

    async fn stop(self) -> Result<AggregatorReport> {
        let Self { mut agg, io, .. } = self;
        if let Some(store) = &mut agg.store {
            store.sync()?;
        }
        if let Some(merges) = &mut agg.merges
            && let Err(e) = merges.flush()
        {
            tracing::error!(error = %format!("{e:#}"), "merges.csv: the last lines are lost");
        }
        if let Some(log) = &mut agg.change_log
            && let Err(e) = log.flush()
        {
            tracing::error!(error = %format!("{e:#}"), "changes.csv: the last lines are lost");
        }
        agg.finish()?;
        tracing::info!(merged = agg.report.scans_merged, "aggregator stopped");
        transport::close(&io.session).await?;
        Ok(agg.report)
    }
}
