//! The aggregator's work beside its merge path — closure searches and pose-graph
//! optimisations, map redraws — runs on threads at a lower scheduling priority, so that on a
//! busy host it takes the CPU the merge path leaves instead of delaying scans. Measured
//! (BENCHMARKS.md, "Latency per stage"): the merge path's p99 is set by what shares the cores
//! with it, and these threads are most of what does inside the aggregator.

use std::thread::JoinHandle;

/// How much nicer than the merging thread the background threads are (0–19). 10, not 19: a
/// lock-step run keeps every core busy, and its closure searches must still keep up.
pub const BACKGROUND_NICE: i32 = 10;

/// Spawns `work` on a thread of its own at [`BACKGROUND_NICE`].
pub fn spawn<T: Send + 'static>(work: impl FnOnce() -> T + Send + 'static) -> JoinHandle<T> {
    std::thread::spawn(move || {
        lower_this_thread();
        work()
    })
}

/// On Linux the nice value belongs to each thread (`nice(2)` changes the caller's alone). A
/// host that refuses leaves the thread as it was: a priority, not a correctness matter.
fn lower_this_thread() {
    let _ = rustix::process::nice(BACKGROUND_NICE);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Field 19 of `/proc/thread-self/stat`: the calling thread's nice value.
    fn own_nice() -> i32 {
        let stat = std::fs::read_to_string("/proc/thread-self/stat").expect("/proc/thread-self/stat");
        // The command name (field 2) is in parentheses and may hold spaces: count after it.
        let after_name = &stat[stat.rfind(')').expect("stat has a command name") + 2..];
        after_name
            .split(' ')
            .nth(16)
            .expect("nice field")
            .parse()
            .expect("nice is a number")
    }

    #[test]
    fn a_background_thread_is_nicer_and_its_spawner_is_not() {
        let before = own_nice();
        let inside = spawn(own_nice).join().expect("thread");
        assert_eq!(inside, (before + BACKGROUND_NICE).min(19));
        assert_eq!(own_nice(), before, "the spawning thread keeps its priority");
    }
}
