//! Durations counted in logarithmic buckets (issue 29: a shift in bounded memory): the
//! quantiles of every merge's latency and cost in a few kilobytes however long the shift, where
//! keeping each value cost 16 bytes a scan (2.3 M scans in 8 robots × 8 h at 10 Hz).
//!
//! A bucket spans a factor of [`GROWTH`] (2 %), so a quantile is within 1 % of the true value
//! (the bucket's geometric middle is returned); the largest value is kept exactly. Values under
//! [`FLOOR_NS`] share the first bucket.

use serde::{Deserialize, Serialize};

/// One bucket's span: the next starts at this factor of its start.
pub const GROWTH: f64 = 1.02;
/// The first bucket's start, nanoseconds (and all values below it).
pub const FLOOR_NS: u64 = 1_000;
/// Buckets: from [`FLOOR_NS`] up to ~10⁴ s (past it, the last bucket).
const BUCKETS: usize = 1_400;

/// Counted durations.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Durations {
    /// Counts per bucket, up to the highest bucket used.
    counts: Vec<u64>,
    /// Values counted.
    count: u64,
    /// The largest value, nanoseconds.
    max_ns: u64,
}

fn bucket_of(ns: u64) -> usize {
    if ns <= FLOOR_NS {
        return 0;
    }
    let b = ((ns as f64 / FLOOR_NS as f64).ln() / GROWTH.ln()).floor() as usize;
    b.min(BUCKETS - 1)
}

/// A bucket's geometric middle, nanoseconds.
fn middle_ns(bucket: usize) -> f64 {
    FLOOR_NS as f64 * GROWTH.powf(bucket as f64 + 0.5)
}

impl Durations {
    /// Counts one value.
    pub fn record(&mut self, ns: u64) {
        let b = bucket_of(ns);
        if self.counts.len() <= b {
            self.counts.resize(b + 1, 0);
        }
        self.counts[b] += 1;
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Values counted.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The largest value, nanoseconds (0 if none).
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The `q` quantile (0..=1), nanoseconds, within 1 % (the largest value exactly at 1; 0 if
    /// none counted).
    pub fn quantile_ns(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        if q >= 1.0 {
            return self.max_ns as f64;
        }
        // The same rank as a sorted list's `values[round(q · (n − 1))]`.
        let rank = (q.max(0.0) * (self.count - 1) as f64).round() as u64;
        let mut seen = 0;
        for (b, &n) in self.counts.iter().enumerate() {
            seen += n;
            if seen > rank {
                return middle_ns(b).min(self.max_ns as f64);
            }
        }
        self.max_ns as f64
    }

    /// Adds `other`'s counts.
    pub fn add(&mut self, other: &Durations) {
        if self.counts.len() < other.counts.len() {
            self.counts.resize(other.counts.len(), 0);
        }
        for (mine, theirs) in self.counts.iter_mut().zip(&other.counts) {
            *mine += theirs;
        }
        self.count += other.count;
        self.max_ns = self.max_ns.max(other.max_ns);
    }

    /// The values counted since `earlier` (a copy of these counts taken before): its largest
    /// is this one's largest (not kept per span).
    pub fn since(&self, earlier: &Durations) -> Durations {
        let mut counts = self.counts.clone();
        for (now, then) in counts.iter_mut().zip(&earlier.counts) {
            *now = now.saturating_sub(*then);
        }
        Durations {
            counts,
            count: self.count.saturating_sub(earlier.count),
            max_ns: self.max_ns,
        }
    }

    /// Checks a restored value: counts add up and no more buckets than this build has.
    pub fn is_consistent(&self) -> bool {
        self.counts.len() <= BUCKETS && self.counts.iter().sum::<u64>() == self.count
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exact(values: &mut [u64], q: f64) -> f64 {
        values.sort_unstable();
        values[(q * (values.len() - 1) as f64).round() as usize] as f64
    }

    #[test]
    fn quantiles_are_within_one_percent_of_the_sorted_values() {
        // 1 µs … 2 s, spread over six decades (a xorshift, no dependency).
        let mut x = 0x9e37_79b9_7f4a_7c15_u64;
        let mut values: Vec<u64> = (0..20_000)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let decades = (x % 6_000) as f64 / 1_000.0;
                (2_000.0 * 10f64.powf(decades)) as u64
            })
            .collect();
        let mut d = Durations::default();
        for &v in &values {
            d.record(v);
        }
        assert_eq!(d.count(), 20_000);
        for q in [0.01, 0.5, 0.9, 0.99, 0.999] {
            let (got, want) = (d.quantile_ns(q), exact(&mut values, q));
            assert!((got / want - 1.0).abs() <= 0.011, "q {q}: {got} against {want}");
        }
        assert_eq!(d.quantile_ns(1.0), *values.iter().max().unwrap() as f64);
        assert!(d.is_consistent());
    }

    #[test]
    fn memory_does_not_grow_with_the_count_and_spans_subtract() {
        let mut d = Durations::default();
        for k in 0..1_000_000u64 {
            d.record(1_000_000 + k % 5_000_000);
        }
        assert!(d.counts.len() < BUCKETS, "{} buckets", d.counts.len());
        let earlier = d.clone();
        for _ in 0..100 {
            d.record(50_000_000);
        }
        let span = d.since(&earlier);
        assert_eq!(span.count(), 100);
        assert!((span.quantile_ns(0.5) / 50e6 - 1.0).abs() < 0.01);
        // Huge and tiny values land in the end buckets.
        d.record(u64::MAX);
        d.record(0);
        assert!(d.is_consistent());
        assert_eq!(d.max_ns(), u64::MAX);
    }

    #[test]
    fn added_counts_are_the_union_and_empty_is_zero() {
        let (mut a, mut b) = (Durations::default(), Durations::default());
        assert_eq!(a.quantile_ns(0.5), 0.0);
        a.record(10_000);
        b.record(1_000_000);
        b.record(1_000_000);
        a.add(&b);
        assert_eq!(a.count(), 3);
        assert!((a.quantile_ns(0.5) / 1e6 - 1.0).abs() < 0.01);
        let mut bad = a.clone();
        bad.count += 1;
        assert!(!bad.is_consistent());
    }
}
