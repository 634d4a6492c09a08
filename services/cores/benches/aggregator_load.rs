//! A synthetic aggregator load (issue 14, scale): R robots, each driving a circle in a room of
//! its own (a 6 m square; the rooms side by side, so the explored area grows with R), send
//! 360-beam scans at 10 Hz of simulated time into one `AggregatorState`, as the aggregator
//! service would merge them. Reported per localisation mode and robot count: the per-scan cost
//! (localise + merge) p50 / p99, the cost of the last tenth of the scans (a grown map), and the
//! throughput ceiling (scans/s one aggregator thread can merge) against what R robots at 10 Hz
//! send. No middleware: the service adds decode (microseconds) and the zenoh hop.
//! Each load is merged one scan after another and through a `MergePipeline` (THREADS=0,2:
//! the merging threads; 0 is one after another), a tick of scans at a time.
//! Run: `cargo bench -p service_cores --bench aggregator_load` (ROBOTS=8,16,64 SECONDS=20 THREADS=0,2).
#![allow(clippy::expect_used, clippy::print_stdout)] // a benchmark: failing loudly and printing are its job

use config::Localisation;
use proto::RangeScan;
use service_cores::durations::Durations;
use service_cores::{AggregatorState, MergePipeline, Outcome, Plausibility};
use std::time::Instant;

#[path = "common/synthetic_rooms.rs"]
mod synthetic_rooms;
use synthetic_rooms::{BEAMS, MAX_RANGE_M, RATE_HZ, scan};

fn quantile(sorted: &[u64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize] as f64 / 1e3
}

/// Every robot's merge costs counted so far, together.
fn costs_of(state: &AggregatorState) -> Durations {
    let mut costs = Durations::default();
    for t in state.tracks.values() {
        costs.add(&t.merge_costs);
    }
    costs
}

/// Merges every scan, a tick (one scan of each robot) at a time; `threads` 0 merges one scan
/// after another on this thread, more through a [`MergePipeline`] with that many merging
/// threads. Returns the state, the wall time of each tick (ns), the whole run's (s) and the
/// merge costs counted by nine tenths of the ticks (the tail is what came after).
fn merge_all(
    mode: Localisation,
    scans: &[RangeScan],
    n: usize,
    threads: usize,
) -> (AggregatorState, Vec<u64>, f64, Durations) {
    // 64 rooms side by side reach 450 m along x: the fleet's area says so (issue 29).
    let plausibility = Plausibility {
        area_half_extent_m: 1000.0,
        ..Plausibility::default()
    };
    let state = AggregatorState::new(mode, MAX_RANGE_M).with_plausibility(plausibility);
    let mut ticks = Vec::with_capacity(scans.len() / n.max(1));
    let started = Instant::now();
    let nine_tenths = scans.len().div_ceil(n.max(1)) * 9 / 10;
    let mut before_tail = Durations::default();
    if threads == 0 {
        let mut state = state;
        for (i, tick) in scans.chunks(n).enumerate() {
            if i == nine_tenths {
                before_tail = costs_of(&state);
            }
            let t = Instant::now();
            for s in tick {
                state.merge(&s.robot_id.clone(), s, s.stamp_ns).expect("merge");
            }
            ticks.push(t.elapsed().as_nanos() as u64);
        }
        return (state, ticks, started.elapsed().as_secs_f64(), before_tail);
    }
    // The clock: after every stamp (none is from the future), the latencies are not reported.
    let mut pipeline = MergePipeline::new(state, threads, || u64::MAX / 2, || {});
    for (i, tick) in scans.chunks(n).enumerate() {
        if i == nine_tenths {
            before_tail = costs_of(pipeline.state());
        }
        let t = Instant::now();
        let mut outcomes = Vec::new();
        for s in tick {
            outcomes.extend(pipeline.submit(&s.robot_id.clone(), s.clone(), (), true));
        }
        outcomes.extend(pipeline.drain().expect("no merging thread panics"));
        assert!(
            outcomes.iter().all(|o| matches!(o, Outcome::Merged { .. })),
            "every scan merges"
        );
        ticks.push(t.elapsed().as_nanos() as u64);
    }
    let wall = started.elapsed().as_secs_f64();
    let state = pipeline.into_state().expect("drained");
    (state, ticks, wall, before_tail)
}

fn main() {
    let list = |name: &str, default: &str| -> Vec<usize> {
        std::env::var(name)
            .unwrap_or_else(|_| default.into())
            .split(',')
            .filter_map(|v| v.trim().parse().ok())
            .collect()
    };
    let (robots, threads) = (list("ROBOTS", "8,16,64"), list("THREADS", "0,2"));
    let seconds: u64 = std::env::var("SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(20);
    println!("synthetic aggregator load: {seconds} s of simulated time at {RATE_HZ} Hz per robot, {BEAMS} beams");
    println!("merging threads 0: one scan after another on one thread; k: a MergePipeline with k merging threads");
    println!(
        "| localisation | robots | merging threads | scans | cost p50 µs | p99 µs | last tenth p50 / p99 µs | one tick merged p50 / p99 ms | merges/s | sent/s by the robots |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for mode in [
        Localisation::Odometry,
        Localisation::ScanMatching,
        Localisation::PoseGraph,
    ] {
        for &n in &robots {
            let scans: Vec<RangeScan> = (0..seconds * RATE_HZ as u64)
                .flat_map(|k| (0..n).map(move |r| scan(r, k)))
                .collect();
            for &k in &threads {
                let (state, mut ticks, wall, before_tail) = merge_all(mode, &scans, n, k);
                // The cost each merge recorded (its steps, not the wait for a thread).
                let costs = costs_of(&state);
                let tail = costs.since(&before_tail);
                assert_eq!(costs.count(), scans.len() as u64, "every merge recorded its cost");
                ticks.sort_unstable();
                println!(
                    "| {mode:?} | {n} | {k} | {} | {:.0} | {:.0} | {:.0} / {:.0} | {:.2} / {:.2} | {:.0} | {:.0} |",
                    costs.count(),
                    costs.quantile_ns(0.5) / 1e3,
                    costs.quantile_ns(0.99) / 1e3,
                    tail.quantile_ns(0.5) / 1e3,
                    tail.quantile_ns(0.99) / 1e3,
                    quantile(&ticks, 0.5) / 1e3,
                    quantile(&ticks, 0.99) / 1e3,
                    costs.count() as f64 / wall,
                    n as f64 * RATE_HZ
                );
            }
        }
    }
}
