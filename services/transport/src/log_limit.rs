//! At most one log line per key per interval for a repeated failure, with the count of the
//! lines held back since the last one: a misbehaving client sending hundreds of bad messages a
//! second costs a line a second, and the count still says how many there were.

use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Per key: when it last logged, and how many it held back since.
#[derive(Debug)]
pub struct LogLimiter {
    interval: Duration,
    keys: HashMap<String, (Instant, u64)>,
}

/// Keys remembered at most; beyond it the oldest entries are forgotten (a flood of distinct
/// keys must not grow memory without bound).
const MAX_KEYS: usize = 1024;

impl LogLimiter {
    /// A limiter allowing one line per key per `interval`.
    pub fn new(interval: Duration) -> Self {
        Self {
            interval,
            keys: HashMap::new(),
        }
    }

    /// Whether a failure on `key` at `now` should be logged: `Some(held back since the last
    /// line)`, or `None` (held back and counted).
    pub fn allow(&mut self, key: &str, now: Instant) -> Option<u64> {
        if let Some((last, held)) = self.keys.get_mut(key) {
            if now.duration_since(*last) < self.interval {
                *held += 1;
                return None;
            }
            let since = *held;
            *last = now;
            *held = 0;
            return Some(since);
        }
        if self.keys.len() >= MAX_KEYS
            && let Some(oldest) = self.keys.iter().min_by_key(|(_, (t, _))| *t).map(|(k, _)| k.clone())
        {
            self.keys.remove(&oldest);
        }
        self.keys.insert(key.to_owned(), (now, 0));
        Some(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flood_on_one_key_logs_once_a_second_with_the_count_held_back() {
        let mut limiter = LogLimiter::new(Duration::from_secs(1));
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        assert_eq!(limiter.allow("a", at(0)), Some(0));
        // 662 bad messages in the next 990 ms: none logged.
        for i in 0..662 {
            assert_eq!(limiter.allow("a", at(1 + i)), None);
        }
        // Another key is not held back by the first.
        assert_eq!(limiter.allow("b", at(500)), Some(0));
        assert_eq!(limiter.allow("a", at(1000)), Some(662));
        assert_eq!(limiter.allow("a", at(1500)), None);
        assert_eq!(limiter.allow("a", at(2100)), Some(1));
    }

    #[test]
    fn distinct_keys_do_not_grow_it_without_bound() {
        let mut limiter = LogLimiter::new(Duration::from_secs(1));
        let t0 = Instant::now();
        for i in 0..(MAX_KEYS as u64 + 50) {
            assert_eq!(limiter.allow(&format!("k{i}"), t0 + Duration::from_millis(i)), Some(0));
        }
        assert_eq!(limiter.keys.len(), MAX_KEYS);
    }
}
