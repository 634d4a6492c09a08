//! The process's own resource use, read from `/proc` (Linux).

/// This process's resident memory now and at its peak, bytes (`/proc/self/status` VmRSS and
/// VmHWM; zeros where it cannot be read).
pub fn process_rss_bytes() -> (u64, u64) {
    let Ok(status) = std::fs::read_to_string("/proc/self/status") else {
        return (0, 0);
    };
    let kib = |field: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(field))
            .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
            .map_or(0, |k| k * 1024)
    };
    (kib("VmRSS:"), kib("VmHWM:"))
}

/// Hands the allocator's free pages back to the kernel (glibc's `malloc_trim(0)`): the pages
/// of freed chunks inside the heap, not only its top. Without it a long-running aggregator's
/// resident memory creeps up although its live heap is flat (issue 29: heap +0.4 MiB, RSS
/// +3 MiB over 1.25 h at four robots): glibc keeps what a snapshot or a map write freed for
/// reuse, and its dynamic thresholds grow after every large block. Returns whether memory was
/// released; a no-op elsewhere.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
pub fn return_freed_memory() -> bool {
    // SAFETY: `malloc_trim` takes no pointer and touches only the allocator's own free lists,
    // under the allocator's locks; any thread may call it at any time.
    unsafe { libc::malloc_trim(0) != 0 }
}

/// Hands the allocator's free pages back to the kernel: a no-op off glibc.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn return_freed_memory() -> bool {
    false
}
