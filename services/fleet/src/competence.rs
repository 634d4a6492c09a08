//! A ranger's competence over time (issue 30): the share of the floor it just drove over that
//! its colour model calls free, per scan, kept bounded for a whole shift: at most
//! [`CompetenceTrace::MAX_POINTS`] points, every `stride`-th scan's (the stride doubles, and
//! every other point is dropped, each time the trace fills).

use serde::{Deserialize, Serialize};

/// The trace and what it summarises.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompetenceTrace {
    /// (frame stamp ns, competence) of every `stride`-th scan with a known competence.
    pub points: Vec<(u64, f32)>,
    /// Scans with a known competence.
    pub scans_known: u64,
    /// Scans whose competence was below the threshold (their hits, if any, went out untrusted).
    pub scans_untrusted: u64,
    /// Lowest competence seen.
    pub min: Option<f32>,
    /// Points are kept every this many known scans (1 at first).
    pub stride: u64,
}

impl CompetenceTrace {
    /// Points kept at most.
    pub const MAX_POINTS: usize = 1024;

    /// Adds a scan's competence (`None`: unknown, not kept) and whether its hits went out
    /// untrusted. A non-finite competence is taken as unknown.
    pub fn push(&mut self, stamp_ns: u64, competence: Option<f64>, untrusted: bool) {
        self.scans_untrusted += u64::from(untrusted);
        let Some(c) = competence.filter(|c| c.is_finite()) else {
            return;
        };
        let c = c as f32;
        self.min = Some(self.min.map_or(c, |m| m.min(c)));
        self.stride = self.stride.max(1);
        if self.scans_known.is_multiple_of(self.stride) {
            self.points.push((stamp_ns, c));
            if self.points.len() > Self::MAX_POINTS {
                let kept: Vec<_> = self.points.iter().copied().step_by(2).collect();
                self.points = kept;
                self.stride *= 2;
            }
        }
        self.scans_known += 1;
    }

    /// The median of the points kept.
    pub fn median(&self) -> Option<f32> {
        let mut v: Vec<f32> = self.points.iter().map(|p| p.1).collect();
        v.sort_by(f32::total_cmp);
        v.get(v.len() / 2).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shift_of_scans_stays_bounded_and_keeps_its_span_and_its_minimum() {
        let mut t = CompetenceTrace::default();
        let n = 8 * 3600 * 10u64; // 8 h at 10 Hz
        for k in 0..n {
            let c = if k == 123_457 { 0.1 } else { 0.9 };
            t.push(k * 100_000_000, Some(c), c < 0.5);
            t.push(k * 100_000_000 + 1, None, false);
        }
        assert!(t.points.len() <= CompetenceTrace::MAX_POINTS);
        assert!(t.points.len() > CompetenceTrace::MAX_POINTS / 2);
        assert_eq!(t.scans_known, n);
        assert_eq!(t.scans_untrusted, 1);
        assert_eq!(t.min, Some(0.1));
        assert_eq!(t.points[0].0, 0);
        let last = t.points.last().expect("points").0;
        assert!(
            last > (n - 2 * t.stride) * 100_000_000,
            "the trace reaches the end of the shift"
        );
        assert_eq!(t.median(), Some(0.9));
        t.push(0, Some(f64::NAN), false);
        assert_eq!(t.scans_known, n, "NaN is unknown");
    }
}
