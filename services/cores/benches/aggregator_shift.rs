//! A long shift through one aggregator (issue 29, deliverable 5): ROBOTS robots (default 8)
//! drive circles in rooms of their own (`common/synthetic_rooms.rs`) for HOURS hours of
//! simulated time (default 8) at RATE_HZ scans a second each (default 10), their odometry
//! 1 % long and turning 0.3° per metre too far, merged one scan after another into one
//! `AggregatorState` under `pose_graph` (its closure searches, folds and redraws on their
//! threads beside), as fast as it merges, the work beside catching up once a simulated second. Every SAMPLE_S simulated seconds (default 3600) a row:
//! the process's resident memory now and at its peak, the scans merged, the merge cost p50 /
//! p99 over that span, beams held, scans frozen and the position error so far. Writes the rows
//! as CSV to OUT (default the workspace's `target/aggregator_shift.csv`) for the plot.
//! Replay after a kill at the end: the state is snapshot TAIL scans (default 2000: the worst
//! case of the default `[fleet] compact_every_scans` of 1000, a kill just before the next
//! snapshot's write completes) before the end and encoded as the aggregator's state store
//! does (bincode); after the last scan the snapshot is decoded and restored into a fresh state
//! and those TAIL scans replayed, timed as the restarted aggregator would take.
//! Run: `cargo bench -p service_cores --bench aggregator_shift` (ROBOTS=8 HOURS=8 RATE_HZ=10).
#![allow(clippy::expect_used, clippy::print_stdout)] // a benchmark: failing loudly and printing are its job

#[path = "common/synthetic_rooms.rs"]
mod synthetic_rooms;
use config::Localisation;
use pose::Pose2;
use proto::Pose2D;
use service_cores::durations::Durations;
use service_cores::{AggregatorState, Plausibility};
use std::io::Write;
use std::time::Instant;
use synthetic_rooms::{MAX_RANGE_M, scan_at, truth};

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Odometry that integrates the true steps 1 % long and turning 0.3° per metre too far.
struct Drifting {
    last_truth: Pose2,
    odometry: Pose2,
}

impl Drifting {
    fn step(&mut self, truth: Pose2) -> Pose2 {
        let step = self.last_truth.between(&truth);
        let d = step.x_m.hypot(step.y_m);
        let noisy = Pose2::new(step.x_m * 1.01, step.y_m, step.yaw_rad + 0.3f64.to_radians() * d);
        self.odometry = self.odometry.compose(&noisy);
        self.last_truth = truth;
        self.odometry
    }
}

/// A snapshot taken before the end and the scans merged after it.
struct Kill {
    bytes: Vec<u8>,
    job_ms: f64,
    finish_ms: f64,
    encode_ms: f64,
    tail: Vec<proto::RangeScan>,
}

impl Kill {
    fn snapshot(state: &AggregatorState) -> Self {
        let started = Instant::now();
        let job = state.snapshot_job();
        let job_ms = started.elapsed().as_secs_f64() * 1e3;
        let started = Instant::now();
        let snapshot = job.finish();
        let finish_ms = started.elapsed().as_secs_f64() * 1e3;
        let started = Instant::now();
        let bytes = bincode::serde::encode_to_vec(&snapshot, bincode::config::standard()).expect("encoded");
        Self {
            bytes,
            job_ms,
            finish_ms,
            encode_ms: started.elapsed().as_secs_f64() * 1e3,
            tail: Vec::new(),
        }
    }

    /// Decodes and restores the snapshot into `fresh` and replays the tail; prints the times.
    fn replay(self, mut fresh: AggregatorState) {
        let started = Instant::now();
        let (snapshot, _): (service_cores::aggregator::snapshot::AggregatorSnapshot, usize) =
            bincode::serde::decode_from_slice(&self.bytes, bincode::config::standard()).expect("decoded");
        let restored_scans = snapshot.scans();
        fresh.restore(snapshot).expect("restored");
        let restore_ms = started.elapsed().as_secs_f64() * 1e3;
        let replay_started = Instant::now();
        for scan in &self.tail {
            fresh.merge_replayed(scan, scan.stamp_ns).expect("replayed");
        }
        let replay_ms = replay_started.elapsed().as_secs_f64() * 1e3;
        println!(
            "replay after a kill: decode + restore of the snapshot's {restored_scans} scans {restore_ms:.0} ms, \
             replay of the {} scans after it {replay_ms:.0} ms: {:.2} s in all",
            self.tail.len(),
            (restore_ms + replay_ms) / 1e3
        );
    }
}

fn main() {
    let robots: usize = env("ROBOTS", 8);
    let hours: f64 = env("HOURS", 8.0);
    let rate_hz: f64 = env("RATE_HZ", 10.0);
    let sample_s: f64 = env("SAMPLE_S", 3600.0);
    let default_out = concat!(env!("CARGO_MANIFEST_DIR"), "/../../target/aggregator_shift.csv");
    let out: String = env("OUT", default_out.to_owned());
    let ticks = (hours * 3600.0 * rate_hz).round() as u64;
    let sample_ticks = ((sample_s * rate_hz).round() as u64).max(1);
    let settle_ticks = (rate_hz.round() as u64).max(1);
    let tail_scans: u64 = env("TAIL", 2000);
    let snapshot_tick = ticks.saturating_sub(tail_scans.div_ceil(robots as u64));
    let mut kill: Option<Kill> = None;
    let plausibility = Plausibility {
        area_half_extent_m: 1000.0,
        ..Plausibility::default()
    };
    let fresh = || AggregatorState::new(Localisation::PoseGraph, MAX_RANGE_M).with_plausibility(plausibility.clone());
    let mut state = fresh();
    let p = |t: Pose2D| Pose2::new(t.x_m, t.y_m, t.yaw_rad);
    let mut odometry: Vec<Drifting> = (0..robots)
        .map(|r| Drifting {
            last_truth: p(truth(r, 0)),
            odometry: p(truth(r, 0)),
        })
        .collect();
    let mut csv = std::fs::File::create(&out).expect("create OUT");
    let header = "hour,rss_mib,peak_rss_mib,merged,merge_p50_ms,merge_p99_ms,beams_held,frozen_scans,ate_m,wall_s";
    writeln!(csv, "{header}").expect("write");
    println!(
        "aggregator shift: {robots} robots × {hours} h at {rate_hz} Hz ({} scans), pose_graph",
        ticks * robots as u64
    );
    println!(
        "| hour | RSS MiB | peak MiB | merged | merge p50 / p99 ms (this span) | beams held | frozen | ATE m | wall s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let started = Instant::now();
    let mut costs_seen = vec![Durations::default(); robots];
    // The synthetic rooms' scans are 10 Hz apart in their stamps whatever RATE_HZ is; the
    // truth advances by one 10 Hz step per scan too, so RATE_HZ only sets how many per hour.
    let (mut handed_err2, mut handed_n) = (0.0, 0usize);
    for k in 0..ticks {
        if k == snapshot_tick {
            kill = Some(Kill::snapshot(&state));
            let kill = kill.as_ref().expect("just taken");
            println!(
                "snapshot at scan {}: taken on the merging thread in {:.0} ms, drawn beside in {:.0} ms, {:.1} MiB encoded in {:.0} ms",
                state.scans_merged(),
                kill.job_ms,
                kill.finish_ms,
                kill.bytes.len() as f64 / (1024.0 * 1024.0),
                kill.encode_ms
            );
        }
        for (r, odometry) in odometry.iter_mut().enumerate() {
            let t = truth(r, k);
            let o = odometry.step(p(t));
            let scan = scan_at(
                r,
                k,
                t,
                Pose2D {
                    x_m: o.x_m,
                    y_m: o.y_m,
                    yaw_rad: o.yaw_rad,
                },
            );
            state
                .merge(&scan.robot_id.clone(), &scan, scan.stamp_ns)
                .expect("merged");
            if let Some(kill) = kill.as_mut() {
                kill.tail.push(scan);
            }
        }
        if (k + 1) % settle_ticks == 0 {
            // The work beside the merging (closure searches, folds, redraws) catches up once a
            // simulated second, as it has the time to between scans coming at RATE_HZ; without
            // this the merging, faster than real time here, starves it.
            state.settle();
            // As the aggregator does at each map write: settled trajectory rows go to disk
            // (here: their error is summed, every 97th, and they are let go).
            for (id, rows) in state.hand_off_settled_rows() {
                let robot: usize = id[1..].parse().expect("r<k>");
                for row in rows.iter().filter(|row| row.frame_seq % 97 == 0) {
                    let t = truth(robot, row.frame_seq);
                    handed_err2 += (row.pose.x_m - t.x_m).powi(2) + (row.pose.y_m - t.y_m).powi(2);
                    handed_n += 1;
                }
            }
        }
        if (k + 1) % sample_ticks == 0 || k + 1 == ticks {
            let (rss, peak) = service_cores::process_rss_bytes();
            let mut span = Durations::default();
            let (mut held, mut frozen, mut err2, mut n) = (0, 0, handed_err2, handed_n);
            for (r, (id, track)) in state.tracks.iter().enumerate() {
                span.add(&track.merge_costs.since(&costs_seen[r]));
                costs_seen[r] = track.merge_costs.clone();
                held += track.beams_held();
                frozen += track.frozen_scans();
                let robot: usize = id[1..].parse().expect("r<k>");
                for row in track.trajectory.rows().filter(|row| row.frame_seq % 97 == 0) {
                    let t = truth(robot, row.frame_seq);
                    err2 += (row.pose.x_m - t.x_m).powi(2) + (row.pose.y_m - t.y_m).powi(2);
                    n += 1;
                }
            }
            let hour = (k + 1) as f64 / rate_hz / 3600.0;
            let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
            let row = (
                hour,
                mib(rss),
                mib(peak),
                state.scans_merged(),
                span.quantile_ns(0.5) / 1e6,
                span.quantile_ns(0.99) / 1e6,
                held,
                frozen,
                (err2 / n.max(1) as f64).sqrt(),
                started.elapsed().as_secs_f64(),
            );
            writeln!(
                csv,
                "{:.3},{:.1},{:.1},{},{:.3},{:.3},{},{},{:.3},{:.0}",
                row.0, row.1, row.2, row.3, row.4, row.5, row.6, row.7, row.8, row.9
            )
            .expect("write");
            println!(
                "| {:.2} | {:.0} | {:.0} | {} | {:.2} / {:.2} | {} | {} | {:.3} | {:.0} |",
                row.0, row.1, row.2, row.3, row.4, row.5, row.6, row.7, row.8, row.9
            );
        }
    }
    if let Some(kill) = kill {
        kill.replay(fresh());
    }
}
