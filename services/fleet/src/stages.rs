//! Latency per stage and CPU per service (issue 14), for the run summary. Each stage is timed
//! where both its ends are seen:
//!
//! | stage | from → to | timed by |
//! |---|---|---|
//! | capture → in shared memory | frame stamp → frame sent (laser, render, send) | the simulator driver |
//! | capture → received | frame stamp → taken out of shared memory (the stage above plus the wait in shared memory) | the ranger |
//! | received → published | frame taken → scan put on zenoh (scan, outbox, put) | the ranger |
//! | published → merged | put → merged (zenoh, the aggregator's queue, localise + merge) | the aggregator, from the scan's timing attachment |
//! | received → merged | frame taken → merged: the path a real camera's frame takes once in shared memory | the aggregator |
//!
//! Stamps are wall-clock nanoseconds of each host: across hosts only as good as their clock
//! synchronisation. The wait in shared memory itself is not stamped (the frame header has no
//! field for the send time): it is the difference of the first two rows.

use crate::aggregator::LatencyMs;
use std::fmt::Write as _;

/// One robot's stages.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct Stages {
    /// Capture stamp → frame sent in shared memory (its driver; none for an external camera).
    pub capture_to_shm_ms: LatencyMs,
    /// Capture stamp → frame taken out of shared memory (rangers).
    pub capture_to_received_ms: LatencyMs,
    /// Frame taken → scan put (rangers).
    pub received_to_published_ms: LatencyMs,
    /// Scan put → merged.
    pub published_to_merged_ms: LatencyMs,
    /// Frame taken → merged.
    pub received_to_merged_ms: LatencyMs,
    /// CPU seconds of its driver.
    pub driver_cpu_s: f64,
    /// CPU seconds of its ranger or trainer (the last instance).
    pub service_cpu_s: f64,
    /// A ranger's CPU per scan after its first (start-up and the wait for a model left out),
    /// milliseconds; 0 where not measured.
    #[serde(default)]
    pub service_cpu_ms_per_scan: f64,
}

fn cell(l: &LatencyMs) -> String {
    if l.max == 0.0 {
        "–".into()
    } else {
        format!("{:.2} / {:.2}", l.p50, l.p99)
    }
}

/// The stage table (p50 / p99 ms) and the CPU per service, in Markdown.
pub fn markdown<'a>(robots: impl Iterator<Item = (&'a str, &'a Stages)>, aggregator_cpu_s: f64, wall_s: f64) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "Latency per stage, p50 / p99 ms (`services/fleet/src/stages.rs` says what each measures):\n"
    );
    let _ = writeln!(
        o,
        "| robot | capture → in shm | capture → received | received → published | published → merged | received → merged | CPU s: driver / service | service CPU ms a scan |"
    );
    let _ = writeln!(o, "|---|---|---|---|---|---|---|---|");
    for (id, s) in robots {
        let _ = writeln!(
            o,
            "| {id} | {} | {} | {} | {} | {} | {:.1} / {:.1} | {} |",
            cell(&s.capture_to_shm_ms),
            cell(&s.capture_to_received_ms),
            cell(&s.received_to_published_ms),
            cell(&s.published_to_merged_ms),
            cell(&s.received_to_merged_ms),
            s.driver_cpu_s,
            s.service_cpu_s,
            if s.service_cpu_ms_per_scan > 0.0 {
                format!("{:.2}", s.service_cpu_ms_per_scan)
            } else {
                "–".into()
            }
        );
    }
    let share = if wall_s > 0.0 {
        format!(" ({:.0} % of one core over the run)", 100.0 * aggregator_cpu_s / wall_s)
    } else {
        String::new()
    };
    let _ = writeln!(o, "\nAggregator CPU: {aggregator_cpu_s:.1} s{share}.\n");
    o
}
