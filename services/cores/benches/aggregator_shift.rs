//! A long shift through one aggregator (issue 29, deliverable 5): ROBOTS robots (default 8)
//! drive circles in rooms of their own (`common/synthetic_rooms.rs`) for HOURS hours of
//! simulated time (default 8) at RATE_HZ scans a second each (default 10), their odometry
//! 1 % long and turning 0.3° per metre too far, merged one scan after another into one
//! `AggregatorState` under `pose_graph` (its closure searches, folds and redraws on their
//! threads beside), as fast as it merges, the work beside catching up once a simulated second. Every SAMPLE_S simulated seconds (default 3600) a row:
//! the process's resident memory now and at its peak, the heap's bytes in use (a counting
//! allocator: resident memory above it is the allocator's), the scans merged, the merge cost p50 /
//! p99 over that span, beams held, scans frozen and the position error so far. Writes the rows
//! as CSV to OUT (default the workspace's `target/aggregator_shift.csv`) for the plot.
//! Replay after a kill at the end: the state is snapshot TAIL scans (default 2000: the worst
//! case of the default `[fleet] compact_every_scans` of 1000, a kill just before the next
//! snapshot's write completes) before the end and encoded as the aggregator's state store
//! does (bincode); after the last scan the snapshot is decoded and restored into a fresh state
//! and those TAIL scans replayed, timed as the restarted aggregator would take.
//! With CHECKPOINT=<file> the bench writes its own state (the aggregator's snapshot, as the
//! state store writes it, plus the odometry, the counters and the tick) after every row and,
//! started again with the same file, resumes from it and appends to OUT: an 8-hour shift takes
//! ~5 h of wall time on a 2-core machine, longer than one session here. A resumed process is a
//! restarted aggregator (every scan before the resume frozen, as after a kill); the CSV's
//! `process_h` column says how long the process that measured a row had been running.
//! Run: `cargo bench -p service_cores --bench aggregator_shift` (ROBOTS=8 HOURS=8 RATE_HZ=10).
#![allow(clippy::expect_used, clippy::print_stdout)] // a benchmark: failing loudly and printing are its job

#[path = "common/counting_alloc.rs"]
mod counting_alloc;
#[path = "common/synthetic_rooms.rs"]
mod synthetic_rooms;

#[global_allocator]
static ALLOCATOR: counting_alloc::Counting = counting_alloc::Counting;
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

/// What a resumed bench needs to go on where the last one stopped.
#[derive(serde::Serialize, serde::Deserialize)]
struct Checkpoint {
    next_tick: u64,
    robots: usize,
    rate_hz: f64,
    /// Per robot: the truth and the odometry at its last scan.
    odometry: Vec<(Pose2, Pose2)>,
    costs_seen: Vec<Durations>,
    handed_err2: f64,
    handed_n: usize,
    wall_s: f64,
    /// The aggregator's state, bincode as the state store encodes it.
    snapshot: Vec<u8>,
}

impl Checkpoint {
    fn load(path: &str) -> Option<Self> {
        let bytes = std::fs::read(path).ok()?;
        let (checkpoint, _) =
            bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).expect("checkpoint decoded");
        Some(checkpoint)
    }

    fn save(&self, path: &str) {
        let tmp = format!("{path}.tmp");
        let bytes = bincode::serde::encode_to_vec(self, bincode::config::standard()).expect("checkpoint encoded");
        let mut file = std::fs::File::create(&tmp).expect("checkpoint created");
        file.write_all(&bytes).expect("checkpoint written");
        file.sync_all().expect("checkpoint synced");
        std::fs::rename(&tmp, path).expect("checkpoint renamed");
    }
}

fn main() {
    let robots: usize = env("ROBOTS", 8);
    let hours: f64 = env("HOURS", 8.0);
    let rate_hz: f64 = env("RATE_HZ", 10.0);
    let sample_s: f64 = env("SAMPLE_S", 3600.0);
    // As the aggregator does after a map write once a minute (fleet's `TRIM_PERIOD`): free
    // pages back to the kernel. 0: never (the allocator keeps what it freed).
    let trim_s: f64 = env("TRIM_S", 60.0);
    let trim_ticks = (trim_s * rate_hz).round() as u64;
    let mut trims = Durations::default();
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
    let checkpoint_path: Option<String> = std::env::var("CHECKPOINT").ok();
    let resumed = checkpoint_path.as_deref().and_then(Checkpoint::load);
    let mut costs_seen = vec![Durations::default(); robots];
    let (mut handed_err2, mut handed_n, mut wall_before_s, mut first_tick) = (0.0, 0usize, 0.0, 0u64);
    let mut csv = if let Some(checkpoint) = resumed {
        assert!(
            checkpoint.robots == robots && checkpoint.rate_hz == rate_hz,
            "the checkpoint is of another run"
        );
        let (snapshot, _): (service_cores::aggregator::snapshot::AggregatorSnapshot, usize) =
            bincode::serde::decode_from_slice(&checkpoint.snapshot, bincode::config::standard()).expect("decoded");
        state.restore(snapshot).expect("restored");
        for (odometry, (last_truth, pose)) in odometry.iter_mut().zip(checkpoint.odometry) {
            *odometry = Drifting {
                last_truth,
                odometry: pose,
            };
        }
        costs_seen = checkpoint.costs_seen;
        (handed_err2, handed_n) = (checkpoint.handed_err2, checkpoint.handed_n);
        (wall_before_s, first_tick) = (checkpoint.wall_s, checkpoint.next_tick);
        println!(
            "resumed at simulated hour {:.2} ({} scans restored)",
            first_tick as f64 / rate_hz / 3600.0,
            state.scans_merged()
        );
        std::fs::OpenOptions::new()
            .append(true)
            .open(&out)
            .expect("open OUT to append")
    } else {
        let mut csv = std::fs::File::create(&out).expect("create OUT");
        let header = "hour,rss_mib,peak_rss_mib,heap_mib,merged,merge_p50_ms,merge_p99_ms,beams_held,frozen_scans,ate_m,wall_s,process_h,trim_p50_ms,trim_max_ms";
        writeln!(csv, "{header}").expect("write");
        csv
    };
    assert!(
        first_tick <= snapshot_tick,
        "a checkpoint after the kill's snapshot: the tail to replay is not in it"
    );
    println!(
        "aggregator shift: {robots} robots × {hours} h at {rate_hz} Hz ({} scans), pose_graph",
        ticks * robots as u64
    );
    println!(
        "| hour | RSS MiB | peak MiB | heap MiB | merged | merge p50 / p99 ms (this span) | beams held | frozen | ATE m | wall s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let started = Instant::now();
    // The synthetic rooms' scans are 10 Hz apart in their stamps whatever RATE_HZ is; the
    // truth advances by one 10 Hz step per scan too, so RATE_HZ only sets how many per hour.
    for k in first_tick..ticks {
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
        if trim_ticks > 0 && (k + 1) % trim_ticks == 0 {
            let t = Instant::now();
            service_cores::return_freed_memory();
            trims.record(t.elapsed().as_nanos() as u64);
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
                mib(counting_alloc::heap_in_use_bytes() as u64),
                state.scans_merged(),
                span.quantile_ns(0.5) / 1e6,
                span.quantile_ns(0.99) / 1e6,
                held,
                frozen,
                (err2 / n.max(1) as f64).sqrt(),
                wall_before_s + started.elapsed().as_secs_f64(),
            );
            let process_h = (k + 1 - first_tick) as f64 / rate_hz / 3600.0;
            writeln!(
                csv,
                "{:.3},{:.1},{:.1},{:.2},{},{:.3},{:.3},{},{},{:.3},{:.0},{process_h:.3},{:.2},{:.2}",
                row.0,
                row.1,
                row.2,
                row.3,
                row.4,
                row.5,
                row.6,
                row.7,
                row.8,
                row.9,
                row.10,
                trims.quantile_ns(0.5) / 1e6,
                trims.quantile_ns(1.0) / 1e6
            )
            .expect("write");
            csv.sync_all().expect("OUT synced");
            if let Some(path) = checkpoint_path.as_deref().filter(|_| k + 1 < snapshot_tick) {
                let snapshot = state.snapshot_job().finish();
                Checkpoint {
                    next_tick: k + 1,
                    robots,
                    rate_hz,
                    odometry: odometry.iter().map(|o| (o.last_truth, o.odometry)).collect(),
                    costs_seen: costs_seen.clone(),
                    handed_err2,
                    handed_n,
                    wall_s: row.10,
                    snapshot: bincode::serde::encode_to_vec(&snapshot, bincode::config::standard()).expect("encoded"),
                }
                .save(path);
            }
            println!(
                "| {:.2} | {:.0} | {:.0} | {:.1} | {} | {:.2} / {:.2} | {} | {} | {:.3} | {:.0} |",
                row.0, row.1, row.2, row.3, row.4, row.5, row.6, row.7, row.8, row.9, row.10
            );
        }
    }
    if let Some(kill) = kill {
        kill.replay(fresh());
    }
}
