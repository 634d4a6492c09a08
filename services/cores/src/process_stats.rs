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
